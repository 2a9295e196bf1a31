"""`offboard fly --sitl`: the built-in MAVLink plant (`sitl-plant`) as a child process with the
flight's own mission (edge)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import Optional


class PlantStartError(RuntimeError):
    """`sitl-plant` did not get ready; ``returncode`` is its exit code (None: still running
    when given up on). With 2 it has said why on stderr (e.g. a port in use)."""

    def __init__(self, text: str, returncode: Optional[int]):
        super().__init__(text)
        self.returncode = returncode


@contextlib.contextmanager
def sitl_plant(mission_path: str, truth_log: Optional[str], extra_args=()):
    """Start `sitl-plant` with the same mission, yield its addresses, stop it afterwards
(then the yielded dict's "returncode" is the plant's exit code).

    The plant's own sockets take free ports (its control port always; its vehicle ports when
    every connection is udpin://, where the application learns the port from the datagrams),
    so nothing collides with another plant: the ports a flight is told apart by are its own.
    """
    import json

    from offboard.mission.loader import load_mission

    try:
        mission = load_mission(mission_path)
        own = ["--local-base-port", "0"] if all(
            v.connection.startswith("udpin://") for v in mission.vehicles) else []
    except Exception:  # noqa: BLE001 - the plant reports a bad mission itself
        own = []
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        cmd = [sys.executable, "-m", "sitl_plant.cli", "--mission", mission_path,
               "--ready-file", ready, "--control-port", "0", *own, "--status-interval", "0",
               *extra_args]
        if truth_log:
            cmd += ["--truth-log", truth_log]
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
        info = None
        try:
            deadline = time.monotonic() + 20.0
            while not os.path.exists(ready):
                if proc.poll() is not None:
                    raise PlantStartError(f"sitl-plant exited with {proc.returncode}",
                                          proc.returncode)
                if time.monotonic() > deadline:
                    raise PlantStartError("sitl-plant did not get ready within 20 s", None)
                time.sleep(0.05)
            time.sleep(0.05)
            with open(ready) as f:
                info = json.load(f)
            yield info
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if info is not None:  # the plant's exit code: 5 = its truth log stopped
                info["returncode"] = proc.returncode
