"""Flight metrics over a recorded trace: swing angle, settle time, tracking error, tension share.

Pure numpy over arrays; the lockstep simulator records a `Trace` from the true state, a log reader
rebuilds one from a flight log. Definitions (the report's contract):

- raw swing angle (`swing_angle_deg`): the largest angle over cables between the actual cable
  direction (rho_i/|rho_i|) and the desired one (rho_des_i/|rho_des_i|), deg.
- steady trail (`steady_trail`): where the cable hangs when nothing swings. The desired
  direction already carries the reference's acceleration; air drag on the load and a steady
  wind tilt the cable further, by a steady angle that no controller removes (a 1 m circle at
  1.25 rad/s: about 3 deg). Fitted over the airborne trace, per cable, as the part of
  (u_i - u_hang_i) (unit vectors; with two or more cables in the formation's frame, which
  turns with it in a circle) that is a constant (bias; a steady wind on a load at rest)
  plus linear terms in the load reference's horizontal velocity through the air, v - w, and in
  |v - w| (v - w) (linear and quadratic drag), w a steady wind found with them: least
  squares, then again only on the samples that stay within 1 deg of the fit for 1 s around
  them (3 rounds), so that a swing (a poke, a step's residual) does not move the trail. Gusts are not steady: they swing.
- hanging direction (`hanging_directions`): with two or more cables the trail is measured
  from where the load would hang at rest under the vehicles where they actually are (the
  lowest point the cables reach in the desired directions' gravity), not from the desired
  direction: two vehicles 0.1-0.3 m apart in height (hover thrusts 0.03 off, which the z
  integrators trim in seconds) turn the whole formation and its load by up to 40 deg, slowly,
  and that is not a swing.
  It depends only on where the vehicles are relative to each other, so a formation that
  moves with its load does not hide the load's swing. One cable: the desired direction.
- swing angle (`swing_about_trail_deg`, what the report's swing, peak and settle mean): the
  largest angle over cables between the actual cable direction and the trail's,
  normalise(u_hang_i + trail_i), deg. A circle that tracks within 2 cm has almost none; a
  poke's swing is the same as the raw one where there is no drag or wind.
- settle time: from an instant (a poke, or the waypoint reference's arrival) until the swing stays
  under `threshold_deg` (1 deg) for the rest of the segment; None if it never does.
- load error: true load position minus its reference, m.
- tension share: each cable's mean tension over the sum of the means.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

from typing import Optional

import numpy as np


@dataclass
class Trace:
    """Time series at the control rate (50 Hz by default): state and reference of one instant.

    t_s: (T,); load_m, load_ref_m: (T, 3); rho_m, rho_ref_m: (N, T, 3); tension_n: (N, T);
    vehicle_m, vehicle_ref_m: (N, T, 3); segment: (T,) task index; swing_on: (T,) bool.
    """

    t_s: np.ndarray
    load_m: np.ndarray
    load_ref_m: np.ndarray
    rho_m: np.ndarray
    rho_ref_m: np.ndarray
    tension_n: np.ndarray
    vehicle_m: np.ndarray
    vehicle_ref_m: np.ndarray
    segment: np.ndarray
    swing_on: np.ndarray
    load_on_floor: np.ndarray = field(default=None)


class TraceRecorder:
    """Appends samples into one flat float buffer (8 bytes a number, 10 + 13 N numbers a
    sample: about 0.3 kB for two vehicles, 50 MB for an hour at 50 Hz, where a list of
    per-sample tuples of arrays took several times that); `trace()` turns it into arrays."""

    def __init__(self, n_vehicles: int):
        self.n = n_vehicles
        self._width = 10 + 13 * n_vehicles
        self._buf = array("d")

    def add(self, t_s, load_m, load_ref_m, rho_m, rho_ref_m, tension_n, vehicle_m, vehicle_ref_m,
            segment: int, swing_on: bool, load_on_floor: bool) -> None:
        row = np.concatenate((
            (t_s,), np.ravel(load_m), np.ravel(load_ref_m), np.ravel(rho_m), np.ravel(rho_ref_m),
            np.ravel(tension_n), np.ravel(vehicle_m), np.ravel(vehicle_ref_m),
            (segment, bool(swing_on), bool(load_on_floor))), dtype=float)
        if row.size != self._width:
            raise ValueError(f"a sample for {self.n} vehicle(s) has {self._width} numbers, "
                             f"got {row.size}")
        self._buf.frombytes(row.tobytes())

    def __len__(self) -> int:
        return len(self._buf) // self._width

    @property
    def nbytes(self) -> int:
        """Bytes of samples held."""
        return self._buf.itemsize * len(self._buf)

    def trace(self) -> Trace:
        n = self.n
        a = np.frombuffer(self._buf, float).reshape(-1, self._width).copy()
        T = len(a)
        cols = iter(np.split(a, np.cumsum([1, 3, 3, 3 * n, 3 * n, n, 3 * n, 3 * n, 1, 1]),
                             axis=1))

        def vec3():
            return next(cols).reshape(T, 3)

        def per_vehicle3():
            return next(cols).reshape(T, n, 3).transpose(1, 0, 2).copy()

        t = next(cols).reshape(T)
        load, load_ref = vec3(), vec3()
        rho, rho_ref = per_vehicle3(), per_vehicle3()
        tension = next(cols).T.copy()
        veh, vref = per_vehicle3(), per_vehicle3()
        return Trace(
            t_s=t, load_m=load, load_ref_m=load_ref, rho_m=rho, rho_ref_m=rho_ref,
            tension_n=tension, vehicle_m=veh, vehicle_ref_m=vref,
            segment=next(cols).reshape(T).astype(int),
            swing_on=next(cols).reshape(T) != 0.0,
            load_on_floor=next(cols).reshape(T) != 0.0)


def swing_angle_deg(rho_m: np.ndarray, rho_ref_m: np.ndarray) -> np.ndarray:
    """Largest angle over cables between actual and desired cable directions, deg. (T,)."""
    a = rho_m / np.maximum(np.linalg.norm(rho_m, axis=-1, keepdims=True), 1e-9)
    b = rho_ref_m / np.maximum(np.linalg.norm(rho_ref_m, axis=-1, keepdims=True), 1e-9)
    cos = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos)).max(axis=0)


TRAIL_ROUNDS = 3
TRAIL_KEEP_DEG = 1.0  # refit on the samples this close to the trail (the settle threshold) ...
TRAIL_CALM_S = 1.0  # ... for this long around them (not a swing's passing through zero)


def _sliding_max(x: np.ndarray, width: int) -> np.ndarray:
    """Centred running maximum over `width` (odd) samples, edges padded with the edge value."""
    if width <= 1 or len(x) == 0:
        return x
    half = width // 2
    padded = np.pad(x, half, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, width).max(axis=1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=-1), -1.0, 1.0)))


TRAIL_MOVING_M_S = 0.1  # the drag terms are fitted only with this much reference motion ...
TRAIL_MOVING_SAMPLES = 50  # ... in at least this many samples (1 s at 50 Hz)
REFERENCE_JUMP_M_S = 10.0  # faster than this is a jump (a step waypoint), not a velocity


def _reference_velocity(t_s: np.ndarray, load_ref_m: np.ndarray) -> np.ndarray:
    """(T, 2): the load reference's horizontal velocity, m/s (finite differences; 0 across a
    jump of the reference, such as a step waypoint's, where it has no velocity to speak of)."""
    if len(t_s) < 2:
        return np.zeros((len(t_s), 2))
    v = np.gradient(load_ref_m[:, :2], t_s, axis=0)
    v[np.linalg.norm(v, axis=1) > REFERENCE_JUMP_M_S] = 0.0
    return v


