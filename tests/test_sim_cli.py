"""`offboard sim`, `report`, `plot`, `check` end to end through the CLI (in-process)."""

import json
import math

import matplotlib.image as mpimg
import pytest

from offboard.cli import main

SHORT = """\
name: short
vehicles:
  - {name: q1, mocap_body: quad1, connection: "udpin://0.0.0.0:14540", mass_kg: 0.5,
     hover_thrust: 0.5}
load: {mocap_body: load, mass_kg: 0.022, cable_lengths_m: [1.0]}
control: {swing_limit_deg: %(limit)s}
tasks:
  - {kind: takeoff, height_m: 1.0, duration_s: 4}
  - {kind: hold, name: poked, duration_s: 8, swing_control: %(swing)s}
  - {kind: land, duration_s: 4, swing_control: on}
sim:
  seed: 3
  disturbances:
    - {at_s: 5, body: load, impulse_n_s: [0.018, 0, 0]}  # about a 15 deg swing
"""

REQUIRED = {"mission", "vehicles", "sim_time_s", "wall_time_s", "realtime_factor", "segments",
            "disturbances"}
SEGMENT_KEYS = {"name", "kind", "t_start_s", "t_end_s", "swing_control", "max_swing_deg",
                "swing_settle_s", "load_rms_error_m", "load_max_error_m", "tension_share"}


def write(tmp_path, swing="on", limit=45):
    path = tmp_path / "short.yaml"
    path.write_text(SHORT % {"swing": swing, "limit": limit})
    return path


def run_sim(tmp_path, *extra, swing="on", limit=45):
    mission = write(tmp_path, swing, limit)
    report = tmp_path / "r.json"
    code = main(["sim", str(mission), "--quiet", "--report", str(report), *extra])
    return code, json.loads(report.read_text())


def test_sim_report_has_the_contract_fields_and_physics(tmp_path):
    code, rep = run_sim(tmp_path)
    assert code == 0 and rep["ok"]
    assert REQUIRED <= rep.keys()
    assert [s["name"] for s in rep["segments"]] == ["takeoff0", "poked", "land2"]
    for seg in rep["segments"]:
        assert SEGMENT_KEYS <= seg.keys()
        assert seg["tension_share"] == [pytest.approx(1.0)]
    (poke,) = rep["disturbances"]
    assert {"t_s", "peak_swing_deg", "settle_s"} <= poke.keys()
    assert 5.0 < poke["peak_swing_deg"] < 16.0
    assert poke["settle_s"] is not None and poke["settle_s"] < 4.0  # swing control on
    assert rep["realtime_factor"] > 1.0
    assert rep["sim_time_s"] == pytest.approx(16.0, abs=0.1)


def test_free_swing_outlasts_controlled_swing(tmp_path):
    _, on = run_sim(tmp_path, swing="on")
    _, off = run_sim(tmp_path, swing="off")
    settle_on = on["disturbances"][0]["settle_s"]
    settle_off = off["disturbances"][0]["settle_s"]
    # free: still swinging when the hold ends (None) or much later than controlled
    assert settle_off is None or settle_off > 2 * settle_on


def test_same_seed_same_report(tmp_path):
    _, a = run_sim(tmp_path, "--seed", "11")
    _, b = run_sim(tmp_path, "--seed", "11")
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_time_s", "realtime_factor")}  # noqa: E731
    assert strip(a) == strip(b)


def test_swing_over_the_limit_fails_the_mission(tmp_path, capsys):
    code, rep = run_sim(tmp_path, swing="off", limit=5)
    assert code == 1 and not rep["ok"]
    assert any("over the mission's limit" in f for f in rep["failures"])
    assert "FAILED" in capsys.readouterr().out


def test_bad_mission_file_exits_2_naming_file_line_and_field(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text((SHORT % {"swing": "on", "limit": 45}).replace("mass_kg: 0.022",
                                                                  "mass_kg: -1"))
    assert main(["sim", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{path}:5:" in err and "load.mass_kg" in err


def test_report_and_plot_from_the_flight_log(tmp_path):
    log = tmp_path / "f.mcap"
    code, sim_rep = run_sim(tmp_path, "--log", str(log))
    assert code == 0
    out = tmp_path / "from_log.json"
    assert main(["report", str(log), "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert [s["name"] for s in rep["segments"]] == [s["name"] for s in sim_rep["segments"]]
    # the log holds the same true state at the control rate as the sim trace
    assert rep["disturbances"][0]["peak_swing_deg"] == pytest.approx(
        sim_rep["disturbances"][0]["peak_swing_deg"], abs=0.2)
    figs = tmp_path / "figs"
    assert main(["plot", str(log), "--out", str(figs)]) == 0
    for png in ("short_positions.png", "short_top.png"):
        img = mpimg.imread(figs / png)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert img[..., :3].std() > 0.05  # not blank


def test_check_lists_every_shipped_mission(capsys):
    import glob

    files = sorted(glob.glob("missions/*.yaml"))
    assert len(files) >= 9
    assert main(["check", *files]) == 0
    out = capsys.readouterr().out
    assert out.count(": ok") == len(files)


def test_help_texts():
    for cmd in (["--help"], ["sim", "--help"], ["report", "--help"], ["plot", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(cmd)
        assert exc.value.code == 0
    assert math.isfinite(1.0)


def test_a_load_that_touches_the_floor_in_flight_fails_the_mission(tmp_path):
    # the load 0.25 kg where 22 g is declared and a soft z loop with no integral: the thrust
    # sent is short by 0.228 g / 0.522 kg = 4.3 m/s^2, which kp_z 2 meets 2.1 m below the
    # reference, more than the 1.6 m the load should hang above the floor: it never leaves
    # it, and the hold after the take-off fails. The slack and swing checks look only at a
    # load in the air: without this failure the flight was "ok".
    text = (SHORT % {"swing": "on", "limit": 45}).replace("height_m: 1.0", "height_m: 1.6")
    text = text.replace("control: {", "gains: {kp: [1.0, 1.0, 2.0], kd: [2.0, 2.0, 2.0], "
                        "ki: [0.2, 0.2, 0.0]}\ncontrol: {")
    path = tmp_path / "heavy.yaml"
    path.write_text(text + "  truth: {load: {mass_kg: 0.25}}\n")
    report = tmp_path / "r.json"
    assert main(["sim", str(path), "--quiet", "--report", str(report)]) == 1
    rep = json.loads(report.read_text())
    assert any("the load touched the floor in flight" in f for f in rep["failures"])
    path.write_text(text)   # as declared: the same gains hold it up
    assert main(["sim", str(path), "--quiet", "--report", str(report)]) == 0
