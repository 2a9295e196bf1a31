"""offboard's command line beyond what the per-command tests cover."""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_fly_realtime_asks_for_fifo_and_says_what_it_got():
    """`offboard fly --realtime`: SCHED_FIFO 5 where allowed (root), else nice -10 or as it is;
    the answer names what the process now has."""
    code = ("import os; from offboard.cli import _ask_realtime; print(_ask_realtime()); "
            "print(os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                       timeout=60)
    said, got = r.stdout.strip().splitlines()
    fifo, prio = got.split()
    if said.startswith("real-time priority"):
        assert (fifo, prio) == ("True", "5")
    else:
        assert fifo == "False" and said.startswith("no real-time priority")
    if os.geteuid() == 0:
        assert said == "real-time priority (SCHED_FIFO 5)"


def test_plant_child_of_a_realtime_ground_station_starts_at_ordinary_priority():
    """`offboard fly --sitl --realtime` raises itself before it starts the plant: the plant's
    child must not inherit SCHED_FIFO 5 (its CPU-bound start-up would hold other ground
    stations at FIFO 5 off the CPU: 110-130 ms stalls measured); it raises itself later."""
    code = ("import os, subprocess, sys; from offboard.cli import _ask_realtime; "
            "from offboard.flight.sitl import _plant_child; print(_ask_realtime()); "
            "child = 'import os; print(os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))'; "
            "print(subprocess.run([sys.executable, '-c', child], capture_output=True, text=True, "
            "preexec_fn=_plant_child).stdout.strip())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                       timeout=60)
    said, got = r.stdout.strip().splitlines()
    policy, nice = map(int, got.split())
    assert policy == os.SCHED_OTHER, (said, got)
    if os.geteuid() == 0 or not said.endswith("nice -10"):  # unprivileged: nice stays raised
        assert nice == 0, (said, got)
