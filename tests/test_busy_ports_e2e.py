"""A port that is already taken is one clear line and exit 2, no traceback, nothing left
running: for `sitl-plant`'s own ports and `offboard sim|replay --live`'s here, for `offboard fly`'s
in test_fly_pin_e2e.py."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from suite_deps import need_module
from test_plant_e2e_helpers import REPO, free_udp_ports, sitl_plant_command

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def _taken(port: int, host: str = "127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, port))
    return s


def _error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "ERROR" in ln or "rror:" in ln]


@pytest.mark.parametrize("which", ["vehicle", "control"])
def test_sitl_plant_port_in_use_is_one_line_and_exit_2(which):
    base = free_udp_ports(3)
    vehicle_port, control_port = base, base + 2
    holder = _taken(vehicle_port if which == "vehicle" else control_port)
    try:
        r = subprocess.run(sitl_plant_command() + [
            "--vehicles", "2", "--local-base-port", str(vehicle_port), "--control-port",
            str(control_port), "--no-mocap", "--status-interval", "0"],
            cwd=REPO, capture_output=True, text=True, timeout=30)
    finally:
        holder.close()
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    (line,) = _error_lines(r.stderr)
    port = vehicle_port if which == "vehicle" else control_port
    assert f"127.0.0.1:{port} is already in use" in line
    flag = "--local-base-port" if which == "vehicle" else "--control-port"
    assert flag in line and "another sitl-plant or flight may be running" in line
    # nothing of it stays: the other ports it had opened are free again
    for p in (vehicle_port, vehicle_port + 1, control_port):
        _taken(p).close()


def test_sitl_plant_help_documents_exit_codes():
    r = subprocess.run(sitl_plant_command() + ["--help"], cwd=REPO, capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 0
    assert "Exit codes" in r.stdout and "in use" in r.stdout


@pytest.mark.parametrize("command", ["sim", "replay"])
def test_offboard_sim_and_replay_live_port_in_use_is_one_line_and_exit_2(tmp_path, command):
    need_module("foxglove")
    args = ["missions/demo.yaml", "--quiet"]
    if command == "replay":  # a flight log to play
        log = tmp_path / "demo.mcap"
        subprocess.run([sys.executable, "-m", "offboard.cli", "sim", "missions/demo.yaml",
                        "--quiet", "--log", str(log)], cwd=REPO, check=True,
                       capture_output=True, timeout=120)
        args = [str(log)]
    base = free_udp_ports(1)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        holder.bind(("127.0.0.1", base))
        holder.listen()
        r = subprocess.run([sys.executable, "-m", "offboard.cli", command, *args,
                            "--live", f"127.0.0.1:{base}"], cwd=REPO,
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"offboard {command}: tcp 127.0.0.1:{base} (the live view")
    assert "--live" in line and "already in use" in line and "armed" not in line
