"""The app against real PX4 (one boot for the module): the preflight check at connect refuses
a wrong parameter before anything is armed (exit 6, the line that says what to set),
``--set-px4-params`` writes it, and the app then arms PX4 without GPS (setpoints, OFFBOARD,
arm) through ``sitl-plant --px4``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fly_helpers import read_topics
from offboard.studies.tune.verify import free_udp_ports
from px4_rig import REPO, Px4Plant

pytestmark = pytest.mark.px4

WRONG = "q1: EKF2_EV_CTRL=0: PX4 ignores the mocap this app forwards; set 15"


def _mission(path: Path, base: int, mocap_port: int) -> Path:
    text = (REPO / "missions" / "fig07.yaml").read_text()
    text = text.replace("udpin://0.0.0.0:14540", f"udpin://0.0.0.0:{14540 + base}")
    text = text.replace("port: 51001", f"port: {mocap_port}")
    path.write_text(text)
    return path


def _fly(mission: Path, log: Path, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "offboard.cli", "fly", str(mission), "--plain",
                             "--log", str(log), "--ctl-port", "0", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)


@pytest.mark.timeout(240)
def test_preflight_refuses_set_px4_params_fixes_and_the_app_arms_without_gps(px4_dir,
                                                                            tmp_path):
    mocap_port = free_udp_ports(1)[0]
    path = tmp_path / "mission.yaml"
    plant = Px4Plant(tmp_path, px4_dir, n=1, mission=path,
                     extra=("--px4-param", "EKF2_EV_CTRL=0"))
    _mission(path, plant.base, mocap_port)
    with plant:
        plant.wait_connected()
        # 1. refused at connect: exit 6, what to set, nothing armed
        p = _fly(path, tmp_path / "refused.mcap")
        _, err = p.communicate(timeout=90)
        assert p.returncode == 6, err
        assert WRONG in err and "--set-px4-params" in err, err
        events = [m for _t, m in read_topics(tmp_path / "refused.mcap").get("/event", [])]
        assert not [e for e in events if e["kind"] == "armed"], events
        assert plant.status()["vehicles"][0]["armed"] is False
        # 2. --set-px4-params writes it; the app arms PX4 in OFFBOARD without GPS
        p = _fly(path, tmp_path / "fixed.mcap", "--set-px4-params")
        t0 = time.monotonic()
        armed_at = None
        while time.monotonic() - t0 < 60 and p.poll() is None:
            if plant.status()["vehicles"][0]["armed"]:
                armed_at = time.monotonic() - t0
                break
            time.sleep(0.2)
        assert armed_at is not None, plant.tail()
        time.sleep(3.0)   # the app sees it in PX4's telemetry (heartbeats at 1 Hz), says so
        p.send_signal(signal.SIGINT)   # land (what the flight does next is not this test's)
        _, err = p.communicate(timeout=60)
        assert "q1: --set-px4-params wrote EKF2_EV_CTRL=15" in err, err
        events = [m for _t, m in read_topics(tmp_path / "fixed.mcap").get("/event", [])]
        kinds = [e["kind"] for e in events]
        # written, checked again and passed, then setpoints -> OFFBOARD -> arm (retried)
        assert kinds.index("px4_params") < kinds.index("armed"), kinds
        assert any(e["kind"] == "preflight" and e["text"].startswith("PX4 preflight check "
                                                                      "passed") for e in events)
        assert "OFFBOARD" in next(e["text"] for e in events if e["kind"] == "armed")
        print(f"armed {armed_at:.1f} s after offboard fly started; "
              + json.dumps([e["text"] for e in events if e["kind"] in ("arming", "armed")]))
    assert plant.leftover_px4() == []
