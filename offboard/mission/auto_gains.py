"""`gains: auto`: the mission's rig as the gain design sees it, and the designed gains.

The edge between a validated mission and the pure design (:mod:`offboard.core.gain_design`):
what the mission declares (vehicles, load, formation, limits, the control rate, the mocap
latency `mocap.latency_s` (else `sim.mocap.latency_s`), the inner loop's
`attitude_time_constant_s`) becomes a
`Rig`; the designed horizontal gains fill eq. 13/16's x/y entries of a `Gains` whose z gains
are `AUTO_Z` and whose other fields (integral limits, the pull feedback, the offset estimate)
are the schema's defaults. Designs are cached per rig (the tuner validates the same rig many
times).
"""

from __future__ import annotations

import math
from functools import lru_cache

from offboard.core import gain_design as gd

__all__ = ["rig_of", "designed_gains", "horizontal_of", "warnings_for"]

MOTOR_TIME_CONSTANT_S = 0.02   # the plant's default; not declared in a mission

#: eq. 13's z gains (kp 1/s^2, kd 1/s, ki 1/s^3) of `gains: auto`, the same on every rig (the
#: height loop is a double integrator whatever the rig; its 0.33 s delay margin is far above
#: any declared latency). Stiffer than the schema's (3, 2.5, 1.2): poles -1.5, -1 +- 1j against
#: -0.68, -0.91 +- 0.97j, so a hover thrust off by 0.05 is trimmed in about 1 s, not 1.5 s;
#: two vehicles apart in height until then hang the load towards the higher one.
AUTO_Z = (5.0, 3.5, 3.0)


def rig_of(mission) -> gd.Rig:
    """The design's view of a (validated or being validated) mission's declared rig."""
    vs = mission.vehicles
    n = len(vs)
    load = mission.load
    share = load.mass_kg / n
    light = min(vs, key=lambda v: v.mass_kg)
    from offboard.mission.plan import horizontal_accel_limit_m_s2   # as the plan holds it

    limit = min(gd.accel_limit(horizontal_accel_limit_m_s2(mission,
                                                           v.limits.max_horizontal_accel_m_s2),
                               v.limits.tilt_max_deg, v.mass_kg, share) for v in vs)
    tau = max(float(v.attitude_time_constant_s) for v in vs)
    lengths = [float(x) for x in load.cable_lengths_m]
    return gd.Rig(n_vehicles=n, vehicle_mass_kg=float(light.mass_kg),
                  load_mass_kg=float(load.mass_kg),
                  cable_length_m=sum(lengths) / len(lengths),
                  half_angle_rad=math.radians(load.formation_half_angle_deg) if n > 1 else 0.0,
                  hover_thrust=float(sum(v.hover_thrust for v in vs) / n),
                  attitude_time_constant_s=tau, motor_time_constant_s=MOTOR_TIME_CONSTANT_S,
                  latency_s=float(declared_latency_s(mission)),
                  rate_hz=float(mission.control.rate_hz), accel_limit_m_s2=float(limit))


def declared_latency_s(mission) -> float:
    """The mocap latency the design assumes: mocap.latency_s, else sim.mocap.latency_s."""
    lat = mission.mocap.latency_s
    return float(mission.sim.mocap.latency_s if lat is None else lat)


@lru_cache(maxsize=256)
def _design(rig: gd.Rig) -> gd.DesignResult:
    return gd.design(rig)


def design_for(mission) -> gd.DesignResult:
    return _design(rig_of(mission))


def designed_gains(mission, gains_cls):
    """A `gains_cls` (the schema's `Gains`: passed in, since the schema calls this while it
    validates a mission) with eq. 13/16's horizontal gains designed for the mission's rig and
    the z gains `AUTO_Z`."""
    h = design_for(mission).gains
    kp_z, kd_z, ki_z = AUTO_Z
    return gains_cls(kp=(_r(h.kp), _r(h.kp), kp_z), kd=(_r(h.kd), _r(h.kd), kd_z),
                     ki=(_r(h.ki), _r(h.ki), ki_z), kp_load=(_r(h.kp_load),) * 2,
                     kd_load=(_r(h.kd_load),) * 2,
                     cable_pull_feedback=_r(h.cable_pull_feedback))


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
    if rig.n_vehicles >= 3:   # the load held by three cables: no pendulum for the model
        return []
    own = gd.predict(rig, horizontal_of(mission.gains))
    if own.stable and own.damping >= POOR_DAMPING and own.poke_settle_T <= SLOW_SETTLE_T:
        return []
    auto = gd.predict(rig, design_for(mission).gains)
    g = mission.gains
    what = "unstable" if not own.stable else f"swing damping {own.damping:.2f}"
    return [f"gains.kp_load {g.kp_load[0]:g} on L {rig.cable_length_m:g} m with "
            f"{1000 * rig.latency_s:.0f} ms latency: predicted {what}, settle "
            f"{_t(own.poke_settle_T)} T_pend; `gains: auto` predicts {auto.damping:.2f}, "
            f"{_t(auto.poke_settle_T)} T_pend"]


