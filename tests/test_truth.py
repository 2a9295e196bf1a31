"""`sim.truth`: the simulators fly the rig as it is, the ground station the mission as declared.

- the inner loop's attitude time constant: the plant's attitude P gain is 1 / tau
  (sitl_plant.autopilot.attitude_p_for) and the model's roll step response has that time
  constant (its area; close to the time to 63 % where it does not overshoot);
- the schema: every field optional, counts, ranges and an unflyable inner loop rejected with
  file:line:column;
- lockstep: a mission whose truth differs flies the truth (the thrust the plant needs to hover,
  the pendulum period of the true cable) while the controller's plan keeps the declared values;
- `sitl-plant --mission` flies the truth too (e2e: the true cable's length and period).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from offboard.analysis.flightlog import FlightLog, read_log
from offboard.mission.loader import MissionError, parse_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim.lockstep import LockstepSim
from sitl_plant.autopilot import AutopilotGains, attitude_p_for, inner_loop_damping
from sitl_plant.model import GRAVITY_M_S2, AttitudeTarget, Plant, PlantParams, VehicleParams
from sitl_plant.plant_setup import mission_setup

_BASE = """name: truth
vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:{port}
    mass_kg: 0.5
    hover_thrust: 0.5
load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0]
mocap:
  port: {mocap}
tasks:
  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: {hold}
    swing_control: off
  - kind: land
    duration_s: 5
    swing_control: on
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  mocap:
    noise_m: 0.0
    latency_s: 0.01
  disturbances:
    - {{at_s: {poke}, body: load, swing_deg: 8, direction_deg: 0}}
"""

_TRUTH = """  truth:
    vehicles:
      - {{hover_thrust: {hover}, attitude_time_constant_s: 0.18}}
    load:
      cable_lengths_m: [{length}]
      drag_n_s2_m2: 0.0
