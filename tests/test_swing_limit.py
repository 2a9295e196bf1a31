"""control.swing_limit_deg tick by tick (offboard.core.swing_limit): the angle, and one report
per excursion."""

import math

import pytest

from offboard.core.swing_limit import REARM_SHARE, SwingLimit, largest_angle_deg

DOWN = (0.0, 0.0, -1.0)


def hanging(deg: float, length_m: float = 1.0):
    a = math.radians(deg)
    return (length_m * math.sin(a), 0.0, -length_m * math.cos(a))


def test_largest_angle_names_the_cable_and_ignores_cable_length():
    angle, which = largest_angle_deg([hanging(5.0, 0.5), hanging(31.0, 2.0)], [DOWN, DOWN])
    assert angle == pytest.approx(31.0) and which == 1
    # a formation's reference leans: the swing is from it, not from the vertical
    angle, which = largest_angle_deg([hanging(30.0)], [hanging(30.0)])
    assert angle == pytest.approx(0.0, abs=1e-6) and which == 0


def test_one_report_per_excursion_rearmed_under_the_share():
    lim = SwingLimit(20.0)
    seen = [lim.update([hanging(d)], [DOWN]) for d in (5, 19, 21, 35, 19, 21, 17, 15)]
    # past 20 at 21: reported once; back under 20 but not under 16 (REARM_SHARE 0.8): the
    # same excursion at 21 again; under 16 at 15: over
    assert REARM_SHARE == 0.8
    assert [s is not None for s in seen] == [False, False, True, False, False, False, False,
                                             False]
    assert seen[2][0] == pytest.approx(21.0) and lim.excursions == 1 and not lim.over
    assert lim.update([hanging(25)], [DOWN])[0] == pytest.approx(25.0)
    assert lim.excursions == 2
    lim.reset()   # the load set down, or lost by mocap: a new excursion after
    assert lim.update([hanging(26)], [DOWN]) is not None and lim.excursions == 3


def test_a_limit_must_be_positive():
    with pytest.raises(ValueError):
        SwingLimit(0.0)
