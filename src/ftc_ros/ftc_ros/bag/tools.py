"""``ftc_replay``, ``ftc_report`` and ``ftc_bag {info,recover}``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from .. import qos
from ..collect import Collector, report
from .reader import Bag, BagError, read_bag
from .schema import SchemaError, message_class, qos_from_yaml


def _fail(prog: str, msg: str, code: int = 2) -> int:
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return code


# ------------------------------------------------------------------ ftc_bag info / recover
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


# -------------------------------------------------------------------------- ftc_report
def collect(bag: Bag, names=None):
    """Deserialize the bag into the same Collector the live monitor fills (``names``: the
    arm's joints, build.joint_names of the run's parameters)."""
    from rclpy.serialization import deserialize_message
    c = Collector(names)
    handlers = {qos.TOPIC_STATE: c.on_state, qos.TOPIC_TRUTH: c.on_truth,
                qos.TOPIC_COMMAND: c.on_cmd, qos.TOPIC_FAULT: c.on_fault,
                qos.TOPIC_DIAGNOSTICS: c.on_diag}
    classes = {}
    bad = 0
    for m in bag.messages:
        topic = bag.channels[m.channel_id].topic
        h = handlers.get(topic)
        if h is None:
            continue
        tname = bag.type_of(m.channel_id)
        cls = classes.get(tname) or classes.setdefault(tname, message_class(tname))
        try:
            h(deserialize_message(m.data, cls))
        except Exception:  # noqa: BLE001 - a bad sample is counted, not fatal
            bad += 1
    return c, bad


def _phases(coll: Collector, t) -> list[str]:
    """The controller's phase at each state time, from its /diagnostics phase changes."""
    ev = sorted(coll.events)
    out, k, cur = [], 0, "nominal"
    for x in t:
        while k < len(ev) and ev[k][0] <= x + 1e-9:
            cur = ev[k][1] or cur
            k += 1
        out.append(cur)
    return out


def report_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_report", description="result.json and figures from a bag")
    ap.add_argument("bag")
    ap.add_argument("--out", required=True)
    ap.add_argument("--params-file", help="scenario parameters (default: those stored in the bag)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNGs and recovery.gif")
    ap.add_argument("--no-animation", action="store_true", help="skip recovery.gif")
    args = ap.parse_args(argv)
    from ftc_core.params import ParameterError, Params, load
    try:
        bag = read_bag(args.bag)
    except BagError as exc:
        return _fail("ftc_report", str(exc))
    try:
        if args.params_file:
            p = load(args.params_file)
        elif "ftc_params" in bag.metadata:
            p = Params.defaults().updated(json.loads(bag.metadata["ftc_params"]["params"]))
        else:
            print("ftc_report: warning: no parameters in the bag and no --params-file; "
                  "using the defaults", file=sys.stderr)
            p = Params.defaults()
    except (ParameterError, ValueError) as exc:
        return _fail("ftc_report", str(exc))
    if bag.truncated:
        print(f"ftc_report: warning: {args.bag} is truncated ({bag.error}); reporting the "
              f"{len(bag.messages)} messages that could be read", file=sys.stderr)
    if "/joint_states" not in bag.topics():
        return _fail("ftc_report", f"{args.bag} has no /joint_states (topics: "
                                   f"{sorted(bag.topics())})")
    try:
        from ftc_core.build import joint_names
        coll, bad = collect(bag, joint_names(p))
    except SchemaError as exc:
        return _fail("ftc_report", str(exc))
    if not coll.states:
        return _fail("ftc_report", f"{args.bag}: no readable /joint_states message")
    from ftc_core.cli import result_table
    res, traj = report(p, coll)
    res["source"] = os.path.abspath(args.bag)
    res["truncated"] = bag.truncated
    res["undecodable_messages"] = bad
    res["timeline"] = [{"t": t, "kind": k, "what": w} for t, k, w in sorted(coll.timeline)]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=2)
    with open(os.path.join(args.out, "timeline.txt"), "w", encoding="utf-8") as fh:
        for t, k, w in sorted(coll.timeline):
            fh.write(f"{t:9.3f} s  {k:7s} {w}\n")
    if not args.no_figures:
        from ftc_core.figures import roles, write_figures
        qd = res["q_desired"]
        write_figures(args.out, traj.t, traj.q, traj.v, traj.tau_cmd,
                      fault_time=res["fault"]["injected_at"],
                      phase1_end=(res.get("phase1") or {}).get("ends_at"),
                      cycle=p["phase2.cycle"], q_desired=qd, **roles(res))
        if not args.no_animation:
            from ftc_core import build
            from ftc_core.animation import write_recovery_gif
            write_recovery_gif(args.out, build.plant_robot(p), traj.t, traj.q,
                               _phases(coll, traj.t), res)
    print(result_table(res))
    print(f"wrote {args.out}/result.json, timeline.txt"
          + ("" if args.no_figures else ", fig4-10 PNGs")
          + ("" if args.no_figures or args.no_animation else ", recovery.gif"))
    return 0


