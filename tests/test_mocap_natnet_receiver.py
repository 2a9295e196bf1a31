"""NatNet receiver against the plant's Motive-like stream: handshake, model definitions, frames
over loopback (unicast and multicast, free ports), the Y-up/Z-up mapping, untracked bodies
going stale, asset changes, malformed packets counted and dropped."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
from types import SimpleNamespace

import pytest

from mocap_input import natnet as nn
from mocap_input.estimator import MocapEstimator
from mocap_input.natnet_receiver import MocapFrame, NatNetReceiver
from mocap_input.sender_pin import SenderPin
from sitl_plant.mocap_stream import Occlusion
from sitl_plant.natnet_stream import NatNetConfig, NatNetStreamer
from test_plant_e2e_helpers import free_udp_ports

LOOPBACK = "127.0.0.1"
NAMES = ["quad1", "quad2"]
BODIES = NAMES + ["load"]
SERVER = ("127.0.0.1", 1510)  # where direct-drive packets "come from"


def state_at(t):
    """Two vehicles on a circle (yawing with it) and a load swinging below them."""
    vehicles = []
    for k in range(2):
        a = 0.8 * t + math.pi * k
        yaw = a + math.pi / 2
        vehicles.append(SimpleNamespace(
            position_m=(math.cos(a), math.sin(a), 1.5 + 0.1 * math.sin(2 * t)),
            q_wxyz=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))))
    return SimpleNamespace(vehicles=vehicles,
                           load_position_m=(0.3 * math.sin(3 * t), 0.2, 0.8 + 0.05 * t))


class Sink:
    def __init__(self):
        self.frames: list[tuple[float, MocapFrame]] = []

    def __call__(self, t_s, frame):
        self.frames.append((t_s, frame))


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


# ---------------------------------------------------------------- direct drive (no sockets)

def handshake(rx: NatNetReceiver, streamer: NatNetStreamer):
    """Feed the receiver the server's answers to connect and model-definition requests."""
    for request in (nn.encode_connect(), nn.encode_request_modeldef()):
        for reply, _ in streamer.handle_command(0.0, request, ("127.0.0.1", 5555)):
            rx._packet(reply, SERVER, "command")


def stream(rx, streamer, clock, t0, t1, rate_hz=50.0, state=state_at, extra=None):
    t = t0
    while t < t1 - 1e-9:
        for data in streamer.update(t, state(t)):
            clock.t = t
            rx._packet(data, SERVER, "command")
            if extra is not None:
                extra(t)
        t += 1.0 / rate_hz / 2


def make(up_axis="y", **cfg):
    clock = Clock()
    streamer = NatNetStreamer(NatNetConfig(up_axis=up_axis, multicast=False, **cfg),
                              NAMES, "load")
    est = MocapEstimator(BODIES)
    rx = NatNetReceiver(BODIES, est.add_frame, clock=clock, up_axis=up_axis,
                        multicast_group=None)
    handshake(rx, streamer)
    return clock, streamer, est, rx


def test_frames_are_mapped_by_name_into_enu():
    clock, streamer, est, rx = make()
    sink = Sink()
    rx._on_frame = sink
    assert rx.ready and rx.ids_by_name == {"quad1": 1, "quad2": 2, "load": 3}
    assert rx.protocol_version == (4, 1, 0, 0)
    stream(rx, streamer, clock, 0.0, 1.0)
    assert rx.counters.delivered == len(sink.frames) == 50
    t, f = sink.frames[-1]
    truth = state_at(t)
    assert set(f.bodies) == set(BODIES)
    for name, v in zip(NAMES, truth.vehicles):
        assert f.bodies[name].position_m == pytest.approx(v.position_m, abs=1e-6)
        assert f.bodies[name].q_wxyz == pytest.approx(v.q_wxyz, abs=1e-6)
    assert f.bodies["load"].position_m == pytest.approx(truth.load_position_m, abs=1e-6)
    numbers = [fr.frame_number for _, fr in sink.frames]
    assert numbers == list(range(numbers[0], numbers[0] + 50))
    assert f.timestamp_s == pytest.approx(t)


@pytest.mark.parametrize("latency_s", [0.0, 0.012])
def test_motive_latency_field(latency_s):
    clock, streamer, est, rx = make(latency_s=latency_s)
    sink = Sink()
    rx._on_frame = sink
    stream(rx, streamer, clock, 0.0, 0.5)
    assert sink.frames
    lat = sink.frames[-1][1].latency_s
    assert lat == pytest.approx(latency_s, abs=1e-6)
    # arrival (the driver steps at 100 Hz) is the first step at or after capture + latency
    age = sink.frames[-1][0] - sink.frames[-1][1].timestamp_s
    assert latency_s - 1e-9 <= age < latency_s + 0.01


