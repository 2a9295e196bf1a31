"""Mocap estimator: velocity accuracy and lag on a swinging load, staleness, age, rho."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap_input.estimator import MocapEstimator, StaleEstimateError
from mocap_input.vicon import ViconFrame, BodyPose, euler_xyz_to_quat_wxyz

T_S = 0.02  # 50 Hz mocap
NOISE_M = 0.001


def pendulum_run(seed, amplitude_m=0.25, freq_hz=0.5, duration_s=30.0, dropout=0.10,
                 query_offset_s=0.0, stamp_delay_s=0.0, latency_s=None, **kwargs):
    """A 1 m pendulum's load swinging 0.25 m (about 14.5 deg) at 0.5 Hz, on a circle in x-y
    (x and y 90 deg apart), z still, sampled at 50 Hz with 1 mm Gaussian noise per axis and
    random dropouts. Each sample is stamped ``stamp_delay_s`` after it was measured; the
    estimator is told ``latency_s`` (default: the true delay). Queries once per frame,
    ``query_offset_s`` after the frame's (possibly missing) arrival. Returns arrays of the
    query times, true and estimated x velocity, x position error (after a 2 s warm-up)."""
    rng = np.random.default_rng(seed)
    w = 2.0 * math.pi * freq_hz
    if latency_s is None:
        latency_s = stamp_delay_s
    est = MocapEstimator(["load"], latency_s=latency_s, **kwargs)
    t_query, v_true, v_est, p_err = [], [], [], []
    n = int(duration_s / T_S)
    for k in range(n):
        t_meas = k * T_S
        if rng.random() >= dropout:
            pos = (amplitude_m * math.sin(w * t_meas), amplitude_m * math.cos(w * t_meas), 1.0)
            noisy = [c + rng.normal(0.0, NOISE_M) for c in pos]
            est.add_sample("load", t_meas + stamp_delay_s, noisy)
        tq = t_meas + stamp_delay_s + query_offset_s
        e = est.estimate("load", tq)
        if tq > 2.0 and not e.stale:
            t_query.append(tq)
            v_true.append(amplitude_m * w * math.cos(w * tq))
            v_est.append(e.velocity_m_s[0])
            p_err.append(e.position_m[0] - amplitude_m * math.sin(w * tq))
    return np.array(t_query), np.array(v_true), np.array(v_est), np.array(p_err)


def lag_s(t, v_est, freq_hz):
    """Delay of the estimate's fundamental w.r.t. the truth A w cos(w t)."""
    w = 2.0 * math.pi * freq_hz
    c, s = np.linalg.lstsq(np.c_[np.cos(w * t), np.sin(w * t)], v_est, rcond=None)[0]
    return math.atan2(s, c) / w  # v_est ~ R cos(w (t - lag))


# ---------------------------------------------------------------- velocity accuracy

@pytest.mark.parametrize("seed", [1, 2, 3])
def test_velocity_on_swinging_load_at_the_sample_instant(seed):
    # Measured (seeds 1-5): velocity RMS error 2.51-2.62 cm/s, lag 1.3-1.6 ms,
    # position RMS error 0.85-0.90 mm. About 2.0 cm/s of it is the noise floor (below).
    t, v_true, v_est, p_err = pendulum_run(seed)
    rms = float(np.sqrt(np.mean((v_est - v_true) ** 2)))
    lag = lag_s(t, v_est, 0.5)
    assert rms < 0.029, rms
    assert abs(lag) < 0.005, lag
    assert float(np.sqrt(np.mean(p_err ** 2))) < 0.0011
    assert len(t) > 0.85 * (28.0 / T_S)  # dropouts never made the body stale for long


