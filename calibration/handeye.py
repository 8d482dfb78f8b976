"""Eye-to-hand calibration: the fixed camera's pose in the arm base frame from board views.

Unknowns: X = T_base_camera (wanted) and Y = T_tcp_board (the board mount, a by-product).
Each view i gives the robot's T_base_tcp_i and the detected T_camera_board_i, and
``T_camera_board_i = inv(X) @ T_base_tcp_i @ Y``.

Direction conventions of OpenCV's solvers for this eye-to-hand set-up (stated once, here):

- ``cv2.calibrateHandEye`` is written for eye-in-hand; for eye-to-hand pass the *inverted*
  robot poses as "gripper2base", i.e. R, t of T_tcp_base_i = inv(T_base_tcp_i), and
  T_camera_board_i as "target2cam". What it returns as "cam2gripper" is then T_base_camera.
- ``cv2.calibrateRobotWorldHandEye`` solves A_i X = Z B_i with A = "world2cam" and
  B = "base2gripper". With the board in the role of its camera and our camera in the role of
  its world: pass T_board_camera_i = inv(T_camera_board_i) as "world2cam" and
  T_tcp_base_i = inv(T_base_tcp_i) as "base2gripper"; it returns "base2world" = T_camera_base
  and "gripper2cam" = T_board_tcp, so T_base_camera = inv(base2world), T_tcp_board = inv(gripper2cam).

Every solver's answer is scored by how consistently it explains all views (the board corners
pushed through the chain X, robot pose, Y and projected, against the detected corners); the most
consistent one seeds a joint refinement (``refine``: pixel noise and the arm's pose error both
modelled), and views whose residuals are far above the rest are dropped once and the solve
repeated.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from calibration.detection import BoardObservation, project
from drivers.poses import Pose, invert, make_pose, rotation_angle, rotvec_to_matrix

log = logging.getLogger(__name__)

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {
    "shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}
ALL_METHODS = (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS)
MIN_VIEWS = 4
OUTLIER_FACTOR = 3.0  # a view whose reprojection RMS exceeds this x the median is dropped
OUTLIER_FLOOR_PX = 1.0  # ... and exceeds this many pixels


class HandEyeError(RuntimeError):
    """The views cannot determine the calibration; the message says what to change."""


@dataclass(frozen=True)
class PriorNoise:
    """One-sigma noise the refinement assumes: ``pixel`` [px] per corner coordinate, the arm's
    reported pose ``robot_translation`` [m] per axis and ``robot_rotation`` [rad] per axis.
    The defaults are the standard deviations of +-0.5 mm / +-0.1 deg uniform errors."""

    pixel: float = 0.3
    robot_translation: float = 0.0005 / np.sqrt(3)
    robot_rotation: float = float(np.radians(0.1) / np.sqrt(3))

    def __post_init__(self) -> None:
        if not (self.pixel > 0 and self.robot_translation > 0 and self.robot_rotation > 0):
            raise ValueError(f"noise sigmas must be positive, got {self}")


@dataclass(frozen=True)
class View:
    """One usable view: the robot's T_base_tcp and the board seen in it; ``label`` names it in reports."""

    T_base_tcp: Pose
    board: BoardObservation
    label: str = ""


@dataclass(frozen=True)
class ViewResidual:
    """How one view disagrees with a solution: board-centre distance [mm], rotation [deg] and
    RMS corner reprojection [px] between the predicted and the detected board."""

    label: str
    translation_mm: float
    rotation_deg: float
    reprojection_px: float


@dataclass(frozen=True)
class Solution:
    """One solver's answer and its residuals over the views it was scored on (RMS values)."""

    method: str
    T_base_camera: Pose
    T_tcp_board: Pose
    residuals: tuple[ViewResidual, ...]
    reprojection_px: float
    residual_mm: float
    residual_deg: float


@dataclass(frozen=True)
class HandEyeResult:
    """The chosen solution, every candidate (the refined one first, then the closed forms from
    the most consistent), the labels of dropped views and the solvers that failed."""

    best: Solution
    candidates: tuple[Solution, ...]
    dropped: tuple[str, ...] = field(default_factory=tuple)
    failed: dict[str, str] = field(default_factory=dict)


def solve(views: Sequence[View], K: NDArray[np.float64], dist: NDArray[np.float64] | None,
          methods: Sequence[str] = ALL_METHODS, noise: PriorNoise | None = None, refined: bool = True,
          reject_outliers: bool = True) -> HandEyeResult:
    """Calibrate from ``views``; see the module docstring for how the answer is chosen.

    ``noise`` sets the refinement's weights; by default the pixel noise comes from the views' own
    PnP residuals (``pixel_sigma``) and the robot noise is ``PriorNoise``'s."""
    unknown = set(methods) - set(ALL_METHODS)
    if unknown:
        raise ValueError(f"unknown hand-eye methods {sorted(unknown)}; choose from {', '.join(ALL_METHODS)}")
    views = list(views)
    _check_views(views)
    if noise is None:
        noise = PriorNoise(pixel=pixel_sigma(views))
    result = _solve_once(views, K, dist, methods, noise if refined else None)
    if not reject_outliers:
        return result
    rms = np.array([r.reprojection_px for r in result.best.residuals])
    limit = max(OUTLIER_FACTOR * float(np.median(rms)), OUTLIER_FLOOR_PX)
    keep = [v for v, e in zip(views, rms) if e <= limit]
    if len(keep) == len(views) or len(keep) < MIN_VIEWS:
        return result
    dropped = tuple(v.label for v, e in zip(views, rms) if e > limit)
    log.info("hand-eye: dropping %d inconsistent view(s) %s (reprojection above %.2f px) and solving again",
             len(dropped), ", ".join(dropped), limit)
    again = _solve_once(keep, K, dist, methods, noise if refined else None)
    return replace(again, dropped=dropped)


