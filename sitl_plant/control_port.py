"""Localhost control port of the plant: one JSON request per UDP datagram, one JSON reply.

For tests and people (`sitl-plant poke|wind|truth|status|occlude|silence|stop`). Requests are objects
with a "cmd" key, e.g. ``{"cmd": "poke", "body": "load", "impulse_n_s": [0.02, 0, 0]}``;
replies carry ``"ok": true`` or ``"ok": false, "error": "..."``. Bound to 127.0.0.1 only and
deaf to anything that is not loopback: it can push the vehicles around.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import time
from typing import Any, Callable, Optional

log = logging.getLogger(__name__)

DEFAULT_CONTROL_PORT = 14600
MAX_REPLY_BYTES = 60000  # one UDP datagram on loopback


class ControlServer:
    """Non-blocking server side; the plant loop calls `poll()` when `fileno()` is readable.

    handler(request dict) -> reply dict. Exceptions become error replies.
    """

    def __init__(self, handler: Callable[[dict], dict], port: int = DEFAULT_CONTROL_PORT,
                 host: str = "127.0.0.1"):
        if not ipaddress.ip_address(socket.gethostbyname(host)).is_loopback:
            raise ValueError(f"control port must bind a loopback address, not {host}")
        self._handler = handler
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self.requests = 0
        self.refused = 0

    @property
    def port(self) -> int:
        return self._sock.getsockname()[1]

    def fileno(self) -> int:
        return self._sock.fileno()

    def poll(self) -> None:
        for _ in range(64):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not ipaddress.ip_address(addr[0]).is_loopback:
                self.refused += 1
                continue
            self.requests += 1
            reply = self._answer(data)
            raw = json.dumps(reply, separators=(",", ":"), allow_nan=False).encode()
            if len(raw) > MAX_REPLY_BYTES:
                raw = json.dumps({"ok": False, "error": "reply too large"}).encode()
            try:
                self._sock.sendto(raw, addr)
            except OSError:
                pass

    def _answer(self, data: bytes) -> dict:
        try:
            req = json.loads(data.decode("utf-8"))
            if not isinstance(req, dict) or "cmd" not in req:
                raise ValueError('request must be a JSON object with "cmd"')
        except (UnicodeDecodeError, ValueError) as exc:
            return {"ok": False, "error": f"bad request: {exc}"}
        try:
            reply = self._handler(req)
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        except Exception as exc:  # never let a request take the plant down
            log.exception("control request %r failed", req.get("cmd"))
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        return _json_safe(reply)

    def close(self) -> None:
        self._sock.close()


def request(req: dict, port: int = DEFAULT_CONTROL_PORT, host: str = "127.0.0.1",
            timeout_s: float = 2.0, retries: int = 0) -> dict:
    """Send one request to a running plant and return its reply (client side).

    Raises TimeoutError when the plant does not answer (not running, wrong port).
    """
    raw = json.dumps(req).encode()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout_s / (retries + 1))
        for _ in range(retries + 1):
            sock.sendto(raw, (host, int(port)))
            deadline = time.monotonic() + timeout_s / (retries + 1)
            while time.monotonic() < deadline:
                try:
                    data, _ = sock.recvfrom(65535)
                except socket.timeout:
                    break
                except ConnectionRefusedError:
                    break
                return json.loads(data.decode("utf-8"))
            # only idempotent requests (ping, truth, status) should be sent with retries > 0
    raise TimeoutError(f"no answer from the plant's control port {host}:{port}")


def _json_safe(value: Any) -> Any:
    """NaN/inf become None, tuples lists: replies must be strict JSON."""
    if isinstance(value, float):
        return value if value == value and value not in (float("inf"), float("-inf")) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def parse_vector(text: str, n: int = 3) -> tuple[float, ...]:
    """'X,Y,Z' -> floats (finite), for the CLI."""
    parts = [p for p in text.replace(" ", "").split(",") if p != ""]
    if len(parts) != n:
        raise ValueError(f"expected {n} comma-separated numbers, got {text!r}")
    vals = tuple(float(p) for p in parts)
    if not all(v == v and abs(v) != float("inf") for v in vals):
        raise ValueError(f"numbers must be finite: {text!r}")
    return vals


def wait_ready(port: int, host: str = "127.0.0.1", timeout_s: float = 10.0) -> dict:
    """Poll the control port until the plant answers "ping" (for tests and scripts)."""
    deadline = time.monotonic() + timeout_s
    last: Optional[Exception] = None
    while time.monotonic() < deadline:
        try:
            return request({"cmd": "ping"}, port=port, host=host, timeout_s=0.3, retries=0)
        except (TimeoutError, OSError) as exc:
            last = exc
            time.sleep(0.05)
    raise TimeoutError(f"plant on control port {port} not ready after {timeout_s} s: {last}")
