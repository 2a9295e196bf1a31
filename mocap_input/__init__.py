"""Mocap input: Vicon UDP Object Stream codec (pure), asyncio receiver (edge), estimator (pure).

    from mocap_input import ViconReceiver, MocapEstimator
    est = MocapEstimator(["quad1", "load"])
    rx = ViconReceiver(bodies=est.body_names, on_frame=est.add_frame, clock=time.monotonic)
    await rx.start(port=51001)
    ...
    e = est.estimate("quad1", time.monotonic())          # position_m, velocity_m_s, stale ...
    rho_m, rho_rate_m_s = est.relative("quad1", "load", time.monotonic())

World frame z up (ENU-like), body FLU, quaternions (w, x, y, z) body-to-world, SI units.
"""

from .estimator import BodyEstimate, MocapEstimator, StaleEstimateError
from .receiver import ReceiverCounters, ViconReceiver
from .vicon import (
    DEFAULT_PORT,
    MAX_OBJECTS,
    BodyPose,
    MalformedDatagram,
    ViconFrame,
    decode_frame,
    encode_frame,
    euler_xyz_to_quat_wxyz,
    quat_wxyz_to_euler_xyz,
)

__all__ = [
    "DEFAULT_PORT",
    "MAX_OBJECTS",
    "BodyEstimate",
    "BodyPose",
    "MalformedDatagram",
    "MocapEstimator",
    "ReceiverCounters",
    "StaleEstimateError",
    "ViconFrame",
    "ViconReceiver",
    "decode_frame",
    "encode_frame",
    "euler_xyz_to_quat_wxyz",
    "quat_wxyz_to_euler_xyz",
]
