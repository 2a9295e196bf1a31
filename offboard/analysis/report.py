"""Mission report: per-segment and per-disturbance figures from a trace and the runner's events.

The JSON contract of `offboard sim --report` (and `offboard report LOG`):
mission, vehicles, sim_time_s, wall_time_s, realtime_factor, ok, failures,
segments[]: name, kind, task_index, t_start_s, t_end_s, swing_control, switches, max_swing_deg,
    swing_settle_s, settle_from_s, trail_deg, max_raw_swing_deg, load_rms_error_m,
    load_max_error_m, error_from_s, tension_share, slack_s
disturbances[]: t_s, body, impulse_n_s, peak_swing_deg, settle_s
slack[]: vehicle, t_s, duration_s, failed (each interval a cable went slack in flight; from
    the runner's "slack" events, at the control rate)
`offboard report LOG` adds complete and log{complete, why, ends_at_s, planned_s, end_record,
    mcap_footer} (offboard.analysis.logread.mark_report; a log cut short is never ok)
Swing is measured only while the load is off the floor (take-off and landing excluded), against
the load's own steady trail (offboard.analysis.metrics: the cable direction drag and a steady
wind give it when nothing swings); `trail_deg` is the largest angle of that trail from the
desired direction in the segment and `max_raw_swing_deg` the largest angle from the desired
direction itself (the failure check's swing_limit_deg is on that one).
Settle: from the waypoint reference's arrival (waypoint segments), a poke, or the segment start,
until the swing stays under 1 deg for the rest of the window; None if it never does.
Circle errors are taken after the first revolution (spin-up included), as the paper's figures
show the steady circle; a circle of one revolution or less, after its spin-up.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from offboard.analysis.logread import mark_report
from offboard.analysis.metrics import (Trace, load_errors_m, settle_time_s, swing_about_trail_deg,
                                       swing_angle_deg, tension_share)

SETTLE_THRESHOLD_DEG = 1.0


def _segments_from_events(events: Sequence[dict], t_end_s: float) -> list[dict]:
    segs = []
    for ev in events:
        if ev.get("kind") == "task":
            segs.append({"segment": ev["segment"], "name": ev["name"], "kind": ev["task_kind"],
                         "task_index": ev["index"], "t_start_s": ev["t_s"],
                         "swing_control": "on" if ev.get("swing_control") else "off",
                         "arrival_s": ev.get("arrival_s", 0.0),
                         "steady_from_s": ev.get("steady_from_s", 0.0), "switches": []})
        elif ev.get("kind") == "swing_switch" and segs:
            segs[-1]["switches"].append({"t_s": ev["t_s"], "on": ev["on"],
                                         "source": ev.get("source", "?")})
    for a, b in zip(segs, segs[1:]):
        a["t_end_s"] = b["t_start_s"]
    if segs:
        segs[-1]["t_end_s"] = t_end_s
    return segs


def build_report(mission_name: str, vehicle_names: Sequence[str], trace: Trace,
                 events: Sequence[dict], disturbances: Sequence, failures: Sequence[str],
                 sim_time_s: float, wall_time_s: float) -> dict:
    t = trace.t_s
    t_end = float(t[-1]) if len(t) else 0.0
    airborne = ~trace.load_on_floor if trace.load_on_floor is not None else np.ones(len(t), bool)
    raw = swing_angle_deg(trace.rho_m, trace.rho_ref_m) if len(t) else np.zeros(0)
    swing, trail = swing_about_trail_deg(trace)
    swing_air = np.where(airborne, swing, 0.0)
    slack = [{"vehicle": ev["vehicle"] if isinstance(ev["vehicle"], str)
              else vehicle_names[ev["vehicle"]], "t_s": round(float(ev["t_s"]), 3),
              "duration_s": round(float(ev["duration_s"]), 3), "failed": bool(ev.get("failed")),
              "after_poke": bool(ev.get("after_poke"))}
             for ev in events if ev.get("kind") == "slack"]
    segments = []
    for seg in _segments_from_events(events, t_end):
        t0, t1 = seg["t_start_s"], seg["t_end_s"]
        sel = (t >= t0) & (t < t1)
        air = sel & airborne
        settle_from = t0 + (seg["arrival_s"] if seg["kind"] == "waypoint" else 0.0)
        err_from = t0 + seg["steady_from_s"]
        esel = air & (t >= err_from)
        rms, mx = load_errors_m(trace.load_m[esel], trace.load_ref_m[esel])
        segments.append({
            "name": seg["name"], "kind": seg["kind"], "task_index": seg["task_index"],
            "t_start_s": round(t0, 3), "t_end_s": round(t1, 3),
            "swing_control": seg["swing_control"], "switches": seg["switches"],
            "max_swing_deg": float(swing[air].max()) if air.any() else 0.0,
            "swing_settle_s": settle_time_s(t, swing_air, settle_from, t1, SETTLE_THRESHOLD_DEG)
            if air.any() else None,
            "settle_from_s": round(settle_from, 3),
            "trail_deg": float(trail[air].max()) if air.any() else 0.0,
            "max_raw_swing_deg": float(raw[air].max()) if air.any() else 0.0,
            "load_rms_error_m": rms, "load_max_error_m": mx, "error_from_s": round(err_from, 3),
            "tension_share": tension_share(trace.tension_n[:, air]),
            "slack_s": round(sum(e["duration_s"] for e in slack if t0 <= e["t_s"] < t1), 3),
        })
    dist_out = []
    times = sorted(float(d.t_s) for d in disturbances)
    for d in disturbances:
        t0 = float(d.t_s)
        later = [x for x in times if x > t0]
        seg_end = next((s["t_end_s"] for s in segments if s["t_start_s"] <= t0 < s["t_end_s"]),
                       t_end)
        t1 = min([seg_end] + later)
        sel = (t >= t0) & (t <= t1) & airborne
        dist_out.append({
            "t_s": t0, "body": d.body if isinstance(d.body, str) else vehicle_names[d.body],
            "impulse_n_s": list(d.impulse_n_s),
            "peak_swing_deg": float(swing[sel].max()) if sel.any() else 0.0,
            "settle_s": settle_time_s(t, swing_air, t0, t1, SETTLE_THRESHOLD_DEG),
        })
    return {
        "mission": mission_name, "vehicles": list(vehicle_names),
        "sim_time_s": round(sim_time_s, 3), "wall_time_s": round(wall_time_s, 3),
        "realtime_factor": round(sim_time_s / wall_time_s, 2) if wall_time_s > 0 else None,
        "ok": not failures, "failures": list(failures),
        "segments": segments, "disturbances": dist_out, "slack": slack,
    }


def log_failures(events: Sequence[dict]) -> list[str]:
    """A flight log's failures as `offboard fly --report` judges them: every failure and
    failsafe event (a lost link, a swing past the limit...), with its time."""
    return [f"t={e['t_s']:.2f}s: {e['text']}" for e in events
            if e.get("kind") in ("failure", "failsafe")]


def report_of_log(contents, mission_name: str, vehicle_names: Sequence[str],
                  wall_time_s: float = 0.0, failures: Sequence[str] = ()) -> dict:
    """The report of a flight log (`logtrace.load_log`'s contents): its events' failures and
    `failures`, its source (truth or estimate), and never ok when the log was cut short."""
    rep = build_report(mission_name, vehicle_names, contents.trace, contents.events,
                       contents.disturbances, log_failures(contents.events) + list(failures),
                       contents.t_end_s, wall_time_s)
    rep["source"] = contents.source
    return mark_report(rep, contents.status)


def summary_table(report: dict) -> str:
    """A plain-text table of the report for the terminal."""
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    rows = [f"mission {report['mission']}: {'OK' if report['ok'] else 'FAILED'}  "
            f"sim {report['sim_time_s']:.1f} s in {report['wall_time_s']:.1f} s "
            f"({f(report['realtime_factor'], '.1f')}x real time)", ""]
    head = (f"{'segment':<22}{'kind':<9}{'t0':>7}{'t1':>7}{'swing':>7}{'max':>8}{'settle':>8}"
            f"{'rms':>8}{'max err':>8}  share")
    rows += [head, "-" * len(head)]
    for s in report["segments"]:
        share = ("/".join(f"{x:.2f}" for x in s["tension_share"]) if s["tension_share"]
                 else "-")  # no tension known (no truth, or its log cut short)
        sw = s["swing_control"] + ("*" if s["switches"] else "")
        rows.append(f"{s['name'][:21]:<22}{s['kind']:<9}{s['t_start_s']:7.1f}{s['t_end_s']:7.1f}"
                    f"{sw:>7}{s['max_swing_deg']:7.1f}°{f(s['swing_settle_s'], '7.2f'):>8}"
                    f"{s['load_rms_error_m']:8.3f}{s['load_max_error_m']:8.3f}  {share}")
    if report["disturbances"]:
        rows += ["", f"{'poke at':>8}{'body':>7}{'peak':>8}{'settle':>8}"]
        for d in report["disturbances"]:
            rows.append(f"{d['t_s']:8.1f}{d['body']:>7}{d['peak_swing_deg']:7.1f}°"
                        f"{f(d['settle_s'], '7.2f'):>8}")
    if report.get("slack"):
        rows += ["", f"{'slack at':>8}{'cable':>7}{'for':>8}"]
        for e in report["slack"]:
            rows.append(f"{e['t_s']:8.2f}{e['vehicle']:>7}{e['duration_s']:7.2f}s"
                        + ("  (failed)" if e["failed"] else
                           "  (after a poke)" if e.get("after_poke") else ""))
    if report["failures"]:
        rows += ["", "failures:"] + [f"  {x}" for x in report["failures"]]
    rows.append("(* = swing control switched during the segment; settle in s, errors in m)")
    return "\n".join(rows)
