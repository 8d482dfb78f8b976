"""`rovid calibrate` and `rovid calibrate verify`: hand-eye calibration of a fixed camera.

    rovid calibrate --backend sim|real --camera top|side [--arm NAME] [--poses N] [--board SPEC]
                    [--out FILE] [--json]
    rovid calibrate verify --camera NAME [--file FILE] [--points N] [--tolerance-mm MM] [--json]

Eye-to-hand: the camera is fixed, the ChArUco board is held by the gripper (on the sim, the
board plate of ``sim_backends.calib_board`` is added to the arm). The arm moves through the
control loop with its safety limits; every move goes hub -> pose (``calibration.reach``).
Progress goes to stderr, one line per pose when stderr is not a terminal (a daemon's journal).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import cv2
import numpy as np

from calibration.board import DEFAULT_BOARD, BoardSpec, holder_mount
from calibration.board_poses import PoseGenConfig
from calibration.capture import CaptureSettings, MoveFailed, capture_views
from calibration.detection import BoardDetector
from calibration.noise import ImageNoise, PoseNoise
from calibration.result import ResultFileError, load_result, write_result
from calibration.session import (
    CalibrationError, Outcome, calibrate, ground_truth_errors, guess_from_view, plan_poses, result_document,
)
from calibration.verify import TOLERANCE_MM, check_views
from drivers.cell import Cell
from drivers.config import CellConfig
from drivers.errors import ConfigError, DriverError
from drivers.poses import Pose, invert, rotation_angle

log = logging.getLogger(__name__)
SIM_SETTLE, REAL_SETTLE = 0.5, 1.0  # s after each move
POSE_CONFIG = PoseGenConfig(min_height=0.10)  # board corners 10 cm above the table: clear of the scene's objects


def add_calibrate_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate", help="hand-eye calibrate a fixed camera with a ChArUco board in the gripper (or `verify` it)",
        description="Calibrate T_base_camera of a fixed camera (board held by the gripper), or with `verify` "
                    "check a stored calibration at a few poses (the morning check).")
    p.add_argument("action", nargs="?", choices=("run", "verify"), default="run",
                   help="run (default): calibrate and write the result file; verify: check a stored one")
    p.add_argument("--backend", choices=("sim", "real"), default="sim", help="sim (pybullet) or real hardware")
    p.add_argument("--config", metavar="FILE", help="cell.toml (required for --backend real)")
    p.add_argument("--camera", required=True, help="the camera to calibrate (e.g. top, side)")
    p.add_argument("--arm", help="the arm whose base frame to use (sim: xarm6 or ur5 picks the shipped cell); "
                                 "default: the cell's only arm")
    p.add_argument("--poses", type=int, default=20, help="board poses to capture (default 20)")
    p.add_argument("--board", default=DEFAULT_BOARD, help=f"ChArUco spec COLSxROWS:SQUARE_MM:MARKER_MM:DICT (default {DEFAULT_BOARD})")
    p.add_argument("--out", type=Path, help="result file to write (default calib-CAMERA-ARM.json)")
    p.add_argument("--file", type=Path, help="verify: the result file to check (default calib-CAMERA-ARM.json)")
    p.add_argument("--points", type=int, default=4, help="verify: poses to check (default 4)")
    p.add_argument("--tolerance-mm", type=float, default=TOLERANCE_MM, help=f"verify: pass threshold (default {TOLERANCE_MM} mm)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose generator (and the sim's noise)")
    p.add_argument("--no-noise", action="store_true", help="sim: no added image and robot pose noise")
    p.add_argument("--save-frames", type=Path, metavar="DIR", help="write each captured frame with the detection drawn")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    return p


def run_calibrate(args: argparse.Namespace) -> int:
    """calibrate: 0 written, 2 on error. verify: 0 within tolerance, 1 outside, 2 on error."""
    from rovid.console import print_json, stdout_to_stderr

    try:
        if args.poses < 4 or args.points < 1:
            raise CalibrationError(f"--poses must be >= 4 (got {args.poses}) and --points >= 1 (got {args.points})")
        board = BoardSpec.parse(args.board)
        with stdout_to_stderr():
            if args.action == "verify":
                report = _verify(args, board)
            else:
                report = _calibrate(args, board)
    except (CalibrationError, DriverError, ResultFileError, ValueError) as e:
        if args.json:
            print_json({"error": str(e)})
        else:
            print(f"rovid calibrate: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print_json(report["json"])
    else:
        report["print"]()
    return report["rc"]


# -- calibrate ----------------------------------------------------------------------------------
def _calibrate(args: argparse.Namespace, board: BoardSpec) -> dict[str, Any]:
    with _CellSession(args, board) as (cell, arm_name):
        arm, camera = cell.arms[arm_name], cell.cameras[args.camera]
        detector = BoardDetector(board, camera.intrinsics)
        mount = holder_mount(board)
        start = arm.read_state()
        guess = _aim(cell, arm_name, args.camera, detector, mount)
        plan = plan_poses(args.poses, guess, camera, board, mount, _arm_model(arm), start.tcp_pose,
                          start.q, seed=args.seed, config=POSE_CONFIG)
        move_to, go_home = _mover(cell, arm_name, plan.hub, start.tcp_pose)
        with _returning(go_home):
            outcome = calibrate(plan, arm, camera, cell.clock, move_to, detector, settings=_capture_settings(args),
                                progress=ProgressBar(f"calibrate {args.camera}"))
        if args.save_frames:
            _save_frames(args.save_frames, outcome.views, detector)
        truth = _ground_truth(cell, arm_name, args.camera)
        doc = result_document(outcome, arm=arm, camera=camera, board=board, backend=args.backend, cell=cell.name,
                              ground_truth=truth)
    out = args.out or Path(f"calib-{args.camera}-{arm_name}.json")
    write_result(out, doc)
    summary = {k: doc[k] for k in ("method", "poses_used", "reprojection_px", "residual_mm", "residual_deg")}
    summary = {"camera": args.camera, **summary}
    if truth is not None:
        summary.update(doc["ground_truth"])
    return {"json": summary, "rc": 0, "print": lambda: _print_calibration(outcome, doc, out, arm_name)}


def _aim(cell: Cell, arm_name: str, camera_name: str, detector: BoardDetector, mount: Pose) -> Pose:
    """The rough T_base_camera that aims the poses: the cell's extrinsics, else one board view."""
    try:
        return cell.T_base_camera(camera_name, arm_name)
    except ConfigError as e:
        log.warning("%s; aiming with the board seen from the current pose instead", e)
        return guess_from_view(cell.arms[arm_name], cell.cameras[camera_name], detector, mount)


