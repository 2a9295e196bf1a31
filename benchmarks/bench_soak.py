"""Soak: a long hold with periodic pokes flown with `offboard fly --sitl`; does anything grow?

Usage: python benchmarks/bench_soak.py [--minutes 30] [--vehicles 2] [--block-minutes 5]
                                       [--poke-every 20] [--nice N] [--json FILE] [--keep DIR]
       python benchmarks/bench_soak.py --again DIR     (the figures of a kept run again)

One mission (n vehicles carrying the 22 g load, two or more on a 30 deg cone): take-off 4 s,
a hold of `--minutes` with swing control on and a poke of the load every `--poke-every` s
(sim.disturbances, applied by the plant on the mission clock, turning 50 deg each time), land.
It is flown exactly as a user would: `offboard fly MISSION --sitl --log F` starts the plant
itself (status lines off, as always with --sitl). This script only watches, from outside:

- every 5 s: resident memory (VmRSS) and CPU time (all threads) of the app and of the plant
  (the app's child) from /proc, the app's status (`offboard ctl status`: ticks, overruns), the
  plant's (control port, found in its log line: setpoints received per vehicle), the size of
  the flight log and of the plant's truth log, the machine's load average;
- afterwards, from the flight log: each tick's lateness against its deadline (loop jitter).

Per block of `--block-minutes` of mission time: RSS of both at the block's end, CPU % of one
core, loop jitter p50/p99, overruns, the lowest per-vehicle setpoint rate at the plant, log
growth (MB/h). Over the run: the RSS slope of each process (least squares over the samples
after the first minute, MB/h) and the growth of both logs (least squares over the hold, MB/h;
target for the flight log of two vehicles with its scene: 30 MB/h). Targets (issue 16, 30 min, 2 vehicles): slope < 1 MB/h for both,
jitter p99 of the last block within 0.3 ms of the first, no overruns.

The machine may be shared: the load average is printed per block; a busy block shows in the
jitter and not in the memory. The mission tolerates stalls of the machine (mocap stale after
1 s, watchdog margin 0.95 s, instead of 0.1 and 0.2): a soak is about growth, and on a busy
machine the defaults end it by a failsafe within minutes; `--nice -5` (root) gives the app and
the plant more of a contended CPU (the plant's own --realtime is not reachable through --sitl).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from fly_helpers import free_udp_ports, mission_yaml, udp_request  # noqa: E402

_CLK_TCK = os.sysconf("SC_CLK_TCK")
_PAGE = os.sysconf("SC_PAGE_SIZE")
TAKEOFF_S, LAND_S = 4.0, 5.0
SAMPLE_S = 5.0
FIRST_POKE_S = 10.0
# A shared machine stalls processes for 0.1-3 s now and then (measured here, 2 CPUs at load 9:
# the plant 1.4 and 2.9 s, the app 0.45 s at the same moment); with the defaults (a body stale
# after 0.1 s, the watchdog at 0.2 s) such a stall lands the soak through the mocap-lost
# failsafe within minutes. The soak measures growth, not the failsafes: its mission tolerates
# stalls up to a second (the estimator's limit), and --nice raises both processes' priority.
STALE_AFTER_S = 1.0
WATCHDOG_MARGIN_S = 0.95
LOG_TARGET_MB_H = 30.0  # issue 27: the flight log of two vehicles with its scene


# ------------------------------------------------------------------------------ /proc
def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * _PAGE / 1e6


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime + stime, all threads


def major_faults(pid: int) -> int:
    """Page faults that had to read from disk (a page the kernel had evicted), all threads."""
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[9])


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def size_mb(path: Path) -> float:
    try:
        return path.stat().st_size / 1e6
    except OSError:
        return float("nan")


# ------------------------------------------------------------------------------ stalls
# A process of its own that only sleeps 2 ms at a time and writes down every wake-up more than
# STALL_S late (CLOCK_MONOTONIC, shared by all processes). When the app overruns while this
# process, doing nothing else, was kept off the CPU too, the machine stalled everyone: on
# this VM (2 vCPUs, kernel 6.18) every 120 s, 20-270 ms, in system and softirq time, with
# no page faults and no load. Those overruns are the machine's, not the app's.
STALL_S = 0.010
WATCHER = """
import sys, time
out = open(sys.argv[1], "w", buffering=1)
prev = time.monotonic()
while True:
    time.sleep(0.002)
    now = time.monotonic()
    if now - prev > 0.002 + %r:
        out.write("%%.6f %%.6f\\n" %% (prev, now))
    prev = now
