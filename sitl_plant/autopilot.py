"""PX4-like multicopter inner loop: attitude P -> limited body-rate setpoint -> rate PID -> moments.

This is what the PixHawk runs in the paper (eq. 15, "attitude PD on board at 200 Hz"), shaped
like PX4's mc_att_control + mc_rate_control: the attitude error quaternion gives a body-rate
setpoint (P gain, rate limits), a rate PID turns the rate error into an angular acceleration and
the inertia turns that into a moment. Pure: state in, numbers out; time step passed in.

Units: rad, rad/s, N m. Quaternions (w, x, y, z) body FLU -> world ENU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class AutopilotGains:
    """Inner-loop gains, PX4 style. Defaults give a 10 deg roll step a ~0.2 s rise, <10 % overshoot.

    attitude_p: attitude error (rad) to rate setpoint (rad/s), 1/s. Roll/pitch/yaw. PX4 MC_ROLL_P.
        Range 1-12.
    rate_p: rate error (rad/s) to angular acceleration (rad/s^2), 1/s. Range 5-60.
    rate_i: integral of rate error to angular acceleration, 1/s^2. Range 0-50.
    rate_d: rate derivative (rad/s^2) to angular acceleration, dimensionless (s * 1/s). Range 0-0.5.
    rate_i_limit_rad_s2: clamp of the integral term, rad/s^2. Range 0-50.
    max_rate_rad_s: body-rate setpoint limits (roll, pitch, yaw), rad/s. PX4 MC_ROLLRATE_MAX
        defaults to 220 deg/s.
    """

    attitude_p: tuple[float, float, float] = (8.0, 8.0, 3.0)
    rate_p: tuple[float, float, float] = (28.0, 28.0, 12.0)
    rate_i: tuple[float, float, float] = (5.0, 5.0, 2.0)
    rate_d: tuple[float, float, float] = (0.05, 0.05, 0.0)
    rate_i_limit_rad_s2: float = 10.0
    max_rate_rad_s: tuple[float, float, float] = (
        math.radians(220.0), math.radians(220.0), math.radians(200.0))


class Autopilot:
    """One vehicle's inner loop. `update` returns the moment setpoint (body FLU, N m).

    The caller owns the motor lag and the rigid body; this only closes attitude and rate.
    """

    __slots__ = ("_ap", "_rp", "_ri", "_rd", "_ilim", "_rmax", "_inertia", "_max_moment",
                 "_integ", "_prev_rate")

    def __init__(self, gains: AutopilotGains, inertia_kg_m2: tuple[float, float, float],
                 max_moment_n_m: tuple[float, float, float]):
        self._ap = gains.attitude_p
        self._rp = gains.rate_p
        self._ri = gains.rate_i
        self._rd = gains.rate_d
        self._ilim = gains.rate_i_limit_rad_s2
        self._rmax = gains.max_rate_rad_s
        self._inertia = inertia_kg_m2
        self._max_moment = max_moment_n_m
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def reset(self) -> None:
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def update(self, dt_s: float, q, omega_rad_s, q_sp, integrate: bool = True):
        """Moment setpoint (N m, body) for attitude q (wxyz), body rates omega, target q_sp.

        `integrate=False` freezes the rate integrator (on the ground, like PX4's landed state).
        """
        w, x, y, z = q
        sw, sx, sy, sz = q_sp
        # error quaternion qe = conj(q) * q_sp, expressed in the body frame
        ew = w * sw + x * sx + y * sy + z * sz
        ex = w * sx - x * sw - y * sz + z * sy
        ey = w * sy + x * sz - y * sw - z * sx
        ez = w * sz - x * sy + y * sx - z * sw
        if ew < 0.0:  # shortest way round
            ex, ey, ez = -ex, -ey, -ez
        ap = self._ap
        rmax = self._rmax
        r0 = _clamp(2.0 * ap[0] * ex, rmax[0])
        r1 = _clamp(2.0 * ap[1] * ey, rmax[1])
        r2 = _clamp(2.0 * ap[2] * ez, rmax[2])
        p, qq, r = omega_rad_s
        e0, e1, e2 = r0 - p, r1 - qq, r2 - r
        integ = self._integ
        ri = self._ri
        lim = self._ilim
        if integrate:
            integ[0] = _clamp(integ[0] + ri[0] * e0 * dt_s, lim)
            integ[1] = _clamp(integ[1] + ri[1] * e1 * dt_s, lim)
            integ[2] = _clamp(integ[2] + ri[2] * e2 * dt_s, lim)
        prev = self._prev_rate
        rd = self._rd
        if prev is None or dt_s <= 0.0:
            d0 = d1 = d2 = 0.0
        else:  # derivative on measurement: no kick on setpoint steps
            d0 = rd[0] * (p - prev[0]) / dt_s
            d1 = rd[1] * (qq - prev[1]) / dt_s
            d2 = rd[2] * (r - prev[2]) / dt_s
        self._prev_rate = (p, qq, r)
        rp = self._rp
        inertia = self._inertia
        mm = self._max_moment
        ixx, iyy, izz = inertia
        # gyroscopic feed-forward omega x I omega keeps the loop linear in the rate error
        gx = (izz - iyy) * qq * r
        gy = (ixx - izz) * p * r
        gz = (iyy - ixx) * p * qq
        m0 = _clamp(ixx * (rp[0] * e0 + integ[0] - d0) + gx, mm[0])
        m1 = _clamp(iyy * (rp[1] * e1 + integ[1] - d1) + gy, mm[1])
        m2 = _clamp(izz * (rp[2] * e2 + integ[2] - d2) + gz, mm[2])
        return m0, m1, m2


def _clamp(v: float, limit: float) -> float:
    if v > limit:
        return limit
    if v < -limit:
        return -limit
    return v