def _capture_settings(args: argparse.Namespace, seed_offset: int = 0) -> CaptureSettings:
    if args.backend == "real":
        return CaptureSettings(settle=REAL_SETTLE, discard_frames=2)
    if args.no_noise:
        return CaptureSettings(settle=SIM_SETTLE, seed=args.seed + seed_offset)
    return CaptureSettings(settle=SIM_SETTLE, pose_noise=PoseNoise(), image_noise=ImageNoise(), seed=args.seed + seed_offset)


# -- verify -------------------------------------------------------------------------------------
def _verify(args: argparse.Namespace, board: BoardSpec) -> dict[str, Any]:
    with _CellSession(args, board) as (cell, arm_name):
        path = args.file or Path(f"calib-{args.camera}-{arm_name}.json")
        doc = load_result(path)
        arm, camera = cell.arms[arm_name], cell.cameras[args.camera]
        if doc["camera"].get("serial") != camera.serial:
            raise CalibrationError(f"{path} is for camera serial {doc['camera'].get('serial')!r}, camera {camera.name} is "
                                   f"{camera.serial!r}: run `rovid calibrate --camera {camera.name} --arm {arm_name}`")
        if doc["arm"].get("name") != arm_name:
            raise CalibrationError(f"{path} is in the base frame of arm {doc['arm'].get('name')!r}, not {arm_name!r}")
        T_base_camera, T_tcp_board = doc["_T_base_camera"], doc["_T_tcp_board"]
        notes = _cell_agreement(cell, arm_name, args.camera, T_base_camera, path)
        detector = BoardDetector(BoardSpec.parse(doc.get("board", str(board))), camera.intrinsics)
        start = arm.read_state()
        plan = plan_poses(args.points, T_base_camera, camera, detector.board, T_tcp_board,
                          _arm_model(arm), start.tcp_pose, start.q, seed=args.seed + 1000, config=POSE_CONFIG)
        move_to, go_home = _mover(cell, arm_name, plan.hub, start.tcp_pose)
        with _returning(go_home):
            views = capture_views(plan.poses, arm, camera, cell.clock, move_to, detector,
                                  _capture_settings(args, seed_offset=1000), ProgressBar(f"verify {args.camera}"))
        if args.save_frames:
            _save_frames(args.save_frames, views, detector)
        report = check_views(views, T_base_camera, T_tcp_board, args.tolerance_mm)
        truth = _ground_truth(cell, arm_name, args.camera)
    out = {"camera": args.camera, "file": str(path), **report.to_dict(), "notes": notes}
    if truth is not None:
        out.update(ground_truth_errors(T_base_camera, truth))
    return {"json": out, "rc": 0 if report.ok else 1, "print": lambda: _print_verify(out)}


