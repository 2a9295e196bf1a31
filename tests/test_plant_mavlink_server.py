"""The real-time plant server over loopback UDP with a raw pymavlink client (in-process).

Every socket is bound to 127.0.0.1 on a port the OS picks, so these tests run in any order and
beside other plants. The server runs in a thread and is stopped at the end of each test.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from contextlib import contextmanager
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mocap_input.vicon import decode_frame
from sitl_plant.control_port import request
from sitl_plant.mavlink_protocol import ProtocolConfig
from sitl_plant.mocap_stream import MocapConfig
from sitl_plant.plant_setup import paper_setup
from sitl_plant.server import PlantServer, ServerConfig
from test_plant_e2e_helpers import wait_until

pytestmark = pytest.mark.timeout(60)


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.05)
    return s


class RawClient:
    """A ground station on its own UDP port: the vehicle's remote (like udpin://)."""

    def __init__(self, sysid: int = 245, compid: int = 190):
        self.sock = _udp()
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.parser = mavlink.MAVLink(None)
        self.dest = None

    def send_raw(self, data: bytes, dest=None):
        self.sock.sendto(data, dest or self.dest)

    def send(self, msg, dest=None):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(buf, dest)

    def command(self, command, *params, target=1, dest=None):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target, 1, command, 0, *p), dest)

    def recv(self, timeout_s: float, want=None, sysid=None):
        """Messages received within timeout_s; stops early at the first of type `want`."""
        out = []
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if sysid is not None and m.get_srcSystem() != sysid:
                    continue
                out.append(m)
                if want is not None and m.get_type() == want:
                    return out
        return out

    def close(self):
        self.sock.close()


@contextmanager
def running(n=1, clients=None, mocap_sock=None, **config):
    """A PlantServer on free ports in a thread; vehicle i sends to clients[i]."""
    clients = clients or [RawClient() for _ in range(n)]
    setup = replace(paper_setup(n), remote_ports=tuple(c.port for c in clients))
    mocap = None
    if mocap_sock is not None:
        mocap = config.pop("mocap", MocapConfig())
        mocap = replace(mocap, port=mocap_sock.getsockname()[1])
    # these tests are of the transport: the arming order PX4 wants (vision fused, OFFBOARD,
    # then arm) is tests/test_plant_mavlink.py's and the flights'
    config.setdefault("protocol", ProtocolConfig(px4_arming_checks=False))
    cfg = ServerConfig(local_base_port=0, control_port=0, mocap=mocap, status_interval_s=0,
                       **config)
    server = PlantServer(setup, cfg)
    for c, ep in zip(clients, server.endpoints):
        c.dest = ep.local_address
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    try:
        yield server, clients
    finally:
        server.stop()
        th.join(5)
        for c in clients:
            c.close()
        assert not th.is_alive()


def ctl(server, cmd, **kw):
    return request({"cmd": cmd, **kw}, port=server.control.port, timeout_s=2.0, retries=2)


def test_vehicle_sends_to_its_remote_and_answers_commands():
    with running(1) as (server, (c,)):
        msgs = c.recv(1.5, want="HEARTBEAT")
        assert msgs and msgs[-1].get_type() == "HEARTBEAT" and msgs[-1].get_srcSystem() == 1
        c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        acks = [m for m in c.recv(1.0, want="COMMAND_ACK") if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
        hb = [m for m in c.recv(0.5, want="HEARTBEAT") if m.get_type() == "HEARTBEAT"]
        assert hb and hb[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_answers_whoever_talks_to_it_besides_the_configured_remote():
    with running(1) as (server, (c,)):
        other = RawClient(sysid=246)
        try:
            other.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), dest=c.dest)
            got = other.recv(1.0, want="ATTITUDE")
            assert "HEARTBEAT" in [m.get_type() for m in got]  # at once, for the new peer
            assert got[-1].get_type() == "ATTITUDE"
            assert c.recv(0.5, want="ATTITUDE")  # the configured remote still gets it
        finally:
            other.close()


