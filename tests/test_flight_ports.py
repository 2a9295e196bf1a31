"""The ports a flight listens on (real sockets on loopback) and the live view's mocap line."""

from __future__ import annotations

import io
import socket
import time
from types import SimpleNamespace

from offboard.flight.ports import first_busy, flight_ports, live_port, mavlink_ports, probe
from offboard.flight.status_view import HEADER, StatusView, VehicleRow, format_rows
from test_plant_e2e_helpers import free_udp_ports


def _mission(mocap_port: int, *urls: str):
    vehicles = [SimpleNamespace(name=f"q{i + 1}", connection=u) for i, u in enumerate(urls)]
    mocap = SimpleNamespace(host="127.0.0.1", port=mocap_port, source="vicon")
    return SimpleNamespace(vehicles=vehicles, mocap=mocap)


def test_a_plain_holder_and_a_mavsdk_like_holder_are_both_found():
    base = free_udp_ports(3)
    m = _mission(base, f"udpin://127.0.0.1:{base + 1}", "udpout://127.0.0.1:9",
                 f"udpin://:{base + 2}")
    ports = flight_ports(m, ctl=0)
    assert [(p.host, p.port) for p in ports] == [("127.0.0.1", base), ("127.0.0.1", 0),
                                                 ("127.0.0.1", base + 1),
                                                 ("0.0.0.0", base + 2)]
    assert first_busy(ports) is None  # port 0 (any free one) is never busy
    # MAVSDK binds with SO_REUSEADDR: a second MAVSDK would share the port silently, the
    # probe (no SO_REUSEADDR) is refused
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    holder.bind(("127.0.0.1", base + 1))
    try:
        busy = first_busy(ports)
    finally:
        holder.close()
    assert busy is not None and busy.port.port == base + 1
    text = str(busy)
    assert f"udp 127.0.0.1:{base + 1}" in text and "vehicles[0].connection" in text
    assert "already in use: another flight may be running; nothing armed" in text
    assert len(mavlink_ports(m.vehicles)) == 2  # udpout binds no fixed port


def test_the_mocap_port_names_its_mission_fields():
    base = free_udp_ports(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", base))
        busy = probe(flight_ports(_mission(base), ctl=0)[0])
    assert "vicon mocap stream" in str(busy) and "mocap.host, mocap.port" in str(busy)
    assert probe(flight_ports(_mission(base), ctl=0)[0]) is None  # free again


def test_a_tcp_listener_is_found_a_closed_connection_is_not():
    base = free_udp_ports(1)
    port = live_port("127.0.0.1", base)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as srv:
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as tokio's listeners do
        srv.bind(("127.0.0.1", base))
        srv.listen()
        busy = probe(port)
        assert busy is not None and str(busy).startswith(f"tcp 127.0.0.1:{base} (the live")
        assert "--live" in str(busy)
        c = socket.create_connection(("127.0.0.1", base))
        a, _ = srv.accept()
        a.close()  # the server side closes first: its end stays in TIME_WAIT
        time.sleep(0.05)
        c.close()
        time.sleep(0.05)
    assert probe(port) is None


def _row():
    return VehicleRow(name="q1", link="ok", mode="OFFBOARD", armed=True,
                      position_m=(0.0, 0.0, 1.0), swing_deg=1.0, swing_on=True,
                      mocap_age_s=0.004, loop_hz=50.0, jitter_p99_ms=0.3)


def test_the_live_view_shows_the_mocap_line_in_both_forms():
    mline = "mocap: sender 127.0.0.1:40000 pinned; 7 datagram(s) from other senders dropped"
    lines = format_rows([_row()], "t=   1.0s  task hold", mline)
    assert lines[:3] == ["t=   1.0s  task hold", mline, HEADER] and len(lines) == 4
    assert format_rows([_row()], "task")[1] == HEADER  # no mocap line: as before
    out = io.StringIO()
    StatusView(interactive=False, stream=out).render([_row()], "t=   1.0s  task hold", mline)
    text = out.getvalue()
    assert text.startswith("t=   1.0s  task hold | mocap: sender 127.0.0.1:40000 pinned;")
    assert "vehicle" not in text and "q1 ok OFFBOARD" in text
