"""drivers.poses: conventions (4x4 T_a_b, quaternions x-y-z-w, rotation vectors) and helpers."""

import numpy as np
import pytest

from drivers.poses import (
    invert,
    look_at,
    make_pose,
    matrix_to_quat,
    matrix_to_rotvec,
    quat_to_matrix,
    rotation_angle,
    rotvec_to_matrix,
    rpy_to_matrix,
)

RNG_SEED = 7


def _is_rotation(R: np.ndarray) -> bool:
    return np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)


def _random_quats(n: int) -> np.ndarray:
    q = np.random.default_rng(RNG_SEED).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _same_rotation_quat(q_a: np.ndarray, q_b: np.ndarray) -> bool:
    """q and -q are the same rotation."""
    return np.allclose(q_a, q_b, atol=1e-9) or np.allclose(q_a, -q_b, atol=1e-9)


# -- quaternions ---------------------------------------------------------------------------


def test_quat_identity_and_known_rotation():
    np.testing.assert_allclose(quat_to_matrix([0, 0, 0, 1]), np.eye(3), atol=1e-15)
    # +90 deg about z: x axis -> y axis.
    s = np.sqrt(0.5)
    R = quat_to_matrix([0, 0, s, s])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat(R), [0, 0, s, s], atol=1e-12)


def test_quat_to_matrix_normalises_input():
    s = np.sqrt(0.5)
    np.testing.assert_allclose(quat_to_matrix([0, 0, 3.0, 3.0]), quat_to_matrix([0, 0, s, s]), atol=1e-12)


