"""Keypoints from RoVI sketches: arrows (tail, shaft waypoints, head) and circles, per step.

Three inputs: (a) a camera frame with the sketch drawn onto it (PNG/JPEG, RGB or RGBA),
(b) the sketch layer alone on a transparent background (RGBA), (c) vector strokes as JSON
{"width", "height", "strokes": [{"color": [r, g, b], "width": px, "points": [[x, y, t], ...]}]}
on a canvas of at most MAX_CANVAS_PX a side and MAX_CANVAS_PIXELS in all.
Each is reduced to one binary ink mask per palette colour (hue families for (a), the alpha
channel for (b), the strokes rasterised exactly for (c)); on a frame, thin pens broken by
their blend with the background are bridged and unmixed back into whole strokes. Every
mask is then parsed the same way: skeleton -> graph of stroke pieces -> circles, heads,
shafts, digits; on a frame, shafts broken too far apart to bridge are joined up again
from the pieces left over, and a headless shaft to the head it points at across a faintly
inked gap.

Pixels: x right, y down; a pixel (i, j) covers [i, i+1) x [j, j+1), so its centre is (i+.5, j+.5).
"""

from __future__ import annotations

import functools
import json
import math
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from rovid import head_tips, ink_check
from rovid.instruction import (
    DEFAULT_PALETTE,
    Arrow,
    Circle,
    ImageFormatError,
    Instruction,
    KeypointWarning,
    NoSymbolsError,
    Palette,
    PaletteEntry,
    Point,
    Region,
    Step,
    Symbol,
)
from rovid.strokes import StrokePath, render_layer, resample_polyline


@dataclass(frozen=True)
class KeypointConfig:
    """Tunables of the extractor, pixels unless stated.

    waypoint_spacing_px: arc length between resampled shaft waypoints.
    min_ink_area_px: ink components smaller than this are noise.
    max_stroke_width_px: components whose typical thickness exceeds this are objects, not ink.
    min_circle_coverage_deg: the angle a stroke must sweep around its centre to be a circle.
    digit_max_size_px: the largest digit (1 or 2) written beside a symbol for the arm.
    strict: raise the first warning as an error instead of returning it.
    """

    palette: Palette = DEFAULT_PALETTE
    waypoint_spacing_px: float = 15.0
    min_ink_area_px: int = 20
    max_stroke_width_px: float = 18.0
    min_circle_coverage_deg: float = 290.0
    digit_max_size_px: float = 34.0
    strict: bool = False

    def __post_init__(self) -> None:
        if self.waypoint_spacing_px <= 0:
            raise ValueError(f"KeypointConfig.waypoint_spacing_px must be > 0, got {self.waypoint_spacing_px}")
        if not 180.0 <= self.min_circle_coverage_deg <= 360.0:
            raise ValueError(f"KeypointConfig.min_circle_coverage_deg must be in [180, 360], got {self.min_circle_coverage_deg}")


# ---------------------------------------------------------------- inputs -> ink masks


@dataclass(frozen=True)
class InkMasks:
    """One uint8 0/1 mask per palette colour name, the image size, and input-level warnings."""

    width: int
    height: int
    masks: dict[str, np.ndarray]
    warnings: tuple[KeypointWarning, ...] = ()
    rgb: np.ndarray | None = None  # the camera frame itself; None for exact (layer, vector) input
    strokes: dict[str, list[StrokePath]] | None = None  # vector input: the strokes per colour


@functools.lru_cache(maxsize=8)
def _hue_luts(palette: Palette, widen_deg: float = 0.0) -> dict[str, np.ndarray]:
    """Per palette colour, a 256-entry uint8 table: 1 where an OpenCV full-range hue (0..255
    for 0..360 degrees) is within the palette's tolerance (plus widen_deg) of a reference."""
    h = np.arange(256)
    tol = (palette.hue_tolerance_deg + widen_deg) * 256.0 / 360.0
    out = {}
    for entry in palette.entries:
        near = np.zeros(256, bool)
        for ref_deg in entry.hues_deg:
            ref = int(round(ref_deg * 256.0 / 360.0)) % 256
            near |= np.abs((h - ref + 128) % 256 - 128) <= tol
        out[entry.name] = near.astype(np.uint8)
    return out


def _level_lut(low: float, high: float = 1.0) -> np.ndarray:
    """A 256-entry uint8 table: 1 for 8-bit levels in [low, high] (fractions of 255)."""
    levels = np.arange(256)
    return ((levels >= low * 255) & (levels <= high * 255)).astype(np.uint8)


# Ink seen through JPEG chroma smear and anti-aliasing: a pixel within WEAK_REACH_PX of sure
# ink that is only roughly of the ink's hue (WEAK_HUE_DEG wider) and duller still counts.
WEAK_HUE_DEG = 10.0
WEAK_SATURATION = 0.30
WEAK_VALUE = 0.45
WEAK_REACH_PX = 1
CLOSE_PX = 3  # a frame's masks are closed with a square of this side (JPEG pinholes, stroke notches)


def _runs(table: np.ndarray) -> tuple[tuple[int, int], ...]:
    """The (first, last) levels of each run of set entries of a 256-entry 0/1 table."""
    on = np.concatenate([[0], (np.asarray(table) > 0).astype(np.int8), [0]])
    starts, ends = np.flatnonzero(np.diff(on) == 1), np.flatnonzero(np.diff(on) == -1) - 1
    return tuple((int(a), int(b)) for a, b in zip(starts, ends))


@dataclass(frozen=True)
class _Thresholds:
    """The level ranges of masks_from_rgb as runs of 8-bit levels (see _runs): per palette
    colour the sure and weak hues and saturations (under its cap), and for all colours the
    sure and weak values and the hues, saturations and values of vivid unknown ink."""

    sure_hue: tuple[tuple[tuple[int, int], ...], ...]
    weak_hue: tuple[tuple[tuple[int, int], ...], ...]
    sure_sat: tuple[tuple[tuple[int, int], ...], ...]
    weak_sat: tuple[tuple[tuple[int, int], ...], ...]
    sure_val: tuple[tuple[int, int], ...]
    weak_val: tuple[tuple[int, int], ...]
    other_hue: tuple[tuple[int, int], ...]
    vivid_sat: tuple[tuple[int, int], ...]
    vivid_val: tuple[tuple[int, int], ...]


@functools.lru_cache(maxsize=8)
def _thresholds(palette: Palette) -> _Thresholds:
    sure, weak, known = _hue_luts(palette), _hue_luts(palette, WEAK_HUE_DEG), _hue_luts(palette, UNKNOWN_HUE_MARGIN_DEG)
    outside = np.ones(256, bool)
    for entry in palette.entries:
        outside &= known[entry.name] == 0
    caps = [_level_lut(0.0, entry.max_saturation) for entry in palette.entries]
    return _Thresholds(
        tuple(_runs(sure[e.name]) for e in palette.entries), tuple(_runs(weak[e.name]) for e in palette.entries),
        tuple(_runs(_level_lut(palette.min_saturation) & cap) for cap in caps),
        tuple(_runs(_level_lut(WEAK_SATURATION) & cap) for cap in caps),
        _runs(_level_lut(palette.min_value)), _runs(_level_lut(WEAK_VALUE)), _runs(outside),
        _runs(_level_lut(UNKNOWN_SATURATION)), _runs(_level_lut(UNKNOWN_VALUE)))


def _in_runs(plane: np.ndarray, runs: tuple[tuple[int, int], ...], dst: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """dst set to 0/255 where an 8-bit plane's level lies in any of the runs (tmp: scratch of
    the same shape)."""
    if not runs:
        dst[...] = 0
        return dst
    cv2.inRange(plane, runs[0][0], runs[0][1], dst=dst)
    for lo, hi in runs[1:]:
        cv2.bitwise_or(dst, cv2.inRange(plane, lo, hi, dst=tmp), dst=dst)
    return dst


_WORKSPACE = threading.local()  # per thread: full-frame scratch planes, reused from call to call
SCRATCH_MAX_PIXELS = 1280 * 720  # frames up to this size keep their scratch planes (about 15 MB at most)


def _scratch(shape: tuple[int, ...], n: int) -> list[np.ndarray]:
    """n uint8 arrays of this shape owned by the calling thread, contents undefined.

    A fresh frame-sized array costs more to map in (page faults) than most of the passes
    over it, so the per-frame temporaries of masks_from_rgb and extract are kept, for frames
    of up to SCRATCH_MAX_PIXELS (larger ones get fresh arrays).
    """
    if shape[0] * shape[1] > SCRATCH_MAX_PIXELS:
        return [np.empty(shape, np.uint8) for _ in range(n)]
    pool = getattr(_WORKSPACE, "pool", None)
    if pool is None or pool[0] != shape:
        pool = (shape, [])
        _WORKSPACE.pool = pool
    arrays = pool[1]
    while len(arrays) < n:
        arrays.append(np.empty(shape, np.uint8))
    return arrays[:n]


def _scratch_hsv(shape: tuple[int, int, int]) -> np.ndarray:
    if shape[0] * shape[1] > SCRATCH_MAX_PIXELS:
        return np.empty(shape, np.uint8)
    hsv = getattr(_WORKSPACE, "hsv", None)
    if hsv is None or hsv.shape != shape:
        hsv = np.empty(shape, np.uint8)
        _WORKSPACE.hsv = hsv
    return hsv


def masks_from_rgb(rgb: np.ndarray, palette: Palette, scratch: bool = False) -> InkMasks:
    """Ink masks of a camera frame with a sketch on it, by hue family, saturation and value.

    scratch: the masks are this thread's scratch planes (see _scratch), overwritten by its
    next call (extract's own use); otherwise they are new arrays.

    Sure ink passes the palette's hue tolerance and saturation/value floors; around it, a
    rim of weaker evidence (JPEG's blurred chroma at the edges of thin strokes) is added by
    hysteresis, so a 2-px stroke stays one piece without letting large dull objects in.
    Each test is a range of levels of one HSV plane (see _thresholds), a few SIMD passes
    each; about 3 ms for 640x480 on one core.
    """
    h, w = rgb.shape[:2]
    n_colours = len(palette.entries)
    work = _scratch((h, w), 16 + n_colours)
    own = work[16:] if scratch else [np.empty((h, w), np.uint8) for _ in range(n_colours)]
    hsv = _scratch_hsv((h, w, 3))
    cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL, dst=hsv)
    hue, sat, val = work[:3]
    cv2.split(hsv, [hue, sat, val])
    sure, weak, tmp, tmp2 = work[3:7]
    free = work[7:16]
    th = _thresholds(palette)
    seen: dict[tuple[int, tuple[tuple[int, int], ...]], np.ndarray] = {}  # colours share level ranges

    def level(plane: int, runs: tuple[tuple[int, int], ...]) -> np.ndarray:
        if (plane, runs) not in seen:
            seen[plane, runs] = _in_runs((hue, sat, val)[plane], runs, free.pop() if free else np.empty((h, w), np.uint8), tmp)
        return seen[plane, runs]

    reach = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * WEAK_REACH_PX + 1, 2 * WEAK_REACH_PX + 1))
    kernel = np.ones((CLOSE_PX, CLOSE_PX), np.uint8)
    masks = {}
    for e, entry in enumerate(palette.entries):
        cv2.bitwise_and(level(1, th.sure_sat[e]), level(2, th.sure_val), dst=sure)
        cv2.bitwise_and(sure, _in_runs(hue, th.sure_hue[e], tmp2, tmp), dst=sure)
        if not cv2.countNonZero(sure):
            own[e][...] = 0
            masks[entry.name] = own[e]
            continue
        cv2.bitwise_and(level(1, th.weak_sat[e]), level(2, th.weak_val), dst=weak)
        cv2.bitwise_and(weak, _in_runs(hue, th.weak_hue[e], tmp2, tmp), dst=weak)
        cv2.bitwise_and(weak, cv2.dilate(sure, reach, dst=tmp), dst=weak)
        cv2.bitwise_or(weak, sure, dst=weak)
        masks[entry.name] = cv2.bitwise_and(cv2.morphologyEx(weak, cv2.MORPH_CLOSE, kernel, dst=tmp), 1, dst=own[e])
    vivid = cv2.bitwise_and(level(1, th.vivid_sat), level(2, th.vivid_val), dst=sure)
    if cv2.countNonZero(vivid):
        cv2.bitwise_and(vivid, _in_runs(hue, th.other_hue, tmp2, tmp), dst=vivid)
    cv2.bitwise_and(vivid, 1, dst=vivid)
    return InkMasks(w, h, masks, _unknown_strokes_in_frame(rgb, vivid, palette), rgb=rgb)


# A camera frame is full of saturated colour (wood, cans, labels), so only what looks drawn
# counts as ink of an unknown colour: vivid (UNKNOWN_SATURATION, UNKNOWN_VALUE), of a hue
# UNKNOWN_HUE_MARGIN_DEG beyond every palette family, pen-wide, long, and of even width.
UNKNOWN_SATURATION = 0.8
UNKNOWN_VALUE = 0.85
UNKNOWN_HUE_MARGIN_DEG = 15.0
UNKNOWN_MIN_LENGTH_PX = 60.0


def _unknown_strokes_in_frame(rgb: np.ndarray, mask: np.ndarray, palette: Palette) -> tuple[KeypointWarning, ...]:
    """Warnings for stroke-like marks in a vivid colour outside the palette, with their boxes.

    mask is 1 where a pixel is vivid and of a hue outside every palette family.
    """
    out = []
    for x, y, w, h, comp in ink_components(mask, 60):
        if max(w, h) < 40:
            continue
        dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
        hw = stroke_half_width(comp, dt)
        area = cv2.countNonZero(comp)
        length = area / (2.0 * hw + 1.0)
        thick = np.count_nonzero(dt > 2.0 * hw + 1.5) / area
        if 2 * hw > 14.0 or length < UNKNOWN_MIN_LENGTH_PX or thick > 0.15 or length < 1.5 * max(w, h) * 0.5:
            continue
        ink = comp[3:-3, 3:-3] > 0
        colour = np.median(rgb[y:y + h, x:x + w][ink], axis=0).astype(int).tolist()
        out.append(KeypointWarning(
            "unknown_colour", f"strokes of colour {colour} look drawn but are in no palette hue family "
            f"({', '.join(e.name for e in palette.entries)}); ignored (add the colour to the palette if it is a step)",
            Region(x, y, x + w, y + h)))
    return tuple(out)


def masks_from_layer(rgba: np.ndarray, palette: Palette) -> InkMasks:
    """Exact ink masks of a sketch layer on transparency (straight alpha, as PNG stores it).

    The alpha channel says which pixels are ink: those covered at least half as much as the
    inside of a stroke (the commonest alpha level, so a layer drawn at 40% opacity still
    counts, and strokes drawn over each other do not raise the bar). Each is classified by
    its own, un-premultiplied, colour against the palette's hue families; no background is
    involved.
    """
    rgba = np.ascontiguousarray(rgba)
    alpha = cv2.extractChannel(rgba, 3)
    hist = cv2.calcHist([alpha], [0], None, [256], [0, 256]).ravel()
    hist[:16] = 0  # faint anti-aliased rims
    full = float(np.argmax(hist)) if hist.any() else 255.0
    ink = alpha >= max(1.0, 0.5 * full)
    h, w = rgba.shape[:2]
    packed = rgba[ink][:, :3].astype(np.int32) @ np.array([1 << 16, 1 << 8, 1], np.int32)  # one int per colour
    colours, inverse = np.unique(packed, return_inverse=True)
    label = np.full(len(colours), -1)
    names = [e.name for e in palette.entries]
    for i, c in enumerate(colours.tolist()):
        entry = palette.classify_rgb((c >> 16, (c >> 8) & 255, c & 255))
        label[i] = -1 if entry is None else names.index(entry.name)
    per_pixel = np.full((h, w), -2, np.int32)
    per_pixel[ink] = label[inverse.ravel()]
    # closed like a frame's masks: the one-pixel notches where a hand's strokes meet (a V's
    # barb and the shaft) otherwise split the skeleton into spurs
    close = np.ones((3, 3), np.uint8)
    masks = {n: cv2.morphologyEx((per_pixel == i).astype(np.uint8), cv2.MORPH_CLOSE, close) for i, n in enumerate(names)}
    unknown = (per_pixel == -1).view(np.uint8)
    warnings = _unknown_ink_warnings(unknown, rgba[..., :3]) if cv2.countNonZero(unknown) else ()
    return InkMasks(w, h, masks, warnings)


def masks_from_strokes(doc: dict[str, Any], palette: Palette) -> InkMasks:
    """Exact ink masks of tablet strokes, each stroke rasterised with its own width."""
    width, height, strokes = _parse_stroke_doc(doc)
    by_name: dict[str, list[StrokePath]] = {e.name: [] for e in palette.entries}
    warnings = []
    for s in strokes:
        entry = palette.classify_rgb(s.color)
        if entry is None:
            warnings.append(KeypointWarning("unknown_colour", f"stroke colour {list(s.color)} is in no palette hue family "
                                            f"({', '.join(e.name for e in palette.entries)}); the stroke is ignored",
                                            _points_region(s.points, s.widths.max(), width, height)))
            continue
        by_name[entry.name].append(s)
    masks = {n: (render_layer(ss, width, height)[..., 3] >= 128).astype(np.uint8) for n, ss in by_name.items()}
    return InkMasks(width, height, masks, tuple(warnings), strokes=by_name)


# The largest vector-stroke canvas accepted: the strokes are rasterised at its size (4x
# supersampled per stroke), so memory grows with its area; a tablet's screen is well within.
MAX_CANVAS_PX = 8192  # a side
MAX_CANVAS_PIXELS = 1 << 23  # width x height (a 3840 x 2160 screen fits; 4096 x 4096 does not)


def _parse_stroke_doc(doc: dict[str, Any]) -> tuple[int, int, list[StrokePath]]:
    try:
        width, height = int(doc["width"]), int(doc["height"])
        strokes = []
        for i, s in enumerate(doc["strokes"]):
            pts = np.asarray(s["points"], dtype=np.float64)
            if pts.ndim != 2 or pts.shape[1] < 2 or len(pts) == 0:
                raise ImageFormatError(f"stroke {i}: points must be a non-empty list of [x, y, t]")
            times = pts[:, 2] if pts.shape[1] > 2 else np.zeros(len(pts))
            color = tuple(int(c) for c in s["color"])
            widths = np.full(len(pts), float(s["width"]))
            strokes.append(StrokePath(pts[:, :2], widths, times, color, bool(s.get("fill", False))))
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, ImageFormatError):
            raise
        raise ImageFormatError(f"vector-stroke JSON is malformed ({e!r}); expected "
                               '{"width", "height", "strokes": [{"color", "width", "points"}]}') from e
    if width <= 0 or height <= 0:
        raise ImageFormatError(f"vector-stroke JSON: width and height must be positive, got {width}x{height}")
    if width > MAX_CANVAS_PX or height > MAX_CANVAS_PX or width * height > MAX_CANVAS_PIXELS:
        raise ImageFormatError(f"vector-stroke JSON: a {width}x{height} px canvas is too large (at most {MAX_CANVAS_PX} px "
                               f"a side and {MAX_CANVAS_PIXELS} px in all: strokes are rasterised at the canvas size; "
                               "scale the drawing down)", Region(0, 0, width, height))
    for i, s in enumerate(strokes):
        _check_stroke_extent(i, s, width, height)
    return width, height, strokes


def _check_stroke_extent(i: int, s: StrokePath, width: int, height: int) -> None:
    """Refuse a stroke (index i) with a point or pen width no drawing on a width x height px
    canvas has: not finite, or farther off the canvas than the canvas is large (a tablet
    records a little past its edge, never that far)."""
    canvas = Region(0, 0, width, height)
    pen = float(s.widths[0])
    if not (math.isfinite(pen) and 0 < pen <= max(width, height)):
        raise ImageFormatError(f"stroke {i}: width {pen!r} px is not in (0, {max(width, height)}] for a "
                               f"{width}x{height} canvas", canvas)
    pts = s.points
    bad = ~np.isfinite(pts).all(axis=1) | (pts[:, 0] < -width) | (pts[:, 0] > 2 * width) \
        | (pts[:, 1] < -height) | (pts[:, 1] > 2 * height)
    if bad.any():
        k = int(np.argmax(bad))
        raise ImageFormatError(f"stroke {i}: point {k} ({float(pts[k, 0])!r}, {float(pts[k, 1])!r}) is not finite or lies far off "
                               f"the {width}x{height} canvas (x in [{-width}, {2 * width}], y in [{-height}, {2 * height}] "
                               "px expected)", canvas)


def _unknown_ink_warnings(unknown: np.ndarray, rgb: np.ndarray) -> tuple[KeypointWarning, ...]:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(unknown, connectivity=8)
    out = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if area < 20:
            continue
        colour = np.median(rgb[labels == i], axis=0).astype(int).tolist()
        out.append(KeypointWarning("unknown_colour", f"ink of colour {colour} is in no palette hue family; ignored",
                                   Region(int(x), int(y), int(x + w), int(y + h))))
    return tuple(out)


def _points_region(points: np.ndarray, width: float, w: int, h: int) -> Region:
    pad = width / 2 + 1
    return Region(max(0, int(points[:, 0].min() - pad)), max(0, int(points[:, 1].min() - pad)),
                  min(w, int(math.ceil(points[:, 0].max() + pad))), min(h, int(math.ceil(points[:, 1].max() + pad))))


def load_masks(source: str | Path | np.ndarray | dict[str, Any], palette: Palette = DEFAULT_PALETTE,
               scratch: bool = False) -> InkMasks:
    """Ink masks of any input form: a file path (PNG, JPEG, JSON), an RGB/RGBA array, a stroke dict.

    Arrays are RGB(A) uint8. An RGBA image is a sketch layer when a tenth or more of it is
    transparent; otherwise its alpha is ignored and it is treated as a camera frame.
    scratch: a frame's masks may be this thread's scratch planes (see masks_from_rgb).
    """
    if isinstance(source, dict):
        return masks_from_strokes(source, palette)
    if isinstance(source, (str, Path)):
        source = _read_file(Path(source))
        if isinstance(source, dict):
            return masks_from_strokes(source, palette)
    img = np.asarray(source)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ImageFormatError(f"expected an (H, W, 3|4) uint8 RGB(A) image, got {img.shape} {img.dtype}")
    if img.shape[2] == 4 and np.mean(cv2.extractChannel(np.ascontiguousarray(img), 3) < 250) >= 0.1:
        return masks_from_layer(img, palette)
    return masks_from_rgb(np.ascontiguousarray(img[..., :3]), palette, scratch)


def _read_file(path: Path) -> np.ndarray | dict[str, Any]:
    if not path.is_file():
        raise ImageFormatError(f"no such file: {path}")
    if path.suffix.lower() == ".json":
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ImageFormatError(f"{path} is not valid JSON: {e}") from e
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim not in (2, 3):
        raise ImageFormatError(f"{path} could not be read as a PNG or JPEG image")
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.dtype != np.uint8:
        img = (img / 257).astype(np.uint8)
    code = cv2.COLOR_BGRA2RGBA if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(img, code)


# ---------------------------------------------------------------- skeleton


def _zhang_suen_lut(first: bool) -> np.ndarray:
    lut = np.zeros(256, bool)
    for code in range(256):
        p = [(code >> i) & 1 for i in range(8)]  # P2 (N), P3 (NE), ... P9 (NW), clockwise
        b = sum(p)
        a = sum(1 for i in range(8) if p[i] == 0 and p[(i + 1) % 8] == 1)
        p2, _, p4, _, p6, _, p8, _ = p
        cond = (p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0) if first else (p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0)
        lut[code] = 2 <= b <= 6 and a == 1 and cond
    return lut


def _redundant_lut() -> np.ndarray:
    """Pixels whose set neighbours form one 8-connected group and that are not line ends."""
    lut = np.zeros(256, bool)
    for code in range(256):
        p = [(code >> i) & 1 for i in range(8)]
        if sum(p) < 2:
            continue
        parent = list(range(8))

        def find(i: int) -> int:
            while parent[i] != i:
                i = parent[i]
            return i

        for i in range(8):
            for j in ((i + 1) % 8, (i + 2) % 8) if i % 2 == 0 else ((i + 1) % 8,):
                if p[i] and p[j]:
                    parent[find(i)] = find(j)
        lut[code] = len({find(i) for i in range(8) if p[i]}) == 1
    return lut


_ZS1, _ZS2, _REDUNDANT = _zhang_suen_lut(True), _zhang_suen_lut(False), _redundant_lut()
_REDUNDANT_LIST = _REDUNDANT.tolist()  # for the pixel-by-pixel part of _drop_redundant
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)


def _offsets(width: int) -> np.ndarray:
    """Flat-index offsets of N, NE, E, SE, S, SW, W, NW in a row-major image of this width."""
    return np.array([-width, -width + 1, 1, width + 1, width, width - 1, -1, -width - 1])


def _codes(flat: np.ndarray, idx: np.ndarray, offs: np.ndarray) -> np.ndarray:
    code = np.zeros(len(idx), np.uint8)
    for bit, off in enumerate(offs):
        code |= flat[idx + off] << bit
    return code


def _code_kernel() -> np.ndarray:
    """3x3 weights that turn a 0/1 image into each pixel's neighbour code (bit i = offset i
    of _offsets: N, NE, E, SE, S, SW, W, NW)."""
    k = np.zeros((3, 3), np.float32)
    for bit, (dy, dx) in enumerate(((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))):
        k[1 + dy, 1 + dx] = 1 << bit
    return k


_CODE_KERNEL = _code_kernel()
_ZS_LUTS = (_ZS1.astype(np.uint8), _ZS2.astype(np.uint8))


def thin(mask: np.ndarray) -> np.ndarray:
    """One-pixel-wide 8-connected skeleton of a 0/1 mask (Zhang-Suen, then corner clean-up).

    The mask must have a zero border of at least one pixel. Each sub-iteration is a few
    OpenCV calls: neighbour codes by a 3x3 filter, a 256-entry table of the deletable codes,
    a subtraction; after the first round only the box around the last round's deletions
    is looked at (thick heads and dots take the most rounds, and they are small).
    """
    m = mask.astype(np.uint8)
    h, w = m.shape
    box = (0, 0, w, h)  # x0, y0, x1, y1: where pixels may still be deleted this round
    while True:
        killed = None  # bounding box of this round's deletions
        for lut in _ZS_LUTS:
            x0, y0, x1, y1 = box
            cx0, cy0, cx1, cy1 = max(0, x0 - 1), max(0, y0 - 1), min(w, x1 + 1), min(h, y1 + 1)
            window = m[cy0:cy1, cx0:cx1]  # the box and its neighbours, for the codes
            code = cv2.filter2D(window, cv2.CV_8U, _CODE_KERNEL, borderType=cv2.BORDER_CONSTANT)  # codes <= 255: exact
            kill = (cv2.LUT(code, lut) & window)[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]
            if cv2.countNonZero(kill):
                m[y0:y1, x0:x1] -= kill
                bx, by, bw, bh = cv2.boundingRect(kill)
                k = (x0 + bx, y0 + by, x0 + bx + bw, y0 + by + bh)
                killed = k if killed is None else (min(killed[0], k[0]), min(killed[1], k[1]),
                                                   max(killed[2], k[2]), max(killed[3], k[3]))
        if killed is None:
            break
        # next round, only pixels next to a deletion (or next to one in its first half) can go
        box = (max(0, killed[0] - 2), max(0, killed[1] - 2), min(w, killed[2] + 2), min(h, killed[3] + 2))
    _drop_redundant(m)
    return m


def _drop_redundant(m: np.ndarray) -> None:
    """Delete, in raster order, the skeleton pixels of m (in place) whose neighbours stay one
    8-connected group without them (see _redundant_lut): the corners of staircase steps."""
    flat = m.ravel()
    offs = _offsets(m.shape[1])
    idx = np.flatnonzero(flat)
    codes = _codes(flat, idx, offs)
    redundant = _REDUNDANT[codes]
    cand = idx[redundant]
    if len(cand) == 0:
        return
    # deleting one pixel changes only its neighbours' codes: a candidate with no candidate
    # next to it goes whatever the order; the others are decided one by one in raster order,
    # each deletion clearing its bit in the codes of the candidates next to it
    is_cand = np.zeros(len(flat), bool)
    is_cand[cand] = True
    next_to = is_cand[cand[:, None] + offs]  # (n, 8): which neighbours are candidates
    crowded = next_to.any(axis=1)
    flat[cand[~crowded]] = 0
    code = dict(zip(cand[crowded].tolist(), codes[redundant][crowded].tolist()))
    table = _REDUNDANT_LIST
    steps = offs.tolist()
    for i, near in zip(code, next_to[crowded].tolist()):
        if table[code[i]]:
            flat[i] = 0
            for bit, (off, is_near) in enumerate(zip(steps, near)):
                if is_near:
                    code[i + off] &= ~(1 << ((bit + 4) % 8))  # i is its neighbour's opposite neighbour


