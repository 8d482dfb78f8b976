"""A simulated RealSense D435 (colour + depth aligned to colour) in the cell's ``SimWorld``.

Renders on demand with pybullet's TinyRenderer (``SimWorld.render``: 140-150 ms for
640x480 here), converts the non-linear depth buffer to metric depth along the optical axis, and adds
D435-like depth noise: RMS error growing with z^2, 1 mm quantisation, no depth closer than
the minimum range or on the far side of depth edges (the stereo shadow), sparse dropouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from drivers.camera import Camera, Frame, Intrinsics
from drivers.cell import CellContext
from drivers.config import DeviceSpec, build_device_config
from drivers.errors import ConfigError
from drivers.poses import Pose, invert, look_at
from sim_backends.world import SimWorld

GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera axes (y up, looking down -z)
D435_DEPTH_FX = 385.0  # px, depth imager focal length at 640x480
D435_BASELINE = 0.050  # m
D435_SUBPIXEL = 0.08  # px, RMS disparity error


@dataclass(frozen=True)
class SimCameraConfig:
    """``[cameras.<name>]`` of ``type = "sim"``. ``eye`` / ``target`` / ``up`` place the camera
    in the world [m]; intrinsics in px default to a D435 colour stream at 640x480."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    serial: str = "SIM-D435"
    width: int = 640
    height: int = 480
    fps: float = 30.0
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    min_depth: float = 0.175  # m, below this a D435 reports no depth
    max_depth: float = 6.0  # m
    depth_noise: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 1920 and 16 <= self.height <= 1080):
            raise ConfigError(f"width/height: {self.width}x{self.height} outside 16x16..1920x1080")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"fx/fy: focal lengths must be positive, got {self.fx}, {self.fy}")
        if not (0 <= self.cx < self.width and 0 <= self.cy < self.height):
            raise ConfigError(f"cx/cy: principal point ({self.cx}, {self.cy}) is outside the image")
        if not 0 < self.min_depth < self.max_depth:
            raise ConfigError(f"min_depth/max_depth: need 0 < {self.min_depth} < {self.max_depth}")
        if self.fps <= 0:
            raise ConfigError(f"fps: {self.fps} must be positive")
        try:
            look_at(self.eye, self.target, self.up)
        except ValueError as e:
            raise ConfigError(f"eye/target/up: {e}") from e


class SimCamera(Camera):
    """A D435-like RGB-D camera rendering the sim world."""

    NEAR, FAR = 0.05, 12.0  # m, render clip planes (beyond max_depth on purpose)

    def __init__(self, name: str, config: SimCameraConfig, world: SimWorld):
        super().__init__(name, config.serial)
        self.config = config
        self.world = world
        self.T_world_camera: Pose = look_at(config.eye, config.target, config.up)
        self._intrinsics = Intrinsics(config.width, config.height, config.fx, config.fy, config.cx, config.cy,
                                      model="brown_conrady")
        self._frame_number = 0
        self._segmentation: NDArray[np.int32] | None = None

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "SimCamera":
        return cls(spec.name, build_device_config(SimCameraConfig, spec, context.config.source), SimWorld.of(context))

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def _connect(self) -> None:
        self.world.acquire()
        self._frame_number = 0

    def _close(self) -> None:
        self.world.release()

    def _read(self, timeout: float) -> Frame:
        t, rgb, zbuf, seg = self.world.render(self.config.width, self.config.height, self._view_matrix(),
                                              self._projection_matrix(), f"camera {self.name}")
        depth = self._metric_depth(zbuf.astype(np.float64))
        self._segmentation = seg
        if self.config.depth_noise:
            depth = self._d435_noise(depth, np.random.default_rng((self.config.seed, self._frame_number)))
        frame = Frame(timestamp=t, frame_number=self._frame_number, rgb=rgb, depth=depth.astype(np.float32))
        self._frame_number += 1
        return frame

    # -- rendering -----------------------------------------------------------------------
    def _view_matrix(self) -> list[float]:
        view = invert(self.T_world_camera @ GL_FROM_CV)
        return view.T.flatten().tolist()  # pybullet takes column-major matrices

    def _projection_matrix(self) -> list[float]:
        c, n, f = self.config, self.NEAR, self.FAR
        P = np.array([
            [2 * c.fx / c.width, 0.0, 1.0 - 2 * (c.cx + 0.5) / c.width, 0.0],
            [0.0, 2 * c.fy / c.height, 2 * (c.cy + 0.5) / c.height - 1.0, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ])
        return P.T.flatten().tolist()

    def _metric_depth(self, zbuf: NDArray[np.float64]) -> NDArray[np.float64]:
        """OpenGL depth buffer (0..1, non-linear) -> z [m] along the optical axis; 0 = nothing."""
        n, f = self.NEAR, self.FAR
        z = f * n / (f - (f - n) * zbuf)
        z[(zbuf >= 1.0) | (z < self.config.min_depth) | (z > self.config.max_depth)] = 0.0
        return z

    def _d435_noise(self, z: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
        valid = z > 0
        sigma = D435_SUBPIXEL * z**2 / (D435_DEPTH_FX * D435_BASELINE)
        noisy = np.where(valid, z + rng.normal(size=z.shape) * sigma, 0.0)
        # Stereo shadow: the far side of a depth edge (jump > 2 cm to the left) has no depth.
        jump = np.zeros_like(z, dtype=bool)
        jump[:, 1:] = (z[:, 1:] - z[:, :-1]) > 0.02
        shadow = jump | np.roll(jump, 1, axis=1) | np.roll(jump, 2, axis=1)
        dropout = rng.random(z.shape) < 0.003
        noisy[shadow | dropout] = 0.0
        return np.round(noisy, 3)  # 1 mm depth units

    # -- ground truth (tests and benchmarks only) -------------------------------------------
    @property
    def true_segmentation(self) -> NDArray[np.int32] | None:
        """pybullet body ids of the last frame's pixels (-1 = background)."""
        return self._segmentation
