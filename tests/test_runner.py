"""Mission runner: task sequencing, reference continuity, swing-control gating, failsafes."""

import math

import numpy as np
import pytest

from offboard.core.control import PositionPidGains, SwingPdGains
from offboard.core.formation import Formation
from offboard.core.runner import (BodyEstimate, FlightPlan, MissionRunner, SystemEstimate, TaskSpec,
                             VehicleSpec)

DT = 0.02


def plan(tasks, n=1):
    vehicles = tuple(VehicleSpec(f"q{i + 1}", 0.5, 0.5) for i in range(n))
    formation = Formation((1.0,) * n, half_angle_rad=math.radians(30) if n > 1 else 0.0)
    return FlightPlan(vehicles, 0.022, formation, PositionPidGains(), SwingPdGains(),
                      tuple(tasks), feedforward_lead_s=0.1)


def perfect(tick, n=1, load_stale=False):
    """An estimate equal to the reference (the vehicles fly it exactly)."""
    if not tick.vehicle_refs:
        return None
    vs = tuple(BodyEstimate(r.position_m, r.velocity_m_s) for r in tick.vehicle_refs)
    load = tick.vehicle_refs[0].position_m + tick.vehicle_refs[0].rho_m
    return SystemEstimate(vs, BodyEstimate(load, np.zeros(3), load_stale))


def fly(runner, est, seconds, n=1, load_stale=False):
    ticks, t = [], 0.0
    t = getattr(runner, "_t_test", 0.0)
    for _ in range(int(round(seconds / DT))):
        tick = runner.update(t, est)
        ticks.append(tick)
        est = perfect(tick, n, load_stale) or est
        t += DT
    runner._t_test = t
    return ticks, est


def on_ground(n=1):
    vs = tuple(BodyEstimate((0.0, 0.0, 0.0), (0, 0, 0)) for _ in range(n))
    return SystemEstimate(vs, BodyEstimate((0.0, 0.0, 0.0), (0, 0, 0)))


def hanging(vehicle_z_m=2.0, load_z_m=1.0):
    """One vehicle at rest, its load hanging at rest below it."""
    return SystemEstimate((BodyEstimate((0, 0, vehicle_z_m), (0, 0, 0)),),
                          BodyEstimate((0, 0, load_z_m), (0, 0, 0)))


TAKEOFF = TaskSpec("takeoff", "up", False, (), {"height_m": 1.0, "duration_s": 4.0})
LAND = TaskSpec("land", "down", True, (), {"duration_s": 4.0})


def test_tasks_run_in_order_with_continuous_references():
    tasks = [TAKEOFF,
             TaskSpec("hold", "h", True, (), {"duration_s": 2.0}),
             TaskSpec("waypoint", "w", True, (), {"to_m": (1.0, 0.0, 1.0), "duration_s": 3.0,
                                                  "profile": "smooth", "hold_s": 1.0}),
             LAND]
    runner = MissionRunner(plan(tasks))
    ticks, _ = fly(runner, on_ground(), 16.0)
    names = [e["name"] for t in ticks for e in t.events if e["kind"] == "task"]
    assert names == ["up", "h", "w", "down"]
    refs = np.array([t.load_ref_m for t in ticks if not t.finished])
    steps = np.linalg.norm(np.diff(refs, axis=0), axis=1)
    assert steps.max() < 0.05  # no jump between tasks (smooth profiles)
    assert ticks[-1].finished
    assert ticks[-1].setpoints[0].thrust == pytest.approx(0.1, abs=0.05)  # thrust_min idle


def test_swing_control_gated_while_load_on_floor_and_by_mocap():
    tasks = [TaskSpec("takeoff", "up", True, (), {"height_m": 1.0, "duration_s": 4.0}),
             TaskSpec("hold", "h", True, (), {"duration_s": 3.0})]
    runner = MissionRunner(plan(tasks))
    ticks, est = fly(runner, on_ground(), 1.0)
    assert all(t.swing_requested and not t.swing_on for t in ticks)  # load still on the floor
    ticks, est = fly(runner, est, 4.0)
    assert ticks[-1].swing_on
    ticks, _ = fly(runner, est, 0.5, load_stale=True)
    assert not ticks[-1].swing_on and ticks[-1].swing_requested
    texts = [e["text"] for t in ticks for e in t.events]
    assert "load not seen: swing control off" in texts


