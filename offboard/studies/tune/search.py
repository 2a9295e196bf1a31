"""The search: Optuna asks for candidates, the sweep engine flies them, the objective answers.

Optuna's TPE sampler (multivariate, seeded, a constant liar while trials run in parallel), or
CMA-ES from the mission's own gains (`make_sampler`), proposes the nine numbers of
`space.PARAMS`; trial 0 is the mission's own gains. Every candidate is flown on every scenario
and every search draw through the sweep engine's executor (this process, a local process pool
or a Dask cluster: the same code path); the trial's value is `evaluate.score`. Trials are
asked in small batches so that a batch's flights fill the executor's workers; a batch flies the
declared rig first and the other draws only for the trials it did not rule out (`optimise`). A progress line
per trial: its score, the best so far, trials per minute. The study lives in an Optuna storage
(SQLite by default), so a stopped search resumes where it stopped; its fingerprint (scenarios,
draws, objective, ranges) must match.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

from offboard.studies.tune import DRAW_TARGET_FACTOR, SAMPLERS, space
from offboard.studies.tune.draws import Draw
from offboard.studies.tune.evaluate import FAILED_SCORE, Flight, Job, Score, fly, score
from offboard.studies.tune.scenarios import Scenario


# Bumped whenever a trial's score would come out differently for the same candidate (the
# metrics or the scoring changed), so that a study is never resumed across the change: its old
# trials' values would not compare with the new ones. 2: swing from the hanging point with two
# or more cables, and the final choice nowhere worse than the mission's gains. 3: settle under
# 0.9 deg (evaluate.SETTLE_MARGIN). 4: the load-offset estimate gated on rest, not on the
# vehicle's position error (a candidate with load_offset_adapt_s > 0 flies differently).
# 5: the search's flights end where the final land starts (the steady trail a swing is measured
# against is fitted over less flight: a poke that never settles 7.60 against 7.57 T_pend).
# 6: the height hold is scored (evaluate.HEIGHT_TARGET_M). 7: the declared rig's references
# read 5 % under the settle threshold, the search's tolerance there 10 % (was 5 %).
OBJECTIVE_VERSION = 7


@dataclass(frozen=True)
class Setup:
    """Everything that defines the objective of one study."""

    mission_name: str
    scenarios: tuple[Scenario, ...]
    draws: tuple[Draw, ...]
    quantile: float
    ranges: dict
    start: dict  # the mission's own values (trial 0)
    draw_factor: float = DRAW_TARGET_FACTOR   # a draw against this times the targets
    starts: tuple = ()  # more candidates to fly first (--start gains files): (label, values)

    @property
    def scenario_names(self) -> list[str]:
        return [s.name for s in self.scenarios]

    @property
    def declared_refs(self) -> dict:
        """"scenario/item" -> the mission's gains' value on the declared rig (draw 0)."""
        return {f"{s.name}/{k}": v for s in self.scenarios
                for k, v in (s.ref_items or {}).items()}

    def fingerprint(self) -> str:
        blob = json.dumps({"scenarios": [(s.name, s.mission_data) for s in self.scenarios],
                           "draws": [d.as_dict() for d in self.draws], "q": self.quantile,
                           "ranges": self.ranges, "objective": OBJECTIVE_VERSION,
                           **({"draw_factor": self.draw_factor}
                              if self.draw_factor != DRAW_TARGET_FACTOR else {})},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def jobs_for(setup_scenarios: Sequence[Scenario], draws: Sequence[Draw],
             values: Optional[dict], tag: object, keep_trace: bool = False,
             skip_final_land: bool = False) -> list[Job]:
    """One job per (scenario, draw) for a candidate (values None: the mission's gains)."""
    jobs = []
    for si, s in enumerate(setup_scenarios):
        data = space.with_values(s.mission_data, values)
        for di, d in enumerate(draws):
            jobs.append(Job((tag, si, di), data, d.as_dict(), s.pendulum_period_s,
                            s.ref_arrive_s, keep_trace, skip_final_land=skip_final_land))
    return jobs


def fly_candidates(executor, scenarios: Sequence[Scenario], draws: Sequence[Draw],
                   candidates: dict, quantile: float, keep_trace: bool = False,
                   draw_factor: float = DRAW_TARGET_FACTOR
                   ) -> dict[object, tuple[Score, list[Flight]]]:
    """Fly each candidate (tag -> values) on every scenario and draw; tag -> (score, flights)."""
    jobs = []
    for tag, values in candidates.items():
        jobs += jobs_for(scenarios, draws, values, tag, keep_trace)
    flights: dict[object, list[Flight]] = {tag: [] for tag in candidates}
    for _, f in executor.map_unordered(fly, jobs):
        flights[f.tag[0]].append(f)
    names = [s.name for s in scenarios]
    declared = 0 if draws and draws[0].name == "declared" else None
    return {tag: (score(fl, names, quantile, declared_index=declared, draw_factor=draw_factor),
                  sorted(fl, key=lambda f: f.tag[1:]))
            for tag, fl in flights.items()}


@dataclass
class Progress:
    """Trial bookkeeping for the progress line and the best so far."""

    budget: int
    t0: float = field(default_factory=time.perf_counter)
    done_here: int = 0
    best_rank: Optional[tuple] = None  # `rank` of the best trial so far

    @property
    def best_value(self) -> float:
        return math.inf if self.best_rank is None else self.best_rank[1]

    @property
    def best_number(self) -> Optional[int]:
        return None if self.best_rank is None else self.best_rank[2]

    def rate_per_min(self) -> float:
        dt = time.perf_counter() - self.t0
        return 60.0 * self.done_here / dt if dt > 0 else 0.0

    def line(self, number: int, done: int, sc: Score) -> str:
        if sc.ok:
            what = f"score {sc.value:7.3f}"
        elif sc.failed_flights:
            what = (f"ruled out ({sc.failed_flights}/{sc.flights} flights: "
                    f"{'; '.join(sc.failures[:2])})")
        else:
            what = f"ruled out ({'; '.join(sc.failures[:1])}, by {sc.declared_penalty:.2f})"
        best = "-" if self.best_number is None else f"{self.best_value:.3f} (#{self.best_number})"
        return (f"trial {number:4d} [{done:4d}/{self.budget}] {what} | best {best} | "
                f"{self.rate_per_min():.1f} trials/min")


# CMA-ES's first step, a fraction of each (normalised) range. Optuna's default, a sixth, is a
# global search: 60 trials from `gains: auto` on the issue-26 rig ruled out 56 as worse on the
# declared rig and handed the designed gains back; at a fiftieth 30 were ruled out and the
# tuned gains beat the designed on the held-out draws (score 1.510 against 1.525, the design
# of before it chose by the threshold crossing; docs/tuning.md has the current figures)
CMAES_STEP = 0.02


def make_sampler(name: str, seed: int, start: dict):
    """TPE (multivariate, a constant liar for the trials in flight; 10 random trials first),
    or CMA-ES started at the mission's own gains (`cmaes` package; its first step
    `CMAES_STEP` of each range; the trials in flight are one generation). CMA-ES refines near
    the start; TPE looks wider. The search space is the same either way."""
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=10)
    if name == "cmaes":
        import warnings

        with warnings.catch_warnings():
            # x0 is deprecated from Optuna 4.9 (to be removed in 6) with nothing in its place
            warnings.simplefilter("ignore", FutureWarning)
            try:
                return optuna.samplers.CmaEsSampler(x0=dict(start), sigma0=CMAES_STEP,
                                                    seed=seed, n_startup_trials=1,
                                                    warn_independent_sampling=False)
            except TypeError:  # an Optuna without x0: CMA-ES from the ranges' centre
                return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=1,
                                                    warn_independent_sampling=False)
    raise ValueError(f"sampler: expected one of {', '.join(SAMPLERS)}, got {name!r}")


