"""The VIEW pipeline: sketch -> keypoints -> 3D targets -> plan -> skill program -> motion.

One ``Pipeline`` per job (or per cell when jobs run one at a time). ``run()`` takes a sketch (any form ``rovid.keypoints.extract``
reads) drawn on a view of one camera, reports progress as ``JobEvent``s, and returns a
``JobResult`` with the plan, per-stage timings [ms] and what the arms did. Digits on the
sketch name arms: 1 is the cell's first arm, 2 its second; undigited symbols go to arm 1.
Pipelines that share a cell share its control loops (``loops``); each moves only its own
``arms``, so jobs on different arms can run side by side.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from drivers.cell import Cell
from drivers.poses import make_pose
from rovid.control_loop import ControlLoop, LoopConfig, MotionAborted
from rovid.geometry import CameraView
from rovid.grasp import DepthGraspPlanner, GraspPlanner
from rovid.instruction import Instruction, KeypointError
from rovid.keypoints import KeypointConfig, extract
from rovid.motion import Segment, Waypoint
from rovid.planner import Plan, PlanError, Planner, SymbolicPlanner
from rovid.program import BOOK_PARTS, ProgramCall, ProgramError, bind, keypoint_variables, symbol_suffix
from rovid.safety import JointCheck, SafetyLimits
from rovid.skills import SkillConfig, SkillError, compile_program
from rovid.targets import ArrowTargets, CircleTargets, StepTargets, TargetBuilder, TargetError

log = logging.getLogger(__name__)

OBSERVE_XYZ = {"xarm6": (0.16, -0.3, 0.42), "ur5": (0.16, -0.3, 0.42)}  # m, TCP clear of the top camera's table view


@dataclass(frozen=True)
class PipelineConfig:
    """Which camera sketches are drawn on; ``refresh_between_steps`` looks again before every
    step after the first (the first step may have moved things: an opened drawer, a moved
    object) and lifts the remaining keypoints onto what is there now; keypoint / skill / safety
    / loop settings; the TCP position [m, base frame] each arm model waits at while the
    camera looks."""

    camera: str = "top"
    refresh_between_steps: bool = True
    keypoints: KeypointConfig = KeypointConfig()
    skills: SkillConfig = SkillConfig()
    limits: SafetyLimits = SafetyLimits()
    loop: LoopConfig = LoopConfig()
    observe_xyz: dict[str, tuple[float, float, float]] = field(default_factory=lambda: dict(OBSERVE_XYZ))


@dataclass(frozen=True)
class JobEvent:
    """One change of a job: ``state`` queued / planning / executing / succeeded / failed /
    cancelled / interrupted; ``step`` of ``steps`` with ``progress`` 0..1; ``reason`` on
    failure; ``time`` [s, Unix]; ``timings`` [ms] of the stages done so far."""

    job_id: str
    state: str
    step: int = 0
    steps: int = 0
    progress: float = 0.0
    reason: str = ""
    time: float = field(default_factory=time.time)
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "state": self.state, "step": self.step, "steps": self.steps,
                "progress": round(self.progress, 4), "reason": self.reason, "time": self.time,
                "timings": {k: round(v, 2) for k, v in self.timings.items()}}


@dataclass
class JobResult:
    """The outcome. ``paths`` maps arm names to the measured TCP positions [m, base frame]."""

    state: str
    reason: str = ""
    instruction: Instruction | None = None
    plan: Plan | None = None
    targets: dict[str, tuple[StepTargets, ...]] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    paths: dict[str, list[np.ndarray]] = field(default_factory=dict)
    view: CameraView | None = None

    @property
    def success(self) -> bool:
        return self.state == "succeeded"


class JobFailed(RuntimeError):
    """A stage failed; ``stage`` names it, the message says why."""

    def __init__(self, stage: str, message: str):
        super().__init__(message)
        self.stage = stage


def arm_name(digit: int | None, arm_names: list[str], default_arm: str | None = None) -> str:
    """The arm a symbol goes to: digit 1 is ``arm_names[0]``; no digit: ``default_arm`` or the first."""
    if digit is None and default_arm is not None:
        return default_arm
    index = (digit or 1) - 1
    if not 0 <= index < len(arm_names):
        raise JobFailed("plan", f"the sketch names arm {digit}, but the cell has {len(arm_names)} arm(s): {arm_names}")
    return arm_names[index]


def arms_for(instruction: Instruction, arm_names: list[str], default_arm: str | None = None) -> frozenset[str]:
    """Every arm the instruction's symbols go to (at least the default arm)."""
    used = {arm_name(sym.arm, arm_names, default_arm) for s in instruction.steps for sym in s.symbols}
    return frozenset(used or {default_arm or arm_names[0]})