_ROWS = (("kp", "gains.kp (x, y)", "1/s^2"), ("kd", "gains.kd (x, y)", "1/s"),
         ("ki", "gains.ki (x, y)", "1/s^3"), ("kp_load", "gains.kp_load", "1/s^2"),
         ("kd_load", "gains.kd_load", "1/s"),
         ("cable_pull_feedback", "gains.cable_pull_feedback", "-"))


def comparison(mission) -> tuple[list[str], gd.HorizontalGains]:
    """`offboard gains`: the designed gains and their predicted figures beside the mission's
    own (for `gains: auto`, beside the schema's defaults, the paper rig's). Returns (lines,
    the designed gains)."""
    rig = rig_of(mission)
    result = design_for(mission)
    ours = result.gains
    if mission.gains_auto:
        other, other_name = gd.SHIPPED, "defaults"
    else:
        other, other_name = horizontal_of(mission.gains), "mission"
    p_ours, p_other = gd.predict(rig, ours), gd.predict(rig, other)
    lines = [f"rig: {rig.n_vehicles} vehicle(s) of {rig.vehicle_mass_kg:g} kg, load "
             f"{rig.load_mass_kg:g} kg on {rig.cable_length_m:g} m (T_pend "
             f"{rig.period_s:.2f} s), latency {1000 * rig.latency_s:.0f} ms at "
             f"{rig.rate_hz:g} Hz, inner loop {rig.attitude_time_constant_s:g} s, horizontal "
             f"acceleration <= {rig.accel_limit_m_s2:.2g} m/s^2",
             f"mission gains: {'auto (designed)' if mission.gains_auto else 'as declared'}; "
             f"designed in {result.evaluations} evaluations",
             "", f"{'':28s} {'designed':>10s} {other_name:>10s}"]
    for attr, label, unit in _ROWS:
        lines.append(f"{label + ' [' + unit + ']':28s} {getattr(ours, attr):10.4g} "
                     f"{getattr(other, attr):10.4g}")
    g = type(mission.gains)() if mission.gains_auto else mission.gains   # the defaults' z
    z_other = (float(g.kp[2]), float(g.kd[2]), float(g.ki[2]))
    lines.append(f"{'gains.kp, kd, ki (z)':28s} {_z(AUTO_Z):>10s} {_z(z_other):>10s}")
    if rig.n_vehicles >= 3:
        lines += ["three vehicles or more: their cables fix the load to the formation, no "
                  "pendulum to design for;", "designed = the defaults with gains.kp_load 3 "
                  "(docs/architecture.md); no prediction: `offboard sim` or `offboard tune` "
                  "fly it"]
        return lines, ours
    lines.append("predicted (lockstep-sim model, declared rig):")
    for label, fn in (("swing damping ratio", lambda p: f"{p.damping:.2f}"),
                      ("15 deg poke settle [T_pend]", lambda p: _t2(p.poke_settle_T)),
                      ("2.83 m step settle [T_pend]", lambda p: _t2(p.step_settle_T)),
                      ("step arrival (10 cm) [s]", lambda p: _t2(p.step_arrive_s)),
                      ("delay margin [ms]", lambda p: f"{1000 * p.delay_margin_s:.0f}")):
        lines.append(f"  {label:26s} {fn(p_ours):>10s} {fn(p_other):>10s}")
    lines.append(f"  {'least damping, draws':26s} {result.robust_damping:10.2f} "
                 f"{gd._robust_damping(rig, other, gd.VARIATIONS):10.2f}")
    return lines, ours


def _z(z) -> str:
    return "/".join(f"{x:g}" for x in z)


def gains_file_text(mission, designed: gd.HorizontalGains) -> str:
    """A gains file (`--gains`) with what `gains: auto` flies: the designed horizontal gains
    and `AUTO_Z`."""
    import yaml

    kp_z, kd_z, ki_z = AUTO_Z
    body = {"gains": {
        "kp": [_r(designed.kp), _r(designed.kp), kp_z],
        "kd": [_r(designed.kd), _r(designed.kd), kd_z],
        "ki": [_r(designed.ki), _r(designed.ki), ki_z],
        "kp_load": [_r(designed.kp_load)] * 2, "kd_load": [_r(designed.kd_load)] * 2,
        "cable_pull_feedback": _r(designed.cable_pull_feedback)}}
    head = (f"# offboard gains {mission.name}: designed from the declared rig (gains: auto)\n"
            "# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE\n")
    return head + yaml.safe_dump(body, sort_keys=False, default_flow_style=None)


def _t2(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.2f}"


def _t(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.1f}"


def _r(x: float) -> float:
    return float(f"{x:.4g}")
