"""One vehicle's PX4-like MAVLink 2 behaviour, without sockets or clock (pure).

`VehicleProtocol` takes (time, datagram or message, true vehicle state) and returns the
MAVLink messages to send; `update(time, state)` runs the timers (telemetry, heartbeat,
offboard-loss failsafe, land detector, auto-disarm) and the plant's own navigator for Hold and
Land. `target` is what the model's inner loop should get now. The socket part
(`mavlink_vehicle.py`) only moves bytes.

What a PX4-like vehicle must do for MAVSDK is in FACTS.md sections 2 and 3; the choices made
where PX4 has more states than this plant are said where they are made. Time is the plant
clock in seconds (any origin, monotonic). World ENU / body FLU inside; NED / FRD only on the
wire, through `offboard.core.frames`.
"""

from __future__ import annotations

import logging
import math
import struct
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Protocol, Sequence

from pymavlink.dialects.v20 import common as mavlink

from offboard.core.frames import (body_flu_to_frd, enu_to_ned, quat_enu_flu_to_ned_frd,
                             quat_ned_frd_to_enu_flu, quat_to_euler_zyx)
from sitl_plant.px4_modes import NavController, yaw_of

log = logging.getLogger(__name__)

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

_VISION_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD)
_VISION_ESTIMATORS = (mavlink.MAV_ESTIMATOR_TYPE_VISION, mavlink.MAV_ESTIMATOR_TYPE_VIO,
                      mavlink.MAV_ESTIMATOR_TYPE_MOCAP)
_COV_DIAGONAL = (0, 6, 11, 15, 18, 20)  # upper-triangular 6x6, row-major


class VehicleStateLike(Protocol):
    """What the protocol reads of `sitl_plant.model.VehicleState` (ENU/FLU, SI)."""

    position_m: Sequence[float]
    velocity_m_s: Sequence[float]
    q_wxyz: Sequence[float]
    omega_rad_s: Sequence[float]
    on_ground: bool


# ---------------------------------------------------------------------------------- params
@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: name (<= 16 chars), default, int32 or float, accepted range."""

    name: str
    default: float
    is_int: bool
    minimum: float
    maximum: float
    doc: str
    read_only: bool = False


PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MPC_THR_HOVER", 0.5, False, 0.1, 0.8,
              "hover thrust of the vehicle without load, normalised (navigator feed-forward)"),
    ParamSpec("COM_OF_LOSS_T", 1.0, False, 0.0, 60.0, "offboard loss timeout, s"),
    ParamSpec("COM_OBL_RC_ACT", 4, True, 0, 7,
              "offboard loss action: 0,1,2,5 Hold; 3,4 Land; 6,7 disarm (no RC, no RTL here)"),
    ParamSpec("EKF2_EV_CTRL", 0, True, 0, 15,
              "vision fusion mask; non-zero: OFFBOARD needs 1 s of vision pose first"),
    ParamSpec("COM_DISARM_LAND", 2.0, False, -1.0, 20.0,
              "auto-disarm after landing, s (< 0 disables)"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, False, -1.0, 60.0,
              "auto-disarm when armed on the ground without take-off, s (< 0 disables)"),
    ParamSpec("MPC_LAND_SPEED", 0.7, False, 0.2, 3.0, "AUTO.LAND descent speed, m/s"),
    ParamSpec("MAV_SYS_ID", 1, True, 1, 250, "MAVLink system id (read only here)", True),
)
_SPEC_BY_NAME = {s.name: s for s in PARAM_SPECS}


def _int_to_bytewise_float(value: int) -> float:
    """PX4's bytewise encoding: the int32's bits carried in PARAM_VALUE.param_value."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _bytewise_float_to_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


