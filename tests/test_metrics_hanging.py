"""Swing with two or more cables is measured from where the load hangs under the vehicles.

Two vehicles whose hover thrusts are off by +-0.03 (the tuner draws up to +-0.05) stand up to
0.3 m apart in height for seconds while their z integrators trim it. That turns the formation
and its load by up to 40 deg from the desired directions, slowly. Measured from the desired
directions (even with the fitted steady trail) that was a "swing" that never settled: with
+-0.047 the tuner scored a poke that settles in 1.1 T_pend as 6.7 T_pend. Measured from the
hanging point it is what it is:
- the lowest point the cables reach (`_lowest_reach`), checked against geometry and against
  every other point the cables reach;
- a flight with that hover error and no poke: no swing, though the raw angle reaches 40 deg;
- the same flight with a poke: the swing is there, peaks, and settles;
- a formation that moves with its load does not hide the swing: the hanging point moves
  only when the vehicles move relative to each other.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.analysis.metrics import (Trace, _lowest_reach, hanging_directions, settle_time_s,
                                       swing_about_trail_deg, swing_angle_deg)
from offboard.studies.tune.draws import Draw, pendulum_period_s
from offboard.studies.tune.evaluate import SETTLE_MARGIN, Job, fly
from offboard.studies.tune.grid import grid_mission

DOWN = np.array([[0.0, 0.0, -1.0]])


def _reach(q, lengths, down=DOWN):
    q = np.asarray(q, float)[:, None, :]
    return _lowest_reach(q, np.asarray(lengths, float), np.asarray(down, float))[0]


def test_one_cable_hangs_straight_down():
    assert np.allclose(_reach([[1.0, 2.0, 3.0]], [0.7]), [1.0, 2.0, 2.3])


def test_two_cables_level_and_tilted():
    # level, 0.5 m apart, 0.5 m cables: 0.433 m below the midpoint
    assert np.allclose(_reach([[-0.25, 0, 1], [0.25, 0, 1]], [0.5, 0.5]),
                       [0.0, 0.0, 1.0 - math.sqrt(0.5 ** 2 - 0.25 ** 2)])
    # one vehicle 0.1 m higher: the load hangs on both cables, lower than the midpoint's drop
    p = _reach([[-0.25, 0, 1.1], [0.25, 0, 1.0]], [0.5, 0.5])
    assert np.linalg.norm(p - [-0.25, 0, 1.1]) == pytest.approx(0.5)
    assert np.linalg.norm(p - [0.25, 0, 1.0]) == pytest.approx(0.5)
    assert p[0] < -0.05 and p[1] == pytest.approx(0.0)  # equidistant: towards the higher one


def test_a_cable_too_long_to_matter_goes_slack():
    # the second vehicle far below: the load hangs straight under the first, the other slack
    p = _reach([[0.0, 0, 2.0], [0.3, 0, 0.5]], [0.5, 1.5])
    assert np.allclose(p, [0.0, 0.0, 1.5])


def test_three_cables_hang_below_the_centre():
    r, length = 0.4, 0.6
    q = [[r * math.cos(a), r * math.sin(a), 1.5] for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
    assert np.allclose(_reach(q, [length] * 3), [0.0, 0.0, 1.5 - math.sqrt(length ** 2 - r ** 2)],
                       atol=1e-9)


def test_too_far_apart_is_nan_and_falls_back_to_the_desired_direction():
    assert np.all(np.isnan(_reach([[-1.0, 0, 1], [1.0, 0, 1]], [0.5, 0.5])))


@pytest.mark.parametrize("n", [2, 3])
def test_no_reachable_point_is_lower(n):
    rng = np.random.default_rng(n)
    for _ in range(40):
        q = rng.uniform(-0.3, 0.3, (n, 3)) + [0, 0, 2.0]
        lengths = rng.uniform(0.4, 0.9, n)
        down = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), -1.0])
        down /= np.linalg.norm(down)
        p = _reach(q, lengths, down[None])
        if np.any(np.isnan(p)):
            continue
        assert np.all(np.linalg.norm(p - q, axis=1) <= lengths + 1e-6)
        # random points the cables reach, none lower along `down`
        cand = p + rng.normal(0, 0.2, (4000, 3))
        ok = np.all(np.linalg.norm(cand[:, None] - q[None], axis=2) <= lengths, axis=1)
        assert np.all(cand[ok] @ down <= p @ down + 1e-9)


def test_a_formation_that_moves_with_its_load_still_shows_the_swing():
    """Two vehicles translate together under a swinging load: the hanging direction does not
    move (it depends only on the vehicles relative to each other)."""
    t = np.arange(0.0, 10.0, 0.02)
    half = 0.25
    drop = math.sqrt(0.5 ** 2 - half ** 2)
    swing_rad = np.radians(10.0) * np.exp(-t / 2.0) * np.sin(2 * math.pi * t / 1.3)
    shift = 0.3 * np.sin(2 * math.pi * t / 1.3)                 # the vehicles chase it
    vehicles = np.stack([np.stack([np.full_like(t, x), shift, np.ones_like(t)], axis=1)
                         for x in (-half, half)])
    hang_pt = np.stack([np.zeros_like(t), shift, 1.0 - np.full_like(t, drop)], axis=1)
    # the load swings across the axis about the line through the two vehicles
    load = hang_pt + np.stack([np.zeros_like(t), drop * np.sin(swing_rad),
                               drop * (1.0 - np.cos(swing_rad))], axis=1)
    rho = load[None] - vehicles
    rho_ref = np.stack([hang_pt - vehicles[0], hang_pt - vehicles[1]])
    trace = Trace(t, load, hang_pt, rho, rho_ref, np.ones((2, len(t))), vehicles, vehicles,
                  np.zeros(len(t), int), np.ones(len(t), bool), np.zeros(len(t), bool))
    hang = hanging_directions(trace)
    assert np.allclose(hang, rho_ref / np.linalg.norm(rho_ref, axis=-1, keepdims=True),
                       atol=1e-6)
    swing, _ = swing_about_trail_deg(trace)
    raw = swing_angle_deg(rho, rho_ref)
    assert np.max(np.abs(swing - raw)) < 0.3
    assert swing.max() > 6.0


def _flight(poke: bool, offset: float = 0.03):
    data = grid_mission(2, 0.5, 0.01)
    if not poke:
        data["sim"]["disturbances"] = []
    t_pend = pendulum_period_s(0.5)
    draw = Draw(name="hover", cable_factor=(1.0, 1.0), hover_thrust_offset=(offset, -offset),
                inner_loop_speed=(1.0, 1.0))
    f = fly(Job((0, 0, 0), data, draw.as_dict(), t_pend, keep_trace=True))
    assert not f.failures, f.failures
    return f


def test_vehicles_at_odds_in_height_turn_the_formation_but_do_not_swing_it():
    tr = _flight(poke=False).trace
    hold = (tr.segment == 0) & ~tr.load_on_floor
    dz = np.abs(tr.vehicle_m[0, :, 2] - tr.vehicle_m[1, :, 2])
    raw = swing_angle_deg(tr.rho_m, tr.rho_ref_m)
    swing, _ = swing_about_trail_deg(tr)
    late = hold & (tr.t_s > 2.0)   # the first second: the load follows the vehicles' sag
    print(f"hold: vehicles up to {dz[hold].max() * 100:.0f} cm apart in height, raw angle "
          f"up to {raw[hold].max():.1f} deg, swing up to {swing[late].max():.2f} deg")
    assert dz[hold].max() > 0.1 and raw[hold].max() > 10.0
    assert swing[late].max() < 1.0


def test_a_poke_under_vehicles_at_odds_still_swings_and_settles():
    f = _flight(poke=True)
    tr = f.trace
    swing, _ = swing_about_trail_deg(tr)
    t0, t1 = 1.0, float(tr.t_s[tr.segment == 0][-1])
    settle = settle_time_s(tr.t_s, swing, t0, t1)
    peak = swing[(tr.t_s >= t0) & (tr.t_s <= t0 + 1.0)].max()
    print(f"poke: peak {peak:.1f} deg, settle {settle} s; scored {f.items}")
    assert peak > 8.0
    assert settle is not None and 0.5 < settle < 4.0
    # the tuner scores the same swing, against its margin under 1 deg
    tuner = settle_time_s(tr.t_s, swing, t0, t1, SETTLE_MARGIN)
    assert f.raw["poke1"]["settle_s"] == pytest.approx(tuner, abs=0.05)
