"""`sitl-plant --px4`: real PX4 SITL flies the model's vehicle (the simulator side).

One PX4 boot for the module: a pymavlink client (tests/px4_client.py, not the app) arms PX4
in OFFBOARD without GPS, holds 1.5 m on attitude + thrust setpoints with vision from the
truth, steps roll by 10 deg, levels, then stops its setpoints: PX4's own offboard-loss
failsafe must land the vehicle (measured on the plant's truth). The figures asserted are the
airframe's physics: hover output sqrt(m g / sum CT), the step response of PX4's own attitude
and rate loops on the iris body, lockstep at 250 steps per second.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest

from fly_helpers import free_udp_ports, read_topics
from px4_client import Px4OffboardClient
from px4_rig import REPO, Px4Plant, free_instance_base
from sitl_plant.model import VehicleParams
from sitl_plant.px4_airframe import NONE_IRIS

# `--vehicles 1` flies the model's default vehicle (the paper's 0.5 kg, hover 0.5): PX4's iris
# sized for it
SIZED = NONE_IRIS.for_vehicle(VehicleParams().mass_kg, VehicleParams().hover_thrust, 9.81)

pytestmark = pytest.mark.px4

YAW_NED = math.pi / 2  # the plant's vehicle faces +x ENU (east): NED yaw 90 deg
HOVER_Z_M = 1.5
STEP_RAD = math.radians(10.0)


@pytest.fixture(scope="module")
def flight(px4_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("px4_bridge")
    plant = Px4Plant(folder, px4_dir, n=1, truth_rate_hz=250.0)
    out = {"plant": plant}
    with plant:
        st0 = plant.wait_connected()
        client = Px4OffboardClient(plant.base, plant.control_port,
                                   mass_kg=SIZED.mass_kg + 0.022, max_thrust_n=SIZED.max_thrust_n)
        try:
            out["arm_s"] = client.arm_offboard(YAW_NED)
            client.fly(6.0, lambda t: (0.0, client.hold_thrust(HOVER_Z_M), YAW_NED))
            out["hover_status"] = plant.status()
            out["step_mono"] = time.monotonic()
            client.fly(1.5, lambda t: (STEP_RAD, client.hold_thrust(HOVER_Z_M, STEP_RAD),
                                       YAW_NED))
            client.fly(3.0, lambda t: (0.0, client.hold_thrust(HOVER_Z_M), YAW_NED))
            out["loss_mono"] = time.monotonic()
            out["loss_truth"] = client.read_truth()
            client.fly(12.0, lambda t: None)  # setpoints stop; vision and heartbeats go on
            out["texts"] = list(client.texts)
            out["end_status"] = plant.status()
            out["st0"] = st0
        finally:
            client.close()
    out["rc"] = plant.proc.returncode
    out["truth"] = read_topics(plant.truth_log)
    out["workdir"] = plant.addresses["vehicles"][0]["workdir"]
    return out


def _series(flight):
    recs = flight["truth"]["/truth"]
    mono = np.array([m["mono_s"] for _t, m in recs])
    z = np.array([m["vehicles"][0]["p_m"][2] for _t, m in recs])
    q = np.array([m["vehicles"][0]["q"] for _t, m in recs])
    w, x, y, zq = q.T
    roll = np.arctan2(2 * (w * x + y * zq), 1 - 2 * (x * x + y * y))
    modes = [m["vehicles"][0]["mode"] for _t, m in recs]
    return mono, z, roll, modes


def test_lockstep_runs_in_real_time(flight):
    st = flight["end_status"]
    v = st["vehicles"][0]
    steps = st["t_s"] / 0.004
    assert v["replies"] >= 0.97 * steps, (v, steps)
    assert v["reply_timeouts"] <= 3, v
    assert st["dropped_s"] < 1.0, st
    assert flight["rc"] == 0


def test_arms_in_offboard_without_gps_and_hovers_at_the_sized_output(flight):
    assert flight["arm_s"] < 20.0
    v = flight["hover_status"]["vehicles"][0]
    assert v["armed"] and v["mode"] == "OFFBOARD", v
    # thrust CT u^2 on four rotors holds the 0.5 kg body and the 22 g load hanging under it
    expect = math.sqrt((SIZED.mass_kg + 0.022) * 9.81 / SIZED.max_thrust_n)
    u = np.mean(v["motor_outputs"])
    assert abs(u - expect) < 0.04, (u, expect)
    mono, z, _roll, _modes = _series(flight)
    hover = (mono > flight["step_mono"] - 2.0) & (mono < flight["step_mono"])
    assert abs(np.mean(z[hover]) - HOVER_Z_M) < 0.15


def test_roll_step_response_of_px4_on_the_iris(flight):
    """PX4's attitude and rate loops with the plant's MC_ROLL_P 8 / MC_ROLLRATE_P 0.3 on the
    iris inertia and rotors: a 10 deg step rises (10-90 %) in about 0.2 s (the paper's inner
    loop; 184 ms measured) with < 10 % overshoot. A body that did not match the allocation's
    geometry and thrust coefficients would be off in both."""
    mono, _z, roll, _modes = _series(flight)
    t0 = flight["step_mono"]
    sel = (mono >= t0 - 0.1) & (mono <= t0 + 1.5)
    t, r = mono[sel] - t0, roll[sel]
    t10 = t[np.argmax(r >= 0.1 * STEP_RAD)]
    t90 = t[np.argmax(r >= 0.9 * STEP_RAD)]
    rise = t90 - t10
    overshoot = (r.max() - STEP_RAD) / STEP_RAD
    print(f"roll step: 10-90 % rise {rise * 1e3:.0f} ms, overshoot {100 * overshoot:.1f} %")
    assert r.max() > 0.9 * STEP_RAD
    assert 0.12 < rise < 0.28, rise
    assert overshoot < 0.1, overshoot


def test_offboard_loss_lands_the_vehicle(flight):
    """PX4's own failsafe: no setpoints for COM_OF_LOSS_T (1 s) -> it lands (no RC: AUTO.LAND)
    and disarms on the floor; measured on the truth."""
    mono, z, _roll, modes = _series(flight)
    t0 = flight["loss_mono"]
    after = mono >= t0
    assert flight["loss_truth"]["vehicles"][0]["position_m"][2] > 1.0
    landing = [m for m, a in zip(modes, after) if a and m.startswith("AUTO.LAND")]
    assert landing, sorted(set(modes))
    # the failsafe waited for the timeout: still up 0.8 s after the last setpoint
    early = (mono > t0) & (mono < t0 + 0.8)
    assert np.min(z[early]) > 1.0
    final = mono > mono[-1] - 1.0
    assert np.max(z[final]) < 0.05, z[final]


def test_px4_console_and_ulog_in_the_vehicle_folder_and_none_left(flight):
    from pathlib import Path

    wd = Path(flight["workdir"])
    assert "Simulator connected" in (wd / "px4.log").read_text()
    assert list((wd / "log").glob("*/*.ulg"))
    assert flight["plant"].px4_pids
    assert flight["plant"].leftover_px4() == []


def test_bad_build_and_unflyable_hover_refused(tmp_path, px4_dir):
    """A folder without bin/px4, and a vehicle whose hover thrust no rotor sizing can fly
    (0.15: rotors sized for it would lift 44 times the vehicle): exit 2, before any PX4 starts."""
    import yaml

    env_cmd = [sys.executable, "-m", "sitl_plant.cli", "--control-port", "0", "--duration", "1"]
    r = subprocess.run(env_cmd + ["--px4", str(tmp_path)], capture_output=True, text=True,
                       cwd=REPO, timeout=30)
    assert r.returncode == 2 and "bin/px4" in r.stderr, r.stderr
    m = yaml.safe_load((REPO / "missions" / "fig07.yaml").read_text())
    m["vehicles"][0]["hover_thrust"] = 0.15
    mission = tmp_path / "heavy.yaml"
    mission.write_text(yaml.safe_dump(m, sort_keys=False))
    r = subprocess.run(env_cmd + ["--mission", str(mission), "--px4", str(px4_dir)],
                       capture_output=True, text=True, cwd=REPO, timeout=30)
    assert r.returncode == 2 and "hover_thrust 0.15" in r.stderr, r.stderr


def test_fly_px4_refuses_what_cannot_work_nothing_armed(tmp_path, px4_dir):
    """`offboard fly --sitl --px4`: connections that are not PX4's ports, --px4 without --sitl:
    exit 2 with what to write, before any PX4."""
    import yaml

    def fly(mission, *extra):
        return subprocess.run([sys.executable, "-m", "offboard.cli", "fly", str(mission),
                               "--ctl-port", str(free_udp_ports(1)), "--plain", *extra],
                              capture_output=True,
                              text=True, cwd=REPO, timeout=60)

    # PX4 instances from a free base (not 0: the shipped missions' 14540, which a fixed-port
    # flight elsewhere may hold) and a free mocap port (51001 is in the ephemeral range)
    b = free_instance_base(2)
    m = yaml.safe_load((REPO / "missions" / "fig13.yaml").read_text())
    m["vehicles"][0]["connection"] = f"udpin://0.0.0.0:{14540 + b}"
    m["vehicles"][1]["connection"] = f"udpin://0.0.0.0:{14544 + b}"
    m["mocap"]["port"] = free_udp_ports(1)
    bad = tmp_path / "gap.yaml"
    bad.write_text(yaml.safe_dump(m, sort_keys=False))
    r = fly(bad, "--sitl", "--px4", str(px4_dir))
    assert r.returncode == 2 and f"udpin://0.0.0.0:{14541 + b}" in r.stderr, r.stderr[-2000:]
    r = fly(REPO / "missions" / "fig07.yaml", "--px4", str(px4_dir))
    assert r.returncode == 2 and "--sitl" in r.stderr, r.stderr[-2000:]


def test_stopped_while_px4_waits_for_its_simulator_nothing_left(tmp_path):
    """A PX4 that never connects ignores SIGTERM (as PX4 does while it waits for its
    simulator): stopping the plant then kills it and exits 0; the PX4_PARAM_* environment is
    the plant's. A stand-in `bin/px4` (no PX4 needed) records what it was given."""
    import json
    import os
    import signal as sig

    from px4_rig import _pid_alive
    from sitl_plant.control_port import request

    build = tmp_path / "build"
    (build / "bin").mkdir(parents=True)
    (build / "etc" / "init.d-posix").mkdir(parents=True)
    fake = build / "bin" / "px4"
    fake.write_text("#!/bin/sh\ntrap '' TERM\nenv | grep '^PX4_' > \"$PWD/env.txt\"\n"
                    "echo \"$@\" > \"$PWD/args.txt\"\nwhile :; do sleep 0.05; done\n")
    fake.chmod(0o755)
    ready = tmp_path / "ready.json"
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.cli", "--vehicles", "1", "--px4",
                             str(build), "--px4-workdir", str(tmp_path / "w"),
                             "--px4-instance-base", "7", "--px4-private-tmp", "no",
                             "--control-port", "0", "--ready-file", str(ready),
                             "--px4-param", "COM_OF_LOSS_T=2.5", "--no-mocap"],
                            cwd=REPO, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PX4_PARAM_EKF2_EV_CTRL="0"))
    try:
        for _ in range(200):
            if ready.exists() and (tmp_path / "w" / "quad1" / "env.txt").exists():
                break
            time.sleep(0.05)
        port = json.loads(ready.read_text())["control_port"]
        pid = request({"cmd": "status"}, port=port, timeout_s=2.0)["vehicles"][0]["px4_pid"]
        assert pid and _pid_alive(pid)
        time.sleep(0.3)
        proc.send_signal(sig.SIGTERM)
        rc = proc.wait(15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0, proc.stderr.read()
    assert not _pid_alive(pid)
    env = dict(ln.split("=", 1) for ln in
               (tmp_path / "w" / "quad1" / "env.txt").read_text().split())
    assert env["PX4_SYS_AUTOSTART"] == "10016" and env["PX4_PARAM_EKF2_EV_CTRL"] == "15"
    assert env["PX4_PARAM_COM_OF_LOSS_T"] == "2.5" and env["PX4_PARAM_EKF2_HGT_REF"] == "3"
    args = (tmp_path / "w" / "quad1" / "args.txt").read_text().split()
    assert args[:3] == ["-i", "7", "-d"] and args[-1] == str(build / "etc")
