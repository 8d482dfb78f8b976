"""rovid.job_queue: one job at a time per arm, FIFO per arm, different arms side by side."""

from __future__ import annotations

import pytest

from rovid.job_queue import ArmQueue

LEFT, RIGHT, BOTH = frozenset({"left"}), frozenset({"right"}), frozenset({"left", "right"})


def ids(jobs) -> list[str]:
    return [j.job_id for j in jobs]


def test_jobs_on_different_arms_start_together_and_one_arm_runs_one_job() -> None:
    q = ArmQueue()
    q.add("a", LEFT)
    q.add("b", RIGHT)
    q.add("c", LEFT)
    assert ids(q.take_ready()) == ["a", "b"]
    assert q.take_ready() == [] and len(q) == 1, "c waits for the left arm"
    assert q.running() == {"left": "a", "right": "b"}
    q.finish("b")
    assert q.take_ready() == [], "freeing the right arm does not start a left-arm job"
    q.finish("a")
    assert ids(q.take_ready()) == ["c"]


def test_a_later_job_never_overtakes_an_earlier_one_on_a_shared_arm() -> None:
    q = ArmQueue()
    q.add("a", LEFT)
    assert ids(q.take_ready()) == ["a"]
    q.add("both", BOTH)
    q.add("right", RIGHT)
    assert q.take_ready() == [], "the right arm is free, but 'both' came first and needs it"
    q.finish("a")
    assert ids(q.take_ready()) == ["both"]
    q.finish("both")
    assert ids(q.take_ready()) == ["right"]


def test_remove_drops_only_waiting_jobs_and_adding_twice_is_once() -> None:
    q = ArmQueue()
    q.add("a", LEFT)
    q.add("a", LEFT)
    q.add("b", LEFT)
    assert ids(q.take_ready()) == ["a"]
    assert not q.remove("a"), "a running job is not waiting"
    q.add("a", LEFT)
    assert len(q) == 1, "a running job is not queued again"
    assert q.remove("b") and not q.remove("b") and len(q) == 0


def test_a_job_without_arms_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one arm"):
        ArmQueue().add("x", frozenset())
