"""Which corner of a filled (triangle) arrowhead is its tip: a small learned scorer.

A filled head is read as the enclosing triangle of its ink; its shaft's skeleton joins the
triangle's blob at some point (the join). Each corner gets a score, a fixed linear function
of scale-free features, and the best-scoring corner is the tip:

  far:  the corner's distance from the join, over the triangle's mean side. The shaft meets
        the triangle at its base, so the tip is usually the corner farthest from the join;
        when the shaft bends sharply just before a nearly equilateral head it joins at a
        base corner and the other two corners are about equally far.
  bend: how well the corner fits a shaft that keeps curving as it did: the cosine between
        the corner's axis (from the middle of the opposite side to the corner, the way a
        head with that tip points) and the tangent at the corner of the circle through the
        shaft's far end, the join and the corner.

Where the runner-up corner scores within TIP_MIN_MARGIN of the best (a nearly equilateral
head whose shaft joins it at a base corner: the other two corners are about equally far and
fit a shaft curving on about as well), the best is wrong too often to bet on: on the
training corners of seeds 100000-100059 (4,057 triangles) it was the tip 20 times in 38
below the margin, 4,013 times in 4,019 above it. There the tip is put between the two
(tip_point): half a side from either, never a side off.

The keypoint module asks for a tip only where the head fills its enclosing triangle
(keypoints.FILLED_HEAD_MIN_FILL); a small V closed up by a wide pen fills less, and its shaft
may join it at the tip. TIP_COEFFICIENTS were fitted (fit_coefficients) on the corners
harvested (harvest) from synthetic Geometric sketches drawn with seeds the benchmark never
uses; retrain() redoes that, deterministically. Pixels throughout.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

TIP_FEATURES = ("far", "bend")
# fitted by retrain() (seeds 100000-100039, 60 sketches each); one weight per TIP_FEATURES entry
TIP_COEFFICIENTS = np.array([9.70, 2.62])

TRAIN_SEEDS = range(100000, 100040)  # seeds of the synthetic sketches retrain() learns from
TRAIN_CASES = 60  # sketches per seed
LABEL_MAX_SIDES = 0.35  # a harvested triangle is labelled only when a true tip is this near a corner (mean sides)
RIDGE = 1e-3  # L2 penalty of the fit, per harvested triangle


def _circle_tangent(start: tuple[float, float], join: tuple[float, float], corner: tuple[float, float]) -> tuple[float, float]:
    """Unit tangent at corner of the circle through the three points, pointing the way a path
    along it from start through join goes on at corner (the line from start where the
    points are nearly collinear)."""
    ax, ay = start[0] - corner[0], start[1] - corner[1]
    bx, by = join[0] - corner[0], join[1] - corner[1]
    d = 2.0 * (ax * by - ay * bx)
    aa, bb = ax * ax + ay * ay, bx * bx + by * by
    if abs(d) < 1e-6 * (aa + bb):
        tx, ty = -ax, -ay
    else:  # perpendicular to the radius at the corner (the centre is (cx, cy) from it)
        cx, cy = (by * aa - ay * bb) / d, (ax * bb - bx * aa) / d
        tx, ty = cy, -cx
    norm = max(math.hypot(tx, ty), 1e-9)
    sign = -1.0 if tx * bx + ty * by > 0 else 1.0  # away from join
    return sign * tx / norm, sign * ty / norm


def corner_features(verts: np.ndarray, shaft: np.ndarray) -> np.ndarray:
    """(3, len(TIP_FEATURES)) features of a triangle's corners (verts (3, 2)); shaft is the
    shaft's skeleton (N, 2), starting where it joins the head."""
    p = [(float(x), float(y)) for x, y in verts]
    join, start = (float(shaft[0, 0]), float(shaft[0, 1])), (float(shaft[-1, 0]), float(shaft[-1, 1]))
    side = max(sum(math.dist(p[k], p[k - 1]) for k in range(3)) / 3.0, 1e-9)
    out = np.zeros((3, len(TIP_FEATURES)))
    for k, (x, y) in enumerate(p):
        (x1, y1), (x2, y2) = p[(k + 1) % 3], p[(k + 2) % 3]
        ux, uy = x - (x1 + x2) / 2.0, y - (y1 + y2) / 2.0  # the axis of a head with its tip here
        tx, ty = _circle_tangent(start, join, (x, y))
        out[k] = (math.dist((x, y), join) / side, (tx * ux + ty * uy) / max(math.hypot(ux, uy), 1e-9))
    return out


TIP_MIN_MARGIN = 0.5  # a score margin below which the best corner is no safe bet (see the module docstring)


def corner_scores(verts: np.ndarray, shaft: np.ndarray, coefficients: np.ndarray = TIP_COEFFICIENTS) -> np.ndarray:
    """(3,) scores of the corners of verts (3, 2) as the head's tip (higher is likelier)."""
    return corner_features(verts, shaft) @ coefficients


def tip_corner(verts: np.ndarray, shaft: np.ndarray, coefficients: np.ndarray = TIP_COEFFICIENTS) -> int:
    """Index of the corner of verts (3, 2) that is the head's tip."""
    return int(np.argmax(corner_scores(verts, shaft, coefficients)))


