"""The real-time plant: the model paced against the monotonic clock, MAVLink and mocap edges.

One thread, one `select` loop (the why: no GIL hand-offs between threads, so a tick starts
within tens of microseconds of its deadline). Every `tick_s` (2 ms) the loop advances the
model to the tick's time in fixed `dt_s` steps, runs each vehicle's protocol timers (telemetry,
failsafes, navigator), sends the mocap frames due and writes the true-state log; between ticks
it sleeps in `select.select` (microsecond timeout, unlike epoll's milliseconds) on the vehicle
sockets and the control port, so a setpoint reaches the model's input as soon as it arrives.

Real-time slip = how late a tick starts after its deadline. It is measured on every tick,
reported in the status line and on the control port, warned about above `slip_warn_s`; past
`max_catchup_s` behind, the plant drops the lost time (and says so) instead of racing. The
figures are histograms of fixed bins (`SlipStats`): a plant left running for a day holds
no more than one started a minute ago, with or without status lines.
"""

from __future__ import annotations

import errno
import gc
import logging
import math
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Optional

from sitl_plant.control_port import DEFAULT_CONTROL_PORT, ControlServer
from sitl_plant.mavlink_protocol import ProtocolConfig, VehicleProtocol
from sitl_plant.mavlink_vehicle import VehicleEndpoint
from sitl_plant.mocap_stream import MocapConfig, MocapStreamer
from sitl_plant.natnet_stream import NatNetConfig, NatNetStreamer
from sitl_plant.priority import raise_priority
from sitl_plant.model import AttitudeTarget, PlantState
from sitl_plant.plant_setup import (PX4_SITL_LOCAL_BASE_PORT, PX4_SITL_REMOTE_BASE_PORT,
                                    PlantSetup)

log = logging.getLogger(__name__)
PLANT_FIFO = 10  # sitl-plant --realtime: above the ground station's 5 (offboard fly --realtime)


@dataclass(frozen=True)
class ServerConfig:
    """Edges and pacing of the real-time plant.

    tick_s: loop period, s (0.0005..0.01); the model steps dt_s inside it.
    bind_host: address of the vehicle sockets (127.0.0.1: reachable from this machine only).
    local_base_port: vehicle i binds this + i unless the setup names a port; 0: any free port.
    remote_host, remote_base_port: vehicle i sends to remote_host:remote_base_port + i.
    control_port: the localhost control port (0: any free port).
    mocap: the mocap stream (None: no stream): a `MocapConfig` streams Vicon UDP Object
        Stream datagrams, a `NatNetConfig` is a Motive-like NatNet server (command port and
        frames, multicast or unicast).
    truth_log_path: MCAP file of the true state (topic /truth), None: no log.
    truth_log_rate_hz: samples per second in that log.
    status_interval_s: period of the status line on stderr (0: never).
    slip_warn_s: a tick later than this is warned about (rate-limited).
    max_catchup_s: further behind than this, the lost time is dropped.
    duration_s: stop by itself after this long (None: until stopped).
    disturbance_clock: "offboard": the sim disturbances' times count from the first time
        every vehicle is armed in OFFBOARD (the mission's first task starts then); "plant":
        from the plant's start.
    peer_timeout_s: a MAVLink peer silent this long stops getting telemetry.
    realtime: ask the OS for real-time scheduling (SCHED_FIFO 10, else nice -10) so other
        processes on a busy machine cannot delay ticks; needs root or CAP_SYS_NICE.
    protocol: the PX4 stand-in's settings (parameters, rates, thresholds).
    """

    tick_s: float = 0.002
    bind_host: str = "127.0.0.1"
    local_base_port: int = PX4_SITL_LOCAL_BASE_PORT
    remote_host: str = "127.0.0.1"
    remote_base_port: int = PX4_SITL_REMOTE_BASE_PORT
    control_port: int = DEFAULT_CONTROL_PORT
    mocap: Optional[MocapConfig] = field(default_factory=MocapConfig)
    truth_log_path: Optional[str] = None
    truth_log_rate_hz: float = 50.0
    status_interval_s: float = 10.0
    slip_warn_s: float = 0.005
    max_catchup_s: float = 0.1
    duration_s: Optional[float] = None
    disturbance_clock: str = "offboard"
    peer_timeout_s: float = 10.0
    realtime: bool = False
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)

    def __post_init__(self):
        if not 0.0005 <= self.tick_s <= 0.01:
            raise ValueError(f"tick_s {self.tick_s} outside 0.0005..0.01 s")
        if self.disturbance_clock not in ("offboard", "plant"):
            raise ValueError("disturbance_clock must be 'offboard' or 'plant'")


