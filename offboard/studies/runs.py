"""One lockstep run of a study, and the figures derived from its trace (pure apart from the run).

`RunSpec` (plain, picklable data: a mission file or mission data, plant overrides, seed, labels)
-> `execute(spec)` -> `RunResult` whose `record` is the `offboard sim --report` JSON plus
``spec`` and ``derived`` (pokes, steps, circles, summary; definitions in
:mod:`offboard.studies.paper`). `run_all` runs many through the sweep engine.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Sequence

import numpy as np

from offboard.analysis.metrics import Trace, settle_time_s, swing_about_trail_deg, swing_angle_deg
from offboard.analysis.report import SETTLE_THRESHOLD_DEG, build_report
from offboard.studies.sweep import Executor, executor_for, run_sweep

RESIDUAL_AFTER_S = 3.0
ARRIVE_TOLERANCE_M = 0.1


# =============================================================================================
# Runs
# =============================================================================================


@dataclass(frozen=True)
class RunSpec:
    """One lockstep run. Plain data (picklable): the worker builds and validates the mission.

    mission_path: a mission file, or mission_data: the mission as plain YAML data.
    plant_cable_lengths_m: fly these cables while the mission (controller, shaper) believes its
    own. shaper_length_m: ZV-shape the waypoint references for this cable length.
    labels: sweep coordinates, copied into the run's JSON ``spec``.
    """

    run_id: str
    group: str
    mission_path: Optional[str] = None
    mission_data: Optional[dict] = None
    plant_cable_lengths_m: Optional[tuple[float, ...]] = None
    shaper_length_m: Optional[float] = None
    seed: Optional[int] = None
    keep_trace: bool = False
    labels: dict = field(default_factory=dict)


@dataclass
class RunResult:
    spec: RunSpec
    record: dict  # what runs/<run_id>.json holds
    trace: Optional[Trace]
    wall_s: float

    @property
    def derived(self) -> dict:
        return self.record.get("derived", {})


def execute(spec: RunSpec) -> RunResult:
    """Build, validate and fly one run in lockstep; report and derived metrics (worker side)."""
    from offboard.core.shaper import ZVFilter
    from offboard.mission.loader import Mission, MissionError, load_mission
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.sim.lockstep import LockstepSim

    wall0 = time.perf_counter()
    spec_out = {"run": spec.run_id, "group": spec.group, "labels": dict(spec.labels),
                "mission_file": spec.mission_path,
                "plant_cable_lengths_m": spec.plant_cable_lengths_m,
                "shaper_length_m": spec.shaper_length_m, "mode": "lockstep"}
    try:
        if spec.mission_path is not None:
            mission = load_mission(spec.mission_path)
        else:
            mission = Mission.model_validate(spec.mission_data)
    except (MissionError, ValueError) as exc:
        record = {"mission": spec.run_id, "ok": False, "invalid": str(exc),
                  "failures": [f"invalid mission: {exc}"], "segments": [], "disturbances": [],
                  "spec": spec_out, "derived": {"invalid": True, "summary": {}}}
        return RunResult(spec, record, None, time.perf_counter() - wall0)
    plan = flight_plan(mission)
    if spec.shaper_length_m is not None:
        half = math.radians(mission.load.formation_half_angle_deg) if len(mission.vehicles) > 1 \
            else 0.0
        plan = replace(plan, trajectory_filter=ZVFilter(float(spec.shaper_length_m),
                                                        half_angle_rad=half,
                                                        tick_s=1.0 / plan.rate_hz))
    params = plant_params(mission)
    if spec.plant_cable_lengths_m is not None:
        params = replace(params, cable_lengths_m=tuple(float(x)
                                                       for x in spec.plant_cable_lengths_m))
    config = sim_config(mission, seed=spec.seed)
    result = LockstepSim(plan, params, config).run()
    record = build_report(mission.name, mission.vehicle_names, result.trace, result.events,
                          result.disturbances, result.failures, result.sim_time_s,
                          result.wall_time_s)
    record["spec"] = spec_out
    record["derived"] = derive(record, result.trace, mission)
    return RunResult(spec, record, result.trace if spec.keep_trace else None,
                     time.perf_counter() - wall0)


# =============================================================================================
# Derived metrics (pure)
# =============================================================================================


def swing_series(trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """(raw swing deg, the same with the load on the floor zeroed) over the trace: the angle
    from the desired cable direction, as the paper plots it."""
    if not len(trace.t_s):
        return np.zeros(0), np.zeros(0)
    swing = swing_angle_deg(trace.rho_m, trace.rho_ref_m)
    return swing, _airborne(trace, swing)


def trail_swing_series(trace: Trace) -> np.ndarray:
    """The swing the figures are measured on, with the load on the floor zeroed: against the
    load's steady trail and, with two or more cables, from where it hangs under the vehicles
    (`offboard.analysis.metrics.swing_about_trail_deg`, as `offboard sim` and the tuner)."""
    if not len(trace.t_s):
        return np.zeros(0)
    return _airborne(trace, swing_about_trail_deg(trace)[0])


def _airborne(trace: Trace, swing: np.ndarray) -> np.ndarray:
    air = ~trace.load_on_floor if trace.load_on_floor is not None else np.ones(len(swing), bool)
    return np.where(air, swing, 0.0)


def _r(x, nd=4):
    return None if x is None else round(float(x), nd)


def _window_metrics(t, swing_air, t0: float, t1: float, raw_air=None,
                    threshold_deg: float = SETTLE_THRESHOLD_DEG) -> dict:
    """Peak and settle (under `threshold_deg` for the rest of [t0, t1]) of the swing, its
    largest value in the window's last quarter (``end_swing_deg``: how far from settled a
    window that ends swinging is), and the raw angle's peak and settle beside them."""
    sel = (t >= t0) & (t <= t1)
    peak = float(swing_air[sel].max()) if sel.any() else 0.0
    settle = settle_time_s(t, swing_air, t0, t1, threshold_deg)
    end = (t >= t0 + 0.75 * (t1 - t0)) & (t <= t1)
    out = {"t_s": _r(t0, 3), "window_s": _r(t1 - t0, 3), "peak_swing_deg": _r(peak, 3),
           "settle_s": _r(settle, 3), "censored": settle is None,
           "settle_threshold_deg": _r(threshold_deg, 3),
           "end_swing_deg": _r(swing_air[end].max(), 3) if end.any() else None}
    if raw_air is not None:
        raw_settle = settle_time_s(t, raw_air, t0, t1, SETTLE_THRESHOLD_DEG)
        out.update(raw_settle_s=_r(raw_settle, 3),
                   raw_peak_swing_deg=_r(raw_air[sel].max() if sel.any() else 0.0, 3))
    return out


