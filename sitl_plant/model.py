"""N quadrotors carrying one point-mass load on tension-only cables (paper eq. 1-12, generalised).

Pure physics: no sockets, no clock. A fixed step (`PlantParams.dt_s`, 1 ms default) advanced by
`Plant.step()` (or `Plant.step_n(k)`, k steps in one call); the lockstep simulator and the
real-time MAVLink plant both drive it. The step loop itself is `model_kernel.advance`, compiled
with Numba (this class keeps the state in plain floats and packs it for each call).

Frames: world ENU-like with z up (paper, Vicon), body FLU, quaternions (w, x, y, z) body->world.

Method (the why):
- Each vehicle is a 6-DOF rigid body (eq. 10, 11) driven by its PX4-like inner loop
  (`autopilot.py`) through a first-order motor lag on thrust and moments.
- Each cable is a stiff tension-only spring-damper between the vehicle's centre of mass and the
  load. Its stiffness is set from an axial natural frequency (50 Hz default) against the load mass,
  so the static stretch is g / omega_axial^2 = 0.1 mm whatever the load, the axial mode is far
  above the pendulum (0.5 Hz) and the loops (< 10 Hz), and a 1 ms semi-implicit Euler step is
  stable (omega dt = 0.31 << 2). Tension is never negative: a cable shorter than its length
  pulls nothing (slack). This generalises to any number of cables without switching logic.
- Semi-implicit (symplectic) Euler: velocities first, then positions with the new velocities;
  energy stays bounded for the conservative part (checked by a test: < 1 % drift over 20 s).
- Ground plane z = 0, no penetration: a body below the floor is put back on it with its
  downward velocity removed; a body resting on the floor with no net upward force stays there
  with friction stopping its horizontal motion. A vehicle on the floor is held level (its legs)
  with its inner-loop integrator frozen, like PX4's landed state.
- Drag: quadratic (plus optional linear) air drag on the load and the vehicles against the air
  velocity (steady wind plus seeded gusts).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace
from typing import Sequence, Union

import numpy as np

from .autopilot import Autopilot, AutopilotGains

GRAVITY_M_S2 = 9.81
Body = Union[str, int]


@dataclass(frozen=True)
class VehicleParams:
    """A 250 mm quadrotor like the paper's FPV250 with a PixHawk (defaults).

    mass_kg: ready-to-fly mass without load, kg (paper 0.5). Range 0.05-20.
    inertia_kg_m2: principal inertia (Ixx, Iyy, Izz), kg m^2. Default from a 0.5 kg, 250 mm
        frame: 0.35 kg of it in four motors/props at 0.088 m plus a 0.15 kg box (2.3e-3, 2.3e-3,
        4.0e-3).
    hover_thrust: normalised thrust that hovers the vehicle WITHOUT load (PX4 MPC_THR_HOVER).
        Range 0.05-0.95; max thrust = mass g / hover_thrust (0.5 -> thrust-to-weight 2).
    motor_time_constant_s: first-order lag of thrust and moments, s (2204 motors, 5" props:
        about 0.02 s). Range 0.005-0.1.
    max_moment_n_m: moment saturation (roll, pitch, yaw), N m. Roll/pitch: half the max thrust
        on a 0.0625 m lever arm; yaw from rotor drag torque.
    drag_quadratic_n_s2_m2: vehicle air drag F = -k |v_air| v_air, N s^2/m^2. Range 0-0.5.
    autopilot: inner-loop gains.
    """

    mass_kg: float = 0.5
    inertia_kg_m2: tuple[float, float, float] = (2.3e-3, 2.3e-3, 4.0e-3)
    hover_thrust: float = 0.5
    motor_time_constant_s: float = 0.02
    max_moment_n_m: tuple[float, float, float] = (0.3, 0.3, 0.05)
    drag_quadratic_n_s2_m2: float = 0.01
    autopilot: AutopilotGains = field(default_factory=AutopilotGains)

    @property
    def max_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2 / self.hover_thrust


@dataclass(frozen=True)
class LoadParams:
    """The paper's 22 g point-mass load.

    mass_kg: kg (paper 0.022). Range 0.001-5.
    drag_quadratic_n_s2_m2: F = -k |v_air| v_air, N s^2/m^2. Range 0-0.1. With
        drag_linear_n_s_m, chosen so a free 15 deg swing under vehicles hovering on their
        position hold (eq. 13, shipped gains, swing control off) dies below 1 deg in 8-20 s
        for one vehicle and 10-20 s for two (paper: more than 8 s; 10-15 s). Under a vehicle
        held in place, drag alone is slower: the hovering vehicle's own motion matters.
        0.006 is Cd A = 0.01 m^2, a small bag rather than a ball.
    drag_linear_n_s_m: F = -c v_air, N s/m (string and attachment losses). Range 0-0.1.
    cable_axial_frequency_hz: sets cable stiffness k = m_L (2 pi f)^2, Hz. Range 20-100.
    cable_damping_ratio: axial damping ratio of the cable spring. Range 0-1.
    ground_friction_time_s: time constant with which friction stops the load sliding on the
        floor, s.
    """

    mass_kg: float = 0.022
    drag_quadratic_n_s2_m2: float = 0.006
    drag_linear_n_s_m: float = 0.003
    cable_axial_frequency_hz: float = 50.0
    cable_damping_ratio: float = 0.5
    ground_friction_time_s: float = 0.05


@dataclass(frozen=True)
class WindParams:
    """Air velocity field (uniform in space): steady plus seeded gusts.

    steady_m_s: steady wind, world ENU, m/s.
    gust_m_s: gust amplitude (each axis, horizontal only), m/s. 0 disables gusts.
    gust_period_s: typical gust period, s.
    """

    steady_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_m_s: float = 0.0
    gust_period_s: float = 4.0


@dataclass(frozen=True)
class PlantParams:
    """Everything the model needs. `cable_lengths_m[i]` is vehicle i's cable, m (paper 1.0)."""

    vehicles: tuple[VehicleParams, ...] = (VehicleParams(),)
    load: LoadParams = LoadParams()
    cable_lengths_m: tuple[float, ...] = (1.0,)
    dt_s: float = 0.001
    gravity_m_s2: float = GRAVITY_M_S2
    wind: WindParams = WindParams()
    seed: int = 0

    def __post_init__(self):
        n = len(self.vehicles)
        if not 1 <= n <= 8:
            raise ValueError(f"1 to 8 vehicles supported, got {n}")
        if len(self.cable_lengths_m) != n:
            raise ValueError(f"{n} vehicles need {n} cable lengths, got {len(self.cable_lengths_m)}")
        if any(not (length > 0.0) for length in self.cable_lengths_m):
            raise ValueError("cable lengths must be > 0")
        if not (0.0 < self.dt_s <= 0.005):
            raise ValueError("dt_s must be in (0, 0.005] s")

    @classmethod
    def paper(cls, n_vehicles: int = 1, **changes) -> "PlantParams":
        """The paper's hardware for 1 or more vehicles (0.5 kg each, 22 g load, 1 m cables)."""
        p = cls(vehicles=(VehicleParams(),) * n_vehicles, cable_lengths_m=(1.0,) * n_vehicles)
        return replace(p, **changes) if changes else p

    @property
    def cable_stiffness_n_m(self) -> float:
        w = 2.0 * math.pi * self.load.cable_axial_frequency_hz
        return self.load.mass_kg * w * w

    @property
    def cable_damping_n_s_m(self) -> float:
        return 2.0 * self.load.cable_damping_ratio * math.sqrt(
            self.cable_stiffness_n_m * self.load.mass_kg)


