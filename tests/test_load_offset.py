"""The load-offset estimate (gains.load_offset_adapt_s) in the lockstep sim: two vehicles whose
cables are not the declared length (4 % long, 4 % short: sim.truth) carry the paper's load
through its steps (fig13). Without it the load stays off the goal; with it the load hangs on it."""

import copy
from pathlib import Path

import numpy as np
import yaml

from offboard.studies.runs import RunSpec, execute

ROOT = Path(__file__).resolve().parents[1]


def _fly(adapt_s: float, stretch: float = 0.04):
    data = yaml.safe_load((ROOT / "missions" / "fig13.yaml").read_text())
    data = copy.deepcopy(data)
    data.setdefault("gains", {})["load_offset_adapt_s"] = adapt_s
    data.setdefault("sim", {})["truth"] = {
        "load": {"cable_lengths_m": [1.0 + stretch, 1.0 - stretch]}}
    r = execute(RunSpec("offset", "test", mission_data=data, keep_trace=True))
    assert r.record["ok"], r.record.get("failures")
    tr = r.trace
    out = next(s for s in r.record["segments"] if s["name"] == "out")
    end = np.searchsorted(tr.t_s, out["t_end_s"]) - 2       # 20 s after the step
    off_m = float(np.linalg.norm(tr.load_m[end, :2] - np.array([-1.0, -1.0])))
    return off_m, r.record["derived"]["steps"][0]


def test_load_offset_brings_the_load_onto_its_goal_with_unequal_cables():
    off0, step0 = _fly(0.0)
    off3, step3 = _fly(3.0)
    assert off0 > 0.07 and off3 < 0.02                  # measured 8.7 and 0.6 cm
    assert step3["arrive_s"] < 0.7 * step0["arrive_s"]   # 17.5 s -> 9.1 s
    assert abs(step3["settle_s"] - step0["settle_s"]) < 0.1   # the swing as before (1.74 s)


def test_load_offset_changes_nothing_with_the_declared_cables():
    off0, step0 = _fly(0.0, 0.0)
    off3, step3 = _fly(3.0, 0.0)
    assert off0 < 0.02 and off3 < 0.02
    assert abs(step3["settle_s"] - step0["settle_s"]) < 0.05
