"""COMMAND_LONG / COMMAND_INT as a PX4-like vehicle answers them (arm, mode, land, message
intervals and requests), a mixin of `VehicleProtocol` (pure)."""

from __future__ import annotations

import logging
import math
from typing import Any, Callable, Optional

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.mavlink_common import (DEFAULT_RATES_HZ, MODE_HOLD, MODE_LAND, MODE_OFFBOARD,
                                       PX4_MAIN_AUTO, VehicleStateLike,
                                       _ACCEPTED, _DENIED, _FAILED, _FORCE_DISARM_MAGIC,
                                       _SEV_CRITICAL, _SEV_INFO, _SEV_WARNING, _UNSUPPORTED,
                                       _tilt_rad, mode_name)


log = logging.getLogger("sitl_plant.mavlink_protocol")

HEALTH_FAILURES = "Resolve system health failures first"  # PX4's words for any of them


class CommandsMixin:
    """The command half of `VehicleProtocol`: its state is the protocol's."""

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
        # As PX4 without GPS: no local position (vision not fused, or not for long enough),
        # or a mode that needs a global position (Hold), and PX4 says only this
        if self.config.px4_arming_checks and (not self.local_position_ok(t_s)
                                              or self.mode == MODE_HOLD):
            return HEALTH_FAILURES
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
            if self.config.px4_arming_checks and not self.vision_ok(t_s):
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

    _COMMANDS: dict[int, Callable] = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mavlink.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
        mavlink.MAV_CMD_NAV_LAND: _cmd_nav_land,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mavlink.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_autopilot_capabilities,
    }
