"""Typed skills that programs call, compiled to motion steps for the control loop.

Programs (from the planner) are lists of ``SkillCall``s whose arguments are keypoints
lifted to 3D (``Keypoint3D``), paths of them, or numbers. ``SKILLS`` is the registry the
planner validates model output against: a call names a registered skill, with arguments
of the declared types. Compilation runs the calls in order from the arm's current pose,
tracking what the gripper holds, and yields TCP pose targets tagged with their action type.

Frames and units: arm base frame, metres, radians; heights are along base z.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, make_pose, rotvec_to_matrix
from rovid.motion import Action, GripperAction, MotionStep, Segment, Waypoint

if TYPE_CHECKING:
    from rovid.grasp import Grasp


class SkillError(ValueError):
    """A skill call cannot be compiled (wrong argument, missing grasp, nothing held...)."""


@dataclass(frozen=True)
class Keypoint3D:
    """A drawn keypoint lifted to 3D: its name in the program (``tail``, ``head``,
    ``waypoint_3``, ``center``), its pixel, the surface point under it [m, base frame], and the
    grasp planned there when it marks something to grasp."""

    name: str
    pixel: tuple[float, float]
    point: NDArray[np.float64]
    grasp: "Grasp | None" = None
    no_grasp: str = ""  # why no grasp could be planned here, when one was tried
    no_grasp_reason: str = ""  # its GraspError reason code (e.g. "too_wide")


class ArgType(enum.Enum):
    KEYPOINT = "keypoint"
    PATH = "path"
    NUMBER = "number"


@dataclass(frozen=True)
class Param:
    """One skill parameter; ``unit`` documents numbers (``m`` or ``rad``)."""

    name: str
    type: ArgType
    unit: str = ""


@dataclass(frozen=True)
class SkillConfig:
    """Heights [m]: ``travel_height`` above the table for moves between steps,
    ``approach_height`` above a grasp or place pose, ``clearance`` of the carried object over
    the surface along a path; ``press_depth`` below the touched surface; ``arc_step`` [rad]
    between rotation waypoints; epsilons [m] for waypoints along a path and at its end;
    ``hook_offset`` [m] behind a handle (pull) or before a contact (push) where the closed
    fingers go down, ``hook_depth`` [m] below the surface seen there."""

    travel_height: float = 0.2
    approach_height: float = 0.08
    clearance: float = 0.04
    press_depth: float = 0.006
    place_drop: float = 0.004
    arc_step: float = np.radians(10)
    path_epsilon: float = 0.012
    final_epsilon: float = 0.003
    rotation_epsilon: float = np.radians(1.5)
    grip_force: float = 40.0
    surface_window: int = 2
    hook_offset: float = 0.03
    hook_depth: float = 0.025
    max_opening: float = 0.085


@dataclass
class CompileState:
    """Where the TCP will be when the next call starts, and what the gripper holds:
    ``held_offset`` is the TCP height above the held object's bottom [m] (None: empty)."""

    pose: Pose
    config: SkillConfig
    held_offset: float | None = None
    steps: list[MotionStep] = field(default_factory=list)

    def go(self, poses: Sequence[Pose], *, label: str, final_epsilon: float | None = None) -> None:
        """Append one segment through ``poses`` (pass-through, then stop at the last)."""
        cfg = self.config
        wps = tuple(
            Waypoint(p, Action.TRANSLATE, cfg.path_epsilon if i < len(poses) - 1 else (final_epsilon or cfg.final_epsilon),
                     label=f"{label} {i + 1}/{len(poses)}")
            for i, p in enumerate(poses)
        )
        self.steps.append(Segment(wps, label))
        self.pose = poses[-1]

    def at(self, xyz: NDArray[np.float64], rotation: NDArray[np.float64] | None = None) -> Pose:
        return make_pose(self.pose[:3, :3] if rotation is None else rotation, xyz)


@dataclass(frozen=True)
class Skill:
    name: str
    params: tuple[Param, ...]
    doc: str
    compile: Callable[..., None]


def _travel(state: CompileState, xyz: NDArray[np.float64], rotation: NDArray[np.float64] | None, label: str) -> None:
    """Up to travel height, across, and down to ``xyz`` (the move between steps)."""
    h = max(state.config.travel_height, xyz[2])
    up = state.at(np.array([*state.pose[:2, 3], h]))
    over = state.at(np.array([*xyz[:2], h]), rotation)
    state.go([up, over, make_pose(over[:3, :3], xyz)], label=label)


def _hold_height(state: CompileState, surface_z: float) -> float:
    """TCP height that puts the held object's bottom (or the fingertips' TCP) on ``surface_z``."""
    return surface_z + (state.held_offset if state.held_offset is not None else 0.0)