"""


def _text(hold=12.0, poke=4.0, truth: str = "", port=14540, mocap=51001) -> str:
    return _BASE.format(hold=hold, poke=poke, port=port, mocap=mocap) + truth


def _roll_step(plant: Plant, step_rad: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, roll) of vehicle 0 after a roll-setpoint step from level hover."""
    thrust = plant._veh[0].target_thrust  # the hover thrust Plant.hovering set
    plant.set_target(0, AttitudeTarget((math.cos(step_rad / 2), math.sin(step_rad / 2), 0.0,
                                        0.0), thrust))
    ts, rolls = [], []
    for _ in range(int(seconds / plant.params.dt_s)):
        s = plant.state().vehicles[0]
        w, x, y, z = s.q_wxyz
        ts.append(plant.t_s)
        rolls.append(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        plant.step()
    return np.asarray(ts), np.asarray(rolls)


def _time_constants(tau: float, motor_s: float = 0.02) -> tuple[float, float]:
    """(area time constant, time to 63 %) of the model's response to a 2 deg roll step."""
    vp = VehicleParams(autopilot=AutopilotGains().with_attitude_time_constant(tau),
                       motor_time_constant_s=motor_s)
    plant = Plant.hovering(PlantParams(vehicles=(vp,)), load_position_m=(0.0, 0.0, 1.0))
    step = math.radians(2.0)
    t, roll = _roll_step(plant, step, 12.0 * tau + 1.0)
    area = float(np.sum(1.0 - roll / step) * plant.params.dt_s)
    t63 = float(t[np.argmax(roll >= (1.0 - math.exp(-1.0)) * step)])
    return area, t63


@pytest.mark.parametrize("tau", [0.06, 0.125, 0.18, 0.3])
def test_step_response_has_the_attitude_time_constant(tau):
    area, t63 = _time_constants(tau)
    print(f"tau {tau}: attitude P {attitude_p_for(tau):.2f}, area {area:.4f} s, 63 % at "
          f"{t63:.4f} s")
    assert area == pytest.approx(tau, rel=0.02)
    if tau >= 0.125:  # no overshoot to speak of: the 63 % time is the time constant too
        assert t63 == pytest.approx(tau, rel=0.08)


def test_slow_motors_do_not_change_the_area_but_the_damping():
    area, _ = _time_constants(0.18, motor_s=0.05)
    assert area == pytest.approx(0.18, rel=0.02)
    assert inner_loop_damping(attitude_p_for(0.125), 0.02) > 0.5
    assert inner_loop_damping(attitude_p_for(0.05), 0.05) < 0.1  # rings: the schema rejects it
    assert inner_loop_damping(attitude_p_for(0.04), 0.1) < 0.0   # diverges


def test_defaults_keep_the_shipped_inner_loop():
    assert AutopilotGains().attitude_time_constant_s == pytest.approx(0.125)
    m = parse_mission(_text())
    assert plant_params(m) == plant_params(parse_mission(_text(truth="  truth: {}\n")))
    vp = plant_params(m).vehicles[0]
    assert vp == VehicleParams()


def test_truth_reaches_the_plant_not_the_plan():
    truth = """  truth:
    vehicles:
      - {mass_kg: 0.6, hover_thrust: 0.44, attitude_time_constant_s: 0.2,
         motor_time_constant_s: 0.03}
    load: {mass_kg: 0.05, cable_lengths_m: [1.1], drag_n_s2_m2: 0.012}
"""
    m = parse_mission(_text(truth=truth))
    p = plant_params(m)
    v = p.vehicles[0]
    assert (v.mass_kg, v.hover_thrust, v.motor_time_constant_s) == (0.6, 0.44, 0.03)
    assert v.autopilot.attitude_p[:2] == (5.0, 5.0)
    assert v.autopilot.attitude_p[2] == AutopilotGains().attitude_p[2]  # yaw as shipped
    assert (p.load.mass_kg, p.cable_lengths_m, p.load.drag_quadratic_n_s2_m2) == \
        (0.05, (1.1,), 0.012)
    plan = flight_plan(m)
    assert (plan.vehicles[0].mass_kg, plan.vehicles[0].hover_thrust) == (0.5, 0.5)
    assert plan.load_mass_kg == 0.022 and tuple(plan.formation.cable_lengths_m) == (1.0,)
    # a poke asked as a swing angle is that swing on the rig as it is (true mass and cable)
    d = sim_config(m).disturbances[0]
    speed = math.sqrt(2 * GRAVITY_M_S2 * 1.1 * (1 - math.cos(math.radians(8))))
    assert d.impulse_n_s[0] == pytest.approx(0.05 * speed)
    # sitl-plant --mission builds the same model
    assert mission_setup(m).params == p


@pytest.mark.parametrize("truth, row, where, what", [
    ("  truth:\n    vehicles: [{}, {}]\n", 2, "sim.truth.vehicles",
     "expected one entry per vehicle (1"),
    ("  truth:\n    load: {cable_lengths_m: [1.0, 1.0]}\n", 2, "sim.truth.load.cable_lengths_m",
     "one cable length per vehicle (1)"),
    ("  truth:\n    vehicles:\n      - {hover_thrust: 0.99}\n", 3,
     "sim.truth.vehicles[0].hover_thrust", "<= 0.95"),
    ("  truth:\n    vehicles:\n      - {attitude_time_constant_s: 0.05, "
     "motor_time_constant_s: 0.05}\n", 3,
     "sim.truth.vehicles[0].attitude_time_constant_s", "damped 0.01 (ringing"),
    ("  truth:\n    vehicles:\n      - {motor_time_constant_s: 0.1}\n", 3,
     "sim.truth.vehicles[0].motor_time_constant_s", "damped 0.06"),
    ("  truth:\n    vehicles:\n      - {mass: 0.5}\n", 3, "sim.truth.vehicles[0].mass",
     "did you mean 'mass_kg'"),
    ("  load_drag_n_s2_m2: 0.01\n", 1, "sim.load_drag_n_s2_m2",
     "moved: write it as sim.truth.load.drag_n_s2_m2"),
])
def test_bad_truth_is_named_with_file_and_line(truth, row, where, what):
    text = _text(truth=truth)
    line = len(_text().splitlines()) + row  # `row` of the truth snippet
    with pytest.raises(MissionError) as info:
        parse_mission(text, "rig.yaml")
    message = str(info.value)
    print(message)
    assert len(message.splitlines()) == 1
    assert message.startswith(f"rig.yaml:{line}:") and f" {where}: " in message
    assert what in message


def _zero_crossing_period(t: np.ndarray, x: np.ndarray) -> float:
    x = x - x.mean()
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    assert len(tc) >= 2, "not enough swings"
    return float(np.mean(np.diff(tc)))


def _fly_logged(tmp_path, text: str):
    m = parse_mission(text)
    path = str(tmp_path / "truth.mcap")
    with FlightLog(path) as log:
        r = LockstepSim(flight_plan(m), plant_params(m), sim_config(m), log=log).run()
    ticks = [(t, p) for topic, t, p in read_log(path) if topic == "/tick"]
    return m, r, ticks


def test_lockstep_flies_the_truth_while_the_controller_keeps_the_declared(tmp_path):
    # declared: hover thrust 0.5, cable 1.0 m; true: 0.47 and 1.25 m (no load drag)
    text = _text(hold=14.0, poke=3.0, truth=_TRUTH.format(hover=0.47, length=1.25))
    m, r, ticks = _fly_logged(tmp_path, text)
    assert r.ok, r.failures
    # the thrust the controller ends up sending in the hold is what the TRUE vehicle needs
    # (its integrator makes up for the declared 0.5): 0.47 (m_Q + m_L) / m_Q
    thrust = np.array([p["vehicles"][0]["setpoint"][3] for t, p in ticks
                       if p["task"] == "hold" and t > 10.0])
    need_true, need_declared = 0.47 * 0.522 / 0.5, 0.5 * 0.522 / 0.5
    print(f"hold thrust {thrust.mean():.4f} (true rig needs {need_true:.4f}, declared "
          f"{need_declared:.4f})")
    assert thrust.mean() == pytest.approx(need_true, abs=0.004)
    # the load swings on the true cable: its period, not the declared one
    tr = r.trace
    sel = (tr.t_s > 3.5) & (tr.t_s < 13.0)
    period = _zero_crossing_period(tr.t_s[sel], tr.rho_m[0, sel, 0])
    t_true, t_declared = (2 * math.pi * math.sqrt(L / GRAVITY_M_S2) for L in (1.25, 1.0))
    print(f"pendulum period {period:.3f} s (true cable {t_true:.3f}, declared {t_declared:.3f})")
    assert period == pytest.approx(t_true, rel=0.03)
    # the controller's references use the declared cable (the vehicle's reference 1.0 m above
    # the load's), the load hangs on the true one
    refs = np.array([p["vehicles"][0]["rho_ref_m"] for t, p in ticks if p["task"] == "hold"])
    assert np.allclose(refs, [0.0, 0.0, -1.0], atol=1e-6)
    hold = tr.segment == 0
    assert np.allclose(tr.vehicle_ref_m[0, hold] - tr.load_ref_m[hold], [0.0, 0.0, 1.0])
    cable = np.linalg.norm(tr.rho_m[0, hold], axis=1)
    assert cable.min() > 1.245 and cable.max() < 1.26


def test_lockstep_without_truth_needs_the_declared_thrust(tmp_path):
    """The same flight on the declared rig: the other figures are the truth's doing."""
    _, r, ticks = _fly_logged(tmp_path, _text(hold=14.0, poke=3.0))
    assert r.ok, r.failures
    thrust = np.array([p["vehicles"][0]["setpoint"][3] for t, p in ticks
                       if p["task"] == "hold" and t > 10.0])
    assert thrust.mean() == pytest.approx(0.522, abs=0.004)


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_sitl_plant_mission_flies_the_truth(tmp_path):
    from test_plant_e2e_helpers import PlantProcess, free_udp_ports

    port, mocap = free_udp_ports(1), free_udp_ports(1)
    path = tmp_path / "rig.yaml"
    path.write_text(_text(hold=20.0, poke=0.5, port=port, mocap=mocap,
                          truth=_TRUTH.format(hover=0.47, length=1.3)))
    with PlantProcess(1, args=("--mission", str(path), "--disturbance-clock", "plant"),
                      tmp_dir=tmp_path, remote_base=port, mocap_port=mocap,
                      vehicles_arg=False) as plant:
        first = plant.ctl("truth")
        v0 = np.array(first["vehicles"][0]["position_m"])
        l0 = np.array(first["load"]["position_m"])
        assert np.linalg.norm(v0 - l0) == pytest.approx(1.3, abs=0.01)  # the true cable
        ts, xs = [], []
        end = time.monotonic() + 8.0
        while time.monotonic() < end:
            tr = plant.ctl("truth")
            ts.append(tr["t_s"])
            xs.append(tr["load"]["position_m"][0] - tr["vehicles"][0]["position_m"][0])
            time.sleep(0.03)
    t, x = np.asarray(ts), np.asarray(xs)
    sel = t > 1.0
    period = _zero_crossing_period(t[sel], x[sel])
    t_true = 2 * math.pi * math.sqrt(1.3 / GRAVITY_M_S2)
    print(f"sitl-plant pendulum period {period:.3f} s (true cable {t_true:.3f})")
    assert period == pytest.approx(t_true, rel=0.05)
