"""State estimation for the controller: a Kalman filter on the model's own prediction.

Raw noisy (q, qdot) fed to the sampled PFL are amplified into torque noise: with 1e-5 rad/s
on qdot the held actuated joints jitter at ~4e-5 rad/s and, through the coupling
(a2bar / M_BB ~ 2.6 on the PUMA), the free link at ~1e-4 rad/s -- twice the landing goal.
The filter predicts each sample with the model's forward dynamics under the torque the
controller held (zero on a joint known to have failed), then corrects with the measurement
through a steady-state Kalman gain per joint.  With no sensor noise configured it is the
identity, so exact-model runs are unchanged bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .plant import rk4_hold
from .robot import Robot


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    position_std: float = 0.0     # sensor noise on q the filter assumes [rad]
    velocity_std: float = 0.0     # ... on qdot [rad/s]
    accel_std: float = 1e-4       # the model's acceleration error at rest [rad/s^2] ...
    accel_relative: float = 0.2   # ... plus this fraction of the predicted acceleration

    @property
    def enabled(self) -> bool:
        return self.position_std > 0 or self.velocity_std > 0


class JointStateEstimator:
    """``update(q_m, v_m, tau_held) -> (q, v)`` once per control sample.

    Per joint a Kalman filter on x = (q, qdot): the prediction is the model's (all joints
    coupled, one RK4 step under the held torque), the covariance that of a double integrator
    driven by an acceleration error of std accel_std + accel_relative |a_predicted| -- a
    model off by 20 % in its masses is off by about 20 % in its accelerations, and at rest by
    almost nothing, so the filter smooths hard when the arm holds still (where the landing is
    judged) and follows the measurement while it moves.
    """

    def __init__(self, robot: Robot, period: float, cfg: EstimatorConfig) -> None:
        self.robot, self.h, self.cfg = robot, period, cfg
        n = robot.nv
        self.q: np.ndarray | None = None
        self.v: np.ndarray | None = None
        self.P = np.zeros((n, 2, 2))
        # a noise-free sensor is trusted fully: a tiny variance keeps the algebra regular
        self.r_q = max(cfg.position_std, 1e-12) ** 2
        self.r_v = max(cfg.velocity_std, 1e-12) ** 2
        self.free = np.zeros(n, dtype=bool)   # joints that deliver no torque

    @property
    def enabled(self) -> bool:
        return self.cfg.enabled

    def mark_free(self, joint: int) -> None:
        self.free[joint] = True

    def update(self, q_m: np.ndarray, v_m: np.ndarray,
               tau_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q_m = np.asarray(q_m, dtype=float)
        v_m = np.asarray(v_m, dtype=float)
        if not self.cfg.enabled:
            return q_m, v_m
        if self.q is None:
            self.q, self.v = q_m.copy(), v_m.copy()
            self.P[:, 0, 0], self.P[:, 1, 1] = self.r_q, self.r_v
            return self.q.copy(), self.v.copy()
        h, cfg = self.h, self.cfg
        lim = self.robot.effort_limit
        tau = np.where(self.free, 0.0, np.clip(np.asarray(tau_held, dtype=float), -lim, lim))
        q_p, v_p = rk4_hold(self.robot, self.q, self.v, tau, h, 1)
        sa = cfg.accel_std + cfg.accel_relative * np.abs(v_p - self.v) / h
        # P <- F P F^T + G G^T sa^2, F = [[1, h], [0, 1]], G = [h^2/2, h]
        P = self.P
        p00, p01, p11 = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
        q2 = sa * sa
        a00 = p00 + 2 * h * p01 + h * h * p11 + 0.25 * h**4 * q2
        a01 = p01 + h * p11 + 0.5 * h**3 * q2
        a11 = p11 + h * h * q2
        # K = P (P + R)^-1, both measured
        s00, s11 = a00 + self.r_q, a11 + self.r_v
        det = s00 * s11 - a01 * a01
        k00 = (a00 * s11 - a01 * a01) / det
        k01 = (a01 * s00 - a00 * a01) / det
        k10 = (a01 * s11 - a11 * a01) / det
        k11 = (a11 * s00 - a01 * a01) / det
        eq, ev = q_m - q_p, v_m - v_p
        self.q = q_p + k00 * eq + k01 * ev
        self.v = v_p + k10 * eq + k11 * ev
        # P <- (I - K) P
        P[:, 0, 0] = (1 - k00) * a00 - k01 * a01
        P[:, 0, 1] = P[:, 1, 0] = (1 - k00) * a01 - k01 * a11
        P[:, 1, 1] = -k10 * a01 + (1 - k11) * a11
        return self.q.copy(), self.v.copy()
