"""Physics checks of the plant model (issue: foundation and the physical world)."""

import math
from dataclasses import replace

import pytest

from sitl_plant.model import (GRAVITY_M_S2, AttitudeTarget, Plant, PlantParams, WindParams)

G = GRAVITY_M_S2


def no_drag(params: PlantParams) -> PlantParams:
    load = replace(params.load, drag_quadratic_n_s2_m2=0.0, drag_linear_n_s_m=0.0)
    vehicles = tuple(replace(v, drag_quadratic_n_s2_m2=0.0) for v in params.vehicles)
    return replace(params, load=load, vehicles=vehicles)


def q_roll(roll_rad):
    return (math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0)


def roll_of(q):
    w, x, y, z = q
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))


def swing_deg(plant, anchor, rest):
    """Angle of the load from its rest position seen from `anchor` (a fixed suspension point)."""
    lp = plant.state().load_position_m
    horiz = math.hypot(lp[0] - rest[0], lp[1] - rest[1])
    return math.degrees(math.atan2(horiz, anchor[2] - lp[2]))


def test_energy_drift_under_one_percent_over_20s():
    params = no_drag(PlantParams.paper(1))
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0), swing_deg=15.0)
    plant.pin_vehicle(0)
    e0 = plant.energy_j()
    swing_energy = params.load.mass_kg * G * 1.0 * (1 - math.cos(math.radians(15)))
    worst = 0.0
    for _ in range(20):
        plant.advance(1.0)
        worst = max(worst, abs(plant.energy_j() - e0))
    # relative to the swing's own energy (the stricter measure: total includes m g z)
    assert worst / swing_energy < 0.01
    assert plant.state().cable_taut[0]


@pytest.mark.parametrize("length_m", [1.0, 0.5])
def test_small_angle_period(length_m):
    params = no_drag(PlantParams.paper(1, cable_lengths_m=(length_m,)))
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0), swing_deg=2.0)
    plant.pin_vehicle(0)
    vx = plant.state().vehicles[0].position_m[0]
    crossings, prev = [], plant.state().load_position_m[0] - vx
    for _ in range(int(12.0 / params.dt_s)):
        plant.step()
        x = plant.state().load_position_m[0] - vx
        if prev < 0.0 <= x:
            # linear interpolation of the crossing time
            crossings.append(plant.t_s - params.dt_s * x / (x - prev))
        prev = x
    period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    expected = 2 * math.pi * math.sqrt(length_m / G)
    assert abs(period - expected) / expected < 0.01


def test_static_tension_one_cable():
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    plant.pin_vehicle(0)
    plant.advance(2.0)
    tension = plant.state().cable_tension_n[0]
    assert tension == pytest.approx(params.load.mass_kg * G, rel=0.01)


@pytest.mark.parametrize("alpha_deg", [20.0, 30.0, 45.0])
def test_static_tension_two_cables_symmetric(alpha_deg):
    params = PlantParams.paper(2)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0),
                           half_angle_rad=math.radians(alpha_deg))
    plant.pin_vehicle(0)
    plant.pin_vehicle(1)
    plant.advance(3.0)
    expected = params.load.mass_kg * G / (2 * math.cos(math.radians(alpha_deg)))
    for tension in plant.state().cable_tension_n:
        assert tension == pytest.approx(expected, rel=0.01)


def test_slack_cable_pulls_nothing_until_taut():
    params = no_drag(PlantParams.paper(1))
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    plant.pin_vehicle(0)
    # lift the load 0.5 m toward the vehicle and let it fall
    plant._load_p[2] += 0.5
    top = plant.state().vehicles[0].position_m
    taut_seen = False
    for _ in range(600):
        plant.step()
        s = plant.state()
        d = math.dist(top, s.load_position_m)
        if d <= 1.0:
            assert s.cable_tension_n[0] == 0.0
            assert not s.cable_taut[0]
        else:
            taut_seen = True
            assert s.cable_tension_n[0] >= 0.0
    assert taut_seen
    # free fall while slack: 0.5 m in sqrt(2*0.5/g) = 0.319 s
    plant2 = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    plant2.pin_vehicle(0)
    plant2._load_p[2] += 0.5
    t_taut = None
    while t_taut is None:
        plant2.step()
        if plant2.state().cable_taut[0]:
            t_taut = plant2.t_s
    assert t_taut == pytest.approx(math.sqrt(2 * 0.5 / G), abs=0.005)


def test_hover_thrust_holds_position():
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    start = plant.state().vehicles[0].position_m
    thrust = params.vehicles[0].hover_thrust * (1 + params.load.mass_kg / params.vehicles[0].mass_kg)
    plant.set_target(0, AttitudeTarget((1, 0, 0, 0), thrust))
    worst = 0.0
    for _ in range(100):
        plant.advance(0.1)
        worst = max(worst, math.dist(start, plant.state().vehicles[0].position_m))
    assert worst < 0.02


