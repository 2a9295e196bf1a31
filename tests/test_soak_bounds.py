"""Long flights: what a running plant, estimator and flight app keep does not grow with flight
time, and what is kept for the end-of-flight report costs a few bytes a tick. Each structure is
driven for a simulated hour (no clock, no sockets) and the bytes it holds (all it refers to
included) are compared with those after the first minute.

What was found growing, and what it does now:
- the plant's real-time slip statistics: every tick's lateness in a list emptied only by the
  status line (off under `offboard fly --sitl`): 59 MB a simulated hour; now two fixed
  histograms;
- the mocap stream's run-time occlusion windows (control port `occlude`): kept forever; now
  forgotten once over, at most 64 open;
- the MCAP writer's per-chunk index: 2.1 MB an hour per writer (foxglove-sdk's, native
  memory), 1.4 MB with mcap's Python writer (a dataclass a chunk); now its encoded record,
  0.4 MB;
- the flight log's queue (the loop -> its writer thread): bounded in bytes, a disk that takes
  nothing for an hour leaves it at its bound, the drops counted per topic;
- the report of a flight (`fly --report`, `offboard report`): every parsed message held,
  about 10 kB a tick (GBs for an hour); now streamed into the trace's numbers;
- the trace itself (kept on purpose: the report needs it): ~1 kB a sample, now 0.3 kB;
- the link's telemetry: MAVSDK's asyncio subscriptions queue every value, unbounded while the
  loop stalls; now the newest value and one pending delivery per topic.
Checked and bounded already: the vehicle protocol (events, vision record, peers), the Vicon
receiver and sender pin, the estimator, the app's loop health window, the runner's events.

benchmarks/bench_soak.py measures the same on the real processes (RSS over 30 minutes).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import random
import sys
import tracemalloc
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mocap_input.estimator import MocapEstimator
from mocap_input.receiver import ViconReceiver
from mocap_input.vicon import encode_frame
from offboard.analysis.flightlog import read_log
from offboard.analysis.metrics import TraceRecorder
from sitl_plant.mavlink_protocol import MODE_OFFBOARD, VehicleProtocol
from sitl_plant.mocap_stream import MocapConfig, MocapStreamer
from sitl_plant.server import LatenessHistogram, SlipStats

pytestmark = pytest.mark.timeout(300)

HOUR_S = 3600.0
MINUTE_S = 60.0
# Bytes a structure may gain between its first minute and the end of the hour: a float that
# became an int, a counter past 2**30; far below one byte per tick.
SLACK_BYTES = 4 * 1024


def deep_size(*roots) -> int:
    """Bytes held by `roots` and everything they reach (classes, modules and functions
    excepted: those are shared code, not state)."""
    seen = set()
    todo = list(roots)
    total = 0
    while todo:
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, _SHARED):
            continue
        seen.add(id(obj))
        total += sys.getsizeof(obj)
        todo.extend(gc.get_referents(obj))
    return total


_SHARED = (type, types.ModuleType, types.FunctionType, types.BuiltinFunctionType,
           types.CodeType, logging.Logger)


def drive(step, dt_s: float, *roots, t_end_s: float = HOUR_S, t_mark_s: float = MINUTE_S):
    """Call step(t) every dt_s up to t_end_s; returns the bytes `roots` hold after the first
    minute and at the end, and the number of steps."""
    k_mark = int(round(t_mark_s / dt_s))
    held_at_mark = None
    n = 0
    for k in range(int(round(t_end_s / dt_s))):
        step(k * dt_s)
        n += 1
        if k == k_mark:
            held_at_mark = deep_size(*roots)
    return held_at_mark, deep_size(*roots), n


def _lateness(rng: random.Random) -> float:
    """Tick lateness as the plant sees it on a busy machine: tens of microseconds, now and
    then a millisecond or more."""
    if rng.random() < 0.001:
        return rng.uniform(1e-3, 8e-3)
    return rng.expovariate(1.0 / 40e-6)


def test_slip_statistics_stay_fixed_for_an_hour_of_2ms_ticks_without_status_lines():
    """`offboard fly --sitl` runs the plant with status lines off: nothing ever takes the
    window, and 1.8 million ticks still fit in what the first minute held."""
    stats = SlipStats()
    rng = random.Random(16)

    def tick(t):
        stats.add(_lateness(rng))

    held_minute, held_end, n = drive(tick, 0.002, stats)
    assert n == 1_800_000 and stats.count == n
    assert held_end - held_minute < SLACK_BYTES, (held_minute, held_end)
    # the figures are still right: exponential with a 40 us mean has its median at 27.7 us
    s = stats.summary()
    assert s["ticks"] == n
    assert 0.02 <= s["p50_ms"] <= 0.04
    assert 0.15 <= s["p99_ms"] <= 0.3  # 99 % of the exponential: 184 us, and the spikes
    assert 1.0 < s["max_ms"] <= 8.0
    # the window, never taken, covers the hour; taking it starts a new one
    w = stats.take_window()
    assert w["ticks"] == n
    assert stats.take_window()["ticks"] == 0
    assert stats.count == n


def test_slip_window_with_status_lines_every_10s_covers_only_its_interval():
    stats = SlipStats()
    rng = random.Random(7)
    ticks, p50 = set(), []

    def tick(t):
        stats.add(_lateness(rng))
        if t > 0 and abs(t / 10.0 - round(t / 10.0)) < 1e-9:
            w = stats.take_window()
            ticks.add(w["ticks"])
            p50.append(w["p50_ms"])

    held_minute, held_end, n = drive(tick, 0.002, stats)
    assert held_end - held_minute < SLACK_BYTES
    assert len(p50) == 359 and ticks == {5001, 5000}  # the first one has tick 0 too
    assert 0.01 <= min(p50) and max(p50) <= 0.05


def test_lateness_histogram_percentiles_and_the_overflow_bin():
    h = LatenessHistogram()
    for late in (0.0, 15e-6, 15e-6, 35e-6, 2.0):  # 2 s: past the last bin
        h.add(late)
    assert h.percentile_s(20) == pytest.approx(1e-5)  # the first bin's upper edge
    assert h.percentile_s(60) == pytest.approx(2e-5)
    assert h.percentile_s(80) == pytest.approx(4e-5)
    assert h.percentile_s(100) == pytest.approx(1.0)  # the last bin's edge (1 s), not 2 s
    assert h.max_s == 2.0 and h.bins_used == 4
    h.add(0.0505)  # 1 ms bins past 10 ms
    assert h.percentile_s(80) == pytest.approx(0.051)  # 5th of 6
    assert LatenessHistogram().percentile_s(99) == 0.0


@dataclass
class _Body:
    position_m: tuple
    q_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)
    velocity_m_s: tuple = (0.0, 0.0, 0.0)
    omega_rad_s: tuple = (0.0, 0.0, 0.0)
    on_ground: bool = False


@dataclass
class _State:
    vehicles: tuple
    load_position_m: tuple


def _hover_state(t: float) -> _State:
    s = 0.1 * math.sin(0.5 * t)
    return _State((_Body((-0.5 + s, 0.0, 2.0)), _Body((0.5 + s, 0.0, 2.0))), (s, 0.0, 1.0))


def test_mocap_stream_with_occlusions_every_20s_for_an_hour_keeps_its_size():
    """The control port's `occlude` is asked every 20 s (as a soak's pokes are): windows over
    are forgotten, the latency queue holds what is in flight only."""
    cfg = MocapConfig(rate_hz=50.0, latency_s=0.02, drop_probability=0.01, seed=3)
    m = MocapStreamer(cfg, ["q1", "q2"], "load")
    sizes = []

    def tick(t):
        if t > 0 and abs(t / 20.0 - round(t / 20.0)) < 1e-9:
            m.occlude("load" if round(t / 20.0) % 2 else "q1", t, t + 0.5)
            sizes.append((m.runtime_occlusions, m.status()["queued"]))
        m.update(t, _hover_state(t))

    held_minute, held_end, n = drive(tick, 0.02, m)
    assert held_end - held_minute < SLACK_BYTES, (held_minute, held_end)
    assert max(occl for occl, _ in sizes) == 1  # the previous one is over when the next comes
    assert max(q for _, q in sizes) <= 2  # 20 ms of latency at 50 Hz: one frame, two at most
    st = m.status()
    assert n - 10 <= st["frames"] <= n  # float phase: a capture may slip to the next tick
    assert st["sent"] + st["dropped"] + st["queued"] == st["frames"]
    # 0.5 s at 50 Hz is 25 frames (24 when the float phase puts one just outside), one body,
    # in each of the 179 windows
    assert 179 * 24 <= st["occluded_bodies"] <= 179 * 25


def test_mocap_stream_refuses_too_many_open_occlusions():
    m = MocapStreamer(MocapConfig(), ["q1"], "load")
    for k in range(m.MAX_RUNTIME_OCCLUSIONS):
        m.occlude("q1", 0.0, 100.0 + k)
    with pytest.raises(ValueError, match="occlusion windows already open"):
        m.occlude("q1", 1.0, 2.0)
    m.occlude("q1", 1000.0, 1001.0)  # all others over by then: forgotten, room again
    assert m.runtime_occlusions == 1


def test_vehicle_protocol_in_offboard_for_an_hour_keeps_its_size():
    """A vehicle flown in OFFBOARD with setpoints and vision (here at 10 Hz) and a ground
    station heartbeat, its telemetry timers run as the plant's tick does: counters move,
    nothing accumulates."""
    gcs = mavlink.MAVLink(None, 245, 190)
    seq = [0]

    def frame(msg) -> bytes:
        buf = msg.pack(gcs)
        seq[0] = (seq[0] + 1) % 256
        gcs.seq = seq[0]
        return buf

    p = VehicleProtocol(0)
    air = _Body((0.0, 0.0, 2.0))
    p.start_hovering(0.0, air, 0.5)
    p.drain_events()

    def tick(t):
        if round(t / 0.1) % 10 == 0:
            p.handle_datagram(t, frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), air)
        p.handle_datagram(t, frame(mavlink.MAVLink_set_attitude_target_message(
            int(t * 1e3) & 0xFFFFFFFF, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)), air)
        p.handle_datagram(t, frame(mavlink.MAVLink_odometry_message(
            int(t * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 0.0, 0.0,
            -2.0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 0, [math.nan] * 21, [math.nan] * 21, 0,
            mavlink.MAV_ESTIMATOR_TYPE_VISION)), air)
        if t == 2.0:  # vision fused for a second: OFFBOARD as a ground station asks for it
            p.handle_datagram(t, frame(mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 129, MODE_OFFBOARD[0], MODE_OFFBOARD[1],
                0, 0, 0, 0)), air)
        p.update(t, air)
        p.drain_events()  # as the server does every tick

    held_minute, held_end, n = drive(tick, 0.1, p)
    assert held_end - held_minute < SLACK_BYTES, (held_minute, held_end)
    assert p.mode == MODE_OFFBOARD and p.armed and p.failsafe is None
    c = p.counters
    assert c["setpoints"] == n and c["vision_ok"] == n and c["garbage"] == 0


def test_estimator_and_vicon_receiver_for_an_hour_of_frames_keep_their_size():
    """The app's mocap side: every datagram decoded, filtered and estimated (here at 20 Hz),
    with strangers' objects in the stream and another source sending now and then."""
    est = MocapEstimator(["q1", "q2", "load"])
    rx = ViconReceiver(["q1", "q2", "load"], est.add_frame, clock=lambda: now[0],
                       allowed_sources=["127.0.0.1"])
    now = [0.0]
    frame_no = [0]

    def tick(t):
        now[0] = t
        st = _hover_state(t)
        bodies = [("q1", st.vehicles[0].position_m, (0.0, 0.0, 0.0)),
                  ("q2", st.vehicles[1].position_m, (0.0, 0.0, 0.0)),
                  ("load", st.load_position_m, (0.0, 0.0, 0.0)),
                  (f"wand{frame_no[0] % 3000}", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))]
        frame_no[0] += 1
        data = encode_frame(frame_no[0], bodies)
        src = "127.0.0.1" if frame_no[0] % 100 else f"10.0.{frame_no[0] % 250}.7"
        rx.datagram_received(data, (src, 51001))
        for body in ("q1", "q2", "load"):
            est.estimate(body, t + 0.005)

    held_minute, held_end, n = drive(tick, 0.05, est, rx)
    assert held_end - held_minute < SLACK_BYTES, (held_minute, held_end)
    c = rx.counters
    assert c.delivered == n - n // 100 and c.rejected_source == n // 100
    e = est.estimate("load", HOUR_S)
    assert not e.stale and e.samples == n - n // 100


