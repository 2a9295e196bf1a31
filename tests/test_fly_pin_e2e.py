"""Mocap from the wrong sender and ports already taken, end to end with `offboard fly --sitl`
(the app, MAVSDK and the built-in plant in real time over loopback, free ports).

- During a flight a second sender on 127.0.0.2 streams well-formed frames of the mission's
  bodies displaced by a metre: the plant's sender (127.0.0.1) stays pinned, the flight's
  figures (from the plant's true state) match a flight without the intruder, the event is in
  the flight log, the live view and `offboard ctl status` show the pin and the count, and the
  count is the number of datagrams the intruder sent.
- Two senders streaming before arming: exit 3, one line naming both and
  mocap.allowed_sources, nothing armed, the plant stopped.
- Each port `offboard fly` listens on (mocap, control, MAVLink, live view), taken in turn,
  with and without --sitl: exit 2, one line naming the port and the field or flag that sets
  it, no traceback, no plant started, no process left behind.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fly_helpers import (REALTIME_APP, REPO, events, free_udp_ports, mission_yaml, read_topics,
                         udp_request)
from mocap_input.vicon import encode_frame
from suite_deps import need_module

need_module("mavsdk")

pytestmark = pytest.mark.e2e

INTRUDER = "127.0.0.2"
TASKS = """  - kind: takeoff
    height_m: 1.0
    duration_s: 4
  - kind: hold
    name: hold
    duration_s: 9
    swing_control: on
  - kind: land
    duration_s: 4
"""
POKE = "    - {at_s: 5.5, body: load, swing_deg: 12, direction_deg: 0}\n"
# the intruder's world: the vehicle and the load where the mission has them, a metre along x
FAKE_BODIES = [("quad1", (1.0, 0.0, 2.0), (0.0, 0.0, 0.0)),
               ("load", (1.0, 0.0, 1.0), (0.0, 0.0, 0.0))]


def figure(text: str) -> None:
    print(f"FIGURE {text}")


class Flight:
    """A one-vehicle mission on free ports and `offboard fly --sitl` on it."""

    def __init__(self, folder: Path, name: str):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.vehicle_port = free_udp_ports(1)
        self.mocap_port = free_udp_ports(1)
        self.ctl_port = free_udp_ports(1)
        self.mission = folder / f"{name}.yaml"
        self.mission.write_text(mission_yaml(name, 1, TASKS, base_port=self.vehicle_port,
                                             mocap_port=self.mocap_port, disturbances=POKE))
        self.log = folder / f"{name}.mcap"
        self.report = folder / f"{name}.json"
        self.out = folder / f"{name}.out"
        self.err = folder / f"{name}.err"
        self.proc = None

    def command(self, sitl: bool = True, log_level: str = "WARNING", extra=()) -> list[str]:
        return [sys.executable, "-m", "offboard.cli", "fly", str(self.mission),
                *(["--sitl"] if sitl else []), "--log", str(self.log),
                "--report", str(self.report), "--ctl-port", str(self.ctl_port), "--plain",
                "--log-level", log_level, *extra]

    def start(self, **kw) -> "Flight":
        self._files = [open(self.out, "w"), open(self.err, "w")]
        # at real-time priority (root), the plant it starts too, as the suite's other flights:
        # at normal priority one stalled past the watchdog's 200 ms beside the busy suite
        self.proc = subprocess.Popen([*self.command(**kw), *REALTIME_APP], cwd=REPO,
                                     stdin=subprocess.DEVNULL,
                                     stdout=self._files[0], stderr=self._files[1],
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        return self

    def run(self, timeout_s: float = 60.0, **kw) -> subprocess.CompletedProcess:
        return subprocess.run(self.command(**kw), cwd=REPO, capture_output=True, text=True,
                              timeout=timeout_s, stdin=subprocess.DEVNULL)

    def status(self) -> dict | None:
        try:
            return udp_request(self.ctl_port, {"cmd": "status"}, timeout_s=0.6, retries=1)
        except (TimeoutError, OSError):
            return None

    def wait_mission_time(self, t_s: float, timeout_s: float = 60.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            assert self.proc.poll() is None, self.tail()
            st = self.status()
            if st and st.get("loop", {}).get("ticks", 0) > 0 and st["t_s"] >= t_s:
                return
            time.sleep(0.05)
        raise AssertionError(f"mission time {t_s} not reached\n{self.tail()}")

    def wait(self, timeout_s: float = 90.0) -> int:
        code = self.proc.wait(timeout_s)
        for f in self._files:
            f.close()
        return code

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def tail(self) -> str:
        rd = lambda p: p.read_text()[-3000:] if p.exists() else ""  # noqa: E731
        return f"--- stdout\n{rd(self.out)}\n--- stderr\n{rd(self.err)}"


class Intruder(threading.Thread):
    """A second Tracker on 127.0.0.2: well-formed frames of the mission's bodies at 50 Hz."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((INTRUDER, 0))
        self.address = f"{INTRUDER}:{self.sock.getsockname()[1]}"
        self.port = port
        self.sent = 0
        self._halt = threading.Event()

    def run(self) -> None:
        k, t_next = 0, time.monotonic()
        while not self._halt.is_set():
            self.sock.sendto(encode_frame(10_000 + k, FAKE_BODIES), ("127.0.0.1", self.port))
            self.sent += 1
            k += 1
            t_next += 0.02
            time.sleep(max(0.0, t_next - time.monotonic()))

    def stop(self) -> int:
        self._halt.set()
        self.join(5)
        self.sock.close()
        return self.sent


