"""Draws of what the user does not know exactly about the rig, and the one place they are flown.

A `Draw` is one possible truth: the load heavier or lighter than declared, the cables a little
longer or shorter, each vehicle's hover thrust off, its inner loop faster or slower, more mocap
latency and noise, dropped frames, gusts. The controller keeps believing the mission; only the
simulated plant and mocap fly the draw. Ranges (`UNKNOWNS`, issue 10):

- load mass x0.7 .. x1.3; each cable x0.95 .. x1.05;
- each vehicle's hover thrust declared -0.05 .. +0.05;
- each vehicle's inner loop (roll/pitch attitude gain) x0.7 .. x1.5 as fast;
- mocap latency +0 .. +20 ms, noise x1 .. x2, dropout 0 .. 5 %, gusts 0 .. 0.5 m/s.

`search_draws` are what the optimiser scores against: the declared rig, then a Latin
hypercube over the ranges (every range cut in as many strata as there are draws, one draw in
each). Not the corner where every unknown is at its worst at once: measured on the grid point
L 0.5 m, m_L 0.01 kg, the shipped gains never settle a poke there and the best of 60 trials
that counted the corner took 4.0 T_pend, at the price of the declared rig (2.3 T against the
shipped gains' 1.45 T). `held_out_draws` come from another stream of the same
seed and are never seen by the search: the report's headline figures are flown on them.
`validation_draws`, a third stream, choose among the search's best few (run.py): six draws
pick a candidate that does well on them and less well elsewhere, more draws for every trial
would cost every trial.

`with_draw` is the single function that maps a draw onto what the simulator flies: the
mission's `sim.truth` and simulated mocap.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Optional
from typing import Sequence

import numpy as np

UNKNOWNS = {  # name: (low, high) of the factor or offset, as issue 10 states them
    "load_mass_factor": (0.7, 1.3),
    "cable_factor": (0.95, 1.05),
    "hover_thrust_offset": (-0.05, 0.05),
    "inner_loop_speed": (0.7, 1.5),
    "latency_add_s": (0.0, 0.020),
    "noise_factor": (1.0, 2.0),
    "dropout": (0.0, 0.05),
    "gust_m_s": (0.0, 0.5),
}


@dataclass(frozen=True)
class Draw:
    """One possible truth of the rig, relative to what the mission declares.

    Per-vehicle and per-cable entries are tuples in the order of the mission's vehicles;
    a tuple shorter than the rig repeats its last entry.
    """

    name: str = "declared"
    load_mass_factor: float = 1.0
    cable_factor: tuple[float, ...] = (1.0,)
    hover_thrust_offset: tuple[float, ...] = (0.0,)
    inner_loop_speed: tuple[float, ...] = (1.0,)
    latency_add_s: float = 0.0
    noise_factor: float = 1.0
    dropout: float = 0.0
    gust_m_s: float = 0.0
    seed: Optional[int] = None  # noise and gust seed; None: the mission's own sim.seed

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Draw":
        d = dict(d)
        for k in ("cable_factor", "hover_thrust_offset", "inner_loop_speed"):
            d[k] = tuple(float(x) for x in d[k])
        return cls(**d)

    def describe(self) -> str:
        def many(xs, spec):
            return "/".join(format(x, spec) for x in xs)

        return (f"load x{self.load_mass_factor:.2f}, cable x{many(self.cable_factor, '.3f')}, "
                f"hover {many(self.hover_thrust_offset, '+.3f')}, "
                f"inner loop x{many(self.inner_loop_speed, '.2f')}, "
                f"latency +{1000 * self.latency_add_s:.0f} ms, noise x{self.noise_factor:.2f}, "
                f"dropout {100 * self.dropout:.1f} %, gust {self.gust_m_s:.2f} m/s")


def _at(xs: Sequence[float], i: int) -> float:
    return float(xs[min(i, len(xs) - 1)])


def latin_draws(n: int, n_vehicles: int, rng: np.random.Generator, prefix: str) -> list[Draw]:
    """n draws on a Latin hypercube over `UNKNOWNS` (each range cut in n strata, one draw in
    each stratum of every dimension)."""
    if n <= 0:
        return []
    dims = ["load_mass_factor", "latency_add_s", "noise_factor", "dropout", "gust_m_s"]
    dims += [f"cable_factor{i}" for i in range(n_vehicles)]
    dims += [f"hover_thrust_offset{i}" for i in range(n_vehicles)]
    dims += [f"inner_loop_speed{i}" for i in range(n_vehicles)]
    u = (np.stack([rng.permutation(n) for _ in dims], axis=1) + rng.random((n, len(dims)))) / n
    out = []
    for k in range(n):
        vals = {}
        for j, name in enumerate(dims):
            base = name.rstrip("0123456789")
            lo, hi = UNKNOWNS[base]
            vals.setdefault(base, []).append(lo + (hi - lo) * float(u[k, j]))
        out.append(Draw(f"{prefix}{k + 1}", load_mass_factor=vals["load_mass_factor"][0],
                        cable_factor=tuple(vals["cable_factor"]),
                        hover_thrust_offset=tuple(vals["hover_thrust_offset"]),
                        inner_loop_speed=tuple(vals["inner_loop_speed"]),
                        latency_add_s=vals["latency_add_s"][0],
                        noise_factor=vals["noise_factor"][0], dropout=vals["dropout"][0],
                        gust_m_s=vals["gust_m_s"][0], seed=int(rng.integers(0, 2**31 - 1))))
    return out


def search_draws(n: int, n_vehicles: int, seed: int) -> list[Draw]:
    """The declared rig, then n - 1 Latin-hypercube draws (n >= 1)."""
    rng = np.random.default_rng([seed, 1])
    declared = Draw("declared", cable_factor=(1.0,) * n_vehicles,
                    hover_thrust_offset=(0.0,) * n_vehicles,
                    inner_loop_speed=(1.0,) * n_vehicles)  # the mission's own seed too
    return [declared] + latin_draws(n - 1, n_vehicles, rng, "search ")


def held_out_draws(n: int, n_vehicles: int, seed: int) -> list[Draw]:
    """n Latin-hypercube draws from a stream the search never uses."""
    return latin_draws(n, n_vehicles, np.random.default_rng([seed, 2]), "held-out ")


def validation_draws(n: int, n_vehicles: int, seed: int) -> list[Draw]:
    """n Latin-hypercube draws from a third stream: neither the search's nor the held-out."""
    return latin_draws(n, n_vehicles, np.random.default_rng([seed, 3]), "validation ")


