"""VehicleLink against a PX4-like MAVLink stand-in (tests/test_link_standin.py), real MAVSDK.

Everything runs on 127.0.0.1, each test on its own kernel-chosen ports. These tests use the
real MAVSDK 4 library over loopback, hence the e2e marker; the plant end-to-end tests are in
tests/test_link_plant.py.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import gc
import logging
import math
import statistics
import threading
import time

import pytest

from offboard.core.control import AttitudeSetpoint
from offboard.core.frames import (enu_to_ned, euler_zyx_to_quat, quat_enu_flu_to_ned_frd,
                             quat_normalize, to_mavsdk_attitude)
from offboard.flight.link import CommandFailed, LinkError, LinkTimeout, VehicleLink
from test_link_standin import StandInVehicle, free_udp_port, stream, wait_for

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(40)]


@pytest.fixture
def vehicles():
    """Factory for stand-in vehicles, stopped at teardown."""
    started: list[StandInVehicle] = []

    def make(**kw) -> StandInVehicle:
        v = StandInVehicle(free_udp_port(), **kw).start()
        started.append(v)
        return v

    yield make
    for v in started:
        v.stop()


@pytest.fixture
async def links():
    """Factory for VehicleLinks (not connected yet), closed at teardown."""
    made: list[VehicleLink] = []

    def make(name: str, url: str, **kw) -> VehicleLink:
        link = VehicleLink(name, url, logging.getLogger(f"test.link.{name}"), **kw)
        made.append(link)
        return link

    yield make
    for link in made:
        await link.close()


async def connected(links, vehicle: StandInVehicle, name: str = "q1", **kw) -> VehicleLink:
    link = links(name, vehicle.url, **kw)
    await link.connect(timeout_s=8.0)
    return link


def max_gap_s(received) -> float:
    return max(b.t_s - a.t_s for a, b in zip(received, received[1:]))


# --------------------------------------------------------------------------- connection

async def test_connect_timeout_names_vehicle_and_url(links):
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    link = links("ghost", url)
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout) as info:
        await link.connect(timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0
    assert "ghost" in str(info.value) and url in str(info.value)
    assert isinstance(info.value, TimeoutError)
    with pytest.raises(LinkError):          # closed after the failure
        await link.arm()


async def test_connect_bad_url_is_a_link_error(links):
    link = links("bad", "udpin://:14540")   # rejected by MAVSDK (needs an address)
    with pytest.raises(LinkError) as info:
        await link.connect(timeout_s=1.0)
    assert "bad" in str(info.value) and "udpin://:14540" in str(info.value)


async def test_mavsdk_log_goes_to_logging_not_stdout(vehicles, links, caplog, capfd):
    caplog.set_level(logging.DEBUG, logger="mavsdk")
    v = vehicles()
    await connected(links, v)
    out = capfd.readouterr().out
    assert "MAVSDK version" not in out and "\x1b[" not in out
    assert any(r.name == "mavsdk" and "MAVSDK version" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------- telemetry

async def test_telemetry_snapshot(vehicles, links):
    v = vehicles(position_ned_m=(1.0, 2.0, -3.0))
    link = await connected(links, v)
    await wait_for(lambda: link.snapshot().battery_voltage_v is not None
                   and link.snapshot().position_ned_m is not None
                   and link.snapshot().is_armable is not None)
    s = link.snapshot()
    assert s.name == "q1" and s.connected
    assert s.armed is False and s.in_air is False
    assert s.flight_mode == "HOLD" and not s.is_offboard
    assert s.landed_state == "ON_GROUND"
    assert s.position_ned_m == pytest.approx((1.0, 2.0, -3.0))
    assert s.position_enu_m == pytest.approx((2.0, 1.0, 3.0))
    assert s.attitude_q_ned == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert s.battery_voltage_v == pytest.approx(12.15, abs=1e-3)
    assert s.battery_remaining_percent == pytest.approx(87.0)
    assert s.is_armable is True
    assert 0.0 <= s.age_s < 0.5 and 0.0 <= s.position_age_s < 0.5


async def test_ages_use_the_clock_given(vehicles, links):
    now = [1000.0]
    v = vehicles()
    link = await connected(links, v, clock=lambda: now[0])
    assert link.last_setpoint_age_s() == math.inf
    await link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.5))
    now[0] += 2.5
    assert link.last_setpoint_age_s() == pytest.approx(2.5)
    await wait_for(lambda: link.snapshot().position_age_s < math.inf)
    now[0] += 10.0
    assert link.snapshot().position_age_s >= 10.0


@pytest.mark.slow
async def test_connection_lost_is_reported(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    assert link.snapshot().connected
    v.stop()
    await wait_for(lambda: not link.snapshot().connected, timeout_s=8.0)


# --------------------------------------------------------------------------- flight sequence

async def test_arm_offboard_stream_stop_disarm(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    await link.arm()
    await wait_for(lambda: link.snapshot().armed)
    sp = AttitudeSetpoint(roll_rad=0.1, pitch_rad=-0.05, yaw_rad=0.3, thrust=0.55)
    with pytest.raises(CommandFailed):                    # no setpoint yet: refused at once
        await link.start_offboard()
    await stream(link, sp, 0.3)                           # pre-stream, as PX4 wants
    await link.start_offboard()
    await wait_for(lambda: link.snapshot().is_offboard)
    t0 = time.monotonic()
    n = await stream(link, sp, 2.0)
    t_end = time.monotonic()
    await asyncio.sleep(0.2)            # the last ones through MAVSDK's server and loopback
    got = v.setpoints_since(t0)
    # none lost: every one sent arrived by the stream's end but those still in flight then (up
    # to 100 ms of them: 95 of 99 were in at the end once on the busy machine). Counted to the
    # end, not after: once the stream stops MAVSDK resends the last one at 20 Hz
    assert n >= 95 and len([s for s in got if s.t_s <= t_end]) >= n - 5
    # no stall: 5 periods (PX4 leaves OFFBOARD after COM_OF_LOSS_T, 0.5-1 s); 0.1 s failed
    # twice at 0.11-0.12 s on the busy machine, the test process's own scheduling
    assert max_gap_s(got) < 0.25
    # what arrived is the frames.py conversion of sp (MAVSDK builds q from its ZYX Euler)
    roll, pitch, yaw, thrust = to_mavsdk_attitude(sp)
    q_expected = euler_zyx_to_quat(*(math.radians(a) for a in (roll, pitch, yaw)))
    assert got[-1].q_wxyz == pytest.approx(q_expected, abs=1e-6)
    assert got[-1].thrust == pytest.approx(0.55, abs=1e-6)
    assert got[-1].target_system == v.sysid
    await link.stop_offboard()
    await wait_for(lambda: not link.snapshot().is_offboard)
    await link.land()
    await wait_for(lambda: link.snapshot().flight_mode == "LAND")
    await link.disarm()
    await wait_for(lambda: link.snapshot().armed is False)
    assert link.setpoints_sent >= n


async def test_refused_command_is_a_clear_error(vehicles, links):
    v = vehicles(denied_commands=frozenset({400}))      # MAV_CMD_COMPONENT_ARM_DISARM
    link = await connected(links, v)
    with pytest.raises(CommandFailed) as info:
        await link.arm()
    assert "q1" in str(info.value) and v.url in str(info.value) and "arm" in str(info.value)
    assert info.value.result.name == "COMMAND_DENIED"


async def test_offboard_stream_survives_gc(vehicles, links):
    """MAVSDK's 20 Hz resend continues while the link lives (the plugin stays referenced)."""
    v = vehicles()
    link = await connected(links, v)
    await link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.5))
    gc.collect()
    # the collection held the GIL, and with it the stand-in vehicle's receiver thread in this
    # process: what MAVSDK sent meanwhile is still queued (a 0.3 s collection in a long xdist
    # worker left 6 datagrams that landed in the window: 26). Let it be received first.
    await asyncio.sleep(0.3)
    t0 = time.monotonic()
    await asyncio.sleep(1.0)
    # counted by receipt time over exactly 1 s: a sleep that overruns on a busy machine adds
    # nothing
    resent = [s for s in v.setpoints_since(t0) if s.t_s < t0 + 1.0]
    assert 15 <= len(resent) <= 25, len(resent)