def _cell_agreement(cell: Cell, arm_name: str, camera_name: str, T_file: Pose, path: Path) -> list[str]:
    """Whether the cell would use this calibration (its extrinsics equal the file's)."""
    try:
        T_cell = cell.T_base_camera(camera_name, arm_name)
    except ConfigError as e:
        return [f"the cell has no usable extrinsics for {camera_name} ({e})"]
    d_mm = 1000 * float(np.linalg.norm(T_cell[:3, 3] - T_file[:3, 3]))
    d_deg = float(np.degrees(rotation_angle(T_cell[:3, :3], T_file[:3, :3])))
    if d_mm > 0.01 or d_deg > 1e-3:
        return [f"the cell's extrinsics for {camera_name} differ from {path} by {d_mm:.2f} mm / {d_deg:.3f} deg: "
                f"jobs do not use this calibration (set file = \"{path}\" in [cameras.{camera_name}.extrinsics.{arm_name}])"]
    return []


# -- the cell and the motion ----------------------------------------------------------------------
class _CellSession:
    """``with _CellSession(args, board) as (cell, arm_name)``: connected, the arm activated; on
    the sim the table is cleared (no objects, no drawer) and the board plate added to the arm."""

    def __init__(self, args: argparse.Namespace, board: BoardSpec):
        from rovid.backends import build_cell, resolve_config

        sim_shipped = args.backend == "sim" and args.config is None
        config = resolve_config(args.backend, args.config, args.arm if sim_shipped else None)
        self.arm_name = _pick_arm(config, args.arm)
        if args.camera not in config.cameras:
            raise ConfigError(f"{config.source}: no camera '{args.camera}' (cameras: {', '.join(config.cameras) or 'none'})")
        if args.backend == "sim":  # a cleared table, as a lab calibrates; the board plate in the gripper
            config.sections.setdefault("sim", {}).update(objects=0, distractors=0, drawer=False)
            spec = config.arms[self.arm_name]
            config.arms[self.arm_name] = dataclasses.replace(spec, params={**spec.params, "calibration_board": str(board)})
        self.cell = build_cell(config)

    def __enter__(self) -> tuple[Cell, str]:
        self.cell.connect()
        try:
            self.cell.arms[self.arm_name].activate()
        except Exception:
            self.cell.close()
            raise
        return self.cell, self.arm_name

    def __exit__(self, *exc: object) -> None:
        self.cell.close()


