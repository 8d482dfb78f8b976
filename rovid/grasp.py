"""Grasp planning from one RGB-D view: which pose, opening and approach grasp the object at a pixel.

Frames and units: every pose and point is in the base frame of the view's arm (``CameraView``),
metres and radians. A grasp pose is ``T_base_tcp`` at the grasp, with the TCP axes of the
parallel gripper: **z** = the approach direction, pointing into the object (down for a top-down
grasp), **y** = the closing direction of the fingers, **x** = y x z (along the finger pads' width).

``GraspPlanner`` is the interface (a learned planner such as AnyGrasp or GraspNet can stand
behind it); ``DepthGraspPlanner`` is the geometric one: support plane, region growing on depth,
the narrowest footprint direction, a swept-volume check of the gripper against the neighbours.
It assumes the support surface is roughly horizontal in the base frame (a table-mounted arm).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, make_pose
from rovid.geometry import CameraView, DepthMissing, OutsideImage

log = logging.getLogger(__name__)

APPROACHES = ("top_down", "angled")


class GraspError(ValueError):
    """No grasp at that pixel. ``reason`` is one of ``outside_image``, ``no_depth``,
    ``nothing_to_grasp``, ``too_small``, ``too_wide``, ``too_flat``, ``collision``; the message
    says what to do."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Grasp:
    """A planned grasp, in the arm's base frame.

    ``pose`` is T_base_tcp at the grasp (z = approach into the object, y = closing direction);
    ``width`` [m] the opening to approach with; ``object_height`` [m] of the object's top above
    the support surface and ``object_top`` [m] its z in the base frame; ``approach`` is
    ``"top_down"`` or ``"angled"``; ``confidence`` in 0..1 ranks grasps (a heuristic score for
    the depth planner, not a probability). ``object_width`` [m] is the object's measured extent
    across the closing direction, ``support_z`` [m] the support surface's z under the grasp.
    """

    pose: Pose
    width: float
    object_height: float
    object_top: float
    approach: str = "top_down"
    confidence: float = 1.0
    object_width: float = math.nan
    support_z: float = math.nan

    def __post_init__(self) -> None:
        pose = np.asarray(self.pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ValueError(f"Grasp.pose must be a finite 4x4 T_base_tcp, got shape {pose.shape}")
        if self.approach not in APPROACHES:
            raise ValueError(f"Grasp.approach: '{self.approach}' is not one of {APPROACHES}")
        if not (np.isfinite(self.width) and self.width > 0):
            raise ValueError(f"Grasp.width: {self.width} m must be a positive opening")
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"Grasp.confidence: {self.confidence} must be in 0..1")
        object.__setattr__(self, "pose", pose)

    @property
    def position(self) -> NDArray[np.float64]:
        """The TCP position [m] at the grasp."""
        return self.pose[:3, 3].copy()

    @property
    def approach_axis(self) -> NDArray[np.float64]:
        """Unit approach direction (the TCP z axis), pointing into the object."""
        return self.pose[:3, 2].copy()

    @property
    def closing_axis(self) -> NDArray[np.float64]:
        """Unit direction the fingers close along (the TCP y axis)."""
        return self.pose[:3, 1].copy()

    @property
    def yaw(self) -> float:
        """Angle [rad] of the TCP x axis in the base xy plane, in (-pi, pi]."""
        return float(np.arctan2(self.pose[1, 0], self.pose[0, 0]))

    def pregrasp(self, offset: float = 0.1) -> Pose:
        """The grasp pose moved back ``offset`` [m] against the approach direction: where to
        arrive before descending onto the object (same orientation)."""
        out = self.pose.copy()
        out[:3, 3] -= offset * self.pose[:3, 2]
        return out


@runtime_checkable
class GraspPlanner(Protocol):
    """Anything that turns a view and a pixel on an object into a ``Grasp``.

    ``pixel`` is (u, v) in the view's image (OpenCV pixel coordinates). Raises ``GraspError``
    when there is no feasible grasp there.
    """

    def plan(self, view: CameraView, pixel: tuple[float, float]) -> Grasp: ...


