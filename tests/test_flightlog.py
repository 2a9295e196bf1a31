"""The flight log: MCAP that tools open, and that survives a crash."""

import math

from offboard.analysis.flightlog import FlightLog, read_log


def test_round_trip_and_nan_as_null(tmp_path):
    path = tmp_path / "f.mcap"
    with FlightLog(str(path)) as log:
        log.write("/mission", 0.0, {"name": "demo"})
        for i in range(100):
            log.write("/tick", i * 0.02, {"i": i, "x": (1.0, 2.0, float("nan"))})
    msgs = list(read_log(str(path)))
    assert msgs[0] == ("/mission", 0.0, {"name": "demo", "t_s": 0.0})
    ticks = [m for m in msgs if m[0] == "/tick"]
    assert len(ticks) == 100
    assert ticks[-1][2] == {"i": 99, "x": [1.0, 2.0, None], "t_s": 99 * 0.02}
    assert math.isclose(ticks[-1][1], 99 * 0.02)


def test_crash_loses_at_most_the_last_second(tmp_path):
    """A writer that is never closed (process killed): what was flushed reads back."""
    path = tmp_path / "crash.mcap"
    log = FlightLog(str(path), flush_interval_s=0.5)
    for i in range(500):  # 10 s at 50 Hz
        log.write("/tick", i * 0.02, {"i": i})
    assert log.wait_written()  # the writer thread has taken the queue (a crash loses that)
    # no close(): simulate a crash by copying the bytes on disk now, cut mid-record
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-7])
    ticks = [p["i"] for topic, _, p in read_log(str(cut)) if topic == "/tick"]
    assert ticks == list(range(len(ticks)))
    assert ticks[-1] * 0.02 >= 10.0 - 0.02 - 1.0
    log.close()
