"""The load-offset estimate (gains.load_offset_adapt_s) in the lockstep sim: two vehicles whose
cables are not the declared length (4 % long, 4 % short: sim.truth) carry the paper's load
through its steps (fig13). Without it the load stays off the goal; with it the load hangs on it."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard.studies.runs import RunSpec, execute

ROOT = Path(__file__).resolve().parents[1]


def _fly(adapt_s: float, stretch: float = 0.04):
    data = yaml.safe_load((ROOT / "missions" / "fig13.yaml").read_text())
    data = copy.deepcopy(data)
    data.setdefault("gains", {})["load_offset_adapt_s"] = adapt_s
    data.setdefault("sim", {})["truth"] = {
        "load": {"cable_lengths_m": [1.0 + stretch, 1.0 - stretch]}}
    r = execute(RunSpec("offset", "test", mission_data=data, keep_trace=True))
    assert r.record["ok"], r.record.get("failures")
    tr = r.trace
    out = next(s for s in r.record["segments"] if s["name"] == "out")
    end = np.searchsorted(tr.t_s, out["t_end_s"]) - 2       # 20 s after the step
    off_m = float(np.linalg.norm(tr.load_m[end, :2] - np.array([-1.0, -1.0])))
    return off_m, r.record["derived"]["steps"][0]


def test_load_offset_brings_the_load_onto_its_goal_with_unequal_cables():
    off0, step0 = _fly(0.0)
    off3, step3 = _fly(3.0)
    assert off0 > 0.07 and off3 < 0.02                  # measured 8.7 and 0.7 cm
    assert step3["arrive_s"] < 0.7 * step0["arrive_s"]   # 17.5 s -> 9.5 s
    assert abs(step3["settle_s"] - step0["settle_s"]) < 0.1   # the swing as before (1.74 s)


def test_load_offset_changes_nothing_with_the_declared_cables():
    off0, step0 = _fly(0.0, 0.0)
    off3, step3 = _fly(3.0, 0.0)
    assert off0 < 0.02 and off3 < 0.02
    assert abs(step3["settle_s"] - step0["settle_s"]) < 0.05


def _fly_long(adapt_s: float):
    """fig13 declared on 1.4 m cables that are really 1.33 and 1.47 m (5 % short and long)."""
    data = copy.deepcopy(yaml.safe_load((ROOT / "missions" / "fig13.yaml").read_text()))
    data.setdefault("gains", {})["load_offset_adapt_s"] = adapt_s
    data["load"]["cable_lengths_m"] = [1.4, 1.4]
    data.setdefault("sim", {})["truth"] = {"load": {"cable_lengths_m": [1.33, 1.47]}}
    r = execute(RunSpec("offset-long", "test", mission_data=data, keep_trace=True))
    assert r.record["ok"], r.record.get("failures")
    tr = r.trace
    out = {}
    for s in r.record["segments"]:
        if s["name"] in ("out", "back", "home"):
            i = np.searchsorted(tr.t_s, s["t_end_s"]) - 2
            out[s["name"]] = (float(np.linalg.norm(tr.load_m[i, :2] - tr.load_ref_m[i, :2])),
                              float(np.abs(tr.vehicle_m[:, i, :2] -
                                           tr.vehicle_ref_m[:, i, :2]).max()))
    return out


def test_load_offset_is_learnt_where_it_holds_the_vehicles_off_their_references():
    """Without the estimate eq. 16 pushes both vehicles half a metre off their references
    against the offset (outside the integrator's zone, so nothing trims it) and the load
    hangs 0.7 m off its goal for the whole mission; the estimate is learnt at rest there (a
    gate on the vehicles' position error never opened: 0.6 m off) and the load comes home."""
    off = _fly_long(0.0)
    on = _fly_long(3.0)
    for task in ("out", "back", "home"):
        assert off[task][0] > 0.5 and off[task][1] > 0.4     # measured 0.70-0.72 m, 0.55 m
        assert on[task][0] < 0.06                             # measured 0.4-3.3 cm


def test_with_several_vehicles_the_offset_turns_with_the_formation():
    """Unequal cables hold the load off in the formation's frame: the estimate is kept along
    and across the axis, so when a radial circle turns the formation it turns with it; one
    vehicle (no axis) keeps the world's frame."""
    from offboard.core.control import (LoadController, SwingPdGains, VehicleEstimate,
                                       VehicleReference)

    def learn(axis_rad):
        ctl = LoadController(swing=SwingPdGains(load_offset_adapt_s=1.0))
        rest = VehicleEstimate((0.5, 0.0, 1.9), (0.0, 0.0, 0.0), (-0.4, 0.0, -0.87),
                               (0.0, 0.0, 0.0))  # the load 0.1 m short of rho_des along x
        ref = VehicleReference((0.5, 0.0, 1.9), rho_m=(-0.5, 0.0, -0.87), axis_rad=axis_rad)
        for _ in range(500):   # 10 s at 50 Hz: ten time constants
            ctl.update(0.02, rest, ref, swing_control=True)
        return ctl

    for axis in (None, 0.0):
        ctl = learn(axis)
        assert ctl.load_offset_m == pytest.approx((0.1, 0.0), abs=1e-4)
    ctl = learn(0.0)
    turned = VehicleReference((0.0, 0.5, 1.9), velocity_m_s=(-1.0, 0.0, 0.0),
                              rho_m=(0.0, -0.5, -0.87), axis_rad=math.pi / 2)
    moving = VehicleEstimate((0.0, 0.5, 1.9), (-1.0, 0.0, 0.0), (0.0, -0.4, -0.87),
                             (0.0, 0.0, 0.0))   # moving: nothing learnt, only turned
    ctl.update(0.02, moving, turned, swing_control=True)
    assert ctl.load_offset_m == pytest.approx((0.0, 0.1), abs=1e-4)
    ctl = learn(None)                            # one vehicle: the world's frame stays
    ctl.update(0.02, moving, VehicleReference((0.0, 0.5, 1.9), velocity_m_s=(-1.0, 0.0, 0.0),
                                              rho_m=(0.0, -0.5, -0.87)), swing_control=True)
    assert ctl.load_offset_m == pytest.approx((0.1, 0.0), abs=1e-4)
