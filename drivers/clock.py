"""Clocks. A cell has one; control loops and tests pace themselves on it.

Real cells use the wall clock. The sim cell's clock advances the physics, so code that
sleeps on it runs faster than real time when nobody watches.
"""

from __future__ import annotations

import os
import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic time in seconds."""

    def now(self) -> float:
        """Current time [s]."""

    def sleep_until(self, t: float) -> None:
        """Return at time ``t`` [s] (at once if it has passed)."""


class WallClock:
    """``time.monotonic`` time."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)


def sleep_for(clock: Clock, seconds: float) -> None:
    """Sleep ``seconds`` on ``clock``."""
    clock.sleep_until(clock.now() + seconds)


def request_realtime(priority: int) -> OSError | None:
    """Run the calling thread SCHED_FIFO at ``priority`` (Linux applies it per thread for pid 0;
    needs root or CAP_SYS_NICE). Returns the refusal, or None once granted."""
    if not hasattr(os, "sched_setscheduler"):
        return OSError("this platform has no sched_setscheduler")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        return e
    return None
