"""`--gains FILE`: a gains file overrides the mission's gains (and control) for one run, validated
like the mission, with file:line:column errors naming the file a field is in."""

from __future__ import annotations

import json

import pytest

from offboard import cli
from offboard.analysis.flightlog import read_log
from offboard.mission.gains_file import load_mission_with_gains, with_gains
from offboard.mission.loader import MissionError, load_mission
from offboard.mission.plan import flight_plan

_MISSION = """name: gains-test
vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540
    mass_kg: 0.5
    hover_thrust: 0.5
load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0]
gains:
  ki: 0.2
control:
  swing_limit_deg: 40
tasks:
  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: 8
    swing_control: on
  - kind: land
    duration_s: 5
    swing_control: on
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  disturbances:
    - {at_s: 1.0, body: load, swing_deg: 15}
"""

# swing control all but off: a weak swing D term only, no swing P
_SOFT = """# gains for a test
gains:
  kp_load: 0
  kd_load: 0.05
control:
  feedforward_lead_s: 0.05
"""


@pytest.fixture
def files(tmp_path):
    m = tmp_path / "m.yaml"
    m.write_text(_MISSION)
    g = tmp_path / "gains.yaml"
    g.write_text(_SOFT)
    return m, g


def test_gains_file_overrides_field_by_field(files):
    m, g = files
    plain = load_mission(m)
    tuned = load_mission_with_gains(str(m), str(g))
    assert tuned.gains.kp_load == (0.0, 0.0) and tuned.gains.kd_load == (0.05, 0.05)
    assert tuned.gains.ki == plain.gains.ki == (0.2, 0.2, 0.2)  # the mission's, not a default
    assert tuned.gains.kp == plain.gains.kp
    assert tuned.control.feedforward_lead_s == 0.05
    assert tuned.control.swing_limit_deg == 40  # the mission's
    plan = flight_plan(tuned)
    assert plan.swing_gains.kp_load == (0.0, 0.0) and plan.feedforward_lead_s == 0.05
    assert (tuned.tasks, tuned.sim, tuned.vehicles) == (plain.tasks, plain.sim, plain.vehicles)


def test_offboard_sim_flies_the_gains_file(files, tmp_path, capsys):
    m, g = files
    reports = {}
    for label, extra in (("mission", []), ("file", ["--gains", str(g)])):
        out = tmp_path / f"{label}.json"
        log = tmp_path / f"{label}.mcap"
        code = cli.main(["sim", str(m), "--quiet", "--report", str(out), "--log", str(log)]
                        + extra)
        assert code == 0, capsys.readouterr()
        reports[label] = json.loads(out.read_text())["disturbances"][0]["settle_s"]
        mission_msg = next(p for t, _, p in read_log(str(log)) if t == "/mission")
        if extra:
            assert mission_msg["gains_file"] == str(g) and mission_msg["gains_text"] == _SOFT
        else:
            assert "gains_file" not in mission_msg
    print(f"poke settle: mission gains {reports['mission']} s, gains file {reports['file']}")
    # the mission's swing control settles the poke; the file's (almost none) does not, or
    # takes far longer
    assert reports["mission"] is not None and reports["mission"] < 3.0
    assert reports["file"] is None or reports["file"] > 2 * reports["mission"]


@pytest.mark.parametrize("text, where, what", [
    ("gains:\n  kp: -1\n", "gains.yaml:2:3: gains.kp", "expected a number > 0, got -1"),
    ("gains:\n  kp_lod: 1\n", "gains.yaml:2:3: gains.kp_lod",
     "unknown field; did you mean 'kp_load'?"),
    ("gains:\n  kd: [1, 2]\n", "gains.yaml:2:3: gains.kd", "a list of 3 numbers"),
    ("control:\n  feedforward_lead_s: 1.0\n", "gains.yaml:2:3: control.feedforward_lead_s",
     "<= 0.3"),
    ("gains: {kp: 1}\ntasks: []\n", "gains.yaml:2:1: tasks", "unknown section in a gains file"),
    ("gains: 3\n", "gains.yaml:1:1: gains", "expected a mapping"),
    ("- 1\n", "gains.yaml", "expected a mapping with a gains: section"),
    ("gains:\n  kp: [1, 2\n", "gains.yaml:", "YAML syntax"),
    # a cross-check on a field the file sets: the file is named
    ("control:\n  geofence: {min_m: [-1, -1, -1], max_m: [-2, 2, 2]}\n",
     "gains.yaml:2:35: control.geofence.max_m", "above min_m"),
])
def test_bad_gains_file_is_named_with_line_and_field(files, text, where, what, capsys):
    m, g = files
    g.write_text(text)
    with pytest.raises(MissionError) as info:
        load_mission_with_gains(str(m), str(g))
    message = str(info.value)
    print(message)
    assert message.startswith(str(g.parent / where)) and what in message
    code = cli.main(["sim", str(m), "--quiet", "--gains", str(g)])
    err = capsys.readouterr().err
    assert code == 2 and what in err and "Traceback" not in err


def test_a_problem_the_file_causes_elsewhere_names_the_mission_line(files):
    # lowering the swing limit under the mission's poke: the poke's line is in the mission
    m, g = files
    g.write_text("control:\n  swing_limit_deg: 10\n")
    with pytest.raises(MissionError) as info:
        load_mission_with_gains(str(m), str(g))
    line = _MISSION.splitlines().index("    - {at_s: 1.0, body: load, swing_deg: 15}") + 1
    assert str(info.value).startswith(f"{m}:{line}:") and "swing_limit_deg (10)" in str(
        info.value)


def test_missing_gains_file_and_bad_mission(files, tmp_path):
    m, g = files
    with pytest.raises(MissionError, match="cannot read the file"):
        load_mission_with_gains(str(m), str(tmp_path / "nope.yaml"))
    m.write_text(_MISSION.replace("mass_kg: 0.022", "mass_kg: -1"))
    with pytest.raises(MissionError) as info:
        load_mission_with_gains(str(m), str(g))
    assert str(info.value).startswith(f"{m}:")  # the mission's own problem, as offboard check


def test_with_gains_on_plain_data_for_tools():
    import yaml

    data = yaml.safe_load(_MISSION)
    tuned = with_gains(data, {"gains": {"kp": [2.0, 2.0, 3.5]}})
    assert tuned.gains.kp == (2.0, 2.0, 3.5) and tuned.gains.ki == (0.2, 0.2, 0.2)
    with pytest.raises(MissionError, match="gains.kd_load: expected a number > 0"):
        with_gains(data, {"gains": {"kd_load": 0}})


def test_fly_has_the_flag():
    parser = cli.build_parser()
    args = parser.parse_args(["fly", "m.yaml", "--gains", "g.yaml"])
    assert args.gains == "g.yaml"
