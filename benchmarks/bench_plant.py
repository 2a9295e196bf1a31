"""CPU and real-time slip of `sitl-plant` for 1, 2, 4 and 8 vehicles under a flight's load.

Usage: python benchmarks/bench_plant.py [--seconds 30] [--vehicles 1,2,4,8]

Each case starts `sitl-plant --vehicles N --start hovering` in a child process on free loopback
ports (vehicles armed in the air, held by the plant's navigator with the load hanging, so the
physics, the navigator, telemetry and the mocap stream all run). This process plays N ground
stations: per vehicle SET_ATTITUDE_TARGET and VISION_POSITION_ESTIMATE at 50 Hz each and a
heartbeat at 1 Hz, as the flight application sends them, and drains the telemetry. After a
warm-up the slip statistics are reset; after `--seconds` the plant's CPU (from /proc, user +
system) and its tick lateness are read. Then 200 setpoint probes measure send -> plant
receive latency (both ends on CLOCK_MONOTONIC).

Target (issue): 4 vehicles under half a core with a p99 slip under 1 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sitl_plant.control_port import request  # noqa: E402

_CLK_TCK = os.sysconf("SC_CLK_TCK")


def _free_port_block(n: int) -> int:
    import random

    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 60000 - n)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free ports")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime + stime


class Client:
    """One vehicle's ground station: its own socket where the vehicle sends (udpin-like)."""

    def __init__(self, port: int, sysid_target: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, 245, 190)
        self.target = sysid_target
        self.dest = None
        self.rx = 0

    def pack(self, msg) -> bytes:
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return b

    def drain(self) -> None:
        while True:
            try:
                _, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.dest = addr
            self.rx += 1

    def send(self, msg) -> None:
        if self.dest is not None:
            self.sock.sendto(self.pack(msg), self.dest)

    def setpoint(self, stamp_ms: int, thrust: float = 0.52):
        return mavlink.MAVLink_set_attitude_target_message(
            stamp_ms, self.target, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)

    def vision(self, t_us: int):
        return mavlink.MAVLink_vision_position_estimate_message(
            t_us, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0, [float("nan")] + [0.0] * 20)


def run_case(n: int, seconds: float, warmup_s: float = 3.0, realtime: bool = False) -> dict:
    base = _free_port_block(n)
    ctl_port = _free_port_block(1)
    mocap_port = _free_port_block(1)
    cmd = [sys.executable, "-m", "sitl_plant.cli", "--vehicles", str(n), "--start", "hovering",
           "--remote-base-port", str(base), "--local-base-port", "0",
           "--control-port", str(ctl_port), "--mocap-port", str(mocap_port),
           "--status-interval", "0", "--log-level", "WARNING"] + (
               ["--realtime"] if realtime else [])
    clients = [Client(base + i, i + 1) for i in range(n)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end:
            try:
                request({"cmd": "ping"}, port=ctl_port, timeout_s=0.2)
                break
            except (TimeoutError, OSError):
                time.sleep(0.05)
        period = 0.02  # 50 Hz
        start = time.monotonic()
        next_t = start
        next_hb = start
        k = 0
        phase = "warmup"
        cpu0 = wall0 = None
        while True:
            now = time.monotonic()
            for c in clients:
                c.drain()
            if now >= next_t:
                next_t += period
                k += 1
                for c in clients:
                    c.send(c.setpoint(k))
                    c.send(c.vision(int(now * 1e6)))
                if now >= next_hb:
                    next_hb += 1.0
                    for c in clients:
                        c.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            if phase == "warmup" and now - start >= warmup_s:
                request({"cmd": "status", "reset_slip": True}, port=ctl_port, timeout_s=2.0)
                cpu0, wall0 = _cpu_s(proc.pid), time.monotonic()
                phase = "measure"
            elif phase == "measure" and now - wall0 >= seconds:
                cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
                st = request({"cmd": "status"}, port=ctl_port, timeout_s=2.0)
                break
            time.sleep(max(0.0, min(next_t, next_hb) - time.monotonic()))
        # latency probes on vehicle 1: send with a unique stamp, read when the plant got it
        lat = []
        c = clients[0]
        for j in range(200):
            stamp = 10_000_000 + j
            t_send = time.monotonic()
            c.send(c.setpoint(stamp))
            time.sleep(0.01)
            v = request({"cmd": "status"}, port=ctl_port, timeout_s=2.0)["vehicles"][0]
            if v["last_setpoint_stamp_ms"] == stamp and v["last_setpoint_rx_monotonic_s"]:
                lat.append(v["last_setpoint_rx_monotonic_s"] - t_send)
            for cc in clients:
                cc.drain()
        request({"cmd": "stop"}, port=ctl_port, timeout_s=2.0)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        for c in clients:
            c.sock.close()
    vehicles = st["vehicles"]
    lat.sort()
    return {
        "vehicles": n,
        "cpu_core_fraction": (cpu1 - cpu0) / (wall1 - wall0),
        "slip": st["slip"],
        "dropped_s": st["dropped_s"],
        "setpoints_per_s": sum(v["counters"]["setpoints"] for v in vehicles) / (wall1 - start),
        "vision_ok": sum(v["counters"]["vision_ok"] for v in vehicles),
        "telemetry_rx_per_vehicle_s": sum(c.rx for c in clients) / n / (wall1 - start),
        "airborne": all(not v["landed"] for v in vehicles),
        "latency_ms": {"n": len(lat),
                       "p50": 1e3 * lat[len(lat) // 2] if lat else None,
                       "p99": 1e3 * lat[int(0.99 * (len(lat) - 1))] if lat else None,
                       "max": 1e3 * lat[-1] if lat else None},
        "mean_latency_ms": 1e3 * statistics.mean(lat) if lat else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="measured seconds per case")
    ap.add_argument("--vehicles", default="1,2,4,8", help="cases, comma-separated")
    ap.add_argument("--json", action="store_true", help="print JSON lines as well")
    ap.add_argument("--realtime", action="store_true",
                    help="run the plant with --realtime (SCHED_FIFO; needs root)")
    args = ap.parse_args()
    print(f"sitl-plant{' --realtime' if args.realtime else ''}, {args.seconds:g} s per case, "
          f"clients: setpoints + vision 50 Hz/vehicle, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'vehicles':>8} {'cpu core':>9} {'slip p50':>9} {'p99':>7} {'p99.9':>7} {'max':>7} "
          f"{'dropped':>8} {'rx lat p50':>10} {'p99':>6}   target (4: <0.5 core, p99 <1 ms)")
    ok = True
    for n in (int(x) for x in args.vehicles.split(",")):
        r = run_case(n, args.seconds, realtime=args.realtime)
        s = r["slip"]
        lat = r["latency_ms"]
        mark = ""
        if n == 4:
            good = r["cpu_core_fraction"] < 0.5 and s["p99_ms"] < 1.0
            ok = ok and good
            mark = "ok" if good else "MISS"
        print(f"{n:>8} {r['cpu_core_fraction']:>9.3f} {s['p50_ms']:>7.2f}ms {s['p99_ms']:>5.2f}ms "
              f"{s['p999_ms']:>5.2f}ms {s['max_ms']:>5.2f}ms {r['dropped_s']:>7.3f}s "
              f"{lat['p50'] or float('nan'):>8.3f}ms {lat['p99'] or float('nan'):>5.2f}ms   {mark}")
        if not r["airborne"]:
            print("   (warning: a vehicle came down during the run)")
        if args.json:
            print(json.dumps(r))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
