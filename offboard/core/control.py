"""Outer-loop control for one quadrotor carrying (a share of) a cable-suspended load.

Pure: numbers in, numbers out; no clock (``dt_s`` is passed in), no I/O. World frame ENU-like
(z up), body FLU, SI units. NED/FRD lives in :mod:`offboard.core.frames` only.

The law, per vehicle and per tick (paper section III, eq. 13, 16, 17, 14):

* eq. 13, position PID:  ``a_Q = -Kp e_p - Ki int(e_p) - Kd e_v + a_ref`` with
  ``e_p = r_Q - r_Q_des`` and ``e_v = v_Q - v_Q_des``; the integral is clamped and has
  conditional-integration anti-windup (it is not integrated on an axis while the output saturates
  in the direction the integration would push it further).
* eq. 16, swing PD, **sign derived from the dynamics** (the printed sign adds energy, see
  docs/architecture.md): ``a_L = +Kp_L (rho - rho_des) + Kd_L (rho_dot - rho_dot_des)``,
  horizontal components only (z = 0). ``rho = r_L - r_Q`` is the load relative to the vehicle.
  Planar, linearised: with the vehicle accelerating by ``a`` the swing angle obeys
  ``theta'' = -(g/L) theta - a/L``; ``a = Kp_L L theta + Kd_L L theta'`` gives
  ``theta'' = -(g/L + Kp_L) theta - Kd_L theta'``: positive gains stiffen and damp.
  The vehicle accelerates *with* the load's motion relative to it, which moves the suspension
  point under the load.
* eq. 17: ``a = a_Q + w a_L`` where ``w`` in [0, 1] ramps over ``SwingPdGains.switch_ramp_s``
  when swing control is switched, so the switch is bumpless; ``w = 0`` (swing control off) is
  eq. 13 alone, the paper's free-swing runs.
* eq. 14: the force direction ``a + g e3`` gives roll and pitch (ZYX, for the commanded yaw) so
  that body z is along it, and ``thrust_N = (m_Q + m_L_share) |a + g e3|``; normalised by
  ``max_thrust_N = m_Q g / hover_thrust`` (PX4's MPC_THR_HOVER without the load). With the
  cable reference ``rho_des`` known (always, in the controller) the horizontal force is
  ``m_Q a_h + m_L_share g c_h / c_z`` (``c = rho_des``): the vehicle's own mass accelerates and
  the cable's expected pull is compensated. For a vertical cable that is ``m_Q a_h``; for two
  vehicles at 30 deg it removes the 0.062 N inward pull per vehicle that the printed eq. 14
  leaves to the integrator (a 1 cm position error and a 0.9 deg cable-angle error at hover);
  on a circle it is the load's centripetal force. With ``SwingPdGains.cable_pull_feedback``
  > 0, ``c`` moves towards the cable as measured (rho): the pull of a swinging load is then
  cancelled where the cable actually hangs (heavy loads).

Two additions that the paper does not have, both physically motivated and both inert at a hold
and on a step reference:

* integral separation (``PositionPidGains.integral_zone_m``): the integrator runs only near the
  reference, so a setpoint step does not wind it up;
* cable-lag compensation (``SwingPdGains.lag_adapt_s``): air drag makes the load hang back
  along its velocity; the lag is estimated from rho and both references are shifted by it, so
  the load stays on its path and eq. 16 does not fight a steady offset that is not a swing.

And the same at rest (on in missions by default, off in this module's defaults): the
load-offset estimate (``SwingPdGains.load_offset_adapt_s``) learns a steady offset of the
cable from its reference while the load rests (cables not as declared, a steady wind) and
moves both references by it, so the load hangs on its goal.

Limits are applied in this order: horizontal acceleration (norm), vertical acceleration, tilt
(vertical component kept, horizontal shrunk), normalised thrust. The attitude and thrust that
come out are finite by construction (see :class:`LoadController` for non-finite inputs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

__all__ = [
    "GRAVITY_M_S2",
    "AttitudeSetpoint",
    "PositionPidGains",
    "SwingPdGains",
    "VehicleLimits",
    "ThrustModel",
    "VehicleEstimate",
    "VehicleReference",
    "ThrustAttitude",
    "ControlTerms",
    "position_pid_acceleration",
    "swing_pd_acceleration",
    "acceleration_to_attitude",
    "LoadController",
]

GRAVITY_M_S2 = 9.81
"""Standard gravity used by the controller (m/s^2); the same value as sitl_plant.model."""

_LAG_MIN_SPEED_M_S = 0.3   # cable-lag estimate only while the load's reference is this fast
_JERK_CAP_M_S3 = 5.0       # clamp of the differenced reference jerk (cable-lag shift only)
_JERK_FILTER_S = 0.1       # its low-pass time constant
_TAUT_FRACTION = 0.9       # measured cable this long against rho_des: taut
_OFFSET_REF_SPEED_M_S = 0.1   # load-offset estimate: the load's reference at most this fast,
_OFFSET_LOAD_SPEED_M_S = 0.3  # the load itself at most this fast,
_OFFSET_VEHICLE_SPEED_M_S = 0.1  # the vehicle at most this fast,
_OFFSET_MAX_M = 0.3           # and the estimate bounded by this,
_OFFSET_MAX_FRACTION = 0.15   # or by this fraction of the cable where that is more

Vec3 = tuple[float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def _vec3(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _finite(*vs: Sequence[float]) -> bool:
    isfinite = math.isfinite
    for v in vs:
        for c in v:
            if not isfinite(c):
                return False
    return True


# --------------------------------------------------------------------------- output

@dataclass(frozen=True)
class AttitudeSetpoint:
    """Attitude and collective thrust for one vehicle, ENU world / FLU body.

    roll_rad, pitch_rad, yaw_rad: ZYX Euler angles (rad); positive roll is right wing down,
    positive pitch is nose down, yaw 0 is nose east, yaw pi/2 nose north.
    thrust: normalised collective thrust, 0..1 (PX4 style, ``thrust_N / max_thrust_N``).
    :func:`offboard.core.frames.to_mavsdk_attitude` turns it into MAVSDK's NED/FRD degrees.
    """

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float


# --------------------------------------------------------------------------- parameters

def _taut(length_m: float, ref_length_m: float) -> bool:
    """The measured cable (its length, m) at least `_TAUT_FRACTION` of the desired one's."""
    return length_m >= _TAUT_FRACTION * ref_length_m


