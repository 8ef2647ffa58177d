"""interface.time_origin first_state: a stack whose /joint_states stamps are not the run's
time (a hardware arm's system clock, a simulator started earlier).  The controller starts
the run at the first state it answers, the supervisor takes that origin from
/ftc/run_origin, a restarted controller takes it back; ftc's own topics stay on the run's
time."""

from __future__ import annotations

import time

import numpy as np
import pytest

from ftc_core.params import ParameterError, check_consistency, load
from ftc_ros.mapping import (MessageError, broadcaster_state_to_msg, run_origin_from_msg,
                             run_origin_to_msg)
from ftc_ros.run_origin import RunOrigin
from ros_graph import CONFIG, Graph, finish_stack_run, stack_overrides

# a controller manager's system time, its cycles half a period off the 10 ms grid: rounding
# the stamps themselves to the grid would split steps at random
SYSTEM_T0 = 1798180000.005
FIRST_STATE = {"interface.time_origin": "first_state"}


def test_an_origin_is_taken_once_and_another_runs_is_not():
    o = RunOrigin("first_state")
    assert not o.known
    with pytest.raises(RuntimeError):
        o.run_time(SYSTEM_T0)
    assert o.take(SYSTEM_T0) == "taken"
    assert o.take(SYSTEM_T0 + 4e-7) == "same"          # a trip through Time rounds it
    assert o.take(SYSTEM_T0 - 7.0) == "other" and o.stamp == SYSTEM_T0
    assert o.run_time(SYSTEM_T0 + 0.0299998) == pytest.approx(0.03, abs=1e-6)
    zero = RunOrigin("zero")
    assert zero.known and zero.run_time(2.5) == 2.5


def test_the_origin_message_carries_the_stamp_to_the_microsecond():
    assert abs(run_origin_from_msg(run_origin_to_msg(SYSTEM_T0)) - SYSTEM_T0) < 1e-6
    msg = run_origin_to_msg(SYSTEM_T0)
    msg.frame_id = "ok"                      # a verdict on the wrong topic
    with pytest.raises(MessageError) as err:
        run_origin_from_msg(msg)
    assert err.value.kind == "bad_run_origin"


def test_only_a_stack_offsets_its_stamps():
    with pytest.raises(ParameterError) as err:
        check_consistency(dict(load(CONFIG).updated({"sim.stamp_offset": 100.0})))
    assert err.value.name == "sim.stamp_offset"
    with pytest.raises(ParameterError):
        check_consistency(dict(load(CONFIG).updated({"interface.time_origin": "now"})))


