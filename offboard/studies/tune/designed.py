"""`gains: auto` flown: designed against shipped gains on rigs, in lockstep, declared and drawn.

A rig (`RigSpec`: vehicles, their mass, cable, load, mocap latency) becomes the robustness
study's mission (a 15 deg poke while holding, sized down for three vehicles as the tuner's
are, then the paper's 2.83 m step, swing control on, hovering start, three vehicles taking off
first; `grid.grid_mission`) with the mission's own swing limit (45 deg) and the gains to fly
(`auto`, `{}` the shipped ones, or a mapping). `fly_rig` flies it on the declared rig and on
the tuner's held-out draws and returns settle times in T_pend, arrivals, height errors and
failures.

    python -m offboard.studies.tune.designed [--held-out N] [--quick]

prints the sweep: the robustness grid and rigs not in the repository, designed against
shipped, predicted beside flown, and the design's time.
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from dataclasses import dataclass
from typing import Optional, Sequence

from offboard.studies.tune.draws import Draw, held_out_draws, pendulum_period_s, search_draws


@dataclass(frozen=True)
class RigSpec:
    n_vehicles: int
    cable_length_m: float
    load_mass_kg: float
    latency_s: float = 0.01
    vehicle_mass_kg: float = 0.5
    hover_thrust: float = 0.5
    attitude_time_constant_s: float = 0.125

    @property
    def label(self) -> str:
        return (f"n{self.n_vehicles} m_Q {self.vehicle_mass_kg:g} L {self.cable_length_m:g} "
                f"m_L {self.load_mass_kg:g} lat {1000 * self.latency_s:.0f}ms")


PAPER_RIG = RigSpec(1, 1.0, 0.022)
GRID = tuple(RigSpec(n, L, m) for n in (1, 2) for L in (0.5, 2.0) for m in (0.01, 0.2))
GRID_LATE = tuple(RigSpec(r.n_vehicles, r.cable_length_m, r.load_mass_kg, 0.04) for r in GRID)
NEW_RIGS = (   # not in the repository: the two, and others across its ranges
    RigSpec(1, 0.5, 0.05, 0.025, 0.6),
    RigSpec(2, 0.6, 0.12, 0.020, 0.7),
    RigSpec(1, 1.5, 0.2, 0.030, 0.8),
    RigSpec(2, 2.0, 0.01, 0.010, 0.5),
    RigSpec(1, 0.7, 0.1, 0.030, 0.5, attitude_time_constant_s=0.16),
    RigSpec(3, 1.2, 0.15, 0.015, 0.6),
)


def rig_mission(rig: RigSpec, gains="auto") -> dict:
    """The robustness study's mission on `rig`, flying `gains` (plain data)."""
    from offboard.studies.tune.grid import grid_mission

    d = copy.deepcopy(grid_mission(min(rig.n_vehicles, 2), rig.cable_length_m,
                                   rig.load_mass_kg))
    template = d["vehicles"][0]
    d["vehicles"] = [dict(template, name=f"q{i + 1}", mocap_body=f"quad{i + 1}",
                          connection=f"udpin://0.0.0.0:{14540 + i}",
                          mass_kg=rig.vehicle_mass_kg, hover_thrust=rig.hover_thrust,
                          attitude_time_constant_s=rig.attitude_time_constant_s)
                     for i in range(rig.n_vehicles)]
    d["load"]["cable_lengths_m"] = [rig.cable_length_m] * rig.n_vehicles
    if rig.n_vehicles == 1:
        d["load"].pop("formation_half_angle_deg", None)
        d["load"].pop("formation_axis_deg", None)
    d["control"]["swing_limit_deg"] = 45.0
    sim = d["sim"]
    sim["mocap"] = dict(sim.get("mocap") or {}, latency_s=rig.latency_s)
    d["gains"] = copy.deepcopy(gains)
    d["name"] = f"rig-{rig.label.replace(' ', '-')}"
    if rig.n_vehicles >= 3:   # taking off first, as the tuner's battery does (scenarios.variant)
        from offboard.studies.tune.scenarios import variant

        d = variant(d, d["name"], d["tasks"], sim["start_position_m"], sim["disturbances"])
    return d


@dataclass
class Flown:
    """One flight's figures: settle in T_pend (inf: not in its window), arrival s, height
    error m, failures."""

    draw: str
    poke_T: float
    step_T: float
    arrive_s: Optional[float]
    height_m: float
    failures: list


def _fly(data: dict, draw: Draw) -> Flown:
    from offboard.studies.tune.evaluate import Job, fly

    t_pend = pendulum_period_s(sum(data["load"]["cable_lengths_m"]) /
                               len(data["load"]["cable_lengths_m"]))
    f = fly(Job((0, 0, 0), data, draw.as_dict(), t_pend, settle_margin=1.0))

    def settle(key):
        r = f.raw.get(key) or {}
        return math.inf if r.get("censored", True) else float(r["settle_T"])

    return Flown(draw.name, settle("poke1"), settle("step1"),
                 (f.raw.get("step1") or {}).get("arrive_s"),
                 float((f.raw.get("height") or {}).get("height_error_m", math.nan)),
                 list(f.failures))


