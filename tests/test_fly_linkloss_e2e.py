"""`offboard fly` when a vehicle's link dies in flight, end to end in real time: the app (a child
process), MAVSDK and `sitl-plant` (another child process) over loopback (tests/fly_helpers.py).

- the plant killed in flight (`kill -9`), one vehicle and two: every lost link is reported at
  once with what the vehicle will do by itself (PX4's COM_OF_LOSS_T and COM_OBL_RC_ACT, read
  at connect); the flight ends "aborted: q1 link lost at t=...", exit 4, never "mission
  complete"; the log is closed and readable, the report says so; the console stays readable;
- one vehicle's radio silenced while the plant lives (`sitl-plant silence`), COM_OF_LOSS_T set
  long so the link comes back before the vehicle leaves OFFBOARD: lost, the partner holds
  then lands and disarms; back "still in OFFBOARD: the failsafe course stands"; no setpoint
  reaches it again, so PX4 leaves OFFBOARD by itself COM_OF_LOSS_T after the last one and
  lands; MAVSDK's own heartbeat time-out line is the vehicle's, not the partner's.

Assertions are on events and outcomes; times only with wide margins (a busy machine).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from fly_helpers import REPO, FlyRig, events, read_topics, truth_series
from suite_deps import need_module
from test_fly_e2e import HOLD_TASKS, MCAP_MAGIC, TRIGGER_AT_S, figure, first_event, touchdowns

need_module("mavsdk")

pytestmark = pytest.mark.e2e

EXIT_LINK_LOST = 4
LOST_AFTER_S = 2.0          # control.link_lost_after_s, its default
MAX_LINES_PER_S = 20.0      # console lines per second of outage (stdout + stderr)


def console_size(rig: FlyRig) -> tuple[int, int]:
    return (len(rig.fly_out.read_bytes()), len(rig.fly_err.read_bytes()))


def console_lines_since(rig: FlyRig, sizes: tuple[int, int]) -> int:
    out = rig.fly_out.read_bytes()[sizes[0]:]
    err = rig.fly_err.read_bytes()[sizes[1]:]
    return out.count(b"\n") + err.count(b"\n")


def check_log_and_report(rig: FlyRig, evs: list[dict], lost_names: list[str]) -> str:
    """Closed, readable log; the outcome line; the report; returns the outcome text."""
    from offboard.analysis.logtrace import load_log

    assert rig.log_path.read_bytes().endswith(MCAP_MAGIC), "flight log not closed"
    contents = load_log(str(rig.log_path))
    assert len(contents.trace.t_s) > 100          # the flight up to the loss, readable
    texts = [e["text"] for e in evs]
    assert not any("mission complete" in t for t in texts), texts
    outcome = [e for e in evs if e["kind"] == "outcome"]
    assert len(outcome) == 1, texts
    text = outcome[0]["text"]
    assert text.startswith("aborted: ") and all(f"{n}" in text for n in lost_names), text
    assert "link lost at t=" in text
    console = rig.fly_out.read_text()
    assert text in console and "mission complete" not in console
    report = json.loads(rig.report_path.read_text())
    assert report["ok"] is False
    assert any("link lost" in f for f in report["failures"]), report["failures"]
    # `offboard report` on the log says the same
    again = rig.folder / "again.json"
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "report", str(rig.log_path),
                        "--out", str(again)], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    rep = json.loads(again.read_text())
    assert rep["ok"] is False and any("link lost" in f for f in rep["failures"])
    assert [s["name"] for s in rep["segments"]] == [s["name"] for s in report["segments"]]
    return text


def lost_event(evs: list[dict], name: str) -> dict:
    hits = [e for e in evs if e.get("action") == "link_lost" and e.get("vehicle") == name]
    assert len(hits) == 1, [(e["kind"], e["text"]) for e in evs]
    return hits[0]


def connect_time_policy(evs: list[dict], name: str, timeout_s: float) -> dict:
    ev = first_event(evs, "px4_failsafe", name)
    assert ev["timeout_s"] == pytest.approx(timeout_s) and ev["px4_action"] == "Land mode", ev
    assert "COM_OF_LOSS_T" in ev["text"] and "COM_OBL_RC_ACT=4" in ev["text"], ev["text"]
    return ev


def kill_plant_in_flight(tmp_path, n: int, name: str, lost_after_s: float = LOST_AFTER_S):
    control = "" if lost_after_s == LOST_AFTER_S else f"  link_lost_after_s: {lost_after_s}\n"
    with FlyRig(tmp_path, n, HOLD_TASKS, name=name, control=control) as rig:
        rig.start_plant().start_fly()
        rig.wait_mission_time(TRIGGER_AT_S)
        sizes = console_size(rig)
        kill_mono = time.monotonic()
        rig.plant_proc.kill()
        rig.plant_proc.wait(10)
        code = rig.wait_exit(90)
        outage_s = time.monotonic() - kill_mono
        lines = console_lines_since(rig, sizes)
        evs = events(rig.log_path)
        t_kill = rig.mono_to_mission(kill_mono)
        names = [f"q{i + 1}" for i in range(n)]
        assert code == EXIT_LINK_LOST, f"exit {code}\n{rig.tail()}"
        for v in names:
            connect_time_policy(evs, v, 1.0)
        lost = {v: lost_event(evs, v) for v in names}
        for v, ev in lost.items():
            assert ev["action"] == "link_lost" and ev["vehicle"] == v
            assert f"the app can no longer command {v}" in ev["text"], ev["text"]
            assert "PX4 leaves OFFBOARD 1.0 s after the last setpoint" in ev["text"]
            assert "lands" in ev["text"]
            # noticed after the silence the mission allows, well before MAVSDK's own 3 s
            # (the last message can precede the kill by a stall of a busy machine)
            assert lost_after_s - 0.6 < ev["t_s"] - t_kill < lost_after_s + 2.5, ev["t_s"]
            assert f"(link_lost_after_s {lost_after_s:g} s)" in ev["text"], ev["text"]
        still = {e["vehicle"] for e in evs if e["kind"] == "link_still_lost"}
        assert still == set(names)
        # MAVSDK's own heartbeat time-out, one per vehicle, each the vehicle's (system i+1)
        hb = sorted((e["vehicle"], e["text"]) for e in evs if e["kind"] == "mavsdk"
                    and "Heartbeats from system" in e["text"])
        assert [v for v, _ in hb] == names, hb
        assert all(f"system {v[1:]} timed out" in text for v, text in hb), hb
        assert not [e for e in evs if e["kind"] == "failure"], [e["text"] for e in evs]
        outcome = check_log_and_report(rig, evs, names)
        rate = lines / outage_s
        reaction = max(ev["t_s"] for ev in lost.values()) - t_kill
        figure(f"plant killed, {n} vehicle(s): link lost reported {reaction:.2f} s after the "
               f"kill (link_lost_after_s {lost_after_s:g}), '{outcome}', exit {code} "
               f"{outage_s:.1f} s after the kill; {lines} console lines in the outage, "
               f"{rate:.1f} per s")
        assert rate < MAX_LINES_PER_S, (lines, outage_s)


@pytest.mark.timeout(150)
def test_plant_killed_one_vehicle_link_lost_said_exit_4(tmp_path):
    kill_plant_in_flight(tmp_path, 1, "kill1")


@pytest.mark.timeout(150)
def test_plant_killed_two_vehicles_both_links_lost_said_exit_4(tmp_path):
    kill_plant_in_flight(tmp_path, 2, "kill2", lost_after_s=1.5)   # the mission's field


def silence_cli(rig: FlyRig, vehicle: str, duration_s: float) -> dict:
    """The test's dead radio: `sitl-plant silence --vehicle V --duration S`."""
    p = subprocess.run([sys.executable, "-m", "sitl_plant.cli", "silence", "--control-port",
                        str(rig.plant_port), "--vehicle", vehicle, "--duration",
                        f"{duration_s:g}"], cwd=REPO, capture_output=True, text=True,
                       timeout=20)
    assert p.returncode == 0, p.stderr
    answer = json.loads(p.stdout)
    assert answer["ok"], answer
    return answer


