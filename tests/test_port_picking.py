"""The end-to-end tests' port picks: below the kernel's ephemeral range (where sockets bound
to port 0 land, so a port checked free could be taken before the flight binds it), and
disjoint between pytest-xdist workers (two workers never pick the same port)."""

from __future__ import annotations

import socket

from test_plant_e2e_helpers import _ephemeral_low, free_udp_ports, port_range


def test_workers_pick_from_disjoint_ranges_below_the_ephemeral_ports(monkeypatch):
    ranges = []
    for k in range(3):
        monkeypatch.setenv("PYTEST_XDIST_WORKER", f"gw{k}")
        monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "3")
        ranges.append(port_range())
    for (lo, hi), (lo2, _hi2) in zip(ranges, ranges[1:]):
        assert lo < hi <= lo2
    eph = _ephemeral_low()
    whole = (20000, eph) if eph - 20000 >= 2000 else (20000, 60000)
    assert ranges[0][0] == whole[0] and ranges[-1][1] <= whole[1]
    assert all(hi - lo >= 600 for lo, hi in ranges)
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    monkeypatch.delenv("PYTEST_XDIST_WORKER_COUNT")
    assert port_range() == whole   # one process: all of it


def test_a_pick_is_free_and_inside_the_range(monkeypatch):
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
    lo, hi = port_range()
    for _ in range(20):
        base = free_udp_ports(3)
        assert lo <= base and base + 3 <= hi
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
        try:
            for k, s in enumerate(socks):
                s.bind(("127.0.0.1", base + k))
        finally:
            for s in socks:
                s.close()


def test_picks_never_repeat_within_a_process(monkeypatch):
    # a rig picks its vehicle block, mocap and control ports one after another; each is
    # checked free by binding and closing it, so without memory two could coincide
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "8")   # a small range: collisions likely
    got = []
    for _ in range(150):
        base = free_udp_ports(2)
        got += [base, base + 1]
    assert len(got) == len(set(got))
