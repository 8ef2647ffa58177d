"""Seeing the arm: the PUMA URDF's looks, ftc_viz live over the Foxglove WebSocket protocol,
the /robot_description the sim latches."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pinocchio as pin
import pytest

from ftc_core.description import resolve
from ftc_core.params import load
from ftc_core.robot import Robot
from ftc_ros.procs import executable, ros_env

from ros_graph import CONFIG, Graph, fresh_domain_id

T_F = 4.0     # the failure at 2.5 s, detected at 2.51 s, then phase 1


def test_puma_urdf_has_looks_on_every_moving_link_that_join_its_joints():
    """Visual geometry on the base and links 1-6 (cylinders sized from the DH table), the
    rods end where the next joint is, and the model built from the file with its looks is
    the model ftc controls (the kinematics test of test_model checks it against DH)."""
    path = resolve("puma600")[0]
    robot = Robot()
    model = pin.buildModelFromUrdf(path)
    geom = pin.buildGeomFromUrdf(model, path, pin.GeometryType.VISUAL)
    links = {model.frames[o.parentFrame].name for o in geom.geometryObjects}
    assert {"base_link"} | {f"link_{i}" for i in range(1, 7)} <= links
    gdata = geom.createData()
    data = model.createData()
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        ends = []
        for o, M in zip(geom.geometryObjects, gdata.oMg):
            half = o.geometry.halfLength
            ends += [M.act(np.array([0, 0, s * half])) for s in (-1, 1)]
        ends = np.array(ends)
        origins = robot.joint_origins(q)
        for j in range(6):      # every joint origin is the end of a rod or the housing centre
            d = np.min(np.linalg.norm(ends - origins[j], axis=1))
            housing = np.min([np.linalg.norm(M.translation - origins[j]) for M in gdata.oMg])
            assert min(d, housing) <= 1e-12


import contextlib


@contextlib.contextmanager
def watched_run(tmp, t_final: float, max_rate: float):
    """A lockstep run to t_final watched by ftc_viz (--max-rate) and a Foxglove client;
    yields (graph, client) once ftc_viz has drawn the run's last state."""
    from foxglove_client import FoxgloveClient
    dom = fresh_domain_id()
    env = ros_env(dom)
    log = open(tmp / "ftc_viz.log", "w")
    viz = subprocess.Popen([executable("ftc_viz"), "--params-file", CONFIG, "--port", "0",
                            "--max-rate", str(max_rate)], env=env, stdout=subprocess.PIPE,
                           stderr=log, text=True)
    client = None
    try:
        line = viz.stdout.readline()
        port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", line).group(1))
        client = FoxgloveClient(f"ws://127.0.0.1:{port}",
                                ["/tf", "/ftc/scene", "/ftc/series", "/robot_description",
                                 "/joint_states"])
        assert client.wait(client.subscribed, 15), client.channels
        # the test waits for ftc_viz's reader on purpose (4 readers); by default it is not
        # expected and the sim never waits for it
        g = Graph(tmp, {"scenario.t_final": t_final, "sim.expected_subscribers": 4},
                  domain_id=dom)
        try:
            assert g.mon.spin_until(lambda: g.mon.last_time() >= t_final - 1e-9, 120), \
                g.logs()
            # the monitor's /ftc/fault reader can match after the failure on a loaded
            # machine: wait for the latched sample (as test_bags does)
            if t_final > 2.6:
                assert g.mon.spin_until(lambda: bool(g.mon.faults), 15), g.mon.diag
                # and ftc_viz's: it redraws the last scene with the failed link
                assert client.wait(lambda: client.messages["/ftc/scene"] and "failed_link" in {
                    e.id for e in client.messages["/ftc/scene"][-1][1].entities}, 15)
            # the last state is drawn even when the rate limit skipped it (ftc_viz draws
            # the newest skipped state once the stream pauses)
            assert client.wait(lambda: client.messages["/ftc/series"] and
                               client.messages["/ftc/series"][-1][1]["t"] >= t_final - 1e-9,
                               10), client.messages["/ftc/series"][-1:]
        finally:
            codes = g.close()
        assert all(c == 0 for c in codes.values()), codes
        yield g, client
    finally:
        if client is not None:
            client.close()
        viz.terminate()
        viz.wait(10)
        log.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A lockstep run watched by ftc_viz and by a Foxglove protocol client."""
    with watched_run(tmp_path_factory.mktemp("viz"), T_F, 1000) as gc:
        yield gc


def test_a_rate_limited_viz_still_draws_the_runs_last_state(tmp_path):
    """At --max-rate 2 ftc_viz skips nearly every state of a 1 s run (~350 states/s); the
    newest skipped one is drawn when the stream pauses, so the last drawn is t_f."""
    with watched_run(tmp_path, 1.0, 2) as (g, client):
        series = client.messages["/ftc/series"]
        assert 1 <= len(series) <= 10                  # rate-limited, not every state
        assert series[-1][1]["t"] == pytest.approx(1.0, abs=1e-9)


def test_viz_transforms_equal_fk_of_the_states(live):
    g, client = live
    assert not client.errors, client.errors
    robot = Robot()
    f6 = robot.model.getFrameId("dh_frame_6")
    tfs = client.messages["/tf"]
    assert len(tfs) >= 0.5 * (T_F / 0.01)           # most states forwarded (1000/s cap)
    for ts, msg in tfs:
        t = ts / 1e9
        state = g.mon.states[round(t, 6)]
        frames = {}
        for tr in msg.transforms:
            assert tr.timestamp.seconds * 10**9 + tr.timestamp.nanos == ts   # its state's stamp
            p, r = tr.translation, tr.rotation
            frames[tr.child_frame_id] = (tr.parent_frame_id, pin.XYZQUATToSE3(
                np.array([p.x, p.y, p.z, r.x, r.y, r.z, r.w])))
        T, link = pin.SE3.Identity(), "dh_frame_6"
        while link in frames:
            parent, A = frames[link]
            T, link = A * T, parent
        assert link == "base_link"
        pin.framesForwardKinematics(robot.model, robot.data, state[1])
        ref = robot.data.oMf[f6]
        assert np.max(np.abs(T.translation - ref.translation)) <= 1e-9
        assert np.max(np.abs(T.rotation - ref.rotation)) <= 1e-9


def test_viz_scene_series_and_description(live):
    g, client = live
    p = load(CONFIG)
    detected = g.mon.faults[0].time
    scenes = client.messages["/ftc/scene"]
    assert scenes
    shown = False
    for ts, msg in scenes:
        ents = {e.id: e for e in msg.entities}
        s = ents["target"].spheres[0].pose.position
        assert np.allclose([s.x, s.y, s.z], p["scenario.p_desired"], atol=1e-12)
        assert ents["trail"].lines[0].points
        # the failed link is drawn in red from its detection on, never before; its
        # /ftc/fault reaches ftc_viz some states after the state it was detected at (how
        # many depends on the machine's load), and from then on every scene has it
        if ts / 1e9 < detected - 1e-9:
            assert "failed_link" not in ents
        assert "failed_link" in ents or not shown, ts
        shown = shown or "failed_link" in ents
        if "failed_link" in ents:
            c = ents["failed_link"].lines[0].color
            assert (c.r, c.g, c.b) == pytest.approx((1.0, 0.1, 0.1))
    assert shown and "failed_link" in {e.id for e in scenes[-1][1].entities}
    for ts, ser in client.messages["/ftc/series"]:
        q = g.mon.states[round(ser["t"], 6)][1]
        assert ser["q5"] == q[4] and "qdot5" in ser and "tau1" in ser
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    desc = client.messages["/robot_description"]
    assert desc and deserialize_message(desc[-1][1], String).data == open(
        resolve("puma600")[0]).read()
    js = deserialize_message(client.messages["/joint_states"][-1][1], JointState)
    assert list(js.name) == [f"joint_{i}" for i in range(1, 7)]


def test_sim_latches_robot_description(tmp_path):
    """A reader that joins after the sim has started still gets the URDF (transient_local)."""
    from std_msgs.msg import String

    from ftc_ros import qos
    g = Graph(tmp_path, {"scenario.t_final": 0.5}, which=(("ftc_sim_node", "ftc_sim"),))
    try:
        got = []
        g.mon.node.create_subscription(String, qos.TOPIC_ROBOT_DESCRIPTION,
                                       lambda m: got.append(m.data), qos.ROBOT_DESCRIPTION)
        assert g.mon.spin_until(lambda: bool(got), 20)
    finally:
        g.close()
    assert got[0] == open(resolve("puma600")[0]).read()


def test_viz_serves_urdf_meshes_from_share_directories_only(live):
    """The UR and Panda URDFs name package:// meshes; the app fetches them from ftc_viz."""
    from ftc_core.description import resolve_package_uri
    _, client = live
    uri = "package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae"
    path = resolve_package_uri(uri)
    assert path is not None
    status, err, data = client.fetch_asset(uri, 1)
    assert status == 0 and data == open(path, "rb").read(), err
    for bad in ("package://example-robot-data/../../../../etc/passwd", "file:///etc/passwd",
                "package://example-robot-data/robots/nope.dae"):
        assert resolve_package_uri(bad) is None
        status, _, data = client.fetch_asset(bad, 2 + len(bad))
        assert status != 0 and not data
