"""Sampled-data computed torque / collocated partial feedback linearisation (phases 1 and 2).

The paper's reduced-order model (eqs. 12-16) with Pi_A = I is exactly collocated partial
feedback linearisation (errata): choose qA_ddot, take qB_ddot from the passive row of eq. 2,
and tau_A from the active rows; tau_B = 0.  Under a 10 ms zero-order hold a continuous law
drifts (~1e-4 rad at T1), so each step is predicted with the model over the held interval
and the torque corrected so the mean acceleration of the actuated joints is the one asked.
"""

from __future__ import annotations

import numpy as np

from .hold_prediction import rk4_hold
from .robot import Robot


_IX: dict[tuple, tuple] = {}


def _index_key(idx: np.ndarray) -> bytes:
    """A joint index set as a dict key (a tuple of ints cost ~5 us per call)."""
    return np.asarray(idx, dtype=np.intp).tobytes()


_LAST_BLOCKS: tuple = (None, None, None)   # (active, passive, blocks) of the last call


def _blocks(active: np.ndarray, passive: np.ndarray) -> tuple:
    """np.ix_ index grids of the AA, AB, BA, BB blocks, cached (np.ix_ costs ~20 us); the
    controller passes the same two arrays every sample (held here, so their ids stay theirs;
    it replaces them, never writes into them)."""
    global _LAST_BLOCKS
    last_a, last_p, blocks = _LAST_BLOCKS
    if active is last_a and passive is last_p:
        return blocks
    key = (_index_key(active), _index_key(passive))
    out = _IX.get(key)
    if out is None:
        out = _IX[key] = (np.ix_(active, active), np.ix_(active, passive),
                          np.ix_(passive, active), np.ix_(passive, passive))
    _LAST_BLOCKS = (active, passive, out)
    return out


def pfl_torque(robot: Robot, q: np.ndarray, v: np.ndarray, a_A: np.ndarray,
               active: np.ndarray, passive: np.ndarray,
               disturbance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reduced-order inverse dynamics (eqs. 14-16 with Pi_A = I): tau with tau_B = 0.

    ``disturbance``: an estimate d of what the model leaves out (M q'' + n = tau + d), taken
    off n in every row -- the actuated rows' torque and the passive row's prediction.
    Returns (tau, S) where S = D_AA - D_AB D_BB^-1 D_BA maps a change of tau_A to qA_ddot.
    """
    M = robot.mass_matrix(q)
    n = robot.nle(q, v)
    if disturbance is not None:
        n = n - disturbance
    tau = np.zeros(robot.nv)
    aa, ab, ba, bb = _blocks(active, passive)
    if passive.size == 0:
        tau[active] = M[aa] @ a_A + n[active]
        return tau, M[aa]
    M_AA = M[aa]
    M_AB = M[ab]
    M_BA = M[ba]
    M_BB = M[bb]
    if passive.size == 1:                # one free joint: a division, not two LAPACK calls
        inv_BB = 1.0 / M_BB[0, 0]
        a_B = -inv_BB * (M_BA @ a_A + n[passive])               # passive row of eq. 2
        S = M_AA - inv_BB * (M_AB @ M_BA)
    else:
        a_B = -np.linalg.solve(M_BB, M_BA @ a_A + n[passive])
        S = M_AA - M_AB @ np.linalg.solve(M_BB, M_BA)
    tau[active] = M_AA @ a_A + M_AB @ a_B + n[active]
    return tau, S


def discrete_gains(period: float, pole: float) -> tuple[float, float]:
    """State feedback for the ZOH double integrator placing both poles at z = pole."""
    k1 = (1 - pole) ** 2 / period**2
    k2 = (2 * (1 - pole) - 0.5 * (1 - pole) ** 2) / period
    return k1, k2


class SampledPFL:
    """One control step: reference + discrete feedback -> held torque, model-predicted."""

    def __init__(self, robot: Robot, period: float, pole: float = 0.5,
                 predict_substeps: int = 2, corrections: int = 1,
                 integral_time: float = 0.0) -> None:
        if period <= 0:
            raise ValueError("control.period must be > 0")
        self.robot = robot
        self.period = period
        self.pole = pole
        self.k1, self.k2 = discrete_gains(period, pole)
        self.predict_substeps = predict_substeps
        self.corrections = corrections
        # slow integral action: a model that is off (masses +-10 %) leaves a steady error on
        # the held joints, which tilts the free joint's axis and lets gravity act on it
        self.integral_time = integral_time
        self.ki = self.k1 / integral_time if integral_time > 0 else 0.0
        self._integral: np.ndarray | None = None
        self._last_step: np.ndarray | None = None
        self._active_key: bytes | None = None
        self._active_ref: np.ndarray | None = None

    def unwind(self, saturated: np.ndarray) -> None:
        """Take back the last step's integration on the active joints whose torque the
        actuators could not give (``saturated``, over the active joints): an integral that
        keeps growing against a limit only overshoots once the limit lets go."""
        if self.ki and self._integral is not None and self._last_step is not None:
            self._integral = self._integral - np.where(saturated, self._last_step, 0.0)
            self._last_step = None

    def set_pole(self, pole: float) -> None:
        """New feedback gains; the integral's torque carries over unchanged (no step)."""
        k1, k2 = discrete_gains(self.period, pole)
        ki = k1 / self.integral_time if self.integral_time > 0 else 0.0
        if self._integral is not None and ki:
            self._integral = self._integral * (self.ki / ki)
        self.pole, self.k1, self.k2, self.ki = pole, k1, k2, ki

    def torque(self, q: np.ndarray, v: np.ndarray, active: np.ndarray, passive: np.ndarray,
               q_ref: np.ndarray, v_ref: np.ndarray, a_ref_mean: np.ndarray,
               disturbance: np.ndarray | None = None) -> np.ndarray:
        """tau (n,) with tau[passive] = 0; references are for the active joints only.
        ``disturbance``: see :func:`pfl_torque` (the model's prediction includes it)."""
        e = q[active] - q_ref
        de = v[active] - v_ref
        a_A = a_ref_mean - self.k1 * e - self.k2 * de
        if self.ki:
            if active is not self._active_ref:     # (the same array: the same joints)
                key = _index_key(active)
                if key != self._active_key:
                    self._active_key, self._integral = key, np.zeros(len(active))
                self._active_ref = active
            # integrate only where the reference rests (a held joint), never while tracking
            resting = (np.abs(v_ref) < 1e-12) & (np.abs(a_ref_mean) < 1e-12)
            self._last_step = np.where(resting, e * self.period, 0.0)
            self._integral = self._integral + self._last_step
            a_A = a_A - self.ki * np.where(resting, self._integral, 0.0)
        tau, S = pfl_torque(self.robot, q, v, a_A, active, passive, disturbance)
        for _ in range(self.corrections):
            held = tau if disturbance is None else tau + disturbance
            _, v_next = rk4_hold(self.robot, q, v, held, self.period, self.predict_substeps)
            a_got = (v_next[active] - v[active]) / self.period
            tau[active] += S @ (a_A - a_got)
        return tau
