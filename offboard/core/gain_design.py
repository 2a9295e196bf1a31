"""Outer-loop gains designed from the declared rig (``gains: auto``), and their predicted figures.

Pure: numbers in, numbers out (numpy only, no I/O, no clock). World ENU, SI units.
The derivation is in docs/architecture.md ("Gains from the rig").

Model (per horizontal axis, linearised about hover; the same for x and y):

* the vehicle of mass ``m_Q`` carries its share ``m = m_L / n`` of the load on a pendulum of
  effective length ``l`` (``L`` for one vehicle; ``L cos(alpha)`` for the formation's swing
  mode across its axis, where every cable leans ``alpha`` from the vertical);
* eq. 14 turns the commanded acceleration ``u`` into a tilt setpoint
  ``phi_sp = k_h m_Q u / ((m_Q + m) g)``; ``k_h`` (declared over true hover thrust) is 1 on the
  declared rig. The inner loop (PX4's attitude P, rate PID, motor lag: the transfer function of
  :func:`sitl_plant.autopilot.attitude_p_for`, time constant ``tau_att``) makes the tilt;
* ``m_Q x'' = (m_Q + m) g phi + m g theta`` (the cable pulls the vehicle towards the load) and
  ``l theta'' = -g theta - x''`` (theta the load's angle under the vehicle, rho = l theta);
* eq. 13 + 16 on the app's estimate, updated at ``rate_hz`` and held (ZOH):
  ``u = -kp x - ki int(x) - kd x' + kp_load rho + kd_load rho'``, clamped to the horizontal
  acceleration (or the tilt) limit. The estimate is mocap_input.estimator's: the sample taken
  ceil(latency / T) ticks ago through its constant-acceleration Kalman filter, predicted over
  its age (`_sample_delay`, `estimator_gain`); without the filter the model was pessimistic
  about a large kp_load.

It is lifted exactly to one control period and the design keeps the shipped gains where the
model says they do the job (`_shipped_suffice`), else searches kp, kd,
kp_load, kd_load (ki a fixed share of kp; z gains and cable_pull_feedback are not designed) for the smallest swing settle on the declared rig and
on the variations the tuner draws (:data:`VARIATIONS`), every variation stable and damped,
no worse than the shipped gains where those are on target and the step arriving at most 10 %
later than with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np

__all__ = ["Rig", "HorizontalGains", "Prediction", "Variation", "VARIATIONS", "SHIPPED",
           "FORMATION", "predict", "design", "DesignResult"]

G = 9.81
POKE_DEG = 15.0
STEP_M = 2.0 * math.sqrt(2.0)       # the paper's step (1, 1) -> (-1, -1) m
SETTLE_DEG = 1.0
DESIGN_MARGIN = 0.9                 # the design settles under 0.9 deg (the tuner's margin)
SUBSTEPS = 4                        # per control period: delay_margin_s's resolution
KI_SHARE = 0.19                     # ki_xy = KI_SHARE * kp_xy (the shipped 0.3 / 1.6)
# PX4-like rate loop of sitl_plant.autopilot.AutopilotGains (roll): rate P, I, D
RATE_P, RATE_I, RATE_D = 28.0, 5.0, 0.05
# the design's targets, in T_pend, on the declared rig (the 1.3 / 2.0 with margin)
POKE_TARGET_T, STEP_TARGET_T = 1.1, 1.7
MIN_DAMPING = 0.06                  # every variation's closed loop at least this damped
VARIATION_FACTOR = 3.0              # the variations' settles against this many times the targets
PEAK_DEG = 30.0                     # a swing past this on any variation is penalised (the
                                    # mission's swing_limit_deg, 45, is a failure)
# where the design above misses the targets on the declared rig: once more with the variations
# held looser (their settles against 4x the targets, damped 0.05), kept if on target there
RELAXED_FACTOR, RELAXED_MIN_DAMPING = 4.0, 0.05
POKE_GOAL_T, STEP_GOAL_T = 1.3, 2.0  # the targets, predicted at 1 deg
GOAL_MARGIN = 0.95                  # the looser search where the design is predicted past this
                                    # share of a target (flown within 0.1 T_pend of predicted:
                                    # L 0.57 m, 0.127 kg, 11 ms, step 1.98 T_pend, flown 2.01)
SHIPPED_MIN_DAMPING = 0.03          # the shipped gains kept only this damped on every variation
# the app's mocap filter (mocap_input.estimator.MocapEstimator's defaults, pinned by a test):
# per position sample noise, m, and the white jerk's spectral density, m^2/s^5
ESTIMATOR_NOISE_M = 1e-3
ESTIMATOR_JERK_PSD = 5.0


@dataclass(frozen=True)
class Rig:
    """What the design knows about the rig (the mission's declared values).

    n_vehicles; vehicle_mass_kg (each; the lightest for several); load_mass_kg;
    cable_length_m (mean); half_angle_rad (0 for one vehicle); hover_thrust;
    attitude_time_constant_s (the inner loop, PX4-like); motor_time_constant_s;
    latency_s (mocap pose to the controller); rate_hz (the control loop, = mocap rate);
    accel_limit_m_s2 (horizontal; the tilt limit folded in, `accel_limit`);
    load_drag_n_s_m: the load's air drag, linearised (the plant's default drag at a swing's
    0.2 m/s: 0.003 + 2 * 0.006 * 0.1 N s/m, rounded).
    """

    n_vehicles: int = 1
    vehicle_mass_kg: float = 0.5
    load_mass_kg: float = 0.022
    cable_length_m: float = 1.0
    half_angle_rad: float = 0.0
    hover_thrust: float = 0.5
    attitude_time_constant_s: float = 0.125
    motor_time_constant_s: float = 0.02
    latency_s: float = 0.01
    rate_hz: float = 50.0
    accel_limit_m_s2: float = 5.0
    load_drag_n_s_m: float = 0.004

    @property
    def pendulum_length_m(self) -> float:
        """The swing mode's length: L, or L cos(alpha) across a formation's axis."""
        return self.cable_length_m * math.cos(self.half_angle_rad)

    @property
    def period_s(self) -> float:
        """T_pend = 2 pi sqrt(L / g), on the cable length (as the tuner and reports use)."""
        return 2.0 * math.pi * math.sqrt(self.cable_length_m / G)


def accel_limit(max_horizontal_accel_m_s2: float, tilt_max_deg: float, vehicle_mass_kg: float,
                load_share_kg: float) -> float:
    """The horizontal acceleration the vehicle can be commanded: the outer loop's own limit,
    or what the tilt limit leaves (eq. 14: tan(tilt) (m_Q + m) g / m_Q), whichever is less."""
    tilt = math.tan(math.radians(tilt_max_deg)) * (vehicle_mass_kg + load_share_kg) * G \
        / vehicle_mass_kg
    return min(max_horizontal_accel_m_s2, tilt)


@dataclass(frozen=True)
class HorizontalGains:
    """The horizontal part of eq. 13 and eq. 16 (x and y alike)."""

    kp: float
    kd: float
    ki: float
    kp_load: float
    kd_load: float
    cable_pull_feedback: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.kp, self.kd, self.ki, self.kp_load, self.kd_load,
                         self.cable_pull_feedback])


SHIPPED = HorizontalGains(kp=1.6, kd=3.7, ki=0.3, kp_load=7.0, kd_load=0.95)
"""The schema's default (the paper's rig's) horizontal gains, for comparison."""
FORMATION = replace(SHIPPED, kp_load=3.0)
"""Three vehicles or more: the shipped gains with eq. 16's P at 3. Their cables fix the load to
the formation, and on cables a few % apart each vehicle's P pulls its own cable towards a
direction the others do not allow: nine rigs, 7 flights each (declared, 6 held-out draws),
the 2.83 m step's worst arrival 7.1-7.3 s at 3 against 7.6-11.6 s (once never) at 7, no
failure with either (lockstep sim; started hovering, before the take-off starts and the
acceleration cap, 7 drifted a formation into the geofence on 3 of 42 flights, 3 on none)."""


