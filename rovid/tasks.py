"""The sim task suite: eleven-plus seeded tasks mirroring the paper's, with ground-truth checks.

Each task builds its scene on the sim cell, draws its RoVI sketch on the top camera's view
with ``sketch_synth`` (pixels placed from the ground truth: on objects, on free table), runs
the whole VIEW pipeline on the composited image, and checks the outcome from the simulator.
Points are in the first arm's base frame (= the sim world frame), metres.
"""

from __future__ import annotations

import logging
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from drivers.cell import Cell
from drivers.poses import invert
from rovid.backends import build_cell, resolve_config
from rovid.geometry import CameraView
from rovid.pipeline import JobResult, Pipeline
from rovid.sketch_synth import ArrowSpec, CircleSpec, DrawOptions, Style, SymbolSpec, draw_sketch
from sim_backends.scene import ObjectSpec
from sim_backends.world import SimWorld, world_of

log = logging.getLogger(__name__)
Vec = np.ndarray


@dataclass
class TaskEnv:
    """What a task sees while it sets up and checks: the cell, its sim world (ground truth),
    the view the sketch is drawn on, a seeded generator, and notes for the check."""

    cell: Cell
    world: SimWorld
    rng: np.random.Generator
    view: CameraView | None = None
    notes: dict[str, Any] = field(default_factory=dict)

    def pose(self, name: str) -> np.ndarray:
        """T_world_object of a named object."""
        return self.world.object_poses()[name]

    def xy(self, name: str) -> Vec:
        return self.pose(name)[:2, 3].copy()

    def px(self, p: Vec) -> tuple[float, float]:
        """Sketch pixel (corner origin) of a world point (3-vector, or xy on the table)."""
        p = np.asarray(p, float)
        p3 = p if p.shape == (3,) else np.array([p[0], p[1], 0.0])
        if self.view is None:
            raise RuntimeError("the view is not captured yet")
        u, v = self.view.project(p3)
        return (u + 0.5, v + 0.5)

    def top(self, name: str) -> Vec:
        """The centre of an object's top face."""
        spec = self.notes["specs"][name]
        T = self.pose(name)
        h = 2 * spec.size[2] if spec.shape == "box" else spec.size[1]
        return T[:3, 3] + [0, 0, h / 2]

    def place(self, spec: ObjectSpec, xy: Vec, yaw: float | None = None) -> None:
        self.notes.setdefault("specs", {})[spec.name] = spec
        self.world.place_object(spec, (float(xy[0]), float(xy[1])), float(self.rng.uniform(-0.6, 0.6) if yaw is None else yaw))

    def yaw(self, name: str) -> float:
        R = self.pose(name)[:3, :3]
        return float(np.arctan2(R[1, 0], R[0, 0]))


@dataclass(frozen=True)
class Outcome:
    success: bool
    final_error_mm: float
    detail: str


@dataclass(frozen=True)
class SimTask:
    """A task: its name and description, the shipped cell it runs on, its scene ``[sim]``
    section, ``setup`` (place objects), ``sketch`` (the symbols per step, pixels) and ``check``."""

    name: str
    description: str
    setup: Callable[[TaskEnv], None]
    sketch: Callable[[TaskEnv], list[list[SymbolSpec]]]
    check: Callable[[TaskEnv], Outcome]
    cell: str = "xarm6"
    drawer: bool = False


def box(name: str, rgba: tuple[float, ...], half: tuple[float, float, float] = (0.02, 0.02, 0.02), mass: float = 0.08) -> ObjectSpec:
    return ObjectSpec(name, "box", half, (*rgba[:3], 1.0), mass)


RED, YELLOW, ORANGE, PURPLE, GREY, WHITE = (0.85, 0.12, 0.1), (0.95, 0.8, 0.1), (0.95, 0.5, 0.1), (0.55, 0.25, 0.7), (0.6, 0.6, 0.6), (0.9, 0.9, 0.85)