@dataclass(frozen=True)
class GripperGeometry:
    """A parallel gripper in its TCP frame [m] (defaults: the sim's gripper, sim_backends.robots).

    The fingers close along the TCP y axis; each pad is ``finger_width`` along x,
    ``finger_thickness`` along y and ``finger_length`` along the approach, its tip
    ``tip_beyond_tcp`` ahead of the TCP. The palm is ``palm_size`` (x, y) and starts
    ``palm_behind_tcp`` behind the TCP, ``palm_depth`` long.
    """

    max_opening: float = 0.085
    finger_width: float = 0.02
    finger_thickness: float = 0.012
    finger_length: float = 0.07
    tip_beyond_tcp: float = 0.015
    palm_size: tuple[float, float] = (0.05, 0.11)
    palm_behind_tcp: float = 0.045
    palm_depth: float = 0.07

    def __post_init__(self) -> None:
        for name in ("max_opening", "finger_width", "finger_thickness", "finger_length", "palm_depth"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GripperGeometry.{name}: {getattr(self, name)} m must be positive")
        if len(self.palm_size) != 2 or min(self.palm_size) <= 0:
            raise ValueError(f"GripperGeometry.palm_size: {self.palm_size} must be two positive lengths (x, y) [m]")


@dataclass(frozen=True)
class DepthGraspConfig:
    """Parameters of ``DepthGraspPlanner`` (metres, degrees where named ``_deg``).

    ``roi_radius``: how far around the pixel the planner looks. ``min_object_height``: what rises
    less than this above the support is the support; ``max_object_height``: the support is looked
    for no further than this below the pixel (not the floor beyond the table's edge). ``edge_jump``: a depth step between
    neighbouring pixels that separates two objects. ``width_margin``: added to the object's width
    (both sides together) for the approach opening; ``min_clearance``: the object must be at
    least this much narrower than the maximum opening. ``max_grasp_depth``: the TCP goes
    ``min(height / 2, max_grasp_depth)`` below the top, and the fingertips stay ``tip_clearance``
    above the support; ``min_engagement``: less than this of the object between the pads is too
    flat. ``colour_fallback``: separate an object from a larger surface it touches at the same
    depth by colour edges. ``collision_margin`` pads the gripper's boxes; ``approach_distance`` is the pregrasp
    distance whose swept volume is checked. ``yaw_offsets_deg`` are the alternatives to the
    narrowest direction, in order; ``tilts_deg`` the angled approaches (the hand pitched about the
    closing axis) tried when every top-down grasp collides.
    """

    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    roi_radius: float = 0.15
    max_object_height: float = 0.4
    min_object_height: float = 0.012
    edge_jump: float = 0.012
    seed_search_px: int = 6
    min_points: int = 30
    width_margin: float = 0.02
    min_clearance: float = 0.004
    max_grasp_depth: float = 0.025
    tip_clearance: float = 0.005
    min_engagement: float = 0.004
    collision_margin: float = 0.005
    footprint_tolerance: float = 0.005
    max_colliding_points: int = 3
    approach_distance: float = 0.1
    colour_fallback: bool = True
    yaw_offsets_deg: tuple[float, ...] = (0.0, 90.0, 15.0, -15.0, 75.0, 105.0, 30.0, -30.0, 60.0, 120.0, 45.0, -45.0)
    tilts_deg: tuple[float, ...] = (30.0, -30.0, 45.0, -45.0)

    def __post_init__(self) -> None:
        positive = ("roi_radius", "min_object_height", "edge_jump", "width_margin", "max_grasp_depth", "approach_distance")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"DepthGraspConfig.{name}: {getattr(self, name)} must be positive")
        if self.min_clearance >= self.gripper.max_opening:
            raise ValueError(f"DepthGraspConfig.min_clearance: {self.min_clearance} m leaves no opening")
        if any(not 0 < abs(t) < 90 for t in self.tilts_deg):
            raise ValueError(f"DepthGraspConfig.tilts_deg: {self.tilts_deg} must be in (-90, 90) deg, not 0")


@dataclass
class _Segment:
    """What the planner learned about the object at the pixel (internal)."""

    points: NDArray[np.float64]  # Nx3, the object's points (base frame)
    heights: NDArray[np.float64]  # N, above the support
    obstacles: NDArray[np.float64]  # Mx3, everything else that rises above the support
    plane: NDArray[np.float64]  # (a, b, c): support z = a x + b y + c
    top_height: float
    colour_split: bool = False  # separated from a larger surface by colour edges


