"""Rendering the sim world in a child process, so a camera frame does not freeze the daemon.

pybullet holds Python's GIL for the whole of ``getCameraImage`` (about 140 ms for a 640x480
TinyRenderer frame here), and the world lock with it: done in the daemon's process, every
frame would stall the control loops (three periods at 20 Hz, a stale-state stop) and the
physics. With ``[sim] render = "process"`` the world sends a visual copy of its bodies to a
child ``python -m sim_backends.render_process`` once (again when bodies come or go), and for
each frame only the world pose of every visual shape; the child renders, and the parent
waits on a pipe with the GIL released.

Protocol on the child's stdin / stdout: pickled messages, each behind its 8-byte length.
``("scene", shapes)`` -> ``("ok",)``; ``("render", poses, width, height, view, projection)``
-> ``("frame", rgb, zbuf, seg)`` with ``seg`` holding the parent's body ids; any failure ->
``("error", message)``. The child exits at end of input.
"""

from __future__ import annotations

import logging
import pickle
import struct
import subprocess
import sys
import threading
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from drivers.errors import ConnectionLost

log = logging.getLogger(__name__)
Xyz = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class VisualShape:
    """One visual shape of a parent body: ``link`` -1 is the base; ``local`` is its pose in
    the link's frame (the base's: its inertial frame), as ``p.getVisualShapeData`` reports it; ``dimensions`` as there
    (box: full extents [m]; cylinder / capsule: length, radius; sphere: radius; mesh: scale)."""

    body: int
    link: int
    geometry: int
    dimensions: tuple[float, ...]
    mesh: str
    local: tuple[Xyz, Quat]
    rgba: tuple[float, float, float, float]


def visual_shapes(client: int) -> list[VisualShape]:
    """Every visual shape in the world, body by body."""
    out = []
    for i in range(p.getNumBodies(physicsClientId=client)):
        body = p.getBodyUniqueId(i, physicsClientId=client)
        for v in p.getVisualShapeData(body, physicsClientId=client):
            out.append(VisualShape(body, v[1], v[2], tuple(v[3]), v[4].decode(), (tuple(v[5]), tuple(v[6])), tuple(v[7])))
    return out


def shape_poses(client: int, shapes: list[VisualShape]) -> list[tuple[Xyz, Quat]]:
    """The world pose of each shape now: its link's URDF frame (the base's inertial frame, as
    ``p.getBasePositionAndOrientation`` gives it) times its local pose."""
    frames: dict[tuple[int, int], tuple[Xyz, Quat]] = {}
    for body in {s.body for s in shapes}:
        frames[body, -1] = p.getBasePositionAndOrientation(body, physicsClientId=client)
        links = sorted({s.link for s in shapes if s.body == body and s.link >= 0})
        if links:
            states = p.getLinkStates(body, links, computeForwardKinematics=True, physicsClientId=client)
            frames.update({(body, link): (st[4], st[5]) for link, st in zip(links, states)})
    return [p.multiplyTransforms(*frames[s.body, s.link], *s.local) for s in shapes]


def frame_arrays(image: tuple[Any, ...]) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32]]:
    """RGB, depth buffer and segmentation as (H, W[, 3]) arrays from ``p.getCameraImage``'s answer."""
    width, height, rgba, zbuf, seg = image
    rgb = np.asarray(rgba, np.uint8).reshape(height, width, 4)[:, :, :3].copy()
    return rgb, np.asarray(zbuf, np.float32).reshape(height, width), np.asarray(seg, np.int32).reshape(height, width)