@pytest.mark.timeout(150)
def test_one_radio_silenced_partner_lands_link_back_course_stands_px4_lands_it(tmp_path):
    loss_t, silence_s = 5.0, 4.0   # back 2 s after the loss is noticed, 3 s before PX4 acts
    with FlyRig(tmp_path, 2, HOLD_TASKS, name="silence",
                plant_args=("--param", f"COM_OF_LOSS_T={loss_t:g}")) as rig:
        rig.start_plant().start_fly()
        rig.wait_mission_time(TRIGGER_AT_S)
        sizes = console_size(rig)
        t0 = time.monotonic()
        ans = silence_cli(rig, "q1", silence_s)
        code = rig.wait_exit(90)
        outage_s = time.monotonic() - t0
        lines = console_lines_since(rig, sizes)
        assert code == EXIT_LINK_LOST, f"exit {code}\n{rig.tail()}"
        evs = events(rig.log_path)
        t_sil = rig.mission_time_of(ans)
        connect_time_policy(evs, "q1", loss_t)
        lost = lost_event(evs, "q1")
        assert not [e for e in evs if e.get("action") == "link_lost" and e["vehicle"] != "q1"]
        assert LOST_AFTER_S - 0.6 < lost["t_s"] - t_sil < LOST_AFTER_S + 2.5
        assert "last seen OFFBOARD, armed" in lost["text"]
        hold = first_event(evs, "failsafe", "failsafe (hold_then_land): vehicle q1 link lost")
        assert "q2 hold" in hold["text"] and abs(hold["t_s"] - lost["t_s"]) < 0.05
        land = first_event(evs, "task", "failsafe land")
        assert 0.9 < land["t_s"] - hold["t_s"] < 1.3
        back = first_event(evs, "link_back", "vehicle q1")
        assert "still in OFFBOARD: the failsafe course stands" in back["text"], back["text"]
        assert back["t_s"] > lost["t_s"]
        left = first_event(evs, "link_mode", "vehicle q1")
        assert left["from"] == "OFFBOARD" and "offboard-loss failsafe" in left["text"]
        # MAVSDK's own 3 s heartbeat time-out line: said once, as q1's
        hb = [e for e in evs if e["kind"] == "mavsdk" and "Heartbeats from system" in e["text"]]
        assert hb and {e["vehicle"] for e in hb} == {"q1"}, [e["text"] for e in hb]

        # the plant: no setpoint reached q1 after the loss was noticed, so PX4 left OFFBOARD
        # by itself COM_OF_LOSS_T after the last one, and landed it; q2 landed by the app
        ts = truth_series(rig.truth_path)
        px4 = [e for e in ts.events if e.get("vehicle") == "q1"
               and "OFFBOARD -> AUTO.LAND" in e.get("text", "")]
        assert len(px4) == 1, [e.get("text") for e in ts.events]
        px4_t = rig.mission_time_of(px4[0])
        assert loss_t - 0.5 < px4_t - lost["t_s"] < loss_t + 2.0, px4_t - lost["t_s"]
        assert px4_t > back["t_s"]                 # the link was back before it left OFFBOARD
        truth = rig.truth()
        for v in truth["vehicles"]:
            assert v["armed"] is False and v["on_ground"], v
        rig.stop_plant()  # its truth log whole for the touchdowns (FlyRig.stop_plant)
        down = touchdowns(rig, land["t_s"])
        assert [e for e in evs if e["kind"] == "disarmed"], [e["text"] for e in evs]
        assert not [e for e in evs if e["kind"] in ("failure", "link_still_lost")]
        outcome = check_log_and_report(rig, evs, ["q1"])
        assert "q2" not in outcome
        rate = lines / outage_s
        figure(f"q1 silenced {silence_s:g} s (COM_OF_LOSS_T {loss_t:g} s): link lost said "
               f"{lost['t_s'] - t_sil:.2f} s in, q2 held {land['t_s'] - hold['t_s']:.2f} s and "
               f"touched down at {down[1]:.1f} s; link back said at +{back['t_s'] - t_sil:.2f} s "
               f"(q1 still in OFFBOARD); PX4 left OFFBOARD {px4_t - lost['t_s']:.2f} s after "
               f"the app's last setpoint, q1 down at {down[0]:.1f} s; '{outcome}', exit {code};"
               f" {lines} console lines in {outage_s:.1f} s, {rate:.1f} per s")
        assert rate < MAX_LINES_PER_S, (lines, outage_s)


