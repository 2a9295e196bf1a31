"""gains: auto: the linearised model's physics, the design's speed, the mission wiring, and
predicted against flown in the lockstep sim on a few rigs (the full sweep:
`python -m offboard.studies.tune.designed`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.core import gain_design as gd
from offboard.mission import auto_gains
from offboard.mission.loader import Mission, parse_mission
from offboard.mission.schema import Gains
from sitl_plant.autopilot import AutopilotGains

ISSUE_RIG = gd.Rig(vehicle_mass_kg=0.6, cable_length_m=0.5, load_mass_kg=0.05, latency_s=0.025)

BASE = """\
name: t
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.6,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.05, cable_lengths_m: [0.5]}
tasks:
  - {kind: takeoff, height_m: 1.0}
  - {kind: hold, position_m: [0, 0, 1.0], duration_s: 10, swing_control: on}
  - {kind: land}
sim:
  mocap: {latency_s: 0.025}
"""


# ------------------------------------------------------------------------ the model

def test_the_inner_loop_model_is_the_plants_with_its_time_constant_as_mean_delay():
    ap = AutopilotGains()
    assert (gd.RATE_P, gd.RATE_I, gd.RATE_D) == (ap.rate_p[0], ap.rate_i[0], ap.rate_d[0])
    for tau in (0.08, 0.125, 0.2):
        a, b, c = gd._inner_loop(tau, 0.02)
        inv = np.linalg.inv(a)
        dc = -c @ inv @ b                      # H(0)
        slope = -c @ inv @ inv @ b             # H'(0)
        assert dc == pytest.approx(1.0, abs=1e-9)
        assert -slope / dc == pytest.approx(tau, rel=1e-9)   # mean delay = 1 / attitude P


def test_without_feedback_the_swing_is_the_pendulum_on_a_free_vehicle():
    """Zero gains: the lifted loop's oscillatory pole is sqrt(g / l (1 + m / m_Q)) (the
    vehicle recoils), undamped but for the load's drag."""
    rig = gd.Rig(vehicle_mass_kg=0.5, load_mass_kg=0.2, cable_length_m=0.8, load_drag_n_s_m=0.0)
    zero = gd.HorizontalGains(0.0, 0.0, 0.0, 0.0, 0.0)
    lift = gd._build_lift(rig, gd.VARIATIONS[0], 0.0, None)
    z = np.linalg.eigvals(lift.closed(zero))
    w = np.abs(np.angle(z)) * rig.rate_hz
    expect = math.sqrt(9.81 / 0.8 * (1 + 0.2 / 0.5))
    k = int(np.argmin(np.abs(w - expect)))
    assert w[k] == pytest.approx(expect, rel=1e-6) and abs(z[k]) == pytest.approx(1.0, abs=1e-9)


def test_delay_costs_damping_and_margin_and_the_sign_of_eq16_damps():
    g = gd.SHIPPED
    near = gd.predict(gd.Rig(cable_length_m=0.5, latency_s=0.01), g)
    late = gd.predict(gd.Rig(cable_length_m=0.5, latency_s=0.03), g)
    assert late.damping < near.damping and late.delay_margin_s < near.delay_margin_s
    assert near.delay_margin_s - late.delay_margin_s == pytest.approx(0.02, abs=0.006)
    rig = gd.Rig()
    undamped = gd.HorizontalGains(1.6, 3.7, 0.3, 0.0, 0.05)
    damped = gd.HorizontalGains(1.6, 3.7, 0.3, 0.0, 1.5)
    # predicted 0.155 against 0.055; the lockstep sim's swing decays as 0.158 against 0.060
    assert gd.predict(rig, damped).damping > gd.predict(rig, undamped).damping + 0.08


MAX_EVALUATIONS = 250   # x 2.8 ms: a design well under the issue's 1 s


def test_the_design_is_fast_deterministic_and_beats_the_shipped_gains_where_they_are_poor():
    gd._LIFT_CACHE.clear()
    a = gd.design(ISSUE_RIG)
    # the cost in model evaluations, not seconds (a CPU-time bound flaked on the busy CI
    # machine: 1.01 s for a design of 0.55 s alone); one evaluation is 2.8 ms and a design
    # 0.30-0.55 s CPU on a quiet machine (benchmarks/bench_design.py)
    assert a.evaluations <= MAX_EVALUATIONS, a.evaluations
    assert gd.design(ISSUE_RIG).gains == a.gains
    ours, shipped = gd.predict(ISSUE_RIG, a.gains), gd.predict(ISSUE_RIG, gd.SHIPPED)
    assert ours.stable and a.robust_damping > 0.05
    assert ours.damping > 2 * shipped.damping and ours.poke_settle_T < 0.6 * shipped.poke_settle_T
    assert ours.delay_margin_s > shipped.delay_margin_s + 0.03


