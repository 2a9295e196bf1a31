"""`offboard identify LOG`: every estimate from one flight log, RIG.yaml and the figures.

The estimators are pure (`identify.py`); this module reads the log, runs them, writes the rig
file and (with a plot folder) one PNG per estimate with the fitted model over the logged data.
"""

from __future__ import annotations

import os
from typing import Callable, Optional

import numpy as np
import yaml

from offboard.analysis import identify as I
from offboard.analysis.identify_log import LogError, missing_names, read_series, rig_document


def identify_log(path: str, mocap_latency_s: Optional[float] = None):
    """(results, series, declared, mission, log status); results["vehicles"][i][field] and
    results["load_drag"] are Estimate or Missing. Raises LogError."""
    s, d, mission, status = read_series(path, mocap_latency_s)
    vehicles = []
    for i in range(s.n_vehicles):
        vehicles.append({"hover_thrust": I.hover_thrust(s, d, i),
                         "attitude_time_constant_s": I.attitude_time_constant(s, i),
                         "cable_length_m": I.cable_length(s, d, i)})
    results = {"vehicles": vehicles, "load_drag": I.load_drag(s, d)}
    if all(isinstance(v["hover_thrust"], I.Missing) for v in vehicles):
        raise LogError(f"{path}: no steady hover in the log (load off the floor, vehicles "
                       "still for a second or more): nothing here can be trusted; fly "
                       "missions/identify.yaml. " + "; ".join(missing_names(results)))
    return results, s, d, mission, status


def summary_lines(results: dict, mission) -> list[str]:
    lines = []

    def show(label, est, unit, declared=None, digits=4):
        if isinstance(est, I.Missing):
            lines.append(f"  {label:28s} -  ({est.reason})")
            return
        lo, hi = est.interval
        dec = "" if declared is None else f"   declared {declared:.{digits}g}"
        lines.append(f"  {label:28s} {est.value:.{digits}g} {unit}  95 % [{lo:.{digits}g}, "
                     f"{hi:.{digits}g}]  from {len(est.windows_s)} window(s){dec}")

    for i, v in enumerate(mission.vehicles):
        r = results["vehicles"][i]
        lines.append(f"{v.name}:")
        show("hover_thrust", r["hover_thrust"], "", v.hover_thrust, 3)
        tau = r["attitude_time_constant_s"]
        show("attitude_time_constant_s", tau, "s", None, 3)
        if isinstance(tau, I.Estimate):
            lines.append(f"  {'':28s} (lag {tau.extra['lag_s']:.3f} s + delay "
                         f"{tau.extra['delay_s']:.3f} s - measurement "
                         f"{tau.extra['measurement_delay_s']:.3f} s; the delay improves the "
                         f"fit by {tau.extra['delay_improves_fit_pct']:.0f} %)")
        show("cable_length_m", r["cable_length_m"], "m", mission.load.cable_lengths_m[i], 4)
    drag = results["load_drag"]
    lines.append(f"load ({mission.load.mocap_body}):")
    show("drag_n_s2_m2", drag, "N s^2/m^2", None, 3)
    if isinstance(drag, I.Estimate):
        lines.append(f"  {'':28s} (linear {drag.extra['linear_n_s_m']:.4f} N s/m; swing damping "
                     f"ratio at 15 deg {drag.extra['damping_ratio_at_15deg']:.3f})")
    return lines


def write_rig(path: str, mission, results: dict, log_path: str, status=None) -> None:
    doc = rig_document(mission, results, log_path, status)
    head = ("# offboard identify: the rig as its flight log shows it.\n"
            "# vehicles/load use the field names of the mission (vehicles[i].hover_thrust,\n"
            "# load.cable_lengths_m, vehicles[i].attitude_time_constant_s: what `gains: auto`\n"
            "# designs for) and of sim.truth (attitude_time_constant_s,\n"
            "# drag_n_s2_m2): paste them into the mission, or under `sim: truth:` to simulate\n"
            "# the rig, or pass this file to `offboard tune MISSION --rig THIS`.\n"
            "# identified: each estimate's standard error, 95 % interval and data windows.\n")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(head)
        yaml.safe_dump(doc, f, sort_keys=False, default_flow_style=None, width=100)
    os.replace(tmp, path)


