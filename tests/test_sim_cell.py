"""What only the sim can show: ground truth agrees with what the interfaces report."""

from __future__ import annotations

import time
from unittest import mock

import numpy as np
import pytest

from drivers import Cell, sleep_for
from drivers.poses import invert
from rovid.backends import build_cell, resolve_config
from sim_backends.kinematics import ArmKinematics
from sim_backends.robots import compose_urdf, robot_model
from sim_backends.scene import OBJECTS
from sim_backends.world import world_of

DT = 0.05
SPECS = {s.name: s for s in OBJECTS}


@pytest.mark.parametrize("arm", ["xarm6", "ur5", "dual"])
def test_shipped_extrinsics_match_the_sim_ground_truth(arm: str) -> None:
    cell = build_cell(resolve_config("sim", None, arm))
    for (cam_name, arm_name), T_base_camera in cell.config.extrinsics.items():
        sim_arm, cam = cell.arms[arm_name], cell.cameras[cam_name]
        truth = invert(sim_arm.T_world_base) @ cam.T_world_camera
        np.testing.assert_allclose(T_base_camera, truth, atol=1e-6)
    assert len(cell.config.extrinsics) == len(cell.arms) * len(cell.cameras)


def test_depth_is_metric_and_aligned_at_known_objects(sim_cell: Cell) -> None:
    """Depth at the pixel of an object's top centre = its true distance along z, within 1 cm."""
    world = world_of(sim_cell)
    checked = 0
    for cam in sim_cell.cameras.values():
        frame = cam.read()
        T_camera_world = invert(cam.T_world_camera)
        for name, T_obj in world.object_poses().items():
            if name not in SPECS:
                continue
            spec = SPECS[name]
            top_z = spec.size[2] if spec.shape == "box" else spec.size[1] / 2
            p_cam = T_camera_world @ T_obj @ np.array([0, 0, top_z, 1.0])
            u = cam.intrinsics.fx * p_cam[0] / p_cam[2] + cam.intrinsics.cx
            v = cam.intrinsics.fy * p_cam[1] / p_cam[2] + cam.intrinsics.cy
            ui, vi = int(round(u)), int(round(v))
            if cam.true_segmentation[vi, ui] != world.scene.objects[name]:
                continue  # occluded in this view
            window = frame.depth[vi - 1:vi + 2, ui - 1:ui + 2]
            measured = float(np.median(window[window > 0]))
            assert measured == pytest.approx(p_cam[2], abs=0.01), f"{cam.name} / {name}"
            checked += 1
    assert checked >= 4


def test_scene_is_reproducible_from_its_seed() -> None:
    def layout(seed: int) -> dict[str, np.ndarray]:
        config = resolve_config("sim", None)
        config.sections["sim"]["seed"] = seed
        cell = build_cell(config)
        with cell:
            return {n: T[:3, 3] for n, T in world_of(cell).object_poses().items()}

    a, b, c = layout(3), layout(3), layout(4)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_allclose(a[name], b[name], atol=1e-9)
    assert a.keys() != c.keys() or any(np.linalg.norm(a[n] - c[n]) > 0.01 for n in a)


def test_kinematics_fk_matches_pybullet(sim_cell: Cell) -> None:
    arm = sim_cell.arms["xarm6"]
    arm.activate()
    t = sim_cell.clock.now()
    for k in range(8):
        arm.command_tcp_delta([0.003, 0.004, -0.002, 0.02, 0, 0.01], DT)
        sim_cell.clock.sleep_until(t + (k + 1) * DT)
    T_world_tcp = arm.T_world_base @ arm.read_state().tcp_pose
    np.testing.assert_allclose(T_world_tcp, arm.true_tcp_in_world(), atol=1e-5)


def test_ur5_ik_from_a_far_seed_succeeds_with_restarts() -> None:
    model = robot_model("ur5")
    kin = ArmKinematics(compose_urdf(model), model.joints, seed=1)
    rng = np.random.default_rng(0)
    ok = 0
    for _ in range(20):
        q_goal = rng.uniform(kin.lower / 2, kin.upper / 2)
        target = kin.fk(q_goal)
        result = kin.ik(target, np.zeros(6), restarts=8)
        if result.ok:
            np.testing.assert_allclose(kin.fk(result.q), target, atol=1e-3)
            ok += 1
    assert ok >= 18