class _PinocchioModel:
    """``calibration.reach.Kinematics`` over a sim arm's ``ArmKinematics``, with joint positions."""

    def __init__(self, kinematics: Any):
        self._k = kinematics
        self.lower, self.upper = kinematics.lower, kinematics.upper
        self.ik, self.manipulability = kinematics.ik, kinematics.manipulability

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        pin.forwardKinematics(self._k.model, self._k.data, q)
        return np.array([self._k.data.oMi[j].translation for j in range(1, self._k.model.njoints)])


def _arm_model(arm: Any) -> _PinocchioModel | None:
    """The arm's kinematic model for reachability, when it has one (the sim arms do)."""
    kinematics = getattr(arm, "kinematics", None)
    return None if kinematics is None else _PinocchioModel(kinematics)


def _pick_arm(config: CellConfig, wanted: str | None) -> str:
    if wanted is not None and wanted in config.arms:
        return wanted
    if wanted is None and len(config.arms) == 1:
        return next(iter(config.arms))
    raise ConfigError(f"{config.source}: pick the arm with --arm ({', '.join(config.arms) or 'the cell has none'})"
                      + (f"; '{wanted}' is not one of them" if wanted else ""))


def _mover(cell: Cell, arm_name: str, hub: Pose, home: Pose) -> tuple[Callable[[Pose], None], Callable[[], None]]:
    """``move_to(T)``: hub then T through the control loop; ``go_home()``: back to the start."""
    from rovid.control_loop import ControlLoop, MotionAborted
    from rovid.motion import Segment, Waypoint
    from rovid.safety import JointCheck, SafetyLimits

    arm = cell.arms[arm_name]
    limits = SafetyLimits()
    kinematics = getattr(arm, "kinematics", None)
    loop = ControlLoop(arm, cell.clock, limits, joint_check=JointCheck(kinematics, limits) if kinematics is not None else None)

    def go(*targets: Pose) -> None:
        try:
            loop.execute([Segment((Waypoint(T, epsilon=0.005, label=f"calibration {k}"),)) for k, T in enumerate(targets)])
        except MotionAborted as e:
            raise MoveFailed(str(e)) from e

    def go_home() -> None:
        try:
            go(hub, home)
        except (MoveFailed, DriverError) as e:
            log.warning("arm %s did not return to its start pose after the calibration: %s", arm_name, e)

    return (lambda T: go(hub, T)), go_home


@contextlib.contextmanager
def _returning(go_home: Callable[[], None]) -> Iterator[None]:
    """Return the arm to its start pose after the block, also after an error; not after Ctrl-C
    (whoever interrupts wants the arm to stop, which closing the cell does)."""
    try:
        yield
    except KeyboardInterrupt:
        raise
    except BaseException:
        go_home()
        raise
    go_home()


def _ground_truth(cell: Cell, arm_name: str, camera_name: str) -> Pose | None:
    """The sim's true T_base_camera; None on hardware."""
    arm, camera = cell.arms[arm_name], cell.cameras[camera_name]
    T_world_base, T_world_camera = getattr(arm, "T_world_base", None), getattr(camera, "T_world_camera", None)
    if T_world_base is None or T_world_camera is None:
        return None
    return invert(T_world_base) @ T_world_camera


