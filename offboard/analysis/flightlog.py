"""Flight log as MCAP, written through foxglove-sdk (Foxglove opens it as a scene).

One writer for `offboard sim`, `offboard fly` and the plant's truth log. A `FlightLog` owns a
foxglove `Context`: its channels go to the MCAP file (when a path is given) and to any other
sink attached to the same context, such as the live view's WebSocket server
(`offboard.live`), so the log and the viewer carry the same channels and schemas.

Times: each message's MCAP log time is the wall clock (ns since the epoch) of mission time 0
plus the mission time (`anchor_wall_s`, re-anchored by the flight app when the mission clock
starts), and the mission time itself is the message's field `t_s`. Logs written before this
change stamped the mission time as the log time and had no `t_s` on most topics;
`read_log` reads both and gives mission time either way.

JSON topics (a JSON schema each; times in seconds of mission time):
  /mission   once: name, file, text of the mission, vehicles
  /tick      per control tick: task, swing_on, load estimate/reference, per-vehicle estimate,
             reference, rho, setpoint
  /truth     lockstep sim and plant truth: load, vehicles, tensions
  /event     task changes, swing switches, disturbances, failsafes, errors
  /status    link and loop health (fly)
  /end       last, written by `close()` on a log that was finished (not cut short): the
             mission time of the last record, the records written per topic and what the
             closer adds (e.g. why the flight ended); a log without it was cut short
The live room adds the scene (/scene, /tf: foxglove protobuf schemas) and the time series
(/swing, /tension, /setpoint, /health, /control) on the same context.

Crash safety: the file is chunked (zstd) and a chunk is closed and flushed at least every
`flush_interval_s` (1 s) of mission time, so a crash loses at most about that much; `read_log`
reads a file that was cut short (no footer) up to its last whole chunk.

Long flights: the writer keeps each chunk's index for the summary (what lets Foxglove seek in
an hour's log), about 0.15 kB a chunk; closing a chunk every 0.5 s with message indexes cost
2.1 MB an hour of memory (measured, one writer), every 1 s without them 0.5 MB an hour.
Message indexes are left out: chunks of a second are read whole anyway, and they doubled the
file.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any, Iterator, Optional

RECORD_TOPICS = ("/mission", "/tick", "/truth", "/event", "/status", "/plant", "/end")
END_TOPIC = "/end"
LOG_FORMAT = "2"  # 1: mission time as log time, mcap writer; 2: foxglove-sdk, wall clock


def record_schema(topic: str) -> dict:
    """The JSON schema of a record topic: an open object named after the topic."""
    name = topic.strip("/").replace("/", "_").title() or "Message"
    return {"title": f"coop_load.{name}", "type": "object", "additionalProperties": True,
            "properties": {"t_s": {"type": "number", "description": "mission time, s"}}}


def clean(value: Any) -> Any:
    """JSON cannot carry NaN/inf: log them as null, and numpy/tuples as lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "tolist"):
        return clean(value.tolist())
    return value


class FlightLog:
    """`write(topic, t_s, payload)`; `close()` finishes the file.

    path None: no file, the channels only (for a live view without a log). `context`: the
    foxglove Context to log on (a new one by default; `self.context` either way)."""

    def __init__(self, path: Optional[str], flush_interval_s: float = 1.0,
                 context=None, anchor_wall_s: Optional[float] = None):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self.path = path
        self.context = context if context is not None else foxglove.Context()
        self.anchor_wall_ns = int((time.time() if anchor_wall_s is None else anchor_wall_s)
                                  * 1e9)
        self._writer = None
        if path is not None:
            self._writer = foxglove.open_mcap(
                path, allow_overwrite=True, context=self.context,
                writer_options=MCAPWriteOptions(
                    compression=MCAPCompression.Zstd, compression_threads=0,
                    chunk_size=4 << 20, profile="", emit_message_indexes=False))
            self._writer.write_metadata("coop_load", {
                "format": LOG_FORMAT,
                "log_time": "wall clock of mission time 0 plus the mission time, ns",
                "mission_time_field": "t_s"})
        self._channels: dict[str, Any] = {}
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = -math.inf
        self._last_t_s = 0.0
        self._written: dict[str, int] = {}
        self.closed = False

    def anchor(self, wall_s_at_mission_zero: float) -> None:
        """From now on, mission time 0 is this wall-clock time (fly: when its clock starts)."""
        self.anchor_wall_ns = int(wall_s_at_mission_zero * 1e9)

    def log_time_ns(self, t_s: float) -> int:
        return max(0, self.anchor_wall_ns + int(round(t_s * 1e9)))

    def channel(self, topic: str, schema: Optional[dict] = None):
        """The JSON channel of a topic on this log's context (created on first use)."""
        ch = self._channels.get(topic)
        if ch is None:
            from foxglove import Channel

            ch = Channel(topic, schema=schema or record_schema(topic), context=self.context)
            self._channels[topic] = ch
        return ch

    def write(self, topic: str, t_s: float, payload: dict) -> None:
        if self.closed:
            return
        msg = clean(payload)
        msg["t_s"] = clean(float(t_s))
        data = json.dumps(msg, separators=(",", ":")).encode()
        self.channel(topic).log(data, log_time=self.log_time_ns(t_s))
        self._written[topic] = self._written.get(topic, 0) + 1
        if t_s > self._last_t_s:
            self._last_t_s = float(t_s)
        self.maybe_flush(t_s)

    def maybe_flush(self, t_s: float) -> None:
        if self._writer is not None and t_s - self._last_flush_s >= self._flush_interval_s:
            self._writer.flush()
            self._last_flush_s = t_s

    def flush(self) -> None:
        if not self.closed and self._writer is not None:
            self._writer.flush()

    def close(self, **end) -> None:
        """Finish the file: the /end record (the last mission time written, the records per
        topic, and `end`'s fields), then the MCAP summary. A reader tells a finished log from
        one cut short by that record."""
        if self.closed:
            return
        if self._writer is not None:
            record = {"last_t_s": self._last_t_s, "records": dict(self._written), **end}
            self.write(END_TOPIC, self._last_t_s, record)
        self.closed = True
        if self._writer is not None:
            self._writer.close()

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: str) -> Iterator[tuple[str, float, dict]]:
    """Yield (topic, mission time s, payload) of the JSON messages in file order, from logs
    of either format; skips the scene's protobuf messages; stops quietly at a truncated tail,
    yields nothing from a file that is not an MCAP (FileNotFoundError for a missing one).
    The records of `offboard.analysis.logread.LogReader`, which also says whether the log
    is a flight log and whole: the commands read through that."""
    import os

    from offboard.analysis.logread import LogReader, NotAFlightLog

    try:
        reader = LogReader(path)
    except NotAFlightLog:
        if not os.path.lexists(path):
            raise FileNotFoundError(2, "No such file or directory", path) from None
        return
    yield from reader
