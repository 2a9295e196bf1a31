"""Raise this process to real-time priority for a loop that must keep its period on a busy
machine: the plant (`sitl-plant --realtime`, SCHED_FIFO 10) and the ground station
(`offboard fly --realtime`, SCHED_FIFO 5, under the plant). Threads and children started
afterwards inherit it; a child that raises itself once set up (the plant under `offboard fly
--sitl`) starts with `ordinary_priority` instead."""

from __future__ import annotations

import os


def raise_priority(fifo: int) -> str:
    """SCHED_FIFO `fifo` where allowed (root or CAP_SYS_NICE), else nice -10, else as it is;
    returns which, for the log."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
        return f"real-time priority (SCHED_FIFO {fifo})"
    except (OSError, AttributeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
    try:
        os.nice(-10)
        return f"no real-time priority ({why}): nice -10"
    except OSError as exc:
        return f"no real-time priority ({why}) and no nice -10 ({exc.strerror}): as it is"


def ordinary_priority() -> None:
    """This process (a child before exec) back to SCHED_OTHER, nice 0 where allowed: its
    CPU-bound start-up must not run at its real-time parent's priority, which shares no CPU
    among equals."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)  # undo nice -10 (needs root; else stays)
    except (OSError, AttributeError):
        pass
