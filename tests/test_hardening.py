"""Bad input never crashes a node and loses nothing; run-time parameter changes are checked."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from ftc_core.params import load
from ftc_core.scenario import run_offline
from ftc_ros import qos
from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg

from ros_graph import CONFIG, Graph

T_F = 6.0
NAMES = [f"joint_{i}" for i in range(1, 7)]


def _bad_messages():
    """One of each kind of malformed JointState, stamped so it could be mistaken for a step."""
    q = np.zeros(6)
    out = []
    m = joint_state_to_msg(0.5, q, q, q); m.position[2] = math.nan; out.append(m)
    m = joint_state_to_msg(0.5, q, q, q); m.velocity = [math.inf] * 6; out.append(m)
    m = joint_state_to_msg(0.5, q, q, q); m.position = [0.0] * 4; out.append(m)
    m = joint_state_to_msg(0.5, q, q, q); m.name = NAMES[:5] + ["elbow"]; out.append(m)
    m = joint_state_to_msg(0.5, q, q, q); m.name = NAMES[:5] + ["joint_1"]; out.append(m)
    out.append(JointState())                                           # empty
    # well-formed but stamped wrong: backwards (step 0, long done) and jumping ahead.  Off
    # the 10 ms grid by 4 us so the monitor's own copy is told apart from the real samples
    out.append(joint_state_to_msg(0.004, q, q, q))
    out.append(joint_state_to_msg(50.004, q, q, q))
    return out


def _bad_commands():
    """Malformed effort commands (a well-formed one from an imposter is another matter)."""
    tau = np.zeros(6)
    out = []
    m = effort_command_to_msg(0.5, tau); m.effort[4] = math.nan; out.append(m)
    m = effort_command_to_msg(0.5, tau); m.effort = [0.0] * 3; out.append(m)
    m = effort_command_to_msg(0.5, tau); m.name = NAMES[:5] + ["gripper"]; out.append(m)
    m = effort_command_to_msg(0.5, tau); m.name = NAMES[:5] + ["joint_2"]; out.append(m)
    out.append(JointState())
    out.append(effort_command_to_msg(50.0, tau + 1.0))                 # a future step
    out.append(effort_command_to_msg(0.0, tau + 1.0))                  # a past step
    return out


def _on_grid(t: float) -> bool:
    return abs(t * 100 - round(t * 100)) < 1e-6


def _impostor(g, name):
    """A node in the test process with an allowed publisher's name: its samples pass the
    stray-publisher guard, so what they carry is judged (see test_security.py for strays)."""
    import rclpy
    n = rclpy.create_node(name, context=g.context)
    g.mon.executor.add_node(n)
    return n


def test_malformed_messages_are_dropped_and_the_run_is_unchanged(tmp_path):
    """Malformed states and commands before step 0, wrong stamps in one burst after 3.6 s
    (0.004 s is then the past for every node): each node drops and counts them, and the run
    equals the offline one.  Nothing is paced in wall time against the lockstep run."""
    from rosgraph_msgs.msg import Clock
    from ftc_ros.mapping import time_from_msg
    # the sim waits for a 4th /joint_states reader, created once the malformed samples are in
    g = Graph(tmp_path, {"scenario.t_final": T_F, "sim.expected_subscribers": 4})
    try:
        sim_twin, ctrl_twin = _impostor(g, "ftc_sim"), _impostor(g, "ftc_controller")
        pub_state = sim_twin.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        pub_cmd = ctrl_twin.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        assert g.mon.spin_until(lambda: pub_state.get_subscription_count() >= 3   # ctrl, sup, us
                                and pub_cmd.get_subscription_count() >= 3, 60), g.logs()
        bad, bad_cmd = _bad_messages(), _bad_commands()

        def dropped(node, kinds):
            d = g.mon.diag.get(node, {})
            return all(f"dropped.{k}" in d for k in kinds)
        malformed = ("non_finite", "wrong_length", "missing_names", "duplicate_names", "empty")

        def sent_and_counted():
            # a reader drops samples from a publisher it cannot name yet (the guard): send the
            # batch again until every node has judged -- and counted -- each kind
            for m in bad[:-2]:
                pub_state.publish(m)
            for m in bad_cmd[:-2]:
                pub_cmd.publish(m)
            g.mon.spin_until(lambda: False, 0.3)
            return (all(dropped(n, malformed) for n in ("ftc_controller", "ftc_supervisor"))
                    and dropped("ftc_sim", malformed))
        assert g.mon.spin_until(sent_and_counted, 20), g.mon.diag
        g.mon.node.create_subscription(JointState, qos.TOPIC_STATE, lambda m: None, qos.READER)
        clock = [0.0]                 # the sim's time now (the monitor's streams lag behind)
        g.mon.node.create_subscription(
            Clock, qos.TOPIC_CLOCK, lambda m: clock.__setitem__(0, time_from_msg(m.clock)),
            qos.CLOCK)
        # 3.6 s: step 0 is then older than the 200 steps every node keeps to answer a re-send
        # (the lockstep peers trail the sim's clock by one step at most)
        assert g.mon.spin_until(lambda: clock[0] >= 3.6, 120), g.logs()
        for m in bad[-2:]:
            pub_state.publish(m)
        for m in bad_cmd[-2:]:
            pub_cmd.publish(m)
        stamps = ("stamp_jump", "stamp_backwards")
        ok = g.mon.spin_until(lambda: all(dropped(n, stamps) for n in
                                          ("ftc_controller", "ftc_supervisor"))
                              and dropped("ftc_sim", ("stamp_jump",))
                              # (not last_time(): our own sample stamped 50.004 s counts too)
                              and sum(1 for k in g.mon.states if _on_grid(k))
                              >= round(T_F / 0.01) + 1, 180)
        g.mon.spin_until(lambda: False, 0.5)
        alive = {n: p.poll() is None for n, p in g.procs.items()}
    finally:
        codes = g.close()
    assert ok, (g.mon.diag, g.logs())
    assert all(alive.values()), alive
    assert codes == {"ftc_sim": 0, "ftc_supervisor": 0, "ftc_controller": 0}
    logs = g.logs()
    assert "Traceback" not in logs
    assert "dropped /joint_states sample" in logs and "dropped effort command" in logs
    # ... and lost nothing: the run equals the offline run
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_F}))
    keys = sorted(k for k in g.mon.states if _on_grid(k))
    q = np.array([g.mon.states[k][1] for k in keys])
    assert q.shape == off.traj.q.shape and np.max(np.abs(q - off.traj.q)) <= 1e-9


def test_runtime_fault_parameters_are_checked(tmp_path):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    g = Graph(tmp_path, {"scenario.t_final": 60.0, "fault.joint": 0},
              which=(("ftc_sim_node", "ftc_sim"),))
    try:
        client = AsyncParameterClient(g.mon.node, "ftc_sim")
        assert g.mon.spin_until(lambda: client.services_are_ready(), 30), g.logs()

        def call(make):
            # a service response can be lost while its reader is still matching: retry
            for _ in range(4):
                fut = make()
                if g.mon.spin_until(fut.done, 5):
                    return fut.result()
            raise AssertionError("parameter service did not answer\n" + g.logs())

        def set_(name, value):
            return call(lambda: client.set_parameters([Parameter(name, value=value)])).results[0]

        bad = set_("fault.mode", "melted")
        assert not bad.successful and "fault.mode" in bad.reason
        bad = set_("fault.joint", 9)
        assert not bad.successful and "fault.joint" in bad.reason
        ro = set_("phase2.cycle", 2.0)          # not a run-time parameter
        assert not ro.successful
        good = set_("fault.joint", 5)
        assert good.successful
        res = call(lambda: client.get_parameters(["fault.joint", "fault.mode"]))
        vals = [v.integer_value if v.type == 2 else v.string_value for v in res.values]
    finally:
        g.close()
    assert vals == [5, "free_swinging"]   # the rejected change kept the old value
    assert "Traceback" not in g.logs()


@pytest.mark.realtime
def test_realtime_sim_clamps_efforts_and_brakes_on_a_silent_controller(tmp_path):
    """The test is the controller: commands 3x the limit on joint 2 are clamped and said so;
    when it falls silent the brakes engage and the sim says why; commands release them."""
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 60.0, "fault.joint": 0,
                         "sim.wait_for_supervisor": False},
              which=(("ftc_sim_node", "ftc_sim"),))
    from ftc_core.robot import Robot
    limit = Robot().effort_limit
    try:
        pub = _impostor(g, "ftc_controller").create_publisher(JointState, qos.TOPIC_COMMAND,
                                                              qos.COMMAND)
        assert g.mon.spin_until(lambda: pub.get_subscription_count() >= 1
                                and g.mon.last_time() >= 0.0, 30), g.logs()
        tau = np.zeros(6)
        tau[1] = 3 * limit[1]

        def command_for(seconds):
            """Command for this long of sim time (the clock starts once state 0 is answered)."""
            import time
            t0, end = max(g.mon.last_time(), 0.0), time.monotonic() + 30.0
            while g.mon.last_time() < t0 + seconds and time.monotonic() < end:
                pub.publish(effort_command_to_msg(max(g.mon.last_time(), 0.0), tau))
                g.mon.spin_until(lambda: False, 0.01)

        command_for(1.0)
        # what the actuator gave on joint 2, over every state (on a loaded machine the last
        # one can be braked: the test, the controller here, fell behind its own 10 ms loop)
        applied = [g.mon.states[t][3][1] for t in sorted(g.mon.states)]
        assert g.mon.spin_until(lambda: int(g.mon.diag.get("ftc_sim", {}).get(
            "clamped_commands", 0)) > 0, 5), g.mon.diag
        # silence: brakes, and the reason on /diagnostics
        assert g.mon.spin_until(lambda: any("brakes engaged" in m for m in
                                            g.mon.messages.get("ftc_sim", [])), 5), g.mon.messages
        g.mon.spin_until(lambda: False, 0.5)
        t_braked = g.mon.last_time()
        v_braked = g.mon.states[t_braked][2]
        command_for(0.5)                           # commands resume: brakes released
        v_after = g.mon.states[g.mon.last_time()][2]
    finally:
        codes = g.close()
    assert codes["ftc_sim"] == 0 and "Traceback" not in g.logs()
    assert max(applied) == limit[1] and min(applied) >= 0.0   # what the actuator gave
    assert "clamped" in g.logs()
    assert any("controller missing" in m for m in g.mon.messages["ftc_sim"])
    assert np.abs(v_braked).max() == 0.0           # held where it was
    assert np.abs(v_after).max() > 0.0
