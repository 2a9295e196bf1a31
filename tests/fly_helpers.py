"""Support for the flight app's end-to-end tests and benchmark (no tests here).

A `FlyRig` writes a short mission into a folder with free loopback ports, starts `sitl-plant`
with that mission in a child process (its truth log beside it), then `offboard fly` in another
child process (`sys.executable -m offboard.cli fly ...`, its flight log and report beside
them), and gives the test the two control ports, the logs and small waits. Everything talks to
127.0.0.1 only: the vehicles' MAVSDK URLs are udpin://127.0.0.1:P+i, mocap goes to
127.0.0.1:M, both control ports are bound to loopback.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# As root (CI, this machine), the flight and the plant run as a lab would run them on a shared
# PC: the plant with --realtime (SCHED_FIFO 10) and the app with --realtime (SCHED_FIFO 5). The
# suite runs CPU-bound tests and PX4 SITL (at real-time priority) beside these flights; a starved
# app misses its 100 ms mocap staleness limit ("load not seen by mocap", seen at load 9-12),
# which is not what these tests test. The app's own flag, not `chrt -f 5` in front of it: the
# flag raises it after its imports and the mission's gain design, half a second of CPU that at
# SCHED_FIFO 5 held another flight's loop, at the same priority, 617 ms (its watchdog landed it;
# FIFO does not share a CPU among equals, and PX4's threads held the other). Unprivileged: as
# they are.
_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("chrt") is not None
REALTIME_APP = ["--realtime"] if _ROOT else []
REALTIME_PLANT = ["--realtime"] if _ROOT else []


# ports: the plant tests' helper (one implementation)
from test_plant_e2e_helpers import free_udp_ports  # noqa: E402


# ------------------------------------------------------------------------------ missions
def mission_yaml(name: str, n: int, tasks: str, *, base_port: int, mocap_port: int,
                 disturbances: str = "", control: str = "", extra: str = "",
                 seed: int = 1, vehicle_extra: str = "") -> str:
    """A mission for n vehicles (q1..qn, bodies quad1..quadn) on the paper's hardware, vehicle i
    on udpin://127.0.0.1:base_port+i, mocap on 127.0.0.1:mocap_port. `tasks`: the YAML list
    items (indented 2), `disturbances`: the sim.disturbances items, `control`: the control:
    mapping's lines (indented 2)."""
    veh = "".join(
        f"  - name: q{i + 1}\n"
        f"    mocap_body: quad{i + 1}\n"
        f"    connection: udpin://127.0.0.1:{base_port + i}\n"
        f"    mass_kg: 0.5\n"
        f"    hover_thrust: 0.5\n{vehicle_extra}" for i in range(n))
    cables = ", ".join(["1.0"] * n)
    formation = "  formation_half_angle_deg: 30\n  formation_axis_deg: 0\n" if n > 1 else ""
    text = (f"name: {name}\n"
            f"vehicles:\n{veh}"
            f"load:\n  mocap_body: load\n  mass_kg: 0.022\n  cable_lengths_m: [{cables}]\n"
            f"{formation}"
            f"mocap:\n  source: vicon\n  host: 127.0.0.1\n  port: {mocap_port}\n"
            + (f"control:\n{control}" if control else "")
            + f"tasks:\n{tasks}"
            + f"sim:\n  seed: {seed}\n"
            + (f"  disturbances:\n{disturbances}" if disturbances else "")
            + extra)
    return text


def takeoff_hold_land(hold_s: float, swing_control: str, *, takeoff_s: float = 3.0,
                      land_s: float = 3.0) -> str:
    """`mission_yaml`'s tasks for a take-off to 1 m, a hold named "hold", a landing."""
    return (f"  - kind: takeoff\n    height_m: 1.0\n    duration_s: {takeoff_s:g}\n"
            f"  - kind: hold\n    name: hold\n    duration_s: {hold_s:g}\n"
            f"    swing_control: {swing_control}\n"
            f"  - kind: land\n    duration_s: {land_s:g}\n")