def test_each_vehicle_gets_only_its_own_commands():
    with running(2) as (server, (c1, c2)):
        # arm for sysid 2 sent to vehicle 1's socket (a shared-port client does this)
        c1.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)
        c1.send(mavlink.MAVLink_set_attitude_target_message(0, 2, 1, 7, [1, 0, 0, 0], 0, 0, 0,
                                                            0.9))
        # both handled (in order, on vehicle 1's socket) once the counter shows them
        assert wait_until(lambda: ctl(server, "status")["vehicles"][0]["counters"][
            "other_target"] >= 2, 3.0)
        st = ctl(server, "status")["vehicles"]
        assert st[0]["counters"]["other_target"] == 2 and not st[0]["armed"]
        assert not st[1]["armed"] and st[1]["counters"]["messages"] == 0
        assert st[0]["counters"]["setpoints"] == 0
        c2.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)
        assert wait_until(lambda: ctl(server, "status")["vehicles"][1]["armed"], 3.0)
        st = ctl(server, "status")["vehicles"]
        assert st[1]["armed"] and not st[0]["armed"]


def test_bad_input_is_counted_never_crashes_never_nan():
    with running(1) as (server, (c,)):
        c.recv(0.3)
        good = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.3)
        frame = bytearray(good.pack(c.mav))
        bad_crc = bytes(frame[:-1]) + bytes([frame[-1] ^ 0x5A])
        unknown = bytearray(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(c.mav))
        unknown[7:10] = (54321).to_bytes(3, "little")
        nan = float("nan")
        c.send_raw(b"\x00garbage\xff" * 10)
        c.send_raw(bad_crc)
        c.send_raw(bytes(unknown))
        c.send_raw(bytes(frame[:15]))
        c.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [nan, 0, 0, 0], 0, 0, 0,
                                                           0.5))
        c.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, nan))
        c.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 3.0))
        # arm and enter offboard with the clamped thrust (1.0): the vehicle climbs, finitely
        c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.command(mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0)
        for _ in range(5):
            c.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0,
                                                               -2.0))
            c.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [nan, nan, nan, nan],
                                                               0, 0, 0, nan))
            time.sleep(0.02)
        # the last datagram sent is the 7th NaN setpoint: every one before it is counted then
        assert wait_until(lambda: ctl(server, "status")["vehicles"][0]["counters"][
            "setpoint_nan"] >= 7, 3.0)
        st = ctl(server, "status")
        cnt = st["vehicles"][0]["counters"]
        assert cnt["garbage"] >= 1 and cnt["bad_crc"] == 1 and cnt["unknown_msg"] == 1
        assert cnt["truncated"] == 1
        assert cnt["setpoint_nan"] == 7 and cnt["thrust_clamped"] == 6
        assert cnt["handler_errors"] == 0
        assert st["plant"]["nonfinite_states"] == 0 and st["plant"]["rejected_targets"] == 0
        truth = ctl(server, "truth")
        numbers = json.dumps(truth)
        assert "NaN" not in numbers and "null" not in numbers.replace('"failsafe": null', "")
        v = truth["vehicles"][0]
        assert all(math.isfinite(x) for x in v["position_m"] + v["q_wxyz"] + v["velocity_m_s"])
        assert v["target_thrust"] == 0.0  # the last valid (clamped) setpoint
        # still alive and answering
        c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert any(m.get_type() == "AUTOPILOT_VERSION"
                   for m in c.recv(1.0, want="AUTOPILOT_VERSION"))


def test_control_port_poke_wind_truth_and_errors():
    with running(1) as (server, (c,)):
        t = ctl(server, "truth")
        assert t["ok"] and t["load"]["position_m"] == [0.0, 0.0, 0.0]
        assert set(t) >= {"t_s", "vehicles", "load", "cable_tension_n", "wind_m_s"}
        r = ctl(server, "poke", body="load", impulse_n_s=[0.0, 0.0, 0.044])  # 2 m/s up
        assert r["ok"]
        # in the air for ~0.4 s: seen once the plant has stepped
        assert wait_until(lambda: ctl(server, "truth")["load"]["position_m"][2] > 0.02, 2.0,
                          0.01)
        assert ctl(server, "wind", velocity_m_s=[1.0, 0.5, 0.0])["ok"]
        assert wait_until(lambda: ctl(server, "truth")["wind_m_s"] == [1.0, 0.5, 0.0], 2.0,
                          0.01)
        assert not ctl(server, "poke", body="nobody", impulse_n_s=[0, 0, 1])["ok"]
        assert not ctl(server, "poke", body="load", impulse_n_s=[0, "x", 1])["ok"]
        assert not ctl(server, "wind", velocity_m_s=[float("nan")] * 3)["ok"]
        assert not ctl(server, "frobnicate")["ok"]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(1.0)
            s.sendto(b"not json", ("127.0.0.1", server.control.port))
            assert json.loads(s.recvfrom(65535)[0])["ok"] is False


