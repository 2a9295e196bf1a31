"""From a validated mission to what the pure core runs: FlightPlan, plant parameters, SimConfig.

The mission file is the one place gains, limits and geometry come from; this module only maps
its fields onto the runner's, the controller's and the model's types.
"""

from __future__ import annotations

import math
from dataclasses import replace

from sitl_plant.model import LoadParams, PlantParams, VehicleParams, WindParams

from .control import PositionPidGains, SwingPdGains, VehicleLimits
from .formation import Formation
from .lockstep import Disturbance, SimConfig
from .runner import FlightPlan, TaskSpec, VehicleSpec

_TASK_FIELDS = {
    "takeoff": ("height_m", "duration_s"),
    "hold": ("position_m", "duration_s"),
    "waypoint": ("to_m", "duration_s", "speed_m_s", "profile", "hold_s"),
    "circle": ("centre_m", "height_m", "radius_m", "omega_rad_s", "revolutions", "spin_up_s"),
    "land": ("duration_s",),
}


def _task_name(task, index: int) -> str:
    return task.name or f"{task.kind}{index}"


def flight_plan(mission) -> FlightPlan:
    vehicles = []
    for v in mission.vehicles:
        lim = v.limits
        limits = VehicleLimits(tilt_max_deg=lim.tilt_max_deg, thrust_min=lim.thrust_min,
                               thrust_max=lim.thrust_max)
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
    swing = SwingPdGains(kp_load=tuple(g.kp_load), kd_load=tuple(g.kd_load))
    tasks = []
    for i, t in enumerate(mission.tasks):
        params = {k: _plain(getattr(t, k)) for k in _TASK_FIELDS[t.kind] if hasattr(t, k)}
        switches = tuple((float(s.at_s), bool(s.swing_control)) for s in t.switches)
        tasks.append(TaskSpec(t.kind, _task_name(t, i), bool(t.swing_control), switches, params))
    return FlightPlan(tuple(vehicles), load.mass_kg, formation, pid, swing, tuple(tasks),
                      rate_hz=mission.control.rate_hz,
                      feedforward_lead_s=mission.control.feedforward_lead_s)


def plant_params(mission) -> PlantParams:
    vehicles = tuple(VehicleParams(mass_kg=v.mass_kg, hover_thrust=v.hover_thrust)
                     for v in mission.vehicles)
    load = LoadParams(mass_kg=mission.load.mass_kg)
    sim = mission.sim
    if sim.load_drag_n_s2_m2 is not None:
        load = replace(load, drag_quadratic_n_s2_m2=sim.load_drag_n_s2_m2)
    wind = WindParams(steady_m_s=tuple(sim.wind.steady_m_s), gust_m_s=sim.wind.gust_m_s,
                      gust_period_s=sim.wind.gust_period_s)
    return PlantParams(vehicles=vehicles, load=load,
                       cable_lengths_m=tuple(mission.load.cable_lengths_m), wind=wind,
                       seed=int(sim.seed))


def sim_config(mission, seed: int | None = None) -> SimConfig:
    sim = mission.sim
    names = tuple(v.name for v in mission.vehicles)
    bodies = tuple(v.mocap_body for v in mission.vehicles) + (mission.load.mocap_body,)
    params = plant_params(mission)
    length = min(mission.load.cable_lengths_m)
    disturbances = []
    for d in sim.disturbances:
        body = "load" if d.body == "load" else names.index(d.body)
        if d.impulse_n_s is not None:
            impulse = tuple(float(c) for c in d.impulse_n_s)
        else:
            mass = params.load.mass_kg if body == "load" else params.vehicles[body].mass_kg
            speed = math.sqrt(2.0 * params.gravity_m_s2 * length *
                              (1.0 - math.cos(math.radians(d.swing_deg))))
            az = math.radians(d.direction_deg)
            impulse = (mass * speed * math.cos(az), mass * speed * math.sin(az), 0.0)
        disturbances.append(Disturbance(float(d.at_s), body, impulse))
    start = sim.start_position_m
    if start is None:
        start = (0.0, 0.0, 0.0)
    fence = mission.control.geofence
    return SimConfig(
        body_names=bodies,
        control_rate_hz=mission.control.rate_hz,
        mocap_rate_hz=sim.mocap.rate_hz or mission.mocap.rate_hz,
        mocap_noise_m=sim.mocap.noise_m,
        mocap_latency_s=sim.mocap.latency_s,
        mocap_dropout=sim.mocap.dropout,
        stale_after_s=mission.mocap.stale_after_s,
        seed=int(sim.seed if seed is None else seed),
        start=sim.start,
        start_load_m=tuple(float(c) for c in start),
        initial_swing_deg=sim.initial_swing_deg,
        disturbances=tuple(disturbances),
        swing_limit_deg=mission.control.swing_limit_deg,
        allow_slack_in_flight=bool(mission.control.allow_slack_in_flight),
        geofence_min_m=tuple(fence.min_m),
        geofence_max_m=tuple(fence.max_m),
        half_angle_rad=math.radians(mission.load.formation_half_angle_deg),
        axis_rad=math.radians(mission.load.formation_axis_deg),
        max_duration_s=_max_duration_s(mission),
    )


def _max_duration_s(mission) -> float:
    d = mission.duration_s
    # automatic entries and hold moves add time; the cap only stops a runaway
    return 3600.0 if d is None else 2.0 * d + 60.0


def expected_duration_s(plan: FlightPlan) -> float:
    """Rough mission length for progress display, s (entries not counted)."""
    total = 0.0
    for t in plan.tasks:
        p = t.params
        if t.kind == "circle":
            total += 2 * math.pi * p.get("revolutions", 1.0) / p["omega_rad_s"] + \
                p.get("spin_up_s", 0.0)
        else:
            total += float(p.get("duration_s") or 5.0) + float(p.get("hold_s") or 0.0)
    return total


def _plain(value):
    if isinstance(value, tuple):
        return tuple(float(c) for c in value)
    return value
