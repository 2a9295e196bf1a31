"""Two vehicles: eq. 16's P against where the load hangs under the pair at its heights.

`formation.rho_refs_as_hung` (pure) and what it does in flight: a pair at different heights
(their hover thrusts off in opposite directions, before the z integrators trim it) no longer
chases the load that hangs towards the higher vehicle. (The controller's side,
`VehicleReference.rho_hang_m`, is tested in test_control.py.)"""

import math

import numpy as np
import pytest

from offboard.core.formation import (Formation, lowest_point_under_two, rho_refs_as_hung,
                                     vehicle_references)
from offboard.core.trajectories import Hold


def test_the_lowest_point_under_two_is_on_both_cables_and_below_them():
    p = lowest_point_under_two((1.0, 0.0, 1.0), (-1.0, 0.0, 1.0), math.sqrt(2), math.sqrt(2),
                               (0.0, 0.0, -1.0))
    assert p == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    p0, p1 = np.array([0.9, 0.2, 2.6]), np.array([-0.8, -0.1, 2.2])
    x = lowest_point_under_two(p0, p1, 1.6, 1.7, (0.0, 0.0, -1.0))
    assert np.linalg.norm(x - p0) == pytest.approx(1.6) and np.linalg.norm(x - p1) == \
        pytest.approx(1.7)
    assert x[2] < min(p0[2], p1[2]) - 1.0
    # no point of the circle where both spheres meet is lower along "down"
    e = (p1 - p0) / np.linalg.norm(p1 - p0)
    a = (np.dot(x - p0, e))
    c = p0 + a * e
    u = np.cross(e, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(e, u)
    r = np.linalg.norm(x - c)
    lows = [c[2] + r * (math.cos(t) * u[2] + math.sin(t) * v[2]) for t in np.linspace(0, 6.3, 500)]
    assert x[2] <= min(lows) + 1e-9
    assert lowest_point_under_two(p0, p1, 0.5, 0.5, (0, 0, -1)) is None      # cannot reach
    assert lowest_point_under_two(p0, p0 + [0, 0, 1.0], 1.0, 1.0, (0, 0, -1)) is None


def _pair(length_m=1.7):
    f = Formation((length_m, length_m), half_angle_rad=math.radians(30.0), axis_rad=0.3)
    refs = vehicle_references(f, Hold((1.0, 1.0, 1.0)), 0.0)
    return f, refs


def test_the_cable_references_are_eq_23s_where_the_pair_sits_as_its_references_do():
    f, refs = _pair()
    at = [r.position_m for r in refs]
    same = rho_refs_as_hung(f, refs, at)
    for got, r in zip(same, refs):
        assert got == pytest.approx(r.rho_m, abs=1e-9)
    moved = rho_refs_as_hung(f, refs, [np.asarray(p) + [0.4, -0.3, 0.2] for p in at])
    for got, r in zip(moved, refs):      # the pair moved as one: still a swing to damp
        assert got == pytest.approx(r.rho_m, abs=1e-9)
    one = Formation(1.0)
    assert rho_refs_as_hung(one, vehicle_references(one, Hold((0, 0, 1)), 0.0), [(0, 0, 2)]) \
        is None


def test_a_pair_at_different_heights_gets_the_cables_to_where_the_load_hangs():
    """Vehicle 0 0.2 m up, vehicle 1 0.2 m down: both references end where the load hangs."""
    f, refs = _pair()
    p = [np.asarray(refs[0].position_m) + [0, 0, 0.2], np.asarray(refs[1].position_m) - [0, 0, 0.2]]
    got = rho_refs_as_hung(f, refs, p)
    hung = [p[i] + np.asarray(got[i]) for i in range(2)]
    assert hung[0] == pytest.approx(hung[1], abs=1e-9)          # one point for both cables
    assert [np.linalg.norm(got[i]) for i in range(2)] == pytest.approx([1.7, 1.7])
    axis = np.array([math.cos(0.3), math.sin(0.3), 0.0])      # towards vehicle 0, the higher
    shift = float(np.dot(hung[0] - np.array([1.0, 1.0, 1.0]), axis))
    assert 0.2 < shift < 0.5                                   # 0.4 m apart in height
    # only the heights count: the pair pulled apart (as a swing along the axis does under a
    # heavy load) is still eq. 23's, for eq. 16 to see
    apart = [np.asarray(refs[0].position_m) + 0.1 * axis,
             np.asarray(refs[1].position_m) - 0.1 * axis]
    for got, r in zip(rho_refs_as_hung(f, refs, apart), refs):
        assert got == pytest.approx(r.rho_m, abs=1e-9)
    # the cables cannot both reach: eq. 23's references stand
    far = [np.asarray(refs[0].position_m) + [0.0, 0.0, 3.0], refs[1].position_m]
    assert rho_refs_as_hung(f, refs, far) is None


def test_a_pair_with_hover_thrusts_off_either_way_holds_without_drifting(monkeypatch):
    """Lockstep, two vehicles on 1.68 m cables with 13 g, hovering start, the true hover
    thrusts -0.042 and +0.033 off the declared: they part by 0.3-0.4 m in height before their
    z integrators trim it. Measured before: the formation drifted 1.06 m in 3.4 s, out of the
    study's geofence (the same with the shipped gains); now 0.33 m (the poke). Flown with the
    schema's z gains: `gains: auto`'s stiffer ones trim the heights sooner (0.64 m with eq.
    23's references alone), which is not what this is about."""
    import offboard.core.runner as runner
    import offboard.mission.auto_gains as auto_gains

    monkeypatch.setattr(auto_gains, "AUTO_Z", (3.0, 2.5, 1.2))
    from offboard.studies.tune.designed import RigSpec, rig_mission
    from offboard.studies.tune.draws import Draw, pendulum_period_s
    from offboard.studies.tune.evaluate import Job, fly

    data = rig_mission(RigSpec(2, 1.68, 0.013, 0.011, 0.9, 0.49, 0.156), "auto")
    data["control"]["geofence"] = {"min_m": [-9, -9, -0.3], "max_m": [9, 9, 6]}
    draw = Draw("apart", 0.85, (0.952, 0.986), (-0.042, 0.033), (0.85, 1.16), 0.001)

    def worst_before_the_step():
        f = fly(Job((0, 0, 0), data, draw.as_dict(), pendulum_period_s(1.68), keep_trace=True,
                    settle_margin=1.0))
        tr = f.trace
        err = np.linalg.norm((np.asarray(tr.vehicle_m) - np.asarray(tr.vehicle_ref_m))[:, :, :2],
                             axis=2).max(axis=0)
        step = next(i for i, t in enumerate(data["tasks"]) if t["kind"] == "waypoint")
        return f, float(err[np.asarray(tr.segment) < step].max())

    f, now = worst_before_the_step()
    assert f.ok and now < 0.4, (f.failures, now)
    monkeypatch.setattr(runner, "rho_refs_as_hung", lambda *a: None)   # eq. 23's rho_des
    _, before = worst_before_the_step()
    assert before > 0.8, before


def test_a_pair_with_hover_thrusts_off_a_tenth_either_way_is_trimmed_before_a_cable_is_lost(
        monkeypatch):
    """Lockstep, two vehicles on 0.69 m cables with 8 g, hovering start, the true hover
    thrusts +0.046 and -0.050 off the declared 0.44: with the schema's z gains the vehicles
    part by 0.58 m in height within 1.2 s and the lower cable, nearly slack, goes past 45 deg
    off its reference (a failure); `gains: auto`'s stiffer height loop (auto_gains.AUTO_Z)
    trims the hover thrusts before that."""
    import offboard.mission.auto_gains as auto_gains
    from offboard.studies.tune.designed import RigSpec, rig_mission, with_sized_pokes
    from offboard.studies.tune.draws import Draw, pendulum_period_s
    from offboard.studies.tune.evaluate import Job, fly

    data, _ = with_sized_pokes(rig_mission(RigSpec(2, 0.69, 0.01, 0.027, 0.53, 0.44, 0.125),
                                           "auto"), 10)
    draw = Draw("apart", 0.8, (0.987, 0.982), (0.046, -0.050), (1.10, 1.07), 0.0078, 1.36,
                0.029, 0.086, 1179086387)

    def flown():
        f = fly(Job((0, 0, 0), data, draw.as_dict(), pendulum_period_s(0.69), keep_trace=True,
                    settle_margin=1.0))
        v = np.asarray(f.trace.vehicle_m)
        return f, float(np.abs(v[0, :, 2] - v[1, :, 2]).max())

    f, split = flown()
    assert f.ok and split < 0.45, (f.failures, split)
    monkeypatch.setattr(auto_gains, "AUTO_Z", (3.0, 2.5, 1.2))       # the schema's
    f, split = flown()
    assert not f.ok and split > 0.5, (f.failures, split)
