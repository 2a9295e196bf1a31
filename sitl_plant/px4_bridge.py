"""`sitl-plant --px4 DIR`: the plant as PX4 SITL's simulator (edge: TCP, UDP, processes).

One PX4 SITL instance per vehicle (instance base+i, airframe 10016 none_iris, mocap-only
parameters) flies the model's vehicle i. Each PX4 connects as a TCP client to 4560+instance;
the link is simulator_mavlink's MAVLink 2: the plant sends HIL_SENSOR (250 Hz of simulated
time, `px4_sensors`), PX4 answers each with HIL_ACTUATOR_CONTROLS, whose motor outputs become
the rotors' thrust and moment on the airframe (`px4_airframe`) driving the same bodies,
cables and load as the built-in plant (`Plant.set_wrench`: PX4's attitude and rate control
replace the built-in inner loop).

Lockstep: once a PX4 has answered its first step, the next step waits for its answer (PX4's
time is the HIL_SENSOR time; it runs exactly as fast as it is fed). All vehicles share one
model, so one step waits for every vehicle. The steps are paced to the monotonic clock (step k
not before t0 + k * 4 ms); how late a step starts is the loop jitter (`slip`). A PX4 that does
not answer within `reply_timeout_s` is stepped past (counted): the others keep flying.

The application talks to PX4 itself (UDP 14540+N / 14580+N); mocap (Vicon or NatNet), the
true-state log, the disturbances and the control port are the built-in plant's
(`server.PlantServer`, whose edges this reuses). PX4's mode and arming state, for the truth
log and the mission clock, come from its HEARTBEATs on the GCS port (UDP 14550, where every
instance sends), when that port is free.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.model import PlantParams, VehicleParams
from sitl_plant.plant_setup import PlantSetup
from sitl_plant.px4_airframe import NONE_IRIS, Airframe, px4_params
from sitl_plant.px4_process import Px4Process, Px4StartError, check_build, px4_cpus
from sitl_plant.px4_sensors import HilSensorModel, SensorNoise
from sitl_plant.server import (LatenessHistogram, PlantPortError, PlantServer, ServerConfig,
                               _finite_state)

log = logging.getLogger(__name__)

SIM_TCP_BASE_PORT = 4560
GCS_PORT = 14550
HIL_STEP_S = 0.004  # PX4's IMU_INTEG_RATE 250 Hz
_HOME = (47.397742, 8.545594)  # HIL_GPS origin (with --px4-gps), PX4's simulators' default


@dataclass(frozen=True)
class Px4Config:
    """How the plant runs PX4.

    px4_dir: the PX4 build folder (bin/px4, etc/). instance_base: vehicle i is instance
    base+i (ports 4560+N, 14540+N, 14580+N follow). workdir: per-vehicle folders
    (workdir/<vehicle name>: px4.log, log/*.ulg). private_tmp: PX4 under its own /tmp (root).
    gps: send HIL_GPS and keep PX4's GPS parameters. mag: PX4 uses the magnetometer (it is
    simulated either way). params: extra PX4 parameters (over the plant's). connect_timeout_s:
    every PX4 must have connected by then. reply_timeout_s: lockstep wait per step.
    """

    px4_dir: str
    instance_base: int = 0
    workdir: Optional[str] = None
    private_tmp: bool = False
    gps: bool = False
    mag: bool = False
    params: dict = field(default_factory=dict)
    noise: SensorNoise = SensorNoise()
    airframe: Airframe = NONE_IRIS
    connect_timeout_s: float = 30.0
    reply_timeout_s: float = 0.25

    def __post_init__(self):
        if not 0 <= self.instance_base <= 9:
            raise ValueError(f"--px4-instance-base {self.instance_base} outside 0..9 (PX4 "
                             f"sends to 14540+N only for N <= 9)")


def px4_setup(setup: PlantSetup, airframe: Airframe = NONE_IRIS
              ) -> tuple[PlantSetup, tuple[Airframe, ...]]:
    """The setup with every vehicle made a body of the airframe sized for it (its mass and
    hover thrust as the mission, or its sim.truth, has them; the airframe's geometry, motor lag
    and the inertia that keeps PX4's tuned attitude response: `Airframe.for_vehicle`), and
    those airframes; the rest (cables, load, wind, names, mocap, disturbances) stays the
    mission's."""
    g = setup.params.gravity_m_s2
    frames = tuple(airframe.for_vehicle(vp.mass_kg, vp.hover_thrust, g)
                   for vp in setup.params.vehicles)
    vps = tuple(replace(vp, inertia_kg_m2=af.inertia_kg_m2,
                        motor_time_constant_s=af.motor_time_constant_s)
                for vp, af in zip(setup.params.vehicles, frames))
    params: PlantParams = replace(setup.params, vehicles=vps)
    return replace(setup, params=params, start="on_ground"), frames


class _Px4View:
    """What the plant's truth and status read of a vehicle (`VehicleProtocol`'s names),
    filled from PX4's simulator link and heartbeats."""

    def __init__(self, index: int, name: str, instance: int):
        self.index = index
        self.name = name
        self.instance = instance
        self.sysid = instance + 1
        self.armed = False
        self.mode = (4, 3)  # PX4 boots into AUTO.LOITER
        self.failsafe = False
        self.outputs = (0.0, 0.0, 0.0, 0.0)
        self.target = (None, 0.0)  # (attitude, mean motor output)
        self.heartbeats = 0


class _SimLink:
    """One PX4's simulator_mavlink TCP connection and its lockstep bookkeeping."""

    def __init__(self, index: int, port: int, listener: socket.socket):
        self.index = index
        self.port = port
        self.listener = listener
        self.conn: Optional[socket.socket] = None
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
        self.mav.robust_parsing = True
        self.lockstep = False   # PX4 answered once: wait for its answer before each step
        self.waiting = False    # a step was sent and its answer has not come
        self.sent_mono = 0.0
        self.replies = 0
        self.timeouts = 0
        self.bad = 0
        self.rx_bytes = 0
        self.round_trip = LatenessHistogram()  # HIL_SENSOR sent -> its answer, s


class Px4Bridge(PlantServer):
    """The running PX4-in-the-loop plant. `run()` starts PX4, serves until stopped, stops PX4."""

    def __init__(self, setup: PlantSetup, config: ServerConfig, px4: Px4Config):
        self.px4_config = px4
        self.px4_dir = check_build(px4.px4_dir)
        setup, self.airframes = px4_setup(setup, px4.airframe)
        self.setup = setup
        self.config = config
        self.plant = setup.build_plant()
        self._dt = setup.params.dt_s
        self._steps_per_hil = max(1, int(round(HIL_STEP_S / self._dt)))
        n = setup.n_vehicles
        base = px4.instance_base
        if base + n - 1 > 9:
            raise ValueError(f"{n} vehicles from instance {base}: PX4 instances above 9 send to "
                             f"14549; use --px4-instance-base <= {10 - n}")
        self.protocols = [_Px4View(i, setup.vehicle_names[i], base + i) for i in range(n)]
        self.endpoints = []
        self.links: list[_SimLink] = []
        self._gcs = None
        self.control = None
        try:
            for i in range(n):
                port = SIM_TCP_BASE_PORT + base + i
                lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    lst.bind(("127.0.0.1", port))
                except OSError as exc:
                    lst.close()
                    raise PlantPortError(exc.errno, f"tcp 127.0.0.1:{port} (PX4 instance "
                                         f"{base + i}'s simulator port, set by "
                                         f"--px4-instance-base) cannot be bound: "
                                         f"{exc.strerror}; another PX4 simulator may be "
                                         f"running") from exc
                lst.listen(1)
                lst.setblocking(False)
                self.links.append(_SimLink(i, port, lst))
            self._gcs = _open_gcs_listener()
            self._open_control()
            self._open_mocap()
        except OSError:
            self.close()
            raise
        root = Path(px4.workdir) if px4.workdir else _default_workdir(config.truth_log_path)
        params = px4_params(px4.gps, px4.mag, px4.params)
        g = setup.params.gravity_m_s2
        self.px4 = [Px4Process(self.px4_dir, base + i, root / setup.vehicle_names[i],
                               px4.airframe.sys_autostart,
                               {**self.airframes[i].px4_params(g), **params},
                               px4.private_tmp, nice=-10 if config.realtime else 0,
                               cpus=px4_cpus() if config.realtime else None)
                    for i in range(n)]
        self.px4_params = params
        self.sensors = [HilSensorModel(px4.noise, gravity_m_s2=setup.params.gravity_m_s2,
                                       seed=setup.params.seed * 31 + i) for i in range(n)]
        self._init_run_state()
        self._next_gps_t = 0.0
        self._open_truth_log()

    # ----------------------------------------------------------------- public
    @property
    def addresses(self) -> dict:
        out = super().addresses
        out["vehicles"] = [
            {"sysid": p.sysid, "name": p.name, "instance": p.instance,
             "px4_sends_to": ["127.0.0.1", 14540 + p.instance],
             "px4_binds": ["127.0.0.1", 14580 + p.instance],
             "simulator_port": ln.port, "workdir": str(proc.workdir),
             "console": str(proc.console_path), "ulog_dir": str(proc.ulog_dir)}
            for p, ln, proc in zip(self.protocols, self.links, self.px4)]
        out["px4"] = {"dir": str(self.px4_dir), "airframe": self.px4_config.airframe.name,
                      "sys_autostart": self.px4_config.airframe.sys_autostart,
                      "params": self.px4_params, "private_tmp": self.px4_config.private_tmp}
        return out

    def close(self) -> None:
        for ln in getattr(self, "links", []):
            for s in (ln.conn, ln.listener):
                if s is not None:
                    s.close()
        if getattr(self, "_gcs", None) is not None:
            self._gcs.close()
            self._gcs = None
        super().close()

    def stop_px4(self) -> None:
        for proc in getattr(self, "px4", []):
            rc = proc.stop()
            if rc is not None:
                log.info("PX4 instance %d stopped (exit %s); ulog: %s", proc.instance, rc,
                         ", ".join(str(p) for p in proc.ulogs()) or "none")

    # ----------------------------------------------------------------- run
    def run(self) -> dict:
        try:
            for proc in self.px4:
                proc.start()
            if not self._accept_all():  # stopped while PX4 booted: nothing ran, no error
                return self.status()
            return self._serve()
        finally:
            self.stop_px4()
            self.close()

    def _accept_all(self) -> bool:
        """Wait until every PX4 has connected to its simulator port (PX4 blocks its boot
        until then); False if stopped meanwhile."""
        deadline = time.monotonic() + self.px4_config.connect_timeout_s
        waiting = {ln.listener.fileno(): ln for ln in self.links}
        while waiting:
            if self._stop:
                return False
            for proc in self.px4:
                if proc.poll() is not None:
                    raise Px4StartError(proc.exit_reason())
            left = deadline - time.monotonic()
            if left <= 0:
                raise Px4StartError(
                    "PX4 instance(s) " + ", ".join(str(self.px4_config.instance_base + ln.index)
                                                   for ln in waiting.values())
                    + f" did not connect to the simulator within "
                      f"{self.px4_config.connect_timeout_s:g} s (see their px4.log)")
            ready, _, _ = select.select(list(waiting) + [self.control.fileno()], [], [],
                                        min(left, 0.1))
            for fd in ready:
                if fd == self.control.fileno():
                    self.control.poll()
                    continue
                ln = waiting.pop(fd)
                conn, _ = ln.listener.accept()
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                ln.conn = conn
                self.px4[ln.index].booted = True  # it runs its boot now: SIGTERM works
                log.info("PX4 instance %d connected on tcp %d", self.px4_config.instance_base
                         + ln.index, ln.port)
        return True

    def _serve(self) -> dict:
        cfg = self.config
        hil = self._steps_per_hil * self._dt
        reply_timeout = self.px4_config.reply_timeout_s
        fds = {ln.conn.fileno(): ln for ln in self.links}
        control_fd = self.control.fileno()
        rlist = list(fds) + [control_fd]
        gcs_fd = self._gcs.fileno() if self._gcs is not None else None
        if gcs_fd is not None:
            rlist.append(gcs_fd)
        natnet_fd = self._natnet_cmd.fileno() if self._natnet_cmd is not None else None
        if natnet_fd is not None:
            rlist.append(natnet_fd)
        self._start_clock()
        k = 0
        log.info("plant running with PX4 in the loop: %s", self.setup.source)
        try:
            while not self._stop:
                now = time.monotonic()
                deadline = self._t0 + k * hil
                pending = [ln for ln in self.links if ln.waiting]
                if now >= deadline and pending:
                    for ln in pending:
                        if now - ln.sent_mono > reply_timeout:
                            ln.timeouts += 1
                            ln.waiting = False
                            if ln.timeouts in (1, 10, 100) or ln.timeouts % 1000 == 0:
                                log.warning("PX4 instance %d: no actuator answer in %g s "
                                            "(%d times); stepping on",
                                            self.protocols[ln.index].instance, reply_timeout,
                                            ln.timeouts)
                    pending = [ln for ln in self.links if ln.waiting]
                if now >= deadline and not pending:
                    self._note_lateness(now, now - deadline, k * hil, "step")
                    self._step()
                    k += 1
                    if cfg.duration_s is not None and k * hil >= cfg.duration_s:
                        self.exit_reason = "duration reached"
                        break
                    continue
                if any(p.poll() is not None for p in self.px4):
                    dead = [p for p in self.px4 if p.poll() is not None]
                    self.exit_reason = dead[0].exit_reason()
                    log.error("%s", self.exit_reason)
                    break
                if pending:
                    timeout = min(ln.sent_mono for ln in pending) + reply_timeout - now
                else:
                    timeout = deadline - now
                try:
                    ready, _, _ = select.select(rlist, [], [], max(0.0, min(timeout, 0.05)))
                except InterruptedError:
                    continue
                for fd in ready:
                    if fd == control_fd:
                        self.control.poll()
                    elif fd == gcs_fd:
                        self._gcs_poll()
                    elif fd == natnet_fd:
                        self._natnet_poll()
                    else:
                        self._receive(fds[fd])
        finally:
            if not self.exit_reason:
                self.exit_reason = "stopped"
            summary = self.status()
        log.info("plant stopped (%s) after %.1f s: step lateness p99 %.3f ms, max %.3f ms, "
                 "cpu %.1f %%", self.exit_reason, summary["t_s"], summary["slip"]["p99_ms"],
                 summary["slip"]["max_ms"], 100.0 * summary["cpu_fraction"])
        return summary

    # ----------------------------------------------------------------- the lockstep step
    def _step(self) -> None:
        plant = self.plant
        for i, view in enumerate(self.protocols):
            thrust, moment = self.airframes[i].wrench(view.outputs)
            plant.set_wrench(i, thrust, moment)
        v0 = [v.velocity_m_s for v in self._state.vehicles]
        plant.step_n(self._steps_per_hil)
        state = plant.state()
        if not _finite_state(state):
            self.nonfinite_states += 1
            if self.nonfinite_states == 1:
                log.error("model state is not finite at t=%.3f s", plant.t_s)
        else:
            self._state = state
        state = self._state
        t = plant.t_s
        dt = self._steps_per_hil * self._dt
        time_usec = int(round(t * 1e6))
        mono = time.monotonic()
        for ln, veh, v_prev, sens in zip(self.links, state.vehicles, v0, self.sensors):
            acc = tuple((a - b) / dt for a, b in zip(veh.velocity_m_s, v_prev))
            f = sens.sample(veh.q_wxyz, veh.omega_rad_s, acc, veh.position_m[2])
            msg = mavlink.MAVLink_hil_sensor_message(time_usec=time_usec, id=0, **f)
            self._send(ln, msg)
            ln.sent_mono = mono
            ln.waiting = ln.lockstep
        if self.px4_config.gps and t >= self._next_gps_t:
            self._next_gps_t = t + 0.1
            for ln, veh in zip(self.links, state.vehicles):
                self._send(ln, _hil_gps(time_usec, veh))
        self._edges(t, state)

    def _send(self, ln: _SimLink, msg) -> None:
        try:
            ln.conn.sendall(msg.pack(ln.mav))
        except (BlockingIOError, InterruptedError):
            ln.bad += 1
        except OSError as exc:
            ln.bad += 1
            if ln.bad == 1:
                log.error("PX4 instance %d simulator link: %s", self.protocols[ln.index].instance,
                          exc)

    def _receive(self, ln: _SimLink) -> None:
        try:
            data = ln.conn.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self.exit_reason = (f"PX4 instance {self.protocols[ln.index].instance} closed its "
                                f"simulator link")
            log.error("%s", self.exit_reason)
            self._stop = True
            return
        ln.rx_bytes += len(data)
        try:
            msgs = ln.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a malformed frame is counted and dropped
            ln.bad += 1
            return
        view = self.protocols[ln.index]
        for m in msgs:
            if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                view.outputs = tuple(m.controls[:4])
                view.target = (None, sum(view.outputs) / 4.0)
                # armed from every step's MAV_MODE_FLAG_SAFETY_ARMED, not the 1 Hz heartbeat:
                # a plant stopped within a second of the disarm logged the vehicle armed
                view.armed = bool(m.mode & 128)
                ln.replies += 1
                if ln.waiting:
                    ln.round_trip.add(time.monotonic() - ln.sent_mono)
                ln.waiting = False
                ln.lockstep = True
            elif m.get_type() == "BAD_DATA":
                ln.bad += 1

    def _gcs_poll(self) -> None:
        """PX4's GCS-link HEARTBEATs: each instance's mode (its arming state comes with
        every lockstep step, `_receive`)."""
        by_sysid = {p.sysid: p for p in self.protocols}
        for _ in range(64):
            try:
                data, _addr = self._gcs.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            try:
                msgs = [self._gcs_mav.decode(f) for f in _heartbeat_frames(data)]
            except Exception:  # noqa: BLE001 - counted nowhere: it is only telemetry
                continue
            for m in msgs:
                if m.get_type() != "HEARTBEAT" or m.get_srcComponent() != 1:
                    continue
                view = by_sysid.get(m.get_srcSystem())
                if view is None:
                    continue
                view.heartbeats += 1
                cm = int(m.custom_mode)
                view.mode = ((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)

    def _mission_starts(self) -> bool:
        # without the GCS port (another plant has it) PX4's mode is unknown: the first time
        # all are armed (the app arms in OFFBOARD), read off the actuator outputs' armed flag
        if self._gcs is None:
            return all(p.armed for p in self.protocols)
        return super()._mission_starts()

    @property
    def _gcs_mav(self):
        mav = getattr(self, "_gcs_parser", None)
        if mav is None:
            mav = self._gcs_parser = mavlink.MAVLink(None)
            mav.robust_parsing = True
        return mav

    # ----------------------------------------------------------------- status, control
    def status(self) -> dict:
        from sitl_plant.server import _mode

        return {
            **self._status_common(),
            "vehicles": [{"name": p.name, "sysid": p.sysid, "instance": p.instance,
                          "armed": p.armed, "mode": _mode(p), "heartbeats": p.heartbeats,
                          "motor_outputs": list(p.outputs), "replies": ln.replies,
                          "reply_timeouts": ln.timeouts, "bad_frames": ln.bad,
                          "round_trip_ms": {"p50": 1e3 * ln.round_trip.percentile_s(50),
                                            "p99": 1e3 * ln.round_trip.percentile_s(99),
                                            "max": 1e3 * ln.round_trip.max_s},
                          "px4_pid": None if proc.proc is None else proc.proc.pid,
                          "px4_exit": proc.returncode}
                         for p, ln, proc in zip(self.protocols, self.links, self.px4)],
            "plant": {"nonfinite_states": self.nonfinite_states},
        }

    def status_line(self) -> str:
        w = self.slip.take_window()
        cpu = self._take_cpu_window()
        from sitl_plant.server import _mode

        parts = [f"t={self.plant.t_s:.1f}s step late p50={w['p50_ms']:.2f} "
                 f"p99={w['p99_ms']:.2f} max={w['max_ms']:.2f} ms cpu={100 * cpu:.0f}%"]
        for p, ln in zip(self.protocols, self.links):
            parts.append(f"px4 {p.instance}:{_mode(p)}{' ARMED' if p.armed else ''} "
                         f"u={sum(p.outputs) / 4:.3f} replies={ln.replies} "
                         f"timeouts={ln.timeouts}")
        return " | ".join(parts)

    def clock(self) -> float:
        return self.plant.t_s

    def handle_control(self, req: dict) -> dict:
        if req.get("cmd") in ("mode", "silence"):
            raise ValueError(f"{req.get('cmd')!r} is the stand-in's; with --px4, PX4 decides "
                             f"its mode and its radio")
        return super().handle_control(req)


def _heartbeat_frames(data: bytes):
    """The MAVLink 2 HEARTBEAT frames in a datagram, found by their headers without decoding
    the rest: PX4 streams some 300 messages a second per instance to this port and only its
    heartbeats matter here."""
    i, n = 0, len(data)
    while i + 12 <= n:
        if data[i] != 0xFD:
            i += 1
            continue
        length = data[i + 1]
        end = i + 12 + length + (13 if data[i + 2] & 1 else 0)
        if data[i + 7] == 0 and data[i + 8] == 0 and data[i + 9] == 0 and end <= n:
            yield bytearray(data[i:end])
        i = end
    return


def _open_gcs_listener() -> Optional[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", GCS_PORT))
    except OSError as exc:
        s.close()
        log.warning("udp %d (PX4's GCS port) is in use (%s): PX4's mode is not followed; the "
                    "mission clock starts once every PX4 is armed", GCS_PORT, exc.strerror)
        return None
    s.setblocking(False)
    return s


def _default_workdir(truth_log: Optional[str]) -> Path:
    if truth_log:
        p = Path(truth_log).resolve()
        return p.parent / f"{p.stem}.px4"
    import tempfile

    return Path(tempfile.mkdtemp(prefix="sitl-plant-px4-"))


def _hil_gps(time_usec: int, veh) -> "mavlink.MAVLink_hil_gps_message":
    """HIL_GPS of the vehicle's true position around _HOME (ENU metres -> degrees)."""
    x, y, z = veh.position_m
    vx, vy, vz = veh.velocity_m_s
    lat = _HOME[0] + math.degrees(y / 6378137.0)
    lon = _HOME[1] + math.degrees(x / (6378137.0 * math.cos(math.radians(_HOME[0]))))
    return mavlink.MAVLink_hil_gps_message(
        time_usec=time_usec, fix_type=3, lat=int(lat * 1e7), lon=int(lon * 1e7),
        alt=int((488.0 + z) * 1000), eph=30, epv=40, vel=int(math.hypot(vx, vy) * 100),
        vn=int(vy * 100), ve=int(vx * 100), vd=int(-vz * 100), cog=65535,
        satellites_visible=10, id=0, yaw=0)
