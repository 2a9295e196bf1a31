"""The flight log: MCAP that tools open, and that survives a crash."""

import math

from offboard.analysis.flightlog import FlightLog, read_log


def test_round_trip_and_nan_as_null(tmp_path):
    path = tmp_path / "f.mcap"
    with FlightLog(str(path)) as log:
        log.write("/mission", 0.0, {"name": "demo"})
        for i in range(100):
            log.write("/tick", i * 0.02, {"i": i, "x": (1.0, 2.0, float("nan"))})
    msgs = list(read_log(str(path)))
    assert msgs[0] == ("/mission", 0.0, {"name": "demo", "t_s": 0.0})
    ticks = [m for m in msgs if m[0] == "/tick"]
    assert len(ticks) == 100
    assert ticks[-1][2] == {"i": 99, "x": [1.0, 2.0, None], "t_s": 99 * 0.02}
    assert math.isclose(ticks[-1][1], 99 * 0.02)


def test_crash_loses_at_most_the_last_second(tmp_path):
    """A writer that is never closed (process killed): what was flushed reads back."""
    path = tmp_path / "crash.mcap"
    log = FlightLog(str(path), flush_interval_s=0.5)
    for i in range(500):  # 10 s at 50 Hz
        log.write("/tick", i * 0.02, {"i": i})
    assert log.wait_written()  # the writer thread has taken the queue (a crash loses that)
    # no close(): simulate a crash by copying the bytes on disk now, cut mid-record
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-7])
    ticks = [p["i"] for topic, _, p in read_log(str(cut)) if topic == "/tick"]
    assert ticks == list(range(len(ticks)))
    assert ticks[-1] * 0.02 >= 10.0 - 0.02 - 1.0
    log.close()


# ------------------------------------------------------------------ the writer thread
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from foxglove.messages import SceneUpdate

from offboard.analysis.flightlog import RecordQueue, TopicSpec

SCENE_SPEC = TopicSpec.of(SceneUpdate.get_schema())

REPO = Path(__file__).resolve().parents[1]


def test_full_queue_drops_the_oldest_scene_first_counts_per_topic_and_never_blocks():
    q = RecordQueue(max_bytes=1000)
    for k in range(5):
        q.put(("/scene", k), 100, essential=False)
        q.put(("/tick", k), 100, essential=True)
    assert q.bytes == 1000 and not q.dropped
    t = time.monotonic()
    for k in range(5, 8):
        q.put(("/tick", k), 100, essential=True)  # room made from the scene, oldest first
    assert q.dropped == {"/scene": 3}
    for k in range(8, 12):  # no scene left to drop: then the oldest of the rest
        q.put(("/tick", k), 100, essential=True)
    assert time.monotonic() - t < 0.05  # never waited
    assert q.dropped == {"/scene": 5, "/tick": 2} and q.dropped_essential == 2
    got = q.take()
    assert got == [("/tick", k) for k in range(2, 12)]  # in the order put
    assert q.bytes == 0 and q.peak_bytes == 1000


def test_a_slow_disk_that_fills_the_queue_loses_scene_first_and_the_end_record_counts_it(
        tmp_path):
    path = tmp_path / "slow.mcap"
    log = FlightLog(str(path), realtime=True, queue_bytes=40_000)
    log.declare("/scene", SCENE_SPEC)
    log.write("/mission", 0.0, {"name": "x"})
    assert log.wait_written()
    log.stall_writer_for_test(1.0)  # the writer's next write blocks for a second
    time.sleep(0.1)  # it has taken the (empty) queue and sleeps in its "write"
    t0 = time.monotonic()
    for i in range(400):  # 8 s of ticks, each with a scene as big, while the disk is stalled
        log.log_bytes("/scene", i * 0.02, b"s" * 60)
        log.write("/tick", i * 0.02, {"i": i, "pad": "x" * 40})
    assert time.monotonic() - t0 < 0.5  # the caller never waited for the disk
    log.close()
    dropped = log.dropped
    assert dropped.get("/scene", 0) > 0
    assert not log.incomplete() or dropped.get("/tick", 0) > 0
    msgs = list(read_log(str(path)))
    ticks = [m["i"] for topic, _t, m in msgs if topic == "/tick"]
    end = [m for topic, _t, m in msgs if topic == "/end"]
    assert len(end) == 1 and end[0]["dropped"] == dropped
    assert len(ticks) + dropped.get("/tick", 0) == 400
    assert end[0]["records"].get("/scene", 0) + dropped["/scene"] == 400
    assert ticks == sorted(ticks)


