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
    """(results, series, declared, mission); results["vehicles"][i][field] and
    results["load_drag"] are Estimate or Missing. Raises LogError."""
    s, d, mission = read_series(path, mocap_latency_s)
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
    return results, s, d, mission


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


def write_rig(path: str, mission, results: dict, log_path: str) -> None:
    doc = rig_document(mission, results, log_path)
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


def run_identify(log_path: str, out_path: Optional[str], plot_dir: Optional[str],
                 mocap_latency_s: Optional[float] = None,
                 say: Callable[[str], None] = print) -> tuple[dict, list[str]]:
    """Identify, write RIG.yaml and figures; returns (results, written paths). LogError
    before anything is written."""
    results, s, d, mission = identify_log(log_path, mocap_latency_s)
    for line in summary_lines(results, mission):
        say(line)
    written = []
    if out_path:
        write_rig(out_path, mission, results, log_path)
        written.append(out_path)
    if plot_dir:
        os.makedirs(plot_dir, exist_ok=True)
        written += write_figures(plot_dir, results, s, d, mission)
    return results, written


# ----------------------------------------------------------------------------- figures
def write_figures(out: str, results: dict, s: I.FlightSeries, d: I.Declared, mission) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for i, v in enumerate(mission.vehicles):
        r = results["vehicles"][i]
        tau = r["attitude_time_constant_s"]
        if isinstance(tau, I.Estimate):
            paths.append(_attitude_figure(plt, os.path.join(out, f"{v.name}_attitude.png"),
                                          s, i, tau, v.name))
        paths.append(_hover_cable_figure(plt, os.path.join(out, f"{v.name}_hover_cable.png"),
                                         s, d, i, r, v.name))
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

