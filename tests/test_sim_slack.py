"""A slack cable in the lockstep sim: a poke's bounce is listed, a slack that lasts fails."""

import copy

import pytest

from offboard.mission.loader import Mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim import lockstep
from offboard.sim.lockstep import LockstepSim
from offboard.studies.tune.designed import RigSpec, rig_mission


def _poked(rig=RigSpec(3, 1.2, 0.15, 0.015, 0.6), swing_deg=15.0, along_axis=False
           ) -> Mission:
    """`rig` (three 0.6 kg vehicles, 0.15 kg on 1.2 m cables), `gains: auto`, one poke of the
    load (along the formation's axis: two vehicles' cables hold it that way)."""
    d = copy.deepcopy(rig_mission(rig))
    poke = {"at_s": d["sim"]["disturbances"][0]["at_s"], "body": "load", "swing_deg": swing_deg}
    if along_axis:
        poke["direction_deg"] = d["load"].get("formation_axis_deg", 0.0)
    d["sim"]["disturbances"] = [poke]
    return Mission.model_validate(d)


def _fly(m: Mission):
    return LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()


def _slack(result):
    return [e for e in result.events if e.get("kind") == "slack"]


def test_a_poke_bouncing_three_cables_is_listed_not_failed():
    """Three taut cables hold the load with no free swing: a 15 deg poke bounces it on them
    (slack on and off for about half a second), whatever the gains. That is listed; the flight
    does not fail for it."""
    m = _poked()
    r = _fly(m)
    poke_t = m.sim.disturbances[0].at_s
    after = [e for e in _slack(r) if e["after_poke"]]
    assert r.failures == []
    assert after and max(e["duration_s"] for e in after) > m.control.slack_fail_after_s
    window = lockstep.poke_slack_grace_s([1.2] * 3)
    assert window == pytest.approx(2.2, abs=0.01)   # a pendulum period of the 1.2 m cables
    assert all(poke_t - 1e-6 <= e["t_s"] < poke_t + window for e in after)
    assert not any(e["failed"] for e in _slack(r))


def test_a_slack_that_outlasts_the_pokes_window_fails(monkeypatch):
    """The same flight with the window shortened to 50 ms: the bounce's longest slack (about
    0.3 s) now runs past the window's end by more than control.slack_fail_after_s."""
    monkeypatch.setattr(lockstep, "POKE_SLACK_GRACE_PERIODS", 0.0)
    monkeypatch.setattr(lockstep, "POKE_SLACK_GRACE_MIN_S", 0.05)
    r = _fly(_poked())
    assert any("slack in flight" in f for f in r.failures)
    assert any(e["failed"] for e in _slack(r))


def test_two_vehicles_poked_along_their_axis_bounce_too():
    """Two vehicles' cables hold the load in their plane: 15 deg along the axis (50 g on 1.5 m
    cables) slackened a cable for 0.32 s and failed; now listed."""
    m = _poked(RigSpec(2, 1.5, 0.05, 0.02, 0.6), along_axis=True)
    r = _fly(m)
    assert r.failures == []
    assert max(e["duration_s"] for e in _slack(r) if e["after_poke"]) > 0.2


def test_the_window_is_a_pendulum_period_and_a_second_at_least_for_a_formation():
    assert lockstep.poke_slack_grace_s([0.2] * 3) == 1.0
    assert lockstep.poke_slack_grace_s([1.0, 3.0, 2.0]) == pytest.approx(2.837, abs=1e-3)
    assert lockstep.poke_slack_grace_s([1.0, 1.0]) == pytest.approx(2.006, abs=1e-3)
    # one vehicle's load swings free: a poke that slackens its cable threw the load
    # (tests/test_metrics_trail.py: thrown up, 0.44 s slack, fails)
    assert lockstep.poke_slack_grace_s([1.0]) == 0.0
