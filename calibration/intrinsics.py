"""Check the camera's factory intrinsics against a ChArUco intrinsic calibration.

The calibration views double as intrinsic-calibration views: ``cv2.calibrateCameraExtended``
(seeded with the factory values; k1, k2 free, k3 and tangential distortion fixed at 0) gives
fx, fy, cx, cy with their standard deviations. The hand-eye solve keeps the factory intrinsics
(a RealSense's are measured per unit and usually better than 20 tilted views); a difference
above the thresholds is a warning that the camera, its resolution or its factory data are off.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np

from calibration.detection import BoardObservation, camera_arrays
from drivers.camera import Intrinsics

FOCAL_TOLERANCE = 0.01  # relative
PRINCIPAL_TOLERANCE_PX = 4.0
MIN_VIEWS = 5


@dataclass(frozen=True)
class IntrinsicsCheck:
    """The ChArUco estimate next to the factory values; ``warnings`` is empty when they agree."""

    factory: Intrinsics
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    std: tuple[float, float, float, float]  # of fx, fy, cx, cy [px]
    rms_px: float
    views: int
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def focal_difference(self) -> float:
        """Largest relative difference of fx / fy from the factory's."""
        return max(abs(self.fx / self.factory.fx - 1), abs(self.fy / self.factory.fy - 1))

    @property
    def principal_difference_px(self) -> float:
        return float(np.hypot(self.cx - self.factory.cx, self.cy - self.factory.cy))

    def to_dict(self) -> dict[str, Any]:
        f = self.factory
        return {
            "views": self.views, "rms_px": round(self.rms_px, 4),
            "charuco": {"fx": round(self.fx, 3), "fy": round(self.fy, 3), "cx": round(self.cx, 3), "cy": round(self.cy, 3),
                        "k1": round(self.k1, 5), "k2": round(self.k2, 5)},
            "std_px": {k: round(v, 3) for k, v in zip(("fx", "fy", "cx", "cy"), self.std)},
            "factory": {"fx": f.fx, "fy": f.fy, "cx": f.cx, "cy": f.cy},
            "focal_difference_pct": round(100 * self.focal_difference, 3),
            "principal_difference_px": round(self.principal_difference_px, 3),
            "warnings": list(self.warnings),
        }


def check_intrinsics(observations: Sequence[BoardObservation], factory: Intrinsics, *,
                     focal_tolerance: float = FOCAL_TOLERANCE,
                     principal_tolerance_px: float = PRINCIPAL_TOLERANCE_PX) -> IntrinsicsCheck | None:
    """Calibrate the intrinsics from the board views and compare; None with fewer than
    ``MIN_VIEWS`` views (too few to say anything)."""
    if len(observations) < MIN_VIEWS:
        return None
    K0, d0 = camera_arrays(factory)
    dist0 = np.zeros(5) if d0 is None else np.asarray(d0, dtype=float)
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    obj = [o.object_points.astype(np.float32).reshape(-1, 1, 3) for o in observations]
    img = [o.image_points.astype(np.float32).reshape(-1, 1, 2) for o in observations]
    rms, K, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(
        obj, img, (factory.width, factory.height), K0.copy(), dist0.copy(), flags=flags)
    std = np.asarray(std).ravel()
    dist = np.asarray(dist).ravel()
    check = IntrinsicsCheck(factory, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                            float(dist[0]), float(dist[1]), (float(std[0]), float(std[1]), float(std[2]), float(std[3])),
                            float(rms), len(observations))
    warnings = []
    if check.focal_difference > focal_tolerance:
        warnings.append(f"focal length differs from the factory's by {100 * check.focal_difference:.2f} % "
                        f"(ChArUco fx {check.fx:.1f} fy {check.fy:.1f} px, factory {factory.fx:.1f} {factory.fy:.1f} px; "
                        f"tolerance {100 * focal_tolerance:.1f} %): check the camera's resolution and factory calibration")
    if check.principal_difference_px > principal_tolerance_px:
        warnings.append(f"principal point differs from the factory's by {check.principal_difference_px:.1f} px "
                        f"(ChArUco ({check.cx:.1f}, {check.cy:.1f}), factory ({factory.cx:.1f}, {factory.cy:.1f}); "
                        f"tolerance {principal_tolerance_px:.1f} px)")
    return IntrinsicsCheck(**{**check.__dict__, "warnings": tuple(warnings)})
