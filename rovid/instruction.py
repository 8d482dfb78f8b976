"""What a RoVI sketch means: steps of arrows and circles, the colour palette, and problems.

Every coordinate here is in pixels of the input image, x to the right and y down, origin at
the top-left pixel's corner (pixel (i, j) covers x in [i, i+1)); points are (x, y) floats.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import Any, Union

Point = tuple[float, float]
RGB = tuple[int, int, int]


@dataclass(frozen=True)
class Region:
    """An axis-aligned pixel box, x0/y0 inclusive and x1/y1 exclusive."""

    x0: int
    y0: int
    x1: int
    y1: int

    def to_list(self) -> list[int]:
        return [self.x0, self.y0, self.x1, self.y1]

    def __str__(self) -> str:
        return f"x {self.x0}..{self.x1}, y {self.y0}..{self.y1}"


def hue_deg(rgb: RGB) -> float:
    """Hue of an 8-bit RGB colour in degrees, 0..360."""
    h, _, _ = colorsys.rgb_to_hsv(*(c / 255.0 for c in rgb))
    return h * 360.0


@dataclass(frozen=True)
class PaletteEntry:
    """One ink colour: its name, the step it stands for and the colours people draw it with.

    A pixel belongs to the entry when its hue is within the palette's tolerance of the hue of
    any reference colour; the references themselves are never matched exactly.
    max_saturation (HSV, 0..1) keeps a pastel ink apart from deep objects of the same hue
    (pink ink against a red can).
    """

    name: str
    step: int
    references: tuple[RGB, ...]
    max_saturation: float = 1.0

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("PaletteEntry.name must not be empty")
        if self.step < 1:
            raise ValueError(f"PaletteEntry.step must be >= 1, got {self.step} for {self.name!r}")
        if not self.references:
            raise ValueError(f"PaletteEntry.references of {self.name!r} must list at least one colour")
        for ref in self.references:
            if len(ref) != 3 or not all(0 <= c <= 255 for c in ref):
                raise ValueError(f"PaletteEntry.references of {self.name!r}: {ref} is not an 8-bit RGB triple")

    @property
    def hues_deg(self) -> tuple[float, ...]:
        return tuple(hue_deg(ref) for ref in self.references)


@dataclass(frozen=True)
class Palette:
    """Hue families of the step colours.

    hue_tolerance_deg: the largest hue difference from a reference that still counts, degrees.
    min_saturation, min_value: HSV saturation and value (0..1) below which a pixel is not ink;
    the real RoVI inks are all bright and saturated, cluttered backgrounds mostly are not.
    """

    entries: tuple[PaletteEntry, ...]
    hue_tolerance_deg: float = 22.0
    min_saturation: float = 0.42
    min_value: float = 0.55

    def __post_init__(self) -> None:
        if not self.entries:
            raise ValueError("Palette.entries must not be empty")
        names = [e.name for e in self.entries]
        steps = [e.step for e in self.entries]
        if len(set(names)) != len(names):
            raise ValueError(f"Palette.entries: colour names repeat: {names}")
        if len(set(steps)) != len(steps):
            raise ValueError(f"Palette.entries: step numbers repeat: {steps}")
        if not 0.0 < self.hue_tolerance_deg < 90.0:
            raise ValueError(f"Palette.hue_tolerance_deg must be in (0, 90), got {self.hue_tolerance_deg}")
        for name in ("min_saturation", "min_value"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"Palette.{name} must be in [0, 1), got {getattr(self, name)}")

    def entry(self, name: str) -> PaletteEntry:
        for e in self.entries:
            if e.name == name:
                return e
        raise KeyError(f"no palette colour named {name!r}; known: {[e.name for e in self.entries]}")

    def classify_rgb(self, rgb: RGB) -> PaletteEntry | None:
        """The entry whose hue family holds this colour, or None (grey, dark, or another hue)."""
        h, s, v = colorsys.rgb_to_hsv(*(c / 255.0 for c in rgb))
        if s < self.min_saturation or v < self.min_value:
            return None
        best, best_d = None, self.hue_tolerance_deg
        for e in self.entries:
            if s > e.max_saturation:
                continue
            for ref_h in e.hues_deg:
                d = abs((h * 360.0 - ref_h + 180.0) % 360.0 - 180.0)
                if d <= best_d:
                    best, best_d = e, d
        return best


DEFAULT_PALETTE = Palette(
    entries=(
        # Real RoVI drawings first; the paper's stated colours second.
        PaletteEntry("green", 1, ((0, 230, 90), (0, 255, 94))),
        PaletteEntry("blue", 2, ((30, 110, 230), (0, 255, 247))),
        PaletteEntry("pink", 3, ((255, 106, 138),), max_saturation=0.76),
    )
)


@dataclass(frozen=True)
class Arrow:
    """A motion: tail p0 (grasp point), shaft waypoints p1..pn-1 and head pn (goal), pixels.

    waypoints run from tail to head and include neither; arm is 1 or 2 when a digit next to
    the arrow names the arm of a dual-arm cell, else None; confidence is in [0, 1].
    """

    tail: Point
    waypoints: tuple[Point, ...]
    head: Point
    arm: int | None = None
    confidence: float = 1.0

    @property
    def points(self) -> tuple[Point, ...]:
        """p0..pn: tail, waypoints, head."""
        return (self.tail, *self.waypoints, self.head)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "arrow",
            "tail": _pt(self.tail),
            "waypoints": [_pt(p) for p in self.waypoints],
            "head": _pt(self.head),
            "arm": self.arm,
            "confidence": round(self.confidence, 3),
        }


@dataclass(frozen=True)
class Circle:
    """An affordance: centre of the fitted circle or ellipse and its mean radius, pixels.

    rotation is the short curved arrow drawn beside or around the circle, when there is one.
    """

    center: Point
    radius: float
    arm: int | None = None
    confidence: float = 1.0
    rotation: Arrow | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "circle",
            "center": _pt(self.center),
            "radius": round(self.radius, 1),
            "arm": self.arm,
            "confidence": round(self.confidence, 3),
            "rotation": None if self.rotation is None else self.rotation.to_dict(),
        }


Symbol = Union[Arrow, Circle]


@dataclass(frozen=True)
class Step:
    """One step of the task: the symbols drawn in one palette colour."""

    step: int
    color: str
    symbols: tuple[Symbol, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"step": self.step, "color": self.color, "symbols": [s.to_dict() for s in self.symbols]}


@dataclass(frozen=True)
class KeypointWarning:
    """A problem found in the sketch, with the pixel region it concerns.

    code is one of: no_symbols, arrow_without_head, unseparable_overlap, unknown_colour.
    """

    code: str
    message: str
    region: Region

    def to_dict(self) -> dict[str, Any]:
        return {"code": self.code, "message": self.message, "region": self.region.to_list()}

    def to_error(self) -> KeypointError:
        return _ERROR_BY_CODE[self.code](self.message, self.region)


@dataclass(frozen=True)
class Instruction:
    """A parsed sketch: steps in palette order, and warnings about what was not understood."""

    width: int
    height: int
    steps: tuple[Step, ...]
    warnings: tuple[KeypointWarning, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "steps": [s.to_dict() for s in self.steps],
            "warnings": [w.to_dict() for w in self.warnings],
        }


def _pt(p: Point) -> list[float]:
    return [round(float(p[0]), 1), round(float(p[1]), 1)]


class KeypointError(ValueError):
    """The sketch could not be turned into keypoints; region is where the problem is."""

    code = "keypoint_error"

    def __init__(self, message: str, region: Region | None = None) -> None:
        super().__init__(message if region is None else f"{message} (at {region})")
        self.region = region


class NoSymbolsError(KeypointError):
    """No arrow or circle in any palette colour was found."""

    code = "no_symbols"


class ArrowWithoutHeadError(KeypointError):
    """A stroke looks like a shaft but neither of its ends carries a recognisable head."""

    code = "arrow_without_head"


class OverlapError(KeypointError):
    """Strokes of one colour cross or merge so that they cannot be split into symbols."""

    code = "unseparable_overlap"


class UnknownColourError(KeypointError):
    """Ink strokes in a colour that is not in the palette."""

    code = "unknown_colour"


class ImageFormatError(KeypointError):
    """The input file could not be read as a PNG/JPEG image or a vector-stroke JSON."""

    code = "image_format"


_ERROR_BY_CODE: dict[str, type[KeypointError]] = {
    cls.code: cls for cls in (NoSymbolsError, ArrowWithoutHeadError, OverlapError, UnknownColourError)
}
