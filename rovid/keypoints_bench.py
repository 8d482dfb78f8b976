"""Benchmark of the keypoint module on seeded synthetic sketches with ground truth.

Each case draws a random 1-3 step instruction (sketch_synth.random_steps) in one style onto a
background (real robot frames from ../shared/real_scenes, top and side views of the sim
cell, procedural clutter, or any other BackgroundSource), at a random stroke width (2-14 px), opacity and JPEG
quality (70-95, or PNG), mostly at 640x480 and otherwise at 320x180..1280x720; extraction
runs on the composited RGB image, the hard input form, unless another form is asked for: the
RGBA sketch layer alone, or the vector strokes. Distances are in pixels.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from rovid.instruction import Arrow, Circle, Instruction, KeypointError, Point
from rovid.keypoints import KeypointConfig, extract
from rovid.sketch_synth import (
    BackgroundSource,
    DrawOptions,
    FolderBackgrounds,
    ProceduralClutter,
    Style,
    SynthSketch,
    cover_image,
    draw_sketch,
    random_steps,
)

MATCH_PX = 50.0  # a keypoint within this distance of the truth counts as found (mAP@50px)
OTHER_SIZES = ((320, 180), (960, 540), (1280, 720))
FORMS = ("frame", "layer", "vector")  # camera frame with the sketch on it; RGBA layer alone; tablet strokes


class SimRenders:
    """Top and side camera views of seeded sim tabletops (rendered once, on first use), scaled
    to cover: the frames a user of the sim cell draws on."""

    name = "sim_renders"

    def __init__(self, seeds: Sequence[int] = (0, 1, 2)):
        self.seeds = tuple(seeds)
        self._images: list[tuple[np.ndarray, str]] = []

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, str]:
        if not self._images:
            self._images = self._render()
        image, name = self._images[int(rng.integers(len(self._images)))]
        return cover_image(image, width, height), name

    def _render(self) -> list[tuple[np.ndarray, str]]:
        from rovid.backends import build_cell, resolve_config

        out = []
        for seed in self.seeds:
            config = resolve_config("sim", None)
            config.sections.setdefault("sim", {})["seed"] = seed
            with build_cell(config) as cell:
                out += [(cam.read(timeout=5.0).rgb, f"sim_seed{seed}_{name}") for name, cam in cell.cameras.items()]
        return out


def default_backgrounds() -> tuple[list[BackgroundSource], str]:
    """The real scenes (ROVID_REAL_SCENES or ../shared/real_scenes), sim renders and procedural
    clutter, taken in turn."""
    folder = Path(os.environ.get("ROVID_REAL_SCENES", Path(__file__).resolve().parents[1].parent / "shared" / "real_scenes"))
    sources: list[BackgroundSource] = [SimRenders(), ProceduralClutter()]
    note = f"sim renders and procedural clutter, in turn (real scenes not found at {folder})"
    if folder.is_dir():
        sources.insert(0, FolderBackgrounds(folder, "real_scenes"))
        note = f"real_scenes ({folder.name}), sim renders and procedural clutter, in turn"
    return sources, note


def make_case(i: int, style: Style, backgrounds: Sequence[BackgroundSource], seed: int = 0) -> SynthSketch:
    """The i-th seeded benchmark sketch of a style; every fourth is not 640x480."""
    rng = np.random.default_rng([seed, i, 0 if style is Style.GEOMETRIC else 1])
    width, height = (640, 480) if i % 4 != 3 else OTHER_SIZES[int(rng.integers(len(OTHER_SIZES)))]
    source = backgrounds[i % len(backgrounds)]
    background, name = source.sample(rng, width, height)
    stroke = float(rng.uniform(2.0, 14.0))
    dual_arm = bool(rng.random() < 0.2)
    steps = random_steps(rng, width, height, stroke, dual_arm=dual_arm)
    while not steps:  # nothing fits a small image at this width: draw thinner
        stroke = max(2.0, stroke * 0.7)
        steps = random_steps(rng, width, height, stroke, dual_arm=dual_arm)
    opts = DrawOptions(style=style, stroke_width_px=stroke, opacity=float(rng.uniform(0.85, 1.0)))
    quality = None if rng.random() < 0.3 else int(rng.integers(70, 96))
    return draw_sketch(background, steps, opts, seed=int(rng.integers(1 << 31)), jpeg_quality=quality, background_name=name)


# ---------------------------------------------------------------- scoring


@dataclass
class _Item:
    """One scored symbol: its kind, step, keypoints and (for arrows) its full path."""

    kind: str  # "arrow", "circle" or "rotation" (a circle's rotation arrow: a turn, not a move)
    step: int
    points: dict[str, np.ndarray]
    path: np.ndarray | None
    confidence: float
    arm: int | None  # the arm digit (a rotation arrow's: its circle's)


def _items(ins: Instruction) -> list[_Item]:
    out = []
    for step in ins.steps:
        for s in step.symbols:
            arrows = [s] if isinstance(s, Arrow) else ([s.rotation] if s.rotation is not None else [])
            if isinstance(s, Circle):
                out.append(_Item("circle", step.step, {"center": np.array(s.center)}, None, s.confidence, s.arm))
            for a in arrows:
                out.append(_Item("rotation" if isinstance(s, Circle) else "arrow", step.step,
                                 {"tail": np.array(a.tail), "head": np.array(a.head)}, np.array(a.points),
                                 a.confidence, s.arm))
    return out


def _cost(a: _Item, b: _Item) -> float:
    if a.kind != b.kind or a.step != b.step:
        return math.inf
    return max(float(np.linalg.norm(a.points[k] - b.points[k])) for k in a.points)


def _match(truth: list[_Item], pred: list[_Item]) -> list[tuple[int, int]]:
    """Greedy one-to-one matching, closest first, within MATCH_PX for every keypoint."""
    pairs = sorted((c, i, j) for i, t in enumerate(truth) for j, p in enumerate(pred)
                   if (c := _cost(t, p)) <= MATCH_PX)
    used_t, used_p, out = set(), set(), []
    for _, i, j in pairs:
        if i not in used_t and j not in used_p:
            used_t.add(i)
            used_p.add(j)
            out.append((i, j))
    return out


def _polyline_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point to a polyline (N, 2), pixels."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", points[:, None, :] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-9), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def waypoint_error(pred_path: np.ndarray, true_path: np.ndarray) -> float:
    """Symmetric mean distance between two arrow paths (tail, waypoints, head), pixels."""
    if len(pred_path) < 2 or len(true_path) < 2:
        return float(np.linalg.norm(pred_path[0] - true_path[0]))
    d1 = _polyline_distance(pred_path, true_path)
    d2 = _polyline_distance(true_path, pred_path)
    return float((d1.mean() + d2.mean()) / 2)


def average_precision(scores: list[tuple[float, bool]], n_truth: int) -> float:
    """All-point interpolated AP of (confidence, is_true_positive) detections."""
    if n_truth == 0:
        return math.nan
    ordered = sorted(scores, key=lambda s: -s[0])
    tp = np.cumsum([s[1] for s in ordered]) if ordered else np.zeros(0)
    if len(tp) == 0:
        return 0.0
    recall = tp / n_truth
    precision = tp / np.arange(1, len(tp) + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    prev = np.concatenate([[0.0], recall[:-1]])
    return float(np.sum((recall - prev) * envelope))


@dataclass
class _Tally:
    """Running sums over the cases of one style."""

    errors: dict[str, list[float]]
    detections: dict[str, list[tuple[float, bool]]]
    truth_points: dict[str, int]
    n_truth: int = 0
    n_pred: int = 0
    n_match: int = 0
    n_order_ok: int = 0
    n_arm_ok: int = 0
    n_cases: int = 0
    n_failed: int = 0

    @classmethod
    def new(cls) -> _Tally:
        keys = ("tail", "head", "center", "waypoint")
        return cls({k: [] for k in keys}, {k: [] for k in keys[:3]}, {k: 0 for k in keys[:3]})

    def add(self, truth: Instruction, pred: Instruction | None) -> None:
        self.n_cases += 1
        t_items = _items(truth)
        p_items = _items(pred) if pred is not None else []
        self.n_failed += pred is None
        self.n_truth += len(t_items)
        self.n_pred += len(p_items)
        pred_steps = [s.step for s in pred.steps] if pred is not None else []
        self.n_order_ok += pred_steps == [s.step for s in truth.steps]
        matches = _match(t_items, p_items)
        self.n_match += len(matches)
        self.n_arm_ok += sum(t_items[i].arm == p_items[j].arm for i, j in matches)
        for i, j in matches:
            for k, v in t_items[i].points.items():
                self.errors[k].append(float(np.linalg.norm(p_items[j].points[k] - v)))
            if t_items[i].path is not None:
                self.errors["waypoint"].append(waypoint_error(p_items[j].path, t_items[i].path))
        self._add_detections(t_items, p_items)

    def _add_detections(self, t_items: list[_Item], p_items: list[_Item]) -> None:
        for key in self.truth_points:
            truth = [(t.step, t.points[key]) for t in t_items if key in t.points]
            self.truth_points[key] += len(truth)
            taken = [False] * len(truth)
            preds = sorted(((p.confidence, p.step, p.points[key]) for p in p_items if key in p.points), key=lambda x: -x[0])
            for conf, step, pt in preds:
                best, best_d = -1, MATCH_PX
                for k, (s, q) in enumerate(truth):
                    d = float(np.linalg.norm(pt - q))
                    if not taken[k] and s == step and d <= best_d:
                        best, best_d = k, d
                if best >= 0:
                    taken[best] = True
                self.detections[key].append((conf, best >= 0))

    def summary(self) -> dict[str, Any]:
        aps = [average_precision(self.detections[k], self.truth_points[k]) for k in self.detections]
        aps = [a for a in aps if not math.isnan(a)]
        return {
            "n_images": self.n_cases,
            "n_symbols": self.n_truth,
            "tail_md_px": _mean(self.errors["tail"]),
            "head_md_px": _mean(self.errors["head"]),
            "center_md_px": _mean(self.errors["center"]),
            "waypoint_md_px": _mean(self.errors["waypoint"]),
            "map50": round(float(np.mean(aps)), 4) if aps else None,
            "symbol_recall": round(self.n_match / max(self.n_truth, 1), 4),
            "symbol_precision": round(self.n_match / max(self.n_pred, 1), 4),
            "step_order_accuracy": round(self.n_order_ok / max(self.n_cases, 1), 4),
            "arm_accuracy": round(self.n_arm_ok / max(self.n_match, 1), 4),
            "images_with_error": self.n_failed,
        }


def _mean(v: list[float]) -> float | None:
    return round(float(np.mean(v)), 2) if v else None


def run_bench(n: int = 60, seed: int = 0, backgrounds: Sequence[BackgroundSource] | None = None,
              config: KeypointConfig = KeypointConfig(), form: str = "frame") -> dict[str, Any]:
    """Score n cases per style in one input form (see FORMS); latency is over the 640x480
    cases, one OpenCV thread."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if form not in FORMS:
        raise ValueError(f"form must be one of {FORMS}, got {form!r}")
    note = "caller-supplied backgrounds"
    if backgrounds is None:
        backgrounds, note = default_backgrounds()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        result: dict[str, Any] = {}
        latencies: list[float] = []
        for style in (Style.GEOMETRIC, Style.LOOSE):
            tally = _Tally.new()
            for i in range(n):
                case = make_case(i, style, backgrounds, seed)
                source = {"frame": case.image, "layer": case.layer}.get(form) if form != "vector" else case.vector_json()
                start = time.perf_counter()
                try:
                    pred: Instruction | None = extract(source, config)
                except KeypointError:
                    pred = None
                elapsed = (time.perf_counter() - start) * 1000.0
                if case.image.shape[:2] == (480, 640):
                    latencies.append(elapsed)
                tally.add(case.truth, pred)
            result[style.value] = tally.summary()
    finally:
        cv2.setNumThreads(threads)
    result["latency_ms"] = {"p50": round(float(np.percentile(latencies, 50)), 2),
                            "p95": round(float(np.percentile(latencies, 95)), 2)} if latencies else None
    result["backgrounds"] = note
    result["seed"] = seed
    result["form"] = form
    return result
