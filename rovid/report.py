"""A job report a person can check at a glance: PNGs and JSON in one folder.

- ``sketch_keypoints.png``: the sketch with the detected keypoints drawn on it;
- ``executed_path.png``: the camera view with the executed TCP path projected onto it;
- ``trajectory_top.png``: a top-down plot (base frame, metres) of drawn and executed paths;
- ``plan.json`` (task, steps, program, planner) and ``report.json`` (everything, timings in ms).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rovid.keypoints_cli import draw_overlay
from rovid.pipeline import JobResult
from rovid.targets import ArrowTargets, CircleTargets

PLOT_SIZE = 560  # px
PLOT_MARGIN = 50  # px


def write_report(out: Path, sketch: np.ndarray, result: JobResult, summary: dict[str, Any]) -> dict[str, str]:
    """Write the report files into ``out``; returns their paths by kind."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"sketch": out / "sketch.png", "keypoints": out / "sketch_keypoints.png"}
    _png(files["sketch"], sketch)
    if result.instruction is not None:
        _png(files["keypoints"], draw_overlay(sketch, result.instruction))
    else:
        del files["keypoints"]
    if result.view is not None and result.paths:
        files["executed_path"] = out / "executed_path.png"
        _png(files["executed_path"], _path_on_image(sketch, result))
        files["trajectory"] = out / "trajectory_top.png"
        _png(files["trajectory"], _top_down_plot(result))
    if result.plan is not None:
        files["plan"] = out / "plan.json"
        files["plan"].write_text(json.dumps(result.plan.to_dict(), indent=2) + "\n")
    files["report"] = out / "report.json"
    paths = {k: str(v) for k, v in files.items()}
    files["report"].write_text(json.dumps({**summary, "files": paths}, indent=2, default=_jsonable) + "\n")
    return paths


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _png(path: Path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _path_on_image(image: np.ndarray, result: JobResult) -> np.ndarray:
    """The first arm's measured TCP path, projected into the view, in cyan."""
    out = image.copy()
    view = result.view
    arm = view.arm if view is not None else ""
    path = np.array(result.paths.get(arm, []))
    if view is None or len(path) < 2:
        return out
    px = view.project_many(path)
    px = px[np.all(np.isfinite(px), axis=1)]
    cv2.polylines(out, [np.round(px).astype(np.int32)], False, (0, 255, 255), 2, cv2.LINE_AA)
    cv2.putText(out, "executed TCP path", (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 255), 2, cv2.LINE_AA)
    return out


def _top_down_plot(result: JobResult) -> np.ndarray:
    """x (forward) up, y (left) to the left, like the arm's own view of its table."""
    arm = result.view.arm if result.view is not None else next(iter(result.paths))
    executed = np.array(result.paths.get(arm, []))[:, :2] if result.paths.get(arm) else np.zeros((0, 2))
    drawn = [np.array([k.point[:2] for k in s.path]) for st in result.targets.get(arm, ()) for s in st.symbols
             if isinstance(s, ArrowTargets)]
    marks = [s.center.point[:2] for st in result.targets.get(arm, ()) for s in st.symbols if isinstance(s, CircleTargets)]
    pts = np.vstack([executed, *drawn, *(np.array(marks).reshape(-1, 2),)]) if len(executed) or drawn or marks else np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - 0.05, pts.max(axis=0) + 0.05
    scale = (PLOT_SIZE - 2 * PLOT_MARGIN) / max(float(np.max(hi - lo)), 1e-3)
    img = np.full((PLOT_SIZE, PLOT_SIZE, 3), 255, np.uint8)

    def to_px(xy: np.ndarray) -> np.ndarray:
        u = PLOT_MARGIN + (hi[1] - xy[..., 1]) * scale
        v = PLOT_MARGIN + (hi[0] - xy[..., 0]) * scale
        return np.round(np.stack([u, v], axis=-1)).astype(np.int32)

    _grid(img, lo, hi, to_px)
    for d in drawn:
        cv2.polylines(img, [to_px(d)], False, (0, 170, 80), 2, cv2.LINE_AA)
    for m in marks:
        cv2.circle(img, tuple(to_px(np.asarray(m))), 8, (0, 170, 80), 2, cv2.LINE_AA)
    if len(executed) > 1:
        cv2.polylines(img, [to_px(executed)], False, (30, 90, 230), 1, cv2.LINE_AA)
    cv2.putText(img, "drawn (lifted to 3D)", (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 170, 80), 1, cv2.LINE_AA)
    cv2.putText(img, "executed TCP", (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 90, 230), 1, cv2.LINE_AA)
    cv2.putText(img, f"top-down, {arm} base frame: x up, y left [m]", (10, PLOT_SIZE - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (60, 60, 60), 1, cv2.LINE_AA)
    return img


def _grid(img: np.ndarray, lo: np.ndarray, hi: np.ndarray, to_px: Any) -> None:
    step = 0.05 if float(np.max(hi - lo)) < 0.6 else 0.1
    for axis in (0, 1):
        for val in np.arange(np.ceil(lo[axis] / step) * step, hi[axis], step):
            a, b = np.array(lo, float), np.array(hi, float)
            a[axis] = b[axis] = val
            p0, p1 = to_px(a), to_px(b)
            cv2.line(img, tuple(p0), tuple(p1), (225, 225, 225), 1)
            label_at = tuple(p0 + ([3, -3] if axis == 0 else [3, 14]))
            cv2.putText(img, f"{val:.2f}", label_at, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (120, 120, 120), 1, cv2.LINE_AA)
