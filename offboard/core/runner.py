"""Mission runner (pure): tasks, swing-control switches and failsafe requests -> setpoints.

One `update(t_s, estimate)` per control tick for all vehicles. The same runner flies the
lockstep simulation, the MAVLink plant and real vehicles: it never reads a clock or a socket.

Each task's load trajectory starts where the previous task's reference ended, so the reference
is continuous across tasks. A circle whose start is not where the load is gets an automatic
entry waypoint. Vehicle references come from the load reference and the cable geometry
(`formation.vehicle_references`); each vehicle's `LoadController` turns them into an attitude
setpoint.

Swing control actually applied = the task's setting (its timed switches, then any operator switch,
which lasts until the next task or timed switch) AND the load is off the floor AND the load is
seen by mocap. Every change is reported as an event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Sequence

import numpy as np

from offboard.core.control import (AttitudeSetpoint, LoadController, PositionPidGains, SwingPdGains,
                      ThrustModel, VehicleEstimate, VehicleLimits, VehicleReference)
from offboard.core.excitation import doublet_offsets_rad
from offboard.core.formation import (Formation, VehicleRef, rho_refs_as_hung, vehicle_accelerations,
                                     vehicle_references)
from offboard.core.trajectories import Circle, Hold, Land, TakeOff, Trajectory, Waypoint

ENTRY_SPEED_M_S = 0.4  # peak speed of automatic entry moves (to a circle's start), m/s
ENTRY_MIN_S = 2.0  # shortest automatic move, s
# the load measured this low (m) while its reference hangs LOAD_DOWN_REF_M or more above the
# floor, outside take-off and landing: it touched down in flight (the vehicles sagged, a load
# heavier than declared). Its cable is no pendulum then, so eq. 16 is switched off until it
# is in the air again; the lockstep sim fails such a flight (offboard.sim.lockstep).
LOAD_DOWN_Z_M = 0.05
LOAD_DOWN_REF_M = 0.15


def hangs_in_flight(task_kind: str, planned_on_floor: bool, load_ref_z_m: float) -> bool:
    """The load is meant to hang in the air: outside take-off and landing, its reference off
    the floor and at least LOAD_DOWN_REF_M up (a brush of the floor on the way down to a
    ground waypoint is not a touch-down)."""
    return (task_kind not in ("takeoff", "land") and not planned_on_floor
            and load_ref_z_m >= LOAD_DOWN_REF_M)


@dataclass(frozen=True)
class VehicleSpec:
    """What the runner needs of one vehicle. yaw_rad: ENU heading held throughout, rad."""

    name: str
    mass_kg: float
    hover_thrust: float
    limits: VehicleLimits = VehicleLimits()
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class TaskSpec:
    """One mission task. `params` holds the kind's fields (see offboard.mission.loader)."""

    kind: str  # takeoff | hold | waypoint | circle | land
    name: str
    swing_control: bool
    switches: tuple[tuple[float, bool], ...] = ()  # (task time s, on)
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FlightPlan:
    vehicles: tuple[VehicleSpec, ...]
    load_mass_kg: float
    formation: Formation
    position_gains: PositionPidGains
    swing_gains: SwingPdGains
    tasks: tuple[TaskSpec, ...]
    rate_hz: float = 50.0
    # s, 0..0.3: how far ahead the acceleration feed-forward is taken, to make up for the
    # delay between asking an acceleration and the vehicle producing it
    feedforward_lead_s: float = 0.0
    # optional (task spec, trajectory, start (3,) m) -> trajectory, applied to each task's load
    # trajectory as it begins (not to automatic entries); e.g. offboard.core.shaper.ZVFilter
    trajectory_filter: Optional[Callable] = None


