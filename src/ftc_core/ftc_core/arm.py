"""The simulated arm: plant, actuator faults, sensors and brakes behind one object.

Both runners step the same :class:`SimulatedArm` -- the offline ``run_offline`` and the
``ftc_sim`` node -- so a run over DDS and a run in one process see the same measurements
(same noise draws from the same seed) and the same plant.  Time is sampled: step k is at
t = k * period; ``step(tau)`` holds tau for one period (zero-order hold).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from .faults import Fault
from .plant import Plant
from .robot import Robot


class SensorModel:
    """Joint encoders and tachometers: the true state plus white Gaussian noise
    (``sim.noise_position`` [rad], ``sim.noise_velocity`` [rad/s]) from ``sim.noise_seed``;
    or, with ``sim.quantization`` > 0, an incremental encoder: q rounded to its resolution and
    qdot the difference of two readings one control period apart (no tachometer)."""

    def __init__(self, noise_position: float = 0.0, noise_velocity: float = 0.0,
                 seed: int = 0, quantization: float = 0.0, period: float = 0.01) -> None:
        if noise_position < 0 or noise_velocity < 0 or quantization < 0:
            raise ValueError("sensor noise and quantization must be >= 0")
        self.sq, self.sv = float(noise_position), float(noise_velocity)
        self.step = float(quantization)
        self.period = float(period)
        self._last_q: np.ndarray | None = None
        self.rng = np.random.default_rng(seed)

    @property
    def exact(self) -> bool:
        return not (self.sq or self.sv or self.step)

    def read(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One reading per control step, in order; each call draws new noise (position
        first, then velocity)."""
        q_m, v_m = q.copy(), v.copy()
        n = len(q)
        if self.sq:
            q_m += self.rng.normal(0, self.sq, n)
        if self.step:
            q_m = self.step * np.round(q_m / self.step)
            # velocity by differencing: the first reading has no predecessor (the arm starts
            # from the rest it is given, so its velocity is taken as read)
            if self._last_q is not None:
                v_m = (q_m - self._last_q) / self.period
            self._last_q = q_m.copy()
        if self.sv:
            v_m = v_m + self.rng.normal(0, self.sv, n)
        return q_m, v_m

    def noise_std(self) -> tuple[float, float]:
        """The std of the reading's error on q and on qdot (for the filter and the detector):
        rounding is uniform, step^2 / 12, and a difference of two of them, over the period."""
        rq = self.step**2 / 12.0
        return (math.sqrt(self.sq**2 + rq),
                math.sqrt(self.sv**2 + (2 * rq / self.period**2 if self.step else 0.0)))


@dataclasses.dataclass(frozen=True)
class Measurement:
    """What the sensors report at step k (effort: the torque the actuators really applied
    over the last sub-step, as a joint-torque sensor would)."""

    k: int
    t: float
    q: np.ndarray
    v: np.ndarray
    effort: np.ndarray


class SimulatedArm:
    """The plant a controller commands: ``measure()``, then ``step(tau)``."""

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float, period: float,
                 faults: list[Fault] | None = None, sensor: SensorModel | None = None,
                 integrator: str = "rk4", tolerance: float = 1e-9, stiff: bool = True) -> None:
        if period <= 0:
            raise ValueError("control.period must be > 0")
        self.robot = robot
        self.period = period
        self.plant = Plant(robot, q0, dt=dt, faults=faults, integrator=integrator,
                           tolerance=tolerance, stiff=stiff)
        self.sensor = sensor or SensorModel()
        self.k = 0
        self._measured: Measurement | None = None

    @property
    def t(self) -> float:
        return self.k * self.period

    @property
    def q(self) -> np.ndarray:
        """The true joint positions (what results are judged on)."""
        return self.plant.q

    @property
    def v(self) -> np.ndarray:
        return self.plant.v

    @property
    def applied(self) -> np.ndarray:
        return self.plant.applied

    @property
    def faults(self) -> list[Fault]:
        return self.plant.faults

    @faults.setter
    def faults(self, faults: list[Fault]) -> None:
        self.plant.faults = list(faults)

    @property
    def brakes_engaged(self) -> bool:
        return self.plant.brakes_engaged

    @brakes_engaged.setter
    def brakes_engaged(self, on: bool) -> None:
        self.plant.brakes_engaged = bool(on)

    def measure(self) -> Measurement:
        """The sensors' reading of step k; asking again (a re-send) gives the same reading."""
        if self._measured is None or self._measured.k != self.k:
            q_m, v_m = self.sensor.read(self.plant.q, self.plant.v)
            self._measured = Measurement(self.k, self.t, q_m, v_m, self.plant.applied.copy())
        return self._measured

    def actuator_output(self, tau: np.ndarray) -> np.ndarray:
        """The torque the actuators give for command tau at the current step."""
        return self.plant.actuator_output(tau, self.t)

    def step(self, tau: np.ndarray) -> list[int]:
        """Hold tau for one period; returns the joints whose command was beyond the limits
        (the actuators saturate: the plant applies the limit)."""
        within = np.abs(tau) <= self.robot.effort_limit      # (a NaN is not within)
        clamped = ([] if np.count_nonzero(within) == within.shape[0]
                   else np.flatnonzero(~within).tolist())
        self.plant.step(tau, self.period)
        self.k += 1
        return clamped

    def ahead(self, tau: np.ndarray, brakes: bool) -> tuple["SimulatedArm", list[int]]:
        """A copy of this arm one period on under tau with the brakes as given, its next
        reading taken: bit for bit what ``brakes_engaged = brakes; step(tau); measure()``
        makes of this arm, which is left as it was.  A realtime plant integrates a step when
        its command arrives and publishes it at the tick; if the command is replaced before
        the tick the copy is dropped (the robot, the model, is shared)."""
        arm = copy.deepcopy(self)
        arm.brakes_engaged = brakes
        clamped = arm.step(tau)
        arm.measure()
        return arm, clamped
