"""Starts the rovid daemon as a real subprocess on loopback and talks to it with real Zenoh sessions."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import zenoh

import rovid.daemon_process
from rovid.client import ask
from rovid.zenoh_config import zenoh_config


class DaemonProcess(rovid.daemon_process.DaemonProcess):
    """``rovid --backend sim`` on loopback with a test session talking to it.

    ``client_config`` makes the test session's zenoh config from the daemon's endpoint
    (default: peer, connect to it, multicast off); the other arguments are the base class's."""

    def __init__(self, tmp: Path, *extra: str, journal: Path | None = None, env: dict[str, str] | None = None,
                 client_config: Callable[[str], zenoh.Config] | None = None, protocol: str = "tcp"):
        super().__init__(tmp, *extra, journal=journal, env=env, protocol=protocol)
        self.client_config = client_config
        self.session: zenoh.Session | None = None

    def start(self, timeout: float = 60.0) -> "DaemonProcess":
        self.session = zenoh.open(self.client_config(self.endpoint) if self.client_config else zenoh_config(connect=[self.endpoint]))
        self.launch(self.session, timeout)
        return self

    def query(self, key: str, payload: bytes | None = None, encoding: zenoh.Encoding | None = None,
              attachment: dict[str, Any] | bytes | None = None, timeout: float = 15.0) -> zenoh.Sample:
        if self.session is None:
            raise RuntimeError("the daemon harness is not started")
        return ask(self.session, f"rovi/sim/{key}", payload=payload, encoding=encoding, attachment=attachment, timeout=timeout)

    def json(self, key: str, **kw: Any) -> dict[str, Any]:
        return json.loads(self.query(key, **kw).payload.to_bytes())

    def submit(self, png: bytes, **attachment: Any) -> dict[str, Any]:
        return self.json("jobs/submit", payload=png, encoding=zenoh.Encoding.IMAGE_PNG, attachment={"camera": "top", **attachment})

    def wait_state(self, job_id: str, states: tuple[str, ...], timeout: float = 120.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            record = self.json(f"jobs/{job_id}")
            if record.get("state") in states:
                return record
            time.sleep(0.2)
        raise TimeoutError(f"job {job_id} not in {states} after {timeout} s: {record}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> float:
        """Close the test session and signal the daemon; returns how long it took to exit [s]."""
        if self.session is not None:
            self.session.close()
            self.session = None
        return self.terminate(sig, timeout)


def sketch_on_sim(object_name: str | None = None, shift: float = 0.12, config: str | None = None) -> tuple[bytes, str, np.ndarray]:
    """A PNG sketch, drawn on the top view of the sim cell (``config``: its cell file, default the
    single-arm one), moving an object ``shift`` m sideways towards y = 0 (away from it when
    negative); also the object's name and its goal (world xy). Uses the same seeded layout the
    daemon builds."""
    import cv2

    from drivers.poses import invert
    from rovid.backends import build_cell, resolve_config
    from rovid.sketch_synth import ArrowSpec, DrawOptions, Style, draw_sketch
    from sim_backends.world import world_of

    cell = build_cell(resolve_config("sim", config))
    with cell:
        world, cam = world_of(cell), cell.cameras["top"]
        poses = world.object_poses()
        name = object_name or next(n for n in ("orange_box", "blue_block", "green_sponge") if n in poses)
        T = poses[name]
        k = cam.intrinsics

        def px(p: np.ndarray) -> tuple[float, float]:
            pc = invert(cam.T_world_camera) @ np.array([*p, 1.0])
            return (k.fx * pc[0] / pc[2] + k.cx + 0.5, k.fy * pc[1] / pc[2] + k.cy + 0.5)

        goal = T[:3, 3] + [0, shift if T[1, 3] < 0 else -shift, 0]
        goal[2] = 0.0
        background = np.full((k.height, k.width, 3), (170, 125, 85), np.uint8)  # a tablet's view of the table
        sketch = draw_sketch(background, [[ArrowSpec(px(T[:3, 3] + [0, 0, 0.02]), px(goal))]],
                             DrawOptions(style=Style.GEOMETRIC, stroke_width_px=5))
    ok, png = cv2.imencode(".png", cv2.cvtColor(sketch.image, cv2.COLOR_RGB2BGR))
    return png.tobytes(), name, goal[:2]
