"""`offboard tune MISSION`: search, held-out check, gains.yaml, report.md, figures (the edge).

`run_tune(TuneOptions)` does it all and returns a `TuneResult`; the CLI only parses flags.
DIR/gains.yaml is rewritten whenever the search finds a better candidate, so Ctrl-C (a
KeyboardInterrupt here) leaves the best so far on disk; the report then says the search was
stopped, and `--study` resumes it.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from offboard.studies.tune import DRAW_TARGET_FACTOR, VALIDATION_DRAWS
from offboard.studies.tune import report as rep
from offboard.studies.tune import space
from offboard.studies.tune.draws import held_out_draws, search_draws, validation_draws
from offboard.studies.tune.evaluate import FAILED_SCORE, NOT_WORSE_TOLERANCE
from offboard.studies.tune.scenarios import scenarios_for
from offboard.studies.tune.search import (Setup, best_trial, complete_trials, fly_candidates,
                                          finalists, make_study, optimise, passed_over)


@dataclass
class TuneOptions:
    mission_path: str
    out_dir: str = "out/tune"
    budget: int = 200
    jobs: int = field(default_factory=lambda: os.cpu_count() or 1)
    cluster: Optional[str] = None
    seed: int = 0
    study: Optional[str] = None     # an Optuna storage URL: resume the study stored there
    verify: bool = False
    search_draws: int = 6
    held_out_draws: int = 12
    validation_draws: int = VALIDATION_DRAWS  # the search's FINALISTS best flown on these; 0: none
    quantile: float = 1.0
    rig_path: Optional[str] = None  # --rig RIG.yaml: offboard identify's estimates as sim.truth
    sampler: str = "auto"           # one of offboard.studies.tune.SAMPLERS, or "auto"
    draw_factor: float = DRAW_TARGET_FACTOR  # --draw-factor: a draw against this times the targets
    start_paths: tuple = ()         # --start FILE...: gains files flown first, after the mission's


@dataclass
class TuneResult:
    out_dir: Path
    gains_path: Path
    report_path: Path
    values: dict               # what gains.yaml holds
    tuned: bool                # False: no candidate beat or matched... the mission's gains kept
    interrupted: bool
    trials_here: int
    trials_total: int
    search_wall_s: float
    figures: list[str]
    held_out: Optional[dict] = None
    verify: Optional[dict] = None


def _mission_data(path: str) -> dict:
    from offboard.mission.yaml_lines import load_located

    return load_located(Path(path).read_text()).data


def _with_rig_checked(data: dict, rig_path: str, mission, say) -> dict:
    """The mission data flown on the rig file's values (sim.truth)."""
    from offboard.mission.rig import differences, mission_with_rig

    out, _validated, rig = mission_with_rig(data, rig_path)  # MissionError: the CLI exits 2
    say(f"flying the rig of {rig_path} (sim.truth); the controller keeps the mission's values")
    for line in differences(mission, rig):
        say(f"  {line} (paste it into the mission for the controller to use it)")
    return out


def _with_start(data: dict, path: str):
    """The mission (validated) with the gains file at `path` laid over it: a --start candidate.
    MissionError names the file, line and field, as `offboard sim --gains` does."""
    from offboard.mission.gains_file import read_gains_file, with_gains

    overrides, located = read_gains_file(path)
    return with_gains(data, overrides, gains_file=path, gains_located=located)


def sampler_for(requested: str, gains_auto: bool) -> str:
    """--sampler auto: CMA-ES in small steps from a mission on `gains: auto` (the designed gains
    are near the best the simulator flies: 60 TPE trials from them on the issue-26 rig found
    nothing better, 60 CMA-ES trials did), TPE's wider look from any other mission's gains."""
    if requested != "auto":
        return requested
    return "cmaes" if gains_auto else "tpe"


def _designed_values(data: dict) -> dict:
    """The search point of the mission with `gains: auto` (its rig's designed gains)."""
    from offboard.mission.loader import Mission

    return space.mission_values(Mission.model_validate(dict(data, gains="auto")))