@dataclass(frozen=True)
class Variation:
    """A rig as it may really be, relative to the declared: the tuner's draws' ranges."""

    name: str
    load_factor: float = 1.0
    cable_factor: float = 1.0
    hover_offset: float = 0.0
    inner_loop_speed: float = 1.0
    latency_add_s: float = 0.0


VARIATIONS: tuple[Variation, ...] = (
    Variation("declared"),
    Variation("heavy, slow, late", 1.3, 1.05, 0.05, 0.7, 0.020),
    Variation("light, fast", 0.7, 0.95, -0.05, 1.5, 0.0),
    Variation("heavy, short, fast, late", 1.3, 0.95, -0.05, 1.5, 0.020),
    Variation("light, long, slow, late", 0.7, 1.05, 0.05, 0.7, 0.020),
)
"""Corners of the tuner's draws (offboard.studies.tune.draws.UNKNOWNS): load mass x0.7-1.3,
cables x0.95-1.05, hover thrust +-0.05, inner loop x0.7-1.5 as fast, latency +0-20 ms."""


@dataclass(frozen=True)
class Prediction:
    """What the model predicts for one set of gains on one rig.

    damping: the swing mode's damping ratio (< 0: it grows); min_damping: the least damped
    closed-loop pole's; stable; poke_settle_T / step_settle_T: a 15 deg poke / the paper's
    2.83 m step, time until the swing stays under 1 deg, in T_pend (inf: not in 10 T_pend);
    step_arrive_s: the load within 10 cm of the goal for good after the step, s;
    peak_swing_deg: the largest swing of either; delay_margin_s: how much more delay the loop
    takes before it goes unstable (0: unstable already).
    """

    damping: float
    min_damping: float
    stable: bool
    poke_settle_T: float
    step_settle_T: float
    step_arrive_s: float
    peak_swing_deg: float
    delay_margin_s: float


# ------------------------------------------------------------------------------ the model

