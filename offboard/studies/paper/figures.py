"""The report's figures (matplotlib, Agg): per experiment, heat maps and sweep plots."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from offboard.analysis.metrics import Trace
from offboard.analysis.report import SETTLE_THRESHOLD_DEG
from offboard.studies.paper.specs import SHAPER_CONFIGS, Sweeps
from offboard.studies.paper.tables import FACTOR_UNITS, settle_or_window
from offboard.studies.runs import swing_series

# =============================================================================================
# Figures
# =============================================================================================

_VEH = ("tab:blue", "tab:orange", "tab:purple", "tab:brown")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def windows_of(record: dict, kind: str, on: bool) -> Optional[tuple[float, float]]:
    items = [x for x in record["derived"].get(kind, []) if x["swing_on"] == on]
    if not items:
        return None
    return items[0]["t_s"] - 1.0, items[-1]["t_s"] + items[-1]["window_s"]


def _xy_panels(axes, trace: Trace, t0: float, t1: float, names, title: str) -> None:
    sel = (trace.t_s >= t0) & (trace.t_s <= t1)
    t = trace.t_s[sel]
    swing, _ = swing_series(trace)
    for k, ax in enumerate(axes[:2]):
        ax.plot(t, trace.load_ref_m[sel, k], "k--", lw=1, label="load desired")
        ax.plot(t, trace.load_m[sel, k], color="tab:red", lw=1.5, label="load")
        for i in range(trace.vehicle_m.shape[0]):
            ax.plot(t, trace.vehicle_m[i, sel, k], color=_VEH[i % 4], lw=1, label=names[i])
        ax.set_ylabel(f"{'xy'[k]} [m]")
        ax.grid(alpha=0.3)
    axes[2].plot(t, swing[sel], color="tab:red", lw=1)
    axes[2].axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
    axes[2].set_ylabel("swing [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)


def figure_free_vs_controlled(path: str, panels: Sequence[tuple[Trace, float, float, str]],
                              names, suptitle: str) -> str:
    """Load and vehicle x, y and the swing over time, one column per (trace, window, title)."""
    plt = _plt()
    fig, axes = plt.subplots(3, len(panels), figsize=(6.5 * len(panels), 8), squeeze=False)
    for j, (trace, t0, t1, title) in enumerate(panels):
        _xy_panels(axes[:, j], trace, t0, t1, names, title)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_circle(path: str, trace: Trace, record: dict, names, suptitle: str) -> str:
    """The circle from above (desired and flown load path, the vehicles) and x, y over time."""
    plt = _plt()
    c = record["derived"]["circles"][0]
    seg = next(s for s in record["segments"] if s["name"] == c["segment"])
    sel = (trace.t_s >= seg["t_start_s"]) & (trace.t_s < seg["t_end_s"])
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(trace.load_ref_m[sel, 0], trace.load_ref_m[sel, 1], "k--", lw=1.2,
            label="load desired")
    ax.plot(trace.load_m[sel, 0], trace.load_m[sel, 1], color="tab:red", lw=1.2,
            label="load flown")
    for i in range(trace.vehicle_m.shape[0]):
        ax.plot(trace.vehicle_m[i, sel, 0], trace.vehicle_m[i, sel, 1], color=_VEH[i % 4],
                lw=0.9, label=names[i])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"from above: RMS error {c['rms_error_m']:.3f} m after the first turn")
    t = trace.t_s[sel]
    for k in range(2):
        a = fig.add_subplot(2, 2, 2 + 2 * k)
        a.plot(t, trace.load_ref_m[sel, k], "k--", lw=1, label="load desired")
        a.plot(t, trace.load_m[sel, k], color="tab:red", lw=1.2, label="load")
        for i in range(trace.vehicle_m.shape[0]):
            a.plot(t, trace.vehicle_m[i, sel, k], color=_VEH[i % 4], lw=0.9, label=names[i])
        a.set_ylabel(f"{'xy'[k]} [m]")
        a.grid(alpha=0.3)
        if k == 1:
            a.set_xlabel("time [s]")
        else:
            a.legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_overlay(path: str, runs: Sequence[tuple[Trace, dict, str, str]], kind: str,
                   suptitle: str) -> str:
    """Swing against time since each poke (kind "pokes") or step ("steps"), free against
    controlled, one line per event."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for trace, record, label, colour in runs:
        swing, _ = swing_series(trace)
        for k, ev in enumerate(record["derived"].get(kind, [])):
            sel = (trace.t_s >= ev["t_s"]) & (trace.t_s <= ev["t_s"] + ev["window_s"])
            ax.plot(trace.t_s[sel] - ev["t_s"], swing[sel], color=colour, lw=1,
                    alpha=0.85, label=label if k == 0 else None)
    ax.axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
    ax.set_xlabel(f"time since the {'poke' if kind == 'pokes' else 'step'} [s]")
    ax.set_ylabel("swing [deg]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_robustness(path: str, rows: Sequence[dict]) -> str:
    """Heat maps: poke settle, step settle, step peak swing over cable x mass, per vehicle count.
    X = the mission failed or was invalid; ">" = did not settle within the window."""
    plt = _plt()
    ns = sorted({r["vehicles"] for r in rows})
    Ls = sorted({r["cable_m"] for r in rows})
    ms = sorted({r["load_kg"] for r in rows})
    metrics = (("poke", "settle_s", "poke: settle [s]"), ("step", "settle_s", "step: settle [s]"),
               ("step", "peak_swing_deg", "step: peak swing [deg]"))
    fig, axes = plt.subplots(len(ns), 3, figsize=(15, 4.6 * len(ns)), squeeze=False)
    for a, n in enumerate(ns):
        for b, (part, key, title) in enumerate(metrics):
            grid = np.full((len(ms), len(Ls)), np.nan)
            marks = {}
            for r in rows:
                if r["vehicles"] != n:
                    continue
                i, j = ms.index(r["load_kg"]), Ls.index(r["cable_m"])
                x = r[part]
                if r["status"] in ("FAILED", "INVALID") or x is None:
                    marks[(i, j)] = "X"
                    if x is not None:
                        grid[i, j] = settle_or_window(x) if key == "settle_s" else x[key]
                    continue
                grid[i, j] = settle_or_window(x) if key == "settle_s" else x[key]
                if key == "settle_s" and x["settle_s"] is None:
                    marks[(i, j)] = ">"
            ax = axes[a, b]
            im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
            fig.colorbar(im, ax=ax)
            for i in range(len(ms)):
                for j in range(len(Ls)):
                    v = grid[i, j]
                    txt = ("" if np.isnan(v) else f"{v:.1f}")
                    if (i, j) in marks:
                        txt = (marks[(i, j)] + txt) if marks[(i, j)] == ">" else "X"
                    ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                            color="red" if (i, j) in marks else "white")
            ax.set_xticks(range(len(Ls)), [f"{x:g}" for x in Ls])
            ax.set_yticks(range(len(ms)), [f"{x:g}" for x in ms])
            ax.set_xlabel("cable length [m]")
            ax.set_ylabel("load mass [kg]")
            ax.set_title(f"{n} vehicle{'s' if n > 1 else ''}, {title}")
    fig.suptitle("Robustness, shipped gains unchanged (X: failed, >: not settled in the window)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


_CFG_COLOURS = {"free": "tab:gray", "zv": "tab:blue", "swing": "tab:red", "zv+swing": "tab:green"}


def figure_shaper(path: str, rows: Sequence[dict], traces: dict) -> str:
    """Step settle, residual swing and poke settle against the cable flown, per config; the swing
    after the step at the nominal and the longest cable."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5))
    cfgs = [c for c, *_ in SHAPER_CONFIGS]
    labels = {c: lab for c, lab, *_ in SHAPER_CONFIGS}
    panels = (("step", "settle_s", "step: settle [s]"),
              ("step", "residual_swing_deg", "step: swing left after 3 s [deg]"),
              ("poke", "settle_s", "poke in the hold: settle [s]"))
    for ax, (part, key, title) in zip(axes[0], panels):
        for c in cfgs:
            rs = sorted((r for r in rows if r["config"] == c), key=lambda r: r["cable_m"])
            xs = [r["cable_m"] for r in rs]
            ys = [(settle_or_window(r[part]) if key == "settle_s" else r[part][key])
                  if r[part] else np.nan for r in rs]
            ax.plot(xs, ys, "o-", color=_CFG_COLOURS[c], label=labels[c])
            for r, x, y in zip(rs, xs, ys):
                if r[part] and key == "settle_s" and r[part]["settle_s"] is None:
                    ax.annotate(">", (x, y), color=_CFG_COLOURS[c], fontsize=11)
        nominal = rows[0]["nominal_cable_m"] if rows else 1.0
        ax.axvline(nominal, color="k", lw=0.6, ls=":")
        ax.set_xlabel("cable flown [m] (shaper and mission tuned to the dotted line)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    shown = sorted(traces)[:3]
    for ax, L in zip(axes[1], shown):
        for c in cfgs:
            item = traces[L].get(c)
            if item is None:
                continue
            trace, rec = item
            st = (rec["derived"].get("steps") or [None])[0]
            if st is None:
                continue
            swing, _ = swing_series(trace)
            sel = (trace.t_s >= st["t_s"] - 0.5) & (trace.t_s <= st["t_s"] + st["window_s"])
            ax.plot(trace.t_s[sel] - st["t_s"], swing[sel], color=_CFG_COLOURS[c], lw=1,
                    label=labels[c])
        ax.axhline(SETTLE_THRESHOLD_DEG, color="k", lw=0.6, ls=":")
        ax.set_title(f"swing after the step, cable flown {L:g} m")
        ax.set_xlabel("time since the step [s]")
        ax.set_ylabel("swing [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[1][len(shown):]:
        ax.axis("off")
    fig.suptitle("ZV input shaper (tuned to the nominal cable) against swing control")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def figure_mocap(path: str, rows: Sequence[dict], sw: Sweeps) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for ax, factor in zip(axes, ("rate_hz", "noise_m", "latency_s")):
        name, unit, k = FACTOR_UNITS[factor]
        fr = sorted((r for r in rows if r["factor"] == factor), key=lambda r: r["value"])
        xs = [r["value"] * k for r in fr]
        for side, colour, label in (("on", "tab:red", "swing control on"),
                                    ("off", "tab:gray", "free swing")):
            ys = [settle_or_window(r.get(side)) if r.get(side) else np.nan for r in fr]
            ax.plot(xs, ys, "o-", color=colour, label=label)
            for r, x, y in zip(fr, xs, ys):
                if r.get(side) and r[side]["settle_s"] is None:
                    ax.annotate(">", (x, y), color=colour, fontsize=11)
        for r, x in zip(fr, xs):
            if not r["helps"]:
                ax.axvspan(x - 1e-9, x + 1e-9, color="k")
                ax.plot([x], [settle_or_window(r.get("on")) or 0], "kx", ms=12, mew=2)
        lo, hi = sw.mocap_range[factor]
        ax.axvspan(lo * k, hi * k, color="tab:green", alpha=0.08, lw=0)
        if factor == "rate_hz":
            ax.set_xscale("log")
            ax.set_xticks(xs, [f"{x:g}" for x in xs])
            ax.minorticks_off()
        ax.set_xlabel(f"{name} [{unit}] (green: the issue's range; x: control stops helping)")
        ax.set_ylabel("settle after a 15 deg poke [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Mocap quality, one vehicle, one factor at a time")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
