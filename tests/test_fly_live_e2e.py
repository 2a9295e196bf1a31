"""`offboard fly --live` against `sitl-plant` over loopback: a Foxglove WebSocket client sees
the scene of the real flight (one vehicle entity per vehicle, one line per cable, >= 10 Hz) and
its services do what `offboard ctl` does, with the same events in the flight log."""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys

import pytest

from fly_helpers import REPO, FlyRig, events, wait_until
from foxglove_client import FoxgloveClient, protobuf_class

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

TASKS = ("  - kind: takeoff\n    height_m: 1.0\n    duration_s: 4\n"
         "  - kind: hold\n    name: watch\n    duration_s: 30\n    swing_control: off\n"
         "  - kind: land\n    duration_s: 4\n")


def ctl(rig: FlyRig, *words) -> dict:
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "ctl", *words, "--port",
                        str(rig.ctl_port)], cwd=REPO, capture_output=True, text=True,
                       timeout=20)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_live_view_of_a_flight_and_its_services_do_what_ctl_does(tmp_path):
    with FlyRig(tmp_path, 2, TASKS, name="live", fly_args=("--live", "127.0.0.1:0")) as rig:
        rig.start_plant().start_fly(timeout_s=60)
        assert wait_until(lambda: "ws://127.0.0.1:" in rig.fly_err.read_text(), 10), rig.tail()
        url = re.search(r"ws://127\.0\.0\.1:\d+", rig.fly_err.read_text()).group(0)
        rig.wait_mission_time(5.0)  # in the hold, swing control off

        async def viewer():
            c = await FoxgloveClient.connect(url)
            assert await c.pump_until(lambda: {"/scene", "/control"} <= c.topics()
                                      and "swing_on" in c.services, 10), c.topics()
            assert c.topic_channel("/scene")["schemaName"] == "foxglove.SceneUpdate"
            await c.subscribe(["/scene", "/control"])
            await c.pump(3.0)
            scenes = [m for m in c.messages if m[0] == "/scene"]
            rate = (len(scenes) - 1) / (scenes[-1][3] - scenes[0][3])
            assert rate >= 10.0, f"scene at {rate:.1f} Hz"
            cls = protobuf_class(c.topic_channel("/scene")["schema"], "foxglove.SceneUpdate")
            ents = cls.FromString(scenes[-1][2]).entities
            assert sorted(e.id for e in ents if e.id.startswith("vehicle/")) == \
                ["vehicle/q1", "vehicle/q2"]
            assert sum(len(e.lines) for e in ents if e.id.startswith("cable/")) == 2
            assert c.json_of("/control")[-1][1]["swing_on"] is False

            # the Foxglove service and offboard ctl: the same answer, the same kind of event
            answer = await c.call("swing_on", {})
            assert answer == {"ok": True, "swing_control": True}
            assert await c.pump_until(lambda: c.json_of("/control")[-1][1]["swing_on"], 2.0)
            await c.pump(1.0)
            assert ctl(rig, "swing", "off") == {"ok": True, "swing_control": False}
            assert await c.pump_until(lambda: not c.json_of("/control")[-1][1]["swing_on"],
                                      2.0)
            status = await c.call("status", {})
            assert status["ok"] and status["live"]["viewers"] >= 1
            assert (await c.call("land", {})) == {"ok": True}
            assert await c.pump_until(lambda: c.json_of("/control")[-1][1]["kind"] == "land",
                                      2.0)
            await c.close()

        asyncio.run(viewer())
        assert rig.wait_exit(60) == 0, rig.tail()
    evs = events(rig.log_path)
    on, off = [e for e in evs if e["kind"] == "swing_switch"][:2]
    assert (on["on"], off["on"]) == (True, False)
    assert on["source"] == off["source"] == "operator"
    assert set(on) == set(off)
    assert (on["text"], off["text"]) == ("swing control on (operator)",
                                         "swing control off (operator)")
    land = [e for e in evs if e["kind"] == "land"]
    assert land and "offboard ctl land" in land[0]["text"], land  # ctl's own words
    t_land = land[0]["t_s"]
    assert t_land < 4 + 30 - 5  # well before the hold's end

    # the flight replayed with the plant's truth log: true tensions on /tension
    proc = subprocess.Popen([sys.executable, "-m", "offboard.cli", "replay",
                             str(rig.log_path), "--truth", str(rig.truth_path), "--live",
                             "127.0.0.1:0", "--pace", "10"], cwd=REPO,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while "ws://" not in line:
            line = proc.stderr.readline()
            assert line, "replay ended before serving"
        replay_url = re.search(r"ws://127\.0\.0\.1:\d+", line).group(0)

        async def replay_viewer():
            c = await FoxgloveClient.connect(replay_url)
            assert await c.pump_until(lambda: "/tension" in c.topics(), 10), c.topics()
            await c.subscribe(["/tension"])
            await c.pump_until(lambda: any(all((x["tension_n"] or 0) > 0 for x in m["cables"])
                                           for _ns, m in c.json_of("/tension")[-5:]), 20)
            await c.close()
            return [m for _ns, m in c.json_of("/tension")]

        tensions = asyncio.run(replay_viewer())
        assert proc.wait(60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert tensions and all(m["source"] == "plant" for m in tensions)
    hanging = [m for m in tensions if all((c["tension_n"] or 0) > 0 for c in m["cables"])]
    assert hanging, tensions[:3]  # the load hung from both cables at some point replayed