def test_a_device_that_refuses_every_write_stops_the_log_without_raising(tmp_path):
    """/dev/full: every write fails with ENOSPC, as a full disk's."""
    log = FlightLog("/dev/full", realtime=True)
    for i in range(200):
        log.write("/tick", i * 0.02, {"i": i})
        if i == 100:
            assert log.wait_written()
    log.close()
    stop = log.stopped
    assert stop is not None and "No space left on device" in stop.reason
    assert stop.lost == 200 and stop.lost_by_topic == {"/tick": 200}
    assert log.incomplete()
    assert log.summary() == ("log stopped at t=0.00s: No space left on device (/dev/full); "
                             "200 records lost")


def test_an_unwritable_path_fails_when_opened_not_in_flight(tmp_path):
    with pytest.raises(OSError):
        FlightLog(str(tmp_path / "no" / "such" / "dir" / "f.mcap"))


def _in_mount_namespace(script: str, *args: str, timeout_s: float = 60.0):
    """Run a Python script as root in a private mount namespace (a tmpfs or a loop device
    mounted there is seen by nobody else, and goes when it exits)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare for a private mount namespace")
    return subprocess.run(["unshare", "-m", "--propagation", "private", sys.executable, "-c",
                           script, *args], capture_output=True, text=True, timeout=timeout_s,
                          cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))


FULL_DISK = r"""
import json, os, subprocess, sys
from offboard.analysis.flightlog import FlightLog
disk, out = sys.argv[1], sys.argv[2]
subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", disk], check=True)
log = FlightLog(disk + "/f.mcap")
n = 0
for i in range(60_000):  # 20 minutes of 50 Hz ticks: the 2 MB fill long before
    log.write("/tick", i * 0.02, {"i": i, "x": [i * 1e-3, 2.0, 3.0],
                                  "noise": os.urandom(60).hex()})  # compresses to about half
    n += 1
    if log.stopped is not None and n > (log.stopped.t_s / 0.02) + 500:
        break  # and 500 records after it stopped
log.close(why="test")
subprocess.run(["cp", disk + "/f.mcap", out + "/f.mcap"], check=True)
print(json.dumps({"submitted": n, "summary": log.summary(), "t_s": log.stopped.t_s,
                  "lost": log.stopped.lost}))
"""


def test_a_disk_that_fills_mid_flight_leaves_a_readable_log_and_counts_every_lost_record(
        tmp_path):
    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir()
    out.mkdir()
    r = _in_mount_namespace(FULL_DISK, str(disk), str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["summary"].startswith(f"log stopped at t={res['t_s']:.2f}s: No space left on "
                                     f"device")
    assert res["summary"].endswith(f"; {res['lost']} records lost")
    msgs = list(read_log(str(out / "f.mcap")))  # the cut log reads back, up to its last chunk
    ticks = [m["i"] for topic, _t, m in msgs if topic == "/tick"]
    assert ticks == list(range(len(ticks))) and len(ticks) > 1000
    assert not any(topic == "/end" for topic, _t, _m in msgs)  # cut short: no /end
    assert ticks[-1] * 0.02 == pytest.approx(res["t_s"])  # where it says it stopped
    assert len(ticks) + res["lost"] == res["submitted"]  # nothing unaccounted for


STALLED_DISK = r"""
import json, os, subprocess, sys, threading, time
import numpy as np
from offboard.analysis.flightlog import FlightLog
disk, img = sys.argv[1], sys.argv[2]
# the whole process (its writer thread too) at SCHED_FIFO 20: above what the rest of the suite
# runs (flights' apps at 5, plants at 10; PX4 at 40-98 is confined to the last CPU), so what
# is measured is the writer's hold on the loop, not the machine's load. At 5, beside the
# suite, 34 runs saw the loop held up to 114 ms inside the freeze and 106 ms outside it (the
# other tests' processes at the same priority, which SCHED_FIFO does not preempt); at 50,
# 33 runs: 0.44 ms inside, 3.5 ms outside.
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
subprocess.run(["truncate", "-s", "32M", img], check=True)
subprocess.run(["mkfs.ext4", "-q", "-F", img], check=True)
subprocess.run(["mount", "-o", "loop", img, disk], check=True)
log = FlightLog(disk + "/f.mcap", realtime=True, decimals=5)
from foxglove.messages import SceneUpdate
from offboard.analysis.flightlog import TopicSpec
log.declare("/scene", TopicSpec.of(SceneUpdate.get_schema()))
frozen = {}
def freeze():  # from t = 1 s, the disk takes no write for 2 s
    time.sleep(1.0)
    frozen["t0"] = time.monotonic()
    subprocess.run(["fsfreeze", "-f", disk], check=True)
    time.sleep(2.0)
    frozen["flushed_in_freeze"] = log._writer.flushed_t_s
    subprocess.run(["fsfreeze", "-u", disk], check=True)
    frozen["t1"] = time.monotonic()
