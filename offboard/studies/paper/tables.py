"""The report's tables, pure: from the run records to Markdown."""

from __future__ import annotations

import math
from typing import Iterable, Optional, Sequence

from offboard.studies.paper.claims import (
    CLAIMS,
    EQUAL_SHARE_TOLERANCE,
    PAPER_MISSIONS,
    RADIUS_TOLERANCE,
    Claim,
)
from offboard.studies.paper.specs import Sweeps

# =============================================================================================
# Tables (pure: from the run records)
# =============================================================================================


def fmt(value, spec: str, censored: bool = False) -> str:
    """A measured number as report.md prints it ("-" for None; "≥ x" for a lower bound)."""
    if value is None:
        return "-"
    return ("≥ " if censored else "") + format(value, spec)


def fmt_share(share) -> str:
    return "-" if share is None else "/".join(f"{x:.2f}" for x in share)


def _md_table(head: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def claim_row(claim: Claim, record: dict) -> dict:
    """Measured values, ratio and verdict for one claim (plain values, as printed)."""
    s = record.get("derived", {}).get("summary", {}).get(claim.group)
    row = {"figure": claim.figure, "label": claim.label, "paper": claim.text,
           "source": f"runs/{claim.figure}.json#derived.summary.{claim.group}",
           "settle_s": None, "censored": False, "peak_swing_deg": None, "rms_error_m": None,
           "tension_share": None, "ratio": None, "verdict": "no data"}
    if s is None:
        return row
    row["peak_swing_deg"] = s.get("peak_swing_deg")
    row["tension_share"] = s.get("tension_share")
    if claim.kind == "settle":
        v, cens = s["settle_s"], s["censored"]
        row.update(settle_s=v, censored=cens, ratio=v / claim.reference)
        still = " (still swinging at the window's end)" if cens else ""
        if claim.hi is None:
            row["verdict"] = (f"agrees: > {claim.lo:g} s{still}" if v > claim.lo
                              else ("inconclusive: window too short" if cens
                                    else f"dies out faster than the paper's > {claim.lo:g} s"))
        elif v < claim.lo:
            row["verdict"] = "faster than the paper" if not cens else \
                "inconclusive: window too short"
        elif v > claim.hi or (cens and v >= claim.hi):
            row["verdict"] = "slower than the paper" + still
        else:
            row["verdict"] = "in the paper's range" if not cens else \
                "at least the paper's lower end" + still
    elif claim.kind == "circle":
        row["rms_error_m"] = s["rms_error_m"]
        row["ratio"] = s["radius_flown_m"] / claim.reference
        row["verdict"] = (f"radius flown {s['radius_flown_m']:.3f} m: "
                          + ("tracked" if abs(row["ratio"] - 1) <= RADIUS_TOLERANCE
                             else "off the paper's radius"))
    elif claim.kind == "share":
        row["rms_error_m"] = s["rms_error_m"]
        share = s["tension_share"]
        row["ratio"] = share[0] / claim.reference
        eq = max(abs(x - 1.0 / len(share)) for x in share) <= EQUAL_SHARE_TOLERANCE
        row["verdict"] = "equal share" if eq else "unequal share"
    return row


MAIN_HEAD = ("Experiment", "Paper reports (FACTS.md §1)", "Settle [s]", "Peak swing [deg]",
             "RMS circle error [m]", "Tension share", "Ratio measured/paper", "Verdict",
             "Source")


def main_table(records: dict[str, dict]) -> tuple[str, list[dict]]:
    rows, out = [], []
    for c in CLAIMS:
        r = claim_row(c, records.get(c.figure, {}))
        out.append(r)
        ratio_censored = r["censored"] and c.kind == "settle"
        rows.append((f"{c.figure} {c.label}", r["paper"], fmt(r["settle_s"], ".2f", r["censored"]),
                     fmt(r["peak_swing_deg"], ".1f"), fmt(r["rms_error_m"], ".3f"),
                     fmt_share(r["tension_share"]), fmt(r["ratio"], ".2f", ratio_censored),
                     r["verdict"], f"`{r['source']}`"))
    return _md_table(MAIN_HEAD, rows), out


TUNED_PAPER_HEAD = ("Experiment", "Paper reports", "Shipped gains: settle [s]",
                    "Tuned gains: settle [s]", "Tuned / shipped", "Peak swing shipped / tuned "
                    "[deg]", "Tuned run")


def tuned_paper_table(records: dict[str, dict], tuned: dict[str, dict], label: str = "Tuned",
                      suffix: str = "tuned") -> tuple[str, list]:
    """The paper's settle claims flown with the shipped gains and with the tuned ones of
    `missions/tuned/<figNN>.yaml` (`tuned`: figure -> that run's record); rows only for the
    figures that have tuned gains. label/suffix: the other gains' name in the head and the
    run id suffix (`Designed`, `designed` for `gains: auto`)."""
    rows, out = [], []
    for c in CLAIMS:
        if c.kind != "settle" or c.figure not in tuned:
            continue
        a, b = claim_row(c, records.get(c.figure, {})), claim_row(c, tuned[c.figure])
        ratio = None if a["settle_s"] in (None, 0) or b["settle_s"] is None \
            else b["settle_s"] / a["settle_s"]
        out.append({"claim": f"{c.figure} {c.label}", "shipped": a, "tuned": b, "ratio": ratio})
        rows.append((f"{c.figure} {c.label}", c.facts_value,
                     fmt(a["settle_s"], ".2f", a["censored"]),
                     fmt(b["settle_s"], ".2f", b["censored"]),
                     fmt(ratio, ".2f", a["censored"] or b["censored"]),
                     f"{fmt(a['peak_swing_deg'], '.1f')} / {fmt(b['peak_swing_deg'], '.1f')}",
                     f"`{c.figure}-{suffix}`"))
    head = tuple(h.replace("Tuned", label).replace("tuned", label.lower())
                 for h in TUNED_PAPER_HEAD)
    return _md_table(head, rows), out


def circle_table(records: dict[str, dict]) -> str:
    rows = []
    for name in PAPER_MISSIONS:
        for c in records.get(name, {}).get("derived", {}).get("circles", []):
            rows.append((name, f"{c['radius_m']:g} m, {c['omega_rad_s']:g} rad/s",
                         fmt(c["radius_flown_m"], ".3f"), fmt(c["rms_error_m"], ".3f"),
                         fmt(c["max_error_m"], ".3f"),
                         " / ".join(f"{fmt(a, '.2f')} ({fmt(b, '.2f')})" for a, b in
                                    zip(c["vehicle_orbit_m"], c["vehicle_orbit_expected_m"])),
                         " / ".join(f"{fmt(a, '.1f')} ({fmt(b, '.1f')})" for a, b in
                                    zip(c["cable_angle_deg"], c["cable_angle_expected_deg"])),
                         fmt_share(c["tension_share"])))
    return _md_table(("Run", "Circle", "Radius flown [m]", "RMS error [m]", "Max error [m]",
                      "Vehicle orbit [m] (steady theory)", "Cable angle [deg] (theory)",
                      "Tension share"), rows)


def _status(rec: dict, *items) -> str:
    if rec.get("invalid"):
        return "INVALID"
    if not rec.get("ok", True):
        return "FAILED"
    if any(x is None or x.get("settle_s") is None for x in items):
        return "no settle"
    return "ok"


def _robust_parts(rec: dict) -> tuple:
    d = rec.get("derived", {})
    poke = (d.get("pokes") or [None])[0]
    step = (d.get("steps") or [None])[0]
    return poke, step, _status(rec, poke, step)


def _point(r: dict) -> tuple:
    lab = r["spec"]["labels"]
    return lab["vehicles"], lab["cable_m"], lab["load_kg"]


def robust_rows(records: Sequence[dict], tuned: Sequence[dict] = (),
                designed: Sequence[dict] = ()) -> list[dict]:
    """One row per grid point; `tuned`: the same points flown with the gains `offboard tune`
    found for them, `designed`: with `gains: auto` (matched by vehicles, cable and load)."""
    by_point = {_point(r): r for r in tuned}
    by_design = {_point(r): r for r in designed}
    rows = []
    for rec in records:
        lab = rec["spec"]["labels"]
        poke, step, status = _robust_parts(rec)
        row = {"run": rec["spec"]["run"], "vehicles": lab["vehicles"],
               "cable_m": lab["cable_m"], "load_kg": lab["load_kg"], "poke": poke,
               "step": step, "status": status, "failures": rec.get("failures", []),
               "tuned": None, "designed": None}
        d = by_design.get(_point(rec))
        if d is not None:
            dp, ds, dst = _robust_parts(d)
            row["designed"] = {"run": d["spec"]["run"], "poke": dp, "step": ds, "status": dst,
                               "failures": d.get("failures", [])}
        t = by_point.get((lab["vehicles"], lab["cable_m"], lab["load_kg"]))
        if t is not None:
            tp, ts, tst = _robust_parts(t)
            row["tuned"] = {"run": t["spec"]["run"], "poke": tp, "step": ts, "status": tst,
                            "failures": t.get("failures", []),
                            "gains_file": t["spec"]["labels"].get("gains_file")}
        rows.append(row)
    return rows


ROBUST_HEAD = ("Vehicles", "Cable [m]", "Load [kg]", "Poke settle [s]", "Poke peak [deg]",
               "Step settle [s]", "Step peak [deg]", "Status", "Run", "Tuned: poke settle [s]",
               "Tuned: step settle [s]", "Tuned: status", "Tuned run")


def robust_table(rows: Sequence[dict]) -> str:
    """Shipped gains and, where `offboard tune` tuned the grid point, its gains side by side."""
    def g(x, key, spec):
        if x is None:
            return "-"
        return fmt(x["window_s"] if key == "settle_s" and x["settle_s"] is None else x[key],
                   spec, key == "settle_s" and x["settle_s"] is None)

    def tuned(r):
        t = r.get("tuned")
        if t is None:
            return ("-", "-", "-", "-")
        return (g(t["poke"], "settle_s", ".2f"), g(t["step"], "settle_s", ".2f"), t["status"],
                f"`{t['run']}`")

    return _md_table(ROBUST_HEAD, [
        (r["vehicles"], f"{r['cable_m']:g}", f"{r['load_kg']:g}", g(r["poke"], "settle_s", ".2f"),
         g(r["poke"], "peak_swing_deg", ".1f"), g(r["step"], "settle_s", ".2f"),
         g(r["step"], "peak_swing_deg", ".1f"), r["status"], f"`{r['run']}`") + tuned(r)
        for r in rows])


DESIGNED_HEAD = ("Vehicles", "Cable [m]", "Load [kg]", "Shipped: poke / step [s]",
                 "Designed: poke / step [s]", "Designed: status", "Tuned: poke / step [s]",
                 "Designed run")


def designed_table(rows: Sequence[dict]) -> str:
    """Shipped, designed (`gains: auto`) and tuned gains on each grid point: settle times."""
    def pair(x):
        if x is None:
            return "-"
        return " / ".join(fmt(settle_or_window(x[k]), ".2f", x[k] is None or
                              x[k]["settle_s"] is None) for k in ("poke", "step"))

    return _md_table(DESIGNED_HEAD, [
        (r["vehicles"], f"{r['cable_m']:g}", f"{r['load_kg']:g}", pair(r),
         pair(r.get("designed")), (r.get("designed") or {}).get("status", "-"),
         pair(r.get("tuned")), f"`{r['designed']['run']}`" if r.get("designed") else "-")
        for r in rows if r.get("designed")])


def settle_or_window(x) -> Optional[float]:
    if x is None:
        return None
    return x["window_s"] if x["settle_s"] is None else x["settle_s"]


def shaper_rows(records: Sequence[dict]) -> list[dict]:
    rows = []
    for rec in records:
        lab = rec["spec"]["labels"]
        d = rec.get("derived", {})
        rows.append({"run": rec["spec"]["run"], "cable_m": lab["cable_m"],
                     "nominal_cable_m": lab["nominal_cable_m"], "config": lab["config"],
                     "label": lab["config_label"], "step": (d.get("steps") or [None])[0],
                     "poke": (d.get("pokes") or [None])[0], "ok": rec.get("ok", False),
                     "failures": rec.get("failures", [])})
    return rows


SHAPER_HEAD = ("Cable flown [m]", "Config", "Step settle [s]", "Step peak [deg]",
               "Residual after 3 s [deg]", "Load at goal [s]", "Poke settle [s]",
               "Poke peak [deg]", "Status", "Run")


def shaper_table(rows: Sequence[dict]) -> str:
    def g(x, key, spec):
        if x is None:
            return "-"
        if key in ("settle_s", "arrive_s") and x[key] is None:
            return fmt(x["window_s"], spec, True)
        return fmt(x[key], spec)

    return _md_table(SHAPER_HEAD, [
        (f"{r['cable_m']:g}", r["label"], g(r["step"], "settle_s", ".2f"),
         g(r["step"], "peak_swing_deg", ".1f"), g(r["step"], "residual_swing_deg", ".2f"),
         g(r["step"], "arrive_s", ".2f"), g(r["poke"], "settle_s", ".2f"),
         g(r["poke"], "peak_swing_deg", ".1f"), "ok" if r["ok"] else "FAILED",
         f"`{r['run']}`") for r in rows])


def _metric(x, key):
    if x is None:
        return math.inf
    if key in ("settle_s", "arrive_s"):
        v = settle_or_window(x) if key == "settle_s" else \
            (x["window_s"] if x["arrive_s"] is None else x["arrive_s"])
        return v + (1e-6 if x[key] is None else 0.0)
    return x[key]


def shaper_winners(rows: Sequence[dict]) -> list[dict]:
    """Per cable length: which of ZV shaper and swing control wins each metric (lower wins)."""
    out = []
    for L in sorted({r["cable_m"] for r in rows}):
        by = {r["config"]: r for r in rows if r["cable_m"] == L}
        if "zv" not in by or "swing" not in by:
            continue
        w = {"cable_m": L}
        for name, part, key in (("step_settle", "step", "settle_s"),
                                ("step_peak", "step", "peak_swing_deg"),
                                ("residual", "step", "residual_swing_deg"),
                                ("arrive", "step", "arrive_s"),
                                ("poke_settle", "poke", "settle_s")):
            a, b = _metric(by["zv"][part], key), _metric(by["swing"][part], key)
            if not by["zv"]["ok"]:
                a = math.inf
            if not by["swing"]["ok"]:
                b = math.inf
            w[name] = "tie" if abs(a - b) < 1e-9 else ("ZV shaper" if a < b else "swing control")
            w[name + "_values"] = (None if math.isinf(a) else a, None if math.isinf(b) else b)
        out.append(w)
    return out


def shaper_winner_table(winners: Sequence[dict]) -> str:
    def cell(w, key, spec):
        a, b = w[key + "_values"]
        return f"{w[key]} ({fmt(a, spec)} vs {fmt(b, spec)})"

    return _md_table(("Cable flown [m]", "Step settle", "Step peak swing", "Residual after 3 s",
                      "Load at goal", "Poke settle"), [
        (f"{w['cable_m']:g}", cell(w, "step_settle", ".2f"), cell(w, "step_peak", ".1f"),
         cell(w, "residual", ".2f"), cell(w, "arrive", ".2f"), cell(w, "poke_settle", ".2f"))
        for w in winners])


def mocap_rows(records: Sequence[dict]) -> list[dict]:
    """One row per (factor, value): swing control on and off side by side."""
    pairs: dict[tuple, dict] = {}
    for rec in records:
        lab = rec["spec"]["labels"]
        key = (lab["factor"], lab["value"])
        row = pairs.setdefault(key, {"factor": lab["factor"], "value": lab["value"],
                                     "nominal": lab["nominal"]})
        side = "on" if lab["swing_control"] else "off"
        row[side] = (rec.get("derived", {}).get("pokes") or [None])[0]
        row[side + "_run"] = rec["spec"]["run"]
        row[side + "_ok"] = rec.get("ok", False)
    rows = []
    for key in sorted(pairs, key=lambda k: (("rate_hz", "noise_m", "latency_s").index(k[0]),
                                            k[1])):
        r = pairs[key]
        on, off = _metric(r.get("on"), "settle_s"), _metric(r.get("off"), "settle_s")
        if not r.get("on_ok", False):
            on = math.inf
        r["helps"] = on < off
        r["gain"] = (None if math.isinf(on) or math.isinf(off) or on <= 0 else off / on)
        rows.append(r)
    return rows


FACTOR_UNITS = {"rate_hz": ("mocap rate", "Hz", 1.0), "noise_m": ("noise", "mm", 1000.0),
                 "latency_s": ("latency", "ms", 1000.0)}


def factor_value(factor: str, value: float) -> str:
    _, unit, k = FACTOR_UNITS[factor]
    return f"{value * k:g} {unit}"


MOCAP_HEAD = ("Factor", "Value", "In the issue's range", "Settle on [s]", "Settle off [s]",
              "Peak on [deg]", "Peak off [deg]", "Off/on", "Swing control helps", "Runs")


def mocap_table(rows: Sequence[dict], sw: Sweeps) -> str:
    def g(x, key, spec):
        if x is None:
            return "-"
        if key == "settle_s" and x[key] is None:
            return fmt(x["window_s"], spec, True)
        return fmt(x[key], spec)

    out = []
    for r in rows:
        lo, hi = sw.mocap_range[r["factor"]]
        out.append((FACTOR_UNITS[r["factor"]][0], factor_value(r["factor"], r["value"]),
                    "yes" if lo - 1e-12 <= r["value"] <= hi + 1e-12 else "extension",
                    g(r.get("on"), "settle_s", ".2f") + ("" if r.get("on_ok") else " FAILED"),
                    g(r.get("off"), "settle_s", ".2f"), g(r.get("on"), "peak_swing_deg", ".1f"),
                    g(r.get("off"), "peak_swing_deg", ".1f"), fmt(r["gain"], ".2f"),
                    "yes" if r["helps"] else "**no**",
                    f"`{r.get('on_run')}` `{r.get('off_run')}`"))
    return _md_table(MOCAP_HEAD, out)


def mocap_breakpoints(rows: Sequence[dict]) -> dict[str, dict]:
    """Per factor, walking from the best setting towards the worst: the first setting where
    swing control no longer settles faster than the free swing (None if it always helps)."""
    out = {}
    for factor in ("rate_hz", "noise_m", "latency_s"):
        fr = [r for r in rows if r["factor"] == factor]
        fr.sort(key=lambda r: -r["value"] if factor == "rate_hz" else r["value"])
        first = next((r for r in fr if not r["helps"]), None)
        last_help = None
        for r in fr:
            if not r["helps"]:
                break
            last_help = r
        out[factor] = {"stops_at": None if first is None else first["value"],
                       "last_helping": None if last_help is None else last_help["value"],
                       "worst_tested": fr[-1]["value"] if fr else None}
    return out