def _check(name: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} = {value!r} outside [{lo}, {hi}]")


def _check3(name: str, values: Sequence[float], lo: float, hi: float) -> Vec3:
    if len(values) != 3:
        raise ValueError(f"{name} needs 3 components (x, y, z), got {values!r}")
    v = _vec3(values)
    for axis, c in zip("xyz", v):
        _check(f"{name}.{axis}", c, lo, hi)
    return v


@dataclass(frozen=True)
class PositionPidGains:
    """Eq. 13 position PID gains, per world axis (x east, y north, z up).

    kp: proportional gain, (m/s^2)/m = 1/s^2, each in [0, 20]. Default (1.0, 1.0, 4.0).
    ki: integral gain, (m/s^2)/(m s) = 1/s^3, each in [0, 10]. Default (0.2, 0.2, 1.0).
        It trims steady errors (mass or hover-thrust mismatch, wind, a biased rho_des).
    kd: derivative gain on the velocity error, (m/s^2)/(m/s) = 1/s, each in [0, 20].
        Default (2.0, 2.0, 3.0).
    integral_limit_m_s2: bound on the integral term's contribution ``|Ki int(e_p)|`` per axis,
        m/s^2, each in [0, 10]: one number for all axes or (x, y, z). Default 1.5.
    integral_zone_m: integral separation, m, > 0 (inf: always integrate). Default 0.3. The
        horizontal axes are integrated only while the horizontal position error is within
        this; outside, their integral is held (z always integrates: a hover-thrust mismatch
        must be trimmed whatever its size, and nothing steps vertically). It trims steady
        horizontal errors at a hold (up to kp * 0.3 m = 0.5 m/s^2 of bias with the shipped
        kp), and a setpoint step (the paper's 2.8 m waypoint jump) does not wind it up into an
        overshoot whose slow return keeps the load tilted. Measured in the lockstep sim with
        the shipped gains, one vehicle, swing control on: 4 cm overshoot with 0.3 m (7 cm with
        0.5 m); without a zone 47 cm, the load back within 30 cm of the goal only after 12 s,
        and the swing hangs about 1 deg off for seconds (below 0.7 deg after 3.8 s instead of
        1.9 s).

    The kp/ki/kd defaults here are the library's (tests/test_control.py's planar model uses
    them). The gains a mission flies come from ``offboard/mission/schema.py`` class ``Gains``
    (the one place they are tuned, with the reasons); the mission-to-plan mapping does not set
    ``integral_zone_m``, so this default is the shipped value.
    """

    kp: Sequence[float] = (1.0, 1.0, 4.0)
    ki: Sequence[float] = (0.2, 0.2, 1.0)
    kd: Sequence[float] = (2.0, 2.0, 3.0)
    integral_limit_m_s2: float | Sequence[float] = 1.5
    integral_zone_m: float = 0.3

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _check3("kp", self.kp, 0.0, 20.0))
        object.__setattr__(self, "ki", _check3("ki", self.ki, 0.0, 10.0))
        object.__setattr__(self, "kd", _check3("kd", self.kd, 0.0, 20.0))
        lim = self.integral_limit_m_s2
        lim = (lim,) * 3 if np.ndim(lim) == 0 else tuple(lim)
        object.__setattr__(self, "integral_limit_m_s2",
                           _check3("integral_limit_m_s2", lim, 0.0, 10.0))
        if not (self.integral_zone_m > 0.0):   # inf allowed, NaN refused
            raise ValueError(f"integral_zone_m = {self.integral_zone_m!r} must be > 0")


