"""Keypoint extraction: each input form, both styles, hard backgrounds, each bad-input case."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from rovid.instruction import (
    DEFAULT_PALETTE,
    ArrowWithoutHeadError,
    Arrow,
    Circle,
    NoSymbolsError,
    Palette,
    PaletteEntry,
)
from rovid.keypoints import KeypointConfig, extract
from rovid.keypoints_bench import run_bench, waypoint_error
from rovid.keypoints_cli import add_bench_keypoints_parser, add_keypoints_parser, run_bench_keypoints, run_keypoints
from rovid.sketch_synth import (
    ArrowSpec,
    CircleSpec,
    DrawOptions,
    FolderBackgrounds,
    ProceduralClutter,
    StrokePath,
    Style,
    draw_sketch,
)

REAL_SCENES = Path(__file__).resolve().parents[1].parent / "shared" / "real_scenes"


def _background(kind: str, w: int = 640, h: int = 480) -> np.ndarray:
    rng = np.random.default_rng(7)
    if kind == "real" and REAL_SCENES.is_dir():
        return FolderBackgrounds(REAL_SCENES).sample(rng, w, h)[0]
    if kind == "sink" and (REAL_SCENES / "bridge_sink.png").is_file():
        bgr = cv2.imread(str(REAL_SCENES / "bridge_sink.png"), cv2.IMREAD_COLOR)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return ProceduralClutter().sample(rng, w, h)[0]


def _dist(a, b) -> float:
    return math.dist(a, b)


def _arrows(ins) -> list[Arrow]:
    return [s for st in ins.steps for s in st.symbols if isinstance(s, Arrow)]


def _circles(ins) -> list[Circle]:
    return [s for st in ins.steps for s in st.symbols if isinstance(s, Circle)]


ARROW = ArrowSpec((150.0, 330.0), (470.0, 170.0), bend=0.15, tail_marker="ring")


# ---------------------------------------------------------------- palette


def test_palette_classifies_hue_families_not_exact_rgb() -> None:
    p = DEFAULT_PALETTE
    assert p.classify_rgb((0, 230, 90)).name == "green"
    assert p.classify_rgb((20, 210, 120)).name == "green"
    assert p.classify_rgb((30, 110, 230)).name == "blue"
    assert p.classify_rgb((0, 255, 247)).name == "blue"  # the paper's stated cyan
    assert p.classify_rgb((250, 110, 140)).name == "pink"
    assert p.classify_rgb((150, 205, 220)) is None  # the light-blue sink: too pale
    assert p.classify_rgb((200, 30, 35)) is None  # a red can: too deep for pink ink
    assert p.classify_rgb((200, 120, 50)) is None  # orange wood
    assert p.classify_rgb((128, 128, 128)) is None


def test_palette_rejects_bad_configuration() -> None:
    with pytest.raises(ValueError, match="step numbers repeat"):
        Palette((PaletteEntry("a", 1, ((0, 255, 0),)), PaletteEntry("b", 1, ((0, 0, 255),))))
    with pytest.raises(ValueError, match="references"):
        PaletteEntry("a", 1, ((300, 0, 0),))


def test_custom_palette_drives_step_numbers() -> None:
    palette = Palette((PaletteEntry("orange", 1, ((255, 140, 0),)),))
    sk = draw_sketch(np.full((240, 320, 3), 90, np.uint8), [[ArrowSpec((40.0, 200.0), (260.0, 60.0))]],
                     DrawOptions(style=Style.GEOMETRIC, palette=palette), seed=1)
    ins = extract(sk.image, KeypointConfig(palette=palette))
    assert [(s.step, s.color) for s in ins.steps] == [(1, "orange")]


# ---------------------------------------------------------------- input forms and styles


@pytest.fixture(scope="module")
def geometric_sketch():
    return draw_sketch(_background("real"), [[ARROW], [CircleSpec((480.0, 360.0), 45.0)]],
                       DrawOptions(style=Style.GEOMETRIC, stroke_width_px=5.0), seed=3)


def _check_geometric(ins, truth, tol: float) -> None:
    assert [s.step for s in ins.steps] == [1, 2]
    (arrow,) = _arrows(ins)
    (true_arrow,) = _arrows(truth)
    assert _dist(arrow.head, true_arrow.head) < tol
    assert _dist(arrow.tail, true_arrow.tail) < tol
    assert waypoint_error(np.array(arrow.points), np.array(true_arrow.points)) < tol
    (circle,) = _circles(ins)
    assert _dist(circle.center, (480.0, 360.0)) < tol
    assert abs(circle.radius - 45.0) < 4.0


def test_raster_png_file(tmp_path: Path, geometric_sketch) -> None:
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), cv2.cvtColor(geometric_sketch.image, cv2.COLOR_RGB2BGR))
    _check_geometric(extract(path), geometric_sketch.truth, 3.0)


def test_raster_rgba_frame_with_opaque_alpha(geometric_sketch) -> None:
    rgba = np.dstack([geometric_sketch.image, np.full(geometric_sketch.image.shape[:2], 255, np.uint8)])
    _check_geometric(extract(rgba), geometric_sketch.truth, 3.0)


def test_raster_jpeg_quality_70(tmp_path: Path, geometric_sketch) -> None:
    path = tmp_path / "frame.jpg"
    cv2.imwrite(str(path), cv2.cvtColor(geometric_sketch.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 70])
    _check_geometric(extract(path), geometric_sketch.truth, 4.0)


def test_sketch_layer_on_transparency(tmp_path: Path, geometric_sketch) -> None:
    path = tmp_path / "layer.png"
    cv2.imwrite(str(path), cv2.cvtColor(geometric_sketch.layer, cv2.COLOR_RGBA2BGRA))
    _check_geometric(extract(path), geometric_sketch.truth, 2.0)


def test_vector_strokes_json(tmp_path: Path, geometric_sketch) -> None:
    path = tmp_path / "strokes.json"
    path.write_text(json.dumps(geometric_sketch.vector_json()))
    _check_geometric(extract(path), geometric_sketch.truth, 2.0)


@pytest.mark.parametrize("background", ["clutter", "sink"])
def test_loose_style_on_hard_backgrounds(background: str) -> None:
    steps = [[ArrowSpec((120.0, 380.0), (420.0, 300.0), bend=-0.2, tail_marker="dot")],
             [ArrowSpec((330.0, 140.0), (560.0, 120.0), bend=0.1, tail_marker="circle", circle_radius=40.0)]]
    sk = draw_sketch(_background(background), steps, DrawOptions(style=Style.LOOSE, stroke_width_px=4.0), seed=11,
                     jpeg_quality=80)
    ins = extract(sk.image)
    assert [s.step for s in ins.steps] == [1, 2]
    truth_arrows = _arrows(sk.truth)
    found = _arrows(ins)
    assert len(found) == 2
    for t in truth_arrows:
        a = min(found, key=lambda f: _dist(f.head, t.head))
        assert _dist(a.head, t.head) < 6.0
        assert _dist(a.tail, t.tail) < 6.0
    (circle,) = _circles(ins)
    assert _dist(circle.center, (330.0, 140.0)) < 6.0


def test_direction_comes_from_the_head_not_from_left_to_right() -> None:
    for tail, head in (((500.0, 240.0), (120.0, 250.0)), ((120.0, 250.0), (500.0, 240.0))):
        for style in Style:
            sk = draw_sketch(np.full((480, 640, 3), 70, np.uint8), [[ArrowSpec(tail, head)]],
                             DrawOptions(style=style, stroke_width_px=6.0), seed=5)
            (a,) = _arrows(extract(sk.image))
            assert _dist(a.head, head) < 6.0, (style, tail, head)
            assert _dist(a.tail, tail) < 6.0


def test_unclosed_loose_circle_rotation_and_arm_digit() -> None:
    steps = [[CircleSpec((200.0, 240.0), 40.0, rotation_deg=110.0, arm=2)], [CircleSpec((470.0, 220.0), 50.0, arm=1)]]
    sk = draw_sketch(np.full((480, 640, 3), 60, np.uint8), steps, DrawOptions(style=Style.LOOSE, stroke_width_px=4.0),
                     seed=2)
    ins = extract(sk.image)
    c1 = ins.steps[0].symbols[0]
    assert isinstance(c1, Circle) and _dist(c1.center, (200.0, 240.0)) < 4.0
    assert c1.rotation is not None
    assert _dist(c1.rotation.head, sk.truth.steps[0].symbols[0].rotation.head) < 6.0
    assert c1.arm == 2
    assert ins.steps[1].symbols[0].arm == 1


def test_waypoints_are_evenly_spaced_and_configurable() -> None:
    sk = draw_sketch(np.full((480, 640, 3), 80, np.uint8), [[ArrowSpec((60.0, 400.0), (580.0, 80.0), bend=0.2)]],
                     DrawOptions(style=Style.GEOMETRIC), seed=4)
    for spacing in (15.0, 30.0):
        (a,) = _arrows(extract(sk.image, KeypointConfig(waypoint_spacing_px=spacing)))
        gaps = np.linalg.norm(np.diff(np.array(a.points), axis=0), axis=1)
        assert np.all(np.abs(gaps[1:-1] - spacing) < 0.25 * spacing)


def test_three_steps_come_out_in_palette_order() -> None:
    steps = [[ArrowSpec((500.0, 400.0), (380.0, 300.0))], [ArrowSpec((80.0, 80.0), (250.0, 90.0))],
             [CircleSpec((520.0, 100.0), 40.0)]]
    sk = draw_sketch(_background("clutter"), steps, DrawOptions(style=Style.GEOMETRIC, stroke_width_px=4.0), seed=9)
    ins = extract(sk.image)
    assert [(s.step, s.color) for s in ins.steps] == [(1, "green"), (2, "blue"), (3, "pink")]


# ---------------------------------------------------------------- bad input


def test_no_symbols_is_an_error_naming_the_image() -> None:
    with pytest.raises(NoSymbolsError) as err:
        extract(_background("real"))
    assert err.value.region is not None and err.value.region.x1 == 640


def _stroke(points, color, width=5.0) -> StrokePath:
    pts = np.asarray(points, float)
    return StrokePath(pts, np.full(len(pts), width), np.linspace(0, 1, len(pts)), color)


def _line(a, b, n=60):
    return np.linspace(a, b, n)


def test_arrow_without_head_is_reported_with_its_region() -> None:
    doc = {"width": 400, "height": 300, "strokes": [_stroke(_line((50, 150), (350, 160)), (0, 230, 90)).to_json()]}
    with pytest.raises(ArrowWithoutHeadError) as err:
        extract(doc)
    r = err.value.region
    assert r.x0 <= 52 and r.x1 >= 348 and r.y0 <= 152 and r.y1 >= 158


def test_headless_stroke_beside_a_good_arrow_is_a_warning() -> None:
    sk = draw_sketch(np.full((300, 400, 3), 60, np.uint8), [[ArrowSpec((40.0, 250.0), (360.0, 230.0))]],
                     DrawOptions(style=Style.GEOMETRIC), seed=1)
    doc = sk.vector_json()
    doc["strokes"].append(_stroke(_line((50, 60), (350, 80)), (0, 230, 90)).to_json())
    ins = extract(doc)
    assert len(_arrows(ins)) == 1
    assert [w.code for w in ins.warnings] == ["arrow_without_head"]
    with pytest.raises(ArrowWithoutHeadError):
        extract(doc, KeypointConfig(strict=True))


def test_unknown_colour_is_a_warning_in_layer_and_vector_input() -> None:
    sk = draw_sketch(np.full((300, 400, 3), 60, np.uint8), [[ArrowSpec((40.0, 250.0), (360.0, 230.0))]],
                     DrawOptions(style=Style.GEOMETRIC), seed=1)
    doc = sk.vector_json()
    doc["strokes"].append(_stroke(_line((50, 60), (350, 80)), (255, 150, 0)).to_json())  # orange
    ins = extract(doc)
    assert len(_arrows(ins)) == 1
    (w,) = ins.warnings
    assert w.code == "unknown_colour" and w.region.x0 <= 50 and w.region.x1 >= 350
    from rovid.sketch_synth import render_layer

    layer = render_layer([_stroke(np.array(s["points"])[:, :2], tuple(s["color"]), s["width"]) for s in doc["strokes"][-1:]], 400, 300)
    layer = np.maximum(layer, sk.layer)
    codes = [w.code for w in extract(layer).warnings]
    assert codes == ["unknown_colour"]


def test_crossing_arrows_of_one_colour_are_an_overlap() -> None:
    steps = [[ArrowSpec((60.0, 60.0), (400.0, 300.0)), ArrowSpec((60.0, 300.0), (400.0, 60.0))]]
    sk = draw_sketch(np.full((360, 480, 3), 60, np.uint8), steps, DrawOptions(style=Style.GEOMETRIC), seed=1)
    with pytest.raises(Exception) as err:
        extract(sk.image, KeypointConfig(strict=True))
    assert getattr(err.value, "code", "") == "unseparable_overlap"
    assert err.value.region.x0 < 100 and err.value.region.x1 > 380


def test_malformed_vector_json_names_the_problem(tmp_path: Path) -> None:
    from rovid.instruction import ImageFormatError

    with pytest.raises(ImageFormatError, match="malformed"):
        extract({"width": 10, "strokes": []})
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(ImageFormatError, match="not valid JSON"):
        extract(bad)


# ---------------------------------------------------------------- CLI and bench


def _parse(add, argv):
    parser = argparse.ArgumentParser()
    add(parser.add_subparsers())
    return parser.parse_args(argv)


def test_cli_json_and_overlay(tmp_path: Path, geometric_sketch, capsys) -> None:
    img, ov = tmp_path / "f.png", tmp_path / "ov.png"
    cv2.imwrite(str(img), cv2.cvtColor(geometric_sketch.image, cv2.COLOR_RGB2BGR))
    assert run_keypoints(_parse(add_keypoints_parser, ["keypoints", str(img), "--json", "--overlay", str(ov)])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["width"] == 640 and [s["step"] for s in out["steps"]] == [1, 2]
    sym = out["steps"][0]["symbols"][0]
    assert set(sym) == {"kind", "tail", "waypoints", "head", "arm", "confidence"}
    overlay = cv2.imread(str(ov))
    assert overlay.shape == (480, 640, 3) and np.any(overlay != cv2.imread(str(img)))


def test_cli_reports_errors_with_exit_code_2(tmp_path: Path, capsys) -> None:
    img = tmp_path / "blank.png"
    cv2.imwrite(str(img), np.full((100, 100, 3), 128, np.uint8))
    assert run_keypoints(_parse(add_keypoints_parser, ["keypoints", str(img), "--json"])) == 2
    assert json.loads(capsys.readouterr().out)["error"] == "no_symbols"


def test_bench_reports_every_metric(capsys) -> None:
    result = run_bench(n=2)
    for style in ("geometric", "loose"):
        assert {"tail_md_px", "head_md_px", "center_md_px", "waypoint_md_px", "map50", "symbol_recall",
                "symbol_precision", "step_order_accuracy", "arm_accuracy"} <= set(result[style])
    assert result["latency_ms"]["p50"] > 0
    assert run_bench_keypoints(_parse(add_bench_keypoints_parser, ["keypoints", "--n", "1", "--json"])) == 0
    assert "geometric" in json.loads(capsys.readouterr().out)


def test_the_bench_draws_on_sim_renders_of_the_cell_too() -> None:
    from rovid.keypoints_bench import SimRenders, default_backgrounds

    sources, note = default_backgrounds()
    sim = next(s for s in sources if isinstance(s, SimRenders))
    assert "sim renders" in note
    image, name = sim.sample(np.random.default_rng(0), 320, 180)
    assert image.shape == (180, 320, 3) and name.startswith("sim_seed")
    assert image.std() > 10, "a rendered table with objects, not a blank frame"
