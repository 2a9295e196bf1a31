"""The live view's edge: a Foxglove WebSocket server on a flight's channels (foxglove-sdk).

`LiveServer(flog.context, host, port, commands)` serves every channel of the flight's context
(the same ones the log gets) and, when `commands` is given, the operator's controls as
Foxglove services (JSON):

  swing_on, swing_off   swing control on/off at the next tick
  swing                 {"on": true|false}
  land                  land now (load first)
  abort                 hand every vehicle to PX4's LAND at once
  status                the flight's state

each answered with the same JSON answer `offboard ctl` prints, and the swing state as the
parameter `swing_control` (get, set, subscribe). They go through the same handler as
`offboard ctl` (`Commands`), so they do exactly what it does, with the same log events.

A slow or stuck viewer never blocks the flight: the SDK keeps a bounded outbox per viewer
(`BACKLOG_MESSAGES`) and drops its oldest data messages when it is full; a viewer whose
control messages back up as well is disconnected. The SDK says so in its log (once per
episode, not per message): those notices are counted in `stats()` (outbox_full, dropped
viewers) and printed at the end.
"""

from __future__ import annotations

import concurrent.futures
import ipaddress
import json
import logging
import queue
import sys
import threading
from typing import Callable, Optional

import foxglove
from foxglove import Schema
from foxglove.websocket import (Capability, MessageSchema, Parameter, ServerListener, Service,
                                ServiceSchema)

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
BACKLOG_MESSAGES = 512  # per viewer: about 1.5 s of everything at 50 Hz, 25 Hz scene
COMMAND_TIMEOUT_S = 2.0
STOP_TIMEOUT_S = 1.0
SWING_PARAMETER = "swing_control"

_REQUEST_SCHEMA = {"title": "coop_load.Command", "type": "object",
                   "properties": {"on": {"type": "boolean",
                                         "description": "swing: true on, false off"}}}
_ANSWER_SCHEMA = {"title": "coop_load.Answer", "type": "object",
                  "properties": {"ok": {"type": "boolean"}, "error": {"type": "string"}}}


def parse_address(text: Optional[str]) -> tuple[str, int]:
    """"HOST:PORT", "HOST", ":PORT" or "PORT" (None: 127.0.0.1:8765)."""
    if text is None or text == "":
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = (DEFAULT_HOST, text) if text.isdigit() else (text, str(DEFAULT_PORT))
    host = host.strip("[]") or DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--live {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8765") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--live {text!r}: port {p} is not in 0..65535")
    return host, p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(host: str, port: int) -> Optional[str]:
    """The warning for a server reachable from other machines (None on loopback)."""
    if is_loopback(host):
        return None
    return (f"WARNING: the live view listens on {host}:{port}, not on loopback: anyone who "
            f"can reach this machine on the network can switch swing control, land and abort "
            f"the vehicles from a Foxglove viewer")


class Commands:
    """Operator requests from the server's threads to the thread that owns the flight.

    `submit(request)` (any thread) waits for the answer of `handler(request)`, run in the
    owner's thread: with `loop` (asyncio) as soon as the loop is free, otherwise at the
    owner's next `drain()` (the lockstep sim's tick)."""

    def __init__(self, handler: Callable[[dict], dict], loop=None,
                 timeout_s: float = COMMAND_TIMEOUT_S):
        self.handler = handler
        self.loop = loop
        self.timeout_s = timeout_s
        self._queue: "queue.SimpleQueue[tuple[dict, concurrent.futures.Future]]" = \
            queue.SimpleQueue()
        self.closed = False

    def submit(self, request: dict) -> dict:
        if self.closed:
            return {"ok": False, "error": "the flight is over"}
        fut: concurrent.futures.Future = concurrent.futures.Future()
        if self.loop is not None:
            self.loop.call_soon_threadsafe(self._run, request, fut)
        else:
            self._queue.put((request, fut))
        try:
            return fut.result(timeout=self.timeout_s)
        except concurrent.futures.TimeoutError:
            return {"ok": False, "error": f"no answer within {self.timeout_s:g} s"}

    def drain(self) -> int:
        n = 0
        while True:
            try:
                request, fut = self._queue.get_nowait()
            except queue.Empty:
                return n
            self._run(request, fut)
            n += 1

    def _run(self, request: dict, fut: concurrent.futures.Future) -> None:
        try:
            answer = self.handler(request)
        except Exception as exc:  # noqa: BLE001 - a bad request never hurts the flight
            answer = {"ok": False, "error": str(exc)}
        if not fut.done():
            fut.set_result(answer)

    def close(self) -> None:
        self.closed = True
        self.drain()


