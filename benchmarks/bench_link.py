"""VehicleLink setpoint latency: send_attitude call time and call-to-receive at the vehicle.

The vehicle runs in a child process so it does not share the GIL with the link: the pymavlink
stand-in of the tests (tests/test_link_standin.py), and/or the sitl-plant server (receive time
taken where its protocol handles the message, i.e. after its select loop). Receive times are
``time.monotonic()`` in the child, on Linux the same clock as in this process. Each setpoint carries a unique
thrust value, so every call is matched to its first arrival (MAVSDK's 20 Hz resends repeat it).

Cases (50 Hz on an absolute schedule, the application's rate):
  direct        send_attitude with the default path (blocking plugin call on the loop thread)
  direct+busy   the same while a param read of an unknown name (~3 s each, back to back), an
                arm command and 8 blocking jobs on the default executor are in flight
  executor      send_attitude through a dedicated 1-thread ThreadPoolExecutor
  executor+busy the same, busy
  vision        send_vision_pose call time (ODOMETRY), 50 Hz
Process CPU = CPU time of this process (loop + MAVSDK's threads) over wall time, busy work
included in the busy cases.

    .venv/bin/python benchmarks/bench_link.py [--seconds 10] [--vehicle standin|plant|both]
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import logging
import multiprocessing as mp
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

from offboard.core.control import AttitudeSetpoint  # noqa: E402
from offboard.flight.link import LinkError, VehicleLink  # noqa: E402
from test_link_standin import StandInVehicle, free_udp_port  # noqa: E402

PERIOD_S = 0.02


def _standin_main(port: int, conn) -> None:
    sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]
    v = StandInVehicle(port).start()
    conn.send("ready")
    while True:
        msg = conn.recv()
        if msg == "stop":
            break
        if msg == "dump":
            with v._lock:
                conn.send([(s.t_s, s.thrust) for s in v.setpoints])
    v.stop()


def _plant_main(port: int, conn) -> None:
    """The sitl-plant server (one vehicle, no mocap), with SET_ATTITUDE_TARGET arrivals
    timestamped where its protocol handles them (a wrapper in this child process only)."""
    import threading

    sys.path[:0] = [ROOT]
    from pymavlink.dialects.v20 import common as mavlink

    from sitl_plant.mavlink_protocol import ProtocolConfig, VehicleProtocol
    from sitl_plant.plant_setup import paper_setup
    from sitl_plant.server import PlantServer, ServerConfig

    arrivals: list[tuple[float, float]] = []
    handle = VehicleProtocol.handle

    def timed_handle(self, t_s, msg, state=None):
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            arrivals.append((time.monotonic(), float(msg.thrust)))
        return handle(self, t_s, msg, state)

    VehicleProtocol.handle = timed_handle
    server = PlantServer(paper_setup(1), ServerConfig(
        local_base_port=0, remote_base_port=port, control_port=0, mocap=None,
        status_interval_s=0.0,
        # the link's latency, not the arming order: no mocap here to fuse
        protocol=ProtocolConfig(px4_arming_checks=False)))

    def serve_pipe() -> None:
        while True:
            msg = conn.recv()
            if msg == "stop":
                server.stop()
                return
            if msg == "dump":
                conn.send(list(arrivals))

    threading.Thread(target=serve_pipe, daemon=True).start()
    conn.send("ready")
    server.run()


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100.0 * (len(xs) - 1))))]


async def _busy(link: VehicleLink, stop: asyncio.Event) -> None:
    loop = asyncio.get_running_loop()
    hogs = [loop.run_in_executor(None, time.sleep, 2.0) for _ in range(8)]
    try:
        await link.arm()
    except LinkError:
        pass
    while not stop.is_set():
        try:
            await link.get_param_float("NO_SUCH_PARAM", timeout_s=10.0)
        except LinkError:
            pass
    await asyncio.gather(*hogs)


async def _run_case(name: str, port: int, conn, seconds: float, executor, busy: bool,
                    tag0: float) -> dict:
    link = VehicleLink(name, f"udpin://127.0.0.1:{port}", logging.getLogger("bench"),
                       setpoint_executor=executor)
    await link.connect(timeout_s=10.0)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    busy_task = asyncio.ensure_future(_busy(link, stop)) if busy else None
    await asyncio.sleep(0.2)
    calls: list[tuple[float, float, float]] = []   # (t_call_start, duration, thrust tag)
    n = int(seconds / PERIOD_S)
    start = loop.time()
    cpu0 = time.process_time()
    for k in range(n):
        tag = round(tag0 + k * 1e-5, 6)
        sp = AttitudeSetpoint(0.01, -0.02, 0.3, tag)
        t = time.monotonic()
        await link.send_attitude(sp)
        calls.append((t, time.monotonic() - t, tag))
        await asyncio.sleep(max(0.0, start + (k + 1) * PERIOD_S - loop.time()))
    cpu = (time.process_time() - cpu0) / (loop.time() - start)
    stop.set()
    if busy_task:
        await busy_task
    await link.close()
    await asyncio.sleep(0.1)
    conn.send("dump")
    received = conn.recv()
    first: dict[float, float] = {}
    for t_s, thrust in received:
        key = round(thrust, 5)
        first.setdefault(key, t_s)
    lat = [first[round(tag, 5)] - t for t, _, tag in calls if round(tag, 5) in first]
    durs = [d for _, d, _ in calls]
    return {"case": name, "n": n, "received": len(lat), "cpu": cpu,
            "call_median_us": 1e6 * statistics.median(durs), "call_p99_us": 1e6 * _pct(durs, 99),
            "call_max_us": 1e6 * max(durs),
            "c2r_median_ms": 1e3 * statistics.median(lat) if lat else float("nan"),
            "c2r_p99_ms": 1e3 * _pct(lat, 99) if lat else float("nan"),
            "c2r_max_ms": 1e3 * max(lat) if lat else float("nan")}


async def _vision_case(port: int, seconds: float) -> dict:
    link = VehicleLink("vision", f"udpin://127.0.0.1:{port}", logging.getLogger("bench"))
    await link.connect(timeout_s=10.0)
    loop = asyncio.get_running_loop()
    durs = []
    n = int(seconds / PERIOD_S)
    start = loop.time()
    for k in range(n):
        t = time.monotonic()
        await link.send_vision_pose(k * 20_000, (0.1 * k % 3, 0.2, 1.0), (0.9, 0.1, 0.0, 0.42))
        durs.append(time.monotonic() - t)
        await asyncio.sleep(max(0.0, start + (k + 1) * PERIOD_S - loop.time()))
    await link.close()
    return {"case": "vision", "n": n, "received": None, "cpu": float("nan"),
            "call_median_us": 1e6 * statistics.median(durs), "call_p99_us": 1e6 * _pct(durs, 99),
            "call_max_us": 1e6 * max(durs), "c2r_median_ms": float("nan"),
            "c2r_p99_ms": float("nan"), "c2r_max_ms": float("nan")}


async def _main(seconds: float, vehicle: str) -> list[dict]:
    ctx = mp.get_context("spawn")
    port = free_udp_port()
    parent, child = ctx.Pipe()
    target = _plant_main if vehicle == "plant" else _standin_main
    proc = ctx.Process(target=target, args=(port, child), daemon=True)
    proc.start()
    assert parent.recv() == "ready"
    rows = []
    try:
        ex = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="setpoints")
        cases = [("direct", None, False), ("direct+busy", None, True),
                 ("executor", ex, False), ("executor+busy", ex, True)]
        for i, (name, executor, busy) in enumerate(cases):
            rows.append(await _run_case(name, port, parent, seconds, executor, busy,
                                        tag0=0.1 + 0.2 * i))
        ex.shutdown()
        rows.append(await _vision_case(port, seconds))
    finally:
        parent.send("stop")
        proc.join(5)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per case (10)")
    ap.add_argument("--vehicle", choices=("standin", "plant", "both"), default="both",
                    help="the tests' pymavlink stand-in, the sitl-plant server, or both (both)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("mavsdk").setLevel(logging.CRITICAL)   # the busy cases make it retry
    vehicles = ["standin", "plant"] if args.vehicle == "both" else [args.vehicle]
    for vehicle in vehicles:
        rows = asyncio.run(_main(args.seconds, vehicle))
        print(f"\nVehicleLink -> {vehicle}: setpoints at 50 Hz, {args.seconds:g} s per case, "
              f"loopback, {os.cpu_count()} CPUs")
        print(f"{'case':<14} {'n':>5} {'recv':>5}  call median/p99/max (us)   "
              f"call-to-receive median/p99/max (ms)  process CPU")
        for r in rows:
            recv = "-" if r["received"] is None else str(r["received"])
            print(f"{r['case']:<14} {r['n']:>5} {recv:>5}  {r['call_median_us']:7.1f} "
                  f"{r['call_p99_us']:7.1f} {r['call_max_us']:8.1f}      "
                  f"{r['c2r_median_ms']:6.3f} {r['c2r_p99_ms']:6.3f} {r['c2r_max_ms']:7.3f}"
                  f"            {100 * r['cpu']:5.1f} %")
        print(f"load average: {os.getloadavg()[0]:.2f} (other processes share the CPUs)")


if __name__ == "__main__":
    main()
