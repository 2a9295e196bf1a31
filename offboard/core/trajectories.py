"""Load trajectories (pure): hold, waypoint, circle (eq. 18 with spin-up), take-off, land.

RotorPy style: a trajectory is an object with ``update(t_s) -> LoadReference`` and
``duration_s``. Time is task-local (0 at the start of the task), an argument, never read from a
clock. Before 0 a trajectory answers its start, after ``duration_s`` its end (at rest).

World frame ENU, z up, metres, seconds, radians. Every reference carries exact analytic
derivatives up to the snap (4th derivative of position): the vehicle references of
``offboard.core.formation`` depend on the load *acceleration* through the cable direction, so the
vehicle velocity needs the load jerk and the vehicle acceleration needs the load snap. A profile
is "smooth for the vehicles" only if the load snap is continuous:

==============  ===================================  =============================================
profile          load position is                     vehicle references (via the cable geometry)
==============  ===================================  =============================================
``"smooth"``     C4 (9th-order rest-to-rest)          position, velocity, acceleration continuous
``"trapezoid"``  C4 (septic velocity blends)          position, velocity, acceleration continuous
``"minjerk"``    C2 (quintic minimum jerk)            position continuous; the velocity steps by
                                                      about L * jerk / g at start and arrival
                                                      (the quintic's jerk jumps from 0 to 60 D/T^3)
``"step"``       jumps to the goal at t = 0           zero feedforward: hover geometry at the goal
==============  ===================================  =============================================

The circle's omega ramps with a C3 septic smoothstep, so its snap is continuous too. Take-off and
land move vertically only: the cable direction stays vertical, the quintic is enough there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "LoadReference",
    "Trajectory",
    "Hold",
    "Waypoint",
    "Circle",
    "TakeOff",
    "Land",
    "PROFILES",
    "PEAK_SPEED_FACTOR",
    "PEAK_ACCEL_FACTOR",
    "ON_FLOOR_TOLERANCE_M",
]

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


@dataclass(frozen=True, slots=True)
class LoadReference:
    """Desired load state at one instant (world ENU, z up).

    position_m: (3,) m. velocity_m_s: (3,) m/s. acceleration_m_s2: (3,) m/s^2.
    yaw_rad: desired vehicle heading, ENU yaw (0 = +x east, counter-clockwise), rad.
    jerk_m_s3 / snap_m_s4: (3,) m/s^3, m/s^4, exact for the trajectories of this module; ``None``
    from a trajectory that does not know them (``offboard.core.formation.vehicle_references`` then
    takes them by central finite differences of the acceleration).
    Arrays are fresh per call; treat them as read-only.
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: float = 0.0
    jerk_m_s3: np.ndarray | None = None
    snap_m_s4: np.ndarray | None = None


@runtime_checkable
class Trajectory(Protocol):
    """What the runner and ``offboard.core.formation`` need from a load trajectory."""

    @property
    def duration_s(self) -> float:
        """Task length, s (``math.inf`` for a hold). After it the reference stays at its end."""
        ...

    def update(self, t_s: float) -> LoadReference:
        """Reference at task-local time ``t_s`` (s, any real; clamped to [0, duration_s])."""
        ...


# --------------------------------------------------------------------------------------------
# Scalar rest-to-rest profiles on [0, 1] and their derivatives.


class _Poly:
    """Polynomial on tau in [0, 1] with its first four derivatives (Horner, plain floats)."""

    __slots__ = ("_c",)

    def __init__(self, coeffs_low_to_high: tuple[float, ...]) -> None:
        c = [list(map(float, coeffs_low_to_high))]
        for _ in range(4):
            prev = c[-1]
            c.append([k * prev[k] for k in range(1, len(prev))] or [0.0])
        self._c = tuple(tuple(reversed(x)) for x in c)  # high to low for Horner

    def eval(self, tau: float) -> tuple[float, float, float, float, float]:
        out = []
        for coeffs in self._c:
            acc = 0.0
            for a in coeffs:
                acc = acc * tau + a
            out.append(acc)
        return out[0], out[1], out[2], out[3], out[4]


