"""The rig's own model from a flight log (pure): hover thrust, the inner loop's attitude
response, cable lengths and the load's drag, each with its uncertainty and its data.

Input is a `FlightSeries` (the /tick records of `offboard fly` or `offboard sim`: every
setpoint sent, every body's mocap estimate, at the control rate) and the declared mission.
Each estimator returns an `Estimate` (value, standard error, a 95 % interval, the time windows
it used) or a `Missing` that says which segment the log lacks; nothing is guessed.

- hover thrust (per vehicle, without the load as the mission field means it): in steady hover
  the thrust sent carries the vehicle and its share of the load,
  ``thrust * T_max * cos(tilt) = m_Q (g + a_Qz) + m_L (g + a_Lz) / n``, and
  ``hover_thrust = m_Q g / T_max``, with the declared masses;
- attitude time constant (per vehicle): roll and pitch measured by mocap against the roll and
  pitch sent, fitted in each excited window with a first-order lag plus a pure delay on the
  held (zero-order-hold) setpoint, solved exactly between ticks. The time constant reported
  is that of the first-order response with the same area (lag + delay, less the measurement's
  own delay: mocap latency and sample age, which the vehicle does not see), as
  `sim.truth.vehicles[i].attitude_time_constant_s` defines it;
- cable length (per vehicle): the mocap distance between vehicle and load while the cable is
  taut (steady flight, load off the floor);
- load drag: the decay of a free swing (swing control off, after a poke): the swing's peaks
  follow ``dA/dt = -a A - b A^2``; only the air's quadratic drag makes the A^2 term
  (``b = 4 k L w / (3 pi m_L)`` for a pendulum of length L and frequency w), while the linear
  term also holds the vehicle's own reaction. No free swing in the log: no drag figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

GRAVITY_M_S2 = 9.81
T95 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31, 9: 2.26,
       10: 2.23, 15: 2.13, 20: 2.09, 30: 2.04}


def t95(dof: int) -> float:
    """Student's t for a two-sided 95 % interval with `dof` degrees of freedom."""
    if dof <= 0:
        return math.inf
    keys = sorted(T95)
    for k in keys:
        if dof <= k:
            return T95[k]
    return 1.96


@dataclass(frozen=True)
class Estimate:
    value: float
    std_error: float
    interval: tuple[float, float]  # 95 %
    windows_s: tuple[tuple[float, float], ...]
    n_samples: int
    extra: dict = field(default_factory=dict)

    def contains(self, x: float) -> bool:
        return self.interval[0] <= x <= self.interval[1]

    def as_dict(self, digits: int = 5) -> dict:
        r = lambda x: round(float(x), digits)  # noqa: E731
        out = {"value": r(self.value), "std_error": r(self.std_error),
               "interval_95": [r(self.interval[0]), r(self.interval[1])],
               "windows_s": [[round(a, 2), round(b, 2)] for a, b in self.windows_s],
               "samples": int(self.n_samples)}
        out.update({k: (r(v) if isinstance(v, float) else v) for k, v in self.extra.items()})
        return out


@dataclass(frozen=True)
class Missing:
    reason: str

    def as_dict(self) -> dict:
        return {"missing": self.reason}


@dataclass
class FlightSeries:
    """The log's ticks as arrays; n ticks, nv vehicles. NaN where a value is missing."""

    t_s: np.ndarray  # (n,)
    setpoint: np.ndarray  # (n, nv, 4): roll, pitch, yaw (rad, ENU/FLU ZYX), thrust 0..1
    vehicle_m: np.ndarray  # (n, nv, 3)
    vehicle_v_m_s: np.ndarray  # (n, nv, 3)
    vehicle_q: np.ndarray  # (n, nv, 4) body FLU -> world ENU
    load_m: np.ndarray  # (n, 3)
    load_stale: np.ndarray  # (n,) bool
    load_on_floor: np.ndarray  # (n,) bool
    swing_on: np.ndarray  # (n,) bool
    task_kind: Sequence[str]
    pokes_t_s: Sequence[float] = ()
    mocap_delay_s: float = 0.0  # the measurement's own delay (latency + mean sample age)
    mocap_delay_sd_s: float = 0.0  # the spread of the sample age
    doublet_rad: Optional[np.ndarray] = None  # (n,) the current task's doublet amplitude
    doublet_half_s: Optional[np.ndarray] = None  # (n,) and the length of its halves

    @property
    def n_vehicles(self) -> int:
        return self.setpoint.shape[1]