def _spot(env: TaskEnv, x: tuple[float, float] = (0.3, 0.55), y: tuple[float, float] = (-0.22, 0.22),
          away: list[Vec] | None = None, gap: float = 0.1) -> Vec:
    for _ in range(500):
        p = np.array([env.rng.uniform(*x), env.rng.uniform(*y)])
        if all(np.linalg.norm(p - a) >= gap for a in away or []):
            return p
    raise RuntimeError("no free spot for the task layout")


def _moved_to(env: TaskEnv, name: str, goal: Vec, tol: float) -> Outcome:
    err = float(np.linalg.norm(env.xy(name) - goal))
    upright = env.pose(name)[2, 2] > 0.9
    return Outcome(err <= tol and upright, err * 1000, f"{name} {err * 1000:.0f} mm from the goal{'' if upright else ', toppled'}")


# -- the tasks ------------------------------------------------------------------------------
def _move_setup(env: TaskEnv) -> None:
    a = _spot(env, x=(0.32, 0.45))
    goal = _spot(env, away=[a], gap=0.15)
    env.place(box("red_cube", RED), a)
    env.place(box("grey_block", GREY, (0.015, 0.03, 0.02)), _spot(env, away=[a, goal], gap=0.1))
    env.notes["goal"] = goal


MOVE_TO_SPOT = SimTask(
    "move_to_spot", "Move the red cube to the spot the arrow's head marks.",
    _move_setup,
    lambda env: [[ArrowSpec(env.px(env.top("red_cube")), env.px(env.notes["goal"]), bend=float(env.rng.uniform(-0.15, 0.15)),
                            tail_marker=str(env.rng.choice(["none", "ring", "dot"])))]],
    lambda env: _moved_to(env, "red_cube", env.notes["goal"], 0.03),
)


def _near_below_setup(env: TaskEnv) -> None:
    b = _spot(env, x=(0.4, 0.5), y=(-0.15, 0.15))
    a = _spot(env, x=(0.3, 0.55), away=[b], gap=0.14)
    env.place(box("yellow_block", YELLOW, (0.02, 0.02, 0.025)), a)
    env.place(box("purple_box", PURPLE, (0.025, 0.025, 0.03)), b)
    env.notes["goal"] = b + [-0.08, 0.0]  # "below" in the top view is towards the robot (-x)


NEAR_BELOW = SimTask(
    "move_near_below", "Move the yellow block close to the purple box, just below it in the image.",
    _near_below_setup,
    lambda env: [[ArrowSpec(env.px(env.top("yellow_block")), env.px(env.notes["goal"]), bend=0.1)]],
    lambda env: _near_below_check(env),
)


def _near_below_check(env: TaskEnv) -> Outcome:
    a, b = env.xy("yellow_block"), env.xy("purple_box")
    d = float(np.linalg.norm(a - b))
    below = a[0] < b[0] - 0.03
    err = float(np.linalg.norm(a - env.notes["goal"]))
    return Outcome(d < 0.13 and below, err * 1000, f"{d * 1000:.0f} mm from the purple box, {'below' if below else 'not below'} it")


def _lookalike_setup(env: TaskEnv) -> None:
    spots: list[Vec] = []
    for k in range(3):
        spots.append(_spot(env, x=(0.3, 0.52), away=spots, gap=0.09))
        env.place(box(f"cube_{k}", ORANGE), spots[-1])
    env.notes["chosen"] = f"cube_{int(env.rng.integers(3))}"
    env.notes["start"] = {f"cube_{k}": env.pose(f"cube_{k}")[:3, 3].copy() for k in range(3)}


def _lookalike_check(env: TaskEnv) -> Outcome:
    chosen = env.notes["chosen"]
    rise = env.pose(chosen)[2, 3] - env.notes["start"][chosen][2]
    others = max(np.linalg.norm(env.pose(n)[:3, 3] - p) for n, p in env.notes["start"].items() if n != chosen)
    ok = rise > 0.05 and others < 0.01
    return Outcome(ok, 0.0 if ok else 100.0, f"{chosen} lifted {rise * 1000:.0f} mm, others moved {others * 1000:.0f} mm")


