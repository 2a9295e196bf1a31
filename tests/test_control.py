"""offboard.core.control: eq. 13, eq. 16 (sign derived), eq. 17, eq. 14, anti-windup, bumpless switch.

The swing tests use a planar model written here (not sitl_plant): a quadrotor as a double
integrator whose horizontal acceleration follows the commanded one with a first-order lag
(tau = 0.1 s), carrying a point mass on a 1 m rigid cable (cart-pendulum equations, two-way
coupled, no drag, g = 9.81), controlled at 50 Hz with zero-order hold, integrated at 1 ms.
The horizontal acceleration fed to the model is the one the *setpoint* produces
(thrust * max_thrust / mass along body z, through frames.quat_to_rotation_matrix), so the
whole chain eq. 13/16/17 -> eq. 14 -> attitude is exercised.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core import frames as F
from offboard.core.control import (GRAVITY_M_S2, AttitudeSetpoint, LoadController, PositionPidGains,
                              SwingPdGains, ThrustModel, VehicleEstimate, VehicleLimits,
                              VehicleReference, acceleration_to_attitude, swing_pd_acceleration)

G = GRAVITY_M_S2
DT = 0.02  # 50 Hz, as the paper's mocap rate


def body_z(sp: AttitudeSetpoint) -> np.ndarray:
    r = np.array(F.quat_to_rotation_matrix(F.euler_zyx_to_quat(sp.roll_rad, sp.pitch_rad,
                                                               sp.yaw_rad)))
    return r[:, 2]


def produced_acceleration(sp: AttitudeSetpoint, model: ThrustModel) -> np.ndarray:
    """World acceleration (ENU) the setpoint produces on vehicle + load share."""
    return body_z(sp) * sp.thrust * model.max_thrust_n / model.total_mass_kg - np.array([0, 0, G])


def tilt_deg(sp: AttitudeSetpoint) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, body_z(sp)[2]))))


def hover_estimate(position=(0.0, 0.0, 1.5), rho=(0.0, 0.0, -1.0), rho_rate=(0.0, 0.0, 0.0)):
    return VehicleEstimate(position, (0.0, 0.0, 0.0), rho, rho_rate)


# --------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("make", [
    lambda: VehicleLimits(tilt_max_deg=61.0),
    lambda: VehicleLimits(thrust_min=0.5, thrust_max=0.4),
    lambda: VehicleLimits(max_vertical_accel_m_s2=G),
    lambda: PositionPidGains(kp=(1.0, -1.0, 1.0)),
    lambda: PositionPidGains(kd=(1.0, 1.0)),
    lambda: SwingPdGains(kd_load=-2.0),
    lambda: SwingPdGains(kp_load=math.nan),
    lambda: ThrustModel(hover_thrust=0.0),
    lambda: ThrustModel(vehicle_mass_kg=0.0),
])
def test_parameter_ranges_are_enforced(make):
    with pytest.raises(ValueError):
        make()


def test_thrust_model_numbers():
    m = ThrustModel(vehicle_mass_kg=0.5, load_mass_share_kg=0.022, hover_thrust=0.5)
    assert m.max_thrust_n == pytest.approx(0.5 * G / 0.5)            # 9.81 N
    assert m.loaded_hover_thrust == pytest.approx(0.5 * 0.522 / 0.5)  # 0.522


# --------------------------------------------------------------------------- eq. 14

@pytest.mark.parametrize("n_vehicles", [1, 2])
@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -2.5])
def test_hover_equilibrium(n_vehicles, yaw):
    model = ThrustModel(0.5, 0.022 / n_vehicles, 0.5)
    ctl = LoadController(model=model)
    ref = VehicleReference((0.0, 0.0, 1.5), yaw_rad=yaw)
    for _ in range(50):
        sp = ctl.update(DT, hover_estimate(), ref, swing_control=True)
    expected = 0.5 * (0.5 + 0.022 / n_vehicles) / 0.5      # hover * (m_Q + m_L_share) / m_Q
    assert sp.thrust == pytest.approx(expected, abs=1e-12)
    assert (sp.roll_rad, sp.pitch_rad) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert sp.yaw_rad == yaw
    assert ctl.integral_m_s == pytest.approx((0.0, 0.0, 0.0))


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, math.pi, -2.0, 0.7])
def test_plus_x_request_tilts_thrust_towards_plus_x(yaw):
    model, limits = ThrustModel(), VehicleLimits()
    out = acceleration_to_attitude((2.0, 0.0, 0.0), yaw, model, limits)
    z = body_z(out.setpoint)
    assert z[0] > 0.0 and abs(z[1]) < 1e-12 and z[2] > 0.0
    assert math.degrees(math.atan2(z[0], z[2])) == pytest.approx(math.degrees(math.atan(2 / G)))
    assert produced_acceleration(out.setpoint, model) == pytest.approx([2.0, 0.0, 0.0], abs=1e-9)
    assert not out.limited
    if yaw == 0.0:   # nose east: accelerate forward = pitch nose down = positive ENU pitch
        assert out.setpoint.pitch_rad > 0.0 and out.setpoint.roll_rad == pytest.approx(0.0)
    if yaw == math.pi / 2:   # nose north: east is to the right = positive roll
        assert out.setpoint.roll_rad > 0.0 and out.setpoint.pitch_rad == pytest.approx(0.0)


acc = st.floats(-30.0, 30.0, allow_nan=False)


@given(st.tuples(acc, acc, acc), st.floats(-math.pi, math.pi))
@settings(max_examples=300)
def test_eq14_within_limits_is_exact_and_limits_hold(a, yaw):
    model = ThrustModel()
    limits = VehicleLimits(tilt_max_deg=35.0, max_horizontal_accel_m_s2=20.0,
                           max_vertical_accel_m_s2=4.0, thrust_min=0.0, thrust_max=1.0)
    out = acceleration_to_attitude(a, yaw, model, limits)
    sp = out.setpoint
    assert all(math.isfinite(v) for v in (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust))
    assert tilt_deg(sp) <= 35.0 + 1e-9
    assert 0.0 <= sp.thrust <= 1.0
    produced = produced_acceleration(sp, model)
    assert produced == pytest.approx(out.applied_acceleration_m_s2, abs=1e-9)
    if not out.limited:
        assert produced == pytest.approx(a, abs=1e-9)
    elif abs(a[2]) <= 4.0 and out.thrust_n / model.max_thrust_n < 1.0 - 1e-9:
        # Only the tilt limit acted: vertical kept, horizontal shrunk in the same direction.
        assert produced[2] == pytest.approx(a[2], abs=1e-9)
        h_req, h_out = np.array(a[:2]), produced[:2]
        assert np.linalg.norm(h_out) <= np.linalg.norm(h_req) + 1e-9
        if np.linalg.norm(h_req) > 1e-6:
            assert np.dot(h_out, h_req) == pytest.approx(np.linalg.norm(h_out)
                                                         * np.linalg.norm(h_req), rel=1e-9)


def test_tilt_limit_keeps_vertical_component():
    model = ThrustModel()
    limits = VehicleLimits(tilt_max_deg=35.0, max_horizontal_accel_m_s2=20.0)
    out = acceleration_to_attitude((15.0, 0.0, 0.0), 0.0, model, limits)
    assert out.limited
    assert tilt_deg(out.setpoint) == pytest.approx(35.0, abs=1e-9)
    a = produced_acceleration(out.setpoint, model)
    assert a[2] == pytest.approx(0.0, abs=1e-9)                # altitude held
    assert a[0] == pytest.approx(G * math.tan(math.radians(35.0)))  # 6.87 m/s^2 left of 15
    # Default horizontal limit (5 m/s^2) acts first: 27.0 deg, under the tilt limit.
    out = acceleration_to_attitude((15.0, 0.0, 0.0), 0.0, model, VehicleLimits())
    assert tilt_deg(out.setpoint) == pytest.approx(math.degrees(math.atan(5.0 / G)))


def test_eq14_matches_paper_formula():
    """Paper eq. 14: phi = asin(u_x sin psi - u_y cos psi), theta = asin((u_x cos psi +
    u_y sin psi) / cos phi), u = horizontal force / |force| (here in ENU, z up)."""
    rng = np.random.default_rng(1)
    model, limits = ThrustModel(), VehicleLimits()
    for _ in range(200):
        a = rng.uniform(-3, 3, 3)
        psi = rng.uniform(-math.pi, math.pi)
        sp = acceleration_to_attitude(a, psi, model, limits).setpoint
        f = a + np.array([0, 0, G])
        ux, uy = f[0] / np.linalg.norm(f), f[1] / np.linalg.norm(f)
        phi = math.asin(ux * math.sin(psi) - uy * math.cos(psi))
        theta = math.asin((ux * math.cos(psi) + uy * math.sin(psi)) / math.cos(phi))
        assert (sp.roll_rad, sp.pitch_rad) == pytest.approx((phi, theta), abs=1e-12)
        assert sp.thrust == pytest.approx(model.total_mass_kg * np.linalg.norm(f)
                                          / model.max_thrust_n)


def test_eq14_matches_facts_ned_formula_through_frames():
    """FACTS section 5: the NED formula applied to the NED request equals our ENU result
    converted by frames.to_mavsdk_attitude."""
    rng = np.random.default_rng(2)
    model, limits = ThrustModel(), VehicleLimits()
    for _ in range(200):
        a = rng.uniform(-3, 3, 3)
        yaw_enu = rng.uniform(-math.pi, math.pi)
        roll_deg, pitch_deg, yaw_deg, thrust = F.to_mavsdk_attitude(
            acceleration_to_attitude(a, yaw_enu, model, limits).setpoint)
        a_n, a_e, a_d = F.enu_to_ned(a)
        psi = math.radians(yaw_deg)
        n = math.sqrt(a_n ** 2 + a_e ** 2 + (a_d - G) ** 2)
        pitch = math.atan2(-(a_n * math.cos(psi) + a_e * math.sin(psi)), G - a_d)
        roll = math.asin((a_e * math.cos(psi) - a_n * math.sin(psi)) / n)
        assert (math.radians(roll_deg), math.radians(pitch_deg)) == pytest.approx(
            (roll, pitch), abs=1e-9)
        # FACTS' thrust = n hover / g is for the vehicle alone; ours carries the load share.
        assert thrust == pytest.approx(n * model.hover_thrust / G * model.total_mass_kg
                                       / model.vehicle_mass_kg)


def test_eq14_never_emits_nan():
    model, limits = ThrustModel(), VehicleLimits()
    for a, yaw in [((math.nan, 0, 0), 0.0), ((0, math.inf, -math.inf), 1.0), ((0, 0, 0), math.nan),
                   ((1e300, -1e300, 1e300), 0.0), ((0, 0, -100.0), 0.0)]:
        out = acceleration_to_attitude(a, yaw, model, limits)
        sp = out.setpoint
        assert all(math.isfinite(v) for v in (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust))
        assert limits.thrust_min <= sp.thrust <= limits.thrust_max
        assert out.limited


def test_free_fall_request_clamps_to_thrust_min_and_stays_level():
    out = acceleration_to_attitude((0.0, 0.0, -100.0), 0.3, ThrustModel(), VehicleLimits())
    # |a_z| capped at 4 m/s^2 -> thrust 0.522 * 5.81 / 9.81 = 0.309, above thrust_min.
    assert out.setpoint.thrust == pytest.approx(0.522 * (G - 4.0) / G)
    assert tilt_deg(out.setpoint) == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------- eq. 13 and 16

def test_eq13_signs_and_feedforward():
    pid = PositionPidGains(kp=(1.0, 2.0, 3.0), ki=(0.0, 0.0, 0.0), kd=(0.5, 0.5, 0.5))
    ctl = LoadController(pid=pid, limits=VehicleLimits(max_horizontal_accel_m_s2=20.0))
    est = VehicleEstimate((1.0, -1.0, 1.0), (0.2, 0.0, -0.4))
    ref = VehicleReference((0.0, 0.0, 1.5), velocity_m_s=(0.0, 0.0, 0.0),
                           acceleration_m_s2=(0.3, 0.0, 0.0))
    ctl.update(DT, est, ref, swing_control=False)
    a_q, a_l = ctl.last_decomposition_m_s2
    # -Kp e_p - Kd e_v + a_ref with e_p = (1, -1, -0.5), e_v = (0.2, 0, -0.4)
    assert a_q == pytest.approx((-1.0 - 0.1 + 0.3, 2.0, 1.5 + 0.2))
    assert a_l == (0.0, 0.0, 0.0)
    assert ctl.last_acceleration_m_s2 == pytest.approx(a_q)


def test_eq16_sign_is_derived_not_printed():
    # Load displaced +x and moving +x relative to the vehicle: the vehicle must accelerate +x.
    a = swing_pd_acceleration(SwingPdGains(kp_load=4.0, kd_load=2.0), (0.1, -0.2, 0.3),
                              (0.5, 0.0, 9.0))
    assert a == pytest.approx((4.0 * 0.1 + 2.0 * 0.5, 4.0 * -0.2, 0.0))   # z ignored


def test_swing_term_uses_rho_reference_and_ignores_unknown_rho():
    ctl = LoadController()
    ref = VehicleReference((0.0, 0.0, 1.5), rho_m=(0.1, 0.0, -0.99))
    ctl.update(DT, hover_estimate(rho=(0.1, 0.0, -0.99)), ref, swing_control=True)
    assert ctl.last_decomposition_m_s2[1] == pytest.approx((0.0, 0.0, 0.0))  # at rho_des
    ctl.update(DT, hover_estimate(rho=(0.0, 0.0, -1.0)), ref, swing_control=True)
    assert ctl.last_decomposition_m_s2[1] == pytest.approx((-0.4, 0.0, 0.0))
    for rho, rate in [(None, None), ((math.nan, 0.0, -1.0), (0.0, 0.0, 0.0))]:
        sp = ctl.update(DT, VehicleEstimate((0, 0, 1.5), (0, 0, 0), rho, rate), ref, True)
        assert ctl.last_decomposition_m_s2[1] == (0.0, 0.0, 0.0)
        assert math.isfinite(sp.thrust)


# --------------------------------------------------------------------------- cable pull, lag

@pytest.mark.parametrize("yaw", [0.0, 1.2])
def test_eq14_compensates_the_expected_cable_pull(yaw):
    """Two vehicles at a 30 deg formation: each cable pulls its vehicle inwards by
    m_L/2 g tan 30 (0.062 N). Eq. 14 with the cable reference puts that into the thrust, so
    hovering needs no position error (the printed eq. 14 leaves it to the integrator)."""
    model, limits = ThrustModel(0.5, 0.011, 0.5), VehicleLimits()
    c = (-math.sin(math.radians(30)), 0.0, -math.cos(math.radians(30)))   # vehicle on +x
    out = acceleration_to_attitude((0.0, 0.0, 0.0), yaw, model, limits, c)
    force = body_z(out.setpoint) * out.thrust_n
    pull = 0.011 * G * math.tan(math.radians(30))
    assert force == pytest.approx([pull, 0.0, model.total_mass_kg * G], abs=1e-9)
    assert out.applied_acceleration_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # with an acceleration asked: the vehicle's own mass accelerates, the cable pulls as before
    out = acceleration_to_attitude((1.0, -0.5, 0.0), yaw, model, limits, c)
    force = body_z(out.setpoint) * out.thrust_n
    assert force[:2] == pytest.approx([0.5 * 1.0 + pull, 0.5 * -0.5], abs=1e-9)
    assert out.applied_acceleration_m_s2 == pytest.approx((1.0, -0.5, 0.0), abs=1e-9)
    # a vertical cable (one vehicle, hover geometry) or none: eq. 14 as printed
    plain = acceleration_to_attitude((1.0, -0.5, 0.0), yaw, model, limits)
    vertical = acceleration_to_attitude((1.0, -0.5, 0.0), yaw, model, limits, (0, 0, -1.0))
    assert body_z(vertical.setpoint)[:2] * vertical.thrust_n == pytest.approx(
        [0.5 * 1.0, 0.5 * -0.5], abs=1e-9)
    assert produced_acceleration(plain.setpoint, model) == pytest.approx([1.0, -0.5, 0.0])
    # a cable reference that does not point down is ignored
    side = acceleration_to_attitude((1.0, -0.5, 0.0), yaw, model, limits, (1.0, 0.0, -0.1))
    assert side.setpoint == plain.setpoint


def _lagging_load(ctl, seconds, v_load=(1.0, 0.0, 0.0), lag_m=0.05, swing=True):
    """A vehicle flying straight at constant speed on its reference; its load hangs lag_m
    behind the reference cable (air drag). Returns the controller's last terms."""
    v = np.array(v_load)
    for k in range(round(seconds / DT)):
        p = np.array([0.0, 0.0, 2.0]) + v * k * DT
        back = -lag_m * v / max(np.linalg.norm(v), 1e-9)
        est = VehicleEstimate(p, v, (back[0], back[1], -1.0), (0.0, 0.0, 0.0))
        ctl.update(DT, est, VehicleReference(p, velocity_m_s=v), swing)
    return ctl.last_terms


