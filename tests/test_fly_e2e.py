"""`offboard fly` end to end, in real time: the app (a child process, `python -m offboard.cli
fly`), MAVSDK, and `sitl-plant` (another child process) over loopback.

Each test writes a short mission into tmp_path with free loopback ports, starts the plant with
it (true-state log beside it), flies it with `offboard fly --plain`, acts on the flight through
the app's control endpoint (`offboard ctl`), the plant's control port (pokes, occlusions, mode
changes, blows) or signals, and judges the flight from the plant's true state, the app's
flight log and report, and the exit code. Times of the two children and of the test are put on
one line through CLOCK_MONOTONIC (FlyRig.sync_clocks).

What is proved, one test each (each prints its measured figures; `pytest -s` shows them):
- one vehicle: take-off with the load, a poke with swing control off, `offboard ctl swing on`
  while it swings, the swing settles within 2.5 s (true state), waypoint, circle, land,
  disarmed;
- two vehicles: the same, tension shares within 10 %, the app's report (its own mocap
  estimate) agrees with the plant's truth log within 0.5 deg on the peak swing;
- each failsafe fires, and the flight ends with every vehicle landed and disarmed and a closed,
  readable log naming it: watchdog, load lost by mocap, a vehicle lost by mocap, geofence,
  tilt, a vehicle leaving OFFBOARD by itself, SIGINT / SIGTERM, a second Ctrl-C, a bad mission
  file (exit 2, nothing armed).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fly_helpers import (REPO, FlyRig, events, fmt, read_topics, settle_after, truth_series,
                         wait_until)
from suite_deps import need_module

need_module("mavsdk")  # the app's link to the vehicles

pytestmark = pytest.mark.e2e

MCAP_MAGIC = b"\x89MCAP0\r\n"
SETTLE_LIMIT_S = 2.5          # the issue: the swing settles within 2.5 s once switched on
SETTLE_THRESHOLD_DEG = 1.0    # settled: under 1 deg for the rest of the hold (offboard.analysis.report)
SHARE_TOLERANCE = 0.10        # tension shares within 10 % of the equal share
REPORT_VS_TRUTH_DEG = 0.5     # the app's report against the plant's truth, peak swing


def figure(text: str) -> None:
    """A measured figure for the record (shown by `pytest -s`)."""
    print(f"FIGURE {text}")


# ------------------------------------------------------------------------------ missions
def full_tasks(n: int) -> str:
    """Take-off, a hold for the poke and the switch, a waypoint to the circle's start, a circle,
    land. One vehicle: a 0.5 m circle at 1 rad/s; two: the paper's 1 m circle at 0.75 rad/s
    (the inner vehicle's orbit needs r > L sin(alpha + beta))."""
    r, omega, move_s = (0.5, 1.0, 3) if n == 1 else (1.0, 0.75, 4)
    return f"""  - kind: takeoff
    height_m: 1.0
    duration_s: 5
  - kind: hold
    name: poke
    duration_s: 14
    swing_control: off
  - kind: waypoint
    name: to-circle
    to_m: [{r}, 0, 1.0]
    duration_s: {move_s}
    hold_s: 1
    swing_control: on
  - kind: circle
    name: circle
    centre_m: [0, 0]
    height_m: 1.0
    radius_m: {r}
    omega_rad_s: {omega}
    revolutions: 1
    spin_up_s: {2 if n == 1 else 3}
    swing_control: on
  - kind: land
    duration_s: 5
    swing_control: on
"""


POKE_AT_S = 7.0      # mission time: 2 s into the hold
SWITCH_AT_S = 9.0    # the operator switches swing control on 2 s after the poke

# Failsafe flights: take-off, a long hold (the failsafe cuts it short), land.
HOLD_TASKS = """  - kind: takeoff
    height_m: 1.0
    duration_s: 4
  - kind: hold
    name: hold
    duration_s: 16
  - kind: land
    duration_s: 4
"""
TRIGGER_AT_S = 5.5   # 1.5 s into the hold, the load hanging still


# ------------------------------------------------------------------------------ checks
def ended_safely(rig: FlyRig, code: int, failsafe: str | None = None,
                 timeout_s: float = 60.0) -> list[dict]:
    """The app exited with `code`; the plant says every vehicle is on the ground and
    disarmed; the flight log is closed (MCAP footer) and readable and names the failsafe;
    stdout showed it. Returns the app's events."""
    got = rig.wait_exit(timeout_s)
    assert got == code, f"exit code {got}, expected {code}\n{rig.tail()}"
    truth = rig.truth()
    for v in truth["vehicles"]:
        assert v["armed"] is False and v["on_ground"], (v, rig.tail())
    assert truth["load"]["position_m"][2] < 0.1, truth["load"]
    rig.stop_plant()  # the truth log whole for what the test reads of it next
    raw = rig.log_path.read_bytes()
    assert raw.endswith(MCAP_MAGIC), "flight log not closed (no MCAP footer)"
    evs = events(rig.log_path)
    kinds = [e["kind"] for e in evs]
    assert kinds[0] == "start" and "disarmed" in kinds, kinds
    assert not [e for e in evs if e["kind"] == "failure"], [e["text"] for e in evs]
    out = rig.fly_out.read_text()
    if failsafe is not None:
        hits = [e for e in evs if e["kind"] == "failsafe" and failsafe in e["text"]]
        assert hits, (failsafe, [e["text"] for e in evs])
        assert failsafe in out, out
    report = json.loads(rig.report_path.read_text())
    if failsafe is not None:
        assert report["ok"] is False and any(failsafe in f for f in report["failures"])
    return evs


def first_event(evs: list[dict], kind: str, text: str = "") -> dict:
    hits = [e for e in evs if e["kind"] == kind and text in e.get("text", "")]
    assert hits, (kind, text, [(e["kind"], e["text"]) for e in evs])
    return min(hits, key=lambda e: e["t_s"])


def plant_event(rig: FlyRig, text: str, after_plant_s: float = 0.0) -> dict:
    evs = [e for e in truth_series(rig.truth_path).events
           if text in e.get("text", "") and e["t_s"] >= after_plant_s]
    assert evs, (text, [e.get("text") for e in truth_series(rig.truth_path).events])
    return evs[0]


def touchdowns(rig: FlyRig, after_mission_s: float) -> list[float]:
    """Mission time at which each vehicle was last put on the ground (true state)."""
    ts = truth_series(rig.truth_path)
    t_m = rig.truth_mission_t(ts)
    out = []
    for i in range(ts.on_ground.shape[0]):
        g = ts.on_ground[i] & (t_m >= after_mission_s)
        air = np.nonzero(~ts.on_ground[i] & (t_m >= after_mission_s))[0]
        k = np.nonzero(g)[0]
        k = k[k > air[-1]] if air.size else k
        assert k.size, f"vehicle {i} never back on the ground"
        out.append(float(t_m[k[0]]))
    return out


def drift_m(rig: FlyRig, t0: float, t1: float) -> float:
    """Largest true displacement of any vehicle from where it was at mission time t0, over
    [t0, t1]."""
    ts = truth_series(rig.truth_path)
    t_m = rig.truth_mission_t(ts)
    k0 = int(np.argmin(np.abs(t_m - t0)))
    sel = (t_m >= t0) & (t_m <= t1)
    assert sel.any(), f"no truth sample in [{t0:.3f}, {t1:.3f}] s"
    d = np.linalg.norm(ts.vehicle_m[:, sel, :] - ts.vehicle_m[:, k0:k0 + 1, :], axis=2)
    return float(d.max())


def truth_trace(rig: FlyRig):
    """The app's ticks with the plant's true state at each (offboard.analysis.logtrace)."""
    from offboard.analysis.logtrace import load_log

    c = load_log(str(rig.log_path), truth_path=str(rig.truth_path))
    assert c.source == "truth"
    return c


def swing_of(trace) -> np.ndarray:
    from offboard.analysis.metrics import swing_angle_deg

    return swing_angle_deg(trace.rho_m, trace.rho_ref_m)


def poke_cli(rig: FlyRig, body: str, impulse) -> dict:
    """The person with the stick: `sitl-plant poke --body B --impulse X,Y,Z`."""
    p = subprocess.run([sys.executable, "-m", "sitl_plant.cli", "poke", "--control-port",
                        str(rig.plant_port), "--body", body, "--impulse",
                        ",".join(f"{c:g}" for c in impulse)], cwd=REPO, capture_output=True,
                       text=True, timeout=20)
    assert p.returncode == 0, p.stderr
    answer = json.loads(p.stdout)
    assert answer["ok"], answer
    return answer


def ctl_swing_on(rig: FlyRig) -> dict:
    """The operator's way: `offboard ctl swing on --port P`."""
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "ctl", "swing", "on",
                        "--port", str(rig.ctl_port)], cwd=REPO, capture_output=True,
                       text=True, timeout=20)
    assert p.returncode == 0, p.stderr
    answer = json.loads(p.stdout)
    assert answer == {"ok": True, "swing_control": True}
    return answer