def tip_point(verts: np.ndarray, shaft: np.ndarray) -> np.ndarray:
    """The head's tip (px): its best-scoring corner, or the midpoint of the two best where
    they score within TIP_MIN_MARGIN of each other."""
    scores = corner_scores(verts, shaft)
    best, second = np.argsort(-scores)[:2]
    if scores[best] - scores[second] < TIP_MIN_MARGIN:
        return (verts[best] + verts[second]) / 2.0
    return verts[best].astype(np.float64)


# ---------------------------------------------------------------- training


def harvest(seeds: Iterable[int], cases: int) -> tuple[np.ndarray, np.ndarray]:
    """Corner features (M, 3, F) and the true tip's corner (M,) of every filled triangle whose
    tip the keypoint pipeline asks for while it reads `cases` synthetic Geometric benchmark
    sketches per seed (on procedural backgrounds); a triangle with no true tip near a corner
    (a tail dot read as a head) is left out. The pipeline runs as it is, with corner_scores and
    parse_component wrapped to note each triangle and the crop it lies in."""
    import sys
    from unittest import mock

    import rovid.keypoints as kp
    from rovid.instruction import KeypointError
    from rovid.keypoints_bench import _items, make_case
    from rovid.sketch_synth import ProceduralClutter, Style

    offsets: list[np.ndarray] = []  # of the crop being parsed, in image pixels
    seen: list[tuple[np.ndarray, np.ndarray]] = []  # (corners in image pixels, features)
    real_scores, real_parse = corner_scores, kp.parse_component

    def parse(comp: np.ndarray, offset: np.ndarray, *args, **kwargs):
        offsets.append(offset)
        return real_parse(comp, offset, *args, **kwargs)

    def record(verts: np.ndarray, shaft: np.ndarray, coefficients: np.ndarray = TIP_COEFFICIENTS) -> np.ndarray:
        seen.append((verts + offsets[-1], corner_features(verts, shaft)))
        return real_scores(verts, shaft, coefficients)

    X, y = [], []
    backgrounds = [ProceduralClutter()]
    with mock.patch.object(kp, "parse_component", parse), mock.patch.object(sys.modules[__name__], "corner_scores", record):
        for seed in seeds:
            for i in range(cases):
                sketch = make_case(i, Style.GEOMETRIC, backgrounds, seed)
                seen.clear()
                try:
                    kp.extract(sketch.image)
                except KeypointError:
                    pass
                tips = [it.points["head"] for it in _items(sketch.truth) if "head" in it.points]
                for verts, features in seen:
                    label = _label(verts, tips)
                    if label is not None:
                        X.append(features)
                        y.append(label)
    return np.array(X).reshape(-1, 3, len(TIP_FEATURES)), np.array(y, int)


def _label(verts: np.ndarray, tips: list[np.ndarray]) -> int | None:
    """The corner nearest a true tip, when one lies within LABEL_MAX_SIDES mean sides of it."""
    if not tips:
        return None
    side = sum(float(np.linalg.norm(verts[k] - verts[k - 1])) for k in range(3)) / 3.0
    d = np.array([[float(np.linalg.norm(v - t)) for t in tips] for v in verts])
    k = int(np.argmin(d.min(axis=1)))
    return k if d[k].min() <= LABEL_MAX_SIDES * side else None


def fit_coefficients(X: np.ndarray, y: np.ndarray, ridge: float = RIDGE, iters: int = 30) -> np.ndarray:
    """Weights w maximising the (ridge-penalised) likelihood of the softmax over each
    triangle's corners, P(corner k) ~ exp(X[k] @ w), by Newton's method."""
    n, _, f = X.shape
    w = np.zeros(f)
    for _ in range(iters):
        s = X @ w
        p = np.exp(s - s.max(axis=1, keepdims=True))
        p /= p.sum(axis=1, keepdims=True)
        mean = (p[..., None] * X).sum(axis=1)
        grad = (X[np.arange(n), y] - mean).sum(axis=0) - ridge * n * w
        dev = X - mean[:, None, :]
        hess = -np.einsum("nk,nki,nkj->ij", p, dev, dev) - ridge * n * np.eye(f)
        step = np.linalg.solve(hess, grad)
        w -= step
        if float(np.abs(step).max()) < 1e-8:
            break
    return w


def accuracy(X: np.ndarray, y: np.ndarray, coefficients: np.ndarray = TIP_COEFFICIENTS) -> float:
    """Fraction of harvested triangles whose best-scoring corner is the true tip."""
    return float(np.mean(np.argmax(X @ coefficients, axis=1) == y)) if len(y) else 0.0


def retrain(seeds: Iterable[int] = TRAIN_SEEDS, cases: int = TRAIN_CASES) -> np.ndarray:
    """Coefficients fitted afresh on the synthetic corners of the given seeds (TIP_COEFFICIENTS
    are retrain()'s, rounded)."""
    return fit_coefficients(*harvest(seeds, cases))