@dataclass(frozen=True)
class Declared:
    """What the mission declares (the masses the thrust balance needs)."""

    vehicle_mass_kg: tuple[float, ...]
    hover_thrust: tuple[float, ...]
    load_mass_kg: float
    cable_lengths_m: tuple[float, ...]
    half_angle_rad: float = 0.0
    gravity_m_s2: float = GRAVITY_M_S2


# ----------------------------------------------------------------------------- helpers
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where mask is True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _derivative(t: np.ndarray, x: np.ndarray, span_s: float = 0.2) -> np.ndarray:
    """Central difference over about span_s (smooths mocap noise)."""
    if len(t) < 3:
        return np.full_like(x, np.nan)
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(span_s / 2.0 / dt)))
    out = np.full_like(x, np.nan, dtype=float)
    out[k:-k] = (x[2 * k:] - x[:-2 * k]) / (t[2 * k:] - t[:-2 * k])[(...,) + (None,) * (x.ndim - 1)]
    return out


def roll_pitch_rad(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ZYX roll and pitch of body-FLU-to-world-ENU quaternions (..., 4), as the setpoints."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def _cos_tilt(q: np.ndarray) -> np.ndarray:
    x, y = q[..., 1], q[..., 2]
    return 1.0 - 2.0 * (x * x + y * y)  # world z of the body z axis


def _combine(values: Sequence[float], windows, n_samples: int, spread_floor: float = 0.0,
             extra: Optional[dict] = None) -> Estimate:
    """Mean of per-window values; SE from their spread (t interval), never below the floor."""
    v = np.asarray(values, float)
    mean = float(np.mean(v))
    if len(v) >= 2:
        se = float(np.std(v, ddof=1) / math.sqrt(len(v)))
        half = t95(len(v) - 1) * max(se, spread_floor)
    else:
        se = spread_floor
        half = 2.0 * spread_floor
    se = max(se, spread_floor)
    return Estimate(mean, se, (mean - half, mean + half), tuple(windows), n_samples,
                    extra or {})


# ----------------------------------------------------------------------------- steadiness
def steady_mask(s: FlightSeries, i: int, speed_m_s: float = 0.08,
                tilt_sp_rad: float = math.radians(2.0), swing_rad: float = math.radians(3.0),
                min_s: float = 1.0, cable_m: Optional[float] = None) -> np.ndarray:
    """Ticks of steady flight for vehicle i: airborne load, slow vehicle, small setpoint tilt,
    small swing, for at least min_s in a row."""
    v = np.linalg.norm(s.vehicle_v_m_s[:, i], axis=1)
    tilt = np.hypot(s.setpoint[:, i, 0], s.setpoint[:, i, 1])
    rho = s.load_m - s.vehicle_m[:, i]
    swing = np.arctan2(np.hypot(rho[:, 0], rho[:, 1]), -rho[:, 2])
    if s.n_vehicles > 1:
        swing = np.abs(swing - np.nanmedian(swing))
    ok = (~s.load_on_floor) & (~s.load_stale) & (v < speed_m_s) & (tilt < tilt_sp_rad) & \
        (swing < swing_rad) & np.all(np.isfinite(s.vehicle_q[:, i]), axis=1) & \
        np.array([k in ("hold", "waypoint", "circle") for k in s.task_kind])
    dt = float(np.median(np.diff(s.t_s))) if len(s.t_s) > 1 else 0.02
    need = max(1, int(round(min_s / dt)))
    out = np.zeros_like(ok)
    for a, b in _runs(ok):
        if b - a >= need:
            out[a + need // 4:b] = True  # let the start of a calm stretch settle
    return out


# ----------------------------------------------------------------------------- hover thrust
def hover_thrust(s: FlightSeries, d: Declared, i: int) -> Estimate | Missing:
    mask = steady_mask(s, i)
    runs = [(a, b) for a, b in _runs(mask) if s.t_s[b - 1] - s.t_s[a] >= 0.5]
    if not runs:
        return Missing("no steady hover (load off the floor, vehicle still, no doublets) of "
                       "at least 1 s")
    g = d.gravity_m_s2
    m_q, m_l, n = d.vehicle_mass_kg[i], d.load_mass_kg, s.n_vehicles
    az_q = _derivative(s.t_s, s.vehicle_v_m_s[:, i, 2])
    lv = _derivative(s.t_s, s.load_m[:, 2], 0.2)
    az_l = _derivative(s.t_s, lv, 0.2)
    values, windows, count = [], [], 0
    for a, b in _split(runs, s.t_s, 2.0):
        sl = slice(a, b)
        thrust = s.setpoint[sl, i, 3]
        ct = _cos_tilt(s.vehicle_q[sl, i])
        need = m_q * (g + np.nan_to_num(az_q[sl])) + m_l * (g + np.nan_to_num(az_l[sl])) / n
        t_max = need / (thrust * ct)
        h = m_q * g / t_max
        h = h[np.isfinite(h)]
        if len(h) < 10:
            continue
        values.append(float(np.mean(h)))
        windows.append((float(s.t_s[a]), float(s.t_s[b - 1])))
        count += len(h)
    if not values:
        return Missing("steady hover too short to average the thrust")
    # floor: the thrust resolution of a 2 s window and the masses' rounding (0.2 %)
    return _combine(values, windows, count, spread_floor=0.002 * np.mean(values))


def _split(runs, t, piece_s: float):
    """Cut runs into pieces of about piece_s (the per-window values' spread is the SE)."""
    out = []
    for a, b in runs:
        start = a
        while start < b:
            stop = start
            while stop < b and t[stop] - t[start] < piece_s:
                stop += 1
            if stop - start >= 5 and (stop >= b or t[stop - 1] - t[start] >= 0.5 * piece_s):
                out.append((start, stop))
            start = stop
    return out


# ----------------------------------------------------------------------------- attitude
def first_order_response(u: np.ndarray, y0: float, dt: float, tau: float,
                         delay_s: float) -> np.ndarray:
    """Measured y at the ticks of x' = (u_held(t - delay) - x) / tau, u held between ticks.

    Exact: x at a tick boundary is a * x + (1 - a) * u with a = exp(-dt / tau); between two
    boundaries x(s) = u + (x_k - u) exp(-s / tau)."""
    m, r = divmod(delay_s, dt)
    m = int(m)
    a = math.exp(-dt / tau)
    x = _lag_filter(np.asarray(u, float), float(y0), a)
    # y[k] = x(t_k - delay): boundary index k - m - 1 plus (dt - r) into the next interval
    y = np.full(len(u), y0, dtype=float)
    j = np.arange(len(u)) - m - 1
    ok = j >= 0
    jj = j[ok]
    y[ok] = u[jj] + (x[jj] - u[jj]) * math.exp(-(dt - r) / tau)
    if r == 0.0:
        ok2 = (np.arange(len(u)) - m) >= 0
        y[ok2] = x[np.arange(len(u))[ok2] - m]
    return y


def _lag_filter(u: np.ndarray, x0: float, a: float, block: int = 64) -> np.ndarray:
    """x[0] = x0, x[k + 1] = a x[k] + (1 - a) u[k] (len(u) + 1 values), in numpy blocks:
    inside a block x[k] = a^k (x0 + (1 - a) sum_j a^-(j+1) u[j]); blocks keep a^-k finite
    (a >= exp(-8) at the rates fitted: a^-64 <= e^512). The autopilot's 250 Hz logs make the
    plain loop the fit's whole cost."""
    if a < math.exp(-8.0):   # a lag far below a sample (a^-64 would overflow)
        return _lag_loop(u, x0, a)
    n = len(u)
    x = np.empty(n + 1)
    x[0] = x0
    k = np.arange(1, block + 1, dtype=float)
    pw = a ** k                  # a^1 .. a^block
    inv = a ** -(k - 1.0)        # a^0 .. a^-(block-1)
    start = 0
    while start < n:
        seg = u[start:start + block]
        L = len(seg)
        acc = np.cumsum(seg * inv[:L])
        x[start + 1:start + 1 + L] = pw[:L] * x[start] + (1.0 - a) * pw[:L] / a * acc
        start += L
    return x


def _lag_loop(u: np.ndarray, x0: float, a: float) -> np.ndarray:
    x = np.empty(len(u) + 1)
    x[0] = x0
    for k in range(len(u)):
        x[k + 1] = a * x[k] + (1.0 - a) * u[k]
    return x


def _fit_tau(u: np.ndarray, y: np.ndarray, dt: float, delay_s: float) -> tuple[float, float]:
    """Least-squares time constant (golden section on log tau) for a fixed delay."""
    lo, hi = math.log(0.01), math.log(1.5)
    phi = (math.sqrt(5) - 1) / 2

    def sse(lt):
        e = first_order_response(u, y[0], dt, math.exp(lt), delay_s) - y
        return float(np.dot(e, e))

    c, d_ = hi - phi * (hi - lo), lo + phi * (hi - lo)
    fc, fd = sse(c), sse(d_)
    for _ in range(40):
        if fc < fd:
            hi, d_, fd = d_, c, fc
            c = hi - phi * (hi - lo)
            fc = sse(c)
        else:
            lo, c, fc = c, d_, fd
            d_ = lo + phi * (hi - lo)
            fd = sse(d_)
    lt = 0.5 * (lo + hi)
    return math.exp(lt), sse(lt)


def doublet_windows(s: FlightSeries, i: int, after_s: float = 1.0) -> list[tuple[int, int]]:
    """Index windows around each doublet the mission flew: the first edge of a doublet hold
    (a setpoint jump of at least 0.8 of its amplitude) fixes the schedule of the rest
    (`offboard.core.excitation`); each window runs from just before a doublet to after_s
    past its end."""
    from offboard.core.excitation import REST_S

    if s.doublet_rad is None or s.doublet_half_s is None or not np.any(s.doublet_rad > 0):
        return []
    t = s.t_s
    dt = float(np.median(np.diff(t)))
    jump = np.concatenate([[0.0], np.max(np.abs(np.diff(s.setpoint[:, i, :2], axis=0)), axis=1)])
    airborne = (~s.load_on_floor) & np.all(np.isfinite(s.vehicle_q[:, i]), axis=1)
    wins = []
    for a, b in _runs(s.doublet_rad > 0):
        amp, half = float(s.doublet_rad[a]), float(s.doublet_half_s[a])
        edges = np.flatnonzero(jump[a:b] >= 0.8 * amp)
        if not len(edges):
            continue
        t0 = t[a + edges[0]]
        one = 2.0 * half + REST_S
        m = 0
        while t0 + m * one + 2.0 * half + after_s <= t[b - 1]:
            lo = int(np.searchsorted(t, t0 + m * one - 0.1))
            hi = int(np.searchsorted(t, t0 + m * one + 2.0 * half + after_s))
            if airborne[lo:hi].all():
                wins.append((lo, hi))
            m += 1
    return wins


def excited_windows(s: FlightSeries, i: int, piece_s: float = 2.0,
                    min_range_rad: float = math.radians(1.5)) -> list[tuple[int, int]]:
    """Pieces of about piece_s of flight (load airborne, attitude measured) in which the roll
    or pitch setpoint spans at least min_range_rad: steps, or the loop's own work. Used when
    the log has no doublets; the fit then weighs the loop's noise-driven motion, whose
    spectrum differs from a step's, and the estimate is less sure."""
    airborne = (~s.load_on_floor) & np.all(np.isfinite(s.vehicle_q[:, i]), axis=1) & \
        np.all(np.isfinite(s.setpoint[:, i, :2]), axis=1) & \
        np.array([k in ("hold", "waypoint", "circle") for k in s.task_kind])
    out = []
    for a, b in _split(_runs(airborne), s.t_s, piece_s):
        if np.max(np.ptp(s.setpoint[a:b, i, :2], axis=0)) >= min_range_rad:
            out.append((a, b))
    return out


def attitude_time_constant(s: FlightSeries, i: int) -> Estimate | Missing:
    windows = doublet_windows(s, i)
    source = "doublets"
    if len(windows) < 2:
        windows, source = excited_windows(s, i), "the loop's own attitude changes (no doublets)"
    if len(windows) < 3 and source != "doublets":
        return Missing("no roll/pitch excitation (doublets or steps of the attitude setpoint "
                       "over 1 deg) in flight: fly the identification mission's doublets")
    dt = float(np.median(np.diff(s.t_s)))
    roll_m, pitch_m = roll_pitch_rad(s.vehicle_q[:, i])
    series = []
    for a, b in windows:
        for axis, meas in ((0, roll_m), (1, pitch_m)):
            u = s.setpoint[a:b, i, axis]
            if np.ptp(u) < math.radians(1.5):
                continue
            y = meas[a:b] - np.mean(meas[a:b] - u)  # a tilt offset (trim) is not the lag
            series.append((a, b, u, y))
    if len(series) < 2:
        return Missing("attitude excitation too small to fit")
    delays = np.arange(0.0, 0.1001, 0.005)
    totals = []
    for delay in delays:
        totals.append(sum(_fit_tau(u, y, dt, delay)[1] for _a, _b, u, y in series))
    best = int(np.argmin(totals))
    delay = float(delays[best])
    taus = [_fit_tau(u, y, dt, delay)[0] for _a, _b, u, y in series]
    # the area-equivalent time constant: lag + delay, less what only the measurement adds
    area = [tau + delay - s.mocap_delay_s for tau in taus]
    no_delay = totals[0]
    extra = {"from": source, "lag_s": float(np.mean(taus)), "delay_s": delay,
             "measurement_delay_s": float(s.mocap_delay_s),
             "fit_rms_deg": math.degrees(math.sqrt(totals[best] / sum(len(u) for *_x, u, _y
                                                                        in series))),
             "delay_improves_fit_pct": round(100.0 * (1.0 - totals[best] / no_delay), 1)
             if no_delay > 0 else 0.0}
    wins = [(float(s.t_s[a]), float(s.t_s[b - 1])) for a, b, *_x in series]
    est = _combine(area, wins, sum(len(u) for *_x, u, _y in series), extra=extra)
    # beside the windows' scatter, what no window averages away: the model (a lag and a delay
    # for a loop of higher order) and the 50 Hz sampling, about a quarter of a control period
    # (measured: lockstep and real-time flights of known truth land 2-8 ms from it), and the
    # spread of the mocap sample's age that the measurement delay is corrected by
    systematic = math.hypot(0.25 * dt, s.mocap_delay_sd_s)
    se = math.hypot(est.std_error, systematic)
    half = math.hypot(est.interval[1] - est.value, 1.96 * systematic)
    return Estimate(est.value, se, (est.value - half, est.value + half), est.windows_s,
                    est.n_samples, {**extra, "systematic_s": systematic})


# ----------------------------------------------------------------------------- cable
def cable_length(s: FlightSeries, d: Declared, i: int) -> Estimate | Missing:
    dist = np.linalg.norm(s.load_m - s.vehicle_m[:, i], axis=1)
    declared = d.cable_lengths_m[i]
    calm = (~s.load_on_floor) & (~s.load_stale) & np.isfinite(dist) & \
        (np.linalg.norm(s.vehicle_v_m_s[:, i], axis=1) < 0.3) & \
        np.array([k in ("hold", "waypoint", "circle") for k in s.task_kind])
    runs = [(a, b) for a, b in _runs(calm) if b - a >= 25]
    if not runs:
        return Missing("no flight with the load hanging (off the floor, seen by mocap)")
    values, windows, count = [], [], 0
    for a, b in _split(runs, s.t_s, 2.0):
        x = dist[a:b]
        taut = x[x > 0.5 * declared]
        if len(taut) < 10:
            continue
        # a slack moment shortens the distance: the taut cable is the upper part
        hi = np.quantile(taut, 0.5)
        values.append(float(np.mean(taut[taut >= hi - 0.01])))
        windows.append((float(s.t_s[a]), float(s.t_s[b - 1])))
        count += len(taut)
    if not values:
        return Missing("the cable was never taut long enough")
    return _combine(values, windows, count, spread_floor=0.0005)


# ----------------------------------------------------------------------------- drag
def free_swings(s: FlightSeries, min_s: float = 6.0) -> list[tuple[int, int]]:
    """Index ranges of swing control off with the load airborne, starting at a poke (or at
    the swing's largest peak) and lasting at least min_s."""
    free = (~s.swing_on) & (~s.load_on_floor) & (~s.load_stale) & \
        np.array([k == "hold" for k in s.task_kind])
    out = []
    dt = float(np.median(np.diff(s.t_s)))
    for a, b in _runs(free):
        pokes = [p for p in s.pokes_t_s if s.t_s[a] <= p < s.t_s[b - 1]]
        if pokes:
            a = int(np.searchsorted(s.t_s, pokes[0] + 0.3))
        if (b - a) * dt >= min_s:
            out.append((a, b))
    return out


def load_drag(s: FlightSeries, d: Declared, span_s: float = 0.2) -> Estimate | Missing:
    """Quadratic drag of the load, N s^2/m^2, from its free swings.

    The cable pulls only along itself, so across the cable the load's acceleration less
    gravity is the air's force alone: ``P (a_L - g) = -(k |v| P v + c P v) / m_L`` with P the
    projection away from the cable(s) (one vehicle: the plane across the cable; two: the one
    direction across both). k (quadratic) and c (linear) by least squares over the free
    swings; the standard error counts the samples a `span_s` derivative makes dependent."""
    n = s.n_vehicles
    if n > 2:
        return Missing(f"{n} cables pull the load in every direction: the drag needs a free "
                       "swing under one or two vehicles")
    swings = free_swings(s)
    if not swings:
        return Missing("no free swing (a poke with swing control off, at least 6 s of it in a "
                       "hold): fly the identification mission's free-swing hold and poke the "
                       "load")
    t = s.t_s
    v = _derivative(t, s.load_m, span_s)
    acc = _derivative(t, v, span_s)
    g = np.array([0.0, 0.0, -d.gravity_m_s2])
    rho = s.load_m[:, None, :] - s.vehicle_m  # (n, nv, 3)
    unit = rho / np.linalg.norm(rho, axis=2, keepdims=True)
    if n == 1:
        proj = np.eye(3)[None] - unit[:, 0, :, None] * unit[:, 0, None, :]
    else:
        across = np.cross(unit[:, 0], unit[:, 1])
        across /= np.linalg.norm(across, axis=1, keepdims=True)
        proj = across[:, :, None] * across[:, None, :]
    y = np.einsum("nij,nj->ni", proj, acc - g)
    pv = np.einsum("nij,nj->ni", proj, v)
    speed = np.linalg.norm(v, axis=1)
    mask = np.zeros(len(t), bool)
    windows = []
    for a, b in swings:
        mask[a:b] = True
        windows.append((float(t[a]), float(t[b - 1])))
    mask &= np.isfinite(y).all(axis=1) & np.isfinite(pv).all(axis=1)
    # a poke (a stick, a hand, the simulator's impulse) is a force the air did not make: the
    # samples a derivative spreads it over are left out wherever its spike shows
    if mask.sum() >= 20:
        mag = np.linalg.norm(y, axis=1)
        med = float(np.median(mag[mask]))
        mad = float(np.median(np.abs(mag[mask] - med))) + 1e-9
        spikes = np.flatnonzero(mask & (mag > max(med + 20.0 * mad, 1.0)))  # m/s^2
        reach = int(round(2.0 * span_s / float(np.median(np.diff(t))))) + 1
        for k in spikes:
            mask[max(0, k - reach):k + reach + 1] = False
    if mask.sum() < 100 or np.max(speed[mask]) < 0.2:
        return Missing("the free swing was too small or too short (needs a swing of several "
                       "degrees for a few seconds)")
    x = np.stack([-(speed[:, None] * pv)[mask].ravel(), -pv[mask].ravel()], axis=1)
    yy = y[mask].ravel()
    coef, *_ = np.linalg.lstsq(x, yy, rcond=None)
    r = yy - x @ coef
    s2 = float(r @ r) / max(1, len(yy) - 2)
    cov = s2 * np.linalg.inv(x.T @ x)
    dt = float(np.median(np.diff(t)))
    dependent = max(1.0, span_s / dt)  # a derivative over span_s ties that many samples
    m_l = d.load_mass_kg
    k = float(coef[0] * m_l)
    se = float(math.sqrt(cov[0, 0] * dependent) * m_l)
    c = float(coef[1] * m_l)
    n_eff = int(mask.sum() / dependent)
    half = t95(max(1, n_eff - 2)) * se
    length = float(np.mean(d.cable_lengths_m)) * math.cos(d.half_angle_rad)
    omega = math.sqrt(d.gravity_m_s2 / length)
    a15 = math.radians(15.0)
    # damping ratio of the swing at 15 deg: the quadratic drag's equivalent linear damping
    # (8 k L w A / (3 pi m), averaged over a cycle) and the linear term's c / m, over 2 w
    zeta_k = 8.0 * k * length * omega * a15 / (3.0 * math.pi * m_l) / (2.0 * omega)
    zeta_c = c / m_l / (2.0 * omega)
    extra = {"linear_n_s_m": c, "peak_speed_m_s": float(np.max(speed[mask])),
             "damping_ratio_at_15deg": zeta_k + zeta_c,
             "damping_ratio_quadratic_at_15deg": zeta_k}
    return Estimate(k, se, (max(0.0, k - half), k + half), tuple(windows), int(mask.sum()),
                    extra)
