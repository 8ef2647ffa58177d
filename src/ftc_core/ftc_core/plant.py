"""The plant: forward dynamics (pin.aba), RK4 at sim.dt under a ZOH command, actuator faults."""

from __future__ import annotations

import dataclasses

import numpy as np

from .robot import Robot

FAULT_MODES = ("none", "free_swinging", "locked", "torque_loss")


@dataclasses.dataclass
class Fault:
    """An actuator fault: from ``time`` on, joint ``joint`` (0-based) misbehaves per ``mode``.

    free_swinging: the actuator gives zero torque (declutched, as in the paper).
    locked: a brake holds the joint at rest (its velocity is zeroed at onset).
    torque_loss: the actuator delivers ``scale`` x the command.
    """

    joint: int = -1
    time: float = float("inf")
    mode: str = "none"
    scale: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in FAULT_MODES:
            raise ValueError(f"fault.mode must be one of {', '.join(FAULT_MODES)}, got {self.mode!r}")

    def active(self, t: float) -> bool:
        return self.mode != "none" and self.joint >= 0 and t >= self.time - 1e-12


class Plant:
    """Integrates the arm; ``step(tau_cmd, period)`` holds tau_cmd for ``period`` seconds."""

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float = 1e-3,
                 faults: list[Fault] | None = None) -> None:
        if dt <= 0:
            raise ValueError("sim.dt must be > 0")
        self.robot = robot
        self.dt = dt
        self.q = np.array(q0, dtype=float)
        self.v = np.zeros(robot.nv)
        self.t = 0.0
        self.faults = list(faults or [])
        self.applied = np.zeros(robot.nv)
        self._locked_at: dict[int, float] = {}
        # all brakes on (a lost command in realtime mode): the arm is held where it is
        self.brakes_engaged = False

    def add_fault(self, fault: Fault) -> None:
        self.faults.append(fault)

    def actuator_output(self, tau_cmd: np.ndarray, t: float) -> np.ndarray:
        """The torque the actuators really give at time t (before friction)."""
        lim = self.robot.effort_limit
        tau = np.minimum(np.maximum(tau_cmd, -lim), lim)   # (np.clip's wrapper costs 7 us)
        for f in self.faults:
            if f.active(t):
                if f.mode == "free_swinging" or f.mode == "locked":
                    tau[f.joint] = 0.0
                elif f.mode == "torque_loss":
                    tau[f.joint] *= f.scale
        return tau

    def locked_joints(self, t: float) -> list[int]:
        if self.brakes_engaged:
            return list(range(self.robot.nv))
        return [f.joint for f in self.faults if f.mode == "locked" and f.active(t)]

    def _accel(self, q, v, tau, locked):
        if self.robot.has_friction:
            tau = tau + self.robot.friction(v)
        if not locked:
            return self.robot.aba(q, v, tau)
        if len(locked) == self.robot.nv:
            return np.zeros(self.robot.nv)
        # a brake makes the locked joints' accelerations zero: solve the reduced system
        M = self.robot.mass_matrix(q)
        n = self.robot.nle(q, v)
        free = [j for j in range(self.robot.nv) if j not in locked]
        a = np.zeros(self.robot.nv)
        a[free] = np.linalg.solve(M[np.ix_(free, free)], (tau - n)[free])
        return a

    def step(self, tau_cmd: np.ndarray, period: float) -> None:
        n_sub = max(1, int(round(period / self.dt)))
        h = period / n_sub
        for _ in range(n_sub):
            tau = self.actuator_output(tau_cmd, self.t)
            locked = self.locked_joints(self.t)
            for j in locked:
                if j not in self._locked_at:
                    self._locked_at[j] = self.t
                self.v[j] = 0.0
            self.applied = tau
            self.q, self.v = rk4_step(lambda q, v: self._accel(q, v, tau, locked),
                                      self.q, self.v, h)
            self.t += h


def rk4_step(accel, q: np.ndarray, v: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of q'' = accel(q, v), on the stacked state y = [q, v]: 16 numpy
    calls instead of 32 on 6-vectors (their call overhead, not the arithmetic, was 2/3 of
    the plant's time).  Returns fresh arrays (views into one new y)."""
    n = q.shape[0]
    cat = np.concatenate
    y = cat((q, v))
    k1 = cat((v, accel(q, v)))
    y2 = y + (0.5 * h) * k1
    k2 = cat((y2[n:], accel(y2[:n], y2[n:])))
    y3 = y + (0.5 * h) * k2
    k3 = cat((y3[n:], accel(y3[:n], y3[n:])))
    y4 = y + h * k3
    k4 = cat((y4[n:], accel(y4[:n], y4[n:])))
    y = y + (h / 6) * (k1 + k4 + 2 * (k2 + k3))
    return y[:n], y[n:]


def rk4_hold(robot: Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray, period: float,
             n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """The model's own one-period prediction under a held torque (used by the controller)."""
    h = period / n_sub
    accel = lambda q, v: robot.aba(q, v, tau)  # noqa: E731
    for _ in range(n_sub):
        q, v = rk4_step(accel, q, v, h)
    return q, v
