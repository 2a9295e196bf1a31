"""Cost of `gains: auto`: the design per rig (CPU seconds, model evaluations) and one model
evaluation (a poke and a step flown on the five variations), the issue's "< 1 s" budget.

    .venv/bin/python benchmarks/bench_design.py

Each design runs once to warm up (numpy, the lift cache cleared before each timed run so
the period maps are built as a mission's first validation builds them).
"""

from __future__ import annotations

import math
import time

from offboard.core import gain_design as gd

RIGS = (
    ("paper rig (shipped kept)", gd.Rig()),
    ("1 x 0.6 kg, L 0.5 m, 50 g, 25 ms", gd.Rig(vehicle_mass_kg=0.6, cable_length_m=0.5,
                                               load_mass_kg=0.05, latency_s=0.025)),
    ("2 x 0.7 kg, L 0.6 m, 0.12 kg, 20 ms", gd.Rig(n_vehicles=2, vehicle_mass_kg=0.7,
                                                  cable_length_m=0.6, load_mass_kg=0.12,
                                                  latency_s=0.02,
                                                  half_angle_rad=math.radians(30))),
    ("1 x 0.5 kg, L 0.7 m, 0.1 kg, 30 ms, 0.16 s inner",
     gd.Rig(cable_length_m=0.7, load_mass_kg=0.1, latency_s=0.03,
            attitude_time_constant_s=0.16)),
    ("2 x 0.5 kg 28.6 deg apart, that rig (looser pass)",
     gd.Rig(n_vehicles=2, half_angle_rad=0.5, cable_length_m=0.7, load_mass_kg=0.1,
            latency_s=0.03, attitude_time_constant_s=0.16)),
    ("1 x 0.5 kg, L 0.5 m, 0.2 kg, 40 ms", gd.Rig(cable_length_m=0.5, load_mass_kg=0.2,
                                                 latency_s=0.04)),
)


def cpu_s(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def main() -> None:
    rig = RIGS[1][1]
    gains = gd.design(rig).gains  # warm-up; a stable candidate (an unstable one costs less)
    n = 50
    refs = (5.0, 6.0, 6.0)
    t = cpu_s(lambda: [gd._cost(rig, gains, refs, gd.VARIATIONS) for _ in range(n)])
    print(f"one model evaluation (5 variations, poke + step): {1e3 * t / n:.1f} ms CPU")
    for label, rig in RIGS:
        gd._LIFT_CACHE.clear()
        result = None

        def run():
            nonlocal result
            result = gd.design(rig)

        t = cpu_s(run)
        print(f"{label:62s} {t:5.2f} s CPU, {result.evaluations:3d} evaluations")


if __name__ == "__main__":
    main()
