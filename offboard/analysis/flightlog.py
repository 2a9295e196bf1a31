"""Flight log as MCAP, written by a thread of its own from a bounded queue.

One writer for `offboard sim`, `offboard fly` and the plant's truth log. `write()` (and
`log_bytes()` for the scene's protobuf messages) encodes the record in the caller's thread and
queues it; a writer thread ("flightlog-writer") takes the queue every `WRITER_POLL_S` and
writes it with the `mcap` package's writer: chunked, zstd-compressed, a chunk closed at least
every `flush_interval_s` (1 s) of mission time, so a crash loses about that much. The file's
I/O happens in that thread only, and Python's file writes release the GIL, so a disk that
stalls holds the writer and never the control loop or the plant's step (foxglove-sdk's own
MCAP sink was the writer before: it writes in the thread that logs and holds the GIL while it
does; a 2 s stall of its disk stalled every thread of the process for 2 s, measured).

The queue is bounded (`queue_bytes`). `realtime=True` (the flight app, the plant): a full
queue drops its oldest non-essential record (the scene, /tf, the plot series) first, then the
oldest record, counts the drops per topic and never blocks; `realtime=False` (the lockstep sim,
tools): the caller waits for room instead, so nothing is dropped.

A write that fails (a full disk, an I/O error) stops the log: the file keeps what was written
up to its last whole chunk, readable (`read_log` reads a file without a footer), the file is
closed, and records from then on are counted as lost, never raised to the caller. `stopped`
says so ("log stopped at t=...s: <reason>; N records lost"); a log without a failure is closed
by `close()` with a last /end record and the MCAP summary.

`context`: the foxglove Context of the live view (`offboard.live`). Records go to it as well
when `mirror` is on (a live server attached, or no file at all), so the live view carries the
same channels and schemas as the file; the file is not on that context.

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
  /end       last, written on close on a log whose writer is healthy: the mission time of
             the last record, the records written per topic, those dropped from a full queue
             (if any) and what the closer adds (e.g. why the flight ended); a log without it
             was cut short (a crash, a disk that failed)
The live room adds the scene (/scene, /tf: foxglove protobuf schemas) and the time series
(/swing, /tension, /setpoint, /health, /control) on the same log.

`decimals`: floats rounded to that many decimals (the flight app 4: 0.1 mm, 1e-4 rad, below
mocap noise; the plant's truth 5), mission time to the microsecond: 17-digit floats compress
badly, and /tick of two vehicles at 50 Hz took 58 MB an hour compressed, 22 MB rounded to 5
(zstd, chunks of a second). None: as computed (the lockstep sim: its logs are compared with
its in-memory results). Chunks are compressed at zstd level `ZSTD_LEVEL` (9; mcap's writer
would use 3): 16 % smaller.

Long flights: the writer keeps each chunk's index for the summary (what lets a viewer seek in
an hour's log), about 0.12 kB a chunk (`_PackedChunkIndexes`); message indexes are left out (chunks of a second are
read whole anyway, and they doubled the file).
"""

from __future__ import annotations

import heapq
import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterator, Optional

from offboard.analysis.logread import END_TOPIC, RECORD_TOPICS

LOG_FORMAT = "2"  # 1: mission time as log time, mcap writer; 2: wall clock as log time
WRITER_POLL_S = 0.05  # the writer takes the queue this often (a batch, not a wake-up a record)
QUEUE_BYTES = 16 << 20  # about a minute of a two-vehicle flight with its scene, uncompressed
CLOSE_TIMEOUT_S = 10.0  # close() waits this long for a stalled disk, then leaves the log cut
RECORD_OVERHEAD_B = 64  # what a queued record costs beside its bytes (the tuple, the ints)


def record_schema(topic: str) -> dict:
    """The JSON schema of a record topic: an open object named after the topic."""
    name = topic.strip("/").replace("/", "_").title() or "Message"
    return {"title": f"coop_load.{name}", "type": "object", "additionalProperties": True,
            "properties": {"t_s": {"type": "number", "description": "mission time, s"}}}


def clean(value: Any, decimals: Optional[int] = None) -> Any:
    """JSON cannot carry NaN/inf: log them as null, and numpy/tuples as lists; floats rounded
    to `decimals` when given."""
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return value if decimals is None else round(value, decimals)
    if isinstance(value, dict):
        return {k: clean(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v, decimals) for v in value]
    if hasattr(value, "tolist"):
        return clean(value.tolist(), decimals)
    return value


