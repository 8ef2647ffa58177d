"""A free link that friction holds: re-plan around it instead of walking it.

Phase 2 assumes a free joint that coasts between cycles (eqs. 17-25).  With Coulomb friction
of a geared joint (0.005-0.02 N m on the PUMA's joint 5, whose link has M_BB = 6.4e-4 kg m^2:
a deceleration of 8-30 rad/s^2) the link stops within milliseconds of every cycle, and a
cycle at full speed puts at most ~0.026 N m on it: the robustness campaign's Coulomb runs
all ended at rest, median 1.4 rad short, after one cycle.  Such a link is as good as locked
while the torque the arm's motion demands of it stays under what it has withstood, so:

1. :class:`HoldWatch` records, while the driver moves, the largest torque demand on the free
   joint (the rigid-body row B of M qdd + C qdot + g, with qdd_B = 0) that the link withstood
   without slipping; a driven cycle predicted to leave it moving that leaves it at rest says
   the link is held (:meth:`HoldWatch.held_after`).
2. :func:`~ftc_core.replan.plan_held_configuration` re-plans q^d with q_B where it is,
   p^d = f(q^d) and the model's gravity torque on the free joint kept at what it is where
   friction holds it (g_B = g_B(q now) in place of h = 0).
3. :func:`transfer_duration` times a quintic transfer so that its torque demand on the free
   joint stays under a fraction of what the link withstood -- straight in joint space, or,
   where the gravity torque along the straight line is over it, along
   :func:`gravity_balanced_path`: the line's points moved onto the g_B of its ends (the
   same at both: g_B constant all the way).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np
import pinocchio as pin

from ..profiles import PathProfile
from ..robot import Robot


@dataclasses.dataclass(frozen=True)
class HeldTuning:
    """The held-link strategy's constants, each with its reason."""

    # the transfer demands at most this fraction of the torque the link withstood (gravity
    # along the path and inertia together).  What it withstood is a lower bound (held
    # samples carry up to tanh(slip speed / knee) = 0.76 of the plant's smooth Coulomb
    # torque, and a weak cycle shows less), and a held link creeps under load at
    # 1e-3 atanh(demand / Coulomb) rad/s: at most 2.3e-4 rad/s here, which a re-plan from
    # where it crept to takes up.  At 0.1 the straight path's gravity alone was over it in
    # 1 of 20 campaign draws
    demand_fraction: float = 0.3
    # with the free joint's Coulomb friction identified, it withstands F_c = c M_BB; M_BB is
    # the model's (masses off by up to 10 %, a tool unknown), so count only this fraction
    identified_fraction: float = 0.7
    # at rest: slower than this [rad/s], or this many sensor velocity std (the fit of a
    # coast averages the noise down, but not to zero)
    rest_velocity: float = 1e-4
    rest_velocity_std: float = 5.0
    # ... and "should have moved": the cycle was predicted to leave it this many times faster
    moved_ratio: float = 20.0
    # slipping while driven: faster than this many rest velocities
    slip_ratio: float = 10.0
    # no transfer shorter than this [s] (the arm's own dynamics) ...
    min_duration: float = 1.0
    # ... and one must end this long before t_f, to be checked and, if it crept, redone
    end_margin: float = 2.0
    # re-plans around the held link at most this many times (each after a creep)
    max_replans: int = 4
    # a link at rest far from q_B^d that the law would leave alone (it coasts) is probed
    # with a cycle that would leave a free link at this many rest speeds (5e-3 rad/s without
    # sensor noise): "held" is unmistakable (over moved_ratio), and a free link is braked
    # again in one cycle
    probe_ratio: float = 50.0
    # a held link that has moved less than this [rad] since a re-plan around it failed is
    # not re-planned again (the same answer)
    same_place: float = 1e-6
    # a nudge (held where no re-plan is inside the limits) is sized to demand this many times
    # the torque the link withstood, a lower bound of its friction (held samples carry up
    # to 0.76 of it): a demand just over what it withstood can stay under breakaway
    nudge_margin: float = 1.5
    # ... by the cycle of one actuated joint (the coupling's lever differs: on a PUMA wrist
    # held at 1.92 rad, M_52 is twice M_51), shortened to these fractions of T (its
    # accelerations 8 v_max / T' grow as 1 / T') while the driver's inertial torque
    # M_DD 8 v_max / T' stays within this fraction of its effort limit (the rest for
    # gravity and the feedback)
    nudge_periods: tuple[float, ...] = (1.0, 0.7, 0.5, 0.35, 0.25)
    nudge_torque_fraction: float = 0.5
    # the strongest nudge left it held if it moved less than this [rad] (a held link creeps
    # ~1e-6 rad under one; a freed one slips by tenths of a rad): no more nudges there
    nudge_freed: float = 1e-3
    # samples of the straight-line transfer checked for its torque demand, and waypoints of
    # a balanced path
    samples: int = 41
    # a waypoint is on the balanced path when its g_B is within this of the target [N m]
    # (Newton steps from the straight line, at most path_iterations)
    path_tol: float = 1e-7
    path_iterations: int = 20
    # ... and no farther than this from the straight line's point [rad] (farther is another
    # branch of g_B = 0: the spline through it would swing between samples)
    path_max_correction: float = 0.5