def _swing_frequency_rad_s(trace: Trace, t0: float, t1: float) -> Optional[float]:
    """Frequency of the swing in [t0, t1] from the zero crossings of the first cable's
    horizontal deflection along its main direction; None with fewer than 3 crossings."""
    sel = (trace.t_s >= t0) & (trace.t_s <= t1)
    if sel.sum() < 10:
        return None
    d = trace.rho_m[0, sel, :2] - trace.rho_ref_m[0, sel, :2]
    d = d - d.mean(axis=0)
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    x = d @ vt[0]
    ts = trace.t_s[sel]
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    if len(up) < 3:
        return None
    tz = ts[up] - x[up] * (ts[up + 1] - ts[up]) / (x[up + 1] - x[up])
    return 2.0 * math.pi / float(np.mean(np.diff(tz)))


def _state_changes(trace: Trace) -> np.ndarray:
    on = trace.swing_on.astype(int)
    return trace.t_s[1:][np.diff(on) != 0] if len(on) > 1 else np.zeros(0)


def _on_at(trace: Trace, t_s: float) -> bool:
    i = int(np.clip(np.searchsorted(trace.t_s, t_s), 0, len(trace.t_s) - 1))
    return bool(trace.swing_on[i])


def _segment_at(report: dict, t_s: float) -> Optional[dict]:
    return next((s for s in report["segments"] if s["t_start_s"] <= t_s < s["t_end_s"]), None)


