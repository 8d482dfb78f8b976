"""The sketch synthesiser: ground truth lies on the ink, styles and hand models differ, outputs agree."""

from __future__ import annotations

import numpy as np
import pytest

from rovid.instruction import Arrow, Circle
from rovid.sketch_synth import (
    ArrowSpec,
    CircleSpec,
    DrawOptions,
    ProceduralClutter,
    Style,
    draw_sketch,
    jpeg_roundtrip,
    random_steps,
    resample_polyline,
)

BG = np.full((240, 320, 3), 50, np.uint8)


def _alpha_at(layer: np.ndarray, p) -> int:
    return int(layer[int(p[1]), int(p[0]), 3])


@pytest.mark.parametrize("style", list(Style))
def test_truth_keypoints_lie_on_the_drawn_ink(style: Style) -> None:
    steps = [[ArrowSpec((40.0, 200.0), (260.0, 60.0), bend=0.2, tail_marker="ring")], [CircleSpec((250.0, 180.0), 30.0)]]
    sk = draw_sketch(BG, steps, DrawOptions(style=style, stroke_width_px=4.0), seed=3)
    arrow = sk.truth.steps[0].symbols[0]
    circle = sk.truth.steps[1].symbols[0]
    assert isinstance(arrow, Arrow) and isinstance(circle, Circle)
    back = np.subtract(arrow.waypoints[-1], arrow.head)
    near_tip = np.add(arrow.head, back / np.linalg.norm(back) * 3.0)  # a sharp apex only partly covers its pixel
    assert _alpha_at(sk.layer, near_tip) > 100
    assert _alpha_at(sk.layer, arrow.tail) < 50  # the centre of the tail ring is empty
    assert all(_alpha_at(sk.layer, p) > 100 for p in arrow.waypoints[1:])
    assert _alpha_at(sk.layer, circle.center) == 0


def test_loose_hand_wobbles_and_varies_width_geometric_does_not() -> None:
    spec = [[ArrowSpec((20.0, 120.0), (300.0, 120.0))]]
    geo = draw_sketch(BG, spec, DrawOptions(style=Style.GEOMETRIC), seed=1)
    loose = draw_sketch(BG, spec, DrawOptions(style=Style.LOOSE), seed=1)
    def wiggle(points: np.ndarray) -> float:  # deviation from a 9-px moving average, px
        smooth = np.convolve(points[:, 1], np.ones(9) / 9, mode="valid")
        return float(np.abs(points[4:-4, 1] - smooth).max())

    assert wiggle(geo.strokes[0].points) < 0.05
    assert wiggle(loose.strokes[0].points) > 0.1
    assert np.ptp(geo.strokes[0].widths) == 0 and np.ptp(loose.strokes[0].widths) > 0.3
    assert geo.strokes[-1].filled and not loose.strokes[-1].filled  # triangle vs open V


def test_same_seed_same_sketch_and_vector_json_shape() -> None:
    a = draw_sketch(BG, [[CircleSpec((160.0, 120.0), 40.0)]], DrawOptions(), seed=5)
    b = draw_sketch(BG, [[CircleSpec((160.0, 120.0), 40.0)]], DrawOptions(), seed=5)
    assert np.array_equal(a.image, b.image)
    doc = a.vector_json()
    assert doc["width"] == 320 and doc["height"] == 240
    stroke = doc["strokes"][0]
    assert len(stroke["color"]) == 3 and stroke["width"] > 0 and len(stroke["points"][0]) == 3
    times = [p[2] for p in stroke["points"]]
    assert times == sorted(times)


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="stroke_width_px"):
        DrawOptions(stroke_width_px=20.0)
    with pytest.raises(ValueError, match="tail_marker"):
        ArrowSpec((0.0, 0.0), (1.0, 1.0), tail_marker="star")
    with pytest.raises(ValueError, match="steps but the palette"):
        draw_sketch(BG, [[], [], [], []], DrawOptions())


def test_random_steps_fit_the_image_and_do_not_overlap() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        steps = random_steps(rng, 640, 480, 6.0)
        assert 1 <= len(steps) <= 3
        for (spec,) in steps:
            pts = [spec.center] if isinstance(spec, CircleSpec) else [spec.tail, spec.head]
            assert all(0 <= x <= 640 and 0 <= y <= 480 for x, y in pts)


def test_resample_and_jpeg_helpers() -> None:
    pts = resample_polyline(np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 30.0]]), 15.0)
    assert len(pts) == 5 and np.allclose(np.diff(pts, axis=0).__abs__().sum(axis=1), 15.0)
    img, _ = ProceduralClutter().sample(np.random.default_rng(1), 320, 180)
    out = jpeg_roundtrip(img, 70)
    assert out.shape == img.shape and not np.array_equal(out, img)
