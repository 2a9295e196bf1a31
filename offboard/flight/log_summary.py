"""MAVSDK's own log lines, summarised per vehicle (pure: no clock, no I/O).

A dead link makes MAVSDK log the same line for every message it fails to send (50 a second
with setpoints flowing). The operator needs to know that it happens, on which vehicle, for how
long and whether it stopped, not every copy. :class:`LogSummary` turns a stream of
``(t_s, source, level, message)`` into reports:

- ``first``: the first occurrence of a kind of line on a source, at once;
- ``count``: while it repeats, how many more came, every ``report_every_s``;
- ``recovered``: it has not come again for ``quiet_after_s``: "recovered after N s";
- ``ongoing``: at :meth:`LogSummary.flush` (the end of the flight), a line still repeating.

A "kind of line" is the message with its numbers masked ("Sending again, retries to do: 3"
and "... 2" are one kind). A line seen once and never again gives only its ``first`` report.
The caller supplies time (seconds, any monotonic origin) and forwards the reports.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from typing import Optional

__all__ = ["LogReport", "LogSummary", "line_kind"]

_NUMBER = re.compile(r"\d+(?:\.\d+)?")


def line_kind(message: str) -> str:
    """The message with every number replaced by '#': what repeats, whatever the counter."""
    return _NUMBER.sub("#", message.strip())


@dataclass(frozen=True)
class LogReport:
    t_s: float
    source: str            # the vehicle's name, or "mavsdk" when a line names no vehicle
    level: int             # logging level of the line (the highest seen for a count)
    what: str              # "first", "count", "recovered", "ongoing"
    kind: str              # the line with numbers masked
    count: int             # lines of this kind since the first one (all of them)
    duration_s: float      # from the first to the latest occurrence
    text: str              # what the operator reads


@dataclass
class _Run:
    first_t: float
    last_t: float
    level: int
    total: int = 1
    reported_total: int = 1
    last_report_t: float = 0.0
    message: str = ""


class LogSummary:
    """Per (source, kind of line): the first occurrence, counts every `report_every_s` while
    it repeats, "recovered" after `quiet_after_s` without it."""

    def __init__(self, report_every_s: float = 5.0, quiet_after_s: float = 3.0):
        if report_every_s <= 0 or quiet_after_s <= 0:
            raise ValueError("report_every_s and quiet_after_s must be positive")
        self.report_every_s = float(report_every_s)
        self.quiet_after_s = float(quiet_after_s)
        self._runs: dict[tuple[str, str], _Run] = {}
        self.lines_in = 0
        self.reports_out = 0

    def add(self, t_s: float, source: str, level: int, message: str) -> list[LogReport]:
        """One line; returns the reports due now (the first occurrence, or none)."""
        self.lines_in += 1
        out = self.poll(t_s)
        key = (source, line_kind(message))
        run = self._runs.get(key)
        if run is None:
            self._runs[key] = _Run(t_s, t_s, level, last_report_t=t_s, message=message)
            out.append(self._report(t_s, key, self._runs[key], "first",
                                    f"{source}: MAVSDK {logging.getLevelName(level)}: "
                                    f"{message}"))
            return out
        run.last_t = t_s
        run.total += 1
        run.level = max(run.level, level)
        run.message = message
        return out

    def poll(self, t_s: float) -> list[LogReport]:
        """Reports due by time alone: counts of repeating lines, recoveries."""
        out = []
        for key, run in list(self._runs.items()):
            source, kind = key
            if t_s - run.last_t >= self.quiet_after_s:
                del self._runs[key]
                if run.total > 1:
                    out.append(self._report(
                        t_s, key, run, "recovered",
                        f"{source}: MAVSDK {kind!r} stopped: recovered after "
                        f"{run.last_t - run.first_t:.1f} s ({run.total} lines in all)"))
                continue
            if t_s - run.last_report_t >= self.report_every_s and run.total > run.reported_total:
                new = run.total - run.reported_total
                out.append(self._report(
                    t_s, key, run, "count",
                    f"{source}: MAVSDK {kind!r} {new} more in the last "
                    f"{t_s - run.last_report_t:.0f} s ({run.total} in "
                    f"{t_s - run.first_t:.0f} s)"))
                run.reported_total = run.total
                run.last_report_t = t_s
        return out

    def flush(self, t_s: float) -> list[LogReport]:
        """The end: a recovery due now, or every line still repeating, as "ongoing"."""
        out = self.poll(t_s)
        for key, run in list(self._runs.items()):
            source, kind = key
            del self._runs[key]
            if run.total > 1:
                out.append(self._report(
                    t_s, key, run, "ongoing",
                    f"{source}: MAVSDK {kind!r} still failing at the end: {run.total} lines "
                    f"over {run.last_t - run.first_t:.1f} s"))
        return out

    def _report(self, t_s: float, key, run: _Run, what: str, text: str) -> LogReport:
        self.reports_out += 1
        return LogReport(t_s, key[0], run.level, what, key[1], run.total,
                         run.last_t - run.first_t, text)
