"""Issue 29: the log readers tell a flight log from another file and a whole log from one cut
short; outputs are checked before a run; inputs are read with a bound.

One short mission is flown in lockstep once (a 7 s log); its truncations are the cut logs.
Replay runs in-process on port 0 (run this file in a private network namespace).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.analysis.flightlog import FlightLog, read_log
from offboard.analysis.logread import (CUT_TOLERANCE_S, NotAFlightLog, planned_duration_s,
                                       read_status)
from offboard.cli import main
from offboard.mission.fields import MissionError
from offboard.mission.paths import output_problem

REPO = Path(__file__).resolve().parents[1]

MISSION = """\
name: cutme
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.022, cable_lengths_m: [1.0]}
tasks:
  - {kind: takeoff, height_m: 1.0, duration_s: 3}
  - {kind: hold, duration_s: 1}
  - {kind: land, duration_s: 3}
"""
PLANNED_S = 7.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    d = tmp_path_factory.mktemp("logread")
    (d / "m.yaml").write_text(MISSION)
    assert main(["sim", str(d / "m.yaml"), "--quiet", "--log", str(d / "full.mcap")]) == 0
    return d


def cut(flown, tmp_path, fraction: float, name="cut.mcap") -> Path:
    data = (flown / "full.mcap").read_bytes()
    path = tmp_path / name
    path.write_bytes(data[: int(len(data) * fraction)])
    return path


def err_lines(capsys) -> tuple[str, list[str]]:
    out = capsys.readouterr()
    return out.out, [line for line in out.err.splitlines() if line.strip()]


def replay_cmd(path) -> list[str]:
    return ["replay", str(path), "--live", "127.0.0.1:0", "--pace", "1000"]


def foreign_mcap(path: Path) -> Path:
    """A valid MCAP of someone else's: an IMU channel, no mission, no ticks."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone-else")
        ch = w.register_channel(topic="/imu", message_encoding="json", schema_id=0)
        for k in range(20):
            w.add_message(ch, log_time=k * 10**7, publish_time=k * 10**7,
                          data=json.dumps({"ax": 0.1 * k}).encode())
        w.finish()
    return path


# ----------------------------------------------------------------------- not a flight log
@pytest.mark.parametrize("which", ["/dev/null", "/etc/hostname", "empty", "foreign", "folder",
                                   "missing"])
@pytest.mark.parametrize("command", ["report", "plot", "identify", "replay"])
def test_a_file_that_is_not_a_flight_log_exits_2_with_one_line_and_writes_nothing(
        tmp_path, capsys, which, command):
    path = {"empty": tmp_path / "empty.mcap", "foreign": tmp_path / "imu.mcap",
            "folder": tmp_path, "missing": tmp_path / "nope.mcap"}.get(which, which)
    if which == "empty":
        path.write_bytes(b"")
    elif which == "foreign":
        foreign_mcap(path)
    out = tmp_path / "out"
    argv = {"report": ["report", str(path), "--out", str(out / "r.json")],
            "plot": ["plot", str(path), "--out", str(out)],
            "identify": ["identify", str(path), "--out", str(tmp_path / "rig.yaml"), "--plot",
                         str(out)],
            "replay": replay_cmd(path)}[command]
    if command == "report":
        out.mkdir()
    assert main(argv) == 2
    stdout, lines = err_lines(capsys)
    assert len(lines) == 1 and str(path) in lines[0], lines
    assert "flight log" in lines[0] or "no such file" in lines[0], lines
    assert not (tmp_path / "rig.yaml").exists()
    assert not out.exists() or not any(out.iterdir())
    assert "ok" not in stdout


# ------------------------------------------------------------------ complete and cut logs
def test_a_complete_log_is_complete_and_its_report_ok(flown, tmp_path, capsys):
    status = read_status(str(flown / "full.mcap"))
    assert status.complete and status.has_end and status.has_footer
    assert status.planned_s == pytest.approx(PLANNED_S)
    assert status.last_t_s == pytest.approx(PLANNED_S, abs=0.05)
    assert main(["report", str(flown / "full.mcap"), "--out", str(tmp_path / "r.json")]) == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["ok"] is True and rep["complete"] is True and rep["log"]["why"] is None
    assert [s["name"] for s in rep["segments"]] == ["takeoff0", "hold1", "land2"]


