"""`sitl-plant --mocap natnet` read by an outside parser (the `natnet` package's own client,
threads and all) and by our receiver: bodies, positions and frame numbers against the plant's
truth, multicast and unicast, over loopback on free ports."""

from __future__ import annotations

import asyncio
import socket
import struct
import threading
import time

import pytest

import natnet as nnpkg
from mocap_input import natnet as nn
from mocap_input.estimator import MocapEstimator
from mocap_input.natnet_receiver import NatNetReceiver
from fly_helpers import REALTIME_PLANT, read_topics
from test_plant_e2e_helpers import PlantProcess, free_udp_ports

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]


def yup(p):
    """ENU (the plant's truth) -> Motive's default Y-up world."""
    return (p[0], p[2], -p[1])


def natnet_plant(tmp_path, *extra, n=2):
    cmd_port = free_udp_ports(1)
    # --realtime (root) as the flights' plants: at normal priority beside the busy suite it
    # sent 4 frames in 0.3 s once (50 Hz: 15), and once its occlusion ran late in wall time
    plant = PlantProcess(n, tmp_dir=tmp_path, args=(
        "--mocap", "natnet", "--natnet-command-port", str(cmd_port), "--start", "hovering",
        *REALTIME_PLANT, *extra))
    return plant, cmd_port