""" % STALL_S


def read_stalls(path: Path) -> list[tuple[float, float]]:
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return []
    return [(float(a), float(b)) for a, b in (line.split() for line in lines if line.strip())]


CLUSTER_S = 0.05  # the machine's stalls come in clusters of 50-150 ms: several short ones


def attribute_overruns(tick_t: np.ndarray, late_ms: np.ndarray, period_s: float, t0_mono: float,
                       stalls: list[tuple[float, float]], margin_s: float = 0.002
                       ) -> tuple[int, int, int]:
    """(overruns, how many overlap a stall the watcher saw, how many more lie within
    `CLUSTER_S` of one): a tick more than a period late, its lateness [deadline, start] (pure).
    The watcher sleeps 2 ms at a time and is woken between the stalls of a cluster; the app,
    further behind, may still be catching up when the watcher already runs again."""
    late_s = np.asarray(late_ms, float) / 1e3
    over = np.nonzero(late_s > period_s)[0]
    overlap = near = 0
    for k in over:
        start = t0_mono + float(tick_t[k])
        deadline = start - late_s[k]
        if any(a < start + margin_s and b > deadline - margin_s for a, b in stalls):
            overlap += 1
        elif any(a < start + CLUSTER_S and b > deadline - CLUSTER_S for a, b in stalls):
            near += 1
    return int(len(over)), overlap, near


# ------------------------------------------------------------------------------ mission
def soak_mission(name: str, n: int, minutes: float, poke_every_s: float, base_port: int,
                 mocap_port: int) -> str:
    hold_s = 60.0 * minutes
    tasks = (f"  - kind: takeoff\n    height_m: 1.0\n    duration_s: {TAKEOFF_S:g}\n"
             f"  - kind: hold\n    name: soak\n    duration_s: {hold_s:g}\n"
             f"    swing_control: on\n"
             f"  - kind: land\n    duration_s: {LAND_S:g}\n")
    pokes = []
    t = FIRST_POKE_S
    k = 0
    while t < TAKEOFF_S + hold_s - 10.0:
        pokes.append(f"    - {{at_s: {t:g}, body: load, swing_deg: 10, "
                     f"direction_deg: {(50 * k) % 360}}}\n")
        t += poke_every_s
        k += 1
    text = mission_yaml(name, n, tasks, base_port=base_port, mocap_port=mocap_port,
                        disturbances="".join(pokes),
                        control=f"  watchdog_margin_s: {WATCHDOG_MARGIN_S}\n")
    mocap = f"  port: {mocap_port}\n"
    return text.replace(mocap, mocap + f"  stale_after_s: {STALE_AFTER_S}\n", 1), len(pokes)


# ------------------------------------------------------------------------------ the run
class Soak:
    def __init__(self, folder: Path, n: int, minutes: float, poke_every_s: float,
                 nice: int = 0):
        self.folder = folder
        self.nice = nice
        self.n = n
        self.minutes = minutes
        base, mocap, self.ctl_port = free_udp_ports(n), free_udp_ports(1), free_udp_ports(1)
        text, self.pokes = soak_mission("soak", n, minutes, poke_every_s, base, mocap)
        self.mission = folder / "soak.yaml"
        self.mission.write_text(text)
        self.log = folder / "soak.mcap"
        self.truth = folder / "soak.mcap.truth.mcap"  # where `fly --sitl` puts the plant's
        self.err_path = folder / "soak.fly.log"
        self.stalls_path = folder / "soak.stalls.txt"
        self.samples: list[dict] = []
        self.proc = None
        self.plant_pid = None
        self.plant_port = None
        self.t0 = None  # monotonic time of mission time 0

    def start(self) -> None:
        cmd = [sys.executable, "-m", "offboard.cli", "fly", str(self.mission), "--sitl",
               "--log", str(self.log), "--ctl-port", str(self.ctl_port), "--plain",
               "--log-level", "INFO"]
        self._err = open(self.err_path, "w")
        self._out = open(self.folder / "soak.fly.out", "w")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=self._out,
                                     stderr=self._err, env=dict(os.environ,
                                                                PYTHONUNBUFFERED="1"))
        self.watcher = subprocess.Popen([sys.executable, "-c", WATCHER, str(self.stalls_path)],
                                        stdin=subprocess.DEVNULL)

    def app(self, req: dict):
        try:
            return udp_request(self.ctl_port, req, timeout_s=1.0, retries=2)
        except (TimeoutError, OSError):
            return None

    def plant(self, req: dict):
        if self.plant_port is None:
            return None
        try:
            return udp_request(self.plant_port, req, timeout_s=1.0, retries=2)
        except (TimeoutError, OSError):
            return None

    def wait_flying(self, timeout_s: float = 90.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"offboard fly exited with {self.proc.returncode}:\n"
                                   + self.err_path.read_text()[-3000:])
            if self.plant_pid is None:
                kids = children(self.proc.pid)
                self.plant_pid = kids[0] if kids else None
            if self.plant_port is None:
                m = re.search(r"control port: 127\.0\.0\.1:(\d+)", self.err_path.read_text())
                self.plant_port = int(m.group(1)) if m else None
            st = self.app({"cmd": "status"})
            if st and st.get("loop", {}).get("ticks", 0) > 0 and self.plant_pid:
                if self.nice:  # every thread of both (all started by now)
                    for pid in (self.proc.pid, self.plant_pid):
                        for tid in os.listdir(f"/proc/{pid}/task"):
                            os.setpriority(os.PRIO_PROCESS, int(tid), self.nice)
                a = time.monotonic()
                st = self.app({"cmd": "status"})
                b = time.monotonic()
                self.t0 = 0.5 * (a + b) - st["t_s"]
                return
            time.sleep(0.1)
        raise RuntimeError("not flying after %.0f s:\n%s" % (timeout_s,
                                                             self.err_path.read_text()[-3000:]))

    def sample(self) -> None:
        now = time.monotonic()
        s = {"t_s": now - self.t0, "load1": os.getloadavg()[0],
             "log_mb": size_mb(self.log), "truth_mb": size_mb(self.truth)}
        try:
            s.update(app_rss_mb=rss_mb(self.proc.pid), app_cpu_s=cpu_s(self.proc.pid),
                     plant_rss_mb=rss_mb(self.plant_pid), plant_cpu_s=cpu_s(self.plant_pid),
                     app_majflt=major_faults(self.proc.pid),
                     plant_majflt=major_faults(self.plant_pid))
        except OSError:
            return  # one of them has gone: the end of the run
        st = self.app({"cmd": "status"})
        if st:
            s.update(ticks=st["loop"]["ticks"], overruns=st["loop"]["overruns"],
                     failsafe=st.get("failsafe"), task=st.get("task"))
        ps = self.plant({"cmd": "status"}) if len(self.samples) % 6 == 0 else None
        if ps:  # every 30 s: the plant answers in its tick thread
            s["setpoints"] = [v["counters"]["setpoints"] if "counters" in v else
                              v.get("setpoints") for v in ps["vehicles"]]
            s["plant_slip"] = ps["slip"]
        self.samples.append(s)

    def run(self) -> int:
        self.start()
        try:
            self.wait_flying()
            end_t = TAKEOFF_S + 60.0 * self.minutes + LAND_S
            next_t = 0.0
            while self.proc.poll() is None:
                t = time.monotonic() - self.t0
                if t >= next_t:
                    self.sample()
                    next_t += SAMPLE_S
                    if len(self.samples) % 12 == 0:
                        s = self.samples[-1]
                        print(f"  t={s['t_s']:7.1f} s  app {s.get('app_rss_mb', 0):6.1f} MB  "
                              f"plant {s.get('plant_rss_mb', 0):6.1f} MB  log "
                              f"{s['log_mb']:6.1f} MB  load {s['load1']:.2f}",
                              file=sys.stderr, flush=True)
                if t > end_t + 120.0:
                    raise RuntimeError("the mission did not end in time")
                time.sleep(0.2)
            return self.proc.returncode
        finally:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
                try:
                    self.proc.wait(30)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
            self._err.close()
            self._out.close()
            self.watcher.kill()
            self.watcher.wait()


# ------------------------------------------------------------------------------ figures
def slope_mb_h(samples: list[dict], key: str, after_s: float = 60.0) -> float:
    pts = [(s["t_s"], s[key]) for s in samples if key in s and s["t_s"] >= after_s]
    if len(pts) < 3:
        return float("nan")
    t, y = np.array(pts).T
    return float(np.polyfit(t / 3600.0, y, 1)[0])


def tick_lateness(log: Path) -> tuple[np.ndarray, np.ndarray]:
    """Mission time and lateness (ms) of every tick in the flight log (streamed)."""
    from offboard.analysis.flightlog import read_log

    ts, late = [], []
    for topic, t, msg in read_log(str(log)):
        if topic == "/tick" and "loop" in msg:
            ts.append(t)
            late.append(msg["loop"]["late_ms"])
    return np.array(ts), np.array(late)


def blocks(samples: list[dict], tick_t: np.ndarray, late_ms: np.ndarray, n: int,
           block_s: float, hold_end_s: float) -> list[dict]:
    out = []
    edges = list(np.arange(0.0, hold_end_s, block_s)) + [hold_end_s]
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a < 0.5 * block_s and out:
            out[-1]["t1_s"] = b  # a short tail joins the last block
            a = out.pop()["t0_s"]
        inside = [s for s in samples if a <= s["t_s"] <= b + 1e-6]
        if len(inside) < 2:
            continue
        s0, s1 = inside[0], inside[-1]
        dt = s1["t_s"] - s0["t_s"]
        sel = (tick_t >= max(a, TAKEOFF_S)) & (tick_t < b)
        lat = late_ms[sel]
        sp = None
        with_sp = [s for s in inside if s.get("setpoints")]
        if len(with_sp) >= 2:
            p0, p1 = with_sp[0], with_sp[-1]
            sp = min((y - x) / (p1["t_s"] - p0["t_s"])
                     for x, y in zip(p0["setpoints"], p1["setpoints"]))
        b = min(b, s1["t_s"])  # a flight ended early: its last block ends with it
        out.append({
            "t0_s": a, "t1_s": b,
            "app_rss_mb": s1["app_rss_mb"], "plant_rss_mb": s1["plant_rss_mb"],
            "app_cpu_pct": 100.0 * (s1["app_cpu_s"] - s0["app_cpu_s"]) / dt,
            "plant_cpu_pct": 100.0 * (s1["plant_cpu_s"] - s0["plant_cpu_s"]) / dt,
            "jitter_p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
            "jitter_p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
            "ticks_per_s": len(lat) / (b - max(a, TAKEOFF_S)),
            "overruns": (s1.get("overruns", 0) - s0.get("overruns", 0)),
            "major_faults": (s1.get("app_majflt", 0) - s0.get("app_majflt", 0),
                             s1.get("plant_majflt", 0) - s0.get("plant_majflt", 0)),
            "setpoints_per_s_min": sp,
            "log_mb_h": 3600.0 * (s1["log_mb"] - s0["log_mb"]) / dt,
            "truth_log_mb_h": 3600.0 * (s1["truth_mb"] - s0["truth_mb"]) / dt,
            "load1": float(np.mean([s["load1"] for s in inside])),
        })
    return out


def table(rows: list[dict]) -> str:
    head = (f"{'block (min)':>11} {'app MB':>7} {'plant MB':>8} {'app CPU':>8} "
            f"{'plant CPU':>9} {'jitter p50/p99 ms':>17} {'overrun':>7} {'majflt':>11} "
            f"{'sp/s min':>8} "
            f"{'log MB/h':>8} {'truth MB/h':>10} {'load':>5}")
    out = [head, "-" * len(head)]
    for r in rows:
        sp = "-" if r["setpoints_per_s_min"] is None else f"{r['setpoints_per_s_min']:.2f}"
        out.append(f"{r['t0_s'] / 60:5.1f}-{r['t1_s'] / 60:<5.1f} {r['app_rss_mb']:7.1f} "
                   f"{r['plant_rss_mb']:8.1f} {r['app_cpu_pct']:7.1f}% {r['plant_cpu_pct']:8.1f}% "
                   f"{r['jitter_p50_ms']:7.3f} / {r['jitter_p99_ms']:6.3f} {r['overruns']:7d} "
                   f"{'%d/%d' % tuple(r.get('major_faults', (0, 0))):>11} {sp:>8} "
                   f"{r['log_mb_h']:8.1f} {r['truth_log_mb_h']:10.1f} "
                   f"{r['load1']:5.2f}")
    return "\n".join(out)


def verdicts(summary: dict, rows: list[dict]) -> list[str]:
    out = []
    for who in ("app", "plant"):
        v = summary[f"{who}_rss_slope_mb_h"]
        out.append(f"{who} memory slope after the first minute: {v:+.2f} MB/h (target < 1): "
                   f"{'PASS' if abs(v) < 1.0 else 'FAIL'}")
    if rows:
        d = rows[-1]["jitter_p99_ms"] - rows[0]["jitter_p99_ms"]
        out.append(f"jitter p99 last block - first: {d:+.3f} ms ({rows[0]['jitter_p99_ms']:.3f}"
                   f" -> {rows[-1]['jitter_p99_ms']:.3f}; target within 0.3 ms): "
                   f"{'PASS' if d <= 0.3 else 'FAIL'}")
    if "log_mb_h" in summary:
        v = summary["log_mb_h"]
        out.append(f"flight log growth over the hold: {v:.1f} MB/h, truth log "
                   f"{summary['truth_log_mb_h']:.1f} MB/h (target, flight log of two vehicles "
                   f"with its scene: <= {LOG_TARGET_MB_H:g} MB/h): "
                   f"{'PASS' if v <= LOG_TARGET_MB_H else 'FAIL'}")
    ov = summary["overruns"]
    if summary.get("watched"):
        near = summary.get("overruns_near_machine_stalls", 0)
        mine = summary["overruns_logged"] - summary["overruns_in_machine_stalls"] - near
        out.append(f"machine stalls (an idle watcher process woken more than "
                   f"{1e3 * STALL_S:.0f} ms late): {summary['machine_stalls']}, the longest "
                   f"{summary['longest_machine_stall_ms']:.0f} ms")
        out.append(f"overruns: {ov}, {summary['overruns_in_machine_stalls']} of them inside a "
                   f"machine stall, {near} within {1e3 * CLUSTER_S:.0f} ms of one; the app's "
                   f"own: {mine} (target 0): {'PASS' if mine == 0 else 'FAIL'}")
    else:
        out.append(f"overruns: {ov} (target 0): {'PASS' if ov == 0 else 'FAIL'}")
    end = TAKEOFF_S + 60.0 * summary["minutes"]
    whole = summary["flown_s"] >= end - SAMPLE_S
    out.append(f"exit code {summary['exit_code']} ({summary['pokes']} pokes, failsafe: "
               f"{summary['failsafe']}); flown {summary['flown_s']:.0f} s of the {end:.0f} s "
               f"hold{'' if whole else ': INCOMPLETE, the figures cover what was flown'}")
    return out


def report(samples: list[dict], log: Path, truth: Path, *, vehicles: int, minutes: float,
           block_minutes: float, nice: int, code: int, pokes: int,
           stalls: list[tuple[float, float]] = (), t0_mono: float | None = None) -> dict:
    """Print the figures of a run (its samples and flight log); return its summary."""
    tick_t, late = tick_lateness(log)
    over, machine, near = attribute_overruns(tick_t, late, 1.0 / 50.0, t0_mono or 0.0,
                                             list(stalls) if t0_mono is not None else [])
    hold_end = TAKEOFF_S + 60.0 * minutes
    rows = blocks(samples, tick_t, late, vehicles, 60.0 * block_minutes, hold_end)
    # the hold only: landing and the exit (a process being torn down) are not the soak
    hold = [s for s in samples if s["t_s"] <= hold_end and s.get("app_rss_mb", 0) > 0
            and s.get("plant_rss_mb", 0) > 0]
    last = [s for s in samples if "overruns" in s]
    slips = [s["plant_slip"] for s in samples if "plant_slip" in s]
    summary = {
        "vehicles": vehicles, "minutes": minutes, "exit_code": code, "pokes": pokes,
        "cpus": os.cpu_count(), "nice": nice,
        "app_rss_slope_mb_h": slope_mb_h(hold, "app_rss_mb"),
        "plant_rss_slope_mb_h": slope_mb_h(hold, "plant_rss_mb"),
        "app_rss_mb_first_last": [hold[0]["app_rss_mb"], hold[-1]["app_rss_mb"]],
        "plant_rss_mb_first_last": [hold[0]["plant_rss_mb"], hold[-1]["plant_rss_mb"]],
        "overruns": last[-1]["overruns"] if last else None,
        "overruns_logged": over, "overruns_in_machine_stalls": machine,
        "overruns_near_machine_stalls": near,
        "machine_stalls": len(stalls), "watched": t0_mono is not None,
        "longest_machine_stall_ms": round(1e3 * max((b - a for a, b in stalls), default=0.0), 1),
        "failsafe": last[-1].get("failsafe") if last else None,
        "log_mb": size_mb(log), "truth_log_mb": size_mb(truth),
        "log_mb_h": slope_mb_h(hold, "log_mb", after_s=TAKEOFF_S),
        "truth_log_mb_h": slope_mb_h(hold, "truth_mb", after_s=TAKEOFF_S),
        "ticks_logged": int(len(tick_t)),
        "flown_s": float(tick_t[-1]) if len(tick_t) else 0.0,
        "plant_slip": slips[-1] if slips else None,
    }
    print(f"offboard fly --sitl soak: {vehicles} vehicle(s), {minutes:g} min, "
          f"{os.cpu_count()} CPU(s), nice {nice}; blocks of {block_minutes:g} min of mission "
          f"time (RSS at the block's end, CPU % of one core, load = 1-min load average)")
    print(table(rows))
    print(f"RSS slope over the hold after its first minute: app "
          f"{summary['app_rss_slope_mb_h']:+.2f} MB/h ({summary['app_rss_mb_first_last'][0]:.1f}"
          f" -> {summary['app_rss_mb_first_last'][1]:.1f} MB), plant "
          f"{summary['plant_rss_slope_mb_h']:+.2f} MB/h "
          f"({summary['plant_rss_mb_first_last'][0]:.1f} -> "
          f"{summary['plant_rss_mb_first_last'][1]:.1f} MB); flight log "
          f"{summary['log_mb']:.1f} MB, truth log {summary['truth_log_mb']:.1f} MB")
    if summary["plant_slip"]:
        sl = summary["plant_slip"]
        print(f"plant real-time slip over the run: p50 {sl['p50_ms']:.3f} ms, p99 "
              f"{sl['p99_ms']:.3f} ms, max {sl['max_ms']:.1f} ms ({sl['ticks']} ticks)")
    for line in verdicts(summary, rows):
        print(line)
    summary["blocks"] = rows
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="length of the hold (30)")
    ap.add_argument("--vehicles", type=int, default=2, help="vehicles (2)")
    ap.add_argument("--block-minutes", type=float, default=5.0, help="report block (5)")
    ap.add_argument("--poke-every", type=float, default=20.0, help="s between pokes (20)")
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness of the app and the plant, e.g. -5 on a busy machine (root)")
    ap.add_argument("--json", metavar="FILE", help="write samples, blocks and summary here")
    ap.add_argument("--keep", metavar="DIR", help="keep mission, logs and soak.json in DIR")
    ap.add_argument("--again", metavar="DIR",
                    help="print the figures of a run kept with --keep DIR, flying nothing")
    args = ap.parse_args(argv)
    if args.again:
        folder = Path(args.again)
        saved = json.loads((folder / "soak.json").read_text())
        s = saved["summary"]
        report(saved["samples"], folder / "soak.mcap", folder / "soak.mcap.truth.mcap",
               vehicles=s["vehicles"], minutes=s["minutes"], block_minutes=args.block_minutes,
               nice=s.get("nice", 0), code=s["exit_code"], pokes=s["pokes"],
               stalls=read_stalls(folder / "soak.stalls.txt"), t0_mono=saved.get("t0_mono"))
        return 0
    if not 0.5 <= args.minutes <= 60.0:
        ap.error("--minutes must be in 0.5..60 (one hold task)")
    with tempfile.TemporaryDirectory(prefix="bench_soak_") as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        soak = Soak(folder, args.vehicles, args.minutes, args.poke_every, args.nice)
        print(f"soak: {args.vehicles} vehicle(s), {args.minutes:g} min hold, a poke every "
              f"{args.poke_every:g} s ({soak.pokes}), offboard fly --sitl; machine: "
              f"{os.cpu_count()} CPU(s), load {os.getloadavg()[0]:.2f}, nice {args.nice}",
              file=sys.stderr, flush=True)
        code = soak.run()
        summary = report(soak.samples, soak.log, soak.truth, vehicles=args.vehicles,
                         minutes=args.minutes, block_minutes=args.block_minutes,
                         nice=args.nice, code=code, pokes=soak.pokes,
                         stalls=read_stalls(soak.stalls_path), t0_mono=soak.t0)
        out = {"summary": summary, "samples": soak.samples, "t0_mono": soak.t0}
        for path in filter(None, (args.json, args.keep and str(folder / "soak.json"))):
            with open(path, "w") as f:
                json.dump(out, f, indent=1)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
