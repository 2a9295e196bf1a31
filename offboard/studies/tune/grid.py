"""The project's robustness grid as tuning missions, and the tuned gains shipped for it.

The grid (issue 10): cable length 0.5 / 2 m x load mass 0.01 / 0.2 kg, one and two vehicles;
each point is the robustness study's mission (`offboard paper`: a 15 deg poke while holding,
then the paper's step (1, 1) -> (-1, -1) m, swing control on, hovering start; vehicles, gains,
control and mocap of fig08 / fig13) with windows of `scenarios.window_s` (four pendulum
periods, 4-10 s; the step's 3 s longer, so the shipped gains' arrival falls inside it) instead
of the study's 14 / 16 s, so hundreds of trials stay affordable.

`missions/tuned/<run>.yaml` holds the gains `offboard tune` found for grid point <run> (a
gains.yaml, its header says how it was made); `offboard paper` flies them beside the shipped
gains in its robustness table.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Optional

import yaml

from offboard.studies.tune import SAMPLERS
from offboard.studies.tune.draws import pendulum_period_s
from offboard.studies.tune.scenarios import window_s

LENGTHS_M = (0.5, 2.0)
MASSES_KG = (0.01, 0.2)
TUNED_DIR = Path(__file__).resolve().parents[3] / "missions" / "tuned"


def grid_points() -> list[tuple[int, float, float]]:
    return [(n, L, m) for n in (1, 2) for L in LENGTHS_M for m in MASSES_KG]


def run_id(n: int, L: float, m: float) -> str:
    def f(x: float) -> str:
        return f"{x:g}".replace(".", "p")

    return f"robust-n{n}-L{f(L)}-m{f(m)}"


def grid_mission(n: int, L: float, m: float, extra_latency_s: float = 0.0) -> dict:
    """Grid point (n, L, m) as a tuning mission (plain data). extra_latency_s: that much more
    simulated mocap latency than the mission's."""
    from offboard.studies import paper

    w = window_s(pendulum_period_s(L))
    sw = replace(paper.QUICK, lengths_m=(L,), masses_kg=(m,), robust_poke_window_s=w,
                 robust_step_window_s=w + 3.0)
    spec = next(s for s in paper.robust_specs(sw) if s.labels["vehicles"] == n)
    data = spec.mission_data
    if extra_latency_s:
        data = dict(with_extra_latency(data, extra_latency_s),
                    name=f"{data['name']}{latency_suffix(extra_latency_s)}")
    return data


def latency_suffix(extra_latency_s: float) -> str:
    """What a grid run's name gets for extra latency: "-lat30ms" ("" for none)."""
    return f"-lat{round(1000 * extra_latency_s)}ms" if extra_latency_s else ""


def with_extra_latency(data: dict, extra_latency_s: float) -> dict:
    """The mission (plain data) with that much more simulated mocap latency (s; 0: the
    mission itself)."""
    if not extra_latency_s:
        return data
    sim = dict(data.get("sim") or {})
    mocap = dict(sim.get("mocap") or {})
    mocap["latency_s"] = float(mocap.get("latency_s", 0.01)) + extra_latency_s
    sim["mocap"] = mocap
    return dict(data, sim=sim)


def write_grid_mission(path: str | Path, n: int, L: float, m: float,
                       extra_latency_s: float = 0.0) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    data = grid_mission(n, L, m, extra_latency_s)
    p.write_text(f"# robustness grid point n={n} L={L:g} m m_L={m:g} kg, tuning windows "
                 f"(offboard.studies.tune.grid)\n" + yaml.safe_dump(data, sort_keys=False))
    return p