HELD = HeldTuning()


def torque_demand(robot: Robot, q: np.ndarray, v: np.ndarray, a: np.ndarray, joint: int,
                  ) -> float:
    """Torque the free joint must carry for qdd_joint = a[joint] (row ``joint`` of
    M qdd + C qdot + g, eq. 1): what friction must supply to hold a link with a = v = 0."""
    M = robot.mass_matrix(q)
    return float(M[joint] @ a + robot.nle(q, v)[joint])


def cycle_demand(robot: Robot, q: np.ndarray, joint: int, driver: int, v_max: float,
                 T: float, samples: int = 32) -> float:
    """The largest torque demand on ``joint`` (held, at rest) over a Fig. 3 cycle of peak
    ``v_max`` and period ``T`` of ``driver`` alone from ``q``: row ``joint`` of
    M qdd + C qdot + g along it (eq. 1)."""
    from ..profiles import cyclic_profile
    worst = 0.0
    for s in (np.arange(samples) + 0.5) * (T / samples):
        x, vel, acc = cyclic_profile(float(s), v_max, T)
        qs, vs, a = q.copy(), np.zeros_like(q), np.zeros_like(q)
        qs[driver] += x
        vs[driver], a[driver] = vel, acc
        worst = max(worst, abs(torque_demand(robot, qs, vs, a, joint)))
    return worst


@dataclasses.dataclass(frozen=True)
class Nudge:
    driver: int
    period: float
    demand: float        # its largest torque demand on the held link [N m]
    enough: bool         # over nudge_margin x what the link withstood


def nudge_cycle(robot: Robot, q: np.ndarray, joint: int, drivers, v_max: float, T: float,
                withstood: float, tuning: HeldTuning = HELD) -> Nudge:
    """The full-speed cycle that nudges a link held where no re-plan keeps it: of the
    actuated ``drivers`` and periods from T down to what each one's effort limit allows
    (``nudge_torque_fraction`` of it for M_DD 8 v_max / T'), the gentlest (longest) whose
    demand on ``joint`` exceeds ``nudge_margin`` x ``withstood``; none does: the one that
    demands most."""
    M = robot.mass_matrix(q)
    need = tuning.nudge_margin * withstood
    best = Nudge(int(drivers[0]), float(T), 0.0, False)
    for T_try in T * np.array(tuning.nudge_periods):
        for d in drivers:
            if M[d, d] * 8.0 * v_max / T_try > \
                    tuning.nudge_torque_fraction * float(robot.effort_limit[d]):
                continue
            demand = cycle_demand(robot, q, joint, int(d), v_max, float(T_try))
            if demand >= need:
                return Nudge(int(d), float(T_try), demand, True)
            if demand > best.demand:
                best = Nudge(int(d), float(T_try), demand, False)
    return best


@dataclasses.dataclass(frozen=True)
class Transfer:
    duration: float        # [s]
    peak_gravity: float    # largest |g_B - g_B(q_from)| along the path [N m]
    peak_inertial: float   # largest inertial demand on B of the path at a 1 s duration [N m]
    via: np.ndarray | None = None   # the path's waypoints (balanced), None: straight


