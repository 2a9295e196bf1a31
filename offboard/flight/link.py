"""The MAVSDK edge for ONE vehicle: connection, telemetry, commands, setpoints, mocap forwarding.

Thin on purpose: no control logic, no watchdog (the application owns both). One
:class:`VehicleLink` owns one ``mavsdk.asyncio.Mavsdk`` instance with one connection, so that
untargeted messages (vision/odometry) reach only that vehicle (FACTS.md section 2).

How each kind of call reaches MAVSDK, and why (MAVSDK 4.1 native binding, measured on this
machine; see ``benchmarks/bench_link.py`` and the tests):

* **setpoints** (:meth:`VehicleLink.send_attitude`): the *blocking* ``Offboard.set_attitude`` of
  the plugin, called directly on the event-loop thread. It does not wait for anything: it
  serialises SET_ATTITUDE_TARGET, sends it on the caller's thread, restarts MAVSDK's 20 Hz
  resend timer and returns. Measured (``benchmarks/bench_link.py``, 2 shared CPUs, 50 Hz):
  median 0.1-0.2 ms a call (20 us in a tight loop), call-to-receive at the vehicle 0.2-0.3 ms
  median and about 1 ms p99, the same while a param read of an unknown name, a command and a
  saturated default executor are in flight. A dedicated one-thread executor measured 2-3x
  slower (0.35-0.6 ms median a call: the hop and the wake-up back to the loop), with no gain
  in the tail; the default executor would queue setpoints behind ACK-waiting calls for seconds
  (FACTS.md). ``setpoint_executor=`` still takes the call off the loop thread if wanted; that
  executor is then used for setpoints only.
* **commands** (arm, disarm, land, hold, start/stop offboard): the plugins' callback variants
  (``arm_async`` etc.), turned into asyncio futures. No thread waits for the ACK, so a slow
  vehicle cannot use up a thread pool.
* **parameters**: MAVSDK 4.1 has only blocking param calls, so they run on a small executor of
  this link's own (not the default one). A read of an unknown name blocks one of its threads
  for about 3 s (MAVSDK's own retries); the awaiting coroutine still times out when asked.
* **mocap** (:meth:`VehicleLink.send_vision_pose`): blocking
  ``Mocap.set_vision_position_estimate``, direct, as for setpoints (it only sends).
* **telemetry**: the plugin's callback subscriptions, each coalesced to its latest value: the
  callback (MAVSDK's thread) stores the value and schedules one delivery on the loop unless
  one is already pending. ``TelemetryAsync``'s subscriptions put every value in an unbounded
  queue instead, which a stalled loop lets grow (and then applies stale values one by one);
  here at most one value per topic waits, whatever the stall (``telemetry_coalesced`` counts
  the ones replaced before the loop saw them).

MAVSDK's own log is routed to the ``logging`` logger ``"mavsdk"``, or to the application's sink
(:func:`set_mavsdk_log_sink`), each line with the vehicle it concerns: ``mavsdk.log_subscribe``
is process-wide, so the lines are told apart by the thread that logs them (one per Mavsdk
instance, bound at connect) or the system id they name; nothing goes to stdout.

Frames: MAVSDK speaks NED/FRD. Conversions go through :mod:`offboard.core.frames` only. The
snapshot keeps MAVSDK's NED values under ``_ned`` names and offers ENU/FLU views.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import re
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.mocap import (AngleBody, Covariance, Mocap, MocapError, PositionBody,
                                  VisionPositionEstimate)
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError, OffboardResult
from mavsdk.plugins.info import Info, InfoError
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from offboard.core.control import AttitudeSetpoint
from offboard.core.frames import (ned_to_enu, quat_ned_frd_to_enu_flu, to_mavsdk_attitude,
                                  vision_pose_ned_frd)

__all__ = [
    "VehicleLink",
    "LinkSnapshot",
    "LinkError",
    "LinkTimeout",
    "CommandFailed",
    "route_mavsdk_log",
    "set_mavsdk_log_sink",
]

MAVSDK_LOGGER_NAME = "mavsdk"
DEFAULT_COMMAND_TIMEOUT_S = 3.0   # MAVSDK itself gives up on an unanswered command after ~2 s
DEFAULT_PARAM_TIMEOUT_S = 5.0     # MAVSDK gives up on an unanswered param read after ~3 s
CLOSE_WAIT_S = 5.0                # how long close() waits for blocking calls still in MAVSDK

_NAN = float("nan")


# --------------------------------------------------------------------------- errors

class LinkError(RuntimeError):
    """Something went wrong on one vehicle's link; the message names vehicle and URL."""


class LinkTimeout(LinkError, TimeoutError):
    """No answer in time (connection, command ACK, parameter)."""


class CommandFailed(LinkError):
    """The vehicle or MAVSDK answered, and the answer was not success. ``result`` is MAVSDK's."""

    def __init__(self, message: str, result: Any = None):
        super().__init__(message)
        self.result = result


