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
