"""Zero-vibration (ZV) input shaper on a load reference (pure): the alternative the paper argues
against (its section I: input shaping only cancels the swing the pilot's input causes, and only
as well as the swing frequency is known).

A ZV shaper convolves a command with two impulses, at 0 and at half the damped period of the
mode it cancels, with amplitudes 1/(1+K) and K/(1+K), K = exp(-zeta pi / sqrt(1 - zeta^2)).
For the load pendulum omega_n = sqrt(g / L) (L the cable length, g / (L cos alpha) for the
out-of-plane mode of a pair at half-angle alpha) and zeta ~ 0, so two half-steps T/2 apart,
T = 2 pi / omega_n (about 1 s for 1 m).

`ZVShaped` wraps a `Trajectory` (`offboard.core.trajectories`): every derivative (velocity to snap)
is shaped the same way, since convolution commutes with differentiation. Before the task (t < 0)
the reference is at rest at the task's start, so the delayed copy needs that start: a `step`
waypoint answers its goal at every t. `ZVFilter` is the `FlightPlan.trajectory_filter` that
shapes a mission's waypoint tasks (the runner passes it each task's trajectory and start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.core.trajectories import ON_FLOOR_TOLERANCE_M, LoadReference

__all__ = ["zv_impulses", "pendulum_frequency_rad_s", "ZVShaped", "ZVFilter"]


def pendulum_frequency_rad_s(cable_length_m: float, gravity_m_s2: float = 9.81,
                             half_angle_rad: float = 0.0) -> float:
    """Small-swing natural frequency of the load, rad/s: sqrt(g / (L cos alpha))."""
    if not cable_length_m > 0.0:
        raise ValueError(f"cable_length_m must be > 0, got {cable_length_m!r}")
    return math.sqrt(gravity_m_s2 / (cable_length_m * math.cos(half_angle_rad)))


def zv_impulses(natural_frequency_rad_s: float, damping_ratio: float = 0.0
                ) -> tuple[tuple[float, float], tuple[float, float]]:
    """((t0 s, A0), (t1 s, A1)) of the ZV shaper: t0 = 0, t1 = pi / omega_d, A0 + A1 = 1."""
    w, z = float(natural_frequency_rad_s), float(damping_ratio)
    if not w > 0.0:
        raise ValueError(f"natural_frequency_rad_s must be > 0, got {natural_frequency_rad_s!r}")
    if not 0.0 <= z < 1.0:
        raise ValueError(f"damping_ratio must be in [0, 1), got {damping_ratio!r}")
    root = math.sqrt(1.0 - z * z)
    k = math.exp(-z * math.pi / root)
    return (0.0, 1.0 / (1.0 + k)), (math.pi / (w * root), k / (1.0 + k))


def _mix(a, b, wa: float, wb: float):
    if a is None or b is None:
        return None
    return wa * np.asarray(a, float) + wb * np.asarray(b, float)


class ZVShaped:
    """`inner` convolved with the ZV impulses; a Trajectory (task-local time, s).

    start_m: (3,) m, where the load reference rests before the task (the previous task's end).
    tick_s: the period the reference is sampled at (the control period), s; > 0 puts the
    second impulse on the nearest tick instead of up to a tick late (0: exact delay).
    duration_s: the inner's, extended if needed so the delayed copy also arrives:
    max(inner duration, inner arrival + delay). arrival_t_s: inner arrival + delay.
    """

    def __init__(self, inner, start_m, natural_frequency_rad_s: float,
                 damping_ratio: float = 0.0, tick_s: float = 0.0) -> None:
        self.inner = inner
        self.start_m = np.asarray(start_m, float).reshape(3)
        (_, self.a0), (self.delay_s, self.a1) = zv_impulses(natural_frequency_rad_s,
                                                              damping_ratio)
        if tick_s > 0.0:  # a sampled reference: the second impulse on the nearest tick
            self.delay_s = max(tick_s, round(self.delay_s / tick_s) * tick_s)
        inner_arrival = float(getattr(inner, "arrival_t_s", inner.duration_s))
        if not math.isfinite(inner_arrival):
            inner_arrival = 0.0
        self.arrival_t_s = inner_arrival + self.delay_s
        self.duration_s = max(float(inner.duration_s), self.arrival_t_s)

    def _inner_at(self, t_s: float) -> LoadReference:
        if t_s < -1e-9:  # (ticks are sums of floats: a hair under the delay is "at" it)
            ref = self.inner.update(0.0)
            z = np.zeros(3)
            return LoadReference(self.start_m.copy(), z, z.copy(), ref.yaw_rad, z.copy(),
                                 z.copy())
        return self.inner.update(max(t_s, 0.0))

    def update(self, t_s: float) -> LoadReference:
        t = float(t_s)
        if math.isnan(t):
            raise ValueError("t_s is NaN")
        t = min(max(t, 0.0), self.duration_s)
        r0 = self._inner_at(t)
        r1 = self._inner_at(t - self.delay_s)
        a0, a1 = self.a0, self.a1
        return LoadReference(_mix(r0.position_m, r1.position_m, a0, a1),
                             _mix(r0.velocity_m_s, r1.velocity_m_s, a0, a1),
                             _mix(r0.acceleration_m_s2, r1.acceleration_m_s2, a0, a1),
                             r0.yaw_rad,
                             _mix(r0.jerk_m_s3, r1.jerk_m_s3, a0, a1),
                             _mix(r0.snap_m_s4, r1.snap_m_s4, a0, a1))

    def load_on_floor(self, t_s: float, floor_z_m: float = 0.0) -> bool:
        return bool(self.update(t_s).position_m[2] <= floor_z_m + ON_FLOOR_TOLERANCE_M)


@dataclass(frozen=True)
class ZVFilter:
    """`FlightPlan.trajectory_filter`: ZV-shape the reference of every task of `kinds`.

    Tuned to `cable_length_m` (the length believed, not necessarily the one flown):
    omega_n = sqrt(g / (L cos half_angle)), damping_ratio ~ 0 (air drag only).
    Picklable (a plain dataclass), so plans carrying it cross process boundaries.
    """

    cable_length_m: float
    damping_ratio: float = 0.0
    half_angle_rad: float = 0.0
    gravity_m_s2: float = 9.81
    kinds: tuple[str, ...] = ("waypoint",)
    tick_s: float = 0.0  # the control period: the delay is rounded to it (see ZVShaped)

    @property
    def natural_frequency_rad_s(self) -> float:
        return pendulum_frequency_rad_s(self.cable_length_m, self.gravity_m_s2,
                                        self.half_angle_rad)

    @property
    def delay_s(self) -> float:
        d = zv_impulses(self.natural_frequency_rad_s, self.damping_ratio)[1][0]
        return max(self.tick_s, round(d / self.tick_s) * self.tick_s) if self.tick_s > 0 else d

    def __call__(self, spec, trajectory, start_m):
        if spec.kind not in self.kinds:
            return trajectory
        return ZVShaped(trajectory, start_m, self.natural_frequency_rad_s, self.damping_ratio,
                        self.tick_s)