def encode_json(payload: dict, t_s: float, decimals: Optional[int] = None) -> bytes:
    """A record's bytes: the payload cleaned, its mission time as the field `t_s` (to the
    microsecond when floats are rounded)."""
    msg = clean(payload, decimals)
    msg["t_s"] = clean(float(t_s), None if decimals is None else max(decimals, 6))
    return json.dumps(msg, separators=(",", ":")).encode()


ZSTD_LEVEL = 9  # mcap's writer uses zstd's default, 3; 9 took a flight's /tick 16 % smaller


def _zstd_at_level(level: int) -> None:
    """mcap's writer compresses each chunk with `zstandard.compress(data)`, zstd's default
    level 3, and has no setting for it: give its module a `zstandard` whose `compress` uses
    `level` (a valid zstd frame either way; a second of a flight's log at level 9 costs about
    2 ms of the writer thread's time, outside the GIL)."""
    import mcap.writer
    import zstandard

    class _Zstd:
        @staticmethod
        def compress(data: bytes) -> bytes:
            return zstandard.ZstdCompressor(level=level).compress(data)

    mcap.writer.zstandard = _Zstd


@dataclass(frozen=True)
class TopicSpec:
    """What the file needs to know of a topic: its schema and message encoding."""

    schema_name: str
    schema_encoding: str  # "jsonschema" or "protobuf"
    schema_data: bytes
    message_encoding: str  # "json" or "protobuf"

    @staticmethod
    def json(topic: str, schema: Optional[dict] = None) -> "TopicSpec":
        schema = schema or record_schema(topic)
        return TopicSpec(schema.get("title", topic), "jsonschema",
                         json.dumps(schema, separators=(",", ":")).encode(), "json")

    @staticmethod
    def of(foxglove_schema) -> "TopicSpec":
        """A foxglove message class's schema (e.g. `SceneUpdate.get_schema()`)."""
        return TopicSpec(foxglove_schema.name, foxglove_schema.encoding,
                         bytes(foxglove_schema.data), foxglove_schema.encoding)


class RecordQueue:
    """The bounded queue between the logging threads and the writer (thread-safe).

    Bounded by bytes. `put(..., block=False)` never waits: past the bound it drops the oldest
    non-essential record first, then the oldest record, and counts the drops per topic;
    `block=True` waits for room instead. `take()` returns what is queued in the order put."""

    def __init__(self, max_bytes: int = QUEUE_BYTES):
        self.max_bytes = int(max_bytes)
        self._cv = threading.Condition(threading.Lock())
        self._essential: deque = deque()
        self._other: deque = deque()
        self._seq = 0
        self.bytes = 0
        self.peak_bytes = 0
        self.dropped: dict[str, int] = {}
        self.dropped_essential = 0
        self.closed = False

    def __len__(self) -> int:
        return len(self._essential) + len(self._other)

    @property
    def put_count(self) -> int:
        return self._seq

    def put(self, record: tuple, nbytes: int, essential: bool = True,
            block: bool = False) -> None:
        """`record` is (topic, ...): its first field names it in the drop counts."""
        with self._cv:
            if block:
                while (self.bytes + nbytes > self.max_bytes and len(self)
                       and not self.closed):
                    self._cv.wait(0.1)
            else:
                while self.bytes + nbytes > self.max_bytes and len(self):
                    if self._other:
                        old = self._other.popleft()
                    else:
                        old = self._essential.popleft()
                        self.dropped_essential += 1
                    self.bytes -= old[1]
                    topic = old[2][0]
                    self.dropped[topic] = self.dropped.get(topic, 0) + 1
            self._seq += 1
            (self._essential if essential else self._other).append((self._seq, nbytes, record))
            self.bytes += nbytes
            if self.bytes > self.peak_bytes:
                self.peak_bytes = self.bytes

    def take(self, timeout_s: float = 0.0) -> list[tuple]:
        """Everything queued (waiting up to `timeout_s` for something), oldest first."""
        with self._cv:
            if not len(self) and timeout_s > 0 and not self.closed:
                self._cv.wait(timeout_s)
            a, b = self._essential, self._other
            self._essential, self._other = deque(), deque()
            self.bytes = 0
            self._cv.notify_all()  # room for a blocked put
        if not b:
            return [r for _s, _n, r in a]
        if not a:
            return [r for _s, _n, r in b]
        return [r for _s, _n, r in heapq.merge(a, b, key=lambda x: x[0])]

    def close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()


