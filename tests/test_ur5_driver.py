"""``drivers.ur5.UR5`` against doubles of ur_rtde's interfaces and the Robotiq URCap socket."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from sdk_doubles.clock import ManualClock, drive
from sdk_doubles.rtde import FakeDashboard, FakeRobotiqSocket, FakeRTDEControl, FakeRTDEReceive, FakeURController

from drivers import ArmFault, ConfigError, ConnectionLost, MissingDependency, NotActivated
from drivers.poses import rotation_angle, rotvec_to_matrix
from drivers.robotiq import RobotiqGripper
from drivers.ur5 import FAULT_SCRIPT_STOPPED, FAULT_SOFTWARE_ESTOP, UR5, RtdeLink, UR5Config, open_rtde

DT = 0.05
IP = "192.168.1.102"


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def ctrl(clock: ManualClock) -> FakeURController:
    return FakeURController(clock)


@pytest.fixture
def gripper_socket() -> FakeRobotiqSocket:
    return FakeRobotiqSocket()


def make_arm(ctrl: FakeURController, clock: ManualClock, sock: FakeRobotiqSocket, **overrides: object) -> UR5:
    def rtde_factory(ip: str, frequency: float) -> RtdeLink:
        ctrl.log("open", ip, frequency)
        if not ctrl.reachable:
            raise RuntimeError(f"Error: Could not connect to: {ip} at 30004, verify the IP")
        ctrl.link_up = True
        return RtdeLink(FakeRTDEControl(ctrl), FakeRTDEReceive(ctrl), FakeDashboard(ctrl))

    def gripper_factory(host: str, port: int, clk: ManualClock) -> RobotiqGripper:
        return RobotiqGripper(host, port, clk, socket_factory=lambda h, p, t: sock)

    config = UR5Config(**{"ip": IP, "retry_delay": 0.0, **overrides})
    return UR5("ur5", config, clock=clock, rtde_factory=rtde_factory, gripper_factory=gripper_factory)


@pytest.fixture
def arm(ctrl: FakeURController, clock: ManualClock, gripper_socket: FakeRobotiqSocket) -> UR5:
    a = make_arm(ctrl, clock, gripper_socket)
    a.connect()
    return a


def test_connect_sets_tool_and_payload_and_activates_the_gripper(arm: UR5, ctrl: FakeURController,
                                                                 gripper_socket: FakeRobotiqSocket) -> None:
    assert ctrl.calls[0] == ("open", (IP, 125.0))
    assert ctrl.tcp_offset == [0.0, 0.0, 0.15, 0.0, 0.0, 0.0] and ctrl.payload == (0.9, [0.0, 0.0, 0.06])
    assert gripper_socket.sent[:3] == ["GET STA", "SET ACT 0", "SET ACT 1"]
    assert "setWatchdog" not in " ".join(ctrl.names())  # armed at activate()


def test_read_state_maps_the_rotation_vector_pose(arm: UR5, ctrl: FakeURController) -> None:
    s = arm.read_state()
    np.testing.assert_allclose(s.tcp_position, [0.4, -0.1, 0.35])
    np.testing.assert_allclose(s.tcp_pose[:3, :3], rotvec_to_matrix([0, 3.14159, 0]))
    assert s.fault_code == 0 and not s.accepts_motion and s.gripper_opening == pytest.approx(0.085)


def test_activate_arms_the_watchdog_and_commands_are_servol_with_the_period(arm: UR5, ctrl: FakeURController) -> None:
    arm.activate()
    assert ("control.setWatchdog", (1.0,)) in ctrl.calls
    ctrl.calls.clear()
    arm.command_tcp_delta(np.array([0.004, 0, 0, 0, 0, 0]), DT)
    (name, args), = [c for c in ctrl.calls if c[0] == "control.servoL"]
    np.testing.assert_allclose(args[0][:3], [0.404, -0.1, 0.35])
    np.testing.assert_allclose(args[0][3:], [0, 3.14159, 0], atol=1e-9)
    assert args[1:] == (0.0, 0.0, DT, 0.1, 300.0)
    assert [c[0] for c in ctrl.calls if c[0].startswith("control.") and "Period" in c[0]] == ["control.initPeriod"]


def test_wait_period_keeps_commands_one_rtde_cycle_apart(arm: UR5, ctrl: FakeURController, clock: ManualClock) -> None:
    arm.activate()
    arm.command_tcp_delta(np.zeros(6), 0.01)  # a burst: no sleep between commands
    t = clock.now()
    arm.command_tcp_delta(np.zeros(6), 0.01)
    assert clock.now() - t == pytest.approx(1 / 125.0)
    t = clock.now()
    clock.sleep(DT)
    arm.command_tcp_delta(np.zeros(6), DT)  # a paced loop never waits
    assert clock.now() - t == pytest.approx(DT)


def test_translation_and_rotation_reach_the_commanded_deltas(arm: UR5, clock: ManualClock) -> None:
    arm.activate()
    start = arm.read_state().tcp_pose
    drive(arm, clock, [0.004, -0.003, 0.002, 0, 0, 0.02], 15)
    clock.sleep(0.5)
    end = arm.read_state().tcp_pose
    np.testing.assert_allclose(end[:3, 3] - start[:3, 3], 15 * np.array([0.004, -0.003, 0.002]), atol=1e-4)
    assert rotation_angle(rotvec_to_matrix([0, 0, 0.3]) @ start[:3, :3], end[:3, :3]) < 1e-3


def test_stop_restarts_targets_from_the_measured_pose(arm: UR5, ctrl: FakeURController, clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.006, 0, 0, 0, 0, 0], 4)
    arm.stop()
    assert "control.servoStop" in ctrl.names()
    held = arm.read_state().tcp_pose
    np.testing.assert_allclose(arm._tcp_target(), held)
    drive(arm, clock, [0, 0, 0.002, 0, 0, 0], 1)
    clock.sleep(0.5)
    np.testing.assert_allclose(arm.read_state().tcp_position - held[:3, 3], [0, 0, 0.002], atol=1e-5)


def test_a_protective_stop_is_a_fault_and_targets_restart_after_it(arm: UR5, ctrl: FakeURController,
                                                                    clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.006, 0, 0, 0, 0, 0], 3)
    ctrl.protective_stop()
    s = arm.read_state()
    assert s.fault_code == 3 and "protective stop" in s.fault_message and not s.accepts_motion
    with pytest.raises(NotActivated, match="fault 3"):
        arm.command_tcp_delta(np.zeros(6), DT)
    with pytest.raises(ArmFault, match="wait 5 s"):
        arm.clear_fault()  # the controller refuses within 5 s of the stop
    clock.sleep(5.0)
    arm.clear_fault()
    names = [n for n in ctrl.names() if n.startswith("dashboard.") or n == "control.reuploadScript"]
    assert names[-5:] == ["dashboard.connect", "dashboard.closeSafetyPopup", "dashboard.unlockProtectiveStop",
                          "dashboard.disconnect", "control.reuploadScript"]
    arm.activate()
    here = arm.read_state().tcp_pose
    drive(arm, clock, [0, 0.002, 0, 0, 0, 0], 1)
    clock.sleep(0.5)
    np.testing.assert_allclose(arm.read_state().tcp_position - here[:3, 3], [0, 0.002, 0], atol=1e-5)


@pytest.mark.parametrize("mode, words", [(7, "robot emergency stop"), (5, "safeguard stop"), (9, "safety fault")])
def test_safety_modes_map_to_faults(arm: UR5, ctrl: FakeURController, mode: int, words: str) -> None:
    arm.activate()
    ctrl.safety_mode = mode
    s = arm.read_state()
    assert s.fault_code == mode and words in s.fault_message
    with pytest.raises(ArmFault, match=words) as e:
        arm.clear_fault()
    assert e.value.code == mode


def test_robot_powered_off_is_a_fault(arm: UR5, ctrl: FakeURController) -> None:
    ctrl.robot_mode = 3
    s = arm.read_state()
    assert s.fault_code == 103 and "power off" in s.fault_message


def test_the_watchdog_stops_the_script_when_commands_stop(arm: UR5, ctrl: FakeURController, clock: ManualClock) -> None:
    arm.activate()
    clock.sleep(0.9)
    assert arm.read_state().accepts_motion  # read_state kicks it
    clock.sleep(1.2)  # nothing reaches the controller for > 1 s
    s = arm.read_state()
    assert s.fault_code == FAULT_SCRIPT_STOPPED and "watchdog" in s.fault_message
    arm.clear_fault()
    arm.activate()
    assert ctrl.names().count("control.setWatchdog") == 2  # a new program needs a new watchdog
    arm.command_tcp_delta(np.zeros(6), DT)


def test_emergency_stop_latches_until_cleared(arm: UR5, ctrl: FakeURController, clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.005, 0, 0, 0, 0, 0], 2)
    arm.emergency_stop()
    assert ctrl.names()[-2:] == ["control.servoStop", "control.stopScript"]
    assert arm.read_state().fault_code == FAULT_SOFTWARE_ESTOP
    with pytest.raises(NotActivated, match="clear_fault"):
        arm.command_tcp_delta(np.zeros(6), DT)
    arm.clear_fault()
    arm.activate()
    arm.command_tcp_delta(np.zeros(6), DT)


def test_a_network_drop_reconnects_and_resumes_from_the_measured_pose(arm: UR5, ctrl: FakeURController,
                                                                       clock: ManualClock) -> None:
    arm.activate()
    drive(arm, clock, [0.006, 0, 0, 0, 0, 0], 3)  # the last target is still ahead of the arm
    ctrl.drop_link(reachable=True)
    s = arm.read_state()
    assert "receive.reconnect" in ctrl.names() and "control.reconnect" in ctrl.names() and s.accepts_motion
    assert ctrl.names().count("control.setWatchdog") == 2
    drive(arm, clock, [0, 0, 0.002, 0, 0, 0], 1)
    clock.sleep(0.5)
    np.testing.assert_allclose(arm.read_state().tcp_position - s.tcp_position, [0, 0, 0.002], atol=1e-5)


def test_reconnect_is_bounded_and_cleans_up(arm: UR5, ctrl: FakeURController) -> None:
    ctrl.drop_link(reachable=False)
    ctrl.calls.clear()
    with pytest.raises(ConnectionLost, match="unreachable after 3 tries"):
        arm.read_state()
    assert ctrl.names().count("receive.reconnect") == 3 and ctrl.names().count("control.disconnect") == 3


def test_unreachable_controller_fails_connect_with_the_sdk_error(ctrl: FakeURController, clock: ManualClock,
                                                                 gripper_socket: FakeRobotiqSocket) -> None:
    ctrl.reachable = False
    arm = make_arm(ctrl, clock, gripper_socket)
    with pytest.raises(ConnectionLost, match="unreachable after 3 tries.*verify the IP") as e:
        arm.connect()
    assert isinstance(e.value.__cause__, RuntimeError)


def test_an_sdk_runtime_error_becomes_connection_lost(arm: UR5, ctrl: FakeURController) -> None:
    arm.activate()
    ctrl.link_up = False
    ctrl.reachable = True
    arm.read_state()  # reconnects
    ctrl.link_up = False
    ctrl.reachable = False
    with pytest.raises(ConnectionLost):
        arm.command_tcp_delta(np.zeros(6), DT)


def test_robotiq_opening_and_force_mapping(arm: UR5, gripper_socket: FakeRobotiqSocket) -> None:
    arm.activate()
    assert arm.set_gripper(0.0425, force=127.5) == pytest.approx(0.085 * (1 - 128 / 255))
    assert "SET POS 128 SPE 255 FOR 128 GTO 1" in gripper_socket.sent
    gripper_socket.object_at = 200
    assert arm.set_gripper(0.0) == pytest.approx(0.085 * (1 - 200 / 255))


def test_a_long_gripper_move_keeps_the_watchdog_fed(arm: UR5, ctrl: FakeURController, clock: ManualClock,
                                                    gripper_socket: FakeRobotiqSocket) -> None:
    arm.activate()
    gripper_socket.moving_polls = 150  # 1.5 s of "moving" at 10 ms polls, longer than the 1 s watchdog
    t0 = clock.now()
    arm.set_gripper(0.0)
    assert clock.now() - t0 > 1.2
    assert arm.read_state().accepts_motion


def test_placeholder_and_config_errors(ctrl: FakeURController, clock: ManualClock,
                                       gripper_socket: FakeRobotiqSocket) -> None:
    with pytest.raises(ConnectionLost, match="placeholder"):
        make_arm(ctrl, clock, gripper_socket, ip="192.0.2.20").connect()
    with pytest.raises(ConfigError, match="servo_gain"):
        UR5Config(ip=IP, servo_gain=5000)
    with pytest.raises(ConfigError, match="control_rates_hz"):
        UR5Config(ip=IP, control_rates_hz=(500.0,))


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rtde_receive", None)
    with pytest.raises(MissingDependency, match=r"ur-rtde.*rovid\[hardware\]"):
        open_rtde(IP, 125.0)


def test_the_real_sdk_refuses_an_unreachable_host_quickly() -> None:
    """The real ur_rtde, no robot: a refused connection is a RuntimeError the driver wraps."""
    pytest.importorskip("rtde_receive", reason="ur-rtde not installed (pip install 'rovid[hardware]')")
    arm = UR5("ur5", UR5Config(ip="127.0.0.1", connect_attempts=1, gripper="none"))
    with pytest.raises(ConnectionLost, match="unreachable after 1 tries"):
        arm.connect()
