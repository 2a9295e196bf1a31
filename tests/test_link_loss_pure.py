"""The pure pieces of link-loss handling: MAVSDK log summary, PX4's offboard-loss policy from
its parameters, and the per-vehicle link watch (no sockets, no clock: times passed in)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional

import pytest

from offboard.flight.linkwatch import LinkWatch
from offboard.flight.log_summary import LogSummary, line_kind
from offboard.flight.px4_failsafe import offboard_loss_policy

ERR = logging.ERROR


# ------------------------------------------------------------------------------ log summary
def feed(summary: LogSummary, t0: float, t1: float, rate_hz: float, source: str, msg: str):
    out, n = [], int(round((t1 - t0) * rate_hz))
    for k in range(n):
        out += summary.add(t0 + k / rate_hz, source, ERR, msg)
    return out


def test_a_repeating_line_gives_first_counts_and_recovered_not_every_copy():
    s = LogSummary(report_every_s=5.0, quiet_after_s=3.0)
    reports = feed(s, 0.0, 30.0, 50.0, "q1", "Sending message failed")  # 1500 lines
    reports += s.poll(30.0) + s.poll(33.5)
    whats = [r.what for r in reports]
    assert whats[0] == "first" and reports[0].text == "q1: MAVSDK ERROR: Sending message failed"
    assert whats.count("first") == 1 and whats[-1] == "recovered"
    counts = [r for r in reports if r.what == "count"]
    assert 5 <= len(counts) <= 6                          # one every 5 s
    assert sum(r.count for r in counts[-1:]) <= 1500
    rec = reports[-1]
    assert rec.count == 1500 and rec.duration_s == pytest.approx(30.0 - 0.02)
    assert "recovered after 30.0 s" in rec.text and "1500 lines" in rec.text
    assert len(reports) <= 8   # out of 1500 lines


def test_per_vehicle_and_per_kind_numbers_masked():
    s = LogSummary(5.0, 3.0)
    r = []
    for k, n in enumerate((5, 4, 3, 2, 1)):
        r += s.add(0.5 * k, "q1", logging.WARNING, f"Sending again, retries to do: {n}")
    r += s.add(0.1, "q2", logging.WARNING, "Sending again, retries to do: 5")
    assert [(x.source, x.what) for x in r] == [("q1", "first"), ("q2", "first")]
    assert line_kind("Sending again, retries to do: 3") == "Sending again, retries to do: #"
    done = s.poll(10.0)
    assert [(x.source, x.what, x.count) for x in done] == [("q1", "recovered", 5)]


def test_a_one_off_line_is_reported_once_and_a_line_still_failing_at_the_end_is_said():
    s = LogSummary(5.0, 3.0)
    assert [x.what for x in s.add(0.0, "mavsdk", logging.INFO, "MAVSDK version: v4.1.0")] == \
        ["first"]
    assert s.poll(10.0) == []           # no "recovered" for a line seen once
    feed(s, 10.0, 12.0, 20.0, "q2", "Sending message failed")
    end = s.flush(12.5)
    assert [(x.what, x.source) for x in end] == [("ongoing", "q2")]
    assert "still failing at the end" in end[0].text and end[0].count == 40
    assert s.flush(13.0) == []


def test_the_line_coming_back_after_recovery_is_a_first_occurrence_again():
    s = LogSummary(5.0, 3.0)
    feed(s, 0.0, 1.0, 10.0, "q1", "Sending message failed")
    assert [x.what for x in s.poll(5.0)] == ["recovered"]
    again = s.add(6.0, "q1", ERR, "Sending message failed")
    assert [x.what for x in again] == ["first"]


# ------------------------------------------------------------------------------ PX4 policy
def test_new_px4_com_obl_rc_act_names_the_action():
    p = offboard_loss_policy({"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4.0}, (1, 15, 0))
    assert p.lands and p.timeout_s == 1.0
    assert p.describe() == ("PX4 leaves OFFBOARD 1.0 s after the last setpoint it got "
                            "(COM_OF_LOSS_T) and lands (COM_OBL_RC_ACT=4: Land mode)")
    hold = offboard_loss_policy({"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5}, (1, 14, 0))
    assert hold.action == "Hold mode" and "holds where it is" in hold.describe()
    assert offboard_loss_policy({"COM_OBL_RC_ACT": 7}, (1, 15, 0)).action == "Disarm"
    assert offboard_loss_policy({"COM_OBL_RC_ACT": 0}, (1, 15, 0)).action == "Position mode"


def test_old_px4_uses_com_obl_act_without_rc_and_names_both():
    p = offboard_loss_policy({"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 0, "COM_OBL_ACT": 1},
                             (1, 12, 3))
    assert p.action == "Hold mode"
    assert "COM_OBL_ACT=1: Hold mode without RC" in p.params
    assert "with RC COM_OBL_RC_ACT=0: Position mode" in p.params
    # version unknown but COM_OBL_ACT answered: an older PX4
    assert offboard_loss_policy({"COM_OBL_ACT": 0, "COM_OBL_RC_ACT": 7}, None).action == \
        "Land mode"
    # a newer PX4 that still answered COM_OBL_ACT: COM_OBL_RC_ACT rules
    assert offboard_loss_policy({"COM_OBL_ACT": 1, "COM_OBL_RC_ACT": 4}, (1, 16, 0)).lands


def test_unread_parameters_say_so():
    p = offboard_loss_policy({"COM_OF_LOSS_T": None, "COM_OBL_RC_ACT": None})
    assert p.timeout_s is None and p.action == "unknown"
    assert "not read" in p.describe()


# ------------------------------------------------------------------------------ link watch
@dataclass
class Snap:
    age_s: float = 0.02
    flight_mode: str = "OFFBOARD"
    is_offboard: bool = True
    armed: Optional[bool] = True
    landed_state: str = "IN_AIR"
    position_enu_m: Optional[tuple] = (0.0, 0.0, 1.0)
    position_age_s: float = 0.02
    mode_age_s: Optional[float] = None   # heartbeats: at 1 Hz, never fresher than the rest

    def __post_init__(self):
        if self.mode_age_s is None:
            self.mode_age_s = max(self.age_s, 0.5)


def test_lost_after_the_silence_back_and_mode_changes_reported():
    w = LinkWatch(["q1", "q2"], lost_after_s=2.0)
    w.policies[0] = offboard_loss_policy({"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4},
                                         (1, 15, 0))
    assert w.update(1.0, [Snap(1.99), Snap()], {0, 1}) == []
    ch = w.update(10.0, [Snap(2.0), Snap()], {0, 1})
    assert [(c.kind, c.name) for c in ch] == [("lost", "q1")]
    assert w.is_lost(0) and not w.is_lost(1) and not w.all_lost
    assert ch[0].text.startswith("vehicle q1 link lost at t=10.00 s: nothing heard for 2.0 s")
    assert "the app can no longer command q1" in ch[0].text and "lands" in ch[0].text
    assert w.update(11.0, [Snap(3.0), Snap()], {1}) == []          # still lost: said once
    # telemetry again but no heartbeat yet: its mode is the cache from before: not back yet
    assert w.update(11.5, [Snap(0.01, mode_age_s=3.5), Snap()], {1}) == []
    back = w.update(12.0, [Snap(0.01), Snap()], {1})
    assert [c.kind for c in back] == ["back"]
    assert "still in OFFBOARD: the failsafe course stands" in back[0].text
    assert back[0].data["silent_s"] == pytest.approx(12.0 - 0.01 - 8.0)
    mode = w.update(13.0, [Snap(flight_mode="LAND", is_offboard=False), Snap()], {1})
    assert [c.kind for c in mode] == ["mode"] and "offboard-loss failsafe" in mode[0].text
    assert w.update(13.5, [Snap(flight_mode="LAND", is_offboard=False), Snap()], {1}) == []
    assert w.outcome() == "aborted: q1 link lost at t=10.00 s"


def test_every_link_lost_and_still_lost_at_the_end():
    w = LinkWatch(["q1", "q2"], lost_after_s=1.0)
    ch = w.update(5.0, [Snap(1.2, position_age_s=1.2), Snap(1.1)], {0, 1})
    assert [c.kind for c in ch] == ["lost", "lost"] and w.all_lost
    assert "at z=1.00 m 1.2 s ago" in ch[0].text and "at z=1.00 m)" in ch[1].text
    end = w.still_lost(20.0, [Snap(16.0), Snap(16.0)])
    assert [c.kind for c in end] == ["still_lost"] * 2
    assert "not seen disarmed" in end[0].text
    assert w.outcome() == "aborted: q1, q2 link lost at t=5.00 s"


def test_a_vehicle_never_heard_or_out_of_offboard_is_described_as_it_was():
    w = LinkWatch(["q1"], lost_after_s=1.0)
    ch = w.update(3.0, [Snap(math.inf, flight_mode="HOLD", is_offboard=False)], set())
    assert "nothing heard ever" in ch[0].text and "already out of OFFBOARD" in ch[0].text
    with pytest.raises(ValueError):
        LinkWatch(["q1"], 0.0)
