"""ENU/FLU <-> NED/FRD: the only module of the project that knows NED/FRD.

Inside the project the world frame is ENU-like (x east, y north, z up) and the body frame is
FLU (x forward, y left, z up). PX4 and MAVLink use world NED (x north, y east, z down) and
body FRD (x forward, y right, z down). Everything that crosses that border goes through here.

Conventions:

* quaternions are ``(w, x, y, z)`` and rotate body vectors into the world frame
  (body-to-world, Hamilton product), as MAVLink's ``q`` fields do;
* Euler angles are intrinsic Z-Y'-X'' (yaw, then pitch, then roll), i.e. ``R = Rz(yaw) Ry(pitch)
  Rx(roll)``; this is how MAVSDK (and MAVLink's ``mavlink_euler_to_quaternion``) builds the
  quaternion of SET_ATTITUDE_TARGET from ``Attitude(roll_deg, pitch_deg, yaw_deg, thrust)``;
* the ZYX functions themselves are frame-agnostic: feed them ENU/FLU angles to get an ENU/FLU
  quaternion, NED/FRD angles to get a NED/FRD quaternion.

Derivation of the mappings (checked numerically through rotation matrices in the tests):

* world: ``p_ned = T p_enu`` with ``T = [[0,1,0],[1,0,0],[0,0,-1]]`` (N = y, E = x, D = -z),
  a rotation of pi about (1, 1, 0)/sqrt(2); ``T = Rz(pi/2) Rx(pi)``;
* body: ``v_frd = B v_flu`` with ``B = diag(1, -1, -1) = Rx(pi)``;
* attitude: ``R_ned = T R_enu B``. With ``Rx(pi) Rz(a) = Rz(-a) Rx(pi)`` and
  ``Rx(pi) Ry(a) = Ry(-a) Rx(pi)`` this gives ``R_ned = Rz(pi/2 - yaw) Ry(-pitch) Rx(roll)``:
  roll unchanged, pitch negated, ``yaw_ned = pi/2 - yaw_enu``;
* quaternion: ``q_ned = q_T * q_enu * q_B`` with ``q_T = (0, 1, 1, 0)/sqrt(2)`` and
  ``q_B = (0, 1, 0, 0)``, which expands to ``[w+z, x+y, x-y, w-z]/sqrt(2)``.

Sign meanings worth remembering (FLU/ENU): positive pitch is nose *down* (rotation about the
left axis turns forward towards -z), positive roll is right wing down, yaw 0 is nose east and
yaw pi/2 nose north. In FRD/NED positive pitch is nose up, positive roll right wing down, yaw 0
nose north, yaw pi/2 nose east.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:  # only for the annotation; control.py does not import frames at run time
    from offboard.core.control import AttitudeSetpoint

__all__ = [
    "enu_to_ned",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_ned_frd_to_enu_flu",
    "euler_zyx_to_quat",
    "quat_to_euler_zyx",
    "quat_to_rotation_matrix",
    "quat_normalize",
    "wrap_pi",
    "euler_enu_flu_to_ned_frd",
    "euler_ned_frd_to_enu_flu",
    "to_mavsdk_attitude",
    "mavsdk_attitude_to_quat_enu_flu",
    "vision_pose_ned_frd",
    "vision_pose_enu_flu",
]

_INV_SQRT2 = 1.0 / math.sqrt(2.0)


# --------------------------------------------------------------------------- vectors

def enu_to_ned(v: Sequence[float]) -> tuple[float, float, float]:
    """World vector ENU (x east, y north, z up) -> NED: ``(y, x, -z)``. Any unit."""
    return (float(v[1]), float(v[0]), -float(v[2]))


def ned_to_enu(v: Sequence[float]) -> tuple[float, float, float]:
    """World vector NED (x north, y east, z down) -> ENU: ``(E, N, -D)``. Any unit.

    The map is its own inverse; the two names exist so the call site says what it means.
    """
    return (float(v[1]), float(v[0]), -float(v[2]))


# --------------------------------------------------------------------------- quaternions

def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi] (rad)."""
    a = math.fmod(float(angle_rad), 2.0 * math.pi)
    if a <= -math.pi:
        a += 2.0 * math.pi
    elif a > math.pi:
        a -= 2.0 * math.pi
    return a


