"""Packets a real Motive 2.1 (NatNet 3.0) sent, recorded by others (tests/data/natnet/README.md):
decoded by our codec and replayed through `NatNetReceiver` over loopback, every value checked
against the recording's own source: OptiTrack's SampleClient's console dump of the same session
and the python_natnet project's test expectations, never against our decoder."""

from __future__ import annotations

import asyncio
import re
import socket
from pathlib import Path

import pytest

from mocap_input import natnet as nn
from mocap_input.natnet_receiver import NatNetReceiver
from pcapng_reader import read_udp
from test_plant_e2e_helpers import free_udp_ports

DATA = Path(__file__).parent / "data" / "natnet"
V30 = (3, 0, 0, 0)
LOOPBACK = "127.0.0.1"


def recorded():
    return read_udp(DATA / "traffic.pcapng")


def recorded_frames():
    return [d.payload for d in recorded() if nn.message_id(d.payload) == nn.NAT_FRAMEOFDATA]


def sample_client_dump():
    """The SampleClient's printout per frame: {frame id: {"timestamp", "rb", "labeled",
    "other"}} with the numbers as the strings it printed (%.2f)."""
    frames, cur = {}, None
    for line in (DATA / "SampleClient_output.txt").read_text().splitlines():
        if m := re.match(r"FrameID : (\d+)", line):
            cur = frames.setdefault(int(m[1]), {"labeled": [], "other": [], "rb": []})
        elif cur is None:
            continue
        elif m := re.match(r"Timestamp : (\S+)", line):
            cur["timestamp"] = m[1]
        elif m := re.match(r"Rigid Body \[ID=(\d+)\s+Error=(\S+)\s+Valid=(\d)\]", line):
            cur["rb"].append({"id": int(m[1]), "error": m[2], "valid": m[3] == "1"})
        elif cur["rb"] and "pose" not in cur["rb"][-1] and re.match(r"\s+-?\d", line):
            cur["rb"][-1]["pose"] = line.split()
        elif m := re.match(r"Other Marker \d+ : (.*)", line):
            cur["other"].append(m[1].split())
        elif m := re.match(r"Labeled Marker \[ModelID=(\d+), MarkerID=(\d+), Occluded=(\d), "
                           r"PCSolved=(\d), ModelSolved=(\d)\] \[size=(\S+)\] \[pos=(\S+)\]",
                           line):
            cur["labeled"].append((int(m[1]), int(m[2]), m[3] == "1", m[4] == "1",
                                   m[5] == "1", m[6], m[7].split(",")))
    return frames


def f2(x: float) -> str:
    return f"{x:.2f}"  # C's %3.2f of the same double


def printed(x: float, text: str) -> bool:
    """x is what the SampleClient printed as ``text`` (%.2f; MSVC rounds an exact tie such as
    1356.125 away from zero, Python to even, so a tie may print either way)."""
    return f2(x) == text or (abs(x - float(text)) <= 0.005 + 1e-9)


# ---------------------------------------------------------------- the codec on real bytes

def test_every_recorded_frame_decodes_and_matches_the_sample_client():
    dump = sample_client_dump()
    frames = [nn.decode_packet(p, V30) for p in recorded_frames()]
    assert len(frames) == 518 and len(dump) == 251
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(162734, 162734 + 518))  # none lost, none misread
    compared = 0
    for f in frames:
        want = dump.get(f.frame_number)
        if want is None:  # the dump stops after 251 frames; the capture goes on
            continue
        assert printed(f.timestamp_s, want["timestamp"])
        assert [(b.id, f2(b.marker_error_m), b.tracking_valid) for b in f.rigid_bodies] == [
            (r["id"], r["error"], r["valid"]) for r in want["rb"]]
        for b, r in zip(f.rigid_bodies, want["rb"]):
            w, x, y, z = b.q_wxyz
            assert [f2(v) for v in (*b.position_m, x, y, z, w)] == r["pose"]
        assert [[f2(v) for v in p] for p in f.unlabeled_markers] == want["other"]
        assert [(m.id >> 16, m.id & 0xFFFF, bool(m.params & 1), bool(m.params & 2),
                 bool(m.params & 4), f2(m.size_m), [f2(v) for v in m.position_m])
                for m in f.labeled_markers] == want["labeled"]
        compared += 1
    assert compared == 251