def test_cable_lag_is_learnt_and_compensated():
    no_i = PositionPidGains(ki=(0.0, 0.0, 0.0))
    ctl = LoadController(pid=no_i)
    terms = _lagging_load(ctl, 15.0)
    assert ctl.cable_lag_s == pytest.approx(0.05, rel=1e-3)          # 5 cm at 1 m/s
    # the references are moved: rho_des 5 cm back (no swing term for the drag offset), the
    # vehicle 5 cm ahead (eq. 13 pulls it forward so the load itself is on its path)
    assert terms.swing_term_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)  # 2e-4 m left
    assert terms.position_term_m_s2[0] == pytest.approx(1.0 * 0.05, rel=1e-2)  # kp * shift
    # without the compensation the swing term fights the offset and nothing moves ahead
    off = LoadController(pid=no_i, swing=SwingPdGains(lag_adapt_s=0.0))
    terms = _lagging_load(off, 15.0)
    assert off.cable_lag_s == 0.0
    assert terms.swing_term_m_s2[0] == pytest.approx(4.0 * -0.05)
    assert terms.position_term_m_s2[0] == pytest.approx(0.0, abs=1e-12)


def test_cable_lag_not_learnt_at_a_hold_and_bounded():
    ctl = LoadController()
    _lagging_load(ctl, 10.0, v_load=(0.2, 0.0, 0.0))      # below 0.3 m/s: not learnt
    assert ctl.cable_lag_s == 0.0
    _lagging_load(ctl, 30.0, lag_m=1.0)                   # absurd offset: clamped
    assert ctl.cable_lag_s == pytest.approx(ctl.swing.lag_max_s)
    lead = LoadController()
    _lagging_load(lead, 10.0, lag_m=-0.05)                # load ahead: kappa stays >= 0
    assert lead.cable_lag_s == 0.0


