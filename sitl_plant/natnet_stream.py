"""What OptiTrack Motive would stream about the plant over NatNet (pure: no sockets, no clock).

A Motive-like server in two halves, both driven by the plant server's loop:

- `NatNetStreamer.update(t_s, plant_state)` returns the NAT_FRAMEOFDATA packets due at t_s
  (same noise, latency, dropout and occlusion options as the Vicon stream, `MocapConfig`),
  and `destinations(t_s)` where they go: the multicast group, or each unicast client;
- `NatNetStreamer.handle_command(t_s, data, addr)` answers the command port as Motive does:
  NAT_CONNECT -> NAT_SERVERINFO (and, in unicast, subscribes the sender), NAT_REQUEST_MODELDEF
  -> NAT_MODELDEF, NAT_KEEPALIVE keeps a unicast client subscribed (any command from it does),
  NAT_DISCONNECT ends it, NAT_ECHOREQUEST -> NAT_ECHORESPONSE, NAT_DISCOVERY -> NAT_SERVERINFO,
  NAT_REQUEST "FrameRate" -> float32, "AnalogSamplesPerMocapFrame" -> int32 0, "Bitstream"
  -> "Bitstream,X.Y.Z.W", anything else -> NAT_UNRECOGNIZED_REQUEST. Requests are read as
  real clients send them (natnetsdk: a size 0 and a trailing NUL).

Rigid bodies: vehicle i has id i + 1, the load n + 1, named by the mission's mocap names.
Poses are streamed in Motive's world (``up_axis`` "y", Motive's default, or "z"), metres and
(x, y, z, w) quaternions; an occluded body is sent with the tracking-valid flag clear and a
zero pose, as Motive does for a body it lost. `reassign_ids` renumbers the assets (as editing
them in Motive would) and raises the frames' "tracked models changed" flag.
Timing: Motive's frame timestamp is the capture's plant time; the high-resolution stamps run
at ``CLOCK_HZ`` (camera mid-exposure = capture, transmit = capture + latency), so Motive's
latency field says what the stream's latency is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from mocap_input import natnet as nn
from sitl_plant.mocap_stream import MocapConfig, MocapStreamer

CLOCK_HZ = 10_000_000  # high-resolution clock of the stamps (Windows QPC is 10 MHz)
_CHANGED_FRAMES = 3  # frames that carry the "tracked models changed" flag after a change


@dataclass(frozen=True)
class NatNetConfig(MocapConfig):
    """NatNet stream settings: `MocapConfig`'s (rate, noise, latency, dropout, occlusions,
    seed) and the server's.

    host, port: the data destination: the multicast group (239.255.42.99) and data port
        (1511); with ``multicast`` False, ``port`` is unused (frames go to each client).
    command_host, command_port: the command socket's bind address (127.0.0.1:1510).
    multicast: True (Motive's default) or unicast.
    multicast_interface: interface address the group is sent on (127.0.0.1: this machine).
    up_axis: "y" (Motive's default) or "z".
    protocol_version: NatNet version announced and spoken (4.1 = Motive 3.1; 3.0..4.x).
    unicast_timeout_s: a unicast client silent this long (no keep-alive) is dropped.
    """

    host: str = nn.DEFAULT_MULTICAST_GROUP
    port: int = nn.DEFAULT_DATA_PORT
    command_host: str = "127.0.0.1"
    command_port: int = nn.DEFAULT_COMMAND_PORT
    multicast: bool = True
    multicast_interface: str = "127.0.0.1"
    up_axis: str = "y"
    protocol_version: tuple[int, int, int, int] = nn.DEFAULT_PROTOCOL_VERSION
    unicast_timeout_s: float = 10.0

    def __post_init__(self):
        super().__post_init__()
        if self.up_axis not in nn.UP_AXES:
            raise ValueError(f"up_axis must be 'y' or 'z', got {self.up_axis!r}")
        nn.encode_frame(nn.NatNetFrame(0), self.protocol_version)  # version supported?
        if not self.unicast_timeout_s > 0:
            raise ValueError("unicast_timeout_s must be > 0")


class NatNetStreamer(MocapStreamer):
    """Frames of the true state as Motive would send them, and its command port."""

    def __init__(self, config: NatNetConfig, vehicle_names: Sequence[str],
                 load_name: str = "load"):
        super().__init__(config, vehicle_names, load_name)
        self.config: NatNetConfig = config
        names = list(vehicle_names) + [load_name]
        self.ids = {name: i + 1 for i, name in enumerate(names)}
        self._changed_left = 0
        self._clients: dict[tuple[str, int], float] = {}  # unicast client -> last heard
        self.info = nn.ServerInfo(
            "Motive", (3, 1, 0, 0), tuple(config.protocol_version), CLOCK_HZ,
            config.port, config.multicast,
            config.host if config.multicast else "0.0.0.0")
        self.commands = {"connect": 0, "modeldef": 0, "keepalive": 0, "disconnect": 0,
                         "other": 0, "malformed": 0}

    # ----------------------------------------------------------------- assets
    def model_definitions(self) -> nn.ModelDefinitions:
        return nn.ModelDefinitions(tuple(
            nn.RigidBodyDescription(name, rid) for name, rid in self.ids.items()))

    def reassign_ids(self, first_id: int) -> dict[str, int]:
        """Renumber the rigid bodies from ``first_id`` (as editing assets in Motive does);
        the next frames say the tracked models changed. Returns the new name -> id."""
        names = list(self.ids)
        self.ids = {name: first_id + i for i, name in enumerate(names)}
        self._changed_left = _CHANGED_FRAMES
        return dict(self.ids)

    # ----------------------------------------------------------------- command port
    def handle_command(self, t_s: float, data: bytes, addr: tuple) -> list[tuple[bytes, tuple]]:
        """Answer one command-port packet: [(reply, destination)] (possibly empty)."""
        try:
            msg = nn.decode_packet(data, self.config.protocol_version)
        except nn.MalformedPacket:
            self.commands["malformed"] += 1
            return []
        if not isinstance(msg, nn.Command):
            self.commands["other"] += 1
            return []
        addr = (str(addr[0]), int(addr[1]))
        if msg.message_id == nn.NAT_CONNECT:
            self.commands["connect"] += 1
            if not self.config.multicast:
                self._clients[addr] = t_s
            return [(nn.encode_server_info(self.info), addr)]
        if msg.message_id == nn.NAT_REQUEST_MODELDEF:
            self.commands["modeldef"] += 1
            return [(nn.encode_model_definitions(self.model_definitions(),
                                                 self.config.protocol_version), addr)]
        if msg.message_id == nn.NAT_DISCONNECT:
            self.commands["disconnect"] += 1
            self._clients.pop(addr, None)
            return []
        if addr in self._clients:  # a subscribed unicast client is alive while it talks
            self._clients[addr] = t_s
        if msg.message_id == nn.NAT_KEEPALIVE:
            self.commands["keepalive"] += 1
            return []
        if msg.message_id == nn.NAT_DISCOVERY:
            self.commands["connect"] += 1
            return [(nn.encode_server_info(self.info), addr)]
        if msg.message_id == nn.NAT_ECHOREQUEST and len(msg.payload) >= 8:
            self.commands["other"] += 1
            return [(nn.encode_echo_response(msg, max(0, int(round(t_s * CLOCK_HZ)))), addr)]
        self.commands["other"] += 1
        if msg.message_id == nn.NAT_REQUEST:
            reply = self._answer(msg.text)
            if reply is not None:
                return [(reply, addr)]
        return [(nn.encode_command(nn.NAT_UNRECOGNIZED_REQUEST), addr)]

    def _answer(self, request: str) -> bytes | None:
        """Motive's answer to a NAT_REQUEST it knows (the recorded session's formats)."""
        name = request.split(",", 1)[0].strip().lower()
        if name == "framerate":
            return nn.encode_response(float(self.config.rate_hz), "float32")
        if name == "analogsamplespermocapframe":
            return nn.encode_response(0, "int32")
        if name == "bitstream" and "," not in request:
            return nn.encode_response("Bitstream," + ".".join(
                map(str, self.config.protocol_version)))
        return None

    def destinations(self, t_s: float) -> list[tuple[str, int]]:
        """Where the frames go now: the group, or the unicast clients heard from lately."""
        cfg = self.config
        if cfg.multicast:
            return [(cfg.host, int(cfg.port))]
        for addr, last in list(self._clients.items()):
            if t_s - last > cfg.unicast_timeout_s:
                del self._clients[addr]
        return list(self._clients)

    # ----------------------------------------------------------------- frames
    def _capture(self, t_s: float, state) -> None:
        frame = self._frame
        self._frame = (self._frame + 1) & 0x7FFFFFFF
        self.frames += 1
        cfg = self.config
        if cfg.drop_probability > 0.0 and self._rng.random() < cfg.drop_probability:
            self.dropped += 1
            return
        hidden = {o.body for o in (*cfg.occlusions, *self._extra_occlusions) if o.active(t_s)}
        poses = [(name, veh.position_m, veh.q_wxyz)
                 for name, veh in zip(self.vehicle_names, state.vehicles)]
        poses.append((self.load_name, state.load_position_m, (1.0, 0.0, 0.0, 0.0)))
        bodies = []
        for name, p, q in poses:
            if name in hidden:
                self.occluded += 1
                bodies.append(nn.RigidBody(self.ids[name], (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                           False))
                continue
            p, q = self._noisy(p, q)
            ps, qs = nn.enu_to_stream(cfg.up_axis, p, q)
            bodies.append(nn.RigidBody(self.ids[name], ps, qs, True, cfg.noise_position_m))
        changed = self._changed_left > 0
        self._changed_left = max(0, self._changed_left - 1)
        stamp = int(round(t_s * CLOCK_HZ))
        lat = int(round(cfg.latency_s * CLOCK_HZ))
        try:
            data = nn.encode_frame(nn.NatNetFrame(
                frame, tuple(bodies), timestamp_s=t_s, stamp_camera_mid_exposure=stamp,
                stamp_data_received=stamp + lat // 2, stamp_transmit=stamp + lat,
                tracked_models_changed=changed), cfg.protocol_version)
        except ValueError:  # a non-finite state: send nothing rather than garbage
            self.dropped += 1
            return
        self._queue.append((t_s + cfg.latency_s, data))

    def _noisy(self, p, q):
        cfg = self.config
        px, py, pz = (float(c) for c in p)
        w, x, y, z = (float(c) for c in q)
        if cfg.noise_position_m > 0.0:
            g, s = self._rng.gauss, cfg.noise_position_m
            px, py, pz = px + g(0.0, s), py + g(0.0, s), pz + g(0.0, s)
        if cfg.noise_angle_rad > 0.0:
            # a small body-frame rotation with the given standard deviation per axis
            g, s = self._rng.gauss, cfg.noise_angle_rad
            rx, ry, rz = g(0.0, s), g(0.0, s), g(0.0, s)
            a = math.sqrt(rx * rx + ry * ry + rz * rz)
            if a > 0.0:
                k = math.sin(0.5 * a) / a
                dw, dx, dy, dz = math.cos(0.5 * a), rx * k, ry * k, rz * k
                w, x, y, z = (w * dw - x * dx - y * dy - z * dz,
                              w * dx + x * dw + y * dz - z * dy,
                              w * dy - x * dz + y * dw + z * dx,
                              w * dz + x * dy - y * dx + z * dw)
        return (px, py, pz), (w, x, y, z)

    def status(self) -> dict:
        return dict(super().status(), source="natnet", up_axis=self.config.up_axis,
                    protocol=".".join(map(str, self.config.protocol_version)),
                    multicast=self.config.multicast, clients=len(self._clients),
                    rigid_body_ids=dict(self.ids), commands=dict(self.commands))