def png_title(path: Path) -> str:
    from PIL import Image

    with Image.open(path) as im:
        return im.info.get("Title", "")


def test_a_log_cut_short_says_so_is_never_ok_and_exits_1(flown, tmp_path, capsys):
    log = cut(flown, tmp_path, 0.45)  # mid-record, no footer, no /end: about 3 s of 7 s
    status = read_status(str(log))
    assert not status.complete and not status.has_end and not status.has_footer
    assert 1.0 < status.last_t_s < PLANNED_S - 1.0
    assert main(["report", str(log), "--out", str(tmp_path / "r.json")]) == 1
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["ok"] is False and rep["complete"] is False
    assert f"ends at {status.last_t_s:.1f} s of a planned {PLANNED_S:.1f} s" in rep["log"]["why"]
    assert any("cut short" in f for f in rep["failures"])
    _, lines = err_lines(capsys)
    assert "cut short" in lines[-1] and "no end-of-flight record" in lines[-1]
    # the report of a cut log holds what it has: the segments flown until the cut
    assert rep["segments"] and rep["segments"][-1]["t_end_s"] <= status.last_t_s + 0.05

    figs = tmp_path / "figs"
    assert main(["plot", str(log), "--out", str(figs)]) == 1
    titles = [png_title(p) for p in sorted(figs.glob("*.png"))]
    assert len(titles) == 2
    assert all(f"cut at {status.last_t_s:.1f} s of {PLANNED_S:.0f} s" in t for t in titles)
    assert main(["plot", str(flown / "full.mcap"), "--out", str(tmp_path / "whole")]) == 0
    assert all("cut at" not in png_title(p) for p in (tmp_path / "whole").glob("*.png"))

    capsys.readouterr()
    assert main(replay_cmd(log)) == 1
    _, lines = err_lines(capsys)
    assert lines[0].startswith("replay: ") and "cut short" in lines[0]  # said before playing
    assert "cut short" in lines[-1]


@pytest.mark.parametrize("end,why", [
    ({"records": {"/mission": 1, "/tick": 300}}, "10 of 300 /tick records"),
    ({"records": {"/mission": 1, "/tick": 10}, "dropped": {"/tick": 3, "/scene": 9}},
     "3 /tick records dropped"),
    ({"records": {"/mission": 1, "/tick": 10}, "dropped": {"/scene": 9}}, None)])
def test_an_end_record_saying_records_are_missing_makes_the_log_incomplete(tmp_path, end, why):
    """/end counts what was written and what a full queue dropped: a flight record short
    is an incomplete log, a dropped scene is not."""
    from test_live_scene import OldFlightLog  # a plain mcap writer

    log = OldFlightLog(tmp_path / "damaged.mcap")
    log.write("/mission", 0.0, {"name": "cutme", "text": MISSION})
    for k in range(10):
        log.write("/tick", 0.1 * k, {"vehicles": [{"est_m": [0, 0, 1]}]})
    log.write("/end", 0.9, {"last_t_s": 0.9, **end})
    log.close()
    status = read_status(str(tmp_path / "damaged.mcap"))
    assert status.complete is (why is None) and status.has_end
    assert why is None or why in status.why


def test_logs_of_before_the_end_record_are_judged_by_footer_and_length(flown, tmp_path):
    """No /end: closed (footer) and as long as planned is complete; shorter, or without a
    footer, is cut."""
    from test_live_scene import OldFlightLog

    records = [r for r in read_log(str(flown / "full.mcap")) if r[0] != "/end"]
    whole, short = OldFlightLog(tmp_path / "whole.mcap"), OldFlightLog(tmp_path / "short.mcap")
    for topic, t, msg in records:
        whole.write(topic, t, msg)
        if t <= PLANNED_S - 2.0:
            short.write(topic, t, msg)
    whole.close()
    short.close()
    s = read_status(str(tmp_path / "whole.mcap"))
    assert s.complete and s.has_footer and not s.has_end
    s = read_status(str(tmp_path / "short.mcap"))
    assert not s.complete and s.has_footer and "shorter than its mission" in s.why
    assert s.last_t_s == pytest.approx(PLANNED_S - 2.0, abs=0.03)
    data = (tmp_path / "whole.mcap").read_bytes()
    (tmp_path / "nofooter.mcap").write_bytes(data[: len(data) - 200])  # the summary lost
    s = read_status(str(tmp_path / "nofooter.mcap"))
    assert not s.complete and "no MCAP footer" in s.why
    assert s.last_t_s > PLANNED_S - CUT_TOLERANCE_S  # cut, though it lasted its mission