NEIGHBOURS = (  # (label, moves): flown right after the designed gains;
    # a move is (parameter, "x" factor or "=" value)
    ("kd_load x1.3", (("kd_load", "x", 1.3),)), ("kd_load x0.75", (("kd_load", "x", 0.75),)),
    ("kp_load x2", (("kp_load", "x", 2.0),)), ("kp x1.25", (("kp_xy", "x", 1.25),)),
    ("kd x0.8", (("kd_xy", "x", 0.8),)), ("lead x1.5", (("feedforward_lead_s", "x", 1.5),)),
    # what the design does not choose (gain_design: its model has the pull feedback's effect
    # wrong, so it leaves it at 0; ki a fixed share of kp; the offset estimate the schema's).
    # Measured on the issue-26 rigs, held-out scores against the designed gains': pull 1 on
    # one vehicle (0.5 m, 50 g, 25 ms) 1.114 against 1.378 (designed with kp_xy >= 1.2; with
    # today's design 1.079 against 1.380, but 1.16 T_pend on the declared poke against 0.80);
    # pull 0.5 on two (0.6 m, 0.12 kg) 0.902 against 2.161, ki x0.25 there 0.917 (the xy
    # integrators' overshoot after the step kept the load 11 cm off its goal on a draw), the
    # offset estimate x0.5 0.896
    ("pull 0.5", (("cable_pull_feedback", "=", 0.5),)),
    ("pull 1", (("cable_pull_feedback", "=", 1.0),)),
    ("ki x0.25", (("ki_xy", "x", 0.25),)),
    ("offset estimate x0.5", (("load_offset_adapt_s", "x", 0.5),)),
    # the pull feedback damps a slow inner loop's draws (issue 26's first rig, a draw with
    # the inner loop 1.4x slower and 14 ms more latency: the poke 3.2 -> 2.6 T_pend) and a
    # lower kd_load gives the declared poke back what the pull costs it (1.16 -> 1.00)
    ("pull 1, kd_load x0.8", (("cable_pull_feedback", "=", 1.0), ("kd_load", "x", 0.8))))


def neighbours(values: dict) -> list[tuple[str, dict]]:
    """The designed gains with one or two parameters moved each (`NEIGHBOURS`): the model's
    optimum is near, not at, the simulator's, some choices are not the model's at all, and a
    short budget finds little by sampling the whole space (a 60-trial TPE search of the
    issue's first rig ruled out its first 15 candidates, all worse than the designed gains on
    the declared rig). A neighbour that would not move its parameters (the designed values
    already there) is left out."""
    out = []
    for label, moves in NEIGHBOURS:
        v = dict(values)
        for name, how, x in moves:
            v[name] = values[name] * x if how == "x" else x
        if v != values:
            out.append((label, v))
    return out


NEIGHBOURS_FROM_BUDGET = 30   # a smaller budget is the mission's and the designed gains' alone


HEIGHT_TOLERANCE = 0.10      # the tuned held-out height error may exceed the mission's by 10 %
HEIGHT_TOLERANCE_M = 0.02    # plus 2 cm (noise)
Z_PARAMS = ("kp_z", "kd_z", "ki_z")


def worst_height_m(flights) -> float:
    """The largest height error over a candidate's flights, m (0 without any)."""
    return max((float(f.raw["height"]["height_error_m"]) for f in flights
                if "height" in f.raw), default=0.0)


def height_traded(reference_m: float, tuned_m: float) -> bool:
    """True when the tuned gains hold height worse than the reference by more than the
    tolerance (the tuner scores the swing first; the height must not pay for it)."""
    return tuned_m > reference_m * (1.0 + HEIGHT_TOLERANCE) + HEIGHT_TOLERANCE_M


def _how(opts: TuneOptions) -> str:
    """The flags that change what the search scores or where it starts, for gains.yaml."""
    parts = []
    if opts.draw_factor != DRAW_TARGET_FACTOR:
        parts.append(f"--draw-factor {opts.draw_factor:g}")
    parts += [f"--start {p}" for p in opts.start_paths]
    return " ".join(parts)


def _header(mission_name: str, path: str, trial: Optional[int], score: Optional[float],
            note: str, how: str = "") -> str:
    lines = [f"offboard tune {path}{' ' + how if how else ''} (mission {mission_name})",
             "trial %s, score %s" % ("-" if trial is None else trial,
                                     "-" if score is None else f"{score:.3f}"),
             note,
             "Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE"]
    return "\n".join(lines)


def _study_name(mission_name: str) -> str:
    return f"tune-{mission_name}"