# ------------------------------------------------------------------------------ missions flown
def fly_full_mission(tmp_path, n: int) -> dict:
    """Fly `full_tasks(n)` with a poke at POKE_AT_S and the switch at SWITCH_AT_S; check the
    flight and return what the caller judges further."""
    # one vehicle: poked by hand (`sitl-plant poke`, the plant's control port); two: by the
    # mission's sim.disturbances, across the cables' plane (their free mode)
    dist = "" if n == 1 else \
        f"    - {{at_s: {POKE_AT_S}, body: load, swing_deg: 15, direction_deg: 90}}\n"
    with FlyRig(tmp_path, n, full_tasks(n), disturbances=dist, name=f"full{n}") as rig:
        rig.start_plant().start_fly()
        if n == 1:
            rig.wait_mission_time(POKE_AT_S)
            poke_cli(rig, "load", (0.018, 0.0, 0.0))  # ~15 deg for the 22 g load
        rig.wait_mission_time(SWITCH_AT_S)
        ctl_swing_on(rig)
        evs = ended_safely(rig, 0, timeout_s=90)

        # the task sequence, flown to the end
        tasks = [(e["task_kind"], e["name"]) for e in evs if e["kind"] == "task"]
        assert [k for k, _ in tasks] == ["takeoff", "hold", "waypoint", "circle", "land"], tasks
        kinds = [e["kind"] for e in evs]
        assert kinds.index("mission") < kinds.index("disarmed")
        task_t = {e["name"]: e["t_s"] for e in evs if e["kind"] == "task"}
        t_hold, t_wp, t_circle, t_land = (task_t["poke"], task_t["to-circle"],
                                          task_t["circle"], task_t[tasks[-1][1]])
        switch = first_event(evs, "swing_switch", "operator")
        assert switch["on"] is True and SWITCH_AT_S <= switch["t_s"] < SWITCH_AT_S + 1.0

        # the poke: by hand once the app's clock passed POKE_AT_S, or from the plant at ITS
        # mission time POKE_AT_S, counted from its vehicles all armed in OFFBOARD: ahead of
        # the app's clock (started once every arming was acknowledged) by that round trip
        poke = plant_event(rig, "(control port)" if n == 1 else "disturbance at mission t=7")
        poke_t = rig.mission_time_of(poke)
        if n == 1:
            assert POKE_AT_S <= poke_t < POKE_AT_S + 1.5, poke_t
        else:
            assert poke["mission_t_s"] == POKE_AT_S, poke
            figure(f"2 vehicles: the plant's mission clock {(POKE_AT_S - poke_t) * 1e3:.1f} ms "
                   f"ahead of the app's")
            assert POKE_AT_S - 0.5 < poke_t <= POKE_AT_S + 0.005, poke_t

        c = truth_trace(rig)
        assert len(c.disturbances) == 1, c.disturbances
        figure(f"{n} vehicle(s): the poke in the report (logtrace, through CLOCK_MONOTONIC) "
               f"{(c.disturbances[0].t_s - poke_t) * 1e3:+.1f} ms from the test's own sync")
        assert abs(c.disturbances[0].t_s - poke_t) < 0.02, c.disturbances
        t, tr = c.trace.t_s, c.trace
        swing = swing_of(tr)
        ticks = read_topics(rig.log_path)["/tick"]
        tick_t = np.array([x for x, _ in ticks])
        swing_on = np.array([bool(m["swing_on"]) for _, m in ticks])
        requested = np.array([bool(m["swing_requested"]) for _, m in ticks])
        stale = np.array([bool(m["load_stale"]) for _, m in ticks])

        # swing control off from the poke to the switch, on after it until the hold ends:
        # asked for throughout, applied wherever the load was seen (a machine stall of 100 ms
        # ages the mocap past mocap.stale_after_s, 0.1 s, and the defined action is swing
        # control off until the load is seen again: the log says so)
        off = (tick_t > poke_t) & (tick_t < switch["t_s"])
        on = (tick_t > switch["t_s"] + 0.05) & (tick_t < t_wp)
        assert off.any() and not swing_on[off].any()
        assert on.any() and requested[on].all()
        assert (swing_on[on] | stale[on]).all()
        assert stale[on].mean() < 0.05, stale[on].mean()
        if stale[on].any():
            assert any(e["kind"] == "mocap" and e.get("load_stale") for e in evs)
        after_poke = (t >= poke_t) & (t < switch["t_s"])
        peak_off = float(swing[after_poke].max())
        before_switch = (t >= switch["t_s"] - 1.0) & (t < switch["t_s"])
        amp_at_switch = float(swing[before_switch].max())
        assert peak_off > 10.0, peak_off          # the poke swung it (15 deg asked)
        assert amp_at_switch > 5.0, amp_at_switch  # free: still swinging 2 s later
        settle = settle_after(t, swing, switch["t_s"], t_wp, SETTLE_THRESHOLD_DEG)
        assert settle is not None, "never settled under 1 deg before the hold ended"

        # waypoint reached, circle flown, landed (true state)
        k = int(np.argmin(np.abs(t - t_circle)))
        wp_err = float(np.linalg.norm(tr.load_m[k] - tr.load_ref_m[k]))
        r = 0.5 if n == 1 else 1.0
        assert wp_err < 0.1, wp_err
        circ = (t >= t_circle) & (t < t_land)
        xy = tr.load_m[circ, :2]
        radius = np.hypot(xy[:, 0], xy[:, 1])
        swept = float(np.abs(np.diff(np.unwrap(np.arctan2(xy[:, 1], xy[:, 0])))).sum())
        circle_err = float(np.max(np.linalg.norm(tr.load_m[circ] - tr.load_ref_m[circ],
                                                 axis=1)))
        assert swept > 0.95 * 2 * math.pi, swept
        assert np.all(np.abs(radius - r) < 0.15), (radius.min(), radius.max())
        assert circle_err < 0.2, circle_err
        ts = truth_series(rig.truth_path)
        assert ts.armed[:, -1].sum() == 0 and ts.on_ground[:, -1].all()

        figure(f"{n} vehicle(s): poke peak {peak_off:.1f} deg (swing off), {amp_at_switch:.1f} "
               f"deg still at the switch; settle after `offboard ctl swing on` "
               f"{fmt(settle)} s (limit {SETTLE_LIMIT_S}); waypoint error {wp_err * 100:.1f} cm;"
               f" circle swept {math.degrees(swept):.0f} deg, radius {radius.min():.3f}.."
               f"{radius.max():.3f} m, max load error {circle_err * 100:.1f} cm")
        return {"rig": rig, "evs": evs, "settle": settle, "trace": c, "task_t": task_t,
                "switch_t": switch["t_s"], "poke_t": poke_t}


