"""The model's compiled step (sitl_plant/model_kernel.py) against its plain-Python step.

Two implementations of the same arithmetic: `Plant._step_n_python` (the real-time plant's) and
the Numba kernel (the lockstep sim's and the tuner's). They must agree bit for bit. Each
scenario exercises a branch of the step: a swinging load, two vehicles in steady wind plus
gusts, vehicles and load resting on the floor then taking off and landing again, a pinned
vehicle and an external force, impulses scheduled between control ticks, angular impulses,
and control ticks of 3 and 20 steps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import pytest

from sitl_plant import model_kernel
from sitl_plant.model import AttitudeTarget, Plant, PlantParams, WindParams
from sitl_plant.plant_setup import PlantSetup

SCENARIOS = ("hover1", "hover2gust", "ground2", "pinned3")


def _thrust(kind: str, tick: int) -> float:
    if kind == "ground2":  # up, down onto the floor, disarmed there
        return 0.6 if tick < 60 else 0.4 if tick < 300 else 0.0
    return 0.55 + 0.05 * math.sin(tick * 0.1)


def fly(kind: str, compiled: bool, ticks: int = 400) -> list[str]:
    """The plant's state after every control tick, as exact reprs."""
    if kind == "hover1":
        plant = Plant.hovering(PlantParams.paper(1), swing_deg=10, compiled=compiled)
    elif kind == "hover2gust":
        wind = WindParams(steady_m_s=(0.3, -0.1, 0.0), gust_m_s=0.5)
        plant = Plant.hovering(replace(PlantParams.paper(2), wind=wind), swing_deg=5,
                               compiled=compiled)
    elif kind == "ground2":
        plant = Plant.on_ground(PlantParams.paper(2), compiled=compiled)
    else:
        plant = Plant.hovering(PlantParams.paper(3), compiled=compiled)
        plant.pin_vehicle(1)
        plant.set_external_force(0, (0.1, 0.0, 0.05))
    assert plant.compiled == compiled
    imp = plant.impulse_for_swing(15)
    plant.schedule_impulse(0.2537, "load", (imp, 0.0, 0.0))
    plant.schedule_impulse(0.2537, 0, (0.0, 0.01, 0.0))
    plant.schedule_impulse(1.0004, "load", (0.0, imp, 0.0))
    out = []
    for tick in range(ticks):
        for i in range(plant.n_vehicles):
            a = 0.1 * math.sin(tick * 0.05 + i)
            plant.set_target(i, AttitudeTarget((math.cos(a / 2), math.sin(a / 2), 0.0, 0.0),
                                               _thrust(kind, tick)))
        if tick == 100:
            plant.apply_angular_impulse(0, (0.5, 0.0, 0.1))
        plant.step_n(20 if tick % 7 else 3)
        out.append(repr(dataclasses.astuple(plant.state())))
    return out


def test_the_kernel_is_compiled_and_the_lockstep_uses_it():
    assert hasattr(model_kernel.advance, "py_func"), "model_kernel.advance is not compiled"
    assert Plant(PlantParams.paper(1)).compiled  # Numba is a dependency: on by default


def test_the_real_time_plant_steps_in_plain_python():
    setup = PlantSetup(params=PlantParams.paper(1), vehicle_names=("q1",),
                       vehicle_mocap_names=("quad1",))
    assert not setup.build_plant().compiled


@pytest.mark.parametrize("kind", SCENARIOS)
def test_compiled_and_plain_python_steps_agree_bit_for_bit(kind):
    compiled, plain = fly(kind, True), fly(kind, False)
    assert len(compiled) == len(plain) == 400
    for tick, (a, b) in enumerate(zip(compiled, plain)):
        assert a == b, f"{kind}: the compiled and plain-Python steps differ at tick {tick}"


def test_the_scenarios_reach_their_branches():
    # the comparison above means something only if the flights do what they are meant to
    ground = Plant.on_ground(PlantParams.paper(2))
    lifted = landed = False
    for tick in range(400):
        for i in range(2):
            ground.set_target(i, AttitudeTarget((1.0, 0.0, 0.0, 0.0), _thrust("ground2", tick)))
        ground.step_n(20)
        s = ground.state()
        lifted |= not s.vehicles[0].on_ground and all(s.cable_taut)
        landed |= lifted and s.vehicles[0].on_ground and s.load_on_ground
    assert lifted and landed
    pinned = Plant.hovering(PlantParams.paper(3))
    pinned.pin_vehicle(1)
    before = pinned.state().vehicles[1].position_m
    pinned.step_n(500)
    assert pinned.state().vehicles[1].position_m == before
