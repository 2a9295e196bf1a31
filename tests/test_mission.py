"""Mission schema and loader: shipped missions, defaults, on/off, file:line:column errors, fuzz."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from offboard.mission.loader import (
    CircleTask,
    HoldTask,
    Mission,
    MissionError,
    WaypointTask,
    describe_markdown,
    load_mission,
    main,
    parse_mission,
)

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
SHIPPED = ["demo", "fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14", "identify"]

# One vehicle, the smallest valid mission. Line numbers below refer to this text.
BASE = """\
name: t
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
tasks:
  - kind: takeoff
  - kind: hold
    duration_s: 10
  - kind: land
"""

TWO = """\
name: two
vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540
    mass_kg: 0.5
    hover_thrust: 0.5
  - name: q2
    mocap_body: quad2
    connection: udpin://0.0.0.0:14541
    mass_kg: 0.5
    hover_thrust: 0.5
load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0, 1.0]
tasks:
  - kind: takeoff
  - kind: hold
    duration_s: 10
  - kind: land
"""


def write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def error_lines(tmp_path: Path, text: str, name: str = "m.yaml") -> list[str]:
    path = write(tmp_path, text, name)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    lines = str(info.value).splitlines()
    assert len(lines) == len(info.value.issues)
    return [line.replace(str(path), name) for line in lines]


def one_error(tmp_path: Path, text: str) -> str:
    lines = error_lines(tmp_path, text)
    assert len(lines) == 1, lines
    return lines[0]


# --------------------------------------------------------------------------------------------
# Shipped missions
# --------------------------------------------------------------------------------------------


def test_the_expected_missions_are_shipped():
    assert sorted(p.stem for p in MISSIONS.glob("*.yaml")) == sorted(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_mission_loads(name):
    mission = load_mission(MISSIONS / f"{name}.yaml")
    assert mission.name == name
    assert mission.duration_s is not None and mission.duration_s > 30
    assert mission.tasks[0].kind == "takeoff" and mission.tasks[-1].kind == "land"
    assert mission.mocap.port == 51001
    ports = [v.connection for v in mission.vehicles]
    assert ports == [f"udpin://0.0.0.0:{14540 + i}" for i in range(len(ports))]
    for d in mission.sim.disturbances:
        assert d.body == "load" and d.swing_deg == 15


def test_fig07_pokes_off_then_switch_on_then_pokes():
    m = load_mission(MISSIONS / "fig07.yaml")
    assert m.vehicle_names == ("q1",)
    hold = m.tasks[1]
    assert isinstance(hold, HoldTask) and hold.position_m == (0, 0, 1.0)
    assert hold.swing_control is False
    assert [(s.at_s, s.swing_control) for s in hold.switches] == [(35, True)]
    hold_start = m.task_start_times_s[1]
    switch_at = hold_start + hold.switches[0].at_s
    pokes = [d.at_s for d in m.sim.disturbances]
    assert len([t for t in pokes if t < switch_at]) == 3
    assert len([t for t in pokes if t > switch_at]) == 3
    assert all(b - a >= 10 for a, b in zip(pokes, pokes[1:]))
    assert all(hold_start < t < hold_start + hold.duration_s for t in pokes)
    assert hold.swing_control_at(10) is False and hold.swing_control_at(40) is True


def test_fig08_steps_off_then_on():
    m = load_mission(MISSIONS / "fig08.yaml")
    steps = [t for t in m.tasks if isinstance(t, WaypointTask) and t.profile == "step"]
    assert [t.to_m[:2] for t in steps] == [(-1, -1), (1, 1), (-1, -1), (1, 1)]
    assert [t.swing_control for t in steps] == [False, False, True, True]


@pytest.mark.parametrize("name, vehicles, omega", [("fig09", 1, 1.25), ("fig14", 2, 0.75)])
def test_circle_missions(name, vehicles, omega):
    m = load_mission(MISSIONS / f"{name}.yaml")
    assert len(m.vehicles) == vehicles
    circle = next(t for t in m.tasks if isinstance(t, CircleTask))
    assert (circle.radius_m, circle.omega_rad_s) == (1.0, omega)
    i = m.tasks.index(circle)
    # the previous waypoint brings the load to the circle's start, centre + (r, 0)
    assert m.timeline[i].start_position_m == pytest.approx((1.0, 0.0, 1.0))
    assert m.task_durations_s[i] == pytest.approx(
        2 * math.pi * circle.revolutions / omega + circle.spin_up_s)


@pytest.mark.parametrize("name, swing", [("fig10", False), ("fig11", True), ("fig12", False),
                                         ("fig13", True)])
def test_two_vehicle_missions(name, swing):
    m = load_mission(MISSIONS / f"{name}.yaml")
    assert m.vehicle_names == ("q1", "q2")
    assert m.load.cable_lengths_m == (1.0, 1.0)
    experiment = [t for t in m.tasks if t.name in ("pokes", "out", "back")]
    assert experiment and all(t.swing_control is swing for t in experiment)


def test_demo_is_about_a_minute():
    m = load_mission(MISSIONS / "demo.yaml")
    assert 55 <= m.duration_s <= 65
    assert [t.kind for t in m.tasks] == ["takeoff", "hold", "waypoint", "circle", "waypoint",
                                         "land"]
    hold = m.tasks[1]
    poke = m.sim.disturbances[0].at_s - m.task_start_times_s[1]
    assert not hold.swing_control_at(poke) and hold.swing_control_at(hold.duration_s - 1)


def test_cli_checks_files(capsys):
    assert main([str(MISSIONS / "fig07.yaml")]) == 0
    assert "ok: fig07: 1 vehicle, 3 tasks, 82.0 s" in capsys.readouterr().out


def test_cli_reports_errors(tmp_path, capsys):
    bad = write(tmp_path, BASE.replace("mass_kg: 0.022", "mass_kg: -1"))
    assert main([str(bad)]) == 1
    assert capsys.readouterr().out == (
        f"{bad}:10:3: load.mass_kg: expected a number > 0, got -1\n")
    assert main(["--describe"]) == 0
    assert capsys.readouterr().out == describe_markdown()


def test_docs_are_generated_from_the_models():
    docs = (ROOT / "docs" / "missions.md").read_text()
    assert docs == describe_markdown(), (
        "docs/missions.md is stale: python -m offboard.mission.loader --describe > docs/missions.md")
    assert "| `tasks[].radius_m` | number | **required** | 0 < x <= 10 | m |" in docs
    assert "| `vehicles[].limits.tilt_max_deg` | number | 35 | 0 < x <= 60 | deg |" in docs


# --------------------------------------------------------------------------------------------
# Defaults, derived values, on/off
# --------------------------------------------------------------------------------------------


def test_defaults_are_filled():
    m = parse_mission(BASE)
    v = m.vehicles[0]
    assert v.limits.tilt_max_deg == 35 and v.limits.thrust_max == 0.9 and v.yaw_deg is None
    assert m.gains_auto and m.gains.kp[2] == 5.0   # no gains: designed (x/y), auto's z
    d = parse_mission(BASE + "gains: {}\n")
    assert not d.gains_auto and d.gains.kp == (1.6, 1.6, 3.0) and d.gains.kd_load == (0.95, 0.95)
    assert v.attitude_time_constant_s == 0.125
    assert m.control.rate_hz == 50 and m.control.watchdog_margin_s == 0.2
    assert m.control.geofence.max_m == (2.5, 2.5, 3.0)
    assert m.mocap.source == "vicon" and m.mocap.port == 51001 and m.mocap.rate_hz == 50
    assert m.sim.mocap.noise_m == 0.001 and m.sim.start == "on_ground"
    takeoff, hold, land = m.tasks
    assert (takeoff.height_m, takeoff.duration_s, land.duration_s) == (1.0, 6.0, 6.0)
    assert hold.position_m is None and hold.swing_control is False and hold.switches == ()
    assert m.task_durations_s == (6.0, 10.0, 6.0) and m.duration_s == 22.0
    assert m.task_start_times_s == (0.0, 6.0, 16.0)
    assert m.hover_offsets_m() == ((0.0, 0.0, 1.0),)


def test_two_vehicle_defaults_and_geometry():
    m = parse_mission(TWO)
    assert m.load.formation_half_angle_deg == 30 and m.load.formation_axis_deg == 0
    (x0, y0, z0), (x1, y1, z1) = m.hover_offsets_m()
    assert (x0, x1) == pytest.approx((0.5, -0.5)) and (y0, y1) == pytest.approx((0, 0), abs=1e-12)
    assert z0 == z1 == pytest.approx(math.cos(math.radians(30)))


@pytest.mark.parametrize("n", [2, 3])
def test_hover_offsets_match_the_formation_module(n):
    from offboard.core import formation
    vehicles = "".join(
        f"  - {{name: q{i}, mocap_body: quad{i}, connection: 'udpin://0.0.0.0:{14540 + i}', "
        f"mass_kg: 0.5, hover_thrust: 0.5}}\n" for i in range(n))
    text = BASE.replace(BASE[BASE.index("  - name: q1"):BASE.index("load:")], vehicles)
    text = text.replace("[1.0]", "[" + ", ".join(["1.0"] * n) + "]\n"
                        "  formation_axis_deg: 30\n  formation_half_angle_deg: 25")
    m = parse_mission(text)
    f = formation.Formation(m.load.cable_lengths_m, half_angle_rad=math.radians(25),
                            axis_rad=math.radians(30))
    flat = [c for row in m.hover_offsets_m() for c in row]
    assert flat == pytest.approx([float(c) for row in f.hover_offsets_m() for c in row])


def test_scalar_gains_broadcast():
    m = parse_mission(BASE + "gains: {kp: 3, ki: 0, kd_load: 2.5}\n")
    assert m.gains.kp == (3, 3, 3) and m.gains.ki == (0, 0, 0) and m.gains.kd_load == (2.5, 2.5)


def test_mission_is_frozen():
    m = parse_mission(BASE)
    with pytest.raises(ValidationError):
        m.name = "other"
    with pytest.raises(ValidationError):
        m.vehicles[0].mass_kg = 1.0


@pytest.mark.parametrize("text, expected", [
    ("on", True), ("off", False), ("true", True), ("false", False), ("yes", True),
    ('"on"', True), ("'off'", False), ('"ON"', True), ("Off", False),
])
def test_swing_control_on_off(text, expected):
    m = parse_mission(BASE.replace("    duration_s: 10\n",
                                   f"    duration_s: 10\n    swing_control: {text}\n"))
    assert m.tasks[1].swing_control is expected


@pytest.mark.parametrize("text", ['"yes"', "1", "maybe", "[on]"])
def test_swing_control_rejects_other_values(text):
    with pytest.raises(MissionError) as info:
        parse_mission(BASE.replace("    duration_s: 10\n",
                                   f"    duration_s: 10\n    swing_control: {text}\n"), "x.yaml")
    assert str(info.value).startswith("x.yaml:16:5: tasks[1].swing_control: expected on or off")


def test_switch_on_off_and_a_bare_on_key_is_not_true():
    m = parse_mission(BASE.replace("    duration_s: 10\n", "    duration_s: 10\n    switches:\n"
                                   "      - {at_s: 2, swing_control: on}\n"
                                   "      - {at_s: 5, swing_control: 'off'}\n"))
    assert [s.swing_control for s in m.tasks[1].switches] == [True, False]
    assert m.tasks[1].swing_control_at(3) is True and m.tasks[1].swing_control_at(6) is False
    with pytest.raises(MissionError) as info:
        parse_mission(BASE + "on: off\n", "x.yaml")
    assert str(info.value).startswith("x.yaml:17:1: on: unknown field")


def test_bare_exponent_is_a_number():
    m = parse_mission(BASE + "sim: {mocap: {noise_m: 2e-3}}\n")
    assert m.sim.mocap.noise_m == 0.002


def test_waypoint_durations():
    text = BASE.replace("  - kind: land\n", """\
  - kind: waypoint
    to_m: [1, 0, 1]
    speed_m_s: 0.5
    hold_s: 1
  - kind: waypoint
    to_m: [1, 1, 1]
    profile: step
    hold_s: 3
  - kind: waypoint
    to_m: [0, 1, 1]
    speed_m_s: 0.5
    profile: trapezoid
  - kind: land