class _SdkNotices(logging.Handler):
    """Counts the SDK's notices about viewers that fall behind (its log, forwarded here)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.outbox_full = 0
        self.dropped_viewers = 0
        self._stderr = logging.StreamHandler(sys.stderr)
        self._stderr.setLevel(logging.WARNING)

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if "outbox for client" in text and "full" in text:
            self.outbox_full += 1
        elif text.startswith("Dropping client"):
            self.dropped_viewers += 1
        if record.levelno >= logging.WARNING:
            self._stderr.emit(record)


_notices: Optional[_SdkNotices] = None


def _sdk_notices() -> _SdkNotices:
    global _notices
    if _notices is None:
        _notices = _SdkNotices()
        lg = logging.getLogger("foxglove")
        lg.addHandler(_notices)
        lg.setLevel(logging.INFO)
        lg.propagate = False
        foxglove.set_log_level("INFO")  # the SDK's own log into Python's (first call only)
    return _notices


def _json_schema(schema: dict) -> MessageSchema:
    return MessageSchema(encoding="json", schema=Schema(
        name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()))


class LiveServer(ServerListener):
    """A Foxglove WebSocket server on `context` (see the module's docstring)."""

    def __init__(self, context, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 commands: Optional[Commands] = None, name: str = "coop-load",
                 swing_state: Optional[Callable[[], bool]] = None):
        self.commands = commands
        self.swing_state = swing_state or (lambda: False)
        self.notices = _sdk_notices()
        self._outbox0, self._dropped0 = self.notices.outbox_full, self.notices.dropped_viewers
        self._viewers: dict[int, int] = {}
        self._lock = threading.Lock()
        self._published_swing: Optional[bool] = None
        self.service_calls = 0
        caps, services = [], []
        if commands is not None:
            caps = [Capability.Services, Capability.Parameters]
            schema = ServiceSchema(name="coop_load.Command", request=_json_schema(
                _REQUEST_SCHEMA), response=_json_schema(_ANSWER_SCHEMA))
            for sname, fixed in (("swing_on", {"cmd": "swing", "on": True}),
                                 ("swing_off", {"cmd": "swing", "on": False}),
                                 ("swing", None), ("land", {"cmd": "land"}),
                                 ("abort", {"cmd": "abort"}), ("status", {"cmd": "status"})):
                services.append(Service(name=sname, schema=schema,
                                        handler=self._service_handler(sname, fixed)))
        self.server = foxglove.start_server(
            name=name, host=host, port=port, capabilities=caps, server_listener=self,
            supported_encodings=["json"], services=services or None, context=context,
            message_backlog_size=BACKLOG_MESSAGES)
        self.host = host
        self.port = self.server.port

    # ------------------------------------------------------------------ services
    def _service_handler(self, name: str, fixed: Optional[dict]):
        def handle(request) -> bytes:
            self.service_calls += 1
            if fixed is not None:
                req = dict(fixed)
            else:
                try:
                    body = json.loads(request.payload or b"{}")
                except ValueError:
                    body = None
                if not isinstance(body, dict) or not isinstance(body.get("on"), bool):
                    return json.dumps({"ok": False, "error": 'swing wants {"on": true} or '
                                       '{"on": false}'}).encode()
                req = {"cmd": "swing", "on": body["on"]}
            answer = self.commands.submit(req)
            return json.dumps(answer, default=_jsonable).encode()

        return handle

    # ------------------------------------------------------------------ listener (SDK threads)
    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self._viewers[client.id] = self._viewers.get(client.id, 0) + 1

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            n = self._viewers.get(client.id, 0) - 1
            if n <= 0:
                self._viewers.pop(client.id, None)
            else:
                self._viewers[client.id] = n

    def on_get_parameters(self, client, param_names, request_id=None):
        if param_names and SWING_PARAMETER not in param_names:
            return []
        return [Parameter(SWING_PARAMETER, value=bool(self.swing_state()))]

    def on_set_parameters(self, client, parameters, request_id=None):
        value = bool(self.swing_state())
        for p in parameters:
            if p.name == SWING_PARAMETER and isinstance(p.get_value(), bool) and \
                    self.commands is not None:
                answer = self.commands.submit({"cmd": "swing", "on": p.get_value()})
                if answer.get("ok"):  # taken: in force from the next tick
                    value = bool(answer.get("swing_control", p.get_value()))
                    self._published_swing = value
        return [Parameter(SWING_PARAMETER, value=value)]

    def on_parameters_subscribe(self, param_names) -> None:
        self._published_swing = None  # publish at the next tick

    # ------------------------------------------------------------------ flight side
    def publish_swing(self, requested: bool) -> None:
        """Per tick from the flight: the parameter's subscribers hear of a change."""
        if self.commands is None or requested == self._published_swing:
            return
        self._published_swing = requested
        self.server.publish_parameter_values([Parameter(SWING_PARAMETER, value=requested)])

    def viewers(self) -> int:
        with self._lock:
            return len(self._viewers)

    def stats(self) -> dict:
        return {"viewers": self.viewers(), "service_calls": self.service_calls,
                "outbox_full": self.notices.outbox_full - self._outbox0,
                "dropped_viewers": self.notices.dropped_viewers - self._dropped0}

    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def close(self, timeout_s: float = STOP_TIMEOUT_S) -> bool:
        """Stop serving. The SDK's stop() waits for every viewer's connection to wind down,
        for ever if a viewer has stopped reading (a full TCP window): it runs in a thread of
        its own here and is left to the process exit after `timeout_s`. True if it stopped."""
        if self.commands is not None:
            self.commands.close()
        stopper = threading.Thread(target=self.server.stop, name="foxglove-stop", daemon=True)
        stopper.start()
        stopper.join(timeout_s)
        self.stopped_cleanly = not stopper.is_alive()
        return self.stopped_cleanly


def _jsonable(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return str(value)
