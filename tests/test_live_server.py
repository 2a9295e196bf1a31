"""`offboard sim --live`: a real WebSocket client speaking the Foxglove protocol (the
subprotocol the SDK serves) reads the advertised channels and schemas, subscribes, gets the
scene at >= 10 Hz with one vehicle entity per vehicle and one line per cable, and switches
swing control, lands, through the Foxglove services: the controller's state changes in the
next ticks and the flight log has the same events `offboard ctl` leaves. A stuck viewer does
not slow the paced sim down; the SDK drops its messages and the session counts it."""

from __future__ import annotations

import asyncio
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from foxglove_client import SUBPROTOCOL, FoxgloveClient, protobuf_class
from offboard.analysis.flightlog import read_log

REPO = Path(__file__).resolve().parents[1]

MISSION = """\
name: livecheck
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://127.0.0.1:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
  - {name: q2, mocap_body: quad2, connection: "udpin://127.0.0.1:14541", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.022, cable_lengths_m: [1.0, 1.0],
       formation_half_angle_deg: 30, formation_axis_deg: 0}
mocap: {source: vicon, host: 127.0.0.1, port: 51001}
tasks:
  - {kind: takeoff, height_m: 1.0, duration_s: 3}
  - {kind: hold, name: watch, duration_s: %(hold)s, swing_control: off}
  - {kind: land, duration_s: 3}
"""


