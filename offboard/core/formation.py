"""Vehicle references from a load reference and the cable geometry (pure): corrected eq. 19-23.

Notation: world ENU, z up; r_L, a_L the load reference position and acceleration; e3 = (0, 0, 1);
g = ``Formation.gravity_m_s2``; L_i the cable lengths; rho_i = r_L - r_Qi (load minus vehicle).

The load (point mass m_L, taut massless cables) must receive the total cable force
m_L (a_L + g e3). All cables are placed symmetrically about the unit direction

    b = (a_L + g e3) / |a_L + g e3|

so that their tensions are equal (identical vehicles share the load equally):

* one vehicle:   r_Q = r_L + L b,                                    rho = -L b
* two vehicles:  r_Qi = r_L + L_i (cos(alpha) b +/- sin(alpha) u),   i = 0 (+), 1 (-)
                 u = (e - (e.b) b) / |e - (e.b) b|,  e = (cos psi, sin psi, 0),
                 psi the formation-axis azimuth (``Formation.axis_rad``, or the circle phase
                 with ``axis_mode="radial"``), alpha the half-angle between the cables at hover.
* N vehicles:    c_i = cos(alpha) b + sin(alpha) (cos(2 pi i/N) u + sin(2 pi i/N) w),
                 w = b x u,  r_Qi = r_L + L_i c_i (a cone of half-angle alpha about b).

Since sum_i c_i = N cos(alpha) b, equal tensions T = m_L |a_L + g e3| / (N cos(alpha)) (for one
vehicle T = m_L |a_L + g e3|) make the cable forces add up to exactly m_L (a_L + g e3), whatever
the lengths L_i.

Steady circle (eq. 18: radius r, omega, a_L = -r omega^2 e_r) with the axis radial (e = e_r):
b = cos(beta) e3 - sin(beta) e_r, beta = atan(r omega^2 / g), and

* one vehicle:  r_Q = (r - L sin beta) e_r + (h + L cos beta) e3.  The paper's eq. 19 writes this
  with cos(gamma) = r omega^2 / sqrt(r^2 omega^4 + g^2), i.e. gamma = 90 deg - beta: positions
  agree; the derivatives are those of the positions (eq. 19 repeats its acceleration column).
* two vehicles: r_Q1 = (r + L sin(alpha - beta)) e_r + (h + L cos(alpha - beta)) e3,
                r_Q2 = (r - L sin(alpha + beta)) e_r + (h + L cos(alpha + beta)) e3,
  i.e. eq. 21-22 positions (r+ and r-), the cables at alpha -/+ beta from the vertical. Their
  velocity is omega r+- e_t and their acceleration -omega^2 r+- e_r (eq. 21 as printed has the
  wrong sign on the x acceleration). Eq. 23 as corrected, rho = load - vehicle:
  rho_1 = -L sin(alpha - beta) e_r - L cos(alpha - beta) e3,
  rho_2 = +L sin(alpha + beta) e_r - L cos(alpha + beta) e3, and rho_dot_i = omega e3 x rho_i.

Derivatives: r_Qi depends on a_L (through b and u), so v_Qi needs the load jerk and a_Qi the load
snap. They are computed analytically by propagating second-order jets (value, first and second
time derivative) through the normalisations and cross products, from the load jerk and snap that
``offboard.core.trajectories`` provides exactly; a trajectory that gives no jerk/snap gets them by
central differences of its acceleration with step ``FD_STEP_S``. The vehicle references are as
continuous as the load snap (see the table in ``offboard.core.trajectories``); the step profile
(zero feedforward) gives the hover geometry at the goal with zero vehicle velocity/acceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from offboard.core.trajectories import LoadReference, Trajectory

__all__ = [
    "GRAVITY_M_S2",
    "FD_STEP_S",
    "MAX_VEHICLES",
    "Formation",
    "VehicleRef",
    "vehicles_from_load",
    "vehicle_references",
    "vehicle_accelerations",
    "circle_tilt_rad",
    "min_vehicle_radius_m",
    "CircleCheck",
    "check_circle",
    "lowest_point_under_two",
    "rho_refs_as_hung",
]

#: Standard gravity used by the reference geometry, m/s^2 (FACTS.md figures use 9.81).
GRAVITY_M_S2 = 9.81
#: Central-difference step for trajectories without jerk/snap, s. Truncation ~ h^2/12 * d^6r/dt^6
#: (1e-7 relative), rounding ~ 1e-16 |a| / h^2 (1e-10): both far below what a controller sees.
FD_STEP_S = 1e-3
MAX_VEHICLES = 8

# Below these the geometry is undefined: the load in free fall (no cable direction) or the
# formation axis parallel to the cable direction (no plane to open the cables in).
_MIN_SPECIFIC_FORCE_FRACTION = 0.1
_MIN_AXIS_NORM = 1e-3


@dataclass(frozen=True)
class Formation:
    """Cable geometry of N identical vehicles carrying one load.

    cable_lengths_m: one length (m, > 0) for all, or one per vehicle (vehicle order).
    half_angle_rad: alpha, angle between each cable and the cone axis b (the vertical at hover),
        rad, 0 < alpha < pi/2 for 2+ vehicles (must be 0 for one vehicle).
    axis_rad: azimuth (ENU, from +x towards +y) of the direction from the load to vehicle 0
        at hover, projected on the floor, rad. For two vehicles: the line between them.
    n_vehicles: 1..8; defaults to len(cable_lengths_m) (1 for a scalar length).
    gravity_m_s2: g, m/s^2.
    """

    cable_lengths_m: tuple[float, ...] | float
    half_angle_rad: float = 0.0
    axis_rad: float = 0.0
    n_vehicles: int | None = None
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        lengths = self.cable_lengths_m
        if np.ndim(lengths) == 0:
            n = 1 if self.n_vehicles is None else int(self.n_vehicles)
            lengths = (float(lengths),) * max(n, 0)
        else:
            lengths = tuple(float(x) for x in lengths)
            n = len(lengths) if self.n_vehicles is None else int(self.n_vehicles)
            if n != len(lengths):
                raise ValueError(f"{len(lengths)} cable lengths for {n} vehicles")
        if not 1 <= n <= MAX_VEHICLES:
            raise ValueError(f"n_vehicles must be 1..{MAX_VEHICLES}, got {n}")
        if not all(math.isfinite(x) and x > 0.0 for x in lengths):
            raise ValueError(f"cable lengths must be finite and > 0 m, got {lengths}")
        alpha = float(self.half_angle_rad)
        if n == 1 and alpha != 0.0:
            raise ValueError("half_angle_rad is meaningless for one vehicle: give 0")
        if n >= 2 and not 0.0 < alpha < 0.5 * math.pi:
            raise ValueError(f"half_angle_rad must be in (0, pi/2) for {n} vehicles, got {alpha}")
        if not math.isfinite(float(self.axis_rad)):
            raise ValueError("axis_rad must be finite")
        if not float(self.gravity_m_s2) > 0.0:
            raise ValueError("gravity_m_s2 must be > 0")
        object.__setattr__(self, "cable_lengths_m", lengths)
        object.__setattr__(self, "n_vehicles", n)
        object.__setattr__(self, "half_angle_rad", alpha)
        object.__setattr__(self, "axis_rad", float(self.axis_rad))
        object.__setattr__(self, "gravity_m_s2", float(self.gravity_m_s2))
        psi = [2.0 * math.pi * i / n for i in range(n)]
        object.__setattr__(self, "_cone", tuple((math.cos(p), math.sin(p)) for p in psi))

    @property
    def suspension_height_m(self) -> float:
        """Height of the vehicles above the load at hover, m: min_i L_i cos(alpha).

        For ``TakeOff``/``Land``. With unequal cables the shortest one defines it, so that no
        vehicle reference goes below the floor (the others start a little above it)."""
        return min(self.cable_lengths_m) * math.cos(self.half_angle_rad)

    @property
    def min_separation_m(self) -> float:
        """Smallest distance between two vehicles of the rigid cone (equal cables), m;
        inf for one vehicle. Same at hover and on any trajectory (the cone only rotates)."""
        n = self.n_vehicles
        if n == 1:
            return math.inf
        return 2.0 * min(self.cable_lengths_m) * math.sin(self.half_angle_rad) * math.sin(
            math.pi / n)

    def hover_offsets_m(self) -> np.ndarray:
        """(N, 3) vehicle minus load at hover (b = e3, fixed axis), m."""
        load = LoadReference(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, np.zeros(3),
                             np.zeros(3))
        return np.array([v.position_m for v in vehicles_from_load(self, load)])


@dataclass(frozen=True, slots=True)
class VehicleRef:
    """Reference for one vehicle (world ENU, z up).

    position_m (3,) m, velocity_m_s (3,) m/s, acceleration_m_s2 (3,) m/s^2 (feedforward),
    yaw_rad (rad, ENU), rho_m (3,) m = load minus vehicle, rho_rate_m_s (3,) m/s its rate.
    axis_rad: the formation axis azimuth these references were built for (rad, ENU; it turns
    with a radial circle), None for one vehicle.
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: float
    rho_m: np.ndarray
    rho_rate_m_s: np.ndarray
    axis_rad: float | None = None


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~10 us on 3-vectors; this runs per tick.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _normalise_jet(x: np.ndarray, x1: np.ndarray, x2: np.ndarray):
    """Unit vector x/|x| and its first two time derivatives, with |x|."""
    n = math.sqrt(_dot(x, x))
    b = x / n
    n1 = _dot(b, x1)
    b1 = (x1 - n1 * b) / n
    n2 = _dot(b1, x1) + _dot(b, x2)
    b2 = (x2 - n2 * b - 2.0 * n1 * b1) / n
    return b, b1, b2, n


