"""PX4 SITL in the loop: CPU, loop jitter and the setpoint rate PX4 received, 1 / 2 / 4 vehicles.

For each vehicle count: `sitl-plant --px4` (with --realtime when root, as the tests run it)
and `offboard fly` (nice -10 when root) on a hover mission (take-off, a 20 s hold, land) for
PX4's none_iris, one PX4 instance per vehicle. Over 10 s from 4 s after arming it measures, in % of one core from /proc (all threads):
each PX4, the plant, the app (MAVSDK runs inside it); from the plant: how late each lockstep
step started (the loop jitter) and the HIL_SENSOR -> HIL_ACTUATOR_CONTROLS round trip; from each
PX4's ULog (logged with SDLOG_PROFILE 5, high-rate topics at full rate): the rate and gaps of
vehicle_attitude_setpoint, one per SET_ATTITUDE_TARGET PX4 received, and of
vehicle_visual_odometry (the forwarded mocap).

    unshare -n sh -c 'ip link set lo up && PYTHONPATH=$PWD python benchmarks/bench_px4.py'

Prints one block per vehicle count and a JSON line (--json FILE to keep it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

sys.path.insert(0, str(REPO / "benchmarks"))

from bench_fly import cpu_s  # noqa: E402  (utime + stime of a process, all threads)
from fly_helpers import free_udp_ports  # noqa: E402
from px4_rig import Px4Plant, free_instance_base, px4_mission  # noqa: E402

HOLD_S = 20.0
MEASURE_S = 10.0


def _mission_for(n: int, folder: Path, base: int) -> Path:
    src = REPO / "missions" / ("fig07.yaml" if n == 1 else "fig14.yaml")
    tasks = [{"kind": "takeoff", "height_m": 1.0, "duration_s": 6},
             {"kind": "hold", "position_m": [0, 0, 1.0], "duration_s": HOLD_S,
              "swing_control": "on"},
             {"kind": "land", "duration_s": 6, "swing_control": "on"}]
    path = px4_mission(src, folder / f"hover{n}.yaml", base, free_udp_ports(1), tasks=tasks,
                       disturbances=[])
    if n > 2:  # fig14's two vehicles made n: a cone of n cables, 30 deg from the vertical
        import yaml

        m = yaml.safe_load(path.read_text())
        v0 = m["vehicles"][0]
        m["vehicles"] = [dict(v0, name=f"q{i + 1}", mocap_body=f"quad{i + 1}",
                              connection=f"udpin://127.0.0.1:{14540 + base + i}")
                         for i in range(n)]
        m["load"]["cable_lengths_m"] = [1.0] * n
        path.write_text(yaml.safe_dump(m, sort_keys=False))
    return path


def _ulog_rates(ulg: Path, t_from: float, t_to: float) -> dict:
    from pyulog import ULog

    out = {}
    u = ULog(str(ulg), ["vehicle_attitude_setpoint", "vehicle_visual_odometry"])
    for d in u.data_list:
        t = d.data["timestamp"] / 1e6
        t = t[(t >= t_from) & (t <= t_to)]
        if len(t) < 3:
            continue
        gaps = np.diff(t)
        out[d.name] = {"rate_hz": (len(t) - 1) / (t[-1] - t[0]),
                       "gap_p50_ms": 1e3 * float(np.percentile(gaps, 50)),
                       "gap_p99_ms": 1e3 * float(np.percentile(gaps, 99)),
                       "gap_max_ms": 1e3 * float(gaps.max())}
    return out


def run(n: int, px4_dir: Path, folder: Path) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    base = free_instance_base(n)
    mission = _mission_for(n, folder, base)
    plant = Px4Plant(folder, px4_dir, n=n, mission=mission, base=base,
                     extra=("--px4-param", "SDLOG_PROFILE=5"))
    res: dict = {"vehicles": n}
    with plant:
        plant.wait_connected()
        nice = ["nice", "-n", "-10"] if os.geteuid() == 0 else []
        out = open(folder / "fly.out", "w")
        app = subprocess.Popen([*nice, sys.executable, "-m", "offboard.cli", "fly", str(mission),
                                "--log", str(folder / "flight.mcap"), "--ctl-port",
                                str(free_udp_ports(1)), "--plain"], cwd=REPO, stdout=out,
                               stderr=subprocess.STDOUT)
        try:
            from sitl_plant.control_port import request

            def status():
                return request({"cmd": "status"}, port=plant.control_port, timeout_s=2.0,
                               retries=2)
            # from 4 s after every vehicle is armed in OFFBOARD (taking off), MEASURE_S long:
            # the figures hold whether or not the flight then goes as planned (app exit below)
            end = time.monotonic() + 60.0
            while time.monotonic() < end:
                tr = request({"cmd": "truth"}, port=plant.control_port, timeout_s=2.0)
                if all(v["armed"] and v["mode"] == "OFFBOARD" for v in tr["vehicles"]):
                    break
                time.sleep(0.2)
            else:
                raise RuntimeError("not armed:\n" + (folder / "fly.out").read_text()[-2000:])
            time.sleep(4.0)
            st0 = status()
            request({"cmd": "status", "reset_slip": True}, port=plant.control_port,
                    timeout_s=2.0)
            pids = {"px4": [v["px4_pid"] for v in st0["vehicles"]], "plant": [plant.proc.pid],
                    "app": [app.pid]}
            c0 = {k: [cpu_s(p) for p in v] for k, v in pids.items()}
            w0 = time.monotonic()
            px4_t0 = st0["t_s"]
            time.sleep(MEASURE_S)
            w1 = time.monotonic()
            c1 = {k: [cpu_s(p) for p in v] for k, v in pids.items()}
            st1 = status()
            px4_t1 = st1["t_s"]
            app.wait(90.0)
        finally:
            if app.poll() is None:
                app.kill()
                app.wait()
            out.close()
    wall = w1 - w0
    cpu = {k: [100.0 * (b - a) / wall for a, b in zip(c0[k], c1[k])] for k in c0}
    res["cpu_pct"] = {"px4_each": cpu["px4"], "px4": sum(cpu["px4"]), "plant": cpu["plant"][0],
                      "app": cpu["app"][0]}
    res["cpu_pct"]["total"] = res["cpu_pct"]["px4"] + res["cpu_pct"]["plant"] + \
        res["cpu_pct"]["app"]
    res["step_lateness_ms"] = st1["slip"]
    res["round_trip_ms"] = [v["round_trip_ms"] for v in st1["vehicles"]]
    res["app_exit"] = app.returncode
    text = (folder / "fly.out").read_text()
    res["app_failures"] = "; ".join(ln.strip() for ln in text.splitlines()
                                    if ln.startswith("  t=") and "failsafe" in ln)[:200]
    # PX4's clock is the plant's: the window in PX4 time
    res["ulog"] = []
    for v in plant.addresses["vehicles"]:
        ulogs = sorted(Path(v["ulog_dir"]).glob("*/*.ulg"))
        res["ulog"].append({"file": str(ulogs[-1]) if ulogs else None,
                            **(_ulog_rates(ulogs[-1], px4_t0, px4_t1) if ulogs else {})})
    return res


def _print(r: dict) -> None:
    c = r["cpu_pct"]
    print(f"{r['vehicles']} vehicle(s): CPU % of one core: PX4 {c['px4']:.0f} "
          f"({', '.join(f'{x:.0f}' for x in c['px4_each'])}), plant {c['plant']:.0f}, app "
          f"{c['app']:.0f}; total {c['total']:.0f}  (app exit {r['app_exit']}"
          f"{': ' + r['app_failures'] if r['app_failures'] else ''})")
    s = r["step_lateness_ms"]
    print(f"  lockstep step lateness p50 {s['p50_ms']:.2f} p99 {s['p99_ms']:.2f} max "
          f"{s['max_ms']:.2f} ms; HIL round trip p50/p99/max "
          + "; ".join(f"{x['p50']:.2f}/{x['p99']:.2f}/{x['max']:.1f}" for x in r["round_trip_ms"])
          + " ms")
    for i, u in enumerate(r["ulog"]):
        for topic, name in (("vehicle_attitude_setpoint", "setpoints"),
                            ("vehicle_visual_odometry", "vision")):
            if topic in u:
                x = u[topic]
                print(f"  q{i + 1} {name} PX4 received: {x['rate_hz']:.1f} Hz, gaps p50 "
                      f"{x['gap_p50_ms']:.1f} p99 {x['gap_p99_ms']:.1f} max "
                      f"{x['gap_max_ms']:.1f} ms")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=os.environ.get("PX4_SITL_DIR",
                                                    str(REPO.parent / "shared" / "px4-sitl")))
    ap.add_argument("--vehicles", default="1,2,4")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_px4_") as tmp:
        for n in [int(x) for x in args.vehicles.split(",")]:
            r = run(n, Path(args.px4), Path(tmp) / f"n{n}")
            _print(r)
            results.append(r)
    print(json.dumps(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