def test_the_shipped_gains_are_kept_where_the_model_says_they_do_the_job():
    """The paper's rig (the shipped gains on target, every variation damped over 0.03): the
    design is the shipped gains (flown: poke 0.72, step 0.93 T_pend; a design the model
    preferred flew 0.76 / 1.65). Where they are off target (the issue's rig) or only just
    stable on a variation (L 1.5 m, 0.2 kg, 30 ms: least damping 0.026), it is designed."""
    paper = gd.design(gd.Rig())
    assert paper.gains == gd.SHIPPED and paper.evaluations == 1
    assert gd.design(ISSUE_RIG).gains != gd.SHIPPED
    marginal = gd.Rig(vehicle_mass_kg=0.8, load_mass_kg=0.2, cable_length_m=1.5, latency_s=0.03,
                      accel_limit_m_s2=gd.accel_limit(5.0, 35.0, 0.8, 0.2))
    assert 0.0 < gd._robust_damping(marginal, gd.SHIPPED, gd.VARIATIONS) < gd.SHIPPED_MIN_DAMPING
    assert gd.design(marginal).gains != gd.SHIPPED


def test_where_the_design_misses_the_targets_it_holds_the_variations_looser(monkeypatch):
    """Two vehicles 28.6 deg apart on 0.7 m, 0.1 kg, a slow inner loop (0.16 s), 30 ms:
    designed against the variations as strictly as elsewhere, the step is predicted at
    2.14 T_pend; held looser (their settles against 4x the targets, damped 0.05) it is on
    target (1.61) and still stable on every one. (One vehicle on that rig: on target at the
    strict stage since its kp may go under 1.2, gain_design.KP_MIN_SINGLE.)"""
    slow = gd.Rig(n_vehicles=2, half_angle_rad=0.5, vehicle_mass_kg=0.5, cable_length_m=0.7,
                  load_mass_kg=0.1, latency_s=0.03, attitude_time_constant_s=0.16)
    looser = gd.design(slow)
    assert looser.evaluations <= MAX_EVALUATIONS, looser.evaluations   # two searches: 186
    p = gd.predict(slow, looser.gains)
    assert p.poke_settle_T <= 1.3 and p.step_settle_T <= 2.0 and looser.robust_damping > 0.0
    monkeypatch.setattr(gd, "RELAXED_FACTOR", gd.VARIATION_FACTOR)
    monkeypatch.setattr(gd, "RELAXED_MIN_DAMPING", gd.MIN_DAMPING)
    strict = gd.design(slow)
    assert gd.predict(slow, strict.gains).step_settle_T > 2.0
    assert strict.robust_damping > looser.robust_damping


# ------------------------------------------------------------------------ the mission

def test_no_gains_or_auto_is_designed_an_empty_mapping_the_defaults_a_mapping_kept():
    none = parse_mission(BASE)
    auto = parse_mission(BASE + "gains: auto\n")
    empty = parse_mission(BASE + "gains: {}\n")
    given = parse_mission(BASE + "gains: {kp_load: 3}\n")
    assert none.gains_auto and auto.gains_auto and not empty.gains_auto
    assert none.gains == auto.gains == auto_gains.designed_gains(auto, Gains)
    h = gd.design(auto_gains.rig_of(auto)).gains
    assert auto.gains.kp[:2] == (pytest.approx(h.kp, rel=1e-3),) * 2
    # z: the same stiffer height loop on every rig, the defaults' for a mapping
    assert (auto.gains.kp[2], auto.gains.kd[2], auto.gains.ki[2]) == auto_gains.AUTO_Z
    assert (empty.gains.kp[2], empty.gains.kd[2], empty.gains.ki[2]) == (3.0, 2.5, 1.2)
    assert empty.gains.kp_load == (7.0, 7.0) and given.gains.kp_load == (3.0, 3.0)
    assert given.gains.kd == empty.gains.kd


