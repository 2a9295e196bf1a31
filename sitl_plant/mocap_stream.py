"""What a Vicon Tracker would stream about the plant: UDP Object Stream datagrams (pure).

One datagram per camera frame carrying every vehicle and the load (names from the mission),
millimetres and radians as Tracker sends them (`mocap_input.vicon.encode_frame`). Imperfections
to test the ground station against, all seeded and off by default:

- noise: Gaussian, on each position axis (m) and each Euler angle (rad);
- latency: a frame goes out `latency_s` after the instant it shows;
- dropped frames: each frame is lost with `drop_probability` (the frame counter still
  advances, as Tracker's does);
- occlusion: a body named in an `Occlusion` window is sent as the all-zero pose, which is how
  Tracker says "not seen".

`MocapStreamer.update(t_s, plant_state)` returns the datagrams due at `t_s`; the server sends
them. No sockets, no clock here.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass
from typing import Optional, Sequence

from mocap_input.vicon import MAX_OBJECTS, encode_frame, quat_wxyz_to_euler_xyz

DEFAULT_MOCAP_PORT = 51001
_SEEN_NUDGE_M = 1e-6  # a seen body exactly at the origin would read as "not seen"


@dataclass(frozen=True)
class Occlusion:
    """Body `body` (its mocap name) is not seen from `start_s` to `end_s` (plant time, s)."""

    body: str
    start_s: float = 0.0
    end_s: float = math.inf

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True)
class MocapConfig:
    """Mocap stream settings.

    rate_hz: frames per second (Tracker: 50 by default here, up to 200 or more). Range 1-500.
    host, port: where the datagrams go (127.0.0.1:51001 by default).
    noise_position_m: standard deviation of position noise per axis, m. Range 0-0.05.
    noise_angle_rad: standard deviation of noise on each Euler angle, rad. Range 0-0.1.
    latency_s: capture-to-send delay, s. Range 0-0.5.
    drop_probability: chance that a frame is lost, 0..1.
    occlusions: windows in which a body is not seen.
    seed: noise and drop generator seed.
    """

    rate_hz: float = 50.0
    host: str = "127.0.0.1"
    port: int = DEFAULT_MOCAP_PORT
    noise_position_m: float = 0.0
    noise_angle_rad: float = 0.0
    latency_s: float = 0.0
    drop_probability: float = 0.0
    occlusions: tuple[Occlusion, ...] = ()
    seed: int = 0

    def __post_init__(self):
        if not 1.0 <= self.rate_hz <= 500.0:
            raise ValueError(f"mocap rate {self.rate_hz} Hz outside 1..500")
        if not 0.0 <= self.drop_probability <= 1.0:
            raise ValueError("drop_probability must be in [0, 1]")
        if self.latency_s < 0.0 or self.noise_position_m < 0.0 or self.noise_angle_rad < 0.0:
            raise ValueError("latency and noise must be >= 0")


class MocapStreamer:
    """Frames of the true state as Tracker would send them.

    vehicle_names: the mocap object name of each vehicle, in plant order; load_name: the
    load's. At most 13 bodies in all (one datagram).
    """

    def __init__(self, config: MocapConfig, vehicle_names: Sequence[str], load_name: str = "load"):
        names = list(vehicle_names) + [load_name]
        if len(names) > MAX_OBJECTS:
            raise ValueError(f"{len(names)} bodies do not fit one Vicon datagram ({MAX_OBJECTS})")
        if len(set(names)) != len(names):
            raise ValueError(f"mocap names must be unique: {names}")
        self.config = config
        self.vehicle_names = list(vehicle_names)
        self.load_name = load_name
        self._period = 1.0 / config.rate_hz
        self._next_t: Optional[float] = None
        self._frame = 0
        self._rng = random.Random(config.seed)
        self._queue: deque = deque()  # (send_t_s, datagram)
        self._extra_occlusions: list[Occlusion] = []
        self.frames = 0
        self.sent = 0
        self.dropped = 0
        self.occluded = 0

    MAX_RUNTIME_OCCLUSIONS = 64

    def occlude(self, body: str, start_s: float, end_s: float) -> None:
        """Add an occlusion window at run time (control port), `start_s` being now. Windows
        over by then are forgotten, so occlusions asked for all day long do not pile up; more
        than `MAX_RUNTIME_OCCLUSIONS` open at once is refused (ValueError)."""
        if body not in self.vehicle_names and body != self.load_name:
            raise ValueError(f"unknown mocap body {body!r}")
        self._extra_occlusions = [o for o in self._extra_occlusions if o.end_s > start_s]
        if len(self._extra_occlusions) >= self.MAX_RUNTIME_OCCLUSIONS:
            raise ValueError(f"{len(self._extra_occlusions)} occlusion windows already open "
                             f"(at most {self.MAX_RUNTIME_OCCLUSIONS})")
        self._extra_occlusions.append(Occlusion(body, start_s, end_s))

    @property
    def runtime_occlusions(self) -> int:
        """Occlusion windows added at run time and not yet forgotten."""
        return len(self._extra_occlusions)

    def update(self, t_s: float, state) -> list[bytes]:
        """Capture the frames due by `t_s` from `state` (a `PlantState`) and return the
        datagrams whose send time has come."""
        if self._next_t is None:
            self._next_t = t_s
        # At most one capture per call: a late tick shows the state it has, not a stale one.
        if t_s >= self._next_t:
            behind = t_s - self._next_t
            self._next_t += self._period * (1 + int(behind / self._period))
            self._capture(t_s, state)
        out = []
        q = self._queue
        while q and q[0][0] <= t_s:
            out.append(q.popleft()[1])
        self.sent += len(out)
        return out

    def _capture(self, t_s: float, state) -> None:
        frame = self._frame
        self._frame = (self._frame + 1) & 0xFFFFFFFF
        self.frames += 1
        cfg = self.config
        if cfg.drop_probability > 0.0 and self._rng.random() < cfg.drop_probability:
            self.dropped += 1
            return
        occl = [o for o in (*cfg.occlusions, *self._extra_occlusions) if o.active(t_s)]
        hidden = {o.body for o in occl}
        bodies = []
        for name, veh in zip(self.vehicle_names, state.vehicles):
            bodies.append(self._body(name, veh.position_m, veh.q_wxyz, name in hidden))
        bodies.append(self._body(self.load_name, state.load_position_m, (1.0, 0.0, 0.0, 0.0),
                                 self.load_name in hidden))
        try:
            data = encode_frame(frame, bodies)
        except ValueError:  # a non-finite state: send nothing rather than garbage
            self.dropped += 1
            return
        self._queue.append((t_s + cfg.latency_s, data))

    def _body(self, name: str, position_m, q_wxyz, hidden: bool):
        if hidden:
            self.occluded += 1
            return (name, None, None)
        cfg = self.config
        try:
            euler = quat_wxyz_to_euler_xyz(q_wxyz)
        except ValueError:
            return (name, None, None)
        px, py, pz = (float(c) for c in position_m)
        if cfg.noise_position_m > 0.0:
            g, s = self._rng.gauss, cfg.noise_position_m
            px, py, pz = px + g(0.0, s), py + g(0.0, s), pz + g(0.0, s)
        if cfg.noise_angle_rad > 0.0:
            g, s = self._rng.gauss, cfg.noise_angle_rad
            euler = (euler[0] + g(0.0, s), euler[1] + g(0.0, s), euler[2] + g(0.0, s))
        if px == 0.0 and py == 0.0 and pz == 0.0 and not any(euler):
            pz = _SEEN_NUDGE_M
        return (name, (px, py, pz), euler)

    def status(self) -> dict:
        return {"rate_hz": self.config.rate_hz, "frames": self.frames, "sent": self.sent,
                "dropped": self.dropped, "occluded_bodies": self.occluded,
                "queued": len(self._queue)}
