"""Phase 2 (Section 4.3): drive joint i_nz cyclically so the coupling walks q_B to q_B^d.

* :func:`coupling_constants` - Appendix II's a2bar, a3bar, qB_offset, identified exactly
  from the inertia matrix (M_{nz,B} = a3bar + a2bar cos(qB + qB_offset)), with the
  Appendix II geometric formula (masses restored) as a cross-check.
* :func:`eq32_delta` - the paper's one-cycle velocity change (eqs. 18 / 32).
* :func:`cycle_map_2r` - the true one-cycle map of the 2R reduction, integrated.
* :class:`PaperLaw` - eqs. 17-23 as written (eq. 22 made dimensionally right).
* :class:`PredictiveLaw` - predicts each cycle with the one-cycle map, coasts between
  cycles, and solves the braking cycle (start time and peak velocity) to land on (q_B^d, 0).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .profiles import CYCLE_PATTERN, Phase2Segment, cyclic_profile
from .robot import Robot, wrap_angle


@dataclasses.dataclass(frozen=True)
class Coupling:
    """The 2R reduction of phase 2 about q^d (Appendix I-II)."""

    a2bar: float
    a3bar: float          # from the fit of M_{nz,B}
    m_bb: float           # M_BB at q^d: equals a3bar when both axes are vertical
    qB_offset: float      # qbar_B = q_B + qB_offset (eq. 19)
    a2bar_geometric: float  # eq. 33 with the masses restored
    fit_residual: float

    @property
    def ratio(self) -> float:
        return self.a2bar / self.m_bb if self.m_bb > 0 else 0.0

    @property
    def sign(self) -> float:
        """+1 when the free and driving axes point the same way, -1 when opposite."""
        return 1.0 if self.a3bar >= 0 else -1.0

    def passive_accel(self, qB: float, v1: float, a1: float) -> float:
        """qB_ddot from the passive row (eq. 27) while the driver moves at v1, a1.

        M_{nz,B} = a3bar + a2bar cos(qbar); the q_B-dependent part of M_{nz,nz} is
        2 sign a2bar cos(qbar), whose half-derivative is the Coriolis term.
        """
        qb = qB + self.qB_offset
        return -((self.a3bar + self.a2bar * math.cos(qb)) * a1
                 + self.sign * self.a2bar * math.sin(qb) * v1 * v1) / self.m_bb

    def authority(self, qB: float, T: float) -> float:
        """Small-velocity one-cycle gain: dqdot_B ~ authority * v^2.

        Parallel axes: the errata's closed form (b^2/3) sin cos T; otherwise measured on the
        integrated one-cycle map.
        """
        if self.sign > 0:
            qb = qB + self.qB_offset
            b = self.ratio
            return (b * b / 3.0) * math.sin(qb) * math.cos(qb) * T
        v = 0.05
        return cycle_map_2r(self, qB, 0.0, v, T)[1] / (v * v)


def coupling_constants(robot: Robot, q_d: np.ndarray, B: int, nz: int,
                       samples: int = 24) -> Coupling:
    """Identify a2bar, a3bar, qB_offset from M(q) along q_B at q^d; cross-check eq. 33."""
    th = np.linspace(-math.pi, math.pi, samples, endpoint=False)
    m = []
    for x in th:
        q = q_d.copy()
        q[B] = x
        m.append(robot.mass_matrix(q)[nz, B])
    m = np.array(m)
    A = np.column_stack([np.ones_like(th), np.cos(th), np.sin(th)])
    (c0, c1, s1), *_ = np.linalg.lstsq(A, m, rcond=None)
    fit_res = float(np.max(np.abs(A @ np.array([c0, c1, s1]) - m)))
    a2 = math.hypot(c1, s1)
    offset = math.atan2(-s1, c1)  # c1 cos x + s1 sin x = a2 cos(x + offset)
    m_bb = float(robot.mass_matrix(q_d)[B, B])
    # Appendix II: l_A = distance between the axes, l_B = distance of the composite COM of
    # links B..n from the free axis, a2bar = l_A l_B sum m_j (the paper's sum lacks masses).
    model, data = robot.model, robot.data
    import pinocchio as pin
    pin.forwardKinematics(model, data, q_d)
    pin.centerOfMass(model, data, q_d, False)
    axis_B = data.oMi[B + 1]
    axis_nz = data.oMi[nz + 1]
    z = axis_B.rotation[:, 2]
    mass = 0.0
    mc = np.zeros(3)
    for j in range(B + 1, robot.nv + 1):
        Y = model.inertias[j]
        mass += Y.mass
        mc += Y.mass * data.oMi[j].act(Y.lever)
    com = mc / mass if mass > 0 else axis_B.translation
    def perp(p, o):
        d = p - o
        return float(np.linalg.norm(d - (d @ z) * z))
    l_A = perp(axis_B.translation, axis_nz.translation)
    l_B = perp(com, axis_B.translation)
    return Coupling(a2bar=a2, a3bar=float(c0), m_bb=m_bb, qB_offset=float(offset),
                    a2bar_geometric=l_A * l_B * mass, fit_residual=fit_res)


def eq32_delta(coupling: Coupling, qB: float, v_max: float, T: float) -> float:
    """Paper eq. 18/32: dqdot_B = a2/(4 a3) sin(qbar) v^2 T (a2/a3 cos(qbar) - 1/3)."""
    qb = qB + coupling.qB_offset
    b = coupling.ratio
    return (b / 4.0) * math.sin(qb) * v_max**2 * T * (b * math.cos(qb) - 1.0 / 3.0)


def _drive(s: float, v_max: float, T: float) -> tuple[float, float]:
    """Driving-joint velocity and acceleration of Fig. 3 at s in [0, T)."""
    seg = T / 8
    k = min(max(int(s / seg), 0), 7)
    a = CYCLE_PATTERN[k] * v_max / seg
    # velocity: triangles; evaluate from the segment start
    v0 = (0.0, v_max, 0.0, -v_max, 0.0, -v_max, 0.0, v_max)[k]
    return v0 + a * (s - k * seg), a


def _rk4_free(f, q: float, w: float, v1: float, a1: float, h: float,
              beta: float = 0.0) -> tuple[float, float]:
    """One RK4 step of the free joint while the driving joint accelerates at a1 from v1.

    beta: an estimated viscous decay of the free joint (qdot_B' += -beta qdot_B).
    """
    v1m = v1 + a1 * h / 2
    v1b = v1 + a1 * h
    k1q, k1w = w, f(q, v1, a1) - beta * w
    k2q = w + h / 2 * k1w
    k2w = f(q + h / 2 * k1q, v1m, a1) - beta * k2q
    k3q = w + h / 2 * k2w
    k3w = f(q + h / 2 * k2q, v1m, a1) - beta * k3q
    k4q = w + h * k3w
    k4w = f(q + h * k3q, v1b, a1) - beta * k4q
    return (q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
            w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w))


def cycle_map_2r(coupling: Coupling, qB: float, wB: float, v_max: float, T: float,
                 substeps: int = 6) -> tuple[float, float]:
    """Integrate the 2R passive row (eq. 27) over one Fig. 3 cycle: (q_B, qdot_B) after T.

    qB_ddot = -[(a3 + a2 cos qbar) q1_ddot + a2 sin qbar q1_dot^2] / a3 (Coupling.passive_accel),
    RK4 per segment.
    """
    seg = T / 8
    h = seg / substeps
    q, w = qB, wB
    f = coupling.passive_accel

    for k in range(8):
        a1 = CYCLE_PATTERN[k] * v_max / seg
        v1_0 = (0.0, v_max, 0.0, -v_max, 0.0, -v_max, 0.0, v_max)[k]
        for i in range(substeps):
            q, w = _rk4_free(f, q, w, v1_0 + a1 * i * h, a1, h)
    return q, w


@dataclasses.dataclass
class Phase2Config:
    T: float = 1.0
    w1: float = 2.0
    w2: float = 1.0
    epsilon: float = 1e-3
    v_max: float = 1.5              # limit on the driving joint's peak velocity [rad/s]
    approach_velocity: float = 0.4   # free-joint speed of the final approach [rad/s]
    tol_q: float = 5e-4              # landed: |q_B - q_B^d| [rad]
    tol_w: float = 2e-5              # landed: |qdot_B| [rad/s]


class Phase2Law:
    """Decides the next phase-2 segments at a cycle boundary (driving joint at rest)."""

    name = "base"

    def __init__(self, coupling: Coupling, qB_d: float, cfg: Phase2Config) -> None:
        self.c = coupling
        self.qB_d = qB_d
        self.cfg = cfg
        self.landed = False

    def decide(self, t: float, qB: float, wB: float) -> list[Phase2Segment]:
        raise NotImplementedError


class PaperLaw(Phase2Law):
    """Eqs. 17-23 with back-to-back cycles; v = 0 (coast a cycle) when eq. 18's sign forbids.

    Eq. 22 is used as dqbar = qdot T + dqdot T / 2 (the paper's T^2 is dimensionally wrong;
    with T = 1 s both agree).  The angle error of eq. 20 is wrapped to (-pi, pi].
    """

    name = "paper"

    def decide(self, t, qB, wB):
        cfg = self.cfg
        T = cfg.T
        e1 = float(wrap_angle(self.qB_d - qB))          # qbar^d - qbar
        e2 = 0.0 - wB
        beta = -0.5 * cfg.w1 * e1 * T - cfg.w2 * e2 + 0.5 * cfg.w1 * wB * T * T
        alpha = 0.5 * (0.25 * cfg.w1 * T * T + cfg.w2)
        d_w = -beta / (2 * alpha)                        # eq. 23
        unit = eq32_delta(self.c, qB, 1.0, T)           # eq. 18 per unit v^2
        v2 = d_w / unit if abs(unit) > 1e-15 else -1.0
        v = math.sqrt(min(v2, cfg.v_max**2)) if v2 > 0 else 0.0
        return [Phase2Segment(t, T, v, "cycle" if v > 0 else "coast")]


class SampledCyclePredictor:
    """Exact one-cycle map of the 2R reduction *as the sampled controller will drive it*.

    The driving joint does not follow Fig. 3 exactly: the ZOH controller realises a constant
    acceleration per sample, a_k = mean ref accel - k1 e_k - k2 de_k, and a cycle that starts
    between samples is seen one sample late.  Simulating that discrete drive (and the 2R
    passive row, eq. 27, under it) removes the ~1% bias of the continuous-profile map.
    """

    def __init__(self, coupling: Coupling, T: float, period: float, k1: float, k2: float,
                 substeps: int = 2) -> None:
        self.c, self.T, self.h, self.k1, self.k2 = coupling, T, period, k1, k2
        self.substeps = substeps
        self.beta = 0.0   # viscous decay of the free joint, estimated on line from coasts
        self.gain = 1.0   # measured / modelled coupling, estimated on line from each cycle

    def _coast(self, q: float, w: float, t: float) -> tuple[float, float]:
        if self.beta <= 1e-9:
            return q + w * t, w
        e = math.exp(-self.beta * t)
        return q + w * (1 - e) / self.beta, w * e

    def __call__(self, qB: float, wB: float, v: float, tau: float = 0.0):
        """State (q_B, qdot_B) at the first sample >= tau + T after a decision at sample 0."""
        h, T = self.h, self.T
        k_start = int(math.floor(tau / h + 1e-9))
        n_end = int(math.ceil((tau + T) / h - 1e-9))
        q, w = self._coast(qB, wB, k_start * h)             # coast: no coupling torque
        if v == 0.0:
            return self._coast(qB, wB, n_end * h)
        x = xd = 0.0                                         # drive displacement from q^d
        m = self.substeps
        hs = h / m

        def ref(t):
            s = t - tau
            if s <= 0.0 or s >= T:
                return 0.0, 0.0
            xr, vr, _ = cyclic_profile(s, v, T)
            return xr, vr

        f = self.c.passive_accel
        if self.gain != 1.0:
            g, f0 = self.gain, f
            f = lambda q_, v1, a1: g * f0(q_, v1, a1)   # noqa: E731
        xr0, vr0 = ref(k_start * h)
        for k in range(k_start, n_end):
            xr1, vr1 = ref((k + 1) * h)
            a = (vr1 - vr0) / h - self.k1 * (x - xr0) - self.k2 * (xd - vr0)
            for i in range(m):
                q, w = _rk4_free(f, q, w, xd + a * i * hs, a, hs, self.beta)
            x += xd * h + 0.5 * a * h * h
            xd += a * h
            xr0, vr0 = xr1, vr1
        return q, w


class PredictiveLaw(Phase2Law):
    """Land on (q_B^d, 0) with the exact one-cycle map; coast between cycles.

    Each decision (at a cycle boundary, driving joint at rest) measures (q_B, qdot_B) and:
    1. if the free link approaches from the side where the coupling can brake it
       (s_a = -sign of the authority at q_B^d), solves coast time tau and braking peak v
       so that coast + one cycle ends at (q_B^d, 0) -- or, when fast, at an intermediate
       slow creep short of it, so a second, small braking cycle lands with a small error;
    2. otherwise shapes qdot_B toward the approach speed with one cycle where the coupling
       has the needed sign, or coasts (at most one cycle) to where it has.
    A coast never exceeds one cycle: every decision re-measures, so the law is feedback.
    """

    name = "predictive"
    creep_ratio = 8.0     # each braking stage ends at |w| / creep_ratio (>= w_creep)

    def __init__(self, coupling, qB_d, cfg, predictor=None):
        super().__init__(coupling, qB_d, cfg)
        self._pending: tuple[float, float] | None = None   # (coast, predicted) qdot_B
        self.predict = predictor or (lambda q, w, v, tau=0.0: _continuous(coupling, cfg.T, q, w, v, tau))
        k_d = coupling.authority(qB_d, cfg.T)
        self.s_a = -1.0 if k_d > 0 else 1.0              # approach direction that can brake
        self.k_d = k_d
        brake = abs(k_d) * cfg.v_max**2
        self.w_app = min(cfg.approach_velocity, 0.6 * brake) if brake > 0 else 0.0
        self.w_creep = max(self.w_app / 100.0, 20 * cfg.tol_w)

    # ---------------------------------------------------------------- helpers
    def _target_ahead(self, qB: float, wB: float, margin: float = 0.0) -> float:
        """The copy of q_B^d (mod 2 pi) ahead of q_B in the direction of motion."""
        d = float(wrap_angle(self.qB_d - qB)) - math.copysign(margin, wB)
        if d * wB < 0:
            d += 2 * math.pi * math.copysign(1.0, wB)
        return qB + d

    def solve_landing(self, qB: float, wB: float, target: float, w_end: float = 0.0):
        """(tau, v) with predict(qB, wB, v, tau) = (target, w_end), or None."""
        T = self.cfg.T
        if wB == 0.0 or (w_end - wB) * wB >= 0:
            return None
        q_mid = target - (wB + w_end) * T / 4
        k = self.c.authority(q_mid, T)
        if k * (w_end - wB) <= 0:
            return None
        u = (w_end - wB) / k                                 # v^2
        tau = max((target - (wB + w_end) * T / 2 - qB) / wB, 0.0)

        # The sampled map is continuous but kinked in tau (the cycle's phase against the
        # 10 ms grid), so a 2-D Newton with a local slope hunts.  Instead: for each tau
        # solve v (smooth, 1-D) for the end velocity, then find tau by secant/bisection.
        vmax2 = self.cfg.v_max**2

        def u_for(tau_: float, u0: float) -> float | None:
            u_ = u0
            for _ in range(20):
                w1 = self.predict(qB, wB, math.sqrt(u_), tau_)[1] - w_end
                if abs(w1) < 1e-11:
                    return u_
                du = max(1e-9, 1e-5 * u_)
                slope = (self.predict(qB, wB, math.sqrt(u_ + du), tau_)[1] - w_end - w1) / du
                if slope == 0 or not math.isfinite(slope):
                    return None
                u_ = u_ - w1 / slope
                if not (0 < u_ < 4 * vmax2):
                    return None
            return u_ if abs(w1) < 1e-9 else None

        def g(tau_: float):
            u_ = u_for(tau_, g.u)
            if u_ is None:
                return None, None
            g.u = u_
            return self.predict(qB, wB, math.sqrt(u_), tau_)[0] - target, u_
        g.u = u

        t0, (g0, _) = tau, g(tau)
        if g0 is None:
            return None
        t1 = max(tau + 0.05 * T, 0.0) if tau == 0.0 else tau - 0.05 * T
        g1, u1 = g(t1)
        if g1 is None:
            return None
        lo = hi = None
        for _ in range(40):
            if abs(g1) < 1e-9:
                break
            if g0 * g1 < 0:
                lo, hi = (t0, t1) if g0 < 0 else (t1, t0)
            t2 = t1 - g1 * (t1 - t0) / (g1 - g0) if g1 != g0 else t1 + 0.01
            if lo is not None and not (min(lo, hi) < t2 < max(lo, hi)):
                t2 = 0.5 * (lo + hi)                       # bisection when secant leaves
            t2 = min(max(t2, -0.5 * T), t0 + 20 * T)
            g2, u2 = g(t2)
            if g2 is None:
                return None
            t0, g0, t1, g1, u1 = t1, g1, t2, g2, u2
        if abs(g1) > 1e-7:
            # secant lost (a kink, or a far start): bracket on a coarse grid, then bisect
            grid = np.linspace(0.0, max(tau * 1.5, 2 * T), 24)
            vals = []
            for tg in grid:
                gv, uv = g(float(tg))
                vals.append((float(tg), gv, uv))
            br = [(a, b) for a, b in zip(vals, vals[1:])
                  if a[1] is not None and b[1] is not None and a[1] * b[1] <= 0]
            if not br:
                return None
            (ta, ga, _), (tb, _, ub) = br[0]
            for _ in range(50):
                tm = 0.5 * (ta + tb)
                g.u = ub
                gm, um = g(tm)
                if gm is None:
                    return None
                if abs(gm) < 1e-9:
                    break
                if ga * gm < 0:
                    tb, ub = tm, um
                else:
                    ta, ga = tm, gm
            if abs(gm) > 1e-7:
                return None
            t1, u1 = tm, um
        tau, u = t1, u1
        if tau < -1e-9 or u > self.cfg.v_max**2 * (1 + 1e-9):
            return None
        return max(tau, 0.0), math.sqrt(u)

    def solve_velocity(self, qB: float, wB: float, w_goal: float) -> float | None:
        """Peak v of one cycle that brings qdot_B closest to w_goal; None if none helps.

        A coarse search over v first (at high |qdot_B| the link turns through regions of
        both signs within one cycle, so the map is not monotone in v), then Newton on v^2.
        """
        vmax2 = self.cfg.v_max**2
        err0 = abs(wB - w_goal)
        best_u, best_err = 0.0, err0
        # a linear grid in v for large changes, a geometric one in v^2 for the small
        # touch-ups near the target (one step of the linear grid can overshoot them)
        grid = [vmax2 * (i / 12) ** 2 for i in range(1, 13)]
        grid += [vmax2 / 144 * 0.25**i for i in range(1, 8)]
        k = self.c.authority(qB, self.cfg.T)
        if k != 0 and 0 < (w_goal - wB) / k < vmax2:
            grid.append((w_goal - wB) / k)
        for u in grid:
            e = abs(self.predict(qB, wB, math.sqrt(u))[1] - w_goal)
            if e < best_err:
                best_u, best_err = u, e
        if best_u == 0.0 or best_err > 0.98 * err0:
            return None
        u = best_u
        for _ in range(10):
            w1 = self.predict(qB, wB, math.sqrt(u))[1]
            err = w1 - w_goal
            if abs(err) < 1e-12:
                break
            du = max(1e-8, 1e-3 * u)
            dw = (self.predict(qB, wB, math.sqrt(u + du))[1] - w1) / du
            if dw == 0:
                break
            u_new = min(max(u - err / dw, 1e-12), vmax2)
            if abs(self.predict(qB, wB, math.sqrt(u_new))[1] - w_goal) >= abs(err):
                break
            u = u_new
        return math.sqrt(u)

    def _landing_plan(self, t, qB, wB):
        T = self.cfg.T
        if abs(wB) > 3 * self.w_creep:
            # brake in stages to a slower creep short of the target, so that a model error
            # of a fraction of the braking never reverses the link (it cannot be braked back)
            w_end = math.copysign(max(abs(wB) / self.creep_ratio, self.w_creep), wB)
            margin = 3 * abs(w_end) * T
            sol = self.solve_landing(qB, wB, self._target_ahead(qB, wB, margin), w_end)
        else:
            sol = self.solve_landing(qB, wB, self._target_ahead(qB, wB))
        if sol is None:
            return None
        tau, v = sol
        if tau > 2 * T:  # coast one cycle, re-measure and re-solve (tau then stays > T)
            if abs(wB) < 0.5 * self.w_app and tau > 6 * T:
                return None  # a crawl far from the target: speed up first (shaping)
            return [Phase2Segment(t, T, 0.0, "coast")]
        segs = [Phase2Segment(t, tau, 0.0, "coast")] if tau > 0 else []
        return segs + [Phase2Segment(t + tau, T, v, "landing")]

    # ---------------------------------------------------------------- decision
    def decide(self, t, qB, wB):
        """One decision; first learns the coupling gain from the cycle just driven."""
        self._learn_gain(wB)
        segs = self._decide(t, qB, wB)
        self._pending = None
        drive = [s for s in segs if s.v_max > 0]
        if drive and hasattr(self.predict, "gain"):
            s = drive[0]
            tau = max(s.t0 - t, 0.0)
            self._pending = (self.predict(qB, wB, 0.0, tau)[1],
                             self.predict(qB, wB, s.v_max, tau)[1])
        return segs

    def _learn_gain(self, wB: float) -> None:
        """A model off by some percent of the masses makes every cycle change qdot_B by
        that much more or less than predicted: measure the ratio and use it from then on
        (a filtered, bounded estimate; no change while the predicted effect is small)."""
        pend = self._pending
        if pend is None:
            return
        w_coast, w_pred = pend
        d_pred = w_pred - w_coast
        if abs(d_pred) < 1e-3:
            return
        g_meas = self.predict.gain * (wB - w_coast) / d_pred
        if not math.isfinite(g_meas):
            return
        self.predict.gain = float(np.clip(0.5 * self.predict.gain + 0.5 * g_meas, 0.5, 2.0))

    def _decide(self, t, qB, wB):
        cfg = self.cfg
        T = cfg.T
        err = float(wrap_angle(qB - self.qB_d))
        if abs(err) < cfg.tol_q and abs(wB) < cfg.tol_w:
            self.landed = True
            return [Phase2Segment(t, T, 0.0, "hold")]
        self.landed = False
        if wB * self.s_a > 0 and abs(wB) <= 1.5 * self.w_app + 1e-9:
            plan = self._landing_plan(t, qB, wB)
            if plan is not None:
                return plan
        w_goal = self.s_a * self.w_app
        if wB * self.s_a > 0 and self.w_creep < abs(wB) <= 1.5 * self.w_app + 1e-9:
            # right side but no landing found: coast on (it is re-solved every cycle),
            # unless the link is too fast for one braking cycle near the target
            ahead = abs(self._target_ahead(qB, wB) - qB)
            if ahead > 3 * abs(wB) * T:
                if abs(wB) >= 0.5 * self.w_app:
                    return [Phase2Segment(t, T, 0.0, "coast")]
                # a crawl far from the target: fall through and speed up toward w_app
            else:
                w_goal = 0.5 * wB      # near the target and no landing found: slow down
        if abs(wB) < self.w_creep and abs(err) < 4 * self.w_creep * T:
            if err * self.s_a < 0:
                w_goal = self.s_a * self.w_creep             # touch-up: creep in again
            elif abs(err) < 4 * cfg.tol_q:
                # just past the target: an approach from this side cannot be braked, so
                # stop here (a drift left by the driver's settling under model error)
                w_goal = 0.0
        v = self.solve_velocity(qB, wB, w_goal)
        if v is not None and v > 0:
            return [Phase2Segment(t, T, v, "cycle")]
        if abs(err) < 10 * cfg.tol_q and abs(wB) < 5 * cfg.tol_w:
            # a residual the coupling cannot take out here without a long excursion: it is
            # far inside the task tolerance, so hold rather than undo the landing
            self.landed = True
            return [Phase2Segment(t, T, 0.0, "hold")]
        if abs(wB) < 1e-3 or (abs(wB) < 0.5 * self.w_app
                              and abs(self._target_ahead(qB, wB) - qB) > math.pi):
            # at rest, or crawling away from the target (an overshoot at a creep), where the
            # coupling has the wrong sign: move the way it can push, to where it has the
            # other sign (a crawl toward the target just coasts in)
            k = self.c.authority(qB, T)
            v = self.solve_velocity(qB, wB, math.copysign(self.w_app, k))
            if v is not None and v > 0:
                return [Phase2Segment(t, T, v, "cycle")]
        return [Phase2Segment(t, T, 0.0, "coast")]


def _continuous(coupling: Coupling, T: float, q: float, w: float, v: float, tau: float):
    """Continuous-profile prediction (no sampling): coast tau, then one Fig. 3 cycle."""
    return cycle_map_2r(coupling, q + w * tau, w, v, T)
