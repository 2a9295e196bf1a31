"""What the live view adds to one control tick: `LiveSession.on_tick` (the series every tick,
the scene and frames at 25 Hz) and the /tick and /truth records, for 1, 2, 4 and 8 vehicles,
writing to an MCAP file, with and without a Foxglove server, with viewers connected.

Usage: python benchmarks/bench_live.py [--ticks 3000] [--viewers 2]

The viewers (benchmarks/live_viewers.py) run in another process and read everything. Figures:
per-tick time in the calling thread, p50 / p99 / max, microseconds; the scene ticks (every
second one at 50 Hz) are the slower half.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from offboard.analysis.flightlog import FlightLog  # noqa: E402
from offboard.live.scene import SceneSetup  # noqa: E402
from offboard.live.session import LiveSession  # noqa: E402

try:  # the flight app's log: its own writer thread, never waits, floats rounded
    from offboard.flight.app import LOG_DECIMALS  # noqa: E402
    LOG_OPTIONS = {"realtime": True, "decimals": LOG_DECIMALS}
except ImportError:  # before the writer thread (the loop wrote the file itself)
    LOG_OPTIONS = {}


def payloads(n: int, k: int) -> tuple[dict, dict]:
    t = k * 0.02
    veh = [(0.5 * np.cos(2 * np.pi * i / n) + 0.01 * np.sin(t), 0.5 * np.sin(2 * np.pi * i / n),
            1.87) for i in range(n)]
    load = (0.01 * np.sin(t), 0.0, 1.0)
    tick = {"task": "hold", "kind": "hold", "segment": 1, "task_index": 1, "progress": 0.5,
            "swing_on": True, "swing_requested": True, "load_on_floor": False,
            "load_ref_m": np.array([0.0, 0.0, 1.0]), "load_est_m": np.array(load),
            "load_stale": False, "loop": {"late_ms": 0.2, "overruns": 0},
            "mocap_age_s": [0.004] * n, "load_mocap_age_s": 0.004,
            "vehicles": [{"setpoint": [0.01, 0.02, 0.0, 0.5], "ref_m": np.array(v),
                          "rho_ref_m": np.subtract(load, v), "est_m": np.array(v),
                          "est_v_m_s": (0.0, 0.0, 0.0), "est_q_wxyz": [1.0, 0.0, 0.0, 0.0]}
                         for v in veh]}
    truth = {"load_m": load, "tension_n": [0.22 / n] * n,
             "vehicles": [{"p_m": v, "q": (1.0, 0.0, 0.0, 0.0)} for v in veh]}
    return tick, truth


def run(n: int, ticks: int, folder: Path, serve: bool, viewers: int) -> np.ndarray:
    flog = FlightLog(str(folder / f"b{n}{serve}{viewers}.mcap"), **LOG_OPTIONS)
    setup = SceneSetup(tuple(f"q{i + 1}" for i in range(n)), (1.0,) * n, 0.022,
                       (-2.5, -2.5, -0.3), (2.5, 2.5, 3.0))
    session = LiveSession(flog, setup, address=("127.0.0.1", 0) if serve else None,
                          stream=open(os.devnull, "w"))
    proc = None
    if serve and viewers:
        proc = subprocess.Popen([sys.executable, str(REPO / "benchmarks" / "live_viewers.py"),
                                 session.server.url(), "--viewers", str(viewers)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        proc.stderr.readline()  # "viewers connected"
        time.sleep(1.0)  # subscribed
    out = np.empty((ticks, 2))
    try:
        for k in range(ticks):
            tick, truth = payloads(n, k)
            t = k * 0.02
            a, c = time.perf_counter(), time.thread_time()
            flog.write("/tick", t, tick)
            flog.write("/truth", t, truth)
            session.on_tick(t, tick, truth)
            out[k] = (time.perf_counter() - a, time.thread_time() - c)
            time.sleep(max(0.0, 0.02 - out[k, 0]) * 0.1)  # let the server's threads run
    finally:
        session.close()
        flog.close()
        if proc is not None:
            proc.terminate()
            proc.wait(10)
    return out * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--viewers", type=int, default=2)
    ap.add_argument("--vehicles", default="1,2,4,8")
    args = ap.parse_args(argv)
    print(f"per tick, us: wall p50 / p99 / max, and the calling thread's CPU p50 (what the "
          f"tick itself spends; the rest is the machine's other work); {os.cpu_count()} "
          f"CPU(s), load average {os.getloadavg()[0]:.1f}")
    print(f"{'veh':>3} {'log only':>30} {'+ server, 0 viewers':>30} "
          f"{'+ server, ' + str(args.viewers) + ' viewers':>30}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.vehicles.split(",")):
            cols = []
            for serve, v in ((False, 0), (True, 0), (True, args.viewers)):
                us = run(n, args.ticks, Path(tmp), serve, v)
                wall, cpu = us[:, 0], us[:, 1]
                cols.append(f"{np.percentile(wall, 50):5.0f} /{np.percentile(wall, 99):6.0f} /"
                            f"{wall.max():6.0f} cpu {np.percentile(cpu, 50):4.0f}")
            print(f"{n:>3} " + " ".join(f"{c:>30}" for c in cols))
    return 0


if __name__ == "__main__":
    sys.exit(main())