@pytest.mark.parametrize("offset_s", [0.007, 0.019])
def test_velocity_between_samples_is_predicted_not_held(offset_s):
    # The control tick falls anywhere in the frame: prediction keeps the lag near zero.
    # Measured: 7 ms -> RMS 2.8 cm/s, lag 2.0 ms; 19 ms -> RMS 3.4 cm/s, lag 2.8 ms (the
    # noisy acceleration state is extrapolated further).
    # Holding the last value instead would lag by the offset itself.
    t, v_true, v_est, _ = pendulum_run(4, query_offset_s=offset_s)
    rms = float(np.sqrt(np.mean((v_est - v_true) ** 2)))
    lag = lag_s(t, v_est, 0.5)
    assert rms < (0.031 if offset_s < 0.01 else 0.038), rms
    assert abs(lag) < 0.005, lag


def test_fixed_latency_is_compensated():
    # Samples stamped 15 ms after they were measured. Declared (latency_s=0.015): measured
    # lag 2.6 ms, velocity RMS 3.3 cm/s, position RMS 1.3 mm. Not declared: lag 16.7 ms,
    # RMS 3.9 cm/s.
    t, v_true, v_est, p_err = pendulum_run(5, stamp_delay_s=0.015)
    assert abs(lag_s(t, v_est, 0.5)) < 0.005
    assert float(np.sqrt(np.mean(p_err ** 2))) < 0.0015
    t, _, v_est, _ = pendulum_run(5, stamp_delay_s=0.015, latency_s=0.0)
    assert lag_s(t, v_est, 0.5) > 0.012


def test_velocity_noise_on_a_still_body():
    # White 1 mm noise only: the velocity error is the filter's noise floor.
    # Measured: 1.96 cm/s RMS (seeds 7, 8; the steady-state gains predict 1.95 cm/s).
    rng = np.random.default_rng(7)
    est = MocapEstimator(["b"])
    vs = []
    for k in range(3000):
        est.add_sample("b", k * T_S, rng.normal(0.0, NOISE_M, 3))
        if k > 100:
            vs.append(est.estimate("b", k * T_S).velocity_m_s)
    rms = float(np.sqrt(np.mean(np.square(vs))))
    assert 0.017 < rms < 0.023, rms


def velocity_response(freq_hz, amplitude_m=0.01):
    """Gain (dB) and delay (s) of the velocity estimate on a noise-free sinusoid."""
    w = 2 * math.pi * freq_hz
    est = MocapEstimator(["b"])
    t_all, v_all = [], []
    for k in range(1000):
        t = k * T_S
        est.add_sample("b", t, (amplitude_m * math.sin(w * t), 0.0, 0.0))
        if t > 5.0:
            t_all.append(t)
            v_all.append(est.estimate("b", t).velocity_m_s[0])
    t_all, v_all = np.array(t_all), np.array(v_all)
    c, s = np.linalg.lstsq(np.c_[np.cos(w * t_all), np.sin(w * t_all)], v_all, rcond=None)[0]
    return 20 * math.log10(math.hypot(c, s) / (w * amplitude_m)), math.atan2(s, c) / w


@pytest.mark.parametrize("freq_hz, gain_db, delay_s", [
    # Measured = computed from the steady-state gains (module docstring).
    (0.5, 0.21, 0.0014),
    (1.0, 0.79, 0.0051),
    (3.27, 3.86, 0.035),  # the peak
    (6.5, -2.95, 0.044),  # the -3 dB point
])
def test_velocity_frequency_response_is_the_documented_one(freq_hz, gain_db, delay_s):
    got_gain, got_delay = velocity_response(freq_hz)
    assert got_gain == pytest.approx(gain_db, abs=0.1)
    assert got_delay == pytest.approx(delay_s, abs=0.001)


def test_new_track_settles_within_about_ten_samples():
    # Measured over 300 tracks: 7.2 cm/s RMS at 2 samples (two-point difference of 1 mm
    # noise), 2.0 cm/s from 11 samples on (the noise floor).
    errs = np.zeros((300, 12))
    for seed in range(300):
        rng = np.random.default_rng(seed)
        v = rng.uniform(-1.0, 1.0)
        est = MocapEstimator(["b"])
        for k in range(12):
            est.add_sample("b", k * T_S, (v * k * T_S + rng.normal(0.0, NOISE_M), 0.0, 0.0))
            errs[seed, k] = est.estimate("b", k * T_S).velocity_m_s[0] - v
    rms = np.sqrt(np.mean(errs ** 2, axis=0))
    assert rms[1] == pytest.approx(math.sqrt(2) * NOISE_M / T_S, rel=0.15)
    assert rms[10] < 0.025 and rms[11] < 0.025


