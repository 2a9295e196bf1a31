"""What the plant's MAVLink rooms share: PX4's mode numbers, message bits and small helpers.

Pure. `mavlink_protocol.VehicleProtocol` is built from `mavlink_params` (the parameter
store), `mavlink_commands` (COMMAND_LONG/INT) and `mavlink_telemetry` (what the vehicle
streams); each takes these constants from here.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Optional, Protocol, Sequence

from pymavlink.dialects.v20 import common as mavlink


COMPID = 1  # MAV_COMP_ID_AUTOPILOT1

# PX4 custom modes (FACTS.md section 3): custom_mode = main << 16 | sub << 24.
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6

MODE_HOLD = (PX4_MAIN_AUTO, PX4_AUTO_LOITER)
MODE_LAND = (PX4_MAIN_AUTO, PX4_AUTO_LAND)
MODE_OFFBOARD = (PX4_MAIN_OFFBOARD, 0)
MODE_NAMES = {MODE_HOLD: "AUTO.LOITER", MODE_LAND: "AUTO.LAND", MODE_OFFBOARD: "OFFBOARD"}

_MAIN_NAMES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
               7: "STABILIZED"}
_AUTO_NAMES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 (main, sub) mode."""
    return (main << 16) | (sub << 24)


def mode_name(main: int, sub: int = 0) -> str:
    name = _MAIN_NAMES.get(main, f"MAIN{main}")
    if main == PX4_MAIN_AUTO:
        name += "." + _AUTO_NAMES.get(sub, f"SUB{sub}")
    return name


# ATTITUDE_TARGET_TYPEMASK bits; THRUST_BODY_SET (32) is newer than pymavlink 2.4.50's common.
_TM_ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
_TM_THROTTLE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
_TM_THRUST_BODY_SET = 32
# SET_ATTITUDE_TARGET wire payload: the base fields (39 bytes) then the thrust_body[3]
# extension, which pymavlink 2.4.50 does not decode: read it from the raw frame.
_SAT_BASE_LEN = 39
_THRUST_BODY = struct.Struct("<3f")

_FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force, as PX4

_SEV_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
_SEV_WARNING = mavlink.MAV_SEVERITY_WARNING
_SEV_INFO = mavlink.MAV_SEVERITY_INFO

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_AHRS)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK  # 0x10000000: MAVSDK's is_armable
_VISION = mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION  # MAVSDK's is_local_position_ok

_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
_PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "1.15.0 release", as PX4 encodes it

_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
_DENIED = mavlink.MAV_RESULT_DENIED
_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
_FAILED = mavlink.MAV_RESULT_FAILED

# What PX4's EKF2 fuses of ODOMETRY (mavlink_receiver.cpp, measured in SITL): frames NED
# (LOCAL_NED, LOCAL_ENU) always, FRD (LOCAL_FRD, LOCAL_FLU) only with a magnetometer (the
# yaw is not aligned to north: without one the heading never is); estimator types UNKNOWN,
# NAIVE, VISION, VIO (MOCAP goes to a topic EKF2 never reads)
_VISION_FRAMES_NED = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU)
_VISION_FRAMES_FRD = (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_LOCAL_FLU)
_VISION_ESTIMATORS = (mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
                      mavlink.MAV_ESTIMATOR_TYPE_VISION, mavlink.MAV_ESTIMATOR_TYPE_VIO)
_COV_DIAGONAL = (0, 6, 11, 15, 18, 20)  # upper-triangular 6x6, row-major


class VehicleStateLike(Protocol):
    """What the protocol reads of `sitl_plant.model.VehicleState` (ENU/FLU, SI)."""

    position_m: Sequence[float]
    velocity_m_s: Sequence[float]
    q_wxyz: Sequence[float]
    omega_rad_s: Sequence[float]
    on_ground: bool


# ---------------------------------------------------------------------------------- helpers
def _thrust_body(msg: Any) -> tuple[float, float, float]:
    """thrust_body[3] of a SET_ATTITUDE_TARGET from its raw frame (zeros when absent)."""
    buf = bytes(getattr(msg, "_msgbuf", b"") or b"")
    if len(buf) < 10 or buf[0] != mavlink.PROTOCOL_MARKER_V2:
        return (0.0, 0.0, 0.0)
    payload = buf[10:10 + buf[1]]
    ext = payload[_SAT_BASE_LEN:_SAT_BASE_LEN + _THRUST_BODY.size]
    ext = ext + bytes(_THRUST_BODY.size - len(ext))  # MAVLink 2 trims trailing zeros
    return _THRUST_BODY.unpack(ext)


def _covariance_problem(cov: Sequence[float]) -> Optional[str]:
    """None if a 21-entry pose covariance is usable: unknown (first entry NaN, as MAVLink
    says) or finite with a non-negative diagonal."""
    cov = [float(c) for c in cov]
    if len(cov) != 21:
        return f"covariance has {len(cov)} entries"
    if math.isnan(cov[0]):
        return None
    if not all(math.isfinite(c) for c in cov):
        return "non-finite covariance"
    if any(cov[i] < 0.0 for i in _COV_DIAGONAL):
        return "negative covariance diagonal"
    return None


def _param_name(param_id: Any) -> str:
    if isinstance(param_id, (bytes, bytearray)):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).split("\x00", 1)[0]


def _tilt_rad(q_wxyz: Sequence[float]) -> float:
    """Angle between body z and world z, rad."""
    w, x, y, z = (float(c) for c in q_wxyz)
    n2 = w * w + x * x + y * y + z * z
    if not math.isfinite(n2) or n2 <= 0.0:
        return math.pi
    cos_tilt = 1.0 - 2.0 * (x * x + y * y) / n2
    return math.acos(max(-1.0, min(1.0, cos_tilt)))



def _finite(v: Sequence[float]) -> tuple[float, ...]:
    """NaN/inf never go out on the wire: they become 0 (the model should never make them)."""
    return tuple(float(c) if math.isfinite(c) else 0.0 for c in v)


DEFAULT_RATES_HZ: dict[int, float] = {
    # PX4's "onboard" MAVLink profile, roughly (mavlink_main.cpp).
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
