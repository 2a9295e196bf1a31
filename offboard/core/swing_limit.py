"""The mission's swing limit (control.swing_limit_deg), checked tick by tick (pure).

`offboard sim` checks the true state (offboard.sim.lockstep); `offboard fly` checks the mocap
estimate with `SwingLimit`, which says once per excursion past the limit which cable and how
far, so a swing that hovers about the limit is one failure, not fifty a second.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

__all__ = ["largest_angle_deg", "SwingLimit", "REARM_SHARE"]

REARM_SHARE = 0.8   # an excursion ends once every cable is back under this share of the limit


def largest_angle_deg(rho, rho_ref) -> tuple[float, int]:
    """(the largest angle, deg, between rho_i and rho_ref_i over the cables, its cable index),
    in plain floats: the swing of one instant (metrics.swing_angle_deg for a series)."""
    worst, which = 0.0, 0
    for i, (a, b) in enumerate(zip(rho, rho_ref)):
        na = max(math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), 1e-9)
        nb = max(math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]), 1e-9)
        c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb)
        angle = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        if angle > worst:
            worst, which = angle, i
    return worst, which


class SwingLimit:
    """Past `limit_deg`: `update` returns (swing deg, cable index) once, then None until every
    cable is back under REARM_SHARE of the limit (the excursion over) and past it again."""

    def __init__(self, limit_deg: float):
        if not limit_deg > 0.0:
            raise ValueError(f"swing limit {limit_deg} deg: expected > 0")
        self.limit_deg = float(limit_deg)
        self.over = False
        self.excursions = 0

    def update(self, rho: Sequence, rho_ref: Sequence) -> Optional[tuple[float, int]]:
        swing, which = largest_angle_deg(rho, rho_ref)
        if self.over:
            if swing < REARM_SHARE * self.limit_deg:
                self.over = False
            return None
        if swing > self.limit_deg:
            self.over = True
            self.excursions += 1
            return swing, which
        return None

    def on_tick(self, tick, estimate) -> Optional[tuple[float, int]]:
        """`update` on a control tick's estimate (runner.Tick, runner.SystemEstimate) while the
        load hangs and every body is seen; otherwise out of scope (`reset`) and None."""
        if (tick.load_on_floor or not tick.vehicle_refs or estimate.load.stale
                or any(v.stale for v in estimate.vehicles)):
            self.reset()
            return None
        lx, ly, lz = estimate.load.position_m
        rho = [(lx - p[0], ly - p[1], lz - p[2])
               for p in (v.position_m for v in estimate.vehicles)]
        return self.update(rho, [r.rho_m for r in tick.vehicle_refs])

    def reset(self) -> None:
        """Out of the check's scope (the load on the floor, stale, landing): a later swing
        past the limit is a new excursion."""
        self.over = False
