"""`offboard tune --verify`: the tuned mission flown in real time through `offboard fly --sitl`.

The mission with the tuned gains (DIR/verify/mission.yaml, its vehicles' MAVSDK links, mocap
and control ports moved to free loopback ports so a verification never collides with another
flight on this machine) is flown by the flight application against the built-in MAVLink plant
in real time, and again in lockstep. Both traces go through the same report and figures
(DIR/verify/realtime-*.png beside DIR/verify/lockstep-*.png) and a table compares their
scored items.
"""

from __future__ import annotations

import copy
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Optional

import yaml

from offboard.studies.tune import space


def free_udp_ports(n: int) -> list[int]:
    """n UDP ports free on 127.0.0.1 right now (the kernel's choice)."""
    socks, ports = [], []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


def loopback_mission(data: dict, values: dict) -> tuple[dict, int]:
    """The mission with the tuned values, on free loopback ports; (data, control port)."""
    d = space.with_values(data, values)
    n = len(d["vehicles"])
    ports = free_udp_ports(n + 2)
    d["vehicles"] = [dict(v, connection=f"udpin://127.0.0.1:{ports[i]}")
                     for i, v in enumerate(copy.deepcopy(d["vehicles"]))]
    d["mocap"] = dict(d.get("mocap") or {}, host="127.0.0.1", port=ports[n])
    return d, ports[n + 1]


def _figures(trace, name: str, folder: Path, prefix: str, vehicles) -> list[str]:
    from offboard.analysis.plots import write_figures

    return list(write_figures(trace, f"{prefix}-{name}", str(folder), vehicles))


def verify_tuned(mission_path: str, data: dict, values: dict, out: Path,
                 progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly the tuned mission with `offboard fly --sitl` and in lockstep; figures and a table.
    Returns {"text", "figures", "exit_code", "realtime", "lockstep"}."""
    from offboard.analysis.logtrace import load_flown
    from offboard.analysis.report import build_report, log_failures
    from offboard.mission.loader import Mission
    from offboard.studies.tune.draws import Draw, pendulum_period_s
    from offboard.studies.tune.evaluate import Job, fly, scored_items

    say = progress or (lambda line: None)
    folder = out / "verify"
    folder.mkdir(parents=True, exist_ok=True)
    d, ctl_port = loopback_mission(data, values)
    mpath = folder / "mission.yaml"
    mpath.write_text(f"# {mission_path} with the tuned gains (offboard tune --verify), on "
                     f"free loopback ports\n" + yaml.safe_dump(d, sort_keys=False))
    mission = Mission.model_validate(d)
    log, report = folder / "flight.mcap", folder / "report.json"
    for stale in (log, Path(str(log) + ".truth.mcap"), report):
        if stale.exists():
            stale.unlink()
    say(f"verify: flying {mpath} with offboard fly --sitl --realtime in real time "
        f"(about {mission.duration_s or 0:.0f} s)")
    w0 = time.perf_counter()
    # --realtime: the flight at real-time priority where allowed (else nice), as a ground
    # station should fly; starved beside a busy test suite a poke was left swinging past
    # the window (the real-time poke censored, the lockstep one settled in 1.28 s)
    proc = subprocess.run([sys.executable, "-m", "offboard.cli", "fly", str(mpath), "--sitl",
                           "--realtime", "--plain", "--log", str(log), "--report", str(report),
                           "--ctl-port", str(ctl_port)],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True)
    wall = time.perf_counter() - w0
    t_pend = pendulum_period_s(sum(mission.load.cable_lengths_m) /
                               len(mission.load.cable_lengths_m))
    figures: list[str] = []
    rt = {"exit_code": proc.returncode, "wall_s": round(wall, 1)}
    from offboard.studies.runs import derive

    contents = load_flown(str(log))
    if contents is not None:
        failures = log_failures(contents.events)
        if not contents.status.complete:  # a log cut short: the flight is not verified
            failures.append(f"log {contents.status.why}")
        rec = build_report(mission.name, mission.vehicle_names, contents.trace,
                           contents.events, contents.disturbances, failures, contents.t_end_s,
                           wall)
        rec["derived"] = derive(rec, contents.trace, mission)
        items, raw = scored_items(rec["derived"], t_pend)
        rt.update(ok=proc.returncode == 0 and not failures, failures=failures, raw=raw,
                  source=contents.source)
        figures += _figures(contents.trace, mission.name, folder, "realtime",
                            mission.vehicle_names)
    else:
        rt.update(ok=False, failures=[f"offboard fly exited {proc.returncode} without a log: "
                                      f"{proc.stderr.strip()[-400:]}"], raw={})
    n = len(mission.vehicles)
    declared = Draw(cable_factor=(1.0,) * n, hover_thrust_offset=(0.0,) * n,
                    inner_loop_speed=(1.0,) * n)
    # measured as the real-time flight is (1 deg), not with the search's margin
    ls = fly(Job(("verify", 0, 0), d, declared.as_dict(), t_pend, keep_trace=True,
                 settle_margin=1.0))
    figures += _figures(ls.trace, mission.name, folder, "lockstep", mission.vehicle_names)
    lock = {"ok": ls.ok, "failures": ls.failures, "raw": ls.raw}
    say(f"verify: offboard fly exited {proc.returncode} after {wall:.0f} s")
    return {"text": _table(rt, lock, figures, out), "figures": figures, "realtime": rt,
            "lockstep": lock, "exit_code": proc.returncode}


def _cell(raw: dict, key: str) -> str:
    x = raw.get(key)
    if x is None:
        return "-"
    if "settle_s" in x:
        return "≥ window" if x["censored"] else f"{x['settle_s']:.2f} s ({x['settle_T']:.2f} T)"
    if "height_error_m" in x:
        return f"{100 * x['height_error_m']:.1f} cm height"
    return f"{100 * x['rms_error_m']:.1f} cm"


def _table(rt: dict, lock: dict, figures: list[str], out: Path) -> str:
    keys = sorted(set(rt.get("raw", {})) | set(lock["raw"]))
    lines = [f"`offboard fly --sitl` exit code {rt['exit_code']} after {rt['wall_s']} s; "
             f"real time: {'ok' if rt['ok'] else 'FAILED ' + '; '.join(rt['failures'][:3])}; "
             f"lockstep: {'ok' if lock['ok'] else 'FAILED ' + '; '.join(lock['failures'][:3])}.",
             "", "| Item | Real time (fly --sitl) | Lockstep |", "|---|---|---|"]
    lines += [f"| {k} | {_cell(rt.get('raw', {}), k)} | {_cell(lock['raw'], k)} |" for k in keys]
    lines.append("")
    for f in figures:
        lines.append(f"![{Path(f).stem}]({Path(f).relative_to(out)})")
        lines.append("")
    return "\n".join(lines)
