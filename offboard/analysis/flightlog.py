"""Flight log as MCAP with JSON messages (Foxglove Studio and PlotJuggler open it).

One writer for `offboard sim` and `offboard fly`. Messages are written unchunked and the file
is flushed at least every `flush_interval_s` of log time, so a crash loses at most about a
second; `read_log` reads a file that was cut short (no footer) up to its last whole record.

Topics (all JSON objects, times in seconds of mission time):
  /mission   once: name, file, text of the mission, vehicles
  /tick      per control tick: task, swing_on, load estimate/reference, per-vehicle estimate,
             reference, rho, setpoint
  /truth     lockstep sim and plant truth: load, vehicles, tensions
  /event     task changes, swing switches, disturbances, failsafes, errors
  /status    link and loop health (fly)
"""

from __future__ import annotations

import json
import math
from typing import Any, Iterator

from mcap.writer import CompressionType, Writer

_SCHEMA = json.dumps({"type": "object", "additionalProperties": True}).encode()


def _clean(value: Any) -> Any:
    """JSON cannot carry NaN/inf: log them as null, and numpy/tuples as lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    return value


class FlightLog:
    """Append-only MCAP writer. `write(topic, t_s, payload)`; `close()` writes the footer."""

    def __init__(self, path: str, flush_interval_s: float = 0.5):
        self.path = path
        self._file = open(path, "wb")
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="", library="coop-load")
        self._schema_id = self._writer.register_schema(
            name="coop_load.Message", encoding="jsonschema", data=_SCHEMA)
        self._channels: dict[str, int] = {}
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = -math.inf
        self._seq = 0
        self.closed = False

    def write(self, topic: str, t_s: float, payload: dict) -> None:
        if self.closed:
            return
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._writer.register_channel(topic=topic, message_encoding="json",
                                               schema_id=self._schema_id)
            self._channels[topic] = ch
        data = json.dumps(_clean(payload), separators=(",", ":")).encode()
        t_ns = max(0, int(t_s * 1e9))
        self._seq += 1
        self._writer.add_message(ch, log_time=t_ns, data=data, publish_time=t_ns,
                                 sequence=self._seq)
        if t_s - self._last_flush_s >= self._flush_interval_s:
            self._file.flush()
            self._last_flush_s = t_s

    def flush(self) -> None:
        if not self.closed:
            self._file.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: str) -> Iterator[tuple[str, float, dict]]:
    """Yield (topic, t_s, payload) in file order; stops quietly at a truncated tail."""
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message

    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id, "?")
                    yield topic, record.log_time / 1e9, json.loads(record.data)
        except Exception:  # noqa: BLE001 - a crash-truncated file ends mid-record
            return
