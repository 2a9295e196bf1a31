"""asyncio receiver for the Vicon UDP Object Stream (edge).

Each datagram is stamped with the injected clock the moment the protocol sees it, screened
by sender (`sender_pin.SenderPin`), decoded, checked for frame order and handed on as
``on_frame(t_s, frame)``, with only the configured bodies in ``frame.bodies``. Nothing that
arrives on the socket can raise out of the receiver: bad datagrams are counted and dropped.

    pin = SenderPin(bodies=["quad1", "load"])      # pin the first sender of these bodies
    rx = ViconReceiver(bodies=["quad1", "load"], on_frame=cb, clock=time.monotonic,
                       sender_pin=pin)
    host, port = await rx.start(host="0.0.0.0", port=51001)
    ...
    rx.close()

Senders. With a ``sender_pin`` the pin decides which sender's datagrams are used (see
`mocap_input.sender_pin`); without one, ``allowed_sources`` (IP literals or names, resolved at
start()) keeps only those hosts, and with neither every sender is used.

Frame order. Tracker numbers its frames; a datagram whose frame number is older than the last
one delivered is dropped (``out_of_order``). A frame whose objects do not fit one datagram
comes as several datagrams with the same number and disjoint names: those are all passed on;
a datagram repeating a name already seen in that frame is a duplicate and dropped. Frame
numbers compare modulo 2**32 (wrap), and a jump back by more than ``restart_gap_frames`` is
taken as Tracker having restarted (``restarts``) rather than being dropped for ever.

Timing. The stamp is taken when the event loop gets round to the datagram, not when the
kernel received it; if the loop stalls, queued datagrams get late stamps. A small receive
buffer (``rcvbuf_bytes``) bounds how many old datagrams can queue up behind a stall.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from .sender_pin import PinEvent, SenderPin, Verdict, normalise_ip
from .vicon import DEFAULT_PORT, MalformedDatagram, ViconFrame, decode_frame

__all__ = ["ReceiverCounters", "ViconReceiver", "resolve_sources"]

log = logging.getLogger(__name__)

_FRAME_MOD = 1 << 32
_MAX_UNKNOWN_NAMES = 64  # names kept for diagnostics; bounded against a noisy sender


@dataclass
class ReceiverCounters:
    """Datagram counters, monotonically increasing from start().

    received: datagrams that reached the protocol.
    rejected_source: dropped, another sender's (not allowed, or not the pinned one).
    held: from a sender not yet pinned (the pin is still being decided): not used.
    malformed: dropped, ``decode_frame`` raised MalformedDatagram.
    decoded: decoded successfully (from a sender not rejected before decoding).
    out_of_order: dropped, frame number older than the last delivered, or a duplicate.
    restarts: frame number jumped back more than ``restart_gap_frames``: accepted as new.
    unknown_bodies: object entries (per datagram) whose name is not in ``bodies``.
    delivered: on_frame calls.
    callback_errors: on_frame raised; logged and swallowed so reception continues.
    socket_errors: errors the OS reported on the socket (e.g. ICMP port unreachable).
    """

    received: int = 0
    rejected_source: int = 0
    held: int = 0
    malformed: int = 0
    decoded: int = 0
    out_of_order: int = 0
    restarts: int = 0
    unknown_bodies: int = 0
    delivered: int = 0
    callback_errors: int = 0
    socket_errors: int = 0


async def resolve_sources(entries: Iterable[str]) -> list[str]:
    """IP literals of ``entries`` (IP literals or host names, resolved); for any receiver."""
    loop = asyncio.get_running_loop()
    out: list[str] = []
    for entry in entries:
        literal = normalise_ip(entry)
        if literal is not None:
            out.append(literal)
            continue
        for *_, sockaddr in await loop.getaddrinfo(entry, None, type=socket.SOCK_DGRAM):
            ip = normalise_ip(str(sockaddr[0]))
            if ip is not None and ip not in out:
                out.append(ip)
    return out


class ViconReceiver(asyncio.DatagramProtocol):
    """Receive Vicon UDP Object Stream datagrams and pass decoded frames on.

    bodies: object names to pass on (others are counted in ``unknown_bodies``); None passes
        every object. A datagram with none of the bodies is not passed on.
    on_frame: called as ``on_frame(t_s, frame)`` in the event loop; keep it short.
    clock: seconds, monotonic; called once per datagram on arrival. Default time.monotonic.
    allowed_sources: sender hosts to accept (IP literals or names, resolved at start());
        None accepts any sender. Ignored when ``sender_pin`` is given.
    sender_pin: decides which senders' datagrams are used (`SenderPin`); its events are
        logged here unless it has an ``on_event`` of its own.
    restart_gap_frames: a frame number this many frames (or more) older than the last
        delivered one means Tracker restarted; default 1000 (10 s at 100 Hz). Range 1..2**31.
    rcvbuf_bytes: SO_RCVBUF requested at start() (Linux doubles it); None keeps the OS
        default. Default 16384: about a dozen 1 KiB datagrams can queue behind a stall.
    """

    def __init__(
        self,
        bodies: Iterable[str] | None,
        on_frame: Callable[[float, ViconFrame], object],
        clock: Callable[[], float] = time.monotonic,
        allowed_sources: Iterable[str] | None = None,
        *,
        sender_pin: SenderPin | None = None,
        restart_gap_frames: int = 1000,
        rcvbuf_bytes: int | None = 16384,
    ) -> None:
        if not 1 <= restart_gap_frames <= _FRAME_MOD // 2:
            raise ValueError(f"restart_gap_frames {restart_gap_frames} outside 1..2**31")
        self._bodies = None if bodies is None else frozenset(bodies)
        self._on_frame = on_frame
        self._clock = clock
        self._allowed_spec = None
        if sender_pin is None:
            literals = None
            if allowed_sources is not None:
                spec = tuple(allowed_sources)
                # IP literals work before start() (tests drive datagram_received directly);
                # names are resolved by start()
                literals = [ip for ip in map(normalise_ip, spec) if ip is not None]
                if len(literals) != len(spec):
                    self._allowed_spec = spec
            sender_pin = SenderPin(self._bodies or (), literals, pin_first=False)
        self.pin = sender_pin
        if self.pin.on_event is None:
            self.pin.on_event = self._log_pin_event
        self._restart_gap = restart_gap_frames
        self._rcvbuf = rcvbuf_bytes
        self._last_frame: int | None = None
        self._names_in_last_frame: set[str] = set()
        self._transport: asyncio.DatagramTransport | None = None
        self.counters = ReceiverCounters()
        self.unknown_body_names: set[str] = set()
        self._warned: set[str] = set()

    # ------------------------------------------------------------------ lifecycle

    async def start(self, host: str = "0.0.0.0", port: int = DEFAULT_PORT) -> tuple[str, int]:
        """Bind and start receiving. Returns the bound (host, port) (useful with port 0).

        Raises OSError if the address cannot be bound, socket.gaierror if an allowed source
        name does not resolve, RuntimeError if already started.
        """
        if self._transport is not None:
            raise RuntimeError("receiver already started")
        loop = asyncio.get_running_loop()
        if self._allowed_spec is not None:
            on_event = self.pin.on_event
            self.pin = SenderPin(self._bodies or (), await resolve_sources(self._allowed_spec),
                                 pin_first=False, on_event=on_event)
        transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=(host, port))
        sock = transport.get_extra_info("socket")
        if self._rcvbuf is not None and sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self._rcvbuf)
            except OSError as exc:  # not fatal: only bounds the backlog
                log.warning("could not set SO_RCVBUF=%d: %s", self._rcvbuf, exc)
        bound = transport.get_extra_info("sockname")
        log.info("Vicon receiver listening on %s:%d", bound[0], bound[1])
        return str(bound[0]), int(bound[1])

    def close(self) -> None:
        """Stop receiving (idempotent)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    async def __aenter__(self) -> "ViconReceiver":
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._transport is not None

    # ------------------------------------------------------------------ protocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        if exc is not None:
            log.warning("Vicon receiver socket lost: %s", exc)

    def error_received(self, exc: Exception) -> None:
        self.counters.socket_errors += 1
        self._warn_once("socket", "Vicon receiver socket error: %s", exc)

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        # Stamp first: everything below only adds latency to the measurement.
        t_s = float(self._clock())
        c = self.counters
        c.received += 1
        host, port = (str(addr[0]), int(addr[1])) if addr else ("", 0)
        verdict = self.pin.screen(t_s, host, port)
        if verdict is Verdict.DROP:
            c.rejected_source += 1
            return
        try:
            frame = decode_frame(data)
        except MalformedDatagram as exc:
            c.malformed += 1
            self._warn_once("malformed", "dropping malformed Vicon datagram from %s: %s",
                            addr, exc)
            return
        c.decoded += 1
        if verdict is Verdict.ASK:
            verdict = self.pin.offer(t_s, host, port, frame.bodies.keys())
            if verdict is Verdict.DROP:
                c.rejected_source += 1
                return
            if verdict is Verdict.HOLD:
                c.held += 1
                return
        if not self._accept_order(frame):
            c.out_of_order += 1
            return
        bodies = frame.bodies
        if self._bodies is not None:
            wanted = {}
            for name, pose in bodies.items():
                if name in self._bodies:
                    wanted[name] = pose
                else:
                    c.unknown_bodies += 1
                    if (name not in self.unknown_body_names
                            and len(self.unknown_body_names) < _MAX_UNKNOWN_NAMES):
                        self.unknown_body_names.add(name)
                        log.info("Vicon object %r is not one of the configured bodies", name)
            if len(wanted) != len(bodies):
                frame = ViconFrame(frame.frame_number, wanted)
        if not frame.bodies:
            return
        c.delivered += 1
        try:
            self._on_frame(t_s, frame)
        except Exception:  # a consumer bug must not stop mocap reception
            c.callback_errors += 1
            log.exception("on_frame raised (frame %d)", frame.frame_number)

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _log_pin_event(ev: PinEvent) -> None:
        (log.warning if ev.kind in ("conflict", "dropped") else log.info)("%s", ev.text)

    def _accept_order(self, frame: ViconFrame) -> bool:
        names = frame.bodies.keys()
        last = self._last_frame
        if last is None:
            self._new_frame(frame.frame_number, names)
            return True
        ahead = (frame.frame_number - last) % _FRAME_MOD
        if ahead == 0:
            # Same frame: a continuation datagram carries other objects; a repeat is a dup.
            if not self._names_in_last_frame.isdisjoint(names):
                return False
            self._names_in_last_frame.update(names)
            return True
        if ahead < _FRAME_MOD // 2:
            self._new_frame(frame.frame_number, names)
            return True
        behind = _FRAME_MOD - ahead
        if behind >= self._restart_gap:
            self.counters.restarts += 1
            log.warning("Vicon frame number went back %d frames (%d -> %d): Tracker restart?",
                        behind, last, frame.frame_number)
            self._new_frame(frame.frame_number, names)
            return True
        return False

    def _new_frame(self, frame_number: int, names: Iterable[str]) -> None:
        self._last_frame = frame_number
        self._names_in_last_frame = set(names)

    def _warn_once(self, kind: str, msg: str, *args: object) -> None:
        if kind in self._warned:
            log.debug(msg, *args)
        else:
            self._warned.add(kind)
            log.warning(msg + " (further ones at debug level)", *args)
