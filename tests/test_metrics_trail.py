"""Metrics a tuner can trust: swing against the load's own steady trail, slack as events.

- a circle that tracks within 2-3 cm used to report a 16-17 s "settle" (the drag tilts the
  cable 3.5 deg off the desired direction for good); against the steady trail it has no swing
  to speak of, while a poke in the same circle still shows its swing and its settle;
- a steady wind on a hold: the same;
- where there is no drag to speak of (a poke in a hold, a step), the figures are the raw ones;
- slack: each interval a cable is slack in flight is an event with its duration; the mission
  fails only when one lasts control.slack_fail_after_s (default 0.2 s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.analysis.metrics import (Trace, settle_time_s, steady_trail, swing_about_trail_deg,
                                       swing_angle_deg)
from offboard.analysis.report import build_report, summary_table
from offboard.mission.loader import MissionError, parse_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim.lockstep import LockstepSim

_HEAD = """name: {name}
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
control:
  swing_limit_deg: 60
{control}tasks:
{tasks}  - kind: land
    duration_s: 4
    swing_control: on
sim:
  seed: 5
  start: hovering
  start_position_m: [{start}]
{sim}"""

_CIRCLE = """  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: 1.25
    revolutions: 3
    spin_up_s: 3
    swing_control: on
"""


def _fly(name, tasks, start="0, 0, 1.0", sim="", control=""):
    m = parse_mission(_HEAD.format(name=name, tasks=tasks, start=start, sim=sim,
                                   control=control))
    r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()
    rep = build_report(m.name, m.vehicle_names, r.trace, r.events, r.disturbances, r.failures,
                       r.sim_time_s, r.wall_time_s)
    return rep, r.trace


def _raw_settle(trace, t0, t1):
    raw = np.where(~trace.load_on_floor, swing_angle_deg(trace.rho_m, trace.rho_ref_m), 0.0)
    return settle_time_s(trace.t_s, raw, t0, t1, 1.0)


def test_a_circle_that_tracks_has_no_swing_left():
    rep, tr = _fly("circle", _CIRCLE, start="1, 0, 1.0")
    seg = next(s for s in rep["segments"] if s["name"] == "circle")
    raw = _raw_settle(tr, seg["settle_from_s"], seg["t_end_s"])
    print(f"circle: rms {seg['load_rms_error_m'] * 100:.1f} cm, trail {seg['trail_deg']:.2f} deg, "
          f"raw settle {raw} s (max {seg['max_raw_swing_deg']:.2f} deg), settle "
          f"{seg['swing_settle_s']} s (max {seg['max_swing_deg']:.2f} deg)")
    assert rep["ok"] and seg["load_rms_error_m"] < 0.03
    assert raw is None or raw > 10.0          # what the raw angle said: a swing that never dies
    assert 2.0 < seg["trail_deg"] < 5.0      # the drag's steady tilt, reported as such
    assert seg["max_swing_deg"] < 1.5 and seg["swing_settle_s"] is not None
    assert seg["swing_settle_s"] <= 3.5       # at most the spin-up's transient


def test_a_poke_in_the_circle_still_shows():
    poke = "  disturbances:\n    - {at_s: 9.0, body: load, swing_deg: 12, direction_deg: 90}\n"
    rep, tr = _fly("circle-poke", _CIRCLE, start="1, 0, 1.0", sim=poke)
    d = rep["disturbances"][0]
    swing, _ = swing_about_trail_deg(tr)
    # within the steady circle (its spin-down at 15.5 s leaves a swing of its own, ~1 deg)
    settle = settle_time_s(tr.t_s, swing, 9.0, 15.0)
    raw = _raw_settle(tr, 9.0, 15.0)
    print(f"poke in a circle: peak {d['peak_swing_deg']:.1f} deg, settle {settle} s "
          f"(raw: {raw})")
    assert rep["ok"] and d["peak_swing_deg"] > 6.0
    assert settle is not None and 0.8 < settle < 3.0
    assert raw is None  # the raw angle never comes below 1 deg in a circle


def test_steady_wind_on_a_hold_is_a_trail_not_a_swing():
    hold = """  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: 12
    swing_control: on
"""
    rep, tr = _fly("wind", hold, sim="  wind: {steady_m_s: [1.5, 0, 0]}\n")
    seg = rep["segments"][0]
    print(f"wind: raw max {seg['max_raw_swing_deg']:.2f} deg, trail {seg['trail_deg']:.2f}, "
          f"swing max {seg['max_swing_deg']:.2f}, settle {seg['swing_settle_s']}")
    hold = tr.segment == 0
    raw = swing_angle_deg(tr.rho_m, tr.rho_ref_m)
    swing, _ = swing_about_trail_deg(tr)
    late = hold & (tr.t_s > 4.0)
    assert raw[late].min() > 2.0               # the wind tilts the cable for good
    assert seg["trail_deg"] > 2.0 and swing[late].max() < 0.5
    # the start (the load hanging straight, then blown to its trail) is the only swing
    assert seg["swing_settle_s"] is not None and seg["swing_settle_s"] < 2.0
    assert _raw_settle(tr, 0.0, seg["t_end_s"]) is None


@pytest.mark.parametrize("swing", ["on", "off"])
def test_without_drag_to_speak_of_the_figures_are_the_raw_ones(swing):
    hold = f"""  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: 10
    swing_control: {swing}
