"""Rebuild a metrics Trace, the events and the disturbances from a flight log (MCAP).

Works on logs of `offboard sim` (true state on /truth) and `offboard fly` (estimates on /tick,
or the plant's truth when it was logged alongside). Tolerates a log cut short by a crash.
Both files are streamed once and only the numbers of the trace are kept, so an hour's flight
is reported in tens of MB.

The plant's truth is put beside the app's ticks on CLOCK_MONOTONIC when both logs carry it
(the app's /clock: mission time 0; each truth row and plant event: mono_s), else on the plant's
own mission clock (from its vehicles all armed in OFFBOARD: ahead of the app's by the arm
command's round trip, and apart from it by any time the plant dropped after a stall).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from offboard.analysis.flightlog import read_log
from offboard.analysis.logread import LogReader, LogStatus
from offboard.mission.sim_setup import Disturbance
from offboard.analysis.metrics import TraceRecorder, Trace


@dataclass
class LogContents:
    mission: dict
    trace: Trace
    events: list[dict]
    disturbances: list[Disturbance]
    source: str  # "truth" or "estimate"
    t_end_s: float
    status: LogStatus | None = None  # complete or cut short (offboard.analysis.logread)


_NAN3 = (math.nan, math.nan, math.nan)


def _xyz(value) -> tuple:
    """A logged 3-vector, or NaNs for a missing one (null, absent, the wrong length)."""
    if value is None or len(value) != 3:
        return _NAN3
    return tuple(math.nan if c is None else c for c in value)


class _Rows:
    """Fixed-width float rows appended to one flat buffer (8 bytes a number, nothing per
    row), keyed by a time: a log of any length is read in one pass without holding its
    messages."""

    def __init__(self):
        self.keys = array("d")
        self.data = array("d")
        self.width: int | None = None

    def add(self, key: float, row: list) -> None:
        if self.width is None:
            self.width = len(row)
        elif len(row) != self.width:
            return  # a message of another shape (another vehicle count): not ours
        self.keys.append(key)
        self.data.extend(row)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Views of the buffers (no copy; add nothing afterwards)."""
        w = self.width or 1
        return (np.frombuffer(self.keys, float),
                np.frombuffer(self.data, float).reshape(-1, w) if len(self.data)
                else np.zeros((0, w)))


def _tick_row(msg: dict) -> list:
    """[load est 3, load ref 3, segment, swing_on, on_floor, per vehicle: est 3, rho_ref 3,
    ref 3] of one /tick message."""
    row = [*_xyz(msg.get("load_est_m")), *_xyz(msg.get("load_ref_m")),
           float(msg.get("segment", 0)), float(bool(msg.get("swing_on"))),
           float(bool(msg.get("load_on_floor", False)))]
    for v in msg["vehicles"]:
        row.extend(_xyz(v.get("est_m")))
        row.extend(_xyz(v.get("rho_ref_m")))
        row.extend(_xyz(v.get("ref_m")))
    return row


def _truth_row(msg: dict) -> list:
    """[load 3, load on ground, per vehicle: position 3, tension] of one /truth message."""
    vs = msg.get("vehicles") or []
    tension = list(msg.get("tension_n") or [])
    tension += [math.nan] * (len(vs) - len(tension))
    row = [*_xyz(msg.get("load_m")), float(bool(msg.get("load_on_ground", False)))]
    for v, f in zip(vs, tension):
        row.extend(_xyz(v.get("p_m")))
        row.append(math.nan if f is None else f)
    return row


def _last_of_each(keys: np.ndarray):
    """Indices that sort `keys` with one entry per distinct key, the last one logged; a slice
    of everything when they are already increasing (a log as written: no copy)."""
    if len(keys) < 2 or bool(np.all(keys[1:] > keys[:-1])):
        return slice(None)
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    keep = np.ones(len(k), bool)
    keep[:-1] = k[:-1] != k[1:]
    return order[keep]


def load_flown(log_path: str) -> LogContents | None:
    """The log of an `offboard fly --sitl` run with its plant truth (LOG.truth.mcap when it
    exists); None when no flight log was written (none, or cut before its first record)."""
    import os

    from offboard.analysis.logread import NotAFlightLog

    truth = log_path + ".truth.mcap"
    try:
        return load_log(log_path, truth_path=truth if os.path.exists(truth) else None)
    except NotAFlightLog:
        return None


