"""The imperfections a sim calibration adds so it is not judged on perfect data.

``PoseNoise``: the arm's reported T_base_tcp is off by up to +-0.5 mm per axis and +-0.1 deg
per rotation axis (uniform; a kinematic calibration's residual error, applied in the base frame).
``ImageNoise``: a D435 colour stream's softness and sensor noise: Gaussian blur (optics,
demosaicing), then read noise plus signal-dependent shot noise, in 8-bit counts.
Both are seeded, so a run is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, make_pose, rotvec_to_matrix


@dataclass(frozen=True)
class PoseNoise:
    """Uniform errors up to ``translation`` [m] per axis and ``rotation`` [rad] per axis."""

    translation: float = 0.0005
    rotation: float = float(np.radians(0.1))

    def apply(self, T: Pose, rng: np.random.Generator) -> Pose:
        """``T`` as a slightly wrong arm would report it."""
        dt = rng.uniform(-self.translation, self.translation, 3)
        dr = rng.uniform(-self.rotation, self.rotation, 3)
        return make_pose(rotvec_to_matrix(dr) @ T[:3, :3], T[:3, 3] + dt)


@dataclass(frozen=True)
class ImageNoise:
    """Blur ``blur_px`` (Gaussian sigma [px]), read noise ``read`` and shot-noise gain ``gain``
    (variance = read^2 + gain * signal, in 8-bit counts)."""

    blur_px: float = 0.7
    read: float = 2.0
    gain: float = 0.05

    def apply(self, rgb: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        img = rgb.astype(np.float32)
        if self.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_px)
        sigma = np.sqrt(self.read**2 + self.gain * np.clip(img, 0, 255))
        img = img + rng.normal(size=img.shape).astype(np.float32) * sigma
        return np.clip(np.round(img), 0, 255).astype(np.uint8)