def assert_settles(n: int, settle: float) -> None:
    """The issue's settle criterion, checked last (the figures above are printed first)."""
    assert settle <= SETTLE_LIMIT_S, (f"{n} vehicle(s): swing settles in {settle:.2f} s after "
                                      f"the switch, limit {SETTLE_LIMIT_S} s")


@pytest.mark.timeout(150)
def test_one_vehicle_poke_switch_on_settles_waypoint_circle_land(tmp_path):
    got = fly_full_mission(tmp_path, 1)
    assert_settles(1, got["settle"])


@pytest.mark.timeout(150)
def test_two_vehicles_equal_tension_and_report_agrees_with_truth(tmp_path):
    from offboard.analysis.logtrace import load_log
    from offboard.analysis.report import build_report

    got = fly_full_mission(tmp_path, 2)
    rig = got["rig"]
    c = got["trace"]
    names = ["q1", "q2"]
    truth_rep = build_report("truth", names, c.trace, c.events, c.disturbances, [],
                             c.t_end_s, 0.0)
    app_rep = json.loads(rig.report_path.read_text())
    assert app_rep["source"] == "estimate"  # the app's own mocap estimate, not the plant's
    est = load_log(str(rig.log_path))
    assert est.source == "estimate"

    # tension shares (true tensions) in the hold and in the circle
    seg = {s["name"]: s for s in truth_rep["segments"]}
    shares = {k: seg[k]["tension_share"] for k in ("poke", "to-circle", "circle")}
    for k, sh in shares.items():
        assert len(sh) == 2 and all(abs(x * 2 - 1) <= SHARE_TOLERANCE for x in sh), (k, sh)

    # the app's report (--report, from its mocap estimate) against the plant's truth log:
    # the peak swing of each segment; and the poke's peak, the app's estimate taken over the
    # window of the poke the plant logged (the app itself does not know about the poke)
    app_seg = {s["name"]: s for s in app_rep["segments"]}
    diffs = {k: app_seg[k]["max_swing_deg"] - seg[k]["max_swing_deg"]
             for k in ("poke", "to-circle", "circle")}
    est_rep = build_report("estimate", names, est.trace, est.events, c.disturbances, [],
                           est.t_end_s, 0.0)
    poke_truth, poke_app = truth_rep["disturbances"], est_rep["disturbances"]
    assert len(poke_truth) == len(poke_app) == 1
    assert poke_truth[0]["t_s"] == pytest.approx(got["poke_t"], abs=0.02)
    poke_diff = poke_app[0]["peak_swing_deg"] - poke_truth[0]["peak_swing_deg"]
    figure("2 vehicles: tension shares " + ", ".join(
        f"{k} {sh[0]:.3f}/{sh[1]:.3f}" for k, sh in shares.items())
        + "; peak swing, app report vs plant truth: " + ", ".join(
        f"{k} {app_seg[k]['max_swing_deg']:.2f} vs {seg[k]['max_swing_deg']:.2f} deg "
        f"({diffs[k]:+.2f})" for k in diffs)
        + f"; the poke {poke_app[0]['peak_swing_deg']:.2f} vs "
        f"{poke_truth[0]['peak_swing_deg']:.2f} deg ({poke_diff:+.2f})")
    assert seg["poke"]["max_swing_deg"] == pytest.approx(poke_truth[0]["peak_swing_deg"],
                                                         abs=1.0)  # the poke is the peak
    for k, d in diffs.items():
        assert abs(d) <= REPORT_VS_TRUTH_DEG, (k, d)
    assert abs(poke_diff) <= REPORT_VS_TRUTH_DEG
    assert_settles(2, got["settle"])