# --------------------------------------------------------------------------- robustness

def test_non_finite_estimate_gives_safe_setpoint_and_keeps_integrator():
    ctl = LoadController()
    ref = VehicleReference((0.5, 0.0, 1.5), yaw_rad=1.0)
    for _ in range(10):
        ctl.update(DT, hover_estimate(), ref, True)
    integral = ctl.integral_m_s
    sp = ctl.update(DT, VehicleEstimate((math.nan, 0, 1.5), (0, 0, 0)), ref, True)
    assert sp == AttitudeSetpoint(0.0, 0.0, 1.0, pytest.approx(0.522))
    assert ctl.fallback_count == 1 and ctl.last_terms.fallback
    assert ctl.integral_m_s == integral
    # Non-finite yaw: the last good yaw is held.
    sp = ctl.update(DT, hover_estimate(), VehicleReference((0, 0, 1.5), yaw_rad=math.nan), True)
    assert sp.yaw_rad == 1.0 and math.isfinite(sp.thrust)
    with pytest.raises(ValueError):
        ctl.update(-0.01, hover_estimate(), ref, True)
    with pytest.raises(ValueError):
        ctl.update(math.nan, hover_estimate(), ref, True)


def test_reset_clears_state():
    ctl = LoadController()
    ref = VehicleReference((0.3, 0.0, 1.5))                     # inside the integral zone
    for _ in range(20):
        ctl.update(DT, hover_estimate(), ref, True)
    assert ctl.integral_m_s[0] != 0.0 and ctl.swing_weight == 1.0
    ctl.reset()
    assert ctl.integral_m_s == (0.0, 0.0, 0.0) and ctl.cable_lag_s == 0.0
    assert ctl.last_acceleration_m_s2 is None and ctl.last_decomposition_m_s2 is None


