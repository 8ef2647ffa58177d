"""``ftc_record -o FILE.mcap [TOPIC ...]``: record topics raw to MCAP, as rosbag2 would.

Profile ``ros2``; one ``ros2msg`` schema per type (full text with dependencies); channels with
message encoding ``cdr`` and ``offered_qos_profiles``; log_time = receive time, publish_time =
the message's stamp where its first field is one; zstd chunks; summary and statistics; the
``rosbag2`` metadata record.  SIGINT / SIGTERM finalize the file, and then add ``/tf`` and
``/tf_static`` computed from the recorded ``/robot_description`` and ``/joint_states`` (what
robot_state_publisher would have published), so the bag shows the arm on its own.  Chunks are small and
flushed as they close, so after a SIGKILL everything but the open chunk is on disk
(``ftc_bag recover``).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy

from .. import qos as ftc_qos
from ..runtime import drop_event_handlers
from .schema import SchemaError, message_class, qos_yaml, ros2msg_schema, stamp_field, type_hash
from .writer import BagWriter

DEFAULT_PREFIXES = ("/ftc/",)
DEFAULT_TOPICS = ("/joint_states", "/clock", "/diagnostics", "/robot_description")


def known_topics() -> dict[str, tuple[str, object]]:
    """ftc's own topics: type and the QoS their publishers offer (the interface table).
    These are subscribed at once, before any publisher exists, so that a lockstep sim started
    later sees the recorder among its /joint_states readers and waits for it."""
    from .. import qos
    js, hdr = "sensor_msgs/msg/JointState", "std_msgs/msg/Header"
    return {qos.TOPIC_STATE: (js, qos.STATE), qos.TOPIC_TRUTH: (js, qos.STATE),
            qos.TOPIC_COMMAND: (js, qos.COMMAND), qos.TOPIC_VERDICT: (hdr, qos.VERDICT),
            qos.TOPIC_FAULT: ("diagnostic_msgs/msg/DiagnosticStatus", qos.FAULT),
            qos.TOPIC_RUN_ORIGIN: (hdr, qos.RUN_ORIGIN),
            qos.TOPIC_DIAGNOSTICS: ("diagnostic_msgs/msg/DiagnosticArray", qos.DIAGNOSTICS),
            qos.TOPIC_CLOCK: ("rosgraph_msgs/msg/Clock", qos.CLOCK),
            qos.TOPIC_ROBOT_DESCRIPTION: ("std_msgs/msg/String", qos.ROBOT_DESCRIPTION)}


def wanted(topic: str, explicit: list[str]) -> bool:
    if explicit:
        return topic in explicit
    return topic in DEFAULT_TOPICS or topic.startswith(DEFAULT_PREFIXES)


def output_problem(path: str) -> str | None:
    """Why a bag cannot be written at ``path`` (its directory missing), or None."""
    out_dir = os.path.dirname(os.path.abspath(path))
    return None if os.path.isdir(out_dir) else f"no such directory {out_dir}"


def stamp_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of a CDR message (little or big endian)."""
    if len(data) < 12:
        return None
    little = data[1] in (0x01, 0x03)
    sec, nsec = struct.unpack("<iI" if little else ">iI", data[4:12])
    return sec * 1_000_000_000 + nsec


