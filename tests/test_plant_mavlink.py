"""The plant's PX4-like MAVLink behaviour, without sockets: `VehicleProtocol` driven by time.

Frames are built with pymavlink as a ground station (245/190) would send them and fed through
`handle_datagram`, so parsing is covered too. Where flight matters the real model is stepped
alongside (a lockstep loop, no clock).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.core.frames import enu_to_ned, euler_zyx_to_quat, quat_enu_flu_to_ned_frd
from sitl_plant.mavlink_protocol import (MODE_HOLD, MODE_LAND, MODE_OFFBOARD, ParamStore,
                                         ProtocolConfig, VehicleProtocol, px4_custom_mode)
from sitl_plant.model import AttitudeTarget, Plant, PlantParams

pytestmark = pytest.mark.timeout(60)

LEVEL = (1.0, 0.0, 0.0, 0.0)


@dataclass
class FakeState:
    position_m: tuple = (0.0, 0.0, 0.0)
    velocity_m_s: tuple = (0.0, 0.0, 0.0)
    q_wxyz: tuple = LEVEL
    omega_rad_s: tuple = (0.0, 0.0, 0.0)
    on_ground: bool = True


GROUND = FakeState()
AIR = FakeState(position_m=(0.0, 0.0, 2.0), on_ground=False)


class Gcs:
    """Builds frames from a ground station (sysid 245, compid 190 like MAVSDK)."""

    def __init__(self, sysid: int = 245, compid: int = 190):
        self.mav = mavlink.MAVLink(None, sysid, compid)

    def frame(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def command(self, command, *params, target=1):
        p = list(params) + [0.0] * (7 - len(params))
        return self.frame(mavlink.MAVLink_command_long_message(target, 1, command, 0, *p))

    def attitude(self, q=LEVEL, thrust=0.5, mask=7, target=1):
        return self.frame(mavlink.MAVLink_set_attitude_target_message(
            0, target, 1, mask, list(q), 0.0, 0.0, 0.0, thrust))

    def set_mode(self, main, sub=0, target=1):
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 129, main, sub, target=target)

    def arm(self, arm=True, force=False, target=1):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0,
                            21196.0 if force else 0.0, target=target)


def vision_up_to(proto, gcs, t, state):
    """1.2 s of VISION_POSITION_ESTIMATE at 50 Hz ending at `t`, at the state's pose."""
    n, e, d = enu_to_ned(state.position_m)
    for k in range(61):
        tk = t - 1.2 + 0.02 * k
        proto.handle_datagram(tk, gcs.frame(mavlink.MAVLink_vision_position_estimate_message(
            int(max(tk, 0.0) * 1e6), n, e, d, 0.0, 0.0, 0.0, [float("nan")] + [0.0] * 20)),
            state)


def ready(proto, gcs, t, state=None, thrust=0.5):
    """What PX4 needs before it arms without GPS (as the stand-in now insists): vision fused
    for a second up to `t` (50 Hz, at the state's pose), setpoints flowing, OFFBOARD."""
    state = state or GROUND
    vision_up_to(proto, gcs, t, state)
    proto.handle_datagram(t, gcs.attitude(LEVEL, thrust), state)
    r = proto.handle_datagram(t, gcs.set_mode(6), state)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED, texts(r)


def types(msgs):
    return [m.get_type() for m in msgs]


def ack(msgs, command):
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command]
    assert len(acks) == 1, types(msgs)
    return acks[0]


def texts(msgs):
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def run(proto, t0, t1, state, dt=0.002, each=None):
    """update() every dt from t0 to t1; returns all messages."""
    out = []
    n = int(round((t1 - t0) / dt))
    for k in range(n + 1):
        t = t0 + k * dt
        if each is not None:
            out += each(t)
        out += proto.update(t, state)
    return out


# ------------------------------------------------------------------------------ identity
def test_identity_heartbeat_px4_custom_mode_and_ids_on_the_wire():
    proto = VehicleProtocol(2)
    out = proto.update(0.0, GROUND)
    hb = [m for m in out if m.get_type() == "HEARTBEAT"][0]
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    parser = mavlink.MAVLink(None)
    back = parser.parse_buffer(proto.pack(hb))[0]
    assert (back.get_srcSystem(), back.get_srcComponent()) == (3, 1)
    assert back.get_header().incompat_flags == 0 and proto.pack(hb)[0] == 0xFD  # MAVLink 2