# -------------------------------------------------------------------------- ftc_replay
# --wait-subscribers: once the readers are matched, play only after they stayed so this long.
# A reader lists a new publisher by node name a moment after it matches it, and ftc's nodes
# drop samples from a publisher they cannot name yet (ftc_ros.guard).
MATCH_SETTLE_S = 0.5
class PlayerNode:
    """Publishes a bag's messages raw with their recorded timing and QoS."""

    def __init__(self, bag: Bag, rate: float, start_offset: float, loop: bool, clock: bool,
                 wait_subscribers: int, as_recorded: bool = False):
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        self.node = Node("ftc_replay")
        self.nodes = [self.node]
        self.bag, self.rate, self.loop, self.clock = bag, rate, loop, clock
        self.pubs = {}
        owners = {}
        if as_recorded:
            # each of ftc's topics from a node named as its owner (qos.INTERFACES), so ftc's
            # nodes take the replay for the recorded publishers instead of a stray
            for name, iface in qos.INTERFACES.items():
                for t in iface["publish"]:
                    owners.setdefault(t, name)
        by_name = {}
        for cid, ch in bag.channels.items():
            if clock and ch.topic == "/clock":
                continue
            cls = message_class(bag.type_of(cid))
            profile = qos_from_yaml(ch.metadata.get("offered_qos_profiles", ""))
            owner = owners.get(ch.topic)
            node = self.node
            if owner is not None:
                if owner not in by_name:
                    by_name[owner] = Node(owner)
                    self.nodes.append(by_name[owner])
                node = by_name[owner]
            self.pubs[cid] = node.create_publisher(cls, ch.topic, profile)
        clock_node = self.node
        if as_recorded and clock:
            clock_node = by_name.get("ftc_sim") or Node("ftc_sim")
            if clock_node not in self.nodes:
                self.nodes.append(clock_node)
        self.clock_pub = clock_node.create_publisher(Clock, "/clock", 10) if clock else None
        self.messages = [m for m in bag.messages if m.channel_id in self.pubs]
        if self.messages:
            t0 = self.messages[0].log_time + int(start_offset * 1e9)
            self.messages = [m for m in self.messages if m.log_time >= t0]
        self.wait_subscribers = wait_subscribers
        self.published = 0

    def ready(self) -> bool:
        return all(p.get_subscription_count() >= self.wait_subscribers for p in self.pubs.values())

    def play(self, spin) -> None:
        from rosgraph_msgs.msg import Clock
        from ftc_ros.mapping import time_to_msg
        while True:
            if not self.messages:
                return
            t0 = self.messages[0].log_time
            w0 = time.monotonic()
            for m in self.messages:
                due = w0 + (m.log_time - t0) / 1e9 / self.rate
                while True:
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    spin(min(left, 0.05))
                if self.clock_pub is not None:
                    self.clock_pub.publish(Clock(clock=time_to_msg(m.publish_time / 1e9)))
                self.pubs[m.channel_id].publish(m.data)
                self.published += 1
            if not self.loop:
                return


def replay_main(argv: list[str] | None = None) -> int:
    import rclpy
    import rclpy.executors
    from rclpy.executors import ExternalShutdownException
    raw = sys.argv[1:] if argv is None else argv
    ros_split = raw.index("--ros-args") if "--ros-args" in raw else len(raw)
    ap = argparse.ArgumentParser(prog="ftc_replay", description="replay an MCAP bag raw")
    ap.add_argument("bag")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--topics", nargs="+", default=None)
    ap.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds")
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--clock", action="store_true", help="publish /clock from the bag's stamps")
    ap.add_argument("--as-recorded", action="store_true",
                    help="publish each of ftc's topics under its owner's node name (ftc_sim, "
                         "ftc_controller, ftc_supervisor), so that ftc's nodes use the replay "
                         "(without it they ignore it as a stray publisher)")
    ap.add_argument("--wait-subscribers", type=int, default=0,
                    help="wait until every topic has this many subscribers before playing")
    args = ap.parse_args(raw[:ros_split])
    if args.rate <= 0:
        return _fail("ftc_replay", "--rate must be > 0")
    try:
        bag = read_bag(args.bag, args.topics)
    except BagError as exc:
        return _fail("ftc_replay", str(exc))
    if bag.truncated:
        print(f"ftc_replay: warning: truncated bag, playing the {len(bag.messages)} readable "
              "messages", file=sys.stderr)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=[sys.argv[0]] + raw[ros_split:])
    player = None
    try:
        player = PlayerNode(bag, args.rate, args.start_offset, args.loop, args.clock,
                            args.wait_subscribers, args.as_recorded)
        ex = rclpy.executors.SingleThreadedExecutor()
        for n in player.nodes:
            ex.add_node(n)
        since = None
        while since is None or time.monotonic() - since < MATCH_SETTLE_S:
            ex.spin_once(timeout_sec=0.05)
            since = (since or time.monotonic()) if player.ready() else None
        player.play(lambda s: ex.spin_once(timeout_sec=s))
        end = time.monotonic() + 0.5     # let reliable readers take the last samples
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        print(f"ftc_replay: published {player.published} messages", file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SchemaError as exc:
        return _fail("ftc_replay", str(exc))
    finally:
        if player is not None:
            for n in player.nodes:
                n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
