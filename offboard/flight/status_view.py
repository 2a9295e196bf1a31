"""The operator's live view: one row per vehicle plus the task line and the mocap line (the
sender whose frames are used, and how many datagrams from others were dropped).

On a terminal it redraws in place (ANSI) and the key `s` toggles swing control; otherwise it
degrades to a plain log line every few seconds. Notes (task changes, switches, failsafes) are
printed as they come.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass


@dataclass
class VehicleRow:
    name: str
    link: str
    mode: str
    armed: bool
    position_m: tuple
    swing_deg: float
    swing_on: bool
    mocap_age_s: float
    loop_hz: float
    jitter_p99_ms: float


HEADER = (f"{'vehicle':<8}{'link':<6}{'mode':<12}{'armed':<7}{'x':>7}{'y':>7}{'z':>7}"
          f"{'swing':>8}{'ctrl':>6}{'mocap':>8}{'loop':>7}{'jit99':>8}")


def format_rows(rows: list[VehicleRow], task_line: str, mocap_line: str = "") -> list[str]:
    """Pure: the lines of the view (tests read these): the task line, the mocap line (the
    sender used, what was dropped) if given, the header, one row per vehicle."""
    lines = [task_line] + ([mocap_line] if mocap_line else []) + [HEADER]
    for r in rows:
        x, y, z = (c if math.isfinite(c) else float("nan") for c in r.position_m)
        age = f"{r.mocap_age_s * 1e3:5.0f}ms" if math.isfinite(r.mocap_age_s) else "  never"
        lines.append(f"{r.name:<8}{r.link:<6}{r.mode[:11]:<12}{'yes' if r.armed else 'no':<7}"
                     f"{x:7.2f}{y:7.2f}{z:7.2f}{r.swing_deg:7.1f}°{'on' if r.swing_on else 'off':>6}"
                     f"{age:>8}{r.loop_hz:5.0f}Hz{r.jitter_p99_ms:6.1f}ms")
    return lines


class StatusView:
    def __init__(self, interactive: bool | None = None, stream=None, plain_period_s: float = 2.0):
        self.stream = stream or sys.stdout
        self.interactive = self.stream.isatty() if interactive is None else interactive
        self.plain_period_s = plain_period_s
        self._last_plain = -1e9
        self._drawn = 0

    def note(self, text: str) -> None:
        if self.interactive:
            self._clear()
        self.stream.write(f"[{time.strftime('%H:%M:%S')}] {text}\n")
        self.stream.flush()

    def render(self, rows: list[VehicleRow], task_line: str, mocap_line: str = "") -> None:
        lines = format_rows(rows, task_line, mocap_line)
        if self.interactive:
            self._clear()
            self.stream.write("\n".join(lines) + "\n  (s: swing control on/off, Ctrl-C: land)\n")
            self._drawn = len(lines) + 1
        else:
            now = time.monotonic()
            if now - self._last_plain < self.plain_period_s:
                return
            self._last_plain = now
            self.stream.write(" | ".join([lines[0]] + [" ".join(ln.split()) for ln in lines[1:]
                                                        if ln != HEADER]) + "\n")
        self.stream.flush()

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write(f"\x1b[{self._drawn}F\x1b[J")
            self._drawn = 0

    def close(self) -> None:
        self.stream.flush()
