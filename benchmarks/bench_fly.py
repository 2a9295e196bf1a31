"""`offboard fly` in real time for 1, 2, 4 and 8 vehicles: loop jitter, mocap-to-setpoint
latency at the plant, the app's CPU.

Usage: python benchmarks/bench_fly.py [--vehicles 1,2,4,8] [--seconds 20] [--json FILE]
                                     [--viewers off,2,2s]

--viewers: the same flight without --live ('off'), with --live and N Foxglove viewers that read
everything (benchmarks/live_viewers.py, another process), and with one more viewer that stops
reading ('Ns'): the live view's cost to the loop (target: jitter p99 within 0.2 ms of no
viewer, no overruns).

Each case flies a mission (take-off, a hold of `--seconds`, land; n vehicles carrying the 22 g
load, two or more on a 30 deg cone) with `offboard fly` (a child process) against `sitl-plant`
(another child process) on free loopback ports. Between the two sits a relay in this process
that time-stamps, on CLOCK_MONOTONIC (one clock for all three processes), every mocap datagram
as it hands it to the app's socket, and every SET_ATTITUDE_TARGET as it reaches the plant's
doorstep (the kernel's receive stamp on the relay's socket, SO_TIMESTAMPNS, so the relay's own
scheduling does not count; it forwards at once); frame numbers are read from the Vicon header.

Over the hold (less its first second and last half second):
- loop jitter: the app's own lateness of each tick against its absolute deadline (its flight
  log, /tick loop.late_ms), p50 and p99;
- latency: for every tick and vehicle, from the arrival of the newest mocap datagram that
  arrived before the tick woke (the one its estimate used) to that tick's SET_ATTITUDE_TARGET
  at the plant; split into the datagram's age when the tick woke (the wait for the tick) and
  tick -> plant (estimate, runner, controller, MAVSDK, UDP);
- CPU of the app's process (all threads: asyncio loop, MAVSDK, watchdog), % of one core, from
  /proc; the plant's for context;
- sustained rate: ticks per second, overruns (ticks later than a whole period) and the lowest
  per-vehicle setpoint rate at the plant.

Targets (issue): with 2 vehicles jitter p99 < 2 ms and latency p99 < 5 ms; 8 vehicles sustained
at 50 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from fly_helpers import FlyRig, free_udp_ports, read_topics  # noqa: E402

_CLK_TCK = os.sysconf("SC_CLK_TCK")
RATE_HZ = 50.0
SET_ATTITUDE_TARGET = 82
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux; SCM_TIMESTAMPNS is the same
TAKEOFF_S, LAND_S = 4.0, 4.0


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime + stime, all threads


def tasks(hold_s: float) -> str:
    return (f"  - kind: takeoff\n    height_m: 1.0\n    duration_s: {TAKEOFF_S:g}\n"
            f"  - kind: hold\n    name: hold\n    duration_s: {hold_s:g}\n"
            f"  - kind: land\n    duration_s: {LAND_S:g}\n")


class Relay:
    """plant -> relay -> app for mocap; plant <-> relay <-> app for each vehicle's MAVLink.

    Vehicle i: the plant sends telemetry to 127.0.0.1:base + i (this relay's socket), which
    forwards it to the app's udpin port; MAVSDK answers to that socket, which forwards to the
    plant's own vehicle socket, noting the arrival of every SET_ATTITUDE_TARGET."""

    def __init__(self, n: int):
        self.n = n
        self.base = free_udp_ports(n)
        self.mocap_port = free_udp_ports(1)
        self.veh = []
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", self.base + i))
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.veh.append(s)
        self.mocap_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mocap_in.bind(("127.0.0.1", self.mocap_port))
        self.mocap_out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.app_mocap = None
        self.app_veh: list = []
        self.plant_veh: list = []
        self.mocap_log: list[tuple[float, int]] = []            # (forwarded at, frame)
        self.sp_log: list[list[float]] = [[] for _ in range(n)]  # arrival at the plant
        self.forwarded = 0
        self._stop = False
        self._thread = None

    def start(self, app_mocap_port: int, app_base_port: int, plant_addresses: dict) -> None:
        self.app_mocap = ("127.0.0.1", app_mocap_port)
        self.app_veh = [("127.0.0.1", app_base_port + i) for i in range(self.n)]
        self.plant_veh = [tuple(v["local"]) for v in plant_addresses["vehicles"]]
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self.mocap_in] + self.veh
        index = {s.fileno(): i for i, s in enumerate(self.veh)}
        mono = time.monotonic
        real_minus_mono = time.time() - mono()  # kernel stamps are CLOCK_REALTIME
        while not self._stop:
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                try:
                    if s is self.mocap_in:
                        data, addr = s.recvfrom(65535)
                    else:
                        data, anc, _flags, addr = s.recvmsg(65535, 256)
                except OSError:
                    continue
                now = mono()
                if s is self.mocap_in:
                    self.mocap_out.sendto(data, self.app_mocap)
                    frame = struct.unpack_from("<I", data)[0] if len(data) >= 4 else -1
                    self.mocap_log.append((mono(), frame))
                    continue
                i = index[s.fileno()]
                if addr == self.plant_veh[i]:
                    s.sendto(data, self.app_veh[i])
                else:  # from the app (MAVSDK): to the plant
                    s.sendto(data, self.plant_veh[i])
                    if len(data) >= 10 and data[0] == 0xFD and \
                            (data[7] | data[8] << 8 | data[9] << 16) == SET_ATTITUDE_TARGET:
                        for level, kind, raw in anc:
                            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                                sec, ns = struct.unpack_from("qq", raw)
                                now = sec + ns * 1e-9 - real_minus_mono
                        self.sp_log[i].append(now)
                self.forwarded += 1

    def close(self) -> None:
        self._stop = True
        if self._thread is not None:
            self._thread.join(2)
        for s in self.veh + [self.mocap_in, self.mocap_out]:
            s.close()