"""
    poke = "  disturbances:\n    - {at_s: 1.0, body: load, swing_deg: 15}\n"
    rep, tr = _fly("poke", hold, sim=poke)
    d = rep["disturbances"][0]
    raw = _raw_settle(tr, 1.0, rep["segments"][0]["t_end_s"])
    print(f"poke, swing control {swing}: settle {d['settle_s']} s, raw {raw} s")
    if raw is None:
        assert d["settle_s"] is None
    else:
        assert d["settle_s"] == pytest.approx(raw, abs=0.1)


def _synthetic(trail_deg: float, amp_deg: float, tau_s: float) -> tuple[Trace, np.ndarray]:
    """A load circling on a 1 m cable at 1 m/s whose cable trails the desired direction by
    `trail_deg` (against the motion) and swings across it with a decaying amplitude."""
    t = np.arange(0.0, 40.0, 0.02)
    om = 1.0
    ref = np.stack([np.cos(om * t), np.sin(om * t), np.ones_like(t)], axis=1)
    tangent = np.stack([-np.sin(om * t), np.cos(om * t), np.zeros_like(t)], axis=1)
    normal = np.stack([np.cos(om * t), np.sin(om * t), np.zeros_like(t)], axis=1)
    swing = np.radians(amp_deg) * np.exp(-t / tau_s) * np.sin(2 * math.pi * t / 2.0)
    tilt = -np.radians(trail_deg) * tangent + swing[:, None] * normal
    rho_ref = np.tile([0.0, 0.0, -1.0], (len(t), 1))
    rho = rho_ref + tilt
    n3 = lambda a: a[None]  # noqa: E731
    trace = Trace(t, ref, ref, n3(rho), n3(rho_ref), np.ones((1, len(t))), n3(ref - rho),
                  n3(ref - rho_ref), np.zeros(len(t), int), np.ones(len(t), bool),
                  np.zeros(len(t), bool))
    return trace, np.degrees(np.abs(swing))


def test_trail_fit_recovers_a_synthetic_trail_and_keeps_the_swing():
    trace, swing_true = _synthetic(trail_deg=3.0, amp_deg=10.0, tau_s=3.0)
    swing, trail = swing_about_trail_deg(trace)
    assert np.allclose(trail[trace.t_s > 1.0], 3.0, atol=0.1)
    assert np.max(np.abs(swing - swing_true)) < 0.2
    assert settle_time_s(trace.t_s, swing, 0.0, 40.0) == pytest.approx(
        settle_time_s(trace.t_s, swing_true, 0.0, 40.0), abs=0.1)
    fit = steady_trail(trace)
    assert fit.shape == trace.rho_m.shape


def test_short_slack_is_an_event_sustained_slack_a_failure():
    hold = """  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: 5
    swing_control: on
"""
    out = {}
    for jz in (0.01, 0.04):   # the load thrown up at 0.45 / 1.8 m/s: slack ~0.1 / ~0.4 s
        poke = f"  disturbances:\n    - {{at_s: 1.0, body: load, impulse_n_s: [0, 0, {jz}]}}\n"
        out[jz] = _fly("slack", hold, sim=poke)[0]
    short, long_ = out[0.01], out[0.04]
    print(summary_table(long_))
    assert short["ok"] and len(short["slack"]) >= 1
    assert all(0.0 < e["duration_s"] < 0.2 and not e["failed"] for e in short["slack"])
    assert short["segments"][0]["slack_s"] == pytest.approx(
        sum(e["duration_s"] for e in short["slack"]))
    assert not long_["ok"] and any("slack in flight for 0.20 s" in f for f in long_["failures"])
    assert long_["slack"][0]["duration_s"] > 0.3 and long_["slack"][0]["failed"]
    # the same throw with a longer tolerance, or slack allowed: reported, not a failure
    for control in ("  slack_fail_after_s: 1.0\n", "  allow_slack_in_flight: true\n"):
        poke = "  disturbances:\n    - {at_s: 1.0, body: load, impulse_n_s: [0, 0, 0.04]}\n"
        rep = _fly("slack", hold, sim=poke, control=control)[0]
        assert rep["ok"] and rep["slack"][0]["duration_s"] > 0.3, control


def test_slack_field_is_validated():
    text = _HEAD.format(name="x", tasks="""  - kind: hold
    position_m: [0, 0, 1.0]
    duration_s: 5
""", start="0, 0, 1.0", sim="", control="  slack_fail_after_s: 0\n")
    with pytest.raises(MissionError, match=r":14:3: control.slack_fail_after_s: expected a "
                                           r"number > 0, got 0"):
        parse_mission(text, "m.yaml")


def test_slack_in_the_take_off_is_reported_not_failed():
    """As the load is picked up its cables come taut one by one (three vehicles on cables a
    few % off their declared lengths bounce it for up to 0.7 s): slack in the take-off is a
    slack event, not a failure. The same throw as above, in the take-off with the load up."""
    text = _HEAD.format(name="lift", tasks="""  - kind: takeoff
    height_m: 1.0
    duration_s: 8
  - kind: hold
    name: hold
    duration_s: 3
    swing_control: on
""", start="0, 0, 0", sim="  disturbances:\n    - {at_s: 6.0, body: load, impulse_n_s: [0, 0, 0.04]}\n",
        control="").replace("  start: hovering\n  start_position_m: [0, 0, 0]\n", "")
    m = parse_mission(text)
    r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()
    rep = build_report(m.name, m.vehicle_names, r.trace, r.events, r.disturbances, r.failures,
                       r.sim_time_s, r.wall_time_s)
    thrown = [e for e in rep["slack"] if 6.0 <= e["t_s"] < 7.0]
    assert rep["ok"], rep["failures"]
    assert thrown and thrown[0]["duration_s"] > 0.3 and not thrown[0]["failed"], rep["slack"]
    assert rep["segments"][0]["kind"] == "takeoff" and rep["segments"][0]["slack_s"] > 0.3
