"""rovid.grasp on the sim cell: planned grasps agree with the true objects, infeasible ones are
refused with the reason, neighbours turn the grasp, and a planned grasp really lifts the object."""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Iterator

import numpy as np
import pybullet as p
import pytest

from drivers import Arm, Cell, Frame, Intrinsics, sleep_for
from drivers.poses import Pose, invert, look_at, rotation_angle
from rovid.backends import build_cell, resolve_config
from rovid.geometry import CameraView
from rovid.grasp import DepthGraspConfig, DepthGraspPlanner, Grasp, GraspError, GraspPlanner
from sim_backends.scene import OBJECTS
from sim_backends.world import world_of

SPECS = {s.name: s for s in OBJECTS}
ARM = "xarm6"
DT = 0.05
MARGIN = DepthGraspConfig().width_margin
PARK = (0.12, 0.0, 0.45)  # m, TCP above the base: the arm is out of the top camera's view


def _open_cell(**sim: object) -> Cell:
    config = resolve_config("sim", None)
    config.sections["sim"].update(sim)
    cell = build_cell(config)
    cell.connect()
    return cell


def _servo_to(cell: Cell, arm: Arm, target: Pose, tolerance: float = 0.002, max_cycles: int = 200) -> None:
    """Servo the TCP to ``target`` on the cell clock until the measured pose is within
    ``tolerance`` [m] (and 1 deg)."""
    for _ in range(max_cycles):
        arm.servo_tcp(target, DT)
        sleep_for(cell.clock, DT)
        T = arm.read_state().tcp_pose
        if np.linalg.norm(T[:3, 3] - target[:3, 3]) < tolerance and rotation_angle(T[:3, :3], target[:3, :3]) < np.radians(1):
            return
    raise AssertionError(f"arm did not reach {np.round(target[:3, 3], 3).tolist()} in {max_cycles} cycles")


def _park(cell: Cell) -> None:
    arm = cell.arms[ARM]
    arm.activate()
    target = arm.read_state().tcp_pose
    target[:3, 3] = PARK
    logging.getLogger("drivers.arm").setLevel(logging.ERROR)  # the park move is capped on purpose
    try:
        _servo_to(cell, arm, target, tolerance=0.01)
    finally:
        logging.getLogger("drivers.arm").setLevel(logging.NOTSET)


def _add_box(cell: Cell, half_extents: tuple[float, float, float], xy: tuple[float, float], yaw: float) -> int:
    """A static box standing on the table (world frame = base frame in the default cell)."""
    world = world_of(cell)
    with world.lock:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=world.client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=(0.5, 0.5, 0.55, 1),
                                  physicsClientId=world.client)
        return p.createMultiBody(0, col, vis, basePosition=(xy[0], xy[1], half_extents[2]),
                                 baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=world.client)


def _visible_objects(cell: Cell, view: CameraView) -> dict[str, tuple[tuple[float, float], Pose]]:
    """Named upright objects whose top-centre pixel shows the object: name -> (pixel, T_base_object)."""
    world, cam = world_of(cell), cell.cameras[view.camera]
    T_base_world = invert(cell.arms[ARM].T_world_base)
    out = {}
    for name, T_world in world.object_poses().items():
        spec = SPECS.get(name)
        T = T_base_world @ T_world
        if spec is None or T[2, 2] < np.cos(np.radians(5)):
            continue
        top = spec.size[2] if spec.shape == "box" else spec.size[1] / 2
        u, v = view.project((T @ np.array([0, 0, top, 1.0]))[:3])
        if view.contains(u, v) and cam.true_segmentation[int(round(v)), int(round(u))] == world.scene.objects[name]:
            out[name] = ((u, v), T)
    return out


def _narrow(name: str, T: Pose) -> tuple[float, np.ndarray | None, int]:
    """True narrow extent [m], its direction in the base frame (None: any) and its symmetry (deg)."""
    spec = SPECS[name]
    if spec.shape == "cylinder":
        return 2 * spec.size[0], None, 0
    hx, hy, _ = spec.size
    axis = T[:3, 0] if hx <= hy else T[:3, 1]
    return 2 * min(hx, hy), axis, 90 if abs(hx - hy) < 1e-6 else 180


