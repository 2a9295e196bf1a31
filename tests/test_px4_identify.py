"""`offboard identify LOG --ulog PX4.ulg` on a real PX4 ULog (one PX4 boot): a short fig07
hold with a poke flown through `offboard fly --sitl --px4`, then identified from the MCAP
(50 Hz mocap) and from PX4's own log (its attitude at 250 Hz). The hover thrust both find is
the mission's (fig07's 0.5, for which the plant sizes PX4's iris rotors; THR_MDL_FAC 0), the two attitude time
constants agree, and PX4's rate gives the tighter figure."""

from __future__ import annotations

import subprocess
import sys

import pytest

from px4_rig import REPO
from test_px4_fly_e2e import LAND, TAKEOFF, _fly_sitl_px4

pytestmark = [pytest.mark.px4, pytest.mark.timeout(240)]


def test_identify_takes_px4s_ulog_beside_the_mcap(px4_dir, tmp_path):
    from offboard.analysis.identify import Estimate
    from offboard.analysis.identify_run import run_identify

    tasks = [TAKEOFF, {"kind": "hold", "name": "hold", "position_m": [0, 0, 1.0],
                       "duration_s": 14, "swing_control": "on"}, LAND]
    pokes = [{"at_s": 9, "body": "load", "swing_deg": 10, "direction_deg": 30}]
    rc, _report, _ts, text = _fly_sitl_px4(px4_dir, tmp_path, "fig07.yaml", 1, tasks=tasks,
                                           disturbances=pokes)
    assert rc == 0, text[-3000:]
    ulogs = sorted((tmp_path / "flight.mcap.px4").rglob("*.ulg"))
    assert len(ulogs) == 1, ulogs
    lines = []
    results, _, _ = run_identify(str(tmp_path / "flight.mcap"), None, None, say=lines.append,
                              ulog_paths=[str(ulogs[0])])
    print("\n".join(lines))
    px4, mcap = results["px4"][0], results["vehicles"][0]
    assert 200.0 < px4["rate_hz"] < 300.0          # the autopilot's rate, not the mocap's
    assert px4["thr_mdl_fac"] == 0.0
    hover = 0.5  # fig07's vehicles[0].hover_thrust
    for est in (px4["hover_thrust"], mcap["hover_thrust"]):
        assert isinstance(est, Estimate) and est.value == pytest.approx(hover, abs=0.01)
    a, b = px4["attitude_time_constant_s"], mcap["attitude_time_constant_s"]
    assert isinstance(a, Estimate) and isinstance(b, Estimate), (a, b)
    assert a.interval[0] <= b.interval[1] and b.interval[0] <= a.interval[1]   # they agree
    assert 0.05 < a.value < 0.3
    assert a.interval[1] - a.interval[0] < b.interval[1] - b.interval[0]
    # the CLI prints both
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "identify",
                          str(tmp_path / "flight.mcap"), "--ulog", str(ulogs[0])], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "from PX4's ULog" in out.stdout and "MCAP" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "offboard.cli", "identify",
                          str(tmp_path / "flight.mcap"), "--ulog", str(tmp_path / "fig07.yaml")],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "not a readable PX4 ULog" in bad.stderr, bad.stderr