# ------------------------------------------------------------------------------ failsafes
def hold_flight(tmp_path, n: int, name: str, **kw) -> FlyRig:
    rig = FlyRig(tmp_path, n, HOLD_TASKS, name=name, **kw)
    rig.start_plant().start_fly()
    rig.wait_mission_time(TRIGGER_AT_S)
    return rig


@pytest.mark.timeout(90)
def test_watchdog_stalled_loop_lands_every_vehicle(tmp_path):
    """The loop hangs (test hook `_stall`): MAVSDK would keep resending the last setpoint,
    so PX4 would never notice; the watchdog thread sends LAND to both vehicles."""
    with hold_flight(tmp_path, 2, "watchdog") as rig:
        sent = time.monotonic()
        assert rig.app({"cmd": "_stall", "seconds": 1.5}) == {"ok": True}
        assert wait_until(lambda: all(v["mode"] == "AUTO.LAND" for v in
                                      rig.truth()["vehicles"]), 2.0, 0.01), rig.tail()
        evs = ended_safely(rig, 1, failsafe="watchdog")
        margin = 0.2 + 0.02  # control.watchdog_margin_s + one period
        stall_t = rig.mono_to_mission(sent)
        land_t = [rig.mission_time_of(e) for e in truth_series(rig.truth_path).events
                  if "OFFBOARD -> AUTO.LAND" in e.get("text", "")]
        assert len(land_t) == 2, land_t
        reaction = max(land_t) - stall_t
        figure(f"watchdog: loop stalled at t={stall_t:.2f} s, both vehicles in AUTO.LAND "
               f"{reaction * 1e3:.0f} ms later (margin {margin * 1e3:.0f} ms)")
        assert margin <= reaction < margin + 0.15, reaction
        assert first_event(evs, "failsafe", "watchdog")["action"] == "watchdog"