@pytest.mark.parametrize("multicast", [True, False])
def test_natnet_package_client_agrees_with_the_truth(tmp_path, multicast):
    truth_log = tmp_path / "truth.mcap"
    plant, cmd_port = natnet_plant(tmp_path, "--truth-log", str(truth_log), "--truth-rate", "1000",
                                   *(() if multicast else ("--natnet-unicast",)))
    with plant:
        assert plant.addresses["natnet"]["command"][1] == cmd_port
        client = nnpkg.NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                                    command_port=cmd_port, data_port=plant.mocap_port,
                                    use_multicast=multicast)
        frames, descriptions = [], []
        lock = threading.Lock()

        def on_frame(f):
            with lock:
                frames.append(f)
        client.on_data_frame_received_event.handlers.append(on_frame)
        client.on_data_description_received_event.handlers.append(descriptions.append)
        client.connect(5.0)
        try:
            info = client.server_info
            assert info.application_name == "Motive"
            assert info.nat_net_protocol_version.components == (4, 1, 0, 0)
            client.run_async()
            client.request_modeldef()
            time.sleep(1.5)
            client.stop_async()
            status = plant.ctl("status")["mocap"]
        finally:
            client.shutdown()
    assert descriptions, "no model definitions"
    ids = {d.name: d.id_num for d in descriptions[-1].rigid_bodies}
    assert ids == {"quad1": 1, "quad2": 2, "load": 3}
    assert len(frames) >= 40  # 50 Hz for ~1.5 s, margin for a busy machine
    numbers = [f.prefix.frame_number for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    assert numbers[-1] - numbers[0] == len(numbers) - 1  # none lost on loopback
    assert numbers[-1] < status["frames"]  # the plant's own frame count
    # every frame against the plant's true state at the frame's own time (Motive's frame
    # timestamp is the capture's plant time; the truth log has every 2 ms tick)
    records = read_topics(truth_log)["/truth"]
    t0 = records[0][0]  # the log's clock: its start plus plant time (the first tick is t = 0)
    truth = {round(t - t0, 4): m for t, m in records}
    checked = 0
    for f in frames:
        rec = truth.get(round(f.suffix.timestamp, 4))
        if rec is None:  # a tick the log skipped (the plant catching up): not compared
            continue
        by_id = {rb.id_num: rb for rb in f.rigid_bodies}
        assert set(by_id) == {1, 2, 3} and all(rb.tracking_valid for rb in by_id.values())
        for i, v in enumerate(rec["vehicles"]):
            assert by_id[i + 1].pos == pytest.approx(yup(v["p_m"]), abs=1e-5)  # float32
        assert by_id[3].pos == pytest.approx(yup(rec["load_m"]), abs=1e-5)
        checked += 1
    assert checked >= 0.8 * len(frames)
    assert frames[-1].rigid_bodies[0].pos[1] > 1.5  # Y up: the height is the 2nd coordinate


def test_our_receiver_on_the_plant_untracked_and_malformed(tmp_path):
    plant, cmd_port = natnet_plant(tmp_path, "--occlude", "load:1.0:1.6", n=1)
    with plant:
        result = asyncio.run(_receive(cmd_port, plant.mocap_port, plant))
    est, rx, samples, truth = result
    c = rx.counters
    assert rx.counters.model_requests >= 2  # the first time, and after the renumbering
    assert c.malformed == 3  # the three bad packets sent to its multicast group
    assert c.untracked >= 15  # the load while occluded (0.6 s at 50 Hz; margin for stalls)
    assert c.delivered >= 60
    # the load went stale while occluded (most of the 0.6 s) and came back; the vehicle only
    # if the machine stalled the plant (a busy machine), and then far less often
    load_stale = sum(s["load_stale"] for s in samples[10:])
    quad_stale = sum(s["quad1_stale"] for s in samples[10:])
    assert load_stale >= 10 and not samples[-1]["load_stale"], (load_stale, quad_stale)
    assert quad_stale <= load_stale // 3, (load_stale, quad_stale)
    e = est.estimate("quad1", samples[-1]["t"])
    assert e.position_m == pytest.approx(truth["vehicles"][0]["position_m"], abs=2e-3)


async def _receive(cmd_port, data_port, plant):
    loop = asyncio.get_running_loop()
    est = MocapEstimator(["quad1", "load"])
    rx = NatNetReceiver(["quad1", "load"], est.add_frame, clock=loop.time,
                        command_port=cmd_port, data_port=data_port,
                        retry_s=0.2)  # join on the interface routing to the server
    await rx.start()
    bad = [b"\x07\x00\x05", struct.pack("<HH", 42, 0),
           struct.pack("<HH", 7, 12) + struct.pack("<iii", 1, 10**8, 0)]
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    samples = []
    try:
        t0 = loop.time()
        # 2.5 s, and on until the load is seen again (up to 2 s more: the occlusion is in plant
        # time, which a busy machine holds back; once it was still on at the 2.5 s sample)
        while loop.time() - t0 < 2.5 or (samples[-1]["load_stale"]
                                          and loop.time() - t0 < 4.5):
            await asyncio.sleep(0.02)
            if bad and loop.time() - t0 > 0.5:
                sender.sendto(bad.pop(), (nn.DEFAULT_MULTICAST_GROUP, data_port))
            t = loop.time()
            samples.append({"t": t, "load_stale": est.estimate("load", t).stale,
                            "quad1_stale": est.estimate("quad1", t).stale})
        truth = plant.ctl("truth")
        # Motive's assets renumbered (the plant's control port): the receiver asks again
        reply = plant.ctl("natnet_assets", first_id=40)
        assert reply["rigid_body_ids"] == {"quad1": 40, "load": 41}
        t1 = loop.time()
        while rx.ids_by_name != {"quad1": 40, "load": 41} and loop.time() - t1 < 3.0:
            await asyncio.sleep(0.02)
        delivered = rx.counters.delivered
        await asyncio.sleep(0.3)
        assert rx.ids_by_name == {"quad1": 40, "load": 41}
        assert rx.counters.delivered > delivered + 5  # frames flow again under the new ids
    finally:
        sender.close()
        rx.close()
    return est, rx, samples, truth


def test_natnet_command_port_in_use_is_one_line_exit_2(tmp_path):
    import subprocess

    from test_plant_e2e_helpers import REPO, sitl_plant_command

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        r = subprocess.run(sitl_plant_command() + [
            "--mocap", "natnet", "--natnet-command-port", str(port), "--control-port", "0",
            "--local-base-port", "0", "--duration", "2"], cwd=REPO, capture_output=True,
            text=True, timeout=30)
    assert r.returncode == 2, r.stderr
    assert f"udp 127.0.0.1:{port} is already in use (the NatNet server's command port" in r.stderr
    assert "mocap.natnet.command_port" in r.stderr and "Traceback" not in r.stderr
