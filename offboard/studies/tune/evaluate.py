"""One flight of the tuner and its score (the worker side, and the pure scoring).

`fly(job)` flies one scenario on one draw with one candidate's gains in lockstep and returns
plain numbers (picklable, small): the scored items, the failures, the sim and wall time.
`score(results)` turns a candidate's flights over all scenarios and draws into the objective.

Scored items, each divided by its target so that 1.0 is "on target":
- a poke with swing control on: settle time (swing, as `runs.derive` measures it: against the
  load's steady trail and, with two or more cables, from where it hangs under the vehicles;
  under `SETTLE_MARGIN` (0.9) of 1 deg for the rest of its window; on a draw with gusts 0.9
  of 1 deg plus what the gust's drag holds the load off by, `gust_allowance_deg`) over the
  pendulum period T_pend = 2 pi sqrt(L/g), target `POKE_TARGET_T` (1.0). The margin under
  the 1 deg the targets name is there because a search finds gains that park the swing just
  under the threshold, and a settle time is a cliff there: measured at L 0.5 m, m_L 0.2 kg, a
  tuned step "settled" in 1.50 T_pend in the tuner's flight and in 2.04 in the robustness
  study's (its swing 1.00 against 1.06 deg 2.8 s after the step);
- a step waypoint with swing control on: settle time after the step over T_pend, target
  `STEP_TARGET_T` (1.5); and its arrival (the load within 10 cm of the goal for good) against
  the mission's own gains on the declared rig: nothing while at most `ARRIVE_SLACK` (10 %)
  slower, then rising to 1.0 at 20 % slower, 9 if it never arrives in the window (a step
  settles trivially if the vehicle creeps: this keeps the search from buying a quiet swing
  with a slow approach);
- a circle: the load's RMS error after the first revolution over the radius, target
  `CIRCLE_TARGET` (5 %);
- the height hold: the largest |z - z_ref| of any vehicle outside take-off and landing
  (`runs.height_error`), target `HEIGHT_TARGET_M` (0.25 m; a draw 0.5 m). Nothing else
  scores z, so the search drifted the z gains wherever the swing did not care: a 600-trial
  tune of L 0.5 m, m_L 0.2 kg settled its best candidate with kp_z 1.04, kd_z 0.57, which
  lifted a held-out draw (hover thrust off at a hovering start) 1.5 m into the 3 m
  geofence. With a target of 0.5 m (a draw 1 m) the same search still ended at kp_z 1.14
  and 1.39 m on a held-out draw. The shipped gains' worst over that point's 12 held-out
  draws is 0.42 m.
A window that ends still swinging counts as its length plus one pendulum period plus one
period per halving the swing still needs from its amplitude in the window's last quarter down
to the threshold (a lower bound made worse, and graded: a candidate that nearly settles scores
better than one that keeps swinging, so the search has a slope to follow). Per item the draws
are aggregated by their worst (`quantile` 1.0) or a high percentile, the declared rig against the targets and every other
draw against `DRAW_TARGET_FACTOR` (2; `--draw-factor`) times them: the worst draw alone made the declared rig
irrelevant. Measured at L 0.5 m, m_L 0.01 kg, 200 trials, 6 draws: counting every draw against
the targets, the declared poke settled in 1.13 T_pend and the held-out worst in 2.72; with 1.5
the same; with 2, 0.86 and 1.41; a tune of the declared rig alone, 0.72 and 1.95 with one
unknown at its extreme (inner loop 0.7x). The candidate's score is the largest item plus a fifth
of their mean (the binding target first, the rest as a tie-break). A candidate worse on the
declared rig than the mission's own gains (by more than `SEARCH_TOLERANCE`, 10 %, on any
item; a settle: than its target where the mission's is faster, `declared_ref`) is ruled out,
and the gains handed over are at most `NOT_WORSE_TOLERANCE` (5 %) worse there
(`search.rank`): the worst draw alone would trade the rig the user declared for the
draws around it (measured at L 0.5 m, m_L 0.01 kg: the best worst-case candidate of 60
trials settled the declared poke in 2.5 T_pend, the shipped gains in 1.45; a penalty of 3
per unit instead still let 30-trial tunes of three of the eight grid points come out up to
40 % slower there). The mission's settles are read 5 % under the threshold for this
(`REF_SETTLE_MARGIN`): a swing hump that peaks right at the threshold made the reference a
cliff (issue 26's first rig, gains designed with one vehicle's kp floor at 1.2,
tests/test_tune.py CLIFF_GAINS: the poke 0.80 T_pend under 0.9 deg, 1.14 under
0.855 deg or with the final land flown; every neighbour 1.15-1.2 and ruled out, the pull
feedback at 1 among them, 1.114 against 1.378 on the held-out draws). Any failure on any draw
(crash, geofence, slack in flight, the load on the floor in flight, swing limit, tilt or
thrust at its limit for `SATURATION_LIMIT_S`, not finishing) rules the candidate out: its score is `FAILED_SCORE` plus
the fraction of flights that failed (so the search still learns which side is worse).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import Optional, Sequence

import numpy as np

from offboard.studies.runs import derive
from offboard.studies.tune import DRAW_TARGET_FACTOR
from offboard.studies.tune.draws import Draw, with_draw

POKE_TARGET_T = 1.0
STEP_TARGET_T = 1.5
CIRCLE_TARGET = 0.05
HEIGHT_TARGET_M = 0.25
ARRIVE_SLACK = 0.10
FAILED_SCORE = 1000.0
SATURATION_LIMIT_S = 1.0
MAX_WEIGHT, MEAN_WEIGHT = 1.0, 0.2
NOT_WORSE_TOLERANCE = 0.05   # the gains handed over: at most this worse on the declared rig
SEARCH_TOLERANCE = 0.10      # the search: a candidate more than this worse there is ruled out
WORSE_SCORE = 500.0
SETTLE_MARGIN = 0.9
# the mission's own settles on the declared rig, read for the comparison (5 % in swing)
REF_SETTLE_MARGIN = SETTLE_MARGIN * (1.0 - NOT_WORSE_TOLERANCE)


@dataclass(frozen=True)
class Job:
    """One lockstep flight: scenario `scenario` (its mission data with the candidate's gains
    already in), draw `draw` (a `Draw.as_dict()`); `tag` is the caller's (trial, scenario,
    draw) bookkeeping, returned unchanged."""

    tag: tuple
    mission_data: dict
    draw: dict
    pendulum_period_s: float
    ref_arrive_s: Optional[dict] = None   # step key -> arrival with the mission's gains
    keep_trace: bool = False
    settle_margin: float = SETTLE_MARGIN  # the settle threshold's fraction (1.0: as reported)
    # the settles read once more at this fraction, from the same flight (`Flight.items_at_ref`:
    # the scenarios' references, `REF_SETTLE_MARGIN`); None: not read
    ref_settle_margin: Optional[float] = None
    # end the flight where the mission's final land starts (nothing there is scored; the
    # search's flights skip it, the held-out check and the report fly it)
    skip_final_land: bool = False


@dataclass
class Flight:
    tag: tuple
    ok: bool
    failures: list[str]
    items: dict[str, float]   # item key -> normalised value (1.0 = on target)
    raw: dict[str, dict]      # item key -> the measured figures (s, m, censored)
    sim_s: float
    wall_s: float
    record: Optional[dict] = None
    trace: Optional[object] = None
    invalid: Optional[str] = None
    pid: int = 0              # the process that flew it (which worker, on a cluster)
    items_at_ref: Optional[dict] = None   # the items with settles at Job.ref_settle_margin


def _watched_sim_class():
    from offboard.sim.lockstep import LockstepSim

    class WatchedSim(LockstepSim):
        """The lockstep sim, also failing a flight whose setpoints sit at the tilt or thrust
        limit for more than SATURATION_LIMIT_S while the load is in the air (outside take-off
        and land): the controller has no authority left there."""

        def _apply(self, tick):
            super()._apply(tick)
            if tick.finished or tick.load_on_floor or tick.task_kind in ("takeoff", "land"):
                self._sat_since = None
                return
            sat = False
            for sp, v in zip(tick.setpoints, self.plan.vehicles):
                lim = v.limits
                cos_tilt = math.cos(sp.roll_rad) * math.cos(sp.pitch_rad)
                tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
                if tilt_deg >= lim.tilt_max_deg - 0.05 or sp.thrust >= lim.thrust_max - 1e-6 \
                        or sp.thrust <= lim.thrust_min + 1e-6:
                    sat = True
            since = getattr(self, "_sat_since", None)
            if not sat:
                self._sat_since = None
            elif since is None:
                self._sat_since = tick.t_s
            elif tick.t_s - since > SATURATION_LIMIT_S:
                self._fail(getattr(self, "_sat_failed", set()), "saturated", tick.t_s,
                           f"tilt or thrust at its limit for more than "
                           f"{SATURATION_LIMIT_S:.1f} s")
                self._sat_failed = {"saturated"}

    return WatchedSim


def fly(job: Job) -> Flight:
    """Fly one job in lockstep (worker side; module level so it pickles)."""
    from offboard.analysis.report import build_report
    from offboard.mission.loader import Mission, MissionError
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config

    wall0 = time.perf_counter()
    try:
        mission = Mission.model_validate(with_draw(job.mission_data,
                                                   Draw.from_dict(job.draw)))
    except (MissionError, ValueError) as exc:
        return Flight(job.tag, False, [f"invalid mission: {exc}"], {}, {}, 0.0,
                      time.perf_counter() - wall0, invalid=str(exc), pid=os.getpid())
    plan, params, config = flight_plan(mission), plant_params(mission), sim_config(mission)
    try:
        sim = _watched_sim_class()(plan, params, config)
        if job.skip_final_land and mission.tasks[-1].kind == "land":
            sim.stop_at_task = len(mission.tasks) - 1
        result = sim.run()
    except Exception as exc:  # a crash of the stack is a failed flight, not a failed search
        return Flight(job.tag, False, [f"the flight raised {type(exc).__name__}: {exc}"], {}, {},
                      0.0, time.perf_counter() - wall0, pid=os.getpid())
    record = build_report(mission.name, mission.vehicle_names, result.trace, result.events,
                          result.disturbances, result.failures, result.sim_time_s,
                          result.wall_time_s)
    load = params.load
    threshold = 1.0 + gust_allowance_deg(params.wind.gust_m_s, load.mass_kg,
                                         load.drag_quadratic_n_s2_m2, load.drag_linear_n_s_m,
                                         params.gravity_m_s2)
    record["derived"] = derive(record, result.trace, mission, job.settle_margin * threshold)
    items, raw = scored_items(record["derived"], job.pendulum_period_s, job.ref_arrive_s)
    at_ref = None
    if job.ref_settle_margin is not None:
        at_ref = scored_items(derive(record, result.trace, mission,
                                     job.ref_settle_margin * threshold),
                              job.pendulum_period_s, job.ref_arrive_s)[0]
    return Flight(job.tag, bool(record.get("ok", not result.failures)), list(result.failures),
                  items, raw, float(result.sim_time_s), time.perf_counter() - wall0,
                  record=record if job.keep_trace else None,
                  trace=result.trace if job.keep_trace else None, pid=os.getpid(),
                  items_at_ref=at_ref)


def gust_allowance_deg(gust_m_s: float, load_mass_kg: float, drag_quadratic_n_s2_m2: float,
                       drag_linear_n_s_m: float, g: float = 9.81) -> float:
    """How far a gust of `gust_m_s` holds a hanging load off its trail, deg (pure): the drag
    of that air speed against the load's weight, atan(F / m g).

    The steady trail follows steady wind, not gusts (periods of seconds, like the pendulum's);
    measured at L 0.5 m, m_L 0.01 kg with 0.5 m/s gusts: 1.2 deg off the trail with no poke at
    all (this gives 1.75), so a 1 deg settle never comes whatever the gains, and the worst
    draw scored nothing but the gusts. The settle threshold on a draw is 1 deg plus this
    (times `SETTLE_MARGIN`)."""
    if gust_m_s <= 0.0:
        return 0.0
    force = drag_quadratic_n_s2_m2 * gust_m_s * gust_m_s + drag_linear_n_s_m * gust_m_s
    return math.degrees(math.atan2(force, load_mass_kg * g))


def _settle_value(x: dict, t_pend_s: float) -> tuple[float, bool]:
    """(settle time or its graded lower bound, censored). A settle in the window's last 50 ms
    (the swing happened to be under its threshold at the last sample) is no settle."""
    if x.get("settle_s") is None or float(x["settle_s"]) >= float(x["window_s"]) - 0.05:
        threshold = float(x.get("settle_threshold_deg") or 1.0)
        amp = max(1.0, float(x.get("end_swing_deg") or threshold) / threshold)
        return float(x["window_s"]) + t_pend_s * (1.0 + math.log2(amp)), True
    return float(x["settle_s"]), False


def arrive_item(arrive_s: Optional[float], ref_s: float) -> float:
    """A step's arrival against its reference: 0 up to ARRIVE_SLACK slower, 1.0 at twice
    that, 9 if it never arrives in the window (counted as twice as slow)."""
    a = 2.0 * ref_s if arrive_s is None else float(arrive_s)
    return max(0.0, a / ref_s - 1.0 - ARRIVE_SLACK) / ARRIVE_SLACK


def scored_items(derived: dict, t_pend_s: float, ref_arrive_s: Optional[dict] = None
                 ) -> tuple[dict[str, float], dict[str, dict]]:
    """Normalised values of the scored items of one flight (pure). ref_arrive_s: step key ->
    the reference arrival time (None: arrivals are measured, not scored)."""
    items, raw = {}, {}
    k = 0
    for p in derived.get("pokes", []):
        if not p.get("swing_on"):
            continue
        k += 1
        v, cens = _settle_value(p, t_pend_s)
        key = f"poke{k}"
        items[key] = v / t_pend_s / POKE_TARGET_T
        raw[key] = {"settle_s": p.get("settle_s"), "window_s": p["window_s"], "censored": cens,
                    "settle_T": v / t_pend_s, "peak_swing_deg": p.get("peak_swing_deg")}
    k = 0
    for s in derived.get("steps", []):
        if not s.get("swing_on"):
            continue
        k += 1
        v, cens = _settle_value(s, t_pend_s)
        key = f"step{k}"
        items[key] = v / t_pend_s / STEP_TARGET_T
        arrive = s.get("arrive_s")
        raw[key] = {"settle_s": s.get("settle_s"), "window_s": s["window_s"], "censored": cens,
                    "settle_T": v / t_pend_s, "peak_swing_deg": s.get("peak_swing_deg"),
                    "arrive_s": arrive}
        ref = (ref_arrive_s or {}).get(key)
        if ref:
            items[f"{key}_arrive"] = arrive_item(arrive, float(ref))
    for k, c in enumerate(derived.get("circles", []), 1):
        rms, r = c.get("rms_error_m"), c.get("radius_m") or 1.0
        key = f"circle{k}"
        if rms is None:
            continue
        items[key] = float(rms) / float(r) / CIRCLE_TARGET
        raw[key] = {"rms_error_m": rms, "radius_m": r, "rms_over_radius": float(rms) / float(r)}
    h = derived.get("height")
    if items and h is not None:
        items["height"] = float(h["max_error_m"]) / HEIGHT_TARGET_M
        raw["height"] = {"height_error_m": float(h["max_error_m"])}
    return items, raw


@dataclass
class Score:
    value: float
    ok: bool
    per_item: dict[str, float]        # "scenario/item" -> aggregate over draws (normalised)
    failures: list[str] = field(default_factory=list)
    failed_flights: int = 0
    flights: int = 0
    declared_penalty: float = 0.0
    # the most a declared-rig item exceeds the mission's own value plus NOT_WORSE_TOLERANCE of
    # it (normalised; <= 0: within it everywhere). The search allows SEARCH_TOLERANCE; the
    # final choice prefers candidates within NOT_WORSE_TOLERANCE (search.rank)
    declared_excess: float = 0.0


def is_settle_item(key: str) -> bool:
    """A poke's or a step's settle ("scenario/poke1", "scenario/step2"; not a step's arrival)."""
    item = key.rsplit("/", 1)[-1]
    return (item.startswith("poke") or item.startswith("step")) and not item.endswith("_arrive")


def declared_ref(key: str, ref: Optional[float]) -> Optional[float]:
    """What a candidate's declared-rig item is held to: the mission's own gains' value there,
    but for a settle never under its target (1.0). A settle on target is as good as the user
    asked on the rig they declared; faster there is not worth the draws around it. Measured on
    issue 26's first rig (one vehicle, 0.5 m, 50 g, 25 ms): the designed gains settle the
    declared poke in 0.80 T_pend and a draw with the inner loop 1.4x slower in 3.2; the pull
    feedback at 1 with kd_load x0.8 settles them in 1.00 and 2.6 (a held-out draw like it 2.5
    -> 1.9) and was ruled out for being 25 % slower on the declared poke. Heights and circles
    keep the mission's value: a looser height or track there is a loss the user sees."""
    if ref is None or not is_settle_item(key):
        return ref
    return max(ref, 1.0)


def aggregate(values: Sequence[float], quantile: float) -> float:
    """The worst (quantile 1.0) or a high percentile of a list of values."""
    xs = np.asarray(values, float)
    if quantile >= 1.0:
        return float(xs.max())
    return float(np.quantile(xs, quantile))


def _objective(vals: Sequence[float]) -> float:
    """The largest item plus a fifth of their mean (MAX_WEIGHT, MEAN_WEIGHT)."""
    return MAX_WEIGHT * max(vals) + MEAN_WEIGHT * float(np.mean(vals))


def score(flights: Sequence[Flight], scenario_names: Sequence[str],
          quantile: float = 1.0, declared_refs: Optional[dict] = None,
          declared_index: Optional[int] = 0,
          draw_factor: float = DRAW_TARGET_FACTOR) -> Score:
    """A candidate's objective from all its flights (tags (trial, scenario index, draw index)).

    The declared rig's flights (draw `declared_index`; None: there are none, as on held-out
    draws) count against the targets, every other draw's against `draw_factor`
    (`DRAW_TARGET_FACTOR` unless the user says otherwise) times them. declared_refs:
    "scenario/item" -> the mission's own gains' value on the declared rig (draw index 0); a
    candidate worse than that on the declared rig by more than `SEARCH_TOLERANCE` is ruled
    out (score `WORSE_SCORE` plus how much worse: between the candidates that count and those
    that failed); `declared_excess` says by how much it is worse than `NOT_WORSE_TOLERANCE`
    allows anywhere, for the final choice (`search.best_trial`)."""
    failed = [f for f in flights if not f.ok]
    per: dict[str, list[float]] = {}
    penalty = 0.0
    excess = -math.inf
    for f in flights:
        for key, v in f.items.items():
            k = f"{scenario_names[f.tag[1]]}/{key}"
            declared = declared_index is not None and f.tag[2] == declared_index
            per.setdefault(k, []).append(v if declared else v / draw_factor)
            ref = declared_ref(k, (declared_refs or {}).get(k))
            if f.tag[2] == 0 and ref is not None:
                penalty += max(0.0, v - ref * (1 + SEARCH_TOLERANCE) - 1e-9)
                excess = max(excess, v - ref * (1 + NOT_WORSE_TOLERANCE))
    per_item = {k: aggregate(v, quantile) for k, v in per.items()}
    if failed:
        reasons = []
        for f in failed:
            for r in f.failures:
                text = r.split(": ", 1)[-1]
                if text not in reasons:
                    reasons.append(text)
        return Score(FAILED_SCORE + len(failed) / max(1, len(flights)), False, per_item,
                     reasons, len(failed), len(flights))
    if not per_item:
        return Score(FAILED_SCORE, False, {}, ["nothing to score"], 0, len(flights))
    excess = 0.0 if excess == -math.inf else excess
    if penalty > 0:
        return Score(WORSE_SCORE + penalty, False, per_item,
                     [f"over {100 * SEARCH_TOLERANCE:.0f} % worse than the mission's gains on "
                      f"the declared rig"], 0, len(flights), round(penalty, 4), excess)
    value = _objective(list(per_item.values()))
    return Score(value, True, per_item, [], 0, len(flights), 0.0, excess)
