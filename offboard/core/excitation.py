"""Roll and pitch doublets added to the attitude setpoints during a hold (pure).

For system identification (`offboard identify`): a doublet is +A for `half_s`, then -A for
`half_s`, on roll, a rest, the same on pitch, a rest; repeated while the hold lasts. A doublet
has no net tilt impulse, so the vehicle (and the load) are pushed and pulled back rather than
sent off; the position loop sees it as a disturbance and holds on.
"""

from __future__ import annotations

import math

REST_S = 1.5  # between doublets: the attitude settles, the load swings a little
START_S = 1.0  # after the hold begins (the move into it has settled)
END_MARGIN_S = 1.0  # quiet before the hold ends


def doublet_offsets_rad(t_task_s: float, duration_s: float, amplitude_rad: float,
                        half_s: float) -> tuple[float, float]:
    """(roll, pitch) to add at `t_task_s` into a hold of `duration_s`; (0, 0) outside."""
    if amplitude_rad <= 0.0 or half_s <= 0.0:
        return 0.0, 0.0
    t = t_task_s - START_S
    if t < 0.0 or t_task_s > duration_s - END_MARGIN_S:
        return 0.0, 0.0
    one = 2.0 * half_s + REST_S  # one axis: +A, -A, rest
    k, s = divmod(t, one)
    if s >= 2.0 * half_s:
        return 0.0, 0.0
    value = amplitude_rad if s < half_s else -amplitude_rad
    # a doublet must not be cut by the end of the hold: only whole ones
    if START_S + k * one + 2.0 * half_s > duration_s - END_MARGIN_S:
        return 0.0, 0.0
    return (value, 0.0) if int(k) % 2 == 0 else (0.0, value)


def doublet_count(duration_s: float, half_s: float) -> int:
    """How many whole doublets (roll and pitch together) fit in a hold of `duration_s`."""
    if half_s <= 0.0:
        return 0
    usable = duration_s - END_MARGIN_S - START_S
    one = 2.0 * half_s + REST_S
    return max(0, int(math.floor((usable - 2.0 * half_s) / one)) + 1) if usable >= 2 * half_s \
        else 0
