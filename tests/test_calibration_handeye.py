"""calibration.handeye on synthetic eye-to-hand data: conventions, solvers, refinement, outliers."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.board import BoardSpec, holder_mount
from calibration.detection import BoardObservation, project, reprojection_rms
from calibration.handeye import ALL_METHODS, HandEyeError, View, mount_from, solve
from calibration.noise import PoseNoise
from drivers.poses import invert, look_at, make_pose, rotation_angle, rotvec_to_matrix

BOARD = BoardSpec()
Y_TRUE = holder_mount(BOARD)  # T_tcp_board
X_TRUE = look_at([1.15, -0.55, 0.6], [0.4, 0.0, 0.05])  # T_base_camera: the sim's side camera
K = np.array([[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]])


def _views(n: int, seed: int, pixel_noise: float = 0.0, robot_noise: PoseNoise | None = None) -> list[View]:
    """Board poses facing the camera (tilted up to 35 deg, spun up to 90 deg), detections by
    projecting the corners with noise and fitting the pose like the detector does."""
    from calibration.detection import BoardDetector
    from drivers.camera import Intrinsics

    rng = np.random.default_rng(seed)
    detector = BoardDetector(BOARD, Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5))
    obj = BOARD.corners()
    views = []
    for i in range(n):
        a, b = np.radians(rng.uniform(-35, 35, 2))
        spin = np.radians(rng.uniform(-90, 90))
        R = rotvec_to_matrix([a, 0, 0]) @ rotvec_to_matrix([0, b, 0]) @ rotvec_to_matrix([0, 0, spin])
        center = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(0.55, 0.8)])
        T_cb = make_pose(R, center - R @ BOARD.center)
        T_base_tcp = X_TRUE @ T_cb @ invert(Y_TRUE)
        pixels = project(T_cb, obj, K, None) + rng.normal(0.0, pixel_noise, (len(obj), 2))
        T_fit = detector.solve_pnp(obj, pixels) if pixel_noise > 0 else T_cb
        reported = robot_noise.apply(T_base_tcp, rng) if robot_noise else T_base_tcp
        board = BoardObservation(np.arange(len(obj), dtype=np.int32), pixels, obj, T_fit,
                                 max(reprojection_rms(T_fit, obj, pixels, K, None), 1e-3))
        views.append(View(reported, board, f"pose {i + 1}"))
    return views


def _errors(T: np.ndarray) -> tuple[float, float]:
    return 1000 * float(np.linalg.norm(T[:3, 3] - X_TRUE[:3, 3])), float(np.degrees(rotation_angle(T[:3, :3], X_TRUE[:3, :3])))


def test_every_solver_recovers_the_camera_from_exact_data() -> None:
    """The eye-to-hand direction conventions of both OpenCV solver families are right."""
    result = solve(_views(8, seed=1), K, None, reject_outliers=False)
    assert {c.method for c in result.candidates} >= set(ALL_METHODS) - {"tsai"} and not result.failed
    for c in result.candidates:
        mm, deg = _errors(c.T_base_camera)
        assert mm < 0.05 and deg < 0.005, f"{c.method}: {mm:.4f} mm {deg:.5f} deg"
        np.testing.assert_allclose(c.T_tcp_board, Y_TRUE, atol=1e-5)
        assert c.reprojection_px < 1e-3
    assert result.best.method.endswith("+ba")


def test_mount_from_a_known_camera_is_the_true_mount() -> None:
    np.testing.assert_allclose(mount_from(X_TRUE, _views(5, seed=2)), Y_TRUE, atol=1e-9)


def test_refinement_beats_the_closed_forms_under_pixel_and_robot_noise() -> None:
    """Mostly in rotation and in the worst case (8 seeds; on the sim the gain is larger)."""
    best_closed, refined = [], []
    for seed in range(8):
        result = solve(_views(15, seed=seed, pixel_noise=0.3, robot_noise=PoseNoise()), K, None, reject_outliers=False)
        closed = [c for c in result.candidates if "+" not in c.method]
        best_closed.append(_errors(closed[0].T_base_camera))  # the most consistent closed form
        refined.append(_errors(result.best.T_base_camera))
    closed_mm, closed_deg = np.mean(best_closed, axis=0)
    ba_mm, ba_deg = np.mean(refined, axis=0)
    assert ba_mm < 1.5 and ba_deg < 0.12, (ba_mm, ba_deg)
    assert ba_mm < closed_mm and ba_deg < closed_deg, (best_closed, refined)
    assert np.max(refined, axis=0)[1] < np.max(best_closed, axis=0)[1]


def test_an_inconsistent_view_is_dropped() -> None:
    views = _views(10, seed=5, pixel_noise=0.2)
    bad = views[3]
    shifted = make_pose(bad.board.T_camera_board[:3, :3], bad.board.T_camera_board[:3, 3] + [0.02, 0.0, 0.0])
    views[3] = View(bad.T_base_tcp, BoardObservation(bad.board.ids, project(shifted, bad.board.object_points, K, None),
                                                    bad.board.object_points, shifted, 0.2), bad.label)
    result = solve(views, K, None)
    assert result.dropped == ("pose 4",)
    mm, deg = _errors(result.best.T_base_camera)
    assert mm < 2.0 and deg < 0.15
    assert len(result.best.residuals) == 9


def test_too_few_or_unrotated_views_are_refused() -> None:
    views = _views(6, seed=3)
    with pytest.raises(HandEyeError, match="at least 4"):
        solve(views[:3], K, None)
    same = [View(make_pose(views[0].T_base_tcp[:3, :3], v.T_base_tcp[:3, 3]), v.board, v.label) for v in views]
    with pytest.raises(HandEyeError, match="rotations about different axes"):
        solve(same, K, None)
    with pytest.raises(ValueError, match="unknown hand-eye methods"):
        solve(views, K, None, methods=("tsai", "magic"))
