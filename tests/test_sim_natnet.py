"""The lockstep simulator with `mocap.source: natnet`: the simulated frames go through the NatNet
codec (float32 metres, Y- or Z-up, rigid body ids) instead of Vicon's, and the flight is the
same: a poke with swing control on settles as fast, the two vehicles share the load alike."""

from __future__ import annotations

import pytest

from offboard.analysis.report import build_report
from offboard.mission.loader import parse_mission
from offboard.mission.plan import flight_plan, plant_params
from offboard.mission.sim_setup import sim_config
from offboard.sim.lockstep import LockstepSim

_VEHICLE = """  - name: q{i}
    mocap_body: quad{i}
    connection: udpin://0.0.0.0:{port}
    mass_kg: 0.5
    hover_thrust: 0.5
"""


def _mission(n: int, mocap: str) -> str:
    vehicles = "".join(_VEHICLE.format(i=i + 1, port=14540 + i) for i in range(n))
    cables = ", ".join(["1.0"] * n)
    formation = "  formation_half_angle_deg: 30\n  formation_axis_deg: 0\n" if n > 1 else ""
    return f"""name: natnet-sim
vehicles:
{vehicles}load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [{cables}]
{formation}mocap:
{mocap}tasks:
  - kind: hold
    name: hold
    position_m: [0, 0, 1.0]
    duration_s: 6
    swing_control: on
  - kind: land
    duration_s: 4
    swing_control: on
sim:
  seed: 11
  start: hovering
  start_position_m: [0, 0, 1.0]
  mocap:
    noise_m: 0.001
  disturbances:
    - {{at_s: 1.0, body: load, swing_deg: 15, direction_deg: {0 if n == 1 else 90}}}
"""


SOURCES = {"vicon": "  source: vicon\n",
           "natnet-y": "  source: natnet\n",
           "natnet-z": "  source: natnet\n  up_axis: z\n"}


def _fly(n: int, source: str) -> dict:
    m = parse_mission(_mission(n, SOURCES[source]), "natnet-sim.yaml")
    cfg = sim_config(m)
    assert cfg.mocap_source == ("vicon" if source == "vicon" else "natnet")
    r = LockstepSim(flight_plan(m), plant_params(m), cfg).run()
    rep = build_report(m.name, m.vehicle_names, r.trace, r.events, r.disturbances, r.failures,
                       r.sim_time_s, r.wall_time_s)
    assert rep["ok"], rep["failures"]
    return rep


@pytest.mark.parametrize("n", [1, 2])
def test_natnet_flies_like_vicon(n):
    reps = {s: _fly(n, s) for s in SOURCES}
    pokes = {s: r["disturbances"][0] for s, r in reps.items()}
    seg = {s: next(x for x in r["segments"] if x["name"] == "hold") for s, r in reps.items()}
    print({s: (round(p["peak_swing_deg"], 2), p["settle_s"], seg[s]["tension_share"])
           for s, p in pokes.items()})
    v = pokes["vicon"]
    assert v["settle_s"] is not None and v["settle_s"] < 2.5
    for s in ("natnet-y", "natnet-z"):
        assert pokes[s]["settle_s"] == pytest.approx(v["settle_s"], abs=0.1)
        assert pokes[s]["peak_swing_deg"] == pytest.approx(v["peak_swing_deg"], abs=0.2)
        assert seg[s]["load_rms_error_m"] == pytest.approx(seg["vicon"]["load_rms_error_m"],
                                                           abs=0.002)
        assert seg[s]["tension_share"] == pytest.approx(seg["vicon"]["tension_share"], abs=0.01)
    # Y-up and Z-up streams are the same motion once mapped: the same flight to float32
    assert pokes["natnet-y"]["settle_s"] == pytest.approx(pokes["natnet-z"]["settle_s"],
                                                          abs=0.02)
