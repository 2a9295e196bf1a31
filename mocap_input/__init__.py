"""Mocap input: Vicon UDP Object Stream and OptiTrack NatNet codecs (pure, `vicon`, `natnet`),
their asyncio receivers (edge: `ViconReceiver`, `NatNetReceiver`), the estimator (pure), the
sender pin that decides whose frames are used (pure, shared by every mocap receiver).

    from mocap_input import MocapEstimator, SenderPin, ViconReceiver
    est = MocapEstimator(["quad1", "load"])
    pin = SenderPin(est.body_names)      # the first sender of these bodies; others dropped
    rx = ViconReceiver(bodies=est.body_names, on_frame=est.add_frame, clock=time.monotonic,
                       sender_pin=pin)
    await rx.start(port=51001)
    ...
    e = est.estimate("quad1", time.monotonic())          # position_m, velocity_m_s, stale ...
    rho_m, rho_rate_m_s = est.relative("quad1", "load", time.monotonic())

    rx = NatNetReceiver(est.body_names, est.add_frame, server_host="10.0.0.5", up_axis="y",
                        sender_pin=pin)   # Motive: handshake on 1510, multicast on 1511
    await rx.start()

World frame z up (ENU-like), body FLU, quaternions (w, x, y, z) body-to-world, SI units.
"""

from .estimator import BodyEstimate, MocapEstimator, StaleEstimateError
from .natnet import MalformedPacket
from .natnet_receiver import MocapFrame, MocapPose, NatNetCounters, NatNetReceiver
from .receiver import ReceiverCounters, ViconReceiver, resolve_sources
from .sender_pin import PinEvent, SenderPin, Verdict, format_sender, normalise_ip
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
    "MalformedPacket",
    "MocapFrame",
    "MocapPose",
    "NatNetCounters",
    "NatNetReceiver",
    "DEFAULT_PORT",
    "MAX_OBJECTS",
    "BodyEstimate",
    "BodyPose",
    "MalformedDatagram",
    "MocapEstimator",
    "PinEvent",
    "ReceiverCounters",
    "SenderPin",
    "StaleEstimateError",
    "ViconFrame",
    "Verdict",
    "ViconReceiver",
    "decode_frame",
    "encode_frame",
    "format_sender",
    "normalise_ip",
    "resolve_sources",
    "euler_xyz_to_quat_wxyz",
    "quat_wxyz_to_euler_xyz",
]
