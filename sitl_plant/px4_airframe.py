"""The airframe PX4 SITL flies in `sitl-plant --px4`: PX4's none_iris (SYS_AUTOSTART 10016).

Pure numbers. The simulated body must be the one PX4's control allocation is configured for,
so this is PX4's own 10016 airframe, not the paper's 0.5 kg FPV250: its rotor geometry and
coefficients (`CA_ROTOR*` as `param show` reads them from that build, FACTS.md), the iris mass
(1.5 kg) and inertia, a 0.03 s motor lag, sized for each mission's vehicle
(`Airframe.for_vehicle`: its mass and hover thrust set the rotors' CT, which PX4 is told). PX4's shipped gains fly it (a 10 deg roll step:
10-90 % rise 352 ms, no overshoot); the plant sets faster roll/pitch gains
(`INNER_LOOP_PARAMS`: 184 ms, no overshoot, as the paper's inner loop; measured by
tests/test_px4_bridge.py, docs/px4-sitl.md).

Also here: the parameters the plant sets when it starts PX4 for a mocap-only flight (the lab's
PX4, configured), `MOCAP_ONLY_PARAMS`.

Frames: PX4's body FRD for the rotor table; `Airframe.wrench` returns the model's body FLU.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence


@dataclass(frozen=True)
class Rotor:
    """One rotor: position from the CG in body FRD (m), yaw moment coefficient KM (m; > 0
    counter-clockwise: moment about FRD z = +KM * thrust), thrust coefficient CT (N at u = 1).
    Thrust axis (0, 0, -1) FRD: straight up."""

    x_m: float
    y_m: float
    km_m: float
    ct_n: float


@dataclass(frozen=True)
class Airframe:
    """A multirotor PX4 is configured for. `rotors[i]` is motor output i (HIL_ACTUATOR_CONTROLS
    controls[i])."""

    name: str
    sys_autostart: int
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    motor_time_constant_s: float
    rotors: tuple[Rotor, ...]

    @property
    def max_thrust_n(self) -> float:
        return sum(r.ct_n for r in self.rotors)

    def hover_output(self, gravity_m_s2: float = 9.81) -> float:
        """Motor output (0..1, every rotor alike) that holds the bare vehicle: thrust is CT u^2,
        so sqrt(m g / sum CT), 0.752 for the iris (PX4's MPC_THR_HOVER 0.5 assumes linear)."""
        return (self.mass_kg * gravity_m_s2 / self.max_thrust_n) ** 0.5

    def for_vehicle(self, mass_kg: float, hover_output: float,
                    gravity_m_s2: float = 9.81) -> "Airframe":
        """This airframe's geometry and PX4 configuration, sized for a vehicle of `mass_kg` that
        hovers (bare) at motor output `hover_output`: each rotor's CT so that sum CT u_h^2 =
        m g, and the inertia scaled with CT, so that a motor output gives the same angular
        acceleration as on this airframe: PX4's rate and attitude gains, tuned for it, give
        the same attitude response (the 10 deg step of docs/px4-sitl.md) on any mission's
        vehicle. The mass is the mission's; what the mission does not declare (inertia, arm
        lengths) follows from PX4's configured airframe. ValueError for a hover output PX4
        could not fly (outside 0.2..0.9)."""
        if not 0.2 <= hover_output <= 0.9:
            raise ValueError(f"hover_thrust {hover_output:g}: --px4 sizes PX4's {self.name} "
                             f"rotors for it, and needs 0.2..0.9 (the motor output that holds "
                             f"the bare vehicle; the iris's own is "
                             f"{self.hover_output(gravity_m_s2):.3f})")
        if not mass_kg > 0.0:
            raise ValueError(f"mass {mass_kg:g} kg: must be above 0")
        ct = mass_kg * gravity_m_s2 / (len(self.rotors) * hover_output ** 2)
        k = ct / (self.max_thrust_n / len(self.rotors))
        return replace(self, mass_kg=float(mass_kg),
                       inertia_kg_m2=tuple(k * i for i in self.inertia_kg_m2),
                       rotors=tuple(replace(r, ct_n=ct) for r in self.rotors))

    def px4_params(self, gravity_m_s2: float = 9.81) -> dict:
        """What PX4 must be told of this airframe: each rotor's thrust coefficient
        (CA_ROTORi_CT) and the hover output (MPC_THR_HOVER: PX4's own modes, the Land
        failsafe among them, start from it)."""
        out = {f"CA_ROTOR{i}_CT": round(r.ct_n, 4) for i, r in enumerate(self.rotors)}
        out["MPC_THR_HOVER"] = round(self.hover_output(gravity_m_s2), 4)
        return out

    def wrench(self, outputs: Sequence[float]) -> tuple[float, tuple[float, float, float]]:
        """(collective thrust N, moment N m body FLU) of motor outputs u_i (clamped to 0..1).

        Rotor thrust CT u^2 along body up; its moment r x F plus the drag torque KM * thrust
        about the axis, summed in FRD (as PX4's ActuatorEffectivenessRotors models it), then
        FRD -> FLU (x, -y, -z)."""
        if len(outputs) < len(self.rotors):
            raise ValueError(f"{self.name}: {len(self.rotors)} motor outputs needed, got "
                             f"{len(outputs)}")
        thrust = mx = my = mz = 0.0
        for r, u in zip(self.rotors, outputs):
            u = 0.0 if not u > 0.0 else (1.0 if u > 1.0 else float(u))  # NaN -> 0
            f = r.ct_n * u * u
            thrust += f
            mx -= r.y_m * f  # r x (0, 0, -f)
            my += r.x_m * f
            mz += r.km_m * f
        return thrust, (mx, -my, -mz)


# PX4 10016 none_iris, FACTS.md "none_iris (10016) geometry and outputs" [measured].
NONE_IRIS = Airframe(
    name="none_iris", sys_autostart=10016, mass_kg=1.5,
    inertia_kg_m2=(0.0291, 0.0291, 0.0552), motor_time_constant_s=0.03,
    rotors=(Rotor(0.1515, 0.245, 0.05, 6.5),     # Motor 1, front right, CCW
            Rotor(-0.1515, -0.1875, 0.05, 6.5),  # Motor 2, rear left, CCW
            Rotor(0.1515, -0.245, -0.05, 6.5),   # Motor 3, front left, CW
            Rotor(-0.1515, 0.1875, -0.05, 6.5)))  # Motor 4, rear right, CW

# What `sitl-plant --px4` sets in every PX4 it starts (PX4_PARAM_* at boot, parameters wiped
# first): EKF2 on external vision only, no GPS, baro kept, magnetometer per `mag` (FACTS.md,
# "Parameters for a mocap-only flight").
MOCAP_ONLY_PARAMS = {
    "EKF2_EV_CTRL": 15,    # fuse vision horizontal + vertical position, velocity, yaw
    "EKF2_HGT_REF": 3,     # height reference: vision
    "EKF2_GPS_CTRL": 0,    # no GPS fusion
    "SYS_HAS_GPS": 0,      # no GPS expected by the arming checks
}
# PX4's roll/pitch loops made as fast as the paper's inner loop, which the project's outer-loop
# gains were designed against (sitl_plant.autopilot: a 10 deg step rises in ~0.2 s): the iris's
# own MC_ROLL_P 6.5 / MC_ROLLRATE_P 0.15 rise in 352 ms, and the swing control, tuned for the
# faster loop, then pumps the swing instead of damping it (fig07 through PX4: a 2 deg swing
# grew to 14 deg in 15 s). With these: 184 ms, no overshoot (both measured through PX4).
INNER_LOOP_PARAMS = {"MC_ROLL_P": 8.0, "MC_PITCH_P": 8.0,
                     "MC_ROLLRATE_P": 0.3, "MC_PITCHRATE_P": 0.3}
MAG_OFF_PARAMS = {"SYS_HAS_MAG": 0, "EKF2_MAG_TYPE": 5}  # none: yaw from the mocap only
MAG_ON_PARAMS = {"SYS_HAS_MAG": 1, "EKF2_MAG_TYPE": 0}


def px4_params(gps: bool, mag: bool, extra: dict | None = None) -> dict:
    """Parameters the plant sets at PX4's start: mocap-only unless `gps`, the magnetometer
    used or not, the paper-speed inner loop, then `extra` (the user's --px4-param) over
    them."""
    out = {} if gps else dict(MOCAP_ONLY_PARAMS)
    out.update(INNER_LOOP_PARAMS)
    out.update(MAG_ON_PARAMS if mag else MAG_OFF_PARAMS)
    out.update(extra or {})
    return out
