"""Vicon receiver: real UDP over loopback (127.0.0.1, ephemeral ports) and the ordering rules."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import struct

import pytest

from mocap_input.receiver import ReceiverCounters, ViconReceiver
from mocap_input.vicon import encode_frame

LOOPBACK = "127.0.0.1"


class FakeClock:
    """Deterministic clock: 0.5, 1.0, 1.5, ... one tick per call."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self) -> float:
        self.calls += 1
        return 0.5 * self.calls


class Sink:
    def __init__(self) -> None:
        self.frames: list = []

    def __call__(self, t_s, frame) -> None:
        self.frames.append((t_s, frame))


def frame_bytes(n, *names, pos=(1.0, 2.0, 3.0)):
    return encode_frame(n, [(name, pos, (0.0, 0.0, 0.1)) for name in names])


async def wait_for(predicate, timeout_s=2.0):
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError("timed out waiting for the receiver")
        await asyncio.sleep(0.002)


@pytest.fixture
def sender():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    yield sock
    sock.close()


# ---------------------------------------------------------------- real sockets

async def test_frames_arrive_stamped_filtered_and_counted(sender):
    sink, clock = Sink(), FakeClock()
    rx = ViconReceiver(bodies=["quad1", "load"], on_frame=sink, clock=clock)
    host, port = await rx.start(host=LOOPBACK, port=0)
    try:
        assert host == LOOPBACK and port > 0
        sender.sendto(frame_bytes(100, "quad1", "load", "wand"), (host, port))
        sender.sendto(frame_bytes(101, "load", "quad1"), (host, port))
        await wait_for(lambda: len(sink.frames) == 2)
    finally:
        rx.close()
    (t0, f0), (t1, f1) = sink.frames
    assert (t0, t1) == (0.5, 1.0)  # the injected clock, once per datagram
    assert (f0.frame_number, f1.frame_number) == (100, 101)
    assert set(f0.bodies) == {"quad1", "load"}  # "wand" filtered out
    assert f0.bodies["load"].position_m == pytest.approx((1.0, 2.0, 3.0))
    assert rx.counters == ReceiverCounters(received=2, decoded=2, delivered=2, unknown_bodies=1)
    assert rx.unknown_body_names == {"wand"}
    assert not rx.running


async def test_garbage_is_counted_and_dropped_and_reception_continues(sender):
    sink = Sink()
    rx = ViconReceiver(bodies=["quad1"], on_frame=sink, clock=FakeClock())
    _, port = await rx.start(host=LOOPBACK, port=0)
    nan_frame = bytearray(frame_bytes(5, "quad1"))
    nan_frame[5 + 27:5 + 35] = struct.pack("<d", math.nan)  # x translation
    garbage = [
        b"",
        b"\x01\x02",
        os.urandom(300),
        frame_bytes(5, "quad1")[:-10],  # truncated
        bytes(nan_frame),
        b"\0" * 2000,  # oversized
        b"\x05\x00\x00\x00\x01\x07\x48\x00" + b"\0" * 72,  # unknown item id 7
    ]
    try:
        for junk in garbage:
            sender.sendto(junk, (LOOPBACK, port))
        sender.sendto(frame_bytes(6, "quad1"), (LOOPBACK, port))
        await wait_for(lambda: rx.counters.received == len(garbage) + 1)
    finally:
        rx.close()
    assert rx.counters.malformed == len(garbage)
    assert rx.counters.decoded == 1
    assert [f.frame_number for _, f in sink.frames] == [6]


async def test_source_filter_rejects_other_senders(sender):
    # Only 127.0.0.1 is used: a filter naming a TEST-NET address rejects it.
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink, allowed_sources={"192.0.2.1"})
    _, port = await rx.start(host=LOOPBACK, port=0)
    try:
        sender.sendto(frame_bytes(1, "quad1"), (LOOPBACK, port))
        await wait_for(lambda: rx.counters.received == 1)
    finally:
        rx.close()
    assert rx.counters.rejected_source == 1
    assert rx.counters.decoded == 0 and sink.frames == []


@pytest.mark.parametrize("allowed", [{"127.0.0.1"}, {"localhost"}, {"::ffff:127.0.0.1"}])
async def test_source_filter_accepts_allowed_sender_by_ip_or_name(sender, allowed):
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink, allowed_sources=allowed)
    _, port = await rx.start(host=LOOPBACK, port=0)
    try:
        sender.sendto(frame_bytes(1, "quad1"), (LOOPBACK, port))
        await wait_for(lambda: rx.counters.received == 1)
    finally:
        rx.close()
    assert rx.counters.rejected_source == 0
    assert len(sink.frames) == 1


async def test_out_of_order_and_duplicates_dropped_over_udp(sender):
    sink = Sink()
    rx = ViconReceiver(bodies=["q"], on_frame=sink)
    _, port = await rx.start(host=LOOPBACK, port=0)
    try:
        for n in (10, 11, 11, 9, 12):
            sender.sendto(frame_bytes(n, "q"), (LOOPBACK, port))
        await wait_for(lambda: rx.counters.received == 5)
    finally:
        rx.close()
    assert [f.frame_number for _, f in sink.frames] == [10, 11, 12]
    assert rx.counters.out_of_order == 2


async def test_callback_exception_is_counted_not_fatal(sender):
    seen = []

    def on_frame(t_s, frame):
        seen.append(frame.frame_number)
        if frame.frame_number == 1:
            raise RuntimeError("consumer bug")

    rx = ViconReceiver(bodies=None, on_frame=on_frame)
    _, port = await rx.start(host=LOOPBACK, port=0)
    try:
        sender.sendto(frame_bytes(1, "q"), (LOOPBACK, port))
        sender.sendto(frame_bytes(2, "q"), (LOOPBACK, port))
        await wait_for(lambda: len(seen) == 2)
    finally:
        rx.close()
    assert rx.counters.callback_errors == 1 and rx.counters.delivered == 2