def test_the_rig_the_design_sees_is_the_declared_one():
    m = parse_mission(BASE.replace("hover_thrust: 0.5}", "hover_thrust: 0.5,\n"
                                   "     attitude_time_constant_s: 0.2}")
                      + "mocap: {latency_s: 0.03}\n")
    rig = auto_gains.rig_of(m)
    assert (rig.attitude_time_constant_s, rig.latency_s, rig.cable_length_m) == (0.2, 0.03, 0.5)
    two = auto_gains.rig_of(parse_mission(BASE.replace("latency_s: 0.025", "latency_s: 0.02")))
    assert two.latency_s == 0.02   # sim.mocap's when mocap.latency_s is not declared
    from offboard.mission.plan import plant_params

    assert plant_params(m).vehicles[0].autopilot.attitude_p[0] == pytest.approx(5.0)


def test_a_draw_does_not_reach_the_design():
    """The draws add simulated latency; the controller still designs for the declared one."""
    from offboard.mission.yaml_lines import load_located
    from offboard.studies.tune.draws import held_out_draws, with_draw

    data = load_located(BASE).data
    declared = Mission.model_validate(data)
    for draw in held_out_draws(3, 1, 0):
        m = Mission.model_validate(with_draw(data, draw))
        assert m.sim.mocap.latency_s > 0.025 and m.gains == declared.gains