def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential (scaling and squaring with a Taylor series; numpy only)."""
    norm = float(np.abs(a).sum(axis=1).max()) if a.size else 0.0
    k = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    x = a / (2.0 ** k)
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for i in range(1, 14):
        term = term @ x / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def _inner_loop(tau_att_s: float, tau_motor_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space (A, B, C) of tilt / tilt setpoint: attitude P 1/tau_att, the rate PID,
    the motor lag (sitl_plant.autopilot.attitude_p_for's transfer function)."""
    kp = 1.0 / tau_att_s
    den = np.array([tau_motor_s, 1.0 + RATE_D, RATE_P, RATE_I + RATE_P * kp, RATE_I * kp])
    num = np.array([0.0, 0.0, 0.0, kp * RATE_P, kp * RATE_I])
    den, num = den / den[0], num / den[0]
    n = 4
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros(n)
    b[0] = 1.0
    c = num[1:]
    return a, b, c


@dataclass(frozen=True)
class _Lifted:
    """One control period, exactly: S' = P S + Q u, u = F S before the clamp.

    The plant, the delay and the hold do not depend on the gains: `rows` are the measured
    [x, x', rho, rho'] over S, and F = -kp x - kd x' - ki z + kp_load rho + kd_load rho'."""

    p: np.ndarray
    q: np.ndarray
    rows: np.ndarray
    length_m: float   # pendulum length l (rho = l theta)
    pull_per_rho: float   # eq. 14's pull compensation per metre of rho, m/s^2 / m
    x_states: tuple = (0,)   # every state that holds the vehicle's x (plant, delay, filter)

    def f(self, gains: HorizontalGains) -> np.ndarray:
        r = self.rows
        kp_load = gains.kp_load - gains.cable_pull_feedback * self.pull_per_rho
        f = -gains.kp * r[0] - gains.kd * r[1] + kp_load * r[2] + gains.kd_load * r[3]
        f[-1] -= gains.ki
        return f

    def closed(self, gains: HorizontalGains) -> np.ndarray:
        return self.p + np.outer(self.q, self.f(gains))


_LIFT_CACHE: dict = {}


def _ca_transition(dt: float) -> np.ndarray:
    """The constant-acceleration model's (p, v, a) transition over `dt` (the estimator's F)."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def estimator_gain(period_s: float, noise_m: float = ESTIMATOR_NOISE_M,
                   jerk_psd: float = ESTIMATOR_JERK_PSD) -> np.ndarray:
    """Steady-state gain K (3,) of the app's constant-acceleration Kalman filter on position
    samples every `period_s` (mocap_input.estimator: white jerk, Bar-Shalom's Q)."""
    dt = period_s
    f = _ca_transition(dt)
    q = jerk_psd * np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                             [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                             [dt ** 3 / 6, dt ** 2 / 2, dt]])
    r = noise_m * noise_m
    p = np.diag([r, 9.0, 25.0])
    k = np.zeros(3)
    for _ in range(2000):
        p = f @ p @ f.T + q
        k_new = p[:, 0] / (p[0, 0] + r)
        p = p - np.outer(k_new, p[0])
        if np.allclose(k_new, k, rtol=1e-12, atol=0.0):
            break
        k = k_new
    return k_new


def _lift(rig: Rig, var: Variation, extra_delay_s: float = 0.0,
          slots: Optional[int] = None) -> _Lifted:
    key = (rig, var, round(extra_delay_s, 6), slots)
    hit = _LIFT_CACHE.get(key)
    if hit is None:
        if len(_LIFT_CACHE) > 512:
            _LIFT_CACHE.clear()
        hit = _LIFT_CACHE[key] = _build_lift(rig, var, extra_delay_s, slots)
    return hit