async def test_start_twice_raises_and_close_is_idempotent():
    rx = ViconReceiver(bodies=None, on_frame=Sink())
    await rx.start(host=LOOPBACK, port=0)
    with pytest.raises(RuntimeError):
        await rx.start(host=LOOPBACK, port=0)
    rx.close()
    rx.close()
    assert not rx.running


async def test_async_context_manager_closes():
    async with ViconReceiver(bodies=None, on_frame=Sink()) as rx:
        await rx.start(host=LOOPBACK, port=0)
        assert rx.running
    assert not rx.running


# ---------------------------------------------------------------- ordering rules (no socket)

def feed(rx, *datagrams, addr=(LOOPBACK, 51001)):
    for d in datagrams:
        rx.datagram_received(d, addr)


def test_split_frame_continuations_pass_repeats_do_not():
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink, clock=FakeClock())
    feed(rx, frame_bytes(20, "a", "b"), frame_bytes(20, "c"), frame_bytes(20, "b"),
         frame_bytes(21, "a"))
    got = [(f.frame_number, sorted(f.bodies)) for _, f in sink.frames]
    assert got == [(20, ["a", "b"]), (20, ["c"]), (21, ["a"])]
    assert rx.counters.out_of_order == 1


def test_frame_number_wraps_at_2_pow_32():
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink)
    feed(rx, frame_bytes(2**32 - 2, "a"), frame_bytes(2**32 - 1, "a"), frame_bytes(0, "a"),
         frame_bytes(1, "a"), frame_bytes(2**32 - 1, "a"))
    assert [f.frame_number for _, f in sink.frames] == [2**32 - 2, 2**32 - 1, 0, 1]
    assert rx.counters.out_of_order == 1 and rx.counters.restarts == 0


def test_large_jump_back_is_a_tracker_restart_small_one_is_dropped():
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink, restart_gap_frames=1000)
    feed(rx, frame_bytes(50_000, "a"), frame_bytes(49_001, "a"),  # 999 back: stale, dropped
         frame_bytes(3, "a"), frame_bytes(4, "a"))  # 49 997 back: restart
    assert [f.frame_number for _, f in sink.frames] == [50_000, 3, 4]
    assert rx.counters.out_of_order == 1 and rx.counters.restarts == 1


def test_datagram_with_only_unknown_bodies_is_not_delivered_but_orders():
    sink = Sink()
    rx = ViconReceiver(bodies=["q"], on_frame=sink)
    feed(rx, frame_bytes(5, "other"), frame_bytes(4, "q"), frame_bytes(6, "q"))
    assert [f.frame_number for _, f in sink.frames] == [6]
    assert rx.counters.unknown_bodies == 1 and rx.counters.out_of_order == 1


def test_invisible_bodies_are_delivered_with_visible_false():
    sink = Sink()
    rx = ViconReceiver(bodies=["q"], on_frame=sink)
    feed(rx, encode_frame(1, [("q", None, None)]))
    assert sink.frames[0][1].bodies["q"].visible is False


def test_unknown_names_kept_are_bounded():
    rx = ViconReceiver(bodies=["q"], on_frame=Sink())
    for n in range(20):
        feed(rx, encode_frame(n, [(f"n{n}_{i}", (1, 1, 1), (0, 0, 0)) for i in range(10)]))
    assert rx.counters.unknown_bodies == 200
    assert len(rx.unknown_body_names) == 64


def test_ipv6_mapped_sender_matches_ipv4_filter():
    sink = Sink()
    rx = ViconReceiver(bodies=None, on_frame=sink, allowed_sources=["10.0.0.5"])
    feed(rx, frame_bytes(1, "a"), addr=("::ffff:10.0.0.5", 51001, 0, 0))
    feed(rx, frame_bytes(2, "a"), addr=("10.0.0.6", 51001))
    assert [f.frame_number for _, f in sink.frames] == [1]
    assert rx.counters.rejected_source == 1


def test_bad_restart_gap_rejected():
    with pytest.raises(ValueError):
        ViconReceiver(bodies=None, on_frame=Sink(), restart_gap_frames=0)


async def test_end_to_end_udp_to_estimator(sender):
    """The wiring of the package docstring: on_frame=est.add_frame."""
    from mocap_input.estimator import MocapEstimator

    class FrameClock:  # 50 Hz stamps, one per datagram
        def __init__(self):
            self.k = -1

        def __call__(self):
            self.k += 1
            return self.k * 0.02

    est = MocapEstimator(["quad1", "load"])
    rx = ViconReceiver(bodies=est.body_names, on_frame=est.add_frame, clock=FrameClock())
    _, port = await rx.start(host=LOOPBACK, port=0)
    try:
        for k in range(30):  # quad1 flies at 0.5 m/s in x; load not seen
            sender.sendto(encode_frame(k, [("quad1", (0.5 * k * 0.02, 0.0, 1.0), (0, 0, 0)),
                                           ("load", None, None)]), (LOOPBACK, port))
            await asyncio.sleep(0.001)  # paced like Tracker: the receive buffer is small
        await wait_for(lambda: rx.counters.delivered == 30)
    finally:
        rx.close()
    e = est.estimate("quad1", 29 * 0.02)
    assert e.samples == 30 and not e.stale
    assert e.velocity_m_s[0] == pytest.approx(0.5, abs=1e-6)
    assert est.estimate("load", 29 * 0.02).samples == 0  # invisible poses are not fused