def test_runs_in_real_time_and_reports_slip():
    with running(2) as (server, _):
        t0 = time.monotonic()
        time.sleep(1.5)
        st = ctl(server, "status")
        wall = time.monotonic() - t0
        truth = ctl(server, "truth")
        # model time follows the monotonic clock (within a tick or two, minus dropped time)
        assert truth["t_s"] == pytest.approx(wall, abs=0.15)
        assert st["slip"]["ticks"] > 600
        slip = st["slip"]
        assert 0.0 <= slip["p50_ms"] <= slip["p99_ms"] <= slip["max_ms"] + 1e-3
        # how late ticks are is the machine's load, not the plant's behaviour: a 2 ms bound
        # on the median failed on a clean clone with the other workers flying PX4 beside it
        # (2.89 ms); benchmarks/bench_plant.py measures slip. This bound (ten ticks) only
        # catches a plant that no longer keeps its clock
        assert slip["p50_ms"] < 20.0
        assert st["cpu_fraction"] < 0.9


def test_mocap_stream_carries_every_body_by_name_in_millimetres():
    sock = _udp()
    try:
        with running(2, mocap_sock=sock, mocap=MocapConfig(rate_hz=50.0)) as (server, _):
            frames = []
            end = time.monotonic() + 1.2
            while time.monotonic() < end:
                try:
                    frames.append((time.monotonic(), decode_frame(sock.recvfrom(2048)[0])))
                except socket.timeout:
                    pass
            truth = ctl(server, "truth")
        in_last_s = [f for t, f in frames if t > end - 1.0]
        assert 45 <= len(in_last_s) <= 55
        f = frames[-1][1]
        assert set(f.bodies) == {"quad1", "quad2", "load"}
        for v in truth["vehicles"]:
            assert f.bodies[v["name"]].position_m == pytest.approx(v["position_m"], abs=1e-6)
        nums = [fr.frame_number for _, fr in frames]
        assert nums == sorted(nums) and len(set(nums)) == len(nums)
    finally:
        sock.close()


def test_occluded_body_is_sent_as_not_seen():
    sock = _udp()
    try:
        with running(1, mocap_sock=sock) as (server, _):
            assert ctl(server, "occlude", body="load", duration_s=5.0)["ok"]
            time.sleep(0.1)
            seen = None
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                try:
                    seen = decode_frame(sock.recvfrom(2048)[0])
                except socket.timeout:
                    continue
            assert seen is not None
            assert not seen.bodies["load"].visible and seen.bodies["quad1"].visible
    finally:
        sock.close()


def test_true_state_log_is_written_and_readable(tmp_path):
    from offboard.analysis.flightlog import read_log

    path = tmp_path / "truth.mcap"
    with running(1, truth_log_path=str(path)) as (server, (c,)):
        time.sleep(0.5)
        ctl(server, "poke", body="load", impulse_n_s=[0.01, 0.0, 0.0])
        c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert wait_until(lambda: ctl(server, "status")["vehicles"][0]["armed"], 3.0)
        time.sleep(0.3)  # more 50 Hz rows of the truth log, armed (>= 0.8 s of rows in all)
    recs = list(read_log(str(path)))
    topics = [r[0] for r in recs]
    assert topics[0] == "/plant" and topics.count("/truth") >= 30
    truth = [p for tp, _, p in recs if tp == "/truth"]
    assert set(truth[-1]) >= {"load_m", "load_v_m_s", "tension_n", "vehicles"}
    assert truth[-1]["vehicles"][0]["armed"] is True
    events = [p for tp, _, p in recs if tp == "/event"]
    assert any(e["kind"] == "disturbance" for e in events)
    assert any(e["kind"] == "vehicle" and "armed" in e["text"] for e in events)