def pct(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def start_viewers(rig, viewers: int, stuck: int):
    """`--live` flights: the viewers (another process) on the app's Foxglove server."""
    import re
    import subprocess

    end = time.monotonic() + 20
    while not re.search(r"ws://127\.0\.0\.1:\d+", rig.fly_err.read_text()):
        if time.monotonic() > end:
            raise RuntimeError("no live view URL from offboard fly:\n" + rig.tail())
        time.sleep(0.05)
    url = re.search(r"ws://127\.0\.0\.1:\d+", rig.fly_err.read_text()).group(0)
    return subprocess.Popen([sys.executable, str(REPO / "benchmarks" / "live_viewers.py"), url,
                             "--viewers", str(viewers), "--stuck", str(stuck)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def run_case(n: int, hold_s: float, folder: Path, live: bool = False, viewers: int = 0,
             stuck: int = 0) -> dict:
    relay = Relay(n)
    rig = FlyRig(folder, n, tasks(hold_s), name=f"bench{n}",
                 plant_args=("--remote-base-port", str(relay.base), "--mocap-port",
                             str(relay.mocap_port), "--status-interval", "0"),
                 fly_args=("--live", "127.0.0.1:0") if live else ())
    viewer_proc, viewer_stats = None, None
    try:
        rig.start_plant()
        relay.start(rig.mocap_port, rig.base_port, rig.plant_addresses)
        rig.start_fly(timeout_s=60)
        if live and (viewers or stuck):
            viewer_proc = start_viewers(rig, viewers, stuck)
        w0, w1 = TAKEOFF_S + 1.0, TAKEOFF_S + hold_s - 0.5  # mission times of the window
        rig.wait_mission_time(w0, timeout_s=60)
        c0 = (cpu_s(rig.fly_proc.pid), cpu_s(rig.plant_proc.pid), time.monotonic())
        rig.wait_mission_time(w1, timeout_s=hold_s + 30)
        c1 = (cpu_s(rig.fly_proc.pid), cpu_s(rig.plant_proc.pid), time.monotonic())
        code = rig.wait_exit(timeout_s=60)
    finally:
        if viewer_proc is not None:
            viewer_proc.terminate()
            try:
                out, _ = viewer_proc.communicate(timeout=10)
                viewer_stats = json.loads(out.strip().splitlines()[-1])
            except Exception:  # noqa: BLE001 - figures only
                viewer_proc.kill()
        rig.stop()
        relay.close()

    ticks = [(t, m) for t, m in read_topics(rig.log_path)["/tick"] if w0 <= t <= w1]
    late_ms = np.array([m["loop"]["late_ms"] for _, m in ticks])
    overruns = ticks[-1][1]["loop"]["overruns"] - ticks[0][1]["loop"]["overruns"] if ticks \
        else 0
    tick_mono = np.array([rig.app_t0_mono + t for t, _ in ticks])
    arrivals = np.array([a for a, _ in relay.mocap_log])
    lat, age, send, sp_rates = [], [], [], []
    for i in range(n):
        sp = np.array(relay.sp_log[i])
        sel = (sp >= tick_mono[0]) & (sp <= tick_mono[-1] + 1.0 / RATE_HZ)
        sp_rates.append(sel.sum() / (tick_mono[-1] - tick_mono[0] + 1.0 / RATE_HZ))
        for j, tj in enumerate(tick_mono):
            nxt = tick_mono[j + 1] if j + 1 < len(tick_mono) else tj + 1.0 / RATE_HZ
            k = np.searchsorted(sp, tj)
            if k >= len(sp) or sp[k] >= nxt:
                continue  # this tick's setpoint not seen (counted in the rate)
            m = np.searchsorted(arrivals, tj) - 1
            if m < 0:
                continue
            lat.append(sp[k] - arrivals[m])
            age.append(tj - arrivals[m])
            send.append(sp[k] - tj)
    lat, age, send = (np.array(x) * 1e3 for x in (lat, age, send))
    wall = c1[2] - c0[2]
    live_line = next((ln for ln in rig.fly_err.read_text().splitlines()
                      if "live view:" in ln and "scenes" in ln), "")
    return {
        "vehicles": n, "live": live, "viewers": viewers, "stuck_viewers": stuck,
        "viewer_messages": [v["messages"] for v in viewer_stats] if viewer_stats else [],
        "live_summary": live_line.split("live view: ", 1)[-1],
        "load_avg_1min": os.getloadavg()[0],
        "exit_code": code, "window_s": round(w1 - w0, 2),
        "ticks_per_s": len(ticks) / (w1 - w0), "overruns": int(overruns),
        "jitter_ms": {"p50": pct(late_ms, 50), "p99": pct(late_ms, 99),
                      "max": float(late_ms.max()) if len(late_ms) else float("nan")},
        "latency_ms": {"p50": pct(lat, 50), "p99": pct(lat, 99), "n": int(len(lat))},
        "age_at_tick_ms": {"p50": pct(age, 50), "p99": pct(age, 99),
                           "over_half_period_pct": float(100.0 * np.mean(age > 500.0 / RATE_HZ))
                           if len(age) else float("nan")},
        "tick_to_plant_ms": {"p50": pct(send, 50), "p99": pct(send, 99)},
        "setpoints_per_s_min": float(min(sp_rates)) if sp_rates else 0.0,
        "app_cpu_pct": 100.0 * (c1[0] - c0[0]) / wall,
        "plant_cpu_pct": 100.0 * (c1[1] - c0[1]) / wall,
        "mocap_frames": len(relay.mocap_log),
    }


def table(results: list[dict]) -> str:
    head = (f"{'veh':>3} {'view':>6} {'ticks/s':>8} {'overrun':>7} {'jitter p50/p99 ms':>18} "
            f"{'latency p50/p99 ms':>19} {'(age at tick':>13} {'+ tick->plant)':>15} "
            f"{'app CPU':>8} {'sp/s min':>9} {'plant CPU':>9}")
    rows = [head, "-" * len(head)]
    for r in results:
        j, la, ag, tp = r["jitter_ms"], r["latency_ms"], r["age_at_tick_ms"], \
            r["tick_to_plant_ms"]
        view = "-" if not r.get("live") else f"{r.get('viewers', 0)}" + (
            f"+{r['stuck_viewers']}s" if r.get("stuck_viewers") else "")
        rows.append(f"{r['vehicles']:>3} {view:>6} {r['ticks_per_s']:8.2f} {r['overruns']:7d} "
                    f"{j['p50']:8.2f} / {j['p99']:6.2f} {la['p50']:9.2f} / {la['p99']:6.2f} "
                    f"{ag['p50']:6.2f}/{ag['p99']:6.2f} {tp['p50']:7.2f}/{tp['p99']:6.2f} "
                    f"{r['app_cpu_pct']:7.1f}% {r['setpoints_per_s_min']:9.2f} "
                    f"{r['plant_cpu_pct']:8.1f}%")
    return "\n".join(rows)


def live_verdicts(results: list[dict]) -> list[str]:
    """The live view costs the loop nothing measurable: with viewers, jitter p99 within
    0.2 ms of no viewer and no overruns (issue 12). Against the median of the cases without
    --live (run more than one: on a shared machine they differ by more than that)."""
    out = []
    for n in sorted({r["vehicles"] for r in results}):
        base = [r for r in results if r["vehicles"] == n and not r.get("live")]
        if not base:
            continue
        b99 = float(np.median([r["jitter_ms"]["p99"] for r in base]))
        spread = ", ".join(f"{r['jitter_ms']['p99']:.2f}" for r in base)
        for r in results:
            if r["vehicles"] != n or not r.get("live"):
                continue
            d = r["jitter_ms"]["p99"] - b99
            ok = d <= 0.2 and r["overruns"] == 0
            out.append(f"{n} vehicle(s), {r['viewers']} viewer(s)"
                       + (f" + {r['stuck_viewers']} stuck" if r.get("stuck_viewers") else "")
                       + f": jitter p99 {r['jitter_ms']['p99']:.2f} ms vs {b99:.2f} ms without "
                       f"--live (median of {spread}; {d:+.2f}, target <= +0.2), "
                       f"{r['overruns']} overruns: {'PASS' if ok else 'FAIL'} (load avg "
                       f"{r['load_avg_1min']:.1f}; {r['live_summary']})")
    return out


def verdicts(results: list[dict]) -> list[str]:
    out = live_verdicts(results)
    by_n = {r["vehicles"]: r for r in results if not r.get("live")}
    if 2 in by_n:
        r = by_n[2]
        out.append(f"2 vehicles: jitter p99 {r['jitter_ms']['p99']:.2f} ms (target < 2): "
                   f"{'PASS' if r['jitter_ms']['p99'] < 2.0 else 'FAIL'}")
        out.append(f"2 vehicles: latency p99 {r['latency_ms']['p99']:.2f} ms (target < 5): "
                   f"{'PASS' if r['latency_ms']['p99'] < 5.0 else 'FAIL'} (of which the wait "
                   f"for the tick p99 {r['age_at_tick_ms']['p99']:.2f} ms, tick -> plant "
                   f"p99 {r['tick_to_plant_ms']['p99']:.2f} ms; ticks whose frame came late, "
                   f"so they used the one before: "
                   f"{r['age_at_tick_ms']['over_half_period_pct']:.2f} %)")
    if 8 in by_n:
        r = by_n[8]
        ok = r["ticks_per_s"] >= 49.5 and r["overruns"] == 0 and \
            r["setpoints_per_s_min"] >= 49.5 and r["exit_code"] == 0
        out.append(f"8 vehicles: {r['ticks_per_s']:.2f} ticks/s, {r['overruns']} overruns, "
                   f"every vehicle >= {r['setpoints_per_s_min']:.2f} setpoints/s, exit "
                   f"{r['exit_code']} (target: sustained 50 Hz): {'PASS' if ok else 'FAIL'}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", default="1,2,4,8", help="cases, comma separated (1,2,4,8)")
    ap.add_argument("--seconds", type=float, default=20.0, help="hold per case, s (20)")
    ap.add_argument("--json", metavar="FILE", help="write the figures here")
    ap.add_argument("--viewers", default="", metavar="LIST",
                    help="live view cases per vehicle count, comma separated: 'off' no --live, "
                    "N: --live with N Foxglove viewers reading everything, Ns: N viewers and "
                    "one stuck viewer (e.g. off,2,2s); default: off only")
    args = ap.parse_args(argv)
    cases = [int(x) for x in args.vehicles.split(",") if x.strip()]
    views = [v.strip() for v in args.viewers.split(",") if v.strip()] or ["off"]
    results, failed = [], []
    with tempfile.TemporaryDirectory(prefix="bench_fly_") as tmp:
        for n in cases:
            for v in views:
                live = v != "off"
                nv = int(v.rstrip("s") or 0) if live else 0
                stuck = 1 if v.endswith("s") else 0
                print(f"flying {n} vehicle(s): {TAKEOFF_S:g} s take-off, {args.seconds:g} s "
                      f"hold, land; live view: {v} ...", file=sys.stderr, flush=True)
                try:
                    r = run_case(n, args.seconds, Path(tmp) / f"n{n}v{v}", live, nv, stuck)
                except (AssertionError, RuntimeError, TimeoutError) as exc:  # a busy machine
                    print(f"case {n} vehicle(s), live view {v} failed: {str(exc)[:300]}",
                          file=sys.stderr, flush=True)
                    failed.append(f"{n} vehicle(s), live view {v}: {str(exc).splitlines()[0]}")
                    continue
                results.append(r)
                print(json.dumps(r), file=sys.stderr, flush=True)
    print(f"offboard fly, {RATE_HZ:g} Hz, {os.cpu_count()} CPU(s); window: the hold less its "
          f"first 1 s and last 0.5 s")
    print(table(results))
    for line in verdicts(results):
        print(line)
    for line in failed:
        print(f"not measured (the flight failed): {line}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
