"""OptiTrack NatNet 3.x/4.x packets for rigid bodies: encode and decode (pure).

Every packet (command port 1510 and data port 1511 alike) is little-endian:

    header   <HH      uint16 message id, uint16 payload size in bytes (4 bytes)
    payload  size bytes, by message id:
      NAT_CONNECT (0)          client -> server. OptiTrack's SDK sample client (NatNetClient.py,
                               `natnetsdk` 4.1.1) sends 271 bytes: char[256] name ("Ping"),
                               uint8[4] app version, uint8[4] NatNet version (zeros), then the
                               connection options (uint8 subscribed-data-only, uint8[4] requested
                               bitstream version), one pad byte and a NUL; NatNetLib 3.0 sends
                               the first 264 bytes ("NatNetLib", 3.0.0.0, 3.0.0.0). Only the
                               name is read.
      NAT_SERVERINFO (1)       char[256] application name, uint8[4] server version,
                               uint8[4] NatNet protocol version; optionally (Motive 3: the
                               "connection info") uint64 high-resolution clock frequency (ticks
                               per second), uint16 data port, uint8 multicast flag, uint8[4]
                               multicast group
      NAT_REQUEST_MODELDEF (4) client -> server, empty
      NAT_MODELDEF (5)         uint32 count, then per description: uint32 type, [4.1+: uint32
                               size of what follows], the description (type 1 = rigid body:
                               name NUL-terminated, int32 id, int32 parent id (-1 none),
                               float[3] offset, [4.2+: float[4] orientation (x, y, z, w),
                               as NaturalPoint's 2025 NatNetClient.py reads it; natnetsdk
                               4.1.1 predates it], [3.0+: int32
                               marker count n, n x float[3] marker offsets, n x int32 active
                               labels, [4.0+: n marker names]])
      NAT_FRAMEOFDATA (7)      int32 frame number; then sections, each "int32 count, [4.1+:
                               int32 size in bytes], items": marker sets, unlabeled markers,
                               RIGID BODIES, skeletons, [4.1+: assets], labeled markers, force
                               plates, devices; then the suffix: uint32 timecode, uint32
                               timecode sub-frame, double timestamp (s since Motive started),
                               uint64 camera mid-exposure stamp, uint64 data-received stamp,
                               uint64 transmit stamp (high-resolution clock ticks), [4.1+:
                               uint32 precision timestamp s, uint32 fraction], int16 flags
                               (bit 0 recording, bit 1 tracked models changed), int32
                               end-of-data tag (0), counted in the header's size
      NAT_KEEPALIVE (10), NAT_REQUEST (2), NAT_MESSAGESTRING (8): text. NAT_RESPONSE (3): text,
                               or a binary value of 4 bytes (Motive: FrameRate a float32,
                               AnalogSamplesPerMocapFrame an int32; `response_value`).
      NAT_ECHOREQUEST (12), NAT_ECHORESPONSE (13), NAT_DISCOVERY (14): binary (NatNetLib's clock
                               sync and server discovery), kept as raw payload.
    Rigid body (38 bytes): int32 id, float[3] position (m), float[4] orientation quaternion
    (x, y, z, w), float mean marker error (m), int16 flags (bit 0: tracking valid).

Sources: OptiTrack's SDK sample decoders (PacketClient.cpp, NatNetClient.py of `natnetsdk`
4.1.1) and packets recorded from a real Motive 2.1 / NatNet 3.0 (tests/data/natnet, decoded in
the suite against the recording's own SampleClient dump). The `natnet` package (0.3.0) reads our
bytes in the tests too; it reads neither 4.1's precision timestamp (so with 4.1 its suffix
flags are shifted) nor the end-of-data tag.

Strict where bytes would be misread, tolerant where a real peer differs harmlessly: a frame
without its end-of-data tag is read (a peer that omits it loses nothing), 1..3 or more than 4
bytes after the flags are not; a command whose header says size 0 but is followed by NULs
(natnetsdk's keep-alive and model-definition request: 5 bytes) is read; a frame, model
definitions or server info whose size disagrees with the datagram is not.

Frames. Motive streams in its own world: Y up by default, Z up when its streaming setting says
so. ``stream_to_enu`` maps either into the project's world (ENU-like, z up); see its doc for
the assumption about Motive's Z-up rotation. Positions are metres (Motive's default unit).

Decoding raises MalformedPacket (a MalformedDatagram, so the Vicon receiver's except clause
fits) and nothing else, whatever the bytes: truncated, a payload size that disagrees with the
datagram, an unknown message id, a count that cannot fit in the bytes left ("absurd"), a 4.1
section size that disagrees with its items, non-finite rigid-body values, bytes left over.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Sequence

from .vicon import MalformedDatagram

__all__ = [
    "NAT_CONNECT", "NAT_SERVERINFO", "NAT_REQUEST", "NAT_RESPONSE", "NAT_REQUEST_MODELDEF",
    "NAT_MODELDEF", "NAT_REQUEST_FRAMEOFDATA", "NAT_FRAMEOFDATA", "NAT_MESSAGESTRING",
    "NAT_DISCONNECT", "NAT_KEEPALIVE", "NAT_ECHOREQUEST", "NAT_ECHORESPONSE", "NAT_DISCOVERY",
    "NAT_UNRECOGNIZED_REQUEST",
    "DEFAULT_COMMAND_PORT", "DEFAULT_DATA_PORT", "DEFAULT_MULTICAST_GROUP",
    "DEFAULT_PROTOCOL_VERSION", "MAX_PAYLOAD_BYTES", "UP_AXES",
    "MalformedPacket", "Command", "ServerInfo", "RigidBody", "LabeledMarker", "NatNetFrame",
    "RigidBodyDescription", "ModelDefinitions",
    "encode_command", "encode_connect", "encode_request_modeldef", "encode_keepalive",
    "encode_server_info", "encode_model_definitions", "encode_frame",
    "encode_response", "encode_echo_response", "decode_packet", "message_id", "response_value",
    "stream_to_enu", "enu_to_stream",
]

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_ECHOREQUEST = 12
NAT_ECHORESPONSE = 13
NAT_DISCOVERY = 14
NAT_UNRECOGNIZED_REQUEST = 100
_COMMAND_IDS = frozenset((NAT_CONNECT, NAT_REQUEST, NAT_RESPONSE, NAT_REQUEST_MODELDEF,
                          NAT_REQUEST_FRAMEOFDATA, NAT_MESSAGESTRING, NAT_DISCONNECT,
                          NAT_KEEPALIVE, NAT_ECHOREQUEST, NAT_ECHORESPONSE, NAT_DISCOVERY,
                          NAT_UNRECOGNIZED_REQUEST))

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
DEFAULT_PROTOCOL_VERSION = (4, 1, 0, 0)  # Motive 3.1 and later
MAX_PAYLOAD_BYTES = 0xFFFF  # the header's size field is a uint16
UP_AXES = ("y", "z")

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_I16 = struct.Struct("<h")
_F32 = struct.Struct("<f")
_VEC3 = struct.Struct("<3f")
_RIGID_BODY = struct.Struct("<i3f4ffh")  # 38 bytes
_LABELED_MARKER = struct.Struct("<i3ffhf")  # 26 bytes (3.0+)
_SUFFIX_HEAD = struct.Struct("<IId")  # timecode, sub-frame, timestamp
_STAMPS = struct.Struct("<QQQ")
_PRECISION = struct.Struct("<II")
_END_OF_DATA = struct.Struct("<i")  # the frame's end-of-data tag, 0
_SERVER_INFO = struct.Struct("<256s4B4B")
_CONNECTION_INFO = struct.Struct("<QHB4B")
_NAME_BYTES = 256
_INT32_MAX = 0x7FFFFFFF
_UINT32_MAX = 0xFFFFFFFF

assert _RIGID_BODY.size == 38 and _LABELED_MARKER.size == 26


class MalformedPacket(MalformedDatagram):
    """The bytes are not a valid NatNet packet (the message says why)."""


Version = tuple[int, int, int, int]


# ---------------------------------------------------------------------------------- messages

@dataclass(frozen=True, slots=True)
class Command:
    """A command-port message (connect, keep-alive, request, response...).

    text: the payload up to its first NUL, decoded as UTF-8 (undecodable bytes replaced).
    payload: the payload's bytes as sent (a binary response's value, a connect's options).
    """

    message_id: int
    text: str = ""
    payload: bytes = field(default=b"", repr=False)


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """NAT_SERVERINFO: who the server is and which protocol it speaks.

    clock_frequency_hz: ticks per second of the high-resolution stamps in the frame suffix
        (None when the server sent no connection info). data_port, multicast,
        multicast_group: the server's streaming settings (None likewise).
    """

    application_name: str = "Motive"
    server_version: Version = (3, 1, 0, 0)
    protocol_version: Version = DEFAULT_PROTOCOL_VERSION
    clock_frequency_hz: int | None = None
    data_port: int | None = None
    multicast: bool | None = None
    multicast_group: str | None = None


@dataclass(frozen=True, slots=True)
class RigidBody:
    """One rigid body in one frame, in the stream's world (Y or Z up), metres.

    q_wxyz: body-to-world orientation (w, x, y, z); NatNet sends it as (x, y, z, w).
    tracking_valid: False when Motive did not track the body this frame (the pose is then
        Motive's last one, or zeros: not to be used).
    marker_error_m: mean marker residual.
    """

    id: int
    position_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    tracking_valid: bool = True
    marker_error_m: float = 0.0


@dataclass(frozen=True, slots=True)
class LabeledMarker:
    """A labeled marker (decoded for completeness; the receiver does not use them)."""

    id: int
    position_m: tuple[float, float, float]
    size_m: float = 0.014
    params: int = 0
    residual_m: float = 0.0


@dataclass(frozen=True, slots=True)
class NatNetFrame:
    """NAT_FRAMEOFDATA, the parts this project uses, plus the marker data a frame may carry.

    frame_number: Motive's frame counter (int32 on the wire; 0..2**31-1 here).
    timestamp_s: seconds since Motive started. stamp_*: high-resolution clock ticks (see
        ServerInfo.clock_frequency_hz); 0 when the server sends none.
    tracked_models_changed: Motive's assets changed; request the model definitions again.
    skeletons: (skeleton id, rigid bodies) pairs. The encoder writes what is given; the
        decoder fills marker_sets, unlabeled_markers, labeled_markers and skeletons, and
        counts assets, force plates and devices in ``other_items`` (they are parsed, then
        dropped).
    """

    frame_number: int
    rigid_bodies: tuple[RigidBody, ...] = ()
    timecode: int = 0
    timecode_sub: int = 0
    timestamp_s: float = 0.0
    stamp_camera_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_timestamp_s: int = 0
    precision_timestamp_frac: int = 0
    recording: bool = False
    tracked_models_changed: bool = False
    marker_sets: tuple[tuple[str, tuple[tuple[float, float, float], ...]], ...] = ()
    unlabeled_markers: tuple[tuple[float, float, float], ...] = ()
    labeled_markers: tuple[LabeledMarker, ...] = ()
    skeletons: tuple[tuple[int, tuple[RigidBody, ...]], ...] = ()
    other_items: int = 0

    def latency_s(self, clock_frequency_hz: int | None) -> float | None:
        """Motive's own latency, camera mid-exposure to transmit, s (None without stamps)."""
        if not clock_frequency_hz or not self.stamp_transmit or not self.stamp_camera_mid_exposure:
            return None
        return (self.stamp_transmit - self.stamp_camera_mid_exposure) / clock_frequency_hz


@dataclass(frozen=True, slots=True)
class RigidBodyDescription:
    """A rigid body's model definition: its streaming name and id.

    markers: (offset_m, active_label, name) of its markers (names from 4.0 on).
    """

    name: str
    id: int
    parent_id: int = -1
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    markers: tuple[tuple[tuple[float, float, float], int, str], ...] = ()


@dataclass(frozen=True, slots=True)
class ModelDefinitions:
    """NAT_MODELDEF: rigid body descriptions (and marker sets); other kinds are counted."""

    rigid_bodies: tuple[RigidBodyDescription, ...] = ()
    marker_sets: tuple[tuple[str, tuple[str, ...]], ...] = ()
    other_descriptions: int = 0

    def ids_by_name(self) -> dict[str, int]:
        """Streaming name -> rigid body id (skeleton bones are not included)."""
        return {d.name: d.id for d in self.rigid_bodies}


Packet = Command | ServerInfo | ModelDefinitions | NatNetFrame


# ---------------------------------------------------------------------------------- versions

def _version(v: Sequence[int]) -> Version:
    try:
        t = tuple(int(c) for c in v)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"protocol version must be numbers, got {v!r}") from exc
    t = (t + (0, 0, 0, 0))[:4]
    if not all(0 <= c <= 255 for c in t):
        raise ValueError(f"protocol version components must be 0..255, got {v!r}")
    if t[0] not in (3, 4):
        raise ValueError(f"NatNet protocol {'.'.join(map(str, t))} not supported (3.x, 4.x)")
    return t  # type: ignore[return-value]


