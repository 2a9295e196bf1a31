"""`offboard fly --sitl` with `mocap.source: natnet`, end to end (the app, MAVSDK and the plant's
Motive-like NatNet server in real time over loopback, free ports):

- the same one-vehicle mission (take-off, a poked hold with swing control on, land) flown with
  Vicon and with NatNet (Y-up, multicast; `sitl-plant --mission` streams what the mission's
  mocap.source says): both end landed, the hold's figures (from the plant's true state) agree;
- during the NatNet flight the plant's own stream socket sends malformed NatNet packets
  (truncated, an unknown message id, absurd counts) into the group: the app counts each as
  malformed, drops it, and the flight goes on to land normally;
- the NatNet flight's mocap status names the rigid bodies' ids from Motive's model
  definitions;
- the same mission with Motive's other settings (unicast, Z up) flies alike.
"""

from __future__ import annotations

import struct

import pytest

from fly_helpers import FlyRig, free_udp_ports
from suite_deps import need_module

need_module("mavsdk")

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(360)]

TASKS = """  - kind: takeoff
    height_m: 1.0
    duration_s: 4
  - kind: hold
    name: hold
    duration_s: 9
    swing_control: on
  - kind: land
    duration_s: 4
"""
POKE = "    - {at_s: 5.5, body: load, swing_deg: 12, direction_deg: 0}\n"
BAD = [
    struct.pack("<HH", 7, 20) + b"\0" * 10,                                # truncated
    struct.pack("<HH", 77, 4) + b"\0" * 4,                                 # unknown id
    struct.pack("<HH", 7, 40) + struct.pack("<i", 5) + struct.pack("<ii", 0, 0) * 2
    + struct.pack("<ii", 10**6, 0) + b"\0" * 4,                            # absurd count
]


def figure(text: str) -> None:
    print(f"FIGURE {text}")


def _natnet(rig: FlyRig, multicast: bool = True, up_axis: str = "y") -> None:
    """Turn the rig's mission into a NatNet one (Motive's defaults: Y up, multicast)."""
    text = rig.mission_path.read_text()
    assert "  source: vicon\n" in text
    rig.mission_path.write_text(text.replace("  source: vicon\n", (
        f"  source: natnet\n  up_axis: {up_axis}\n  natnet:\n"
        f"    command_port: {free_udp_ports(1)}\n    data_port: {free_udp_ports(1)}\n"
        f"    multicast: {'true' if multicast else 'false'}\n")))


def _hold(rig: FlyRig) -> dict:
    """The hold's figures from the plant's true state at the app's ticks."""
    from offboard.analysis.logtrace import load_log
    from offboard.analysis.report import build_report

    rig.stop_plant()  # its truth log whole (fly_helpers.FlyRig.stop_plant)
    c = load_log(str(rig.log_path), truth_path=str(rig.truth_path))
    assert c.source == "truth"
    rep = build_report("e2e", ["q1"], c.trace, c.events, c.disturbances, [], c.t_end_s,
                       c.t_end_s)
    seg = {s["name"]: s for s in rep["segments"]}["hold"]
    return {"settle_s": seg["swing_settle_s"], "rms_m": seg["load_rms_error_m"],
            "max_m": seg["load_max_error_m"], "swing_deg": seg["max_swing_deg"]}


def test_natnet_flight_flies_like_vicon_and_drops_malformed_packets(tmp_path):
    with FlyRig(tmp_path / "vicon", 1, TASKS, disturbances=POKE, name="vicon") as rig:
        rig.start_plant().start_fly()
        code = rig.wait_exit(90)
        assert code == 0, rig.tail()
        v = _hold(rig)

    with FlyRig(tmp_path / "natnet", 1, TASKS, disturbances=POKE, name="natnet") as rig:
        _natnet(rig)
        rig.start_plant()
        assert rig.plant_addresses["natnet"]["multicast"]
        rig.start_fly()
        rig.wait_mission_time(2.0)  # climbing with the load
        before = rig.app({"cmd": "status"})["mocap"]
        reply = rig.plant({"cmd": "inject_mocap", "hex": [b.hex() for b in BAD]})
        assert reply["ok"] and reply["sent"] == len(BAD), reply
        rig.wait_mission_time(12.0)
        after = rig.app({"cmd": "status"})["mocap"]
        code = rig.wait_exit(90)
        assert code == 0, rig.tail()
        n = _hold(rig)
        out = rig.fly_err.read_text() + rig.fly_out.read_text()

    assert after["source"] == "natnet" and after["state"] == "pinned", after
    assert after["rigid_body_ids"] == {"quad1": 1, "load": 2}
    assert after["malformed"] - before["malformed"] == len(BAD), (before, after)
    assert after["used"] > before["used"] + 400  # 10 s at 50 Hz after the junk, with margin
    assert "malformed NatNet frame" in out
    figure(f"hold, Vicon / NatNet (Y-up, multicast): settle {v['settle_s']} / {n['settle_s']}"
           f" s, load RMS error {v['rms_m'] * 100:.2f} / {n['rms_m'] * 100:.2f} cm, max "
           f"{v['max_m'] * 100:.2f} / {n['max_m'] * 100:.2f} cm, peak swing "
           f"{v['swing_deg']:.2f} / {n['swing_deg']:.2f} deg; {len(BAD)} malformed NatNet "
           f"packets counted and dropped, {after['used']} frames used by t = 12 s")
    assert n["settle_s"] is not None and v["settle_s"] is not None
    assert abs(n["settle_s"] - v["settle_s"]) < 1.0, (v, n)
    assert abs(n["rms_m"] - v["rms_m"]) < 0.02, (v, n)
    assert abs(n["max_m"] - v["max_m"]) < 0.05, (v, n)
    assert abs(n["swing_deg"] - v["swing_deg"]) < 2.0, (v, n)

    # unicast, Z up: Motive's other settings
    with FlyRig(tmp_path / "unicast", 1, TASKS, disturbances=POKE, name="unicast") as rig:
        _natnet(rig, multicast=False, up_axis="z")
        rig.start_plant()
        assert not rig.plant_addresses["natnet"]["multicast"]
        rig.start_fly()
        rig.wait_mission_time(12.0)
        st = rig.app({"cmd": "status"})["mocap"]
        code = rig.wait_exit(90)
        assert code == 0, rig.tail()
        u = _hold(rig)
    assert st["rigid_body_ids"] == {"quad1": 1, "load": 2} and st["malformed"] == 0, st
    figure(f"hold, NatNet unicast Z-up: settle {u['settle_s']} s, load RMS error "
           f"{u['rms_m'] * 100:.2f} cm, max {u['max_m'] * 100:.2f} cm, peak swing "
           f"{u['swing_deg']:.2f} deg, {st['used']} frames used by t = 12 s")
    assert u["settle_s"] is not None and abs(u["settle_s"] - v["settle_s"]) < 1.0, (v, u)
    assert abs(u["rms_m"] - v["rms_m"]) < 0.02, (v, u)
    assert abs(u["swing_deg"] - v["swing_deg"]) < 2.0, (v, u)
