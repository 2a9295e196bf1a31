"""End to end with MAVProxy (from PyPI): it connects to `sitl-plant` without a terminal and
reports the vehicle's mode and armed state as it would for PX4 SITL."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from suite_deps import need_script
from test_plant_e2e_helpers import PlantProcess

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def _mavproxy() -> list[str]:
    """MAVProxy (the test extras install it): skipped without it, failed without it in CI."""
    return [sys.executable, need_script("mavproxy.py")]


class Console:
    """MAVProxy's text console on pipes: commands in, output lines collected."""

    def __init__(self, cmd: list[str], cwd: Path):
        env = dict(os.environ, PYTHONUNBUFFERED="1", TERM="dumb")
        self.proc = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, env=env)
        os.set_blocking(self.proc.stdout.fileno(), False)
        self.text = ""
        self.cursor = 0

    def expect(self, needle: str, timeout_s: float) -> bool:
        """Wait for `needle` after the previous match; move past it."""
        end = time.monotonic() + timeout_s
        while True:
            at = self.text.find(needle, self.cursor)
            if at >= 0:
                self.cursor = at + len(needle)
                return True
            if time.monotonic() > end or self.proc.poll() is not None:
                return False
            r, _, _ = select.select([self.proc.stdout], [], [], 0.1)
            if r:
                chunk = self.proc.stdout.read()
                if chunk:
                    self.text += chunk.decode("utf-8", "replace")

    def send(self, line: str) -> None:
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(3)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


def test_mavproxy_connects_and_reports_mode_and_armed_state(tmp_path):
    # MAVProxy's decoding, not the arming order (MAVProxy arms in Hold; PX4 without GPS
    # refuses that, and so does the plant by default)
    with PlantProcess(1, args=("--no-px4-arming-checks",), tmp_dir=tmp_path) as plant:
        con = Console(_mavproxy() + [f"--master=udpin:127.0.0.1:{plant.remote_base}",
                                     "--no-state", "--default-modules=link,param,cmdlong,mode,"
                                     "arm,misc"], tmp_path)
        try:
            assert con.expect("online system 1", 30), con.text
            # PX4 custom mode AUTO.LOITER, decoded by MAVProxy's PX4 mode table
            assert con.expect("LOITER", 10), con.text
            con.send("arm throttle")
            assert con.expect("ARMED", 15), con.text
            assert "COMPONENT_ARM_DISARM: ACCEPTED" in con.text
            assert plant.vehicle(0)["armed"]
            con.send("disarm")
            assert con.expect("DISARMED", 15), con.text
            assert not plant.vehicle(0)["armed"]
            st = plant.vehicle(0)
            assert st["counters"]["handler_errors"] == 0
            assert st["counters"]["bad_crc"] == 0 and st["counters"]["garbage"] == 0
        finally:
            con.close()