def identify_ulogs(ulog_paths, results: dict, s: I.FlightSeries, d: I.Declared,
                   mission) -> list[dict]:
    """Vehicle i's figures from PX4's own log (ulog_paths[i], in the mission's vehicle
    order) at the autopilot's rate (offboard.analysis.identify_ulog). LogError on a bad
    ULog or more ULogs than vehicles."""
    from offboard.analysis.identify_ulog import autopilot_series, read_ulog, ulog_offset_s

    if len(ulog_paths) > s.n_vehicles:
        raise LogError(f"{len(ulog_paths)} ULogs for {s.n_vehicles} vehicle(s): one per "
                       "vehicle, in the mission's order")
    out = []
    for i, path in enumerate(ulog_paths):
        try:
            track = read_ulog(path)
        except ValueError as exc:
            raise LogError(str(exc)) from None
        offset = ulog_offset_s(s, i, track)
        ser = autopilot_series(s, i, track, offset, d.hover_thrust[i])
        one = I.Declared((d.vehicle_mass_kg[i],), (d.hover_thrust[i],),
                         d.load_mass_kg / s.n_vehicles, (d.cable_lengths_m[i],), 0.0,
                         d.gravity_m_s2)
        out.append({"path": path, "rate_hz": track.rate_hz, "offset_s": offset,
                    "thr_mdl_fac": track.thr_mdl_fac,
                    "hover_thrust": I.hover_thrust(ser, one, 0),
                    "attitude_time_constant_s": I.attitude_time_constant(ser, 0)})
    return out


def ulog_lines(px4: list[dict], results: dict, mission) -> list[str]:
    """Each ULog's figures beside the MCAP's."""
    lines = []
    for i, r in enumerate(px4):
        lines.append(f"{mission.vehicles[i].name}, from PX4's ULog ({r['rate_hz']:.0f} Hz "
                     f"attitude, clock offset {r['offset_s']:+.3f} s, THR_MDL_FAC "
                     f"{r['thr_mdl_fac']:g}) beside the MCAP's (control rate):")
        for key, digits in (("hover_thrust", 3), ("attitude_time_constant_s", 3)):
            a, b = r[key], results["vehicles"][i][key]
            fa = (f"({a.reason})" if isinstance(a, I.Missing) else
                  f"{a.value:.{digits}f} [{a.interval[0]:.{digits}f}, {a.interval[1]:.{digits}f}]")
            fb = (f"({b.reason})" if isinstance(b, I.Missing) else
                  f"{b.value:.{digits}f} [{b.interval[0]:.{digits}f}, {b.interval[1]:.{digits}f}]")
            lines.append(f"  {key:28s} PX4 {fa}   MCAP {fb}")
        tau = r["attitude_time_constant_s"]
        if isinstance(tau, I.Estimate):
            lines.append(f"  {'':28s} (PX4: lag {tau.extra['lag_s']:.3f} s + delay "
                         f"{tau.extra['delay_s']:.3f} s, no measurement delay)")
    return lines


def run_identify(log_path: str, out_path: Optional[str], plot_dir: Optional[str],
                 mocap_latency_s: Optional[float] = None,
                 say: Callable[[str], None] = print, ulog_paths=()):
    """Identify, write RIG.yaml and figures; returns (results, written paths, log status).
    LogError before anything is written. A log cut short is identified from what it holds
    (RIG.yaml's identified.log_cut says so). ``ulog_paths``: PX4's own logs, one per vehicle
    in order: their figures at the autopilot's rate beside the MCAP's (results["px4"])."""
    results, s, d, mission, status = identify_log(log_path, mocap_latency_s)
    if ulog_paths:
        results["px4"] = identify_ulogs(list(ulog_paths), results, s, d, mission)
    for line in summary_lines(results, mission):
        say(line)
    for line in ulog_lines(results.get("px4", []), results, mission):
        say(line)
    written = []
    if out_path:
        write_rig(out_path, mission, results, log_path, status)
        written.append(out_path)
    if plot_dir:
        os.makedirs(plot_dir, exist_ok=True)
        written += write_figures(plot_dir, results, s, d, mission, status.title_note())
    return results, written, status