class LatenessHistogram:
    """Counts of tick lateness in fixed bins: 10 us wide up to 10 ms, 1 ms wide from there to
    1 s (later ticks land in the last bin; the max stays exact). 1990 counters, whatever the
    number of ticks: a day-long run holds what a minute does."""

    FINE_S = 1e-5
    FINE_BINS = 1000    # 0..10 ms
    COARSE_S = 1e-3
    COARSE_BINS = 990   # 10 ms..1 s
    N_BINS = FINE_BINS + COARSE_BINS

    __slots__ = ("_counts", "count", "max_s")

    def __init__(self):
        self._counts = [0] * self.N_BINS
        self.count = 0
        self.max_s = 0.0

    def add(self, late_s: float) -> None:
        self.count += 1
        if late_s > self.max_s:
            self.max_s = late_s
        b = int(late_s / self.FINE_S) if late_s > 0.0 else 0
        if b >= self.FINE_BINS:
            b = self.FINE_BINS - 10 + int(late_s / self.COARSE_S)
            if b >= self.N_BINS:
                b = self.N_BINS - 1
        self._counts[b] += 1

    @classmethod
    def upper_edge_s(cls, b: int) -> float:
        if b < cls.FINE_BINS:
            return (b + 1) * cls.FINE_S
        return (b - cls.FINE_BINS + 11) * cls.COARSE_S

    @property
    def bins_used(self) -> int:
        """Bins that counted a tick (for tests and diagnostics)."""
        return sum(1 for c in self._counts if c)

    def percentile_s(self, pct: float) -> float:
        """Upper edge of the bin holding the `pct` percentile, s (never above the max)."""
        if self.count == 0:
            return 0.0
        need = max(1, math.ceil(self.count * pct / 100.0))
        acc = 0
        for b, c in enumerate(self._counts):
            acc += c
            if acc >= need:
                return min(self.upper_edge_s(b), self.max_s)
        return self.max_s