def test_heartbeat_once_a_second_and_at_once_on_state_change_or_new_peer():
    proto = VehicleProtocol(0)
    out = run(proto, 0.0, 3.0, GROUND)
    assert types(out).count("HEARTBEAT") == 4  # t = 0, 1, 2, 3
    assert types(proto.new_peer(3.1, GROUND)) == ["HEARTBEAT", "HOME_POSITION"]
    gcs = Gcs()
    ready(proto, gcs, 3.2)
    proto.update(3.2, GROUND)   # the heartbeat of the mode change
    proto.handle_datagram(3.2, gcs.arm(), GROUND)
    out = proto.update(3.202, GROUND)
    hbs = [m for m in out if m.get_type() == "HEARTBEAT"]
    assert len(hbs) == 1 and hbs[0].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_telemetry_rates_are_px4_like_and_set_message_interval_changes_them():
    proto = VehicleProtocol(0)
    out = run(proto, 0.0, 1.999, GROUND, dt=0.001)
    counts = {t: types(out).count(t) for t in set(types(out))}
    assert counts["ATTITUDE"] == 200
    assert counts["ATTITUDE_QUATERNION"] == 100
    assert counts["LOCAL_POSITION_NED"] == 60
    assert counts["EXTENDED_SYS_STATE"] == 10
    assert counts["SYS_STATUS"] == 10
    assert counts["HOME_POSITION"] == 1
    gcs = Gcs()
    r = proto.handle_datagram(2.0, gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                               mavlink.MAVLINK_MSG_ID_ATTITUDE, 200000), GROUND)
    assert ack(r, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == mavlink.MAV_RESULT_ACCEPTED
    out = run(proto, 2.0, 2.999, GROUND, dt=0.001)
    assert types(out).count("ATTITUDE") == 5
    r = proto.handle_datagram(3.0, gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                               mavlink.MAVLINK_MSG_ID_ATTITUDE, -1), GROUND)
    assert ack(r, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == mavlink.MAV_RESULT_ACCEPTED
    assert "ATTITUDE" not in types(run(proto, 3.0, 4.0, GROUND))
    r = proto.handle_datagram(4.0, gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 1e5),
                              GROUND)  # GLOBAL_POSITION_INT: not produced here
    assert ack(r, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == mavlink.MAV_RESULT_DENIED


def test_telemetry_goes_through_the_ned_frd_conversions():
    proto = VehicleProtocol(0)
    yaw_enu = math.radians(30.0)  # 30 deg left of east = 60 deg from north
    q = euler_zyx_to_quat(0.0, 0.0, yaw_enu)
    state = FakeState(position_m=(1.0, 2.0, 3.0), velocity_m_s=(0.1, 0.2, -0.3), q_wxyz=q,
                      omega_rad_s=(0.01, 0.02, 0.03), on_ground=False)
    out = proto.update(0.0, state)
    att = [m for m in out if m.get_type() == "ATTITUDE"][0]
    assert math.degrees(att.yaw) == pytest.approx(60.0, abs=1e-4)
    assert att.rollspeed == pytest.approx(0.01) and att.pitchspeed == pytest.approx(-0.02)
    assert att.yawspeed == pytest.approx(-0.03)
    lp = [m for m in out if m.get_type() == "LOCAL_POSITION_NED"][0]
    assert (lp.x, lp.y, lp.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx((0.2, 0.1, 0.3))
    aq = [m for m in out if m.get_type() == "ATTITUDE_QUATERNION"][0]
    assert (aq.q1, aq.q2, aq.q3, aq.q4) == pytest.approx(quat_enu_flu_to_ned_frd(q), abs=1e-6)


def test_request_message_autopilot_version_home_and_unsupported_commands():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    r = proto.handle_datagram(0.0, gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148), GROUND)
    assert ack(r, mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED
    av = [m for m in r if m.get_type() == "AUTOPILOT_VERSION"][0]
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    r = proto.handle_datagram(0.1, gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242), GROUND)
    home = [m for m in r if m.get_type() == "HOME_POSITION"][0]
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0))
    assert home.latitude == pytest.approx(473977420, abs=2)
    # the ACK is addressed to the sender
    a = ack(r, mavlink.MAV_CMD_REQUEST_MESSAGE)
    assert (a.target_system, a.target_component) == (245, 190)
    r = proto.handle_datagram(0.2, gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 395), GROUND)
    assert ack(r, mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_UNSUPPORTED
    r = proto.handle_datagram(0.3, gcs.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_REPOSITION).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert proto.counters["commands_unsupported"] == 2


def test_commands_with_nan_params_as_mavsdk_sends_them():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    nan = float("nan")
    ready(proto, gcs, 0.0)
    r = proto.handle_datagram(0.0, gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, nan,
                                               nan, nan, nan, nan, nan), GROUND)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    assert proto.armed


