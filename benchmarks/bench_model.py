"""Simulated seconds per wall second of the plant model alone at a 1 ms step.

Usage: python benchmarks/bench_model.py [--seconds S]
Targets (issue 2, 2-core machine): >= 50x for one vehicle, >= 20x for two.
"""

import argparse
import time

from sitl_plant.model import AttitudeTarget, Plant, PlantParams


def realtime_factor(n_vehicles: int, sim_seconds: float) -> float:
    params = PlantParams.paper(n_vehicles)
    plant = Plant.hovering(params, load_position_m=(0.0, 0.0, 1.0), swing_deg=10.0)
    for i in range(n_vehicles):  # a slight tilt so the inner loop and the cables work
        plant.set_target(i, AttitudeTarget((0.9998, 0.02, 0.0, 0.0), 0.52))
    steps = int(sim_seconds / params.dt_s)
    t0 = time.perf_counter()
    for _ in range(steps):
        plant.step()
    return sim_seconds / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case")
    args = ap.parse_args()
    targets = {1: 50.0, 2: 20.0}
    print(f"{'vehicles':>8} {'realtime x':>11} {'target':>7}")
    for n in (1, 2, 4, 8):
        rtf = realtime_factor(n, args.seconds)
        target = targets.get(n)
        mark = "" if target is None else (f"{target:>5.0f}x " + ("ok" if rtf >= target else "MISS"))
        print(f"{n:>8} {rtf:>10.1f}x {mark}")


if __name__ == "__main__":
    main()