def tune_grid(out_root: str | Path, budget: int, draws: int, jobs: int,
              points: Optional[list] = None, extra_latency_s: float = 0.0,
              write_tuned: bool = False, progress=None, sampler: str = "tpe") -> list[dict]:
    """`offboard tune` on every grid point (or `points`): DIR/<run>/ per point; with
    write_tuned, the gains go to missions/tuned/<run>.yaml too. Returns one summary per point."""
    from offboard.studies.tune.run import TuneOptions, run_tune

    out = []
    for n, L, m in points or grid_points():
        run = run_id(n, L, m) + latency_suffix(extra_latency_s)
        folder = Path(out_root) / run
        mission = write_grid_mission(folder / "mission.yaml", n, L, m, extra_latency_s)
        res = run_tune(TuneOptions(str(mission), out_dir=str(folder), budget=budget, jobs=jobs,
                                   search_draws=draws, sampler=sampler), progress=progress)
        if write_tuned and res.tuned:
            TUNED_DIR.mkdir(parents=True, exist_ok=True)
            text = res.gains_path.read_text()
            (TUNED_DIR / f"{run}.yaml").write_text(
                f"# robustness grid point {run}: offboard tune --budget {budget} --draws "
                f"{draws} (offboard.studies.tune.grid)\n" + text)
        out.append({"run": run, "tuned": res.tuned, "values": res.values,
                    "held_out": res.held_out, "search_s": res.search_wall_s})
    return out


def check_specs(points: Optional[list] = None, extra_latency_s: float = 0.0,
                folder: Path = TUNED_DIR) -> list:
    """The robustness study's runs of `points` (full windows, as `offboard paper` flies them)
    with the shipped gains and with the tuned ones of `folder` where a point has them; with
    extra_latency_s, that much more mocap latency and the gains tuned for it
    (`<run>-lat<ms>ms.yaml`)."""
    from offboard.studies import paper
    from offboard.studies.paper.specs import tuned_spec
    from offboard.studies.runs import RunSpec

    specs = []
    for n, L, m in points or grid_points():
        sw = replace(paper.FULL, lengths_m=(L,), masses_kg=(m,))
        spec = next(s for s in paper.robust_specs(sw) if s.labels["vehicles"] == n)
        suffix = latency_suffix(extra_latency_s)
        data = with_extra_latency(spec.mission_data, extra_latency_s)
        specs.append(RunSpec(spec.run_id + suffix, "default", mission_data=data,
                             labels=dict(spec.labels)))
        tuned = tuned_spec(spec.run_id + suffix, "tuned", data, spec.labels, folder)
        if tuned is not None:
            specs.append(tuned)
    return specs


def _settle_T(x: Optional[dict], t_pend: float) -> Optional[float]:
    if x is None or x.get("settle_s") is None:
        return None
    return float(x["settle_s"]) / t_pend


def check_rows(results) -> list[dict]:
    """One row per grid point from `check_specs`' results (RunResult): settle times over the
    pendulum period, default and tuned, and the targets met. Settle as `offboard sim` and the
    tuner measure it (`runs.derive`: swing against the load's steady trail)."""
    from offboard.studies.tune.evaluate import POKE_TARGET_T, STEP_TARGET_T

    rows: dict[tuple, dict] = {}
    for r in results:
        lab = r.spec.labels
        key = (lab["vehicles"], lab["cable_m"], lab["load_kg"])
        t_pend = pendulum_period_s(float(lab["cable_m"]))
        d = r.record.get("derived", {})
        first = lambda dd, k: (dd.get(k) or [None])[0]  # noqa: E731
        row = rows.setdefault(key, {"run": r.spec.run_id, "t_pend_s": t_pend})
        row[r.spec.group] = {"ok": bool(r.record.get("ok")),
                             "failures": list(r.record.get("failures", [])),
                             "poke_T": _settle_T(first(d, "pokes"), t_pend),
                             "step_T": _settle_T(first(d, "steps"), t_pend),
                             "arrive_s": (first(d, "steps") or {}).get("arrive_s")}
    out = []
    for key, row in rows.items():
        for g in ("default", "tuned"):
            x = row.get(g)
            if x is not None:
                x["poke_ok"] = x["poke_T"] is not None and x["poke_T"] <= POKE_TARGET_T
                x["step_ok"] = x["step_T"] is not None and x["step_T"] <= STEP_TARGET_T
        out.append(dict(row, vehicles=key[0], cable_m=key[1], load_kg=key[2]))
    return out


