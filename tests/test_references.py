"""Load trajectories and vehicle references (offboard.core.trajectories, offboard.core.formation)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from offboard.core.references import (
    FD_STEP_S,
    GRAVITY_M_S2,
    PEAK_SPEED_FACTOR,
    Circle,
    Formation,
    Hold,
    Land,
    LoadReference,
    TakeOff,
    Trajectory,
    Waypoint,
    check_circle,
    circle_tilt_rad,
    min_vehicle_radius_m,
    vehicle_references,
    vehicles_from_load,
)

G = GRAVITY_M_S2
E3 = np.array([0.0, 0.0, 1.0])
M_LOAD_KG = 0.022  # paper's load


def _fields(ref: LoadReference):
    return (ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2, ref.jerk_m_s3,
            ref.snap_m_s4)


def _cable_angle_deg(v) -> float:
    up = -v.rho_m  # vehicle minus load
    return math.degrees(math.acos(up[2] / np.linalg.norm(up)))


def _tensions(load: LoadReference, vehicles, m_load_kg: float = M_LOAD_KG):
    """Tensions along the cables that produce m_L (a_L + g e3) (least squares / min norm)."""
    dirs = np.array([-v.rho_m / np.linalg.norm(v.rho_m) for v in vehicles]).T  # (3, N)
    force = m_load_kg * (load.acceleration_m_s2 + G * E3)
    t, *_ = np.linalg.lstsq(dirs, force, rcond=None)
    return t, dirs @ t - force


# Trajectories whose load position is C4 (snap continuous): vehicle references continuous.
def _smooth_trajectories():
    return {
        "waypoint_smooth": Waypoint((1, 1, 1.5), (-1, -1, 1.5), duration_s=5.0, profile="smooth"),
        "waypoint_trapezoid": Waypoint((1, 1, 1.5), (-1, -1, 2.0), duration_s=6.0,
                                       profile="trapezoid"),
        "circle": Circle((0.2, -0.1), 1.0, 1.25, 1.5, revolutions=2, start_phase_rad=0.3,
                         spin_up_s=3.0),
        "circle_cw": Circle((0, 0), 0.8, -0.75, 1.2, revolutions=1.5, spin_up_s=4.0),
    }


def _all_trajectories():
    trajs = dict(_smooth_trajectories())
    trajs["waypoint_minjerk"] = Waypoint((1, 1, 1.5), (-1, -1, 1.5), duration_s=5.0)
    trajs["takeoff"] = TakeOff((0.3, 0.4), 1.5, 6.0, suspension_height_m=1.0)
    trajs["land"] = Land((0.3, 0.4), 1.5, 6.0, suspension_height_m=math.cos(0.5))
    trajs["hold"] = Hold((0.1, 0.2, 1.0), yaw_rad=0.4)
    return trajs


# ---------------------------------------------------------------------------------------------
# Load trajectories


def test_protocol_and_hold():
    hold = Hold((0.1, 0.2, 1.0), yaw_rad=0.4)
    assert isinstance(hold, Trajectory)
    assert hold.duration_s == math.inf
    for t in (-1.0, 0.0, 3.3, 1e6):
        ref = hold.update(t)
        np.testing.assert_array_equal(ref.position_m, [0.1, 0.2, 1.0])
        for x in _fields(ref)[1:]:
            np.testing.assert_array_equal(x, np.zeros(3))
        assert ref.yaw_rad == 0.4
    with pytest.raises(ValueError):
        hold.update(math.nan)
    with pytest.raises(ValueError):
        Hold((0, 0))


def test_waypoint_minjerk_rest_to_rest_and_midpoint():
    start, goal = np.array([1.0, 1.0, 1.5]), np.array([-1.0, -1.0, 1.5])
    wp = Waypoint(start, goal, duration_s=5.0)
    assert wp.profile == "minjerk" and wp.arrival_t_s == wp.duration_s == 5.0
    r0, r1, rmid = wp.update(0.0), wp.update(5.0), wp.update(2.5)
    np.testing.assert_allclose(r0.position_m, start)
    np.testing.assert_allclose(r1.position_m, goal)
    for r in (r0, r1):
        np.testing.assert_allclose(r.velocity_m_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(r.acceleration_m_s2, 0.0, atol=1e-12)
    np.testing.assert_allclose(rmid.position_m, 0.5 * (start + goal), atol=1e-12)
    # Peak speed at half time: 15/8 D / T.
    assert np.linalg.norm(rmid.velocity_m_s) == pytest.approx(1.875 * 2 * math.sqrt(2) / 5.0)
    # Before the start / after arrival: start / goal at rest.
    np.testing.assert_allclose(wp.update(-1.0).position_m, start)
    np.testing.assert_allclose(wp.update(99.0).position_m, goal)
    np.testing.assert_allclose(wp.update(99.0).velocity_m_s, 0.0)


@pytest.mark.parametrize("profile", ["minjerk", "smooth", "trapezoid"])
def test_waypoint_duration_from_peak_speed(profile):
    wp = Waypoint((0, 0, 1), (3, 4, 1), speed_m_s=0.5, profile=profile)
    assert wp.duration_s == pytest.approx(PEAK_SPEED_FACTOR[profile] * 5.0 / 0.5)
    ts = np.linspace(0, wp.duration_s, 2001)
    speeds = [np.linalg.norm(wp.update(t).velocity_m_s) for t in ts]
    assert max(speeds) == pytest.approx(0.5, rel=1e-6)
    assert wp.peak_speed_m_s == pytest.approx(0.5)
    np.testing.assert_allclose(wp.update(wp.duration_s / 2).position_m, [1.5, 2.0, 1.0],
                               atol=1e-12)
    for t in (0.0, wp.duration_s):
        np.testing.assert_allclose(wp.update(t).velocity_m_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(wp.update(t).acceleration_m_s2, 0.0, atol=1e-12)


def test_waypoint_step_is_setpoint_jump_with_zero_feedforward():
    wp = Waypoint((1, 1, 1), (-1, -1, 1), profile="step")
    assert wp.arrival_t_s == 0.0 and wp.duration_s == 0.0
    for t in (0.0, 0.02, 10.0):
        ref = wp.update(t)
        np.testing.assert_array_equal(ref.position_m, [-1, -1, 1])
        for x in _fields(ref)[1:]:
            np.testing.assert_array_equal(x, 0.0)
    for form in (Formation(1.0), Formation(1.0, math.radians(30), 0.7, 2)):
        for v in vehicle_references(form, wp, 0.0):
            np.testing.assert_array_equal(v.velocity_m_s, 0.0)
            np.testing.assert_array_equal(v.acceleration_m_s2, 0.0)
            np.testing.assert_array_equal(v.rho_rate_m_s, 0.0)


def test_waypoint_argument_checks():
    with pytest.raises(ValueError):
        Waypoint((0, 0, 1), (1, 0, 1))  # neither duration nor speed
    with pytest.raises(ValueError):
        Waypoint((0, 0, 1), (1, 0, 1), duration_s=2.0, speed_m_s=1.0)
    with pytest.raises(ValueError):
        Waypoint((0, 0, 1), (1, 0, 1), duration_s=0.0)
    with pytest.raises(ValueError):
        Waypoint((0, 0, 1), (1, 0, 1), speed_m_s=-1.0)
    with pytest.raises(ValueError):
        Waypoint((0, 0, 1), (1, 0, 1), duration_s=1.0, profile="cubic")
    same = Waypoint((0, 0, 1), (0, 0, 1), speed_m_s=1.0)
    assert same.duration_s == 0.0
    np.testing.assert_array_equal(same.update(0.3).position_m, [0, 0, 1])


@pytest.mark.parametrize("name", list(_all_trajectories()))
def test_analytic_derivatives_match_finite_differences(name):
    traj = _all_trajectories()[name]
    end = traj.duration_s if math.isfinite(traj.duration_s) else 5.0
    h = 1e-4
    for t in np.linspace(0.013, end - 0.013, 37):
        m, p = _fields(traj.update(t - h)), _fields(traj.update(t + h))
        here = _fields(traj.update(t))
        for k in range(4):
            fd = (p[k] - m[k]) / (2 * h)
            scale = 1 + float(np.max(np.abs(here[k + 1])))
            np.testing.assert_allclose(fd, here[k + 1], atol=1e-5 * scale,
                                       err_msg=f"{name} derivative {k + 1} at t={t}")


def _max_jump(f, t, eps=1e-7):
    a, b = f(t - eps), f(t + eps)
    return max(float(np.max(np.abs(x - y))) for x, y in zip(a, b))


@pytest.mark.parametrize("name", list(_smooth_trajectories()))
def test_smooth_profiles_continuous_to_snap(name):
    traj = _smooth_trajectories()[name]
    T = traj.duration_s
    if isinstance(traj, Circle):
        knots = [0.0, traj.spin_up_s, T - traj.spin_up_s, T]
    else:
        knots = [0.0, T / 3, 2 * T / 3, T]  # trapezoid blend ends (smooth: nothing there)
    for t in knots:
        assert _max_jump(lambda s: _fields(traj.update(s)), t) < 1e-5, (name, t)


def test_circle_eq18_start_end_and_steady_state():
    c = Circle((0.5, -0.2), 1.0, 1.25, 1.7, revolutions=3, start_phase_rad=0.4, spin_up_s=4.0)
    assert c.duration_s == pytest.approx(2 * math.pi * 3 / 1.25 + 4.0)
    start = [0.5 + math.cos(0.4), -0.2 + math.sin(0.4), 1.7]
    np.testing.assert_allclose(c.start_position_m, start)
    for t in (0.0, c.duration_s):
        ref = c.update(t)
        np.testing.assert_allclose(ref.position_m, start, atol=1e-9)  # integer revolutions
        np.testing.assert_allclose(ref.velocity_m_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.acceleration_m_s2, 0.0, atol=1e-12)
    # Full omega between the ramps: eq. 18 with a phase lag of omega * spin_up / 2.
    w = 1.25
    for t in np.linspace(4.0, c.duration_s - 4.0, 11):
        ph = 0.4 + w * (t - 2.0)
        ref = c.update(t)
        er = np.array([math.cos(ph), math.sin(ph), 0])
        et = np.array([-math.sin(ph), math.cos(ph), 0])
        np.testing.assert_allclose(ref.position_m, [0.5, -0.2, 1.7] + er, atol=1e-9)
        np.testing.assert_allclose(ref.velocity_m_s, w * et, atol=1e-9)
        np.testing.assert_allclose(ref.acceleration_m_s2, -w**2 * er, atol=1e-9)
        np.testing.assert_allclose(ref.jerk_m_s3, -w**3 * et, atol=1e-9)
        np.testing.assert_allclose(ref.snap_m_s4, w**4 * er, atol=1e-9)
    # Clockwise and endless.
    cw = Circle((0, 0), 1.0, -0.5, 1.0, revolutions=math.inf, spin_up_s=2.0)
    assert cw.duration_s == math.inf
    assert cw.phase_rad(10.0)[1] == -0.5
    for t in (1.0, 10.0, 1000.0):
        ref = cw.update(t)
        assert np.cross(ref.position_m, ref.velocity_m_s)[2] < 0  # clockwise seen from above


def test_circle_spin_up_is_smooth_and_slow():
    c = Circle((0, 0), 1.0, 1.25, 1.5, revolutions=2, spin_up_s=4.0)
    dt = 0.005
    ts = np.arange(-0.1, c.duration_s + 0.1, dt)
    refs = [c.update(t) for t in ts]
    acc = np.array([r.acceleration_m_s2 for r in refs])
    jerk = np.array([r.jerk_m_s3 for r in refs])
    snap = np.array([r.snap_m_s4 for r in refs])
    # Continuous (Lipschitz): a step between neighbouring samples is bounded by the next
    # derivative, across the spin-up/down knots too; no jump anywhere.
    assert np.max(np.linalg.norm(np.diff(acc, axis=0), axis=1)) <= 1.01 * dt * np.max(
        np.linalg.norm(jerk, axis=1))
    assert np.max(np.linalg.norm(np.diff(jerk, axis=0), axis=1)) <= 1.01 * dt * np.max(
        np.linalg.norm(snap, axis=1))
    # omega rises monotonically from 0 to full, with zero slope at both ends of the ramp.
    omegas = np.array([c.phase_rad(t)[1] for t in np.linspace(0, 4.0, 101)])
    assert omegas[0] == 0.0 and omegas[-1] == pytest.approx(1.25)
    assert np.all(np.diff(omegas) >= 0)
    assert c.phase_rad(1e-6)[2] < 1e-9 and abs(c.phase_rad(4.0 - 1e-6)[2]) < 1e-9
    with pytest.raises(ValueError):
        Circle((0, 0), 1.0, 1.25, 1.5, revolutions=0.1, spin_up_s=4.0)
    with pytest.raises(ValueError):
        Circle((0, 0), 1.0, 1.25, 1.5, spin_up_s=0.0)
    with pytest.raises(ValueError):
        Circle((0, 0, 1), 1.0, 1.25, 1.5)


@pytest.mark.parametrize("n,alpha_deg", [(1, 0.0), (2, 30.0)])
def test_takeoff_starts_on_floor_ends_at_height(n, alpha_deg):
    form = Formation(1.0, math.radians(alpha_deg), 0.2, n)
    to = TakeOff((0.3, -0.4), 1.5, 8.0, form.suspension_height_m)
    expected_z0 = -1.0 if n == 1 else -math.cos(math.radians(30))
    assert to.update(0.0).position_m[2] == pytest.approx(expected_z0)
    for v in vehicle_references(form, to, 0.0):
        assert v.position_m[2] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(v.velocity_m_s, 0.0, atol=1e-12)
    end = to.update(to.duration_s)
    np.testing.assert_allclose(end.position_m, [0.3, -0.4, 1.5])
    np.testing.assert_allclose(end.velocity_m_s, 0.0, atol=1e-12)
    ts = np.linspace(0, to.duration_s, 801)
    z = np.array([to.update(t).position_m[2] for t in ts])
    assert np.all(np.diff(z) >= -1e-12)
    on = np.array([to.load_on_floor(t) for t in ts])
    assert on[0] and not on[-1]
    # On the floor exactly until lift-off, then never again.
    # (the quintic leaves the floor like t^3: within ON_FLOOR_TOLERANCE_M for a few samples)
    assert np.all(on[ts <= to.lift_off_t_s]) and not np.any(on[ts > to.lift_off_t_s + 0.05])
    assert to.update(to.lift_off_t_s - 0.25).position_m[2] == pytest.approx(0.0)  # the pause
    # Vertical motion: the cables stay vertical (or at alpha), rho constant.
    for t in ts[::50]:
        for v, off in zip(vehicle_references(form, to, t), form.hover_offsets_m()):
            np.testing.assert_allclose(-v.rho_m, off, atol=1e-12)


def test_land_sets_load_down_then_vehicles():
    form = Formation((1.0, 1.0), math.radians(30), 0.0)
    land = Land((0.0, 0.0), 1.5, 8.0, form.suspension_height_m, pause_s=1.0)
    assert land.update(0.0).position_m[2] == pytest.approx(1.5)
    assert not land.load_on_floor(0.0)
    td = land.touchdown_t_s
    assert land.update(td).position_m[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(land.update(td).velocity_m_s, 0.0, atol=1e-12)  # at rest
    assert land.load_on_floor(td) and land.load_on_floor(td + 0.5) and land.load_on_floor(8.0)
    assert not land.load_on_floor(td - 0.05)
    for v in vehicle_references(form, land, land.duration_s):
        assert v.position_m[2] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        Land((0, 0), 1.5, 0.5, 1.0, pause_s=0.5)


# ---------------------------------------------------------------------------------------------
# Vehicle references


def test_hold_vehicles_above_or_symmetric_about_load():
    hold = Hold((0.5, -0.5, 1.2))
    [v] = vehicle_references(Formation(1.0), hold, 0.0)
    np.testing.assert_allclose(v.position_m, [0.5, -0.5, 2.2])
    np.testing.assert_allclose(v.rho_m, [0, 0, -1.0])
    alpha, axis = math.radians(30), math.radians(40)
    v0, v1 = vehicle_references(Formation((1.0, 1.0), alpha, axis), hold, 0.0)
    np.testing.assert_allclose(0.5 * (v0.position_m + v1.position_m),
                               [0.5, -0.5, 1.2 + math.cos(alpha)])
    d = v0.position_m - v1.position_m
    axis_dir = np.array([math.cos(axis), math.sin(axis), 0])
    np.testing.assert_allclose(d, 2 * math.sin(alpha) * axis_dir,
                               atol=1e-12)
    form4 = Formation(0.9, math.radians(25), 0.0, 4)
    vs = vehicle_references(form4, hold, 0.0)
    pos = np.array([v.position_m for v in vs])
    np.testing.assert_allclose(pos.mean(axis=0),
                               [0.5, -0.5, 1.2 + 0.9 * math.cos(math.radians(25))])
    radii = np.linalg.norm(pos[:, :2] - [0.5, -0.5], axis=1)
    np.testing.assert_allclose(radii, 0.9 * math.sin(math.radians(25)))
    assert form4.min_separation_m == pytest.approx(
        np.min([np.linalg.norm(pos[i] - pos[j]) for i in range(4) for j in range(i)]))


@pytest.mark.parametrize("omega,angle_deg,radius_m", [(1.25, 9.0, 0.84), (0.75, 3.3, 0.94)])
def test_steady_circle_single_vehicle_facts(omega, angle_deg, radius_m):
    c = Circle((0, 0), 1.0, omega, 1.5, revolutions=3, spin_up_s=4.0)
    beta = math.atan(1.0 * omega**2 / G)
    for t in np.linspace(4.0, c.duration_s - 4.0, 7):
        [v] = vehicle_references(Formation(1.0), c, t)
        assert _cable_angle_deg(v) == pytest.approx(angle_deg, abs=0.1)  # FACTS.md
        assert math.hypot(*v.position_m[:2]) == pytest.approx(radius_m, abs=0.01)
        assert math.radians(_cable_angle_deg(v)) == pytest.approx(beta, abs=1e-9)
        rq = 1.0 - math.sin(beta)
        assert math.hypot(*v.position_m[:2]) == pytest.approx(rq, abs=1e-9)
        assert v.position_m[2] == pytest.approx(1.5 + math.cos(beta), abs=1e-9)
        # The vehicle is on the inside of the load's circle, same azimuth (eq. 19).
        load = c.update(t)
        assert np.dot(v.position_m[:2], load.position_m[:2]) > 0
        # Corrected eq. 19 derivatives: v = omega rq e_t, a = -omega^2 rq e_r.
        assert np.linalg.norm(v.velocity_m_s) == pytest.approx(omega * rq, abs=1e-9)
        np.testing.assert_allclose(v.acceleration_m_s2,
                                   -omega**2 * np.array([*v.position_m[:2], 0.0]), atol=1e-9)
    assert min_vehicle_radius_m(1.0, omega, 1.0) == pytest.approx(1.0 - math.sin(beta))


def test_two_vehicles_circle_radial_eq21_23_and_equal_tension():
    omega, alpha = 0.75, math.radians(30)
    beta = math.atan(omega**2 / G)
    form = Formation((1.0, 1.0), alpha, 0.0)
    c = Circle((0, 0), 1.0, omega, 1.5, revolutions=3, start_phase_rad=0.0, spin_up_s=4.0)
    for t in np.linspace(4.0, c.duration_s - 4.0, 9):
        load = c.update(t)
        ph = c.phase_rad(t)[0]
        er = np.array([math.cos(ph), math.sin(ph), 0.0])
        et = np.array([-math.sin(ph), math.cos(ph), 0.0])
        v1, v2 = vehicle_references(form, c, t, axis_mode="radial")
        assert math.radians(_cable_angle_deg(v1)) == pytest.approx(alpha - beta, abs=1e-9)
        assert math.radians(_cable_angle_deg(v2)) == pytest.approx(alpha + beta, abs=1e-9)
        r_plus, r_minus = 1 + math.sin(alpha - beta), 1 - math.sin(alpha + beta)
        np.testing.assert_allclose(v1.position_m, r_plus * er + (1.5 + math.cos(alpha - beta)) * E3,
                                   atol=1e-9)
        np.testing.assert_allclose(v2.position_m,
                                   r_minus * er + (1.5 + math.cos(alpha + beta)) * E3,
                                   atol=1e-9)
        # Corrected eq. 21/22 derivatives and eq. 23.
        np.testing.assert_allclose(v1.velocity_m_s, omega * r_plus * et, atol=1e-9)
        np.testing.assert_allclose(v2.acceleration_m_s2, -omega**2 * r_minus * er, atol=1e-9)
        np.testing.assert_allclose(v1.rho_m,
                                   -math.sin(alpha - beta) * er - math.cos(alpha - beta) * E3,
                                   atol=1e-9)
        np.testing.assert_allclose(v2.rho_m,
                                   math.sin(alpha + beta) * er - math.cos(alpha + beta) * E3,
                                   atol=1e-9)
        np.testing.assert_allclose(v1.rho_rate_m_s, omega * np.cross(E3, v1.rho_m), atol=1e-9)
        # Static equal-tension check.
        tens, resid = _tensions(load, (v1, v2))
        assert np.max(np.abs(resid)) < 1e-12
        assert abs(tens[0] - tens[1]) < 1e-9
        assert tens[0] == pytest.approx(M_LOAD_KG * math.hypot(omega**2, G) / (2 * math.cos(alpha)))
        horiz = tens[0] * (-v1.rho_m[:2]) + tens[1] * (-v2.rho_m[:2])
        np.testing.assert_allclose(horiz, M_LOAD_KG * load.acceleration_m_s2[:2], atol=1e-12)
    chk = check_circle(form, 1.0, omega)
    assert chk.feasible
    assert chk.min_vehicle_radius_m == pytest.approx(1 - math.sin(alpha + beta))
    assert (math.degrees(chk.cable_angle_min_rad), math.degrees(chk.cable_angle_max_rad)) == (
        pytest.approx(30 - 3.28, abs=0.01), pytest.approx(30 + 3.28, abs=0.01))


def test_equal_tensions_for_any_load_acceleration():
    rng = np.random.default_rng(7)
    for trial in range(200):
        n = int(rng.integers(1, 9))
        alpha = 0.0 if n == 1 else float(rng.uniform(0.1, 1.2))
        lengths = tuple(rng.uniform(0.5, 1.5, n))  # unequal cables still share equally
        form = Formation(lengths, alpha, float(rng.uniform(-3, 3)))
        acc = rng.normal(0, 3, 3)
        load = LoadReference(rng.normal(0, 1, 3), rng.normal(0, 1, 3), acc, 0.0,
                             rng.normal(0, 1, 3), rng.normal(0, 1, 3))
        vs = vehicles_from_load(form, load)
        tens, resid = _tensions(load, vs)
        assert np.max(np.abs(resid)) < 1e-12
        assert np.ptp(tens) < 1e-9 * max(1.0, tens.max()), (trial, tens)
        for v, length in zip(vs, lengths):
            assert np.linalg.norm(v.rho_m) == pytest.approx(length)


def _vehicle_cases():
    smooth = _smooth_trajectories()
    forms = {
        "one": Formation(1.0),
        "pair": Formation((1.0, 1.1), math.radians(30), 0.5),
        "three": Formation(1.0, math.radians(35), 0.0, 3),
    }
    cases = []
    for tname, traj in smooth.items():
        for fname, form in forms.items():
            radial_ok = isinstance(traj, Circle) and fname != "one"
            modes = ["fixed", "radial"] if radial_ok else ["fixed"]
            for mode in modes:
                cases.append(pytest.param(traj, form, mode, id=f"{tname}-{fname}-{mode}"))
    return cases


@pytest.mark.parametrize("traj,form,mode", _vehicle_cases())
def test_vehicle_feedforward_is_derivative_of_vehicle_positions(traj, form, mode):
    # h small: at the knots a higher derivative jumps and the difference quotient errs by O(h)
    # (1.6e-4 m/s^2 with h = 1e-3); elsewhere the agreement is ~1e-7.
    end = traj.duration_s
    h = 1e-4
    worst = 0.0
    for t in np.linspace(0.0, end, 61):
        m, z, p = (vehicle_references(form, traj, s, mode) for s in (t - h, t, t + h))
        for vm, v0, vp in zip(m, z, p):
            vel = (vp.position_m - vm.position_m) / (2 * h)
            acc = (vp.position_m - 2 * v0.position_m + vm.position_m) / h**2
            np.testing.assert_allclose(vel, v0.velocity_m_s, atol=1e-5)
            np.testing.assert_allclose(acc, v0.acceleration_m_s2, atol=1e-4)
            np.testing.assert_allclose(v0.rho_rate_m_s,
                                       (vp.rho_m - vm.rho_m) / (2 * h), atol=1e-5)
            worst = max(worst, float(np.max(np.abs(acc - v0.acceleration_m_s2))))
    assert worst < 5e-5


@pytest.mark.parametrize("traj,form,mode", _vehicle_cases())
def test_vehicle_references_continuous_for_smooth_profiles(traj, form, mode):
    T = traj.duration_s
    knots = [0.0, T / 3, 2 * T / 3, T]
    if isinstance(traj, Circle):
        knots = [0.0, traj.spin_up_s, T - traj.spin_up_s, T]

    def vals(s):
        out = []
        for v in vehicle_references(form, traj, s, mode):
            out += [v.position_m, v.velocity_m_s, v.acceleration_m_s2]
        return out

    for t in knots:
        assert _max_jump(vals, t) < 1e-5, t


def test_minjerk_vehicle_velocity_steps_at_start_as_documented():
    wp = Waypoint((1, 1, 1.5), (-1, -1, 1.5), duration_s=5.0, profile="minjerk")
    form = Formation(1.0)
    eps = 1e-9
    [before] = vehicle_references(form, wp, -eps)
    [after] = vehicle_references(form, wp, eps)
    jerk0 = 60.0 * (wp.goal_m - wp.start_m) / 5.0**3  # quintic jerk at t = 0+
    np.testing.assert_allclose(after.velocity_m_s - before.velocity_m_s, 1.0 * jerk0 / G,
                               atol=1e-6)
    assert np.linalg.norm(after.velocity_m_s) == pytest.approx(0.138, abs=0.001)


def test_radial_axis_switches_seamlessly_from_hold():
    alpha = math.radians(30)
    for n in (2, 3):
        for phase0 in (0.0, 1.0):
            for axis in (phase0, phase0 + 2 * math.pi / n, phase0 - 2 * math.pi):
                form = Formation(1.0, alpha, axis, n)
                c = Circle((0, 0), 1.0, 0.75, 1.5, revolutions=2, start_phase_rad=phase0,
                           spin_up_s=4.0)
                hold = Hold(c.start_position_m)
                for vh, vc in zip(vehicle_references(form, hold, 0.0),
                                  vehicle_references(form, c, 0.0, axis_mode="radial")):
                    np.testing.assert_allclose(vh.position_m, vc.position_m, atol=1e-12)
    with pytest.raises(TypeError):
        vehicle_references(Formation(1.0, alpha, 0.0, 2), Hold((0, 0, 1)), 0.0, axis_mode="radial")
    with pytest.raises(ValueError):
        vehicle_references(Formation(1.0), Hold((0, 0, 1)), 0.0, axis_mode="tangent")


class _NoJerk:
    """A third-party trajectory that knows only position, velocity and acceleration."""

    def __init__(self, inner):
        self.inner = inner
        self.duration_s = inner.duration_s

    def update(self, t_s):
        r = self.inner.update(t_s)
        return LoadReference(r.position_m, r.velocity_m_s, r.acceleration_m_s2, r.yaw_rad)


def test_finite_difference_fallback_matches_analytic():
    c = Circle((0, 0), 1.0, 1.25, 1.5, revolutions=2, spin_up_s=3.0)
    form = Formation(1.0, math.radians(30), 0.0, 2)
    assert FD_STEP_S == 1e-3
    for t in (1.0, 2.2, 6.0):
        for a, b in zip(vehicle_references(form, c, t), vehicle_references(form, _NoJerk(c), t)):
            np.testing.assert_allclose(a.position_m, b.position_m, atol=1e-12)
            np.testing.assert_allclose(a.velocity_m_s, b.velocity_m_s, atol=1e-6)
            np.testing.assert_allclose(a.acceleration_m_s2, b.acceleration_m_s2, atol=1e-5)
    with pytest.raises(ValueError):
        vehicles_from_load(form, _NoJerk(c).update(1.0))


def test_degenerate_geometry_raises():
    falling = LoadReference(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, -G]), 0.0,
                            np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):
        vehicles_from_load(Formation(1.0), falling)
    sideways = LoadReference(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, -G + 1e-3]) +
                             np.array([5 * G, 0, 0]), 0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):  # cable horizontal along the formation axis
        vehicles_from_load(Formation(1.0, 0.5, 0.0, 2), sideways)
    for bad in (dict(cable_lengths_m=1.0, half_angle_rad=0.3),  # one vehicle with alpha
                dict(cable_lengths_m=(1.0, 1.0)),               # pair without alpha
                dict(cable_lengths_m=(1.0, 1.0), half_angle_rad=0.3, n_vehicles=3),
                dict(cable_lengths_m=-1.0),
                dict(cable_lengths_m=1.0, half_angle_rad=0.3, n_vehicles=9)):
        with pytest.raises(ValueError):
            Formation(**bad)


# ---------------------------------------------------------------------------------------------
# Circle feasibility


def test_circle_feasibility_helper():
    assert circle_tilt_rad(1.0, 1.25) == pytest.approx(math.radians(9.05), abs=1e-3)
    # Paper circles are fine.
    assert check_circle(Formation(1.0), 1.0, 1.25).feasible
    assert check_circle(Formation(1.0, math.radians(30), 0.0, 2), 1.0, 0.75).feasible
    # Above the pendulum frequency the vehicle orbit radius goes negative.
    assert min_vehicle_radius_m(0.2, 2.9, 1.0) > 0
    assert min_vehicle_radius_m(0.2, 3.4, 1.0) < 0
    bad = check_circle(Formation(1.0), 0.5, 3.5)
    assert not bad.feasible and any("orbit radius" in p for p in bad.problems)
    # A wide pair on a small circle: the inner vehicle crosses the centre.
    bad2 = check_circle(Formation(1.0, math.radians(45), 0.0, 2), 0.5, 0.75)
    assert not bad2.feasible and bad2.min_vehicle_radius_m < 0
    # Too fast for the tilt limit.
    bad3 = check_circle(Formation(1.0), 3.0, 2.5, max_vehicle_tilt_rad=math.radians(30))
    assert not bad3.feasible and any("tilt" in p for p in bad3.problems)
    bad4 = check_circle(Formation(1.0, math.radians(60), 0.0, 2), 3.0, 1.0)
    assert any("cable angle" in p for p in bad4.problems)
    assert not check_circle(Formation(1.0), 0.0, 1.0).feasible
    # The check agrees with the references it guards.
    form = Formation(1.0, math.radians(30), 0.0, 2)
    c = Circle((0, 0), 1.0, 0.75, 1.5, revolutions=2, spin_up_s=4.0)
    radii = [math.hypot(*v.position_m[:2])
             for v in vehicle_references(form, c, 8.0, axis_mode="radial")]
    chk = check_circle(form, 1.0, 0.75)
    assert min(radii) == pytest.approx(chk.min_vehicle_radius_m)
    assert max(radii) == pytest.approx(chk.max_vehicle_radius_m)


def test_update_is_cheap():
    c = Circle((0, 0), 1.0, 0.75, 1.5, revolutions=2, spin_up_s=4.0)
    form = Formation(1.0, math.radians(30), 0.0, 2)
    t0 = time.perf_counter()
    for k in range(500):
        vehicle_references(form, c, 0.02 * k, axis_mode="radial")
    per_call = (time.perf_counter() - t0) / 500
    assert per_call < 2e-3  # 50 Hz budget is 20 ms; typically ~0.05 ms
