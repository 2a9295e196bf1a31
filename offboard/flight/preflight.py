"""The preflight check at connect: a vehicle's PX4 parameters in, findings out (pure).

Before anything is armed the application reads each vehicle's parameters (the edge:
:meth:`offboard.flight.link.VehicleLink.read_params`, MAVSDK's param plugin) and this module
says, per vehicle, what will not work and what to set. A finding that *refuses* stops the
flight before arming (``offboard fly`` exits 6); a *warning* is said and the flight goes on.
``offboard fly --set-px4-params`` writes the refusals' values (PARAM_SET through MAVSDK), says
what it wrote and checks again. Nothing here is SITL-specific: the same check runs against a
lab's vehicles. The built-in plant (``sitl_plant``) answers with what a configured lab PX4 has.

What a mocap lab (no GPS) must set, and why (PX4 main 2026-03, measured in SITL; see
/work/shared/px4-sitl/FACTS.md):

=================  ==========  ==========================================================
parameter          set         why
=================  ==========  ==========================================================
EKF2_EV_CTRL       15          bits 0, 1, 3 (horizontal, vertical position, yaw) must be on,
                               or EKF2 ignores the mocap this app forwards: no local
                               position, no heading, no arming. Without bit 3 and with a
                               magnetometer PX4 arms but heads by magnetic north (measured:
                               92 deg against the mocap's 180), turning every attitude
                               setpoint by the room's angle. Refused without them (bit 2,
                               velocity, is harmless: the app sends no velocity).
EKF2_HGT_REF       3 (vision)  1 (GPS) or 2 (range) with neither: no height reference,
                               refused; 0 (baro) flies, but EKF2's height then follows the
                               barometer and drifts from the mocap's (warning).
COM_ARM_WO_GPS     1 or 2      0 denies arming without GPS: refused.
EKF2_GPS_CTRL      0           a GPS fused indoors fights the mocap (warning).
SYS_HAS_GPS        0           no GPS expected, none reported missing (warning).
SYS_HAS_MAG        0           with EKF2_MAG_TYPE 5: no magnetometer fused. Indoors steel and
EKF2_MAG_TYPE      5           motor currents bend the field; EV yaw (bit 3) is the heading
                               (warning if a magnetometer is on).
COM_OF_LOSS_T      0.2 .. 2 s  how long PX4 waits without setpoints before its offboard-loss
                               action: 0 disables it (refused); over 2 s a vehicle whose
                               ground station died flies on its last setpoint that long
                               (warning).
COM_OBL_RC_ACT     4 (Land)    the offboard-loss action. 3 (Return) and 0-2 (Position,
                               Altitude, Manual) need GPS or sticks a mocap lab lacks: PX4
                               falls back to Land after a detour (warning); 6/7 (terminate,
                               disarm) drop the vehicle (refused).
NAV_RCL_ACT        3 (Land)    with an RC or joystick configured (COM_RC_IN_MODE < 4), losing
                               it in flight takes the vehicle out of OFFBOARD unless
                               COM_RCL_EXCEPT has bit 2 (4); 2 (Return) needs GPS (warning).
EKF2_EV_DELAY      latency ms  the mocap's delay to PX4 (sim.mocap.latency_s plus half a
                               forwarding period); off by over 20 ms EKF2 fuses old poses
                               as new (warning).
MPC_THR_HOVER      hover       PX4's own modes (the Land failsafe) start from it; more than
                               0.05 off the mission's hover_thrust they sag or climb first
                               (warning).
THR_MDL_FAC        (read)      the thrust curve: :mod:`offboard.core.px4_thrust` maps the
                               app's thrust onto PX4's command with it.
=================  ==========  ==========================================================

A parameter the vehicle does not answer for (another PX4 version, a flaky link) is a
warning: check it by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Optional, Sequence

__all__ = ["PARAM_TYPES", "Finding", "MissionNeeds", "needs_of", "check_vehicle",
           "refusals", "fixes", "EXIT_PX4_REFUSED"]

EXIT_PX4_REFUSED = 6   # offboard fly: refused by the PX4 preflight check, nothing armed

# what the edge reads, with the type PX4 declares it with (MAVSDK's getters are typed)
PARAM_TYPES: dict[str, type] = {
    "EKF2_EV_CTRL": int, "EKF2_HGT_REF": int, "EKF2_GPS_CTRL": int, "SYS_HAS_GPS": int,
    "SYS_HAS_MAG": int, "EKF2_MAG_TYPE": int, "COM_ARM_WO_GPS": int, "COM_OF_LOSS_T": float,
    "COM_OBL_RC_ACT": int, "COM_RC_IN_MODE": int, "NAV_RCL_ACT": int, "COM_RCL_EXCEPT": int,
    "EKF2_EV_DELAY": float, "MPC_THR_HOVER": float, "THR_MDL_FAC": float,
}

EV_NEEDED_BITS = 0b1011          # horizontal position, vertical position, yaw
EV_SET = 15
HGT_VISION = 3
MAG_NONE = 5
OF_LOSS_MAX_S = 2.0
EV_DELAY_TOLERANCE_MS = 20.0
HOVER_TOLERANCE = 0.05
RC_DISABLED = 4                  # COM_RC_IN_MODE: stick input disabled
RCL_EXCEPT_OFFBOARD = 4          # COM_RCL_EXCEPT bit 2
_OBL_NAMES = {0: "Position", 1: "Altitude", 2: "Manual", 3: "Return", 4: "Land", 5: "Hold",
              6: "Terminate", 7: "Disarm"}


@dataclass(frozen=True)
class Finding:
    """One thing a vehicle's parameters get wrong. ``fix``: the value to set (None: no one
    value fixes it). ``refuse``: the flight cannot work; else a warning."""

    vehicle: str
    param: str
    value: Optional[float]
    refuse: bool
    text: str
    fix: Optional[float] = None

    def line(self) -> str:
        """"q1: EKF2_EV_CTRL=0: PX4 ignores the mocap this app forwards; set 15"."""
        value = "not read" if self.value is None else _fmt(self.value)
        sep = "=" if self.value is not None else " "
        tail = f"; set {_fmt(self.fix)}" if self.fix is not None else ""
        return f"{self.vehicle}: {self.param}{sep}{value}: {self.text}{tail}"


@dataclass(frozen=True)
class MissionNeeds:
    """What the mission expects of one vehicle's PX4."""

    hover_thrust: float          # the mission's vehicles[i].hover_thrust
    mocap_delay_ms: float        # mocap latency plus half a forwarding period, ms