def test_recorded_frame_full_precision_as_python_natnet_expects():
    """tests/test_MocapFrameMessage.py of python_natnet (values "verified against
    SampleClient"), for the first frame of the session."""
    data = (DATA / "mocapframe_packet_v3.bin").read_bytes()
    assert data == recorded_frames()[0]
    f = nn.decode_packet(data, V30)
    assert f.frame_number == 162734 and not f.marker_sets and not f.skeletons
    (b,) = f.rigid_bodies
    assert b.id == 2 and b.tracking_valid
    assert b.position_m == pytest.approx((0.1744466, 1.4471314, -0.7343040))
    w, x, y, z = b.q_wxyz
    assert (x, y, z, w) == pytest.approx((-0.05459423, 0.5099482, 0.04370357, -0.8573577))
    assert b.marker_error_m == pytest.approx(0.0005152203)
    assert len(f.labeled_markers) == 6
    m0, m5 = f.labeled_markers[0], f.labeled_markers[5]
    assert (m0.id >> 16, m0.id & 0xFFFF, m0.params) == (2, 1, 10)
    assert m0.position_m == pytest.approx((0.1272162, 1.5050275, -0.8858284))
    assert m0.size_m == pytest.approx(0.02143982) and m0.residual_m == pytest.approx(0.0002074828)
    assert (m5.id >> 16, m5.id & 0xFFFF, m5.params) == (0, 50007, 18)
    assert m5.position_m == pytest.approx((0.1708117, 1.5076591, -0.8402346))
    assert f.other_items == 0 and (f.timecode, f.timecode_sub) == (0, 0)
    assert f.timestamp_s == pytest.approx(1356.117)
    assert (f.stamp_camera_mid_exposure, f.stamp_data_received, f.stamp_transmit) == (
        1416497730518, 1416497745808, 1416497748722)
    assert not f.recording and not f.tracked_models_changed
    # Motive's own latency, as the SampleClient printed it ("System latency : 5.50 ms"
    # is mid-exposure to transmit at the server's 3312787 Hz clock)
    assert f"{f.latency_s(3312787) * 1000:.2f}" == "5.50"


def test_recorded_occluded_frame_as_python_natnet_expects():
    """python_natnet's test_client_fills_in_occluded_markers: Motive 2.x ("solver replaces
    occlusion") does not stream an occluded marker as a labeled marker: marker 1 of body 7 is
    missing, and the body's marker set carries all 5 (that client rebuilds marker 1 from it)."""
    f = nn.decode_packet((DATA / "mocapframe_packet_occluded_v3.bin").read_bytes(), V30)
    assert f.frame_number == 269007
    assert [b.id for b in f.rigid_bodies] == [7]
    assert [(m.id >> 16, m.id & 0xFFFF) for m in f.labeled_markers] == [(7, 2), (7, 3), (7, 4),
                                                                         (7, 5)]
    assert [(name, len(pts)) for name, pts in f.marker_sets] == [("FakeTree", 5), ("all", 5)]


def test_recorded_model_definitions_server_info_and_requests():
    defs = nn.decode_packet((DATA / "modeldef_packet_v3.bin").read_bytes(), V30)
    (rb,) = defs.rigid_bodies
    assert (rb.name, rb.id, rb.parent_id, rb.offset_m) == ("RaceQuad", 2, -1, (0.0, 0.0, 0.0))
    assert [c for m in rb.markers for c in m[0]] == pytest.approx([
        0.16115899, 0.0350516, -0.0321813, -0.030819, 0.0397819, -0.0219901,
        0.18753099, -0.0333833, 0.148081, -0.0748715, 6.68607e-05, 0.0329233,
        -0.0580382, -0.0319419, -0.136807])
    assert [m[1] for m in rb.markers] == [0] * 5
    assert defs.marker_sets == (
        ("RaceQuad", ("Marker1", "Marker2", "Marker3", "Marker4", "Marker5")),
        ("all", ("RaceQuad_1", "RaceQuad_2", "RaceQuad_3", "RaceQuad_4", "RaceQuad_5")))
    info = nn.decode_packet((DATA / "serverinfo_packet_v3.bin").read_bytes())
    assert info == nn.ServerInfo("Motive", (2, 1, 0, 0), V30, 3312787, 1511, True,
                                 "239.255.42.99")
    connect = nn.decode_packet((DATA / "connect_packet_v3.bin").read_bytes())
    assert (connect.message_id, connect.text) == (nn.NAT_CONNECT, "NatNetLib")
    assert nn.decode_packet((DATA / "requestmodeldef_packet_v3.bin").read_bytes()) == \
        nn.Command(nn.NAT_REQUEST_MODELDEF, "")
    # the session's requests and Motive's answers, in order (SampleClient: "Mocap Framerate :
    # 120.00"; AnalogSamplesPerMocapFrame 0; TestRequest unrecognised)
    answers, request = {}, None
    for d in recorded():
        msg = nn.decode_packet(d.payload, V30)
        if isinstance(msg, nn.Command) and msg.message_id == nn.NAT_REQUEST:
            request = msg.text
        elif isinstance(msg, nn.Command) and msg.message_id in (nn.NAT_RESPONSE,
                                                                 nn.NAT_UNRECOGNIZED_REQUEST):
            answers[request] = (msg.message_id, nn.response_value(request, msg)
                                if msg.message_id == nn.NAT_RESPONSE else None)
    assert answers["FrameRate"] == (nn.NAT_RESPONSE, 120.0)
    assert answers["AnalogSamplesPerMocapFrame"] == (nn.NAT_RESPONSE, 0)
    assert answers["TestRequest"] == (nn.NAT_UNRECOGNIZED_REQUEST, None)
    assert "Mocap Framerate : 120.00" in (DATA / "SampleClient_output.txt").read_text()


