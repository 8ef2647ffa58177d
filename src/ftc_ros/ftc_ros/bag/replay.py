"""``ftc_replay``: a bag's messages published raw, with their recorded timing and QoS."""

from __future__ import annotations

import argparse
import os
import sys
import time

from .. import qos
from .cli import _fail
from .reader import Bag, BagError, read_bag
from .schema import SchemaError, message_class, qos_from_yaml


# --wait-subscribers: once the readers are matched, play only after they stayed so this long.
# A reader lists a new publisher by node name a moment after it matches it, and ftc's nodes
# drop samples from a publisher they cannot name yet (ftc_ros.guard).
MATCH_SETTLE_S = 0.5
# --message-order, as rosbag2's: by the time the recorder received each message, or by the
# time it was sent (its stamp; ties in received order)
ORDERS = ("received", "sent")


def message_time(order: str):
    """The time a message is ordered and paced by (ns)."""
    if order not in ORDERS:
        raise ValueError(f"message order {order!r}: one of {', '.join(ORDERS)}")
    return (lambda m: m.log_time) if order == "received" else (lambda m: m.publish_time)


class PlayerNode:
    """Publishes a bag's messages raw with their recorded timing and QoS.

    ``order`` "sent" replays a lockstep run step by step: the recorder received the two
    streams of a step in whichever order its readers ran, so a re-offered state could come
    before the command its step was judged with, which a lockstep reader must then take for
    a lost command."""

    def __init__(self, bag: Bag, rate: float, start_offset: float, loop: bool, clock: bool,
                 wait_subscribers: int, as_recorded: bool = False, order: str = "received"):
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
        self.time_of = message_time(order)
        self.messages = sorted((m for m in bag.messages if m.channel_id in self.pubs),
                               key=self.time_of)
        if self.messages:
            t0 = self.time_of(self.messages[0]) + int(start_offset * 1e9)
            self.messages = [m for m in self.messages if self.time_of(m) >= t0]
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
            t0 = self.time_of(self.messages[0])
            w0 = time.monotonic()
            for m in self.messages:
                due = w0 + (self.time_of(m) - t0) / 1e9 / self.rate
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
    ap.add_argument("--message-order", choices=ORDERS, default="received",
                    help="play in the order the recorder received the messages, or in the "
                         "order they were sent (their stamps: a lockstep run step by step)")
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
                            args.wait_subscribers, args.as_recorded, args.message_order)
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