def test_same_motion_y_up_and_z_up_gives_the_same_estimate():
    results = {}
    for axis in ("y", "z"):
        clock, streamer, est, rx = make(axis, noise_position_m=0.001, seed=4)
        wire = []
        streamer_update = streamer.update

        def spy(t, s, _u=streamer_update, _w=wire):
            out = _u(t, s)
            _w.extend(out)
            return out
        streamer.update = spy
        samples = []
        stream(rx, streamer, clock, 0.0, 3.0,
               extra=lambda t, e=est, out=samples: out.append(
                   (e.estimate("quad1", t), e.estimate("load", t))))
        first = nn.decode_packet(wire[-1]).rigid_bodies[0].position_m
        results[axis] = (samples, first)
    (ys, y_wire), (zs, z_wire) = results["y"], results["z"]
    # on the wire they differ: Y-up puts the height in the second coordinate
    truth = state_at(3.0 - 0.01).vehicles[0].position_m
    assert y_wire[1] == pytest.approx(truth[2], abs=0.02) and z_wire[2] == pytest.approx(
        truth[2], abs=0.02)
    assert abs(y_wire[1] - z_wire[1]) > 0.5
    assert len(ys) == len(zs) > 100
    for (qy, ly), (qz, lz) in zip(ys, zs):
        assert qy.position_m == pytest.approx(qz.position_m, abs=1e-5)
        assert qy.velocity_m_s == pytest.approx(qz.velocity_m_s, abs=1e-3)
        assert qy.q_wxyz == pytest.approx(qz.q_wxyz, abs=1e-6)
        assert ly.position_m == pytest.approx(lz.position_m, abs=1e-5)
    # and the estimate is the true motion (z up): height and velocity of the circle
    e = ys[-1][0]
    t = 3.0 - 0.01
    v = state_at(t).vehicles[0]
    assert e.position_m == pytest.approx(v.position_m, abs=0.01)
    assert math.hypot(*e.velocity_m_s[:2]) == pytest.approx(0.8, abs=0.1)


def test_untracked_and_missing_bodies_go_stale_like_an_occluded_vicon_body():
    clock, streamer, est, rx = make(occlusions=(Occlusion("load", 1.0, 2.0),))
    stream(rx, streamer, clock, 0.0, 1.0)
    assert not est.estimate("load", 1.0).stale
    stream(rx, streamer, clock, 1.0, 1.3)
    e = est.estimate("load", 1.3)
    assert e.stale and e.age_s > 0.1
    assert not est.estimate("quad1", 1.3).stale
    assert rx.counters.untracked >= 10
    with pytest.raises(Exception, match="stale"):
        est.relative("quad1", "load", 1.3)
    stream(rx, streamer, clock, 1.3, 2.5)
    assert not est.estimate("load", 2.5).stale  # tracked again
    # a body missing from the frames altogether: stale too
    rx._names_by_id.pop(rx.ids_by_name["quad2"])
    stream(rx, streamer, clock, 2.5, 2.8)
    assert est.estimate("quad2", 2.8).stale and not est.estimate("quad1", 2.8).stale


def test_asset_change_rerequests_the_definitions_and_waits_for_them():
    clock, streamer, est, rx = make()
    sink = Sink()
    rx._on_frame = sink
    stream(rx, streamer, clock, 0.0, 0.5)
    requests = rx.counters.model_requests
    n = len(sink.frames)
    streamer.reassign_ids(100)
    stream(rx, streamer, clock, 0.5, 0.7)
    assert rx.counters.model_requests == requests + 1  # the flag's rising edge, once
    assert len(sink.frames) == n and rx.counters.not_ready >= 10  # no frame with stale ids
    for reply, _ in streamer.handle_command(0.7, nn.encode_request_modeldef(), ("h", 1)):
        rx._packet(reply, SERVER, "command")
    assert rx.ids_by_name == {"quad1": 100, "quad2": 101, "load": 102}
    stream(rx, streamer, clock, 0.7, 1.0)
    t, f = sink.frames[-1]
    assert len(sink.frames) > n + 10 and set(f.bodies) == set(BODIES)
    assert f.bodies["quad2"].position_m == pytest.approx(state_at(t).vehicles[1].position_m,
                                                         abs=1e-6)


def test_malformed_packets_are_counted_and_dropped_and_frames_go_on():
    clock, streamer, est, rx = make()
    sink = Sink()
    rx._on_frame = sink
    good = []
    bad = [
        b"\x07\x00",                                          # truncated header
        struct.pack("<HH", 7, 10) + b"\0" * 10,               # truncated frame
        struct.pack("<HH", 99, 1) + b"\0",                    # unknown message id
        struct.pack("<HH", 7, 40) + struct.pack("<i", 1) + struct.pack("<ii", 0, 0) * 2
        + struct.pack("<ii", 10**6, 100) + b"\0" * 4,         # absurd rigid body count
        struct.pack("<HH", 5, 8) + struct.pack("<ii", 10**6, 1),  # absurd model defs
    ]

    def inject(t):
        if len(good) < len(bad):
            rx._packet(bad[len(good)], SERVER, "command")
            good.append(t)
    stream(rx, streamer, clock, 0.0, 1.0, extra=inject)
    assert rx.counters.malformed == len(bad)
    assert rx.counters.delivered == len(sink.frames) == 50
    assert rx.ids_by_name == {"quad1": 1, "quad2": 2, "load": 3}  # the bad defs changed nothing


