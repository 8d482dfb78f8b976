"""The shared pybullet world of a sim cell, its clock, and its ground truth.

One ``SimWorld`` per cell (kept in the cell context under ``"sim.world"``); its arms and
cameras open it on connect and release it on close.

Two ways to run time:
- default: time advances only when someone sleeps on the ``SimClock`` (the cell's clock) or
  an arm blocks in stop / gripper, in whole physics steps: faster than real time.
- ``realtime = true``: a physics thread steps on wall-clock deadlines, like hardware that
  moves whether or not anyone watches; the cell keeps the wall clock and device timestamps
  are on it.

Cameras render through ``SimWorld.render``: in this process under the world lock (default), or
with ``render = "process"`` in a child process that mirrors the world's visual shapes
(``sim_backends.render_process``), so the physics and every other thread go on meanwhile.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from drivers.cell import Cell, CellContext
from drivers.clock import request_realtime
from drivers.config import build_device_config, DeviceSpec
from drivers.errors import ConfigError, ConnectionLost
from drivers.poses import Pose, make_pose, quat_to_matrix
from sim_backends.render_process import RenderProcess, frame_arrays, shape_poses, visual_shapes
from sim_backends.scene import ObjectSpec, Scene, build_tabletop, place_object

log = logging.getLogger(__name__)
WORLD_KEY = "sim.world"
PHYSICS_PRIORITY = 25  # SCHED_FIFO; control loops run at 20
MAX_CATCH_UP_S = 0.15  # further behind than the control loop's default stale-state limit (3 periods at 20 Hz), drop the backlog


@dataclass(frozen=True)
class SimWorldConfig:
    """The ``[sim]`` section: ``seed`` picks the layout; physics at ``physics_hz`` [Hz]."""

    seed: int = 0
    scene: str = "tabletop"
    objects: int = 4
    distractors: int = 2
    drawer: bool = True
    physics_hz: float = 240.0
    solver_iterations: int = 80
    realtime: bool = False
    render: str = "inline"

    def __post_init__(self) -> None:
        if self.render not in ("inline", "process"):
            raise ConfigError(f"render: '{self.render}' must be 'inline' or 'process'")
        if self.scene not in ("tabletop", "empty"):
            raise ConfigError(f"scene: '{self.scene}' is not a sim scene (tabletop, empty)")
        if self.physics_hz < 240:
            raise ConfigError(f"physics_hz: {self.physics_hz} is below 240 Hz, too coarse for grasping")
        if not 0 <= self.objects <= 6 or not 0 <= self.distractors <= 6:
            raise ConfigError(f"objects / distractors: {self.objects} / {self.distractors} must be 0..6")


class SimWorld:
    """A headless (DIRECT) pybullet world. Thread-safe: one lock guards the client."""

    def __init__(self, config: SimWorldConfig):
        self.config = config
        self.dt = 1.0 / config.physics_hz
        self.lock = threading.RLock()
        self.client = -1
        self.scene: Scene | None = None
        self._users = 0
        self._steps = 0
        self._wall_start = 0.0
        self._stepper: threading.Thread | None = None
        self._stop_stepper = threading.Event()
        self._renderer: RenderProcess | None = None

    @classmethod
    def of(cls, context: CellContext) -> "SimWorld":
        """The world of this cell, made on first use from its ``[sim]`` section."""
        def make() -> "SimWorld":
            spec = DeviceSpec("section", "sim", "sim", context.section("sim"))
            world = cls(build_device_config(SimWorldConfig, spec, context.config.source))
            if not world.config.realtime:
                context.provide_clock(SimClock(world), owner="sim")
            return world
        return context.shared(WORLD_KEY, make)

    @property
    def time(self) -> float:
        """Simulated time [s] since the world opened."""
        return self._steps * self.dt

    def stamp(self) -> float:
        """Timestamp [s] for device readings, on the cell's clock (sim time, or wall time)."""
        return self._wall_start + self.time if self.config.realtime else self.time

    @property
    def is_open(self) -> bool:
        return self.client >= 0

    def acquire(self) -> None:
        """Open the world (first user builds the scene)."""
        with self.lock:
            if self._users == 0:
                self._open()
            self._users += 1

    def release(self) -> None:
        """Drop one user; the last one disconnects pybullet."""
        with self.lock:
            self._users = max(0, self._users - 1)
            last = self._users == 0 and self.client >= 0
        if last:
            self._stop_stepper.set()
            if self._stepper is not None:
                self._stepper.join()
            with self.lock:
                p.disconnect(self.client)
                self.client, self.scene, self._stepper = -1, None, None
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None

    def _open(self) -> None:
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise ConnectionLost("pybullet could not open a DIRECT physics client")
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSolverIterations=self.config.solver_iterations, physicsClientId=self.client)
        self._steps, self._wall_start = 0, time.monotonic()
        if self.config.scene == "tabletop":
            self.scene = build_tabletop(self.client, self.config.seed, n_objects=self.config.objects,
                                        n_distractors=self.config.distractors, drawer=self.config.drawer)
        else:
            self.scene = build_tabletop(self.client, self.config.seed, n_objects=0, n_distractors=0, drawer=False)
        for _ in range(int(0.3 / self.dt)):  # let the objects settle on the table
            p.stepSimulation(physicsClientId=self.client)
        self._steps, self._wall_start = 0, time.monotonic()
        if self.config.render == "process":
            self._renderer = RenderProcess()
        if self.config.realtime:
            self._stop_stepper.clear()
            self._stepper = threading.Thread(target=self._step_in_real_time, name="sim-physics", daemon=True)
            self._stepper.start()
        log.info("sim world open: seed %d, %d objects%s", self.config.seed, len(self.scene.objects),
                 ", real time" if self.config.realtime else "")

    def _step_in_real_time(self) -> None:
        """Physics thread: one step per ``dt`` on absolute wall-clock deadlines, at a real-time
        priority above the control loops' where Linux grants one (the sim stands in for hardware,
        which never waits for the software that drives it)."""
        refused = request_realtime(PHYSICS_PRIORITY)
        if refused is not None:
            log.info("sim physics runs without real-time priority (%s)", refused)
        while not self._stop_stepper.is_set():
            delay = self._wall_start + (self._steps + 1) * self.dt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif -delay > MAX_CATCH_UP_S:
                self._drop_backlog(-delay)
            with self.lock:
                if self.client < 0:
                    return
                p.stepSimulation(physicsClientId=self.client)
                self._steps += 1

    def _drop_backlog(self, lag: float) -> None:
        """Resume from now after a long stall (another thread held the GIL or the world lock,
        e.g. loading a URDF): stepping through the backlog would hand out readings older than
        the control loop's stale-state limit until it caught up. Lags within that limit
        (threads taking turns on the GIL) are caught up, so the arm keeps pace with its
        setpoints."""
        self._wall_start += lag
        log.debug("sim physics was %.3f s behind wall time; resuming from now", lag)

    def render(self, width: int, height: int, view: list[float], projection: list[float],
               who: str) -> tuple[float, NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32]]:
        """One TinyRenderer frame: (timestamp [s] of the world state it shows, RGB, OpenGL depth
        buffer 0..1, segmentation by body id with -1 = nothing); column-major GL matrices."""
        if self._renderer is None:
            with self.lock:
                client = self.require_open(who)
                t = self.stamp()
                image = p.getCameraImage(width, height, viewMatrix=view, projectionMatrix=projection,
                                         renderer=p.ER_TINY_RENDERER, physicsClientId=client)
            return (t, *frame_arrays(image))
        with self.lock:
            client = self.require_open(who)
            t = self.stamp()
            shapes = visual_shapes(client)
            poses = shape_poses(client, shapes)
        return (t, *self._renderer.render(shapes, poses, width, height, view, projection))

    def require_open(self, who: str) -> int:
        if self.client < 0:
            raise ConnectionLost(f"{who}: the sim world is not open (connect the device first)")
        return self.client

    def advance_to(self, t: float) -> None:
        """Return once sim time reaches ``t``: step there now, or (realtime) wait for the
        physics thread."""
        if self.config.realtime:
            while (left := t - self.time) > 1e-9:  # read once: the physics thread moves it on meanwhile
                self.require_open("sim clock")
                time.sleep(min(self.dt, left))
            return
        with self.lock:
            client = self.require_open("sim clock")
            n = int(np.ceil((t - self.time) / self.dt - 1e-9))
            for _ in range(max(0, n)):
                p.stepSimulation(physicsClientId=client)
                self._steps += 1

    def settle(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time."""
        self.advance_to(self.time + seconds)

    # -- ground truth (tests and benchmarks only; a real cell cannot know these) ---------
    def body_pose(self, body: int) -> Pose:
        """World pose of a body's base."""
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.require_open("ground truth"))
        return make_pose(quat_to_matrix(quat), pos)

    def object_poses(self) -> dict[str, Pose]:
        """World poses of every named object."""
        return {name: self.body_pose(b) for name, b in (self.scene.objects if self.scene else {}).items()}

    def drawer_opening(self) -> float:
        """How far the drawer is open [m] (0 = closed)."""
        if self.scene is None or self.scene.drawer is None:
            raise ConfigError("this sim scene has no drawer")
        return float(p.getJointState(self.scene.drawer, 0, physicsClientId=self.client)[0])

    def place_object(self, spec: ObjectSpec, xy: tuple[float, float], yaw: float = 0.0, settle: float = 0.2) -> int:
        """Put a named object on the table (task set-up), and let it settle [s]."""
        with self.lock:
            if self.scene is None:
                raise ConfigError("the sim world is not open")
            body = place_object(self.require_open("place_object"), self.scene, spec, xy, yaw)
        self.settle(settle)
        return body

    def set_drawer(self, opening: float) -> None:
        """Set the drawer's opening [m] directly (task set-up)."""
        if self.scene is None or self.scene.drawer is None:
            raise ConfigError("this sim scene has no drawer")
        with self.lock:
            p.resetJointState(self.scene.drawer, 0, opening, physicsClientId=self.client)

    def add_body(self, **kwargs: Any) -> int:
        """Load a URDF into the world (``p.loadURDF`` keyword arguments)."""
        with self.lock:
            return p.loadURDF(physicsClientId=self.require_open("add_body"), **kwargs)


class SimClock:
    """The cell clock of a sim cell: sleeping advances the physics."""

    def __init__(self, world: SimWorld):
        self.world = world

    def now(self) -> float:
        return self.world.time

    def sleep_until(self, t: float) -> None:
        self.world.advance_to(t)


def world_of(cell: Cell) -> SimWorld:
    """The sim world behind a cell, for ground truth in tests and benchmarks."""
    world = cell.context.lookup(WORLD_KEY)
    if world is None:
        raise ConfigError(f"cell {cell.name} has no sim devices")
    return world