# Quintic minimum jerk: zero velocity and acceleration at both ends (jerk jumps there).
_QUINTIC = _Poly((0, 0, 0, 10, -15, 6))
# 9th order: zero velocity, acceleration, jerk and snap at both ends (C4 rest to rest).
_NONIC = _Poly((0, 0, 0, 0, 0, 126, -420, 540, -315, 70))
# Integral of the septic smoothstep S7 = 35 t^4 - 84 t^5 + 70 t^6 - 20 t^7 (S7', S7'', S7''' are
# zero at both ends). Used as a velocity (or omega) ramp: position gets continuous snap.
# I7(1) = 1/2.
_I7 = _Poly((0, 0, 0, 0, 0, 7, -14, 10, -2.5))

PROFILES = ("minjerk", "smooth", "trapezoid", "step")

#: Peak speed = factor * distance / duration, per profile (max of ds/dtau on [0, 1]).
#: minjerk 15/8; smooth 315/128; trapezoid 3/2 (a third of the time to accelerate, a third at
#: cruise, a third to brake).
PEAK_SPEED_FACTOR = {"minjerk": 1.875, "smooth": 315.0 / 128.0, "trapezoid": 1.5}
#: Peak acceleration = factor * distance / duration^2 (max of |d2s/dtau2|): minjerk 10/sqrt(3);
#: smooth 9.371976 (the nonic's, at tau 0.311); trapezoid 315/32 (the C3 blend's peak, in a
#: third of the time).
PEAK_ACCEL_FACTOR = {"minjerk": 10.0 / math.sqrt(3.0), "smooth": 9.371976,
                     "trapezoid": 315.0 / 32.0}

_TRAPEZOID_BLEND_FRACTION = 1.0 / 3.0

#: ``load_on_floor`` is true while the load reference z is at most floor_z_m + this, m.
ON_FLOOR_TOLERANCE_M = 1e-6


def _ramp(poly: _Poly, t_s: float, duration_s: float) -> tuple[float, float, float, float, float]:
    """s(t) = poly(t / T) with time derivatives; 0 before, poly(1) after (at rest)."""
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if t_s >= duration_s:
        return poly.eval(1.0)[0], 0.0, 0.0, 0.0, 0.0
    s0, s1, s2, s3, s4 = poly.eval(t_s / duration_s)
    k = 1.0 / duration_s
    return s0, s1 * k, s2 * k * k, s3 * k**3, s4 * k**4


def _trapezoid(t_s: float, duration_s: float) -> tuple[float, float, float, float, float]:
    """Normalised (0 -> 1) trapezoidal-velocity profile with C3 velocity blends."""
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    tb = _TRAPEZOID_BLEND_FRACTION * duration_s
    v = 1.0 / (duration_s - tb)  # cruise speed for unit distance: D = v (T - Tb)
    k = 1.0 / tb
    if t_s < tb:
        i0, i1, i2, i3, i4 = _I7.eval(t_s * k)
        return v * tb * i0, v * i1, v * i2 * k, v * i3 * k * k, v * i4 * k**3
    if t_s <= duration_s - tb:
        return v * tb * 0.5 + v * (t_s - tb), v, 0.0, 0.0, 0.0
    # Braking mirrors accelerating: s = 1 - v Tb I7(sigma), sigma = (T - t) / Tb.
    i0, i1, i2, i3, i4 = _I7.eval((duration_s - t_s) * k)
    return 1.0 - v * tb * i0, v * i1, -v * i2 * k, v * i3 * k * k, -v * i4 * k**3


def _check_time(t_s: float) -> float:
    t = float(t_s)
    if math.isnan(t):
        raise ValueError("t_s is NaN")
    return t


def _vec3(name: str, value) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z in m), got {value!r}")
    return v


def _vec2(name: str, value) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 2 finite numbers (x, y in m), got {value!r}")
    return v


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _line(start: np.ndarray, delta: np.ndarray, s: tuple[float, float, float, float, float],
          yaw_rad: float) -> LoadReference:
    s0, s1, s2, s3, s4 = s
    # element by element what start + s0 * delta, ... give, without numpy's per-call cost
    d0, d1, d2 = delta.tolist()
    p0, p1, p2 = start.tolist()
    return LoadReference(np.array((p0 + s0 * d0, p1 + s0 * d1, p2 + s0 * d2)),
                         np.array((s1 * d0, s1 * d1, s1 * d2)),
                         np.array((s2 * d0, s2 * d1, s2 * d2)), yaw_rad,
                         np.array((s3 * d0, s3 * d1, s3 * d2)),
                         np.array((s4 * d0, s4 * d1, s4 * d2)))


# --------------------------------------------------------------------------------------------


