"""The flights a candidate is scored on: the mission's own, or a standard battery on its rig.

`scenarios_for(data)`: if the mission, flown once as written, has something to score (a poke
while swing control is on, a step waypoint with swing control on, a circle), it is the one
scenario: its own tasks and pokes, its own start. Otherwise the standard battery on the
mission's rig (its vehicles, load, gains, control, mocap and `sim:` noise, latency and wind),
each starting hovering at the mission's working height (three or more vehicles: taking off
there and holding 3 s first, `variant`):

- ``pokes``: a hold with swing control on and a 15 deg poke of the load in two directions,
  `window_s` after each: one vehicle along x and y; more vehicles across the formation's axis
  one way and the other (the pendulum mode; 15 deg along the axis slackens a cable). Where the
  mission's own gains, on the declared rig, leave a cable slack for more than half of
  `control.slack_fail_after_s` (the swing measured is then the load's bounce on its cables,
  and a draw could carry that past the sim's window after a poke,
  `lockstep.POKE_SLACK_GRACE_S`), the largest of
  `SMALLER_POKES_DEG` that does not is used, and said in the scenario's description; with
  none, no pokes. That is for three or more vehicles: their cables hold the load with no free
  pendulum mode, so a poke only bumps them (three 0.6 kg vehicles, a 0.15 kg load on 1.2 m
  cables 25 deg from the vertical, the shipped gains: the longest slack 0.34 / 0.22 / 0.16 /
  0.12 / 0.06 s after 15 / 10 / 7 / 5 / 3 deg pokes, which failed at 15 and 10 before that
  window; one and two
  vehicles fly 15 deg with none);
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
LIFT_S = 8.0      # three or more vehicles: the battery's take-off without one in the mission
SETTLE_S = 3.0    # and its hold before what is scored
POKE_DEG = 15.0
SMALLER_POKES_DEG = (10.0, 7.0, 5.0, 3.0)
SLACK_MARGIN = 0.5
# three or more vehicles: a poke is sized on the declared rig and on this many search draws
# (the declared one among them), as a poke that only the declared rig flies without slack
# failed 1-4 of 6 held-out draws whatever the gains (a lighter load, other cables)
SIZING_DRAWS = 4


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


def _lift_s(data: dict) -> float:
    """Three or more vehicles: how long the battery's flights take off (the mission's own
    take-off, else LIFT_S); SETTLE_S of hold follow."""
    t = _first(data, "takeoff")
    return float(t.get("duration_s", LIFT_S)) if t is not None else LIFT_S


def variant(base: dict, name: str, tasks: list, start_m, disturbances=()) -> dict:
    """`base` flying `tasks` from a hover at `start_m` (the load's position), `disturbances`
    at their mission times. Three or more vehicles take off there instead and hold SETTLE_S
    first (the disturbances later by as much): started hovering on a draw's cables, a few %
    off the declared lengths, the vehicles start where those cables put them, centimetres
    off their references, and three cables that hold the load slackened as the controller
    took them there (a third of the held-out draws failed in the first second, whatever the
    gains), which a flight that takes off never sees."""
    d = copy.deepcopy(base)
    d["name"] = name
    d.pop("description", None)
    sim = dict(d.get("sim") or {})
    x, y, z = (float(c) for c in start_m)
    if len(d["vehicles"]) >= 3:
        lift = _lift_s(base)
        tasks = [{"kind": "takeoff", "name": "lift", "height_m": z, "duration_s": lift},
                 {"kind": "hold", "name": "settle", "duration_s": SETTLE_S,
                  "swing_control": True}] + list(tasks)
        disturbances = [dict(dd, at_s=float(dd["at_s"]) + lift + SETTLE_S)
                        for dd in disturbances]
        sim.update({"start": "on_ground", "start_position_m": [x, y, 0.0]})
    else:
        sim.update({"start": "hovering", "start_position_m": [x, y, z]})
    d["tasks"] = tasks
    sim.update({"initial_swing_deg": 0.0, "disturbances": list(disturbances)})
    d["sim"] = sim
    return d


def pokes_scenario(data: dict, swing_deg: float = POKE_DEG) -> Scenario:
    """The battery's hold with two pokes of `swing_deg` (see the module docstring)."""
    n = len(data["vehicles"])
    t_pend = pendulum_period_s(_mean_length(data))
    w = window_s(t_pend)
    axis = float((data.get("load") or {}).get("formation_axis_deg", 0.0))
    land = {"kind": "land", "duration_s": LAND_S, "swing_control": True}
    pokes = variant(data, f"{data.get('name', 'mission')}-tune-pokes", [
        {"kind": "hold", "name": "pokes", "duration_s": 1.0 + 2 * w, "swing_control": True},
        land], [0.0, 0.0, _working_height(data)], [
        {"at_s": 1.0, "body": "load", "swing_deg": swing_deg, "direction_deg": axis + 90.0},
        {"at_s": 1.0 + w, "body": "load", "swing_deg": swing_deg,
         "direction_deg": axis if n == 1 else axis - 90.0}])
    return Scenario("pokes", pokes, t_pend, f"hold, two {swing_deg:g} deg pokes, {w:.1f} s "
                                           f"windows, swing control on")


def battery(data: dict) -> list[Scenario]:
    """The standard battery on the mission's rig (see the module docstring), pokes of
    POKE_DEG (`scenarios_for` makes them smaller where they slacken a cable)."""
    n = len(data["vehicles"])
    t_pend = pendulum_period_s(_mean_length(data))
    w = window_s(t_pend)
    h = _working_height(data)
    p0 = [0.0, 0.0, h]
    land = {"kind": "land", "duration_s": LAND_S, "swing_control": True}
    base = data.get("name", "mission")
    step = variant(data, f"{base}-tune-step", [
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
    circle = variant(data, f"{base}-tune-circle", [
        {"kind": "circle", "name": "circle", "centre_m": centre, "height_m": ch, "radius_m": r,
         "omega_rad_s": om, "revolutions": revs, "spin_up_s": spin, "swing_control": True},
        land], [centre[0] + r, centre[1], ch])
    return [
        pokes_scenario(data),
        Scenario("step", step, t_pend, f"1 m step waypoint along x, {w:.1f} s to settle, "
                                       f"swing control on"),
        Scenario("circle", circle, t_pend, what),
    ]


def _probe(s: Scenario, seed: int):
    """Fly a scenario once on the declared rig (the search's first draw) with the mission's
    own gains; its settles read as the search reads them and at `REF_SETTLE_MARGIN`."""
    from offboard.studies.tune.draws import search_draws
    from offboard.studies.tune.evaluate import REF_SETTLE_MARGIN, Job, fly

    declared = search_draws(1, len(s.mission_data["vehicles"]), seed)[0]
    # flown as the search flies it (without the final land): the references must be the
    # mission's gains' own values there, to the last digit (the steady trail a swing is
    # measured against is fitted over the flight)
    f = fly(Job((0, 0, 0), s.mission_data, declared.as_dict(), s.pendulum_period_s,
                keep_trace=True, skip_final_land=True, ref_settle_margin=REF_SETTLE_MARGIN))
    f.trace = None  # the record (its slack events) is kept, not the trace
    if f.invalid:
        raise ValueError(f"scenario {s.name}: {f.invalid}")
    return f


def _with_refs(s: Scenario, probe) -> Scenario:
    """The scenario with its references from the mission's gains on the declared rig: step
    arrival times, and every scored item's value (with the arrivals themselves scored); the
    settles read at `evaluate.REF_SETTLE_MARGIN`, so that a swing hump peaking right at the
    threshold does not make the reference a cliff no other candidate can meet."""
    # the mission's gains may not arrive within the window: then the window is the reference
    # (a candidate must arrive by then, or pay as one that never does)
    refs = {k: (v.get("arrive_s") or v["window_s"]) for k, v in probe.raw.items()
            if k.startswith("step")}
    from offboard.studies.tune.evaluate import arrive_item

    # the height hold is scored against its target only: a declared rig holds its height
    # within centimetres, and 5 % of that would rule out nearly everything
    items = {k: v for k, v in probe.items_at_ref.items() if k != "height"}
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
    out = []
    for s in battery(data):
        probe = _probe(s, seed)
        if s.name == "pokes":
            s, probe = _pokes_that_fly(data, s, probe, seed)
            if s is None:
                continue
        out.append(_with_refs(s, probe))
    return out


def _slackens(probe, limit: float) -> Optional[str]:
    """Why these pokes slacken a cable too long for a tune (None if they do not): a slack
    failure, or a slack event longer than SLACK_MARGIN of `limit`, the mission's
    control.slack_fail_after_s (the search draws, heavier or with other cables, would make it
    one)."""
    failed = next((f for f in probe.failures if "slack in flight" in f), None)
    if failed is not None:
        return failed.split(": ", 1)[-1]
    longest = max((float(e["duration_s"]) for e in probe.record.get("slack", [])), default=0.0)
    if longest > SLACK_MARGIN * limit:
        return f"a cable slack for {longest:.2f} s, over {SLACK_MARGIN:g} of " \
               f"control.slack_fail_after_s ({limit:g} s)"
    return None


def poke_flies(data: dict, t_pend_s: float, seed: int = 0, declared=None):
    """(why, declared) for the pokes of mission `data` (its own gains): why they slacken a
    cable too long for a tune (`_slackens`) on the declared rig or, three or more vehicles, on
    any of the first SIZING_DRAWS search draws (None if they do not), and the declared rig's
    flight (`_probe`; `declared` if already flown)."""
    from offboard.mission.loader import Mission
    from offboard.studies.tune.draws import search_draws
    from offboard.studies.tune.evaluate import Job, fly

    n = len(data["vehicles"])
    limit = float(Mission.model_validate(data).control.slack_fail_after_s)
    if declared is None:
        declared = _probe(Scenario("pokes", data, t_pend_s, ""), seed)
    why = _slackens(declared, limit)
    for draw in search_draws(SIZING_DRAWS, n, seed)[1:] if n >= 3 and why is None else ():
        f = fly(Job((0, 0, 0), data, draw.as_dict(), t_pend_s, keep_trace=True,
                    skip_final_land=True))
        why = _slackens(f, limit)
        if why is not None:
            why = f"{why} ({draw.name})"
            break
    return why, declared


def largest_poke_deg(make, t_pend_s: float, seed: int = 0,
                     degrees=(POKE_DEG,) + SMALLER_POKES_DEG):
    """(deg, its declared-rig flight): the largest of `degrees` whose mission `make(deg)`
    flies its pokes without a cable slack too long (`poke_flies`), or (None, None)."""
    for deg in degrees:
        why, declared = poke_flies(make(deg), t_pend_s, seed)
        if why is None:
            return deg, declared
    return None, None


def _pokes_that_fly(data: dict, s: Scenario, probe, seed: int):
    """(scenario, probe) with the largest poke the mission's own gains fly without slackening
    a cable too long (`poke_flies`: the declared rig, three or more vehicles search draws
    too): POKE_DEG, else the largest of SMALLER_POKES_DEG; (None, None) if even the smallest
    does. Other failures stay (the search may find gains that do not fail; a slack cable is
    the rig's, not the gains')."""
    why, probe = poke_flies(s.mission_data, s.pendulum_period_s, seed, declared=probe)
    if why is None:
        return s, probe
    deg, probe = largest_poke_deg(lambda x: pokes_scenario(data, x).mission_data,
                                  s.pendulum_period_s, seed, SMALLER_POKES_DEG)
    if deg is None:
        return None, None
    smaller = pokes_scenario(data, deg)
    return replace(smaller, description=f"{smaller.description} ({POKE_DEG:g} deg pokes "
                                        f"slacken a cable of this rig: {why})"), probe
