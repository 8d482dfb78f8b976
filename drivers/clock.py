"""Clocks. A cell has one; control loops and tests pace themselves on it.

Real cells use the wall clock. The sim cell's clock advances the physics, so code that
sleeps on it runs faster than real time when nobody watches.
"""

from __future__ import annotations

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
