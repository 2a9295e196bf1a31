"""The live view's scene and series (pure), the server's address rules, and the flight log
through foxglove-sdk: foxglove schemas in a log of `offboard sim`, read back by the `mcap`
reader, wall-clock log times with mission time as a field, and logs of the old format (mission
time as log time, schemaless JSON) still read by report, plot and the trace reader."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove.messages import FrameTransforms, SceneUpdate

from offboard.analysis.flightlog import FlightLog, read_log
from offboard.analysis.logtrace import load_log
from offboard.live.scene import (SceneSetup, cable_slack, frame_transforms, frame_view,
                                 scene_update, series)
from offboard.live.server import exposure_warning, parse_address

REPO = Path(__file__).resolve().parents[1]


def decoder(schema_data: bytes, name: str):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


SCENE = decoder(SceneUpdate.get_schema().data, "foxglove.SceneUpdate")
TF = decoder(FrameTransforms.get_schema().data, "foxglove.FrameTransforms")

SETUP = SceneSetup(("q1", "q2"), (1.0, 1.0), 0.022, (-2.5, -2.5, -0.3), (2.5, 2.5, 3.0))


def tick(load=(0.0, 0.0, 1.0), veh=((-0.5, 0.0, 1.866), (0.5, 0.0, 1.866))):
    return {"task": "hold1", "kind": "hold", "segment": 1, "task_index": 1, "progress": 0.5,
            "swing_on": True, "swing_requested": True, "load_on_floor": False,
            "load_ref_m": np.array([0.0, 0.0, 1.0]), "load_est_m": np.array(load),
            "loop": {"late_ms": 0.3, "overruns": 0},
            "vehicles": [{"setpoint": [0.0, 0.1, 0.0, 0.5], "ref_m": np.array(v),
                          "rho_ref_m": np.subtract((0.0, 0.0, 1.0), v), "est_m": np.array(v),
                          "est_v_m_s": (0.0, 0.0, 0.0)} for v in veh]}


def truth(tension=(0.125, 0.125), veh=((-0.5, 0.0, 1.866), (0.5, 0.0, 1.866)),
          load=(0.0, 0.0, 1.0)):
    return {"load_m": load, "tension_n": list(tension),
            "vehicles": [{"p_m": v, "q": (1.0, 0.0, 0.0, 0.0)} for v in veh]}


def entities(update) -> dict:
    return {e.id: e for e in SCENE.FromString(update.encode()).entities}


def test_scene_has_a_vehicle_entity_per_vehicle_and_a_line_per_cable():
    view = frame_view(SETUP, 3.0, tick(), truth())
    ents = entities(scene_update(SETUP, view, 10**18))
    vehicles = [e for k, e in ents.items() if k.startswith("vehicle/")]
    cables = [e for k, e in ents.items() if k.startswith("cable/")]
    assert len(vehicles) == 2 and len(cables) == 2
    assert all(len(e.lines) == 1 and len(e.cubes) == 0 for e in cables)
    assert [e.texts[0].text for e in vehicles] == ["q1", "q2"]  # names as labels
    assert all(len(e.cubes) == 1 and len(e.arrows) == 1 for e in vehicles)
    # the cable runs from its vehicle to the load
    pts = [(p.x, p.y, p.z) for p in ents["cable/q1"].lines[0].points]
    assert pts[0] == pytest.approx((-0.5, 0.0, 1.866)) and pts[-1] == pytest.approx((0, 0, 1))
    assert {"load", "load_ref", "geofence", "vehicle_ref/q1", "vehicle_ref/q2"} <= set(ents)
    assert len(ents["geofence"].lines[0].points) == 24  # 12 edges
    assert all(e.frame_id == "world" and e.timestamp.seconds == 10**9 for e in ents.values())


def test_cable_colour_follows_tension_and_slack_is_drawn_dashed_grey():
    nominal = SETUP.nominal_tension_n
    view = frame_view(SETUP, 3.0, tick(), truth(tension=(nominal, 0.0)))
    ents = entities(scene_update(SETUP, view, 0))
    taut, slack = ents["cable/q1"].lines[0], ents["cable/q2"].lines[0]
    assert taut.color.g == pytest.approx(1.0) and taut.color.r == 0 and taut.color.b == 0
    assert len(taut.points) == 2 and taut.type == 0  # a strip: vehicle -> load
    assert slack.type == 2 and len(slack.points) > 4  # a list of dashes
    assert slack.color.r == slack.color.g == slack.color.b  # grey
    hot = entities(scene_update(SETUP, frame_view(SETUP, 3.0, tick(),
                                                  truth(tension=(2 * nominal, 0.1))), 0))
    assert hot["cable/q1"].lines[0].color.r == pytest.approx(1.0)
    # no tension known (a flight without truth): slack judged from the cable's length
    near = ((-0.2, 0.0, 1.3), (0.5, 0.0, 1.866))
    view = frame_view(SETUP, 3.0, tick(veh=near))
    assert cable_slack(SETUP, view, 0) is True and cable_slack(SETUP, view, 1) is False


def test_attitude_from_truth_else_vehicle_else_setpoint():
    q = (math.cos(0.2), math.sin(0.2), 0.0, 0.0)
    tr = truth()
    tr["vehicles"][0]["q"] = q
    view = frame_view(SETUP, 0.0, tick(), tr)
    cube = entities(scene_update(SETUP, view, 0))["vehicle/q1"].cubes[0]
    assert (cube.pose.orientation.w, cube.pose.orientation.x) == pytest.approx(q[:2])
    t = tick()
    t["vehicles"][1]["est_q_wxyz"] = list(q)  # measured by mocap
    t["vehicles"][0]["est_q_wxyz"] = None  # this body's source has no attitude
    view = frame_view(SETUP, 0.0, t)
    assert view.vehicles[1].attitude_source == "mocap"
    assert view.vehicles[0].attitude_source == "setpoint"  # pitch 0.1 rad commanded
    w, x, y, z = view.vehicles[0].q_wxyz
    assert 2 * math.asin(y) == pytest.approx(0.1)
    tf = TF.FromString(frame_transforms(view, 0).encode())
    assert [t.child_frame_id for t in tf.transforms] == ["q1", "q2", "load"]


def test_missing_estimates_leave_entities_out_instead_of_drawing_nan():
    t = tick()
    t["load_est_m"] = [None, None, None]  # a log's NaN
    t["vehicles"][1]["est_m"] = None
    view = frame_view(SETUP, 0.0, t)
    ents = entities(scene_update(SETUP, view, 0))
    assert "vehicle/q1" in ents and "vehicle/q2" not in ents
    assert not any(k.startswith("cable/") for k in ents) and "load" not in ents
    s = series(SETUP, view, t)
    assert s["/swing"]["cables"][0]["swing_deg"] is None
    json.dumps(s, allow_nan=False)  # nothing a JSON reader would choke on


def test_series_swing_tension_setpoint_health_control():
    veh = ((-0.5, 0.0, 1.866), (0.5, 0.0, 1.866))
    swung = ((0.1, 0.0, 1.0 - 0.0))  # the load moved 0.1 m sideways
    view = frame_view(SETUP, 5.0, tick(load=swung, veh=veh), truth(veh=veh, load=swung))
    s = series(SETUP, view, tick())
    cab = s["/swing"]["cables"]
    assert cab[0]["ref_deg"] == pytest.approx(30.0, abs=0.1)  # the formation's cone
    assert cab[0]["angle_deg"] > 30.0 > cab[1]["angle_deg"]
    assert s["/swing"]["max_swing_deg"] == pytest.approx(max(c["swing_deg"] for c in cab))
    assert s["/tension"]["source"] == "sim" and s["/tension"]["cables"][0]["tension_n"] == 0.125
    assert s["/setpoint"]["vehicles"][0]["pitch_deg"] == pytest.approx(math.degrees(0.1))
    assert s["/health"]["loop_late_ms"] == 0.3
    assert s["/health"]["mocap_sender"] is None  # a simulation has no sender to pin
    flown = dict(tick(), mocap_sender="127.0.0.1:40000", mocap_dropped=12)
    h = series(SETUP, view, flown)["/health"]
    assert (h["mocap_sender"], h["mocap_dropped"]) == ("127.0.0.1:40000", 12)
    assert s["/control"] == {"t_s": 5.0, "swing_on": True, "swing_requested": True,
                             "task": "hold1", "kind": "hold", "task_index": 1, "segment": 1,
                             "progress": 0.5, "load_on_floor": False}
    assert "/tension" not in series(SETUP, frame_view(SETUP, 5.0, tick()), tick())


def test_address_rules_and_the_warning_off_loopback():
    assert parse_address(None) == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("localhost") == ("localhost", 8765)
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_address("127.0.0.1:x")
    assert exposure_warning("127.0.0.1", 8765) is None
    assert exposure_warning("::1", 8765) is None
    assert "anyone" in exposure_warning("0.0.0.0", 8765)


# ------------------------------------------------------------------------------ logs
MISSION = """\
name: logcheck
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
  - {kind: hold, duration_s: 2}
  - {kind: land, duration_s: 3}
