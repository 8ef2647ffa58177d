"""Constraint h(q) = 0 and the choice of q^d."""

import numpy as np
import pytest

from ftc_core.replan import (NotRecoverable, UnreachableTarget, h_constraint,
                             plan_final_configuration)
from ftc_core.robot import Robot, RobotConfig

Q_FAIL = np.array([-0.69, 0.01, 0.745, 0.655, 2.32, 0.61])  # ~ the arm at 2.5 s
P_D = np.array([0.594, 0.288, -0.393])


@pytest.fixture(scope="module")
def robot():
    return Robot()


def test_paper_target_solution(robot):
    plan = plan_final_configuration(robot, P_D, 4, Q_FAIL)
    q = plan.q_desired
    assert np.linalg.norm(robot.fk(q) - P_D) <= 1e-10
    assert np.linalg.norm(h_constraint(robot, q, 4)) <= 1e-10
    assert robot.within_limits(q)
    # errata: q4 = pi/2, q2 + q3 = pi/2 - small, and the q^d it reports for this target
    assert q[3] == pytest.approx(np.pi / 2, abs=1e-6)
    assert q[:5] == pytest.approx([0.0987, 1.2770, 0.2938, np.pi / 2, 0.9103], abs=2e-4)
    assert q[5] == pytest.approx(Q_FAIL[5], abs=1e-9)  # the free family member nearest
    assert plan.candidates >= 2


def test_nearest_solution_is_chosen(robot):
    a = plan_final_configuration(robot, P_D, 4, Q_FAIL).q_desired
    other_seed = a.copy()
    other_seed[0] += 0.19
    other_seed[4] -= 1.3
    b = plan_final_configuration(robot, P_D, 4, other_seed).q_desired
    assert np.linalg.norm(b - other_seed) <= np.linalg.norm(a - other_seed) + 1e-9


# targets = f(q^d + dq) for dq that keep z4 vertical (q1 turns, q2 + q3 fixed, q5 free)
@pytest.mark.parametrize("target", [[0.435, 0.4966, -0.393], [0.5249, 0.2958, -0.4034],
                                    [0.7311, 0.0528, -0.3697]])
def test_other_reachable_targets(robot, target):
    plan = plan_final_configuration(robot, np.array(target), 4, Q_FAIL)
    assert np.linalg.norm(robot.fk(plan.q_desired) - target) <= 1e-10
    assert np.linalg.norm(h_constraint(robot, plan.q_desired, 4)) <= 1e-10


def test_unreachable_target_says_by_how_much(robot):
    with pytest.raises(UnreachableTarget) as exc:
        plan_final_configuration(robot, np.array([1.5, 0.0, 0.0]), 4, Q_FAIL)
    assert exc.value.shortfall_mm > 100
    assert "mm" in str(exc.value)
    short = Robot(RobotConfig(tool_offset=0.0))
    with pytest.raises(UnreachableTarget) as exc:
        plan_final_configuration(short, P_D, 4, Q_FAIL)
    assert 0.5 < exc.value.shortfall_mm < 30


@pytest.mark.parametrize("joint", [1, 2])
def test_joints_2_and_3_not_recoverable(robot, joint):
    with pytest.raises(NotRecoverable, match="never vertical"):
        plan_final_configuration(robot, P_D, joint, Q_FAIL)


def test_a_target_reachable_only_without_the_constraint_is_not_out_of_reach_by_0mm():
    """Issue 10: joint 4 and p^d = [0.5835, 0.3304, -0.3859] said "out of reach by at least
    0.0 mm", which contradicts itself: the arm reaches it, only not with the axis vertical."""
    with pytest.raises(UnreachableTarget) as e:
        plan_final_configuration(Robot(), np.array([0.5835, 0.3304, -0.3859]), 3,
                                 np.array([0.19, 1.07, 0.44, 1.11, 1.64, 0.70]))
    msg = str(e.value)
    # whether one of the starts ends on h = 0 far from the target hangs on the last bits of
    # its Newton steps (it does on some CPUs): either way the message says what is missing
    assert "at least 0.0 mm" not in msg and "without that constraint the arm reaches it" in msg


def test_the_stacked_step_is_the_prioritized_one_where_the_stack_has_full_rank():
    """The re-plan's one-SVD step (replan._stacked_step) and the two-pseudo-inverse one
    agree, step and family tangent, on random full-rank constraint/task Jacobians."""
    from ftc_core.replan import _prioritized_step, _stacked_step
    rng = np.random.default_rng(3)
    for m_h, n in ((2, 6), (1, 6), (2, 7), (3, 7)):
        J_h, J_p = rng.normal(size=(m_h, n)), rng.normal(size=(3, n))
        r_h, r_p = rng.normal(size=m_h), rng.normal(size=3)
        dq, Z = _stacked_step(np.vstack([J_h, J_p]), np.concatenate([r_h, r_p]))
        dq_ref, N = _prioritized_step(J_h, r_h, J_p, r_p, n)
        assert np.allclose(dq, dq_ref, atol=1e-12)
        assert np.allclose(Z.T @ Z, N, atol=1e-12)
    # a stack as tall as the arm is wide, or rank-deficient: the prioritized step decides
    assert _stacked_step(rng.normal(size=(6, 6)), rng.normal(size=6)) is None
    J = rng.normal(size=(5, 6))
    J[1] = J[0]
    assert _stacked_step(J, rng.normal(size=5)) is None


@pytest.mark.parametrize("urdf", [None, "ur5", "panda"])
def test_joint_axes_from_the_jacobian_equal_the_frames_axes(urdf):
    """Robot.joint_axes reads the axes off the joint Jacobian; they are the joint frames'
    rotated axes, to the bit, and task_kinematics matches fk and tcp_jacobian."""
    import pinocchio as pin
    robot = Robot(RobotConfig(urdf=urdf)) if urdf else Robot()
    assert robot._revolute
    q = np.random.default_rng(5).uniform(robot.lower, robot.upper)
    pin.forwardKinematics(robot.model, robot.data, q)
    frames = np.array([robot.data.oMi[j + 1].rotation @ robot._local_axes[j]
                       for j in range(robot.nv)])
    assert np.allclose(robot.joint_axes(q), frames, atol=1e-15)
    axes, p, J = robot.task_kinematics(q)
    assert np.array_equal(p, robot.fk(q)) and np.allclose(J, robot.tcp_jacobian(q), atol=1e-15)