def needs_of(mission, i: int) -> MissionNeeds:
    """MissionNeeds of vehicle `i` of a loaded mission."""
    delay_s = float(mission.sim.mocap.latency_s) + 0.5 / float(mission.mocap.rate_hz)
    return MissionNeeds(float(mission.vehicles[i].hover_thrust), 1e3 * delay_s)


def _fmt(v: float) -> str:
    return str(int(v)) if float(v) == int(v) else f"{v:g}"


def check_vehicle(name: str, params: Mapping[str, Optional[float]],
                  needs: MissionNeeds) -> list[Finding]:
    """Everything wrong with one vehicle's parameters (None = not read), refusals first."""
    out: list[Finding] = []
    p = {k: (None if v is None or not math.isfinite(float(v)) else float(v))
         for k, v in params.items()}

    def get(key: str) -> Optional[float]:
        v = p.get(key)
        if v is None:
            out.append(Finding(name, key, None, False, "the vehicle did not answer; check it "
                               "by hand (see offboard.flight.preflight)"))
        return v

    ev = get("EKF2_EV_CTRL")
    if ev is not None and int(ev) & EV_NEEDED_BITS != EV_NEEDED_BITS:
        what = ("PX4 ignores the mocap this app forwards" if int(ev) & 0b11 == 0 else
                "EKF2 fuses only part of the mocap (it needs horizontal and vertical position "
                "and yaw, bits 0, 1, 3): no local position or heading")
        out.append(Finding(name, "EKF2_EV_CTRL", ev, True, what, EV_SET))
    hgt = get("EKF2_HGT_REF")
    if hgt is not None and int(hgt) != HGT_VISION:
        if int(hgt) == 0:
            out.append(Finding(name, "EKF2_HGT_REF", hgt, False, "EKF2's height follows the "
                               "barometer and drifts from the mocap's", HGT_VISION))
        else:
            src = {1: "GPS", 2: "a range finder"}.get(int(hgt), "an unknown source")
            out.append(Finding(name, "EKF2_HGT_REF", hgt, True, f"EKF2 takes its height "
                               f"from {src}, which a mocap lab does not have", HGT_VISION))
    wo_gps = get("COM_ARM_WO_GPS")
    if wo_gps is not None and int(wo_gps) == 0:
        out.append(Finding(name, "COM_ARM_WO_GPS", wo_gps, True,
                           "PX4 denies arming without GPS", 1))
    loss = get("COM_OF_LOSS_T")
    if loss is not None:
        if loss <= 0:
            out.append(Finding(name, "COM_OF_LOSS_T", loss, True, "PX4's offboard-loss "
                               "failsafe never fires: a vehicle whose ground station died "
                               "flies on", 1.0))
        elif loss > OF_LOSS_MAX_S:
            out.append(Finding(name, "COM_OF_LOSS_T", loss, False, "a vehicle whose ground "
                               f"station died flies on its last setpoint for {loss:g} s", 1.0))
    obl = get("COM_OBL_RC_ACT")
    if obl is not None and int(obl) != 4:
        act = _OBL_NAMES.get(int(obl), f"action {int(obl)}")
        if int(obl) in (6, 7):
            out.append(Finding(name, "COM_OBL_RC_ACT", obl, True, f"on offboard loss PX4 "
                               f"cuts the motors ({act}): the vehicle and its load fall", 4))
        elif int(obl) != 5:
            out.append(Finding(name, "COM_OBL_RC_ACT", obl, False, f"on offboard loss PX4 "
                               f"tries {act}, which needs GPS or sticks, then lands", 4))
    _check_rc(name, get("COM_RC_IN_MODE"), get("NAV_RCL_ACT"), p.get("COM_RCL_EXCEPT"), out)
    for key, want, text in (("EKF2_GPS_CTRL", 0, "a GPS fused indoors fights the mocap"),
                            ("SYS_HAS_GPS", 0, "PX4 expects a GPS receiver")):
        v = get(key)
        if v is not None and int(v) != want:
            out.append(Finding(name, key, v, False, text, want))
    has_mag, mag_type = get("SYS_HAS_MAG"), get("EKF2_MAG_TYPE")
    if has_mag is not None and mag_type is not None and int(has_mag) > 0 \
            and int(mag_type) != MAG_NONE:
        out.append(Finding(name, "EKF2_MAG_TYPE", mag_type, False, "a magnetometer is fused "
                           "until EV yaw takes over; indoors it is bent by steel and motor "
                           "currents (set SYS_HAS_MAG 0 too)", MAG_NONE))
    delay = get("EKF2_EV_DELAY")
    if delay is not None and abs(delay - needs.mocap_delay_ms) > EV_DELAY_TOLERANCE_MS:
        out.append(Finding(name, "EKF2_EV_DELAY", delay, False, f"the mocap reaches PX4 "
                           f"about {needs.mocap_delay_ms:.0f} ms after capture: EKF2 fuses "
                           f"it {abs(delay - needs.mocap_delay_ms):.0f} ms off",
                           round(needs.mocap_delay_ms)))
    hover = get("MPC_THR_HOVER")
    if hover is not None and abs(hover - needs.hover_thrust) > HOVER_TOLERANCE:
        out.append(Finding(name, "MPC_THR_HOVER", hover, False, f"the mission's hover_thrust "
                           f"is {needs.hover_thrust:g}: PX4's own modes (its Land failsafe) "
                           f"start from the wrong thrust", round(needs.hover_thrust, 3)))
    get("THR_MDL_FAC")
    return sorted(out, key=lambda f: not f.refuse)


def _check_rc(name: str, rc_mode: Optional[float], rcl_act: Optional[float],
              rcl_except: Optional[float], out: list[Finding]) -> None:
    if rc_mode is None or rcl_act is None or int(rc_mode) == RC_DISABLED:
        return
    if rcl_except is not None and int(rcl_except) & RCL_EXCEPT_OFFBOARD:
        return
    if int(rcl_act) == 2:
        out.append(Finding(name, "NAV_RCL_ACT", rcl_act, False, "with sticks configured "
                           f"(COM_RC_IN_MODE={int(rc_mode)}), losing them in flight takes the "
                           "vehicle out of OFFBOARD to Return, which needs GPS (or set "
                           "COM_RCL_EXCEPT 4 to stay in OFFBOARD)", 3))


def refusals(findings: Iterable[Finding]) -> list[Finding]:
    return [f for f in findings if f.refuse]


def fixes(findings: Sequence[Finding]) -> dict[str, float]:
    """The values ``--set-px4-params`` writes: those of the refusals that have one."""
    return {f.param: f.fix for f in findings if f.refuse and f.fix is not None}
