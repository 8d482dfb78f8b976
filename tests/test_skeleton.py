"""The skeleton under the stroke graph: thin() against a plain pixel-by-pixel reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rovid.keypoints import _REDUNDANT, _ZS1, _ZS2, thin, thin_all

NEIGHBOURS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))  # N, NE, ... NW: bit 0..7


def _code(m: np.ndarray, y: int, x: int) -> int:
    return sum(int(m[y + dy, x + dx]) << bit for bit, (dy, dx) in enumerate(NEIGHBOURS))


def reference_thin(mask: np.ndarray) -> np.ndarray:
    """Zhang-Suen over the whole image, each sub-iteration deciding from the image as it was
    before it, then the redundant corner pixels dropped one by one in raster order."""
    m = mask.astype(np.uint8).copy()
    h, w = m.shape
    changed = True
    while changed:
        changed = False
        for lut in (_ZS1, _ZS2):
            kill = [(y, x) for y in range(1, h - 1) for x in range(1, w - 1) if m[y, x] and lut[_code(m, y, x)]]
            for y, x in kill:
                m[y, x] = 0
            changed |= bool(kill)
    for y in range(1, h - 1):
        for x in range(1, w - 1):
            if m[y, x] and _REDUNDANT[_code(m, y, x)]:
                m[y, x] = 0
    return m


def _strokes(seed: int) -> np.ndarray:
    """A 0/1 mask of a few random thick lines, rings and dots, with a zero border."""
    rng = np.random.default_rng(seed)
    m = np.zeros((60, 80), np.uint8)
    for _ in range(3):
        kind = rng.integers(3)
        p, q = rng.integers(6, 54, 2), rng.integers(6, 54, 2)
        width = int(rng.integers(1, 9))
        if kind == 0:
            cv2.line(m, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 1, width)
        elif kind == 1:
            cv2.circle(m, (int(p[0]), int(p[1])), int(rng.integers(6, 16)), 1, width)
        else:
            cv2.circle(m, (int(p[0]), int(p[1])), width, 1, -1)
    m[:2], m[-2:], m[:, :2], m[:, -2:] = 0, 0, 0, 0
    return m


@pytest.mark.parametrize("seed", range(12))
def test_thin_matches_the_pixel_by_pixel_reference(seed: int) -> None:
    mask = _strokes(seed)
    assert np.array_equal(thin(mask), reference_thin(mask))


def test_skeleton_of_a_thick_line_is_one_pixel_wide_and_as_long() -> None:
    mask = np.zeros((40, 120), np.uint8)
    cv2.line(mask, (10, 20), (110, 20), 1, 9)
    skel = thin(mask)
    ys, xs = np.nonzero(skel)
    assert set(ys.tolist()) == {20}
    assert xs.min() <= 14 and xs.max() >= 106
    assert np.all(mask[ys, xs])


def test_thin_all_equals_thinning_each_mask_alone() -> None:
    masks = [_strokes(s)[: 30 + 5 * s, : 40 + 7 * s] for s in range(5)]
    for m in masks:
        m[-2:], m[:, -2:] = 0, 0
    together = thin_all(masks)
    assert len(together) == len(masks)
    for m, skel in zip(masks, together):
        assert skel.shape == m.shape
        assert np.array_equal(skel, thin(m))
