"""Which mocap sender a flight listens to (pure: no sockets, no clock; times are passed in).

On a lab network a second Tracker, a replayed recording or a test script sending to the same
port would feed the estimator poses of another world. A `SenderPin` decides, per datagram,
whether its sender may steer the vehicles. It knows nothing of the wire format, so every
mocap receiver (Vicon UDP Object Stream, NatNet) uses the same rule:

    pin = SenderPin(bodies=["quad1", "load"])                 # mode "first"
    # in the receiver, per datagram, with (host, port) as the socket reports it:
    v = pin.screen(t_s, host, port)                           # USE, DROP or ASK
    if v is Verdict.ASK:                                      # decode, then:
        v = pin.offer(t_s, host, port, frame_body_names)      # USE, DROP or HOLD
    # USE: pass the frame on; DROP: count it, never use it; HOLD: not yet (no pin yet)

Modes:
- ``allowed_sources`` given, not None ("allowed"): datagrams from those hosts (IP literals, any
  port) are used from the start, every other sender's are dropped (an empty list: all of them).
  Nothing is pinned. (A mission's ``mocap.allowed_sources: []`` means None here.)
- none given, ``pin_first=True`` ("first", the flight's default): the first sender whose frames
  carry one of ``bodies`` is a candidate; ``settle_s`` after it was first heard the pin is
  decided among the candidates heard within the last ``settle_s``: one -> it is pinned (host and
  port); two or more -> ``conflict`` (nothing is used: the flight must not arm; the event names
  the senders and how to choose one with ``mocap.allowed_sources``); none left -> listen again.
  Frames are held (not used) until the pin is made. Once pinned, every other sender's datagrams
  are dropped and counted. If the pinned sender falls silent for ``quiet_s`` and the same host
  streams the bodies from another port (Tracker restarted), that port is pinned instead.
- none given, ``pin_first=False`` ("any"): every sender is used (tools, tests).

Events (a `PinEvent` to ``on_event`` and kept in ``events``): "pinned", "repinned",
"conflict", and "dropped" the first time each other sender is dropped (once per sender; after
that only the counts grow: ``dropped``, ``dropped_by_sender``).
"""

from __future__ import annotations

import enum
import ipaddress
from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional

__all__ = ["PinEvent", "SenderPin", "Verdict", "format_sender", "normalise_ip"]

Sender = tuple[str, int]  # (IP literal, port)

SETTLE_S = 0.5   # how long the pin waits after the first candidate for others to show up
QUIET_S = 1.0    # pinned sender silent this long: another port of the same host may take over
_MAX_SENDERS = 64  # per-sender bookkeeping, bounded against a noisy network


class Verdict(enum.Enum):
    USE = "use"    # pass the frame on
    DROP = "drop"  # another sender's (or not allowed): count, never use
    ASK = "ask"    # (screen only) decode the datagram and offer its body names
    HOLD = "hold"  # (offer only) no pin yet: not used, not another sender's either


@dataclass(frozen=True)
class PinEvent:
    t_s: float
    kind: str  # "pinned" | "repinned" | "conflict" | "dropped"
    text: str
    senders: tuple[str, ...] = ()


def normalise_ip(text: str) -> Optional[str]:
    """Canonical text of an IP literal (IPv4-mapped IPv6 -> IPv4, scope dropped); None if the
    text is not an IP literal."""
    try:
        ip = ipaddress.ip_address(str(text).split("%", 1)[0])
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return str(ip)


def format_sender(sender: Sender) -> str:
    host, port = sender
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@dataclass
class _Seen:
    first_t: float
    last_t: float
    frames: int = 0


