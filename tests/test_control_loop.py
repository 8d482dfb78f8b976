"""The control loop on the sim cell: paths, rotations, every safety limit, watchdogs, e-stop."""

from __future__ import annotations

import threading
import time
from typing import Iterator

import numpy as np
import pybullet as p
import pytest

from drivers import Cell
from drivers.arm import ArmState
from drivers.poses import make_pose, rotation_angle, rotvec_to_matrix
from rovid.backends import build_cell, resolve_config
from rovid.control_loop import ControlLoop, LoopConfig, MotionAborted
from rovid.motion import Action, Segment, Waypoint
from rovid.safety import JointCheck, SafetyLimits
from rovid.skills import Keypoint3D, SkillCall, compile_program
from sim_backends.world import world_of


def _cell(arm: str = "xarm6", realtime: bool = False) -> Cell:
    config = resolve_config("sim", None, arm)
    config.sections["sim"].update(realtime=realtime, objects=0, distractors=0, drawer=False)
    cell = build_cell(config)
    cell.connect()
    next(iter(cell.arms.values())).activate()
    return cell


@pytest.fixture(params=["xarm6", "ur5"])
def cell(request: pytest.FixtureRequest) -> Iterator[Cell]:
    c = _cell(request.param)
    yield c
    c.close()


def _loop(cell: Cell, limits: SafetyLimits | None = None, **config: float) -> ControlLoop:
    arm = next(iter(cell.arms.values()))
    limits = limits or SafetyLimits()
    return ControlLoop(arm, cell.clock, limits, LoopConfig(**config), JointCheck(arm.kinematics, limits))