def test_quat_matrix_round_trip_random():
    for q in _random_quats(200):
        R = quat_to_matrix(q)
        assert _is_rotation(R)
        q_back = matrix_to_quat(R)
        assert q_back[3] >= 0.0
        assert np.isclose(np.linalg.norm(q_back), 1.0)
        assert _same_rotation_quat(q_back, q)
        np.testing.assert_allclose(quat_to_matrix(q_back), R, atol=1e-12)


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3], [-0.3, 0.1, -0.9]])
@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-6, np.pi - 1e-3, np.pi - 0.1])
def test_quat_matrix_round_trip_near_180_degrees(axis, angle):
    """Near pi the trace is about -1, so the w-based formula is ill-conditioned; each diagonal
    branch must be right."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    q = np.append(k * np.sin(angle / 2), np.cos(angle / 2))
    R = quat_to_matrix(q)
    q_back = matrix_to_quat(R)
    assert q_back[3] >= 0.0
    assert _same_rotation_quat(q_back, q)
    np.testing.assert_allclose(quat_to_matrix(q_back), R, atol=1e-12)


def test_matrix_to_quat_sign_convention_w_non_negative():
    # A quaternion with w < 0 maps to the same rotation with w >= 0.
    q = np.array([0.1, -0.2, 0.3, -0.9])
    q /= np.linalg.norm(q)
    np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), -q, atol=1e-12)


# -- rotation vectors ------------------------------------------------------------------------


def test_rotvec_known_values():
    np.testing.assert_array_equal(rotvec_to_matrix([0, 0, 0]), np.eye(3))
    R = rotvec_to_matrix([0, 0, np.pi / 2])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    R = rotvec_to_matrix([np.pi / 2, 0, 0])
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(matrix_to_rotvec(np.eye(3)), np.zeros(3), atol=1e-15)


def test_rotvec_matrix_round_trip_random():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, np.pi - 1e-3)
        v = axis * angle
        R = rotvec_to_matrix(v)
        assert _is_rotation(R)
        np.testing.assert_allclose(matrix_to_rotvec(R), v, atol=1e-9)


def test_rotvec_small_angle_round_trip():
    v = np.array([1e-7, -2e-7, 3e-8])
    np.testing.assert_allclose(matrix_to_rotvec(rotvec_to_matrix(v)), v, rtol=1e-6, atol=1e-15)


def test_matrix_to_rotvec_angle_in_0_pi():
    # A rotation of 1.5*pi about +z is a rotation of 0.5*pi about -z.
    R = rotvec_to_matrix([0, 0, 1.5 * np.pi])
    np.testing.assert_allclose(matrix_to_rotvec(R), [0, 0, -0.5 * np.pi], atol=1e-12)
    # Exactly pi: the axis is recovered up to sign, the angle is pi.
    v = matrix_to_rotvec(rotvec_to_matrix([0, np.pi, 0]))
    assert np.isclose(np.linalg.norm(v), np.pi)
    np.testing.assert_allclose(np.abs(v), [0, np.pi, 0], atol=1e-12)


def test_rotvec_and_quat_agree():
    v = np.array([0.3, -0.4, 1.2])
    angle = np.linalg.norm(v)
    q = np.append(v / angle * np.sin(angle / 2), np.cos(angle / 2))
    np.testing.assert_allclose(rotvec_to_matrix(v), quat_to_matrix(q), atol=1e-12)


# -- roll, pitch, yaw ------------------------------------------------------------------------


def test_rpy_single_axes():
    np.testing.assert_allclose(rpy_to_matrix([0.3, 0, 0]), rotvec_to_matrix([0.3, 0, 0]), atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix([0, 0.3, 0]), rotvec_to_matrix([0, 0.3, 0]), atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix([0, 0, 0.3]), rotvec_to_matrix([0, 0, 0.3]), atol=1e-12)


def test_rpy_is_rz_ry_rx():
    r, p, y = 0.2, -0.5, 1.1
    expected = rotvec_to_matrix([0, 0, y]) @ rotvec_to_matrix([0, p, 0]) @ rotvec_to_matrix([r, 0, 0])
    R = rpy_to_matrix([r, p, y])
    np.testing.assert_allclose(R, expected, atol=1e-12)
    assert _is_rotation(R)


def test_rpy_gripper_pointing_down():
    # roll = pi turns the tool z axis to point down (-z of the base).
    R = rpy_to_matrix([np.pi, 0, 0])
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)


# -- make_pose / invert ----------------------------------------------------------------------


def test_make_pose_defaults_and_values():
    np.testing.assert_array_equal(make_pose(), np.eye(4))
    R = rotvec_to_matrix([0, 0, 0.5])
    T = make_pose(R, [0.4, -0.1, 0.25])
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], [0.4, -0.1, 0.25])
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    assert T.dtype == np.float64


def test_invert_is_inverse_and_maps_points_back():
    T_a_b = make_pose(rpy_to_matrix([0.1, -0.7, 2.0]), [0.5, -0.2, 0.3])
    T_b_a = invert(T_a_b)
    np.testing.assert_allclose(T_a_b @ T_b_a, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T_b_a, np.linalg.inv(T_a_b), atol=1e-12)
    p_b = np.array([0.05, 0.02, -0.1, 1.0])
    p_a = T_a_b @ p_b
    np.testing.assert_allclose(T_b_a @ p_a, p_b, atol=1e-12)
    np.testing.assert_array_equal(T_b_a[3], [0, 0, 0, 1])


def test_invert_does_not_modify_input():
    T = make_pose(rotvec_to_matrix([0.2, 0, 0]), [1.0, 2.0, 3.0])
    before = T.copy()
    invert(T)
    np.testing.assert_array_equal(T, before)


# -- look_at ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "eye, target",
    [
        ([0.6, 0.0, 0.5], [0.4, 0.0, 0.0]),  # above and in front of the arm, looking down
        ([0.0, -0.8, 0.4], [0.3, 0.1, 0.05]),  # from the side
        ([1.0, 1.0, 0.3], [0.0, 0.0, 0.3]),  # horizontal view
    ],
)
def test_look_at_points_optical_axis_at_target(eye, target):
    T_base_camera = look_at(eye, target)
    R = T_base_camera[:3, :3]
    assert _is_rotation(R)  # right-handed orthonormal frame
    np.testing.assert_allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=1e-12)
    np.testing.assert_allclose(T_base_camera[:3, 3], eye, atol=1e-15)
    direction = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    np.testing.assert_allclose(R[:, 2], direction, atol=1e-12)
    # The target lies on the optical axis: in the camera frame it is (0, 0, distance).
    p_camera = invert(T_base_camera) @ np.append(target, 1.0)
    np.testing.assert_allclose(p_camera[:3], [0, 0, np.linalg.norm(np.subtract(target, eye))], atol=1e-12)
    # OpenCV: image y is down, so the camera y axis points away from `up`.
    assert R[:, 1] @ np.array([0, 0, 1]) < 0
    # Image x is horizontal when up is world z.
    assert abs(R[2, 0]) < 1e-12


def test_look_at_horizontal_view_exact_axes():
    # Looking along base +x with z up: image right is base -y, image down is base -z.
    R = look_at([0, 0, 0], [2, 0, 0])[:3, :3]
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)


def test_look_at_custom_up():
    # up = +y: the camera y axis (image down) must point toward -y.
    R = look_at([0, 0, 1], [0, 0, 0], up=(0, 1, 0))[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)


def test_look_at_straight_down_with_default_up_is_refused():
    with pytest.raises(ValueError, match=r"up \[0\.0, 0\.0, 1\.0\] is parallel to the view direction"):
        look_at([0.4, 0.0, 0.8], [0.4, 0.0, 0.0])


# -- rotation_angle --------------------------------------------------------------------------


def test_rotation_angle_values():
    R = rpy_to_matrix([0.3, -0.2, 1.0])
    assert rotation_angle(R, R) == pytest.approx(0.0, abs=1e-7)
    assert rotation_angle(np.eye(3), rotvec_to_matrix([0, 0, 0.25])) == pytest.approx(0.25, abs=1e-12)
    assert rotation_angle(np.eye(3), rotvec_to_matrix([0, np.pi, 0])) == pytest.approx(np.pi, abs=1e-7)
    # Relative rotation, independent of a common left factor, and symmetric.
    R_b = rotvec_to_matrix([0.1, 0.2, -0.3]) @ R
    angle = np.linalg.norm([0.1, 0.2, -0.3])
    assert rotation_angle(R, R_b) == pytest.approx(angle, abs=1e-9)
    assert rotation_angle(R_b, R) == pytest.approx(angle, abs=1e-9)


def test_rotation_angle_tolerates_rounding_outside_arccos_domain():
    # Slightly non-orthonormal input must not produce nan.
    R = np.eye(3) * (1 + 1e-12)
    assert rotation_angle(np.eye(3), R) == 0.0