def _t3(x) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def _d3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _jet3(x, x1, x2):
    """`_normalise_jet` in plain floats (the same operations in the same order): b, b', b'', |x|."""
    n = math.sqrt(_d3(x, x))
    b = (x[0] / n, x[1] / n, x[2] / n)
    n1 = _d3(b, x1)
    b1 = ((x1[0] - n1 * b[0]) / n, (x1[1] - n1 * b[1]) / n, (x1[2] - n1 * b[2]) / n)
    n2 = _d3(b1, x1) + _d3(b, x2)
    k = 2.0 * n1
    b2 = ((x2[0] - n2 * b[0] - k * b1[0]) / n, (x2[1] - n2 * b[1] - k * b1[1]) / n,
          (x2[2] - n2 * b[2] - k * b1[2]) / n)
    return b, b1, b2, n


def _cable_jets(formation: Formation, load: LoadReference,
                axis_azimuth_rad: tuple[float, float, float] | None):
    """Per vehicle the cable direction (load -> vehicle) and its two time derivatives, and the
    load reference's acceleration as floats: what `vehicles_from_load` builds on."""
    if load.jerk_m_s3 is None or load.snap_m_s4 is None:
        raise ValueError("load reference without jerk/snap: use vehicle_references()")
    g = formation.gravity_m_s2
    acc = _t3(load.acceleration_m_s2)
    f = (acc[0], acc[1], acc[2] + g)
    if not _d3(f, f) >= (_MIN_SPECIFIC_FORCE_FRACTION * g) ** 2:  # also catches NaN
        raise ValueError(f"load reference acceleration {load.acceleration_m_s2} is near free "
                         f"fall: no cable direction")
    b, b1, b2, _ = _jet3(f, _t3(load.jerk_m_s3), _t3(load.snap_m_s4))
    n = formation.n_vehicles
    if n == 1:
        dirs = [(b, b1, b2)]
    else:
        psi, psi1, psi2 = axis_azimuth_rad if axis_azimuth_rad is not None else (
            formation.axis_rad, 0.0, 0.0)
        cp, sp = math.cos(psi), math.sin(psi)
        e = (cp, sp, 0.0)
        ep = (-sp, cp, 0.0)
        e1 = (psi1 * ep[0], psi1 * ep[1], psi1 * ep[2])
        pp = psi1 * psi1
        e2 = (psi2 * ep[0] - pp * e[0], psi2 * ep[1] - pp * e[1], psi2 * ep[2] - pp * e[2])
        # y = e - (e.b) b: the axis made orthogonal to b, then normalised to u.
        eb = _d3(e, b)
        eb1 = _d3(e1, b) + _d3(e, b1)
        eb2 = _d3(e2, b) + 2.0 * _d3(e1, b1) + _d3(e, b2)
        y = tuple(e[k] - eb * b[k] for k in range(3))
        if _d3(y, y) < _MIN_AXIS_NORM ** 2:
            raise ValueError("formation axis parallel to the cable direction: geometry undefined")
        y1 = tuple(e1[k] - eb1 * b[k] - eb * b1[k] for k in range(3))
        k2 = 2.0 * eb1
        y2 = tuple(e2[k] - eb2 * b[k] - k2 * b1[k] - eb * b2[k] for k in range(3))
        u, u1, u2, _ = _jet3(y, y1, y2)
        ca, sa = math.cos(formation.half_angle_rad), math.sin(formation.half_angle_rad)
        if n == 2:
            dirs = [(tuple(ca * b[k] + sa * u[k] for k in range(3)),
                     tuple(ca * b1[k] + sa * u1[k] for k in range(3)),
                     tuple(ca * b2[k] + sa * u2[k] for k in range(3))),
                    (tuple(ca * b[k] - sa * u[k] for k in range(3)),
                     tuple(ca * b1[k] - sa * u1[k] for k in range(3)),
                     tuple(ca * b2[k] - sa * u2[k] for k in range(3)))]
        else:
            ab, ab1, ab2, au, au1, au2 = (np.array(x) for x in (b, b1, b2, u, u1, u2))
            w = _cross(ab, au)
            w1 = _cross(ab1, au) + _cross(ab, au1)
            w2 = _cross(ab2, au) + 2.0 * _cross(ab1, au1) + _cross(ab, au2)
            dirs = []
            for cpsi, spsi in formation._cone:  # type: ignore[attr-defined]
                dirs.append((ca * ab + sa * (cpsi * au + spsi * w),
                             ca * ab1 + sa * (cpsi * au1 + spsi * w1),
                             ca * ab2 + sa * (cpsi * au2 + spsi * w2)))
    return dirs, acc


