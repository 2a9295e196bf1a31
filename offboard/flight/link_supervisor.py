"""The flight app's side of its vehicles' links (edge): lost and back, MAVSDK's own log.

:class:`LinkSupervisor` belongs to one :class:`offboard.flight.app.FlightApp` and does, on the
app's event loop:

- at connect, read each vehicle's offboard-loss parameters and say what the vehicle will do by
  itself when its setpoints stop (:mod:`offboard.flight.px4_failsafe`);
- every tick (and while waiting for the disarm at the end), look at every link
  (:class:`offboard.flight.linkwatch.LinkWatch`): a lost one gets no more setpoints (its MAVSDK
  stream is dropped) so that PX4's own failsafe takes it; the others hold, then land
  together; a link back, and the mode changes of a vehicle once lost, are reported;
- MAVSDK's own log lines, each with its vehicle (:mod:`offboard.flight.link`), at the app's
  log level, summarised (:mod:`offboard.flight.log_summary`) into the log, the live view and
  the flight log as /event "mavsdk".
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
from typing import Optional

from offboard.flight.linkwatch import LinkWatch
from offboard.flight.log_summary import LogSummary
from offboard.flight.px4_failsafe import offboard_loss_policy

MAVSDK_REPORT_EVERY_S = 5.0  # a repeating MAVSDK line: its count this often
MAVSDK_QUIET_S = 3.0         # ... and "recovered" after this long without it
MAVSDK_PUMP_S = 0.05         # lines are summarised this often


class LinkSupervisor:
    def __init__(self, app, lost_after_s: float):
        self.app = app
        self.watch = LinkWatch(app.names, lost_after_s)
        self.summary = LogSummary(MAVSDK_REPORT_EVERY_S, MAVSDK_QUIET_S)
        self._lines: collections.deque = collections.deque(maxlen=20000)
        self._level = logging.WARNING
        self._pump: Optional[asyncio.Task] = None

    # ------------------------------------------------------------------ MAVSDK's log
    def start(self) -> None:
        from offboard.flight.link import set_mavsdk_log_sink

        self._level = logging.getLogger("mavsdk").getEffectiveLevel()
        set_mavsdk_log_sink(self._on_line)
        self._pump = asyncio.create_task(self._pump_lines(), name="mavsdk-log")

    async def stop(self) -> None:
        """After the links closed: the last lines, and what still repeats, are said."""
        from offboard.flight.link import set_mavsdk_log_sink

        set_mavsdk_log_sink(None)
        if self._pump is not None:
            self._pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._pump
        self.drain(final=True)

    def _on_line(self, level: int, message: str, source: Optional[str]) -> None:
        """On MAVSDK's threads: keep it short (deque.append is thread-safe)."""
        if level >= self._level:
            self._lines.append((self.app.clock(), level, source or "mavsdk", message))

    async def _pump_lines(self) -> None:
        while True:
            self.drain()
            await asyncio.sleep(MAVSDK_PUMP_S)

    def drain(self, final: bool = False) -> None:
        app, reports = self.app, []
        while self._lines:
            t, level, source, message = self._lines.popleft()
            reports += self.summary.add(t, source, level, message)
        now = app.clock()
        reports += self.summary.flush(now) if final else self.summary.poll(now)
        for r in reports:
            t = app.mission_time()
            logging.getLogger("mavsdk").log(r.level, "%s", r.text)
            if app.flog is not None:
                app.flog.write("/event", t, {
                    "t_s": t, "kind": "mavsdk", "text": r.text, "vehicle": r.source,
                    "level": logging.getLevelName(r.level), "what": r.what, "line": r.kind,
                    "count": r.count, "duration_s": r.duration_s})
            app.view.note(r.text)

    # ------------------------------------------------------------------ links
    async def read_offboard_loss(self) -> None:
        """What each vehicle does by itself when its setpoints stop (PX4 parameters)."""
        app = self.app
        got = await asyncio.gather(*(link.offboard_loss_params() for link in app.links))
        for i, (values, version) in enumerate(got):
            pol = offboard_loss_policy(values, version)
            self.watch.policies[i] = pol
            app.event("px4_failsafe", f"{app.names[i]}: if its link is lost, {pol.describe()}",
                      vehicle=app.names[i], timeout_s=pol.timeout_s, px4_action=pol.action,
                      px4_params=pol.params, px4_version=list(version) if version else None)

    def is_lost(self, i: int) -> bool:
        return self.watch.is_lost(i)

    @property
    def all_lost(self) -> bool:
        return self.watch.all_lost

    def check(self, t: float, tick=None) -> list:
        """Links lost and back (returns the changes). `tick`: the runner's tick while flying
        (None at the end)."""
        app = self.app
        commanded = {i for i in range(len(app.links)) if i not in app._abandoned}
        changes = self.watch.update(t, [link.snapshot() for link in app.links], commanded)
        lost = []
        for ch in changes:
            if ch.kind != "lost":
                app.event("link_" + ch.kind, ch.text, vehicle=ch.name, **ch.data)
                continue
            lost.append(ch.name)
            app._abandoned.add(ch.index)
            app.links[ch.index].drop_offboard_stream()
            app.event("failsafe", ch.text, action="link_lost", vehicle=ch.name, **ch.data)
        others = [app.names[i] for i in range(len(app.links)) if i not in app._abandoned]
        flying = tick is not None and not tick.finished and tick.task_kind != "land"
        if lost and others and flying:
            app.lost_link_failsafe(t, f"vehicle {', '.join(lost)} link lost: "
                                   f"{', '.join(others)} hold, then land together")
        return changes

    def settle_disarm(self, pending: set[int]) -> set[int]:
        """At the end: say which links are still lost (their state unknown) and return the
        vehicles still armed whose link is alive (a failure)."""
        app = self.app
        lost = {i for i in pending if self.watch.is_lost(i)}
        for ch in self.watch.still_lost(app.mission_time(),
                                        [link.snapshot() for link in app.links]):
            app.event("link_still_lost", ch.text, vehicle=ch.name, **ch.data)
        alive = pending - lost
        if not alive:
            if not lost:
                app.event("disarmed", "all vehicles disarmed")
            elif len(lost) < len(app.links):
                app.event("disarmed", "disarmed: " + ", ".join(
                    app.names[i] for i in range(len(app.links)) if i not in lost)
                    + " (link lost: " + ", ".join(app.names[i] for i in sorted(lost)) + ")")
        return alive

    def outcome(self) -> Optional[str]:
        return self.watch.outcome()
