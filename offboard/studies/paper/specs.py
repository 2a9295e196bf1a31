"""The sweeps' missions: plain YAML data derived from the paper's missions, validated in the
worker."""

from __future__ import annotations

import math

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

from offboard.studies.paper.claims import MISSIONS_DIR, PAPER_MISSIONS
from offboard.studies.runs import RunSpec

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


def _geofence_for(base: dict, top_z_m: float, half_xy_m: float = 0.0) -> dict:
    """The base mission's geofence, its ceiling raised to top_z_m and its sides pushed out to
    at least half_xy_m from the origin."""
    fence = _resolved(base).control.geofence
    lo, hi = list(fence.min_m), list(fence.max_m)
    hi[2] = max(hi[2], top_z_m)
    for k in (0, 1):
        lo[k], hi[k] = min(lo[k], -half_xy_m), max(hi[k], half_xy_m)
    return {"min_m": lo, "max_m": hi}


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
    # the ranges; values outside them extend the sweep to find where control stops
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
                # room for the formation: the vehicles ride L above the load (1.5 m over
                # them) and, two or more, L sin(30 deg) beside it (1 m beyond them); the base
                # fence (+-2.5 m, 3 m) left 2 m cables 0.5 m from a side and 0.8 m below the
                # ceiling, and the study failed there on the fence, not on the swing
                half = float((base.get("load") or {}).get("formation_half_angle_deg", 30.0))
                side = 1.0 + (L * math.sin(math.radians(half)) if n > 1 else 0.0) + 1.0
                data = _variant(base, run, tasks, sim,
                                load={"mass_kg": m, "cable_lengths_m": [L] * n},
                                control={"geofence": _geofence_for(base, 1.0 + L + 1.5, side)})
                specs.append(RunSpec(run, "robust", mission_data=data,
                                     labels={"vehicles": n, "cable_m": L, "load_kg": m}))
    return specs


TUNED_DIR = MISSIONS_DIR / "tuned"


def tuned_spec(run_id: str, group: str, data: dict, labels: dict,
               tuned_dir: Path = TUNED_DIR) -> Optional[RunSpec]:
    """Run `run_id` again as `<run_id>-tuned` with the gains `offboard tune` found for it
    (`tuned_dir/<run_id>.yaml`, a gains file: `gains:` and `control:` laid over the mission
    data); None if there is no such file."""
    import yaml

    from offboard.mission.gains_file import lay_gains

    path = Path(tuned_dir) / f"{run_id}.yaml"
    if not path.exists():
        return None
    gains = yaml.safe_load(path.read_text()) or {}
    return RunSpec(f"{run_id}-tuned", group, mission_data=lay_gains(copy.deepcopy(data), gains),
                   labels=dict(labels, gains_file=str(path)))


def tuned_robust_specs(robust: Sequence[RunSpec], tuned_dir: Path = TUNED_DIR) -> list[RunSpec]:
    """The robustness runs again with the gains tuned for that grid point (`tuned_spec`);
    grid points without a file are not repeated."""
    specs = (tuned_spec(s.run_id, "robust-tuned", s.mission_data, s.labels, tuned_dir)
             for s in robust)
    return [s for s in specs if s is not None]


def tuned_paper_specs(missions_dir: Path = MISSIONS_DIR, tuned_dir: Path = TUNED_DIR
                      ) -> list[RunSpec]:
    """The paper's missions again with the gains tuned for the paper's rig (`tuned_spec`,
    `tuned_dir/<figNN>.yaml`); missions without a file are not repeated."""
    specs = (tuned_spec(name, "paper-tuned", mission_data(name, missions_dir),
                        {"figure": name}, tuned_dir) for name in PAPER_MISSIONS)
    return [s for s in specs if s is not None]


def designed_spec(spec: RunSpec, group: str) -> RunSpec:
    """`spec` again as `<run_id>-designed` with `gains: auto` (designed from its rig)."""
    data = dict(copy.deepcopy(spec.mission_data), gains="auto")
    return RunSpec(f"{spec.run_id}-designed", group, mission_data=data,
                   labels=dict(spec.labels, gains="auto"))


def designed_robust_specs(robust: Sequence[RunSpec]) -> list[RunSpec]:
    """The robustness runs again with `gains: auto`."""
    return [designed_spec(s, "robust-designed") for s in robust]


def designed_paper_specs(missions_dir: Path = MISSIONS_DIR) -> list[RunSpec]:
    """The paper's missions with a controlled settle claim again with `gains: auto` (the paper's
    rig's designed gains)."""
    from offboard.studies.paper.claims import CLAIMS

    names = [n for n in PAPER_MISSIONS
             if any(c.figure == n and c.kind == "settle" and c.group.endswith("_controlled")
                    for c in CLAIMS)]
    return [designed_spec(RunSpec(n, "paper", mission_data=mission_data(n, missions_dir),
                                  labels={"figure": n}), "paper-designed") for n in names]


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
