"""What the real-time plant simulates: vehicles, load, names, ports, disturbances (pure).

Built either from the paper's defaults (`paper_setup(n)`: 0.5 kg quadrotors, 22 g load, 1 m
cables, names quad1..quadN and load) or from a validated mission (`mission_setup(mission)`:
its vehicles, cable lengths, mocap body names, connections and `sim:` section).
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Optional

from sitl_plant.model import Plant, PlantParams

log = logging.getLogger(__name__)

PX4_SITL_REMOTE_BASE_PORT = 14540  # instance i sends to 14540 + i (MAVSDK udpin://0.0.0.0:P)
PX4_SITL_LOCAL_BASE_PORT = 14580  # instance i binds 14580 + i

_URL = re.compile(r"^(udpin|udpout)://([^:/]*):([0-9]{1,5})$")


@dataclass(frozen=True)
class Disturbance:
    """An impulse (N s, world ENU) on `body` ("load" or a vehicle index) at `at_s` (s)."""

    at_s: float
    body: Any
    impulse_n_s: tuple[float, float, float]
    label: str = ""


@dataclass(frozen=True)
class PlantSetup:
    """Everything the server needs to build the plant and name things.

    vehicle_names / vehicle_mocap_names: per vehicle, plant order. load_mocap_name: the load's.
    start: "on_ground" (disarmed on the floor) or "hovering" (armed in Hold, load hanging).
    load_position_m: the load's start position (ENU, m). initial_swing_deg: hovering only.
    remote_ports / local_ports: per vehicle; None = PX4 SITL's 14540 + i / 14580 + i.
    disturbances: sorted by time; times count from the mission clock (see the server).
    mocap_rate_hz, mocap_noise_m, mocap_latency_s, mocap_dropout, mocap_port: `sim.mocap` and
    `mocap` of the mission (None = the server's defaults). mocap_source: "vicon" or "natnet";
    mocap_up_axis and natnet_*: the NatNet stream's settings (mission's mocap.up_axis and
    mocap.natnet; None = the server's defaults).
    """

    params: PlantParams
    vehicle_names: tuple[str, ...]
    vehicle_mocap_names: tuple[str, ...]
    load_mocap_name: str = "load"
    start: str = "on_ground"
    load_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_swing_deg: float = 0.0
    half_angle_rad: float = math.radians(30.0)
    axis_rad: float = 0.0
    yaw_rad: float = 0.0
    remote_ports: tuple[Optional[int], ...] = ()
    local_ports: tuple[Optional[int], ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    mocap_rate_hz: Optional[float] = None
    mocap_noise_m: Optional[float] = None
    mocap_latency_s: Optional[float] = None
    mocap_dropout: Optional[float] = None
    mocap_port: Optional[int] = None
    mocap_host: Optional[str] = None
    mocap_source: str = "vicon"
    mocap_up_axis: Optional[str] = None
    natnet_command_port: Optional[int] = None
    natnet_data_port: Optional[int] = None
    natnet_multicast: Optional[bool] = None
    natnet_multicast_group: Optional[str] = None
    truth_log_path: Optional[str] = None
    source: str = "defaults"
    extra: dict = field(default_factory=dict)

    @property
    def n_vehicles(self) -> int:
        return len(self.params.vehicles)

    def build_plant(self) -> Plant:
        """A fresh model in the start condition, stepped in plain Python: the real-time
        plant is paced by the clock (1 ms of model costs 5 us) and so does without Numba."""
        if self.start == "hovering":
            return Plant.hovering(self.params, load_position_m=self.load_position_m,
                                  swing_deg=self.initial_swing_deg,
                                  half_angle_rad=self.half_angle_rad, axis_rad=self.axis_rad,
                                  yaw_rad=self.yaw_rad, compiled=False)
        return Plant.on_ground(self.params, load_xy_m=self.load_position_m[:2],
                               half_angle_rad=self.half_angle_rad, axis_rad=self.axis_rad,
                               yaw_rad=self.yaw_rad, compiled=False)

    def body_index(self, body: Any) -> Any:
        """"load", a vehicle name, a vehicle mocap name or a 0-based index -> model body."""
        if body == "load" or body == self.load_mocap_name:
            return "load"
        if isinstance(body, int) and not isinstance(body, bool):
            if 0 <= body < self.n_vehicles:
                return body
            raise ValueError(f"vehicle index {body} outside 0..{self.n_vehicles - 1}")
        if isinstance(body, str):
            for i, (n, m) in enumerate(zip(self.vehicle_names, self.vehicle_mocap_names)):
                if body in (n, m):
                    return i
            if body.isdigit() and int(body) < self.n_vehicles:
                return int(body)
        raise ValueError(f"unknown body {body!r}: 'load', {', '.join(self.vehicle_names)} "
                         f"or 0..{self.n_vehicles - 1}")


def paper_setup(n_vehicles: int = 1) -> PlantSetup:
    """The paper's hardware with `n_vehicles` (1..8) quadrotors named quad1..quadN."""
    if not 1 <= n_vehicles <= 8:
        raise ValueError(f"1 to 8 vehicles, got {n_vehicles}")
    names = tuple(f"quad{i + 1}" for i in range(n_vehicles))
    return PlantSetup(params=PlantParams.paper(n_vehicles), vehicle_names=names,
                      vehicle_mocap_names=names, source=f"paper defaults, {n_vehicles} vehicles")


def mission_setup(mission: Any, path: str = "") -> PlantSetup:
    """PlantSetup from a validated `offboard.mission.schema.Mission`.

    The model parameters, start condition, mocap imperfections and disturbances come from
    `offboard.mission.plan.plant_params` and `offboard.mission.sim_setup.sim_config`, the same
    mapping the lockstep simulator uses, so a mission flies the same plant in both.
    """
    from offboard.mission.plan import plant_params
    from offboard.mission.sim_setup import sim_config  # the mission's one mapping

    params = plant_params(mission)
    params = replace(params, seed=int(params.seed) % (2**32))
    sim = sim_config(mission)
    remote, local = [], []
    for i, v in enumerate(mission.vehicles):
        r, lp = _ports_from_connection(v.connection, i)
        remote.append(r)
        local.append(lp)
    names = tuple(v.name for v in mission.vehicles)
    yaw_deg = mission.vehicles[0].yaw_deg
    dist = []
    for d in sim.disturbances:
        body = names[d.body] if isinstance(d.body, int) else d.body
        imp = tuple(float(c) for c in d.impulse_n_s)
        dist.append(Disturbance(float(d.t_s), d.body, imp, f"poke {body} {imp} N s"))
    dist.sort(key=lambda e: e.at_s)
    return PlantSetup(
        params=params,
        vehicle_names=names,
        vehicle_mocap_names=tuple(v.mocap_body for v in mission.vehicles),
        load_mocap_name=mission.load.mocap_body,
        start=sim.start,
        load_position_m=tuple(float(c) for c in sim.start_load_m),
        initial_swing_deg=float(sim.initial_swing_deg),
        half_angle_rad=sim.half_angle_rad,
        axis_rad=sim.axis_rad,
        yaw_rad=math.radians(yaw_deg) if yaw_deg is not None else 0.0,
        remote_ports=tuple(remote),
        local_ports=tuple(local),
        disturbances=tuple(dist),
        mocap_rate_hz=sim.mocap_rate_hz,
        mocap_noise_m=sim.mocap_noise_m,
        mocap_latency_s=sim.mocap_latency_s,
        mocap_dropout=sim.mocap_dropout,
        mocap_port=mission.mocap.port,
        mocap_host=_mocap_destination(mission.mocap.host),
        mocap_source=mission.mocap.source,
        mocap_up_axis=mission.mocap.stream_up_axis,
        natnet_command_port=mission.mocap.natnet.command_port,
        natnet_data_port=mission.mocap.natnet.data_port,
        natnet_multicast=mission.mocap.natnet.multicast,
        natnet_multicast_group=mission.mocap.natnet.multicast_group,
        truth_log_path=getattr(mission.sim, "truth_log", None),
        source=f"mission {mission.name!r}" + (f" ({path})" if path else ""),
    )


def _ports_from_connection(url: str, index: int) -> tuple[Optional[int], Optional[int]]:
    """(remote port, local port) the plant uses so that the application's `url` reaches it.

    udpin://HOST:P  the application listens on P: the plant sends there (remote P).
    udpout://HOST:P the application sends to P: the plant binds P (local P).
    Anything else (tcp, serial) cannot reach a UDP plant: PX4 SITL's defaults, with a warning.
    """
    m = _URL.match(url)
    if not m:
        log.warning("vehicle %d: connection %s is not UDP; the plant uses PX4 SITL's ports",
                    index + 1, url)
        return None, None
    scheme, _host, port = m.groups()
    if scheme == "udpin":
        return int(port), None
    return None, int(port)


def _mocap_destination(host: str) -> str:
    # The mission's mocap.host is where the ground station listens; 0.0.0.0 means every
    # interface, so the plant on the same machine sends to loopback.
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host
