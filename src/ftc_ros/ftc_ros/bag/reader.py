"""Reading MCAP bags robustly: a clear error for a missing / non-MCAP file, and for a
truncated one (a SIGKILLed recorder) every message of every complete chunk."""

from __future__ import annotations

import dataclasses
import os

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"


class BagError(Exception):
    """A bag that cannot be used; the message says why."""


@dataclasses.dataclass
class Bag:
    path: str
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: dict[str, dict[str, str]]
    truncated: bool
    error: str | None

    def topics(self) -> dict[str, Channel]:
        return {c.topic: c for c in self.channels.values()}

    def type_of(self, channel_id: int) -> str:
        return self.schemas[self.channels[channel_id].schema_id].name

    def counts(self) -> dict[str, int]:
        out = {c.topic: 0 for c in self.channels.values()}
        for m in self.messages:
            out[self.channels[m.channel_id].topic] += 1
        return out


def read_bag(path: str, topics: list[str] | None = None) -> Bag:
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file")
    with open(path, "rb") as fh:
        head = fh.read(len(MAGIC))
        if head != MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
        fh.seek(0)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        messages: list[Message] = []
        metadata: dict[str, dict[str, str]] = {}
        truncated, error = False, None
        try:
            for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
        except Exception as exc:  # noqa: BLE001 - any decode failure marks the end of the good part
            truncated, error = True, f"{type(exc).__name__}: {exc}"
    if topics:
        known = {c.topic for c in channels.values()}
        unknown = [t for t in topics if t not in known]
        if unknown:
            raise BagError(f"{path}: unknown topic(s) {unknown}; the bag has {sorted(known)}")
        ids = {c.id for c in channels.values() if c.topic in topics}
        messages = [m for m in messages if m.channel_id in ids]
        channels = {i: c for i, c in channels.items() if i in ids}
    messages.sort(key=lambda m: (m.log_time, m.sequence))
    return Bag(path, schemas, channels, messages, metadata, truncated, error)
