"""Only the node that owns a topic may feed it: stray publishers are named and ignored.

A stray publisher is ordinary in ROS (a ``ros2 topic pub``, a second controller, a bag
replayed on the wrong domain), and one well-formed command from one can take the arm.  rclpy
7.1's MessageInfo has no publisher GID, so a sample cannot be traced to its writer (and its
EventsExecutor, the nodes' default, cannot even deliver MessageInfo: the publication sequence
numbers that could tell two writers' streams apart are out of reach).  The graph stands in:

Each guarded topic has the node names allowed to publish on it (``interface.*_node``).
While the graph shows a publisher of another node, *every* sample on that topic is dropped
(which of them are the stray's cannot be told), the node reports the stray's node name and
the topic on /diagnostics at ERROR, and goes on dropping for ``QUARANTINE_S`` after it leaves
(its samples may still be queued).  The graph is read on every sample -- a publisher count
(1.3 us), the endpoint list only when the count changes -- so a stray's first sample already
finds it listed (the middleware lists a writer when it matches it, before any of its data can
reach a callback), and every ``GRAPH_CHECK_S`` on a timer, so a silent stray is named too:
the count then, the list only where it changed (a list costs 0.1-1 ms, which a 2 ms loop
cannot spare four times a second) or every ``FULL_CHECK_TICKS`` (a stray that took a
leaving publisher's place between two ticks).

What this cannot do: tell a second live instance of an allowed node from a restarted one's
stale predecessor (both are publishers of that node name until the dead one's DDS lease
expires), so more than one publisher of an allowed node is reported (WARN) but not blocked;
nor stop a process that takes an allowed node name.  That takes DDS Security
(README, "Security").
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Sequence

QUARANTINE_S = 0.5
GRAPH_CHECK_S = 0.25
FULL_CHECK_TICKS = 20     # ... and each topic's endpoint list read anyway every 5 s
# the graph lists a new endpoint a moment before it knows its node (rmw's placeholder
# name): such a publisher is not trusted (its samples are dropped), but it is called a
# stray only if it stays unnamed this long
UNNAMED = "_NODE_NAME_UNKNOWN_"
UNNAMED_GRACE_S = 1.0


@dataclasses.dataclass
class _Topic:
    allowed: tuple[str, ...]
    n_seen: int = -1
    strays: dict = dataclasses.field(default_factory=dict)   # gid -> node name
    unnamed: dict = dataclasses.field(default_factory=dict)  # gid -> first seen (monotonic)
    doubles: tuple = ()          # allowed nodes with more than one publisher here
    quarantine_until: float = -math.inf


def doubled(publishers: Sequence, allowed: Sequence[str]) -> tuple[str, ...]:
    """The allowed node names with more than one publisher on the topic."""
    names = [p.node_name for p in publishers if p.node_name in allowed]
    return tuple(sorted({n for n in names if names.count(n) > 1}))


def strays(publishers: Sequence, allowed: Sequence[str]) -> dict[tuple, str]:
    """{gid: node name} of the publishers (rclpy TopicEndpointInfo) not of an allowed node."""
    return {tuple(p.endpoint_gid): (p.node_namespace.rstrip("/") + "/" + p.node_name)
            for p in publishers if p.node_name not in allowed}


class PublisherGuard:
    """Guards a node's subscriptions (see the module docstring)."""

    def __init__(self, node, diag, allowed: dict[str, Sequence[str]]) -> None:
        from .runtime import wall_timer
        self.node, self.diag = node, diag
        self.topics: dict[str, _Topic] = {}
        self.ticks = 0
        for t, a in allowed.items():
            self.watch(t, a)
        wall_timer(node, GRAPH_CHECK_S, self.check_all)

    def watch(self, topic: str, allowed: Sequence[str]) -> None:
        """Guard ``topic`` (once: a topic guarded already keeps its state)."""
        from rclpy.validate_full_topic_name import validate_full_topic_name
        if topic not in self.topics:
            validate_full_topic_name(topic)   # absolute and valid: _count needs no expansion
            self.topics[topic] = _Topic(tuple(allowed))

    def intruded(self, topic: str | None = None) -> bool:
        """A stray publisher is on the topic (any guarded topic), or just left it."""
        now = time.monotonic()
        ts = self.topics.values() if topic is None else [self.topics[topic]]
        return any(t.strays or t.unnamed or now < t.quarantine_until for t in ts)

    def check_all(self) -> None:
        """The timer's look: a topic's endpoint list where its publisher count changed, a
        stray or an unnamed publisher is on it, or its full read is due (one topic a tick)."""
        self.ticks += 1
        for i, (topic, st) in enumerate(self.topics.items()):
            due = (self.ticks + i) % FULL_CHECK_TICKS == 0
            if due or st.strays or st.unnamed or self._count(topic) != st.n_seen:
                self._check(topic)

    def _check(self, topic: str) -> None:
        st = self.topics[topic]
        try:
            infos = self.node.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - a graph query during shutdown
            return
        now = time.monotonic()
        st.n_seen = len(infos)
        found = strays(infos, st.allowed)
        unnamed = {g for g, who in found.items() if who.endswith(UNNAMED)}
        vanished_unnamed = set(st.unnamed) - set(found)    # came and went unidentified
        st.unnamed = {g: st.unnamed.get(g, now) for g in unnamed}
        now_strays = {g: who for g, who in found.items()
                      if g not in unnamed or now - st.unnamed[g] > UNNAMED_GRACE_S}
        for gid, who in now_strays.items():
            if st.strays.get(gid) != who:
                self.node.get_logger().error(
                    f"unexpected publisher {who} on {topic} (only {', '.join(st.allowed)} may "
                    "publish there): its samples are not used")
        gone = [who for gid, who in st.strays.items() if gid not in found]
        if gone or vanished_unnamed:
            st.quarantine_until = now + QUARANTINE_S
        if gone:
            self.node.get_logger().warning(f"unexpected publisher {', '.join(gone)} left "
                                           f"{topic}: samples used again in {QUARANTINE_S} s")
        changed = now_strays != st.strays
        st.strays = now_strays
        doubles = doubled(infos, st.allowed)
        if doubles and doubles != st.doubles:
            self.diag.warn("second_publisher", f"{topic}: {len(infos)} publishers of "
                           f"{', '.join(doubles)} (a restart leaves the old one listed until "
                           "its DDS lease expires; two live instances cannot be told apart)")
        st.doubles = doubles
        if changed:
            self._alarm()

    def _alarm(self) -> None:
        text = "; ".join(f"unexpected publisher {who} on {topic}"
                         for topic, st in self.topics.items() for who in st.strays.values())
        self.diag.set_alarm("unexpected_publisher", text)
        self.node.heartbeat()          # named on /diagnostics now, not at the next report

    def _count(self, topic: str) -> int:
        """node.count_publishers(topic) without its name expansion and validation on every
        call (7.3 -> 1.3 us): the guarded topics are absolute names, checked once here."""
        handle = self.node.handle
        with handle:
            return handle.get_count_publishers(topic)

    def admit(self, topic: str) -> bool:
        """True if a sample on ``topic`` may be used now."""
        st = self.topics[topic]
        if self._count(topic) != st.n_seen or st.strays or st.unnamed:
            self._check(topic)
        if self.intruded(topic):
            self.diag.count("unexpected_publisher")
            return False
        return True

    def subscription(self, msg_type, topic: str, callback: Callable, qos_profile,
                     tap: Callable[[bytes], None] | None = None):
        """create_subscription whose callback sees only admitted samples.  ``tap``: called
        with every sample's bytes first, admitted or not (a recorder in the process: it
        keeps what was on the topic, as ftc_record would)."""
        if tap is not None:
            from rclpy.serialization import deserialize_message

            def tapped(data):
                tap(data)
                if self.admit(topic):
                    callback(deserialize_message(data, msg_type))
            return self.node.create_subscription(msg_type, topic, tapped, qos_profile, raw=True)

        def guarded(msg):
            if self.admit(topic):
                callback(msg)
        return self.node.create_subscription(msg_type, topic, guarded, qos_profile)
