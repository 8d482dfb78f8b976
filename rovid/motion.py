"""Motion targets the control loop follows, and the paper's keypoint cost.

A ``Waypoint`` is one keypoint pose e_i (T_base_tcp, metres / radians, arm base frame)
tagged with its action type. ``L_i(t) = a_i * d_trans + (1 - a_i) * d_rot`` with a_i = 1
for translation and 0 for rotation; a waypoint counts as reached when L_i <= epsilon.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, matrix_to_rotvec


class Action(enum.Enum):
    """What kind of keypoint a waypoint is: a_i = 1 (translate) or 0 (rotate)."""

    TRANSLATE = "translate"
    ROTATE = "rotate"


@dataclass(frozen=True)
class Waypoint:
    """A target TCP pose. ``epsilon`` is in metres for TRANSLATE and radians for ROTATE.

    For ROTATE, ``center`` is the rotation centre c [m] and ``axis`` the unit rotation axis
    (base frame), so the cost can measure the angle swept about c.
    """

    pose: Pose
    action: Action = Action.TRANSLATE
    epsilon: float = 0.005
    label: str = ""
    center: NDArray[np.float64] | None = None
    axis: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.action is Action.ROTATE and (self.center is None or self.axis is None):
            raise ValueError(f"waypoint {self.label!r}: a rotation needs its centre and axis")
        if self.epsilon <= 0:
            raise ValueError(f"waypoint {self.label!r}: epsilon must be positive, got {self.epsilon}")


@dataclass(frozen=True)
class GripperAction:
    """Open or close the gripper to ``opening`` [m] with at most ``force`` [N]."""

    opening: float
    force: float = 30.0
    label: str = ""


@dataclass(frozen=True)
class Segment:
    """Waypoints followed in one continuous motion (the loop passes through all but the last)."""

    waypoints: tuple[Waypoint, ...]
    label: str = ""


MotionStep = Segment | GripperAction


def swept_angle(pose_start: Pose, pose: Pose, center: NDArray[np.float64], axis: NDArray[np.float64]) -> float:
    """Signed angle [rad] about ``axis`` from ``pose_start`` to ``pose``.

    The paper's theta from v = p' - c when the TCP is away from the centre (>= 1 cm);
    from the orientation when it turns in place (a knob, a pivot under the fingers).
    """
    v0, v1 = pose_start[:3, 3] - center, pose[:3, 3] - center
    v0, v1 = v0 - axis * (v0 @ axis), v1 - axis * (v1 @ axis)
    if min(np.linalg.norm(v0), np.linalg.norm(v1)) >= 0.01:
        return float(np.arctan2(axis @ np.cross(v0, v1), v0 @ v1))
    return float(matrix_to_rotvec(pose[:3, :3] @ pose_start[:3, :3].T) @ axis)


def keypoint_cost(current: Pose, target: Waypoint, segment_start: Pose) -> float:
    """L_i(t) for the current TCP pose against waypoint ``target``."""
    if target.action is Action.TRANSLATE:
        return float(np.linalg.norm(current[:3, 3] - target.pose[:3, 3]))
    if target.center is None or target.axis is None:
        raise ValueError(f"waypoint {target.label!r}: a rotation needs its centre and axis")
    theta_t = swept_angle(segment_start, current, target.center, target.axis)
    theta_i = swept_angle(segment_start, target.pose, target.center, target.axis)
    return abs(theta_t - theta_i)