# -- output ---------------------------------------------------------------------------------------
class ProgressBar:
    """A plain progress bar on stderr: redrawn in place on a terminal, one line per step otherwise."""

    def __init__(self, title: str, width: int = 24, stream: Any = None):
        self.title, self.width = title, width
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, note: str) -> None:
        filled = int(round(self.width * done / max(total, 1)))
        line = f"{self.title} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} pose {done}: {note}"
        if self.tty:
            self.stream.write("\r\x1b[2K" + line + ("\n" if done == total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _print_calibration(outcome: Outcome, doc: dict[str, Any], out: Path, arm_name: str) -> None:
    from rovid.console import print_table

    rows = []
    for p in doc["per_pose"]:
        if p["used"]:
            rows.append([p["pose"], "used", p["corners"], f"{p['pnp_px']:.2f}", f"{p['residual_mm']:.2f}",
                         f"{p['residual_deg']:.3f}", f"{p['reprojection_px']:.2f}"])
        else:
            rows.append([p["pose"], "rejected", p.get("corners", "-"), "-", "-", "-", p.get("rejected", "")])
    print_table(["pose", "view", "corners", "pnp px", "resid mm", "resid deg", "chain px"], rows)
    print()
    print_table(["method", "chain px (RMS)", "resid mm (RMS)", "resid deg (RMS)"],
                [[c["method"], f"{c['reprojection_px']:.3f}", f"{c['residual_mm']:.3f}", f"{c['residual_deg']:.4f}"]
                 for c in doc["candidates"]] + [[f"{m} (failed)", e, "", ""] for m, e in doc["failed_methods"].items()])
    T = doc["T_base_camera"]
    print(f"\ncamera {doc['camera']['name']} ({doc['camera']['serial']}) in arm {arm_name}'s base frame, "
          f"method {doc['method']}, {doc['poses_used']}/{doc['poses_planned']} poses:")
    print(f"  xyz       = [{', '.join(f'{v:.5f}' for v in T['xyz'])}]  m")
    print(f"  quat_xyzw = [{', '.join(f'{v:.6f}' for v in T['quat_xyzw'])}]")
    print(f"  residuals (RMS per view): {doc['residual_mm']:.2f} mm, {doc['residual_deg']:.3f} deg, "
          f"{doc['reprojection_px']:.2f} px through the whole chain")
    check = doc["intrinsics_check"]
    if check:
        c = check["charuco"]
        print(f"  intrinsics: ChArUco fx {c['fx']:.1f} fy {c['fy']:.1f} cx {c['cx']:.1f} cy {c['cy']:.1f} "
              f"vs factory: focal {check['focal_difference_pct']:.2f} %, principal point {check['principal_difference_px']:.2f} px")
    if "ground_truth" in doc:
        g = doc["ground_truth"]
        print(f"  sim ground truth: translation error {g['translation_error_mm']:.2f} mm, "
              f"rotation error {g['rotation_error_deg']:.3f} deg")
    for w in doc["warnings"]:
        print(f"  WARNING: {w}")
    print(f"\nwrote {out}; to use it, in the cell.toml:\n\n[cameras.{doc['camera']['name']}.extrinsics.{arm_name}]\n"
          f"file = \"{out.resolve()}\"")


def _print_verify(out: dict[str, Any]) -> None:
    from rovid.console import print_table

    print_table(["pose", "mean mm", "max mm", "rot deg", ""],
                [[p["pose"], *(("-" if p[k] is None else f"{p[k]:.2f}") for k in ("mean_mm", "max_mm", "rotation_deg")),
                  p.get("rejected", "")] for p in out["points"]])
    err = "-" if out["error_mm"] is None else f"{out['error_mm']:.2f}"
    print(f"\ncamera {out['camera']} ({out['file']}): {out['points_checked']} points, predicted vs observed "
          f"{err} mm RMS, worst corner {out['worst_mm'] or 0:.2f} mm, tolerance {out['tolerance_mm']:.1f} mm: "
          f"{'OK' if out['ok'] else 'RECALIBRATE (rovid calibrate --camera ' + out['camera'] + ')'}")
    for n in out["notes"]:
        print(f"  note: {n}")


def _save_frames(folder: Path, views: Any, detector: BoardDetector) -> None:
    """Each captured frame as PNG with the detected corners and the board axes drawn."""
    folder.mkdir(parents=True, exist_ok=True)
    for v in views:
        if v.rgb is None:
            continue
        img = cv2.cvtColor(v.rgb, cv2.COLOR_RGB2BGR)
        if v.board is not None:
            cv2.aruco.drawDetectedCornersCharuco(img, v.board.image_points.reshape(-1, 1, 2).astype(np.float32),
                                                 v.board.ids.reshape(-1, 1), (0, 0, 255))
            T = v.board.T_camera_board
            cv2.drawFrameAxes(img, detector.intrinsics.K, None, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], detector.board.square * 2)
        cv2.imwrite(str(folder / f"{v.label.replace(' ', '_')}.png"), img)