@pytest.mark.timeout(90)
def test_load_lost_by_mocap_swing_off_vehicles_hold_then_land(tmp_path):
    with hold_flight(tmp_path, 1, "loadlost") as rig:
        occ = rig.plant({"cmd": "occlude", "body": "load", "duration_s": 2.0})
        assert occ["ok"], occ
        evs = ended_safely(rig, 1, failsafe="load not seen by mocap")
        t_occ = rig.mission_time_of(occ)
        fs = first_event(evs, "failsafe", "load not seen by mocap")
        reaction = fs["t_s"] - t_occ
        ticks = [(t, m) for t, m in read_topics(rig.log_path)["/tick"]]
        # the tick that decides the failsafe may still carry the old task (its event has the
        # tick's own time): the hold starts at the next tick at the latest, and lasts
        held = [t for t, m in ticks if t >= fs["t_s"] and m["task"] == "failsafe hold"]
        assert held and held[0] - fs["t_s"] < 0.05, (fs, held[:1])
        after = [m for t, m in ticks if held[0] <= t < fs["t_s"] + 4.9]  # landing at 5 s
        assert after and not any(m["swing_on"] for m in after)
        assert {m["task"] for m in after} == {"failsafe hold"}, {m["task"] for m in after}
        hold_drift = drift_m(rig, fs["t_s"], fs["t_s"] + 4.9)
        land = first_event(evs, "task", "failsafe land")
        figure(f"load lost: failsafe {reaction * 1e3:.0f} ms after the occlusion "
               f"(stale after 100 ms), swing off, held {land['t_s'] - fs['t_s']:.2f} s "
               f"(vehicle within {hold_drift * 100:.1f} cm), then landed")
        assert 0.1 <= reaction < 0.3, reaction
        assert hold_drift < 0.15, hold_drift
        assert 4.9 < land["t_s"] - fs["t_s"] < 5.2


