"""Actuator fault detection and isolation by the generalized-momentum residual.

De Luca & Mattone: r = K (p(t) - p(0) - int (tau + C^T qdot - g + r) dt), p = M(q) qdot.
r is a first-order filtered estimate of (applied - commanded) torque, computed from
position, velocity and the *commanded* torque only.  At a 10 ms sample the integral of the
state terms uses the trapezoid rule (errata: Euler raises the fault-free residual on joint 2
to ~9e-2 N m); the commanded torque is held over the sample, so its integral is exact.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from .robot import Robot


@dataclasses.dataclass(frozen=True)
class Detection:
    """One isolated actuator failure: the record every layer passes on (the supervisor's
    /ftc/fault and verdict, the controller's re-plan, the state file, result.json).
    residual / threshold are NaN where the carrier does not hold them (the verdict)."""

    joint: int            # 0-based
    time: float           # sample time at which the residual tripped [s]
    residual: float = float("nan")   # the residual value that tripped [N m]
    threshold: float = float("nan")
    mode: str = "free_swinging"      # "free_swinging" | "torque_loss" | "locked"

    def to_dict(self, names: Sequence[str]) -> dict:
        return {"joint": names[self.joint], "time": float(self.time), "mode": self.mode,
                "residual": float(self.residual), "threshold": float(self.threshold)}

    @classmethod
    def from_dict(cls, d: dict, names: Sequence[str]) -> "Detection":
        """The inverse of :meth:`to_dict` (raises KeyError / ValueError on a bad record)."""
        t = float(d["time"])
        if not math.isfinite(t):
            raise ValueError(f"detection time {t} is not finite")
        return cls(list(names).index(d["joint"]), t, float(d.get("residual", "nan")),
                   float(d.get("threshold", "nan")), str(d["mode"]))


class MomentumObserver:
    """Discrete momentum observer; ``update`` once per control sample."""

    def __init__(self, robot: Robot, gain: float | np.ndarray = 200.0,
                 position_std: float = 0.0, velocity_std: float = 0.0,
                 differenced: bool = False) -> None:
        """``differenced``: the velocity is the difference of two position readings one
        sample apart (a quantized encoder, ``sim.quantization``), i.e. the velocity half a
        sample earlier; the torque integral is then shifted by half a sample to match."""
        self.robot = robot
        self.K = np.broadcast_to(np.asarray(gain, dtype=float), (robot.nv,)).copy()
        self._half_K = 0.5 * self.K
        self.sq, self.sv = float(position_std), float(velocity_std)
        self.differenced = differenced
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.r = np.zeros(self.robot.nv)
        # std of the residual that sensor noise alone makes (0 with exact sensors) [N m]
        self.noise_std = np.zeros(self.robot.nv)
        self._h = None            # the sample interval the two coefficients below are for
        self._c_old = self._c_new = None
        # the commanded torque the last residual is the error of (the held one; with a
        # differenced velocity the mean of the last two)
        self.tau_ref = np.zeros(self.robot.nv)
        # tau_ref through the residual's own first-order filter: r tracks -(this) when
        # nothing is delivered, also while the command changes faster than the filter
        self.tau_filtered = np.zeros(self.robot.nv)
        # the spread of the commands that may have been in effect, through the same filter:
        # where the plant does not say which it applied, r is off by up to this
        self.spread_filtered = np.zeros(self.robot.nv)
        # (M, M_prev, v, v_prev, beta, h, q, g) of the last step
        self._balance: tuple | None = None

    def _beta(self, q, v, g):
        # beta = C^T qdot - g: the momentum derivative without the input (pdot = tau + beta)
        C = self.robot.coriolis_matrix(q, v)
        return C.T @ v - g

    # (model, q bytes, v bytes, M, g, p, beta) of the last update in this process: offline the
    # supervisor's observer and the controller's disturbance observer see the same state on
    # the same model each sample, and the second takes the first's terms.  The entry holds
    # the model itself (compared by identity), so a new model cannot alias an old one.
    _last_terms: tuple | None = None

    def _terms(self, q: np.ndarray, v: np.ndarray) -> tuple:
        model = self.robot.model
        kq, kv = q.tobytes(), v.tobytes()
        c = MomentumObserver._last_terms
        if c is not None and c[0] is model and c[1] == kq and c[2] == kv:
            return c[3:]
        M = self.robot.mass_matrix(q)
        g = self.robot.gravity(q)
        terms = (M, g, M @ v, self._beta(q, v, g))
        MomentumObserver._last_terms = (model, kq, kv, *terms)
        return terms

    def update(self, t: float, q: np.ndarray, v: np.ndarray, tau_held: np.ndarray,
               spread: np.ndarray | None = None) -> np.ndarray:
        """Advance to sample t with the torque commanded over the previous interval.
        ``spread``: per joint, how far the torque really applied over it may be from
        ``tau_held`` (a command that reaches the actuators after an unknown delay)."""
        M, g, p, beta = self._terms(np.asarray(q, dtype=float), np.asarray(v, dtype=float))
        lim = self.robot.effort_limit
        # (np.clip's wrapper costs twice its arithmetic: the same bits, written out)
        tau_cmd = np.asarray(tau_held, dtype=float)
        tau_held = np.minimum(np.maximum(tau_cmd, -lim), lim)
        if self.t is None:
            self.t, self.p_prev, self.beta_prev = t, p, beta
            self._M_prev, self._v_prev = M, np.asarray(v, dtype=float)
            self._balance = None
            self.tau_prev = None
            self.r = np.zeros(self.robot.nv)
            return self.r
        h = t - self.t
        if h <= 0:
            return self.r
        self.tau_ref = tau_cmd
        # r_k = K (p_k - p_{k-1} - h tau - h/2 (beta_{k-1} + beta_k) - h/2 (r_{k-1} + r_k)) + r_{k-1}
        # written incrementally so p(0) and the integral need not be stored
        # the actuators saturate at their known limits (clipped above): a clamped command is
        # not a fault.  A differenced velocity is the mean over the last interval, so its
        # momentum spans [t_(k-1) - h/2, t_k - h/2]: half of each interval's torque
        if not self.differenced:
            rhs = p - self.p_prev - h * tau_held - 0.5 * h * (self.beta_prev + beta)
        elif self.tau_prev is None:
            # the first differenced reading: the initial velocity was exact (at t_0), the
            # difference is the mean over [t_0, t_1], so the momentum spans half an interval
            rhs = p - self.p_prev - 0.5 * h * tau_held - 0.25 * h * (self.beta_prev + beta)
        else:
            rhs = (p - self.p_prev - 0.5 * h * (tau_held + self.tau_prev)
                   - 0.5 * h * (self.beta_prev + beta))
            # a mode judged on the newest command alone read a free-swinging joint whose
            # command had just grown as torque_loss (-r/tau 0.64 against 1.02 on the mean)
            self.tau_ref = 0.5 * (tau_cmd + self._tau_cmd_prev)
        self.tau_prev, self._tau_cmd_prev = tau_held, tau_cmd
        K = self.K
        if h != self._h:            # (h's last bits change from sample to sample)
            x = self._half_K * h
            self._h, self._c_old, self._c_new, self._Kh = h, 1 - x, 1 + x, 2 * x
        r_new = (self.r * self._c_old + K * rhs) / self._c_new
        self.tau_filtered = (self.tau_filtered * self._c_old + self._Kh * self.tau_ref) \
            / self._c_new
        if spread is not None:
            self.spread_filtered = (self.spread_filtered * np.abs(self._c_old)
                                    + self._Kh * np.asarray(spread, dtype=float)) / self._c_new
        self.t, self.p_prev, self.beta_prev, self.r = t, p, beta, r_new
        v = np.asarray(v, dtype=float)
        self._balance = (M, self._M_prev, v, self._v_prev, beta, h, q, g)
        self._M_prev, self._v_prev = M, v
        if self.sq or self.sv:
            self.noise_std = self._noise_std(M, g, h)
        return r_new

    def dynamic_scale(self) -> np.ndarray:
        """Per joint, the size of the momentum balance's terms over the last interval [N m]:
        p - p_prev = M (v - v_prev) + (M - M_prev) v_prev, each part, and beta = C^T v - g
        with g counted link by link in magnitude (Robot.gravity_spread: where the links'
        parts of g cancel, as at a 7-joint arm's held wrist, a mass error does not;
        docs/results.md).  Computed on demand: only an isolator that knows a failure asks."""
        if self._balance is None:
            return np.zeros(self.robot.nv)
        M, M_prev, v, v_prev, beta, h, q, g = self._balance
        return (np.abs(M @ (v - v_prev)) / h + np.abs((M - M_prev) @ v_prev) / h
                + np.abs(beta + g) + self.robot.gravity_spread(q))

    def _noise_std(self, M: np.ndarray, g: np.ndarray, h: float) -> np.ndarray:
        """The residual's std from white sensor noise: r_k = a r_(k-1) + b rhs_k (above),
        rhs ~ M (v_k - v_(k-1)) - h/2 (g(q_k) + g(q_(k-1))): velocity noise through the
        momentum, sqrt(2) M_ii sv, and position noise through gravity, bounded by
        |g_i| sqrt(n) sq (its gradient is a sum of the same sines)."""
        K = self.K
        a = (1 - 0.5 * K * h) / (1 + 0.5 * K * h)
        b = K / (1 + 0.5 * K * h)
        n = self.robot.nv
        rhs = np.sqrt(2 * (np.diag(M) * self.sv) ** 2
                      + 2 * (0.5 * h * np.abs(g) * np.sqrt(n) * self.sq) ** 2)
        return b * rhs / np.sqrt(np.maximum(1 - a * a, 1e-12))


def judge(observer: MomentumObserver, isolator: "FaultIsolator", t: float, q: np.ndarray,
          v: np.ndarray, tau_held: np.ndarray, spread: np.ndarray | None = None
          ) -> tuple[np.ndarray, "Detection | None"]:
    """One sample: the residual, and the isolator on it with the torque it refers to.
    ``spread``: where the plant does not say which command it applied, how far apart the
    commands that may have been in effect are (:func:`command_spread`); the threshold
    covers the residual that uncertainty makes."""
    r = observer.update(t, q, v, tau_held, spread)
    return r, isolator.update(t, r, observer.tau_ref, observer.noise_std,
                              observer.dynamic_scale,   # called only once a failure is known
                              observer.tau_filtered,
                              observer.spread_filtered if spread is not None else None)


def oldest_in_effect(held: int, command_delay: int, newest_then: int | None,
                     late_covered: int = 20) -> int:
    """The oldest command (by the step it answers) that a plant which does not say which
    one it applied may have held over the interval before state k, ``held`` = k - 1 being
    the answer to the state before: up to ``command_delay`` before it; and, when the answers
    came late (a controller's long step), back to ``newest_then``, the newest command that
    had reached the supervisor when state k - ``command_delay`` did -- the plant took its
    command at a cycle no earlier than that (a command reaches its actuators within
    ``command_delay`` periods), so nothing older can have acted (``late_covered``: at most
    this far back)."""
    lo = held - command_delay
    if newest_then is not None and newest_then < lo:
        lo = max(newest_then, held - late_covered)
    return lo


def arrival_steps(last: int | None, newest_state: int | None) -> tuple[int | None, range]:
    """(step, held): the step an unstamped command (a forward_command_controller's
    Float64MultiArray) is taken to answer -- the newest state here when it came (None before
    any state) -- and the steps since the previous one's (``last``) that got no command of
    their own: an effort controller holds its last command until the next, so over those
    the previous one stayed in effect.  A command that came before the state after the
    previous one's replaces it (the same step)."""
    if newest_state is None:
        return None, range(0)
    if last is None or newest_state <= last:
        return newest_state, range(0)
    return newest_state, range(last + 1, newest_state)


def command_spread(candidates: Sequence[np.ndarray]) -> np.ndarray:
    """Per joint, max - min over the commands that may have been applied over an interval
    (the answers to the last few states, where a command takes an unknown 0-2 periods to
    reach the actuators)."""
    c = np.asarray(candidates, dtype=float)
    return c.max(axis=0) - c.min(axis=0)


def settle_samples(gain: float | np.ndarray, period: float, settled: float = 0.05) -> int:
    """Samples after a failure's first (partial) one until the momentum observer's residual
    is within ``settled`` of the lost torque: its trapezoid filter's pole is
    a = (1 - K h / 2) / (1 + K h / 2), the error left after n samples |a|^n.  At least one:
    the first sample sees only the part of the interval after the failure."""
    x = 0.5 * float(np.min(np.asarray(gain, dtype=float))) * period
    a = abs((1 - x) / (1 + x))
    if a <= settled:
        return 1
    return int(math.ceil(math.log(settled) / math.log(a)))


def com_margin(robot: Robot, uncertainty: float) -> np.ndarray:
    """Per joint, the largest gravity-torque error that COMs known to within ``uncertainty``
    [m] make: a COM of link j moved by d changes the gravity torque on every joint i <= j
    by at most m_j g |d|, so margin_i = g c sum_{j >= i} m_j (a serial chain).  Model error
    that is not proportional to the commanded torque (the relative threshold covers that)."""
    m = np.array([robot.model.inertias[j].mass for j in range(1, robot.nv + 1)])
    g = float(np.linalg.norm(robot.model.gravity.linear))
    return g * float(uncertainty) * np.cumsum(m[::-1])[::-1]


class FaultIsolator:
    """Trips on a joint whose |r| exceeds its threshold; each joint trips once.

    After a trip the other joints stay watched, so a second failure during the recovery is
    isolated too (``detections``); ``detection`` is the first.  A joint already reported
    never trips again (its commanded torque is zero once the controller knows).

    threshold_i = base_i + relative |tau_cmd,i|: a model that is off by a fraction of the
    masses makes r off by about that fraction of the torque, while a lost actuator makes
    |r| ~ |tau_cmd| (free-swinging) or (1 - scale) |tau_cmd| (torque loss).

    The mode is judged on the residual and on its departure from its level before the
    failure: model error leaves a slowly varying offset in r that is there before any
    failure, and -r / tau_cmd read with it classified a free-swinging joint torque_loss (a
    campaign draw with masses 20 % and COMs 1 cm off: offset -0.026 N m on a -0.114 N m
    command, -r/tau 0.77; 1.00 from the offset).  The offset is r's mean over
    ``baseline_window`` samples (20-30 before the trip: 0.2-0.3 s at 10 ms, longer than the
    campaigns' isolation delays of 10-90 ms).  Either reading near 1 is free-swinging: a
    free joint taken for torque_loss stops the arm (no recovery), while a torque_loss taken
    for free-swinging is commanded zero, which it delivers -- so the doubt goes that way.

    Once a failure is known the arm moves as it never did before it: a free link at up to
    20 rad/s, phase 1's fast re-plan.  There the model's error (and the observer's trapezoid
    on beta) is a fraction of the momentum balance's terms, which cancel in tau_cmd: a
    healthy joint_1 read 0.071 N m on a 0.014 N m command (masses 20 % off), a healthy
    joint_5 0.0022 N m next to a joint_6 spinning at 17 rad/s (exact model), four false
    second failures in 300 campaign draws (seed 12), each 0.009-0.013 of
    |M dqdot| / h + |dM qdot| / h + |beta|.  So after the first detection every other
    joint's threshold adds ``dynamic`` times that (MomentumObserver.dynamic_scale); the
    first detection, which the nominal thresholds were set on, is unchanged.

    A failure does not wait for a sample: one that starts a fraction f into an interval
    shows as f of the lost torque at the next sample, and the observer's first-order filter
    (gain K, period h) reaches the full loss only after ``settle_samples`` more.  A trip whose
    reading is short of free-swinging is therefore judged again on each sample of that
    window and called torque_loss only if it is still short at the window's end; the
    detection is reported, and timed, at the sample that decides it.
    """

    baseline_window = (20, 30)   # [samples before the trip]: from the 30th to the 21st

    # the controller stops safely (brakes) on a second failure: the brake torques make every
    # residual trip, so a third "failure" would be an artefact of the stop
    max_detections = 2

    free_swinging_ratio = 0.8   # -r / tau_cmd above this: nothing of the command delivered

    def __init__(self, thresholds: np.ndarray, persistence: int = 1,
                 relative: float = 0.0, noise_margin: float = 6.0,
                 dynamic: float = 0.0, settle_samples: int = 1) -> None:
        self.settle_samples = max(0, int(settle_samples))
        self._pending: tuple[int, int] | None = None   # (joint, samples left to decide it)
        self.thresholds = np.asarray(thresholds, dtype=float)
        self.relative = float(relative)
        self.dynamic = float(dynamic)
        self.noise_margin = float(noise_margin)
        self.persistence = max(1, int(persistence))
        self._count = np.zeros(len(self.thresholds), dtype=int)
        self.detections: list[Detection] = []
        self._history = np.zeros((self.baseline_window[1], len(self.thresholds)))
        self._samples = 0

    @property
    def detection(self) -> Detection | None:
        return self.detections[0] if self.detections else None

    def adopt(self, detection: Detection) -> bool:
        """Take over a failure learnt elsewhere (a restart, another supervisor's /ftc/fault):
        that joint is never reported again.  True if it was new to this isolator."""
        if any(d.joint == detection.joint for d in self.detections):
            return False
        if self._pending is not None and self._pending[0] == detection.joint:
            self._pending = None
        self.detections.append(detection)
        return True

    def offset(self) -> np.ndarray:
        """The residual's mean over ``baseline_window`` samples before the newest (zero
        until that many have been seen): its level before a failure now tripping."""
        lo, hi = self.baseline_window
        if self._samples <= hi:
            return np.zeros(len(self.thresholds))
        n_hist = len(self._history)
        rows = [(self._samples - 1 - back) % n_hist for back in range(lo + 1, hi + 1)]
        return self._history[rows].mean(axis=0)

    def update(self, t: float, r: np.ndarray, tau_cmd: np.ndarray,
               noise_std: np.ndarray | None = None,
               dynamic_scale: Callable[[], np.ndarray] | None = None,
               tau_filtered: np.ndarray | None = None,
               margin: np.ndarray | None = None) -> Detection | None:
        """``noise_std``: the residual's std from sensor noise (MomentumObserver.noise_std);
        the threshold adds noise_margin of it, so noise alone trips with p ~ 1e-9 a sample.
        ``dynamic_scale``: MomentumObserver.dynamic_scale; once a failure is known the
        threshold adds ``dynamic`` of what it returns (see the class).  ``tau_filtered``:
        the command through the residual's filter (MomentumObserver.tau_filtered), what a
        mode is judged against (``tau_cmd`` where not given).  ``margin``: added to every
        threshold (MomentumObserver.spread_filtered: a command delay the plant does not
        report)."""
        if len(self.detections) >= self.max_detections:
            return None
        r = np.asarray(r, dtype=float)
        limit = self.thresholds + self.relative * np.abs(np.asarray(tau_cmd))
        if noise_std is not None:
            limit = limit + self.noise_margin * noise_std
        if margin is not None:
            limit = limit + margin
        n_hist = len(self._history)
        self._history[self._samples % n_hist] = r
        self._samples += 1
        ratio = np.abs(r) / limit
        over = ratio > 1.0
        # (np.count_nonzero: a quarter of ndarray.any's cost, and this runs every sample)
        if self.detections and dynamic_scale is not None and self.dynamic and \
                np.count_nonzero(over):
            # (only a joint over the nominal limit can be over the raised one)
            limit = limit + self.dynamic * dynamic_scale()
            ratio = np.abs(r) / limit
            over = ratio > 1.0
        tau_mode = tau_cmd if tau_filtered is None else tau_filtered
        if self._pending is not None:
            return self._decide(t, r, tau_mode, limit)
        for d in self.detections:
            over[d.joint] = False
        if not np.count_nonzero(over):
            self._count[:] = 0
            return None
        self._count = np.where(over, self._count + 1, 0)
        ready = self._count >= self.persistence
        if not np.count_nonzero(ready):
            return None
        j = int(np.argmax(np.where(ready, ratio, -np.inf)))
        self._count[:] = 0
        self._pending = (j, self.settle_samples)
        return self._decide(t, r, tau_mode, limit)

    def _lost(self, j: int, r: np.ndarray, tau_cmd: np.ndarray) -> float:
        """The fraction of joint j's command not delivered: r ~ applied - commanded (+ the
        offset), so -r / tau_cmd ~ 1 when nothing is delivered."""
        tau_j = float(tau_cmd[j])
        if abs(tau_j) <= 1e-12:
            return 1.0
        return max(-r[j] / tau_j, -(r[j] - self.offset()[j]) / tau_j)

    def _decide(self, t: float, r: np.ndarray, tau_cmd: np.ndarray,
                limit: np.ndarray) -> Detection | None:
        """The pending trip's mode on this sample: free-swinging as soon as the reading
        says so, torque_loss once the settling window has run out (None until then)."""
        j, left = self._pending
        free = self._lost(j, r, np.asarray(tau_cmd)) > self.free_swinging_ratio
        if not free and left > 0:
            self._pending = (j, left - 1)
            return None
        self._pending = None
        d = Detection(joint=j, time=t, residual=float(r[j]), threshold=float(limit[j]),
                      mode="free_swinging" if free else "torque_loss")
        self.detections.append(d)
        return d