def with_draw(data: dict, draw: Draw) -> dict:
    """The mission data with the draw flown: written into `sim.truth` (relative to the truth
    the mission already states, else to what it declares) and the simulated mocap, wind and
    seed of `sim:`. The controller keeps seeing the declared mission; the pokes' swing_deg are
    on the true rig (`sim_config` sizes them on the truth).

    The single place a draw meets the simulator.
    """
    from offboard.mission.loader import Mission

    m = Mission.model_validate(data)
    truth = m.sim.truth
    vehicles = []
    for i, v in enumerate(m.vehicles):
        t = truth.vehicles[i] if truth.vehicles else None
        hover = t.hover_thrust if t is not None and t.hover_thrust is not None else \
            v.hover_thrust
        tc = t.attitude_time_constant_s if t is not None and \
            t.attitude_time_constant_s is not None else v.attitude_time_constant_s
        entry = {} if t is None else t.model_dump(exclude_none=True)
        entry["hover_thrust"] = min(0.95, max(0.05, hover + _at(draw.hover_thrust_offset, i)))
        entry["attitude_time_constant_s"] = min(1.0, max(0.04, tc / _at(draw.inner_loop_speed,
                                                                        i)))
        vehicles.append(entry)
    load = truth.load.model_dump(exclude_none=True)
    mass = truth.load.mass_kg if truth.load.mass_kg is not None else m.load.mass_kg
    lengths = truth.load.cable_lengths_m or m.load.cable_lengths_m
    load["mass_kg"] = mass * draw.load_mass_factor
    load["cable_lengths_m"] = [min(5.0, max(0.2, L * _at(draw.cable_factor, i)))
                               for i, L in enumerate(lengths)]
    out = copy.deepcopy(data)
    # the latency the controller's `gains: auto` designs for is the declared one, whatever
    # the draw's simulated stream has
    from offboard.mission.auto_gains import declared_latency_s

    out["mocap"] = dict(out.get("mocap") or {}, latency_s=declared_latency_s(m))
    sim = dict(out.get("sim") or {})
    sim["truth"] = {"vehicles": vehicles, "load": load}
    mocap = dict(sim.get("mocap") or {})
    mocap["latency_s"] = m.sim.mocap.latency_s + draw.latency_add_s
    mocap["noise_m"] = min(0.05, m.sim.mocap.noise_m * draw.noise_factor)
    mocap["dropout"] = min(0.5, max(m.sim.mocap.dropout, draw.dropout))
    sim["mocap"] = mocap
    if draw.gust_m_s > 0:
        wind = dict(sim.get("wind") or {})
        wind["gust_m_s"] = max(m.sim.wind.gust_m_s, draw.gust_m_s)
        sim["wind"] = wind
    if draw.seed is not None:
        sim["seed"] = int(draw.seed)
    out["sim"] = sim
    return out


def pendulum_period_s(length_m: float, g: float = 9.81) -> float:
    """T_pend = 2 pi sqrt(L / g)."""
    return 2.0 * math.pi * math.sqrt(length_m / g)
