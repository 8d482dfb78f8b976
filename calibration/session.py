"""One calibration or verification run, end to end, on any ``Arm`` and ``Camera``.

plan (hub + board poses) -> capture (move, settle, detect) -> hand-eye solve -> intrinsics check
-> result document. The caller provides the motion (``MoveTo``, e.g. the control loop with its
safety limits) and, where it has one, the arm's kinematic model for reachability.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from calibration.board import BoardSpec
from calibration.board_poses import PoseGenConfig, generate_poses, hub_candidates
from calibration.capture import CaptureSettings, CapturedView, MoveTo, Progress, capture_views
from calibration.detection import BoardDetector, Rejected, camera_arrays
from calibration.handeye import ALL_METHODS, HandEyeResult, PriorNoise, View, solve
from calibration.intrinsics import IntrinsicsCheck, check_intrinsics
from calibration.reach import Kinematics, PathReach, hub_pose
from calibration.result import intrinsics_dict, now_iso, pose_dict, rovid_version
from drivers.arm import Arm
from drivers.camera import Camera
from drivers.clock import Clock
from drivers.poses import Pose, invert, rotation_angle

log = logging.getLogger(__name__)


class CalibrationError(RuntimeError):
    """A calibration that cannot go on or cannot be trusted; the message says what to do."""


@dataclass(frozen=True)
class Plan:
    """Where the capture goes: every move is ``hub`` -> pose (T_base_tcp)."""

    hub: Pose
    poses: tuple[Pose, ...]


def plan_poses(n: int, T_base_camera_guess: Pose, camera: Camera, board: BoardSpec, T_tcp_board_guess: Pose,
               kinematics: Kinematics | None, start: Pose, q_start: np.ndarray, *, seed: int = 0,
               config: PoseGenConfig | None = None) -> Plan:
    """The hub and ``n`` board poses. With a kinematic model every pose is checked along its
    path from the hub (``calibration.reach``); without one, the moves themselves find out."""
    hubs = hub_candidates(T_base_camera_guess, camera.intrinsics, board, T_tcp_board_guess, config)
    if not hubs:
        raise CalibrationError(f"camera {camera.name}: no pose puts the board in the middle of the view inside the "
                               "workspace; check the camera's rough extrinsics")
    reachable = None
    hub = hubs[0]
    if kinematics is not None:
        found = hub_pose(hubs, kinematics, start, q_start)
        if found is None:
            raise CalibrationError(f"camera {camera.name}: the arm cannot move from its current pose to any pose that shows "
                                   "the board in the middle of the view; start from the home pose, and check that the "
                                   "camera looks at the arm's workspace")
        hub, q_hub = found
        reachable = PathReach(kinematics, hub, q_hub)
    try:
        poses = generate_poses(n, T_base_camera_guess, camera.intrinsics, board, T_tcp_board_guess,
                               reachable=reachable, seed=seed, config=config)
    except RuntimeError as e:
        raise CalibrationError(f"camera {camera.name}: {e}") from e
    return Plan(hub, tuple(poses))


def guess_from_view(arm: Arm, camera: Camera, detector: BoardDetector, T_tcp_board_guess: Pose) -> Pose:
    """A rough T_base_camera from one view of the board at the arm's current pose (for a camera
    the cell has no extrinsics for yet)."""
    try:
        board = detector.detect(camera.read())
    except Rejected as e:
        raise CalibrationError(
            f"camera {camera.name} has no extrinsics to aim with and does not see the board now ({e}); move the arm "
            f"so the camera sees the whole board, or give rough [cameras.{camera.name}.extrinsics.{arm.name}] "
            "xyz / quat_xyzw (a tape-measure estimate is enough)") from None
    return arm.read_state().tcp_pose @ T_tcp_board_guess @ invert(board.T_camera_board)


@dataclass
class Outcome:
    """A finished calibration: the captured views, the solve and the intrinsics check."""

    views: list[CapturedView]
    handeye: HandEyeResult
    intrinsics: IntrinsicsCheck | None
    warnings: list[str] = field(default_factory=list)

    @property
    def used(self) -> list[CapturedView]:
        dropped = set(self.handeye.dropped)
        return [v for v in self.views if v.ok and v.label not in dropped]


def calibrate(plan: Plan, arm: Arm, camera: Camera, clock: Clock, move_to: MoveTo, detector: BoardDetector, *,
              settings: CaptureSettings | None = None, progress: Progress | None = None,
              methods: Sequence[str] = ALL_METHODS, noise: PriorNoise | None = None) -> Outcome:
    """Capture every planned pose and solve; ``CalibrationError`` when too few views remain."""
    views = capture_views(plan.poses, arm, camera, clock, move_to, detector, settings, progress)
    good = [v for v in views if v.ok]
    if len(good) < max(4, len(views) // 3):
        reasons = "; ".join(f"{v.label}: {v.rejected}" for v in views if not v.ok)
        raise CalibrationError(f"only {len(good)} of {len(views)} views saw the board well enough ({reasons})")
    K, dist = camera_arrays(camera.intrinsics)
    try:
        handeye = solve([View(v.T_base_tcp, v.board, v.label) for v in good], K, dist, methods, noise=noise)  # type: ignore[arg-type]
    except RuntimeError as e:
        raise CalibrationError(str(e)) from e
    intrinsics = check_intrinsics([v.board for v in good], camera.intrinsics)  # type: ignore[misc]
    outcome = Outcome(views, handeye, intrinsics)
    outcome.warnings.extend(intrinsics.warnings if intrinsics else [])
    spread = _candidate_spread(handeye)
    if spread is not None and (spread[0] > 10.0 or spread[1] > 1.0):
        outcome.warnings.append(f"the solvers disagree by up to {spread[0]:.1f} mm / {spread[1]:.2f} deg: the poses may "
                                "not rotate enough about different axes; use more poses")
    return outcome


def _candidate_spread(result: HandEyeResult) -> tuple[float, float] | None:
    """Largest distance [mm] / angle [deg] of the closed-form answers (Tsai excluded: it is
    known to degrade with noise) from the chosen one."""
    others = [c for c in result.candidates if c.method != "tsai"]
    if not others:
        return None
    X = result.best.T_base_camera
    return (max(1000 * float(np.linalg.norm(c.T_base_camera[:3, 3] - X[:3, 3])) for c in others),
            max(float(np.degrees(rotation_angle(c.T_base_camera[:3, :3], X[:3, :3]))) for c in others))


def result_document(outcome: Outcome, *, arm: Arm, camera: Camera, board: BoardSpec, backend: str, cell: str,
                    ground_truth: Pose | None = None) -> dict[str, Any]:
    """The result file's content (``calibration.result``), ground-truth errors when given."""
    best = outcome.handeye.best
    residuals = {r.label: r for r in best.residuals}
    dropped = set(outcome.handeye.dropped)
    per_pose = []
    for v in outcome.views:
        entry: dict[str, Any] = {"pose": v.label, "used": v.ok and v.label not in dropped}
        if v.board is not None:
            entry.update(corners=int(len(v.board.ids)), pnp_px=round(v.board.reprojection_px, 4))
        if v.label in residuals:
            r = residuals[v.label]
            entry.update(residual_mm=round(r.translation_mm, 4), residual_deg=round(r.rotation_deg, 5),
                         reprojection_px=round(r.reprojection_px, 4))
        if v.T_base_tcp is not None:
            entry["T_base_tcp"] = pose_dict(v.T_base_tcp)
        if v.rejected or v.label in dropped:
            entry["rejected"] = v.rejected or "inconsistent with the other views (dropped by the solver)"
        per_pose.append(entry)
    doc: dict[str, Any] = {
        "camera": {"name": camera.name, "serial": camera.serial},
        "arm": {"name": arm.name, "model": arm.info.model},
        "setup": "eye-to-hand",
        "board": str(board),
        "intrinsics": intrinsics_dict(camera.intrinsics),
        "T_base_camera": pose_dict(best.T_base_camera),
        "T_tcp_board": pose_dict(best.T_tcp_board),
        "method": best.method,
        "poses_planned": len(outcome.views),
        "poses_used": len(outcome.used),
        "reprojection_px": round(best.reprojection_px, 4),
        "residual_mm": round(best.residual_mm, 4),
        "residual_deg": round(best.residual_deg, 5),
        "candidates": [{"method": c.method, "reprojection_px": round(c.reprojection_px, 4),
                        "residual_mm": round(c.residual_mm, 4), "residual_deg": round(c.residual_deg, 5)}
                       for c in outcome.handeye.candidates],
        "failed_methods": dict(outcome.handeye.failed),
        "per_pose": per_pose,
        "intrinsics_check": outcome.intrinsics.to_dict() if outcome.intrinsics else None,
        "warnings": list(outcome.warnings),
        "date": now_iso(),
        "rovid_version": rovid_version(),
        "backend": backend,
        "cell": cell,
    }
    if ground_truth is not None:
        doc["ground_truth"] = ground_truth_errors(best.T_base_camera, ground_truth)
    return doc


def ground_truth_errors(T_estimated: Pose, T_true: Pose) -> dict[str, float]:
    """Translation [mm] and rotation [deg] between an estimate and the truth."""
    return {"translation_error_mm": round(1000 * float(np.linalg.norm(T_estimated[:3, 3] - T_true[:3, 3])), 4),
            "rotation_error_deg": round(float(np.degrees(rotation_angle(T_estimated[:3, :3], T_true[:3, :3]))), 5)}
