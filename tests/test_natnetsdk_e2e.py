"""OptiTrack's own Python client (`natnetsdk` 4.1.1, their NatNetClient.py sample, threads and
all) reads `sitl-plant --mocap natnet` for longer than the plant's 10 s unicast timeout, at
NatNet 4.1, 3.1 and 3.0, unicast and multicast: its server info, its model-definition request
answered, every frame decoded, in order, none lost, poses equal to the plant's truth.

Wall time: per version one multicast and one unicast plant side by side, both read for 11 s
of Motive time (unicast is where a client that keeps alive must outlive the 10 s timeout;
multicast shares the wait), so ~15 s a version, ~45 s in all.

The client's own bugs are worked around here, not copied: it binds its multicast data socket
to the local interface address (Linux delivers group datagrams only to a socket bound to the
group or to any address), so the harness gives it one bound to the group; it decodes the
multicast frames that arrive before its server info as protocol 0.0 (garbage), so those are
not counted; its shutdown relies on close() waking a blocked recvfrom (Windows), so the
harness shuts the sockets down first; and at 4.0 it reads a precision timestamp that 4.0 does
not have (so 4.0 is not read with it).
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import natnetsdk.NatNetClient as sdk_module
import pytest
from natnetsdk.NatNetClient import NatNetClient

from fly_helpers import read_topics
from test_plant_e2e_helpers import PlantProcess, free_udp_ports

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

READ_S = 11.0  # > the plant's 10 s unicast timeout
GROUP = "239.255.42.99"


class SdkClient(NatNetClient):
    """natnetsdk's client with what it decodes kept (its own parse, via its private unpackers)
    and a multicast data socket Linux delivers to."""

    def __init__(self, cmd_port: int, data_port: int, multicast: bool):
        super().__init__()
        self.server_ip_address = self.local_ip_address = "127.0.0.1"
        self.command_port, self.data_port = cmd_port, data_port
        self.use_multicast = multicast
        self.set_print_level(0)
        self.lock = threading.Lock()
        self.frames: list = []  # (arrival monotonic s, MoCapData)
        self.descriptions: list = []
        unpack_frame = self._NatNetClient__unpack_mocap_data
        unpack_defs = self._NatNetClient__unpack_data_descriptions

        def frame(data, packet_size, major, minor):
            offset, mocap = unpack_frame(data, packet_size, major, minor)
            if major != 0:  # it decodes frames before the server info told it the version
                with self.lock:
                    self.frames.append((time.monotonic(), mocap))
            return offset, mocap

        def defs(*a):
            offset, data = unpack_defs(*a)
            with self.lock:
                self.descriptions.append(data)
            return offset, data

        self._NatNetClient__unpack_mocap_data = frame
        self._NatNetClient__unpack_data_descriptions = defs
        if multicast:
            self._NatNetClient__create_data_socket = self._group_socket

    def _group_socket(self, port):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.multicast_address, port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     struct.pack("4s4s", socket.inet_aton(self.multicast_address),
                                 socket.inet_aton("127.0.0.1")))
        return s

    def span_s(self) -> float:
        """Motive time from the first frame to the last one read, s."""
        with self.lock:
            if len(self.frames) < 2:
                return 0.0
            return (self.frames[-1][1].suffix_data.timestamp
                    - self.frames[0][1].suffix_data.timestamp)

    def close(self):
        """Stop its threads. Its shutdown() closes the sockets and joins, which on Linux does not
        wake a recvfrom blocked in another thread (its data socket in unicast never gets a
        datagram): shut the sockets down first, which does."""
        self.stop_threads = True
        for sock in (self.command_socket, self.data_socket):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass  # unconnected UDP: ENOTCONN, but blocked readers are woken all the same
        self.shutdown()

    def request_model_definitions(self):
        self.send_request(self.command_socket, self.NAT_REQUEST_MODELDEF, "",
                          (self.server_ip_address, self.command_port))


def natnet_plant(tmp_path, version, multicast):
    cmd_port = free_udp_ports(1)
    log = tmp_path / f"truth-{version}-{'mc' if multicast else 'uc'}.mcap"
    plant = PlantProcess(1, tmp_dir=tmp_path, args=(
        "--mocap", "natnet", "--natnet-command-port", str(cmd_port), "--natnet-version", version,
        "--start", "hovering", "--truth-log", str(log), "--truth-rate", "1000",
        *(() if multicast else ("--natnet-unicast",))))
    return plant, cmd_port, log


@pytest.fixture
def quiet_sdk(monkeypatch):
    """The sample prints a line per frame whatever its print level: not into the test log."""
    monkeypatch.setattr(sdk_module, "print", lambda *a, **k: None, raising=False)


@pytest.mark.parametrize("version", ["4.1", "3.1", "3.0"])
def test_natnetsdk_reads_the_plant_past_the_unicast_timeout(tmp_path, version, quiet_sdk):
    runs = {mc: natnet_plant(tmp_path, version, mc) for mc in (True, False)}
    clients = {}
    try:
        for mc, (plant, cmd_port, _) in runs.items():
            plant.start()
            clients[mc] = SdkClient(cmd_port, plant.mocap_port, mc)
        t0 = time.monotonic()
        for c in clients.values():
            assert c.run()
        time.sleep(0.5)  # the connect answered
        for c in clients.values():
            c.request_model_definitions()
        # read until both have > READ_S of Motive time (the plant's clock, which its unicast
        # timeout runs on, may lag the wall clock on a busy machine) and of wall time
        while time.monotonic() - t0 < READ_S + 20.0:
            time.sleep(0.2)
            if time.monotonic() - t0 > READ_S and all(c.span_s() > READ_S - 0.5
                                                      for c in clients.values()):
                break
        status = {mc: runs[mc][0].ctl("status")["mocap"] for mc in runs}
    finally:
        for c in clients.values():
            if c.command_socket is not None:
                c.close()
        for plant, _, _ in runs.values():
            plant.stop()
    want = tuple(int(p) for p in version.split(".")) + (0, 0)
    for mc, c in clients.items():
        what = "multicast" if mc else "unicast"
        assert c.get_application_name() == "Motive", what
        assert tuple(c.get_nat_net_version_server()) == want, what
        assert c.descriptions, f"{what}: the model-definition request was not answered"
        ids = {bytes(d.sz_name).decode(): d.id_num for d in c.descriptions[-1].rigid_body_list}
        assert ids == {"quad1": 1, "load": 2}, what
        assert status[mc]["commands"]["malformed"] == 0, what
        with c.lock:
            frames = list(c.frames)
        # frames for longer than the plant's 10 s unicast timeout, in its time and in ours
        span = frames[-1][1].suffix_data.timestamp - frames[0][1].suffix_data.timestamp
        assert span > 10.5 and frames[-1][0] - t0 > 10.5, (what, span, frames[-1][0] - t0)
        numbers = [f.prefix_data.frame_number for _, f in frames]
        assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), what  # no loss
        assert len(frames) >= 50 * 10.5 * 0.98, (what, len(frames))  # 50 Hz of Motive time
        if not mc:
            assert status[mc]["clients"] == 1 and status[mc]["commands"]["keepalive"] > 100
        check_truth(runs[mc][2], [f for _, f in frames], what)


def check_truth(truth_log, frames, what):
    """Every frame against the plant's truth at its own timestamp (Motive's frame time is the
    capture's plant time; the log has every 2 ms tick), in Motive's Y-up world."""
    records = read_topics(truth_log)["/truth"]
    t0 = records[0][0]
    truth = {round(t - t0, 4): m for t, m in records}
    checked = 0
    for f in frames:
        rec = truth.get(round(f.suffix_data.timestamp, 4))
        if rec is None:
            continue
        rbs = {rb.id_num: rb for rb in f.rigid_body_data.rigid_body_list}
        assert set(rbs) == {1, 2} and all(rb.tracking_valid for rb in rbs.values()), what
        for rid, p in ((1, rec["vehicles"][0]["p_m"]), (2, rec["load_m"])):
            assert rbs[rid].pos == pytest.approx((p[0], p[2], -p[1]), abs=1e-5), what
        checked += 1
    assert checked >= 0.8 * len(frames), (what, checked, len(frames))