def derive(report: dict, trace: Trace, mission,
           threshold_deg: float = SETTLE_THRESHOLD_DEG) -> dict:
    """The figures `report.md` quotes, from one run's report, trace and mission. Swing, peak
    and settle (under `threshold_deg`) against the load's steady trail (`trail_swing_series`);
    ``raw_*`` against the desired direction, as the paper measures it."""
    t = trace.t_s
    out = {"pokes": [], "steps": [], "circles": [], "summary": {}}
    if not len(t):
        return out
    _swing, raw_air = swing_series(trace)
    swing_air = trail_swing_series(trace)
    changes = _state_changes(trace)
    t_end = float(t[-1])
    poke_times = sorted(d["t_s"] for d in report["disturbances"])
    for d in report["disturbances"]:
        t0 = float(d["t_s"])
        seg = _segment_at(report, t0)
        ends = [seg["t_end_s"] if seg else t_end]
        ends += [x for x in poke_times if x > t0 + 1e-6]
        ends += [float(x) for x in changes if x > t0 + 0.05]
        m = _window_metrics(t, swing_air, t0, min(ends), raw_air, threshold_deg)
        m.update(swing_on=_on_at(trace, t0 + 0.02), segment=seg["name"] if seg else None,
                 tension_share=seg["tension_share"] if seg else None)
        out["pokes"].append(m)
    tasks = mission.tasks
    for seg in report["segments"]:
        i = seg["task_index"]
        if seg["kind"] == "waypoint" and 0 <= i < len(tasks) and \
                getattr(tasks[i], "profile", None) == "step" and "(entry)" not in seg["name"]:
            t0 = float(seg["t_start_s"])
            later = [float(x) for x in changes if x > t0 + 0.05]
            t1 = min([float(seg["t_end_s"])] + later)
            m = _window_metrics(t, swing_air, t0, t1, raw_air, threshold_deg)
            sel = (t >= t0 + RESIDUAL_AFTER_S) & (t <= t1)
            goal = np.asarray(tasks[i].to_m, float)
            herr = np.linalg.norm(trace.load_m[:, :2] - goal[:2], axis=1)
            arrive = settle_time_s(t, herr, t0, t1, ARRIVE_TOLERANCE_M)
            m.update(segment=seg["name"], swing_on=_on_at(trace, t0 + 0.02),
                     residual_swing_deg=_r(swing_air[sel].max() if sel.any() else 0.0, 3),
                     arrive_s=_r(arrive, 3), tension_share=seg["tension_share"],
                     swing_frequency_rad_s=_r(_swing_frequency_rad_s(
                         trace, t0 + RESIDUAL_AFTER_S, t1), 3))
            out["steps"].append(m)
        if seg["kind"] == "circle" and 0 <= i < len(tasks):
            out["circles"].append(_circle_metrics(seg, trace, tasks[i], mission, swing_air))
    out["summary"] = _summarise(out)
    out["height"] = height_error(trace, mission)
    return out


def height_error(trace: Trace, mission) -> Optional[dict]:
    """The largest |z - z_ref| of any vehicle while it flies a hold, waypoint or circle task
    (take-off and landing move the reference faster than it is meant to be followed), m, and
    where: {"max_error_m", "vehicle", "t_s"}; None with no such sample."""
    kinds = [t.kind for t in mission.tasks]
    seg = np.asarray(trace.segment, int)
    flying = np.array([0 <= i < len(kinds) and kinds[i] not in ("takeoff", "land")
                       for i in seg], bool)
    if not flying.any():
        return None
    ez = np.abs(trace.vehicle_m[:, flying, 2] - trace.vehicle_ref_m[:, flying, 2])
    v, k = np.unravel_index(int(np.argmax(ez)), ez.shape)
    return {"max_error_m": _r(float(ez[v, k]), 3), "vehicle": int(v),
            "t_s": _r(float(trace.t_s[flying][k]), 3)}


