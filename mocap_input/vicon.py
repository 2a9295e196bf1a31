"""Vicon Tracker "UDP Object Stream" datagrams: encode and decode (pure).

Wire format (little-endian), FACTS.md section 4:

    header   <IB      uint32 frame number, uint8 number of items in this datagram (5 bytes)
    item     <BH24s6d uint8 item id (0 = object), uint16 item data size (72),
                      char[24] object name (NUL padded),
                      3 doubles translation x, y, z in MILLIMETRES (world),
                      3 doubles rotation in RADIANS, Euler "XYZ" (see below)     (75 bytes)

A reader advances by ``3 + data size`` per item. Datagrams are at most 1024 bytes, so at most
13 objects fit (5 + 13 * 75 = 980). Objects are keyed by *name*: their order within a datagram
changes when the tracked set changes. An all-zero pose (translation and rotation) is how
Tracker says "object not seen this frame".

Rotation convention ("Euler XYZ")
---------------------------------
Vicon's DataStream SDK derives its "EulerXYZ" angles from the row-major global rotation matrix
M (which maps segment/body coordinates to world coordinates) as

    y = asin(M[0][2]),  x = atan2(-M[1][2], M[2][2]),  z = atan2(-M[0][1], M[0][0])

(``ClientUtils.cpp: MatrixToEulerXYZ``, "GraphicsGems II, Matrix Techniques VII.1"). That is the
decomposition of

    M = Rx(x) @ Ry(y) @ Rz(z)

i.e. *intrinsic* rotations x, then y', then z'' (equivalently extrinsic z, then y, then x).
Vicon's Tracker help on consuming this stream (as quoted by public UDP-stream drivers) says the
same: "XYZ, intrinsic, or ZYX, extrinsic". This is NOT the aerospace roll/pitch/yaw (ZYX)
sequence: for non-small angles ``rotation[2]`` is not the heading.
ASSUMPTION: the UDP Object Stream uses the same Euler computation as the DataStream SDK; no
Vicon document at hand states the UDP stream's convention on its own. Verify once on the real
system: yaw the object 90 deg, then pitch it nose-down, and check ``euler_xyz_to_quat_wxyz``.

Frames: Vicon world is z up (ENU-like in this project). The body frame is the one defined when
the object was created in Tracker; this project assumes objects are created with x forward,
y left, z up (FLU), so ``euler_xyz_to_quat_wxyz`` gives the body(FLU)-to-world quaternion.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Iterable, Sequence

__all__ = [
    "HEADER",
    "ITEM",
    "ITEM_ID_OBJECT",
    "ITEM_DATA_SIZE",
    "MAX_DATAGRAM_BYTES",
    "MAX_OBJECTS",
    "NAME_BYTES",
    "DEFAULT_PORT",
    "MalformedDatagram",
    "BodyPose",
    "ViconFrame",
    "encode_frame",
    "decode_frame",
    "euler_xyz_to_quat_wxyz",
    "quat_wxyz_to_euler_xyz",
]

HEADER = struct.Struct("<IB")
ITEM = struct.Struct("<BH24s6d")
_ITEM_HEAD = struct.Struct("<BH")  # id + data size, the part every item has
_ITEM_DATA = struct.Struct("<24s6d")  # the 72 data bytes of an object item
ITEM_ID_OBJECT = 0
ITEM_DATA_SIZE = _ITEM_DATA.size  # 72
NAME_BYTES = 24
MAX_DATAGRAM_BYTES = 1024
MAX_OBJECTS = (MAX_DATAGRAM_BYTES - HEADER.size) // ITEM.size  # 13
DEFAULT_PORT = 51001
_MM_PER_M = 1000.0
_UINT32_MAX = 0xFFFFFFFF

assert ITEM.size == 75 and ITEM_DATA_SIZE == 72 and MAX_OBJECTS == 13


class MalformedDatagram(ValueError):
    """The bytes are not a valid UDP Object Stream datagram (the message says why)."""


@dataclass(frozen=True, slots=True)
class BodyPose:
    """One object's pose in one frame.

    position_m: (x, y, z) world, metres (z up). (0, 0, 0) when not visible.
    euler_xyz_rad: Vicon Euler XYZ angles, radians, each in [-pi, pi] as Tracker sends them
        (any finite value is accepted). Convert with ``euler_xyz_to_quat_wxyz`` or ``q_wxyz``.
    visible: False when Tracker sent the all-zero pose (object not seen this frame).
    """

    position_m: tuple[float, float, float]
    euler_xyz_rad: tuple[float, float, float]
    visible: bool = True

    @property
    def q_wxyz(self) -> tuple[float, float, float, float]:
        """Body-to-world unit quaternion (w, x, y, z) from ``euler_xyz_rad``."""
        return euler_xyz_to_quat_wxyz(self.euler_xyz_rad)


@dataclass(frozen=True, slots=True)
class ViconFrame:
    """One decoded datagram.

    frame_number: Tracker's frame counter, 0..2**32-1 (wraps). Several datagrams may carry the
        same frame number when a frame's objects do not fit in one datagram.
    bodies: object name -> pose. Names are unique within a datagram.
    """

    frame_number: int
    bodies: dict[str, BodyPose]


def _finite3(values: Iterable[float], what: str) -> tuple[float, float, float]:
    try:
        x, y, z = values
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be 3 numbers") from exc
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{what} must be finite, got {(x, y, z)}")
    return x, y, z


def encode_frame(
    frame_number: int,
    bodies: Sequence[tuple[str, Sequence[float] | None, Sequence[float] | None]],
) -> bytes:
    """Encode one datagram.

    frame_number: 0..2**32-1 (the caller wraps it).
    bodies: up to 13 ``(name, position_m, euler_xyz_rad)``; position in metres (world, z up),
        angles in radians (Vicon Euler XYZ, see module doc). ``None`` for position and angles
        (or all zeros) encodes the "not seen" pose. Names: 1..24 bytes of UTF-8, no NUL,
        unique within the datagram.
    Raises ValueError for anything ``decode_frame`` would reject (so a plant cannot emit
    datagrams the ground station drops), including positions whose millimetre value overflows.
    """
    if isinstance(frame_number, bool) or not isinstance(frame_number, int):
        raise ValueError(f"frame_number must be an int, got {frame_number!r}")
    if not 0 <= frame_number <= _UINT32_MAX:
        raise ValueError(f"frame_number {frame_number} outside 0..2**32-1")
    if len(bodies) > MAX_OBJECTS:
        raise ValueError(f"{len(bodies)} objects do not fit one datagram (max {MAX_OBJECTS})")
    parts = [HEADER.pack(frame_number, len(bodies))]
    seen: set[bytes] = set()
    for entry in bodies:
        name, position_m, euler_xyz_rad = entry
        raw = name.encode("utf-8") if isinstance(name, str) else None
        if raw is None:
            raise ValueError(f"object name must be a str, got {name!r}")
        if not 1 <= len(raw) <= NAME_BYTES:
            raise ValueError(f"object name {name!r} is {len(raw)} bytes (1..{NAME_BYTES})")
        if b"\0" in raw:
            raise ValueError(f"object name {name!r} contains NUL")
        if raw in seen:
            raise ValueError(f"object name {name!r} appears twice")
        seen.add(raw)
        pos = (0.0, 0.0, 0.0) if position_m is None else _finite3(position_m, "position_m")
        rot = (0.0, 0.0, 0.0) if euler_xyz_rad is None else _finite3(euler_xyz_rad, "euler_xyz_rad")
        pos_mm = (pos[0] * _MM_PER_M, pos[1] * _MM_PER_M, pos[2] * _MM_PER_M)
        if not (math.isfinite(pos_mm[0]) and math.isfinite(pos_mm[1])
                and math.isfinite(pos_mm[2])):
            raise ValueError(f"position_m of {name!r} in mm must be finite, got {pos_mm}")
        parts.append(ITEM.pack(ITEM_ID_OBJECT, ITEM_DATA_SIZE, raw, *pos_mm, *rot))
    return b"".join(parts)


def decode_frame(data: bytes | bytearray | memoryview) -> ViconFrame:
    """Decode one datagram.

    Raises MalformedDatagram (and nothing else, whatever the bytes) when the datagram is
    shorter than its header or its items, longer than 1024 bytes, has an item id other than 0,
    an item data size below 72, non-zero bytes after the last item, a non-UTF-8 or empty name,
    a name twice, or a NaN/inf value. An item data size above 72 is accepted and the extra
    bytes skipped (the format says "advance by 3 + data size"); trailing NUL padding is
    accepted (a fixed-size sender buffer).
    """
    try:
        buf = bytes(data)
    except TypeError as exc:
        raise MalformedDatagram(f"not bytes: {type(data).__name__}") from exc
    n = len(buf)
    if n > MAX_DATAGRAM_BYTES:
        raise MalformedDatagram(f"oversized: {n} bytes > {MAX_DATAGRAM_BYTES}")
    if n < HEADER.size:
        raise MalformedDatagram(f"truncated header: {n} bytes < {HEADER.size}")
    frame_number, count = HEADER.unpack_from(buf, 0)
    isfinite = math.isfinite
    offset = HEADER.size
    bodies: dict[str, BodyPose] = {}
    for index in range(count):
        if offset + _ITEM_HEAD.size > n:
            raise MalformedDatagram(f"truncated: item {index} of {count} starts past the end")
        item_id, size = _ITEM_HEAD.unpack_from(buf, offset)
        if item_id != ITEM_ID_OBJECT:
            raise MalformedDatagram(f"unknown item id {item_id} at item {index}")
        if size < ITEM_DATA_SIZE:
            raise MalformedDatagram(f"item {index} data size {size} < {ITEM_DATA_SIZE}")
        start = offset + _ITEM_HEAD.size
        if start + size > n:
            raise MalformedDatagram(
                f"truncated: item {index} needs {size} bytes, {n - start} left")
        raw_name, *values = _ITEM_DATA.unpack_from(buf, start)
        offset = start + size
        name_bytes = raw_name.split(b"\0", 1)[0]
        if not name_bytes:
            raise MalformedDatagram(f"item {index} has an empty name")
        try:
            name = name_bytes.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedDatagram(f"item {index} name is not UTF-8: {name_bytes!r}") from exc
        if name in bodies:
            raise MalformedDatagram(f"object {name!r} appears twice")
        x, y, z, rx, ry, rz = values
        if not (isfinite(x) and isfinite(y) and isfinite(z) and isfinite(rx) and isfinite(ry)
                and isfinite(rz)):
            raise MalformedDatagram(f"object {name!r} has a non-finite value: {values}")
        # -0.0 == 0.0, so a sender writing negative zeros still means "not seen".
        visible = x != 0.0 or y != 0.0 or z != 0.0 or rx != 0.0 or ry != 0.0 or rz != 0.0
        bodies[name] = BodyPose(
            position_m=(x / _MM_PER_M, y / _MM_PER_M, z / _MM_PER_M),
            euler_xyz_rad=(rx, ry, rz),
            visible=visible,
        )
    if offset < n and buf.count(0, offset) != n - offset:
        raise MalformedDatagram(f"{n - offset} unexpected bytes after {count} items")
    return ViconFrame(frame_number=frame_number, bodies=bodies)


def euler_xyz_to_quat_wxyz(euler_xyz_rad: Sequence[float]) -> tuple[float, float, float, float]:
    """Vicon Euler XYZ angles (radians) -> body-to-world unit quaternion (w, x, y, z).

    q = qx(x) * qy(y) * qz(z), the quaternion of M = Rx(x) @ Ry(y) @ Rz(z) (intrinsic x-y'-z'').
    Returned with w >= 0 (q and -q are the same rotation). Any finite angles are accepted.
    """
    ax, ay, az = euler_xyz_rad
    cx, sx = math.cos(0.5 * ax), math.sin(0.5 * ax)
    cy, sy = math.cos(0.5 * ay), math.sin(0.5 * ay)
    cz, sz = math.cos(0.5 * az), math.sin(0.5 * az)
    # (qx * qy) = (cx cy, sx cy, cx sy, sx sy), then times qz = (cz, 0, 0, sz).
    w = cx * cy * cz - sx * sy * sz
    x = sx * cy * cz + cx * sy * sz
    y = cx * sy * cz - sx * cy * sz
    z = cx * cy * sz + sx * sy * cz
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)


def quat_wxyz_to_euler_xyz(q_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """Body-to-world quaternion (w, x, y, z) -> Vicon Euler XYZ angles (radians).

    The inverse of ``euler_xyz_to_quat_wxyz`` with Vicon's branch choice: y in [-pi/2, pi/2],
    x and z in [-pi, pi]; at gimbal lock (|y| = pi/2) z = 0. The quaternion need not be unit
    length (it is normalised); a zero quaternion raises ValueError. For the simulated plant
    turning its body-to-world attitude into what Tracker would stream.
    """
    w, x, y, z = (float(c) for c in q_wxyz)
    norm2 = w * w + x * x + y * y + z * z
    if not norm2 > 0.0 or not math.isfinite(norm2):
        raise ValueError(f"quaternion must be finite and non-zero, got {tuple(q_wxyz)}")
    s = 2.0 / norm2
    # Row-major rotation matrix entries that the decomposition needs.
    m00 = 1.0 - s * (y * y + z * z)
    m01 = s * (x * y - w * z)
    m02 = s * (x * z + w * y)
    m10 = s * (x * y + w * z)
    m11 = 1.0 - s * (x * x + z * z)
    m12 = s * (y * z - w * x)
    m22 = 1.0 - s * (x * x + y * y)
    ey = math.asin(max(-1.0, min(1.0, m02)))
    # |cos(y)| = hypot(m00, m01); below 1e-9 the atan2 arguments are rounding noise.
    if math.hypot(m00, m01) > 1e-9:
        ex = math.atan2(-m12, m22)
        ez = math.atan2(-m01, m00)
    else:
        # Gimbal lock: only x + z (y = +pi/2) or x - z (y = -pi/2) is defined; put it all in x
        # (z = 0) as Vicon does. Row 1 of M is then [sin(x + z), cos(x + z), 0] for y = +pi/2
        # and [-sin(x - z), cos(x - z), 0] for y = -pi/2.
        ex = math.atan2(m10 if m02 > 0.0 else -m10, m11)
        ez = 0.0
    return (ex, ey, ez)
