"""The flight's mocap receiver, picked by the mission's `mocap.source` (edge).

    rx = mocap_receiver(mission, bodies, on_frame, clock)   # ViconReceiver or NatNetReceiver
    where = await start_mocap(rx, mission)                   # "udp 51001" / "NatNet ..."

Both hand on frames the estimator's ``add_frame`` takes, and count what they drop in
``rx.counters``; `mocap.allowed_sources` applies to either.
"""

from __future__ import annotations

from typing import Callable, Sequence

from mocap_input.natnet_receiver import NatNetReceiver
from mocap_input.receiver import ViconReceiver


def mocap_receiver(mission, bodies: Sequence[str], on_frame: Callable, clock: Callable[[], float],
                   sender_pin=None):
    """A receiver for ``mission.mocap`` (not started)."""
    m = mission.mocap
    allowed = m.allowed_sources or None
    if m.source == "natnet":
        n = m.natnet
        return NatNetReceiver(list(bodies), on_frame, clock=clock, allowed_sources=allowed,
                              sender_pin=sender_pin, server_host=n.server,
                              command_port=n.command_port, data_port=n.data_port,
                              multicast_group=n.multicast_group if n.multicast else None,
                              local_interface=m.host, up_axis=m.stream_up_axis)
    return ViconReceiver(list(bodies), on_frame, clock=clock, allowed_sources=allowed,
                         sender_pin=sender_pin)


async def start_mocap(receiver, mission) -> str:
    """Start ``receiver``; returns where it listens, for the flight's events."""
    m = mission.mocap
    if isinstance(receiver, NatNetReceiver):
        await receiver.start()
        n = m.natnet
        data = (f"multicast {n.multicast_group}:{n.data_port}" if n.multicast
                else "unicast")
        return f"NatNet from {n.server}:{n.command_port} ({data}, {m.stream_up_axis.upper()} up)"
    await receiver.start(m.host, m.port)
    return f"udp {m.port}"


def mocap_missing_hint(receiver, mission) -> str:
    """Why the bodies may be missing, for the 'mocap does not see' failure."""
    if isinstance(receiver, NatNetReceiver):
        if receiver.server_info is None:
            return (f"no answer from the NatNet server {mission.mocap.natnet.server}:"
                    f"{mission.mocap.natnet.command_port}")
        if receiver.missing_bodies:
            return ("Motive has no rigid body named " + ", ".join(receiver.missing_bodies))
        return f"NatNet {receiver.counters.delivered} frames delivered"
    return f"port {mission.mocap.port}"
