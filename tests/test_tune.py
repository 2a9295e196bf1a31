"""`offboard tune`: draws, the search space, scoring, scenarios, and real (small) tunes.

The tunes here are short (a few trials, one or two draws, a 9 s mission) but real: a rig
whose mission ships deliberately bad swing gains must come out with a better score and a
poke that settles sooner; Ctrl-C on the process group leaves valid gains and exits 130; a
study resumes; the same search runs on a Dask cluster (a real `dask scheduler` and two
`dask worker` processes on loopback, started and stopped here).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard.mission.loader import Mission, load_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.studies.tune import VALIDATION_DRAWS, space
from offboard.studies.tune.draws import (UNKNOWNS, Draw, held_out_draws,
                                         pendulum_period_s, search_draws, with_draw)
from offboard.studies.tune.evaluate import (DRAW_TARGET_FACTOR, FAILED_SCORE, HEIGHT_TARGET_M,
                                            WORSE_SCORE, Flight, Job, fly, gust_allowance_deg,
                                            score, scored_items)
from offboard.studies.tune.scenarios import battery, scenarios_for

ROOT = Path(__file__).resolve().parents[1]

# one vehicle, 0.5 m cable, 50 g, swing control nearly off and a soft position loop: a poke
# rings for the whole window
BAD_RIG = """\
name: bad-rig
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.05, cable_lengths_m: [0.5]}
gains: {kp: [0.6, 0.6, 3.0], kd: [1.0, 1.0, 2.5], ki: 0.0, kp_load: 0.0, kd_load: 0.1}
tasks:
  - {kind: hold, name: poke, duration_s: 6.0, swing_control: on}
  - {kind: land, duration_s: 4.0, swing_control: on}
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  disturbances: [{at_s: 1.0, body: load, swing_deg: 15}]
"""


def _data(text: str = BAD_RIG) -> dict:
    return yaml.safe_load(text)


def _declared(n: int = 1) -> Draw:
    return Draw(cable_factor=(1.0,) * n, hover_thrust_offset=(0.0,) * n,
                inner_loop_speed=(1.0,) * n)


# ------------------------------------------------------------------------------ draws


def test_search_draws_start_declared_then_a_latin_hypercube():
    draws = search_draws(7, 2, seed=3)
    assert len(draws) == 7
    assert draws[0].name == "declared" and draws[0].load_mass_factor == 1.0
    lhs = draws[1:]
    for name, (lo, hi) in UNKNOWNS.items():
        vals = np.array([np.atleast_1d(getattr(d, name)) for d in lhs])
        assert (vals >= lo).all() and (vals <= hi).all(), name
        # one draw in each of the six strata of every dimension
        for col in vals.T:
            strata = np.floor((col - lo) / (hi - lo) * len(lhs)).astype(int)
            assert sorted(strata) == list(range(len(lhs))), name
    held = held_out_draws(8, 2, seed=3)
    assert not {d.as_dict()["load_mass_factor"] for d in held} & \
        {d.as_dict()["load_mass_factor"] for d in draws}
    assert held == held_out_draws(8, 2, seed=3)  # seeded


def test_a_draw_changes_the_truth_and_mocap_not_what_the_controller_believes():
    data = _data()
    m = Mission.model_validate(data)
    plan, params, cfg = flight_plan(m), plant_params(m), sim_config(m)
    d = Draw("x", load_mass_factor=1.3, cable_factor=(1.05,), hover_thrust_offset=(0.05,),
             inner_loop_speed=(0.8,), latency_add_s=0.02, noise_factor=2.0, dropout=0.05,
             gust_m_s=0.5, seed=7)
    drawn = Mission.model_validate(with_draw(data, d))
    assert drawn.gains == m.gains and drawn.vehicles == m.vehicles and drawn.load == m.load
    assert flight_plan(drawn) == plan  # the controller flies the declared mission
    p2, c2 = plant_params(drawn), sim_config(drawn)
    assert p2.load.mass_kg == pytest.approx(0.065)
    assert p2.cable_lengths_m == pytest.approx((0.525,))
    assert p2.vehicles[0].hover_thrust == pytest.approx(0.55)
    # 0.8x as fast: the attitude P gain (1 / time constant) 0.8 times the plant's default 8
    assert p2.vehicles[0].autopilot.attitude_p[:2] == pytest.approx((6.4, 6.4))
    assert c2.mocap_latency_s == pytest.approx(cfg.mocap_latency_s + 0.02)
    assert c2.mocap_noise_m == pytest.approx(2 * cfg.mocap_noise_m)
    assert c2.mocap_dropout == pytest.approx(0.05) and p2.wind.gust_m_s == pytest.approx(0.5)
    assert c2.seed == 7
    # the 15 deg poke is 15 deg on the true rig: impulse with the true mass and sqrt(length)
    j0, j1 = cfg.disturbances[0].impulse_n_s[0], c2.disturbances[0].impulse_n_s[0]
    assert j1 == pytest.approx(j0 * 1.3 * math.sqrt(1.05))
    # a mission's own truth is the base the draw perturbs
    data["sim"]["truth"] = {"load": {"mass_kg": 0.1}}
    assert plant_params(Mission.model_validate(with_draw(data, d))).load.mass_kg == \
        pytest.approx(0.13)


# ------------------------------------------------------------------------------ space


def test_the_mission_gains_are_a_point_of_the_search_and_gains_yaml_validates(tmp_path):
    m = Mission.model_validate(_data())
    start = space.mission_values(m)
    ranges = space.ranges_for(start)
    for p in space.PARAMS:
        lo, hi = ranges[p.name]
        assert lo <= start[p.name] <= hi
        assert hi <= (0.3 if p.name == "feedforward_lead_s" else 20.0)
    # widened for a mission outside a range
    assert space.ranges_for(dict(start, kp_xy=12.0))["kp_xy"][1] == 12.0
    values = dict(start, kp_xy=2.5, kd_load=1.25, feedforward_lead_s=0.05)
    text = space.gains_yaml(values, header="test")
    assert text.startswith("# test\n")
    doc = yaml.safe_load(text)
    assert set(doc) == {"gains", "control"}
    merged = _data()
    merged["gains"] = doc["gains"]
    merged["control"] = doc["control"]
    tuned = Mission.model_validate(merged)
    assert tuned.gains.kp == (2.5, 2.5, 3.0) and tuned.gains.kd_load == (1.25, 1.25)
    assert tuned.control.feedforward_lead_s == pytest.approx(0.05)
    assert space.mission_values(tuned) == pytest.approx(values)


def test_the_sampler_refines_designed_gains_and_looks_wide_from_others():
    from offboard.studies.tune.run import sampler_for

    assert sampler_for("auto", gains_auto=True) == "cmaes"
    assert sampler_for("auto", gains_auto=False) == "tpe"
    assert sampler_for("tpe", gains_auto=True) == "tpe"
    assert sampler_for("cmaes", gains_auto=False) == "cmaes"


def test_a_candidate_flies_on_a_mission_that_says_gains_auto():
    """`gains: auto` in the mission (the tuner's own start among them): a candidate's gains
    replace the design, the rest are the schema's defaults (this raised "dictionary update
    sequence element #0" before the trial's first flight)."""
    data = dict(_data(), gains="auto")
    auto = Mission.model_validate(data)
    values = dict(space.mission_values(auto), kp_xy=2.5, kd_load=1.25)
    flown = Mission.model_validate(space.with_values(data, values))
    assert not flown.gains_auto
    assert flown.gains.kp[:2] == (2.5, 2.5) and flown.gains.kd_load == (1.25, 1.25)
    assert flown.gains.integral_limit_m_s2 == auto.gains.integral_limit_m_s2
    assert space.mission_values(flown) == pytest.approx(values)


# ------------------------------------------------------------------------------ scoring


def _flight(tag, ok=True, **items):
    return Flight(tag, ok, [] if ok else ["t=1.00s: vehicle 0 hit the floor"], items, {}, 1.0,
                  0.1)


def test_score_takes_the_worst_draw_and_a_failure_rules_the_candidate_out():
    fl = [_flight((0, 0, 0), poke1=0.8, step1=0.5), _flight((0, 0, 1), poke1=2.4, step1=0.6)]
    # the declared rig (draw 0) against the targets, the other draws against twice them
    sc = score(fl, ["s"])
    assert DRAW_TARGET_FACTOR == 2.0
    assert sc.ok and sc.per_item == pytest.approx({"s/poke1": 1.2, "s/step1": 0.5})
    assert sc.value == pytest.approx(1.2 + 0.2 * 0.85)
    assert score(fl, ["s"], quantile=0.5).per_item["s/poke1"] == pytest.approx(1.0)
    # no declared rig among the draws (held-out): every draw against twice the targets
    assert score(fl, ["s"], declared_index=None).per_item["s/poke1"] == pytest.approx(1.2)
    assert score(fl[:1], ["s"], declared_index=None).per_item["s/poke1"] == pytest.approx(0.4)
    bad = score(fl + [_flight((0, 0, 2), ok=False, poke1=0.1)], ["s"])
    assert not bad.ok and bad.value > FAILED_SCORE and "vehicle 0 hit the floor" in bad.failures
    # --draw-factor 3: the other draws against three times the targets, the declared rig alone
    assert score(fl, ["s"], draw_factor=3.0).per_item == pytest.approx(
        {"s/poke1": 0.8, "s/step1": 0.5})
    # worse than the mission's gains on the declared rig (draw 0) by more than 10 %: out too
    off = [_flight((0, 0, 0), poke1=1.6, step1=0.5), _flight((0, 0, 1), poke1=2.4, step1=0.6)]
    within = score(off, ["s"], declared_refs={"s/poke1": 1.48})
    assert within.ok  # 1.6 within 10 % of 1.48 ...
    # ... and how much more than the 5 % the gains handed over may be worse, for the end
    assert within.declared_excess == pytest.approx(1.6 - 1.48 * 1.05)
    assert score(off, ["s"], declared_refs={"s/poke1": 1.8}).declared_excess == \
        pytest.approx(1.6 - 1.8 * 1.05)
    worse = score(off, ["s"], declared_refs={"s/poke1": 1.4})
    assert not worse.ok and WORSE_SCORE < worse.value < FAILED_SCORE
    assert worse.declared_penalty == pytest.approx(1.6 - 1.4 * 1.10)


def test_a_declared_settle_on_target_is_not_held_to_a_faster_mission():
    """A settle on its target (1.0) on the declared rig is what the user asked: the mission's
    gains settling it faster do not rule a candidate out that damps the draws around it
    better. Heights, circles and arrivals keep the mission's own value."""
    from offboard.studies.tune.evaluate import declared_ref, is_settle_item

    assert declared_ref("s/poke1", 0.8) == 1.0 and declared_ref("s/step2", 0.6) == 1.0
    assert declared_ref("s/poke1", 1.3) == 1.3 and declared_ref("s/poke1", None) is None
    assert declared_ref("s/height", 0.1) == 0.1 and declared_ref("s/circle1", 0.3) == 0.3
    assert declared_ref("s/step1_arrive", 0.0) == 0.0
    assert is_settle_item("fig09/poke1") and not is_settle_item("fig09/step1_arrive")
    fl = [_flight((0, 0, 0), poke1=1.04, circle1=0.5), _flight((0, 0, 1), poke1=1.0, circle1=1.0)]
    # the mission settles the declared poke in 0.8 of its target: 1.04 is within 5 % of 1.0
    sc = score(fl, ["s"], declared_refs={"s/poke1": 0.8, "s/circle1": 0.5})
    assert sc.ok and sc.declared_excess == pytest.approx(1.04 - 1.05)
    over = score(fl, ["s"], declared_refs={"s/poke1": 0.8, "s/circle1": 0.4})
    assert not over.ok and over.declared_penalty == pytest.approx(0.5 - 0.4 * 1.10)
    past = [_flight((0, 0, 0), poke1=1.2), _flight((0, 0, 1), poke1=1.0)]
    assert not score(past, ["s"], declared_refs={"s/poke1": 0.8}).ok   # 1.2 > 1.0 x 1.1


def test_the_held_out_table_shows_the_step_arrival_it_scores():
    """The held-out score counts a step's arrival; its table showed only the settles and said
    "no worse on any item" of gains that arrived later (or never) on a held-out draw."""
    from offboard.studies.tune import report as rep
    from offboard.studies.tune.run import _verdict

    def fl(tag, arrive):
        raw = {"step1": {"settle_s": 2.0, "window_s": 9.0, "censored": False, "settle_T": 1.2,
                         "arrive_s": arrive}}
        return Flight(tag, True, [], {"step1": 0.8}, raw, 1.0, 0.1)

    mission = [fl((0, 0, 0), 5.5), fl((0, 0, 1), 6.0)]
    tuned = [fl((0, 0, 0), 5.6), fl((0, 0, 1), None)]
    rows = rep.comparison_rows(mission, tuned, ["s"], 1.0)
    arr = next(r for r in rows if r["item"] == "s/step1_arrive")
    assert arr["unit"] == "arrival [s]" and arr["default_worst"] == pytest.approx(6.0)
    assert arr["tuned_worst"] is None and arr["tuned_never"]
    json.dumps(rows, allow_nan=False)   # results.json stays JSON
    table = rep.comparison_table(rows, "worst")
    assert "| s/step1_arrive | arrival [s] |" in table and "never" in table
    sd, st = score(mission, ["s"]), score(tuned, ["s"])
    assert "worse than the mission's gains on: s/step1_arrive" in _verdict(rows, sd, st)


def test_scored_items_grade_a_window_that_ends_swinging():
    t_pend = pendulum_period_s(1.0)
    d = {"pokes": [{"swing_on": True, "settle_s": 1.0, "window_s": 6.0},
                   {"swing_on": False, "settle_s": None, "window_s": 6.0},  # free: not scored
                   {"swing_on": True, "settle_s": None, "window_s": 6.0, "end_swing_deg": 4.0}],
         "steps": [{"swing_on": True, "settle_s": 3.0, "window_s": 8.0, "arrive_s": 5.0}],
         "circles": [{"rms_error_m": 0.03, "radius_m": 1.0}]}
    items, raw = scored_items(d, t_pend, ref_arrive_s={"step1": 4.0})
    assert items["poke1"] == pytest.approx(1.0 / t_pend)
    # censored: window + one period + one period per halving from 4 deg down to 1 deg
    assert items["poke2"] == pytest.approx((6.0 + 3 * t_pend) / t_pend) and raw["poke2"]["censored"]
    assert items["step1"] == pytest.approx(3.0 / t_pend / 1.5)
    assert items["step1_arrive"] == pytest.approx((5.0 / 4.0 - 1.1) / 0.1)  # 25 % slower
    assert items["circle1"] == pytest.approx(0.6)
    assert scored_items(d, t_pend, ref_arrive_s={"step1": 5.0})[0]["step1_arrive"] == 0.0


def test_a_gusty_draw_settles_against_its_gusts_drag():
    # the steady trail follows steady wind, not gusts: a 10 g load in 0.5 m/s gusts hangs
    # about 1.2 deg off it with no poke at all, so the threshold is 1 deg plus the gust's drag
    assert gust_allowance_deg(0.0, 0.01, 0.006, 0.003) == 0.0
    a = gust_allowance_deg(0.5, 0.01, 0.006, 0.003)
    assert a == pytest.approx(math.degrees(math.atan(0.003 / (0.01 * 9.81))))
    assert gust_allowance_deg(0.5, 0.2, 0.006, 0.003) < a / 15  # a heavy load: hardly any
    d = {"pokes": [{"swing_on": True, "settle_s": None, "window_s": 6.0, "end_swing_deg": 4.0,
                    "settle_threshold_deg": 2.0}]}
    items, _ = scored_items(d, 1.0)
    assert items["poke1"] == pytest.approx(6.0 + 2.0)  # one halving from 4 to 2 deg, not two
    data = _data()
    f = fly(Job((0, 0, 0), data, replace(_declared(), gust_m_s=0.5).as_dict(),
                pendulum_period_s(0.5), keep_trace=True))
    thresholds = {x["settle_threshold_deg"] for x in f.record["derived"]["pokes"]}
    load = data["load"]["mass_kg"]
    assert thresholds == {round(0.9 * (1.0 + gust_allowance_deg(0.5, load, 0.006, 0.003)), 3)}


def test_a_flight_held_at_its_tilt_limit_fails_and_a_dropped_first_frame_does_not():
    data = _data()
    data["vehicles"][0]["limits"] = {"tilt_max_deg": 2.0}  # the step below needs far more
    data["tasks"].insert(1, {"kind": "waypoint", "to_m": [1.5, 0.0, 1.0], "profile": "step",
                             "hold_s": 3.0, "swing_control": True})
    f = fly(Job((0, 0, 0), data, _declared().as_dict(), pendulum_period_s(0.5)))
    assert not f.ok and any("at its limit for more than 1.0 s" in x for x in f.failures)
    # half the frames dropped, the first among them with this seed: the flight still starts
    data = _data()
    data["sim"]["mocap"] = {"dropout": 0.5}
    for seed in range(6):
        f = fly(Job((0, 0, 0), data, replace(_declared(), seed=seed).as_dict(),
                    pendulum_period_s(0.5)))
        assert not any("raised" in x for x in f.failures), f.failures


# ------------------------------------------------------------------------------ scenarios


@pytest.mark.parametrize("n", [1, 2])
def test_the_battery_flies_on_a_rig_without_anything_to_score(n):
    base = yaml.safe_load((ROOT / "missions" / ("fig10.yaml" if n == 2 else "fig09.yaml"))
                          .read_text())
    base["tasks"] = [t for t in base["tasks"] if t["kind"] in ("takeoff", "land")]
    base["sim"] = {"seed": 1}
    scen = battery(base)
    assert [s.name for s in scen] == ["pokes", "step", "circle"]
    for s in scen:
        Mission.model_validate(s.mission_data)
    # the pokes on the declared rig with the shipped gains: two scored, both settle, no failure
    f = fly(Job((0, 0, 0), scen[0].mission_data, _declared(n).as_dict(),
                scen[0].pendulum_period_s))
    assert f.ok, f.failures
    assert set(f.items) == {"poke1", "poke2", "height"}
    assert not f.raw["poke1"]["censored"] and not f.raw["poke2"]["censored"]
    assert f.raw["height"]["height_error_m"] < HEIGHT_TARGET_M
    assert scenarios_for(base)[0].name == "pokes"  # nothing of its own to score


def test_every_step_has_an_arrival_reference_even_if_the_mission_gains_arrive_late():
    data = _data()
    data["tasks"].insert(1, {"kind": "waypoint", "to_m": [1.0, 0.0, 1.0], "profile": "step",
                             "hold_s": 1.0, "swing_control": True})  # too short to arrive
    (s,) = scenarios_for(data)
    assert s.ref_arrive_s == {"step1": pytest.approx(1.0, abs=0.05)}
    assert s.ref_items["step1_arrive"] == 9.0  # the mission's gains: never arrived


def test_a_mission_with_its_own_pokes_is_its_own_scenario():
    scen = scenarios_for(_data())
    assert len(scen) == 1 and scen[0].name == "mission"
    assert scen[0].pendulum_period_s == pytest.approx(2 * math.pi * math.sqrt(0.5 / 9.81))


# ------------------------------------------------------------------------------ real tunes


def _settle_on_declared(data: dict, values) -> float:
    f = fly(Job((0, 0, 0), space.with_values(data, values), _declared().as_dict(),
                pendulum_period_s(0.5)))
    assert f.ok, f.failures
    return f.items["poke1"]  # settle over T_pend, graded past the window


def test_a_tune_of_a_bad_rig_improves_its_score_and_writes_gains_and_report(tmp_path):
    from offboard.studies.tune.run import TuneOptions, run_tune

    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    lines = []
    res = run_tune(TuneOptions(str(mpath), out_dir=str(tmp_path / "out"), budget=10, jobs=1,
                               search_draws=2, held_out_draws=2, seed=0), progress=lines.append)
    trial_lines = [x for x in lines if x.startswith("trial ")]
    assert len(trial_lines) == 10 and all("trials/min" in x and "best" in x for x in trial_lines)
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res.tuned and results["best_score"] < results["default_score"]
    # the headline comes from the held-out draws, and the tuned gains are better there too
    held = results["held_out"]
    assert held["tuned_ok"] and held["tuned_score"] < held["default_score"]
    # gains.yaml merges into the mission and flies a poke that settles sooner
    doc = yaml.safe_load(res.gains_path.read_text())
    merged = _data()
    merged.update(doc)
    tuned_values = space.mission_values(Mission.model_validate(merged))
    assert tuned_values == pytest.approx(res.values)
    assert _settle_on_declared(_data(), tuned_values) < _settle_on_declared(_data(), None)
    # ... and loads through offboard sim --gains (validated like the mission)
    from offboard import cli

    assert cli.main(["sim", str(mpath), "--gains", str(res.gains_path), "--quiet",
                     "--report", str(tmp_path / "sim.json")]) == 0
    report = res.report_path.read_text()
    for png in ("history.png", "held_out.png", "scenario_mission.png"):
        assert (tmp_path / "out" / png).stat().st_size > 5000 and png in report
    assert "Headline: held-out draws" in report
    assert (tmp_path / "out" / "study.db").exists()
    # the search's best few and the mission's gains flown on validation draws; the one
    # handed on is the best there
    val = results["validation"]
    assert len(val["draws"]) == VALIDATION_DRAWS == 10
    assert any(r["trial"] == 0 for r in val["rows"])
    chosen = next(r for r in val["rows"] if r.get("chosen"))
    assert chosen["trial"] == val["chosen"] != 0
    assert chosen["validation"] == min(r["validation"] for r in val["rows"] if r["ok"])
    assert "## Validation" in report and f"**trial {chosen['trial']}" in report
    # per search draw, both gains measured, and what binds the tuned ones named
    per = held["per_search_draw"]
    assert {r["draw"] for r in per} == {d["name"] for d in results["search_draws"]}
    binds = [r for r in per if r.get("binds")]
    assert len(binds) == 1 and binds[0]["who"] == "tuned"
    assert f"what binds the tuned gains: {binds[0]['item']} on {binds[0]['draw']}" in report


def test_tuned_gains_that_score_worse_on_held_out_draws_are_not_handed_over(tmp_path,
                                                                           monkeypatch):
    """The search draws may not tell two sets apart that the held-out draws do (issue 26's
    second rig: a step as late with either on the search draws, later with the tuned ones on
    one held-out draw, held-out score 4.814 against 2.161): the mission's gains come back."""
    from offboard.studies.tune import run as tune_run
    from offboard.studies.tune.run import TuneOptions, run_tune

    real = tune_run.fly_candidates
    calls = []

    def held_out_says_worse(executor, scenarios, draws, candidates, *a, **kw):
        res = real(executor, scenarios, draws, candidates, *a, **kw)
        calls.append(sorted(candidates))
        held_check = "tuned" in res and not any("tuned" in c for c in calls[:-1])
        if held_check:   # the held-out check: the tuned ones worse
            sd = res["default"][0]
            res["tuned"] = (replace(res["tuned"][0], value=sd.value + 1.0), res["tuned"][1])
        return res

    monkeypatch.setattr(tune_run, "fly_candidates", held_out_says_worse)
    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    lines = []
    res = run_tune(TuneOptions(str(mpath), out_dir=str(tmp_path / "out"), budget=4, jobs=1,
                               search_draws=2, held_out_draws=2, seed=0), progress=lines.append)
    start = space.mission_values(Mission.model_validate(_data()))
    assert not res.tuned and res.values == pytest.approx(start)
    held = json.loads((tmp_path / "out" / "results.json").read_text())["held_out"]
    assert held["mission_kept"] and held["tuned_ok"]
    assert held["rejected_score"] == pytest.approx(held["default_score"] + 1.0)
    assert any("the mission's gains kept" in x for x in lines)
    doc = yaml.safe_load(res.gains_path.read_text())
    merged = dict(_data(), **doc)
    assert space.mission_values(Mission.model_validate(merged)) == pytest.approx(start)
    assert "the tuned ones scored" in res.gains_path.read_text()
    assert "the mission's gains kept" in res.report_path.read_text()


def test_a_study_resumes_up_to_its_budget(tmp_path):
    from offboard.studies.tune.run import TuneOptions, run_tune

    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    out = tmp_path / "out"
    opts = TuneOptions(str(mpath), out_dir=str(out), budget=2, jobs=1, search_draws=1,
                       held_out_draws=1)
    first = run_tune(opts)
    assert first.trials_here == 2 and first.trials_total == 2
    url = f"sqlite:///{out / 'study.db'}"
    again = run_tune(replace(opts, budget=4, study=url))
    assert again.trials_here == 2 and again.trials_total == 4
    with pytest.raises(ValueError, match="another mission"):
        run_tune(replace(opts, budget=5, study=url, search_draws=2))  # another objective
    # a study scored by an older version of the objective (the metrics changed since)
    import optuna

    from offboard.studies.tune.search import OBJECTIVE_VERSION

    study = optuna.load_study(study_name=None, storage=url)
    assert study.user_attrs["objective"] == OBJECTIVE_VERSION
    study.set_user_attr("objective", OBJECTIVE_VERSION - 1)
    with pytest.raises(ValueError, match="scored by another version of the objective"):
        run_tune(replace(opts, budget=5, study=url))


def test_ctrl_c_stops_cleanly_with_the_best_gains_written(tmp_path):
    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    out = tmp_path / "out"
    # as from a terminal: SIGINT at its default. Under pytest-xdist the worker ignores SIGINT,
    # and an ignored signal stays ignored in its children (Python then installs no
    # KeyboardInterrupt handler): the tune would never see the Ctrl-C
    proc = subprocess.Popen([sys.executable, "-m", "offboard.cli", "tune", str(mpath),
                             "--out", str(out), "--budget", "500", "--jobs", "2",
                             "--draws", "2"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        seen = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            seen.append(line)
            if line.startswith("trial ") and "best" in line and "(#" in line:
                break
        else:
            pytest.fail("no trial finished: " + "".join(seen[-5:]))
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the workers get it too
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err[-2000:]
    doc = yaml.safe_load((out / "gains.yaml").read_text())
    merged = _data()
    merged.update(doc)
    Mission.model_validate(merged)
    report = (out / "report.md").read_text()
    assert "Stopped before the budget" in report and "--study" in report


# ------------------------------------------------------------------------------ Dask


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([str(exe), *args], cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_workers(address: str, n: int, timeout_s: float = 60.0) -> None:
    from distributed import Client

    with Client(address, timeout=timeout_s, set_as_default=False) as c:
        c.wait_for_workers(n, timeout=timeout_s)


def test_the_same_search_runs_on_a_dask_cluster_on_loopback(tmp_path):
    """offboard tune --cluster, and offboard paper's runs, on a real scheduler and two
    workers started here on loopback (stopped at the end)."""
    from offboard.studies.tune.run import TuneOptions, run_tune

    port = _free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                   "--no-dashboard")]
    try:
        time.sleep(0.5)
        for _ in range(2):
            procs.append(_dask("worker", address, "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--host", "127.0.0.1"))
        _wait_workers(address, 2)
        mpath = tmp_path / "bad.yaml"
        mpath.write_text(BAD_RIG)
        res = run_tune(TuneOptions(str(mpath), out_dir=str(tmp_path / "out"), budget=3,
                                   cluster=address, search_draws=2, held_out_draws=2))
        assert res.trials_total == 3
        held = res.held_out
        worker_pids = {p.pid for p in procs[1:]}
        assert held["pids"] and set(held["pids"]) <= worker_pids  # flown on the workers
        assert "Dask cluster" in res.report_path.read_text()
        # offboard paper's runs take the same path: two robustness runs on the cluster, the
        # same records as in this process
        from offboard.studies import paper
        from offboard.studies.runs import execute, run_all
        from offboard.studies.sweep import DaskCluster

        specs = paper.robust_specs(replace(paper.QUICK, lengths_m=(0.5,), masses_kg=(0.01,),
                                           robust_poke_window_s=3.0, robust_step_window_s=3.0))
        with DaskCluster(address) as ex:
            remote = run_all(specs, executor=ex)
        for spec, r in zip(specs, remote):
            here = execute(spec)
            assert r.spec.run_id == spec.run_id
            assert r.record["derived"] == here.record["derived"]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_cluster_address_checked_before_anything_runs(tmp_path, capsys):
    from offboard import cli

    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    assert cli.main(["tune", str(mpath), "--cluster", "localhost", "--out",
                     str(tmp_path / "o")]) == 2
    assert cli.main(["paper", "--quick", "--cluster", "localhost", "--out",
                     str(tmp_path / "p")]) == 2
    assert "tcp://HOST:8786" in capsys.readouterr().err
    port = _free_tcp_port()  # nothing listens there: one line, exit 2
    assert cli.main(["tune", str(mpath), "--cluster", f"tcp://127.0.0.1:{port}", "--out",
                     str(tmp_path / "o"), "--budget", "1"]) == 2


# ------------------------------------------------------------------------------ --verify


@pytest.mark.e2e
@pytest.mark.fixed_ports
def test_verify_flies_the_tuned_mission_in_real_time_beside_lockstep(tmp_path):
    from fly_helpers import free_udp_ports

    mpath = tmp_path / "rig.yaml"
    mpath.write_text("\n".join("gains: {}" if x.startswith("gains:") else x
                               for x in BAD_RIG.splitlines())  # the shipped gains
                     # not the default 51001: the kernel's ephemeral range, where another
                     # test's socket may hold it (test_paper's realtime flight, once)
                     + f"\nmocap: {{source: vicon, host: 127.0.0.1, port: {free_udp_ports(1)}}}\n")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "tune", str(mpath), "--out",
                        str(out), "--budget", "3", "--jobs", "1", "--draws", "1",
                        "--held-out", "1", "--verify"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode in (0, 1), p.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    v = results["verify"]
    assert v["exit_code"] == 0 and v["realtime"]["ok"], v
    # the same poke, flown in real time and in lockstep, settles alike (within 0.5 s)
    rt, ls = v["realtime"]["raw"]["poke1"], v["lockstep"]["raw"]["poke1"]
    assert not rt["censored"] and not ls["censored"]
    assert abs(rt["settle_s"] - ls["settle_s"]) < 0.5
    report = (out / "report.md").read_text()
    assert "Verified in real time" in report
    for kind in ("realtime", "lockstep"):
        figs = list((out / "verify").glob(f"{kind}-*.png"))
        assert len(figs) == 2 and all(f.name in report for f in figs)


def test_the_grid_check_flies_shipped_and_tuned_gains_and_names_the_targets(tmp_path):
    from offboard.studies.runs import execute
    from offboard.studies.tune import grid

    point = (1, 2.0, 0.01)
    run = grid.run_id(*point)
    # "tuned" gains that are the shipped ones with the swing gains off: slower to settle
    (tmp_path / f"{run}.yaml").write_text("gains: {kp_load: 0.0, kd_load: 0.05}\n")
    specs = grid.check_specs([point], folder=tmp_path)
    assert [s.group for s in specs] == ["default", "tuned"]
    assert specs[1].mission_data["gains"]["kp_load"] == 0.0
    rows = grid.check_rows([execute(s) for s in specs])
    assert len(rows) == 1 and rows[0]["run"] == run
    d, t = rows[0]["default"], rows[0]["tuned"]
    assert rows[0]["t_pend_s"] == pytest.approx(pendulum_period_s(2.0))
    assert d["ok"] and d["poke_ok"] and d["poke_T"] < 1.0  # the shipped gains at L 2 m
    assert t["poke_T"] is None or t["poke_T"] > d["poke_T"]  # swing control off: slower
    text = grid.check_table(rows)
    assert run in text and ("MISS" in text) and "poke <= 1 T" in text
    assert d["arrive_s"] is not None and f"{d['arrive_s']:.2f} / " in text  # the step's arrival
    # with more latency: the mission flown has it, and gains tuned for it are looked up
    lat = grid.check_specs([point], extra_latency_s=0.03, folder=tmp_path)
    assert [s.group for s in lat] == ["default"]  # no <run>-lat30ms.yaml here
    assert lat[0].mission_data["sim"]["mocap"]["latency_s"] == pytest.approx(
        specs[0].mission_data.get("sim", {}).get("mocap", {}).get("latency_s", 0.01) + 0.03)


def test_the_gains_handed_over_are_never_worse_on_the_declared_rig_where_they_can_be():
    """The search lets a candidate 10 % worse on the declared rig through; the final choice
    takes the best of those within 5 % of the mission's gains (the mission's own are one):
    rank's `declared_excess` is how far past that 5 % a candidate is."""
    from offboard.studies.tune.search import rank

    mission = rank(1.50, 0.0, 0)             # the mission's own gains
    faster_but_worse = rank(1.20, 0.03, 7)   # a better score, 3 % slower on the declared rig
    slower_not_worse = rank(1.40, -0.05, 9)
    assert min([mission, faster_but_worse, slower_not_worse]) == slower_not_worse
    assert min([mission, faster_but_worse]) == mission
    assert min([faster_but_worse, rank(1.3, 0.01, 3)]) == faster_but_worse  # none: by score
    assert rank(1.2, None, 4) < rank(1.3, 0.0, 2)   # a study from before: counted as not worse


def test_a_better_score_passed_over_for_the_declared_rig_is_named():
    """The final choice keeps the mission's gains over a better-scoring candidate that is
    slower somewhere on the declared rig; passed_over names that candidate for the user."""
    import optuna
    from optuna.distributions import FloatDistribution
    from offboard.studies.tune.search import best_trial, passed_over

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    dist = {"x": FloatDistribution(0.0, 1.0)}

    def add(value, excess, ok=True):
        study.add_trial(optuna.trial.create_trial(
            params={"x": 0.5}, distributions=dist, value=value,
            user_attrs={"ok": ok, "declared_excess": excess}))

    add(1.15, 0.0)      # trial 0: the mission's gains
    add(1.07, 0.028)    # better score, 0.028 worse on a declared item
    add(1.10, 0.010)
    add(0.90, 0.0, ok=False)  # a draw ruled it out: never offered
    chosen = best_trial(study)
    assert chosen.number == 0
    over = passed_over(study, chosen)
    assert over is not None and over.number == 1
    add(1.00, -0.01)    # now a better one that is nowhere worse exists: nothing passed over
    chosen = best_trial(study)
    assert chosen.number == 4 and passed_over(study, chosen) is None


def _study_of(trials):
    """An in-memory study: trials (value, ok, declared_excess, x, per_item) in order."""
    import optuna
    from optuna.distributions import FloatDistribution

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    for value, ok, excess, x, per in trials:
        study.add_trial(optuna.trial.create_trial(
            params={"kp_xy": x}, distributions={"kp_xy": FloatDistribution(0.1, 10.0)},
            value=value, user_attrs={"ok": ok, "declared_excess": excess, "per_item": per}))
    return study


def test_the_finalists_are_the_best_few_of_the_best_class_and_the_mission_gains():
    from offboard.studies.tune.search import finalists

    study = _study_of([
        (1.30, True, 0.0, 1.0, {}),      # 0: the mission's gains
        (1.10, True, 0.0, 2.0, {}),      # 1
        (1.05, True, 0.02, 3.0, {}),     # 2: over 5 % worse on the declared rig: not offered
        (1.12, True, 0.0, 2.0, {}),      # 3: the same values as 1 (a repeat)
        (1.00, False, 0.0, 4.0, {}),     # 4: a draw ruled it out
        (1.20, True, 0.0, 5.0, {}),      # 5
        (1.25, True, 0.0, 6.0, {}),      # 6
        (1.40, True, 0.0, 7.0, {}),      # 7: worse than the mission's gains on the search draws
    ])
    assert [t.number for t in finalists(study, 2)] == [1, 5, 0]
    assert [t.number for t in finalists(study, 5)] == [1, 5, 6, 0]
    # where only candidates past the 5 % exist, the choice is among them
    only_worse = _study_of([(1.3, False, 0.0, 1.0, {}), (1.1, True, 0.03, 2.0, {}),
                            (1.2, True, 0.01, 3.0, {})])
    assert [t.number for t in finalists(only_worse, 5)] == [1, 2]


def test_validation_hands_on_the_best_on_the_validation_draws(monkeypatch):
    """The search's best did well on its six draws and badly on five more; another finalist
    did best on the five and is the one handed on, whatever its search score. A finalist that
    fails a validation draw is out; a tie goes to the mission's gains."""
    from types import SimpleNamespace

    from offboard.studies.tune import run as tune_run
    from offboard.studies.tune.evaluate import Score
    from offboard.studies.tune.search import best_trial

    study = _study_of([
        (1.30, True, 0.0, 1.0, {}),   # 0: the mission's gains
        (1.00, True, 0.0, 2.0, {}),   # 1: the search's best
        (1.20, True, 0.0, 3.0, {}),   # 2
        (1.02, True, 0.0, 4.0, {}),   # 3
    ])
    on_validation = {0: (True, 1.10), 1: (True, 2.40),    # a late step off the six
                     2: (True, 0.95), 3: (False, 0.50)}   # 3 failed a draw
    flown = {}

    def fake_fly(executor, scenarios, draws, candidates, quantile, **kw):
        flown.update(candidates=candidates, draws=draws)
        return {tag: (Score(on_validation[tag][1], on_validation[tag][0], {}), [])
                for tag in candidates}

    monkeypatch.setattr(tune_run, "fly_candidates", fake_fly)
    setup = SimpleNamespace(scenarios=[SimpleNamespace(mission_data={"vehicles": [{}]})],
                            draw_factor=2.0)
    opts = tune_run.TuneOptions("m.yaml", validation_draws=4, seed=3)
    lines = []
    chosen, val = tune_run._validate(None, setup, study, best_trial(study), opts,
                                     lines.append)
    assert chosen.number == 2 and val["chosen"] == 2 and val["search_best"] == 1
    assert sorted(flown["candidates"]) == [0, 1, 2, 3] and flown["candidates"][0] is None
    assert [d.name for d in flown["draws"]] == [f"validation {i}" for i in range(1, 5)]
    rows = {r["trial"]: r for r in val["rows"]}
    assert rows[1]["validation"] == 2.40 and not rows[3]["ok"]
    assert any("trial 2 chosen, 0.950 on the validation draws" in x for x in lines)
    # a tie with the mission's gains keeps them
    on_validation[0] = (True, 0.95)
    chosen, val = tune_run._validate(None, setup, study, best_trial(study), opts,
                                     lines.append)
    assert chosen.number == 0 and val["chosen"] == 0
    # every finalist failing a validation draw: the search's best, said so
    for k in on_validation:
        on_validation[k] = (False, 1000.0)
    chosen, val = tune_run._validate(None, setup, study, best_trial(study), opts,
                                     lines.append)
    assert chosen.number == 1 and "every finalist failed" in lines[-1]
    # nothing to choose between: the search's best, nothing flown
    flown.clear()
    lone = _study_of([(1.3, False, 0.0, 1.0, {}), (1.0, True, 0.0, 2.0, {})])
    chosen, val = tune_run._validate(None, setup, lone, best_trial(lone), opts, lines.append)
    assert chosen.number == 1 and val is None and not flown
    # nor where no candidate beat the mission's gains on the search draws
    ahead = _study_of([(1.0, True, 0.0, 1.0, {}), (1.1, True, 0.0, 2.0, {})])
    chosen, val = tune_run._validate(None, setup, ahead, best_trial(ahead), opts, lines.append)
    assert chosen.number == 0 and val is None and not flown


def test_per_draw_rows_name_what_binds():
    from offboard.studies.tune.report import per_draw_rows, per_draw_table

    def fl(tag, poke):
        f = _flight(tag, poke1=poke)
        f.raw = {"poke1": {"settle_T": poke, "censored": False}}
        return f

    default = [fl((0, 0, 0), 1.5), fl((0, 0, 1), 2.6)]
    tuned = [fl((0, 0, 0), 0.9), fl((0, 0, 1), 2.2)]   # counted: 0.9 declared, 1.1 the draw
    rows = per_draw_rows(default, tuned, ["s"], ["declared", "search 1"])
    [b] = [r for r in rows if r.get("binds")]
    assert (b["draw"], b["who"], b["count"]) == ("search 1", "tuned", pytest.approx(1.1))
    table = per_draw_table(rows)
    assert "| declared | 1.50 / 0.90 |" in table and "| search 1 | 2.60 / **2.20** |" in table
    # a step's arrival is an item too, shown as its time: here it binds
    late = _flight((0, 0, 1), step1=0.5, step1_arrive=3.0)
    late.raw = {"step1": {"settle_T": 0.7, "censored": False, "arrive_s": None}}
    rows = per_draw_rows([], [fl((0, 0, 0), 0.9), late], ["s"], ["declared", "search 1"])
    [b] = [r for r in rows if r.get("binds")]
    assert (b["item"], b["count"]) == ("s/step1_arrive", pytest.approx(1.5))
    assert "s/step1_arrive [arrival [s]] mission / tuned" in per_draw_table(rows)
    assert "- / **never**" in per_draw_table(rows)


def test_cmaes_starts_at_the_mission_gains_and_a_resumed_study_at_its_best(tmp_path,
                                                                           monkeypatch):
    """--sampler cmaes: CMA-ES from the mission's own gains; on a resumed study (say a TPE
    one) from its best trial so far; its trials are CMA-ES's (one generation in flight)."""
    import optuna

    from offboard.studies.tune import search
    from offboard.studies.tune.run import TuneOptions, run_tune

    made = []
    real = search.make_sampler
    monkeypatch.setattr(search, "make_sampler",
                        lambda name, seed, start: made.append((name, dict(start))) or
                        real(name, seed, start))
    assert isinstance(real("cmaes", 0, {"kp_xy": 1.6}), optuna.samplers.CmaEsSampler)
    with pytest.raises(ValueError, match="sampler: expected one of tpe, cmaes"):
        real("random", 0, {})
    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    opts = TuneOptions(str(mpath), out_dir=str(tmp_path / "out"), budget=6, jobs=1,
                       search_draws=1, held_out_draws=1, seed=0)
    run_tune(opts)
    assert made == [("tpe", space.mission_values(Mission.model_validate(_data())))]
    url = f"sqlite:///{tmp_path / 'out' / 'study.db'}"
    study = optuna.load_study(study_name=None, storage=url)
    best = min((t for t in study.trials if t.user_attrs.get("ok")), key=lambda t: t.value)
    again = run_tune(replace(opts, budget=10, study=url, sampler="cmaes"))
    assert again.trials_here == 4 and again.trials_total == 10
    assert made[-1] == ("cmaes", {**made[0][1], **best.params})
    study = optuna.load_study(study_name=None, storage=url)
    assert all(any(k.startswith("cma:") for k in t.system_attrs)
               for t in study.trials if t.number >= 7)


SETTLE_PER_KD = 25.0  # over the target (1.0) for any kd_load searched (0.05 up)


class _RecordingExecutor:
    """Flies nothing: a flight's poke settles in SETTLE_PER_KD times kd_load, over its target
    (a stand-in for a real flight), and every job asked for is recorded."""

    workers = 2

    def __init__(self):
        self.flown = []

    def map_unordered(self, fn, jobs):
        for k, job in enumerate(jobs):
            self.flown.append(job.tag)
            kd = float(np.ravel(job.mission_data["gains"]["kd_load"])[0])
            yield k, _flight(job.tag, poke1=SETTLE_PER_KD * kd * (1.0 + 0.1 * job.tag[2]))


def test_a_ctrl_c_inside_a_tell_still_stops_as_a_ctrl_c(monkeypatch):
    """The interrupt lands while the storage commits a trial's result: marking the others
    failed then raises too (a broken session), and the Ctrl-C, not that, reaches run_tune
    (which writes the best gains and exits 130). Seen once in a clean-clone run of
    test_ctrl_c_stops_cleanly_with_the_best_gains_written: StorageInternalError, exit 1."""
    import optuna

    from offboard.studies.tune.scenarios import Scenario
    from offboard.studies.tune.search import Setup, make_study, optimise

    data = _data()
    start = space.mission_values(Mission.model_validate(data))
    setup = Setup("bad-rig", (Scenario("s", data, 1.0, "", ref_items={"poke1": 1.0}),),
                  tuple(search_draws(2, 1, 0)), 1.0, space.ranges_for(start), start)
    study = make_study("sqlite:///:memory:", "t", setup, seed=1, resume=False)
    calls = []

    def tell(trial, *args, **kwargs):
        calls.append(kwargs.get("state"))
        if len(calls) == 1:
            raise KeyboardInterrupt            # inside the first result's commit
        raise optuna.exceptions.StorageInternalError("the session is broken")

    monkeypatch.setattr(study, "tell", tell)
    with pytest.raises(KeyboardInterrupt):
        optimise(study, setup, _RecordingExecutor(), budget=4)
    assert calls[0] is None and calls[1:] and all(
        c == optuna.trial.TrialState.FAIL for c in calls[1:])


def test_a_trial_ruled_out_on_the_declared_rig_flies_no_other_draw():
    """Worse than the mission's gains on the declared rig rules a candidate out whatever its
    other draws do: its other draws are never flown, and the survivors are scored on all."""
    import optuna

    from offboard.studies.tune.scenarios import Scenario
    from offboard.studies.tune.search import Setup, make_study, optimise

    data = _data()
    start = space.mission_values(Mission.model_validate(data))
    ranges = space.ranges_for(start)
    draws = tuple(search_draws(3, 1, 0))
    scen = Scenario("s", data, 1.0, "", ref_items={"poke1": SETTLE_PER_KD * start["kd_load"]})
    setup = Setup("bad-rig", (scen,), draws, 1.0, ranges, start)
    study = make_study("sqlite:///:memory:", "t", setup, seed=1, resume=False)
    ex = _RecordingExecutor()
    lines = []
    assert optimise(study, setup, ex, budget=12, progress=lines.append) == 12
    trials = study.trials
    assert len(trials) == 12 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    for t in trials:
        flown = sorted(tag[1:] for tag in ex.flown if tag[0] == t.number)
        worse = t.params["kd_load"] > start["kd_load"] * 1.10 + 1e-9
        assert t.user_attrs["declared_only"] == worse
        assert flown == ([(0, 0)] if worse else [(0, 0), (0, 1), (0, 2)])
        assert t.user_attrs["ok"] == (not worse)
        if not worse:  # the worst draw, the others against twice the target
            kd = SETTLE_PER_KD * t.params["kd_load"]
            assert t.value == pytest.approx(1.2 * max(kd, kd * 1.2 / 2.0))
    assert any(t.user_attrs["declared_only"] for t in trials)
    assert any(not t.user_attrs["declared_only"] for t in trials)
    assert sum("other draws not flown" in x for x in lines) == \
        sum(t.user_attrs["declared_only"] for t in trials)


def test_a_search_flight_skips_the_final_land_and_scores_the_same():
    """Nothing in the final land is scored: the search's flights end where it starts, with
    no "did not finish" and the same items but for the steady trail fitted over less flight
    (measured: 7.60 against 7.57 T_pend, a poke that never settles); a poke still to come
    keeps the land. The scenarios' references are flown the same way, their settles read
    under `REF_SETTLE_MARGIN` (5 % under the search's threshold: no sooner)."""
    from offboard.studies.tune.evaluate import REF_SETTLE_MARGIN

    data = _data()
    full = fly(Job((0, 0, 0), data, _declared().as_dict(), pendulum_period_s(0.5)))
    short = fly(Job((0, 0, 0), data, _declared().as_dict(), pendulum_period_s(0.5),
                    skip_final_land=True))
    assert full.ok and short.ok, (full.failures, short.failures)
    assert short.items == pytest.approx(full.items, rel=0.01) and short.items
    (scen,) = scenarios_for(data)
    low = fly(Job((0, 0, 0), data, _declared().as_dict(), pendulum_period_s(0.5),
                  skip_final_land=True, settle_margin=REF_SETTLE_MARGIN))
    assert scen.ref_items == {k: v for k, v in low.items.items() if k != "height"}
    assert all(scen.ref_items[k] >= short.items[k] for k in scen.ref_items)
    assert short.sim_s == pytest.approx(full.sim_s - 4.0, abs=0.1)   # the 4 s land
    late = _data()
    late["sim"]["disturbances"].append({"at_s": 8.0, "body": "load", "swing_deg": 5})
    f = fly(Job((0, 0, 0), late, _declared().as_dict(), pendulum_period_s(0.5),
                skip_final_land=True))
    assert f.sim_s == pytest.approx(full.sim_s, abs=0.1)  # a poke in the land: flown in full


THREE_RIG = """\
name: tri-rig
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.6,
     hover_thrust: 0.45}
  - {name: q2, mocap_body: quad2, connection: "udpin://0.0.0.0:14541", mass_kg: 0.6,
     hover_thrust: 0.45}
  - {name: q3, mocap_body: quad3, connection: "udpin://0.0.0.0:14542", mass_kg: 0.6,
     hover_thrust: 0.45}
load: {mocap_body: load, mass_kg: 0.15, cable_lengths_m: [1.2, 1.2, 1.2],
       formation_half_angle_deg: 25}
tasks:
  - {kind: takeoff, height_m: 1.2, duration_s: 6}
  - {kind: land, duration_s: 6, swing_control: on}
"""


def test_three_vehicles_get_pokes_their_cables_take():
    """Three cables hold the load with no free pendulum mode: the battery's 15 deg poke slackens
    one for good (every candidate would fail), so the battery pokes smaller, says so, and the
    mission's gains fly it with no slack near a failure."""
    from offboard.studies.tune.draws import search_draws
    from offboard.studies.tune.scenarios import POKE_DEG, SIZING_DRAWS, SLACK_MARGIN

    data = _data(THREE_RIG)
    pokes = scenarios_for(data)[0]
    assert pokes.name == "pokes" and f"{POKE_DEG:g} deg pokes slacken a cable" in \
        pokes.description
    deg = pokes.mission_data["sim"]["disturbances"][0]["swing_deg"]
    assert deg < POKE_DEG   # measured: 3 deg (15 deg: a cable slack for 0.34 s)
    f = fly(Job((0, 0, 0), pokes.mission_data, _declared(3).as_dict(),
                pokes.pendulum_period_s, keep_trace=True))
    assert f.ok, f.failures
    assert max((e["duration_s"] for e in f.record["slack"]), default=0.0) <= SLACK_MARGIN * 0.2
    assert set(f.items) == {"poke1", "poke2", "height"}
    # sized on search draws too (a lighter load, other cables): none fails with these gains
    for d in search_draws(SIZING_DRAWS, 3, 0)[1:]:
        f = fly(Job((0, 0, 0), pokes.mission_data, d.as_dict(), pokes.pendulum_period_s))
        assert f.ok, (d.name, f.failures)


@pytest.mark.parametrize("kp_z", [1.0, 6.0])
def test_the_height_hold_is_scored_and_sags_as_the_hover_thrust_error_over_kp_z(kp_z):
    # a hover thrust 0.55 where 0.5 is declared: the thrust sent buys 0.5 / 0.55 of the force
    # meant, so holding the height takes g (0.55 / 0.5 - 1) = 0.98 m/s^2 more, which eq. 13
    # asks with kp_z times the height error (no z integral here). Nothing else scores z, and a search
    # drifted kp_z to its floor until a held-out draw left the geofence.
    data = _data()
    data["gains"]["kp"][2], data["gains"]["kd"][2] = kp_z, 2.0 * math.sqrt(kp_z)  # critical
    data["gains"]["ki"] = [0.0, 0.0, 0.0]
    t_pend = pendulum_period_s(0.5)
    declared = fly(Job((0, 0, 0), data, _declared().as_dict(), t_pend))
    assert declared.ok and declared.raw["height"]["height_error_m"] < 0.01
    off = fly(Job((0, 0, 0), data, replace(_declared(), hover_thrust_offset=(0.05,)).as_dict(),
                  t_pend, keep_trace=True))
    sag_m = 9.81 * (0.55 / 0.5 - 1) / kp_z
    h = off.record["derived"]["height"]
    assert 0.85 * sag_m <= h["max_error_m"] <= 1.15 * sag_m
    assert off.items["height"] == pytest.approx(h["max_error_m"] / HEIGHT_TARGET_M)
    # the landing (reference falling faster than it is followed) is not counted
    tr = off.trace
    hold = tr.segment == 0
    assert h["max_error_m"] == pytest.approx(
        abs(tr.vehicle_m[0, hold, 2] - tr.vehicle_ref_m[0, hold, 2]).max(), abs=1e-3)
    assert abs(tr.vehicle_m[0, :, 2] - tr.vehicle_ref_m[0, :, 2]).max() > h["max_error_m"]


def test_the_height_hold_is_not_held_to_the_mission_gains_declared_value():
    # centimetres on the declared rig: 5 % worse than that must not rule a candidate out
    [s] = scenarios_for(_data())
    assert "height" in s.description and "height" not in s.ref_items


def test_a_tune_starts_from_gains_files_and_names_a_bad_one(tmp_path, capsys):
    """--start flies each gains file first (a study scored by another objective cannot be
    resumed, its gains can be started from); a file that does not validate exits 2 naming
    its line and field; --draw-factor and --start are in gains.yaml's header."""
    from offboard import cli
    from offboard.studies.tune.run import TuneOptions, run_tune

    mpath = tmp_path / "bad.yaml"
    mpath.write_text(BAD_RIG)
    good = tmp_path / "good.yaml"   # values outside the search's ranges widen them
    good.write_text("gains: {kp: [2.0, 2.0, 4.0], kd: [2.5, 2.5, 3.0], kp_load: 3.0, "
                    "kd_load: 7.5}\ncontrol: {feedforward_lead_s: 0.05}\n")
    res = run_tune(TuneOptions(str(mpath), out_dir=str(tmp_path / "out"), budget=3, jobs=1,
                               search_draws=1, held_out_draws=1, draw_factor=3.0,
                               start_paths=(str(good),)))
    import optuna

    study = optuna.load_study(study_name=None,
                              storage=f"sqlite:///{tmp_path / 'out' / 'study.db'}")
    t1 = study.trials[1]
    assert t1.user_attrs["source"] == str(good)
    assert t1.params["kp_xy"] == 2.0 and t1.params["kd_load"] == 7.5 and \
        t1.params["feedforward_lead_s"] == 0.05
    assert t1.params["kp_z"] == 4.0 and t1.params["ki_xy"] == 0.0   # the rest: the mission's
    head = res.gains_path.read_text().splitlines()[0]
    assert f"--draw-factor 3 --start {good}" in head
    assert "Started from the mission's gains and" in res.report_path.read_text()
    bad = tmp_path / "typo.yaml"
    bad.write_text("gains:\n  kp: [2.0, 2.0, 4.0]\n  kd_lod: 1.0\n")
    code = cli.main(["tune", str(mpath), "--out", str(tmp_path / "o2"), "--budget", "1",
                     "--start", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and f"{bad}:3" in err and "kd_lod" in err
    assert cli.main(["tune", str(mpath), "--draw-factor", "0.5"]) == 2


CLIFF_GAINS = {"kp": [1.2, 1.2, 3.0], "kd": [2.541, 2.541, 2.5], "ki": [0.228, 0.228, 1.2],
               "kp_load": [0.3658, 0.3658], "kd_load": [1.872, 1.872]}


def test_the_declared_reference_is_no_cliff_and_the_undesigned_choices_are_flown():
    """Issue 26's first rig (0.6 kg, L 0.5 m, 50 g, 25 ms) with the gains the design gave it
    while kp_xy had a floor of 1.2 for one vehicle (`CLIFF_GAINS`): their declared poke
    settles under 0.9 deg in 0.80 T_pend only because its last hump peaks right at 0.9 deg
    (1.14 under 0.855 deg, and with the final land flown); against 0.80 every neighbour was
    ruled out. The reference is read 5 % under the threshold, and the pull feedback at 1 (a
    neighbour the tuner flies first) is within 5 % of it there and better on held-out
    draws."""
    from offboard.studies.tune.designed import RigSpec, rig_mission
    from offboard.studies.tune.evaluate import REF_SETTLE_MARGIN, SETTLE_MARGIN
    from offboard.studies.tune.run import neighbours
    from offboard.studies.tune.search import fly_candidates, jobs_for
    from offboard.studies.sweep import InProcess

    data = rig_mission(RigSpec(1, 0.5, 0.05, 0.025, 0.6), CLIFF_GAINS)
    (scen,) = scenarios_for(data)
    designed = space.mission_values(Mission.model_validate(data))
    assert designed["kp_xy"] == 1.2 and designed["kp_load"] == 0.3658
    declared = search_draws(1, 1, 0)
    at = {m: fly(replace(jobs_for([scen], declared, designed, 0,
                                              skip_final_land=True)[0], settle_margin=m))
          for m in (SETTLE_MARGIN, REF_SETTLE_MARGIN)}
    assert at[SETTLE_MARGIN].items["poke1"] < 0.85          # the hump under 0.9 deg
    assert scen.ref_items["poke1"] == at[REF_SETTLE_MARGIN].items["poke1"] > 1.1
    pull = dict(neighbours(designed))["pull 1"]
    assert pull["cable_pull_feedback"] == 1.0 and designed["cable_pull_feedback"] == 0.0
    names, refs = [scen.name], {f"{scen.name}/{k}": v for k, v in scen.ref_items.items()}
    flown = [fly(j) for j in jobs_for([scen], declared, pull, 0, skip_final_land=True)]
    sc = score(flown, names, declared_refs=refs)
    assert sc.ok and sc.declared_excess <= 0.0, sc   # handed over if it scores best
    held = fly_candidates(InProcess(), [scen], held_out_draws(12, 1, 0),
                          {"designed": designed, "pull": pull}, 1.0)
    assert held["designed"][0].ok and held["pull"][0].ok
    assert held["pull"][0].value < held["designed"][0].value - 0.1   # 1.114 against 1.378


def test_a_neighbour_moves_each_of_its_parameters_and_one_that_moves_none_is_left_out():
    from offboard.studies.tune.run import NEIGHBOURS, neighbours

    designed = {"kp_xy": 1.0, "kd_xy": 2.0, "ki_xy": 0.2, "kp_z": 3.0, "kd_z": 2.5, "ki_z": 1.2,
                "kp_load": 0.3, "kd_load": 2.0, "cable_pull_feedback": 0.0,
                "load_offset_adapt_s": 3.0, "feedforward_lead_s": 0.1}
    near = dict(neighbours(designed))
    assert len(near) == len(NEIGHBOURS)
    both = near["pull 1, kd_load x0.8"]
    assert both["cable_pull_feedback"] == 1.0 and both["kd_load"] == pytest.approx(1.6)
    assert {k: v for k, v in both.items() if k not in ("cable_pull_feedback", "kd_load")} == \
        {k: v for k, v in designed.items() if k not in ("cable_pull_feedback", "kd_load")}
    assert near["kp x1.25"]["kp_xy"] == pytest.approx(1.25) and near["kp x1.25"]["kd_xy"] == 2.0
    pulled = dict(designed, cable_pull_feedback=1.0)
    again = dict(neighbours(pulled))
    assert "pull 1" not in again and "pull 1, kd_load x0.8" in again   # kd_load still moves
