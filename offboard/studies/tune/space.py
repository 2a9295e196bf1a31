"""What `offboard tune` searches: the outer loop's gains and the feed-forward lead.

Eleven numbers (x and y share a value; the controller treats the two axes alike): `gains.kp`,
`kd`, `ki` for x/y and for z, `kp_load`, `kd_load`, `cable_pull_feedback`,
`load_offset_adapt_s` and `control.feedforward_lead_s`. Each has a search range inside the
mission schema's (gains > 0 or >= 0 as the schema says, the pull feedback 0..1, the offset
estimate 0..10 s with 0 off, the lead 0..0.3 s) and the controller's
own bounds (`offboard.core.control`: kp, kd, kp_load, kd_load <= 20, ki <= 10); the positive
gains are searched on a log scale. The pull feedback is the one structural choice among them:
with heavy loads on short cables it decides more than any gain (one vehicle, L 0.5 m, m_L
0.2 kg on 0.5 kg, tunes of the declared rig alone: step settle 1.68 T_pend without it in 400
trials, 1.50 with it fixed at 1 in 150; the robust tune's declared poke / step 1.31 / 2.14 ->
1.11 / 1.65 T_pend), on long cables it is slower, so it is searched rather than fixed. The
offset estimate brings the load onto its goal where the draws' cables are not as declared
(two vehicles). A mission whose own value lies
outside a range widens that range to include it, so the mission's gains are always a point
of the search (trial 0).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import yaml


@dataclass(frozen=True)
class Param:
    name: str       # search name
    section: str    # mission section: "gains" or "control"
    field: str      # field in that section
    axes: str       # "xy", "z", "xy2" (the 2-vector of the swing gains) or "" (scalar)
    low: float
    high: float
    log: bool
    unit: str


PARAMS: tuple[Param, ...] = (
    Param("kp_xy", "gains", "kp", "xy", 0.3, 8.0, True, "1/s^2"),
    Param("kd_xy", "gains", "kd", "xy", 0.5, 10.0, True, "1/s"),
    Param("ki_xy", "gains", "ki", "xy", 0.0, 1.5, False, "1/s^3"),
    Param("kp_z", "gains", "kp", "z", 1.0, 10.0, True, "1/s^2"),
    Param("kd_z", "gains", "kd", "z", 0.5, 8.0, True, "1/s"),
    Param("ki_z", "gains", "ki", "z", 0.0, 1.5, False, "1/s^3"),
    Param("kp_load", "gains", "kp_load", "xy2", 0.0, 20.0, False, "1/s^2"),
    Param("kd_load", "gains", "kd_load", "xy2", 0.05, 6.0, True, "1/s"),
    Param("cable_pull_feedback", "gains", "cable_pull_feedback", "", 0.0, 1.0, False, "-"),
    Param("load_offset_adapt_s", "gains", "load_offset_adapt_s", "", 0.0, 10.0, False, "s"),
    Param("feedforward_lead_s", "control", "feedforward_lead_s", "", 0.0, 0.3, False, "s"),
)
BY_NAME = {p.name: p for p in PARAMS}


def mission_values(mission) -> dict[str, float]:
    """The search point of a validated mission (x stands for x/y)."""
    g, c = mission.gains, mission.control
    return {"kp_xy": float(g.kp[0]), "kd_xy": float(g.kd[0]), "ki_xy": float(g.ki[0]),
            "kp_z": float(g.kp[2]), "kd_z": float(g.kd[2]), "ki_z": float(g.ki[2]),
            "kp_load": float(g.kp_load[0]), "kd_load": float(g.kd_load[0]),
            "cable_pull_feedback": float(g.cable_pull_feedback),
            "load_offset_adapt_s": float(g.load_offset_adapt_s),
            "feedforward_lead_s": float(c.feedforward_lead_s)}


def ranges_for(start: dict[str, float], more: Sequence[dict[str, float]] = ()
               ) -> dict[str, tuple[float, float]]:
    """Each parameter's range, widened to include the mission's own value (and those of the
    other candidates to start from, `more`)."""
    out = {}
    for p in PARAMS:
        lo, hi = p.low, p.high
        for point in (start, *more):
            v = point.get(p.name)
            if v is not None:
                lo, hi = min(lo, v), max(hi, v)
        out[p.name] = (lo, hi)
    return out


def suggest(trial, ranges: dict[str, tuple[float, float]]) -> dict[str, float]:
    """One candidate from an Optuna trial."""
    return {p.name: float(trial.suggest_float(p.name, *ranges[p.name], log=p.log))
            for p in PARAMS}


def sections(values: dict[str, float]) -> dict[str, dict]:
    """The `gains:` and `control:` entries of a candidate, as mission data."""
    v = {k: float(x) for k, x in values.items()}
    gains = {"kp": [v["kp_xy"], v["kp_xy"], v["kp_z"]],
             "kd": [v["kd_xy"], v["kd_xy"], v["kd_z"]],
             "ki": [v["ki_xy"], v["ki_xy"], v["ki_z"]],
             "kp_load": [v["kp_load"], v["kp_load"]],
             "kd_load": [v["kd_load"], v["kd_load"]],
             "cable_pull_feedback": v["cable_pull_feedback"],
             "load_offset_adapt_s": v["load_offset_adapt_s"]}
    return {"gains": gains, "control": {"feedforward_lead_s": v["feedforward_lead_s"]}}


def with_values(mission_data: dict, values: Optional[dict[str, float]]) -> dict:
    """mission_data with the candidate's gains and lead (None: unchanged). Other gains
    (integral_limit_m_s2) and control fields stay the mission's."""
    d = copy.deepcopy(mission_data)
    if values is None:
        return d
    for key, entries in sections(values).items():
        cur = d.get(key)
        # `gains: auto` (or none): the candidate names every gain the design would, the rest
        # are the schema's defaults either way
        cur = dict(cur) if isinstance(cur, dict) else {}
        cur.update(entries)
        d[key] = cur
    return d


def _round(x: float) -> float:
    return float(f"{x:.4g}")


def gains_yaml(values: dict[str, float], header: str = "") -> str:
    """DIR/gains.yaml: a mapping with `gains:` and `control:` that pastes into a mission or
    loads with `offboard sim|fly MISSION --gains FILE`."""
    rounded = {k: _round(v) for k, v in values.items()}
    body = yaml.safe_dump(sections(rounded), sort_keys=False, default_flow_style=None)
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    return "\n".join(lines + [body]) if lines else body


def rounded(values: dict[str, float]) -> dict[str, float]:
    """The values as gains.yaml writes them (4 significant digits): what is verified."""
    return {k: _round(v) for k, v in values.items()}


def distance(a: dict[str, float], b: dict[str, float],
             ranges: dict[str, tuple[float, float]]) -> float:
    """Normalised distance between two candidates (log scale where searched so)."""
    s = 0.0
    for p in PARAMS:
        lo, hi = ranges[p.name]
        if p.log:
            x, y, w = math.log(a[p.name]), math.log(b[p.name]), math.log(hi / lo)
        else:
            x, y, w = a[p.name], b[p.name], hi - lo
        s += ((x - y) / w) ** 2 if w > 0 else 0.0
    return math.sqrt(s)
