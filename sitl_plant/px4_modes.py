"""The plant's own "PX4 navigator": hold and land as attitude targets for the model (pure).

When the application is not in control (AUTO.LOITER = Hold, AUTO.LAND, the offboard-loss
failsafe), something on the vehicle must produce attitude and thrust targets, as PX4's
mc_pos_control does. This is a small cascaded controller shaped like PX4's:

    position error --P--> velocity setpoint (limited) --PI--> acceleration setpoint
    acceleration + gravity --> thrust vector --> body z axis (tilt limited) + yaw --> quaternion
    |thrust vector| / g * MPC_THR_HOVER --> normalised thrust

The integrator of the vertical loop learns the extra thrust a hanging load needs (the hover
thrust parameter is the vehicle's without load), as PX4's hover-thrust estimator would.

World ENU, z up; body FLU; quaternions (w, x, y, z) body -> world; SI units. No clock: the
caller passes dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from offboard.core.frames import quat_to_euler_zyx

GRAVITY_M_S2 = 9.81

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class NavGains:
    """Gains and limits, PX4 names in brackets, PX4 defaults unless said.

    pos_p_xy_1_s, pos_p_z_1_s: position error (m) to velocity (m/s) [MPC_XY_P 0.95, MPC_Z_P 1].
    vel_p_xy_1_s, vel_i_xy_1_s2: velocity loop, horizontal [MPC_XY_VEL_P_ACC 1.8, _I_ACC 0.4].
    vel_p_z_1_s, vel_i_z_1_s2: velocity loop, vertical [MPC_Z_VEL_P_ACC 4, _I_ACC 2].
    max_vel_xy_m_s: [MPC_XY_VEL_MAX 12] lowered to 2 m/s: a load hangs below.
    max_vel_up_m_s, max_vel_down_m_s: [MPC_Z_VEL_MAX_UP 3, _DN 1.5] lowered to 1 m/s.
    max_tilt_rad: [MPC_TILTMAX_AIR 45 deg] lowered to 30 deg.
    thrust_min, thrust_max: normalised thrust limits in the air [MPC_THR_MIN 0.12, MPC_THR_MAX 1].
    integ_limit_m_s2: clamp of each integrator, m/s^2.
    """

    pos_p_xy_1_s: float = 0.95
    pos_p_z_1_s: float = 1.0
    vel_p_xy_1_s: float = 1.8
    vel_i_xy_1_s2: float = 0.4
    vel_p_z_1_s: float = 4.0
    vel_i_z_1_s2: float = 2.0
    max_vel_xy_m_s: float = 2.0
    max_vel_up_m_s: float = 1.0
    max_vel_down_m_s: float = 1.0
    max_tilt_rad: float = math.radians(30.0)
    thrust_min: float = 0.12
    thrust_max: float = 1.0
    integ_limit_m_s2: float = 6.0


class NavController:
    """Position hold and landing for one vehicle. Call one of `hold`/`land` per control tick.

    hover_thrust: normalised thrust that hovers the vehicle alone (MPC_THR_HOVER), 0.05..0.95.
    """

    __slots__ = ("gains", "hover_thrust", "g", "_integ")

    def __init__(self, hover_thrust: float = 0.5, gains: NavGains = NavGains(),
                 gravity_m_s2: float = GRAVITY_M_S2):
        self.gains = gains
        self.hover_thrust = float(hover_thrust)
        self.g = float(gravity_m_s2)
        self._integ = [0.0, 0.0, 0.0]

    def reset(self, initial_thrust: float | None = None) -> None:
        """Forget the integrators (on entering a mode).

        initial_thrust: the normalised thrust the vehicle flies with now (e.g. the last
        offboard setpoint); the vertical integrator starts from it so a vehicle carrying a load
        does not sag when the navigator takes over. None starts from MPC_THR_HOVER.
        """
        self._integ = [0.0, 0.0, 0.0]
        if initial_thrust is not None and math.isfinite(initial_thrust) and initial_thrust > 0:
            lim = self.gains.integ_limit_m_s2
            self._integ[2] = _clamp(initial_thrust / self.hover_thrust * self.g - self.g, lim)

    def hold(self, dt_s: float, position_m: Sequence[float], velocity_m_s: Sequence[float],
             hold_position_m: Sequence[float], yaw_rad: float) -> tuple[Quat, float]:
        """Attitude target (q_wxyz, thrust 0..1) that holds `hold_position_m` (ENU, m) at yaw
        `yaw_rad` (ENU, rad, 0 = nose east)."""
        g = self.gains
        vz_sp = g.pos_p_z_1_s * (hold_position_m[2] - position_m[2])
        return self._track(dt_s, position_m, velocity_m_s, hold_position_m, vz_sp, yaw_rad)

    def land(self, dt_s: float, position_m: Sequence[float], velocity_m_s: Sequence[float],
             xy_m: Sequence[float], yaw_rad: float, land_speed_m_s: float,
             on_ground: bool) -> tuple[Quat, float]:
        """Descend at `land_speed_m_s` (m/s, > 0) over `xy_m` (ENU, m); idle thrust and level
        once `on_ground` (the caller's debounced landed flag)."""
        if on_ground:
            # Idle on the ground: PX4 ramps the thrust to zero once the land detector fires.
            self.reset()
            return _yaw_quat(yaw_rad), 0.0
        target = (float(xy_m[0]), float(xy_m[1]), float(position_m[2]))
        return self._track(dt_s, position_m, velocity_m_s, target, -abs(land_speed_m_s), yaw_rad)

    # ------------------------------------------------------------------ internals
    def _track(self, dt_s: float, p: Sequence[float], v: Sequence[float],
               p_sp: Sequence[float], vz_sp: float, yaw_rad: float) -> tuple[Quat, float]:
        g = self.gains
        vx_sp = g.pos_p_xy_1_s * (p_sp[0] - p[0])
        vy_sp = g.pos_p_xy_1_s * (p_sp[1] - p[1])
        vxy = math.hypot(vx_sp, vy_sp)
        if vxy > g.max_vel_xy_m_s:
            s = g.max_vel_xy_m_s / vxy
            vx_sp, vy_sp = vx_sp * s, vy_sp * s
        vz_sp = min(max(vz_sp, -g.max_vel_down_m_s), g.max_vel_up_m_s)
        ex, ey, ez = vx_sp - v[0], vy_sp - v[1], vz_sp - v[2]
        integ = self._integ
        lim = g.integ_limit_m_s2
        if dt_s > 0.0:
            integ[0] = _clamp(integ[0] + g.vel_i_xy_1_s2 * ex * dt_s, lim)
            integ[1] = _clamp(integ[1] + g.vel_i_xy_1_s2 * ey * dt_s, lim)
            integ[2] = _clamp(integ[2] + g.vel_i_z_1_s2 * ez * dt_s, lim)
        ax = g.vel_p_xy_1_s * ex + integ[0]
        ay = g.vel_p_xy_1_s * ey + integ[1]
        az = g.vel_p_z_1_s * ez + integ[2]
        # Thrust vector per unit mass. Keep it pointing up: a vehicle never pulls itself down.
        fz = max(az + self.g, 0.1 * self.g)
        fx, fy = ax, ay
        # Tilt limit: scale the horizontal part, keep the vertical one (altitude first).
        fxy = math.hypot(fx, fy)
        max_xy = fz * math.tan(g.max_tilt_rad)
        if fxy > max_xy:
            s = max_xy / fxy
            fx, fy = fx * s, fy * s
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        thrust = norm / self.g * self.hover_thrust
        thrust = min(max(thrust, g.thrust_min), g.thrust_max)
        q = attitude_from_thrust_direction((fx / norm, fy / norm, fz / norm), yaw_rad)
        return q, thrust


def yaw_of(q_wxyz: Sequence[float]) -> float:
    """ENU yaw (rad, 0 = nose east, (-pi, pi]) of a body FLU -> world ENU quaternion."""
    try:
        return quat_to_euler_zyx(q_wxyz)[2]
    except ValueError:
        return 0.0


def attitude_from_thrust_direction(z_body: Vec3, yaw_rad: float) -> Quat:
    """Unit quaternion whose body z axis is `z_body` (world, unit, z > 0) and whose heading
    is `yaw_rad` (ENU). Same construction as PX4's bodyzToAttitude."""
    zx, zy, zz = z_body
    # desired heading in the horizontal plane, then y = z x x_c, x = y x z
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    yx, yy, yz = zy * 0.0 - zz * cy, zz * cx - zx * 0.0, zx * cy - zy * cx
    n = math.sqrt(yx * yx + yy * yy + yz * yz)
    if n < 1e-9:  # z_body horizontal along the heading: cannot happen with the tilt limit
        return _yaw_quat(yaw_rad)
    yx, yy, yz = yx / n, yy / n, yz / n
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return _quat_from_columns((xx, xy, xz), (yx, yy, yz), (zx, zy, zz))


def _quat_from_columns(x: Vec3, y: Vec3, z: Vec3) -> Quat:
    """Quaternion of the rotation matrix with columns x, y, z (Shepperd's method)."""
    m00, m10, m20 = x
    m01, m11, m21 = y
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, qx, qy, qz = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, qx, qy, qz = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, qx, qy, qz = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, qx, qy, qz = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0.0:
        w, qx, qy, qz = -w, -qx, -qy, -qz
    n = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    return (w / n, qx / n, qy / n, qz / n)


def _yaw_quat(yaw_rad: float) -> Quat:
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


def _clamp(v: float, limit: float) -> float:
    return limit if v > limit else (-limit if v < -limit else v)