PICK_LOOKALIKE = SimTask(
    "pick_lookalike", "Three identical orange cubes: pick up the circled one.",
    _lookalike_setup,
    lambda env: [[CircleSpec(env.px(env.top(env.notes["chosen"])), radius=float(env.rng.uniform(28, 40)))]],
    _lookalike_check,
)


def _curve_setup(env: TaskEnv) -> None:
    y0 = float(env.rng.choice([-1, 1])) * 0.17
    a, goal = np.array([0.42, y0]), np.array([0.42, -y0])
    env.place(box("red_cube", RED), a)
    for k, dx in enumerate((-0.1, 0.1)):
        env.place(ObjectSpec(f"obstacle_{k}", "cylinder", (0.022, 0.1), (*WHITE, 1), 0.3), np.array([0.42 + dx, 0.0]), 0.0)
    env.notes.update(goal=goal, obstacles={f"obstacle_{k}": env.pose(f"obstacle_{k}")[:3, 3].copy() for k in range(2)})


def _curve_sketch(env: TaskEnv) -> list[list[SymbolSpec]]:
    bend = float(env.rng.uniform(0.05, 0.09) * env.rng.choice([-1, 1]))  # a curve that still threads the gap
    return [[ArrowSpec(env.px(env.top("red_cube")), env.px(env.notes["goal"]), bend=bend)]]


def _curve_check(env: TaskEnv) -> Outcome:
    out = _moved_to(env, "red_cube", env.notes["goal"], 0.03)
    bumped = max(np.linalg.norm(env.pose(n)[:3, 3] - p) for n, p in env.notes["obstacles"].items())
    return Outcome(out.success and bumped < 0.01, out.final_error_mm, f"{out.detail}; obstacles moved {bumped * 1000:.0f} mm")


CURVED_PATH = SimTask(
    "curved_path", "Carry the red cube along a curved arrow between two tall obstacles without touching them.",
    _curve_setup, _curve_sketch, _curve_check,
)


def _rotate_setup(env: TaskEnv) -> None:
    env.place(box("blue_bar", (0.1, 0.3, 0.85), (0.015, 0.035, 0.02)), _spot(env, x=(0.35, 0.5), y=(-0.15, 0.15)), 0.0)
    env.notes["angle"] = float(env.rng.choice([-1, 1]) * env.rng.uniform(np.radians(60), np.radians(100)))
    env.notes["yaw0"] = env.yaw("blue_bar")


def _rotate_check(env: TaskEnv) -> Outcome:
    turned = (env.yaw("blue_bar") - env.notes["yaw0"] + np.pi) % (2 * np.pi) - np.pi
    err = abs(np.degrees(turned - env.notes["angle"]))
    err = min(err, abs(180 - err))  # a bar looks the same turned by 180 deg
    return Outcome(err < 15, err, f"turned {np.degrees(turned):.0f} deg, drawn {np.degrees(env.notes['angle']):.0f} deg")


ROTATE = SimTask(
    "rotate_object", "Rotate the blue bar about its centre by the angle the curved arrow shows.",
    _rotate_setup,
    # sketch_synth's rotation_deg is clockwise on screen; the top view maps (world x, y) to (image down,
    # right), so a counter-clockwise turn seen from above is counter-clockwise on screen too.
    lambda env: [[CircleSpec(env.px(env.top("blue_bar")), radius=34.0, rotation_deg=-float(np.degrees(env.notes["angle"])))]],
    _rotate_check,
)


def _drawer_handle(env: TaskEnv) -> Vec:
    """The top of the drawer handle's bar, world frame."""
    import pybullet as p

    link = p.getLinkState(env.world.scene.drawer, 0, physicsClientId=env.world.client)
    return np.array(link[4]) + [-0.1 - 0.055, 0.0, 0.03 + 0.008]


def _open_setup(env: TaskEnv) -> None:
    env.notes["distance"] = float(env.rng.uniform(0.1, 0.14))


