"""The keypoint-conditioned policy end to end on the sim: a drawn arrow moves a real object."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.poses import invert, make_pose
from rovid.backends import build_cell, resolve_config
from rovid.control_loop import ControlLoop
from rovid.geometry import CameraView
from rovid.grasp import DepthGraspPlanner
from rovid.instruction import Arrow, Circle, Instruction, Step
from rovid.motion import Segment, Waypoint
from rovid.safety import JointCheck, SafetyLimits
from rovid.skills import SkillCall, compile_program
from rovid.targets import TargetBuilder, TargetError
from sim_backends.scene import OBJECTS
from sim_backends.world import world_of

OBSERVE_XYZ = (0.2, -0.3, 0.45)  # TCP out of the top camera's view of the table [m]
SPECS = {s.name: s for s in OBJECTS}


@pytest.fixture
def scene():
    config = resolve_config("sim", None)
    config.sections["sim"].update(seed=2, objects=4, distractors=1, drawer=False)
    cell = build_cell(config)
    cell.connect()
    arm = cell.arms["xarm6"]
    arm.activate()
    limits = SafetyLimits()
    loop = ControlLoop(arm, cell.clock, limits, joint_check=JointCheck(arm.kinematics, limits))
    start = arm.read_state().tcp_pose
    loop.execute([Segment((Waypoint(make_pose(start[:3, :3], OBSERVE_XYZ)),))])
    yield cell, loop
    cell.close()


def _sketch_pixel(view: CameraView, p_base: np.ndarray) -> tuple[float, float]:
    u, v = view.project(p_base)
    return (u + 0.5, v + 0.5)  # sketch pixels have their origin at the pixel corner


def _visible_object(cell, view: CameraView) -> str:
    world = world_of(cell)
    seg = cell.cameras["top"].true_segmentation
    for name, T in world.object_poses().items():
        if name in SPECS and SPECS[name].shape == "box":
            u, v = view.project(T[:3, 3])
            if seg[int(round(v)), int(round(u))] == world.scene.objects[name]:
                return name
    raise AssertionError("no box object visible in the top view")


def test_grasp_carry_place_puts_the_object_at_the_drawn_head(scene) -> None:
    cell, loop = scene
    view = CameraView.capture(cell, "top", "xarm6")
    world = world_of(cell)
    name = _visible_object(cell, view)
    T_obj = world.object_poses()[name]
    start_xy = T_obj[:2, 3]
    goal_xy = start_xy + (np.array([0.0, 0.16]) if start_xy[1] < 0 else np.array([0.0, -0.16]))
    mid = (start_xy + goal_xy) / 2 + [0.06, 0]
    tail = _sketch_pixel(view, T_obj[:3, 3])
    shaft = [_sketch_pixel(view, np.array([*((1 - s) ** 2 * start_xy + 2 * s * (1 - s) * mid + s**2 * goal_xy), 0.0]))
             for s in np.linspace(0.15, 0.85, 6)]
    head = _sketch_pixel(view, np.array([*goal_xy, 0.0]))
    instruction = Instruction(640, 480, (Step(1, "green", (Arrow(tail, tuple(shaft), head),)),))
    (step,) = TargetBuilder(view, DepthGraspPlanner()).build(instruction)
    arrow = step.symbols[0]
    assert arrow.tail.grasp is not None
    np.testing.assert_allclose(arrow.head.point[:2], goal_xy, atol=0.01)
    program = [SkillCall("grasp", (arrow.tail,)), SkillCall("follow", (arrow.waypoints,)),
               SkillCall("move_to", (arrow.head,)), SkillCall("release", ())]
    loop.execute(compile_program(program, loop.arm.read_state().tcp_pose))
    world.settle(0.5)
    final = world.object_poses()[name]
    assert np.linalg.norm(final[:2, 3] - goal_xy) < 0.02, f"{name} ended {final[:2, 3]}, goal {goal_xy}"
    assert final[2, 3] == pytest.approx(T_obj[2, 3], abs=0.01), "it stands on the table again"


def test_circle_with_rotation_gives_centre_and_signed_angle(scene) -> None:
    cell, _ = scene
    view = CameraView.capture(cell, "top", "xarm6")
    name = _visible_object(cell, view)
    c = world_of(cell).object_poses()[name][:3, 3]
    ring = [c + 0.06 * np.array([np.cos(a), np.sin(a), 0]) for a in np.linspace(0, np.pi / 2, 8)]
    arc = Arrow(_sketch_pixel(view, ring[0]), tuple(_sketch_pixel(view, p) for p in ring[1:-1]), _sketch_pixel(view, ring[-1]))
    circle = Circle(_sketch_pixel(view, c), radius=30.0, rotation=arc)
    (step,) = TargetBuilder(view, DepthGraspPlanner()).build(Instruction(640, 480, (Step(1, "green", (circle,)),)))
    targets = step.symbols[0]
    assert targets.angle == pytest.approx(np.pi / 2, abs=np.radians(3))
    np.testing.assert_allclose(targets.center.point[:2], c[:2], atol=0.01)
    assert targets.center.grasp is not None


def test_keypoint_off_the_depth_is_a_clear_error(scene) -> None:
    cell, _ = scene
    view = CameraView.capture(cell, "top", "xarm6")
    with pytest.raises(TargetError, match=r"sketch is 320x240 px but camera top images are 640x480 px"):
        TargetBuilder(view, DepthGraspPlanner()).build(Instruction(320, 240, ()))
    holed = view.frame.depth.copy()
    holed[200:280, 280:360] = 0.0
    from drivers.camera import Frame

    blind = CameraView(Frame(0.0, 0, view.frame.rgb, holed), view.intrinsics, view.T_base_camera, camera="top")
    arrow = Arrow((320.5, 240.5), (), (100.5, 100.5))
    with pytest.raises(TargetError, match=r"step 1 \(green\): the tail at pixel \(320, 240\) has no 3D point"):
        TargetBuilder(blind, DepthGraspPlanner()).build(Instruction(640, 480, (Step(1, "green", (arrow,)),)))
