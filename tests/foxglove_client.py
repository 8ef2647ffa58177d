"""A Foxglove WebSocket client, as the app is one: subprotocol foxglove.sdk.v1, serverInfo and
advertise (JSON text), subscribe, then binary message frames (opcode 1, subscription id,
timestamp, payload) decoded with each channel's advertised schema -- protobuf from its
FileDescriptorSet, JSON as JSON, CDR left as bytes."""

from __future__ import annotations

import base64
import json
import struct
import threading
import time


def _protobuf_class(schema_name: str, schema_b64: str):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class FoxgloveClient:
    def __init__(self, url: str, topics: list[str], timeout: float = 10.0) -> None:
        from websockets.sync.client import connect
        self._conn = connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=timeout)
        self.ws = self._conn.__enter__()
        self.topics = topics
        self.channels: dict[int, dict] = {}
        self.subs: dict[int, dict] = {}       # subscription id -> channel
        self.messages: dict[str, list] = {t: [] for t in topics}   # (timestamp ns, decoded)
        self.server_info: dict | None = None
        self._decoders: dict[int, object] = {}
        self._stop = False
        self._next_sub = 1
        self.errors: list[str] = []
        self.assets: dict[int, tuple[int, str, bytes]] = {}   # request id -> status, error, data
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _subscribe(self, ch: dict) -> None:
        sid = self._next_sub
        self._next_sub += 1
        self.subs[sid] = ch
        enc = ch["encoding"]
        if enc == "protobuf":
            self._decoders[sid] = _protobuf_class(ch["schemaName"], ch["schema"]).FromString
        elif enc == "json":
            self._decoders[sid] = lambda b: json.loads(b.decode())
        else:
            self._decoders[sid] = bytes
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": sid, "channelId": ch["id"]}]}))

    def _run(self) -> None:
        while not self._stop:
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - closed
                return
            try:
                if isinstance(m, str):
                    d = json.loads(m)
                    if d.get("op") == "serverInfo":
                        self.server_info = d
                    elif d.get("op") == "advertise":
                        for ch in d["channels"]:
                            self.channels[ch["id"]] = ch
                            if ch["topic"] in self.topics:
                                self._subscribe(ch)
                elif m[0] == 4:             # fetchAsset response
                    rid, status, n = struct.unpack_from("<IBI", m, 1)
                    err = m[10:10 + n].decode()
                    self.assets[rid] = (status, err, bytes(m[10 + n:]))
                elif m[0] == 1:
                    sid, ts = struct.unpack_from("<IQ", m, 1)
                    ch = self.subs.get(sid)
                    if ch is not None:
                        self.messages[ch["topic"]].append((ts, self._decoders[sid](m[13:])))
            except Exception as exc:  # noqa: BLE001 - recorded for the test to show
                self.errors.append(f"{type(exc).__name__}: {exc}")

    def fetch_asset(self, uri: str, request_id: int, timeout: float = 5.0):
        """(status, error, data) of a fetchAsset request (status 0: found)."""
        self.ws.send(json.dumps({"op": "fetchAsset", "uri": uri, "requestId": request_id}))
        self.wait(lambda: request_id in self.assets, timeout)
        return self.assets.get(request_id)

    def subscribed(self) -> bool:
        return {c["topic"] for c in self.subs.values()} >= set(self.topics)

    def wait(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.05)
        return predicate()

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self._conn.__exit__(None, None, None)
