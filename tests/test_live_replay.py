"""`offboard replay LOG --live`: a log of either format (the new one written through
foxglove-sdk, the old one with mission time as log time) plays to a Foxglove client as the
scene, at the pace asked, and exits when done."""

from __future__ import annotations

import asyncio
import re
import subprocess
import sys
import threading
import time

import pytest

from foxglove_client import FoxgloveClient, protobuf_class
from test_live_scene import MISSION, OldFlightLog

from offboard.mission.loader import load_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim.lockstep import LockstepSim
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    (d / "m.yaml").write_text(MISSION)
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "sim", str(d / "m.yaml"),
                          "--log", str(d / "new.mcap"), "--quiet"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    mission = load_mission(str(d / "m.yaml"))
    old = OldFlightLog(d / "old.mcap")
    old.write("/mission", 0.0, {"name": mission.name, "vehicles": list(mission.vehicle_names),
                                "mode": "sim", "text": MISSION})
    LockstepSim(flight_plan(mission), plant_params(mission), sim_config(mission),
                log=old).run()
    old.close()
    return d


@pytest.mark.parametrize("which", ["new", "old"])
def test_replay_serves_the_scene_of_a_log_at_its_pace(logs, which):
    pace = 4.0  # 8 s of mission in about 2 s
    proc = subprocess.Popen([sys.executable, "-m", "offboard.cli", "replay",
                             str(logs / f"{which}.mcap"), "--live", "127.0.0.1:0", "--pace",
                             str(pace)], cwd=REPO, stderr=subprocess.PIPE, text=True)
    lines, got = [], threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            if "ws://" in line:
                got.set()
        got.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert got.wait(30), "".join(lines)
        url = re.search(r"ws://127\.0\.0\.1:\d+", "".join(lines)).group(0)
        t_start = time.monotonic()

        async def viewer():
            c = await FoxgloveClient.connect(url)
            assert await c.pump_until(lambda: {"/scene", "/control", "/tick"} <= c.topics(),
                                      10)
            assert not c.services  # a replay has nothing to control
            await c.subscribe(["/scene", "/control"])
            await c.pump(1.0)
            await c.close()
            return c

        c = asyncio.run(viewer())
        assert proc.wait(30) == 0, "".join(lines)
        wall = time.monotonic() - t_start
    finally:
        if proc.poll() is None:
            proc.kill()
    scenes = [m for m in c.messages if m[0] == "/scene"]
    assert len(scenes) >= 10
    cls = protobuf_class(c.topic_channel("/scene")["schema"], "foxglove.SceneUpdate")
    ids = {e.id for e in cls.FromString(scenes[-1][2]).entities}
    assert {"vehicle/q1", "vehicle/q2", "cable/q1", "cable/q2", "load", "geofence"} <= ids
    # mission time in the series runs `pace` times as fast as the wall clock
    ctl = [(rx, m["t_s"]) for (_t, _ns, _d, rx), (_, m) in
           zip([x for x in c.messages if x[0] == "/control"], c.json_of("/control"))]
    (rx0, t0), (rx1, t1) = ctl[0], ctl[-1]
    assert (t1 - t0) / (rx1 - rx0) == pytest.approx(pace, rel=0.35)
    # the pace is asserted above; this only says the replay ends (11.0 s was seen on the busy
    # machine while PX4 SITL ran at real-time priority beside it)
    assert wall < 8.0 / pace + 12.0
    assert any(line.startswith("replayed") for line in lines)


def test_a_named_truth_log_without_truth_for_the_ticks_is_refused(logs, tmp_path):
    """`--truth FILE` the user named: no /truth in it (here a junk file and a sim log) is
    exit 2 with why, before any viewer is served, not the estimate shown as if true."""
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log\n")
    for truth in (junk, logs / "new.mcap"):
        r = subprocess.run([sys.executable, "-m", "offboard.cli", "replay",
                            str(logs / "new.mcap"), "--truth", str(truth), "--live",
                            "127.0.0.1:0", "--pace", "100"], cwd=REPO, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, (r.returncode, r.stderr)
        assert f"--truth {truth}: no plant truth in it" in r.stderr, r.stderr
        assert "replayed" not in r.stderr
