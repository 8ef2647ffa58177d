"""``ftc_bag {info,recover,add-tf}``: inspect, recover and complete MCAP bags."""

from __future__ import annotations

import argparse
import json
import os

from .. import qos
from .cli import _fail
from .reader import Bag, BagError, read_bag


def info_text(bag: Bag) -> str:
    counts = bag.counts()
    t = [m.log_time for m in bag.messages]
    dur = (max(t) - min(t)) / 1e9 if t else 0.0
    lines = [f"Files:             {bag.path}",
             f"Bag size:          {os.path.getsize(bag.path)} B",
             "Storage id:        mcap",
             f"Duration:          {dur:.3f} s",
             f"Messages:          {len(bag.messages)}",
             "Topic information:"]
    for topic, ch in sorted(bag.topics().items()):
        lines.append(f"  Topic: {topic} | Type: {bag.schemas[ch.schema_id].name} | "
                     f"Count: {counts[topic]} | Serialization Format: {ch.message_encoding}")
    if bag.truncated:
        lines.append(f"TRUNCATED: read up to the last complete record ({bag.error})")
    return "\n".join(lines)


def _copy(bag: Bag, w, skip: tuple[str, ...] = ()) -> int:
    """Every channel, metadata record and message of bag into the writer w (but skip's)."""
    chans = {}
    for cid, ch in bag.channels.items():
        if ch.topic in skip:
            continue
        sc = bag.schemas[ch.schema_id]
        chans[cid] = w.channel(ch.topic, sc.name, sc.data.decode(),
                               ch.metadata.get("offered_qos_profiles", ""),
                               ch.metadata.get("topic_type_hash", ""))
    for name, data in bag.metadata.items():
        if name != "rosbag2":
            w.add_metadata(name, data)
    n = 0
    for m in bag.messages:
        if m.channel_id in chans:
            w.write(chans[m.channel_id], m.log_time, m.data, m.publish_time)
            n += 1
    return n


def recover(src: str, dst: str) -> tuple[int, bool]:
    """Rewrite every readable message of src into a complete, indexed dst."""
    from .writer import BagWriter
    bag = read_bag(src)
    w = BagWriter(dst)
    n = _copy(bag, w)
    w.close()
    return n, bag.truncated


def bag_urdf(bag: Bag, urdf: str | None = None) -> str:
    """The arm's URDF text: ``urdf`` (a robot.urdf value) if given, else the bag's own
    /robot_description, else the robot.urdf of the parameters stored in the bag."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from ftc_core.description import DescriptionError, resolve
    from .tf import TOPIC_ROBOT_DESCRIPTION
    spec = urdf
    if spec is None:
        ch = bag.topics().get(TOPIC_ROBOT_DESCRIPTION)
        if ch is not None:
            msgs = [m for m in bag.messages if m.channel_id == ch.id]
            if msgs:
                return deserialize_message(msgs[-1].data, String).data
        if "ftc_params" in bag.metadata:
            spec = json.loads(bag.metadata["ftc_params"]["params"]).get("robot.urdf")
    if spec is None:
        raise BagError(f"{bag.path}: no /robot_description and no stored parameters: give "
                       "--urdf (puma600, ur5, ..., or a file)")
    try:
        with open(resolve(spec)[0], encoding="utf-8") as fh:
            return fh.read()
    except DescriptionError as exc:
        raise BagError(str(exc)) from None


def add_tf(src: str, dst: str, urdf: str | None = None) -> int:
    """Copy src to dst with /tf (every moving joint, one message per /joint_states sample,
    with its stamp and log time), /tf_static (the fixed joints, once) and /robot_description
    (if the bag lacks it): the arm, drawable from the file alone.  Returns the /tf count."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from .schema import qos_yaml, ros2msg_schema, type_hash
    from .tf import TF_TYPE, TOPIC_ROBOT_DESCRIPTION, TOPIC_TF, TOPIC_TF_STATIC, TfModel, \
        tf_encoder, tf_message
    from .writer import BagWriter
    bag = read_bag(src)
    text = bag_urdf(bag, urdf)
    tfm = TfModel(text)
    schema, encode = tf_encoder()
    states = bag.topics().get(qos.TOPIC_STATE)
    if states is None:
        raise BagError(f"{src} has no /joint_states to compute /tf from")
    tmp = dst + ".part"
    w = BagWriter(tmp)
    _copy(bag, w, skip=(TOPIC_TF, TOPIC_TF_STATIC))
    tf_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
    static_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ch_tf = w.channel(TOPIC_TF, TF_TYPE, schema, qos_yaml([tf_qos]), type_hash(TF_TYPE))
    ch_static = w.channel(TOPIC_TF_STATIC, TF_TYPE, schema, qos_yaml([static_qos]),
                          type_hash(TF_TYPE))
    n, first = 0, True
    for m in bag.messages:
        if m.channel_id != states.id:
            continue
        try:
            js = deserialize_message(m.data, JointState)
        except Exception:  # noqa: BLE001 - a bad sample gets no /tf, the rest do
            continue
        stamp = js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec
        if first:
            w.write(ch_static, m.log_time, encode(tf_message(stamp, tfm.static_transforms())),
                    m.publish_time)
            if TOPIC_ROBOT_DESCRIPTION not in bag.topics():
                ch_desc = w.channel(TOPIC_ROBOT_DESCRIPTION, "std_msgs/msg/String",
                                    ros2msg_schema("std_msgs/msg/String"),
                                    qos_yaml([qos.ROBOT_DESCRIPTION]),
                                    type_hash("std_msgs/msg/String"))
                w.write(ch_desc, m.log_time, serialize_message(String(data=text)),
                        m.publish_time)
            first = False
        w.write(ch_tf, m.log_time, encode(tf_message(stamp, tfm.transforms(js.name,
                                                                          js.position))),
                m.publish_time)
        n += 1
    w.close()
    os.replace(tmp, dst)
    return n


def bag_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_bag", description="inspect or recover an MCAP bag")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p_info = sub.add_parser("info", help="topics, types, counts, duration")
    p_info.add_argument("bag")
    p_rec = sub.add_parser("recover", help="rewrite what a killed recorder left into a complete bag")
    p_rec.add_argument("bag")
    p_rec.add_argument("-o", "--output", required=True)
    p_tf = sub.add_parser("add-tf", help="add /tf, /tf_static and /robot_description (the arm, "
                                         "for Foxglove or RViz) to a bag recorded without them")
    p_tf.add_argument("bag")
    p_tf.add_argument("-o", "--output", required=True)
    p_tf.add_argument("--urdf", help="the arm (robot.urdf value); default: the bag's own "
                                     "/robot_description, else its stored parameters")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "info":
            print(info_text(read_bag(args.bag)))
            return 0
        if args.cmd == "add-tf":
            n = add_tf(args.bag, args.output, args.urdf)
            print(f"wrote {args.output}: {n} /tf messages (one per /joint_states sample), "
                  "/tf_static and /robot_description")
            return 0
        n, truncated = recover(args.bag, args.output)
        print(f"recovered {n} messages{' from a truncated bag' if truncated else ''} "
              f"into {args.output}")
        return 0
    except BagError as exc:
        return _fail("ftc_bag", str(exc))
