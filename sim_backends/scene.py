"""A reproducible tabletop: a table, named objects, an articulated drawer and distractors.

World frame: origin on the table surface, z up, x away from the primary arm's base
(which sits at the origin), y to its left. Every layout follows from ``seed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

TABLE_SIZE = (1.6, 1.4)  # m, x by y
TABLE_CENTRE_X = 0.35  # m
TABLE_THICKNESS = 0.04
FLOOR_Z = -0.75  # m
OBJECT_FRICTION = 1.0
DRAWER_XY = (0.62, 0.38)  # m, the cabinet's centre


@dataclass(frozen=True)
class ObjectSpec:
    """A named primitive: ``shape`` box (half extents [m]) or cylinder (radius, height [m])."""

    name: str
    shape: str
    size: tuple[float, ...]
    rgba: tuple[float, float, float, float]
    mass: float  # kg


# Graspable objects (all fit the 85 mm gripper), as a lab would set out.
OBJECTS = (
    ObjectSpec("red_cube", "box", (0.02, 0.02, 0.02), (0.85, 0.12, 0.1, 1), 0.08),
    ObjectSpec("blue_block", "box", (0.018, 0.035, 0.025), (0.1, 0.3, 0.85, 1), 0.1),
    ObjectSpec("yellow_can", "cylinder", (0.025, 0.09), (0.95, 0.8, 0.1, 1), 0.12),
    ObjectSpec("green_sponge", "box", (0.03, 0.045, 0.015), (0.2, 0.7, 0.25, 1), 0.04),
    ObjectSpec("orange_box", "box", (0.022, 0.03, 0.035), (0.95, 0.5, 0.1, 1), 0.1),
    ObjectSpec("purple_cylinder", "cylinder", (0.02, 0.06), (0.55, 0.25, 0.7, 1), 0.06),
)
DISTRACTOR_COLOURS = ((0.6, 0.6, 0.6, 1), (0.3, 0.2, 0.1, 1), (0.9, 0.9, 0.85, 1), (0.1, 0.5, 0.5, 1))


@dataclass
class Scene:
    """Body ids of what the builder placed. ``objects`` maps names to pybullet body ids."""

    table: int
    floor: int
    objects: dict[str, int] = field(default_factory=dict)
    drawer: int | None = None


def build_tabletop(client: int, seed: int, *, n_objects: int = 4, n_distractors: int = 2, drawer: bool = True) -> Scene:
    """Build the scene into ``client``. Objects land in the reachable band x 0.27..0.58 m,
    |y| <= 0.28 m, at least 9 cm apart and clear of the drawer cabinet at ``DRAWER_XY``."""
    rng = np.random.default_rng(seed)
    scene = Scene(table=_table(client), floor=_floor(client))
    taken: list[np.ndarray] = []
    keep_out = None
    if drawer:
        scene.drawer = _drawer(client, position=DRAWER_XY)
        keep_out = (np.array(DRAWER_XY) - [0.11, 0.1], np.array(DRAWER_XY) + [0.11, 0.1])
    chosen = rng.choice(len(OBJECTS), size=min(n_objects, len(OBJECTS)), replace=False)
    specs = [OBJECTS[i] for i in sorted(chosen)]
    for k in range(n_distractors):
        size = tuple(rng.uniform(0.012, 0.02, size=3))
        specs.append(ObjectSpec(f"distractor_{k}", "box", size, DISTRACTOR_COLOURS[k % len(DISTRACTOR_COLOURS)], 0.05))
    for spec in specs:
        xy = _free_spot(rng, taken, keep_out)
        taken.append(xy)
        scene.objects[spec.name] = _primitive(client, spec, xy, yaw=float(rng.uniform(-np.pi, np.pi)))
    return scene


def place_object(client: int, scene: Scene, spec: ObjectSpec, xy: tuple[float, float], yaw: float = 0.0) -> int:
    """Add a named object standing on the table at ``xy`` [m] with ``yaw`` [rad]."""
    if spec.name in scene.objects:
        raise ValueError(f"scene already has an object called {spec.name}")
    scene.objects[spec.name] = _primitive(client, spec, np.asarray(xy, float), yaw)
    return scene.objects[spec.name]


def _free_spot(rng: np.random.Generator, taken: list[np.ndarray], keep_out: tuple[np.ndarray, np.ndarray] | None,
               min_gap: float = 0.09) -> np.ndarray:
    """A spot ``min_gap`` [m] from the others and from the ``keep_out`` box (the cabinet)."""
    for _ in range(1000):
        xy = np.array([rng.uniform(0.27, 0.58), rng.uniform(-0.28, 0.28)])
        clear_of_box = keep_out is None or np.linalg.norm(xy - np.clip(xy, *keep_out)) >= min_gap / 2 + 0.02
        if clear_of_box and all(np.linalg.norm(xy - t) >= min_gap for t in taken):
            return xy
    raise RuntimeError("scene: no free spot left on the table; use fewer objects")


def _table(client: int) -> int:
    half = [TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2, TABLE_THICKNESS / 2]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0.72, 0.52, 0.33, 1), physicsClientId=client)
    body = p.createMultiBody(0, col, vis, basePosition=(TABLE_CENTRE_X, 0, -TABLE_THICKNESS / 2), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=0.6, physicsClientId=client)
    return body


def _floor(client: int) -> int:
    col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=(6, 6, 0.001), rgbaColor=(0.45, 0.45, 0.48, 1), physicsClientId=client)
    body = p.createMultiBody(0, col, vis, basePosition=(0, 0, FLOOR_Z), physicsClientId=client)
    # A back and a side wall keep every camera ray on a surface, as in a lab corner.
    for pos, half in (((3.0, 0, 0.5), (0.05, 6, 1.5)), ((0, 3.0, 0.5), (6, 0.05, 1.5)), ((0, -3.0, 0.5), (6, 0.05, 1.5))):
        wall = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0.82, 0.82, 0.78, 1), physicsClientId=client)
        wcol = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        p.createMultiBody(0, wcol, wall, basePosition=pos, physicsClientId=client)
    return body


def _primitive(client: int, spec: ObjectSpec, xy: np.ndarray, yaw: float) -> int:
    if spec.shape == "box":
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.size, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=spec.size, rgbaColor=spec.rgba, physicsClientId=client)
        z = spec.size[2]
    else:
        radius, height = spec.size
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=spec.rgba, physicsClientId=client)
        z = height / 2
    body = p.createMultiBody(
        spec.mass, col, vis, basePosition=(xy[0], xy[1], z + 1e-4),
        baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client,
    )
    p.changeDynamics(body, -1, lateralFriction=OBJECT_FRICTION, spinningFriction=0.002, rollingFriction=0.0005, physicsClientId=client)
    return body


def _drawer(client: int, position: tuple[float, float]) -> int:
    """A fixed cabinet (open towards -x, the arm) with one drawer on a prismatic joint
    (joint 0, 0 = closed, up to 0.18 m open) and a bar handle."""
    x, y = position
    w, d, h, t = 0.2, 0.22, 0.09, 0.01  # outer width (y), depth (x), height, wall thickness [m]
    walls = [  # (half extents, centre relative to the cabinet origin)
        ((d / 2, w / 2, t / 2), (0, 0, h - t / 2)),
        ((d / 2, w / 2, t / 2), (0, 0, t / 2)),
        ((d / 2, t / 2, h / 2), (0, w / 2 - t / 2, h / 2)),
        ((d / 2, t / 2, h / 2), (0, -w / 2 + t / 2, h / 2)),
        ((t / 2, w / 2, h / 2), (d / 2 - t / 2, 0, h / 2)),
    ]
    cab_col = p.createCollisionShapeArray([p.GEOM_BOX] * 5, halfExtents=[wl[0] for wl in walls], collisionFramePositions=[wl[1] for wl in walls], physicsClientId=client)
    cab_vis = p.createVisualShapeArray([p.GEOM_BOX] * 5, halfExtents=[wl[0] for wl in walls], visualFramePositions=[wl[1] for wl in walls], rgbaColors=[(0.62, 0.6, 0.56, 1)] * 5, physicsClientId=client)
    dw, dd, dh = w / 2 - t - 0.004, d / 2 - t, (h - 2 * t) / 2 - 0.006  # drawer half extents
    parts = [
        ((dd, dw, 0.004), (0, 0, -dh + 0.004)),  # bottom
        ((0.004, dw, dh), (-dd, 0, 0)),  # front panel
        ((0.004, dw, dh), (dd, 0, 0)),  # back
        ((dd, 0.004, dh), (0, dw, 0)),
        ((dd, 0.004, dh), (0, -dw, 0)),
        ((0.008, 0.05, 0.008), (-dd - 0.055, 0, 0.03)),  # handle bar near the top, 43 mm clear of the front
        ((0.0255, 0.006, 0.008), (-dd - 0.0295, 0.045, 0.03)),  # handle posts
        ((0.0255, 0.006, 0.008), (-dd - 0.0295, -0.045, 0.03)),
    ]
    colours = [(0.9, 0.9, 0.88, 1)] * 5 + [(0.15, 0.15, 0.15, 1)] * 3
    dr_col = p.createCollisionShapeArray([p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts], collisionFramePositions=[q[1] for q in parts], physicsClientId=client)
    dr_vis = p.createVisualShapeArray([p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts], visualFramePositions=[q[1] for q in parts], rgbaColors=colours, physicsClientId=client)
    body = p.createMultiBody(
        baseMass=0, baseCollisionShapeIndex=cab_col, baseVisualShapeIndex=cab_vis, basePosition=(x, y, 0),
        linkMasses=[0.4], linkCollisionShapeIndices=[dr_col], linkVisualShapeIndices=[dr_vis],
        linkPositions=[(0, 0, h / 2)], linkOrientations=[(0, 0, 0, 1)],
        linkInertialFramePositions=[(0, 0, 0)], linkInertialFrameOrientations=[(0, 0, 0, 1)],
        linkParentIndices=[0], linkJointTypes=[p.JOINT_PRISMATIC], linkJointAxis=[(-1, 0, 0)],
        physicsClientId=client,
    )
    p.changeDynamics(body, 0, jointLowerLimit=0.0, jointUpperLimit=0.18, jointDamping=2.0, lateralFriction=1.0, physicsClientId=client)
    # A weak velocity motor stands in for the runners' sliding friction (about 4 N).
    p.setJointMotorControl2(body, 0, p.VELOCITY_CONTROL, targetVelocity=0, force=4.0, physicsClientId=client)
    return body