"""


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("simlog")
    (d / "m.yaml").write_text(MISSION)
    t0 = time.time()
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "sim", str(d / "m.yaml"),
                          "--log", str(d / "new.mcap"), "--quiet"], capture_output=True,
                         text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    return d, t0


def test_sim_log_carries_foxglove_schemas_and_reads_back_with_mcap(sim_log):
    from mcap.reader import make_reader

    d, t0 = sim_log
    with open(d / "new.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert schemas["/scene"].name == "foxglove.SceneUpdate"
        assert schemas["/scene"].encoding == "protobuf"
        assert schemas["/tf"].name == "foxglove.FrameTransforms"
        for topic in ("/swing", "/tension", "/setpoint", "/health", "/control", "/tick"):
            assert schemas[topic].encoding == "jsonschema", topic
        assert "cables" in json.loads(schemas["/swing"].data)["properties"]
        scenes, controls = [], []
        for schema, channel, message in reader.iter_messages(topics=["/scene", "/control"]):
            if channel.topic == "/scene":
                scenes.append((message.log_time, SCENE.FromString(message.data)))
            else:
                controls.append((message.log_time, json.loads(message.data)))
    assert len(scenes) >= 8 * 25 * 0.9  # 8 s of mission at 25 Hz
    ids = {e.id for e in scenes[len(scenes) // 2][1].entities}
    assert {"vehicle/q1", "vehicle/q2", "cable/q1", "cable/q2", "load"} <= ids
    # log times: the wall clock (of mission time 0, plus the mission time); t_s: mission time
    ns, first = controls[0]
    assert abs(ns / 1e9 - t0) < 60 and first["t_s"] == pytest.approx(0.0, abs=0.03)
    ns1, last = controls[-1]
    assert (ns1 - ns) / 1e9 == pytest.approx(last["t_s"] - first["t_s"], abs=1e-6)


class OldFlightLog:
    """The log format before foxglove-sdk: mcap's writer, unchunked, schemaless JSON, mission
    time as the log time (kept here to write logs as old flights left them)."""

    def __init__(self, path):
        from mcap.writer import CompressionType, Writer

        self._file = open(path, "wb")
        self._w = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._w.start(profile="", library="coop-load")
        self._schema = self._w.register_schema(
            name="coop_load.Message", encoding="jsonschema",
            data=json.dumps({"type": "object", "additionalProperties": True}).encode())
        self._ch: dict = {}
        self._seq = 0

    def write(self, topic, t_s, payload):
        from offboard.analysis.flightlog import clean

        if topic not in self._ch:
            self._ch[topic] = self._w.register_channel(topic=topic, message_encoding="json",
                                                       schema_id=self._schema)
        self._seq += 1
        ns = max(0, int(t_s * 1e9))
        self._w.add_message(self._ch[topic], log_time=ns, publish_time=ns, sequence=self._seq,
                            data=json.dumps(clean(payload)).encode())

    def close(self):
        self._w.finish()
        self._file.close()


def test_old_and_new_logs_give_the_same_trace_report_and_plots(sim_log, tmp_path):
    from offboard.cli import main
    from offboard.mission.loader import load_mission
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.sim.lockstep import LockstepSim

    d, _ = sim_log
    mission = load_mission(str(d / "m.yaml"))
    old = OldFlightLog(tmp_path / "old.mcap")
    old.write("/mission", 0.0, {"name": mission.name, "vehicles": list(mission.vehicle_names),
                                "mode": "sim", "text": MISSION})
    LockstepSim(flight_plan(mission), plant_params(mission), sim_config(mission),
                log=old).run()
    old.close()
    a, b = load_log(str(tmp_path / "old.mcap")), load_log(str(d / "new.mcap"))
    assert a.source == b.source == "truth"
    assert a.t_end_s == pytest.approx(b.t_end_s) and len(a.trace.t_s) == len(b.trace.t_s)
    np.testing.assert_allclose(a.trace.t_s, b.trace.t_s)
    np.testing.assert_allclose(a.trace.load_m, b.trace.load_m)
    np.testing.assert_allclose(a.trace.tension_n, b.trace.tension_n)
    assert [e["kind"] for e in a.events] == [e["kind"] for e in b.events]
    for log in ("old.mcap", str(d / "new.mcap")):
        path = str(tmp_path / log) if log == "old.mcap" else log
        out = tmp_path / (Path(log).stem + ".json")
        assert main(["report", path, "--out", str(out)]) == 0
        rep = json.loads(out.read_text())
        assert rep["source"] == "truth" and rep["segments"]
        figs = tmp_path / (Path(log).stem + "_figs")
        assert main(["plot", path, "--out", str(figs)]) == 0
        assert list(figs.glob("*.png"))


def test_flight_log_without_a_file_still_carries_the_channels(tmp_path):
    log = FlightLog(None)
    log.write("/tick", 0.5, {"x": 1.0})  # no sink: goes nowhere, does not fail
    log.close()
    with FlightLog(str(tmp_path / "a.mcap"), anchor_wall_s=1000.0) as log:
        log.write("/event", 2.5, {"kind": "x", "t_s": 2.5})
    [(topic, t, msg), end] = list(read_log(str(tmp_path / "a.mcap")))
    assert (topic, t, msg["kind"]) == ("/event", 2.5, "x")
    assert end[0] == "/end" and end[2]["records"] == {"/event": 1}  # closed, not cut short
    from mcap.reader import make_reader

    with open(tmp_path / "a.mcap", "rb") as f:
        first = next(iter(make_reader(f).iter_messages()))[2]
    assert first.log_time == 1002_500_000_000