def vehicles_from_load(formation: Formation, load: LoadReference,
                       axis_azimuth_rad: tuple[float, float, float] | None = None
                       ) -> list[VehicleRef]:
    """Vehicle references for one load reference (which must carry jerk and snap).

    axis_azimuth_rad: (psi rad, psi' rad/s, psi'' rad/s^2) of the formation axis; default the
    fixed ``formation.axis_rad``. Raises ValueError if the load reference asks for free fall
    (|a_L + g e3| < 0.1 g) or the axis is (nearly) parallel to the cable direction.

    Runs every control tick (twice with the feed-forward lead): the 3-vectors are plain float
    tuples inside (numpy costs about a microsecond per operation on them) and arrays only in
    the result; the arithmetic is element by element what the vector form says.
    """
    dirs, acc = _cable_jets(formation, load, axis_azimuth_rad)
    pos, vel = _t3(load.position_m), _t3(load.velocity_m_s)
    axis = None
    if len(formation.cable_lengths_m) > 1:
        axis = float(axis_azimuth_rad[0]) if axis_azimuth_rad is not None \
            else formation.axis_rad
    out = []
    for length, (c, c1, c2) in zip(formation.cable_lengths_m, dirs):
        lc = (length * c[0], length * c[1], length * c[2])
        lc1 = (length * c1[0], length * c1[1], length * c1[2])
        out.append(VehicleRef(
            position_m=np.array((pos[0] + lc[0], pos[1] + lc[1], pos[2] + lc[2])),
            velocity_m_s=np.array((vel[0] + lc1[0], vel[1] + lc1[1], vel[2] + lc1[2])),
            acceleration_m_s2=np.array((acc[0] + length * c2[0], acc[1] + length * c2[1],
                                        acc[2] + length * c2[2])),
            yaw_rad=load.yaw_rad,
            rho_m=np.array((-lc[0], -lc[1], -lc[2])),
            rho_rate_m_s=np.array((-lc1[0], -lc1[1], -lc1[2])),
            axis_rad=axis,
        ))
    return out


