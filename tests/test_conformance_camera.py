"""Conformance of every ``Camera`` backend: same tests for the sim D435s and real ones."""

from __future__ import annotations

import numpy as np

from drivers import Cell


def test_intrinsics_are_sane(cell: Cell) -> None:
    for cam in cell.cameras.values():
        k = cam.intrinsics
        assert (k.width, k.height) == (640, 480)
        assert 300 < k.fx < 1000 and abs(k.fx - k.fy) < 0.05 * k.fx
        assert abs(k.cx - k.width / 2) < 0.1 * k.width and abs(k.cy - k.height / 2) < 0.1 * k.height
        assert len(k.coeffs) == 5 and k.model in ("none", "brown_conrady", "inverse_brown_conrady")
        assert cam.serial and cam.name


def test_frames_have_documented_shapes_and_units(cell: Cell) -> None:
    for cam in cell.cameras.values():
        first, second = cam.read(timeout=2.0), cam.read(timeout=2.0)
        k = cam.intrinsics
        assert first.rgb.shape == (k.height, k.width, 3) and first.rgb.dtype == np.uint8
        assert first.depth.shape == (k.height, k.width) and first.depth.dtype == np.float32
        assert second.frame_number > first.frame_number and second.timestamp >= first.timestamp
        valid = first.depth[first.depth > 0]
        assert first.depth.min() >= 0 and first.depth_valid_ratio > 0.8
        assert 0.15 < np.median(valid) < 4.0, "depth is metric (metres), not raw units"
        assert first.rgb.std() > 10, "the image shows a scene, not a flat colour"


def test_read_before_connect_is_an_error() -> None:
    from rovid.backends import build_cell, resolve_config

    import pytest
    from drivers import DriverError

    cell = build_cell(resolve_config("sim", None))
    with pytest.raises(DriverError, match="before connect"):
        cell.cameras["top"].read()