def make_study(storage: str, name: str, setup: Setup, seed: int, resume: bool,
               sampler_name: str = "tpe"):
    """Create (or, resume=True, load) the study; a resumed study must have the same
    fingerprint (a resumed study may change its sampler). A fresh study replaces one of the
    same name in that storage. CMA-ES on a resumed study starts from its best trial."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = make_sampler(sampler_name, seed, setup.start)
    fp = setup.fingerprint()
    if resume:
        try:
            study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
        except KeyError:
            study = None
        if study is not None:
            old = study.user_attrs.get("fingerprint")
            version = study.user_attrs.get("objective", 1)
            if version != OBJECTIVE_VERSION:
                raise ValueError(f"the study {name!r} in {storage} was scored by another version "
                                 f"of the objective ({version}, this one {OBJECTIVE_VERSION}): "
                                 f"its trials' values do not compare with new ones; start a new "
                                 f"study (another --study or --out)")
            if old != fp:
                raise ValueError(f"the study {name!r} in {storage} was made for another mission "
                                 f"or set-up (fingerprint {old}, this one {fp}); use another "
                                 f"--study or --out")
            best = best_trial(study)
            if sampler_name == "cmaes" and best is not None:
                # CMA-ES goes on from the best trial so far (it cannot learn from another
                # sampler's trials, but it can start where they got to)
                study.sampler = make_sampler("cmaes", seed, {**setup.start, **best.params})
            return study
    else:
        try:
            optuna.delete_study(study_name=name, storage=storage)
        except KeyError:
            pass
    study = optuna.create_study(storage=storage, study_name=name, direction="minimize",
                                sampler=sampler)
    study.set_user_attr("fingerprint", fp)
    study.set_user_attr("objective", OBJECTIVE_VERSION)
    study.set_user_attr("mission", setup.mission_name)
    study.enqueue_trial(setup.start, user_attrs={"source": "mission gains"})
    for label, values in setup.starts:
        study.enqueue_trial(dict(values), user_attrs={"source": label})
    return study


def complete_trials(study) -> list:
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


NOT_WORSE_EPS = 1e-9


def rank(value: float, declared_excess: Optional[float], number: int) -> tuple:
    """The order of candidates that no draw ruled out: first those within
    `evaluate.NOT_WORSE_TOLERANCE` (5 %) of the mission's own gains on every item of the
    declared rig, then by score. The search lets a candidate up to
    `evaluate.SEARCH_TOLERANCE` (10 %) worse through (so it can cross to better regions), but
    the gains it hands over are within 5 % of the user's own where one such exists (the
    mission's gains are one, unless a draw rules them out). No ``declared_excess`` counts as
    within."""
    worse = declared_excess is not None and declared_excess > NOT_WORSE_EPS
    return (worse, value, number)


def best_trial(study):
    """The best trial that no draw ruled out (in `rank` order), or None."""
    return min(_counted(study), key=_trial_rank, default=None)


def _counted(study) -> list:
    """The complete trials that no draw ruled out."""
    return [t for t in complete_trials(study) if t.user_attrs.get("ok") and t.value is not None
            and t.value < FAILED_SCORE]


def _trial_rank(t) -> tuple:
    return rank(t.value, t.user_attrs.get("declared_excess"), t.number)


def passed_over(study, chosen):
    """The best-scoring trial that no draw ruled out but the final choice passed over because it
    is worse somewhere on the declared rig than the mission's own gains (`rank`), if it scores
    better than `chosen`; else None. The user is told of it: a better score was on offer."""
    worse = [t for t in _counted(study) if _trial_rank(t)[0]]
    best = min(worse, key=lambda t: (t.value, t.number), default=None)
    if best is None or (chosen is not None and best.value >= chosen.value):
        return None
    return best


def finalists(study, k: int) -> list:
    """What the validation draws choose among: the `k` best trials in `rank` order of the best
    one's class (within `evaluate.NOT_WORSE_TOLERANCE` of the mission's gains on the declared
    rig where any is, so the choice keeps that rule) that rank ahead of the mission's own gains
    (better on the search draws, where the mission's score is not flattered by having been
    chosen), without repeats of the same values; then the mission's gains (trial 0) where no
    draw ruled them out."""
    ranked = sorted(_counted(study), key=_trial_rank)
    if not ranked:
        return []
    out, seen = [], []
    for t in ranked:
        if t.number == 0 or len(out) >= k or _trial_rank(t)[0] != _trial_rank(ranked[0])[0]:
            break
        key = tuple(sorted(space.rounded(t.params).items()))
        if key not in seen:
            out.append(t)
            seen.append(key)
    mission = next((t for t in ranked if t.number == 0), None)
    return out + ([mission] if mission is not None else [])


def batch_size(workers: int, jobs_per_trial: int) -> int:
    """Trials per batch: enough flights for every worker twice over, at least one trial."""
    return max(1, math.ceil(2 * max(1, workers) / max(1, jobs_per_trial)))


def optimise(study, setup: Setup, executor, budget: int,
             progress: Optional[Callable[[str], None]] = None,
             on_best: Optional[Callable[[int, dict, Score], None]] = None) -> int:
    """Run trials until the study has `budget` complete ones. Returns the trials run here.
    KeyboardInterrupt propagates after the unfinished trials are marked failed.

    A batch flies in two stages when there is a declared rig and other draws: first every
    trial's declared-rig flights; a trial they already rule out (a failure there, or worse than
    the mission's gains there: `evaluate.score` rules it out whatever its other draws do) is
    told then, its other draws never flown (``user_attrs["declared_only"]``); the others fly
    the rest. Most of a search's candidates are ruled out there (147 of 200 in a tune of
    L 0.5 m, m_L 0.01 kg), so a trial costs about a draw instead of all of them. The search's
    flights end where the mission's final land starts (`Job.skip_final_land`: nothing there is
    scored; the held-out check flies it)."""
    from optuna.trial import TrialState

    done = len(complete_trials(study))
    prog = Progress(budget)
    best = best_trial(study)
    if best is not None:
        prog.best_rank = _trial_rank(best)
    per_trial = len(setup.scenarios) * len(setup.draws)
    staged = len(setup.draws) > 1 and setup.draws[0].name == "declared"
    first_per_trial = len(setup.scenarios) if staged else per_trial
    workers = int(getattr(executor, "workers", 1) or 1)
    while done < budget:
        k = min(batch_size(workers, first_per_trial), budget - done)
        trials = {}
        for _ in range(k):
            t = study.ask()
            trials[t.number] = (t, space.suggest(t, setup.ranges))
        first, rest = [], []
        for number, (t, values) in trials.items():
            for job in jobs_for(setup.scenarios, setup.draws, values, number,
                                skip_final_land=True):
                (first if not staged or job.tag[2] == 0 else rest).append(job)
        got: dict[int, list[Flight]] = {n: [] for n in trials}
        told = set()

        def scored(number: int) -> Score:
            return score(got[number], setup.scenario_names, setup.quantile,
                         setup.declared_refs, draw_factor=setup.draw_factor)

        def tell(number: int, sc: Score, declared_only: bool = False) -> None:
            nonlocal done
            t, values = trials[number]
            t.set_user_attr("ok", sc.ok)
            t.set_user_attr("per_item", {k2: round(v, 4) for k2, v in sc.per_item.items()})
            t.set_user_attr("failures", sc.failures[:5])
            t.set_user_attr("declared_penalty", sc.declared_penalty)
            t.set_user_attr("declared_excess", round(sc.declared_excess, 6))
            t.set_user_attr("sim_s", round(sum(x.sim_s for x in got[number]), 2))
            t.set_user_attr("declared_only", declared_only)
            study.tell(t, sc.value)
            told.add(number)
            done += 1
            prog.done_here += 1
            r = rank(sc.value, round(sc.declared_excess, 6), number)
            if sc.ok and (prog.best_rank is None or r < prog.best_rank):
                prog.best_rank = r
                if on_best is not None:
                    on_best(number, values, sc)
            if progress is not None:
                line = prog.line(number, done, sc)
                if declared_only:
                    line += " (declared rig only: the other draws not flown)"
                progress(line)

        try:
            for _, f in executor.map_unordered(fly, first):
                got[f.tag[0]].append(f)
                if not staged and len(got[f.tag[0]]) == per_trial:
                    tell(f.tag[0], scored(f.tag[0]))
            if staged:
                for number in trials:
                    partial = scored(number)
                    if partial.failed_flights or partial.declared_penalty > 0:
                        # ruled out whatever its other draws do
                        tell(number, partial, declared_only=True)
                rest = [j for j in rest if j.tag[0] not in told]
                for _, f in executor.map_unordered(fly, rest):
                    got[f.tag[0]].append(f)
                    if len(got[f.tag[0]]) == per_trial:
                        tell(f.tag[0], scored(f.tag[0]))
        except BaseException:
            # the unfinished trials marked failed as far as the storage lets: a Ctrl-C that
            # lands inside a tell's commit leaves its session broken, and the clean-up's own
            # error must not replace the interrupt (seen: StorageInternalError, exit 1, no
            # gains written, instead of 130 with the best so far)
            for number, (t, _) in trials.items():
                if number not in told:
                    try:
                        study.tell(t, state=TrialState.FAIL)
                    except Exception:  # noqa: BLE001 - left RUNNING; the interrupt goes on
                        pass
            raise
    return prog.done_here
