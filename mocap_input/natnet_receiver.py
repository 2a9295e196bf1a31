"""asyncio receiver for OptiTrack NatNet rigid bodies (edge).

    rx = NatNetReceiver(bodies=["quad1", "load"], on_frame=est.add_frame, clock=time.monotonic,
                        server_host="192.168.1.10", up_axis="y")
    await rx.start()                    # command socket up, NAT_CONNECT on its way
    ...
    rx.close()

Handshake (command port, 1510): NAT_CONNECT (the 275 bytes OptiTrack's SDK sample sends,
asking for no bitstream change) until NAT_SERVERINFO answers (every ``retry_s``);
the server info gives the protocol version every later packet is decoded in (3.x and 4.x are
supported; another version is reported and nothing is decoded). Then NAT_REQUEST_MODELDEF until
NAT_MODELDEF names every configured body (every ``retry_s`` while one is missing: an asset not
yet created in Motive); the rigid bodies' streaming names give their ids. When a frame says
Motive's tracked models changed (the flag's rising edge), or carries a rigid body id the
definitions do not have, the definitions are requested again; after a change, frames wait
(``not_ready``) until the new definitions came, so a renumbered asset is never taken for
another.

Data: multicast (default): the group (239.255.42.99) on ``data_port`` (1511), joined on
``local_interface``. Unicast (``multicast_group=None``): Motive sends the frames to the
address the client's command socket talks from, so they arrive on the command socket;
NAT_KEEPALIVE goes out every ``keepalive_s`` to keep the subscription.
ASSUMPTION (unicast): that is what the NatNet SDK's sample client and the `natnet` package
expect (their unicast data socket is never announced to the server).

Each frame packet is stamped with the injected clock on arrival, screened by sender
(`sender_pin.SenderPin`, as the Vicon receiver does), decoded (malformed: counted, dropped),
checked for order, its rigid bodies mapped id -> configured name and from Motive's world
(``up_axis`` "y" or "z") into the project's (ENU, z up), and handed on as
``on_frame(t_s, frame)`` with a `MocapFrame` the estimator's ``add_frame`` takes like a Vicon
frame. A body Motive does not track (tracking-valid flag clear) is passed on as not visible,
and a body missing from a frame is not passed on: either way the estimator gets no sample and
the body goes stale exactly as an occluded Vicon object does. Nothing that arrives on a socket
can raise out of the receiver.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from . import natnet as nn
from .natnet import MalformedPacket, ModelDefinitions, NatNetFrame, ServerInfo
from .receiver import ReceiverCounters, resolve_sources
from .sender_pin import PinEvent, SenderPin, Verdict, normalise_ip

__all__ = ["MocapFrame", "MocapPose", "NatNetCounters", "NatNetReceiver"]

log = logging.getLogger(__name__)

_FRAME_MOD = 1 << 31  # NatNet frame numbers are int32, >= 0
_MAX_UNKNOWN = 64


@dataclass(frozen=True, slots=True)
class MocapPose:
    """One body in one frame, world ENU (z up), metres; q_wxyz body-to-world."""

    position_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    visible: bool = True


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """What the receiver hands on: configured body name -> pose, plus Motive's timing.

    timestamp_s: Motive's frame time (s since it started). latency_s: Motive's own
    camera-to-transmit latency when the server sent its clock frequency, else None.
    """

    frame_number: int
    bodies: dict[str, MocapPose]
    timestamp_s: float = 0.0
    latency_s: float | None = None


@dataclass
class NatNetCounters(ReceiverCounters):
    """The Vicon receiver's counters (frame packets; ``malformed`` counts both sockets), and:

    not_ready: frames dropped before the server info and the model definitions were in.
    untracked: rigid bodies passed on as not visible (tracking-valid flag clear).
    commands: command-port packets decoded (server info, model definitions, replies).
    foreign_commands: command-port packets from a host other than the server: dropped.
    connect_requests, model_requests, keepalives: what the receiver sent.
    """

    not_ready: int = 0
    untracked: int = 0
    commands: int = 0
    foreign_commands: int = 0
    connect_requests: int = 0
    model_requests: int = 0
    keepalives: int = 0


class _Channel(asyncio.DatagramProtocol):
    def __init__(self, owner: "NatNetReceiver", name: str) -> None:
        self.owner, self.name = owner, name
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def connection_lost(self, exc) -> None:
        self.transport = None
        if exc is not None:
            log.warning("NatNet %s socket lost: %s", self.name, exc)

    def error_received(self, exc: Exception) -> None:
        self.owner.counters.socket_errors += 1
        self.owner._warn_once("socket", "NatNet %s socket error: %s", self.name, exc)

    def datagram_received(self, data: bytes, addr) -> None:
        self.owner._packet(data, addr, self.name)


class NatNetReceiver:
    """Receive NatNet rigid bodies and pass frames of the configured bodies on.

    bodies: rigid body streaming names (the mission's mocap_body names).
    on_frame: ``on_frame(t_s, MocapFrame)``, in the event loop; keep it short.
    clock: seconds, monotonic; called once per packet on arrival.
    allowed_sources, sender_pin: as for `ViconReceiver` (the pin screens frame packets).
    server_host: Motive's address (IP or name): the command port's peer.
    command_port, data_port: 1510, 1511 (Motive's defaults).
    multicast_group: the data group (239.255.42.99); None = unicast.
    local_interface: address of the interface to join the group on, and the command socket's
        bind address; "0.0.0.0": bind any, join on the interface that routes to the server
        (loopback for a server on this machine, where an any-interface join would miss it).
    up_axis: "y" (Motive's default) or "z": how Motive's streaming setting is.
    retry_s: connect / model-definition request period while unanswered, s (0.05..10).
    keepalive_s: unicast keep-alive period, s (0.1..10).
    restart_gap_frames, rcvbuf_bytes: as for `ViconReceiver`.
    """

    def __init__(
        self,
        bodies: Iterable[str],
        on_frame: Callable[[float, MocapFrame], object],
        clock: Callable[[], float] = time.monotonic,
        allowed_sources: Iterable[str] | None = None,
        *,
        sender_pin: SenderPin | None = None,
        server_host: str = "127.0.0.1",
        command_port: int = nn.DEFAULT_COMMAND_PORT,
        data_port: int = nn.DEFAULT_DATA_PORT,
        multicast_group: str | None = nn.DEFAULT_MULTICAST_GROUP,
        local_interface: str = "0.0.0.0",
        up_axis: str = "y",
        retry_s: float = 1.0,
        keepalive_s: float = 1.0,
        restart_gap_frames: int = 1000,
        rcvbuf_bytes: int | None = 65536,
    ) -> None:
        if up_axis not in nn.UP_AXES:
            raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
        if not 0.05 <= retry_s <= 10.0 or not 0.1 <= keepalive_s <= 10.0:
            raise ValueError(f"retry_s {retry_s} outside 0.05..10 or keepalive_s "
                             f"{keepalive_s} outside 0.1..10")
        if not 1 <= restart_gap_frames <= _FRAME_MOD // 2:
            raise ValueError(f"restart_gap_frames {restart_gap_frames} outside 1..2**30")
        self._bodies = frozenset(bodies)
        if not self._bodies:
            raise ValueError("bodies is empty")
        self._on_frame = on_frame
        self._clock = clock
        self._allowed_spec = None if allowed_sources is None else tuple(allowed_sources)
        if sender_pin is None:
            literals = None
            if self._allowed_spec is not None:
                literals = [ip for ip in map(normalise_ip, self._allowed_spec) if ip is not None]
                if len(literals) == len(self._allowed_spec):
                    self._allowed_spec = None
            sender_pin = SenderPin(self._bodies, literals, pin_first=False)
        else:
            self._allowed_spec = None
        self.pin = sender_pin
        if self.pin.on_event is None:
            self.pin.on_event = self._log_pin_event
        self.server_host = server_host
        self.command_port = int(command_port)
        self.data_port = int(data_port)
        self.multicast_group = multicast_group
        self.local_interface = local_interface
        self.up_axis = up_axis
        self.retry_s = float(retry_s)
        self.keepalive_s = float(keepalive_s)
        self._restart_gap = restart_gap_frames
        self._rcvbuf = rcvbuf_bytes
        self.counters = NatNetCounters()
        self.server_info: ServerInfo | None = None
        self.protocol_version: tuple[int, int, int, int] | None = None
        self.model_definitions: ModelDefinitions | None = None
        self.ids_by_name: dict[str, int] = {}  # configured bodies found in the definitions
        self._names_by_id: dict[int, str] = {}  # configured ids -> names
        self._known_ids: frozenset[int] = frozenset()  # every rigid body id defined
        self._models_valid = False
        self._models_changed_flag = False
        self._server_ip: str | None = normalise_ip(server_host)
        self._command = _Channel(self, "command")
        self._data: _Channel | None = None
        self._task: asyncio.Task | None = None
        self._next_connect = 0.0
        self._next_modeldef = 0.0
        self._next_keepalive = 0.0
        self._last_frame: int | None = None
        self.unknown_body_ids: set[int] = set()
        self._warned: set[str] = set()

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> dict:
        """Open the sockets and start the handshake. Returns the bound addresses
        ``{"command": (host, port), "data": (host, port) or None}``.

        Raises OSError if a socket cannot be bound or the group joined, socket.gaierror if
        the server or an allowed source does not resolve, RuntimeError if already started.
        """
        if self._command.transport is not None:
            raise RuntimeError("receiver already started")
        loop = asyncio.get_running_loop()
        if self._server_ip is None:
            self._server_ip = (await resolve_sources([self.server_host]))[0]
        if self._allowed_spec is not None:
            on_event = self.pin.on_event
            self.pin = SenderPin(self._bodies, await resolve_sources(self._allowed_spec),
                                 pin_first=False, on_event=on_event)
        await loop.create_datagram_endpoint(lambda: self._command,
                                            local_addr=(self.local_interface, 0))
        self._set_rcvbuf(self._command.transport)
        data_addr = None
        if self.multicast_group is not None:
            try:
                sock = self._multicast_socket()
                self._data = _Channel(self, "data")
                await loop.create_datagram_endpoint(lambda: self._data, sock=sock)
            except OSError:
                self.close()
                raise
            self._set_rcvbuf(self._data.transport)
            data_addr = tuple(self._data.transport.get_extra_info("sockname"))[:2]
        cmd_addr = tuple(self._command.transport.get_extra_info("sockname"))[:2]
        log.info("NatNet receiver: command %s:%d -> server %s:%d, data %s", *cmd_addr,
                 self._server_ip, self.command_port,
                 f"multicast {self.multicast_group}:{self.data_port}"
                 if self.multicast_group else "unicast (on the command socket)")
        self._task = loop.create_task(self._housekeeping(), name="natnet-handshake")
        return {"command": cmd_addr, "data": data_addr}

    def close(self) -> None:
        """Stop receiving (idempotent)."""
        if self._task is not None:
            self._task.cancel()
            self._task = None
        for ch in (self._command, self._data):
            if ch is not None and ch.transport is not None:
                if ch is self._command and self.server_info is not None:
                    self._send(nn.encode_command(nn.NAT_DISCONNECT))
                ch.transport.close()
                ch.transport = None

    async def __aenter__(self) -> "NatNetReceiver":
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._command.transport is not None

    @property
    def ready(self) -> bool:
        """Server info and model definitions are in; every configured body was defined."""
        return self._models_valid and len(self.ids_by_name) == len(self._bodies)

    @property
    def missing_bodies(self) -> tuple[str, ...]:
        """Configured bodies the model definitions do not (yet) name."""
        return tuple(sorted(self._bodies - self.ids_by_name.keys()))

    def request_model_definitions(self) -> None:
        """Ask the server for the model definitions now (also done by itself)."""
        self._send(nn.encode_request_modeldef())
        self.counters.model_requests += 1
        self._next_modeldef = self._clock() + self.retry_s

    # ------------------------------------------------------------------ housekeeping

    async def _housekeeping(self) -> None:
        while True:
            now = self._clock()
            if self.server_info is None or self.protocol_version is None:
                if now >= self._next_connect:
                    self._send(nn.encode_connect())
                    self.counters.connect_requests += 1
                    self._next_connect = now + self.retry_s
            elif not self.ready and now >= self._next_modeldef:
                self.request_model_definitions()
            if self.multicast_group is None and self.server_info is not None \
                    and now >= self._next_keepalive:
                self._send(nn.encode_keepalive())
                self.counters.keepalives += 1
                self._next_keepalive = now + self.keepalive_s
            self.pin.update(now)
            await asyncio.sleep(min(0.05, self.retry_s / 4))

    def _send(self, data: bytes) -> None:
        t = self._command.transport
        if t is not None and self._server_ip is not None:
            t.sendto(data, (self._server_ip, self.command_port))

    # ------------------------------------------------------------------ packets

    def _packet(self, data: bytes, addr, channel: str) -> None:
        t_s = float(self._clock())
        host, port = (str(addr[0]), int(addr[1])) if addr else ("", 0)
        if nn.message_id(data) == nn.NAT_FRAMEOFDATA:
            self._frame_packet(t_s, data, host, port)
            return
        c = self.counters
        if normalise_ip(host) != self._server_ip:
            c.foreign_commands += 1
            self._warn_once("foreign", "dropping a NatNet command packet from %s:%d (the "
                            "server is %s)", host, port, self._server_ip)
            return
        try:
            msg = nn.decode_packet(data, self.protocol_version or nn.DEFAULT_PROTOCOL_VERSION)
        except MalformedPacket as exc:
            c.malformed += 1
            self._warn_once("malformed-cmd", "dropping a malformed NatNet command packet from "
                            "%s:%d: %s", host, port, exc)
            return
        c.commands += 1
        if isinstance(msg, ServerInfo):
            self._server_info(msg)
        elif isinstance(msg, ModelDefinitions):
            self._model_definitions(msg)
        elif isinstance(msg, nn.Command) and msg.message_id == nn.NAT_UNRECOGNIZED_REQUEST:
            self._warn_once("unrecognized", "NatNet server did not recognise a request")

    def _server_info(self, info: ServerInfo) -> None:
        proto = tuple(info.protocol_version)
        if proto[0] not in (3, 4):
            self._warn_once("version", "NatNet server %s speaks protocol %s: not supported "
                            "(3.x, 4.x); nothing is decoded", info.application_name,
                            ".".join(map(str, proto)))
            return
        first = self.server_info is None
        if not first and tuple(self.protocol_version or ()) != proto:
            self._models_valid = False  # a new protocol: definitions again
        self.server_info = info
        self.protocol_version = proto  # type: ignore[assignment]
        if first:
            log.info("NatNet server %s %s, protocol %s", info.application_name,
                     ".".join(map(str, info.server_version)), ".".join(map(str, proto)))
            self.request_model_definitions()

    def _model_definitions(self, defs: ModelDefinitions) -> None:
        self.model_definitions = defs
        ids = defs.ids_by_name()
        self.ids_by_name = {n: i for n, i in ids.items() if n in self._bodies}
        self._names_by_id = {i: n for n, i in self.ids_by_name.items()}
        self._known_ids = frozenset(ids.values())
        self._models_valid = True
        missing = self.missing_bodies
        if missing:
            self._warn_once(f"missing {missing}", "NatNet model definitions have no rigid body "
                            "named %s (Motive has: %s); asking again every %g s",
                            ", ".join(missing), ", ".join(sorted(ids)) or "none", self.retry_s)
        else:
            log.info("NatNet rigid bodies: %s", ", ".join(
                f"{n}={i}" for n, i in sorted(self.ids_by_name.items())))

    def _frame_packet(self, t_s: float, data: bytes, host: str, port: int) -> None:
        c = self.counters
        c.received += 1
        verdict = self.pin.screen(t_s, host, port)
        if verdict is Verdict.DROP:
            c.rejected_source += 1
            return
        if self.protocol_version is None:
            c.not_ready += 1
            return
        try:
            frame = nn.decode_packet(data, self.protocol_version)
        except MalformedPacket as exc:
            c.malformed += 1
            self._warn_once("malformed", "dropping a malformed NatNet frame from %s:%d: %s",
                            host, port, exc)
            return
        c.decoded += 1
        assert isinstance(frame, NatNetFrame)
        rising = frame.tracked_models_changed and not self._models_changed_flag
        self._models_changed_flag = frame.tracked_models_changed
        if rising and self._models_valid:
            log.info("Motive's tracked models changed (frame %d): model definitions again",
                     frame.frame_number)
            self._models_valid = False
            self.request_model_definitions()
        if not self._models_valid:
            c.not_ready += 1
            return
        if verdict is Verdict.ASK:
            names = [self._names_by_id[b.id] for b in frame.rigid_bodies
                     if b.id in self._names_by_id]
            verdict = self.pin.offer(t_s, host, port, names)
            if verdict is Verdict.DROP:
                c.rejected_source += 1
                return
            if verdict is Verdict.HOLD:
                c.held += 1
                return
        if not self._accept_order(frame.frame_number):
            c.out_of_order += 1
            return
        bodies: dict[str, MocapPose] = {}
        unknown_id = False
        for rb in frame.rigid_bodies:
            name = self._names_by_id.get(rb.id)
            if name is None:
                c.unknown_bodies += 1
                if rb.id not in self._known_ids:
                    unknown_id = True
                if rb.id not in self.unknown_body_ids and len(self.unknown_body_ids) < _MAX_UNKNOWN:
                    self.unknown_body_ids.add(rb.id)
                    log.info("NatNet rigid body id %d is not one of the configured bodies", rb.id)
                continue
            if not rb.tracking_valid:
                c.untracked += 1
            pos, q = nn.stream_to_enu(self.up_axis, rb.position_m, rb.q_wxyz)
            bodies[name] = MocapPose(pos, q, rb.tracking_valid)
        if unknown_id and t_s >= self._next_modeldef:
            self.request_model_definitions()  # a body Motive has not described to us
        if not bodies:
            return
        info = self.server_info
        out = MocapFrame(frame.frame_number, bodies, frame.timestamp_s,
                         frame.latency_s(info.clock_frequency_hz if info else None))
        c.delivered += 1
        try:
            self._on_frame(t_s, out)
        except Exception:  # a consumer bug must not stop mocap reception
            c.callback_errors += 1
            log.exception("on_frame raised (frame %d)", frame.frame_number)

    # ------------------------------------------------------------------ helpers

    def _accept_order(self, number: int) -> bool:
        last = self._last_frame
        if last is None:
            self._last_frame = number
            return True
        ahead = (number - last) % _FRAME_MOD
        if ahead == 0:
            return False  # one packet per frame: a repeat is a duplicate
        if ahead < _FRAME_MOD // 2:
            self._last_frame = number
            return True
        behind = _FRAME_MOD - ahead
        if behind >= self._restart_gap:
            self.counters.restarts += 1
            log.warning("NatNet frame number went back %d frames (%d -> %d): Motive restart?",
                        behind, last, number)
            self._last_frame = number
            return True
        return False

    def _multicast_socket(self) -> socket.socket:
        group = self.multicast_group
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):  # several clients on one machine
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            # bound to the group: only its datagrams (Linux), not other traffic to the port
            sock.bind((group, self.data_port))
            iface = self.local_interface
            if iface in ("", "0.0.0.0"):
                iface = _route_interface(self._server_ip or "127.0.0.1", self.command_port)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                            struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton(iface)))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        return sock

    def _set_rcvbuf(self, transport) -> None:
        sock = transport.get_extra_info("socket") if transport is not None else None
        if self._rcvbuf is not None and sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self._rcvbuf)
            except OSError as exc:
                log.warning("could not set SO_RCVBUF=%d: %s", self._rcvbuf, exc)

    @staticmethod
    def _log_pin_event(ev: PinEvent) -> None:
        (log.warning if ev.kind in ("conflict", "dropped") else log.info)("%s", ev.text)

    def _warn_once(self, kind: str, msg: str, *args: object) -> None:
        if kind in self._warned:
            log.debug(msg, *args)
        else:
            self._warned.add(kind)
            log.warning(msg + " (further ones at debug level)", *args)


def _route_interface(server_ip: str, port: int) -> str:
    """Address of the local interface the OS routes ``server_ip`` through ("0.0.0.0" if none)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect((server_ip, port or 1))  # UDP connect: a route lookup, nothing is sent
        return str(probe.getsockname()[0])
    except OSError:
        return "0.0.0.0"
    finally:
        probe.close()
