"""The fault-tolerant controller: nominal motion, then re-plan, phase 1 and phase 2.

ROS-free: ``step(t, q, v)`` once per control period returns the torque to hold;
``on_fault(...)`` is called when the supervisor (or the offline detector) reports a failure.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .control import SampledPFL
from .phase2 import (Coupling, PaperLaw, Phase2Config, PredictiveLaw, SampledCyclePredictor,
                     coupling_constants)
from .profiles import Fig2Profile, Phase2Segment, Profile, QuinticProfile, cyclic_profile
from .replan import NotRecoverable, PlanningError, always_vertical, plan_final_configuration
from .robot import Robot


@dataclasses.dataclass
class ControllerConfig:
    q0: np.ndarray
    q_nominal_goal: np.ndarray
    p_desired: np.ndarray
    period: float = 0.01
    T1: float = 5.0                  # phase 1 ends T1 after the start (paper), or later:
    phase1_min_remaining: float = 2.0  # ... at least this long after the detection
    phase2: Phase2Config = dataclasses.field(default_factory=Phase2Config)
    law: str = "predictive"
    driving_joint: int | None = None  # 0-based; None = automatic
    pole: float = 0.5
    observe: float = 0.1              # rest after each cycle before the next decision [s]
    integral_time: float = 0.3        # integral action on the joint feedback (0: off) [s]


@dataclasses.dataclass
class ReplanResult:
    success: bool
    reason: str                      # "ok" | "unreachable" | "not_recoverable" | ...
    message: str
    q_desired: np.ndarray | None = None
    driving_joint: int | None = None
    coupling: Coupling | None = None


class FaultTolerantController:
    def __init__(self, robot: Robot, cfg: ControllerConfig) -> None:
        if cfg.law not in ("paper", "predictive"):
            raise ValueError(f"phase2.law must be 'paper' or 'predictive', got {cfg.law!r}")
        self.robot = robot
        self.cfg = cfg
        self.pfl = SampledPFL(robot, cfg.period, pole=cfg.pole, integral_time=cfg.integral_time, predict_substeps=1)
        self.n = robot.nv
        self.all = np.arange(self.n)
        self.nominal = Fig2Profile(np.asarray(cfg.q0, float), np.asarray(cfg.q_nominal_goal, float),
                                   0.0, cfg.T1)
        self.phase = "nominal"
        self.failed: int | None = None
        self.active = self.all
        self.passive = np.zeros(0, dtype=int)
        self.profile: Profile = self.nominal
        self.q_desired: np.ndarray | None = None
        self.t_phase1_end: float | None = None
        self.law = None
        self.nz: int | None = None
        self.segments: list[Phase2Segment] = []
        self.cycles = 0
        self.landed_at: float | None = None
        self.replan_result: ReplanResult | None = None
        self.second_failed: int | None = None
        self.brakes_requested = False
        self.hold_q: np.ndarray | None = None
        self.events: list[tuple[float, str]] = [(0.0, "nominal")]
        self._history: list[tuple[float, float, float, bool]] = []

    # ----------------------------------------------------------------- replan
    def on_fault(self, joint: int, t: float, q: np.ndarray, v: np.ndarray,
                 mode: str = "free_swinging") -> ReplanResult:
        """Re-plan after a failure of ``joint`` (0-based) detected at t."""
        if self.failed is not None:
            if joint == self.failed or self.second_failed is not None:
                return self.replan_result     # known already (a re-send), or stopped
            # two free joints: phase 2 drives one free joint through the coupling of one
            # actuated joint (eqs. 17-25); it has no law for two, so stop safely
            self.passive = np.array(sorted({self.failed, joint}))
            self.active = np.array([j for j in self.all if j not in self.passive])
            self.second_failed = joint
            # a second free link (joint 2 or 3 of the PUMA falls under gravity) cannot be held
            # by the others: a category-1 stop -- hold, and ask the plant for its brakes
            self.brakes_requested = True
            return self._stop(t, q, "second_failure",
                              f"a second actuator (joint_{joint + 1}) failed during the "
                              f"recovery from joint_{self.failed + 1}: the method recovers one "
                              "free joint; safe stop: brakes requested, actuated joints held")
        self.failed = joint
        self.active = np.array([j for j in self.all if j != joint])
        self.passive = np.array([joint])
        if mode != "free_swinging":
            return self._stop(t, q, "unsupported_mode",
                              f"joint_{joint + 1} fault mode {mode!r}: the two-phase method "
                              "is for free-swinging failures; holding the actuated joints")
        try:
            plan, nz, coupling = self._plan(joint, q)
        except PlanningError as exc:
            return self._stop(t, q, exc.reason, str(exc))
        self.q_desired = plan.q_desired
        self.nz = nz
        t_end = max(self.cfg.T1, t + self.cfg.phase1_min_remaining)
        a0 = self.profile.sample(t)[2][self._idx(self.profile, self.active)]
        self.profile = QuinticProfile(q[self.active].copy(), v[self.active].copy(), a0,
                                      plan.q_desired[self.active].copy(), t, t_end)
        self.t_phase1_end = t_end
        qB_d = float(plan.q_desired[joint])
        if self.cfg.law == "predictive":
            pred = SampledCyclePredictor(coupling, self.cfg.phase2.T, self.cfg.period,
                                         self.pfl.k1, self.pfl.k2)
            self.law = PredictiveLaw(coupling, qB_d, self.cfg.phase2, predictor=pred)
        else:
            self.law = PaperLaw(coupling, qB_d, self.cfg.phase2)
        self._set_phase(t, "phase1")
        self.replan_result = ReplanResult(
            True, "ok",
            f"re-planned for free joint_{joint + 1}: q^d = {np.round(plan.q_desired, 4).tolist()},"
            f" phase 1 until {t_end:.2f} s, phase 2 drives joint_{nz + 1} "
            f"(a2bar/a3bar = {coupling.ratio:.4f}), {self.cfg.law} law",
            plan.q_desired, nz, coupling)
        return self.replan_result

    def _plan(self, joint: int, q: np.ndarray):
        cands = ([self.cfg.driving_joint] if self.cfg.driving_joint is not None
                 else [j for j in range(joint)])
        if not cands:
            raise NotRecoverable(
                f"joint_{joint + 1} cannot be recovered by this method: phase 2 needs an actuated "
                "joint between the base and the free joint to drive it (Section 4.3)")
        best = None
        errors = []
        # structurally vertical drivers (joint 1) need no extra constraint: try them first
        cands.sort(key=lambda j: not always_vertical(self.robot, j))
        for nz in cands:
            if nz == joint:
                raise NotRecoverable(f"phase2.driving_joint joint_{nz + 1} is the failed joint")
            try:
                plan = plan_final_configuration(self.robot, self.cfg.p_desired, joint, q,
                                                driving_joint=nz)
            except PlanningError as exc:
                errors.append(exc)
                continue
            c = coupling_constants(self.robot, plan.q_desired, joint, nz)
            if best is None or c.ratio > best[2].ratio + 1e-9:
                best = (plan, nz, c)
            if always_vertical(self.robot, nz):
                break
        if best is None:
            raise errors[0]
        if best[2].ratio < 1e-3:
            raise NotRecoverable(
                f"joint_{joint + 1} has no coupling authority from joint_{best[1] + 1}: "
                f"a2bar/M_BB = {best[2].ratio:.2e} (the COM of the links it carries lies on "
                "its axis; an off-axis payload would give it some)")
        return best

    def _stop(self, t, q, reason, message) -> ReplanResult:
        self.hold_q = q.copy()
        self.profile = _Hold(q[self.active].copy())
        self._set_phase(t, "holding")
        self.replan_result = ReplanResult(False, reason, message)
        return self.replan_result

    # ------------------------------------------------------------------- step
    @staticmethod
    def _idx(profile, active):
        # the nominal profile covers all joints; re-planned ones cover the active joints
        if isinstance(profile, Fig2Profile):
            return active
        return slice(None)

    def _set_phase(self, t: float, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.events.append((t, phase))

    def step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        h = self.cfg.period
        if self.phase == "phase1" and t >= self.t_phase1_end - 1e-9:
            self._set_phase(t, "phase2")
        if self.phase in ("phase2", "coast", "cycle", "landed") or self.phase.startswith("phase2"):
            return self._phase2_step(t, q, v)
        idx = self._idx(self.profile, self.active)
        q_r, v_r, _ = self.profile.sample(t)
        a_m = self.profile.mean_accel(t, h)
        return self.pfl.torque(q, v, self.active, self.passive, q_r[idx], v_r[idx], a_m[idx])

    def _driving_ref(self, t: float) -> tuple[float, float]:
        for s in self.segments:
            if s.t0 <= t < s.t1 and s.v_max > 0:
                x, vel, _ = cyclic_profile(t - s.t0, s.v_max, s.T)
                return x, vel
        return 0.0, 0.0

    def _phase2_step(self, t, q, v):
        B = self.failed
        self._history.append((t, float(q[B]), float(v[B]), self._driving_ref(t) == (0.0, 0.0)))
        if len(self._history) > 200:
            del self._history[:100]
        if not self.segments or t >= self.segments[-1].t1 - 1e-9:
            last = self.segments[-1] if self.segments else None
            if last is not None and last.v_max > 0 and self.cfg.observe > 0:
                # the driver just stopped: watch the free link a moment before deciding
                self.segments = [Phase2Segment(t, self.cfg.observe, 0.0, "observe")]
                return self._hold_driving(t, q, v)
            qB, wB = self._estimate_free_state(t, float(q[B]), float(v[B]))
            self.segments = self.law.decide(t, qB, wB)
            kinds = {s.kind for s in self.segments}
            if "landing" in kinds or "cycle" in kinds:
                self.cycles += 1
            if self.law.landed:
                if self.landed_at is None:
                    self.landed_at = t
                self._set_phase(t, "landed")
            else:
                label = "/".join(s.kind for s in self.segments)
                self._set_phase(t, f"phase2 cycle {self.cycles} ({label})")
        return self._hold_driving(t, q, v)

    def _estimate_free_state(self, t: float, qB: float, wB: float) -> tuple[float, float]:
        """(q_B, qdot_B) at t from the samples since the driver stopped (noise averaging),
        and the viscous decay of the free joint from a long enough coast."""
        rest = []
        for s in reversed(self._history):
            if not s[3]:
                break
            rest.append(s)
        rest = rest[::-1][-30:]
        if len(rest) < 5:
            return qB, wB
        ts = np.array([r[0] for r in rest]) - t
        qs = np.array([r[1] for r in rest])
        ws = np.array([r[2] for r in rest])
        A = np.column_stack([np.ones_like(ts), ts])
        (w0, dw), *_ = np.linalg.lstsq(A, ws, rcond=None)     # qdot_B(t) ~ w0 + dw (t - t_k)
        (q0, _), *_ = np.linalg.lstsq(A, qs - 0.5 * dw * ts**2, rcond=None)
        pred = getattr(self.law, "predict", None)
        if len(rest) >= 20 and abs(w0) > 1e-3 and hasattr(pred, "beta"):
            beta = float(np.clip(-dw / w0, 0.0, 2.0))
            pred.beta = 0.7 * pred.beta + 0.3 * beta
        return float(q0), float(w0)

    def _hold_driving(self, t, q, v):
        h = self.cfg.period
        qd = self.q_desired
        q_r = qd[self.active].copy()
        v_r = np.zeros(len(self.active))
        x0, v0 = self._driving_ref(t)
        x1, v1 = self._driving_ref(t + h)
        k = int(np.where(self.active == self.nz)[0][0])
        q_r[k] += x0
        v_r[k] = v0
        a_m = np.zeros(len(self.active))
        a_m[k] = (v1 - v0) / h
        return self.pfl.torque(q, v, self.active, self.passive, q_r, v_r, a_m)


class _Hold(Profile):
    def __init__(self, q: np.ndarray) -> None:
        self.q = q
        self.t0, self.t1 = 0.0, float("inf")

    def sample(self, t):
        return self.q.copy(), 0 * self.q, 0 * self.q