class Hold:
    """Hold the load at ``position_m`` ((3,) m, ENU) with heading ``yaw_rad``; forever."""

    duration_s = math.inf

    def __init__(self, position_m, yaw_rad: float = 0.0) -> None:
        self.position_m = _vec3("position_m", position_m)
        self.yaw_rad = _finite("yaw_rad", yaw_rad)

    def update(self, t_s: float) -> LoadReference:
        _check_time(t_s)
        return LoadReference(self.position_m.copy(), np.zeros(3), np.zeros(3), self.yaw_rad,
                             np.zeros(3), np.zeros(3))

    def load_on_floor(self, t_s: float, floor_z_m: float = 0.0) -> bool:
        return bool(self.position_m[2] <= floor_z_m + ON_FLOOR_TOLERANCE_M)


class Waypoint:
    """Straight line from ``start_m`` to ``goal_m`` ((3,) m each), rest to rest.

    Give exactly one of
      - ``duration_s`` (s, > 0): time from start to arrival;
      - ``speed_m_s`` (m/s, > 0): the *peak* speed along the line; the duration is
        ``PEAK_SPEED_FACTOR[profile] * distance / speed_m_s`` (minjerk 1.875, smooth 2.461,
        trapezoid 1.5; the mean speed is distance / duration).
    ``profile``: ``"minjerk"`` (quintic, the classic minimum-jerk; see the module table for what
    it does to the vehicle feedforward), ``"smooth"`` (9th order, C4), ``"trapezoid"``
    (accelerate / cruise / brake, a third of the time each, C3 velocity blends so C4 position),
    ``"step"`` (the goal from t = 0 on, zero feedforward: the paper's setpoint step; neither
    duration nor speed is used, ``arrival_t_s`` = 0).
    ``yaw_rad`` is held constant.
    """

    def __init__(self, start_m, goal_m, duration_s: float | None = None,
                 speed_m_s: float | None = None, profile: str = "minjerk",
                 yaw_rad: float = 0.0) -> None:
        if profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
        self.start_m = _vec3("start_m", start_m)
        self.goal_m = _vec3("goal_m", goal_m)
        self.profile = profile
        self.yaw_rad = _finite("yaw_rad", yaw_rad)
        self._delta = self.goal_m - self.start_m
        self.distance_m = float(np.linalg.norm(self._delta))
        if profile == "step":
            self._duration = 0.0
        else:
            if (duration_s is None) == (speed_m_s is None):
                raise ValueError("give exactly one of duration_s and speed_m_s")
            if duration_s is not None:
                d = _finite("duration_s", duration_s)
                if d < 0.0 or (d == 0.0 and self.distance_m > 0.0):
                    raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
                self._duration = d
            else:
                v = _finite("speed_m_s", speed_m_s)
                if v <= 0.0:
                    raise ValueError(f"speed_m_s must be > 0, got {speed_m_s!r}")
                self._duration = PEAK_SPEED_FACTOR[profile] * self.distance_m / v

    @property
    def duration_s(self) -> float:
        """= ``arrival_t_s``: the task is done when the reference is at the goal, s."""
        return self._duration

    @property
    def arrival_t_s(self) -> float:
        """Task time at which the reference reaches the goal (and stays), s."""
        return self._duration

    @property
    def peak_speed_m_s(self) -> float:
        """Largest reference speed, m/s (0 for step)."""
        if self.profile == "step" or self._duration == 0.0:
            return 0.0
        return PEAK_SPEED_FACTOR[self.profile] * self.distance_m / self._duration

    def update(self, t_s: float) -> LoadReference:
        t = _check_time(t_s)
        if self.profile == "step" or self._duration == 0.0:
            s = (1.0, 0.0, 0.0, 0.0, 0.0)
        elif self.profile == "minjerk":
            s = _ramp(_QUINTIC, t, self._duration)
        elif self.profile == "smooth":
            s = _ramp(_NONIC, t, self._duration)
        else:
            s = _trapezoid(t, self._duration)
        return _line(self.start_m, self._delta, s, self.yaw_rad)

    def load_on_floor(self, t_s: float, floor_z_m: float = 0.0) -> bool:
        return bool(self.update(t_s).position_m[2] <= floor_z_m + ON_FLOOR_TOLERANCE_M)