OPEN_DRAWER = SimTask(
    "open_drawer", "Pull the drawer open along the arrow drawn from its handle.",
    _open_setup,
    lambda env: [[ArrowSpec(env.px(_drawer_handle(env)), env.px(_drawer_handle(env)[:2] - [env.notes["distance"], 0]))]],
    lambda env: Outcome(env.world.drawer_opening() >= 0.08, abs(env.world.drawer_opening() - env.notes["distance"]) * 1000,
                        f"drawer open {env.world.drawer_opening() * 1000:.0f} mm"),
    drawer=True,
)


def _close_setup(env: TaskEnv) -> None:
    env.world.set_drawer(float(env.rng.uniform(0.12, 0.16)))
    env.world.settle(0.2)


CLOSE_DRAWER = SimTask(
    "close_drawer", "Push the open drawer shut along the arrow drawn from its handle into the cabinet.",
    _close_setup,
    lambda env: [[ArrowSpec(env.px(_drawer_handle(env)), env.px(_drawer_handle(env)[:2] + [env.world.drawer_opening(), 0]))]],
    lambda env: Outcome(env.world.drawer_opening() <= 0.02, env.world.drawer_opening() * 1000,
                        f"drawer open {env.world.drawer_opening() * 1000:.0f} mm"),
    drawer=True,
)


def _drawer_place_setup(env: TaskEnv) -> None:
    env.place(box("red_cube", RED, (0.018, 0.018, 0.018)), _spot(env, x=(0.32, 0.45), y=(-0.2, 0.05)))
    env.notes["distance"] = 0.14


def _drawer_place_sketch(env: TaskEnv) -> list[list[SymbolSpec]]:
    handle = _drawer_handle(env)
    # the middle of the part of the drawer that will stick out of the cabinet once it is open
    # (the handle bar is 0.055 m before the front panel, the cabinet's front 0.045 m behind it)
    exposed_front, cabinet_front = handle[0] + 0.055 - env.notes["distance"], handle[0] + 0.045
    inside = np.array([(exposed_front + cabinet_front) / 2, handle[1]])
    return [[ArrowSpec(env.px(handle), env.px(handle[:2] - [env.notes["distance"], 0]))],
            [ArrowSpec(env.px(env.top("red_cube")), env.px(inside), bend=0.1)]]


def _drawer_place_check(env: TaskEnv) -> Outcome:
    import pybullet as p

    link = np.array(p.getLinkState(env.world.scene.drawer, 0, physicsClientId=env.world.client)[4])
    cube = env.pose("red_cube")[:3, 3]
    inside = abs(cube[0] - link[0]) < 0.09 and abs(cube[1] - link[1]) < 0.08 and cube[2] < 0.09
    err = float(np.linalg.norm(cube[:2] - link[:2]))
    return Outcome(env.world.drawer_opening() >= 0.08 and inside, err * 1000,
                   f"drawer {env.world.drawer_opening() * 1000:.0f} mm open, cube {'inside' if inside else 'outside'}")


DRAWER_THEN_PLACE = SimTask(
    "drawer_then_place", "Two steps: green opens the drawer, blue puts the red cube inside it.",
    _drawer_place_setup, _drawer_place_sketch, _drawer_place_check, drawer=True,
)


def _three_setup(env: TaskEnv) -> None:
    taken: list[Vec] = []
    goals = []
    for name, rgba in (("red_cube", RED), ("yellow_cube", YELLOW), ("purple_cube", PURPLE)):
        taken.append(_spot(env, x=(0.3, 0.55), away=taken, gap=0.1))
        env.place(box(name, rgba), taken[-1])
    for _ in range(200):  # people draw the three arrows without crossing them
        goals = []
        for _ in range(3):
            goals.append(_spot(env, x=(0.3, 0.55), away=taken + goals, gap=0.1))
        if not any(_cross(taken[i], goals[i], taken[j], goals[j]) for i in range(3) for j in range(i + 1, 3)):
            break
    env.notes["goals"] = goals


