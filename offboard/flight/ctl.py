"""The operator's control endpoint: JSON over UDP on 127.0.0.1 (localhost only).

`offboard ctl swing on|off`, `offboard ctl status`, `offboard ctl land`, `offboard ctl abort`
send one request datagram and print the answer. Requests: {"cmd": "swing", "on": true},
{"cmd": "status"}, {"cmd": "land"}, {"cmd": "abort"}; answers {"ok": true, ...} or
{"ok": false, "error": "..."}. Bound to the loopback address only, so nothing off this machine
can switch a running flight.
"""

from __future__ import annotations

import asyncio
import json
import socket
from typing import Callable

DEFAULT_PORT = 14650
MAX_DATAGRAM = 65000


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, handler: Callable[[dict], dict]):
        self.handler = handler
        self.transport = None
        self.requests = 0
        self.errors = 0

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.requests += 1
        try:
            req = json.loads(data.decode("utf-8"))
            if not isinstance(req, dict):
                raise ValueError("a request is a JSON object")
            answer = self.handler(req)
        except Exception as exc:  # noqa: BLE001 - a bad request never hurts the flight
            self.errors += 1
            answer = {"ok": False, "error": str(exc)}
        self.transport.sendto(json.dumps(answer, default=_jsonable).encode()[:MAX_DATAGRAM],
                              addr)


def _jsonable(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return str(value)


class ControlServer:
    """Serve `handler(request) -> answer` on udp 127.0.0.1:port (0 = any free port)."""

    def __init__(self, handler: Callable[[dict], dict]):
        self.handler = handler
        self._transport = None
        self._protocol = None
        self.port = None

    async def start(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> int:
        loop = asyncio.get_running_loop()
        self._transport, self._protocol = await loop.create_datagram_endpoint(
            lambda: _Protocol(self.handler), local_addr=(host, port))
        self.port = self._transport.get_extra_info("sockname")[1]
        return self.port

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def request(cmd: dict, port: int = DEFAULT_PORT, timeout_s: float = 2.0) -> dict:
    """Send one request to a running `offboard fly` and return its answer."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        s.sendto(json.dumps(cmd).encode(), ("127.0.0.1", port))
        try:
            data, _ = s.recvfrom(MAX_DATAGRAM)
        except socket.timeout as exc:
            raise TimeoutError(f"no answer from offboard fly on udp 127.0.0.1:{port} within "
                               f"{timeout_s} s (is it running?)") from exc
    return json.loads(data)
