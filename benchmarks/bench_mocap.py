"""Cost of the mocap path per 50 Hz frame with 9 bodies: decode, receive, filter, query;
Vicon UDP Object Stream and NatNet 4.1 (rigid bodies only, and with Motive's markers) side by
side.

    .venv/bin/python benchmarks/bench_mocap.py
"""

from __future__ import annotations

import math
import time

from mocap_input import natnet as nn
from mocap_input.estimator import MocapEstimator
from mocap_input.natnet_receiver import NatNetReceiver
from mocap_input.receiver import ViconReceiver
from mocap_input.sender_pin import SenderPin
from mocap_input.vicon import decode_frame, encode_frame

N_BODIES = 9
RATE_HZ = 50.0


def per_call_us(fn, n: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    names = [f"quad{i}" for i in range(N_BODIES - 1)] + ["load"]
    bodies = [(name, (0.1 * i, -0.2 * i, 1.0 + 0.01 * i), (0.01, -0.02, 0.3 * i))
              for i, name in enumerate(names)]
    data = encode_frame(1, bodies)

    decode_us = per_call_us(lambda: decode_frame(data), 20000)
    encode_us = per_call_us(lambda: encode_frame(1, bodies), 20000)

    frames = [encode_frame(k, bodies) for k in range(20001)]
    rx = ViconReceiver(bodies=names, on_frame=lambda t, f: None, clock=time.monotonic)
    it = iter(frames)
    receive_us = per_call_us(lambda: rx.datagram_received(next(it), ("127.0.0.1", 51001)),
                             20000)

    # as in a flight: the sender pinned, a second sender's datagrams dropped before decoding
    clock = iter(0.001 * k for k in range(100000)).__next__
    pin = SenderPin(names, settle_s=0.01)
    rx_pin = ViconReceiver(bodies=names, on_frame=lambda t, f: None, clock=clock,
                           sender_pin=pin)
    it = iter(frames)
    for _ in range(20):
        rx_pin.datagram_received(next(it), ("127.0.0.1", 51001))
    assert pin.pinned is not None
    pinned_us = per_call_us(lambda: rx_pin.datagram_received(next(it), ("127.0.0.1", 51001)),
                            10000)
    other_us = per_call_us(lambda: rx_pin.datagram_received(frames[0], ("127.0.0.2", 51001)),
                           10000)

    est = MocapEstimator(names)
    frame = decode_frame(data)
    state = {"t": 0.0}

    def fuse_frame() -> None:
        state["t"] += 0.02
        est.add_frame(state["t"], frame)

    fuse_us = per_call_us(fuse_frame, 20000)
    t_now = state["t"] + 0.005
    query_us = per_call_us(lambda: [est.estimate(n, t_now) for n in names], 20000)
    rel_us = per_call_us(lambda: [est.relative(n, "load", t_now) for n in names[:-1]], 20000)

    total_us = receive_us + fuse_us + query_us + rel_us

    # NatNet: the same bodies as rigid bodies; Motive also streams each body's markers
    # (a marker set of 4 per body, and the labeled markers), which the decoder has to walk
    rbs = tuple(nn.RigidBody(i + 1, p, (1.0, 0.0, 0.0, 0.0)) for i, (_, p, _) in
                enumerate(bodies))
    nat = nn.encode_frame(nn.NatNetFrame(1, rbs))
    markers = nn.NatNetFrame(
        1, rbs, marker_sets=tuple((n, ((0.1, 0.0, 0.0),) * 4) for n in names),
        labeled_markers=tuple(nn.LabeledMarker((i + 1) << 16 | k, (0.1, 0.0, 0.0))
                              for i in range(N_BODIES) for k in range(4)))
    nat_markers = nn.encode_frame(markers)
    nat_decode_us = per_call_us(lambda: nn.decode_packet(nat), 20000)
    nat_markers_us = per_call_us(lambda: nn.decode_packet(nat_markers), 20000)
    nat_encode_us = per_call_us(lambda: nn.encode_frame(nn.NatNetFrame(1, rbs)), 20000)
    nrx = NatNetReceiver(names, lambda t, f: None, clock=time.monotonic, multicast_group=None)
    server = ("127.0.0.1", 1510)
    nrx._packet(nn.encode_server_info(nn.ServerInfo()), server, "command")
    nrx._packet(nn.encode_model_definitions(nn.ModelDefinitions(tuple(
        nn.RigidBodyDescription(n, i + 1) for i, n in enumerate(names)))), server, "command")
    assert nrx.ready
    nframes = [nn.encode_frame(nn.NatNetFrame(k, rbs)) for k in range(20001)]
    it = iter(nframes)
    nat_receive_us = per_call_us(lambda: nrx._packet(next(it), server, "data"), 20000)
    assert nrx.counters.delivered >= 20000
    nat_total_us = nat_receive_us + fuse_us + query_us + rel_us
    print(f"datagram {len(data)} bytes, {N_BODIES} bodies")
    print(f"encode_frame                 {encode_us:8.1f} us")
    print(f"decode_frame                 {decode_us:8.1f} us")
    print(f"receiver.datagram_received   {receive_us:8.1f} us (decode + checks, no socket)")
    print(f"  ... pinned sender          {pinned_us:8.1f} us")
    print(f"  ... another sender, dropped{other_us:8.1f} us")
    print(f"estimator.add_frame          {fuse_us:8.1f} us ({fuse_us / N_BODIES:.1f} us/body)")
    print(f"estimate x {N_BODIES}                 {query_us:8.1f} us")
    print(f"relative x {N_BODIES - 1}                 {rel_us:8.1f} us")
    print(f"per frame                    {total_us:8.1f} us -> "
          f"{total_us * RATE_HZ / 1e4:.2f} % of one core at {RATE_HZ:.0f} Hz")
    print()
    print(f"NatNet 4.1 frame {len(nat)} bytes ({len(nat_markers)} with 4 markers a body), "
          f"{N_BODIES} rigid bodies")
    print(f"{'':29s}{'Vicon':>8s}  {'NatNet':>8s}")
    print(f"{'encode':29s}{encode_us:8.1f}  {nat_encode_us:8.1f} us")
    print(f"{'decode':29s}{decode_us:8.1f}  {nat_decode_us:8.1f} us")
    print(f"{'decode, with the markers':29s}{'':8s}  {nat_markers_us:8.1f} us")
    print(f"{'receive (decode + checks)':29s}{receive_us:8.1f}  {nat_receive_us:8.1f} us "
          f"(NatNet: + id -> name, Y-up -> ENU)")
    print(f"{'per frame, with the filter':29s}{total_us:8.1f}  {nat_total_us:8.1f} us -> "
          f"{nat_total_us * RATE_HZ / 1e4:.2f} % of one core at {RATE_HZ:.0f} Hz (NatNet)")
    assert math.isfinite(total_us) and math.isfinite(nat_total_us)


if __name__ == "__main__":
    main()
