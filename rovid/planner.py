"""Planners: from the observation, the sketch and its parsed keypoints to a plan.

A ``Plan`` is the paper's y_language and y_code: ``task`` (one sentence), ``steps``
(sub-goals in order) and ``code`` (the skill program, one call per line). ``calls`` is the
validated program (``rovid.program``); nothing a planner writes is ever executed.

``SymbolicPlanner`` (the default) derives everything from the instruction: an arrow is
grasp at the tail, follow the shaft, place at the head; a circle alone is a pick; a circle
with a curved arrow is a rotation about its centre; an arrow that starts on furniture (a
drawer front: too large to grasp, raised above the table) is a pull when its head leaves
the furniture and a push when it goes into it; steps in colour order; arms by digit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from rovid.instruction import Arrow, Circle, Instruction
from rovid.program import ProgramCall, keypoint_variables, parse_program, symbol_suffix
from rovid.targets import ArrowTargets, StepTargets


class PlanError(RuntimeError):
    """No usable plan: the message says why (no answer, no code, invalid code...)."""


@dataclass(frozen=True)
class Plan:
    """What to do: ``task`` sentence, ``steps`` in order, the program ``code`` and its
    validated ``calls``; ``planner`` names who made it; ``notes`` are the planner's remarks
    (a VLM's symbol descriptions, a fallback reason)."""

    task: str
    steps: tuple[str, ...]
    code: str
    calls: tuple[ProgramCall, ...]
    planner: str
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, object]:
        return {"task": self.task, "steps": list(self.steps), "code": self.code, "planner": self.planner,
                "notes": list(self.notes)}


class Planner(Protocol):
    """Makes a plan. ``observation`` and ``sketch`` are RGB uint8 HxWx3 images (the camera frame
    without and with the drawing); ``targets`` the instruction lifted to 3D, when known."""

    name: str

    def plan(self, observation: NDArray[np.uint8], sketch: NDArray[np.uint8], instruction: Instruction,
             targets: tuple[StepTargets, ...] | None = None) -> Plan: ...


FURNITURE_HEIGHT = 0.04  # m: a tail this far above the table on something too big to grasp is furniture


def is_furniture_arrow(arrow: ArrowTargets, table_z: float = 0.0) -> bool:
    """Whether an arrow starts on something too large to grasp standing above the table."""
    return arrow.tail.no_grasp_reason in ("too_wide", "collision") and arrow.tail.point[2] - table_z > FURNITURE_HEIGHT


class SymbolicPlanner:
    """Offline, deterministic plans from the symbols alone."""

    name = "symbolic"

    def plan(self, observation: NDArray[np.uint8], sketch: NDArray[np.uint8], instruction: Instruction,
             targets: tuple[StepTargets, ...] | None = None) -> Plan:
        lines: list[str] = []
        steps: list[str] = []
        by_step = {t.step: t for t in targets or ()}
        for step in instruction.steps:
            for j, sym in enumerate(step.symbols, start=1):
                s = symbol_suffix(step.step, j, len(step.symbols))
                lifted = by_step[step.step].symbols[j - 1] if step.step in by_step else None
                code, goal = self._symbol(sym, s, step.color, lifted)
                arm = f" with arm {sym.arm}" if sym.arm is not None else ""
                steps.append(f"Step {step.step} ({step.color}){arm}: {goal}")
                lines.extend(code)
        code = "\n".join(lines)
        calls = parse_program(code, keypoint_variables(instruction))
        goals = [g.split(": ", 1)[1] for g in steps]
        task = "; then ".join(goals) if goals else "nothing to do"
        return Plan(task[0].upper() + task[1:] + ".", tuple(steps), code, tuple(calls), self.name)

    @staticmethod
    def _symbol(sym: Arrow | Circle, s: str, color: str, lifted: object) -> tuple[list[str], str]:
        if isinstance(sym, Circle):
            if sym.rotation is not None:
                return ([f"grasp(center{s})", f"rotate(center{s}, angle{s})", "release()"],
                        f"rotate the object at the {color} circle as the curved arrow shows")
            return [f"grasp(center{s})", "lift(0.1)"], f"pick up the object at the {color} circle"
        if isinstance(lifted, ArrowTargets) and is_furniture_arrow(lifted):
            pull = lifted.head.point[2] < lifted.tail.point[2] - FURNITURE_HEIGHT / 2
            verb = "pull" if pull else "push"
            return ([f"{verb}([tail{s}, waypoints{s}, head{s}])"],
                    f"{verb} the drawer at the {color} arrow's tail along the arrow")
        carry = [f"grasp(tail{s})"] + ([f"follow(waypoints{s})"] if sym.waypoints else []) + [f"move_to(head{s})", "release()"]
        return carry, f"move the object at the {color} arrow's tail to its head"
