"""A flight log (of `offboard fly` or `offboard sim`) as the arrays `offboard identify` fits,
and the rig file it writes.

Reads the /mission record (the mission text, validated again: the declared masses, cable
lengths and mocap latency) and every /tick (setpoints, mocap estimates) up to the last whole
record. A log without them is not a flight log of this project: `LogError`.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from offboard.analysis.identify import Declared, Estimate, FlightSeries, Missing


class LogError(Exception):
    """The log cannot be identified from; the message says why."""


def read_series(path: str, mocap_latency_s: Optional[float] = None):
    """(FlightSeries, Declared, mission, LogStatus) from a flight log (one cut short is read
    as far as it goes; its status says so).

    mocap_latency_s: the mocap system's own delay before a sample is stamped; default the
    mission's `sim.mocap.latency_s` for logs of the simulators (sim, fly --sitl), else 0."""
    from offboard.analysis.logread import LogReader, NotAFlightLog
    from offboard.mission.loader import MissionError, parse_mission

    mission_rec, ticks, pokes = None, [], []
    try:
        reader = LogReader(path)
        for topic, t_s, msg in reader:
            if topic == "/mission" and isinstance(msg, dict):
                mission_rec = msg
            elif topic == "/tick" and isinstance(msg, dict) and msg.get("vehicles"):
                ticks.append((t_s, msg))
            elif topic == "/event" and isinstance(msg, dict) and \
                    msg.get("kind") == "disturbance":
                pokes.append(float(msg.get("t_s", t_s)))
        status = reader.status()
    except NotAFlightLog as exc:
        raise LogError(str(exc)) from None
    if mission_rec is None or "text" not in mission_rec:
        raise LogError(f"{path}: no /mission record: not a flight log of offboard fly or "
                       "offboard sim")
    try:
        mission = parse_mission(mission_rec["text"], mission_rec.get("file") or path)
    except MissionError as exc:
        raise LogError(f"{path}: the mission recorded in the log does not validate: "
                       f"{exc}") from None
    if len(ticks) < 50:
        raise LogError(f"{path}: {len(ticks)} control ticks: too short a flight to identify "
                       "anything")
    ticks.sort(key=lambda x: x[0])
    nv = len(mission.vehicles)
    n = len(ticks)
    t = np.array([x[0] for x in ticks])
    sp = np.full((n, nv, 4), np.nan)
    pos = np.full((n, nv, 3), np.nan)
    vel = np.full((n, nv, 3), np.nan)
    q = np.full((n, nv, 4), np.nan)
    age = np.full((n, nv), np.nan)
    load = np.full((n, 3), np.nan)
    stale = np.zeros(n, bool)
    floor = np.zeros(n, bool)
    swing = np.zeros(n, bool)
    kinds = []
    doublet = np.zeros(n)
    half = np.zeros(n)
    for k, (_t, m) in enumerate(ticks):
        for i, v in enumerate(m["vehicles"][:nv]):
            sp[k, i] = v.get("setpoint") or np.nan
            pos[k, i] = v.get("est_m") or np.nan
            vel[k, i] = v.get("est_v_m_s") or np.nan
            if v.get("est_q_wxyz") is not None:
                q[k, i] = v["est_q_wxyz"]
            if v.get("est_age_s") is not None:
                age[k, i] = v["est_age_s"]
        load[k] = m.get("load_est_m") or np.nan
        stale[k] = bool(m.get("load_stale"))
        floor[k] = bool(m.get("load_on_floor"))
        swing[k] = bool(m.get("swing_on"))
        kinds.append(str(m.get("kind", "")))
        j = m.get("task_index")
        if isinstance(j, int) and 0 <= j < len(mission.tasks):
            task = mission.tasks[j]
            doublet[k] = math.radians(float(getattr(task, "doublet_deg", 0.0) or 0.0))
            half[k] = float(getattr(task, "doublet_s", 0.0) or 0.0)
    if not np.isfinite(q).any():
        raise LogError(f"{path}: the log has no measured attitudes (est_q_wxyz): written by an "
                       "older offboard; fly it again")
    simulated = mission_rec.get("mode") == "sim" or bool(mission_rec.get("sitl"))
    if mocap_latency_s is None:
        mocap_latency_s = float(mission.sim.mocap.latency_s) if simulated else 0.0
    mean_age = float(np.nanmean(age)) if np.isfinite(age).any() else 0.0
    sd_age = float(np.nanstd(age)) if np.isfinite(age).any() else 0.0
    series = FlightSeries(t, sp, pos, vel, q, load, stale, floor, swing, kinds, tuple(pokes),
                          mocap_delay_s=mocap_latency_s + mean_age, mocap_delay_sd_s=sd_age,
                          doublet_rad=doublet,
                          doublet_half_s=half)
    d = Declared(tuple(v.mass_kg for v in mission.vehicles),
                 tuple(v.hover_thrust for v in mission.vehicles), mission.load.mass_kg,
                 tuple(mission.load.cable_lengths_m),
                 math.radians(mission.load.formation_half_angle_deg) if nv > 1 else 0.0)
    return series, d, mission, status


def rig_document(mission, results: dict, log_path: str, status=None) -> dict:
    """RIG.yaml: the estimates under the mission's and sim.truth's field names, with the
    uncertainty and the data of each under `identified:` (and, from a log cut short,
    `log_cut:` saying so)."""
    vehicles, prov_v = [], []
    for i, v in enumerate(mission.vehicles):
        entry, prov = {}, {"name": v.name}
        for key in ("hover_thrust", "attitude_time_constant_s"):
            est = results["vehicles"][i][key]
            prov[key] = est.as_dict()
            if isinstance(est, Estimate):
                entry[key] = round(est.value, 4)
        vehicles.append(entry)
        prov_v.append(prov)
    load, prov_l = {}, {}
    cables = [results["vehicles"][i]["cable_length_m"] for i in range(len(mission.vehicles))]
    prov_l["cable_lengths_m"] = [c.as_dict() for c in cables]
    if all(isinstance(c, Estimate) for c in cables):
        load["cable_lengths_m"] = [round(c.value, 4) for c in cables]
    drag = results["load_drag"]
    prov_l["drag_n_s2_m2"] = drag.as_dict()
    if isinstance(drag, Estimate):
        load["drag_n_s2_m2"] = round(drag.value, 5)
    identified = {"log": log_path, "mission": mission.name}
    if status is not None and not status.complete:
        identified["log_cut"] = status.why
    identified.update(vehicles=prov_v, load=prov_l)
    return {"vehicles": vehicles, "load": load, "identified": identified}


def missing_names(results: dict) -> list[str]:
    out = []
    for i, v in enumerate(results["vehicles"]):
        for key, est in v.items():
            if isinstance(est, Missing):
                out.append(f"vehicles[{i}].{key}: {est.reason}")
    if isinstance(results["load_drag"], Missing):
        out.append(f"load.drag_n_s2_m2: {results['load_drag'].reason}")
    return out