@dataclass(frozen=True)
class SwingPdGains:
    """Eq. 16 swing PD gains (sign derived: positive gains damp), horizontal x and y alike.

    kp_load: gain on ``rho - rho_des`` (load position relative to the vehicle), (m/s^2)/m =
        1/s^2, in [0, 20]. Default 4.0. Positive values move the vehicle towards the side the
        load hangs to, i.e. under it; linearised they raise the swing frequency to
        ``sqrt(g/L + kp_load)``.
    kd_load: gain on ``rho_dot - rho_dot_des``, (m/s^2)/(m/s) = 1/s, in [0, 20]. Default 2.0.
        Linearised with the vehicle following exactly, the swing gets ``-kd_load * theta'``;
        with the position loop and the attitude lag the coupled modes are damped by kp_load
        and kd_load together, and more kd_load is not faster.
    switch_ramp_s: time for the swing term's weight to go 0 -> 1 (or 1 -> 0) when swing control
        is switched, s, in [0, 2]. Default 0.3. 0 switches in one tick (not bumpless). The
        command jump on the switching tick is at most ``dt_s / switch_ramp_s`` of the swing
        term (about 7 % at 50 Hz with 0.3 s).
    lag_adapt_s: time constant of the cable-lag estimate, s, in [0, 30]; 0 switches the
        compensation off. Default 2.0. Air drag on the load makes its cable hang back along
        the load's velocity, by about ``kappa * v_L`` (kappa in s; 22 g, Cd A 0.01 m^2 at
        1.25 m/s: 6 cm, kappa 0.05 s), which eq. 19-23 do not know: the load trails its
        circle by that much, and the swing term would fight a steady offset that is not a
        swing. ``kappa`` is estimated from the measured ``rho - rho_des`` along the load's
        reference velocity while that is faster than 0.3 m/s, low-passed over lag_adapt_s
        (a swing averages out), and the references are moved by it: the vehicle
        ``kappa v_L`` ahead, rho_des ``kappa v_L`` back (so neither eq. 13 nor eq. 16 sees
        the drag offset as an error). At a hold or on a step reference (v_L = 0) it does
        nothing.
    lag_max_s: bound on kappa, s, in [0, 0.5]. Default 0.2.
    cable_pull_feedback: how much of eq. 14's cable-pull compensation comes from the cable as
        measured (rho) instead of as desired (rho_des), in [0, 1]. Default 0 (rho_des only).
        With 1 the vehicle cancels the pull of the cable where it actually hangs, so a swinging
        load no longer drags the vehicle about and the vehicle accelerates as commanded (the
        premise of eq. 16's linearised analysis). Weighted by the swing switch (swing control
        off is eq. 13 alone); used only while the measured cable is taut (at least 90 % of
        |rho_des|) and points clearly down. Measured in the lockstep sim, one vehicle, L 0.5 m,
        m_L 0.2 kg on 0.5 kg, the shipped gains: a 15 deg poke settles in 0.86 T_pend with 1
        against 1.79 with 0; with L 2 m, 0.94 against 0.60 (the vehicle's pull on a long
        heavy pendulum damps it), so it is a gain to tune (`offboard tune` searches it).
    load_offset_adapt_s: time constant of the load-offset estimate, s, in [0, 30]; 0 (this
        class's default) switches it off; missions fly 3 s unless they say otherwise. At rest
        the cable may hang steadily off its reference: cables not quite the declared length
        (two vehicles: the load sits off the point the formation was built for), a steady
        wind at a hold. Eq. 16 then pushes against an offset
        that is not a swing, the vehicles' integrators push back, and the load stays off its
        goal for long: with cables 4 % long and 4 % short under two vehicles at L 1 m, 9 cm off
        20 s after a step. The offset ``rho - rho_des`` is low-passed over this time while the
        load is nearly at rest at a resting reference (load reference slower than 0.1 m/s, the
        load slower than 0.3 m/s, the vehicle slower than 0.1 m/s, swing control on), bounded
        by 0.3 m or 15 % of the cable, whichever is more, and both references move by it: the
        vehicle by its opposite (the load hangs on its goal), rho_des with it (eq. 16 sees no
        steady offset). At rest, not near its reference: eq. 16 pushing against the offset
        holds the vehicles off their references (two vehicles 0.9 kg, 0.12 kg on cables of 1.39
        and 1.47 m for a declared 1.4: a metre), where a gate on the position error would never
        open. Measured in the lockstep sim, fig13 with those cables and 3 s: 0.7 cm off 20 s
        after the step, within 10 cm after 9.5 s instead of 17.5. The vehicle's speed gate
        keeps a swing being damped out of it (fig07's pokes settle in 1.46 s with 1 s, 3 s or
        none; with a gate on the load's speed alone it became one more swing feedback). Not
        learnt while the cable is slack (the load on the floor at take-off and landing).
        With several vehicles it is kept along and across the formation axis
        (``VehicleReference.axis_rad``): unequal cables hold the load off in the formation's
        frame, and a radial circle turns the formation (fig13's rig, a 1 m circle after a
        10 s hold, 12 held-out draws: the worst RMS error 0.68 -> 0.21 of the radius; what
        is left is mostly the xy integrators, which hold their share in the world's frame).

    kp_load/kd_load defaults here are the library's; missions fly ``mission_schema.Gains``.
    The mission-to-plan mapping sets neither lag field, so their defaults are the shipped ones.
    """

    kp_load: float | Sequence[float] = 4.0
    kd_load: float | Sequence[float] = 2.0
    switch_ramp_s: float = 0.3
    lag_adapt_s: float = 2.0
    lag_max_s: float = 0.2
    cable_pull_feedback: float = 0.0
    load_offset_adapt_s: float = 0.0

    def __post_init__(self) -> None:
        # one number for x and y alike, or (x, y); stored as (x, y)
        for name in ("kp_load", "kd_load"):
            value = getattr(self, name)
            pair = (value, value) if np.ndim(value) == 0 else tuple(value)
            if len(pair) != 2:
                raise ValueError(f"{name} must be a number or [x, y], got {value!r}")
            for axis, c in zip("xy", pair):
                _check(f"{name}.{axis}", float(c), 0.0, 20.0)
            object.__setattr__(self, name, (float(pair[0]), float(pair[1])))
        _check("switch_ramp_s", self.switch_ramp_s, 0.0, 2.0)
        _check("lag_adapt_s", self.lag_adapt_s, 0.0, 30.0)
        _check("lag_max_s", self.lag_max_s, 0.0, 0.5)
        _check("cable_pull_feedback", self.cable_pull_feedback, 0.0, 1.0)
        _check("load_offset_adapt_s", self.load_offset_adapt_s, 0.0, 30.0)


@dataclass(frozen=True)
class VehicleLimits:
    """Output limits of one vehicle, like PX4's MPC_* parameters.

    tilt_max_deg: maximum angle between body z and world z, deg, in [1, 60]. Default 35.
    thrust_min: lowest normalised thrust sent, in [0, 1]. Default 0.08 (keeps the motors
        spinning and the attitude controllable).
    thrust_max: highest normalised thrust sent, in [thrust_min, 1]. Default 0.9 (leaves
        headroom for the attitude loop).
    max_horizontal_accel_m_s2: bound on the norm of the commanded horizontal acceleration,
        m/s^2, in [0.1, 20]. Default 5.0.
    max_vertical_accel_m_s2: bound on ``|a_z|`` commanded, m/s^2, in [0.1, 0.9 g]. Default 4.0.
        Staying below g keeps the force direction ``a + g e3`` pointing up, which keeps roll
        and pitch well defined.
    """

    tilt_max_deg: float = 35.0
    thrust_min: float = 0.08
    thrust_max: float = 0.9
    max_horizontal_accel_m_s2: float = 5.0
    max_vertical_accel_m_s2: float = 4.0

    def __post_init__(self) -> None:
        _check("tilt_max_deg", self.tilt_max_deg, 1.0, 60.0)
        _check("thrust_min", self.thrust_min, 0.0, 1.0)
        _check("thrust_max", self.thrust_max, self.thrust_min, 1.0)
        _check("max_horizontal_accel_m_s2", self.max_horizontal_accel_m_s2, 0.1, 20.0)
        _check("max_vertical_accel_m_s2", self.max_vertical_accel_m_s2, 0.1, 0.9 * GRAVITY_M_S2)