def test_the_planned_duration_counts_what_the_runner_knew_only_in_flight():
    text = MISSION.replace("  - {kind: hold, duration_s: 1}\n",
                           "  - {kind: circle, centre_m: [0, 0], height_m: 1.0, radius_m: 0.5, "
                           "omega_rad_s: 1.0, revolutions: 1, spin_up_s: 1}\n")
    from offboard.mission.loader import parse_mission

    circle_s = parse_mission(text).task_durations_s[1]
    assert circle_s == pytest.approx(2 * np.pi + 1.0)
    assert planned_duration_s(text, []) == pytest.approx(6.0 + circle_s)
    entry = {"kind": "task", "index": 1, "task_kind": "waypoint", "duration_s": 1.5}
    own = {"kind": "task", "index": 1, "task_kind": "circle", "duration_s": circle_s}
    # the entry began: the circle is still to come after it
    assert planned_duration_s(text, [entry]) == pytest.approx(7.5 + circle_s)
    assert planned_duration_s(text, [entry, own]) == pytest.approx(7.5 + circle_s)
    assert planned_duration_s("name: [not a mission", []) is None


# ---------------------------------------------------------------------------- outputs
@pytest.mark.parametrize("option,path", [("--report", "/proc/nope.json"),
                                         ("--log", "/nonexistent/dir/f.mcap"),
                                         ("--plot", "/etc/hostname/figs"),
                                         ("--report", "/tmp")])
def test_sim_refuses_an_unwritable_output_before_flying(flown, capsys, option, path):
    assert main(["sim", str(flown / "m.yaml"), option, path]) == 2
    stdout, lines = err_lines(capsys)
    assert len(lines) == 1 and f"{option} {path}" in lines[0] and "cannot be written" in lines[0]
    assert stdout == ""  # no summary table: nothing flown


@pytest.mark.parametrize("argv,option", [
    (["fly", "M", "--log", "/nonexistent/dir/f.mcap"], "--log"),
    (["fly", "M", "--report", "/proc/nope.json"], "--report"),
    (["fly", "M", "--report", "/proc/nope.json", "--log", "L"], "--report"),
    (["report", "L", "--out", "/proc/nope.json"], "--out"),
    (["identify", "L", "--out", "/nonexistent/rig.yaml"], "--out"),
    (["identify", "L", "--plot", "/etc/hostname"], "--plot"),
    (["plot", "L", "--out", "/proc/figs"], "--out"),
    (["tune", "M", "--out", "/proc/tune"], "--out"),
    (["paper", "--out", "/proc/paper"], "--out")])
def test_every_command_checks_its_outputs_first(flown, tmp_path, capsys, argv, option):
    argv = [str(flown / "m.yaml") if a == "M" else str(flown / "full.mcap") if a == "L"
            else a for a in argv]
    assert main(argv) == 2
    stdout, lines = err_lines(capsys)
    assert len(lines) == 1 and option in lines[0] and "cannot be written" in lines[0], lines
    assert stdout == ""


def test_the_output_check_leaves_nothing_behind(tmp_path):
    kept = tmp_path / "kept.json"
    kept.write_text("previous")
    assert output_problem(str(kept)) is None and kept.read_text() == "previous"
    new = tmp_path / "new.json"
    assert output_problem(str(new)) is None and not new.exists()
    deep = tmp_path / "a" / "b" / "figs"
    assert output_problem(str(deep), folder=True, make_parents=True) is None
    assert not (tmp_path / "a").exists()
    assert list(tmp_path.iterdir()) == [kept]
    assert "no such folder" in output_problem(str(tmp_path / "x" / "r.json"))
    assert output_problem(str(tmp_path)) == "is a folder"
    assert output_problem(str(kept), folder=True) == "exists and is not a folder"
    os.mkfifo(tmp_path / "fifo")
    assert "FIFO" in output_problem(str(tmp_path / "fifo"))


