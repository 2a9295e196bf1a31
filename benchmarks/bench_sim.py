"""Real-time factor of whole missions in the lockstep simulator (model + mocap + runner).

Usage: python benchmarks/bench_sim.py [--seconds S] [--repeats R] [--parts]
Targets (issue 10, 2-core machine): a 60 s mission runs >= 100x real time with one vehicle
and >= 60x with two (issue 2 asked 20x / 10x). Everything `offboard sim` does is timed: the
plant at 1 ms, Vicon datagrams encoded and decoded at 50 Hz with 1 mm noise, the estimator,
the runner and the controllers at 50 Hz, the trace, the report. The best of R runs is
reported (the machine is shared); "cpu x" is simulated seconds per second of this process's
CPU time, which other processes on a busy machine disturb less than the wall clock.

The mission: take-off, a hold with a 15 deg poke (swing control switched on half-way), a
waypoint to a circle's start, a circle (one vehicle 1.25 rad/s, two 0.75 rad/s, the paper's
rates), land; the hold is stretched so the mission lasts S seconds. Below 45 s only take-off,
the hold and land remain (tests/test_sim_performance.py runs a short one to check it works).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.sim.lockstep import LockstepSim  # noqa: E402
from offboard.mission.loader import parse_mission  # noqa: E402
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config  # noqa: E402
from offboard.analysis.report import build_report  # noqa: E402

TARGETS = {1: 100.0, 2: 60.0}

_VEHICLE = """  - name: q{i}
    mocap_body: quad{i}
    connection: udpin://0.0.0.0:{port}
    mass_kg: 0.5
    hover_thrust: 0.5
"""


def mission_text(n: int, duration_s: float, hold_s: float | None = None) -> str:
    """A mission of about duration_s seconds for n (1 or 2) vehicles."""
    full = duration_s >= 45.0
    takeoff, land = 5.0, 5.0
    omega = 1.25 if n == 1 else 0.75
    circle_s = 3.0 + 2.0 * 3.14159265 / omega + 3.0 if full else 0.0   # spin up, 1 turn, down
    move_s = 6.0 if full else 0.0
    if hold_s is None:
        hold_s = max(duration_s - takeoff - land - circle_s - move_s, 2.0)
    vehicles = "".join(_VEHICLE.format(i=i + 1, port=14540 + i) for i in range(n))
    formation = "  formation_half_angle_deg: 30\n" if n > 1 else ""
    poke_dir = 0 if n == 1 else 90
    tasks = f"""  - kind: takeoff
    height_m: 1.0
    duration_s: {takeoff}
  - kind: hold
    name: poke
    position_m: [0, 0, 1.0]
    duration_s: {hold_s:.3f}
    swing_control: off
    switches:
      - {{at_s: {hold_s / 2:.3f}, swing_control: on}}
"""
    if full:
        tasks += f"""  - kind: waypoint
    name: to-circle
    to_m: [1.0, 0, 1.0]
    duration_s: 4
    hold_s: 2
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: 1.0
    omega_rad_s: {omega}
    revolutions: 1
    spin_up_s: 3
    swing_control: on
"""
    tasks += f"""  - kind: land
    duration_s: {land}
    swing_control: on
"""
    return f"""name: bench{n}
vehicles:
{vehicles}load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [{", ".join(["1.0"] * n)}]
{formation}tasks:
{tasks}sim:
  seed: 1
  disturbances:
    - {{at_s: {takeoff + 1.0}, body: load, swing_deg: 15, direction_deg: {poke_dir}}}
