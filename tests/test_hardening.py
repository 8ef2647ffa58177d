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
    return out


def test_malformed_messages_are_dropped_and_the_run_is_unchanged(tmp_path):
    g = Graph(tmp_path, {"scenario.t_final": T_F, "sim.expected_subscribers": 3})
    try:
        pub_state = g.mon.node.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        pub_cmd = g.mon.node.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        bad = _bad_messages()
        bad_cmd = _bad_commands()
        sent = 0
        last = [0.0]

        def inject():
            nonlocal sent
            import time
            matched = (pub_state.get_subscription_count() >= 3      # controller, supervisor, us
                       and pub_cmd.get_subscription_count() >= 3)   # sim, supervisor, us
            if matched and sent < 30 and time.monotonic() - last[0] > 0.03:
                last[0] = time.monotonic()
                pub_state.publish(bad[sent % len(bad)])
                pub_cmd.publish(bad_cmd[sent % len(bad_cmd)])
                sent += 1
            return g.mon.last_time() >= T_F - 1e-9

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
    # ... and lost nothing: the run equals the offline run
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_F}))
    keys = sorted(g.mon.states)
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