@dataclass
class SenderPin:
    """The pin of one flight's mocap input; see the module docstring.

    bodies: the mission's mocap body names (a candidate's frames carry at least one).
    allowed_sources: IP literals -> mode "allowed"; None -> "first" or "any".
    pin_first: with no allowed_sources, pin the first sender (True) or use any (False).
    settle_s, quiet_s: seconds, > 0.
    on_event: called with each PinEvent (keep it short; it runs in the receiver's callback).
    """

    bodies: Iterable[str]
    allowed_sources: Optional[Iterable[str]] = None
    pin_first: bool = True
    settle_s: float = SETTLE_S
    quiet_s: float = QUIET_S
    on_event: Optional[Callable[[PinEvent], object]] = None
    dropped: int = field(default=0, init=False)
    held: int = field(default=0, init=False)
    dropped_by_sender: dict = field(default_factory=dict, init=False)
    events: list = field(default_factory=list, init=False)
    pinned: Optional[Sender] = field(default=None, init=False)
    conflict: tuple = field(default=(), init=False)

    def __post_init__(self) -> None:
        if not (self.settle_s > 0 and self.quiet_s > 0):
            raise ValueError(f"settle_s and quiet_s must be > 0, got {self.settle_s}, "
                             f"{self.quiet_s}")
        self.bodies = frozenset(self.bodies)
        allowed = set()
        for entry in self.allowed_sources or ():
            ip = normalise_ip(entry)
            if ip is None:
                raise ValueError(f"allowed source {entry!r} is not an IP address")
            allowed.add(ip)
        if self.allowed_sources is not None:
            self.mode = "allowed"
        else:
            self.mode = "first" if self.pin_first else "any"
        self.allowed_sources = frozenset(allowed)
        self._seen: dict[Sender, _Seen] = {}      # candidates while not pinned
        self._window_t0: Optional[float] = None   # first candidate's time (mode first)
        self._pinned_last_t = 0.0

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """"any", "allowed", "listening", "settling", "pinned" or "conflict"."""
        if self.mode != "first":
            return self.mode
        if self.conflict:
            return "conflict"
        if self.pinned is not None:
            return "pinned"
        return "settling" if self._window_t0 is not None else "listening"

    def summary(self) -> dict:
        """For `offboard ctl status`, the live view and the flight log (JSON-able)."""
        return {
            "state": self.state,
            "sender": None if self.pinned is None else format_sender(self.pinned),
            "allowed_sources": sorted(self.allowed_sources),
            "conflict": [format_sender(s) for s in self.conflict],
            "dropped": self.dropped,
            "dropped_by_sender": dict(self.dropped_by_sender),
        }

    # ------------------------------------------------------------------ per datagram
    def screen(self, t_s: float, host: str, port: int) -> Verdict:
        """Before decoding: USE, DROP, or ASK (decode and call `offer`)."""
        if self.mode == "any":
            return Verdict.USE
        ip = normalise_ip(host)
        if self.mode == "allowed":
            if ip is not None and ip in self.allowed_sources:
                return Verdict.USE
            return self._drop(t_s, (ip or str(host), int(port)))
        sender = (ip or str(host), int(port))
        if self.conflict:  # nothing is used; the conflict event named these already
            return self._drop(t_s, sender, quiet=sender in self.conflict)
        if self.pinned is None:
            return Verdict.ASK
        if sender == self.pinned:
            self._pinned_last_t = t_s
            return Verdict.USE
        if sender[0] == self.pinned[0] and t_s - self._pinned_last_t >= self.quiet_s:
            return Verdict.ASK  # the pinned host from another port, the pinned port quiet
        return self._drop(t_s, sender)

    def offer(self, t_s: float, host: str, port: int, body_names: Iterable[str]) -> Verdict:
        """After decoding a datagram `screen` answered ASK for: USE, DROP or HOLD."""
        ip = normalise_ip(host)
        sender = (ip or str(host), int(port))
        carries = not self.bodies.isdisjoint(body_names)
        if self.conflict:
            return self._drop(t_s, sender, quiet=sender in self.conflict)
        if self.pinned is not None:  # the pinned host from another port (screen said so)
            if carries and sender[0] == self.pinned[0] and \
                    t_s - self._pinned_last_t >= self.quiet_s:
                old = self.pinned
                self.pinned, self._pinned_last_t = sender, t_s
                self._event(t_s, "repinned", f"mocap sender {format_sender(old)} silent for "
                            f"{self.quiet_s:g} s, the same host now streams from "
                            f"{format_sender(sender)}: using that", (sender,))
                return Verdict.USE
            return self._drop(t_s, sender)
        self._decide(t_s)  # a window that ran out without a datagram since
        if self.pinned is not None or self.conflict:
            return self._after_decision(t_s, sender)
        if carries:
            seen = self._seen.get(sender)
            if seen is None:
                if len(self._seen) >= _MAX_SENDERS:
                    self.held += 1
                    return Verdict.HOLD
                seen = self._seen[sender] = _Seen(t_s, t_s)
            seen.last_t = t_s
            seen.frames += 1
            if self._window_t0 is None:
                self._window_t0 = t_s
            self._decide(t_s)
            if self.pinned is not None or self.conflict:
                return self._after_decision(t_s, sender)
        self.held += 1
        return Verdict.HOLD

    def update(self, t_s: float) -> None:
        """Let the pin be decided when its time has come without a datagram (call it from a
        loop that waits for the pin)."""
        if self.mode == "first" and self.pinned is None and not self.conflict:
            self._decide(t_s)

    # ------------------------------------------------------------------ helpers
    def _after_decision(self, t_s: float, sender: Sender) -> Verdict:
        if self.pinned == sender:
            self._pinned_last_t = t_s
            return Verdict.USE
        return self._drop(t_s, sender, quiet=sender in self.conflict)

    def _decide(self, t_s: float) -> None:
        if self._window_t0 is None or t_s - self._window_t0 < self.settle_s:
            return
        active = sorted(s for s, seen in self._seen.items() if t_s - seen.last_t <= self.settle_s)
        if not active:  # the candidates fell silent: listen again
            self._seen.clear()
            self._window_t0 = None
            return
        if len(active) == 1:
            self.pinned = active[0]
            self._pinned_last_t = self._seen[active[0]].last_t
            self._seen.clear()
            self._event(t_s, "pinned", f"mocap sender pinned: {format_sender(self.pinned)} "
                        f"(datagrams from any other address are dropped)", (self.pinned,))
            return
        self.conflict = tuple(active)
        names = ", ".join(f"{format_sender(s)} ({self._seen[s].frames} frames)" for s in active)
        hosts = sorted({s[0] for s in active})
        if len(hosts) > 1:
            how = (f"choose one with the mission field mocap.allowed_sources, e.g. "
                   f"allowed_sources: [{hosts[0]}]")
        else:
            how = (f"both come from host {hosts[0]} (mocap.allowed_sources selects hosts, not "
                   f"ports): stop the one that should not stream")
        self._event(t_s, "conflict", f"two mocap senders stream the mission's bodies: {names}; "
                    f"not arming: {how}", tuple(active))

    def _drop(self, t_s: float, sender: Sender, quiet: bool = False) -> Verdict:
        self.dropped += 1
        key = format_sender(sender)
        n = self.dropped_by_sender.get(key)
        if n is not None:
            self.dropped_by_sender[key] = n + 1
            return Verdict.DROP
        if len(self.dropped_by_sender) < _MAX_SENDERS:
            self.dropped_by_sender[key] = 1
            if quiet:
                return Verdict.DROP
            if self.mode == "allowed":
                why = f"not in mocap.allowed_sources {sorted(self.allowed_sources)}"
            elif self.conflict:
                why = "two senders at start, nothing used"
            else:
                why = f"pinned sender is {format_sender(self.pinned)}"
            self._event(t_s, "dropped", f"mocap datagrams from {key} dropped ({why}); further "
                        f"ones are only counted", (sender,))
        return Verdict.DROP

    def _event(self, t_s: float, kind: str, text: str, senders=()) -> None:
        ev = PinEvent(t_s, kind, text, tuple(format_sender(s) for s in senders))
        if len(self.events) < 4 * _MAX_SENDERS:
            self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)