@pytest.mark.timeout(150)
def test_radio_silenced_longer_px4_lands_it_meanwhile_link_back_says_so(tmp_path):
    """One vehicle, its radio dead 5 s (PX4's default COM_OF_LOSS_T, 1 s): nobody left to
    command, so the flight stops flying at once; PX4 leaves OFFBOARD 1 s after the app's last
    setpoint and lands while still silent; the link back says LAND; the app sees it disarm."""
    silence_s = 5.0
    with FlyRig(tmp_path, 1, HOLD_TASKS, name="silence5") as rig:
        rig.start_plant().start_fly()
        rig.wait_mission_time(TRIGGER_AT_S)
        ans = silence_cli(rig, "q1", silence_s)
        code = rig.wait_exit(90)
        assert code == EXIT_LINK_LOST, f"exit {code}\n{rig.tail()}"
        evs = events(rig.log_path)
        t_sil = rig.mission_time_of(ans)
        lost = lost_event(evs, "q1")
        back = first_event(evs, "link_back", "vehicle q1")
        assert "still in OFFBOARD" not in back["text"] and back["mode"] != "OFFBOARD", back
        assert back["t_s"] - t_sil > silence_s - 0.5
        ts = truth_series(rig.truth_path)
        px4 = [e for e in ts.events if e.get("vehicle") == "q1"
               and "OFFBOARD -> AUTO.LAND" in e.get("text", "")]
        assert len(px4) == 1, [e.get("text") for e in ts.events]
        px4_t = rig.mission_time_of(px4[0])
        assert 0.5 < px4_t - lost["t_s"] < 3.0           # COM_OF_LOSS_T after the last setpoint
        assert px4_t < back["t_s"]                        # while the radio was still dead
        ticks = [t for t, _m in read_topics(rig.log_path)["/tick"]]
        assert max(ticks) - lost["t_s"] < 0.1             # nobody left to command: loop over
        v = rig.truth()["vehicles"][0]
        assert v["armed"] is False and v["on_ground"], v
        assert first_event(evs, "disarmed", "all vehicles disarmed")
        assert not [e for e in evs if e["kind"] in ("failure", "link_still_lost")]
        outcome = check_log_and_report(rig, evs, ["q1"])
        figure(f"q1 alone silenced {silence_s:g} s: lost said {lost['t_s'] - t_sil:.2f} s in, "
               f"PX4 in AUTO.LAND {px4_t - lost['t_s']:.2f} s after the app's last setpoint "
               f"(silent still), back said at +{back['t_s'] - t_sil:.2f} s: "
               f"'{back['text']}'; '{outcome}'")