# ------------------------------------------------------------------------ reports of long flights
def test_trace_recorder_keeps_an_hour_of_two_vehicles_in_8_bytes_a_number():
    """The Trace behind the end-of-flight report is kept for the whole flight (the report
    needs it); what an hour of it costs is bounded: 36 numbers a 50 Hz sample for two
    vehicles, about 52 MB an hour (a list of per-sample tuples of arrays took ~1 kB a sample)."""
    rec = TraceRecorder(2)
    veh = np.array([[-0.5, 0.0, 2.0], [0.5, 0.0, 2.0]])

    def tick(t):
        load = np.array([0.1 * math.sin(t), 0.0, 1.0])
        rec.add(t, load, (0.0, 0.0, 1.0), load - veh, veh * 0 + (0.0, 0.0, -1.0), (0.11, 0.1),
                veh, veh, int(t // 600), True, False)

    held_minute, held_end, n = drive(tick, 0.02, rec)
    assert len(rec) == n == 180_000
    numbers = n * (10 + 13 * 2)
    assert rec.nbytes == 8 * numbers
    assert held_end <= 1.15 * 8 * numbers  # the buffer's own over-allocation, nothing a sample
    tr = rec.trace()
    assert tr.rho_m.shape == (2, n, 3) and tr.tension_n.shape == (2, n)
    assert tr.segment[-1] == 5 and tr.swing_on.all() and not tr.load_on_floor.any()
    assert tr.load_m[-1, 0] == pytest.approx(0.1 * math.sin((n - 1) * 0.02))


def _write_flight(path, truth_path, n_ticks: int) -> None:
    """A two-vehicle `offboard fly --sitl` pair of logs: /tick at 50 Hz, the plant's /truth
    at 50 Hz stamped with plant time and mission time (mission time 0 at plant t = 2 s)."""
    from offboard.analysis.flightlog import FlightLog

    with FlightLog(str(path)) as log, FlightLog(str(truth_path)) as truth:
        log.write("/mission", 0.0, {"name": "soak", "vehicles": ["q1", "q2"], "text": "..."})
        for k in range(n_ticks):
            t = 0.02 * k
            x = 0.1 * math.sin(t)
            vs = [{"setpoint": [0.0, 0.0, 0.0, 0.5], "ref_m": [s * 0.5, 0.0, 2.0],
                   "rho_ref_m": [-s * 0.5, 0.0, -0.87], "est_m": [s * 0.5 + 0.001, 0.0, 2.0],
                   "est_v_m_s": [0.0, 0.0, 0.0]} for s in (-1, 1)]
            log.write("/tick", t, {"task": "soak", "kind": "hold", "segment": 1,
                                   "task_index": 1, "progress": 0.5, "swing_on": True,
                                   "swing_requested": True, "load_on_floor": False,
                                   "load_ref_m": [0.0, 0.0, 1.13], "load_est_m": [x, 0.0, 1.13],
                                   "load_stale": False, "vehicles": vs,
                                   "loop": {"late_ms": 0.1, "overruns": 0}})
            truth.write("/truth", t + 2.0, {
                "load_m": [x, 0.0, 1.13], "load_v_m_s": [0.0, 0.0, 0.0], "load_on_ground": False,
                "tension_n": [0.125, 0.125], "cable_taut": [True, True], "mission_t_s": t,
                "vehicles": [{"p_m": [s * 0.5, 0.0, 2.0], "v_m_s": [0.0, 0.0, 0.0],
                              "q": [1.0, 0.0, 0.0, 0.0], "on_ground": False, "armed": True,
                              "mode": "OFFBOARD"} for s in (-1, 1)]})
            if k % 1000 == 500:
                truth.write("/event", t + 2.0, {"t_s": t + 2.0, "kind": "disturbance",
                                                "body": "load", "impulse_n_s": [0.01, 0, 0],
                                                "mission_t_s": t})


def test_report_of_a_flight_reads_its_logs_in_under_2_kb_a_tick(tmp_path):
    """The end-of-flight report (`offboard fly --report`, `offboard report`) streams the flight
    log and the plant's truth log: at its peak it holds the numbers of the trace and their
    temporaries, about 1 kB a tick, where holding every parsed message took about 10 kB (an
    hour's flight: 2.4 GB)."""
    import mcap.stream_reader  # noqa: F401 - imported by the reader: not the reader's cost

    from offboard.analysis.logtrace import load_log

    log, truth = tmp_path / "f.mcap", tmp_path / "f.mcap.truth.mcap"
    n = 6000  # two minutes
    _write_flight(log, truth, n)
    tracemalloc.start()
    try:
        c = load_log(str(log), truth_path=str(truth))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert c.source == "truth" and len(c.trace.t_s) == n
    assert peak / n < 2000, f"{peak / n:.0f} bytes a tick"
    # the numbers are the plant's (truth), the references the app's
    k = 4321
    assert c.trace.load_m[k, 0] == pytest.approx(0.1 * math.sin(0.02 * k))
    assert c.trace.vehicle_m[:, k, 0] == pytest.approx([-0.5, 0.5])
    assert c.trace.tension_n[:, k] == pytest.approx([0.125, 0.125])
    assert c.trace.rho_ref_m[0, k] == pytest.approx([0.5, 0.0, -0.87])
    assert [d.t_s for d in c.disturbances] == pytest.approx([0.02 * k for k in range(500, n, 1000)])


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_flight_log_writer_memory_for_an_hour_of_ticks(tmp_path):
    """The MCAP writer (measured as the Python heap it holds, tracemalloc: the process's
    resident memory also counts what the allocator keeps of freed records) keeps an index entry per
    chunk for the summary, and a chunk is closed every flush_interval_s: an hour of 50 Hz
    ticks and 1 Hz status (3600 chunks) costs under 1.0 MB of Python heap (foxglove-sdk's writer: 2.1 MB with a chunk every
    0.5 s and message indexes; mcap's, a dataclass a chunk: 2.0 MB; packed: 0.4 MB)."""
    from offboard.analysis.flightlog import FlightLog

    payload = {"task": "soak", "kind": "hold", "segment": 1, "swing_on": True,
               "load_ref_m": [0.0, 0.0, 1.13], "load_est_m": [0.01, 0.0, 1.13],
               "vehicles": [{"setpoint": [0.01, 0.02, 0.0, 0.5], "ref_m": [0.5, 0.0, 2.0],
                             "rho_ref_m": [-0.5, 0.0, -0.87], "est_m": [0.5, 0.0, 2.0]}] * 2,
               "loop": {"late_ms": 0.1, "overruns": 0}}
    import tracemalloc

    rss = {}
    tracemalloc.start()
    # an hour's 3600 chunks (one a second of mission time) from a tenth of its ticks: a chunk
    # every 0.1 s of mission time, what each chunk leaves behind is the same
    with FlightLog(str(tmp_path / "hour.mcap"), flush_interval_s=0.1) as log:
        for k in range(18_000):
            t = 0.02 * k
            payload["load_est_m"][0] = 1e-3 * (k % 997)
            log.write("/tick", t, payload)
            if k % 50 == 0:
                log.write("/status", t, {"ticks": k})
            if k % 300 == 0:  # paced as a flight is, so the queue holds no backlog, which
                log.wait_written(60.0)  # would count as growth
            if k == 600:
                rss["minute"] = tracemalloc.get_traced_memory()[0] / 1e6
        log.wait_written(60.0)
        rss["hour"] = tracemalloc.get_traced_memory()[0] / 1e6
    tracemalloc.stop()
    print(f"flight log writer: {rss['hour'] - rss['minute']:.2f} MB for an hour of chunks")
    assert rss["hour"] - rss["minute"] < 1.0, rss
    n = sum(1 for topic, _t, _m in read_log(str(tmp_path / "hour.mcap")) if topic == "/tick")
    assert n == 18_000


def test_log_queue_with_a_disk_that_takes_nothing_for_an_hour_stays_at_its_bound():
    """The flight log's queue between the loop and the writer thread, its writer stalled for
    the whole hour: a two-vehicle flight's records (/tick at 50 Hz, the scene and the series
    at 5 Hz, /status at 1 Hz) go in, nothing comes out; it holds its byte bound, drops the
    oldest scene records first and counts every drop."""
    from offboard.analysis.flightlog import RECORD_OVERHEAD_B, RecordQueue

    q = RecordQueue(max_bytes=1 << 20)  # 16 MB in flight; the structure is the same
    tick, scene = b"t" * 900, b"s" * 600
    n = {"put": 0}

    def step(t):
        q.put(("/tick", 0, t, tick), len(tick) + RECORD_OVERHEAD_B, True)
        n["put"] += 1
        if round(t / 0.02) % 10 == 0:
            for topic in ("/scene", "/tf", "/swing", "/health"):
                q.put((topic, 0, t, scene), len(scene) + RECORD_OVERHEAD_B, False)
                n["put"] += 1
        if round(t / 0.02) % 50 == 0:
            q.put(("/status", 0, t, tick), len(tick) + RECORD_OVERHEAD_B, True)
            n["put"] += 1
        assert q.bytes <= q.max_bytes

    held_minute, held_end, steps = drive(step, 0.02, q)
    assert held_end - held_minute < SLACK_BYTES + 2 * len(tick), (held_minute, held_end)
    assert held_end < 1.5 * q.max_bytes  # the records' bytes and their tuples, nothing else
    assert len(q) + sum(q.dropped.values()) == n["put"]  # every record queued or counted
    # the scene went first: what is left is ticks and status, the newest ones
    left = q.take()
    assert {r[0] for r in left} == {"/tick", "/status"}
    assert left[-1][2] == pytest.approx((steps - 1) * 0.02)
    assert q.dropped["/scene"] == steps // 10 and q.dropped_essential > 0


def test_link_telemetry_waits_one_value_per_topic_while_the_loop_is_stalled():
    """MAVSDK calls the link's telemetry callbacks on its own thread; while the event loop is
    stalled (a busy machine, a long tick) values keep coming. MAVSDK's asyncio wrapper queues
    every one (unbounded); the link keeps the newest and one pending delivery per topic."""
    import asyncio
    import threading

    from offboard.flight.link import VehicleLink

    link = VehicleLink("q1", "udpin://127.0.0.1:0", logging.getLogger("test.link"))
    loop = asyncio.new_event_loop()
    try:
        seen = []
        on_value = link._latest(loop, "position", lambda v, now: seen.append(v))
        # an hour of 50 Hz positions arriving while the loop does not run
        t = threading.Thread(target=lambda: [on_value(k) for k in range(180_000)])
        t.start()
        t.join()
        assert len(loop._ready) == 1  # one delivery scheduled, not 180 000
        loop.run_until_complete(asyncio.sleep(0))
        assert seen == [179_999] and link.telemetry_coalesced == 179_999
        on_value(-1)  # the next value is delivered again
        loop.run_until_complete(asyncio.sleep(0))
        assert seen == [179_999, -1]
    finally:
        loop.close()


def _bench_soak():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_soak.py"
    spec = importlib.util.spec_from_file_location("bench_soak", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_soak_tells_the_machines_stalls_from_the_apps_own_overruns(tmp_path):
    bench = _bench_soak()
    t0 = 1000.0
    tick_t = np.array([1.00, 2.00, 3.00, 4.00])
    late_ms = np.array([0.3, 45.0, 30.0, 25.0])  # three overruns (> 20 ms)
    stalls = [(t0 + 1.96, t0 + 2.01),   # covers tick 2's lateness: the machine's
              (t0 + 2.93, t0 + 2.95),   # ended 20 ms before tick 3's deadline: its cluster
              (t0 + 3.50, t0 + 3.60)]   # nowhere near tick 4: that one is the app's
    assert bench.attribute_overruns(tick_t, late_ms, 0.02, t0, stalls) == (3, 1, 1)
    assert bench.attribute_overruns(tick_t, late_ms, 0.02, t0, []) == (3, 0, 0)
    # the watcher writes "start end" lines of CLOCK_MONOTONIC seconds
    f = tmp_path / "stalls.txt"
    f.write_text("1001.960000 1002.010000\n1002.930000 1002.950000\n1003.500000 1003.600000\n")
    assert bench.read_stalls(f) == stalls
    assert bench.read_stalls(tmp_path / "none.txt") == []