def thin_all(masks: Sequence[np.ndarray]) -> list[np.ndarray]:
    """thin() of each 0/1 mask (each with a zero border of at least two pixels), in one
    call on the masks laid side by side: on small pieces thin() costs its calls, not its
    pixels, and thinning looks no further than a pixel's neighbours, so the pieces do not
    touch one another."""
    if len(masks) < 2:
        return [thin(m) for m in masks]
    cuts = np.cumsum([0] + [m.shape[1] for m in masks]).tolist()
    row = np.zeros((max(m.shape[0] for m in masks), cuts[-1]), np.uint8)
    for m, a, b in zip(masks, cuts[:-1], cuts[1:]):
        row[:m.shape[0], a:b] = m
    row = thin(row)
    return [row[:m.shape[0], a:b] for m, a, b in zip(masks, cuts[:-1], cuts[1:])]


# ---------------------------------------------------------------- stroke graph


def _polyline_length(pts: np.ndarray) -> float:
    """The length (px) of a polyline of points (N, 2)."""
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())


def _arc_lengths(pts: np.ndarray) -> np.ndarray:
    """The distance (px) along a polyline of points (N, 2) from its first point to each."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


@dataclass
class Node:
    """A graph node in crop pixel coordinates: a line end, a junction, or a thick blob."""

    kind: str  # "end", "junction", "blob"
    xy: np.ndarray
    blob: np.ndarray | None = None  # for blobs: (N, 2) x, y of the blob's pixels


@dataclass
class Edge:
    """A chain of skeleton pixels (N, 2) x, y from node a to node b."""

    a: int
    b: int
    pts: np.ndarray

    @functools.cached_property
    def length(self) -> float:
        """Arc length in pixels (pts is never changed after construction)."""
        return _polyline_length(self.pts) if len(self.pts) > 1 else 0.0

    def from_node(self, n: int) -> np.ndarray:
        """Points ordered starting at node n."""
        return self.pts if self.a == n else self.pts[::-1]


@dataclass
class Graph:
    nodes: list[Node]
    edges: list[Edge]
    half_width: float

    def incident(self, n: int) -> list[int]:
        return [i for i, e in enumerate(self.edges) if e.a == n or e.b == n]

    def other(self, e: int, n: int) -> int:
        edge = self.edges[e]
        return edge.b if edge.a == n else edge.a


def _blob_regions(comp: np.ndarray, dt: np.ndarray, hw: float) -> list[np.ndarray]:
    """Parts of the component much thicker than its strokes (filled heads, tail dots)."""
    rho = 1.8 * hw + 0.9
    core = (dt > rho).astype(np.uint8)
    if not core.any():
        return []
    opened = _dilate_near(core, int(math.ceil(rho))) & comp
    n, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    return [labels == i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= 12]


EDGE_RIDGE_MAX_DT = 1.25  # ridge points this near the ink's edge (px) are a 2 px pen's centre line ...
EDGE_RIDGE_MIN_PX = 6  # ... when there are at least this many (a 3 px stretch of it); fewer are corners


def stroke_half_width(comp: np.ndarray, dt: np.ndarray) -> float:
    """Typical half-width (px) of the strokes in a component: the commonest ridge height of its
    distance transform (heads, dots and objects spread out, shafts pile up), less the half
    pixel by which the transform overshoots the ink's edge. The sharp corners of a filled
    head are ridge points at the edge too, and a short arrow's shaft has only a few ridge
    points of its own: a handful at the edge are left out."""
    ridge = (dt >= cv2.dilate(dt, np.ones((3, 3), np.uint8))) & (comp > 0)
    edge = ridge & (dt <= EDGE_RIDGE_MAX_DT)
    if cv2.countNonZero(edge.view(np.uint8)) < EDGE_RIDGE_MIN_PX:
        ridge &= ~edge
    vals = dt[ridge]
    if len(vals) == 0:
        return 1.0
    hist = np.bincount(np.round(vals * 2).astype(int))
    return max(1.0, hist.argmax() / 2.0 - 0.5)


STROKE_RIDGE_MIN_SHARE = 0.5  # a component with at least this share of its ridge no wider than a pen is strokes


def _partly_stroke(comp: np.ndarray, dt: np.ndarray, max_width: float) -> bool:
    """Whether a component whose typical thickness is over max_width (px) still runs mostly
    at a pen's width (see stroke_half_width): a wide pen's V with a barb drawn back along
    the shaft, twice as wide where the two merged, whose commonest ridge height is just
    over the limit. An object of the ink's hue is thick nearly all through."""
    ridge = (dt >= cv2.dilate(dt, np.ones((3, 3), np.uint8))) & (comp > 0)
    heights = dt[ridge]
    return len(heights) > 0 and float(np.mean(2 * (heights - 0.5) <= max_width)) >= STROKE_RIDGE_MIN_SHARE


WIDE_PEN_MARGIN_PX = 4.0  # a component up to this much thicker than the widest pen may still be one ...
WIDE_PEN_MAX_SOLIDITY = 0.7  # ... when it fills at most this much of its convex hull


def _wide_pen_stroke(comp: np.ndarray, hw: float, max_width: float) -> bool:
    """Whether a component a little thicker than max_width (px; by WIDE_PEN_MARGIN_PX at
    most) is still a stroke: the widest pen, widened where a hand slows and by its blend with
    a dark background, drawn as a short arrow, whose V head and shaft leave most of their
    convex hull empty. The face of an object of the ink's hue is (nearly) convex."""
    if 2 * hw > max_width + WIDE_PEN_MARGIN_PX:
        return False
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contours, key=cv2.contourArea)
    return cv2.contourArea(outline) <= WIDE_PEN_MAX_SOLIDITY * cv2.contourArea(cv2.convexHull(outline))


INK_OBJECT_RGB_DISTANCE = 45.0  # thin and thick parts further apart than this in RGB are ink and an object
OBJECT_MAX_FAR_FRACTION = 0.5  # at most this fraction of what a split takes away lies away from the thick parts
OBJECT_MIN_CORE_PX = 150  # an object's thick core has at least this many pixels ...
OBJECT_MIN_CORE_FRACTION = 0.1  # ... and this fraction of its component's, unless the thin parts ...
OBJECT_EDGE_RGB_DISTANCE = 15.0  # ... are this near its colour (RGB): the object's edges, not a stroke


def _head_length(hw: float) -> float:
    """The typical arrowhead length (px) for a pen of half-width hw: the synthesiser's and a
    hand's, a barb's length scale."""
    return max(14.0, 8.4 * hw)


def _dilate_near(mask: np.ndarray, k: int) -> np.ndarray:
    """mask dilated by a (2k+1)-px ellipse, computed only around its set pixels (a thick
    part is usually a small piece of a large crop)."""
    bx, by, bw, bh = cv2.boundingRect(mask)
    h, w = mask.shape
    x0, y0, x1, y1 = max(0, bx - k), max(0, by - k), min(w, bx + bw + k), min(h, by + bh + k)
    out = np.zeros_like(mask)
    out[y0:y1, x0:x1] = cv2.dilate(mask[y0:y1, x0:x1], cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
    return out


def separate_objects_by_colour(comp: np.ndarray, rgb: np.ndarray, dt: np.ndarray, hw: float,
                               max_half_width: float = 9.0, entry: PaletteEntry | None = None) -> np.ndarray:
    """The component without a same-hue object the ink touches or crosses, split off by colour.

    The thick parts of a component are heads and dots (the ink's own colour) or objects of
    the ink's hue family (a blue bowl under a blue arrow: darker, duller). When the median
    colour of the thick parts differs from that of the stroke centres (or, where those are
    the object's own edges, from the component's most vivid tenth) and is duller, every
    pixel goes to the nearer of the two colours and the ink's are kept, unless most of what
    that takes away lies away from the thick parts (OBJECT_MAX_FAR_FRACTION). Where there
    are no thick parts, or they are the ink's colour, a flat face of the object may still be
    split off (_split_off_face); otherwise the component is returned as it is. Where some
    thick parts are of the ink's colour (a filled head beside a block the tail touches: see
    _ink_coloured_cores), the object's colour is that of the others, and a pixel nearer the
    colour of those parts is ink too: the blend of a thin shaft may lie nearer the object
    than the head does. Given the ink's palette entry, what the split takes away from the
    thick parts goes back where it unmixes as the ink (see _stroke_blend). max_half_width
    caps hw: a big object swamps its estimate.
    """
    hw = min(hw, max_half_width)  # an object's bulk can swamp the strokes' width estimate
    rho = max(3.0, 2.0 * hw + 1.5)
    core = (dt > rho).astype(np.uint8)
    k = int(math.ceil(rho)) + 2
    if cv2.countNonZero(core) < 12:
        return _split_off_face(comp, rgb, dt, k, entry)
    near_core = _dilate_near(core, k)
    thin = (comp > 0) & (near_core == 0) & (dt >= hw)  # stroke centres: the least blended ink
    obj = np.median(rgb[core > 0], axis=0).astype(np.float32)  # (medians of 8-bit levels are exact in float32)
    ink = np.median(rgb[thin], axis=0).astype(np.float32) if np.count_nonzero(thin) >= 12 else obj
    n_core = cv2.countNonZero(core)
    own_edges = float(np.linalg.norm(ink - obj)) <= OBJECT_EDGE_RGB_DISTANCE
    if not _apart(obj, ink) and n_core >= OBJECT_MIN_CORE_PX and (
            own_edges or n_core >= OBJECT_MIN_CORE_FRACTION * cv2.countNonZero(comp)):
        # a bulky core (an object, not a head) whose thin parts may be its own edges and
        # corners: take the ink's colour from the most vivid (highest-chroma) tenth of the
        # component's inner pixels instead. A core that small a part of its component may
        # be a head's (the thin parts its shaft, a little more blended): it is an object's
        # only when the thin parts are its colour, not the shaft's
        inner = rgb[(comp > 0) & (dt >= 1.5)]  # 8-bit levels (their medians are exact in float32)
        if len(inner) >= 12:
            ink = _most_vivid(inner)
        bright = inner[inner.max(axis=1) >= INK_MIN_PEAK_VALUE * 255]
        if not _apart(obj, ink) and float(obj.max()) < INK_MIN_PEAK_VALUE * 255 and len(bright) >= 12:
            # a dull object far bigger than the strokes on it (fewer than a tenth of its
            # pixels): the ink is what is as bright as ink is (see _vivid)
            ink = np.median(bright, axis=0).astype(np.float32)
    if not _apart(obj, ink):
        return _split_off_face(comp, rgb, dt, k, entry)
    inks = [ink]
    own = _ink_coloured_cores(core, rgb, ink)
    if own is not None:  # a filled head or a dot beside the object: the object is the rest
        obj = np.median(rgb[(core > 0) & (own == 0)], axis=0).astype(np.float32)
        inks.append(np.median(rgb[own > 0], axis=0).astype(np.float32))
        near_core = _dilate_near(core & (1 - own), k)
    pix = [rgb[..., c].astype(np.float32) for c in range(3)]
    to_obj = sum((p - o) ** 2 for p, o in zip(pix, obj))
    closer = functools.reduce(np.logical_or, [sum((p - i) ** 2 for p, i in zip(pix, c)) < to_obj for c in inks])
    kept = (comp & closer).astype(np.uint8)
    removed = (comp > 0) & (kept == 0)
    if np.count_nonzero(removed & (near_core == 0)) > OBJECT_MAX_FAR_FRACTION * np.count_nonzero(removed):
        # an object is its thick core and the rim around it: what lies mostly away from the
        # thick parts is stroke, told apart by the backgrounds it crosses (a green pen over
        # a blue block), and a tail ring's blob the "object"
        return comp
    if entry is not None:
        kept |= _stroke_blend(removed & (near_core == 0), rgb, entry)
    return cv2.morphologyEx(kept, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)) if hw >= 1.5 else kept


def _most_vivid(pix: np.ndarray) -> np.ndarray:
    """The median colour (float32 RGB) of the most vivid (highest-chroma) tenth of pixels
    (N x 3, 8-bit levels): the least blended ink among them."""
    hi, lo = _channel_range(pix)
    chroma = hi - lo
    top = np.partition(chroma, int(0.9 * (len(chroma) - 1)))[int(0.9 * (len(chroma) - 1))]
    return np.median(pix[chroma >= top], axis=0).astype(np.float32)


FACE_MIN_DEPTH_PX = 2.5  # a face's pixels lie this deep (px) in its component, clear of the blend along its rim
FACE_MIN_PX = 100  # a flat face shows at least this many of them ...
FACE_MAX_SPREAD = 10.0  # ... all of one colour: their median deviation from it, largest channel (8-bit levels)
FACE_MAX_PIECE_PX = 12  # a split that leaves more than one piece smaller than this has cut a textured object up


def _split_off_face(comp: np.ndarray, rgb: np.ndarray, dt: np.ndarray, k: int, entry: PaletteEntry | None) -> np.ndarray:
    """The component without the flat face of a same-hue object that its strokes touch, where
    the thick parts did not show the object (separate_objects_by_colour): a sim block's lit
    top face is thinner than the filled head run into it, or than a wide pen's stroke.

    The face is the largest connected set of the component's deep pixels (FACE_MIN_DEPTH_PX)
    that are _apart from the ink's colour (that of its most vivid tenth), at least FACE_MIN_PX
    of them and of one colour (FACE_MAX_SPREAD), further than the ink from the entry's
    reference colours where it is given. Within k px of the face, the pixels nearer its colour
    than the ink's go, and so do pieces left wholly within that reach (the object's own bits
    nearer the ink's colour). The component comes back as it is when there is no such face,
    or when the split leaves more than one piece smaller than FACE_MAX_PIECE_PX: the object
    was textured, not flat, and its remains would cling to the strokes as spurs.
    """
    ys, xs = np.nonzero((comp > 0) & (dt >= FACE_MIN_DEPTH_PX))
    if len(ys) < FACE_MIN_PX:
        return comp
    pix = rgb[ys, xs]
    ink = _most_vivid(pix)
    duller = np.flatnonzero(_duller_than(pix, ink))
    if len(duller) < FACE_MIN_PX:
        return comp
    dull = duller[np.linalg.norm(pix[duller].astype(np.float32) - ink, axis=1) >= INK_OBJECT_RGB_DISTANCE]
    if len(dull) < FACE_MIN_PX:
        return comp
    candidates = np.zeros(comp.shape, np.uint8)
    candidates[ys[dull], xs[dull]] = 1
    n, labels, stats, _ = cv2.connectedComponentsWithStats(candidates, connectivity=8)
    if n < 2 or stats[1:, cv2.CC_STAT_AREA].max() < FACE_MIN_PX:
        return comp
    face = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    colours = rgb[face].astype(np.float32)
    obj = np.median(colours, axis=0)
    if float(np.median(np.abs(colours - obj).max(axis=1))) > FACE_MAX_SPREAD or not _apart(obj, ink):
        return comp
    if entry is not None:
        refs = np.asarray(entry.references, np.float32)
        if np.linalg.norm(refs - obj, axis=1).min() <= np.linalg.norm(refs - ink, axis=1).min():
            return comp  # the "ink" is an object more vivid than the pen's blend (a deep blue block)
    near = _dilate_near(face.astype(np.uint8), k) > 0
    ys, xs = np.nonzero(near & (comp > 0))
    pixels = rgb[ys, xs].astype(np.float32)
    nearer_obj = np.linalg.norm(pixels - ink, axis=1) >= np.linalg.norm(pixels - obj, axis=1)
    kept = comp.copy()
    kept[ys[nearer_obj], xs[nearer_obj]] = 0
    n, labels, stats, _ = cv2.connectedComponentsWithStats(kept, connectivity=8)
    if np.count_nonzero(stats[1:, cv2.CC_STAT_AREA] < FACE_MAX_PIECE_PX) > 1:
        return comp
    reaching = np.unique(labels[(kept > 0) & ~near])
    return np.isin(labels, reaching[reaching > 0]).astype(np.uint8)


def _stroke_blend(far: np.ndarray, rgb: np.ndarray, entry: PaletteEntry) -> np.ndarray:
    """Of the pixels (far: a boolean mask) that a split gave the object away from its thick
    parts, those that unmix as the entry's ink over their local background (see _unmix), as
    a 0/1 mask: a thin pen's shaft leaving the object, whose blend with the background (a
    blue pen over wood) lies nearer the object's duller colour than the ink's. The object's
    own colour does not unmix so: it lies off the line from the background to the ink."""
    out = np.zeros(far.shape, np.uint8)
    ys, xs = np.nonzero(far)
    if len(ys):
        out[ys, xs] = _unmix(rgb[ys, xs].astype(np.float32), _background_around(rgb, ys, xs), entry)
    return out


def _ink_coloured_cores(core: np.ndarray, rgb: np.ndarray, ink: np.ndarray) -> np.ndarray | None:
    """Of a component's thick parts (core, 0/1), those of the ink's own colour (not _apart
    from ink, RGB): a 0/1 mask of them when some others are an object's, else None."""
    n, labels = cv2.connectedComponents(core, connectivity=8)
    if n <= 2:
        return None
    own = [k for k in range(1, n) if not _apart(np.median(rgb[labels == k], axis=0).astype(np.float32), ink)]
    if not own or len(own) == n - 1:
        return None
    return np.isin(labels, own).astype(np.uint8)


SPECKLE_MIN_HW = 1.5  # pens at least this wide (half-width, px) have stroke centres of (near) pure ink
SPECKLE_RGB_DISTANCE = 55.0  # an object's speckle lies further than this (RGB) from the ink's colour


def drop_dull_speckle(comp: np.ndarray, rgb: np.ndarray, dt: np.ndarray, hw: float, min_area: int) -> np.ndarray:
    """The component without the speckle of a same-hue object that a stroke crosses (a new
    array), or comp itself when there is none.

    An object near the palette's saturation and value floors passes them only here and
    there: its pixels cling to the stroke as ragged spurs that split the skeleton. They are
    far (SPECKLE_RGB_DISTANCE) from the colour of the stroke centres (pure ink for pens
    of SPECKLE_MIN_HW and up) and duller; such pixels go unless they touch ink-coloured ones
    (the anti-aliased edge), and so do pieces smaller than min_area left over.
    """
    centres = (comp > 0) & (dt >= hw)
    if np.count_nonzero(centres) < 12:
        return comp
    pix = rgb.astype(np.float32)
    inner = pix[centres]
    bright = inner[inner.max(axis=1) >= INK_MIN_PEAK_VALUE * 255]
    # the speckle may hold most of the stroke centres: the ink is those as bright as ink is
    ink = np.median(bright if len(bright) >= 12 else inner, axis=0)
    hi, lo = pix.max(axis=2), pix.min(axis=2)
    sat = (hi - lo) / np.maximum(hi, 1.0)
    ink_hi, ink_lo = float(ink.max()), float(ink.min())
    dull = (hi < ink_hi - 25.0) | (sat < (ink_hi - ink_lo) / max(ink_hi, 1.0) - 0.15)
    far = np.sum((pix - ink) ** 2, axis=2) > SPECKLE_RGB_DISTANCE ** 2
    odd = ((comp > 0) & far & dull).view(np.uint8)
    if cv2.countNonZero(odd) < min_area:
        return comp
    keep = comp & (1 - odd)
    keep |= comp & cv2.dilate(keep, np.ones((3, 3), np.uint8))
    return _without_pieces_under(keep, min_area)


def _without_pieces_under(mask: np.ndarray, min_px: int) -> np.ndarray:
    """A 0/1 mask without its 8-connected pieces of fewer than min_px pixels (a new array)."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_px
    big[0] = False  # the background
    return big[labels].view(np.uint8)


NOTCH_CLOSE_MIN_HW = 3.0  # components drawn with at least this half-width are closed with a 5x5 square
INK_MIN_PEAK_VALUE = 0.69  # the brightest stroke centres of real ink reach this HSV value
VIVID_UNMIX_MAX_HW = 1.0  # ... or, for pens this thin (half-width, px), ...
VIVID_UNMIX_MIN_FRACTION = 0.5  # ... this fraction of them unmix as ink against their background


def _vivid(comp: np.ndarray, rgb: np.ndarray, dt: np.ndarray, hw: float, entry: PaletteEntry | None = None,
           others: np.ndarray | None = None) -> bool:
    """Whether a component looks like ink rather than part of an object of the ink's hue:
    inks are bright, so the brightest tenth of its stroke centres (the least blended with
    the background, even in a 2-px stroke) must reach INK_MIN_PEAK_VALUE; the edge of a
    blue bowl or the anti-aliased rim of a red can does not. Centres within FRINGE_REACH_PX
    of other colours' ink (others: their mask, same crop) count only when all of them lie
    that near it: a dark blue object's strip beside a green stroke is bright only in its
    blend with the green. A pen this thin (VIVID_UNMIX_MAX_HW) over a darker background may not
    reach that value either: it is ink when most of its centres unmix as the entry's ink
    against the background around them (see _unmix), which an object's rim, a blend of
    another colour, does not."""
    inner = dt >= min(hw, float(dt.max()))
    if others is not None and cv2.countNonZero(others):
        apart = inner & (_within_reach(others) == 0)
        if apart.any():
            inner = apart
    centres = np.flatnonzero(inner.ravel())
    if len(centres) == 0:
        return False
    pix = rgb.reshape(-1, 3)[centres]
    value = pix.max(axis=1)
    k = int(0.9 * (len(value) - 1))
    if float(np.partition(value, k)[k]) >= INK_MIN_PEAK_VALUE * 255:
        return True
    if entry is None or hw > VIVID_UNMIX_MAX_HW:
        return False
    ys, xs = np.divmod(centres, comp.shape[1])
    return float(np.mean(_unmix(pix.astype(np.float32), _background_around(rgb, ys, xs), entry))) >= VIVID_UNMIX_MIN_FRACTION


def _apart(obj: np.ndarray, ink: np.ndarray) -> bool:
    """Whether two RGB colours (8-bit levels) are an object's and the ink's: far apart
    (INK_OBJECT_RGB_DISTANCE) and the object's the duller."""
    return float(np.linalg.norm(ink - obj)) >= INK_OBJECT_RGB_DISTANCE and _duller(obj, ink)


OBJECT_DARKER_LEVELS = 15.0  # an object is at least this much darker (8-bit HSV value) than ink ...
OBJECT_DULLER_SATURATION = 0.15  # ... or at least this much less saturated


