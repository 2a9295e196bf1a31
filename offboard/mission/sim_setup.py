"""The mission's `sim:` section, resolved: what a simulator flies (the lockstep sim and the plant).

`SimConfig` holds only what the simulators use (mocap noise, latency and dropouts, the start,
the pokes, the failure rules); the ground station never reads it. `sim_config(mission)` is the
one mapping from the mission file onto it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.mission.plan import plant_params


@dataclass(frozen=True)
class Disturbance:
    """An impulse on a body at a mission time. body: "load" or a vehicle index."""

    t_s: float
    body: object
    impulse_n_s: tuple[float, float, float]


@dataclass(frozen=True)
class SimConfig:
    """Simulation-only settings (the mission's `sim:` section, resolved).

    mocap_noise_m: std of each position coordinate, m. mocap_latency_s: delivery delay, s.
    mocap_dropout: fraction of frames lost, 0..0.5. stale_after_s: estimator staleness, s.
    start: "on_ground" or "hovering"; start_load_m: where the load starts (hovering: its
    hanging position; on the ground: its xy). initial_swing_deg: hovering start swing.
    operator_switches: (t_s, on) swing-control switches as if typed by the operator.
    mocap_source: "vicon" or "natnet": which wire format the simulated frames go through
    (encoded, then decoded as the flight's receiver would); mocap_up_axis: NatNet's up axis.
    """

    body_names: tuple[str, ...]  # vehicles' mocap names then the load's
    control_rate_hz: float = 50.0
    mocap_rate_hz: float = 50.0
    mocap_noise_m: float = 0.001
    mocap_latency_s: float = 0.0
    mocap_dropout: float = 0.0
    mocap_source: str = "vicon"
    mocap_up_axis: str = "z"
    stale_after_s: float = 0.1
    seed: int = 0
    start: str = "on_ground"
    start_load_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_swing_deg: float = 0.0
    disturbances: tuple[Disturbance, ...] = ()
    operator_switches: tuple[tuple[float, bool], ...] = ()
    max_duration_s: float = 3600.0
    swing_limit_deg: float = 45.0
    allow_slack_in_flight: bool = False
    slack_fail_after_s: float = 0.2
    geofence_min_m: tuple[float, float, float] = (-math.inf, -math.inf, -math.inf)
    geofence_max_m: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    half_angle_rad: float = math.radians(30.0)
    axis_rad: float = 0.0



def sim_config(mission, seed: int | None = None) -> SimConfig:
    sim = mission.sim
    names = tuple(v.name for v in mission.vehicles)
    bodies = tuple(v.mocap_body for v in mission.vehicles) + (mission.load.mocap_body,)
    params = plant_params(mission)
    length = min(params.cable_lengths_m)  # a poke's swing_deg is on the rig as it is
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
        mocap_source=mission.mocap.source,
        mocap_up_axis=mission.mocap.stream_up_axis,
        stale_after_s=mission.mocap.stale_after_s,
        seed=int(sim.seed if seed is None else seed),
        start=sim.start,
        start_load_m=tuple(float(c) for c in start),
        initial_swing_deg=sim.initial_swing_deg,
        disturbances=tuple(disturbances),
        swing_limit_deg=mission.control.swing_limit_deg,
        allow_slack_in_flight=bool(mission.control.allow_slack_in_flight),
        slack_fail_after_s=float(mission.control.slack_fail_after_s),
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