def test_constant_velocity_is_tracked_exactly_and_predicted():
    est = MocapEstimator(["q"])
    v = np.array([0.8, -0.3, 0.2])
    p0 = np.array([1.0, 2.0, 0.5])
    for k in range(100):
        est.add_sample("q", k * T_S, p0 + v * k * T_S)
    now = 99 * T_S + 0.013
    e = est.estimate("q", now)
    np.testing.assert_allclose(e.velocity_m_s, v, atol=1e-6)
    np.testing.assert_allclose(e.position_m, p0 + v * now, atol=1e-7)
    assert e.samples == 100 and not e.stale
    assert e.age_s == pytest.approx(0.013)


def test_constant_acceleration_has_no_lag():
    # A CV filter would lag a constant acceleration; the CA filter converges to it.
    est = MocapEstimator(["q"])
    acc = 2.0
    for k in range(300):
        t = k * T_S
        est.add_sample("q", t, (0.5 * acc * t * t, 0.0, 0.0))
    now = 299 * T_S + 0.01
    e = est.estimate("q", now)
    assert e.velocity_m_s[0] == pytest.approx(acc * now, abs=1e-4)
    assert e.position_m[0] == pytest.approx(0.5 * acc * now * now, abs=1e-5)


def test_second_sample_gives_the_two_point_difference():
    est = MocapEstimator(["q"])
    est.add_sample("q", 0.0, (0.0, 0.0, 0.0))
    assert est.estimate("q", 0.0).velocity_m_s == (0.0, 0.0, 0.0)
    est.add_sample("q", 0.02, (0.02, 0.0, 0.0))  # 1 m/s
    e = est.estimate("q", 0.02)
    assert e.samples == 2
    assert e.velocity_m_s[0] == pytest.approx(1.0, rel=0.01)


# ---------------------------------------------------------------- staleness, age, gaps

def test_stale_after_timeout_and_never_extrapolated():
    est = MocapEstimator(["q"], stale_after_s=0.1)
    for k in range(51):
        est.add_sample("q", k * T_S, (0.5 * k * T_S, 0.0, 1.0))  # 0.5 m/s
    t_last = 50 * T_S
    fresh = est.estimate("q", t_last + 0.099)
    assert not fresh.stale and fresh.age_s == pytest.approx(0.099)
    assert fresh.position_m[0] == pytest.approx(0.5 * (t_last + 0.099), abs=1e-6)
    stale = est.estimate("q", t_last + 0.101)
    assert stale.stale and stale.age_s == pytest.approx(0.101)
    # Frozen at the last sample time, whatever the query time.
    assert stale.position_m[0] == pytest.approx(0.5 * t_last, abs=1e-6)
    assert est.estimate("q", t_last + 10.0).position_m == stale.position_m
    assert est.estimate("q", t_last + 10.0).age_s == pytest.approx(10.0)
    # A new sample makes it fresh again.
    est.add_sample("q", t_last + 0.2, (0.5 * (t_last + 0.2), 0.0, 1.0))
    assert not est.estimate("q", t_last + 0.2).stale


def test_age_is_time_since_last_stamp_and_query_before_stamp_is_not_predicted():
    est = MocapEstimator(["q"])
    est.add_sample("q", 10.0, (1.0, 2.0, 3.0))
    assert est.estimate("q", 10.05).age_s == pytest.approx(0.05)
    early = est.estimate("q", 9.0)
    assert early.age_s == 0.0 and early.position_m == (1.0, 2.0, 3.0)