def _radial_azimuth(formation: Formation, trajectory, t_s: float) -> tuple[float, float, float]:
    phase_rad = getattr(trajectory, "phase_rad", None)
    if phase_rad is None:
        raise TypeError(f"axis_mode='radial' needs a trajectory with phase_rad(t_s) (a Circle), "
                        f"got {type(trajectory).__name__}")
    ph, w, w1 = phase_rad(t_s)[:3]
    ph0 = phase_rad(0.0)[0]
    # The pattern repeats every pi (two vehicles swap) or 2 pi / N: pick the radial copy closest
    # to the fixed axis at the start so that no vehicle has to cross over at the task switch.
    sym = math.pi if formation.n_vehicles == 2 else 2.0 * math.pi / formation.n_vehicles
    offset = sym * round((formation.axis_rad - ph0) / sym)
    return ph + offset, w, w1


def vehicle_references(formation: Formation, trajectory: Trajectory, t_s: float,
                       axis_mode: str = "fixed", load_ref: LoadReference | None = None
                       ) -> list[VehicleRef]:
    """References for every vehicle at task time ``t_s`` (s), in vehicle order.

    axis_mode: ``"fixed"`` (the formation axis stays at ``formation.axis_rad``) or ``"radial"``
    (for a ``Circle``: the axis turns with the circle phase and lies in the radial plane, which
    gives the paper's eq. 21-23 with cables at alpha -/+ beta; the radial copy chosen is the one
    nearest ``formation.axis_rad`` at the start, so with axis_rad = start_phase_rad (mod pi for two
    vehicles) the switch from a fixed-axis hold is seamless, otherwise the vehicles must rotate
    into place first). Irrelevant for one vehicle. load_ref: ``trajectory.update(t_s)`` when
    the caller has it already (trajectories are pure: the same reference).
    """
    ref, az = _load_and_axis(formation, trajectory, t_s, axis_mode, load_ref)
    return vehicles_from_load(formation, ref, az)


