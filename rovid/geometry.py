"""Pixels, depth and 3D points: one RGB-D frame seen from an arm's base frame.

Conventions (stated once, here):

* Pixel coordinates are OpenCV's: ``(u, v)`` with u to the right and v down, the centre of
  the top-left pixel at (0, 0), so pixel ``(u, v)`` is ``depth[round(v), round(u)]``.
* The camera frame is OpenCV's: x right, y down, z forward along the optical axis. Depth is
  the z coordinate [m] (not the range along the ray); 0 means no depth.
* Points are in metres. ``T_base_camera`` is the pose of the camera in the arm's base frame
  (``drivers.poses``), so ``p_base = T_base_camera @ p_camera``.
* Distortion follows ``drivers.Intrinsics``: ``"none"``; ``"brown_conrady"`` is OpenCV's
  forward model (k1, k2, p1, p2, k3 distort ideal normalised coordinates into the image, as
  ``cv2.projectPoints``); ``"inverse_brown_conrady"`` is librealsense's, whose coefficients map
  image coordinates to ideal ones (deprojection is then closed-form, projection iterative).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.camera import Frame, Intrinsics
from drivers.poses import Pose, invert

if TYPE_CHECKING:
    from drivers.cell import Cell

DISTORTION_MODELS = ("none", "brown_conrady", "inverse_brown_conrady")
MAX_DEPTH_WINDOW = 15  # px, the largest window depth_at grows to before giving up
# Iterate the undistortion until it converges (OpenCV's default is a fixed 5 iterations).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-9)


class DepthMissing(ValueError):
    """No valid depth around a pixel (a stereo shadow, a dark or shiny surface, out of range)."""


class OutsideImage(ValueError):
    """A pixel is outside the image, or a point does not project into the camera."""


@dataclass(frozen=True, eq=False)
class CameraView:
    """One RGB-D frame with its intrinsics and the camera's pose in an arm's base frame.

    ``T_base_camera`` [4x4, m] is the pose of the camera in the base frame of arm ``arm``;
    every 3D point this class returns or takes is in that base frame unless the method says
    "camera". Build one from a live cell with ``CameraView.capture``.
    """

    frame: Frame
    intrinsics: Intrinsics
    T_base_camera: Pose
    camera: str = "camera"
    arm: str = "base"
    _T_camera_base: Pose = field(init=False, repr=False)
    _dist: NDArray[np.float64] | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        intr = self.intrinsics
        if intr.model not in DISTORTION_MODELS:
            raise ValueError(f"camera {self.camera}: distortion model '{intr.model}' is not one of {DISTORTION_MODELS}")
        if self.frame.depth.shape != (intr.height, intr.width):
            raise ValueError(
                f"camera {self.camera}: depth is {self.frame.depth.shape[1]}x{self.frame.depth.shape[0]} px "
                f"but the intrinsics are for {intr.width}x{intr.height} px"
            )
        T = np.asarray(self.T_base_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"camera {self.camera}: T_base_camera must be a finite 4x4 pose, got shape {T.shape}")
        object.__setattr__(self, "T_base_camera", T)
        object.__setattr__(self, "_T_camera_base", invert(T))
        coeffs = np.asarray(intr.coeffs, dtype=float)
        distorted = intr.model != "none" and np.any(coeffs != 0.0)
        object.__setattr__(self, "_dist", coeffs if distorted else None)

    @classmethod
    def capture(cls, cell: "Cell", camera_name: str, arm_name: str, timeout: float = 1.0) -> "CameraView":
        """Read the next frame of ``cell.cameras[camera_name]`` and pair it with the cell's
        extrinsics of that camera in ``arm_name``'s base frame."""
        try:
            camera = cell.cameras[camera_name]
        except KeyError:
            raise KeyError(f"cell {cell.name} has no camera '{camera_name}' (cameras: {', '.join(cell.cameras)})") from None
        T_base_camera = cell.T_base_camera(camera_name, arm_name)
        return cls(camera.read(timeout), camera.intrinsics, T_base_camera, camera=camera_name, arm=arm_name)

    # -- shorthands ------------------------------------------------------------------------
    @property
    def depth(self) -> NDArray[np.float32]:
        """The depth image [m], HxW, 0 = invalid."""
        return self.frame.depth

    @property
    def rgb(self) -> NDArray[np.uint8]:
        return self.frame.rgb

    @property
    def T_camera_base(self) -> Pose:
        """Pose of the base frame in the camera frame (the inverse of ``T_base_camera``)."""
        return self._T_camera_base.copy()

    @property
    def camera_position(self) -> NDArray[np.float64]:
        """The camera's optical centre [m] in the base frame."""
        return self.T_base_camera[:3, 3].copy()

    def contains(self, u: float, v: float) -> bool:
        """Whether pixel (u, v) lies on the image (pixel centres 0..width-1, 0..height-1)."""
        return -0.5 <= u < self.intrinsics.width - 0.5 and -0.5 <= v < self.intrinsics.height - 0.5

    def _pixel_index(self, u: float, v: float) -> tuple[int, int]:
        if not (np.isfinite(u) and np.isfinite(v)) or not self.contains(u, v):
            raise OutsideImage(
                f"camera {self.camera}: pixel ({u}, {v}) is outside the "
                f"{self.intrinsics.width}x{self.intrinsics.height} image"
            )
        return int(round(u)), int(round(v))

    # -- depth -----------------------------------------------------------------------------
    def depth_at(self, u: float, v: float, window: int = 5, max_window: int = MAX_DEPTH_WINDOW) -> float:
        """Depth [m] (z in the camera frame) at pixel (u, v): the median of the valid depths in a
        ``window`` x ``window`` square centred on the pixel. Where that square has none (a D435
        hole), the square grows by 4 px at a time up to ``max_window``; ``DepthMissing`` if even
        that has no valid depth."""
        if window < 1 or max_window < window:
            raise ValueError(f"depth_at: need 1 <= window ({window}) <= max_window ({max_window})")
        ui, vi = self._pixel_index(u, v)
        size = window
        while True:
            half = size // 2
            patch = self.frame.depth[max(vi - half, 0):vi + half + 1, max(ui - half, 0):ui + half + 1]
            valid = patch[patch > 0]
            if valid.size:
                return float(np.median(valid))
            if size >= max_window:
                raise DepthMissing(
                    f"camera {self.camera}: no valid depth at pixel ({u:.1f}, {v:.1f}) within a "
                    f"{size}x{size} px window (a stereo shadow, a dark or shiny surface, or closer than "
                    f"the camera's minimum range); pick a pixel a little further inside the surface"
                )
            size = min(size + 4, max_window)

    # -- pixels <-> rays -------------------------------------------------------------------
    def rays(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Ideal (undistorted) normalised rays (x/z, y/z, 1) of pixels ``uv`` (Nx2), Nx3."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        intr = self.intrinsics
        if self._dist is None:
            xy = np.column_stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy])
        elif intr.model == "brown_conrady":
            xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), intr.K, self._dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
        else:  # inverse_brown_conrady: the coefficients undistort directly
            xy = np.column_stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy])
            xy = _brown_conrady(xy, self._dist)
        return np.column_stack([xy, np.ones(len(xy))])

    def pixel_to_camera(self, u: float, v: float, depth: float | None = None) -> NDArray[np.float64]:
        """The camera-frame point [m] at pixel (u, v) with depth ``depth`` [m] (z), by default
        ``depth_at(u, v)``; distortion removed."""
        z = self.depth_at(u, v) if depth is None else float(depth)
        if not (np.isfinite(z) and z > 0):
            raise DepthMissing(f"camera {self.camera}: depth {depth} m at pixel ({u:.1f}, {v:.1f}) is not a positive distance")
        if depth is not None:
            self._pixel_index(u, v)
        return self.rays([[u, v]])[0] * z

    def lift(self, u: float, v: float, depth: float | None = None) -> NDArray[np.float64]:
        """The base-frame point [m] seen at pixel (u, v) (depth as in ``pixel_to_camera``)."""
        p = self.pixel_to_camera(u, v, depth)
        return self.T_base_camera[:3, :3] @ p + self.T_base_camera[:3, 3]

    def lift_many(self, uv: ArrayLike, depths: ArrayLike) -> NDArray[np.float64]:
        """Base-frame points [m] (Nx3) of pixels ``uv`` (Nx2) at depths ``depths`` (N, metres);
        rows with a depth <= 0 come back as NaN."""
        depths = np.asarray(depths, dtype=np.float64).reshape(-1)
        p = self.rays(uv) * depths[:, None]
        out = p @ self.T_base_camera[:3, :3].T + self.T_base_camera[:3, 3]
        out[~(depths > 0)] = np.nan
        return out

    # -- points -> pixels ------------------------------------------------------------------
    def project_many(self, points: ArrayLike) -> NDArray[np.float64]:
        """Pixels (Nx2) of base-frame points (Nx3), as ``cv2.projectPoints`` with the view's
        intrinsics and distortion. Points at or behind the camera plane come back as NaN."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pc = P @ self._T_camera_base[:3, :3].T + self._T_camera_base[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[:, :2] / z[:, None]
        intr = self.intrinsics
        if self._dist is not None:
            if intr.model == "brown_conrady":
                xy = _brown_conrady(xy, self._dist)
            else:  # inverse_brown_conrady: invert the undistortion iteratively
                ok = np.isfinite(xy).all(axis=1)
                if ok.any():
                    xy[ok] = cv2.undistortPoints(xy[ok].reshape(-1, 1, 2), np.eye(3), self._dist,
                                                 criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
        uv = np.column_stack([intr.fx * xy[:, 0] + intr.cx, intr.fy * xy[:, 1] + intr.cy])
        uv[~(z > 1e-9)] = np.nan
        return uv

    def project(self, p_base: ArrayLike) -> tuple[float, float]:
        """The pixel (u, v) of a base-frame point [m]; ``OutsideImage`` if it is behind the camera.
        The pixel may lie outside the image (check with ``contains``)."""
        uv = self.project_many(np.asarray(p_base, dtype=float).reshape(1, 3))[0]
        if not np.all(np.isfinite(uv)):
            raise OutsideImage(f"camera {self.camera}: point {np.round(p_base, 4).tolist()} m is behind the camera")
        return float(uv[0]), float(uv[1])

    # -- point clouds ----------------------------------------------------------------------
    def organized_cloud(self, roi: tuple[slice, slice] | None = None,
                        depth: NDArray[np.floating] | None = None) -> NDArray[np.float64]:
        """Base-frame points [m] of every pixel of ``roi`` (rows, cols slices; default the whole
        image) as an HxWx3 array, NaN where there is no depth. ``depth`` replaces the frame's
        depth image (e.g. a filtered copy, same shape as the full image)."""
        rows, cols = roi if roi is not None else (slice(None), slice(None))
        d = (self.frame.depth if depth is None else depth)[rows, cols].astype(np.float64)
        r0, _, _ = rows.indices(self.intrinsics.height)
        c0, _, _ = cols.indices(self.intrinsics.width)
        vv, uu = np.mgrid[r0:r0 + d.shape[0], c0:c0 + d.shape[1]]
        pts = self.lift_many(np.column_stack([uu.ravel(), vv.ravel()]), d.ravel())
        return pts.reshape(d.shape[0], d.shape[1], 3)

    def point_cloud(self, region: "NDArray[np.bool_] | tuple[slice, slice] | None" = None) -> NDArray[np.float64]:
        """Base-frame points [m] (Nx3) of the valid-depth pixels of ``region``: a boolean HxW mask,
        a (rows, cols) pair of slices, or None for the whole image."""
        depth = self.frame.depth
        if region is None or isinstance(region, tuple):
            rows, cols = region if region is not None else (slice(None), slice(None))
            mask = np.zeros(depth.shape, dtype=bool)
            mask[rows, cols] = True
        else:
            mask = np.asarray(region, dtype=bool)
            if mask.shape != depth.shape:
                raise ValueError(f"point_cloud: mask shape {mask.shape} is not the image's {depth.shape}")
        vv, uu = np.nonzero(mask & (depth > 0))
        return self.lift_many(np.column_stack([uu, vv]), depth[vv, uu])


def _brown_conrady(xy: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Brown-Conrady polynomial (k1, k2, p1, p2, k3) applied to normalised coordinates
    (Nx2), exactly as OpenCV's ``projectPoints`` distorts."""
    x, y = xy[:, 0], xy[:, 1]
    k1, k2, p1, p2, k3 = k
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.column_stack([xd, yd])