def test_offboard_gains_writes_a_loadable_file_and_check_warns(tmp_path, capsys):
    from offboard.cli import main
    from offboard.mission.gains_file import load_mission_with_gains

    path = tmp_path / "m.yaml"
    path.write_text(BASE + "gains: {kp_load: 7}\n")
    out = tmp_path / "g" / "gains.yaml"
    assert main(["gains", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "designed" in text and "swing damping ratio" in text and "delay margin" in text
    flown = load_mission_with_gains(str(path), str(out))
    designed = auto_gains.designed_gains(parse_mission(BASE), Gains)
    assert flown.gains.kp == designed.kp and flown.gains.kd_load == designed.kd_load
    assert main(["check", str(path)]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if "warning" in x]
    assert len(line) == 1 and "gains.kp_load 7 on L 0.5 m with 25 ms latency" in line[0]
    assert "`gains: auto` predicts" in line[0]
    path.write_text(BASE)
    assert main(["check", str(path)]) == 0
    assert "warning" not in capsys.readouterr().out


def test_the_tuner_does_not_keep_gains_that_trade_the_height_hold():
    from offboard.studies.tune.run import height_traded

    assert not height_traded(0.12, 0.13) and not height_traded(0.12, 0.15)
    assert height_traded(0.12, 0.51)


# ------------------------------------------------------------------------ flown

FLOWN_RIGS = [   # (label, RigSpec fields): the issue's two rigs, not in the repository
    ("issue: n1 0.6 kg, L 0.5 m, 50 g, 25 ms", dict(n_vehicles=1, cable_length_m=0.5,
                                                   load_mass_kg=0.05, latency_s=0.025,
                                                   vehicle_mass_kg=0.6)),
    ("issue: n2 0.7 kg, L 0.6 m, 0.12 kg, 20 ms", dict(n_vehicles=2, cable_length_m=0.6,
                                                      load_mass_kg=0.12, latency_s=0.02,
                                                      vehicle_mass_kg=0.7)),
]


@pytest.mark.parametrize("label,spec", FLOWN_RIGS, ids=[r[0] for r in FLOWN_RIGS])
def test_predicted_settle_is_flown_and_designed_beats_shipped(label, spec):
    from offboard.studies.tune.designed import RigSpec, fly_rig, predicted

    rig = RigSpec(**spec)
    p_auto, _, _ = predicted(rig, "auto")
    p_ship, _, _ = predicted(rig, {})
    auto = fly_rig(rig, "auto")[0]
    ship = fly_rig(rig, {})[0]
    assert not auto.failures and not ship.failures
    # a settle time is a cliff (a last hump just over 1 deg adds half a period); the model has
    # the app's mocap filter and delay and is never optimistic by more than 0.25 T_pend; it
    # may see a last hump the flight keeps under 1 deg (the first rig's poke: a model hump of
    # 1.13 deg at 1.1 T_pend, predicted 1.13, flown 0.79), never more than half a swing
    for flown, pred in ((auto.poke_T, p_auto.poke_settle_T), (auto.step_T, p_auto.step_settle_T)):
        assert pred - 0.5 <= flown <= pred + 0.25, (flown, pred)
    assert ship.poke_T == pytest.approx(p_ship.poke_settle_T, abs=0.4)
    # the issue's targets, no tuning: a 15 deg poke in 1.3 T_pend, the step in 2.0
    assert auto.poke_T <= 1.3 and auto.step_T <= 2.0
    # the model orders the gains as the sim does: the shipped ones are slower on this rig
    assert p_ship.poke_settle_T > p_auto.poke_settle_T and ship.poke_T > auto.poke_T
    assert ship.step_T > auto.step_T
    assert auto.height_m < 0.05


def test_the_design_chooses_by_the_settle_a_flight_measures():
    """The simplex runs on the swing's envelope (smooth in the gains); of every set it tried,
    the design keeps the one best by the last crossing of the threshold, what a flight
    measures. On 0.59 m, 18 g, a 0.42 kg vehicle, the envelope's best set flew the step in
    2.31 T_pend (its envelope said 1.67); the crossing's best flies it in 1.66."""
    from offboard.studies.tune.designed import RigSpec, fly_rig, predicted

    rig = RigSpec(1, 0.59, 0.018, 0.015, 0.42, 0.49, 0.124)
    p, _, _ = predicted(rig, "auto")
    flown = fly_rig(rig, "auto")[0]
    assert not flown.failures
    assert flown.poke_T <= 1.3 and flown.step_T <= 2.0, (flown.poke_T, flown.step_T)
    assert flown.step_T <= p.step_settle_T + 0.25
    # the pure side: the kept set is no worse as flown than any seed the search started from
    r = gd.Rig(vehicle_mass_kg=0.42, cable_length_m=0.59, load_mass_kg=0.018, latency_s=0.015,
               hover_thrust=0.49, attitude_time_constant_s=0.124)
    poke, step, arrive, _ = gd._settles(r, gd.VARIATIONS[:1], gd.SHIPPED,
                                        gd.DESIGN_MARGIN * gd.SETTLE_DEG, gd._window_s(r))[0]
    refs = (poke, step, arrive if math.isfinite(arrive) else gd._window_s(r))
    g, v, _n = gd._search(r, refs, gd.VARIATIONS, 36, gd.VARIATION_FACTOR, gd.MIN_DAMPING)
    assert v == pytest.approx(gd._costs(r, g, refs, gd.VARIATIONS)[1])
    seeds = [gd.SHIPPED] + [gd._from_x(x, gd._low(r)) for x in gd._SEED_GRID]
    assert v <= min(gd._costs(r, s, refs, gd.VARIATIONS)[1] for s in seeds)


def test_one_vehicle_may_soften_its_position_loop_below_a_formations_floor():
    """A 0.43 kg vehicle on 0.55 m with 99 g and 26 ms: with kp_xy held at 1.2 (a formation's
    floor) the design's step settled in 2.06 T_pend (predicted 2.02), off the 2.0 target; one
    vehicle has no formation to hold, its kp may go to 0.8 (flown 1.62). A formation keeps
    1.2."""
    from offboard.studies.tune.designed import RigSpec, fly_rig

    rig = RigSpec(1, 0.55, 0.099, 0.026, 0.43)
    one = gd.design(gd.Rig(vehicle_mass_kg=0.43, cable_length_m=0.55, load_mass_kg=0.099,
                           latency_s=0.026))
    assert gd.KP_MIN_SINGLE <= one.gains.kp < gd.KP_MIN
    two = gd.design(gd.Rig(n_vehicles=2, half_angle_rad=0.5, vehicle_mass_kg=0.43,
                           cable_length_m=0.55, load_mass_kg=0.099, latency_s=0.026))
    assert two.gains.kp >= gd.KP_MIN
    (flown,) = fly_rig(rig, "auto")
    assert not flown.failures and flown.poke_T <= 1.3 and flown.step_T <= 2.0, flown


def test_designed_gains_fly_the_tuners_held_out_draws_of_the_issue_rig():
    """The issue's first rig: the shipped gains never settle some held-out pokes (and swung
    past 45 deg on 2 of 12 in the issue); the designed ones fly every draw and settle each."""
    from offboard.studies.tune.designed import RigSpec, fly_rig

    rig = RigSpec(1, 0.5, 0.05, 0.025, 0.6)
    auto = fly_rig(rig, "auto", held_out=4)
    ship = fly_rig(rig, {}, held_out=4)
    assert all(not f.failures for f in auto)
    worst = max(f.poke_T for f in auto[1:])
    assert worst < 3.0 and worst < max(f.poke_T for f in ship[1:])


def test_three_vehicles_accelerate_no_harder_than_keeps_every_cable_taut(monkeypatch, tmp_path,
                                                                         capsys):
    """The load follows the formation only while a + g e3 stays inside the cables' cone
    (inscribed half-angle b, tan b = tan(alpha) cos(pi / n)): the plan holds each vehicle's
    horizontal acceleration to 0.85 g tan b for three vehicles or more. A 2.83 m raw step on a
    light load at the declared 5 m/s^2 slackened a cable (a held-out draw); at the cap, not."""
    from offboard.core.formation import taut_accel_limit_m_s2
    from offboard.mission.plan import flight_plan
    from offboard.studies.tune.designed import RigSpec, _fly, rig_mission, with_sized_pokes
    from offboard.studies.tune.draws import held_out_draws

    a3 = taut_accel_limit_m_s2(3, math.radians(30))
    assert a3 == pytest.approx(0.85 * 9.81 * math.tan(math.radians(30)) * 0.5)
    assert taut_accel_limit_m_s2(2, 0.5) == math.inf == taut_accel_limit_m_s2(1, 0.0)
    assert taut_accel_limit_m_s2(4, math.radians(30)) > a3
    rig = RigSpec(3, 0.99, 0.039, 0.023, 0.54, 0.51, 0.125)
    data, _deg = with_sized_pokes(rig_mission(rig))
    m = Mission.model_validate(data)
    assert m.load.formation_half_angle_deg == 30
    assert all(v.limits.max_horizontal_accel_m_s2 == pytest.approx(a3)
               for v in flight_plan(m).vehicles)
    two = Mission.model_validate(rig_mission(RigSpec(2, 0.99, 0.039)))
    assert all(v.limits.max_horizontal_accel_m_s2 == 5.0 for v in flight_plan(two).vehicles)
    draw = held_out_draws(6, 3, 0)[3]
    capped = _fly(data, draw)
    assert not capped.failures, capped.failures
    monkeypatch.setattr("offboard.mission.plan.taut_accel_limit_m_s2",
                        lambda n, a: math.inf)   # as before the cap
    uncapped = _fly(data, draw)
    assert any("slack in flight" in f for f in uncapped.failures), uncapped.failures
    assert capped.arrive_s < uncapped.arrive_s + 0.3
    monkeypatch.undo()
    import yaml

    from offboard.cli import main

    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["check", str(path)]) == 0
    notes = [x for x in capsys.readouterr().out.splitlines() if ": note: " in x]
    assert len(notes) == 1 and "held to 2.4 m/s^2" in notes[0] and "q1, q2, q3" in notes[0]


def test_three_vehicles_fly_eq16_softer_and_the_step_arrives(tmp_path, capsys):
    """Three cables fix the load to the formation: `gains: auto` is the shipped gains with
    kp_load 3. On cables a few % apart each vehicle's P pulls its own cable towards a
    direction the others' do not allow; at the shipped 7 the study's 2.83 m step arrived in
    11.6 s on this draw (7.1-7.3 s at 3 on every draw of nine rigs)."""
    from offboard.cli import main
    from offboard.studies.tune.designed import RigSpec, _fly, rig_mission, with_sized_pokes
    from offboard.studies.tune.draws import held_out_draws

    rig = RigSpec(3, 1.79, 0.065, 0.013, 0.56, 0.46, 0.15)
    m = Mission.model_validate(rig_mission(rig))
    assert auto_gains.design_for(m).gains == gd.FORMATION
    assert gd.FORMATION.kp_load == 3.0 and gd.FORMATION.kd_load == gd.SHIPPED.kd_load
    draw = held_out_draws(6, 3, 0)[0]   # as `python -m offboard.studies.tune.designed` flies it
    assert max(draw.cable_factor) - min(draw.cable_factor) > 0.05
    data, _deg = with_sized_pokes(rig_mission(rig, "auto"))
    auto, shipped = _fly(data, draw), _fly(dict(data, gains={}), draw)
    print(f"three vehicles, {draw.name}: step arrives in {auto.arrive_s} s (auto), "
          f"{shipped.arrive_s} s (shipped)")
    assert not auto.failures and not shipped.failures, (auto.failures, shipped.failures)
    assert auto.arrive_s < 8.0
    assert shipped.arrive_s is None or shipped.arrive_s > auto.arrive_s + 2.0
    path = tmp_path / "m3.yaml"
    import yaml

    path.write_text(yaml.safe_dump(rig_mission(rig), sort_keys=False))
    assert main(["gains", str(path)]) == 0
    text = capsys.readouterr().out
    assert "three vehicles or more" in text and "swing damping ratio" not in text
