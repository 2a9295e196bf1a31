"""DIR/report.md and its figures for `offboard tune` (tables pure, figures through matplotlib).

Every number printed comes from the flights of this invocation (`results.json` holds them);
the headline is the held-out check: the mission's gains and the tuned ones flown on draws the
search never saw.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from offboard.studies.tune import space
from offboard.studies.tune.evaluate import (CIRCLE_TARGET, DRAW_TARGET_FACTOR,
                                            HEIGHT_TARGET_M, POKE_TARGET_T, SETTLE_MARGIN,
                                            STEP_TARGET_T, Flight, aggregate)

DEFAULT_COLOUR, TUNED_COLOUR = "tab:gray", "tab:red"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _md_table(head: Sequence[str], rows) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def item_unit(key: str) -> str:
    kind = key.split("/")[-1].rstrip("0123456789")
    if kind.endswith("_arrive"):
        return "arrival penalty"
    return {"poke": "settle [T_pend]", "step": "settle [T_pend]",
            "circle": "RMS / radius", "height": "height error [m]"}.get(kind, "")


def item_target(key: str) -> Optional[float]:
    kind = key.split("/")[-1].rstrip("0123456789")
    return {"poke": POKE_TARGET_T, "step": STEP_TARGET_T, "circle": CIRCLE_TARGET,
            "height": HEIGHT_TARGET_M}.get(kind)


def measured(flights: Sequence[Flight], scenario_names: Sequence[str]) -> dict[str, list]:
    """item key -> per-draw measured value in its unit (settle in T_pend, RMS over radius;
    None where that draw failed)."""
    out: dict[str, list] = {}
    for f in flights:
        for key, raw in f.raw.items():
            k = f"{scenario_names[f.tag[1]]}/{key}"
            v = raw.get("settle_T", raw.get("rms_over_radius", raw.get("height_error_m")))
            out.setdefault(k, []).append(v if f.ok else None)
    return out


def arrivals(flights: Sequence[Flight], scenario_names: Sequence[str]) -> dict[str, list]:
    """"scenario/stepN_arrive" -> per-draw arrival time s (inf: not in the window; None where
    that draw failed): scored beside the settles, so the held-out table shows it too."""
    out: dict[str, list] = {}
    for f in flights:
        for key, raw in f.raw.items():
            if "arrive_s" in raw:
                a = raw["arrive_s"]
                out.setdefault(f"{scenario_names[f.tag[1]]}/{key}_arrive", []).append(
                    None if not f.ok else (math.inf if a is None else float(a)))
    return out


def settle_seconds(flights: Sequence[Flight], scenario_names: Sequence[str]) -> dict[str, list]:
    out: dict[str, list] = {}
    for f in flights:
        for key, raw in f.raw.items():
            if "settle_s" in raw:
                out.setdefault(f"{scenario_names[f.tag[1]]}/{key}", []).append(
                    None if raw["censored"] else raw["settle_s"])
    return out


def per_draw_rows(default: Sequence[Flight], tuned: Sequence[Flight],
                  scenario_names: Sequence[str], draw_names: Sequence[str],
                  declared_index: Optional[int] = 0,
                  draw_factor: float = DRAW_TARGET_FACTOR) -> list[dict]:
    """Per search draw and scored item: the mission's gains and the tuned ones, measured (in
    the item's unit) and as the objective counts it (over the target; a draw other than the
    declared rig against `draw_factor` times it), and which (draw, item) binds the tuned
    gains (the largest count: what the search could not push further)."""
    rows = []
    for f_set, who in ((default, "default"), (tuned, "tuned")):
        for f in f_set:
            for key in sorted(f.raw.keys() | f.items.keys()):
                if key.endswith("_arrive"):  # shown as the arrival time, in s
                    raw = f.raw.get(key[:-len("_arrive")], {})
                    v, cens = raw.get("arrive_s"), raw.get("arrive_s") is None
                else:
                    raw = f.raw.get(key, {})
                    v = raw.get("settle_T", raw.get("rms_over_radius", raw.get("height_error_m")))
                    cens = bool(raw.get("censored"))
                count = f.items.get(key)
                if count is not None and f.tag[2] != declared_index:
                    count /= draw_factor
                rows.append({"draw": draw_names[f.tag[2]], "draw_index": f.tag[2],
                             "item": f"{scenario_names[f.tag[1]]}/{key}", "who": who,
                             "value": v if f.ok else None, "censored": cens,
                             "count": count if f.ok else None, "ok": f.ok})
    counted = [r for r in rows if r["who"] == "tuned" and r["count"] is not None]
    if counted:
        worst = max(counted, key=lambda r: r["count"])
        worst["binds"] = True
    return rows


def per_draw_table(rows: Sequence[dict]) -> str:
    """Draw x item: "mission / tuned" measured, the binding one in bold."""
    items = sorted({r["item"] for r in rows})
    draws = sorted({(r["draw_index"], r["draw"]) for r in rows})
    cell = {(r["draw_index"], r["item"], r["who"]): r for r in rows}

    def one(r):
        if r is None:
            return "-"
        if not r["ok"]:
            return "failed"
        if r["item"].endswith("_arrive"):
            text = "never" if r["value"] is None else _fmt(r["value"], ".2f")
        else:
            text = _fmt(r["value"], ".2f", r["censored"])
        return f"**{text}**" if r.get("binds") else text

    def unit(it):
        return "arrival [s]" if it.endswith("_arrive") else item_unit(it)

    body = [(name, *(f"{one(cell.get((i, it, 'default')))} / {one(cell.get((i, it, 'tuned')))}"
                     for it in items)) for i, name in draws]
    return _md_table(("Draw", *(f"{it} [{unit(it)}] mission / tuned" for it in items)), body)


def _fmt(x, spec=".2f", censored=False) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return ("≥ " if censored else "") + format(x, spec)


def comparison_rows(default: Sequence[Flight], tuned: Sequence[Flight],
                    scenario_names: Sequence[str], quantile: float) -> list[dict]:
    """Per scored item: default and tuned, worst (or the quantile) and median over draws."""
    md = {**measured(default, scenario_names), **arrivals(default, scenario_names)}
    mt = {**measured(tuned, scenario_names), **arrivals(tuned, scenario_names)}
    cens_d = {k: any(v is None for v in vs) for k, vs in settle_seconds(default,
                                                                       scenario_names).items()}
    cens_t = {k: any(v is None for v in vs) for k, vs in settle_seconds(tuned,
                                                                       scenario_names).items()}
    rows = []
    for key in md.keys() | mt.keys():
        dv = [x for x in md.get(key, []) if x is not None]
        tv = [x for x in mt.get(key, []) if x is not None]
        rows.append({"item": key, "unit": "arrival [s]" if key.endswith("_arrive")
                     else item_unit(key), "target": item_target(key),
                     "default_worst": aggregate(dv, quantile) if dv else None,
                     "default_median": float(np.median(dv)) if dv else None,
                     "tuned_worst": aggregate(tv, quantile) if tv else None,
                     "tuned_median": float(np.median(tv)) if tv else None,
                     "default_censored": cens_d.get(key, False),
                     "tuned_censored": cens_t.get(key, False)})
    for r in rows:   # an arrival not in the window: "never" (JSON has no inf)
        for k, flag in _NEVER.items():
            if r[k] == math.inf:
                r[k], r[flag] = None, True
    return sorted(rows, key=lambda r: r["item"])


# comparison_rows' figure -> the flag it sets where that figure is "never"
_NEVER = {"default_worst": "default_never", "default_median": "default_median_never",
          "tuned_worst": "tuned_never", "tuned_median": "tuned_median_never"}


def comparison_table(rows: Sequence[dict], what: str) -> str:
    def cell(r, who, k):
        if r.get(_NEVER[f"{who}_{k}"]):
            return "never"
        v = r[f"{who}_{k}"]
        return _fmt(v, ".2f", r[f"{who}_censored"]) if k == "worst" else _fmt(v)

    return _md_table(
        ("Item", "Unit", "Target", f"Mission gains: {what}", "median", f"Tuned: {what}",
         "median"),
        [(r["item"], r["unit"], _fmt(r["target"], "g"), cell(r, "default", "worst"),
          cell(r, "default", "median"), cell(r, "tuned", "worst"), cell(r, "tuned", "median"))
         for r in rows])


def failures_line(flights: Sequence[Flight]) -> str:
    bad = [f for f in flights if not f.ok]
    if not bad:
        return f"0 of {len(flights)} flights failed"
    reasons = sorted({r.split(": ", 1)[-1] for f in bad for r in f.failures})
    return f"{len(bad)} of {len(flights)} flights failed ({'; '.join(reasons[:4])})"


def gains_table(default: dict, tuned: dict, ranges: dict) -> str:
    rows = []
    for p in space.PARAMS:
        lo, hi = ranges[p.name]
        rows.append((f"`{p.name}`", f"{p.section}.{p.field}" + (f" [{p.axes}]" if p.axes else ""),
                     p.unit, f"{default[p.name]:.4g}", f"{tuned[p.name]:.4g}",
                     f"{lo:g}..{hi:g}{' (log)' if p.log else ''}"))
    return _md_table(("Parameter", "Mission field", "Unit", "Mission", "Tuned", "Searched"),
                     rows)


# ------------------------------------------------------------------------------ figures


def figure_scenario(path: str, title: str, default: Flight, tuned: Flight) -> str:
    """Swing angle and the load's x, y over time, mission gains against tuned (declared rig)."""
    from offboard.analysis.metrics import swing_angle_deg

    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for f, colour, label in ((default, DEFAULT_COLOUR, "mission gains"),
                             (tuned, TUNED_COLOUR, "tuned")):
        tr = f.trace
        if tr is None or not len(tr.t_s):
            continue
        sw = swing_angle_deg(tr.rho_m, tr.rho_ref_m)
        if tr.load_on_floor is not None:
            sw = np.where(tr.load_on_floor, np.nan, sw)
        for k, ax in enumerate(axes[:2]):
            if f is default:
                ax.plot(tr.t_s, tr.load_ref_m[:, k], "k--", lw=0.8, label="load reference")
            ax.plot(tr.t_s, tr.load_m[:, k], color=colour, lw=1.3, label=f"load, {label}")
            ax.set_ylabel(f"load {'xy'[k]} [m]")
        axes[2].plot(tr.t_s, sw, color=colour, lw=1.2,
                     label=label + ("" if f.ok else " (FAILED)"))
    axes[2].axhline(1.0, color="k", lw=0.6, ls=":")
    axes[2].set_ylabel("swing [deg]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_history(path: str, history: Sequence[dict], failed_score: float) -> str:
    """Each trial's score (ruled-out ones on the top edge) and the best so far."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ok = [(h["number"], h["value"]) for h in history if h["ok"]]
    bad = [h["number"] for h in history if not h["ok"]]
    if ok:
        ax.plot(*zip(*ok), "o", ms=3, color="tab:blue", alpha=0.6, label="trial")
        best, xs, ys = math.inf, [], []
        for n, v in sorted(ok):
            best = min(best, v)
            xs.append(n)
            ys.append(best)
        ax.step(xs, ys, where="post", color="tab:red", lw=1.5, label="best so far")
        top = max(v for _, v in ok)
        low = min(v for _, v in ok)
        if low > 0 and top / low > 8:  # a few wild candidates would flatten the rest
            ax.set_yscale("log")
            ax.set_ylim(low / 1.5, top * 1.5)
        else:
            ax.set_ylim(0, top * 1.1 if top > 0 else 1)
        ax.plot(bad, [top * 1.05] * len(bad), "x", color="k", ms=4,
                label=f"ruled out ({len(bad)})")
    elif bad:
        ax.plot(bad, [1.0] * len(bad), "x", color="k", label=f"ruled out ({len(bad)})")
    if history and history[0]["ok"]:
        ax.axhline(history[0]["value"], color=DEFAULT_COLOUR, ls="--", lw=1,
                   label="mission gains (trial 0)")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (1 = on target)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Optimisation history")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_held_out(path: str, default: Sequence[Flight], tuned: Sequence[Flight],
                    scenario_names: Sequence[str]) -> str:
    """Per scored item, every held-out draw's value with the mission gains and tuned, against
    the item's target."""
    plt = _plt()
    md, mt = measured(default, scenario_names), measured(tuned, scenario_names)
    keys = sorted(k for k in md.keys() | mt.keys() if not k.endswith("_arrive"))
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(keys) + 2), 4.8))
    for j, key in enumerate(keys):
        for off, vals, colour in ((-0.15, md.get(key, []), DEFAULT_COLOUR),
                                  (0.15, mt.get(key, []), TUNED_COLOUR)):
            v = [x for x in vals if x is not None]
            ax.plot([j + off] * len(v), v, "o", color=colour, ms=4, alpha=0.7)
            nf = sum(x is None for x in vals)
            if nf:
                ax.annotate(f"{nf} failed", (j + off, 0), fontsize=7, ha="center")
        t = item_target(key)
        if t is not None:
            ax.plot([j - 0.35, j + 0.35], [t, t], "k:", lw=1)
    ax.plot([], [], "o", color=DEFAULT_COLOUR, label="mission gains")
    ax.plot([], [], "o", color=TUNED_COLOUR, label="tuned")
    ax.plot([], [], "k:", label="target")
    ax.set_xticks(range(len(keys)))
    ax.set_xticklabels([f"{k}\n{item_unit(k)}" for k in keys], fontsize=8)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title(f"Held-out check: {len(default) // max(1, len(scenario_names))} draws per "
                 f"scenario, never seen by the search")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ report.md