class Circle:
    """Eq. 18 with a smooth spin-up and spin-down of omega.

    The load moves on the horizontal circle ``centre_m`` ((2,) m: x, y) + ``radius_m`` (m, > 0)
    * (cos phase, sin phase) at z = ``height_m`` (m). phase(0) = ``start_phase_rad`` (rad; the
    paper starts at x = r, y = 0: 0), so the load starts at rest at
    centre + r (cos phase0, sin phase0). phase is the integral of omega(t):
    omega ramps from 0 to ``omega_rad_s`` (rad/s, nonzero; negative = clockwise seen from above)
    over ``spin_up_s`` (s, > 0) with the septic smoothstep, stays, and ramps back to 0 over
    ``spin_up_s`` at the end. omega', omega'', omega''' are continuous, hence the load position is
    C4 (acceleration, jerk and snap continuous).

    ``revolutions`` (> 0, may be ``math.inf``): the total phase swept, ramps included, is
    2 pi revolutions, so an integer count ends where it started (at rest). The two ramps together
    sweep omega * spin_up_s, so duration_s = 2 pi revolutions / |omega| + spin_up_s and
    2 pi revolutions >= |omega| spin_up_s is required. With ``math.inf`` there is no spin-down.

    The derivatives are those of the position (the printed eq. 19/21 have misprints):
    with e_r = (cos phase, sin phase, 0), e_t = (-sin phase, cos phase, 0), p = phase' etc.:
    v = r p' e_t;  a = r (p'' e_t - p'^2 e_r);  j = r ((p''' - p'^3) e_t - 3 p' p'' e_r);
    s = r ((p'''' - 6 p'^2 p'') e_t - (4 p' p''' + 3 p''^2 - p'^4) e_r).
    """

    def __init__(self, centre_m, radius_m: float, omega_rad_s: float, height_m: float,
                 revolutions: float = 1.0, start_phase_rad: float = 0.0,
                 spin_up_s: float = 4.0, yaw_rad: float = 0.0) -> None:
        self.centre_m = _vec2("centre_m", centre_m)
        self.radius_m = _finite("radius_m", radius_m)
        self.omega_rad_s = _finite("omega_rad_s", omega_rad_s)
        self.height_m = _finite("height_m", height_m)
        self.start_phase_rad = _finite("start_phase_rad", start_phase_rad)
        self.spin_up_s = _finite("spin_up_s", spin_up_s)
        self.yaw_rad = _finite("yaw_rad", yaw_rad)
        self.revolutions = float(revolutions)
        if self.radius_m <= 0.0:
            raise ValueError(f"radius_m must be > 0, got {radius_m!r}")
        if self.omega_rad_s == 0.0:
            raise ValueError("omega_rad_s must be nonzero")
        if self.spin_up_s <= 0.0:
            raise ValueError(f"spin_up_s must be > 0 (a jump in omega is a jump in the load "
                             f"acceleration), got {spin_up_s!r}")
        if not (self.revolutions > 0.0):
            raise ValueError(f"revolutions must be > 0, got {revolutions!r}")
        w = abs(self.omega_rad_s)
        if 2.0 * math.pi * self.revolutions < w * self.spin_up_s:
            raise ValueError(
                f"{self.revolutions} revolutions are too few for spin_up_s {self.spin_up_s} s at "
                f"{w} rad/s: spin-up and spin-down alone sweep {w * self.spin_up_s:.3f} rad")
        if math.isinf(self.revolutions):
            self._duration = math.inf
            self._end_phase = math.inf
        else:
            self._duration = 2.0 * math.pi * self.revolutions / w + self.spin_up_s
            self._end_phase = (self.start_phase_rad
                               + math.copysign(2.0 * math.pi * self.revolutions, self.omega_rad_s))

    @property
    def duration_s(self) -> float:
        """2 pi revolutions / |omega| + spin_up_s, s (inf for endless)."""
        return self._duration

    @property
    def start_position_m(self) -> np.ndarray:
        """Where the load must be (at rest) when the task starts, (3,) m."""
        ph = self.start_phase_rad
        return np.array([self.centre_m[0] + self.radius_m * math.cos(ph),
                         self.centre_m[1] + self.radius_m * math.sin(ph), self.height_m])

    def phase_rad(self, t_s: float) -> tuple[float, float, float, float, float]:
        """(phase rad, omega rad/s, omega' rad/s^2, omega'' rad/s^3, omega''' rad/s^4) at t_s."""
        t = _check_time(t_s)
        w, tu, ph0 = self.omega_rad_s, self.spin_up_s, self.start_phase_rad
        if t <= 0.0:
            return ph0, 0.0, 0.0, 0.0, 0.0
        if t >= self._duration:
            return self._end_phase, 0.0, 0.0, 0.0, 0.0
        k = 1.0 / tu
        if t < tu:
            i0, i1, i2, i3, i4 = _I7.eval(t * k)
            return ph0 + w * tu * i0, w * i1, w * i2 * k, w * i3 * k * k, w * i4 * k**3
        if t <= self._duration - tu:
            return ph0 + w * tu * 0.5 + w * (t - tu), w, 0.0, 0.0, 0.0
        i0, i1, i2, i3, i4 = _I7.eval((self._duration - t) * k)
        return (self._end_phase - w * tu * i0, w * i1, -w * i2 * k, w * i3 * k * k,
                -w * i4 * k**3)

    def update(self, t_s: float) -> LoadReference:
        ph, p1, p2, p3, p4 = self.phase_rad(t_s)
        c, s = math.cos(ph), math.sin(ph)
        r = self.radius_m
        # Components along e_r and e_t of velocity .. snap (derivation in the class docstring).
        v_t = r * p1
        a_r, a_t = -r * p1 * p1, r * p2
        j_r, j_t = -3.0 * r * p1 * p2, r * (p3 - p1**3)
        s_r, s_t = -r * (4.0 * p1 * p3 + 3.0 * p2 * p2 - p1**4), r * (p4 - 6.0 * p1 * p1 * p2)
        return LoadReference(
            np.array([self.centre_m[0] + r * c, self.centre_m[1] + r * s, self.height_m]),
            np.array([-s * v_t, c * v_t, 0.0]),
            np.array([c * a_r - s * a_t, s * a_r + c * a_t, 0.0]),
            self.yaw_rad,
            np.array([c * j_r - s * j_t, s * j_r + c * j_t, 0.0]),
            np.array([c * s_r - s * s_t, s * s_r + c * s_t, 0.0]),
        )

    def load_on_floor(self, t_s: float, floor_z_m: float = 0.0) -> bool:
        return bool(self.height_m <= floor_z_m + ON_FLOOR_TOLERANCE_M)


