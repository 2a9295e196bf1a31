"""offboard.core.frames: ENU/FLU <-> NED/FRD, checked against rotation matrices built from scratch."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core import frames as F

# T maps world ENU to world NED (N = y, E = x, D = -z); B maps body FLU to body FRD.
T_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
B_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

angle = st.floats(-math.pi, math.pi, allow_nan=False)
# Keep away from gimbal lock for Euler round trips (roll/yaw are not separable there).
pitch_ok = st.floats(-1.5, 1.5, allow_nan=False)
component = st.floats(-1.0, 1.0, allow_nan=False)
finite = st.floats(-1e6, 1e6, allow_nan=False)


def rot(q):
    return np.array(F.quat_to_rotation_matrix(q))


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def same_rotation(q1, q2, tol=1e-9):
    return np.allclose(rot(q1), rot(q2), atol=tol)


@st.composite
def unit_quats(draw):
    v = np.array([draw(component) for _ in range(4)])
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0, 0.0])
    return tuple(v / np.linalg.norm(v))


def sp(roll, pitch, yaw, thrust=0.5):
    # Duck-typed AttitudeSetpoint: frames must not depend on control's internals.
    return SimpleNamespace(roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw, thrust=thrust)


# --------------------------------------------------------------------------- vectors

def test_vector_known_cases():
    assert F.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert F.ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    # East in ENU is +E in NED; up is -D.
    assert F.enu_to_ned((1, 0, 0)) == (0.0, 1.0, 0.0)
    assert F.enu_to_ned((0, 0, 1)) == (0.0, 0.0, -1.0)
    assert F.enu_to_ned(np.array([0.0, 1.0, 0.0])) == (1.0, 0.0, 0.0)


@given(st.tuples(finite, finite, finite))
def test_vector_round_trip_and_matrix(v):
    assert F.ned_to_enu(F.enu_to_ned(v)) == pytest.approx(v)
    assert F.enu_to_ned(v) == pytest.approx(tuple(T_ENU_TO_NED @ np.array(v)))


# --------------------------------------------------------------------------- quaternions

@given(unit_quats())
def test_quat_mapping_matches_rotation_matrices(q_enu):
    """R_ned_frd must equal T R_enu_flu B^T for every attitude."""
    q_ned = F.quat_enu_flu_to_ned_frd(q_enu)
    assert np.linalg.norm(q_ned) == pytest.approx(1.0)
    expected = T_ENU_TO_NED @ rot(q_enu) @ B_FLU_TO_FRD.T
    assert np.allclose(rot(q_ned), expected, atol=1e-9)


@given(unit_quats())
def test_quat_round_trip(q):
    assert F.quat_ned_frd_to_enu_flu(F.quat_enu_flu_to_ned_frd(q)) == pytest.approx(q, abs=1e-12)
    assert F.quat_enu_flu_to_ned_frd(F.quat_ned_frd_to_enu_flu(q)) == pytest.approx(q, abs=1e-12)


def test_identity_enu_is_nose_east_in_ned():
    # Level, nose east (ENU identity) -> NED yaw +90 deg, roll = pitch = 0.
    q_ned = F.quat_enu_flu_to_ned_frd((1, 0, 0, 0))
    r, p, y = F.quat_to_euler_zyx(q_ned)
    assert (r, p, y) == pytest.approx((0.0, 0.0, math.pi / 2))


@given(angle, pitch_ok, angle)
def test_euler_quat_round_trip(roll, pitch, yaw):
    q = F.euler_zyx_to_quat(roll, pitch, yaw)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    r2, p2, y2 = F.quat_to_euler_zyx(q)
    # Compare as rotations, which is immune to the +-pi ambiguity of roll/yaw.
    assert same_rotation(F.euler_zyx_to_quat(r2, p2, y2), q, tol=1e-7)
    assert p2 == pytest.approx(pitch, abs=1e-7)
    assert math.cos(r2 - roll) == pytest.approx(1.0, abs=1e-9)
    assert math.cos(y2 - yaw) == pytest.approx(1.0, abs=1e-9)


@given(angle, pitch_ok, angle)
def test_euler_is_zyx(roll, pitch, yaw):
    expected = rz(yaw) @ ry(pitch) @ rx(roll)
    assert np.allclose(rot(F.euler_zyx_to_quat(roll, pitch, yaw)), expected, atol=1e-12)


@given(angle, pitch_ok, angle)
def test_euler_matches_pymavlink(roll, pitch, yaw):
    # Independent implementation of the MAVLink ZYX convention (what MAVSDK sends).
    from pymavlink.quaternion import Quaternion
    q_ref = tuple(Quaternion([roll, pitch, yaw]).q)
    assert same_rotation(F.euler_zyx_to_quat(roll, pitch, yaw), q_ref, tol=1e-9)


def test_quat_to_euler_near_gimbal_lock_is_finite():
    q = F.euler_zyx_to_quat(0.3, math.pi / 2, 0.2)
    r, p, y = F.quat_to_euler_zyx(q)
    assert all(math.isfinite(a) for a in (r, p, y))
    assert p == pytest.approx(math.pi / 2, abs=1e-6)
    assert same_rotation(F.euler_zyx_to_quat(r, p, y), q, tol=1e-6)


def test_bad_quaternion_raises():
    with pytest.raises(ValueError):
        F.quat_to_euler_zyx((0, 0, 0, 0))
    with pytest.raises(ValueError):
        F.quat_to_rotation_matrix((math.nan, 0, 0, 1))


def test_wrap_pi():
    assert F.wrap_pi(math.pi) == pytest.approx(math.pi)
    assert F.wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert F.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert F.wrap_pi(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


# --------------------------------------------------------------------------- Euler ENU <-> NED

@given(angle, pitch_ok, angle)
def test_euler_mapping_is_the_quaternion_mapping(roll, pitch, yaw):
    """Mapping the angles then building q must equal building q then mapping it."""
    q_enu = F.euler_zyx_to_quat(roll, pitch, yaw)
    q_ned_via_quat = F.quat_enu_flu_to_ned_frd(q_enu)
    q_ned_via_euler = F.euler_zyx_to_quat(*F.euler_enu_flu_to_ned_frd(roll, pitch, yaw))
    assert same_rotation(q_ned_via_quat, q_ned_via_euler)


@given(angle, pitch_ok, angle)
def test_euler_mapping_round_trip(roll, pitch, yaw):
    r2, p2, y2 = F.euler_ned_frd_to_enu_flu(*F.euler_enu_flu_to_ned_frd(roll, pitch, yaw))
    assert (r2, p2) == pytest.approx((roll, pitch))
    assert math.cos(y2 - yaw) == pytest.approx(1.0)
    assert -math.pi < F.euler_enu_flu_to_ned_frd(roll, pitch, yaw)[2] <= math.pi


def test_nose_north():
    # Nose north: yaw_enu = pi/2 <-> yaw_ned = 0; body x along world north in both frames.
    assert F.euler_enu_flu_to_ned_frd(0.0, 0.0, math.pi / 2) == pytest.approx((0.0, 0.0, 0.0))
    r = rot(F.euler_zyx_to_quat(0.0, 0.0, math.pi / 2))
    assert r[:, 0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)       # ENU: +y is north
    assert F.euler_enu_flu_to_ned_frd(0.0, 0.0, 0.0)[2] == pytest.approx(math.pi / 2)  # east
    assert F.euler_enu_flu_to_ned_frd(0.0, 0.0, math.pi)[2] == pytest.approx(-math.pi / 2)  # west


def test_positive_enu_pitch_is_nose_down():
    """Derivation: Ry(+p) turns body x (forward) to (cos p, 0, -sin p): nose down in FLU/ENU."""
    p = math.radians(10)
    r_enu = rot(F.euler_zyx_to_quat(0.0, p, math.pi / 2))  # nose north, pitched
    nose = r_enu[:, 0]
    assert nose[2] == pytest.approx(-math.sin(p))          # ENU z up: nose below horizon
    assert nose[1] == pytest.approx(math.cos(p))           # still pointing north
    # In NED/FRD the same attitude is pitch -10 deg; -pitch in FRD is also nose down (D > 0).
    r_ned_deg = F.to_mavsdk_attitude(sp(0.0, p, math.pi / 2))
    assert r_ned_deg[:3] == pytest.approx((0.0, -10.0, 0.0))
    q_ned = F.euler_zyx_to_quat(0.0, math.radians(r_ned_deg[1]), 0.0)
    assert rot(q_ned)[:, 0][2] == pytest.approx(math.sin(p))  # NED D component positive = down


def test_positive_roll_is_right_wing_down_in_both():
    a = math.radians(20)
    # FLU: right wing is -y_body. ENU z up: right wing down means its z < 0.
    r_enu = rot(F.euler_zyx_to_quat(a, 0.0, 0.0))
    right_enu = r_enu @ np.array([0.0, -1.0, 0.0])
    assert right_enu[2] == pytest.approx(-math.sin(a))
    roll_deg, pitch_deg, _, _ = F.to_mavsdk_attitude(sp(a, 0.0, 0.0))
    assert (roll_deg, pitch_deg) == pytest.approx((20.0, 0.0))
    # FRD: right wing is +y_body. NED: down is +D.
    r_ned = rot(F.euler_zyx_to_quat(math.radians(roll_deg), 0.0, math.radians(90.0)))
    assert (r_ned @ np.array([0.0, 1.0, 0.0]))[2] == pytest.approx(math.sin(a))


def test_thrust_direction_accelerate_east():
    """A setpoint tilted to accelerate east: body-up thrust must point east in ENU and E in NED.

    Nose north (yaw_enu = pi/2): east is to the right, so roll right (positive roll).
    """
    tilt = math.radians(15)
    s = sp(tilt, 0.0, math.pi / 2)
    thrust_enu = rot(F.euler_zyx_to_quat(s.roll_rad, s.pitch_rad, s.yaw_rad))[:, 2]  # body +z (up)
    assert thrust_enu[0] == pytest.approx(math.sin(tilt))   # east component
    assert abs(thrust_enu[1]) < 1e-12
    assert thrust_enu[2] == pytest.approx(math.cos(tilt))

    roll_deg, pitch_deg, yaw_deg, _ = F.to_mavsdk_attitude(s)
    q_ned = F.euler_zyx_to_quat(*(math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg)))
    thrust_ned = rot(q_ned) @ np.array([0.0, 0.0, -1.0])  # body up is -z in FRD
    assert thrust_ned == pytest.approx([0.0, math.sin(tilt), -math.cos(tilt)], abs=1e-12)
    # And the plant-side quaternion brings it back to the ENU direction.
    q_back = F.mavsdk_attitude_to_quat_enu_flu(roll_deg, pitch_deg, yaw_deg)
    assert rot(q_back)[:, 2] == pytest.approx(thrust_enu, abs=1e-12)

    # Same request with nose east (yaw_enu = 0): pitch nose down (positive ENU pitch).
    s2 = sp(0.0, tilt, 0.0)
    assert rot(F.euler_zyx_to_quat(0.0, tilt, 0.0))[:, 2][0] == pytest.approx(math.sin(tilt))
    assert F.to_mavsdk_attitude(s2)[:3] == pytest.approx((0.0, -15.0, 90.0))


@given(angle, st.floats(-1.4, 1.4), angle, st.floats(0.0, 1.0))
@settings(max_examples=200)
def test_mavsdk_round_trip(roll, pitch, yaw, thrust):
    """ENU setpoint -> MAVSDK degrees -> quaternion a plant builds == the ENU setpoint's q."""
    roll_deg, pitch_deg, yaw_deg, thr = F.to_mavsdk_attitude(sp(roll, pitch, yaw, thrust))
    assert thr == thrust
    assert -180.0 < yaw_deg <= 180.0
    q_plant = F.mavsdk_attitude_to_quat_enu_flu(roll_deg, pitch_deg, yaw_deg)
    assert q_plant[0] >= 0.0
    assert same_rotation(q_plant, F.euler_zyx_to_quat(roll, pitch, yaw))
    # And back to the same Euler angles.
    r2, p2, y2 = F.quat_to_euler_zyx(q_plant)
    assert p2 == pytest.approx(pitch, abs=1e-9)
    assert math.cos(r2 - roll) == pytest.approx(1.0)
    assert math.cos(y2 - yaw) == pytest.approx(1.0)


