"""A small Foxglove WebSocket protocol client for the live-view tests (no tests here).

Speaks the protocol the foxglove-sdk serves (subprotocol `foxglove.sdk.v1`) over `websockets`:
JSON control messages (serverInfo, advertise, advertiseServices, subscribe, getParameters,
parameterValues, serviceCallFailure) and the binary ones (0x01 message data, 0x02 service
call request, 0x03 service call response). Protobuf payloads (foxglove.SceneUpdate, ...) are
decoded with the descriptor the server advertises, through `google.protobuf`.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from typing import Optional

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA, OP_SERVICE_REQUEST, OP_SERVICE_RESPONSE = 0x01, 0x02, 0x03


def protobuf_class(schema_b64: str, name: str):
    """The message class of `name` from an advertised FileDescriptorSet (base64)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


class FoxgloveClient:
    def __init__(self, ws):
        self.ws = ws
        self.server_info: Optional[dict] = None
        self.channels: dict[int, dict] = {}       # id -> advertised channel
        self.services: dict[str, dict] = {}       # name -> advertised service
        self.subscriptions: dict[int, int] = {}   # subscription id -> channel id
        self.messages: list[tuple[str, int, bytes, float]] = []  # topic, log ns, data, rx
        self.responses: dict[int, tuple[str, bytes]] = {}         # call id -> answer
        self.failures: dict[int, str] = {}
        self.parameters: list[dict] = []
        self.json_messages: list[dict] = []
        self._next_call = 1

    @classmethod
    async def connect(cls, url: str, timeout_s: float = 10.0) -> "FoxgloveClient":
        end = time.monotonic() + timeout_s
        while True:
            try:
                ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                              open_timeout=2)
                break
            except (OSError, websockets.exceptions.InvalidHandshake, asyncio.TimeoutError):
                if time.monotonic() > end:
                    raise
                await asyncio.sleep(0.1)
        return cls(ws)

    async def pump(self, seconds: float) -> None:
        """Read whatever comes for this long."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            try:
                raw = await asyncio.wait_for(self.ws.recv(), left)
            except asyncio.TimeoutError:
                return
            self._handle(raw)

    async def pump_until(self, pred, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not pred():
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                raw = await asyncio.wait_for(self.ws.recv(), left)
            except asyncio.TimeoutError:
                return pred()
            self._handle(raw)
        return True

    def _handle(self, raw) -> None:
        if isinstance(raw, str):
            msg = json.loads(raw)
            self.json_messages.append(msg)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
            elif op == "advertiseServices":
                for s in msg["services"]:
                    self.services[s["name"]] = s
            elif op == "parameterValues":
                self.parameters.append(msg)
            elif op == "serviceCallFailure":
                self.failures[msg["callId"]] = msg.get("message", "")
            return
        op = raw[0]
        if op == OP_MESSAGE_DATA:
            sub, log_ns = struct.unpack_from("<IQ", raw, 1)
            topic = self.channels[self.subscriptions[sub]]["topic"]
            self.messages.append((topic, log_ns, bytes(raw[13:]), time.monotonic()))
        elif op == OP_SERVICE_RESPONSE:
            _sid, call, n = struct.unpack_from("<III", raw, 1)
            enc = raw[13:13 + n].decode()
            self.responses[call] = (enc, bytes(raw[13 + n:]))

    def topic_channel(self, topic: str) -> dict:
        for ch in self.channels.values():
            if ch["topic"] == topic:
                return ch
        raise KeyError(f"{topic} not advertised; have {sorted(self.topics())}")

    def topics(self) -> set[str]:
        return {ch["topic"] for ch in self.channels.values()}

    async def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            ch = self.topic_channel(topic)
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = ch["id"]
            subs.append({"id": sid, "channelId": ch["id"]})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def call(self, service: str, payload: dict, timeout_s: float = 5.0) -> dict:
        s = self.services[service]
        call = self._next_call
        self._next_call += 1
        enc = b"json"
        data = json.dumps(payload).encode()
        await self.ws.send(struct.pack("<BIII", OP_SERVICE_REQUEST, s["id"], call, len(enc))
                           + enc + data)
        ok = await self.pump_until(lambda: call in self.responses or call in self.failures,
                                   timeout_s)
        if not ok:
            raise TimeoutError(f"no answer to {service} within {timeout_s} s")
        if call in self.failures:
            raise RuntimeError(f"{service} failed: {self.failures[call]}")
        return json.loads(self.responses[call][1])

    async def get_parameters(self, names, timeout_s: float = 5.0) -> list[dict]:
        n = len(self.parameters)
        await self.ws.send(json.dumps({"op": "getParameters", "parameterNames": list(names),
                                       "id": "get"}))
        await self.pump_until(lambda: len(self.parameters) > n, timeout_s)
        return self.parameters[n]["parameters"] if len(self.parameters) > n else []

    async def set_parameters(self, values: dict, timeout_s: float = 5.0) -> list[dict]:
        n = len(self.parameters)
        await self.ws.send(json.dumps({"op": "setParameters", "id": "set", "parameters": [
            {"name": k, "value": v} for k, v in values.items()]}))
        await self.pump_until(lambda: len(self.parameters) > n, timeout_s)
        return self.parameters[n]["parameters"] if len(self.parameters) > n else []

    def json_of(self, topic: str) -> list[tuple[int, dict]]:
        return [(ns, json.loads(d)) for t, ns, d, _rx in self.messages if t == topic]

    async def close(self) -> None:
        await self.ws.close()