@pytest.mark.timeout(90)
def test_vehicle_lost_by_mocap_pair_holds_then_lands_together(tmp_path):
    with hold_flight(tmp_path, 2, "vehlost") as rig:
        occ = rig.plant({"cmd": "occlude", "body": "q1", "duration_s": 3.0})
        assert occ["ok"] and occ["body"] == "quad1", occ
        evs = ended_safely(rig, 1, failsafe="vehicle q1 not seen by mocap")
        t_occ = rig.mission_time_of(occ)
        fs = first_event(evs, "failsafe", "vehicle q1 not seen by mocap")
        land = first_event(evs, "task", "failsafe land")
        reaction = fs["t_s"] - t_occ
        hold_drift = drift_m(rig, fs["t_s"], land["t_s"])
        down = touchdowns(rig, land["t_s"])
        figure(f"vehicle lost: failsafe {reaction * 1e3:.0f} ms after the occlusion; pair held "
               f"{land['t_s'] - fs['t_s']:.2f} s (within {hold_drift * 100:.1f} cm), "
               f"touched down at {down[0]:.2f} / {down[1]:.2f} s "
               f"({abs(down[0] - down[1]) * 1e3:.0f} ms apart)")
        assert 0.1 <= reaction < 0.3, reaction
        assert 0.95 < land["t_s"] - fs["t_s"] < 1.2
        assert hold_drift < 0.15, hold_drift
        assert abs(down[0] - down[1]) < 1.0, down


@pytest.mark.timeout(90)
def test_geofence_lands(tmp_path):
    fence = "  geofence:\n    min_m: [-0.5, -0.5, -0.3]\n    max_m: [0.5, 0.5, 3.0]\n"
    with hold_flight(tmp_path, 1, "fence", control=fence) as rig:
        poke = rig.plant({"cmd": "poke", "body": "q1", "impulse_n_s": [1.5, 0.0, 0.0]})
        assert poke["ok"], poke
        evs = ended_safely(rig, 1, failsafe="outside the geofence")
        fs = first_event(evs, "failsafe", "outside the geofence")
        ts = truth_series(rig.truth_path)
        t_m = rig.truth_mission_t(ts)
        x = ts.vehicle_m[0, :, 0]
        out = np.nonzero((x > 0.5) & (t_m > TRIGGER_AT_S))[0]
        assert out.size, "the poke did not push the vehicle out of the box"
        k = out[0]  # the crossing, between two 50 Hz samples of the true state
        crossed = float(t_m[k - 1] + (0.5 - x[k - 1]) / (x[k] - x[k - 1])
                        * (t_m[k] - t_m[k - 1]))
        reaction = fs["t_s"] - crossed
        from_poke = fs["t_s"] - rig.mission_time_of(poke)
        figure(f"geofence: vehicle poked at 3 m/s, crossed x = 0.5 m at t={crossed:.3f} s "
               f"(true state), failsafe {reaction * 1e3:.0f} ms later (mocap latency 10 ms + "
               f"up to a tick; {from_poke * 1e3:.0f} ms after the poke), landed")
        assert fs["action"] == "land"
        # nominal: mocap latency 10 ms + up to a 50 Hz frame (20 ms), the tick 1.5 ms after the
        # frame: ~32 ms at most; 0.1 s leaves room for a late tick on a busy machine and is
        # still within the first ticks after the crossing
        assert 0.0 < reaction < 0.1, reaction
        assert first_event(evs, "land", "geofence")["t_s"] == pytest.approx(fs["t_s"], abs=0.05)


