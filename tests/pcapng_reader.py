"""Minimal pcapng reader for the recorded NatNet sessions in tests/data (test helper).

Reads Section Header, Interface Description and Enhanced/Simple Packet blocks (little- or
big-endian sections), Ethernet (or Linux cooked) link types, IPv4 + UDP only; anything else is
skipped. Returns what was on the wire, no interpretation of the payloads.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

_SHB, _IDB, _EPB, _SPB = 0x0A0D0D0A, 1, 6, 3


@dataclass(frozen=True)
class UdpDatagram:
    t_s: float
    src: tuple[str, int]
    dst: tuple[str, int]
    payload: bytes


def _ip(raw: bytes) -> str:
    return ".".join(str(b) for b in raw)


def _udp(frame: bytes, linktype: int):
    if linktype == 1:  # Ethernet, possibly with one 802.1Q tag
        eth_type, off = struct.unpack_from(">H", frame, 12)[0], 14
        if eth_type == 0x8100:
            eth_type, off = struct.unpack_from(">H", frame, 16)[0], 18
    elif linktype == 113:  # Linux cooked capture
        eth_type, off = struct.unpack_from(">H", frame, 14)[0], 16
    else:
        return None
    if eth_type != 0x0800 or len(frame) < off + 20:
        return None
    ihl = (frame[off] & 0x0F) * 4
    total, = struct.unpack_from(">H", frame, off + 2)
    flags_frag, = struct.unpack_from(">H", frame, off + 6)
    if frame[off + 9] != 17 or flags_frag & 0x3FFF:  # UDP, not a fragment
        return None
    src, dst = _ip(frame[off + 12:off + 16]), _ip(frame[off + 16:off + 20])
    u = off + ihl
    sport, dport, ulen = struct.unpack_from(">HHH", frame, u)
    payload = frame[u + 8:min(u + ulen, off + total)]
    return (src, sport), (dst, dport), payload


def read_udp(path: str | Path) -> list[UdpDatagram]:
    """Every unfragmented IPv4 UDP datagram of a pcapng file, in capture order."""
    data = Path(path).read_bytes()
    out: list[UdpDatagram] = []
    off, endian = 0, "<"
    links: list[tuple[int, float]] = []  # (linktype, seconds per timestamp unit)
    while off + 12 <= len(data):
        btype, = struct.unpack_from("<I", data, off)
        if btype == _SHB:
            magic, = struct.unpack_from("<I", data, off + 8)
            endian = "<" if magic == 0x1A2B3C4D else ">"
            links = []
        btype, blen = struct.unpack_from(endian + "II", data, off)
        body = data[off + 8:off + blen - 4]
        if btype == _IDB:
            linktype, = struct.unpack_from(endian + "H", body, 0)
            resolution = 1e-6
            o = 8
            while o + 4 <= len(body):  # options: if_tsresol (9)
                code, olen = struct.unpack_from(endian + "HH", body, o)
                if code == 0:
                    break
                if code == 9:
                    v = body[o + 4]
                    resolution = 2.0 ** -(v & 0x7F) if v & 0x80 else 10.0 ** -v
                o += 4 + (olen + 3) // 4 * 4
            links.append((linktype, resolution))
        elif btype == _EPB:
            iface, hi, lo, caplen = struct.unpack_from(endian + "IIII", body, 0)
            linktype, res = links[iface]
            udp = _udp(body[20:20 + caplen], linktype)
            if udp:
                out.append(UdpDatagram(((hi << 32) | lo) * res, *udp))
        elif btype == _SPB and links:
            udp = _udp(body[4:], links[0][0])
            if udp:
                out.append(UdpDatagram(0.0, *udp))
        if blen < 12:
            raise ValueError(f"bad pcapng block length {blen} at {off}")
        off += blen
    return out
