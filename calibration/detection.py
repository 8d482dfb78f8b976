"""Find the ChArUco board in an image and estimate its pose in the camera frame.

``cv2.aruco.CharucoDetector`` finds the markers and interpolates the chessboard corners (sub-pixel
refined); ``CharucoBoard.matchImagePoints`` pairs them with the board's 3D corners and
``cv2.solvePnP`` (iterative, Levenberg-Marquardt) gives T_camera_board. A view is rejected, with
the reason, when it has too few corners or its reprojection error is too high.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from calibration.board import BoardSpec
from drivers.camera import Intrinsics
from drivers.poses import Pose, make_pose

MIN_CORNERS = 12  # of the board's inner corners; fewer is too weak a pose
MAX_REPROJECTION_PX = 1.0  # RMS; above it the view is blurred, occluded or misdetected


@dataclass(frozen=True)
class BoardObservation:
    """One detected board: corner ``ids``, their pixels ``image_points`` (Nx2, OpenCV pixel
    convention), the matching board-frame ``object_points`` (Nx3, m), T_camera_board and the
    RMS reprojection error [px] of that pose."""

    ids: NDArray[np.int32]
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]
    T_camera_board: Pose
    reprojection_px: float


class Rejected(Exception):
    """A view that cannot be used; the message says why (shown in the residual report)."""


def camera_arrays(intrinsics: Intrinsics) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """K and the distortion coefficients for OpenCV (None when there is no distortion)."""
    coeffs = np.asarray(intrinsics.coeffs, dtype=float)
    if intrinsics.model == "none" or not np.any(coeffs):
        return intrinsics.K, None
    if intrinsics.model != "brown_conrady":
        # inverse_brown_conrady maps undistorted -> distorted the other way; the D435 colour
        # stream reports brown_conrady, so refuse rather than silently use the wrong model.
        raise ValueError(f"distortion model '{intrinsics.model}' is not supported for calibration (brown_conrady or none)")
    return intrinsics.K, coeffs


class BoardDetector:
    """Detects one board spec with one camera's intrinsics."""

    def __init__(self, board: BoardSpec, intrinsics: Intrinsics, *, min_corners: int = MIN_CORNERS,
                 max_reprojection_px: float = MAX_REPROJECTION_PX):
        self.board = board
        self.intrinsics = intrinsics
        self.min_corners = min_corners
        self.max_reprojection_px = max_reprojection_px
        self._cv_board = board.cv_board()
        params = cv2.aruco.CharucoParameters()
        params.tryRefineMarkers = True
        detector_params = cv2.aruco.DetectorParameters()
        detector_params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.CharucoDetector(self._cv_board, params, detector_params)
        self._K, self._dist = camera_arrays(intrinsics)

    def corners(self, rgb: NDArray[np.uint8]) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """Ids and pixels of the ChArUco corners found in an RGB image (may be empty)."""
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
        corners, ids, _, _ = self._detector.detectBoard(gray)
        if ids is None or corners is None or len(ids) == 0:
            return np.zeros(0, np.int32), np.zeros((0, 2))
        return ids.reshape(-1).astype(np.int32), corners.reshape(-1, 2).astype(float)

    def detect(self, rgb: NDArray[np.uint8]) -> BoardObservation:
        """The board's pose in this image, or ``Rejected`` saying why not."""
        if rgb.shape[:2] != (self.intrinsics.height, self.intrinsics.width):
            raise Rejected(f"image is {rgb.shape[1]}x{rgb.shape[0]} px, the intrinsics are for "
                           f"{self.intrinsics.width}x{self.intrinsics.height} px")
        ids, pixels = self.corners(rgb)
        if len(ids) < self.min_corners:
            raise Rejected(f"{len(ids)} board corners found, need {self.min_corners}")
        obj, img = self._cv_board.matchImagePoints(pixels.reshape(-1, 1, 2).astype(np.float32), ids.reshape(-1, 1))
        obj, img = obj.reshape(-1, 3).astype(float), img.reshape(-1, 2).astype(float)
        T = self.solve_pnp(obj, img)
        rms = reprojection_rms(T, obj, img, self._K, self._dist)
        if rms > self.max_reprojection_px:
            raise Rejected(f"reprojection error {rms:.2f} px RMS above {self.max_reprojection_px} px")
        return BoardObservation(ids, img, obj, T, rms)

    def solve_pnp(self, object_points: NDArray[np.float64], image_points: NDArray[np.float64]) -> Pose:
        """T_camera_board from corner correspondences (IPPE for a start, then LM refinement)."""
        ok, rvec, tvec = cv2.solvePnP(object_points, image_points, self._K, self._dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise Rejected("solvePnP found no board pose")
        rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, self._K, self._dist, rvec, tvec)
        if float(tvec[2, 0]) <= 0:
            raise Rejected("the board pose lies behind the camera")
        return make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())


def project(T_camera_board: Pose, object_points: NDArray[np.float64], K: NDArray[np.float64],
            dist: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Pixels (Nx2) of board-frame points seen with pose T_camera_board."""
    rvec = cv2.Rodrigues(T_camera_board[:3, :3])[0]
    pts, _ = cv2.projectPoints(object_points.reshape(-1, 1, 3), rvec, T_camera_board[:3, 3], K, dist)
    return pts.reshape(-1, 2)


def reprojection_rms(T_camera_board: Pose, object_points: NDArray[np.float64], image_points: NDArray[np.float64],
                     K: NDArray[np.float64], dist: NDArray[np.float64] | None) -> float:
    """RMS pixel distance between the projected and the detected corners."""
    err = project(T_camera_board, object_points, K, dist) - image_points
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