def _cross(a: Vec, b: Vec, c: Vec, d: Vec, margin: float = 0.03) -> bool:
    """Whether segments ab and cd pass within ``margin`` [m] of each other."""
    def dist(p: Vec, q0: Vec, q1: Vec) -> float:
        t = np.clip((p - q0) @ (q1 - q0) / max((q1 - q0) @ (q1 - q0), 1e-12), 0, 1)
        return float(np.linalg.norm(q0 + t * (q1 - q0) - p))
    def orient(p: Vec, q: Vec, r: Vec) -> float:
        return float(np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])))
    if orient(a, b, c) != orient(a, b, d) and orient(c, d, a) != orient(c, d, b):
        return True
    return min(dist(a, c, d), dist(b, c, d), dist(c, a, b), dist(d, a, b)) < margin


THREE_STEPS = SimTask(
    "three_steps", "Three steps in green, blue and pink: move the red, yellow and purple cubes to their drawn spots in order.",
    _three_setup,
    lambda env: [[ArrowSpec(env.px(env.top(n)), env.px(g))] for n, g in zip(("red_cube", "yellow_cube", "purple_cube"), env.notes["goals"])],
    lambda env: _all_moved(env, ("red_cube", "yellow_cube", "purple_cube"), env.notes["goals"]),
)


def _all_moved(env: TaskEnv, names: tuple[str, ...], goals: list[Vec]) -> Outcome:
    outs = [_moved_to(env, n, g, 0.03) for n, g in zip(names, goals)]
    return Outcome(all(o.success for o in outs), float(np.mean([o.final_error_mm for o in outs])), "; ".join(o.detail for o in outs))


def _clutter(env: TaskEnv, keep: list[Vec], n: int = 5) -> None:
    colours = (GREY, WHITE, (0.3, 0.2, 0.1), (0.1, 0.5, 0.5), YELLOW, (0.2, 0.7, 0.25))
    for k in range(n):
        xy = _spot(env, x=(0.28, 0.58), y=(-0.28, 0.28), away=keep, gap=0.09)
        keep.append(xy)
        half = tuple(env.rng.uniform(0.012, 0.025, 3))
        env.place(box(f"clutter_{k}", colours[k % len(colours)], half, 0.05), xy)


def _simpler_near_setup(env: TaskEnv) -> None:
    a = _spot(env, x=(0.3, 0.5))
    b = _spot(env, x=(0.3, 0.55), away=[a], gap=0.18)
    env.place(ObjectSpec("coke_can", "cylinder", (0.025, 0.09), (0.8, 0.1, 0.1, 1), 0.12), a)
    env.place(box("sponge", (0.2, 0.7, 0.25), (0.03, 0.045, 0.015), 0.04), b)
    goal = b + (a - b) / np.linalg.norm(a - b) * 0.09
    env.notes["goal"] = goal
    _clutter(env, [a, b, goal])


SIMPLER_MOVE_NEAR = SimTask(
    "simpler_move_near", "SIMPLER-style clutter: move the can next to the sponge.",
    _simpler_near_setup,
    lambda env: [[ArrowSpec(env.px(env.top("coke_can")), env.px(env.notes["goal"]), bend=0.05)]],
    lambda env: _moved_to(env, "coke_can", env.notes["goal"], 0.04),
)


def _simpler_pick_setup(env: TaskEnv) -> None:
    a = _spot(env, x=(0.33, 0.5))
    env.place(ObjectSpec("coke_can", "cylinder", (0.025, 0.09), (0.8, 0.1, 0.1, 1), 0.12), a)
    env.notes["z0"] = env.pose("coke_can")[2, 3]
    _clutter(env, [a], n=6)


SIMPLER_PICK_CAN = SimTask(
    "simpler_pick_can", "SIMPLER-style clutter: pick up the circled can.",
    _simpler_pick_setup,
    lambda env: [[CircleSpec(env.px(env.top("coke_can")), radius=36.0)]],
    lambda env: Outcome(env.pose("coke_can")[2, 3] - env.notes["z0"] > 0.05, 0.0,
                        f"can lifted {(env.pose('coke_can')[2, 3] - env.notes['z0']) * 1000:.0f} mm"),
)


