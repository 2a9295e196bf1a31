"""Acceptance figures of the shipped controller in the lockstep simulator.

The issue's criteria, with the paper's parameters (0.5 kg vehicles, 22 g load, 1 m cables,
50 Hz, 1 mm mocap noise) and the shipped gains (``offboard/mission/schema.py`` class ``Gains``,
no ``gains:`` section in the missions below):

- one vehicle, 15 deg poke: free swing settles in 8 s or more; with swing control in 2.0 s or
  less. Two vehicles: free 10 s or more; with swing control 2.0 s or less.
- waypoint (1, 1) -> (-1, -1) (and back) with the ``step`` profile: with swing control the
  swing settles within 2.0 s of the reference's arrival (the step's instant); without it,
  over 8 s.
- circle r = 1 m at 1.25 rad/s (one vehicle) and 0.75 rad/s (two, radial axis, 30 deg
  half-angle): load RMS error 5 cm or less after the first revolution; the two tension shares
  within 10 % of each other.
- speed: benchmarks/bench_sim.py prints the real-time factors; here it only has to finish.

"Settle" is the report's (``offboard/analysis/report.py``): from the poke, or the waypoint reference's
arrival, until the swing (angle between the actual and the desired cable direction) stays
under 1 deg for the rest of the window; None when it never does (counted as the whole window).

The missions are small YAML texts run through the same machinery as ``offboard sim``
(``parse_mission`` -> ``flight_plan``/``plant_params``/``sim_config`` -> ``LockstepSim`` ->
``build_report``). They start hovering (sim only) so that no take-off time is spent. Fixed
seeds: the results are deterministic. Measured values (this tree) are in the comments.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.sim.lockstep import LockstepSim
from offboard.mission.loader import parse_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.analysis.report import build_report

ROOT = Path(__file__).resolve().parents[1]

_VEHICLE = """  - name: q{i}
    mocap_body: quad{i}
    connection: udpin://0.0.0.0:{port}
    mass_kg: 0.5
    hover_thrust: 0.5
"""


def _mission(name: str, n: int, tasks: str, start_m, seed: int, disturbances: str = "") -> str:
    vehicles = "".join(_VEHICLE.format(i=i + 1, port=14540 + i) for i in range(n))
    cables = ", ".join(["1.0"] * n)
    formation = ("  formation_half_angle_deg: 30\n  formation_axis_deg: 0\n" if n > 1 else "")
    text = f"""name: {name}
vehicles:
{vehicles}load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [{cables}]
{formation}control:
  swing_limit_deg: 60
tasks:
{tasks}  - kind: land
    duration_s: 4
    swing_control: on
sim:
  seed: {seed}
  start: hovering
  start_position_m: [{start_m[0]}, {start_m[1]}, {start_m[2]}]
  mocap:
    noise_m: 0.001
"""
    if disturbances:
        text += "  disturbances:\n" + disturbances
    return text


def _fly(text: str) -> dict:
    m = parse_mission(text, "test_sim_performance.yaml")
    r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()
    rep = build_report(m.name, m.vehicle_names, r.trace, r.events, r.disturbances, r.failures,
                       r.sim_time_s, r.wall_time_s)
    assert rep["ok"], rep["failures"]
    rep["_trace"] = r.trace
    return rep


def _segment(rep: dict, name: str) -> dict:
    return next(s for s in rep["segments"] if s["name"] == name)


def _on(flag: bool) -> str:
    return "on" if flag else "off"


# --------------------------------------------------------------------------- pokes

POKE_WINDOW_S = {1: 12.0, 2: 14.0}   # free-swing windows: longer than the criterion


def _poke(n: int, swing: bool) -> dict:
    window = POKE_WINDOW_S[n] if not swing else 6.0
    direction = 0 if n == 1 else 90      # two vehicles: across the pair (out of its plane)
    tasks = f"""  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: {1.0 + window}
    swing_control: {_on(swing)}
"""
    pokes = f"    - {{at_s: 1.0, body: load, swing_deg: 15, direction_deg: {direction}}}\n"
    return _fly(_mission("poke", n, tasks, (0, 0, 1.0), seed=7 + n, disturbances=pokes))


@pytest.mark.parametrize("n", [1, 2])
def test_poke_free_swing_lasts(n):
    """Swing control off: the 15 deg poke still swings after 8 s (one vehicle) / 10 s (two).
    Measured: 13.7 s (one vehicle, peak 13.7 deg), 15.6 s (two, peak 12.9 deg); the shipped
    fig07 / fig10 missions measure 9.9-10.7 s (their 10 s windows) and 14.7 s."""
    d = _poke(n, swing=False)["disturbances"][0]
    need = 8.0 if n == 1 else 10.0
    settle = d["settle_s"] if d["settle_s"] is not None else POKE_WINDOW_S[n]
    assert d["peak_swing_deg"] > 10.0
    assert settle >= need, d


@pytest.mark.parametrize("n", [1, 2])
def test_poke_swing_control_settles_within_2_s(n):
    """Swing control on: below 1 deg for good within 2.0 s of the poke.
    Measured: 1.45 s (one vehicle, peak 11.2 deg), 1.40 s (two, peak 10.8 deg)."""
    d = _poke(n, swing=True)["disturbances"][0]
    assert d["peak_swing_deg"] > 8.0
    assert d["settle_s"] is not None and d["settle_s"] <= 2.0, d


# --------------------------------------------------------------------------- step waypoints

STEP_HOLD_S = 11.0


def _steps(n: int, swing: bool) -> dict:
    tasks = f"""  - kind: hold
    name: start
    position_m: [1, 1, 1.0]
    duration_s: 1.0
    swing_control: {_on(swing)}
  - kind: waypoint
    name: out
    to_m: [-1, -1, 1.0]
    profile: step
    hold_s: {STEP_HOLD_S}
    swing_control: {_on(swing)}
  - kind: waypoint
    name: back
    to_m: [1, 1, 1.0]
    profile: step
    hold_s: {STEP_HOLD_S}
    swing_control: {_on(swing)}
