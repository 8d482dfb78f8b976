"""The VIEW pipeline on the sim: symbolic plans, events, failures, and the task suite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rovid.instruction import Arrow, Circle, Instruction, Step
from rovid.planner import SymbolicPlanner
from rovid.sketch_synth import Style
from rovid.tasks import TASKS, run_task

IMAGE = np.zeros((480, 640, 3), np.uint8)


def test_symbolic_plans_follow_the_symbols() -> None:
    ins = Instruction(640, 480, (
        Step(1, "green", (Arrow((10.0, 10.0), ((20.0, 20.0),), (30.0, 30.0)),)),
        Step(2, "blue", (Circle((100.0, 100.0), 20.0, rotation=Arrow((120.0, 100.0), (), (100.0, 80.0))),)),
        Step(3, "pink", (Circle((200.0, 200.0), 20.0, arm=2),)),
    ))
    plan = SymbolicPlanner().plan(IMAGE, IMAGE, ins)
    assert plan.code.splitlines() == ["grasp(tail1)", "follow(waypoints1)", "move_to(head1)", "release()",
                                      "grasp(center2)", "rotate(center2, angle2)", "release()", "grasp(center3)", "lift(0.1)"]
    assert plan.steps[0] == "Step 1 (green): move the object at the green arrow's tail to its head"
    assert plan.steps[2].startswith("Step 3 (pink) with arm 2: pick up")
    assert plan.task.startswith("Move the object at the green arrow's tail to its head; then rotate")


@pytest.mark.parametrize("task, seed", [("move_to_spot", 0), ("pick_lookalike", 0), ("rotate_object", 0),
                                        ("open_drawer", 0), ("close_drawer", 0), ("three_steps", 1), ("dual_arm", 0)])
def test_tasks_succeed_end_to_end(task: str, seed: int) -> None:
    run = run_task(TASKS[task], seed, Style.GEOMETRIC)
    assert run.outcome.success, f"{task}: {run.outcome.detail} ({run.result.reason})"
    assert run.result.timings["sketch_to_motion"] < 2000


def test_loose_style_move_succeeds() -> None:
    run = run_task(TASKS["move_to_spot"], 3, Style.LOOSE)
    assert run.outcome.success, run.outcome.detail
    assert run.path_error_mm < 10


def test_pipeline_reports_events_in_order_and_fails_cleanly() -> None:
    from rovid.backends import build_cell, resolve_config
    from rovid.pipeline import Pipeline

    cell = build_cell(resolve_config("sim", None))
    with cell:
        pipeline = Pipeline(cell)
        events = []
        blank = pipeline.run(np.full((480, 640, 3), 120, np.uint8), job_id="j1", on_event=events.append)
        assert blank.state == "failed" and blank.reason.startswith("keypoints: no arrow or circle")
        assert [e.state for e in events] == ["planning", "failed"] and events[-1].job_id == "j1"


def test_demo_cli_writes_a_report(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "rovid", "demo", "--backend", "sim", "--out", str(tmp_path), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["success"] is True and info["task"] == "move_to_spot"
    assert {"keypoints", "targets", "plan", "execute", "sketch_to_motion"} <= info["timings_ms"].keys()
    assert "grasp(tail1)" in info["plan"]["code"]
    for name in ("sketch_keypoints.png", "executed_path.png", "trajectory_top.png", "plan.json", "report.json"):
        assert (tmp_path / name).stat().st_size > 100