class SlipStats:
    """Tick lateness: a window (since the last status line) and the whole run (since start or
    the last reset), both `LatenessHistogram`s, so nothing grows with the run's length whether
    or not status lines are taken."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self._run = LatenessHistogram()
        self._window = LatenessHistogram()

    @property
    def count(self) -> int:
        return self._run.count

    @property
    def max_s(self) -> float:
        return self._run.max_s

    def add(self, late_s: float) -> None:
        self._run.add(late_s)
        self._window.add(late_s)

    def percentile_s(self, pct: float) -> float:
        """Whole-run percentile (upper bin edge), s."""
        return self._run.percentile_s(pct)

    def take_window(self) -> dict:
        """The window's figures; starts a new window."""
        w, self._window = self._window, LatenessHistogram()
        if w.count == 0:
            return {"ticks": 0, "p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
        return {"ticks": w.count, "p50_ms": 1e3 * w.percentile_s(50),
                "p99_ms": 1e3 * w.percentile_s(99), "max_ms": 1e3 * w.max_s}

    def summary(self) -> dict:
        r = self._run
        return {"ticks": r.count, "p50_ms": 1e3 * r.percentile_s(50),
                "p99_ms": 1e3 * r.percentile_s(99), "p999_ms": 1e3 * r.percentile_s(99.9),
                "max_ms": 1e3 * r.max_s}


class PlantPortError(OSError):
    """A socket the plant needs cannot be opened; the message names the port, what it is for,
    the flag or mission field that sets it and, for a port in use, the likely cause."""

    @classmethod
    def of(cls, exc: OSError, host: str, port: int, what: str, setting: str) -> "PlantPortError":
        if exc.errno == errno.EADDRINUSE:
            text = (f"udp {host}:{port} is already in use ({what}, set by {setting}): another "
                    f"sitl-plant or flight may be running")
        else:
            text = f"cannot open udp {host}:{port} ({what}, set by {setting}): {exc.strerror}"
        return cls(exc.errno, text)

    def __str__(self) -> str:
        return str(self.strerror)


class PlantServer:
    """The running plant. `run()` blocks until `stop()` (any thread or a signal handler) or
    `duration_s`; everything else happens inside that call, in its thread."""

    def __init__(self, setup: PlantSetup, config: ServerConfig = ServerConfig()):
        self.setup = setup
        self.config = config
        self.plant = setup.build_plant()
        self._dt = setup.params.dt_s
        n = setup.n_vehicles
        self.protocols = [VehicleProtocol(i, config.protocol, name=setup.vehicle_names[i])
                          for i in range(n)]
        self.endpoints: list[VehicleEndpoint] = []
        self._socks: list = []
        try:
            for i, proto in enumerate(self.protocols):
                local = _pick(setup.local_ports, i)
                remote = _pick(setup.remote_ports, i)
                setting = f"the mission's vehicles[{i}].connection (udpout://)"
                if local is None:
                    local = 0 if config.local_base_port == 0 else config.local_base_port + i
                    setting = "sitl-plant --local-base-port"
                if remote is None:
                    remote = config.remote_base_port + i
                try:
                    ep = VehicleEndpoint(proto, (config.bind_host, local),
                                         (config.remote_host, remote), config.peer_timeout_s)
                except OSError as exc:
                    raise PlantPortError.of(exc, config.bind_host, local,
                                            f"vehicle {proto.name}'s MAVLink endpoint",
                                            setting) from exc
                self.endpoints.append(ep)
            self._open_control()
        except OSError:
            self.close()
            raise
        self._open_mocap()
        self._init_run_state()
        if setup.start == "hovering":
            for i, proto in enumerate(self.protocols):
                v = self._state.vehicles[i]  # the model starts at its static hover thrust
                hover = v.thrust_n / setup.params.vehicles[i].max_thrust_n
                proto.start_hovering(0.0, v, hover)
        self._open_truth_log()

    def _init_run_state(self) -> None:
        """The counters, clocks and schedules of a run (after the model and edges exist)."""
        setup, config, n = self.setup, self.config, self.setup.n_vehicles
        self._stop = False
        self._t0 = time.monotonic()
        self._state: PlantState = self.plant.state()
        self._applied = [None] * n
        self._sp_rx_monotonic: list[Optional[float]] = [None] * n
        self.slip = SlipStats()
        self.dropped_s = 0.0
        self.nonfinite_states = 0
        self.mocap_send_errors = 0
        self._last_slip_warn = -math.inf
        self._disturbances = list(setup.disturbances)
        self._silenced: dict[int, int] = {}  # vehicle -> dropped count when silenced
        self._mission_t0: Optional[float] = 0.0 if config.disturbance_clock == "plant" else None
        self._truth_log = None
        self.truth_log_incomplete = False
        self._truth_stop_said = False
        self._next_truth_t = 0.0
        self._next_status_t = config.status_interval_s
        self._cpu_ref = (time.process_time(), time.monotonic())  # since start or reset_slip
        self._cpu_window = self._cpu_ref  # since the last status line
        self.exit_reason = ""

    # ----------------------------------------------------------------- public
    def clock(self) -> float:
        """Plant time, s: monotonic seconds since start, less any time dropped by slip."""
        return time.monotonic() - self._t0

    def stop(self) -> None:
        """Ask `run()` to return (safe from signal handlers and other threads)."""
        self._stop = True

    @property
    def addresses(self) -> dict:
        """Where everything listens and sends (for the ready line and tests)."""
        return {
            "vehicles": [{"sysid": p.sysid, "name": p.name, "local": list(e.local_address),
                          "remote": list(e.remote)} for p, e in zip(self.protocols, self.endpoints)],
            "control_port": self.control.port,
            "mocap": None if self._mocap_dest is None else list(self._mocap_dest),
            "natnet": None if self.natnet is None else {
                "command": list(self._natnet_cmd.getsockname()),
                "data": list(self._mocap_dest) if self.natnet.config.multicast else None,
                "multicast": self.natnet.config.multicast,
                "up_axis": self.natnet.config.up_axis},
        }

    def _open_control(self) -> None:
        """The localhost control port (PlantPortError naming it and its flag if it fails)."""
        port = self.config.control_port
        try:
            self.control = ControlServer(self._answer_control, port=port)
        except OSError as exc:
            raise PlantPortError.of(exc, "127.0.0.1", port, "the plant's control port",
                                    "sitl-plant --control-port") from exc

    def _open_mocap(self) -> None:
        """The mocap stream's streamer and sockets (Vicon datagrams or a NatNet server)."""
        setup, config = self.setup, self.config
        self.mocap: Optional[MocapStreamer] = None
        self._mocap_sock = None
        self._mocap_dest = None
        self.natnet: Optional[NatNetStreamer] = None
        self._natnet_cmd = None
        if isinstance(config.mocap, NatNetConfig):
            self.mocap = self.natnet = NatNetStreamer(config.mocap, setup.vehicle_mocap_names,
                                                      setup.load_mocap_name)
            try:
                self._open_natnet(config.mocap)
            except OSError:
                self.close()
                raise
        elif config.mocap is not None:
            self.mocap = MocapStreamer(config.mocap, setup.vehicle_mocap_names,
                                       setup.load_mocap_name)
            self._mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._mocap_sock.setblocking(False)
            self._mocap_dest = (config.mocap.host, int(config.mocap.port))

    def _open_natnet(self, cfg: NatNetConfig) -> None:
        cmd = self._natnet_cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        cmd.setblocking(False)
        try:
            cmd.bind((cfg.command_host, int(cfg.command_port)))
        except OSError as exc:
            raise PlantPortError.of(exc, cfg.command_host, int(cfg.command_port),
                                    "the NatNet server's command port",
                                    "sitl-plant --natnet-command-port or the mission's "
                                    "mocap.natnet.command_port") from exc
        if cfg.multicast:
            data = self._mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            data.setblocking(False)
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                            socket.inet_aton(cfg.multicast_interface))
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            self._mocap_dest = (cfg.host, int(cfg.port))
        else:
            self._mocap_sock = cmd  # unicast frames go out of the command socket

    def _natnet_poll(self) -> None:
        sock = self._natnet_cmd
        t = self.clock()
        for _ in range(64):  # bounded: a flood cannot starve the tick
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.mocap_send_errors += 1  # e.g. ICMP port unreachable from a gone client
                continue
            for reply, dest in self.natnet.handle_command(t, data, addr):
                try:
                    sock.sendto(reply, dest)
                except OSError:
                    self.mocap_send_errors += 1

    def run(self) -> dict:
        """Serve until stopped. Returns the final status summary."""
        cfg = self.config
        tick = cfg.tick_s
        fds = {ep.fileno(): ep for ep in self.endpoints}
        control_fd = self.control.fileno()
        rlist = list(fds) + [control_fd]
        natnet_fd = self._natnet_cmd.fileno() if self._natnet_cmd is not None else None
        if natnet_fd is not None:
            rlist.append(natnet_fd)
        self._start_clock()
        k = 0  # ticks done
        next_deadline = self._t0
        log.info("plant running: %s", self.setup.source)
        try:
            while not self._stop:
                now = time.monotonic()
                if now >= next_deadline:
                    next_deadline += self._note_lateness(now, now - next_deadline,
                                                         next_deadline - self._t0, "tick")
                    k += 1
                    self._tick(next_deadline - self._t0)
                    next_deadline += tick
                    if cfg.duration_s is not None and next_deadline - self._t0 >= cfg.duration_s:
                        self.exit_reason = "duration reached"
                        break
                    continue  # look at the sockets before sleeping
                timeout = next_deadline - time.monotonic()
                try:
                    ready, _, _ = select.select(rlist, [], [], timeout if timeout > 0 else 0.0)
                except InterruptedError:
                    continue
                if not ready:
                    continue
                woke = time.monotonic()
                t = woke - self._t0
                for fd in ready:
                    if fd == control_fd:
                        self.control.poll()
                        continue
                    if fd == natnet_fd:
                        self._natnet_poll()
                        continue
                    ep = fds[fd]
                    i = ep.protocol.index
                    n_sp = ep.protocol.counters["setpoints"]
                    ep.receive(t, self._state.vehicles[i])
                    self._apply_target(i)
                    if ep.protocol.counters["setpoints"] != n_sp:
                        self._sp_rx_monotonic[i] = woke  # for latency probes (same clock)
        finally:
            if not self.exit_reason:
                self.exit_reason = "stopped"
            summary = self.status()
            self.close()
        log.info("plant stopped (%s) after %.1f s: slip p99 %.3f ms, max %.3f ms, cpu %.1f %%",
                 self.exit_reason, summary["t_s"], summary["slip"]["p99_ms"],
                 summary["slip"]["max_ms"], 100.0 * summary["cpu_fraction"])
        return summary

    def _start_clock(self) -> None:
        """Just before the loop: finer timer slack, the heap frozen (everything built so far
        lives for the whole run: a full collection must not stall a tick), real-time
        scheduling if asked (after the collection: 20-30 ms of CPU at FIFO 10 would hold
        every ground station at 5 off a CPU), and time zero."""
        _tighten_timer_slack()
        gc.collect()
        gc.freeze()
        if self.config.realtime:
            log.info("scheduling: %s", raise_priority(PLANT_FIFO))
        self._t0 = time.monotonic()
        self._cpu_ref = self._cpu_window = (time.process_time(), self._t0)

    def _note_lateness(self, now: float, late: float, t_s: float, what: str) -> float:
        """Count how late a tick (or lockstep step) started, warn (rate-limited); further behind
        than max_catchup_s (the machine stalled), drop the lost time and say so. Returns the
        time dropped, s (0.0 if none)."""
        cfg = self.config
        dropped = 0.0
        if late > cfg.max_catchup_s:
            dropped = late
            self._t0 += late
            self.dropped_s += late
            log.warning("real-time slip: %.1f ms behind, dropped (%.3f s in all)",
                        1e3 * late, self.dropped_s)
        self.slip.add(late)
        if late > cfg.slip_warn_s and now - self._last_slip_warn > 5.0:
            self._last_slip_warn = now
            log.warning("real-time slip: %s %.2f ms late at t=%.3f s", what, 1e3 * late, t_s)
        return dropped

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        if getattr(self, "control", None) is not None:
            self.control.close()
        if getattr(self, "_mocap_sock", None) is not None:
            self._mocap_sock.close()
        if getattr(self, "_natnet_cmd", None) is not None:
            self._natnet_cmd.close()
        if getattr(self, "_truth_log", None) is not None:
            self._truth_log.close()  # a full disk does not raise: the log says it stopped
            self.truth_log_incomplete = self._truth_log.incomplete()
            line = self._truth_log.summary("truth log", "plant t")
            if line:
                log.error("%s", line)
            self._truth_log = None

    # ----------------------------------------------------------------- the tick
    def _tick(self, t_s: float) -> None:
        plant = self.plant
        steps = int(round(t_s / self._dt)) - int(round(plant.t_s / self._dt))
        if steps > 0:
            plant.step_n(steps)
        state = plant.state()
        if not _finite_state(state):
            # The model should never do this; keep the last good state for the edges.
            self.nonfinite_states += 1
            if self.nonfinite_states == 1:
                log.error("model state is not finite at t=%.3f s", t_s)
        else:
            self._state = state
        state = self._state
        for i, (proto, ep) in enumerate(zip(self.protocols, self.endpoints)):
            out = proto.update(t_s, state.vehicles[i])
            if out:
                ep.send(t_s, out)
            self._apply_target(i)
            if proto._new_events:
                for te, text in proto.drain_events():
                    self._log_event(te, {"kind": "vehicle", "vehicle": proto.name,
                                         "sysid": proto.sysid, "text": text})
        for i in [i for i in self._silenced if not self.endpoints[i].silenced(t_s)]:
            ep = self.endpoints[i]
            self._event(t_s, f"{self.protocols[i].name} MAVLink output back "
                        f"({ep.silenced_dropped - self._silenced.pop(i)} messages dropped)",
                        kind="silence", vehicle=self.protocols[i].name)
        self._edges(t_s, state)

    def _mission_starts(self) -> bool:
        """The mission's first task starts once every vehicle is armed in OFFBOARD, as the
        app's does (one armed while another's OFFBOARD was denied and retried had put the
        disturbances 1.7 s early on the app's clock)."""
        return all(p.armed and p.mode[0] == 6 for p in self.protocols)

    def _edges(self, t_s: float, state: PlantState) -> None:
        """After the model has reached t_s: the mission clock, the disturbances due, the mocap
        frames, the true-state log and the status line."""
        plant = self.plant
        if self._mission_t0 is None and self._mission_starts():
            self._mission_t0 = t_s
            log.info("mission clock starts at plant t=%.3f s (every vehicle armed in OFFBOARD)",
                     t_s)
        if self._disturbances and self._mission_t0 is not None:
            tm = t_s - self._mission_t0
            while self._disturbances and self._disturbances[0].at_s <= tm:
                d = self._disturbances.pop(0)
                plant.apply_impulse(d.body, d.impulse_n_s)
                self._event(t_s, f"disturbance at mission t={d.at_s:g} s: {d.label}",
                            kind="disturbance", body=d.body, impulse_n_s=list(d.impulse_n_s),
                            mission_t_s=d.at_s)
        if self.natnet is not None:
            frames = self.natnet.update(t_s, state)
            if frames:
                dests = self.natnet.destinations(t_s)
                for data in frames:
                    for dest in dests:
                        try:
                            self._mocap_sock.sendto(data, dest)
                        except OSError:
                            self.mocap_send_errors += 1
        elif self.mocap is not None:
            for data in self.mocap.update(t_s, state):
                try:
                    self._mocap_sock.sendto(data, self._mocap_dest)
                except OSError:
                    self.mocap_send_errors += 1
        if self._truth_log is not None and t_s >= self._next_truth_t:
            self._next_truth_t = t_s + 1.0 / self.config.truth_log_rate_hz
            self._truth_log.write("/truth", t_s, self._truth_record(t_s, state))
            if self._truth_log.stopped is not None and not self._truth_stop_said:
                self._truth_stop_said = True  # once, as it happens; the count at the end
                log.error("truth log stopped at plant t=%.2fs: %s; the plant runs on",
                          self._truth_log.stopped.t_s, self._truth_log.stopped.reason)
        if self.config.status_interval_s > 0 and t_s >= self._next_status_t:
            self._next_status_t = t_s + self.config.status_interval_s
            log.info("%s", self.status_line())

    def _apply_target(self, i: int) -> None:
        target = self.protocols[i].target
        if target is self._applied[i]:
            return
        self._applied[i] = target
        q, thrust = target
        self.plant.set_target(i, AttitudeTarget(q_wxyz=tuple(q), thrust=thrust))

    def _event(self, t_s: float, text: str, kind: str = "plant", **fields) -> None:
        log.info("%s (t=%.3f s)", text, t_s)
        self._log_event(t_s, {"kind": kind, "text": text, **fields})

    def _log_event(self, t_s: float, payload: dict) -> None:
        if self._truth_log is not None:
            try:
                self._truth_log.write("/event", t_s, {"t_s": t_s, "mono_s": self.mono_s(t_s),
                                                      **payload})
            except Exception:  # noqa: BLE001 - logging must not stop the plant
                pass

    # ----------------------------------------------------------------- truth and status
    def truth(self, state: Optional[PlantState] = None) -> dict:
        """The true state as a JSON-able dict (world ENU, SI)."""
        s = state or self._state
        vehicles = []
        for i, (v, p) in enumerate(zip(s.vehicles, self.protocols)):
            vehicles.append({
                "name": p.name, "mocap_body": self.setup.vehicle_mocap_names[i],
                "sysid": p.sysid, "position_m": list(v.position_m),
                "velocity_m_s": list(v.velocity_m_s), "q_wxyz": list(v.q_wxyz),
                "omega_rad_s": list(v.omega_rad_s), "thrust_n": v.thrust_n,
                "on_ground": v.on_ground, "armed": p.armed,
                "mode": _mode(p),
                "target_thrust": p.target[1],
            })
        return {
            "t_s": s.t_s,
            "vehicles": vehicles,
            "load": {"mocap_body": self.setup.load_mocap_name,
                     "position_m": list(s.load_position_m),
                     "velocity_m_s": list(s.load_velocity_m_s), "on_ground": s.load_on_ground},
            "cable_tension_n": list(s.cable_tension_n),
            "cable_taut": list(s.cable_taut),
            "cable_lengths_m": list(self.setup.params.cable_lengths_m),
            "wind_m_s": list(s.wind_m_s),
        }

    def _truth_record(self, t_s: float, s: PlantState) -> dict:
        """One /truth sample of the log, with the lockstep simulator's keys (load_m,
        load_v_m_s, load_on_ground, tension_n, vehicles[].p_m/v_m_s/q) so the project's log
        readers (offboard.analysis.logtrace) take it, plus the plant's extras."""
        m0 = self._mission_t0
        return {
            "load_m": s.load_position_m, "load_v_m_s": s.load_velocity_m_s,
            "load_on_ground": s.load_on_ground, "tension_n": s.cable_tension_n,
            "cable_taut": s.cable_taut, "wind_m_s": s.wind_m_s,
            "mission_t_s": None if m0 is None else t_s - m0,
            "mono_s": self.mono_s(t_s),  # to put the flight log's ticks beside it (logtrace)
            "vehicles": [{"p_m": v.position_m, "v_m_s": v.velocity_m_s, "q": v.q_wxyz,
                          "w_rad_s": v.omega_rad_s, "thrust_n": v.thrust_n,
                          "on_ground": v.on_ground, "armed": p.armed, "mode": _mode(p)}
                         for v, p in zip(s.vehicles, self.protocols)],
        }

    def _status_common(self) -> dict:
        """The status fields every plant has: time, step lateness, CPU, mocap, disturbances."""
        cpu_now, wall_now = time.process_time(), time.monotonic()
        cpu_ref, wall_ref = self._cpu_ref
        return {
            "t_s": self.clock(),
            "slip": self.slip.summary(),
            "dropped_s": self.dropped_s,
            "cpu_fraction": (cpu_now - cpu_ref) / max(1e-9, wall_now - wall_ref),
            "mocap": None if self.mocap is None else dict(self.mocap.status(),
                                                          send_errors=self.mocap_send_errors),
            "mission_clock_t0_s": self._mission_t0,
            "pending_disturbances": len(self._disturbances),
        }

    def _take_cpu_window(self) -> float:
        """CPU fraction since the last status line; starts a new window."""
        cpu_now, wall_now = time.process_time(), time.monotonic()
        c0, w0 = self._cpu_window
        self._cpu_window = (cpu_now, wall_now)
        return (cpu_now - c0) / max(1e-9, wall_now - w0)

    def status(self) -> dict:
        return {
            **self._status_common(),
            "vehicles": [dict(p.status(), local=list(e.local_address), remote=list(e.remote),
                              peers=[f"{a}:{b}" for a, b in e.peers],
                              send_errors=e.send_errors,
                              silenced=e.silenced(self.clock()),
                              silenced_dropped=e.silenced_dropped,
                              last_setpoint_rx_monotonic_s=self._sp_rx_monotonic[i])
                         for i, (p, e) in enumerate(zip(self.protocols, self.endpoints))],
            "plant": {"rejected_targets": self.plant.rejected_targets,
                      "clamped_targets": self.plant.clamped_targets,
                      "nonfinite_states": self.nonfinite_states},
        }

    def status_line(self) -> str:
        """One line for stderr: slip, CPU, and per vehicle mode and bad-input counters."""
        w = self.slip.take_window()
        cpu = self._take_cpu_window()
        parts = [f"t={self.clock():.1f}s slip p50={w['p50_ms']:.2f} p99={w['p99_ms']:.2f} "
                 f"max={w['max_ms']:.2f} ms cpu={100 * cpu:.0f}%"]
        for p in self.protocols:
            c = p.counters
            bad = (f"crc={c['bad_crc']} garbage={c['garbage']} trunc={c['truncated']} "
                   f"unknown={c['unknown_msg']} nan={c['setpoint_nan'] + c['setpoint_bad_q']} "
                   f"clamped={c['thrust_clamped']} other_target={c['other_target']}")
            parts.append(f"{p.sysid}:{_mode(p)}{' ARMED' if p.armed else ''}"
                         f"{' FAILSAFE' if p.failsafe else ''} sp={c['setpoints']} "
                         f"vision={c['vision_ok']}/{c['vision_rejected']}rej bad[{bad}]")
        if self.mocap is not None:
            m = self.mocap
            parts.append(f"mocap sent={m.sent} dropped={m.dropped}")
        return " | ".join(parts)

    # ----------------------------------------------------------------- control port
    def mono_s(self, t_s: float) -> float:
        """The time.monotonic() instant of plant time t_s (CLOCK_MONOTONIC, one clock for every
        process on the machine). Not a fixed offset: time dropped after a stall moves it."""
        return self._t0 + t_s

    def _answer_control(self, req: dict) -> dict:
        """The control port's answer, its plant time also as a monotonic instant (mono_s)."""
        reply = self.handle_control(req)
        t = reply.get("t_s")
        if isinstance(t, (int, float)) and not isinstance(t, bool):
            reply["mono_s"] = self.mono_s(t)
        return reply

    def handle_control(self, req: dict) -> dict:
        cmd = req.get("cmd")
        t = self.clock()
        if cmd == "ping":
            return {"ok": True, "t_s": t, **self.addresses}
        if cmd == "truth":
            return {"ok": True, **self.truth()}
        if cmd == "status":
            out = {"ok": True, **self.status()}
            if req.get("reset_slip"):
                self.slip.reset()
                self._cpu_ref = (time.process_time(), time.monotonic())
            return out
        if cmd == "poke":
            body = self.setup.body_index(req.get("body", "load"))
            imp = _vec3(req.get("impulse_n_s"), "impulse_n_s")
            self.plant.apply_impulse(body, imp)
            self._event(t, f"poke {req.get('body', 'load')} {imp} N s (control port)",
                        kind="disturbance", body=body, impulse_n_s=list(imp))
            return {"ok": True, "t_s": t, "body": body, "impulse_n_s": list(imp)}
        if cmd == "wind":
            vel = _vec3(req.get("velocity_m_s"), "velocity_m_s")
            self.plant.set_wind(vel)
            self._event(t, f"wind {vel} m/s (control port)")
            return {"ok": True, "t_s": t, "velocity_m_s": list(vel)}
        if cmd == "occlude":
            if self.mocap is None:
                raise ValueError("no mocap stream")
            body = str(req.get("body", self.setup.load_mocap_name))
            if body in self.setup.vehicle_names:
                body = self.setup.vehicle_mocap_names[self.setup.vehicle_names.index(body)]
            if body == "load":
                body = self.setup.load_mocap_name
            dur = float(req.get("duration_s", math.inf))
            self.mocap.occlude(body, t, t + dur)
            self._event(t, f"occlude {body} for {dur:g} s (control port)")
            return {"ok": True, "t_s": t, "body": body, "until_s": t + dur}
        if cmd == "inject_mocap":
            # raw datagrams out of the mocap socket to where the frames go (tests of the
            # ground station's handling of bad packets from the real sender)
            if self.mocap is None:
                raise ValueError("no mocap stream")
            packets = [bytes.fromhex(str(h)) for h in req.get("hex", [])]
            dests = (self.natnet.destinations(t) if self.natnet is not None
                     else [self._mocap_dest])
            sent = 0
            for data in packets:
                for dest in dests:
                    try:
                        self._mocap_sock.sendto(data, dest)
                        sent += 1
                    except OSError:
                        self.mocap_send_errors += 1
            self._event(t, f"{len(packets)} raw mocap packet(s) injected (control port)")
            return {"ok": True, "t_s": t, "sent": sent}
        if cmd == "natnet_assets":
            # renumber the NatNet rigid bodies, as editing Motive's assets would
            if self.natnet is None:
                raise ValueError("no NatNet stream")
            ids = self.natnet.reassign_ids(int(req.get("first_id", 100)))
            self._event(t, f"NatNet rigid bodies renumbered {ids} (control port)")
            return {"ok": True, "t_s": t, "rigid_body_ids": ids}
        if cmd == "mode":
            # the vehicle changes mode by itself (as PX4 on a failsafe or an RC mode switch)
            from sitl_plant.mavlink_protocol import MODE_HOLD, MODE_LAND

            i = self.setup.body_index(req.get("vehicle", 0))
            modes = {"AUTO.LOITER": MODE_HOLD, "HOLD": MODE_HOLD, "AUTO.LAND": MODE_LAND,
                     "LAND": MODE_LAND}
            name = str(req.get("mode", "AUTO.LOITER")).upper()
            if i == "load" or name not in modes:
                raise ValueError("mode wants a vehicle and one of " + ", ".join(modes))
            self.protocols[i]._set_mode(t, modes[name], self._state.vehicles[i])
            self._event(t, f"vehicle {self.protocols[i].name} to {name} (control port)")
            return {"ok": True, "t_s": t, "vehicle": i, "mode": _mode(self.protocols[i])}
        if cmd == "spin":
            # a blow on a rotor arm: add body rates (FLU, rad/s) to vehicle i
            i = self.setup.body_index(req.get("body", 0))
            dw = _vec3(req.get("omega_rad_s"), "omega_rad_s")
            if i == "load":
                raise ValueError("spin wants a vehicle")
            self.plant.apply_angular_impulse(i, dw)
            self._event(t, f"spin {self.protocols[i].name} {dw} rad/s (control port)")
            return {"ok": True, "t_s": t, "body": i, "omega_rad_s": list(dw)}
        if cmd == "silence":
            # the vehicle's radio goes dead towards the ground station: it sends nothing
            # (telemetry, heartbeats, answers) for duration_s, still hears and obeys
            i = self.setup.body_index(req.get("vehicle", 0))
            dur = float(req.get("duration_s", math.nan))
            if i == "load" or not (0.0 < dur <= 3600.0):
                raise ValueError("silence wants a vehicle and duration_s in (0, 3600] s")
            ep = self.endpoints[i]
            ep.silence(t + dur)
            self._silenced[i] = ep.silenced_dropped
            self._event(t, f"silence {self.protocols[i].name} MAVLink output for {dur:g} s "
                        f"(control port)", kind="silence", vehicle=self.protocols[i].name,
                        duration_s=dur)
            return {"ok": True, "t_s": t, "vehicle": i, "until_s": t + dur}
        if cmd == "stop":
            self.exit_reason = "stop requested on the control port"
            self.stop()
            return {"ok": True, "t_s": t}
        raise ValueError(f"unknown cmd {cmd!r}: ping, truth, status, poke, wind, occlude, "
                         f"mode, spin, silence, stop")

    # ----------------------------------------------------------------- truth log
    def _open_truth_log(self) -> None:
        path = self.config.truth_log_path
        if not path:
            return
        from offboard.analysis.flightlog import FlightLog  # mcap import only when asked for

        # written by a thread of its own from a bounded queue, never in the step; a full
        # queue drops, a failing disk stops the log (the plant runs on, exit 5 at the end)
        self._truth_log = FlightLog(path, realtime=True, decimals=5)
        self._truth_log.write("/plant", 0.0, {
            "source": self.setup.source,
            "vehicles": list(self.setup.vehicle_names),
            "vehicle_mocap_bodies": list(self.setup.vehicle_mocap_names),
            "load_mocap_body": self.setup.load_mocap_name,
            "cable_lengths_m": list(self.setup.params.cable_lengths_m),
            "vehicle_mass_kg": [v.mass_kg for v in self.setup.params.vehicles],
            "load_mass_kg": self.setup.params.load.mass_kg,
            "dt_s": self._dt, "truth_rate_hz": self.config.truth_log_rate_hz,
            "wall_clock_start_unix_s": time.time(),
        })
        log.info("true-state log: %s (topic /truth at %g Hz)", path, self.config.truth_log_rate_hz)