def run_tune(opts: TuneOptions, progress: Optional[Callable[[str], None]] = None
             ) -> TuneResult:
    from offboard.mission.loader import load_mission
    from offboard.studies.sweep import executor_for

    say = progress or (lambda line: None)
    if opts.budget < 1:
        raise ValueError("--budget must be at least 1")
    mission = load_mission(opts.mission_path)          # MissionError: the caller exits 2
    data = _mission_data(opts.mission_path)
    if opts.rig_path:
        data = _with_rig_checked(data, opts.rig_path, mission, say)
    out = Path(opts.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(mission.vehicles)
    start = space.mission_values(mission)
    starts = tuple((path, space.mission_values(_with_start(data, path)))
                   for path in opts.start_paths)   # MissionError: the caller exits 2
    designed = start if mission.gains_auto else _designed_values(data)
    if not mission.gains_auto:   # the gains designed from the rig are a start as well
        starts += (("gains: auto", designed),)
    if opts.budget >= NEIGHBOURS_FROM_BUDGET:
        starts += tuple((f"gains: auto, {label}", v) for label, v in neighbours(designed))
    ranges = space.ranges_for(start, [v for _, v in starts])
    say(f"scenarios for {mission.name}: flying each once with the mission's gains")
    scenarios = tuple(scenarios_for(data, seed=opts.seed))
    draws = tuple(search_draws(opts.search_draws, n, opts.seed))
    setup = Setup(mission.name, scenarios, draws, opts.quantile, ranges, start,
                  opts.draw_factor, starts)
    storage = opts.study or f"sqlite:///{(out / 'study.db').resolve()}"
    sampler = sampler_for(opts.sampler, mission.gains_auto)
    study = make_study(storage, _study_name(mission.name), setup, opts.seed,
                       resume=opts.study is not None, sampler_name=sampler)
    gains_path = out / "gains.yaml"

    def write_gains(values: dict, trial, sc_value, note: str) -> None:
        tmp = gains_path.with_suffix(".yaml.tmp")
        tmp.write_text(space.gains_yaml(values, _header(mission.name, opts.mission_path, trial,
                                                        sc_value, note, _how(opts))))
        tmp.replace(gains_path)

    def on_best(number, values, sc) -> None:
        write_gains(values, number, sc.value, "best so far (search running or stopped)")

    prior = best_trial(study)
    if prior is not None:
        write_gains(prior.params, prior.number, prior.value, "best so far (resumed study)")
    executor = executor_for(opts.jobs, opts.cluster)
    where = (f"Dask cluster {opts.cluster} ({executor.workers} workers)" if opts.cluster
             else f"{executor.workers} local process{'es' if executor.workers > 1 else ''}")
    say(f"{len(scenarios)} scenario(s) x {len(draws)} draws per trial on {where}; "
        f"budget {opts.budget} trials; sampler {sampler}; study {storage}")
    interrupted = False
    t0 = time.perf_counter()
    trials_here = 0
    try:
        try:
            trials_here = optimise(study, setup, executor, opts.budget, progress=say,
                                   on_best=on_best)
        except KeyboardInterrupt:
            interrupted = True
            say("stopped: writing the best gains so far")
        search_s = time.perf_counter() - t0
        search_best = best_trial(study)
        best, validation = search_best, None
        if not interrupted and opts.validation_draws > 0:
            best, validation = _validate(executor, setup, study, search_best, opts, say)
        values = space.rounded(best.params) if best is not None else dict(start)
        tuned = best is not None and best.number != 0 and \
            space.distance(best.params, start, ranges) > 1e-9
        over = passed_over(study, search_best)
        note = "tuned" if tuned else ("the mission's own gains: no candidate did better" +
                                      ("" if over is None else " without being worse on the "
                                       "declared rig") +
                                      ("" if validation is None or search_best is None
                                       or search_best.number == 0 else
                                       " on the validation draws"))
        alt = out / "gains-passed-over.yaml"
        if over is not None:
            why = (f"over {100 * NOT_WORSE_TOLERANCE:.0f} % worse than the mission's gains on "
                   f"an item of the declared rig, by "
                   f"{over.user_attrs.get('declared_excess', 0.0):.3f} of its target beyond that")
            alt.write_text(space.gains_yaml(space.rounded(over.params), _header(
                mission.name, opts.mission_path, over.number, over.value, f"passed over: {why}")))
            say(f"passed over: trial {over.number} (score {over.value:.3f}), {why}; its gains "
                f"are in {alt}")
            note += (f"; trial {over.number} scored {over.value:.3f} but was passed over: {why} "
                     f"({alt.name})")
        else:  # none now: a file from an earlier run in this folder would mislead
            alt.unlink(missing_ok=True)
        note += "; search stopped early" if interrupted else ""
        write_gains(values, best.number if best else None, best.value if best else None, note)
        trials = complete_trials(study)
        history = [{"number": t.number, "value": t.value, "ok": bool(t.user_attrs.get("ok"))}
                   for t in sorted(trials, key=lambda t: t.number)]
        ctx = {"mission": mission.name, "mission_file": opts.mission_path,
               "trials": len(trials), "trials_here": trials_here,
               "ruled_out": sum(not h["ok"] for h in history), "search_s": search_s,
               "rate": 60.0 * trials_here / search_s if search_s > 0 else 0.0,
               "executor": where, "seed": opts.seed, "quantile": opts.quantile,
               "draw_factor": opts.draw_factor, "starts": [p for p, _ in starts],
               "n_search_draws": len(draws), "interrupted": interrupted, "storage": storage,
               "best": best, "search_draws": draws, "scenarios": scenarios,
               "t_pend": scenarios[0].pendulum_period_s,
               "agg_name": "worst" if opts.quantile >= 1 else f"p{100 * opts.quantile:.0f}",
               "gains_table": rep.gains_table(start, values, ranges),
               "validation": validation}
        default_trial = next((t for t in trials if t.number == 0), None)
        ctx["default_score"] = default_trial.value if default_trial else None
        ctx["best_score"] = best.value if best else None
        figures = [rep.figure_history(str(out / "history.png"), history, FAILED_SCORE)]
        ctx["fig_history"] = "history.png"
        ctx["fig_scenarios"] = []
        held = None
        if not interrupted:
            held = _final_flights(executor, setup, values, opts, ctx, out, figures, say)
            if held.get("mission_kept") or held.get("z_reverted"):
                values = held["values"]
                ctx["gains_table"] = rep.gains_table(start, values, ranges)
                trial = best
                if held.get("mission_kept"):
                    tuned, trial = False, None
                    note = ("the mission's own gains: the tuned ones scored "
                            f"{held['rejected_score']:.3f} on held-out draws against their "
                            f"{held['default_score']:.3f}")
                else:
                    note += "; z gains the mission's (the tuned ones traded the height hold)"
                write_gains(values, trial.number if trial else None,
                            trial.value if trial else None, note)
        text = rep.render(ctx)
        report_path = out / "report.md"
        verify = None
        if opts.verify and not interrupted:
            from offboard.studies.tune.verify import verify_tuned

            verify = verify_tuned(opts.mission_path, data, values, out, say)
            ctx["verify_text"] = verify["text"]
            figures += verify["figures"]
            text = rep.render(ctx)
        report_path.write_text(text)
        _write_results(out, ctx, held, values, tuned, verify)
    finally:
        executor.close()
    return TuneResult(out, gains_path, report_path, values, tuned, interrupted, trials_here,
                      len(complete_trials(study)), search_s, figures, held, verify)


FINALISTS = 20  # the search's best trials flown on the validation draws (and the mission's)


def _validate(executor, setup: Setup, study, best, opts: TuneOptions, say) -> tuple:
    """Choose among the search's `FINALISTS` best that beat the mission's gains on the search
    draws (`search.finalists`) and the mission's gains by their score on
    `opts.validation_draws` more draws alone, a stream neither the search nor the held-out
    check uses; the mission's gains win a tie. Returns (the chosen trial, the rows for the
    report), or (the search's best, None) with nothing to choose between.

    Why the validation draws alone: a finalist's search score is flattered by having been
    chosen on those draws (the best of sixty on six draws), the validation draws are new to
    every candidate; chosen over search and validation draws together (per item the worse of
    both), 4 of 12 tunes of issue 26's two rigs beat the designed gains on the held-out draws.
    Why twenty: the search score and the draws can bind on different items. On the second rig
    the designed gains' search score is their declared step (1.56 T_pend at the 0.9 deg
    threshold, over its 1.5), their validation and held-out scores a drawn poke's; the
    candidates that quicken the declared step slow that poke, and those that beat the designed
    gains on the draws ranked 11th-20th of the search. 60 trials, seeds 0-5: with ten
    finalists 7 of 12 tunes beat the designed gains on the held-out draws (the second rig 1 of
    6), with twenty 11 of 12 (the second rig 0.886 -> 0.873, 0.887 -> 0.874, 0.893 -> 0.891,
    0.839 -> 0.829, 0.922 -> 0.905, a tie at seed 3; the first rig as before, the pull
    neighbour at every seed), 10-20 s more per tune; with forty (every trial ranked ahead of
    the mission's) five of six again. Five were too few on the first rig (the pull neighbour
    lost the validation at two seeds: the slow inner loop that parts it from the designed
    gains is on few draws).
    A trial's score is kept: the ranking of the search is not changed. `best`: the search's
    best trial (`search.best_trial`)."""
    pool = finalists(study, FINALISTS)
    if len(pool) < 2:
        return best, None
    n = len(setup.scenarios[0].mission_data["vehicles"])
    draws = validation_draws(opts.validation_draws, n, opts.seed)
    has_mission = pool[-1].number == 0
    say(f"validation: the search's {len(pool) - has_mission} best"
        f"{' and the mission gains' if has_mission else ''} on {len(draws)} more draws per "
        f"scenario")
    t0 = time.perf_counter()
    res = fly_candidates(executor, setup.scenarios, draws,
                         {t.number: (None if t.number == 0 else space.rounded(t.params))
                          for t in pool}, opts.quantile, draw_factor=setup.draw_factor)
    rows = []
    for t in pool:
        sc = res[t.number][0]
        rows.append({"trial": t.number, "search": t.value, "validation": sc.value,
                     "ok": sc.ok, "failures": sc.failures[:3]})
    # ties (within rounding) go to the mission's gains, then to the search's order
    order = [len(pool) - 1] + list(range(len(pool) - 1)) if has_mission else range(len(pool))
    ok = [i for i in order if rows[i]["ok"]]
    pick = min(ok, key=lambda i: round(rows[i]["validation"], 6)) if ok else 0
    rows[pick]["chosen"] = True
    chosen = pool[pick]
    what = "the mission's gains" if chosen.number == 0 else f"trial {chosen.number}"
    why = (f"{rows[pick]['validation']:.3f} on the validation draws" if ok else
           "every finalist failed a validation draw: the search's best")
    mission = f" (the mission's gains {rows[-1]['validation']:.3f})" if has_mission else ""
    say(f"validation: {what} chosen, {why}{mission}; {time.perf_counter() - t0:.1f} s")
    return chosen, {"draws": draws, "rows": rows, "search_best": best.number,
                    "chosen": chosen.number}


def _final_flights(executor, setup: Setup, values: dict, opts: TuneOptions, ctx: dict,
                   out: Path, figures: list, say) -> dict:
    """The held-out check and the declared-rig traces for the figures."""
    n = len(setup.scenarios[0].mission_data["vehicles"])
    held_draws = held_out_draws(opts.held_out_draws, n, opts.seed)
    say(f"held-out check: mission gains and tuned on {len(held_draws)} draws per scenario")
    t0 = time.perf_counter()
    res = fly_candidates(executor, setup.scenarios, held_draws,
                         {"default": None, "tuned": values}, opts.quantile,
                         draw_factor=setup.draw_factor)
    names = setup.scenario_names
    (sd, fd), (st, ft) = res["default"], res["tuned"]
    z_reverted = False
    h_ref, h_tuned = worst_height_m(fd), worst_height_m(ft)
    if height_traded(h_ref, h_tuned):
        # the search scores the swing; its z gains drift where the declared rig does not
        # care. The height loop is the mission's again, flown on the same held-out draws.
        back = dict(values, **{k: setup.start[k] for k in Z_PARAMS})
        say(f"held-out height error {h_tuned:.2f} m against the mission's {h_ref:.2f} m: "
            f"the mission's z gains instead")
        st, ft = fly_candidates(executor, setup.scenarios, held_draws, {"tuned": back},
                                opts.quantile, draw_factor=setup.draw_factor)["tuned"]
        values, z_reverted = back, True
        ctx["values_note"] = (f"z gains the mission's: the tuned ones held the height within "
                              f"{h_tuned:.2f} m on held-out draws, the mission's {h_ref:.2f} m")
    kept = sd.ok and st.ok and st.value > sd.value + 1e-9
    rejected = None
    if kept:
        # the search's draws could not tell them apart, the held-out ones can (rig 2 of issue
        # 26: a step that arrived on the search draws as late with either, but not on one
        # held-out draw with the tuned gains: 4.814 against 2.161): hand back the better one
        say(f"held-out score tuned {st.value:.3f} against the mission's gains' {sd.value:.3f}: "
            f"the mission's gains kept")
        ctx["values_note"] = (f"the mission's gains kept: the tuned ones scored {st.value:.3f} "
                              f"on held-out draws, the mission's {sd.value:.3f}")
        rejected, values, st, ft = st.value, dict(setup.start), sd, fd
    ctx["held_rows"] = rep.comparison_rows(fd, ft, names, opts.quantile)
    ctx["held_fail_default"] = rep.failures_line(fd)
    ctx["held_fail_tuned"] = rep.failures_line(ft)
    ctx["n_held_out"] = len(held_draws)
    ctx["held_what"] = "Latin hypercube over the unknowns, another seed stream"
    ctx["verdict"] = _verdict(ctx["held_rows"], sd, st)
    figures.append(rep.figure_held_out(str(out / "held_out.png"), fd, ft, names))
    ctx["fig_held_out"] = "held_out.png"
    # the search draws' own view, and the declared rig with traces for the scenario figures
    res_s = fly_candidates(executor, setup.scenarios, setup.draws,
                           {"default": None, "tuned": values}, opts.quantile, keep_trace=True,
                           draw_factor=setup.draw_factor)
    declared = 0 if setup.draws and setup.draws[0].name == "declared" else None
    ctx["per_draw_rows"] = rep.per_draw_rows(res_s["default"][1], res_s["tuned"][1], names,
                                             [d.name for d in setup.draws], declared,
                                             setup.draw_factor)
    for si, s in enumerate(setup.scenarios):
        d = next(f for f in res_s["default"][1] if f.tag[1] == si and f.tag[2] == 0)
        t = next(f for f in res_s["tuned"][1] if f.tag[1] == si and f.tag[2] == 0)
        name = f"scenario_{s.name}.png"
        figures.append(rep.figure_scenario(str(out / name), f"{s.name}: {s.description} "
                                           f"(declared rig)", d, t))
        ctx["fig_scenarios"].append(name)
    say(f"held-out check and figures: {time.perf_counter() - t0:.1f} s")
    return {"default_score": sd.value, "tuned_score": st.value, "default_ok": sd.ok,
            "tuned_ok": st.ok, "rows": ctx["held_rows"], "z_reverted": z_reverted,
            "mission_kept": kept, "rejected_score": rejected,
            "values": values, "height_m": {"mission": h_ref, "tuned": worst_height_m(ft)},
            "pids": sorted({f.pid for f in fd + ft}),
            "draws": [d.as_dict() for d in held_draws],
            "per_search_draw": ctx["per_draw_rows"]}


def _verdict(rows, sd, st) -> str:
    if not st.ok:
        return "**The tuned gains failed on a held-out draw** (see the failures above)."
    worse = [r["item"] for r in rows if (r["default_worst"] is not None and
             r["tuned_worst"] is not None and r["tuned_worst"] > r["default_worst"] * 1.02)
             or (r.get("tuned_never") and not r.get("default_never"))]
    text = (f"Held-out score: mission gains {sd.value:.3f}"
            f"{'' if sd.ok else ' (ruled out: a failure)'}, tuned {st.value:.3f}.")
    if worse:
        text += f" Tuned is worse than the mission's gains on: {', '.join(worse)}."
    else:
        text += " Tuned is no worse than the mission's gains on any item."
    return text


def _write_results(out: Path, ctx: dict, held, values, tuned, verify) -> None:
    keep = {k: v for k, v in ctx.items()
            if k in ("mission", "mission_file", "trials", "trials_here", "ruled_out",
                     "search_s", "rate", "executor", "seed", "quantile", "draw_factor",
                     "starts", "interrupted",
                     "storage", "default_score", "best_score", "n_search_draws")}
    keep["values"] = values
    keep["tuned"] = tuned
    keep["held_out"] = held
    val = ctx.get("validation")
    keep["validation"] = None if val is None else dict(val, draws=[d.as_dict() for d in val["draws"]])
    keep["search_draws"] = [d.as_dict() for d in ctx["search_draws"]]
    keep["scenarios"] = [{"name": s.name, "description": s.description,
                          "pendulum_period_s": s.pendulum_period_s,
                          "ref_arrive_s": s.ref_arrive_s} for s in ctx["scenarios"]]
    if verify is not None:
        keep["verify"] = {k: v for k, v in verify.items() if k != "text"}
    (out / "results.json").write_text(json.dumps(keep, indent=2, default=str))