def test_stop_releases_the_ports():
    c = RawClient()
    setup = replace(paper_setup(1), remote_ports=(c.port,))
    server = PlantServer(setup, ServerConfig(local_base_port=0, control_port=0, mocap=None,
                                             status_interval_s=0, duration_s=0.3))
    local = server.endpoints[0].local_address
    ctl_port = server.control.port
    summary = server.run()
    assert summary["t_s"] == pytest.approx(0.3, abs=0.1)
    for port in (local[1], ctl_port):
        s = _udp(port)  # binds again: the plant closed its sockets
        s.close()
    c.close()


def test_silence_stops_one_vehicles_output_for_a_while_it_still_obeys():
    """`silence`: vehicle 1's radio dead towards the ground station for 1 s (nothing at all
    from it, heartbeats included), vehicle 2 unaffected; what vehicle 1 hears it still obeys;
    then its output is back and the plant says how much it dropped."""
    with running(2) as (server, (c1, c2)):
        assert c1.recv(1.5, want="HEARTBEAT") and c2.recv(1.5, want="HEARTBEAT")
        assert not ctl(server, "silence", vehicle="q1")["ok"]            # needs a duration
        assert not ctl(server, "silence", vehicle="load", duration_s=1.0)["ok"]
        r = ctl(server, "silence", vehicle=0, duration_s=1.0)
        assert r["ok"] and r["vehicle"] == 0 and r["until_s"] == pytest.approx(r["t_s"] + 1.0)
        c1.recv(0.05)  # what was already in flight
        c1.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # heard and obeyed, unanswered
        quiet = c1.recv(0.7)
        other = c2.recv(0.7, want="ATTITUDE")
        assert quiet == [], [m.get_type() for m in quiet]
        assert other and other[-1].get_type() == "ATTITUDE"
        st = ctl(server, "status")["vehicles"]
        assert st[0]["silenced"] is True and st[0]["silenced_dropped"] > 0 and st[0]["armed"]
        assert st[1]["silenced"] is False and st[1]["silenced_dropped"] == 0
        back = c1.recv(1.5, want="HEARTBEAT")
        assert back and back[-1].get_type() == "HEARTBEAT"
        assert back[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert ctl(server, "status")["vehicles"][0]["silenced"] is False


def test_mission_clock_starts_once_every_vehicle_is_armed_in_offboard():
    """The disturbances' clock starts when the app's mission does: every vehicle armed in
    OFFBOARD. One armed while the other's OFFBOARD is still to come (denied, retried) does not
    start it: that had put a two-vehicle flight's poke 1.7 s early on the app's clock."""
    level = [1.0, 0.0, 0.0, 0.0]
    stop = threading.Event()

    def stream(c, target):  # both streamed all along, as the app does
        while not stop.is_set():
            c.send(mavlink.MAVLink_set_attitude_target_message(0, target, 1, 7, level, 0, 0, 0,
                                                               0.3))
            time.sleep(0.02)

    with running(2) as (server, (c1, c2)):
        assert c1.recv(1.5, want="HEARTBEAT") and c2.recv(1.5, want="HEARTBEAT")
        streams = [threading.Thread(target=stream, args=(c, i + 1), daemon=True)
                   for i, c in enumerate((c1, c2))]
        for th in streams:
            th.start()
        try:
            time.sleep(1.0)
            c1.command(mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0, target=1)
            c1.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=1)
            assert wait_until(lambda: ctl(server, "status")["vehicles"][0]["armed"], 2.0)
            time.sleep(0.5)
            st = ctl(server, "status")
            assert st["vehicles"][0]["mode"] == "OFFBOARD" and not st["vehicles"][1]["armed"]
            assert st["mission_clock_t0_s"] is None, st
            c2.command(mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0, target=2)
            c2.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)
            assert wait_until(lambda: ctl(server, "status")["mission_clock_t0_s"] is not None,
                              2.0)
            st = ctl(server, "status")
            assert all(v["armed"] and v["mode"] == "OFFBOARD" for v in st["vehicles"]), st
        finally:
            stop.set()
            for th in streams:
                th.join(1)