@dataclass(frozen=True)
class BodyEstimate:
    """Neutral estimate of one body: world ENU position/velocity; stale = not seen lately;
    q_wxyz: the last measured body-to-world attitude (FLU -> ENU), None if the source has none.
    The controller does not use the attitude; the flight log keeps it (`offboard identify`
    fits the inner loop's response to it)."""

    position_m: Sequence[float]
    velocity_m_s: Sequence[float]
    stale: bool = False
    q_wxyz: Optional[Sequence[float]] = None
    age_s: float = 0.0  # since the measurement's stamp (mocap sample age), s


@dataclass(frozen=True)
class SystemEstimate:
    vehicles: tuple[BodyEstimate, ...]
    load: BodyEstimate


@dataclass(frozen=True)
class Tick:
    """What one control step produced."""

    t_s: float
    setpoints: tuple[AttitudeSetpoint, ...]
    vehicle_refs: tuple[VehicleRef, ...]
    load_ref_m: np.ndarray
    task_index: int  # index in the mission's task list (-1: failsafe task, or done)
    segment: int  # every task started counts, automatic entries and failsafe tasks included
    task_name: str
    task_kind: str
    task_progress: float  # 0..1
    swing_on: bool  # applied this tick
    swing_requested: bool  # the task/operator setting before floor/mocap gating
    load_on_floor: bool
    finished: bool
    events: tuple[dict, ...]


@dataclass
class _ActiveTask:
    spec: TaskSpec
    index: int
    trajectory: Trajectory
    t_start_s: float
    axis_mode: str = "fixed"
    arrival_s: float = 0.0  # task time the reference reaches its goal (waypoint), else 0

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


