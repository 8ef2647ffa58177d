"""Bad input never crashes a node and loses nothing; run-time parameter changes are checked."""

from __future__ import annotations

import math

import numpy as np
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


def test_malformed_messages_are_dropped_and_the_run_is_unchanged(tmp_path):
    # the sim waits for a 4th /joint_states reader, created once our writers have matched,
    # so the injection cannot miss the run however slow discovery is
    g = Graph(tmp_path, {"scenario.t_final": T_F, "sim.expected_subscribers": 4})
    try:
        pub_state = g.mon.node.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        pub_cmd = g.mon.node.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        assert g.mon.spin_until(lambda: pub_state.get_subscription_count() >= 3   # ctrl, sup, us
                                and pub_cmd.get_subscription_count() >= 3, 60), g.logs()
        g.mon.node.create_subscription(JointState, qos.TOPIC_STATE, lambda m: None, qos.STATE)
        from rosgraph_msgs.msg import Clock
        from ftc_ros.mapping import time_from_msg
        clock = [0.0]                 # the sim's time now (the monitor's streams lag behind)
        g.mon.node.create_subscription(
            Clock, qos.TOPIC_CLOCK, lambda m: clock.__setitem__(0, time_from_msg(m.clock)),
            qos.CLOCK)
        bad = _bad_messages()
        bad_cmd = _bad_commands()
        sent = 0
        last = [0.0]

        def inject():
            nonlocal sent
            import time
            # the wrong stamps come last, after 2.5 s: 0.004 s is then the past for every node
            # (and older than the 200 steps the controller keeps to answer re-sends)
            wrong_stamp = (sent % len(bad) >= len(bad) - 2
                           or sent % len(bad_cmd) >= len(bad_cmd) - 2)
            if (sent < 30 and time.monotonic() - last[0] > 0.02
                    and (not wrong_stamp or clock[0] >= 2.5)):
                last[0] = time.monotonic()
                pub_state.publish(bad[sent % len(bad)])
                pub_cmd.publish(bad_cmd[sent % len(bad_cmd)])
                sent += 1
            # (not last_time(): our own sample stamped 50.004 s is in the monitor's view too)
            return sum(1 for k in g.mon.states if _on_grid(k)) >= round(T_F / 0.01) + 1

        ok = g.mon.spin_until(inject, 180)
        g.mon.spin_until(lambda: False, 0.5)
        alive = {n: p.poll() is None for n, p in g.procs.items()}
    finally:
        codes = g.close()
    assert ok, g.logs()
    assert sent == 30 and all(alive.values()), alive
    assert codes == {"ftc_sim": 0, "ftc_supervisor": 0, "ftc_controller": 0}
    logs = g.logs()
    assert "Traceback" not in logs
    assert "dropped /joint_states sample" in logs and "dropped effort command" in logs
    # every node counted what it dropped on /diagnostics
    for node in ("ftc_controller", "ftc_supervisor", "ftc_sim"):
        counts = {k: v for k, v in g.mon.diag[node].items() if k.startswith("dropped.")}
        assert counts, (node, g.mon.diag[node])
    for node in ("ftc_controller", "ftc_supervisor"):
        assert "dropped.stamp_jump" in g.mon.diag[node], g.mon.diag[node]
        assert "dropped.stamp_backwards" in g.mon.diag[node], g.mon.diag[node]
    assert "dropped.stamp_jump" in g.mon.diag["ftc_sim"]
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


def test_realtime_sim_clamps_efforts_and_brakes_on_a_silent_controller(tmp_path):
    """The test is the controller: commands 3x the limit on joint 2 are clamped and said so;
    when it falls silent the brakes engage and the sim says why; commands release them."""
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 60.0, "fault.joint": 0},
              which=(("ftc_sim_node", "ftc_sim"),))
    from ftc_core.robot import Robot
    limit = Robot().effort_limit
    try:
        pub = g.mon.node.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        assert g.mon.spin_until(lambda: pub.get_subscription_count() >= 1
                                and g.mon.last_time() >= 0.0, 30), g.logs()
        tau = np.zeros(6)
        tau[1] = 3 * limit[1]

        def command_for(seconds):
            import time
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pub.publish(effort_command_to_msg(max(g.mon.last_time(), 0.0), tau))
                g.mon.spin_until(lambda: False, 0.01)

        command_for(1.0)
        applied = g.mon.states[g.mon.last_time()][3]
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
    assert applied[1] == limit[1]                  # what the actuator really gave
    assert "clamped" in g.logs()
    assert any("controller missing" in m for m in g.mon.messages["ftc_sim"])
    assert np.abs(v_braked).max() == 0.0           # held where it was
    assert np.abs(v_after).max() > 0.0
