"""NatNet codec: round trips, the `natnet` package (an outside parser) reading our bytes, bytes
built by hand from the layout, malformed packets, and the up-axis mapping."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import natnet as nn
from natnet.packet_buffer import PacketBuffer

from mocap_input.natnet import (
    NAT_CONNECT,
    NAT_FRAMEOFDATA,
    NAT_KEEPALIVE,
    NAT_REQUEST_MODELDEF,
    Command,
    LabeledMarker,
    MalformedPacket,
    ModelDefinitions,
    NatNetFrame,
    RigidBody,
    RigidBodyDescription,
    ServerInfo,
    decode_packet,
    encode_connect,
    encode_frame,
    encode_keepalive,
    encode_model_definitions,
    encode_request_modeldef,
    encode_response,
    encode_server_info,
    enu_to_stream,
    response_value,
    stream_to_enu,
)
from mocap_input.vicon import MalformedDatagram

VERSIONS = [(3, 0, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0), (4, 2, 0, 0)]
F32 = 1e-6  # float32 on the wire: relative 6e-8, a few um at metres


def unit_q(rng):
    q = np.array([rng.gauss(0, 1) for _ in range(4)])
    q /= np.linalg.norm(q)
    return tuple(float(c) for c in q)


def sample_frame(seed=1, n=3, **kw):
    rng = random.Random(seed)
    bodies = tuple(RigidBody(i + 1, (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 3)),
                             unit_q(rng), tracking_valid=(i != 1), marker_error_m=0.0002 * i)
                   for i in range(n))
    base = dict(frame_number=123456, rigid_bodies=bodies, timecode=7, timecode_sub=3,
                timestamp_s=1234.5678, stamp_camera_mid_exposure=10_000_000,
                stamp_data_received=10_020_000, stamp_transmit=10_035_000,
                precision_timestamp_s=1_700_000_000, precision_timestamp_frac=12345,
                tracked_models_changed=True,
                marker_sets=(("quad1", ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6))), ("all", ())),
                unlabeled_markers=((1.0, 2.0, 3.0),),
                labeled_markers=(LabeledMarker(65537, (0.5, 0.5, 0.5), 0.014, 4, 0.0003),),
                skeletons=((9, (RigidBody(65, (0.0, 1.0, 2.0)),)),))
    base.update(kw)
    return NatNetFrame(**base)


def package_decode(data: bytes, version):
    """The natnet package's own parser on our bytes (its client's message dispatch)."""
    buf = PacketBuffer(data)
    msg, size = buf.read_uint16(), buf.read_uint16()
    assert size == len(data) - 4
    v = nn.Version(*version)
    if msg == NAT_FRAMEOFDATA:
        return nn.DataFrame.read_from_buffer(buf, v), buf
    if msg == 5:
        return nn.DataDescriptions.read_from_buffer(buf, v), buf
    if msg == 1:
        return nn.ServerInfo.read_from_buffer(buf, v), buf
    raise AssertionError(msg)


# ---------------------------------------------------------------- the outside parser agrees

@pytest.mark.parametrize("version", VERSIONS)
def test_natnet_package_reads_our_frames(version):
    frame = sample_frame()
    data = encode_frame(frame, version)
    theirs, buf = package_decode(data, version)
    assert theirs.prefix.frame_number == frame.frame_number
    assert len(theirs.rigid_bodies) == len(frame.rigid_bodies)
    for ours, rb in zip(frame.rigid_bodies, theirs.rigid_bodies):
        assert rb.id_num == ours.id
        assert rb.pos == pytest.approx(ours.position_m, abs=F32)
        w, x, y, z = ours.q_wxyz
        assert rb.rot == pytest.approx((x, y, z, w), abs=F32)  # NatNet's order: x, y, z, w
        assert rb.tracking_valid == ours.tracking_valid
        assert rb.marker_error == pytest.approx(ours.marker_error_m, abs=1e-9)
    assert theirs.marker_sets[0].model_name == "quad1"
    assert np.allclose(theirs.marker_sets[0].marker_pos_list, ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6)))
    assert theirs.unlabeled_marker_pos == ((1.0, 2.0, 3.0),)
    assert theirs.skeletons[0].id_num == 9 and theirs.skeletons[0].rigid_bodies[0].id_num == 65
    assert theirs.labeled_markers[0].id_num == 65537
    assert theirs.labeled_markers[0].model_solved  # params bit 2
    s = theirs.suffix
    assert (s.timecode, s.timecode_sub) == (7, 3)
    assert s.timestamp == frame.timestamp_s
    assert (s.stamp_camera_mid_exposure, s.stamp_data_received, s.stamp_transmit) == (
        10_000_000, 10_020_000, 10_035_000)
    if version[:2] < (4, 1):
        # the package does not read the end-of-data tag: it stops 4 bytes short, flags right
        assert buf.pointer == len(data) - 4
        assert s.tracked_models_changed and not s.is_recording
    else:
        # 4.1 added the precision timestamp (8 bytes) before the flags; the package does not
        # read it, so it stops 8 + 4 bytes short and takes the flags from the timestamp's bytes
        assert buf.pointer == len(data) - 12
        assert s.param == 1_700_000_000 & 0xFFFF


@pytest.mark.parametrize("version", VERSIONS)
def test_natnet_package_reads_our_model_definitions(version):
    defs = ModelDefinitions(
        rigid_bodies=(RigidBodyDescription("quad1", 1, -1, (0.0, 0.0, 0.01),
                                           markers=(((0.05, 0.0, 0.0), 0, "quad1_1"),
                                                    ((0.0, 0.05, 0.0), 0, "quad1_2"))),
                      RigidBodyDescription("load", 7)),
        marker_sets=(("quad1", ("quad1_1", "quad1_2")), ("all", ("quad1_1", "quad1_2"))))
    theirs, buf = package_decode(encode_model_definitions(defs, version), version)
    assert buf.pointer == buf.data.nbytes
    assert [(d.name, d.id_num) for d in theirs.rigid_bodies] == [("quad1", 1), ("load", 7)]
    assert theirs.rigid_bodies[0].parent_id == 2**32 - 1  # the package reads -1 as uint32
    assert theirs.rigid_bodies[0].pos == pytest.approx((0.0, 0.0, 0.01))
    assert np.allclose([m.pos for m in theirs.rigid_bodies[0].markers],
                       [(0.05, 0.0, 0.0), (0.0, 0.05, 0.0)])
    if version[0] >= 4:
        assert [m.name for m in theirs.rigid_bodies[0].markers] == ["quad1_1", "quad1_2"]
    assert [m.name for m in theirs.marker_sets] == ["quad1", "all"]


def test_natnet_package_reads_our_server_info():
    info = ServerInfo("Motive", (3, 1, 2, 0), (4, 1, 0, 0), 10_000_000, 1511, True,
                      "239.255.42.99")
    theirs, _ = package_decode(encode_server_info(info), (4, 1))
    assert theirs.application_name == "Motive"
    assert theirs.server_version.components == (3, 1, 2, 0)
    assert theirs.nat_net_protocol_version.components == (4, 1, 0, 0)
    assert decode_packet(encode_server_info(info)) == info


# ---------------------------------------------------------------- our decoder

@pytest.mark.parametrize("version", VERSIONS)
def test_frame_round_trip(version):
    frame = sample_frame()
    got = decode_packet(encode_frame(frame, version), version)
    assert got.frame_number == frame.frame_number
    for a, b in zip(got.rigid_bodies, frame.rigid_bodies):
        assert (a.id, a.tracking_valid) == (b.id, b.tracking_valid)
        assert a.position_m == pytest.approx(b.position_m, abs=F32)
        assert a.q_wxyz == pytest.approx(b.q_wxyz, abs=F32)
    assert got.tracked_models_changed and not got.recording
    assert got.stamp_transmit - got.stamp_camera_mid_exposure == 35_000
    assert got.latency_s(10_000_000) == pytest.approx(0.0035)
    assert got.latency_s(None) is None
    assert got.skeletons[0][0] == 9 and got.labeled_markers[0].id == 65537
    if version[:2] >= (4, 1):
        assert (got.precision_timestamp_s, got.precision_timestamp_frac) == (1_700_000_000,
                                                                             12345)


def hand_frame_40(frame_number, bodies, flags=0):
    """A NatNet 4.0 frame written straight from the layout, independent of encode_frame."""
    p = struct.pack("<i", frame_number) + struct.pack("<i", 0) + struct.pack("<i", 0)
    p += struct.pack("<i", len(bodies))
    for rid, pos, qxyzw, valid in bodies:
        p += struct.pack("<i3f4ffh", rid, *pos, *qxyzw, 0.0, 1 if valid else 0)
    p += struct.pack("<i", 0) + struct.pack("<i", 0) + struct.pack("<i", 0) + struct.pack("<i", 0)
    p += struct.pack("<IIdQQQhi", 0, 0, 1.5, 0, 0, 0, flags, 0)  # ..., flags, end-of-data tag
    return struct.pack("<HH", 7, len(p)) + p


def test_decode_hand_built_frame():
    data = hand_frame_40(42, [(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), True),
                              (4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False)], flags=2)
    f = decode_packet(data, (4, 0))
    assert f.frame_number == 42 and f.timestamp_s == 1.5 and f.tracked_models_changed
    assert [(b.id, b.position_m, b.q_wxyz, b.tracking_valid) for b in f.rigid_bodies] == [
        (3, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), True),
        (4, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), False)]


def test_commands_round_trip_and_match_the_sdk_client():
    connect = decode_packet(encode_connect())
    assert (connect.message_id, connect.text) == (NAT_CONNECT, "Ping")
    assert decode_packet(encode_request_modeldef()) == Command(NAT_REQUEST_MODELDEF, "")
    assert decode_packet(encode_keepalive()) == Command(NAT_KEEPALIVE, "")
    # OptiTrack's NatNetClient.py (natnetsdk 4.1.1): a 275-byte connect, its size 271 counting
    # the sample's 270-byte buffer and the NUL; "Ping" in the name, the requested bitstream
    # version after the subscribed-data-only byte at 264
    data = encode_connect((4, 1, 0, 0))
    assert len(data) == 275 and struct.unpack_from("<HH", data) == (NAT_CONNECT, 271)
    assert data[4:8] == b"Ping" and not data[8:268].strip(b"\0")
    assert data[4 + 265:4 + 269] == bytes((4, 1, 0, 0)) and data[-2:] == b"\0\0"
    assert encode_connect((3, 0))[4 + 265:4 + 269] == bytes((3, 0, 0, 0))
    # the receiver's: the same bytes, asking for no bitstream change (0.0.0.0)
    assert encode_connect() == data[:4 + 265] + bytes(4) + data[4 + 269:]


def test_requests_as_natnetsdk_sends_them_size_0_and_a_nul():
    # natnetsdk's keep-alive and model-definition request: header size 0, then one NUL
    for msg in (NAT_KEEPALIVE, NAT_REQUEST_MODELDEF):
        assert decode_packet(struct.pack("<HH", msg, 0) + b"\0") == Command(msg, "")
        assert decode_packet(struct.pack("<HH", msg, 0) + b"\0\0\0") == Command(msg, "")
    # a NUL outside the size is harmless; a byte that is not NUL would be misread: refused
    with pytest.raises(MalformedPacket, match="payload size"):
        decode_packet(struct.pack("<HH", NAT_KEEPALIVE, 0) + b"x")
    # and a frame whose size disagrees is refused, NULs or not
    data = encode_frame(sample_frame(), (4, 1))
    with pytest.raises(MalformedPacket, match="payload size"):
        decode_packet(data + b"\0", (4, 1))


def test_binary_responses_as_motive_sends_them():
    fr = decode_packet(encode_response(120.0, "float32"))
    assert fr.payload == struct.pack("<f", 120.0)
    assert response_value("FrameRate", fr) == 120.0
    assert response_value("AnalogSamplesPerMocapFrame",
                          decode_packet(encode_response(10, "int32"))) == 10
    assert response_value("Bitstream", decode_packet(encode_response("Bitstream,4.1"))) == \
        "Bitstream,4.1"
    with pytest.raises(MalformedPacket, match="expected a binary value of 4"):
        response_value("FrameRate", decode_packet(encode_response("120.0")))
    with pytest.raises(MalformedPacket, match="not a NAT_RESPONSE"):
        response_value("FrameRate", decode_packet(encode_keepalive()))


@given(st.lists(st.tuples(st.integers(-2**31, 2**31 - 1),
                          st.tuples(*[st.floats(-100, 100, width=32)] * 3),
                          st.booleans()),
                max_size=20, unique_by=lambda t: t[0]),
       st.integers(0, 2**31 - 1), st.sampled_from(VERSIONS))
@settings(max_examples=60, deadline=None)
def test_round_trip_property(bodies, frame_number, version):
    frame = NatNetFrame(frame_number, tuple(RigidBody(i, p, (1.0, 0.0, 0.0, 0.0), v)
                                            for i, p, v in bodies))
    got = decode_packet(encode_frame(frame, version), version)
    assert got.frame_number == frame_number
    assert [(b.id, b.position_m, b.tracking_valid) for b in got.rigid_bodies] == bodies


# ---------------------------------------------------------------- malformed input

def test_malformed_is_a_malformed_datagram():
    assert issubclass(MalformedPacket, MalformedDatagram)


@pytest.mark.parametrize("version", VERSIONS)
def test_every_truncation_is_malformed(version):
    data = encode_frame(sample_frame(), version)
    for cut in range(len(data)):
        if cut == len(data) - 4:
            continue  # exactly the end-of-data tag removed: tolerated (test above)
        bad = data[:cut]
        if cut >= 4:  # keep the header's size consistent, so the body parser meets the end
            bad = struct.pack("<HH", 7, cut - 4) + data[4:cut]
        with pytest.raises(MalformedPacket):
            decode_packet(bad, version)


def test_header_size_must_match():
    data = encode_frame(sample_frame(), (4, 1))
    with pytest.raises(MalformedPacket, match="payload size"):
        decode_packet(data + b"\0", (4, 1))
    # a frame ends with its 4-byte end-of-data tag, counted in the size: more is refused
    assert data[-4:] == b"\0\0\0\0"
    with pytest.raises(MalformedPacket, match="1 unexpected bytes"):
        decode_packet(struct.pack("<HH", 7, len(data) - 3) + data[4:] + b"\0", (4, 1))


@pytest.mark.parametrize("version", VERSIONS)
def test_end_of_data_tag_tolerated_when_missing_refused_when_cut(version):
    data = encode_frame(sample_frame(), version)
    full = decode_packet(data, version)
    no_tag = struct.pack("<HH", 7, len(data) - 8) + data[4:-4]
    assert decode_packet(no_tag, version) == full  # a peer that omits it loses nothing
    for cut in (1, 2, 3):  # part of a tag: the bytes cannot be read as anything
        bad = struct.pack("<HH", 7, len(data) - 4 - cut) + data[4:-cut]
        with pytest.raises(MalformedPacket, match="end-of-data tag"):
            decode_packet(bad, version)


def test_unknown_message_id():
    with pytest.raises(MalformedPacket, match="unknown message id 77"):
        decode_packet(struct.pack("<HH", 77, 1) + b"\0")


def test_absurd_counts():
    frame = hand_frame_40(1, [(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), True)])
    # rigid-body count at offset 4 + 12
    bad = frame[:16] + struct.pack("<i", 2**31 - 1) + frame[20:]
    with pytest.raises(MalformedPacket, match="absurd rigid body count"):
        decode_packet(bad, (4, 0))
    bad = frame[:16] + struct.pack("<i", -1) + frame[20:]
    with pytest.raises(MalformedPacket, match="absurd"):
        decode_packet(bad, (4, 0))
    defs = encode_model_definitions(ModelDefinitions((RigidBodyDescription("a", 1),)), (4, 1))
    with pytest.raises(MalformedPacket, match="absurd model description count"):
        decode_packet(defs[:4] + struct.pack("<i", 100000) + defs[8:], (4, 1))


def test_section_size_must_agree_in_41():
    data = bytearray(encode_frame(NatNetFrame(5, (RigidBody(1, (0.0, 0.0, 1.0)),)), (4, 1)))
    # frame number (4), marker sets count+size (8), unlabeled count+size (8), rb count (4)
    struct.pack_into("<i", data, 4 + 4 + 8 + 8 + 4, 37)
    with pytest.raises(MalformedPacket, match="rigid body size"):
        decode_packet(bytes(data), (4, 1))


def test_non_finite_rigid_body_is_malformed():
    data = hand_frame_40(1, [(3, (float("nan"), 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), True)])
    with pytest.raises(MalformedPacket, match="non-finite"):
        decode_packet(data, (4, 0))


def test_duplicate_rigid_body_ids_are_malformed():
    data = hand_frame_40(1, [(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), True)] * 2)
    with pytest.raises(MalformedPacket, match="repeat"):
        decode_packet(data, (4, 0))


@given(st.binary(max_size=300), st.sampled_from(VERSIONS))
@settings(max_examples=300, deadline=None)
def test_random_bytes_never_crash(data, version):
    try:
        decode_packet(data, version)
    except MalformedPacket:
        pass


@given(st.data())
@settings(max_examples=200, deadline=None)
def test_flipped_bytes_never_crash(data):
    version = data.draw(st.sampled_from(VERSIONS))
    raw = bytearray(encode_frame(sample_frame(), version))
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(4, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    try:
        decode_packet(bytes(raw), version)
    except MalformedPacket:
        pass


def test_encoder_refuses_what_the_decoder_would_drop():
    with pytest.raises(ValueError):
        encode_frame(NatNetFrame(1, (RigidBody(1, (math.inf, 0.0, 0.0)),)))
    with pytest.raises(ValueError):
        encode_frame(NatNetFrame(1, (RigidBody(1, (0.0, 0.0, 0.0)),) * 2))
    with pytest.raises(ValueError):
        encode_frame(NatNetFrame(-1))
    with pytest.raises(ValueError):
        encode_frame(NatNetFrame(1), (2, 9))


# ---------------------------------------------------------------- up axis

def quat_to_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def test_y_up_maps_up_to_z_and_keeps_handedness():
    # Motive y-up: up is +y; a body 1 m up, 2 m along Motive +x, 3 m along Motive +z
    p, q = stream_to_enu("y", (2.0, 1.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    assert p == (2.0, -3.0, 1.0) and q == (1.0, 0.0, 0.0, 0.0)
    # a yaw of 30 deg about Motive's up (+y) is a yaw of 30 deg about ENU's up (+z)
    a = math.radians(30)
    _, q = stream_to_enu("y", (0, 0, 0), (math.cos(a / 2), 0.0, math.sin(a / 2), 0.0))
    assert q == pytest.approx((math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)))
    R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert np.linalg.det(R) == pytest.approx(1.0)
    rng = random.Random(3)
    for _ in range(50):
        qs = unit_q(rng)
        ps = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3))
        pe, qe = stream_to_enu("y", ps, qs)
        assert pe == pytest.approx(R @ ps)
        assert quat_to_matrix(qe) == pytest.approx(R @ quat_to_matrix(qs) @ R.T)
        back = enu_to_stream("y", pe, qe)
        assert back[0] == pytest.approx(ps) and back[1] == pytest.approx(qs)
        assert enu_to_stream("z", pe, qe) == (pe, qe)


def test_up_axis_checked():
    with pytest.raises(ValueError):
        stream_to_enu("x", (0, 0, 0), (1, 0, 0, 0))


# ---------------------------------------------------------------- OptiTrack's sample decoder

def sdk_unpack(kind: str, data: bytes, version):
    """natnetsdk 4.1.1's own unpacker (NatNetClient.py, the SDK's Python sample) on our bytes:
    (bytes it consumed, what it decoded)."""
    import natnetsdk.NatNetClient as sdk

    client = sdk.NatNetClient()
    fn = getattr(client, f"_NatNetClient__unpack_{kind}")
    size = struct.unpack_from("<H", data, 2)[0]
    saved, sdk.print = getattr(sdk, "print", None), lambda *a, **k: None  # it prints per frame
    try:
        return fn(memoryview(data[4:]), size, version[0], version[1])
    finally:
        if saved is None:
            del sdk.print
        else:
            sdk.print = saved


@pytest.mark.parametrize("version", [(3, 0, 0, 0), (3, 1, 0, 0), (4, 1, 0, 0)])
def test_sdk_sample_reads_our_frames_and_definitions(version):
    """Sections, sizes (4.1), assets (4.1), the precision timestamp (4.1), marker names (4.x)
    where OptiTrack's sample reads them; it leaves exactly the 4-byte end-of-data tag."""
    frame = sample_frame()
    data = encode_frame(frame, version)
    used, theirs = sdk_unpack("mocap_data", data, version)
    assert used == len(data) - 4 - 4  # all but the header and the end-of-data tag
    assert theirs.prefix_data.frame_number == frame.frame_number
    rbs = theirs.rigid_body_data.rigid_body_list
    assert [(r.id_num, r.tracking_valid) for r in rbs] == [
        (b.id, b.tracking_valid) for b in frame.rigid_bodies]
    for r, b in zip(rbs, frame.rigid_bodies):
        w, x, y, z = b.q_wxyz
        assert r.pos == pytest.approx(b.position_m, abs=F32)
        assert r.rot == pytest.approx((x, y, z, w), abs=F32)
    s = theirs.suffix_data
    assert (s.timestamp, s.stamp_transmit, s.tracked_models_changed) == (
        frame.timestamp_s, frame.stamp_transmit, True)
    if version[:2] >= (4, 1):
        assert (s.prec_timestamp_secs, s.prec_timestamp_frac_secs) == (1_700_000_000, 12345)
    defs = ModelDefinitions(
        rigid_bodies=(RigidBodyDescription("quad1", 1, -1, (0.0, 0.0, 0.01),
                                           markers=(((0.05, 0.0, 0.0), 3, "quad1_1"),)),
                      RigidBodyDescription("load", 7)),
        marker_sets=(("quad1", ("quad1_1",)),))
    data = encode_model_definitions(defs, version)
    used, theirs = sdk_unpack("data_descriptions", data, version)
    assert used == len(data) - 4
    got = [(bytes(d.sz_name).decode(), d.id_num, d.parent_id) for d in theirs.rigid_body_list]
    assert got == [("quad1", 1, -1), ("load", 7, -1)]
    marker = theirs.rigid_body_list[0].rb_marker_list[0]
    assert marker.active_label == 3
    assert marker.marker_name == ("quad1_1" if version[0] >= 4 else "")


def test_sdk_sample_misreads_40_its_own_bug():
    """natnetsdk reads a precision timestamp at 4.0 (PacketClient.cpp and our codec: 4.1 on),
    so it runs 8 bytes past our 4.0 frame's flags: its bug, documented, not copied."""
    data = encode_frame(sample_frame(), (4, 0, 0, 0))
    with pytest.raises(struct.error):
        sdk_unpack("mocap_data", data, (4, 0, 0, 0))
