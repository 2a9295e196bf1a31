"""The PX4 bridge's pure parts: the iris rotors' wrench, the simulated sensors, the model's
rotor-driven mode (compiled and plain Python alike). No PX4 needed."""

from __future__ import annotations

import math

import pytest

from sitl_plant.model import Plant, PlantParams, VehicleParams
from sitl_plant.px4_airframe import NONE_IRIS, px4_params
from sitl_plant.px4_sensors import HilSensorModel, SensorNoise, pressure_hpa

QUIET = SensorNoise(0.0, 0.0, 0.0, 0.0)


def test_equal_outputs_lift_without_moment_and_hover_output():
    thrust, m = NONE_IRIS.wrench([0.5] * 4)
    assert thrust == pytest.approx(4 * 6.5 * 0.25)
    assert m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    u = NONE_IRIS.hover_output(9.81)
    assert 4 * 6.5 * u * u == pytest.approx(1.5 * 9.81)
    assert u == pytest.approx(0.752, abs=0.001)


def test_rotor_moments_have_the_physical_signs():
    # right rotors (motors 1 and 4, y > 0 FRD) harder: the right side rises -> roll left is
    # negative about FLU x (x forward, y left)
    _t, (mx, my, mz) = NONE_IRIS.wrench([0.6, 0.5, 0.5, 0.6])
    assert mx < 0.0 and abs(my) < 1e-9
    # front rotors (1 and 3) harder: nose up, which is negative about FLU y
    _t, (mx, my, mz) = NONE_IRIS.wrench([0.6, 0.5, 0.6, 0.5])
    assert my < 0.0 and abs(mx) < 1e-9
    # the counter-clockwise pair (1, 2) harder: the body turns clockwise seen from above
    _t, (mx, my, mz) = NONE_IRIS.wrench([0.6, 0.6, 0.5, 0.5])
    assert mz < 0.0
    f = 6.5 * (0.36 - 0.25)
    assert mz == pytest.approx(-2 * 0.05 * f)
    # out-of-range and NaN outputs are clamped
    assert NONE_IRIS.wrench([2.0, -1.0, math.nan, 1.0])[0] == pytest.approx(2 * 6.5)


def test_airframe_sized_for_the_mission_vehicle_and_params_per_choice():
    """The paper's 0.5 kg vehicle hovering at 0.5: rotors of CT m g / (4 u_h^2), the same
    angular acceleration per motor output as the iris (inertia scaled with CT, so PX4's
    tuned gains give the iris's attitude response), and PX4 told CT and the hover output."""
    paper = NONE_IRIS.for_vehicle(0.5, 0.5, 9.81)
    assert paper.mass_kg == 0.5 and paper.hover_output(9.81) == pytest.approx(0.5)
    assert paper.rotors[0].ct_n == pytest.approx(0.5 * 9.81 / (4 * 0.25))
    assert NONE_IRIS.for_vehicle(1.5, NONE_IRIS.hover_output(9.81), 9.81).rotors[0].ct_n == \
        pytest.approx(6.5)
    u = [0.55, 0.45, 0.5, 0.5]  # a roll command: the angular acceleration is the iris's
    for a, b in ((paper, NONE_IRIS),):
        ma, mb = a.wrench(u)[1], b.wrench(u)[1]
        for k in range(3):
            assert ma[k] / a.inertia_kg_m2[k] == pytest.approx(mb[k] / b.inertia_kg_m2[k])
    assert paper.px4_params(9.81) == {"CA_ROTOR0_CT": 4.905, "CA_ROTOR1_CT": 4.905,
                                      "CA_ROTOR2_CT": 4.905, "CA_ROTOR3_CT": 4.905,
                                      "MPC_THR_HOVER": 0.5}
    with pytest.raises(ValueError, match="hover_thrust 0.95"):
        NONE_IRIS.for_vehicle(0.5, 0.95, 9.81)
    p = px4_params(gps=False, mag=False, extra={"COM_OF_LOSS_T": 2.0, "MC_ROLL_P": 7.0})
    assert p["EKF2_EV_CTRL"] == 15 and p["EKF2_HGT_REF"] == 3 and p["SYS_HAS_GPS"] == 0
    assert p["SYS_HAS_MAG"] == 0 and p["EKF2_MAG_TYPE"] == 5 and p["COM_OF_LOSS_T"] == 2.0
    assert p["MC_ROLL_P"] == 7.0 and p["MC_PITCH_P"] == 8.0 and p["MC_ROLLRATE_P"] == 0.3
    g = px4_params(gps=True, mag=True)
    assert "EKF2_GPS_CTRL" not in g and g["SYS_HAS_MAG"] == 1