def vehicle_accelerations(formation: Formation, trajectory: Trajectory, t_s: float,
                          axis_mode: str = "fixed") -> list[np.ndarray]:
    """Only the ``acceleration_m_s2`` of each of ``vehicle_references``' references (the
    runner's feed-forward lead needs no more), the same numbers."""
    ref, az = _load_and_axis(formation, trajectory, t_s, axis_mode, None)
    dirs, acc = _cable_jets(formation, ref, az)
    return [np.array((acc[0] + length * c2[0], acc[1] + length * c2[1], acc[2] + length * c2[2]))
            for length, (_c, _c1, c2) in zip(formation.cable_lengths_m, dirs)]


def _load_and_axis(formation: Formation, trajectory: Trajectory, t_s: float, axis_mode: str,
                   load_ref: LoadReference | None):
    """The load reference at t_s with jerk and snap, and the formation axis for axis_mode."""
    ref = trajectory.update(t_s) if load_ref is None else load_ref
    if ref.jerk_m_s3 is None or ref.snap_m_s4 is None:
        h = FD_STEP_S
        a_p = np.asarray(trajectory.update(t_s + h).acceleration_m_s2, dtype=float)
        a_m = np.asarray(trajectory.update(t_s - h).acceleration_m_s2, dtype=float)
        a_0 = np.asarray(ref.acceleration_m_s2, dtype=float)
        ref = replace(ref, jerk_m_s3=(a_p - a_m) / (2.0 * h),
                      snap_m_s4=(a_p - 2.0 * a_0 + a_m) / (h * h))
    if axis_mode == "fixed" or formation.n_vehicles == 1:
        if axis_mode not in ("fixed", "radial"):
            raise ValueError(f"axis_mode must be 'fixed' or 'radial', got {axis_mode!r}")
        az = None
    elif axis_mode == "radial":
        az = _radial_azimuth(formation, trajectory, t_s)
    else:
        raise ValueError(f"axis_mode must be 'fixed' or 'radial', got {axis_mode!r}")
    return ref, az