@dataclass(frozen=True)
class ThrustModel:
    """Masses and hover thrust of one vehicle, for eq. 14.

    vehicle_mass_kg: m_Q, kg, in (0, 50]. Default 0.5 (the paper's FPV250).
    load_mass_share_kg: this vehicle's share of the load, m_L / number of vehicles carrying it,
        kg, in [0, 50]. Default 0.022 (the paper's load, one vehicle).
    hover_thrust: normalised thrust that hovers the vehicle *without* load (PX4 MPC_THR_HOVER),
        in [0.05, 0.95]. Default 0.5.
    gravity_m_s2: m/s^2, in [9, 10.5]. Default 9.81.
    """

    vehicle_mass_kg: float = 0.5
    load_mass_share_kg: float = 0.022
    hover_thrust: float = 0.5
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        _check("vehicle_mass_kg", self.vehicle_mass_kg, 1e-6, 50.0)
        _check("load_mass_share_kg", self.load_mass_share_kg, 0.0, 50.0)
        _check("hover_thrust", self.hover_thrust, 0.05, 0.95)
        _check("gravity_m_s2", self.gravity_m_s2, 9.0, 10.5)

    @property
    def total_mass_kg(self) -> float:
        """m_Q + m_L_share, kg: the mass eq. 14 accelerates (paper: m_Q -> m_Q + m_L)."""
        return self.vehicle_mass_kg + self.load_mass_share_kg

    @property
    def max_thrust_n(self) -> float:
        """Thrust at normalised 1.0, N: ``m_Q g / hover_thrust`` (linear thrust model)."""
        return self.vehicle_mass_kg * self.gravity_m_s2 / self.hover_thrust

    @property
    def loaded_hover_thrust(self) -> float:
        """Normalised thrust that hovers vehicle plus load share: ``hover (m_Q + m_L) / m_Q``."""
        return self.total_mass_kg * self.gravity_m_s2 / self.max_thrust_n


# --------------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class VehicleEstimate:
    """Measured state of one vehicle and its cable, world ENU, SI.

    position_m, velocity_m_s: vehicle position (m) and velocity (m/s).
    rho_m: load position relative to this vehicle, ``r_L - r_Q`` (m); about (0, 0, -L) at
        rest. None when unknown (load not tracked): the swing term is then 0.
    rho_rate_m_s: time derivative of rho (m/s); None when unknown.
    Sequences of 3 floats (tuples or numpy arrays).
    """

    position_m: Sequence[float]
    velocity_m_s: Sequence[float]
    rho_m: Optional[Sequence[float]] = None
    rho_rate_m_s: Optional[Sequence[float]] = None


@dataclass(frozen=True)
class VehicleReference:
    """Desired state of one vehicle and its cable, world ENU, SI.

    position_m (m), velocity_m_s (m/s), acceleration_m_s2 (m/s^2, feed-forward a_ref of eq. 13).
    yaw_rad: desired heading, ENU (0 = nose east, pi/2 = nose north), rad.
    rho_m: desired load position relative to the vehicle (m); only x, y are used. Default
        straight below. For several vehicles sharing a load it is the inward cable offset.
    rho_rate_m_s: desired rate of rho (m/s); only x, y are used.
    axis_rad: azimuth of the formation axis the references were built for (rad, ENU), None
        for one vehicle: the load-offset estimate of several vehicles is kept in the
        formation's frame (cables of unequal length hold the load off in that frame, and a
        radial circle turns it).
    rho_hang_m: where the load hangs at rest under the vehicles as they are (m, relative to
        this vehicle, x, y used; None: rho_m): two vehicles apart in height hang it towards
        the higher. Only eq. 16's P reads it, less the share of the load-offset estimate it
        explains (a lasting one is learnt once); all else keeps rho_m. docs/architecture.md.
    """

    position_m: Sequence[float]
    velocity_m_s: Sequence[float] = _ZERO3
    acceleration_m_s2: Sequence[float] = _ZERO3
    yaw_rad: float = 0.0
    rho_m: Sequence[float] = (0.0, 0.0, -1.0)
    rho_rate_m_s: Sequence[float] = _ZERO3
    axis_rad: Optional[float] = None
    rho_hang_m: Optional[Sequence[float]] = None


# --------------------------------------------------------------------------- laws

def position_pid_acceleration(gains: PositionPidGains, position_error_m: Sequence[float],
                              velocity_error_m_s: Sequence[float],
                              error_integral_m_s: Sequence[float],
                              reference_acceleration_m_s2: Sequence[float] = _ZERO3) -> Vec3:
    """Eq. 13: ``-Kp e_p - Ki int(e_p) - Kd e_v + a_ref`` (m/s^2, ENU).

    position_error_m = r_Q - r_Q_des (m); velocity_error_m_s = v_Q - v_Q_des (m/s);
    error_integral_m_s = int(e_p) dt (m s), already clamped by the caller.
    """
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    e, i, v, a = (position_error_m, error_integral_m_s, velocity_error_m_s,
                  reference_acceleration_m_s2)
    return (-kp[0] * e[0] - ki[0] * i[0] - kd[0] * v[0] + a[0],
            -kp[1] * e[1] - ki[1] * i[1] - kd[1] * v[1] + a[1],
            -kp[2] * e[2] - ki[2] * i[2] - kd[2] * v[2] + a[2])


def swing_pd_acceleration(gains: SwingPdGains, rho_error_m: Sequence[float],
                          rho_rate_error_m_s: Sequence[float]) -> Vec3:
    """Eq. 16 with the sign derived: ``+Kp_L e_L + Kd_L e_L'`` on x, y; z = 0 (m/s^2, ENU).

    rho_error_m = rho - rho_des (m); rho_rate_error_m_s = rho_dot - rho_dot_des (m/s).
    The printed ``-Kp_L e_L - Kd_L e_L'`` feeds energy into the swing (tests prove both).
    """
    kp, kd = gains.kp_load, gains.kd_load
    return (kp[0] * rho_error_m[0] + kd[0] * rho_rate_error_m_s[0],
            kp[1] * rho_error_m[1] + kd[1] * rho_rate_error_m_s[1],
            0.0)


