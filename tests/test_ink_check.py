"""The learned check that a frame's symbol was drawn rather than read off an object of the
ink's hue (rovid/ink_check.py): its cues, its fit, its stored weights on held-out sketches,
and the benchmark cases it fixes."""

from __future__ import annotations

import math
from unittest import mock

import cv2
import numpy as np
import pytest

import rovid.keypoints as kp
from rovid import ink_check
from rovid.keypoints_bench import _items, _match, make_case
from rovid.sketch_synth import ArrowSpec, DrawOptions, Style, draw_sketch

GREEN = ((0, 230, 90),)


def _cues(mask: np.ndarray, rgb: np.ndarray, pen_half_width: float | None = None) -> dict[str, float]:
    comp = cv2.copyMakeBorder(mask, 3, 3, 3, 3, cv2.BORDER_CONSTANT, value=0)
    crop = cv2.copyMakeBorder(rgb, 3, 3, 3, 3, cv2.BORDER_REPLICATE)
    dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
    hw = kp.stroke_half_width(comp, dt) if pen_half_width is None else pen_half_width
    ys, xs = np.nonzero(comp & (dt >= hw))  # stand-in for the symbol's skeleton
    path = ink_check.path_cues(crop, comp, dt, hw, np.stack([xs, ys], axis=1).astype(float), GREEN)
    return dict(zip(ink_check.CUES[1:4] + ink_check.CUES[5:8], np.concatenate([ink_check.component_cues(comp, crop, dt, hw, None), path])))


def test_cues_tell_a_pen_stroke_from_a_shaded_block() -> None:
    rgb = np.full((120, 200, 3), 200, np.uint8)
    stroke = np.zeros((120, 200), np.uint8)
    cv2.line(stroke, (10, 60), (190, 60), 1, 5)
    rgb[stroke > 0] = GREEN[0]
    line = _cues(stroke, rgb)
    assert line["off_reference"] < 0.02 and line["spread"] < 0.01 and line["thick"] == 0.0
    assert line["other_ink"] == 0.0 and line["contrast"] > 0.5  # saturated green against mid grey

    block = np.zeros((120, 200), np.uint8)
    cv2.rectangle(block, (40, 20), (160, 100), 1, -1)
    rgb2 = np.full((120, 200, 3), 200, np.uint8)
    shade = np.linspace(0.6, 1.0, 81)[:, None, None]  # a lit face, darker towards its far edge
    rgb2[20:101, 40:161] = (np.array(GREEN[0]) * shade).astype(np.uint8)
    face = _cues(block, rgb2, pen_half_width=2.5)  # a "stroke" of a 5-px pen read across the block
    assert face["thick"] > 0.5 and face["spread"] > 0.05 and face["off_reference"] > line["off_reference"]


