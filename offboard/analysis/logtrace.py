"""Rebuild a metrics Trace, the events and the disturbances from a flight log (MCAP).

Works on logs of `offboard sim` (true state on /truth) and `offboard fly` (estimates on /tick,
or the plant's truth when it was logged alongside). Tolerates a log cut short by a crash.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from offboard.analysis.flightlog import read_log
from offboard.mission.sim_setup import Disturbance
from offboard.analysis.metrics import TraceRecorder, Trace


@dataclass
class LogContents:
    mission: dict
    trace: Trace
    events: list[dict]
    disturbances: list[Disturbance]
    source: str  # "truth" or "estimate"
    t_end_s: float


def _truth_by_mission_time(truth_path: str, tick_times: list[float]) -> dict[float, dict]:
    """The plant's /truth samples (stamped with its `mission_t_s`) matched to our ticks."""
    times, samples = [], []
    for topic, _t, msg in read_log(truth_path):
        if topic == "/truth" and msg.get("mission_t_s") is not None:
            times.append(msg["mission_t_s"])
            samples.append(msg)
    out: dict[float, dict] = {}
    if not times:
        return out
    arr = np.asarray(times)
    for t in tick_times:
        k = int(np.clip(np.searchsorted(arr, t), 1, len(arr) - 1))
        k = k if abs(arr[k] - t) < abs(arr[k - 1] - t) else k - 1
        if abs(arr[k] - t) <= 0.03:
            out[t] = samples[k]
    return out


def load_log(path: str, truth_path: str | None = None) -> LogContents:
    """Read a flight log; `truth_path`: the plant's truth log of the same flight (--sitl)."""
    mission: dict = {}
    ticks: dict[float, dict] = {}
    truth: dict[float, dict] = {}
    events: list[dict] = []
    for topic, t_s, msg in read_log(path):
        if topic == "/mission":
            mission = msg
        elif topic == "/tick":
            ticks[round(t_s, 4)] = msg
        elif topic == "/truth":
            truth[round(t_s, 4)] = msg
        elif topic == "/event":
            events.append(msg)
    if truth_path:
        truth = _truth_by_mission_time(truth_path, sorted(ticks))
        offsets, pokes = [], []
        for topic, t, msg in read_log(truth_path):  # pokes made through the plant
            if topic == "/truth" and msg.get("mission_t_s") is not None and len(offsets) < 50:
                offsets.append(t - msg["mission_t_s"])  # plant time of mission time 0
            elif topic == "/event" and msg.get("kind") == "disturbance":
                pokes.append(msg)
        t0 = float(np.median(offsets)) if offsets else None
        for msg in pokes:
            if msg.get("mission_t_s") is not None:
                events.append(dict(msg, t_s=msg["mission_t_s"]))
            elif t0 is not None and msg.get("t_s") is not None and msg["t_s"] >= t0:
                # a poke on the plant's control port: stamped with plant time only
                events.append(dict(msg, t_s=msg["t_s"] - t0, mission_t_s=msg["t_s"] - t0))
    n = len(mission.get("vehicles", [])) or (len(next(iter(ticks.values()))["vehicles"])
                                              if ticks else 1)
    rec = TraceRecorder(n)
    use_truth = bool(truth)
    t_end = 0.0
    for t in sorted(ticks):
        tick = ticks[t]
        if "vehicles" not in tick or not tick["vehicles"]:
            continue
        src = truth.get(t) if use_truth else None
        if use_truth and src is None:
            continue
        if src is not None:
            load = np.asarray(src["load_m"], float)
            veh = np.array([v["p_m"] for v in src["vehicles"]], float)
            tension = np.asarray(src["tension_n"], float)
        else:
            load = np.asarray(tick.get("load_est_m") or [np.nan] * 3, float)
            veh = np.array([v.get("est_m") or [np.nan] * 3 for v in tick["vehicles"]], float)
            tension = np.full(n, np.nan)
        rho_ref = np.array([v["rho_ref_m"] for v in tick["vehicles"]], float)
        vref = np.array([v["ref_m"] for v in tick["vehicles"]], float)
        on_floor = bool(tick.get("load_on_floor", False)) or bool(
            src.get("load_on_ground", False) if src else False)
        rec.add(t, load, np.asarray(tick["load_ref_m"], float), load - veh, rho_ref, tension,
                veh, vref, int(tick.get("segment", 0)), bool(tick.get("swing_on")), on_floor)
        t_end = t
    disturbances = [Disturbance(e["t_s"], e.get("body", "load"), tuple(e.get("impulse_n_s",
                                                                            (0, 0, 0))))
                    for e in events if e.get("kind") == "disturbance"]
    return LogContents(mission, rec.trace(), events, disturbances,
                       "truth" if use_truth else "estimate", t_end)
