"""Which vehicles' links are lost, and what that means (pure: snapshots and times in, texts out).

A vehicle's link is lost when nothing has been heard from it (no heartbeat, no telemetry of any
kind) for ``lost_after_s`` (the mission's ``control.link_lost_after_s``). From then on the
application can no longer command it: it sends it no more setpoints, so PX4's own
offboard-loss failsafe takes it over COM_OF_LOSS_T after the last one, with the action its
parameters name (:mod:`offboard.flight.px4_failsafe`), whether the link died both ways or
only from the vehicle. If the link comes back, that is said, with the vehicle's mode, and the
failsafe course stands: a vehicle still in OFFBOARD gets no setpoints again and leaves
OFFBOARD by itself; later mode changes of a vehicle once lost are reported as they come. A
link is back with its first heartbeat after the silence (the mode it reports is then news).

:class:`LinkWatch` keeps that per vehicle; the application acts on the changes it returns
(drops the vehicle's setpoint stream, holds and lands the others, writes the events).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Protocol, Sequence

from offboard.flight.px4_failsafe import OffboardLossPolicy

__all__ = ["LinkChange", "LinkWatch"]

_UNKNOWN = OffboardLossPolicy(None, "unknown", "offboard-loss parameters not read")


class SnapshotLike(Protocol):
    """What is read of `offboard.flight.link.LinkSnapshot`."""

    age_s: float
    flight_mode: str
    is_offboard: bool
    armed: Optional[bool]
    landed_state: str
    position_enu_m: Optional[tuple]
    position_age_s: float
    mode_age_s: float          # since armed / mode were last reported (each heartbeat)


@dataclass(frozen=True)
class LinkChange:
    kind: str          # "lost", "back", "mode", "still_lost"
    index: int
    name: str
    t_s: float
    text: str
    data: dict = field(default_factory=dict)


def _state(s: SnapshotLike) -> str:
    armed = "armed" if s.armed else "disarmed" if s.armed is False else "arming unknown"
    where = ""
    p = s.position_enu_m
    if p is not None and all(math.isfinite(c) for c in p):
        age = s.position_age_s
        where = f", at z={p[2]:.2f} m" + (f" {age:.1f} s ago" if age > 0.5 else "")
    ground = ", on the ground" if s.landed_state == "ON_GROUND" else ""
    return f"{s.flight_mode}, {armed}{where}{ground}"


class LinkWatch:
    def __init__(self, names: Sequence[str], lost_after_s: float):
        if not lost_after_s > 0:
            raise ValueError("lost_after_s must be positive")
        self.names = list(names)
        self.lost_after_s = float(lost_after_s)
        self.policies: dict[int, OffboardLossPolicy] = {}
        self.lost: dict[int, float] = {}        # lost now: index -> time the loss was noticed
        self.first_lost: dict[int, float] = {}  # every vehicle ever lost: the first time
        self._silent_since: dict[int, float] = {}
        self._mode: dict[int, str] = {}         # last mode told, for vehicles once lost
        self.episodes = 0

    def policy(self, i: int) -> OffboardLossPolicy:
        return self.policies.get(i, _UNKNOWN)

    def is_lost(self, i: int) -> bool:
        return i in self.lost

    @property
    def all_lost(self) -> bool:
        return len(self.lost) == len(self.names) > 0

    def update(self, t_s: float, snaps: Sequence[SnapshotLike],
               commanded: set[int]) -> list[LinkChange]:
        """One look at every link at mission time `t_s`. `commanded`: the vehicles the
        application is streaming setpoints to (before this look)."""
        out = []
        for i, s in enumerate(snaps):
            name = self.names[i]
            if i not in self.lost:
                if s.age_s >= self.lost_after_s:
                    out.append(self._lost(t_s, i, name, s, i in commanded))
                elif i in self._mode and s.flight_mode != self._mode[i]:
                    out.append(self._mode_change(t_s, i, name, s))
            elif s.mode_age_s < self.lost_after_s:
                # back once a heartbeat came (its mode and arming are news, not the cache
                # from before the silence): other telemetry may come first
                out.append(self._back(t_s, i, name, s))
        return out

    def _lost(self, t_s, i, name, s, commanded: bool) -> LinkChange:
        self.lost[i] = t_s
        self.first_lost.setdefault(i, t_s)
        self._silent_since[i] = t_s - s.age_s
        self._mode[i] = s.flight_mode
        self.episodes += 1
        pol = self.policy(i)
        if commanded and s.is_offboard and s.armed:
            then = (f"the app can no longer command {name} and sends it no more setpoints; "
                    f"{pol.describe()}")
        elif not s.armed:
            then = f"{name} was not armed"
        else:
            then = f"{name} was already out of OFFBOARD, flown by PX4"
        silent = "nothing heard ever" if math.isinf(s.age_s) else \
            f"nothing heard for {s.age_s:.1f} s (link_lost_after_s {self.lost_after_s:g} s)"
        text = (f"vehicle {name} link lost at t={t_s:.2f} s: {silent} (last seen "
                f"{_state(s)}): {then}")
        return LinkChange("lost", i, name, t_s, text, {
            "silent_s": s.age_s, "mode": s.flight_mode, "armed": s.armed,
            "commanded": commanded, "timeout_s": pol.timeout_s, "px4_action": pol.action,
            "px4_params": pol.params})

    def _back(self, t_s, i, name, s) -> LinkChange:
        lost_t = self.lost.pop(i)
        silent = t_s - s.age_s - self._silent_since.pop(i, lost_t)
        pol = self.policy(i)
        self._mode[i] = s.flight_mode
        if s.is_offboard and s.armed:
            then = (f"still in OFFBOARD: the failsafe course stands, no setpoints to {name}: "
                    f"{pol.describe()}")
        else:
            then = _state(s)
        text = f"vehicle {name} link back after {silent:.1f} s silent: {then}"
        return LinkChange("back", i, name, t_s, text, {
            "silent_s": silent, "mode": s.flight_mode, "armed": s.armed,
            "offboard": s.is_offboard})

    def _mode_change(self, t_s, i, name, s) -> LinkChange:
        before = self._mode[i]
        self._mode[i] = s.flight_mode
        why = ""
        if before == "OFFBOARD":
            why = f": PX4's offboard-loss failsafe ({self.policy(i).params})"
        text = f"vehicle {name} (its link once lost) {before} -> {_state(s)}{why}"
        return LinkChange("mode", i, name, t_s, text, {"from": before, "mode": s.flight_mode,
                                                      "armed": s.armed})

    def still_lost(self, t_s: float, snaps: Sequence[SnapshotLike]) -> list[LinkChange]:
        """At the end: one change per vehicle whose link is still lost (its state unknown)."""
        out = []
        for i in sorted(self.lost):
            s, name = snaps[i], self.names[i]
            out.append(LinkChange("still_lost", i, name, t_s,
                                  f"vehicle {name}: link still lost since t={self.lost[i]:.2f} s"
                                  f", not seen disarmed (last seen {_state(s)}); "
                                  f"{self.policy(i).describe()}",
                                  {"mode": s.flight_mode, "armed": s.armed}))
        return out

    def outcome(self) -> Optional[str]:
        """'aborted: q1 link lost at t=12.34 s' (every vehicle ever lost), or None."""
        if not self.first_lost:
            return None
        at: dict[str, list[str]] = {}
        for i, t in sorted(self.first_lost.items(), key=lambda kv: kv[1]):
            at.setdefault(f"{t:.2f}", []).append(self.names[i])
        return "aborted: " + ", ".join(f"{', '.join(names)} link lost at t={t} s"
                                       for t, names in at.items())
