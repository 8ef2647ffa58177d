"""Commands as ros2_control's effort controller takes them (issue 37, goals 1 and 7):
std_msgs/Float64MultiArray on interface.command_topic in interface.command_joints order,
gravity left out for an arm whose effort interface adds it."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray

from ftc_core.build import joint_names, model_robot
from ftc_core.params import ParameterError, Params, load
from ftc_ros.mapping import (MessageError, command_order, effort_array_from_msg,
                             effort_array_to_msg)
from ftc_ros.procs import NODES, ros_args

from ros_graph import CONFIG, Graph

NAMES = list(joint_names(load(CONFIG)))


def test_the_command_order_follows_the_effort_controllers_joints():
    assert command_order(NAMES, []).tolist() == list(range(6))
    order = command_order(NAMES, sorted(NAMES, reverse=True))
    tau = np.arange(6.0)
    msg = effort_array_to_msg(tau, order)
    assert isinstance(msg, Float64MultiArray)
    assert msg.data.tolist() == [5.0, 4.0, 3.0, 2.0, 1.0, 0.0]
    np.testing.assert_array_equal(effort_array_from_msg(msg, order), tau)


@pytest.mark.parametrize("joints, why", [
    (["joint_1"], "missing"), (NAMES + ["gripper"], "unknown"),
    (["joint_1"] + NAMES[:5], "twice")])
def test_joints_that_are_not_the_arms_are_refused(joints, why):
    with pytest.raises(ValueError, match=why):
        command_order(NAMES, joints)


def test_a_non_finite_or_mis_sized_command_is_never_sent_or_taken():
    order = command_order(NAMES, [])
    with pytest.raises(MessageError, match="not finite"):
        effort_array_to_msg(np.array([0, 0, np.nan, 0, 0, 0.0]), order)
    with pytest.raises(MessageError, match="5 entries for 6"):
        effort_array_from_msg(Float64MultiArray(data=[0.0] * 5), order)


def test_the_interface_parameters_are_typed():
    p = Params.defaults().updated({"interface.commands": "ros2_control",
                                   "interface.command_joints": list(NAMES)})
    assert p["interface.command_joints"] == list(NAMES)
    with pytest.raises(ParameterError, match="interface.commands"):
        Params.defaults().updated({"interface.commands": "forward"})
    with pytest.raises(ParameterError, match="string"):
        Params.defaults().updated({"interface.command_joints": [1, 2]})
    assert "interface.command_joints:=[joint_2,joint_1]" in ros_args(
        CONFIG, {"interface.command_joints": ["joint_2", "joint_1"]})


def test_the_controller_commands_a_ros2_control_effort_controller(tmp_path):
    """The three nodes in lockstep over the failure at 2.5 s, the controller also sending
    Float64MultiArray in reversed joint order with gravity left out: every array received
    is the answer to one state, reordered, minus the model's g(q) of that state."""
    joints = list(reversed(NAMES))
    over = {"scenario.t_final": 3.0, "sim.expected_subscribers": 3,
            "interface.commands": "ros2_control", "interface.command_joints": joints,
            "interface.gravity_compensated": True}
    # the controller and the supervisor first: the sim (whose start begins the run) only once
    # this test's readers of the controller's commands have matched it
    g = Graph(tmp_path, over, which=tuple(n for n in NODES if n[1] != "ftc_sim"))
    arrays: list[np.ndarray] = []
    records: list = []      # every /ftc/effort_command, an answer taken back included
    try:
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState

        from ftc_ros import qos
        from ftc_ros.mapping import effort_command_from_msg
        subs = [g.mon.node.create_subscription(
            Float64MultiArray, qos.TOPIC_ROS2_CONTROL_COMMAND,
            lambda m: arrays.append(np.array(m.data)), qos.ROS2_CONTROL_COMMAND)]
        deep = QoSProfile(depth=10000, reliability=qos.STATE.reliability,
                          durability=qos.STATE.durability)
        subs.append(g.mon.node.create_subscription(
            JointState, qos.TOPIC_COMMAND,
            lambda m: records.append(effort_command_from_msg(m, NAMES)[:2]), deep))
        assert g.mon.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in subs),
                                60), g.logs()
        g.start("ftc_sim_node", "ftc_sim", "ftc_sim.log")
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 3.0 - 1e-9, 120.0), g.logs()
        g.mon.spin_until(lambda: False, 0.5)        # the last answers
    finally:
        codes = g.close()
    assert codes == {"ftc_sim": 0, "ftc_supervisor": 0, "ftc_controller": 0}, g.logs()
    model = model_robot(load(CONFIG))
    keys = sorted(set(g.mon.cmds) & set(g.mon.states))
    expected = np.array([(tau - model.gravity(g.mon.states[round(t, 6)][1]))[::-1]
                         for t, tau in records])
    assert len(arrays) >= 0.5 * len(keys) and len(keys) >= 250
    for a in arrays:
        assert a.shape == (6,)
        assert np.min(np.max(np.abs(expected - a), axis=1)) < 1e-9
    # the failure was handled on this interface too: the last answers hold joint_5 at zero
    assert abs(arrays[-1][joints.index("joint_5")] + model.gravity(
        g.mon.states[keys[-1]][1])[4]) < 1e-9


