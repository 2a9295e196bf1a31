"""The flights a candidate is scored on: the mission's own, or a standard battery on its rig.

`scenarios_for(data)`: if the mission, flown once as written, has something to score (a poke
while swing control is on, a step waypoint with swing control on, a circle), it is the one
scenario: its own tasks and pokes, its own start. Otherwise the standard battery on the
mission's rig (its vehicles, load, gains, control, mocap and `sim:` noise, latency and wind),
each starting hovering at the mission's working height:

- ``pokes``: a hold with swing control on and a 15 deg poke of the load in two directions,
  `window_s` after each: one vehicle along x and y; more vehicles across the formation's axis
  one way and the other (the pendulum mode; 15 deg along the axis slackens a cable);
- ``step``: a 1 m step waypoint along x with swing control on, `window_s` to settle;
- ``circle``: the mission's first circle task (two revolutions at most), else a 1 m circle at
  1.25 rad/s (one vehicle) or 0.75 rad/s (more), the paper's, around the geofence's centre.

Windows: four pendulum periods, 4 s at least and 10 s at most: long enough to see a settle
well past the targets (1 and 1.5 T_pend), short enough for hundreds of trials.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Optional

from offboard.studies.tune.draws import pendulum_period_s

LAND_S = 6.0


@dataclass(frozen=True)
class Scenario:
    name: str
    mission_data: dict          # the declared mission (a candidate's gains go into a copy)
    pendulum_period_s: float
    description: str
    ref_arrive_s: Optional[dict] = None  # step key -> arrival with the mission's own gains
    ref_items: Optional[dict] = None     # item -> its value with the mission's gains, declared


def window_s(t_pend_s: float) -> float:
    return float(min(10.0, max(4.0, 4.0 * t_pend_s)))


def _mean_length(data: dict) -> float:
    lengths = [float(x) for x in data["load"]["cable_lengths_m"]]
    return sum(lengths) / len(lengths)


def _first(data: dict, kind: str) -> Optional[dict]:
    return next((t for t in data.get("tasks", []) if t.get("kind") == kind), None)


def _working_height(data: dict) -> float:
    t = _first(data, "takeoff")
    if t is not None:
        return float(t.get("height_m", 1.0))
    start = (data.get("sim") or {}).get("start_position_m")
    return float(start[2]) if start else 1.0


def _variant(base: dict, name: str, tasks: list, start_m, disturbances=()) -> dict:
    d = copy.deepcopy(base)
    d["name"] = name
    d.pop("description", None)
    d["tasks"] = tasks
    sim = dict(d.get("sim") or {})
    sim.update({"start": "hovering", "start_position_m": [float(c) for c in start_m],
                "initial_swing_deg": 0.0, "disturbances": list(disturbances)})
    d["sim"] = sim
    return d


def battery(data: dict) -> list[Scenario]:
    """The standard battery on the mission's rig (see the module docstring)."""
    n = len(data["vehicles"])
    t_pend = pendulum_period_s(_mean_length(data))
    w = window_s(t_pend)
    h = _working_height(data)
    axis = float((data.get("load") or {}).get("formation_axis_deg", 0.0))
    p0 = [0.0, 0.0, h]
    land = {"kind": "land", "duration_s": LAND_S, "swing_control": True}
    base = data.get("name", "mission")
    pokes = _variant(data, f"{base}-tune-pokes", [
        {"kind": "hold", "name": "pokes", "duration_s": 1.0 + 2 * w, "swing_control": True},
        land], p0, [
        {"at_s": 1.0, "body": "load", "swing_deg": 15, "direction_deg": axis + 90.0},
        {"at_s": 1.0 + w, "body": "load", "swing_deg": 15,
         "direction_deg": axis if n == 1 else axis - 90.0}])
    step = _variant(data, f"{base}-tune-step", [
        {"kind": "waypoint", "name": "step", "to_m": [p0[0] + 1.0, p0[1], h], "profile": "step",
         "hold_s": w, "swing_control": True}, land], p0)
    circ = _first(data, "circle")
    if circ is not None:
        centre, ch = [float(c) for c in circ["centre_m"]], float(circ["height_m"])
        r, om = float(circ["radius_m"]), float(circ["omega_rad_s"])
        revs = min(2.0, float(circ.get("revolutions", 2.0)))
        spin = float(circ.get("spin_up_s", 3.0))
        what = f"the mission's circle ({r:g} m at {om:g} rad/s)"
    else:
        fence = ((data.get("control") or {}).get("geofence") or {})
        lo, hi = fence.get("min_m", (-2.5, -2.5, 0)), fence.get("max_m", (2.5, 2.5, 3))
        centre, ch, r = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])], h, 1.0
        om, revs, spin = (1.25 if n == 1 else 0.75), 2.0, 3.0
        what = f"a 1 m circle at {om:g} rad/s"
    circle = _variant(data, f"{base}-tune-circle", [
        {"kind": "circle", "name": "circle", "centre_m": centre, "height_m": ch, "radius_m": r,
         "omega_rad_s": om, "revolutions": revs, "spin_up_s": spin, "swing_control": True},
        land], [centre[0] + r, centre[1], ch])
    return [
        Scenario("pokes", pokes, t_pend, f"hold, two 15 deg pokes, {w:.1f} s windows, swing "
                                         f"control on"),
        Scenario("step", step, t_pend, f"1 m step waypoint along x, {w:.1f} s to settle, "
                                       f"swing control on"),
        Scenario("circle", circle, t_pend, what),
    ]


def _probe(s: Scenario, seed: int):
    """Fly a scenario once on the declared rig (the search's first draw) with the mission's
    own gains."""
    from offboard.studies.tune.draws import search_draws
    from offboard.studies.tune.evaluate import Job, fly

    declared = search_draws(1, len(s.mission_data["vehicles"]), seed)[0]
    f = fly(Job((0, 0, 0), s.mission_data, declared.as_dict(), s.pendulum_period_s))
    if f.invalid:
        raise ValueError(f"scenario {s.name}: {f.invalid}")
    return f


def _with_refs(s: Scenario, probe) -> Scenario:
    """The scenario with its references from the mission's gains on the declared rig: step
    arrival times, and every scored item's value (with the arrivals themselves scored)."""
    # the mission's gains may not arrive within the window: then the window is the reference
    # (a candidate must arrive by then, or pay as one that never does)
    refs = {k: (v.get("arrive_s") or v["window_s"]) for k, v in probe.raw.items()
            if k.startswith("step")}
    from offboard.studies.tune.evaluate import arrive_item

    items = dict(probe.items)
    for k, ref in refs.items():  # the mission's gains against the reference
        items[f"{k}_arrive"] = arrive_item(probe.raw[k].get("arrive_s"), ref)
    return replace(s, ref_arrive_s=refs or None, ref_items=items)


def scenarios_for(data: dict, name: Optional[str] = None, seed: int = 0) -> list[Scenario]:
    """The mission itself if it has something to score (flown once, declared rig, its own
    gains), else the battery. Each keeps its references from that flight."""
    mission = Scenario(name or "mission", copy.deepcopy(data),
                       pendulum_period_s(_mean_length(data)), "")
    probe = _probe(mission, seed)
    if probe.items:
        kinds = sorted({k.rstrip("0123456789") for k in probe.items})
        return [_with_refs(replace(mission, description="the mission's own tasks and pokes "
                                   f"(scored: {', '.join(kinds)})"), probe)]
    return [_with_refs(s, _probe(s, seed)) for s in battery(data)]
