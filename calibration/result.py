"""The calibration result file: versioned JSON that a cell loads (``drivers.config``).

Format ``rovid-hand-eye-calibration`` version 1, one object::

    format, version             "rovid-hand-eye-calibration", 1
    camera {name, serial}       which camera (the cell refuses a file whose serial differs)
    arm {name, model}           whose base frame T_base_camera is in
    T_base_camera {xyz, quat_xyzw}   the camera's pose in the arm base frame (m, quaternion x y z w)
    T_tcp_board {xyz, quat_xyzw}     the board on the tool, as calibrated (``rovid calibrate verify`` uses it)
    intrinsics {...}            the intrinsics used (factory), as ``drivers.camera.Intrinsics`` fields
    method                      the solver that won (e.g. "park+ba"), candidates: every solver's residuals
    poses_used, poses_planned, reprojection_px, residual_mm, residual_deg   the summary (RMS values)
    per_pose [...]              every planned pose: used or why it was rejected, its residuals
    intrinsics_check {...}      ChArUco intrinsics against the factory's, with warnings
    ground_truth {...}          sim only: translation_error_mm, rotation_error_deg
    date, rovid_version, backend, cell, board

``drivers.config`` reads only format, version, camera.serial, arm.name and T_base_camera, and
does so without importing this package; keep those fields stable (bump ``VERSION`` otherwise).
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from drivers.camera import Intrinsics
from drivers.poses import Pose, make_pose, matrix_to_quat, quat_to_matrix

FORMAT = "rovid-hand-eye-calibration"
VERSION = 1


class ResultFileError(ValueError):
    """A calibration file that cannot be used; the message says what to do."""


def pose_dict(T: Pose) -> dict[str, list[float]]:
    """``{xyz, quat_xyzw}`` at full precision (the cell.toml pose form)."""
    return {"xyz": [float(v) for v in T[:3, 3]], "quat_xyzw": [float(v) for v in matrix_to_quat(T[:3, :3])]}


def pose_from_dict(d: Any, where: str) -> Pose:
    try:
        xyz, quat = np.asarray(d["xyz"], dtype=float), np.asarray(d["quat_xyzw"], dtype=float)
    except (KeyError, TypeError, ValueError) as e:
        raise ResultFileError(f"{where} must be {{xyz: [3 numbers], quat_xyzw: [4 numbers]}}") from e
    if xyz.shape != (3,) or quat.shape != (4,) or not np.all(np.isfinite(xyz)) or abs(np.linalg.norm(quat) - 1) > 1e-3:
        raise ResultFileError(f"{where} must be {{xyz: [3 numbers], quat_xyzw: [a unit quaternion]}}")
    return make_pose(quat_to_matrix(quat), xyz)


def intrinsics_dict(k: Intrinsics) -> dict[str, Any]:
    d = asdict(k)
    d["coeffs"] = list(d["coeffs"])
    return d


def rovid_version() -> str:
    try:
        return importlib.metadata.version("rovid")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def now_iso() -> str:
    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()


def write_result(path: str | Path, doc: dict[str, Any]) -> Path:
    """Write ``doc`` (with format and version set) atomically; returns the path."""
    path = Path(path)
    doc = {"format": FORMAT, "version": VERSION, **doc}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(path)
    return path


def load_result(path: str | Path) -> dict[str, Any]:
    """A result file, checked for format and version; T_base_camera and T_tcp_board as 4x4
    under ``"_T_base_camera"`` / ``"_T_tcp_board"``."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ResultFileError(f"calibration file {path} does not exist; run `rovid calibrate` to make it") from e
    except json.JSONDecodeError as e:
        raise ResultFileError(f"calibration file {path} is not valid JSON ({e}); run `rovid calibrate` again") from e
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ResultFileError(f"{path} is not a rovid calibration file (format {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise ResultFileError(f"{path} has calibration format version {doc.get('version')!r}; this rovid reads "
                              f"version {VERSION}: run `rovid calibrate` again")
    doc["_T_base_camera"] = pose_from_dict(doc.get("T_base_camera"), f"{path}: T_base_camera")
    doc["_T_tcp_board"] = pose_from_dict(doc.get("T_tcp_board"), f"{path}: T_tcp_board")
    return doc
