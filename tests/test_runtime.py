"""Process plumbing in ftc_ros.runtime / diagnostics: lean executors, QoS checks, signals."""

from __future__ import annotations

import types

import pytest

from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ftc_ros import qos
from ftc_ros.diagnostics import qos_problems

from ros_graph import Graph


def _peer(reliability, topic_type="sensor_msgs/msg/JointState", gid=(1, 2, 3)):
    return types.SimpleNamespace(node_name="other", topic_type=topic_type, endpoint_gid=gid,
                                 qos_profile=QoSProfile(depth=10, reliability=reliability))


def test_qos_problems_names_incompatible_reliability_and_type():
    best_effort = _peer(ReliabilityPolicy.BEST_EFFORT)
    reliable = _peer(ReliabilityPolicy.RELIABLE, gid=(4,))
    wrong_type = _peer(ReliabilityPolicy.RELIABLE, "std_msgs/msg/Header", gid=(5,))
    # our reliable subscription: the best-effort publisher cannot serve it
    got = qos_problems(qos.READER, "sensor_msgs/msg/JointState",
                       [best_effort, reliable, wrong_type], we_publish=False)
    assert [k[0] for k, _ in got] == [(1, 2, 3), (5,)]
    assert "publisher of node 'other' has incompatible QoS" in got[0][1]
    assert "best effort publisher and reliable subscription" in got[0][1].lower()
    assert "uses type std_msgs/msg/Header" in got[1][1]
    # our reliable publisher serves a best-effort subscription: compatible
    assert qos_problems(qos.STATE, "sensor_msgs/msg/JointState", [best_effort],
                        we_publish=True) == []


def test_the_qos_check_reads_a_topics_peers_only_when_their_count_changed():
    """A new peer with incompatible QoS is named at the next check; a check that finds the
    same counts reads no endpoint list (all of a node's lists: 1-2.5 ms every 2 s)."""
    from ftc_ros.diagnostics import Diagnostics
    reads = []
    peers = [_peer(ReliabilityPolicy.RELIABLE)]
    sub = types.SimpleNamespace(topic_name="/joint_states", msg_type=JointState,
                                qos_profile=qos.READER)
    node = types.SimpleNamespace(
        publishers=[], subscriptions=[sub], create_publisher=lambda *a: None,
        create_timer=lambda *a, **k: None, count_publishers=lambda t: len(peers),
        get_publishers_info_by_topic=lambda t: reads.append(t) or list(peers),
        get_logger=lambda: types.SimpleNamespace(warning=lambda m: None))
    diag = Diagnostics(node, "probe")
    assert diag.check_qos() == [] and len(reads) == 1
    assert diag.check_qos() == [] and len(reads) == 1       # same count: no list read
    peers.append(_peer(ReliabilityPolicy.BEST_EFFORT, gid=(9,)))
    new = diag.check_qos()
    assert len(reads) == 2 and len(new) == 1 and "incompatible QoS" in new[0]


