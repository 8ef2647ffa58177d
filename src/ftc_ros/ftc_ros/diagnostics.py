"""Small helper that publishes one node's DiagnosticStatus list on /diagnostics."""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from . import qos
from .mapping import MessageError, kv


def _core(profile):
    """Reliability and durability only: the graph reports a peer's infinite deadline and
    lease duration as finite DDS maxima, which rcl then calls incompatible with our
    unspecified ones (the nodes set neither)."""
    from rclpy.qos import QoSProfile
    return QoSProfile(depth=max(1, profile.depth), reliability=profile.reliability,
                      durability=profile.durability)


def qos_problems(own_qos, own_type: str, peers, we_publish: bool) -> list[tuple[tuple, str]]:
    """Why each peer endpoint cannot talk to ours: [((peer gid, topic type), reason)].
    ``peers`` are rclpy TopicEndpointInfo (or anything with node_name, topic_type,
    qos_profile, endpoint_gid).  The same checks as rclpy's default incompatible-QoS and
    incompatible-type event handlers, done from the graph (``Diagnostics.check_qos``)."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    out = []
    for peer in peers:
        key = (tuple(peer.endpoint_gid), peer.topic_type)
        who = f"{'subscription' if we_publish else 'publisher'} of node {peer.node_name!r}"
        if peer.topic_type != own_type:
            out.append((key, f"{who} uses type {peer.topic_type}, not {own_type}"))
            continue
        pub, sub = (own_qos, peer.qos_profile) if we_publish else (peer.qos_profile, own_qos)
        compat, reason = qos_check_compatible(_core(pub), _core(sub))
        if compat == QoSCompatibility.ERROR:
            out.append((key, f"{who} has incompatible QoS: {reason.strip()}"))
    return out


class Diagnostics:
    OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

    def __init__(self, node, name: str, hardware_id: str = "") -> None:
        self.node = node
        self.name = name
        self.hardware_id = hardware_id     # the arm (the URDF's robot name)
        self.pub = node.create_publisher(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, qos.DIAGNOSTICS)
        self.counts: dict[str, int] = {}
        self.alarms: dict[str, str] = {}     # raised conditions: every status is ERROR
        self._last_log: dict[str, float] = {}
        self._qos_reported: set[tuple] = set()
        # rclpy's per-endpoint QoS event handlers are dropped (ftc_ros.runtime); this check
        # from the graph replaces them at a fraction of the cost (one steady timer)
        from .runtime import wall_timer
        self._qos_peers: dict[int, int] = {}     # entity -> peers when last read
        wall_timer(node, 2.0, self.check_qos)

    def check_qos(self) -> list[str]:
        """Log and count (``incompatible_qos``) each peer that cannot match one of the node's
        publishers or subscriptions, once per peer; returns the new reasons.  An entity's
        peers are read only when their count changed (all of a node's: 1-2.5 ms, a period
        of a 500 Hz loop)."""
        new = []
        node = self.node
        ents = [(p, True) for p in node.publishers] + [(s, False) for s in node.subscriptions]
        for ent, we_publish in ents:
            topic = ent.topic_name
            try:
                n = (node.count_subscribers(topic) if we_publish
                     else node.count_publishers(topic))
                if self._qos_peers.get(id(ent)) == n:
                    continue
                self._qos_peers[id(ent)] = n
                peers = (node.get_subscriptions_info_by_topic(topic) if we_publish
                         else node.get_publishers_info_by_topic(topic))
                own_type = ent.msg_type.__module__.split(".")[0] + "/msg/" + ent.msg_type.__name__
            except Exception:  # noqa: BLE001 - a graph query during shutdown
                return new
            for key, reason in qos_problems(ent.qos_profile, own_type, peers, we_publish):
                if (topic,) + key in self._qos_reported:
                    continue
                self._qos_reported.add((topic,) + key)
                self.count("incompatible_qos")
                node.get_logger().warning(f"{topic}: {reason}")
                new.append(f"{topic}: {reason}")
        return new

    def set_alarm(self, key: str, text: str) -> None:
        """Raise (text) or clear ('') a condition that makes every status this node
        publishes ERROR, with the text as value ``key``, until cleared."""
        if text:
            self.alarms[key] = text
        else:
            self.alarms.pop(key, None)

    def count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def warn(self, kind: str, text: str, every: float = 2.0) -> None:
        """Count a problem for /diagnostics and log it, at most once per ``every`` s a kind."""
        self.count(kind)
        now = time.monotonic()
        if now - self._last_log.get(kind, 0.0) > every:
            self._last_log[kind] = now
            self.node.get_logger().warning(text)

    def parse(self, from_msg, msg, what: str):
        """from_msg(msg), or None after counting and logging why it was dropped."""
        try:
            return from_msg(msg)
        except MessageError as exc:
            self.warn(exc.kind, f"dropped {what}: {exc}")
            return None

    def publish(self, level, message: str, values: dict | None = None, stamp=None) -> None:
        arr = DiagnosticArray()
        if stamp is not None:
            arr.header.stamp = stamp
        else:
            arr.header.stamp = self.node.get_clock().now().to_msg()
        vals = [kv(k, v) for k, v in (values or {}).items()]
        vals += [kv(f"dropped.{k}", n) for k, n in sorted(self.counts.items())]
        if self.alarms:
            level = max(level, self.ERROR)
            message = "; ".join(self.alarms.values()) + " | " + message
            vals += [kv(k, v) for k, v in sorted(self.alarms.items())]
        arr.status = [DiagnosticStatus(level=level, name=self.name, message=message,
                                       hardware_id=self.hardware_id, values=vals)]
        self.pub.publish(arr)
