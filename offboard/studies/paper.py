"""`offboard paper`: the paper's experiments (Figs. 7-14) and three studies beyond it, measured.

One invocation runs every mission it reports on and writes to the output folder:

- ``runs/<run>.json``: for every run, the `offboard sim --report` JSON (``offboard.analysis.report``)
  plus ``spec`` (what was flown: mission, overrides, sweep coordinates) and ``derived`` (the
  figures this module computes from the run's trace, defined below). Every number in
  ``report.md`` is one of these values, formatted; nothing is typed in. The paper's own numbers
  come from `CLAIMS` (FACTS.md section 1, quoted; checked by a test when that file is present).
- ``report.md``: the main table (experiment, the paper's figure, what we measured, the ratio),
  then robustness to cable length and load mass, a ZV input shaper against swing control, and
  mocap quality.
- PNG figures: per experiment the quantities the paper plots; heat maps and sweep plots.

Definitions (``derived``):

- swing: ``offboard.analysis.metrics.swing_angle_deg`` on the true state, only while the load is off the
  floor; settled = under `SETTLE_THRESHOLD_DEG` (1 deg) for the rest of the window.
- ``pokes[]``: per disturbance, the window from the poke to the next poke, the next change of the
  applied swing control or the end of its segment (so a free swing is never credited with the
  damping of a later switch-on). ``settle_s`` None = still swinging at the window's end
  (``censored``: the swing takes longer than ``window_s``).
- ``steps[]``: per step-profile waypoint segment, the window from the step command to the first
  swing-control change or the segment's end; also ``residual_swing_deg`` (largest swing from
  `RESIDUAL_AFTER_S` after the command), ``arrive_s`` (until the load stays within
  `ARRIVE_TOLERANCE_M` of the goal horizontally) and ``swing_frequency_rad_s`` (of the swing
  from `RESIDUAL_AFTER_S` on, from zero crossings; None if it has died out).
- ``circles[]``: per circle segment, after its first revolution (as the report): RMS and max
  load error, largest swing, tension share, mean radius flown, each vehicle's mean orbit radius
  and cable angle from the vertical, with the steady-state values of eqs. 18-23 (corrected).
- ``summary``: ``pokes_free`` / ``pokes_controlled`` / ``steps_free`` / ``steps_controlled``
  (n, mean settle with a still-swinging window counted as its length and flagged ``censored``
  (a lower bound), largest peak, the tension share of the segment) and ``circle``.

Lockstep by default. ``realtime=True`` flies the eight paper missions with ``offboard fly
--sitl`` (the sweeps stay in lockstep: hundreds of runs in real time would take hours).
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence

import numpy as np

from offboard.analysis.metrics import Trace, settle_time_s, swing_angle_deg
from offboard.analysis.report import SETTLE_THRESHOLD_DEG, build_report

MISSIONS_DIR = Path(__file__).resolve().parents[2] / "missions"
PAPER_MISSIONS = ("fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14")
FIGURE_TITLES = {
    "fig07": "Fig. 7: free and controlled swing after pokes, one vehicle",
    "fig08": "Fig. 8: waypoint steps (1, 1) -> (-1, -1) -> (1, 1) m, free and controlled, "
             "one vehicle",
    "fig09": "Fig. 9: the load on a 1 m circle at 1.25 rad/s, one vehicle",
    "fig10": "Fig. 10: free swing after pokes, two vehicles",
    "fig11": "Fig. 11: cooperative swing control after pokes, two vehicles",
    "fig12": "Fig. 12: waypoint steps with free swing, two vehicles",
    "fig13": "Fig. 13: waypoint steps with swing control, two vehicles",
    "fig14": "Fig. 14: cooperative circle, 1 m at 0.75 rad/s, two vehicles",
}
RESIDUAL_AFTER_S = 3.0
ARRIVE_TOLERANCE_M = 0.1
EQUAL_SHARE_TOLERANCE = 0.02  # |share - 1/n| below this: "equal"
RADIUS_TOLERANCE = 0.05  # flown radius within 5 % of the paper's: "tracked"


# =============================================================================================
# The paper's numbers (FACTS.md section 1)
# =============================================================================================


@dataclass(frozen=True)
class Claim:
    """One of the paper's reported figures, quoted from FACTS.md section 1.

    facts_item / facts_value: the table row's item and (a fragment of) its value, verbatim.
    kind: "settle" (s; lo-hi a range, lo only = "more than lo"), "circle" (radius, m) or
    "share" (each vehicle's tension share). group: the ``derived.summary`` entry compared.
    """

    figure: str
    label: str
    facts_item: str
    facts_value: str
    kind: str
    group: str
    lo: float
    hi: Optional[float] = None

    @property
    def reference(self) -> float:
        """The value ratios are taken against: a range's middle, a bound itself."""
        return self.lo if self.hi is None else 0.5 * (self.lo + self.hi)

    @property
    def text(self) -> str:
        return f"{self.facts_item}: {self.facts_value}"


CLAIMS: tuple[Claim, ...] = (
    Claim("fig07", "free swing, 1 quad", "free swing, 1 quad", "more than 8 s to die out",
          "settle", "pokes_free", 8.0),
    Claim("fig07", "swing control, 1 quad", "swing control on, 1 quad",
          "load at rest in 4-5 s after a manual poke", "settle", "pokes_controlled", 4.0, 5.0),
    Claim("fig08", "waypoint, free, 1 quad", "waypoint (1,1) m to (-1,-1) m and back, 1 quad",
          "free: oscillation over 10 s", "settle", "steps_free", 10.0),
    Claim("fig08", "waypoint, controlled, 1 quad",
          "waypoint (1,1) m to (-1,-1) m and back, 1 quad", "controlled: 4-5 s", "settle",
          "steps_controlled", 4.0, 5.0),
    Claim("fig09", "circle, 1 quad", "circle, 1 quad", "r = 1 m, omega = 1.25 rad/s",
          "circle", "circle", 1.0, 1.0),
    Claim("fig10", "free swing, 2 quads", "free swing, 2 quads", "10-15 s", "settle",
          "pokes_free", 10.0, 15.0),
    Claim("fig11", "swing control, 2 quads", "swing control on, 2 quads", "4-5 s", "settle",
          "pokes_controlled", 4.0, 5.0),
    Claim("fig12", "waypoint, free, 2 quads", "waypoint, 2 quads", "free: over 15 s", "settle",
          "steps_free", 15.0),
    Claim("fig13", "waypoint, controlled, 2 quads", "waypoint, 2 quads", "controlled: 2-3 s",
          "settle", "steps_controlled", 2.0, 3.0),
    Claim("fig14", "circle, 2 quads: load share", "circle, 2 quads",
          "r = 1 m, omega = 0.75 rad/s, equal load share claimed", "share", "circle", 0.5, 0.5),
)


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
    from offboard.sim.lockstep import LockstepSim
    from offboard.mission.loader import Mission, MissionError, load_mission
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.core.shaper import ZVFilter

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


def _swing_series(trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """(swing deg, swing with the load on the floor zeroed) over the trace."""
    if not len(trace.t_s):
        return np.zeros(0), np.zeros(0)
    swing = swing_angle_deg(trace.rho_m, trace.rho_ref_m)
    air = ~trace.load_on_floor if trace.load_on_floor is not None else np.ones(len(swing), bool)
    return swing, np.where(air, swing, 0.0)


def _r(x, nd=4):
    return None if x is None else round(float(x), nd)


def _window_metrics(t, swing_air, t0: float, t1: float) -> dict:
    sel = (t >= t0) & (t <= t1)
    peak = float(swing_air[sel].max()) if sel.any() else 0.0
    settle = settle_time_s(t, swing_air, t0, t1, SETTLE_THRESHOLD_DEG)
    return {"t_s": _r(t0, 3), "window_s": _r(t1 - t0, 3), "peak_swing_deg": _r(peak, 3),
            "settle_s": _r(settle, 3), "censored": settle is None}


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


def derive(report: dict, trace: Trace, mission) -> dict:
    """The figures `report.md` quotes, from one run's report, trace and mission."""
    t = trace.t_s
    out = {"pokes": [], "steps": [], "circles": [], "summary": {}}
    if not len(t):
        return out
    _swing, swing_air = _swing_series(trace)
    changes = _state_changes(trace)
    t_end = float(t[-1])
    poke_times = sorted(d["t_s"] for d in report["disturbances"])
    for d in report["disturbances"]:
        t0 = float(d["t_s"])
        seg = _segment_at(report, t0)
        ends = [seg["t_end_s"] if seg else t_end]
        ends += [x for x in poke_times if x > t0 + 1e-6]
        ends += [float(x) for x in changes if x > t0 + 0.05]
        m = _window_metrics(t, swing_air, t0, min(ends))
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
            m = _window_metrics(t, swing_air, t0, t1)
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
    return out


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
# Mission variants for the sweeps (plain YAML data; validated in the worker)
# =============================================================================================


def mission_data(name: str, missions_dir: Path = MISSIONS_DIR) -> dict:
    """A shipped mission as plain data (the loader's own YAML reading)."""
    from offboard.mission.yaml_lines import load_located

    return load_located((Path(missions_dir) / f"{name}.yaml").read_text()).data


def _resolved(data: dict):
    from offboard.mission.loader import Mission

    return Mission.model_validate(data)


def _variant(base: dict, name: str, tasks: list, sim: dict, **sections) -> dict:
    d = copy.deepcopy(base)
    d["name"] = name
    d.pop("description", None)
    d["tasks"] = tasks
    d["sim"] = sim
    for key, value in sections.items():
        cur = d.get(key) or {}
        cur.update(value)
        d[key] = cur
    return d


def _geofence_for(base: dict, top_z_m: float) -> dict:
    fence = _resolved(base).control.geofence
    hi = list(fence.max_m)
    hi[2] = max(hi[2], top_z_m)
    return {"min_m": list(fence.min_m), "max_m": hi}


@dataclass(frozen=True)
class Sweeps:
    """Sweep coordinates and windows; `QUICK` and `FULL` below."""

    lengths_m: tuple[float, ...]
    masses_kg: tuple[float, ...]
    robust_poke_window_s: float
    robust_step_window_s: float
    shaper_lengths_m: tuple[float, ...]
    shaper_window_s: float
    mocap_rates_hz: tuple[float, ...]
    mocap_noises_m: tuple[float, ...]
    mocap_latencies_s: tuple[float, ...]
    mocap_window_s: float
    # the issue's ranges; values outside them extend the sweep to find where control stops
    # helping
    mocap_range: dict = field(default_factory=lambda: {
        "rate_hz": (20.0, 200.0), "noise_m": (0.0, 0.005), "latency_s": (0.0, 0.060)})


FULL = Sweeps(
    lengths_m=(0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0),
    masses_kg=(0.01, 0.022, 0.05, 0.1, 0.15, 0.2),
    robust_poke_window_s=14.0, robust_step_window_s=16.0,
    shaper_lengths_m=(0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0), shaper_window_s=15.0,
    mocap_rates_hz=(5.0, 10.0, 20.0, 30.0, 50.0, 100.0, 200.0),
    mocap_noises_m=(0.0, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02),
    mocap_latencies_s=(0.0, 0.01, 0.02, 0.03, 0.04, 0.06, 0.08, 0.1, 0.12, 0.15, 0.2),
    mocap_window_s=24.0)

QUICK = Sweeps(
    lengths_m=(0.5, 2.0), masses_kg=(0.01, 0.2),
    robust_poke_window_s=9.0, robust_step_window_s=10.0,
    shaper_lengths_m=(0.5, 1.0, 2.0), shaper_window_s=10.0,
    mocap_rates_hz=(20.0, 200.0), mocap_noises_m=(0.005,),
    mocap_latencies_s=(0.06, 0.15), mocap_window_s=14.0)


def _fmt_id(x: float) -> str:
    return f"{x:g}".replace(".", "p")


def robust_specs(sw: Sweeps, missions_dir: Path = MISSIONS_DIR) -> list[RunSpec]:
    """Cable length x load mass, one and two vehicles, the shipped gains: a poke while holding
    (swing control on) then the paper's step (1, 1) -> (-1, -1) m; hovering start.

    Vehicles, gains, control and mocap are those of fig08 (one vehicle) and fig13 (two); only
    the load, the geofence's ceiling (the vehicles ride L higher) and the tasks change.
    """
    specs = []
    for n, base_name in ((1, "fig08"), (2, "fig13")):
        base = mission_data(base_name, missions_dir)
        seed = int((base.get("sim") or {}).get("seed", 0))
        for L in sw.lengths_m:
            for m in sw.masses_kg:
                tasks = [
                    {"kind": "hold", "name": "poke", "duration_s": 1.0 + sw.robust_poke_window_s,
                     "swing_control": True},
                    {"kind": "waypoint", "name": "step", "to_m": [-1.0, -1.0, 1.0],
                     "profile": "step", "hold_s": sw.robust_step_window_s, "swing_control": True},
                    {"kind": "land", "duration_s": 6.0, "swing_control": True},
                ]
                sim = {"seed": seed, "start": "hovering", "start_position_m": [1.0, 1.0, 1.0],
                       "disturbances": [{"at_s": 1.0, "body": "load", "swing_deg": 15,
                                         "direction_deg": 90 if n > 1 else 0}]}
                run = f"robust-n{n}-L{_fmt_id(L)}-m{_fmt_id(m)}"
                data = _variant(base, run, tasks, sim,
                                load={"mass_kg": m, "cable_lengths_m": [L] * n},
                                control={"geofence": _geofence_for(base, 1.0 + L + 0.8)})
                specs.append(RunSpec(run, "robust", mission_data=data,
                                     labels={"vehicles": n, "cable_m": L, "load_kg": m}))
    return specs


SHAPER_CONFIGS = (  # (key, label, swing control, ZV shaper)
    ("free", "free (neither)", False, False),
    ("zv", "ZV shaper", False, True),
    ("swing", "swing control", True, False),
    ("zv+swing", "ZV + swing control", True, True),
)


def shaper_specs(sw: Sweeps, missions_dir: Path = MISSIONS_DIR,
                 keep_traces_for: Sequence[float] = ()) -> list[RunSpec]:
    """The paper's step with a ZV shaper tuned to the mission's cable (fig08: 1 m), against swing
    control, while the cable actually flown is `sw.shaper_lengths_m`; then a poke in the hold.

    The mission (controller and shaper) believes its own cable length; only the plant's differs.
    The load flies at 1.5 m so that a 2 m cable under a vehicle placed for 1 m stays off the
    floor (the geofence's ceiling is raised: the vehicle starts L above the load). Timeline: hold
    4 s (the vehicle takes up the length mismatch), step to (-1, -1) and hold, hold with a poke
    1 s in, land.
    """
    base = mission_data("fig08", missions_dir)
    nominal = float(_resolved(base).load.cable_lengths_m[0])
    seed = int((base.get("sim") or {}).get("seed", 0))
    z, settle = 1.5, 4.0
    W = sw.shaper_window_s
    fence = _geofence_for(base, z + max(sw.shaper_lengths_m) + 0.5)
    specs = []
    for L in sw.shaper_lengths_m:
        for key, label, on, zv in SHAPER_CONFIGS:
            tasks = [
                {"kind": "hold", "name": "settle", "duration_s": settle, "swing_control": on},
                {"kind": "waypoint", "name": "step", "to_m": [-1.0, -1.0, z], "profile": "step",
                 "hold_s": W, "swing_control": on},
                {"kind": "hold", "name": "poke", "duration_s": 1.0 + W, "swing_control": on},
                {"kind": "land", "duration_s": 6.0, "swing_control": True},
            ]
            sim = {"seed": seed, "start": "hovering", "start_position_m": [1.0, 1.0, z],
                   "disturbances": [{"at_s": settle + W + 1.0, "body": "load", "swing_deg": 15,
                                     "direction_deg": 45}]}
            run = f"shaper-L{_fmt_id(L)}-{key}"
            data = _variant(base, run, tasks, sim, control={"geofence": fence})
            specs.append(RunSpec(run, "shaper", mission_data=data, plant_cable_lengths_m=(L,),
                                 shaper_length_m=nominal if zv else None,
                                 keep_trace=any(abs(L - k) < 1e-9 for k in keep_traces_for),
                                 labels={"cable_m": L, "nominal_cable_m": nominal,
                                         "config": key, "config_label": label,
                                         "swing_control": on, "shaper": zv}))
    return specs


def mocap_specs(sw: Sweeps, missions_dir: Path = MISSIONS_DIR) -> list[RunSpec]:
    """One factor at a time around the mission's mocap (fig07: rate, noise, latency), a poke
    while holding, swing control on and off at each setting; hovering start, one vehicle."""
    base = mission_data("fig07", missions_dir)
    res = _resolved(base)
    nominal = {"rate_hz": float(res.sim.mocap.rate_hz or res.mocap.rate_hz),
               "noise_m": float(res.sim.mocap.noise_m),
               "latency_s": float(res.sim.mocap.latency_s)}
    stale0 = float(res.mocap.stale_after_s)
    seed = int(res.sim.seed)
    specs = []
    settings = [("rate_hz", v) for v in sw.mocap_rates_hz] + \
        [("noise_m", v) for v in sw.mocap_noises_m] + \
        [("latency_s", v) for v in sw.mocap_latencies_s]
    for factor, value in settings:
        setting = dict(nominal, **{factor: float(value)})
        rate = setting["rate_hz"]
        for on in (True, False):
            tasks = [{"kind": "hold", "name": "poke", "duration_s": 1.0 + sw.mocap_window_s,
                      "swing_control": on},
                     {"kind": "land", "duration_s": 6.0, "swing_control": True}]
            sim = {"seed": seed, "start": "hovering", "start_position_m": [0.0, 0.0, 1.0],
                   "mocap": {"noise_m": setting["noise_m"], "latency_s": setting["latency_s"]},
                   "disturbances": [{"at_s": 1.0, "body": "load", "swing_deg": 15,
                                     "direction_deg": 0}]}
            run = f"mocap-{factor.split('_')[0]}-{_fmt_id(value)}-{'on' if on else 'off'}"
            data = _variant(base, run, tasks, sim,
                            mocap={"rate_hz": rate,
                                   "stale_after_s": round(max(stale0, 2.5 / rate), 4)})
            specs.append(RunSpec(run, "mocap", mission_data=data,
                                 labels={"factor": factor, "value": float(value),
                                         "swing_control": on, **setting,
                                         "nominal": nominal == setting}))
    return specs


def paper_specs(missions_dir: Path = MISSIONS_DIR) -> list[RunSpec]:
    return [RunSpec(name, "paper", mission_path=str(Path(missions_dir) / f"{name}.yaml"),
                    keep_trace=True, labels={"figure": name}) for name in PAPER_MISSIONS]


# =============================================================================================
# Running (process pool, progress)
# =============================================================================================


def _run_summary(r: RunResult) -> str:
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
            progress: Optional[Callable[[str], None]] = None) -> list[RunResult]:
    """Execute the specs (in a process pool if jobs > 1); results in the specs' order."""
    t0 = time.perf_counter()
    results: list[Optional[RunResult]] = [None] * len(specs)
    total = len(specs)

    def note(k: int, r: RunResult, done: int) -> None:
        if progress is not None:
            progress(f"[{done:3d}/{total}] {r.spec.run_id}: {_run_summary(r)} "
                     f"({r.wall_s:.1f} s, elapsed {time.perf_counter() - t0:.1f} s)")

    if jobs <= 1 or total <= 1:
        for k, s in enumerate(specs):
            results[k] = execute(s)
            note(k, results[k], k + 1)
        return results  # type: ignore[return-value]
    from concurrent.futures import as_completed

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futs = {pool.submit(execute, s): k for k, s in enumerate(specs)}
        for done, fut in enumerate(as_completed(futs), 1):
            k = futs[fut]
            results[k] = fut.result()
            note(k, results[k], done)
    return results  # type: ignore[return-value]


# =============================================================================================
# Tables (pure: from the run records)
# =============================================================================================


def fmt(value, spec: str, censored: bool = False) -> str:
    """A measured number as report.md prints it ("-" for None; "≥ x" for a lower bound)."""
    if value is None:
        return "-"
    return ("≥ " if censored else "") + format(value, spec)


def fmt_share(share) -> str:
    return "-" if share is None else "/".join(f"{x:.2f}" for x in share)


def _md_table(head: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def claim_row(claim: Claim, record: dict) -> dict:
    """Measured values, ratio and verdict for one claim (plain values, as printed)."""
    s = record.get("derived", {}).get("summary", {}).get(claim.group)
    row = {"figure": claim.figure, "label": claim.label, "paper": claim.text,
           "source": f"runs/{claim.figure}.json#derived.summary.{claim.group}",
           "settle_s": None, "censored": False, "peak_swing_deg": None, "rms_error_m": None,
           "tension_share": None, "ratio": None, "verdict": "no data"}
    if s is None:
        return row
    row["peak_swing_deg"] = s.get("peak_swing_deg")
    row["tension_share"] = s.get("tension_share")
    if claim.kind == "settle":
        v, cens = s["settle_s"], s["censored"]
        row.update(settle_s=v, censored=cens, ratio=v / claim.reference)
        still = " (still swinging at the window's end)" if cens else ""
        if claim.hi is None:
            row["verdict"] = (f"agrees: > {claim.lo:g} s{still}" if v > claim.lo
                              else ("inconclusive: window too short" if cens
                                    else f"dies out faster than the paper's > {claim.lo:g} s"))
        elif v < claim.lo:
            row["verdict"] = "faster than the paper" if not cens else \
                "inconclusive: window too short"
        elif v > claim.hi or (cens and v >= claim.hi):
            row["verdict"] = "slower than the paper" + still
        else:
            row["verdict"] = "in the paper's range" if not cens else \
                "at least the paper's lower end" + still
    elif claim.kind == "circle":
        row["rms_error_m"] = s["rms_error_m"]
        row["ratio"] = s["radius_flown_m"] / claim.reference
        row["verdict"] = (f"radius flown {s['radius_flown_m']:.3f} m: "
                          + ("tracked" if abs(row["ratio"] - 1) <= RADIUS_TOLERANCE
                             else "off the paper's radius"))
    elif claim.kind == "share":
        row["rms_error_m"] = s["rms_error_m"]
        share = s["tension_share"]
        row["ratio"] = share[0] / claim.reference
        eq = max(abs(x - 1.0 / len(share)) for x in share) <= EQUAL_SHARE_TOLERANCE
        row["verdict"] = "equal share" if eq else "unequal share"
    return row


MAIN_HEAD = ("Experiment", "Paper reports (FACTS.md §1)", "Settle [s]", "Peak swing [deg]",
             "RMS circle error [m]", "Tension share", "Ratio measured/paper", "Verdict",
             "Source")


def main_table(records: dict[str, dict]) -> tuple[str, list[dict]]:
    rows, out = [], []
    for c in CLAIMS:
        r = claim_row(c, records.get(c.figure, {}))
        out.append(r)
        ratio_censored = r["censored"] and c.kind == "settle"
        rows.append((f"{c.figure} {c.label}", r["paper"], fmt(r["settle_s"], ".2f", r["censored"]),
                     fmt(r["peak_swing_deg"], ".1f"), fmt(r["rms_error_m"], ".3f"),
                     fmt_share(r["tension_share"]), fmt(r["ratio"], ".2f", ratio_censored),
                     r["verdict"], f"`{r['source']}`"))
    return _md_table(MAIN_HEAD, rows), out


def circle_table(records: dict[str, dict]) -> str:
    rows = []
    for name in PAPER_MISSIONS:
        for c in records.get(name, {}).get("derived", {}).get("circles", []):
            rows.append((name, f"{c['radius_m']:g} m, {c['omega_rad_s']:g} rad/s",
                         fmt(c["radius_flown_m"], ".3f"), fmt(c["rms_error_m"], ".3f"),
                         fmt(c["max_error_m"], ".3f"),
                         " / ".join(f"{fmt(a, '.2f')} ({fmt(b, '.2f')})" for a, b in
                                    zip(c["vehicle_orbit_m"], c["vehicle_orbit_expected_m"])),
                         " / ".join(f"{fmt(a, '.1f')} ({fmt(b, '.1f')})" for a, b in
                                    zip(c["cable_angle_deg"], c["cable_angle_expected_deg"])),
                         fmt_share(c["tension_share"])))
    return _md_table(("Run", "Circle", "Radius flown [m]", "RMS error [m]", "Max error [m]",
                      "Vehicle orbit [m] (steady theory)", "Cable angle [deg] (theory)",
                      "Tension share"), rows)


def _status(rec: dict, *items) -> str:
    if rec.get("invalid"):
        return "INVALID"
    if not rec.get("ok", True):
        return "FAILED"
    if any(x is None or x.get("settle_s") is None for x in items):
        return "no settle"
    return "ok"


def robust_rows(records: Sequence[dict]) -> list[dict]:
    rows = []
    for rec in records:
        lab = rec["spec"]["labels"]
        d = rec.get("derived", {})
        poke = (d.get("pokes") or [None])[0]
        step = (d.get("steps") or [None])[0]
        rows.append({"run": rec["spec"]["run"], "vehicles": lab["vehicles"],
                     "cable_m": lab["cable_m"], "load_kg": lab["load_kg"], "poke": poke,
                     "step": step, "status": _status(rec, poke, step),
                     "failures": rec.get("failures", [])})
    return rows


ROBUST_HEAD = ("Vehicles", "Cable [m]", "Load [kg]", "Poke settle [s]", "Poke peak [deg]",
               "Step settle [s]", "Step peak [deg]", "Status", "Run")


def robust_table(rows: Sequence[dict]) -> str:
    def g(x, key, spec):
        if x is None:
            return "-"
        return fmt(x["window_s"] if key == "settle_s" and x["settle_s"] is None else x[key],
                   spec, key == "settle_s" and x["settle_s"] is None)

    return _md_table(ROBUST_HEAD, [
        (r["vehicles"], f"{r['cable_m']:g}", f"{r['load_kg']:g}", g(r["poke"], "settle_s", ".2f"),
         g(r["poke"], "peak_swing_deg", ".1f"), g(r["step"], "settle_s", ".2f"),
         g(r["step"], "peak_swing_deg", ".1f"), r["status"], f"`{r['run']}`") for r in rows])


def _settle_or_window(x) -> Optional[float]:
    if x is None:
        return None
    return x["window_s"] if x["settle_s"] is None else x["settle_s"]


def shaper_rows(records: Sequence[dict]) -> list[dict]:
    rows = []
    for rec in records:
        lab = rec["spec"]["labels"]
        d = rec.get("derived", {})
        rows.append({"run": rec["spec"]["run"], "cable_m": lab["cable_m"],
                     "nominal_cable_m": lab["nominal_cable_m"], "config": lab["config"],
                     "label": lab["config_label"], "step": (d.get("steps") or [None])[0],
                     "poke": (d.get("pokes") or [None])[0], "ok": rec.get("ok", False),
                     "failures": rec.get("failures", [])})
    return rows


SHAPER_HEAD = ("Cable flown [m]", "Config", "Step settle [s]", "Step peak [deg]",
               "Residual after 3 s [deg]", "Load at goal [s]", "Poke settle [s]",
               "Poke peak [deg]", "Status", "Run")


def shaper_table(rows: Sequence[dict]) -> str:
    def g(x, key, spec):
        if x is None:
            return "-"
        if key in ("settle_s", "arrive_s") and x[key] is None:
            return fmt(x["window_s"], spec, True)
        return fmt(x[key], spec)

    return _md_table(SHAPER_HEAD, [
        (f"{r['cable_m']:g}", r["label"], g(r["step"], "settle_s", ".2f"),
         g(r["step"], "peak_swing_deg", ".1f"), g(r["step"], "residual_swing_deg", ".2f"),
         g(r["step"], "arrive_s", ".2f"), g(r["poke"], "settle_s", ".2f"),
         g(r["poke"], "peak_swing_deg", ".1f"), "ok" if r["ok"] else "FAILED",
         f"`{r['run']}`") for r in rows])


def _metric(x, key):
    if x is None:
        return math.inf
    if key in ("settle_s", "arrive_s"):
        v = _settle_or_window(x) if key == "settle_s" else \
            (x["window_s"] if x["arrive_s"] is None else x["arrive_s"])
        return v + (1e-6 if x[key] is None else 0.0)
    return x[key]


def shaper_winners(rows: Sequence[dict]) -> list[dict]:
    """Per cable length: which of ZV shaper and swing control wins each metric (lower wins)."""
    out = []
    for L in sorted({r["cable_m"] for r in rows}):
        by = {r["config"]: r for r in rows if r["cable_m"] == L}
        if "zv" not in by or "swing" not in by:
            continue
        w = {"cable_m": L}
        for name, part, key in (("step_settle", "step", "settle_s"),
                                ("step_peak", "step", "peak_swing_deg"),
                                ("residual", "step", "residual_swing_deg"),
                                ("arrive", "step", "arrive_s"),
                                ("poke_settle", "poke", "settle_s")):
            a, b = _metric(by["zv"][part], key), _metric(by["swing"][part], key)
            if not by["zv"]["ok"]:
                a = math.inf
            if not by["swing"]["ok"]:
                b = math.inf
            w[name] = "tie" if abs(a - b) < 1e-9 else ("ZV shaper" if a < b else "swing control")
            w[name + "_values"] = (None if math.isinf(a) else a, None if math.isinf(b) else b)
        out.append(w)
    return out


def shaper_winner_table(winners: Sequence[dict]) -> str:
    def cell(w, key, spec):
        a, b = w[key + "_values"]
        return f"{w[key]} ({fmt(a, spec)} vs {fmt(b, spec)})"

    return _md_table(("Cable flown [m]", "Step settle", "Step peak swing", "Residual after 3 s",
                      "Load at goal", "Poke settle"), [
        (f"{w['cable_m']:g}", cell(w, "step_settle", ".2f"), cell(w, "step_peak", ".1f"),
         cell(w, "residual", ".2f"), cell(w, "arrive", ".2f"), cell(w, "poke_settle", ".2f"))
        for w in winners])


def mocap_rows(records: Sequence[dict]) -> list[dict]:
    """One row per (factor, value): swing control on and off side by side."""
    pairs: dict[tuple, dict] = {}
    for rec in records:
        lab = rec["spec"]["labels"]
        key = (lab["factor"], lab["value"])
        row = pairs.setdefault(key, {"factor": lab["factor"], "value": lab["value"],
                                     "nominal": lab["nominal"]})
        side = "on" if lab["swing_control"] else "off"
        row[side] = (rec.get("derived", {}).get("pokes") or [None])[0]
        row[side + "_run"] = rec["spec"]["run"]
        row[side + "_ok"] = rec.get("ok", False)
    rows = []
    for key in sorted(pairs, key=lambda k: (("rate_hz", "noise_m", "latency_s").index(k[0]),
                                            k[1])):
        r = pairs[key]
        on, off = _metric(r.get("on"), "settle_s"), _metric(r.get("off"), "settle_s")
        if not r.get("on_ok", False):
            on = math.inf
        r["helps"] = on < off
        r["gain"] = (None if math.isinf(on) or math.isinf(off) or on <= 0 else off / on)
        rows.append(r)
    return rows


_FACTOR_UNITS = {"rate_hz": ("mocap rate", "Hz", 1.0), "noise_m": ("noise", "mm", 1000.0),
                 "latency_s": ("latency", "ms", 1000.0)}


def factor_value(factor: str, value: float) -> str:
    _, unit, k = _FACTOR_UNITS[factor]
    return f"{value * k:g} {unit}"


MOCAP_HEAD = ("Factor", "Value", "In the issue's range", "Settle on [s]", "Settle off [s]",
              "Peak on [deg]", "Peak off [deg]", "Off/on", "Swing control helps", "Runs")


def mocap_table(rows: Sequence[dict], sw: Sweeps) -> str:
    def g(x, key, spec):
        if x is None:
            return "-"
        if key == "settle_s" and x[key] is None:
            return fmt(x["window_s"], spec, True)
        return fmt(x[key], spec)

    out = []
    for r in rows:
        lo, hi = sw.mocap_range[r["factor"]]
        out.append((_FACTOR_UNITS[r["factor"]][0], factor_value(r["factor"], r["value"]),
                    "yes" if lo - 1e-12 <= r["value"] <= hi + 1e-12 else "extension",
                    g(r.get("on"), "settle_s", ".2f") + ("" if r.get("on_ok") else " FAILED"),
                    g(r.get("off"), "settle_s", ".2f"), g(r.get("on"), "peak_swing_deg", ".1f"),
                    g(r.get("off"), "peak_swing_deg", ".1f"), fmt(r["gain"], ".2f"),
                    "yes" if r["helps"] else "**no**",
                    f"`{r.get('on_run')}` `{r.get('off_run')}`"))
    return _md_table(MOCAP_HEAD, out)


def mocap_breakpoints(rows: Sequence[dict]) -> dict[str, dict]:
    """Per factor, walking from the best setting towards the worst: the first setting where
    swing control no longer settles faster than the free swing (None if it always helps)."""
    out = {}
    for factor in ("rate_hz", "noise_m", "latency_s"):
        fr = [r for r in rows if r["factor"] == factor]
        fr.sort(key=lambda r: -r["value"] if factor == "rate_hz" else r["value"])
        first = next((r for r in fr if not r["helps"]), None)
        last_help = None
        for r in fr:
            if not r["helps"]:
                break
            last_help = r
        out[factor] = {"stops_at": None if first is None else first["value"],
                       "last_helping": None if last_help is None else last_help["value"],
                       "worst_tested": fr[-1]["value"] if fr else None}
    return out


# =============================================================================================
# Figures
# =============================================================================================

_VEH = ("tab:blue", "tab:orange", "tab:purple", "tab:brown")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _windows_of(record: dict, kind: str, on: bool) -> Optional[tuple[float, float]]:
    items = [x for x in record["derived"].get(kind, []) if x["swing_on"] == on]
    if not items:
        return None
    return items[0]["t_s"] - 1.0, items[-1]["t_s"] + items[-1]["window_s"]


def _xy_panels(axes, trace: Trace, t0: float, t1: float, names, title: str) -> None:
    sel = (trace.t_s >= t0) & (trace.t_s <= t1)
    t = trace.t_s[sel]
    swing, _ = _swing_series(trace)
    for k, ax in enumerate(axes[:2]):
        ax.plot(t, trace.load_ref_m[sel, k], "k--", lw=1, label="load desired")
        ax.plot(t, trace.load_m[sel, k], color="tab:red", lw=1.5, label="load")
        for i in range(trace.vehicle_m.shape[0]):
            ax.plot(t, trace.vehicle_m[i, sel, k], color=_VEH[i % 4], lw=1, label=names[i])
        ax.set_ylabel(f"{'xy'[k]} [m]")
        ax.grid(alpha=0.3)
    axes[2].plot(t, swing[sel], color="tab:red", lw=1)
    axes[2].axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
    axes[2].set_ylabel("swing [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)


def figure_free_vs_controlled(path: str, panels: Sequence[tuple[Trace, float, float, str]],
                              names, suptitle: str) -> str:
    """Load and vehicle x, y and the swing over time, one column per (trace, window, title)."""
    plt = _plt()
    fig, axes = plt.subplots(3, len(panels), figsize=(6.5 * len(panels), 8), squeeze=False)
    for j, (trace, t0, t1, title) in enumerate(panels):
        _xy_panels(axes[:, j], trace, t0, t1, names, title)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_circle(path: str, trace: Trace, record: dict, names, suptitle: str) -> str:
    """The circle from above (desired and flown load path, the vehicles) and x, y over time."""
    plt = _plt()
    c = record["derived"]["circles"][0]
    seg = next(s for s in record["segments"] if s["name"] == c["segment"])
    sel = (trace.t_s >= seg["t_start_s"]) & (trace.t_s < seg["t_end_s"])
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(trace.load_ref_m[sel, 0], trace.load_ref_m[sel, 1], "k--", lw=1.2,
            label="load desired")
    ax.plot(trace.load_m[sel, 0], trace.load_m[sel, 1], color="tab:red", lw=1.2,
            label="load flown")
    for i in range(trace.vehicle_m.shape[0]):
        ax.plot(trace.vehicle_m[i, sel, 0], trace.vehicle_m[i, sel, 1], color=_VEH[i % 4],
                lw=0.9, label=names[i])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"from above: RMS error {c['rms_error_m']:.3f} m after the first turn")
    t = trace.t_s[sel]
    for k in range(2):
        a = fig.add_subplot(2, 2, 2 + 2 * k)
        a.plot(t, trace.load_ref_m[sel, k], "k--", lw=1, label="load desired")
        a.plot(t, trace.load_m[sel, k], color="tab:red", lw=1.2, label="load")
        for i in range(trace.vehicle_m.shape[0]):
            a.plot(t, trace.vehicle_m[i, sel, k], color=_VEH[i % 4], lw=0.9, label=names[i])
        a.set_ylabel(f"{'xy'[k]} [m]")
        a.grid(alpha=0.3)
        if k == 1:
            a.set_xlabel("time [s]")
        else:
            a.legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_overlay(path: str, runs: Sequence[tuple[Trace, dict, str, str]], kind: str,
                   suptitle: str) -> str:
    """Swing against time since each poke (kind "pokes") or step ("steps"), free against
    controlled, one line per event."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for trace, record, label, colour in runs:
        swing, _ = _swing_series(trace)
        for k, ev in enumerate(record["derived"].get(kind, [])):
            sel = (trace.t_s >= ev["t_s"]) & (trace.t_s <= ev["t_s"] + ev["window_s"])
            ax.plot(trace.t_s[sel] - ev["t_s"], swing[sel], color=colour, lw=1,
                    alpha=0.85, label=label if k == 0 else None)
    ax.axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
    ax.set_xlabel(f"time since the {'poke' if kind == 'pokes' else 'step'} [s]")
    ax.set_ylabel("swing [deg]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_robustness(path: str, rows: Sequence[dict]) -> str:
    """Heat maps: poke settle, step settle, step peak swing over cable x mass, per vehicle count.
    X = the mission failed or was invalid; ">" = did not settle within the window."""
    plt = _plt()
    ns = sorted({r["vehicles"] for r in rows})
    Ls = sorted({r["cable_m"] for r in rows})
    ms = sorted({r["load_kg"] for r in rows})
    metrics = (("poke", "settle_s", "poke: settle [s]"), ("step", "settle_s", "step: settle [s]"),
               ("step", "peak_swing_deg", "step: peak swing [deg]"))
    fig, axes = plt.subplots(len(ns), 3, figsize=(15, 4.6 * len(ns)), squeeze=False)
    for a, n in enumerate(ns):
        for b, (part, key, title) in enumerate(metrics):
            grid = np.full((len(ms), len(Ls)), np.nan)
            marks = {}
            for r in rows:
                if r["vehicles"] != n:
                    continue
                i, j = ms.index(r["load_kg"]), Ls.index(r["cable_m"])
                x = r[part]
                if r["status"] in ("FAILED", "INVALID") or x is None:
                    marks[(i, j)] = "X"
                    if x is not None:
                        grid[i, j] = _settle_or_window(x) if key == "settle_s" else x[key]
                    continue
                grid[i, j] = _settle_or_window(x) if key == "settle_s" else x[key]
                if key == "settle_s" and x["settle_s"] is None:
                    marks[(i, j)] = ">"
            ax = axes[a, b]
            im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
            fig.colorbar(im, ax=ax)
            for i in range(len(ms)):
                for j in range(len(Ls)):
                    v = grid[i, j]
                    txt = ("" if np.isnan(v) else f"{v:.1f}")
                    if (i, j) in marks:
                        txt = (marks[(i, j)] + txt) if marks[(i, j)] == ">" else "X"
                    ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                            color="red" if (i, j) in marks else "white")
            ax.set_xticks(range(len(Ls)), [f"{x:g}" for x in Ls])
            ax.set_yticks(range(len(ms)), [f"{x:g}" for x in ms])
            ax.set_xlabel("cable length [m]")
            ax.set_ylabel("load mass [kg]")
            ax.set_title(f"{n} vehicle{'s' if n > 1 else ''}, {title}")
    fig.suptitle("Robustness, shipped gains unchanged (X: failed, >: not settled in the window)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


_CFG_COLOURS = {"free": "tab:gray", "zv": "tab:blue", "swing": "tab:red", "zv+swing": "tab:green"}


def figure_shaper(path: str, rows: Sequence[dict], traces: dict) -> str:
    """Step settle, residual swing and poke settle against the cable flown, per config; the swing
    after the step at the nominal and the longest cable."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5))
    cfgs = [c for c, *_ in SHAPER_CONFIGS]
    labels = {c: lab for c, lab, *_ in SHAPER_CONFIGS}
    for ax, (part, key, title) in zip(axes[0], (("step", "settle_s", "step: settle [s]"),
                                                 ("step", "residual_swing_deg",
                                                  "step: swing left after 3 s [deg]"),
                                                 ("poke", "settle_s", "poke in the hold: settle [s]"))):
        for c in cfgs:
            rs = sorted((r for r in rows if r["config"] == c), key=lambda r: r["cable_m"])
            xs = [r["cable_m"] for r in rs]
            ys = [(_settle_or_window(r[part]) if key == "settle_s" else r[part][key])
                  if r[part] else np.nan for r in rs]
            ax.plot(xs, ys, "o-", color=_CFG_COLOURS[c], label=labels[c])
            for r, x, y in zip(rs, xs, ys):
                if r[part] and key == "settle_s" and r[part]["settle_s"] is None:
                    ax.annotate(">", (x, y), color=_CFG_COLOURS[c], fontsize=11)
        nominal = rows[0]["nominal_cable_m"] if rows else 1.0
        ax.axvline(nominal, color="k", lw=0.6, ls=":")
        ax.set_xlabel("cable flown [m] (shaper and mission tuned to the dotted line)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    shown = sorted(traces)[:3]
    for ax, L in zip(axes[1], shown):
        for c in cfgs:
            item = traces[L].get(c)
            if item is None:
                continue
            trace, rec = item
            st = (rec["derived"].get("steps") or [None])[0]
            if st is None:
                continue
            swing, _ = _swing_series(trace)
            sel = (trace.t_s >= st["t_s"] - 0.5) & (trace.t_s <= st["t_s"] + st["window_s"])
            ax.plot(trace.t_s[sel] - st["t_s"], swing[sel], color=_CFG_COLOURS[c], lw=1,
                    label=labels[c])
        ax.axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
        ax.set_title(f"swing after the step, cable flown {L:g} m")
        ax.set_xlabel("time since the step [s]")
        ax.set_ylabel("swing [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[1][len(shown):]:
        ax.axis("off")
    fig.suptitle("ZV input shaper (tuned to the nominal cable) against swing control")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def figure_mocap(path: str, rows: Sequence[dict], sw: Sweeps) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for ax, factor in zip(axes, ("rate_hz", "noise_m", "latency_s")):
        name, unit, k = _FACTOR_UNITS[factor]
        fr = sorted((r for r in rows if r["factor"] == factor), key=lambda r: r["value"])
        xs = [r["value"] * k for r in fr]
        for side, colour, label in (("on", "tab:red", "swing control on"),
                                    ("off", "tab:gray", "free swing")):
            ys = [_settle_or_window(r.get(side)) if r.get(side) else np.nan for r in fr]
            ax.plot(xs, ys, "o-", color=colour, label=label)
            for r, x, y in zip(fr, xs, ys):
                if r.get(side) and r[side]["settle_s"] is None:
                    ax.annotate(">", (x, y), color=colour, fontsize=11)
        for r, x in zip(fr, xs):
            if not r["helps"]:
                ax.axvspan(x - 1e-9, x + 1e-9, color="k")
                ax.plot([x], [_settle_or_window(r.get("on")) or 0], "kx", ms=12, mew=2)
        lo, hi = sw.mocap_range[factor]
        ax.axvspan(lo * k, hi * k, color="tab:green", alpha=0.08, lw=0)
        if factor == "rate_hz":
            ax.set_xscale("log")
            ax.set_xticks(xs, [f"{x:g}" for x in xs])
            ax.minorticks_off()
        ax.set_xlabel(f"{name} [{unit}] (green: the issue's range; x: control stops helping)")
        ax.set_ylabel("settle after a 15 deg poke [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Mocap quality, one vehicle, one factor at a time")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# =============================================================================================
# The whole study
# =============================================================================================


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=1, default=_json_default))


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(type(o))


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=str(MISSIONS_DIR.parent),
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _range_text(xs: Sequence[Optional[float]], spec: str) -> str:
    vals = [x for x in xs if x is not None]
    if not vals:
        return "-"
    return f"{format(min(vals), spec)}-{format(max(vals), spec)}"


def _spread(rows: Sequence[dict], vary: str, fixed: str, at: float) -> Optional[str]:
    """Largest over smallest poke settle while `vary` changes and `fixed` is nearest `at`."""
    if not rows:
        return None
    near = min({r[fixed] for r in rows}, key=lambda x: abs(x - at))
    sel = sorted((r for r in rows if r[fixed] == near and r["poke"] is not None),
                 key=lambda r: r[vary])
    vals = [_settle_or_window(r["poke"]) for r in sel]
    if len(vals) < 2 or min(vals) <= 0:
        return None
    lo, hi = sel[vals.index(min(vals))], sel[vals.index(max(vals))]
    unit = "m" if vary == "cable_m" else "kg"
    return (f"x{max(vals) / min(vals):.1f} over {vary.split('_')[0]} "
            f"{sel[0][vary]:g}-{sel[-1][vary]:g} {unit} at {near:g} "
            f"{'kg' if unit == 'm' else 'm'} ({min(vals):.2f} s at {lo[vary]:g}, "
            f"{max(vals):.2f} s at {hi[vary]:g})")


def robust_summary(rows: Sequence[dict]) -> str:
    lines = []
    for n in sorted({r["vehicles"] for r in rows}):
        rs = [r for r in rows if r["vehicles"] == n]
        by_len = _spread(rs, "cable_m", "load_kg", 0.022)
        by_mass = _spread(rs, "load_kg", "cable_m", 1.0)
        if by_len and by_mass:
            lines.append(f"- {n} vehicle{'s' if n > 1 else ''}, poke settle: {by_len}; "
                         f"{by_mass}.")
        ok = [r for r in rs if r["status"] == "ok"]
        bad = [r for r in rs if r["status"] != "ok"]
        poke = [r["poke"]["settle_s"] for r in ok]
        step = [r["step"]["settle_s"] for r in ok]
        peak = [r["step"]["peak_swing_deg"] for r in ok]
        lines.append(
            f"- {n} vehicle{'s' if n > 1 else ''}: {len(ok)} of {len(rs)} points settle; "
            f"where they do, poke settle {_range_text(poke, '.2f')} s, step settle "
            f"{_range_text(step, '.2f')} s, step peak swing {_range_text(peak, '.1f')} deg."
            + (" Not settled or failed: " + ", ".join(
                f"L {r['cable_m']:g} m / {r['load_kg']:g} kg ({r['status']}"
                + (f": {r['failures'][0]}" if r["failures"] else "") + ")" for r in bad) + "."
               if bad else ""))
    return "\n".join(lines)


def shaper_summary(winners: Sequence[dict], nominal: float) -> str:
    lines = []
    for key, what in (("step_settle", "settle after the step"),
                      ("residual", "swing left 3 s after the step"),
                      ("arrive", "time for the load to reach the goal"),
                      ("poke_settle", "settle after a poke in the hold")):
        zv = [f"{w['cable_m']:g}" for w in winners if w[key] == "ZV shaper"]
        sc = [f"{w['cable_m']:g}" for w in winners if w[key] == "swing control"]
        def where(xs):
            return f"at cable {', '.join(xs)} m" if xs else "nowhere"

        lines.append(f"- {what}: ZV shaper wins {where(zv)}; swing control {where(sc)} "
                     f"(shaper tuned to {nominal:g} m).")
    return "\n".join(lines)


def shaper_frequency_note(rows: Sequence[dict]) -> str:
    """The free swing's frequency measured after the step on the nominal cable, against the
    sqrt(g / L) the shaper is tuned to."""
    from offboard.core.shaper import pendulum_frequency_rad_s

    r = next((r for r in rows if r["config"] == "free" and
              abs(r["cable_m"] - r["nominal_cable_m"]) < 1e-9), None)
    if r is None or r["step"] is None or r["step"].get("swing_frequency_rad_s") is None:
        return ""
    w = r["step"]["swing_frequency_rad_s"]
    w0 = pendulum_frequency_rad_s(r["nominal_cable_m"])
    return (f"The free swing after the step on the {r['nominal_cable_m']:g} m cable was measured "
            f"at {w:.3f} rad/s (`{r['run']}`), against the sqrt(g/L) = {w0:.3f} rad/s the "
            f"shaper is tuned to ({100 * (w / w0 - 1):+.1f} %): the vehicle holding its "
            f"position is not a fixed pivot at the swing's frequency (a free pivot gives "
            f"sqrt(1 + m_L/m_Q)). With mocap noise driving an undamped swing, this sets the "
            f"floor of what the shaper leaves even on the nominal cable.")


def mocap_summary(rows: Sequence[dict], sw: Sweeps) -> str:
    bp = mocap_breakpoints(rows)
    lines = []
    for factor, b in bp.items():
        name = _FACTOR_UNITS[factor][0]
        lo, hi = sw.mocap_range[factor]
        if b["stops_at"] is None:
            lines.append(f"- {name}: swing control helps at every setting tested, up to "
                         f"{factor_value(factor, b['worst_tested'])}.")
        else:
            inside = lo - 1e-12 <= b["stops_at"] <= hi + 1e-12
            lines.append(f"- {name}: swing control stops helping at "
                         f"{factor_value(factor, b['stops_at'])}"
                         + (f" (last helping: {factor_value(factor, b['last_helping'])})"
                            if b["last_helping"] is not None else "")
                         + ("; inside the issue's range." if inside
                            else "; outside the issue's range, which it survives."))
    return "\n".join(lines)


@dataclass
class PaperResult:
    out_dir: Path
    report_path: Path
    figures: list[str]
    runs: int
    wall_s: float
    failed_runs: list[str]


def run_paper(out_dir: str | os.PathLike, quick: bool = False, jobs: int = 1,
              progress: Optional[Callable[[str], None]] = None,
              missions_dir: Path = MISSIONS_DIR,
              paper_results: Optional[Sequence[RunResult]] = None) -> PaperResult:
    """Run everything and write report.md, runs/*.json and the figures to `out_dir`.

    paper_results: the eight paper runs already flown (the real-time path); None = lockstep.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    runs_dir = out / "runs"
    if runs_dir.exists():
        shutil.rmtree(runs_dir)  # every run JSON comes from this invocation
    runs_dir.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.png"):
        old.unlink()
    sw = QUICK if quick else FULL
    keep = (1.0, max(sw.shaper_lengths_m), min(sw.shaper_lengths_m))
    specs = [] if paper_results is not None else paper_specs(missions_dir)
    specs += robust_specs(sw, missions_dir) + shaper_specs(sw, missions_dir, keep) + \
        mocap_specs(sw, missions_dir)
    results = list(paper_results or []) + run_all(specs, jobs=jobs, progress=progress)
    for r in results:
        _write_json(runs_dir / f"{r.spec.run_id}.json", r.record)
    by_group: dict[str, list[RunResult]] = {}
    for r in results:
        by_group.setdefault(r.spec.group, []).append(r)
    paper = {r.spec.run_id: r for r in by_group.get("paper", [])}
    records = {k: r.record for k, r in paper.items()}
    figs = _paper_figures(out, paper) if progress is None else _timed(
        progress, "figures: paper experiments", lambda: _paper_figures(out, paper))
    rob = robust_rows([r.record for r in by_group.get("robust", [])])
    shp = shaper_rows([r.record for r in by_group.get("shaper", [])])
    moc = mocap_rows([r.record for r in by_group.get("mocap", [])])
    traces: dict[float, dict] = {}
    for r in by_group.get("shaper", []):
        if r.trace is not None:
            traces.setdefault(r.spec.labels["cable_m"], {})[r.spec.labels["config"]] = \
                (r.trace, r.record)

    def sweep_figs():
        return [figure_robustness(str(out / "robustness.png"), rob),
                figure_shaper(str(out / "shaper.png"), shp, traces),
                figure_mocap(str(out / "mocap.png"), moc, sw)]

    figs += sweep_figs() if progress is None else _timed(progress, "figures: sweeps", sweep_figs)
    wall = time.perf_counter() - t_start
    text = render_report(records, rob, shp, moc, sw, quick=quick, runs=len(results), jobs=jobs,
                         wall_s=wall, figures=[Path(f).name for f in figs],
                         realtime=paper_results is not None)
    report_path = out / "report.md"
    report_path.write_text(text)
    failed = [r.spec.run_id for r in results if not r.record.get("ok", False)]
    return PaperResult(out, report_path, figs, len(results), wall, failed)


def _timed(progress, what: str, fn):
    t0 = time.perf_counter()
    res = fn()
    progress(f"{what}: {len(res)} PNG ({time.perf_counter() - t0:.1f} s)")
    return res


def _paper_figures(out: Path, paper: dict[str, RunResult]) -> list[str]:
    figs = []

    def names(r):
        return r.record.get("vehicles") or ["Q1", "Q2"]

    for name, r in paper.items():
        rec, tr = r.record, r.trace
        if tr is None or rec.get("invalid") or not len(tr.t_s):
            continue
        path = str(out / f"{name}.png")
        title = f"{name} ({FIGURE_TITLES.get(name, name)})"
        if rec["derived"].get("circles"):
            figs.append(figure_circle(path, tr, rec, names(r), title))
            continue
        kind = "pokes" if rec["derived"].get("pokes") else "steps"
        panels = []
        for on, label in ((False, "swing control off (free)"), (True, "swing control on")):
            w = _windows_of(rec, kind, on)
            if w is not None:
                panels.append((tr, w[0], w[1], label))
        if panels:
            figs.append(figure_free_vs_controlled(path, panels, names(r), title))
    for free, ctrl, kind in (("fig10", "fig11", "pokes"), ("fig12", "fig13", "steps")):
        if free in paper and ctrl in paper and paper[free].trace is not None and \
                paper[ctrl].trace is not None:
            figs.append(figure_overlay(
                str(out / f"{free}_vs_{ctrl}.png"),
                [(paper[free].trace, paper[free].record, f"{free}: free", "tab:gray"),
                 (paper[ctrl].trace, paper[ctrl].record, f"{ctrl}: swing control", "tab:red")],
                kind, f"two vehicles: swing after each {kind[:-1]}, free against controlled"))
    for name in ("fig07", "fig08"):
        r = paper.get(name)
        if r is None or r.trace is None or r.record.get("invalid"):
            continue
        kind = "pokes" if name == "fig07" else "steps"
        figs.append(figure_overlay(
            str(out / f"{name}_overlay.png"),
            [(r.trace, _only(r.record, kind, False), f"{name}: free", "tab:gray"),
             (r.trace, _only(r.record, kind, True), f"{name}: swing control", "tab:red")],
            kind, f"one vehicle: swing after each {kind[:-1]}, free against controlled"))
    return figs


def _only(record: dict, kind: str, on: bool) -> dict:
    d = dict(record["derived"])
    d[kind] = [x for x in d.get(kind, []) if x["swing_on"] == on]
    return {**record, "derived": d}


def render_report(records: dict[str, dict], rob: list, shp: list, moc: list, sw: Sweeps, *,
                  quick: bool, runs: int, jobs: int, wall_s: float, figures: Sequence[str],
                  realtime: bool = False) -> str:
    main, _ = main_table(records)
    winners = shaper_winners(shp)
    nominal = shp[0]["nominal_cable_m"] if shp else float("nan")
    mode = ("real time through the MAVLink plant (`offboard fly --sitl`) for the paper's "
            "missions, lockstep for the sweeps") if realtime else "lockstep simulation"
    failed = [name for name, rec in records.items() if not rec.get("ok", False)]
    parts = [
        "# The paper's experiments, measured",
        "",
        f"Generated by `offboard paper{' --quick' if quick else ''}` "
        f"({time.strftime('%Y-%m-%d %H:%M:%S')}, commit {_git_commit()}): {runs} runs, "
        f"{mode}, {jobs} job(s), {wall_s:.0f} s wall.",
        "Every measured number below is read from `runs/<run>.json` written by this same "
        "invocation (the `offboard sim --report` JSON plus `spec` and `derived`); the paper's "
        "figures are quoted from FACTS.md section 1.",
        "",
        "## The paper's experiments (Figs. 7-14)",
        "",
        "Settle: until the swing stays under 1 deg, from each poke (to the next poke or "
        "switch) or each step command (to the end of its hold or the next switch), mean over "
        "the events; `≥` = still swinging at the end of a window, counted as the window's "
        "length (a lower bound). Peak swing: largest over those windows (circles: after the "
        "first turn). Ratio: settle over the middle of the paper's range (or over its bound, "
        "where the paper says \"more than\"); for circles the radius flown over the paper's "
        "1 m; for the load share q1's share over 1/2.",
        "",
        main,
        "",
    ]
    if failed:
        parts += [f"Runs that failed a mission check: {', '.join(failed)} (see their JSON).", ""]
    parts += ["Circles in detail (after the first turn; theory: steady circle, eqs. 18-23 "
              "corrected, for the cable geometry of the mission):", "", circle_table(records), ""]
    parts += ["Figures: " + ", ".join(f"[{f}]({f})" for f in figures
                                      if f.startswith("fig")), ""]
    for f in figures:
        if f.startswith("fig"):
            parts.append(f"![{f}]({f})")
    parts += [
        "",
        "## Beyond the paper",
        "",
        "### Robustness to cable length and load mass",
        "",
        f"The paper expects its model-free approach to change little with cable length and "
        f"load mass. Grid: cable {', '.join(f'{x:g}' for x in sw.lengths_m)} m x load "
        f"{', '.join(f'{x:g}' for x in sw.masses_kg)} kg, one vehicle (fig08's vehicles, gains "
        f"and limits) and two (fig13's), gains unchanged. Each run starts hovering at (1, 1, 1) "
        f"m with swing control on: a poke sized for a 15 deg swing, "
        f"{sw.robust_poke_window_s:g} s to settle, then the paper's step to (-1, -1, 1) m and "
        f"{sw.robust_step_window_s:g} s of hold. FAILED: a mission check failed (crash, swing "
        f"over the limit, slack cable); INVALID: the mission validator rejects the variant; "
        f"no settle: still swinging at the end of a window.",
        "",
        robust_summary(rob),
        "",
        robust_table(rob),
        "",
        "![robustness](robustness.png)",
        "",
        "### A ZV input shaper against swing control",
        "",
        f"The alternative the paper argues against: the step reference convolved with two "
        f"impulses half a pendulum period apart (`offboard/core/shaper.py`), tuned to the mission's "
        f"{nominal:g} m cable, swing control off. The mission (controller and shaper) believes "
        f"{nominal:g} m while the cable flown varies; one vehicle (fig08's). Each run: the "
        f"step (1, 1) -> (-1, -1) m at 1.5 m height with {sw.shaper_window_s:g} s of hold, then "
        f"a poke (15 deg on the nominal cable) while holding. Lower wins; `≥` = not settled in "
        f"the window.",
        "",
        shaper_summary(winners, nominal),
        "",
        shaper_frequency_note(shp),
        "",
        "Each cell: the winner, then (ZV shaper vs swing control); settle and times in s, "
        "swing in deg.",
        "",
        shaper_winner_table(winners),
        "",
        shaper_table(shp),
        "",
        "![shaper](shaper.png)",
        "",
        "### Mocap quality",
        "",
        "One factor at a time around fig07's mocap (the other two at the mission's values), "
        "one vehicle holding, a poke sized for 15 deg, swing control on and off. The issue's "
        "ranges (rate 20-200 Hz, noise 0-5 mm, latency 0-60 ms) are extended where needed to "
        "find where swing control stops helping: the first setting, going from the best to "
        "the worst, where the controlled swing no longer settles faster than the free one "
        f"({sw.mocap_window_s:g} s window).",
        "",
        mocap_summary(moc, sw),
        "",
        mocap_table(moc, sw),
        "",
        "![mocap](mocap.png)",
        "",
    ]
    return "\n".join(parts)


# =============================================================================================
# Real time (through `offboard fly --sitl`)
# =============================================================================================


def realtime_support() -> tuple[bool, str]:
    """Whether this build can fly through `offboard fly --sitl` (the flight app and the plant
    import). Checked without the CLI, which sits above the studies."""
    try:
        import offboard.flight.app  # noqa: F401
        import sitl_plant.server  # noqa: F401
    except ImportError as exc:
        return False, (f"--realtime needs `offboard fly --sitl`, which cannot start here "
                       f"({exc}); run without --realtime for the lockstep simulation")
    return True, ""


def fly_realtime(out_dir: Path, missions_dir: Path = MISSIONS_DIR,
                 progress: Optional[Callable[[str], None]] = None,
                 names: Sequence[str] = PAPER_MISSIONS) -> list[RunResult]:
    """Fly the paper's missions one after the other with `offboard fly MISSION --sitl --plain
    --log LOG` (the plant writes its truth to LOG.truth.mcap), then rebuild each report and its
    trace from the flight log and the plant's truth, as `offboard fly --report` does."""
    from offboard.analysis.logtrace import load_log
    from offboard.mission.loader import load_mission

    logs = Path(out_dir) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.perf_counter()
    specs = [s for s in paper_specs(missions_dir) if s.run_id in names]
    for k, spec in enumerate(specs, 1):
        log = logs / f"{spec.run_id}.mcap"
        truth = Path(str(log) + ".truth.mcap")
        for stale in (log, truth):
            if stale.exists():
                stale.unlink()
        w0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "offboard.cli", "fly", spec.mission_path,
                               "--sitl", "--plain", "--log", str(log)],
                              stdin=subprocess.DEVNULL, capture_output=True, text=True)
        wall = time.perf_counter() - w0
        mission = load_mission(spec.mission_path)
        spec_out = {"run": spec.run_id, "group": "paper", "labels": dict(spec.labels),
                    "mission_file": spec.mission_path, "mode": "realtime", "log": str(log),
                    "truth_log": str(truth), "fly_exit_code": proc.returncode}
        if not log.exists():
            record = {"mission": mission.name, "ok": False, "segments": [], "disturbances": [],
                      "failures": [f"offboard fly exited {proc.returncode} without a log: "
                                   f"{proc.stderr[-400:]}"],
                      "spec": spec_out, "derived": {"pokes": [], "steps": [], "circles": [],
                                                    "summary": {}}}
            r = RunResult(spec, record, None, wall)
        else:
            contents = load_log(str(log), truth_path=str(truth) if truth.exists() else None)
            failures = [f"t={e['t_s']:.2f}s: {e['text']}" for e in contents.events
                        if e.get("kind") in ("failure", "failsafe")]
            if proc.returncode != 0 and not failures:
                failures.append(f"offboard fly exited {proc.returncode}: {proc.stderr[-300:]}")
            record = build_report(mission.name, mission.vehicle_names, contents.trace,
                                  contents.events, contents.disturbances, failures,
                                  contents.t_end_s, wall)
            record["source"] = contents.source
            record["spec"] = spec_out
            record["derived"] = derive(record, contents.trace, mission)
            r = RunResult(spec, record, contents.trace, wall)
        results.append(r)
        if progress is not None:
            progress(f"[{k}/{len(specs)}] {spec.run_id} (real time): {_run_summary(r)} "
                     f"({r.wall_s:.1f} s, elapsed {time.perf_counter() - t0:.1f} s)")
    return results