def test_sensors_at_rest_facing_east():
    s = HilSensorModel(QUIET).sample((1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), 0.0)
    assert (s["xacc"], s["yacc"], s["zacc"]) == pytest.approx((0.0, 0.0, -9.81))
    assert (s["xgyro"], s["ygyro"], s["zgyro"]) == pytest.approx((0.1, -0.2, -0.3))
    # body x east, y (FRD right) south, z down: the NED field (0.215 N, 0.008 E, 0.427 D)
    assert (s["xmag"], s["ymag"], s["zmag"]) == pytest.approx((0.008, -0.215, 0.427))
    assert s["abs_pressure"] == pytest.approx(pressure_hpa(488.0))
    assert s["fields_updated"] == 0x1FFF


def test_sensors_rolled_and_climbing():
    a = math.radians(30.0)
    q = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)  # roll 30 deg: right side down
    s = HilSensorModel(QUIET).sample(q, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 10.0)
    f = 9.81 + 1.0
    # specific force up in the world, seen in the rolled body (FRD): partly against body
    # right, which points down
    assert (s["xacc"], s["yacc"], s["zacc"]) == pytest.approx(
        (0.0, -f * math.sin(a), -f * math.cos(a)))
    assert pressure_hpa(498.0) - pressure_hpa(488.0) == pytest.approx(-1.13, abs=0.02)
    assert s["abs_pressure"] == pytest.approx(pressure_hpa(498.0))


def test_mag_is_noisy_and_seeded():
    a = HilSensorModel(seed=3)
    b = HilSensorModel(seed=3)
    xs = [a.sample((1, 0, 0, 0), (0, 0, 0), (0, 0, 0), 0.0)["xmag"] for _ in range(200)]
    assert xs == [b.sample((1, 0, 0, 0), (0, 0, 0), (0, 0, 0), 0.0)["xmag"] for _ in range(200)]
    sd = (sum((x - 0.008) ** 2 for x in xs) / len(xs)) ** 0.5
    assert 0.0015 < sd < 0.0025


def _iris_plant(compiled: bool) -> Plant:
    vp = VehicleParams(mass_kg=1.5, inertia_kg_m2=NONE_IRIS.inertia_kg_m2,
                       motor_time_constant_s=0.03, hover_thrust=NONE_IRIS.hover_output())
    return Plant.hovering(PlantParams(vehicles=(vp,), cable_lengths_m=(1.0,)),
                          compiled=compiled)


@pytest.mark.parametrize("compiled", [False, True])
def test_wrench_drives_the_body(compiled):
    """Set by the rotors, the moment spins the body at M / I (after the motor lag) and the
    thrust carries it: compiled kernel and plain Python alike."""
    plant = _iris_plant(compiled)
    hover = plant.state().vehicles[0].thrust_n
    plant.set_wrench(0, hover, (0.01, 0.0, 0.0))
    plant.step_n(300)
    v = plant.state().vehicles[0]
    lag = 1.0 - 0.03 / 0.3 * (1.0 - math.exp(-0.3 / 0.03))
    assert v.omega_rad_s[0] == pytest.approx(0.01 / NONE_IRIS.inertia_kg_m2[0] * 0.3 * lag,
                                             rel=0.02)
    assert abs(v.position_m[2] - 2.0) < 0.01  # hovering 1 m above the load at 1 m


def test_wrench_compiled_and_python_agree_bit_for_bit():
    a, b = _iris_plant(False), _iris_plant(True)
    for k in range(5):
        for p in (a, b):
            t = p.state().vehicles[0].thrust_n
            p.set_wrench(0, t * (1.0 + 0.01 * k), (0.002 * k, -0.001, 0.0005))
            p.step_n(37)
    assert a.state() == b.state()
    with pytest.raises(ValueError):
        a.set_wrench(0, math.nan, (0.0, 0.0, 0.0))
