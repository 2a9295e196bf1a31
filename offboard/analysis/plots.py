"""Paper-style figures from a Trace: positions over time, swing angle, the path seen from above.

matplotlib with the Agg backend (no screen needed). Each function writes one PNG and returns
its path.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from offboard.analysis.metrics import Trace, swing_angle_deg  # noqa: E402

_VEHICLE_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
                    "tab:olive", "tab:cyan", "tab:gray")


def _shade_swing_on(ax, trace: Trace) -> None:
    on = trace.swing_on.astype(int)
    if not len(on):
        return
    edges = np.flatnonzero(np.diff(np.r_[0, on, 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        ax.axvspan(trace.t_s[a], trace.t_s[min(b, len(trace.t_s) - 1)], color="tab:green",
                   alpha=0.08, lw=0)


def positions_figure(trace: Trace, title: str, path: str, vehicle_names=None) -> str:
    """Load and vehicle x and y over time, references dashed; swing control on shaded green."""
    n = trace.vehicle_m.shape[0]
    names = vehicle_names or [f"Q{i + 1}" for i in range(n)]
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for k, (ax, axis) in enumerate(zip(axes[:2], "xy")):
        _shade_swing_on(ax, trace)
        ax.plot(trace.t_s, trace.load_ref_m[:, k], "k--", lw=1, label="load ref")
        ax.plot(trace.t_s, trace.load_m[:, k], "tab:red", lw=1.5, label="load")
        for i in range(n):
            ax.plot(trace.t_s, trace.vehicle_m[i, :, k], color=_VEHICLE_COLOURS[i % 8], lw=1,
                    label=names[i])
        ax.set_ylabel(f"{axis} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2 + n)
    sw = swing_angle_deg(trace.rho_m, trace.rho_ref_m)
    if trace.load_on_floor is not None:
        sw = np.where(trace.load_on_floor, np.nan, sw)
    _shade_swing_on(axes[2], trace)
    axes[2].plot(trace.t_s, sw, "tab:red", lw=1)
    axes[2].axhline(1.0, color="k", lw=0.6, ls=":")
    axes[2].set_ylabel("swing [deg]")
    axes[2].set_xlabel("time [s]  (green: swing control on)")
    axes[2].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Title": title})  # readable without a viewer
    plt.close(fig)
    return path


def top_view_figure(trace: Trace, title: str, path: str, vehicle_names=None) -> str:
    """The paths seen from above: load reference and flown, and each vehicle."""
    n = trace.vehicle_m.shape[0]
    names = vehicle_names or [f"Q{i + 1}" for i in range(n)]
    air = ~trace.load_on_floor if trace.load_on_floor is not None else slice(None)
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    ax.plot(trace.load_ref_m[air, 0], trace.load_ref_m[air, 1], "k--", lw=1, label="load ref")
    ax.plot(trace.load_m[air, 0], trace.load_m[air, 1], "tab:red", lw=1.2, label="load")
    for i in range(n):
        ax.plot(trace.vehicle_m[i, air, 0], trace.vehicle_m[i, air, 1],
                color=_VEHICLE_COLOURS[i % 8], lw=0.8, label=names[i])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Title": title})  # readable without a viewer
    plt.close(fig)
    return path


def write_figures(trace: Trace, name: str, out_dir: str, vehicle_names=None,
                  note: str = "") -> list[str]:
    """The two figures in `out_dir` (made if missing); `note` ends each title (a log cut
    short: " (cut at 3.0 s of 62 s)")."""
    os.makedirs(out_dir, exist_ok=True)
    return [
        positions_figure(trace, f"{name}: positions and swing{note}", os.path.join(
            out_dir, f"{name}_positions.png"), vehicle_names),
        top_view_figure(trace, f"{name}: seen from above{note}", os.path.join(
            out_dir, f"{name}_top.png"), vehicle_names),
    ]
