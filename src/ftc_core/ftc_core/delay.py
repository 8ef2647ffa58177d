"""A command that reaches the actuators late: decide for the state the arm will be in then.

Under ros2_control an external controller's answer to the state of tick k is written to the
hardware at a later update: one period at best, more with a slow transport.  A joint loop
tuned for no delay goes unstable on a light link (the PUMA's wrist at the default pole 0.5
and one period).  A Smith predictor takes it out: the commands already sent but not yet
applied are run through the model from the measured state, and the controller answers the
state predicted for when its command will act.
"""

from __future__ import annotations

import collections

import numpy as np

from .hold_prediction import rk4_hold
from .robot import Robot


class DelayCompensator:
    """``predict(t, q, v)`` -> (t + d h, q, v) predicted with the commands in flight;
    ``sent(tau)`` after each answer.  ``delay`` d: periods from a state to the interval its
    answer is applied over (0: none, the compensator passes the state through)."""

    def __init__(self, robot: Robot, period: float, delay: int, substeps: int = 2) -> None:
        self.robot, self.h, self.delay, self.substeps = robot, period, int(delay), substeps
        self.in_flight: collections.deque = collections.deque(maxlen=max(self.delay, 1))
        self.failed: list[int] = []      # joints whose actuator delivers nothing
        self.applied = np.zeros(robot.nv)   # what the actuators held over the last interval

    def predict(self, t: float, q: np.ndarray, v: np.ndarray
                ) -> tuple[float, np.ndarray, np.ndarray]:
        if self.delay == 0:
            return t, q, v
        q, v = np.asarray(q, float), np.asarray(v, float)
        # before the first answers the actuators held nothing
        for tau in [np.zeros(self.robot.nv)] * (self.delay - len(self.in_flight)) + \
                list(self.in_flight):
            if self.failed:
                tau = tau.copy()
                tau[self.failed] = 0.0
            q, v = rk4_hold(self.robot, q, v, tau, self.h, self.substeps)
        return t + self.delay * self.h, q, v

    def sent(self, tau: np.ndarray) -> None:
        """An answer sent; the oldest in flight acts over the interval now starting."""
        if self.delay:
            if len(self.in_flight) == self.delay:
                self.applied = self.in_flight[0]
            self.in_flight.append(np.array(tau, dtype=float))