class MissionRunner:
    """Sequences the plan's tasks and runs one `LoadController` per vehicle."""

    def __init__(self, plan: FlightPlan):
        self.plan = plan
        n = len(plan.vehicles)
        if plan.formation.n_vehicles != n:
            raise ValueError("formation and vehicles disagree on the number of vehicles")
        share = plan.load_mass_kg / n
        self.controllers = [
            LoadController(plan.position_gains, plan.swing_gains, v.limits,
                           ThrustModel(v.mass_kg, share, v.hover_thrust))
            for v in plan.vehicles]
        self._queue: list[tuple[TaskSpec, int]] = [(t, i) for i, t in enumerate(plan.tasks)]
        self.segment = -1  # counts every task started, entries and failsafe tasks included
        self._task: Optional[_ActiveTask] = None
        self._ref_end_m: Optional[np.ndarray] = None
        self._operator_swing: Optional[bool] = None
        self._last_switch_idx = -1
        self._last_t: Optional[float] = None
        self._events: list[dict] = []
        self._swing_applied: Optional[bool] = None
        self._load_was_stale = False
        self._load_was_down = False
        self.finished = False
        self._cut_short: Optional[str] = None  # why a failsafe or the operator ended it early
        self._yaw = plan.vehicles[0].yaw_rad

    # ------------------------------------------------------------------ operator / failsafe
    def set_swing_control(self, on: bool, t_s: float, source: str = "operator") -> None:
        """Operator switch: takes effect on the next tick, until the next task or timed switch."""
        self._operator_swing = bool(on)
        self._event(t_s, "swing_switch", f"swing control {'on' if on else 'off'} ({source})",
                    on=bool(on), source=source)

    def request_hold(self, t_s: float, reason: str, duration_s: float = math.inf) -> None:
        """Failsafe: hold the load reference where it is now, swing control off, for
        `duration_s`, then land (the load set down first)."""
        here = self._current_ref_position(t_s)
        self._cut_short = reason
        spec = TaskSpec("hold", "failsafe hold", False, (), {"duration_s": duration_s})
        self._queue = [(TaskSpec("land", "failsafe land", False, (), {"duration_s": 6.0}), -1)]
        self._begin(spec, t_s, here, index=-1)
        self._event(t_s, "failsafe", f"hold: {reason}", action="hold")

    def request_land(self, t_s: float, reason: str, duration_s: float = 6.0) -> None:
        """Land now from the current reference (the load is set down first), then finish."""
        here = self._current_ref_position(t_s)
        self._cut_short = reason
        self._queue = []
        spec = TaskSpec("land", "land", False, (), {"duration_s": duration_s})
        self._begin(spec, t_s, here, index=-1)
        self._event(t_s, "land", f"land: {reason}", action="land")

    # ------------------------------------------------------------------ main step
    def update(self, t_s: float, estimate: SystemEstimate) -> Tick:
        dt = 1.0 / self.plan.rate_hz if self._last_t is None else max(t_s - self._last_t, 1e-4)
        self._last_t = t_s
        if self._task is None and not self.finished:
            self._ref_end_m = np.asarray(estimate.load.position_m, float).copy()
            self._advance(t_s)
        # move to the next task when this one is over
        while self._task is not None and t_s - self._task.t_start_s >= self._task.duration_s:
            self._ref_end_m = self._task.trajectory.update(self._task.trajectory.duration_s
                                                           ).position_m.copy()
            self._advance(self._task.t_start_s + self._task.duration_s)
        task = self._task
        if task is None:
            return self._finished_tick(t_s, estimate)
        local = t_s - task.t_start_s
        traj_t = min(local, task.trajectory.duration_s)
        now = task.trajectory.update(traj_t)
        refs = vehicle_references(self.plan.formation, task.trajectory, traj_t, task.axis_mode,
                                  load_ref=now)
        lead = self.plan.feedforward_lead_s
        if lead > 0.0:
            # the acceleration asked now is produced about `lead` later (attitude loop, motor
            # lag, mocap and the control period): feed forward the acceleration of then
            ahead = vehicle_accelerations(self.plan.formation, task.trajectory,
                                          min(traj_t + lead, task.trajectory.duration_s),
                                          task.axis_mode)
            refs = [VehicleRef(r.position_m, r.velocity_m_s, a, r.yaw_rad, r.rho_m,
                               r.rho_rate_m_s, r.axis_rad) for r, a in zip(refs, ahead)]
        load_ref = now.position_m
        on_floor = bool(task.trajectory.load_on_floor(traj_t))
        requested = self._requested_swing(task, local, t_s)
        load_stale = bool(estimate.load.stale)
        if load_stale != self._load_was_stale:
            self._load_was_stale = load_stale
            self._event(t_s, "mocap", "load not seen: swing control off" if load_stale
                        else "load seen again", load_stale=load_stale)
        lp = _floats3(estimate.load.position_m)
        lv = _floats3(estimate.load.velocity_m_s)
        down = (not load_stale and lp[2] < LOAD_DOWN_Z_M
                and hangs_in_flight(task.spec.kind, on_floor, load_ref[2]))
        if down != self._load_was_down:
            self._load_was_down = down
            self._event(t_s, "load_down", "the load is on the floor in flight: swing control "
                        "off" if down else "the load is in the air again", down=down)
        applied = requested and not on_floor and not load_stale and not down
        if applied != self._swing_applied:
            self._swing_applied = applied
            self._event(t_s, "swing_applied", f"swing control applied: {'on' if applied else 'off'}",
                        on=applied)
        # two vehicles: where the load hangs under the pair at its heights, for eq. 16's P
        # (formation.rho_refs_as_hung, VehicleReference.rho_hang_m); the tick keeps eq. 23's
        hung = None
        if not load_stale and not any(v.stale for v in estimate.vehicles):
            hung = rho_refs_as_hung(self.plan.formation, refs,
                                    [v.position_m for v in estimate.vehicles])
        setpoints = []
        for i, (ctrl, vest, ref) in enumerate(zip(self.controllers, estimate.vehicles, refs)):
            vp = _floats3(vest.position_m)
            vv = _floats3(vest.velocity_m_s)
            rho = None if load_stale else (lp[0] - vp[0], lp[1] - vp[1], lp[2] - vp[2])
            rho_rate = None if load_stale else (lv[0] - vv[0], lv[1] - vv[1], lv[2] - vv[2])
            est = VehicleEstimate(vp, vv, rho, rho_rate)
            vref = VehicleReference(ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2,
                                    ref.yaw_rad, ref.rho_m, ref.rho_rate_m_s, ref.axis_rad,
                                    None if hung is None else hung[i])
            setpoints.append(ctrl.update(dt, est, vref, applied))
        if task.spec.kind == "hold" and task.spec.params.get("doublet_deg"):
            setpoints = self._with_doublets(setpoints, task, local)
        duration = task.duration_s
        progress = 1.0 if not math.isfinite(duration) or duration <= 0 else min(local / duration, 1.0)
        return Tick(t_s, tuple(setpoints), tuple(refs), load_ref, task.index, self.segment,
                    task.spec.name,
                    task.spec.kind, progress, applied, requested, on_floor, False,
                    self._drain())

    # ------------------------------------------------------------------ internals
    def _with_doublets(self, setpoints: list, task: "_ActiveTask", local_s: float) -> list:
        p = task.spec.params
        # the doublets start once the move into the hold (if any) has arrived
        droll, dpitch = doublet_offsets_rad(local_s - task.arrival_s,
                                            task.duration_s - task.arrival_s,
                                            math.radians(p["doublet_deg"]),
                                            float(p.get("doublet_s") or 0.3))
        if droll == 0.0 and dpitch == 0.0:
            return setpoints
        out = []
        for sp, spec in zip(setpoints, self.plan.vehicles):
            tilt = math.radians(spec.limits.tilt_max_deg)
            out.append(replace(sp, roll_rad=max(-tilt, min(tilt, sp.roll_rad + droll)),
                               pitch_rad=max(-tilt, min(tilt, sp.pitch_rad + dpitch))))
        return out

    def _requested_swing(self, task: _ActiveTask, local_s: float, t_s: float) -> bool:
        on = task.spec.swing_control
        idx = -1
        for k, (at_s, state) in enumerate(task.spec.switches):
            if local_s >= at_s:
                on, idx = state, k
        if idx != self._last_switch_idx:
            self._last_switch_idx = idx
            self._operator_swing = None  # a timed switch supersedes an operator switch
            self._event(t_s, "swing_switch", f"swing control {'on' if on else 'off'} (scheduled)",
                        on=on, source="mission")
        if self._operator_swing is not None:
            return self._operator_swing
        return on

    def _advance(self, t_s: float) -> None:
        if not self._queue:
            if self._task is not None:
                self._event(t_s, "mission", "mission complete" if self._cut_short is None
                            else f"mission cut short ({self._cut_short}): landed")
            self._task = None
            self.finished = True
            return
        spec, index = self._queue.pop(0)
        self._begin(spec, t_s, self._ref_end_m, index)

    def _begin(self, spec: TaskSpec, t_s: float, start_m: np.ndarray, index: int) -> None:
        traj, axis_mode, entry = self._materialise(spec, np.asarray(start_m, float))
        if entry is not None:
            # run the entry first, then this task again from the circle's start
            self._queue.insert(0, (spec, index))
            spec = TaskSpec("waypoint", f"{spec.name} (entry)", spec.swing_control, (), {})
            traj, axis_mode = entry, "fixed"
        elif self.plan.trajectory_filter is not None:
            traj = self.plan.trajectory_filter(spec, traj, np.asarray(start_m, float))
        self.segment += 1
        self._task = _ActiveTask(spec, index, traj, t_s, axis_mode,
                                 getattr(traj, "arrival_t_s", 0.0))
        self._operator_swing = None
        self._last_switch_idx = -1
        self._event(t_s, "task", f"task {index}: {spec.kind} '{spec.name}'", index=index,
                    segment=self.segment, task_kind=spec.kind, name=spec.name,
                    swing_control=spec.swing_control, arrival_s=self._task.arrival_s,
                    duration_s=traj.duration_s, steady_from_s=_first_revolution_s(traj))

    def _materialise(self, spec: TaskSpec, start: np.ndarray):
        p = spec.params
        f = self.plan.formation
        yaw = self._yaw
        if spec.kind == "takeoff":
            return TakeOff(start[:2], p["height_m"], p["duration_s"], f.suspension_height_m,
                           yaw_rad=yaw), "fixed", None
        if spec.kind == "hold":
            pos = start if p.get("position_m") is None else np.asarray(p["position_m"], float)
            if np.linalg.norm(pos - start) > 1e-6:  # move there first, then hold
                move = _entry_move(start, pos, yaw)
                return _Timed(move, move.duration_s + p["duration_s"], move.arrival_t_s), \
                    "fixed", None
            return _Timed(Hold(pos, yaw), p["duration_s"]), "fixed", None
        if spec.kind == "waypoint":
            move = Waypoint(start, p["to_m"], duration_s=p.get("duration_s"),
                            speed_m_s=p.get("speed_m_s"), profile=p.get("profile", "smooth"),
                            yaw_rad=yaw)
            return _Timed(move, move.duration_s + float(p.get("hold_s") or 0.0),
                          move.arrival_t_s), "fixed", None
        if spec.kind == "circle":
            centre = np.asarray(p["centre_m"], float)
            phase0 = self._circle_start_phase(start, centre)
            circle = Circle(centre, p["radius_m"], p["omega_rad_s"], p["height_m"],
                            p.get("revolutions", 1.0), start_phase_rad=phase0,
                            spin_up_s=p.get("spin_up_s", 3.0), yaw_rad=yaw)
            begin = circle.start_position_m
            if np.linalg.norm(begin - start) > 0.02:
                entry = _entry_move(start, begin, yaw)
                return None, None, _Timed(entry, entry.duration_s + 1.0, entry.arrival_t_s)
            return circle, ("radial" if f.n_vehicles > 1 else "fixed"), None
        if spec.kind == "land":
            return Land(start[:2], max(start[2], 0.0), p["duration_s"], f.suspension_height_m,
                        yaw_rad=yaw), "fixed", None
        raise ValueError(f"unknown task kind {spec.kind!r}")

    def _circle_start_phase(self, start: np.ndarray, centre: np.ndarray) -> float:
        """Phase where the circle begins: with one vehicle the nearest point of the circle; with
        a formation the radial direction that matches its axis (so the pair need not rotate)."""
        f = self.plan.formation
        if f.n_vehicles == 1:
            d = start[:2] - centre
            return math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else 0.0
        sym = math.pi if f.n_vehicles == 2 else 2.0 * math.pi / f.n_vehicles
        d = start[:2] - centre
        here = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else f.axis_rad
        k = round((here - f.axis_rad) / sym)
        return f.axis_rad + k * sym

    def _current_ref_position(self, t_s: float) -> np.ndarray:
        if self._task is None:
            return self._ref_end_m.copy() if self._ref_end_m is not None else np.zeros(3)
        local = min(t_s - self._task.t_start_s, self._task.trajectory.duration_s)
        return self._task.trajectory.update(max(local, 0.0)).position_m.copy()

    def _finished_tick(self, t_s: float, estimate: SystemEstimate) -> Tick:
        sps = tuple(AttitudeSetpoint(0.0, 0.0, v.yaw_rad, v.limits.thrust_min)
                    for v in self.plan.vehicles)
        ref_end = self._ref_end_m if self._ref_end_m is not None else np.zeros(3)
        return Tick(t_s, sps, (), ref_end, -1, self.segment, "done", "done", 1.0, False, False,
                    True, True,
                    self._drain())

    def _event(self, t_s: float, kind: str, text: str, **data) -> None:
        self._events.append({"t_s": t_s, "kind": kind, "text": text, **data})

    def _drain(self) -> tuple[dict, ...]:
        out, self._events = tuple(self._events), []
        return out