def test_operator_switch_lasts_until_next_task_or_timed_switch():
    tasks = [TaskSpec("hold", "a", False, ((2.0, True),), {"duration_s": 4.0}),
             TaskSpec("hold", "b", False, (), {"duration_s": 2.0})]
    runner = MissionRunner(plan(tasks))
    hover = hanging()
    ticks, est = fly(runner, hover, 1.0)
    assert not ticks[-1].swing_on
    runner.set_swing_control(True, 1.0)
    ticks, est = fly(runner, est, 0.5)
    assert ticks[-1].swing_on
    runner.set_swing_control(False, 1.5)
    ticks, est = fly(runner, est, 1.0)  # the timed switch at 2 s turns it on again
    assert ticks[-1].swing_on
    runner.set_swing_control(False, 2.5)
    ticks, est = fly(runner, est, 1.0)
    assert not ticks[-1].swing_on
    ticks, est = fly(runner, est, 1.0)  # task b: its own setting (off)
    assert ticks[-1].task_name == "b" and not ticks[-1].swing_on


def test_circle_gets_an_entry_move_and_starts_on_its_circle():
    tasks = [TaskSpec("hold", "h", True, (), {"duration_s": 1.0}),
             TaskSpec("circle", "c", True, (), {"centre_m": (0.0, 0.0), "height_m": 1.0,
                                                "radius_m": 1.0, "omega_rad_s": 1.0,
                                                "revolutions": 1.0, "spin_up_s": 2.0})]
    runner = MissionRunner(plan(tasks))
    hover = SystemEstimate((BodyEstimate((0.5, 0.0, 2.0), (0, 0, 0)),),
                           BodyEstimate((0.5, 0.0, 1.0), (0, 0, 0)))
    ticks, _ = fly(runner, hover, 12.0)
    names = [e["name"] for t in ticks for e in t.events if e["kind"] == "task"]
    assert names == ["h", "c (entry)", "c"]
    first_circle = next(t for t in ticks if t.task_kind == "circle")
    assert first_circle.load_ref_m[:2] == pytest.approx([1.0, 0.0], abs=1e-6)
    entry = [t for t in ticks if t.task_name == "c (entry)"]
    assert entry[-1].load_ref_m[:2] == pytest.approx([1.0, 0.0], abs=1e-3)


def test_two_vehicle_circle_starts_where_the_pair_is_radial():
    tasks = [TaskSpec("hold", "h", True, (), {"duration_s": 0.5}),
             TaskSpec("circle", "c", True, (), {"centre_m": (0.0, 0.0), "height_m": 1.0,
                                                "radius_m": 1.0, "omega_rad_s": 0.75,
                                                "revolutions": 1.0, "spin_up_s": 2.0})]
    runner = MissionRunner(plan(tasks, n=2))
    off = 1.0 * math.sin(math.radians(30))
    hover = SystemEstimate((BodyEstimate((off, 2.0, 1.87), (0, 0, 0)),
                            BodyEstimate((-off, 2.0, 1.87), (0, 0, 0))),
                           BodyEstimate((0.0, 2.0, 1.0), (0, 0, 0)))
    ticks, _ = fly(runner, hover, 20.0, n=2)
    circle = [t for t in ticks if t.task_kind == "circle"]
    p0 = circle[0].load_ref_m
    # formation axis 0 (along x): the circle starts at phase 0 or pi, on the x axis
    assert abs(p0[1]) < 1e-6 and abs(abs(p0[0]) - 1.0) < 1e-6