# --------------------------------------------------------------------------- parameters

async def test_params(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    assert await link.get_param_float("MPC_THR_HOVER") == pytest.approx(0.5)
    await link.set_param_float("MPC_THR_HOVER", 0.42)
    assert v.params["MPC_THR_HOVER"] == pytest.approx(0.42)
    assert await link.get_param_float("MPC_THR_HOVER") == pytest.approx(0.42)
    with pytest.raises(ValueError):
        await link.set_param_float("MPC_THR_HOVER", float("nan"))


async def test_unknown_param_times_out_with_our_timeout(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout) as info:
        await link.get_param_float("NO_SUCH_PARAM", timeout_s=0.5)
    assert time.monotonic() - t0 < 1.0
    assert "NO_SUCH_PARAM" in str(info.value) and "q1" in str(info.value)


# --------------------------------------------------------------------------- no starvation

@pytest.mark.parametrize("setpoint_executor", [None, "thread"])
async def test_setpoints_flow_while_slow_calls_wait(vehicles, links, setpoint_executor):
    """50 Hz keeps going while a param read of an unknown name (~3 s, MAVSDK's retries) and a
    command are in flight and the default executor is saturated by other blocking work."""
    v = vehicles()
    executor = (concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sp")
                if setpoint_executor else None)
    try:
        link = await connected(links, v, setpoint_executor=executor)
        loop = asyncio.get_running_loop()
        # other users of the default executor (the MAVSDK asyncio API uses it) hog all of it
        hogs = [loop.run_in_executor(None, time.sleep, 3.5) for _ in range(8)]
        slow = asyncio.ensure_future(link.get_param_float("NO_SUCH_PARAM"))
        arm = asyncio.ensure_future(link.arm())
        await asyncio.sleep(0)
        t0 = time.monotonic()
        call_times: list[float] = []
        sp = AttitudeSetpoint(0.0, 0.0, 0.0, 0.5)
        n = 0
        while not slow.done():
            n += await stream(link, sp, 0.2, call_times)
        got = v.setpoints_since(t0)
        results = await asyncio.gather(slow, arm, *hogs, return_exceptions=True)
        assert isinstance(results[0], LinkTimeout), results[0]
        assert results[1] is None, results[1]
        assert time.monotonic() - t0 > 2.5       # the slow calls really were slow
        assert len(got) >= n - 2
        assert max_gap_s(got) < 0.25          # a stream held by the slow calls: seconds
        assert statistics.median(call_times) < 0.005
    finally:
        if executor:
            executor.shutdown(wait=True)


# --------------------------------------------------------------------------- input checks

async def test_non_finite_setpoints_and_poses_are_rejected(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    t0 = time.monotonic()
    for bad in (AttitudeSetpoint(float("nan"), 0.0, 0.0, 0.5),
                AttitudeSetpoint(0.0, 0.0, float("inf"), 0.5),
                AttitudeSetpoint(0.0, 0.0, 0.0, float("nan")),
                AttitudeSetpoint(0.0, 0.0, 0.0, 1.5)):
        with pytest.raises(ValueError):
            await link.send_attitude(bad)
    with pytest.raises(ValueError):
        await link.send_vision_pose(1, (0.0, float("nan"), 0.0), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        await link.send_vision_pose(1, (0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 0.0))
    await asyncio.sleep(0.2)
    assert link.setpoints_rejected == 4 and link.setpoints_sent == 0
    assert link.last_setpoint_age_s() == math.inf
    assert v.setpoints_since(t0) == [] and v.vision_since(t0) == []


# --------------------------------------------------------------------------- mocap

async def test_vision_pose_reaches_the_right_vehicle_only(vehicles, links):
    v1, v2 = vehicles(sysid=1), vehicles(sysid=2)
    l1, l2 = await asyncio.gather(connected(links, v1, "q1"), connected(links, v2, "q2"))
    assert (l1.system_id, l2.system_id) == (1, 2)
    p1, p2 = (1.0, 2.0, 3.0), (-4.0, 5.0, 0.5)
    q1 = quat_normalize((0.9, 0.1, -0.2, 0.3))
    q2 = quat_normalize((0.5, 0.5, 0.5, 0.5))
    t0 = time.monotonic()
    for k in range(25):                       # 0.5 s at 50 Hz
        await l1.send_vision_pose(1_000_000 + k * 20_000, p1, q1)
        await l2.send_vision_pose(2_000_000 + k * 20_000, p2, q2)
        await asyncio.sleep(0.02)
    # every pose arrives (loopback), however late the stand-in's thread gets to it
    await wait_for(lambda: len(v1.vision_since(t0)) >= 25 and len(v2.vision_since(t0)) >= 25)
    for v, p, q, t_base in ((v1, p1, q1, 1_000_000), (v2, p2, q2, 2_000_000)):
        got = v.vision_since(t0)
        assert len(got) == 25
        for rec in got:
            m = rec.msg
            # the message EKF2 fuses (a NED pose), not ODOMETRY in LOCAL_FRD (heading never
            # aligned without a magnetometer) nor MOCAP_NED (dropped)
            assert rec.kind == "VISION_POSITION_ESTIMATE"
            assert t_base <= m.usec < t_base + 1_000_000            # never the other's
            assert (m.x, m.y, m.z) == pytest.approx(enu_to_ned(p), abs=1e-5)
            # the Euler angles PX4 rebuilds its quaternion from are the NED/FRD attitude
            q_ned = quat_normalize(quat_enu_flu_to_ned_frd(q))
            q_got = quat_normalize(euler_zyx_to_quat(m.roll, m.pitch, m.yaw))
            assert q_got == pytest.approx(q_ned, abs=1e-5)
            assert math.isnan(m.covariance[0])
    assert l1.vision_sent == 25 and l2.vision_sent == 25


# --------------------------------------------------------------------------- teardown

async def test_close_is_idempotent_and_final(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    await link.close()
    await link.close()
    assert not link.snapshot().connected
    with pytest.raises(LinkError):
        await link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.5))
    with pytest.raises(LinkError):
        await link.connect(1.0)
    n = len(v.setpoints)
    await asyncio.sleep(0.3)
    assert len(v.setpoints) == n


async def test_close_while_a_param_read_is_in_flight(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    pending = asyncio.ensure_future(link.get_param_float("NO_SUCH_PARAM"))
    await asyncio.sleep(0.2)
    await link.close()
    with pytest.raises(LinkTimeout):
        await pending


async def test_land_now_threadsafe_works_while_the_loop_is_stuck(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    await link.arm()
    await stream(link, AttitudeSetpoint(0.0, 0.0, 0.0, 0.5), 0.3)
    await link.start_offboard()
    await wait_for(lambda: v.main_mode == 6)
    sent: list[bool] = []

    def watchdog() -> None:
        time.sleep(0.2)
        sent.append(link.land_now_threadsafe())

    th = threading.Thread(target=watchdog)
    th.start()
    time.sleep(1.0)                 # the event loop hangs; MAVSDK keeps resending at 20 Hz
    th.join()
    assert sent == [True]
    assert v.main_mode == 4 and v.sub_mode == 6          # AUTO.LAND, reached without the loop
    await link.close()
    assert link.land_now_threadsafe() is False


async def test_armed_and_mode_known_right_after_connect(vehicles, links):
    v = vehicles()
    link = await connected(links, v)
    s = link.snapshot()
    assert s.armed is False and s.flight_mode == "HOLD"
