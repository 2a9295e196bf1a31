"""The live session's pieces without sockets: the sim's pacing on an injected clock, the
operator's commands handed from another thread to the flight's own, the sim's answers."""

from __future__ import annotations

import threading

import pytest

from offboard.analysis.flightlog import FlightLog
from offboard.live.scene import SceneSetup
from offboard.live.server import Commands
from offboard.live.session import LiveSession, SimObserver

SETUP = SceneSetup(("q1",), (1.0,), 0.022, (-2.5, -2.5, -0.3), (2.5, 2.5, 3.0))
TICK = {"task": "hold", "kind": "hold", "swing_on": False, "swing_requested": False,
        "load_ref_m": [0, 0, 1], "load_est_m": [0, 0, 1],
        "vehicles": [{"setpoint": [0, 0, 0, 0.5], "ref_m": [0, 0, 2], "rho_ref_m": [0, 0, -1],
                      "est_m": [0, 0, 2]}]}


class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.slept = []

    def __call__(self):
        return self.now

    def sleep(self, s):
        self.slept.append(s)
        self.now += s


def test_pace_holds_mission_time_to_x_times_the_wall_clock():
    clock = FakeClock()
    obs = SimObserver(LiveSession(FlightLog(None), SETUP), pace=0.5, clock=clock,
                      sleep=clock.sleep)
    for k in range(101):  # 2 s of mission; the sim itself takes 1 ms a tick
        obs.on_tick(None, k * 0.02, dict(TICK), None)
        clock.now += 0.001
    assert clock.now - 100.0 == pytest.approx(2.0 / 0.5, abs=0.01)
    assert obs.session.feed.scenes == 51  # 25 Hz of mission time
    with pytest.raises(ValueError, match="pace"):
        SimObserver(None, pace=0.0)


def test_commands_run_in_the_owners_thread_at_its_next_drain():
    ran_in = []
    cmds = Commands(lambda req: ran_in.append(threading.current_thread().name) or
                    {"ok": True, "echo": req["cmd"]}, timeout_s=5.0)
    answers = []
    t = threading.Thread(target=lambda: answers.append(cmds.submit({"cmd": "land"})),
                         name="sdk")
    t.start()
    while cmds.drain() == 0:  # the flight's loop, tick after tick
        pass
    t.join(5)
    assert answers == [{"ok": True, "echo": "land"}]
    assert ran_in == [threading.current_thread().name]
    failing = Commands(lambda req: 1 / 0)
    threading.Timer(0.05, failing.drain).start()
    assert failing.submit({"cmd": "x"})["ok"] is False
    slow = Commands(lambda req: {"ok": True}, timeout_s=0.05)
    assert "no answer" in slow.submit({"cmd": "status"})["error"]  # nobody drains
    slow.close()
    assert slow.submit({"cmd": "status"}) == {"ok": False, "error": "the flight is over"}


def test_the_sims_answers():
    obs = SimObserver(None)
    assert obs.handle({"cmd": "swing", "on": True})["ok"] is False  # not started

    class Runner:
        def __init__(self):
            self.calls = []

        def set_swing_control(self, on, t, source):
            self.calls.append(("swing", on, t, source))

        def request_land(self, t, reason):
            self.calls.append(("land", t, reason))

    class Sim:
        runner = Runner()
        aborted = None

        def request_abort(self, text):
            self.aborted = text

    obs.session = LiveSession(FlightLog(None), SETUP)
    obs.sim, obs.t_s = Sim(), 3.0
    assert obs.handle({"cmd": "swing", "on": True}) == {"ok": True, "swing_control": True}
    assert obs.handle({"cmd": "land"}) == {"ok": True}
    assert obs.sim.runner.calls == [("swing", True, 3.0, "operator"),
                                    ("land", 3.0, "operator (live view land)")]
    assert obs.handle({"cmd": "abort"}) == {"ok": True} and "stops" in obs.sim.aborted
    with pytest.raises(ValueError, match="unknown command"):
        obs.handle({"cmd": "fly"})
