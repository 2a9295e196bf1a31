"""Mission field types, validators and errors: what every section of the schema is built from.

`Issue` and `MissionError` carry a data path (and, once the loader has placed it, the file,
line and column); the annotated types (`Number`, `OnOff`, `Name`, `Connection`, ...) carry the
checks a single value needs; `_doc` adds the unit/type/range columns of docs/missions.md.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Annotated, Any

from annotated_types import Ge, Gt, Le
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Strict,
)
from pydantic_core import PydanticCustomError

from offboard.mission.yaml_lines import Path, format_path, show_value

# Only for the loader's feasibility checks (cable angles, thrust at hover); the plant has its own.
GRAVITY_M_S2 = 9.81
# A hold (or a circle) that starts farther than this from where the previous task left the load
# makes the runner insert an automatic entry move, which the mission's timeline (and so the
# mission times of sim.disturbances) does not include: the loader asks for an explicit waypoint.
POSITION_JUMP_TOLERANCE_M = 1e-3
# Peak speed = factor * distance / move time, per waypoint profile; the same numbers as
# offboard.core.trajectories.PEAK_SPEED_FACTOR (a test keeps them equal).
PEAK_SPEED_FACTOR = {"minjerk": 15.0 / 8.0, "smooth": 315.0 / 128.0, "trapezoid": 1.5}


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Issue:
    """One problem in a mission: data path, message and (when known) file, line and column."""

    loc: Path
    message: str
    file: str | None = None
    line: int | None = None
    column: int | None = None

    @property
    def path(self) -> str:
        """The field path, e.g. ``tasks[2].radius_m`` (empty for the whole document)."""
        return format_path(self.loc)

    def __str__(self) -> str:
        where = self.file or "<mission>"
        if self.line is not None:
            where += f":{self.line}:{self.column}"
        return f"{where}: {self.path}: {self.message}" if self.loc else f"{where}: {self.message}"


class MissionError(Exception):
    """A mission file is unreadable or invalid. ``str()`` has one line per issue:
    ``missions/fig09.yaml:41:7: tasks[2].radius_m: expected a number > 0, got -1``.

    Deliberately not a ValueError: raised inside a pydantic validator it must propagate as is.
    """

    def __init__(self, issues: list[Issue] | tuple[Issue, ...]):
        self.issues: tuple[Issue, ...] = tuple(issues)
        super().__init__("\n".join(str(i) for i in self.issues) or "invalid mission")


# --------------------------------------------------------------------------------------------
# Field types
# --------------------------------------------------------------------------------------------

# Strict: a quoted "1.5" or a YAML boolean is not a number, 1.0 is not an integer.
Number = Annotated[float, Strict()]
Integer = Annotated[int, Strict()]
Text = Annotated[str, Strict()]
Flag = Annotated[bool, Strict()]


def _custom(kind: str, expected: str, value: Any) -> PydanticCustomError:
    # The message is a template: user text goes in through the context, never into the template.
    return PydanticCustomError(kind, "expected {expected}, got {got}",
                               {"expected": expected, "got": show_value(value)})


def _vector(n: int, labels: str):
    def check(value: Any) -> Any:
        if isinstance(value, (list, tuple)) and len(value) == n:
            return value
        raise _custom("vector", f"a list of {n} numbers {labels}", value)

    return BeforeValidator(check)


def _scalar_or_vector(n: int, labels: str):
    def broadcast(value: Any) -> Any:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return (value,) * n
        if isinstance(value, (list, tuple)) and len(value) == n:
            return value
        raise _custom("gain", f"a number or a list of {n} numbers {labels}", value)

    return BeforeValidator(broadcast)


def _on_off(value: Any) -> Any:
    # YAML 1.1 reads bare on/off (yes/no, true/false) as booleans; quoted "on"/"off" are strings.
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("on", "off"):
        return value.strip().lower() == "on"
    raise _custom("on_off", "on or off", value)


OnOff = Annotated[bool, BeforeValidator(_on_off)]

Vec3 = Annotated[tuple[Number, Number, Number], _vector(3, "[x, y, z]")]
Vec2 = Annotated[tuple[Number, Number], _vector(2, "[x, y]")]
# the controller's own bounds (offboard.core.control): kp, kd, kp_load, kd_load <= 20, ki <= 10
_P = Annotated[float, Strict(), Gt(0), Le(20)]
_NN = Annotated[float, Strict(), Ge(0), Le(20)]
_I = Annotated[float, Strict(), Ge(0), Le(10)]
PositiveGain3 = Annotated[
    tuple[_P, _P, _P],
    _scalar_or_vector(3, "[x, y, z]"),
]
NonNegativeGain3 = Annotated[  # ki
    tuple[_I, _I, _I],
    _scalar_or_vector(3, "[x, y, z]"),
]
_IL = Annotated[float, Strict(), Gt(0), Le(10)]
IntegralLimit3 = Annotated[  # integral_limit_m_s2
    tuple[_IL, _IL, _IL],
    _scalar_or_vector(3, "[x, y, z]"),
]
PositiveGain2 = Annotated[
    tuple[_P, _P],
    _scalar_or_vector(2, "[x, y]"),
]
NonNegativeGain2 = Annotated[
    tuple[_NN, _NN],
    _scalar_or_vector(2, "[x, y]"),
]
CableLength = Annotated[float, Strict(), Ge(0.2), Le(5.0)]

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


def _identifier(value: str) -> str:
    if not _NAME_RE.match(value):
        raise _custom("name", "a name of letters, digits, _ or - starting with a letter "
                              "(at most 32 characters)", value)
    return value


def _vicon_name(value: str) -> str:
    # The UDP Object Stream carries names as char[24], NUL padded.
    size = len(value.encode("utf-8"))
    if not 1 <= size <= 24 or value != value.strip() or any(ord(c) < 32 for c in value):
        raise _custom("vicon_name", "a Vicon object name of 1 to 24 bytes without control "
                                    "characters or surrounding spaces", value)
    return value


_HOST_RE = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,252})$")
_NET_URL_RE = re.compile(r"^(udpin|udpout|tcpin|tcpout)://([^:/]*):([0-9]{1,5})$")
_SERIAL_URL_RE = re.compile(r"^serial://([^:]+)(?::([0-9]{1,7}))?$")
_URL_EXPECTED = ("a MAVSDK URL udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, "
                 "tcpout://HOST:PORT or serial:///dev/DEVICE[:BAUD]")


def _host_ok(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return bool(_HOST_RE.match(host))


def _connection(value: str) -> str:
    match = _NET_URL_RE.match(value)
    if match:
        scheme, host, port = match.groups()
        if not host:
            # MAVSDK rejects "udpin://:14540"; the listen-on-all address must be spelled out.
            raise _custom("connection", f"{scheme}://HOST:PORT with a host "
                                        f"(e.g. {scheme}://0.0.0.0:{port})", value)
        if not _host_ok(host) or not 1 <= int(port) <= 65535:
            raise _custom("connection", _URL_EXPECTED + " with a valid host and port 1..65535",
                          value)
        return value
    match = _SERIAL_URL_RE.match(value)
    if match:
        if match.group(2) is not None and int(match.group(2)) == 0:
            raise _custom("connection", "serial:///dev/DEVICE:BAUD with a baud rate > 0", value)
        return value
    if re.match(r"^(udp|tcp)://", value):
        raise _custom("connection", "udpin:// (listen) or udpout:// (send) rather than the "
                                    "deprecated udp:// (tcpin/tcpout for tcp)", value)
    raise _custom("connection", _URL_EXPECTED, value)


def _host(value: str) -> str:
    if not _host_ok(value):
        raise _custom("host", "an IP address or host name", value)
    return value


def _ip_address(value: str) -> str:
    try:
        return str(ipaddress.ip_address(value))
    except ValueError:
        raise _custom("ip_address", "an IP address", value) from None


Name = Annotated[Text, AfterValidator(_identifier)]
ViconName = Annotated[Text, AfterValidator(_vicon_name)]
Connection = Annotated[Text, AfterValidator(_connection)]
Host = Annotated[Text, AfterValidator(_host)]
IpAddress = Annotated[Text, AfterValidator(_ip_address)]


def _doc(description: str, *, unit: str | None = None, type_: str | None = None,
         range_: str | None = None) -> dict[str, Any]:
    """Extra columns for the --describe table (unit, type and range override the inferred ones)."""
    extra: dict[str, Any] = {}
    if unit is not None:
        extra["unit"] = unit
    if type_ is not None:
        extra["doc_type"] = type_
    if range_ is not None:
        extra["doc_range"] = range_
    return {"description": description, "json_schema_extra": extra or None}


class _Model(BaseModel):
    # frozen: a validated mission is a value; extra="forbid": a typo is an error, not a no-op.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
