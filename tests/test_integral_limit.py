"""gains.integral_limit_m_s2 per axis: the z integral must be allowed to trim a hover thrust
that is 0.1 off the declared one: the thrust sent buys 0.5 / 0.4 times the force meant, so
holding the height takes g (0.4 / 0.5 - 1) = -1.96 m/s^2 of commanded acceleration."""

import numpy as np
import pytest
import yaml

from offboard.mission.loader import Mission
from offboard.mission.plan import flight_plan
from offboard.studies.runs import RunSpec, execute

RIG = """\
name: trim
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.022, cable_lengths_m: [1.0]}
tasks:
  - {kind: hold, name: hold, duration_s: 16.0, swing_control: on}
  - {kind: land, duration_s: 4.0, swing_control: on}
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  truth: {vehicles: [{hover_thrust: 0.4}]}
"""


def _height_error_m(limit):
    data = yaml.safe_load(RIG)
    if limit is not None:
        data["gains"] = {"integral_limit_m_s2": limit}
    r = execute(RunSpec("trim", "x", mission_data=data, keep_trace=True))
    tr = r.trace
    hold = tr.segment == 0
    ez = tr.vehicle_m[0, hold, 2] - tr.vehicle_ref_m[0, hold, 2]
    return r.record["ok"], float(np.abs(ez[-50:]).mean())   # the last second of the hold


def test_the_default_z_clamp_trims_a_hover_thrust_0p1_off():
    pid = flight_plan(Mission.model_validate(yaml.safe_load(RIG))).position_gains
    assert tuple(pid.integral_limit_m_s2) == (1.0, 1.0, 3.0)
    ok, err = _height_error_m(None)
    assert ok and err < 0.03
    # clamped at 1 m/s^2 (the old default on every axis) the rest, 0.96 m/s^2, stays an error
    # that kp_z (3) holds: about 0.32 m high
    ok, err_1 = _height_error_m(1.0)
    assert err_1 == pytest.approx((9.81 * (1 - 0.4 / 0.5) - 1.0) / 3.0, rel=0.1)