def test_never_seen_body_is_stale_nan_with_infinite_age():
    est = MocapEstimator(["q", "load"])
    e = est.estimate("load", 1.0)
    assert e.stale and e.samples == 0 and e.age_s == math.inf and e.q_wxyz is None
    assert all(math.isnan(c) for c in (*e.position_m, *e.velocity_m_s))


def test_dropout_gap_within_reset_window_is_bridged_longer_gap_restarts():
    est = MocapEstimator(["q"], reset_after_s=0.5)
    for k in range(50):
        est.add_sample("q", k * T_S, (1.0 * k * T_S, 0.0, 0.0))  # 1 m/s
    t = 49 * T_S + 0.3  # 300 ms gap: predicted across, velocity kept
    est.add_sample("q", t, (t, 0.0, 0.0))
    e = est.estimate("q", t)
    assert e.samples == 51 and e.velocity_m_s[0] == pytest.approx(1.0, abs=1e-3)
    t2 = t + 0.6  # 600 ms gap: new track, velocity starts from scratch
    est.add_sample("q", t2, (t2, 0.0, 0.0))
    e = est.estimate("q", t2)
    assert e.samples == 1 and e.velocity_m_s == (0.0, 0.0, 0.0)


def test_jump_restarts_the_track():
    est = MocapEstimator(["q"], reset_jump_m=0.5)
    for k in range(20):
        est.add_sample("q", k * T_S, (0.0, 0.0, 1.0))
    est.add_sample("q", 20 * T_S, (2.0, 0.0, 1.0))  # object re-acquired 2 m away
    e = est.estimate("q", 20 * T_S)
    assert est.resets == 1 and e.samples == 1
    assert e.position_m == (2.0, 0.0, 1.0) and e.velocity_m_s == (0.0, 0.0, 0.0)


def test_duplicates_out_of_order_and_nonfinite_are_rejected():
    est = MocapEstimator(["q"])
    assert est.add_sample("q", 1.0, (0.0, 0.0, 0.0))
    assert est.add_sample("q", 1.02, (0.02, 0.0, 0.0))
    before = est.estimate("q", 1.02)
    assert not est.add_sample("q", 1.02, (0.02, 0.0, 0.0))  # duplicate
    assert not est.add_sample("q", 1.01, (0.5, 0.0, 0.0))  # out of order
    assert not est.add_sample("q", 1.04, (math.nan, 0.0, 0.0))
    assert not est.add_sample("q", math.inf, (0.0, 0.0, 0.0))
    assert est.rejected_samples == 4
    assert est.estimate("q", 1.02) == before


def test_unknown_body_raises_keyerror_and_bad_parameters_raise_valueerror():
    est = MocapEstimator(["q"])
    with pytest.raises(KeyError):
        est.add_sample("nope", 0.0, (0, 0, 0))
    with pytest.raises(KeyError):
        est.estimate("nope", 0.0)
    for kwargs in ({"stale_after_s": 0.0}, {"measurement_noise_m": 0.0},
                   {"jerk_psd_m2_s5": -1.0}, {"latency_s": 0.2}, {"reset_after_s": 0.05}):
        with pytest.raises(ValueError):
            MocapEstimator(["q"], **kwargs)
    with pytest.raises(ValueError):
        MocapEstimator([])


# ---------------------------------------------------------------- attitude and frames

def test_quaternion_is_normalised_and_kept_bad_ones_ignored():
    est = MocapEstimator(["q"])
    est.add_sample("q", 0.0, (0, 0, 0), q_wxyz=(2.0, 0.0, 0.0, 0.0))
    assert est.estimate("q", 0.0).q_wxyz == (1.0, 0.0, 0.0, 0.0)
    est.add_sample("q", 0.02, (0, 0, 0), q_wxyz=(0.0, 0.0, 0.0, 0.0))
    est.add_sample("q", 0.04, (0, 0, 0), q_wxyz=(math.nan, 0.0, 0.0, 1.0))
    est.add_sample("q", 0.06, (0, 0, 0))
    assert est.estimate("q", 0.06).q_wxyz == (1.0, 0.0, 0.0, 0.0)


