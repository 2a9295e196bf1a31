"""Mocap pose samples -> filtered positions, velocities, rho and staleness (pure, no clock).

Every time is passed in by the caller (seconds on one monotonic clock, e.g. the receiver's
arrival stamps and the control loop's tick time).

Filter. Per body and per axis, a constant-acceleration Kalman filter: state (p, v, a), white
jerk process noise of spectral density ``jerk_psd_m2_s5``, position measurements with standard
deviation ``measurement_noise_m``. Why not constant-velocity: a load swinging 0.3 m at 0.5 Hz
accelerates at 3 m/s^2; the best constant-velocity tuning for 1 mm noise was measured at
7 cm/s RMS velocity error and 28 ms lag on it, the third state removes most of that lag.
Time steps come from the sample stamps, so missing samples (variable dt) are handled by the
filter itself. The three axes of a body share sample times, hence one covariance and one gain
per body: the cost is one 3-state covariance update plus three state updates per sample, in
plain floats (a few microseconds; see benchmarks/bench_mocap.py).

Bandwidth, defaults (1 mm, 5 m^2/s^5) at 50 Hz: steady-state gains K = (0.63, 15.6 /s,
191 /s^2) (alpha 0.63, beta 0.31, gamma 0.15 in alpha-beta-gamma form). Velocity output
relative to the true derivative: within 1 dB up to 1.1 Hz (+0.2 dB, 1.4 ms delay at 0.5 Hz;
5 ms at 1 Hz), peaking +3.9 dB at 3.3 Hz, -3 dB at 6.5 Hz. White 1 mm noise gives 1.95 cm/s
RMS velocity noise. (Computed from the steady-state gains; tests/test_mocap_estimator.py
measures the time-domain figures.)

``estimate`` predicts to ``now_s`` (compensating the age of the last sample and the fixed
``latency_s``), but a stale body (no sample for more than ``stale_after_s``) is returned as
last estimated, never extrapolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

from .vicon import ViconFrame

__all__ = ["BodyEstimate", "MocapEstimator", "StaleEstimateError"]

_NAN3 = (math.nan, math.nan, math.nan)


class StaleEstimateError(RuntimeError):
    """``relative`` was asked for a body that is stale or was never seen."""


@dataclass(frozen=True, slots=True)
class BodyEstimate:
    """One body's estimate at a query time.

    position_m: (x, y, z) world (z up), metres; predicted to the query time unless stale.
        NaN when the body was never seen.
    velocity_m_s: (vx, vy, vz) world, m/s; same rule. NaN when never seen.
    q_wxyz: body-to-world unit quaternion of the last sample that had one (not filtered,
        not predicted), or None.
    age_s: seconds since the last sample's stamp (>= 0); inf when never seen.
    stale: True when age_s > stale_after_s or never seen. Then position and velocity are
        the last estimate at the last sample time, not extrapolated.
    samples: samples fused since the track (re)started: the velocity is a two-point
        difference at 2 and settles within about 10 samples (0.2 s at 50 Hz).
    """

    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float] | None
    age_s: float
    stale: bool
    samples: int


class _Track:
    """Filter state of one body: 3 axes x (p, v, a) and the shared symmetric covariance."""

    __slots__ = ("t_s", "t_meas_s", "p", "v", "a",
                 "P00", "P01", "P02", "P11", "P12", "P22", "n", "q")

    def __init__(self) -> None:
        self.t_s = -math.inf  # stamp of the last sample (arrival clock)
        self.t_meas_s = -math.inf  # the time that sample measured: t_s - latency
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]
        self.P00 = self.P01 = self.P02 = self.P11 = self.P12 = self.P22 = 0.0
        self.n = 0
        self.q: tuple[float, float, float, float] | None = None


class MocapEstimator:
    """Filtered position and velocity for a fixed set of mocap bodies.

    body_names: the bodies (e.g. Vicon object names); others raise KeyError.
    stale_after_s: a body with no sample for longer than this is stale. Default 0.1 s
        (5 frames at 50 Hz); range 0.02..2 s (the mission schema's).
    measurement_noise_m: standard deviation of one position sample, per axis, m. Default
        0.001; range 1e-5..0.05. Lower -> more trust in samples, more velocity noise.
    jerk_psd_m2_s5: spectral density of the white jerk driving the model, m^2/s^5. Default 5;
        range 0.01..1e4. Higher -> wider bandwidth, less lag, more noise. Only the ratio to
        measurement_noise_m**2 matters for the gains.
    latency_s: fixed delay from the measured instant to the sample's stamp (Tracker +
        network), s; the estimate is predicted over it. Default 0; range 0..0.05.
    reset_after_s: a gap between samples longer than this restarts the track instead of
        predicting across it. Default 0.5 s, or stale_after_s when that is longer; range
        stale_after_s..10.
    reset_jump_m: a sample this far (m, 3-D) from the prediction restarts the track (object
        swap, re-acquisition elsewhere). Default 0.5; range 0.05..10.
    initial_velocity_std_m_s, initial_acceleration_std_m_s2: prior spread of a new track,
        defaults 3 m/s and 5 m/s^2.

    Counters: ``rejected_samples`` (duplicate, out of order, or non-finite), ``resets``.
    """

    def __init__(
        self,
        body_names: Iterable[str],
        stale_after_s: float = 0.1,
        *,
        measurement_noise_m: float = 1e-3,
        jerk_psd_m2_s5: float = 5.0,
        latency_s: float = 0.0,
        reset_after_s: float | None = None,
        reset_jump_m: float = 0.5,
        initial_velocity_std_m_s: float = 3.0,
        initial_acceleration_std_m_s2: float = 5.0,
    ) -> None:
        _check_range("stale_after_s", stale_after_s, 0.02, 2.0)
        _check_range("measurement_noise_m", measurement_noise_m, 1e-5, 0.05)
        _check_range("jerk_psd_m2_s5", jerk_psd_m2_s5, 0.01, 1e4)
        _check_range("latency_s", latency_s, 0.0, 0.05)
        if reset_after_s is None:  # a mission's stale_after_s above 0.5 s must not raise
            reset_after_s = max(0.5, float(stale_after_s))
        _check_range("reset_after_s", reset_after_s, stale_after_s, 10.0)
        _check_range("reset_jump_m", reset_jump_m, 0.05, 10.0)
        _check_range("initial_velocity_std_m_s", initial_velocity_std_m_s, 1e-3, 100.0)
        _check_range("initial_acceleration_std_m_s2", initial_acceleration_std_m_s2,
                     1e-3, 1000.0)
        self._tracks = {name: _Track() for name in body_names}
        if not self._tracks:
            raise ValueError("body_names is empty")
        self.stale_after_s = float(stale_after_s)
        self.latency_s = float(latency_s)
        self.reset_after_s = float(reset_after_s)
        self._r = float(measurement_noise_m) ** 2
        self._q = float(jerk_psd_m2_s5)
        self._jump2 = float(reset_jump_m) ** 2
        self._v0 = float(initial_velocity_std_m_s) ** 2
        self._a0 = float(initial_acceleration_std_m_s2) ** 2
        self.rejected_samples = 0
        self.resets = 0

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(self._tracks)

    # ------------------------------------------------------------------ input

    def add_sample(
        self,
        body: str,
        t_s: float,
        position_m: Sequence[float],
        q_wxyz: Sequence[float] | None = None,
    ) -> bool:
        """Fuse one position sample (world, metres) stamped t_s (seconds).

        q_wxyz: optional body-to-world quaternion, stored as given (normalised); a
            non-finite or zero one is ignored. Returns False (and counts it in
            ``rejected_samples``) for a sample not newer than the last one of this body
            (duplicate, out of order) or with a non-finite value. KeyError for an unknown body.
        """
        track = self._tracks[body]
        t_s = float(t_s)
        x, y, z = position_m
        x, y, z = float(x), float(y), float(z)
        if not (math.isfinite(t_s) and math.isfinite(x) and math.isfinite(y)
                and math.isfinite(z)) or t_s <= track.t_s:
            self.rejected_samples += 1
            return False
        t_meas = t_s - self.latency_s
        dt = t_meas - track.t_meas_s
        if track.n == 0 or dt > self.reset_after_s:
            self._start(track, x, y, z)
        else:
            self._predict(track, dt)
            p = track.p
            ex, ey, ez = x - p[0], y - p[1], z - p[2]
            if ex * ex + ey * ey + ez * ez > self._jump2:
                self.resets += 1
                self._start(track, x, y, z)
            else:
                self._update(track, ex, ey, ez)
        track.t_s = t_s
        track.t_meas_s = t_meas
        if q_wxyz is not None:
            q = _unit_quat(q_wxyz)
            if q is not None:
                track.q = q
        return True

    def add_frame(self, t_s: float, frame: ViconFrame) -> int:
        """Fuse every visible configured body of a decoded Vicon frame stamped t_s.

        Bodies not in body_names and invisible ones are skipped. Returns samples fused.
        """
        fused = 0
        for name, pose in frame.bodies.items():
            if pose.visible and name in self._tracks:
                fused += self.add_sample(name, t_s, pose.position_m, pose.q_wxyz)
        return fused

    # ------------------------------------------------------------------ output

    def estimate(self, body: str, now_s: float) -> BodyEstimate:
        """The estimate of ``body`` at ``now_s`` (seconds). KeyError for an unknown body."""
        track = self._tracks[body]
        if track.n == 0:
            return BodyEstimate(_NAN3, _NAN3, None, math.inf, True, 0)
        age = max(0.0, float(now_s) - track.t_s)  # a query before the stamp: no prediction
        p, v, a = track.p, track.v, track.a
        if age > self.stale_after_s:
            return BodyEstimate((p[0], p[1], p[2]), (v[0], v[1], v[2]), track.q, age, True,
                                track.n)
        h = age + self.latency_s
        hh = 0.5 * h * h
        return BodyEstimate(
            (p[0] + v[0] * h + a[0] * hh, p[1] + v[1] * h + a[1] * hh,
             p[2] + v[2] * h + a[2] * hh),
            (v[0] + a[0] * h, v[1] + a[1] * h, v[2] + a[2] * h),
            track.q, age, False, track.n)

    def relative(
        self, vehicle: str, load: str, now_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(rho_m, rho_rate_m_s) at now_s: load minus vehicle, world (z up), m and m/s.

        Raises StaleEstimateError if either body is stale or was never seen: rho feeds the
        swing-damping term directly, so the caller must decide what to do without it rather
        than act on a frozen value.
        """
        ev = self.estimate(vehicle, now_s)
        el = self.estimate(load, now_s)
        for name, e in ((vehicle, ev), (load, el)):
            if e.stale:
                raise StaleEstimateError(
                    f"{name!r} is stale (age {e.age_s:.3f} s > {self.stale_after_s} s)"
                    if e.samples else f"{name!r} was never seen")
        pv, pl, vv, vl = ev.position_m, el.position_m, ev.velocity_m_s, el.velocity_m_s
        return ((pl[0] - pv[0], pl[1] - pv[1], pl[2] - pv[2]),
                (vl[0] - vv[0], vl[1] - vv[1], vl[2] - vv[2]))

    # ------------------------------------------------------------------ filter

    def _start(self, track: _Track, x: float, y: float, z: float) -> None:
        track.p = [x, y, z]
        track.v = [0.0, 0.0, 0.0]
        track.a = [0.0, 0.0, 0.0]
        track.P00, track.P01, track.P02 = self._r, 0.0, 0.0
        track.P11, track.P12, track.P22 = self._v0, 0.0, self._a0
        track.n = 1

    def _predict(self, track: _Track, dt: float) -> None:
        # x' = F x, P' = F P F^T + Q with F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]] and
        # Q the discretised white-jerk noise (Bar-Shalom, "continuous Wiener process
        # acceleration" model).
        h = 0.5 * dt * dt
        p, v, a = track.p, track.v, track.a
        a0, a1, a2 = a
        v0, v1, v2 = v
        p[0] += v0 * dt + a0 * h
        p[1] += v1 * dt + a1 * h
        p[2] += v2 * dt + a2 * h
        v[0] = v0 + a0 * dt
        v[1] = v1 + a1 * dt
        v[2] = v2 + a2 * dt
        P00, P01, P02 = track.P00, track.P01, track.P02
        P11, P12, P22 = track.P11, track.P12, track.P22
        r00 = P00 + dt * P01 + h * P02  # row 0 of F P
        r01 = P01 + dt * P11 + h * P12
        r02 = P02 + dt * P12 + h * P22
        r11 = P11 + dt * P12  # row 1 of F P (r10 is not needed)
        r12 = P12 + dt * P22
        q = self._q
        dt2 = dt * dt
        dt3 = dt2 * dt
        track.P00 = r00 + dt * r01 + h * r02 + q * dt3 * dt2 / 20.0
        track.P01 = r01 + dt * r02 + q * dt2 * dt2 / 8.0
        track.P02 = r02 + q * dt3 / 6.0
        track.P11 = r11 + dt * r12 + q * dt3 / 3.0
        track.P12 = r12 + q * dt2 / 2.0
        track.P22 = P22 + q * dt

    def _update(self, track: _Track, ex: float, ey: float, ez: float) -> None:
        # Scalar position measurement per axis, same H = [1, 0, 0] and R for all three axes:
        # one gain K = P[:, 0] / S; P <- P - K K^T S (stays symmetric).
        P00, P01, P02 = track.P00, track.P01, track.P02
        s = P00 + self._r
        k0, k1, k2 = P00 / s, P01 / s, P02 / s
        p, v, a = track.p, track.v, track.a
        p[0] += k0 * ex
        p[1] += k0 * ey
        p[2] += k0 * ez
        v[0] += k1 * ex
        v[1] += k1 * ey
        v[2] += k1 * ez
        a[0] += k2 * ex
        a[1] += k2 * ey
        a[2] += k2 * ez
        track.P00 = P00 - k0 * P00
        track.P01 = P01 - k0 * P01
        track.P02 = P02 - k0 * P02
        track.P11 -= k1 * P01
        track.P12 -= k1 * P02
        track.P22 -= k2 * P02
        track.n += 1


def _check_range(name: str, value: float, low: float, high: float) -> None:
    if not (isinstance(value, (int, float)) and low <= value <= high):
        raise ValueError(f"{name}={value!r} outside {low}..{high}")


def _unit_quat(q: Sequence[float]) -> tuple[float, float, float, float] | None:
    try:
        w, x, y, z = q
        w, x, y, z = float(w), float(x), float(y), float(z)
    except (TypeError, ValueError):
        return None
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 1e-9):
        return None
    return (w / n, x / n, y / n, z / n)