def test_mavsdk_edge_rejects_bad_values():
    for bad in (sp(math.nan, 0, 0), sp(0, 0, math.inf), sp(0, 0, 0, math.nan),
                sp(0, 0, 0, 1.5), sp(0, 0, 0, -0.1)):
        with pytest.raises(ValueError):
            F.to_mavsdk_attitude(bad)


def test_with_real_attitude_setpoint():
    from offboard.core.control import AttitudeSetpoint
    out = F.to_mavsdk_attitude(AttitudeSetpoint(0.0, 0.0, math.pi / 2, 0.5))
    assert out == pytest.approx((0.0, 0.0, 0.0, 0.5))


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
@pytest.mark.parametrize("roll,yaw", [(0.3, 0.2), (-1.0, 2.5), (0.0, -3.0)])
def test_gimbal_lock_both_signs(roll, pitch, yaw):
    q = F.euler_zyx_to_quat(roll, pitch, yaw)
    r, p, y = F.quat_to_euler_zyx(q)
    assert r == 0.0
    assert same_rotation(F.euler_zyx_to_quat(r, p, y), q, tol=1e-6)


def test_body_flu_frd_map_matches_the_quaternion_conversion():
    """A body rate about FLU x/y/z seen in FRD: the same physical rotation both ways."""
    from offboard.core.frames import body_flu_to_frd, body_frd_to_flu

    w = (0.3, -0.7, 1.1)
    assert body_flu_to_frd(w) == (0.3, 0.7, -1.1)
    assert body_frd_to_flu(body_flu_to_frd(w)) == w