def _angle_between(closing: np.ndarray, axis: np.ndarray, period: int) -> float:
    a = np.degrees(np.arctan2(closing[1], closing[0]) - np.arctan2(axis[1], axis[0])) % period
    return float(min(a, period - a))


@pytest.fixture(scope="module", params=[dict(seed=0), dict(seed=1, objects=6), dict(seed=2, objects=6)],
                ids=["seed0", "seed1-6obj", "seed2-6obj"])
def scene(request: pytest.FixtureRequest) -> Iterator[tuple[Cell, CameraView]]:
    cell = _open_cell(**request.param)
    try:
        _park(cell)
        yield cell, CameraView.capture(cell, "top", ARM)
    finally:
        cell.close()


def test_grasps_agree_with_every_visible_object(scene: tuple[Cell, CameraView]) -> None:
    cell, view = scene
    planner = DepthGraspPlanner()
    assert isinstance(planner, GraspPlanner)
    visible = _visible_objects(cell, view)
    assert len(visible) >= 4, sorted(visible)
    report = {}
    for name, (pixel, T) in visible.items():
        grasp = planner.plan(view, pixel)
        narrow, axis, period = _narrow(name, T)
        spec = SPECS[name]
        height = 2 * spec.size[2] if spec.shape == "box" else spec.size[1]
        dxy = float(np.linalg.norm(grasp.position[:2] - T[:2, 3]))
        yaw_err = 0.0 if axis is None else _angle_between(grasp.closing_axis, axis, period)
        report[name] = (round(dxy * 1000, 1), round(yaw_err, 1), round((grasp.width - narrow - MARGIN) * 1000, 1))
        assert dxy < 0.01, f"{name}: grasp {dxy * 1000:.1f} mm from the object's axis; {report}"
        assert yaw_err < 10.0, f"{name}: fingers close {yaw_err:.1f} deg off the narrow axis; {report}"
        assert grasp.width == pytest.approx(min(narrow + MARGIN, 0.085), abs=0.015), f"{name}: {report}"
        assert grasp.object_height == pytest.approx(height, abs=0.01), name
        assert grasp.approach == "top_down"
        np.testing.assert_allclose(grasp.approach_axis, [0, 0, -1], atol=1e-9)
        # The TCP is inside the object's height, the fingertips (15 mm ahead) above the table.
        assert grasp.support_z + 0.005 + 0.015 - 1e-9 <= grasp.position[2] < grasp.object_top - 0.004, name


def test_a_pixel_on_the_bare_table_has_nothing_to_grasp(scene: tuple[Cell, CameraView]) -> None:
    cell, view = scene
    seg = cell.cameras["top"].true_segmentation
    table = world_of(cell).scene.table
    free = (seg == table)
    # A table pixel with only table within 40 px around it.
    for v in range(60, 420, 20):
        for u in range(60, 580, 20):
            if free[v - 40:v + 41, u - 40:u + 41].all():
                with pytest.raises(GraspError, match="on the support surface") as info:
                    DepthGraspPlanner().plan(view, (u, v))
                assert info.value.reason == "nothing_to_grasp"
                return
    pytest.fail("no bare table in view")


@pytest.fixture
def fresh() -> Iterator[Cell]:
    cell = _open_cell(seed=0)
    try:
        _park(cell)
        yield cell
    finally:
        cell.close()


def test_an_object_wider_than_the_gripper_is_refused_with_its_width(fresh: Cell) -> None:
    _add_box(fresh, (0.065, 0.05, 0.025), xy=(0.32, -0.1), yaw=0.4)  # 13 x 10 cm
    world_of(fresh).settle(0.1)
    view = CameraView.capture(fresh, "top", ARM)
    pixel = view.project([0.32, -0.1, 0.05])
    with pytest.raises(GraspError, match=r"0\.10\d m across its narrowest side.*0\.085 m") as info:
        DepthGraspPlanner().plan(view, pixel)
    assert info.value.reason == "too_wide"


