"""``ftc_viz``: watch a run live in Foxglove (the Foxglove WebSocket protocol, foxglove-sdk).

A tool like ``ftc_record``, not a control node: it reads ``/joint_states``, ``/ftc/fault`` and
``/diagnostics`` (best effort, so the lockstep sim never waits for it) and serves, by default
on ``ws://127.0.0.1:8765``:

* ``/tf`` (foxglove.FrameTransforms): every URDF joint's parent -> child transform, FK of the
  state (at most ``--max-rate`` states per second of wall time, each stamped with its state);
* ``/robot_description`` (std_msgs/msg/String, CDR): the arm's URDF, sent again to every
  client that subscribes (a latched topic, as the 3D panel's URDF layer expects);
* ``/ftc/scene`` (foxglove.SceneUpdate): the target p^d, the task point's trail, the failed
  joint and the links it carries in red from the detection on, the phase as text;
* ``/ftc/series`` (JSON): t, q1..qn, qdot1..qdotn, tau1..taun of each state, for plots;
* ``/ftc/status`` (JSON): the phase, the failure, the supervisor's and controller's messages;
* ``/joint_states``, ``/diagnostics``, ``/ftc/fault`` forwarded as they are (ros2msg + CDR,
  as foxglove_bridge does), so ``docs/foxglove-layout.json`` works live as on a bag;
* assets: the URDF's ``package://`` meshes (fetchAsset), from share directories only.
The server's time is the sim time of the last state (``broadcast_time``).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ftc_core import build
from ftc_core.description import resolve

from . import qos
from .bag.tf import TOPIC_ROBOT_DESCRIPTION, TOPIC_TF, TfModel
from .mapping import MessageError, fault_from_msg, joint_state_from_msg

TRAIL = 600          # task-point positions kept for the trail


def foxglove_transforms(tf: TfModel, stamp_ns: int, names, q):
    """foxglove.FrameTransforms of the URDF's moving and fixed joints at (names, q)."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    ts = Timestamp(sec=sec, nsec=nsec)
    out = []
    for t in tf.transforms(names, q) + tf.static_transforms():
        x, y, z = map(float, t.translation)
        qx, qy, qz, qw = map(float, t.rotation)
        out.append(FrameTransform(timestamp=ts, parent_frame_id=t.parent,
                                  child_frame_id=t.child, translation=Vector3(x=x, y=y, z=z),
                                  rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
    return FrameTransforms(transforms=out)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def series(t: float, q, v, effort) -> dict:
    """The plottable values of one state: q1..qn, qdot1..qdotn, tau1..taun (1-based, as the
    paper numbers joints)."""
    out = {"t": float(t)}
    for name, arr in (("q", q), ("qdot", v), ("tau", effort)):
        out.update({f"{name}{i + 1}": float(x) for i, x in enumerate(arr)})
    return out


def fetch_asset(uri: str) -> bytes | None:
    """The app's fetchAsset: a URDF's package:// meshes (the UR's and the Panda's), from
    share directories only."""
    from ftc_core.description import resolve_package_uri
    path = resolve_package_uri(uri)
    if path is None:
        return None
    with open(path, "rb") as fh:
        return fh.read()


def ros_channel(topic: str, type_name: str):
    """A Foxglove channel carrying a ROS 2 type as CDR with its ros2msg schema."""
    import foxglove

    from .bag.schema import ros2msg_schema
    return foxglove.Channel(topic, message_encoding="cdr",
                            schema=foxglove.Schema(name=type_name, encoding="ros2msg",
                                                   data=ros2msg_schema(type_name).encode()))


class Viz:
    """The Foxglove side: channels, scene, and what one state turns into."""

    def __init__(self, p, urdf_xml: str, port: int, host: str) -> None:
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        self.p = p
        self.robot = build.kinematics(p)
        self.names = self.robot.joint_names
        self.tf = TfModel(urdf_xml)
        self.urdf = urdf_xml
        self.p_desired = np.array(p["scenario.p_desired"], dtype=float)
        self.trail: deque = deque(maxlen=TRAIL)
        self.failed: int | None = None
        self.detected_at: float | None = None
        self.phase = ""
        self._last_scene: tuple[int, np.ndarray] | None = None
        self.lock = threading.Lock()

        viz = self

        class Listener(foxglove.ServerListener):
            def on_subscribe(self, client, channel) -> None:
                if channel.topic == TOPIC_ROBOT_DESCRIPTION:
                    viz.publish_description()

        self.server = foxglove.start_server(name="ftc_viz", host=host, port=port,
                                            capabilities=[foxglove.Capability.Time],
                                            server_listener=Listener(),
                                            asset_handler=fetch_asset)
        self.ch_tf = FrameTransformsChannel(TOPIC_TF)
        self.ch_scene = SceneUpdateChannel("/ftc/scene")
        self.ch_series = foxglove.Channel("/ftc/series", schema={"type": "object"})
        self.ch_status = foxglove.Channel("/ftc/status", schema={"type": "object"})
        self.ch_desc = ros_channel(TOPIC_ROBOT_DESCRIPTION, "std_msgs/msg/String")
        self.forward = {t: ros_channel(t, ty) for t, ty in (
            (qos.TOPIC_STATE, "sensor_msgs/msg/JointState"),
            (qos.TOPIC_DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
            (qos.TOPIC_FAULT, "diagnostic_msgs/msg/DiagnosticStatus"))}

    @property
    def port(self) -> int:
        return self.server.port

    def publish_description(self, stamp_ns: int | None = None) -> None:
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String
        self.ch_desc.log(serialize_message(String(data=self.urdf)),
                         log_time=stamp_ns if stamp_ns is not None else time.time_ns())

    def on_fault(self, joint: int, t: float) -> None:
        with self.lock:
            if self.failed is not None:
                return
            self.failed, self.detected_at = joint, t
        # the failure can arrive after the states that follow its detection (and after the
        # last one of a run): redraw the last scene, so the link turns red at once
        if self._last_scene is not None and self._last_scene[0] >= _ns(t):
            self.ch_scene.log(self.scene(*self._last_scene), log_time=self._last_scene[0])

    def forward_msg(self, topic: str, msg, stamp_ns: int | None = None) -> None:
        from rclpy.serialization import serialize_message
        self.forward[topic].log(serialize_message(msg),
                                log_time=stamp_ns if stamp_ns is not None else time.time_ns())

    def on_state(self, t: float, q, v, effort, msg=None) -> None:
        stamp = _ns(t)
        if msg is not None:
            self.forward_msg(qos.TOPIC_STATE, msg, stamp)
        self.ch_tf.log(foxglove_transforms(self.tf, stamp, self.names, q), log_time=stamp)
        self.ch_series.log(series(t, q, v, effort), log_time=stamp)
        pts = np.vstack([self.robot.joint_origins(q), self.robot.fk(q)])
        self.trail.append(pts[-1])
        self._last_scene = (stamp, pts)
        self.ch_scene.log(self.scene(stamp, pts), log_time=stamp)
        self.server.broadcast_time(stamp)

    def scene(self, stamp: int, pts: np.ndarray):
        from foxglove.messages import (Color, LinePrimitive, LinePrimitiveLineType, Point3,
                                       Pose, Quaternion, SceneEntity, SceneUpdate,
                                       SpherePrimitive, TextPrimitive, Timestamp, Vector3)
        sec, nsec = divmod(stamp, 1_000_000_000)
        ts = Timestamp(sec=sec, nsec=nsec)
        frame = self.tf.root

        def pose(x):
            return Pose(position=Vector3(x=float(x[0]), y=float(x[1]), z=float(x[2])),
                        orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

        def line(points, color, width):
            return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=pose((0, 0, 0)),
                                 thickness=width, scale_invariant=False,
                                 points=[Point3(x=float(a), y=float(b), z=float(c))
                                         for a, b, c in points], color=color)

        green, red = Color(r=0.1, g=0.8, b=0.2, a=1.0), Color(r=1.0, g=0.1, b=0.1, a=1.0)
        ents = [SceneEntity(timestamp=ts, frame_id=frame, id="target",
                            spheres=[SpherePrimitive(pose=pose(self.p_desired),
                                                     size=Vector3(x=0.03, y=0.03, z=0.03),
                                                     color=green)]),
                SceneEntity(timestamp=ts, frame_id=frame, id="trail",
                            lines=[line(self.trail, Color(r=0.2, g=0.5, b=1.0, a=1.0), 0.004)]),
                SceneEntity(timestamp=ts, frame_id=frame, id="phase",
                            texts=[TextPrimitive(pose=pose(pts[0] + np.array([0, 0, 0.3])),
                                                 billboard=True, font_size=14.0,
                                                 scale_invariant=True, color=Color(
                                                     r=1.0, g=1.0, b=1.0, a=1.0),
                                                 text=self.phase or "nominal")])]
        with self.lock:
            failed, t_d = self.failed, self.detected_at
        if failed is not None and stamp >= _ns(t_d):      # from the detection on
            ents.append(SceneEntity(
                timestamp=ts, frame_id=frame, id="failed_link",
                lines=[line(pts[failed:], red, 0.02)],
                spheres=[SpherePrimitive(pose=pose(pts[failed]),
                                         size=Vector3(x=0.06, y=0.06, z=0.06), color=red)]))
        return SceneUpdate(entities=ents)

    def on_diag(self, statuses) -> None:
        out = {}
        for st in statuses:
            vals = {kv.key: kv.value for kv in st.values}
            if st.name == "ftc_controller" and vals.get("phase"):
                self.phase = vals["phase"]
            out[st.name] = {"level": int.from_bytes(st.level, "little")
                            if isinstance(st.level, bytes) else int(st.level),
                            "message": st.message}
        out["phase"] = self.phase
        out["failed"] = self.names[self.failed] if self.failed is not None else ""
        self.ch_status.log(out)

    def close(self) -> None:
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv[1:] if argv is None else argv
    ros_split = raw.index("--ros-args") if "--ros-args" in raw else len(raw)
    ap = argparse.ArgumentParser(prog="ftc_viz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params-file", default=None,
                    help="the run's parameters (the arm, p^d); default: the paper scenario")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8765, help="0: any free port (printed)")
    ap.add_argument("--max-rate", type=float, default=30.0,
                    help="states forwarded per second of wall time (the lockstep sim runs "
                         "~300/s; Foxglove needs far fewer)")
    args = ap.parse_args(raw[:ros_split])
    from ftc_core.params import load_for_cli
    p = load_for_cli("ftc_viz", args.params_file, args.set)
    if p is None:
        return 2
    if args.max_rate <= 0:
        print("ftc_viz: error: --max-rate must be > 0", file=sys.stderr)
        return 2
    with open(resolve(p["robot.urdf"])[0], encoding="utf-8") as fh:
        urdf = fh.read()
    try:
        viz = Viz(p, urdf, args.port, args.host)
    except RuntimeError as exc:
        print(f"ftc_viz: error: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
    print(f"ftc_viz: serving ws://{args.host}:{viz.port} (open it in Foxglove: Open "
          "connection > Foxglove WebSocket)", flush=True)

    from .runtime import run

    def make():
        return VizNode(viz, p, 1.0 / args.max_rate)

    try:
        return run(make, [sys.argv[0]] + raw[ros_split:])
    finally:
        viz.close()


class VizNode(Node):
    """The ROS side: three subscriptions feeding :class:`Viz`."""

    def __init__(self, viz: Viz, p, min_interval: float) -> None:
        super().__init__("ftc_viz")
        self.viz = viz
        self.min_interval = min_interval
        self._last = -1e18
        self.dropped = 0
        # the newest state the rate limit skipped: drawn once the stream pauses, so the last
        # state of a run (or of a burst the executor delivers at once) is never left out
        self._skipped = None
        self.create_timer(max(min_interval, 0.02), self._flush)
        # best effort: a reliable writer never waits for this reader; volatile: it matches
        # ftc_sim's latched writer and joint_state_broadcaster's alike; raw: the states it
        # skips (all but --max-rate per second) are never deserialized
        be = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
        self.create_subscription(JointState, qos.TOPIC_STATE, self.on_state, be, raw=True)
        self.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self.on_fault, qos.FAULT)
        self.create_subscription(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, self.on_diag,
                                 qos.DIAGNOSTICS)
        viz.publish_description()

    def on_state(self, data) -> None:
        now = time.monotonic()
        if now - self._last < self.min_interval:
            self._skipped = data
            return
        self._forward(data, now)

    def _flush(self) -> None:
        now = time.monotonic()
        if self._skipped is not None and now - self._last >= self.min_interval:
            self._forward(self._skipped, now)

    def _forward(self, data, now: float) -> None:
        self._skipped = None
        try:
            msg = deserialize_message(data, JointState)
            t, q, v, e = joint_state_from_msg(msg, names=self.viz.names)
        except (MessageError, RuntimeError, ValueError):
            self.dropped += 1
            return
        self._last = now
        self.viz.on_state(t, q, v, e, msg)

    def on_fault(self, msg) -> None:
        try:
            d = fault_from_msg(msg, names=self.viz.names)
        except MessageError:
            self.dropped += 1
            return
        self.viz.on_fault(d.joint, d.time)
        self.viz.forward_msg(qos.TOPIC_FAULT, msg)

    def on_diag(self, msg) -> None:
        self.viz.on_diag(msg.status)
        self.viz.forward_msg(qos.TOPIC_DIAGNOSTICS, msg)


if __name__ == "__main__":
    raise SystemExit(main())