def test_roll_step_like_px4_attitude_loop():
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    thrust = plant._veh[0].target_thrust
    step = math.radians(10.0)
    plant.set_target(0, AttitudeTarget(q_roll(step), thrust))
    rolls = []
    for _ in range(1500):
        plant.step()
        rolls.append(roll_of(plant.state().vehicles[0].q_wxyz))
    t10 = next(i for i, r in enumerate(rolls) if r >= 0.1 * step) * params.dt_s
    t90 = next(i for i, r in enumerate(rolls) if r >= 0.9 * step) * params.dt_s
    overshoot = (max(rolls) - step) / step
    assert 0.1 <= t90 - t10 <= 0.3
    assert overshoot < 0.15
    assert rolls[-1] == pytest.approx(step, abs=math.radians(0.3))


@pytest.mark.parametrize("bad", [
    AttitudeTarget((float("nan"), 0, 0, 0), 0.5),
    AttitudeTarget((1, 0, 0, 0), float("nan")),
    AttitudeTarget((1, 0, 0, 0), float("inf")),
    AttitudeTarget((float("inf"), 0, 0, 0), 0.5),
    AttitudeTarget((0, 0, 0, 0), 0.5),
    AttitudeTarget((3, 0, 0, 0), 0.5),
])
def test_non_finite_targets_rejected(bad):
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    good = plant._veh[0].target_thrust
    assert plant.set_target(0, bad) is False
    assert plant.rejected_targets == 1
    plant.advance(1.0)
    s = plant.state()
    values = [*s.vehicles[0].position_m, *s.vehicles[0].q_wxyz, s.vehicles[0].thrust_n,
              *s.load_position_m]
    assert all(math.isfinite(v) for v in values)
    assert plant._veh[0].target_thrust == good  # previous target kept


@pytest.mark.parametrize("thrust, clamped", [(1.5, 1.0), (-0.2, 0.0)])
def test_out_of_range_thrust_clamped(thrust, clamped):
    plant = Plant.hovering(PlantParams.paper(1), load_position_m=(0, 0, 1.0))
    assert plant.set_target(0, AttitudeTarget((1, 0, 0, 0), thrust))
    assert plant.clamped_targets == 1
    plant.step()
    assert plant._veh[0].target_thrust == clamped
    assert plant._veh[0].thrust_n <= plant.params.vehicles[0].max_thrust_n


def _hover_with_position_hold(params, swing_deg_start, seconds):
    """Vehicles hovering under the project's eq. 13 position hold (swing control off), fed
    the true state at 50 Hz: the paper's free-swing experiment. Yields (t, swing_deg)."""
    import numpy as np

    from offboard.core import frames
    from offboard.core.control import (LoadController, PositionPidGains, SwingPdGains, ThrustModel,
                                  VehicleEstimate, VehicleLimits, VehicleReference)

    n = len(params.vehicles)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0), swing_deg=swing_deg_start)
    rest = Plant.hovering(params, load_position_m=(0, 0, 1.0)).state()
    refs = [np.array(v.position_m) for v in rest.vehicles]
    rho_refs = [np.array(rest.load_position_m) - r for r in refs]
    from offboard.mission.schema import Gains

    g = Gains()  # the shipped mission defaults
    pid = PositionPidGains(kp=g.kp, ki=g.ki, kd=g.kd, integral_limit_m_s2=g.integral_limit_m_s2)
    share = params.load.mass_kg / n
    ctrls = [LoadController(pid, SwingPdGains(), VehicleLimits(),
                            ThrustModel(v.mass_kg, share, v.hover_thrust))
             for v in params.vehicles]
    for _ in range(int(seconds * 50)):
        s = plant.state()
        load = np.array(s.load_position_m)
        swing = 0.0
        for i, (ctrl, v) in enumerate(zip(ctrls, s.vehicles)):
            p, vel = np.array(v.position_m), np.array(v.velocity_m_s)
            rho = load - p
            cos = rho @ rho_refs[i] / (np.linalg.norm(rho) * np.linalg.norm(rho_refs[i]))
            swing = max(swing, math.degrees(math.acos(min(1.0, cos))))
            est = VehicleEstimate(p, vel, rho, np.array(s.load_velocity_m_s) - vel)
            sp = ctrl.update(0.02, est, VehicleReference(refs[i], rho_m=rho_refs[i]), False)
            q = frames.mavsdk_attitude_to_quat_enu_flu(*frames.to_mavsdk_attitude(sp)[:3])
            plant.set_target(i, AttitudeTarget(q, sp.thrust))
        yield s.t_s, swing
        plant.advance(0.02)


@pytest.mark.parametrize("n_vehicles, low_s, high_s", [(1, 8.0, 20.0), (2, 10.0, 20.0)])
def test_free_swing_under_hovering_vehicles_matches_paper(n_vehicles, low_s, high_s):
    """Load drag calibration: a 15 deg free swing under vehicles hovering on their position
    hold dies below 1 deg in 8-20 s (paper: more than 8 s for one, 10-15 s for two)."""
    params = PlantParams.paper(n_vehicles)
    last_above, first = 0.0, None
    for t, swing in _hover_with_position_hold(params, 15.0, 30.0):
        first = swing if first is None else first
        if swing > 1.0:
            last_above = t
    assert 12.0 < first < 16.0
    assert low_s <= last_above <= high_s


