"""`offboard fly` end to end with logs that fail: a disk that fills up in flight, one that
stalls, a log path that cannot be opened (issue 27). Real flights over loopback, short
missions written by the test.

- A full disk (a 2 MB tmpfs in a private mount namespace, nearly full before the flight;
  `offboard fly --sitl`, so the flight log and the plant's truth log are both on it): the
  flight goes on and lands as planned, exit 5, one line each for the flight log and the truth
  log saying where they stopped, why and how much was lost; the logs until then read back,
  the report is written from them with no NaN in it.
- A stalled disk (the log writer's writes held for 2 s in mid-flight, test hook `_log_stall`;
  tests/test_flightlog.py freezes a real file system under a 50 Hz loop): no tick later than
  the flight's usual jitter, the setpoints reach the plant at the loop's rate throughout, and
  every tick of those 2 s is in the log afterwards.
- A --log that cannot be opened: one line, exit 2, nothing armed.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from fly_helpers import (REPO, FlyRig, free_udp_ports, mission_yaml, read_topics,
                         takeoff_hold_land, wait_until)
from suite_deps import need_module

need_module("mavsdk")

pytestmark = pytest.mark.e2e

STOP_LINE = re.compile(r"log stopped at (?:plant )?t=(\d+\.\d+)s: No space left on device "
                       r"\([^)]*\); (\d+) records lost")


# These flights are about the logs, not the failsafes: like benchmarks/bench_soak.py's, they
# ride out the stalls of a shared machine (load 13 on 2 CPUs here: the defaults' 0.2 s
# watchdog and 0.1 s mocap staleness ended flights within a second of take-off)
TOLERANT_CONTROL = "  watchdog_margin_s: 0.95\n"


def tolerant(text: str) -> str:
    """A mission whose mocap is stale only after a second (the estimator's limit)."""
    return re.sub(r"(mocap:\n(?:  .*\n)*?  port: \d+\n)", r"\1  stale_after_s: 1.0\n", text,
                  count=1)


def figure(text: str) -> None:
    print(f"FIGURE {text}")


def assert_every_tick_logged(ticks: list[tuple[float, dict]], period_s: float = 0.02) -> None:
    """Each tick the loop ran is in the log: a gap between two logged ticks longer than a
    period and a bit is the loop's own lateness (the machine held it; the tick after says so
    in loop.late_ms), not a lost record."""
    for (t0, _a), (t1, b) in zip(ticks, ticks[1:]):
        gap = t1 - t0
        if gap > 1.5 * period_s:
            assert b["loop"]["late_ms"] / 1e3 >= gap - period_s - 0.005, (t0, t1, b["loop"])


def no_nan(text: str):
    """json.loads that refuses NaN / Infinity (the report must not carry them)."""
    def bad(c):
        raise AssertionError(f"{c} in the report")
    return json.loads(text, parse_constant=bad)


@pytest.mark.timeout(150)
def test_a_disk_that_fills_in_flight_the_flight_lands_as_planned_exit_5(tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare for a private mount namespace")
    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir()
    out.mkdir()
    mission = out / "full.yaml"
    mission.write_text(tolerant(mission_yaml(
        "full", 2, takeoff_hold_land(12, "on"), base_port=free_udp_ports(2),
        mocap_port=free_udp_ports(1), control=TOLERANT_CONTROL)))
    ctl = free_udp_ports(1)
    # 2 MB, of which ~150 kB free: both logs (about 12 kB/s together) fill it ~10 s in
    script = f"""
mount -t tmpfs -o size=2m tmpfs {disk} || exit 97
head -c $((2048 * 1024 - 150 * 1024)) /dev/zero > {disk}/filler
{sys.executable} -m offboard.cli fly {mission} --sitl --log {disk}/f.mcap \\
    --report {out}/f.json --ctl-port {ctl} --plain --log-level INFO
rc=$?
df -k {disk} | tail -1 >&2
cp {disk}/f.mcap {disk}/f.mcap.truth.mcap {out}/
exit $rc
"""
    t0 = time.monotonic()
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                       capture_output=True, text=True, timeout=130, cwd=REPO,
                       env=dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1"))
    if r.returncode == 97:
        pytest.skip("cannot mount a tmpfs here")
    took = time.monotonic() - t0
    tail = f"---- stdout ----\n{r.stdout[-3000:]}\n---- stderr ----\n{r.stderr[-5000:]}"
    assert r.returncode == 5, tail  # flown, log incomplete (and not 1: it landed as planned)
    assert "mission complete" in r.stdout, tail  # the outcome: landed, disarmed, as planned
    assert "aborted" not in r.stdout + r.stderr and "Traceback" not in r.stderr, tail
    # one line for the flight log, one for the plant's truth log, each with the figures
    lines = [ln for ln in r.stderr.splitlines() if STOP_LINE.search(ln)]
    app = [ln for ln in lines if ln.startswith("offboard fly: log stopped")]
    plant = [ln for ln in lines if "truth log stopped at plant t=" in ln]
    assert len(app) == 1 and len(plant) == 1, tail
    t_stop, lost = float(STOP_LINE.search(app[0]).group(1)), int(STOP_LINE.search(app[0])[2])
    figure(f"full disk: {app[0]}; {plant[0].split(': ', 1)[-1]}; flight {took:.0f} s")
    assert 1.0 < t_stop < 3 + 12 and lost > 100  # in flight, not at its end
    # said as it happened, while flying, before the outcome
    said = r.stdout.find("log stopped at t=")
    assert 0 <= said < r.stdout.find("mission complete"), tail
    # the log until then: readable, cut where it says, no /end (a log cut short)
    topics = read_topics(out / "f.mcap")
    ticks = [t for t, _m in topics["/tick"]]
    assert "/end" not in topics and "/mission" in topics
    assert ticks[-1] == pytest.approx(t_stop, abs=0.05)
    assert_every_tick_logged(topics["/tick"])  # up to there
    truth = read_topics(out / "f.mcap.truth.mcap")
    assert truth["/truth"] and "/end" not in truth
    # the end-of-flight report was written from what there is, and `offboard report` reads it
    rep = no_nan((out / "f.json").read_text())
    assert rep["segments"]
    for seg in rep["segments"]:
        share = seg["tension_share"]
        assert share is None or all(math.isfinite(x) for x in share)
    again = subprocess.run([sys.executable, "-m", "offboard.cli", "report", str(out / "f.mcap"),
                            "--out", str(out / "again.json")], capture_output=True, text=True,
                           cwd=REPO, timeout=60)
    assert again.returncode in (0, 1) and "Traceback" not in again.stderr, again.stderr
    no_nan((out / "again.json").read_text())


@pytest.mark.timeout(120)
def test_a_disk_stalled_2s_in_flight_delays_no_tick_and_loses_no_record(tmp_path):
    rig = FlyRig(tmp_path, 2, takeoff_hold_land(8, "on"), name="stall", control=TOLERANT_CONTROL)
    rig.mission_path.write_text(tolerant(rig.mission_path.read_text()))
    with rig:
        rig.start_plant().start_fly()
        rig.wait_mission_time(5.0)

        def setpoints() -> tuple[float, list[int]]:
            st = rig.plant({"cmd": "status"})
            return time.monotonic(), [v["counters"]["setpoints"] for v in st["vehicles"]]

        before = setpoints()
        answer = rig.app({"cmd": "_log_stall", "seconds": 2.0})
        assert answer["ok"], answer
        t_stall = answer["t_s"]
        time.sleep(2.0)
        after = setpoints()
        code = rig.wait_exit(60)
        assert code == 0, rig.tail()
        rates = [(b - a) / (after[0] - before[0]) for a, b in zip(before[1], after[1])]
        topics = read_topics(rig.log_path)
    ticks = np.array([t for t, _m in topics["/tick"]])
    late = np.array([m["loop"]["late_ms"] for _t, m in topics["/tick"]])
    inside = (ticks >= t_stall) & (ticks <= t_stall + 2.0)
    outside = (ticks > 3.0) & ~inside  # after the take-off's start-up
    p99_out = float(np.percentile(late[outside], 99))
    figure(f"stalled log disk (2 s at t={t_stall:.2f} s): ticks late max "
           f"{late[inside].max():.2f} ms inside (p99 outside {p99_out:.2f} ms), setpoints "
           f"at the plant {min(rates):.1f}/s per vehicle, {int(inside.sum())} ticks logged")
    # setpoints at the vehicles uninterrupted: the loop's 50 Hz (MAVSDK adds nothing)
    assert min(rates) >= 45.0, rates
    # no tick late by more than the usual jitter (a busy machine: a margin)
    assert late[inside].max() < max(5.0, 3 * p99_out)
    # the records of those 2 s are in the log, every tick, once the disk came back
    assert inside.sum() >= 90
    assert_every_tick_logged(topics["/tick"])
    [(_t, end)] = topics["/end"]
    assert "dropped" not in end and end["outcome"] == "mission complete"


@pytest.mark.timeout(60)
def test_a_log_that_cannot_be_opened_exit_2_nothing_armed(tmp_path):
    rig = FlyRig(tmp_path, 1, takeoff_hold_land(4, "on"), name="nolog")
    rig.log_path = tmp_path / "no" / "such" / "dir" / "f.mcap"
    with rig:
        rig.start_plant()
        rig.start_fly(wait_flying=False)
        code = rig.wait_exit(30)
        err = rig.fly_err.read_text().strip()
        assert code == 2, rig.tail()
        lines = [ln for ln in err.splitlines() if "WARNING" not in ln and "INFO" not in ln]
        assert len(lines) == 1 and str(rig.log_path) in lines[0], err
        assert wait_until(lambda: rig.plant({"cmd": "status"}) is not None, 2.0)
        assert not any(v["armed"] for v in rig.truth()["vehicles"])
