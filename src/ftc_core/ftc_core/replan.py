"""Re-planning after a free-swinging failure: the constraint h(q) = 0 and the choice of q^d.

Section 4.1: the failed joint's axis z_{i-1} must be vertical (eqs. 6-11) so that its link
moves in a horizontal plane; the phase-2 driving joint must be vertical too (condition ii).
q^d solves p^d = f(q^d) (eq. 5) together with those constraints; where the solutions form a
family, the one nearest the current configuration and inside the joint limits is taken.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from .robot import Robot

RESIDUAL_TOL = 1e-10
# a held link's plan pins q_B where friction left it: with it g_B = 0 and p^d meet only to a
# few 1e-10 m from some starts (a worn-arm draw's best was 3.1e-10 m, refused); 1 um is
# still 500x inside the task's 0.5 mm
HELD_RESIDUAL_TOL = 1e-6
VERTICAL_TOL = 1e-9


class PlanningError(ValueError):
    """A re-plan that cannot succeed; ``reason`` is a short machine-readable tag."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class UnreachableTarget(PlanningError):
    def __init__(self, message: str, shortfall_mm: float) -> None:
        super().__init__("unreachable", message)
        self.shortfall_mm = shortfall_mm


class NotRecoverable(PlanningError):
    def __init__(self, message: str) -> None:
        super().__init__("not_recoverable", message)


def h_constraint(robot: Robot, q: np.ndarray, joint: int) -> np.ndarray:
    """h(q) of eq. 11 for failed joint ``joint`` (0-based): (1,3), (2,3) of A_0^{i-1}."""
    return robot.joint_axes(q)[joint, :2].copy()


def _axis_jacobian(axes: np.ndarray, joint: int) -> np.ndarray:
    """The horizontal rows of d z_joint / d q (2 x n; what h(q) of eq. 11 needs): only joints
    before it turn it, by a_j x z."""
    n = axes.shape[0]
    J = np.zeros((2, n))
    z = axes[joint]
    a = axes[:joint]
    # a_j x z, written out: np.cross costs ~30 us per call on 3-vectors
    J[0, :joint] = a[:, 1] * z[2] - a[:, 2] * z[1]
    J[1, :joint] = a[:, 2] * z[0] - a[:, 0] * z[2]
    return J


def project_to_vertical(robot: Robot, q: np.ndarray, joint: int, iters: int = 60,
                        max_step: float = 0.25) -> np.ndarray:
    """The configuration near q where the joint's axis is vertical, h(q) = 0 (eq. 11):
    Gauss-Newton with the minimum-norm step, so q moves as little as the constraint needs;
    the step is capped because a full step far from the manifold overshoots by turns.
    Where it cannot be vertical the result is the nearest to it that was found."""
    q = np.array(q, dtype=float)
    for _ in range(iters):
        axes = robot.joint_axes(q)
        h = axes[joint, :2]
        J = _axis_jacobian(axes, joint)
        if not J.any() or np.linalg.norm(h) < 1e-13:
            break
        dq = np.linalg.lstsq(J, h, rcond=None)[0]
        q = q - dq * min(1.0, max_step / max(float(np.linalg.norm(dq)), 1e-300))
    return q


def always_vertical(robot: Robot, joint: int, samples: int = 64, seed: int = 1) -> bool:
    """True if the joint's axis is vertical for every q (joint 1 of the PUMA)."""
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        q = rng.uniform(robot.lower, robot.upper)
        if np.linalg.norm(robot.joint_axes(q)[joint, :2]) > VERTICAL_TOL:
            return False
    return True


def max_verticality(robot: Robot, joint: int, seed: int = 2) -> float:
    """Largest |z_z| the joint's axis can reach (1.0: it can be vertical)."""
    rng = np.random.default_rng(seed)
    best = 0.0
    for _ in range(16):
        q = project_to_vertical(robot, rng.uniform(robot.lower, robot.upper), joint)
        best = max(best, abs(robot.joint_axes(q)[joint, 2]))
        if best > 1 - 1e-12:
            break
    return best


@dataclasses.dataclass(frozen=True)
class Plan:
    q_desired: np.ndarray
    failed_joint: int
    constrained: tuple[int, ...]   # joints whose axes were made vertical
    residual: float
    candidates: int                # distinct solutions found inside the limits


