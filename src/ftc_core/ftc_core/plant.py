"""The plant: forward dynamics (pin.aba) under a ZOH command, actuator faults.

Two integrators (``sim.integrator``): ``rk4``, classical RK4 at a fixed ``sim.dt``; and
``dopri5``, Dormand-Prince 5(4) whose step follows the dynamics (error-controlled to
``sim.tolerance``), restarted at every command change and at every fault onset (an event:
the interval is cut there), so a held torque is never integrated across a discontinuity.
On the paper scenario dopri5 at 1e-9 takes one step per 10 ms control period (7 model
evaluations instead of RK4's 40 at 1 ms) and stays within 4e-9 rad of the 1 ms RK4 run.
With Coulomb friction on the free joint (smoothed with a knee, ``robot.coulomb_knee``: stiff) it takes
small steps where the link sticks, and is right where RK4 at 1 ms is not: a stuck link read
5e-3 rad/s of numerical chatter under RK4 at 1 ms, 2e-4 at 0.1 ms, 6e-10 under dopri5.
Those small steps are stability, not accuracy: the knee makes the stuck link's velocity
decay ~1e4 times faster than anything else moves, and an explicit method must resolve
that.  So where the knee makes the dynamics stiff (``stiff``, default on) the step is the
linearly implicit Euler method extrapolated (:func:`~.integrators.lie_extrapolated`, a W-method as
SEULEX), error-controlled to the same tolerance; elsewhere, and always without Coulomb
friction, dopri5 as before.
A third, ``mujoco``, is MuJoCo's RK4 at ``sim.dt`` (compiled; ``mujoco_plant``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .faults import Fault
from .integrators import dopri5_step, error_norm, lie_extrapolated, rk4_step
from .robot import Robot

INTEGRATORS = ("rk4", "dopri5", "mujoco")


STIFF_RATIO = 10.0   # lambda * (the rest of the interval) above which the implicit step may do
PROBE_EVERY = 20     # there, the method that has been slower lately is tried this often
# what a step costs, in model evaluations (one f(y) ~10 us, timed on the PUMA): a dopri5
# step 10 (its six and their combination); an extrapolation column 4 (its solve, its
# error norm, its extrapolations), each of its linearly implicit substeps 0.7 besides its
# evaluation (a column-7 step then 69, a failed 8-column one 85: as timed, 70 and 85)
DOPRI5_STEP, LIE_COLUMN, LIE_SUBSTEP = 10.0, 4.0, 0.7


def _rate(old: float | None, advanced: float, cost: float) -> float:
    """Simulated seconds per model evaluation, a running mean over the last few steps."""
    now = advanced / cost
    return now if old is None else 0.7 * old + 0.3 * now


class Plant:
    """Integrates the arm; ``step(tau_cmd, period)`` holds tau_cmd for ``period`` seconds."""

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float = 1e-3,
                 faults: list[Fault] | None = None, integrator: str = "rk4",
                 tolerance: float = 1e-9, stiff: bool = True) -> None:
        if dt <= 0:
            raise ValueError("sim.dt must be > 0")
        if integrator not in INTEGRATORS:
            raise ValueError(f"sim.integrator must be one of {', '.join(INTEGRATORS)}, "
                             f"got {integrator!r}")
        if tolerance <= 0:
            raise ValueError("sim.tolerance must be > 0")
        self.robot = robot
        self.dt = dt
        self.integrator = integrator
        self.tolerance = tolerance
        self._h: float | None = None          # dopri5: the last step size that passed
        # dopri5: extrapolated linearly implicit Euler steps where a Coulomb knee is stiff
        self.stiff = bool(stiff) and integrator == "dopri5" and bool(robot.coulomb.any())
        self.stiff_steps = 0                  # the steps taken that way
        self._H: float | None = None          # their last step size (dopri5's is apart)
        # where dopri5 is near its stability limit: simulated seconds per evaluation lately
        self._rate_lie: float | None = None
        self._rate_dop: float | None = None
        self._choices = 0
        self.evaluations = 0                  # model evaluations (forward dynamics) so far
        self.q = np.array(q0, dtype=float)
        self.v = np.zeros(robot.nv)
        self.t = 0.0
        self.faults = list(faults or [])
        self.applied = np.zeros(robot.nv)
        self._locked_at: dict[int, float] = {}
        # all brakes on (a lost command in realtime mode): the arm is held where it is
        self.brakes_engaged = False
        self._engine = None
        if integrator == "mujoco":
            from .mujoco_plant import MujocoEngine
            self._engine = MujocoEngine(robot)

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
        """Forward dynamics (friction, the brakes); its callers count the evaluations."""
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
        if self.integrator in ("dopri5", "mujoco"):
            t_end = self.t + period
            # a fault onset inside the interval is an event: integrate up to it, then on
            # with the actuators as they are from then
            cuts = [f.time for f in self.faults
                    if f.mode != "none" and self.t + 1e-12 < f.time < t_end - 1e-12]
            cuts.sort()
            cuts.append(t_end)
            piece = self._dopri5_to if self._engine is None else self._mujoco_to
            for t_stop in cuts:
                piece(tau_cmd, t_stop)
            return
        n_sub = max(1, int(round(period / self.dt)))
        h = period / n_sub
        for _ in range(n_sub):
            tau, locked = self._prepare(tau_cmd)
            self.q, self.v = rk4_step(lambda q, v: self._accel(q, v, tau, locked),
                                      self.q, self.v, h)
            self.evaluations += 4
            self.t += h

    def _prepare(self, tau_cmd: np.ndarray) -> tuple[np.ndarray, list[int]]:
        tau = self.actuator_output(tau_cmd, self.t)
        locked = self.locked_joints(self.t)
        for j in locked:
            if j not in self._locked_at:
                self._locked_at[j] = self.t
            self.v[j] = 0.0
        self.applied = tau
        return tau, locked

    def _mujoco_to(self, tau_cmd: np.ndarray, t_stop: float) -> None:
        """MuJoCo's RK4 at ~sim.dt to t_stop; a locked joint (or the brakes) is Pinocchio's
        reduced system, which MuJoCo has no model of here."""
        span = t_stop - self.t
        n_sub = max(1, int(round(span / self.dt)))
        tau, locked = self._prepare(tau_cmd)
        if locked:
            h = span / n_sub
            for _ in range(n_sub):
                self.q, self.v = rk4_step(lambda q, v: self._accel(q, v, tau, locked),
                                          self.q, self.v, h)
            self.evaluations += 4 * n_sub
        else:
            self.q, self.v = self._engine.hold(self.q, self.v, tau, span, n_sub)
            self.evaluations += 4 * n_sub
        self.t = t_stop

    def _rhs(self, tau: np.ndarray, locked: list[int]):
        """y -> [qdot, qddot] under the held torque: :meth:`_accel` without its call layers
        where no joint is locked (a Coulomb knee takes dopri5 ~90 steps a period); the same
        arithmetic, so the same bits.  The caller counts the evaluations."""
        n = self.robot.nv
        if locked:
            return lambda y: np.concatenate((y[n:], self._accel(y[:n], y[n:], tau, locked)))
        robot = self.robot
        model, data, aba = robot.model, robot.data, pin.aba
        if not robot.has_friction:
            return lambda y: np.concatenate((y[n:], aba(model, data, y[:n], y[n:], tau)))
        friction = robot.friction

        def f(y):
            v = y[n:]
            return np.concatenate((v, aba(model, data, y[:n], v, tau + friction(v))))
        return f

    def _stiffness(self, y: np.ndarray, minv_diag: np.ndarray) -> tuple[float, np.ndarray]:
        """(lambda, D): the fastest decay rate the friction puts into the velocities,
        max_j D_jj (M^-1)_jj with D = -d(friction)/d(qdot) (diagonal).  ``minv_diag``: the
        diagonal of M^-1 at the interval's start (the arm moves little within one; a
        mass matrix and its inverse every step were a third of a crawling run's steps)."""
        robot, n = self.robot, self.robot.nv
        with np.errstate(over="ignore"):          # (cosh of a fast joint: inf, D = viscous)
            knee = robot.coulomb_knee
            D = robot.viscous + robot.coulomb / (knee * np.cosh(y[n:] / knee) ** 2)
        return float(np.max(D * minv_diag)), D

    def _prefer_implicit(self) -> bool:
        """Where dopri5 is near its stability limit: the method that lately advanced the
        most simulated time per model evaluation, the other tried every PROBE_EVERY-th time
        (its rate is then current; a rejected or failed step advances nothing)."""
        lie, dop = self._rate_lie, self._rate_dop
        if lie is None or dop is None:
            return lie is None                      # each tried once first
        self._choices += 1
        return (lie >= dop) != (self._choices % PROBE_EVERY == 0)

    def _implicit_step(self, f, y: np.ndarray, f0: np.ndarray, D: np.ndarray, rest: float,
                       span: float) -> tuple[np.ndarray, np.ndarray, float] | None:
        """One extrapolated linearly implicit Euler step of at most ``rest``: (y_new,
        f(y_new), its length), or None where no step length down to 1e-12 of the interval
        converged (dopri5 then takes the step).  Keeps the step size and the method's rate."""
        M = self.robot.mass_matrix(y[:self.robot.nv])
        # (its own step size: where dopri5's was cut to stability it says nothing of the
        # accuracy this step can have)
        H = min(self._H or span, rest)
        cost = 1.0                                  # (the next step's f(y), below)
        while True:
            y_new, col, evals = lie_extrapolated(f, y, f0, H, M, D, self.tolerance)
            self.evaluations += evals
            cost += evals + LIE_COLUMN * col + LIE_SUBSTEP * col * (col + 1) / 2
            if y_new is not None or H < 1e-12 * span:
                break
            H *= 0.5                                # no column converged: a shorter step
        self._H = H
        self._rate_lie = _rate(self._rate_lie, H if y_new is not None else 0.0, cost)
        if y_new is None:
            return None
        self.evaluations += 1
        self.stiff_steps += 1
        # converged early: a longer step next; late: a shorter one
        self._H = H * (2.0 if col <= 3 else 1.0 if col <= 6 else 0.7)
        return y_new, f(y_new), H

    def _dopri5_to(self, tau_cmd: np.ndarray, t_stop: float) -> None:
        """Integrate to t_stop with the actuators' torque of now held (one smooth piece)."""
        tau, locked = self._prepare(tau_cmd)
        n = self.robot.nv
        f = self._rhs(tau, locked)
        y = np.concatenate((self.q, self.v))
        span = t_stop - self.t
        h = self._h or span
        k1 = f(y)
        self.evaluations += 1
        done = 0.0
        tol = self.tolerance
        stiff = self.stiff and not locked
        if stiff:
            minv_diag = np.diag(np.linalg.inv(self.robot.mass_matrix(self.q)))
        while span - done > 1e-15:
            h = min(h, span - done)
            measured = False                        # this dopri5 step's cost is compared
            if stiff:
                lam, D = self._stiffness(y, minv_diag)
                # dopri5 is stable to h ~ 3.3 / lambda: more than a few of its steps for the
                # rest of the interval may be cut by stability, not accuracy -- a stuck link,
                # which the implicit step crosses in one -- or the dynamics may be that fast
                # anyway (a UR10 with friction on every joint slipping through its knees:
                # either method ~0.1 ms a step), so the cheaper one lately is taken
                if lam * (span - done) > STIFF_RATIO:
                    measured = True
                    if self._prefer_implicit():
                        got = self._implicit_step(f, y, k1, D, span - done, span)
                        if got is not None:
                            y, k1, H = got
                            done += H
                            continue
            y_new, k7, err_vec = dopri5_step(f, y, k1, h)
            self.evaluations += 6
            err = error_norm(err_vec, y, y_new, tol)
            if measured:
                self._rate_dop = _rate(self._rate_dop, h if err <= 1.0 else 0.0, DOPRI5_STEP)
            if err <= 1.0:
                done += h
                y, k1 = y_new, k7                   # first same as last
                grow = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** -0.2)
                self._h = h * grow
                h = self._h
            else:
                h *= max(0.2, 0.9 * err ** -0.2)
        self.q, self.v = y[:n].copy(), y[n:].copy()
        self.t = t_stop
