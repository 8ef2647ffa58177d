"""State estimation for the controller: a Kalman filter on the model's own prediction.

Raw noisy (q, qdot) fed to the sampled PFL are amplified into torque noise: with 1e-5 rad/s
on qdot the held actuated joints jitter at ~4e-5 rad/s and, through the coupling
(a2bar / M_BB ~ 2.6 on the PUMA), the free link at ~1e-4 rad/s -- twice the landing goal.
The filter predicts each sample with the model's forward dynamics under the torque the
controller held (zero on a joint known to have failed), then corrects with the measurement:
joint by joint (JointStateEstimator) or, by default, over the whole arm with the covariance
carried through the model's linearised dynamics and the process noise learnt from the
innovations (CoupledJointStateEstimator).  With no sensor noise configured it is the
identity, so exact-model runs are unchanged bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from .hold_prediction import rk4_hold
from .params import default
from .robot import Robot


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    position_std: float = 0.0     # sensor noise on q the filter assumes [rad]
    velocity_std: float = 0.0     # ... on qdot [rad/s]
    # the model's acceleration error at rest [rad/s^2] ...
    accel_std: float = default("estimator.accel_std")
    # ... plus this fraction of the predicted acceleration
    accel_relative: float = default("estimator.accel_relative")
    quantization: float = 0.0     # the encoder's resolution [rad] (0: not rounded)
    # one filter over all joints (CoupledJointStateEstimator)
    coupled: bool = default("estimator.coupled")
    # the coupled filter scales each joint's acceleration error by s in [adapt_min, 1],
    # learnt from its innovations (1: not adapted); ... over about this time [s]
    adapt_min: float = default("estimator.adapt_min")
    adapt_time: float = 1.0
    # the controller's estimate of what its model leaves out (its disturbance observer),
    # low-passed over this time [s], taken into the prediction (0: not): with model error the
    # prediction is otherwise off by M^-1 d, seconds of it on a held arm
    disturbance_time: float = default("estimator.disturbance_time")

    @property
    def enabled(self) -> bool:
        return self.position_std > 0 or self.velocity_std > 0 or self.quantization > 0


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
        self.disturbance: np.ndarray | None = None   # low-passed (disturbance_time)

    @property
    def enabled(self) -> bool:
        return self.cfg.enabled

    def mark_free(self, joint: int) -> None:
        self.free[joint] = True

    def observe_disturbance(self, d: np.ndarray | None) -> None:
        """The controller's disturbance estimate (M q'' + n = tau + d) at this sample; the
        prediction adds its low-pass on the joints that deliver torque (a free joint's
        estimate is the noisiest and its torque is zero by the failure's definition)."""
        tc = self.cfg.disturbance_time
        if tc <= 0 or d is None:
            return
        if self.disturbance is None:
            self.disturbance = np.array(d, dtype=float)
        else:
            self.disturbance += min(self.h / tc, 1.0) * (d - self.disturbance)

    def _predict(self, tau_held: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau, q, qdot): the torque the arm got (clamped to the limits, zero on a free
        joint) plus what the model leaves out (observe_disturbance, if asked), and the
        model's state one sample on under it."""
        lim = self.robot.effort_limit
        tau = np.where(self.free, 0.0, np.clip(np.asarray(tau_held, dtype=float), -lim, lim))
        if self.disturbance is not None:
            tau = tau + np.where(self.free, 0.0, self.disturbance)
        q_p, v_p = rk4_hold(self.robot, self.q, self.v, tau, self.h, 1)
        return tau, q_p, v_p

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
        _, q_p, v_p = self._predict(tau_held)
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


class CoupledJointStateEstimator(JointStateEstimator):
    """The same filter over all joints at once: x = (q, qdot) of the whole arm, its covariance
    propagated with the model's linearised dynamics (pinocchio's ABA derivatives).

    The joint-by-joint filter cannot see that a held joint's position error is a gravity
    torque on the others: on the PUMA's free wrist link dg_B/dq_A / M_BB is ~40 rad/s^2 per
    rad, so a held joint known only to 7e-6 rad (a 2 pi / 2^18 encoder's rounding) makes the
    free link's predicted acceleration ~3e-4 rad/s^2 wrong.  Coupled, the free link's motion
    corrects the held joints' positions and the other way round.  Each joint's process noise
    is scaled by s in [adapt_min, 1], learnt from its innovations (:meth:`_adapt`).

    A rounded reading (``quantization``) is used as what it is: the truth lies within half a
    step of it.  A prediction inside that cell is kept (the reading says nothing more); one
    outside is moved to the cell's edge.
    """

    def __init__(self, robot: Robot, period: float, cfg: EstimatorConfig) -> None:
        # its own pinocchio data: the ABA derivatives must not overwrite the controller's
        super().__init__(robot.with_own_data(), period, cfg)
        n = robot.nv
        self.P = np.zeros((2 * n, 2 * n))
        self._G = np.vstack([0.5 * period**2 * np.eye(n), period * np.eye(n)])
        self.scale = np.ones(n)            # s per joint (see EstimatorConfig.adapt_min)
        self._I = np.eye(2 * n)
        self._A = np.zeros((2 * n, 2 * n))
        self._A[:n, n:] = np.eye(n)
        self._R = np.diag(np.r_[np.full(n, self.r_q), np.full(n, self.r_v)])

    def update(self, q_m: np.ndarray, v_m: np.ndarray,
               tau_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q_m = np.asarray(q_m, dtype=float)
        v_m = np.asarray(v_m, dtype=float)
        cfg = self.cfg
        if not cfg.enabled:
            return q_m, v_m
        n, h = self.robot.nv, self.h
        if self.q is None:
            self.q, self.v = q_m.copy(), v_m.copy()
            # a first differenced reading has no predecessor: the sim reports the velocity it
            # starts from, good to about a step per sample
            r_v0 = (cfg.quantization / h) ** 2 if cfg.quantization > 0 else self.r_v
            self.P = np.diag(np.r_[np.full(n, self.r_q), np.full(n, r_v0)])
            return self.q.copy(), self.v.copy()
        tau, q_p, v_p = self._predict(tau_held)
        sa = self.scale * (cfg.accel_std + cfg.accel_relative * np.abs(v_p - self.v) / h)
        model, data = self.robot.model, self.robot.data
        pin.computeABADerivatives(model, data, self.q, self.v, tau)
        A = self._A
        A[n:, :n], A[n:, n:] = data.ddq_dq, data.ddq_dv
        hA = h * A
        F = self._I + hA + 0.5 * hA @ hA
        G = self._G
        P = F @ self.P @ F.T + (G * (sa * sa)) @ G.T
        eq, ev = q_m - q_p, v_m - v_p
        x_p = np.concatenate((q_p, v_p))
        if cfg.quantization > 0:
            half = 0.5 * cfg.quantization
            eq = eq - np.clip(eq, -half, half)
            use_q = eq != 0.0
            idx = np.flatnonzero(use_q)        # no velocity measured (differenced)
            if idx.size:
                y = eq[use_q]
                S = P[np.ix_(idx, idx)]
                S[np.diag_indices_from(S)] += (QUANTIZED_EDGE_STD * cfg.quantization) ** 2
                PHt = P[:, idx]
                K = np.linalg.solve(S, PHt.T).T
                x_p = x_p + K @ y
                P = P - K @ PHt.T
                P = 0.5 * (P + P.T)
        else:
            # both q and qdot measured on every joint: H = I
            y = np.concatenate((eq, ev))
            S = P + self._R
            if cfg.adapt_min < 1.0:
                self._adapt(y * y / np.diag(S))
            K = np.linalg.solve(S, P).T       # P S^-1 (S, P symmetric)
            x_p = x_p + K @ y
            P = P - K @ P
            P = 0.5 * (P + P.T)
        self.P = P
        self.q, self.v = x_p[:n], x_p[n:]
        return self.q.copy(), self.v.copy()

    def _adapt(self, nis: np.ndarray) -> None:
        """Covariance matching, joint by joint: a mean normalised innovation y^2 / S above
        ADAPT_TARGET says the model predicts worse than assumed (s up), below it better (s
        down); an exact model ends at adapt_min within ~5 s.  Learnt, not set: a process
        noise small enough for an exact model loses phase 2 under model error, one large
        enough for model error smooths an exact model too little.  The floor (adapt_min) sets
        how hard an exact model smooths a held arm, and with it how stiff the held joints'
        feedback may be (control.hold_pole).  The evidence: docs/tuning.md."""
        cfg = self.cfg
        mean_nis = np.minimum(nis, 10.0).reshape(2, -1).mean(axis=0)   # (q, qdot) per joint
        rate = self.h / cfg.adapt_time
        log_s = np.log(self.scale) + rate * (mean_nis - ADAPT_TARGET)
        self.scale = np.clip(np.exp(log_s), cfg.adapt_min, 1.0)


# the mean normalised innovation the adaptation holds (1 is a consistent filter, which an
# exact model leaves anywhere between adapt_min and 1: its innovations are the sensors')
ADAPT_TARGET = 1.5
# the std [quantization steps] of a prediction moved to its cell's edge: close to a hard edge
QUANTIZED_EDGE_STD = 0.1


def joint_state_estimator(robot: Robot, period: float, cfg: EstimatorConfig
                          ) -> JointStateEstimator:
    """The filter ``cfg`` asks for."""
    cls = CoupledJointStateEstimator if cfg.coupled else JointStateEstimator
    return cls(robot, period, cfg)