def test_drop_event_handlers_removes_every_qos_event_waitable(monkeypatch):
    import rclpy
    from ftc_ros.runtime import drop_event_handlers
    from ros_graph import fresh_domain_id
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain_id())
    try:
        node = rclpy.create_node("ftc_lean_test", context=ctx,
                                 start_parameter_services=False)
        node.create_publisher(JointState, "/lean/a", qos.STATE)
        node.create_subscription(JointState, "/lean/b", lambda m: None, qos.STATE)
        before = len(list(node.waitables))
        assert before >= 4                       # 2 per endpoint (+ /parameter_events)
        monkeypatch.setenv("FTC_QOS_EVENTS", "1")
        assert drop_event_handlers(node) == 0 and len(list(node.waitables)) == before
        monkeypatch.delenv("FTC_QOS_EVENTS")
        assert drop_event_handlers(node) == before
        assert list(node.waitables) == []
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_node_reports_peers_it_cannot_match(tmp_path):
    """With rclpy's QoS event handlers dropped, the graph check still names an incompatible
    publisher (best effort on the reliable /joint_states) and a wrong type, once each."""
    g = Graph(tmp_path, which=(("ftc_supervisor_node", "ftc_supervisor"),), streams=("diag",))
    try:
        node = g.mon.node
        node.create_publisher(JointState, qos.TOPIC_STATE,
                              QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        node.create_publisher(Header, qos.TOPIC_COMMAND, qos.COMMAND)
        log = tmp_path / "ftc_supervisor.log"

        def reported():
            text = log.read_text()
            return ("/joint_states: publisher of node" in text and "incompatible QoS" in text
                    and "/ftc/effort_command: publisher of node" in text
                    and "uses type std_msgs/msg/Header" in text)
        assert g.mon.spin_until(reported, 30), log.read_text()
        g.mon.spin_until(lambda: False, 4.5)     # two more checks: nothing reported twice
        text = log.read_text()
        # ... and counted on /diagnostics, as the README says (the 1 Hz heartbeat carries it)
        assert g.mon.spin_until(lambda: g.mon.diag.get("ftc_supervisor", {}).get(
            "dropped.incompatible_qos") == "2", 5.0), g.mon.diag
    finally:
        codes = g.close()
    assert codes["ftc_supervisor"] == 0
    assert text.count("incompatible QoS") == 1 and text.count("uses type") == 1, text
    assert "Traceback" not in text


def test_a_teardown_that_hangs_ends_the_process_itself(tmp_path):
    """rclpy's destroy_node hung in CI after a clean stop (each node once), in C++ and
    holding the GIL, so no Python thread could end it.  Once the node's own work is closed,
    a teardown still running after TEARDOWN_GRACE_S ends the process with the node's exit
    code from a native timer, after dumping the stacks.  The hang here holds the GIL too
    (a PyDLL call does not release it): a threading.Timer never fires on it."""
    import signal
    import subprocess
    import sys
    import time
    from ftc_ros.procs import ros_env
    from ros_graph import fresh_domain_id
    code = (
        "import ctypes, sys\n"
        "from rclpy.node import Node\n"
        "from ftc_ros.runtime import run\n"
        "class Stuck(Node):\n"
        "    def __init__(self):\n"
        "        super().__init__('stuck')\n"
        "        print('up', flush=True)\n"
        "    def close(self):\n"
        "        print('closed', flush=True)\n"
        "    def destroy_node(self):\n"
        "        ctypes.PyDLL(None).sleep(60)\n"
        "sys.exit(run(Stuck, ['stuck']))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=ros_env(fresh_domain_id()),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout.readline().strip() == "up"
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    assert proc.returncode == 0 and "closed" in out, out
    # faulthandler's dump names the hung frame
    assert "Timeout" in out and "destroy_node" in out and "_rclpy_teardown" in out, out
    assert took < 9.0, (took, out)


def test_nodes_composed_are_built_in_order_and_a_bad_one_ends_them_all(tmp_path):
    """run() given several factories (ftc_compose): one executor spins them all; when one
    cannot be built (a bad configuration) the ones built before it are closed and
    destroyed, and the process exits 2 with the one clear line."""
    import subprocess
    import sys
    from ftc_ros.procs import ros_env
    from ros_graph import fresh_domain_id
    code = (
        "import sys\n"
        "from rclpy.node import Node\n"
        "from ftc_ros.runtime import run\n"
        "class A(Node):\n"
        "    def __init__(self):\n"
        "        super().__init__('a')\n"
        "        print('built a', flush=True)\n"
        "    def close(self):\n"
        "        print('closed a', flush=True)\n"
        "    def destroy_node(self):\n"
        "        print('destroyed a', flush=True)\n"
        "        super().destroy_node()\n"
        "def bad():\n"
        "    raise ValueError('b: no such arm')\n"
        "def never():\n"
        "    print('built c', flush=True)\n"
        "sys.exit(run([A, bad, never], ['composed']))\n")
    res = subprocess.run([sys.executable, "-c", code], env=ros_env(fresh_domain_id()),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stdout.split() == ["built", "a", "closed", "a", "destroyed", "a"], res.stdout
    assert "composed: error: b: no such arm" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("cancel", [False, True])
def test_the_exit_timer_needs_no_gil_and_can_be_cancelled(cancel):
    """ExitTimer ends a process stuck in C code that holds the GIL, with the code given;
    cancelled, it does nothing."""
    import subprocess
    import sys
    from ftc_ros.exit_timer import native_supported
    assert native_supported()            # the machines this project runs on
    code = (
        "import ctypes, time\n"
        "from ftc_ros.exit_timer import ExitTimer\n"
        "t = ExitTimer(0.6, 7).start()\n"
        f"if {cancel}: t.cancel()\n"
        "ctypes.PyDLL(None).sleep(2)\n"
        "print('woke', flush=True)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=30)
    if cancel:
        assert (proc.returncode, proc.stdout.strip()) == (0, "woke"), proc
    else:
        assert proc.returncode == 7 and "woke" not in proc.stdout, proc
        assert "Timeout" in proc.stderr, proc.stderr


def test_dds_defaults_set_loopback_and_ftcs_fast_dds_profile_but_keep_the_users():
    """Every process gets LOCALHOST discovery and ftc's Fast DDS profile (reliable writers
    heartbeat every 100 ms: a lockstep start waited up to 3 s for the acknowledgement of
    step 0 at Fast DDS's default); a value the environment already has wins."""
    import xml.etree.ElementTree as ET
    from ftc_ros.dds_env import PROFILE, dds_defaults
    from ftc_ros.procs import ros_env
    env = dds_defaults({})
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "FASTRTPS_DEFAULT_PROFILES_FILE": PROFILE}
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    writer = ET.parse(PROFILE).getroot().find("f:data_writer", ns)
    assert writer.get("is_default_profile") == "true"
    hb = writer.find("f:times/f:heartbeatPeriod", ns)
    assert (int(hb.find("f:sec", ns).text), int(hb.find("f:nanosec", ns).text)) == (0, 100_000_000)
    assert dds_defaults({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})[
        "FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"
    assert ros_env(7)["FASTRTPS_DEFAULT_PROFILES_FILE"]        # the started nodes get it too


def test_a_restarted_node_listens_on_a_port_of_its_own(tmp_path):
    """restart_profile: ftc's profile (its writers' heartbeat kept) plus a fixed participant
    id, which Fast DDS takes: the process's shared-memory port is the one of that id (7411 +
    250 x domain + 2 x id), not the one a killed process left (eProsima/Fast-DDS#5053)."""
    import subprocess
    import sys
    import xml.etree.ElementTree as ET

    from ftc_ros.dds_env import RESTART_PARTICIPANT_ID, restart_profile
    from ftc_ros.procs import ros_env
    from ros_graph import fresh_domain_id
    path = restart_profile(str(tmp_path))
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(path).getroot()
    assert root.find("f:data_writer/f:times/f:heartbeatPeriod", ns) is not None
    part = root.find("f:participant", ns)
    assert part.get("is_default_profile") == "true"
    assert int(part.find("f:rtps/f:participantID", ns).text) == RESTART_PARTICIPANT_ID
    domain = fresh_domain_id()
    port = f"/dev/shm/fastrtps_port{7411 + 250 * domain + 2 * RESTART_PARTICIPANT_ID}"
    code = ("import os, sys, rclpy; rclpy.init(); n = rclpy.create_node('restarted'); "
            f"print(os.path.exists({port!r}), flush=True); rclpy.shutdown()")
    env = dict(ros_env(domain), FASTRTPS_DEFAULT_PROFILES_FILE=path)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.stdout.strip() == "True", (out.stdout, out.stderr)


def test_the_heap_a_node_starts_with_is_frozen_out_of_the_collector():
    import gc

    from ftc_ros.runtime import quiet_heap
    gc.unfreeze()
    try:
        quiet_heap()
        # everything alive now (this test process's modules: thousands of objects) is
        # skipped by every later collection
        assert gc.get_freeze_count() > 10000
        assert gc.get_count()[2] == 0
    finally:
        gc.unfreeze()


def test_a_callback_that_holds_the_loop_has_its_stack_logged_while_it_runs(capfd):
    """StallWatch: a callback past its limit gets every thread's stack on stderr, once; a
    quick one gets nothing."""
    import time

    from ftc_ros.runtime import StallWatch
    watch = StallWatch(0.05, "test_node")

    def quick():
        watch.enter()
        watch.leave()

    def stuck_in_a_long_step():
        watch.enter()
        time.sleep(0.3)
        watch.leave()
    for _ in range(100):
        quick()
    time.sleep(0.1)
    assert watch.dumps == 0 and capfd.readouterr().err == ""
    stuck_in_a_long_step()
    time.sleep(0.1)
    err = capfd.readouterr().err
    assert watch.dumps == 1, err
    assert "[test_node]: a callback has run for" in err
    assert "stuck_in_a_long_step" in err          # where it was held, not where it ended
