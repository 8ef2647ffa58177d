"""The controller's state machine, its summary, and the pure node helpers."""

from __future__ import annotations

import numpy as np
import pytest

from ftc_core import build
from ftc_core.controller import TRANSITIONS, Phase, TransitionError
from ftc_core.params import ParameterError, load


def test_every_transition_of_a_run_is_in_the_table(paper_run):
    s = paper_run.controller.summary()
    phases = [Phase(label.split(" ")[0]) for _, label in s.events]
    assert phases[0] is Phase.NOMINAL and phases[-1] is Phase.LANDED
    for a, b in zip(phases, phases[1:]):
        assert a is b or b in TRANSITIONS[a], (a, b)
    # the wire label keeps the cycle apart from the state
    assert any(label.startswith("phase2 cycle") for _, label in s.events)
    assert s.phase is Phase.LANDED and s.label == "landed" and not s.brakes_requested


def test_a_transition_outside_the_table_is_refused(paper_params):
    ctrl = build.controller(paper_params, build.model_robot(paper_params))
    with pytest.raises(TransitionError):
        ctrl._enter(0.0, Phase.LANDED)          # nominal -> landed skips the recovery
    assert ctrl.phase is Phase.NOMINAL


def test_summary_is_frozen_and_a_copy(paper_run):
    s = paper_run.controller.summary()
    with pytest.raises(AttributeError):
        s.cycles = 0
    s.q_desired[0] += 1.0                       # the controller's own q^d is untouched
    assert paper_run.controller.q_desired[0] != s.q_desired[0]


def test_roles_share_one_model_and_own_their_data(paper_params):
    model = build.model_robot(paper_params)
    ctrl = build.controller(paper_params, model)
    obs, _ = build.detector(paper_params, model)
    assert ctrl.robot.model is model.model and obs.robot.model is model.model
    assert ctrl.robot.data is not model.data and obs.robot.data is not ctrl.robot.data


def test_a_removed_parameter_says_why():
    with pytest.raises(ParameterError) as exc:
        load(None, ["phase2.epsilon=0.001"])
    assert "removed" in str(exc.value) and "eq. 24" in str(exc.value)


def test_the_stamp_rule_and_step_buffers():
    from ftc_ros.node_kit import PRUNE_EVERY, StepBuffer, stamp_problem
    assert stamp_problem(4, 5, 0) == "stamp_backwards"
    assert stamp_problem(5, 5, 0) is None
    assert stamp_problem(6, 5, 0) == "stamp_jump"
    assert stamp_problem(205, 5, 200) is None and stamp_problem(206, 5, 200) == "stamp_jump"
    buf = StepBuffer(depth=10)
    for k in range(PRUNE_EVERY + 1):
        buf[k] = k
        buf.prune(k)
    assert min(buf) == PRUNE_EVERY - 10 and max(buf) == PRUNE_EVERY


def test_the_simulated_arm_gives_one_reading_per_step(paper_params):
    arm = build.simulated_arm(paper_params.updated({"sim.noise_position": 1e-3,
                                                    "sim.noise_seed": 3}))
    a, b = arm.measure(), arm.measure()
    assert a is b and not np.array_equal(a.q, arm.q)     # a re-send is the same reading
    arm.step(np.zeros(6))
    assert arm.measure().k == 1 and not np.array_equal(arm.measure().q, a.q)


def test_phase_1_starts_from_where_the_arm_is_when_the_first_re_planned_command_is_made(
        paper_params):
    """Realtime: the sim brakes the arm while the re-plan is computed (0.55 s in a CI run),
    so the first re-planned command answers a later state.  A profile still anchored at
    the detection asked 2552 N m of joint 1 (limit 97.6) and the run flailed at the limits;
    re-anchored, every joint is within its limit.  Offline and in lockstep the first answer
    is to the detection's own state, which anchors nothing anew."""
    p = paper_params
    arm, model = build.simulated_arm(p), build.model_robot(p)
    ctrl = build.controller(p, model)
    m = arm.measure()
    while m.t < 2.52 - 1e-9:
        arm.step(ctrl.step(m.t, m.q, m.v))
        m = arm.measure()
    ctrl.on_fault(4, m.t, m.q, m.v)
    arm.brakes_engaged = True
    for _ in range(55):
        arm.step(np.zeros(6))
    arm.brakes_engaged = False
    m = arm.measure()
    tau = ctrl.step(m.t, m.q, m.v)
    assert ctrl.phase1_reanchored_at == pytest.approx(3.07)
    assert np.all(np.abs(tau) <= model.effort_limit), tau
    assert np.allclose(ctrl.profile.sample(m.t)[0], m.q[ctrl.active])
    from ftc_core.scenario import run_offline
    offline = run_offline(p.updated({"scenario.t_final": 3.0})).controller
    assert offline.failed == 4 and offline.phase1_reanchored_at is None


def test_commands_are_clamped_to_the_effort_limits_and_the_integral_stops_against_them(
        paper_params):
    """Joint 2 limited to 8 N m, under half what holding the arm takes (19 N m): every command the
    controller gives is within the limits (the plant is not left to clamp it), the samples
    are counted, and the joint's integral action does not grow while it cannot act."""
    import dataclasses

    from ftc_core.controller import FaultTolerantController
    from ftc_core.hold_prediction import rk4_hold
    from ftc_core.robot import Robot

    p = paper_params.updated({"scenario.q_nominal_goal": paper_params["scenario.q0"]})
    base = Robot(build.robot_config(p, for_plant=False))
    lim = base.effort_limit.copy()
    lim[1] = 8.0
    robot = Robot(dataclasses.replace(build.robot_config(p, for_plant=False),
                                      effort_limit=tuple(lim)))
    assert abs(robot.gravity(np.array(p["scenario.q0"]))[1]) > 2 * lim[1]
    ctrl = FaultTolerantController(robot.with_own_data(), build.controller_config(p))
    q, v = np.array(p["scenario.q0"], float), np.zeros(6)
    h = p["control.period"]
    for k in range(50):
        tau = ctrl.step(k * h, q, v)
        assert np.all(np.abs(tau) <= lim)
        q, v = rk4_hold(robot, q, v, tau, h, 10)
    assert ctrl.saturated_samples == 50 and ctrl.summary().saturated_samples == 50
    assert abs(q[1] - p["scenario.q0"][1]) > 1e-2                # it falls: the limit holds
    integral = ctrl.pfl._integral
    assert integral[1] == 0.0 and np.any(integral != 0.0)     # the others integrate