def test_no_depth_at_the_pixel_is_refused(fresh: Cell) -> None:
    view = CameraView.capture(fresh, "top", ARM)
    (u, v), _ = _visible_objects(fresh, view)["orange_box"]
    depth = view.depth.copy()
    depth[int(v) - 12:int(v) + 13, int(u) - 12:int(u) + 13] = 0.0
    holed = CameraView(replace(view.frame, depth=depth), view.intrinsics, view.T_base_camera, camera="top")
    with pytest.raises(GraspError, match="no valid depth") as info:
        DepthGraspPlanner().plan(holed, (u, v))
    assert info.value.reason == "no_depth"


def test_a_tall_neighbour_turns_the_grasp_across_the_long_side(fresh: Cell) -> None:
    """A 4 x 5 cm box with a 15 cm tall neighbour 1.5 cm off its narrow side: the fingers cannot
    go there, so the planner closes across the 5 cm side instead."""
    yaw = 0.3
    x_axis = np.array([np.cos(yaw), np.sin(yaw)])
    centre = np.array([0.33, -0.08])
    _add_box(fresh, (0.02, 0.025, 0.03), xy=tuple(centre), yaw=yaw)
    view = CameraView.capture(fresh, "top", ARM)
    pixel = view.project([*centre, 0.06])
    free = DepthGraspPlanner().plan(view, pixel)
    assert _angle_between(free.closing_axis, x_axis, 180) < 10 and free.confidence == 1.0

    _add_box(fresh, (0.01, 0.06, 0.075), xy=tuple(centre + (0.02 + 0.015 + 0.01) * x_axis), yaw=yaw)
    view = CameraView.capture(fresh, "top", ARM)
    turned = DepthGraspPlanner().plan(view, pixel)
    assert turned.approach == "top_down"
    assert _angle_between(turned.closing_axis, x_axis, 180) > 80, "still closing toward the neighbour"
    assert turned.width == pytest.approx(0.05 + MARGIN, abs=0.01)
    assert np.linalg.norm(turned.position[:2] - centre) < 0.01
    assert turned.confidence < free.confidence


def test_a_wall_against_the_object_leaves_only_an_angled_approach(fresh: Cell) -> None:
    """A 20 cm wall 5 mm from a 4 cm cube: every top-down pose puts the palm in the wall; pitching
    the hand away from it clears it."""
    centre = np.array([0.33, -0.08])
    _add_box(fresh, (0.02, 0.02, 0.02), xy=tuple(centre), yaw=0.0)
    _add_box(fresh, (0.01, 0.08, 0.1), xy=(centre[0] + 0.02 + 0.005 + 0.01, centre[1]), yaw=0.0)
    view = CameraView.capture(fresh, "top", ARM)
    pixel = view.project([*centre, 0.04])
    top_down_only = DepthGraspPlanner(DepthGraspConfig(tilts_deg=()))
    with pytest.raises(GraspError, match="hits a neighbour") as info:
        top_down_only.plan(view, pixel)
    assert info.value.reason == "collision"
    grasp = DepthGraspPlanner().plan(view, pixel)
    assert grasp.approach == "angled"
    assert grasp.approach_axis[0] > 0.3, "the hand leans away from the wall: it comes from -x"
    assert np.linalg.norm(grasp.position[:2] - centre) < 0.01
    np.testing.assert_allclose(np.linalg.norm(grasp.pregrasp(0.1)[:3, 3] - grasp.position), 0.1)