def _laid(colour: tuple[int, int, int], opacity: float, background: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 5 px anti-aliased stroke of colour laid at opacity over background: the frame, the
    ink mask and points along the stroke."""
    cover = np.zeros(background.shape[:2], np.float32)
    cv2.line(cover, (20, 60), (180, 70), 1.0, 5, cv2.LINE_AA)
    a = (cover * opacity)[..., None]
    rgb = np.round(a * np.array(colour, np.float32) + (1 - a) * background).astype(np.uint8)
    xs = np.arange(30.0, 171.0)
    return rgb, (cover > 0.2).astype(np.uint8), np.stack([xs, 60 + (xs - 20) / 16], axis=1)


def test_blend_residual_tells_ink_over_any_background_from_a_face_of_its_hue() -> None:
    rng = np.random.default_rng(0)
    wood = np.clip(np.array([170, 110, 60]) + rng.normal(0, 8, (120, 200, 3)), 0, 255).astype(np.float32)
    dark = np.full((120, 200, 3), (20, 60, 30), np.float32)
    for background in (wood, dark):
        for opacity in (0.85, 1.0):  # translucent ink lies on the line between its colour and the ground
            rgb, comp, pts = _laid(GREEN[0], opacity, background)
            assert ink_check.blend_residual(rgb, comp, 2.5, pts, GREEN) < 0.03
            assert ink_check.is_blended_ink(rgb, comp, 2.5, pts, GREEN)
    # the lit face of a green box: the ink's hue, but no blend of the ink with the wood around it
    rgb, comp, pts = _laid((40, 150, 40), 1.0, wood)
    assert ink_check.blend_residual(rgb, comp, 2.5, pts, GREEN) > ink_check.MAX_BLEND_RESIDUAL
    assert not ink_check.is_blended_ink(rgb, comp, 2.5, pts, GREEN)
    # a thinner pen is judged more loosely (JPEG's colour subsampling smears its blend): the
    # box's face passes there, and a dark olive face, further off every blend, does not
    assert ink_check.MAX_BLEND_RESIDUAL < ink_check.blend_residual(rgb, comp, 1.5, pts, GREEN) \
        <= ink_check.THIN_MAX_BLEND_RESIDUAL
    assert ink_check.is_blended_ink(rgb, comp, 1.5, pts, GREEN)
    rgb, comp, pts = _laid((40, 110, 30), 1.0, wood)
    assert ink_check.blend_residual(rgb, comp, 1.5, pts, GREEN) > ink_check.THIN_MAX_BLEND_RESIDUAL
    assert not ink_check.is_blended_ink(rgb, comp, 1.5, pts, GREEN)


def test_fit_recovers_a_known_logistic_model() -> None:
    rng = np.random.default_rng(3)
    X = np.column_stack([np.ones(6000), rng.normal(size=(6000, 3))])
    w = np.array([1.0, 2.0, -1.5, 0.0])
    y = (rng.random(6000) < 1.0 / (1.0 + np.exp(-(X @ w)))).astype(int)
    assert np.allclose(ink_check.fit(X, y), w, atol=0.2)


def test_stored_weights_keep_the_drawn_symbols_of_held_out_sketches() -> None:
    """Sketches drawn with seeds neither the fit nor the benchmark uses: the check keeps
    virtually every symbol the benchmark matches to a drawn one."""
    X, y = ink_check.harvest(range(200900, 200902), 20)
    assert len(y) >= 100 and y.sum() >= 0.95 * len(y)
    kept = np.array([ink_check.ink_probability(x) >= ink_check.MIN_INK_PROBABILITY for x in X])
    assert kept[y == 1].mean() >= 0.99


def test_exact_input_is_never_checked() -> None:
    sk = draw_sketch(np.full((480, 640, 3), 200, np.uint8), [[ArrowSpec((100.0, 400.0), (500.0, 300.0))]],
                     DrawOptions(stroke_width_px=5.0), seed=2)
    with mock.patch.object(ink_check, "is_ink", side_effect=AssertionError("a layer holds only ink")):
        (step,) = kp.extract(sk.layer).steps
    assert len(step.symbols) == 1


# Benchmark cases (default backgrounds) where an object of an ink's hue was read as a symbol of
# its own step, which the check drops: (seed, style, index). Seeds 18-29 were studied for this.
OBJECT_SYMBOL_CASES = [(20, "loose", 1), (20, "loose", 16), (24, "geometric", 28), (26, "loose", 49), (27, "geometric", 28)]


def _assert_dropped_by(check: str, backgrounds, seed: int, style: str, index: int) -> None:
    """A benchmark case reads an extra symbol while ink_check's `check` keeps everything, and
    exactly its true symbols with the check. (The keypoint module's own test for a block's
    face strip left beside another colour's stroke, which catches some of these first, is
    off: this is ink_check's test.)"""
    sk = make_case(index, Style(style), backgrounds, seed)
    truth = _items(sk.truth)
    with mock.patch.object(kp, "_is_face_sliver", return_value=False):
        with mock.patch.object(ink_check, check, return_value=True):
            unchecked = _items(kp.extract(sk.image))
        assert len(unchecked) > len(truth)  # the object's symbol, without the check
        checked = _items(kp.extract(sk.image))
    assert len(checked) == len(truth) == len(_match(truth, checked))


@pytest.mark.parametrize("seed,style,index", OBJECT_SYMBOL_CASES)
def test_object_read_as_a_symbol_is_dropped(bench_backgrounds, seed: int, style: str, index: int) -> None:
    _assert_dropped_by("is_ink", bench_backgrounds, seed, style, index)


# Benchmark cases where the face of a blue or green sim block (or a real object of the ink's
# hue), cut up by a stroke drawn across it, was read as a confident arrow of the ink's step:
# its colours are no blend of the ink with the ground around it. (seed, style, index)
# (Loose 8/52's face, next to a blue circle, read as the circle's rotation; since rotations
# must run around their circle it is a free arrow shorter than its head, dropped before this
# check.)
UNBLENDED_FACE_CASES = [(0, "loose", 28), (19, "loose", 16), (42, "geometric", 25)]


@pytest.mark.parametrize("seed,style,index", UNBLENDED_FACE_CASES)
def test_face_of_an_object_of_the_inks_hue_is_dropped(bench_backgrounds, seed: int, style: str, index: int) -> None:
    _assert_dropped_by("is_blended_ink", bench_backgrounds, seed, style, index)


# Benchmark cases where the anti-aliased rim of a red object read as a thin pink arrow or
# circle (an extra step): its colours lie 0.30-0.46 of full scale off every blend of the
# pink ink with the ground, further than a thin pen's stroke ever lies (0.23 at most over
# seeds 0-121). (seed, style, index)
THIN_UNBLENDED_CASES = [(23, "loose", 20), (35, "loose", 17), (17, "geometric", 38)]


@pytest.mark.parametrize("seed,style,index", THIN_UNBLENDED_CASES)
def test_a_red_objects_rim_read_as_a_thin_pink_symbol_is_dropped(bench_backgrounds, seed: int, style: str,
                                                                 index: int) -> None:
    sk = make_case(index, Style(style), bench_backgrounds, seed)
    truth = _items(sk.truth)
    with mock.patch.object(ink_check, "THIN_MAX_BLEND_RESIDUAL", math.inf):  # thin pens unjudged, as before
        assert len(_items(kp.extract(sk.image))) > len(truth)
    checked = _items(kp.extract(sk.image))
    assert len(checked) == len(truth) == len(_match(truth, checked))