def _build_lift(rig: Rig, var: Variation, extra_delay_s: float,
                slots: Optional[int]) -> _Lifted:
    m_q = rig.vehicle_mass_kg
    m = rig.load_mass_kg * var.load_factor / rig.n_vehicles
    m_decl = rig.load_mass_kg / rig.n_vehicles
    ell = rig.pendulum_length_m * var.cable_factor
    k_h = rig.hover_thrust / min(0.95, max(0.05, rig.hover_thrust + var.hover_offset))
    ag, bg, cg = _inner_loop(rig.attitude_time_constant_s / var.inner_loop_speed,
                             rig.motor_time_constant_s)
    # continuous plant: [x, v, theta, omega, inner loop (4)], input u (commanded accel)
    n = 8
    a = np.zeros((n, n))
    b = np.zeros(n)
    a[0, 1] = 1.0
    a_v = np.zeros(n)                   # x'' as a row over the state
    a_v[4:] = (m_q + m) * G / m_q * cg
    a_v[2] = m / m_q * G
    a[1] = a_v
    a[2, 3] = 1.0
    a[3] = -a_v / ell
    a[3, 2] -= G / ell
    drag = rig.load_drag_n_s_m / max(m * rig.n_vehicles, 1e-6)   # on the load's velocity
    a[3, 1] -= drag / ell                                          # x_L' = x' + l theta'
    a[3, 3] -= drag
    a[4:, 4:] = ag
    b[4:] = bg * k_h * m_q / ((m_q + m_decl) * G)   # eq. 14 uses the declared load
    period = 1.0 / rig.rate_hz
    h = period / SUBSTEPS
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = a * h, b * h
    e = _expm(aug)
    ad, bd = e[:n, :n], e[:n, n]
    # the delay: the sample the app has at a tick was taken `back` ticks earlier; its estimate
    # is that sample filtered and predicted over its age (`_sample_delay`)
    back, age_s = _sample_delay(rig, var, extra_delay_s)
    n_slots = back if slots is None else max(slots, back)
    c = np.zeros((4, n))                # measured outputs [x, v, rho, rho'] of the plant
    c[0, 0] = c[1, 1] = 1.0
    c[2, 2] = c[3, 3] = ell
    ns = n + 4 * n_slots + 6 + 1        # plant, slots, filter (p, v, a of x, rho), integrator
    i_f = n + 4 * n_slots
    iz = ns - 1
    seen = np.zeros((4, ns))            # what the mocap delivers now: the plant `back` ticks ago
    if back == 0:
        seen[:, :n] = c
    else:
        k0 = n + 4 * (back - 1)
        seen[:, k0:k0 + 4] = np.eye(4)
    # the controller acts on the app's filter (mocap_input.estimator), not on the samples: its
    # velocity is 8 % high, 1.3 deg late at 5.6 rad/s (measured on the estimator), which damps
    # a swing under a large K_pL visibly more than the samples themselves would
    y = np.zeros((4, ns))               # p + age v + age^2 / 2 a, v + age a (x, then rho)
    for r, j in ((0, i_f), (2, i_f + 3)):
        y[r, j:j + 3] = (1.0, age_s, 0.5 * age_s * age_s)
        y[r + 1, j + 1:j + 3] = (1.0, age_s)
    kf = estimator_gain(period)
    ff = _ca_transition(period)
    upd = np.eye(ns + 1)                # a sample's update: f <- (I - K H) F f + K y
    for j, row in ((i_f, 0), (i_f + 3, 2)):
        upd[j:j + 3, j:j + 3] = ff - np.outer(kf, ff[0])
        upd[j:j + 3, :ns] += np.outer(kf, seen[row])
    # period map on [S, u]: tick (integrator), then SUBSTEPS plant steps with a record
    tot = ns + 1
    tick = np.eye(tot)
    tick[iz, :ns] += period * y[0]
    step = np.eye(tot)
    step[:n, :n] = ad
    step[:n, ns] = bd
    rec = np.eye(tot)
    if n_slots > 0:
        rec[n:n + 4 * n_slots, n:n + 4 * n_slots] = 0.0
        rec[n:n + 4, :n] = c
        if n_slots > 1:
            rec[n + 4:n + 4 * n_slots, n:n + 4 * (n_slots - 1)] = np.eye(4 * (n_slots - 1))
    mp = tick
    for i in range(SUBSTEPS):
        if back > 0 and i == 0:         # the sample is taken on the tick
            mp = rec @ mp
        mp = step @ mp
    mp = upd @ mp                       # the next tick's sample, filtered
    # cable_pull_feedback: eq. 14 adds m g c_h / c_z with c the measured cable, -m g rho / l
    # for the vehicle's force m_Q u: as if kp_load were smaller by (m / m_Q) g / l
    xs = (0, *(n + 4 * j for j in range(n_slots)), i_f)
    return _Lifted(mp[:ns, :ns], mp[:ns, ns], y, ell, m_decl / m_q * G / ell, xs)


def _sample_delay(rig: Rig, var: Variation, extra_s: float = 0.0) -> tuple[int, float]:
    """(periods, age s): the mocap samples at the ticks (as the lockstep sim does) and each
    sample arrives `latency` later, so the newest one at a tick was taken ceil(latency / T)
    ticks earlier, and the estimator predicts it forward by its age, that many periods less
    the latency (mocap_input.estimator.estimate)."""
    period = 1.0 / rig.rate_hz
    lat = rig.latency_s + var.latency_add_s + extra_s
    back = max(0, math.ceil(lat / period - 1e-9))
    return back, back * period - lat


def _slots_for(rig: Rig, var: Variation, extra: float = 0.0) -> int:
    return _sample_delay(rig, var, extra)[0]


def _damping(lift: _Lifted, gains: HorizontalGains, period_s: float
             ) -> tuple[float, float, bool]:
    """(swing mode damping, least damping, stable) of a lifted loop with these gains."""
    z, v = np.linalg.eig(lift.closed(gains))
    stable = bool(np.all(np.abs(z) < 1.0 - 1e-9))
    nz = np.abs(z) > 1e-9
    s = np.full(z.shape, -1e3 + 0j)
    s[nz] = np.log(z[nz]) / period_s
    zeta = np.where(np.abs(s) > 1e-9, -s.real / np.maximum(np.abs(s), 1e-12), 1.0)
    least = float(zeta.min())
    # the swing mode: the oscillatory pole whose eigenvector moves rho most against x
    ell = lift.length_m
    rho = np.abs(v[2]) * ell
    x = np.abs(v[0])
    share = rho / (rho + x + 1e-12)
    osc = (s.imag > 0.2) & (np.abs(s) < 60.0)
    if not osc.any():
        return least, least, stable
    k = int(np.argmax(np.where(osc, share, -1.0)))
    return float(zeta[k]), least, stable


