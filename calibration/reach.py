"""Can the arm get there? Reachability of board poses, checked along the path it will take.

The capture moves hub -> pose -> hub for every view (the hub: the board centred in the view,
facing the camera), so every move starts from one known joint configuration and the wrist
cannot wind up over a tour. A pose is reachable when IK tracks the straight Cartesian path
from the hub (the path the control loop follows: linear in position, geodesic in rotation)
in small steps, each seeded with the last, staying off the joint limits and away from
singularities, and, where the model gives joint positions, with every joint above the table.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, make_pose, matrix_to_rotvec, rotvec_to_matrix


class IkResultLike(Protocol):
    q: NDArray[np.float64]
    ok: bool


class Kinematics(Protocol):
    """What the check needs of an arm model (``sim_backends.kinematics.ArmKinematics`` has it)."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    def ik(self, target: Pose, seed_q: NDArray[np.float64], **kwargs: float) -> IkResultLike: ...

    def manipulability(self, q: NDArray[np.float64]) -> float: ...

    # optional: ``joint_positions(q)`` -> Nx3 [m], every joint's origin in the base frame


class PathReach:
    """``reachable(T_base_tcp)`` for moves from ``hub`` (a T_base_tcp) with joints ``q_hub``.

    ``joint_margin`` [rad] from every limit (more than the control loop's own, so a pose that
    passes here does not trip it); ``min_manipulability`` likewise; ``min_joint_height`` [m] of
    every joint origin from the elbow on (the 3rd) above the base plane (the table; the links
    are ~5 cm thick; the shoulder joints sit at a fixed height),
    checked when the model has ``joint_positions``; ``steps`` along the path."""

    def __init__(self, kinematics: Kinematics, hub: Pose, q_hub: NDArray[np.float64], *, joint_margin: float = 0.15,
                 min_manipulability: float = 0.01, min_joint_height: float = 0.12, steps: int = 8):
        self.kinematics = kinematics
        self.hub = hub
        self.q_hub = np.asarray(q_hub, dtype=float)
        self.joint_margin = joint_margin
        self.min_manipulability = min_manipulability
        self.min_joint_height = min_joint_height
        self.steps = steps
        self._joint_positions = getattr(kinematics, "joint_positions", None)

    def __call__(self, target: Pose) -> bool:
        return self.track(target) is not None

    def track(self, target: Pose) -> NDArray[np.float64] | None:
        """The joints at ``target`` when tracked from the hub, or None if the path fails."""
        q = self.q_hub
        for pose in interpolate(self.hub, target, self.steps):
            result = self.kinematics.ik(pose, q, restarts=0, max_iterations=60)
            if not result.ok or not self._comfortable(result.q):
                return None
            q = result.q
        return q

    def _comfortable(self, q: NDArray[np.float64]) -> bool:
        k, m = self.kinematics, self.joint_margin
        if np.any(q < k.lower + m) or np.any(q > k.upper - m):
            return False
        if self._joint_positions is not None and np.any(np.asarray(self._joint_positions(q))[2:, 2] < self.min_joint_height):
            return False
        return self.kinematics.manipulability(q) >= self.min_manipulability


def interpolate(a: Pose, b: Pose, steps: int) -> list[Pose]:
    """``steps`` poses from a towards b, b included: linear position, geodesic rotation."""
    rv = matrix_to_rotvec(b[:3, :3] @ a[:3, :3].T)
    return [make_pose(rotvec_to_matrix(rv * s) @ a[:3, :3], (1 - s) * a[:3, 3] + s * b[:3, 3])
            for s in np.linspace(1.0 / steps, 1.0, steps)]


def hub_pose(candidates: list[Pose], kinematics: Kinematics, start: Pose, q_start: NDArray[np.float64],
             steps: int = 24) -> tuple[Pose, NDArray[np.float64]] | None:
    """The first of ``candidates`` (T_base_tcp, best first) that the arm reaches along the straight
    path from ``start`` (its current T_base_tcp, joints ``q_start``), with the joints it arrives
    with; None if none. Tracking the path, not solving IK at the goal alone, matters: an arm that
    ends a long move on another wrist branch than IK picked may sit at a joint limit."""
    for T in candidates:
        q = PathReach(kinematics, start, q_start, steps=steps).track(T)
        if q is not None:
            return T, q
    return None
