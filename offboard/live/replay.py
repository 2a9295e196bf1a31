"""`offboard replay LOG --live [HOST:PORT] [--pace X]`: a flight log played to Foxglove.

Reads the log's JSON records (either log format, see offboard.analysis.flightlog), rebuilds
the scene and the series from each /tick (and the /truth of the same instant, when the log
has one) with the same functions the live view uses, and serves them, with the log's /tick,
/truth, /event, /mission and /status records, at `pace` times the speed they were flown. A log
written before the scene existed replays as a scene too. Nothing to control: no services.

A flight flown on the plant (`offboard fly --sitl`) has the plant's true state in a log of its
own (LOG.truth.mcap, found by itself, or `truth_path`): its samples, matched to the ticks by
mission time, give the scene the true positions and attitudes and the cables' tensions
(/tension source "plant").
"""

from __future__ import annotations

import sys
import time
from typing import Optional

import os

from ..analysis.flightlog import FlightLog, read_log
from ..analysis.logread import LogReader, LogStatus, NotAFlightLog
from .scene import SceneSetup
from .session import LiveSession

REPLAYED = ("/mission", "/tick", "/truth", "/event", "/status", "/plant")
MATCH_S = 0.03  # a plant truth sample this close to a tick's mission time is that tick's


class ReplayError(ValueError):
    pass


def load_records(path: str) -> tuple[list[tuple[str, float, dict]], SceneSetup, LogStatus]:
    """The records to play, the scene, and whether the log is whole. ReplayError for a file
    that is not a flight log or has no tick to play."""
    try:
        reader = LogReader(path)
        records = [(topic, t, msg) for topic, t, msg in reader if topic in REPLAYED]
        status = reader.status()
    except NotAFlightLog as exc:
        raise ReplayError(str(exc)) from None
    ticks = [msg for topic, _t, msg in records if topic == "/tick" and msg.get("vehicles")]
    if not ticks:
        raise ReplayError(f"{path}: no /tick messages: nothing to replay"
                          + ("" if status.complete else f" ({status.why})"))
    mission = next((m for topic, _t, m in records if topic == "/mission"), {})
    plant = next((m for topic, _t, m in records if topic == "/plant"), None)
    setup = SceneSetup.from_log(mission, plant, n_vehicles=len(ticks[0]["vehicles"]))
    records.sort(key=lambda r: r[1])  # stable: a tick's /tick before its /truth
    return records, setup, status


def plant_truth(path: str, records, truth_path: Optional[str] = None) -> dict[float, dict]:
    """The plant's truth samples of a `fly --sitl` log, keyed by the ticks' mission times.
    A `truth_path` the user named that holds no truth for these ticks is a ReplayError (not
    the estimate shown as if it were the truth); the guessed LOG.truth.mcap is best effort."""
    named = truth_path is not None
    if truth_path is None:
        mode = next((m.get("mode") for topic, _t, m in records if topic == "/mission"), None)
        guess = path + ".truth.mcap"
        if mode != "fly" or not os.path.exists(guess):
            return {}
        truth_path = guess
    times, samples = [], []
    for topic, _t, msg in read_log(truth_path):
        if topic == "/truth" and isinstance(msg.get("mission_t_s"), (int, float)):
            times.append(float(msg["mission_t_s"]))
            samples.append(msg)
    out: dict[float, dict] = {}
    if not times:
        if named:
            raise ReplayError(f"--truth {truth_path}: no plant truth in it (a truth log is "
                              f"what `offboard fly --sitl` writes beside its log: "
                              f"LOG.truth.mcap)")
        return out
    k = 0
    for t in sorted(t for topic, t, _m in records if topic == "/tick"):  # both in order
        while k + 1 < len(times) and abs(times[k + 1] - t) <= abs(times[k] - t):
            k += 1
        if abs(times[k] - t) <= MATCH_S:
            out[t] = samples[k]
    if named and not out:
        raise ReplayError(f"--truth {truth_path}: none of its {len(times)} samples falls on "
                          f"this log's ticks (the truth of another flight?)")
    return out


def replay(path: str, address: tuple[str, int], pace: float = 1.0, repeat: bool = False,
           truth_path: Optional[str] = None, stream=None, clock=time.monotonic,
           sleep=time.sleep) -> tuple[int, LogStatus]:
    """Play the log; returns the number of ticks played (last pass) and the log's status (a
    log cut short is played as far as it goes, and said so first)."""
    if not pace > 0:
        raise ReplayError(f"--pace must be above 0 (got {pace:g})")
    stream = sys.stderr if stream is None else stream  # the one of the call, not the import
    records, setup, status = load_records(path)
    if not status.complete:
        print(f"replay: {status.line()}; playing what it holds", file=stream, flush=True)
    plant = plant_truth(path, records, truth_path)
    name = next((m.get("name") for topic, _t, m in records if topic == "/mission"), None)
    flog = FlightLog(None)
    session = LiveSession(flog, setup, address=address, handler=None, stream=stream,
                          tension_source="plant" if plant else "sim",
                          name=f"offboard replay {name or path}")
    if plant:
        print(f"replay: the plant's true state from its truth log ({len(plant)} ticks matched)",
              file=stream, flush=True)
    t_first, t_last = records[0][1], records[-1][1]
    print(f"replaying {path}: {t_last - t_first:.1f} s of mission at {pace:g}x", file=stream,
          flush=True)
    played = 0
    try:
        while True:
            played = _play(records, session, flog, pace, clock, sleep, plant)
            if not repeat:
                return played, status
            print("replay: from the start", file=stream, flush=True)
    finally:
        session.close()
        flog.close()


def _play(records, session: LiveSession, flog: FlightLog, pace: float, clock, sleep,
          plant: dict) -> int:
    t0 = records[0][1]
    flog.anchor(time.time() - t0)  # log times: now, as if flown now
    wall0 = clock()
    pending_tick: Optional[tuple[float, dict]] = None
    played = 0
    for i, (topic, t, msg) in enumerate(records):
        ahead = wall0 + (t - t0) / pace - clock()
        if ahead > 0:
            if pending_tick is not None:  # no /truth came with it: show it as it was
                session.on_tick(pending_tick[0], pending_tick[1])
                played += 1
                pending_tick = None
            sleep(ahead)
        if topic == "/truth" and pending_tick is not None and \
                abs(pending_tick[0] - t) < 1e-6:
            flog.write(topic, t, msg)
            session.on_tick(pending_tick[0], pending_tick[1], msg)
            played += 1
            pending_tick = None
            continue
        if pending_tick is not None:
            session.on_tick(pending_tick[0], pending_tick[1])
            played += 1
            pending_tick = None
        flog.write(topic, t, msg)
        if topic == "/tick" and msg.get("vehicles"):
            if t in plant:  # a flight on the plant: its truth, from its own log
                session.on_tick(t, msg, plant[t])
                played += 1
            else:
                pending_tick = (t, msg)
    if pending_tick is not None:
        session.on_tick(pending_tick[0], pending_tick[1])
        played += 1
    return played
