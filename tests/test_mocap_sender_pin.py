"""The mocap sender pin: which sender's frames may steer the vehicles (pure, times passed in),
and the Vicon receiver using it over real loopback sockets."""

from __future__ import annotations

import asyncio
import socket

import pytest

from mocap_input.receiver import ViconReceiver
from mocap_input.sender_pin import SenderPin, Verdict
from mocap_input.vicon import encode_frame

BODIES = ("quad1", "load")
TRACKER = ("192.168.10.2", 50123)
OTHER = ("192.168.10.7", 40001)


def datagram(pin: SenderPin, t_s: float, sender, names=BODIES) -> Verdict:
    """What a receiver does with one datagram: screen, and offer it when asked."""
    v = pin.screen(t_s, *sender)
    if v is Verdict.ASK:
        v = pin.offer(t_s, *sender, names)
    return v


def stream(pin, sender, t0, t1, rate_hz=100.0, names=BODIES):
    out, k = [], 0
    while t0 + k / rate_hz < t1 - 1e-12:
        out.append(datagram(pin, t0 + k / rate_hz, sender, names))
        k += 1
    return out


def test_first_sender_is_pinned_after_the_settle_window_and_others_are_dropped():
    events = []
    pin = SenderPin(BODIES, settle_s=0.5, on_event=events.append)
    assert pin.state == "listening"
    held = stream(pin, TRACKER, 0.0, 0.5)
    assert set(held) == {Verdict.HOLD} and pin.state == "settling" and pin.pinned is None
    assert datagram(pin, 0.5, TRACKER) is Verdict.USE  # the window is over: one sender
    assert pin.pinned == TRACKER and pin.state == "pinned"
    assert [e.kind for e in events] == ["pinned"] and "192.168.10.2:50123" in events[0].text
    # another sender, well-formed frames of the same bodies: never used, reported once
    used = []
    for k in range(300):
        t = 0.6 + k * 0.01
        used.append(datagram(pin, t, TRACKER))
        assert datagram(pin, t + 0.001, OTHER) is Verdict.DROP
    assert set(used) == {Verdict.USE}
    assert pin.dropped == 300 and pin.dropped_by_sender == {"192.168.10.7:40001": 300}
    assert [e.kind for e in events] == ["pinned", "dropped"]
    assert "192.168.10.7:40001" in events[1].text and "192.168.10.2:50123" in events[1].text
    s = pin.summary()
    assert s["state"] == "pinned" and s["sender"] == "192.168.10.2:50123" and s["dropped"] == 300


def test_a_frame_without_the_missions_bodies_does_not_make_a_candidate():
    pin = SenderPin(BODIES, settle_s=0.5)
    for k in range(100):  # a Tracker streaming someone else's objects
        assert datagram(pin, k * 0.01, OTHER, names=("wand",)) is Verdict.HOLD
    assert pin.state == "listening"
    stream(pin, TRACKER, 1.0, 1.6)
    assert pin.pinned == TRACKER
    assert datagram(pin, 1.7, OTHER, names=("wand",)) is Verdict.DROP


def test_two_senders_at_start_is_a_conflict_that_names_both_and_uses_neither():
    events = []
    pin = SenderPin(BODIES, settle_s=0.5, on_event=events.append)
    verdicts = []
    for k in range(100):
        verdicts.append(datagram(pin, k * 0.01, TRACKER))
        verdicts.append(datagram(pin, k * 0.01 + 0.003, OTHER))
    assert Verdict.USE not in verdicts
    assert pin.state == "conflict" and pin.pinned is None
    assert set(pin.conflict) == {TRACKER, OTHER}
    (ev,) = [e for e in events if e.kind == "conflict"]
    assert "192.168.10.2:50123" in ev.text and "192.168.10.7:40001" in ev.text
    assert "mocap.allowed_sources" in ev.text and "[192.168.10.2]" in ev.text
    assert [e.kind for e in events] == ["conflict"]  # the senders are not reported again
    assert pin.summary()["conflict"] == ["192.168.10.2:50123", "192.168.10.7:40001"]


def test_two_ports_of_one_host_at_start_say_that_the_filter_cannot_tell_them_apart():
    pin = SenderPin(BODIES, settle_s=0.5)
    for k in range(80):
        datagram(pin, k * 0.01, ("127.0.0.1", 40000))
        datagram(pin, k * 0.01, ("127.0.0.1", 40001))
    assert pin.state == "conflict"
    assert "stop the one" in pin.events[-1].text


def test_a_stray_datagram_long_before_the_stream_is_forgotten():
    pin = SenderPin(BODIES, settle_s=0.5)
    assert datagram(pin, 0.0, OTHER) is Verdict.HOLD  # one datagram, then silence
    pin.update(0.7)  # window over, nobody heard within it: listen again
    assert pin.state == "listening"
    stream(pin, TRACKER, 3.0, 3.6)
    assert pin.pinned == TRACKER and not pin.conflict