def _distance_to_polyline(p: np.ndarray, poly: np.ndarray) -> float:
    best = np.inf
    for a, b in zip(poly[:-1], poly[1:]):
        t = np.clip((p - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0, 1)
        best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
    return best


def test_straight_move_reaches_the_target(cell: Cell) -> None:
    loop = _loop(cell)
    start = loop.arm.read_state().tcp_pose
    goal = make_pose(start[:3, :3], start[:3, 3] + [0.12, -0.1, -0.08])
    stats = loop.execute([Segment((Waypoint(goal, epsilon=0.002),))])
    end = loop.arm.read_state()
    assert np.linalg.norm(end.tcp_position - goal[:3, 3]) < 0.002
    assert rotation_angle(end.tcp_pose[:3, :3], goal[:3, :3]) < np.radians(0.5)
    path = np.array(stats.path)
    assert max(_distance_to_polyline(p, np.array([start[:3, 3], goal[:3, 3]])) for p in path) < 0.005
    commanded = np.linalg.norm(np.diff(np.array(stats.setpoints), axis=0), axis=1) / loop.config.period
    assert commanded.max() <= loop.limits.max_speed * 1.001, "commanded Cartesian speed within the limit"
    measured = np.linalg.norm(np.diff(path, axis=0), axis=1) / loop.config.period
    assert measured.max() <= loop.limits.max_speed * 1.25


def test_curved_path_is_followed_within_tolerance(cell: Cell) -> None:
    loop = _loop(cell)
    start = loop.arm.read_state().tcp_pose
    c = start[:3, 3] + [0.1, 0, -0.1]
    arc = [c + 0.1 * np.array([-np.cos(a), np.sin(a), 0]) for a in np.linspace(0, np.pi, 13)]
    calls = [SkillCall("follow", (tuple(Keypoint3D(f"w{i}", (0, 0), p - [0, 0, 0.04]) for i, p in enumerate(arc)),))]
    first = Segment((Waypoint(make_pose(start[:3, :3], arc[0]), epsilon=0.002),))
    stats = loop.execute([first, *compile_program(calls, make_pose(start[:3, :3], arc[0]))])
    n_first = len(stats.path)
    path = np.array(stats.path)
    dense = np.array([c + 0.1 * np.array([-np.cos(a), np.sin(a), 0]) for a in np.linspace(0, np.pi, 180)])
    errors = [_distance_to_polyline(p, dense) for p in path[n_first // 2:]]
    assert np.mean(errors) < 0.006 and max(errors) < 0.015
    assert np.linalg.norm(path[-1] - arc[-1]) < 0.015


def test_ninety_degree_rotation_about_a_drawn_centre(cell: Cell) -> None:
    loop = _loop(cell)
    start = loop.arm.read_state().tcp_pose
    centre = start[:3, 3] + [0.06, 0.0, 0.0]
    calls = [SkillCall("rotate", (Keypoint3D("center", (0, 0), centre - [0, 0, 0.2]), np.pi / 2))]
    loop.execute(compile_program(calls, start))
    end = loop.arm.read_state().tcp_pose
    R = rotvec_to_matrix([0, 0, np.pi / 2])
    expected = centre + R @ (start[:3, 3] - centre)
    np.testing.assert_allclose(end[:3, 3], expected, atol=0.004)
    assert rotation_angle(end[:3, :3], R @ start[:3, :3]) < np.radians(2.0)


def test_workspace_limit_stops_and_names_the_limit() -> None:
    cell = _cell()
    try:
        loop = _loop(cell, SafetyLimits(workspace_max=(0.75, 0.45, 0.3)))
        start = loop.arm.read_state().tcp_pose
        goal = make_pose(start[:3, :3], start[:3, 3] + [0, 0, 0.1])
        with pytest.raises(MotionAborted, match=r"workspace: setpoint z = 0\.30\d+ m is outside \[0\.005, 0\.300\] m") as e:
            loop.execute([Segment((Waypoint(goal),))])
        assert e.value.limit == "workspace"
        state = loop.arm.read_state()
        assert state.tcp_position[2] <= 0.302 and np.max(np.abs(state.dq)) < 0.01, "stopped at the boundary"
    finally:
        cell.close()


def _towards_the_ur5_base_axis(limits: SafetyLimits) -> tuple[MotionAborted, np.ndarray]:
    """Drive the UR5 TCP towards straight over its base (the shoulder singularity)."""
    cell = _cell("ur5")
    try:
        loop = _loop(cell, limits)
        start = loop.arm.read_state().tcp_pose
        with pytest.raises(MotionAborted) as e:
            loop.execute([Segment((Waypoint(make_pose(start[:3, :3], [0.0, 0.0, 0.45])),))])
        return e.value, loop.arm.read_state().tcp_position
    finally:
        cell.close()


OPEN_BOX = dict(workspace_min=(-0.8, -0.8, 0.005), workspace_max=(0.8, 0.8, 0.8))


def test_singularity_is_checked_before_sending() -> None:
    error, where = _towards_the_ur5_base_axis(SafetyLimits(min_manipulability=0.02, **OPEN_BOX))
    assert error.limit == "singularity"
    assert str(error).startswith("singularity: manipulability 0.01")
    assert where[0] > 0.12, "stopped well before the singular pose"


def test_default_limits_stop_before_the_singular_pose() -> None:
    error, where = _towards_the_ur5_base_axis(SafetyLimits(**OPEN_BOX))
    assert error.limit in ("singularity", "reachability"), str(error)
    assert where[0] > 0.09


def test_limits_faster_than_the_arm_are_refused() -> None:
    cell = _cell()
    try:
        with pytest.raises(ValueError, match="exceed the xarm6's caps"):
            _loop(cell, SafetyLimits(max_speed=0.5, max_step=0.05))
        with pytest.raises(ValueError, match="does not accept 33"):
            _loop(cell, rate_hz=33.0)
    finally:
        cell.close()


def test_stale_state_watchdog_stops_the_arm() -> None:
    cell = _cell()
    try:
        loop = _loop(cell)
        arm = loop.arm
        real_read = arm._read_state
        frozen: list[ArmState] = []

        def freezing_read() -> ArmState:  # the driver's state stream stalls after 10 reads
            if len(frozen) < 10:
                frozen.append(real_read())
                return frozen[-1]
            return frozen[-1]

        arm._read_state = freezing_read  # type: ignore[method-assign]
        start = real_read().tcp_pose
        with pytest.raises(MotionAborted, match=r"stale_state: no fresh arm state for 0\.1\d+ s \(limit 3 periods = 0\.150 s\)"):
            loop.execute([Segment((Waypoint(make_pose(start[:3, :3], start[:3, 3] + [0.2, 0, 0])),))])
        arm._read_state = real_read  # type: ignore[method-assign]
        assert np.max(np.abs(arm.read_state().dq)) < 0.01
    finally:
        cell.close()


def test_an_arm_blocked_by_an_obstacle_stops_on_the_tracking_limit() -> None:
    """A fixed block 6 cm under the gripper and a move 15 cm down: the arm presses on it,
    falls behind its setpoints and the loop stops it, naming the tracking limit."""
    cell = _cell()
    try:
        loop = _loop(cell)
        world = world_of(cell)
        start = loop.arm.read_state().tcp_pose
        below = start[:3, 3] - [0, 0, 0.06 + 0.02]
        with world.lock:
            box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.08, 0.08, 0.02], physicsClientId=world.client)
            p.createMultiBody(0, box, basePosition=below.tolist(), physicsClientId=world.client)
        goal = make_pose(start[:3, :3], start[:3, 3] - [0, 0, 0.15])
        with pytest.raises(MotionAborted, match=r"tracking: the TCP is \d+\.\d mm off the setpoint \(limit 20 mm\): blocked") as e:
            loop.execute([Segment((Waypoint(goal),), "press down")])
        assert e.value.limit == "tracking" and "(during press down)" in str(e.value)
        stopped = loop.arm.read_state().tcp_position
        world.settle(0.5)
        assert stopped[2] > below[2], "the block held the arm up"
        assert np.linalg.norm(loop.arm.read_state().tcp_position - stopped) < 0.002, "the arm holds where it stopped"
    finally:
        cell.close()


def test_a_held_up_cycle_skips_its_missed_deadlines_instead_of_bursting() -> None:
    """The realtime sim's world held for 0.12 s mid-move (a render or URDF load can): the loop
    wakes two or three deadlines late. Catching them up sent their deltas back to back, 18-24 mm
    ahead of the arm (the tracking check stopped it in 2 of 3 runs); skipped, the move goes on."""
    cell = _cell(realtime=True)
    try:
        loop = _loop(cell)
        world = world_of(cell)
        start = loop.arm.read_state().tcp_pose
        goal = make_pose(start[:3, :3], start[:3, 3] + [0, 0.25, 0])

        def hold_the_world() -> None:
            time.sleep(0.8)
            with world.lock:
                time.sleep(0.12)

        threading.Thread(target=hold_the_world, daemon=True).start()
        stats = loop.execute([Segment((Waypoint(goal, epsilon=0.005),))])
        assert max(stats.tracking_error) < 0.012, f"{max(stats.tracking_error) * 1000:.1f} mm off the setpoint"
        assert stats.skipped >= 2, "the deadlines missed during the hold were skipped"
    finally:
        cell.close()


def test_arm_fault_mid_motion_stops_and_reports() -> None:
    cell = _cell()
    try:
        loop = _loop(cell)
        start = loop.arm.read_state().tcp_pose
        real_send = loop.arm._send_tcp_delta
        count = [0]

        def faulting_send(delta, dt):  # the controller latches a fault on the 5th command
            count[0] += 1
            if count[0] == 5:
                loop.arm._fault = 31
            return real_send(delta, dt)

        loop.arm._send_tcp_delta = faulting_send  # type: ignore[method-assign]
        with pytest.raises(MotionAborted, match="arm_fault: the arm reports fault 31"):
            loop.execute([Segment((Waypoint(make_pose(start[:3, :3], start[:3, 3] + [0.15, 0, 0])),))])
    finally:
        cell.close()


def test_emergency_stop_mid_motion_halts_within_one_cycle() -> None:
    cell = _cell(realtime=True)
    try:
        loop = _loop(cell)
        arm = loop.arm
        start = arm.read_state().tcp_pose
        goal = make_pose(start[:3, :3], start[:3, 3] + [0.2, 0.1, 0])
        result: list[BaseException] = []
        done_at: list[float] = []

        def run() -> None:
            try:
                loop.execute([Segment((Waypoint(goal),))])
            except MotionAborted as e:
                result.append(e)
            done_at.append(time.perf_counter())

        worker = threading.Thread(target=run)
        worker.start()
        time.sleep(0.4)
        moving = arm.read_state()
        assert np.linalg.norm(moving.tcp_position - start[:3, 3]) > 0.01, "the arm is moving"
        pressed = time.perf_counter()
        loop.emergency_stop()
        worker.join(timeout=5)
        assert result and result[0].limit == "estop"
        assert done_at[0] - pressed <= loop.config.period * 1.5 + 0.05
        halted = arm.read_state()
        assert halted.fault_code != 0 and not halted.accepts_motion
        cell.clock.sleep_until(cell.clock.now() + 0.3)
        assert np.linalg.norm(arm.read_state().tcp_position - halted.tcp_position) < 0.005
        with pytest.raises(MotionAborted, match="e-stop is engaged"):
            loop.execute([Segment((Waypoint(goal),))])
    finally:
        cell.close()


def test_emergency_stop_between_the_flag_check_and_the_command_is_reported_as_the_estop() -> None:
    """The e-stop pressed after the loop checked its flag and before it sent the cycle's
    command: the faulted arm refuses the command, and the abort still names the e-stop
    (not a driver failure)."""
    cell = _cell()
    try:
        loop = _loop(cell)
        arm = loop.arm
        start = arm.read_state().tcp_pose
        goal = make_pose(start[:3, :3], start[:3, 3] + [0.2, 0.1, 0])
        send = arm.command_tcp_delta
        calls = []

        def command(delta, period):
            calls.append(delta)
            if len(calls) == 5:
                loop.emergency_stop()  # as from another thread, mid-cycle
            return send(delta, period)

        arm.command_tcp_delta = command
        with pytest.raises(MotionAborted) as aborted:
            loop.execute([Segment((Waypoint(goal),))])
        assert aborted.value.limit == "estop" and len(calls) == 5
        assert not arm.read_state().accepts_motion
    finally:
        cell.close()


def test_resume_after_stop_restarts_from_the_measured_pose() -> None:
    cell = _cell()
    try:
        loop = _loop(cell)
        arm = loop.arm
        start = arm.read_state().tcp_pose
        loop.emergency_stop()
        arm.clear_fault()
        loop.release_estop()
        arm.activate()
        goal = make_pose(start[:3, :3], start[:3, 3] + [0.05, 0, 0])
        stats = loop.execute([Segment((Waypoint(goal, epsilon=0.002),))])
        path = np.array(stats.path)
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert steps.max() < loop.limits.max_speed * loop.config.period * 1.2, "no jump on resume"
    finally:
        cell.close()


def test_rotation_waypoints_use_the_rotation_cost() -> None:
    from rovid.motion import keypoint_cost

    start = make_pose(np.eye(3), [0.5, 0.0, 0.2])
    c, axis = np.array([0.4, 0.0, 0.2]), np.array([0.0, 0.0, 1.0])
    R = rotvec_to_matrix([0, 0, 0.5])
    target = Waypoint(make_pose(R, c + R @ (start[:3, 3] - c)), Action.ROTATE, 0.01, center=c, axis=axis)
    assert keypoint_cost(start, target, start) == pytest.approx(0.5, abs=1e-9)
    assert keypoint_cost(target.pose, target, start) == pytest.approx(0.0, abs=1e-9)


def test_joint_limit_margin_stops_before_the_limit() -> None:
    cell = _cell()
    try:
        loop = _loop(cell, SafetyLimits(joint_margin=1.0))  # a wide margin the home pose just clears
        start = loop.arm.read_state().tcp_pose
        goal = make_pose(start[:3, :3], start[:3, 3] + [0, 0, -0.15])  # reaching down raises joint 3
        with pytest.raises(MotionAborted, match=r"joint_limit: joint 3 would reach -0\.80\d+ rad, limits \[-3\.927, 0\.192\] rad"):
            loop.execute([Segment((Waypoint(goal),))])
        assert loop.arm.read_state().tcp_position[2] > start[2, 3] - 0.1
    finally:
        cell.close()


def test_commanded_acceleration_stays_within_the_limit(cell: Cell) -> None:
    limits = SafetyLimits(max_acceleration=0.5)
    loop = _loop(cell, limits)
    start = loop.arm.read_state().tcp_pose
    stats = loop.execute([Segment((Waypoint(make_pose(start[:3, :3], start[:3, 3] + [0.15, 0.05, 0]), epsilon=0.002),))])
    p = np.array(stats.setpoints)
    accel = np.diff(p, n=2, axis=0) / loop.config.period**2
    assert np.abs(accel).max() <= 0.5 * 1.05, "per-axis acceleration within max_acceleration"


def test_step_cap_names_the_step_and_the_cap() -> None:
    from drivers.arm import TcpDelta
    from rovid.safety import SafetyMonitor, SafetyViolation

    monitor = SafetyMonitor(SafetyLimits(), period=0.05)
    cell = _cell()
    try:
        state = next(iter(cell.arms.values())).read_state()
        with pytest.raises(SafetyViolation, match=r"step_cap: TCP step 20\.0 mm in one cycle exceeds 15\.0 mm"):
            monitor.check_setpoint(state.tcp_pose, TcpDelta(np.array([0.02, 0, 0]), np.zeros(3)), state)
        with pytest.raises(SafetyViolation, match=r"step_cap: TCP rotation step 0\.1000 rad in one cycle exceeds 0\.06 rad"):
            monitor.check_setpoint(state.tcp_pose, TcpDelta(np.zeros(3), np.array([0, 0, 0.1])), state)
        with pytest.raises(ValueError, match=r"max_speed 0\.2 m/s at 20\.0 Hz needs steps above max_step 0\.005 m"):
            _loop(cell, SafetyLimits(max_step=0.005))
    finally:
        cell.close()
