"""Small helper that publishes one node's DiagnosticStatus list on /diagnostics."""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from . import qos
from .mapping import kv


class Diagnostics:
    OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

    def __init__(self, node, name: str) -> None:
        self.node = node
        self.name = name
        self.pub = node.create_publisher(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, qos.DIAGNOSTICS)
        self.counts: dict[str, int] = {}
        self._last_log: dict[str, float] = {}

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
        from .mapping import MessageError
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
        arr.status = [DiagnosticStatus(level=level, name=self.name, message=message,
                                       hardware_id="puma600", values=vals)]
        self.pub.publish(arr)