def check_table(rows: list[dict], poke_target_T: Optional[float] = None) -> str:
    """Plain text: per point, default and tuned poke / step settle in T_pend, the step's
    arrival (the load within 10 cm of the goal for good, s: a step can settle its swing while
    the load still creeps towards the goal), and status."""
    from offboard.studies.tune.evaluate import POKE_TARGET_T, STEP_TARGET_T

    pt = POKE_TARGET_T if poke_target_T is None else poke_target_T

    def f(x):
        if x is None:
            return "    -"
        return ("never" if x.get("poke_T") is None else f"{x['poke_T']:5.2f}") + " / " + \
            ("never" if x.get("step_T") is None else f"{x['step_T']:5.2f}") + \
            ("" if x["ok"] else " FAILED")

    def arrive(x):
        if x is None:
            return "-"
        return "never" if x.get("arrive_s") is None else f"{x['arrive_s']:.2f}"

    lines = [f"{'point':<28} {'T_pend':>6}  {'default poke / step [T]':<24} "
             f"{'tuned poke / step [T]':<24} {'arrival [s]':<14} targets (poke <= {pt:g} T, "
             f"step <= {STEP_TARGET_T:g} T)"]
    for r in rows:
        t = r.get("tuned")
        if t is None:
            verdict = "no tuned gains"
        else:
            poke_ok = t["poke_T"] is not None and t["poke_T"] <= pt
            verdict = "PASS" if (t["ok"] and poke_ok and (t["step_ok"] or poke_target_T)) \
                else "MISS"
        both = f"{arrive(r.get('default'))} / {arrive(t)}"
        lines.append(f"{r['run']:<28} {r['t_pend_s']:6.2f}  {f(r.get('default')):<24} "
                     f"{f(t):<24} {both:<14} {verdict}")
    lines.append("settle: swing under 1 deg for good, against the load's steady trail (as "
                 "offboard sim measures it; the tuner's search asks for 0.9 deg), over "
                 "T_pend = 2 pi sqrt(L/g); "
                 "arrival: default / tuned, the load within 10 cm of the goal for good")
    return "\n".join(lines)


def main(argv=None) -> int:
    """python -m offboard.studies.tune.grid [--budget N] [--draws D] [--jobs K] [--out DIR]
    [--points n,L,m ...] [--extra-latency-ms MS] [--write-tuned]"""
    import argparse
    import os
    import sys

    ap = argparse.ArgumentParser(prog="python -m offboard.studies.tune.grid",
                                 description="Tune the robustness grid's points.")
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--draws", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default="out/tune-grid")
    ap.add_argument("--points", nargs="*", help="n,L,m (default: all eight)")
    ap.add_argument("--extra-latency-ms", type=float, default=0.0)
    ap.add_argument("--sampler", choices=SAMPLERS, default="tpe")
    ap.add_argument("--write-tuned", action="store_true",
                    help="write the tuned gains to missions/tuned/<run>.yaml")
    ap.add_argument("--check", action="store_true",
                    help="tune nothing: fly the robustness runs (full windows) with the shipped "
                         "and the tuned gains of missions/tuned/ and print the targets met")
    args = ap.parse_args(argv)
    points = None
    if args.points:
        points = [(int(a), float(b), float(c)) for a, b, c in
                  (p.split(",") for p in args.points)]
    if args.check:
        from offboard.studies.runs import execute
        from offboard.studies.sweep import executor_for, run_sweep

        lat = args.extra_latency_ms / 1000.0
        with executor_for(args.jobs, None) as ex:
            results = run_sweep(check_specs(points, lat), execute, ex)
        print(check_table(check_rows(results), 1.5 if lat else None))
        return 0
    for s in tune_grid(args.out, args.budget, args.draws, args.jobs, points,
                       args.extra_latency_ms / 1000.0, args.write_tuned,
                       progress=lambda line: print(line, file=sys.stderr, flush=True),
                       sampler=args.sampler):
        h = s["held_out"] or {}
        print(f"{s['run']}: tuned={s['tuned']} held-out score default "
              f"{h.get('default_score', float('nan')):.3f} tuned "
              f"{h.get('tuned_score', float('nan')):.3f} search {s['search_s']:.0f} s",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
