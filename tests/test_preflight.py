"""The PX4 preflight check (pure) and PX4's thrust curve: parameters in, findings out."""

from __future__ import annotations

import math

import pytest

from offboard.flight.preflight import (PARAM_TYPES, MissionNeeds, check_vehicle, fixes,
                                       needs_of, refusals)
from offboard.core.px4_thrust import output_of_command, px4_thrust_command
from offboard.mission.loader import load_mission

NEEDS = MissionNeeds(hover_thrust=0.5, mocap_delay_ms=20.0)
# a lab's PX4 set up for mocap-only flight (the table in offboard.flight.preflight)
LAB = {"EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "SYS_HAS_GPS": 0,
       "SYS_HAS_MAG": 0, "EKF2_MAG_TYPE": 5, "COM_ARM_WO_GPS": 1, "COM_OF_LOSS_T": 1.0,
       "COM_OBL_RC_ACT": 4, "COM_RC_IN_MODE": 4, "NAV_RCL_ACT": 3, "COM_RCL_EXCEPT": 4,
       "EKF2_EV_DELAY": 20.0, "MPC_THR_HOVER": 0.5, "THR_MDL_FAC": 0.0}
# PX4 SITL's defaults (FACTS.md, read from a running 10016)
SITL = {**LAB, "EKF2_EV_CTRL": 0, "EKF2_HGT_REF": 1, "EKF2_GPS_CTRL": 7, "SYS_HAS_GPS": 1,
        "SYS_HAS_MAG": 1, "EKF2_MAG_TYPE": 0, "COM_RC_IN_MODE": 1, "NAV_RCL_ACT": 2,
        "COM_RCL_EXCEPT": 0, "COM_OBL_RC_ACT": 0, "EKF2_EV_DELAY": 0.0}


def by_param(findings):
    return {f.param: f for f in findings}


def test_every_param_checked_is_read_with_a_type():
    assert set(LAB) == set(PARAM_TYPES)
    assert set(PARAM_TYPES.values()) == {int, float}


def test_a_configured_lab_vehicle_passes_without_a_finding():
    assert check_vehicle("q1", LAB, NEEDS) == []