def _tighten_timer_slack() -> None:
    """Linux lets a sleeping thread wake up to 50 us late (timer slack) to save power; ask
    for 1 us instead. Best effort: elsewhere, or refused, the default stays."""
    try:
        import ctypes
        import sys

        if sys.platform.startswith("linux"):
            ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK
    except Exception:  # noqa: BLE001 - an optimisation only
        pass


def _pick(seq, i):
    return seq[i] if i < len(seq) else None


def _mode(p: VehicleProtocol) -> str:
    from sitl_plant.mavlink_protocol import mode_name
    return mode_name(*p.mode)


def _vec3(value: Any, what: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"{what} must be a list of 3 numbers")
    out = tuple(float(c) for c in value)
    if not all(math.isfinite(c) for c in out):
        raise ValueError(f"{what} must be finite")
    return out


def _finite_state(s: PlantState) -> bool:
    vals = list(s.load_position_m) + list(s.load_velocity_m_s)
    for v in s.vehicles:
        vals.extend(v.position_m)
        vals.extend(v.velocity_m_s)
        vals.extend(v.q_wxyz)
        vals.extend(v.omega_rad_s)
    return all(math.isfinite(c) for c in vals)


__all__ = ["LatenessHistogram", "PlantServer", "ServerConfig", "SlipStats"]
