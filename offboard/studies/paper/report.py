"""The whole study: run everything, write runs/*.json, the figures and report.md."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from offboard.studies.paper.claims import FIGURE_TITLES, MISSIONS_DIR
from offboard.studies.paper.figures import (
    figure_circle,
    figure_free_vs_controlled,
    figure_mocap,
    figure_overlay,
    figure_robustness,
    figure_shaper,
    windows_of,
)
from offboard.studies.paper.specs import (
    FULL,
    QUICK,
    Sweeps,
    mocap_specs,
    paper_specs,
    robust_specs,
    shaper_specs,
    designed_paper_specs,
    designed_robust_specs,
    tuned_paper_specs,
    tuned_robust_specs,
)
from offboard.studies.paper.tables import (
    FACTOR_UNITS,
    circle_table,
    factor_value,
    main_table,
    mocap_breakpoints,
    mocap_rows,
    mocap_table,
    designed_table,
    robust_rows,
    robust_table,
    tuned_paper_table,
    settle_or_window,
    shaper_rows,
    shaper_table,
    shaper_winner_table,
    shaper_winners,
)
from offboard.studies.runs import RunResult, run_all
from offboard.studies.sweep import executor_for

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
    vals = [settle_or_window(r["poke"]) for r in sel]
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


def tuned_text(rows: Sequence[dict]) -> str:
    """How many grid points have tuned gains, and where tuned is slower than shipped."""
    tuned = [r for r in rows if r.get("tuned")]
    if not tuned:
        return "no grid point of this sweep has tuned gains."
    worse = []
    for r in tuned:
        for key in ("poke", "step"):
            a, b = settle_or_window(r[key]), settle_or_window(r["tuned"][key])
            if a is not None and b is not None and b > a + 0.02:
                worse.append(f"{key} at {r['vehicles']} x L {r['cable_m']:g} m / "
                             f"{r['load_kg']:g} kg ({b:.2f} s against {a:.2f} s)")
    return (f"{len(tuned)} of {len(rows)} grid points have them; tuned settles slower than "
            f"the shipped gains: " + ("; ".join(worse) if worse else "nowhere") + ".")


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
        name = FACTOR_UNITS[factor][0]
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
              paper_results: Optional[Sequence[RunResult]] = None,
              cluster: Optional[str] = None, tuned_dir: Optional[Path] = None) -> PaperResult:
    """Run everything and write report.md, runs/*.json and the figures to `out_dir`.

    paper_results: the eight paper runs already flown (the real-time path); None = lockstep.
    cluster: a Dask scheduler's address: the lockstep runs go to its workers instead of a
    local pool of `jobs`. tuned_dir: where the tuned gains per grid point are (default
    missions/tuned/ beside the missions).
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
    robust = robust_specs(sw, missions_dir)
    tuned_dir = tuned_dir or Path(missions_dir) / "tuned"
    specs += tuned_paper_specs(missions_dir, tuned_dir)
    if not quick:   # the paper's missions with gains: auto; --quick keeps to its grid
        specs += designed_paper_specs(missions_dir)
    specs += robust + tuned_robust_specs(robust, tuned_dir) + designed_robust_specs(robust) + \
        shaper_specs(sw, missions_dir, keep) + mocap_specs(sw, missions_dir)
    if cluster:
        with executor_for(jobs, cluster) as ex:
            flown = run_all(specs, progress=progress, executor=ex)
    else:
        flown = run_all(specs, jobs=jobs, progress=progress)
    results = list(paper_results or []) + flown
    for r in results:
        _write_json(runs_dir / f"{r.spec.run_id}.json", r.record)
    by_group: dict[str, list[RunResult]] = {}
    for r in results:
        by_group.setdefault(r.spec.group, []).append(r)
    paper = {r.spec.run_id: r for r in by_group.get("paper", [])}
    records = {k: r.record for k, r in paper.items()}
    tuned_records = {r.spec.labels["figure"]: r.record for r in by_group.get("paper-tuned", [])}
    designed_records = {r.spec.labels["figure"]: r.record
                        for r in by_group.get("paper-designed", [])}
    figs = _paper_figures(out, paper) if progress is None else _timed(
        progress, "figures: paper experiments", lambda: _paper_figures(out, paper))
    rob = robust_rows([r.record for r in by_group.get("robust", [])],
                      [r.record for r in by_group.get("robust-tuned", [])],
                      [r.record for r in by_group.get("robust-designed", [])])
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
                         realtime=paper_results is not None, tuned_records=tuned_records,
                         designed_records=designed_records)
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
            w = windows_of(rec, kind, on)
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
                  realtime: bool = False, tuned_records: Optional[dict] = None,
                  designed_records: Optional[dict] = None) -> str:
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
    if tuned_records:
        tuned_md, _ = tuned_paper_table(records, tuned_records)
        parts += ["The paper's rig with tuned gains: the same missions flown (lockstep) with "
                  "the gains `offboard tune` found for them (`missions/tuned/<figNN>.yaml`, its "
                  "header says how), beside the shipped gains above.", "", tuned_md, ""]
    if designed_records:
        designed_md, _ = tuned_paper_table(records, designed_records, "Designed", "designed")
        parts += ["The paper's rig with designed gains: the missions with a controlled settle "
                  "claim flown with `gains: auto` (designed from the rig, docs/tuning.md), "
                  "beside the shipped gains above.", "", designed_md, ""]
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
        f"no settle: still swinging at the end of a window. Tuned: the same run with the gains "
        f"`offboard tune` found for that grid point (`missions/tuned/<run>.yaml`, its header "
        f"says how); {tuned_text(rob)}",
        "",
        robust_summary(rob),
        "",
        robust_table(rob),
        "",
        "Designed: the same runs with `gains: auto` (designed from each point's rig, "
        "docs/tuning.md), beside the shipped and the tuned gains:",
        "",
        designed_table(rob),
        "",
        "![robustness](robustness.png)",
        "",
        "### A ZV input shaper against swing control",
        "",
        f"The alternative the paper argues against: the step reference convolved with two "
        f"impulses half a pendulum period apart (`offboard/core/shaper.py`), tuned to the "
        f"mission's {nominal:g} m cable, swing control off. The mission (controller and "
        f"shaper) believes {nominal:g} m while the cable flown varies; one vehicle (fig08's). "
        f"Each run: the step (1, 1) -> (-1, -1) m at 1.5 m height with {sw.shaper_window_s:g} s of hold, then "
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
