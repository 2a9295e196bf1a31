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

from sitl_plant.priority import ordinary_priority


class PlantStartError(RuntimeError):
    """`sitl-plant` did not get ready; ``returncode`` is its exit code (None: still running
    when given up on). With 2 it has said why on stderr (e.g. a port in use)."""

    def __init__(self, text: str, returncode: Optional[int]):
        super().__init__(text)
        self.returncode = returncode


PX4_REMOTE_BASE_PORT = 14540  # PX4 SITL instance N sends to 14540 + N


def px4_instance_base(connections) -> int:
    """The PX4 instance of the mission's first vehicle, from its udpin:// port: with --px4 the
    vehicles ARE PX4 instances base..base+n-1, which send to 14540+N, so vehicle i's
    connection must be udpin://HOST:14540+base+i. ValueError (what to write) otherwise."""
    import re

    ports = []
    for i, url in enumerate(connections):
        m = re.match(r"^udpin://[^:/]*:([0-9]{1,5})$", url)
        if not m:
            raise ValueError(f"vehicles[{i}].connection {url!r}: with --px4 each vehicle is a "
                             f"PX4 SITL instance N, which sends to udp 14540+N: write "
                             f"udpin://0.0.0.0:{PX4_REMOTE_BASE_PORT + i}")
        ports.append(int(m.group(1)))
    base = ports[0] - PX4_REMOTE_BASE_PORT
    for i, port in enumerate(ports):
        if not 0 <= base <= 9 or port != PX4_REMOTE_BASE_PORT + base + i:
            raise ValueError(f"vehicles[{i}].connection port {port}: with --px4 the vehicles "
                             f"are PX4 instances 0..9 in order, sending to 14540+N: write "
                             f"udpin://0.0.0.0:{PX4_REMOTE_BASE_PORT + max(0, base) + i}")
    return base


@contextlib.contextmanager
def sitl_plant(mission_path: str, truth_log: Optional[str], extra_args=(),
               px4_dir: Optional[str] = None, px4_workdir: Optional[str] = None):
    """Start `sitl-plant` with the same mission, yield its addresses, stop it afterwards.

    The plant's own sockets take free ports (its control port always; its vehicle ports when
    every connection is udpin://, where the application learns the port from the datagrams),
    so nothing collides with another plant: the ports a flight is told apart by are its own.

    With `px4_dir` the plant is PX4 SITL's simulator (`sitl-plant --px4`): one PX4 instance
    per vehicle, numbered from the mission's connections (`px4_instance_base`), and this
    waits until every PX4 runs in lockstep before yielding.
    """
    import json

    from offboard.mission.loader import load_mission

    try:
        mission = load_mission(mission_path)
        own = ["--local-base-port", "0"] if all(
            v.connection.startswith("udpin://") for v in mission.vehicles) else []
    except Exception:  # noqa: BLE001 - the plant reports a bad mission itself
        mission, own = None, []
    if px4_dir is not None:
        if mission is None:
            raise PlantStartError("--px4: the mission does not load", 2)
        try:
            base = px4_instance_base([v.connection for v in mission.vehicles])
        except ValueError as exc:
            raise PlantStartError(str(exc), 2) from None
        own = ["--px4", px4_dir, "--px4-instance-base", str(base)]
        if os.geteuid() == 0:  # PX4 and the plant ahead of other work: lockstep in real time
            own.append("--realtime")
        if px4_workdir:
            own += ["--px4-workdir", px4_workdir]
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        cmd = [sys.executable, "-m", "sitl_plant.cli", "--mission", mission_path,
               "--ready-file", ready, "--control-port", "0", *own, "--status-interval", "0",
               *extra_args]
        if truth_log:
            cmd += ["--truth-log", truth_log]
        # the plant (and its PX4s) end with this process, even when it is SIGKILLed; it starts
        # at ordinary priority (it raises itself just before its loop)
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=_plant_child)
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
            if px4_dir is not None:
                _wait_px4_lockstep(proc, info["control_port"])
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


def _plant_child() -> None:
    """In the plant's child before exec: it ends with this process, and it starts at ordinary
    priority even when this process runs real-time (`offboard fly --realtime`, SCHED_FIFO 5).
    Inherited, its start-up (0.5 s of imports and set-up, CPU-bound) ran at FIFO 5, which
    shares no CPU among equals: other ground stations at FIFO 5 stalled 110-130 ms while a
    flight beside them started (measured on the PX4 flights next to the suite's others). The
    plant raises itself (`--realtime`, FIFO 10) once set up, just before its loop."""
    _term_with_parent()
    ordinary_priority()


def _term_with_parent() -> None:
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort; the context manager still stops it
        pass


def _wait_px4_lockstep(proc: subprocess.Popen, control_port: int, timeout_s: float = 40.0):
    """Until every PX4 the plant started has answered a simulator step (PX4 is booting)."""
    from sitl_plant.control_port import request

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise PlantStartError(f"sitl-plant --px4 exited with {proc.returncode}",
                                  proc.returncode)
        try:
            st = request({"cmd": "status"}, port=control_port, timeout_s=1.0, retries=1)
            if all(v.get("replies", 0) > 0 for v in st.get("vehicles", [])):
                return
        except TimeoutError:
            pass
        time.sleep(0.2)
    raise PlantStartError(f"PX4 not running in lockstep within {timeout_s:g} s", None)