class RecorderNode(Node):
    """``tapped``: topics the hosting node hands over itself (:meth:`tap`) instead of this
    node subscribing them -- composed into ftc_sim, the step's own messages, which the sim
    publishes or takes anyway, cost a write and no delivery."""

    def __init__(self, path: str, topics: list[str], params: dict | None = None,
                 chunk_size: int = 256 * 1024, tapped: tuple[str, ...] = (),
                 offered: dict | None = None) -> None:
        """``offered``: topic -> the QoS its host offers, where it is not the interface
        table's (ftc_sim as a stack offers /joint_states as joint_state_broadcaster does)."""
        super().__init__("ftc_record")
        self.path = path
        self.explicit = topics
        known = {t: v for t, v in known_topics().items() if wanted(t, topics)}
        unknown = [t for t in tapped if t not in known]
        if unknown:
            raise ValueError(f"cannot tap {unknown}: not among the recorded ftc topics")
        for topic, (type_name, _) in known.items():
            try:
                ros2msg_schema(type_name)
            except SchemaError as exc:
                # a bag without the types' definitions is unreadable: refuse to start
                raise ValueError(f"cannot record {topic}: {exc}") from None
        self.writer = BagWriter(path, chunk_size=chunk_size)
        if params is not None:
            self.writer.add_metadata("ftc_params", {"params": json.dumps(params)})
        self.subs: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._publisher_counts: dict[str, int] = {}     # topic -> publishers when last adapted
        self.count = 0
        self._taps: dict[str, tuple] = {}        # topic -> (channel, has_stamp)
        self._pending: list[tuple] = []          # tapped samples not written yet
        for topic, (type_name, qos_offered) in known.items():
            qos_offered = (offered or {}).get(topic, qos_offered)
            if topic in tapped:
                self._taps[topic] = (self._channel(topic, type_name, [qos_offered]),
                                     stamp_field(type_name))
                self.subs[topic] = "tapped"      # (discovery leaves it alone)
            else:
                self._subscribe(topic, type_name, [qos_offered])
        if self._taps:
            self.get_logger().info(f"recording {', '.join(self._taps)} (handed over by the "
                                   "node this recorder is composed into)")
        self.create_timer(0.2, self._discover)
        self._discover()
        self.get_logger().info(f"recording to {path}: "
                               + (", ".join(topics) if topics else "/ftc/*, /joint_states, /clock, /diagnostics"))

    def _discover(self) -> None:
        self._adapt()
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or not wanted(topic, self.explicit) or not types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                self._subscribe(topic, types[0], [i.qos_profile for i in infos])
            except SchemaError as exc:
                self.get_logger().error(f"not recording {topic}: {exc}")
                self.subs[topic] = None

    def _adapt(self) -> None:
        """A topic subscribed before its publishers came, which they offer less than was
        asked (joint_state_broadcaster's volatile /joint_states, a best-effort writer): no
        sample would come, so it is subscribed again with what they all offer."""
        for topic, sub in list(self.subs.items()):
            if not hasattr(sub, "qos_profile"):
                continue                      # tapped, or not recordable
            offered = ftc_qos.mismatched(self, topic, sub.qos_profile, self._publisher_counts)
            if offered:
                self.destroy_subscription(sub)
                self._subscribe(topic, self._types[topic], offered)

    def _channel(self, topic: str, type_name: str, offered: list):
        return self.writer.channel(topic, type_name, ros2msg_schema(type_name),
                                   qos_yaml(offered), type_hash(type_name))

    def tap(self, topic: str, data: bytes) -> None:
        """A sample of a tapped topic, taken now (its log time); written by :meth:`flush`,
        which the host calls off its critical path."""
        self._pending.append((topic, time.time_ns(), data))

    def flush(self) -> None:
        pending, self._pending = self._pending, []
        for topic, now, data in pending:
            self._write(*self._taps[topic], now, data)

    def _write(self, ch, has_stamp: bool, now: int, data: bytes) -> None:
        """One message: logged at ``now``, published at its own stamp where it has one."""
        pub = stamp_ns(data) if has_stamp else None
        self.writer.write(ch, now, data, pub if pub is not None else now)
        self.count += 1

    def _subscribe(self, topic: str, type_name: str, offered: list) -> None:
        cls = message_class(type_name)
        has_stamp = stamp_field(type_name)
        # at least the control streams' history: a late match is handed all of it at once
        qos = ftc_qos.observer(offered, max(1000, ftc_qos.STATE.depth))
        latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        ch = self._channel(topic, type_name, offered)

        def cb(data, ch=ch, has_stamp=has_stamp):
            self._write(ch, has_stamp, time.time_ns(), bytes(data))

        sub = self.create_subscription(cls, topic, cb, qos, raw=True)
        drop_event_handlers(self, [sub])     # its QoS is adapted to the publishers above
        self.subs[topic] = sub
        self._types[topic] = type_name
        self.get_logger().info(f"recording {topic} [{type_name}"
                               + ("" if latched else ", volatile") + "]")

    def close(self) -> None:
        self.flush()
        self.writer.close()
        self.get_logger().info(f"wrote {self.count} messages to {self.path}")
        states = self.subs.get("/joint_states")
        if states is None or "/robot_description" not in self.subs:
            return
        from .reader import BagError
        from .info import add_tf
        try:
            n = add_tf(self.path, self.path)
            self.get_logger().info(f"added {n} /tf messages and /tf_static to {self.path}")
        except (BagError, ValueError, RuntimeError) as exc:
            self.get_logger().warning(f"no /tf in {self.path}: {exc}")


def main(argv: list[str] | None = None) -> int:
    from ftc_ros.runtime import run
    raw = sys.argv[1:] if argv is None else argv
    ros_split = raw.index("--ros-args") if "--ros-args" in raw else len(raw)
    ap = argparse.ArgumentParser(prog="ftc_record", description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", required=True, help="the .mcap file to write")
    ap.add_argument("topics", nargs="*", help="topics (default: /ftc/*, /joint_states, /clock, /diagnostics)")
    ap.add_argument("--params-file", help="store this scenario's parameters in the bag (for ftc_report)")
    ap.add_argument("--chunk-size", type=int, default=256 * 1024,
                    help="bytes per zstd chunk; a SIGKILL loses at most the open chunk")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args(raw[:ros_split])
    params = None
    if args.params_file:
        from ftc_core.params import load_for_cli
        params = load_for_cli("ftc_record", args.params_file, args.set)
        if params is None:
            return 2
        params = dict(params)
    problem = output_problem(args.output)
    if problem:
        print(f"ftc_record: error: {problem}", file=sys.stderr)
        return 2
    if args.chunk_size < 1024:
        print("ftc_record: error: --chunk-size must be >= 1024", file=sys.stderr)
        return 2
    made: list[RecorderNode] = []

    def make():
        made.append(RecorderNode(args.output, args.topics, params, args.chunk_size))
        return made[-1]

    code = run(make, [sys.argv[0]] + raw[ros_split:])
    if code == 0 and made and made[0].count == 0:
        # a recording that captured nothing is an error, never a success
        print(f"ftc_record: error: no message was recorded to {args.output} (nothing "
              "published on the recorded topics on this ROS_DOMAIN_ID?)", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    raise SystemExit(main())
