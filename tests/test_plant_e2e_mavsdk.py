"""End to end with the real client: MAVSDK 4 (`mavsdk.asyncio`) flies `sitl-plant`.

The plant runs as a child process (the `sitl-plant` console script) on free loopback ports;
MAVSDK connects with udpin:// exactly as to PX4 SITL. Bounded, generous timeouts: these must
pass on a loaded 2-core CI machine.
"""

from __future__ import annotations

import asyncio
import math
import os
import subprocess
import sys
import textwrap
import time

import pytest

from offboard.core.frames import enu_to_ned, euler_enu_flu_to_ned_frd, quat_to_euler_zyx
from suite_deps import need_module
from test_plant_e2e_helpers import REPO, PlantProcess, route_mavsdk_log, wait_until

need_module("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.plugins.action import ActionError  # noqa: E402
from mavsdk.asyncio.plugins.mocap import (AngleBody, Covariance, MocapAsync,  # noqa: E402
                                          PositionBody, VisionPositionEstimate)
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import (FlightMode, LandedState,  # noqa: E402
                                              TelemetryAsync)

pytestmark = pytest.mark.e2e

HOVER = 0.522  # MPC_THR_HOVER 0.5 for 0.5 kg, plus the 22 g load


class Vehicle:
    """One MAVSDK instance and link per vehicle (FACTS.md: no vehicle sees another's pose)."""

    def __init__(self, url: str):
        self.url = url
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(
            ComponentType.GROUND_STATION))

    async def connect(self, timeout_s: float = 20.0):
        await self.mavsdk.add_any_connection(self.url)
        self.system = await self.mavsdk.first_autopilot(timeout_s=timeout_s)
        assert self.system is not None, f"no autopilot on {self.url}"
        self.tel = TelemetryAsync(self.system)
        self.act = ActionAsync(self.system)
        self.off = OffboardAsync(self.system)  # one per system, kept referenced
        self.param = ParamAsync(self.system)
        self.mocap = MocapAsync(self.system)
        return self

    async def until(self, what, pred, timeout_s: float = 10.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            value = await what()
            if pred(value):
                return value
            await asyncio.sleep(0.05)
        raise AssertionError(f"{self.url}: condition not met, last value {value!r}")

    async def fly_altitude(self, z_ref_fn, duration_s: float, roll_deg_fn=lambda t: 0.0,
                           yaw_deg: float = 0.0, stop_when=None):
        """Attitude setpoints at 20 Hz: level (or rolled), thrust from a PD on altitude read
        back from the vehicle's LOCAL_POSITION_NED."""
        t0 = time.monotonic()
        while True:
            t = time.monotonic() - t0
            if t > duration_s:
                return False
            pv = await self.tel.position_velocity_ned()
            z, vz = -pv.position.down_m, -pv.velocity.down_m_s
            z_ref, vz_ref = z_ref_fn(t)
            thrust = HOVER + 0.12 * (z_ref - z) + 0.2 * (vz_ref - vz)
            thrust = min(max(thrust, 0.3), 0.75)
            await self.off.set_attitude(Attitude(roll_deg_fn(t), 0.0, yaw_deg, thrust))
            if stop_when is not None and await stop_when():
                return True
            await asyncio.sleep(0.05)

    async def land(self, yaw_deg: float = 0.0, timeout_s: float = 15.0):
        async def on_ground():
            return await self.tel.landed_state() == LandedState.ON_GROUND
        landed = await self.fly_altitude(lambda t: (max(0.0, 0.6 - 0.4 * t) - 0.3, -0.4),
                                         timeout_s, yaw_deg=yaw_deg, stop_when=on_ground)
        assert landed, f"{self.url}: did not land"

    def close(self):
        self.mavsdk.destroy()


def ramp(z1: float, t_ramp: float):
    return lambda t: (z1 * min(1.0, t / t_ramp), z1 / t_ramp if t < t_ramp else 0.0)


def _ok_counters(c: dict) -> None:
    for k in ("bad_crc", "garbage", "truncated", "other_target", "handler_errors",
              "setpoint_nan", "setpoint_bad_q", "thrust_clamped"):
        assert c[k] == 0, (k, c)


@pytest.mark.timeout(150)
async def test_mavsdk_connects_reads_telemetry_arms_flies_offboard_and_disarms(tmp_path):
    route_mavsdk_log()
    with PlantProcess(1, tmp_dir=tmp_path) as plant:
        v = await Vehicle(plant.url(0)).connect()
        stop = asyncio.Event()
        feeder = asyncio.create_task(_feed_vision(plant, [v], stop))   # the lab's mocap
        try:
            # telemetry, as from PX4 SITL
            await v.until(v.tel.flight_mode, lambda m: m == FlightMode.HOLD)
            assert await v.tel.armed() is False
            await v.until(v.tel.landed_state, lambda s: s == LandedState.ON_GROUND)
            # a local position once the vision is fused; not armable in Hold (as PX4 without
            # GPS: Hold needs a global position)
            h = await v.until(v.tel.health, lambda h: h.is_local_position_ok
                              and h.is_home_position_ok)
            assert not h.is_armable
            # MAVSDK answers NaN until its first ATTITUDE has arrived (seen once on a busy machine)
            att = await v.until(v.tel.attitude_euler, lambda a: math.isfinite(a.roll_deg))
            assert abs(att.roll_deg) < 0.5 and abs(att.yaw_deg - 90.0) < 0.5  # ENU yaw 0
            pv = await v.tel.position_velocity_ned()
            assert abs(pv.position.down_m) < 0.01
            bat = await v.until(v.tel.battery, lambda b: math.isfinite(b.remaining_percent))
            assert bat.remaining_percent > 50 and 10.0 < bat.voltage_v < 13.0
            assert await v.param.get_param_float("MPC_THR_HOVER") == pytest.approx(0.5)
            assert await v.param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            assert await v.param.get_param_int("COM_OBL_RC_ACT") == 4
            assert await v.param.get_param_int("EKF2_EV_CTRL") == 15   # a lab's PX4's
            await v.param.set_param_float("MPC_LAND_SPEED", 0.9)
            assert await v.param.get_param_float("MPC_LAND_SPEED") == pytest.approx(0.9)
            await v.param.set_param_int("COM_OBL_RC_ACT", 5)
            assert await v.param.get_param_int("COM_OBL_RC_ACT") == 5
            await v.param.set_param_int("COM_OBL_RC_ACT", 4)
            # pre-stream setpoints, offboard, arm (PX4 without GPS denies arming in Hold)
            with pytest.raises(ActionError):
                await v.act.arm()
            await v.off.set_attitude(Attitude(0.0, 0.0, 90.0, 0.0))
            assert await asyncio.to_thread(wait_until, lambda: (
                plant.vehicle(0)["vision"]["flowing_s"] or 0) > 1.1, 15.0, 0.1)
            await v.off.start()
            await v.until(v.tel.flight_mode, lambda m: m == FlightMode.OFFBOARD)
            await v.act.arm()
            await v.until(v.tel.armed, bool)
            assert plant.vehicle(0)["mode"] == "OFFBOARD"
            # climb to 1.2 m, then a 5 deg roll for a second (the inner loop follows)
            await v.fly_altitude(ramp(1.2, 2.5), 4.0, yaw_deg=90.0)
            truth = plant.ctl("truth")["vehicles"][0]
            assert truth["position_m"][2] > 0.8, truth
            pv = await v.tel.position_velocity_ned()
            assert (pv.position.north_m, pv.position.east_m, pv.position.down_m) == \
                pytest.approx(enu_to_ned(truth["position_m"]), abs=0.15)
            rolls = []

            async def roll_seen():
                rolls.append((await v.tel.attitude_euler()).roll_deg)
                return False
            await v.fly_altitude(lambda t: (1.2, 0.0), 1.5, yaw_deg=90.0,
                                 roll_deg_fn=lambda t: 5.0 if t < 1.0 else 0.0,
                                 stop_when=roll_seen)
            assert max(rolls) == pytest.approx(5.0, abs=1.0)
            # down, stop (Hold on the ground), disarm
            await v.land(yaw_deg=90.0)
            await v.off.stop()
            await v.until(v.tel.flight_mode, lambda m: m == FlightMode.HOLD)
            await v.act.disarm()
            await v.until(v.tel.armed, lambda a: not a)
            st = plant.vehicle(0)
            assert not st["armed"] and st["landed"] and st["failsafe"] is None
            assert st["counters"]["setpoints"] > 100
            _ok_counters(st["counters"])
            full = plant.ctl("status")
            assert full["plant"]["nonfinite_states"] == 0
        finally:
            stop.set()
            await feeder
            v.close()


_CLIENT = textwrap.dedent("""
    import asyncio, sys, time
    sys.path.insert(0, {tests!r})
    from test_plant_e2e_helpers import route_mavsdk_log
    from test_plant_e2e_mavsdk import Vehicle, ramp
    route_mavsdk_log()

    async def main():
        v = await Vehicle({url!r}).connect()
        await v.act.arm()
        await v.off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.3))
        await asyncio.sleep(0.3)
        await v.off.start()
        await v.fly_altitude(ramp(1.5, 2.5), 3.5)
        print("FLYING", flush=True)
        await v.fly_altitude(lambda t: (1.5, 0.0), 3600.0)

    from mavsdk.asyncio.plugins.offboard import Attitude
    asyncio.run(main())
""")


@pytest.mark.timeout(150)
def test_killed_client_vehicle_lands_within_com_of_loss_t_plus_half_a_second(tmp_path):
    with PlantProcess(1, args=("--no-px4-arming-checks",), tmp_dir=tmp_path) as plant:
        code = _CLIENT.format(tests=str(REPO / "tests"), url=plant.url(0))
        client = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                  env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            line = ""
            end = time.monotonic() + 60
            while time.monotonic() < end and "FLYING" not in line:
                line = client.stdout.readline()
                if not line and client.poll() is not None:
                    break
            assert "FLYING" in line, "client did not take off"
            z0 = plant.ctl("truth")["vehicles"][0]["position_m"][2]
            assert z0 > 1.0 and plant.vehicle(0)["mode"] == "OFFBOARD"
            client.kill()  # SIGKILL: no goodbye, MAVSDK's resend thread dies with it
            t_kill = time.monotonic()
            client.wait(10)
            assert wait_until(lambda: plant.vehicle(0)["mode"] == "AUTO.LAND", 5.0, 0.01)
            delay = time.monotonic() - t_kill
            print(f"offboard loss -> AUTO.LAND {delay:.3f} s after the client was killed")
            assert delay <= 1.0 + 0.5  # COM_OF_LOSS_T + 0.5 s
            st = plant.vehicle(0)
            assert st["failsafe"] == "offboard signal lost" and st["armed"]
            # descends and disarms on the ground (about 1.5 m at 0.7 m/s, + COM_DISARM_LAND)
            assert wait_until(lambda: not plant.vehicle(0)["armed"], 20.0, 0.1)
            truth = plant.ctl("truth")["vehicles"][0]
            assert truth["on_ground"] and truth["position_m"][2] == 0.0
            assert plant.vehicle(0)["landed"]
        finally:
            if client.poll() is None:
                client.kill()
                client.wait(5)


async def _feed_vision(plant: PlantProcess, vehicles: list[Vehicle], stop: asyncio.Event):
    """Each client sends ITS vehicle's true pose (from the control port) as
    VISION_POSITION_ESTIMATE, NED, 30 Hz; the plant records it against the truth."""
    nan = float("nan")
    while not stop.is_set():
        truth = await asyncio.to_thread(plant.ctl, "truth")
        t_us = int(time.time() * 1e6)
        for i, v in enumerate(vehicles):
            tv = truth["vehicles"][i]
            n, e, d = enu_to_ned(tv["position_m"])
            roll, pitch, yaw = euler_enu_flu_to_ned_frd(*quat_to_euler_zyx(tv["q_wxyz"]))
            await v.mocap.set_vision_position_estimate(VisionPositionEstimate(
                t_us, PositionBody(n, e, d), AngleBody(roll, pitch, yaw), Covariance([nan])))
        await asyncio.sleep(0.03)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("n", [2, 4])
async def test_vehicles_at_once_each_gets_only_its_own_commands_and_pose(tmp_path, n):
    """n vehicles, n MAVSDK instances; vision fusion on (EKF2_EV_CTRL=15, the plant's own) so
    OFFBOARD and arming wait for a second of each vehicle's own pose. Each flies its own
    heading."""
    route_mavsdk_log()
    with PlantProcess(n, tmp_dir=tmp_path) as plant:
        vehicles = [Vehicle(plant.url(i)) for i in range(n)]
        stop = asyncio.Event()
        feeder = None
        try:
            await asyncio.gather(*(v.connect() for v in vehicles))
            ids = [await v.system.get_system_id() for v in vehicles]
            assert ids == list(range(1, n + 1))
            feeder = asyncio.create_task(_feed_vision(plant, vehicles, stop))
            yaws_ned = [15.0 + 25.0 * i for i in range(n)]
            # as PX4 without GPS wants it: vision fused, setpoints, OFFBOARD, then arm
            for v, yaw in zip(vehicles, yaws_ned):
                await v.off.set_attitude(Attitude(0.0, 0.0, yaw, 0.0))
            assert await asyncio.to_thread(wait_until, lambda: all(
                (s["vision"]["flowing_s"] or 0) > 1.1 for s in plant.ctl("status")["vehicles"]),
                15.0, 0.1)
            for v, yaw in zip(vehicles, yaws_ned):
                await v.off.set_attitude(Attitude(0.0, 0.0, yaw, 0.0))
                await v.off.start()
            for v in vehicles:
                await v.until(v.tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, 15.0)
                await v.act.arm()
            for v, yaw in zip(vehicles, yaws_ned):
                await v.off.set_attitude(Attitude(0.0, 0.0, yaw, 0.3))
            # low hover (cables stay slack): each vehicle turns to its own heading
            await asyncio.gather(*(v.fly_altitude(ramp(0.5, 1.5), 4.0, yaw_deg=yaw)
                                   for v, yaw in zip(vehicles, yaws_ned)))
            truth = await asyncio.to_thread(plant.ctl, "truth")
            for i, (tv, yaw) in enumerate(zip(truth["vehicles"], yaws_ned)):
                assert tv["position_m"][2] > 0.25, (i, tv)
                yaw_enu = math.degrees(quat_to_euler_zyx(tv["q_wxyz"])[2])
                assert (90.0 - yaw) == pytest.approx(yaw_enu, abs=3.0), (i, yaw_enu)
            await asyncio.gather(*(v.land(yaw_deg=yaw) for v, yaw in zip(vehicles, yaws_ned)))
            for v in vehicles:
                await v.off.stop()
                await v.act.disarm()
            status = await asyncio.to_thread(plant.ctl, "status")
            for i, st in enumerate(status["vehicles"]):
                _ok_counters(st["counters"])
                vis = st["vision"]
                assert vis["accepted"] > 60 and not vis["rejected"], (i, vis)
                # its own pose only: another vehicle is >= 0.7 m away (0.3 m leaves room for
                # a pose delayed by a stalled client loop on a busy machine)
                assert vis["max_error_m"] < 0.3, (i, vis)
                assert st["counters"]["setpoints"] > 50
            assert status["plant"]["nonfinite_states"] == 0
            print(f"{n} vehicles: slip {status['slip']}, cpu {status['cpu_fraction']:.2f}")
        finally:
            stop.set()
            if feeder is not None:
                await asyncio.wait_for(asyncio.gather(feeder, return_exceptions=True), 10)
            for v in vehicles:
                v.close()
