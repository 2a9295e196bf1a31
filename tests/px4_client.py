"""A small pymavlink offboard client for the PX4-in-the-loop tests (not the app).

It talks to one PX4 SITL instance as FACTS.md's measured sequence does: a GCS HEARTBEAT from
UDP 14540+N from the start (PX4 takes the first sender as its partner), VISION_POSITION_ESTIMATE
(NED) from the plant's truth at 50 Hz, SET_ATTITUDE_TARGET at 50 Hz, then DO_SET_MODE OFFBOARD
and ARM, retried until PX4 reports armed in OFFBOARD. Height is held by a PD on the truth so a
test can command attitude steps; the thrust is PX4's normalised thrust (motor output u, rotor
thrust CT u^2 on the iris).
"""

from __future__ import annotations

import math
import socket
import time
from typing import Callable, Optional

from pymavlink.dialects.v20 import common as mavlink

from offboard.core.frames import enu_to_ned, euler_zyx_to_quat, quat_enu_flu_to_ned_frd, \
    quat_to_euler_zyx
from sitl_plant.control_port import request

G = 9.81


class Px4OffboardClient:
    def __init__(self, instance: int, control_port: int, vehicle: int = 0,
                 mass_kg: float = 1.522, max_thrust_n: float = 26.0):
        self.instance = instance
        self.index = vehicle
        self.control_port = control_port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 14540 + instance))
        self.sock.setblocking(False)
        self.px4 = ("127.0.0.1", 14580 + instance)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.target = instance + 1
        self.mass_kg = mass_kg
        self.max_thrust_n = max_thrust_n
        self.armed = False
        self.mode_main = None
        self.texts: list[str] = []
        self.truth: Optional[dict] = None
        self._t0 = time.monotonic()
        self.send_vision = True

    def close(self) -> None:
        self.sock.close()

    def _send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.px4)
        except OSError:
            pass

    def _usec(self) -> int:
        return int((time.monotonic() - self._t0) * 1e6)

    def poll(self) -> None:
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            for m in self.mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "HEARTBEAT" and m.get_srcSystem() == self.target and \
                        m.get_srcComponent() == 1:
                    self.armed = bool(m.base_mode & 128)
                    self.mode_main = (int(m.custom_mode) >> 16) & 0xFF
                elif t == "STATUSTEXT":
                    self.texts.append(m.text)

    def read_truth(self) -> dict:
        self.truth = request({"cmd": "truth"}, port=self.control_port, timeout_s=1.0,
                             retries=2)
        return self.truth

    def vehicle(self) -> dict:
        return self.truth["vehicles"][self.index]

    def heartbeat(self) -> None:
        self._send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))

    def vision(self) -> None:
        v = self.vehicle()
        x, y, z = enu_to_ned(v["position_m"])
        roll, pitch, yaw = quat_to_euler_zyx(quat_enu_flu_to_ned_frd(v["q_wxyz"]))
        self._send(mavlink.MAVLink_vision_position_estimate_message(
            self._usec(), x, y, z, roll, pitch, yaw, [math.nan] + [0.0] * 20, 0))

    def attitude(self, roll_rad: float, thrust: float, yaw_ned_rad: float) -> None:
        q = euler_zyx_to_quat(roll_rad, 0.0, yaw_ned_rad)
        self._send(mavlink.MAVLink_set_attitude_target_message(
            self._usec() // 1000, self.target, 1, 7, list(q), 0.0, 0.0, 0.0,
            max(0.0, min(1.0, thrust))))

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(mavlink.MAVLink_command_long_message(self.target, 1, cmd, 0, *p))

    def hold_thrust(self, z_ref_m: float, roll_rad: float = 0.0) -> float:
        """PD on the true height: the normalised thrust that holds z_ref at this roll."""
        v = self.vehicle()
        z, vz = v["position_m"][2], v["velocity_m_s"][2]
        a = 2.0 * (z_ref_m - z) - 2.0 * vz
        force = self.mass_kg * (G + max(-5.0, min(5.0, a))) / max(0.5, math.cos(roll_rad))
        return math.sqrt(max(0.0, force) / self.max_thrust_n)

    def fly(self, duration_s: float, setpoint: Callable[[float], Optional[tuple]],
            rate_hz: float = 50.0) -> None:
        """For duration_s: truth, vision, heartbeat (1 Hz), and `setpoint(t)` -> (roll, thrust,
        yaw) sent as SET_ATTITUDE_TARGET (None: send nothing)."""
        t_start = time.monotonic()
        next_t = t_start
        next_hb = t_start
        while True:
            now = time.monotonic()
            if now - t_start >= duration_s:
                return
            if now < next_t:
                time.sleep(min(0.005, next_t - now))
                self.poll()
                continue
            next_t += 1.0 / rate_hz
            self.read_truth()
            if now >= next_hb:
                next_hb = now + 1.0
                self.heartbeat()
            if self.send_vision:
                self.vision()
            sp = setpoint(now - t_start)
            if sp is not None:
                self.attitude(*sp)
            self.poll()

    def arm_offboard(self, yaw_ned_rad: float, timeout_s: float = 30.0) -> float:
        """Stream zero-thrust setpoints, then OFFBOARD + ARM every 1.5 s until armed in
        OFFBOARD; returns the seconds it took."""
        t0 = time.monotonic()
        self.fly(1.0, lambda t: (0.0, 0.0, yaw_ned_rad))
        while time.monotonic() - t0 < timeout_s:
            self.command(176, 1, 6)  # MAV_CMD_DO_SET_MODE: custom, OFFBOARD
            self.fly(0.5, lambda t: (0.0, 0.0, yaw_ned_rad))
            self.command(400, 1)  # MAV_CMD_COMPONENT_ARM_DISARM
            self.fly(1.0, lambda t: (0.0, 0.0, yaw_ned_rad))
            if self.armed and self.mode_main == 6:
                return time.monotonic() - t0
        raise TimeoutError(f"PX4 instance {self.instance} not armed in OFFBOARD within "
                           f"{timeout_s:g} s; its texts: {self.texts[-8:]}")