# --------------------------------------------------------------------------- anti-windup

def test_integrator_clamp():
    # Small error, no saturation: integrates e*t until |Ki int| reaches the limit.
    pid = PositionPidGains(ki=(0.2, 0.2, 1.0), integral_limit_m_s2=1.5, integral_zone_m=math.inf)
    ctl = LoadController(pid=pid)
    ref = VehicleReference((0.5, 0.0, 1.5))                     # e_p x = -0.5 m
    for _ in range(50):                                          # 1 s
        ctl.update(DT, hover_estimate(), ref, False)
    assert ctl.integral_m_s[0] == pytest.approx(-0.5, rel=1e-9)  # -0.5 m * 1 s
    for _ in range(5000):                                        # 100 s
        ctl.update(DT, hover_estimate(), ref, False)
    assert ctl.integral_m_s[0] == pytest.approx(-1.5 / 0.2)      # clamped: Ki int = 1.5 m/s^2
    assert ctl.last_terms.integral_term_m_s2[0] == pytest.approx(1.5)


def test_no_windup_while_saturated_in_the_same_direction():
    always = PositionPidGains(integral_zone_m=math.inf)          # no integral separation here
    ctl = LoadController(pid=always)                             # horizontal limit 5 m/s^2
    ref = VehicleReference((10.0, 0.0, 1.5))                     # 10 m away: a_Q x = 10 > 5
    for _ in range(250):                                         # 5 s held at the limit
        ctl.update(DT, hover_estimate(), ref, False)
    assert ctl.last_terms.limited
    assert ctl.integral_m_s[0] == 0.0   # without the check it would be at its clamp (-7.5 m s)
    # Same error, limits wide enough: integrates normally.
    wide = LoadController(pid=always,
                          limits=VehicleLimits(max_horizontal_accel_m_s2=20.0, tilt_max_deg=60))
    for _ in range(250):
        wide.update(DT, hover_estimate(), ref, False)
    assert not wide.last_terms.limited
    assert wide.integral_m_s[0] == pytest.approx(-7.5)          # -10 m * 5 s, clamped at -7.5


