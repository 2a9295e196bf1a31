"""`offboard fly` past control.swing_limit_deg, end to end over loopback (the plant's truth).

One vehicle holds with swing control off and is poked (about 15 deg) on a mission whose
limit is 10 deg: the app fails the mission once for that excursion, switches swing control on
(the damping brings the swing back), flies the rest of the mission and lands; exit 1, the
report's failures name the cable and the limit.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fly_helpers import REPO, FlyRig, events, takeoff_hold_land, truth_series
from suite_deps import need_module

need_module("mavsdk")

pytestmark = pytest.mark.e2e

TASKS = takeoff_hold_land(10, "off", takeoff_s=4, land_s=4)
POKE_AT_S = 5.5     # 1.5 s into the hold
LIMIT_DEG = 10.0


def test_swing_past_the_limit_fails_the_mission_and_switches_swing_control_on(tmp_path):
    control = f"  swing_limit_deg: {LIMIT_DEG:g}\n"
    with FlyRig(tmp_path, 1, TASKS, control=control, name="limit") as rig:
        rig.start_plant().start_fly()
        rig.wait_mission_time(POKE_AT_S)
        p = subprocess.run([sys.executable, "-m", "sitl_plant.cli", "poke", "--control-port",
                            str(rig.plant_port), "--body", "load", "--impulse", "0.018,0,0"],
                           cwd=REPO, capture_output=True, text=True, timeout=20)
        assert p.returncode == 0, (p.stdout, p.stderr, rig.tail())
        code = rig.wait_exit(90)
        truth = rig.truth()
        rig.stop_plant()
        assert code == 1, rig.tail()
        assert truth["vehicles"][0]["armed"] is False and truth["vehicles"][0]["on_ground"]
        evs = events(rig.log_path)
        fails = [e for e in evs if e["kind"] == "failure"]
        assert len(fails) == 1, [e["text"] for e in evs]   # one excursion, one failure
        f = fails[0]
        assert f["cable"] == "q1" and LIMIT_DEG < f["swing_deg"] < 25.0, f
        assert "control.swing_limit_deg" in f["text"] and "swing control on" in f["text"]
        switches = [e for e in evs if e["kind"] == "swing_switch"]
        assert [e["source"] for e in switches] == ["swing limit"] and switches[0]["on"], switches
        assert abs(switches[0]["t_s"] - f["t_s"]) < 0.05   # the same tick
        tasks = [e["name"] for e in evs if e["kind"] == "task"]
        assert tasks[-1].startswith("land") and "disarmed" in [e["kind"] for e in evs]
        report = json.loads(rig.report_path.read_text())
        assert report["ok"] is False
        assert any("over the mission's limit" in x for x in report["failures"]), report
        # the truth: past the limit, then damped by swing control once switched on
        ts = truth_series(rig.truth_path)
        t = rig.truth_mission_t(ts)
        d = ts.load_m - ts.vehicle_m[0]
        swing = np.degrees(np.arccos(np.clip(-d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-9), -1, 1)))
        t_on = switches[0]["t_s"]
        peak = float(swing[(t >= POKE_AT_S) & (t <= t_on + 1.0)].max())
        late = (t >= t_on + 3.0) & (t <= POKE_AT_S + 8.0)    # before the land task
        print(f"FIGURE poke peak {peak:.1f} deg (limit {LIMIT_DEG:g}); failure at "
              f"t={f['t_s']:.2f} s on {f['swing_deg']:.1f} deg (estimate); swing control on "
              f"{1000 * (t_on - f['t_s']):.0f} ms later; 3-8 s on: max {swing[late].max():.2f} deg")
        assert peak > LIMIT_DEG
        assert swing[late].max() < 2.0, swing[late].max()