class RenderProcess:
    """The parent's side: one child, one request at a time (a lock orders the callers). A child
    that died fails the frame it was asked for, and the next frame starts a new one."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._start()

    def _start(self) -> None:
        self._proc = subprocess.Popen([sys.executable, "-m", "sim_backends.render_process"], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE)
        self._shapes: list[VisualShape] = []

    def render(self, shapes: list[VisualShape], poses: list[tuple[Xyz, Quat]], width: int, height: int,
               view: list[float], projection: list[float]) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32]]:
        """RGB, OpenGL depth buffer and segmentation (parent body ids, -1 = none) of one frame."""
        with self._lock:
            if self._proc.poll() is not None:
                log.warning("the sim render process had exited (code %s); starting a new one", self._proc.returncode)
                self._start()
            if shapes != self._shapes:  # bodies came or went, or a colour changed
                self._ask(("scene", shapes))
                self._shapes = shapes
            _, rgb, zbuf, seg = self._ask(("render", poses, width, height, view, projection))
        return rgb, zbuf, seg

    def close(self) -> None:
        if self._proc.poll() is None:
            assert self._proc.stdin is not None
            self._proc.stdin.close()
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()

    def _ask(self, message: tuple[Any, ...]) -> tuple[Any, ...]:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        try:
            _send(self._proc.stdin, message)
            answer = _receive(self._proc.stdout)
        except (OSError, EOFError) as e:
            raise ConnectionLost(f"the sim render process stopped (exit code {self._proc.poll()}): {e}") from e
        if answer[0] == "error":
            raise ConnectionLost(f"the sim render process failed: {answer[1]}")
        return answer


def _send(stream: BinaryIO, message: tuple[Any, ...]) -> None:
    data = pickle.dumps(message, protocol=5)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def _receive(stream: BinaryIO) -> tuple[Any, ...]:
    header = stream.read(8)
    if len(header) < 8:
        raise EOFError("end of stream")
    size = struct.unpack("<Q", header)[0]
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("truncated message")
    return pickle.loads(data)


class _Mirror:
    """The child's side: a DIRECT client holding one static body per parent visual shape."""

    def __init__(self) -> None:
        self.client = p.connect(p.DIRECT)
        self.bodies: list[int] = []
        self.parent_of = np.full(1, -1, np.int32)  # child body id -> parent body id

    def load(self, shapes: list[VisualShape]) -> None:
        p.resetSimulation(physicsClientId=self.client)
        self.bodies = [self._body(s) for s in shapes]
        self.parent_of = np.full(max(self.bodies, default=0) + 2, -1, np.int32)
        for child, shape in zip(self.bodies, shapes):
            self.parent_of[child] = shape.body

    def _body(self, s: VisualShape) -> int:
        kw: dict[str, Any] = {"rgbaColor": s.rgba}
        if s.geometry == p.GEOM_BOX:
            kw["halfExtents"] = [d / 2 for d in s.dimensions[:3]]
        elif s.geometry in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
            kw["length"], kw["radius"] = s.dimensions[0], s.dimensions[1]
        elif s.geometry == p.GEOM_SPHERE:
            kw["radius"] = s.dimensions[0]
        elif s.geometry == p.GEOM_MESH:
            kw["fileName"], kw["meshScale"] = s.mesh, list(s.dimensions[:3])
        elif s.geometry == p.GEOM_PLANE:
            kw["planeNormal"] = [0, 0, 1]
        visual = p.createVisualShape(s.geometry, physicsClientId=self.client, **kw)
        return p.createMultiBody(0, -1, visual, physicsClientId=self.client)

    def render(self, poses: list[tuple[Xyz, Quat]], width: int, height: int, view: list[float],
               projection: list[float]) -> tuple[str, NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32]]:
        for body, (xyz, quat) in zip(self.bodies, poses):
            p.resetBasePositionAndOrientation(body, xyz, quat, physicsClientId=self.client)
        image = p.getCameraImage(width, height, viewMatrix=view, projectionMatrix=projection,
                                 renderer=p.ER_TINY_RENDERER, physicsClientId=self.client)
        rgb, zbuf, seg = frame_arrays(image)
        parent = np.where(seg >= 0, self.parent_of[np.clip(seg, 0, len(self.parent_of) - 1)], -1).astype(np.int32)
        return "frame", rgb, zbuf, parent


def main() -> int:
    mirror = _Mirror()
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    while True:
        try:
            message = _receive(stdin)
        except EOFError:
            return 0
        try:
            if message[0] == "scene":
                mirror.load(message[1])
                _send(stdout, ("ok",))
            else:
                _send(stdout, mirror.render(*message[1:]))
        except Exception as e:  # the parent raises it as ConnectionLost with this text
            _send(stdout, ("error", f"{type(e).__name__}: {e}"))


if __name__ == "__main__":
    sys.exit(main())