# --------------------------------------------------------------------------- VISION_POSITION_ESTIMATE

def test_vision_pose_known_case():
    # 1 m east, 2 m north, 3 m up, nose north and 10 deg right wing down (ENU roll +10):
    # NED (2, 1, -3), yaw 0 (north), roll +10 deg.
    q = F.euler_zyx_to_quat(math.radians(10), 0.0, math.pi / 2)
    (n, e, d), (r, p, y) = F.vision_pose_ned_frd((1.0, 2.0, 3.0), q)
    assert (n, e, d) == (2.0, 1.0, -3.0)
    assert (r, p, y) == pytest.approx((math.radians(10), 0.0, 0.0), abs=1e-12)


def test_euler_near_gimbal_lock_keeps_the_rotation():
    """Pitch within 1e-12..0.1 rad of +-90 deg: the Euler angles rebuild the rotation to 1e-10.
    Roll was set to 0 from cos(pitch) < 1.4e-6, which put the rotation 1.2e-7 off (hypothesis
    found q = (0.7071, 0, 0.7071, 8.4e-8) in CI); asin for the pitch lost half its digits."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for d in np.logspace(-12, -1, 221):
        for sign in (-1.0, 1.0):
            r, y = rng.uniform(-math.pi, math.pi, 2)
            q = F.euler_zyx_to_quat(r, sign * (math.pi / 2 - d), y)
            back = rot(F.euler_zyx_to_quat(*F.quat_to_euler_zyx(q)))
            worst = max(worst, float(np.abs(back - rot(q)).max()))
    assert worst < 1e-10, worst
    q = (0.707106781186545, 0.0, 0.707106781186545, 8.429369705659068e-08)
    assert np.allclose(rot(F.euler_zyx_to_quat(*F.quat_to_euler_zyx(q))), rot(q), atol=1e-12)
    # at the lock itself roll is reported as 0
    assert F.quat_to_euler_zyx((math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0))[0] == 0.0


@given(st.tuples(finite, finite, finite), unit_quats())
def test_vision_pose_round_trip_and_matrix(p, q):
    ned, euler = F.vision_pose_ned_frd(p, q)
    # the Euler angles PX4 turns back into a rotation are the NED/FRD attitude T R B^T
    expected = T_ENU_TO_NED @ rot(q) @ B_FLU_TO_FRD.T
    assert np.allclose(rot(F.euler_zyx_to_quat(*euler)), expected, atol=1e-9)
    p2, q2 = F.vision_pose_enu_flu(ned, *euler)
    assert p2 == pytest.approx(p, abs=1e-9)
    assert same_rotation(q2, q)