class DepthGraspPlanner:
    """Geometric grasps from the depth around a pixel. See the module docstring for frames.

    1. The support plane: the lowest surface holding a large share of the points around the
       pixel and at most ``max_object_height`` below it (a 5 mm histogram of z), refined by a
       least-squares plane through its inliers.
    2. The object: pixels rising ``min_object_height`` above the support, connected to the seed
       pixel without a depth step larger than ``edge_jump`` (region growing on a median-filtered
       depth image, which fills D435 holes from their far side).
    3. The closing direction: the direction across which the object's footprint (its points
       projected on the table) is narrowest, searched at 1 deg (rotating calipers); this is the
       PCA minor axis for elongated objects and still well defined for square ones.
    4. The candidates: that direction, then the rotated ones in ``yaw_offsets_deg``, each with
       width = extent + margin (clamped to the maximum opening); the first whose gripper boxes
       (fingers, palm, and their path from the pregrasp) hold no neighbour's point wins. When every
       top-down candidate collides, the same candidates pitched by ``tilts_deg`` are tried
       ("angled").
    """

    def __init__(self, config: DepthGraspConfig | None = None):
        self.config = config or DepthGraspConfig()

    # -- the interface ---------------------------------------------------------------------
    def plan(self, view: CameraView, pixel: tuple[float, float]) -> Grasp:
        """The grasp of the object at ``pixel`` (u, v) of ``view``; ``GraspError`` if none."""
        u, v = float(pixel[0]), float(pixel[1])
        where = f"pixel ({u:.0f}, {v:.0f}) of camera {view.camera}"
        try:
            seed_depth = view.depth_at(u, v)
        except DepthMissing as e:
            raise GraspError(f"no grasp at {where}: {e}", "no_depth") from e
        except OutsideImage as e:
            raise GraspError(f"no grasp at {where}: {e}", "outside_image") from e
        seg = self._segment(view, u, v, seed_depth, where)
        return self._choose(seg, where)

    # -- 1 + 2: support plane and segmentation ---------------------------------------------
    def _segment(self, view: CameraView, u: float, v: float, seed_depth: float, where: str) -> _Segment:
        cfg, intr = self.config, view.intrinsics
        half = int(math.ceil(max(intr.fx, intr.fy) * cfg.roi_radius / seed_depth))
        ui, vi = int(round(u)), int(round(v))
        r0, r1 = max(vi - half, 0), min(vi + half + 1, intr.height)
        c0, c1 = max(ui - half, 0), min(ui + half + 1, intr.width)
        raw = view.depth[r0:r1, c0:c1].astype(np.float32)
        # Holes (stereo shadows, dropouts) take the farthest depth around them, then a 5x5
        # median removes the sensor noise but keeps the object edges.
        filled = np.where(raw > 0, raw, cv2.dilate(raw, np.ones((5, 5), np.uint8)))
        smooth = cv2.medianBlur(filled, 5)
        full = np.zeros(view.depth.shape, np.float32)
        full[r0:r1, c0:c1] = smooth
        pts = view.organized_cloud((slice(r0, r1), slice(c0, c1)), depth=full)
        valid = np.isfinite(pts[..., 2])
        if np.count_nonzero(valid) < cfg.min_points:
            raise GraspError(f"no grasp at {where}: almost no depth around it; check the camera's view", "no_depth")

        seed_z = float(view.lift(u, v, seed_depth)[2])
        near = valid & (pts[..., 2] > seed_z - cfg.max_object_height)
        plane = self._support_plane(pts[near], where)
        height = np.full(smooth.shape, np.nan)
        height[valid] = pts[valid][:, 2] - (plane[0] * pts[valid][:, 0] + plane[1] * pts[valid][:, 1] + plane[2])
        raised = valid & (height > cfg.min_object_height)

        # Depth steps cut the raised region into objects. An object standing against a larger
        # surface at the same depth (a cabinet's side) merges with it and runs off the region;
        # then colour edges cut too (not first: texture would split real objects).
        su, sv = ui - c0, vi - r0
        cuts = self._depth_steps(smooth)
        obj = self._grow(cuts, raised, smooth, height, su, sv, where)
        colour_split = False
        if self._runs_off(obj) and cfg.colour_fallback:
            rgb = view.rgb[r0:r1, c0:c1]
            colour = np.max([cv2.Canny(np.ascontiguousarray(rgb[..., ch]), 40, 120) for ch in range(3)], axis=0) > 0
            split = self._grow(cuts | colour, raised, smooth, height, su, sv, where)
            if not self._runs_off(split) and np.count_nonzero(split) >= cfg.min_points:
                log.info("grasp at %s: object separated from a larger surface by colour edges", where)
                obj, colour_split = split, True
        if self._runs_off(obj):
            raise GraspError(
                f"no grasp at {where}: what is there extends more than {cfg.roi_radius:.2f} m from the pixel or off "
                f"the image (a large object, or one touching a larger one at the same depth), far wider than the "
                f"gripper's {cfg.gripper.max_opening:.3f} m opening; move the object clear of its neighbour or pick another",
                "too_wide")
        if np.count_nonzero(obj) < cfg.min_points:
            raise GraspError(f"no grasp at {where}: the object there is only {np.count_nonzero(obj)} px, too small "
                             f"to plan on; use a closer camera or mark a larger object", "too_small")

        points, heights = pts[obj], height[obj]
        h_hi = float(np.percentile(heights, 95))
        top = float(np.median(heights[heights >= h_hi - 0.01]))
        others = raised & ~cv2.dilate(obj.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        return _Segment(points, heights, pts[others], plane, top, colour_split)

    def _depth_steps(self, depth: NDArray[np.float32]) -> NDArray[np.bool_]:
        """Pixels on either side of a depth step larger than ``edge_jump`` to a 4-neighbour."""
        d = depth.astype(np.float64)
        edge = np.zeros(d.shape, bool)
        jump_x = np.abs(np.diff(d, axis=1)) > self.config.edge_jump
        jump_y = np.abs(np.diff(d, axis=0)) > self.config.edge_jump
        edge[:, 1:] |= jump_x
        edge[:, :-1] |= jump_x
        edge[1:, :] |= jump_y
        edge[:-1, :] |= jump_y
        return edge

    def _grow(self, cuts: NDArray[np.bool_], raised: NDArray[np.bool_], depth: NDArray[np.float32],
              height: NDArray[np.float64], su: int, sv: int, where: str) -> NDArray[np.bool_]:
        """The raised pixels 4-connected to the seed (su, sv) without crossing ``cuts``."""
        cfg = self.config
        _, labels = cv2.connectedComponents((raised & ~cuts).astype(np.uint8), connectivity=4)
        label = self._seed_label(labels, su, sv, cfg.seed_search_px)
        if label == 0:
            h_seed = height[sv, su]
            if np.isfinite(h_seed) and h_seed < cfg.min_object_height:
                raise GraspError(
                    f"nothing to grasp at {where}: it is on the support surface ({h_seed * 1000:.0f} mm above it); "
                    f"put the mark on the object itself", "nothing_to_grasp")
            raise GraspError(f"nothing to grasp at {where}: no object surface found there; put the mark "
                             f"on the object's top", "nothing_to_grasp")
        obj = labels == label
        # Give back the 1-px rims the cut took off the object: raised pixels no component claims
        # whose depth continues the object's (not the far side of the step).
        k3 = np.ones((3, 3), np.uint8)
        near_max = cv2.dilate(np.where(obj, depth, 0.0).astype(np.float32), k3)
        near_min = -cv2.dilate(np.where(obj, -depth, -np.inf).astype(np.float32), k3)
        rim = (near_max > 0) & raised & (labels == 0)
        rim &= (depth <= near_max + cfg.edge_jump) & (depth >= near_min - cfg.edge_jump)
        obj |= rim
        # An opening drops single pixels and 1-px spurs (flying pixels on the far side of an edge).
        return obj & cv2.morphologyEx(obj.astype(np.uint8), cv2.MORPH_OPEN, k3).astype(bool)

    @staticmethod
    def _runs_off(obj: NDArray[np.bool_]) -> bool:
        return bool(obj[0, :].any() or obj[-1, :].any() or obj[:, 0].any() or obj[:, -1].any())

    @staticmethod
    def _seed_label(labels: NDArray[np.int32], su: int, sv: int, search: int) -> int:
        if labels[sv, su]:
            return int(labels[sv, su])
        r0, c0 = max(sv - search, 0), max(su - search, 0)
        win = labels[r0:sv + search + 1, c0:su + search + 1]
        rr, cc = np.nonzero(win)
        if rr.size == 0:
            return 0
        k = int(np.argmin((rr + r0 - sv) ** 2 + (cc + c0 - su) ** 2))
        return int(win[rr[k], cc[k]])

    def _support_plane(self, pts: NDArray[np.float64], where: str) -> NDArray[np.float64]:
        """(a, b, c) of the support plane z = a x + b y + c [m] among ``pts`` (Nx3)."""
        z = pts[:, 2]
        lo, hi = float(np.min(z)), float(np.max(z))
        bins = max(int(math.ceil((hi - lo) / 0.005)), 1)
        counts, edges = np.histogram(z, bins=bins, range=(lo, lo + bins * 0.005))
        smooth = np.convolve(np.pad(counts, 1), [1, 2, 1], mode="valid")
        significant = smooth >= max(0.25 * smooth.max(), 0.05 * len(z))
        k = int(np.argmax(significant))  # the lowest significant bin, then climb to its peak
        while k + 1 < len(smooth) and smooth[k + 1] > smooth[k]:
            k += 1
        z0 = 0.5 * (edges[k] + edges[k + 1])
        inl = np.abs(z - z0) < 0.01
        z0 = float(np.median(z[inl]))
        inl = np.abs(z - z0) < 0.008
        A = np.column_stack([pts[inl, 0], pts[inl, 1], np.ones(np.count_nonzero(inl))])
        if len(A) >= 50 and np.ptp(A[:, 0]) > 0.05 and np.ptp(A[:, 1]) > 0.05:
            abc, *_ = np.linalg.lstsq(A, z[inl], rcond=None)
            if math.hypot(abc[0], abc[1]) < math.tan(math.radians(10)):
                return abc
            log.warning("grasp at %s: support plane tilted %.1f deg, assuming a horizontal one",
                        where, math.degrees(math.atan(math.hypot(abc[0], abc[1]))))
        return np.array([0.0, 0.0, z0])

    # -- 3 + 4: direction, candidates, collision checks -------------------------------------
    def _choose(self, seg: _Segment, where: str) -> Grasp:
        cfg, grip = self.config, self.config.gripper
        xy = seg.points[:, :2]
        thetas = np.radians(np.arange(0.0, 180.0, 1.0))
        widths, _ = self._extents(xy, thetas)
        k = int(np.argmin(widths))
        fine = thetas[k] + np.radians(np.arange(-1.0, 1.01, 0.1))
        fine_w, _ = self._extents(xy, fine)
        theta0, narrow = float(fine[int(np.argmin(fine_w))]), float(fine_w.min())
        limit = grip.max_opening - cfg.min_clearance
        if narrow > limit:
            raise GraspError(
                f"no grasp at {where}: the object is {narrow:.3f} m across its narrowest side, wider than the "
                f"gripper's {grip.max_opening:.3f} m maximum opening; it needs another gripper or a push", "too_wide")
        if seg.top_height - (cfg.tip_clearance + grip.tip_beyond_tcp) < cfg.min_engagement:
            raise GraspError(
                f"no grasp at {where}: the object is only {seg.top_height * 1000:.0f} mm tall; the fingertips reach "
                f"{grip.tip_beyond_tcp * 1000:.0f} mm ahead of the TCP and must stay {cfg.tip_clearance * 1000:.0f} mm "
                f"above the support, so the pads would not hold it (too flat); slide it to an edge or push it instead",
                "too_flat")

        candidates = []
        for off in cfg.yaw_offsets_deg:
            theta = theta0 + math.radians(off)
            w_obj, centre = self._extent_and_centre(xy, theta)
            if w_obj <= limit:
                candidates.append((off, theta, w_obj, centre))
        worst = None
        for tilt in (0.0, *cfg.tilts_deg):
            for off, theta, w_obj, centre in candidates:
                grasp, hits = self._candidate(seg, theta, w_obj, centre, tilt, off)
                if grasp is not None and len(hits) <= cfg.max_colliding_points:
                    if tilt or off:
                        log.info("grasp at %s: %s at %+.0f deg from the narrowest direction", where, grasp.approach, off)
                    return grasp
                if worst is None and len(hits):
                    worst = (hits, centre, off)
        raise GraspError(self._blocked_message(where, seg, worst, len(candidates)), "collision")

    @staticmethod
    def _extents(xy: NDArray[np.float64], thetas: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Footprint extent [m] along each direction ``theta`` and the middle of it, ignoring the
        3 most extreme points on each side (stray pixels)."""
        proj = xy @ np.vstack([np.cos(thetas), np.sin(thetas)])
        k = min(3, (len(xy) - 1) // 2)
        lo = np.partition(proj, k, axis=0)[k]
        hi = np.partition(proj, len(xy) - 1 - k, axis=0)[len(xy) - 1 - k]
        return hi - lo, 0.5 * (hi + lo)

    def _extent_and_centre(self, xy: NDArray[np.float64], theta: float) -> tuple[float, NDArray[np.float64]]:
        (w, w_perp), (m, m_perp) = self._extents(xy, np.array([theta, theta + math.pi / 2]))
        c, s = math.cos(theta), math.sin(theta)
        centre = m * np.array([c, s]) + m_perp * np.array([-s, c])
        return float(w), centre

    def _candidate(self, seg: _Segment, theta: float, w_obj: float, centre: NDArray[np.float64],
                   tilt_deg: float, yaw_off_deg: float) -> tuple[Grasp | None, NDArray[np.float64]]:
        """The grasp closing along ``theta`` at ``centre`` pitched by ``tilt_deg``, and the
        obstacle points its gripper boxes hold (None if the fingertips cannot clear the table)."""
        cfg, grip = self.config, self.config.gripper
        width = min(w_obj + cfg.width_margin, grip.max_opening)
        a, b, c = seg.plane
        support = float(a * centre[0] + b * centre[1] + c)
        R = self._orientation(theta, centre, math.radians(tilt_deg))
        depth = min(seg.top_height / 2, cfg.max_grasp_depth)
        tcp = np.array([centre[0], centre[1], support + seg.top_height - depth])
        # Keep the lowest fingertip corner tip_clearance above the support.
        corners = np.array([[sx * grip.finger_width / 2, sy * (width / 2 + grip.finger_thickness), grip.tip_beyond_tcp]
                            for sx in (-1, 1) for sy in (-1, 1)])
        lowest = float(np.min(corners @ R.T[:, 2])) + tcp[2]
        tcp[2] += max(0.0, support + cfg.tip_clearance - lowest)
        if support + seg.top_height - tcp[2] < cfg.min_engagement:
            return None, np.empty((0, 3))  # tilted this far, the pads would miss the object
        hits = self._collisions(seg.obstacles, R, tcp, width, centre, seg)
        confidence = 1.0 - 0.3 * min(abs(((yaw_off_deg + 90.0) % 180.0) - 90.0), 90.0) / 90.0
        confidence *= 0.7 if tilt_deg else 1.0
        confidence *= 0.8 if w_obj + cfg.width_margin > grip.max_opening else 1.0
        confidence *= 0.8 if len(seg.points) < 100 else 1.0
        confidence *= 0.7 if seg.colour_split else 1.0
        grasp = Grasp(
            pose=make_pose(R, tcp), width=width, object_height=seg.top_height,
            object_top=support + seg.top_height, approach="angled" if tilt_deg else "top_down",
            confidence=round(confidence, 3), object_width=w_obj, support_z=support,
        )
        return grasp, hits

    @staticmethod
    def _orientation(theta: float, centre: NDArray[np.float64], tilt: float) -> NDArray[np.float64]:
        """TCP rotation closing along ``theta`` (y), approach down (z), x = y x z, with x pointing
        away from the base's z axis (the least wrist rotation from a forward-pointing hand), then
        pitched by ``tilt`` [rad] about y."""
        y = np.array([math.cos(theta), math.sin(theta), 0.0])
        z = np.array([0.0, 0.0, -1.0])
        x = np.cross(y, z)
        if float(x[:2] @ centre) < 0:
            x, y = -x, -y
        R = np.column_stack([x, y, z])
        if tilt:
            ct, st = math.cos(tilt), math.sin(tilt)
            R = R @ np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
        return R

    def _collisions(self, obstacles: NDArray[np.float64], R: NDArray[np.float64], tcp: NDArray[np.float64],
                    width: float, centre: NDArray[np.float64], seg: _Segment) -> NDArray[np.float64]:
        """Obstacle points (base frame) inside the gripper's padded boxes at the grasp pose or on
        its straight path from the pregrasp. Points on the object's own footprint are not
        obstacles (its side walls seen obliquely, which the segmentation may cut off)."""
        cfg, grip = self.config, self.config.gripper
        if len(obstacles) == 0:
            return obstacles
        m, back = cfg.collision_margin, cfg.approach_distance
        q = (obstacles - tcp) @ R  # into the TCP frame: x, y, z (z along the approach)
        tip = grip.tip_beyond_tcp + m
        fx = grip.finger_width / 2 + m
        fy = width / 2 + grip.finger_thickness + m
        finger_back = grip.tip_beyond_tcp - grip.finger_length - back
        in_hand = (np.abs(q[:, 0]) <= fx) & (np.abs(q[:, 1]) <= fy) & (q[:, 2] <= tip) & (q[:, 2] >= finger_back)
        px, py = grip.palm_size[0] / 2 + m, grip.palm_size[1] / 2 + m
        palm_front = -grip.palm_behind_tcp + m
        palm_back = -grip.palm_behind_tcp - grip.palm_depth - back
        in_palm = (np.abs(q[:, 0]) <= px) & (np.abs(q[:, 1]) <= py) & (q[:, 2] <= palm_front) & (q[:, 2] >= palm_back)
        hits = obstacles[in_hand | in_palm]
        if len(hits):
            hits = hits[~self._on_footprint(hits, seg)]
        return hits

    def _on_footprint(self, points: NDArray[np.float64], seg: _Segment) -> NDArray[np.bool_]:
        """Which ``points`` stand on the object's footprint (within ``footprint_tolerance``) and no
        higher than its top."""
        tol = self.config.footprint_tolerance
        hull = cv2.convexHull(seg.points[:, :2].astype(np.float32)).reshape(-1, 2).astype(np.float64)
        if len(hull) < 3:
            inside = np.linalg.norm(points[:, :2] - hull.mean(axis=0), axis=1) <= tol
        else:
            # Signed distance to each hull edge, positive inwards; inside (within tol) if none < -tol.
            edges = np.roll(hull, -1, axis=0) - hull
            normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / np.linalg.norm(edges, axis=1, keepdims=True)
            normals *= np.sign(np.einsum("kd,kd->k", hull.mean(axis=0) - hull, normals))[:, None]
            signed = np.einsum("nkd,kd->nk", points[:, None, :2] - hull[None], normals)
            inside = np.all(signed >= -tol, axis=1)
        a, b, c = seg.plane
        below_top = points[:, 2] - (a * points[:, 0] + b * points[:, 1] + c) <= seg.top_height + tol
        return inside & below_top

    def _blocked_message(self, where: str, seg: _Segment, worst: tuple | None, n_candidates: int) -> str:
        if worst is None:
            return f"no grasp at {where}: no collision-free candidate among {n_candidates}; move the neighbours away"
        hits, centre, _ = worst
        a, b, c = seg.plane
        nearest = hits[int(np.argmin(np.linalg.norm(hits[:, :2] - centre, axis=1)))]
        tall = float(np.max(hits[:, 2] - (a * hits[:, 0] + b * hits[:, 1] + c)))
        dist = float(np.linalg.norm(nearest[:2] - centre))
        return (f"no grasp at {where}: every top-down and angled grasp ({n_candidates} yaws) hits a neighbour "
                f"up to {tall * 1000:.0f} mm tall, {dist * 1000:.0f} mm from the object's centre (at "
                f"{np.round(nearest, 3).tolist()} m); move it at least a finger's width away or pick another object")
