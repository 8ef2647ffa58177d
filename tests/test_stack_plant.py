"""ftc_sim playing a ros2_control stack (sim.interface ros2_control): ftc's controller and
supervisor drive it through a JointGroupEffortController's topic and read
joint_state_broadcaster's /joint_states, with nothing of ftc's own conventions between them."""

from __future__ import annotations

import math

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ftc_core.build import joint_names
from ftc_core.params import ParameterError, check_consistency, load
from ftc_ros.mapping import broadcaster_state_to_msg, joint_state_from_msg
from ros_graph import CONFIG, Graph, finish_stack_run, stack_overrides

NAMES = joint_names(load(CONFIG))
STACK = stack_overrides(NAMES)


def test_a_broadcaster_state_reads_back_as_the_arm_state():
    msg = broadcaster_state_to_msg(1.25, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [1, 2, 3, 4, 5, 6],
                                   NAMES)
    assert msg.name == sorted(NAMES) and msg.header.frame_id == "base_link"
    assert all(math.isnan(e) for e in msg.effort)
    t, q, v, e = joint_state_from_msg(msg, NAMES)
    assert t == 1.25 and q.tolist() == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert v.tolist() == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize("period", [0.01, 0.002, 0.001])
def test_the_stack_catches_up_two_periods_late_and_slips_a_longer_stall(period):
    """The same in periods at every rate: a tick 1-2 periods late runs its cycles (a
    controller manager's jitter), a longer stall of the stack is slipped -- at 500 Hz a
    40 ms stall caught up put 20 periods of one command on the arm (joint_2 at its 186 N m
    limit within 0.3 s)."""
    from ftc_sim.plant_io import slip_steps
    from ftc_sim.stack_node import SLIP_HOLD_PERIODS
    hold = SLIP_HOLD_PERIODS * period
    assert [slip_steps(due, hold, period) for due in (1, 2, 3)] == [0, 0, 0]
    assert slip_steps(4, hold, period) == 3
    stall = round(0.04 / period) + 1          # 40 ms late: one cycle runs, the rest slip
    assert stall - slip_steps(stall, hold, period) == 1


@pytest.mark.parametrize("change, name", [
    ({"sim.mode": "lockstep"}, "sim.interface"),
    ({"interface.commands": "ftc"}, "sim.interface"),
    ({"sim.state_rate": 30.0}, "sim.state_rate")])
def test_a_stack_that_cannot_be_is_refused_by_name(change, name):
    with pytest.raises(ParameterError) as err:
        check_consistency(dict(load(CONFIG).updated({**STACK, **change})))
    assert err.value.name == name


@pytest.mark.lab
def test_the_nodes_drive_ftc_sim_as_a_ros2_control_stack(tmp_path):
    """``make test-lab``: 8 of 9 runs passed; in the other a command that came late at the
    failure's instant restarted the residual and the weak joint-5 failure (3.8e-3 N m
    against a 2e-3 threshold) went unseen until the run's end 1 s later."""
    g = Graph(tmp_path, {**STACK, "scenario.t_final": 3.5, "fault.time": 2.5,
                         "sim.command_delay_steps": 1, "control.command_delay": 2,
                         "sim.drop_states": 0.01})
    seen: list[JointState] = []
    g.mon.node.create_subscription(JointState, "/joint_states", seen.append,
                              QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    sim, phase = finish_stack_run(g)
    # what went out is the broadcaster's, and nothing else
    assert seen and all(m.name == sorted(NAMES) and m.header.frame_id == "base_link"
                        for m in seen)
    assert int(sim["rejected_commands"]) == 0 and int(sim["commands"]) >= 300, sim
    assert 0 < int(sim["dropped_states"]) < 20, sim
    # judged without a mark of the command applied (2 periods late here): no false
    # failure, joint_5 isolated free-swinging, and the recovery under way
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")], g.mon.faults
    assert 2.5 < g.mon.faults[0].time <= 2.55, g.mon.faults
    assert phase.startswith("phase1"), phase


@pytest.mark.lab
def test_the_paper_run_recovers_through_the_stack(tmp_path):
    """The whole paper scenario in realtime through ftc_sim as a ros2_control stack, judged
    as a user judges it: parked over the last 3 s on the true state.  ``make test-lab``:
    most runs, not all, come through without a false second failure (docs/ros2_control.md)."""
    from rclpy.qos import DurabilityPolicy
    from ftc_core.build import plant_robot
    from ftc_core.results import Trajectory, parked
    import numpy as np
    over = {**STACK, "interface.safe_stop": "hold"}
    g = Graph(tmp_path, over)
    truth: list[JointState] = []
    g.mon.node.create_subscription(
        JointState, "/ftc/sim/ground_truth", truth.append,
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    seen: dict = {}

    def finished():
        qd = g.mon.diag.get("ftc_controller", {}).get("q_desired")
        if qd:
            seen["q_desired"] = qd
        return g.mon.diag.get("ftc_sim", {}).get("finished") == "True"
    try:
        assert g.mon.spin_until(finished, 120), g.logs()
        g.mon.spin_until(lambda: False, 1.0)
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs(), g.logs()
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")], g.mon.faults
    rows = {}
    for m in truth:
        t, q, v, _ = joint_state_from_msg(m, NAMES)
        rows[round(t, 6)] = (q, v)
    ts = np.array(sorted(rows))
    q = np.array([rows[t][0] for t in ts])
    v = np.array([rows[t][1] for t in ts])
    assert ts[-1] == pytest.approx(35.0), ts[-1]
    qd = np.array([float(x) for x in seen["q_desired"].strip("[]").split(",")])
    p = load(CONFIG).updated(over)
    pk = parked(plant_robot(p), Trajectory(ts, q, v, q, q, q, []), qd, 4,
                np.array([0, 1, 2, 3, 5]), np.array(p["scenario.p_desired"]))
    assert pk["ok"], pk


def test_the_plant_is_chosen_from_the_ros_args(tmp_path):
    from ftc_ros.parameters import value_from_ros_args
    pf = tmp_path / "p.yaml"
    pf.write_text("/**:\n  ros__parameters:\n    sim.interface: ros2_control\n")
    other = tmp_path / "q.yaml"
    other.write_text("ftc_controller:\n  ros__parameters:\n    sim.interface: ftc\n")

    def read(*args):
        return value_from_ros_args(["exe", *args], "sim.interface", "ftc_sim", "ftc")
    assert read() == "ftc"
    assert read("--ros-args", "--params-file", str(pf)) == "ros2_control"
    assert read("--ros-args", "--params-file", str(pf), "--params-file", str(other)) == \
        "ros2_control"                                   # another node's section
    assert read("--ros-args", "--params-file", str(pf), "-p", "sim.interface:=ftc") == "ftc"
    assert read("--ros-args", "-p", "sim.interface:=ros2_control") == "ros2_control"