def pixel_sigma(views: Sequence[View]) -> float:
    """Per-coordinate corner noise [px] estimated from the PnP fits: the median RMS 2D residual
    over sqrt(2), corrected for the 6 pose parameters fitted; at least 0.05 px."""
    sigmas = [v.board.reprojection_px / np.sqrt(2) * np.sqrt(2 * len(v.board.ids) / max(2 * len(v.board.ids) - 6, 1))
              for v in views]
    return max(float(np.median(sigmas)), 0.05)


def _check_views(views: list[View]) -> None:
    if len(views) < MIN_VIEWS:
        raise HandEyeError(f"{len(views)} usable views, need at least {MIN_VIEWS}; capture more poses (--poses)")
    R = [v.T_base_tcp[:3, :3] for v in views]
    spread = max(rotation_angle(R[0], r) for r in R[1:])
    if spread < np.radians(5):
        raise HandEyeError(f"the views' tool orientations differ by at most {np.degrees(spread):.1f} deg; "
                           "hand-eye needs rotations about different axes (tens of degrees)")


def _solve_once(views: list[View], K: NDArray[np.float64], dist: NDArray[np.float64] | None,
                methods: Sequence[str], noise: PriorNoise | None) -> HandEyeResult:
    candidates, failed = [], {}
    for name in methods:
        try:
            X, Y = _run_method(name, views)
        except (cv2.error, np.linalg.LinAlgError, ValueError) as e:
            failed[name] = str(e).strip().splitlines()[-1]
            log.warning("hand-eye method %s failed: %s", name, failed[name])
            continue
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            failed[name] = "no finite solution"
            continue
        candidates.append(score(name, X, Y, views, K, dist))
    if not candidates:
        raise HandEyeError(f"every hand-eye method failed ({failed}); check that the board and the arm moved together")
    candidates.sort(key=lambda s: s.reprojection_px)
    if noise is None:
        return HandEyeResult(candidates[0], tuple(candidates), failed=failed)
    best = refine(candidates[0], views, K, dist, noise)
    return HandEyeResult(best, (best, *candidates), failed=failed)


def _run_method(name: str, views: list[View]) -> tuple[Pose, Pose]:
    T_tcp_base = [invert(v.T_base_tcp) for v in views]
    if name in HAND_EYE_METHODS:
        R, t = cv2.calibrateHandEye(
            [T[:3, :3] for T in T_tcp_base], [T[:3, 3:4] for T in T_tcp_base],
            [v.board.T_camera_board[:3, :3] for v in views], [v.board.T_camera_board[:3, 3:4] for v in views],
            method=HAND_EYE_METHODS[name])
        X = make_pose(R, np.asarray(t).ravel())
        return X, mount_from(X, views)
    T_board_camera = [invert(v.board.T_camera_board) for v in views]
    R_cb, t_cb, R_bt, t_bt = cv2.calibrateRobotWorldHandEye(
        [T[:3, :3] for T in T_board_camera], [T[:3, 3:4] for T in T_board_camera],
        [T[:3, :3] for T in T_tcp_base], [T[:3, 3:4] for T in T_tcp_base], method=ROBOT_WORLD_METHODS[name])
    return invert(make_pose(R_cb, np.asarray(t_cb).ravel())), invert(make_pose(R_bt, np.asarray(t_bt).ravel()))


def mount_from(T_base_camera: Pose, views: Sequence[View]) -> Pose:
    """T_tcp_board that best fits ``T_base_camera``: the chordal mean of each view's estimate."""
    estimates = [invert(v.T_base_tcp) @ T_base_camera @ v.board.T_camera_board for v in views]
    return make_pose(mean_rotation([T[:3, :3] for T in estimates]), np.mean([T[:3, 3] for T in estimates], axis=0))


