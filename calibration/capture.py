"""Visit board poses, let the arm settle, and capture one board view per pose.

The arm is moved by a callback (the caller owns the control loop and its safety limits); this
module only needs the ``drivers`` interfaces: it reads the arm's state and the camera's frames
and paces itself on the cell clock.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from calibration.detection import BoardDetector, BoardObservation, Rejected
from calibration.noise import ImageNoise, PoseNoise
from drivers.arm import Arm
from drivers.camera import Camera
from drivers.clock import Clock, sleep_for
from drivers.poses import Pose, rotation_angle

log = logging.getLogger(__name__)

MoveTo = Callable[[Pose], None]  # move the TCP to T_base_tcp and return at rest; raise on failure
Progress = Callable[[int, int, str], None]  # (views done, views planned, what happened)
REST_TRANSLATION = 2e-4  # m: the TCP may drift this much between the readings around a frame
REST_ROTATION = np.radians(0.02)


class MoveFailed(RuntimeError):
    """The arm could not reach a pose (raised by a ``MoveTo``); the view is skipped."""


@dataclass(frozen=True)
class CaptureSettings:
    """``settle`` [s] waited after each move; ``discard_frames`` read and dropped before the one
    used (a streaming camera may hold frames from the motion); noise models for the sim."""

    settle: float = 0.5
    discard_frames: int = 0
    pose_noise: PoseNoise | None = None
    image_noise: ImageNoise | None = None
    seed: int = 0


@dataclass
class CapturedView:
    """What one pose gave: the commanded pose, the arm's reported T_base_tcp (noise included in
    the sim), the image and either the board observation or why the view was rejected."""

    index: int
    target: Pose
    T_base_tcp: Pose | None = None
    rgb: NDArray[np.uint8] | None = None
    board: BoardObservation | None = None
    rejected: str = ""

    @property
    def label(self) -> str:
        return f"pose {self.index + 1}"

    @property
    def ok(self) -> bool:
        return self.board is not None


def capture_views(poses: Sequence[Pose], arm: Arm, camera: Camera, clock: Clock, move_to: MoveTo,
                  detector: BoardDetector, settings: CaptureSettings | None = None,
                  progress: Progress | None = None) -> list[CapturedView]:
    """One ``CapturedView`` per pose, in order; a failed move or detection rejects that view only."""
    s = settings or CaptureSettings()
    rng = np.random.default_rng(s.seed)
    views: list[CapturedView] = []
    for i, target in enumerate(poses):
        view = CapturedView(i, target)
        views.append(view)
        try:
            move_to(target)
            sleep_for(clock, s.settle)
            _capture(view, arm, camera, detector, s, rng)
        except MoveFailed as e:
            view.rejected = f"unreachable: {e}"
        except Rejected as e:
            view.rejected = str(e)
        if view.rejected:
            log.info("calibration %s rejected: %s", view.label, view.rejected)
        if progress is not None:
            note = f"{len(view.board.ids)} corners, {view.board.reprojection_px:.2f} px" if view.board else view.rejected
            progress(i + 1, len(poses), note)
    return views


def _capture(view: CapturedView, arm: Arm, camera: Camera, detector: BoardDetector, s: CaptureSettings,
             rng: np.random.Generator) -> None:
    before = arm.read_state().tcp_pose
    for _ in range(s.discard_frames):
        camera.read()
    frame = camera.read()
    after = arm.read_state().tcp_pose
    moved = float(np.linalg.norm(after[:3, 3] - before[:3, 3]))
    turned = rotation_angle(after[:3, :3], before[:3, :3])
    if moved > REST_TRANSLATION or turned > REST_ROTATION:
        raise Rejected(f"the arm moved {moved * 1000:.2f} mm / {np.degrees(turned):.3f} deg while the frame was taken")
    rgb = frame.rgb if s.image_noise is None else s.image_noise.apply(frame.rgb, rng)
    view.rgb = rgb
    view.T_base_tcp = after if s.pose_noise is None else s.pose_noise.apply(after, rng)
    view.board = detector.detect(rgb)