# ------------------------------------------------------------------------------ targets
def test_messages_for_another_system_or_component_are_ignored_and_counted():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    assert proto.handle_datagram(0.0, gcs.arm(target=2), GROUND) == []
    assert not proto.armed
    assert proto.handle_datagram(0.0, gcs.attitude(thrust=0.9, target=2), GROUND) == []
    proto.handle_datagram(0.0, gcs.frame(mavlink.MAVLink_command_long_message(
        1, 99, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)), GROUND)
    assert not proto.armed
    assert proto.counters["other_target"] == 3
    assert proto.counters["setpoints"] == 0
    # broadcast (0) is for everyone
    ready(proto, gcs, 0.1)
    r = proto.handle_datagram(0.1, gcs.arm(target=0), GROUND)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED


# ------------------------------------------------------------------------------ arming
def test_arm_refused_with_reason_when_not_level():
    proto = VehicleProtocol(0)
    tilted = FakeState(q_wxyz=euler_zyx_to_quat(math.radians(25), 0.0, 0.0))
    ready(proto, Gcs(), 0.0, tilted)
    r = proto.handle_datagram(0.0, Gcs().arm(), tilted)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED
    assert any("not level" in t for t in texts(r))
    assert not proto.armed
    sys_status = [m for m in proto.update(0.01, tilted) if m.get_type() == "SYS_STATUS"][0]
    assert not sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    sys_status = [m for m in proto.update(0.5, GROUND) if m.get_type() == "SYS_STATUS"][0]
    assert sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK


def test_disarm_refused_in_the_air_unless_forced():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    proto.update(0.0, GROUND)
    ready(proto, gcs, 0.0)
    proto.handle_datagram(0.0, gcs.arm(), GROUND)
    run(proto, 0.0, 0.5, AIR, each=lambda t: proto.handle_datagram(t, gcs.attitude(), AIR))
    r = proto.handle_datagram(0.5, gcs.arm(False), AIR)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED
    assert any("not landed" in t for t in texts(r))
    r = proto.handle_datagram(0.6, gcs.arm(False, force=True), AIR)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    assert not proto.armed


def test_auto_disarm_when_armed_on_the_ground_without_take_off():
    proto = VehicleProtocol(0, ProtocolConfig(params={"COM_DISARM_PRFLT": 3.0}))
    gcs = Gcs()
    ready(proto, gcs, 0.0, thrust=0.0)
    proto.handle_datagram(0.0, gcs.arm(), GROUND)
    sp = {"t": 0.0}

    def setpoints(t):   # idle setpoints in OFFBOARD: no offboard loss, no take-off
        if t - sp["t"] >= 0.05:
            sp["t"] = t
            return proto.handle_datagram(t, gcs.attitude(LEVEL, 0.0), GROUND)
        return []
    run(proto, 0.0, 2.9, GROUND, each=setpoints)
    assert proto.armed
    out = run(proto, 2.9, 3.1, GROUND, each=setpoints)
    assert not proto.armed
    assert any("preflight" in t for t in texts(out))