def test_update_decides_the_pin_without_a_datagram():
    pin = SenderPin(BODIES, settle_s=0.5)
    stream(pin, TRACKER, 0.0, 0.3)
    pin.update(0.55)
    assert pin.pinned == TRACKER


def test_tracker_restarted_on_another_port_is_followed_only_after_the_pinned_port_is_quiet():
    pin = SenderPin(BODIES, settle_s=0.5, quiet_s=1.0)
    stream(pin, TRACKER, 0.0, 2.0)
    new_port = (TRACKER[0], 50999)
    # while the pinned port streams, the same host's other port is another sender
    assert datagram(pin, 1.995, new_port) is Verdict.DROP
    # the pinned port falls silent; 1 s later the new port is taken
    assert datagram(pin, 2.5, new_port) is Verdict.DROP
    assert datagram(pin, 3.0, new_port) is Verdict.USE
    assert pin.pinned == new_port and pin.events[-1].kind == "repinned"
    assert datagram(pin, 3.01, TRACKER) is Verdict.DROP  # the old port is now the other one
    # another host never takes over, however long the pinned sender is silent
    assert datagram(pin, 10.0, OTHER) is Verdict.DROP and pin.pinned == new_port


def test_allowed_sources_accept_only_those_hosts_from_the_start_and_pin_nothing():
    pin = SenderPin(BODIES, allowed_sources=["::ffff:192.168.10.2", "10.0.0.9"])
    assert pin.state == "allowed"
    assert datagram(pin, 0.0, TRACKER) is Verdict.USE  # no settle window
    assert datagram(pin, 0.0, ("10.0.0.9", 1)) is Verdict.USE
    assert datagram(pin, 0.01, OTHER) is Verdict.DROP
    assert pin.pinned is None and pin.dropped == 1
    assert pin.events[-1].kind == "dropped" and "allowed_sources" in pin.events[-1].text
    assert SenderPin(BODIES, allowed_sources=[]).screen(0.0, *TRACKER) is Verdict.DROP


def test_any_mode_uses_every_sender():
    pin = SenderPin(BODIES, pin_first=False)
    assert datagram(pin, 0.0, TRACKER) is datagram(pin, 0.0, OTHER) is Verdict.USE


def test_bad_arguments():
    with pytest.raises(ValueError, match="not an IP"):
        SenderPin(BODIES, allowed_sources=["tracker.lab"])
    with pytest.raises(ValueError):
        SenderPin(BODIES, settle_s=0.0)


def test_per_sender_bookkeeping_is_bounded():
    pin = SenderPin(BODIES, settle_s=0.5)
    stream(pin, TRACKER, 0.0, 0.6)
    for k in range(1000):
        datagram(pin, 1.0, (f"10.1.{k // 250}.{k % 250}", 9))
    assert pin.dropped == 1000
    assert len(pin.dropped_by_sender) == 64 and len(pin.events) <= 256


# ---------------------------------------------------------------- the Vicon receiver

async def test_vicon_receiver_pins_the_first_loopback_sender_and_drops_127_0_0_2():
    """Real sockets: the plant-like sender on 127.0.0.1 is pinned, a second one on 127.0.0.2
    sending the same bodies a metre away is dropped and counted; only the first's poses are
    delivered."""
    frames = []
    pin = SenderPin(BODIES, settle_s=0.2)
    rx = ViconReceiver(list(BODIES), lambda t, f: frames.append(f), sender_pin=pin)
    _, port = await rx.start(host="0.0.0.0", port=0)
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.2", 0))
    b_port = b.getsockname()[1]
    try:
        for k in range(60):  # 0.3 s at 200 Hz: pinned after 0.2 s
            a.sendto(encode_frame(k, [(n, (0.0, 0.0, 1.0), (0, 0, 0)) for n in BODIES]),
                     ("127.0.0.1", port))
            await asyncio.sleep(0.005)
        assert pin.pinned == a.getsockname()
        for k in range(60, 100):
            a.sendto(encode_frame(k, [(n, (0.0, 0.0, 1.0), (0, 0, 0)) for n in BODIES]),
                     ("127.0.0.1", port))
            b.sendto(encode_frame(k + 1, [(n, (1.0, 0.0, 1.0), (0, 0, 0)) for n in BODIES]),
                     ("127.0.0.1", port))
            await asyncio.sleep(0.005)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 2.0
        while rx.counters.received < 140 and loop.time() < deadline:
            await asyncio.sleep(0.01)
    finally:
        rx.close()
        a.close()
        b.close()
    c = rx.counters
    assert c.received == 140
    assert c.rejected_source == 40 and pin.dropped == 40
    assert pin.dropped_by_sender == {f"127.0.0.2:{b_port}": 40}
    assert c.held + c.delivered == 100 and c.held > 0
    assert all(f.bodies["load"].position_m[0] == 0.0 for f in frames)
    assert [e.kind for e in pin.events] == ["pinned", "dropped"]