def quat_normalize(q_wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` (q and -q are the same rotation).

    Raises ValueError for a zero-length or non-finite quaternion.
    """
    w, x, y, z = (float(c) for c in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion cannot be normalised: {tuple(q_wxyz)!r}")
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def body_flu_to_frd(v: Sequence[float]) -> tuple[float, float, float]:
    """A body-frame vector (e.g. body rates) from FLU to FRD: B = diag(1, -1, -1), its own
    inverse, so the same map serves FRD -> FLU."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


body_frd_to_flu = body_flu_to_frd


def quat_enu_flu_to_ned_frd(q_wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Attitude quaternion body FLU -> world ENU  into  body FRD -> world NED.

    ``q_ned = [w+z, x+y, x-y, w-z] / sqrt(2)``. Linear: the norm is kept and q, -q map to
    q_ned, -q_ned (the same rotation). No normalisation is done here.
    """
    w, x, y, z = (float(c) for c in q_wxyz)
    return ((w + z) * _INV_SQRT2, (x + y) * _INV_SQRT2, (x - y) * _INV_SQRT2, (w - z) * _INV_SQRT2)


def quat_ned_frd_to_enu_flu(q_wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Attitude quaternion body FRD -> world NED  into  body FLU -> world ENU.

    Exact inverse of :func:`quat_enu_flu_to_ned_frd`: for ``q_ned = (a, b, c, d)``,
    ``q_enu = [a+d, b+c, b-c, a-d] / sqrt(2)``.
    """
    a, b, c, d = (float(v) for v in q_wxyz)
    return ((a + d) * _INV_SQRT2, (b + c) * _INV_SQRT2, (b - c) * _INV_SQRT2, (a - d) * _INV_SQRT2)


def euler_zyx_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float
                      ) -> tuple[float, float, float, float]:
    """ZYX Euler (rad) -> unit quaternion ``(w, x, y, z)`` of ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Frame-agnostic; identical to MAVSDK's ``to_quaternion_from_euler_angle`` (after degrees to
    radians) and to pymavlink's ``Quaternion([roll, pitch, yaw])``.
    """
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


# cos(pitch) under which quat_to_euler_zyx takes yaw from the lock's combination: where the
# combination's error (cos^2) meets the split's (eps / cos), eps^(1/3)
NEAR_LOCK_COS = 6e-6


def quat_to_euler_zyx(q_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """Quaternion ``(w, x, y, z)`` (normalised here) -> ZYX Euler ``(roll, pitch, yaw)`` in rad.

    Ranges: roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2]. At pitch = +-pi/2 (gimbal lock)
    only yaw -+ roll is defined; roll is then reported as 0 and yaw carries the rest, so the
    rotation is still right.
    Raises ValueError for a zero or non-finite quaternion.
    """
    w, x, y, z = quat_normalize(q_wxyz)
    sinp = 2.0 * (w * y - z * x)                      # -R[2][0]
    r00, r10 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z)
    cosp = math.hypot(r00, r10)
    # atan2, not asin: asin is ill-conditioned near +-1 (pitch off by sqrt of the rounding)
    pitch = math.atan2(sinp, cosp)
    # Near gimbal lock only yaw -+ roll is well defined: it comes from R[0][1], R[1][1] (error
    # of order cos(pitch)^2), the split from roll's atan2 (error of order eps / cos(pitch)),
    # so that the rotation stays right to ~1e-10 (taking roll = 0 from cos(pitch) < 1.4e-6
    # was off by cos(pitch) itself: 1.2e-7 in the matrix, found by hypothesis). At the lock
    # itself roll is reported as 0.
    if cosp < NEAR_LOCK_COS:
        roll = 0.0 if cosp < 1e-12 else math.atan2(2.0 * (w * x + y * z),
                                                   1.0 - 2.0 * (x * x + y * y))
        r01, r11 = 2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z)
        if sinp > 0.0:    # R01 = sin(roll - yaw), R11 = cos(roll - yaw)
            yaw = roll - math.atan2(r01, r11)
        else:             # R01 = -sin(roll + yaw), R11 = cos(roll + yaw)
            yaw = math.atan2(-r01, r11) - roll
    else:
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        yaw = math.atan2(r10, r00)
    return (wrap_pi(roll), pitch, wrap_pi(yaw))


def quat_to_rotation_matrix(q_wxyz: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """Rotation matrix (3x3, row-major tuples) of the quaternion, normalised first.

    For a body-to-world quaternion, column j is body axis j expressed in the world frame, e.g.
    ``[r[0][2], r[1][2], r[2][2]]`` is the body z axis (the thrust direction in FLU) in world.
    """
    w, x, y, z = quat_normalize(q_wxyz)
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


# --------------------------------------------------------------------------- Euler angles

def euler_enu_flu_to_ned_frd(roll_rad: float, pitch_rad: float, yaw_rad: float
                             ) -> tuple[float, float, float]:
    """ZYX Euler ENU/FLU -> NED/FRD (rad): roll same, pitch negated, yaw_ned = pi/2 - yaw_enu.

    Yaw is wrapped to (-pi, pi]; roll and pitch are passed through otherwise untouched.
    """
    return (float(roll_rad), -float(pitch_rad), wrap_pi(0.5 * math.pi - float(yaw_rad)))


def euler_ned_frd_to_enu_flu(roll_rad: float, pitch_rad: float, yaw_rad: float
                             ) -> tuple[float, float, float]:
    """ZYX Euler NED/FRD -> ENU/FLU (rad): roll same, pitch negated, yaw_enu = pi/2 - yaw_ned.

    Yaw is wrapped to (-pi, pi]. The mapping is its own inverse.
    """
    return (float(roll_rad), -float(pitch_rad), wrap_pi(0.5 * math.pi - float(yaw_rad)))


# --------------------------------------------------------------------------- MAVSDK edge

def to_mavsdk_attitude(sp: "AttitudeSetpoint") -> tuple[float, float, float, float]:
    """ENU/FLU :class:`offboard.core.control.AttitudeSetpoint` -> MAVSDK ``Attitude`` arguments.

    Returns ``(roll_deg, pitch_deg, yaw_deg, thrust)`` in NED/FRD degrees, yaw in (-180, 180],
    thrust 0..1 unchanged, ready for ``Offboard.set_attitude(Attitude(*result))``.

    MAVSDK neither clamps nor checks (NaN and 1.5 go out as they are), so this edge does:
    it raises ValueError for a non-finite angle or thrust, or a thrust outside [0, 1]. The
    controller never produces those; an exception here means a bug upstream, and the caller
    (the runner) must not send anything for that tick.
    """
    vals = (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust)
    if not all(math.isfinite(float(v)) for v in vals):
        raise ValueError(f"non-finite attitude setpoint: {sp!r}")
    if not 0.0 <= float(sp.thrust) <= 1.0:
        raise ValueError(f"thrust outside [0, 1]: {sp.thrust!r}")
    roll, pitch, yaw = euler_enu_flu_to_ned_frd(sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
    return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(sp.thrust))


def mavsdk_attitude_to_quat_enu_flu(roll_deg: float, pitch_deg: float, yaw_deg: float
                                    ) -> tuple[float, float, float, float]:
    """What a plant receiving MAVSDK's SET_ATTITUDE_TARGET must use as its ENU/FLU target.

    MAVSDK turns ``Attitude(roll_deg, pitch_deg, yaw_deg, ...)`` (NED/FRD) into the ZYX
    quaternion ``q_ned`` it puts on the wire; this returns the same rotation as a body FLU ->
    world ENU quaternion ``(w, x, y, z)``, normalised with ``w >= 0``. A plant that gets the raw
    ``q`` field of the message should call :func:`quat_ned_frd_to_enu_flu` on it instead.
    """
    q_ned = euler_zyx_to_quat(math.radians(roll_deg), math.radians(pitch_deg),
                              math.radians(yaw_deg))
    return quat_normalize(quat_ned_frd_to_enu_flu(q_ned))


def vision_pose_ned_frd(position_enu_m: Sequence[float], q_wxyz_enu_flu: Sequence[float]
                        ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A mocap pose (world ENU, body FLU -> ENU quaternion) as VISION_POSITION_ESTIMATE wants
    it: ``((north, east, down) m, (roll, pitch, yaw) rad)``, NED/FRD ZYX Euler of the body.

    The mocap world's x axis is taken as east (so its y is north): PX4 reads the message as a
    NED pose, and EKF2 then holds its heading to the mocap's yaw. Raises ValueError for a zero
    or non-finite quaternion.
    """
    return enu_to_ned(position_enu_m), quat_to_euler_zyx(quat_enu_flu_to_ned_frd(q_wxyz_enu_flu))


def vision_pose_enu_flu(position_ned_m: Sequence[float], roll_rad: float, pitch_rad: float,
                        yaw_rad: float) -> tuple[tuple[float, float, float],
                                                 tuple[float, float, float, float]]:
    """The inverse of :func:`vision_pose_ned_frd`: a VISION_POSITION_ESTIMATE's NED position
    and NED/FRD Euler angles -> (ENU position m, body FLU -> ENU quaternion)."""
    q_ned = euler_zyx_to_quat(roll_rad, pitch_rad, yaw_rad)
    return ned_to_enu(position_ned_m), quat_normalize(quat_ned_frd_to_enu_flu(q_ned))