@dataclass(frozen=True)
class AttitudeTarget:
    """Inner-loop input: attitude (w, x, y, z) body FLU -> world ENU, thrust normalised 0..1."""

    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    thrust: float = 0.0


@dataclass(frozen=True)
class VehicleState:
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    omega_rad_s: tuple[float, float, float]  # body FLU
    thrust_n: float  # actual (after motor lag)
    on_ground: bool


@dataclass(frozen=True)
class PlantState:
    t_s: float
    vehicles: tuple[VehicleState, ...]
    load_position_m: tuple[float, float, float]
    load_velocity_m_s: tuple[float, float, float]
    load_on_ground: bool
    cable_tension_n: tuple[float, ...]
    cable_taut: tuple[bool, ...]
    wind_m_s: tuple[float, float, float]


def _numba_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("numba") is not None


class _Vehicle:
    """Mutable per-vehicle state in plain floats (packed into the kernel's arrays per step_n)."""

    __slots__ = ("p", "v", "q", "w", "thrust_n", "moment", "target_q", "target_thrust",
                 "autopilot", "on_ground", "pinned", "params", "inv_mass", "max_thrust_n",
                 "lag_alpha", "ext_force", "drag_kq", "weight_n", "inertia", "direct_moment")

    def __init__(self, params: VehicleParams, dt_s: float):
        self.params = params
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.w = [0.0, 0.0, 0.0]
        self.thrust_n = 0.0
        self.moment = [0.0, 0.0, 0.0]
        self.target_q = (1.0, 0.0, 0.0, 0.0)
        self.target_thrust = 0.0
        self.autopilot = Autopilot(params.autopilot, params.inertia_kg_m2, params.max_moment_n_m)
        self.on_ground = False
        self.pinned = False
        self.inv_mass = 1.0 / params.mass_kg
        self.max_thrust_n = params.max_thrust_n
        # exact discretisation of the first-order lag over one step
        self.lag_alpha = 1.0 - math.exp(-dt_s / params.motor_time_constant_s)
        self.ext_force = [0.0, 0.0, 0.0]
        # the step's constants, looked up once
        self.drag_kq = params.drag_quadratic_n_s2_m2
        self.inertia = params.inertia_kg_m2
        self.weight_n = None  # set by the Plant (its gravity)
        # None: the built-in inner loop makes the moments; else the rotors' moment (N m, body
        # FLU, before the motor lag) set by `Plant.set_wrench` (PX4 SITL flies the vehicle)
        self.direct_moment = None


