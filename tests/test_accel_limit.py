"""limits.max_horizontal_accel_m_s2 / max_vertical_accel_m_s2: mission fields that reach the
controller's clamp, and what the horizontal one does to a heavy load's step."""

import pytest
import yaml

from offboard.mission.gains_file import lay_gains
from offboard.mission.loader import Mission
from offboard.mission.plan import flight_plan
from offboard.studies.tune.draws import pendulum_period_s, search_draws
from offboard.studies.tune.evaluate import Job, fly
from offboard.studies.tune.grid import TUNED_DIR, grid_mission


def _heavy(limits: dict) -> dict:
    """Grid point one vehicle, 0.5 m cable, 0.2 kg load, its tuned gains, these limits."""
    tuned = yaml.safe_load((TUNED_DIR / "robust-n1-L0p5-m0p2.yaml").read_text())
    data = lay_gains(grid_mission(1, 0.5, 0.2), tuned)
    data["vehicles"][0]["limits"] = dict(limits)
    return data


def test_the_limits_reach_the_controller_and_default_to_px4s():
    plan = flight_plan(Mission.model_validate(_heavy({})))
    lim = plan.vehicles[0].limits
    assert (lim.max_horizontal_accel_m_s2, lim.max_vertical_accel_m_s2) == (5.0, 4.0)
    plan = flight_plan(Mission.model_validate(
        _heavy({"max_horizontal_accel_m_s2": 7.5, "max_vertical_accel_m_s2": 3.0})))
    lim = plan.vehicles[0].limits
    assert (lim.max_horizontal_accel_m_s2, lim.max_vertical_accel_m_s2) == (7.5, 3.0)
    with pytest.raises(ValueError, match="max_vertical_accel_m_s2"):
        Mission.model_validate(_heavy({"max_vertical_accel_m_s2": 9.81}))  # must stay below g


def test_a_heavy_loads_step_is_bound_by_the_horizontal_acceleration_limit():
    """The paper's 2.83 m step with a 0.2 kg load on a 0.5 kg vehicle: the outer loop asks
    for more than 5 m/s^2, so the limit sets how soon the load comes to rest. The tuned gains
    were tuned with the shipped 5 m/s^2, and they use it: a rest-to-rest move of the pendulum
    at 5 m/s^2 with the 0.125 s inner loop cannot settle before about 1.38 T_pend, which they
    reach. They settle later under a higher limit too, because the acceleration they meant
    to saturate no longer does: the limit is part of what was tuned."""
    out = {}
    for a in (2.0, 5.0, 7.0):
        f = fly(Job((0, 0, 0), _heavy({"max_horizontal_accel_m_s2": a}),
                    search_draws(1, 1, 0)[0].as_dict(), pendulum_period_s(0.5)))
        assert f.ok, f.failures
        out[a] = (f.items["step1"] * 1.5, f.raw["step1"]["arrive_s"])
    # measured: settle 1.95 / 1.40 / 1.82 T_pend (under 0.9 deg), arrival 3.01 / 2.57 / 2.49 s
    assert out[2.0][0] > out[5.0][0] + 0.3 and out[2.0][1] > out[5.0][1] + 0.25
    assert out[5.0][0] <= 1.5 and out[7.0][0] > out[5.0][0] + 0.2
    assert out[7.0][1] < out[5.0][1]   # it still arrives sooner