def mean_rotation(rotations: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """The rotation closest (Frobenius) to the mean of ``rotations``."""
    U, _, Vt = np.linalg.svd(np.sum(rotations, axis=0))
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def predicted_board(T_base_camera: Pose, T_tcp_board: Pose, T_base_tcp: Pose) -> Pose:
    """T_camera_board the calibration predicts for a robot pose."""
    return invert(T_base_camera) @ T_base_tcp @ T_tcp_board


def score(method: str, X: Pose, Y: Pose, views: Sequence[View], K: NDArray[np.float64],
          dist: NDArray[np.float64] | None) -> Solution:
    """Residuals of the solution (X = T_base_camera, Y = T_tcp_board) over ``views``."""
    residuals, sq_px, n_px = [], 0.0, 0
    for v in views:
        T_pred = predicted_board(X, Y, v.T_base_tcp)
        T_obs = v.board.T_camera_board
        center = np.append(np.mean(v.board.object_points, axis=0), 1.0)
        d_mm = 1000 * float(np.linalg.norm((T_pred @ center - T_obs @ center)[:3]))
        d_deg = float(np.degrees(rotation_angle(T_pred[:3, :3], T_obs[:3, :3])))
        err = project(T_pred, v.board.object_points, K, dist) - v.board.image_points
        e2 = np.sum(err**2, axis=1)
        sq_px, n_px = sq_px + float(e2.sum()), n_px + len(e2)
        residuals.append(ViewResidual(v.label, d_mm, d_deg, float(np.sqrt(e2.mean()))))
    return Solution(
        method, X, Y, tuple(residuals),
        reprojection_px=float(np.sqrt(sq_px / n_px)),
        residual_mm=float(np.sqrt(np.mean([r.translation_mm**2 for r in residuals]))),
        residual_deg=float(np.sqrt(np.mean([r.rotation_deg**2 for r in residuals]))),
    )


def refine(start: Solution, views: Sequence[View], K: NDArray[np.float64], dist: NDArray[np.float64] | None,
           noise: PriorNoise, iterations: int = 15) -> Solution:
    """Joint maximum-likelihood refinement (a small bundle adjustment) seeded with ``start``.

    Unknowns: X = T_base_camera, Y = T_tcp_board and, per view, a correction E_i of the robot's
    reported pose (the arm's own error: T_base_tcp_true = E_i @ T_base_tcp_i). Residuals: each
    view's corner reprojection divided by ``noise.pixel`` and each correction's rotation vector
    and translation divided by ``noise.robot_rotation`` / ``noise.robot_translation``.
    Gauss-Newton with Levenberg damping; the Jacobian is numeric, per view block.

    The closed-form solvers treat every pose as exact and weigh rotation against translation
    arbitrarily; this weighs each source of error by how large it is, which halves the error on
    the sim (see tests/test_calibration_handeye.py). The returned residuals are scored against
    the robot poses as reported, not the corrected ones.
    """
    X0, Y0, n = start.T_base_camera, start.T_tcp_board, len(views)
    sr, st, sp = noise.robot_rotation, noise.robot_translation, noise.pixel

    def corrected(p: NDArray[np.float64]) -> tuple[Pose, Pose]:
        return X0 @ _exp(p[0:6]), Y0 @ _exp(p[6:12])

    def view_residual(X: Pose, Y: Pose, v: View, e: NDArray[np.float64]) -> NDArray[np.float64]:
        T_cb = predicted_board(X, Y, _exp(e) @ v.T_base_tcp)
        pixels = (project(T_cb, v.board.object_points, K, dist) - v.board.image_points).ravel() / sp
        return np.concatenate([pixels, e[:3] / sr, e[3:] / st])

    def residuals(p: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        X, Y = corrected(p)
        return [view_residual(X, Y, v, p[12 + 6 * i:18 + 6 * i]) for i, v in enumerate(views)]

    p, lam, h = np.zeros(12 + 6 * n), 1e-3, 1e-7
    blocks = residuals(p)
    cost = sum(float(b @ b) for b in blocks)
    for _ in range(iterations):
        r = np.concatenate(blocks)
        offsets = np.cumsum([0] + [len(b) for b in blocks])
        J = np.zeros((len(r), len(p)))
        for k in range(12):  # X and Y move every view
            dp = np.zeros_like(p)
            dp[k] = h
            J[:, k] = (np.concatenate(residuals(p + dp)) - r) / h
        X, Y = corrected(p)
        for i, v in enumerate(views):  # a view's correction moves only that view
            for k in range(6):
                e = p[12 + 6 * i:18 + 6 * i].copy()
                e[k] += h
                J[offsets[i]:offsets[i + 1], 12 + 6 * i + k] = (view_residual(X, Y, v, e) - blocks[i]) / h
        A, g = J.T @ J, J.T @ r
        for _ in range(8):
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            trial = residuals(p + step)
            trial_cost = sum(float(b @ b) for b in trial)
            if trial_cost < cost:
                break
            lam *= 10
        else:
            break  # no step lowers the cost: converged
        p, blocks, lam = p + step, trial, max(lam / 10, 1e-9)
        done = cost - trial_cost < 1e-9 * cost
        cost = trial_cost
        if done:
            break
    X, Y = corrected(p)
    return score(f"{start.method}+ba", X, Y, views, K, dist)


def _exp(v: NDArray[np.float64]) -> Pose:
    """A small pose from (rotation vector [rad], translation [m])."""
    return make_pose(rotvec_to_matrix(v[:3]), v[3:6])