# --------------------------------------------------------------------------------------------
# Circle feasibility (steady state, eq. 18 at full omega).


TAUT_MARGIN = 0.85


def taut_accel_limit_m_s2(n_vehicles: int, half_angle_rad: float,
                          gravity_m_s2: float = GRAVITY_M_S2) -> float:
    """Three vehicles or more: the largest horizontal acceleration of the formation, in its
    worst direction, that keeps every cable taut, times TAUT_MARGIN, m/s^2 (inf for one or
    two, whose load swings instead). The load follows only while a + g e3 stays inside the
    cables' cone, whose inscribed half-angle b has tan b = tan(alpha) cos(pi / n): 2.83 m/s^2
    for three at 30 deg. A 2.83 m step at the default 5 m/s^2 slackened a cable on 6 of 18
    held-out draws of three light-load rigs (lockstep sim), at 2.5 on none, 0.12 s later."""
    if n_vehicles < 3:
        return math.inf
    return TAUT_MARGIN * gravity_m_s2 * math.tan(half_angle_rad) * math.cos(math.pi / n_vehicles)


def circle_tilt_rad(radius_m: float, omega_rad_s: float,
                    gravity_m_s2: float = GRAVITY_M_S2) -> float:
    """beta = atan(r omega^2 / g): tilt of the cable cone from the vertical, rad."""
    return math.atan2(radius_m * omega_rad_s * omega_rad_s, gravity_m_s2)


def min_vehicle_radius_m(radius_m: float, omega_rad_s: float, cable_length_m: float,
                         half_angle_rad: float = 0.0,
                         gravity_m_s2: float = GRAVITY_M_S2) -> float:
    """Smallest vehicle orbit radius on a steady circle, m: r - L sin(alpha + beta).

    Exact for one vehicle (alpha = 0) and for the inner vehicle of a radial pair; for a fixed
    axis or 3+ vehicles it is the closest any vehicle comes to the centre (at the instant its
    azimuth is radial). Negative means the vehicle would orbit on the far side of the centre:
    for small r that happens once omega > sqrt(g / L), the pendulum frequency.
    """
    beta = circle_tilt_rad(radius_m, omega_rad_s, gravity_m_s2)
    return radius_m - cable_length_m * math.sin(half_angle_rad + beta)


@dataclass(frozen=True)
class CircleCheck:
    """Result of ``check_circle``. Angles in rad, radii in m (steady state, full omega)."""

    feasible: bool
    problems: tuple[str, ...]
    beta_rad: float
    cable_angle_min_rad: float
    cable_angle_max_rad: float
    min_vehicle_radius_m: float
    max_vehicle_radius_m: float
    vehicle_tilt_rad: float