def test_air_drag_dissipates_what_the_drag_law_says():
    """Under a vehicle held in place the swing loses exactly the work of the load's drag
    (k |v|^3 + c v^2 integrated), within 2 %."""
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0), swing_deg=15.0)
    plant.pin_vehicle(0)
    k, c = params.load.drag_quadratic_n_s2_m2, params.load.drag_linear_n_s_m
    e0 = plant.energy_j()
    work = 0.0
    for _ in range(int(5.0 / params.dt_s)):
        plant.step()
        speed = math.hypot(*plant.state().load_velocity_m_s)
        work += (k * speed ** 3 + c * speed ** 2) * params.dt_s
    assert work > 0.0
    assert e0 - plant.energy_j() == pytest.approx(work, rel=0.02)


def test_rest_on_ground_without_penetration_and_lift_off_when_taut():
    params = PlantParams.paper(1)
    plant = Plant.on_ground(params, load_xy_m=(0.0, 0.0))
    plant.advance(1.0)
    s = plant.state()
    assert s.vehicles[0].on_ground and s.load_on_ground
    assert s.vehicles[0].position_m[2] == 0.0 and s.load_position_m[2] == 0.0
    # climb with a little more than the vehicle's weight (not enough to have lifted the load yet)
    vp = params.vehicles[0]
    thrust = vp.hover_thrust * 1.15
    plant.set_target(0, AttitudeTarget((1, 0, 0, 0), thrust))
    lifted_at_vehicle_z = None
    for _ in range(4000):
        plant.step()
        s = plant.state()
        assert s.load_position_m[2] >= 0.0 and s.vehicles[0].position_m[2] >= 0.0
        if s.vehicles[0].position_m[2] < 0.99:
            assert s.cable_tension_n[0] == 0.0
            assert s.load_position_m[2] == 0.0
        if lifted_at_vehicle_z is None and s.load_position_m[2] > 0.001:
            lifted_at_vehicle_z = s.vehicles[0].position_m[2]
    assert lifted_at_vehicle_z == pytest.approx(1.0, abs=0.02)
    assert plant.state().load_position_m[2] > 0.05


def test_landing_stops_on_floor():
    params = PlantParams.paper(1)
    plant = Plant.hovering(params, load_position_m=(0, 0, 0.3))
    plant.set_target(0, AttitudeTarget((1, 0, 0, 0), 0.0))  # motors off: falls
    for _ in range(3000):
        plant.step()
        s = plant.state()
        assert s.vehicles[0].position_m[2] >= 0.0 and s.load_position_m[2] >= 0.0
    s = plant.state()
    assert s.vehicles[0].on_ground and s.load_on_ground
    assert s.vehicles[0].velocity_m_s == (0.0, 0.0, 0.0)


def test_scheduled_impulse_swings_load_as_predicted():
    params = no_drag(PlantParams.paper(1))
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    plant.pin_vehicle(0)
    anchor = plant.state().vehicles[0].position_m
    rest = plant.state().load_position_m
    j = plant.impulse_for_swing(15.0)
    plant.schedule_impulse(0.5, "load", (j, 0.0, 0.0))
    plant.advance(0.49)
    assert swing_deg(plant, anchor, rest) < 0.01
    peak = 0.0
    for _ in range(300):
        plant.advance(0.01)
        peak = max(peak, swing_deg(plant, anchor, rest))
    assert peak == pytest.approx(15.0, abs=0.3)


def test_steady_wind_deflects_load_by_drag_angle():
    params = replace(PlantParams.paper(1), wind=WindParams(steady_m_s=(3.0, 0.0, 0.0)))
    plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
    plant.pin_vehicle(0)
    plant.advance(25.0)
    s = plant.state()
    lp, vp = s.load_position_m, s.vehicles[0].position_m
    angle = math.atan2(lp[0] - vp[0], vp[2] - lp[2])
    lpar = params.load
    drag = lpar.drag_quadratic_n_s2_m2 * 9.0 + lpar.drag_linear_n_s_m * 3.0
    assert math.degrees(angle) == pytest.approx(
        math.degrees(math.atan2(drag, lpar.mass_kg * G)), abs=0.5)


def test_gusts_deterministic_for_a_seed():
    def run(seed):
        params = replace(PlantParams.paper(1), seed=seed, wind=WindParams(gust_m_s=1.5))
        plant = Plant.hovering(params, load_position_m=(0, 0, 1.0))
        plant.advance(3.0)
        return plant.state()

    a, b, c = run(1), run(1), run(2)
    assert a == b
    assert a.load_position_m != c.load_position_m


def test_params_validation():
    with pytest.raises(ValueError):
        PlantParams.paper(1, cable_lengths_m=(1.0, 1.0))
    with pytest.raises(ValueError):
        PlantParams.paper(9)
    with pytest.raises(ValueError):
        PlantParams.paper(1, cable_lengths_m=(-1.0,))
    assert PlantParams.paper(1).vehicles[0].max_thrust_n == pytest.approx(0.5 * G / 0.5)
