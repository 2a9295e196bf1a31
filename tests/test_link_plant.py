"""VehicleLink end to end against the sitl-plant in a child process.

The plant (tests/test_plant_e2e_helpers.PlantProcess: `sitl-plant` on free loopback ports)
sends vehicle i's telemetry to 127.0.0.1:P+i, where the link listens (udpin://127.0.0.1:P+i);
its control port gives the true state and the per-vehicle counters.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import pytest

from offboard.core.control import AttitudeSetpoint
from offboard.core.frames import ned_to_enu
from offboard.flight.link import LinkError, LinkTimeout, VehicleLink
from test_link_standin import stream, wait_for
from test_plant_e2e_helpers import PlantProcess

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


class Plant(PlantProcess):
    """The plant without mocap, with the two questions these tests ask."""

    def __init__(self, n: int, tmp_dir):
        super().__init__(n, args=("--no-mocap", "--status-interval", "0"), tmp_dir=tmp_dir)
        self.urls = [self.url(i) for i in range(n)]

    def status(self) -> dict:
        return self.ctl("status")

    def truth(self) -> dict:
        return self.ctl("truth")


@pytest.fixture
def plant_factory(tmp_path):
    started: list[Plant] = []

    def make(n_vehicles: int = 1) -> Plant:
        p = Plant(n_vehicles, tmp_path).start()
        started.append(p)
        return p

    yield make
    for p in started:
        p.stop()


@pytest.fixture
async def links():
    made: list[VehicleLink] = []

    async def make(name: str, url: str) -> VehicleLink:
        link = VehicleLink(name, url, logging.getLogger(f"test.plant.{name}"))
        made.append(link)
        await link.connect(timeout_s=10.0)
        return link

    yield make
    for link in made:
        await link.close()


async def test_fly_offboard_on_the_plant(plant_factory, links):
    plant = plant_factory(1)
    link = await links("quad1", plant.urls[0])
    await wait_for(lambda: link.snapshot().position_ned_m is not None
                   and link.snapshot().landed_state != "UNKNOWN")
    s = link.snapshot()
    truth = plant.truth()["vehicles"][0]
    assert s.connected and s.armed is False and s.landed_state == "ON_GROUND"
    assert s.position_enu_m == pytest.approx(truth["position_m"], abs=0.05)
    hover = await link.get_param_float("MPC_THR_HOVER")
    assert hover == pytest.approx(0.5)

    # as PX4 without GPS wants it: the pose fused (its truth, 50 Hz, as the app forwards
    # mocap), setpoints streaming, OFFBOARD, then arm
    async def vision():
        while True:
            tv = plant.truth()["vehicles"][0]
            await link.send_vision_pose(int(time.monotonic() * 1e6), tv["position_m"],
                                        tv["q_wxyz"])
            await asyncio.sleep(0.02)
    feeder = asyncio.create_task(vision())
    idle = AttitudeSetpoint(0.0, 0.0, math.pi / 2, 0.0)
    await stream(link, idle, 1.3)                        # pre-stream, a second of vision
    await link.start_offboard()
    await wait_for(lambda: link.snapshot().is_offboard)
    await link.arm()
    await wait_for(lambda: link.snapshot().armed)
    climb = AttitudeSetpoint(0.0, 0.0, math.pi / 2, min(1.0, hover * 1.15))
    before = plant.status()["vehicles"][0]["counters"]["setpoints"]
    n = await stream(link, climb, 2.0)
    after = plant.status()["vehicles"][0]["counters"]["setpoints"]
    assert n >= 95 and after - before >= n - 3
    truth = plant.truth()["vehicles"][0]
    assert truth["mode"] == "OFFBOARD" and truth["armed"]
    assert truth["position_m"][2] > 0.1                  # the setpoints flew it: it climbed
    assert truth["target_thrust"] == pytest.approx(climb.thrust, abs=1e-4)
    await wait_for(lambda: link.snapshot().in_air and link.snapshot().position_enu_m[2] > 0.1)
    s = link.snapshot()
    assert ned_to_enu(s.position_ned_m) == s.position_enu_m

    await link.stop_offboard()
    await wait_for(lambda: link.snapshot().flight_mode == "HOLD")
    await link.land()
    await wait_for(lambda: link.snapshot().landed_state == "ON_GROUND", timeout_s=20.0)
    if link.snapshot().armed:                 # the plant may auto-disarm after landing
        await link.disarm()
    await wait_for(lambda: link.snapshot().armed is False, timeout_s=5.0)
    feeder.cancel()


async def test_vision_pose_reaches_the_right_vehicle_only(plant_factory, links):
    plant = plant_factory(2)
    l1, l2 = await asyncio.gather(links("quad1", plant.urls[0]), links("quad2", plant.urls[1]))
    assert (l1.system_id, l2.system_id) == (1, 2)
    truth = plant.truth()["vehicles"]
    p1, q1 = truth[0]["position_m"], truth[0]["q_wxyz"]
    p2, q2 = truth[1]["position_m"], truth[1]["q_wxyz"]
    assert math.dist(p1, p2) > 0.3            # tell them apart by position
    n1, n2 = 50, 30
    for k in range(max(n1, n2)):
        t_us = int(time.monotonic() * 1e6)
        if k < n1:
            await l1.send_vision_pose(t_us, p1, q1)
        if k < n2:
            await l2.send_vision_pose(t_us, p2, q2)
        await asyncio.sleep(0.02)
    # every pose arrives (loopback), however late the plant's thread gets to it
    def all_in() -> bool:
        return all(v["vision"]["accepted"] >= n
                   for v, n in zip(plant.status()["vehicles"], (n1, n2)))
    await wait_for(all_in, timeout_s=5.0, period_s=0.05)
    status = plant.status()["vehicles"]
    for v, n in zip(status, (n1, n2)):
        vis = v["vision"]
        assert vis["accepted"] == n, vis
        assert vis["rejected"] == {}, vis
        assert vis["max_error_m"] < 0.01, vis   # ENU->NED right, and never the other's pose
        assert list(vis["sources"].values()) == [n]


async def test_setpoints_reach_the_plant_while_a_param_read_hangs(plant_factory, links):
    """The plant ignores an unknown parameter name (as PX4 does): MAVSDK retries for ~3 s.
    Meanwhile the plant's own view of setpoint age (sampled every 50 ms) stays small."""
    plant = plant_factory(1)
    link = await links("quad1", plant.urls[0])
    sp = AttitudeSetpoint(0.0, 0.0, 0.0, 0.0)            # disarmed: only recorded
    streaming = asyncio.ensure_future(stream(link, sp, 4.0))
    await asyncio.sleep(0.3)
    slow = asyncio.ensure_future(link.get_param_float("NO_SUCH_PARAM"))
    ages, unknown = [], 0
    while not slow.done():
        v = (await asyncio.to_thread(plant.status))["vehicles"][0]
        ages.append(v["setpoint_age_s"])
        unknown = v["counters"]["param_unknown"]
        await asyncio.sleep(0.05)
    with pytest.raises(LinkTimeout) as info:
        slow.result()
    assert "NO_SUCH_PARAM" in str(info.value)
    await streaming
    assert unknown >= 1 and len(ages) >= 30            # ~3 s of samples while it hung
    # the stream (50 Hz) and MAVSDK's resend (20 Hz) keep it near 20 ms; a stream held up by
    # the read would show ~3 s. 0.3 s leaves room for a busy machine's scheduling.
    assert max(ages) < 0.3, ages


