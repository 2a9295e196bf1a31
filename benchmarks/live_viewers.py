"""Foxglove viewers for benchmarks/bench_fly.py: N WebSocket clients on URL that subscribe to
every channel and read everything (as the Foxglove app would), plus optionally stuck ones
that subscribe to everything and never read again. Runs until SIGTERM/SIGINT, then prints
one JSON line: messages and bytes received per viewer.

Usage: python benchmarks/live_viewers.py URL [--viewers 2] [--stuck 0]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import socket
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import websockets  # noqa: E402

from foxglove_client import SUBPROTOCOL, FoxgloveClient  # noqa: E402


async def viewer(url: str, stats: dict, stuck: bool) -> None:
    if stuck:
        host, port = url.removeprefix("ws://").rsplit(":", 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect((host, int(port)))
        sock.setblocking(False)
        c = FoxgloveClient(await websockets.connect(url, sock=sock, max_size=None,
                                                    subprotocols=[SUBPROTOCOL]))
    else:
        c = await FoxgloveClient.connect(url)
    await c.pump_until(lambda: "/scene" in c.topics() and "/tick" in c.topics(), 20)
    await c.pump(0.5)
    await c.subscribe(sorted(c.topics()))
    if stuck:
        await asyncio.Event().wait()  # never reads again
    while True:
        raw = await c.ws.recv()
        stats["messages"] += 1
        stats["bytes"] += len(raw)


async def main(url: str, n: int, n_stuck: int) -> None:
    stats = [{"messages": 0, "bytes": 0, "stuck": i >= n} for i in range(n + n_stuck)]
    tasks = [asyncio.create_task(viewer(url, s, s["stuck"])) for s in stats]
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    print("viewers connected", file=sys.stderr, flush=True)
    await stop.wait()
    for t in tasks:
        t.cancel()
    print(json.dumps(stats), flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--viewers", type=int, default=2)
    ap.add_argument("--stuck", type=int, default=0)
    a = ap.parse_args()
    asyncio.run(main(a.url, a.viewers, a.stuck))