def check_circle(formation: Formation, radius_m: float, omega_rad_s: float, *,
                 max_vehicle_tilt_rad: float = math.radians(30.0),
                 max_cable_angle_rad: float = math.radians(70.0),
                 min_orbit_radius_m: float = 0.0) -> CircleCheck:
    """Say whether a circle (radius_m > 0, omega_rad_s != 0) is flyable with this formation.

    Checks, at full omega: every vehicle orbit radius > ``min_orbit_radius_m`` (m, default 0:
    it must stay positive); every cable within ``max_cable_angle_rad`` of the vertical (alpha +
    beta; 90 deg would put a vehicle level with the load); the vehicle tilt needed for its own
    centripetal acceleration, atan(r_Q,max omega^2 / g), within ``max_vehicle_tilt_rad``
    (kinematic: the cable pull, ~m_L/m_Q of it, and the spin-up's tangential acceleration are not
    included). ``problems`` says what failed, in words fit for a mission-file error.
    """
    r, w = float(radius_m), float(omega_rad_s)
    problems: list[str] = []
    if not (math.isfinite(r) and r > 0.0):
        problems.append(f"radius_m must be > 0, got {radius_m}")
    if not (math.isfinite(w) and w != 0.0):
        problems.append(f"omega_rad_s must be nonzero and finite, got {omega_rad_s}")
    if problems:
        nan = math.nan
        return CircleCheck(False, tuple(problems), nan, nan, nan, nan, nan, nan)
    g = formation.gravity_m_s2
    beta = circle_tilt_rad(r, w, g)
    alpha = formation.half_angle_rad
    l_max = max(formation.cable_lengths_m)
    r_min = r - l_max * math.sin(alpha + beta)
    if formation.n_vehicles == 1:
        r_max = r_min
    else:
        # Outer vehicle of a radial pair, or a vehicle on the tangential side: the larger.
        r_max = max(r + l_max * math.sin(alpha - beta),
                    math.hypot(r - l_max * math.cos(alpha) * math.sin(beta),
                               l_max * math.sin(alpha)))
    angle_min = abs(alpha - beta)
    angle_max = alpha + beta
    tilt = math.atan2(max(abs(r_min), abs(r_max)) * w * w, g)
    if r_min <= min_orbit_radius_m:
        problems.append(
            f"vehicle orbit radius r - L sin(alpha + beta) = {r_min:.3f} m is not above "
            f"{min_orbit_radius_m} m (beta = {math.degrees(beta):.1f} deg): smaller omega or "
            f"larger radius")
    if angle_max > max_cable_angle_rad:
        problems.append(
            f"cable angle alpha + beta = {math.degrees(angle_max):.1f} deg exceeds "
            f"{math.degrees(max_cable_angle_rad):.1f} deg")
    if tilt > max_vehicle_tilt_rad:
        problems.append(
            f"vehicle tilt {math.degrees(tilt):.1f} deg exceeds "
            f"{math.degrees(max_vehicle_tilt_rad):.1f} deg")
    return CircleCheck(not problems, tuple(problems), beta, angle_min, angle_max, r_min, r_max,
                       tilt)


def _norm3(v: Sequence[float]) -> float:
    return math.sqrt(_d3(v, v))


