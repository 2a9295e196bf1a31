"""Flight metrics over a recorded trace: swing angle, settle time, tracking error, tension share.

Pure numpy over arrays; the lockstep simulator records a `Trace` from the true state, a log reader
rebuilds one from a flight log. Definitions (the report's contract):

- swing angle: the largest angle over cables between the actual cable direction (rho_i/|rho_i|)
  and the desired one (rho_des_i/|rho_des_i|), deg.
- settle time: from an instant (a poke, or the waypoint reference's arrival) until the swing stays
  under `threshold_deg` (1 deg) for the rest of the segment; None if it never does.
- load error: true load position minus its reference, m.
- tension share: each cable's mean tension over the sum of the means.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    """Appends samples; `trace()` freezes them into arrays."""

    def __init__(self, n_vehicles: int):
        self.n = n_vehicles
        self._rows: list[tuple] = []

    def add(self, t_s, load_m, load_ref_m, rho_m, rho_ref_m, tension_n, vehicle_m, vehicle_ref_m,
            segment: int, swing_on: bool, load_on_floor: bool) -> None:
        self._rows.append((t_s, load_m, load_ref_m, rho_m, rho_ref_m, tension_n, vehicle_m,
                           vehicle_ref_m, segment, swing_on, load_on_floor))

    def __len__(self) -> int:
        return len(self._rows)

    def trace(self) -> Trace:
        n = self.n
        if not self._rows:
            z = np.zeros((0, 3))
            zn = np.zeros((n, 0, 3))
            return Trace(np.zeros(0), z, z, zn, zn, np.zeros((n, 0)), zn, zn,
                         np.zeros(0, int), np.zeros(0, bool), np.zeros(0, bool))
        cols = list(zip(*self._rows))
        as3 = lambda c: np.asarray(c, float).reshape(-1, 3)  # noqa: E731
        asn3 = lambda c: np.asarray(c, float).reshape(-1, n, 3).transpose(1, 0, 2)  # noqa: E731
        return Trace(
            t_s=np.asarray(cols[0], float), load_m=as3(cols[1]), load_ref_m=as3(cols[2]),
            rho_m=asn3(cols[3]), rho_ref_m=asn3(cols[4]),
            tension_n=np.asarray(cols[5], float).reshape(-1, n).T,
            vehicle_m=asn3(cols[6]), vehicle_ref_m=asn3(cols[7]),
            segment=np.asarray(cols[8], int), swing_on=np.asarray(cols[9], bool),
            load_on_floor=np.asarray(cols[10], bool))


def swing_angle_deg(rho_m: np.ndarray, rho_ref_m: np.ndarray) -> np.ndarray:
    """Largest angle over cables between actual and desired cable directions, deg. (T,)."""
    a = rho_m / np.maximum(np.linalg.norm(rho_m, axis=-1, keepdims=True), 1e-9)
    b = rho_ref_m / np.maximum(np.linalg.norm(rho_ref_m, axis=-1, keepdims=True), 1e-9)
    cos = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos)).max(axis=0)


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


def tension_share(tension_n: np.ndarray) -> list[float]:
    """Each cable's mean tension over the sum of the means (N,). Empty window -> equal shares."""
    if tension_n.shape[1] == 0:
        return [1.0 / tension_n.shape[0]] * tension_n.shape[0]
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