def test_add_frame_skips_invisible_and_unknown_bodies():
    est = MocapEstimator(["quad1", "load"])
    frame = ViconFrame(3, {
        "quad1": BodyPose((1.0, 2.0, 1.5), (0.0, 0.0, math.pi / 2)),
        "load": BodyPose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), visible=False),
        "wand": BodyPose((5.0, 5.0, 5.0), (0.0, 0.0, 0.0)),
    })
    assert est.add_frame(0.5, frame) == 1
    e = est.estimate("quad1", 0.5)
    assert e.position_m == (1.0, 2.0, 1.5)
    assert e.q_wxyz == pytest.approx(euler_xyz_to_quat_wxyz((0.0, 0.0, math.pi / 2)))
    assert est.estimate("load", 0.5).samples == 0


# ---------------------------------------------------------------- rho

def swing_truth(t, length_m=1.0, theta0=math.radians(15), freq_hz=0.5, v_quad=(0.4, -0.2, 0.0)):
    """Vehicle flying straight at constant velocity, load on a planar (x-z) swing below it."""
    w = 2 * math.pi * freq_hz
    th, thd = theta0 * math.sin(w * t), theta0 * w * math.cos(w * t)
    quad = np.array([-1.0, 0.5, 2.0]) + np.array(v_quad) * t
    rho = np.array([length_m * math.sin(th), 0.0, -length_m * math.cos(th)])
    rho_rate = np.array([length_m * thd * math.cos(th), 0.0, length_m * thd * math.sin(th)])
    return quad, quad + rho, rho, rho_rate


def test_relative_is_exact_for_constant_velocities():
    est = MocapEstimator(["quad1", "load"])
    vq, vl = np.array([0.5, -0.2, 0.1]), np.array([0.3, 0.4, 0.1])
    for k in range(60):
        t = k * T_S
        est.add_sample("quad1", t, np.array([0.0, 0.0, 2.0]) + vq * t)
        est.add_sample("load", t, np.array([0.2, 0.0, 1.0]) + vl * t)
    now = 59 * T_S + 0.012
    rho, rho_rate = est.relative("quad1", "load", now)
    np.testing.assert_allclose(rho, np.array([0.2, 0.0, -1.0]) + (vl - vq) * now, atol=1e-7)
    np.testing.assert_allclose(rho_rate, vl - vq, atol=1e-6)


def test_relative_rho_and_rate_for_a_swinging_load_noise_free():
    est = MocapEstimator(["quad1", "load"])
    rho_err, rate_err = [], []
    for k in range(500):
        t = k * T_S
        quad, load, _, _ = swing_truth(t)
        est.add_sample("quad1", t, quad)
        est.add_sample("load", t, load)
        if t > 1.0:
            now = t + 0.01  # mid-frame control tick
            rho, rho_rate = est.relative("quad1", "load", now)
            _, _, rho_true, rate_true = swing_truth(now)
            rho_err.append(np.array(rho) - rho_true)
            rate_err.append(np.array(rho_rate) - rate_true)
    rho_err, rate_err = np.abs(rho_err), np.abs(rate_err)
    # Measured: rho worst 0.58 mm; rho rate worst 2.9 cm/s, RMS 1.2 cm/s. With no noise this
    # is the filter's deterministic error on a 0.5 Hz swing (+0.2 dB velocity gain there).
    assert rho_err.max() < 0.001
    assert rate_err.max() < 0.035
    assert float(np.sqrt(np.mean(np.square(rate_err)))) < 0.015
    # z points up: the load hangs below, rho_z = -L cos(theta).
    assert rho[2] == pytest.approx(-math.cos(math.radians(15) * math.sin(math.pi * now)),
                                   abs=1e-3)