@pytest.mark.timeout(90)
def test_tilt_limit_lands(tmp_path):
    limits = "    limits:\n      tilt_max_deg: 20\n"   # failsafe above 20 + 15 deg
    with hold_flight(tmp_path, 1, "tilt", vehicle_extra=limits) as rig:
        blow = rig.plant({"cmd": "spin", "body": "q1", "omega_rad_s": [15.0, 0.0, 0.0]})
        assert blow["ok"], blow
        evs = ended_safely(rig, 1, failsafe="tilted")
        fs = first_event(evs, "failsafe", "tilted")
        reaction = fs["t_s"] - rig.mission_time_of(blow)
        figure(f"tilt: '{fs['text']}' {reaction * 1e3:.0f} ms after the blow, landed")
        assert fs["action"] == "land"
        assert 0.0 < reaction < 0.3, reaction


@pytest.mark.timeout(90)
def test_vehicle_leaving_offboard_noticed_partner_holds_and_lands(tmp_path):
    """q1 switches itself to AUTO.LOITER (PX4 failsafe or the pilot's mode switch): noticed
    within a second; q2 holds, then lands; q1, only held by PX4, is told to LAND with it."""
    with hold_flight(tmp_path, 2, "offboard") as rig:
        r = rig.plant({"cmd": "mode", "vehicle": "q1", "mode": "AUTO.LOITER"})
        assert r["ok"] and r["mode"] == "AUTO.LOITER", r
        evs = ended_safely(rig, 1, failsafe="vehicle q1 left OFFBOARD")
        fs = first_event(evs, "failsafe", "vehicle q1 left OFFBOARD")
        noticed = fs["t_s"] - rig.mission_time_of(r)
        land = first_event(evs, "task", "failsafe land")
        told = first_event(evs, "failsafe", "PX4 LAND")
        partner_drift = float(np.max(np.linalg.norm(
            _vehicle_truth(rig, 1, fs["t_s"], land["t_s"])
            - _vehicle_truth_at(rig, 1, fs["t_s"]), axis=1)))
        ts = truth_series(rig.truth_path)
        # q2's modes while flying (armed and off the ground): not "while armed", which takes in
        # the few ms on the ground between arming and OFFBOARD that a 50 Hz sample may catch
        flying = ts.armed[1] & ~ts.on_ground[1]
        q2_modes = {m[1] for m, up in zip(ts.modes, flying) if up}
        down = touchdowns(rig, land["t_s"])
        figure(f"left OFFBOARD: noticed after {noticed * 1e3:.0f} ms; partner held "
               f"{land['t_s'] - fs['t_s']:.2f} s (within {partner_drift * 100:.1f} cm) and "
               f"landed at {down[1]:.2f} s; q1 told to LAND at {told['t_s']:.2f} s, down at "
               f"{down[0]:.2f} s")
        assert noticed < 1.0, noticed
        assert 0.95 < land["t_s"] - fs["t_s"] < 1.2
        assert partner_drift < 0.15, partner_drift
        assert q2_modes == {"OFFBOARD"}, q2_modes  # the partner stayed under the app
        assert abs(told["t_s"] - land["t_s"]) < 0.1


def _vehicle_truth(rig: FlyRig, i: int, t0: float, t1: float) -> np.ndarray:
    """Vehicle i's true positions over mission time [t0, t1] (the window must hold samples)."""
    ts = truth_series(rig.truth_path)
    t_m = rig.truth_mission_t(ts)
    sel = (t_m >= t0) & (t_m <= t1)
    assert sel.any(), f"no truth sample of vehicle {i} in [{t0:.3f}, {t1:.3f}] s"
    return ts.vehicle_m[i, sel, :]


