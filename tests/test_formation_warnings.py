"""`offboard check` warns where a waypoint asks three vehicles or more to accelerate harder
than keeps every cable taut (checks.formation_warnings): the warned move slackens a cable in
the lockstep sim, the duration the warning asks for flies without."""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
import yaml

from offboard.core.formation import taut_accel_limit_m_s2
from offboard.core.trajectories import PEAK_ACCEL_FACTOR, Waypoint
from offboard.mission.checks import formation_warnings
from offboard.mission.loader import Mission
from offboard.studies.tune.designed import RigSpec, _fly, rig_mission, with_sized_pokes
from offboard.studies.tune.draws import search_draws

RIG = RigSpec(3, 0.88, 0.01, 0.019, 0.6)   # 10 g on three 0.88 m cables, 30 deg


@pytest.mark.parametrize("profile", ["minjerk", "smooth", "trapezoid"])
def test_peak_acceleration_factor_is_the_profiles_own(profile):
    w = Waypoint([0, 0, 1], [2.0, 0, 1], duration_s=1.6, profile=profile)
    peak = max(abs(w.update(t).acceleration_m_s2[0]) for t in np.linspace(0, 1.6, 40001))
    assert peak == pytest.approx(PEAK_ACCEL_FACTOR[profile] * 2.0 / 1.6**2, rel=1e-5)


@functools.lru_cache(maxsize=None)
def _study_mission(n: int) -> dict:
    rig = RigSpec(n, RIG.cable_length_m, RIG.load_mass_kg, RIG.latency_s, RIG.vehicle_mass_kg)
    return with_sized_pokes(rig_mission(rig), 5)[0]   # (flies a few draws to size the poke)


def _three(profile="smooth", duration_s=None, speed_m_s=None, n=3):
    """The robustness study's mission on RIG (n vehicles), its 2.83 m step flown as `profile`
    in `duration_s` or at the peak speed `speed_m_s`."""
    data = copy.deepcopy(_study_mission(n))
    for t in data["tasks"]:
        if t["kind"] == "waypoint" and profile != "step":
            t["profile"] = profile
            t.update({"duration_s": duration_s} if duration_s is not None
                     else {"speed_m_s": speed_m_s})
    return data


def test_a_move_past_the_taut_limit_is_warned_with_the_duration_that_keeps_within_it():
    limit = taut_accel_limit_m_s2(3, math.radians(30))
    data = _three(duration_s=2.5)
    found = formation_warnings(Mission.model_validate(data))
    assert len(found) == 1
    loc, text = found[0]
    step = next(i for i, t in enumerate(data["tasks"]) if t["kind"] == "waypoint")
    assert loc == ("tasks", step, "duration_s")
    across = math.dist((1.0, 1.0), (-1.0, -1.0))      # from sim.start_position_m
    asked = PEAK_ACCEL_FACTOR["smooth"] * across / 2.5**2
    least = math.sqrt(PEAK_ACCEL_FACTOR["smooth"] * across / limit)
    assert f"asks up to {asked:.2g} m/s^2" in text and f"{limit:.2g} m/s^2" in text
    assert least == pytest.approx(3.32, abs=0.01) and "duration_s >= 3.4 s" in text
    # at that duration, or given as a peak speed, or as a step, or two vehicles: nothing
    assert formation_warnings(Mission.model_validate(_three(duration_s=3.4))) == []
    assert formation_warnings(Mission.model_validate(_three(profile="step"))) == []
    assert formation_warnings(Mission.model_validate(_faster(_three(duration_s=2.5, n=2)))) \
        == []
    fast = formation_warnings(Mission.model_validate(_faster(_three(speed_m_s=2.5))))
    assert len(fast) == 1 and fast[0][0][-1] == "speed_m_s" and "speed_m_s <= 2.09 " in fast[0][1]
    assert formation_warnings(Mission.model_validate(_faster(_three(speed_m_s=2.05)))) == []


def _faster(data):
    """limits.max_speed_m_s 3 (2 by default) for every vehicle."""
    for v in data["vehicles"]:
        v.setdefault("limits", {})["max_speed_m_s"] = 3.0
    return data


def test_the_warned_move_slackens_a_cable_and_the_asked_duration_does_not():
    declared = search_draws(1, 3, 5)[0]
    warned = _fly(_three(duration_s=2.0), declared)
    assert any("slack in flight" in f for f in warned.failures), warned.failures
    least = math.sqrt(PEAK_ACCEL_FACTOR["smooth"] * math.dist((1, 1), (-1, -1))
                      / taut_accel_limit_m_s2(3, math.radians(30)))
    kept = _fly(_three(duration_s=math.ceil(least * 10) / 10), declared)   # as the warning asks
    assert not kept.failures, kept.failures


def test_offboard_check_names_the_line_and_keeps_exit_0_sim_says_it_too(tmp_path, capsys):
    from offboard.cli import main

    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(_three(duration_s=2.0), sort_keys=False))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    warn = [x for x in out if ": warning: tasks[" in x]
    assert len(warn) == 1, out
    line = next(i for i, x in enumerate(path.read_text().splitlines(), 1)
                if x.strip().startswith("duration_s: 2.0"))
    assert warn[0].startswith(f"{path}:{line}:") and "tasks[3].duration_s" in warn[0]
    # `offboard sim` says it before it flies (and the flight fails as warned)
    assert main(["sim", str(path), "--quiet"]) == 1
    io = capsys.readouterr()
    assert warn[0] in io.err.splitlines() and "FAILED" in io.out
    ok = tmp_path / "ok.yaml"
    ok.write_text(yaml.safe_dump(_three(duration_s=4.0), sort_keys=False))
    assert main(["check", str(ok)]) == 0
    assert not [x for x in capsys.readouterr().out.splitlines() if ": warning: " in x]
