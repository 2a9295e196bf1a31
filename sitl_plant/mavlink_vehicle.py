"""One vehicle's MAVLink 2 UDP endpoint, as PX4 SITL's offboard link (edge, thin).

PX4 SITL instance i binds a local port (14580 + i) and sends to 127.0.0.1:14540 + i, then
answers whoever talks to it. So does this: it sends everything to the configured remote and to
every address heard within `peer_timeout_s`, so `udpin://0.0.0.0:14540+i` (MAVSDK) and a
client that sends first (MAVProxy `udpout:`) both work, even at once. The MAVLink behaviour is
`mavlink_protocol.VehicleProtocol`; this file only moves datagrams.
"""

from __future__ import annotations

import logging
import math
import socket
from typing import Optional

from sitl_plant.mavlink_protocol import VehicleProtocol, VehicleStateLike

log = logging.getLogger(__name__)

_MAX_DATAGRAMS_PER_POLL = 256  # bound the work of one wake-up; the rest waits a tick


class VehicleEndpoint:
    """UDP socket of one vehicle.

    bind: local (host, port); port 0 picks a free one (see `local_address`).
    remote: where telemetry goes before and besides anyone talking to us.
    peer_timeout_s: a peer not heard for this long no longer gets telemetry, s.
    """

    def __init__(self, protocol: VehicleProtocol, bind: tuple[str, int],
                 remote: tuple[str, int], peer_timeout_s: float = 10.0):
        self.protocol = protocol
        # as an IP, so a peer that is the remote is recognised (and not sent to twice)
        self.remote = (socket.gethostbyname(remote[0]), int(remote[1]))
        self.peer_timeout_s = peer_timeout_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # no SO_REUSEADDR: with it a second plant on this port would share it silently
        try:
            self._sock.bind((bind[0], int(bind[1])))
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self._peers: dict[tuple[str, int], float] = {}  # address -> last heard, plant time
        self.silenced_until_s = -math.inf  # plant time: nothing goes out before it
        self.silenced_dropped = 0          # messages not sent while silenced
        self.send_errors = 0
        self.bytes_rx = 0
        self.bytes_tx = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def peers(self) -> list[tuple[str, int]]:
        return list(self._peers)

    def receive(self, t_s: float, state: Optional[VehicleStateLike]) -> int:
        """Read and handle every datagram waiting; replies go out at once. Returns the count."""
        n = 0
        proto = self.protocol
        while n < _MAX_DATAGRAMS_PER_POLL:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP errors surfacing on some systems
                log.debug("vehicle %d: recv error %s", proto.sysid, exc)
                break
            n += 1
            self.bytes_rx += len(data)
            out = []
            if addr not in self._peers:
                self._peers[addr] = t_s
                log.info("vehicle %d: new peer %s:%d", proto.sysid, addr[0], addr[1])
                out.extend(proto.new_peer(t_s, state))
            self._peers[addr] = t_s
            out.extend(proto.handle_datagram(t_s, data, state))
            if out:
                self.send(t_s, out)
        return n

    def silence(self, until_s: float) -> None:
        """Send nothing until plant time `until_s` (a dead radio towards the ground station;
        what arrives is still handled: setpoints, commands)."""
        self.silenced_until_s = float(until_s)

    def silenced(self, t_s: float) -> bool:
        return t_s < self.silenced_until_s

    def send(self, t_s: float, msgs: list) -> None:
        """Pack `msgs` and send each to the remote and to every live peer (none while
        silenced: they are counted and dropped)."""
        if not msgs:
            return
        if t_s < self.silenced_until_s:
            self.silenced_dropped += len(msgs)
            return
        dests = [self.remote]
        stale = []
        for addr, seen in self._peers.items():
            if t_s - seen > self.peer_timeout_s:
                stale.append(addr)
            elif addr != self.remote:
                dests.append(addr)
        for addr in stale:
            del self._peers[addr]
            log.info("vehicle %d: peer %s:%d gone quiet", self.protocol.sysid, addr[0], addr[1])
        sock = self._sock
        for msg in msgs:
            buf = self.protocol.pack(msg)
            for addr in dests:
                try:
                    sock.sendto(buf, addr)
                    self.bytes_tx += len(buf)
                except OSError:  # full buffer or unreachable: telemetry is best effort
                    self.send_errors += 1

    def close(self) -> None:
        self._sock.close()