def test_px4_sitl_defaults_refused_with_what_to_set():
    found = check_vehicle("q1", SITL, NEEDS)
    refused = by_param(refusals(found))
    assert set(refused) == {"EKF2_EV_CTRL", "EKF2_HGT_REF"}
    assert refused["EKF2_EV_CTRL"].line() == (
        "q1: EKF2_EV_CTRL=0: PX4 ignores the mocap this app forwards; set 15")
    assert "GPS" in refused["EKF2_HGT_REF"].line() and refused["EKF2_HGT_REF"].fix == 3
    assert found[:2] == refusals(found)   # refusals first
    warned = by_param(f for f in found if not f.refuse)
    # (EKF2_EV_DELAY 0 is within 20 ms of the 20 ms these needs say)
    assert {"EKF2_GPS_CTRL", "SYS_HAS_GPS", "EKF2_MAG_TYPE", "COM_OBL_RC_ACT",
            "NAV_RCL_ACT"} == set(warned)
    assert fixes(found) == {"EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3}   # only the refusals
    # what --set-px4-params writes makes it pass
    assert refusals(check_vehicle("q1", {**SITL, **fixes(found)}, NEEDS)) == []


@pytest.mark.parametrize("name, value, refuse", [
    ("EKF2_EV_CTRL", 3, True),      # position, no yaw: no heading without a magnetometer
    ("EKF2_EV_CTRL", 11, None),     # position and yaw, no velocity: fine
    ("EKF2_EV_CTRL", 8, True),
    ("EKF2_HGT_REF", 0, False),     # baro: flies, drifts
    ("EKF2_HGT_REF", 2, True),
    ("COM_ARM_WO_GPS", 0, True),
    ("COM_ARM_WO_GPS", 2, None),
    ("COM_OF_LOSS_T", 0.0, True),
    ("COM_OF_LOSS_T", 5.0, False),
    ("COM_OBL_RC_ACT", 6, True),    # terminate: the vehicle falls
    ("COM_OBL_RC_ACT", 7, True),
    ("COM_OBL_RC_ACT", 5, None),    # Hold: fine
    ("COM_OBL_RC_ACT", 3, False),   # Return without GPS
    ("MPC_THR_HOVER", 0.6, False),
    ("MPC_THR_HOVER", 0.54, None),
    ("EKF2_EV_DELAY", 45.0, False),
    ("EKF2_EV_DELAY", 35.0, None),
])
def test_each_rule(name, value, refuse):
    found = by_param(check_vehicle("q2", {**LAB, name: value}, NEEDS))
    if refuse is None:
        assert found == {}
    else:
        assert set(found) == {name} and found[name].refuse is refuse
        assert found[name].line().startswith(f"q2: {name}=")


def test_rc_loss_only_matters_with_sticks_and_without_the_offboard_exception():
    rc = {**LAB, "COM_RC_IN_MODE": 0, "NAV_RCL_ACT": 2, "COM_RCL_EXCEPT": 0}
    assert set(by_param(check_vehicle("q1", rc, NEEDS))) == {"NAV_RCL_ACT"}
    assert check_vehicle("q1", {**rc, "COM_RCL_EXCEPT": 4}, NEEDS) == []
    assert check_vehicle("q1", {**rc, "COM_RC_IN_MODE": 4}, NEEDS) == []


def test_a_parameter_not_answered_is_a_warning_saying_so():
    found = check_vehicle("q1", {**LAB, "EKF2_EV_CTRL": None, "THR_MDL_FAC": float("nan")},
                          NEEDS)
    assert [f.line() for f in found] == [
        "q1: EKF2_EV_CTRL not read: the vehicle did not answer; check it by hand "
        "(see offboard.flight.preflight)",
        "q1: THR_MDL_FAC not read: the vehicle did not answer; check it by hand "
        "(see offboard.flight.preflight)"]
    assert refusals(found) == []


def test_mission_needs_from_a_mission():
    m = load_mission("missions/fig07.yaml")
    n = needs_of(m, 0)
    assert n.hover_thrust == m.vehicles[0].hover_thrust
    assert n.mocap_delay_ms == pytest.approx(1e3 * (m.sim.mocap.latency_s
                                                    + 0.5 / m.mocap.rate_hz))


# ------------------------------------------------------------------------------ thrust curve
def test_mixer_inverse_solves_px4s_thrust_model():
    for f in (0.0, 0.3, 0.7, 1.0):
        for c in (0.0, 0.2, 0.5, 0.9, 1.0):
            u = output_of_command(c, f)
            assert f * u * u + (1 - f) * u == pytest.approx(c, abs=1e-12)


@pytest.mark.parametrize("f", [0.0, 0.25, 0.5, 1.0])
@pytest.mark.parametrize("h", [0.3, 0.5, 0.752])
def test_force_is_what_the_linear_controller_asked_for(f, h):
    """With rotor force CT u^2 the force of the command, relative to the hover force, is
    the linear thrust relative to hover_thrust; hover is hover_thrust whatever f."""
    assert px4_thrust_command(h, h, f) == pytest.approx(h, abs=1e-12)
    u_h = output_of_command(h, f)
    for t in (0.1, 0.3, h, 0.8, 1.0):
        c = px4_thrust_command(t, h, f)
        if c < 1.0:
            force = output_of_command(c, f) ** 2 / u_h ** 2
            assert force == pytest.approx(t / h, rel=1e-9)


def test_thr_mdl_fac_0_is_the_square_root_1_the_identity():
    # the SITL iris: hover 0.752 (sqrt(m g / 4 CT)); 10 % more force is sqrt(1.1) more command
    assert px4_thrust_command(0.752 * 1.1, 0.752, 0.0) == pytest.approx(0.752 * math.sqrt(1.1))
    for t in (0.0, 0.2, 0.5, 0.9):
        assert px4_thrust_command(t, 0.5, 1.0) == pytest.approx(t)
    assert px4_thrust_command(-0.1, 0.5, 0.0) == 0.0
    with pytest.raises(ValueError):
        px4_thrust_command(float("nan"), 0.5, 0.0)