def test_a_planned_grasp_lifts_the_object(fresh: Cell) -> None:
    """Plan from the top view, then approach, descend, close and lift 10 cm with the sim xArm6."""
    cell, arm, world = fresh, fresh.arms[ARM], world_of(fresh)
    view = CameraView.capture(cell, "top", ARM)
    name = "orange_box"
    (pixel, T), = [v for k, v in _visible_objects(cell, view).items() if k == name]
    grasp = DepthGraspPlanner().plan(view, pixel)
    arm.set_gripper(grasp.width)
    _servo_to(cell, arm, grasp.pregrasp(0.1))
    _servo_to(cell, arm, grasp.pose)
    sleep_for(cell.clock, 0.3)
    z0 = world.object_poses()[name][2, 3]
    opening = arm.set_gripper(0.0, force=40.0)
    lifted = arm.read_state().tcp_pose
    lifted[2, 3] += 0.10
    _servo_to(cell, arm, lifted)
    sleep_for(cell.clock, 0.5)
    rise = world.object_poses()[name][2, 3] - z0
    narrow, _, _ = _narrow(name, T)
    assert opening == pytest.approx(narrow, abs=0.006), "the fingers closed across the narrow side"
    assert rise == pytest.approx(0.10, abs=0.01), f"the object rose {rise * 1000:.0f} mm"


def test_grasp_validates_its_fields() -> None:
    with pytest.raises(ValueError, match="approach"):
        Grasp(np.eye(4), 0.05, 0.04, 0.04, approach="sideways")
    with pytest.raises(ValueError, match="width"):
        Grasp(np.eye(4), 0.0, 0.04, 0.04)
    g = Grasp(np.diag([1.0, -1.0, -1.0, 1.0]), 0.05, 0.04, 0.04)
    np.testing.assert_allclose(g.pregrasp(0.1)[:3, 3], [0, 0, 0.1])


# -- synthetic depth (no renderer): a pinhole camera 1 m above a table ------------------------
def _synthetic_view(boxes: list[tuple[float, float, float, float, float]],
                    floor_beyond_x: float | None = None) -> CameraView:
    """Top-down view of axis-aligned boxes (x, y, half_x, half_y, height) [m] on a table at z = 0,
    with the floor 0.75 m lower where x > ``floor_beyond_x`` (the table's edge)."""
    intr = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
    T = look_at([0.4, 0.0, 1.0], [0.4, 0.0, 0.0], [-1.0, 0.0, 0.0])
    view = CameraView(Frame(0.0, 0, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32)), intr, T)
    vv, uu = np.mgrid[0:480, 0:640]
    rays = view.rays(np.column_stack([uu.ravel(), vv.ravel()])) @ T[:3, :3].T  # base-frame directions
    depth = np.ones(rays.shape[0])  # the camera is 1 m above the table
    if floor_beyond_x is not None:
        beyond = 0.4 + rays[:, 0] / -rays[:, 2] * 1.0 > floor_beyond_x
        depth[beyond] = 1.75
    for x, y, hx, hy, h in boxes:
        d = 1.0 - h
        px, py = 0.4 + rays[:, 0] * d / -rays[:, 2], rays[:, 1] * d / -rays[:, 2]
        depth[(np.abs(px - x) <= hx) & (np.abs(py - y) <= hy)] = d
    frame = Frame(0.0, 0, np.zeros((480, 640, 3), np.uint8), depth.reshape(480, 640).astype(np.float32))
    return CameraView(frame, intr, T, camera="synthetic")


def test_the_support_is_the_table_not_the_floor_beyond_its_edge() -> None:
    # The table ends 4 cm past a 4 x 6 cm block: most of the region around it is floor.
    view = _synthetic_view([(0.5, 0.05, 0.02, 0.03, 0.05)], floor_beyond_x=0.54)
    grasp = DepthGraspPlanner().plan(view, view.project([0.5, 0.05, 0.05]))
    assert grasp.support_z == pytest.approx(0.0, abs=0.002)
    assert grasp.object_height == pytest.approx(0.05, abs=0.003)
    assert grasp.object_width == pytest.approx(0.04, abs=0.004)
    np.testing.assert_allclose(grasp.position[:2], [0.5, 0.05], atol=0.003)


def test_an_object_too_flat_for_the_fingers_is_refused() -> None:
    view = _synthetic_view([(0.4, 0.0, 0.03, 0.03, 0.018)])
    with pytest.raises(GraspError, match="only 18 mm tall") as info:
        DepthGraspPlanner().plan(view, view.project([0.4, 0.0, 0.018]))
    assert info.value.reason == "too_flat"