# --------------------------------------------------------------------------- MAVSDK log

_LOG_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}
_SYSID_IN_LINE = re.compile(r"\bsystem (?:ID: )?(\d+)", re.IGNORECASE)

MavsdkLogSink = Callable[[int, str, Optional[str]], None]   # (level, message, vehicle or None)


class _MavsdkLogRouter:
    """MAVSDK's log, each line with the vehicle it concerns (process-wide: ``log_subscribe``
    holds one callback for every Mavsdk instance).

    MAVSDK 4.1 logs almost everything of one Mavsdk instance (hence one vehicle here) from one
    thread of its own, whose first line is "New system on: ADDR (system ID: N)" when the
    vehicle is first heard (measured). :meth:`VehicleLink.connect` announces itself
    (:meth:`expect`) and connects alone until that line has bound the instance's thread to it.
    Lines from an unbound thread that name a system id owned by exactly one link go to that
    link (and bind the thread); the rest are the process's ("mavsdk", source None).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._thread_owner: dict[int, str] = {}
        self._sysid_owner: dict[int, set[str]] = {}
        self._expect: Optional[tuple[str, int, threading.Event]] = None
        self.logger = logging.getLogger(MAVSDK_LOGGER_NAME)
        self.sink: Optional[MavsdkLogSink] = None
        self.lines = 0

    def expect(self, name: Optional[str]) -> threading.Event:
        """The next line from an unbound MAVSDK thread is `name`'s (None: stop expecting).
        Lines from the calling thread itself (MAVSDK's constructor logs there) go to `name`
        but do not bind it."""
        bound = threading.Event()
        with self._lock:
            self._expect = None if name is None else (name, threading.get_native_id(), bound)
        return bound

    def own_sysid(self, name: str, sysid: int) -> None:
        with self._lock:
            self._sysid_owner.setdefault(int(sysid), set()).add(name)

    def forget(self, name: str) -> None:
        with self._lock:
            for tid in [t for t, n in self._thread_owner.items() if n == name]:
                del self._thread_owner[tid]
            for owners in self._sysid_owner.values():
                owners.discard(name)

    def source_of(self, message: str) -> Optional[str]:
        """The vehicle a line logged now, on this thread, concerns (binds as a side effect)."""
        tid = threading.get_native_id()
        with self._lock:
            source = self._thread_owner.get(tid)
            if source is not None:
                return source
            if self._expect is not None:
                name, caller, bound = self._expect
                if tid != caller and _foreign_thread():
                    self._thread_owner[tid] = name
                    bound.set()
                return name
            m = _SYSID_IN_LINE.search(message)
            if m is not None:
                owners = self._sysid_owner.get(int(m.group(1)), set())
                if len(owners) == 1:
                    source = next(iter(owners))
                    self._thread_owner[tid] = source
            return source

    def on_log(self, level, message: str, file: Optional[str], line: int) -> bool:
        # Runs on MAVSDK's threads. True = no default (stdout) output.
        try:
            self.lines += 1
            py_level = _LOG_LEVELS.get(int(level), logging.INFO)
            source = self.source_of(message)
            sink = self.sink
            if sink is not None:
                sink(py_level, message, source)
            elif self.logger.isEnabledFor(py_level):
                self.logger.log(py_level, "%s%s", f"{source}: " if source else "", message)
        except Exception:  # noqa: BLE001 - never raise into MAVSDK
            pass
        return True


def _foreign_thread() -> bool:
    """True on a thread Python did not start (MAVSDK's own), not on an executor's."""
    return type(threading.current_thread()).__name__ == "_DummyThread"


_router = _MavsdkLogRouter()
_log_route_lock = threading.Lock()
_log_routed = False


def route_mavsdk_log(logger: Optional[logging.Logger] = None) -> None:
    """Send MAVSDK's log to ``logger`` (default ``logging.getLogger("mavsdk")``), not stdout,
    each line prefixed with the vehicle it concerns when known.

    Process-wide (``mavsdk.log_subscribe`` holds a single callback). Called by
    :meth:`VehicleLink.connect`; calling it again only replaces the target logger.
    """
    global _log_routed
    with _log_route_lock:
        _router.logger = logger or logging.getLogger(MAVSDK_LOGGER_NAME)
        mavsdk.log_subscribe(_router.on_log)
        _log_routed = True


def set_mavsdk_log_sink(sink: Optional[MavsdkLogSink]) -> None:
    """Hand every MAVSDK line to ``sink(level, message, vehicle_name_or_None)`` instead of the
    logger (called on MAVSDK's threads: keep it short and thread-safe). None: the logger again.
    """
    _router.sink = sink
    _ensure_log_routed()


def _ensure_log_routed() -> None:
    if not _log_routed:
        route_mavsdk_log()


_connect_locks: "weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, asyncio.Lock]" = \
    weakref.WeakKeyDictionary()


def _connect_lock() -> asyncio.Lock:
    loop = asyncio.get_running_loop()
    lock = _connect_locks.get(loop)
    if lock is None:
        lock = _connect_locks[loop] = asyncio.Lock()
    return lock


# --------------------------------------------------------------------------- snapshot

@dataclass(frozen=True)
class LinkSnapshot:
    """What the link last heard from its vehicle. ``None`` = not heard yet.

    ``age_s`` is the time since the most recent telemetry update of any kind, ``position_age_s``
    since the last position (``inf`` when never), both on the link's clock.
    """

    name: str
    connected: bool
    armed: Optional[bool]
    flight_mode: str                     # MAVSDK's decoding of PX4's custom mode, e.g. "OFFBOARD"
    is_offboard: bool
    landed_state: str                    # "ON_GROUND", "IN_AIR", "TAKING_OFF", "LANDING", "UNKNOWN"
    in_air: Optional[bool]
    position_ned_m: Optional[tuple[float, float, float]]
    velocity_ned_m_s: Optional[tuple[float, float, float]]
    attitude_q_ned: Optional[tuple[float, float, float, float]]   # body FRD -> world NED, wxyz
    battery_voltage_v: Optional[float]
    battery_remaining_percent: Optional[float]
    is_armable: Optional[bool]
    local_position_ok: Optional[bool]
    age_s: float
    position_age_s: float
    mode_age_s: float = math.inf         # since armed / flight mode were last reported

    @property
    def position_enu_m(self) -> Optional[tuple[float, float, float]]:
        return None if self.position_ned_m is None else ned_to_enu(self.position_ned_m)

    @property
    def velocity_enu_m_s(self) -> Optional[tuple[float, float, float]]:
        return None if self.velocity_ned_m_s is None else ned_to_enu(self.velocity_ned_m_s)

    @property
    def attitude_q_enu(self) -> Optional[tuple[float, float, float, float]]:
        """Body FLU -> world ENU, wxyz."""
        return None if self.attitude_q_ned is None else quat_ned_frd_to_enu_flu(self.attitude_q_ned)


def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def _resolve(fut: asyncio.Future, value: Any) -> None:
    if not fut.done():
        fut.set_result(value)


# --------------------------------------------------------------------------- the link

class VehicleLink:
    """MAVSDK edge for one vehicle. Create, ``await connect()``, use, ``await close()``.

    ``logger`` gets this link's own messages. ``setpoint_executor``: ``None`` (default) sends
    setpoints straight from the event-loop thread (see the module docstring); an executor makes
    :meth:`send_attitude` go through it instead. ``clock`` (seconds, monotonic) stamps telemetry
    and setpoints for the ages reported by :meth:`snapshot` and :meth:`last_setpoint_age_s`.
    """

    def __init__(self, name: str, connection_url: str, logger: logging.Logger,
                 setpoint_executor: Optional[concurrent.futures.Executor] = None,
                 *, clock: Callable[[], float] = time.monotonic):
        self.name = name
        self.connection_url = connection_url
        self._log = logger
        self._setpoint_executor = setpoint_executor
        self._clock = clock

        self._mavsdk: Optional[Mavsdk] = None
        self._system = None
        self._telemetry: Optional[TelemetryAsync] = None   # one-shot reads (seeding)
        self._telemetry_cb: Optional[Telemetry] = None     # the subscriptions
        self.telemetry_coalesced = 0   # values replaced by a newer one before the loop ran
        self._action: Optional[Action] = None
        self._offboard: Optional[Offboard] = None   # kept for the link's lifetime (FACTS.md)
        self._mocap: Optional[Mocap] = None
        self._param: Optional[Param] = None
        self._param_executor: Optional[concurrent.futures.ThreadPoolExecutor] = None
        self._in_mavsdk: set[concurrent.futures.Future] = set()   # blocking calls under way
        self._tasks: list[asyncio.Task] = []
        self._closed = False
        self._offboard_dropped = False
        self.system_id: Optional[int] = None     # MAVLink system id, once connected

        self._connected = False
        self._armed: Optional[bool] = None
        self._flight_mode = FlightMode.UNKNOWN
        self._landed_state = LandedState.UNKNOWN
        self._in_air: Optional[bool] = None
        self._position_ned: Optional[tuple[float, float, float]] = None
        self._velocity_ned: Optional[tuple[float, float, float]] = None
        self._attitude_q_ned: Optional[tuple[float, float, float, float]] = None
        self._battery_v: Optional[float] = None
        self._battery_pct: Optional[float] = None
        self._is_armable: Optional[bool] = None
        self._local_position_ok: Optional[bool] = None
        self._last_update_t: Optional[float] = None
        self._last_position_t: Optional[float] = None
        self._last_mode_t: Optional[float] = None     # armed / flight mode (heartbeats)
        self._last_setpoint_t: Optional[float] = None

        self.setpoints_sent = 0
        self.setpoints_rejected = 0
        self.vision_sent = 0

    def __repr__(self) -> str:
        return f"VehicleLink({self.name!r}, {self.connection_url!r})"

    @property
    def _who(self) -> str:
        return f"vehicle {self.name!r} ({self.connection_url})"

    # ------------------------------------------------------------------ connection

    async def connect(self, timeout_s: float = 10.0) -> None:
        """Open the connection and wait up to ``timeout_s`` for the autopilot's heartbeat.

        Raises :class:`LinkTimeout` if no autopilot is heard, :class:`LinkError` if the URL
        cannot be opened. The link is closed again on failure.
        """
        if self._closed:
            raise LinkError(f"{self._who}: link is closed")
        if self._mavsdk is not None:
            raise LinkError(f"{self._who}: connect() called twice")
        _ensure_log_routed()
        try:
            # One link at a time until MAVSDK's thread of this instance has logged its first
            # line, so that the line binds that thread to this vehicle (see _MavsdkLogRouter)
            async with _connect_lock():
                bound = _router.expect(self.name)
                try:
                    self._mavsdk = Mavsdk(Configuration.create_with_component_type(
                        ComponentType.GROUND_STATION))
                    try:
                        await asyncio.wait_for(
                            self._mavsdk.add_any_connection(self.connection_url), timeout_s)
                    except MavsdkConnectionError as e:
                        raise LinkError(f"{self._who}: cannot open connection: {e}") from e
                    except TimeoutError as e:
                        raise LinkTimeout(f"{self._who}: opening the connection took more "
                                          f"than {timeout_s} s") from e
                    first = asyncio.ensure_future(self._mavsdk.first_autopilot(
                        timeout_s=timeout_s))
                    while not bound.is_set() and not first.done():
                        await asyncio.sleep(0.005)
                finally:
                    _router.expect(None)
            system = await first
            if system is None:
                raise LinkTimeout(f"{self._who}: no autopilot heartbeat within {timeout_s} s")
            self._attach(system)
            self._connected = bool(await system.is_connected())
            await self._seed_from_heartbeat()
            self.system_id = int(await system.get_system_id())
            _router.own_sysid(self.name, self.system_id)
        except BaseException:
            await self.close()
            raise
        self._log.info("%s: connected (system id %d)", self._who, self.system_id)

    def _attach(self, system) -> None:
        self._system = system
        raw = system._system   # the blocking mavsdk.System behind the asyncio wrapper
        self._telemetry = TelemetryAsync(system)
        self._action = Action(raw)
        self._offboard = Offboard(raw)
        self._mocap = Mocap(raw)
        self._param = Param(raw)
        self._param_executor = concurrent.futures.ThreadPoolExecutor(
            max_workers=3, thread_name_prefix=f"link-{self.name}-param")
        tel = self._telemetry_cb = Telemetry(raw)
        watches = {
            "connection": (raw.subscribe_is_connected, self._on_connected),
            "armed": (tel.subscribe_armed, self._on_armed),
            "flight_mode": (tel.subscribe_flight_mode, self._on_flight_mode),
            "landed_state": (tel.subscribe_landed_state, self._on_landed_state),
            "in_air": (tel.subscribe_in_air, self._on_in_air),
            "position": (tel.subscribe_position_velocity_ned, self._on_position),
            "attitude": (tel.subscribe_attitude_quaternion, self._on_attitude),
            "battery": (tel.subscribe_battery, self._on_battery),
            "health": (tel.subscribe_health, self._on_health),
        }
        loop = asyncio.get_running_loop()
        for topic, (subscribe, apply) in watches.items():
            subscribe(self._latest(loop, topic, apply))

    async def _seed_from_heartbeat(self) -> None:
        """Armed and flight mode from MAVSDK's cache: a heartbeat has been seen by now, while
        the subscriptions only report the next one (up to 1 s later)."""
        tel = self._telemetry
        armed, mode = await asyncio.gather(tel.armed(), tel.flight_mode())
        if self._armed is None:
            self._armed = bool(armed)
        if self._flight_mode == FlightMode.UNKNOWN:
            self._flight_mode = FlightMode(mode)

    def _latest(self, loop, topic: str, apply) -> Callable:
        """A MAVSDK callback for `topic` that hands `apply(value, now)` the newest value on
        the loop thread: one delivery pending at most, a newer value replaces a waiting one."""
        lock = threading.Lock()
        slot = [None, False]   # the newest value, a delivery scheduled

        def deliver() -> None:   # loop thread
            with lock:
                value, slot[0], slot[1] = slot[0], None, False
            if self._closed:
                return
            now = self._clock()
            try:
                apply(value, now)
            except Exception:  # noqa: BLE001 - one bad value must not end the subscription
                self._log.exception("%s: telemetry %s: bad value %r", self._who, topic, value)
                return
            if topic != "connection":
                self._last_update_t = now

        def on_value(value, _user_data=None) -> None:   # MAVSDK's thread
            with lock:
                slot[0] = value
                if slot[1]:
                    self.telemetry_coalesced += 1
                    return
                slot[1] = True
            try:
                loop.call_soon_threadsafe(deliver)
            except RuntimeError:   # the loop is closed: nobody reads telemetry any more
                pass

        return on_value

    # telemetry appliers: (value, now) -> None, run on the loop thread
    def _on_connected(self, value: bool, now: float) -> None:
        if bool(value) != self._connected:
            self._log.warning("%s: %s", self._who, "connected" if value else "connection lost")
        self._connected = bool(value)

    def _on_armed(self, value: bool, now: float) -> None:
        self._armed = bool(value)
        self._last_mode_t = now

    def _on_flight_mode(self, value, now: float) -> None:
        self._flight_mode = FlightMode(value)
        self._last_mode_t = now

    def _on_landed_state(self, value, now: float) -> None:
        self._landed_state = LandedState(value)

    def _on_in_air(self, value: bool, now: float) -> None:
        self._in_air = bool(value)

    def _on_position(self, pv, now: float) -> None:
        p, v = pv.position, pv.velocity
        self._position_ned = (p.north_m, p.east_m, p.down_m)
        self._velocity_ned = (v.north_m_s, v.east_m_s, v.down_m_s)
        self._last_position_t = now

    def _on_attitude(self, q, now: float) -> None:
        self._attitude_q_ned = (q.w, q.x, q.y, q.z)

    def _on_battery(self, b, now: float) -> None:
        self._battery_v = b.voltage_v
        self._battery_pct = b.remaining_percent

    def _on_health(self, h, now: float) -> None:
        self._is_armable = bool(h.is_armable)
        self._local_position_ok = bool(h.is_local_position_ok)

    # ------------------------------------------------------------------ state

    def snapshot(self) -> LinkSnapshot:
        """The latest telemetry; cheap (no MAVSDK call), safe to call at 50 Hz."""
        now = self._clock()
        age = math.inf if self._last_update_t is None else now - self._last_update_t
        pos_age = math.inf if self._last_position_t is None else now - self._last_position_t
        mode_age = math.inf if self._last_mode_t is None else now - self._last_mode_t
        return LinkSnapshot(
            name=self.name,
            connected=self._connected and not self._closed,
            armed=self._armed,
            flight_mode=self._flight_mode.name,
            is_offboard=self._flight_mode == FlightMode.OFFBOARD,
            landed_state=self._landed_state.name,
            in_air=self._in_air,
            position_ned_m=self._position_ned,
            velocity_ned_m_s=self._velocity_ned,
            attitude_q_ned=self._attitude_q_ned,
            battery_voltage_v=self._battery_v,
            battery_remaining_percent=self._battery_pct,
            is_armable=self._is_armable,
            local_position_ok=self._local_position_ok,
            age_s=age,
            position_age_s=pos_age,
            mode_age_s=mode_age,
        )

    def last_setpoint_age_s(self) -> float:
        """Seconds since the last setpoint handed to MAVSDK (``inf`` before the first)."""
        if self._last_setpoint_t is None:
            return math.inf
        return self._clock() - self._last_setpoint_t

    # ------------------------------------------------------------------ commands

    def _require(self, plugin):
        if self._closed:
            raise LinkError(f"{self._who}: link is closed")
        if plugin is None:
            raise LinkError(f"{self._who}: " + ("offboard stream dropped" if
                                                 self._offboard_dropped else "not connected"))
        return plugin

    async def _command(self, what: str, start: Callable[[Callable], None], success,
                       timeout_s: float) -> None:
        """Run one MAVSDK ``*_async(callback)`` call as an awaitable with a timeout."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def on_result(result, _user_data=None) -> None:   # MAVSDK callback thread
            try:
                loop.call_soon_threadsafe(_resolve, fut, result)
            except RuntimeError:      # loop already closed: nobody is waiting any more
                pass

        start(on_result)
        try:
            result = await asyncio.wait_for(fut, timeout_s)
        except TimeoutError as e:
            raise LinkTimeout(f"{self._who}: {what}: no answer within {timeout_s} s") from e
        if result != success:
            name = getattr(result, "name", str(result))
            if name == "TIMEOUT":
                raise LinkTimeout(f"{self._who}: {what}: MAVSDK timed out waiting for the "
                                  f"vehicle's answer")
            raise CommandFailed(f"{self._who}: {what} failed: {name}", result)
        self._log.info("%s: %s done", self._who, what)

    async def arm(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        action = self._require(self._action)
        await self._command("arm", action.arm_async, ActionResult.SUCCESS, timeout_s)

    async def disarm(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        action = self._require(self._action)
        await self._command("disarm", action.disarm_async, ActionResult.SUCCESS, timeout_s)

    async def land(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        action = self._require(self._action)
        await self._command("land", action.land_async, ActionResult.SUCCESS, timeout_s)

    async def hold(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        action = self._require(self._action)
        await self._command("hold", action.hold_async, ActionResult.SUCCESS, timeout_s)

    def land_now_threadsafe(self) -> bool:
        """Send LAND from any thread, without the event loop (for the application's watchdog).

        Fire and forget: hands the command to MAVSDK (which retries it until ACKed or ~2 s)
        and returns at once; the outcome is only logged. Works while the loop is stuck, which
        is when MAVSDK's 20 Hz resend would otherwise keep PX4 in OFFBOARD (PX4 leaves
        OFFBOARD, and MAVSDK stops resending once it sees the mode change). Never raises;
        returns False if nothing was sent (not connected, closed, or MAVSDK refused).
        """
        action = self._action
        if action is None or self._closed:
            return False

        def on_result(result, _user_data=None) -> None:   # MAVSDK callback thread
            level = logging.INFO if result == ActionResult.SUCCESS else logging.ERROR
            self._log.log(level, "%s: emergency land: %s", self._who,
                          getattr(result, "name", result))

        try:
            action.land_async(on_result)
        except Exception as e:  # noqa: BLE001 - a failsafe path must not raise
            # e.g. the plugin destroyed by a close() racing this
            self._log.error("%s: emergency land not sent: %s", self._who, e)
            return False
        self._log.warning("%s: emergency land sent (from thread %s)", self._who,
                          threading.current_thread().name)
        return True

    async def start_offboard(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        """Switch to OFFBOARD. Setpoints must already be flowing (PX4 and MAVSDK both insist)."""
        offboard = self._require(self._offboard)
        if self._last_setpoint_t is None:
            raise CommandFailed(f"{self._who}: start_offboard: send setpoints first "
                                f"(send_attitude) - PX4 refuses OFFBOARD without a stream",
                                OffboardResult.NO_SETPOINT_SET)
        await self._command("start offboard", offboard.start_async, OffboardResult.SUCCESS,
                            timeout_s)

    def drop_offboard_stream(self) -> bool:
        """Stop every setpoint to this vehicle without sending anything: MAVSDK's 20 Hz resend
        of the last setpoint ends with its Offboard plugin, and :meth:`send_attitude` raises
        LinkError from now on. For a vehicle the application can no longer command (its link
        lost): PX4's own offboard-loss failsafe then acts after COM_OF_LOSS_T, whether the
        link is dead both ways or only from the vehicle. Returns False if already dropped."""
        offboard, self._offboard = self._offboard, None
        if offboard is None:
            return False
        offboard.destroy()
        self._offboard_dropped = True
        self._log.warning("%s: offboard setpoint stream dropped (no more setpoints)", self._who)
        return True

    async def stop_offboard(self, timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        """Leave OFFBOARD (MAVSDK switches to Hold) and stop MAVSDK's 20 Hz setpoint resend."""
        offboard = self._require(self._offboard)
        await self._command("stop offboard", offboard.stop_async, OffboardResult.SUCCESS,
                            timeout_s)

    # ------------------------------------------------------------------ parameters

    def _track(self, cf: concurrent.futures.Future) -> concurrent.futures.Future:
        """Remember a blocking call under way in MAVSDK until it returns (close() waits)."""
        self._in_mavsdk.add(cf)
        cf.add_done_callback(self._in_mavsdk.discard)
        return cf

    async def _blocking(self, what: str, fn: Callable, timeout_s: float):
        """Run a blocking MAVSDK call on this link's param executor, with a timeout."""
        executor = self._require(self._param_executor)
        cf = self._track(executor.submit(fn))
        try:
            return await asyncio.wait_for(asyncio.wrap_future(cf), timeout_s)
        except TimeoutError as e:
            raise LinkTimeout(f"{self._who}: {what}: no answer within {timeout_s} s") from e
        except ParamError as e:
            if e.result.name == "TIMEOUT":
                raise LinkTimeout(f"{self._who}: {what}: MAVSDK timed out (unknown name or "
                                  f"no answer)") from e
            raise CommandFailed(f"{self._who}: {what} failed: {e.result.name}", e.result) from e

    async def get_param_float(self, name: str,
                              timeout_s: float = DEFAULT_PARAM_TIMEOUT_S) -> float:
        param = self._require(self._param)
        return float(await self._blocking(f"get_param_float({name!r})",
                                          lambda: param.get_param_float(name), timeout_s))

    async def get_param_int(self, name: str, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S) -> int:
        param = self._require(self._param)
        return int(await self._blocking(f"get_param_int({name!r})",
                                        lambda: param.get_param_int(name), timeout_s))

    async def px4_version(self, timeout_s: float = 2.0) -> Optional[tuple[int, int, int]]:
        """The flight software version from AUTOPILOT_VERSION, or None if not known."""
        system = self._require(self._system)

        def read():
            info = Info(system._system)
            try:
                v = info.get_version()
                return (int(v.flight_sw_major), int(v.flight_sw_minor), int(v.flight_sw_patch))
            finally:
                info.destroy()
        try:
            v = await self._blocking("get_version", read, timeout_s)
        except (LinkError, InfoError):
            return None
        return None if v == (0, 0, 0) else v

    async def offboard_loss_params(self, timeout_s: float = DEFAULT_PARAM_TIMEOUT_S
                                   ) -> tuple[dict[str, Optional[float]],
                                              Optional[tuple[int, int, int]]]:
        """COM_OF_LOSS_T, COM_OBL_RC_ACT and, on a PX4 older than 1.14 or of unknown version,
        COM_OBL_ACT, read concurrently; a name the vehicle does not know (or no answer) is
        None. Returns (values, PX4 version or None). See :mod:`offboard.flight.px4_failsafe`.
        """
        from offboard.flight.px4_failsafe import NEW_ACTION_PARAM_SINCE

        version = await self.px4_version()

        names: dict[str, type] = {"COM_OF_LOSS_T": float, "COM_OBL_RC_ACT": int}
        if version is None or version[:2] < NEW_ACTION_PARAM_SINCE:
            names["COM_OBL_ACT"] = int
        values = await self.read_params(names, timeout_s)
        self._log.info("%s: PX4 %s, offboard loss: %s", self._who,
                       ".".join(map(str, version)) if version else "version unknown", values)
        return values, version

    async def set_param_float(self, name: str, value: float,
                              timeout_s: float = DEFAULT_PARAM_TIMEOUT_S) -> None:
        if not math.isfinite(float(value)):
            raise ValueError(f"{self._who}: set_param_float({name!r}): non-finite {value!r}")
        param = self._require(self._param)
        await self._blocking(f"set_param_float({name!r}, {value!r})",
                             lambda: param.set_param_float(name, float(value)), timeout_s)
        self._log.info("%s: %s = %r", self._who, name, float(value))

    async def set_param_int(self, name: str, value: int,
                            timeout_s: float = DEFAULT_PARAM_TIMEOUT_S) -> None:
        if float(value) != int(value):
            raise ValueError(f"{self._who}: set_param_int({name!r}): not an integer {value!r}")
        param = self._require(self._param)
        await self._blocking(f"set_param_int({name!r}, {int(value)})",
                             lambda: param.set_param_int(name, int(value)), timeout_s)
        self._log.info("%s: %s = %d", self._who, name, int(value))

    async def read_params(self, types: dict[str, type],
                          timeout_s: float = DEFAULT_PARAM_TIMEOUT_S
                          ) -> dict[str, Optional[float]]:
        """Each named parameter with its getter (``int`` or ``float``), read concurrently; a
        name the vehicle does not know, or no answer, is None (for the preflight check)."""
        async def one(name: str, kind: type) -> Optional[float]:
            reader = self.get_param_int if kind is int else self.get_param_float
            try:
                return float(await reader(name, timeout_s=timeout_s))
            except (LinkError, ValueError):
                return None
        got = await asyncio.gather(*(one(n, k) for n, k in types.items()))
        return dict(zip(types, got))

    async def write_param(self, name: str, value: float, kind: type) -> None:
        """PARAM_SET with the parameter's own type (``int`` or ``float``)."""
        if kind is int:
            await self.set_param_int(name, int(value))
        else:
            await self.set_param_float(name, float(value))

    # ------------------------------------------------------------------ setpoints

    async def send_attitude(self, sp: AttitudeSetpoint) -> None:
        """Send one attitude/thrust setpoint (ENU/FLU, thrust 0..1) now.

        Never waits behind other MAVSDK calls (see the module docstring). A non-finite value or
        a thrust outside [0, 1] raises ValueError and sends nothing (MAVSDK would send it as
        is); MAVSDK then keeps resending the previous setpoint at 20 Hz, which is what the
        application's watchdog (:meth:`last_setpoint_age_s`) is for.
        """
        offboard = self._require(self._offboard)
        try:
            attitude = Attitude(*to_mavsdk_attitude(sp))
        except (ValueError, TypeError) as e:
            self.setpoints_rejected += 1
            raise ValueError(f"{self._who}: setpoint rejected, nothing sent: {e}") from e
        try:
            if self._setpoint_executor is None:
                offboard.set_attitude(attitude)
            else:
                await asyncio.wrap_future(self._track(
                    self._setpoint_executor.submit(offboard.set_attitude, attitude)))
        except OffboardError as e:
            raise CommandFailed(f"{self._who}: set_attitude failed: {e.result.name}",
                                e.result) from e
        self._last_setpoint_t = self._clock()
        self.setpoints_sent += 1

    # ------------------------------------------------------------------ mocap

    async def send_vision_pose(self, t_us: int, position_enu_m: Sequence[float],
                               q_wxyz_enu_flu: Sequence[float]) -> None:
        """Forward one mocap pose (world ENU, body FLU -> ENU quaternion) to this vehicle only.

        Sent as VISION_POSITION_ESTIMATE (MAVSDK's ``Mocap.set_vision_position_estimate``): a
        NED position and the body's NED/FRD Euler angles, covariance unknown (``[nan]``: EKF2
        then uses EKF2_EVP_NOISE / EKF2_EVA_NOISE). Why this message (PX4 main 2026-03, measured
        in SITL, /work/shared/px4-sitl/FACTS.md): EKF2 reads only ``vehicle_visual_odometry``,
        fed by VISION_POSITION_ESTIMATE or by ODOMETRY with estimator VISION/VIO in frame
        LOCAL_NED. MAVSDK's ``set_odometry`` offers only frames LOCAL_FRD and MOCAP_NED: in
        MOCAP_NED PX4 drops the position; in LOCAL_FRD EKF2 takes the yaw as "not aligned to
        north" and, with no magnetometer, never gets a heading ("heading estimate not
        stable", 20 of 20 arms denied).

        Yaw alignment: the pose is a NED pose with the mocap's y axis as north, so with
        EKF2_EV_CTRL bit 3 (EV yaw) EKF2 takes its heading from the mocap. Without a
        magnetometer (SYS_HAS_MAG 0, EKF2_MAG_TYPE 5, what a mocap lab should set: steel
        and motors indoors bend the field) that is the only heading and it is right by
        construction. With one fused, EV yaw takes the heading while bit 3 is set (measured,
        PX4 SIH, mocap frame turned 90 deg from north: PX4's yaw 179 deg = the mocap's, the
        magnetometer's 90 ignored); without bit 3 PX4 follows the magnetometer (92 deg) and
        still arms, so the app's attitude setpoints, in the mocap's frame, would be turned by
        the room's angle to north. Hence the preflight check
        (:mod:`offboard.flight.preflight`) refuses a missing bit 3 either way.

        ``t_us`` is the capture time in microseconds. Non-finite input raises ValueError and
        sends nothing. Costs tens of microseconds; independent of the setpoint path.
        """
        mocap = self._require(self._mocap)
        if not (_finite(position_enu_m) and _finite(q_wxyz_enu_flu)):
            raise ValueError(f"{self._who}: vision pose rejected, non-finite: "
                             f"{tuple(position_enu_m)!r} {tuple(q_wxyz_enu_flu)!r}")
        (n, e, d), (roll, pitch, yaw) = vision_pose_ned_frd(position_enu_m, q_wxyz_enu_flu)
        estimate = VisionPositionEstimate(
            time_usec=int(t_us),
            position_body=PositionBody(n, e, d),
            angle_body=AngleBody(roll, pitch, yaw),
            pose_covariance=Covariance([_NAN]),
        )
        try:
            mocap.set_vision_position_estimate(estimate)
        except MocapError as e:
            raise CommandFailed(f"{self._who}: set_vision_position_estimate failed: "
                                f"{e.result.name}", e.result) from e
        self.vision_sent += 1

    # ------------------------------------------------------------------ teardown

    async def close(self) -> None:
        """Stop telemetry, destroy the plugins, close MAVSDK. Idempotent.

        Does not stop offboard: MAVSDK's 20 Hz resend stops with the link and PX4's offboard
        loss failsafe takes over. Waits (up to CLOSE_WAIT_S) for blocking calls still inside
        MAVSDK, such as a param read of an unknown name, before destroying their plugin.
        """
        if self._closed:
            return
        self._closed = True
        tasks, self._tasks = self._tasks, []
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        pending = [asyncio.wrap_future(cf) for cf in list(self._in_mavsdk)]
        if pending:
            self._log.info("%s: close waits for %d MAVSDK call(s) still running", self._who,
                           len(pending))
            done, not_done = await asyncio.wait(pending, timeout=CLOSE_WAIT_S)
            for fut in done:
                fut.exception()   # their callers got (or gave up on) the result already
            for fut in not_done:
                fut.cancel()
            if not_done:
                self._log.warning("%s: destroying MAVSDK with %d call(s) still inside it",
                                  self._who, len(not_done))
        if self._param_executor is not None:
            self._param_executor.shutdown(wait=False, cancel_futures=True)
        for plugin in (self._telemetry_cb, self._telemetry, self._action, self._offboard,
                       self._mocap, self._param):
            if plugin is not None:
                plugin.destroy()
        self._telemetry = self._action = self._offboard = self._mocap = self._param = None
        self._telemetry_cb = None
        self._system = None
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        self._connected = False
        _router.forget(self.name)
        self._log.info("%s: closed", self._who)

    async def __aenter__(self) -> "VehicleLink":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()