# ---------------------------------------------------------------- replay through the receiver

class RecordedMotive(asyncio.DatagramProtocol):
    """Answers the receiver's requests with the recorded Motive's own packets."""

    def __init__(self):
        pkts = [d.payload for d in recorded()]
        by_id = {nn.message_id(p): p for p in reversed(pkts)}
        self.answers = {nn.NAT_CONNECT: by_id[nn.NAT_SERVERINFO],
                        nn.NAT_REQUEST_MODELDEF: by_id[nn.NAT_MODELDEF]}
        self.transport, self.client = None, None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        reply = self.answers.get(nn.message_id(data))
        if reply is not None:
            self.client = addr
            self.transport.sendto(reply, addr)


@pytest.mark.parametrize("multicast", [True, False])
async def test_replay_of_a_real_session_through_the_receiver(multicast):
    cmd_port, data_port = free_udp_ports(1), free_udp_ports(1)
    loop = asyncio.get_running_loop()
    motive = RecordedMotive()
    transport, _ = await loop.create_datagram_endpoint(lambda: motive,
                                                       local_addr=(LOOPBACK, cmd_port))
    got = []
    rx = NatNetReceiver(["RaceQuad"], lambda t, f: got.append(f), clock=loop.time,
                        server_host=LOOPBACK, command_port=cmd_port, data_port=data_port,
                        multicast_group=nn.DEFAULT_MULTICAST_GROUP if multicast else None,
                        local_interface=LOOPBACK, up_axis="y", retry_s=0.1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
    frames = recorded_frames()
    try:
        await rx.start()
        t0 = loop.time()
        while not rx.ready and loop.time() - t0 < 5.0:
            await asyncio.sleep(0.01)
        assert rx.ready and rx.protocol_version == V30 and rx.ids_by_name == {"RaceQuad": 2}
        dest = (nn.DEFAULT_MULTICAST_GROUP, data_port) if multicast else motive.client
        for i, data in enumerate(frames):  # the session's 518 frames, 8 per ms-ish burst
            (sender.sendto if multicast else transport.sendto)(data, dest)
            if i % 8 == 7:
                await asyncio.sleep(0.002)
        t1 = loop.time()
        while len(got) < len(frames) and loop.time() - t1 < 5.0:
            await asyncio.sleep(0.01)
    finally:
        rx.close()
        transport.close()
        sender.close()
    c = rx.counters
    assert (c.malformed, c.not_ready, c.out_of_order) == (0, 0, 0)
    assert len(got) == 518 and [f.frame_number for f in got] == list(range(162734, 163252))
    dump = sample_client_dump()
    for f in got:
        pose = f.bodies["RaceQuad"]
        assert pose.visible
        # back into Motive's Y-up world, as the SampleClient printed it
        p, (w, x, y, z) = nn.enu_to_stream("y", pose.position_m, pose.q_wxyz)
        if f.frame_number in dump:
            want = dump[f.frame_number]
            assert printed(f.timestamp_s, want["timestamp"])
            assert [f2(v) for v in (*p, x, y, z, w)] == want["rb"][0]["pose"]
    first = got[0].bodies["RaceQuad"]
    assert nn.enu_to_stream("y", first.position_m, first.q_wxyz)[0] == pytest.approx(
        (0.1744466, 1.4471314, -0.7343040))
    assert f"{got[0].latency_s * 1000:.2f}" == "5.50"  # the server info's 3312787 Hz clock


def test_our_requests_are_the_recorded_clients_where_it_matters():
    """The model-definition request is NatNetLib's, byte for byte (4 bytes, size 0); our connect
    is the SDK Python sample's (test_natnet_stream_commands), which Motive reads by its name."""
    assert nn.encode_request_modeldef() == (DATA / "requestmodeldef_packet_v3.bin").read_bytes()
    recorded_connect = nn.decode_packet((DATA / "connect_packet_v3.bin").read_bytes())
    ours = nn.decode_packet(nn.encode_connect())
    assert recorded_connect.payload[256:264] == bytes((3, 0, 0, 0, 3, 0, 0, 0))
    assert len(ours.payload) > len(recorded_connect.payload) == 264  # sSender + options
