"""The plant's Motive stand-in answers real clients' requests (pure: no sockets): the bytes are
the ones OptiTrack's own client (`natnetsdk` 4.1.1, its NatNetClient.send_request) writes, and
the recorded NatNetLib 3.0 session's requests (tests/data/natnet/traffic.pcapng)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from natnetsdk.NatNetClient import NatNetClient

from mocap_input import natnet as nn
from pcapng_reader import read_udp
from sitl_plant.natnet_stream import NatNetConfig, NatNetStreamer

DATA = Path(__file__).parent / "data" / "natnet"
CLIENT = ("127.0.0.1", 40000)


class _Capture:
    """Stands in for a socket: keeps what natnetsdk would have sent."""

    def __init__(self):
        self.sent: list[bytes] = []

    def sendto(self, data, address):
        self.sent.append(bytes(data))
        return len(data)


def sdk_bytes(command: int, text: str = "") -> bytes:
    cap = _Capture()
    NatNetClient().send_request(cap, command, text, ("127.0.0.1", 1510))
    return cap.sent[0]


def streamer(multicast=False, version=(4, 1, 0, 0)):
    return NatNetStreamer(NatNetConfig(multicast=multicast, protocol_version=version),
                          ["quad1"], "load")


def test_natnetsdk_requests_are_the_bytes_the_issue_names():
    assert len(sdk_bytes(NatNetClient.NAT_CONNECT)) == 275
    assert sdk_bytes(NatNetClient.NAT_KEEPALIVE) == struct.pack("<HH", 10, 0) + b"\0"
    assert sdk_bytes(NatNetClient.NAT_REQUEST_MODELDEF) == struct.pack("<HH", 4, 0) + b"\0"
    # our connect is the SDK sample's, byte for byte, when asking for the sample's 4.1
    assert nn.encode_connect((4, 1, 0, 0)) == sdk_bytes(NatNetClient.NAT_CONNECT)


def test_natnetsdk_unicast_client_kept_while_it_keeps_alive():
    s = streamer()
    replies = s.handle_command(0.0, sdk_bytes(NatNetClient.NAT_CONNECT), CLIENT)
    assert isinstance(nn.decode_packet(replies[0][0]), nn.ServerInfo)
    (defs, dest), = s.handle_command(0.1, sdk_bytes(NatNetClient.NAT_REQUEST_MODELDEF), CLIENT)
    assert dest == CLIENT
    assert nn.decode_packet(defs, (4, 1)).ids_by_name() == {"quad1": 1, "load": 2}
    # natnetsdk keeps alive after every packet on its command socket; 30 s of it at 1 Hz
    for t in range(1, 31):
        assert s.handle_command(float(t), sdk_bytes(NatNetClient.NAT_KEEPALIVE), CLIENT) == []
        assert s.destinations(t + 0.5) == [CLIENT]
    assert s.commands["malformed"] == 0 and s.commands["keepalive"] == 30
    # silent for longer than the timeout: dropped (the plant's 10 s, as before)
    assert s.destinations(30.0 + 10.5) == []


def test_requests_answered_as_the_recorded_motive_answers():
    s = streamer(version=(3, 0, 0, 0))
    s.handle_command(0.0, nn.encode_connect(), CLIENT)
    (fr, _), = s.handle_command(0.1, sdk_bytes(NatNetClient.NAT_REQUEST, "FrameRate"), CLIENT)
    assert nn.response_value("FrameRate", nn.decode_packet(fr)) == 50.0
    assert len(fr) == 8  # a bare float32, as Motive 2.1 sent it (see below)
    (an, _), = s.handle_command(0.1, sdk_bytes(NatNetClient.NAT_REQUEST,
                                               "AnalogSamplesPerMocapFrame"), CLIENT)
    assert nn.response_value("AnalogSamplesPerMocapFrame", nn.decode_packet(an)) == 0
    (bs, _), = s.handle_command(0.1, sdk_bytes(NatNetClient.NAT_REQUEST, "Bitstream"), CLIENT)
    assert nn.decode_packet(bs).text == "Bitstream,3.0.0.0"
    (un, _), = s.handle_command(0.1, sdk_bytes(NatNetClient.NAT_REQUEST, "TestRequest"), CLIENT)
    assert nn.message_id(un) == nn.NAT_UNRECOGNIZED_REQUEST
    # the recorded session: what NatNetLib 3.0 asked and Motive 2.1 answered, the same shapes
    rec = [d.payload for d in read_udp(DATA / "traffic.pcapng")]
    fr_rec = [p for p in rec if p[:2] == b"\x03\x00" and len(p) == 8]
    assert struct.unpack("<f", fr_rec[0][4:])[0] == 120.0 and len(fr_rec) == 2
    assert nn.message_id(rec[rec.index(b"\x02\x00\x0c\x00TestRequest\x00") + 1]) == 100


def test_recorded_natnetlib_requests_answered():
    """Every request the recorded NatNetLib 3.0 client sent reaches the plant as a request it
    reads (connect, model definitions, clock-sync echoes): none is malformed."""
    s = streamer(version=(3, 0, 0, 0))
    asked = [d for d in read_udp(DATA / "traffic.pcapng") if d.dst[1] == 1510]
    assert len(asked) == 16
    echo = []
    for i, d in enumerate(asked):
        for reply, _ in s.handle_command(0.01 * i, d.payload, CLIENT):
            msg = nn.decode_packet(reply, (3, 0, 0, 0))
            if getattr(msg, "message_id", None) == nn.NAT_ECHORESPONSE:
                echo.append((d.payload[4:12], msg.payload))
    assert s.commands["malformed"] == 0
    assert s.commands["connect"] == 2 and s.commands["modeldef"] == 1  # discovery + connect
    assert len(echo) == 9 and all(p[:8] == stamp and len(p) == 16 for stamp, p in echo)


@pytest.mark.parametrize("version", [(3, 0, 0, 0), (3, 1, 0, 0), (4, 0, 0, 0), (4, 1, 0, 0)])
def test_plant_frames_end_as_motive_frames_do(version):
    class _State:
        vehicles = [type("V", (), {"position_m": (1.0, 2.0, 3.0),
                                   "q_wxyz": (1.0, 0.0, 0.0, 0.0)})()]
        load_position_m = (1.0, 2.0, 2.0)

    s = NatNetStreamer(NatNetConfig(protocol_version=version), ["quad1"], "load")
    packets = s.update(0.0, _State()) + s.update(0.1, _State())
    assert packets
    for data in packets:
        size = struct.unpack_from("<H", data, 2)[0]
        assert size == len(data) - 4 and data[-4:] == b"\0\0\0\0"  # the end-of-data tag
        f = nn.decode_packet(data, version)
        assert f.rigid_bodies[0].position_m == pytest.approx((1.0, 3.0, -2.0))  # Y up
