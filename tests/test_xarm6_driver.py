"""``drivers.xarm6.XArm6`` against a double of ``xarm.wrapper.XArmAPI`` (no SDK, no arm needed)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from sdk_doubles.clock import ManualClock, drive
from sdk_doubles.xarm_api import FakeXArmController, factory

from drivers import ArmFault, ConfigError, ConnectionLost, MissingDependency, NotActivated
from drivers.config import DeviceSpec, build_device_config
from drivers.poses import rotation_angle, rotvec_to_matrix
from drivers.xarm6 import SOFTWARE_ESTOP, XArm6, XArm6Config, open_sdk_api

DT = 0.05
IP = "192.168.1.185"


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def ctrl(clock: ManualClock) -> FakeXArmController:
    return FakeXArmController(clock)


def make_arm(ctrl: FakeXArmController, clock: ManualClock, **overrides: object) -> XArm6:
    params = {"ip": IP, "retry_delay": 0.0, "workspace_min": (0.1, -0.5, 0.0), "workspace_max": (0.8, 0.5, 0.6), **overrides}
    return XArm6("xarm6", XArm6Config(**params), clock=clock, api_factory=factory(ctrl))


@pytest.fixture
def arm(ctrl: FakeXArmController, clock: ManualClock) -> XArm6:
    a = make_arm(ctrl, clock)
    a.connect()
    return a


def names(ctrl: FakeXArmController) -> list[str]:
    return [c[0] for c in ctrl.calls if not c[0].startswith("get_")]


def test_connect_clears_faults_and_applies_settings_in_order(arm: XArm6, ctrl: FakeXArmController) -> None:
    assert names(ctrl) == [
        "connect", "clean_warn", "clean_error", "motion_enable", "set_collision_sensitivity",
        "set_self_collision_detection", "set_tcp_offset", "set_tcp_load", "set_reduced_tcp_boundary", "set_fence_mode",
        "set_mode", "set_state", "set_gripper_mode", "set_gripper_enable", "set_gripper_speed",
    ]
    assert ctrl.calls_named("set_mode")[0][1] == (0,) and ctrl.calls_named("set_state")[0][1] == (0,)
    assert ctrl.settings["collision_sensitivity"] == 3
    np.testing.assert_allclose(ctrl.settings["tcp_offset"], [0, 0, 172, 0, 0, 0])  # mm, deg
    assert ctrl.settings["tcp_load"] == (0.82, pytest.approx([0.0, 0.0, 48.0]))  # kg, mm
    assert ctrl.boundary == [800, 100, 500, -500, 600, 0]  # x_max, x_min, y_max, y_min, z_max, z_min [mm]
    assert ctrl.fence is True


def test_read_state_converts_mm_and_degrees_to_si(arm: XArm6, ctrl: FakeXArmController) -> None:
    ctrl.position = np.array([412.0, -35.5, 250.0])
    s = arm.read_state()
    np.testing.assert_allclose(s.tcp_position, [0.412, -0.0355, 0.25])
    np.testing.assert_allclose(s.tcp_pose[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-9)  # roll 180 deg: tool down
    np.testing.assert_allclose(s.q, np.radians([0, -30, -40, 0, 70, 0]))
    assert s.gripper_opening == pytest.approx(0.085) and s.fault_code == 0 and not s.accepts_motion


def test_activate_enters_cartesian_velocity_mode(arm: XArm6, ctrl: FakeXArmController) -> None:
    ctrl.calls.clear()
    arm.activate()
    assert names(ctrl) == ["motion_enable", "set_mode", "set_state"]
    assert ctrl.mode == 5 and arm.read_state().accepts_motion


def test_a_delta_becomes_a_velocity_in_mm_and_deg_per_s_with_a_deadman(arm: XArm6, ctrl: FakeXArmController) -> None:
    arm.activate()
    ctrl.calls.clear()
    arm.command_tcp_delta(np.array([0.004, 0.0, -0.002, 0.0, 0.0, 0.03]), DT)
    (_, args, kwargs), = ctrl.calls_named("vc_set_cartesian_velocity")
    deadman = 1.5 * DT
    np.testing.assert_allclose(args[0], [4.0 / deadman, 0.0, -2.0 / deadman, 0.0, 0.0, np.degrees(0.03 / deadman)], atol=1e-6)
    assert kwargs == {"is_radian": False, "is_tool_coord": False, "duration": pytest.approx(deadman)}


def test_translation_lands_on_the_commanded_deltas(arm: XArm6, ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm.activate()
    start = arm.read_state().tcp_pose
    drive(arm, clock, [0.004, -0.003, 0.002, 0, 0, 0], 15)
    clock.sleep(0.5)
    end = arm.read_state().tcp_pose
    np.testing.assert_allclose(end[:3, 3] - start[:3, 3], 15 * np.array([0.004, -0.003, 0.002]), atol=2e-4)
    assert rotation_angle(start[:3, :3], end[:3, :3]) < 1e-6


def test_rotation_turns_about_the_base_axis(arm: XArm6, clock: ManualClock) -> None:
    arm.activate()
    start = arm.read_state().tcp_pose
    drive(arm, clock, [0, 0, 0, 0, 0, 0.03], 10)
    clock.sleep(0.5)
    end = arm.read_state().tcp_pose
    assert rotation_angle(rotvec_to_matrix([0, 0, 0.3]) @ start[:3, :3], end[:3, :3]) < np.radians(0.05)
    np.testing.assert_allclose(end[:3, 3], start[:3, 3], atol=1e-9)


def test_the_deadman_stops_the_arm_when_commands_stop(arm: XArm6, ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm.activate()
    arm.command_tcp_delta(np.array([0.005, 0, 0, 0, 0, 0]), DT)
    clock.sleep(1.5 * DT)
    assert not ctrl.moving
    here = ctrl.position.copy()
    clock.sleep(1.0)  # no command: the arm stays put
    np.testing.assert_allclose(ctrl.position, here)
    np.testing.assert_allclose(here[0] - 300.0, 5.0, atol=1e-6)


def test_stop_zeroes_the_velocity_and_targets_restart_from_the_measured_pose(
        arm: XArm6, ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.006, 0, 0, 0, 0, 0], 4)
    arm.stop()
    (_, args, kwargs) = ctrl.calls_named("vc_set_cartesian_velocity")[-1]
    assert args[0] == [0.0] * 6 and kwargs["duration"] == 0
    held = arm.read_state().tcp_pose  # short of the last target: stop() cut the last command
    assert arm._tcp_target()[0, 3] == pytest.approx(held[0, 3])
    drive(arm, clock, [0, 0, 0.002, 0, 0, 0], 1)
    clock.sleep(0.4)
    np.testing.assert_allclose(arm.read_state().tcp_position - held[:3, 3], [0, 0, 0.002], atol=1e-6)


def test_a_controller_error_is_a_fault_with_the_sdk_meaning(arm: XArm6, ctrl: FakeXArmController) -> None:
    arm.activate()
    ctrl.raise_error(22)  # reported through the error/warn callback
    s = arm.read_state()
    assert s.fault_code == 22 and "self-collision" in s.fault_message and not s.accepts_motion
    with pytest.raises(NotActivated, match="fault 22"):
        arm.command_tcp_delta(np.zeros(6), DT)
    arm.clear_fault()
    assert arm.read_state().fault_code == 0
    arm.activate()
    arm.command_tcp_delta(np.zeros(6), DT)


@pytest.mark.parametrize("code, words", [(1, "Emergency Stop Button"), (24, "speed exceeds"), (31, "abnormal current"),
                                         (35, "safety boundary"), (23, "joint angle")])
def test_faults_that_persist_refuse_activation_with_their_meaning(
        arm: XArm6, ctrl: FakeXArmController, code: int, words: str) -> None:
    ctrl.raise_error(code, persistent=True)
    with pytest.raises(ArmFault, match=words) as e:
        arm.clear_fault()
    assert e.value.code == code
    with pytest.raises(ArmFault, match=f"fault {code}"):
        arm.activate()


def test_an_error_racing_a_command_raises_arm_fault(arm: XArm6, ctrl: FakeXArmController) -> None:
    arm.activate()
    ctrl.error_code = 31  # set on the controller; the callback has not arrived yet
    with pytest.raises(ArmFault, match="abnormal current") as e:
        arm.command_tcp_delta(np.zeros(6), DT)
    assert e.value.code == 31


def test_the_safety_boundary_from_the_workspace_box_stops_the_arm(arm: XArm6, ctrl: FakeXArmController,
                                                                   clock: ManualClock) -> None:
    ctrl.position = np.array([300.0, 0.0, 595.0])
    arm.activate()
    with pytest.raises(NotActivated, match="fault 35: safety boundary"):
        drive(arm, clock, [0, 0, 0.01, 0, 0, 0], 3)
    assert arm.read_state().fault_code == 35 and ctrl.position[2] <= 601.0


def test_emergency_stop_latches_until_cleared(arm: XArm6, ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.005, 0, 0, 0, 0, 0], 2)
    arm.emergency_stop()
    assert ctrl.state == 4 and not ctrl.moving
    s = arm.read_state()
    assert s.fault_code == SOFTWARE_ESTOP and not s.accepts_motion
    with pytest.raises(NotActivated, match="clear_fault"):
        arm.command_tcp_delta(np.zeros(6), DT)
    arm.clear_fault()
    arm.activate()
    arm.command_tcp_delta(np.zeros(6), DT)


def test_a_network_drop_reconnects_and_resumes_from_the_measured_pose(
        arm: XArm6, ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.004, 0, 0, 0, 0, 0], 3)
    ctrl.drop_link(reachable=True)
    ctrl.position = ctrl.position + [0.0, 15.0, 0.0]  # the arm is elsewhere when the link comes back
    ctrl.calls.clear()
    s = arm.read_state()
    assert names(ctrl)[:2] == ["disconnect", "connect"] and "set_mode" in names(ctrl)
    assert ctrl.mode == 5 and s.accepts_motion
    before = s.tcp_position.copy()
    drive(arm, clock, [0, 0, 0.002, 0, 0, 0], 1)
    clock.sleep(0.3)
    np.testing.assert_allclose(arm.read_state().tcp_position - before, [0, 0, 0.002], atol=1e-6)


def test_reconnect_gives_up_after_bounded_tries_and_cleans_up(arm: XArm6, ctrl: FakeXArmController) -> None:
    ctrl.drop_link(reachable=False)
    ctrl.calls.clear()
    with pytest.raises(ConnectionLost, match="unreachable after 3 tries") as e:
        arm.read_state()
    assert str(e.value.__cause__) == "connect socket failed"
    assert names(ctrl) == ["disconnect"] + ["connect", "disconnect"] * 3


def test_connect_retries_then_succeeds(ctrl: FakeXArmController, clock: ManualClock) -> None:
    ctrl.failed_connects = 2
    arm = make_arm(ctrl, clock)
    arm.connect()
    assert [c[0] for c in ctrl.calls][:5] == ["connect", "disconnect", "connect", "disconnect", "connect"]
    assert arm.read_state().fault_code == 0


def test_connect_with_the_estop_pressed_reports_the_fault(ctrl: FakeXArmController, clock: ManualClock) -> None:
    ctrl.raise_error(1, persistent=True)
    arm = make_arm(ctrl, clock)
    arm.connect()
    s = arm.read_state()
    assert s.fault_code == 1 and "Emergency Stop" in s.fault_message
    assert "set_collision_sensitivity" not in names(ctrl)  # applied at activate() once the fault is gone


def test_gripper_opening_in_metres(arm: XArm6, ctrl: FakeXArmController) -> None:
    arm.activate()
    assert arm.set_gripper(0.04) == pytest.approx(0.04)
    assert ctrl.calls_named("set_gripper_position")[-1][1][0] == pytest.approx(400.0)  # pulses
    ctrl.gripper_block = 300.0  # an object 30 mm wide
    assert arm.set_gripper(0.0) == pytest.approx(0.03)
    assert arm.read_state().gripper_opening == pytest.approx(0.03)


def test_placeholder_address_fails_at_once(ctrl: FakeXArmController, clock: ManualClock) -> None:
    arm = make_arm(ctrl, clock, ip="192.0.2.10")
    with pytest.raises(ConnectionLost, match="placeholder"):
        arm.connect()
    assert ctrl.calls == []


def test_config_errors_name_the_field() -> None:
    spec = DeviceSpec("arm", "xarm6", "xarm6", {"ip": IP, "collision_sensitivity": 9})
    with pytest.raises(ConfigError, match=r"\[arms.xarm6\]: collision_sensitivity"):
        build_device_config(XArm6Config, spec)
    with pytest.raises(ConfigError, match="ip: 'arm.local' is not an IP"):
        XArm6Config(ip="arm.local")
    with pytest.raises(ConfigError, match="workspace_min"):
        XArm6Config(ip=IP, workspace_min=(0.5, 0, 0), workspace_max=(0.4, 1, 1))


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "xarm.wrapper", None)
    with pytest.raises(MissingDependency, match=r"xarm-python-sdk.*rovid\[hardware\]"):
        open_sdk_api(IP)
