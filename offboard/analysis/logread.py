"""The one reader of flight logs: records in file order, and whether the log is whole.

`report`, `plot`, `replay`, `identify` and the tuner read logs through `LogReader`, which
tells three kinds of file apart:

- not a flight log: not a regular file, not an MCAP (no magic), or an MCAP with nothing of
  ours (no coop_load metadata, /mission or /tick): `NotAFlightLog`, the commands exit 2;
- a log cut short (a crash, a full disk): `LogStatus.complete` False with the reason, the
  commands still read what is there but exit 1, a report is never ok;
- a complete log.

When is a log complete? It has the /end record that `FlightLog.close()` writes last, at
least as many records per topic as /end counts, and no flight record (/tick, /truth, /event,
...) among those /end says were dropped while writing (the scene's may be). Logs written
before /end existed have none: such a log is taken as complete when it has its MCAP footer
and lasted as long as its mission planned (within `CUT_TOLERANCE_S`); without a footer, or
shorter than planned, it was cut. (So an old log of a flight a failsafe ended early reads as
cut: its own failures say why.)
The planned duration comes from the mission text in /mission: each task's duration as the
runner logged it when the task began (its "task" event's duration_s, which includes what is
only known in flight, such as a circle's entry move), and the loader's static durations for
the tasks that never began.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Iterator, Optional

RECORD_TOPICS = ("/mission", "/tick", "/truth", "/event", "/status", "/plant", "/end")
END_TOPIC = "/end"  # the last record of a finished log (offboard.analysis.flightlog.close)

CUT_TOLERANCE_S = 0.5  # a log ending this much before its planned end was cut short
RECORD_LIMIT_BYTES = 256 << 20  # a record this long is corruption (chunks are 4 MB)


class NotAFlightLog(ValueError):
    """Not a flight log of offboard sim or fly; the message names the file and says why."""


@dataclass
class LogStatus:
    """What the reader saw of the log as a whole."""

    path: str
    complete: bool
    why: Optional[str]          # why it is not complete (None when complete)
    last_t_s: float             # mission time of the last record read
    planned_s: Optional[float]  # the mission's planned duration (None: unknown)
    has_end: bool               # the /end record was read
    has_footer: bool            # the MCAP footer and closing magic were read
    end: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"complete": self.complete, "why": self.why, "ends_at_s": round(self.last_t_s, 3),
                "planned_s": None if self.planned_s is None else round(self.planned_s, 3),
                "end_record": self.has_end, "mcap_footer": self.has_footer}

    def title_note(self) -> str:
        """"" for a complete log, else " (cut at 3.0 s of 62 s)" for figure titles."""
        if self.complete:
            return ""
        of = "" if self.planned_s is None else f" of {self.planned_s:.0f} s"
        return f" (cut at {self.last_t_s:.1f} s{of})"

    def line(self) -> str:
        """One line for the terminal on a log cut short."""
        return f"{self.path}: {self.why}"


def mark_report(report: dict, status: LogStatus) -> dict:
    """The report says whether its log is complete; a report of a cut log is never ok."""
    report["complete"] = status.complete
    report["log"] = status.as_dict()
    if not status.complete:
        report["ok"] = False
        report["failures"] = list(report.get("failures", [])) + [f"log {status.why}"]
    return report


def planned_duration_s(mission_text: str, task_events: list[dict]) -> Optional[float]:
    """The mission's planned duration: per task, the duration the runner logged when it
    began it (its "task" event; a circle's entry move counts under the circle's index), and
    for the tasks that never began the loader's static duration. None when the text does not
    validate or a task that never began has no static duration."""
    from offboard.mission.loader import MissionError, parse_mission

    try:
        mission = parse_mission(mission_text)
    except (MissionError, ValueError, TypeError):
        return None
    static = list(mission.task_durations_s)
    began: dict[int, tuple[float, bool]] = {}  # task: logged durations, its own kind began
    for ev in task_events:
        i, dur = ev.get("index"), ev.get("duration_s")
        if isinstance(i, int) and 0 <= i < len(static) and isinstance(dur, (int, float)) \
                and not isinstance(dur, bool):
            total, own = began.get(i, (0.0, False))
            began[i] = (total + float(dur), own or ev.get("task_kind") == mission.tasks[i].kind)
    total = 0.0
    for i, dur in enumerate(static):
        if i in began:  # an entry alone: the circle itself is still to come
            logged, own = began[i]
            dur = logged if own else (None if dur is None else logged + dur)
        if dur is None or not math.isfinite(dur):
            return None
        total += dur
    return total


class LogReader:
    """`for topic, t_s, msg in LogReader(path)`: the JSON records, then `status()`.

    Opening raises NotAFlightLog for a file that is not a regular file or not an MCAP
    (FileNotFoundError for a missing one is said as NotAFlightLog too). Iterating stops
    quietly at a tail cut mid-record. `status()` after the loop raises NotAFlightLog when
    nothing of ours was read."""

    def __init__(self, path: str):
        from offboard.mission.paths import InputError, open_regular

        self.path = str(path)
        try:
            self._file = open_regular(self.path)
        except FileNotFoundError:
            raise NotAFlightLog(f"{self.path}: no such file") from None
        except InputError as exc:
            raise NotAFlightLog(f"{exc}: not a flight log") from None
        except OSError as exc:
            raise NotAFlightLog(f"{self.path}: {exc.strerror or exc}") from None
        magic = self._file.read(8)
        self._file.seek(0)
        if magic != b"\x89MCAP0\r\n":
            self._file.close()
            what = "an empty file" if not magic else "not an MCAP file"
            raise NotAFlightLog(f"{self.path}: {what}: not a flight log of offboard sim or fly")
        self._counts: dict[str, int] = {}
        self._ours = False
        self._footer = False
        self._end: Optional[dict] = None
        self._mission_text: Optional[str] = None
        self._tasks: list[dict] = []
        self._last_t = 0.0
        self._done = False

    def __iter__(self) -> Iterator[tuple[str, float, dict]]:
        from mcap.records import Channel, Footer, Message, Metadata
        from mcap.stream_reader import StreamReader

        channels: dict[int, tuple[str, bool]] = {}
        reader = StreamReader(self._file, skip_magic=False,
                              record_size_limit=RECORD_LIMIT_BYTES)
        footer = False
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = (record.topic, record.message_encoding == "json")
                elif isinstance(record, Message):
                    topic, is_json = channels.get(record.channel_id, ("?", True))
                    self._counts[topic] = self._counts.get(topic, 0) + 1  # as /end counts
                    if not is_json:
                        continue
                    msg = json.loads(record.data)
                    if not isinstance(msg, dict):
                        continue
                    t = msg.get("t_s")
                    if not isinstance(t, (int, float)) or isinstance(t, bool):
                        t = record.log_time / 1e9  # format 1: the log time is mission time
                    t = float(t)
                    self._see(topic, t, msg)
                    yield topic, t, msg
                elif isinstance(record, Metadata) and record.name == "coop_load":
                    self._ours = True
                elif isinstance(record, Footer):
                    footer = True
            self._footer = footer  # and its closing magic: the loop ended without error
        except Exception:  # noqa: BLE001 - a file cut short ends mid-record
            self._footer = False
        finally:
            self._done = True
            self._file.close()

    def _see(self, topic: str, t: float, msg: dict) -> None:
        if math.isfinite(t) and t > self._last_t:
            self._last_t = t
        if topic == "/mission":
            self._ours = True
            if isinstance(msg.get("text"), str):
                self._mission_text = msg["text"]
        elif topic == "/tick":
            self._ours = True
        elif topic == END_TOPIC:
            self._end = msg
        elif topic == "/event" and msg.get("kind") == "task":
            self._tasks.append(msg)

    def read_all(self) -> "LogStatus":
        """Read to the end without keeping the records; the status."""
        for _ in self:
            pass
        return self.status()

    def status(self) -> LogStatus:
        if not self._done:
            raise RuntimeError("status() before the records were read")
        if not self._ours:
            raise NotAFlightLog(f"{self.path}: an MCAP file without a /mission or /tick "
                                "record: not a flight log of offboard sim or fly"
                                + ("" if self._footer else " (or one cut before its first "
                                   "record)"))
        planned = (planned_duration_s(self._mission_text, self._tasks)
                   if self._mission_text is not None else None)
        has_end = self._end is not None
        last = float(self._end.get("last_t_s", self._last_t)) if has_end and isinstance(
            self._end.get("last_t_s"), (int, float)) else self._last_t
        why = self._why_cut(has_end, planned, last)
        return LogStatus(self.path, why is None, why, last, planned, has_end, self._footer,
                         dict(self._end or {}))

    def _why_cut(self, has_end: bool, planned: Optional[float], last: float) -> Optional[str]:
        of = f" of a planned {planned:.1f} s" if planned is not None else ""
        if has_end:
            expected = self._end.get("records")
            short = {k: (self._counts.get(k, 0), int(v)) for k, v in
                     (expected.items() if isinstance(expected, dict) else ())
                     if isinstance(v, (int, float)) and self._counts.get(k, 0) < v}
            if short:
                k, (got, want) = next(iter(sorted(short.items())))
                return f"incomplete: {got} of {want} {k} records (the file is damaged)"
            dropped = self._end.get("dropped")
            lost = {k: v for k, v in (dropped.items() if isinstance(dropped, dict) else ())
                    if k in RECORD_TOPICS and isinstance(v, (int, float)) and v > 0}
            if lost:  # the scene and plot series may be dropped; the flight's records not
                return "incomplete: " + ", ".join(f"{int(v)} {k}" for k, v in
                                                  sorted(lost.items())) + \
                    " records dropped while writing (a slow disk)"
            return None
        early = planned is not None and last < planned - CUT_TOLERANCE_S
        if self._footer and not early:
            return None  # a log of before /end, closed, as long as its mission
        how = "no MCAP footer" if not self._footer else "shorter than its mission"
        return (f"cut short: ends at {last:.1f} s{of}, no end-of-flight record (/end), {how} "
                "(a crash or a full disk)")


def read_status(path: str) -> LogStatus:
    """Read a whole log for its status (NotAFlightLog for one that is not a flight log)."""
    return LogReader(path).read_all()
