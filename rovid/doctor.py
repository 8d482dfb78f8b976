"""``rovid doctor``: connect to every device of a cell, read once, report health."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from drivers.arm import Arm
from drivers.camera import Camera
from drivers.cell import Cell
from drivers.errors import DriverError
from drivers.poses import matrix_to_quat

log = logging.getLogger(__name__)
FPS_FRAMES = 3  # frames read per camera to measure the frame rate


def check_arm(arm: Arm) -> dict[str, Any]:
    """Connect, read one state; never raises for a device problem."""
    report: dict[str, Any] = {"name": arm.name, "model": arm.info.model, "connected": False,
                              "q": None, "tcp_pose": None, "fault": None}
    try:
        arm.connect()
        state = arm.read_state()
    except DriverError as e:
        report["error"] = str(e)
        return report
    report.update(
        connected=True,
        q=[round(float(v), 5) for v in state.q],
        tcp_pose={"xyz": [round(float(v), 5) for v in state.tcp_position],
                  "quat_xyzw": [round(float(v), 6) for v in matrix_to_quat(state.tcp_pose[:3, :3])]},
        fault=None if state.fault_code == 0 else {"code": state.fault_code, "message": state.fault_message},
    )
    return report


def check_camera(camera: Camera) -> dict[str, Any]:
    """Connect, read a few frames; report intrinsics, valid depth share and frame rate."""
    report: dict[str, Any] = {"name": camera.name, "serial": camera.serial, "connected": False}
    try:
        camera.connect()
        frames, t0 = [], time.monotonic()
        for _ in range(FPS_FRAMES):
            frames.append(camera.read(timeout=2.0))
        elapsed = time.monotonic() - t0
    except DriverError as e:
        report["error"] = str(e)
        return report
    k = camera.intrinsics
    report.update(
        connected=True, width=k.width, height=k.height, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy,
        depth_valid_ratio=round(float(np.mean([f.depth_valid_ratio for f in frames])), 4),
        fps=round(FPS_FRAMES / elapsed, 2),
    )
    return report


def run_doctor(cell: Cell) -> dict[str, Any]:
    """Check every arm then every camera; ``ok`` is true when all connected without fault."""
    try:
        arms = [check_arm(a) for a in cell.arms.values()]
        cameras = [check_camera(c) for c in cell.cameras.values()]
    finally:
        cell.close()
    ok = all(a["connected"] and a["fault"] is None for a in arms) and all(c["connected"] for c in cameras)
    return {"ok": ok, "cell": cell.name, "arms": arms, "cameras": cameras}


def print_report(report: dict[str, Any]) -> None:
    """The health table for people."""
    from rovid.console import print_table

    rows = []
    for a in report["arms"]:
        status = "ok" if a["connected"] and a["fault"] is None else (a.get("error") or f"FAULT {a['fault']}")
        where = "" if a["tcp_pose"] is None else "tcp " + " ".join(f"{v:+.3f}" for v in a["tcp_pose"]["xyz"]) + " m"
        rows.append(["arm", a["name"], a["model"], status, where])
    for c in report["cameras"]:
        status = "ok" if c["connected"] else c.get("error", "unreachable")
        detail = "" if not c["connected"] else (
            f"{c['width']}x{c['height']} fx {c['fx']:.1f} depth valid {c['depth_valid_ratio']:.1%} {c['fps']:.1f} fps")
        rows.append(["camera", c["name"], c["serial"], status, detail])
    print_table(["device", "name", "model/serial", "status", "reading"], rows)
    print(f"\ncell {report['cell']}: {'all devices healthy' if report['ok'] else 'PROBLEMS FOUND'}")
