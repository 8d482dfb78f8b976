"""From a parsed sketch to 3D targets: each drawn keypoint lifted into the arm's base frame.

Sketch pixels (``rovid.instruction``) have their origin at the top-left pixel's corner;
``CameraView`` uses OpenCV's (pixel centres at integers), hence the half-pixel shift here.
All points are in the base frame of the view's arm, in metres; angles in radians, positive
counter-clockwise seen from above (about base +z).

- an arrow's tail -> a grasp on the object there (from the ``GraspPlanner``);
- its shaft waypoints -> the surface points under them (skills add the clearance);
- its head -> the surface point under it (the place point);
- a circle's centre -> the affordance point, with a grasp when there is something to grasp;
- a circle with a curved arrow -> the rotation centre and the signed angle swept by the arrow.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from rovid.geometry import CameraView, DepthMissing, OutsideImage
from rovid.grasp import GraspError, GraspPlanner
from rovid.instruction import Arrow, Circle, Instruction, Point
from rovid.skills import Keypoint3D

log = logging.getLogger(__name__)


class TargetError(ValueError):
    """A keypoint cannot be placed in 3D; the message names the keypoint and its pixel."""


@dataclass(frozen=True)
class ArrowTargets:
    """An arrow in 3D: ``tail`` (with its grasp), ``waypoints``, ``head``; ``arm`` 1/2 or None."""

    tail: Keypoint3D
    waypoints: tuple[Keypoint3D, ...]
    head: Keypoint3D
    arm: int | None = None

    @property
    def path(self) -> tuple[Keypoint3D, ...]:
        return (self.tail, *self.waypoints, self.head)


@dataclass(frozen=True)
class CircleTargets:
    """A circle in 3D: its ``center`` (with a grasp if there is an object to grasp), and for a
    rotation the signed ``angle`` [rad] the curved arrow sweeps about the centre."""

    center: Keypoint3D
    angle: float | None = None
    arm: int | None = None


SymbolTargets = ArrowTargets | CircleTargets


@dataclass(frozen=True)
class StepTargets:
    """One colour step's symbols in 3D, in drawing order."""

    step: int
    color: str
    symbols: tuple[SymbolTargets, ...]


def to_view_pixel(p: Point) -> tuple[float, float]:
    """A sketch point (corner origin) as a ``CameraView`` pixel (centre origin)."""
    return (p[0] - 0.5, p[1] - 0.5)


class TargetBuilder:
    """Lifts instructions with one view and one grasp planner."""

    def __init__(self, view: CameraView, grasps: GraspPlanner):
        self.view = view
        self.grasps = grasps

    def build(self, instruction: Instruction) -> tuple[StepTargets, ...]:
        """3D targets for every step, in colour order."""
        k = self.view.intrinsics
        if (instruction.width, instruction.height) != (k.width, k.height):
            raise TargetError(
                f"the sketch is {instruction.width}x{instruction.height} px but camera {self.view.camera} "
                f"images are {k.width}x{k.height} px; draw on a full-resolution snapshot of that camera")
        return tuple(
            StepTargets(s.step, s.color, tuple(self._symbol(sym, f"step {s.step} ({s.color})") for sym in s.symbols))
            for s in sorted(instruction.steps, key=lambda s: s.step)
        )

    def _symbol(self, symbol: Arrow | Circle, where: str) -> SymbolTargets:
        if isinstance(symbol, Arrow):
            return ArrowTargets(
                tail=self.keypoint("tail", symbol.tail, where, grasp=True),  # a drawer handle may not be graspable
                waypoints=self._shaft(symbol, where),
                head=self.keypoint("head", symbol.head, where),
                arm=symbol.arm,
            )
        center = self.keypoint("center", symbol.center, where, grasp=True)
        angle = None if symbol.rotation is None else self.swept_angle(symbol.rotation, center)
        return CircleTargets(center, angle, symbol.arm)

    def _shaft(self, arrow: Arrow, where: str) -> tuple[Keypoint3D, ...]:
        """The shaft's waypoints, each raised to the highest surface seen along the shaft
        half-way to its neighbours: thin edges (a drawer's front panel, a handle) between two
        samples still count."""
        points = arrow.points
        out = []
        for i, p in enumerate(arrow.waypoints, start=1):
            kp = self.keypoint(f"waypoint_{i}", p, where)
            ridge = self._highest_between(points[i - 1], points[i], points[i + 1])
            if ridge > kp.point[2]:
                kp = replace(kp, point=np.array([kp.point[0], kp.point[1], ridge]))
            out.append(kp)
        return tuple(out)

    def _highest_between(self, before: Point, here: Point, after: Point, step_px: float = 2.0) -> float:
        """Highest base-frame z [m] of the surface along before-here-after, from the midpoints."""
        a, b, c = (np.asarray(to_view_pixel(q)) for q in (before, here, after))
        ends = [(a + b) / 2, b, (b + c) / 2]
        samples = [ends[0]]
        for p, q in zip(ends[:-1], ends[1:]):
            n = max(1, int(np.linalg.norm(q - p) / step_px))
            samples += [p + (q - p) * t for t in np.linspace(0, 1, n + 1)[1:]]
        uv = np.array([s for s in samples if self.view.contains(*s)])
        if len(uv) == 0:
            return -np.inf
        idx = np.round(uv).astype(int)
        depth = self.view.depth[idx[:, 1], idx[:, 0]].astype(float)
        points = self.view.lift_many(uv, depth)
        z = points[:, 2][np.isfinite(points[:, 2])]
        return float(z.max()) if len(z) else -np.inf

    def keypoint(self, name: str, p: Point, where: str, grasp: bool = False) -> Keypoint3D:
        """The keypoint ``name`` at sketch point ``p``, lifted to the surface under it; with
        ``grasp``, the grasp there or why there is none."""
        u, v = to_view_pixel(p)
        try:
            point = self.view.lift(u, v)
        except (DepthMissing, OutsideImage) as e:
            raise TargetError(f"{where}: the {name} at pixel ({p[0]:.0f}, {p[1]:.0f}) has no 3D point: {e}") from e
        planned, why, reason = None, "", ""
        if grasp:
            try:
                planned = self.grasps.plan(self.view, (u, v))
            except GraspError as e:
                why, reason = str(e), e.reason
                log.info("%s: nothing to grasp at the %s (%s); it stays a point", where, name, e)
        return Keypoint3D(name, (float(p[0]), float(p[1])), point, planned, why, reason)

    def swept_angle(self, arrow: Arrow, center: Keypoint3D) -> float:
        """Signed angle [rad] the curved arrow sweeps about the centre, measured on the
        horizontal plane through the centre point (seen from above, counter-clockwise > 0)."""
        points = np.array([self._on_plane(to_view_pixel(p), center.point[2]) for p in arrow.points])
        v = points[:, :2] - center.point[:2]
        steps = np.arctan2(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0], np.sum(v[:-1] * v[1:], axis=1))
        return float(np.sum(steps))

    def _on_plane(self, uv: tuple[float, float], z: float) -> np.ndarray:
        """Where the ray of pixel ``uv`` meets the horizontal plane at height ``z`` [m]."""
        ray_cam = self.view.rays(np.array([uv]))[0]
        origin = self.view.camera_position
        direction = self.view.T_base_camera[:3, :3] @ ray_cam
        if abs(direction[2]) < 1e-6:
            raise TargetError(f"pixel ({uv[0]:.0f}, {uv[1]:.0f}) looks parallel to the table")
        return origin + direction * (z - origin[2]) / direction[2]