def test_request_land_sets_the_load_down_then_finishes():
    tasks = [TaskSpec("hold", "h", True, (), {"duration_s": 100.0})]
    runner = MissionRunner(plan(tasks))
    hover = hanging()
    ticks, est = fly(runner, hover, 1.0)
    runner.request_land(1.0, "operator")
    ticks, _ = fly(runner, est, 8.0)
    kinds = [t.task_kind for t in ticks]
    assert "land" in kinds and ticks[-1].finished
    landed = [t for t in ticks if t.task_kind == "land"]
    assert landed[-1].vehicle_refs[0].position_m[2] == pytest.approx(0.0, abs=0.02)
    assert any(e["kind"] == "land" for t in ticks for e in t.events)


def test_failsafe_hold_keeps_the_reference_and_drops_swing_control():
    tasks = [TaskSpec("waypoint", "w", True, (), {"to_m": (2.0, 0.0, 1.0), "duration_s": 4.0,
                                                 "profile": "smooth"})]
    runner = MissionRunner(plan(tasks))
    hover = hanging()
    ticks, est = fly(runner, hover, 2.0)
    here = ticks[-1].load_ref_m.copy()
    runner.request_hold(2.0, "partner left offboard")
    ticks, _ = fly(runner, est, 1.0)
    assert ticks[-1].task_name == "failsafe hold"
    assert ticks[-1].load_ref_m == pytest.approx(here, abs=0.05)
    assert not ticks[-1].swing_on


def test_a_hold_a_few_mm_away_moves_gently():
    """Mocap noise puts the start a few mm off the hold point: the move must stay gentle."""
    tasks = [TaskSpec("hold", "h", True, (), {"position_m": (0.003, 0.0, 1.0),
                                              "duration_s": 3.0})]
    runner = MissionRunner(plan(tasks))
    hover = hanging()
    ticks, _ = fly(runner, hover, 2.5)
    worst = max(np.linalg.norm(t.vehicle_refs[0].acceleration_m_s2) for t in ticks)
    assert worst < 0.05
    tilt = max(math.degrees(math.acos(-t.vehicle_refs[0].rho_m[2] /
                                      np.linalg.norm(t.vehicle_refs[0].rho_m))) for t in ticks)
    assert tilt < 0.5


def test_a_load_on_the_floor_in_flight_switches_swing_control_off_and_says_so():
    # mid-hold the load is measured on the floor (the vehicles sagged under a load heavier
    # than declared): its cable is no pendulum, so eq. 16 stops until it is in the air again
    tasks = [TaskSpec("hold", "h", True, (), {"duration_s": 6.0})]
    runner = MissionRunner(plan(tasks))
    hover = hanging()
    ticks, _ = fly(runner, hover, 1.0)
    assert ticks[-1].swing_on
    sagged = hanging(1.0, 0.01)
    t = runner._t_test
    down = [runner.update(t + k * DT, sagged) for k in range(10)]
    assert not down[-1].swing_on and down[-1].swing_requested
    texts = [e["text"] for tk in down for e in tk.events]
    assert "the load is on the floor in flight: swing control off" in texts
    up = [runner.update(t + (10 + k) * DT, hover) for k in range(20)]
    assert up[-1].swing_on
    assert "the load is in the air again" in [e["text"] for tk in up for e in tk.events]


def test_circle_errors_measured_after_the_first_turn_or_after_the_spin_up_of_a_single_turn():
    """The report's circle error window: from the end of the first revolution (the paper's
    steady circle); a circle of one turn has none after it, so from its spin-up's end (it was
    from the task's end: an empty window reported as 0 m, which the tuner scored as perfect)."""
    from offboard.core.runner import _first_revolution_s
    from offboard.core.trajectories import Circle

    one = Circle((0, 0), 1.0, 0.6, 1.0, revolutions=1, spin_up_s=4.0)
    assert _first_revolution_s(one) == pytest.approx(4.0)
    two = Circle((0, 0), 1.0, 0.6, 1.0, revolutions=2, spin_up_s=4.0)
    t1 = _first_revolution_s(two)
    phase = two.phase_rad
    assert 4.0 < t1 < two.duration_s
    assert abs(phase(t1)[0] - phase(0.0)[0]) == pytest.approx(2 * math.pi, abs=1e-6)
