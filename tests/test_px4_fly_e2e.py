"""The app through real PX4 SITL: `offboard fly MISSION --sitl --px4 DIR` and PX4's failsafes.

Missions are shortened copies of the shipped ones for PX4's none_iris (tests/px4_rig.py,
`px4_mission`). Figures come from the plant's truth (the report is computed from it):
- fig07, one vehicle: a poke with swing control off swings freely, one with it on settles
  under 1 deg within 2.0 s;
- mocap from the plant's NatNet server (Motive's defaults: Y up, multicast) instead of Vicon:
  PX4 fuses it, the poke settles under 1 deg within 2.0 s;
- fig13 + fig14, two vehicles: the step with swing control on settles, the circle shares
  the load 0.50 +- 0.05;
- the app SIGKILLed in a hover: PX4's own offboard loss (COM_OF_LOSS_T 1 s) lands it;
- a vehicle's mocap lost: the app's failsafe lands it through PX4, nothing crashes.
Each flight ends landed and disarmed on the floor.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fly_helpers import free_udp_ports, truth_series
from px4_rig import REPO, Px4Plant, free_instance_base, px4_mission

pytestmark = [pytest.mark.px4, pytest.mark.timeout(240)]

TAKEOFF = {"kind": "takeoff", "height_m": 1.0, "duration_s": 6}
LAND = {"kind": "land", "duration_s": 6, "swing_control": "on"}


def _fly_cmd(mission, folder, ctl_port, *extra):
    # as root, the app in real time below the plant (--realtime: SCHED_FIFO 5 once loaded; the
    # plant has 10, and with --sitl gets --realtime, PX4 on a CPU of its own): on this busy
    # machine a starved app misses its 100 ms mocap staleness limit (seen at nice -10: its loop
    # p99 15-24 ms late, "load not seen by mocap"), which is not what is tested here
    nice = ["--realtime"] if os.geteuid() == 0 else []
    return [sys.executable, "-m", "offboard.cli", "fly", str(mission), *nice, "--log",
            str(folder / "flight.mcap"), "--report", str(folder / "report.json"), "--ctl-port",
            str(ctl_port), "--plain", "--log-level", "INFO", *extra]


def _fly_sitl_px4(px4_dir, folder, src, n, **changes):
    base = free_instance_base(n)
    mission = px4_mission(REPO / "missions" / src, folder / src, base, free_udp_ports(1),
                          **changes)
    with open(folder / "fly.out", "w") as out:
        r = subprocess.run(_fly_cmd(mission, folder, free_udp_ports(1), "--sitl", "--px4",
                                    str(px4_dir)), cwd=REPO, stdout=out,
                           stderr=subprocess.STDOUT, timeout=200)
    text = (folder / "fly.out").read_text()
    report = json.loads((folder / "report.json").read_text())
    return r.returncode, report, truth_series(folder / "flight.mcap.truth.mcap"), text


def _timing(text):
    """The flight's own timing lines (plant step lateness, late ticks, watchdog), for a
    failed figure: a starved loop, not the controller, is the usual suspect."""
    keys = ("lateness", "late", "slip", "watchdog", "stale", "no actuator answer")
    return "\n".join(line for line in text.splitlines() if any(k in line for k in keys))[-2000:]


def _landed_disarmed(ts, text):
    assert not ts.armed[:, -1].any(), text[-3000:]
    assert (ts.vehicle_m[:, -1, 2] < 0.05).all(), ts.vehicle_m[:, -1]


def _swing_one_deg(ts):
    d = ts.load_m - ts.vehicle_m[0]
    norm = np.maximum(np.linalg.norm(d, axis=1), 1e-9)  # on the floor the load is under it
    return np.degrees(np.arccos(np.clip(-d[:, 2] / norm, -1.0, 1.0)))


def test_fig07_through_px4_free_swing_free_controlled_settles(px4_dir, tmp_path):
    tasks = [TAKEOFF,
             {"kind": "hold", "name": "pokes", "position_m": [0, 0, 1.0], "duration_s": 30,
              "swing_control": "off", "switches": [{"at_s": 15, "swing_control": "on"}]},
             LAND]
    pokes = [{"at_s": 11, "body": "load", "swing_deg": 15, "direction_deg": 0},
             {"at_s": 26, "body": "load", "swing_deg": 15, "direction_deg": 0}]
    rc, report, ts, text = _fly_sitl_px4(px4_dir, tmp_path, "fig07.yaml", 1, tasks=tasks,
                                         disturbances=pokes)
    free, ctl = report["disturbances"]
    swing = _swing_one_deg(ts)
    # the amplitude 4 s after the free poke, on the plant's clock (the poke's own event): the
    # largest angle over 1.2 s, more than half a swing period
    poke_t = min(e["t_s"] for e in ts.events if e.get("kind") == "disturbance")
    window = (ts.t_s >= poke_t + 3.4) & (ts.t_s <= poke_t + 4.6)
    amp_4s = float(swing[window].max())
    print(f"fig07 through PX4: free poke peak {free['peak_swing_deg']:.1f} deg, still "
          f"{amp_4s:.1f} deg 4 s on (settles in {free['settle_s']:.1f} s); "
          f"controlled poke peak {ctl['peak_swing_deg']:.1f} deg, settles in "
          f"{ctl['settle_s']:.2f} s")
    assert report["source"] == "truth"
    assert free["peak_swing_deg"] > 10.0 and ctl["peak_swing_deg"] > 8.0
    assert amp_4s > 0.4 * free["peak_swing_deg"]  # swing control off: it swings freely
    assert free["settle_s"] is None or free["settle_s"] > 6.0
    assert ctl["settle_s"] is not None and ctl["settle_s"] <= 2.0, (ctl, _timing(text))
    _landed_disarmed(ts, text)
    assert rc == 0, text[-3000:]


def test_natnet_mocap_through_px4_hovers_settles_a_poke_and_lands(px4_dir, tmp_path):
    """`mocap.source: natnet` (Motive's defaults: Y up, multicast) through PX4: the app reads
    the plant's NatNet server and forwards the poses as PX4's vision, which EKF2 fuses (no
    arming, no hover without); the poke with swing control on settles as through Vicon."""
    tasks = [TAKEOFF, {"kind": "hold", "name": "poke", "position_m": [0, 0, 1.0],
                       "duration_s": 12, "swing_control": "on"}, LAND]
    natnet = {"source": "natnet", "host": "127.0.0.1", "up_axis": "y",
              "natnet": {"command_port": free_udp_ports(1), "data_port": free_udp_ports(1),
                         "multicast": True}}
    rc, report, ts, text = _fly_sitl_px4(px4_dir, tmp_path, "fig07.yaml", 1, tasks=tasks,
                                         disturbances=[{"at_s": 10, "body": "load",
                                                        "swing_deg": 12, "direction_deg": 0}],
                                         mocap=natnet)
    assert rc == 0, text[-3000:]
    assert "NatNet server Motive" in text and "mocap NatNet from 127.0.0.1" in text, text[:3000]
    (poke,) = report["disturbances"]
    print(f"NatNet through PX4: poke peak {poke['peak_swing_deg']:.1f} deg, settles in "
          f"{poke['settle_s']:.2f} s")
    assert report["source"] == "truth"
    assert poke["peak_swing_deg"] > 7.0
    assert poke["settle_s"] is not None and poke["settle_s"] <= 2.0, (poke, _timing(text))
    hold = (ts.mission_t_s > 8.0) & (ts.mission_t_s < 9.5)   # before the poke, hovering
    assert np.abs(ts.load_m[hold, :2]).max() < 0.15, ts.load_m[hold][::25]
    assert np.abs(ts.vehicle_m[0, hold, 2] - 1.0 - 1.0).max() < 0.15
    _landed_disarmed(ts, text)


def test_two_vehicles_step_and_circle_through_px4(px4_dir, tmp_path):
    tasks = [TAKEOFF,
             {"kind": "waypoint", "name": "to-start", "to_m": [1, 1, 1.0], "duration_s": 4,
              "hold_s": 4, "swing_control": "on"},
             {"kind": "waypoint", "name": "out", "to_m": [-1, -1, 1.0], "profile": "step",
              "hold_s": 10, "swing_control": "on"},
             {"kind": "waypoint", "name": "to-circle", "to_m": [1.0, 0, 1.0], "duration_s": 4,
              "hold_s": 3, "swing_control": "on"},
             {"kind": "circle", "name": "circle", "centre_m": [0, 0], "height_m": 1.0,
              "radius_m": 1.0, "omega_rad_s": 0.75, "revolutions": 1, "spin_up_s": 4,
              "swing_control": "on"},
             {"kind": "waypoint", "name": "home", "to_m": [0, 0, 1.0], "duration_s": 4,
              "hold_s": 2, "swing_control": "on"},
             LAND]
    # the built-in plant, same mission: the step settles in 1.73 s, circle shares 0.50/0.50
    rc, report, ts, text = _fly_sitl_px4(px4_dir, tmp_path, "fig13.yaml", 2, tasks=tasks)
    seg = {s["name"]: s for s in report["segments"]}
    assert "circle" in seg, (report["failures"], text[-3000:])
    share = seg["circle"]["tension_share"]
    print(f"two vehicles through PX4: step settles in {seg['out']['swing_settle_s']} s "
          f"(max {seg['out']['max_swing_deg']:.1f} deg), circle shares {share}")
    assert all(abs(s - 0.5) <= 0.05 for s in share), share
    assert seg["out"]["swing_settle_s"] is not None, (seg["out"], _timing(text))
    # built-in plant: 1.73 s; through PX4 1.64-1.78 s (the swing passes 1 deg at 1.75-2.0 s
    # and stays under 0.4 after): later is a bump, e.g. the app's loop stalled 110-130 ms
    assert seg["out"]["swing_settle_s"] < 3.0, (seg["out"], _timing(text))
    _landed_disarmed(ts, text)
    assert rc == 0, text[-3000:]


def test_gcs_port_taken_mission_clock_starts_at_arming_and_pokes_fire(px4_dir, tmp_path):
    """UDP 14550 held by someone else (another plant, a ground-control program): the plant
    cannot read PX4's mode, so the mission clock starts once PX4 is armed (its actuator
    outputs' armed flag) and the mission's disturbances still fire on time."""
    import socket

    tasks = [TAKEOFF, {"kind": "hold", "name": "poked", "position_m": [0, 0, 1.0],
                       "duration_s": 8, "swing_control": "on"}, LAND]
    pokes = [{"at_s": 9, "body": "load", "swing_deg": 10, "direction_deg": 0}]
    taker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        taker.bind(("127.0.0.1", 14550))
    except OSError as exc:
        pytest.skip(f"udp 14550 in use already: {exc}")
    try:
        rc, report, ts, text = _fly_sitl_px4(px4_dir, tmp_path, "fig07.yaml", 1, tasks=tasks,
                                             disturbances=pokes)
    finally:
        taker.close()
    assert "PX4's mode is not followed" in text
    assert "mission clock starts" in text, text[-3000:]
    (poke,) = report["disturbances"]
    kicks = [e for e in ts.events if e.get("kind") == "disturbance"]
    print(f"GCS port taken: poke at mission t={poke.get('t_s')}, peak "
          f"{poke['peak_swing_deg']:.1f} deg, settles in {poke['settle_s']} s")
    assert len(kicks) == 1 and poke["peak_swing_deg"] > 6.0, (kicks, poke)
    # the plant's clock starts at PX4's armed flag in its actuator outputs, the app's once it
    # has heard every vehicle armed in PX4's 1 Hz HEARTBEAT: 0-1 s later (0.52 s and 1.002 s
    # measured), so the poke at 9 s comes at app t = 8-9 s
    assert 7.85 <= poke["t_s"] <= 9.2, poke
    _landed_disarmed(ts, text)
    assert rc == 0, text[-3000:]


class _AppOnPx4:
    """A PX4 plant started by the test and `offboard fly` (no --sitl) against it, so the test
    can kill the app and still watch the plant's truth."""

    def __init__(self, px4_dir, folder, hold_s=40.0):
        self.folder = folder
        base = free_instance_base(1)
        self.ctl_port = free_udp_ports(1)
        tasks = [TAKEOFF, {"kind": "hold", "position_m": [0, 0, 1.0], "duration_s": hold_s,
                           "swing_control": "on"}, LAND]
        self.mission = px4_mission(REPO / "missions" / "fig07.yaml", folder / "m.yaml", base,
                                   free_udp_ports(1), tasks=tasks, disturbances=[])
        self.plant = Px4Plant(folder, px4_dir, n=1, mission=self.mission, base=base)
        self.app = None

    def __enter__(self):
        self.plant.start()
        self.plant.wait_connected()
        self.out = open(self.folder / "fly.out", "w")
        self.app = subprocess.Popen(_fly_cmd(self.mission, self.folder, self.ctl_port),
                                    cwd=REPO, stdout=self.out, stderr=subprocess.STDOUT)
        return self

    def truth(self):
        from sitl_plant.control_port import request

        return request({"cmd": "truth"}, port=self.plant.control_port, timeout_s=1.0,
                       retries=2)

    def wait(self, pred, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            tr = self.truth()
            if pred(tr):
                return tr
            time.sleep(0.05)
        raise AssertionError(f"not reached in {timeout_s} s: {self.truth()['vehicles']}\n"
                             + (self.folder / "fly.out").read_text()[-2000:])

    def __exit__(self, *exc):
        if self.app is not None and self.app.poll() is None:
            self.app.kill()
            self.app.wait()
        self.out.close()
        self.plant.stop()
        assert self.plant.leftover_px4() == []


def _hovering(tr):
    v = tr["vehicles"][0]
    return v["armed"] and v["mode"] == "OFFBOARD" and v["position_m"][2] > 1.9


def test_app_sigkilled_in_hover_px4_offboard_loss_lands(px4_dir, tmp_path):
    """SIGKILL: setpoints, vision and heartbeats all stop. PX4 leaves OFFBOARD after
    COM_OF_LOSS_T (1 s) and, with no position estimate and no RC, comes down by itself."""
    with _AppOnPx4(px4_dir, tmp_path) as rig:
        rig.wait(_hovering, 60.0)
        rig.wait(lambda tr: True, 2.0)
        z0 = rig.truth()["vehicles"][0]["position_m"][2]
        rig.app.kill()  # SIGKILL: no landing, no goodbye
        t_kill = time.monotonic()
        rig.app.wait()
        seen = []  # (s after the kill, mode, height, vertical speed)

        def record(tr):
            v = tr["vehicles"][0]
            seen.append((time.monotonic() - t_kill, v["mode"], v["position_m"][2],
                         v["velocity_m_s"][2]))
            return v["on_ground"] and time.monotonic() - t_kill > 3.0

        rig.wait(record, 30.0)
        left = next(t for t, m, _z, _vz in seen if m != "OFFBOARD")
        t_down = next(t for t, _m, z, _vz in seen if z < 0.05)
        modes = [m for _t, m, _z, _vz in seen]
        modes = [m for k, m in enumerate(modes) if k == 0 or modes[k - 1] != m]
        fastest = min(vz for _t, _m, _z, vz in seen)
        print(f"app SIGKILLed at {z0:.2f} m: PX4 left OFFBOARD {left:.2f} s later "
              f"(modes {' -> '.join(modes)}), on the floor after {t_down:.1f} s, fastest "
              f"descent {-fastest:.2f} m/s")
        assert rig.app.returncode == -signal.SIGKILL
        # COM_OF_LOSS_T 1 s, nothing before; the mode is read from PX4's 1 Hz HEARTBEAT
        assert 0.9 < left < 2.6, seen[:40]
        t_sink = next(t for t, _m, z, _vz in seen if z < z0 - 0.1)
        # on the truth: it comes down after the timeout, not at once (no motors cut); until
        # COM_OF_LOSS_T PX4 flies the app's last setpoint, which is not exactly a hover, so a
        # 10 cm sink may begin a little before the mode changes (0.995 s seen)
        assert 0.5 < t_sink < 3.5, seen[:60]
        assert min(z for t, _m, z, _vz in seen if t < 0.9) > z0 - 0.3
        assert t_down < 25.0
        assert fastest > -3.0  # it came down, it did not fall


def test_vehicle_mocap_lost_app_lands_it_through_px4(px4_dir, tmp_path):
    from sitl_plant.control_port import request

    with _AppOnPx4(px4_dir, tmp_path) as rig:
        rig.wait(_hovering, 60.0)
        rig.wait(lambda tr: True, 2.0)
        occ = request({"cmd": "occlude", "body": "quad1", "duration_s": 3.0},
                      port=rig.plant.control_port, timeout_s=1.0)
        assert occ["ok"], occ
        tilt = []

        def down(tr):
            q = tr["vehicles"][0]["q_wxyz"]
            tilt.append(math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (q[1] ** 2
                                                                             + q[2] ** 2))))))
            return tr["vehicles"][0]["position_m"][2] < 0.05 and not tr["vehicles"][0]["armed"]

        rig.wait(down, 30.0)
        rc = rig.app.wait(30.0)
        text = (tmp_path / "fly.out").read_text()
        print(f"vehicle mocap lost through PX4: landed and disarmed, app exit {rc}, max tilt "
              f"{max(tilt):.1f} deg")
        assert "not seen by mocap" in text, text[-3000:]
        assert rc == 1, text[-3000:]
        assert max(tilt) < 30.0