def test_integral_separation_holds_the_integral_outside_the_zone():
    ctl = LoadController(pid=PositionPidGains(integral_zone_m=0.5))
    edge, near = VehicleReference((0.4, 0.3, 1.5)), VehicleReference((0.3, 0.3, 1.5))
    for _ in range(50):                        # |e_xy| = 0.5 m: on the edge, integrates
        ctl.update(DT, hover_estimate(), edge, False)
    assert ctl.integral_m_s[:2] == pytest.approx((-0.4, -0.3))
    step = VehicleReference((-1.0, -1.0, 1.5))  # a 2.8 m step: held, not reset, not wound up
    for _ in range(100):
        ctl.update(DT, hover_estimate(), step, False)
    assert ctl.integral_m_s[:2] == pytest.approx((-0.4, -0.3))
    for _ in range(50):
        ctl.update(DT, hover_estimate(), near, False)
    assert ctl.integral_m_s[:2] == pytest.approx((-0.7, -0.6))
    # z is always integrated (a hover-thrust mismatch), whatever the horizontal error
    ctl2 = LoadController(pid=PositionPidGains(integral_zone_m=0.3))
    for _ in range(50):
        ctl2.update(DT, hover_estimate(), VehicleReference((2.0, 0.0, 2.1)), False)
    assert ctl2.integral_m_s == pytest.approx((0.0, 0.0, -0.6))
    assert PositionPidGains().integral_zone_m == 0.3
    with pytest.raises(ValueError):
        PositionPidGains(integral_zone_m=0.0)


def test_integrator_may_unwind_while_saturated():
    always = PositionPidGains(integral_zone_m=math.inf)          # no integral separation here
    ctl = LoadController(pid=always)
    # Charge the integrator: vehicle 0.5 m beyond the reference for 20 s -> int = +7.5 (clamp).
    for _ in range(1000):
        ctl.update(DT, hover_estimate(position=(0.5, 0.0, 1.5)), VehicleReference((0, 0, 1.5)),
                   False)
    charged = ctl.integral_m_s[0]
    assert charged == pytest.approx(7.5)
    # Now saturate high through a big feed-forward while e_p is still positive: integrating
    # moves the output down (-Ki e_p < 0), away from the limit, so it is allowed.
    ref = VehicleReference((0.0, 0.0, 1.5), acceleration_m_s2=(20.0, 0.0, 0.0))
    ctl.update(DT, hover_estimate(position=(0.5, 0.0, 1.5)), ref, False)
    assert ctl.last_terms.limited
    assert ctl.integral_m_s[0] == pytest.approx(charged)        # at the clamp, still there
    ctl.update(DT, hover_estimate(position=(-0.5, 0.0, 1.5)), ref, False)
    # e_p < 0 now pushes the output up, into the limit: not integrated.
    assert ctl.integral_m_s[0] == pytest.approx(charged)
    ctl2 = LoadController(pid=always)
    for _ in range(10):
        ctl2.update(DT, hover_estimate(position=(0.5, 0.0, 1.5)), ref, False)
    assert ctl2.last_terms.limited
    assert ctl2.integral_m_s[0] == pytest.approx(0.5 * 10 * DT)  # unwinding side integrates


# --------------------------------------------------------------------------- planar swing model

def simulate_swing(controller_on, *, printed_sign=False, theta0_deg=15.0, duration_s=8.0,
                   axis=(1.0, 0.0), yaw_rad=0.0, tau_s=0.1, cable_m=1.0, m_q=0.5, m_l=0.022,
                   switch_at_s=None, ctl=None, dt_sim=0.001):
    """Planar cart-pendulum along the horizontal unit vector ``axis``.

    Returns (t_s, theta_deg, commanded acceleration along axis per control tick, ticks_t_s).
    ``printed_sign`` feeds the controller the mirror image of rho (rho_des = 0, so
    ``+K e_L`` of the mirrored error is ``-K e_L``): eq. 16 exactly as printed.
    ``switch_at_s``: swing control is ``not controller_on`` before it, ``controller_on`` after.
    """
    g = G
    d = np.array([axis[0], axis[1], 0.0]) / math.hypot(*axis)
    ctl = ctl or LoadController(model=ThrustModel(m_q, m_l, 0.5))
    x = xd = 0.0
    th, thd = math.radians(theta0_deg), 0.0
    a_lag = a_set = 0.0
    n_ctl = round(DT / dt_sim)
    ts, ths, cmds, ticks = [], [], [], []
    ref = VehicleReference((0.0, 0.0, 1.5), yaw_rad=yaw_rad)
    for i in range(round(duration_s / dt_sim)):
        t = i * dt_sim
        if i % n_ctl == 0:
            s, c = math.sin(th), math.cos(th)
            rho_h, rho_rate_h = cable_m * s, cable_m * c * thd
            if printed_sign:
                rho_h, rho_rate_h = -rho_h, -rho_rate_h
            est = VehicleEstimate(tuple(x * d + [0, 0, 1.5]), tuple(xd * d),
                                  tuple(rho_h * d + [0, 0, -cable_m * c]),
                                  tuple(rho_rate_h * d + [0, 0, cable_m * s * thd]))
            on = controller_on if switch_at_s is None or t >= switch_at_s else not controller_on
            sp = ctl.update(DT, est, ref, swing_control=on)
            a_vec = produced_acceleration(sp, ctl.model)
            a_set = float(np.dot(a_vec, d))
            cmds.append(float(np.dot(ctl.last_acceleration_m_s2, d)))
            ticks.append(t)
        a_lag += (a_set - a_lag) * dt_sim / tau_s
        u = (m_q + m_l) * a_lag          # horizontal thrust force on the vehicle, N
        s, c = math.sin(th), math.cos(th)
        # (m_q + m_l) x'' + m_l L (th'' c - th'^2 s) = u ;  x'' c + L th'' + g s = 0
        xdd = (u + m_l * g * s * c + m_l * cable_m * thd ** 2 * s) / (m_q + m_l - m_l * c * c)
        thdd = -(xdd * c + g * s) / cable_m
        xd += xdd * dt_sim
        x += xd * dt_sim
        thd += thdd * dt_sim
        th += thd * dt_sim
        ts.append(t + dt_sim)
        ths.append(math.degrees(th))
    return np.array(ts), np.array(ths), np.array(cmds), np.array(ticks)