class Pipeline:
    """Runs sketch jobs on a connected cell. ``loops`` shares the control loops of pipelines on
    one cell (each arm's loop is made once, on first use); ``arms`` are the arms this pipeline
    may move (default: all); ``default_arm`` is where undigited symbols go (default: the first)."""

    def __init__(self, cell: Cell, planner: Planner | None = None, grasps: GraspPlanner | None = None,
                 config: PipelineConfig | None = None, loops: dict[str, ControlLoop] | None = None,
                 arms: frozenset[str] | None = None, default_arm: str | None = None):
        self.cell = cell
        self.planner = planner or SymbolicPlanner()
        self.grasps = grasps or DepthGraspPlanner()
        self.config = config or PipelineConfig()
        self.arm_names = list(cell.arms)
        self.arms = [a for a in self.arm_names if arms is None or a in arms]
        self.default_arm = default_arm
        self.loops: dict[str, ControlLoop] = {} if loops is None else loops
        self._cancel = threading.Event()
        self._lock = threading.Lock()

    # -- arms --------------------------------------------------------------------------------
    def loop(self, arm: str) -> ControlLoop:
        """The control loop of ``arm`` (activating the arm on first use)."""
        with self._lock:
            if arm not in self.loops:
                a = self.cell.arms[arm]
                a.connect()
                a.activate()
                limits = self.config.limits
                self.loops[arm] = ControlLoop(a, self.cell.clock, limits, self.config.loop, JointCheck(a.kinematics, limits))
            return self.loops[arm]

    def arm_for(self, digit: int | None) -> str:
        return arm_name(digit, self.arm_names, self.default_arm)

    def observe(self) -> None:
        """Move this pipeline's arms to their observe positions so the camera sees the table."""
        for name in self.arms:
            loop = self.loop(name)
            xyz = self.config.observe_xyz.get(loop.arm.info.model)
            if xyz is not None:
                pose = loop.arm.read_state().tcp_pose
                loop.execute([Segment((Waypoint(make_pose(pose[:3, :3], xyz), epsilon=0.01, label="observe"),), "observe")])

    def capture(self, camera: str | None = None) -> CameraView:
        """A fresh view of ``camera`` in the first arm's base frame (after ``observe()``)."""
        return CameraView.capture(self.cell, camera or self.config.camera, self.arm_names[0])

    def cancel(self) -> None:
        """Stop the running job with a controlled stop."""
        self._cancel.set()
        for name in self.arms:
            if name in self.loops:
                self.loops[name].cancel()

    def emergency_stop(self) -> None:
        """E-stop every arm now."""
        self._cancel.set()
        for name in self.arm_names:
            if name in self.loops:
                self.loops[name].emergency_stop()
            else:
                self.cell.arms[name].emergency_stop()

    # -- the job ---------------------------------------------------------------------------
    def run(self, sketch: str | Path | np.ndarray | dict[str, Any], view: CameraView | None = None, job_id: str = "",
            on_event: Callable[[JobEvent], None] | None = None, instruction: Instruction | None = None) -> JobResult:
        """Run one job; never raises for a job problem (the result says what happened).
        ``instruction`` skips the keypoint stage when the sketch was parsed already."""
        self._cancel.clear()
        result = JobResult(state="planning")
        emit = on_event or (lambda e: None)
        t_start = time.perf_counter()

        def stage(name: str, fn: Callable[[], Any]) -> Any:
            t = time.perf_counter()
            out = fn()
            result.timings[name] = (time.perf_counter() - t) * 1000
            return out

        emit(JobEvent(job_id, "planning"))
        try:
            result.instruction = instruction or stage("keypoints", lambda: self._keypoints(sketch))
            self._check_arms(result.instruction)
            if view is None:
                stage("observe", self.observe)
                view = stage("capture", self.capture)
            result.view = view
            result.targets = stage("targets", lambda: self._targets(result.instruction, view))
            first = self.arm_names[0]
            sketch_rgb = sketch if isinstance(sketch, np.ndarray) and sketch.ndim == 3 else view.rgb
            result.plan = stage("plan", lambda: self._plan(view, sketch_rgb[..., :3], result.instruction, result.targets[first]))
            groups = stage("compile", lambda: self._group(result.plan.calls, result.instruction))
            result.timings["sketch_to_motion"] = (time.perf_counter() - t_start) * 1000
            self._execute(groups, result, job_id, emit)
        except JobFailed as e:
            result.state, result.reason = "failed", f"{e.stage}: {e}"
        except MotionAborted as e:
            cancelled = e.limit == "cancel"
            result.state, result.reason = ("cancelled", "cancelled by request") if cancelled else ("failed", f"motion: {e}")
        result.timings["total"] = (time.perf_counter() - t_start) * 1000
        for name in self.arms:
            if name in self.loops:
                result.paths[name] = list(self.loops[name].stats.path)
        emit(JobEvent(job_id, result.state, reason=result.reason, progress=1.0 if result.success else 0.0,
                      timings=dict(result.timings)))
        return result

    def _check_arms(self, instruction: Instruction) -> None:
        others = sorted(arms_for(instruction, self.arm_names, self.default_arm) - set(self.arms))
        if others:
            raise JobFailed("plan", f"the sketch moves arm(s) {others}, but this job holds only {self.arms}")

    def _plan(self, view: CameraView, sketch: np.ndarray, instruction: Instruction, targets: tuple[StepTargets, ...]) -> Plan:
        try:
            return self.planner.plan(view.rgb, sketch, instruction, targets)
        except (PlanError, ProgramError) as e:
            raise JobFailed("plan", str(e)) from e

    def _keypoints(self, sketch: Any) -> Instruction:
        try:
            return extract(sketch, self.config.keypoints)
        except KeypointError as e:
            raise JobFailed("keypoints", str(e)) from e

    def _targets(self, instruction: Instruction, view: CameraView) -> dict[str, tuple[StepTargets, ...]]:
        arms = {self.arm_for(sym.arm) for s in instruction.steps for sym in s.symbols}
        out = {}
        for arm in [self.arm_names[0], *sorted(arms - {self.arm_names[0]})]:
            arm_view = view if arm == view.arm else CameraView(view.frame, view.intrinsics, self.cell.T_base_camera(view.camera, arm),
                                                                camera=view.camera, arm=arm)
            try:
                out[arm] = TargetBuilder(arm_view, self.grasps).build(instruction)
            except TargetError as e:
                raise JobFailed("targets", str(e)) from e
        return out

    def _group(self, calls: tuple[ProgramCall, ...], instruction: Instruction) -> list[tuple[int, str, list[ProgramCall]]]:
        """Calls grouped into (step, arm, calls) in order; a call without keypoints (release,
        lift) belongs to the call before it."""
        variables = keypoint_variables(instruction)
        groups: list[tuple[int, str, list[ProgramCall]]] = []
        for call in calls:
            names = [n for a in call.args for n in ((a,) if isinstance(a, str) else a if isinstance(a, tuple) else ())]
            if names:
                step, arm = variables[names[0]].step, self.arm_for(call.arm)
                if not groups or groups[-1][:2] != (step, arm):
                    groups.append((step, arm, []))
            elif not groups:
                groups.append((instruction.steps[0].step if instruction.steps else 1, self.arm_names[0], []))
            groups[-1][2].append(call)
        return groups

    def _execute(self, groups: list[tuple[int, str, list[ProgramCall]]], result: JobResult, job_id: str,
                 emit: Callable[[JobEvent], None]) -> None:
        n = len(groups)
        t = time.perf_counter()
        for k, (step, arm, calls) in enumerate(groups, start=1):
            if self._cancel.is_set():
                raise MotionAborted("cancelled", "cancel")
            emit(JobEvent(job_id, "executing", k, n, (k - 1) / n, timings=dict(result.timings)))
            if k > 1 and self.config.refresh_between_steps and result.instruction is not None and result.view is not None:
                self.observe()
                result.view = self.capture(result.view.camera)
                result.targets = self._targets(result.instruction, result.view)
            loop = self.loop(arm)
            values = _values(result.targets[arm])
            try:
                skill_calls = bind(calls, values)
                motion = compile_program(skill_calls, loop.arm.read_state().tcp_pose, self.config.skills)
            except (ProgramError, SkillError) as e:
                raise JobFailed("compile", str(e)) from e
            loop.execute(motion)
        result.timings["execute"] = (time.perf_counter() - t) * 1000
        result.state = "succeeded"


def _values(targets: tuple[StepTargets, ...]) -> dict[str, Any]:
    """Variable name -> 3D value, named as ``rovid.program.keypoint_variables`` names them."""
    out: dict[str, Any] = {}
    for st in targets:
        for j, sym in enumerate(st.symbols, start=1):
            s = symbol_suffix(st.step, j, len(st.symbols))
            if isinstance(sym, ArrowTargets):
                parts = {"tail": sym.tail, "waypoints": sym.waypoints, "head": sym.head}
                out.update({f"{part}{s}": value for part, value in parts.items()})
                out.update({f"{alias}{s}": parts[part] for alias, part in BOOK_PARTS.items()})
            elif isinstance(sym, CircleTargets):
                out[f"center{s}"] = sym.center
                if sym.angle is not None:
                    out[f"angle{s}"] = sym.angle
    return out
