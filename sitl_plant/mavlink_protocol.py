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
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

from pymavlink.dialects.v20 import common as mavlink

from offboard.core.frames import (enu_to_ned, quat_ned_frd_to_enu_flu)
from sitl_plant.px4_modes import NavController, yaw_of

from sitl_plant.mavlink_common import (COMPID, DEFAULT_RATES_HZ, MODE_HOLD, MODE_LAND, MODE_OFFBOARD,
                                       VehicleStateLike, _SEV_CRITICAL, _SEV_WARNING,
                                       _TM_ATTITUDE_IGNORE, _TM_THROTTLE_IGNORE,
                                       _TM_THRUST_BODY_SET, _VISION_ESTIMATORS,
                                       _VISION_FRAMES_FRD, _VISION_FRAMES_NED,
                                       _covariance_problem, _param_name, _thrust_body, mode_name,
                                       px4_custom_mode)  # noqa: F401  (re-exported)
from sitl_plant.mavlink_commands import CommandsMixin
from sitl_plant.mavlink_params import ParamSpec, ParamStore, PARAM_SPECS  # noqa: F401
from sitl_plant.mavlink_telemetry import TelemetryMixin

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------- config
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
    px4_arming_checks: as PX4 without GPS (default): arming only with vision fused for
        `vision_required_s` and not in Hold, OFFBOARD only with vision fused. False: the old
        stand-in, whose estimator is the truth (for tests of the transport, not the order).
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
    px4_arming_checks: bool = True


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
class VehicleProtocol(CommandsMixin, TelemetryMixin):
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
        frame = int(msg.frame_id)
        if frame not in _VISION_FRAMES_NED + _VISION_FRAMES_FRD:
            why = f"frame {frame} (EKF2 drops it: want LOCAL_NED)"
        elif frame in _VISION_FRAMES_FRD and not self.has_magnetometer:
            why = (f"frame {frame} (FRD) without a magnetometer: heading never aligned "
                   "(PX4: 'heading estimate not stable'; send LOCAL_NED)")
        elif int(msg.estimator_type) not in _VISION_ESTIMATORS:
            why = (f"estimator type {int(msg.estimator_type)} (EKF2 does not read it: "
                   "want VISION or VIO)")
        elif not all(math.isfinite(c) for c in pos):
            why = "non-finite position"
        else:
            q = [float(c) for c in msg.q]
            if not all(math.isfinite(c) for c in q) or not 0.5 < math.sqrt(sum(c * c for c in q)) < 1.5:
                why = "bad quaternion"
            else:
                why = _covariance_problem(msg.pose_covariance)
        return self._record_vision(t_s, msg, state, "ODOMETRY", pos, why)

    def _on_att_pos_mocap(self, t_s, msg, state) -> list:
        # PX4 routes it to vehicle_mocap_odometry, which EKF2 never reads: not fused
        return self._record_vision(t_s, msg, state, "ATT_POS_MOCAP", (msg.x, msg.y, msg.z),
                                   "ATT_POS_MOCAP (EKF2 does not fuse it: send "
                                   "VISION_POSITION_ESTIMATE)")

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

    # ----------------------------------------------------------------- modes
    def setpoints_flowing(self, t_s: float) -> bool:
        """A valid offboard setpoint arrived within `setpoint_flowing_s` (and COM_OF_LOSS_T)."""
        if self._last_sp_t is None:
            return False
        window = min(self.config.setpoint_flowing_s, self.params["COM_OF_LOSS_T"])
        return t_s - self._last_sp_t <= window

    @property
    def has_magnetometer(self) -> bool:
        """A magnetometer fused (SYS_HAS_MAG > 0 and EKF2_MAG_TYPE not 5 = none)."""
        return int(self.params["SYS_HAS_MAG"]) > 0 and int(self.params["EKF2_MAG_TYPE"]) != 5

    def local_position_ok(self, t_s: float) -> bool:
        """EKF2 would have a local position and heading: it fuses vision position (bits 0
        and 1 of EKF2_EV_CTRL) and yaw (bit 3, or a magnetometer), and fused vision has
        been flowing for `vision_required_s` (the plant has no other position source)."""
        ev = int(self.params["EKF2_EV_CTRL"])
        pose = ev & 0b11 == 0b11 and (ev & 0b1000 or self.has_magnetometer)
        return bool(pose) and self.vision_ok(t_s)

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

    _HANDLERS: dict[int, Callable] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
        mavlink.MAVLINK_MSG_ID_PING: _on_ping,
        mavlink.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_set_attitude_target,
        mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: _on_vision_position_estimate,
        mavlink.MAVLINK_MSG_ID_ODOMETRY: _on_odometry,
        mavlink.MAVLINK_MSG_ID_ATT_POS_MOCAP: _on_att_pos_mocap,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        mavlink.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG: CommandsMixin._on_command_long,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT: CommandsMixin._on_command_int,
    }