def settle_time_s(t, theta_deg, threshold_deg=1.0):
    """Time after which |theta| stays below the threshold (inf if it never does)."""
    above = np.nonzero(np.abs(theta_deg) >= threshold_deg)[0]
    if len(above) == 0:
        return 0.0
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


@pytest.mark.parametrize("axis,yaw", [((1.0, 0.0), 0.0), ((0.0, 1.0), math.pi / 2),
                                      ((1.0, 1.0), 1.0)])
def test_swing_control_with_derived_sign_damps(axis, yaw):
    t, th, _, _ = simulate_swing(True, axis=axis, yaw_rad=yaw)
    ts = settle_time_s(t, th)
    # Measured 1.57 s (15 deg -> below 1 deg for good) with the default gains, on every axis.
    assert ts < 2.0, ts
    assert np.max(np.abs(th[t > 4.0])) < 0.5                  # measured 0.28 deg


def test_swing_control_robust_to_more_lag():
    t, th, _, _ = simulate_swing(True, tau_s=0.15)
    assert settle_time_s(t, th) < 3.0     # measured 1.44 s


def test_printed_sign_adds_energy():
    t, th, _, _ = simulate_swing(True, printed_sign=True)
    # The swing grows: 72 deg within 3 s (measured) and the pendulum ends up going over the
    # top in this rigid-cable model.
    assert np.max(np.abs(th[t < 3.0])) > 30.0
    assert settle_time_s(t, th) == math.inf


def test_free_swing_does_not_settle_in_8_s():
    t, th, _, _ = simulate_swing(False)
    # Swing control off: eq. 13 holds the vehicle (moved 1.4 cm at most) and only the
    # vehicle's small reaction removes energy. Measured: still 10.6 deg in the last second.
    assert settle_time_s(t, th) == math.inf
    assert np.max(np.abs(th[t > 7.0])) > 8.0


# --------------------------------------------------------------------------- bumpless switch

def _max_step(cmds, ticks, t0, t1):
    sel = (ticks[1:] >= t0) & (ticks[1:] < t1)
    return float(np.max(np.abs(np.diff(cmds))[sel]))


def test_switch_on_is_bumpless():
    # Free swing for 2.5 s (about 14 deg left), then swing control on, at a phase where the
    # full swing term is large (1.58 m/s^2, the step an instant switch makes).
    t, th, cmds, ticks = simulate_swing(True, switch_at_s=2.5, duration_s=6.0)
    around = _max_step(cmds, ticks, 2.45, 3.1)
    before = _max_step(cmds, ticks, 1.0, 2.45)
    # Measured: at most 0.15 m/s^2 per tick around the switch (ramp step 0.1 plus the active
    # controller's own motion), 0.005 m/s^2 per tick during free swing.
    assert around < 0.25, around
    assert before < 0.05
    # And it still damps: below 1 deg for good 1.73 s after the switch (measured).
    assert settle_time_s(t, th) < 2.5 + 2.5
    instant = LoadController(swing=SwingPdGains(switch_ramp_s=0.0))
    _, _, cmds0, ticks0 = simulate_swing(True, switch_at_s=2.5, duration_s=3.5, ctl=instant)
    assert _max_step(cmds0, ticks0, 2.45, 3.1) > 1.0            # measured 1.58 m/s^2


def test_switch_off_is_bumpless():
    # Swing control on from a 15 deg swing, off at 0.5 s while the swing term is large.
    # Measured: 0.15 m/s^2 per tick at most after the switch, 0.16 before it (control on).
    t, th, cmds, ticks = simulate_swing(False, switch_at_s=0.5, duration_s=2.0)
    assert _max_step(cmds, ticks, 0.45, 1.0) < 0.25
    ctl = LoadController()
    simulate_swing(False, switch_at_s=0.5, duration_s=1.5, ctl=ctl)
    assert ctl.swing_weight == 0.0
    assert ctl.last_decomposition_m_s2[1] == (0.0, 0.0, 0.0)   # eq. 13 alone after the ramp


def test_switch_step_bound_in_constant_state():
    """Same state on both sides of the switch: the command moves by dt/ramp of the swing term."""
    ctl = LoadController()
    est = hover_estimate(rho=(0.25, -0.1, -0.96), rho_rate=(0.6, 0.2, 0.0))
    ref = VehicleReference((0.0, 0.0, 1.5))
    ctl.update(DT, est, ref, False)
    a0 = np.array(ctl.last_acceleration_m_s2)
    ctl.update(DT, est, ref, True)
    a1 = np.array(ctl.last_acceleration_m_s2)
    full = np.array(swing_pd_acceleration(ctl.swing, (0.25, -0.1, 0.0), (0.6, 0.2, 0.0)))
    assert a1 - a0 == pytest.approx(full * DT / 0.3, abs=1e-12)
    assert np.linalg.norm(a1 - a0) == pytest.approx(0.0667 * np.linalg.norm(full), rel=1e-2)
    for _ in range(14):
        ctl.update(DT, est, ref, True)
    assert ctl.swing_weight == pytest.approx(1.0)
    assert np.array(ctl.last_acceleration_m_s2) - a0 == pytest.approx(full, abs=1e-9)


