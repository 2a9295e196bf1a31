"""A minimal PX4-like MAVLink vehicle for the VehicleLink tests (pymavlink, one UDP socket).

Not a simulator: it answers what MAVSDK needs (FACTS.md section 3) and records what it gets, so
the tests can check what actually went out on the wire. It runs in a thread of the test process,
talks only on 127.0.0.1 and drops messages targeted at another system id.

What it does:
* HEARTBEAT 1 Hz (PX4 autopilot, quadrotor, custom mode main<<16 | sub<<24, armed bit);
  ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED at ``telemetry_hz``; SYS_STATUS and
  EXTENDED_SYS_STATE at 2 Hz;
* COMMAND_LONG: ids in ``denied_commands`` get DENIED; arm/disarm (400), DO_SET_MODE (176; OFFBOARD only if a SET_ATTITUDE_TARGET came
  in during the last 0.5 s, as PX4 wants), NAV_LAND (21), SET_MESSAGE_INTERVAL (511),
  REQUEST_MESSAGE (512: AUTOPILOT_VERSION, HOME_POSITION); others get UNSUPPORTED;
* PARAM_REQUEST_READ / PARAM_SET for the names in ``params`` (floats); unknown names get no
  answer, so MAVSDK times out after about 3 s, as with PX4;
* records SET_ATTITUDE_TARGET, ODOMETRY and VISION_POSITION_ESTIMATE with receive times
  (``time.monotonic``) in ``setpoints`` and ``vision``.

Also the two asyncio helpers the link tests share (`wait_for`, `stream`). This file holds no
tests; ``test_link.py`` and ``test_link_plant.py`` import it (pytest puts ``tests/`` on
sys.path).
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

MAIN_MODE_POSCTL = 3
MAIN_MODE_AUTO = 4
MAIN_MODE_OFFBOARD = 6
SUB_MODE_AUTO_LOITER = 3
SUB_MODE_AUTO_LAND = 6
PREARM_CHECK_BIT = 0x10000000


SETPOINT_PERIOD_S = 0.02   # 50 Hz, the application's rate


async def wait_for(predicate, timeout_s: float = 5.0, period_s: float = 0.02) -> None:
    """Poll ``predicate`` on the event loop until true; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(period_s)