"""


def build_mission(n: int, duration_s: float):
    """The parsed mission, its hold stretched so that it lasts duration_s (timeline known)."""
    first = parse_mission(mission_text(n, duration_s), f"bench{n}.yaml")
    hold = first.tasks[1].duration_s + (duration_s - (first.duration_s or duration_s))
    return parse_mission(mission_text(n, duration_s, hold_s=max(hold, 2.0)), f"bench{n}.yaml")


def run_once(n: int, duration_s: float) -> dict:
    mission = build_mission(n, duration_s)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    r = LockstepSim(flight_plan(mission), plant_params(mission), sim_config(mission)).run()
    build_report(mission.name, mission.vehicle_names, r.trace, r.events, r.disturbances,
                 r.failures, r.sim_time_s, r.wall_time_s)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return {"vehicles": n, "sim_time_s": r.sim_time_s, "wall_time_s": wall,
            "realtime_factor": r.sim_time_s / wall, "cpu_factor": r.sim_time_s / cpu,
            "ok": not r.failures}


def run(duration_s: float = 60.0, repeats: int = 3) -> list[dict]:
    """Best-of-`repeats` figures for one and two vehicles."""
    rows = []
    for n in (1, 2):
        runs = [run_once(n, duration_s) for _ in range(max(repeats, 1))]
        best = max(runs, key=lambda row: row["realtime_factor"])
        best["cpu_factor"] = max(row["cpu_factor"] for row in runs)
        best["target"] = TARGETS[n]
        rows.append(best)
    return rows


def parts(n: int, duration_s: float, repeats: int) -> dict[str, float]:
    """CPU microseconds per control tick spent in each part of a lockstep run (best of
    `repeats`): the model, the mocap frames (sample: true poses -> datagram; deliver: decode ->
    estimator), the estimate, the runner (references, controllers), applying the setpoints,
    the trace and checks, the rest of the loop, and the report."""
    from offboard.core.runner import MissionRunner
    from offboard.sim import lockstep
    from sitl_plant.model import Plant

    spent: dict[str, float] = {}
    hooks = [(Plant, "step_n", "model"), (lockstep.LockstepSim, "_sample_mocap", "sample"),
             (lockstep.LockstepSim, "_deliver_mocap", "deliver"),
             (lockstep.LockstepSim, "_estimate", "estimate"), (MissionRunner, "update", "runner"),
             (lockstep.LockstepSim, "_apply", "apply"), (lockstep.LockstepSim, "_record", "record")]
    saved = [(cls, name, getattr(cls, name)) for cls, name, _ in hooks]

    def timed(f, label):
        def wrapper(*a, **k):
            t0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.process_time() - t0
        return wrapper

    best: dict[str, float] = {}
    try:
        for cls, name, label in hooks:
            setattr(cls, name, timed(getattr(cls, name), label))
        for _ in range(max(repeats, 1)):
            spent.clear()
            mission = build_mission(n, duration_s)
            cpu0 = time.process_time()
            r = LockstepSim(flight_plan(mission), plant_params(mission), sim_config(mission)).run()
            cpu1 = time.process_time()
            build_report(mission.name, mission.vehicle_names, r.trace, r.events, r.disturbances,
                         r.failures, r.sim_time_s, r.wall_time_s)
            spent["report"] = time.process_time() - cpu1
            spent["loop, trace"] = (cpu1 - cpu0) - sum(v for k, v in spent.items()
                                                       if k != "report")
            spent["total"] = time.process_time() - cpu0
            ticks = r.sim_time_s * mission.control.rate_hz
            for k, v in spent.items():
                best[k] = min(best.get(k, float("inf")), v * 1e6 / ticks)
    finally:
        for cls, name, f in saved:
            setattr(cls, name, f)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="mission length, s")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case, best reported")
    ap.add_argument("--parts", action="store_true",
                    help="also print where the CPU time goes, microseconds per control tick")
    args = ap.parse_args(argv)
    rows = run(args.seconds, args.repeats)
    print(f"{'vehicles':>8} {'sim s':>7} {'wall s':>7} {'realtime x':>11} {'cpu x':>7} "
          f"{'target':>7}")
    missed = False
    for r in rows:
        good = r["realtime_factor"] >= r["target"] and r["ok"]
        missed |= not good
        print(f"{r['vehicles']:>8} {r['sim_time_s']:>7.1f} {r['wall_time_s']:>7.2f} "
              f"{r['realtime_factor']:>10.1f}x {r['cpu_factor']:>6.1f}x {r['target']:>6.0f}x "
              f"{'ok' if good else 'MISS'}{'' if r['ok'] else ' (mission failed)'}")
    if args.parts:
        print("\nCPU us per control tick (best of the runs; the wrappers add a little):")
        for n in (1, 2):
            figures = parts(n, args.seconds, args.repeats)
            print(f"{n} vehicle(s): " + ", ".join(f"{k} {v:.0f}" for k, v in figures.items()))
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