"""
    return _fly(_mission("steps", n, tasks, (1, 1, 1.0), seed=3 + n))


@pytest.fixture(scope="module", params=[1, 2], ids=["one", "two"])
def steps_on(request):
    return request.param, _steps(request.param, swing=True)


@pytest.mark.parametrize("leg", ["out", "back"])
def test_step_with_swing_control_settles_within_2_s_of_arrival(steps_on, leg):
    """(1, 1) -> (-1, -1) and back, step profile: the reference arrives at the step's instant
    (the report's settle_from_s is the segment start); swing below 1 deg for good within 2.0 s.
    Measured: 1.87 / 1.86 s (one vehicle), 1.74 / 1.74 s (two); peak 16.1 deg / 10.9 deg.
    (Below 0.7 deg for good: 1.92 s and 1.79 s: the margin is real, but thin for one vehicle.)"""
    n, rep = steps_on
    seg = _segment(rep, leg)
    assert seg["settle_from_s"] == seg["t_start_s"]        # a step arrives at once
    assert seg["max_swing_deg"] > 8.0                       # the step does excite the swing
    assert seg["swing_settle_s"] is not None and seg["swing_settle_s"] <= 2.0, seg


def test_step_with_swing_control_load_arrives(steps_on):
    """Not a criterion, the price of the quiet step: the load gets there, gently (the soft
    position loop, see mission_schema.Gains). Measured: within 30 cm of the goal 4.8-5.2 s
    after the step, within 10 cm after 6.6-7.6 s; 4 cm overshoot, 1.6-5.6 cm off at the end
    of the 11 s hold (the integrator, running within 0.3 m, takes its time to give it back)."""
    n, rep = steps_on
    tr = rep["_trace"]
    for leg, goal in (("out", (-1.0, -1.0)), ("back", (1.0, 1.0))):
        seg = _segment(rep, leg)
        sel = (tr.t_s >= seg["t_start_s"]) & (tr.t_s < seg["t_end_s"])
        t = tr.t_s[sel] - seg["t_start_s"]
        dist = np.hypot(tr.load_m[sel, 0] - goal[0], tr.load_m[sel, 1] - goal[1])
        far = np.nonzero(dist > 0.3)[0]
        assert t[far[-1]] < 5.5, (leg, t[far[-1]])
        assert dist[-1] < 0.07, (leg, dist[-1])


@pytest.mark.parametrize("n", [1, 2])
def test_step_free_swing_lasts(n):
    """Swing control off: the same steps leave a swing that lasts over 8 s.
    Measured: never below 1 deg for good within the 11 s holds (16.9 s and 18.6 s in the
    shipped fig08 / fig12 missions); peak 20.7-22.9 deg (one vehicle), 12.0-13.8 deg (two)."""
    rep = _steps(n, swing=False)
    for leg in ("out", "back"):
        seg = _segment(rep, leg)
        settle = seg["swing_settle_s"] if seg["swing_settle_s"] is not None else STEP_HOLD_S
        assert settle > 8.0, seg


# --------------------------------------------------------------------------- circles

def _circle(n: int, omega: float, revolutions: float) -> dict:
    tasks = f"""  - kind: hold
    name: start
    position_m: [1, 0, 1.0]
    duration_s: 1.0
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: {omega}
    revolutions: {revolutions}
    spin_up_s: 4
    swing_control: on
"""
    return _fly(_mission("circle", n, tasks, (1, 0, 1.0), seed=9 + n))


def test_circle_one_vehicle_tracks_within_5_cm():
    """r 1 m at 1.25 rad/s, errors after the first revolution (spin-up included).
    Measured: 3.0 cm RMS, 4.8 cm max (fig09: 2.6 cm RMS). Part of it is the recorder pairing
    the state with the reference of the last tick (10-20 ms old: 1.9 cm at 1.25 m/s)."""
    seg = _segment(_circle(1, 1.25, 3), "circle")
    assert seg["load_rms_error_m"] <= 0.05, seg


def test_circle_two_vehicles_track_within_5_cm_and_share_equally():
    """r 1 m at 0.75 rad/s, two vehicles, cables in the radial plane (30 deg half-angle).
    Measured: 2.2 cm RMS, 3.8 cm max (fig14: 2.1 cm RMS); shares 0.4996 / 0.5004."""
    seg = _segment(_circle(2, 0.75, 2), "circle")
    assert seg["load_rms_error_m"] <= 0.05, seg
    a, b = seg["tension_share"]
    assert abs(a - b) <= 0.10 * max(a, b), seg


# --------------------------------------------------------------------------- benchmark

def test_benchmark_runs():
    """benchmarks/bench_sim.py measures the real-time factors (60 s missions: one vehicle
    20x or better, two 10x or better); here a short run only has to finish and print."""
    spec = importlib.util.spec_from_file_location("bench_sim", ROOT / "benchmarks" /
                                                  "bench_sim.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = bench.run(duration_s=6.0, repeats=1)
    assert {r["vehicles"] for r in rows} == {1, 2}
    assert all(r["sim_time_s"] >= 6.0 and math.isfinite(r["realtime_factor"]) for r in rows)
