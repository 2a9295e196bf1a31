"""PX4-like multicopter inner loop: attitude P -> limited body-rate setpoint -> rate PID -> moments.

This is what the PixHawk runs in the paper (eq. 15, "attitude PD on board at 200 Hz"), shaped
like PX4's mc_att_control + mc_rate_control: the attitude error quaternion gives a body-rate
setpoint (P gain, rate limits), a rate PID turns the rate error into an angular acceleration and
the inertia turns that into a moment. Pure: state in, numbers out; time step passed in.

Units: rad, rad/s, N m. Quaternions (w, x, y, z) body FLU -> world ENU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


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

    @property
    def attitude_time_constant_s(self) -> float:
        """Roll/pitch closed-loop time constant, s: 1 / attitude_p (see `attitude_p_for`)."""
        return 1.0 / self.attitude_p[0]

    def with_attitude_time_constant(self, time_constant_s: float) -> "AutopilotGains":
        """These gains with roll and pitch attitude P set for `time_constant_s` (yaw kept)."""
        k = attitude_p_for(time_constant_s)
        return replace(self, attitude_p=(k, k, self.attitude_p[2]))


def attitude_p_for(time_constant_s: float) -> float:
    """Roll/pitch attitude P gain (1/s) whose closed loop has time constant `time_constant_s`.

    The time constant is that of the first-order response with the same area between a small
    attitude-setpoint step and the response (the mean delay; for a response without overshoot
    close to the time to 63 %). Linearised per axis (small angles, no saturation), with the
    loop in `Autopilot.update`, a motor lag tau_m and the rigid body:

        rate_sp = kp_att e,  alpha = lag(rate PID(rate_sp - omega)),  theta'' = alpha
        theta / theta_sp = kp_att (rp s + ri) /
                           (tau_m s^4 + (1 + rd) s^3 + rp s^2 + (ri + rp kp_att) s + ri kp_att)

    The mean delay of H(s) = b(s)/a(s) with H(0) = 1 is a1/a0 - b1/b0 = 1/kp_att: exactly,
    whatever the rate gains and the motor lag (they shape the response, not its area). So
    kp_att = 1 / time constant. The 1 ms discrete loop keeps this within 0.5 %
    (tests/test_truth.py measures it on the model).
    """
    if not time_constant_s > 0.0:
        raise ValueError(f"attitude time constant must be > 0 s, got {time_constant_s!r}")
    return 1.0 / time_constant_s


def inner_loop_damping(attitude_p: float, motor_time_constant_s: float,
                       gains: AutopilotGains = AutopilotGains()) -> float:
    """Smallest damping ratio among the poles of the linearised roll loop (< 0: unstable).

    The characteristic polynomial of `attitude_p_for`'s transfer function with the rate gains of
    `gains` (roll axis). A slow motor under a fast attitude loop rings or diverges: the mission
    check rejects a `sim.truth` whose inner loop is damped less than 0.1.
    """
    rp, ri, rd = gains.rate_p[0], gains.rate_i[0], gains.rate_d[0]
    poles = np.roots([motor_time_constant_s, 1.0 + rd, rp, ri + rp * attitude_p,
                      ri * attitude_p])
    return float(min(-p.real / abs(p) for p in poles))


class Autopilot:
    """One vehicle's inner loop. `update` returns the moment setpoint (body FLU, N m).

    The caller owns the motor lag and the rigid body; this only closes attitude and rate.
    """

    __slots__ = ("_ap", "_rp", "_ri", "_rd", "_ilim", "_rmax", "_inertia", "_max_moment",
                 "_integ", "_prev_rate", "_k")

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
        # the same numbers flat, in the order `update` reads them (it runs at 1 kHz per vehicle)
        self._k = (*gains.attitude_p, *gains.max_rate_rad_s, *gains.rate_i,
                   gains.rate_i_limit_rad_s2, *gains.rate_d, *gains.rate_p, *inertia_kg_m2,
                   *max_moment_n_m)
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def reset(self) -> None:
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def update(self, dt_s: float, q, omega_rad_s, q_sp, integrate: bool = True):
        """Moment setpoint (N m, body) for attitude q (wxyz), body rates omega, target q_sp.

        `integrate=False` freezes the rate integrator (on the ground, like PX4's landed state).
        Limits clamp symmetrically (|x| <= limit), written out inline: this is the model's
        innermost loop.
        """
        (ap0, ap1, ap2, rmax0, rmax1, rmax2, ri0, ri1, ri2, lim, rd0, rd1, rd2, rp0, rp1, rp2,
         ixx, iyy, izz, mm0, mm1, mm2) = self._k
        w, x, y, z = q
        sw, sx, sy, sz = q_sp
        # error quaternion qe = conj(q) * q_sp, expressed in the body frame
        ew = w * sw + x * sx + y * sy + z * sz
        ex = w * sx - x * sw - y * sz + z * sy
        ey = w * sy + x * sz - y * sw - z * sx
        ez = w * sz - x * sy + y * sx - z * sw
        if ew < 0.0:  # shortest way round
            ex, ey, ez = -ex, -ey, -ez
        r0 = 2.0 * ap0 * ex
        if r0 > rmax0:
            r0 = rmax0
        elif r0 < -rmax0:
            r0 = -rmax0
        r1 = 2.0 * ap1 * ey
        if r1 > rmax1:
            r1 = rmax1
        elif r1 < -rmax1:
            r1 = -rmax1
        r2 = 2.0 * ap2 * ez
        if r2 > rmax2:
            r2 = rmax2
        elif r2 < -rmax2:
            r2 = -rmax2
        p, qq, r = omega_rad_s
        e0, e1, e2 = r0 - p, r1 - qq, r2 - r
        integ = self._integ
        i0, i1, i2 = integ
        if integrate:
            i0 = i0 + ri0 * e0 * dt_s
            if i0 > lim:
                i0 = lim
            elif i0 < -lim:
                i0 = -lim
            i1 = i1 + ri1 * e1 * dt_s
            if i1 > lim:
                i1 = lim
            elif i1 < -lim:
                i1 = -lim
            i2 = i2 + ri2 * e2 * dt_s
            if i2 > lim:
                i2 = lim
            elif i2 < -lim:
                i2 = -lim
            integ[0] = i0
            integ[1] = i1
            integ[2] = i2
        prev = self._prev_rate
        if prev is None or dt_s <= 0.0:
            d0 = d1 = d2 = 0.0
        else:  # derivative on measurement: no kick on setpoint steps
            d0 = rd0 * (p - prev[0]) / dt_s
            d1 = rd1 * (qq - prev[1]) / dt_s
            d2 = rd2 * (r - prev[2]) / dt_s
        self._prev_rate = (p, qq, r)
        # gyroscopic feed-forward omega x I omega keeps the loop linear in the rate error
        m0 = ixx * (rp0 * e0 + i0 - d0) + (izz - iyy) * qq * r
        if m0 > mm0:
            m0 = mm0
        elif m0 < -mm0:
            m0 = -mm0
        m1 = iyy * (rp1 * e1 + i1 - d1) + (ixx - izz) * p * r
        if m1 > mm1:
            m1 = mm1
        elif m1 < -mm1:
            m1 = -mm1
        m2 = izz * (rp2 * e2 + i2 - d2) + (iyy - ixx) * p * qq
        if m2 > mm2:
            m2 = mm2
        elif m2 < -mm2:
            m2 = -mm2
        return m0, m1, m2


def _clamp(v: float, limit: float) -> float:
    if v > limit:
        return limit
    if v < -limit:
        return -limit
    return v
