"""PX4's own log (ULog) beside the flight's MCAP: the vehicle's attitude at the autopilot's
rate for `offboard identify`.

The MCAP has the mocap's attitude at the control rate (50 Hz), stamped late by the mocap's
latency and sample age. PX4's ULog has its own estimate (``vehicle_attitude``, gyro-driven,
250 Hz in SITL, no measurement delay) and what it was told (``vehicle_attitude_setpoint``,
logged at 20 Hz). The figures from the ULog use the app's own setpoints (the MCAP's, 50 Hz,
held between ticks: what PX4 received) against PX4's attitude at its rate, and PX4's received
collective thrust (put back on the controller's linear scale through THR_MDL_FAC, see
:mod:`offboard.core.px4_thrust`) for the hover thrust.

Clocks: the ULog counts from PX4's boot. Its offset to mission time is found by matching
PX4's roll and pitch against the mocap's (cross-correlation over a grid, then 1 ms steps),
less the mocap's own delay, which the MCAP's attitude carries and PX4's does not.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from offboard.analysis.identify import FlightSeries, roll_pitch_rad
from offboard.core.px4_thrust import output_of_command

__all__ = ["UlogTrack", "read_ulog", "ulog_offset_s", "autopilot_series"]


@dataclass(frozen=True)
class UlogTrack:
    """One vehicle's PX4 log: times in s from PX4's boot, quaternions body FRD -> NED."""

    path: str
    t_s: np.ndarray            # (n,) vehicle_attitude
    q_ned: np.ndarray          # (n, 4)
    sp_t_s: np.ndarray         # (m,) vehicle_attitude_setpoint
    sp_thrust: np.ndarray      # (m,) collective thrust command, 0..1 (-thrust_body z)
    thr_mdl_fac: float

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t_s)))


def read_ulog(path: str) -> UlogTrack:
    """The edge: pyulog. ValueError (what is missing) for a ULog without the topics."""
    from pyulog import ULog

    try:
        u = ULog(path, ["vehicle_attitude", "vehicle_attitude_setpoint"])
    except Exception as exc:  # noqa: BLE001 - pyulog raises anything on a bad file
        raise ValueError(f"{path}: not a readable PX4 ULog ({exc})") from None
    topics = {d.name: d.data for d in u.data_list if d.multi_id == 0}
    for need in ("vehicle_attitude", "vehicle_attitude_setpoint"):
        if need not in topics or len(topics[need]["timestamp"]) < 10:
            raise ValueError(f"{path}: no {need} in the ULog")
    att, sp = topics["vehicle_attitude"], topics["vehicle_attitude_setpoint"]
    q = np.stack([att[f"q[{k}]"] for k in range(4)], axis=1).astype(float)
    return UlogTrack(path, att["timestamp"] * 1e-6, q, sp["timestamp"] * 1e-6,
                     -np.asarray(sp["thrust_body[2]"], float),
                     float(u.initial_parameters.get("THR_MDL_FAC", 0.0)))


def _enu_roll_pitch(q_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ENU/FLU roll and pitch of FRD->NED quaternions: roll the same, pitch negated
    (offboard.core.frames)."""
    from offboard.core.frames import quat_ned_frd_to_enu_flu

    q = np.array([quat_ned_frd_to_enu_flu(tuple(r)) for r in q_ned])
    return roll_pitch_rad(q)


def ulog_offset_s(s: FlightSeries, i: int, track: UlogTrack,
                  search_s: float = 600.0) -> float:
    """Mission time = ULog time + offset, from PX4's attitude against the mocap's of vehicle
    i: a 20 ms grid over +-search_s around the ends' alignment, then 1 ms steps."""
    roll_m, pitch_m = roll_pitch_rad(s.vehicle_q[:, i])
    ok = np.isfinite(roll_m) & np.isfinite(pitch_m)
    t, rm, pm = s.t_s[ok], roll_m[ok], pitch_m[ok]
    ru, pu = _enu_roll_pitch(track.q_ned)

    def cost(off: float) -> float:
        tu = t - off
        inside = (tu >= track.t_s[0]) & (tu <= track.t_s[-1])
        if inside.sum() < 0.5 * len(t):
            return np.inf
        e = np.interp(tu[inside], track.t_s, ru) - rm[inside]
        f = np.interp(tu[inside], track.t_s, pu) - pm[inside]
        return float(np.mean(e * e + f * f))

    # the flight's mission time 0 is about when PX4 armed: near the ULog's start
    centre = t[0] - track.t_s[0]
    grid = centre + np.arange(-search_s, search_s, 0.02)
    costs = [cost(o) for o in grid]
    best = float(grid[int(np.argmin(costs))])
    fine = best + np.arange(-0.03, 0.0305, 0.001)
    best = float(fine[int(np.argmin([cost(o) for o in fine]))])
    return best - s.mocap_delay_s


def autopilot_series(s: FlightSeries, i: int, track: UlogTrack, offset_s: float,
                     hover_thrust: float) -> FlightSeries:
    """Vehicle i's FlightSeries at PX4's attitude rate: PX4's attitude, the app's setpoints
    held as PX4 received them, PX4's received thrust on the linear scale, positions and the
    load interpolated from the MCAP, flags from its last tick; no measurement delay."""
    from offboard.core.frames import quat_ned_frd_to_enu_flu

    tu = track.t_s + offset_s
    keep = (tu >= s.t_s[0]) & (tu <= s.t_s[-1])
    t = tu[keep]
    last = np.clip(np.searchsorted(s.t_s, t, side="right") - 1, 0, len(s.t_s) - 1)
    sp = s.setpoint[last, i].copy()
    # PX4's received collective thrust, back on the controller's linear scale (the mapping's
    # inverse); ticks before PX4 logged a setpoint keep the app's own
    k = np.searchsorted(track.sp_t_s + offset_s, t, side="right") - 1
    have = k >= 0
    c = track.sp_thrust[np.clip(k, 0, None)]
    u_h = output_of_command(hover_thrust, track.thr_mdl_fac)
    lin = np.array([hover_thrust * (output_of_command(x, track.thr_mdl_fac) / u_h) ** 2
                    for x in c])
    sp[have, 3] = lin[have]
    q = np.array([quat_ned_frd_to_enu_flu(tuple(r)) for r in track.q_ned[keep]])

    def interp(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, s.t_s, a[:, j]) for j in range(a.shape[1])], axis=1)

    def pick(a: Optional[np.ndarray]) -> Optional[np.ndarray]:
        return None if a is None else np.asarray(a)[last]

    return replace(
        s, t_s=t, setpoint=sp[:, None, :], vehicle_m=interp(s.vehicle_m[:, i])[:, None, :],
        vehicle_v_m_s=interp(s.vehicle_v_m_s[:, i])[:, None, :], vehicle_q=q[:, None, :],
        load_m=interp(s.load_m), load_stale=s.load_stale[last],
        load_on_floor=s.load_on_floor[last], swing_on=s.swing_on[last],
        task_kind=[s.task_kind[j] for j in last], mocap_delay_s=0.0, mocap_delay_sd_s=0.0,
        doublet_rad=pick(s.doublet_rad), doublet_half_s=pick(s.doublet_half_s))