def move_to(state: CompileState, target: Keypoint3D) -> None:
    """Move to ``target``: with an object in hand, set it down there (its bottom on the
    surface); empty, bring the TCP to approach height above the point."""
    xyz = target.point.copy()
    if state.held_offset is None:
        xyz[2] += state.config.approach_height
    else:
        xyz[2] = _hold_height(state, target.point[2]) + state.config.place_drop
    above = state.at(np.array([*xyz[:2], max(xyz[2] + state.config.approach_height, state.pose[2, 3])]))
    state.go([above, state.at(xyz)], label=f"move_to {target.name}")


def grasp(state: CompileState, target: Keypoint3D) -> None:
    """Grasp the object at ``target`` with the grasp planned there: travel above it, open to
    the planned width, descend, close."""
    g = target.grasp
    if g is None:
        raise SkillError(f"grasp({target.name}): no grasp at that keypoint: {target.no_grasp or 'none was planned'}")
    if state.held_offset is not None:
        raise SkillError(f"grasp({target.name}): the gripper already holds an object; release() first")
    approach = g.pose[:3, 3] - g.pose[:3, 2] * state.config.approach_height
    state.steps.append(GripperAction(min(g.width, state.config.max_opening), label="open for grasp"))
    _travel(state, approach, g.pose[:3, :3], label=f"approach {target.name}")
    state.go([g.pose], label=f"descend to {target.name}")
    state.steps.append(GripperAction(0.0, state.config.grip_force, label=f"close on {target.name}"))
    state.held_offset = float(g.pose[2, 3] - (g.object_top - g.object_height))


def release(state: CompileState) -> None:
    """Open the gripper fully and back off upwards by the approach height."""
    state.steps.append(GripperAction(state.config.max_opening, label="release"))
    state.held_offset = None
    state.go([state.at(state.pose[:3, 3] + [0, 0, state.config.approach_height])], label="retreat")


def lift(state: CompileState, height: float) -> None:
    """Move straight up by ``height`` [m]."""
    if not 0 < height <= 0.4:
        raise SkillError(f"lift({height}): height must be in (0, 0.4] m")
    state.go([state.at(state.pose[:3, 3] + [0, 0, height])], label="lift")


def follow(state: CompileState, path: Sequence[Keypoint3D]) -> None:
    """Carry along ``path``: each point at the surface under it (the highest within
    ``surface_window`` samples either side) plus the clearance and the held object's height."""
    if not path:
        raise SkillError("follow([]): the path is empty")
    surface = np.array([kp.point[2] for kp in path])
    w = state.config.surface_window
    # the highest surface within +-w samples, so the load clears an edge between two samples
    envelope = np.array([surface[max(0, i - w):i + w + 1].max() for i in range(len(surface))])
    poses = []
    for kp, top in zip(path, envelope):
        z = _hold_height(state, top) + state.config.clearance
        poses.append(state.at(np.array([kp.point[0], kp.point[1], max(z, state.config.clearance)])))
    state.go(poses, label="follow", final_epsilon=state.config.path_epsilon)


def rotate(state: CompileState, center: Keypoint3D, angle: float) -> None:
    """Turn the TCP by ``angle`` [rad, counter-clockwise seen from above] about the vertical
    axis through ``center``, on an arc of ROTATE waypoints."""
    if not 0 < abs(angle) <= 2 * np.pi:
        raise SkillError(f"rotate({center.name}, {angle}): angle must be non-zero and at most 2 pi rad")
    axis = np.array([0.0, 0.0, 1.0])
    c = np.array([center.point[0], center.point[1], state.pose[2, 3]])
    n = max(1, int(np.ceil(abs(angle) / state.config.arc_step)))
    start = state.pose
    wps = []
    for k in range(1, n + 1):
        R = rotvec_to_matrix(axis * angle * k / n)
        pose = make_pose(R @ start[:3, :3], c + R @ (start[:3, 3] - c))
        eps = state.config.rotation_epsilon * (1 if k == n else 3)
        wps.append(Waypoint(pose, Action.ROTATE, eps, f"rotate {k}/{n}", center=c, axis=axis))
    state.steps.append(Segment(tuple(wps), "rotate"))
    state.pose = wps[-1].pose


def press(state: CompileState, target: Keypoint3D) -> None:
    """Close the fingers, travel above ``target``, press ``press_depth`` into it, back off."""
    state.steps.append(GripperAction(0.0, label="close to press"))
    touch = target.point + [0, 0, -state.config.press_depth]
    above = target.point + [0, 0, state.config.approach_height]
    _travel(state, above, None, label=f"approach {target.name}")
    state.go([state.at(touch)], label=f"press {target.name}")
    state.go([state.at(above)], label="back off")


