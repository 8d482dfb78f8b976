"""Conformance of every ``Arm`` backend: same tests for the sim xArm6, sim UR5 and real arms."""

from __future__ import annotations

import numpy as np
import pytest

from drivers import Arm, Cell, NotActivated, sleep_for
from drivers.poses import rotation_angle, rotvec_to_matrix

DT = 0.05  # s, the 20 Hz control period every arm accepts


def arms(cell: Cell) -> list[Arm]:
    return list(cell.arms.values())


def drive(cell: Cell, arm: Arm, delta: np.ndarray, cycles: int) -> None:
    """Send ``delta`` every period for ``cycles`` periods, paced on the cell clock."""
    t = cell.clock.now()
    for k in range(cycles):
        arm.command_tcp_delta(delta, DT)
        cell.clock.sleep_until(t + (k + 1) * DT)


def test_info_is_readable_and_consistent(cell: Cell) -> None:
    for arm in arms(cell):
        info = arm.info
        assert info.dof == len(info.joint_lower) == len(info.joint_upper) == 6
        assert all(lo < hi for lo, hi in zip(info.joint_lower, info.joint_upper))
        assert 0 < info.max_tcp_speed <= 1.0 and info.accepts_rate(20.0)
        assert 0.05 <= info.gripper_max_opening <= 0.15


def test_state_shapes_and_units(cell: Cell) -> None:
    for arm in arms(cell):
        s0 = arm.read_state()
        assert s0.q.shape == s0.dq.shape == (arm.info.dof,)
        assert np.all(s0.q >= np.array(arm.info.joint_lower) - 1e-6)
        assert np.all(s0.q <= np.array(arm.info.joint_upper) + 1e-6)
        R = s0.tcp_pose[:3, :3]
        assert s0.tcp_pose.shape == (4, 4)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
        assert 0.1 < np.linalg.norm(s0.tcp_position) < 1.0, "TCP should be within reach, in metres"
        assert 0.0 <= s0.gripper_opening <= arm.info.gripper_max_opening + 1e-3
        assert s0.fault_code == 0 and not s0.accepts_motion, "connected but not activated"
        sleep_for(cell.clock, DT)
        assert arm.read_state().timestamp > s0.timestamp


def test_motion_is_refused_until_activated(cell: Cell) -> None:
    for arm in arms(cell):
        with pytest.raises(NotActivated, match="activate"):
            arm.command_tcp_delta(np.zeros(6), DT)
        arm.activate()
        assert arm.read_state().accepts_motion


def test_translation_delta_moves_tcp_by_that_delta(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        start = arm.read_state().tcp_pose
        step = np.array([0.004, -0.003, 0.002, 0, 0, 0])  # 5.4 mm per 50 ms = 0.11 m/s
        drive(cell, arm, step, 15)
        sleep_for(cell.clock, 0.5)
        end = arm.read_state().tcp_pose
        np.testing.assert_allclose(end[:3, 3] - start[:3, 3], 15 * step[:3], atol=0.002)
        assert rotation_angle(start[:3, :3], end[:3, :3]) < np.radians(0.5)


def test_rotation_delta_turns_tcp_about_its_point(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        start = arm.read_state().tcp_pose
        drive(cell, arm, np.array([0, 0, 0, 0, 0, 0.03]), 10)  # 0.3 rad about base z
        sleep_for(cell.clock, 0.5)
        end = arm.read_state().tcp_pose
        expected = rotvec_to_matrix([0, 0, 0.3]) @ start[:3, :3]
        assert rotation_angle(expected, end[:3, :3]) < np.radians(0.5)
        np.testing.assert_allclose(end[:3, 3], start[:3, 3], atol=0.002)


def test_oversized_delta_is_capped_to_max_speed(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        sent = arm.command_tcp_delta(np.array([0.5, 0, 0, 0, 0, 0]), DT)
        assert np.linalg.norm(sent.translation) == pytest.approx(arm.info.max_tcp_speed * DT)
        arm.stop()


def test_gripper_closes_and_opens(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        closed = arm.set_gripper(0.0)
        assert closed < 0.003
        opened = arm.set_gripper(arm.info.gripper_max_opening)
        assert opened == pytest.approx(arm.info.gripper_max_opening, abs=0.003)
        half = arm.set_gripper(0.04)
        assert half == pytest.approx(0.04, abs=0.003)


def test_stop_halts_motion_and_holds(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        drive(cell, arm, np.array([0.0, 0.006, -0.004, 0, 0, 0]), 6)
        arm.stop()
        held = arm.read_state()
        assert np.max(np.abs(held.dq)) < 0.01
        sleep_for(cell.clock, 0.5)
        later = arm.read_state()
        assert np.linalg.norm(later.tcp_position - held.tcp_position) < 0.001
        arm.stop()  # safe twice
        assert arm.read_state().accepts_motion, "a controlled stop does not latch a fault"


def test_emergency_stop_latches_until_cleared(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        drive(cell, arm, np.array([0.005, 0, 0, 0, 0, 0]), 3)
        arm.emergency_stop()
        state = arm.read_state()
        assert state.fault_code != 0 and not state.accepts_motion
        with pytest.raises(NotActivated, match="clear_fault"):
            arm.command_tcp_delta(np.zeros(6), DT)
        arm.clear_fault()
        with pytest.raises(NotActivated):
            arm.command_tcp_delta(np.zeros(6), DT)
        arm.activate()
        arm.command_tcp_delta(np.zeros(6), DT)


def test_targets_restart_from_measured_pose_after_stop(cell: Cell) -> None:
    """After a stop the next delta moves from where the arm is, not from an old target."""
    for arm in arms(cell):
        arm.activate()
        drive(cell, arm, np.array([0.006, 0, 0, 0, 0, 0]), 4)
        arm.stop()
        held = arm.read_state().tcp_pose
        drive(cell, arm, np.array([0, 0, 0.002, 0, 0, 0]), 1)
        sleep_for(cell.clock, 0.4)
        moved = arm.read_state().tcp_pose[:3, 3] - held[:3, 3]
        np.testing.assert_allclose(moved, [0, 0, 0.002], atol=0.001)


def test_close_is_idempotent(cell: Cell) -> None:
    for arm in arms(cell):
        arm.activate()
        arm.close()
        arm.close()
        assert not arm.is_connected