""")
    m = parse_mission(text)
    # after a takeoff x, y are unknown, so a speed-defined move's duration is too
    # speed_m_s is the peak: move time = factor * distance / speed (trapezoid 1.5)
    assert m.task_durations_s == (6.0, 10.0, None, 3.0, 3.0, 6.0)
    assert m.duration_s is None and m.task_start_times_s[3] is None
    assert m.timeline[4].start_position_m == (1, 1, 1)


def test_hovering_start_makes_positions_known():
    text = BASE.replace("  - kind: takeoff\n", "").replace("    duration_s: 10\n", """\
    duration_s: 10
  - kind: waypoint
    to_m: [1, 0, 1]
    speed_m_s: 0.25
""") + "sim:\n  start: hovering\n  start_position_m: [0, 0, 1]\n"
    m = parse_mission(text)
    assert m.task_durations_s == pytest.approx((10.0, 315 / 128 / 0.25, 6.0))


def test_model_validate_runs_the_cross_checks_too():
    data = {"name": "x", "load": {"mocap_body": "l", "mass_kg": 0.1, "cable_lengths_m": [1, 1]},
            "vehicles": [{"name": "a", "mocap_body": "a", "connection": "udpin://0.0.0.0:1",
                          "mass_kg": 1, "hover_thrust": 0.5}],
            "tasks": [{"kind": "takeoff"}, {"kind": "land"}]}
    with pytest.raises(MissionError) as info:
        Mission.model_validate(data)
    assert [i.path for i in info.value.issues] == ["load.cable_lengths_m"]


# --------------------------------------------------------------------------------------------
# Errors: file, line, column, field path, what was expected
# --------------------------------------------------------------------------------------------


def test_the_documented_example(tmp_path):
    head = BASE.replace("  - kind: land\n", "")  # 15 lines
    text = (head + "  - kind: waypoint\n    to_m: [1, 0, 1]\n    duration_s: 3\n"
            + "".join(f"  # padding {i}\n" for i in range(20))
            + "  -   kind: circle\n      centre_m: [0, 0]\n      radius_m: -1\n"
              "      height_m: 1\n      omega_rad_s: 1\n  - kind: land\n")
    path = tmp_path / "fig09.yaml"
    path.write_text(text)
    assert text.splitlines()[40] == "      radius_m: -1"
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value) == f"{path}:41:7: tasks[3].radius_m: expected a number > 0, got -1"
    issue = info.value.issues[0]
    assert (issue.file, issue.line, issue.column, issue.path) == (str(path), 41, 7,
                                                                    "tasks[3].radius_m")


def test_unknown_key_with_suggestion(tmp_path):
    line = one_error(tmp_path, BASE.replace("    duration_s: 10\n",
                                            "    duration_s: 10\n    positon_m: [0, 0, 1]\n"))
    assert line.startswith("m.yaml:16:5: tasks[1].positon_m: unknown field; did you mean "
                           "'position_m'? (expected one of: ")


def test_unknown_top_level_key(tmp_path):
    assert one_error(tmp_path, BASE + "gain:\n  kp: 2\n").startswith(
        "m.yaml:17:1: gain: unknown field; did you mean 'gains'?")


def test_wrong_type(tmp_path):
    assert one_error(tmp_path, BASE.replace("mass_kg: 0.5", "mass_kg: heavy")) == (
        'm.yaml:6:5: vehicles[0].mass_kg: expected a number, got "heavy"')
    assert one_error(tmp_path, BASE.replace("mass_kg: 0.5", 'mass_kg: "0.5"')) == (
        'm.yaml:6:5: vehicles[0].mass_kg: expected a number, got "0.5"')
    assert one_error(tmp_path, BASE.replace("[1.0]", "1.0")) == (
        "m.yaml:11:3: load.cable_lengths_m: expected a list, got 1")
    assert one_error(tmp_path, BASE + "control: [1]\n") == (
        "m.yaml:17:1: control: expected a mapping of fields (key: value), got [1]")


def test_missing_field_points_at_the_parent(tmp_path):
    assert one_error(tmp_path, BASE.replace("    hover_thrust: 0.5\n", "")) == (
        "m.yaml:3:5: vehicles[0].hover_thrust: required field is missing")
    assert one_error(tmp_path, BASE.replace("    duration_s: 10\n", "")) == (
        "m.yaml:14:5: tasks[1].duration_s: required field is missing")
    assert one_error(tmp_path, BASE.replace("  - kind: land\n", "  - name: x\n")) == (
        "m.yaml:16:5: tasks[2].kind: required field is missing (one of takeoff, hold, "
        "waypoint, circle, land)")


def test_null_is_not_a_number(tmp_path):
    assert one_error(tmp_path, BASE.replace("duration_s: 10", "duration_s:")) == (
        "m.yaml:15:5: tasks[1].duration_s: expected a number, got null")


def test_unknown_task_kind(tmp_path):
    assert one_error(tmp_path, BASE.replace("kind: land", "kind: lnad")) == (
        'm.yaml:16:5: tasks[2].kind: expected one of takeoff, hold, waypoint, circle, land, '
        'got "lnad"')


def test_negative_mass(tmp_path):
    assert one_error(tmp_path, BASE.replace("mass_kg: 0.022", "mass_kg: -0.1")) == (
        "m.yaml:10:3: load.mass_kg: expected a number > 0, got -0.1")


def test_tilt_beyond_60_deg(tmp_path):
    text = BASE.replace("    hover_thrust: 0.5\n",
                        "    hover_thrust: 0.5\n    limits:\n      tilt_max_deg: 61\n")
    assert one_error(tmp_path, text) == (
        "m.yaml:9:7: vehicles[0].limits.tilt_max_deg: expected a number <= 60, got 61")


def test_cable_count(tmp_path):
    assert one_error(tmp_path, BASE.replace("[1.0]", "[1.0, 1.0]")) == (
        "m.yaml:11:3: load.cable_lengths_m: expected 1 cable length(s), one per vehicle, got 2")
    assert one_error(tmp_path, TWO.replace("[1.0, 1.0]", "[1.0, 9]")) == (
        "m.yaml:16:26: load.cable_lengths_m[1]: expected a number <= 5, got 9")


def test_formation_angle_needs_two_vehicles(tmp_path):
    text = BASE.replace("[1.0]\n", "[1.0]\n  formation_half_angle_deg: 30\n")
    assert one_error(tmp_path, text) == (
        "m.yaml:12:3: load.formation_half_angle_deg: only used with two or more vehicles: "
        "remove it")


CIRCLE = """\
  - kind: waypoint
    to_m: [{r}, 0, 1]
    duration_s: 5
  - kind: circle
    centre_m: [0, 0]
    height_m: 1
    radius_m: {r}
    omega_rad_s: {w}
  - kind: land