def trail_regressors(v_air_m_s: np.ndarray) -> np.ndarray:
    """(T, 5): 1, v_x, v_y, |v| v_x, |v| v_y of a horizontal air-relative velocity (T, 2)."""
    speed = np.linalg.norm(v_air_m_s, axis=1, keepdims=True)
    return np.hstack([np.ones((len(v_air_m_s), 1)), v_air_m_s, speed * v_air_m_s])


def _solve(v_air: np.ndarray | None, d: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares of d (K, 3) on the trail regressors of v_air (K, 2), or on a constant
    (v_air None): (coefficients, residual sum of squares)."""
    x = trail_regressors(v_air) if v_air is not None else np.ones((len(d), 1))
    beta, *_ = np.linalg.lstsq(x.T @ x, x.T @ d, rcond=None)  # normal equations: 5 x 5
    r = d - x @ beta
    return beta, float(np.einsum("ij,ij->", r, r))


def _fit_with_wind(v: np.ndarray, d: np.ndarray, keep: np.ndarray, wind: np.ndarray,
                   rot: np.ndarray | None = None):
    """The trail fit (T, 3) on the `keep` samples and the steady wind (m/s, horizontal, world)
    that fits best: a pattern search from `wind`, steps 1 m/s down to 2 cm/s, within 10 m/s
    (the drag terms are in the air-relative velocity; with the reference at rest any wind
    fits, and the constant term takes it). v: the reference velocity, world; d and the fit in
    the frame `rot` turns the world into (`_rotate`). With less than TRAIL_MOVING_SAMPLES of
    reference motion the trail is a constant."""
    vk, dk = v[keep], d[keep]
    rk = None if rot is None else rot[keep]
    if (np.linalg.norm(vk, axis=1) >= TRAIL_MOVING_M_S).sum() < TRAIL_MOVING_SAMPLES:
        beta, _ = _solve(None, dk)
        return np.broadcast_to(beta, d.shape).copy(), wind
    beta, cost = _solve(_rotate(vk - wind, rk, inverse=True), dk)
    step = 1.0
    while step >= 0.02:
        moved = False
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                trial = wind.copy()
                trial[axis] += sign * step
                if abs(trial[axis]) > 10.0:
                    continue
                b, c = _solve(_rotate(vk - trial, rk, inverse=True), dk)
                if c < cost:
                    beta, cost, wind, moved = b, c, trial, True
                    break
        if not moved:
            step /= 2.0
    return trail_regressors(_rotate(v - wind, rot, inverse=True)) @ beta, wind


def _formation_frame(rho_ref_m: np.ndarray) -> np.ndarray | None:
    """(T, 2) cos, sin of the formation's azimuth (vehicles[0] seen from the load, from the
    desired cable directions) for two or more cables; None for one (its trail is the same in
    every direction: the world frame serves)."""
    if rho_ref_m.shape[0] < 2:
        return None
    h = -rho_ref_m[0, :, :2]
    n = np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-9)
    return h / n


def _rotate(x: np.ndarray, rot: np.ndarray | None, inverse: bool = False) -> np.ndarray:
    """Horizontal components of x (T, 2 or 3) turned by the formation azimuth (world ->
    formation frame with inverse=True); z unchanged."""
    if rot is None:
        return x
    c, s = rot[:, 0], (-rot[:, 1] if inverse else rot[:, 1])
    out = x.copy()
    out[:, 0] = c * x[:, 0] - s * x[:, 1]
    out[:, 1] = s * x[:, 0] + c * x[:, 1]
    return out


# a cable's length: this quantile of |rho| while the load is in the air (slack is shorter)
TAUT_LENGTH_QUANTILE = 0.95


def _lowest_reach(q: np.ndarray, lengths: np.ndarray, down: np.ndarray) -> np.ndarray:
    """(T, 3): the point furthest along `down` (T, 3, unit) that every cable reaches,
    |p - q_i| <= lengths_i for vehicles q (N, T, 3) (pure).

    A linear objective over an intersection of balls: its optimum has one, two or three
    cables taut. So the candidates are each vehicle's point straight `down`, the lowest point
    of each pair's circle and each triple's two points; the answer is the lowest candidate
    every cable reaches. NaN where none does (the vehicles too far apart)."""
    from itertools import combinations

    n, t_len = q.shape[0], q.shape[1]
    best = np.full((t_len, 3), np.nan)
    best_h = np.full(t_len, -np.inf)
    tol = 1e-6 * np.max(lengths) + 1e-9

    def consider(p):
        ok = np.all(np.isfinite(p), axis=1)
        for j in range(n):
            ok &= np.linalg.norm(p - q[j], axis=1) <= lengths[j] + tol
        h = np.where(ok, np.einsum("ij,ij->i", np.nan_to_num(p), down), -np.inf)
        better = h > best_h
        best[better], best_h[better] = p[better], h[better]

    for i in range(n):
        consider(q[i] + lengths[i] * down)
    for i, j in combinations(range(n), 2):
        d = q[j] - q[i]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        a = d / dist[:, None]
        x = (dist ** 2 + lengths[i] ** 2 - lengths[j] ** 2) / (2.0 * dist)
        r2 = lengths[i] ** 2 - x ** 2
        r = np.sqrt(np.where(r2 >= 0.0, r2, np.nan))
        across = down - a * np.einsum("ij,ij->i", down, a)[:, None]
        consider(q[i] + a * x[:, None] + _unit(across) * r[:, None])
    for i, j, k in combinations(range(n), 3):
        # three spheres: their radical lines meet in a line along the plane's normal
        e1, e2 = q[j] - q[i], q[k] - q[i]
        normal = np.cross(e1, e2)
        nn = np.einsum("ij,ij->i", normal, normal)
        b1 = 0.5 * (np.einsum("ij,ij->i", e1, e1) + lengths[i] ** 2 - lengths[j] ** 2)
        b2 = 0.5 * (np.einsum("ij,ij->i", e2, e2) + lengths[i] ** 2 - lengths[k] ** 2)
        # the point in the plane of the three with (p - q_i).e1 = b1, (p - q_i).e2 = b2
        c = (b1[:, None] * np.cross(e2, normal) + b2[:, None] * np.cross(normal, e1)) \
            / np.maximum(nn, 1e-24)[:, None]
        h2 = lengths[i] ** 2 - np.einsum("ij,ij->i", c, c)
        h = np.sqrt(np.where((h2 >= 0.0) & (nn > 1e-18), h2, np.nan))
        un = _unit(normal)
        side = np.sign(np.einsum("ij,ij->i", un, down))
        side = np.where(side == 0.0, 1.0, side)
        consider(q[i] + c + un * (side * h)[:, None])
    return best


def hanging_directions(trace: Trace) -> np.ndarray:
    """(N, T, 3) unit vectors: per cable, the direction from its vehicle to where the load
    would hang at rest under the vehicles where they are (see the module docstring). "Down"
    is the desired directions' own (their sum: the reference's gravity and acceleration);
    each cable's length its taut length in the trace. One cable, or where the vehicles
    cannot all reach a point, the desired direction."""
    u_ref = _unit(trace.rho_ref_m)
    n = trace.rho_m.shape[0]
    if n < 2 or len(trace.t_s) == 0:
        return u_ref
    air = ~trace.load_on_floor if trace.load_on_floor is not None \
        else np.ones(len(trace.t_s), bool)
    norms = np.linalg.norm(trace.rho_m, axis=-1)
    sample = norms[:, air] if air.any() else norms
    lengths = np.quantile(sample, TAUT_LENGTH_QUANTILE, axis=1)
    down = _unit(u_ref.sum(axis=0))
    p = _lowest_reach(trace.vehicle_m, lengths, down)
    u = _unit(p[None] - trace.vehicle_m)
    return np.where(np.all(np.isfinite(p), axis=1)[None, :, None], u, u_ref)


def steady_trail(trace: Trace, use: np.ndarray | None = None,
                 hang: np.ndarray | None = None) -> np.ndarray:
    """(N, T, 3): per cable, the steady trail as an offset of the unit cable direction from the
    hanging one (`hanging_directions`, or `hang` if given; one cable: the desired one; see
    the module docstring). `use`: samples to fit on (default: airborne)."""
    n, t_len = trace.rho_m.shape[0], len(trace.t_s)
    out = np.zeros((n, t_len, 3))
    if t_len == 0:
        return out
    if use is None:
        use = ~trace.load_on_floor if trace.load_on_floor is not None else np.ones(t_len, bool)
    v = _reference_velocity(trace.t_s, trace.load_ref_m)
    rot = _formation_frame(trace.rho_ref_m)
    min_samples = 20
    dt = float(np.median(np.diff(trace.t_s))) if t_len > 1 else 1.0
    width = max(1, int(round(TRAIL_CALM_S / dt)) | 1)  # odd, centred
    if hang is None:
        hang = hanging_directions(trace)
    for k in range(n):
        u, u_ref = _unit(trace.rho_m[k]), hang[k]
        d = _rotate(u - u_ref, rot, inverse=True)  # in the formation's frame
        keep = use.copy()
        fit = np.zeros((t_len, 3))
        wind = np.zeros(2)
        for _ in range(TRAIL_ROUNDS):
            if keep.sum() < min_samples:
                break
            fit_f, wind = _fit_with_wind(v, d, keep, wind, rot)
            fit = _rotate(fit_f, rot)
            keep = use & (_sliding_max(_angle_deg(u, u_ref + fit), width) < TRAIL_KEEP_DEG)
        out[k] = fit
    return out


def swing_about_trail_deg(trace: Trace, trail: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """(swing, trail angle), deg, (T,) each: the largest angle over cables between the actual
    cable direction and its steady trail, and the trail's own angle from the desired direction
    (with two or more cables that includes how far the formation hangs turned)."""
    if len(trace.t_s) == 0:
        return np.zeros(0), np.zeros(0)
    hang = hanging_directions(trace)
    if trail is None:
        trail = steady_trail(trace, hang=hang)
    towards = hang + trail
    swing = _angle_deg(trace.rho_m, towards).max(axis=0)
    return swing, _angle_deg(towards, trace.rho_ref_m).max(axis=0)


def settle_time_s(t_s: np.ndarray, swing_deg: np.ndarray, t_from_s: float, t_end_s: float,
                  threshold_deg: float = 1.0) -> float | None:
    """Time from `t_from_s` until the swing stays under `threshold_deg` up to `t_end_s`.

    None if it is still above the threshold at the end of the window (never settles).
    """
    sel = (t_s >= t_from_s) & (t_s <= t_end_s)
    if not sel.any():
        return None
    ts, sw = t_s[sel], swing_deg[sel]
    above = np.nonzero(sw >= threshold_deg)[0]
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last == len(sw) - 1:
        return None
    return float(ts[last + 1] - t_from_s)


def tension_share(tension_n: np.ndarray) -> Optional[list[float]]:
    """Each cable's mean tension over the sum of the means (N,), over the samples whose
    tensions are known (a truth log cut short, a flight without one: NaN). Empty window ->
    equal shares; samples but no tension known -> None (not NaN shares)."""
    if tension_n.shape[1] == 0:
        return [1.0 / tension_n.shape[0]] * tension_n.shape[0]
    tension_n = tension_n[:, np.isfinite(tension_n).all(axis=0)]
    if tension_n.shape[1] == 0:
        return None
    means = tension_n.mean(axis=1)
    total = means.sum()
    if total <= 0.0:
        return [1.0 / len(means)] * len(means)
    return [float(m / total) for m in means]


def load_errors_m(load_m: np.ndarray, load_ref_m: np.ndarray) -> tuple[float, float]:
    """(RMS, max) of |load - reference|, m. Zero-length window -> (0, 0)."""
    if len(load_m) == 0:
        return 0.0, 0.0
    err = np.linalg.norm(load_m - load_ref_m, axis=1)
    return float(np.sqrt(np.mean(err ** 2))), float(err.max())
