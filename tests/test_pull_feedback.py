"""Cable pull feedback (gains.cable_pull_feedback) in the lockstep sim: what it buys a heavy
load on a short cable, and what it costs on a long one (why it is tuned, not fixed)."""

from offboard.mission.gains_file import lay_gains
from offboard.studies.tune.draws import pendulum_period_s, search_draws
from offboard.studies.tune.evaluate import Job, fly
from offboard.studies.tune.grid import grid_mission


def _settles(L, feedback):
    """Poke and step settle (T_pend) of the robustness grid point (one vehicle, 0.2 kg on
    0.5 kg, cable L) with the shipped gains, on the declared rig."""
    data = lay_gains(grid_mission(1, L, 0.2), {"gains": {"cable_pull_feedback": feedback}})
    declared = search_draws(1, 1, 0)[0]
    f = fly(Job((0, 0, 0), data, declared.as_dict(), pendulum_period_s(L)))
    assert f.ok, f.failures
    return f.items["poke1"] * 1.0, f.items["step1"] * 1.5    # items: over targets 1, 1.5 T


def test_pull_feedback_halves_a_heavy_short_pendulums_settle():
    poke0, step0 = _settles(0.5, 0.0)
    poke1, step1 = _settles(0.5, 1.0)
    assert poke0 > 1.6 and poke1 < 1.0          # measured 1.79 and 0.86 T_pend
    assert step1 < 0.8 * step0                  # 3.15 and 2.27 T_pend


def test_pull_feedback_is_slower_on_a_long_heavy_pendulum():
    poke0, _ = _settles(2.0, 0.0)
    poke1, _ = _settles(2.0, 1.0)
    assert poke1 > 1.3 * poke0                  # measured 0.60 and 0.92 T_pend

