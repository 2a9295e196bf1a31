"""The plant's PX4-like parameter store: names, types, ranges, defaults, wire encoding (pure)."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Optional

from pymavlink.dialects.v20 import common as mavlink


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
    ParamSpec("EKF2_EV_CTRL", 15, True, 0, 15,
              "vision fusion mask (bits 0 h. pos, 1 v. pos, 2 vel, 3 yaw); without bits 0, 1, "
              "3 the vehicle has no local position: no OFFBOARD, no arming. With them "
              "OFFBOARD and arming need 1 s of fused vision first"),
    # What a lab's PX4 configured for mocap-only flight has (offboard.flight.preflight), so
    # the app's preflight check passes the plant as it passes a configured vehicle. The plant
    # reads only SYS_HAS_MAG / EKF2_MAG_TYPE (which ODOMETRY frames it fuses) itself.
    ParamSpec("EKF2_HGT_REF", 3, True, 0, 3, "height reference: 3 vision (the plant's)"),
    ParamSpec("EKF2_GPS_CTRL", 0, True, 0, 15, "GPS fusion mask (the plant has no GPS)"),
    ParamSpec("SYS_HAS_GPS", 0, True, 0, 1, "GPS receiver expected"),
    ParamSpec("SYS_HAS_MAG", 0, True, 0, 4, "magnetometers expected"),
    ParamSpec("EKF2_MAG_TYPE", 5, True, 0, 6, "magnetometer fusion: 5 none"),
    ParamSpec("COM_ARM_WO_GPS", 1, True, 0, 2, "arming without GPS: 0 deny, 1 warn, 2 allow"),
    ParamSpec("COM_RC_IN_MODE", 4, True, 0, 4, "stick input: 4 disabled (none here)"),
    ParamSpec("NAV_RCL_ACT", 3, True, 0, 6, "manual control loss action: 3 Land"),
    ParamSpec("COM_RCL_EXCEPT", 4, True, 0, 31, "RC loss exceptions: bit 2 Offboard"),
    ParamSpec("EKF2_EV_DELAY", 20.0, False, 0.0, 300.0,
              "vision delay, ms (the default mission's 10 ms latency + half a 50 Hz period)"),
    ParamSpec("THR_MDL_FAC", 1.0, False, 0.0, 1.0,
              "thrust model factor: 1, the plant's thrust is linear in the command"),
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
