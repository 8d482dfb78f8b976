"""Keypoint pipeline pieces: fast component and chain tracing, colour splitting of same-hue
objects, unknown colours in camera frames, exact vector parsing, the synthesiser's digits."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import rovid.keypoints as kp
from rovid import sketch_synth, strokes
from rovid.instruction import DEFAULT_PALETTE, Arrow, Circle, Palette, PaletteEntry
from rovid.keypoints_bench import make_case
from rovid.sketch_synth import ArrowSpec, CircleSpec, DrawOptions, FolderBackgrounds, ProceduralClutter, Style, draw_sketch

REAL_SCENES = Path(__file__).resolve().parents[1].parent / "shared" / "real_scenes"


def _arrows(ins) -> list[Arrow]:
    return [s for st in ins.steps for s in st.symbols if isinstance(s, Arrow)]


def _sketch(style: Style, width: float, seed: int = 3):
    steps = [[ArrowSpec((80.0, 400.0), (520.0, 120.0), bend=0.2, tail_marker="ring")],
             [ArrowSpec((300.0, 60.0), (600.0, 260.0), bend=-0.1, tail_marker="dot", arm=1)],
             [CircleSpec((200.0, 170.0), 45.0, rotation_deg=100.0), ArrowSpec((420.0, 420.0), (600.0, 400.0))]]
    bg = ProceduralClutter().sample(np.random.default_rng(seed), 640, 480)[0]
    return draw_sketch(bg, steps, DrawOptions(style=style, stroke_width_px=width), seed=seed, jpeg_quality=80)


# ---------------------------------------------------------------- components and chains


def test_ink_components_match_full_image_labelling() -> None:
    sk = _sketch(Style.LOOSE, 5.0)
    mask = kp.load_masks(sk.image).masks["green"]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    expected = sorted((int(x), int(y), int(w), int(h), int(a)) for x, y, w, h, a in stats[1:] if a >= 20)
    found = sorted((x, y, w, h, int(c.sum())) for x, y, w, h, c in kp.ink_components(mask, 20))
    assert found == expected


@pytest.mark.parametrize("style", list(Style))
def test_chain_tracing_agrees_with_the_pixel_walk(style: Style, monkeypatch: pytest.MonkeyPatch) -> None:
    sk = _sketch(style, 6.0)
    comps = [c for m in kp.load_masks(sk.layer).masks.values() for *_, c in kp.ink_components(m, 20)]
    assert len(comps) >= 3

    def graph(comp: np.ndarray) -> list[tuple[tuple[int, int], float]]:
        dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
        g = kp.build_graph(comp, kp.stroke_half_width(comp, dt))
        return sorted((tuple(sorted((e.a, e.b))), round(e.length, 3)) for e in g.edges)

    fast = [graph(c) for c in comps]
    monkeypatch.setattr(kp, "_trace_chains", lambda *args: None)  # force the pixel walk
    assert [graph(c) for c in comps] == fast


# ---------------------------------------------------------------- same-hue clutter


@pytest.mark.parametrize("style", list(Style))
def test_head_on_a_same_hue_object_is_split_off_by_colour(style: Style) -> None:
    bg = np.full((480, 640, 3), (170, 110, 60), np.uint8)
    cv2.ellipse(bg, ((430, 250), (150, 100), 20), (30, 70, 150), -1, cv2.LINE_AA)  # a dark blue bowl
    steps = [[], [ArrowSpec((80.0, 120.0), (420.0, 250.0), bend=0.1, tail_marker="dot")]]
    steps[0] = [CircleSpec((150.0, 380.0), 40.0)]
    sk = draw_sketch(bg, steps, DrawOptions(style=style, stroke_width_px=5.0), seed=4, jpeg_quality=85)
    (arrow,) = _arrows(kp.extract(sk.image))
    (truth,) = _arrows(sk.truth)
    assert math.dist(arrow.head, truth.head) < 5.0
    assert math.dist(arrow.tail, truth.tail) < 5.0


# ---------------------------------------------------------------- unknown colours in frames


def test_unknown_colour_strokes_in_a_camera_frame_are_a_warning_with_region() -> None:
    orange = Palette((PaletteEntry("orange", 1, ((255, 140, 0),)),))
    bg = FolderBackgrounds(REAL_SCENES).sample(np.random.default_rng(1), 640, 480)[0] if REAL_SCENES.is_dir() \
        else ProceduralClutter().sample(np.random.default_rng(1), 640, 480)[0]
    good = draw_sketch(bg, [[ArrowSpec((60.0, 420.0), (300.0, 300.0))]], DrawOptions(style=Style.GEOMETRIC), seed=2)
    sk = draw_sketch(good.image, [[ArrowSpec((100.0, 250.0), (500.0, 80.0), bend=0.2)]],
                     DrawOptions(style=Style.LOOSE, palette=orange, stroke_width_px=6.0), seed=1, jpeg_quality=80)
    ins = kp.extract(sk.image)
    assert len(_arrows(ins)) == 1  # the green arrow is still read
    (w,) = [w for w in ins.warnings if w.code == "unknown_colour"]
    assert w.region.x0 <= 102 and w.region.x1 >= 495 and w.region.y0 <= 85 and w.region.y1 >= 245


def test_cluttered_frames_without_ink_raise_no_unknown_colour() -> None:
    frames = [ProceduralClutter().sample(np.random.default_rng(k), 640, 480)[0] for k in range(6)]
    if REAL_SCENES.is_dir():
        frames += [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in sorted(REAL_SCENES.glob("*.png"))]
    for frame in frames:
        assert kp.load_masks(frame).warnings == ()


# ---------------------------------------------------------------- vector strokes


@pytest.mark.parametrize("style", list(Style))
@pytest.mark.parametrize("width", [2.0, 8.0, 14.0])
def test_vector_strokes_are_read_exactly_from_their_points(style: Style, width: float) -> None:
    sk = _sketch(style, width)
    ins = kp.extract(sk.vector_json())
    assert [s.step for s in ins.steps] == [1, 2, 3]
    truth = [a for st in sk.truth.steps for s in st.symbols
             for a in ((s,) if isinstance(s, Arrow) else ((s.rotation,) if s.rotation else ()))]
    found = _arrows(ins) + [c.rotation for st in ins.steps for c in st.symbols if isinstance(c, Circle) and c.rotation]
    assert len(found) == len(truth)
    for t in truth:
        a = min(found, key=lambda f: math.dist(f.head, t.head))
        assert math.dist(a.head, t.head) < 0.1
        assert math.dist(a.tail, t.tail) < 1.0  # ring/dot centres: the pen's own wobble
    (circle,) = [c for st in ins.steps for c in st.symbols if isinstance(c, Circle)]
    assert math.dist(circle.center, (200.0, 170.0)) < 1.5
    assert ins.steps[1].symbols[0].arm == 1


def test_vector_input_falls_back_to_the_raster_parser_when_strokes_are_not_clean() -> None:
    sk = _sketch(Style.GEOMETRIC, 4.0)
    doc = sk.vector_json()
    green = [s for s in doc["strokes"] if DEFAULT_PALETTE.classify_rgb(tuple(s["color"])).name == "green"]
    ink = kp.load_masks(doc)
    assert kp.parse_strokes(ink.strokes["green"], kp.KeypointConfig()) is not None
    head = next(s for s in green if s.get("fill"))
    doc["strokes"].remove(head)  # a shaft with no head: the raster parser reports it with its region
    ins = kp.extract(doc)
    assert "arrow_without_head" in [w.code for w in ins.warnings]


# ---------------------------------------------------------------- shared rasteriser, synthesiser


def test_shared_stroke_rasteriser_is_one_module() -> None:
    assert sketch_synth.render_layer is strokes.render_layer
    assert kp.render_layer is strokes.render_layer
    assert sketch_synth.StrokePath is strokes.StrokePath


@pytest.mark.parametrize("marker", ["ring", "dot", "circle", "none"])
def test_arm_digit_is_written_beside_the_tail_marker_not_on_it(marker: str) -> None:
    w = 14.0
    spec = ArrowSpec((250.0, 240.0), (560.0, 240.0), tail_marker=marker, circle_radius=45.0, arm=2)
    sk = draw_sketch(np.zeros((480, 640, 3), np.uint8), [[spec]], DrawOptions(stroke_width_px=w), seed=1)
    digit = sk.strokes[-1].points  # the digit is drawn last, at width <= 3
    others = np.concatenate([s.points for s in sk.strokes[:-1]])
    gap = np.min(np.linalg.norm(digit[:, None, :] - others[None, :, :], axis=2))
    assert gap >= w / 2 + 1.5 + 4.0


def test_corner_head_with_a_barb_merged_into_the_shaft() -> None:
    case = make_case(27, Style.LOOSE, [ProceduralClutter()])
    # a wide-pen V whose one barb runs along the shaft: read from the barb's corner
    ins = kp.extract(case.image)
    (truth,) = _arrows(case.truth)
    (arrow,) = _arrows(ins)
    assert math.dist(arrow.head, truth.head) < 10.0


# ---------------------------------------------------------------- ink versus dull objects of its hue


def _strokes_in(color: tuple[int, int, int], width: float, bg: np.ndarray, style: Style) -> np.ndarray:
    """A sketch drawn with a pen of the given colour (not a palette ink: the step's colour is
    overridden), composited onto bg."""
    sk = draw_sketch(bg, [[ArrowSpec((100.0, 380.0), (420.0, 180.0), bend=0.15)]],
                     DrawOptions(style=style, stroke_width_px=width, color_jitter=0), seed=2)
    recoloured = [strokes.StrokePath(s.points, s.widths, s.times, color, s.filled) for s in sk.strokes]
    layer = strokes.render_layer(recoloured, bg.shape[1], bg.shape[0])
    return sketch_synth.composite(bg, layer)


@pytest.mark.parametrize("style", list(Style))
def test_arrow_shaped_object_in_a_dull_shade_of_an_ink_hue_is_not_ink(style: Style) -> None:
    bg = np.full((480, 640, 3), (150, 95, 55), np.uint8)  # wood
    frame = _strokes_in((30, 70, 150), 5.0, bg, style)  # a blue cable in room light, not the blue ink
    with pytest.raises(kp.NoSymbolsError):
        kp.extract(frame)


@pytest.mark.parametrize("style", list(Style))
@pytest.mark.parametrize("background", [(35, 35, 38), (150, 95, 55), (225, 225, 220)])
def test_thin_ink_is_read_over_dark_wood_and_white(style: Style, background: tuple[int, int, int]) -> None:
    bg = np.full((480, 640, 3), background, np.uint8)
    sk = draw_sketch(bg, [[], [ArrowSpec((100.0, 380.0), (420.0, 180.0), bend=0.15)]],
                     DrawOptions(style=style, stroke_width_px=2.0), seed=2, jpeg_quality=75)
    (arrow,) = _arrows(kp.extract(sk.image))
    (truth,) = _arrows(sk.truth)
    assert math.dist(arrow.head, truth.head) < 4.0 and math.dist(arrow.tail, truth.tail) < 4.0


@pytest.mark.parametrize("style,tol", [(Style.GEOMETRIC, 4.0), (Style.LOOSE, 8.0)])
@pytest.mark.parametrize("marker", ["none", "dot", "ring"])
def test_arrow_direction_and_ends_over_pen_widths(style: Style, tol: float, marker: str) -> None:
    """Tail dots and rings are not read as heads, small filled triangles (whose skeleton is
    a short fork, not a blob) and wide-pen V's are; 2..12 px pens, on clutter, JPEG 85."""
    bg = ProceduralClutter().sample(np.random.default_rng(5), 640, 480)[0]
    errors = []
    for w in (3.0, 6.5, 10.0):
        sk = draw_sketch(bg, [[ArrowSpec((120.0, 380.0), (330.0, 250.0), bend=0.15, tail_marker=marker)]],
                         DrawOptions(style=style, stroke_width_px=w), seed=1, jpeg_quality=85)
        (arrow,) = _arrows(kp.extract(sk.image))
        (truth,) = _arrows(sk.truth)
        errors.append(max(math.dist(arrow.head, truth.head), math.dist(arrow.tail, truth.tail)))
    assert max(errors) < tol, errors
