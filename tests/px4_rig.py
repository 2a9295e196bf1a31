"""Support for the PX4-in-the-loop tests: start `sitl-plant --px4` in a child process (no tests).

`Px4Plant` picks a PX4 instance base whose ports (tcp 4560+N, udp 14540+N and 14580+N) are
free right now, starts the plant with it (--realtime when root: this machine is busy), waits
for its ready file and, on exit, stops it
with SIGINT (the plant stops its PX4s) and checks that no PX4 it started is left running.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[1]


def _free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_instance_base(n: int, rng: Optional[random.Random] = None) -> int:
    """An instance base b (b + n - 1 <= 9) whose PX4 ports are free; 1.. first (0 is the
    shipped missions' 14540)."""
    bases = list(range(1, 11 - n))
    (rng or random.Random()).shuffle(bases)
    for b in bases + [0]:
        if all(_free(socket.SOCK_STREAM, 4560 + b + i) and _free(socket.SOCK_DGRAM, 14540 + b + i)
               and _free(socket.SOCK_DGRAM, 14580 + b + i) for i in range(n)):
            return b
    raise RuntimeError(f"no PX4 instance base with {n} free port blocks")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purpose
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False


# The app's mocap staleness limit in these flights (the schema's default is 0.1 s). The
# plant's mocap stream runs on the lockstep clock PX4 sets; a PX4 starved on this busy 2-core
# machine holds that clock back (steps up to 137 and 145 ms late in two of six full runs), and
# the app, on the wall clock, took the gap for a lost vehicle or load and landed. A lab's
# mocap runs on the wall clock; the failsafe is not what these flights test (a 3 s
# occlusion is, and still fires).
PX4_MOCAP_STALE_S = 0.3


def px4_mission(src: Path, dst: Path, base: int, mocap_port: int, *, tasks=None,
                disturbances=None, control=None, mocap=None) -> Path:
    """A copy of mission `src` for PX4 in the loop: vehicle i is PX4 instance base+i
    (udpin://127.0.0.1:14540+base+i), its vehicles as the mission declares them (the plant
    sizes PX4's iris for each: px4_airframe.Airframe.for_vehicle), mocap on
    127.0.0.1:mocap_port; `tasks`,
    `disturbances` (sim), `control` (merged) and `mocap` (whole, e.g. a NatNet one: then
    mocap_port is not used) replace the mission's where given."""
    import yaml

    m = yaml.safe_load(Path(src).read_text())
    for i, v in enumerate(m["vehicles"]):
        v["connection"] = f"udpin://127.0.0.1:{14540 + base + i}"
    if mocap is not None:
        m["mocap"] = mocap
    else:
        m["mocap"].update(host="127.0.0.1", port=mocap_port)
    m["mocap"].setdefault("stale_after_s", PX4_MOCAP_STALE_S)
    if tasks is not None:
        m["tasks"] = tasks
    if disturbances is not None:
        m.setdefault("sim", {})["disturbances"] = disturbances
    if control:
        m.setdefault("control", {}).update(control)
    dst = Path(dst)
    dst.write_text(yaml.safe_dump(m, sort_keys=False))
    return dst


class Px4Plant:
    def __init__(self, folder: Path, px4_dir: Path, n: int = 1, mission: Optional[Path] = None,
                 extra: tuple = (), truth_rate_hz: float = 100.0, base: Optional[int] = None):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.n = n
        self.base = free_instance_base(n) if base is None else base
        self.truth_log = self.folder / "truth.mcap"
        self.ready_file = self.folder / "ready.json"
        self.stderr_path = self.folder / "plant.stderr"
        src = ["--mission", str(mission)] if mission else ["--vehicles", str(n)]
        self.cmd = [sys.executable, "-m", "sitl_plant.cli", *src, "--px4", str(px4_dir),
                    "--px4-instance-base", str(self.base), "--control-port", "0",
                    "--ready-file", str(self.ready_file), "--truth-log", str(self.truth_log),
                    "--truth-rate", str(truth_rate_hz), "--status-interval", "5",
                    *(("--realtime",) if os.geteuid() == 0 else ()), *extra]
        self.proc: Optional[subprocess.Popen] = None
        self.addresses: dict = {}
        self.px4_pids: list[int] = []

    def start(self, timeout_s: float = 20.0) -> "Px4Plant":
        env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self._err = open(self.stderr_path, "w")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stderr=self._err,
                                     stdout=subprocess.DEVNULL, env=env, cwd=REPO)
        deadline = time.monotonic() + timeout_s
        while not self.ready_file.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"sitl-plant --px4 not ready (rc {self.proc.poll()}):\n"
                                   + self.tail())
            time.sleep(0.05)
        self.addresses = json.loads(self.ready_file.read_text())
        return self

    @property
    def control_port(self) -> int:
        return self.addresses["control_port"]

    def status(self) -> dict:
        from sitl_plant.control_port import request

        st = request({"cmd": "status"}, port=self.control_port, timeout_s=2.0, retries=2)
        self.px4_pids = sorted(set(self.px4_pids) | {v["px4_pid"] for v in st["vehicles"]
                                                       if v["px4_pid"]})
        return st

    def wait_connected(self, timeout_s: float = 30.0) -> dict:
        """Until the plant steps every PX4 in lockstep (each has answered a step)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                st = self.status()
                if all(v["replies"] > 0 for v in st["vehicles"]):
                    return st
            except (TimeoutError, KeyError):
                pass
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError("PX4 not in lockstep:\n" + self.tail())

    def tail(self, n: int = 3000) -> str:
        try:
            return self.stderr_path.read_text()[-n:]
        except OSError:
            return ""

    def stop(self, timeout_s: float = 20.0) -> Optional[int]:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._err.close()
        return self.proc.returncode

    def leftover_px4(self) -> list[int]:
        return [p for p in self.px4_pids if _pid_alive(p)]

    def __enter__(self) -> "Px4Plant":
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.stop()
