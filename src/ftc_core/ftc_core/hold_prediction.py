"""The controller's one-period prediction of its model under a held torque."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robot import Robot


def rk4_hold(robot: Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray, period: float,
             n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """The model's own one-period prediction under a held torque (used by the controller).

    :func:`rk4_step` with q and v apart and pin.aba called directly: the controller runs it
    every sample, and the stacking and the wrapper were a third of its cost.  The same
    arithmetic in the same order, so the same bits."""
    h = period / n_sub
    hh, h6 = 0.5 * h, h / 6
    model, data, aba = robot.model, robot.data, pin.aba
    for _ in range(n_sub):
        # (aba returns its data's buffer: copied where a later call would overwrite it)
        a1 = aba(model, data, q, v, tau).copy()
        v2 = v + hh * a1
        a2 = aba(model, data, q + hh * v, v2, tau).copy()
        v3 = v + hh * a2
        a3 = aba(model, data, q + hh * v2, v3, tau).copy()
        v4 = v + h * a3
        a4 = aba(model, data, q + h * v3, v4, tau)
        q, v = q + h6 * (v + v4 + 2 * (v2 + v3)), v + h6 * (a1 + a4 + 2 * (a2 + a3))
    return q, v
