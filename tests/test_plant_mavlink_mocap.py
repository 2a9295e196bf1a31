"""The plant's simulated Vicon stream (pure): rate, names, units, noise, latency, drops, occlusion."""

from __future__ import annotations

import math
import statistics

import pytest

from mocap_input.vicon import decode_frame, euler_xyz_to_quat_wxyz
from offboard.core.frames import euler_zyx_to_quat
from sitl_plant.mocap_stream import MocapConfig, MocapStreamer, Occlusion
from sitl_plant.model import Plant, PlantParams

pytestmark = pytest.mark.timeout(60)


def _state(n=2):
    return Plant.hovering(PlantParams.paper(n), load_position_m=(0.3, -0.2, 1.0)).state()


def _run(streamer, state, t1, dt=0.002):
    out = []
    k = 0
    while k * dt <= t1 + 1e-9:
        for d in streamer.update(k * dt, state):
            out.append((k * dt, decode_frame(d)))
        k += 1
    return out


@pytest.mark.parametrize("rate", [50.0, 200.0])
def test_one_datagram_per_frame_at_the_rate_with_every_body(rate):
    s = _state(2)
    st = MocapStreamer(MocapConfig(rate_hz=rate), ["quad1", "quad2"], "payload")
    frames = _run(st, s, 2.0 - 1e-6)
    assert len(frames) == pytest.approx(2.0 * rate, abs=1)
    _, f = frames[0]
    assert set(f.bodies) == {"quad1", "quad2", "payload"}
    assert f.bodies["payload"].position_m == pytest.approx(s.load_position_m, abs=1e-9)
    assert f.bodies["quad2"].position_m == pytest.approx(s.vehicles[1].position_m, abs=1e-9)
    assert [fr.frame_number for _, fr in frames] == list(range(len(frames)))


def test_attitude_round_trips_through_vicon_euler_xyz():
    plant = Plant.hovering(PlantParams.paper(1), load_position_m=(0, 0, 1), yaw_rad=0.7)
    s = plant.state()
    st = MocapStreamer(MocapConfig(), ["quad1"])
    _, f = _run(st, s, 0.0)[0]
    q = euler_xyz_to_quat_wxyz(f.bodies["quad1"].euler_xyz_rad)
    assert q == pytest.approx(euler_zyx_to_quat(0.0, 0.0, 0.7), abs=1e-9)


def test_latency_delays_each_frame():
    s = _state(1)
    st = MocapStreamer(MocapConfig(rate_hz=50.0, latency_s=0.03), ["quad1"])
    frames = _run(st, s, 1.0)
    first_t, first = frames[0]
    assert first.frame_number == 0 and first_t == pytest.approx(0.03, abs=0.0021)


def test_dropped_frames_skip_frame_numbers():
    s = _state(1)
    st = MocapStreamer(MocapConfig(rate_hz=100.0, drop_probability=0.3, seed=4), ["quad1"])
    frames = _run(st, s, 10.0 - 1e-6)
    assert len(frames) == pytest.approx(700, abs=60)
    assert st.dropped + len(frames) == st.frames == 1000
    nums = [f.frame_number for _, f in frames]
    assert nums == sorted(nums) and nums[-1] >= 990


def test_noise_has_the_configured_deviation():
    s = _state(1)
    st = MocapStreamer(MocapConfig(rate_hz=200.0, noise_position_m=0.002,
                                   noise_angle_rad=0.01, seed=1), ["quad1"])
    frames = _run(st, s, 10.0)
    dx = [f.bodies["load"].position_m[0] - s.load_position_m[0] for _, f in frames]
    assert statistics.mean(dx) == pytest.approx(0.0, abs=3e-4)
    assert statistics.pstdev(dx) == pytest.approx(0.002, rel=0.1)
    ang = [f.bodies["quad1"].euler_xyz_rad[0] for _, f in frames]
    assert statistics.pstdev(ang) == pytest.approx(0.01, rel=0.1)


def test_occlusion_window_sends_the_all_zero_pose():
    s = _state(2)
    st = MocapStreamer(MocapConfig(occlusions=(Occlusion("quad2", 0.5, 1.0),)),
                       ["quad1", "quad2"])
    frames = _run(st, s, 1.5)
    hidden = [t for t, f in frames if not f.bodies["quad2"].visible]
    assert hidden and min(hidden) == pytest.approx(0.5, abs=0.021)
    assert max(hidden) < 1.0
    assert all(f.bodies["quad1"].visible and f.bodies["load"].visible for _, f in frames)


def test_a_seen_body_at_the_origin_is_not_sent_as_not_seen():
    s = Plant.on_ground(PlantParams.paper(1)).state()  # load exactly at (0, 0, 0)
    st = MocapStreamer(MocapConfig(), ["quad1"])
    _, f = _run(st, s, 0.0)[0]
    assert f.bodies["load"].visible and f.bodies["quad1"].visible
    assert math.dist(f.bodies["load"].position_m, (0, 0, 0)) < 1e-5


def test_bad_configuration_and_names_are_refused():
    with pytest.raises(ValueError):
        MocapConfig(rate_hz=0.0)
    with pytest.raises(ValueError):
        MocapConfig(drop_probability=1.5)
    with pytest.raises(ValueError):
        MocapStreamer(MocapConfig(), ["a", "load"], "load")
    with pytest.raises(ValueError):
        MocapStreamer(MocapConfig(), [f"q{i}" for i in range(13)])