class Plant:
    """The coupled vehicles-cables-load system. See the module docstring for the method."""

    def __init__(self, params: PlantParams, compiled: bool | None = None):
        """compiled: step with the Numba kernel (None: if Numba is installed). The lockstep
        sim and the tuner want it (3-4x faster); the real-time plant does not (it is paced by
        the clock, and importing Numba costs 120 MB of memory and 0.3 s)."""
        self.params = params
        self.compiled = _numba_available() if compiled is None else bool(compiled)
        dt = params.dt_s
        self._dt = dt
        self._g = params.gravity_m_s2
        self._veh = [_Vehicle(vp, dt) for vp in params.vehicles]
        for veh in self._veh:
            veh.weight_n = veh.params.mass_kg * params.gravity_m_s2
        self._lengths = list(params.cable_lengths_m)
        self._k = params.cable_stiffness_n_m
        self._c = params.cable_damping_n_s_m
        lp = params.load
        self._m_load = lp.mass_kg
        self._inv_m_load = 1.0 / lp.mass_kg
        self._load_p = [0.0, 0.0, 0.0]
        self._load_v = [0.0, 0.0, 0.0]
        self._load_on_ground = False
        self._load_friction = math.exp(-dt / lp.ground_friction_time_s)
        self._tension = [0.0] * len(self._veh)
        self._steps = 0
        self._t = 0.0
        self._scheduled: list[tuple[float, Body, tuple[float, float, float]]] = []
        self.rejected_targets = 0
        self.clamped_targets = 0
        self._wind_steady = list(params.wind.steady_m_s)
        self._wind = list(params.wind.steady_m_s)
        rng = random.Random(params.seed)
        # gusts: three incommensurate sinusoids per horizontal axis with seeded phases
        self._gust_terms = [
            [(rng.uniform(0.5, 1.5) * 2.0 * math.pi / params.wind.gust_period_s,
              rng.uniform(0.0, 2.0 * math.pi)) for _ in range(3)] for _ in range(2)]
        self._gust_m_s = params.wind.gust_m_s
        # the kernel's constants (model_kernel.advance's P and lengths)
        self._params_row = np.array((dt, self._g, self._k, self._c, lp.drag_quadratic_n_s2_m2,
                                     lp.drag_linear_n_s_m, self._m_load, self._inv_m_load,
                                     self._load_friction), dtype=float)
        self._lengths_a = np.array(self._lengths, dtype=float)

    # ---------------------------------------------------------------- construction helpers
    @classmethod
    def on_ground(cls, params: PlantParams, vehicle_xy_m: Sequence[Sequence[float]] | None = None,
                  load_xy_m: Sequence[float] = (0.0, 0.0), half_angle_rad: float = math.radians(30),
                  axis_rad: float = 0.0, yaw_rad: float = 0.0,
                  compiled: bool | None = None) -> "Plant":
        """Vehicles and load resting on the floor, disarmed (thrust 0), cables slack.

        Default placement: one vehicle right above the load's spot (its cable coiled under it);
        N vehicles on a circle of radius L_i sin(half_angle) around the load, so that a vertical
        climb makes each cable taut at the formation's hover geometry.
        """
        plant = cls(params, compiled)
        if vehicle_xy_m is None:
            vehicle_xy_m = _formation_xy(params, load_xy_m, half_angle_rad, axis_rad)
        if len(vehicle_xy_m) != len(plant._veh):
            raise ValueError("one xy per vehicle")
        qy = (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))
        for veh, xy in zip(plant._veh, vehicle_xy_m):
            veh.p = [float(xy[0]), float(xy[1]), 0.0]
            veh.q = list(qy)
            veh.target_q = qy
            veh.on_ground = True
        plant._load_p = [float(load_xy_m[0]), float(load_xy_m[1]), 0.0]
        plant._load_on_ground = True
        return plant

    @classmethod
    def hovering(cls, params: PlantParams, load_position_m: Sequence[float] = (0.0, 0.0, 1.0),
                 swing_deg: float = 0.0, swing_azimuth_rad: float = 0.0,
                 half_angle_rad: float = math.radians(30), axis_rad: float = 0.0,
                 yaw_rad: float = 0.0, compiled: bool | None = None) -> "Plant":
        """Vehicles hovering in formation above a load hanging at rest (cables at static stretch).

        With `swing_deg`, the load is displaced by that cable angle (at rest) towards
        `swing_azimuth_rad` (one vehicle) or perpendicular to the formation axis (two or more
        vehicles: the load rotates about the line through the suspension points).
        Thrust targets are set to the static hover values so the system starts in equilibrium.
        """
        plant = cls(params, compiled)
        n = len(plant._veh)
        g = params.gravity_m_s2
        stretch = plant._m_load * g / plant._k  # one cable's static stretch (approx. for N)
        lx, ly, lz = (float(c) for c in load_position_m)
        dirs = _formation_dirs(n, half_angle_rad, axis_rad)
        tensions = []
        for veh, (dx, dy, dz), length in zip(plant._veh, dirs, plant._lengths):
            cos_a = dz
            t_static = plant._m_load * g / (n * cos_a)  # equal shares, symmetric cone
            ell = length + t_static / plant._k
            veh.p = [lx + ell * dx, ly + ell * dy, lz + ell * dz]
            tensions.append(t_static)
        plant._load_p = [lx, ly, lz]
        if swing_deg:
            plant._load_p = _swung_load(plant, swing_deg, swing_azimuth_rad, axis_rad)
        del stretch
        qy = (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))
        for veh, t_static, (dx, dy, dz) in zip(plant._veh, tensions, dirs):
            veh.q = list(qy)
            # hover: thrust balances weight plus the cable's vertical pull (horizontal part
            # cancels within the symmetric formation only for the load; the vehicle feels it
            # but the first control tick corrects it; for one vehicle it is exact)
            hover_n = veh.params.mass_kg * g + t_static * dz
            veh.thrust_n = hover_n
            veh.target_q = qy
            veh.target_thrust = hover_n / veh.max_thrust_n
        plant._tension = list(tensions)
        return plant

    # ---------------------------------------------------------------- inputs
    def set_target(self, i: int, target: AttitudeTarget) -> bool:
        """Hold `target` for vehicle i until replaced. Non-finite or non-unit quaternions and
        non-finite thrust are rejected (previous target kept) and counted; thrust outside [0, 1]
        is clamped and counted. Returns True if accepted (possibly clamped)."""
        q = target.q_wxyz
        thrust = target.thrust
        try:
            w, x, y, z = (float(c) for c in q)
            thrust = float(thrust)
        except (TypeError, ValueError):
            self.rejected_targets += 1
            return False
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not (math.isfinite(norm) and math.isfinite(thrust)) or abs(norm - 1.0) > 0.1:
            self.rejected_targets += 1
            return False
        if thrust < 0.0 or thrust > 1.0:
            self.clamped_targets += 1
            thrust = 0.0 if thrust < 0.0 else 1.0
        veh = self._veh[i]
        veh.target_q = (w / norm, x / norm, y / norm, z / norm)
        veh.target_thrust = thrust
        return True

    def set_wrench(self, i: int, thrust_n: float, moment_n_m: Sequence[float]) -> None:
        """Vehicle i's rotors: collective thrust (N, body z) and moment (N m, body FLU) held
        until replaced, in place of the built-in inner loop (an external autopilot such as
        PX4 SITL flies it; `px4_airframe.Airframe.wrench` turns its motor outputs into
        these). Both pass the motor lag as the inner loop's outputs do: with one time
        constant for every rotor, lagging each rotor's thrust is lagging their sum and
        moments. Non-finite values raise."""
        m = tuple(float(c) for c in moment_n_m)
        thrust_n = float(thrust_n)
        if not all(math.isfinite(c) for c in (thrust_n, *m)) or len(m) != 3:
            raise ValueError(f"wrench must be finite: thrust {thrust_n!r}, moment {m!r}")
        veh = self._veh[i]
        veh.target_thrust = thrust_n / veh.max_thrust_n
        veh.direct_moment = m

    def apply_impulse(self, body: Body, impulse_n_s: Sequence[float]) -> None:
        """Instantaneous impulse (N s, world) on the load ("load") or vehicle i (the stick poke)."""
        jx, jy, jz = (float(c) for c in impulse_n_s)
        if not all(math.isfinite(c) for c in (jx, jy, jz)):
            raise ValueError("impulse must be finite")
        if body == "load":
            inv, v = self._inv_m_load, self._load_v
            self._load_on_ground = False
        else:
            veh = self._veh[int(body)]
            inv, v = veh.inv_mass, veh.v
            veh.on_ground = False
        v[0] += jx * inv
        v[1] += jy * inv
        v[2] += jz * inv

    def apply_angular_impulse(self, i: int, delta_omega_rad_s: Sequence[float]) -> None:
        """Add body rates (FLU, rad/s) to vehicle i at once: a blow on a rotor arm."""
        d = [float(c) for c in delta_omega_rad_s]
        if not all(math.isfinite(c) for c in d):
            raise ValueError("delta_omega_rad_s must be finite")
        veh = self._veh[i]
        veh.on_ground = False
        for k in range(3):
            veh.w[k] += d[k]

    def schedule_impulse(self, t_s: float, body: Body, impulse_n_s: Sequence[float]) -> None:
        """Apply `impulse_n_s` to `body` at the first step whose time reaches t_s."""
        self._scheduled.append((float(t_s), body, tuple(float(c) for c in impulse_n_s)))
        self._scheduled.sort(key=lambda e: e[0])

    def set_wind(self, steady_m_s: Sequence[float]) -> None:
        self._wind_steady = [float(c) for c in steady_m_s]

    def set_external_force(self, i: int, force_n: Sequence[float]) -> None:
        """A persistent extra force on vehicle i, N world (e.g. a test's push)."""
        self._veh[i].ext_force = [float(c) for c in force_n]

    def pin_vehicle(self, i: int, pinned: bool = True) -> None:
        """Hold vehicle i fixed in space (test fixture: 'a vehicle held in place')."""
        veh = self._veh[i]
        veh.pinned = pinned
        if pinned:
            veh.v = [0.0, 0.0, 0.0]
            veh.w = [0.0, 0.0, 0.0]

    def impulse_for_swing(self, swing_deg: float, body_cable: int = 0) -> float:
        """Impulse magnitude (N s) that starts a swing of about `swing_deg` from rest.

        Energy: 1/2 m v^2 = m g L (1 - cos theta) for the cable `body_cable`'s length.
        """
        length = self._lengths[body_cable]
        v = math.sqrt(2.0 * self._g * length * (1.0 - math.cos(math.radians(swing_deg))))
        return self._m_load * v

    # ---------------------------------------------------------------- outputs
    @property
    def t_s(self) -> float:
        return self._t

    @property
    def n_vehicles(self) -> int:
        return len(self._veh)

    def state(self) -> PlantState:
        vs = tuple(VehicleState(tuple(v.p), tuple(v.v), tuple(v.q), tuple(v.w), v.thrust_n,
                                v.on_ground) for v in self._veh)
        taut = tuple(t > 0.0 for t in self._tension)
        return PlantState(self._t, vs, tuple(self._load_p), tuple(self._load_v),
                          self._load_on_ground, tuple(self._tension), taut, tuple(self._wind))

    def poses(self):
        """(vehicle positions, vehicle quaternions wxyz, load position, load on the ground,
        cable tensions, vehicles on the ground): tuples of the current values, what a mocap
        frame and the lockstep's checks need, without building a PlantState."""
        vs = self._veh
        return (tuple(tuple(v.p) for v in vs), tuple(tuple(v.q) for v in vs),
                tuple(self._load_p), self._load_on_ground, tuple(self._tension),
                tuple(v.on_ground for v in vs))

    def energy_j(self) -> float:
        """Kinetic + gravitational + cable elastic energy, J (rotational energy included)."""
        g = self._g
        e = 0.0
        for veh in self._veh:
            m = veh.params.mass_kg
            ixx, iyy, izz = veh.params.inertia_kg_m2
            e += 0.5 * m * sum(c * c for c in veh.v) + m * g * veh.p[2]
            e += 0.5 * (ixx * veh.w[0] ** 2 + iyy * veh.w[1] ** 2 + izz * veh.w[2] ** 2)
        lp, lv = self._load_p, self._load_v
        e += 0.5 * self._m_load * sum(c * c for c in lv) + self._m_load * g * lp[2]
        for veh, length in zip(self._veh, self._lengths):
            d = math.dist(veh.p, lp)
            if d > length:
                e += 0.5 * self._k * (d - length) ** 2
        return e

    # ---------------------------------------------------------------- dynamics
    def advance(self, duration_s: float) -> None:
        """Step for `duration_s` (rounded to whole steps)."""
        self.step_n(int(round(duration_s / self._dt)))

    def step(self) -> None:
        self.step_n(1)

    def step_n(self, steps: int) -> None:
        """`steps` steps of dt_s with the targets held (the model's hot path). Compiled
        (`model_kernel.advance`): the state is packed into its arrays, advanced to the next
        scheduled impulse (applied at the first step whose time reaches it), and unpacked;
        otherwise `_step_n_python`, the same arithmetic in plain Python."""
        if not self.compiled:
            self._step_n_python(steps)
            return
        if steps <= 0:
            return
        from . import model_kernel

        n = len(self._veh)
        S = np.empty((n, model_kernel.STATE))
        C = np.empty((n, model_kernel.CONST))
        for i, veh in enumerate(self._veh):
            ap = veh.autopilot
            prev = ap._prev_rate
            S[i] = (*veh.p, *veh.v, *veh.q, *veh.w, veh.thrust_n, *veh.moment, *ap._integ,
                    *(prev or (0.0, 0.0, 0.0)), prev is not None, veh.on_ground)
            direct = veh.direct_moment
            C[i] = (*veh.target_q, veh.target_thrust * veh.max_thrust_n, veh.lag_alpha,
                    veh.drag_kq, *veh.ext_force, veh.weight_n, veh.inv_mass, *veh.inertia,
                    veh.pinned, *ap._k, direct is not None, *(direct or (0.0, 0.0, 0.0)))
        L = np.array((*self._load_p, *self._load_v, self._load_on_ground), dtype=float)
        A = np.array((*self._wind_steady, self._gust_m_s, *self._wind,
                      *(x for axis in self._gust_terms for term in axis for x in term)),
                     dtype=float)
        tensions = np.array(self._tension, dtype=float)
        dt = self._dt
        step, left = self._steps, steps
        scheduled = self._scheduled
        while left > 0:
            # impulses due now, then the steps until the next one is due
            while scheduled and scheduled[0][0] <= step * dt + 0.5 * dt:
                self._unpack(S, L)
                _, body, imp = scheduled.pop(0)
                self.apply_impulse(body, imp)
                self._pack_moved(S, L)
            chunk = left
            if scheduled:
                t_next = scheduled[0][0]
                for j in range(1, left):
                    if t_next <= (step + j) * dt + 0.5 * dt:
                        chunk = j
                        break
            step = model_kernel.advance(chunk, step, S, C, L, A, self._params_row, self._lengths_a,
                                        tensions)
            left -= chunk
        self._unpack(S, L)
        self._tension[:] = tensions.tolist()
        self._wind[:] = A[4:7].tolist()
        self._steps = step
        self._t = step * dt

    def _unpack(self, S, L) -> None:
        for veh, row in zip(self._veh, S.tolist()):
            veh.p[:] = row[0:3]
            veh.v[:] = row[3:6]
            veh.q = row[6:10]
            veh.w[:] = row[10:13]
            veh.thrust_n = row[13]
            veh.moment[:] = row[14:17]
            ap = veh.autopilot
            ap._integ[:] = row[17:20]
            ap._prev_rate = tuple(row[20:23]) if row[23] else None
            veh.on_ground = bool(row[24])
        lrow = L.tolist()
        self._load_p[:] = lrow[0:3]
        self._load_v[:] = lrow[3:6]
        self._load_on_ground = bool(lrow[6])

    def _pack_moved(self, S, L) -> None:
        """What an impulse changes (velocities, rates, on the ground) back into the arrays."""
        for i, veh in enumerate(self._veh):
            S[i, 3:6] = veh.v
            S[i, 10:13] = veh.w
            S[i, 24] = veh.on_ground
        L[3:6] = self._load_v
        L[6] = self._load_on_ground


    def _step_n_python(self, steps: int) -> None:
        """`step_n` in plain Python over this class's floats: the real-time plant's (it needs
        no speed and should not carry Numba's 120 MB) and the fallback without Numba; the
        compiled kernel must agree with it bit for bit (tests/test_model_kernel.py)."""
        dt = self._dt
        g = self._g
        lp, lv = self._load_p, self._load_v
        k, c = self._k, self._c
        lengths = self._lengths
        tensions = self._tension
        vehicles = self._veh
        lpar = self.params.load
        load_kq, load_kl = lpar.drag_quadratic_n_s2_m2, lpar.drag_linear_n_s_m
        m_load_g = self._m_load * g
        inv_m = self._inv_m_load
        friction = self._load_friction
        h = 0.5 * dt
        update_wind = self._update_wind
        scheduled = self._scheduled
        gusts = self._gust_m_s > 0.0
        if not gusts and steps > 0:  # steady air: the same wind every step
            wx, wy, wz = update_wind()
        # what stays the same through these steps, per vehicle (targets are held; the state
        # lists are mutated in place, except q, which landing replaces)
        fixed = [None if veh.pinned else
                 (veh, veh.autopilot.update, veh.target_q, veh.lag_alpha,
                  veh.target_thrust * veh.max_thrust_n, veh.moment, veh.v, veh.p, veh.w,
                  veh.drag_kq, veh.ext_force, veh.weight_n, veh.inv_mass, *veh.inertia)
                 for veh in vehicles]  # in the order of the cable forces; None: pinned
        for _ in range(steps):
            while scheduled and scheduled[0][0] <= self._t + 0.5 * dt:
                _, body, imp = scheduled.pop(0)
                self.apply_impulse(body, imp)
            if gusts:
                wx, wy, wz = update_wind()
            lx, ly, lz = lp
            lvx, lvy, lvz = lv
            # ---- cables: tension-only springs; forces accumulate on the load
            flx = fly = 0.0
            flz = -m_load_g
            cable_f = []
            for i, veh in enumerate(vehicles):
                p, v = veh.p, veh.v
                dx, dy, dz = lx - p[0], ly - p[1], lz - p[2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                length = lengths[i]
                tension = 0.0
                if d > length:
                    inv = 1.0 / d
                    ux, uy, uz = dx * inv, dy * inv, dz * inv
                    rate = (lvx - v[0]) * ux + (lvy - v[1]) * uy + (lvz - v[2]) * uz
                    tension = k * (d - length) + c * rate
                    if tension < 0.0:
                        tension = 0.0
                    fx, fy, fz = tension * ux, tension * uy, tension * uz  # on the vehicle
                    flx -= fx
                    fly -= fy
                    flz -= fz
                    cable_f.append((fx, fy, fz))
                else:
                    cable_f.append((0.0, 0.0, 0.0))
                tensions[i] = tension
            # ---- load drag and integration
            ax_, ay_, az_ = lvx - wx, lvy - wy, lvz - wz
            sp = math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
            kd = load_kq * sp + load_kl
            flx -= kd * ax_
            fly -= kd * ay_
            flz -= kd * az_
            if self._load_on_ground and flz <= 0.0:
                lvx *= friction
                lvy *= friction
                lvz = 0.0
                # horizontal cable pull still slides it (friction damps it)
                lvx += flx * inv_m * dt
                lvy += fly * inv_m * dt
            else:
                self._load_on_ground = False
                lvx += flx * inv_m * dt
                lvy += fly * inv_m * dt
                lvz += flz * inv_m * dt
            lx += lvx * dt
            ly += lvy * dt
            lz += lvz * dt
            if lz <= 0.0:
                lz = 0.0
                if lvz < 0.0:
                    lvz = 0.0
                self._load_on_ground = True
            lp[0], lp[1], lp[2] = lx, ly, lz
            lv[0], lv[1], lv[2] = lvx, lvy, lvz
            # ---- vehicles
            for held, (cfx, cfy, cfz) in zip(fixed, cable_f):
                if held is None:
                    continue
                (veh, ap_update, target_q, a, thrust_sp, mom, v, p, w, drag_kq, ef, weight_n,
                 inv_mv, ixx, iyy, izz) = held
                q = veh.q
                qw, qx, qy, qz = q
                if veh.direct_moment is None:
                    # inner loop (frozen integrator on the ground, like PX4's landed state)
                    m0, m1, m2 = ap_update(dt, q, w, target_q, not veh.on_ground)
                else:  # the rotors' moment (an external autopilot)
                    m0, m1, m2 = veh.direct_moment
                veh.thrust_n += a * (thrust_sp - veh.thrust_n)
                mo0, mo1, mo2 = mom
                mo0 += a * (m0 - mo0)
                mo1 += a * (m1 - mo1)
                mo2 += a * (m2 - mo2)
                mom[0], mom[1], mom[2] = mo0, mo1, mo2
                # translational: thrust along body z, gravity, cable, drag, external
                t = veh.thrust_n
                vx, vy, vz = v
                rx, ry, rz = vx - wx, vy - wy, vz - wz
                kd = drag_kq * math.sqrt(rx * rx + ry * ry + rz * rz)
                fz = (t * (1.0 - 2.0 * (qx * qx + qy * qy)) + cfz - kd * rz + ef[2]
                      - weight_n)
                if veh.on_ground and fz <= 0.0:
                    # resting on its legs: no vertical motion, friction holds it, kept level
                    v[0] = v[1] = v[2] = 0.0
                    w[0] = w[1] = w[2] = 0.0
                    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                    veh.q = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
                    continue
                veh.on_ground = False
                vx += (t * (2.0 * (qx * qz + qw * qy)) + cfx - kd * rx + ef[0]) * inv_mv * dt
                vy += (t * (2.0 * (qy * qz - qw * qx)) + cfy - kd * ry + ef[1]) * inv_mv * dt
                vz += fz * inv_mv * dt
                v[0], v[1], v[2] = vx, vy, vz
                px = p[0] + vx * dt
                py = p[1] + vy * dt
                pz = p[2] + vz * dt
                if pz <= 0.0:
                    pz = 0.0
                    if vz < 0.0:
                        v[2] = 0.0
                    veh.on_ground = True
                p[0], p[1], p[2] = px, py, pz
                # rotational: Euler's equations (eq. 11), body frame
                p_, q_, r_ = w
                p_, q_, r_ = (p_ + dt * (mo0 - (izz - iyy) * q_ * r_) / ixx,
                              q_ + dt * (mo1 - (ixx - izz) * p_ * r_) / iyy,
                              r_ + dt * (mo2 - (iyy - ixx) * p_ * q_) / izz)
                w[0], w[1], w[2] = p_, q_, r_
                nw = qw + h * (-qx * p_ - qy * q_ - qz * r_)
                nx = qx + h * (qw * p_ + qy * r_ - qz * q_)
                ny = qy + h * (qw * q_ - qx * r_ + qz * p_)
                nz = qz + h * (qw * r_ + qx * q_ - qy * p_)
                inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
                q[0], q[1], q[2], q[3] = nw * inv, nx * inv, ny * inv, nz * inv
            self._steps += 1
            self._t = self._steps * dt

    def _update_wind(self):
        wind = self._wind
        steady = self._wind_steady
        if self._gust_m_s > 0.0:
            t = self._t
            amp = self._gust_m_s / 3.0
            for axis in (0, 1):
                gust = 0.0
                for omega, phase in self._gust_terms[axis]:
                    gust += math.sin(omega * t + phase)
                wind[axis] = steady[axis] + amp * gust
            wind[2] = steady[2]
        else:
            wind[0], wind[1], wind[2] = steady
        return wind


# -------------------------------------------------------------------- geometry helpers
def _formation_dirs(n: int, half_angle_rad: float, axis_rad: float):
    """Unit vectors load -> vehicle at hover: vertical for one; a cone for N (azimuths spaced)."""
    if n == 1:
        return [(0.0, 0.0, 1.0)]
    s, c = math.sin(half_angle_rad), math.cos(half_angle_rad)
    dirs = []
    for i in range(n):
        az = axis_rad + 2.0 * math.pi * i / n
        dirs.append((s * math.cos(az), s * math.sin(az), c))
    return dirs


def _formation_xy(params: PlantParams, load_xy_m, half_angle_rad, axis_rad):
    dirs = _formation_dirs(len(params.vehicles), half_angle_rad, axis_rad)
    out = []
    for (dx, dy, dz), length in zip(dirs, params.cable_lengths_m):
        scale = length / math.hypot(dx * 1.0, dy, dz)
        out.append((load_xy_m[0] + dx * scale, load_xy_m[1] + dy * scale))
    return out


def _swung_load(plant: Plant, swing_deg: float, azimuth_rad: float, axis_rad: float):
    """Load position displaced by a cable angle `swing_deg` from its hanging position."""
    th = math.radians(swing_deg)
    lp = plant._load_p
    if len(plant._veh) == 1:
        p = plant._veh[0].p
        ell = math.dist(p, lp)
        return [p[0] + ell * math.sin(th) * math.cos(azimuth_rad),
                p[1] + ell * math.sin(th) * math.sin(azimuth_rad),
                p[2] - ell * math.cos(th)]
    # rotate the load about the horizontal line through the first two suspension points
    p0, p1 = plant._veh[0].p, plant._veh[1].p
    mx, my, mz = ((a + b) / 2.0 for a, b in zip(p0, p1))
    ux, uy = p1[0] - p0[0], p1[1] - p0[1]
    nrm = math.hypot(ux, uy) or 1.0
    ux, uy = ux / nrm, uy / nrm
    px, py = -uy, ux  # horizontal, perpendicular to the pair
    depth = mz - lp[2]
    return [mx + depth * math.sin(th) * px, my + depth * math.sin(th) * py,
            mz - depth * math.cos(th)]