@dataclass(frozen=True)
class ThrustAttitude:
    """Result of eq. 14.

    setpoint: the attitude and normalised thrust to send.
    thrust_n: thrust the setpoint asks for, N (after all limits).
    applied_acceleration_m_s2: world acceleration (ENU, m/s^2) the setpoint produces if the
        thrust model is right: ``thrust_n / (m_Q + m_L_share) * body_z - g e3``.
    limited: True if any limit (acceleration, tilt, thrust) changed the request.
    """

    setpoint: AttitudeSetpoint
    thrust_n: float
    applied_acceleration_m_s2: Vec3
    limited: bool


def acceleration_to_attitude(acceleration_m_s2: Sequence[float], yaw_rad: float,
                             model: ThrustModel, limits: VehicleLimits,
                             cable_direction: Optional[Sequence[float]] = None
                             ) -> ThrustAttitude:
    """Eq. 14: desired world acceleration (ENU, z up, m/s^2) and yaw (rad) -> attitude, thrust.

    Body z is put along ``f = a + g e3`` after the limits; roll and pitch are the ZYX angles
    for the given yaw: with ``b = Rz(-yaw) f / |f|``, ``roll = asin(-b_y)``,
    ``pitch = atan2(b_x, b_z)`` (the paper's ``asin(u_x sin psi - u_y cos psi)`` and its pitch).

    Non-finite input is never passed on: a non-finite acceleration component counts as 0 and a
    non-finite yaw as 0 rad, and ``limited`` is set. (The controller screens its inputs before
    calling this, so that path is a last line of defence.)
    """
    g = model.gravity_m_s2
    limited = False
    ax, ay, az = _vec3(acceleration_m_s2)
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        ax, ay, az = (c if math.isfinite(c) else 0.0 for c in (ax, ay, az))
        limited = True
    if not math.isfinite(yaw_rad):
        yaw_rad = 0.0
        limited = True

    # Horizontal acceleration: limit the norm so the direction of the request is kept.
    h = math.hypot(ax, ay)
    if h > limits.max_horizontal_accel_m_s2:
        s = limits.max_horizontal_accel_m_s2 / h
        ax, ay = ax * s, ay * s
        limited = True
    vmax = limits.max_vertical_accel_m_s2
    if abs(az) > vmax:
        az = math.copysign(vmax, az)
        limited = True

    # Force direction; fz >= g - vmax >= 0.1 g > 0, so the tilt is always defined.
    fx, fy, fz = ax, ay, az + g
    pull = _cable_pull(cable_direction, g)
    m_q, m_l = model.vehicle_mass_kg, model.load_mass_share_kg
    m_tot = model.total_mass_kg
    if pull is not None:
        # horizontal force m_Q a + (the cable's expected pull compensated), per unit total mass
        fx = (m_q * ax + m_l * pull[0]) / m_tot
        fy = (m_q * ay + m_l * pull[1]) / m_tot
    h = math.hypot(fx, fy)
    h_max = fz * math.tan(math.radians(limits.tilt_max_deg))
    if h > h_max:
        # Keep the vertical component (altitude first), shrink the horizontal one.
        s = h_max / h
        fx, fy = fx * s, fy * s
        limited = True
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)

    thrust_n = model.total_mass_kg * f_norm
    thrust = thrust_n / model.max_thrust_n
    if thrust < limits.thrust_min or thrust > limits.thrust_max:
        thrust = min(max(thrust, limits.thrust_min), limits.thrust_max)
        thrust_n = thrust * model.max_thrust_n
        limited = True

    ux, uy, uz = fx / f_norm, fy / f_norm, fz / f_norm
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    bx = cy * ux + sy * uy          # along the heading
    by = -sy * ux + cy * uy         # to the left of the heading
    roll = math.asin(max(-1.0, min(1.0, -by)))
    pitch = math.atan2(bx, uz)

    a_per_n = thrust_n / model.total_mass_kg
    applied = (ux * a_per_n, uy * a_per_n, uz * a_per_n - g)
    if pull is not None:
        applied = ((m_tot * applied[0] - m_l * pull[0]) / m_q,
                   (m_tot * applied[1] - m_l * pull[1]) / m_q, applied[2])
    return ThrustAttitude(AttitudeSetpoint(roll, pitch, float(yaw_rad), thrust), thrust_n,
                          applied, limited)


def _cable_pull(cable_direction: Optional[Sequence[float]], g: float
                ) -> Optional[tuple[float, float]]:
    """Horizontal acceleration ``g c_h / c_z`` the load has if the cable hangs along ``c``.

    ``c``: the desired cable direction (rho_des; any length, pointing from the vehicle to the
    load). With the load share's weight carried along ``c`` (tension ``m_L g / -c_z``), the
    cable's horizontal pull on the vehicle is ``-m_L g c_h / c_z``'s opposite. None when ``c``
    is missing, non-finite or not pointing clearly down (then eq. 14 as printed applies).
    """
    if cable_direction is None:
        return None
    cx, cy, cz = _vec3(cable_direction)
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    if not (math.isfinite(n) and n > 0.0) or cz > -0.5 * n:
        return None
    return (g * cx / cz, g * cy / cz)


# --------------------------------------------------------------------------- controller

@dataclass(frozen=True)
class ControlTerms:
    """What one :meth:`LoadController.update` computed, for logs (world ENU, m/s^2).

    position_term_m_s2: a_Q of eq. 13 (including the integral term and a_ref).
    integral_term_m_s2: the part of a_Q from the integrator, ``-Ki int(e_p)``.
    swing_term_m_s2: ``w a_L``, eq. 16 (sign derived) times the switch weight.
    swing_weight: w in [0, 1].
    commanded_m_s2: eq. 17 sum ``a_Q + w a_L`` before limits.
    applied_m_s2: what the setpoint produces after limits (eq. 14 result).
    limited: any limit active. fallback: the safe setpoint was sent (non-finite input).
    """

    position_term_m_s2: Vec3
    integral_term_m_s2: Vec3
    swing_term_m_s2: Vec3
    swing_weight: float
    commanded_m_s2: Vec3
    applied_m_s2: Vec3
    limited: bool
    fallback: bool = False


