"""Vicon UDP Object Stream codec: wire layout, error handling, rotation convention."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocap_input.vicon import (
    MAX_DATAGRAM_BYTES,
    MAX_OBJECTS,
    BodyPose,
    MalformedDatagram,
    decode_frame,
    encode_frame,
    euler_xyz_to_quat_wxyz,
    quat_wxyz_to_euler_xyz,
)


def item(name: bytes, pos_mm, rot_rad, item_id=0, size=72, extra=b"") -> bytes:
    """An item built straight from the spec, independent of encode_frame."""
    return struct.pack("<BH24s6d", item_id, size, name, *pos_mm, *rot_rad) + extra


def datagram(frame, items, count=None) -> bytes:
    return struct.pack("<IB", frame, len(items) if count is None else count) + b"".join(items)


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quat_to_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# ---------------------------------------------------------------- decode, hand-built bytes

def test_decode_converts_mm_to_m_and_keys_by_name():
    data = datagram(4242, [
        item(b"load", (100.0, -250.0, 1234.5), (0.1, -0.2, 0.3)),
        item(b"quad1", (-1000.0, 0.0, 2000.0), (0.0, 0.0, 1.5)),
    ])
    frame = decode_frame(data)
    assert frame.frame_number == 4242
    assert set(frame.bodies) == {"load", "quad1"}
    load = frame.bodies["load"]
    assert load.position_m == pytest.approx((0.1, -0.25, 1.2345), abs=1e-12)
    assert load.euler_xyz_rad == (0.1, -0.2, 0.3)
    assert load.visible
    assert frame.bodies["quad1"].position_m == pytest.approx((-1.0, 0.0, 2.0))


def test_order_in_datagram_does_not_matter():
    a = item(b"quad1", (1.0, 2.0, 3.0), (0, 0, 0.5))
    b = item(b"quad2", (4.0, 5.0, 6.0), (0, 0, -0.5))
    assert decode_frame(datagram(1, [a, b])).bodies == decode_frame(datagram(1, [b, a])).bodies


def test_all_zero_pose_means_not_visible_but_rotation_only_is_visible():
    frame = decode_frame(datagram(7, [
        item(b"hidden", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        item(b"negzero", (-0.0, 0.0, -0.0), (0.0, -0.0, 0.0)),
        item(b"origin_turned", (0.0, 0.0, 0.0), (0.0, 0.0, 0.1)),
    ]))
    assert not frame.bodies["hidden"].visible
    assert not frame.bodies["negzero"].visible
    assert frame.bodies["origin_turned"].visible


def test_full_24_byte_name_without_nul_and_utf8_name():
    name24 = b"abcdefghijklmnopqrstuvwx"
    utf8 = "Last\u00e9".encode()
    frame = decode_frame(datagram(1, [item(name24, (1, 1, 1), (0, 0, 0)),
                                      item(utf8, (1, 1, 1), (0, 0, 0))]))
    assert set(frame.bodies) == {name24.decode(), "Last\u00e9"}


def test_empty_frame_is_valid():
    frame = decode_frame(struct.pack("<IB", 9, 0))
    assert frame.frame_number == 9 and frame.bodies == {}


def test_larger_item_data_size_is_skipped_over():
    # "advance by 3 + data size": a future 80-byte item must not shift the next one.
    first = item(b"a", (1000, 0, 0), (0, 0, 0), size=80, extra=b"\x55" * 8)
    second = item(b"b", (2000, 0, 0), (0, 0, 0))
    frame = decode_frame(datagram(1, [first, second]))
    assert frame.bodies["a"].position_m[0] == pytest.approx(1.0)
    assert frame.bodies["b"].position_m[0] == pytest.approx(2.0)


def test_trailing_nul_padding_is_accepted():
    data = datagram(3, [item(b"a", (1, 2, 3), (0, 0, 0))]) + b"\0" * 100
    assert "a" in decode_frame(data).bodies


@pytest.mark.parametrize("data, why", [
    (b"", "truncated header"),
    (b"\x01\x00\x00\x00", "truncated header"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0))], count=2), "truncated"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0))])[:-1], "truncated"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0))]) + b"\x00\x01", "unexpected bytes"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0), item_id=1)]), "unknown item id"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0), size=71)]), "data size"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0), size=200)]), "truncated"),
    (datagram(1, [item(b"a", (math.nan, 2, 3), (0, 0, 0))]), "non-finite"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, math.inf, 0))]), "non-finite"),
    (datagram(1, [item(b"\xff\xfebad", (1, 2, 3), (0, 0, 0))]), "UTF-8"),
    (datagram(1, [item(b"", (1, 2, 3), (0, 0, 0))]), "empty name"),
    (datagram(1, [item(b"a", (1, 2, 3), (0, 0, 0)), item(b"a", (4, 5, 6), (0, 0, 0))]), "twice"),
    (b"\0" * (MAX_DATAGRAM_BYTES + 1), "oversized"),
])
def test_malformed_datagrams_raise_malformed(data, why):
    with pytest.raises(MalformedDatagram, match=why):
        decode_frame(data)


def test_malformed_is_a_value_error():
    assert issubclass(MalformedDatagram, ValueError)


# ---------------------------------------------------------------- encode

def test_encode_matches_the_spec_layout_byte_for_byte():
    data = encode_frame(77, [("quad1", (0.5, -1.25, 2.0), (0.1, 0.2, 0.3))])
    assert data == datagram(77, [item(b"quad1", (500.0, -1250.0, 2000.0), (0.1, 0.2, 0.3))])
    assert len(data) == 5 + 75


def test_encode_none_pose_is_the_not_seen_pose():
    frame = decode_frame(encode_frame(1, [("gone", None, None)]))
    assert not frame.bodies["gone"].visible


def test_thirteen_objects_fit_in_1024_bytes_fourteen_do_not():
    bodies = [(f"b{i}", (i + 1.0, 0.0, 1.0), (0.0, 0.0, 0.0)) for i in range(MAX_OBJECTS)]
    data = encode_frame(1, bodies)
    assert len(data) == 980 <= MAX_DATAGRAM_BYTES
    assert len(decode_frame(data).bodies) == 13
    with pytest.raises(ValueError, match="do not fit"):
        encode_frame(1, bodies + [("b13", (1, 1, 1), (0, 0, 0))])


@pytest.mark.parametrize("bodies, why", [
    ([("x" * 25, (1, 1, 1), (0, 0, 0))], "bytes"),
    ([("\u00e9" * 13, (1, 1, 1), (0, 0, 0))], "bytes"),  # 13 chars but 26 bytes of UTF-8
    ([("", (1, 1, 1), (0, 0, 0))], "bytes"),
    ([("a\0b", (1, 1, 1), (0, 0, 0))], "NUL"),
    ([("a", (1, 1, 1), (0, 0, 0)), ("a", (2, 2, 2), (0, 0, 0))], "twice"),
    ([("a", (math.nan, 1, 1), (0, 0, 0))], "finite"),
    ([("a", (1, 1, 1), (0, math.inf, 0))], "finite"),
    ([("a", (1e306, 1, 1), (0, 0, 0))], "finite"),  # overflows once in millimetres
    ([("a", (1, 1), (0, 0, 0))], "3 numbers"),
])
def test_encode_rejects_what_decode_would_reject(bodies, why):
    with pytest.raises(ValueError, match=why):
        encode_frame(1, bodies)


@pytest.mark.parametrize("frame_number", [-1, 2**32, 1.0, True])
def test_encode_rejects_bad_frame_numbers(frame_number):
    with pytest.raises(ValueError):
        encode_frame(frame_number, [])


# ---------------------------------------------------------------- properties

names = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"),
                min_size=1, max_size=24).filter(lambda s: len(s.encode()) <= 24)
coords = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)
angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
poses = st.tuples(st.tuples(coords, coords, coords), st.tuples(angles, angles, angles))


@given(frame_number=st.integers(0, 2**32 - 1),
       bodies=st.dictionaries(names, poses, max_size=MAX_OBJECTS))
def test_round_trip(frame_number, bodies):
    listed = [(name, pos, rot) for name, (pos, rot) in bodies.items()]
    frame = decode_frame(encode_frame(frame_number, listed))
    assert frame.frame_number == frame_number
    assert set(frame.bodies) == set(bodies)
    for name, (pos, rot) in bodies.items():
        got = frame.bodies[name]
        # m -> mm -> m costs at most a couple of ulps.
        assert got.position_m == pytest.approx(pos, rel=1e-15, abs=1e-300)
        assert got.euler_xyz_rad == rot
        pos_mm = [p * 1000.0 for p in pos]
        assert got.visible == any(v != 0.0 for v in (*pos_mm, *rot))


@settings(max_examples=2000, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=1100))
def test_random_bytes_only_ever_raise_malformed(data):
    try:
        frame = decode_frame(data)
    except MalformedDatagram:
        return
    assert isinstance(frame.frame_number, int)
    for pose in frame.bodies.values():
        assert all(math.isfinite(v) for v in (*pose.position_m, *pose.euler_xyz_rad))


@settings(max_examples=1000)
@given(bodies=st.dictionaries(names, poses, min_size=1, max_size=MAX_OBJECTS),
       cut=st.integers(0, 1100), flips=st.lists(st.tuples(st.integers(0, 1023),
                                                           st.integers(0, 255)), max_size=4))
def test_damaged_valid_datagrams_only_ever_raise_malformed(bodies, cut, flips):
    # Random bytes almost never get past the header; damaging real datagrams reaches the
    # item parsing, name decoding and value checks.
    data = bytearray(encode_frame(1, [(n, p, r) for n, (p, r) in bodies.items()]))
    for index, value in flips:
        if index < len(data):
            data[index] = value
    data = bytes(data[:cut])
    try:
        decode_frame(data)
    except MalformedDatagram:
        pass


# ---------------------------------------------------------------- rotation convention

@given(angles, st.floats(-1.5, 1.5), angles)
def test_quaternion_is_rx_ry_rz_product(ax, ay, az):
    q = euler_xyz_to_quat_wxyz((ax, ay, az))
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    assert q[0] >= 0.0
    np.testing.assert_allclose(quat_to_matrix(q), rot_x(ax) @ rot_y(ay) @ rot_z(az), atol=1e-12)


def test_quaternion_physical_meaning_body_flu_to_world_enu():
    # Heading only: body x (forward) points along world (cos, sin, 0).
    m = quat_to_matrix(euler_xyz_to_quat_wxyz((0.0, 0.0, math.radians(30))))
    np.testing.assert_allclose(m @ [1, 0, 0], [math.cos(math.radians(30)),
                                               math.sin(math.radians(30)), 0], atol=1e-12)
    # Positive x rotation rolls the left (y) axis up towards world +z (right hand rule).
    m = quat_to_matrix(euler_xyz_to_quat_wxyz((math.radians(10), 0.0, 0.0)))
    assert (m @ [0, 1, 0])[2] > 0.17
    # Intrinsic x-y'-z'': with x = 90 deg first, a z angle turns about the *rolled* body z,
    # which now lies along world -y; the aerospace ZYX reading would turn about world z.
    m = quat_to_matrix(euler_xyz_to_quat_wxyz((math.pi / 2, 0.0, math.pi / 2)))
    np.testing.assert_allclose(m @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 0, 1], atol=1e-12)


@given(angles, st.floats(-1.57, 1.57), angles)
def test_quat_to_euler_inverts_and_matches_vicon_branches(ax, ay, az):
    e = quat_wxyz_to_euler_xyz(euler_xyz_to_quat_wxyz((ax, ay, az)))
    assert -math.pi / 2 <= e[1] <= math.pi / 2
    np.testing.assert_allclose(quat_to_matrix(euler_xyz_to_quat_wxyz(e)),
                               rot_x(ax) @ rot_y(ay) @ rot_z(az), atol=1e-9)
    if abs(ay) < 1.5:  # away from gimbal lock the angles themselves come back (modulo 2 pi:
        # an angle a hair under pi may come back as -pi)
        wrapped = np.angle(np.exp(1j * (np.asarray(e) - (ax, ay, az))))
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


@pytest.mark.parametrize("ay", [math.pi / 2, -math.pi / 2])
def test_quat_to_euler_at_gimbal_lock_keeps_the_rotation(ay):
    q = euler_xyz_to_quat_wxyz((0.3, ay, 0.5))
    e = quat_wxyz_to_euler_xyz(q)
    assert e[2] == 0.0
    np.testing.assert_allclose(quat_to_matrix(euler_xyz_to_quat_wxyz(e)), quat_to_matrix(q),
                               atol=1e-12)


def test_quat_to_euler_normalises_and_rejects_zero():
    e = quat_wxyz_to_euler_xyz((2.0, 0.0, 0.0, 2.0))  # 90 deg about z, not unit length
    np.testing.assert_allclose(e, (0.0, 0.0, math.pi / 2), atol=1e-12)
    with pytest.raises(ValueError):
        quat_wxyz_to_euler_xyz((0.0, 0.0, 0.0, 0.0))


def test_body_pose_q_wxyz_uses_the_same_convention():
    pose = BodyPose((1.0, 2.0, 3.0), (0.1, -0.4, 2.0))
    assert pose.q_wxyz == euler_xyz_to_quat_wxyz((0.1, -0.4, 2.0))