def with_sized_pokes(data: dict, seed: int = 0) -> tuple[dict, Optional[float]]:
    """Three or more vehicles: their cables hold the load with no free pendulum, and a poke
    slackens one whatever the gains, more the larger it is. Sized as the tuner sizes its pokes
    (`scenarios.largest_poke_deg`, with the shipped gains): (mission data, poke deg, None for
    no poke). One or two vehicles: as they are."""
    from offboard.studies.tune.scenarios import POKE_DEG, largest_poke_deg

    if len(data["vehicles"]) < 3:
        return data, POKE_DEG

    def poked(deg, gains=None):
        d = copy.deepcopy(data)
        d["sim"]["disturbances"] = [dict(x, swing_deg=deg) for x in d["sim"]["disturbances"]]
        if gains is not None:
            d["gains"] = gains
        return d

    t_pend = pendulum_period_s(sum(data["load"]["cable_lengths_m"]) /
                               len(data["load"]["cable_lengths_m"]))
    deg, _flown = largest_poke_deg(lambda x: poked(x, {}), t_pend, seed)
    if deg is None:
        d = copy.deepcopy(data)
        d["sim"]["disturbances"] = []
        return d, None
    return poked(deg), deg


def fly_rig(rig: RigSpec, gains="auto", held_out: int = 0, seed: int = 0,
            pool=None) -> list[Flown]:
    """The declared rig, then `held_out` of the tuner's held-out draws (on `pool`, an
    executor with `map`, if given). Three or more vehicles: pokes sized by
    `with_sized_pokes`."""
    data, _deg = with_sized_pokes(rig_mission(rig, gains), seed)
    draws = search_draws(1, rig.n_vehicles, seed)[:1] + held_out_draws(held_out,
                                                                       rig.n_vehicles, seed)
    if pool is None:
        return [_fly(data, d) for d in draws]
    return list(pool.map(_fly, [data] * len(draws), draws))


def predicted(rig: RigSpec, gains="auto"):
    """(prediction, horizontal gains, design time s) of the model for the rig's mission."""
    from offboard.core import gain_design as gd
    from offboard.mission import auto_gains
    from offboard.mission.loader import Mission

    t0 = time.perf_counter()
    m = Mission.model_validate(rig_mission(rig, gains))
    spent = time.perf_counter() - t0
    h = auto_gains.horizontal_of(m.gains)
    return gd.predict(auto_gains.rig_of(m), h), h, spent


def _fmt(x: Optional[float]) -> str:
    return "  -  " if x is None or not math.isfinite(x) else f"{x:5.2f}"


def _summary(flights: Sequence[Flown]) -> str:
    decl, rest = flights[0], flights[1:]
    fails = sum(1 for f in flights if f.failures)
    worst = lambda k: max((getattr(f, k) for f in rest), default=math.nan)  # noqa: E731
    return (f"poke {_fmt(decl.poke_T)} step {_fmt(decl.step_T)} arrive {_fmt(decl.arrive_s)} "
            f"h {decl.height_m:4.2f} | held-out worst poke {_fmt(worst('poke_T'))} step "
            f"{_fmt(worst('step_T'))} h {worst('height_m'):4.2f} failed {fails}/{len(flights)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m offboard.studies.tune.designed",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--held-out", type=int, default=12, help="held-out draws per rig")
    ap.add_argument("--quick", action="store_true", help="the issue's two rigs only")
    ap.add_argument("--rigs", choices=("all", "grid", "new"), default="all")
    ap.add_argument("--jobs", type=int, default=2, help="parallel flights")
    args = ap.parse_args(argv)
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    rigs = [PAPER_RIG]
    if args.rigs in ("all", "grid"):
        rigs += list(GRID) + list(GRID_LATE)
    if args.rigs in ("all", "new"):
        rigs += list(NEW_RIGS)
    if args.quick:
        rigs = list(NEW_RIGS[:2])
    for rig in rigs:
        print(rig.label, flush=True)
        for name, gains in (("designed", "auto"), ("shipped", {})):
            p, h, spent = predicted(rig, gains)
            flights = fly_rig(rig, gains, args.held_out, pool=pool)
            print(f"  {name:8s} kp {h.kp:.3g} kd {h.kd:.3g} kp_load {h.kp_load:.3g} kd_load "
                  f"{h.kd_load:.3g}" + (f" (designed in {spent:.2f} s)" if gains == "auto"
                                        else ""))
            print(f"    predicted zeta {p.damping:.2f} poke {_fmt(p.poke_settle_T)} step "
                  f"{_fmt(p.step_settle_T)} margin {1000 * p.delay_margin_s:.0f} ms")
            print(f"    flown     {_summary(flights)}", flush=True)
            for f in flights:
                if f.failures:
                    print(f"      {f.draw}: {f.failures[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