def _pull_setpoint(feedback, rho, swing=True):
    """One tick at the reference, the load hanging at rho (reference: straight below, 1 m),
    no swing PD: what eq. 14's pull compensation alone makes of the measured cable."""
    model = ThrustModel(0.5, 0.2, 0.5)
    ctl = LoadController(swing=SwingPdGains(kp_load=0.0, kd_load=0.0, lag_adapt_s=0.0,
                                            cable_pull_feedback=feedback), model=model)
    ctl.update(DT, hover_estimate(rho=rho), VehicleReference((0.0, 0.0, 1.5)), swing)
    sp = ctl.last_setpoint
    return body_z(sp) * sp.thrust * model.max_thrust_n, ctl.last_terms, model


@pytest.mark.parametrize("feedback, angle_deg", [(1.0, 20.0), (0.5, 10.0), (0.0, 0.0)])
def test_cable_pull_feedback_cancels_the_measured_pull(feedback, angle_deg):
    """A heavy load (0.2 kg on 0.5 kg) swung 20 deg towards +x pulls its vehicle that way by
    m_L g tan 20 deg. With full pull feedback the vehicle leans against exactly that (its own
    acceleration stays what eq. 17 asked: none); half of it takes the cable halfway between
    reference and measurement (10 deg); none leaves eq. 14 with the reference (vertical)."""
    a = math.radians(20.0)
    force, terms, model = _pull_setpoint(feedback, (math.sin(a), 0.0, -math.cos(a)))
    lean = 0.2 * G * math.tan(math.radians(angle_deg))
    assert force == pytest.approx([-lean, 0.0, model.total_mass_kg * G], abs=1e-9)
    assert terms.applied_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_cable_pull_feedback_only_with_swing_control_and_a_taut_cable():
    a = math.radians(20.0)
    swung = (math.sin(a), 0.0, -math.cos(a))
    level = [0.0, 0.0, 0.7 * G]
    off, _, _ = _pull_setpoint(1.0, swung, swing=False)          # swing control off
    assert off == pytest.approx(level, abs=1e-9)
    slack, _, _ = _pull_setpoint(1.0, tuple(0.5 * c for c in swung))   # half the length
    assert slack == pytest.approx(level, abs=1e-9)
    unseen, _, _ = _pull_setpoint(1.0, None)
    assert unseen == pytest.approx(level, abs=1e-9)
    with pytest.raises(ValueError, match="cable_pull_feedback"):
        SwingPdGains(cable_pull_feedback=1.5)


def _resting_offset(ctl, seconds, offset_m=0.05, v_ref=(0.0, 0.0, 0.0), swing=True):
    """The vehicle on its reference, the load resting 5 cm off its reference in x (a cable not
    as declared); returns the last terms."""
    for _ in range(round(seconds / DT)):
        est = VehicleEstimate((0.0, 0.0, 2.0), v_ref, (offset_m, 0.0, -1.0), (0.0, 0.0, 0.0))
        ctl.update(DT, est, VehicleReference((0.0, 0.0, 2.0), velocity_m_s=v_ref), swing)
    return ctl.last_terms


def test_load_offset_is_learnt_at_rest_and_both_references_move():
    no_i = PositionPidGains(ki=(0.0, 0.0, 0.0))
    ctl = LoadController(pid=no_i, swing=SwingPdGains(load_offset_adapt_s=2.0))
    terms = _resting_offset(ctl, 20.0)
    assert ctl.load_offset_m == pytest.approx((0.05, 0.0), abs=1e-4)
    # rho_des moved with it: eq. 16 sees no offset; the vehicle's reference moved opposite:
    # eq. 13 takes it 5 cm towards -x, which puts the load on its goal
    assert terms.swing_term_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    assert terms.position_term_m_s2[0] == pytest.approx(-1.0 * 0.05, rel=1e-2)
    # off (the default): eq. 16 pushes against the offset, the reference stays
    off = LoadController(pid=no_i)
    terms = _resting_offset(off, 20.0)
    assert off.load_offset_m == (0.0, 0.0)
    assert terms.swing_term_m_s2[0] == pytest.approx(4.0 * 0.05)
    assert terms.position_term_m_s2[0] == pytest.approx(0.0, abs=1e-12)


def test_load_offset_is_learnt_while_the_offset_itself_holds_the_vehicle_off_its_reference():
    """Eq. 16 pushing against a cable offset holds the vehicles off their references (two
    vehicles, cables 5 % unequal at 1.4 m: a metre): at rest there, the estimate must still be
    learnt, or it never is where it is needed."""
    ctl = LoadController(pid=PositionPidGains(ki=(0.0, 0.0, 0.0)),
                         swing=SwingPdGains(load_offset_adapt_s=2.0))
    for _ in range(round(20.0 / DT)):      # the vehicle resting 0.8 m off its reference
        est = VehicleEstimate((0.8, 0.0, 2.0), (0.0, 0.0, 0.0), (0.1, 0.0, -1.0), (0, 0, 0))
        ctl.update(DT, est, VehicleReference((0.0, 0.0, 2.0)), True)
    assert ctl.load_offset_m == pytest.approx((0.1, 0.0), abs=1e-3)
    assert ctl.last_terms.swing_term_m_s2[0] == pytest.approx(0.0, abs=1e-3)


