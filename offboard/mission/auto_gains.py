"""`gains: auto`: the mission's rig as the gain design sees it, and the designed gains.

The edge between a validated mission and the pure design (:mod:`offboard.core.gain_design`):
what the mission declares (vehicles, load, formation, limits, the control rate, the mocap
latency of `sim.mocap.latency_s`, the inner loop's `attitude_time_constant_s`) becomes a
`Rig`; the designed horizontal gains fill eq. 13/16's x/y entries of a `Gains` whose other
fields (z gains, integral limits, the pull feedback, the offset estimate) are the schema's
defaults. Designs are cached per rig (the tuner validates the same rig many times).
"""

from __future__ import annotations

import math
from functools import lru_cache

from offboard.core import gain_design as gd

__all__ = ["rig_of", "designed_gains", "horizontal_of", "warnings_for"]

MOTOR_TIME_CONSTANT_S = 0.02   # the plant's default; not declared in a mission


def rig_of(mission) -> gd.Rig:
    """The design's view of a (validated or being validated) mission's declared rig."""
    vs = mission.vehicles
    n = len(vs)
    load = mission.load
    share = load.mass_kg / n
    light = min(vs, key=lambda v: v.mass_kg)
    limit = min(gd.accel_limit(v.limits.max_horizontal_accel_m_s2, v.limits.tilt_max_deg,
                               v.mass_kg, share) for v in vs)
    tau = max(float(v.attitude_time_constant_s) for v in vs)
    lengths = [float(x) for x in load.cable_lengths_m]
    return gd.Rig(n_vehicles=n, vehicle_mass_kg=float(light.mass_kg),
                  load_mass_kg=float(load.mass_kg),
                  cable_length_m=sum(lengths) / len(lengths),
                  half_angle_rad=math.radians(load.formation_half_angle_deg) if n > 1 else 0.0,
                  hover_thrust=float(sum(v.hover_thrust for v in vs) / n),
                  attitude_time_constant_s=tau, motor_time_constant_s=MOTOR_TIME_CONSTANT_S,
                  latency_s=float(mission.sim.mocap.latency_s),
                  rate_hz=float(mission.control.rate_hz), accel_limit_m_s2=float(limit))


@lru_cache(maxsize=256)
def _design(rig: gd.Rig) -> gd.DesignResult:
    return gd.design(rig)


def design_for(mission) -> gd.DesignResult:
    return _design(rig_of(mission))


def designed_gains(mission):
    """The schema's `Gains` with eq. 13/16's horizontal gains designed for the mission's rig."""
    from offboard.mission.schema import Gains

    h = design_for(mission).gains
    d = Gains()
    return Gains(kp=(_r(h.kp), _r(h.kp), d.kp[2]), kd=(_r(h.kd), _r(h.kd), d.kd[2]),
                 ki=(_r(h.ki), _r(h.ki), d.ki[2]), kp_load=(_r(h.kp_load),) * 2,
                 kd_load=(_r(h.kd_load),) * 2, cable_pull_feedback=_r(h.cable_pull_feedback))


def horizontal_of(gains) -> gd.HorizontalGains:
    """The x axis of a mission's `Gains` as the design's horizontal gains."""
    return gd.HorizontalGains(kp=float(gains.kp[0]), kd=float(gains.kd[0]),
                              ki=float(gains.ki[0]), kp_load=float(gains.kp_load[0]),
                              kd_load=float(gains.kd_load[0]),
                              cable_pull_feedback=float(gains.cable_pull_feedback))


POOR_DAMPING = 0.1
SLOW_SETTLE_T = 2.0


def warnings_for(mission) -> list[str]:
    """Where the mission's declared gains are predicted unstable or poorly damped on its rig
    (nothing for `gains: auto`), each with what `gains: auto` predicts instead."""
    if getattr(mission, "gains_auto", False):
        return []
    rig = rig_of(mission)
    own = gd.predict(rig, horizontal_of(mission.gains))
    if own.stable and own.damping >= POOR_DAMPING and own.poke_settle_T <= SLOW_SETTLE_T:
        return []
    auto = gd.predict(rig, design_for(mission).gains)
    g = mission.gains
    what = "unstable" if not own.stable else f"swing damping {own.damping:.2f}"
    return [f"gains.kp_load {g.kp_load[0]:g}, kd_load {g.kd_load[0]:g} on L "
            f"{rig.cable_length_m:g} m with {1000 * rig.latency_s:.0f} ms latency: predicted "
            f"{what}, settle {_t(own.poke_settle_T)} T_pend; `gains: auto` predicts "
            f"{auto.damping:.2f}, {_t(auto.poke_settle_T)} T_pend"]


def _t(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.1f}"


def _r(x: float) -> float:
    return float(f"{x:.4g}")