def lowest_point_under_two(p0: Sequence[float], p1: Sequence[float], l0: float, l1: float,
                           down: Sequence[float]) -> tuple[float, float, float] | None:
    """Where a load on cables of lengths l0, l1 from points p0, p1 hangs at rest: the lowest
    point along unit `down` of the circle where the two spheres meet. None where the cables
    cannot both be taut (the points further apart than l0 + l1, or one cable too short to
    reach the other's sphere) or `down` runs along the line between the points. Plain floats,
    not numpy: the runner calls it every tick (106 us a call with numpy, 28 us so)."""
    a0, a1, dn = _t3(p0), _t3(p1), _t3(down)
    dv = (a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2])
    d = _norm3(dv)
    if not math.isfinite(d) or d < 1e-9 or d > l0 + l1:
        return None
    e = (dv[0] / d, dv[1] / d, dv[2] / d)
    a = (d * d + l0 * l0 - l1 * l1) / (2.0 * d)       # along e, from p0, to the circle's centre
    h2 = l0 * l0 - a * a                               # the circle's radius squared
    k = _d3(dn, e)
    w = (dn[0] - k * e[0], dn[1] - k * e[1], dn[2] - k * e[2])
    nw = _norm3(w)
    if h2 < 0.0 or nw < 1e-9:
        return None
    r = math.sqrt(h2) / nw
    return tuple(a0[i] + a * e[i] + r * w[i] for i in range(3))  # type: ignore[return-value]


def rho_refs_as_hung(formation: Formation, refs: Sequence[VehicleRef],
                     vehicle_positions_m: Sequence[Sequence[float]]
                     ) -> tuple[tuple[float, float, float], ...] | None:
    """Two vehicles: each cable to where the load hangs at rest under the pair at its heights
    (for `VehicleReference.rho_hang_m`, which only eq. 16's P reads).

    Where one vehicle is higher than the other (hover thrusts off by +0.04 and -0.04 part them
    by 0.4 m before the z integrators trim it), the load at rest hangs towards the higher one:
    0.3-0.45 m along the axis on 1.7 m cables. Eq. 16's P against eq. 23's rho_des takes that
    for a swing, both vehicles chase it and, the deformation staying, keep chasing (1.06 m in
    3.4 s, out of a geofence). Returned: rho_des moved by the lowest point under the vehicles
    at their heights as they are less that under their references ("down" along the
    references' own cable directions), so it is rho_des wherever the pair sits as its
    references do or moves as one. Only the heights: the vehicles' horizontal offsets are
    taken as the pair's mean, since under a heavy load a swing along the axis pulls the
    vehicles apart and together, which eq. 16 must see (with the full deformation, L 0.5 m,
    0.2 kg, 40 ms: the worst held-out step 3.01 -> 5.42 T_pend). None (rho_des stands): not
    two vehicles, or a geometry where the cables cannot both be taut."""
    if formation.n_vehicles != 2 or len(refs) != 2 or len(vehicle_positions_m) != 2:
        return None
    l0, l1 = formation.cable_lengths_m
    rho = [_t3(r.rho_m) for r in refs]
    norms = [_norm3(x) for x in rho]
    if not min(norms) >= 1e-9:
        return None
    down = tuple(rho[0][i] / norms[0] + rho[1][i] / norms[1] for i in range(3))
    nd = _norm3(down)
    if not nd >= 1e-9:
        return None
    down = (down[0] / nd, down[1] / nd, down[2] / nd)
    ref_p = [_t3(r.position_m) for r in refs]
    p = [_t3(x) for x in vehicle_positions_m]
    # the heights as they are, the horizontal offsets the pair's mean (a horizontal
    # deformation is what a load swinging along the axis does to the pair: eq. 16's to see)
    mx = 0.5 * ((p[0][0] - ref_p[0][0]) + (p[1][0] - ref_p[1][0]))
    my = 0.5 * ((p[0][1] - ref_p[0][1]) + (p[1][1] - ref_p[1][1]))
    p = [(ref_p[i][0] + mx, ref_p[i][1] + my, p[i][2]) for i in range(2)]
    hung = lowest_point_under_two(p[0], p[1], l0, l1, down)
    at_ref = lowest_point_under_two(ref_p[0], ref_p[1], l0, l1, down)
    if hung is None or at_ref is None:
        return None
    out = []
    for i in range(2):
        moved = tuple(rho[i][k] + (hung[k] - p[i][k]) - (at_ref[k] - ref_p[i][k])
                      for k in range(3))
        if not all(math.isfinite(x) for x in moved):
            return None
        out.append(moved)
    return tuple(out)