class _Vertical:
    """Two quintic vertical segments with a pause between them, at a fixed load x, y.

    Segment A runs from z_a to z_b, the pause holds z_b, segment B runs from z_b to z_c. Their
    durations split ``duration_s - pause_s`` in proportion to their lengths (same mean speed).
    """

    def __init__(self, load_xy_m, z_a: float, z_b: float, z_c: float, duration_s: float,
                 pause_s: float, yaw_rad: float, floor_z_m: float) -> None:
        self.load_xy_m = _vec2("load_xy_m", load_xy_m)
        self.yaw_rad = _finite("yaw_rad", yaw_rad)
        self.floor_z_m = _finite("floor_z_m", floor_z_m)
        self._duration = _finite("duration_s", duration_s)
        self.pause_s = _finite("pause_s", pause_s)
        if self.pause_s < 0.0:
            raise ValueError(f"pause_s must be >= 0, got {pause_s!r}")
        if self._duration <= self.pause_s:
            raise ValueError(f"duration_s ({duration_s}) must exceed pause_s ({pause_s})")
        self._z = (z_a, z_b, z_c)
        d_a, d_b = abs(z_b - z_a), abs(z_c - z_b)
        moving = self._duration - self.pause_s
        total = d_a + d_b
        self._t_a = moving * (d_a / total if total > 0.0 else 0.5)
        self._t_b = moving - self._t_a

    @property
    def duration_s(self) -> float:
        return self._duration

    def _z_profile(self, t: float) -> tuple[float, float, float, float, float]:
        z_a, z_b, z_c = self._z
        if t < self._t_a or self._t_b == 0.0:
            s = _ramp(_QUINTIC, t, self._t_a) if self._t_a > 0.0 else (1.0, 0, 0, 0, 0)
            dz = z_b - z_a
            return z_a + s[0] * dz, s[1] * dz, s[2] * dz, s[3] * dz, s[4] * dz
        s = _ramp(_QUINTIC, t - self._t_a - self.pause_s, self._t_b)
        dz = z_c - z_b
        return z_b + s[0] * dz, s[1] * dz, s[2] * dz, s[3] * dz, s[4] * dz

    def update(self, t_s: float) -> LoadReference:
        z0, z1, z2, z3, z4 = self._z_profile(_check_time(t_s))
        x, y = self.load_xy_m
        return LoadReference(np.array([x, y, z0]), np.array([0.0, 0.0, z1]),
                             np.array([0.0, 0.0, z2]), self.yaw_rad, np.array([0.0, 0.0, z3]),
                             np.array([0.0, 0.0, z4]))

    def load_on_floor(self, t_s: float, floor_z_m: float | None = None) -> bool:
        """True while the load reference is at or below the floor (+ ON_FLOOR_TOLERANCE_M):
        the real load rests on the floor and the cables may be slack, so swing control must be
        off. ``floor_z_m`` defaults to the one given at construction."""
        floor = self.floor_z_m if floor_z_m is None else float(floor_z_m)
        return self._z_profile(_check_time(t_s))[0] <= floor + ON_FLOOR_TOLERANCE_M