def test_relative_rate_with_noise_and_dropouts():
    rng = np.random.default_rng(11)
    est = MocapEstimator(["quad1", "load"])
    errs = []
    for k in range(1500):
        t = k * T_S
        quad, load, _, _ = swing_truth(t)
        for name, pos in (("quad1", quad), ("load", load)):
            if rng.random() >= 0.1:
                est.add_sample(name, t, pos + rng.normal(0.0, NOISE_M, 3))
        if t > 2.0:
            try:
                _, rate = est.relative("quad1", "load", t)
            except StaleEstimateError:
                continue
            errs.append(np.array(rate) - swing_truth(t)[3])
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    # Measured (seeds 11-13): 2.8-3.4 cm/s per axis; rho itself 1.1-1.3 mm. Both bodies'
    # noise adds, about sqrt(2) times one body's floor.
    assert np.all(rms < 0.038), rms


def test_relative_raises_when_a_body_is_stale_or_never_seen():
    est = MocapEstimator(["quad1", "load"], stale_after_s=0.1)
    est.add_sample("quad1", 0.0, (0.0, 0.0, 2.0))
    with pytest.raises(StaleEstimateError, match="never seen"):
        est.relative("quad1", "load", 0.0)
    est.add_sample("load", 0.0, (0.0, 0.0, 1.0))
    assert est.relative("quad1", "load", 0.05)[0] == pytest.approx((0.0, 0.0, -1.0))
    with pytest.raises(StaleEstimateError, match="stale"):
        est.relative("quad1", "load", 0.2)


# ---------------------------------------------------------------- filter algebra

def test_filter_matches_a_textbook_numpy_kalman_filter():
    """The hand-expanded float code equals the matrix form on random dt and data."""
    rng = np.random.default_rng(3)
    r, q = 1e-6, 5.0
    est = MocapEstimator(["b"], measurement_noise_m=1e-3, jerk_psd_m2_s5=q,
                         reset_after_s=10.0, reset_jump_m=10.0)
    t = 0.0
    x = P = None
    for k in range(200):
        dt = rng.choice([0.02, 0.04, 0.06, 0.013])
        t += dt
        z = rng.normal(0.0, 0.05, 3) + np.array([math.sin(t), 0.3 * t, 1.0])
        est.add_sample("b", t, z)
        if x is None:
            x = np.zeros((3, 3))
            x[0] = z
            P = np.diag([r, 9.0, 25.0])
        else:
            F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
            Q = q * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                              [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                              [dt**3 / 6, dt**2 / 2, dt]])
            x = F @ x
            P = F @ P @ F.T + Q
            S = P[0, 0] + r
            K = P[:, 0] / S
            x = x + np.outer(K, z - x[0])
            P = (np.eye(3) - np.outer(K, [1, 0, 0])) @ P
    e = est.estimate("b", t)
    np.testing.assert_allclose(e.position_m, x[0], atol=1e-9)
    np.testing.assert_allclose(e.velocity_m_s, x[1], atol=1e-7)
    tr = est._tracks["b"]
    np.testing.assert_allclose([tr.P00, tr.P01, tr.P02, tr.P11, tr.P12, tr.P22],
                               [P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]],
                               rtol=1e-6, atol=1e-15)


def test_a_stale_limit_above_half_a_second_is_accepted_and_gaps_below_it_keep_the_track():
    """A mission may ask mocap.stale_after_s up to 1 s (a tolerant soak does): the track's
    reset gap follows it instead of the 0.5 s default refusing the estimator at start."""
    est = MocapEstimator(["q"], stale_after_s=1.0)
    assert est.reset_after_s == 1.0
    for k in range(10):
        est.add_sample("q", 0.02 * k, (0.01 * k, 0.0, 1.0))
    est.add_sample("q", 0.18 + 0.8, (0.098, 0.0, 1.0))  # after a 0.8 s gap: same track
    e = est.estimate("q", 1.0)
    assert not e.stale and e.samples == 11
    assert MocapEstimator(["q"]).reset_after_s == 0.5
