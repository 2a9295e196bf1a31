"""The UDP ports a flight listens on, and one clear line when one is already taken (edge).

`offboard fly` listens on the mocap port (mission `mocap.host`/`mocap.port`), the control port
(`--ctl-port`), for every vehicle whose connection is `udpin://HOST:PORT` that MAVLink port,
and with a live view its TCP port (`live_port`). A port in use usually means another flight is running on this machine: its vehicles
must not be shared. MAVSDK binds its UDP ports with SO_REUSEADDR, so a second MAVSDK would
bind the same port without an error and take over the first flight's telemetry; a plain
bind (no SO_REUSEADDR) fails against it, so `probe()` is the check that finds it.

    busy = first_busy(flight_ports(mission, ctl_port))   # before anything is started
    if busy: print(busy, file=sys.stderr); exit 2
"""

from __future__ import annotations

import errno
import re
import socket
from dataclasses import dataclass
from typing import Iterable, Optional

_UDPIN = re.compile(r"^udpin://([^:/]*):([0-9]{1,5})$")


@dataclass(frozen=True)
class Port:
    host: str
    port: int
    what: str      # "the mocap stream", "vehicle quad1's MAVLink link", ...
    setting: str   # the mission field or flag that sets it
    proto: str = "udp"  # or "tcp"


class PortBusy(Exception):
    """A port the flight needs cannot be bound; str() is the one line to show."""

    def __init__(self, port: Port, exc: OSError, *, others: str = "another flight",
                 after: str = "; nothing armed"):
        self.port = port
        self.errno = exc.errno
        where = f"{port.proto} {port.host}:{port.port} ({port.what}; set by {port.setting})"
        if exc.errno == errno.EADDRINUSE:
            text = f"{where} is already in use: {others} may be running{after}"
        else:
            text = f"cannot listen on {where}: {exc.strerror or exc}{after}"
        super().__init__(text)


def mavlink_ports(vehicles) -> list[Port]:
    """The MAVLink ports the flight binds: one per `udpin://` connection."""
    out = []
    for i, v in enumerate(vehicles):
        m = _UDPIN.match(v.connection)
        if m:
            out.append(Port(m.group(1) or "0.0.0.0", int(m.group(2)),
                            f"vehicle {v.name}'s MAVLink link",
                            f"the mission field vehicles[{i}].connection"))
    return out


def mocap_port(mocap) -> Port:
    if mocap.source == "natnet":  # the data port (multicast) it joins the group on
        return Port(mocap.host, int(mocap.natnet.data_port), "the natnet mocap stream",
                    "the mission fields mocap.host, mocap.natnet.data_port")
    return Port(mocap.host, int(mocap.port), f"the {mocap.source} mocap stream",
                "the mission fields mocap.host, mocap.port")


def ctl_port(port: int) -> Port:
    return Port("127.0.0.1", int(port), "the control endpoint", "--ctl-port")


def live_port(host: str, port: int, setting: str = "--live") -> Port:
    return Port(host, int(port), "the live view (Foxglove WebSocket)", setting, "tcp")


def flight_ports(mission, ctl: int) -> list[Port]:
    """Every port `offboard fly` listens on, in the order it opens them. NatNet's are not
    probed: its command socket takes a free port, and the multicast data port is shared by
    every NatNet client on the machine (SO_REUSEADDR), so another one there is no conflict."""
    mocap = [] if mission.mocap.source == "natnet" else [mocap_port(mission.mocap)]
    return [*mocap, ctl_port(ctl), *mavlink_ports(mission.vehicles)]


def probe(port: Port, **message) -> Optional[PortBusy]:
    """Bind and release ``port``; the error if that fails. UDP without SO_REUSEADDR (see the
    module doc); TCP with it, so a connection of an earlier flight in TIME_WAIT is not taken
    for a listener. Port 0 (any free one) is never busy."""
    if port.port == 0:
        return None
    family = socket.AF_INET6 if ":" in port.host else socket.AF_INET
    kind = socket.SOCK_STREAM if port.proto == "tcp" else socket.SOCK_DGRAM
    with socket.socket(family, kind) as s:
        if port.proto == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((port.host, port.port))
        except OSError as exc:
            return PortBusy(port, exc, **message)
    return None


def first_busy(ports: Iterable[Port]) -> Optional[PortBusy]:
    for p in ports:
        busy = probe(p)
        if busy is not None:
            return busy
    return None