class LiveSim:
    """`offboard sim MISSION --live 127.0.0.1:0` in a child process; its URL from stderr."""

    def __init__(self, folder: Path, hold_s: float, extra=()):
        (folder / "m.yaml").write_text(MISSION % {"hold": hold_s})
        self.log = folder / "live.mcap"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "offboard.cli", "sim", str(folder / "m.yaml"), "--live",
             "127.0.0.1:0", "--quiet", "--log", str(self.log), *extra],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr: list[str] = []
        self.url = None
        got = threading.Event()

        def read():
            for line in self.proc.stderr:
                self.stderr.append(line)
                m = re.search(r"ws://127\.0\.0\.1:\d+", line)
                if m and self.url is None:
                    self.url = m.group(0)
                    got.set()
            got.set()

        threading.Thread(target=read, daemon=True).start()
        assert got.wait(60) and self.url, "".join(self.stderr)
        self.t_start = time.monotonic()

    def wait(self, timeout_s: float = 120) -> int:
        try:
            return self.proc.wait(timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def live_sim(tmp_path):
    sims = []

    def start(hold_s, extra=()):
        s = LiveSim(tmp_path, hold_s, extra)
        sims.append(s)
        return s

    yield start
    for s in sims:
        s.stop()


def test_viewer_sees_the_scene_and_switches_swing_control_and_lands(live_sim):
    sim = live_sim(hold_s=30)

    async def session():
        c = await FoxgloveClient.connect(sim.url)
        assert c.ws.subprotocol == SUBPROTOCOL
        want = {"/scene", "/tf", "/swing", "/tension", "/setpoint", "/health", "/control",
                "/tick", "/event"}
        assert await c.pump_until(lambda: want <= c.topics() and len(c.services) >= 5, 10), \
            (c.topics(), list(c.services))
        assert c.server_info["name"] == "offboard sim livecheck"
        assert {"services", "parameters"} <= set(c.server_info["capabilities"])
        scene_ch, tf_ch = c.topic_channel("/scene"), c.topic_channel("/tf")
        assert (scene_ch["encoding"], scene_ch["schemaName"]) == ("protobuf",
                                                                 "foxglove.SceneUpdate")
        assert (tf_ch["schemaName"], c.topic_channel("/swing")["schemaEncoding"]) == \
            ("foxglove.FrameTransforms", "jsonschema")
        assert {"swing_on", "swing_off", "swing", "land", "abort"} <= set(c.services)
        await c.subscribe(["/scene", "/control", "/swing"])
        # into the hold, swing control off (the task says so)
        assert await c.pump_until(lambda: any(m["kind"] == "hold" for _, m in
                                              c.json_of("/control")), 20)
        await c.pump(0.2)
        n0 = len(c.messages)
        await c.pump(3.0)
        scenes = [m for m in c.messages[n0:] if m[0] == "/scene"]
        rate = (len(scenes) - 1) / (scenes[-1][3] - scenes[0][3])
        assert rate >= 10.0, f"scene at {rate:.1f} Hz"
        cls = protobuf_class(scene_ch["schema"], "foxglove.SceneUpdate")
        ents = cls.FromString(scenes[-1][2]).entities
        vehicles = [e for e in ents if e.id.startswith("vehicle/")]
        cables = [e for e in ents if e.id.startswith("cable/")]
        assert sorted(e.id for e in vehicles) == ["vehicle/q1", "vehicle/q2"]
        assert len(cables) == 2 and sum(len(e.lines) for e in cables) == 2
        assert c.json_of("/control")[-1][1]["swing_on"] is False
        assert (await c.get_parameters(["swing_control"]))[0]["value"] is False

        answer = await c.call("swing_on", {})
        assert answer == {"ok": True, "swing_control": True}
        t_call = c.json_of("/control")[-1][1]["t_s"]
        assert await c.pump_until(lambda: c.json_of("/control")[-1][1]["swing_on"], 2.0)
        t_on = next(m["t_s"] for _, m in c.json_of("/control") if m["swing_on"])
        assert t_on - t_call <= 0.1  # the next ticks (50 Hz), not some later time
        assert (await c.get_parameters(["swing_control"]))[0]["value"] is True
        bad = await c.call("swing", {"on": "yes"})
        assert bad["ok"] is False and "on" in bad["error"]
        # the parameter sets it too (the same request as `offboard ctl swing off`)
        assert (await c.set_parameters({"swing_control": False}))[0]["value"] is False
        assert await c.pump_until(lambda: not c.json_of("/control")[-1][1]["swing_on"], 2.0)
        assert (await c.call("swing", {"on": True}))["ok"] is True

        assert (await c.call("land", {}))["ok"] is True
        assert await c.pump_until(lambda: c.json_of("/control")[-1][1]["kind"] == "land", 2.0)
        await c.close()

    asyncio.run(session())
    assert sim.wait() == 0, "".join(sim.stderr)
    events = [m for topic, _t, m in read_log(str(sim.log)) if topic == "/event"]
    switches = [e for e in events if e["kind"] == "swing_switch"]
    assert switches and switches[0]["source"] == "operator" and switches[0]["on"] is True
    assert any(e["kind"] == "land" and "operator" in e["text"] for e in events), events
    # it landed 30 s early: the whole run was much shorter than the mission
    assert time.monotonic() - sim.t_start < 3 + 30


def test_stuck_viewer_does_not_slow_the_flight(live_sim):
    """A viewer that subscribes to everything and then never reads: the sim keeps its pace
    (1x), the SDK drops the viewer's oldest messages, the session counts it.

    40 s of mission: the server's socket buffer grows to 4 MB on loopback (tcp_wmem), which
    holds about 15 s of everything (270 kB/s) before the SDK's outbox fills; with 20 s the
    outbox filled in most runs but not in one of seven suite runs ("fell behind 0 times")."""
    sim = live_sim(hold_s=34, extra=("--pace", "1"))

    async def stuck():
        import websockets

        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fills in no time
        sock.connect(("127.0.0.1", int(sim.url.rsplit(":", 1)[1])))
        sock.setblocking(False)
        c = FoxgloveClient(await websockets.connect(sim.url, sock=sock, max_size=None,
                                                    subprotocols=[SUBPROTOCOL]))
        await c.pump_until(lambda: "/scene" in c.topics() and "/tick" in c.topics(), 10)
        await c.subscribe(sorted(c.topics()))
        return c

    loop = asyncio.new_event_loop()
    client = loop.run_until_complete(stuck())  # then the loop never runs again: stuck
    try:
        assert sim.wait() == 0, "".join(sim.stderr)
        wall = time.monotonic() - sim.t_start
    finally:
        client.ws.transport.abort()
        loop.close()
    assert wall < 40 * 1.25 + 2, f"40 s of mission took {wall:.1f} s with a stuck viewer"
    summary = [ln for ln in sim.stderr if ln.startswith("live view:") and "fell behind" in ln]
    assert summary, "".join(sim.stderr)
    behind = int(re.search(r"fell behind (\d+) time", summary[0]).group(1))
    assert behind >= 1, summary[0]



def test_serving_beyond_loopback_warns_that_anyone_can_land(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION % {"hold": 1})
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "sim", str(tmp_path / "m.yaml"),
                          "--live", "0.0.0.0:0", "--pace", "20", "--quiet"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    warning = [ln for ln in out.stderr.splitlines() if ln.startswith("WARNING")]
    assert warning and "0.0.0.0" in warning[0] and "land" in warning[0], out.stderr
    quiet = subprocess.run([sys.executable, "-m", "offboard.cli", "sim",
                            str(tmp_path / "m.yaml"), "--live", "127.0.0.1:0", "--pace", "20",
                            "--quiet"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 0 and "WARNING" not in quiet.stderr, quiet.stderr
    bad = subprocess.run([sys.executable, "-m", "offboard.cli", "sim", str(tmp_path / "m.yaml"),
                          "--live", "127.0.0.1:x"], cwd=REPO, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "HOST:PORT" in bad.stderr