def _dual_setup(env: TaskEnv) -> None:
    a, ga = np.array([0.38, 0.0 + env.rng.uniform(-0.05, 0.05)]), np.array([0.45, -0.2])
    b, gb = np.array([0.38, 0.33 + env.rng.uniform(-0.04, 0.04)]), np.array([0.5, 0.5])
    env.place(box("red_cube", RED), a)
    env.place(box("yellow_cube", YELLOW), b)
    env.notes["goals"] = [ga, gb]


DUAL_ARM = SimTask(
    "dual_arm", "Dual-arm cell: arm 1 (xArm6) moves the red cube, arm 2 (UR5) the yellow one, as the digits say.",
    _dual_setup,
    lambda env: [[ArrowSpec(env.px(env.top("red_cube")), env.px(env.notes["goals"][0]), arm=1)],
                 [ArrowSpec(env.px(env.top("yellow_cube")), env.px(env.notes["goals"][1]), arm=2)]],
    lambda env: _all_moved(env, ("red_cube", "yellow_cube"), env.notes["goals"]),
    cell="dual",
)

TASKS: dict[str, SimTask] = {t.name: t for t in (
    MOVE_TO_SPOT, NEAR_BELOW, PICK_LOOKALIKE, CURVED_PATH, ROTATE, OPEN_DRAWER, CLOSE_DRAWER,
    DRAWER_THEN_PLACE, THREE_STEPS, SIMPLER_MOVE_NEAR, SIMPLER_PICK_CAN, DUAL_ARM,
)}


@dataclass
class TaskRun:
    """One trial: the task, its outcome, the job result, the sketch image and timings."""

    task: SimTask
    seed: int
    style: Style
    outcome: Outcome
    result: JobResult
    sketch: np.ndarray
    path_error_mm: float
    seconds: float


def run_task(task: SimTask, seed: int = 0, style: Style = Style.GEOMETRIC) -> TaskRun:
    """Set up, draw, run the pipeline, check."""
    t0 = time.perf_counter()
    config = resolve_config("sim", None, task.cell)
    config.sections["sim"].update(seed=seed, scene="tabletop", objects=0, distractors=0, drawer=task.drawer)
    cell = build_cell(config)
    with cell:
        env = TaskEnv(cell, world_of(cell), np.random.default_rng([seed, zlib.crc32(task.name.encode())]))
        task.setup(env)
        pipeline = Pipeline(cell)
        pipeline.observe()
        env.view = pipeline.capture()
        opts = DrawOptions(style=style, stroke_width_px=float(env.rng.uniform(3, 7)))
        drawn = draw_sketch(env.view.rgb, task.sketch(env), opts, seed=seed)
        result = pipeline.run(drawn.image, view=env.view)
        env.world.settle(0.5)
        outcome = task.check(env) if result.success else Outcome(False, float("nan"), result.reason)
        path_error = _path_error_mm(env, drawn.truth, result)
    return TaskRun(task, seed, style, outcome, result, drawn.image, path_error, time.perf_counter() - t0)


def _path_error_mm(env: TaskEnv, truth: Any, result: JobResult) -> float:
    """Mean distance [mm], in the table plane, from each drawn shaft point (lifted to 3D) to
    the executed TCP path of the first arm."""
    from rovid.instruction import Arrow

    path = result.paths.get(next(iter(env.cell.arms)), [])
    if len(path) < 2 or env.view is None:
        return float("nan")
    executed = np.array(path)[:, :2]
    errors = []
    for step in truth.steps:
        for sym in step.symbols:
            if isinstance(sym, Arrow) and sym.arm in (None, 1):
                for p in sym.waypoints:
                    q = env.view.lift(p[0] - 0.5, p[1] - 0.5)[:2]
                    errors.append(_to_polyline(q, executed))
    return float(np.mean(errors) * 1000) if errors else float("nan")


def _to_polyline(p: Vec, poly: np.ndarray) -> float:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