@dataclass
class LoadController:
    """Eq. 13 + eq. 16 (sign derived) = eq. 17, then eq. 14, for one vehicle.

    Usage: ``sp = ctl.update(dt_s, estimate, reference, swing_control)`` once per tick (50 Hz
    in the paper). ``swing_control=False`` is eq. 13 alone (free swing); switching is
    bumpless: the swing term's weight ramps over ``swing.switch_ramp_s``. The very first
    update after construction or :meth:`reset` takes the flag as it is (no prior command to
    be bumpless against).

    Non-finite inputs (never a NaN out):

    * ``dt_s`` non-finite or negative: ValueError (a caller bug). ``dt_s = 0`` is allowed
      and integrates nothing.
    * vehicle position/velocity or reference position/velocity/acceleration non-finite: the
      safe setpoint is returned, level attitude at the last good yaw (or the reference yaw)
      with the thrust that hovers vehicle plus load share; the integrator and the ramp are
      left as they were; ``fallback_count`` goes up.
    * rho or its rate unknown (None) or non-finite, or a non-finite rho reference: the swing
      term is 0 for that tick (eq. 13 alone).
    * yaw reference non-finite: the last good yaw is held (0 if there was none).
    """

    pid: PositionPidGains = field(default_factory=PositionPidGains)
    swing: SwingPdGains = field(default_factory=SwingPdGains)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    model: ThrustModel = field(default_factory=ThrustModel)

    def __post_init__(self) -> None:
        self.fallback_count = 0
        self.reset()

    def reset(self) -> None:
        """Forget the integrator, the switch ramp and the last outputs (not the counters)."""
        self._integral_m_s: list[float] = [0.0, 0.0, 0.0]
        self._kappa_s = 0.0
        self._offset_m = (0.0, 0.0)      # along / across the formation axis
        self._hang_learnt_m = (0.0, 0.0)  # the part of it that is rho_hang_m - rho_m, same frame
        self._offset_cs = (1.0, 0.0)     # cos, sin of that axis at the last tick
        self._prev_a_ref = None
        self._jerk = (0.0, 0.0)
        self._swing_weight: Optional[float] = None
        self._last_yaw_rad: Optional[float] = None
        self.last_terms: Optional[ControlTerms] = None
        self.last_setpoint: Optional[AttitudeSetpoint] = None

    # -- logging accessors
    @property
    def last_acceleration_m_s2(self) -> Optional[Vec3]:
        """Eq. 17 commanded acceleration of the last tick before limits (ENU, m/s^2)."""
        return None if self.last_terms is None else self.last_terms.commanded_m_s2

    @property
    def last_decomposition_m_s2(self) -> Optional[tuple[Vec3, Vec3]]:
        """``(a_Q, w a_L)`` of the last tick (ENU, m/s^2)."""
        t = self.last_terms
        return None if t is None else (t.position_term_m_s2, t.swing_term_m_s2)

    @property
    def swing_weight(self) -> float:
        """Current weight of the swing term, 0..1."""
        return 0.0 if self._swing_weight is None else self._swing_weight

    @property
    def integral_m_s(self) -> Vec3:
        """Integrated position error ``int(e_p) dt`` (m s), per axis."""
        return tuple(self._integral_m_s)  # type: ignore[return-value]

    # -- the law
    def _advance_weight(self, dt_s: float, swing_control: bool) -> float:
        target = 1.0 if swing_control else 0.0
        w = self._swing_weight
        if w is None or self.swing.switch_ramp_s <= 0.0:
            w = target
        else:
            step = dt_s / self.swing.switch_ramp_s
            w = min(w + step, target) if target > w else max(w - step, target)
        self._swing_weight = w
        return w

    def _fallback(self, reference: VehicleReference) -> AttitudeSetpoint:
        self.fallback_count += 1
        yaw = self._last_yaw_rad
        if yaw is None:
            yaw = float(reference.yaw_rad) if math.isfinite(reference.yaw_rad) else 0.0
        thrust = min(max(self.model.loaded_hover_thrust, self.limits.thrust_min),
                     self.limits.thrust_max)
        sp = AttitudeSetpoint(0.0, 0.0, yaw, thrust)
        hover = (0.0, 0.0, thrust * self.model.max_thrust_n / self.model.total_mass_kg
                 - self.model.gravity_m_s2)
        self.last_terms = ControlTerms(_ZERO3, _ZERO3, _ZERO3, self.swing_weight, _ZERO3,
                                       hover, True, fallback=True)
        self.last_setpoint = sp
        return sp

    def update(self, dt_s: float, estimate: VehicleEstimate, reference: VehicleReference,
               swing_control: bool) -> AttitudeSetpoint:
        """One control tick: returns the ENU/FLU attitude setpoint with thrust in 0..1.

        dt_s: time since the previous tick, s, >= 0 (0.02 at 50 Hz); used by the integrator
        and the switch ramp only.
        """
        dt_s = float(dt_s)
        if not math.isfinite(dt_s) or dt_s < 0.0:
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")

        p, v = _vec3(estimate.position_m), _vec3(estimate.velocity_m_s)
        p_ref, v_ref = _vec3(reference.position_m), _vec3(reference.velocity_m_s)
        a_ref = _vec3(reference.acceleration_m_s2)
        if not _finite(p, v, p_ref, v_ref, a_ref):
            return self._fallback(reference)

        yaw = float(reference.yaw_rad)
        if math.isfinite(yaw):
            self._last_yaw_rad = yaw
        else:
            yaw = self._last_yaw_rad if self._last_yaw_rad is not None else 0.0

        w = self._advance_weight(dt_s, swing_control)

        # Cable lag (air drag on the load): move the references by kappa * v_L, see
        # SwingPdGains.lag_adapt_s. v_L, the load's reference velocity = v_ref + rho_dot_ref.
        rho_ref, rho_dot_ref = _vec3(reference.rho_m), _vec3(reference.rho_rate_m_s)
        refs_ok = _finite(rho_ref, rho_dot_ref)
        v_l_ref = (v_ref[0] + rho_dot_ref[0], v_ref[1] + rho_dot_ref[1])
        jerk = self._jerk_estimate(dt_s, a_ref)
        kap = self._kappa_s if self.swing.lag_adapt_s > 0.0 else 0.0
        if kap > 0.0 and refs_ok:
            sx, sy = kap * v_l_ref[0], kap * v_l_ref[1]          # shift, m
            dx, dy = kap * a_ref[0], kap * a_ref[1]              # its rate (a_Q ~ a_L), m/s
            p_ref = (p_ref[0] + sx, p_ref[1] + sy, p_ref[2])
            v_ref = (v_ref[0] + dx, v_ref[1] + dy, v_ref[2])
            a_ref = (a_ref[0] + kap * jerk[0], a_ref[1] + kap * jerk[1], a_ref[2])
            rho_ref = (rho_ref[0] - sx, rho_ref[1] - sy, rho_ref[2])
            rho_dot_ref = (rho_dot_ref[0] - dx, rho_dot_ref[1] - dy, rho_dot_ref[2])

        # Eq. 16's P against where the load hangs, less what the estimate learnt of it (rho_hang_m)
        hang = self._hang_difference(reference)
        # Load offset at rest (SwingPdGains.load_offset_adapt_s): learnt against the references
        # as given, then both moved by it (the vehicle opposite, rho_des with it).
        if refs_ok and self.swing.load_offset_adapt_s > 0.0:
            axis = reference.axis_rad
            if axis is not None and math.isfinite(axis):
                self._offset_cs = (math.cos(axis), math.sin(axis))
            else:
                self._offset_cs = (1.0, 0.0)
            self._adapt_offset(dt_s, w, estimate, rho_ref, v_l_ref, hang)
            ox, oy = self.load_offset_m
            p_ref = (p_ref[0] - ox, p_ref[1] - oy, p_ref[2])
            rho_ref = (rho_ref[0] + ox, rho_ref[1] + oy, rho_ref[2])
            hx, hy = self._turned(self._hang_learnt_m)
            hang = (hang[0] - hx, hang[1] - hy)

        # Eq. 13 with the integrator as it stands (updated after the output is known).
        e_p = (p[0] - p_ref[0], p[1] - p_ref[1], p[2] - p_ref[2])
        e_v = (v[0] - v_ref[0], v[1] - v_ref[1], v[2] - v_ref[2])
        ki = self.pid.ki
        integ = self._integral_m_s
        i_term = (-ki[0] * integ[0], -ki[1] * integ[1], -ki[2] * integ[2])
        a_q = position_pid_acceleration(self.pid, e_p, e_v, self._integral_m_s, a_ref)

        # Eq. 16 (sign derived), weighted for the bumpless switch.
        a_l: Vec3 = _ZERO3
        if w > 0.0 and estimate.rho_m is not None and estimate.rho_rate_m_s is not None:
            rho, rho_dot = _vec3(estimate.rho_m), _vec3(estimate.rho_rate_m_s)
            if _finite(rho[:2], rho_dot[:2], rho_ref[:2], rho_dot_ref[:2]):
                full = swing_pd_acceleration(
                    self.swing,
                    (rho[0] - rho_ref[0] - hang[0], rho[1] - rho_ref[1] - hang[1], 0.0),
                    (rho_dot[0] - rho_dot_ref[0], rho_dot[1] - rho_dot_ref[1], 0.0))
                a_l = (w * full[0], w * full[1], 0.0)

        # Eq. 17 and eq. 14.
        a_cmd = (a_q[0] + a_l[0], a_q[1] + a_l[1], a_q[2] + a_l[2])
        cable = self._cable_for_pull(w, estimate, rho_ref) if refs_ok else None
        out = acceleration_to_attitude(a_cmd, yaw, self.model, self.limits, cable)

        self._adapt_lag(dt_s, estimate, reference, v_l_ref)
        self._integrate(dt_s, e_p, a_cmd, out.applied_acceleration_m_s2)

        self.last_terms = ControlTerms(a_q, i_term, a_l, w, a_cmd,
                                       out.applied_acceleration_m_s2, out.limited)
        self.last_setpoint = out.setpoint
        return out.setpoint

    @staticmethod
    def _hang_difference(reference: VehicleReference) -> tuple[float, float]:
        """rho_hang_m - rho_m in x, y (m); 0 where not given or not finite."""
        h, given = reference.rho_hang_m, _vec3(reference.rho_m)
        if h is None or not _finite(_vec3(h)[:2], given[:2]):
            return (0.0, 0.0)
        return (float(h[0]) - given[0], float(h[1]) - given[1])

    def _cable_for_pull(self, w: float, estimate: VehicleEstimate, rho_ref: Vec3) -> Vec3:
        """The cable direction eq. 14's pull compensation uses: rho_des moved towards the
        measured rho by ``w * cable_pull_feedback`` while the measured cable is taut."""
        f = w * self.swing.cable_pull_feedback
        if f <= 0.0 or estimate.rho_m is None:
            return rho_ref
        rho = _vec3(estimate.rho_m)
        if not _finite(rho):
            return rho_ref
        n, n_ref = math.hypot(*rho), math.hypot(*rho_ref)
        if not _taut(n, n_ref) or rho[2] > -0.5 * n:
            return rho_ref       # slack (or not seen hanging): no pull to measure
        k = n_ref / n            # the measured direction at the reference's length
        return (rho_ref[0] + f * (k * rho[0] - rho_ref[0]),
                rho_ref[1] + f * (k * rho[1] - rho_ref[1]),
                rho_ref[2] + f * (k * rho[2] - rho_ref[2]))

    def _jerk_estimate(self, dt_s: float, a_ref: Vec3) -> tuple[float, float]:
        """Horizontal jerk of the reference (m/s^3): a_ref differenced, clamped, low-passed.

        Only the cable-lag shift uses it (its acceleration is kappa * jerk); the clamp keeps a
        reference that jumps (a step, a task change) from kicking the command.
        """
        prev = self._prev_a_ref
        self._prev_a_ref = (a_ref[0], a_ref[1])
        if prev is None or dt_s <= 0.0:
            return self._jerk
        cap = _JERK_CAP_M_S3
        raw = [min(max((a_ref[k] - prev[k]) / dt_s, -cap), cap) for k in range(2)]
        f = min(dt_s / _JERK_FILTER_S, 1.0)
        self._jerk = (self._jerk[0] + f * (raw[0] - self._jerk[0]),
                      self._jerk[1] + f * (raw[1] - self._jerk[1]))
        return self._jerk

    def _adapt_lag(self, dt_s: float, estimate: VehicleEstimate, reference: VehicleReference,
                   v_l_ref: tuple[float, float]) -> None:
        """Update kappa (s) from the cable's offset along the load's reference velocity."""
        tau = self.swing.lag_adapt_s
        if tau <= 0.0 or dt_s <= 0.0 or estimate.rho_m is None:
            return
        u2 = v_l_ref[0] ** 2 + v_l_ref[1] ** 2
        if not (u2 >= _LAG_MIN_SPEED_M_S ** 2):     # also False for NaN
            return
        rho, rho_ref = _vec3(estimate.rho_m), _vec3(reference.rho_m)
        if not _finite(rho, rho_ref):
            return
        # the offset against the *unshifted* reference: -(e . v_L) / |v_L|^2 is kappa now
        inst = -((rho[0] - rho_ref[0]) * v_l_ref[0] + (rho[1] - rho_ref[1]) * v_l_ref[1]) / u2
        k = self._kappa_s + min(dt_s / tau, 1.0) * (inst - self._kappa_s)
        self._kappa_s = min(max(k, 0.0), self.swing.lag_max_s)

    def _adapt_offset(self, dt_s: float, w: float, estimate: VehicleEstimate, rho_ref: Vec3,
                      v_l_ref: tuple[float, float], hang: tuple[float, float]) -> None:
        """Update the load-offset estimate (m) while the load rests at a resting reference,
        and through the same filter its share that `hang` (rho_hang_m - rho_m) explains."""
        if dt_s <= 0.0 or w < 1.0 or estimate.rho_m is None or estimate.rho_rate_m_s is None:
            return
        rho, rho_dot = _vec3(estimate.rho_m), _vec3(estimate.rho_rate_m_s)
        v = _vec3(estimate.velocity_m_s)
        if not _finite(rho, rho_dot):
            return
        n_ref = math.hypot(*rho_ref)
        if not _taut(math.hypot(*rho), n_ref):
            return               # slack: the load on the floor, nothing hangs to measure
        ox, oy = self._offset_m
        load_speed = math.hypot(v[0] + rho_dot[0], v[1] + rho_dot[1])
        # At rest, not "near the reference": eq. 16 pushing against the very offset to be
        # learnt holds the vehicles off their references (two vehicles, cables 5 % unequal at
        # L 1.4 m: a metre, out of the geofence), so a gate on the vehicle's position error
        # would never open where the estimate is needed most.
        if not (math.hypot(v_l_ref[0], v_l_ref[1]) <= _OFFSET_REF_SPEED_M_S
                and load_speed <= _OFFSET_LOAD_SPEED_M_S
                and math.hypot(v[0], v[1]) <= _OFFSET_VEHICLE_SPEED_M_S):
            return
        f = min(dt_s / self.swing.load_offset_adapt_s, 1.0)
        lim = max(_OFFSET_MAX_M, _OFFSET_MAX_FRACTION * n_ref)
        # kept along and across the formation axis (the world's x, y for one vehicle)
        c, s = self._offset_cs
        dx, dy = rho[0] - rho_ref[0], rho[1] - rho_ref[1]
        ox += f * (c * dx + s * dy - ox)
        oy += f * (-s * dx + c * dy - oy)
        self._offset_m = (min(max(ox, -lim), lim), min(max(oy, -lim), lim))
        hx, hy = self._hang_learnt_m
        hx += f * (c * hang[0] + s * hang[1] - hx)
        hy += f * (-s * hang[0] + c * hang[1] - hy)
        self._hang_learnt_m = (min(max(hx, -lim), lim), min(max(hy, -lim), lim))

    def _turned(self, along_across: tuple[float, float]) -> tuple[float, float]:
        """(along, across) the formation axis of the last tick -> world (x, y)."""
        (a, b), (c, s) = along_across, self._offset_cs
        return (c * a - s * b, s * a + c * b)

    @property
    def load_offset_m(self) -> tuple[float, float]:
        """Current load-offset estimate, world (x, y), m (see
        SwingPdGains.load_offset_adapt_s): kept in the formation's frame, turned here by the
        axis of the last tick."""
        return self._turned(self._offset_m)

    @property
    def cable_lag_s(self) -> float:
        """Current cable-lag estimate kappa, s (see SwingPdGains.lag_adapt_s)."""
        return self._kappa_s

    def _integrate(self, dt_s: float, e_p: Sequence[float], commanded: Vec3,
                   applied: Vec3) -> None:
        """Conditional integration (anti-windup) plus a clamp on ``|Ki int(e_p)|``.

        On an axis where the limits cut the command (applied != commanded), the integrator
        only moves if that moves the output back towards the feasible side: integrating
        ``e_p`` changes the output by ``-Ki e_p dt``, so it is skipped when that change has the
        sign of ``commanded - applied``.

        Integral separation: x and y are integrated only while the horizontal error
        ``|e_p,xy|`` is within ``PositionPidGains.integral_zone_m`` (held, not reset, outside);
        z always.
        """
        if dt_s <= 0.0:
            return
        lims = self.pid.integral_limit_m_s2
        inside_xy = math.hypot(e_p[0], e_p[1]) <= self.pid.integral_zone_m
        for k in range(3):
            ki = self.pid.ki[k]
            if ki <= 0.0:
                self._integral_m_s[k] = 0.0
                continue
            if k < 2 and not inside_xy:
                continue
            excess = commanded[k] - applied[k]     # > 0: saturated high on this axis
            push = -ki * e_p[k]                    # sign of the output change integration makes
            if abs(excess) > 1e-9 and push * excess > 0.0:
                continue
            bound = lims[k] / ki
            self._integral_m_s[k] = min(max(self._integral_m_s[k] + e_p[k] * dt_s, -bound),
                                        bound)