async def test_mavsdk_log_told_apart_per_vehicle_and_summarised_when_the_plant_dies(
        plant_factory):
    """Two links connected at once; the plant killed. MAVSDK's own lines reach the sink with
    the vehicle they concern (its connect line, its heartbeat time-out); a link whose setpoint
    stream was dropped stays quiet while the other, still streaming, makes MAVSDK log
    "Sending message failed" for each setpoint once MAVSDK gives up on the vehicle's address;
    the summary of those is a handful of reports, not one per line. Also: the offboard-loss
    parameters are read from the plant as PX4 answers them."""
    from offboard.flight.link import set_mavsdk_log_sink
    from offboard.flight.log_summary import LogSummary

    lines: list[tuple[float, int, str, str]] = []
    set_mavsdk_log_sink(lambda level, msg, src: lines.append((time.monotonic(), level,
                                                              src or "mavsdk", msg)))
    plant = plant_factory(2)
    made = [VehicleLink(f"q{i + 1}", plant.urls[i], logging.getLogger(f"test.log.q{i + 1}"))
            for i in range(2)]
    try:
        await asyncio.gather(*(link.connect(timeout_s=10.0) for link in made))
        params = await asyncio.gather(*(link.offboard_loss_params() for link in made))
        for values, version in params:
            assert values == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4.0}   # PX4 >= 1.14
            assert version is not None and version[:2] >= (1, 14)
        sysids = {link.name: link.system_id for link in made}
        sp = AttitudeSetpoint(0.0, 0.0, 0.0, 0.0)
        await asyncio.gather(*(stream(link, sp, 0.5) for link in made))
        plant.proc.kill()
        plant.proc.wait(10)
        t_kill = time.monotonic()
        assert made[0].drop_offboard_stream() and not made[0].drop_offboard_stream()
        with pytest.raises(LinkError):
            await made[0].send_attitude(sp)

        def failed(name):
            return [x for x in lines if x[2] == name and x[3] == "Sending message failed"]
        while time.monotonic() - t_kill < 25.0 and len(failed("q2")) < 50:
            await made[1].send_attitude(sp)
            await asyncio.sleep(0.02)
    finally:
        set_mavsdk_log_sink(None)
        for link in made:
            await link.close()
    by = {}
    for _t, _lvl, src, msg in lines:
        by.setdefault(src, []).append(msg)
    for name, sysid in sysids.items():
        assert any(f"(system ID: {sysid})" in m and "New system" in m for m in by[name]), by
        assert f"Heartbeats from system {sysid} timed out" in by[name], by[name]
        assert not any(f"system {sysids[o]} " in m or f"(system ID: {sysids[o]})" in m
                       for o in sysids if o != name for m in by[name]), by[name]
    assert len(failed("q2")) >= 50 and failed("q1") == []
    summary = LogSummary(report_every_s=5.0, quiet_after_s=3.0)
    reports = []
    for t, lvl, src, msg in lines:
        reports += summary.add(t, src, lvl, msg)
    reports += summary.flush(lines[-1][0])
    sent = [r for r in reports if r.kind == "Sending message failed"]
    assert [r.what for r in sent][0] == "first" and sent[-1].what == "ongoing"
    assert sent[-1].count == len(failed("q2")) and len(sent) <= 4
    print(f"FIGURE MAVSDK lines {len(lines)} ({len(failed('q2'))} 'Sending message failed' "
          f"on q2, 0 on q1 with its stream dropped) -> {len(reports)} reports")
