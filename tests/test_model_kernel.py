"""The model's compiled step loop (sitl_plant/model_kernel.py) against the same code interpreted.

Compiled and interpreted runs of the kernel must agree bit for bit: the same IEEE arithmetic in
the same order. Each scenario exercises a branch of the step: a swinging load, two vehicles in
steady wind plus gusts, vehicles and load resting on the floor then taking off and landing
again, a pinned vehicle and an external force, impulses scheduled between control ticks,
angular impulses, and control ticks of 3 and 20 steps. (When the kernel replaced the
pure-Python step, these scenarios were also run against the old model: identical.)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from sitl_plant import model_kernel
from sitl_plant.model import AttitudeTarget, Plant, PlantParams, WindParams

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("hover1", "hover2gust", "ground2", "pinned3")


def fly(kind: str, ticks: int = 400) -> list[str]:
    """The plant's state after every control tick, as exact reprs."""
    if kind == "hover1":
        plant = Plant.hovering(PlantParams.paper(1), swing_deg=10)
    elif kind == "hover2gust":
        wind = WindParams(steady_m_s=(0.3, -0.1, 0.0), gust_m_s=0.5)
        plant = Plant.hovering(replace(PlantParams.paper(2), wind=wind), swing_deg=5)
    elif kind == "ground2":
        plant = Plant.on_ground(PlantParams.paper(2))
    else:
        plant = Plant.hovering(PlantParams.paper(3))
        plant.pin_vehicle(1)
        plant.set_external_force(0, (0.1, 0.0, 0.05))
    imp = plant.impulse_for_swing(15)
    plant.schedule_impulse(0.2537, "load", (imp, 0.0, 0.0))
    plant.schedule_impulse(0.2537, 0, (0.0, 0.01, 0.0))
    plant.schedule_impulse(1.0004, "load", (0.0, imp, 0.0))
    out = []
    for tick in range(ticks):
        if kind == "ground2":  # up, down, disarmed on the floor
            thrust = 0.6 if tick < 60 else 0.4 if tick < 300 else 0.0
        else:
            thrust = 0.55 + 0.05 * math.sin(tick * 0.1)
        for i in range(plant.n_vehicles):
            a = 0.1 * math.sin(tick * 0.05 + i)
            plant.set_target(i, AttitudeTarget((math.cos(a / 2), math.sin(a / 2), 0.0, 0.0),
                                               thrust))
        if tick == 100:
            plant.apply_angular_impulse(0, (0.5, 0.0, 0.1))
        plant.step_n(20 if tick % 7 else 3)
        out.append(repr(dataclasses.astuple(plant.state())))
    return out


def test_the_kernel_is_compiled():
    # numba is a dependency: the interpreted fallback is for debugging (COOP_LOAD_NO_JIT=1)
    assert hasattr(model_kernel.advance, "py_func"), "model_kernel.advance is not compiled"


@pytest.mark.slow
def test_compiled_and_interpreted_kernels_agree_bit_for_bit():
    code = ("import json, sys; sys.path.insert(0, 'tests'); import test_model_kernel as t; "
            "from sitl_plant import model_kernel as k; assert not hasattr(k.advance, 'py_func'); "
            f"print(json.dumps({{s: t.fly(s, 240) for s in {SCENARIOS!r}}}))")
    env = dict(os.environ, COOP_LOAD_NO_JIT="1")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=240, check=True)
    interpreted = json.loads(done.stdout)
    for kind in SCENARIOS:
        compiled = fly(kind, 240)
        assert len(compiled) == len(interpreted[kind]) == 240
        for tick, (a, b) in enumerate(zip(compiled, interpreted[kind])):
            assert a == b, f"{kind}: compiled and interpreted differ at tick {tick}"


def test_the_scenarios_reach_their_branches():
    # the comparison above means something only if the flights do what they are meant to
    ground = Plant.on_ground(PlantParams.paper(2))
    lifted = landed = False
    for tick in range(400):
        thrust = 0.6 if tick < 60 else 0.4 if tick < 300 else 0.0
        for i in range(2):
            ground.set_target(i, AttitudeTarget((1.0, 0.0, 0.0, 0.0), thrust))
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
