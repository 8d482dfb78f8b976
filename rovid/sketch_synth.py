"""Draw RoVI sketches with known ground truth onto any image.

The synthesiser places tails, heads and circles on the pixels it is given (for instance on
objects in a sim render), draws them in the Geometric style (constant width, filled
triangular heads, closed circles) or the Loose style (a hand: tremor, speed-dependent width,
open V heads, unclosed or overshooting circles), anti-aliased, with layer opacity, and returns
the composited image, the RGBA sketch layer, the vector strokes a tablet would record and the
ground-truth Instruction.

Pixels everywhere: x right, y down, origin at the top-left corner of the top-left pixel.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, Sequence

import cv2
import numpy as np

from rovid.instruction import (
    DEFAULT_PALETTE,
    RGB,
    Arrow,
    Circle,
    Instruction,
    Palette,
    Point,
    Step,
    Symbol,
)
from rovid.strokes import StrokePath, render_layer, resample_polyline


class Style(str, enum.Enum):
    GEOMETRIC = "geometric"
    LOOSE = "loose"


@dataclass(frozen=True)
class HandModel:
    """How a hand deviates from the ideal stroke, in pixels and degrees.

    tremor_px: amplitude of the sideways wobble; tremor_wavelength_px: its typical period.
    width_jitter: fractional width change between the slowest and fastest part of a stroke
    (slow strokes leave more ink). circle_sweep_deg: range of the angle a circle covers,
    below 360 unclosed, above 360 overshooting. circle_wobble: fractional radius wobble.
    ellipse_aspect: range of the minor/major axis ratio of drawn circles.
    """

    tremor_px: float
    tremor_wavelength_px: float
    width_jitter: float
    circle_sweep_deg: tuple[float, float]
    circle_wobble: float
    ellipse_aspect: tuple[float, float]


GEOMETRIC_HAND = HandModel(0.0, 40.0, 0.0, (360.0, 360.0), 0.0, (0.85, 1.0))
LOOSE_HAND = HandModel(0.9, 30.0, 0.25, (325.0, 395.0), 0.04, (0.75, 1.0))


@dataclass(frozen=True)
class ArrowSpec:
    """An arrow to draw from tail to head (pixels).

    bend: sideways offset of the shaft's middle as a fraction of its length (signed).
    tail_marker: "none", "ring" or "dot" drawn at the tail, or "circle": a circle of
    circle_radius around the tail (the object to grasp) with the shaft leaving its rim.
    arm: 1 or 2 to write that digit beside the tail.
    """

    tail: Point
    head: Point
    bend: float = 0.0
    tail_marker: str = "none"
    circle_radius: float = 30.0
    arm: int | None = None

    def __post_init__(self) -> None:
        if self.tail_marker not in ("none", "ring", "dot", "circle"):
            raise ValueError(f"ArrowSpec.tail_marker must be none/ring/dot/circle, got {self.tail_marker!r}")


@dataclass(frozen=True)
class CircleSpec:
    """A circle around center (pixels) of the given radius; rotation_deg draws a rotation arrow.

    rotation_deg: signed angle of the short curved arrow beside the circle (positive turns
    clockwise on screen, y down), or None for a plain affordance circle.
    """

    center: Point
    radius: float
    rotation_deg: float | None = None
    arm: int | None = None


SymbolSpec = ArrowSpec | CircleSpec


@dataclass(frozen=True)
class SynthSketch:
    """A synthesised sketch: composited RGB image, RGBA layer, vector strokes, ground truth."""

    image: np.ndarray
    layer: np.ndarray
    strokes: tuple[StrokePath, ...]
    truth: Instruction
    style: Style
    background: str = ""

    def vector_json(self) -> dict[str, Any]:
        h, w = self.image.shape[:2]
        return {"width": w, "height": h, "strokes": [s.to_json() for s in self.strokes]}


@dataclass(frozen=True)
class DrawOptions:
    """Rendering options: stroke width (px, 2..14), layer opacity, colour jitter per channel."""

    style: Style = Style.LOOSE
    stroke_width_px: float = 4.0
    opacity: float = 1.0
    color_jitter: int = 12
    waypoint_spacing_px: float = 15.0
    palette: Palette = DEFAULT_PALETTE

    def __post_init__(self) -> None:
        if not 2.0 <= self.stroke_width_px <= 14.0:
            raise ValueError(f"DrawOptions.stroke_width_px must be in [2, 14], got {self.stroke_width_px}")
        if not 0.3 <= self.opacity <= 1.0:
            raise ValueError(f"DrawOptions.opacity must be in [0.3, 1], got {self.opacity}")

    @property
    def hand(self) -> HandModel:
        return LOOSE_HAND if self.style is Style.LOOSE else GEOMETRIC_HAND


# ---------------------------------------------------------------- geometry of one stroke


def _bezier(p0: np.ndarray, c1: np.ndarray, c2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(p3 - p0) + np.linalg.norm(c1 - p0) + np.linalg.norm(c2 - p3)
    t = np.linspace(0.0, 1.0, max(8, int(length)))[:, None]
    curve = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c1 + 3 * (1 - t) * t**2 * c2 + t**3 * p3
    return resample_polyline(curve, 1.0)


def _tremor(points: np.ndarray, hand: HandModel, rng: np.random.Generator) -> np.ndarray:
    """Sideways low-frequency wobble, zero at both ends so the intended ends stay exact."""
    if hand.tremor_px <= 0 or len(points) < 3:
        return points
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    normal = _normals(points)
    offset = np.zeros(len(points))
    for _ in range(3):
        wl = hand.tremor_wavelength_px * rng.uniform(0.5, 1.5)
        offset += rng.normal(0, hand.tremor_px / 1.7) * np.sin(2 * np.pi * s / wl + rng.uniform(0, 2 * np.pi))
    taper = np.clip(np.minimum(s, s[-1] - s) / 6.0, 0.0, 1.0)
    return points + normal * (offset * taper)[:, None]


def _normals(points: np.ndarray) -> np.ndarray:
    d = np.gradient(points, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return np.stack([-d[:, 1], d[:, 0]], axis=1)


def _pen(points: np.ndarray, width: float, color: RGB, hand: HandModel, t0: float, filled: bool = False) -> StrokePath:
    """Times from a minimum-jerk speed profile and widths that grow where the pen is slow."""
    n = len(points)
    u = np.linspace(0.0, 1.0, n)
    speed = 30 * u**2 * (1 - u) ** 2 + 0.05  # minimum-jerk, never quite at rest
    seg = np.concatenate([[0.0], np.hypot(*np.diff(points, axis=0).T)])
    v = 600.0 * speed / speed.max()  # peak 600 px/s
    times = t0 + np.cumsum(seg / v)
    widths = width * (1.0 + hand.width_jitter * (0.5 - speed / speed.max()))
    return StrokePath(points, np.clip(widths, 1.5, 16.0), times, color, filled)


# ---------------------------------------------------------------- symbols


@dataclass
class _Drawing:
    """Strokes and ground-truth symbols collected while drawing one step."""

    color: RGB
    opts: DrawOptions
    rng: np.random.Generator
    strokes: list[StrokePath] = field(default_factory=list)
    symbols: list[Symbol] = field(default_factory=list)

    @property
    def t(self) -> float:
        return float(self.strokes[-1].times[-1]) + 0.3 if self.strokes else 0.0

    def add(self, points: np.ndarray, width: float | None = None, filled: bool = False) -> None:
        w = self.opts.stroke_width_px if width is None else width
        self.strokes.append(_pen(points, w, self.color, self.opts.hand, self.t, filled))


def _shaft(d: _Drawing, start: np.ndarray, end: np.ndarray, bend: float) -> np.ndarray:
    length = float(np.linalg.norm(end - start))
    direction = (end - start) / max(length, 1e-9)
    normal = np.array([-direction[1], direction[0]])
    b1 = bend + d.rng.normal(0, 0.04)
    b2 = bend + d.rng.normal(0, 0.04)
    c1 = start + (end - start) / 3 + normal * b1 * length * 1.33
    c2 = start + 2 * (end - start) / 3 + normal * b2 * length * 1.33
    return _tremor(_bezier(start, c1, c2, end), d.opts.hand, d.rng)


def _head_size(w: float) -> float:
    """Length of an arrowhead for stroke width w (px): heads are always clearly wider than the shaft."""
    return max(14.0, 4.2 * w)


def _draw_head(d: _Drawing, path: np.ndarray) -> np.ndarray:
    """Draw the head at path[-1]; return the shaft points to draw (the tip is path[-1])."""
    tip = path[-1]
    back = path[max(0, len(path) - 8)]
    direction = (tip - back) / max(float(np.linalg.norm(tip - back)), 1e-9)
    size = _head_size(d.opts.stroke_width_px) * d.rng.uniform(0.9, 1.2)
    if d.opts.style is Style.GEOMETRIC:
        half = math.radians(d.rng.uniform(24, 32))
        base = tip - direction * size
        normal = np.array([-direction[1], direction[0]])
        tri = np.stack([tip, base + normal * size * math.tan(half), base - normal * size * math.tan(half)])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        keep = s <= s[-1] - size * 0.6  # the shaft runs a little into the filled triangle
        d.add(path[keep])
        d.add(tri, width=1.0, filled=True)
        return path
    d.add(path)
    barbs = []
    for sign in (1.0, -1.0):
        ang = math.radians(d.rng.uniform(28, 42)) * sign
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        barbs.append(tip - rot @ direction * size * d.rng.uniform(0.8, 1.15))
    v = np.concatenate([resample_polyline(np.stack([barbs[0], tip]), 1.0),
                        resample_polyline(np.stack([tip, barbs[1]]), 1.0)[1:]])
    d.add(v)
    return path


def _ellipse(d: _Drawing, center: np.ndarray, radius: float) -> np.ndarray:
    hand = d.opts.hand
    aspect = d.rng.uniform(*hand.ellipse_aspect)
    a = radius * 2 / (1 + aspect)
    b = a * aspect
    rot = d.rng.uniform(0, math.pi)
    start = d.rng.uniform(0, 2 * math.pi)
    sweep = math.radians(d.rng.uniform(*hand.circle_sweep_deg))
    n = max(24, int(sweep * radius))
    th = start + np.linspace(0, sweep, n) * (1 if d.rng.random() < 0.5 else -1)
    wobble = 1 + hand.circle_wobble * np.sin(2 * th + d.rng.uniform(0, 6.3)) * d.rng.uniform(0.3, 1)
    x, y = a * np.cos(th) * wobble, b * np.sin(th) * wobble
    pts = np.stack([center[0] + x * math.cos(rot) - y * math.sin(rot),
                    center[1] + x * math.sin(rot) + y * math.cos(rot)], axis=1)
    return _tremor(pts, hand, d.rng)


def _waypoints(path: np.ndarray, spacing: float) -> tuple[Point, ...]:
    pts = resample_polyline(path, spacing)
    return tuple((float(x), float(y)) for x, y in pts[1:-1])


def _draw_arrow(d: _Drawing, spec: ArrowSpec) -> Arrow:
    tail, head = np.array(spec.tail, float), np.array(spec.head, float)
    direction = (head - tail) / max(float(np.linalg.norm(head - tail)), 1e-9)
    w = d.opts.stroke_width_px
    start, gt_tail = tail, tail
    extent = w / 2  # how far the tail marker reaches from the tail, for the digit to clear it
    if spec.tail_marker == "circle":
        d.add(_ellipse(d, tail, spec.circle_radius))
        d.symbols.append(Circle((float(tail[0]), float(tail[1])), spec.circle_radius, arm=spec.arm))
        start = tail + direction * spec.circle_radius
        gt_tail = start
        extent = _ELLIPSE_REACH * spec.circle_radius + w / 2
    elif spec.tail_marker == "ring":
        r = max(6.0, 1.5 * w)
        d.add(_ellipse(d, tail, r))
        start = tail + direction * r
        extent = _ELLIPSE_REACH * r + w / 2
    elif spec.tail_marker == "dot":
        dot = max(9.0, 2.8 * w)
        d.add(np.stack([tail, tail + direction * 0.5]), width=dot)
        start = tail + direction * dot * 0.4
        extent = dot * 0.6
    path = _shaft(d, start, head, spec.bend)
    _draw_head(d, path)
    full = path if spec.tail_marker in ("none", "circle") else np.concatenate([gt_tail[None], path])
    arrow = Arrow((float(gt_tail[0]), float(gt_tail[1])), _waypoints(full, d.opts.waypoint_spacing_px),
                  (float(head[0]), float(head[1])), arm=spec.arm)
    if spec.arm is not None:
        _draw_digit(d, spec.arm, tail - direction * (extent + _DIGIT_GAP_PX + w + _DIGIT_HALF_PX))
    return arrow


def _draw_circle(d: _Drawing, spec: CircleSpec) -> Circle:
    center = np.array(spec.center, float)
    d.add(_ellipse(d, center, spec.radius))
    rotation = None
    if spec.rotation_deg is not None:
        w = d.opts.stroke_width_px
        r = spec.radius * 1.15 + 2.5 * w + 8
        a0 = d.rng.uniform(0, 2 * math.pi)
        th = a0 + np.linspace(0, math.radians(spec.rotation_deg), max(12, int(abs(math.radians(spec.rotation_deg)) * r)))
        arc = center + r * np.stack([np.cos(th), np.sin(th)], axis=1)
        arc = _tremor(arc, d.opts.hand, d.rng)
        _draw_head(d, arc)
        rotation = Arrow(tuple(arc[0]), _waypoints(arc, d.opts.waypoint_spacing_px), tuple(arc[-1]))
    if spec.arm is not None:
        w = d.opts.stroke_width_px
        ring = spec.radius if rotation is None else spec.radius * 1.15 + 2.5 * w + 8
        reach = _ELLIPSE_REACH * ring + w / 2 + _DIGIT_GAP_PX + w + _DIGIT_HALF_PX
        _draw_digit(d, spec.arm, center + np.array([-1.0, -1.0]) / math.sqrt(2) * reach)
    return Circle((float(center[0]), float(center[1])), float(spec.radius), arm=spec.arm, rotation=rotation)


# A person writes the arm digit beside a symbol, not on it: the digit's centre keeps its own
# half-size (_DIGIT_HALF_PX, the tallest digit's), a gap and a pen width clear of the symbol's
# ink; drawn circles reach up to _ELLIPSE_REACH times their radius (aspect 0.75 and wobble).
_DIGIT_HALF_PX = 11.0
_DIGIT_GAP_PX = 6.0
_ELLIPSE_REACH = 1.2

_DIGITS = {
    1: [np.array([[0.15, 0.3], [0.5, 0.0], [0.5, 1.0]])],
    2: [np.array([[0.0, 0.3], [0.15, 0.08], [0.45, 0.0], [0.8, 0.1], [0.9, 0.33], [0.7, 0.6],
                  [0.0, 1.0], [1.0, 1.0]])],
}


def _draw_digit(d: _Drawing, digit: int, center: np.ndarray) -> None:
    height = d.rng.uniform(16, 22)
    width = min(d.opts.stroke_width_px, 3.0)
    for stroke in _DIGITS[digit]:
        pts = (stroke - [0.5, 0.5]) * [height * 0.6, height] + center
        d.add(resample_polyline(pts, 1.0), width=width)


# ---------------------------------------------------------------- rendering


def composite(background: np.ndarray, layer: np.ndarray) -> np.ndarray:
    """The RGBA layer over an RGB uint8 background."""
    a = layer[..., 3:4].astype(np.float32) / 255.0
    out = background.astype(np.float32) * (1 - a) + layer[..., :3].astype(np.float32) * a
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode and decode an RGB image as JPEG at the given quality (70..100)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def draw_sketch(background: np.ndarray, steps: Sequence[Sequence[SymbolSpec]], opts: DrawOptions,
                seed: int = 0, jpeg_quality: int | None = None, background_name: str = "") -> SynthSketch:
    """Draw the given steps (step i in palette step i+1's colour) onto an RGB uint8 background."""
    if background.ndim != 3 or background.shape[2] != 3 or background.dtype != np.uint8:
        raise ValueError(f"background must be an (H, W, 3) uint8 RGB image, got {background.shape} {background.dtype}")
    entries = sorted(opts.palette.entries, key=lambda e: e.step)
    if len(steps) > len(entries):
        raise ValueError(f"{len(steps)} steps but the palette has only {len(entries)} colours")
    rng = np.random.default_rng(seed)
    strokes: list[StrokePath] = []
    truth_steps = []
    t0 = 0.0
    for entry, specs in zip(entries, steps):
        ref = np.asarray(entry.references[0], float)
        color = tuple(int(c) for c in np.clip(ref + rng.integers(-opts.color_jitter, opts.color_jitter + 1, 3), 0, 255))
        d = _Drawing(color, opts, rng)
        for spec in specs:
            d.symbols.append(_draw_arrow(d, spec) if isinstance(spec, ArrowSpec) else _draw_circle(d, spec))
        strokes.extend(_shift_times(s, t0) for s in d.strokes)
        t0 = float(strokes[-1].times[-1]) + 0.5 if strokes else t0
        truth_steps.append(Step(entry.step, entry.name, tuple(d.symbols)))
    h, w = background.shape[:2]
    layer = render_layer(strokes, w, h, opts.opacity)
    image = composite(background, layer)
    if jpeg_quality is not None:
        image = jpeg_roundtrip(image, jpeg_quality)
    truth = Instruction(w, h, tuple(truth_steps))
    return SynthSketch(image, layer, tuple(strokes), truth, opts.style, background_name)


def _shift_times(s: StrokePath, t0: float) -> StrokePath:
    return StrokePath(s.points, s.widths, s.times + t0, s.color, s.filled)


# ---------------------------------------------------------------- backgrounds


class BackgroundSource(Protocol):
    """Where the images a sketch is drawn on come from (real frames, sim renders, clutter)."""

    name: str

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, str]:
        """An (height, width, 3) uint8 RGB image and a short name for it."""


