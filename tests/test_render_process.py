"""Sim frames rendered in a child process match in-process frames and leave the GIL free
(in process, another Python thread runs at about a quarter of its pace during a frame, 4 % during
pybullet's getCameraImage itself; with the child, 99 % measured here)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.errors import ConfigError, ConnectionLost
from rovid.backends import build_cell, resolve_config
from sim_backends.world import world_of


def sim_cell(render: str, **arm: object):
    config = resolve_config("sim", None)
    config.sections.setdefault("sim", {})["render"] = render
    config.arms["xarm6"].params.update(arm)
    return build_cell(config)


def frames(render: str, **arm: object) -> dict[str, tuple]:
    with sim_cell(render, **arm) as cell:
        return {name: (cam.read(timeout=5.0), cam.true_segmentation.copy()) for name, cam in cell.cameras.items()}


@pytest.mark.parametrize("arm", [{}, {"calibration_board": "6x8:30:22:DICT_4X4_50"}], ids=["plain", "textured-board"])
def test_process_frames_equal_inline_frames(arm: dict) -> None:
    inline, process = frames("inline", **arm), frames("process", **arm)
    for name, (a, seg_a) in inline.items():
        b, seg_b = process[name]
        diff = np.abs(a.rgb.astype(int) - b.rgb.astype(int)).max(axis=2)
        assert (diff > 10).mean() < 1e-4, f"camera {name}: {(diff > 10).mean():.2%} of the pixels differ"
        both = (a.depth > 0) & (b.depth > 0)
        assert np.median(np.abs(a.depth[both] - b.depth[both])) < 1e-3
        assert (seg_a == seg_b).mean() > 0.999, "segmentation holds the world's body ids"


def test_the_other_threads_run_while_the_child_renders() -> None:
    with sim_cell("process") as cell:
        cam = cell.cameras["top"]
        cam.read(timeout=5.0)  # the child has the scene now
        count, stop = [0], threading.Event()

        def spin() -> None:
            while not stop.is_set():
                count[0] += 1

        t = threading.Thread(target=spin)
        t.start()
        try:
            c0, t0 = count[0], time.perf_counter()
            time.sleep(0.3)
            idle_rate = (count[0] - c0) / (time.perf_counter() - t0)
            c0, t0 = count[0], time.perf_counter()
            for _ in range(3):
                cam.read(timeout=5.0)
            render_rate = (count[0] - c0) / (time.perf_counter() - t0)
        finally:
            stop.set()
            t.join()
    assert render_rate > 0.3 * idle_rate, f"a Python thread ran at {render_rate / idle_rate:.0%} of its pace during frames"


def test_bodies_added_later_are_rendered_and_a_dead_child_is_replaced() -> None:
    from sim_backends.scene import ObjectSpec

    with sim_cell("process") as cell:
        cam, world = cell.cameras["top"], world_of(cell)
        cam.read(timeout=5.0)
        body = world.place_object(ObjectSpec("late_cube", "box", (0.03, 0.03, 0.03), (1, 0, 1, 1), 0.1), (0.6, 0.2))
        cam.read(timeout=5.0)
        assert (cam.true_segmentation == body).sum() > 400, "the new cube shows in the next frame"
        world._renderer._proc.kill()
        world._renderer._proc.wait()
        again = cam.read(timeout=5.0)
        assert again.rgb.std() > 10 and (cam.true_segmentation == body).sum() > 400, "a new child renders the same world"


def test_a_child_that_dies_during_a_frame_is_a_connection_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess
    import sys

    from sim_backends import render_process

    with sim_cell("process") as cell:
        renderer = world_of(cell)._renderer
        renderer._proc.kill()
        renderer._proc.wait()
        popen = subprocess.Popen
        monkeypatch.setattr(render_process.subprocess, "Popen", lambda *_a, **kw: popen(
            [sys.executable, "-c", "import sys; sys.stdin.buffer.read(8)"], **kw))  # reads a request, dies without answering
        with pytest.raises(ConnectionLost, match="render process stopped"):
            cell.cameras["top"].read(timeout=5.0)


def test_an_unknown_render_mode_names_the_choices() -> None:
    with pytest.raises(ConfigError, match="render: 'gpu' must be 'inline' or 'process'"):
        with sim_cell("gpu"):
            pass
