"""Pen strokes and their exact rasterisation, shared by the synthesiser and the keypoint parser.

A stroke is a centreline polyline with a width per point; it is rasterised as the union of
discs along the line (or a filled polygon), at 4x supersampling area-averaged down, so its
edges are anti-aliased the way a drawing app renders them.

Pixels: x right, y down, origin at the top-left corner of the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import cv2
import numpy as np

from rovid.instruction import RGB

SUPERSAMPLE = 4  # anti-aliasing: strokes are drawn at 4x and area-averaged down


@dataclass(frozen=True)
class StrokePath:
    """One pen stroke: centreline points (N, 2), widths (N,) and times (N,) in seconds.

    filled: the closed polygon through the points is filled (Geometric arrowheads).
    """

    points: np.ndarray
    widths: np.ndarray
    times: np.ndarray
    color: RGB
    filled: bool = False

    def to_json(self) -> dict[str, Any]:
        pts = [[round(float(x), 2), round(float(y), 2), round(float(t), 4)]
               for (x, y), t in zip(self.points, self.times)]
        out: dict[str, Any] = {"color": list(self.color), "width": round(float(np.mean(self.widths)), 2), "points": pts}
        if self.filled:
            out["fill"] = True
        return out


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` pixels of arc length along a polyline, both ends included."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return pts.copy()
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return pts[:1].copy()
    n = max(1, int(round(s[-1] / spacing)))
    targets = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(targets, s, pts[:, 0]), np.interp(targets, s, pts[:, 1])], axis=1)


def _stroke_alpha(stroke: StrokePath, shape: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """Coverage (0..1) of one stroke over its bounding box, and the box's top-left pixel."""
    h, w = shape
    pad = float(stroke.widths.max()) / 2 + 2
    x0 = int(max(0, math.floor(stroke.points[:, 0].min() - pad)))
    y0 = int(max(0, math.floor(stroke.points[:, 1].min() - pad)))
    x1 = int(min(w, math.ceil(stroke.points[:, 0].max() + pad)))
    y1 = int(min(h, math.ceil(stroke.points[:, 1].max() + pad)))
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 0), np.float32), (0, 0)
    ss = SUPERSAMPLE
    canvas = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
    fix = 16  # cv2 sub-pixel shift of 4 bits
    pts = ((stroke.points - [x0, y0]) * ss - 0.5) * fix
    if stroke.filled:
        cv2.fillPoly(canvas, [np.round(pts).astype(np.int32)], 255, cv2.LINE_8, 4)
    else:
        dense = resample_polyline(stroke.points, 0.4)
        widths = np.interp(np.linspace(0, 1, len(dense)), np.linspace(0, 1, len(stroke.widths)), stroke.widths)
        dense_pts = np.round(((dense - [x0, y0]) * ss - 0.5) * fix).astype(np.int64)
        for (cx, cy), wd in zip(dense_pts, widths):
            cv2.circle(canvas, (int(cx), int(cy)), int(round(wd / 2 * ss * fix)), 255, -1, cv2.LINE_8, 4)
    small = cv2.resize(canvas, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) / 255.0, (x0, y0)


def render_layer(strokes: Sequence[StrokePath], width: int, height: int, opacity: float = 1.0) -> np.ndarray:
    """The sketch alone as an RGBA uint8 layer (straight alpha), strokes in drawing order."""
    color = np.zeros((height, width, 3), np.float32)
    alpha = np.zeros((height, width), np.float32)
    for stroke in strokes:
        a, (x0, y0) = _stroke_alpha(stroke, (height, width))
        if a.size == 0:
            continue
        sl = np.s_[y0:y0 + a.shape[0], x0:x0 + a.shape[1]]
        a = a * opacity
        new_alpha = a + alpha[sl] * (1 - a)
        premult = np.asarray(stroke.color, np.float32) * a[..., None] + color[sl] * (alpha[sl] * (1 - a))[..., None]
        color[sl] = premult / np.maximum(new_alpha, 1e-6)[..., None]
        alpha[sl] = new_alpha
    return np.dstack([np.clip(color + 0.5, 0, 255), np.clip(alpha * 255 + 0.5, 0, 255)]).astype(np.uint8)
