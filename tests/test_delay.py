"""A command that reaches the actuators late, and a plant that does not say which it applied
(ros2_control): the supervisor's thresholds cover the commands that may be in effect, the
controller answers the state predicted for when its command acts (a Smith predictor)."""

import numpy as np
import pytest

from ftc_core.delay import DelayCompensator
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline


@pytest.mark.parametrize("delay", [1, 2])
def test_the_paper_scenario_recovers_with_commands_one_or_two_periods_late(paper_params, delay):
    """Compensated, the run is the undelayed one shifted: the same detection, a landing
    within a cycle of undelayed (13.42 s; 13.42 and 14.39 s), parked.  Uncompensated the wrist's
    joint loop goes unstable at once (hundreds of rad/s within the first second)."""
    p = paper_params.updated({"sim.command_delay_steps": delay, "control.command_delay": delay})
    out = run_offline(p)
    r = out.result
    assert [(d["joint"], d["time"], d["mode"]) for d in r["detections"]] == [
        ("joint_5", pytest.approx(2.51), "free_swinging")]
    assert r["recovered"], r["parked"]
    assert r["phase2"]["landed_at"] <= 13.42 + 1.0
    bare = run_offline(p.updated({"control.command_delay": 0, "scenario.t_final": 1.0}))
    assert np.max(np.abs(bare.traj.v)) > 100.0


def test_a_faster_loop_keeps_its_bandwidth_and_tolerates_a_period_of_unpredicted_delay(
        paper_params):
    """At 2 ms, the plant applying each command one period later than the controller
    predicts (a realtime stack's jitter): the poles scaled to 10 ms's bandwidth
    (control.pole_period, the default) track as at 10 ms (max |qdot| 0.531 rad/s against
    0.530); the poles per 2 ms period (pole_period 0: 347 rad/s of bandwidth) diverge
    (582 rad/s within 1.5 s)."""
    p = paper_params.updated({"control.period": 0.002, "sim.command_delay_steps": 2,
                              "control.command_delay": 1, "scenario.t_final": 1.5})
    ref = np.max(np.abs(run_offline(paper_params.updated({"scenario.t_final": 1.5})).traj.v))
    scaled = np.max(np.abs(run_offline(p).traj.v))
    assert scaled <= 1.05 * ref
    per_period = np.max(np.abs(run_offline(p.updated({"control.pole_period": 0.0})).traj.v))
    assert per_period > 100.0


def test_the_pole_at_another_period_has_the_same_bandwidth():
    from ftc_core.build import pole_at_period
    for period in (0.001, 0.002, 0.01, 0.02):
        pole = pole_at_period(0.5, period, 0.01)
        assert -np.log(pole) / period == pytest.approx(-np.log(0.5) / 0.01)
    assert pole_at_period(0.5, 0.002, 0.0) == 0.5       # per control.period
    assert pole_at_period(0.0, 0.002, 0.01) == 0.0      # deadbeat stays deadbeat


def test_the_prediction_is_the_model_run_forward_on_the_commands_in_flight(paper_params):
    from ftc_core.hold_prediction import rk4_hold
    robot = Robot()
    comp = DelayCompensator(robot, 0.01, 2)
    q, v = np.array(paper_params["scenario.q0"]), np.zeros(6)
    t1, q1, v1 = comp.predict(1.0, q, v)            # nothing sent yet: the arm held nothing
    assert t1 == pytest.approx(1.02)
    qz, vz = rk4_hold(robot, *rk4_hold(robot, q, v, np.zeros(6), 0.01, 2), np.zeros(6), 0.01, 2)
    assert np.allclose(q1, qz) and np.allclose(v1, vz)
    g = robot.gravity(q)
    comp.sent(g)
    comp.sent(2 * g)
    assert np.array_equal(comp.applied, np.zeros(6))
    comp.failed.append(4)
    _, q2, _ = comp.predict(1.0, q, v)
    g0 = g.copy()
    g0[4] = 0.0
    qe, ve = rk4_hold(robot, q, v, g0, 0.01, 2)
    qe, _ = rk4_hold(robot, qe, ve, 2 * g0, 0.01, 2)
    assert np.allclose(q2, qe)
    comp.sent(3 * g)
    assert np.array_equal(comp.applied, g)           # acting over the interval now starting


def test_ftc_sim_refuses_a_delay_it_would_not_report(tmp_path):
    import subprocess
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import CONFIG, fresh_domain_id
    res = subprocess.run([executable("ftc_sim_node")] + ros_args(
        CONFIG, {"sim.command_delay_steps": 1}), env=ros_env(fresh_domain_id()),
        capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "sim.command_delay_steps" in res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr
