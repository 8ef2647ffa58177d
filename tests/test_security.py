"""Only the owner of a topic feeds it: stray publishers are named and ignored (over DDS), and
the interface table, the guard and the SROS2 policy agree."""

from __future__ import annotations

import time
import types

import numpy as np
import pytest

from ftc_core.params import Params, load
from ftc_core.scenario import run_offline
from ftc_ros import qos
from ftc_ros.guard import doubled, strays
from ftc_ros.node_kit import allowed_publishers

from ros_graph import CONFIG, Graph

T_F = 6.0
NODES = ("ftc_sim", "ftc_supervisor", "ftc_controller")


def _info(node, gid):
    return types.SimpleNamespace(node_name=node, node_namespace="/", endpoint_gid=[gid])


def test_strays_are_the_publishers_of_other_nodes():
    pubs = [_info("ftc_controller", 1), _info("stray", 2), _info("ftc_controller", 3)]
    assert strays(pubs, ("ftc_controller",)) == {(2,): "/stray"}
    assert doubled(pubs, ("ftc_controller",)) == ("ftc_controller",)
    assert strays(pubs[:1], ("ftc_controller",)) == {} and doubled(pubs[:1], ("x",)) == ()


class _FakeGraphNode:
    """What PublisherGuard and Diagnostics.check_qos ask of a node, counting the list reads."""

    def __init__(self):
        self.pubs = [_info("ftc_controller", 1)]
        self.lists = 0
        self.handle = self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def get_count_publishers(self, topic):
        return len(self.pubs)

    def get_publishers_info_by_topic(self, topic):
        self.lists += 1
        return list(self.pubs)

    def create_timer(self, *args, **kwargs):
        return None

    def get_logger(self):
        return types.SimpleNamespace(error=lambda m: None, warning=lambda m: None)

    def heartbeat(self):
        pass


def test_the_guards_timer_reads_the_endpoint_list_only_where_the_count_changed():
    """A silent stray is still named at the next tick (its arrival changes the count), and
    each topic's list is read anyway every FULL_CHECK_TICKS ticks; in between a tick reads
    only counts (the list: 0.1-1 ms, a share of a 2 ms period four times a second)."""
    from ftc_ros.guard import FULL_CHECK_TICKS, PublisherGuard
    node = _FakeGraphNode()
    diag = types.SimpleNamespace(warn=lambda *a: None, set_alarm=lambda *a: None,
                                 count=lambda *a: None)
    guard = PublisherGuard(node, diag, {"/effort_controller/commands": ("ftc_controller",)})
    guard.check_all()
    assert node.lists == 1                     # the first look: the count was unknown
    for _ in range(FULL_CHECK_TICKS - 3):
        guard.check_all()
    assert node.lists == 1                     # nothing changed: counts only
    node.pubs.append(_info("stray", 2))        # a stray that publishes nothing
    guard.check_all()
    assert node.lists == 2 and guard.intruded()
    node.pubs.pop()
    guard.check_all()
    assert node.lists == 3 and not guard.topics["/effort_controller/commands"].strays
    for _ in range(FULL_CHECK_TICKS):
        guard.check_all()
    assert node.lists == 4                     # one full read on schedule


def test_allowed_publishers_follow_the_interface_table_and_the_parameters():
    p = Params.defaults().updated({"interface.controller_node": "ctrl_b"})
    allowed = allowed_publishers(p)
    assert allowed[qos.TOPIC_COMMAND] == ("ctrl_b",)
    assert allowed[qos.TOPIC_STATE] == allowed[qos.TOPIC_CLOCK] == ("ftc_sim",)
    assert allowed[qos.TOPIC_VERDICT] == allowed[qos.TOPIC_FAULT] == ("ftc_supervisor",)
    for node, iface in qos.INTERFACES.items():     # every topic a node reads has an owner
        for topic in iface["subscribe"]:
            assert topic in allowed, (node, topic)
    # a ros2_control stack: states from the broadcaster, the clock from the simulator
    stack = allowed_publishers(p.updated({"interface.state_node": "joint_state_broadcaster",
                                          "interface.clock_node": "mujoco_sim"}))
    assert stack[qos.TOPIC_STATE] == ("joint_state_broadcaster",)
    assert stack[qos.TOPIC_CLOCK] == ("mujoco_sim",)
    assert stack[qos.TOPIC_TRUTH] == ("ftc_sim",)


def _offline(t_f=T_F):
    return run_offline(load(CONFIG).updated({"scenario.t_final": t_f}))


def _equal_to_offline(g, off):
    keys = sorted(k for k in g.mon.states if abs(k * 100 - round(k * 100)) < 1e-6)
    q = np.array([g.mon.states[k][1] for k in keys])
    assert q.shape == off.traj.q.shape, (q.shape, g.mon.last_time())
    assert np.max(np.abs(q - off.traj.q)) <= 1e-9
    assert [(d.joint, d.time) for d in g.mon.faults] == [(4, off.detection.time)]


def _named(g, node: str, who: str, topic: str) -> bool:
    return any(who in m and topic in m for m in g.mon.messages.get(node, []))


def _stray_node(g, name="stray"):
    import rclpy
    n = rclpy.create_node(name, context=g.context)
    g.mon.executor.add_node(n)
    return n


def _drop_stray(g, n):
    g.mon.executor.remove_node(n)
    n.destroy_node()


def test_a_stray_publisher_before_the_run_is_named_and_never_applied(tmp_path):
    """The issue's case: a second node publishes a well-formed command for step 0 (zero
    efforts, which made the supervisor report joint_2 failed) and junk states.  The sim waits
    for a 4th /joint_states reader, created once the stray is there, so step 0 is published
    while the stray is present."""
    from sensor_msgs.msg import JointState
    from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg
    g = Graph(tmp_path, {"scenario.t_final": T_F, "sim.expected_subscribers": 4})
    try:
        assert g.mon.spin_until(lambda: set(NODES) <= set(g.mon.diag), 20), g.logs()
        stray = _stray_node(g)
        cmd = stray.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        state = stray.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        t_appear = time.monotonic()
        z = np.zeros(6)
        bad = joint_state_to_msg(0.0, z, z, z)
        bad.position[1] = float("nan")

        def flood():
            cmd.publish(effort_command_to_msg(0.0, z))
            state.publish(bad)
        stray.create_timer(0.05, flood)
        who = "/stray"
        assert g.mon.spin_until(lambda: _named(g, "ftc_sim", who, qos.TOPIC_COMMAND)
                                and _named(g, "ftc_supervisor", who, qos.TOPIC_COMMAND)
                                and _named(g, "ftc_controller", who, qos.TOPIC_STATE), 5.0)
        named_after = time.monotonic() - t_appear
        reader = g.mon.node.create_subscription(JointState, qos.TOPIC_STATE, lambda m: None,
                                                qos.READER)      # the 4th reader: step 0
        g.mon.spin_until(lambda: False, 2.0)
        # the stray is present: step 0 is out, but the sim does not step
        assert 0.0 in g.mon.states and g.mon.last_time() == 0.0, g.mon.last_time()
        levels = {m.get("unexpected_publisher", "") for m in [g.mon.diag["ftc_sim"]]}
        assert any(who in v for v in levels), g.mon.diag["ftc_sim"]
        _drop_stray(g, stray)
        assert g.mon.spin_until(lambda: g.mon.last_time() >= T_F - 1e-9, 120), g.logs()
        assert g.mon.spin_until(lambda: "replan" in g.mon.diag.get("ftc_supervisor", {}), 10)
        g.mon.node.destroy_subscription(reader)
    finally:
        codes = g.close()
    assert named_after <= 1.0, named_after
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    assert g.mon.diag["ftc_supervisor"]["failures"] == "1"      # no false joint_2 failure
    _equal_to_offline(g, _offline())


def test_a_stray_controller_joining_in_phase_2_is_ignored_and_the_run_ends_as_offline(tmp_path):
    """A second node that answers every state with its own command, for 2 s of phase 2."""
    from sensor_msgs.msg import JointState
    from ftc_ros.mapping import effort_command_to_msg, joint_state_from_msg
    t_f = 12.0          # long enough that the run is still in phase 2 when the stray is matched
    g = Graph(tmp_path, {"scenario.t_final": t_f, "sim.expected_subscribers": 3})
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 5.2, 120), g.logs()
        stray = _stray_node(g, "rogue_controller")
        cmd = stray.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        answered = []

        def answer(msg):
            t = joint_state_from_msg(msg)[0]
            cmd.publish(effort_command_to_msg(t, np.full(6, 5.0)))
            answered.append(t)
        stray.create_subscription(JointState, qos.TOPIC_STATE, answer, qos.READER)
        t_appear = time.monotonic()
        who = "/rogue_controller"
        assert g.mon.spin_until(lambda: _named(g, "ftc_sim", who, qos.TOPIC_COMMAND), 5.0)
        named_after = time.monotonic() - t_appear
        g.mon.spin_until(lambda: False, 0.5)      # the states already in flight arrive
        t_held = g.mon.last_time()
        g.mon.spin_until(lambda: False, 1.5)
        held = g.mon.last_time() - t_held         # the sim must not step meanwhile
        _drop_stray(g, stray)
        assert g.mon.spin_until(lambda: g.mon.last_time() >= t_f - 1e-9, 120), g.logs()
    finally:
        codes = g.close()
    assert answered, "the stray never saw a state: the test proves nothing"
    assert named_after <= 1.0, named_after
    assert held == 0.0 and 5.0 < t_held < t_f, (held, t_held)     # held in phase 2
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    _equal_to_offline(g, _offline(t_f))


def _endpoints(node, name):
    """What the graph shows of a node: publishers, subscriptions, services, clients."""
    ignore = {"/rosout", "/parameter_events"}
    try:
        pubs = {t for t, _ in node.get_publisher_names_and_types_by_node(name, "/")}
        subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, "/")}
        srvs = {t for t, _ in node.get_service_names_and_types_by_node(name, "/")}
        clis = {t for t, _ in node.get_client_names_and_types_by_node(name, "/")}
    except Exception:  # noqa: BLE001 - the graph does not know the node yet
        return None
    own = {s for s in srvs if s.startswith(f"/{name}/")
           and ("parameter" in s or s.endswith("/get_type_description"))}
    return pubs - ignore, subs - ignore, srvs - own, clis


def _expected(name, iface):
    pubs = set(iface["publish"])
    if name == "ftc_sim":
        pubs.discard(qos.TOPIC_TRUTH)          # only with noisy sensors
    pubs.discard(qos.TOPIC_ROS2_CONTROL_COMMAND)   # only with interface.commands ros2_control
    subs = set(iface["subscribe"]) - {qos.TOPIC_ROS2_CONTROL_COMMAND}   # sim.interface ros2_control
    return pubs, subs, set(iface["reply"]), set(iface["request"])


@pytest.mark.realtime
def test_a_realtime_sim_brakes_while_a_stray_publishes_commands(tmp_path):
    """Realtime: the test is the controller (an allowed name); a stray joins the command
    topic: the sim brakes and says why; when the stray leaves, the commands move it again."""
    from sensor_msgs.msg import JointState
    from ftc_ros.mapping import effort_command_to_msg
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 60.0, "fault.joint": 0,
                         "sim.wait_for_supervisor": False},
              which=(("ftc_sim_node", "ftc_sim"),))
    try:
        ctrl = _stray_node(g, "ftc_controller")
        pub = ctrl.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        tau = np.zeros(6)
        tau[0] = 2.0
        ctrl.create_timer(0.01, lambda: pub.publish(
            effort_command_to_msg(max(g.mon.last_time(), 0.0), tau)))

        def brakes():
            return g.mon.diag.get("ftc_sim", {}).get("brakes")
        assert g.mon.spin_until(lambda: brakes() == "False" and g.mon.last_time() > 1.0, 30), \
            g.mon.diag
        stray = _stray_node(g, "stray")
        stray_pub = stray.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        stray.create_timer(0.01, lambda: stray_pub.publish(
            effort_command_to_msg(max(g.mon.last_time(), 0.0), -tau)))
        assert g.mon.spin_until(lambda: brakes() == "True" and _named(
            g, "ftc_sim", "/stray", qos.TOPIC_COMMAND), 5.0), g.mon.messages.get("ftc_sim")
        g.mon.spin_until(lambda: False, 0.5)
        t0 = g.mon.last_time()
        v_held = g.mon.states[t0][2]
        _drop_stray(g, stray)
        assert g.mon.spin_until(lambda: brakes() == "False", 10.0), g.mon.diag
        # the commands are stamped with the monitor's last state: under load it lags, a
        # command can arrive older than sim.command_timeout and the brakes catch it again,
        # so the arm is given a few seconds (not a fixed 0.5 s) to move
        g.mon.spin_until(lambda: np.abs(g.mon.states[g.mon.last_time()][2]).max() > 0.0, 5.0)
        v_after = g.mon.states[g.mon.last_time()][2]
    finally:
        codes = g.close()
    assert codes["ftc_sim"] == 0 and "Traceback" not in g.logs()
    assert np.abs(v_held).max() == 0.0                # held by the brakes
    assert np.abs(v_after).max() > 0.0                # released: the arm moves again
    assert any("unexpected publisher on /ftc/effort_command" in m
               for m in g.mon.messages["ftc_sim"]), g.mon.messages["ftc_sim"]


def test_the_running_nodes_match_the_interface_table(tmp_path):
    g = Graph(tmp_path, {"scenario.t_final": 0.5, "sim.expected_subscribers": 3})
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 0.5 - 1e-9, 60), g.logs()
        # the graph fills in as discovery goes: wait until it shows every node whole
        ok = g.mon.spin_until(lambda: all(_endpoints(g.mon.node, n) == _expected(n, i)
                                          for n, i in qos.INTERFACES.items()), 15.0)
        seen = {n: _endpoints(g.mon.node, n) for n in qos.INTERFACES}
    finally:
        g.close()
    assert ok, {n: (seen[n], _expected(n, i)) for n, i in qos.INTERFACES.items()}


def test_the_sros2_policy_grants_exactly_the_interface_table(tmp_path):
    import sys
    import xml.etree.ElementTree as ET
    import pathlib
    root = pathlib.Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "tools"))
    import sros2_policy
    text = sros2_policy.policy()
    assert (root / "docker" / "sros2" / "ftc.policy.xml").read_text() == text, \
        "run tools/sros2_policy.py"
    doc = ET.fromstring(text)
    enclaves = {c.get("path"): c for c in doc.iter("context")}
    assert set(enclaves) == {f"/ftc/{n}" for n in qos.INTERFACES}      # one per node
    for name, iface in qos.INTERFACES.items():
        prof = enclaves[f"/ftc/{name}"].find("profiles/profile")
        assert prof.get("node") == name
        got = {"publish": set(), "subscribe": set(), "reply": set(), "request": set()}
        for block in prof.findall("topics"):
            for kind in ("publish", "subscribe"):
                if block.get(kind) == "ALLOW":
                    got[kind] |= {t.text for t in block.findall("topic")}
        for block in prof.findall("services"):
            for kind in ("reply", "request"):
                if block.get(kind) == "ALLOW":
                    got[kind] |= {s.text for s in block.findall("service")}
        common_pub = {"/rosout", "/parameter_events"}
        assert got["publish"] - common_pub == set(iface["publish"]), name
        assert got["subscribe"] - {"/parameter_events"} == set(iface["subscribe"]), name
        assert {s for s in got["reply"] if not s.startswith("~/")} == set(iface["reply"]), name
        assert got["request"] == set(iface["request"]), name
        # nothing is granted on a topic another node owns
        owners = allowed_publishers(Params.defaults())
        for t in got["publish"] - common_pub:
            assert owners[t] == (name,) or name in owners[t], (name, t)