# ----------------------------------------------------------------------------- figures
def write_figures(out: str, results: dict, s: I.FlightSeries, d: I.Declared, mission,
                  note: str = "") -> list:
    """One PNG per estimate; `note` follows the vehicle's name in the titles (a log cut
    short: " (cut at 3.0 s of 62 s)")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for i, v in enumerate(mission.vehicles):
        r = results["vehicles"][i]
        tau = r["attitude_time_constant_s"]
        if isinstance(tau, I.Estimate):
            paths.append(_attitude_figure(plt, os.path.join(out, f"{v.name}_attitude.png"),
                                          s, i, tau, v.name + note))
        paths.append(_hover_cable_figure(plt, os.path.join(out, f"{v.name}_hover_cable.png"),
                                         s, d, i, r, v.name + note))
    drag = results["load_drag"]
    if isinstance(drag, I.Estimate):
        paths.append(_drag_figure(plt, os.path.join(out, "load_drag.png"), s, d, drag))
    return paths


def _attitude_figure(plt, path, s, i, est, name):
    wins = I.doublet_windows(s, i) or I.excited_windows(s, i)
    wins = wins[:6]
    dt = float(np.median(np.diff(s.t_s)))
    roll_m, pitch_m = I.roll_pitch_rad(s.vehicle_q[:, i])
    lag, delay = est.extra["lag_s"], est.extra["delay_s"]
    fig, axes = plt.subplots(len(wins), 1, figsize=(9, 2.2 * len(wins)), squeeze=False)
    for ax, (a, b) in zip(axes[:, 0], wins):
        t = s.t_s[a:b]
        axis = int(np.argmax(np.ptp(s.setpoint[a:b, i, :2], axis=0)))
        meas = (roll_m, pitch_m)[axis][a:b]
        u = s.setpoint[a:b, i, axis]
        y = meas - np.mean(meas - u)
        fit = I.first_order_response(u, y[0], dt, lag, delay)
        label = ("roll", "pitch")[axis]
        ax.step(t, np.degrees(u), where="post", color="0.6", label=f"{label} setpoint")
        ax.plot(t, np.degrees(y), ".", ms=3, color="tab:blue", label="mocap")
        ax.plot(t, np.degrees(fit), color="tab:red",
                label=f"lag {lag:.3f} s + delay {delay:.3f} s")
        ax.set_ylabel("deg")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("mission time [s]")
    fig.suptitle(f"{name}: attitude response, time constant {est.value:.3f} s "
                 f"(95 % {est.interval[0]:.3f}-{est.interval[1]:.3f})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _hover_cable_figure(plt, path, s, d, i, r, name):
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(s.t_s, s.setpoint[:, i, 3], color="0.5", lw=0.8, label="thrust sent")
    h = r["hover_thrust"]
    if isinstance(h, I.Estimate):
        for w0, w1 in h.windows_s:
            a1.axvspan(w0, w1, color="tab:green", alpha=0.15)
        need = h.value * (d.vehicle_mass_kg[i] + d.load_mass_kg / s.n_vehicles) / \
            d.vehicle_mass_kg[i]
        a1.axhline(need, color="tab:green",
                   label=f"hover with load from hover_thrust {h.value:.3f}")
    a1.axhline(d.hover_thrust[i] * (d.vehicle_mass_kg[i] + d.load_mass_kg / s.n_vehicles) /
               d.vehicle_mass_kg[i], color="tab:red", ls="--",
               label=f"declared hover_thrust {d.hover_thrust[i]:.3f}")
    a1.set_ylabel("thrust 0..1")
    a1.legend(fontsize=7)
    dist = np.linalg.norm(s.load_m - s.vehicle_m[:, i], axis=1)
    a2.plot(s.t_s, dist, color="tab:blue", lw=0.8, label="vehicle-load distance (mocap)")
    c = r["cable_length_m"]
    if isinstance(c, I.Estimate):
        a2.axhline(c.value, color="tab:green", label=f"cable {c.value:.4f} m")
    a2.axhline(d.cable_lengths_m[i], color="tab:red", ls="--",
               label=f"declared {d.cable_lengths_m[i]:.3f} m")
    a2.set_ylim(0.8 * d.cable_lengths_m[i], 1.25 * d.cable_lengths_m[i])
    a2.set_ylabel("m")
    a2.set_xlabel("mission time [s]")
    a2.legend(fontsize=7)
    fig.suptitle(f"{name}: hover thrust and cable length")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _drag_figure(plt, path, s, d, est):
    t = s.t_s
    v = I._derivative(t, s.load_m, 0.2)
    speed = np.linalg.norm(v, axis=1)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for w0, w1 in est.windows_s:
        k = (t >= w0) & (t <= w1)
        ax.plot(t[k], speed[k], color="tab:blue", lw=0.8, label="load speed (mocap)")
        force = est.value * speed[k] ** 2 + est.extra["linear_n_s_m"] * speed[k]
        ax2 = ax.twinx()
        ax2.plot(t[k], force * 1e3, color="tab:red", lw=0.8, label="fitted drag force")
        ax2.set_ylabel("mN", color="tab:red")
    ax.set_xlabel("mission time [s]")
    ax.set_ylabel("m/s", color="tab:blue")
    ax.set_title(f"load drag {est.value:.4f} N s^2/m^2 (95 % {est.interval[0]:.4f}-"
                 f"{est.interval[1]:.4f}), linear {est.extra['linear_n_s_m']:.4f} N s/m; "
                 f"swing damping ratio at 15 deg {est.extra['damping_ratio_at_15deg']:.3f}",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