def test_frames_before_the_handshake_are_not_used():
    clock = Clock()
    streamer = NatNetStreamer(NatNetConfig(multicast=False), NAMES, "load")
    sink = Sink()
    rx = NatNetReceiver(BODIES, sink, clock=clock, multicast_group=None)
    stream(rx, streamer, clock, 0.0, 0.2)
    assert rx.counters.not_ready == 10 and not sink.frames
    handshake(rx, streamer)
    stream(rx, streamer, clock, 0.2, 0.4)
    assert len(sink.frames) == 10


def test_other_senders_are_dropped():
    clock, streamer, est, rx = make()
    rx.pin = SenderPin(BODIES, ["10.0.0.9"])
    sink = Sink()
    rx._on_frame = sink
    stream(rx, streamer, clock, 0.0, 0.2)
    assert rx.counters.rejected_source == 10 and not sink.frames
    # a command packet from a host other than the server is dropped too
    rx._packet(nn.encode_server_info(nn.ServerInfo(protocol_version=(3, 0, 0, 0))),
               ("10.1.1.1", 1510), "command")
    assert rx.counters.foreign_commands == 1 and rx.protocol_version == (4, 1, 0, 0)


# ---------------------------------------------------------------- over loopback

class FakeMotive(asyncio.DatagramProtocol):
    """The plant's NatNet streamer served on real sockets by the test's event loop."""

    def __init__(self, streamer, clock):
        self.streamer, self.clock = streamer, clock
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        for reply, dest in self.streamer.handle_command(self.clock(), data, addr):
            self.transport.sendto(reply, dest)


async def serve(streamer, cmd_port, seconds, loop_clock):
    loop = asyncio.get_running_loop()
    motive = FakeMotive(streamer, loop_clock)
    transport, _ = await loop.create_datagram_endpoint(lambda: motive,
                                                       local_addr=(LOOPBACK, cmd_port))
    data_sock = None
    if streamer.config.multicast:
        data_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        data_sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                             socket.inet_aton(LOOPBACK))
        data_sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    try:
        t_end = loop_clock() + seconds
        while loop_clock() < t_end:
            t = loop_clock()
            for data in streamer.update(t, state_at(t)):
                for dest in streamer.destinations(t):
                    (data_sock.sendto if data_sock else transport.sendto)(data, dest)
            await asyncio.sleep(0.004)
    finally:
        transport.close()
        if data_sock:
            data_sock.close()


@pytest.mark.parametrize("multicast", [False, True])
async def test_loopback_handshake_and_frames(multicast):
    cmd_port, data_port = free_udp_ports(1), free_udp_ports(1)
    loop = asyncio.get_running_loop()
    streamer = NatNetStreamer(NatNetConfig(multicast=multicast, port=data_port,
                                           command_port=cmd_port), NAMES, "load")
    sink = Sink()
    rx = NatNetReceiver(BODIES, sink, clock=loop.time, server_host=LOOPBACK,
                        command_port=cmd_port, data_port=data_port,
                        multicast_group=nn.DEFAULT_MULTICAST_GROUP if multicast else None,
                        local_interface=LOOPBACK, retry_s=0.2, keepalive_s=0.2)
    server = asyncio.create_task(serve(streamer, cmd_port, 2.0, loop.time))
    await asyncio.sleep(0.05)
    addrs = await rx.start()
    assert (addrs["data"] is not None) == multicast
    await asyncio.sleep(1.5)
    # asset change over the wire: the receiver asks again by itself
    before = rx.counters.model_requests
    streamer.reassign_ids(50)
    await asyncio.sleep(0.3)
    rx.close()
    await server
    c = rx.counters
    assert rx.server_info is not None and rx.server_info.clock_frequency_hz == 10_000_000
    assert c.connect_requests >= 1 and c.malformed == 0
    assert c.model_requests > before and rx.ids_by_name == {"quad1": 50, "quad2": 51, "load": 52}
    assert c.delivered >= 40  # ~1.7 s at 50 Hz, with margin for a busy machine
    t, f = sink.frames[-1]
    assert set(f.bodies) == set(BODIES)
    truth = state_at(f.timestamp_s)
    assert f.bodies["quad1"].position_m == pytest.approx(truth.vehicles[0].position_m,
                                                         abs=1e-5)
    if not multicast:
        assert c.keepalives >= 3 and streamer.commands["keepalive"] >= 3