def test_an_unstamped_command_answers_the_newest_state_and_holds_over_a_gap():
    from ftc_core.detector import arrival_steps
    assert arrival_steps(None, None) == (None, range(0))       # no state yet: nothing
    assert arrival_steps(None, 7) == (7, range(0))
    assert arrival_steps(7, 8) == (8, range(0))                # on time
    assert arrival_steps(7, 10) == (10, range(8, 10))          # 8, 9 held the one of 7
    assert arrival_steps(8, 8) == (8, range(0))                # a second after one state


def _feed_arrays(tmp_path, monkeypatch, late_every=0, gravity=False, extra=()):
    """An in-process realtime supervisor fed joint_state_broadcaster's states of an offline
    paper run (sorted names, effort NaN, nothing marked) and, after each state, the
    Float64MultiArray answering it in the effort controller's (sorted) order -- every
    ``late_every``-th one only after the next state.  Returns (detections, counts, verdicts)."""
    import rclpy
    from ftc_core.scenario import run_offline
    from ftc_ros.mapping import broadcaster_state_to_msg
    from ftc_supervisor import supervisor_node
    from ros_graph import fresh_domain_id
    p = load(CONFIG, ["scenario.t_final=3.5"])
    tr = run_offline(p).traj
    monkeypatch.setenv("ROS_HOME", str(tmp_path))
    args = ["-p", "sim.mode:=realtime", "-p", "supervisor.commands:=ros2_control",
            "-p", f"interface.command_joints:=[{','.join(sorted(NAMES))}]",
            "-p", f"interface.gravity_compensated:={str(gravity).lower()}", *extra]
    rclpy.init(args=["ftc_supervisor", "--ros-args", "--params-file", CONFIG, *args],
               domain_id=fresh_domain_id())
    order = command_order(NAMES, sorted(NAMES))
    robot = model_robot(p)
    try:
        node = supervisor_node.SupervisorNode()
        late = None
        for k in range(len(tr.t)):
            node._on_state(broadcaster_state_to_msg(tr.t[k], tr.q[k], tr.v[k], NAMES))
            if late is not None:
                node._on_array(late)
                late = None
            tau = tr.tau_cmd[k] - (robot.gravity(tr.q[k]) if gravity else 0.0)
            msg = effort_array_to_msg(tau, order)
            if late_every and k % late_every == 3:
                late = msg
            else:
                node._on_array(msg)
        node._on_array(Float64MultiArray(data=[0.0] * 5))       # malformed: dropped
        found = [(d.joint, d.mode, d.time) for d in node.isolator.detections]
        counts, judged = dict(node.diag.counts), len(node.verdicts)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    return found, counts, judged


@pytest.mark.parametrize("late_every, gravity", [(0, False), (7, False), (0, True)])
def test_the_supervisor_judges_with_an_effort_controllers_commands(tmp_path, monkeypatch,
                                                                   late_every, gravity):
    """supervisor.commands ros2_control: the supervisor needs no ftc command record, only
    the arrays an effort controller takes (no stamp: each answers the newest state; one that
    comes after the next state leaves the one before in effect, as the controller holds it;
    a gravity-compensated arm's g(q) added back).  Joint_5 is isolated free-swinging within
    50 ms of the failure at 2.5 s, nothing before it, no state left unjudged."""
    found, counts, judged = _feed_arrays(tmp_path, monkeypatch, late_every, gravity)
    assert [(j, m) for j, m, _ in found] == [(4, "free_swinging")], (found, counts)
    assert 2.5 < found[0][2] <= 2.55, found
    assert counts.get("lost_command", 0) == 0 and counts.get("wrong_length") == 1, counts
    assert judged >= 200


def test_judging_with_arrays_needs_a_realtime_run():
    from ftc_core.params import check_consistency
    with pytest.raises(ParameterError) as err:
        check_consistency(dict(load(CONFIG).updated({"supervisor.commands": "ros2_control"})))
    assert err.value.name == "supervisor.commands"
