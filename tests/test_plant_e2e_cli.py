"""`sitl-plant` as a person runs it: start-up time, signals, subcommands, --mission, truth log."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time

import pytest

from mocap_input.vicon import decode_frame
from test_plant_e2e_helpers import (REPO, PlantProcess, free_udp_ports, sitl_plant_command,
                                    wait_until)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]


def _cli(plant: PlantProcess, *args: str, timeout_s: float = 15.0):
    r = subprocess.run(sitl_plant_command() + list(args) +
                       ["--control-port", str(plant.control_port)], cwd=REPO,
                       capture_output=True, text=True, timeout=timeout_s)
    return r.returncode, r.stdout, r.stderr


def test_starts_in_well_under_a_second(tmp_path):
    with PlantProcess(4, tmp_dir=tmp_path) as plant:
        print(f"sitl-plant --vehicles 4 ready after {plant.started_s:.3f} s, "
              f"{plant.started_cpu_s:.3f} s of CPU")
        # the work it does before it is ready, not the wall time, which a busy machine's other
        # processes stretch (1.6 s seen while the suite ran beside other jobs); the wall time
        # only with a margin for that
        assert plant.started_cpu_s < 1.0
        assert plant.started_s < 5.0
        assert plant.ctl("ping")["ok"]
        assert "sitl-plant ready" in plant.stderr()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stops_cleanly_on_signal_and_frees_its_ports(tmp_path, sig):
    plant = PlantProcess(2, tmp_dir=tmp_path).start()
    local_ports = [v["local"][1] for v in plant.addresses["vehicles"]]
    t0 = time.monotonic()
    code = plant.stop(sig, timeout_s=5.0)
    assert code == 0 and time.monotonic() - t0 < 2.0
    err = plant.stderr()
    assert f"plant stopped (signal {signal.Signals(sig).name})" in err
    assert "Traceback" not in err
    for port in local_ports + [plant.control_port]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))


def test_subcommands_poke_wind_truth_status_stop(tmp_path):
    with PlantProcess(1, tmp_dir=tmp_path) as plant:
        code, out, _ = _cli(plant, "truth")
        assert code == 0
        truth = json.loads(out)
        assert truth["ok"] and truth["load"]["position_m"] == [0.0, 0.0, 0.0]
        code, out, _ = _cli(plant, "poke", "--body", "load", "--impulse", "-0.022,0,0.044")
        assert code == 0 and json.loads(out)["impulse_n_s"] == [-0.022, 0.0, 0.044]
        # 1 m/s back, 2 m/s up: in the air for ~0.4 s, seen as soon as the plant has stepped
        seen = []

        def poked() -> bool:
            seen.append(plant.ctl("truth")["load"]["position_m"])
            return seen[-1][0] < -0.01 and seen[-1][2] > 0.01
        assert wait_until(poked, 2.0, 0.01), seen
        code, out, _ = _cli(plant, "wind", "--velocity", "2,0,0")
        assert code == 0
        assert wait_until(lambda: plant.ctl("truth")["wind_m_s"] == [2.0, 0.0, 0.0], 2.0, 0.01)
        code, out, _ = _cli(plant, "status")
        st = json.loads(out)
        assert code == 0 and st["vehicles"][0]["mode"] == "AUTO.LOITER"
        code, _, err = _cli(plant, "poke", "--body", "nobody", "--impulse", "1,0,0")
        assert code == 1
        code, _, err = _cli(plant, "poke", "--impulse", "1,0")
        assert code == 2 and "3 comma-separated" in err
        code, out, _ = _cli(plant, "stop")
        assert code == 0
        plant.proc.wait(5)
        assert plant.proc.returncode == 0


def test_subcommand_without_a_plant_says_so():
    port = free_udp_ports(1)
    r = subprocess.run(sitl_plant_command() + ["truth", "--control-port", str(port),
                                               "--timeout", "0.5"],
                       cwd=REPO, capture_output=True, text=True, timeout=15)
    assert r.returncode == 1 and "no answer" in r.stderr


_MISSION = """
name: cli-test
vehicles:
  - name: alpha
    mocap_body: A1
    connection: udpin://0.0.0.0:{p0}
    mass_kg: 0.5
    hover_thrust: 0.5
  - name: beta
    mocap_body: B2
    connection: udpin://0.0.0.0:{p1}
    mass_kg: 0.5
    hover_thrust: 0.5
load:
  mocap_body: payload
  mass_kg: 0.022
  cable_lengths_m: [1.0, 1.0]
mocap:
  port: {mocap}
tasks:
  - kind: hold
    duration_s: 5
  - kind: land
    duration_s: 5
sim:
  start: hovering
  start_position_m: [0, 0, 1.0]
  mocap:
    noise_m: 0.0
    latency_s: 0.0
  disturbances:
    - {{at_s: 0.5, body: load, impulse_n_s: [0, 0.01, 0]}}   # across the pair: free swing
"""


def test_mission_names_ports_start_and_disturbances(tmp_path):
    p0 = free_udp_ports(2)
    mocap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mocap.bind(("127.0.0.1", 0))
    mocap.settimeout(2.0)
    port = mocap.getsockname()[1]
    path = tmp_path / "m.yaml"
    path.write_text(_MISSION.format(p0=p0, p1=p0 + 1, mocap=port))
    log_path = tmp_path / "truth.mcap"
    try:
        with PlantProcess(2, args=("--mission", str(path), "--disturbance-clock", "plant",
                                   "--truth-log", str(log_path)),
                          tmp_dir=tmp_path, remote_base=p0, mocap_port=port,
                          vehicles_arg=False) as plant:
            vs = plant.addresses["vehicles"]
            assert [v["name"] for v in vs] == ["alpha", "beta"]
            assert [v["remote"][1] for v in vs] == [p0, p0 + 1]  # from the mission's udpin://
            frame = decode_frame(mocap.recvfrom(2048)[0])
            assert set(frame.bodies) == {"A1", "B2", "payload"}
            st = plant.ctl("status")["vehicles"]
            assert all(v["armed"] and v["mode"] == "AUTO.LOITER" for v in st)  # hovering start
            assert frame.bodies["payload"].position_m[2] == pytest.approx(1.0, abs=0.02)
            swing = []
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                swing.append(abs(plant.ctl("truth")["load"]["position_m"][1]))
                time.sleep(0.05)
            assert max(swing) > 0.08  # 0.45 m/s on a ~0.87 m pendulum: ~0.13 m amplitude
            assert plant.ctl("status")["pending_disturbances"] == 0
    finally:
        mocap.close()
    from offboard.analysis.flightlog import read_log
    events = [p for t, _, p in read_log(str(log_path)) if t == "/event"]
    assert any(e.get("kind") == "disturbance" and e.get("mission_t_s") == 0.5 for e in events)


def test_bad_mission_is_reported_with_file_and_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(_MISSION.format(p0=20000, p1=20001, mocap=20002).replace(
        "mass_kg: 0.022", "mass_kg: -1"))
    r = subprocess.run(sitl_plant_command() + ["--mission", str(path), "--control-port", "0",
                                               "--duration", "1"],
                       cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert f"{path}:" in r.stderr and "mass_kg" in r.stderr
    assert "Traceback" not in r.stderr