def _circle_metrics(seg: dict, trace: Trace, task, mission, swing_air) -> dict:
    from offboard.core.formation import circle_tilt_rad

    t = trace.t_s
    sel = (t >= seg["error_from_s"]) & (t < seg["t_end_s"])
    if trace.load_on_floor is not None:
        sel &= ~trace.load_on_floor
    centre = np.asarray(task.centre_m, float)
    r, w = float(task.radius_m), float(task.omega_rad_s)
    beta = circle_tilt_rad(r, w)
    n = trace.vehicle_m.shape[0]
    lengths = list(mission.load.cable_lengths_m)
    if n == 1:
        expected_orbit = [r - lengths[0] * math.sin(beta)]
        expected_angle = [math.degrees(beta)]
    else:
        a = math.radians(mission.load.formation_half_angle_deg)
        expected_orbit = [r + lengths[0] * math.sin(a - beta), r - lengths[1] * math.sin(a + beta)]
        expected_angle = [math.degrees(a - beta), math.degrees(a + beta)]
        expected_orbit += [None] * (n - 2)
        expected_angle += [None] * (n - 2)
    if sel.any():
        radius = float(np.mean(np.linalg.norm(trace.load_m[sel, :2] - centre, axis=1)))
        orbit = [float(np.mean(np.linalg.norm(trace.vehicle_m[i, sel, :2] - centre, axis=1)))
                 for i in range(n)]
        rho = trace.rho_m[:, sel, :]
        ang = np.degrees(np.arccos(np.clip(-rho[..., 2] / np.linalg.norm(rho, axis=-1), -1, 1)))
        angle = [float(x) for x in ang.mean(axis=1)]
        peak = float(swing_air[sel].max())
    else:
        radius, orbit, angle, peak = 0.0, [0.0] * n, [0.0] * n, 0.0
    return {"segment": seg["name"], "t_from_s": seg["error_from_s"], "t_to_s": seg["t_end_s"],
            "radius_m": r, "omega_rad_s": w,
            "rms_error_m": _r(seg["load_rms_error_m"]), "max_error_m": _r(seg["load_max_error_m"]),
            "peak_swing_deg": _r(peak, 3), "tension_share": seg["tension_share"],
            "radius_flown_m": _r(radius), "vehicle_orbit_m": [_r(x) for x in orbit],
            "vehicle_orbit_expected_m": [_r(x) for x in expected_orbit],
            "cable_angle_deg": [_r(x, 3) for x in angle],
            "cable_angle_expected_deg": [_r(x, 3) for x in expected_angle]}


def _summarise(d: dict) -> dict:
    out = {}
    for kind in ("pokes", "steps"):
        for state, name in ((False, "free"), (True, "controlled")):
            items = [x for x in d[kind] if x["swing_on"] == state]
            if not items:
                continue
            settles = [x["window_s"] if x["settle_s"] is None else x["settle_s"] for x in items]
            out[f"{kind}_{name}"] = {
                "n": len(items), "settle_s": _r(float(np.mean(settles)), 3),
                "censored": any(x["settle_s"] is None for x in items),
                "peak_swing_deg": _r(max(x["peak_swing_deg"] for x in items), 3),
                "tension_share": items[0]["tension_share"],
            }
    if d["circles"]:
        c = d["circles"][0]
        out["circle"] = {k: c[k] for k in ("rms_error_m", "peak_swing_deg", "tension_share",
                                            "radius_flown_m", "radius_m")}
    return out


# =============================================================================================
# Running (process pool, progress)
# =============================================================================================


def run_summary(r: RunResult) -> str:
    rec = r.record
    if rec.get("invalid"):
        return "invalid mission"
    d = r.derived
    parts = []
    for key, v in d.get("summary", {}).items():
        if "settle_s" in v:
            parts.append(f"{key} settle {'>=' if v['censored'] else ''}{v['settle_s']:.1f} s "
                         f"peak {v['peak_swing_deg']:.1f} deg")
        elif key == "circle":
            parts.append(f"circle rms {v['rms_error_m']:.3f} m")
    if not rec.get("ok", True):
        parts.append("FAILED")
    return "; ".join(parts) or "ok"


def run_all(specs: Sequence[RunSpec], jobs: int = 1,
            progress: Optional[Callable[[str], None]] = None,
            executor: Optional[Executor] = None) -> list[RunResult]:
    """Execute the specs through the sweep engine (a process pool if jobs > 1, or the given
    executor, e.g. a Dask cluster); results in the specs' order."""
    if executor is not None:
        return run_sweep(specs, execute, executor, progress, describe=_describe)
    with executor_for(jobs if len(specs) > 1 else 1) as ex:
        return run_sweep(specs, execute, ex, progress, describe=_describe)


def _describe(spec: RunSpec, r: RunResult) -> str:
    return f"{spec.run_id}: {run_summary(r)} ({r.wall_s:.1f} s)"
