"""Pose conventions, stated once for the whole project.

A pose is a 4x4 homogeneous transform ``T_a_b`` (numpy float64): the pose of frame
``b`` expressed in frame ``a``, so ``p_a = T_a_b @ p_b``. Translations are in metres,
rotations in radians. Quaternions are ordered (x, y, z, w). A small rotation or a
rotation delta is a rotation vector (axis * angle, radians).

Examples: ``ArmState.tcp_pose`` is ``T_base_tcp``; a camera's extrinsics are
``T_base_camera`` with the camera frame in the OpenCV convention (x right, y down,
z forward along the optical axis).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Pose = NDArray[np.float64]


def make_pose(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> Pose:
    """A 4x4 pose from a 3x3 rotation matrix and a translation [m]."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=float)
    if translation is not None:
        T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def invert(T: Pose) -> Pose:
    """Inverse of a rigid transform (no general matrix inverse)."""
    R = T[:3, :3]
    return make_pose(R.T, -R.T @ T[:3, 3])


def quat_to_matrix(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    """3x3 rotation matrix from a quaternion (x, y, z, w); normalises the input."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """Quaternion (x, y, z, w) with w >= 0 from a 3x3 rotation matrix."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q


def rotvec_to_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: 3x3 rotation for a rotation vector [rad]."""
    v = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(v)
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def matrix_to_rotvec(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector [rad] of a 3x3 rotation matrix (angle in [0, pi])."""
    q = matrix_to_quat(R)
    s = np.linalg.norm(q[:3])
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, q[3])
    return q[:3] / s * angle


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """3x3 rotation from roll, pitch, yaw [rad] (fixed axes x, y, z; R = Rz @ Ry @ Rx)."""
    r, p, y = np.asarray(rpy, dtype=float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Pose:
    """Pose of an OpenCV-convention camera at ``eye`` whose optical axis points at ``target``."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError(f"look_at: eye and target are the same point {eye.tolist()}")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"look_at: up {up.tolist()} is parallel to the view direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), eye)


def rotation_angle(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle [rad] of the relative rotation between two 3x3 rotation matrices."""
    R = np.asarray(R_a).T @ np.asarray(R_b)
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
