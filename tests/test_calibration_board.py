"""calibration.board and calibration.detection on images drawn with OpenCV (no sim)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.board import DEFAULT_BOARD, BoardSpec, holder_mount
from calibration.detection import BoardDetector, Rejected
from calibration.intrinsics import check_intrinsics
from calibration.noise import ImageNoise
from drivers.camera import Intrinsics
from drivers.poses import make_pose, rotation_angle, rotvec_to_matrix

INTR = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
SUPERSAMPLE = 4


def draw_board(board: BoardSpec, T_cam_board: np.ndarray, k: Intrinsics = INTR, background: int = 90) -> np.ndarray:
    """An RGB view of the printed board at T_cam_board: the texture warped by the plane's
    homography at 4x and area-averaged down (pixel centres at integer coordinates)."""
    pps = 200
    texture = board.image(pps)
    s, m = board.square / pps, board.margin
    A = np.array([[s, 0, 0.5 * s - m], [0, s, 0.5 * s - m], [0, 0, 1.0]])  # texture pixel -> board x, y
    H = k.K @ np.column_stack([T_cam_board[:3, 0], T_cam_board[:3, 1], T_cam_board[:3, 3]])
    S = np.array([[SUPERSAMPLE, 0, (SUPERSAMPLE - 1) / 2], [0, SUPERSAMPLE, (SUPERSAMPLE - 1) / 2], [0, 0, 1.0]])
    size = (k.width * SUPERSAMPLE, k.height * SUPERSAMPLE)
    big = cv2.warpPerspective(texture, S @ H @ A, size, flags=cv2.INTER_LINEAR, borderValue=background)
    small = cv2.resize(big, (k.width, k.height), interpolation=cv2.INTER_AREA)
    return np.repeat(small[:, :, None], 3, axis=2)


def facing(board: BoardSpec, distance: float, tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    R = rotvec_to_matrix(np.radians(tilt))
    return make_pose(R, np.array([0.0, 0.0, distance]) - R @ board.center)


def test_spec_round_trips_and_bad_specs_say_the_format() -> None:
    board = BoardSpec.parse(DEFAULT_BOARD)
    assert str(board) == DEFAULT_BOARD and board.size == pytest.approx((0.18, 0.24))
    assert len(board.corners()) == 35
    for bad, msg in [("6x8", "COLSxROWS"), ("6x8:30:32:DICT_4X4_50", "smaller than the square"),
                     ("6x8:30:22:DICT_NOPE", "not an OpenCV ArUco dictionary"), ("12x12:30:22:DICT_4X4_50", "needs 72 markers")]:
        with pytest.raises(ValueError, match=msg):
            BoardSpec.parse(bad)


def test_holder_mount_puts_the_face_along_the_tool_y_beyond_the_fingers() -> None:
    board = BoardSpec()
    T = holder_mount(board)
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, -1], [0, 1, 0], atol=1e-12)  # the face normal (-z_board) is +y_tool
    center = T @ np.append(board.center, 1.0)
    np.testing.assert_allclose(center[:3], [0.0, 0.0, 0.02 + 0.12], atol=1e-12)


@pytest.mark.parametrize("tilt", [(0, 0, 0), (30, -20, 60), (-35, 25, -120)])
def test_detected_pose_matches_the_drawn_pose(tilt: tuple[float, float, float]) -> None:
    board = BoardSpec()
    T = facing(board, 0.7, tilt)
    obs = BoardDetector(board, INTR).detect(ImageNoise().apply(draw_board(board, T), np.random.default_rng(0)))
    assert len(obs.ids) >= 30
    assert obs.reprojection_px < 0.3
    assert np.linalg.norm(obs.T_camera_board[:3, 3] - T[:3, 3]) < 0.001
    assert np.degrees(rotation_angle(obs.T_camera_board[:3, :3], T[:3, :3])) < 0.3


def test_views_with_too_few_corners_or_a_bad_fit_are_rejected() -> None:
    board = BoardSpec()
    rgb = draw_board(board, facing(board, 0.7))
    covered = rgb.copy()
    covered[:, :355] = 90  # most of the board hidden
    with pytest.raises(Rejected, match=r"board corners found, need 12"):
        BoardDetector(board, INTR).detect(covered)
    with pytest.raises(Rejected, match=r"reprojection error .* above 0.001 px"):
        BoardDetector(board, INTR, max_reprojection_px=0.001).detect(rgb)
    with pytest.raises(Rejected, match="the intrinsics are for 640x480"):
        BoardDetector(board, INTR).detect(rgb[:240])


def test_charuco_intrinsics_agree_with_true_values_and_warn_on_wrong_factory_data() -> None:
    board = BoardSpec()
    rng = np.random.default_rng(1)
    tilts = [tuple(rng.uniform(-35, 35, 2)) + (rng.uniform(-90, 90),) for _ in range(10)]
    views = [BoardDetector(board, INTR).detect(draw_board(board, facing(board, rng.uniform(0.55, 0.8), t))) for t in tilts]
    good = check_intrinsics(views, INTR)
    assert good is not None and not good.warnings
    assert good.focal_difference < 0.005 and good.principal_difference_px < 2.0
    wrong = Intrinsics(640, 480, 640.0, 640.0, 319.5, 239.5)  # the factory data claims 4 % more focal length
    check = check_intrinsics(views, wrong)
    assert check is not None and any("focal length differs" in w for w in check.warnings)
    assert check_intrinsics(views[:3], INTR) is None