@dataclass
class LogStop:
    """Why and where a log stopped before its end."""

    t_s: float  # mission time of the last record in the file's last whole chunk
    reason: str
    lost: int = 0  # records that did not reach the file (known in full once closed)
    lost_by_topic: dict = field(default_factory=dict)

    def text(self, what: str = "log", clock: str = "t") -> str:
        return (f"{what} stopped at {clock}={self.t_s:.2f}s: {self.reason}; {self.lost} "
                f"records lost")


class _PackedChunkIndexes(list):
    """mcap's writer keeps each chunk's index (a ChunkIndex dataclass, 385 bytes) for the
    summary, 1.4 MB an hour at a chunk a second; kept here as the record it encodes to (about
    120 bytes) and written as it is when the file is finished."""

    class _Encoded:
        __slots__ = ("data",)

        def __init__(self, data: bytes):
            self.data = data

        def write(self, stream) -> None:
            stream.write(self.data)

    def append(self, index) -> None:
        from mcap.data_stream import RecordBuilder

        rb = RecordBuilder()
        index.write(rb)
        super().append(rb.end())

    def __iter__(self):
        return (self._Encoded(b) for b in super().__iter__())

    @staticmethod
    def install(writer) -> None:
        """In place of the writer's own list (a private attribute: left alone if a later
        mcap has none by that name, which only costs memory)."""
        name = "_Writer__chunk_indices"
        if isinstance(getattr(writer, name, None), list) and not getattr(writer, name):
            setattr(writer, name, _PackedChunkIndexes())


class _Writer(threading.Thread):
    """The thread that owns the file: takes the queue, writes, closes chunks, finishes."""

    def __init__(self, flog: "FlightLog", stream, mcap_writer):
        super().__init__(name="flightlog-writer", daemon=True)
        self.flog = flog
        self.stream = stream
        self.mcap = mcap_writer
        self.channels: dict[str, int] = {}
        self.schemas: dict[TopicSpec, int] = {}
        self.written: dict[str, int] = {}
        self.pending: dict[str, int] = {}  # written into the chunk not yet on disk
        self.last_t_s = 0.0  # the newest mission time written
        self.flushed_t_s = 0.0  # the newest mission time in a whole chunk on disk
        self.last_flush_t = -math.inf
        self.failure: Optional[LogStop] = None
        self.finished = threading.Event()
        self.end_fields: Optional[dict] = None
        self.taken = 0
        self.done_upto = 0  # the writer is done with the first this many records put
        self.stall_s = 0.0  # test hook: the next write waits this long (a stalled disk)

    def run(self) -> None:
        q = self.flog.queue
        try:
            while True:
                upto = q.put_count  # every record put before this is in the batch or done
                batch = q.take(WRITER_POLL_S)
                if self.failure is None:
                    try:
                        self._write(batch)
                    except Exception as exc:  # noqa: BLE001 - a disk's error stops the log
                        self._fail(exc, batch)
                else:
                    self._lose(batch)
                self.done_upto = upto
                if q.closed and not len(q):
                    break
            if self.failure is None:
                try:
                    self._finish()
                except Exception as exc:  # noqa: BLE001
                    self._fail(exc, [])
        finally:
            self.finished.set()

    def _write(self, batch: list[tuple]) -> None:
        self.taken = 0  # records of the batch handed to the MCAP writer so far
        if self.stall_s > 0:
            time.sleep(self.stall_s)
            self.stall_s = 0.0
        for topic, log_time_ns, t_s, data in batch:
            cid = self.channels.get(topic)
            if cid is None:
                cid = self._channel(topic)
            self.mcap.add_message(cid, log_time_ns, data, log_time_ns)
            self.taken += 1
            self.pending[topic] = self.pending.get(topic, 0) + 1
            if t_s > self.last_t_s:
                self.last_t_s = t_s
            if t_s - self.last_flush_t >= self.flog.flush_interval_s:
                self._flush(t_s)

    def _flush(self, t_s: float) -> None:
        self.mcap.flush()  # the chunk in progress, and the file's buffer, to the disk
        self.last_flush_t = t_s
        self.flushed_t_s = self.last_t_s
        for topic, n in self.pending.items():
            self.written[topic] = self.written.get(topic, 0) + n
        self.pending.clear()

    def _channel(self, topic: str) -> int:
        spec = self.flog.specs.get(topic) or TopicSpec.json(topic)
        sid = self.schemas.get(spec)
        if sid is None:
            sid = self.schemas[spec] = self.mcap.register_schema(
                spec.schema_name, spec.schema_encoding, spec.schema_data)
        cid = self.channels[topic] = self.mcap.register_channel(topic, spec.message_encoding,
                                                                sid)
        return cid

    def _finish(self) -> None:
        self._flush(self.last_t_s)
        dropped = dict(self.flog.queue.dropped)
        record = {"last_t_s": self.last_t_s, "records": dict(self.written),
                  **(self.end_fields or {})}
        if dropped:
            record["dropped"] = dropped
        self._write([(END_TOPIC, self.flog.log_time_ns(self.last_t_s), self.last_t_s,
                      encode_json(record, self.last_t_s))])
        self.mcap.finish()
        self.stream.close()

    def _fail(self, exc: Exception, batch: list[tuple]) -> None:
        reason = (f"{exc.strerror} ({self.flog.path})" if isinstance(exc, OSError)
                  and exc.strerror else f"{type(exc).__name__}: {exc}")
        stop = LogStop(self.flushed_t_s, reason)
        self.failure = stop
        # lost: the chunk that did not reach the disk, and the batch's records after it
        self._lose([(topic,) for topic, n in self.pending.items() for _ in range(n)])
        self.pending.clear()
        self._lose(batch[self.taken:])
        try:
            self.stream.close()  # flushes what it still holds if it can; closes the file
        except Exception:  # noqa: BLE001 - the disk is gone: the descriptor is closed anyway
            pass
        self.flog.stopped = stop

    def _lose(self, batch: list[tuple]) -> None:
        self.flog._count_lost(self.failure, [rec[0] for rec in batch])