def _vehicle_truth_at(rig: FlyRig, i: int, t_s: float) -> np.ndarray:
    """Vehicle i's true position at the truth sample nearest mission time t_s, shape (1, 3).
    (Not a short window: the truth log is 50 Hz, so 20 ms after t_s may hold no sample.)"""
    ts = truth_series(rig.truth_path)
    t_m = rig.truth_mission_t(ts)
    k = int(np.argmin(np.abs(t_m - t_s)))
    assert abs(t_m[k] - t_s) < 0.1, f"truth log has no sample near t={t_s:.3f} s"
    return ts.vehicle_m[i, k:k + 1, :]


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_stop_signal_lands_disarms_closes_the_log(tmp_path, sig):
    with hold_flight(tmp_path, 1, f"stop{int(sig)}") as rig:
        sent = time.monotonic()
        rig.signal_fly(sig)
        evs = ended_safely(rig, 130)
        op = first_event(evs, "operator", signal.Signals(sig).name)
        land = first_event(evs, "land", signal.Signals(sig).name)
        reaction = op["t_s"] - rig.mono_to_mission(sent)
        ts = truth_series(rig.truth_path)
        assert {m[0] for m in ts.modes} == {"AUTO.LOITER", "OFFBOARD"}  # landed by the app
        figure(f"{signal.Signals(sig).name}: landing begun {reaction * 1e3:.0f} ms after the "
               f"signal, landed by the app in OFFBOARD, disarmed, log closed")
        assert reaction < 0.1 and abs(land["t_s"] - op["t_s"]) < 0.01


@pytest.mark.timeout(90)
def test_second_ctrl_c_aborts_to_px4_land_at_once(tmp_path):
    with hold_flight(tmp_path, 1, "abort") as rig:
        rig.signal_fly(signal.SIGINT)
        time.sleep(0.5)
        sent = time.monotonic()
        rig.signal_fly(signal.SIGINT)
        assert wait_until(lambda: rig.truth()["vehicles"][0]["mode"] == "AUTO.LAND", 2.0,
                          0.01), rig.tail()
        evs = ended_safely(rig, 130)
        abort = first_event(evs, "operator", "abort: PX4 LAND")
        land_t = rig.mission_time_of(plant_event(rig, "OFFBOARD -> AUTO.LAND"))
        reaction = land_t - rig.mono_to_mission(sent)
        ticks = read_topics(rig.log_path)["/tick"]
        last_tick = ticks[-1][0]
        figure(f"second Ctrl-C: PX4 LAND {reaction * 1e3:.0f} ms after it, last setpoint tick "
               f"{(last_tick - abort['t_s']) * 1e3:.0f} ms after the abort; landed by PX4, "
               f"disarmed, log closed")
        assert reaction < 0.3, reaction
        assert last_tick - abort["t_s"] < 0.05


@pytest.mark.timeout(60)
def test_bad_mission_file_exit_2_schema_error_nothing_armed(tmp_path):
    rig = FlyRig(tmp_path, 1, HOLD_TASKS, name="good")
    with rig:
        rig.start_plant()
        bad = tmp_path / "bad.yaml"
        lines = rig.mission_path.read_text().splitlines()
        k = next(i for i, ln in enumerate(lines) if "duration_s: 16" in ln)
        lines[k] = lines[k].replace("16", "-16")
        bad.write_text("\n".join(lines) + "\n")
        t0 = time.monotonic()
        rig.start_fly(mission=bad, wait_flying=False)
        code = rig.wait_exit(30)
        took = time.monotonic() - t0
        err = rig.fly_err.read_text()
        check = subprocess.run([sys.executable, "-m", "offboard.cli", "check", str(bad)],
                               cwd=REPO, capture_output=True, text=True, timeout=30)
        status = rig.plant({"cmd": "status"})
        truth = rig.truth()
        figure(f"bad mission: exit {code} after {took:.2f} s: {err.strip().splitlines()[0]}")
        assert code == 2
        assert f"{bad}:{k + 1}:" in err and "duration_s" in err, err
        assert err.strip() == check.stderr.strip()  # the schema's own message
        assert not rig.log_path.exists() or not events(rig.log_path)
        for v, s in zip(truth["vehicles"], status["vehicles"]):
            assert v["armed"] is False and v["on_ground"]
            assert s["counters"]["setpoints"] == 0 and not s["peers"], s
