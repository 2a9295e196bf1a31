"""The mission's `sim.truth` section: the rig as it really is, where it differs from the mission.

The simulators (`offboard sim` through `offboard.mission.plan.plant_params`, `sitl-plant
--mission` through `sitl_plant.plant_setup`) fly the truth; the ground station (the flight plan,
the controller, the mission checks) sees only the declared mission. A tuner perturbs the truth to
fly what the user does not know exactly; `offboard identify` writes its estimates under the same
names.
"""

from __future__ import annotations

from pydantic import Field

from offboard.mission.fields import CableLength, Number, _Model, _doc

__all__ = ["TruthVehicle", "TruthLoad", "Truth", "MIN_INNER_LOOP_DAMPING"]

# A sim.truth inner loop damped less than this (a fast attitude loop on slow motors) is rejected.
MIN_INNER_LOOP_DAMPING = 0.1


class TruthVehicle(_Model):
    """What one vehicle really is, where it differs from its `vehicles[i]` entry (sim only)."""

    mass_kg: Number | None = Field(None, ge=0.05, le=20, **_doc(
        "True ready-to-fly mass without the load; omitted = vehicles[i].mass_kg."))
    hover_thrust: Number | None = Field(None, ge=0.05, le=0.95, **_doc(
        "True normalised hover thrust without the load (what MPC_THR_HOVER should be); "
        "omitted = vehicles[i].hover_thrust."))
    attitude_time_constant_s: Number | None = Field(None, ge=0.04, le=1.0, **_doc(
        "Time constant of the inner loop's closed-loop roll and pitch response to an attitude "
        "setpoint: that of the first-order response with the same area between a small step "
        "and the response (about the time to 63 % when it does not overshoot; a "
        "first-order-plus-delay fit gives it as time constant + delay). The plant's attitude "
        "P gain is 1 / this, which keeps the area whatever the rate loop and motor lag "
        "(sitl_plant.autopilot.attitude_p_for); omitted = 0.125 (P gain 8). Too fast for the "
        "motors (inner-loop damping below 0.1) is rejected.", range_="0.04 <= x <= 1"))
    motor_time_constant_s: Number | None = Field(None, ge=0.005, le=0.1, **_doc(
        "First-order lag of thrust and moments; omitted = 0.02."))


class TruthLoad(_Model):
    """What the load and cables really are, where they differ from `load` (sim only)."""

    mass_kg: Number | None = Field(None, gt=0, le=20, **_doc(
        "True load mass; omitted = load.mass_kg."))
    cable_lengths_m: tuple[CableLength, ...] | None = Field(
        None, min_length=1, max_length=8, **_doc(
            "True cable length per vehicle, in the order of vehicles (one entry each); "
            "omitted = load.cable_lengths_m.", type_="list of numbers",
            range_="each 0.2 <= x <= 5"))
    drag_n_s2_m2: Number | None = Field(None, ge=0, le=1, **_doc(
        "Quadratic air-drag coefficient of the load, F = -k |v_air| v_air; omitted = the "
        "simulator's 0.006 (Cd A = 0.01 m^2)."))


class Truth(_Model):
    """The rig as it really is, where it differs from what the mission declares.

    Only the simulators (`offboard sim`, `sitl-plant --mission`) fly it; the ground station
    (flight plan, controller, checks) sees only the declared mission. Every field is optional.
    """

    vehicles: tuple[TruthVehicle, ...] = Field((), max_length=8, **_doc(
        "One entry per vehicle, in the order of vehicles (an empty mapping {} keeps a "
        "vehicle as declared); omitted = all as declared.", type_="list of mappings"))
    load: TruthLoad = Field(default_factory=TruthLoad, **_doc(
        "The true load and cables.", type_="mapping"))
