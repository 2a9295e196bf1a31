"""From a validated mission to what the pure core runs: FlightPlan and plant parameters.

The mission file is the one place gains, limits and geometry come from; this module only maps
its fields onto the runner's, the controller's and the model's types.
"""

from __future__ import annotations

import math
from dataclasses import replace

from sitl_plant.model import LoadParams, PlantParams, VehicleParams, WindParams

from offboard.core.control import PositionPidGains, SwingPdGains, VehicleLimits
from offboard.core.formation import Formation, taut_accel_limit_m_s2
from offboard.core.runner import FlightPlan, TaskSpec, VehicleSpec

_TASK_FIELDS = {
    "takeoff": ("height_m", "duration_s"),
    "hold": ("position_m", "duration_s", "doublet_deg", "doublet_s"),
    "waypoint": ("to_m", "duration_s", "speed_m_s", "profile", "hold_s"),
    "circle": ("centre_m", "height_m", "radius_m", "omega_rad_s", "revolutions", "spin_up_s"),
    "land": ("duration_s",),
}


def _task_name(task, index: int) -> str:
    return task.name or f"{task.kind}{index}"


def horizontal_accel_limit_m_s2(mission, declared_m_s2: float) -> float:
    """A vehicle's horizontal acceleration bound: as declared, and for three vehicles or more
    no more than keeps every cable taut (`formation.taut_accel_limit_m_s2`)."""
    n = len(mission.vehicles)
    if n < 3:
        return float(declared_m_s2)
    taut = taut_accel_limit_m_s2(n, math.radians(mission.load.formation_half_angle_deg))
    return float(min(declared_m_s2, max(taut, 0.1)))


def flight_plan(mission) -> FlightPlan:
    vehicles = []
    for v in mission.vehicles:
        lim = v.limits
        limits = VehicleLimits(tilt_max_deg=lim.tilt_max_deg, thrust_min=lim.thrust_min,
                               thrust_max=lim.thrust_max,
                               max_horizontal_accel_m_s2=horizontal_accel_limit_m_s2(
                                   mission, lim.max_horizontal_accel_m_s2),
                               max_vertical_accel_m_s2=lim.max_vertical_accel_m_s2)
        yaw = math.radians(v.yaw_deg) if v.yaw_deg is not None else 0.0
        vehicles.append(VehicleSpec(v.name, v.mass_kg, v.hover_thrust, limits, yaw))
    n = len(vehicles)
    load = mission.load
    formation = Formation(tuple(load.cable_lengths_m),
                          half_angle_rad=math.radians(load.formation_half_angle_deg) if n > 1
                          else 0.0,
                          axis_rad=math.radians(load.formation_axis_deg))
    g = mission.gains
    pid = PositionPidGains(kp=tuple(g.kp), ki=tuple(g.ki), kd=tuple(g.kd),
                           integral_limit_m_s2=g.integral_limit_m_s2)
    swing = SwingPdGains(kp_load=tuple(g.kp_load), kd_load=tuple(g.kd_load),
                         cable_pull_feedback=float(g.cable_pull_feedback),
                         load_offset_adapt_s=float(g.load_offset_adapt_s))
    tasks = []
    for i, t in enumerate(mission.tasks):
        params = {k: _plain(getattr(t, k)) for k in _TASK_FIELDS[t.kind] if hasattr(t, k)}
        switches = tuple((float(s.at_s), bool(s.swing_control)) for s in t.switches)
        tasks.append(TaskSpec(t.kind, _task_name(t, i), bool(t.swing_control), switches, params))
    return FlightPlan(tuple(vehicles), load.mass_kg, formation, pid, swing, tuple(tasks),
                      rate_hz=mission.control.rate_hz,
                      feedforward_lead_s=mission.control.feedforward_lead_s)


def plant_params(mission) -> PlantParams:
    """The model the simulators fly: the mission's vehicles and load, with `sim.truth` applied.

    `sim.truth` is what the rig really is where it differs from what the mission declares (the
    controller's `flight_plan` keeps the declared values): per vehicle its mass, hover thrust,
    attitude time constant (else the vehicle's declared one) (the inner loop's attitude P gain is set from it,
    `sitl_plant.autopilot.attitude_p_for`) and motor lag; the load's mass, cable lengths and
    quadratic drag.
    """
    truth = mission.sim.truth
    vehicles = []
    for i, v in enumerate(mission.vehicles):
        t = truth.vehicles[i] if truth.vehicles else None
        vp = VehicleParams(mass_kg=_pick(t, "mass_kg", v.mass_kg),
                           hover_thrust=_pick(t, "hover_thrust", v.hover_thrust))
        if t is not None and t.motor_time_constant_s is not None:
            vp = replace(vp, motor_time_constant_s=t.motor_time_constant_s)
        tau = _pick(t, "attitude_time_constant_s", v.attitude_time_constant_s)
        if tau != vp.autopilot.attitude_time_constant_s:
            vp = replace(vp, autopilot=vp.autopilot.with_attitude_time_constant(tau))
        vehicles.append(vp)
    tl = truth.load
    load = LoadParams(mass_kg=_pick(tl, "mass_kg", mission.load.mass_kg))
    if tl.drag_n_s2_m2 is not None:
        load = replace(load, drag_quadratic_n_s2_m2=tl.drag_n_s2_m2)
    lengths = _pick(tl, "cable_lengths_m", mission.load.cable_lengths_m)
    sim = mission.sim
    wind = WindParams(steady_m_s=tuple(sim.wind.steady_m_s), gust_m_s=sim.wind.gust_m_s,
                      gust_period_s=sim.wind.gust_period_s)
    return PlantParams(vehicles=tuple(vehicles), load=load,
                       cable_lengths_m=tuple(float(x) for x in lengths), wind=wind,
                       seed=int(sim.seed))


def _pick(truth, name: str, declared):
    """The truth's value of `name` where it gives one, else the declared value."""
    value = None if truth is None else getattr(truth, name)
    return declared if value is None else value


def _plain(value):
    if isinstance(value, tuple):
        return tuple(float(c) for c in value)
    return value
