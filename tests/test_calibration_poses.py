"""calibration.board_poses and calibration.reach with the sim xArm6's kinematic model (no world)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.board import BoardSpec, holder_mount
from calibration.board_poses import PoseGenConfig, PoseGenerationError, generate_poses, hub_candidates
from calibration.reach import PathReach, hub_pose, interpolate
from drivers.camera import Intrinsics
from drivers.poses import invert, look_at, matrix_to_rotvec, rotation_angle
from sim_backends.kinematics import ArmKinematics
from sim_backends.robots import compose_urdf, robot_model

INTR = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
CAMERAS = {"top": look_at([0.42, 0.0, 1.05], [0.42, 0.0, 0.0], [-1.0, 0.0, 0.0]),
           "side": look_at([1.15, -0.55, 0.6], [0.4, 0.0, 0.05])}
BOARD = BoardSpec()
MOUNT = holder_mount(BOARD)


@pytest.fixture(scope="module")
def xarm6() -> tuple[ArmKinematics, np.ndarray]:
    model = robot_model("xarm6")
    return ArmKinematics(compose_urdf(model), model.joints), np.array(model.home_q)


@pytest.mark.parametrize("camera", ["top", "side"])
def test_poses_are_in_view_facing_the_camera_reachable_and_rotate_about_all_axes(camera: str, xarm6) -> None:
    kin, home = xarm6
    T_base_camera = CAMERAS[camera]
    hub, q_hub = hub_pose(hub_candidates(T_base_camera, INTR, BOARD, MOUNT), kin, kin.fk(home), home)
    reach = PathReach(kin, hub, q_hub)
    poses = generate_poses(12, T_base_camera, INTR, BOARD, MOUNT, reachable=reach, seed=3)
    assert len(poses) == 12
    rotvecs = []
    for T_base_tcp in poses:
        T_cam_board = invert(T_base_camera) @ T_base_tcp @ MOUNT
        outline = (T_cam_board[:3, :3] @ BOARD.outline().T).T + T_cam_board[:3, 3]
        u = INTR.fx * outline[:, 0] / outline[:, 2] + INTR.cx
        v = INTR.fy * outline[:, 1] / outline[:, 2] + INTR.cy
        assert np.all((u > 0) & (u < 639) & (v > 0) & (v < 479)), "the whole board is in the image"
        to_camera = -(T_cam_board[:3, :3] @ BOARD.center + T_cam_board[:3, 3])
        face = T_cam_board[:3, :3] @ [0.0, 0.0, -1.0]
        assert np.degrees(np.arccos(face @ to_camera / np.linalg.norm(to_camera))) < 60, "the printed face looks at the camera"
        assert reach.track(T_base_tcp) is not None
        rotvecs.append(matrix_to_rotvec(poses[0][:3, :3].T @ T_base_tcp[:3, :3]))  # relative rotation, tool frame
    singular = np.linalg.svd(np.array(rotvecs[1:]), compute_uv=False)
    assert singular[-1] > 0.25 * singular[0], f"rotations about all three axes: singular values {singular}"
    angles = [np.degrees(rotation_angle(a[:3, :3], b[:3, :3])) for i, a in enumerate(poses) for b in poses[i + 1:]]
    assert max(angles) > 60 and np.median(angles) > 25


def test_unreachable_views_fail_with_the_check_that_removed_them() -> None:
    far = look_at([3.0, 0.0, 1.0], [3.0, 0.0, 0.0], [-1.0, 0.0, 0.0])  # a camera 3 m away from the arm
    untilted = PoseGenConfig(candidates=10, tilt_deg=0, spin_deg=0, center_region=0.1)  # always in the image
    with pytest.raises(PoseGenerationError, match="most failed the workspace check"):
        generate_poses(5, far, INTR, BOARD, MOUNT, config=untilted)
    with pytest.raises(PoseGenerationError, match="most failed the reach check"):
        generate_poses(5, CAMERAS["top"], INTR, BOARD, MOUNT, reachable=lambda T: False, config=untilted)


def test_path_reach_refuses_a_pose_beyond_the_joint_limits(xarm6) -> None:
    kin, home = xarm6
    hub = kin.fk(home)
    reach = PathReach(kin, hub, home)
    assert reach(hub) and reach(interpolate(hub, hub, 1)[0])
    beyond = hub.copy()
    beyond[:3, 3] = [1.2, 0.0, 0.3]  # out of the xArm6's reach
    assert not reach(beyond)
    steps = interpolate(hub, beyond, 4)
    np.testing.assert_allclose(steps[-1], beyond)
    np.testing.assert_allclose(steps[0][:3, 3], hub[:3, 3] + (beyond[:3, 3] - hub[:3, 3]) / 4)


def test_path_reach_keeps_every_joint_above_the_table(xarm6) -> None:
    kin, home = xarm6

    class Model:  # the arm model, with joint positions the check can see
        lower, upper, ik, manipulability = kin.lower, kin.upper, kin.ik, kin.manipulability
        height = 0.3

        def joint_positions(self, q: np.ndarray) -> np.ndarray:
            return np.array([[0.0, 0.0, 0.27]] + [[0.3, 0.0, self.height]] * 5)

    model, hub = Model(), kin.fk(home)
    assert PathReach(model, hub, home)(hub)
    model.height = 0.05  # the wrist would touch the table
    assert not PathReach(model, hub, home)(hub)
