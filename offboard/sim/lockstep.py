"""In-process lockstep simulation: the plant model, simulated mocap, and the mission runner.

The same runner and controller as `offboard fly`, on the same paths the real system takes:
true poses -> Vicon UDP datagram bytes (encode/decode) with noise, latency and dropouts ->
`MocapEstimator` -> `MissionRunner` at the control rate -> MAVSDK's attitude form (NED/FRD
degrees, `frames.to_mavsdk_attitude`) -> the quaternion a PX4-like vehicle receives -> the
model's inner loop at 1 ms. Time is the model's; nothing here reads the wall clock except the
progress line and the real-time factor.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from mocap_input import natnet as nn
from mocap_input.estimator import MocapEstimator
from mocap_input.natnet_receiver import MocapFrame, MocapPose
from mocap_input.vicon import decode_frame, encode_frame, quat_wxyz_to_euler_xyz
from sitl_plant.model import AttitudeTarget, Plant, PlantParams

from offboard.core import frames
from offboard.analysis.flightlog import FlightLog
from offboard.analysis.metrics import TraceRecorder, Trace
from offboard.core.runner import (BodyEstimate, FlightPlan, MissionRunner, SystemEstimate, Tick,
                                  expected_duration_s, hangs_in_flight, tick_payload)
from offboard.core.swing_limit import largest_angle_deg
from offboard.mission.sim_setup import Disturbance, SimConfig  # noqa: F401  (re-exported)

# Two vehicles or more: a slack cable that starts within a pendulum period (2 pi sqrt(L / g),
# the mean cable; 1 s at least) after a poke is listed, not failed, until that window ends: a
# load on three or more taut cables has no free swing, nor has two's in the plane of their
# cables, and a poke bounces it on them whatever the gains. (One vehicle: a poke that
# slackens its cable threw the load, and fails.) Three vehicles, 15 deg pokes, 8 rigs (cables
# 0.7-2 m, loads 10-136 g) x 6 draws: the last slack ended 0.56-0.68 T_pend after the poke
# (1.1-1.7 s), and a window of 1 s failed 6 of the 48 flights (light loads bounce longest).
# Two vehicles poked 15 deg along their axis (0.6-1.5 m, 50-200 g): 8 of 12 flights failed
# without a window, slack for up to 0.64 s after the poke. Slack past the window counts from
# its end.
POKE_SLACK_GRACE_PERIODS = 1.0
POKE_SLACK_GRACE_MIN_S = 1.0


def poke_slack_grace_s(cable_lengths_m, gravity_m_s2: float = 9.81) -> float:
    """How long after a poke a slack cable is listed rather than failed (see above); 0 for
    one cable."""
    if len(cable_lengths_m) < 2:
        return 0.0
    mean = sum(cable_lengths_m) / len(cable_lengths_m)
    return max(POKE_SLACK_GRACE_MIN_S,
               POKE_SLACK_GRACE_PERIODS * 2.0 * math.pi * math.sqrt(mean / gravity_m_s2))


@dataclass
class SimResult:
    trace: Trace
    events: list[dict]
    failures: list[str]
    sim_time_s: float
    wall_time_s: float
    disturbances: tuple[Disturbance, ...]

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    @property
    def ok(self) -> bool:
        return not self.failures


class LockstepSim:
    """Run a FlightPlan against the model. `run()` returns a SimResult."""

    def __init__(self, plan: FlightPlan, plant_params: PlantParams, config: SimConfig,
                 log: Optional[FlightLog] = None,
                 progress: Optional[Callable[[float, str], None]] = None,
                 observer=None):
        """observer: an object with `on_tick(sim, t_s, tick_payload, truth_payload)`, called
        after every control tick (the live view: scene, operator commands, pacing); it may
        call `request_abort(text)` to end the run there."""
        self.plan = plan
        self.config = config
        self.log = log
        self.progress = progress
        self.observer = observer
        self.abort_reason: Optional[str] = None
        # end the run, as finished, when this task (an index into the mission's tasks) starts
        # and no poke is still to come: a tuner's flight skips the landing it does not score
        self.stop_at_task: Optional[int] = None
        n = len(plan.vehicles)
        if len(config.body_names) != n + 1:
            raise ValueError("body_names: one per vehicle, then the load")
        if config.start == "hovering":
            self.plant = Plant.hovering(plant_params, load_position_m=config.start_load_m,
                                        swing_deg=config.initial_swing_deg,
                                        half_angle_rad=config.half_angle_rad,
                                        axis_rad=config.axis_rad,
                                        yaw_rad=plan.vehicles[0].yaw_rad)
        else:
            self.plant = Plant.on_ground(plant_params, load_xy_m=config.start_load_m[:2],
                                         half_angle_rad=config.half_angle_rad,
                                         axis_rad=config.axis_rad,
                                         yaw_rad=plan.vehicles[0].yaw_rad)
        for d in config.disturbances:
            self.plant.schedule_impulse(d.t_s, d.body, d.impulse_n_s)
        self.runner = MissionRunner(plan)
        self.estimator = MocapEstimator(config.body_names, stale_after_s=config.stale_after_s)
        self._rng = np.random.default_rng(config.seed)
        self._pending: list[tuple[float, bytes]] = []  # (arrival time, datagram)
        self._frame_no = 0
        self.events: list[dict] = []
        self.failures: list[str] = []
        self._switches = sorted(config.operator_switches)
        self._slack_failed = [False] * n
        # per cable, where its current slack's time toward a failure counts from: its start,
        # or the end of the window of the poke it started after (poke_slack_grace_s)
        self._slack_counts_from: list[Optional[float]] = [None] * n
        self._poke_times: list[float] = []  # when each poke so far was applied
        self._poke_grace_s = poke_slack_grace_s(plant_params.cable_lengths_m,
                                                plant_params.gravity_m_s2)

    # ------------------------------------------------------------------ mocap
    def _sample_mocap(self, t_s: float) -> None:
        self._frame_no += 1
        if self.config.mocap_dropout > 0 and self._rng.random() < self.config.mocap_dropout:
            return
        vpos, vq, load_p, _, _, _ = self.plant.poses()
        n = len(vpos)
        noise = self._rng.normal(0.0, self.config.mocap_noise_m, (n + 1, 3)).tolist() \
            if self.config.mocap_noise_m > 0 else [[0.0, 0.0, 0.0]] * (n + 1)
        bodies = []
        names = self.config.body_names
        for i in range(n):
            p, e = vpos[i], noise[i]
            bodies.append((names[i], (p[0] + e[0], p[1] + e[1], p[2] + e[2]),
                           quat_wxyz_to_euler_xyz(vq[i])))
        e = noise[-1]
        bodies.append((names[-1], (load_p[0] + e[0], load_p[1] + e[1], load_p[2] + e[2]),
                       (0.0, 0.0, 0.0)))
        # Vicon sends an all-zero pose for "not seen": a true pose of exactly zero (a load at
        # the origin with noise off) is moved by 1 um so it is not taken for that
        bodies = [(name, p, e) if any(p) or any(e) else (name, (1e-6, 0.0, 0.0), e)
                  for name, p, e in bodies]
        if self.config.mocap_source == "natnet":
            data = self._natnet_frame(vq, bodies)
        else:
            data = encode_frame(self._frame_no, bodies)
        self._pending.append((t_s + self.config.mocap_latency_s, data))

    def _natnet_frame(self, vehicle_q, bodies) -> bytes:
        """The same poses as Motive would stream them: rigid body i + 1, its up axis."""
        qs = list(vehicle_q) + [(1.0, 0.0, 0.0, 0.0)]
        rbs = []
        for i, ((_, p, _), q) in enumerate(zip(bodies, qs)):
            ps, qq = nn.enu_to_stream(self.config.mocap_up_axis, p, q)
            rbs.append(nn.RigidBody(i + 1, ps, qq))
        return nn.encode_frame(nn.NatNetFrame(self._frame_no, tuple(rbs)))

    def _decode(self, data: bytes):
        """Decode a frame as the flight's receiver does (NatNet: ids -> names, into ENU)."""
        if self.config.mocap_source != "natnet":
            return decode_frame(data)
        f = nn.decode_packet(data)
        names = self.config.body_names
        out = {}
        for rb in f.rigid_bodies:
            p, q = nn.stream_to_enu(self.config.mocap_up_axis, rb.position_m, rb.q_wxyz)
            out[names[rb.id - 1]] = MocapPose(p, q, rb.tracking_valid)
        return MocapFrame(f.frame_number, out, f.timestamp_s)

    def _deliver_mocap(self, t_s: float) -> None:
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            t_arr, data = self._pending.pop(0)
            self.estimator.add_frame(t_arr, self._decode(data))

    def _estimate(self, t_s: float) -> SystemEstimate:
        names = self.config.body_names
        vs = []
        for name in names[:-1]:
            e = self.estimator.estimate(name, t_s)
            vs.append(BodyEstimate(e.position_m, e.velocity_m_s, e.stale, e.q_wxyz, e.age_s))
        e = self.estimator.estimate(names[-1], t_s)
        return SystemEstimate(tuple(vs), BodyEstimate(e.position_m, e.velocity_m_s, e.stale))

    # ------------------------------------------------------------------ main loop
    def run(self) -> SimResult:
        cfg = self.config
        plant = self.plant
        dt = plant.params.dt_s
        steps_per_tick = max(1, int(round(1.0 / (cfg.control_rate_hz * dt))))
        steps_per_mocap = max(1, int(round(1.0 / (cfg.mocap_rate_hz * dt))))
        n = plant.n_vehicles
        rec = TraceRecorder(n)
        # the first estimate needs mocap: the mission starts with the first frame that comes
        # through (as `offboard fly` waits for every body before it arms); a dropout may lose
        # some, the plant stands still meanwhile
        self._sample_mocap(0.0)
        for _ in range(1000):
            if self._pending:
                break
            self._sample_mocap(0.0)
        self._deliver_mocap(cfg.mocap_latency_s)
        tick: Optional[Tick] = None
        wall0 = time.perf_counter()
        step = 0
        total_steps = int(cfg.max_duration_s / dt)
        last_progress = -1.0
        slack_since: list[Optional[float]] = [None] * n
        grounded_since: list[Optional[float]] = [None] * n
        failed = set()
        pokes = sorted(cfg.disturbances, key=lambda d: d.t_s)
        pending = self._pending
        stopped = False
        while step < total_steps:
            t = step * dt
            while pokes and pokes[0].t_s <= t + 0.5 * dt:
                d = pokes.pop(0)
                self._poke_times.append(t)
                self._note({"t_s": t, "kind": "disturbance", "text": f"poke {d.body}",
                            "body": d.body, "impulse_n_s": list(d.impulse_n_s)})
            if step % steps_per_mocap == 0 and step > 0:
                self._sample_mocap(t)
            self._deliver_mocap(t)
            if step % steps_per_tick == 0:
                while self._switches and self._switches[0][0] <= t + 1e-9:
                    _, on = self._switches.pop(0)
                    self.runner.set_swing_control(on, t, source="operator")
                estimate = self._estimate(t)
                tick = self.runner.update(t, estimate)
                if self.stop_at_task is not None and tick.task_index >= self.stop_at_task:
                    if not pokes:
                        stopped = True
                        break
                    self.stop_at_task = None  # a poke there: fly the task in full
                self._apply(tick)
                self._log_tick(tick, estimate)
                if tick.finished:
                    break
                if self.abort_reason is not None:
                    self.failures.append(f"t={t:.2f}s: {self.abort_reason}")
                    break
                # the true state and the reference of the same instant (the trace runs at the
                # control rate: a reference 10-20 ms old would bias the tracking error)
                self._record(rec, tick, slack_since, grounded_since, failed)
                if self.progress is not None:
                    frac = self._progress_fraction(t)
                    if frac - last_progress >= 0.02:
                        last_progress = frac
                        self.progress(frac, f"{tick.task_name} t={t:5.1f}s")
            # nothing but the model happens until the next tick, mocap sample, datagram
            # arrival or poke: step the model there in one go (the same steps, fewer calls)
            nxt = min((step // steps_per_tick + 1) * steps_per_tick,
                      (step // steps_per_mocap + 1) * steps_per_mocap, total_steps)
            if pending:
                nxt = min(nxt, _first_step(step + 1, nxt, dt,
                                           lambda tt: pending[0][0] <= tt + 1e-9))
            if pokes:
                nxt = min(nxt, _first_step(step + 1, nxt, dt,
                                           lambda tt: pokes[0].t_s <= tt + 0.5 * dt))
            plant.step_n(nxt - step)
            step = nxt
        for i, since in enumerate(slack_since):
            if since is not None:
                self._end_slack(i, since, plant.t_s)
        if self.progress is not None:
            self.progress(1.0, "done")
        wall = time.perf_counter() - wall0
        if not stopped and (tick is None or not tick.finished):
            self.failures.append(f"mission did not finish within {cfg.max_duration_s:.0f} s")
        return SimResult(rec.trace(), self.events, self.failures, plant.t_s, wall,
                         cfg.disturbances)

    def _progress_fraction(self, t_s: float) -> float:
        total = getattr(self, "_expected_duration_s", None)
        if total is None:
            total = self._expected_duration_s = max(expected_duration_s(self.plan), 1.0)
        return min(t_s / total, 0.999)

    def _apply(self, tick: Tick) -> None:
        for ev in tick.events:
            self.events.append(ev)
        for i, sp in enumerate(tick.setpoints):
            if tick.finished:
                # mission over: the vehicles are on the floor, motors off (disarm)
                self.plant.set_target(i, AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.0))
                continue
            try:
                roll_deg, pitch_deg, yaw_deg, thrust = frames.to_mavsdk_attitude(sp)
            except ValueError as exc:  # nothing goes out: the vehicle keeps the last target
                self.events.append({"t_s": tick.t_s, "kind": "error", "text": str(exc)})
                continue
            q = frames.mavsdk_attitude_to_quat_enu_flu(roll_deg, pitch_deg, yaw_deg)
            self.plant.set_target(i, AttitudeTarget(q, thrust))

    def _log_tick(self, tick: Tick, estimate: SystemEstimate) -> None:
        if self.log is None and self.observer is None:
            return
        for ev in tick.events:
            if self.log is not None:
                self.log.write("/event", ev["t_s"], ev)
        if tick.finished:
            return
        s = self.plant.state()
        payload = tick_payload(tick, estimate)
        names = self.config.body_names
        payload["mocap_age_s"] = [self.estimator.estimate(b, tick.t_s).age_s
                                  for b in names[:-1]]
        payload["load_mocap_age_s"] = self.estimator.estimate(names[-1], tick.t_s).age_s
        truth = {
            "load_m": s.load_position_m, "load_v_m_s": s.load_velocity_m_s,
            "load_on_ground": s.load_on_ground, "tension_n": s.cable_tension_n,
            "vehicles": [{"p_m": v.position_m, "v_m_s": v.velocity_m_s, "q": v.q_wxyz}
                         for v in s.vehicles]}
        if self.log is not None:
            self.log.write("/tick", tick.t_s, payload)
            self.log.write("/truth", tick.t_s, truth)
        if self.observer is not None:
            self.observer.on_tick(self, tick.t_s, payload, truth)

    def request_abort(self, text: str) -> None:
        """End the run after this tick (the operator's abort in the live view)."""
        self.abort_reason = text
        self._note({"t_s": self.runner_time_s(), "kind": "operator", "text": text})

    def runner_time_s(self) -> float:
        return self.plant.t_s

    def _record(self, rec: TraceRecorder, tick: Tick, slack_since, grounded_since,
                failed: set) -> None:
        if not tick.vehicle_refs:
            return
        vpos, vq, load, load_on_ground, tension, grounded = self.plant.poses()
        cfg = self.config
        t = self.plant.t_s
        lx, ly, lz = load
        rho = [(lx - p[0], ly - p[1], lz - p[2]) for p in vpos]
        refs = tick.vehicle_refs
        rho_ref = [r.rho_m for r in refs]
        vref = [r.position_m for r in refs]
        airborne = (not load_on_ground) and not tick.load_on_floor
        rec.add(t, load, tick.load_ref_m, rho, rho_ref, tension, vpos, vref,
                tick.segment, tick.swing_on, not airborne)
        # ---- failure checks on the true state
        # the load on the floor while its reference hangs well above it, outside take-off and
        # landing: the vehicles sagged (weak z, a load heavier than declared) until it touched
        # down, and the slack and swing checks below no longer look
        if load_on_ground and hangs_in_flight(tick.task_kind, tick.load_on_floor,
                                              tick.load_ref_m[2]):
            self._fail(failed, "load_down", t, f"the load touched the floor in flight "
                       f"(its reference {tick.load_ref_m[2]:.2f} m up)")
        if airborne:
            swing, _cable = largest_angle_deg(rho, rho_ref)
            if swing > cfg.swing_limit_deg:
                self._fail(failed, "swing", t, f"swing {swing:.1f} deg over the mission's "
                           f"limit {cfg.swing_limit_deg:.1f} deg")
        for i in range(len(vpos)):
            slack = airborne and tension[i] <= 0.0
            if slack:
                if slack_since[i] is None:
                    slack_since[i] = t
                    self._slack_failed[i] = False
                    after = self._after_poke(t)
                    self._slack_counts_from[i] = t if after is None else \
                        after + self._poke_grace_s
                # not in the take-off: as the load is picked up its cables come taut one by
                # one (three vehicles on cables 5 % off their declared lengths: slack up to
                # 0.7 s at lift-off on half the tuner's draws, with any gains; swing control
                # is off there); reported as slack events all the same
                # nor while a poke bounces the load on its cables (poke_slack_grace_s)
                if (not cfg.allow_slack_in_flight and not self._slack_failed[i]
                        and tick.task_kind != "takeoff"
                        and t - self._slack_counts_from[i] >= cfg.slack_fail_after_s - 1e-9):
                    self._slack_failed[i] = True
                    self._fail(failed, f"slack{i}", t, f"cable {i} slack in flight for "
                               f"{t - slack_since[i]:.2f} s (control.slack_fail_after_s "
                               f"{cfg.slack_fail_after_s:g} s)")
            elif slack_since[i] is not None:
                self._end_slack(i, slack_since[i], t)
                slack_since[i] = None
            # on the floor while its reference is well above it: a crash
            if grounded[i] and vref[i][2] > 0.3:
                grounded_since[i] = t if grounded_since[i] is None else grounded_since[i]
                if t - grounded_since[i] > 0.3:
                    self._fail(failed, f"crash{i}", t, f"vehicle {i} hit the floor")
            else:
                grounded_since[i] = None
            w, x, y, _z = vq[i]
            up = 1.0 - 2.0 * (x * x + y * y)  # body z . world z
            if up < 0.0:
                self._fail(failed, f"flip{i}", t, f"vehicle {i} turned over")
            p = vpos[i]
            if any(p[k] < cfg.geofence_min_m[k] or p[k] > cfg.geofence_max_m[k]
                   for k in range(3)):
                self._fail(failed, f"fence{i}", t, f"vehicle {i} left the geofence at "
                           f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m")

    def _after_poke(self, t_s: float) -> Optional[float]:
        """The time of the poke that `t_s` is within `poke_slack_grace_s` of, or None."""
        return next((p for p in reversed(self._poke_times)
                     if p - 1e-9 <= t_s < p + self._poke_grace_s), None)

    def _end_slack(self, i: int, since_s: float, t_s: float) -> None:
        """A slack interval of cable i is over (taut again, landed or the flight ended)."""
        d = t_s - since_s
        self._note({"t_s": since_s, "kind": "slack", "vehicle": i, "duration_s": d,
                    "failed": bool(self._slack_failed[i]),
                    "after_poke": self._slack_counts_from[i] != since_s,
                    "text": f"cable {i} slack for {d:.2f} s"})

    def _fail(self, failed: set, key: str, t_s: float, text: str) -> None:
        if key in failed:
            return
        failed.add(key)
        self.failures.append(f"t={t_s:.2f}s: {text}")
        self._note({"t_s": t_s, "kind": "failure", "text": text})

    def _note(self, event: dict) -> None:
        self.events.append(event)
        if self.log is not None:
            self.log.write("/event", event["t_s"], event)


def _first_step(lo: int, hi: int, dt: float, due: Callable[[float], bool]) -> int:
    """The first step k in [lo, hi) whose time k * dt makes `due` true (monotone), else hi."""
    if lo >= hi or not due((hi - 1) * dt):
        return hi
    while lo < hi:  # bisection on the same float test the loop makes at each step
        mid = (lo + hi) // 2
        if due(mid * dt):
            hi = mid
        else:
            lo = mid + 1
    return lo


def print_progress(stream=sys.stderr) -> Callable[[float, str], None]:
    """A progress callback: a bar on a terminal, a line every 10 % otherwise."""
    tty = stream.isatty()
    state = {"last": -1}

    def show(frac: float, text: str) -> None:
        pct = int(frac * 100)
        if tty:
            bar = "#" * (pct // 4)
            stream.write(f"\r[{bar:<25}] {pct:3d}% {text:<40}")
            if frac >= 1.0:
                stream.write("\n")
            stream.flush()
        elif pct // 10 != state["last"]:
            state["last"] = pct // 10
            stream.write(f"{pct:3d}% {text}\n")
            stream.flush()

    return show
