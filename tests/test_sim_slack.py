"""A slack cable in the lockstep sim: a poke's bounce is listed, a slack that lasts fails."""

import copy

import pytest

from offboard.mission.loader import Mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim import lockstep
from offboard.sim.lockstep import LockstepSim
from offboard.studies.tune.designed import RigSpec, rig_mission


def _three_poked(swing_deg=15.0) -> Mission:
    """Three 0.6 kg vehicles, 0.15 kg on 1.2 m cables, `gains: auto`, one poke of the load."""
    d = copy.deepcopy(rig_mission(RigSpec(3, 1.2, 0.15, 0.015, 0.6)))
    poke_s = d["sim"]["disturbances"][0]["at_s"]
    d["sim"]["disturbances"] = [{"at_s": poke_s, "body": "load", "swing_deg": swing_deg}]
    return Mission.model_validate(d)


def _fly(m: Mission):
    return LockstepSim(flight_plan(m), plant_params(m), sim_config(m)).run()


def _slack(result):
    return [e for e in result.events if e.get("kind") == "slack"]


def test_a_poke_bouncing_three_cables_is_listed_not_failed():
    """Three taut cables hold the load with no free swing: a 15 deg poke bounces it on them
    (slack on and off for about half a second), whatever the gains. That is listed; the flight
    does not fail for it."""
    m = _three_poked()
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
    r = _fly(_three_poked())
    assert any("slack in flight" in f for f in r.failures)
    assert any(e["failed"] for e in _slack(r))


def test_the_window_is_a_pendulum_period_and_a_second_at_least_for_three_cables_or_more():
    assert lockstep.poke_slack_grace_s([0.2] * 3) == 1.0
    assert lockstep.poke_slack_grace_s([1.0, 3.0, 2.0]) == pytest.approx(2.837, abs=1e-3)
    # one or two cables have a free pendulum: a poke that slackens one threw the load
    # (tests/test_metrics_trail.py: thrown up, 0.44 s slack, fails)
    assert lockstep.poke_slack_grace_s([1.0]) == lockstep.poke_slack_grace_s([1.0, 1.0]) == 0.0
