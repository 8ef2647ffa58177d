"""An MCAP writer laid out the way rosbag2's MCAP storage plugin lays it out (ROS 2 Jazzy)."""

from __future__ import annotations

import dataclasses
import os

from mcap.writer import CompressionType, Writer

ROS_DISTRO = "jazzy"


@dataclasses.dataclass
class _Channel:
    id: int
    topic: str
    type_name: str
    qos: str
    type_hash: str
    count: int = 0


class BagWriter:
    def __init__(self, path: str, chunk_size: int = 256 * 1024) -> None:
        self.path = path
        self._fh = open(path, "wb")
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="ftc_record (mcap-python)")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._seq = 0
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.closed = False

    def channel(self, topic: str, type_name: str, schema_text: str, qos_yaml: str,
                type_hash: str = "") -> _Channel:
        if topic in self._channels:
            return self._channels[topic]
        sid = self._schemas.get(type_name)
        if sid is None:
            sid = self._w.register_schema(type_name, "ros2msg", schema_text.encode())
            self._schemas[type_name] = sid
        meta = {"offered_qos_profiles": qos_yaml}
        if type_hash:
            meta["topic_type_hash"] = type_hash
        cid = self._w.register_channel(topic, "cdr", sid, meta)
        ch = _Channel(cid, topic, type_name, qos_yaml, type_hash)
        self._channels[topic] = ch
        return ch

    def write(self, ch: _Channel, log_time: int, data: bytes, publish_time: int) -> None:
        if self.closed:
            return
        self._seq += 1
        self._w.add_message(ch.id, log_time, data, publish_time, self._seq)
        ch.count += 1
        self.t_min = log_time if self.t_min is None else min(self.t_min, log_time)
        self.t_max = log_time if self.t_max is None else max(self.t_max, log_time)
        self._fh.flush()   # a closed chunk reaches the disk at once (SIGKILL loses only the open one)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    def rosbag2_metadata(self) -> str:
        t0 = self.t_min or 0
        dur = (self.t_max - self.t_min) if self.t_min is not None else 0
        total = sum(c.count for c in self._channels.values())
        name = os.path.basename(self.path)
        lines = ["rosbag2_bagfile_information:", "  version: 9", "  storage_identifier: mcap",
                 "  duration:", f"    nanoseconds: {dur}", "  starting_time:",
                 f"    nanoseconds_since_epoch: {t0}", f"  message_count: {total}",
                 "  topics_with_message_count:"]
        for c in self._channels.values():
            qos = "".join("\n          " + ln for ln in c.qos.rstrip("\n").splitlines())
            lines += ["    - topic_metadata:", f"        name: {c.topic}",
                      f"        type: {c.type_name}", "        serialization_format: cdr",
                      "        offered_qos_profiles: |" + qos if c.qos else
                      "        offered_qos_profiles: \"\"",
                      f"        type_description_hash: {c.type_hash or 'RIHS01_'}",
                      f"      message_count: {c.count}"]
        lines += ["  compression_format: \"\"", "  compression_mode: \"\"",
                  "  relative_file_paths:", f"    - {name}", "  files:", f"    - path: {name}",
                  "      starting_time:", f"        nanoseconds_since_epoch: {t0}",
                  "      duration:", f"        nanoseconds: {dur}",
                  f"      message_count: {total}", "  custom_data: ~",
                  f"  ros_distro: {ROS_DISTRO}"]
        return "\n".join(lines) + "\n"

    def close(self) -> None:
        if self.closed:
            return
        self._w.add_metadata("rosbag2", {"serialized_metadata": self.rosbag2_metadata(),
                                         "ROS_DISTRO": ROS_DISTRO})
        self._w.finish()
        self._fh.close()
        self.closed = True