def _spin_until(executor, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


def test_the_controller_starts_the_run_and_a_restarted_one_joins_it(tmp_path):
    """System-clock states: the controller waits until a run under way could have handed
    its origin over, then starts the run at the state it answers (step 0); the supervisor
    takes that origin and judges the next states on it; a controller started again takes it
    back from the supervisor and joins the run 5 s in."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ftc_controller import controller_node
    from ftc_supervisor import supervisor_node
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc", "--ros-args", "--params-file", CONFIG,
                     "-p", "interface.time_origin:=first_state",
                     "-p", "sim.mode:=realtime", "-p", "control.async_replan:=false",
                     "-p", f"supervisor.state_file:={tmp_path / 'state.json'}"],
               domain_id=fresh_domain_id())
    ex = SingleThreadedExecutor()
    try:
        ctrl = controller_node.ControllerNode()
        sup = supervisor_node.SupervisorNode()
        for n in (ctrl, sup):
            ex.add_node(n)
        names = ctrl.names
        q = np.array(load(CONFIG)["scenario.q0"])
        z = np.zeros(len(names))

        def state(t):
            return broadcaster_state_to_msg(t, q, z, names)
        # states before the origin is known are dropped, not taken as the run's
        sup._on_state(state(SYSTEM_T0 - 0.01))
        assert not sup.states and sup.diag.counts["waiting_for_run_origin"] == 1
        assert _spin_until(ex, lambda: (ctrl._on_state(state(SYSTEM_T0)),
                                        ctrl.first_k is not None)[1], 10.0)
        assert ctrl.first_k == 0 and ctrl.origin.stamp == SYSTEM_T0
        assert 0 in ctrl.answers and ctrl.answers[0].header.stamp.sec == 0   # the run's time
        assert "clock" not in ctrl.diag.alarms
        ctrl._on_state(state(SYSTEM_T0 + 0.01))
        assert 1 in ctrl.states
        assert _spin_until(ex, lambda: sup.origin.known, 10.0)
        assert abs(sup.origin.stamp - SYSTEM_T0) < 1e-6
        sup._on_state(state(SYSTEM_T0 + 0.02))
        v = sup.verdicts[2].stamp                 # judged as step 2, on the run's time
        assert (v.sec, v.nanosec) == (0, 20_000_000)
        # the controller restarted: it joins the supervisor's run where it is
        ex.remove_node(ctrl)
        ctrl.destroy_node()
        again = controller_node.ControllerNode()
        ex.add_node(again)
        assert _spin_until(ex, lambda: again.origin.known, 10.0)
        again._on_state(state(SYSTEM_T0 + 5.0))
        assert again.first_k == 500 and again.origin.take(SYSTEM_T0) == "same"
        assert not again.answers             # waits for the supervisor's failure state
        # a run that is not this one's is named, not taken
        again._on_run_origin(run_origin_to_msg(SYSTEM_T0 - 60.0))
        assert again.diag.counts["run_origin_conflict"] == 1
        assert abs(again.origin.stamp - SYSTEM_T0) < 1e-6
        again.destroy_node()
        sup.destroy_node()
    finally:
        ex.shutdown()
        rclpy.shutdown()


@pytest.mark.realtime
def test_a_stack_on_the_system_clock_is_driven_and_its_failure_isolated(tmp_path):
    """ftc_sim as a ros2_control stack stamping with a system clock (1.8e9 s, half a period
    off the grid): the run starts at the controller's first answer, joint_5 fails at 2.5 s
    of it and is isolated there, free-swinging, and the re-plan is under way."""
    from sensor_msgs.msg import JointState
    from ftc_core.build import joint_names
    from ftc_ros import qos
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.report import collect
    from ftc_ros.mapping import time_from_msg
    names = joint_names(load(CONFIG))
    g = Graph(tmp_path, {**stack_overrides(names), "scenario.t_final": 3.5,
                         "fault.time": 2.5, "sim.stamp_offset": SYSTEM_T0,
                         "sim.record": str(tmp_path / "run.mcap"), **FIRST_STATE},
              streams=("fault", "diag"))      # (the states: this test's own reader, the bag)
    stamps: list[float] = []
    g.mon.node.create_subscription(JointState, "/joint_states",
                                   lambda m: stamps.append(time_from_msg(m.header.stamp)),
                                   qos.BROADCASTER_STATE)
    sim, phase = finish_stack_run(g)
    assert stamps and min(stamps) > SYSTEM_T0 - 1e-3          # the stack's clock
    assert "the run starts at 1798180000.005000 s" in g.logs(), g.logs()
    assert int(sim["commands"]) >= 300, sim
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")], g.mon.faults
    assert 2.5 < g.mon.faults[0].time <= 2.6, g.mon.faults       # on the run's time
    assert phase.startswith("phase1"), phase
    # the run's bag (recorded in the stack's process): the states on the stack's clock,
    # re-based by the report on the latched origin to meet their answers
    bag = read_bag(str(tmp_path / "run.mcap"))
    assert bag.counts()["/joint_states"] >= 300 and bag.counts()["/ftc/run_origin"] >= 1
    c, bad = collect(bag, names)
    assert bad == 0 and min(c.states) == 0.0 and max(c.states) == pytest.approx(3.5)
    answered = set(c.cmds) & set(c.states)
    assert len(answered) >= 0.95 * len(c.cmds) and len(c.cmds) >= 300
    assert [(d.joint, d.mode) for d in c.faults] == [(4, "free_swinging")]


def test_a_bag_of_such_a_run_is_reported_on_the_runs_time(tmp_path):
    """/joint_states on the stack's clock, ftc's topics on the run's: the report re-bases
    the states on the bag's /ftc/run_origin, so a state and its answer meet again."""
    from rclpy.serialization import serialize_message
    from ftc_core.build import joint_names
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.report import collect
    from ftc_ros.bag.schema import ros2msg_schema
    from ftc_ros.bag.writer import BagWriter
    from ftc_ros.mapping import effort_command_to_msg
    names = joint_names(load(CONFIG))
    z = np.zeros(len(names))
    path = str(tmp_path / "system_clock.mcap")
    w = BagWriter(path)
    chans = {topic: w.channel(topic, kind, ros2msg_schema(kind), "")
             for topic, kind in (("/joint_states", "sensor_msgs/msg/JointState"),
                                 ("/ftc/effort_command", "sensor_msgs/msg/JointState"),
                                 ("/ftc/run_origin", "std_msgs/msg/Header"))}
    log = iter(range(1, 100))

    def put(topic, msg):
        w.write(chans[topic], next(log), serialize_message(msg), 0)
    put("/joint_states", broadcaster_state_to_msg(SYSTEM_T0, z, z, names))   # before it
    put("/ftc/run_origin", run_origin_to_msg(SYSTEM_T0))
    for k in range(1, 4):
        put("/joint_states", broadcaster_state_to_msg(SYSTEM_T0 + 0.01 * k, z, z, names))
        put("/ftc/effort_command", effort_command_to_msg(0.01 * k, z + k, names=names))
    w.close()
    c, bad = collect(read_bag(path), names)
    assert bad == 0
    assert sorted(c.states) == [0.0, 0.01, 0.02, 0.03]
    assert sorted(c.states) == [0.0] + sorted(c.cmds)