async def stream(link, sp, duration_s: float, call_times: list | None = None) -> int:
    """``link.send_attitude(sp)`` at 50 Hz on an absolute schedule for ``duration_s``; returns
    the count. ``call_times`` collects each call's duration (s) when given."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    n = 0
    while loop.time() - start < duration_s:
        t = time.perf_counter()
        await link.send_attitude(sp)
        if call_times is not None:
            call_times.append(time.perf_counter() - t)
        n += 1
        await asyncio.sleep(max(0.0, start + n * SETPOINT_PERIOD_S - loop.time()))
    return n


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (the kernel picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class ReceivedSetpoint:
    t_s: float                 # time.monotonic() at receipt
    q_wxyz: tuple              # as on the wire (NED/FRD)
    thrust: float
    type_mask: int
    target_system: int


@dataclass
class ReceivedVision:
    t_s: float
    kind: str                  # "ODOMETRY" or "VISION_POSITION_ESTIMATE"
    msg: object                # the pymavlink message


@dataclass
class StandInVehicle:
    """One vehicle. ``gcs_port`` is where MAVSDK listens (``udpin://127.0.0.1:gcs_port``)."""

    gcs_port: int
    sysid: int = 1
    telemetry_hz: float = 20.0
    params: dict = field(default_factory=lambda: {"MPC_THR_HOVER": 0.5, "COM_OF_LOSS_T": 1.0})
    position_ned_m: tuple = (0.0, 0.0, 0.0)
    denied_commands: frozenset = frozenset()    # MAV_CMD ids answered with DENIED

    def __post_init__(self) -> None:
        self.armed = False
        self.main_mode = MAIN_MODE_AUTO
        self.sub_mode = SUB_MODE_AUTO_LOITER
        self.in_air = False
        self.setpoints: list[ReceivedSetpoint] = []
        self.vision: list[ReceivedVision] = []
        self.commands: list[int] = []
        self.param_reads: list[str] = []
        self.foreign_dropped = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.002)
        self._mav = mavlink.MAVLink(self, srcSystem=self.sysid, srcComponent=1)
        self._mav.robust_parsing = True
        self._thread = threading.Thread(target=self._run, name=f"standin-{self.sysid}",
                                        daemon=True)
        self._t0 = time.monotonic()

    # pymavlink writes encoded messages through file.write()
    def write(self, buf: bytes) -> None:
        try:
            self._sock.sendto(buf, ("127.0.0.1", self.gcs_port))
        except OSError:
            pass

    @property
    def url(self) -> str:
        return f"udpin://127.0.0.1:{self.gcs_port}"

    def start(self) -> "StandInVehicle":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> "StandInVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop

    def _run(self) -> None:
        period = 1.0 / self.telemetry_hz
        next_hb = next_tel = next_slow = time.monotonic()
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except (socket.timeout, BlockingIOError):
                data = b""
            except OSError:
                return
            if data:
                t = time.monotonic()
                try:
                    msgs = self._mav.parse_buffer(data) or []
                except mavlink.MAVError:
                    msgs = []
                for msg in msgs:
                    self._handle(msg, t)
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0
                self._send_heartbeat()
            if now >= next_tel:
                next_tel += period
                self._send_fast_telemetry(now)
            if now >= next_slow:
                next_slow += 0.5
                self._send_slow_telemetry()

    def _boot_ms(self, now: float | None = None) -> int:
        return int(((now or time.monotonic()) - self._t0) * 1000) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        custom = (self.main_mode << 16) | (self.sub_mode << 24)
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                 base, custom, status)

    def _send_fast_telemetry(self, now: float) -> None:
        ms = self._boot_ms(now)
        n, e, d = self.position_ned_m
        self._mav.attitude_send(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._mav.local_position_ned_send(ms, n, e, d, 0.0, 0.0, 0.0)

    def _send_slow_telemetry(self) -> None:
        sensors = PREARM_CHECK_BIT | 0x3F
        self._mav.sys_status_send(sensors, sensors, sensors, 100, 12150, 500, 87,
                                  0, 0, 0, 0, 0, 0)
        landed = (mavlink.MAV_LANDED_STATE_IN_AIR if self.in_air
                  else mavlink.MAV_LANDED_STATE_ON_GROUND)
        self._mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    # ------------------------------------------------------------------ handlers

    def _for_me(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            self.foreign_dropped += 1
            return False
        return True

    def _handle(self, msg, t: float) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            if self._for_me(msg):
                with self._lock:
                    self.setpoints.append(ReceivedSetpoint(
                        t, tuple(msg.q), msg.thrust, msg.type_mask, msg.target_system))
        elif kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
            with self._lock:
                self.vision.append(ReceivedVision(t, kind, msg))
        elif kind == "COMMAND_LONG":
            if self._for_me(msg):
                self._handle_command(msg)
        elif kind == "PARAM_REQUEST_READ":
            if self._for_me(msg):
                name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else \
                    msg.param_id.decode().rstrip("\x00")
                self.param_reads.append(name)
                if name in self.params:
                    self._send_param(name)
        elif kind == "PARAM_SET":
            if self._for_me(msg):
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                name = name.rstrip("\x00")
                if name in self.params:
                    self.params[name] = float(msg.param_value)
                    self._send_param(name)

    def _send_param(self, name: str) -> None:
        names = sorted(self.params)
        self._mav.param_value_send(name.encode(), float(self.params[name]),
                                   mavlink.MAV_PARAM_TYPE_REAL32, len(names), names.index(name))

    def _ack(self, msg, result: int) -> None:
        self._mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                   msg.get_srcComponent())

    def _recent_setpoint(self) -> bool:
        with self._lock:
            return bool(self.setpoints) and time.monotonic() - self.setpoints[-1].t_s < 0.5

    def _handle_command(self, msg) -> None:
        cmd = msg.command
        self.commands.append(cmd)
        ok = mavlink.MAV_RESULT_ACCEPTED
        if cmd in self.denied_commands:
            self._ack(msg, mavlink.MAV_RESULT_DENIED)
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
            if not self.armed:
                self.in_air = False
            self._ack(msg, ok)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            if main == MAIN_MODE_OFFBOARD and not self._recent_setpoint():
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            self.main_mode, self.sub_mode = main, (sub if main == MAIN_MODE_AUTO else 0)
            if main == MAIN_MODE_OFFBOARD and self.armed:
                self.in_air = True
            self._ack(msg, ok)
            self._send_heartbeat()
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self.main_mode, self.sub_mode = MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND
            self._ack(msg, ok)
            self._send_heartbeat()
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, ok)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._ack(msg, ok)
            if int(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
                self._mav.autopilot_version_send(caps, 0x010E0000, 0, 0, 0, [0] * 8, [0] * 8,
                                                 [0] * 8, 0, 0, self.sysid)
            elif int(msg.param1) == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
                self._mav.home_position_send(473977420, 85455940, 488000, 0.0, 0.0, 0.0,
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        else:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)

    # ------------------------------------------------------------------ views for tests

    def setpoints_since(self, t_s: float) -> list[ReceivedSetpoint]:
        with self._lock:
            return [s for s in self.setpoints if s.t_s >= t_s]

    def vision_since(self, t_s: float) -> list[ReceivedVision]:
        with self._lock:
            return [v for v in self.vision if v.t_s >= t_s]