class TakeOff(_Vertical):
    """Vehicles from the floor to hover, then the load from the floor to ``height_m``.

    The load rests on the floor at ``load_xy_m`` ((2,) m). The load reference starts at the
    virtual z = floor_z_m - ``suspension_height_m`` so that the vehicle references
    (load + cable geometry) start on the floor: ``suspension_height_m`` (m, > 0) is the height of
    the vehicles above the load at hover, L for one vehicle, L cos(alpha) for a formation
    (``Formation.suspension_height_m``). Segment A raises the reference to the floor (vehicles rise,
    the cables come taut, the real load stays put: ``load_on_floor`` is true), it rests there for
    ``pause_s`` (s, >= 0, included in ``duration_s``) so that the tension builds up with the load
    still on the floor, then segment B lifts the load from rest to ``height_m`` (m, > floor_z_m).
    Both segments are quintic (zero velocity and acceleration at their ends); the motion is
    vertical, so the cable direction stays vertical and the vehicle references stay smooth.
    """

    def __init__(self, load_xy_m, height_m: float, duration_s: float,
                 suspension_height_m: float, yaw_rad: float = 0.0, floor_z_m: float = 0.0,
                 pause_s: float = 0.5) -> None:
        height_m = _finite("height_m", height_m)
        h_s = _finite("suspension_height_m", suspension_height_m)
        floor_z_m = _finite("floor_z_m", floor_z_m)
        if h_s <= 0.0:
            raise ValueError(f"suspension_height_m must be > 0, got {suspension_height_m!r}")
        if height_m <= floor_z_m:
            raise ValueError(f"height_m ({height_m}) must be above the floor ({floor_z_m})")
        self.height_m = height_m
        self.suspension_height_m = h_s
        super().__init__(load_xy_m, floor_z_m - h_s, floor_z_m, height_m, duration_s, pause_s,
                         yaw_rad, floor_z_m)

    @property
    def lift_off_t_s(self) -> float:
        """Task time when the load reference leaves the floor, s."""
        return self._t_a + self.pause_s


class Land(_Vertical):
    """The reverse of ``TakeOff``: set the load down, then bring the vehicles to the floor.

    The load starts at rest at (``load_xy_m``, ``height_m``). Segment A lowers it to the floor
    (it arrives at rest), it stays there ``pause_s`` (s, >= 0, included in ``duration_s``), then
    segment B lowers the reference on to floor_z_m - ``suspension_height_m`` so that the vehicles
    end on the floor (cables slack). ``load_on_floor`` is true from touchdown on.
    """

    def __init__(self, load_xy_m, height_m: float, duration_s: float,
                 suspension_height_m: float, yaw_rad: float = 0.0, floor_z_m: float = 0.0,
                 pause_s: float = 0.5) -> None:
        height_m = _finite("height_m", height_m)
        h_s = _finite("suspension_height_m", suspension_height_m)
        floor_z_m = _finite("floor_z_m", floor_z_m)
        if h_s <= 0.0:
            raise ValueError(f"suspension_height_m must be > 0, got {suspension_height_m!r}")
        if height_m < floor_z_m:
            raise ValueError(f"height_m ({height_m}) must not be below the floor ({floor_z_m})")
        self.height_m = height_m
        self.suspension_height_m = h_s
        super().__init__(load_xy_m, height_m, floor_z_m, floor_z_m - h_s, duration_s, pause_s,
                         yaw_rad, floor_z_m)

    @property
    def touchdown_t_s(self) -> float:
        """Task time when the load reference reaches the floor, s."""
        return self._t_a