@dataclass
class FolderBackgrounds:
    """Images from a folder (the real robot scenes, or saved sim renders), scaled to cover."""

    folder: Path
    name: str = "folder"

    def __post_init__(self) -> None:
        self.files = sorted(p for p in Path(self.folder).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
        if not self.files:
            raise FileNotFoundError(f"no PNG/JPEG images in {self.folder}")

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, str]:
        path = self.files[int(rng.integers(len(self.files)))]
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"cannot read background image {path}")
        return cover_image(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), width, height), path.name


def cover_image(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """``img`` scaled to cover width x height [px] and cropped about its centre."""
    h, w = img.shape[:2]
    scale = max(width / w, height / h)
    resized = cv2.resize(img, (max(width, round(w * scale)), max(height, round(h * scale))), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    y0 = (resized.shape[0] - height) // 2
    x0 = (resized.shape[1] - width) // 2
    return np.ascontiguousarray(resized[y0:y0 + height, x0:x0 + width])


# Object colours of a cluttered table: wood, a light-blue sink, grey metal, and green, blue,
# red and yellow objects in the palette's hue families but in room light (darker, duller).
_CLUTTER_RGB = [(196, 120, 60), (170, 100, 50), (150, 205, 220), (120, 120, 125), (40, 130, 60),
                (30, 70, 150), (190, 35, 40), (225, 200, 90), (60, 60, 70), (230, 230, 225), (75, 140, 85),
                (150, 70, 85)]


@dataclass
class ProceduralClutter:
    """Random cluttered tabletops: a wood-grain ground and saturated objects, seeded."""

    name: str = "procedural_clutter"

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, str]:
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        base = np.array(_CLUTTER_RGB[int(rng.integers(2))], np.float32)
        grain = np.sin(yy / rng.uniform(3, 9) + 2.0 * np.sin(xx / rng.uniform(40, 120))) * rng.uniform(6, 16)
        img = base[None, None, :] + grain[..., None] + (xx / width - 0.5)[..., None] * rng.uniform(-40, 40)
        img = img.astype(np.float32)
        for _ in range(int(rng.integers(6, 16))):
            _clutter_object(img, rng, width, height)
        img += rng.normal(0, 3.0, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8), f"clutter_{int(rng.integers(1 << 30))}"


def _clutter_object(img: np.ndarray, rng: np.random.Generator, width: int, height: int) -> None:
    color = np.array(_CLUTTER_RGB[int(rng.integers(len(_CLUTTER_RGB)))], float) * rng.uniform(0.8, 1.1)
    c = (int(rng.integers(width)), int(rng.integers(height)))
    size = int(rng.integers(max(8, min(width, height) // 20), max(12, min(width, height) // 5)))
    kind = int(rng.integers(4))
    col = tuple(float(v) for v in np.clip(color, 0, 255))
    if kind == 0:
        cv2.circle(img, c, size, col, -1, cv2.LINE_AA)
    elif kind == 1:
        cv2.ellipse(img, (c, (size * 2.0, size * rng.uniform(0.5, 1.5)), rng.uniform(0, 180)), col, -1, cv2.LINE_AA)
    elif kind == 2:
        box = cv2.boxPoints((c, (size * 2.0, size * rng.uniform(0.6, 2.0)), rng.uniform(0, 180)))
        cv2.fillPoly(img, [np.round(box).astype(np.int32)], col, cv2.LINE_AA)
    else:  # a thin rod or edge: grey/brown only, the inks' hues are never drawn as thin lines
        p2 = (c[0] + int(rng.integers(-size * 3, size * 3)), c[1] + int(rng.integers(-size * 3, size * 3)))
        cv2.line(img, c, p2, (110.0, 105.0, 100.0), int(rng.integers(2, 6)), cv2.LINE_AA)


# ---------------------------------------------------------------- random instructions


def random_steps(rng: np.random.Generator, width: int, height: int, stroke_width: float,
                 n_steps: int | None = None, dual_arm: bool = False) -> list[list[SymbolSpec]]:
    """A random 1-3 step RoVI instruction whose symbols do not overlap, in pixels.

    Each step is one of: an arrow (tail marker none/ring/dot), a circle with an arrow leaving
    its rim (pick and place), a plain circle (pick) or a circle with a rotation arrow.
    """
    n = int(rng.integers(1, 4)) if n_steps is None else n_steps
    taken: list[tuple[float, float, float, float]] = []
    steps: list[list[SymbolSpec]] = []
    for i in range(n):
        for _ in range(200):
            spec = _random_symbol(rng, width, height, stroke_width, arm=(i % 2 + 1) if dual_arm else None)
            box = _spec_box(spec, stroke_width)
            if _inside(box, width, height) and not any(_overlap(_grow(box, 14 + 2 * stroke_width), t) for t in taken):
                taken.append(box)
                steps.append([spec])
                break
        else:
            break
    return steps


def _random_symbol(rng: np.random.Generator, width: int, height: int, w: float, arm: int | None) -> SymbolSpec:
    short = min(width, height)
    kind = rng.choice(["arrow", "circle_arrow", "circle", "rotation"], p=[0.45, 0.3, 0.1, 0.15])
    r_min = max(18.0, 3.2 * w)
    radius = float(rng.uniform(r_min, max(r_min + 4.0, short * 0.14)))
    x, y = float(rng.uniform(0, width)), float(rng.uniform(0, height))
    if kind == "circle":
        return CircleSpec((x, y), radius, arm=arm)
    if kind == "rotation":
        return CircleSpec((x, y), radius, rotation_deg=float(rng.choice([-1, 1]) * rng.uniform(60, 140)), arm=arm)
    l_min = max(50.0, 7 * w)
    length = float(rng.uniform(l_min, max(l_min + 20.0, short * 0.6)))
    if kind == "circle_arrow":
        length += radius
    ang = rng.uniform(0, 2 * math.pi)
    head = (x + length * math.cos(ang), y + length * math.sin(ang))
    bend = float(rng.uniform(-0.3, 0.3))
    marker = "circle" if kind == "circle_arrow" else str(rng.choice(["none", "ring", "dot"]))
    return ArrowSpec((x, y), head, bend, marker, radius, arm)


def _spec_box(spec: SymbolSpec, w: float) -> tuple[float, float, float, float]:
    """A box around everything the spec draws: strokes, head, digit."""
    m = _head_size(w) * 1.2 + w + (26 if spec.arm is not None else 4)
    if isinstance(spec, CircleSpec):
        r = spec.radius * (1.15 if spec.rotation_deg is None else 1.3) + (2.5 * w + 8 if spec.rotation_deg is not None else 0) + m
        return (spec.center[0] - r, spec.center[1] - r, spec.center[0] + r, spec.center[1] + r)
    xs, ys = [spec.tail[0], spec.head[0]], [spec.tail[1], spec.head[1]]
    length = math.dist(spec.tail, spec.head)
    r = (spec.circle_radius * 1.15 if spec.tail_marker == "circle" else 0) + abs(spec.bend) * length + m
    return (min(xs) - r, min(ys) - r, max(xs) + r, max(ys) + r)


def _inside(box: tuple[float, float, float, float], width: int, height: int) -> bool:
    return box[0] >= 2 and box[1] >= 2 and box[2] <= width - 2 and box[3] <= height - 2


def _grow(box: tuple[float, float, float, float], m: float) -> tuple[float, float, float, float]:
    return (box[0] - m, box[1] - m, box[2] + m, box[3] + m)


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
