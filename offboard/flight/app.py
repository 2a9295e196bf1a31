"""`offboard fly`: the asyncio flight application.

Reads top to bottom like a MAVSDK example:

1. load the mission (bad file: exit 2, nothing armed), open the flight log;
2. listen to the Vicon stream, feed the estimator;
3. connect one `VehicleLink` (one Mavsdk instance, one link) per vehicle; the PX4 preflight
   check reads each vehicle's parameters (`offboard.flight.preflight`): a refusal exits 6,
   nothing armed (`--set-px4-params` writes the values first); THR_MDL_FAC sets the thrust
   curve (`offboard.core.px4_thrust`);
4. wait until mocap sees every body, forward each vehicle's own pose to it;
5. pre-stream idle setpoints, start OFFBOARD, arm, retried until PX4 is ready;
6. run the outer loop at the mission's rate on absolute deadlines, their phase steered to just
   after the mocap frames' arrival: estimate -> runner -> setpoints for all vehicles, log,
   check the failsafes;
7. when the runner is done (landed), disarm, close links and log.

Safety (each leads to a defined action, logged as a /event "failsafe"):
- watchdog thread: the loop missed its deadline by more than `control.watchdog_margin_s`
  -> every vehicle is told to LAND from the watchdog thread (MAVSDK would otherwise keep
  resending the last setpoint and PX4's offboard-loss failsafe would never fire);
- load not seen by mocap: swing control off (runner) and the vehicles hold the load where it is
  for `LOAD_LOST_LAND_S`, then land (the mission does not resume by itself, even if the load
  is seen again: the operator lands and starts again);
- an exception in a control step: PX4's LAND on every vehicle, exit 1;
- a vehicle not seen by mocap: all vehicles hold for `VEHICLE_LOST_HOLD_S`, then land together
  (the lost one flies on PX4's telemetry position meanwhile);
- a vehicle leaves OFFBOARD by itself (noticed within a second): it is left to PX4, the others
  hold and land (if PX4 only holds it, in HOLD, it is told to LAND as they land);
- a vehicle outside the geofence or tilted past its limit by more than `TILT_MARGIN_DEG`: land;
- a vehicle's link lost (nothing heard for `control.link_lost_after_s`): reported at once with
  what happens now (`offboard.flight.link_supervisor`): the app sends it no more setpoints,
  PX4's own offboard-loss failsafe takes it after COM_OF_LOSS_T with the action read from the
  vehicle at connect; the others hold, then land together; a link back is reported, the
  course stands.
  The outcome is "aborted: q1 link lost at t=...", exit code 4 (EXIT_LINK_LOST);
- Ctrl-C / SIGTERM: land, disarm, close the log; a second one aborts at once: PX4's own LAND on
  every vehicle, no more setpoints. Either way the exit code is 130 (the mission did not finish).

MAVSDK's own log lines are summarised per vehicle (`offboard.flight.log_summary`: the first
occurrence, a count every few seconds, "recovered after N s") at the app's log level, in the
live view and in the flight log as /event "mavsdk".
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import logging
import math
import sys
import threading
import time
from typing import Optional

from mocap_input.estimator import MocapEstimator
from mocap_input.sender_pin import SenderPin
from offboard.flight.mocap import mocap_missing_hint, mocap_receiver, start_mocap

from offboard.core.control import AttitudeSetpoint
from offboard.flight.ctl import ControlServer
from offboard.flight.link_supervisor import LinkSupervisor
from offboard.core.px4_thrust import px4_thrust_command
from offboard.flight.sitl import PlantStartError, sitl_plant  # noqa: F401 - the CLI's
from offboard.analysis.flightlog import FlightLog
from offboard.mission.plan import flight_plan
from offboard.core.runner import BodyEstimate, MissionRunner, SystemEstimate, tick_payload
from offboard.core.swing_limit import SwingLimit
from offboard.flight.ports import (PortBusy, ctl_port, live_port, mavlink_ports, mocap_port,
                                   probe)
from offboard.flight.operator import OperatorControls
from offboard.flight.fly_options import FlyOptions, LoopHealth
from offboard.flight.status_view import StatusView

log = logging.getLogger("offboard.flight.app")

PRESTREAM_S = 1.0          # setpoints flowing before OFFBOARD (PX4 wants > 2 Hz beforehand)
MOCAP_WAIT_S = 10.0        # every body must be seen within this before arming
ARM_READY_TIMEOUT_S = 30.0  # OFFBOARD + arm retried this long (PX4's EKF2 settles first)
ARM_RETRY_S = 1.5          # between tries of OFFBOARD + arm on a vehicle that denied
ARM_CONFIRM_S = 2.0        # an accepted arm not seen in telemetry by then is tried again
CONNECT_TIMEOUT_S = 15.0
LOAD_LOST_LAND_S = 5.0     # hold this long without the load, then land
VEHICLE_LOST_HOLD_S = 1.0  # hold this long when a vehicle is lost, then land together
OFFBOARD_LOSS_S = 0.5      # a vehicle out of OFFBOARD for this long is taken as gone
TILT_MARGIN_DEG = 15.0     # measured tilt above limits.tilt_max_deg + this: land
MOCAP_LOST_TICKS = 2       # a body stale on this many ticks in a row is lost (one late tick
                           # can find the newest frames still unread in the socket)
DISARM_TIMEOUT_S = 10.0
LIVE_BUDGET = 0.5          # a tick already this share of a period in: no scene this tick
MOCAP_LEAD_S = 0.0015      # ticks are steered to this long after a mocap frame arrives
MOCAP_GAIN = 0.2           # fraction of the phase error taken out per tick
MOCAP_STEP_S = 0.001       # at most this much per tick (tick intervals stay period +- 1 ms)
EXIT_PORT_BUSY = 2         # a port the flight listens on is taken (nothing armed)
EXIT_BAD_INPUT = 2         # bad input: e.g. a flight log that cannot be opened (nothing armed)
EXIT_MOCAP_CONFLICT = 3    # two mocap senders stream the mission's bodies at start (not armed)
EXIT_LINK_LOST = 4         # a vehicle's link was lost in flight (whatever else happened)
EXIT_LOG_INCOMPLETE = 5    # flown and passed, but the flight log is incomplete (a disk)
LOG_DECIMALS = 4           # the flight log's floats: 0.1 mm, 1e-4 rad (0.006 deg), below
                           # mocap noise; a two-vehicle flight 28 MB an hour, 32 with 5
EXIT_PX4_REFUSED = 6       # refused by the PX4 preflight check (offboard.flight.preflight)


class MocapConflict(RuntimeError):
    """Two senders stream the mission's bodies before arming: which one is the lab's?"""


class FlightApp(OperatorControls):
    def __init__(self, mission, mission_path: str, options: FlyOptions, clock=time.monotonic):
        self.mission = mission
        self.mission_path = mission_path
        self.options = options
        self.clock = clock
        self.plan = flight_plan(mission)
        self.runner = MissionRunner(self.plan)
        self.names = list(mission.vehicle_names)
        self.bodies = [v.mocap_body for v in mission.vehicles]
        self.load_body = mission.load.mocap_body
        self.estimator = MocapEstimator(self.bodies + [self.load_body],
                                        stale_after_s=mission.mocap.stale_after_s)
        # whose mocap may steer: the mission's hosts, or the first sender of its bodies
        self.pin = SenderPin(self.bodies + [self.load_body],
                             allowed_sources=mission.mocap.allowed_sources or None,
                             on_event=self._on_pin_event)
        self.receiver = None
        self.links = []
        self.flog: Optional[FlightLog] = None
        self.live = None  # offboard.live.session.LiveSession: the scene (log) and --live
        self.health = LoopHealth()
        self.period_s = 1.0 / mission.control.rate_hz
        self.t0: Optional[float] = None  # mission time zero (monotonic)
        self.last_tick_mono: Optional[float] = None
        self.failures: list[str] = []
        self.failsafe: Optional[str] = None
        self._stop_requests = 0
        self._aborted = False
        self._abandoned: set[int] = set()  # vehicles left to PX4 (out of OFFBOARD)
        self._abandoned_told_to_land: set[int] = set()
        self._offboard_lost_since: dict[int, float] = {}
        self._load_lost_since: Optional[float] = None
        self._vehicle_lost = False
        self._swing_limit = SwingLimit(mission.control.swing_limit_deg)
        self._stale_ticks: dict[str, int] = {}
        self._last_frame_t: Optional[float] = None  # arrival of the newest mocap datagram
        ratio = mission.mocap.rate_hz / mission.control.rate_hz
        self._mocap_period_s = 1.0 / mission.mocap.rate_hz
        self._mocap_lock = ratio >= 1.0 and abs(ratio - round(ratio)) < 1e-6
        self._stall_s = 0.0
        self._watchdog_fired = threading.Event()
        self._stop_watchdog = False
        self._loop_done = False
        self._tick_snapshot: dict = {}
        self.view = StatusView(interactive=options.interactive)
        self._mocap_where = ""  # where the mocap receiver listens (Vicon or NatNet), for events
        self.supervisor = LinkSupervisor(self, mission.control.link_lost_after_s)
        self._outcome: Optional[str] = None
        self._log_stop_said = False
        self._thr_mdl_fac: dict[int, Optional[float]] = {}  # per vehicle, from the preflight

    # ------------------------------------------------------------------ helpers
    def mission_time(self) -> float:
        return 0.0 if self.t0 is None else self.clock() - self.t0

    def event(self, kind: str, text: str, **data) -> None:
        t = self.mission_time()
        ev = {"t_s": t, "kind": kind, "text": text, **data}
        log.warning(text) if kind in ("failsafe", "failure") else log.info(text)
        if self.flog is not None:
            self.flog.write("/event", t, ev)
        self.view.note(text)

    def _estimate(self, now: float) -> SystemEstimate:
        vs = []
        for i, body in enumerate(self.bodies):
            e = self.estimator.estimate(body, now)
            if e.stale and self.links:
                snap = self.links[i].snapshot()  # fall back on PX4's own estimate
                if snap.position_enu_m is not None:
                    vs.append(BodyEstimate(snap.position_enu_m, snap.velocity_enu_m_s, True))
                    continue
            vs.append(BodyEstimate(e.position_m, e.velocity_m_s, e.stale, e.q_wxyz, e.age_s))
        e = self.estimator.estimate(self.load_body, now)
        return SystemEstimate(tuple(vs), BodyEstimate(e.position_m, e.velocity_m_s, e.stale))

    # ------------------------------------------------------------------ main flow
    async def run(self) -> int:
        """The flight; its exit code, 5 (flown, log incomplete) in place of 0 when the
        flight log, closed at the end, stopped or dropped records that matter."""
        code = await self._run()
        if code == 0 and self.flog is not None and self.flog.incomplete():
            return EXIT_LOG_INCOMPLETE
        return code

    async def _run(self) -> int:
        from offboard.flight.link import VehicleLink

        loop = asyncio.get_running_loop()
        self._install_signals(loop)
        if self.options.log_path or self.options.live:  # the live view: the log's channels
            try:  # written by a thread of its own: never waits on, or dies of, its disk
                self.flog = FlightLog(self.options.log_path, realtime=True,
                                      decimals=LOG_DECIMALS)
            except OSError as exc:
                self._refuse(f"cannot write the flight log {self.options.log_path}: "
                             f"{exc.strerror or exc}; nothing armed")
                return EXIT_BAD_INPUT
            record = {"name": self.mission.name, "file": self.mission_path, "mode": "fly",
                      "sitl": self.options.sitl, "vehicles": self.names,
                      "text": open(self.mission_path).read()}
            if self.options.gains_path:
                with open(self.options.gains_path) as f:
                    record.update(gains_file=self.options.gains_path, gains_text=f.read())
            self.flog.write("/mission", 0.0, record)
        receiver = self.receiver = mocap_receiver(self.mission, self.bodies + [self.load_body],
                                                  self._on_frame, self.clock,
                                                  sender_pin=self.pin)
        ctl = ControlServer(self._on_control)
        watchdog = threading.Thread(target=self._watchdog, name="offboard-watchdog",
                                    daemon=True)
        vision_task = None
        self.supervisor.start()
        try:
            await self._listen(receiver, ctl)
            self._start_live(loop)
            self.event("start", f"mission {self.mission.name}: {len(self.names)} vehicle(s), "
                       f"mocap {self._mocap_where} ({self._pin_text()}), "
                       f"control on udp {ctl.port}")
            self.links = [VehicleLink(v.name, v.connection, logging.getLogger(
                f"offboard.flight.link.{v.name}")) for v in self.mission.vehicles]
            await asyncio.gather(*(self._connect(i, link) for i, link in enumerate(self.links)))
            self.event("connected", "all vehicles connected")
            if not await self._preflight():
                return EXIT_PX4_REFUSED
            await self.supervisor.read_offboard_loss()
            await self._wait_for_mocap()
            vision_task = asyncio.create_task(self._forward_vision(), name="vision")
            await self._take_control()
            self._keys_on(loop)
            watchdog.start()
            # What set-up built lives for the whole flight: out of the collector's scans, so
            # a full collection in flight costs microseconds, not 20-30 ms (an overrun)
            gc.collect()
            gc.freeze()
            code = await self._control_loop()
            self._loop_done = True  # the watchdog watches the loop only while it flies
            await self._finish()
            return self._final_code(code)
        except PortBusy as exc:  # before anything was armed
            self._refuse(str(exc))
            return EXIT_PORT_BUSY
        except MocapConflict as exc:
            self._refuse(str(exc))
            return EXIT_MOCAP_CONFLICT
        except (ConnectionError, TimeoutError, RuntimeError) as exc:
            self.event("failure", f"flight aborted before take-off or during set-up: {exc}")
            self.failures.append(str(exc))
            await self._emergency_land()
            self._outcome = f"aborted before take-off or during set-up: {exc}"
            return 1
        finally:
            self._stop_watchdog = True
            if vision_task is not None:
                vision_task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await vision_task
            self._keys_off(loop)
            ctl.close()
            receiver.close()
            if self.pin.dropped:
                self.event("mocap", f"mocap: {self.pin.dropped} datagram(s) from other senders "
                           f"dropped ({self._dropped_text()})", **self.pin.summary())
            for link in self.links:
                with contextlib.suppress(Exception):
                    await link.close()
            await self.supervisor.stop()
            if self._outcome:
                self.event("outcome", self._outcome)
            self.view.close()
            if self.live is not None:
                self.live.close()
            if self.flog is not None:
                self.flog.close(outcome=self._outcome)
                if self.flog.summary():  # one line: where it stopped, why, what was lost
                    print(f"offboard fly: {self.flog.summary()}", file=sys.stderr, flush=True)
            try:
                self._write_report()
            except OSError as exc:  # its disk full too: the flight is over, say so, go on
                print(f"offboard fly: report not written to {self.options.report_path}: "
                      f"{exc.strerror or exc}", file=sys.stderr, flush=True)

    def _start_live(self, loop) -> None:
        """The scene in the log and, with --live, the Foxglove server: its services go
        through `_on_control`, in this loop, as `offboard ctl`'s requests do."""
        if self.flog is None or self.options.live_session is None:
            return
        try:
            self.live = self.options.live_session(self.flog, self._on_control, loop)
        except RuntimeError as exc:  # the SDK's bind error
            host, port = self.options.live
            if "in use" in str(exc):  # taken since --live was checked
                import errno

                raise PortBusy(live_port(host, port), OSError(errno.EADDRINUSE, "in use"),
                               others="another flight or live view") from None
            raise RuntimeError(f"live view: cannot serve on {host}:{port} ({exc}); "
                               f"nothing armed") from exc

    def _on_frame(self, t_s: float, frame) -> None:
        self.estimator.add_frame(t_s, frame)
        self._last_frame_t = t_s

    async def _listen(self, receiver, ctl) -> None:
        """Open the mocap and control ports and check the MAVLink ones (PortBusy if taken)."""
        m = self.mission.mocap
        try:
            self._mocap_where = await start_mocap(receiver, self.mission)
        except OSError as exc:
            raise PortBusy(mocap_port(m), exc) from None
        try:
            await ctl.start(port=self.options.ctl_port)
        except OSError as exc:
            raise PortBusy(ctl_port(self.options.ctl_port), exc) from None
        for port in mavlink_ports(self.mission.vehicles):  # MAVSDK would share a taken one
            busy = probe(port)
            if busy is not None:
                raise busy

    async def _connect(self, i: int, link) -> None:
        from offboard.flight.link import LinkError

        try:
            await link.connect(CONNECT_TIMEOUT_S)
        except LinkError as exc:  # taken between the probe and MAVSDK's bind
            ports = [p for p in mavlink_ports(self.mission.vehicles[i:i + 1])]
            if "BIND_ERROR" in str(exc) and ports:
                import errno

                raise PortBusy(ports[0], OSError(errno.EADDRINUSE, "in use")) from None
            raise

    def _refuse(self, text: str) -> None:
        """Set-up refused before arming: one line on stderr, an event in the flight log."""
        self.failures.append(text)
        if self.flog is not None:
            t = self.mission_time()
            self.flog.write("/event", t, {"t_s": t, "kind": "failure", "text": text})
        print(f"offboard fly: {text}", file=sys.stderr, flush=True)

    async def _preflight(self) -> bool:
        """Each vehicle's PX4 parameters checked before anything is armed
        (offboard.flight.preflight): warnings said, refusals said with what to set, False
        if any remain. With --set-px4-params the refusals' values are written first (and
        said), then read and checked again. Also reads THR_MDL_FAC for the thrust curve."""
        from offboard.flight import preflight as P

        async def check() -> list[list]:
            got = await asyncio.gather(*(link.read_params(P.PARAM_TYPES)
                                         for link in self.links))
            for i, values in enumerate(got):
                f = values.get("THR_MDL_FAC")
                self._thr_mdl_fac[i] = f if f is not None and 0.0 <= f <= 1.0 else None
            return [P.check_vehicle(name, values, P.needs_of(self.mission, i))
                    for i, (name, values) in enumerate(zip(self.names, got))]

        findings = await check()
        if self.options.set_px4_params and any(P.fixes(f) for f in findings):
            for link, found in zip(self.links, findings):
                wrote = []
                for name, value in P.fixes(found).items():
                    try:
                        await link.write_param(name, value, P.PARAM_TYPES[name])
                        wrote.append(f"{name}={value:g}")
                    except (RuntimeError, ValueError) as exc:
                        self.event("preflight", f"{link.name}: {name} not written: {exc}")
                if wrote:
                    text = f"{link.name}: --set-px4-params wrote {', '.join(wrote)}"
                    self.event("px4_params", text, vehicle=link.name, wrote=wrote)
                    print(f"offboard fly: {text}", file=sys.stderr, flush=True)
            findings = await check()
        refused = [f for found in findings for f in P.refusals(found)]
        for found in findings:
            for f in found:
                if not f.refuse:
                    self.event("preflight", f"PX4 preflight warning: {f.line()}",
                               vehicle=f.vehicle, param=f.param)
                    print(f"offboard fly: PX4 preflight warning: {f.line()}",
                          file=sys.stderr, flush=True)
        if not refused:
            self.event("preflight", "PX4 preflight check passed"
                       + (" (with warnings)" if any(findings) else ""))
            return True
        for f in refused:
            self.event("preflight", f"PX4 preflight: {f.line()}", vehicle=f.vehicle,
                       param=f.param, value=f.value, fix=f.fix)
        self._refuse("PX4 preflight check refused the flight, nothing armed"
                     + "".join(f"\n  {f.line()}" for f in refused)
                     + ("\n  (offboard fly --set-px4-params writes these)"
                        if any(f.fix is not None for f in refused) else ""))
        self._outcome = "refused by the PX4 preflight check, nothing armed"
        return False

    async def _wait_for_mocap(self) -> None:
        deadline = self.clock() + MOCAP_WAIT_S
        while True:
            now = self.clock()
            self.pin.update(now)
            if self.pin.conflict:
                raise MocapConflict(self.pin.events[-1].text if self.pin.events else
                                    "two mocap senders at start: not arming")
            missing = [b for b in self.bodies + [self.load_body]
                       if self.estimator.estimate(b, now).stale]
            if not missing:
                return
            if now > deadline:
                dropped = (f"; {self.pin.dropped} datagram(s) from other senders dropped "
                           f"({self._dropped_text()})" if self.pin.dropped else "")
                hint = mocap_missing_hint(self.receiver, self.mission)
                raise RuntimeError(f"mocap does not see {', '.join(missing)} after "
                                   f"{MOCAP_WAIT_S:.0f} s ({hint}, "
                                   f"{self._pin_text()}{dropped}): nothing armed")
            await asyncio.sleep(0.05)

    async def _forward_vision(self) -> None:
        """Each vehicle gets its own mocap pose (never another's) at the mocap rate. A link
        that refuses it (MAVSDK lost the vehicle for a moment: NO_SYSTEM) is said once and
        tried again at the next frame: forwarding must outlive a stall, or PX4 would lose
        its vision fusion for the rest of the flight."""
        from offboard.flight.link import LinkError

        period = 1.0 / self.mission.mocap.rate_hz
        failing: set[int] = set()
        while True:
            now = self.clock()
            for i, (link, body) in enumerate(zip(self.links, self.bodies)):
                e = self.estimator.estimate(body, now)
                if e.stale or e.q_wxyz is None:
                    continue
                try:
                    await link.send_vision_pose(int(now * 1e6), e.position_m, e.q_wxyz)
                except ValueError:
                    continue
                except LinkError as exc:
                    if i not in failing:
                        failing.add(i)
                        self.event("error", f"mocap pose not forwarded to {link.name}: {exc} "
                                   f"(tried again every frame)")
                    continue
                if i in failing:
                    failing.discard(i)
                    self.event("link", f"mocap pose forwarded to {link.name} again")
            await asyncio.sleep(period)

    async def _take_control(self) -> None:
        """Setpoints first, then OFFBOARD, then arm, per vehicle, retried until every vehicle
        is armed in OFFBOARD or ARM_READY_TIMEOUT_S has passed (a RuntimeError then).

        This order, not arm-then-OFFBOARD, because without GPS PX4 denies arming in the mode
        it boots in (Hold needs a global position) and allows it in OFFBOARD, which needs a
        setpoint stream but no global position (FACTS.md, "A sequence that arms without
        GPS"). Retried, because PX4 denies arming until EKF2 has settled on the mocap (3-5 s
        after boot: "Resolve system health failures first"); a denial before that is not a
        failure. A vehicle that disarmed itself meanwhile (COM_DISARM_PRFLT: armed too long
        on the ground) is armed again. Thrust 0: armed in OFFBOARD the motors idle.
        """
        from offboard.flight.link import LinkError

        idle = [AttitudeSetpoint(0.0, 0.0, v.yaw_rad, 0.0) for v in self.plan.vehicles]

        async def stream(duration_s: float) -> None:
            t_end = self.clock() + duration_s
            while self.clock() < t_end:
                for link, sp in zip(self.links, idle):
                    await link.send_attitude(sp)
                await asyncio.sleep(self.period_s)

        async def engage(link) -> Optional[str]:
            """One try: None when armed in OFFBOARD, else why not (the vehicle's answer)."""
            snap = link.snapshot()
            try:
                if not snap.is_offboard:
                    await link.start_offboard()
                if not snap.armed:
                    await link.arm()
            except LinkError as exc:
                return str(exc)
            return None

        def confirmed(i: int) -> bool:
            snap = self.links[i].snapshot()
            return bool(snap.armed) and snap.is_offboard

        await stream(PRESTREAM_S)  # PX4 and MAVSDK want setpoints before OFFBOARD
        deadline = self.clock() + ARM_READY_TIMEOUT_S
        acked: dict[int, float] = {}   # vehicle -> when PX4 last accepted OFFBOARD and arm
        why: dict[int, str] = {}
        retries = 0
        while True:
            now = self.clock()
            # telemetry reports an accepted arm up to a heartbeat (1 s) later: wait for it,
            # and try again only if it has not come by then (or the vehicle disarmed since)
            todo = [i for i in range(len(self.links)) if not confirmed(i) and
                    (i not in acked or now - acked[i] > ARM_CONFIRM_S)]
            if not todo and all(confirmed(i) for i in range(len(self.links))):
                break
            if todo:
                got = await asyncio.gather(*(engage(self.links[i]) for i in todo))
                for i, w in zip(todo, got):
                    if w is None:
                        acked[i] = self.clock()
                        why.pop(i, None)
                    else:
                        acked.pop(i, None)
                        if not why and not retries:
                            self.event("arming", f"arming denied, retried until "
                                       f"{ARM_READY_TIMEOUT_S:g} s: {w}")
                        why[i] = w
                retries += bool(why)
            if self.clock() > deadline:
                raise RuntimeError(f"not armed in OFFBOARD within {ARM_READY_TIMEOUT_S:g} s: "
                                   + "; ".join(why.values() or ["not reported armed"]))
            await stream(ARM_RETRY_S if why else 0.1)
        self.event("armed", f"all vehicles armed in OFFBOARD ({retries} denied tr"
                   f"{'y' if retries == 1 else 'ies'} before)")

    async def _control_loop(self) -> int:
        self.t0 = self.clock()
        if self.flog is not None:
            self.flog.anchor(time.time())  # log times: the wall clock of mission time 0 + t
            # mission time 0 on CLOCK_MONOTONIC: the plant's truth log stamps its rows on it too
            self.flog.write("/clock", 0.0, {"t_s": 0.0, "mono_s": time.monotonic()})
        next_t = self.t0
        last_view = -1.0
        while True:
            next_t = self._align_to_mocap(next_t + self.period_s)
            delay = next_t - self.clock()
            if delay > 0:
                await asyncio.sleep(delay)
            now = self.clock()
            late = now - next_t
            if late > self.period_s:  # missed whole ticks: resynchronise, count it
                self.health.overruns += 1
                next_t = now
            self.health.add(max(late, 0.0))
            self.last_tick_mono = now
            t = now - self.t0
            if self._watchdog_fired.is_set():
                return 1
            if self._stall_s > 0:  # test hook: hang the loop as a bug would
                time.sleep(self._stall_s)
                self._stall_s = 0.0
            estimate = self._estimate(now)
            try:
                tick = self.runner.update(t, estimate)
            except Exception as exc:  # noqa: BLE001 - a bug in the core must not leave
                # the vehicles on MAVSDK's resent last setpoint: hand them to PX4's LAND
                log.exception("control step failed")
                self.failsafe = f"abort: control step failed: {exc}"
                self.event("failsafe", f"control step failed ({type(exc).__name__}: {exc}): "
                           f"PX4 LAND on every vehicle", action="abort")
                self._aborted = True
                return 1
            await self._send(tick)
            self._after_tick(t, tick, estimate)
            if self.supervisor.all_lost:  # nobody left to command: PX4 has them all
                return EXIT_LINK_LOST
            if tick.finished:  # stopped by a signal: landed, but not the mission (130)
                return 1 if self.failsafe else 130 if self._stop_requests else 0
            if now - last_view >= 0.25:
                last_view = now
                self.view.render(self._rows(estimate, tick), self._task_line(tick),
                                 self._mocap_line())
            if self._aborted:
                return 130

    def _align_to_mocap(self, next_t: float) -> float:
        """Steer the next deadline to MOCAP_LEAD_S after a mocap frame's arrival, so a frame
        waits about that long for the tick that uses it instead of up to a whole period (the
        stream and the loop run at the same rate, or the stream at a multiple of it, with an
        arbitrary phase). Small steps; nothing while the stream is silent."""
        a, p = self._last_frame_t, self._mocap_period_s
        if not self._mocap_lock or a is None or self.clock() - a > p:
            return next_t
        e = (next_t - a - MOCAP_LEAD_S + 0.5 * p) % p - 0.5 * p
        return next_t - max(-MOCAP_STEP_S, min(MOCAP_STEP_S, MOCAP_GAIN * e))

    def _to_px4(self, i: int, sp: AttitudeSetpoint) -> AttitudeSetpoint:
        """The setpoint with its thrust on vehicle i's PX4 thrust curve (THR_MDL_FAC read at
        the preflight; not read: sent as it is). See offboard.core.px4_thrust.

        A thrust at or below the mission's limits.thrust_min is idle (on the ground, landing's
        end), not a force asked for: sent as it is, since PX4's land detector reads the
        command (it sees a landing in OFFBOARD attitude only under MPC_MANTHR_MIN + 0.01, and
        the curve would lift 0.05 to 0.19 for a 0.75 hover: never disarmed, seen through
        PX4)."""
        f = self._thr_mdl_fac.get(i)
        if f is None or sp.thrust <= self.plan.vehicles[i].limits.thrust_min:
            return sp
        return dataclasses.replace(sp, thrust=px4_thrust_command(
            sp.thrust, self.plan.vehicles[i].hover_thrust, f))

    async def _send(self, tick) -> None:
        for i, (link, sp) in enumerate(zip(self.links, tick.setpoints)):
            if i in self._abandoned:
                continue
            try:
                await link.send_attitude(self._to_px4(i, sp))
            except ValueError as exc:  # nothing sent: MAVSDK resends the last one
                self.event("error", str(exc))

    def _after_tick(self, t: float, tick, estimate: SystemEstimate) -> None:
        if self.flog is not None and self.flog.stopped is not None and not self._log_stop_said:
            self._log_stop_said = True  # the flight goes on; the count comes at the end
            stop = self.flog.stopped
            self.event("log", f"log stopped at t={stop.t_s:.2f}s: {stop.reason}; the flight "
                       f"goes on")
        for ev in tick.events:
            if self.flog is not None:
                self.flog.write("/event", ev["t_s"], ev)
            if ev["kind"] in ("task", "swing_switch", "failsafe", "land", "mission", "mocap"):
                self.view.note(ev["text"])
        if self.flog is not None:
            payload = tick_payload(tick, estimate)
            payload["loop"] = {"late_ms": self.health.jitter_ms[-1] if self.health.jitter_ms
                               else 0.0, "overruns": self.health.overruns}
            now = self.clock()
            payload["mocap_age_s"] = [self.estimator.estimate(b, now).age_s for b in self.bodies]
            payload["load_mocap_age_s"] = self.estimator.estimate(self.load_body, now).age_s
            self.flog.write("/tick", t, payload)
            if self.live is not None:  # the scene waits a tick if this one ran long
                pin = self.pin  # whose mocap steers, for the live view's /health
                payload["mocap_sender"] = (f"{pin.pinned[0]}:{pin.pinned[1]}" if pin.pinned
                                           else pin.state)
                payload["mocap_dropped"] = pin.dropped
                self.live.on_tick(t, payload, skip_scene=now - self.last_tick_mono >
                                  LIVE_BUDGET * self.period_s)
        if self._abandoned and (tick.task_kind == "land" or tick.finished):
            self._land_abandoned(t)
        self.supervisor.check(t, tick)
        self._check_failsafes(t, tick, estimate)

    # ------------------------------------------------------------------ failsafes
    def _trigger(self, t: float, reason: str, action: str, escalate: bool = False) -> None:
        if self.failsafe is not None and action != "land":
            # a lost link cuts a long hold (load lost) short: the pair lands together
            if not (escalate and self.failsafe.startswith("hold:")):
                return
        if self.failsafe == f"{action}: {reason}":
            return
        self.failsafe = f"{action}: {reason}"
        self.event("failsafe", f"failsafe ({action}): {reason}", action=action)
        if action == "hold_then_land":
            self.runner.request_hold(t, reason, duration_s=VEHICLE_LOST_HOLD_S)
        elif action == "hold":
            self.runner.request_hold(t, reason, duration_s=LOAD_LOST_LAND_S)
        else:
            self.runner.request_land(t, reason)

    def lost_link_failsafe(self, t: float, reason: str) -> None:
        """A link lost in flight: the vehicles still commanded hold, then land together (a
        long hold for a lost load is cut short)."""
        self._trigger(t, reason, "hold_then_land", escalate=True)

    def _check_failsafes(self, t: float, tick, estimate: SystemEstimate) -> None:
        if tick.finished or tick.task_kind == "land":
            return
        now = self.clock()
        # load lost: the runner already dropped swing control; hold, then land
        if self._lost(self.load_body, estimate.load.stale) and not tick.load_on_floor:
            if self._load_lost_since is None:
                self._load_lost_since = now
                self._trigger(t, "load not seen by mocap", "hold")
        else:
            self._load_lost_since = None
        self._check_swing(t, tick, estimate)
        # a vehicle lost by mocap: all hold, then land together
        for i, body in enumerate(self.bodies):  # the tick's estimate says stale already
            if self._lost(body, estimate.vehicles[i].stale) and not self._vehicle_lost:
                self._vehicle_lost = True
                self._trigger(t, f"vehicle {self.names[i]} not seen by mocap", "hold_then_land")
        snaps = [link.snapshot() for link in self.links]  # one read per vehicle per tick
        # a vehicle out of OFFBOARD by itself
        for i, snap in enumerate(snaps):
            if i in self._abandoned:
                continue
            if snap.is_offboard:
                self._offboard_lost_since.pop(i, None)
                continue
            since = self._offboard_lost_since.setdefault(i, now)
            if now - since >= OFFBOARD_LOSS_S:
                self._abandoned.add(i)
                self._trigger(t, f"vehicle {self.names[i]} left OFFBOARD "
                              f"({snap.flight_mode})", "hold_then_land")
        # geofence and tilt
        fence = self.mission.control.geofence
        for i, v in enumerate(estimate.vehicles):
            p = v.position_m
            if any(not (fence.min_m[k] <= p[k] <= fence.max_m[k]) for k in range(3)):
                self._trigger(t, f"vehicle {self.names[i]} outside the geofence at "
                              f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m", "land")
            q = snaps[i].attitude_q_enu if snaps else None
            if q is not None:
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (q[1] ** 2 + q[2] ** 2)))))
                limit = self.mission.vehicles[i].limits.tilt_max_deg + TILT_MARGIN_DEG
                if tilt > limit:
                    self._trigger(t, f"vehicle {self.names[i]} tilted {tilt:.0f} deg "
                                  f"(limit {limit:.0f})", "land")

    def _check_swing(self, t: float, tick, estimate: SystemEstimate) -> None:
        """control.swing_limit_deg on the estimate, while the load hangs and every body is
        seen: a cable past it fails the mission (one failure per excursion) and switches
        swing control on if it is off (not under a failsafe), the damping being what brings
        the swing back; the mission goes on (a landing under a wide swing would put the load
        down swinging)."""
        over = self._swing_limit.on_tick(tick, estimate)
        if over is None:
            return
        swing, i = over
        # not under a failsafe's hold (a link lost: one vehicle is PX4's), whose own plan holds
        switch = not tick.swing_on and self.failsafe is None
        action = ("swing control on" if switch else "swing control was on" if tick.swing_on
                  else f"swing control left off ({self.failsafe})")
        text = (f"swing {swing:.1f} deg on {self.names[i]}'s cable, over the mission's limit "
                f"{self._swing_limit.limit_deg:g} deg (control.swing_limit_deg): {action}")
        self.failures.append(text)
        self.event("failure", text, cable=self.names[i], swing_deg=round(swing, 2))
        if switch:
            self.runner.set_swing_control(True, t, source="swing limit")

    def _land_abandoned(self, t: float) -> None:
        """The others land: a vehicle that left OFFBOARD into PX4's Hold would hover on, so
        PX4 is told to LAND it with them (one flown by a pilot, or already landing or
        returning under PX4, is left alone)."""
        for i in sorted(self._abandoned - self._abandoned_told_to_land):
            link = self.links[i]
            if link.snapshot().flight_mode != "HOLD":
                continue
            self._abandoned_told_to_land.add(i)
            link.land_now_threadsafe()
            self.event("failsafe", f"vehicle {link.name} holds in PX4's HOLD: PX4 LAND "
                       f"as the others land", action="land")

    def _lost(self, body: str, stale: bool) -> bool:
        """Stale on MOCAP_LOST_TICKS ticks in a row: after a late wake-up (the process not
        scheduled) the tick can run before the loop has read the frames that did arrive."""
        n = self._stale_ticks.get(body, 0) + 1 if stale else 0
        self._stale_ticks[body] = n
        return n >= MOCAP_LOST_TICKS

    def _watchdog(self) -> None:
        """Thread: if the loop stops ticking, LAND every vehicle from here (MAVSDK's own
        20 Hz resend would otherwise hide the hang from PX4)."""
        margin = self.mission.control.watchdog_margin_s
        while not self._stop_watchdog:
            time.sleep(0.01)
            last = self.last_tick_mono
            if last is None or self._loop_done:
                continue
            late = self.clock() - last
            if late > self.period_s + margin:
                self._watchdog_fired.set()
                for link in self.links:
                    link.land_now_threadsafe()
                log.error("watchdog: control loop %.0f ms late: LAND sent to every vehicle",
                          late * 1e3)
                return

    # ------------------------------------------------------------------ ending
    async def _finish(self) -> None:
        if self._watchdog_fired.is_set():
            self.event("failsafe", f"watchdog: control loop stalled (more than "
                       f"{self.mission.control.watchdog_margin_s * 1e3:.0f} ms late): "
                       f"every vehicle told to LAND", action="watchdog")
            await self._wait_landed_and_disarm(stream=False)
            return
        if self._aborted:
            await self._emergency_land()
            return
        await self._wait_landed_and_disarm(stream=True)

    async def _wait_landed_and_disarm(self, stream: bool) -> None:
        # landed: no thrust at all, not limits.thrust_min. PX4 sees a landing in OFFBOARD
        # attitude only while the command is under MPC_MANTHR_MIN + 0.01 (0.09) and refuses
        # to disarm before ("Disarming denied: not landed"): the default thrust_min 0.1 left
        # every PX4 vehicle armed on the floor
        idle = [AttitudeSetpoint(0.0, 0.0, v.yaw_rad, 0.0) for v in self.plan.vehicles]
        for i, link in enumerate(self.links):
            if i in self._abandoned or not stream:
                continue
            with contextlib.suppress(Exception):
                await link.send_attitude(self._to_px4(i, idle[i]))
        deadline = self.clock() + DISARM_TIMEOUT_S
        pending = set(range(len(self.links)))
        while pending and self.clock() < deadline:
            if any(ch.kind == "back" for ch in self.supervisor.check(self.mission_time())):
                deadline = self.clock() + DISARM_TIMEOUT_S  # a link back: time to see it land
            for i in list(pending):
                link = self.links[i]
                snap = link.snapshot()
                if snap.armed is False and not self.supervisor.is_lost(i):
                    pending.discard(i)
                    continue
                if stream and i not in self._abandoned:
                    try:
                        await link.disarm(timeout_s=2.0)
                    except Exception as exc:  # noqa: BLE001 - keep trying until the deadline
                        log.info("disarm %s: %s", link.name, exc)
            await asyncio.sleep(0.2)
        pending = self.supervisor.settle_disarm(pending)
        if pending:
            text = "not disarmed: " + ", ".join(self.links[i].name for i in sorted(pending))
            self.failures.append(text)
            self.event("failure", text)

    async def _emergency_land(self) -> None:
        """PX4's own LAND on every vehicle we were flying; then wait for disarm."""
        for i, link in enumerate(self.links):
            if self.supervisor.is_lost(i):
                continue
            with contextlib.suppress(Exception):
                await link.land(timeout_s=2.0)
        if any(link.snapshot().armed for link in self.links):
            await self._wait_landed_and_disarm(stream=False)

    def _final_code(self, code: int) -> int:
        """The exit code and the outcome line: a lost link says so whatever else happened."""
        lost = self.supervisor.outcome()
        if lost:
            self._outcome = lost
            return EXIT_LINK_LOST
        if code == 0 and not self.failures:
            self._outcome = "mission complete"
            return 0
        if code == 0:
            self._outcome = "failed: " + "; ".join(self.failures)
            return 1
        if code == 130:
            self._outcome = "stopped by the operator: " + (
                "aborted to PX4's LAND" if self._aborted else "landed")
        else:
            self._outcome = "aborted: " + (self.failsafe or "failure")
        return code

    def _write_report(self) -> None:
        if not (self.options.report_path and self.options.log_path):
            return
        import json

        from offboard.analysis.logread import NotAFlightLog
        from offboard.analysis.logtrace import load_log
        from offboard.analysis.report import report_of_log, summary_table

        try:
            contents = load_log(self.options.log_path, truth_path=self.options.truth_log_path)
        except NotAFlightLog as exc:  # its disk failed before the first record: no report
            print(f"offboard fly: no report: {exc}", file=sys.stderr, flush=True)
            return
        # flown in real time; a log stopped short: "complete": false, not ok
        rep = report_of_log(contents, self.mission.name, self.names, contents.t_end_s)
        with open(self.options.report_path, "w") as f:
            json.dump(rep, f, indent=2)
        if self.t0 is not None:  # a flight refused at set-up has said why in one line
            print(summary_table(rep), flush=True)

def run_fly(mission, mission_path: str, options: FlyOptions) -> int:
    app = FlightApp(mission, mission_path, options)
    # select() sleeps to the microsecond; epoll (asyncio's default) rounds every timeout up to
    # the next millisecond, so each tick would wake 0-1 ms late
    import selectors

    try:
        with asyncio.Runner(loop_factory=lambda: asyncio.SelectorEventLoop(
                selectors.SelectSelector())) as runner:
            return runner.run(app.run())
    except KeyboardInterrupt:
        return 130