# ------------------------------------------------------------------------------ offboard
def test_offboard_needs_flowing_setpoints_as_px4():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    r = proto.handle_datagram(0.0, gcs.set_mode(6), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_DENIED
    assert any("no setpoints" in t for t in texts(r))
    vision_up_to(proto, gcs, 1.0, GROUND)
    proto.handle_datagram(1.0, gcs.attitude(), GROUND)
    r = proto.handle_datagram(1.01, gcs.set_mode(6), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    assert proto.mode == MODE_OFFBOARD
    # a stale stream (older than 0.5 s, i.e. slower than 2 Hz) does not count
    proto.handle_datagram(2.0, gcs.set_mode(4, 3), GROUND)
    vision_up_to(proto, gcs, 3.6, GROUND)
    proto.handle_datagram(3.0, gcs.attitude(), GROUND)
    r = proto.handle_datagram(3.6, gcs.set_mode(6), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_DENIED


def test_offboard_with_vision_fusion_needs_a_second_of_vision_pose():
    proto = VehicleProtocol(0, ProtocolConfig(params={"EKF2_EV_CTRL": 15}))
    gcs = Gcs()

    def vision(t):
        return proto.handle_datagram(t, gcs.frame(mavlink.MAVLink_vision_position_estimate_message(
            int(t * 1e6), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [float("nan")] + [0.0] * 20)), GROUND)

    t = 0.0
    while t < 0.8:
        vision(t)
        proto.handle_datagram(t, gcs.attitude(), GROUND)
        t += 0.02
    r = proto.handle_datagram(t, gcs.set_mode(6), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_DENIED
    assert any("vision" in x for x in texts(r))
    while t < 1.1:
        vision(t)
        proto.handle_datagram(t, gcs.attitude(), GROUND)
        t += 0.02
    r = proto.handle_datagram(t, gcs.set_mode(6), GROUND)
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED


def test_attitude_target_goes_to_the_model_in_enu_flu_with_thrust():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    q_ned = euler_zyx_to_quat(0.0, 0.0, math.radians(90.0))  # nose east in NED/FRD
    vision_up_to(proto, gcs, 0.0, GROUND)
    proto.handle_datagram(0.0, gcs.attitude(q_ned, 0.6), GROUND)
    proto.handle_datagram(0.01, gcs.set_mode(6), GROUND)
    proto.handle_datagram(0.01, gcs.arm(), GROUND)
    proto.update(0.02, GROUND)
    q, thrust = proto.target
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)  # nose east = ENU yaw 0
    assert thrust == pytest.approx(0.6)
    # throttle-ignore keeps the thrust; thrust_body (bit 32) takes -z
    proto.handle_datagram(0.03, gcs.attitude(q_ned, 0.0, mask=7 | 64), GROUND)
    assert proto.target[1] == pytest.approx(0.6)
    proto.handle_datagram(0.04, _with_thrust_body(gcs, q_ned, (0.0, 0.0, -0.42)), GROUND)
    assert proto.target[1] == pytest.approx(0.42, abs=1e-6)


def _with_thrust_body(gcs: Gcs, q, thrust_body) -> bytes:
    """SET_ATTITUDE_TARGET with the thrust_body extension (pymavlink 2.4.50 lacks it)."""
    base = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7 | 32, list(q), 0, 0, 0, 0.0)
    frame = bytearray(base.pack(gcs.mav))
    payload = bytes(frame[10:10 + frame[1]]).ljust(39, b"\0") + struct.pack("<3f", *thrust_body)
    header = bytearray(frame[:10])
    header[1] = len(payload)
    crc = mavlink.x25crc(bytes(header[1:]) + payload)
    crc.accumulate(bytes([mavlink.MAVLink_set_attitude_target_message.crc_extra]))
    return bytes(header) + payload + struct.pack("<H", crc.crc)


def test_bad_setpoints_nan_quaternion_and_thrust_outside_0_1():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    nan = float("nan")
    proto.handle_datagram(0.0, gcs.attitude((nan, 0, 0, 0), 0.5), GROUND)
    proto.handle_datagram(0.0, gcs.attitude(LEVEL, nan), GROUND)
    proto.handle_datagram(0.0, gcs.attitude((0.0, 0.0, 0.0, 0.0), 0.5), GROUND)
    assert proto.counters["setpoint_nan"] == 2
    assert proto.counters["setpoint_bad_q"] == 1
    assert not proto.setpoints_flowing(0.0)  # refused setpoints do not feed the stream
    vision_up_to(proto, gcs, 0.1, GROUND)
    proto.handle_datagram(0.1, gcs.attitude(LEVEL, 1.7), GROUND)
    proto.handle_datagram(0.1, gcs.set_mode(6), GROUND)
    proto.handle_datagram(0.1, gcs.arm(), GROUND)
    proto.update(0.11, GROUND)
    assert proto.target[1] == 1.0
    proto.handle_datagram(0.12, gcs.attitude(LEVEL, -0.3), GROUND)
    assert proto.target[1] == 0.0
    assert proto.counters["thrust_clamped"] == 2
    # rate-only setpoints (attitude ignored) are not flown
    proto.handle_datagram(0.13, gcs.attitude(LEVEL, 0.5, mask=128), GROUND)
    assert proto.counters["setpoint_unsupported"] == 1 and proto.target[1] == 0.0


def test_offboard_loss_failsafe_lands_after_com_of_loss_t():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    t = 0.0
    ready(proto, gcs, t, thrust=0.6)
    proto.handle_datagram(t, gcs.arm(), GROUND)
    last_sp = 0.0
    out = []
    while t < 2.0:  # setpoints at 20 Hz, vehicle in the air
        if t - last_sp >= 0.05:
            proto.handle_datagram(t, gcs.attitude(LEVEL, 0.5), AIR)
            last_sp = t
        out += proto.update(t, AIR)
        t = round(t + 0.002, 6)
    assert proto.mode == MODE_OFFBOARD and proto.failsafe is None
    switched = None
    while t < 4.0:  # the client dies: no more setpoints
        out = proto.update(t, AIR)
        if switched is None and proto.mode == MODE_LAND:
            switched = t
            assert any("offboard" in x.lower() for x in texts(out))
            hb = [m for m in out if m.get_type() == "HEARTBEAT"]
            assert hb and hb[0].custom_mode == px4_custom_mode(4, 6)
        t = round(t + 0.002, 6)
    assert switched is not None
    assert switched - last_sp == pytest.approx(1.0, abs=0.003)  # COM_OF_LOSS_T
    assert proto.failsafe == "offboard signal lost"
    # arming is refused while the failsafe is latched; a mode change takes over
    proto._disarm(t, "test")
    r = proto.handle_datagram(t, gcs.arm(), GROUND)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED
    assert any("failsafe" in x for x in texts(r))
    proto.handle_datagram(t, gcs.set_mode(4, 3), GROUND)
    assert proto.failsafe is None


@pytest.mark.parametrize("action, mode, armed", [(5, MODE_HOLD, True), (7, MODE_HOLD, False),
                                                 (3, MODE_LAND, True)])
def test_offboard_loss_action_follows_com_obl_rc_act(action, mode, armed):
    proto = VehicleProtocol(0, ProtocolConfig(params={"COM_OBL_RC_ACT": action,
                                                      "COM_OF_LOSS_T": 0.5}))
    gcs = Gcs()
    ready(proto, gcs, 0.0, thrust=0.6)
    proto.handle_datagram(0.0, gcs.arm(), GROUND)
    run(proto, 0.0, 0.4, AIR)
    assert proto.mode == MODE_OFFBOARD
    run(proto, 0.4, 0.6, AIR)
    assert proto.mode == mode and proto.armed == armed


# ------------------------------------------------------------------------------ with the model
def _lockstep(plant, protos, t0, t1, each=None):
    """Model and protocols together at 2 ms ticks (what the server does, without the clock)."""
    t = t0
    out = []
    while t < t1 - 1e-9:
        plant.advance(0.002)
        t = round(t + 0.002, 6)
        s = plant.state()
        for i, p in enumerate(protos):
            if each is not None:
                each(t, i, p, s)
            out += p.update(t, s.vehicles[i])
            q, thrust = p.target
            plant.set_target(i, AttitudeTarget(q, thrust))
    return out


def test_failsafe_land_descends_and_disarms_on_the_ground_with_the_model():
    plant = Plant.hovering(PlantParams.paper(1), load_position_m=(0.0, 0.0, 1.0))
    proto = VehicleProtocol(0)
    s = plant.state()
    hover = s.vehicles[0].thrust_n / plant.params.vehicles[0].max_thrust_n
    proto.start_hovering(0.0, s.vehicles[0], hover)
    gcs = Gcs()
    feed = {"on": True}

    def each(t, i, p, s):
        if feed["on"] and round(t * 1000) % 50 == 0:
            p.handle_datagram(t, gcs.attitude(LEVEL, hover + 0.01), s.vehicles[i])

    vision_up_to(proto, gcs, 0.2, s.vehicles[0])   # it hovers still: the pose stays right
    _lockstep(plant, [proto], 0.0, 0.2, each)
    r = proto.handle_datagram(0.2, gcs.set_mode(6), plant.state().vehicles[0])
    assert ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    _lockstep(plant, [proto], 0.2, 2.0, each)
    z_before = plant.state().vehicles[0].position_m[2]
    assert z_before > 1.9
    feed["on"] = False
    _lockstep(plant, [proto], 2.0, 3.3, each)
    assert proto.mode == MODE_LAND
    # descends at about MPC_LAND_SPEED, lands, disarms after COM_DISARM_LAND
    samples = []
    _lockstep(plant, [proto], 3.3, 12.0,
              lambda t, i, p, s: samples.append((t, s.vehicles[0].velocity_m_s[2], p.armed)))
    vz = [v for t, v, _ in samples if 4.5 < t < 5.5]
    assert sum(vz) / len(vz) == pytest.approx(-0.7, abs=0.15)
    assert not proto.armed and proto.landed
    s = plant.state()
    assert s.vehicles[0].on_ground and s.vehicles[0].position_m[2] == 0.0
    assert all(math.isfinite(c) for c in s.load_position_m)


def test_hold_after_offboard_keeps_the_vehicle_with_its_load_in_place():
    plant = Plant.hovering(PlantParams.paper(2), load_position_m=(0.0, 0.0, 1.0))
    protos = [VehicleProtocol(i) for i in range(2)]
    s = plant.state()
    for i, p in enumerate(protos):
        hover = s.vehicles[i].thrust_n / plant.params.vehicles[i].max_thrust_n
        p.start_hovering(0.0, s.vehicles[i], hover)
    start = [v.position_m for v in s.vehicles]
    _lockstep(plant, protos, 0.0, 8.0)
    s = plant.state()
    for i, v in enumerate(s.vehicles):
        assert math.dist(v.position_m, start[i]) < 0.1
        assert math.hypot(*v.velocity_m_s) < 0.05
    assert all(p.mode == MODE_HOLD and p.armed for p in protos)


# ------------------------------------------------------------------------------ params
def test_param_protocol_read_list_set_and_bytewise_ints():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    r = proto.handle_datagram(0.0, gcs.frame(mavlink.MAVLink_param_request_read_message(
        1, 1, b"MPC_THR_HOVER", -1)), GROUND)
    assert len(r) == 1 and r[0].param_id == "MPC_THR_HOVER"
    assert r[0].param_value == pytest.approx(0.5)
    assert r[0].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    r = proto.handle_datagram(0.0, gcs.frame(mavlink.MAVLink_param_request_read_message(
        1, 1, b"COM_OBL_RC_ACT", -1)), GROUND)
    assert r[0].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", r[0].param_value))[0] == 4
    r = proto.handle_datagram(0.0, gcs.frame(mavlink.MAVLink_param_request_list_message(1, 1)),
                              GROUND)
    names = [m.param_id for m in r]
    for must in ("MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "EKF2_EV_CTRL"):
        assert must in names
    assert all(m.param_count == len(names) for m in r)
    assert sorted(m.param_index for m in r) == list(range(len(names)))
    # set: float, int bytewise, int sent as a C-cast float, out of range, unknown
    bw = struct.unpack("<f", struct.pack("<i", 1))[0]
    r = proto.handle_datagram(0.1, gcs.frame(mavlink.MAVLink_param_set_message(
        1, 1, b"EKF2_EV_CTRL", bw, mavlink.MAV_PARAM_TYPE_INT32)), GROUND)
    assert proto.params["EKF2_EV_CTRL"] == 1 and r[-1].param_id == "EKF2_EV_CTRL"
    proto.handle_datagram(0.1, gcs.frame(mavlink.MAVLink_param_set_message(
        1, 1, b"COM_OBL_RC_ACT", 5.0, mavlink.MAV_PARAM_TYPE_INT32)), GROUND)
    assert proto.params["COM_OBL_RC_ACT"] == 5
    proto.handle_datagram(0.1, gcs.frame(mavlink.MAVLink_param_set_message(
        1, 1, b"COM_OF_LOSS_T", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)), GROUND)
    assert proto.params["COM_OF_LOSS_T"] == 2.5
    r = proto.handle_datagram(0.1, gcs.frame(mavlink.MAVLink_param_set_message(
        1, 1, b"MPC_THR_HOVER", float("nan"), mavlink.MAV_PARAM_TYPE_REAL32)), GROUND)
    assert proto.params["MPC_THR_HOVER"] == 0.5 and texts(r)
    assert proto.handle_datagram(0.1, gcs.frame(mavlink.MAVLink_param_request_read_message(
        1, 1, b"NO_SUCH_PARAM", -1)), GROUND) == []
    assert proto.counters["param_unknown"] == 1


def test_param_store_rejects_unknown_names_and_bad_values_at_start():
    with pytest.raises(ValueError):
        ParamStore({"NOPE": 1})
    with pytest.raises(ValueError):
        ParamStore({"COM_OF_LOSS_T": -1})


# ------------------------------------------------------------------------------ vision
def test_vision_and_odometry_checked_and_recorded_against_the_truth():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    state = FakeState(position_m=(1.0, 2.0, 0.5), on_ground=False)
    cov_unknown = [float("nan")] + [0.0] * 20
    ok = mavlink.MAVLink_vision_position_estimate_message(0, 2.0, 1.0, -0.5, 0, 0, 0, cov_unknown)
    proto.handle_datagram(0.0, gcs.frame(ok), state)
    odo = mavlink.MAVLink_odometry_message(
        0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 2.01, 1.0, -0.5,
        [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.01] * 21, [float("nan")] * 21, 0,
        mavlink.MAV_ESTIMATOR_TYPE_VISION)
    proto.handle_datagram(0.02, gcs.frame(odo), state)
    assert proto.vision.accepted == 2
    assert proto.vision.max_error_m == pytest.approx(0.01, abs=1e-5)
    # what MAVSDK's defaults send (MOCAP_NED, estimator UNKNOWN) is refused, as EKF2 does (14 = MOCAP_NED)
    bad_frame = mavlink.MAVLink_odometry_message(
        0, 14, mavlink.MAV_FRAME_BODY_FRD, 2.0, 1.0, -0.5,
        [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.01] * 21, [0.01] * 21, 0,
        mavlink.MAV_ESTIMATOR_TYPE_VISION)
    bad_est = mavlink.MAVLink_odometry_message(
        0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 2.0, 1.0, -0.5,
        [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.01] * 21, [0.01] * 21, 0,
        mavlink.MAV_ESTIMATOR_TYPE_MOCAP)
    neg_cov = mavlink.MAVLink_vision_position_estimate_message(0, 2.0, 1.0, -0.5, 0, 0, 0,
                                                               [-1.0] + [0.0] * 20)
    nan_pose = mavlink.MAVLink_vision_position_estimate_message(0, float("nan"), 1.0, -0.5, 0, 0,
                                                                0, cov_unknown)
    for m in (bad_frame, bad_est, neg_cov, nan_pose):
        proto.handle_datagram(0.03, gcs.frame(m), state)
    assert proto.vision.accepted == 2
    assert proto.counters["vision_rejected"] == 4
    assert len(proto.vision.rejected) == 4
    st = proto.status()["vision"]
    assert st["sources"] == {"245/190": 2}


# ------------------------------------------------------------------------------ bad bytes
def test_garbage_bad_crc_unknown_and_truncated_datagrams_are_counted_never_raised():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    good = gcs.attitude(LEVEL, 0.5)
    bad_crc = bytearray(gcs.attitude(LEVEL, 0.5))
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(gcs.frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    unknown[7:10] = (54321).to_bytes(3, "little")  # a message id nobody defined
    import random
    rng = random.Random(1)
    assert proto.handle_datagram(0.0, b"hello, not mavlink", GROUND) == []
    assert proto.handle_datagram(0.0, bytes(bad_crc), GROUND) == []
    assert proto.handle_datagram(0.0, bytes(unknown), GROUND) == []
    assert proto.handle_datagram(0.0, good[:20], GROUND) == []
    for _ in range(300):
        n = rng.randrange(0, 300)
        proto.handle_datagram(0.0, bytes(rng.randrange(256) for _ in range(n)), GROUND)
        frame = bytearray(good)
        frame[rng.randrange(len(frame))] = rng.randrange(256)
        proto.handle_datagram(0.0, bytes(frame), GROUND)
    c = proto.counters
    assert c["garbage"] >= 1 and c["bad_crc"] >= 1 and c["unknown_msg"] >= 1
    assert c["truncated"] >= 1 and c["handler_errors"] == 0
    # after all that a good frame still parses on its own
    before = c["setpoints"]
    proto.handle_datagram(0.1, good, GROUND)
    assert c["setpoints"] == before + 1
    q, thrust = proto.target
    assert all(math.isfinite(v) for v in (*q, thrust))


def test_two_frames_in_one_datagram_are_both_handled():
    proto = VehicleProtocol(0)
    gcs = Gcs()
    ready(proto, gcs, 0.0)
    r = proto.handle_datagram(0.0, gcs.attitude() + gcs.arm(), GROUND)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    assert proto.counters["setpoints"] == 2


# ------------------------------------------------------------------------------ as PX4 refuses
def _arm_result(proto, gcs, t, state=GROUND):
    return ack(proto.handle_datagram(t, gcs.arm(), state),
               mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result


def test_arming_refused_in_hold_and_before_vision_is_fused_as_px4_without_gps():
    proto, gcs = VehicleProtocol(0), Gcs()
    # nothing fused yet: no local position, PX4's one sentence
    r = proto.handle_datagram(0.0, gcs.arm(), GROUND)
    assert ack(r, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED
    assert [x[:36] for x in texts(r)] == ["Arming denied: Resolve system health"]  # 50 chars
    # vision fused for a second, but in Hold (boot mode, needs a global position): denied
    vision_up_to(proto, gcs, 2.0, GROUND)
    assert proto.local_position_ok(2.0)
    assert _arm_result(proto, gcs, 2.0) == mavlink.MAV_RESULT_DENIED and not proto.armed
    sys_status = [m for m in proto.update(2.0, GROUND) if m.get_type() == "SYS_STATUS"][0]
    assert not sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    # setpoints, OFFBOARD, then arm: accepted
    ready(proto, gcs, 4.0)
    assert _arm_result(proto, gcs, 4.0) == mavlink.MAV_RESULT_ACCEPTED and proto.armed


def test_arming_refused_when_ekf2_ev_ctrl_does_not_fuse_the_pose():
    for ev in (0, 3):   # nothing; position without yaw (and no magnetometer)
        proto, gcs = VehicleProtocol(0, ProtocolConfig(params={"EKF2_EV_CTRL": ev})), Gcs()
        vision_up_to(proto, gcs, 2.0, GROUND)
        proto.handle_datagram(2.0, gcs.attitude(LEVEL, 0.0), GROUND)
        proto.handle_datagram(2.0, gcs.set_mode(6), GROUND)
        assert not proto.local_position_ok(2.0)
        assert _arm_result(proto, gcs, 2.0) == mavlink.MAV_RESULT_DENIED, ev


def _odometry(frame, estimator):
    return mavlink.MAVLink_odometry_message(
        0, frame, mavlink.MAV_FRAME_BODY_FRD, 0.0, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
        [float("nan")] * 21, [float("nan")] * 21, 0, estimator)


@pytest.mark.parametrize("frame, estimator, mag, fused", [
    (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_ESTIMATOR_TYPE_VISION, False, True),
    (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_ESTIMATOR_TYPE_MOCAP, False, False),
    (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_ESTIMATOR_TYPE_MOCAP, True, False),
    (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_ESTIMATOR_TYPE_VISION, False, False),
    (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_ESTIMATOR_TYPE_VISION, True, True),
])
def test_odometry_fused_only_as_ekf2_fuses_it(frame, estimator, mag, fused):
    params = {"SYS_HAS_MAG": 1, "EKF2_MAG_TYPE": 0} if mag else {}
    proto, gcs = VehicleProtocol(0, ProtocolConfig(params=params)), Gcs()
    t = 0.0
    while t < 1.2:
        proto.handle_datagram(t, gcs.frame(_odometry(frame, estimator)), GROUND)
        proto.handle_datagram(t, gcs.attitude(LEVEL, 0.0), GROUND)
        t = round(t + 0.02, 6)
    assert (proto.vision.accepted > 0) == fused
    assert proto.local_position_ok(t - 0.02) == fused
    r = proto.handle_datagram(t, gcs.set_mode(6), GROUND)
    assert (ack(r, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED) == fused
    assert (_arm_result(proto, gcs, t) == mavlink.MAV_RESULT_ACCEPTED) == fused


def test_att_pos_mocap_is_not_fused():
    proto, gcs = VehicleProtocol(0), Gcs()
    for k in range(60):
        proto.handle_datagram(0.02 * k, gcs.frame(mavlink.MAVLink_att_pos_mocap_message(
            int(k * 2e4), [1, 0, 0, 0], 0.0, 0.0, 0.0, [float("nan")] * 21)), GROUND)
    assert proto.vision.accepted == 0 and proto.counters["vision_rejected"] == 60
    assert any("ATT_POS_MOCAP" in why for why in proto.vision.rejected)
    assert not proto.local_position_ok(1.2)


def test_the_app_preflight_check_passes_the_stand_ins_parameters():
    # what a lab's configured PX4 has: no finding at all for the default mission's needs
    from offboard.flight.preflight import PARAM_TYPES, MissionNeeds, check_vehicle

    store = ParamStore()
    values = {n: float(store[n]) for n in PARAM_TYPES}
    assert check_vehicle("q1", values, MissionNeeds(0.5, 20.0)) == []
