"""Support for the plant's end-to-end tests (no tests here): a `sitl-plant` child process on
free loopback ports, and small waits. Everything talks to 127.0.0.1 only."""

from __future__ import annotations

import json
import logging
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Optional

from sitl_plant.control_port import request

REPO = Path(__file__).resolve().parents[1]
log = logging.getLogger("plant_e2e")
_rng = random.Random(os.getpid() ^ int(time.time()))


def _ephemeral_low(default: int = 32768) -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return default


def port_range() -> tuple[int, int]:
    """[lo, hi) this test process picks its ports from: below the kernel's ephemeral range
    (where every socket bound to port 0, a test's or MAVSDK's, takes its port: a port checked
    free could be taken before the flight binds it), and a share of that of its own per xdist
    worker (two workers never pick the same port). Seen before this: a flight that found its
    vehicle port taken a second after the pick (a clean-clone run, test_fly_linkloss_e2e)."""
    lo, hi = 20000, _ephemeral_low()
    if hi - lo < 2000:           # an unusual kernel setting: the old wide range
        lo, hi = 20000, 60000
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    k = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0
    span = (hi - lo) // max(1, count)
    return lo + (k % max(1, count)) * span, lo + (k % max(1, count) + 1) * span


# ports this process has handed out: a port is checked free by binding and closing it, so two
# picks for the same rig (its vehicles, its mocap, its control port) could return the same
# port, and the flight then found its own port in use (seen: "udp 127.0.0.1:26001 (vehicle
# q1's MAVLink link ...) is already in use", a clean-clone run, test_fly_live_e2e)
_handed: set[int] = set()


def free_udp_ports(n: int, tries: int = 200) -> int:
    """Base of n consecutive UDP ports free on 127.0.0.1 right now (random start inside this
    worker's `port_range`, so tests in any order and parallel workers do not collide), none
    of them handed out before by this process."""
    lo, hi = port_range()
    if len(_handed) > (hi - lo) // 2:   # a long session: start over (older rigs are gone)
        _handed.clear()
    for _ in range(tries):
        base = _rng.randrange(lo, hi - n)
        if any(base + k in _handed for k in range(n)):
            continue
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            _handed.update(range(base, base + n))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of UDP ports")


def sitl_plant_command() -> list[str]:
    """The installed console script if there is one beside this interpreter, else -m."""
    script = Path(sys.executable).with_name("sitl-plant")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sitl_plant.cli"]


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far: what its start-up costs, which
    a busy machine's other processes do not inflate as they do the wall time."""
    import psutil

    try:
        t = psutil.Process(pid).cpu_times()
        return t.user + t.system
    except psutil.Error:
        return float("nan")


class PlantProcess:
    """`sitl-plant` in a child process. Vehicle i sends to 127.0.0.1:remote_base + i (where
    the test's client listens); its own socket, the control port and mocap use free ports."""

    def __init__(self, n: int = 1, args: tuple = (), tmp_dir: Optional[Path] = None,
                 mocap_port: Optional[int] = None, remote_base: Optional[int] = None,
                 vehicles_arg: bool = True):
        self.n = n
        ports_given = remote_base is not None
        self.remote_base = remote_base if ports_given else free_udp_ports(n)
        self.control_port = free_udp_ports(1)
        self.mocap_port = mocap_port if mocap_port is not None else free_udp_ports(1)
        self.tmp = Path(tmp_dir) if tmp_dir else Path("/tmp")
        self.ready_file = self.tmp / f"plant-ready-{self.control_port}.json"
        self.stderr_path = self.tmp / f"plant-{self.control_port}.log"
        self.cmd = sitl_plant_command() + (["--vehicles", str(n)] if vehicles_arg else []) + (
            [] if ports_given else ["--remote-base-port", str(self.remote_base)]) + [
            "--local-base-port", "0", "--control-port", str(self.control_port),
            "--mocap-port", str(self.mocap_port), "--ready-file", str(self.ready_file),
            "--status-interval", "5", *args]
        self.proc: Optional[subprocess.Popen] = None
        self.addresses: dict = {}
        self.started_s = 0.0
        self.started_cpu_s = 0.0

    def url(self, i: int) -> str:
        """The MAVSDK URL for vehicle i, as for PX4 SITL (bound to loopback in tests)."""
        return f"udpin://127.0.0.1:{self.remote_base + i}"

    def start(self, timeout_s: float = 15.0) -> "PlantProcess":
        self.ready_file.unlink(missing_ok=True)
        self._err = open(self.stderr_path, "w")
        t0 = time.monotonic()
        self.proc = subprocess.Popen(self.cmd, cwd=REPO, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=self._err)
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                raise RuntimeError(f"sitl-plant exited with {self.proc.returncode}:\n"
                                   + self.stderr())
            if self.ready_file.exists():
                try:
                    self.addresses = json.loads(self.ready_file.read_text())
                    break
                except ValueError:
                    pass
            time.sleep(0.01)
        else:
            self.stop()
            raise TimeoutError(f"sitl-plant not ready after {timeout_s} s:\n" + self.stderr())
        self.started_s = time.monotonic() - t0
        self.started_cpu_s = _cpu_s(self.proc.pid)
        return self

    def ctl(self, cmd: str, timeout_s: float = 3.0, **kw) -> dict:
        idem = cmd in ("ping", "truth", "status")
        return request({"cmd": cmd, **kw}, port=self.control_port, timeout_s=timeout_s,
                       retries=2 if idem else 0)

    def vehicle(self, i: int) -> dict:
        return self.ctl("status")["vehicles"][i]

    def stderr(self) -> str:
        try:
            return self.stderr_path.read_text()
        except OSError:
            return ""

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> Optional[int]:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._err.close()
        self.ready_file.unlink(missing_ok=True)
        return self.proc.returncode

    def __enter__(self) -> "PlantProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if exc[0] is not None:
            sys.stderr.write("---- sitl-plant stderr ----\n" + self.stderr()[-6000:])


def wait_until(pred: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


def route_mavsdk_log() -> None:
    """MAVSDK prints to stdout in colour by default; send it to logging instead."""
    import mavsdk.logging as mlog

    def on_log(level, message, file, line):
        log.debug("mavsdk %s: %s", level.name, message)
        return True

    mlog.log_subscribe(on_log)