def _vertical(robot: Robot, joints: tuple[int, ...]):
    """h(q) = 0 (eq. 11) for each of ``joints``: the constraint of :func:`_solve_from`."""
    def cons(q: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not joints:
            return np.zeros(0), np.zeros((0, robot.nv))
        if len(joints) == 1:                 # (the usual case: no list to stack)
            return axes[joints[0], :2].copy(), _axis_jacobian(axes, joints[0])
        return (np.concatenate([axes[j, :2] for j in joints]),
                np.vstack([_axis_jacobian(axes, j) for j in joints]))
    return cons


def _balanced(robot: Robot, joint: int, scale: float, target: float = 0.0):
    """g_joint(q) = target (0: no gravity torque on the joint; divided by ``scale``, its
    size)."""
    def cons(q: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = robot.gravity(q)[joint] - target
        dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q)[joint]
        return np.array([g / scale]), dg[None, :] / scale
    return cons


def _residual(robot: Robot, q: np.ndarray, p_d: np.ndarray, cons, pinned: tuple[int, ...] = ()):
    """The constraint, p - p^d and their Jacobians; a pinned joint's columns are zero (it
    keeps its value)."""
    axes, p, J_p = robot.task_kinematics(q)
    r_h, J_h = cons(q, axes)
    r_p = p - p_d
    if pinned:
        J_h = J_h.copy()
        J_h[:, list(pinned)] = 0.0
        J_p[:, list(pinned)] = 0.0
    return r_h, J_h, r_p, J_p


def _lm(robot: Robot, q0: np.ndarray, p_d: np.ndarray, cons, iters: int = 80,
        w_h: float = 3.0, pinned: tuple[int, ...] = ()) -> np.ndarray:
    """Levenberg-Marquardt on [w_h h; p - p^d]: a global-ish first pass from a seed."""
    q = q0.copy()
    lam = 1e-2

    def cost(qq):
        r_h, J_h, r_p, J_p = _residual(robot, qq, p_d, cons, pinned)
        r = np.concatenate([w_h * r_h, r_p])
        return r, np.vstack([w_h * J_h, J_p])

    r, J = cost(q)
    c = float(r @ r)
    eye = np.eye(len(q))
    for _ in range(iters):
        H = J.T @ J
        dq = -np.linalg.solve(H + lam * eye, J.T @ r)
        q_new = q + dq
        r_new, J_new = cost(q_new)
        c_new = float(r_new @ r_new)
        if c_new < c:
            q, r, J, c = q_new, r_new, J_new, c_new
            lam = max(lam / 3, 1e-9)
            if c < 1e-20:
                break
        else:
            lam *= 4
            if lam > 1e6:
                break
    return q


def _solve_from(robot: Robot, q0: np.ndarray, p_d: np.ndarray, cons, q_ref: np.ndarray,
                iters: int = 60, pinned: tuple[int, ...] = ()):
    """Constrained least squares: the constraint (h(q) = 0) hard, ||p - p^d|| minimal, then
    nearest q_ref; pinned joints keep their values.

    Each step is a Gauss-Newton step on h, least squares on p in the null space of J_h,
    and a pull toward q_ref in the common null space (which only moves along the family).
    """
    q = _lm(robot, q0, p_d, cons, pinned=pinned)
    n = robot.nv
    free = np.ones(n)
    free[list(pinned)] = 0.0
    for k in range(iters):
        r_h, J_h, r_p, J_p = _residual(robot, q, p_d, cons, pinned)
        r = np.concatenate([r_h, r_p])
        on_family = np.linalg.norm(r) < 1e-6
        stacked = _stacked_step(np.vstack([J_h, J_p]), r)
        if stacked is not None:
            dq, Z = stacked
            pull = Z.T @ (Z @ ((q_ref - q) * free)) if on_family else None
        else:
            dq, N = _prioritized_step(J_h, r_h, J_p, r_p, n)
            pull = N @ ((q_ref - q) * free) if on_family else None
        if pull is not None:
            # a full step along the family's tangent, capped so that the Gauss-Newton part
            # brings it back in a step or two (half steps took ~50 iterations to converge)
            size = np.linalg.norm(pull)
            dq = dq + (pull if size <= PULL_CAP else pull * (PULL_CAP / size))
        step = np.linalg.norm(dq)
        if step > 0.5:
            dq *= 0.5 / step
        q = q + dq
        if step < 1e-14:
            break
    r_h, _, r_p, _ = _residual(robot, q, p_d, cons, pinned)
    return q, float(np.linalg.norm(r_h)), float(np.linalg.norm(r_p))


PULL_CAP = 0.2   # [rad] largest step along the solution family per iteration


def _stacked_step(J: np.ndarray, r: np.ndarray):
    """Where the stacked Jacobian [J_h; J_p] has full, well-conditioned row rank, the
    prioritized step of :func:`_prioritized_step` is its minimum-norm solution (both meet
    every row exactly, and both lie in the row space of the stack: J_h^+ r_h in J_h's, the
    second part in that of J_p N_h), and its null space is the family's tangent: one SVD
    instead of two pseudo-inverses.  None where it does not (the priority of h over p then
    matters)."""
    m, n = J.shape
    if m >= n:
        return None
    U, s, Vt = np.linalg.svd(J)
    if s[-1] <= 1e-8 * s[0]:
        return None
    return -Vt[:m].T @ ((U.T @ r) / s), Vt[m:]


def _prioritized_step(J_h, r_h, J_p, r_p, n: int):
    """Gauss-Newton on h, least squares on p in the null space of J_h; and the projector
    onto the null space of both."""
    if J_h.shape[0]:
        Jh_pinv = np.linalg.pinv(J_h, rcond=1e-10)
        dq = -Jh_pinv @ r_h
        N_h = np.eye(n) - Jh_pinv @ J_h
    else:
        dq = np.zeros(n)
        N_h = np.eye(n)
    A = J_p @ N_h
    A_pinv = np.linalg.pinv(A, rcond=1e-10)
    dq = dq + N_h @ (A_pinv @ (-(r_p + J_p @ dq)))
    return dq, N_h @ (np.eye(n) - A_pinv @ A)


def plan_final_configuration(robot: Robot, p_desired: np.ndarray, failed_joint: int,
                             q_current: np.ndarray, driving_joint: int | None = None,
                             n_seeds: int = 48, seed: int = 7) -> Plan:
    """q^d with p^d = f(q^d), h(q^d) = 0 (eqs. 5, 11), nearest q_current inside the limits.

    Raises NotRecoverable if the failed joint's axis can never be vertical, and
    UnreachableTarget (with the shortfall in mm) if p^d cannot be met under the constraint.
    """
    p_d = np.asarray(p_desired, dtype=float)
    name = robot.joint_names[failed_joint]
    if max_verticality(robot, failed_joint) < 1 - 1e-9:
        raise NotRecoverable(
            f"{name} cannot be recovered: its axis is never vertical (largest vertical "
            f"component {max_verticality(robot, failed_joint):.3f}), so its link cannot be "
            "confined to a horizontal plane (paper Section 4.1, condition ii)")
    joints = tuple(j for j in ((failed_joint,) + ((driving_joint,) if driving_joint is not None
                                                   else ()))
                   if not always_vertical(robot, j))
    rng = np.random.default_rng(seed)
    seeds = [np.asarray(q_current, dtype=float)]
    seeds += [rng.uniform(robot.lower, robot.upper) for _ in range(n_seeds)]
    # and around the current configuration: wide limits (a UR's +-2 pi) leave the uniform
    # seeds few chances to land on the branch next to it (after them, so a solution the
    # uniform ones found already keeps its digits)
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    seeds += [np.clip(seeds[0] + rng.normal(0.0, 0.15, robot.nv) * span, robot.lower,
                      robot.upper) for _ in range(n_seeds // 3)]
    sols: list[np.ndarray] = []
    best_miss = np.inf
    q_ref = np.asarray(q_current, dtype=float)
    for s in seeds:
        q, rh, rp = _solve_from(robot, s, p_d, _vertical(robot, joints), q_ref)
        if rh > 1e-9:
            continue
        best_miss = min(best_miss, rp)
        if rp <= RESIDUAL_TOL and robot.within_limits(q):
            if not any(np.linalg.norm(q - o) < 1e-6 for o in sols):
                sols.append(q)
    if not sols:
        if best_miss <= RESIDUAL_TOL:
            raise UnreachableTarget(
                f"p^d = {p_d.tolist()} is reachable with {name}'s axis vertical only outside "
                "the joint limits", 0.0)
        # the unconstrained reach says whether the axis constraint is what is missing
        lb = min(float(np.linalg.norm(robot.fk(_lm(robot, s, p_d, _vertical(robot, ())))
                                       - p_d))
                 for s in seeds[:12])
        reach = (f"without that constraint the arm reaches it to {lb * 1e3:.2g} mm"
                 if lb * 1e3 < 0.05 else
                 f"the arm cannot get closer than {lb * 1e3:.1f} mm even without it")
        if not np.isfinite(best_miss):
            if lb * 1e3 >= 0.05:
                raise UnreachableTarget(
                    f"p^d = {p_d.tolist()} is out of reach by at least {lb * 1e3:.1f} mm (the "
                    f"arm cannot get closer even without the constraint on {name}'s axis)",
                    lb * 1e3)
            # reachable without the constraint: say that, not "out of reach by 0.0 mm"
            raise UnreachableTarget(
                f"p^d = {p_d.tolist()} was not reached with {name}'s axis vertical: none of "
                f"{len(seeds)} starts found a configuration with the axis vertical near it "
                f"({reach})", lb * 1e3)
        # (whether a start ends on h = 0 far from the target hangs on the last bits of its
        # Newton steps: the message says the same either way)
        raise UnreachableTarget(
            f"p^d = {p_d.tolist()} is out of reach by {best_miss * 1e3:.1f} mm with {name}'s "
            f"axis vertical ({reach}; tool_offset and joint limits as configured)",
            best_miss * 1e3)
    q_best = min(sols, key=lambda q: float(np.linalg.norm(q - q_ref)))
    # polish: Newton on the full residual (residual <= 1e-10 and axis vertical to 1e-9)
    q_best, rh, rp = _solve_from(robot, q_best, p_d, _vertical(robot, joints), q_ref, iters=20)
    return Plan(q_desired=q_best, failed_joint=failed_joint, constrained=joints,
                residual=float(np.hypot(rh, rp)), candidates=len(sols))


def plan_held_configuration(robot: Robot, p_desired: np.ndarray, failed_joint: int,
                            q_current: np.ndarray, g_target: float = 0.0, n_seeds: int = 24,
                            seed: int = 7) -> Plan:
    """q^d for a free link that friction holds where it is: q_B^d = q_B now, p^d = f(q^d)
    (eq. 5), and the gravity torque on the free joint g_B(q^d) = ``g_target`` in place of
    h(q) = 0 (the controller keeps the g_B it holds now; 0: none).

    The vertical axis of eq. 11 is there so that the free link, once it is placed, feels no
    gravity whatever its angle; a held link has its angle already, and with q_B fixed the
    arm (PUMA: q_1..q_4; q_6 does not move the task point) cannot in general meet p^d and
    h = 0 together (5 equations, 4 unknowns), but it can meet p^d and the single equation
    g_B = 0.  Raises UnreachableTarget when no start finds such a configuration inside the
    limits."""
    p_d = np.asarray(p_desired, dtype=float)
    q_now = np.asarray(q_current, dtype=float)
    B = failed_joint
    dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q_now)[B]
    scale = max(float(np.linalg.norm(dg)), 1e-9)     # the free link's gravity torque [N m]
    cons = _balanced(robot, B, scale, g_target)
    rng = np.random.default_rng(seed)
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    seeds = [q_now.copy()]
    seeds += [np.clip(q_now + rng.normal(0.0, 0.1, robot.nv) * span, robot.lower, robot.upper)
              for _ in range(n_seeds)]
    # and across the whole range: the nearest balanced configuration can be a branch away
    # (a campaign draw with joint 5 held at 1.866 rad had none within the local starts)
    seeds += [rng.uniform(robot.lower, robot.upper) for _ in range(n_seeds)]
    sols: list[np.ndarray] = []
    best_miss = np.inf
    for s in seeds:
        s[B] = q_now[B]
        q, rg, rp = _solve_from(robot, s, p_d, cons, q_now, pinned=(B,))
        best_miss = min(best_miss, rp if rg <= 1e-9 else np.inf)
        # the free joint is where it is: only the others must be inside their limits
        inside = all(robot.lower[j] - 1e-9 <= q[j] <= robot.upper[j] + 1e-9
                     for j in range(robot.nv) if j != B)
        if rg <= 1e-9 and rp <= HELD_RESIDUAL_TOL and inside:
            sols.append(q)
    name = robot.joint_names[B]
    if not sols:
        torque = f"a gravity torque of {g_target:.2g} N m on it"
        found = (f"it is reached with {torque} only outside the other joints' limits"
                 if best_miss <= HELD_RESIDUAL_TOL else
                 f"the nearest of {len(seeds)} starts with {torque} misses by "
                 f"{best_miss * 1e3:.3g} mm" if np.isfinite(best_miss) else
                 f"none of {len(seeds)} starts found a configuration with {torque} inside "
                 "the other joints' limits")
        raise UnreachableTarget(
            f"p^d = {p_d.tolist()} was not reached with {name} held at {q_now[B]:.4f} rad: "
            f"{found}", best_miss * 1e3 if np.isfinite(best_miss) else 0.0)
    q_best = min(sols, key=lambda q: float(np.linalg.norm(q - q_now)))
    q_best, rg, rp = _solve_from(robot, q_best, p_d, cons, q_now, iters=20, pinned=(B,))
    return Plan(q_desired=q_best, failed_joint=B, constrained=(), residual=float(np.hypot(rg, rp)),
                candidates=len(sols))