def gravity_balanced_path(robot: Robot, q_from: np.ndarray, q_to: np.ndarray, joint: int,
                          tuning: HeldTuning = HELD) -> np.ndarray | None:
    """Waypoints q_from -> q_to (rows; the free joint fixed) on which the gravity torque on
    ``joint`` goes from its value at q_from to its value at q_to linearly in the path
    parameter: each point of the straight line moved onto that value by the least joint
    motion (Newton steps along the gradient of g_B, eq. 1's g).  A held link's re-plan keeps
    the g_B it has (g_B(q_to) = g_B(q_from): 0 where phase 1 left its axis vertical), while
    the straight line between can tilt it (0.11 N m on a Panda wrist that withstood 0.025).
    None if a point does not converge, lands far from the line or leaves the joint
    limits."""
    B = joint
    q_from = np.asarray(q_from, float)
    dq = np.asarray(q_to, float) - q_from
    dq[B] = 0.0
    g0, g1 = float(robot.gravity(q_from)[B]), float(robot.gravity(q_from + dq)[B])
    act = np.arange(robot.nv) != B
    out = []
    for s in np.linspace(0.0, 1.0, tuning.samples):
        q = q_from + s * dq
        target = (1.0 - s) * g0 + s * g1
        for _ in range(tuning.path_iterations):
            err = float(robot.gravity(q)[B]) - target
            if abs(err) <= tuning.path_tol:
                break
            grad = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q)[B]
            grad = np.where(act, grad, 0.0)
            n2 = float(grad @ grad)
            if n2 < 1e-18:
                return None
            q = q - err * grad / n2
        else:
            return None
        if np.max(np.abs(q - (q_from + s * dq))) > tuning.path_max_correction:
            return None
        if np.any(q[act] < robot.lower[act] - 1e-9) or np.any(q[act] > robot.upper[act] + 1e-9):
            return None
        out.append(q)
    out[0], out[-1] = q_from.copy(), q_from + dq      # exactly the ends
    return np.array(out)


def transfer_duration(robot: Robot, q_from: np.ndarray, q_to: np.ndarray, joint: int,
                      allowed: float, tuning: HeldTuning = HELD,
                      via: np.ndarray | None = None) -> Transfer | None:
    """The shortest rest-to-rest quintic q_from -> q_to (the free joint fixed), straight or
    along the waypoints ``via``, whose torque demand on ``joint`` beyond what it carries at
    q_from (where friction holds it) stays within ``allowed`` [N m]: the gravity part along
    the path does not depend on the duration D, the inertial part (M qdd and C qdot, both
    ~ 1 / D^2) does.  None when the gravity's change alone along the path exceeds
    ``allowed``."""
    straight = via is None
    if straight:
        dq = np.asarray(q_to, float) - np.asarray(q_from, float)
        dq[joint] = 0.0
        via = np.array([q_from, np.asarray(q_from, float) + dq])
    path = PathProfile(via, 0.0, 1.0)         # D = 1 s: qdot = p' s', qdd = p'' s'^2 + p' s''
    g_ref = float(robot.gravity(np.asarray(via[0], float))[joint])     # held there now
    g_peak = i_peak = 0.0
    for tau in np.linspace(0.0, 1.0, tuning.samples):
        q, v, a = path.sample(float(tau))
        q[joint], v[joint], a[joint] = via[0][joint], 0.0, 0.0
        g = robot.gravity(q)[joint]
        g_peak = max(g_peak, abs(float(g) - g_ref))
        i_peak = max(i_peak, abs(torque_demand(robot, q, v, a, joint) - g))
    room = allowed - g_peak
    if room <= 0:
        return None
    return Transfer(max(math.sqrt(i_peak / room), tuning.min_duration), g_peak, i_peak,
                    None if straight else np.array(via))


class HoldWatch:
    """Watches the free joint while the driver moves: the largest torque demand it withstood
    without slipping, and whether the last driven cycle left it held."""

    def __init__(self, velocity_std: float = 0.0, tuning: HeldTuning = HELD) -> None:
        self.tuning = tuning
        self.rest = max(tuning.rest_velocity, tuning.rest_velocity_std * velocity_std)
        self.withstood = 0.0          # [N m]
        self._last_velocity = math.inf
        self._predicted: float | None = None   # |qdot_B| the last driven cycle should leave

    def cycle_started(self, predicted_velocity: float) -> None:
        self._predicted = abs(predicted_velocity)
        self._last_velocity = math.inf

    def driven_sample(self, velocity: float, demand: Callable[[], float]) -> None:
        """One sample while the driver moves: the free joint's velocity, and its torque
        demand (called only when the link is held: two samples in a row slower than the
        slip speed; a free link turning round passes zero in one)."""
        slip = self.tuning.slip_ratio * self.rest
        if abs(velocity) < slip and abs(self._last_velocity) < slip:
            self.withstood = max(self.withstood, abs(demand()))
        self._last_velocity = velocity

    def held_after(self, velocity: float) -> bool:
        """At a decision after a driven cycle: at rest, where it was predicted to move, and
        seen held under some demand."""
        pred, self._predicted = self._predicted, None
        return (pred is not None and abs(velocity) < self.rest
                and pred > self.tuning.moved_ratio * self.rest and self.withstood > 0)