def _channel_range(pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest and smallest channel of each row of pix (N x 3 RGB), as two arrays of its
    dtype (taken channel by channel: several times faster than max and min along rows)."""
    r, g, b = pix[:, 0], pix[:, 1], pix[:, 2]
    return np.maximum(np.maximum(r, g), b), np.minimum(np.minimum(r, g), b)


def _duller(obj: np.ndarray, ink: np.ndarray) -> bool:
    """Whether an RGB colour is darker or less saturated than the ink's: objects in room
    light are (a deep blue block under a blue pen is darker, if not duller); a head seen
    against the blended edges of a thin shaft is not."""
    return bool(_duller_than(np.asarray(obj)[None], ink)[0])


def _duller_than(pix: np.ndarray, ink: np.ndarray) -> np.ndarray:
    """_duller for each row of pix (N x 3 RGB, 8-bit levels): a boolean array."""
    hi, lo = _channel_range(pix)
    hi = hi.astype(np.float32)
    sat = (hi - lo) / np.maximum(hi, 1.0)
    v_ink = float(np.max(ink))
    s_ink = (v_ink - float(np.min(ink))) / max(v_ink, 1.0)
    return (hi < v_ink - OBJECT_DARKER_LEVELS) | (sat < s_ink - OBJECT_DULLER_SATURATION)


def build_graph(comp: np.ndarray, hw: float, blobs: bool = True, dt: np.ndarray | None = None,
                skel: np.ndarray | None = None) -> Graph:
    """The stroke graph of one ink component (0/1 crop with a zero border of >= 2 px).

    hw is the strokes' half-width in pixels (see stroke_half_width); blobs False reads the
    thick parts as strokes too (no blob nodes). dt (the component's L2 distance transform,
    mask 5) and skel (its thin()) are computed when not given.
    """
    skel = thin(comp) if skel is None else skel.copy()
    if blobs:
        dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5) if dt is None else dt
        blobs = _blob_regions(comp, dt, hw)
    else:
        blobs = []
    h, w = comp.shape
    node_of = np.full(h * w, -1, np.int32)
    nodes: list[Node] = []
    for region in blobs:
        ys, xs = np.nonzero(region)
        nodes.append(Node("blob", np.array([xs.mean() + 0.5, ys.mean() + 0.5]), np.stack([xs + 0.5, ys + 0.5], 1)))
        grown = cv2.dilate(region.astype(np.uint8), np.ones((3, 3), np.uint8)).ravel() > 0
        node_of[grown & (skel.ravel() > 0)] = len(nodes) - 1
    flat = skel.ravel()
    offs = _offsets(w)
    idx = np.flatnonzero(flat)
    deg = _POPCOUNT[_codes(flat, idx, offs)]
    _add_point_nodes(nodes, node_of, idx[(deg == 1) & (node_of[idx] < 0)], w, "end")
    junction = np.zeros(h * w, np.uint8)
    junction[idx[(deg >= 3) & (node_of[idx] < 0)]] = 1
    n, labels = cv2.connectedComponents(junction.reshape(h, w), connectivity=8)
    lab = labels.ravel()
    for j in range(1, n):
        pix = np.flatnonzero(lab == j)
        node_of[pix] = len(nodes)
        nodes.append(Node("junction", np.array([(pix % w).mean() + 0.5, (pix // w).mean() + 0.5])))
    edges = _trace_chains(flat, idx, node_of, offs, w, nodes)
    if edges is None:  # a skeleton piece that is not a simple chain: walk it pixel by pixel
        edges = _trace_edges(flat, idx, node_of, offs, w, nodes)
    return Graph(nodes, edges, hw)


def _add_point_nodes(nodes: list[Node], node_of: np.ndarray, pix: np.ndarray, w: int, kind: str) -> None:
    for p in pix:
        node_of[p] = len(nodes)
        nodes.append(Node(kind, np.array([p % w + 0.5, p // w + 0.5])))


def _trace_chains(flat: np.ndarray, idx: np.ndarray, node_of: np.ndarray, offs: np.ndarray, w: int,
                  nodes: list[Node]) -> list[Edge] | None:
    """Every chain of skeleton pixels between nodes, ordered by contour following (C speed).

    The non-node skeleton pixels fall apart into simple chains (each pixel has two skeleton
    neighbours); the outer contour of a one-pixel-wide chain runs along it and back, so one
    end's first appearance in the contour starts the chain in order. Node-free closed chains
    get a node of their own. Returns None when some chain is not simple, for the caller to
    fall back to the pixel walk.
    """
    h = len(flat) // w
    is_node = node_of >= 0
    edges: list[Edge] = []
    nidx = idx[is_node[idx]]
    for off in offs[2:6]:  # E, SE, S, SW: each unordered pair of touching node pixels once
        q = nidx + off
        touch = is_node[q] & (node_of[q] != node_of[nidx])
        for a, b in zip(nidx[touch], q[touch]):
            edges.append(Edge(int(node_of[a]), int(node_of[b]), _xy(np.array([a, b]), w)))
    chain = (flat > 0) & ~is_node
    cidx = np.flatnonzero(chain)
    if len(cidx) == 0:
        return edges
    chain_u8 = chain.astype(np.uint8)
    n_chain_nb = _POPCOUNT[_codes(chain_u8, cidx, offs)]
    q = cidx[:, None] + offs[None, :]
    node_nb = np.where(is_node[q], q, -1)  # the touching node pixel per direction, or -1
    touches = (node_nb >= 0).any(axis=1)
    is_end = np.zeros(len(flat), bool)
    is_end[cidx[touches | (n_chain_nb < 2)]] = True
    row_of = np.full(len(flat), -1, np.int64)
    row_of[cidx] = np.arange(len(cidx))
    contours, hierarchy = cv2.findContours(chain_u8.reshape(h, w), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    seen = 0
    for contour, (_, _, _, parent) in zip(contours, hierarchy[0]):
        if parent >= 0:
            continue
        seq = contour[:, 0, 1].astype(np.int64) * w + contour[:, 0, 0]
        uniq = np.unique(seq)
        k = len(uniq)
        seen += k
        if k == 1 and not touches[row_of[uniq[0]]]:
            continue  # an isolated pixel
        ends = uniq[is_end[uniq]]
        if len(ends) == 0:  # a closed loop with no node on it
            if len(seq) != k:
                return None
            start = int(np.argmin(seq))
            ordered = np.concatenate([seq[start:], seq[:start]])
            node_of[ordered[0]] = len(nodes)
            nodes.append(Node("junction", _xy(ordered[:1], w)[0]))
            edges.append(Edge(len(nodes) - 1, len(nodes) - 1, _xy(np.append(ordered, ordered[0]), w)))
            continue
        if len(ends) > 2:
            return None
        at_end = seq == ends[0]
        if len(ends) > 1:
            at_end |= seq == ends[1]
        first = int(np.argmax(at_end))
        ordered = np.concatenate([seq[first:], seq[:first]])[:k]
        if len(np.unique(ordered)) != k or (k > 1 and (len(ends) != 2 or not is_end[ordered[-1]])):
            return None
        step = np.abs(np.diff(ordered))
        if k > 1 and not np.all((step == 1) | ((step >= w - 1) & (step <= w + 1))):
            return None
        na = node_nb[row_of[ordered[0]]]
        na = na[na >= 0]
        nb = node_nb[row_of[ordered[-1]]]
        nb = nb[(nb >= 0) & ((nb != na[0]) if len(na) else True)] if k == 1 else nb[nb >= 0]
        if len(na) == 0 or len(nb) == 0:
            return None
        pix = np.concatenate([[na[0]], ordered, [nb[0]]])
        edges.append(Edge(int(node_of[na[0]]), int(node_of[nb[0]]), _xy(pix, w)))
    if seen != len(cidx):
        return None
    return edges


def _trace_edges(flat: np.ndarray, idx: np.ndarray, node_of: np.ndarray, offs: np.ndarray, w: int,
                 nodes: list[Node]) -> list[Edge]:
    """Walk every chain of skeleton pixels between nodes; node-free loops get a node of their own."""
    visited = np.zeros(len(flat), bool)
    edges: list[Edge] = []
    seen_pairs: set[tuple[int, int]] = set()
    order = [i for i in idx if node_of[i] >= 0] + [i for i in idx if node_of[i] < 0]
    for start in order:
        if node_of[start] < 0:
            if visited[start]:
                continue
            node_of[start] = len(nodes)  # a loop with no node on it
            nodes.append(Node("junction", np.array([start % w + 0.5, start // w + 0.5])))
        n0 = node_of[start]
        for off in offs:
            nb = start + off
            if not flat[nb] or visited[nb] or node_of[nb] == n0:
                continue
            if node_of[nb] >= 0:
                key = (min(start, nb), max(start, nb))
                if key not in seen_pairs:
                    seen_pairs.add(key)
                    edges.append(Edge(n0, int(node_of[nb]), _xy(np.array([start, nb]), w)))
                continue
            chain = _walk(flat, start, nb, node_of, visited, offs)
            edges.append(Edge(n0, int(node_of[chain[-1]]), _xy(np.array(chain), w)))
    return edges


def _walk(flat: np.ndarray, start: int, first: int, node_of: np.ndarray, visited: np.ndarray, offs: np.ndarray) -> list[int]:
    chain = [start, first]
    visited[first] = True
    prev, cur = start, first
    while True:
        nxt = -1
        for off in offs:
            nb = cur + off
            if nb == prev or not flat[nb]:
                continue
            if node_of[nb] >= 0 and (nb != start or len(chain) > 3):
                chain.append(nb)
                return chain
            if not visited[nb] and node_of[nb] < 0 and nxt < 0:
                nxt = nb
        if nxt < 0:
            return chain  # dead end that is not a node (should not happen on a clean skeleton)
        visited[nxt] = True
        chain.append(nxt)
        prev, cur = cur, nxt


def _xy(pix: np.ndarray, w: int) -> np.ndarray:
    y, x = np.divmod(np.asarray(pix, np.int64), w)
    out = np.empty((len(x), 2))
    out[:, 0], out[:, 1] = x, y
    out += 0.5
    return out


LINK_MAX_HALF_WIDTHS = 3.0  # two junctions joined by a link shorter than this many half-widths (+1 px) are one
# (a V whose shaft meets one barb short of the apex thins into two such junctions)


def prune(g: Graph, lone_shafts: bool = False) -> None:
    """Join junctions a few pixels apart, drop short spurs off junctions, then join edges
    through nodes left with two edges. lone_shafts: a blob's longest spur stays when the
    blob would be left with no edge (see _keep_lone_shaft)."""
    limits = max(3.0, LINK_MAX_HALF_WIDTHS * g.half_width + 1.0), max(3.0, 2.0 * g.half_width + 1.0)
    _contract_short_links(g, *limits)
    _merge_parallel_edges(g, _head_length(g.half_width))
    spur = max(2.5, 1.6 * g.half_width)
    for _ in range(2):
        drop = set()
        for i, e in enumerate(g.edges):
            for end, other in ((e.a, e.b), (e.b, e.a)):
                blob = g.nodes[other].kind == "blob"  # a filled head's corners poke out further
                if (g.nodes[end].kind == "end" and g.nodes[other].kind != "end"
                        and e.length < (spur * 1.9 if blob else spur) and (blob or len(g.incident(other)) >= 3)):
                    drop.add(i)
        if lone_shafts:
            _keep_lone_shaft(g, drop, spur)
        g.edges = [e for i, e in enumerate(g.edges) if i not in drop]
        _merge_pass_through(g)
    pinhole = max(PINHOLE_MAX_PX, 2.0 * g.half_width)  # a loop this short rings a pinhole in the ink
    if any(e.a == e.b and e.length < pinhole for e in g.edges):
        g.edges = [e for e in g.edges if not (e.a == e.b and e.length < pinhole)]
        _contract_short_links(g, *limits)  # the links the pinhole's junction split
        _merge_pass_through(g)


PINHOLE_MAX_PX = 6.0  # a self-loop shorter than this (or two half-widths) is a pinhole's skeleton, not a ring


def _keep_lone_shaft(g: Graph, drop: set[int], spur: float) -> None:
    """A short arrow with a big filled head and a tail dot can be one blob whose free ends
    are all within a blob's spur length: of a blob no bigger than a head (at most a head
    length squared, px) that would be left with no edge at all, the longest free end (when
    longer than a junction's spur, px) is its shaft and stays. (A same-hue object's blob
    next to a thin pen is far bigger than the pen's heads.)"""
    size = _head_length(g.half_width)
    for n, node in enumerate(g.nodes):
        if node.kind != "blob" or len(node.blob) > size * size:
            continue
        inc = g.incident(n)
        if inc and all(i in drop for i in inc):
            longest = max(inc, key=lambda i: g.edges[i].length)
            if g.edges[longest].length >= spur:
                drop.discard(longest)


def _contract_short_links(g: Graph, limit: float, blob_limit: float) -> None:
    """A thick stroke's three-way meeting often thins into two junctions joined by a stub
    (shorter than limit; a blob and what it touches: blob_limit, less far, as a short
    arrow's head and tail dot are not far apart; see _head_and_dot for two blobs)."""
    while True:
        looped = {e.a for e in g.edges if e.a == e.b}
        link = next((i for i, e in enumerate(g.edges) if e.a != e.b and e.length < limit
                     and g.nodes[e.a].kind != "end" and g.nodes[e.b].kind != "end"
                     and (e.length < blob_limit or g.nodes[e.a].kind == g.nodes[e.b].kind == "junction")
                     and not _blob_and_ring(g, e, looped) and not _head_and_dot(g, e)), None)
        if link is None:
            return
        keep, gone = g.edges[link].a, g.edges[link].b
        if g.nodes[gone].kind == "blob":
            keep, gone = gone, keep
        if g.nodes[keep].kind != "blob":
            g.nodes[keep].xy = (g.nodes[keep].xy + g.nodes[gone].xy) / 2
        del g.edges[link]
        for e in g.edges:
            e.a = keep if e.a == gone else e.a
            e.b = keep if e.b == gone else e.b


def _head_and_dot(g: Graph, e: Edge) -> bool:
    """Whether a link joins two blobs that nothing else longer than a spur touches: a short
    arrow's filled head and tail dot, a few pixels apart; joined, they would be one blob and
    the arrow lost. (A blob that a longer stroke leaves, a thick spot by a tail dot, is joined.)"""
    if not g.nodes[e.a].kind == g.nodes[e.b].kind == "blob":
        return False
    spur = 2.0 * g.half_width + 4.0
    return all(f is e or f.length <= spur for f in g.edges if f.a in (e.a, e.b) or f.b in (e.a, e.b))


def _blob_and_ring(g: Graph, e: Edge, looped: set[int]) -> bool:
    """Whether a link joins a blob to a node with a loop of its own: a thick head right in
    front of a tail ring (a short arrow); joined, the ring would swallow the head."""
    kinds = (g.nodes[e.a].kind, g.nodes[e.b].kind)
    return (kinds[0] == "blob" and e.b in looped) or (kinds[1] == "blob" and e.a in looped)


def _merge_parallel_edges(g: Graph, limit: float) -> None:
    """Two short edges between the same two nodes enclose a small hole: a wide pen's barb
    drawn back along the shaft, or a notch in a thick stroke. Keep the shorter edge. Edges
    up to a folded barb's length (FOLDED_BARB_MAX_HEADS head lengths) are merged too when
    they leave both nodes side by side (see _side_by_side), never as a ring's halves do: a
    long barb folded onto a short shaft."""
    longest = FOLDED_BARB_MAX_HEADS * limit
    best: dict[tuple[int, int], int] = {}
    drop = set()
    for i, e in enumerate(g.edges):
        if e.a == e.b or e.length > longest:
            continue
        key = (min(e.a, e.b), max(e.a, e.b))
        j = best.get(key)
        if j is None:
            best[key] = i
        elif max(e.length, g.edges[j].length) <= limit or _side_by_side(e, g.edges[j], g.half_width):
            drop.add(i if e.length >= g.edges[j].length else j)
            best[key] = j if e.length >= g.edges[j].length else i
    if drop:
        g.edges = [e for i, e in enumerate(g.edges) if i not in drop]


FOLDED_BARB_MAX_HEADS = 2.0  # a barb folded back along the shaft is merged with it up to this many head lengths
SIDE_BY_SIDE_MAX_DEG = 60.0  # two edges leaving a node this close in direction run side by side
SIDE_BY_SIDE_MIN_RATIO = 0.5  # ... when the shorter is at least this share of the longer (a barb and the shaft it follows)


def _side_by_side(e: Edge, f: Edge, hw: float) -> bool:
    """Whether two edges between the same two nodes leave each node within
    SIDE_BY_SIDE_MAX_DEG of each other (measured a few half-widths out) and are of
    similar length: a barb along the stretch of shaft it was drawn back on. A ring's two
    halves part widely at its nodes, or one is far longer (a ring that an object touches);
    a notch in a block's outline is far shorter than the outline around it."""
    if min(e.length, f.length) < SIDE_BY_SIDE_MIN_RATIO * max(e.length, f.length):
        return False
    skip, span = 1.5 * hw, max(5.0, 3.0 * hw)
    cos_max = math.cos(math.radians(SIDE_BY_SIDE_MAX_DEG))
    return all(float(np.dot(_direction_at(e.from_node(n), skip, span), _direction_at(f.from_node(n), skip, span))) >= cos_max
               for n in (e.a, e.b))


def _merge_pass_through(g: Graph) -> None:
    changed = True
    while changed:
        changed = False
        for n, node in enumerate(g.nodes):
            inc = g.incident(n)
            if node.kind != "junction" or len(inc) != 2 or inc[0] == inc[1]:
                continue
            e1, e2 = g.edges[inc[0]], g.edges[inc[1]]
            if e1.a == e1.b or e2.a == e2.b:
                continue
            a, b = g.other(inc[0], n), g.other(inc[1], n)
            pts = np.concatenate([e1.from_node(a), e2.from_node(n)])
            g.edges = [e for i, e in enumerate(g.edges) if i not in inc] + [Edge(a, b, pts)]
            changed = True
            break


# ---------------------------------------------------------------- geometry helpers


@dataclass(frozen=True)
class EllipseFit:
    center: np.ndarray
    radius: float
    coverage_deg: float
    residual: float  # RMS of the normalised radial error
    axes: tuple[float, float]  # cv2.fitEllipse's full axis lengths (px) ...
    angle_deg: float  # ... and the rotation of the first one (degrees)

    def unit_coords(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points pts ((N, 2) x, y) in the ellipse's own frame, scaled by its semi-axes: on
        the ellipse, u**2 + v**2 == 1."""
        t = math.radians(self.angle_deg)
        rel = pts - self.center
        u = rel[:, 0] * math.cos(t) + rel[:, 1] * math.sin(t)
        v = -rel[:, 0] * math.sin(t) + rel[:, 1] * math.cos(t)
        return u / (self.axes[0] / 2), v / (self.axes[1] / 2)


def fit_ellipse(pts: np.ndarray) -> EllipseFit | None:
    """Least-squares ellipse through stroke points, with angular coverage and radial residual."""
    if len(pts) < 8:
        return None
    (cx, cy), (d1, d2), ang = cv2.fitEllipse(pts.astype(np.float32))
    if not (np.isfinite(cx) and np.isfinite(d1) and d1 > 1 and d2 > 1) or max(d1, d2) > 6 * min(d1, d2):
        return None
    fit = EllipseFit(np.array([cx, cy]), (d1 + d2) / 4, 0.0, 0.0, (d1, d2), ang)
    u, v = fit.unit_coords(pts)
    theta = np.arctan2(v, u)
    bins = np.unique(((theta + math.pi) / (2 * math.pi) * 36).astype(int) % 36)
    return replace(fit, coverage_deg=len(bins) * 10.0, residual=float(np.sqrt(np.mean((np.hypot(u, v) - 1) ** 2))))


def march_to_edge(comp: np.ndarray, start: np.ndarray, direction: np.ndarray, limit: float) -> float:
    """Distance (px) from start along direction to the last ink pixel, at most limit."""
    d = direction / max(float(np.linalg.norm(direction)), 1e-9)
    h, w = comp.shape
    s, last = 0.0, 0.0
    while s <= limit:
        x, y = start + d * s
        xi, yi = int(x), int(y)
        if not (0 <= xi < w and 0 <= yi < h) or not comp[yi, xi]:
            break
        last = s
        s += 0.5
    return last


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _direction_at(pts: np.ndarray, skip: float, span: float) -> np.ndarray:
    """Unit direction of a chain leaving pts[0]: from `skip` px along it to `skip + span` px."""
    s = _arc_lengths(pts)
    skip = min(skip, s[-1] / 3)
    k0 = min(int(np.searchsorted(s, skip)), len(pts) - 1)
    k1 = min(int(np.searchsorted(s, skip + span)), len(pts) - 1)
    return _unit(pts[k1] - pts[k0]) if k1 > k0 else _unit(pts[-1] - pts[0])


# ---------------------------------------------------------------- symbols in one component


@dataclass
class _Parts:
    """What one component turned into, in image pixels, before steps are assembled."""

    arrows: list[tuple[Arrow, np.ndarray]] = field(default_factory=list)  # with the shaft points
    circles: list[Circle] = field(default_factory=list)
    leftovers: list[np.ndarray] = field(default_factory=list)  # stroke points nobody claimed
    warnings: list[KeypointWarning] = field(default_factory=list)
    half_width: float = 1.0  # of the component's strokes, px
    cues: np.ndarray | None = None  # a frame's component: its ink_check.component_cues
    path_cues: list[np.ndarray] = field(default_factory=list)  # ... and ink_check.path_cues, per arrow then circle
    marks: list[np.ndarray] = field(default_factory=list)  # digit-sized ink left when an object was split off
    rings: list[Circle] = field(default_factory=list)  # tail-ring-sized loops no arrow leaves (see _rings_turned)


@dataclass
class _Head:
    node: int
    edge: int  # the shaft edge leaving the head
    tip: np.ndarray
    score: float
    roundness: float = 0.0  # of a thick head's shape (see _roundness); 0 for open heads
    area: float = 0.0  # of a thick head's shape, in squared head lengths (see _head_length); 0 for open heads
    corner: bool = False  # read off a stroke's sharp turn (see _corner_heads), not off a head's shape


@dataclass
class _Loop:
    fit: EllipseFit
    edges: set[int]
    nodes: set[int]
    ring: bool


def parse_component(comp: np.ndarray, offset: np.ndarray, config: KeypointConfig,
                    rgb: np.ndarray | None = None, others: np.ndarray | None = None,
                    entry: PaletteEntry | None = None) -> _Parts:
    """Arrows, circles and leftovers of one ink component (crop with a zero border, offset = crop origin).

    rgb is the camera frame under the crop (same shape), for raster input only: objects of
    the ink's hue merged with the strokes are then split off by colour, and what is left is
    dropped when it is only another colour's fringe (others: the other colours' ink masks,
    same crop; entry: the colour whose mask the component is from). Exact input (a layer or
    vector strokes) holds nothing but ink.
    """
    dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
    hw = stroke_half_width(comp, dt)
    parts = _Parts()
    if rgb is not None:
        split = separate_objects_by_colour(comp, rgb, dt, hw, config.max_stroke_width_px / 2, entry)
        if split is not comp:
            comp = split
            if _digit_sized(comp, config):
                parts.marks.append(comp)  # a digit written on the object: an arm's number, not an arrow
                return parts
            dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
            hw = stroke_half_width(comp, dt)
    if 2 * hw > config.max_stroke_width_px and not (_partly_stroke(comp, dt, config.max_stroke_width_px)
                                                    or _wide_pen_stroke(comp, hw, config.max_stroke_width_px)):
        return parts  # an object of the ink's hue, not a drawn stroke
    if rgb is not None and not _vivid(comp, rgb, dt, hw, entry, others):
        return parts  # the rim or shadow of a dull object of the ink's hue
    if rgb is not None and others is not None and _is_fringe(comp, others, rgb, config.palette, entry):
        return parts  # another colour's ink blended with a background of this hue
    if rgb is not None and others is not None and hw <= SLIVER_MAX_HW and _is_face_sliver(comp, others, rgb):
        return parts  # what another colour's stroke left visible of a bright face of an object of this hue
    if rgb is not None and hw <= EDGE_BLEND_MAX_HW and _is_edge_blend(comp, rgb):
        return parts  # the anti-aliased edge between two background colours (red on white reads pink)
    parts = _parse_strokes(comp, dt, hw, offset, config)
    parts.half_width = hw
    if rgb is not None and hw >= SPECKLE_MIN_HW and (_troubles(parts, config) or (_unread(parts) and hw >= UNREAD_RETRY_MIN_HW)):
        # a stroke across a dull object of its hue, whose speckle clings to it as spurs (or
        # hides the stroke: nothing was read)?
        clean = _despeckled(comp, rgb, dt, hw, config)
        if clean is not None:
            alt = _parse_strokes(*clean, offset, config)
            if (_troubles(alt, config), _unread(alt)) < (_troubles(parts, config), _unread(parts)):
                parts = alt
                comp, dt, hw = clean
                parts.half_width = hw
    if rgb is not None and entry is not None:
        _drop_unblended(parts, comp, rgb, offset, entry)
    sure = [a.confidence for a, _ in parts.arrows] + [c.confidence for c in parts.circles]
    if rgb is not None and entry is not None and sure and min(sure) < ink_check.CHECK_BELOW_CONFIDENCE:
        parts.cues = ink_check.component_cues(comp, rgb, dt, hw, others)
        paths = [pts - offset for _, pts in parts.arrows]
        paths += [ink_check.rim_points(np.asarray(c.center) - offset, c.radius) for c in parts.circles]
        parts.path_cues = [ink_check.path_cues(rgb, comp, dt, hw, pts, entry.references) for pts in paths]
    return parts


def _despeckled(comp: np.ndarray, rgb: np.ndarray, dt: np.ndarray, hw: float,
                config: KeypointConfig) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The component without a dull same-hue object's speckle (drop_dull_speckle), its
    distance transform and its pen's half-width (px), or None when it has no speckle. The
    half-width is measured again, never smaller: the speckle's thin ridges can outnumber the
    stroke's (a 14 px pen across a speckled green disc measured 1.5 px, Geometric 17/59)."""
    clean = drop_dull_speckle(comp, rgb, dt, hw, config.min_ink_area_px)
    if clean is comp:
        return None
    clean_dt = cv2.distanceTransform(clean, cv2.DIST_L2, 5)
    return clean, clean_dt, max(hw, stroke_half_width(clean, clean_dt))


def _drop_unblended(parts: _Parts, comp: np.ndarray, rgb: np.ndarray, offset: np.ndarray, entry: PaletteEntry) -> None:
    """Drop the symbols of a frame component whose stroke colours are no blend of the ink
    with what lies beside them (ink_check.is_blended_ink): the faces of objects of its hue."""
    hw, refs = parts.half_width, entry.references
    parts.arrows = [(a, pts) for a, pts in parts.arrows if ink_check.is_blended_ink(rgb, comp, hw, pts - offset, refs)]
    parts.circles = [c for c in parts.circles if ink_check.is_blended_ink(
        rgb, comp, hw, ink_check.rim_points(np.asarray(c.center) - offset, c.radius), refs)]


def _digit_sized(comp: np.ndarray, config: KeypointConfig) -> bool:
    """Whether all of a component's ink fits in a digit's box (see KeypointConfig.digit_max_size_px)."""
    _, _, w, h = cv2.boundingRect(comp)
    return 0 < max(w, h) <= config.digit_max_size_px


EDGE_BLEND_MAX_HW = 1.5  # only marks this thin (half-width, px) can be an edge's blend
EDGE_BLEND_WINDOW_PX = 7  # the neighbourhood whose colours a blend lies between
EDGE_BLEND_MAX_OUTSIDE = 4.0  # 8-bit levels: a blend lies (this nearly) within its neighbours' range
EDGE_BLEND_MIN_CONTRAST = 60.0  # ... of a strong edge (8-bit levels of range, in some channel)


def _is_edge_blend(comp: np.ndarray, rgb: np.ndarray) -> bool:
    """Whether a thin mark is the blend along an edge between two background colours rather
    than ink: a pen's stroke is an extremum of colour (in some channel it lies well beyond
    everything around it: brighter, or more saturated), an edge's blend a ramp (in every
    channel it lies between the colours on either side). Judged by the median, over the
    mark, of how far its colour lies outside the per-channel range of the pixels around it
    (the mark and its one-pixel rim left out), where that range spans a strong edge."""
    window = np.ones((EDGE_BLEND_WINDOW_PX, EDGE_BLEND_WINDOW_PX), np.uint8)
    excluded = cv2.dilate(comp, np.ones((3, 3), np.uint8)) > 0
    inside = comp > 0
    outside = np.zeros(int(np.count_nonzero(inside)), np.int16)
    contrast = np.zeros_like(outside)
    for c in range(3):
        plane = np.ascontiguousarray(rgb[..., c])
        hi = cv2.dilate(np.where(excluded, 0, plane).astype(np.uint8), window)[inside].astype(np.int16)
        lo = cv2.erode(np.where(excluded, 255, plane).astype(np.uint8), window)[inside].astype(np.int16)
        v = plane[inside].astype(np.int16)
        seen = hi >= lo  # some neighbour outside the mark in the window
        outside = np.maximum(outside, np.where(seen, np.maximum(0, np.maximum(v - hi, lo - v)), 0))
        contrast = np.maximum(contrast, np.where(seen, hi - lo, 0))
    return float(np.median(outside)) <= EDGE_BLEND_MAX_OUTSIDE and float(np.median(contrast)) >= EDGE_BLEND_MIN_CONTRAST


def _troubles(parts: _Parts, config: KeypointConfig) -> int:
    """How many problems a component's parse has: warnings, and strokes long enough to be
    a shaft that nothing claimed (headless arrows)."""
    long = sum(1 for pts in parts.leftovers if _polyline_length(pts) >= 2 * config.digit_max_size_px)
    return len(parts.warnings) + long


# A component read as nothing is parsed again without speckle from this half-width (px) up.
# From 2.5 rather than 3, over seeds 0-121, two Geometric sketches were read, none lost: a
# green arrow joined up by a dark green disc's rim (105/8), a blue rotation arrow across a
# dark blue block (89/25). At 1.5 then, the teal fringe of a green ring over a dark blue block
# became a false blue circle (Geometric 2/10); since other changes it no longer does, and
# from 1.5 (every pen the speckle retry takes, SPECKLE_MIN_HW) three more are read, none
# lost: thin green arrows over green objects whose speckle hid them (Loose 64/23, 103/50)
# and Geometric 91/5.
UNREAD_RETRY_MIN_HW = 1.5


def _unread(parts: _Parts) -> bool:
    """Whether a component's parse read its strokes as nothing at all."""
    return bool(parts.leftovers) and not parts.arrows and not parts.circles


def _parse_strokes(comp: np.ndarray, dt: np.ndarray, hw: float, offset: np.ndarray, config: KeypointConfig) -> _Parts:
    """Arrows, circles and leftovers of a component that is all ink (half-width hw, dt its
    distance transform)."""
    parts = _Parts()
    if hw >= NOTCH_CLOSE_MIN_HW:  # a wide pen's notches where strokes meet (a V's barb and the shaft)
        comp = cv2.morphologyEx(comp, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
    skel = thin(comp)
    g = build_graph(comp, hw, dt=dt, skel=skel)
    _parse_graph(g, comp, offset, config, parts)
    if any(nd.kind == "blob" for nd in g.nodes) and (_troubles(parts, config) or _strength(parts) < WEAK_PARSE):
        # little came of a thick part read as a filled head or dot: it may be a wide pen's
        # small V closed up into a blob, whose skeleton still shows apex, barb and shaft, or
        # a stretch of stroke widened by its blend with the background (a circle's arc)
        plain = _Parts()
        _parse_graph(build_graph(comp, hw, blobs=False, skel=skel), comp, offset, config, plain)
        # taken when it has fewer problems, or as many and finds something where nothing was
        # found, or circles (whose fit is strong evidence) that the blobs hid; a weak head is
        # not swapped for another weak head (a thin pen's tail dot reads as a small one)
        t_plain, t_blob = _troubles(plain, config), _troubles(parts, config)
        if t_plain < t_blob or (t_plain == t_blob and ((_strength(plain) > 0 and _strength(parts) == 0)
                                                       or len(plain.circles) > len(parts.circles))):
            parts = plain
    if not (parts.arrows or parts.circles) and any(nd.kind == "blob" and not g.incident(n) for n, nd in enumerate(g.nodes)):
        # nothing found, and a blob lost all its edges as spurs: a short arrow whose big
        # filled head, shaft and tail dot thickened into one blob?
        lone = _Parts()
        _parse_graph(build_graph(comp, hw, dt=dt, skel=skel), comp, offset, config, lone, lone_shafts=True)
        if lone.arrows:
            parts = lone
    return parts


WEAK_PARSE = 0.45  # a component whose best symbol is less sure than this is parsed a second way


def _strength(parts: _Parts) -> float:
    """The confidence of the surest symbol a component's parse found (0 for none)."""
    return max([a.confidence for a, _ in parts.arrows] + [c.confidence for c in parts.circles], default=0.0)


def _parse_graph(g: Graph, comp: np.ndarray, offset: np.ndarray, config: KeypointConfig, parts: _Parts,
                 lone_shafts: bool = False) -> None:
    """Arrows, circles, leftovers and warnings of one component's stroke graph, into parts
    (lone_shafts: see prune)."""
    prune(g, lone_shafts)
    _drop_apex_stubs(g, comp)
    _split_loop_starts(g, config)
    loops = _find_loops(g, comp, config)
    used = set().union(*(lp.edges for lp in loops)) if loops else set()
    _absorb_overshoots(g, loops, used)
    on_circles = set().union(*(lp.nodes for lp in loops if not lp.ring))
    on_rings = set().union(*(lp.nodes for lp in loops if lp.ring))
    heads = _find_heads(g, comp, used, on_circles | on_rings, on_circles)
    heads += _corner_heads(g, comp, used, heads, on_rings, on_circles)
    for head in heads:
        used.add(head.edge)
    for lp in loops:
        if not lp.ring:
            parts.circles.append(Circle(tuple(lp.fit.center + offset), lp.fit.radius,
                                        confidence=_circle_confidence(lp.fit)))
    demoted: set[int] = set()
    traced: set[int] = set()
    for head in sorted(heads, key=lambda h: -h.score):
        if head.node not in demoted:
            _trace_arrow(g, comp, head, loops, used, heads, offset, config, parts, demoted, traced)
    if not heads:
        parts.arrows += [a for a in (_ringed_head_arrow(g, comp, lp, offset, config) for lp in loops) if a is not None]
    for lp in loops:
        centre = lp.fit.center + offset
        if lp.ring and not any(np.hypot(*(np.asarray(a.tail) - centre)) <= lp.fit.radius for a, _ in parts.arrows):
            parts.rings.append(Circle(tuple(centre), lp.fit.radius, confidence=_circle_confidence(lp.fit)))
    for i, e in enumerate(g.edges):
        if i not in used and e.length > 0:
            parts.leftovers.append(e.pts + offset)


RINGED_HEAD_MIN_SCORE = 0.6  # a filled head touching its tail ring must score this well as a head ...
# ... or this well when the ring and the blob are all the skeleton held, not a spur off it:
# the blob may take in a little of the ring (0.585, Geometric 110/45), while a V closed into
# a blob beside its ring, its free barb a spur, scores as much (0.562, Loose 49/4)
RINGED_HEAD_ALONE_MIN_SCORE = 0.5


def _ringed_head_arrow(g: Graph, comp: np.ndarray, lp: _Loop, offset: np.ndarray,
                       config: KeypointConfig) -> tuple[Arrow, np.ndarray] | None:
    """A short arrow drawn with a wide pen whose filled head touches its tail ring, the
    shaft between them thickened into the head's blob: the ring is one edge closing on a
    blob node that nothing else leaves. The blob is read as a filled head (scoring at least
    RINGED_HEAD_MIN_SCORE, or RINGED_HEAD_ALONE_MIN_SCORE when the skeleton held nothing
    else) whose shaft runs straight back to the ring's centre, the tail;
    (the arrow, its path: image px), or None."""
    if not lp.ring or len(lp.edges) != 1:
        return None
    (i,) = lp.edges
    n = g.edges[i].a
    if g.edges[i].b != n or g.nodes[n].kind != "blob" or g.incident(n) != [i]:
        return None
    centre, node = lp.fit.center, g.nodes[n].xy
    length = float(np.linalg.norm(centre - node))
    shaft = resample_polyline(np.stack([node, centre]), 1.0)
    head = _blob_head_on(g, comp, n, i, shaft, length)
    alone = len(g.nodes) == 1  # no spur even was pruned off the blob (a V's free barb leaves one)
    least = RINGED_HEAD_ALONE_MIN_SCORE if alone else RINGED_HEAD_MIN_SCORE
    if head is None or head.score < least or float(np.linalg.norm(head.tip - centre)) <= length:
        return None  # no filled head, or its tip not beyond the blob's middle, away from the ring
    path = _ringed_path(centre, node, head.tip) + offset
    arrow = Arrow(tuple(path[0]), _resample_waypoints(path, config.waypoint_spacing_px), tuple(path[-1]),
                  confidence=head.score)
    return arrow, path


def _ringed_path(centre: np.ndarray, node: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """The path (x, y, px) of an arrow whose filled head touches its tail ring: straight from
    the ring's centre to the head's blob node and on to the tip, a point every pixel, not
    just its three corners: ink_check judges the colours under the path, and the centre
    lies in the ring's hole."""
    return np.concatenate([resample_polyline(np.stack([centre, node]), 1.0),
                           resample_polyline(np.stack([node, tip]), 1.0)[1:]])


def _circle_confidence(fit: EllipseFit) -> float:
    return float(np.clip(1.0 - fit.residual / 0.25, 0.0, 1.0) * min(1.0, fit.coverage_deg / 340.0))


# A tail ring is drawn about 3 pen half-widths in radius (at least 6 px), a circle at least
# 6.4 (at least 18 px), and the blend widens a frame's pen by up to a half. Over seeds 0-121,
# 4.2 rather than 4.6 read one more small circle (Geometric 40/43) and lost two (Loose 74/50,
# 96/26).
RING_MAX_PX = 13.0  # a loop this small (radius, px) is a tail ring ...
RING_MAX_HALF_WIDTHS = 4.6  # ... and so is one of at most this many of its pen's half-widths


def _ring_max(hw: float) -> float:
    """The radius (px) below which a loop of a pen of half-width hw (px) is a tail ring, not a circle."""
    return max(RING_MAX_PX, RING_MAX_HALF_WIDTHS * hw)


def _find_loops(g: Graph, comp: np.ndarray, config: KeypointConfig) -> list[_Loop]:
    """Closed, unclosed and overshooting circles: single edges, loops, or pairs of edges at a
    node (not at the apex of an open V, whose shaft and curved barb may sweep a ring)."""
    cands: list[tuple[set[int], np.ndarray, float]] = []
    for i, e in enumerate(g.edges):
        cands.append(({i}, e.pts, e.length))
    for n in range(len(g.nodes)):
        inc = g.incident(n)
        if len(inc) == 3 and len(set(inc)) == 3 and _v_head(g, comp, n, inc) is not None:
            continue
        for x in range(len(inc)):
            for y in range(x + 1, len(inc)):
                if inc[x] != inc[y]:
                    pts = np.concatenate([g.edges[inc[x]].from_node(n)[::-1], g.edges[inc[y]].from_node(n)])
                    cands.append(({inc[x], inc[y]}, pts, g.edges[inc[x]].length + g.edges[inc[y]].length))
    ring_max = _ring_max(g.half_width)
    loops: list[_Loop] = []
    taken: set[int] = set()
    scored = []
    for edges, pts, arc in cands:
        if len(pts) < 8 or not _could_be_loop(pts, arc):
            continue
        fit = _loop_fit(pts, arc, g.half_width)
        if fit is None:
            continue
        slack = 0.0
        if fit.radius < ring_max:
            if _closes_on_blob(g, edges):
                slack = BLOB_RING_COVERAGE_SLACK_DEG
            elif (rim := _thick_rim(g, edges)) is not None:
                fit = replace(fit, coverage_deg=_coverage_with(fit, pts, g.nodes[rim].blob))
        if not slack and fit.coverage_deg < config.min_circle_coverage_deg and _open_ends(g, edges, fit):
            slack = OPEN_RING_COVERAGE_SLACK_DEG
        if fit.coverage_deg < config.min_circle_coverage_deg - slack:
            continue
        scored.append((fit.coverage_deg - 100 * fit.residual - 0.01 * len(edges), edges, fit))
    for _, edges, fit in sorted(scored, key=lambda s: -s[0]):
        if edges & taken:
            continue
        nodes = {g.edges[i].a for i in edges} | {g.edges[i].b for i in edges}
        ring = fit.radius < ring_max
        if ring and len(edges) > 1 and any(nodes & lp.nodes for lp in loops):
            continue  # a shaft leaving a tail ring, and a barb it turns into: a hook, not a second ring
        taken |= edges
        loops.append(_Loop(fit, edges, nodes, ring))
    return loops


def _loop_fit(pts: np.ndarray, arc: float, hw: float) -> EllipseFit | None:
    """The ellipse fit of a stroke (points, arc length px, pen half-width hw) that can be a
    circle or ring whatever it sweeps: close to an ellipse, not tiny for its pen, and no more
    than a loop's worth of stroke; else None."""
    fit = fit_ellipse(pts)
    if fit is None or fit.residual > 0.13 or fit.radius < max(3.0, 1.5 * hw):
        return None
    return None if arc > 1.35 * 2 * math.pi * fit.radius else fit  # more than a loop's worth: not one circle


# A tail ring whose skeleton closes on a thick node (where the shaft and a barb run into it)
# loses the node's stretch of rim to the blob: it may sweep this many degrees less.
BLOB_RING_COVERAGE_SLACK_DEG = 40.0
# A tail ring or circle drawn not quite closed, or with a stretch lost to its blend, forks
# off the shaft's end as two free arcs (Loose 3/38: 240 degrees): it may sweep this many less.
OPEN_RING_COVERAGE_SLACK_DEG = 70.0


LOOP_START_MIN_SHAFT = 1.0  # a stroke leaving a loop it started with runs on at least this many head lengths
LOOP_START_BLOB_SHAFT = 0.5  # ... or this fraction of that into a blob (a thick head takes up the rest)


def _split_loop_starts(g: Graph, config: KeypointConfig) -> None:
    """Split the edges that start at a free end with a loop and run on as a shaft: an
    unclosed circle (or tail ring) whose gap is where the shaft leaves it is one stroke with
    the shaft, and would be traced as the shaft's first stretch. The edge is cut where it
    comes back nearest its start having swept a circle (see _find_loops' tests), into the
    loop and the shaft, joined at a new junction: the rim point where the shaft leaves."""
    shaft_min = LOOP_START_MIN_SHAFT * _head_length(g.half_width)
    for i in range(len(g.edges)):
        e = g.edges[i]
        for end in (e.a, e.b):
            if g.nodes[end].kind != "end" or e.a == e.b or e.length < shaft_min + 2 * math.pi * 3.0:
                continue
            pts = e.from_node(end)
            other = g.other(i, end)
            # a shaft running into a thick head (a V closed into a blob) ends in it: less of it is left in the edge
            into_blob = g.nodes[other].kind == "blob"
            k = _loop_start(pts, g.half_width, config, LOOP_START_BLOB_SHAFT * shaft_min if into_blob else shaft_min)
            if k is None:
                continue
            g.nodes.append(Node("junction", pts[k].copy()))
            j = len(g.nodes) - 1
            g.edges[i] = Edge(end, j, pts[:k + 1])
            g.edges.append(Edge(j, other, pts[k:]))
            break


def _loop_start(pts: np.ndarray, hw: float, config: KeypointConfig, shaft_min: float) -> int | None:
    """The index where a stroke (points from its free end) comes back nearest its start
    having swept the circle it starts with, leaving at least shaft_min px after it, or None.
    Only the nearest points within LOOP_START_WINDOW of their neighbours on either side are
    tried (a hand's tremor makes a nearest point of every wiggle)."""
    s = _arc_lengths(pts)
    d = np.hypot(*(pts - pts[0]).T)
    w = LOOP_START_WINDOW
    nearest = d <= np.lib.stride_tricks.sliding_window_view(np.pad(d, w, mode="edge"), 2 * w + 1).min(axis=1)
    ks = np.flatnonzero(nearest & (s >= 2 * math.pi * max(3.0, 1.5 * hw)) & (s <= s[-1] - shaft_min))
    best = None
    for k in ks:
        loop = pts[:k + 1]
        if best is not None and d[k] >= d[best] or not _could_be_loop(loop, float(s[k])):
            continue
        fit = _loop_fit(loop, float(s[k]), hw)
        if fit is not None and fit.coverage_deg >= config.min_circle_coverage_deg:
            best = int(k)
    return best


LOOP_START_WINDOW = 5  # points (about px) on either side of a loop's closing point that lie no nearer its start


def _closes_on_blob(g: Graph, edges: set[int]) -> bool:
    """Whether the candidate is one edge leaving a blob node and coming back to it."""
    if len(edges) != 1:
        return False
    e = g.edges[next(iter(edges))]
    return e.a == e.b and g.nodes[e.a].kind == "blob"


def _open_ends(g: Graph, edges: set[int], fit: EllipseFit) -> bool:
    """Whether the candidate (fitted by fit) is two edges forking, each to a free end, off
    the end of a third that runs away from it (its far end beyond twice the radius) at a
    node that nothing else touches: a shaft leaving a ring or circle not drawn closed."""
    if len(edges) != 2:
        return False
    a, b = (g.edges[i] for i in edges)
    shared = {a.a, a.b} & {b.a, b.b}
    if len(shared) != 1 or a.a == a.b or b.a == b.b:
        return False
    fork = next(iter(shared))
    rest = [i for i in g.incident(fork) if i not in edges]
    if len(rest) != 1 or not all(g.nodes[n].kind == "end" for n in ({a.a, a.b} | {b.a, b.b}) - shared):
        return False
    far = g.nodes[g.other(rest[0], fork)].xy
    return float(np.hypot(*(far - fit.center))) > 2.0 * fit.radius


def _thick_rim(g: Graph, edges: set[int]) -> int | None:
    """The blob node that a candidate of two edges runs through, when the two join it to one
    other node and nothing else touches it: a tail ring thick on its far side, its blob a
    stretch of rim, the other node the junction where the shaft leaves. Else None."""
    if len(edges) != 2:
        return None
    a, b = (g.edges[i] for i in edges)
    if {a.a, a.b} != {b.a, b.b} or a.a == a.b:
        return None
    blob = next((n for n in (a.a, a.b) if g.nodes[n].kind == "blob"), None)
    return blob if blob is not None and len(g.incident(blob)) == 2 else None


def _coverage_with(fit: EllipseFit, pts: np.ndarray, blob: np.ndarray) -> float:
    """The angle (degrees, in 10-degree bins about the fit's centre) that a ring's skeleton
    points and a blob on its rim sweep together (the blob's stretch of rim has no skeleton)."""
    rel = np.concatenate([pts, blob]) - fit.center
    bins = np.unique(((np.arctan2(rel[:, 1], rel[:, 0]) + math.pi) / (2 * math.pi) * 36).astype(int) % 36)
    return len(bins) * 10.0


def _could_be_loop(pts: np.ndarray, arc: float) -> bool:
    """Cheap necessary test before an ellipse fit: a stroke sweeping >= 290 degrees around a
    centre is long for its extent and ends near where it started (any aspect up to 1:6)."""
    span = float(np.hypot(*np.ptp(pts, axis=0)))
    return arc >= 1.4 * span and float(np.hypot(*(pts[0] - pts[-1]))) <= 0.6 * span


def _absorb_overshoots(g: Graph, loops: list[_Loop], used: set[int]) -> None:
    """Short free ends hanging off a circle that follow its rim are the pen overshooting."""
    for lp in loops:
        for n in list(lp.nodes):
            for i in g.incident(n):
                e = g.edges[i]
                if i in used or g.nodes[g.other(i, n)].kind != "end" or e.length > 1.3 * lp.fit.radius:
                    continue
                r = np.linalg.norm(e.pts - lp.fit.center, axis=1)
                if np.all(np.abs(r - lp.fit.radius) < max(3.0, 0.3 * lp.fit.radius)):
                    used.add(i)
                    lp.edges.add(i)


def _find_heads(g: Graph, comp: np.ndarray, used: set[int], on_loops: set[int],
                on_circles: set[int] = frozenset()) -> list[_Head]:
    """Filled or open arrowheads at nodes that are not on a circle (on_loops: the nodes of
    circles and tail rings; on_circles: of circles alone, where a rotation's barb may end)."""
    heads = []
    for n, node in enumerate(g.nodes):
        if n in on_loops:
            continue
        inc = [i for i in g.incident(n) if i not in used]
        if node.kind == "blob" and len(inc) == 1:
            head = _blob_head(g, comp, n, inc[0])
            if head is not None:
                heads.append(head)
        elif len(inc) >= 3 and node.kind == "junction":
            # a side-joined V first: its skeleton also forks into three, but below the apex
            head = _side_joined_v_head(g, comp, n, inc) if len(inc) == 3 else None
            if head is None:
                head = _v_head(g, comp, n, _without_apex_spurs(g, n, inc), on_circles)
            if head is None:
                head = _small_filled_head(g, comp, n, inc)
            if head is None and len(inc) == 3:
                head = _stub_head(g, comp, n, inc)
            if head is not None:
                heads.append(head)
        elif (len(inc) == 2 and node.kind == "junction") or (len(inc) == 1 and node.kind != "blob"):
            # (a junction left with one edge: its spokes to a small triangle's corners were pruned)
            head = _small_filled_head(g, comp, n, inc)
            if head is not None:
                heads.append(head)
        elif len(inc) >= 2 and node.kind == "blob":
            head = _barbed_blob_head(g, comp, n, inc, on_circles, on_loops)
            if head is not None:
                heads.append(head)
    return heads


# A filled head drawn with a thin pen (half-width up to this, px: pens of 3 px and less) is
# at least 14 px long, far larger than its pen, and stays a pointed triangle; a piece that
# thin a pen leaves rounder than a dot (DOT_ROUNDNESS) is its tail dot. Over seeds 0-121
# this read 2 Geometric sketches more and lost none, and in 3 others an arrow read backwards
# (its dot taken for the head) became a headless-stroke warning. 2.0 did the same; at
# half-widths of 2.5 and more a small filled triangle can be that round (3 sketches lost).
THIN_DOT_MAX_HW = 1.5


def _small_filled_head(g: Graph, comp: np.ndarray, n: int, inc: list[int]) -> _Head | None:
    """A filled triangle too small for its pen to leave a thick blob: its skeleton is a short
    fork (spokes to the corners) at the end of the shaft, or just the shaft's end when the
    spokes were pruned. The ink there, with the shaft
    painted out, must be solid and clearly wider than the pen; the tip is the corner of its
    enclosing triangle farthest along the shaft's direction of travel."""
    hw = g.half_width
    size = _head_length(hw)
    shaft = max(inc, key=lambda i: g.edges[i].length)
    spokes = [i for i in inc if i != shaft]
    if g.edges[shaft].length < size or any(
            g.nodes[g.other(i, n)].kind != "end" or g.edges[i].length > 0.9 * size for i in spokes):
        return None
    pts = g.edges[shaft].from_node(n)
    forward = -_direction_at(pts, 2 * hw, max(6.0, 3 * hw))
    forked = bool(spokes) or g.nodes[n].kind == "junction"  # a junction left alone had spokes, pruned
    if not forked and _turns_back(pts, forward, size):
        return None  # a V's barb end whose partner merged with the shaft: the corner is wide, not a head
    # the ink within 1.2 head lengths of the node (only that disc's box is looked at)
    cx, cy = np.round(g.nodes[n].xy - 0.5).astype(int)
    r = int(math.ceil(1.2 * size))
    x0, y0 = max(0, int(cx) - r - 1), max(0, int(cy) - r - 1)
    sub = comp[y0:int(cy) + r + 2, x0:int(cx) + r + 2]
    painted = np.zeros_like(sub)
    far = pts[np.hypot(*(pts - g.nodes[n].xy).T) > 0.55 * size]  # the shaft beyond the triangle's base
    pen = hw  # the half-width (px) the head's width is judged against
    if len(far) > 1:
        # painted as wide as it is there: a hand's stroke widens where it slows, and a pen
        # wider than the component's median leaves slivers that make the head look hollow
        at = np.round(far[np.hypot(*(far - g.nodes[n].xy).T) <= r] - 0.5 - (x0, y0)).astype(int)
        local = float(np.median(cv2.distanceTransform(sub, cv2.DIST_L2, 3)[at[:, 1], at[:, 0]])) if len(at) else hw
        cv2.polylines(painted, [np.round(far - 0.5 - (x0, y0)).astype(np.int32)], False, 1,
                      max(1, int(round(2 * max(hw, local) + 3))))
        pen = _head_pen(g, n, shaft, hw, local)
    near = np.zeros_like(sub)
    cv2.circle(near, (int(cx) - x0, int(cy) - y0), r, 1, -1)
    piece = (sub & near & (1 - painted)).astype(np.uint8)
    ys, xs = np.nonzero(piece)
    if len(xs) < 12:
        return None
    shape = np.stack([xs + 0.5 + x0, ys + 0.5 + y0], axis=1).astype(np.float32)
    hull = cv2.convexHull(shape)
    solidity = len(shape) / max(cv2.contourArea(hull), 1.0)
    rel = shape - g.nodes[n].xy
    side = np.array([-forward[1], forward[0]])
    width = float(np.ptp(rel @ side))
    # a bare shaft end (no fork left) must be far wider than the pen, a hand's slow stroke
    # ends being a little wider too; a solid one (a small triangle whose corners JPEG or a
    # pale background thinned) a little less so, and it scores lower: a tail dot at the
    # other end must not tie with it
    bare = 4 * pen + 2 if solidity >= 0.85 else 5 * pen + 2
    if solidity < 0.8 or width < (bare if not forked else 2 * pen + 5):
        return None
    roundness = _roundness(shape)
    if roundness > DOT_ROUNDNESS and hw <= THIN_DOT_MAX_HW:
        return None  # a thin pen's tail dot (see THIN_DOT_MAX_HW)
    score = 0.7 if forked or width >= 5 * hw + 2 else 0.5
    _, tri = cv2.minEnclosingTriangle(hull)
    s = _arc_lengths(pts)
    behind = pts[min(int(np.searchsorted(s, 0.5 * size)), len(pts) - 1)]  # behind the triangle's base
    tip = _triangle_tip(tri.reshape(-1, 2).astype(np.float64), behind, forward)
    return _Head(n, shaft, tip, score * min(1.0, solidity), roundness)


def _head_pen(g: Graph, n: int, shaft: int, hw: float, local: float) -> float:
    """The half-width (px) a small filled head at node n is judged against: local, the depth
    (px) of the shaft's ink near the head, where that is less than the component's pen hw
    (which the blend with a warm or dark ground widened elsewhere: thin pink pens over wood
    measure 4.5 px for 2-4); but hw where the shaft's other end is a thick blob, for that is
    the head and this end its tail dot (Geometric 34/54 was read backwards so)."""
    return hw if g.nodes[g.other(shaft, n)].kind == "blob" else min(hw, local)


BARE_HEAD_MAX_TURN_DEG = 45.0  # a shaft leaving a small filled head turns less than this within 1.2 head lengths


def _turns_back(pts: np.ndarray, forward: np.ndarray, size: float) -> bool:
    """Whether a chain leaving a free end (pts, from the end; forward: the direction of travel
    into that end) turns by more than BARE_HEAD_MAX_TURN_DEG between 0.6 and 1.2 head
    lengths (size, px) along: the barb of a V and the shaft it folds back into."""
    s = _arc_lengths(pts)
    k0, k1 = np.searchsorted(s, [0.6 * size, 1.2 * size])
    if k1 >= len(pts) or k1 <= k0:
        return False
    away = _unit(pts[k1] - pts[k0])
    return float(np.dot(away, -forward)) < math.cos(math.radians(BARE_HEAD_MAX_TURN_DEG))


def _triangle_tip(verts: np.ndarray, attach: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """The corner of a filled head that the arrow points at: far from where the shaft joins
    and ahead along the shaft's direction of travel (a bent shaft's direction near the head
    is only roughly the head's, so neither test alone is safe)."""
    rel = verts - attach
    return verts[int(np.argmax(np.linalg.norm(rel, axis=1) + rel @ forward))]


V_SIDE_SPREAD_DEG = (25.0, 112.0)  # the angle between the barbs of a V whose shaft joins one barb from the side
V_SIDE_MIN_STRAIGHT_DEG = 150.0  # ... that barb runs on straight through the junction


def _side_joined_v_head(g: Graph, comp: np.ndarray, n: int, inc: list[int]) -> _Head | None:
    """An open V whose shaft meets one of its barbs below the apex (a hand's V drawn a little
    off the shaft's end, or a wide pen's notch filled in): at the junction that barb runs on
    straight (a free end each way, chords at least V_SIDE_MIN_STRAIGHT_DEG apart); along one
    side it turns at the apex (the point farthest from that edge's chord) into the other
    barb, V_SIDE_SPREAD_DEG apart, which runs out to a free end. Barbs are a head's size,
    and the shaft, longer than either barb (not than the apex side, which holds a barb and the
    stretch from the junction to the apex: a short arrow's shaft is often shorter than that),
    leaves the junction backwards, behind the V.
    The tip is the ink ahead of the apex along the V's axis, less the pen's half-width.
    """
    hw = g.half_width
    size = _head_length(hw)
    reach = 2 * hw, max(6.0, 3 * hw)
    xy = g.nodes[n].xy
    best = None
    for shaft in inc:
        a, b = [i for i in inc if i != shaft]
        if g.nodes[g.other(a, n)].kind != "end" or g.nodes[g.other(b, n)].kind != "end":
            continue
        for apex_edge, stub in ((a, b), (b, a)):
            if g.edges[shaft].length < g.edges[stub].length:
                continue  # the shaft is longer than either barb (the other is checked below)
            pts = g.edges[apex_edge].from_node(n)
            end, stub_end = pts[-1], g.edges[stub].from_node(n)[-1]
            if g.edges[stub].length + g.edges[apex_edge].length > 2 * BARB_MAX_HEADS * size:
                continue
            chord = _unit(end - xy)
            rel = pts - xy
            k = int(np.argmax(np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0])))
            apex = pts[k]
            l_in, l_out = float(np.linalg.norm(apex - xy)), float(np.linalg.norm(end - apex))
            if min(l_in, l_out) < max(3.0, hw) or l_out < 0.3 * size:
                continue
            if g.edges[shaft].length < l_out:
                continue
            to_apex, to_stub = _unit(apex - xy), _unit(stub_end - xy)
            if float(np.dot(to_apex, to_stub)) > math.cos(math.radians(V_SIDE_MIN_STRAIGHT_DEG)):
                continue  # the barb through the junction is not straight
            back, ahead = -to_apex, _unit(end - apex)
            spread = math.degrees(math.acos(np.clip(float(np.dot(back, ahead)), -1.0, 1.0)))
            if not V_SIDE_SPREAD_DEG[0] <= spread <= V_SIDE_SPREAD_DEG[1]:
                continue
            axis = _unit(back + ahead)  # from the apex back between the barbs
            if float(np.dot(_direction_at(g.edges[shaft].from_node(n), *reach), axis)) < 0.3:
                continue  # the shaft must leave backwards, behind the V
            score = float(np.dot(to_apex, -to_stub))
            if best is None or score > best[0]:
                best = (score, shaft, apex.copy(), -axis)
    if best is None:
        return None
    _, shaft, apex, forward = best
    far = march_to_edge(comp, apex, forward, 6 * hw + 6)
    return _Head(n, shaft, apex + forward * max(0.0, far - hw), 0.6)


STUB_MAX_BEND_DEG = 50.0  # an apex stub continues the shaft forward within this angle
STUB_BARB_DEG = (20.0, 100.0)  # ... with a barb leaving the junction this far from the shaft


def _stub_head(g: Graph, comp: np.ndarray, n: int, inc: list[int]) -> _Head | None:
    """A small V drawn with a wide pen whose one barb runs back along the shaft: its skeleton
    forks a little behind the apex into the shaft, the other barb and a short free stub on
    to the apex. The stub goes on roughly along the shaft (STUB_MAX_BEND_DEG) and the barb
    leaves to one side (STUB_BARB_DEG), a head's length at most; the tip is the ink ahead of
    the stub's end, less the pen's half-width."""
    hw = g.half_width
    size = _head_length(hw)
    stub, barb, shaft = sorted(inc, key=lambda i: g.edges[i].length)
    if (g.edges[stub].length > 3.0 * hw + 4.0 or g.nodes[g.other(stub, n)].kind != "end"
            or g.nodes[g.other(barb, n)].kind != "end" or g.edges[barb].length > BARB_MAX_HEADS * size):
        return None
    reach = hw, max(6.0, 3 * hw)
    d_stub, d_barb, d_shaft = (_direction_at(g.edges[i].from_node(n), *reach) for i in (stub, barb, shaft))
    barb_deg = math.degrees(math.acos(float(np.clip(np.dot(d_barb, d_shaft), -1, 1))))
    if float(np.dot(d_stub, -d_shaft)) < math.cos(math.radians(STUB_MAX_BEND_DEG)) or not STUB_BARB_DEG[0] <= barb_deg <= STUB_BARB_DEG[1]:
        return None
    end = g.nodes[g.other(stub, n)].xy
    forward = _unit(end - g.nodes[n].xy)
    ahead = march_to_edge(comp, end, forward, 3 * hw + 4)
    return _Head(n, shaft, end + forward * max(0.0, ahead - hw), 0.5)


def _without_apex_spurs(g: Graph, n: int, inc: list[int]) -> list[int]:
    """A wide pen's V often thins into a junction a little behind the apex plus a stub to the
    apex itself: drop such short free stubs, shortest first, down to three edges."""
    inc = sorted(inc, key=lambda i: g.edges[i].length)
    stub = 3.0 * g.half_width + 4.0
    while len(inc) > 3 and g.edges[inc[0]].length <= stub and g.nodes[g.other(inc[0], n)].kind == "end":
        inc = inc[1:]
    return inc


CORNER_MAX_SPREAD_DEG = 90.0  # widest angle between a barb and the shaft at a corner head (a folded V: its full spread)
CORNER_MIN_BARB_SPAN = 1.5  # ... whose barb's direction is measured over at least this many half-widths
CORNER_RING_MAX_SPREAD_DEG = 110.0  # widest angle at a corner head on a stroke from a tail ring or dot (105.3 seen)
CORNER_DOT_MAX_SCORE = 0.3  # a thick end read as a head this weak is taken for a tail dot there


def _weak_thick_head(h: _Head) -> bool:
    """Whether a thick end read as a head is so weak that, against a corner, it is a tail dot."""
    return h.roundness > 0 and h.score < CORNER_DOT_MAX_SCORE


def _drop_apex_stubs(g: Graph, comp: np.ndarray) -> None:
    """At a junction of a free barb, a shaft and a short free stub, the stub is the apex of a
    V whose other barb merged with the shaft: drop it and join barb and shaft, so that the
    corner head finder sees one stroke turning back at the apex, when barb and shaft are at
    most CORNER_MAX_SPREAD_DEG apart, or CORNER_RING_MAX_SPREAD_DEG when the shaft runs on to
    a junction or blob (a tail ring or dot: see _corner_heads). (Unless the three edges
    already make an open V: a small V whose shaft meets it at the apex has two short barbs,
    the shorter no longer than a stub.)"""
    stub = 3.0 * g.half_width + 4.0
    drop = set()
    for n, node in enumerate(g.nodes):
        if node.kind != "junction":
            continue
        inc = g.incident(n)
        if len(inc) != 3 or len(set(inc)) != 3:
            continue
        inc = sorted(inc, key=lambda i: g.edges[i].length)
        if g.edges[inc[0]].length > stub or g.nodes[g.other(inc[0], n)].kind != "end":
            continue
        free = [g.nodes[g.other(i, n)].kind == "end" for i in inc[1:]]
        if not any(free):
            continue
        spread = CORNER_MAX_SPREAD_DEG if all(free) else CORNER_RING_MAX_SPREAD_DEG
        d1, d2 = (_direction_at(g.edges[i].from_node(n), g.half_width, max(6.0, 3 * g.half_width)) for i in inc[1:])
        if float(np.dot(d1, d2)) >= math.cos(math.radians(spread)) and _v_head(g, comp, n, inc) is None:
            drop.add(inc[0])
    if drop:
        g.edges = [e for i, e in enumerate(g.edges) if i not in drop]
        _merge_pass_through(g)


def _corner_heads(g: Graph, comp: np.ndarray, used: set[int], heads: list[_Head],
                  on_rings: set[int] = frozenset(), on_circles: set[int] = frozenset()) -> list[_Head]:
    """Open V's whose one barb merged with the shaft (wide pens, narrow V's).

    What is left is one barb meeting the shaft at a sharp corner near a free end (or near a
    node of on_circles: a rotation's barb run into its circle, the other barb lost): the stroke
    runs out along the shaft, turns back by more than 100 degrees at the apex
    (CORNER_MAX_SPREAD_DEG) and runs a barb's length to its end. A stroke that leaves a tail
    ring (a node of on_rings), or from a thick end read only as a weak head (a tail dot,
    scoring under CORNER_DOT_MAX_SCORE), can only have its head at the free end, where a
    wider V with a barb folded onto the shaft leaves a corner of up to
    CORNER_RING_MAX_SPREAD_DEG (a check mark). The edge is split at the apex; the apex
    becomes a head whose tip is the ink farthest ahead of the corner, less the pen's
    half-width (a weak head's shaft edge is kept pointing at the shaft).
    """
    hw = g.half_width
    min_barb = 1.5 * hw + max(3.0, CORNER_MIN_BARB_SPAN * hw)  # the least distance of a corner from the free end, px
    weak = [_weak_thick_head(h) for h in heads]
    dots = [h for h, w in zip(heads, weak) if w]
    sure = [h for h, w in zip(heads, weak) if not w]
    head_nodes = {h.node for h in sure}
    taken = {h.edge for h in sure} | used | {i for i, e in enumerate(g.edges) if e.a in head_nodes or e.b in head_nodes}
    tails = set(on_rings) | {h.node for h in dots}
    out = []
    for i in range(len(g.edges)):
        e = g.edges[i]
        if i in taken or e.a == e.b:
            continue
        ends = [n for n in (e.a, e.b) if g.nodes[n].kind == "end"]
        spread = CORNER_RING_MAX_SPREAD_DEG if len(ends) == 1 and g.other(i, ends[0]) in tails else CORNER_MAX_SPREAD_DEG
        if len(ends) == 1 and g.other(i, ends[0]) in on_circles:
            ends.append(g.other(i, ends[0]))  # the barb's end on the circle, the shaft's free
        found = next(((c, n) for n in ends for c in [_corner_on(g, e.from_node(n), min_barb, spread)] if c is not None), None)
        if found is None:
            continue
        (k, forward), end = found
        pts = e.from_node(end)
        s = _arc_lengths(pts)
        apex = pts[k]
        reach = march_to_edge(comp, apex, forward, 6 * hw + 6)
        other = g.other(i, end)
        g.nodes.append(Node("junction", apex.copy()))
        apex_node = len(g.nodes) - 1
        barb, rest = (end, pts[:k + 1]), (other, pts[k:])
        if g.nodes[other].kind == "end" and s[k] > s[-1] - s[k]:
            barb, rest = rest, barb  # a one-edge arrow: the shorter side of the corner is the barb
        g.edges[i] = Edge(barb[0], apex_node, barb[1] if barb[0] == end else barb[1][::-1])
        g.edges.append(Edge(apex_node, rest[0], rest[1] if rest[0] == other else rest[1][::-1]))  # the shaft
        for h in dots:
            if h.edge == i:
                h.edge = len(g.edges) - 1
        used.add(i)
        out.append(_Head(apex_node, len(g.edges) - 1, apex + forward * max(0.0, reach - hw), 0.6, corner=True))
    return out


def _corner_on(g: Graph, pts: np.ndarray, min_barb: float,
               max_spread_deg: float = CORNER_MAX_SPREAD_DEG) -> tuple[int, np.ndarray] | None:
    """The sharpest corner (arms within max_spread_deg) on a chain leaving a free end
    (pts, from that end), at least min_barb px and at most 1.6 head lengths from it: (its
    index in pts, the unit direction the V points in), or None. Each arm's direction is
    measured beyond the rounded corner over up to 3 half-widths; a barb shorter than that,
    from its free end on."""
    hw = g.half_width
    size = _head_length(hw)
    skip, span = 1.5 * hw, max(5.0, 3.0 * hw)
    s = _arc_lengths(pts)
    ks = np.flatnonzero((s >= max(0.25 * size, min_barb)) & (s <= 1.6 * size) & (s <= s[-1] - max(2.0 * hw, 4.0)))
    if len(ks) == 0:
        return None
    last = len(pts) - 1
    ka0, ka1 = np.searchsorted(s, s[ks] - skip), np.searchsorted(s, np.maximum(s[ks] - skip - span, 0.0))
    kb0 = np.minimum(np.searchsorted(s, s[ks] + skip), last)
    kb1 = np.minimum(np.searchsorted(s, s[ks] + skip + span), last)
    kb0 = np.where(kb1 > kb0, kb0, ks)
    back = pts[ka1] - pts[ka0]
    ahead = pts[kb1] - pts[kb0]
    back /= np.maximum(np.linalg.norm(back, axis=1, keepdims=True), 1e-9)
    ahead /= np.maximum(np.linalg.norm(ahead, axis=1, keepdims=True), 1e-9)
    cos_spread = np.sum(back * ahead, axis=1)  # barb and shaft both leave the apex backwards
    j = int(np.argmax(cos_spread))
    if cos_spread[j] < math.cos(math.radians(max_spread_deg)):
        return None
    return int(ks[j]), -_unit(back[j] + ahead[j])


BARB_FOLDED_MIN_DEG = 50.0  # a lone barb this far from the shaft's way back pairs with a barb along the shaft
BARB_STRAIGHT_ON_DEG = 130.0  # ... and one this far from a shaft that runs on (not from a circle or ring) is the stroke running on
BARB_MAX_HEADS = 1.6  # a barb is at most this many typical head lengths (max(14, 8.4 half-widths) px)


def _barbed_blob_head(g: Graph, comp: np.ndarray, n: int, inc: list[int],
                      on_circles: set[int] = frozenset(), on_loops: set[int] = frozenset()) -> _Head | None:
    """A V whose apex thickened into a blob: one shaft, the rest short free barbs (or a
    barb's length into a node of on_circles, when a free edge too long for a barb is the
    shaft: a V's barb touching the circle beside it, not a short arrow drawn from its rim).
    on_loops: the nodes of circles and tail rings, where a shaft may start.

    The tip is the ink farthest along the shaft's direction of travel, less the half-width.
    """
    longest = BARB_MAX_HEADS * _head_length(g.half_width)
    free_shaft = any(g.nodes[g.other(i, n)].kind == "end" and g.edges[i].length > longest for i in inc)
    onward = [i for i in inc if g.nodes[g.other(i, n)].kind != "end"  # to a tail ring or on along the shaft
              and not (free_shaft and g.other(i, n) in on_circles and g.edges[i].length <= longest)]
    if len(onward) > 1:
        return None
    shaft = onward[0] if onward else max(inc, key=lambda i: g.edges[i].length)
    if not onward and len(inc) == 2:
        # a barb drawn back along the shaft thickens the stroke there: the blob lies along
        # the shaft, whichever of the two strokes is longer (the blob may take most of it)
        along = _elongation(_blob_shape(g, comp, n))
        if along is not None:
            reach = 2 * g.half_width, max(6.0, 3 * g.half_width)
            shaft = max(inc, key=lambda i: abs(float(np.dot(_direction_at(g.edges[i].from_node(n), *reach), along))))
    barbs = [i for i in inc if i != shaft]
    # barbs are shorter than the shaft (when the shaft runs on into a ring or further strokes
    # its own edge may be short) and never longer than a head's barbs: a longer one is the
    # shaft going on through a thick spot
    if not onward:
        longest = min(longest, 0.8 * g.edges[shaft].length)
    if any(g.edges[i].length > longest for i in barbs):
        return None
    reach = 2 * g.half_width, max(6.0, 3 * g.half_width)
    forward = -_direction_at(g.edges[shaft].from_node(n), *reach)
    ink = np.concatenate([g.nodes[n].blob] + [g.edges[i].pts for i in barbs])
    rel = ink - g.nodes[n].xy
    if np.all(rel @ forward < -g.half_width):  # nothing ahead of the blob: barbs point forward
        return None
    # the V's axis: the barbs sweep back from the tip on either side (a curved shaft's own
    # direction near the head is only roughly the axis); a lone barb at a V's full spread
    # from the shaft (BARB_FOLDED_MIN_DEG) has its partner drawn back along the shaft, merged
    # with it, so the shaft is the other side; at half a spread its partner is lost in the blob
    dirs = [_direction_at(g.edges[i].from_node(n), *reach) for i in barbs]
    if (onward and g.other(shaft, n) not in on_loops and len(dirs) == 1
            and float(np.dot(dirs[0], forward)) > math.cos(math.radians(180.0 - BARB_STRAIGHT_ON_DEG))):
        return None  # a stroke running on through a thick spot (where a barb rejoins it) into further strokes
    if len(dirs) == 1 and float(np.dot(dirs[0], -forward)) > math.cos(math.radians(BARB_FOLDED_MIN_DEG)):
        dirs = []
    back = -forward + sum(dirs, np.zeros(2))
    if dirs and float(np.linalg.norm(back)) > 0.5:
        forward = -_unit(back)
    ink = np.concatenate([_blob_shape(g, comp, n)] + [g.edges[i].pts for i in barbs])
    far = ink[int(np.argmax((ink - g.nodes[n].xy) @ forward))]
    return _Head(n, shaft, far - forward * g.half_width, 0.6)


BLOB_MIN_ELONGATION = 1.5  # a blob this many times longer than wide has a direction


def _elongation(shape: np.ndarray) -> np.ndarray | None:
    """The unit direction of a shape's long axis (pixel centres), or None when it is not
    BLOB_MIN_ELONGATION times longer than wide."""
    if len(shape) < 5:
        return None
    evals, evecs = np.linalg.eigh(np.cov((shape - shape.mean(axis=0)).T))
    if evals[0] <= 0 or math.sqrt(evals[1] / evals[0]) < BLOB_MIN_ELONGATION:
        return None
    return evecs[:, 1]


def _blob_shape(g: Graph, comp: np.ndarray, n: int) -> np.ndarray:
    """(N, 2) pixel centres of the whole thick part at blob node n, corners included.

    The blob found by opening loses its corners; the full shape is the ink left after the
    remaining (shaft) edges are painted out at stroke width, around the blob. It is looked
    for in a window of a head's size around the blob first, and in the whole crop when
    what the blob is part of there reaches the window's edge.
    """
    blob = g.nodes[n].blob
    h, w = comp.shape
    m = int(math.ceil(_head_length(g.half_width))) + 4
    lo, hi = blob.min(axis=0).astype(int), blob.max(axis=0).astype(int)
    window = (max(0, int(lo[0]) - m), max(0, int(lo[1]) - m), min(w, int(hi[0]) + 1 + m), min(h, int(hi[1]) + 1 + m))
    shape = _blob_shape_in(g, comp, blob, window)
    if shape is None:
        shape = _blob_shape_in(g, comp, blob, (0, 0, w, h))
    return shape


def _blob_shape_in(g: Graph, comp: np.ndarray, blob: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray | None:
    """_blob_shape within window (x0, y0, x1, y1 of comp); None when a piece the blob's
    pixels lie in touches the window's edge inside the crop (it may go on outside)."""
    x0, y0, x1, y1 = window
    sub = comp[y0:y1, x0:x1]
    shafts = np.zeros_like(sub)
    thick = max(1, int(round(2 * g.half_width + 3)))
    for e in g.edges:
        if g.nodes[e.a].kind == "end" and g.nodes[e.b].kind == "end":
            continue
        cv2.polylines(shafts, [np.round(e.pts - 0.5 - (x0, y0)).astype(np.int32)], False, 1, thick)
    rest = (sub & (1 - shafts)).astype(np.uint8)
    _, labels = cv2.connectedComponents(rest, connectivity=8)
    ids = labels[(blob[:, 1] - 0.5).astype(int) - y0, (blob[:, 0] - 0.5).astype(int) - x0]
    ids = ids[ids > 0]
    if len(ids) == 0:
        return blob
    h, w = comp.shape
    edge = set()
    if x0 > 0:
        edge.update(labels[:, 0].tolist())
    if y0 > 0:
        edge.update(labels[0, :].tolist())
    if x1 < w:
        edge.update(labels[:, -1].tolist())
    if y1 < h:
        edge.update(labels[-1, :].tolist())
    if edge.intersection(ids.tolist()):
        return None
    ys, xs = np.nonzero(labels == np.bincount(ids).argmax())
    return np.stack([xs + 0.5 + x0, ys + 0.5 + y0], axis=1)


def _roundness(blob: np.ndarray) -> float:
    """How much of its enclosing circle a shape (pixel centres) fills: a dot about 0.6-0.9,
    a filled arrowhead (a narrow triangle) about 0.4-0.5."""
    (_, _), rad = cv2.minEnclosingCircle(blob.astype(np.float32))
    return len(blob) / (math.pi * (rad + 0.5) ** 2)


def _ring_at(comp: np.ndarray, shape: np.ndarray, pad: float, min_area: int = 4) -> bool:
    """Whether the ink around a thick shape (pixel centres) encloses a hole of at least
    min_area pixels within the shape's own box: a tail ring drawn so thick for its size
    that it reads as a blob (a filled head has none; a ring beside it is not inside it)."""
    lo, hi = np.floor(shape.min(axis=0)).astype(int), np.ceil(shape.max(axis=0)).astype(int)
    x0, y0 = np.maximum(0, lo - int(math.ceil(pad)))
    x1, y1 = hi + int(math.ceil(pad))
    box = comp[y0:y1 + 1, x0:x1 + 1]
    contours, hierarchy = cv2.findContours(box, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return False
    for c, (_, _, _, parent) in zip(contours, hierarchy[0]):
        if parent < 0 or cv2.contourArea(c) < min_area:
            continue
        cx, cy = c[:, 0, :].mean(axis=0) + (x0, y0)
        if lo[0] - 1 <= cx <= hi[0] + 1 and lo[1] - 1 <= cy <= hi[1] + 1:
            return True
    return False


DOT_ROUNDNESS = 0.68  # a shape rounder than this (see _roundness) is a dot, not a head


def _is_round(blob: np.ndarray) -> bool:
    """Whether a shape (pixel centres) is a dot rather than a head."""
    return _roundness(blob) > DOT_ROUNDNESS


HEAD_MIN_TRIANGLE_FILL = 0.6  # a convex thick end filling this little of its enclosing triangle scores lowest
FILLED_HEAD_MIN_FILL = 0.82  # ... and this much is a filled triangle, whose tip head_tips picks
HEAD_MIN_ASPECT = 0.5  # a filled head's width across the shaft, at least this fraction of its length
THICK_STROKE_SCORE = 0.4  # the score factor of a filled "head" narrower than that
HEAD_MAX_AREA = 2.5  # a thick end of more than this many squared head lengths (max(14, 8.4 half-widths) px) ...
OBJECT_MAX_SHAFT = 2.0  # ... whose "shaft" is shorter than this many head lengths is an object (a strip of its edge)
OBJECT_TAIL_CONFIDENCE = 0.5  # a tail at the centre of a thick part that large (an object, not a dot) is a guess


def _blob_head(g: Graph, comp: np.ndarray, n: int, edge: int) -> _Head | None:
    """A thick end that is not round: a filled triangle, or a small V closed up by a wide pen.

    The tip of a convex head that fills its enclosing triangle (a filled triangle) is the
    corner head_tips scores best (far from where the shaft joins, and where a shaft curving
    on as it came would arrive), or the point between two that score about the same; of one
    filling it less, the ink nearest the corner farthest along the shaft's direction of
    travel; of a concave one, the ink farthest forward, less the pen's half-width.
    """
    e = g.edges[edge]
    return _blob_head_on(g, comp, n, edge, e.from_node(n), e.length)


def _blob_head_on(g: Graph, comp: np.ndarray, n: int, edge: int, shaft: np.ndarray, length: float) -> _Head | None:
    """_blob_head for the blob at node n with its shaft given as points leaving n (and their
    length, px); edge is the graph edge the head is recorded on."""
    shape = _blob_shape(g, comp, n)
    if _is_round(shape) or _ring_at(comp, shape, g.half_width + 2):
        return None  # a tail dot or a thick tail ring, not a head
    size = _head_length(g.half_width)
    if len(shape) > HEAD_MAX_AREA * size ** 2 and length < OBJECT_MAX_SHAFT * size:
        return None  # the face of a bright object of the ink's hue, a thin edge of it the "shaft"
    hull = cv2.convexHull(shape.astype(np.float32))
    solidity = min(1.0, len(shape) / max(cv2.contourArea(hull), 1.0))
    pointed = float(np.clip((0.75 - _roundness(shape)) / 0.25, 0.2, 1.0))  # a roundish dot scores low
    attach = shaft[0]
    if solidity >= 0.85:
        tri_area, tri = cv2.minEnclosingTriangle(hull)
        verts = tri.reshape(-1, 2).astype(np.float64)
        # a filled head fills its enclosing triangle (0.8 and up); a dot, even one run into
        # a thick stretch of shaft that makes it long rather than round, does not (a disc: 0.6)
        triangular = float(np.clip((len(shape) / max(float(tri_area), 1.0) - HEAD_MIN_TRIANGLE_FILL) / 0.2, 0.2, 1.0))
        forward = -_direction_at(shaft, 0.5 * g.half_width, max(5.0, 2 * g.half_width))
        if len(shape) >= FILLED_HEAD_MIN_FILL * float(tri_area):
            tip = head_tips.tip_point(verts, shaft)
        else:  # a small V closed up by a wide pen: the shaft may join it at the tip
            corner = _triangle_tip(verts, attach, forward)
            # the enclosing triangle of a shape this far from a triangle (a thick stretch of shaft
            # in it) reaches out past the ink: the tip is the ink nearest its corner
            tip = shape[int(np.argmin(np.linalg.norm(shape - corner, axis=1)))].astype(np.float64)
        # a filled head is about as wide across the shaft as it is long; a stretch of stroke
        # drawn slowly (a hand's thick start) is long and narrow: it scores far lower
        along, across = float(np.ptp(shape @ forward)), float(np.ptp(shape @ np.array([-forward[1], forward[0]])))
        narrow = THICK_STROKE_SCORE if across < HEAD_MIN_ASPECT * along else 1.0
        return _Head(n, edge, tip, solidity * pointed * narrow * triangular, _roundness(shape), len(shape) / size ** 2)
    forward = _unit(shape.mean(axis=0) - attach)
    far = shape[int(np.argmax(shape @ forward))]
    return _Head(n, edge, far - forward * g.half_width, 0.7 * solidity * pointed, _roundness(shape), len(shape) / size ** 2)


def _v_head(g: Graph, comp: np.ndarray, n: int, inc: list[int], on_circles: set[int] = frozenset()) -> _Head | None:
    """An open V: two short free barbs and a shaft meeting at the tip, barbs sweeping back.

    A rotation arrow's head lies close to its circle: one barb may run into the circle's
    stroke (end at a node of on_circles) when it is no longer than a barb can be and its
    partner is free."""
    hw = g.half_width
    lengths = [g.edges[i].length for i in inc]
    dirs = [_direction_at(g.edges[i].from_node(n), 2 * hw, max(6.0, 3 * hw)) for i in inc]
    longest = BARB_MAX_HEADS * _head_length(hw)
    best = None
    for s in range(3):
        barbs = [i for i in range(3) if i != s]
        ends = [g.nodes[g.other(inc[b], n)].kind == "end" for b in barbs]
        touching = [not e and g.other(inc[b], n) in on_circles and lengths[b] <= longest for b, e in zip(barbs, ends)]
        if not (all(ends) or (any(ends) and any(touching))):
            continue
        lb = [lengths[b] for b in barbs]
        if max(lb) > 3.0 * max(min(lb), 1.0) or max(lb) > 1.2 * lengths[s] + 10:
            continue
        spread = math.degrees(math.acos(np.clip(np.dot(dirs[barbs[0]], dirs[barbs[1]]), -1, 1)))
        back = _unit(dirs[barbs[0]] + dirs[barbs[1]])
        along = float(np.dot(back, dirs[s]))
        if not 25.0 <= spread <= 150.0 or along < 0.3:
            continue
        score = along * (1.0 - abs(lb[0] - lb[1]) / max(lb))
        if best is None or score > best[0]:
            best = (score, s, back)
    if best is None:
        return None
    score, s, back = best
    start = g.nodes[n].xy
    forward = -best[2]
    reach = march_to_edge(comp, start, forward, 6 * hw + 6)
    tip = start + forward * max(0.0, reach - hw)
    return _Head(n, inc[s], tip, float(np.clip(score, 0.0, 1.0)))


# of a shaft's two thick ends, one smaller than any filled head (a drawn one covers at least
# about 0.36 squared head lengths) and than this fraction of the other ...
HEAD_MIN_AREA, HEAD_AREA_RATIO = 0.3, 0.4
HEAD_AREA_MIN_SCORE = 0.5  # ... is the tail when the other reads as a head this surely
HEAD_SCORE_CLEAR_MARGIN = 0.2  # a shaft with heads at both ends keeps the far better one
HEAD_ROUNDNESS_MARGIN = 0.15  # ... or, both thick and scores closer, the clearly less round one
DOT_MIN_ROUNDNESS = 0.5  # ... when the rounder one is round enough to be a hand's tail dot
HEAD_SCORE_MARGIN = 0.1  # ... or else the clearly better one (and then the less round)


def _trace_arrow(g: Graph, comp: np.ndarray, head: _Head, loops: list[_Loop], used: set[int],
                 heads: list[_Head], offset: np.ndarray, config: KeypointConfig, parts: _Parts,
                 demoted: set[int], traced: set[int]) -> None:
    """Follow the shaft from the head to the tail and record the arrow.

    Heads are traced best first (their nodes go into traced); when the shaft ends in another,
    clearly weaker head, that end becomes the tail (its node goes into demoted); heads of
    similar strength at both ends are an overlap warning. The shaft may run on into the
    edge that another head leaves by (every head's edge is taken up front) when that head is
    not yet traced or was demoted.
    """
    n, e = head.node, head.edge
    traced.add(n)
    chain = [g.edges[e].from_node(n)]
    cur = g.other(e, n)
    head_nodes = {h.node for h in heads}
    into_head = {h.edge: h.node for h in heads if h.node not in traced or h.node in demoted}
    walked = []
    while True:
        loop = next((lp for lp in loops if cur in lp.nodes), None)
        rest = [i for i in g.incident(cur) if i not in used
                or (i in into_head and i not in walked and g.other(i, cur) == into_head[i])]
        if loop is not None or g.nodes[cur].kind == "end" or not rest or cur in head_nodes:
            break
        if len(rest) > 1 and sum(g.edges[i].length for i in [e] + walked) <= _head_length(g.half_width):
            # a short free stub beside the one way on, a head's length from it: a barb's stray end
            on = [i for i in rest if not (g.nodes[g.other(i, cur)].kind == "end"
                                          and g.edges[i].length < max(TRACE_STUB_PX, TRACE_STUB_HALF_WIDTHS * g.half_width))]
            rest = on if len(on) == 1 else rest
        if len(rest) != 1:
            parts.warnings.append(_overlap_warning(g, cur, offset, comp))
            return
        used.add(rest[0])
        walked.append(rest[0])
        chain.append(g.edges[rest[0]].from_node(cur))
        cur = g.other(rest[0], cur)
    if cur in head_nodes and cur not in demoted:
        other = next(h for h in heads if h.node == cur)
        tail_end = _tail_end(head, other)
        if tail_end is other:
            demoted.add(cur)
        elif tail_end is head and head.corner:
            # a tail ring's hook: the walk ran the whole shaft, record it from the other end
            demoted.update((n, cur))
            chain, head, cur = [c[::-1] for c in chain[::-1]], other, n
        elif tail_end is head:
            demoted.add(n)  # this end is the tail dot: trace the arrow from the other end
            used.difference_update(walked)
            _trace_arrow(g, comp, other, loops, used, heads, offset, config, parts, demoted, traced)
            demoted.add(other.node)  # traced: not again
            return
    if cur in head_nodes and cur not in demoted:
        parts.warnings.append(KeypointWarning(
            "unseparable_overlap", "a shaft has a head at both ends (two arrows drawn into each other?)",
            _region(np.concatenate(chain) + offset, g.half_width)))
        return
    pts = np.concatenate(chain)[::-1]  # tail -> head
    tail, conf_tail = _tail_point(g, comp, cur, pts, loop)
    path = np.concatenate([[tail], pts, [head.tip]])
    # a corner head is a V with one barb merged onto the shaft: that stretch of shaft is two
    # pens wide, and for a short arrow it is most of the shaft
    if _through_thick_ink(comp, pts, g.half_width * (CORNER_SHAFT_WIDTHS if head.corner else 1.0)):
        parts.leftovers.append(pts + offset)
        return  # the "shaft" is the medial axis of a filled shape (an object of the ink's hue)
    arrow = Arrow(tuple(tail + offset), _resample_waypoints(path + offset, config.waypoint_spacing_px),
                  tuple(head.tip + offset), confidence=float(head.score * conf_tail))
    parts.arrows.append((arrow, path + offset))
    used.update(_barbs(g, head))


def _barbs(g: Graph, head: _Head) -> list[int]:
    """The edges of a traced arrow's head that run out to free ends from its node: a V's
    barbs, claimed with the arrow (left over, a long barb would read as a headless shaft)."""
    n = head.node
    return [i for i in g.incident(n) if i != head.edge and g.other(i, n) != n and g.nodes[g.other(i, n)].kind == "end"]


TRACE_STUB_PX = 6.0  # a free end this short (px, or TRACE_STUB_HALF_WIDTHS half-widths) off a shaft near its head is a stub
TRACE_STUB_HALF_WIDTHS = 3.0


def _tail_end(head: _Head, other: _Head) -> _Head | None:
    """Of a shaft's two ends that both read as heads (head traced first, the surer), the one
    that is its tail, or None when they cannot be told apart. A small filled "head" as round
    as a dot against one that is not is a dot; a corner against a filled head (no dot) is a tail
    ring broken open into a hook; a thick end smaller than any filled head, and
    far smaller than a clear one at the other end, is a hand's slow start; and, failing a
    far stronger end, a thick end against an open V is the tail (a dot, or a hand's slow
    start) however round it is."""
    round_ends = [h for h in (head, other) if h.roundness > DOT_ROUNDNESS]
    if len(round_ends) == 1:
        return round_ends[0]  # a dot read as a small filled head, against a head that is not round
    corners = [h for h in (head, other) if h.corner]
    filled = [h for h in (head, other) if h.roundness > 0 and not _weak_thick_head(h)]
    if len(corners) == 1 and len(filled) == 1:  # (a corner's roundness is 0: never filled)
        return corners[0]  # a stroke's turn against a filled head that is no tail dot: a tail ring broken open
    small, large = sorted((head, other), key=lambda h: h.area)
    if 0 < small.area < min(HEAD_MIN_AREA, HEAD_AREA_RATIO * large.area) and large.score >= HEAD_AREA_MIN_SCORE:
        return small  # a thick end far smaller than a clear head at the other: a hand's thick start
    if head.score >= other.score + HEAD_SCORE_CLEAR_MARGIN:
        return other  # the far weaker end is the tail (a dot or ring read as a head)
    rounder = _clearly_rounder(head, other)
    if rounder is not None and head.roundness > 0 and other.roundness > 0:
        return rounder  # two thick ends of similar strength: the clearly rounder is a tail dot
    thick = [h for h in (head, other) if h.roundness > 0]
    if len(thick) == 1 and not (head.corner or other.corner):
        return thick[0]  # an open V against a thick end of similar strength: a V is never a tail
    if head.score >= other.score + HEAD_SCORE_MARGIN:
        return other  # the weaker end is the tail
    return rounder


def _clearly_rounder(a: _Head, b: _Head) -> _Head | None:
    """Of two ends, the one clearly rounder than the other and round enough to be a hand's
    tail dot (open heads have roundness 0), or None."""
    if b.roundness >= max(DOT_MIN_ROUNDNESS, a.roundness + HEAD_ROUNDNESS_MARGIN):
        return b
    if a.roundness >= max(DOT_MIN_ROUNDNESS, b.roundness + HEAD_ROUNDNESS_MARGIN):
        return a
    return None


SHAFT_MAX_THICK_FRACTION = 0.5  # a shaft runs through ink much wider than its pen along at most this much of its length
CORNER_SHAFT_WIDTHS = 2.0  # the pens a corner head's shaft may be wide (a barb drawn back along it)


def _through_thick_ink(comp: np.ndarray, pts: np.ndarray, hw: float) -> bool:
    """Whether a traced shaft (crop points, tail -> head) runs mostly through ink far wider
    than the pen (distance to the edge beyond 2 half-widths + 1.5 px): the medial axis of a
    filled object of the ink's hue (a block's face), not a stroke; a real shaft is that
    thick only where it meets a head, a tail dot or another stroke."""
    if len(pts) < 4:
        return False
    dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
    xi = np.clip(pts[:, 0].astype(int), 0, comp.shape[1] - 1)
    yi = np.clip(pts[:, 1].astype(int), 0, comp.shape[0] - 1)
    return float(np.mean(dt[yi, xi] > 2.0 * hw + 1.5)) > SHAFT_MAX_THICK_FRACTION


def _tail_point(g: Graph, comp: np.ndarray, n: int, pts: np.ndarray, loop: _Loop | None) -> tuple[np.ndarray, float]:
    node = g.nodes[n]
    if loop is not None:
        return (loop.fit.center.copy(), 1.0) if loop.ring else (node.xy.copy(), 1.0)
    if node.kind == "blob":
        shape = _blob_shape(g, comp, n)
        large = len(shape) > HEAD_MAX_AREA * _head_length(g.half_width) ** 2
        return shape.mean(axis=0), OBJECT_TAIL_CONFIDENCE if large else 1.0
    back = _unit(pts[0] - pts[min(len(pts) - 1, max(2, int(3 * g.half_width)))])
    reach = march_to_edge(comp, node.xy, back, 3 * g.half_width + 4)
    return node.xy + back * max(0.0, reach - g.half_width), 0.9


def _resample_waypoints(path: np.ndarray, spacing: float) -> tuple[Point, ...]:
    if len(path) >= 7:
        kernel = np.ones(5) / 5
        padded = np.concatenate([path[:1], path[:1], path, path[-1:], path[-1:]])  # the ends repeated
        smooth = np.stack([np.convolve(padded[:, k], kernel, "valid") for k in (0, 1)], 1)
        smooth[0], smooth[-1] = path[0], path[-1]
        path = smooth
    pts = resample_polyline(path, spacing)
    return tuple((float(x), float(y)) for x, y in pts[1:-1])


def _region(pts: np.ndarray, pad: float) -> Region:
    return Region(int(pts[:, 0].min() - pad), int(pts[:, 1].min() - pad),
                  int(math.ceil(pts[:, 0].max() + pad)), int(math.ceil(pts[:, 1].max() + pad)))


def _overlap_warning(g: Graph, n: int, offset: np.ndarray, comp: np.ndarray) -> KeypointWarning:
    ys, xs = np.nonzero(comp)
    region = Region(int(xs.min() + offset[0]), int(ys.min() + offset[1]), int(xs.max() + 1 + offset[0]), int(ys.max() + 1 + offset[1]))
    x, y = g.nodes[n].xy + offset
    return KeypointWarning("unseparable_overlap",
                           f"strokes of one colour cross or branch at ({x:.0f}, {y:.0f}); cannot tell which shaft continues",
                           region)


# ---------------------------------------------------------------- steps


def outer_contours(found: tuple) -> list[np.ndarray]:
    """The outer contours (not holes) of a mask's cv2.findContours with RETR_CCOMP."""
    contours, hierarchy = found
    if hierarchy is None:
        return []
    return [c for c, (_, _, _, parent) in zip(contours, hierarchy[0]) if parent < 0]


def ink_components(mask: np.ndarray, min_area: int, border: int = 3, found: tuple | None = None):
    """Each 8-connected component of a 0/1 mask with at least min_area pixels, as
    (x, y, w, h, crop): its bounding box and a 0/1 crop of it alone with a zero border.

    Outer contours find the components (much faster than labelling the whole image); each is
    then labelled inside its own box only. found: the mask's contours and hierarchy when
    already known (cv2.findContours with RETR_CCOMP, CHAIN_APPROX_SIMPLE).
    """
    outer = outer_contours(cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE) if found is None else found)
    for contour in sorted(outer, key=lambda c: (int(c[0, 0, 1]), int(c[0, 0, 0]))):  # raster order
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < min_area:
            continue
        box = mask[y:y + h, x:x + w]
        _, labels = cv2.connectedComponents(box, connectivity=8)
        cx, cy = contour[0, 0]
        comp = (labels == labels[cy - y, cx - x]).astype(np.uint8)
        if cv2.countNonZero(comp) < min_area:
            continue
        yield x, y, w, h, cv2.copyMakeBorder(comp, border, border, border, border, cv2.BORDER_CONSTANT, value=0)


FRINGE_REACH_PX = 2  # how close to another colour's ink a thin mark must lie to be its JPEG fringe
FRINGE_MIN_FRACTION = 0.75  # ... and how much of it


FRINGE_CHROMA_MARGIN = 20.0  # ... while duller (8-bit chroma) than that ink


def _is_fringe(comp: np.ndarray, others: np.ndarray, rgb: np.ndarray, palette: Palette | None = None,
               own: PaletteEntry | None = None) -> bool:
    """Whether a component hugs another colour's ink along most of its pixels and is duller
    than it, or is of that colour itself (the palette classifies the median of its stroke
    centres as a colour other than own, the mask's): the blend of that ink with a background
    of this colour's hue (a green ring's rim over a dark blue object, or a thin green stroke
    over a pale blue one, reads as cyan), not a stroke of its own. comp, others (the other
    colours' masks) and rgb are the same crop."""
    if not cv2.countNonZero(others) or not _lies_beside(comp, others, FRINGE_MIN_FRACTION):
        return False
    hugged = (others & _within_reach(comp)) > 0
    pix = rgb.astype(np.int16)
    chroma = pix.max(axis=2) - pix.min(axis=2)
    if float(np.median(chroma[comp > 0])) < float(np.median(chroma[hugged])) - FRINGE_CHROMA_MARGIN:
        return True
    if palette is None or own is None:
        return False
    dt = cv2.distanceTransform(comp, cv2.DIST_L2, 5)
    centres = dt >= stroke_half_width(comp, dt)  # the least blended pixels
    seen = palette.classify_rgb(tuple(int(c) for c in np.median(rgb[centres], axis=0)))
    return seen is not None and seen.name != own.name


def _lies_beside(comp: np.ndarray, others: np.ndarray, share: float) -> bool:
    """Whether at least this share of a mark's pixels lie within FRINGE_REACH_PX of other
    ink (comp and others: 0/1 masks of the same crop)."""
    n = cv2.countNonZero(comp)
    return n > 0 and cv2.countNonZero(comp & _within_reach(others)) >= share * n


def _within_reach(mask: np.ndarray) -> np.ndarray:
    """The 0/1 mask of pixels within FRINGE_REACH_PX (a square's reach) of the mask's ink."""
    k = 2 * FRINGE_REACH_PX + 1
    return cv2.dilate(mask, np.ones((k, k), np.uint8))


SLIVER_MAX_HW = 1.0  # a mark this thin (half-width, px) ...
SLIVER_MIN_HUG = 0.3  # ... lying along another colour's ink over this share of its pixels ...
SLIVER_RING_PX = 3  # ... whose surroundings this far out (px, off all ink) ...
SLIVER_MAX_HUE_DEG = 20.0  # ... are of its own hue (within this many degrees), darker ...
SLIVER_MIN_SATURATION = 0.6  # ... and this saturated (HSV): an object's faces (a dark neutral one reads bluish)


def _is_face_sliver(comp: np.ndarray, others: np.ndarray, rgb: np.ndarray) -> bool:
    """Whether a thin mark is the strip of a same-hue object's bright face (a sim block's top)
    that another colour's stroke across the object leaves: it lies along that ink for a good
    share of its pixels, and beyond it lie the object's darker, saturated faces of its own
    hue. A thin stroke of ink is surrounded by whatever it was drawn over. comp, others (the
    other colours' masks) and rgb are the same crop."""
    if not _lies_beside(comp, others, SLIVER_MIN_HUG):
        return False
    r = 2 * SLIVER_RING_PX + 1
    ring = (cv2.dilate(comp, np.ones((r, r), np.uint8)) > 0) & (comp == 0) & (others == 0)
    if not ring.any():
        return False
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.float64)  # hue in 2-degree steps
    mark, around = np.median(hsv[comp > 0], axis=0), np.median(hsv[ring], axis=0)
    turn = abs(mark[0] - around[0]) * 2.0
    return (min(turn, 360.0 - turn) <= SLIVER_MAX_HUE_DEG and around[2] < mark[2] - OBJECT_DARKER_LEVELS
            and around[1] >= 255.0 * SLIVER_MIN_SATURATION)


# A thin pen's stroke in a JPEG frame breaks where its blend with the background leaves the
# ink's hue family (green over orange wood reads yellow, blue over red reads purple): facing
# stroke ends of such pens, at most BRIDGE_MAX_GAP_PX apart, are joined again.
BRIDGE_ANCHOR_MAX_HALF_WIDTH_PX = 1.0  # only pens this thin (half-width, px; pens of 2-3 px) break so
BRIDGE_MAX_HALF_WIDTH_PX = 1.5  # ... though a piece smaller than a digit may be this wide (its blend thickens a small head)
# across a gap this long (px), each end faces the other within this angle (at 5 px and less,
# two ends side by side: a direction taken over 7 px of a trembling stroke is rough)
BRIDGE_TOUCH_GAP_PX, BRIDGE_TOUCH_COS = 5.0, math.cos(math.radians(70.0))
BRIDGE_SHORT_GAP_PX, BRIDGE_SHORT_COS = 10.0, math.cos(math.radians(55.0))
BRIDGE_MAX_GAP_PX, BRIDGE_LONG_COS = 24.0, math.cos(math.radians(25.0))
BRIDGE_MAX_COS = math.cos(math.radians(100.0))  # two joined ends point at least this far apart
# a 2 px pen over wood breaks into dashes with 3-4 px of skeleton, which must still carry the bridge
BRIDGE_MIN_SKELETON_PX = 3  # fragments down to this length (px; enough for a direction) carry a stroke across a gap
BRIDGE_DIRECTION_REACH_PX = 7.0  # an end's direction is from its skeleton this far back
BRIDGE_DOT_MIN_DT_PX = 3.0  # a skeleton end this far (px) inside the ink is in a blob over twice a thin pen's width
BRIDGE_MAX_PIECES = 3  # a gap is crossed by at most this many fragments
BRIDGE_BLOB_COS = math.cos(math.radians(30.0))  # a stroke end points at a small solid piece it joins within this angle
BRIDGE_BLOB_MIN_SOLIDITY = 0.8  # ... which fills this much of its convex hull
BRIDGE_BLOB_MAX_HEADS = 1.5  # ... and is at most this many of a thin pen's head lengths long or high
BRIDGE_BLOB_MAX_ASPECT = 2.0  # ... and at most this many times as long as wide (an arm's "1" blurred solid is longer)


@dataclass
class _StrokeEnd:
    """A free end of a thin component: point (image px), outward unit direction, component index."""

    xy: np.ndarray
    direction: np.ndarray
    comp: int


def bridge_gaps(mask: np.ndarray, others: np.ndarray | None, min_size: float, found: tuple | None = None) -> np.ndarray:
    """The mask with the gaps of broken thin strokes drawn in (a new array), or mask itself
    when there are none.

    Two ends of different components at most BRIDGE_MAX_GAP_PX apart are joined, closest
    first, each end once, by a one-pixel line (the skeleton needs no more), when each points
    at the other (see _may_join) and the join reaches a stroke at least min_size px wide or
    high that is not the fringe of another colour (others: the other colours' masks): the
    blend at the edges of a blue stroke over red reads pink, in pieces that must stay apart.
    Two pieces that each fall short of min_size may join each other across a short gap when
    together they span it (see _paired_pieces). found: the mask's contours, as ink_components
    takes them, when already known.
    """
    all_contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE) if found is None else found
    if hierarchy is None:
        return mask
    holes: dict[int, list[np.ndarray]] = {}
    for c, (_, _, _, parent) in zip(all_contours, hierarchy[0]):
        if parent >= 0:
            holes.setdefault(int(parent), []).append(c)
    contours = [c for k, c in enumerate(all_contours) if hierarchy[0][k][3] < 0 and _thin_enough(c, holes.get(k, ()))]
    boxes = np.array([cv2.boundingRect(c) for c in contours]).reshape(-1, 4)
    if len(boxes) < 2:
        return mask
    g = BRIDGE_MAX_GAP_PX
    lo, hi = boxes[:, :2] - g, boxes[:, :2] + boxes[:, 2:] + g
    near = np.all((lo[:, None] <= boxes[None, :, :2] + boxes[None, :, 2:]) & (boxes[None, :, :2] <= hi[:, None]), axis=2)
    np.fill_diagonal(near, False)
    anchored = {int(k): not _hugs(mask, others, boxes[k])
                for k in np.flatnonzero((boxes[:, 2:].max(axis=1) >= min_size) & near.any(axis=1))}
    paired = _paired_pieces(mask, others, boxes, near, anchored, min_size)
    reach = np.zeros(len(boxes), bool)
    reach[[k for k, a in anchored.items() if a] + sorted(paired)] = True
    for _ in range(BRIDGE_MAX_PIECES):  # only pieces a chain of joins from an anchor can reach
        reach |= near[reach].any(axis=0)
    pieces = [int(k) for k in np.flatnonzero(reach)]
    pens = [BRIDGE_MAX_HALF_WIDTH_PX if boxes[k][2:].max() < min_size else BRIDGE_ANCHOR_MAX_HALF_WIDTH_PX for k in pieces]
    ends = _stroke_ends(mask, contours, boxes, pieces, pens)
    for k in pieces:
        anchored.setdefault(k, False)
    xy = np.array([e.xy for e in ends]).reshape(-1, 2)
    piece = np.array([e.comp for e in ends])
    dist = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    close = np.triu((dist <= BRIDGE_MAX_GAP_PX) & (piece[:, None] != piece[None, :]), 1)  # _may_join's first test, for all at once
    pairs = sorted((float(dist[i, j]), int(i), int(j)) for i, j in zip(*np.nonzero(close)) if _may_join(ends[i], ends[j]))
    group = {k: k for k in anchored}
    out, used, joined = mask, set(), True
    while joined:  # a fragment joined to an anchored stroke anchors the next join
        joined = False
        for d, i, j in pairs:
            a, b = ends[i], ends[j]
            ga, gb = group[a.comp], group[b.comp]
            if i in used or j in used or ga == gb:
                continue
            if not (anchored[ga] or anchored[gb] or _pair_joins(a, b, paired, boxes, min_size, d)):
                continue
            out = out.copy() if out is mask else out
            _close_along(out, *_draw_bridge(out, a.xy, b.xy))
            used |= {i, j}
            group = {k: ga if v == gb else v for k, v in group.items()}
            anchored[ga] = True
            joined = True
    free = [e for k, e in enumerate(ends) if k not in used and anchored[group[e.comp]]]
    return _bridge_to_blobs(out, mask, all_contours, hierarchy[0], free)


def _bridge_to_blobs(out: np.ndarray, mask: np.ndarray, contours: Sequence[np.ndarray], hierarchy: np.ndarray,
                     ends: list[_StrokeEnd]) -> np.ndarray:
    """out (or a copy, when out is mask) with each free end of an anchored thin stroke joined
    by a one-pixel line to a small solid piece of mask (see _solid_pieces) that it points at
    across a gap: a filled head or a tail dot that the blend cut off its shaft. Pointed at:
    the piece within BRIDGE_MAX_GAP_PX of the end, its centre within BRIDGE_BLOB_COS of the
    end's direction."""
    pieces = _solid_pieces(mask, contours, hierarchy, [e.xy for e in ends])
    for e in ends:
        for pts in pieces:
            d = np.hypot(*(pts - e.xy).T)
            if float(d.min()) <= BRIDGE_MAX_GAP_PX and float(np.dot(e.direction, _unit(pts.mean(axis=0) - e.xy))) >= BRIDGE_BLOB_COS:
                out = out.copy() if out is mask else out
                _draw_bridge(out, e.xy, pts[int(np.argmin(d))])
                break
    return out


def _solid_pieces(mask: np.ndarray, contours: Sequence[np.ndarray], hierarchy: np.ndarray,
                  near: list[np.ndarray]) -> list[np.ndarray]:
    """The outer contours (pixel centres, x, y) of mask's pieces whose box lies within
    BRIDGE_MAX_GAP_PX of a point of near that could be a thin pen's filled head or tail dot:
    no longer or higher than BRIDGE_BLOB_MAX_HEADS of its head lengths, at least
    BRIDGE_DOT_MIN_DT_PX thick (an arm's digit, written with the thin pen right behind a
    tail, is not), no more than BRIDGE_BLOB_MAX_ASPECT times as long as wide (nor is a "1"
    that JPEG and the blend thickened) and filling BRIDGE_BLOB_MIN_SOLIDITY of their convex
    hull (a same-hue object's corner, less often)."""
    if not near:
        return []
    points = np.array(near)
    longest = BRIDGE_BLOB_MAX_HEADS * _head_length(BRIDGE_ANCHOR_MAX_HALF_WIDTH_PX)
    out = []
    for k, c in enumerate(contours):
        box = np.array(cv2.boundingRect(c))
        if hierarchy[k][3] >= 0 or box[2:].max() > longest or not np.any(
                np.all((points >= box[:2] - BRIDGE_MAX_GAP_PX) & (points <= box[:2] + box[2:] + BRIDGE_MAX_GAP_PX), axis=1)):
            continue
        crop = _contour_crop(mask, c, box, 1)
        _, sides, _ = cv2.minAreaRect(c)
        if (cv2.countNonZero(crop) >= BRIDGE_BLOB_MIN_SOLIDITY * max(cv2.contourArea(cv2.convexHull(c)), 1.0)
                and max(sides) <= BRIDGE_BLOB_MAX_ASPECT * max(min(sides), 1.0)
                and float(cv2.distanceTransform(crop, cv2.DIST_L2, 3).max()) >= BRIDGE_DOT_MIN_DT_PX):
            out.append(c.reshape(-1, 2) + 0.5)
    return out


def _contour_crop(mask: np.ndarray, contour: np.ndarray, box: np.ndarray, border: int) -> np.ndarray:
    """The ink of mask inside an outer contour (its holes stay holes), as a 0/1 crop of
    its box (x, y, w, h) with a zero border of the given width."""
    x, y, w, h = (int(v) for v in box)
    crop = np.zeros((h + 2 * border, w + 2 * border), np.uint8)
    cv2.drawContours(crop, [contour], 0, 1, -1, offset=(border - x, border - y))
    crop[border:-border, border:-border] &= mask[y:y + h, x:x + w]
    return crop


def _draw_bridge(mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Draw a one-pixel line into mask (in place) from point a to point b (x, y, image px),
    thin so that it leaves no thick spot to read as a head; return the two pixels it joins."""
    p, q = np.round(a - 0.5).astype(int), np.round(b - 0.5).astype(int)
    cv2.line(mask, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 1)
    return p, q


def _close_along(mask: np.ndarray, p: np.ndarray, q: np.ndarray) -> None:
    """Close mask (in place) around a bridge drawn from p to q (x, y) as the frame's masks
    were closed (CLOSE_PX): a bridge run past a dash lying beside it leaves one-pixel slits
    between the two, whose skeleton would be a ladder of loops."""
    h, w = mask.shape
    x0, y0 = max(0, int(min(p[0], q[0])) - CLOSE_PX), max(0, int(min(p[1], q[1])) - CLOSE_PX)
    x1, y1 = min(w, int(max(p[0], q[0])) + CLOSE_PX + 1), min(h, int(max(p[1], q[1])) + CLOSE_PX + 1)
    box = mask[y0:y1, x0:x1]
    box |= cv2.morphologyEx(box, cv2.MORPH_CLOSE, np.ones((CLOSE_PX, CLOSE_PX), np.uint8))


def _paired_pieces(mask: np.ndarray, others: np.ndarray | None, boxes: np.ndarray, near: np.ndarray,
                   anchored: dict[int, bool], min_size: float) -> set[int]:
    """Pieces (indices into boxes, x, y, w, h) smaller than min_size that lie near another
    such piece with which they would span min_size, away from the other colours' ink: a
    thin pen's short arrow broken in two, whose head and shaft are each the size of a digit."""
    small = np.ones(len(boxes), bool)
    small[list(anchored)] = False
    ks, js = np.nonzero(np.triu(near & small[:, None] & small[None, :]))
    lo = np.minimum(boxes[ks, :2], boxes[js, :2])
    hi = np.maximum(boxes[ks, :2] + boxes[ks, 2:], boxes[js, :2] + boxes[js, 2:])
    spans = (hi - lo).max(axis=1) >= min_size
    out: set[int] = set()
    for k, j, a, b in zip(ks[spans], js[spans], lo[spans], hi[spans]):
        if not _hugs(mask, others, np.concatenate([a, b - a])):
            out |= {int(k), int(j)}
    return out


def _pair_joins(a: _StrokeEnd, b: _StrokeEnd, paired: set[int], boxes: np.ndarray, min_size: float, gap: float) -> bool:
    """Whether two stroke ends of paired pieces (see _paired_pieces) join without an anchor:
    across a short gap (BRIDGE_SHORT_GAP_PX), into a stroke of at least min_size."""
    return (a.comp in paired and b.comp in paired and gap <= BRIDGE_SHORT_GAP_PX
            and _union_size(boxes[a.comp], boxes[b.comp]) >= min_size)


def _union_size(a: np.ndarray, b: np.ndarray) -> int:
    """The longer side (px) of the box around two (x, y, w, h) boxes."""
    lo = np.minimum(a[:2], b[:2])
    hi = np.maximum(a[:2] + a[2:], b[:2] + b[2:])
    return int((hi - lo).max())


def _thin_enough(contour: np.ndarray, holes: Sequence[np.ndarray] = ()) -> bool:
    """A cheap screen before _stroke_ends: whether an outer contour (with the contours of
    the holes it encloses: a ring's inside is no ink) can be a thin stroke's piece:
    BRIDGE_MIN_SKELETON_PX or more long, and its mean width (twice its ink area over its
    perimeter, px) at most twice a thin pen's."""
    _, _, w, h = cv2.boundingRect(contour)
    return max(w, h) >= BRIDGE_MIN_SKELETON_PX and _mean_width(contour, holes) <= 2.0 * (2 * BRIDGE_MAX_HALF_WIDTH_PX + 1)


def _mean_width(contour: np.ndarray, holes: Sequence[np.ndarray] = ()) -> float:
    """The mean width (px) of the ink inside an outer contour, less its holes: twice its
    area over its perimeter."""
    area = cv2.contourArea(contour) - sum(cv2.contourArea(c) for c in holes)
    perimeter = cv2.arcLength(contour, True) + sum(cv2.arcLength(c, True) for c in holes)
    return 2.0 * area / max(perimeter, 1.0)


def _may_join(a: _StrokeEnd, b: _StrokeEnd) -> bool:
    """Whether two stroke ends face each other across a gap (see bridge_gaps): the longer the
    gap, the straighter at each other they must point; and they point apart."""
    d = float(np.linalg.norm(b.xy - a.xy))
    if d > BRIDGE_MAX_GAP_PX or float(np.dot(a.direction, b.direction)) > BRIDGE_MAX_COS:
        return False
    cos_min = (BRIDGE_TOUCH_COS if d <= BRIDGE_TOUCH_GAP_PX else BRIDGE_SHORT_COS if d <= BRIDGE_SHORT_GAP_PX
               else BRIDGE_LONG_COS)
    ab = _unit(b.xy - a.xy)
    return float(np.dot(a.direction, ab)) >= cos_min and float(np.dot(b.direction, -ab)) >= cos_min


def _hugs(mask: np.ndarray, others: np.ndarray | None, box: np.ndarray) -> bool:
    """Whether the ink of mask in box (x, y, w, h) lies mostly along other colours' ink."""
    if others is None:
        return False
    x, y, w, h = (int(v) for v in box)
    r = FRINGE_REACH_PX
    x0, y0 = max(0, x - r), max(0, y - r)
    near = others[y0:y + h + r, x0:x + w + r]
    return cv2.countNonZero(near) > 0 and _lies_beside(mask[y0:y + h + r, x0:x + w + r], near, FRINGE_MIN_FRACTION)


def _stroke_ends(mask: np.ndarray, contours: Sequence[np.ndarray], boxes: np.ndarray, pieces: list[int],
                 pens: list[float]) -> list[_StrokeEnd]:
    """The free ends of the given components of mask (indices into their outer contours and
    boxes x, y, w, h); none for one that is too short or whose pen is wider than its pens
    entry (half-width, px)."""
    crops: list[tuple[int, np.ndarray, np.ndarray]] = []
    for k, max_hw in zip(pieces, pens):
        comp = _contour_crop(mask, contours[k], boxes[k], 2)
        dt = cv2.distanceTransform(comp, cv2.DIST_L2, 3)
        if float(dt.max()) <= 2 * max_hw + 1 or stroke_half_width(comp, dt) <= max_hw:
            crops.append((k, comp, dt))
    out: list[_StrokeEnd] = []
    for (k, _, dt), skel in zip(crops, thin_all([comp for _, comp, _ in crops])):
        ys, xs = np.nonzero(skel)
        if len(xs) < BRIDGE_MIN_SKELETON_PX:
            continue
        pts = np.stack([xs + 0.5, ys + 0.5], axis=1)
        flat = skel.ravel()
        deg = _POPCOUNT[_codes(flat, np.flatnonzero(flat), _offsets(skel.shape[1]))]
        origin = boxes[k][:2] - 2.0
        for end in pts[deg == 1]:
            if dt[int(end[1]), int(end[0])] >= BRIDGE_DOT_MIN_DT_PX:
                continue  # in a tail dot or a filled head: the stroke ends there
            near = pts[np.hypot(*(pts - end).T) <= BRIDGE_DIRECTION_REACH_PX]
            out.append(_StrokeEnd(end + origin, _unit(end - near.mean(axis=0)), k))
    return out


# A pen of 2-4 px is mostly blend: its pixels lie between the ink's colour and the
# background's, and over wood a green pen's blend reads yellow, outside its hue family, so
# the mask keeps dashes. From such thin ink the mask grows, UNMIX_REACH_PX a step, through
# pixels that unmix as ink against their local background (the median of eight pixels
# UNMIX_SAMPLE_PX around, one per compass direction: the pen crosses at most two of them):
# at least UNMIX_MIN_ALPHA of the way from the background to a reference colour of the
# ink (over a third covered: the centre of a 2 px pen over wood unmixes at 0.37-0.6, and the
# stroke grown is still little wider than the pen), and within UNMIX_MAX_RESIDUAL (8-bit
# RGB) of that line. Over seeds 0-121, 0.38 read 11 more sketches and lost 3 against 0.45;
# 0.41 and 0.34 did less well (6 and 11 more, 3 and 5 lost).
# Wider pens break so too where their blend leaves the family (a 4-7 px pink pen over orange
# wood reads orange along its edges and in its gaps): their pieces longer than a digit (an
# arm's digit, blurred thick, would grow into the stroke beside it) seed the growth as well.
UNMIX_THIN_MEAN_WIDTH_PX = 4.0  # pieces whose mean width (px) is at most this are a thin pen's ...
UNMIX_MAX_MEAN_WIDTH_PX = 8.0  # ... and up to this, a wider pen's when longer than a digit ...
UNMIX_MIN_DASH_PX = 3  # ... at least this long (px; 3 rather than 4 read one more sketch over seeds 0-121, lost none)
UNMIX_MAX_DASH_WIDTH_PX = 3.5  # ... enclosing at most this many px² per px of length (a thin pen's) ...
UNMIX_WIDE_DASH_WIDTH_PX = 7.5  # ... or this many (a wider pen's) are its dashes
UNMIX_RIM_PX = 2  # ... and their growth kept only where it reaches out further than this (px) from the ink
# (JPEG smears a 2-3 px pen's blend: 3.5 rather than 2.5 read 8 more sketches over seeds 0-121, lost 1)
UNMIX_REACH_PX = 2
UNMIX_STEPS = 12
UNMIX_SAMPLE_PX = 7
UNMIX_MIN_ALPHA = 0.38
UNMIX_MAX_ALPHA = 1.3
UNMIX_MAX_RESIDUAL = 28.0
UNMIX_MIN_CONTRAST = 80.0  # the ink and its background at least this far apart (8-bit RGB)
UNMIX_OTHERS_CLEAR_PX = 6  # ink grows no nearer than this to other colours' ink (JPEG rings it with its complement)


def _ring_offsets(r: int) -> np.ndarray:
    """(dy, dx) of eight pixels about r px from a centre, one per compass direction."""
    d = int(round(r / math.sqrt(2.0)))
    return np.array([(-r, 0), (r, 0), (0, -r), (0, r), (-d, -d), (-d, d), (d, -d), (d, d)])


_UNMIX_SAMPLES = _ring_offsets(UNMIX_SAMPLE_PX)
_UNMIX_STEP = np.array([(dy, dx) for dy in range(-UNMIX_REACH_PX, UNMIX_REACH_PX + 1)
                        for dx in range(-UNMIX_REACH_PX, UNMIX_REACH_PX + 1) if dy or dx])


# Batcher's odd-even merge sort of eight values: 19 compare-exchanges
_SORT8 = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (1, 2), (5, 6),
          (0, 4), (3, 7), (1, 5), (2, 6), (1, 4), (3, 6), (2, 4), (3, 5), (3, 4))


def _median8(samples: np.ndarray) -> np.ndarray:
    """The elementwise median (float32) of eight arrays stacked on the first axis: a sorting
    network of minima and maxima, many times faster than np.median over so short an axis."""
    x = list(samples)
    for i, j in _SORT8:
        x[i], x[j] = np.minimum(x[i], x[j]), np.maximum(x[i], x[j])
    return (x[3].astype(np.float32) + x[4]) * np.float32(0.5)


def _background_around(rgb: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """The local background (N x 3, float32) behind each pixel (ys, xs) of an image: the
    median of eight pixels UNMIX_SAMPLE_PX around it (a pen crosses at most two of them),
    clipped to the image."""
    h, w = rgb.shape[:2]
    return _median8(rgb[np.clip(ys + _UNMIX_SAMPLES[:, :1], 0, h - 1), np.clip(xs + _UNMIX_SAMPLES[:, 1:], 0, w - 1)])


def _unmix(pix: np.ndarray, bg: np.ndarray, entry: PaletteEntry) -> np.ndarray:
    """Which of the pixels (N x 3, 8-bit RGB as floats) are ink blended with the background
    behind each (N x 3): along the line from it to one of the entry's reference colours, at
    least UNMIX_MIN_ALPHA of the way and within UNMIX_MAX_RESIDUAL of the line."""
    return _ink_share(pix, bg, entry) >= UNMIX_MIN_ALPHA


def _ink_share(pix: np.ndarray, bg: np.ndarray, entry: PaletteEntry) -> np.ndarray:
    """How far (N,) each pixel (N x 3, 8-bit RGB as floats) lies from the background behind
    it (N x 3) towards the nearest-fitting of the entry's reference colours: the largest
    share (up to UNMIX_MAX_ALPHA) of the way along a line from background to reference that
    the pixel lies within UNMIX_MAX_RESIDUAL of, -1 where it lies near none (or the
    background is within UNMIX_MIN_CONTRAST of the ink)."""
    d = pix - bg
    best = np.full(len(pix), -1.0, np.float32)
    for ref in entry.references:
        to_ink = np.float32(ref) - bg
        n2 = np.einsum("ij,ij->i", to_ink, to_ink)
        alpha = np.einsum("ij,ij->i", d, to_ink) / np.maximum(n2, 1.0)
        r = d - alpha[:, None] * to_ink
        fits = ((n2 >= UNMIX_MIN_CONTRAST ** 2) & (alpha <= UNMIX_MAX_ALPHA)
                & (np.einsum("ij,ij->i", r, r) <= UNMIX_MAX_RESIDUAL ** 2))
        best = np.where(fits & (alpha > best), alpha, best)
    return best


def _dash_like(contour: np.ndarray, digit_px: float, wide: bool) -> bool:
    """Whether an outer contour can be a piece of a pen's broken stroke: at least
    UNMIX_MIN_DASH_PX long, no wider on average than UNMIX_THIN_MEAN_WIDTH_PX (wide: wider
    than that, up to UNMIX_MAX_MEAN_WIDTH_PX, and longer than a digit's digit_px), and
    line-like (its enclosed area at most UNMIX_MAX_DASH_WIDTH_PX times its length: a speck
    of texture is as wide as long)."""
    _, _, w, h = cv2.boundingRect(contour)
    length = max(w, h)
    if length < UNMIX_MIN_DASH_PX:
        return False
    width, area = _mean_width(contour), cv2.contourArea(contour)
    if wide:
        return (UNMIX_THIN_MEAN_WIDTH_PX < width <= UNMIX_MAX_MEAN_WIDTH_PX and length > digit_px
                and area <= UNMIX_WIDE_DASH_WIDTH_PX * length)
    return width <= UNMIX_THIN_MEAN_WIDTH_PX and area <= UNMIX_MAX_DASH_WIDTH_PX * length


def dash_pieces(found: tuple, digit_px: float = KeypointConfig.digit_max_size_px, wide: bool = False) -> list[np.ndarray]:
    """The outer contours, among a mask's (cv2.findContours with RETR_CCOMP), of the pieces
    that look like a pen's dashes (see _dash_like; digit_px: the largest digit's size)."""
    return [c for c in outer_contours(found) if len(c) >= 3 and _dash_like(c, digit_px, wide)]


def unmix_thin_ink(mask: np.ndarray, rgb: np.ndarray, entry: PaletteEntry, others: np.ndarray | None,
                   pieces: list[np.ndarray] | None = None, gaps_only: bool = False) -> np.ndarray:
    """The mask with thin strokes' blended pixels added (a new array), or mask itself.

    The ink grows from the thin pieces (outer contours of pieces of the mask; by default its
    own dash_pieces), UNMIX_REACH_PX a step for up to UNMIX_STEPS steps, through pixels that
    unmix as ink (see _unmix), and no nearer than UNMIX_OTHERS_CLEAR_PX to the other colours'
    ink (others), whose blended and JPEG-ringed edges are no ink of this colour. gaps_only:
    only the growth that reaches out into a gap is kept (see _gap_growth)."""
    thin = dash_pieces(cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)) if pieces is None else pieces
    if not thin:
        return mask
    h, w = mask.shape
    boxes = np.array([cv2.boundingRect(c) for c in thin])
    pad = UNMIX_REACH_PX * UNMIX_STEPS + 1
    x0, y0 = (int(v) for v in np.maximum(boxes[:, :2].min(axis=0) - pad, 0))
    x1 = min(int((boxes[:, 0] + boxes[:, 2]).max()) + pad, w)
    y1 = min(int((boxes[:, 1] + boxes[:, 3]).max()) + pad, h)
    inked = mask[y0:y1, x0:x1]
    seeds = np.zeros(inked.shape, np.uint8)
    cv2.drawContours(seeds, thin, -1, 1, -1, offset=(-x0, -y0))
    seeds &= inked
    tested = inked.copy()
    if others is not None:
        cv2.bitwise_or(tested, cv2.dilate(others[y0:y1, x0:x1], np.ones((2 * UNMIX_OTHERS_CLEAR_PX + 1,) * 2, np.uint8)), dst=tested)
    ch, cw = inked.shape
    stamp = np.empty((ch, cw), np.int64)
    ys, xs = np.nonzero(seeds)
    added: list[np.ndarray] = []
    for _ in range(UNMIX_STEPS):
        ny, nx = (ys[:, None] + _UNMIX_STEP[:, 0]).ravel(), (xs[:, None] + _UNMIX_STEP[:, 1]).ravel()
        inside = (ny >= 0) & (ny < ch) & (nx >= 0) & (nx < cw)
        flat = ny[inside] * cw + nx[inside]
        flat = flat[tested.ravel()[flat] == 0]
        if not len(flat):
            break
        order = np.arange(len(flat))
        stamp.ravel()[flat] = order
        flat = flat[stamp.ravel()[flat] == order]  # each pixel once (the last write of it wins)
        tested.ravel()[flat] = 1
        ys, xs = flat // cw + y0, flat % cw + x0
        ink = _unmix(rgb[ys, xs].astype(np.float32), _background_around(rgb, ys, xs), entry)
        if not ink.any():
            break
        added.append(flat[ink])
        ys, xs = ys[ink] - y0, xs[ink] - x0
    if not added:
        return mask
    flat = np.concatenate(added)
    if gaps_only:
        flat = _gap_growth(inked, flat)
        if not len(flat):
            return mask
    out = mask.copy()
    out[flat // cw + y0, flat % cw + x0] = 1
    return out


def _gap_growth(inked: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Of the pixels grown onto a crop of the mask (flat indices into it), those of the
    runs of growth that reach out more than UNMIX_RIM_PX from the ink: into a gap of the
    stroke, not along its blended edge."""
    grown = np.zeros_like(inked)
    grown.ravel()[flat] = 1
    k = 2 * UNMIX_RIM_PX + 1
    far = grown & (1 - cv2.dilate(inked, np.ones((k, k), np.uint8)))
    n, runs = cv2.connectedComponents(grown, connectivity=8)
    keep = np.zeros(n, bool)
    keep[runs[far > 0]] = True
    keep[0] = False
    return flat[keep[runs.ravel()[flat]]]


def _parse_boxed(comp: np.ndarray, box: tuple[int, int, int, int], config: KeypointConfig, rgb: np.ndarray | None,
                 others: np.ndarray | None, entry: PaletteEntry, mask: np.ndarray) -> _Parts:
    """parse_component for a component crop (with a 3 px zero border) of the box (x, y, w, h,
    image px) of the colour's mask, with the frame (rgb) and the other colours' ink (others:
    their mask) cut out around it the same way, where they are given; in a frame, leftover
    arcs of circles that blending broke are closed (_close_broken_circles)."""
    x, y, w, h = box
    crop = None if rgb is None else cv2.copyMakeBorder(rgb[y:y + h, x:x + w], 3, 3, 3, 3, cv2.BORDER_REPLICATE)
    near = None if others is None else cv2.copyMakeBorder(others[y:y + h, x:x + w], 3, 3, 3, 3, cv2.BORDER_CONSTANT, value=0)
    parts = parse_component(comp, np.array([x - 3.0, y - 3.0]), config, crop, near, entry)
    if rgb is not None and parts.leftovers:
        _close_broken_circles(parts, rgb, mask, config)
    return parts


def _parse_colour(mask: np.ndarray, entry: PaletteEntry, config: KeypointConfig,
                  rgb: np.ndarray | None = None, others: np.ndarray | None = None
                  ) -> tuple[list[Symbol], list[KeypointWarning]]:
    """Symbols of one colour's ink mask. For a camera frame, rgb is the frame and others the
    union of the other colours' masks (to drop colour fringes along their strokes)."""
    arrows: list[tuple[Arrow, np.ndarray]] = []
    circles: list[Circle] = []
    small: list[tuple[Region, np.ndarray]] = []
    warnings: list[KeypointWarning] = []
    found = None  # the mask's contours, while they are known (see ink_components)
    pens: dict[int, float] = {}  # per arrow (by id), its component's pen half-width (raster input)
    cues: dict[int, np.ndarray] = {}  # per arrow (by id) and circle (by index), ink_check's cues (raster input)
    if rgb is not None:
        found = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        bridged = bridge_gaps(mask, others, config.digit_max_size_px, found)
        grown = unmix_thin_ink(bridged, rgb, entry, others, dash_pieces(found, config.digit_max_size_px))
        wide = dash_pieces(found, config.digit_max_size_px, wide=True)
        if wide:
            grown = unmix_thin_ink(grown, rgb, entry, others, wide, gaps_only=True)
        if grown is not bridged:  # unmixing may leave gaps that bridging can cross now
            grown = bridge_gaps(grown, others, config.digit_max_size_px)
        if grown is not mask:
            mask, found = grown, None
    parsed: list[_Parts] = []
    for x, y, w, h, comp in ink_components(mask, config.min_ink_area_px, found=found):
        region = Region(x, y, x + w, y + h)
        if max(w, h) <= config.digit_max_size_px:
            small.append((region, comp))
            continue
        parts = _parse_boxed(comp, (x, y, w, h), config, rgb, others, entry, mask)
        parsed.append(parts)
        small += [(_mark_region(mark, x - 3, y - 3), mark) for mark in parts.marks]
    if rgb is not None:
        mask = _heads_across_gaps(parsed, small, mask, rgb, others, entry, config)
        parsed += _circles_from_arcs(parsed, rgb, mask, config)
        _join_broken_shafts(parsed, config)
    for parts in parsed:
        if parts.cues is not None:
            cues.update(_symbol_cues(parts, len(circles)))
        arrows += parts.arrows
        if rgb is not None:
            pens.update({id(a): parts.half_width for a, _ in parts.arrows})
        circles += parts.circles
        warnings += parts.warnings
        warnings += _headless_warnings(parts, entry, config)
    digits = {id(a) for a, path in arrows if _fits_a_digit(path, a)}
    small += [_traced_mark(path, a, pens.get(id(a), 1.0)) for a, path in arrows if id(a) in digits]
    arrows = [(a, path) for a, path in arrows if id(a) not in digits]
    symbols = _attach_rotations(arrows, circles)
    rings = [ring for parts in parsed for ring in parts.rings]
    if rings:
        symbols = _rings_turned(symbols, arrows, rings)
    if pens:
        # a free arrow (not a circle's rotation) shorter than an arrowhead of its pen is the
        # corner of a same-hue object (a block's face), not a drawn arrow: heads are about
        # max(14, 8.4 half-widths) long, and a hand's shaft is longer still
        length = {id(a): _drawn_length(path, mask, pens[id(a)]) for a, path in arrows}
        symbols = [sym for sym in symbols
                   if not isinstance(sym, Arrow) or length[id(sym)] >= _head_length(pens[id(sym)])]
    if cues:
        keys = [id(sym) if isinstance(sym, Arrow) else k for k, sym in enumerate(symbols)]  # circles come first
        symbols = [sym for sym, key in zip(symbols, keys) if key not in cues or ink_check.is_ink(cues[key])]
    pen = 2.0 * max((parts.half_width for parts in parsed if parts.arrows or parts.circles), default=1.0)
    arm = _arm_digit(small, symbols, pen)
    if arm is not None:
        symbols = [_with_arm(s, arm) for s in symbols]
    return symbols, warnings


def _mark_region(mark: np.ndarray, x: int, y: int) -> Region:
    """The box (image px) of a mark's ink, the mark a crop whose origin is at (x, y)."""
    bx, by, bw, bh = cv2.boundingRect(mark)
    return Region(x + bx, y + by, x + bx + bw, y + by + bh)


def _traced_mark(path: np.ndarray, arrow: Arrow, hw: float) -> tuple[Region, np.ndarray]:
    """A digit read as an arrow (see _fits_a_digit) as a mark: its box (image px) and its
    stroke drawn again along the path to the tip at the pen's half-width hw, in a crop with
    a 3 px zero border. Its component held other ink (a same-hue object it touches), which
    the path leaves out."""
    pts = np.vstack([path, arrow.head])
    r = int(math.ceil(hw))
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - r
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + r
    mark = np.zeros((y1 - y0 + 7, x1 - x0 + 7), np.uint8)
    line = np.round(pts - [x0 - 3, y0 - 3]).astype(np.int32)
    cv2.polylines(mark, [line], False, 1, thickness=max(1, 2 * r - 1))
    return _mark_region(mark, x0 - 3, y0 - 3), mark


DIGIT_ARROW_MAX_PX = 30.0  # an arrow whose box's diagonal is at most this (px) is the size of a written digit


def _fits_a_digit(path: np.ndarray, arrow: Arrow) -> bool:
    """Whether an arrow (its shaft's points path, image px) is no larger than a digit
    (DIGIT_ARROW_MAX_PX): then it is an arm's "1" or "2" read as an arrow, where a same-hue
    object or a stroke it touches made its component larger than a digit (ink that small on
    its own is a digit: see _parse_colour's small marks). A drawn arrow is longer: an
    arrowhead and a shaft, 50 px and more in the benchmark, and a diagonal arrow read
    short (its tail cut off) still spans 33 px and more."""
    return float(np.hypot(*np.ptp(np.vstack([path, arrow.head]), axis=0))) <= DIGIT_ARROW_MAX_PX


TIP_INK_REACH_HALF_WIDTHS = 2.0  # the ink beyond an arrow's tip counted in its drawn length, in pen half-widths


def _drawn_length(path: np.ndarray, mask: np.ndarray, hw: float) -> float:
    """The length (px) of the ink an arrow covers: its path (tail to tip, image px) and the
    ink of the colour's mask straight on beyond the tip, up to TIP_INK_REACH_HALF_WIDTHS
    half-widths hw. An open V's tip is read at its skeleton's corner, about half a pen
    inside the ink; a filled head's tip is its triangle's corner."""
    along = _polyline_length(path)
    reach = TIP_INK_REACH_HALF_WIDTHS * hw
    way = -_direction_at(path[::-1], 0.0, max(3.0, reach))
    return along + march_to_edge(mask, path[-1], way, reach)


# A thin circle drawn across a background whose blend with the ink leaves the ink's hue
# family (green over orange reads yellow) keeps only an arc in the mask. An arc that sweeps
# BROKEN_CIRCLE_MIN_DEG or more is still a circle when the frame shows the ink along most
# (BROKEN_CIRCLE_MIN_INK) of the rest of its fitted ellipse: there the pixels on the curve are
# clearly nearer the ink's colour (by BROKEN_CIRCLE_MARGIN in RGB) than those just inside and
# outside it.
BROKEN_CIRCLE_MIN_DEG = 200.0
BROKEN_CIRCLE_MIN_INK = 0.8
BROKEN_CIRCLE_MARGIN = 40.0


def _close_broken_circles(parts: _Parts, rgb: np.ndarray, mask: np.ndarray, config: KeypointConfig) -> None:
    """Leftover strokes of a component (image pixels) that are arcs of a circle broken by
    blending (see BROKEN_CIRCLE_MIN_DEG) become circles of parts."""
    keep = []
    for pts in parts.leftovers:
        circle = _broken_circle(pts, rgb, mask, parts.half_width, config)
        if circle is None:
            keep.append(pts)
        else:
            parts.circles.append(circle)
    parts.leftovers = keep


def _broken_circle(pts: np.ndarray, rgb: np.ndarray, mask: np.ndarray, hw: float, config: KeypointConfig) -> Circle | None:
    """The circle a leftover stroke (image pixels, half-width hw) is an arc of, when the frame
    (rgb, this colour's mask) shows the ink along the rest of its fitted ellipse; else None."""
    if len(pts) < 8 or not _could_be_arc(pts):
        return None
    fit = fit_ellipse(pts)
    if (fit is None or fit.residual > 0.13 or fit.radius < _ring_max(hw)
            or not BROKEN_CIRCLE_MIN_DEG <= fit.coverage_deg < config.min_circle_coverage_deg):
        return None
    (cx, cy), (d1, d2), ang = fit.center, fit.axes, fit.angle_deg
    t = math.radians(ang)
    n = max(24, int(math.pi * (d1 + d2) / 2 / 2.0))  # a sample every ~2 px of rim
    th = np.linspace(0, 2 * math.pi, n, endpoint=False)
    u, v = d1 / 2 * np.cos(th), d2 / 2 * np.sin(th)
    rim = np.stack([cx + u * math.cos(t) - v * math.sin(t), cy + u * math.sin(t) + v * math.cos(t)], axis=1)
    normal = np.stack([np.cos(th) / d1 * math.cos(t) - np.sin(th) / d2 * math.sin(t),
                       np.cos(th) / d1 * math.sin(t) + np.sin(th) / d2 * math.cos(t)], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    d = np.min(np.linalg.norm(rim[:, None, :] - pts[None, ::2, :], axis=2), axis=1)
    gap = d > hw + 2.0  # rim samples away from the drawn arc
    if not gap.any():
        return None
    h, w = mask.shape

    def at(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # the frame's colours and the mask at points
        xi = np.clip(p[:, 0].astype(int), 0, w - 1)
        yi = np.clip(p[:, 1].astype(int), 0, h - 1)
        return rgb[yi, xi].astype(np.float32), mask[yi, xi]

    on_arc = rim[~gap]
    ink = np.median(at(on_arc)[0], axis=0)
    g_rim, g_n = rim[gap], normal[gap]
    on = np.min([np.linalg.norm(at(g_rim + g_n * k)[0] - ink, axis=1) for k in (-2, -1, 0, 1, 2)], axis=0)
    off = np.min([np.linalg.norm(at(g_rim + g_n * k * (hw + 5.0))[0] - ink, axis=1) for k in (-1, 1)], axis=0)
    inked = (at(g_rim)[1] > 0) | (on + BROKEN_CIRCLE_MARGIN < off)
    if np.mean(inked) < BROKEN_CIRCLE_MIN_INK:
        return None
    return Circle((float(fit.center[0]), float(fit.center[1])), fit.radius,
                  confidence=float(np.clip(1.0 - fit.residual / 0.25, 0.0, 1.0) * fit.coverage_deg / 360.0))


def _circles_from_arcs(parsed: list[_Parts], rgb: np.ndarray, mask: np.ndarray, config: KeypointConfig) -> list[_Parts]:
    """Circles drawn so thin that blending broke them into arcs too far apart to bridge:
    leftover strokes of a colour's components (image pixels) longer than a digit, longest
    first, each gathering the others that lie on one ellipse with it (within ARC_MAX_RESIDUAL,
    its sweep growing), become a circle when together they sweep a circle's angle, or an
    arc's (BROKEN_CIRCLE_MIN_DEG) with the frame showing the ink along the rest of the rim
    (see _broken_circle). The arcs are taken from the leftovers; one part per circle is returned."""
    pieces = [(k, pts) for k, parts in enumerate(parsed) for pts in parts.leftovers
              if _polyline_length(pts) > config.digit_max_size_px]
    if len(pieces) < 2:
        return []
    pieces.sort(key=lambda piece: -len(piece[1]))
    taken: set[int] = set()
    out = []
    for i, (_, first) in enumerate(pieces):
        if i in taken:
            continue
        group, fit = [i], fit_ellipse(first)
        for j, (_, pts) in enumerate(pieces):
            if j in taken or j in group or fit is None:
                continue
            both = fit_ellipse(np.concatenate([pieces[g][1] for g in group] + [pts]))
            if both is not None and both.residual <= ARC_MAX_RESIDUAL and both.coverage_deg > fit.coverage_deg:
                group, fit = group + [j], both
        if len(group) < 2:
            continue
        hw = max(parsed[pieces[g][0]].half_width for g in group)
        pts = np.concatenate([pieces[g][1] for g in group])
        dashes = _dashes_on(fit, [d for parts in parsed for d in parts.leftovers
                                  if _polyline_length(d) <= config.digit_max_size_px], hw)
        if dashes:
            more = fit_ellipse(np.concatenate([pts] + dashes))
            if more is not None and more.residual <= ARC_MAX_RESIDUAL and more.coverage_deg > fit.coverage_deg:
                fit, pts = more, np.concatenate([pts] + dashes)
            else:
                dashes = []
        if fit.radius < _ring_max(hw):
            continue
        if fit.coverage_deg >= config.min_circle_coverage_deg:
            circle = Circle((float(fit.center[0]), float(fit.center[1])), fit.radius, confidence=_circle_confidence(fit))
        else:
            circle = _broken_circle(pts, rgb, mask, hw, config)
        if circle is None:
            continue
        taken |= set(group)
        claimed = {id(pieces[g][1]) for g in group} | {id(d) for d in dashes}
        for parts in parsed:
            parts.leftovers = [p for p in parts.leftovers if id(p) not in claimed]
        out.append(_Parts(circles=[circle], half_width=hw))
    return out


def _dashes_on(fit: EllipseFit, dashes: list[np.ndarray], hw: float) -> list[np.ndarray]:
    """Of a colour's leftover strokes no longer than a digit (dashes: image px), those lying
    on the ellipse fitted to a broken circle's arcs: every point within the pen's half-width
    hw + 2 px of it."""
    return [d for d in dashes if np.all(np.abs(np.hypot(*fit.unit_coords(d)) - 1.0) * fit.radius <= hw + 2.0)]


# arcs of one drawn circle fit an ellipse together closely (0.01-0.03); a same-hue object's
# rim pieces, each straight or bent at a corner, fit one only loosely (0.07 and up)
ARC_MAX_RESIDUAL = 0.05


def _could_be_arc(pts: np.ndarray) -> bool:
    """Cheap test before an ellipse fit: a stroke sweeping BROKEN_CIRCLE_MIN_DEG or more
    around a centre is long for the distance between its ends."""
    arc = _polyline_length(pts)
    return arc >= 1.2 * float(np.hypot(*(pts[0] - pts[-1])))


# A shaft crossing a background that blends it out of its hue family (wood, grey, a
# same-hue object) breaks into pieces too far apart, or drawn too wide, to bridge
# (bridge_gaps); the piece at the head reads as the arrow, the rest as headless strokes.
# A leftover stroke whose end lies behind an arrow's tail (within JOIN_MAX_GAP_PX, off the
# shaft's backward direction by at most JOIN_MAX_GAP_DEG, or by at most
# JOIN_MAX_SIDE_HALF_WIDTHS pen half-widths + 1 px aside from its line: across a 9 px gap,
# 5 px aside is 33 degrees, Geometric 57/36) and that runs on that way (within
# JOIN_MAX_TURN_DEG) is the rest of the shaft: the arrow's tail moves to its far end.
JOIN_MAX_GAP_PX = 50.0
JOIN_MAX_GAP_DEG = 30.0
JOIN_MAX_SIDE_HALF_WIDTHS = 3.0
JOIN_MAX_TURN_DEG = 35.0
JOIN_MIN_PIECE_PX = 10.0  # shorter pieces give no direction to check


def _join_broken_shafts(parsed: list[_Parts], config: KeypointConfig) -> None:
    """Extend arrows over the leftover pieces of their broken shafts (see JOIN_MAX_GAP_PX),
    piece by piece, nearest gap first; the pieces are taken from the leftovers."""
    while True:
        best = None
        for parts in parsed:
            for k, (arrow, path) in enumerate(parts.arrows):
                for owner in parsed:
                    for j, pts in enumerate(owner.leftovers):
                        gap = _shaft_gap(path, pts, parts.half_width, owner is parts)
                        if gap is not None and (best is None or gap[0] < best[0]):
                            best = (gap[0], parts, k, owner, j, gap[1])
        if best is None:
            return
        _, parts, k, owner, j, piece = best
        arrow, path = parts.arrows[k]
        path = np.concatenate([piece, path])
        parts.arrows[k] = (Arrow(tuple(piece[0]), _resample_waypoints(path, config.waypoint_spacing_px), arrow.head,
                                 arrow.arm, arrow.confidence), path)
        del owner.leftovers[j]


def _shaft_gap(path: np.ndarray, pts: np.ndarray, hw: float, own: bool) -> tuple[float, np.ndarray] | None:
    """(gap px, the piece ordered far end first) when the stroke pts continues the arrow
    whose shaft is path (tail first) behind its tail, else None. A piece of the arrow's own
    component (own) that meets the tail is a way on that tracing the shaft refused (the
    tail ended at a fork): it must lie clear of the tail, across a gap."""
    if _polyline_length(pts) < JOIN_MIN_PIECE_PX:
        return None
    reach = max(3, int(4 * hw))  # skeleton points, about a pixel apart
    back = _unit(path[0] - path[min(len(path) - 1, reach)])
    for piece in (pts[::-1], pts):  # either end may be the near one: try each last
        end, on = piece[-1], piece[max(0, len(piece) - 1 - reach)]
        gap = end - path[0]
        d = float(np.linalg.norm(gap))
        if d > JOIN_MAX_GAP_PX or (own and d <= 2 * hw + 2):
            continue
        along = float(np.dot(gap, back))
        beside = math.sqrt(max(d * d - along * along, 0.0))  # how far the end lies off the shaft's line
        if (d > 2 * hw + 2 and along < d * math.cos(math.radians(JOIN_MAX_GAP_DEG))
                and not (along > 0 and beside <= JOIN_MAX_SIDE_HALF_WIDTHS * hw + 1.0)):
            continue
        if float(np.dot(_unit(on - end), back)) < math.cos(math.radians(JOIN_MAX_TURN_DEG)):
            continue
        return d, piece
    return None


# A thin pen's stroke over a busy background may fade out of its colour's mask for a long
# stretch just short of its head, which is left a digit-sized piece of its own: a headless
# shaft then points at a small piece across a gap that is still faintly inked.
HEAD_GAP_MAX_PX = 80.0  # a shaft's head lies at most this far (px) past its end ...
HEAD_GAP_MAX_DEG = 25.0  # ... its centre within this angle of the way the shaft's end points ...
HEAD_GAP_MIN_INKED = 0.6  # ... across a gap this share of whose length (px) is faint ink:
HEAD_GAP_MIN_SHARE = 0.15  # a pixel within HEAD_GAP_SIDE_PX of the line this far from its background to the ink
HEAD_GAP_SIDE_PX = 2
HEAD_GAP_DIRECTION_PX = 10.0  # a shaft's end points the way its last this many px (of skeleton) go


def _heads_across_gaps(parsed: list[_Parts], small: list[tuple[Region, np.ndarray]], mask: np.ndarray,
                       rgb: np.ndarray, others: np.ndarray | None, entry: PaletteEntry,
                       config: KeypointConfig) -> np.ndarray:
    """Join each headless shaft (a leftover long enough for _headless_warnings) to the small
    piece of ink (in small: region, crop with a 3 px border) its end points at across a
    faintly inked gap (see HEAD_GAP_MAX_PX), when the component parsed again with the join
    drawn in gives one more arrow, headed in that piece, and all it gave before. The parts
    (in parsed) and the piece (in small) are replaced in place; returns the mask with the
    joins drawn in (mask itself when there are none)."""
    for k, parts in enumerate(parsed):
        found = _head_join(parts, small, mask, rgb, others, entry, config)
        if found is not None:
            parsed[k], mask, j = found
            del small[j]
    return mask


def _head_join(parts: _Parts, small: list[tuple[Region, np.ndarray]], mask: np.ndarray, rgb: np.ndarray,
               others: np.ndarray | None, entry: PaletteEntry, config: KeypointConfig
               ) -> tuple[_Parts, np.ndarray, int] | None:
    """For the first of a component's headless shafts (either end) that a join to a head
    piece reads (see _heads_across_gaps): the component parsed again, the mask with the join
    drawn in, and the piece's index in small; else None."""
    shaft = _headless_min_length(parts, config)
    for pts in [p for p in parts.leftovers if _polyline_length(p) >= shaft]:
        for piece in (pts, pts[::-1]):
            for j, target in _head_pieces(piece, small, mask, rgb, others, entry):
                joined = mask.copy()
                _draw_bridge(joined, piece[-1], target)
                again = _parse_joined(joined, piece[-1], rgb, others, entry, config)
                if again is not None and _gains_headed_arrow(parts, again, small[j][0], others):
                    return again, joined, j
    return None


def _head_pieces(pts: np.ndarray, small: list[tuple[Region, np.ndarray]], mask: np.ndarray, rgb: np.ndarray,
                 others: np.ndarray | None, entry: PaletteEntry) -> list[tuple[int, np.ndarray]]:
    """(index into small, the point, image px, a join from pts' last point reaches) of each
    small piece of mask that the stroke pts (skeleton, image px) points at across a faintly
    inked gap past its last point, nearest first; none that lies along the other colours'
    ink (others; see _hugs): the JPEG fringe of another colour's stroke."""
    end = pts[-1]
    forward = -_direction_at(pts[::-1], 0.0, HEAD_GAP_DIRECTION_PX)
    found = []
    for j, (region, crop) in enumerate(small):
        ys, xs = np.nonzero(crop)
        ink = np.stack([xs + region.x0 - 2.5, ys + region.y0 - 2.5], axis=1)  # pixel centres (the crop has a 3 px border)
        d = np.hypot(*(ink - end).T)
        if float(d.min()) > HEAD_GAP_MAX_PX or float(np.dot(_unit(ink.mean(axis=0) - end), forward)) < math.cos(
                math.radians(HEAD_GAP_MAX_DEG)):
            continue
        if _hugs(mask, others, np.array([region.x0, region.y0, region.x1 - region.x0, region.y1 - region.y0])):
            continue
        target = _first_on_ray(ink, end, ink.mean(axis=0))
        gap = float(np.linalg.norm(target - end))
        if _faintly_inked(rgb, mask, end, target, entry):
            found.append((gap, j, target))
    return [(j, target) for _, j, target in sorted(found, key=lambda f: f[0])]


def _first_on_ray(ink: np.ndarray, start: np.ndarray, through: np.ndarray) -> np.ndarray:
    """The first of the points ink (N, 2) that lies within a pixel and a half of the ray
    from start through the point through (where a join from start aimed at a piece's centre
    meets its ink: a V's apex, or the stub of shaft before it; a filled head's base), or
    the ink nearest through where the ray passes them all by."""
    u = _unit(through - start)
    along = (ink - start) @ u
    on = (np.abs((ink - start) @ np.array([-u[1], u[0]])) <= 1.5) & (along > 0)
    if on.any():
        return ink[on][int(np.argmin(along[on]))]
    return ink[int(np.argmin(np.hypot(*(ink - through).T)))]


def _faintly_inked(rgb: np.ndarray, mask: np.ndarray, a: np.ndarray, b: np.ndarray, entry: PaletteEntry) -> bool:
    """Whether the straight gap from a to b (image px) is faint ink of the entry's colour
    along HEAD_GAP_MIN_INKED of it: a pixel within HEAD_GAP_SIDE_PX of the line, at each px,
    in the colour's mask or at least HEAD_GAP_MIN_SHARE of the way from its background to
    the ink (see _ink_share)."""
    n = int(np.linalg.norm(b - a))
    if n < 3:
        return True
    t = np.linspace(0.0, 1.0, n + 1)[1:-1]
    u = _unit(b - a)
    side = np.arange(-HEAD_GAP_SIDE_PX, HEAD_GAP_SIDE_PX + 1)
    pts = a + t[:, None, None] * (b - a) + side[None, :, None] * np.array([-u[1], u[0]])
    h, w = rgb.shape[:2]
    xs = np.clip(pts[..., 0].astype(int), 0, w - 1).ravel()
    ys = np.clip(pts[..., 1].astype(int), 0, h - 1).ravel()
    inked = (_ink_share(rgb[ys, xs].astype(np.float32), _background_around(rgb, ys, xs), entry) >= HEAD_GAP_MIN_SHARE) | (
        mask[ys, xs] > 0)
    return float(np.mean(inked.reshape(len(t), len(side)).any(axis=1))) >= HEAD_GAP_MIN_INKED


def _parse_joined(mask: np.ndarray, at: np.ndarray, rgb: np.ndarray, others: np.ndarray | None,
                  entry: PaletteEntry, config: KeypointConfig) -> _Parts | None:
    """The component of mask holding the point at (image px) parsed as _parse_colour parses
    one, or None where no ink is there."""
    x, y = int(at[0]), int(at[1])
    if not mask[y, x]:
        return None
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    lab = labels[y, x]
    bx, by, bw, bh = (int(v) for v in stats[lab, :4])
    comp = cv2.copyMakeBorder((labels[by:by + bh, bx:bx + bw] == lab).astype(np.uint8), 3, 3, 3, 3, cv2.BORDER_CONSTANT, value=0)
    return _parse_boxed(comp, (bx, by, bw, bh), config, rgb, others, entry, mask)


HEAD_GAP_BESIDE_PX = 6  # a joined arrow whose shaft runs this near (px) another colour's ink ...
# ... along more than this share of its points is that ink's JPEG fringe (pink ringing along
# a green stroke, Loose 12/9: 0.66-0.83), not a stroke along an object of that colour (a blue
# shaft along a maroon block, Loose 99/20: 0.52)
HEAD_GAP_MAX_BESIDE = 0.6
# Other colours' ink in pieces smaller than this (px) is speckle: the JPEG ringing around the
# joined stroke itself (pink flecks along a thin blue stroke over wood, Loose 76/12: 0.98 of
# its points beside them), not a stroke it could be the fringe of.
HEAD_GAP_SPECKLE_MAX_PX = 20


def _gains_headed_arrow(before: _Parts, after: _Parts, piece: Region, others: np.ndarray | None) -> bool:
    """Whether after gives all before gave (as many circles, arrows) and one arrow more,
    headed in piece (within 4 px), whose shaft does not run along the other colours' ink
    (others: their mask; see HEAD_GAP_BESIDE_PX)."""
    if len(after.circles) < len(before.circles) or len(after.arrows) <= len(before.arrows):
        return False
    headed = [path for a, path in after.arrows
              if piece.x0 - 4 <= a.head[0] <= piece.x1 + 4 and piece.y0 - 4 <= a.head[1] <= piece.y1 + 4]
    return any(others is None or _share_beside(path, others) <= HEAD_GAP_MAX_BESIDE for path in headed)


def _share_beside(path: np.ndarray, others: np.ndarray) -> float:
    """The share of a path's points (image px) lying within HEAD_GAP_BESIDE_PX of ink in
    others (a full-frame mask) that is not speckle (see HEAD_GAP_SPECKLE_MAX_PX)."""
    h, w = others.shape
    r = HEAD_GAP_BESIDE_PX
    x0, y0 = max(0, int(path[:, 0].min()) - r), max(0, int(path[:, 1].min()) - r)
    x1, y1 = min(w, int(path[:, 0].max()) + r + 1), min(h, int(path[:, 1].max()) + r + 1)
    strokes = _without_pieces_under(np.ascontiguousarray(others[y0:y1, x0:x1]), HEAD_GAP_SPECKLE_MAX_PX)
    near = _dilate_near(strokes, r)
    xs = np.clip(path[:, 0].astype(int) - x0, 0, x1 - x0 - 1)
    ys = np.clip(path[:, 1].astype(int) - y0, 0, y1 - y0 - 1)
    return float(np.mean(near[ys, xs] > 0))


HEADLESS_MIN_HALF_WIDTHS = 20.0  # a leftover stroke longer than a digit and this many half-widths is a headless shaft


def _headless_min_length(parts: _Parts, config: KeypointConfig) -> float:
    """How long (px) a component's leftover stroke must be to be a headless shaft: twice a
    digit's size, or for a thin pen (whose short arrows are shorter than that) a digit's size
    and HEADLESS_MIN_HALF_WIDTHS half-widths."""
    return min(2 * config.digit_max_size_px, max(config.digit_max_size_px, HEADLESS_MIN_HALF_WIDTHS * parts.half_width))


def _headless_warnings(parts: _Parts, entry: PaletteEntry, config: KeypointConfig) -> list[KeypointWarning]:
    """A warning for each leftover stroke of a component long enough to be a shaft (see
    _headless_min_length). A component that gave nothing else, whose leftovers are each
    shorter than that but together as long, gets one warning for them all: drawn strokes
    tangled past reading (a barb drawn back over the shaft) are not dropped without a word."""
    shaft = _headless_min_length(parts, config)
    lengths = [_polyline_length(pts) for pts in parts.leftovers]
    out = [KeypointWarning("arrow_without_head",
                           f"a {entry.name} stroke {length:.0f} px long has no arrowhead at either end "
                           "(draw an open V or a filled triangle at the goal)", _region(pts, 2))
           for pts, length in zip(parts.leftovers, lengths) if length >= shaft]
    if not (out or parts.arrows or parts.circles or parts.warnings) and sum(lengths) >= shaft:
        out.append(KeypointWarning("arrow_without_head",
                                   f"{entry.name} strokes {sum(lengths):.0f} px long in all read as neither an arrow "
                                   "nor a circle (draw the arrowhead as an open V or a filled triangle clear of the shaft)",
                                   _region(np.concatenate(parts.leftovers), 2)))
    return out


ROTATION_MAX_RADIAL_SHARE = 0.5  # a rotation runs around its circle: it moves out from it at most this share of its length


def _attach_rotations(arrows: list[tuple[Arrow, np.ndarray]], circles: list[Circle]) -> list[Symbol]:
    """Curved arrows that run around a circle at a steady distance, moving out from it by
    at most ROTATION_MAX_RADIAL_SHARE of their length, become that circle's rotation, the
    longest first: a digit beside the circle, read as a short arrow, must not take the place
    of the rotation drawn there. An arrow drawn out of the circle's rim stays an arrow."""
    pairs = []
    for a, (arrow, path) in enumerate(arrows):
        for k, c in enumerate(circles):
            r = np.linalg.norm(path - np.asarray(c.center), axis=1)
            if (c.radius < r.mean() < 3.0 * c.radius + 40 and r.std() < 0.2 * r.mean()
                    and np.ptp(r) <= ROTATION_MAX_RADIAL_SHARE * _polyline_length(path)):
                pairs.append((-_polyline_length(path), a, k))
    claimed: dict[int, Arrow] = {}
    taken: set[int] = set()
    for _, a, k in sorted(pairs):
        if a not in taken and k not in claimed:
            claimed[k] = arrows[a][0]
            taken.add(a)
    circ = [Circle(c.center, c.radius, c.arm, c.confidence, claimed.get(k)) for k, c in enumerate(circles)]
    return circ + [arrow for a, (arrow, _) in enumerate(arrows) if a not in taken]


def _rings_turned(symbols: list[Symbol], arrows: list[tuple[Arrow, np.ndarray]], rings: list[Circle]) -> list[Symbol]:
    """symbols with each ring that no arrow leaves (small enough to be a tail ring) made a
    circle where a free arrow runs around it (see _attach_rotations), with that arrow as its
    rotation: a rotation's small circle. Other rings stay out (a lone ring is no symbol).
    The new circles follow the others (ink_check's cues index circles from the first)."""
    free = [(a, path) for a, path in arrows if any(s is a for s in symbols)]
    turned = [s for s in _attach_rotations(free, rings) if isinstance(s, Circle) and s.rotation is not None]
    if not turned:
        return symbols
    taken = {id(c.rotation) for c in turned}
    kept = [s for s in symbols if id(s) not in taken]
    n_circles = sum(isinstance(s, Circle) for s in kept)
    return kept[:n_circles] + turned + kept[n_circles:]


def _symbol_cues(parts: _Parts, first_circle: int) -> dict[int, np.ndarray]:
    """ink_check's cues of a frame component's symbols: arrows by id, circles by their index
    among the colour's circles (the first of this component's being first_circle)."""
    n = len(parts.arrows) + len(parts.circles)
    out = {}
    for (arrow, path), cues in zip(parts.arrows, parts.path_cues):
        length = _polyline_length(path)
        out[id(arrow)] = ink_check.symbol_cues(parts.cues, cues, n, False, arrow.confidence, length, parts.half_width)
    for k, (c, cues) in enumerate(zip(parts.circles, parts.path_cues[len(parts.arrows):])):
        out[first_circle + k] = ink_check.symbol_cues(parts.cues, cues, n, True, c.confidence, c.radius, parts.half_width)
    return out


# A digit names the arm of the symbol it is written beside: its box's centre lies within
# DIGIT_BESIDE_ARROW_PENS pens + DIGIT_BESIDE_PX of an arrow's path (behind a tail ring or dot),
# or within DIGIT_BESIDE_CIRCLE_RADII of its radius + DIGIT_BESIDE_CIRCLE_PENS pens +
# DIGIT_BESIDE_PX of a circle's rim (a hand's ellipse reaches past the fitted radius), or of
# the circle its rotation arrow runs on, outside the rim. When the rule was set (at the drawn
# pen's width, a rotation's circle from its own rim), over seeds 0-41 of the benchmark 1,428
# of 1,481 marks read as the right digit lay this near a symbol, and 57 of 547 read as a
# wrong one (specks of same-hue objects, mostly hundreds of px off) did.
DIGIT_BESIDE_PX = 30.0
DIGIT_BESIDE_ARROW_PENS = 3.5
DIGIT_BESIDE_CIRCLE_RADII = 0.4
DIGIT_BESIDE_CIRCLE_PENS = 4.5


def _arm_digit(small: list[tuple[Region, np.ndarray | None]], symbols: list[Symbol], pen: float) -> int | None:
    """The arm number written beside the step's symbols (drawn with a pen this wide, px): the
    first small mark beside one of them (see _beside) that looks like a pen-drawn 1 or 2 (see
    digit_shape). comp None means the mark is known to be one pen stroke (vector input) and
    only its box is judged."""
    for region, comp in small:
        if not any(_beside(region, sym, pen) for sym in symbols):
            continue
        digit = _digit_from_box(region) if comp is None else digit_shape(comp)
        if digit is not None:
            return digit
    return None


def _beside(region: Region, sym: Symbol, pen: float) -> bool:
    """Whether a mark's box (image px) lies beside a symbol drawn with a pen this wide (px)
    for a digit written there to name its arm (see DIGIT_BESIDE_PX)."""
    centre = np.array([(region.x0 + region.x1) / 2.0, (region.y0 + region.y1) / 2.0])
    if isinstance(sym, Arrow):
        reach = DIGIT_BESIDE_ARROW_PENS * pen + DIGIT_BESIDE_PX
        return bool(np.min(np.linalg.norm(np.asarray(sym.points) - centre, axis=1)) <= reach)
    radius = sym.radius
    if sym.rotation is not None:  # the digit clears the rotation arrow around the circle
        turn = np.asarray(sym.rotation.points) - np.asarray(sym.center)
        radius = max(radius, float(np.mean(np.linalg.norm(turn, axis=1))))
    rim = abs(float(np.linalg.norm(centre - np.asarray(sym.center))) - radius)
    return bool(rim <= DIGIT_BESIDE_CIRCLE_RADII * radius + DIGIT_BESIDE_CIRCLE_PENS * pen + DIGIT_BESIDE_PX)


def _digit_from_box(region: Region) -> int | None:
    h = region.y1 - region.y0
    if h < 10:
        return None
    return 1 if (region.x1 - region.x0) / h < 0.5 else 2


DIGIT_MAX_PEN_FRACTION = 0.42  # a written digit's pen (as the mask shows it) is at most this fraction of its height
DIGIT_MAX_PEN_PX = 10.0


def digit_shape(comp: np.ndarray) -> int | None:
    """1 or 2 when a small ink component (0/1 crop with a zero border) looks like a pen-drawn
    digit, else None.

    A written digit is one thin open stroke of even width: its pen is narrow for its height,
    it encloses no hole, and its ink is its skeleton's length times the pen's width. A "1" is
    a narrow upright stroke (perhaps with a flag), a "2" is wider and about twice its height
    long (its skeleton, counted in pixels, is shorter on diagonals). A filled blob (a box-shaped object of the ink's hue) is none of this.
    """
    ys, xs = np.nonzero(comp)
    if len(xs) == 0:
        return None
    w, h = int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1
    if h < 10:
        return None
    dt = cv2.distanceTransform(comp, cv2.DIST_L2, 3)
    pen = 2.0 * float(dt.max())
    if pen > min(DIGIT_MAX_PEN_PX, max(4.0, DIGIT_MAX_PEN_FRACTION * h)):
        return None  # too thick for its size: a filled blob
    contours, hierarchy = cv2.findContours(comp, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is not None and np.any(hierarchy[0][:, 3] >= 0):
        return None  # encloses a hole: a ring or an outline, not a 1 or a 2
    length = float(cv2.countNonZero(thin(comp))) + pen  # thinning eats half a pen at each end
    if length < 0.9 * h or not 0.35 <= len(xs) / (length * max(pen, 1.0)) <= 2.0:
        return None
    aspect = w / h
    if aspect < 0.5:
        return 1
    return 2 if aspect <= 1.3 and length >= 1.35 * h else None


def _with_arm(s: Symbol, arm: int) -> Symbol:
    if isinstance(s, Arrow):
        return Arrow(s.tail, s.waypoints, s.head, arm, s.confidence)
    return Circle(s.center, s.radius, arm, s.confidence, s.rotation)


# ---------------------------------------------------------------- vector strokes, directly


@dataclass
class _StrokeRole:
    """What one tablet stroke is: kind is shaft, v_head, tri_head, ring, dot, circle or digit."""

    kind: str
    stroke: StrokePath
    point: np.ndarray | None = None  # head tip, ring/dot/circle centre
    fit: EllipseFit | None = None


def _stroke_role(s: StrokePath, config: KeypointConfig) -> _StrokeRole:
    pts = s.points
    width = float(np.mean(s.widths))
    if s.filled:
        return _StrokeRole("tri_head", s)
    arc = _polyline_length(pts) if len(pts) > 1 else 0.0
    if arc <= max(2.0, 0.6 * width):
        return _StrokeRole("dot", s, pts.mean(axis=0))
    if len(pts) >= 8 and _could_be_loop(pts, arc):
        fit = fit_ellipse(pts)
        if (fit is not None and fit.coverage_deg >= config.min_circle_coverage_deg and fit.residual <= 0.13
                and arc <= 1.35 * 2 * math.pi * fit.radius):
            ring = fit.radius < _ring_max(width / 2)
            return _StrokeRole("ring" if ring else "circle", s, fit.center, fit)
    tip = _v_stroke_tip(pts, width)
    span = np.ptp(pts, axis=0)
    if max(span) + width <= config.digit_max_size_px and arc < 3.5 * config.digit_max_size_px:
        return _StrokeRole("digit", s, tip)  # or a small V, or a very short shaft: decided by what touches it
    return _StrokeRole("v_head" if tip is not None else "shaft", s, tip)


def _v_stroke_tip(pts: np.ndarray, width: float) -> np.ndarray | None:
    """The apex of a barb-apex-barb stroke (an open V), or None: the point farthest from the
    chord, where two straight arms of similar length meet at 25..120 degrees."""
    if len(pts) < 3:
        return None
    a, b = pts[0], pts[-1]
    chord = _unit(b - a)
    rel = pts - a
    k = int(np.argmax(np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0])))
    if k in (0, len(pts) - 1):
        return None
    l1, l2 = np.linalg.norm(pts[k] - a), np.linalg.norm(pts[k] - b)
    if min(l1, l2) < max(3.0, width) or max(l1, l2) > 2.5 * min(l1, l2):
        return None
    for arm, l in ((pts[:k + 1], l1), (pts[k:], l2)):  # a V's arms are straight; a bent shaft's are not
        d = _unit(arm[-1] - arm[0])
        rel = arm - arm[0]
        if np.max(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])) > max(1.5, 0.06 * l):
            return None
    spread = math.degrees(math.acos(np.clip(np.dot(_unit(a - pts[k]), _unit(b - pts[k])), -1, 1)))
    return pts[k].copy() if 25.0 <= spread <= 120.0 else None


def parse_strokes(strokes: list[StrokePath], config: KeypointConfig) -> tuple[list[Symbol], list[KeypointWarning]] | None:
    """Symbols of one colour straight from tablet strokes: the recorded points are the exact
    centrelines, so tips, tail markers and shaft waypoints are read off them, not off pixels.

    Each stroke is a shaft, an open V or a filled triangle (heads), a ring or dot (tail
    markers), a circle or a digit. Returns None when the strokes are not that clean (a shaft
    with no head or a head at both ends, an unclaimed head, shafts that cross): the caller
    then parses the rasterised strokes, which copes with any way of drawing and reports the
    problem with its region.
    """
    roles = [_stroke_role(s, config) for s in strokes]
    order = sorted(range(len(roles)), key=lambda i: ("shaft", "digit", "v_head", "tri_head").index(roles[i].kind)
                   if roles[i].kind in ("shaft", "digit", "v_head", "tri_head") else 9)
    claimed: set[int] = set()  # strokes used as heads
    as_shaft: set[int] = set()
    arrows: list[tuple[Arrow, np.ndarray]] = []
    for si in order:
        sh = roles[si]
        if sh.kind not in ("shaft", "digit", "v_head") or si in claimed:
            continue
        pts = sh.stroke.points
        width = float(np.mean(sh.stroke.widths))
        ends = []
        for end_i, end in ((0, pts[0]), (len(pts) - 1, pts[-1])):
            for h_i, h in enumerate(roles):
                if h_i in claimed or h_i in as_shaft or h_i == si:
                    continue
                if h.kind in ("v_head", "digit") and h.point is not None and np.linalg.norm(h.point - end) <= max(3.0, width):
                    ends.append((end_i, h_i, h.point))
                elif h.kind == "tri_head":
                    tri = h.stroke.points.astype(np.float32)
                    if cv2.pointPolygonTest(tri, (float(end[0]), float(end[1])), True) >= -max(2.0, width):
                        inward = pts[min(len(pts) - 1, 8)] if end_i == 0 else pts[max(0, len(pts) - 9)]
                        tip = tri[int(np.argmax(tri @ _unit(end - inward)))]  # the corner the shaft runs at
                        ends.append((end_i, h_i, tip.astype(np.float64)))
        if len(ends) != 1:
            if sh.kind == "shaft":
                return None  # no head, or a head at both ends
            continue
        end_i, h_i, tip = ends[0]
        claimed.add(h_i)
        as_shaft.add(si)
        shaft = pts if end_i == len(pts) - 1 else pts[::-1]
        tail = _stroke_tail(shaft[0], roles, width)
        path = np.concatenate([[tail], shaft, [tip]])
        path = path[np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6]]
        waypoints = tuple((float(x), float(y)) for x, y in resample_polyline(path, config.waypoint_spacing_px)[1:-1])
        arrows.append((Arrow((float(tail[0]), float(tail[1])), waypoints, (float(tip[0]), float(tip[1]))), path))
    heads = [i for i, r in enumerate(roles) if r.kind in ("v_head", "tri_head")]
    if any(i not in claimed and i not in as_shaft for i in heads) or _any_crossing([p for _, p in arrows]):
        return None
    circles = [Circle((float(r.point[0]), float(r.point[1])), r.fit.radius, confidence=_circle_confidence(r.fit))
               for r in roles if r.kind == "circle"]
    symbols = _attach_rotations(arrows, circles)
    small = [(_points_region(r.stroke.points, float(np.max(r.stroke.widths)), 1 << 30, 1 << 30), None)
             for i, r in enumerate(roles) if r.kind == "digit" and i not in claimed and i not in as_shaft]
    pen = max((float(np.max(r.stroke.widths)) for r in roles if r.kind != "digit"), default=1.0)
    arm = _arm_digit(small, symbols, pen)
    if arm is not None:
        symbols = [_with_arm(sym, arm) for sym in symbols]
    return symbols, []


def _stroke_tail(start: np.ndarray, roles: list[_StrokeRole], width: float) -> np.ndarray:
    """Where the arrow starts: the centre of a ring or dot the shaft leaves, else its first point
    (on a circle's rim, that is the rim point)."""
    for r in roles:
        if r.kind == "ring" and abs(np.linalg.norm(start - r.point) - r.fit.radius) <= width + 2.0:
            return r.point.copy()
        if r.kind == "dot" and np.linalg.norm(start - r.point) <= float(np.max(r.stroke.widths)) / 2 + width:
            return r.point.copy()
    return start.copy()


def _any_crossing(paths: list[np.ndarray]) -> bool:
    """Whether two polylines intersect (shafts of one colour drawn across each other)."""
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            a, b = paths[i], paths[j]
            lo = np.maximum(a.min(axis=0), b.min(axis=0))
            hi = np.minimum(a.max(axis=0), b.max(axis=0))
            if np.any(lo > hi):
                continue
            p, r = a[:-1, None, :], (a[1:] - a[:-1])[:, None, :]
            q, s = b[None, :-1, :], (b[1:] - b[:-1])[None, :, :]
            den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
            qp = q - p
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / den
                u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
            if np.any((np.abs(den) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)):
                return True
    return False


def extract(source: str | Path | np.ndarray | dict[str, Any], config: KeypointConfig = KeypointConfig()) -> Instruction:
    """Parse a sketch (any input form, see load_masks) into an Instruction, steps in palette order.

    Raises NoSymbolsError when nothing is found, or the specific error of the first problem
    when problems are all there is; with config.strict, any problem raises.
    """
    ink = load_masks(source, config.palette, scratch=True)  # a frame's masks: scratch planes, used up here
    steps = []
    warnings = list(ink.warnings)
    for entry in sorted(config.palette.entries, key=lambda e: e.step):
        direct = None if ink.strokes is None else parse_strokes(ink.strokes[entry.name], config)
        others = None
        if ink.rgb is not None:
            rest = [m for name, m in ink.masks.items() if name != entry.name]
            if rest:
                others = _scratch(rest[0].shape, 1)[0]  # the masks' own scratch planes are free again
                cv2.bitwise_or(rest[0], rest[-1], dst=others)
                for m in rest[1:-1]:
                    cv2.bitwise_or(others, m, dst=others)
        symbols, warns = direct if direct is not None else _parse_colour(ink.masks[entry.name], entry, config, ink.rgb, others)
        warnings += warns
        if symbols:
            steps.append(Step(entry.step, entry.name, tuple(symbols)))
    if config.strict and warnings:
        raise warnings[0].to_error()
    if not steps:
        if warnings:
            raise warnings[0].to_error()
        raise NoSymbolsError("no arrow or circle in any palette colour "
                             f"({', '.join(e.name for e in config.palette.entries)}) was found",
                             Region(0, 0, ink.width, ink.height))
    return Instruction(ink.width, ink.height, tuple(steps), tuple(warnings))
