"""A manual clock: time moves only when code sleeps on it, and listeners (the simulated
controllers) advance with it."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np


class ManualClock:
    """Implements ``drivers.clock.Clock``; ``sleep_until`` advances time and calls listeners."""

    def __init__(self, t0: float = 100.0, step: float = 0.004):
        self.t = t0
        self.step = step  # s, listeners see time advance in steps no larger than this
        self.listeners: list[Callable[[float], None]] = []

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        while self.t < t - 1e-12:
            dt = min(self.step, t - self.t)
            self.t += dt
            for listener in list(self.listeners):
                listener(dt)

    def sleep(self, seconds: float) -> None:
        self.sleep_until(self.t + seconds)


def drive(arm: Any, clock: ManualClock, delta: list[float], cycles: int, dt: float = 0.05) -> None:
    """Send ``delta`` every period for ``cycles`` periods, paced on ``clock`` (like a control loop)."""
    t = clock.now()
    for k in range(cycles):
        arm.command_tcp_delta(np.array(delta, dtype=float), dt)
        clock.sleep_until(t + (k + 1) * dt)
