"""Shared fixtures: sim cells for both arm models, the hardware conformance switch, and the
keypoint benchmark's backgrounds.

The conformance suites run on the sim for the xArm6 and the UR5. On a real lab cell run
``pytest -m hardware --hardware-config /etc/rovid/cell.toml``: the same tests then drive the
real devices (with people clear of the arms).
"""

from __future__ import annotations

from typing import Iterator

import pytest

from drivers.cell import Cell
from rovid.backends import build_cell, resolve_config
from rovid.keypoints_bench import default_backgrounds


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hardware-config", "--cell", dest="hardware_config", metavar="CELL_TOML", default=None,
                     help="run the hardware-marked conformance tests against this real cell")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("hardware_config"):
        return
    skip = pytest.mark.skip(reason="needs a real lab cell: --hardware-config cell.toml")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


CELL_PARAMS = [
    pytest.param("xarm6", id="sim-xarm6"),
    pytest.param("ur5", id="sim-ur5"),
    pytest.param("real", id="real", marks=pytest.mark.hardware),
]


def open_cell(request: pytest.FixtureRequest, which: str) -> Cell:
    if which == "real":
        config = resolve_config("real", request.config.getoption("hardware_config"))
    else:
        config = resolve_config("sim", None, which)
    cell = build_cell(config)
    cell.connect()
    return cell


@pytest.fixture(params=CELL_PARAMS)
def cell(request: pytest.FixtureRequest) -> Iterator[Cell]:
    """A connected cell: the sim with each arm model, or the real cell."""
    c = open_cell(request, request.param)
    try:
        yield c
    finally:
        c.close()


@pytest.fixture
def sim_cell(request: pytest.FixtureRequest) -> Iterator[Cell]:
    """The default connected sim cell (xArm6 + top + side)."""
    c = open_cell(request, "xarm6")
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def bench_backgrounds():
    """The keypoint benchmark's default backgrounds (real scenes, sim renders, clutter, in turn)."""
    sources, _ = default_backgrounds()
    if len(sources) != 3:
        pytest.skip("real scenes not found: the benchmark's case indices differ")
    return sources