def validation_section(val: dict, agg_name: str) -> list[str]:
    """The validation step's lines: which of the search's best was handed on, and why."""
    rows = []
    for r in val["rows"]:
        name = "mission gains" if r["trial"] == 0 else f"trial {r['trial']}"
        if r["trial"] == val["search_best"]:
            name += " (the search's best)"
        rows.append((f"**{name}**" if r.get("chosen") else name, _fmt(r["search"], ".3f"),
                     _fmt(r["validation"], ".3f") if r["ok"]
                     else "ruled out: " + "; ".join(r["failures"])))
    n = len(val["draws"])
    return ["## Validation: the choice among the search's best", "",
            f"The search's best candidates that beat the mission's gains on the search draws, "
            f"and the mission's gains, flown on {n} more draws per scenario (Latin hypercube "
            f"over the unknowns, a third seed stream: neither the search's nor the held-out). "
            f"The one handed on (in bold) scores best there ({agg_name} over those draws; the "
            f"mission's gains win a tie): a search score is flattered by having been chosen on "
            f"the search draws, the validation draws are new to every candidate.", "",
            _md_table(("Candidate", "Search score", "Validation score"), rows), ""]


def render(ctx: dict) -> str:
    """report.md from the collected results (see run.py for the keys)."""
    L = [f"# offboard tune: {ctx['mission']}", ""]
    q = ctx["quantile"]
    agg = "worst" if q >= 1 else f"{100 * q:.0f}th percentile"
    L.append(f"Mission `{ctx['mission_file']}`; {ctx['trials']} trials in the study "
             f"({ctx['trials_here']} here, {ctx['ruled_out']} ruled out), search "
             f"{ctx['search_s']:.0f} s at {ctx['rate']:.1f} trials/min on {ctx['executor']}; seed {ctx['seed']}; "
             f"objective: the {agg} over {ctx['n_search_draws']} search draws.")
    if ctx.get("starts"):
        L.append(f"Started from the mission's gains and {', '.join(f'`{p}`' for p in ctx['starts'])} "
                 f"(flown first).")
    L.append("")
    if ctx.get("interrupted"):
        L += ["**Stopped before the budget** (Ctrl-C): gains.yaml holds the best trial so far; "
              "the held-out check was not flown. Run again with `--study "
              f"{ctx['storage']}` to continue.", ""]
    if ctx.get("best") is None:
        L += ["**No candidate flew every draw without failure**: gains.yaml holds the mission's "
              "own gains.", ""]
    L.append("## Headline: held-out draws")
    L.append("")
    if ctx.get("held_rows"):
        L.append(f"{ctx['n_held_out']} draws per scenario that the search never saw "
                 f"({ctx['held_what']}); settle in pendulum periods T_pend = 2 pi sqrt(L/g) = "
                 f"{ctx['t_pend']:.2f} s, circles as RMS error over the radius. "
                 f"Mission gains: {ctx['held_fail_default']}; tuned: {ctx['held_fail_tuned']}."
                 + (f" {ctx['values_note']}." if ctx.get("values_note") else ""))
        L.append("")
        L.append(comparison_table(ctx["held_rows"], ctx["agg_name"]))
        L.append("")
        L.append(ctx["verdict"])
        L.append("")
        L.append(f"![held-out check]({ctx['fig_held_out']})")
    else:
        L.append("Not flown.")
    L.append("")
    if ctx.get("validation"):
        L += validation_section(ctx["validation"], ctx.get("agg_name", "worst"))
    L.append("## The gains")
    L.append("")
    L.append(ctx["gains_table"])
    L.append("")
    L.append("`gains.yaml` pastes into the mission or loads with `offboard sim|fly MISSION "
             "--gains gains.yaml`.")
    L.append("")
    L.append("## Search draws (the declared rig, a Latin hypercube)")
    L.append("")
    L.append(_md_table(("Draw", "What the simulator flies"),
                       [(d.name, d.describe()) for d in ctx["search_draws"]]))
    L.append("")
    if ctx.get("per_draw_rows"):
        binds = next((r for r in ctx["per_draw_rows"] if r.get("binds")), None)
        L.append(f"On these draws (the objective's own view): score mission gains "
                 f"{_fmt(ctx['default_score'], '.3f')}, tuned {_fmt(ctx['best_score'], '.3f')}. "
                 f"Per draw, measured (the declared rig against the targets, the others "
                 f"against {ctx.get('draw_factor', DRAW_TARGET_FACTOR):g} times them)"
                 + (f"; in bold what binds the tuned gains: {binds['item']} on "
                    f"{binds['draw']}, {binds['count']:.2f} of its target (the largest item: "
                    f"the score is it plus a fifth of the mean). An arrival counts nothing "
                    f"while at most 10 % slower than the mission's gains on the declared rig, "
                    f"then 1 per 10 % more." if binds else "."))
        L.append("")
        L.append(per_draw_table(ctx["per_draw_rows"]))
        L.append("")
    L.append("## Scenarios, declared rig")
    L.append("")
    for s, fig in zip(ctx["scenarios"], ctx["fig_scenarios"]):
        L.append(f"- **{s.name}**: {s.description}.")
    L.append("")
    for fig in ctx["fig_scenarios"]:
        L.append(f"![scenario]({fig})")
        L.append("")
    L.append("## Optimisation history")
    L.append("")
    L.append(f"![history]({ctx['fig_history']})")
    L.append("")
    if ctx.get("verify_text"):
        L.append("## Verified in real time (`offboard fly --sitl`)")
        L.append("")
        L.append(ctx["verify_text"])
        L.append("")
    L.append("Score: per scored item its value over its target (poke settle 1 T_pend, step "
             "settle 1.5 T_pend, circle RMS 5 % of the radius, height error "
             f"{HEIGHT_TARGET_M:g} m; a step's arrival penalised past "
             "10 % slower than the mission's gains), the worst over the draws, the declared rig "
             "against the targets and the other draws against "
             f"{ctx.get('draw_factor', DRAW_TARGET_FACTOR):g} times "
             "them (a settle "
             f"threshold of {SETTLE_MARGIN:g} times 1 deg plus what a draw's gusts hold the "
             "load off by: a margin under the targets' 1 deg); the largest "
             "item plus a fifth of their mean. A failure on any draw rules a candidate out.")
    return "\n".join(L) + "\n"