def _grasp_object(cell: Cell, name: str) -> tuple[float, float]:
    """Descend on ``name`` from above, close, lift 10 cm. Returns (object rise, final opening)."""
    arm, world = cell.arms["xarm6"], world_of(cell)
    arm.activate()
    arm.set_gripper(arm.info.gripper_max_opening)
    T_obj = invert(arm.T_world_base) @ world.object_poses()[name]
    spec = SPECS[name]
    height = 2 * spec.size[2] if spec.shape == "box" else spec.size[1]
    yaw = np.arctan2(T_obj[1, 0], T_obj[0, 0])
    if spec.shape == "box" and spec.size[1] > spec.size[0]:
        yaw += np.pi / 2  # close across the narrow side
    goal = np.eye(4)
    goal[:3, :3] = np.array([[np.cos(yaw), np.sin(yaw), 0], [np.sin(yaw), -np.cos(yaw), 0], [0, 0, -1]])
    approach = goal.copy()
    goal[:3, 3] = T_obj[:3, 3] + [0, 0, height / 2 - 0.02 - T_obj[2, 3] + height / 2]
    approach[:3, 3] = goal[:3, 3] + [0, 0, 0.1]
    for target in (approach, goal):
        for _ in range(200):
            arm.servo_tcp(target, DT)
            sleep_for(cell.clock, DT)
        sleep_for(cell.clock, 0.3)
    z0 = world.object_poses()[name][2, 3]
    opening = arm.set_gripper(0.0, force=40.0)
    for _ in range(40):
        arm.command_tcp_delta([0, 0, 0.0025, 0, 0, 0], DT)
        sleep_for(cell.clock, DT)
    sleep_for(cell.clock, 0.5)
    return world.object_poses()[name][2, 3] - z0, opening


def test_gripper_grasps_and_carries_by_friction() -> None:
    config = resolve_config("sim", None)
    config.sections["sim"].update(seed=0, objects=6, distractors=0, drawer=False)
    cell = build_cell(config)
    with cell:
        rise, opening = _grasp_object(cell, "red_cube")
    assert opening == pytest.approx(0.04, abs=0.005), "fingers stop on the 4 cm cube"
    assert rise == pytest.approx(0.10, abs=0.01), "the cube is carried up with the gripper"


def test_drawer_slides_on_its_joint(sim_cell: Cell) -> None:
    import pybullet as p

    world = world_of(sim_cell)
    assert world.drawer_opening() == pytest.approx(0.0, abs=1e-3)
    for _ in range(48):  # 0.2 s of a 6 N pull on the handle side
        p.applyExternalForce(world.scene.drawer, 0, [-6, 0, 0], [0, 0, 0], p.LINK_FRAME, physicsClientId=world.client)
        world.settle(world.dt)
    opened = world.drawer_opening()
    assert 0.02 < opened < 0.18
    world.settle(1.0)
    assert world.drawer_opening() == pytest.approx(opened, abs=0.03), "friction stops the drawer"


def _empty_realtime_cell() -> Cell:
    """The xArm6 sim cell, connected, with no objects and the physics on wall-clock time."""
    config = resolve_config("sim", None, "xarm6")
    config.sections["sim"].update(realtime=True, objects=0, distractors=0, drawer=False)
    cell = build_cell(config)
    cell.connect()
    return cell


def test_realtime_physics_resumes_from_now_after_a_stall() -> None:
    """A thread that holds the world for 0.6 s (a URDF load does, with the GIL): the physics
    does not fast-forward through the missed time, so readings are fresh right after."""
    cell = _empty_realtime_cell()
    try:
        world, arm = world_of(cell), next(iter(cell.arms.values()))
        before = world.time
        with world.lock:
            time.sleep(0.6)
        time.sleep(0.1)
        assert world.time - before < 0.3, f"sim time ran {world.time - before:.3f} s through a 0.7 s wall span"
        age = time.monotonic() - arm.read_state().timestamp
        assert age < 0.05, f"the arm state is {age:.3f} s old after the stall"
    finally:
        cell.close()


def test_realtime_wait_survives_the_physics_thread_stepping_past_the_target() -> None:
    """advance_to in real time reads the sim time once per wait: read twice, the physics
    thread could step past the target in between and the wait slept a negative time
    (ValueError, a daemon job failed with it as an internal error)."""
    cell = _empty_realtime_cell()
    try:
        world = world_of(cell)
        target = world.time + 0.5
        readings = iter([target - world.dt / 2, target + world.dt])  # the step lands between two reads

        with mock.patch.object(type(world), "time", property(lambda self: next(readings, target + 1.0))):
            world.advance_to(target)
    finally:
        cell.close()
