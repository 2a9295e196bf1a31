"""What PX4's simulated sensors read on a vehicle of the model: HIL_SENSOR fields (pure).

PX4 SITL's simulator_mavlink takes one HIL_SENSOR per 4 ms of simulated time (its IMU runs at
250 Hz): accelerometer specific force and gyro in body FRD, magnetometer in gauss FRD,
barometric pressure in hPa and temperature, `fields_updated` 0x1FFF (all). This turns the
model's true state into those numbers with seeded white noise. The magnetometer always carries
noise: EKF2 rejects a noise-free field (its innovations never vary) and never fuses it
(FACTS.md). No clock, no sockets: the sample time and the generator are passed in.

The world is the project's ENU (x east, y north, z up); the Earth's field is given in NED as
PX4's world model uses it (Zurich's, which PX4's own simulators use) and turned into ENU here,
so a vehicle whose mocap yaw is 0 (facing east) reads north 90 deg to its left.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

HIL_SENSOR_ALL_FIELDS = 0x1FFF


@dataclass(frozen=True)
class SensorNoise:
    """White-noise standard deviations per axis (PX4 SITL's own simulators use the same
    order): accel m/s^2, gyro rad/s, mag gauss, baro hPa."""

    accel_m_s2: float = 0.02
    gyro_rad_s: float = 0.002
    mag_gauss: float = 0.002
    baro_hpa: float = 0.01


@dataclass(frozen=True)
class SensorSite:
    """Where the lab is: field (NED, gauss), ground altitude above sea level (m), air
    temperature (deg C). Defaults: what PX4's simulators use (Zurich, 488 m)."""

    mag_ned_gauss: tuple[float, float, float] = (0.215, 0.008, 0.427)
    ground_altitude_m: float = 488.0
    temperature_c: float = 15.0


def pressure_hpa(altitude_m: float) -> float:
    """ISA pressure (hPa) at `altitude_m` above sea level (troposphere)."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_m) ** 5.25588


def world_to_body_flu(q_wxyz, v):
    """Vector v (world ENU) in the body FLU frame of attitude q (body -> world): R(q)^T v."""
    w, x, y, z = q_wxyz
    vx, vy, vz = v
    # R^T v = v rotated by conj(q)
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return (r00 * vx + r10 * vy + r20 * vz,
            r01 * vx + r11 * vy + r21 * vz,
            r02 * vx + r12 * vy + r22 * vz)


class HilSensorModel:
    """One vehicle's simulated IMU, magnetometer and barometer.

    `sample(q, omega_flu, accel_world, z_m)` -> dict of HIL_SENSOR fields (no time_usec):
    accel_world is the body's acceleration (world ENU, m/s^2) over the last step, so the
    specific force is accel - gravity; omega_flu the body rates (FLU, rad/s); z_m the height
    above the floor."""

    def __init__(self, noise: SensorNoise = SensorNoise(), site: SensorSite = SensorSite(),
                 gravity_m_s2: float = 9.81, seed: int = 0):
        self.noise = noise
        self.site = site
        self._g = gravity_m_s2
        n, e, d = site.mag_ned_gauss
        self._mag_enu = (e, n, -d)
        self._rng = random.Random(seed)

    def sample(self, q_wxyz, omega_flu_rad_s, accel_world_m_s2, z_m: float) -> dict:
        gauss = self._rng.gauss
        nz = self.noise
        ax, ay, az = accel_world_m_s2
        fx, fy, fz = world_to_body_flu(q_wxyz, (ax, ay, az + self._g))
        mx, my, mz = world_to_body_flu(q_wxyz, self._mag_enu)
        p, q, r = omega_flu_rad_s
        a_n, g_n, m_n = nz.accel_m_s2, nz.gyro_rad_s, nz.mag_gauss
        alt = self.site.ground_altitude_m + z_m
        return {
            # FLU -> FRD: (x, -y, -z)
            "xacc": fx + gauss(0.0, a_n), "yacc": -fy + gauss(0.0, a_n),
            "zacc": -fz + gauss(0.0, a_n),
            "xgyro": p + gauss(0.0, g_n), "ygyro": -q + gauss(0.0, g_n),
            "zgyro": -r + gauss(0.0, g_n),
            "xmag": mx + gauss(0.0, m_n), "ymag": -my + gauss(0.0, m_n),
            "zmag": -mz + gauss(0.0, m_n),
            "abs_pressure": pressure_hpa(alt) + gauss(0.0, nz.baro_hpa),
            "diff_pressure": 0.0,
            "pressure_alt": alt,
            "temperature": self.site.temperature_c,
            "fields_updated": HIL_SENSOR_ALL_FIELDS,
        }


def tilt_deg(q_wxyz) -> float:
    """Angle between the body's up axis and the world's, deg (for checks and tests)."""
    w, x, y, z = q_wxyz
    c = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
