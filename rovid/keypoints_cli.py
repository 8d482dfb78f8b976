"""`rovid keypoints IMAGE` and `rovid bench keypoints`: parsers and runners for rovid.cli."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from rovid.instruction import Arrow, Circle, Instruction, KeypointError
from rovid.keypoints import KeypointConfig, extract, load_masks
from rovid.keypoints_bench import FORMS, run_bench


def add_keypoints_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("keypoints", help="extract RoVI keypoints from a sketch (PNG/JPEG or stroke JSON)")
    p.add_argument("image", type=Path, help="camera frame with a sketch, RGBA sketch layer, or vector-stroke JSON")
    p.add_argument("--json", action="store_true", help="print the Instruction as JSON")
    p.add_argument("--overlay", type=Path, metavar="OUT.png", help="write the image with the keypoints drawn on it")
    p.add_argument("--spacing", type=float, default=15.0, help="waypoint spacing along shafts, px (default 15)")
    return p


def run_keypoints(args: argparse.Namespace) -> int:
    """0 on success (warnings included), 2 when the sketch could not be parsed."""
    try:
        ins = extract(args.image, KeypointConfig(waypoint_spacing_px=args.spacing))
    except KeypointError as e:
        if args.json:
            print(json.dumps({"error": e.code, "message": str(e), "region": e.region.to_list() if e.region else None}))
        else:
            print(f"error ({e.code}): {e}", file=sys.stderr)
        return 2
    if args.overlay is not None:
        cv2.imwrite(str(args.overlay), cv2.cvtColor(draw_overlay(_base_image(args.image, ins), ins), cv2.COLOR_RGB2BGR))
    print(json.dumps(ins.to_dict()) if args.json else format_table(ins))
    return 0


def _base_image(path: Path, ins: Instruction) -> np.ndarray:
    """The input as RGB to draw on: the frame itself, or white under a layer or strokes."""
    if path.suffix.lower() != ".json":
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is not None and img.ndim == 3:
            if img.shape[2] == 4:
                a = img[..., 3:4].astype(np.float32) / 255.0
                img = (img[..., :3] * a + 255 * (1 - a)).astype(np.uint8)
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    masks = load_masks(path)
    canvas = np.full((ins.height, ins.width, 3), 255, np.uint8)
    for m in masks.masks.values():
        canvas[m > 0] = (160, 160, 160)
    return canvas


def draw_overlay(rgb: np.ndarray, ins: Instruction) -> np.ndarray:
    """The image with tails (rings), waypoints (dots), heads (arrows), centres and step numbers."""
    out = rgb.copy()
    for step in ins.steps:
        for sym in step.symbols:
            if isinstance(sym, Circle):
                _draw_circle(out, sym, step.step)
            else:
                _draw_arrow(out, sym, step.step)
    for w in ins.warnings:
        r = w.region
        cv2.rectangle(out, (r.x0, r.y0), (r.x1, r.y1), (255, 0, 0), 2)
        cv2.putText(out, w.code, (r.x0, max(12, r.y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 0, 0), 1, cv2.LINE_AA)
    return out


def _ip(p: tuple[float, float]) -> tuple[int, int]:
    return int(round(p[0])), int(round(p[1]))


def _label(img: np.ndarray, text: str, at: tuple[float, float]) -> None:
    x, y = _ip(at)
    for color, thick in (((0, 0, 0), 4), ((255, 255, 255), 1)):
        cv2.putText(img, text, (x + 6, y - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.55, color, thick, cv2.LINE_AA)


def _draw_arrow(img: np.ndarray, a: Arrow, step: int) -> None:
    pts = [_ip(p) for p in a.points]
    cv2.polylines(img, [np.array(pts, np.int32)], False, (0, 0, 0), 1, cv2.LINE_AA)
    for p in pts[1:-1]:
        cv2.circle(img, p, 2, (255, 255, 0), -1, cv2.LINE_AA)
    cv2.circle(img, pts[0], 5, (255, 255, 0), 2, cv2.LINE_AA)
    start = pts[-2] if len(pts) > 1 else pts[0]
    cv2.arrowedLine(img, start, pts[-1], (255, 0, 255), 2, cv2.LINE_AA, tipLength=0.5)
    cv2.drawMarker(img, pts[-1], (255, 0, 255), cv2.MARKER_CROSS, 10, 1)
    arm = f" arm {a.arm}" if a.arm else ""
    _label(img, f"{step}{arm}", a.tail)


def _draw_circle(img: np.ndarray, c: Circle, step: int) -> None:
    cv2.circle(img, _ip(c.center), int(round(c.radius)), (255, 255, 0), 1, cv2.LINE_AA)
    cv2.drawMarker(img, _ip(c.center), (255, 255, 0), cv2.MARKER_CROSS, 12, 2)
    if c.rotation is not None:
        _draw_arrow(img, c.rotation, step)
    arm = f" arm {c.arm}" if c.arm else ""
    _label(img, f"{step}{arm}", c.center)


def format_table(ins: Instruction) -> str:
    """A readable summary, one line per symbol."""
    lines = [f"{ins.width}x{ins.height} px, {len(ins.steps)} step(s)"]
    for step in ins.steps:
        for s in step.symbols:
            arm = f" arm {s.arm}" if s.arm else ""
            if isinstance(s, Arrow):
                lines.append(f"  step {step.step} {step.color:<6} arrow  tail ({s.tail[0]:.0f}, {s.tail[1]:.0f}) -> "
                             f"head ({s.head[0]:.0f}, {s.head[1]:.0f}), {len(s.waypoints)} waypoints{arm}, conf {s.confidence:.2f}")
            else:
                rot = "" if s.rotation is None else f", rotation arrow to ({s.rotation.head[0]:.0f}, {s.rotation.head[1]:.0f})"
                lines.append(f"  step {step.step} {step.color:<6} circle centre ({s.center[0]:.0f}, {s.center[1]:.0f}) "
                             f"r {s.radius:.0f}{rot}{arm}, conf {s.confidence:.2f}")
    lines += [f"  warning {w.code}: {w.message} at {w.region}" for w in ins.warnings]
    return "\n".join(lines)


def add_bench_keypoints_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("keypoints", help="benchmark keypoint extraction on seeded synthetic sketches")
    p.add_argument("--n", type=int, default=60, help="images per style (default 60)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fixed set (default 0)")
    p.add_argument("--form", choices=FORMS, default="frame",
                   help="input form: the camera frame with the sketch on it (default), the RGBA sketch layer alone, "
                        "or the vector strokes")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    return p


def run_bench_keypoints(args: argparse.Namespace) -> int:
    if args.n < 1:
        print(f"error: --n must be >= 1, got {args.n}", file=sys.stderr)
        return 2
    result = run_bench(args.n, args.seed, form=args.form)
    if args.json:
        print(json.dumps(result))
        return 0
    keys = ("tail_md_px", "head_md_px", "center_md_px", "waypoint_md_px", "map50", "symbol_recall",
            "symbol_precision", "step_order_accuracy", "arm_accuracy", "images_with_error")
    print(f"{'metric':<22}{'geometric':>12}{'loose':>12}")
    for k in keys:
        print(f"{k:<22}{_cell(result['geometric'][k]):>12}{_cell(result['loose'][k]):>12}")
    lat = result["latency_ms"]
    print(f"latency per 640x480 image, one core: p50 {lat['p50']} ms, p95 {lat['p95']} ms")
    print(f"backgrounds: {result['backgrounds']}; {args.n} images per style, seed {args.seed}, form {args.form}")
    return 0


def _cell(v: object) -> str:
    return "-" if v is None else f"{v}"