# ------------------------------------------------------------------------------ processes
def _terminate(proc: Optional[subprocess.Popen], sig: int = signal.SIGINT,
               timeout_s: float = 15.0) -> Optional[int]:
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def udp_request(port: int, req: dict, timeout_s: float = 2.0, retries: int = 0) -> dict:
    """One JSON request datagram to a loopback control port, its JSON answer."""
    raw = json.dumps(req).encode()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s / (retries + 1))
        for _ in range(retries + 1):
            s.sendto(raw, ("127.0.0.1", port))
            try:
                data, _ = s.recvfrom(65535)
                return json.loads(data)
            except (socket.timeout, ConnectionRefusedError):
                continue
    raise TimeoutError(f"no answer on udp 127.0.0.1:{port} to {req.get('cmd')!r}")


class FlyRig:
    """A mission, a `sitl-plant` and an `offboard fly` on free loopback ports in `folder`.

    rig = FlyRig(folder, n, tasks_yaml, disturbances=...).start_plant().start_fly()
    rig.app({"cmd": "swing", "on": True}); rig.plant({"cmd": "truth"}); rig.wait_exit()
    """

    def __init__(self, folder: Path, n: int, tasks: str, *, disturbances: str = "",
                 control: str = "", name: str = "e2e", plant_args: tuple = (),
                 fly_args: tuple = (), env: Optional[dict] = None, seed: int = 1,
                 vehicle_extra: str = ""):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.n = n
        self.base_port = free_udp_ports(n)
        self.mocap_port = free_udp_ports(1)
        self.ctl_port = free_udp_ports(1)
        self.mission_path = self.folder / f"{name}.yaml"
        self.mission_path.write_text(mission_yaml(
            name, n, tasks, base_port=self.base_port, mocap_port=self.mocap_port,
            disturbances=disturbances, control=control, seed=seed,
            vehicle_extra=vehicle_extra))
        self.log_path = self.folder / f"{name}.mcap"
        self.report_path = self.folder / f"{name}.json"
        self.truth_path = self.folder / f"{name}.truth.mcap"
        self.plant_err = self.folder / f"{name}.plant.log"
        self.fly_out = self.folder / f"{name}.fly.out"
        self.fly_err = self.folder / f"{name}.fly.log"
        self.plant_args = tuple(plant_args)
        self.fly_args = tuple(fly_args)
        self.env = dict(os.environ, OFFBOARD_TEST_HOOKS="1", PYTHONUNBUFFERED="1",
                        **(env or {}))
        self.plant_proc: Optional[subprocess.Popen] = None
        self.fly_proc: Optional[subprocess.Popen] = None
        self.plant_port: Optional[int] = None
        self.plant_addresses: dict = {}  # the plant's --ready-file: vehicles, control, mocap
        self.fly_started_mono = 0.0
        self.exit_code: Optional[int] = None
        self.app_t0_mono: Optional[float] = None    # the app's mission time 0, monotonic
        self.plant_t0_mono: Optional[float] = None  # the plant's time 0, monotonic
        self._files: list = []

    # -------------------------------------------------------------- start
    def start_plant(self, timeout_s: float = 20.0) -> "FlyRig":
        ready = self.folder / f"{self.mission_path.stem}.plant-ready.json"
        ready.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "sitl_plant.cli", "--mission", str(self.mission_path),
               "--local-base-port", "0", "--control-port", "0", "--ready-file", str(ready),
               "--truth-log", str(self.truth_path), "--status-interval", "5",
               *REALTIME_PLANT, *self.plant_args]
        err = open(self.plant_err, "w")
        self._files.append(err)
        self.plant_proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL,
                                           stdout=subprocess.DEVNULL, stderr=err, env=self.env)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.plant_proc.poll() is not None:
                raise RuntimeError(f"sitl-plant exited with {self.plant_proc.returncode}:\n"
                                   + self.plant_err.read_text())
            if ready.exists():
                try:
                    self.plant_addresses = json.loads(ready.read_text())
                    self.plant_port = self.plant_addresses["control_port"]
                    return self
                except ValueError:
                    pass
            time.sleep(0.02)
        raise TimeoutError("sitl-plant not ready:\n" + self.plant_err.read_text())

    def fly_command(self, mission: Optional[Path] = None) -> list[str]:
        return [sys.executable, "-m", "offboard.cli", "fly", str(mission or self.mission_path),
                *REALTIME_APP,
                "--log", str(self.log_path), "--report", str(self.report_path),
                "--ctl-port", str(self.ctl_port), "--plain", "--log-level", "INFO",
                *self.fly_args]

    def start_fly(self, mission: Optional[Path] = None, wait_flying: bool = True,
                  timeout_s: float = 40.0) -> "FlyRig":
        out, err = open(self.fly_out, "w"), open(self.fly_err, "w")
        self._files += [out, err]
        self.fly_started_mono = time.monotonic()
        self.fly_proc = subprocess.Popen(self.fly_command(mission), cwd=REPO,
                                         stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                         env=self.env)
        if wait_flying:
            self.wait_mission_time(0.0, timeout_s=timeout_s)
            self.sync_clocks()
        return self

    def sync_clocks(self) -> None:
        """Both children count from a time.monotonic() instant of their own (CLOCK_MONOTONIC is
        one clock for every process here): find both, to put events of the two logs and the
        test's own actions on one time line (to well under a millisecond on loopback)."""
        def t0(ask) -> float:
            best = None
            for _ in range(5):
                a = time.monotonic()
                t = ask()
                b = time.monotonic()
                if best is None or b - a < best[0]:
                    best = (b - a, 0.5 * (a + b) - t)
            return best[1]
        self.app_t0_mono = t0(lambda: self.app({"cmd": "status"})["t_s"])
        self.plant_t0_mono = t0(lambda: self.plant({"cmd": "ping"})["t_s"])

    def plant_to_mission(self, plant_t_s: float) -> float:
        """A plant time as the app's mission time, through the plant's time 0 found at start
        (off by any time the plant dropped after a stall since: prefer `mission_time_of`)."""
        return self.plant_t0_mono + plant_t_s - self.app_t0_mono

    def mission_time_of(self, rec: dict) -> float:
        """The app's mission time of a plant reply or a truth-log event: its mono_s (the
        instant on CLOCK_MONOTONIC) when it has one, else its plant time t_s."""
        if rec.get("mono_s") is not None:
            return float(rec["mono_s"]) - self.app_t0_mono
        return self.plant_to_mission(rec["t_s"])

    def truth_mission_t(self, ts: "TruthSeries") -> np.ndarray:
        """The app's mission time of each row of the plant's truth log."""
        if np.isfinite(ts.mono_s).all():
            return ts.mono_s - self.app_t0_mono
        return np.array([self.plant_to_mission(t) for t in ts.t_s])

    def mono_to_mission(self, mono_s: float) -> float:
        return mono_s - self.app_t0_mono

    # -------------------------------------------------------------- talk
    def plant(self, req: dict, timeout_s: float = 2.0) -> dict:
        idem = req.get("cmd") in ("ping", "truth", "status")
        return udp_request(self.plant_port, req, timeout_s, retries=2 if idem else 0)

    def app(self, req: dict, timeout_s: float = 2.0) -> dict:
        return udp_request(self.ctl_port, req, timeout_s, retries=2 if req.get("cmd") ==
                           "status" else 0)

    def mission_time(self) -> Optional[float]:
        """The app's mission time (None before its control loop runs, or it is gone)."""
        try:
            st = self.app({"cmd": "status"}, timeout_s=0.6)
        except (TimeoutError, OSError):
            return None
        return st.get("t_s") if st.get("loop", {}).get("ticks", 0) > 0 else None

    def wait_mission_time(self, t_s: float, timeout_s: float = 60.0) -> float:
        """Block until the app's mission time reaches t_s; returns it."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.fly_proc is not None and self.fly_proc.poll() is not None:
                raise AssertionError(f"offboard fly exited ({self.fly_proc.returncode}) before "
                                     f"mission time {t_s}:\n{self.tail()}")
            t = self.mission_time()
            if t is not None and t >= t_s:
                return t
            if t is not None and t_s - t > 0.3:
                time.sleep(min(0.2, t_s - t - 0.2))
            else:
                time.sleep(0.005)
        raise AssertionError(f"mission time {t_s} not reached in {timeout_s} s:\n{self.tail()}")

    def wait_exit(self, timeout_s: float = 90.0) -> int:
        try:
            self.exit_code = self.fly_proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"offboard fly still running after {timeout_s} s:\n"
                                 + self.tail())
        for f in self._files:
            f.flush()
        return self.exit_code

    def signal_fly(self, sig: int) -> None:
        self.fly_proc.send_signal(sig)

    def truth(self) -> dict:
        return self.plant({"cmd": "truth"})

    def tail(self, n: int = 4000) -> str:
        def rd(p):
            try:
                return p.read_text()[-n:]
            except OSError:
                return ""
        return (f"---- offboard fly stdout ----\n{rd(self.fly_out)}\n"
                f"---- offboard fly stderr ----\n{rd(self.fly_err)}\n"
                f"---- sitl-plant stderr ----\n{rd(self.plant_err)}")

    # -------------------------------------------------------------- stop
    def stop_plant(self) -> Optional[int]:
        """Stop the plant (SIGINT) so its truth log is whole: while it runs, the file holds only
        the chunks flushed so far (one a second), and a landing in the last second is not in
        it yet (test_fly_e2e's partner test, 2 of 3 suite runs: "vehicle 1 never back on the
        ground" with the landing 0.7 s before the end)."""
        return _terminate(self.plant_proc, signal.SIGINT, 15)

    def stop(self) -> None:
        if self.fly_proc is not None and self.fly_proc.poll() is None:
            _terminate(self.fly_proc, signal.SIGKILL, 5)
        _terminate(self.plant_proc, signal.SIGINT, 15)
        for f in self._files:
            with _suppress():
                f.close()

    def __enter__(self) -> "FlyRig":
        return self

    def __exit__(self, exc_type, *_exc) -> None:
        self.stop()
        if exc_type is not None:
            sys.stderr.write(self.tail(6000) + "\n")


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return True


# ------------------------------------------------------------------------------ logs
def read_topics(path: Path) -> dict[str, list[tuple[float, dict]]]:
    from offboard.analysis.flightlog import read_log

    out: dict[str, list] = {}
    for topic, t, msg in read_log(str(path)):
        out.setdefault(topic, []).append((t, msg))
    return out


def events(path: Path, kind: Optional[str] = None) -> list[dict]:
    evs = [m for _t, m in read_topics(path).get("/event", [])]
    return [e for e in evs if kind is None or e.get("kind") == kind]


@dataclass
class TruthSeries:
    """The plant's /truth log as arrays: plant time, mission time, load, vehicles, tensions,
    per-vehicle armed/mode/on_ground."""

    t_s: np.ndarray
    mission_t_s: np.ndarray  # nan before the mission clock started
    load_m: np.ndarray       # (T, 3)
    vehicle_m: np.ndarray    # (N, T, 3)
    tension_n: np.ndarray    # (N, T)
    armed: np.ndarray        # (N, T) bool
    on_ground: np.ndarray    # (N, T) bool
    modes: list              # T lists of N mode names
    events: list             # the plant's /event messages
    mono_s: np.ndarray       # each row's instant on CLOCK_MONOTONIC (nan if not logged)

    def at_mission(self, t_s: float) -> int:
        return int(np.nanargmin(np.abs(self.mission_t_s - t_s)))


def truth_series(path: Path) -> TruthSeries:
    topics = read_topics(path)
    rows = [m for _t, m in topics.get("/truth", [])]
    ts = np.array([t for t, _m in topics.get("/truth", [])], float)
    mt = np.array([np.nan if m.get("mission_t_s") is None else m["mission_t_s"] for m in rows])
    load = np.array([m["load_m"] for m in rows], float)
    veh = np.array([[v["p_m"] for v in m["vehicles"]] for m in rows], float).transpose(1, 0, 2)
    ten = np.array([m["tension_n"] for m in rows], float).T
    armed = np.array([[bool(v["armed"]) for v in m["vehicles"]] for m in rows]).T
    ground = np.array([[bool(v["on_ground"]) for v in m["vehicles"]] for m in rows]).T
    modes = [[v["mode"] for v in m["vehicles"]] for m in rows]
    mono = np.array([np.nan if m.get("mono_s") is None else m["mono_s"] for m in rows], float)
    return TruthSeries(ts, mt, load, veh, ten, armed, ground, modes,
                       [m for _t, m in topics.get("/event", [])], mono)


def swing_deg(load_m: np.ndarray, vehicle_m: np.ndarray, rho_ref_m: np.ndarray) -> np.ndarray:
    """Largest angle over cables between the cable (load - vehicle) and its reference, deg."""
    from offboard.analysis.metrics import swing_angle_deg

    return swing_angle_deg(load_m[None, :, :] - vehicle_m, rho_ref_m)


def settle_after(t_s: np.ndarray, swing: np.ndarray, t_from: float, t_to: float,
                 threshold_deg: float = 1.0) -> Optional[float]:
    from offboard.analysis.metrics import settle_time_s

    return settle_time_s(t_s, swing, t_from, t_to, threshold_deg)


def wait_until(pred: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


def fmt(x: Optional[float], spec: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)