th = threading.Thread(target=freeze)
payload = {"vehicles": [{"est_m": [0.1234567, 0.2, 1.9], "setpoint": [0.01, 0.02, 0.0, 0.5]}] * 2}
late, at = [], []
t0 = time.monotonic(); nxt = t0
th.start()
for k in range(250):  # 5 s of a 50 Hz loop that logs a tick and a scene-sized record
    nxt += 0.02
    d = nxt - time.monotonic()
    if d > 0:
        time.sleep(d)
    now = time.monotonic()
    late.append(now - nxt); at.append(now)
    log.write("/tick", k * 0.02, dict(payload, k=k))
    log.log_bytes("/scene", k * 0.02, bytes(700))
th.join()
log.close()
late, at = np.array(late), np.array(at)
inside = (at >= frozen["t0"]) & (at <= frozen["t1"])
ticks = [m["k"] for topic, _t, m in __import__("offboard.analysis.flightlog", fromlist=["x"]).read_log(disk + "/f.mcap") if topic == "/tick"]
print(json.dumps({"late_in_ms": 1e3 * late[inside].max(), "n_in": int(inside.sum()),
                  "late_out_p99_ms": 1e3 * float(np.percentile(late[~inside], 99)),
                  "late_out_max_ms": 1e3 * float(late[~inside].max()),
                  "flushed_in_freeze_s": frozen["flushed_in_freeze"],
                  "freeze_from_s": frozen["t0"] - t0, "ticks": ticks,
                  "dropped": log.dropped, "summary": log.summary()}))
subprocess.run(["umount", disk], check=True)
"""


def test_a_disk_stalled_for_2s_does_not_delay_a_50hz_loop_and_its_records_arrive_after(
        tmp_path):
    """A real stall: an ext4 file system on a loop device, frozen (fsfreeze) for 2 s while a
    50 Hz loop logs to it. The writer thread blocks in its write; the loop does not."""
    if shutil.which("fsfreeze") is None or shutil.which("mkfs.ext4") is None:
        pytest.skip("needs fsfreeze and mkfs.ext4")
    disk = tmp_path / "disk"
    disk.mkdir()
    r = _in_mount_namespace(STALLED_DISK, str(disk), str(tmp_path / "img.ext4"))
    if r.returncode != 0 and "loop" in r.stderr:
        pytest.skip(f"no loop device: {r.stderr.strip()[-200:]}")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"FIGURE stalled disk: late in the 2 s freeze max {res['late_in_ms']:.2f} ms over "
          f"{res['n_in']} ticks; outside max {res['late_out_max_ms']:.2f} ms, p99 "
          f"{res['late_out_p99_ms']:.2f} ms")
    # the writer was held: nothing after the freeze's start reached the disk during it
    assert res["flushed_in_freeze_s"] <= res["freeze_from_s"] + 0.05
    assert res["n_in"] >= 95  # the loop ticked on through the freeze (2 s at 50 Hz)
    # held by the writer, the loop would be late by up to the whole 2 s freeze; it must be no
    # later in the freeze than the machine's own jitter outside it, or a period. At FIFO 20
    # beside a full suite, 30 runs: inside at most 5.4 ms (two over 1 ms), outside up to 32 ms
    jitter_ms = max(20.0, 2.0 * res["late_out_max_ms"])
    assert res["late_in_ms"] < jitter_ms, res
    # every record of those 2 s is in the log once the disk came back (the queue held them)
    assert res["ticks"] == list(range(250)) and res["dropped"] == {} and res["summary"] is None
