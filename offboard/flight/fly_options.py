"""What `offboard fly` is told (FlyOptions: the CLI's flags) and what its loop measures of its
own timing (LoopHealth), apart from the app that uses them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np


@dataclass
class FlyOptions:
    log_path: Optional[str] = None
    report_path: Optional[str] = None
    ctl_port: int = 14650
    interactive: Optional[bool] = None  # None: when stdout is a terminal
    truth_log_path: Optional[str] = None  # the plant's truth log (--sitl), for the report
    stall_test: bool = False  # accept the `_stall` control command (tests only)
    gains_path: Optional[str] = None  # --gains FILE: logged beside the mission (already applied)
    live: Optional[tuple[str, int]] = None  # --live: the Foxglove server's (host, port)
    # (flight log, control handler, asyncio loop) -> the scene feed and live server, with
    # on_tick(t, payload, skip_scene=) and close(): offboard.live's LiveSession, wired by
    # the CLI (the flight room does not import the live room)
    live_session: Optional[Callable] = None
    sitl: bool = False  # flying the built-in plant (--sitl): said in the log's /mission
    set_px4_params: bool = False  # --set-px4-params: write what the PX4 preflight refuses


@dataclass
class LoopHealth:
    """Loop timing figures for the status view and the log."""

    ticks: int = 0
    overruns: int = 0
    jitter_ms: list = field(default_factory=list)

    def add(self, late_s: float) -> None:
        self.ticks += 1
        self.jitter_ms.append(late_s * 1e3)
        if len(self.jitter_ms) > 500:
            del self.jitter_ms[:250]

    def p99_ms(self) -> float:
        return float(np.percentile(self.jitter_ms, 99)) if self.jitter_ms else 0.0
