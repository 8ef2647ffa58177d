"""The 2R reduction of phase 2 (Section 4.3, Appendix I-II): coupling constants, one-cycle map.

* :func:`coupling_constants` - Appendix II's a2bar, a3bar, qB_offset, identified exactly from
  the inertia matrix (M_{nz,B} = a3bar + a2bar cos(qB + qB_offset)), with the Appendix II
  geometric formula (masses restored) as a cross-check.
* :func:`eq32_delta` - the paper's one-cycle velocity change (eqs. 18 / 32).
* :func:`cycle_map_2r` - the true one-cycle map of the 2R reduction, integrated.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from ..profiles import CYCLE_PATTERN
from ..robot import Robot

# driving-joint velocity at the start of each of Fig. 3's eight segments (per unit peak)
SEGMENT_START_VELOCITY = (0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0)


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

    def accel_fn(self, gain: float = 1.0):
        """:meth:`passive_accel` (times ``gain``) as a closure over its constants: the
        predictor calls it ~800 times per cycle it predicts, and the attribute and property
        lookups were a third of an offline run.  The same arithmetic,
        in the same order, so the same bits."""
        a3, a2, mbb, off, sign = self.a3bar, self.a2bar, self.m_bb, self.qB_offset, self.sign
        cos, sin = math.cos, math.sin
        if gain == 1.0:
            def f(qB: float, v1: float, a1: float) -> float:
                qb = qB + off
                return -((a3 + a2 * cos(qb)) * a1 + sign * a2 * sin(qb) * v1 * v1) / mbb
        else:
            def f(qB: float, v1: float, a1: float) -> float:
                qb = qB + off
                return gain * (-((a3 + a2 * cos(qb)) * a1
                                 + sign * a2 * sin(qb) * v1 * v1) / mbb)
        return f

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


def rk4_free(f, q: float, w: float, v1: float, a1: float, h: float,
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
        v1_0 = SEGMENT_START_VELOCITY[k] * v_max
        for i in range(substeps):
            q, w = rk4_free(f, q, w, v1_0 + a1 * i * h, a1, h)
    return q, w