"""


def test_circle_vehicle_radius_one_vehicle(tmp_path):
    # r = 0.2 m at 3 rad/s: beta = atan(r w^2 / g) = 10.4 deg, vehicle orbit 0.2 - 0.18 > 0 ok;
    # at 3.2 rad/s it is 0.2 - 0.204 < 0 (near the pendulum's sqrt(g/L) = 3.13 rad/s).
    ok = BASE.replace("  - kind: land\n", CIRCLE.format(r=0.2, w=3.0))
    parse_mission(ok)
    text = BASE.replace("  - kind: land\n", CIRCLE.format(r=0.2, w=3.2))
    line = one_error(tmp_path, text)
    assert line.startswith("m.yaml:22:5: tasks[3].radius_m: the vehicle's orbit r - L sin(beta)"
                           " = -0.004 m is not > 0")


def test_circle_inner_vehicle_radius_two_vehicles(tmp_path):
    # alpha 30 deg, beta 1.5 deg at r 0.45 m: r - L sin(alpha + beta) = 0.45 - 0.52 < 0
    parse_mission(TWO.replace("  - kind: land\n", CIRCLE.format(r=0.6, w=0.75)))
    text = TWO.replace("  - kind: land\n", CIRCLE.format(r=0.45, w=0.75))
    line = one_error(tmp_path, text)
    assert line.startswith("m.yaml:27:5: tasks[3].radius_m: the inner vehicle's orbit "
                           "r - L sin(alpha + beta) = -0.072 m is not > 0")


def test_duplicate_names_and_bodies(tmp_path):
    text = TWO.replace("name: q2", "name: q1").replace("mocap_body: quad2", "mocap_body: quad1")
    assert error_lines(tmp_path, text) == [
        "m.yaml:8:5: vehicles[1].name: duplicate vehicle name 'q1' (also vehicles[0])",
        "m.yaml:9:5: vehicles[1].mocap_body: duplicate mocap body 'quad1' (also vehicles[0])",
    ]
    assert one_error(tmp_path, BASE.replace("mocap_body: load", "mocap_body: quad1")) == (
        "m.yaml:9:3: load.mocap_body: duplicate mocap body 'quad1' (also vehicles[0])")
    assert one_error(tmp_path, TWO.replace(":14541", ":14540")) == (
        "m.yaml:10:5: vehicles[1].connection: expected one link per vehicle, got the same as "
        "vehicles[0] (udpin://0.0.0.0:14540)")


def test_switch_outside_the_task(tmp_path):
    text = BASE.replace("    duration_s: 10\n", "    duration_s: 10\n    switches:\n"
                        "      - at_s: 4\n        swing_control: on\n"
                        "      - at_s: 12\n        swing_control: off\n")
    assert one_error(tmp_path, text) == (
        "m.yaml:19:9: tasks[1].switches[1].at_s: expected at_s within the task's duration "
        "(< 10 s), got 12")
    text = text.replace("at_s: 12", "at_s: 3")
    assert one_error(tmp_path, text) == (
        "m.yaml:19:9: tasks[1].switches[1].at_s: expected at_s after the previous switch's (4),"
        " got 3")


def test_disturbance_on_an_unknown_body(tmp_path):
    text = BASE + "sim:\n  disturbances:\n    - at_s: 8\n      body: q2\n      swing_deg: 15\n"
    assert one_error(tmp_path, text) == (
        'm.yaml:20:7: sim.disturbances[0].body: expected one of load, q1, got "q2"')
    text = BASE + "sim:\n  disturbances:\n    - {at_s: 30, body: load, swing_deg: 15}\n"
    assert one_error(tmp_path, text) == (
        "m.yaml:19:8: sim.disturbances[0].at_s: expected at_s within the mission (< 22.0 s), "
        "got 30")


@pytest.mark.parametrize("url, expected", [
    ("udpin://:14540", "expected udpin://HOST:PORT with a host (e.g. udpin://0.0.0.0:14540)"),
    ("udp://0.0.0.0:14540", "expected udpin:// (listen) or udpout:// (send) rather than"),
    ("http://x:1", "expected a MAVSDK URL"),
    ("udpin://0.0.0.0:70000", "expected a MAVSDK URL"),
    ("udpin://0.0.0.0", "expected a MAVSDK URL"),
])
def test_connection_urls(tmp_path, url, expected):
    line = one_error(tmp_path, BASE.replace("udpin://0.0.0.0:14540", url))
    assert line.startswith(f"m.yaml:5:5: vehicles[0].connection: {expected}")


@pytest.mark.parametrize("url", ["udpout://192.168.1.10:14550", "tcpout://localhost:5760",
                                 "tcpin://0.0.0.0:5760", "serial:///dev/ttyUSB0:57600",
                                 "serial:///dev/ttyACM0"])
def test_good_connection_urls(url):
    assert parse_mission(BASE.replace("udpin://0.0.0.0:14540", url)).vehicles[0].connection == url


def test_several_errors_reported_at_once(tmp_path):
    text = (BASE.replace("mass_kg: 0.5", "mass_kg: -1")
            .replace("mocap_body: load", "mocap_body: load\n  colour: red")
            .replace("kind: land", "kind: lnad"))
    lines = error_lines(tmp_path, text)
    assert [line.split(": ")[0:2] for line in lines] == [
        ["m.yaml:6:5", "vehicles[0].mass_kg"],
        ["m.yaml:10:3", "load.colour"],
        ["m.yaml:17:5", "tasks[2].kind"],
    ]


def test_cross_checks_are_all_reported(tmp_path):
    text = (TWO.replace("name: q2", "name: q1").replace("[1.0, 1.0]", "[1.0]")
            .replace("duration_s: 10\n", "duration_s: 10\n    switches: [{at_s: 11, "
                     "swing_control: on}]\n"))
    paths = [line.split(": ")[1] for line in error_lines(tmp_path, text)]
    assert paths == ["vehicles[1].name", "load.cable_lengths_m", "tasks[1].switches[0].at_s"]


def test_task_order(tmp_path):
    assert one_error(tmp_path, BASE.replace("  - kind: takeoff\n", "")) == (
        "m.yaml:13:5: tasks[0].kind: a hold needs the vehicles in the air: take off first")
    assert one_error(tmp_path, BASE.replace("  - kind: land\n", "")) == (
        "m.yaml:14:5: tasks[1].kind: the mission must end with a land task")


def test_jumps_and_geofence(tmp_path):
    text = BASE.replace("    duration_s: 10\n", "    duration_s: 10\n    position_m: [0, 0, 1.5]\n")
    assert one_error(tmp_path, text).startswith(
        "m.yaml:16:5: tasks[1].position_m: position_m is 0.50 m from where tasks[0] (takeoff) "
        "leaves the load (?, ?, 1)")
    text = BASE.replace("  - kind: land\n", "  - kind: waypoint\n    to_m: [3, 0, 1]\n"
                        "    duration_s: 5\n  - kind: land\n")
    assert one_error(tmp_path, text) == (
        "m.yaml:17:5: tasks[2].to_m: to_m puts the load at x = 3.00 m, outside "
        "control.geofence [-2.5, 2.5]")


def test_circle_must_start_on_its_circle(tmp_path):
    text = BASE.replace("  - kind: land\n", CIRCLE.format(r=1.0, w=1.0)).replace(
        "to_m: [1.0, 0, 1]", "to_m: [0.5, 0, 1]")
    assert one_error(tmp_path, text) == (
        "m.yaml:20:5: tasks[3].centre_m: the load starts 0.50 m from centre_m, not on the "
        "circle (radius_m 1); it is at (0.5, 0, 1) after tasks[2] (waypoint): add a waypoint to "
        "a point of the circle, e.g. [1, 0, 1]")
    # one vehicle: anywhere on the circle will do; the timeline follows the phase
    text = BASE.replace("  - kind: land\n", CIRCLE.format(r=1.0, w=1.0)).replace(
        "to_m: [1.0, 0, 1]", "to_m: [0, 1.0, 1]")
    m = parse_mission(text.replace("omega_rad_s: 1.0", "omega_rad_s: 1.0\n    revolutions: 0.25\n    spin_up_s: 1"))
    assert m.timeline[3].end_position_m == pytest.approx((-1, 0, 1))
    # two vehicles: where the formation (axis 0 deg) is radial, i.e. at azimuth 0 or 180 deg
    text = TWO.replace("  - kind: land\n", CIRCLE.format(r=1.0, w=0.75))
    parse_mission(text)
    parse_mission(text.replace("to_m: [1.0, 0, 1]", "to_m: [-1.0, 0, 1]"))
    line = one_error(tmp_path, text.replace("to_m: [1.0, 0, 1]", "to_m: [0, 1.0, 1]"))
    assert line.startswith("m.yaml:25:5: tasks[3].centre_m: the formation must be radial where "
                           "the circle starts")


def test_peak_speed_factors_match_the_trajectories():
    from offboard.core import trajectories
    from offboard.mission.schema import PEAK_SPEED_FACTOR
    assert PEAK_SPEED_FACTOR == pytest.approx(trajectories.PEAK_SPEED_FACTOR)
    assert set(PEAK_SPEED_FACTOR) | {"step"} == set(trajectories.PROFILES)


def test_step_waypoint_fields(tmp_path):
    text = BASE.replace("  - kind: land\n", "  - kind: waypoint\n    to_m: [1, 0, 1]\n"
                        "    profile: step\n    duration_s: 2\n  - kind: land\n")
    assert error_lines(tmp_path, text) == [
        # hold_s is not in the file: reported at its task
        "m.yaml:16:5: tasks[2].hold_s: expected hold_s > 0 for a step waypoint (it is the "
        "task's duration), got 0",
        "m.yaml:19:5: tasks[2].duration_s: a step waypoint has no move time: remove it "
        "(hold_s sets how long the task lasts)",
    ]
    text = BASE.replace("  - kind: land\n", "  - kind: waypoint\n    to_m: [1, 0, 1]\n"
                        "  - kind: land\n")
    assert one_error(tmp_path, text) == (
        "m.yaml:16:5: tasks[2]: expected duration_s (move time) or speed_m_s (peak speed)")


def test_yaml_syntax_error(tmp_path):
    text = BASE.replace("cable_lengths_m: [1.0]", "cable_lengths_m: [1.0")
    line = one_error(tmp_path, text)
    assert line.startswith("m.yaml:12:") and "YAML syntax" in line
    assert one_error(tmp_path, BASE + "name: again\n") == (
        "m.yaml:17:1: YAML syntax: duplicate key 'name' (first given at line 1)")
    assert one_error(tmp_path, BASE.replace("  - kind: hold", "\t- kind: hold")).startswith(
        "m.yaml:14:1: YAML syntax:")


def test_empty_and_unreadable_files(tmp_path):
    assert one_error(tmp_path, "") == (
        "m.yaml:1:1: the file is empty: expected a mission (name, vehicles, load, tasks, ...)")
    assert one_error(tmp_path, "- a\n- b\n") == (
        'm.yaml:1:1: expected a mapping of fields (key: value), got ["a", "b"]')
    with pytest.raises(MissionError) as info:
        load_mission(tmp_path / "nope.yaml")
    assert str(info.value).startswith(f"{tmp_path / 'nope.yaml'}: cannot read the file")
    (tmp_path / "bin.yaml").write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(MissionError, match=r"bin.yaml:1:1: not UTF-8 text"):
        load_mission(tmp_path / "bin.yaml")


# --------------------------------------------------------------------------------------------
# Fuzz: random mutations of a valid mission raise MissionError and nothing else
# --------------------------------------------------------------------------------------------

VALID = (MISSIONS / "fig14.yaml").read_text() + (
    "  disturbances:\n"
    "    - {at_s: 20, body: load, swing_deg: 15, direction_deg: 90}\n"
    "    - {at_s: 25, body: q2, impulse_n_s: [0.1, 0, 0]}\n")

TOKENS = ["-1", "0", "1e9", "1e-3", ".nan", ".inf", "on", "off", "null", "~", "[]", "{}",
          "[1, 2]", "[1, 2, 3]", '"x"', "'on'", "q1", "load", "udpin://:1", "!!binary AA==",
          "&a 1", "*a", "2020-01-01", "0x1F", "1_000", "[", "{a: 1}", "- 1", ":", "#", "\t",
          "'", '"', "|", ">", "%", "@", "`", "\\x00", "99999999999999999999999999"]


@st.composite
def mutated(draw) -> str:
    lines = VALID.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "delete", "duplicate", "indent", "insert", "swap",
                                   "truncate"]))
        if op == "value" and ":" in lines[i]:
            key = lines[i].split(":", 1)[0]
            lines[i] = f"{key}: {draw(st.sampled_from(TOKENS))}"
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "indent":
            lines[i] = " " * draw(st.integers(0, 8)) + lines[i].lstrip()
        elif op == "insert":
            text = draw(st.text(max_size=12))
            col = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:col] + text + lines[i][col:]
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "truncate":
            lines = lines[:i]
    return "\n".join(lines) + "\n"


def test_fuzz_base_is_valid():
    assert len(parse_mission(VALID).sim.disturbances) == 2


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_mutations_raise_only_mission_error(text):
    try:
        mission = parse_mission(text, "fuzz.yaml")
    except MissionError as exc:
        assert exc.issues
        for issue, line in zip(exc.issues, str(exc).splitlines()):
            assert line.startswith("fuzz.yaml:")
            assert issue.file == "fuzz.yaml"
            if issue.line is not None:
                # lines as YAML counts them (a lone \r, NEL, LS and PS break a line too, as
                # in an editor: hypothesis found a quoted scalar cut after a lone \r)
                breaks = len(re.findall("\r\n|[\r\n\x85\u2028\u2029]", text))
                assert 1 <= issue.line <= breaks + 1
    else:
        assert isinstance(mission, Mission)


def test_too_fast_takeoff_is_rejected_with_the_duration_it_needs(tmp_path):
    text = BASE.replace("  - kind: takeoff\n", "  - kind: takeoff\n    duration_s: 2\n", 1)
    assert "duration_s: 2" in text
    with pytest.raises(MissionError) as exc:
        parse_mission(text, "fast.yaml")
    assert "tasks[0].duration_s" in str(exc.value) and "expected at least" in str(exc.value)


def test_gains_beyond_what_the_controller_accepts_are_a_file_error(tmp_path):
    """The controller refuses kp, kd, kp_load, kd_load over 20 and ki over 10; a mission that
    asks for more is told so at check time (it validated, then raised in flight_plan)."""
    lines = error_lines(tmp_path, BASE + "gains: {kp: [25, 1.6, 3.0], ki: 12, kd_load: 21}\n")
    assert lines == ["m.yaml:17:14: gains.kp[0]: expected a number <= 20, got 25",
                     "m.yaml:17:29: gains.ki: expected a number <= 10, got 12",
                     "m.yaml:17:37: gains.kd_load: expected a number <= 20, got 21"], lines
    ok = load_mission(write(tmp_path, BASE + "gains: {kp: 20, ki: 10, kd_load: 20}\n", "ok.yaml"))
    from offboard.mission.plan import flight_plan

    assert flight_plan(ok).position_gains.kp == (20.0, 20.0, 20.0)


@pytest.mark.parametrize("stale_s", [0.02, 2.0])
def test_every_stale_after_the_schema_accepts_flies(stale_s):
    # the schema and the estimator once disagreed (schema <= 2 s, estimator <= 1 s): a mission
    # that passed `offboard check` raised at the start of the flight
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.sim.lockstep import LockstepSim

    text = BASE.replace("tasks:", f"mocap:\n  rate_hz: 100\n  stale_after_s: {stale_s}\n"
                        "sim:\n  mocap:\n    rate_hz: 100\ntasks:").replace(
        "duration_s: 10", "duration_s: 2")
    m = parse_mission(text, "stale.yaml")
    r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()
    assert not r.failures


def test_a_stale_after_below_the_estimators_range_is_refused(tmp_path):
    text = BASE.replace("tasks:", "mocap:\n  stale_after_s: 0.01\ntasks:")
    assert "stale_after_s" in one_error(tmp_path, text)


def test_a_mission_starts_with_the_first_mocap_frame_that_comes_through():
    # with half the frames dropped, some seeds lose the very first one; the flight used to start
    # its first task from NaN then (the estimate had nothing)
    import numpy as np

    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.sim.lockstep import LockstepSim

    for seed in range(6):
        text = BASE.replace("tasks:", f"sim:\n  seed: {seed}\n  mocap:\n    dropout: 0.5\n"
                            "tasks:").replace("duration_s: 10", "duration_s: 2")
        m = parse_mission(text, "dropout.yaml")
        r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()
        assert not r.failures, (seed, r.failures)
        assert np.isfinite(r.trace.vehicle_ref_m).all() and np.isfinite(r.trace.load_ref_m).all()


def test_a_block_scalar_where_a_list_belongs_is_one_issue_on_one_line():
    # found by the fuzz test: `vehicles: |` makes the list one string with newlines in it,
    # and the "got ..." of its message spread that issue over several lines
    text = VALID.replace("vehicles:\n", "vehicles: |\n", 1)
    assert "vehicles: |" in text
    with pytest.raises(MissionError) as exc:
        parse_mission(text, "block.yaml")
    lines = str(exc.value).splitlines()
    assert len(lines) == len(exc.value.issues)
    assert all(line.startswith("block.yaml:") for line in lines)
    assert any("vehicles: expected a list" in line and "\\n" in line for line in lines)
