"""`offboard tune MISSION --rig RIG.yaml`: the rig `offboard identify` wrote becomes the
simulators' sim.truth (the draws are taken around it) while the controller keeps the mission's
declared values; a rig file that does not fit the mission is refused naming the file."""

from __future__ import annotations

from pathlib import Path

import yaml

from offboard import cli
from offboard.mission.loader import Mission
from offboard.mission.rig import differences, load_rig, mission_with_rig, with_rig
from offboard.mission.fields import MissionError

MISSION = """\
name: rig-tune
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.022, cable_lengths_m: [1.0]}
tasks:
  - {kind: hold, name: poke, duration_s: 6.0, swing_control: on}
  - {kind: land, duration_s: 4.0, swing_control: on}
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  truth: {vehicles: [{motor_time_constant_s: 0.03}]}
  disturbances: [{at_s: 1.0, body: load, swing_deg: 15}]
"""
RIG = """\
# as offboard identify --out writes it
vehicles:
- {hover_thrust: 0.44, attitude_time_constant_s: 0.18}
load:
  cable_lengths_m: [1.1]
  drag_n_s2_m2: 0.012
identified: {log: x.mcap, mission: identify}
"""


def test_the_rig_becomes_sim_truth_over_what_the_mission_states(tmp_path):
    rig_path = tmp_path / "rig.yaml"
    rig_path.write_text(RIG)
    data = yaml.safe_load(MISSION)
    out, mission, rig = mission_with_rig(data, str(rig_path))
    t = mission.sim.truth
    assert t.vehicles[0].hover_thrust == 0.44 and t.vehicles[0].attitude_time_constant_s == 0.18
    assert t.vehicles[0].motor_time_constant_s == 0.03  # the mission's own truth kept
    assert t.load.cable_lengths_m == (1.1,) and t.load.drag_n_s2_m2 == 0.012
    # what the controller is told stays as declared
    assert mission.vehicles[0].hover_thrust == 0.5 and mission.load.cable_lengths_m == (1.0,)
    assert data["sim"]["truth"] == {"vehicles": [{"motor_time_constant_s": 0.03}]}  # no aliasing
    declared = Mission.model_validate(data)
    assert differences(declared, rig) == [
        "vehicles[0].hover_thrust: rig 0.44, mission 0.5",
        "load.cable_lengths_m[0]: rig 1.1 m, mission 1 m"]


def test_a_rig_that_does_not_fit_is_refused_naming_the_file(tmp_path, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(MISSION)
    bad = tmp_path / "bad-rig.yaml"
    bad.write_text("vehicles:\n- {hover_thrust: 1.5}\n")
    rc = cli.main(["tune", str(m), "--rig", str(bad), "--out", str(tmp_path / "out"),
                   "--budget", "1", "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "bad-rig.yaml" in err and "hover_thrust" in err, err
    two = tmp_path / "two.yaml"
    two.write_text("vehicles:\n- {hover_thrust: 0.4}\n- {hover_thrust: 0.4}\n")
    try:
        with_rig(yaml.safe_load(MISSION), load_rig(str(two)), str(two))
        raise AssertionError("two vehicles laid over one")
    except MissionError as exc:
        assert "2 vehicle(s), the mission 1" in str(exc)
    other = tmp_path / "other.yaml"
    other.write_text("gains: {kp: 1}\n")
    try:
        load_rig(str(other))
        raise AssertionError("not a rig file")
    except MissionError as exc:
        assert "vehicles" in str(exc)


def test_tune_flies_the_rig(tmp_path, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(MISSION)
    rig_path = tmp_path / "rig.yaml"
    rig_path.write_text(RIG)
    rc = cli.main(["tune", str(m), "--rig", str(rig_path), "--out", str(tmp_path / "out"),
                   "--budget", "2", "--draws", "1", "--held-out", "1", "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc in (0, 1), err
    assert f"flying the rig of {rig_path}" in err
    assert "vehicles[0].hover_thrust: rig 0.44, mission 0.5" in err
    assert Path(tmp_path / "out" / "gains.yaml").exists()
