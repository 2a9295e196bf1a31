"""`offboard replay LOG --live [HOST:PORT] [--pace X]`: a flight log played to Foxglove.

Reads the log's JSON records (either log format, see offboard.analysis.flightlog), rebuilds
the scene and the series from each /tick (and the /truth of the same instant, when the log
has one) with the same functions the live view uses, and serves them, with the log's /tick,
/truth, /event, /mission and /status records, at `pace` times the speed they were flown. A log
written before the scene existed replays as a scene too. Nothing to control: no services.
"""

from __future__ import annotations

import sys
import time
from typing import Optional

from ..analysis.flightlog import FlightLog, read_log
from .scene import SceneSetup
from .session import LiveSession

REPLAYED = ("/mission", "/tick", "/truth", "/event", "/status", "/plant")


class ReplayError(ValueError):
    pass


def load_records(path: str) -> tuple[list[tuple[str, float, dict]], SceneSetup]:
    records = [(topic, t, msg) for topic, t, msg in read_log(path) if topic in REPLAYED]
    ticks = [msg for topic, _t, msg in records if topic == "/tick" and msg.get("vehicles")]
    if not ticks:
        raise ReplayError(f"{path}: no /tick messages (not a flight log of offboard sim or "
                          f"fly, or cut before the first tick)")
    mission = next((m for topic, _t, m in records if topic == "/mission"), {})
    plant = next((m for topic, _t, m in records if topic == "/plant"), None)
    setup = SceneSetup.from_log(mission, plant, n_vehicles=len(ticks[0]["vehicles"]))
    records.sort(key=lambda r: r[1])  # stable: a tick's /tick before its /truth
    return records, setup


def replay(path: str, address: tuple[str, int], pace: float = 1.0, repeat: bool = False,
           stream=sys.stderr, clock=time.monotonic, sleep=time.sleep) -> int:
    """Play the log; returns the number of ticks played (last pass)."""
    if not pace > 0:
        raise ReplayError(f"--pace must be above 0 (got {pace:g})")
    records, setup = load_records(path)
    name = next((m.get("name") for topic, _t, m in records if topic == "/mission"), None)
    flog = FlightLog(None)
    session = LiveSession(flog, setup, address=address, handler=None, stream=stream,
                          name=f"offboard replay {name or path}")
    t_first, t_last = records[0][1], records[-1][1]
    print(f"replaying {path}: {t_last - t_first:.1f} s of mission at {pace:g}x", file=stream,
          flush=True)
    played = 0
    try:
        while True:
            played = _play(records, session, flog, pace, clock, sleep)
            if not repeat:
                return played
            print("replay: from the start", file=stream, flush=True)
    finally:
        session.close()
        flog.close()


def _play(records, session: LiveSession, flog: FlightLog, pace: float, clock, sleep) -> int:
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
            pending_tick = (t, msg)
    if pending_tick is not None:
        session.on_tick(pending_tick[0], pending_tick[1])
        played += 1
    return played
