"""Trials per minute of `offboard tune` on this machine: a local process pool and a loopback
Dask cluster (a `dask scheduler` and K `dask worker` processes started and stopped here).

Usage: python benchmarks/bench_tune.py [--trials N] [--jobs K] [--draws D] [--point n,L,m]
       [--no-dask]
Target (issue 10, 2-core machine): a 200-trial tune of one rig in < 10 min, i.e. >= 20
trials/min with the default 6 draws. The rig: a robustness-grid point (default one vehicle,
L 0.5 m, m_L 0.01 kg: the poke and the paper's step, 19 s of flight per draw). The machine's
load average is printed beside each figure: on a shared machine the figure is what this
process got, not what the code can do; the projection to 200 trials is the measured rate.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.studies.tune.grid import write_grid_mission  # noqa: E402
from offboard.studies.tune.run import TuneOptions, run_tune  # noqa: E402

TARGET_PER_MIN = 20.0


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.1f} {b:.1f} {c:.1f} on {os.cpu_count()} CPUs"


def _measure(mission: Path, out: Path, trials: int, draws: int, jobs: int,
             cluster: str | None = None) -> tuple[float, float]:
    t0 = time.perf_counter()
    res = run_tune(TuneOptions(str(mission), out_dir=str(out), budget=trials, jobs=jobs,
                               cluster=cluster, search_draws=draws, held_out_draws=1))
    total = time.perf_counter() - t0
    return res.trials_here / res.search_wall_s * 60.0, total


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cluster(workers: int):
    exe = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    quiet = dict(cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                 stderr=subprocess.DEVNULL)
    procs = [subprocess.Popen([exe, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **quiet)]
    address = f"tcp://127.0.0.1:{port}"
    time.sleep(1.0)
    procs += [subprocess.Popen([exe, "worker", address, "--nthreads", "1", "--no-nanny",
                                "--no-dashboard", "--host", "127.0.0.1"], **quiet)
              for _ in range(workers)]
    from distributed import Client

    with Client(address, timeout=60, set_as_default=False) as c:
        c.wait_for_workers(workers, timeout=60)
    return address, procs


def _stop(procs) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in reversed(procs):
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--draws", type=int, default=6)
    ap.add_argument("--point", default="1,0.5,0.01", help="grid point n,L,m")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    n, L, m = args.point.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        mission = write_grid_mission(Path(tmp) / "rig.yaml", int(n), float(L), float(m))
        print(f"rig: grid point n={n} L={L} m m_L={m} kg, {args.draws} draws per trial, "
              f"{args.trials} trials per measurement")
        rows = []
        before = _load()
        rate, total = _measure(mission, Path(tmp) / "local", args.trials, args.draws, args.jobs)
        rows.append((f"local pool, {args.jobs} processes", rate, total, before, _load()))
        if not args.no_dask:
            address, procs = _dask_cluster(args.jobs)
            try:
                before = _load()
                rate, total = _measure(mission, Path(tmp) / "dask", args.trials, args.draws,
                                       args.jobs, cluster=address)
                rows.append((f"loopback Dask, {args.jobs} workers", rate, total, before,
                             _load()))
            finally:
                _stop(procs)
    for what, rate, total, before, after in rows:
        minutes = 200.0 / rate if rate > 0 else float("inf")
        verdict = "meets" if rate >= TARGET_PER_MIN else "misses"
        print(f"{what:32s} {rate:6.1f} trials/min -> 200 trials in {minutes:5.1f} min "
              f"({verdict} < 10 min); run {total:.0f} s; before: {before}; after: {after}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
