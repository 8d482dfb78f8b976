"""The morning check: does a stored calibration still predict where the board is?

For a few poses, the board's corners are placed in the base frame twice: through the arm
(T_base_tcp @ T_tcp_board, the calibrated mount) and through the camera (T_base_camera @
T_camera_board, the detected board). Their distance is the error a job would see at that
point of the workspace.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from calibration.capture import CapturedView
from drivers.poses import Pose, rotation_angle

TOLERANCE_MM = 3.0  # default pass threshold on the mean corner error of every point


@dataclass(frozen=True)
class VerifyPoint:
    """One checked pose: the mean and largest corner distance [mm] between prediction and
    observation, the rotation between them [deg], or why it could not be checked."""

    label: str
    mean_mm: float | None = None
    max_mm: float | None = None
    rotation_deg: float | None = None
    rejected: str = ""


@dataclass(frozen=True)
class VerifyReport:
    points: tuple[VerifyPoint, ...]
    tolerance_mm: float

    @property
    def checked(self) -> list[VerifyPoint]:
        return [p for p in self.points if p.mean_mm is not None]

    @property
    def error_mm(self) -> float | None:
        """RMS over the checked points of their mean corner error [mm]."""
        c = self.checked
        return float(np.sqrt(np.mean([p.mean_mm**2 for p in c]))) if c else None

    @property
    def worst_mm(self) -> float | None:
        c = self.checked
        return max(p.max_mm for p in c) if c else None  # type: ignore[type-var]

    @property
    def ok(self) -> bool:
        return bool(self.checked) and all(p.mean_mm <= self.tolerance_mm for p in self.checked)  # type: ignore[operator]

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok, "tolerance_mm": self.tolerance_mm, "points_checked": len(self.checked),
            "error_mm": _r(self.error_mm), "worst_mm": _r(self.worst_mm),
            "points": [{"pose": p.label, "mean_mm": _r(p.mean_mm), "max_mm": _r(p.max_mm),
                        "rotation_deg": _r(p.rotation_deg), **({"rejected": p.rejected} if p.rejected else {})}
                       for p in self.points],
        }


def check_views(views: Sequence[CapturedView], T_base_camera: Pose, T_tcp_board: Pose,
                tolerance_mm: float = TOLERANCE_MM) -> VerifyReport:
    """Compare prediction and observation for every captured view."""
    points = []
    for v in views:
        if v.board is None or v.T_base_tcp is None:
            points.append(VerifyPoint(v.label, rejected=v.rejected or "no board"))
            continue
        obj = np.column_stack([v.board.object_points, np.ones(len(v.board.object_points))])
        T_pred = v.T_base_tcp @ T_tcp_board
        T_obs = T_base_camera @ v.board.T_camera_board
        d = np.linalg.norm((T_pred @ obj.T - T_obs @ obj.T)[:3], axis=0) * 1000
        points.append(VerifyPoint(v.label, float(d.mean()), float(d.max()),
                                  float(np.degrees(rotation_angle(T_pred[:3, :3], T_obs[:3, :3])))))
    return VerifyReport(tuple(points), tolerance_mm)


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None else round(float(v), nd)