def load_log(path: str, truth_path: str | None = None) -> LogContents:
    """Read a flight log; `truth_path`: the plant's truth log of the same flight (--sitl).

    Streams both files once and keeps only the numbers the trace needs (about 0.3 kB a tick
    for two vehicles), so the report of an hour-long flight costs tens of MB, not the
    gigabytes its parsed messages would. NotAFlightLog for a file that is not one."""
    mission: dict = {}
    events: list[dict] = []
    ticks, truth = _Rows(), _Rows()
    mono0 = None  # the app's mission time 0 on CLOCK_MONOTONIC (offboard fly)
    reader = LogReader(path)
    for topic, t_s, msg in reader:
        if topic == "/tick":
            if msg.get("vehicles"):
                ticks.add(round(t_s, 4), _tick_row(msg))
        elif topic == "/truth":
            truth.add(round(t_s, 4), _truth_row(msg))
        elif topic == "/mission":
            mission = msg
        elif topic == "/event":
            events.append(msg)
        elif topic == "/clock" and isinstance(msg.get("mono_s"), (int, float)):
            mono0 = float(msg["mono_s"])
    status = reader.status()  # NotAFlightLog before any work for a file of someone else's
    tick_t, tick = ticks.arrays()
    keep = _last_of_each(tick_t)
    tick_t, tick = tick_t[keep], tick[keep]
    n = (tick.shape[1] - 9) // 9 if len(tick) else (len(mission.get("vehicles", [])) or 1)
    if truth_path:
        truth, pokes, t0 = _read_truth_log(truth_path, mono0)
        truth_t, truth_a = truth.arrays()
        src = _nearest(truth_t, truth_a, tick_t, 0.03)
        for msg in pokes:  # pokes made through the plant
            if mono0 is not None and msg.get("mono_s") is not None:
                t = msg["mono_s"] - mono0
                events.append(dict(msg, t_s=t, mission_t_s=t))
            elif msg.get("mission_t_s") is not None:
                events.append(dict(msg, t_s=msg["mission_t_s"]))
            elif t0 is not None and msg.get("t_s") is not None and msg["t_s"] >= t0:
                # a poke on the plant's control port: stamped with plant time only
                events.append(dict(msg, t_s=msg["t_s"] - t0, mission_t_s=msg["t_s"] - t0))
    else:
        truth_t, truth_a = truth.arrays()
        keep = _last_of_each(truth_t)
        src = _exact(truth_t[keep], truth_a[keep], tick_t)
    use_truth = bool((src[:, -1] == 1.0).any())
    trace, t_end = _trace(n, tick_t, tick, src if use_truth else None)
    disturbances = [Disturbance(e["t_s"], e.get("body", "load"), tuple(e.get("impulse_n_s",
                                                                            (0, 0, 0))))
                    for e in events if e.get("kind") == "disturbance"]
    return LogContents(mission, trace, events, disturbances,
                       "truth" if use_truth else "estimate", t_end, status)


def _read_truth_log(path: str, mono0: float | None = None):
    """The plant's truth log: /truth rows keyed by mission time (the app's, through mono_s,
    when `mono0` is its mission time 0 on CLOCK_MONOTONIC; else the plant's mission clock),
    its pokes (/event disturbances), and the plant time of the plant's mission time 0 (None if
    never started)."""
    rows = _Rows()
    offsets, pokes = [], []
    for topic, t, msg in read_log(path):
        if topic == "/truth" and msg.get("mission_t_s") is not None:
            mono = msg.get("mono_s")
            rows.add(msg["mission_t_s"] if mono0 is None or mono is None else mono - mono0,
                     _truth_row(msg))
            if len(offsets) < 50:
                offsets.append(t - msg["mission_t_s"])  # plant time of mission time 0
        elif topic == "/event" and msg.get("kind") == "disturbance":
            pokes.append(msg)
    return rows, pokes, (float(np.median(offsets)) if offsets else None)


def _nearest(keys: np.ndarray, rows: np.ndarray, t: np.ndarray, tol_s: float):
    """Per time in t: the row whose key (ascending) is nearest, if within tol_s; matched
    rows get a last column 1.0, the others NaN and 0.0."""
    out = np.full((len(t), rows.shape[1] + 1), np.nan)
    out[:, -1] = 0.0
    if len(keys) == 0 or len(t) == 0:
        return out
    if len(keys) == 1:
        k = np.zeros(len(t), int)
    else:
        k = np.clip(np.searchsorted(keys, t), 1, len(keys) - 1)
        k = np.where(np.abs(keys[k] - t) < np.abs(keys[k - 1] - t), k, k - 1)
    hit = np.abs(keys[k] - t) <= tol_s
    out[hit, :-1] = rows[k[hit]]
    out[hit, -1] = 1.0
    return out


def _exact(keys: np.ndarray, rows: np.ndarray, t: np.ndarray):
    """Per time in t: the row of the same key (keys sorted, distinct), as `_nearest`."""
    out = np.full((len(t), rows.shape[1] + 1), np.nan)
    out[:, -1] = 0.0
    if len(keys) == 0 or len(t) == 0:
        return out
    k = np.clip(np.searchsorted(keys, t), 0, len(keys) - 1)
    hit = keys[k] == t
    out[hit, :-1] = rows[k[hit]]
    out[hit, -1] = 1.0
    return out


def _trace(n: int, t: np.ndarray, tick: np.ndarray, src) -> tuple[Trace, float]:
    """The Trace of the ticks (those with a truth sample when `src` is given)."""
    if src is not None:
        sel = src[:, -1] == 1.0
        t, tick, src = t[sel], tick[sel], src[sel]
    T = len(t)
    if T == 0:
        return TraceRecorder(n).trace(), 0.0
    per_v = tick[:, 9:].reshape(T, n, 9)
    rho_ref = per_v[:, :, 3:6]
    vref = per_v[:, :, 6:9]
    on_floor = tick[:, 8] != 0.0
    if src is not None:
        load = src[:, 0:3]
        tv = src[:, 4:4 + 4 * n].reshape(T, n, 4)
        veh = tv[:, :, 0:3]
        tension = tv[:, :, 3]
        on_floor = on_floor | (src[:, 3] != 0.0)
    else:
        load = tick[:, 0:3]
        veh = per_v[:, :, 0:3]
        tension = np.full((T, n), np.nan)
    tr = np.transpose
    trace = Trace(
        t_s=t.copy(), load_m=load.copy(), load_ref_m=tick[:, 3:6].copy(),
        rho_m=tr(load[:, None, :] - veh, (1, 0, 2)).copy(), rho_ref_m=tr(rho_ref, (1, 0, 2)).copy(),
        tension_n=tension.T.copy(), vehicle_m=tr(veh, (1, 0, 2)).copy(),
        vehicle_ref_m=tr(vref, (1, 0, 2)).copy(), segment=tick[:, 6].astype(int),
        swing_on=tick[:, 7] != 0.0, load_on_floor=on_floor)
    return trace, float(t[-1])
