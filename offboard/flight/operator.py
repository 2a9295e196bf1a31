"""What the operator sees and says during `offboard fly` (edge): signals (Ctrl-C lands, a
second aborts), `offboard ctl` requests, the `s` key, the status JSON, the status rows and
lines, the mocap pin's texts. A mixin of `offboard.flight.app.FlightApp`, kept apart so the
flow (app.py) reads top to bottom; it uses the app's state (runner, links, estimator, pin,
supervisor, health) and adds none of its own but the terminal's mode."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys

import numpy as np

from mocap_input.sender_pin import PinEvent
from offboard.core.runner import SystemEstimate
from offboard.flight.status_view import VehicleRow


class OperatorControls:
    """The operator's side of FlightApp (see the module docstring)."""

    def _on_pin_event(self, ev: PinEvent) -> None:
        if ev.kind == "conflict":  # said once, on stderr, when the flight refuses to arm
            if self.flog is not None:
                self.flog.write("/event", self.mission_time(), {
                    "t_s": self.mission_time(), "kind": "mocap", "text": ev.text,
                    "pin": ev.kind, "senders": list(ev.senders)})
            return
        self.event("mocap", ev.text, pin=ev.kind, senders=list(ev.senders))

    def _pin_text(self) -> str:
        p = self.pin.summary()
        if p["state"] == "allowed":
            return "senders " + ", ".join(p["allowed_sources"]) + " only"
        if p["sender"]:
            return f"sender {p['sender']} pinned"
        return {"any": "any sender", "conflict": "two senders"}.get(
            p["state"], "the first sender of the mission's bodies will be pinned")

    def _dropped_text(self) -> str:
        by = self.pin.dropped_by_sender
        return ", ".join(f"{k}: {n}" for k, n in sorted(by.items())) or "-"

    def _install_signals(self, loop) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._on_stop_signal, sig)

    def _on_stop_signal(self, sig) -> None:
        self._stop_requests += 1
        t = self.mission_time()
        if self._stop_requests == 1 and self.t0 is not None:
            self.event("operator", f"{signal.Signals(sig).name}: landing (again to abort)")
            self.runner.request_land(t, signal.Signals(sig).name)
        else:
            self.event("operator", f"{signal.Signals(sig).name}: abort: PX4 LAND on every "
                       f"vehicle")
            self._aborted = True
            if self.t0 is None:  # not flying yet: stop set-up at once
                raise KeyboardInterrupt

    def _on_control(self, request: dict) -> dict:
        cmd = request.get("cmd")
        t = self.mission_time()
        if cmd == "swing":
            on = bool(request.get("on"))
            self.runner.set_swing_control(on, t, source="operator")
            return {"ok": True, "swing_control": on}
        if cmd == "status":
            return {"ok": True, **self.status()}
        if cmd == "land":
            self.runner.request_land(t, "operator (offboard ctl land)")
            return {"ok": True}
        if cmd == "abort":
            self.event("operator", "abort (offboard ctl abort): PX4 LAND on every vehicle")
            self._aborted = True
            return {"ok": True}
        if cmd == "_stall" and self.options.stall_test:
            self._stall_s = float(request.get("seconds", 1.0))
            return {"ok": True}
        if cmd == "_log_stall" and self.options.stall_test and self.flog is not None:
            # the log's disk stalls: its writer's next write blocks this long
            self.flog.stall_writer_for_test(float(request.get("seconds", 2.0)))
            return {"ok": True, "t_s": t}
        raise ValueError(f"unknown command {cmd!r}: swing, status, land, abort")

    def _keys_on(self, loop) -> None:
        """On a terminal: key `s` toggles swing control (cbreak mode, restored at exit)."""
        self._tty_saved = None
        if not (self.view.interactive and sys.stdin.isatty()):
            return
        import termios
        import tty

        fd = sys.stdin.fileno()
        self._tty_saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)

        def on_key() -> None:
            ch = os.read(fd, 1)
            if ch in (b"s", b"S"):
                self.toggle_swing()

        loop.add_reader(fd, on_key)

    def _keys_off(self, loop) -> None:
        if getattr(self, "_tty_saved", None) is None:
            return
        import termios

        fd = sys.stdin.fileno()
        loop.remove_reader(fd)
        termios.tcsetattr(fd, termios.TCSADRAIN, self._tty_saved)
        self._tty_saved = None

    def toggle_swing(self) -> None:
        on = not self._tick_snapshot.get("swing_requested", False)
        self.runner.set_swing_control(on, self.mission_time(), source="key s")

    def status(self) -> dict:
        now = self.clock()
        vehicles = []
        for i, link in enumerate(self.links):
            snap = link.snapshot()
            e = self.estimator.estimate(self.bodies[i], now)
            vehicles.append({"name": link.name, "connected": snap.connected,
                             "link_lost": self.supervisor.is_lost(i),
                             "mode": snap.flight_mode, "armed": snap.armed,
                             "position_m": e.position_m, "mocap_age_s": e.age_s})
        return {"t_s": self.mission_time(), "vehicles": vehicles, "failsafe": self.failsafe,
                "loop": {"ticks": self.health.ticks, "overruns": self.health.overruns,
                         "jitter_p99_ms": self.health.p99_ms()},
                "mocap": self.mocap_status(),
                "live": self.live.server.stats() if self.live and self.live.server else None,
                **self._tick_snapshot}

    def mocap_status(self) -> dict:
        """The pin (state, sender, dropped counts) and the receiver's counters."""
        out = self.pin.summary()
        if self.receiver is not None:
            c = self.receiver.counters
            out.update(received=c.received, used=c.delivered, malformed=c.malformed,
                       held_before_pin=c.held)
            if self.mission.mocap.source == "natnet":
                out.update(source="natnet", untracked=c.untracked, not_ready=c.not_ready,
                           model_requests=c.model_requests,
                           rigid_body_ids=dict(self.receiver.ids_by_name))
        return out

    def _mocap_line(self) -> str:
        p = self.pin
        dropped = (f"{p.dropped} datagram(s) from other senders dropped"
                   f" ({self._dropped_text()})" if p.dropped else "no other sender")
        return f"mocap: {self._pin_text()}; {dropped}"

    def _rows(self, estimate: SystemEstimate, tick) -> list[VehicleRow]:
        self._tick_snapshot = {"task": tick.task_name, "progress": tick.task_progress,
                               "swing_on": tick.swing_on,
                               "swing_requested": tick.swing_requested}
        rows = []
        now = self.clock()
        load = np.asarray(estimate.load.position_m, float)
        for i, link in enumerate(self.links):
            snap = link.snapshot()
            p = np.asarray(estimate.vehicles[i].position_m, float)
            swing = float("nan")
            if tick.vehicle_refs:
                rho, rr = load - p, np.asarray(tick.vehicle_refs[i].rho_m)
                c = rho @ rr / max(np.linalg.norm(rho) * np.linalg.norm(rr), 1e-9)
                swing = math.degrees(math.acos(max(-1.0, min(1.0, c))))
            rows.append(VehicleRow(
                name=link.name, link="LOST" if self.supervisor.is_lost(i) or not snap.connected
                else "ok",
                mode=snap.flight_mode, armed=bool(snap.armed), position_m=tuple(p),
                swing_deg=swing, swing_on=tick.swing_on,
                mocap_age_s=self.estimator.estimate(self.bodies[i], now).age_s,
                loop_hz=1.0 / self.period_s, jitter_p99_ms=self.health.p99_ms()))
        return rows

    def _task_line(self, tick) -> str:
        return (f"t={self.mission_time():6.1f}s  task {tick.task_name} ({tick.task_kind}) "
                f"{100 * tick.task_progress:3.0f}%  swing control "
                f"{'ON' if tick.swing_on else 'off'}"
                + (f"  FAILSAFE {self.failsafe}" if self.failsafe else ""))