class ParamStore:
    """The vehicle's parameters: values keyed by name, in the `PARAM_SPECS` order."""

    def __init__(self, overrides: Optional[dict[str, float]] = None, sysid: int = 1):
        self._values: dict[str, float] = {s.name: s.default for s in PARAM_SPECS}
        self._values["MAV_SYS_ID"] = sysid
        for name, value in (overrides or {}).items():
            if name not in _SPEC_BY_NAME:
                raise ValueError(f"unknown parameter {name!r}; known: {', '.join(_SPEC_BY_NAME)}")
            ok, why = self.set(name, value, force=True)
            if not ok:
                raise ValueError(f"{name}={value!r}: {why}")

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def names(self) -> list[str]:
        return [s.name for s in PARAM_SPECS]

    def set(self, name: str, value: float, force: bool = False) -> tuple[bool, str]:
        """Set a value (range checked). Returns (accepted, reason)."""
        spec = _SPEC_BY_NAME.get(name)
        if spec is None:
            return False, "unknown parameter"
        if spec.read_only and not force:
            return False, "read only"
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False, "not a number"
        if not math.isfinite(v):
            return False, "not finite"
        if spec.is_int:
            if v != int(v):
                return False, "not an integer"
            v = int(v)
        if not spec.minimum <= v <= spec.maximum:
            return False, f"outside [{spec.minimum:g}, {spec.maximum:g}]"
        self._values[name] = v
        return True, ""

    def wire(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as PX4 puts them on the wire."""
        spec = _SPEC_BY_NAME[name]
        v = self._values[name]
        if spec.is_int:
            return _int_to_bytewise_float(int(v)), mavlink.MAV_PARAM_TYPE_INT32
        return float(v), mavlink.MAV_PARAM_TYPE_REAL32

    def decode_set(self, name: str, param_value: float, param_type: int) -> float:
        """The value a PARAM_SET means. Int32 is decoded bytewise (PX4); a client that sent
        the C-cast float of an int instead (some GCSs) is understood too when the bytewise
        reading is out of range and the float is a whole number."""
        spec = _SPEC_BY_NAME.get(name)
        if spec is None or not spec.is_int:
            return param_value
        if param_type in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64):
            return param_value
        as_int = _bytewise_float_to_int(param_value)
        if spec.minimum <= as_int <= spec.maximum:
            return as_int
        if math.isfinite(param_value) and param_value == int(param_value):
            return param_value
        return as_int


# ---------------------------------------------------------------------------------- config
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


@dataclass(frozen=True)
class ProtocolConfig:
    """Choices of the plant's PX4 stand-in. Times in s, angles in rad.

    level_tilt_max_rad: arming is refused above this tilt (PX4 refuses when not level).
    setpoint_flowing_s: OFFBOARD is accepted when the last valid setpoint is younger than this
        (PX4 wants a stream of 2 Hz or more before switching: 0.5 s).
    vision_required_s: with EKF2_EV_CTRL != 0, OFFBOARD needs vision pose flowing this long.
    vision_gap_max_s: a gap longer than this restarts the vision stream.
    land_detect_s: on the ground this long = landed (PX4's land detector hysteresis).
    nav_rate_hz: rate of the Hold/Land navigator, Hz.
    rates_hz: default telemetry rates by MAVLink message id (SET_MESSAGE_INTERVAL changes them).
    params: PX4 parameter overrides by name.
    home_lat_deg, home_lon_deg, home_alt_m: geodetic position of the world origin (PX4 SITL's).
    battery_drain_pct_s: battery remaining falls this fast while armed, %/s (flat, no model).
    vision_log_len: recent vision samples kept for inspection.
    """

    level_tilt_max_rad: float = math.radians(10.0)
    setpoint_flowing_s: float = 0.5
    vision_required_s: float = 1.0
    vision_gap_max_s: float = 0.5
    land_detect_s: float = 0.25
    nav_rate_hz: float = 100.0
    rates_hz: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    params: dict[str, float] = field(default_factory=dict)
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    battery_drain_pct_s: float = 0.1
    vision_log_len: int = 200


COUNTER_NAMES = (
    "datagrams", "messages", "bad_crc", "garbage", "truncated", "unknown_msg", "other_target",
    "ignored", "handler_errors", "setpoints", "setpoint_nan", "setpoint_bad_q",
    "setpoint_unsupported", "thrust_clamped", "vision_ok", "vision_rejected", "commands",
    "commands_unsupported", "param_unknown",
)


@dataclass
class VisionRecord:
    """Vision pose received by one vehicle: accepted samples and why others were refused.

    last_samples: (t_s, kind, (src_sysid, src_compid), position_ned_m, error_m) with error_m
        the distance to the true position when it arrived (None without a state).
    """

    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    sources: dict[str, int] = field(default_factory=dict)
    stream_start_t_s: Optional[float] = None
    last_t_s: Optional[float] = None
    max_error_m: float = 0.0
    last_error_m: Optional[float] = None
    last_samples: deque = field(default_factory=lambda: deque(maxlen=200))


# ---------------------------------------------------------------------------------- protocol
class VehicleProtocol:
    """PX4-like MAVLink behaviour of vehicle `index` (sysid index + 1, compid 1).

    Inputs: `handle_datagram(t_s, data, state)` / `handle(t_s, msg, state)` for what arrives,
    `update(t_s, state)` at least every few ms. All return lists of pymavlink messages to
    send; `pack(msg)` turns one into MAVLink 2 bytes with this vehicle's ids and sequence.
    Output to the model: `target` = (q_wxyz body FLU -> ENU, thrust 0..1).
    """

    def __init__(self, index: int, config: ProtocolConfig = ProtocolConfig(),
                 name: Optional[str] = None):
        self.index = int(index)
        self.sysid = self.index + 1
        self.name = name or f"vehicle{self.sysid}"
        self.config = config
        self.params = ParamStore(config.params, sysid=self.sysid)
        self._encoder = mavlink.MAVLink(None, self.sysid, COMPID)
        self._parser = self._new_parser()
        self.counters: dict[str, int] = {k: 0 for k in COUNTER_NAMES}
        # flight state
        self.armed = False
        self.mode: tuple[int, int] = MODE_HOLD
        self.failsafe: Optional[str] = None  # latched reason until a mode change or restart
        self.landed = True
        self._took_off = False
        self._ground_since: Optional[float] = None
        self._armed_t: Optional[float] = None
        self._landed_t: Optional[float] = None
        self._home_enu: Optional[tuple[float, float, float]] = None
        self._hold_pos: Optional[tuple[float, float, float]] = None
        self._hold_yaw = 0.0
        self._battery_pct = 100.0
        self._batt_t: Optional[float] = None
        self._pending: list = []  # messages raised by events, sent with the next update
        # offboard setpoints
        self._sp: Optional[tuple[tuple[float, float, float, float], float]] = None
        self._last_sp_t: Optional[float] = None
        self.last_setpoint_stamp_ms: Optional[int] = None
        self.target: tuple[tuple[float, float, float, float], float] = ((1.0, 0.0, 0.0, 0.0), 0.0)
        # navigator
        self._nav = NavController(hover_thrust=self.params["MPC_THR_HOVER"])
        self._last_nav_t: Optional[float] = None
        # vision
        self.vision = VisionRecord(last_samples=deque(maxlen=config.vision_log_len))
        # telemetry schedule: msgid -> [interval_s or None, next_t]
        self._streams: dict[int, list] = {}
        for msgid, hz in config.rates_hz.items():
            self._streams[msgid] = [1.0 / hz if hz > 0 else None, 0.0]
        self._last_hb_key: Optional[tuple[int, int, int]] = None
        self._last_t = 0.0
        self._events: deque = deque(maxlen=100)  # (t_s, text) of mode/arm changes, for status
        self._new_events: list = []
        self.peers: dict[tuple[int, int], float] = {}  # (sysid, compid) -> last heard t_s

    # ----------------------------------------------------------------- bytes
    @staticmethod
    def _new_parser() -> Any:
        p = mavlink.MAVLink(None)
        p.robust_parsing = True  # bad frames come back as BAD_DATA instead of raising
        return p

    def pack(self, msg: Any) -> bytes:
        """MAVLink 2 frame of `msg` from (sysid, 1), next sequence number."""
        buf = msg.pack(self._encoder)
        self._encoder.seq = (self._encoder.seq + 1) % 256
        return buf

    def handle_datagram(self, t_s: float, data: bytes, state: Optional[VehicleStateLike] = None
                        ) -> list:
        """Parse one UDP datagram (any number of frames) and handle each message.

        Garbage, bad CRCs, unknown ids and truncated frames are counted, never raised.
        """
        self.counters["datagrams"] += 1
        out: list = []
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # robust parsing should not raise; be sure anyway
            self.counters["garbage"] += 1
            self._parser = self._new_parser()
            return out
        for msg in msgs:
            out.extend(self.handle(t_s, msg, state))
        # A UDP datagram carries whole frames: bytes left over are a truncated frame, and
        # must not glue onto the next datagram.
        if self._parser.buf_len() > 0:
            self.counters["truncated"] += 1
            self._parser = self._new_parser()
        return out

    # ----------------------------------------------------------------- messages
    def handle(self, t_s: float, msg: Any, state: Optional[VehicleStateLike] = None) -> list:
        """Handle one decoded message; returns the replies."""
        self._last_t = t_s
        if isinstance(msg, mavlink.MAVLink_bad_data):
            reason = str(getattr(msg, "reason", ""))
            self.counters["bad_crc" if "CRC" in reason else "garbage"] += 1
            return []
        if isinstance(msg, mavlink.MAVLink_unknown):
            self.counters["unknown_msg"] += 1
            return []
        self.counters["messages"] += 1
        tsys = getattr(msg, "target_system", 0)
        if tsys not in (0, self.sysid):
            self.counters["other_target"] += 1
            return []
        tcomp = getattr(msg, "target_component", 0)
        if tcomp not in (0, COMPID) and msg.get_msgId() != mavlink.MAVLINK_MSG_ID_PING:
            self.counters["other_target"] += 1
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src not in self.peers and len(self.peers) >= 32:  # bounded, whatever is sent
            del self.peers[min(self.peers, key=self.peers.get)]
        self.peers[src] = t_s
        handler = self._HANDLERS.get(msg.get_msgId())
        if handler is None:
            self.counters["ignored"] += 1
            return []
        try:
            return handler(self, t_s, msg, state)
        except Exception:  # a bad message must never take the vehicle down
            self.counters["handler_errors"] += 1
            log.exception("vehicle %d: error handling %s", self.sysid, msg.get_type())
            return []

    def _on_heartbeat(self, t_s, msg, state) -> list:
        return []

    def _on_ping(self, t_s, msg, state) -> list:
        if msg.target_system != 0:  # a reply to someone's ping, not a request
            return []
        return [mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                             msg.get_srcComponent())]

    def _on_timesync(self, t_s, msg, state) -> list:
        if msg.tc1 != 0:
            return []
        return [mavlink.MAVLink_timesync_message(int(t_s * 1e9), msg.ts1)]

    def _on_set_attitude_target(self, t_s, msg, state) -> list:
        self.counters["setpoints"] += 1
        mask = int(msg.type_mask)
        if mask & _TM_ATTITUDE_IGNORE:  # body-rate control: not what this plant flies
            self.counters["setpoint_unsupported"] += 1
            return []
        q = [float(c) for c in msg.q]
        if not all(math.isfinite(c) for c in q):
            self.counters["setpoint_nan"] += 1
            return []
        norm = math.sqrt(sum(c * c for c in q))
        if not 0.5 < norm < 1.5:  # MAVSDK sends unit quaternions; far off is a broken sender
            self.counters["setpoint_bad_q"] += 1
            return []
        q = [c / norm for c in q]
        if mask & _TM_THRUST_BODY_SET:
            thrust = -_thrust_body(msg)[2]  # body FRD z, negative is up, as PX4 reads it
        elif mask & _TM_THROTTLE_IGNORE:
            thrust = self._sp[1] if self._sp is not None else 0.0
        else:
            thrust = float(msg.thrust)
        if not math.isfinite(thrust):
            self.counters["setpoint_nan"] += 1
            return []
        if thrust < 0.0 or thrust > 1.0:
            self.counters["thrust_clamped"] += 1
            thrust = min(max(thrust, 0.0), 1.0)
        q_enu = quat_ned_frd_to_enu_flu(q)
        self._sp = (q_enu, thrust)
        self._last_sp_t = t_s
        self.last_setpoint_stamp_ms = int(msg.time_boot_ms)  # the sender's, for latency probes
        if self.armed and self.mode == MODE_OFFBOARD:
            self.target = self._sp
        return []

    def _on_vision_position_estimate(self, t_s, msg, state) -> list:
        pos = (float(msg.x), float(msg.y), float(msg.z))
        ang = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        why = None
        if not all(math.isfinite(c) for c in pos + ang):
            why = "non-finite pose"
        else:
            why = _covariance_problem(msg.covariance)
        return self._record_vision(t_s, msg, state, "VISION_POSITION_ESTIMATE", pos, why)

    def _on_odometry(self, t_s, msg, state) -> list:
        pos = (float(msg.x), float(msg.y), float(msg.z))
        why = None
        if int(msg.frame_id) not in _VISION_FRAMES:
            why = f"frame {int(msg.frame_id)} (want LOCAL_NED or LOCAL_FRD)"
        elif int(msg.estimator_type) not in _VISION_ESTIMATORS:
            why = f"estimator type {int(msg.estimator_type)} (want VISION, VIO or MOCAP)"
        elif not all(math.isfinite(c) for c in pos):
            why = "non-finite position"
        else:
            q = [float(c) for c in msg.q]
            if not all(math.isfinite(c) for c in q) or not 0.5 < math.sqrt(sum(c * c for c in q)) < 1.5:
                why = "bad quaternion"
            else:
                why = _covariance_problem(msg.pose_covariance)
        return self._record_vision(t_s, msg, state, "ODOMETRY", pos, why)

    def _record_vision(self, t_s, msg, state, kind, pos_ned, why) -> list:
        vr = self.vision
        if why is not None:
            self.counters["vision_rejected"] += 1
            vr.rejected[why] = vr.rejected.get(why, 0) + 1
            return []
        self.counters["vision_ok"] += 1
        vr.accepted += 1
        src = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        vr.sources[src] = vr.sources.get(src, 0) + 1
        if vr.last_t_s is None or t_s - vr.last_t_s > self.config.vision_gap_max_s:
            vr.stream_start_t_s = t_s
        vr.last_t_s = t_s
        err = None
        if state is not None:
            err = math.dist(pos_ned, enu_to_ned(state.position_m))
            vr.max_error_m = max(vr.max_error_m, err)
            vr.last_error_m = err
        vr.last_samples.append((t_s, kind, (msg.get_srcSystem(), msg.get_srcComponent()),
                                pos_ned, err))
        return []

    def _on_param_request_read(self, t_s, msg, state) -> list:
        names = self.params.names
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self.counters["param_unknown"] += 1
                return []
            name = names[msg.param_index]
        else:
            name = _param_name(msg.param_id)
            if name not in names:  # PX4 stays silent; MAVSDK times out (FACTS.md section 3)
                self.counters["param_unknown"] += 1
                return []
        return [self._param_value(name)]

    def _on_param_request_list(self, t_s, msg, state) -> list:
        return [self._param_value(n) for n in self.params.names]

    def _on_param_set(self, t_s, msg, state) -> list:
        name = _param_name(msg.param_id)
        if name not in self.params.names:
            self.counters["param_unknown"] += 1
            return []
        value = self.params.decode_set(name, float(msg.param_value), int(msg.param_type))
        ok, why = self.params.set(name, value)
        out = []
        if ok:
            log.info("vehicle %d: %s = %s", self.sysid, name, self.params[name])
            self._param_changed(name)
        else:
            out.append(self._statustext(_SEV_WARNING, f"param {name} not set: {why}"))
        out.append(self._param_value(name))  # the value in force, as PX4 answers
        return out

    def _param_changed(self, name: str) -> None:
        if name == "MPC_THR_HOVER":
            self._nav.hover_thrust = self.params["MPC_THR_HOVER"]

    def _param_value(self, name: str) -> Any:
        value, ptype = self.params.wire(name)
        names = self.params.names
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), value, ptype,
                                                   len(names), names.index(name))

    # ----------------------------------------------------------------- commands
    def _on_command_long(self, t_s, msg, state) -> list:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return self._command(t_s, msg, int(msg.command), p, state)

    def _on_command_int(self, t_s, msg, state) -> list:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        return self._command(t_s, msg, int(msg.command), p, state)

    def _command(self, t_s, msg, command: int, p, state) -> list:
        self.counters["commands"] += 1
        fn = self._COMMANDS.get(command)
        if fn is None:
            self.counters["commands_unsupported"] += 1
            return [self._ack(msg, command, _UNSUPPORTED)]
        # MAVSDK fills unused params with NaN ("no value"): read those as 0.
        p = tuple(float(c) if math.isfinite(c) else 0.0 for c in p)
        try:
            result, extra = fn(self, t_s, p, state)
        except Exception:
            self.counters["handler_errors"] += 1
            log.exception("vehicle %d: command %d failed", self.sysid, command)
            return [self._ack(msg, command, _FAILED)]
        return [self._ack(msg, command, result)] + extra

    def _ack(self, msg, command: int, result: int) -> Any:
        return mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent())

    def _cmd_arm_disarm(self, t_s, p, state):
        arm = p[0] > 0.5
        force = int(round(p[1])) == _FORCE_DISARM_MAGIC
        if arm:
            return self._try_arm(t_s, state, force)
        return self._try_disarm(t_s, force)

    def _try_arm(self, t_s, state, force):
        if self.armed:
            return _ACCEPTED, []
        why = self.arming_problem(t_s, state)
        if why is not None and not force:
            return _DENIED, [self._statustext(_SEV_CRITICAL, f"Arming denied: {why}")]
        self.armed = True
        self._armed_t = t_s
        self._took_off = not self.landed
        if state is not None:
            self._home_enu = tuple(float(c) for c in state.position_m)
        self._nav.reset()
        self._event(t_s, "armed")
        return _ACCEPTED, [self._statustext(_SEV_INFO, "Armed by external command")]

    def arming_problem(self, t_s: float, state: Optional[VehicleStateLike]) -> Optional[str]:
        """Why arming would be refused now (None: it would not)."""
        if self.failsafe is not None:
            return f"failsafe active ({self.failsafe}); change mode first"
        if state is not None:
            tilt = _tilt_rad(state.q_wxyz)
            if tilt > self.config.level_tilt_max_rad:
                return f"vehicle not level (tilt {math.degrees(tilt):.0f} deg)"
        if self.mode == MODE_LAND:
            return "in AUTO.LAND; switch to Hold or Offboard"
        if self.mode == MODE_OFFBOARD and not self.setpoints_flowing(t_s):
            return "no offboard setpoints"
        return None

    def _try_disarm(self, t_s, force):
        if not self.armed:
            return _ACCEPTED, []
        if not self.landed and not force:
            return _DENIED, [self._statustext(_SEV_CRITICAL, "Disarming denied: not landed")]
        self._disarm(t_s, "Disarmed by external command")
        return _ACCEPTED, []

    def _disarm(self, t_s: float, why: str) -> None:
        self.armed = False
        self._armed_t = None
        self._took_off = False
        self._event(t_s, why)
        self._pending.append(self._statustext(_SEV_INFO, why))

    def _cmd_do_set_mode(self, t_s, p, state):
        base = int(p[0])
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return _DENIED, [self._statustext(_SEV_WARNING, "Only PX4 custom modes supported")]
        main, sub = int(p[1]), int(p[2])
        if main != PX4_MAIN_AUTO:
            sub = 0
        new = (main, sub)
        name = mode_name(main, sub)
        if new == MODE_OFFBOARD:
            if not self.setpoints_flowing(t_s):
                return _DENIED, [self._statustext(
                    _SEV_CRITICAL, "Switching to Offboard denied: no setpoints")]
            if int(self.params["EKF2_EV_CTRL"]) != 0 and not self.vision_ok(t_s):
                return _DENIED, [self._statustext(
                    _SEV_CRITICAL, "Switching to Offboard denied: no vision pose yet")]
        elif new not in (MODE_HOLD, MODE_LAND):
            return _DENIED, [self._statustext(_SEV_CRITICAL, f"Switching to {name} denied: "
                                              "not available in this plant")]
        if self.failsafe is not None:
            self._event(t_s, f"failsafe cleared by mode change ({self.failsafe})")
            self.failsafe = None  # user takeover, as PX4 allows by default
        self._set_mode(t_s, new, state)
        return _ACCEPTED, []

    def _cmd_nav_land(self, t_s, p, state):
        self._set_mode(t_s, MODE_LAND, state)
        return _ACCEPTED, []

    def _cmd_set_message_interval(self, t_s, p, state):
        msgid, interval_us = int(p[0]), float(p[1])
        if msgid not in DEFAULT_RATES_HZ:
            return _DENIED, []
        if interval_us < 0:
            self._streams[msgid] = [None, t_s]
        elif interval_us == 0:
            hz = self.config.rates_hz.get(msgid, DEFAULT_RATES_HZ[msgid])
            self._streams[msgid] = [1.0 / hz if hz > 0 else None, t_s]
        else:
            self._streams[msgid] = [max(interval_us * 1e-6, 0.001), t_s]
        return _ACCEPTED, []

    def _cmd_request_message(self, t_s, p, state):
        msg = self._build(int(p[0]), t_s, state)
        if msg is None:
            self.counters["commands_unsupported"] += 1
            return _UNSUPPORTED, []
        return _ACCEPTED, [msg]

    def _cmd_request_autopilot_capabilities(self, t_s, p, state):
        return _ACCEPTED, [self._autopilot_version()]

    # ----------------------------------------------------------------- modes
    def setpoints_flowing(self, t_s: float) -> bool:
        """A valid offboard setpoint arrived within `setpoint_flowing_s` (and COM_OF_LOSS_T)."""
        if self._last_sp_t is None:
            return False
        window = min(self.config.setpoint_flowing_s, self.params["COM_OF_LOSS_T"])
        return t_s - self._last_sp_t <= window

    def vision_ok(self, t_s: float) -> bool:
        """Vision pose has been flowing for `vision_required_s` and is still flowing."""
        vr = self.vision
        if vr.last_t_s is None or vr.stream_start_t_s is None:
            return False
        return (t_s - vr.last_t_s <= self.config.vision_gap_max_s
                and vr.last_t_s - vr.stream_start_t_s >= self.config.vision_required_s)

    def _set_mode(self, t_s: float, mode: tuple[int, int], state) -> None:
        if mode == self.mode:
            return
        prev = self.mode
        self.mode = mode
        if state is not None:
            self._hold_pos = tuple(float(c) for c in state.position_m)
            self._hold_yaw = yaw_of(state.q_wxyz)
        else:
            self._hold_pos = None  # taken from the next state the navigator sees
        # keep the thrust the vehicle flies with as the navigator's starting point (no sag)
        self._nav.reset(initial_thrust=self.target[1] if self.armed and not self.landed else None)
        self._last_nav_t = None
        self._event(t_s, f"mode {mode_name(*prev)} -> {mode_name(*mode)}")

    def _event(self, t_s: float, text: str) -> None:
        self._events.append((round(t_s, 3), text))
        self._new_events.append((t_s, text))
        log.info("vehicle %d: %s (t=%.3f s)", self.sysid, text, t_s)

    def drain_events(self) -> list[tuple[float, str]]:
        """(t_s, text) of the mode, arming and failsafe changes since the last call."""
        out, self._new_events = self._new_events, []
        return out

    # ----------------------------------------------------------------- timers
    def update(self, t_s: float, state: Optional[VehicleStateLike]) -> list:
        """Timers and the navigator at time `t_s`; returns telemetry and any event messages.

        Call it every few ms with the true state of the vehicle.
        """
        self._last_t = t_s
        if state is not None:
            self._update_landed(t_s, state)
        if self.armed:
            self._update_armed(t_s, state)
        elif self.mode == MODE_OFFBOARD and not self.setpoints_flowing(t_s) and (
                self._last_sp_t is None or t_s - self._last_sp_t > self.params["COM_OF_LOSS_T"]):
            # disarmed in Offboard with the stream gone: fall back quietly, as PX4 does
            self._set_mode(t_s, MODE_HOLD, state)
        self._update_target(t_s, state)
        if self.armed and self._batt_t is not None:
            self._battery_pct = max(0.0, self._battery_pct - self.config.battery_drain_pct_s
                                    * max(0.0, t_s - self._batt_t))
        self._batt_t = t_s
        out = self._pending
        self._pending = []
        hb_key = self._heartbeat_key()
        if hb_key != self._last_hb_key:  # state change: tell at once
            out.append(self._heartbeat())
            stream = self._streams.get(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
            if stream is not None and stream[0] is not None:
                stream[1] = t_s + stream[0]
        for msgid, stream in self._streams.items():
            interval, next_t = stream
            if interval is None or t_s < next_t:
                continue
            # keep the phase; after a stall do not burst, restart from now
            stream[1] = next_t + interval if t_s - next_t < interval else t_s + interval
            m = self._build(msgid, t_s, state)
            if m is not None:
                out.append(m)
        return out

    def start_hovering(self, t_s: float, state: VehicleStateLike, thrust: float) -> None:
        """Begin in the air (a simulator-only start): armed, Hold at the current position,
        navigator primed with the hover `thrust` (normalised) the model starts with."""
        self.armed = True
        self._armed_t = t_s
        self.landed = False
        self._took_off = True
        self._home_enu = (float(state.position_m[0]), float(state.position_m[1]), 0.0)
        self._hold_pos = tuple(float(c) for c in state.position_m)
        self._hold_yaw = yaw_of(state.q_wxyz)
        self._nav.reset(initial_thrust=thrust)
        self._last_nav_t = None
        self.target = (tuple(float(c) for c in state.q_wxyz), float(thrust))
        self._event(t_s, "started hovering, armed in AUTO.LOITER")

    def new_peer(self, t_s: float, state: Optional[VehicleStateLike] = None) -> list:
        """A new address talked to us: introduce ourselves at once (heartbeat, and home so a
        client need not wait for the 0.5 Hz stream)."""
        home = self._home_position(t_s, state)
        return [self._heartbeat()] + ([home] if home is not None else [])

    def _update_landed(self, t_s: float, state) -> None:
        if state.on_ground:
            if self._ground_since is None:
                self._ground_since = t_s
            landed = self.landed or t_s - self._ground_since >= self.config.land_detect_s
        else:
            self._ground_since = None
            landed = False
        if landed != self.landed:
            self.landed = landed
            if landed:
                self._landed_t = t_s
                if self.armed:
                    self._event(t_s, "landed")
            else:
                self._landed_t = None
                if self.armed:
                    self._took_off = True
                    self._event(t_s, "took off")

    def _update_armed(self, t_s: float, state) -> None:
        if self.mode == MODE_OFFBOARD and (
                self._last_sp_t is None or t_s - self._last_sp_t > self.params["COM_OF_LOSS_T"]):
            self._offboard_lost(t_s, state)
            if not self.armed:
                return
        if self.landed:
            since = self._landed_t if self._landed_t is not None else t_s
            if self._took_off:
                limit = self.params["COM_DISARM_LAND"]
                if limit >= 0 and t_s - max(since, self._armed_t or since) >= limit:
                    self._disarm(t_s, "Disarmed by landing")
            else:
                limit = self.params["COM_DISARM_PRFLT"]
                if limit >= 0 and self._armed_t is not None and t_s - self._armed_t >= limit:
                    self._disarm(t_s, "Disarmed by auto preflight disarming")

    def _offboard_lost(self, t_s: float, state) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        self.failsafe = "offboard signal lost"
        if action in (6, 7):
            self._pending.append(self._statustext(
                _SEV_CRITICAL, "Failsafe: offboard signal lost, disarming"))
            self._disarm(t_s, "Disarmed by failsafe")
            self._set_mode(t_s, MODE_HOLD, state)
        elif action in (3, 4):
            self._pending.append(self._statustext(
                _SEV_CRITICAL, "Failsafe: offboard signal lost, landing"))
            self._set_mode(t_s, MODE_LAND, state)
        else:
            self._pending.append(self._statustext(
                _SEV_CRITICAL, "Failsafe: offboard signal lost, holding"))
            self._set_mode(t_s, MODE_HOLD, state)

    def _update_target(self, t_s: float, state) -> None:
        if not self.armed or state is None:
            yaw = yaw_of(state.q_wxyz) if state is not None else 0.0
            self._set_target(((math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)), 0.0))
            return
        if self.mode == MODE_OFFBOARD:
            if self._sp is not None:
                self.target = self._sp
            return
        if self._last_nav_t is not None and t_s - self._last_nav_t < 1.0 / self.config.nav_rate_hz:
            return
        dt = 0.0 if self._last_nav_t is None else t_s - self._last_nav_t
        self._last_nav_t = t_s
        if self._hold_pos is None:
            self._hold_pos = tuple(float(c) for c in state.position_m)
            self._hold_yaw = yaw_of(state.q_wxyz)
        if self.mode == MODE_LAND:
            self.target = self._nav.land(dt, state.position_m, state.velocity_m_s,
                                         self._hold_pos[:2], self._hold_yaw,
                                         self.params["MPC_LAND_SPEED"], self.landed)
        elif self.landed:
            # Hold on the ground: idle, like PX4 spinning at idle before take-off
            yaw = self._hold_yaw
            self._set_target(((math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)), 0.0))
        else:
            self.target = self._nav.hold(dt, state.position_m, state.velocity_m_s,
                                         self._hold_pos, self._hold_yaw)

    def _set_target(self, target) -> None:
        # Same values, same object: the server re-sends a target to the model only when the
        # object changes.
        if target != self.target:
            self.target = target

    # ----------------------------------------------------------------- telemetry
    def _heartbeat_key(self) -> tuple[int, int, int]:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in (MODE_HOLD, MODE_LAND, MODE_OFFBOARD):
            base |= (mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink.MAV_MODE_FLAG_AUTO_ENABLED)
        if self.failsafe is not None and self.armed:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return base, px4_custom_mode(*self.mode), status

    def _heartbeat(self) -> Any:
        base, custom, status = key = self._heartbeat_key()
        self._last_hb_key = key
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                                 mavlink.MAV_AUTOPILOT_PX4, base, custom,
                                                 status, 3)

    def _statustext(self, severity: int, text: str) -> Any:
        return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])

    def _autopilot_version(self) -> Any:
        return mavlink.MAVLink_autopilot_version_message(
            _CAPABILITIES, _PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5349_544C_0000_0000 + self.sysid)  # "SITL" + sysid: unique per vehicle

    def _build(self, msgid: int, t_s: float, state) -> Optional[Any]:
        """The message `msgid` as of now, or None if this plant cannot produce it."""
        if msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msgid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position(t_s, state)
        if msgid == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mavlink.MAVLink_extended_sys_state_message(
                mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed_state())
        if msgid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status(t_s, state)
        if state is None:
            return None
        ms = int(t_s * 1000.0) & 0xFFFFFFFF
        if msgid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            x, y, z = _finite(enu_to_ned(state.position_m))
            vx, vy, vz = _finite(enu_to_ned(state.velocity_m_s))
            return mavlink.MAVLink_local_position_ned_message(ms, x, y, z, vx, vy, vz)
        if msgid in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            try:
                q_ned = quat_enu_flu_to_ned_frd(state.q_wxyz)
                roll, pitch, yaw = quat_to_euler_zyx(q_ned)
            except ValueError:
                return None
            p, q, r = _finite(body_flu_to_frd(state.omega_rad_s))
            if msgid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                return mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, p, q, r)
            w, x, y, z = q_ned
            return mavlink.MAVLink_attitude_quaternion_message(ms, w, x, y, z, p, q, r)
        return None

    def _landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.armed and self.mode == MODE_LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _sys_status(self, t_s: float, state) -> Any:
        healthy = _SENSORS
        if self.arming_problem(t_s, state) is None or self.armed:
            healthy |= _PREARM
        # The plant's "estimator" is the truth; with vision fusion on, its health is the
        # vision stream's (MAVSDK reads is_local_position_ok from this bit).
        if int(self.params["EKF2_EV_CTRL"]) == 0 or self.vision_ok(t_s):
            healthy |= _VISION
        pct = int(round(self._battery_pct))
        # 3S LiPo: 12.6 V full, about 11.1 V at 20 %, linear enough for a display
        mv = int(11100 + (12600 - 11100) * max(0.0, pct - 20) / 80.0) if pct > 20 else 11000
        return mavlink.MAVLink_sys_status_message(
            _SENSORS | _PREARM | _VISION, _SENSORS | _PREARM | _VISION, healthy, 100, mv,
            800 if self.armed else 50, pct, 0, 0, 0, 0, 0, 0)

    def _home_position(self, t_s: float, state) -> Optional[Any]:
        home = self._home_enu
        if home is None and state is not None:
            home = self._home_enu = tuple(float(c) for c in state.position_m)
        if home is None:
            return None
        n, e, d = enu_to_ned(home)
        lat, lon, alt = self._geodetic(n, e, d)
        return mavlink.MAVLink_home_position_message(lat, lon, alt, n, e, d, [1.0, 0.0, 0.0, 0.0],
                                                     0.0, 0.0, 0.0, int(t_s * 1e6))

    def _geodetic(self, n: float, e: float, d: float) -> tuple[int, int, int]:
        """Flat-earth lat/lon (degE7) and altitude (mm) of a local NED point."""
        r = 6371000.0
        cfg = self.config
        lat = cfg.home_lat_deg + math.degrees(n / r)
        lon = cfg.home_lon_deg + math.degrees(e / (r * math.cos(math.radians(cfg.home_lat_deg))))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((cfg.home_alt_m - d) * 1e3))

    # ----------------------------------------------------------------- status
    def status(self) -> dict:
        """A JSON-able summary: mode, arming, failsafe, counters, vision record, events."""
        vr = self.vision
        t = self._last_t
        return {
            "sysid": self.sysid,
            "name": self.name,
            "armed": self.armed,
            "mode": mode_name(*self.mode),
            "failsafe": self.failsafe,
            "landed": self.landed,
            "setpoint_age_s": None if self._last_sp_t is None else round(t - self._last_sp_t, 4),
            "last_setpoint_stamp_ms": self.last_setpoint_stamp_ms,
            "counters": dict(self.counters),
            "vision": {
                "accepted": vr.accepted,
                "rejected": dict(vr.rejected),
                "sources": dict(vr.sources),
                "max_error_m": vr.max_error_m,
                "last_error_m": vr.last_error_m,
                "flowing_s": (None if vr.last_t_s is None or vr.stream_start_t_s is None
                              else round(vr.last_t_s - vr.stream_start_t_s, 3)),
            },
            "peers": {f"{s}/{c}": round(t - seen, 3) for (s, c), seen in self.peers.items()},
            "events": list(self._events)[-20:],
        }

    _HANDLERS: dict[int, Callable] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
        mavlink.MAVLINK_MSG_ID_PING: _on_ping,
        mavlink.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_set_attitude_target,
        mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: _on_vision_position_estimate,
        mavlink.MAVLINK_MSG_ID_ODOMETRY: _on_odometry,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        mavlink.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
    }

    _COMMANDS: dict[int, Callable] = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mavlink.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
        mavlink.MAV_CMD_NAV_LAND: _cmd_nav_land,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mavlink.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_autopilot_capabilities,
    }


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