def test_load_offset_not_learnt_while_moving_or_swing_control_off():
    gains = SwingPdGains(load_offset_adapt_s=2.0)
    moving = LoadController(swing=gains)
    _resting_offset(moving, 10.0, v_ref=(0.5, 0.0, 0.0))     # a moving reference: not at rest
    assert moving.load_offset_m == (0.0, 0.0)
    free = LoadController(swing=gains)
    _resting_offset(free, 10.0, swing=False)
    assert free.load_offset_m == (0.0, 0.0)
    far = LoadController(swing=gains)
    _resting_offset(far, 10.0, offset_m=0.6)                 # bounded by 0.3 m
    assert far.load_offset_m[0] == pytest.approx(0.3)
    long = LoadController(swing=gains)                       # a 4 m cable: 15 % of it, 0.6 m
    for _ in range(round(10.0 / DT)):
        est = VehicleEstimate((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.9, 0.0, -3.9), (0, 0, 0))
        long.update(DT, est, VehicleReference((0.0, 0.0, 5.0), rho_m=(0.0, 0.0, -4.0)), True)
    assert long.load_offset_m[0] == pytest.approx(0.6)
    creeping = LoadController(swing=gains)                   # the reference at rest, the
    for _ in range(round(10.0 / DT)):                        # vehicle (and load) still moving
        est = VehicleEstimate((0.0, 0.0, 2.0), (0.5, 0.0, 0.0), (0.05, 0.0, -1.0),
                              (-0.5, 0.0, 0.0))
        creeping.update(DT, est, VehicleReference((0.0, 0.0, 2.0)), True)
    assert creeping.load_offset_m == (0.0, 0.0)
    floor = LoadController(swing=gains)                      # slack: the load on the floor
    for _ in range(200):
        est = VehicleEstimate((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.1, 0.0, -0.5), (0, 0, 0))
        floor.update(DT, est, VehicleReference((0.0, 0.0, 0.5)), True)
    assert floor.load_offset_m == (0.0, 0.0)
    with pytest.raises(ValueError, match="load_offset_adapt_s"):
        SwingPdGains(load_offset_adapt_s=-1.0)


def _hanging_off(ctl, seconds, hang_x_m=0.05, rho_x_m=0.05, vehicle_x_m=0.0):
    """The vehicle at rest at vehicle_x_m (reference at 0), the load resting rho_x_m off
    rho_des in x, where the pair's heights hang it hang_x_m off (rho_hang_m)."""
    for _ in range(round(seconds / DT)):
        est = VehicleEstimate((vehicle_x_m, 0.0, 2.0), (0.0, 0.0, 0.0), (rho_x_m, 0.0, -1.0),
                              (0.0, 0.0, 0.0))
        ref = VehicleReference((0.0, 0.0, 2.0), rho_hang_m=(hang_x_m, 0.0, -1.0))
        ctl.update(DT, est, ref, True)
    return ctl.last_terms


def test_eq16s_p_reads_the_load_against_where_it_hangs_and_nothing_else_does():
    """rho_hang_m moves eq. 16's P only: a load hanging where the pair's heights put it is no
    swing; its rate term, eq. 13 and the cable-pull compensation keep eq. 23's rho_des."""
    no_i = PositionPidGains(ki=(0.0, 0.0, 0.0))
    hung = LoadController(pid=no_i)
    terms = _hanging_off(hung, 0.1)
    assert terms.swing_term_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert terms.position_term_m_s2[0] == pytest.approx(0.0, abs=1e-12)
    swinging = LoadController(pid=no_i)                # 3 cm further than it hangs: a swing
    terms = _hanging_off(swinging, 0.1, rho_x_m=0.08)
    assert terms.swing_term_m_s2[0] == pytest.approx(4.0 * 0.03)
    plain = LoadController(pid=no_i)                   # no rho_hang_m: eq. 23's rho_des
    terms = _resting_offset(plain, 0.1)
    assert terms.swing_term_m_s2[0] == pytest.approx(4.0 * 0.05)
    # the pull compensation: the same setpoint with and without rho_hang_m when P is equal
    pull = SwingPdGains(kp_load=0.0, cable_pull_feedback=0.0)
    a, b = LoadController(pid=no_i, swing=pull), LoadController(pid=no_i, swing=pull)
    _hanging_off(a, 0.1)
    _resting_offset(b, 0.1)
    assert a.last_setpoint == b.last_setpoint


def test_a_lasting_deformation_is_learnt_once_and_its_load_brought_to_the_goal():
    """With the load-offset estimate on, a deformation that lasts (the pair's heights stay
    apart) is learnt against eq. 23's rho_des, as any offset: the vehicle's reference moves
    to bring the load to its goal, and eq. 16's P, which read it as no swing from the start,
    reads it so still (not twice)."""
    no_i = PositionPidGains(ki=(0.0, 0.0, 0.0))
    ctl = LoadController(pid=no_i, swing=SwingPdGains(load_offset_adapt_s=2.0))
    first = _hanging_off(ctl, DT)
    assert first.swing_term_m_s2[0] == pytest.approx(0.0, abs=1e-12)
    terms = _hanging_off(ctl, 20.0)
    assert ctl.load_offset_m == pytest.approx((0.05, 0.0), abs=1e-4)
    assert terms.swing_term_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-4)
    assert terms.position_term_m_s2[0] == pytest.approx(-1.0 * 0.05, rel=1e-2)
    # the heights trimmed (rho_hang_m back on rho_des) and the load back with them: the
    # estimate unlearns it at rest, and eq. 16 sees no swing on the way
    worst = 0.0
    for _ in range(round(20.0 / DT)):
        terms = _hanging_off(ctl, DT, hang_x_m=0.0, rho_x_m=0.0)
        worst = max(worst, abs(terms.swing_term_m_s2[0]))
    assert ctl.load_offset_m == pytest.approx((0.0, 0.0), abs=1e-4)
    assert worst == pytest.approx(0.0, abs=1e-9)