# ----------------------------------------------------------------------------- inputs
def test_check_refuses_a_device_a_fifo_and_a_huge_file_without_hanging(tmp_path):
    os.mkfifo(tmp_path / "fifo.yaml")  # no writer: reading it would block for ever
    (tmp_path / "huge.yaml").write_bytes(b"# " + b"x" * (5 << 20) + b"\n")
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "check", "/dev/urandom",
                        str(tmp_path / "fifo.yaml"), str(tmp_path / "huge.yaml")], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 3 and "Traceback" not in p.stderr
    assert "character device" in lines[0] and "FIFO" in lines[1] and "larger than" in lines[2]


def test_gains_and_rig_files_are_read_with_a_bound(flown, tmp_path, capsys):
    from offboard.mission.rig import load_rig

    assert main(["sim", str(flown / "m.yaml"), "--gains", "/dev/zero", "--quiet"]) == 2
    stdout, lines = err_lines(capsys)
    assert len(lines) == 1 and "/dev/zero" in lines[0] and "character device" in lines[0]
    os.mkfifo(tmp_path / "rig.yaml")
    with pytest.raises(MissionError, match="FIFO"):
        load_rig(str(tmp_path / "rig.yaml"))


# ------------------------------------------------------------------------------- fuzz
def test_every_command_reads_any_truncation_honestly(flown, tmp_path, capsys):
    """18 cuts (4 fixed, 14 at random points): each command exits 0, 1 or 2 with its verdict on the last
    line of stderr, no traceback; 0 and "ok": true only for a log that kept its /end."""
    rng = np.random.default_rng(29)
    size = (flown / "full.mcap").stat().st_size
    points = sorted({0, 7, 8, 40, *rng.integers(41, size, 14).tolist()})
    seen = set()
    for k, n in enumerate(points):
        log = tmp_path / f"cut{k}.mcap"
        log.write_bytes((flown / "full.mcap").read_bytes()[:n])
        try:
            whole = read_status(str(log)).complete
        except NotAFlightLog:
            whole = None
        commands = [["report", str(log), "--out", str(tmp_path / f"r{k}.json")],
                    ["identify", str(log), "--out", str(tmp_path / f"rig{k}.yaml")]]
        if k % 4 == 0:  # the slower ones (a plot takes a second) on fewer cuts
            commands.append(replay_cmd(log))
        if k % 8 == 0:
            commands.append(["plot", str(log), "--out", str(tmp_path / f"p{k}")])
        for argv in commands:
            rc = main(argv)
            _, lines = err_lines(capsys)
            seen.add((argv[0], rc))
            # a whole log's plot says nothing on stderr (its "wrote" lines go to stdout); a
            # cut after /end, in the summary, is whole (the writer's /end is its last record)
            assert rc in (0, 1, 2) and (lines or (whole and rc == 0)), (n, argv, rc)
            if whole is None:
                assert rc == 2 and len(lines) == 1, (n, argv, lines)
            elif not whole:
                assert rc in (1, 2) and ("cut short" in lines[-1] or rc == 2), (n, argv, lines)
            if argv[0] == "report" and rc != 2:
                rep = json.loads((tmp_path / f"r{k}.json").read_text())
                assert rep["complete"] is bool(whole) and (rep["ok"] is True) == (rc == 0)
    assert {("report", 1), ("report", 2), ("plot", 1), ("replay", 1)} <= seen, seen
    # and in a process of its own: the verdict last, no traceback
    log = tmp_path / "sub.mcap"
    log.write_bytes((flown / "full.mcap").read_bytes()[:size // 3])
    p = subprocess.run([sys.executable, "-m", "offboard.cli", "report", str(log), "--out",
                        str(tmp_path / "sub.json")], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "cut short" in p.stderr.strip().splitlines()[-1], p.stderr


def test_a_log_written_by_flightlog_and_closed_is_complete(tmp_path):
    """The writer's contract the reader builds on: close() leaves /end, so even a log whose
    mission text is unknown to the reader is complete once closed, and cut without it."""
    with FlightLog(str(tmp_path / "a.mcap")) as log:
        log.write("/mission", 0.0, {"name": "x", "text": "not: [a mission"})
        for k in range(30):
            log.write("/tick", 0.1 * k, {"vehicles": [{"est_m": [0, 0, 1]}]})
    s = read_status(str(tmp_path / "a.mcap"))
    assert s.complete and s.planned_s is None and s.end["records"]["/tick"] == 30
