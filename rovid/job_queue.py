"""Which queued job runs next: one job at a time per arm, FIFO per arm.

A job needs a set of arms (the arms its sketch's symbols go to). It starts once every arm it
needs is free and no job queued before it waits for one of those arms, so a job for the left
arm never overtakes an earlier job for both arms, and jobs on different arms run side by side.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class QueuedJob:
    job_id: str
    arms: frozenset[str]


class ArmQueue:
    """Thread-safe FIFO of jobs, each holding its arms from ``take_ready()`` to ``finish()``."""

    def __init__(self) -> None:
        self._queue: list[QueuedJob] = []
        self._busy: dict[str, str] = {}  # arm -> the job that holds it
        self._lock = threading.Lock()

    def add(self, job_id: str, arms: frozenset[str]) -> None:
        if not arms:
            raise ValueError(f"job {job_id} needs at least one arm")
        with self._lock:
            if any(j.job_id == job_id for j in self._queue) or job_id in self._busy.values():
                return
            self._queue.append(QueuedJob(job_id, arms))

    def remove(self, job_id: str) -> bool:
        """Drop a job that has not started; False when it is not waiting."""
        with self._lock:
            n = len(self._queue)
            self._queue = [j for j in self._queue if j.job_id != job_id]
            return len(self._queue) != n

    def take_ready(self) -> list[QueuedJob]:
        """The jobs that may start now, in queue order; their arms count as busy from here."""
        ready: list[QueuedJob] = []
        with self._lock:
            blocked = set(self._busy)
            for job in list(self._queue):
                if not job.arms & blocked:
                    ready.append(job)
                    self._queue.remove(job)
                    self._busy.update(dict.fromkeys(job.arms, job.job_id))
                blocked |= job.arms
        return ready

    def finish(self, job_id: str) -> None:
        """Free the arms of a job that ran."""
        with self._lock:
            self._busy = {arm: j for arm, j in self._busy.items() if j != job_id}

    def running(self) -> dict[str, str]:
        """Arm -> the job that holds it."""
        with self._lock:
            return dict(self._busy)

    def __len__(self) -> int:
        with self._lock:
            return len(self._queue)
