"""What a PX4-like vehicle streams (heartbeat, status, attitude, position, home, ...), a mixin
of `VehicleProtocol` (pure)."""

from __future__ import annotations

import math
from typing import Any, Optional

from pymavlink.dialects.v20 import common as mavlink

from offboard.core.frames import (body_flu_to_frd, enu_to_ned, quat_enu_flu_to_ned_frd,
                             quat_to_euler_zyx)
from sitl_plant.mavlink_common import (MODE_HOLD, MODE_LAND, MODE_OFFBOARD, _CAPABILITIES, _PREARM,
                                       _PX4_VERSION, _SENSORS, _VISION, _finite, mode_name,
                                       px4_custom_mode)


class TelemetryMixin:
    """The telemetry half of `VehicleProtocol`: its state is the protocol's."""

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
        if self.local_position_ok(t_s) or not self.config.px4_arming_checks:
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