def _entry_move(start: np.ndarray, goal: np.ndarray, yaw_rad: float) -> Waypoint:
    """An automatic move at ENTRY_SPEED_M_S peak, never shorter than ENTRY_MIN_S: a move of a
    few millimetres (mocap noise at the start) must not become a violent 30 ms jerk."""
    probe = Waypoint(start, goal, speed_m_s=ENTRY_SPEED_M_S, profile="smooth", yaw_rad=yaw_rad)
    return Waypoint(start, goal, duration_s=max(probe.duration_s, ENTRY_MIN_S), profile="smooth",
                    yaw_rad=yaw_rad)


class _Timed:
    """A trajectory (e.g. Hold, infinite) cut to a finite duration."""

    def __init__(self, inner, duration_s: float, arrival_t_s: float = 0.0):
        self._inner = inner
        self.duration_s = float(duration_s)
        self.arrival_t_s = float(arrival_t_s)

    def update(self, t_s: float):
        return self._inner.update(t_s)

    def load_on_floor(self, t_s: float) -> bool:
        return self._inner.load_on_floor(t_s)


def _first_revolution_s(trajectory) -> float:
    """Task time at which a circle has turned once (spin-up included), where its errors are
    measured from; a circle of one turn or less: from the end of its spin-up (from its end it
    had no error window, reported as 0 m, which the tuner scored as perfect tracking). 0 for
    other tasks."""
    phase = getattr(trajectory, "phase_rad", None)
    if phase is None:
        return 0.0
    p0 = phase(0.0)[0]
    lo, hi = 0.0, trajectory.duration_s
    if abs(phase(hi)[0] - p0) <= 2.0 * math.pi + 1e-6:
        return min(float(trajectory.spin_up_s), 0.5 * hi)
    for _ in range(40):  # bisection: the phase is monotonic
        mid = 0.5 * (lo + hi)
        if abs(phase(mid)[0] - p0) < 2.0 * math.pi:
            lo = mid
        else:
            hi = mid
    return hi


