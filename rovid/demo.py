"""``rovid demo`` and ``rovid bench tasks``: the task suite as a newcomer and as a benchmark sees it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rovid.report import write_report
from rovid.sketch_synth import Style
from rovid.tasks import TASKS, TaskRun, run_task


def summary(run: TaskRun) -> dict[str, Any]:
    """The demo's JSON: task, success, steps, plan, timings [ms], and the outcome's detail."""
    r = run.result
    return {
        "task": run.task.name,
        "description": run.task.description,
        "success": bool(run.outcome.success),
        "detail": run.outcome.detail,
        "steps": list(r.plan.steps) if r.plan else [],
        "plan": r.plan.to_dict() if r.plan else None,
        "timings_ms": {k: round(v, 1) for k, v in r.timings.items()},
        "final_error_mm": _round(run.outcome.final_error_mm),
        "path_error_mm": _round(run.path_error_mm),
        "style": run.style.value,
        "seed": run.seed,
    }


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 1)


def run_demo(task: str, out: Path, seed: int = 0, style: Style = Style.GEOMETRIC) -> dict[str, Any]:
    """Run one task end to end and write its report into ``out``."""
    run = run_task(TASKS[task], seed, style)
    info = summary(run)
    info["report_dir"] = str(out)
    info["files"] = write_report(out, run.sketch, run.result, info)
    return info


def print_demo(info: dict[str, Any]) -> None:
    print(f"task     {info['task']}: {info['description']}")
    print(f"result   {'SUCCESS' if info['success'] else 'FAILED'} ({info['detail']})")
    if info["plan"]:
        print(f"plan     {info['plan']['task']}")
        for line in info["plan"]["code"].splitlines():
            print(f"           {line}")
    t = info["timings_ms"]
    print("timings  " + ", ".join(f"{k} {v:.0f} ms" for k, v in t.items()))
    print(f"report   {info['report_dir']}/ (sketch_keypoints.png, executed_path.png, trajectory_top.png, plan.json, report.json)")


def run_task_bench(trials: int, styles: list[Style], tasks: list[str] | None = None) -> dict[str, Any]:
    """Success rates and errors per task over ``trials`` seeds per style."""
    per_task: dict[str, Any] = {}
    motion_ms: list[float] = []
    all_ok: list[bool] = []
    for name in tasks or list(TASKS):
        runs = [run_task(TASKS[name], seed, style) for style in styles for seed in range(trials)]
        oks = [bool(r.outcome.success) for r in runs]
        all_ok += oks
        motion_ms += [r.result.timings["sketch_to_motion"] for r in runs if "sketch_to_motion" in r.result.timings]
        per_task[name] = {
            "success_rate": round(float(np.mean(oks)), 3),
            "trials": len(runs),
            "path_error_mm": _nanmean([r.path_error_mm for r in runs]),
            "final_error_mm": _nanmean([r.outcome.final_error_mm for r in runs if r.outcome.success]),
            "seconds": round(float(np.median([r.seconds for r in runs])), 2),
            "failures": [f"seed {r.seed} {r.style.value}: {r.outcome.detail}" for r in runs if not r.outcome.success][:5],
        }
    return {
        "tasks": per_task,
        "overall_success_rate": round(float(np.mean(all_ok)), 3) if all_ok else 0.0,
        "sketch_to_motion_ms": {"p50": round(float(np.percentile(motion_ms, 50)), 1), "p95": round(float(np.percentile(motion_ms, 95)), 1)}
        if motion_ms else {"p50": None, "p95": None},
        "styles": [s.value for s in styles],
    }


def _nanmean(values: list[float]) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return round(float(np.mean(finite)), 1) if finite else None


def print_task_bench(r: dict[str, Any]) -> None:
    from rovid.console import print_table

    rows = [[n, f"{t['success_rate']:.0%}", t["trials"], t["path_error_mm"], t["final_error_mm"], t["seconds"]] for n, t in r["tasks"].items()]
    print_table(["task", "success", "trials", "path err mm", "final err mm", "s/trial"], rows)
    s = r["sketch_to_motion_ms"]
    print(f"\noverall success {r['overall_success_rate']:.1%} ({', '.join(r['styles'])}); sketch-to-first-motion p50 {s['p50']} ms, p95 {s['p95']} ms")
