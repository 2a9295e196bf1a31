"""Mission schema: the pydantic v2 models of a YAML mission, every default in ONE place.

Each field's default, range, unit and meaning is its ``Field`` below; ``python -m
offboard.mission.loader --describe`` renders them into docs/missions.md, so edit them here, not there.
The swing and position gains to tune live in :class:`Gains` (search for "TUNING").

Conventions (docs/architecture.md): world frame ENU-like, z up, z = 0 the floor; SI units in the
names; degrees only for angles a person types (tilts, headings, swing). **Every position in a
task is a position of the load**, as in the paper (its waypoints and circles are load
references); the runner derives the vehicle references from the formation geometry
(:meth:`Mission.hover_offsets_m`, eqs. 19-23).

Cross-field checks (counts, names, geometry, timing, limits) run in :func:`_analyse` when a
:class:`Mission` is built and raise :class:`MissionError` listing every problem found, each with
its data path. :func:`offboard.mission.loader.load_mission` adds the file, line and column.
"""

from __future__ import annotations

import ipaddress
import math
import re
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

from annotated_types import Ge, Gt, Le
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    model_validator,
)
from pydantic_core import PydanticCustomError

from offboard.mission.yaml_lines import Path, format_path, show_value

__all__ = [
    "GRAVITY_M_S2",
    "POSITION_JUMP_TOLERANCE_M",
    "PEAK_SPEED_FACTOR",
    "Issue",
    "MissionError",
    "Limits",
    "Vehicle",
    "Load",
    "Gains",
    "Geofence",
    "Control",
    "Mocap",
    "Switch",
    "TaskBase",
    "TakeoffTask",
    "HoldTask",
    "WaypointTask",
    "CircleTask",
    "LandTask",
    "Task",
    "TASK_KINDS",
    "Disturbance",
    "SimMocap",
    "Wind",
    "Sim",
    "Mission",
    "TaskTiming",
]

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
PositiveGain3 = Annotated[
    tuple[Annotated[float, Strict(), Gt(0)], Annotated[float, Strict(), Gt(0)],
          Annotated[float, Strict(), Gt(0)]],
    _scalar_or_vector(3, "[x, y, z]"),
]
NonNegativeGain3 = Annotated[
    tuple[Annotated[float, Strict(), Ge(0)], Annotated[float, Strict(), Ge(0)],
          Annotated[float, Strict(), Ge(0)]],
    _scalar_or_vector(3, "[x, y, z]"),
]
PositiveGain2 = Annotated[
    tuple[Annotated[float, Strict(), Gt(0)], Annotated[float, Strict(), Gt(0)]],
    _scalar_or_vector(2, "[x, y]"),
]
NonNegativeGain2 = Annotated[
    tuple[Annotated[float, Strict(), Ge(0)], Annotated[float, Strict(), Ge(0)]],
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


# --------------------------------------------------------------------------------------------
# Vehicles and load
# --------------------------------------------------------------------------------------------


class Limits(_Model):
    """Per-vehicle limits applied by the controller and checked against the tasks."""

    tilt_max_deg: Number = Field(35.0, gt=0, le=60, **_doc(
        "Largest tilt (roll/pitch from level) the controller commands; eq. 14's clamp."))
    thrust_min: Number = Field(0.1, ge=0, lt=1, **_doc(
        "Lowest normalised thrust (0..1, PX4 style) commanded in flight."))
    thrust_max: Number = Field(0.9, gt=0, le=1, **_doc(
        "Highest normalised thrust commanded; must exceed the thrust needed to hover with the "
        "vehicle's share of the load (checked)."))
    max_speed_m_s: Number = Field(2.0, gt=0, le=10, **_doc(
        "Speed limit of the vehicle and load references; waypoint and circle speeds are "
        "checked against it."))


class Vehicle(_Model):
    """One quadrotor."""

    name: Name = Field(..., **_doc(
        "Vehicle name for logs, plots and sim.disturbances[].body; letters, digits, _ or -; "
        "unique; not 'load'."))
    mocap_body: ViconName = Field(..., **_doc(
        "Vicon Tracker object name of this vehicle (1..24 bytes, as in the UDP Object Stream); "
        "unique among vehicles and the load."))
    connection: Connection = Field(..., **_doc(
        "MAVSDK connection URL, one per vehicle: udpin://0.0.0.0:14540 (PX4 SITL instance i "
        "talks to 14540+i), udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
        "serial:///dev/ttyUSB0:57600. udpin://:P is rejected (as MAVSDK does), udp:// too."))
    mass_kg: Number = Field(..., ge=0.05, le=20, **_doc(
        "Ready-to-fly mass without the load (m_Q; the paper's FPV250: 0.5)."))
    hover_thrust: Number = Field(..., ge=0.05, le=0.95, **_doc(
        "Normalised thrust that hovers the vehicle without the load: PX4 MPC_THR_HOVER."))
    limits: Limits = Field(default_factory=Limits, **_doc("Controller limits.", type_="mapping"))
    yaw_deg: Number | None = Field(None, ge=-360, le=360, **_doc(
        "Heading to hold, degrees counter-clockwise from world +x (ENU); omitted = the heading "
        "the vehicle has when the mission starts."))


class Load(_Model):
    """The cable-suspended point-mass load."""

    mocap_body: ViconName = Field(..., **_doc("Vicon Tracker object name of the load."))
    mass_kg: Number = Field(..., gt=0, le=20, **_doc(
        "Load mass (m_L; the paper's: 0.022). Checked against every vehicle's thrust_max."))
    cable_lengths_m: tuple[CableLength, ...] = Field(..., min_length=1, max_length=8, **_doc(
        "Cable length L per vehicle, in the order of vehicles (one entry each).",
        type_="list of numbers", range_="each 0.2 <= x <= 5"))
    formation_half_angle_deg: Number = Field(30.0, gt=0, le=60, **_doc(
        "Two or more vehicles: angle of each cable from the vertical at hover (alpha, half the "
        "angle between two cables). Not allowed with one vehicle (its cable hangs vertically)."))
    formation_axis_deg: Number = Field(0.0, ge=-360, le=360, **_doc(
        "Two or more vehicles: azimuth of vehicles[0] seen from the load, degrees "
        "counter-clockwise from world +x; vehicles[i] sits at formation_axis_deg + 360 i / n. "
        "With two vehicles: the direction from vehicles[1] to vehicles[0]. In a circle the "
        "cables lie in the radial plane instead, vehicles[0] outside (eqs. 21-23)."))


class Gains(_Model):
    """Outer-loop gains, shared by all vehicles.

    TUNING: these defaults are the one place the controller's gains come from (paper hardware:
    m_Q 0.5 kg, L 1 m, 50 Hz). The four horizontal gains are one full-state feedback on
    (vehicle error, its rate, swing, its rate) and were searched together: on a reduced model
    of the lockstep sim (vehicle acceleration = the command through 20 ms dead time and a
    18 rad/s, zeta 0.85 second-order lag, fitted to the PX4-like inner loop; 50 Hz hold;
    pendulum with the load's drag; the 5 m/s^2 limit), then in the lockstep sim, for the
    15 deg poke and the 2.83 m step reference with swing control on, one and two vehicles:
    swing below 1 deg for good within 2 s, also at 0.7 deg (margin), and no worse than about
    3 s under plant changes (inner loop 30 % slower, 15 ms more delay, load drag x0.5 / x2,
    load mass x0.5 / x1.5). Measured in the lockstep sim (1 mm mocap noise, one / two
    vehicles): poke 1.45 s / 1.40 s, step 1.86-1.87 s / 1.74 s, free swing after a poke
    13.7 s / 15.6 s, circles 3.0 cm / 2.2 cm RMS (tests/test_sim_performance.py).
    What it costs: the horizontal position loop is soft and well damped (omega_n 1.26 rad/s,
    zeta 1.46), so after a 2.8 m step the load is within 30 cm of the goal after 4.8-5.2 s
    and within 10 cm after 6.6-7.6 s. The swing is quiet because the approach is gentle: a
    load decelerating at 0.17 m/s^2 already hangs 1 deg off. Stiffer sets (kp 3-4) arrive in
    3-4 s but leave a swing that needs 2.4-2.7 s to die below 1 deg; sets that settle faster
    than about 1.8 s do it by parking the swing just under 1 deg and fall apart with the
    plant changes above. With the plant changes this set needs up to 2.7 s (slower inner
    loop) and 3.0 s (half the load drag) on the one-vehicle step. kp_load 7 stiffens the
    pendulum (sqrt(g/L + kp_load) = 4.1 rad/s); with kd_load 0.95 and the vehicle's lag it
    damps the coupled modes (more kd_load is slower). The integrator runs only within 0.3 m
    of the reference (control.PositionPidGains.integral_zone_m), so the step does not wind
    it up.
    """

    kp: PositiveGain3 = Field((1.6, 1.6, 3.0), **_doc(
        "Position P gain K_po of eq. 13, per axis [x, y, z] or one number for all.",
        unit="1/s^2", type_="number or [x, y, z]", range_="> 0"))
    ki: NonNegativeGain3 = Field((0.3, 0.3, 0.4), **_doc(
        "Position I gain K_io of eq. 13 (0 disables the integral).",
        unit="1/s^3", type_="number or [x, y, z]", range_=">= 0"))
    kd: PositiveGain3 = Field((3.7, 3.7, 2.5), **_doc(
        "Position D gain K_do of eq. 13.", unit="1/s", type_="number or [x, y, z]",
        range_="> 0"))
    integral_limit_m_s2: Number = Field(1.0, gt=0, le=10, **_doc(
        "Anti-windup: clamp on each axis of the integral term's acceleration, K_io * integral."))
    kp_load: NonNegativeGain2 = Field((7.0, 7.0), **_doc(
        "Swing P gain K_pL on rho - rho_des (horizontal, [x, y] or one number). Sign as derived "
        "by the project (eq. 16 corrected): a_L = +K_pL (rho - rho_des) + K_dL (rho' - rho'_des), "
        "rho = load minus vehicle; positive gains DAMP the swing (the vehicle accelerates with "
        "the load's motion relative to it). Eq. 16 as printed has the opposite sign and pumps "
        "energy into the swing.", unit="1/s^2", type_="number or [x, y]", range_=">= 0"))
    kd_load: PositiveGain2 = Field((0.95, 0.95), **_doc(
        "Swing D gain K_dL on rho' - rho'_des; positive damps (same sign convention as "
        "kp_load). With the vehicle following exactly it adds K_dL to the pendulum's "
        "2 zeta omega_n; with the vehicle's lag more is not faster.",
        unit="1/s", type_="number or [x, y]", range_="> 0"))


# --------------------------------------------------------------------------------------------
# Control and mocap
# --------------------------------------------------------------------------------------------


class Geofence(_Model):
    """An axis-aligned box in the world frame (ENU, z up, z = 0 the floor)."""

    min_m: Vec3 = Field((-2.5, -2.5, -0.3), **_doc(
        "Lower corner [x, y, z]. z slightly below 0 tolerates mocap noise on the floor."))
    max_m: Vec3 = Field((2.5, 2.5, 3.0), **_doc("Upper corner [x, y, z]; above min_m."))


class Control(_Model):
    """Outer loop, failsafes and mission-failure criteria."""

    rate_hz: Number = Field(50.0, ge=10, le=500, **_doc(
        "Outer-loop rate (the paper: 50 Hz, the mocap rate)."))
    watchdog_margin_s: Number = Field(0.2, gt=0, lt=1.0, **_doc(
        "The runner's watchdog fires when no setpoint went out for 1/rate_hz + this: MAVSDK "
        "resends the last setpoint from its own thread, so PX4's offboard-loss failsafe "
        "(COM_OF_LOSS_T, 1 s) never fires by itself. Keep it below COM_OF_LOSS_T."))
    feedforward_lead_s: Number = Field(0.1, ge=0, le=0.3, **_doc(
        "How far ahead along the reference the acceleration feed-forward is taken. The "
        "attitude loop, motor lag, mocap and the control period make the vehicle produce an "
        "acceleration about 0.1 s after it is asked; on a 1 m circle at 1.25 rad/s this lead "
        "takes the load's RMS error from 9 cm to 3 cm in simulation. 0 disables it.",
        unit="s", range_="0..0.3"))
    geofence: Geofence = Field(default_factory=Geofence, **_doc(
        "Box every vehicle and the load must stay in; every task's positions are checked "
        "against it (vehicles at their formation offsets).", type_="mapping"))
    swing_limit_deg: Number = Field(45.0, gt=0, le=80, **_doc(
        "The mission fails if a cable swings farther than this from its reference direction "
        "(the vertical at hover for one vehicle)."))
    allow_slack_in_flight: Flag = Field(False, **_doc(
        "false: a slack cable while airborne fails the mission (the swing law assumes taut "
        "cables); true: tolerate it (aggressive steps)."))


class Mocap(_Model):
    """Motion-capture input."""

    source: Literal["vicon"] = Field("vicon", **_doc(
        "Vicon Tracker UDP Object Stream (the only source so far)."))
    host: Host = Field("0.0.0.0", **_doc(
        "Local address the receiver binds (Tracker pushes the stream to this machine); "
        "0.0.0.0 = every interface."))
    port: Integer = Field(51001, ge=1, le=65535, **_doc(
        "UDP port of the stream (Tracker's default 51001)."))
    rate_hz: Number = Field(50.0, ge=1, le=1000, **_doc(
        "Frame rate Tracker streams at (the paper: 50 Hz)."))
    stale_after_s: Number = Field(0.1, gt=0, le=2, **_doc(
        "A body not seen for this long is stale and the runner's failsafe acts; must exceed "
        "one frame, 1/rate_hz."))
    allowed_sources: tuple[IpAddress, ...] = Field((), **_doc(
        "Only datagrams from these IP addresses are used; empty = any.",
        type_="list of IP addresses"))


# --------------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------------


class Switch(_Model):
    """A timed change of the swing control inside a task."""

    at_s: Number = Field(..., ge=0, **_doc(
        "Time from the start of the task; within the task's duration, increasing."))
    swing_control: OnOff = Field(..., **_doc("New swing-control state.", type_="on | off"))


class TaskBase(_Model):
    """Fields every task has, whatever its kind."""

    name: Text | None = Field(None, min_length=1, max_length=64, **_doc(
        "Label for logs and plots; unique if given."))
    swing_control: OnOff = Field(False, **_doc(
        "Swing damping (eq. 16, sign corrected) from the start of the task: on or off. Bare "
        "on/off are YAML 1.1 booleans; booleans and the strings are both accepted. Each task "
        "sets its own state (no carry-over).", type_="on | off"))
    switches: tuple[Switch, ...] = Field((), **_doc(
        "Timed swing-control changes inside the task, e.g. the paper's Fig. 7 switch-on.",
        type_="list of mappings"))

    def swing_control_at(self, t_task_s: float) -> bool:
        """Swing-control state at ``t_task_s`` seconds after the task started."""
        state = self.swing_control
        for switch in self.switches:
            if switch.at_s <= t_task_s:
                state = switch.swing_control
        return state


class TakeoffTask(TaskBase):
    """Climb from the floor until the load hangs at height_m (x, y: where the vehicles are)."""

    kind: Literal["takeoff"]
    height_m: Number = Field(1.0, ge=0.2, le=10, **_doc(
        "Height of the load (z) at the end; the vehicles are a cable length (times cos alpha) "
        "higher."))
    duration_s: Number = Field(6.0, ge=1, le=120, **_doc("Time for the climb."))


class HoldTask(TaskBase):
    """Keep the load at one position (pokes, free and controlled swing: Figs. 7, 10, 11)."""

    kind: Literal["hold"]
    position_m: Vec3 | None = Field(None, **_doc(
        "Load position [x, y, z], world ENU; omitted = where the previous task left it. Where "
        "that is known, position_m must equal it: move with a waypoint (the runner would "
        "otherwise insert a move that the mission's timeline does not include)."))
    duration_s: Number = Field(..., gt=0, le=3600, **_doc("How long to hold."))


class WaypointTask(TaskBase):
    """Move the load in a straight line to to_m, then hold (Figs. 8, 12, 13)."""

    kind: Literal["waypoint"]
    to_m: Vec3 = Field(..., **_doc("Load target [x, y, z], world ENU."))
    duration_s: Number | None = Field(None, gt=0, le=600, **_doc(
        "Move time, start to arrival; give this or speed_m_s (not for a step). The peak speed, "
        "factor x distance / duration_s (minjerk 1.875, smooth 2.46, trapezoid 1.5), is "
        "checked against limits.max_speed_m_s."))
    speed_m_s: Number | None = Field(None, gt=0, le=10, **_doc(
        "Peak speed of the move; give this or duration_s (not for a step). The move time is "
        "factor x distance / speed_m_s (known before flight once the start is)."))
    profile: Literal["smooth", "minjerk", "trapezoid", "step"] = Field("smooth", **_doc(
        "smooth: 9th-order rest-to-rest, vehicle references smooth too; minjerk: quintic "
        "minimum jerk (the vehicle velocity reference steps a little at both ends); "
        "trapezoid: accelerate, cruise, brake, a third of the time each; step: the reference "
        "jumps to to_m at once (the paper's waypoint test; the task lasts hold_s)."))
    hold_s: Number = Field(0.0, ge=0, le=3600, **_doc(
        "Hold at to_m after arriving (> 0 for a step)."))


class CircleTask(TaskBase):
    """The load flies a horizontal circle (Figs. 9, 14; eqs. 18-23).

    The load must be on the circle when the task starts (checked when known; e.g. a waypoint
    to centre + (radius, 0)); with two or more vehicles at an azimuth from the centre where the
    formation is radial (formation_axis_deg + k 360 / n). It sweeps 2 pi revolutions
    counter-clockwise seen from above: the angular rate ramps 0 -> omega over spin_up_s, holds,
    and ramps back to 0 over spin_up_s. Duration = 2 pi revolutions / omega + spin_up_s.
    """

    kind: Literal["circle"]
    centre_m: Vec2 = Field(..., **_doc("Centre [x, y] of the load's circle, world ENU."))
    height_m: Number = Field(..., ge=0.2, le=10, **_doc("Height of the load (z)."))
    radius_m: Number = Field(..., gt=0, le=10, **_doc(
        "Radius of the load's circle (r). The vehicle orbit r - L sin(beta) (one vehicle; beta "
        "= atan(r omega^2 / g) is the steady cable angle) or the inner vehicle's r - L "
        "sin(alpha + beta) (two or more) must stay > 0 (checked)."))
    omega_rad_s: Number = Field(..., gt=0, le=5, **_doc(
        "Angular rate of the load around the centre (omega_0), counter-clockwise from above."))
    revolutions: Number = Field(2.0, gt=0, le=100, **_doc(
        "Turns of the load, spin-up and spin-down included; whole turns end where they began."))
    spin_up_s: Number = Field(3.0, gt=0, le=60, **_doc(
        "Linear ramp of the angular rate at the start (0 -> omega) and at the end (back to 0); "
        "must fit in the turns: omega spin_up_s <= 2 pi revolutions."))


class LandTask(TaskBase):
    """Lower the load to the floor, then land the vehicles (x, y: where the load is)."""

    kind: Literal["land"]
    duration_s: Number = Field(6.0, ge=1, le=120, **_doc(
        "Time to lower the load to the floor; touchdown and disarm follow."))


Task = Annotated[
    Union[TakeoffTask, HoldTask, WaypointTask, CircleTask, LandTask],
    Field(discriminator="kind"),
]
TASK_KINDS: dict[str, type[TaskBase]] = {
    "takeoff": TakeoffTask,
    "hold": HoldTask,
    "waypoint": WaypointTask,
    "circle": CircleTask,
    "land": LandTask,
}


# --------------------------------------------------------------------------------------------
# Simulator-only settings
# --------------------------------------------------------------------------------------------


class Disturbance(_Model):
    """A poke: an impulse on a body at a mission time (the paper's wooden stick)."""

    at_s: Number = Field(..., ge=0, **_doc(
        "Mission time (from the start of the first task); before the mission ends."))
    body: Text = Field(..., **_doc("'load' or a vehicle name."))
    impulse_n_s: Vec3 | None = Field(None, **_doc(
        "Impulse [x, y, z], world ENU; give this or swing_deg."))
    swing_deg: Number | None = Field(None, gt=0, le=60, **_doc(
        "Load only: poke hard enough to start a swing of this amplitude (the simulator converts "
        "it to an impulse); 15 is about the paper's stick. Below control.swing_limit_deg."))
    direction_deg: Number = Field(0.0, ge=-360, le=360, **_doc(
        "With swing_deg: horizontal direction of the poke, degrees counter-clockwise from "
        "world +x. Two vehicles: 90 from formation_axis_deg is the free pendulum mode."))


class SimMocap(_Model):
    """Simulated motion capture."""

    noise_m: Number = Field(0.001, ge=0, le=0.05, **_doc(
        "Standard deviation of the position noise per axis."))
    latency_s: Number = Field(0.01, ge=0, le=0.5, **_doc(
        "Delay from the true pose to the sample (Tracker plus network: a few ms to ~10 ms)."))
    dropout: Number = Field(0.0, ge=0, le=0.5, **_doc(
        "Fraction of frames lost, at random.", unit="fraction"))
    rate_hz: Number | None = Field(None, ge=1, le=1000, **_doc(
        "Frame rate of the simulated stream; omitted = mocap.rate_hz."))


class Wind(_Model):
    """Simulated wind on the vehicles and the load."""

    steady_m_s: Vec3 = Field((0.0, 0.0, 0.0), **_doc("Steady wind velocity [x, y, z]."))
    gust_m_s: Number = Field(0.0, ge=0, le=20, **_doc(
        "Amplitude of a sinusoidal gust along the steady wind's direction (+x without one)."))
    gust_period_s: Number = Field(5.0, gt=0, le=600, **_doc("Period of the gust."))


class Sim(_Model):
    """Only the simulator reads this section; real flights ignore it."""

    seed: Integer = Field(0, ge=0, le=2**32 - 1, **_doc(
        "Random seed (mocap noise, dropout).", unit="-"))
    start: Literal["on_ground", "hovering"] = Field("on_ground", **_doc(
        "on_ground: vehicles and load rest on the floor (the first task is a takeoff); "
        "hovering: the load hangs at rest at start_position_m (no takeoff; sim only)."))
    start_position_m: Vec3 | None = Field(None, **_doc(
        "Load position at the start: required for hovering; on_ground: z = 0, omitted = "
        "[0, 0, 0]."))
    initial_swing_deg: Number = Field(0.0, ge=0, le=60, **_doc(
        "Hovering only: initial swing of the load along +x."))
    load_drag_n_s2_m2: Number | None = Field(None, ge=0, le=1, **_doc(
        "Quadratic air-drag coefficient of the load, F = -k |v| v; omitted = the simulator's "
        "default."))
    disturbances: tuple[Disturbance, ...] = Field((), **_doc(
        "Pokes at mission times.", type_="list of mappings"))
    mocap: SimMocap = Field(default_factory=SimMocap, **_doc(
        "Simulated mocap.", type_="mapping"))
    wind: Wind = Field(default_factory=Wind, **_doc("Simulated wind.", type_="mapping"))


# --------------------------------------------------------------------------------------------
# Mission
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskTiming:
    """What the loader knows statically about one task.

    Positions are the load's; a component is None where it depends on the flight (e.g. x, y
    after a takeoff from wherever the vehicles stood). Times are None once any earlier
    duration is unknown.
    """

    index: int
    kind: str
    start_s: float | None
    duration_s: float | None
    start_position_m: tuple[float | None, float | None, float | None]
    end_position_m: tuple[float | None, float | None, float | None]


class Mission(_Model):
    """A validated mission: frozen, defaults filled, cross-checked."""

    name: Text = Field(..., min_length=1, max_length=80, **_doc("Mission name."))
    description: Text = Field("", max_length=4000, **_doc("Free text: what the mission shows."))
    vehicles: tuple[Vehicle, ...] = Field(..., min_length=1, max_length=8, **_doc(
        "The quadrotors (1..8); their order is the order of load.cable_lengths_m.",
        type_="list of mappings"))
    load: Load = Field(..., **_doc("The suspended load.", type_="mapping"))
    gains: Gains = Field(default_factory=Gains, **_doc("Outer-loop gains.", type_="mapping"))
    control: Control = Field(default_factory=Control, **_doc(
        "Loop rate, failsafes, failure criteria.", type_="mapping"))
    mocap: Mocap = Field(default_factory=Mocap, **_doc("Motion capture.", type_="mapping"))
    tasks: tuple[Task, ...] = Field(..., min_length=1, max_length=1000, **_doc(
        "What to fly, in order; each task has a kind.", type_="list of mappings"))
    sim: Sim = Field(default_factory=Sim, **_doc("Simulator only.", type_="mapping"))

    _timeline: tuple[TaskTiming, ...] = PrivateAttr(default=())

    @model_validator(mode="after")
    def _cross_check(self) -> "Mission":
        timeline, problems = _analyse(self)
        if problems:
            raise MissionError([Issue(loc, message) for loc, message in problems])
        self._timeline = timeline
        return self

    @property
    def vehicle_names(self) -> tuple[str, ...]:
        """Vehicle names in mission order."""
        return tuple(v.name for v in self.vehicles)

    @property
    def timeline(self) -> tuple[TaskTiming, ...]:
        """Per task: start time, duration and load positions, where known before flight."""
        return self._timeline

    @property
    def task_durations_s(self) -> tuple[float | None, ...]:
        """Duration of each task in seconds (None: depends on the flight)."""
        return tuple(t.duration_s for t in self._timeline)

    @property
    def task_start_times_s(self) -> tuple[float | None, ...]:
        """Mission time at which each task starts (None after an unknown duration)."""
        return tuple(t.start_s for t in self._timeline)

    @property
    def duration_s(self) -> float | None:
        """Total mission time, or None if any task's duration is unknown."""
        durations = self.task_durations_s
        return None if any(d is None for d in durations) else float(sum(durations))

    def hover_offsets_m(self) -> tuple[tuple[float, float, float], ...]:
        """Vehicle position minus load position at hover, per vehicle (world ENU, metres).

        One vehicle: straight above, (0, 0, L). n >= 2: vehicles[i] at azimuth
        formation_axis_deg + 360 i / n, cable at formation_half_angle_deg from the vertical.
        """
        return _hover_offsets(self)


# --------------------------------------------------------------------------------------------
# Cross-field analysis
# --------------------------------------------------------------------------------------------


def _hover_offsets(m: Mission) -> tuple[tuple[float, float, float], ...]:
    n = len(m.vehicles)
    lengths = m.load.cable_lengths_m
    if n == 1:
        return ((0.0, 0.0, float(lengths[0])),)
    alpha = math.radians(m.load.formation_half_angle_deg)
    out = []
    for i, length in enumerate(lengths[:n]):
        azimuth = math.radians(m.load.formation_axis_deg) + 2.0 * math.pi * i / n
        horizontal = length * math.sin(alpha)
        out.append((horizontal * math.cos(azimuth), horizontal * math.sin(azimuth),
                    length * math.cos(alpha)))
    return tuple(out)


def _link_key(url: str) -> tuple[str, ...]:
    # Two listeners on one port would share one link: each would fuse the other's mocap.
    match = _NET_URL_RE.match(url)
    if match and match.group(1).endswith("in"):
        return (match.group(1)[:3], match.group(3))
    return (url,)


def _fmt_pos(pos) -> str:
    return "(" + ", ".join("?" if c is None else f"{c:g}" for c in pos) + ")"


def _circle_entry(problem, here: Path, pos, previous: str, task: CircleTask, n: int,
                  axis_rad: float) -> float | None:
    """Check the load is on the circle where it starts; return the start phase (None: unknown).

    Mirrors the runner: one vehicle starts at the load's own azimuth; a formation needs the
    load at an azimuth where it is radial (axis + k 2 pi / n), else the runner would insert
    an entry move.
    """
    r, h = task.radius_m, task.height_m
    cx, cy = task.centre_m
    tol = POSITION_JUMP_TOLERANCE_M
    if pos[2] is not None and abs(pos[2] - h) > tol:
        problem(here + ("height_m",), f"the load is at z = {pos[2]:g} after {previous}, not at "
                                      f"the circle's height_m: add a waypoint first")
        return None
    if pos[0] is None or pos[1] is None:
        return None
    dx, dy = pos[0] - cx, pos[1] - cy
    if abs(math.hypot(dx, dy) - r) > tol:
        problem(here + ("centre_m",),
                f"the load starts {math.hypot(dx, dy):.2f} m from centre_m, not on the circle "
                f"(radius_m {r:g}); it is at {_fmt_pos(pos)} after {previous}: add a waypoint "
                f"to a point of the circle, e.g. [{cx + r:g}, {cy:g}, {h:g}]")
        return None
    phase = math.atan2(dy, dx)
    if n >= 2:
        sym = 2.0 * math.pi / n
        k = round((phase - axis_rad) / sym)
        radial = axis_rad + k * sym
        if abs(phase - radial) * r > tol:
            x, y = cx + r * math.cos(axis_rad), cy + r * math.sin(axis_rad)
            problem(here + ("centre_m",),
                    f"the formation must be radial where the circle starts: the load at an "
                    f"azimuth of formation_axis_deg + k {360 / n:g} deg from centre_m, e.g. "
                    f"[{x:.3g}, {y:.3g}, {h:g}]; it is at {math.degrees(phase):.1f} deg")
            return None
        phase = radial
    return phase


VERTICAL_PAUSE_S = 0.5  # the pause inside take-off and land (offboard.core.trajectories)
MAX_VERTICAL_ACCEL_M_S2 = 4.0  # the controller's vertical limit (control.VehicleLimits)


def _analyse(m: Mission) -> tuple[tuple[TaskTiming, ...], list[tuple[Path, str]]]:
    """All cross-field checks; returns the static timeline and (path, message) problems."""
    problems: list[tuple[Path, str]] = []

    def problem(loc: Path, message: str) -> None:
        problems.append((loc, message))

    n = len(m.vehicles)
    load = m.load

    # --- names, bodies, links -------------------------------------------------------------
    names: dict[str, int] = {}
    bodies: dict[str, str] = {}
    links: dict[tuple[str, ...], int] = {}
    for i, v in enumerate(m.vehicles):
        here = ("vehicles", i)
        if v.name == "load":
            problem(here + ("name",), "'load' is reserved for the load (sim.disturbances[].body)")
        elif v.name in names:
            problem(here + ("name",), f"duplicate vehicle name {v.name!r} "
                                      f"(also vehicles[{names[v.name]}])")
        names.setdefault(v.name, i)
        if v.mocap_body in bodies:
            problem(here + ("mocap_body",), f"duplicate mocap body {v.mocap_body!r} "
                                            f"(also {bodies[v.mocap_body]})")
        bodies.setdefault(v.mocap_body, f"vehicles[{i}]")
        key = _link_key(v.connection)
        if key in links:
            problem(here + ("connection",), f"expected one link per vehicle, got the same as "
                                            f"vehicles[{links[key]}] ({v.connection})")
        links.setdefault(key, i)
    if load.mocap_body in bodies:
        problem(("load", "mocap_body"), f"duplicate mocap body {load.mocap_body!r} "
                                        f"(also {bodies[load.mocap_body]})")

    # --- load geometry ----------------------------------------------------------------------
    geometry_ok = len(load.cable_lengths_m) == n
    if not geometry_ok:
        problem(("load", "cable_lengths_m"), f"expected {n} cable length(s), one per vehicle, "
                                             f"got {len(load.cable_lengths_m)}")
    if n == 1:
        for name in ("formation_half_angle_deg", "formation_axis_deg"):
            if name in load.model_fields_set:
                problem(("load", name), "only used with two or more vehicles: remove it")
    alpha = math.radians(load.formation_half_angle_deg) if n >= 2 else 0.0
    l_max = max(load.cable_lengths_m)

    # --- thrust ---------------------------------------------------------------------------
    for i, v in enumerate(m.vehicles):
        lim = v.limits
        here = ("vehicles", i)
        if lim.thrust_min >= lim.thrust_max:
            problem(here + ("limits", "thrust_max"),
                    f"expected a value > limits.thrust_min ({lim.thrust_min:g}), "
                    f"got {lim.thrust_max:g}")
            continue
        if not lim.thrust_min < v.hover_thrust < lim.thrust_max:
            problem(here + ("hover_thrust",),
                    f"expected a value between limits.thrust_min ({lim.thrust_min:g}) and "
                    f"limits.thrust_max ({lim.thrust_max:g}), got {v.hover_thrust:g}")
            continue
        # Hover with an equal share of the load: the cable pulls m_L g / n down and
        # m_L g tan(alpha) / n sideways (PX4 hover scaling, linear near hover).
        share = load.mass_kg / n
        needed = v.hover_thrust * math.hypot(v.mass_kg + share, share * math.tan(alpha)) / v.mass_kg
        if needed > lim.thrust_max:
            problem(("load", "mass_kg"),
                    f"vehicles[{i}] would need thrust {needed:.2f} to hover with its share of "
                    f"the load, above its limits.thrust_max ({lim.thrust_max:g})")

    # --- control, mocap ---------------------------------------------------------------------
    fence_min, fence_max = m.control.geofence.min_m, m.control.geofence.max_m
    fence_ok = True
    for axis, label in enumerate("xyz"):
        if fence_min[axis] >= fence_max[axis]:
            fence_ok = False
            problem(("control", "geofence", "max_m"),
                    f"expected {label} above min_m's ({fence_min[axis]:g}), "
                    f"got {fence_max[axis]:g}")
    if m.mocap.stale_after_s <= 1.0 / m.mocap.rate_hz:
        problem(("mocap", "stale_after_s"),
                f"expected more than one frame (1/rate_hz = {1.0 / m.mocap.rate_hz:.3g} s), "
                f"got {m.mocap.stale_after_s:g}")
    sim_rate = m.sim.mocap.rate_hz if m.sim.mocap.rate_hz is not None else m.mocap.rate_hz
    if m.mocap.stale_after_s <= 1.0 / sim_rate and m.sim.mocap.rate_hz is not None:
        problem(("sim", "mocap", "rate_hz"),
                f"expected a rate above 1/mocap.stale_after_s "
                f"({1.0 / m.mocap.stale_after_s:.3g} Hz), got {sim_rate:g}")

    max_speed = min(v.limits.max_speed_m_s for v in m.vehicles)
    tilt_max_deg = min(v.limits.tilt_max_deg for v in m.vehicles)
    offsets = _hover_offsets(m) if geometry_ok else ()

    def fence(loc: Path, pos, what: str) -> None:
        """Load at pos and the vehicles at their hover offsets inside the geofence."""
        if not fence_ok:
            return
        points = [("the load", (0.0, 0.0, 0.0))]
        points += [(f"vehicles[{i}]", off) for i, off in enumerate(offsets)]
        for who, off in points:
            for axis, label in enumerate("xyz"):
                if pos[axis] is None:
                    continue
                c = pos[axis] + off[axis]
                if not fence_min[axis] - 1e-9 <= c <= fence_max[axis] + 1e-9:
                    problem(loc, f"{what} puts {who} at {label} = {c:.2f} m, outside "
                                 f"control.geofence [{fence_min[axis]:g}, {fence_max[axis]:g}]")
                    return

    # --- sim start --------------------------------------------------------------------------
    sim = m.sim
    airborne = sim.start == "hovering"
    pos: tuple[float | None, float | None, float | None] = (None, None, None)
    if airborne:
        if sim.start_position_m is None:
            problem(("sim", "start"), "hovering needs sim.start_position_m (the load's position)")
        else:
            pos = tuple(float(c) for c in sim.start_position_m)
            if pos[2] < 0.2:
                problem(("sim", "start_position_m"),
                        f"expected the hovering load at z >= 0.2, got {pos[2]:g}")
            fence(("sim", "start_position_m"), pos, "the start position")
    else:
        if sim.start_position_m is not None and sim.start_position_m[2] != 0:
            problem(("sim", "start_position_m"),
                    f"expected z = 0 on_ground (the load rests on the floor), "
                    f"got {sim.start_position_m[2]:g}")
        if sim.initial_swing_deg > 0:
            problem(("sim", "initial_swing_deg"),
                    "needs sim.start: hovering (on_ground the load rests on the floor)")
    if sim.initial_swing_deg >= m.control.swing_limit_deg:
        problem(("sim", "initial_swing_deg"),
                f"expected less than control.swing_limit_deg ({m.control.swing_limit_deg:g}), "
                f"got {sim.initial_swing_deg:g}")

    # --- tasks ------------------------------------------------------------------------------
    timeline: list[TaskTiming] = []
    t_now: float | None = 0.0
    task_names: dict[str, int] = {}
    previous = "the start"

    def jump_check(loc: Path, target, what: str) -> None:
        known = [(a, b) for a, b in zip(pos, target) if a is not None]
        if not known:
            return
        gap = math.sqrt(sum((a - b) ** 2 for a, b in known))
        if gap > POSITION_JUMP_TOLERANCE_M:
            problem(loc, f"{what} is {gap:.2f} m from where {previous} leaves the load "
                         f"{_fmt_pos(pos)}: move it there with a waypoint first "
                         f"(profile step for a deliberate jump)")

    def vertical_check(loc: Path, duration_s: float, load_height_m: float, what: str) -> None:
        # Take-off and land move the load reference in two quintic segments (vehicles to the
        # taut cable, then the load) split by a 0.5 s pause (offboard.core.trajectories._Vertical);
        # a quintic over d metres in T seconds peaks at 10/sqrt(3) d / T^2. Above the
        # controller's vertical limit the cable geometry nears free fall and cannot be flown.
        n_veh = len(m.vehicles)
        alpha = math.radians(load.formation_half_angle_deg) if n_veh > 1 else 0.0
        d_a = min(load.cable_lengths_m) * math.cos(alpha)
        d_b = max(load_height_m, 1e-3)
        total = d_a + d_b
        need = VERTICAL_PAUSE_S + total * math.sqrt(10.0 / math.sqrt(3.0) / (
            MAX_VERTICAL_ACCEL_M_S2 * min(d_a, d_b)))
        if duration_s < need:
            problem(loc, f"expected at least {need:.1f} s: {what} {total:.2f} m in "
                         f"{duration_s:g} s asks more than {MAX_VERTICAL_ACCEL_M_S2:g} m/s^2 "
                         f"of vertical acceleration")

    for i, task in enumerate(m.tasks):
        here: Path = ("tasks", i)
        if task.name is not None:
            if task.name in task_names:
                problem(here + ("name",), f"duplicate task name {task.name!r} "
                                          f"(also tasks[{task_names[task.name]}])")
            task_names.setdefault(task.name, i)

        if task.kind == "takeoff":
            if airborne:
                problem(here + ("kind",), "a takeoff needs the vehicles on the ground "
                                          "(at the start, or after a land)")
        elif not airborne:
            problem(here + ("kind",), f"a {task.kind} needs the vehicles in the air: "
                                      f"take off first")
            airborne = True  # one report, not one per following task

        start = pos
        duration: float | None = None
        end = pos

        if isinstance(task, TakeoffTask):
            duration = task.duration_s
            end = (pos[0], pos[1], task.height_m)
            climb_m = task.height_m + l_max
            if climb_m / task.duration_s > max_speed:
                problem(here + ("duration_s",),
                        f"climbing {climb_m:.2f} m in {task.duration_s:g} s exceeds "
                        f"limits.max_speed_m_s ({max_speed:g})")
            fence(here + ("height_m",), end, "height_m")
            vertical_check(here + ("duration_s",), task.duration_s, task.height_m, "climbing")
            airborne = True

        elif isinstance(task, HoldTask):
            duration = task.duration_s
            if task.position_m is not None:
                target = tuple(float(c) for c in task.position_m)
                jump_check(here + ("position_m",), target, "position_m")
                fence(here + ("position_m",), target, "position_m")
                end = target

        elif isinstance(task, WaypointTask):
            target = tuple(float(c) for c in task.to_m)
            fence(here + ("to_m",), target, "to_m")
            distance = (math.dist(pos, target) if all(c is not None for c in pos) else None)
            if task.profile == "step":
                for name in ("duration_s", "speed_m_s"):
                    if getattr(task, name) is not None:
                        problem(here + (name,), "a step waypoint has no move time: remove it "
                                                "(hold_s sets how long the task lasts)")
                if task.hold_s <= 0:
                    problem(here + ("hold_s",), "expected hold_s > 0 for a step waypoint "
                                                "(it is the task's duration), got 0")
                duration = task.hold_s
            else:
                factor = PEAK_SPEED_FACTOR[task.profile]
                move: float | None = None
                if task.duration_s is not None and task.speed_m_s is not None:
                    problem(here + ("speed_m_s",), "give duration_s or speed_m_s, not both")
                elif task.duration_s is None and task.speed_m_s is None:
                    problem(here, "expected duration_s (move time) or speed_m_s (peak speed)")
                elif task.duration_s is not None:
                    move = task.duration_s
                    if distance is not None and factor * distance / move > max_speed:
                        problem(here + ("duration_s",),
                                f"moving {distance:.2f} m in {move:g} s peaks at "
                                f"{factor * distance / move:.2f} m/s ({task.profile}), above "
                                f"limits.max_speed_m_s ({max_speed:g})")
                else:
                    if task.speed_m_s > max_speed:
                        problem(here + ("speed_m_s",),
                                f"expected at most limits.max_speed_m_s ({max_speed:g}), "
                                f"got {task.speed_m_s:g}")
                    if distance is not None:
                        move = factor * distance / task.speed_m_s
                duration = None if move is None else move + task.hold_s
            end = target

        elif isinstance(task, CircleTask):
            r, omega, h = task.radius_m, task.omega_rad_s, task.height_m
            cx, cy = task.centre_m
            phase0 = _circle_entry(problem, here, pos, previous, task, n,
                                   math.radians(load.formation_axis_deg))
            sweep = 2.0 * math.pi * task.revolutions
            if omega * task.spin_up_s > sweep:
                problem(here + ("spin_up_s",),
                        f"expected at most 2 pi revolutions / omega_rad_s = {sweep / omega:.3g} "
                        f"s (the ramps must fit in the turns), got {task.spin_up_s:g}")
            duration = sweep / omega + task.spin_up_s
            end = ((None, None, h) if phase0 is None else
                   (cx + r * math.cos(phase0 + sweep), cy + r * math.sin(phase0 + sweep), h))
            # Steady cable tilt of the circle (eqs. 19-23): beta = atan(r omega^2 / g).
            beta = math.atan(r * omega**2 / GRAVITY_M_S2)
            if n == 1:
                inner = r - l_max * math.sin(beta)
                outer = max(r, inner)
                if inner <= 0:
                    problem(here + ("radius_m",),
                            f"the vehicle's orbit r - L sin(beta) = {inner:.3f} m is not > 0 "
                            f"(beta = atan(r omega^2/g) = {math.degrees(beta):.1f} deg): "
                            f"increase radius_m or lower omega_rad_s")
            else:
                # vehicles[0] flies outside at r + L sin(alpha - beta) (eq. 21).
                outer = r + l_max * math.sin(alpha - beta)
                if alpha + beta >= math.pi / 2:
                    problem(here + ("omega_rad_s",),
                            f"the inner cable would tilt alpha + beta = "
                            f"{math.degrees(alpha + beta):.1f} deg >= 90 deg")
                else:
                    inner = r - l_max * math.sin(alpha + beta)
                    if inner <= 0:
                        problem(here + ("radius_m",),
                                f"the inner vehicle's orbit r - L sin(alpha + beta) = "
                                f"{inner:.3f} m is not > 0 (alpha {math.degrees(alpha):.1f} "
                                f"deg, beta {math.degrees(beta):.1f} deg): increase radius_m, "
                                f"lower omega_rad_s or formation_half_angle_deg")
            if math.degrees(beta) > tilt_max_deg:
                problem(here + ("omega_rad_s",),
                        f"the circle tilts the cables (and the vehicles) "
                        f"{math.degrees(beta):.1f} deg, above limits.tilt_max_deg "
                        f"({tilt_max_deg:g})")
            speed = max(r, outer) * omega
            if speed > max_speed:
                problem(here + ("omega_rad_s",),
                        f"the circle needs {speed:.2f} m/s, above limits.max_speed_m_s "
                        f"({max_speed:g})")
            if fence_ok:
                reach = max(r, outer)
                for axis, (c, label) in enumerate(((cx, "x"), (cy, "y"))):
                    if c - reach < fence_min[axis] or c + reach > fence_max[axis]:
                        problem(here + ("radius_m",),
                                f"the circle reaches {label} = {c - reach:.2f}..{c + reach:.2f} "
                                f"m, outside control.geofence [{fence_min[axis]:g}, "
                                f"{fence_max[axis]:g}]")
                        break
                fence(here + ("height_m",), (None, None, h), "height_m")

        elif isinstance(task, LandTask):
            duration = task.duration_s
            if pos[2] is not None:
                vertical_check(here + ("duration_s",), task.duration_s, pos[2], "landing")
            end = (pos[0], pos[1], 0.0)
            airborne = False

        last_switch = -1.0
        for j, switch in enumerate(task.switches):
            sloc = here + ("switches", j, "at_s")
            if switch.at_s <= last_switch:
                problem(sloc, f"expected at_s after the previous switch's ({last_switch:g}), "
                              f"got {switch.at_s:g}")
            elif duration is not None and switch.at_s >= duration:
                problem(sloc, f"expected at_s within the task's duration (< {duration:g} s), "
                              f"got {switch.at_s:g}")
            last_switch = switch.at_s

        timeline.append(TaskTiming(i, task.kind, t_now, duration, start, end))
        t_now = None if (t_now is None or duration is None) else t_now + duration
        pos = end
        previous = f"tasks[{i}] ({task.kind})"

    if airborne:
        problem(("tasks", len(m.tasks) - 1, "kind"), "the mission must end with a land task")

    # --- disturbances -------------------------------------------------------------------
    known_bodies = ["load", *(name for name in names if name != "load")]
    for j, d in enumerate(sim.disturbances):
        here = ("sim", "disturbances", j)
        if d.body not in known_bodies:
            problem(here + ("body",), f"expected one of {', '.join(known_bodies)}, "
                                      f"got {show_value(d.body)}")
        has_impulse, has_swing = d.impulse_n_s is not None, d.swing_deg is not None
        if has_impulse == has_swing:
            problem(here, "expected impulse_n_s or swing_deg (exactly one)")
        if has_swing and d.body in names:
            problem(here + ("swing_deg",), "swing_deg is for the load; use impulse_n_s for a "
                                           "vehicle")
        if "direction_deg" in d.model_fields_set and not has_swing:
            problem(here + ("direction_deg",), "direction_deg goes with swing_deg")
        if has_swing and d.swing_deg >= m.control.swing_limit_deg:
            problem(here + ("swing_deg",),
                    f"expected less than control.swing_limit_deg "
                    f"({m.control.swing_limit_deg:g}) or the mission fails at once, "
                    f"got {d.swing_deg:g}")
        if t_now is not None and d.at_s >= t_now:
            problem(here + ("at_s",), f"expected at_s within the mission (< {t_now:.1f} s), "
                                      f"got {d.at_s:g}")

    return tuple(timeline), problems