def _rcvbuf_errors() -> int:
    """The kernel's UDP receive-buffer drops, system wide (a datagram the app never saw)."""
    lines = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()
             if ln.startswith("Udp:")]
    return int(lines[1][lines[0].index("RcvbufErrors")])


def _processes_naming(path: Path) -> list[str]:
    """Processes whose command line names `path` (the mission of this test only)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(path) in cmd and int(pid) != os.getpid():
            found.append(f"{pid}: {cmd}")
    return found


def _hold_figures(report_path: Path) -> dict:
    rep = json.loads(report_path.read_text())
    assert rep["source"] == "truth", rep["source"]  # --sitl: the plant's true state
    seg = {s["name"]: s for s in rep["segments"]}["hold"]
    return {"settle_s": seg["swing_settle_s"], "rms_m": seg["load_rms_error_m"],
            "max_m": seg["load_max_error_m"], "swing_deg": seg["max_swing_deg"]}


def _armed_ever(truth_log: Path) -> bool:
    if not truth_log.exists():
        return False
    return any(v["armed"] for _t, m in read_topics(truth_log).get("/truth", [])
               for v in m["vehicles"])


# ------------------------------------------------------------------------------ the intruder
@pytest.mark.timeout(240)
def test_second_sender_during_flight_is_dropped_counted_and_changes_nothing(tmp_path):
    base = Flight(tmp_path / "base", "base").start()
    try:
        assert base.wait() == 0, base.tail()
    finally:
        base.kill()
    ref = _hold_figures(base.report)

    fl = Flight(tmp_path / "intruded", "intruded").start()
    intruder = Intruder(fl.mocap_port)
    try:
        fl.wait_mission_time(1.0)  # climbing with the load
        errs0 = _rcvbuf_errors()
        intruder.start()
        fl.wait_mission_time(13.0)  # through the poke and the hold
        sent = intruder.stop()
        time.sleep(0.3)
        st = fl.status()
        errs = _rcvbuf_errors() - errs0
        ctl = subprocess.run([sys.executable, "-m", "offboard.cli", "ctl", "status", "--port",
                              str(fl.ctl_port)], cwd=REPO, capture_output=True, text=True,
                             timeout=20)
        code = fl.wait()
    finally:
        intruder.stop() if intruder.is_alive() else None
        fl.kill()
    assert code == 0, fl.tail()
    got = _hold_figures(fl.report)

    # the pin and the count, as `offboard ctl status` shows them
    assert ctl.returncode == 0, ctl.stderr
    shown = json.loads(ctl.stdout)["mocap"]
    assert shown["state"] == "pinned" and shown["sender"].startswith("127.0.0.1:"), shown
    mocap = st["mocap"]
    counted = mocap["dropped_by_sender"].get(intruder.address, 0)
    assert mocap["dropped"] == counted, mocap  # nobody else was dropped
    assert 0 <= sent - counted <= errs, (sent, counted, errs)  # every datagram that arrived
    # the events: pinned (the plant's sender) before arming, the intruder once, the total
    evs = events(fl.log)
    kinds = [(e["kind"], e.get("pin")) for e in evs]
    pinned = [e for e in evs if e.get("pin") == "pinned"]
    assert pinned and pinned[0]["senders"] == [shown["sender"]], kinds
    assert kinds.index(("mocap", "pinned")) < kinds.index(("armed", None)), kinds
    dropped = [e for e in evs if e.get("pin") == "dropped"]
    assert len(dropped) == 1 and dropped[0]["senders"] == [intruder.address], dropped
    total = [e for e in evs if e["kind"] == "mocap" and "dropped_by_sender" in e]  # the summary
    assert len(total) == 1 and total[0]["dropped_by_sender"] == {intruder.address: counted}
    # the live view: /health (in the log, as a Foxglove viewer gets it) names the sender and
    # counts; the terminal view's mocap line
    health = [m for _t, m in read_topics(fl.log).get("/health", [])]
    assert health and {h["mocap_sender"] for h in health} == {shown["sender"]}
    assert max(h["mocap_dropped"] for h in health) == counted
    out = fl.out.read_text()
    assert f"{intruder.address}: " in out and "pinned" in out, out[-2000:]

    figure(f"intruder {intruder.address} sent {sent} datagrams (1 m off), {counted} dropped "
           f"and counted ({errs} kernel receive-buffer drops system wide), pinned "
           f"{shown['sender']}; hold without / with the intruder: settle "
           f"{ref['settle_s']} / {got['settle_s']} s, load RMS error {ref['rms_m'] * 100:.2f}"
           f" / {got['rms_m'] * 100:.2f} cm, max {ref['max_m'] * 100:.2f} / "
           f"{got['max_m'] * 100:.2f} cm, peak swing {ref['swing_deg']:.2f} / "
           f"{got['swing_deg']:.2f} deg")
    # unchanged: a used intruder frame would move the estimate a metre; run to run the
    # figures differ by millimetres
    assert abs(got["max_m"] - ref["max_m"]) < 0.05, (ref, got)
    assert abs(got["rms_m"] - ref["rms_m"]) < 0.02, (ref, got)
    assert abs(got["swing_deg"] - ref["swing_deg"]) < 2.0, (ref, got)
    assert got["settle_s"] is not None and ref["settle_s"] is not None
    assert abs(got["settle_s"] - ref["settle_s"]) < 1.0, (ref, got)


@pytest.mark.timeout(120)
def test_two_senders_before_arming_exit_3_nothing_armed(tmp_path):
    fl = Flight(tmp_path, "two")
    intruder = Intruder(fl.mocap_port)
    intruder.start()
    try:
        r = fl.run(timeout_s=90)
    finally:
        intruder.stop()
    assert r.returncode == 3, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("offboard fly")]
    assert len(lines) == 1, r.stderr
    line = lines[0]
    print(f"FIGURE two senders: exit {r.returncode}: {line}")
    assert intruder.address in line and "127.0.0.1:" in line
    assert "mocap.allowed_sources" in line and "not arming" in line
    assert not _armed_ever(Path(str(fl.log) + ".truth.mcap"))
    assert not [e for e in events(fl.log) if e["kind"] == "armed"]
    assert _processes_naming(fl.mission) == []


# ------------------------------------------------------------------------------ busy ports
def _hold(port: int, host: str = "127.0.0.1", reuse: bool = False,
          tcp: bool = False) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM)
    if reuse:  # as MAVSDK binds: a second MAVSDK would share the port without an error
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    if tcp:
        s.listen()
    return s


@pytest.mark.timeout(200)
@pytest.mark.parametrize("which,sitl", [("mocap", True), ("ctl", True), ("mavlink", True),
                                        ("live", True), ("mocap", False), ("ctl", False),
                                        ("mavlink", False), ("live", False)])
def test_port_in_use_exit_2_one_line_no_traceback_nothing_left(tmp_path, which, sitl):
    if which == "live":
        need_module("foxglove")
    fl = Flight(tmp_path, f"busy-{which}")
    live = free_udp_ports(1)
    port, field = {"mocap": (fl.mocap_port, "mocap.port"),
                   "ctl": (fl.ctl_port, "--ctl-port"),
                   "mavlink": (fl.vehicle_port, "vehicles[0].connection"),
                   "live": (live, "--live")}[which]
    holder = _hold(port, reuse=which in ("mavlink", "live"), tcp=which == "live")
    try:
        t0 = time.monotonic()
        r = fl.run(timeout_s=60, sitl=sitl,
                   extra=("--live", f"127.0.0.1:{live}") if which == "live" else ())
        took = time.monotonic() - t0
    finally:
        holder.close()
    print(f"FIGURE busy {which} port ({'--sitl' if sitl else 'no plant'}): exit "
          f"{r.returncode} in {took:.1f} s: {r.stderr.strip()}")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"127.0.0.1:{port}" in lines[0] and field in lines[0]
    assert "already in use" in lines[0] and ": another flight" in lines[0]
    assert r.stdout.strip() == "", r.stdout  # no summary of a flight that never started
    assert not _armed_ever(Path(str(fl.log) + ".truth.mcap"))
    assert _processes_naming(fl.mission) == []
    if which != "live":
        _hold(port).close()  # and the port is free again once the holder is gone