def _ge(v: Version, major: int, minor: int) -> bool:
    return (v[0], v[1]) >= (major, minor)


# ---------------------------------------------------------------------------------- encoding

def _packet(message: int, payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    return _HEADER.pack(message, len(payload)) + payload


def _cstr(text: str, what: str) -> bytes:
    if not isinstance(text, str):
        raise ValueError(f"{what} must be a str, got {text!r}")
    raw = text.encode("utf-8")
    if b"\0" in raw:
        raise ValueError(f"{what} {text!r} contains NUL")
    return raw + b"\0"


def _int32(value: int, what: str, low: int = -_INT32_MAX - 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= _INT32_MAX:
        raise ValueError(f"{what} must be an int in {low}..{_INT32_MAX}, got {value!r}")
    return value


def _finite(values: Sequence[float], n: int, what: str) -> tuple[float, ...]:
    try:
        t = tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be {n} numbers") from exc
    if len(t) != n or not all(math.isfinite(v) for v in t):
        raise ValueError(f"{what} must be {n} finite numbers, got {values!r}")
    if any(abs(v) > 3.4e38 for v in t):
        raise ValueError(f"{what} overflows float32: {values!r}")
    return t


def encode_command(message: int, text: str = "") -> bytes:
    """A command-port message with a NUL-terminated text payload."""
    if message not in _COMMAND_IDS:
        raise ValueError(f"message id {message} is not a command")
    return _packet(message, _cstr(text, "command text"))


_CONNECT_PAYLOAD_BYTES = 270  # the SDK sample's buffer; a NUL follows


def encode_connect(requested_version: Sequence[int] | None = None) -> bytes:
    """NAT_CONNECT as OptiTrack's SDK sample client sends it (natnetsdk 4.1.1, 275 bytes):
    sSender "Ping" with zero versions, the connection options (all data, the requested
    bitstream version), a pad byte and the NUL.

    requested_version: None = 0.0.0.0, no bitstream change (the SDK's sConnectionOptions
    default; the stream stays at the version the server info announces, which the receiver
    decodes in); the Python sample itself asks for 4.1.0.0.
    """
    v = (0, 0, 0, 0) if requested_version is None else _version(requested_version)
    payload = bytearray(_CONNECT_PAYLOAD_BYTES)
    payload[0:4] = b"Ping"
    payload[265:269] = bytes(v)  # sConnectionOptions.BitstreamVersion (after the uint8 at 264)
    return _packet(NAT_CONNECT, bytes(payload) + b"\0")


def encode_request_modeldef() -> bytes:
    """NAT_REQUEST_MODELDEF as NatNetLib sends it: a header of size 0 (4 bytes)."""
    return _packet(NAT_REQUEST_MODELDEF, b"")


def encode_keepalive() -> bytes:
    """NAT_KEEPALIVE: a header of size 0 (natnetsdk adds a NUL outside the size)."""
    return _packet(NAT_KEEPALIVE, b"")


def encode_response(value: str | float | int, kind: str = "text") -> bytes:
    """NAT_RESPONSE as Motive sends it: ``kind`` "text" (NUL-terminated), "float32" or "int32"
    (4 bytes, no NUL)."""
    if kind == "text":
        return encode_command(NAT_RESPONSE, str(value))
    if kind == "float32":
        return _packet(NAT_RESPONSE, _F32.pack(_finite((value,), 1, "response value")[0]))
    if kind == "int32":
        return _packet(NAT_RESPONSE, _I32.pack(_int32(value, "response value")))
    raise ValueError(f"response kind must be text, float32 or int32, got {kind!r}")


def encode_echo_response(request: Command, server_ticks: int) -> bytes:
    """NAT_ECHORESPONSE to a NAT_ECHOREQUEST: its 8-byte client stamp, then the server's
    uint64 clock (as the recorded Motive 2.1 answers NatNetLib's clock sync)."""
    if request.message_id != NAT_ECHOREQUEST or len(request.payload) < 8:
        raise ValueError("not a NAT_ECHOREQUEST with an 8-byte stamp")
    if not isinstance(server_ticks, int) or not 0 <= server_ticks < 1 << 64:
        raise ValueError(f"server_ticks must be a uint64, got {server_ticks!r}")
    return _packet(NAT_ECHORESPONSE, request.payload[:8] + _STAMPS.pack(server_ticks, 0, 0)[:8])


# Motive's binary answers to NAT_REQUEST, by request (the recorded Motive 2.1 session; the
# SDK sample reads any 4-byte response as an int32)
_BINARY_RESPONSES = {"framerate": _F32, "analogsamplespermocapframe": _I32}


def response_value(request: str, response: Command) -> str | float | int:
    """The value of ``response`` (a NAT_RESPONSE) to the NAT_REQUEST text ``request``:
    FrameRate a float, AnalogSamplesPerMocapFrame an int, anything else text.
    Raises MalformedPacket if a binary answer is not 4 bytes."""
    if response.message_id != NAT_RESPONSE:
        raise MalformedPacket(f"message {response.message_id} is not a NAT_RESPONSE")
    s = _BINARY_RESPONSES.get(request.split(",", 1)[0].strip().lower())
    if s is None:
        return response.text
    if len(response.payload) != s.size:
        raise MalformedPacket(f"{request} answered with {len(response.payload)} bytes, "
                              f"expected a binary value of {s.size}")
    return s.unpack(response.payload)[0]


def encode_server_info(info: ServerInfo) -> bytes:
    """NAT_SERVERINFO; the connection info is written when clock_frequency_hz is set."""
    name = info.application_name.encode("utf-8")
    if len(name) >= _NAME_BYTES or b"\0" in name:
        raise ValueError(f"application name {info.application_name!r} must be < 256 bytes, no NUL")
    sv = tuple(info.server_version)
    if len(sv) != 4 or not all(isinstance(c, int) and 0 <= c <= 255 for c in sv):
        raise ValueError(f"server_version must be 4 bytes, got {info.server_version!r}")
    payload = _SERVER_INFO.pack(name, *sv, *_version(info.protocol_version))
    if info.clock_frequency_hz is not None:
        group = (0, 0, 0, 0)
        if info.multicast_group:
            group = tuple(int(p) for p in info.multicast_group.split("."))
            if len(group) != 4 or not all(0 <= p <= 255 for p in group):
                raise ValueError(f"multicast group {info.multicast_group!r} is not IPv4")
        payload += _CONNECTION_INFO.pack(int(info.clock_frequency_hz), int(info.data_port or 0),
                                         1 if info.multicast else 0, *group)
    return _packet(NAT_SERVERINFO, payload)


def _rb_description(d: RigidBodyDescription, v: Version) -> bytes:
    parts = [_cstr(d.name, "rigid body name"), struct.pack(
        "<ii3f", _int32(d.id, "rigid body id"), _int32(d.parent_id, "parent id"),
        *_finite(d.offset_m, 3, "offset_m"))]
    if _ge(v, 4, 2):
        w, x, y, z = _finite(d.q_wxyz, 4, "q_wxyz")
        parts.append(struct.pack("<4f", x, y, z, w))
    if _ge(v, 3, 0):
        parts.append(_I32.pack(len(d.markers)))
        parts.extend(_VEC3.pack(*_finite(m[0], 3, "marker offset")) for m in d.markers)
        parts.extend(_I32.pack(_int32(m[1], "active label")) for m in d.markers)
        if _ge(v, 4, 0):
            parts.extend(_cstr(m[2], "marker name") for m in d.markers)
    return b"".join(parts)


def encode_model_definitions(defs: ModelDefinitions,
                             protocol_version: Sequence[int] = DEFAULT_PROTOCOL_VERSION) -> bytes:
    """NAT_MODELDEF with defs' marker sets (type 0) and rigid bodies (type 1)."""
    v = _version(protocol_version)
    items = []
    for name, marker_names in defs.marker_sets:
        body = _cstr(name, "marker set name") + _I32.pack(len(marker_names)) + b"".join(
            _cstr(m, "marker name") for m in marker_names)
        items.append((0, body))
    for d in defs.rigid_bodies:
        items.append((1, _rb_description(d, v)))
    parts = [_I32.pack(len(items))]
    for kind, body in items:
        parts.append(_I32.pack(kind))
        if _ge(v, 4, 1):
            parts.append(_I32.pack(len(body)))
        parts.append(body)
    return _packet(NAT_MODELDEF, b"".join(parts))


def _rb_bytes(rb: RigidBody) -> bytes:
    w, x, y, z = _finite(rb.q_wxyz, 4, f"q_wxyz of rigid body {rb.id}")
    return _RIGID_BODY.pack(_int32(rb.id, "rigid body id"),
                            *_finite(rb.position_m, 3, f"position_m of rigid body {rb.id}"),
                            x, y, z, w,
                            _finite((rb.marker_error_m,), 1, "marker_error_m")[0],
                            1 if rb.tracking_valid else 0)


def encode_frame(frame: NatNetFrame,
                 protocol_version: Sequence[int] = DEFAULT_PROTOCOL_VERSION) -> bytes:
    """NAT_FRAMEOFDATA of ``frame`` in protocol ``protocol_version`` (3.0 .. 4.x).

    Raises ValueError for anything ``decode_packet`` would reject (non-finite values, ids
    outside int32, duplicate rigid body ids, a frame too large for one packet), so a plant
    cannot emit frames the ground station drops.
    """
    v = _version(protocol_version)
    sized = _ge(v, 4, 1)
    _int32(frame.frame_number, "frame_number", 0)
    ids = [rb.id for rb in frame.rigid_bodies]
    if len(set(ids)) != len(ids):
        raise ValueError(f"rigid body ids must be unique, got {ids}")

    def section(count: int, body: bytes) -> bytes:
        return _I32.pack(count) + (_I32.pack(len(body)) if sized else b"") + body

    ms = b"".join(_cstr(name, "marker set name") + _I32.pack(len(pts)) + b"".join(
        _VEC3.pack(*_finite(p, 3, "marker")) for p in pts) for name, pts in frame.marker_sets)
    um = b"".join(_VEC3.pack(*_finite(p, 3, "marker")) for p in frame.unlabeled_markers)
    rbs = b"".join(_rb_bytes(rb) for rb in frame.rigid_bodies)
    sk = b"".join(_I32.pack(_int32(sid, "skeleton id")) + _I32.pack(len(bones)) +
                  b"".join(_rb_bytes(b) for b in bones) for sid, bones in frame.skeletons)
    lm = b"".join(_LABELED_MARKER.pack(
        _int32(m.id, "marker id"), *_finite(m.position_m, 3, "marker"),
        _finite((m.size_m,), 1, "marker size")[0], int(m.params) & 0x7FFF,
        _finite((m.residual_m,), 1, "residual")[0]) for m in frame.labeled_markers)
    parts = [_I32.pack(frame.frame_number),
             section(len(frame.marker_sets), ms),
             section(len(frame.unlabeled_markers), um),
             section(len(frame.rigid_bodies), rbs),
             section(len(frame.skeletons), sk)]
    if sized:
        parts.append(section(0, b""))  # assets
    parts += [section(len(frame.labeled_markers), lm),
              section(0, b""),  # force plates
              section(0, b"")]  # devices
    for what, value in (("timecode", frame.timecode), ("timecode_sub", frame.timecode_sub),
                        ("precision_timestamp_s", frame.precision_timestamp_s),
                        ("precision_timestamp_frac", frame.precision_timestamp_frac)):
        if not isinstance(value, int) or not 0 <= value <= _UINT32_MAX:
            raise ValueError(f"{what} must be a uint32, got {value!r}")
    if not math.isfinite(frame.timestamp_s):
        raise ValueError(f"timestamp_s must be finite, got {frame.timestamp_s!r}")
    parts.append(_SUFFIX_HEAD.pack(frame.timecode, frame.timecode_sub, frame.timestamp_s))
    stamps = (frame.stamp_camera_mid_exposure, frame.stamp_data_received, frame.stamp_transmit)
    if not all(isinstance(s, int) and 0 <= s < 1 << 63 for s in stamps):
        raise ValueError(f"stamps must be ints in 0..2**63-1, got {stamps}")
    parts.append(_STAMPS.pack(*stamps))
    if sized:
        parts.append(_PRECISION.pack(frame.precision_timestamp_s, frame.precision_timestamp_frac))
    parts.append(_I16.pack((1 if frame.recording else 0) | (2 if frame.tracked_models_changed
                                                             else 0)))
    parts.append(_END_OF_DATA.pack(0))  # as Motive writes it
    return _packet(NAT_FRAMEOFDATA, b"".join(parts))


# ---------------------------------------------------------------------------------- decoding

class _Reader:
    """Bounds-checked little-endian reads; every failure is a MalformedPacket."""

    __slots__ = ("buf", "off", "end")

    def __init__(self, buf: bytes, off: int, end: int) -> None:
        self.buf, self.off, self.end = buf, off, end

    def left(self) -> int:
        return self.end - self.off

    def take(self, s: struct.Struct, what: str) -> tuple:
        if self.off + s.size > self.end:
            raise MalformedPacket(f"truncated: {what} needs {s.size} bytes, "
                                  f"{self.end - self.off} left")
        values = s.unpack_from(self.buf, self.off)
        self.off += s.size
        return values

    def i32(self, what: str) -> int:
        return self.take(_I32, what)[0]

    def count(self, what: str, min_item_bytes: int) -> int:
        n = self.i32(f"{what} count")
        if n < 0 or n * min_item_bytes > self.left():
            raise MalformedPacket(f"absurd {what} count {n} ({self.left()} bytes left)")
        return n

    def cstr(self, what: str) -> str:
        i = self.buf.find(b"\0", self.off, self.end)
        if i < 0:
            raise MalformedPacket(f"truncated: {what} has no terminating NUL")
        raw = self.buf[self.off:i]
        self.off = i + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedPacket(f"{what} is not UTF-8: {raw[:40]!r}") from exc

    def skip(self, n: int, what: str) -> None:
        if n < 0 or self.off + n > self.end:
            raise MalformedPacket(f"truncated: {what} needs {n} bytes, {self.left()} left")
        self.off += n


def message_id(data: bytes | bytearray | memoryview) -> int | None:
    """The message id of a packet, None if shorter than the header (no validation)."""
    return _HEADER.unpack_from(data, 0)[0] if len(data) >= _HEADER.size else None


def decode_packet(data: bytes | bytearray | memoryview,
                  protocol_version: Sequence[int] = DEFAULT_PROTOCOL_VERSION) -> Packet:
    """Decode one NatNet packet; frames and model definitions in ``protocol_version``
    (the one the server's NAT_SERVERINFO announced).

    Returns a ServerInfo, ModelDefinitions, NatNetFrame or Command. Raises MalformedPacket
    (and nothing else) for bytes that are not a valid packet; see the module doc.
    """
    try:
        buf = bytes(data)
    except TypeError as exc:
        raise MalformedPacket(f"not bytes: {type(data).__name__}") from exc
    try:
        v = _version(protocol_version)
    except ValueError as exc:
        raise MalformedPacket(str(exc)) from exc
    n = len(buf)
    if n < _HEADER.size:
        raise MalformedPacket(f"truncated header: {n} bytes < {_HEADER.size}")
    msg, size = _HEADER.unpack_from(buf, 0)
    if size != n - _HEADER.size:
        # a command followed by NULs its size does not count (natnetsdk: size 0, then one NUL)
        # loses nothing; anything else would be misread
        if not (msg in _COMMAND_IDS and size < n - _HEADER.size
                and not buf[_HEADER.size + size:].strip(b"\0")):
            raise MalformedPacket(f"payload size {size} in the header, {n - _HEADER.size} sent")
        n = _HEADER.size + size
    r = _Reader(buf, _HEADER.size, n)
    try:
        if msg == NAT_FRAMEOFDATA:
            out: Packet = _decode_frame(r, v)
        elif msg == NAT_MODELDEF:
            out = _decode_modeldef(r, v)
        elif msg == NAT_SERVERINFO:
            return _decode_server_info(r)
        elif msg in _COMMAND_IDS:
            payload = buf[_HEADER.size:n]
            text = payload.split(b"\0", 1)[0].decode("utf-8", "replace")
            if msg in (NAT_ECHOREQUEST, NAT_ECHORESPONSE):
                text = ""  # binary clock stamps
            return Command(msg, text, payload)
        else:
            raise MalformedPacket(f"unknown message id {msg}")
    except struct.error as exc:  # not expected (reads are bounds-checked); never crash
        raise MalformedPacket(f"bad packet: {exc}") from exc
    if r.left():
        raise MalformedPacket(f"{r.left()} unexpected bytes after the message")
    return out


def _decode_server_info(r: _Reader) -> ServerInfo:
    raw, *vals = r.take(_SERVER_INFO, "server info")
    try:
        name = raw.split(b"\0", 1)[0].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MalformedPacket(f"application name is not UTF-8: {raw[:40]!r}") from exc
    # An unsupported protocol version is decoded all the same: the receiver says so.
    server_version, proto = tuple(vals[:4]), tuple(vals[4:])
    if r.left() >= _CONNECTION_INFO.size:
        freq, port, mc, *group = r.take(_CONNECTION_INFO, "connection info")
        r.off = r.end  # later servers may add more
        return ServerInfo(name, server_version, proto, freq or None, port, bool(mc),
                          ".".join(map(str, group)))
    r.off = r.end
    return ServerInfo(name, server_version, proto)  # type: ignore[arg-type]


def _section(r: _Reader, v: Version, what: str, min_item: int):
    """(count, end offset or None) of a frame section; 4.1+ checks the size field."""
    n = r.count(what, min_item)
    if not _ge(v, 4, 1):
        return n, None
    size = r.i32(f"{what} size")
    if size < n * min_item or size > r.left():
        raise MalformedPacket(f"{what} size {size} does not fit {n} items "
                              f"({r.left()} bytes left)")
    return n, r.off + size


def _end_section(r: _Reader, end: int | None, what: str) -> None:
    if end is not None and r.off != end:
        raise MalformedPacket(f"{what} size field disagrees with its items by {r.off - end}")


def _rigid_body(r: _Reader, what: str) -> RigidBody:
    return _rigid_body_of(r.take(_RIGID_BODY, what))


def _rigid_body_of(values: tuple) -> RigidBody:
    rid, px, py, pz, qx, qy, qz, qw, err, flags = values
    # float32 values summed in double cannot overflow: the sum is finite iff every one is
    if not math.isfinite(px + py + pz + qx + qy + qz + qw + err):
        raise MalformedPacket(f"rigid body {rid} has a non-finite value: {values[1:9]}")
    return RigidBody(rid, (px, py, pz), (qw, qx, qy, qz), bool(flags & 1), err)


def _decode_frame(r: _Reader, v: Version) -> NatNetFrame:
    frame_number = r.i32("frame number")
    n, end = _section(r, v, "marker set", 5)
    marker_sets = []
    for _ in range(n):
        name = r.cstr("marker set name")
        k = r.count("marker", 12)
        marker_sets.append((name, tuple(r.take(_VEC3, "marker") for _ in range(k))))
    _end_section(r, end, "marker sets")
    n, end = _section(r, v, "unlabeled marker", 12)
    unlabeled = tuple(r.take(_VEC3, "marker") for _ in range(n))
    _end_section(r, end, "unlabeled markers")
    n, end = _section(r, v, "rigid body", _RIGID_BODY.size)
    stop = r.off + n * _RIGID_BODY.size  # fits: _section checked n against the bytes left
    bodies = tuple(map(_rigid_body_of, _RIGID_BODY.iter_unpack(r.buf[r.off:stop])))
    r.off = stop
    _end_section(r, end, "rigid bodies")
    ids = [b.id for b in bodies]
    if len(set(ids)) != len(ids):
        raise MalformedPacket(f"rigid body ids repeat: {ids}")
    n, end = _section(r, v, "skeleton", 8)
    skeletons = []
    for _ in range(n):
        sid = r.i32("skeleton id")
        k = r.count("skeleton bone", _RIGID_BODY.size)
        skeletons.append((sid, tuple(_rigid_body(r, "bone") for _ in range(k))))
    _end_section(r, end, "skeletons")
    other = 0
    if _ge(v, 4, 1):
        n, end = _section(r, v, "asset", 12)
        for _ in range(n):
            r.i32("asset id")
            r.skip(_RIGID_BODY.size * r.count("asset rigid body", _RIGID_BODY.size), "asset")
            r.skip(_LABELED_MARKER.size * r.count("asset marker", _LABELED_MARKER.size), "asset")
        other += n
        _end_section(r, end, "assets")
    n, end = _section(r, v, "labeled marker", _LABELED_MARKER.size)
    labeled = []
    for _ in range(n):
        mid, x, y, z, size, params, residual = r.take(_LABELED_MARKER, "labeled marker")
        labeled.append(LabeledMarker(mid, (x, y, z), size, params, residual))
    _end_section(r, end, "labeled markers")
    for what in ("force plate", "device"):
        n, end = _section(r, v, what, 8)
        for _ in range(n):
            r.i32(f"{what} id")
            for _ in range(r.count(f"{what} channel", 4)):
                r.skip(4 * r.count(f"{what} sample", 4), what)
        other += n
        _end_section(r, end, what + "s")
    timecode, timecode_sub, timestamp = r.take(_SUFFIX_HEAD, "frame suffix")
    stamps = r.take(_STAMPS, "frame suffix stamps")
    precision = r.take(_PRECISION, "precision timestamp") if _ge(v, 4, 1) else (0, 0)
    (flags,) = r.take(_I16, "frame flags")
    if r.left():  # the end-of-data tag (tolerated when missing: nothing is lost without it)
        r.take(_END_OF_DATA, "end-of-data tag")
    return NatNetFrame(
        frame_number, bodies, timecode, timecode_sub, timestamp, *stamps, *precision,
        bool(flags & 1), bool(flags & 2), tuple(marker_sets), unlabeled, tuple(labeled),
        tuple(skeletons), other)


def _decode_rb_description(r: _Reader, v: Version) -> RigidBodyDescription:
    name = r.cstr("rigid body name")
    rid, parent, ox, oy, oz = r.take(struct.Struct("<ii3f"), "rigid body description")
    q = (1.0, 0.0, 0.0, 0.0)
    if _ge(v, 4, 2):
        qx, qy, qz, qw = r.take(struct.Struct("<4f"), "rigid body orientation")
        q = (qw, qx, qy, qz)
    markers: tuple = ()
    if _ge(v, 3, 0):
        k = r.count("rigid body marker", 16)
        offsets = [r.take(_VEC3, "marker offset") for _ in range(k)]
        labels = [r.i32("active label") for _ in range(k)]
        names = [r.cstr("marker name") for _ in range(k)] if _ge(v, 4, 0) else [""] * k
        markers = tuple(zip(offsets, labels, names))
    return RigidBodyDescription(name, rid, parent, (ox, oy, oz), q, markers)


def _skip_description(r: _Reader, kind: int, v: Version) -> None:
    """Parse (and drop) a description this project does not use, so what follows can be read."""
    if kind == 2:  # skeleton
        r.cstr("skeleton name")
        r.i32("skeleton id")
        for _ in range(r.count("skeleton bone", 20)):
            _decode_rb_description(r, v)
    elif kind == 3:  # force plate
        r.i32("force plate id")
        r.cstr("force plate serial")
        r.skip(4 * (2 + 3 + 144 + 12) + 8, "force plate")
        for _ in range(r.count("force plate channel", 1)):
            r.cstr("channel name")
    elif kind == 4:  # device
        r.i32("device id")
        r.cstr("device name")
        r.cstr("device serial")
        r.skip(8, "device")
        for _ in range(r.count("device channel", 1)):
            r.cstr("channel name")
    elif kind == 5:  # camera
        r.cstr("camera name")
        r.skip(28, "camera")
    elif kind == 6:  # asset
        r.cstr("asset name")
        r.skip(8, "asset")
        for _ in range(r.count("asset rigid body", 20)):
            _decode_rb_description(r, v)
        for _ in range(r.count("asset marker", 23)):
            r.cstr("asset marker name")
            r.skip(22, "asset marker")
    else:
        raise MalformedPacket(f"unknown model description type {kind}")


def _decode_modeldef(r: _Reader, v: Version) -> ModelDefinitions:
    sized = _ge(v, 4, 1)
    n = r.count("model description", 8 if sized else 4)
    rbs: list[RigidBodyDescription] = []
    sets = []
    other = 0
    for _ in range(n):
        kind = r.i32("description type")
        end = None
        if sized:
            size = r.i32("description size")
            if not 0 <= size <= r.left():
                raise MalformedPacket(f"description size {size} ({r.left()} bytes left)")
            end = r.off + size
        if kind == 0:
            name = r.cstr("marker set name")
            sets.append((name, tuple(r.cstr("marker name")
                                     for _ in range(r.count("marker name", 1)))))
        elif kind == 1:
            rbs.append(_decode_rb_description(r, v))
        elif end is not None:  # 4.1+: a newer kind is skipped by its size
            other += 1
            r.off = end
        else:
            other += 1
            _skip_description(r, kind, v)
        _end_section(r, end, "model description")
    return ModelDefinitions(tuple(rbs), tuple(sets), other)


# ---------------------------------------------------------------------------------- frames

_H = math.sqrt(0.5)


def stream_to_enu(up_axis: str, position_m: Sequence[float], q_wxyz: Sequence[float]
                  ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A pose as Motive streams it (``up_axis`` "y" or "z") -> the project's world (z up).

    Z up: unchanged. Y up: Motive's world is right-handed with y up, and its Z-up streaming
    setting is the rotation of +90 deg about x, (x, y, z) -> (x, -z, y); that rotation R is
    applied to the position and to both frames of the orientation, q' = qR q qR^-1 (the body
    axes Motive defined when the rigid body was created are the world's axes at that moment,
    so a body created level and facing +x has q = 1 in either setting).
    ASSUMPTION: Motive's Z-up stream is the Y-up stream rotated so (this is the usual reading
    of its "Up Axis" setting; check once on the real system: move a body along +x and up, and
    compare the two settings). The body frame is FLU when the rigid body was created with the
    vehicle's nose along Motive's +x.
    """
    x, y, z = position_m
    w, qx, qy, qz = q_wxyz
    if up_axis == "z":
        return (x, y, z), (w, qx, qy, qz)
    if up_axis != "y":
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    # Conjugating by a rotation about x rotates the vector part: (qx, qy, qz) -> R (qx, qy, qz).
    return (x, -z, y), (w, qx, -qz, qy)


def enu_to_stream(up_axis: str, position_m: Sequence[float], q_wxyz: Sequence[float]
                  ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """The inverse of ``stream_to_enu``: a world (z up) pose as Motive would stream it."""
    if up_axis == "z":
        return stream_to_enu("z", position_m, q_wxyz)
    if up_axis != "y":
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    x, y, z = (float(c) for c in position_m)
    w, qx, qy, qz = (float(c) for c in q_wxyz)
    return (x, z, -y), (w, qx, qz, -qy)