def _simulate(lifts: Sequence[_Lifted], gains: HorizontalGains, rig: Rig,
              var_cables: Sequence[float], duration_s: float, a_max: float,
              stride: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly a poke and a step on each lifted loop (batched).

    One period at a time while the clamp acts on any row; then `stride` periods at a time,
    each row with the integrator held while its error is outside the integral zone
    (integral_zone_m, per axis of the diagonal step) and running inside it.
    Returns (times_s, swing_deg (2B, K), load_error_m (2B, K)): rows 0..B-1 the pokes,
    B..2B-1 the steps."""
    nb = len(lifts)
    ns = lifts[0].p.shape[0]
    period = 1.0 / rig.rate_hz
    p = np.stack([lf.p for lf in lifts] * 2)
    q = np.stack([lf.q for lf in lifts] * 2)
    f = np.stack([lf.f(gains) for lf in lifts] * 2)
    ell = np.array([lf.length_m for lf in lifts] * 2)
    cable = np.array(list(var_cables) * 2) * rig.cable_length_m
    s = np.zeros((2 * nb, ns))
    # a poke: the load moving, the vehicle still (sized as sim_setup sizes swing_deg)
    v0 = np.sqrt(2.0 * G * cable[:nb] * (1.0 - math.cos(math.radians(POKE_DEG))))
    s[:nb, 3] = v0 / ell[:nb]
    for j in lifts[0].x_states:         # a step: the reference jumps by STEP_M (the vehicle,
        s[nb:, j] = -STEP_M              # what the mocap saw of it and the filter, at -STEP_M)
    iz = ns - 1
    k_total = int(round(duration_s / period))
    times, swings, errs = [], [], []
    zone = 0.3 / math.sqrt(2.0)
    k = 0

    def record():
        times.append(k * period)
        swings.append(s[:, 2])
        errs.append(s[:, 0] + ell * s[:, 2])

    while k < k_total:   # the clamp, one period at a time
        u_lin = (f * s).sum(axis=1)
        u = np.clip(u_lin, -a_max, a_max)
        if np.all(u == u_lin):
            break
        hold = np.abs(s[:, 0]) > zone
        z_before = s[:, iz].copy()
        s = np.matmul(p, s[:, :, None])[:, :, 0] + q * u[:, None]
        s[hold, iz] = z_before[hold]
        k += 1
        record()
    m_on = p + q[:, :, None] * f[:, None, :]
    m_off = m_on.copy()
    m_off[:, iz, :] = 0.0
    m_off[:, iz, iz] = 1.0               # the integrator held
    m_on, m_off = _power(m_on, stride), _power(m_off, stride)
    while k < k_total:
        inside = np.abs(s[:, 0]) <= zone
        m = m_on if inside.all() else np.where(inside[:, None, None], m_on, m_off)
        s = np.matmul(m, s[:, :, None])[:, :, 0]
        k += stride
        record()
    with np.errstate(over="ignore", invalid="ignore"):
        sw = np.degrees(np.abs(np.array(swings).T) * (ell / cable)[:, None])
        err = np.abs(np.array(errs).T)
    return np.array(times), sw, err


def _power(m: np.ndarray, k: int) -> np.ndarray:
    out = m
    for _ in range(k - 1):
        out = np.matmul(m, out)
    return out


def _last_over(t: np.ndarray, x: np.ndarray, limit: float) -> float:
    """Time after which every sample of x stays under `limit` (inf: the last is over)."""
    over = np.nonzero(~(x < limit))[0]
    if over.size == 0:
        return 0.0
    k = int(over[-1])
    return math.inf if k == len(t) - 1 else float(t[k])


def _envelope_settle(t: np.ndarray, x: np.ndarray, limit: float) -> float:
    """`_last_over` made continuous in the gains, for the search: where the envelope of the
    decaying swing crosses `limit`, interpolated in log between the last peak over it and
    the next peak (a peak sinking under the limit moves this by nothing, `_last_over` by
    half a swing)."""
    k_last = _last_over(t, x, limit)
    if k_last == 0.0 or not math.isfinite(k_last):
        return k_last
    k = int(np.searchsorted(t, k_last))
    inner = (x[1:-1] >= x[:-2]) & (x[1:-1] >= x[2:])
    peaks = np.nonzero(inner)[0] + 1
    before, after = peaks[peaks <= k], peaks[peaks > k]
    if before.size == 0 or after.size == 0:
        return k_last
    i, j = int(before[-1]), int(after[0])
    a, b = float(x[i]), float(x[j])
    if not (a >= limit > b > 0.0):
        return k_last
    return float(t[i] + (t[j] - t[i]) * math.log(a / limit) / math.log(a / b))


def _settle_sets(rig: Rig, variations: Sequence[Variation], gains: HorizontalGains,
                 threshold_deg: float, duration_s: float) -> tuple[list, list]:
    """One batched flight of every variation's poke and step; per variation (poke settle s,
    step settle s, step arrival s, peak swing deg), the settles as the last crossing of
    `threshold_deg` (what a flight measures) and by `_envelope_settle` (smooth in the gains:
    the simplex's)."""
    slots = max(_slots_for(rig, v) for v in variations)
    lifts = [_lift(rig, v, slots=slots) for v in variations]
    t, sw, err = _simulate(lifts, gains, rig, [v.cable_factor for v in variations],
                           duration_s, rig.accel_limit_m_s2)
    nb = len(variations)
    raw, smooth = [], []
    for i in range(nb):
        poke, step = sw[i], sw[nb + i]
        if not (np.all(np.isfinite(poke)) and np.all(np.isfinite(step))):
            raw.append((math.inf, math.inf, math.inf, math.inf))
            smooth.append(raw[-1])
            continue
        arrive, peak = _last_over(t, err[nb + i], 0.1), float(max(poke.max(), step.max()))
        raw.append((_last_over(t, poke, threshold_deg), _last_over(t, step, threshold_deg),
                    arrive, peak))
        smooth.append((_envelope_settle(t, poke, threshold_deg),
                       _envelope_settle(t, step, threshold_deg), arrive, peak))
    return raw, smooth


def _settles(rig: Rig, variations: Sequence[Variation], gains: HorizontalGains,
             threshold_deg: float, duration_s: float, smooth: bool = False):
    """Per variation: (poke settle s, step settle s, step arrival s, peak swing deg); the
    settles by `_envelope_settle` where `smooth`."""
    return _settle_sets(rig, variations, gains, threshold_deg, duration_s)[1 if smooth else 0]


def delay_margin_s(rig: Rig, gains: HorizontalGains, var: Variation = VARIATIONS[0],
                   limit_s: float = 0.3) -> float:
    """How much more delay than declared the loop takes before it goes unstable, s (to the
    model's sub-step, a quarter period; 0 if it is unstable as declared)."""
    period = 1.0 / rig.rate_hz
    h = period / SUBSTEPS

    def stable(k: int) -> bool:
        return _damping(_build_lift(rig, var, k * h, None), gains, period)[2]

    if not stable(0):
        return 0.0
    lo, hi = 0, int(round(limit_s / h))
    if stable(hi):
        return limit_s
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo * h


def predict(rig: Rig, gains: HorizontalGains, var: Variation = VARIATIONS[0]) -> Prediction:
    """The model's figures for `gains` on `rig` (as declared, or as `var` has it)."""
    period = 1.0 / rig.rate_hz
    zeta, least, stable = _damping(_lift(rig, var), gains, period)
    tp = rig.period_s
    poke, step, arrive, peak = _settles(rig, [var], gains, SETTLE_DEG, 10.0 * tp)[0]
    return Prediction(zeta, least, stable, poke / tp if stable else math.inf,
                      step / tp if stable else math.inf, arrive, peak,
                      delay_margin_s(rig, gains, var))


# ------------------------------------------------------------------------------ the design

@dataclass(frozen=True)
class DesignResult:
    gains: HorizontalGains
    cost: float
    evaluations: int
    robust_damping: float   # the least damping over the variations


# the search space: log kp, kd, kp_load, kd_load; cable_pull_feedback 0..PULL_MAX as it is
PULL_MAX = 0.0
# kp_xy at least KP_MIN: the position loop also holds a formation against what the model does
# not have (its in-plane pull, a load set down while landing): n2 L 2 m 0.2 kg at 40 ms, kp
# 0.85 let a vehicle out of the geofence while landing on 2 of 6 held-out draws. One vehicle
# has no formation to hold: KP_MIN_SINGLE. At 1.2 the design sat on the bound on short cables
# with a slow inner loop or 26-30 ms, where the step settles past 2 T_pend (nine such rigs, 2
# on target; at 0.8, 5). 24 random one-vehicle rigs (L 0.5-2 m, 10-200 g, 10-30 ms, inner
# loop 0.08-0.18 s) flew their declared rig and 5 held-out draws each without failure with
# either floor, all on target; of the 8 whose gains moved, the held-out worst step is better
# on 6, the worst poke on 4 (the search's seed grid starts from 1.2 either way: started from
# 0.8 it kept the shipped gains on L 1.5 m, 0.2 kg, 30 ms, least damped 0.022)
KP_MIN = 1.2
KP_MIN_SINGLE = 0.8
_LOW = np.array([*np.log([KP_MIN, 0.5, 0.05, 0.05]), 0.0])
_HIGH = np.array([*np.log([8.0, 10.0, 20.0, 6.0]), PULL_MAX])


def kp_min(rig: Rig) -> float:
    """The least kp_xy the design takes for `rig` (see KP_MIN)."""
    return KP_MIN_SINGLE if rig.n_vehicles == 1 else KP_MIN


def _low(rig: Rig) -> np.ndarray:
    return np.array([math.log(kp_min(rig)), *_LOW[1:]])


def _to_x(g: HorizontalGains) -> np.ndarray:
    return np.array([*np.log([g.kp, g.kd, max(g.kp_load, 0.05), g.kd_load]),
                     g.cable_pull_feedback])


def _from_x(x: np.ndarray, low: np.ndarray = _LOW) -> HorizontalGains:
    x = np.clip(x, low, _HIGH)
    kp, kd, kpl, kdl = np.exp(x[:4])
    return HorizontalGains(kp=float(kp), kd=float(kd), ki=float(KI_SHARE * kp),
                           kp_load=float(kpl), kd_load=float(kdl),
                           cable_pull_feedback=float(x[4]))


def _robust_damping(rig: Rig, gains: HorizontalGains, variations: Sequence[Variation]
                    ) -> float:
    """The least damping ratio of any closed-loop pole over the variations; below 0 by how
    much the least stable one grows."""
    period = 1.0 / rig.rate_hz
    worst = math.inf
    for v in variations:
        z = np.linalg.eigvals(_lift(rig, v).closed(gains))
        r = np.abs(z)
        if r.max() >= 1.0:
            return -float(np.log(r.max()))
        s = np.log(z[r > 1e-9]) / period
        worst = min(worst, float((-s.real / np.maximum(np.abs(s), 1e-12)).min()))
    return worst


def _window_s(rig: Rig) -> float:
    """How long the design flies its poke and step: past the targets and the arrival."""
    return min(2.5 * rig.period_s + 6.0, 16.0)


def _cost(rig: Rig, gains: HorizontalGains, refs: tuple[float, float, float],
          variations: Sequence[Variation], factor: float = VARIATION_FACTOR,
          min_damping: float = MIN_DAMPING) -> float:
    """The design's objective, on the settles by `_envelope_settle` (see `_costs`)."""
    return _costs(rig, gains, refs, variations, factor, min_damping)[0]


def _costs(rig: Rig, gains: HorizontalGains, refs: tuple[float, float, float],
           variations: Sequence[Variation], factor: float = VARIATION_FACTOR,
           min_damping: float = MIN_DAMPING) -> tuple[float, float]:
    """The design's objective, (smooth, as flown): the largest of the settle items against
    their targets (the declared rig against the targets, the variations against `factor`
    times them) plus a fifth of their mean; not worse than the shipped gains where those are
    on target, and the step arriving no later than theirs; penalties below `min_damping` over
    every variation and for a swing past PEAK_DEG on any.

    Smooth: settles by `_envelope_settle`, for the simplex (the threshold crossing jumps by
    half a swing as a peak sinks under it, which strands it on a step of the cost). As flown:
    the last crossing, which a flight measures and the design chooses by; the envelope can
    be 0.5 T_pend off it where the swing decays unevenly (L 0.59 m, 18 g: 1.67 T_pend by the
    envelope, 2.14 crossed, 2.31 flown)."""
    robust = _robust_damping(rig, gains, variations)
    if robust <= 0.0:
        bad = 100.0 - 100.0 * robust
        return bad, bad
    penalty = 20.0 * max(0.0, min_damping - robust)
    raw, smooth = _settle_sets(rig, variations, gains, DESIGN_MARGIN * SETTLE_DEG,
                               _window_s(rig))
    return (_cost_of(rig, smooth, refs, factor) + penalty,
            _cost_of(rig, raw, refs, factor) + penalty)


def _cost_of(rig: Rig, res: Sequence[tuple[float, float, float, float]],
             refs: tuple[float, float, float], factor: float) -> float:
    """`_costs`' objective over one reading of the settles (per variation, declared first),
    without the damping penalty."""
    tp = rig.period_s
    penalty = 0.0
    items = []
    cap = _window_s(rig) + tp
    for i, (poke, step, arrive, peak) in enumerate(res):
        f = 1.0 if i == 0 else factor
        penalty += 0.2 * max(0.0, peak - PEAK_DEG)
        items.append(min(poke, cap) / tp / (POKE_TARGET_T * f))
        items.append(min(step, cap) / tp / (STEP_TARGET_T * f))
        if i == 0:
            for got, ref, target in zip((poke, step), refs[:2],
                                        (POKE_TARGET_T * tp, STEP_TARGET_T * tp)):
                if ref <= target:
                    items.append(max(0.0, min(got, cap) / max(ref, 0.1 * tp) - 1.03) * 40.0)
            items.append(max(0.0, min(arrive, cap) / refs[2] - 1.1) * 8.0)
    return float(max(items) + 0.2 * np.mean(items) + penalty)


def _nelder_mead(fun, x0: np.ndarray, step: float, iters: int) -> tuple[np.ndarray, float, int]:
    n = len(x0)
    pts = [x0] + [x0 + step * np.eye(n)[i] for i in range(n)]
    vals = [fun(p) for p in pts]
    evals = len(pts)
    for _ in range(iters):
        order = np.argsort(vals)
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        c = np.mean(pts[:-1], axis=0)
        xr = c + (c - pts[-1])
        fr = fun(xr)
        evals += 1
        if fr < vals[0]:
            xe = c + 2.0 * (c - pts[-1])
            fe = fun(xe)
            evals += 1
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = c + 0.5 * (pts[-1] - c)
            fc = fun(xc)
            evals += 1
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                for i in range(1, len(pts)):
                    pts[i] = pts[0] + 0.5 * (pts[i] - pts[0])
                    vals[i] = fun(pts[i])
                    evals += 1
    k = int(np.argmin(vals))
    return pts[k], vals[k], evals


_SEED_GRID = [np.array([*np.log([kp, kd, kpl, kdl]), 0.0])
              for kp in (KP_MIN, 2.2) for kd in (1.8, 3.7)
              for kpl in (0.4, 2.5, 7.0) for kdl in (0.5, 1.3)]


def _shipped_suffice(rig: Rig, refs: tuple[float, float, float],
                     variations: Sequence[Variation]) -> bool:
    """The shipped gains are kept where the model says they do the job: on target (poke and
    step, under 0.9 deg) on the declared rig and stable on every variation.

    Why not let the search beat them there: the paper's rig then flies the gains the paper's
    figures were flown with (predicted 0.70 / 1.10 T_pend, flown 0.72 / 0.93), and a mission
    without gains on a rig like the paper's flies as it did before `gains: auto`. The
    margin: where the shipped gains' least damping
    over the variations is under it (0.010-0.026: L 2 m, 0.2 kg at 40 ms; 1.5 m, 0.2 kg at
    30 ms) the design flew the held-out draws better (worst step 1.30 against 2.08 T_pend)."""
    tp = rig.period_s
    if refs[0] > POKE_TARGET_T * tp or refs[1] > STEP_TARGET_T * tp:
        return False
    return _robust_damping(rig, SHIPPED, variations) >= SHIPPED_MIN_DAMPING


def design(rig: Rig, variations: Sequence[Variation] = VARIATIONS,
           iterations: int = 36) -> DesignResult:
    """Horizontal gains of eq. 13/16 for `rig`, robust over `variations` (see the module
    docstring). Deterministic; well under a second.

    FORMATION for three vehicles or more, the shipped gains where they suffice
    (:func:`_shipped_suffice`); else the cost over a
    coarse grid (and the shipped gains), then a simplex search from the best of them (on the
    swing's envelope), keeping of every set evaluated the best by the threshold crossing a
    flight measures; the shipped gains unless something beats them. Where that misses the targets on the declared
    rig (past GOAL_MARGIN of one), the search once more with the variations held looser
    (RELAXED_*), taken if it is nearer the targets there and stable on every variation (two
    vehicles 28.6 deg apart on 0.7 m, a slow inner loop with 30 ms: the step 2.14 T_pend
    predicted, 1.61 looser)."""
    if rig.n_vehicles >= 3:
        # three taut cables or more fix the load to the vehicles' formation: no pendulum to
        # model (a poke slackens a cable instead); a design on the pendulum model slackened a
        # cable in a step (L 1.9 m, 27 ms). FORMATION: the shipped gains, eq. 16's P softer
        return DesignResult(FORMATION, 0.0, 0, _robust_damping(rig, FORMATION, variations))
    poke, step, arrive, _ = _settles(rig, variations[:1], SHIPPED, DESIGN_MARGIN * SETTLE_DEG,
                                     _window_s(rig))[0]
    refs = (poke, step, arrive if math.isfinite(arrive) else _window_s(rig))
    if _shipped_suffice(rig, refs, variations):
        return DesignResult(SHIPPED, _cost(rig, SHIPPED, refs, variations), 1,
                            _robust_damping(rig, SHIPPED, variations))
    g, v, evals = _search(rig, refs, variations, iterations, VARIATION_FACTOR, MIN_DAMPING)
    off = _off_goal(rig, g)
    if off > GOAL_MARGIN:
        g2, v2, n2 = _search(rig, refs, variations, iterations, RELAXED_FACTOR,
                             RELAXED_MIN_DAMPING)
        evals += n2
        if _off_goal(rig, g2) < off and _robust_damping(rig, g2, variations) > 0.0:
            g, v = g2, v2
    return DesignResult(g, float(v), evals, _robust_damping(rig, g, variations))


def _search(rig: Rig, refs: tuple[float, float, float], variations: Sequence[Variation],
            iterations: int, factor: float, min_damping: float
            ) -> tuple[HorizontalGains, float, int]:
    """The coarse grid and the shipped gains, then the simplex (on the smooth cost) from the
    best of them; of every set it evaluated, the one best as flown (the last crossing):
    (gains, that cost, evaluations)."""
    seen: list[tuple[float, np.ndarray]] = []
    low = _low(rig)

    def fun(x):
        smooth, raw = _costs(rig, _from_x(x, low), refs, variations, factor, min_damping)
        seen.append((raw, np.clip(x, low, _HIGH)))
        return smooth

    shipped = _to_x(SHIPPED)
    seeds = [shipped] + _SEED_GRID
    vals = [fun(x) for x in seeds]
    k = int(np.argmin(vals))
    _nelder_mead(fun, seeds[k], 0.25, iterations)
    v, x = min(seen, key=lambda e: e[0])
    g = SHIPPED if np.allclose(x, shipped) else _from_x(x, low)
    return g, float(v), len(seen)


def _off_goal(rig: Rig, gains: HorizontalGains) -> float:
    """The declared rig's predicted poke and step settle (1 deg) against the issue's targets,
    the worse of the two ratios (1: on target)."""
    poke, step, _a, _p = _settles(rig, VARIATIONS[:1], gains, SETTLE_DEG, _window_s(rig))[0]
    tp = rig.period_s
    return max(poke / (POKE_GOAL_T * tp), step / (STEP_GOAL_T * tp))