class FlightLog:
    """`write(topic, t_s, payload)`; `close()` finishes the file.

    path None: no file, the live channels only. `context`: the foxglove Context of the live
    view (one is made on first use; records go to it when `mirror` is set, always without a
    file). `realtime`: never wait on a full queue (drop, count); `decimals`: round floats."""

    def __init__(self, path: Optional[str], flush_interval_s: float = 1.0,
                 context=None, anchor_wall_s: Optional[float] = None, *,
                 realtime: bool = False, queue_bytes: int = QUEUE_BYTES,
                 decimals: Optional[int] = None):
        self.path = path
        self._context = context
        self.mirror = path is None or context is not None
        self.anchor_wall_ns = int((time.time() if anchor_wall_s is None else anchor_wall_s)
                                  * 1e9)
        self.flush_interval_s = flush_interval_s
        self.realtime = realtime
        self.decimals = decimals
        self.queue = RecordQueue(queue_bytes)
        self.specs: dict[str, TopicSpec] = {}
        self._live: dict[str, Any] = {}
        self._submitted: dict[str, int] = {}
        self._last_t_s = 0.0
        self.stopped: Optional[LogStop] = None
        self._lost_lock = threading.Lock()
        self.closed = False
        self._writer: Optional[_Writer] = None
        if path is not None:
            self._open(path)

    def _open(self, path: str) -> None:
        """Open the file now (a path that cannot be opened raises OSError here, before any
        flight), write its header and start the writer thread."""
        from mcap.writer import CompressionType, IndexType, Writer

        _zstd_at_level(ZSTD_LEVEL)
        stream = open(path, "wb")
        try:
            w = Writer(stream, chunk_size=4 << 20, compression=CompressionType.ZSTD,
                       index_types=IndexType.CHUNK)
            _PackedChunkIndexes.install(w)
            w.start(profile="", library="coop-load flightlog")
            w.add_metadata("coop_load", {
                "format": LOG_FORMAT,
                "log_time": "wall clock of mission time 0 plus the mission time, ns",
                "mission_time_field": "t_s"})
        except Exception:
            stream.close()
            raise
        self._writer = _Writer(self, stream, w)
        self._writer.start()

    # ------------------------------------------------------------------ the caller's side
    @property
    def context(self):
        """The live view's foxglove Context (made on first use)."""
        if self._context is None:
            import foxglove

            self._context = foxglove.Context()
        return self._context

    @property
    def has_file(self) -> bool:
        return self._writer is not None

    def anchor(self, wall_s_at_mission_zero: float) -> None:
        """From now on, mission time 0 is this wall-clock time (fly: when its clock starts)."""
        self.anchor_wall_ns = int(wall_s_at_mission_zero * 1e9)

    def log_time_ns(self, t_s: float) -> int:
        return max(0, self.anchor_wall_ns + int(round(t_s * 1e9)))

    def channel(self, topic: str, schema: Optional[dict] = None):
        """The live view's JSON channel of a topic (made on first use; its schema also
        names the topic in the file)."""
        ch = self._live.get(topic)
        if ch is None:
            from foxglove import Channel

            spec = self.specs.setdefault(topic, TopicSpec.json(topic, schema))
            ch = Channel(topic, schema=json.loads(spec.schema_data), context=self.context)
            self._live[topic] = ch
        return ch

    def declare(self, topic: str, spec: TopicSpec) -> None:
        """A topic's schema, before its first record (JSON topics get theirs by default)."""
        self.specs.setdefault(topic, spec)

    def write(self, topic: str, t_s: float, payload: dict, essential: bool = True,
              to_file: bool = True) -> None:
        """A JSON record: to the file (queued) and, when mirrored, to the live view."""
        if self.closed:
            return
        data = encode_json(payload, t_s, self.decimals)
        if self.mirror:
            self.channel(topic).log(data, log_time=self.log_time_ns(t_s))
        if to_file:
            self._submit(topic, t_s, data, essential)

    def log_bytes(self, topic: str, t_s: float, data: bytes, essential: bool = False) -> None:
        """An encoded record (the scene's protobuf) to the file; `declare` its topic first."""
        if not self.closed:
            self._submit(topic, t_s, data, essential)

    def _submit(self, topic: str, t_s: float, data: bytes, essential: bool) -> None:
        if self._writer is None:
            return
        self._submitted[topic] = self._submitted.get(topic, 0) + 1
        if t_s > self._last_t_s:
            self._last_t_s = float(t_s)
        stop = self.stopped
        if stop is not None:  # the disk failed: counted, not queued
            self._count_lost(stop, (topic,))
            return
        self.queue.put((topic, self.log_time_ns(t_s), float(t_s), data),
                       len(data) + RECORD_OVERHEAD_B, essential, block=not self.realtime)

    def _count_lost(self, stop: LogStop, topics) -> None:
        """Both threads count lost records (the writer what it held, the caller what comes
        after): one lock."""
        with self._lost_lock:
            for topic in topics:
                stop.lost_by_topic[topic] = stop.lost_by_topic.get(topic, 0) + 1
            stop.lost = sum(stop.lost_by_topic.values())

    # ------------------------------------------------------------------ state
    @property
    def dropped(self) -> dict[str, int]:
        """Records dropped from a full queue, per topic (realtime only)."""
        return dict(self.queue.dropped)

    def incomplete(self) -> bool:
        """The file misses records that matter: it stopped, or essential records were
        dropped from a full queue (the scene and the plot series dropped do not count)."""
        return self.stopped is not None or self.queue.dropped_essential > 0

    def summary(self, what: str = "log", clock: str = "t") -> Optional[str]:
        """One line for the user when the log is not whole, else None: "log stopped at
        t=...s: <reason>; N records lost", or the records a slow disk made it drop."""
        if self.stopped is not None:
            return self.stopped.text(what, clock)
        dropped = self.queue.dropped
        if dropped:
            n = sum(dropped.values())
            by = ", ".join(f"{t} {k}" for t, k in sorted(dropped.items()))
            return (f"{what}: {n} records dropped while the disk was slow (queue full: "
                    f"{by}); the rest is in the file")
        return None

    def wait_written(self, timeout_s: float = 5.0) -> bool:
        """Wait until the writer has handed everything queued so far to the MCAP writer
        (tests: what a crash leaves is then the file's whole chunks). True when it has."""
        if self._writer is None:
            return True
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self._writer.done_upto >= self.queue.put_count or self.stopped:
                return True
            time.sleep(0.01)
        return False

    def stall_writer_for_test(self, seconds: float) -> None:
        """Test hook: the writer's next write waits `seconds`, as on a stalled disk."""
        if self._writer is not None:
            self._writer.stall_s = float(seconds)

    def close(self, **end) -> None:
        """Finish the file: the queue written out, then (the writer healthy) the /end record
        (the last mission time written, the records per topic, those dropped, and `end`'s
        fields) and the MCAP summary. A disk that failed leaves the file as far as it got,
        without /end; one that does not take the rest within CLOSE_TIMEOUT_S leaves it cut
        there. Never raises for the disk's sake."""
        if self.closed:
            return
        self.closed = True
        w = self._writer
        if w is None:
            return
        w.end_fields = end
        self.queue.close()
        if not w.finished.wait(CLOSE_TIMEOUT_S) and self.stopped is None:
            stop = LogStop(w.flushed_t_s, f"the disk did not take the last records within "
                           f"{CLOSE_TIMEOUT_S:.0f} s ({self.path})")
            self.stopped = stop
            self._count_lost(stop, [t for t, n in w.pending.items() for _ in range(n)])
            stop.lost += len(self.queue)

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
