"""A flight's live view and scene log: the glue for `offboard sim` and `offboard fly`.

`LiveSession` owns the scene feed on a flight's `FlightLog` (to the log file, to the live
server, or both, each at its own rate) and, when asked for, the `LiveServer`. The sim calls it through
`SimObserver` (each tick: operator commands, scene, pacing to `pace` times real time); the
flight app calls `on_tick` itself and hands the server its own control handler (the one
`offboard ctl` talks to).
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Optional

from ..analysis.flightlog import FlightLog
from .channels import LOG_SCENE_RATE_HZ, SceneFeed
from .scene import SceneSetup
from .server import Commands, LiveServer, exposure_warning


class LiveSession:
    def __init__(self, flog: FlightLog, setup: SceneSetup, *,
                 address: Optional[tuple[str, int]] = None,
                 handler: Optional[Callable[[dict], dict]] = None, loop=None,
                 tension_source: str = "sim", name: str = "coop-load", stream=sys.stderr,
                 log_scene_rate_hz: float = LOG_SCENE_RATE_HZ):
        self.flog = flog
        if address is not None:
            flog.mirror = True  # the log's records to the server as well
        self.feed = SceneFeed(flog, setup, tension_source=tension_source,
                              log_scene_rate_hz=log_scene_rate_hz)
        self.server: Optional[LiveServer] = None
        self.commands: Optional[Commands] = None
        self.swing_requested = False
        self.stream = stream
        if address is not None:
            host, port = address
            warning = exposure_warning(host, port)
            if warning:
                print(warning, file=stream, flush=True)
            self.commands = Commands(handler, loop=loop) if handler is not None else None
            self.server = LiveServer(flog.context, host, port, self.commands, name=name,
                                     swing_state=lambda: self.swing_requested)
            print(f"live view: Foxglove, open connection {self.server.url()} "
                  f"(layout: foxglove/coop-load.json)", file=stream, flush=True)

    def on_tick(self, t_s: float, payload: dict, truth: Optional[dict] = None,
                skip_scene: bool = False) -> None:
        self.swing_requested = bool(payload.get("swing_requested"))
        payload["live_skipped"] = self.feed.skipped
        self.feed.on_tick(t_s, payload, truth, skip_scene=skip_scene)
        if self.server is not None:
            self.server.publish_swing(self.swing_requested)

    def drain(self) -> None:
        if self.commands is not None:
            self.commands.drain()

    def summary(self) -> Optional[str]:
        if self.server is None:
            return None
        s = self.server.stats()
        return (f"live view: {self.feed.scenes} scenes, {self.feed.skipped} skipped to keep "
                f"the loop on time; {s['service_calls']} service call(s); viewers fell behind "
                f"{s['outbox_full']} time(s) (their oldest messages dropped), "
                f"{s['dropped_viewers']} disconnected for it")

    def close(self) -> None:
        text = self.summary()
        if self.server is not None:
            if not self.server.close():
                text = (text or "live view:") + " (a viewer that stopped reading kept the " \
                    "server from closing; left to the process exit)"
            self.server = None
        if text:
            print(text, file=self.stream, flush=True)


class SimObserver:
    """The lockstep sim's live view: `offboard sim --live [--pace X]`, and the scene in its
    log. Per tick: run the operator's queued commands (they take effect at the next tick),
    publish, then sleep until the mission time is `pace` times the wall time elapsed."""

    def __init__(self, session: LiveSession, pace: Optional[float] = None,
                 clock=time.monotonic, sleep=time.sleep):
        if pace is not None and not pace > 0:
            raise ValueError(f"--pace must be above 0 (got {pace})")
        self.session = session
        self.pace = pace
        self.clock = clock
        self.sleep = sleep
        self._wall0: Optional[float] = None
        self.sim = None
        self.t_s = 0.0

    def on_tick(self, sim, t_s: float, payload: dict, truth: dict) -> None:
        self.sim, self.t_s = sim, t_s
        self.session.drain()
        self.session.on_tick(t_s, payload, truth)
        if self.pace is None:
            return
        now = self.clock()
        if self._wall0 is None:
            self._wall0 = now - t_s / self.pace
        ahead = self._wall0 + t_s / self.pace - now
        if ahead > 0:
            self.sleep(ahead)

    def handle(self, request: dict) -> dict:
        """The sim's answer to the operator's requests (as `offboard ctl` to a flight)."""
        sim, t = self.sim, self.t_s
        cmd = request.get("cmd")
        if sim is None:
            return {"ok": False, "error": "the simulation has not started yet"}
        if cmd == "swing":
            on = bool(request.get("on"))
            sim.runner.set_swing_control(on, t, source="operator")
            return {"ok": True, "swing_control": on}
        if cmd == "status":
            return {"ok": True, "t_s": t, "swing_requested": self.session.swing_requested,
                    "live": self.session.server.stats() if self.session.server else None}
        if cmd == "land":
            sim.runner.request_land(t, "operator (live view land)")
            return {"ok": True}
        if cmd == "abort":
            sim.request_abort("abort (live view): the lockstep sim stops here (no PX4 to "
                              "hand the vehicles to)")
            return {"ok": True}
        raise ValueError(f"unknown command {cmd!r}: swing, status, land, abort")