def expected_duration_s(plan: FlightPlan) -> float:
    """Rough mission length for progress display, s (entries not counted)."""
    total = 0.0
    for t in plan.tasks:
        p = t.params
        if t.kind == "circle":
            total += 2 * math.pi * p.get("revolutions", 1.0) / p["omega_rad_s"] + \
                p.get("spin_up_s", 0.0)
        else:
            total += float(p.get("duration_s") or 5.0) + float(p.get("hold_s") or 0.0)
    return total


def _floats3(v) -> tuple[float, float, float]:
    """Three plain floats (what np.asarray(v, float) holds, without the array)."""
    return (float(v[0]), float(v[1]), float(v[2]))


def tick_payload(tick: Tick, estimate: SystemEstimate) -> dict:
    """The /tick log message: what the runner was told and what it commanded (sim and fly)."""
    return {
        "task": tick.task_name, "kind": tick.task_kind, "segment": tick.segment,
        "task_index": tick.task_index, "progress": tick.task_progress,
        "swing_on": tick.swing_on, "swing_requested": tick.swing_requested,
        "load_on_floor": tick.load_on_floor, "load_ref_m": tick.load_ref_m,
        "load_est_m": estimate.load.position_m, "load_stale": estimate.load.stale,
        "vehicles": [{"setpoint": [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust],
                      "ref_m": r.position_m, "rho_ref_m": r.rho_m, "est_m": e.position_m,
                      "est_v_m_s": e.velocity_m_s,
                      "est_q_wxyz": None if e.q_wxyz is None else list(e.q_wxyz),
                      "est_age_s": round(float(e.age_s), 4) if math.isfinite(e.age_s) else None}
                     for sp, r, e in zip(tick.setpoints, tick.vehicle_refs, estimate.vehicles)]}
