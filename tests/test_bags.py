"""MCAP record / replay / report, checked with an independent reader (mcap_ros2)."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import time

import numpy as np
import pytest

from ftc_core.params import load
from ftc_core.scenario import run_offline
from ftc_ros.procs import executable, ros_env

from ros_graph import CONFIG, Graph, fresh_domain_id

T_F = 6.0   # nominal, failure at 2.5 s, phase 1 to 5 s, the first phase-2 cycle


def _start_recorder(env, path, extra=()):
    return subprocess.Popen([executable("ftc_record"), "-o", str(path), "--params-file", CONFIG,
                             "--set", f"scenario.t_final={T_F}", *extra], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _controller_reports_after_recorder(g, n: int, timeout: float) -> bool:
    """n of the controller's /diagnostics reports (one a second; each carries its plan,
    which ftc_report reads) since the recorder's /diagnostics reader is in the graph.  Its
    match with the controller's writer comes on its own time -- a run of 2 s can end before
    it, and the bag then has no controller report -- and a discovery sample lost at the
    start is sent again on the next heartbeat of Fast DDS's discovery writers (3 s by
    default): n = 4 covers one."""
    from diagnostic_msgs.msg import DiagnosticArray

    from ftc_ros import qos
    node = g.mon.node
    if not g.mon.spin_until(lambda: any(
            i.node_name == "ftc_record"
            for i in node.get_subscriptions_info_by_topic(qos.TOPIC_DIAGNOSTICS)), timeout):
        return False
    seen = [0]

    def count(msg) -> None:
        seen[0] += sum(st.name == "ftc_controller" for st in msg.status)
    sub = node.create_subscription(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, count, qos.DIAGNOSTICS)
    try:
        return g.mon.spin_until(lambda: seen[0] >= n, timeout)
    finally:
        node.destroy_subscription(sub)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bag")
    bag = tmp / "run.mcap"
    dom = fresh_domain_id()
    env = ros_env(dom)
    rec = _start_recorder(env, bag)
    g = Graph(tmp, {"scenario.t_final": T_F, "sim.expected_subscribers": 4}, domain_id=dom)
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= T_F - 1e-9, 120), g.logs()
        # the failure the supervisor counts has reached the monitor too (on a loaded machine
        # its /ftc/fault reader can match after the run)
        assert g.mon.spin_until(lambda: g.mon.faults and g.mon.diag.get(
            "ftc_supervisor", {}).get("failures") == "1", 15), (g.mon.diag, g.mon.faults)
        assert _controller_reports_after_recorder(g, 4, 30), g.logs()
    finally:
        g.close()
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, out
    return bag, g


@pytest.fixture(scope="module")
def recorded_in_sim(tmp_path_factory):
    """The same run recorded by the recorder composed into the sim (sim.record)."""
    tmp = tmp_path_factory.mktemp("bag_in_sim")
    bag = tmp / "run.mcap"
    g = Graph(tmp, {"scenario.t_final": T_F, "sim.record": str(bag)}, domain_id=fresh_domain_id())
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= T_F - 1e-9, 120), g.logs()
    finally:
        g.close()
    assert g.procs["ftc_sim"].returncode == 0, g.logs()
    return bag, g


@pytest.fixture(params=["ftc_record", "sim.record"])
def any_bag(request):
    return request.getfixturevalue("recorded" if request.param == "ftc_record"
                                   else "recorded_in_sim")


def test_a_bag_recorded_in_the_sim_holds_what_ftc_record_holds(recorded, recorded_in_sim):
    """The same lockstep run twice: the composed recorder wrote every topic ftc_record
    wrote, and the step's topics (what the sim published or took) equal its, message for
    message (decoded: rclpy's serializer leaves the CDR's alignment padding as it finds the
    buffer, so the bytes of two equal messages may differ there)."""
    from rclpy.serialization import deserialize_message
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.schema import message_class
    a, b = (read_bag(str(r[0])) for r in (recorded, recorded_in_sim))
    assert set(a.topics()) == set(b.topics())
    for topic in ("/joint_states", "/ftc/effort_command", "/ftc/supervisor/step", "/clock"):
        cls = message_class(a.type_of(a.topics()[topic].id))
        # (a re-offered state, a re-answer: what DDS delivered; the last per stamp)
        # (the answer to t_f's state can come after the recorders have stopped: left out)
        by_stamp = [{m.publish_time: deserialize_message(m.data, cls) for m in bag.messages
                     if m.channel_id == bag.topics()[topic].id
                     and m.publish_time < round(T_F * 1e9)} for bag in (a, b)]
        assert len(by_stamp[0]) == int(round(T_F / 0.01))
        assert by_stamp[0] == by_stamp[1], topic


def test_independent_reader_accepts_the_bag(any_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag, _ = any_bag
    with open(bag, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert summary is not None and summary.statistics.message_count > 0
        assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        for sc in summary.schemas.values():
            assert sc.encoding == "ros2msg"
        topics = {}
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert "reliability: reliable" in ch.metadata["offered_qos_profiles"]
            topics[ch.topic] = ch
        assert {"/joint_states", "/ftc/effort_command", "/ftc/fault", "/diagnostics",
                "/clock"} <= set(topics)
        assert "durability: transient_local" in topics["/ftc/fault"].metadata["offered_qos_profiles"]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "rosbag2" in meta and "serialized_metadata" in meta["rosbag2"]
        stamps = set()
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=["/joint_states"]):
            assert list(decoded.name) == [f"joint_{i}" for i in range(1, 7)]
            stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
            assert message.publish_time == stamp      # publish_time = the message's stamp
            stamps.add(stamp)
        # every step is in the bag (a re-offered sample may appear twice, as DDS delivered it)
        assert len(stamps) == int(round(T_F / 0.01)) + 1


def test_report_of_bag_equals_offline(any_bag, tmp_path):
    bag, _ = any_bag
    res = subprocess.run([executable("ftc_report"), str(bag), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "result.json").read_text())
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_F})).result
    for key in ("q_desired", "q_final", "qdot_final", "p_final", "tau_peak"):
        assert np.allclose(rep[key], off[key], atol=1e-9), key
    assert rep["fault"]["detected_at"] == pytest.approx(off["fault"]["detected_at"], abs=1e-9)
    assert rep["phase1"]["qA_error_at_T1"] == pytest.approx(off["phase1"]["qA_error_at_T1"], abs=1e-12)
    kinds = {e["kind"] for e in rep["timeline"]}
    assert {"fault", "phase", "replan"} <= kinds
    assert (tmp_path / "timeline.txt").exists() and (tmp_path / "fig6_joint1_phase2.png").exists()
    # the animation: an animated GIF, one frame per 0.25 s of the run, under 2 MB
    from PIL import Image
    from ftc_core.animation import frame_times
    gif = tmp_path / "recovery.gif"
    im = Image.open(gif)
    n_states = int(round(T_F / 0.01)) + 1
    assert im.format == "GIF" and im.is_animated
    assert im.n_frames == len(frame_times(np.arange(n_states) * 0.01)) == int(T_F / 0.25) + 1
    assert gif.stat().st_size <= 2_000_000


def _offered_again_before_its_command(src, dst, k: int) -> None:
    """src rewritten as a loaded recorder can receive a lockstep step: state k twice more
    (the sim offering it again) before the command k-1 it is judged with."""
    from ftc_ros.bag.info import _copy
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.writer import BagWriter
    bag = read_bag(str(src))
    ids = {t: ch.id for t, ch in bag.topics().items()}
    t_ns = lambda j: j * 10_000_000            # noqa: E731 - the 10 ms steps' stamps
    state = next(m for m in bag.messages if m.channel_id == ids["/joint_states"]
                 and m.publish_time == t_ns(k))
    cmd = next(m for m in bag.messages if m.channel_id == ids["/ftc/effort_command"]
               and m.publish_time == t_ns(k - 1))
    late = [dataclasses.replace(state, log_time=state.log_time + i) for i in (1, 2)]
    late.append(dataclasses.replace(cmd, log_time=state.log_time + 3))
    bag.messages = sorted([m for m in bag.messages if m is not cmd] + late,
                          key=lambda m: m.log_time)
    w = BagWriter(str(dst))
    _copy(bag, w)
    w.close()


def test_replay_into_fresh_supervisor_detects_the_same(recorded, tmp_path):
    """Replayed step by step (--message-order sent), the bag's detection is found again,
    even where the recorder received a state offered again before its command (the step
    after the failure here: a residual restarted there never sees it, the commands after
    the detection give the free joint no torque)."""
    recorded_bag, g_live = recorded
    live = g_live.mon.faults[0]
    bag = tmp_path / "offered_again.mcap"
    _offered_again_before_its_command(recorded_bag, bag, k=int(round(live.time / 0.01)))
    dom = fresh_domain_id()
    g = Graph(tmp_path, {"scenario.t_final": T_F}, which=(("ftc_supervisor_node", "ftc_supervisor"),),
              domain_id=dom)
    try:
        # the supervisor's /diagnostics reaches this monitor (its heartbeat) before the
        # replay whose naming on it is awaited starts
        assert g.mon.spin_until(lambda: "ftc_supervisor" in g.mon.diag, 30), g.logs()
        player = subprocess.Popen([executable("ftc_replay"), str(bag), "--topics", "/joint_states",
                                   "/ftc/effort_command", "--rate", "1", "--wait-subscribers", "2",
                                   "--as-recorded", "--message-order", "sent"],
                                  env=ros_env(dom), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        ok = g.mon.spin_until(lambda: bool(g.mon.faults), 60)
        out, _ = player.communicate(timeout=60)
    finally:
        g.close()
    assert ok, out + g.logs()
    d = g.mon.faults[0]
    assert (d.joint, d.mode) == (live.joint, live.mode)
    assert d.time == pytest.approx(live.time, abs=1e-9)


def test_a_replay_not_marked_as_recorded_is_a_stray_to_the_supervisor(recorded, tmp_path):
    """A bag replayed onto a live domain must not be taken for the arm: without
    --as-recorded the replay's node is named on /diagnostics and nothing it sends is judged."""
    bag, _ = recorded
    dom = fresh_domain_id()
    g = Graph(tmp_path, {"scenario.t_final": T_F}, which=(("ftc_supervisor_node", "ftc_supervisor"),),
              domain_id=dom)
    try:
        # the supervisor's /diagnostics reaches this monitor (its heartbeat) before the
        # replay whose naming on it is awaited starts
        assert g.mon.spin_until(lambda: "ftc_supervisor" in g.mon.diag, 30), g.logs()
        player = subprocess.Popen([executable("ftc_replay"), str(bag), "--topics", "/joint_states",
                                   "/ftc/effort_command", "--rate", "1", "--wait-subscribers", "2"],
                                  env=ros_env(dom), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        named = g.mon.spin_until(lambda: any("unexpected publisher /ftc_replay" in m for m in
                                             g.mon.messages.get("ftc_supervisor", [])), 30)
        out, _ = player.communicate(timeout=60)
        g.mon.spin_until(lambda: False, 1.0)
        sup = dict(g.mon.diag.get("ftc_supervisor", {}))
    finally:
        g.close()
    assert named, g.logs()
    assert "published" in out and not g.mon.faults and sup.get("fault") == "none", sup
    assert int(sup["dropped.unexpected_publisher"]) > 500, sup       # every sample dropped


def test_sigkill_leaves_a_recoverable_bag(tmp_path):
    dom = fresh_domain_id()
    env = ros_env(dom)
    bag = tmp_path / "killed.mcap"
    rec = subprocess.Popen([executable("ftc_record"), "-o", str(bag), "/joint_states",
                            "--chunk-size", "16384"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    g = Graph(tmp_path, {"scenario.t_final": 8.0, "sim.expected_subscribers": 4}, domain_id=dom)
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 8.0 - 1e-9, 120), g.logs()
        time.sleep(0.3)
    finally:
        rec.send_signal(signal.SIGKILL)   # always: the point of the test, and the clean-up
        rec.wait(10)
        g.close()
    info = subprocess.run([executable("ftc_bag"), "info", str(bag)], capture_output=True, text=True)
    assert info.returncode == 0 and "TRUNCATED" in info.stdout, info.stdout + info.stderr
    fixed = tmp_path / "fixed.mcap"
    res = subprocess.run([executable("ftc_bag"), "recover", str(bag), "-o", str(fixed)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    from mcap.reader import make_reader
    with open(fixed, "rb") as fh:
        n = make_reader(fh).get_summary().statistics.message_count
    # all but (at most) the last open 16 KiB chunk (~50 JointState samples)
    assert 801 - 80 <= n <= 801 + 80


@pytest.mark.parametrize("case", ["missing", "not_mcap", "truncated", "unknown_topic", "no_states"])
def test_bad_bags_are_clear_errors(recorded, tmp_path, case):
    bag, _ = recorded
    if case == "missing":
        path, tool, extra = tmp_path / "nope.mcap", "ftc_report", ["--out", str(tmp_path)]
    elif case == "not_mcap":
        path = tmp_path / "x.mcap"
        path.write_text("hello")
        tool, extra = "ftc_report", ["--out", str(tmp_path)]
    elif case == "truncated":
        data = bag.read_bytes()
        path = tmp_path / "cut.mcap"
        path.write_bytes(data[: len(data) // 2])
        tool, extra = "ftc_report", ["--out", str(tmp_path), "--no-figures"]
    elif case == "unknown_topic":
        path, tool, extra = bag, "ftc_replay", ["--topics", "/nonexistent"]
    else:
        from ftc_ros.bag.reader import read_bag
        from ftc_ros.bag.writer import BagWriter
        src = read_bag(str(bag), ["/clock"])
        path = tmp_path / "clock_only.mcap"
        w = BagWriter(str(path))
        for cid, ch in src.channels.items():
            if ch.topic == "/clock":
                sc = src.schemas[ch.schema_id]
                c = w.channel(ch.topic, sc.name, sc.data.decode(), "")
        for m in src.messages:
            w.write(c, m.log_time, m.data, m.publish_time)
        w.close()
        tool, extra = "ftc_report", ["--out", str(tmp_path)]
    res = subprocess.run([executable(tool), str(path), *extra], capture_output=True, text=True,
                         timeout=120, env=ros_env(fresh_domain_id()))
    assert "Traceback" not in res.stderr
    if case == "truncated":
        assert res.returncode == 0 and "truncated" in res.stderr   # reports what it could read
    else:
        assert res.returncode != 0 and "error" in res.stderr, res.stderr


def _bag_stamps(path) -> set[int]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return {d.header.stamp.sec * 10**9 + d.header.stamp.nanosec
                for _, _, _, d in reader.iter_decoded_messages(topics=["/joint_states"])}


def test_a_hand_started_recording_of_a_lockstep_run_holds_every_step(tmp_path):
    """As the README shows it: ftc_record started first by hand (no --params-file, no
    AMENT_PREFIX_PATH), then the three nodes with their default sim.expected_subscribers.
    The recorder subscribes ftc's topics at once and the sim waits for every /joint_states
    reader it sees, so all 3501 states of the 35 s run are in the bag."""
    dom = fresh_domain_id()
    env = ros_env(dom)
    env.pop("AMENT_PREFIX_PATH", None)
    bag = tmp_path / "hand.mcap"
    rec, head = _started_recorder(["-o", str(bag)], env)   # started (and ready) before the nodes
    g = Graph(tmp_path, {"scenario.t_final": 35.0, "sim.expected_subscribers": 0},
              domain_id=dom)
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 35.0 - 1e-9, 300), g.logs()
        assert g.mon.spin_until(lambda: "finished" in " ".join(g.mon.messages.get("ftc_sim", [])),
                                10.0)
    finally:
        g.close()
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, out
    assert "not recording" not in out and "not found" not in out, out
    assert len(_bag_stamps(bag)) == 3501


def test_recorder_without_ament_prefix_path_finds_the_definitions(tmp_path):
    """The definitions are found where the wheels put them (the venv's share/)."""
    from ftc_ros.bag.schema import ros2msg_schema
    env = ros_env(fresh_domain_id())
    env.pop("AMENT_PREFIX_PATH", None)
    code = ("from ftc_ros.bag.schema import ros2msg_schema as s;"
            "print(len(s('sensor_msgs/msg/JointState')))")
    import sys
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and int(res.stdout) == len(ros2msg_schema(
        "sensor_msgs/msg/JointState")), res.stderr


def _started_recorder(args: list[str], env: dict) -> tuple[subprocess.Popen, str]:
    """ftc_record, returned once it says "recording to" (its known topics are subscribed by
    then), with what it printed so far.  A fixed 2 s was not enough on a loaded CI machine:
    the SIGINT hit its imports (a KeyboardInterrupt traceback)."""
    rec = subprocess.Popen([executable("ftc_record")] + args, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    head = []
    for line in rec.stdout:
        head.append(line)
        if "recording to" in line:
            break
    return rec, "".join(head)


def test_a_recording_that_captured_nothing_is_an_error(tmp_path):
    env = ros_env(fresh_domain_id())           # a domain where nothing is published
    bag = tmp_path / "empty.mcap"
    rec, head = _started_recorder(["-o", str(bag)], env)
    rec.send_signal(signal.SIGINT)
    out, _ = rec.communicate(timeout=30)
    out = head + out
    assert rec.returncode not in (0, None), out
    assert "no message was recorded" in out and "Traceback" not in out


def test_a_recorder_that_cannot_find_a_definition_refuses_to_start(tmp_path):
    env = ros_env(fresh_domain_id())
    env["AMENT_PREFIX_PATH"] = str(tmp_path)   # and the interpreter's prefix hidden, below
    code = ("import sys, ftc_ros.bag.schema as s; s._share_dirs = lambda: [];"
            "s._module_share = lambda pkg: None;"
            "from ftc_ros.bag.recorder import main; sys.exit(main(['-o', sys.argv[1]]))")
    import sys
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.mcap")], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "cannot record /joint_states" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------ the arm in the bag
def _decoded(bag, topics):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [(ch.topic, msg, dec) for _, ch, msg, dec in
                reader.iter_decoded_messages(topics=topics)]


def _tf_matches_fk(bag) -> int:
    """Every /tf message, decoded by mcap_ros2 (not ftc's code), chained from the root to
    dh_frame_6, equals ftc's FK of the /joint_states sample with the same stamp; returns how
    many were checked."""
    import pinocchio as pin
    from ftc_core.robot import Robot
    robot = Robot()
    f6 = robot.model.getFrameId("dh_frame_6")
    states, tfs, static = {}, {}, {}
    for topic, msg, dec in _decoded(bag, ["/joint_states", "/tf", "/tf_static"]):
        if topic == "/joint_states":
            states[dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec] = np.array(dec.position)
        else:
            for t in dec.transforms:
                stamp = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                if topic == "/tf":
                    assert msg.publish_time == stamp     # stamped like its state
                tr, ro = t.transform.translation, t.transform.rotation
                T = pin.XYZQUATToSE3(np.array([tr.x, tr.y, tr.z, ro.x, ro.y, ro.z, ro.w]))
                (static if topic == "/tf_static" else tfs.setdefault(stamp, {}))[
                    t.child_frame_id] = (t.header.frame_id, T)
    assert static and tfs
    checked = 0
    for stamp, frames in tfs.items():
        frames = {**static, **frames}
        T, link = pin.SE3.Identity(), "dh_frame_6"
        while link in frames:
            parent, A = frames[link]
            T, link = A * T, parent
        assert link == "base_link"
        pin.framesForwardKinematics(robot.model, robot.data, states[stamp])
        ref = robot.data.oMf[f6]
        assert np.max(np.abs(T.translation - ref.translation)) <= 1e-9
        assert np.max(np.abs(T.rotation - ref.rotation)) <= 1e-9
        checked += 1
    assert checked == len(states)            # one /tf per /joint_states sample
    return checked


def test_the_bag_carries_the_arm_tf_equal_to_fk_of_the_states(any_bag):
    bag, _ = any_bag
    assert _tf_matches_fk(bag) == int(round(T_F / 0.01)) + 1
    desc = [d for t, _, d in _decoded(bag, ["/robot_description"])]
    from ftc_core.description import resolve
    assert len(desc) == 1 and desc[0].data == open(resolve("puma600")[0]).read()


def test_add_tf_gives_an_old_bag_the_same_arm(recorded, tmp_path):
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.info import _copy
    from ftc_ros.bag.writer import BagWriter
    bag, _ = recorded
    old = tmp_path / "old.mcap"
    w = BagWriter(str(old))             # the bag as recorded before: no /tf, no URDF
    _copy(read_bag(str(bag)), w, skip=("/tf", "/tf_static", "/robot_description"))
    w.close()
    assert not {"/tf", "/robot_description"} & set(read_bag(str(old)).topics())
    out = tmp_path / "new.mcap"
    res = subprocess.run([executable("ftc_bag"), "add-tf", str(old), "-o", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert _tf_matches_fk(out) == int(round(T_F / 0.01)) + 1
    # from the parameters stored in the bag: the same URDF the sim published
    a = [d.data for _, _, d in _decoded(bag, ["/robot_description"])]
    assert [d.data for _, _, d in _decoded(out, ["/robot_description"])] == a


def test_the_foxglove_layout_names_only_what_the_bag_has(recorded):
    """Every topic and frame the layout's panels use is in the bag (/tf frames included)."""
    import os
    import re
    bag, _ = recorded
    layout = json.load(open(os.path.join(os.path.dirname(__file__), "..", "docs",
                                         "foxglove-layout.json")))
    from ftc_ros.bag.reader import read_bag
    b = read_bag(str(bag))
    topics = set(b.topics())
    frames = set()
    for topic, _, dec in _decoded(bag, ["/tf", "/tf_static"]):
        for t in dec.transforms:
            frames |= {t.header.frame_id, t.child_frame_id}
    text = json.dumps(layout)
    used_topics = set(re.findall(r'"(/[A-Za-z0-9_/]+)(?:\.[^"]*)?"', text))
    assert used_topics and used_topics <= topics, used_topics - topics
    panels = layout["configById"]
    used_frames = set(re.findall(r'"frame:([^"]+)"', text))            # per-frame settings
    used_frames |= set(re.findall(r'"(?:followTf|frameId)": "([^"]+)"', text))
    assert {"base_link", "dh_frame_6"} <= used_frames and used_frames <= frames, \
        used_frames - frames
    kinds = {k.split("!")[0] for k in panels}
    assert {"3D", "Plot", "DiagnosticSummary"} <= kinds


def test_message_order_sent_puts_every_step_after_the_command_it_is_judged_with():
    from types import SimpleNamespace as M
    from ftc_ros.bag.replay import message_time
    # received: state 1 offered again before command 0 came in
    got = [M(log_time=1, publish_time=0, what="s0"), M(log_time=2, publish_time=10, what="s1"),
           M(log_time=3, publish_time=10, what="s1 again"), M(log_time=4, publish_time=0, what="c0"),
           M(log_time=5, publish_time=10, what="c1")]
    assert [m.what for m in sorted(got, key=message_time("received"))][2:4] == ["s1 again", "c0"]
    assert [m.what for m in sorted(got, key=message_time("sent"))] == \
        ["s0", "c0", "s1", "s1 again", "c1"]
    with pytest.raises(ValueError, match="one of received, sent"):
        message_time("stamp")


def _broadcast_to(make_observer, count) -> None:
    """States published as joint_state_broadcaster does (volatile), 10 ms apart, to an
    observer made before the broadcaster's node, until count(observer) reaches 20.
    make_observer() gives (observer, spin_once, close)."""
    import rclpy
    from ftc_core.build import joint_names
    from ftc_ros import qos
    from ftc_ros.mapping import broadcaster_state_to_msg
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    names = joint_names(load(CONFIG))
    z = np.zeros(len(names))
    rclpy.init(domain_id=fresh_domain_id())
    ex = SingleThreadedExecutor()
    try:
        observer, spin_observer, close = make_observer()
        broadcaster = rclpy.create_node("joint_state_broadcaster")
        pub = broadcaster.create_publisher(JointState, qos.TOPIC_STATE, qos.BROADCASTER_STATE)
        ex.add_node(broadcaster)
        k = iter(range(10**6))
        broadcaster.create_timer(0.01, lambda: pub.publish(
            broadcaster_state_to_msg(0.01 * next(k), z, z, names)))
        end = time.monotonic() + 15.0
        while count(observer) < 20 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.005)
            spin_observer()
        assert count(observer) >= 20, count(observer)
        close()
        ex.remove_node(broadcaster)
        broadcaster.destroy_node()
    finally:
        ex.shutdown()
        rclpy.shutdown()


def test_ftc_record_takes_a_broadcasters_volatile_states(tmp_path):
    """joint_state_broadcaster offers /joint_states volatile: the recorder, which asked it
    latched before any publisher was there, asks again with what the writer offers, and the
    states are in the bag."""
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.recorder import RecorderNode
    from rclpy.executors import SingleThreadedExecutor
    path = str(tmp_path / "stack.mcap")

    def recorder():
        rec = RecorderNode(path, ["/joint_states"])
        own = SingleThreadedExecutor()
        own.add_node(rec)

        def close():
            rec.close()
            own.remove_node(rec)
            own.shutdown()
            rec.destroy_node()
        return rec, lambda: own.spin_once(timeout_sec=0.005), close
    _broadcast_to(recorder, lambda rec: rec.count)
    assert read_bag(path).counts()["/joint_states"] >= 20


def test_monitor_takes_a_broadcasters_volatile_states():
    """ftc_demo's live monitor asks /joint_states latched (ftc_sim's): a stack's volatile
    states reach it too, read with what the broadcaster offers."""
    from ftc_core.build import joint_names
    from ftc_ros.collect import Monitor

    def monitor():
        mon = Monitor(streams=("state",), names=joint_names(load(CONFIG)))
        return mon, lambda: mon.executor.spin_once(timeout_sec=0.005), mon.close
    _broadcast_to(monitor, lambda mon: len(mon.states))