def _hook_line(state: CompileState, path: Sequence[Keypoint3D], name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """The unit direction of ``path`` in the table plane, and the height to hook at: a
    ``hook_depth`` below the surface seen at the path's start."""
    if len(path) < 2:
        raise SkillError(f"{name}(path): the path needs a start (on the handle) and an end")
    d = path[-1].point[:2] - path[0].point[:2]
    if np.linalg.norm(d) < 0.01:
        raise SkillError(f"{name}(path): the path is shorter than 1 cm")
    return path[0].point, d / np.linalg.norm(d), float(path[0].point[2] - state.config.hook_depth)


def pull(state: CompileState, path: Sequence[Keypoint3D]) -> None:
    """Open a drawer or door: closed fingers go down just behind the handle at the path's
    start (``hook_offset`` against the pull), drag it along the path, and lift out."""
    start, direction, z = _hook_line(state, path, "pull")
    state.steps.append(GripperAction(0.0, label="close to hook"))
    hook = np.array([*(start[:2] - direction * state.config.hook_offset), z])
    _travel(state, hook, _yaw_across(state, direction), label="hook the handle")
    drag = [np.array([*(kp.point[:2] - direction * state.config.hook_offset), z]) for kp in path[1:]]
    state.go([state.at(p) for p in drag], label="pull", final_epsilon=state.config.path_epsilon)
    state.go([state.at(state.pose[:3, 3] + [0, 0, state.config.approach_height])], label="lift out")


def push(state: CompileState, path: Sequence[Keypoint3D]) -> None:
    """Close a drawer or slide an object: closed fingers go down just in front of the path's
    start (``hook_offset`` before it), push along the path, and lift out."""
    start, direction, z = _hook_line(state, path, "push")
    state.steps.append(GripperAction(0.0, label="close to push"))
    contact = np.array([*(start[:2] - direction * state.config.hook_offset), z])
    _travel(state, contact, _yaw_across(state, direction), label="approach push")
    shove = [np.array([*kp.point[:2], z]) for kp in path[1:]]
    state.go([state.at(p) for p in shove], label="push", final_epsilon=state.config.path_epsilon)
    state.go([state.at(state.pose[:3, 3] + [0, 0, state.config.approach_height])], label="lift out")


def _yaw_across(state: CompileState, direction: np.ndarray) -> np.ndarray:
    """Top-down orientation with the finger pads' flat side facing ``direction``."""
    y = np.array([-direction[1], direction[0], 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([np.cross(y, z), y, z])


KP, PATH, NUM = ArgType.KEYPOINT, ArgType.PATH, ArgType.NUMBER
SKILLS: dict[str, Skill] = {s.name: s for s in (
    Skill("move_to", (Param("target", KP),), move_to.__doc__ or "", move_to),
    Skill("grasp", (Param("target", KP),), grasp.__doc__ or "", grasp),
    Skill("release", (), release.__doc__ or "", release),
    Skill("lift", (Param("height", NUM, "m"),), lift.__doc__ or "", lift),
    Skill("follow", (Param("path", PATH),), follow.__doc__ or "", follow),
    Skill("rotate", (Param("center", KP), Param("angle", NUM, "rad")), rotate.__doc__ or "", rotate),
    Skill("press", (Param("target", KP),), press.__doc__ or "", press),
    Skill("pull", (Param("path", PATH),), pull.__doc__ or "", pull),
    Skill("push", (Param("path", PATH),), push.__doc__ or "", push),
)}


@dataclass(frozen=True)
class SkillCall:
    """One call of a program: a registered skill name and its bound arguments."""

    name: str
    args: tuple[Any, ...] = ()

    def __str__(self) -> str:
        def show(a: Any) -> str:
            if isinstance(a, Keypoint3D):
                return a.name
            if isinstance(a, (list, tuple)):
                return "[" + ", ".join(show(x) for x in a) + "]"
            return f"{a:g}" if isinstance(a, float) else str(a)
        return f"{self.name}({', '.join(show(a) for a in self.args)})"


def check_call(call: SkillCall) -> Skill:
    """The skill of ``call`` after checking its argument count and types."""
    skill = SKILLS.get(call.name)
    if skill is None:
        raise SkillError(f"{call}: unknown skill '{call.name}'; skills are {sorted(SKILLS)}")
    if len(call.args) != len(skill.params):
        raise SkillError(f"{call}: {call.name} takes {len(skill.params)} argument(s) "
                         f"({', '.join(p.name for p in skill.params)}), got {len(call.args)}")
    for param, arg in zip(skill.params, call.args):
        ok = {
            KP: isinstance(arg, Keypoint3D),
            PATH: isinstance(arg, (list, tuple)) and all(isinstance(a, Keypoint3D) for a in arg),
            NUM: isinstance(arg, (int, float)) and not isinstance(arg, bool) and np.isfinite(arg),
        }[param.type]
        if not ok:
            raise SkillError(f"{call}: argument '{param.name}' must be a {param.type.value}, got {type(arg).__name__}")
    return skill


def compile_program(calls: Sequence[SkillCall], start_pose: Pose, config: SkillConfig | None = None) -> list[MotionStep]:
    """Motion steps for ``calls`` starting from the TCP pose ``start_pose`` (T_base_tcp)."""
    state = CompileState(start_pose.copy(), config or SkillConfig())
    for call in calls:
        skill = check_call(call)
        try:
            skill.compile(state, *call.args)
        except SkillError:
            raise
        except ValueError as e:
            raise SkillError(f"{call}: {e}") from e
    return state.steps
