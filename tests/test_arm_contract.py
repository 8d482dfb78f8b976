"""The shared logic of ``drivers.arm.Arm``: lifecycle, command validation and capping.

``PointArm`` below is the smallest honest backend: a kinematic TCP that reaches each
commanded target at once. It records every hook call so tests can assert exactly what
reached the "hardware".
"""

import logging

import numpy as np
import pytest

from drivers.arm import Arm, ArmInfo, ArmState, Lifecycle, TcpDelta
from drivers.errors import CommandRejected, ConnectionLost, NotActivated
from drivers.poses import make_pose, rotation_angle, rotvec_to_matrix, rpy_to_matrix

# An xArm6-like arm: 0.25 m/s and 1 rad/s TCP caps, 100 or 250 Hz command rates,
# an 85 mm gripper.
INFO = ArmInfo(
    model="PointArm6",
    dof=6,
    joint_lower=(-6.28, -2.06, -3.92, -6.28, -1.69, -6.28),
    joint_upper=(6.28, 2.09, 0.19, 6.28, 3.14, 6.28),
    max_tcp_speed=0.25,
    max_tcp_rot_speed=1.0,
    control_rates_hz=(100.0, 250.0),
    gripper_max_opening=0.085,
)
DT = 0.01  # s, 100 Hz
HOME = make_pose(rpy_to_matrix([np.pi, 0.0, 0.0]), [0.3, 0.0, 0.4])  # gripper pointing down


class PointArm(Arm):
    """A kinematic arm: commanded TCP deltas are integrated instantly into the measured pose."""

    def __init__(self, name: str = "left", info: ArmInfo = INFO, fail_connect: bool = False):
        super().__init__(name, info)
        self.calls: list[str] = []
        self.sent: list[tuple[TcpDelta, float]] = []
        self.gripper_commands: list[tuple[float, float, bool]] = []
        self.fail_connect = fail_connect
        self.pose = HOME.copy()
        self.target = HOME.copy()
        self.gripper = 0.085
        self.enabled = False
        self.fault_code = 0
        self.fault_message = ""
        self.t = 0.0

    def _connect(self) -> None:
        self.calls.append("connect")
        if self.fail_connect:
            raise ConnectionLost(f"arm {self.name}: no answer from 192.168.1.201; check the cable")

    def _activate(self) -> None:
        self.calls.append("activate")
        self.target = self.pose.copy()
        self.enabled = True

    def _deactivate(self) -> None:
        self.calls.append("deactivate")
        self.enabled = False

    def _close(self) -> None:
        self.calls.append("close")

    def _read_state(self) -> ArmState:
        return ArmState(
            timestamp=self.t,
            q=np.zeros(6),
            dq=np.zeros(6),
            tcp_pose=self.pose.copy(),
            gripper_opening=self.gripper,
            fault_code=self.fault_code,
            fault_message=self.fault_message,
            accepts_motion=self.enabled and self.fault_code == 0,
        )

    def _tcp_target(self):
        return self.target.copy()

    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        self.calls.append("send_tcp_delta")
        self.sent.append((delta, dt))
        self.target = delta.apply(self.target)
        self.pose = self.target.copy()
        self.t += dt

    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        self.calls.append("send_gripper")
        self.gripper_commands.append((opening, force, wait))
        self.gripper = opening
        return self.gripper

    def _stop(self) -> None:
        self.calls.append("stop")
        self.target = self.pose.copy()

    def _emergency_stop(self) -> None:
        self.calls.append("emergency_stop")
        self.fault_code, self.fault_message = 1, "emergency stop"

    def _clear_fault(self) -> None:
        self.calls.append("clear_fault")
        self.fault_code, self.fault_message = 0, ""
        self.enabled = False


@pytest.fixture
def arm() -> PointArm:
    """A connected and activated arm; hook calls of the setup are cleared."""
    a = PointArm()
    a.connect()
    a.activate()
    a.calls.clear()
    return a


def assert_nothing_sent(a: PointArm) -> None:
    assert a.sent == []
    assert "send_tcp_delta" not in a.calls
    np.testing.assert_array_equal(a.target, HOME)
    np.testing.assert_array_equal(a.pose, HOME)


# -- ArmInfo ---------------------------------------------------------------------------------


def test_arm_info_accepts_rate():
    assert INFO.accepts_rate(100.0)
    assert INFO.accepts_rate(1.0 / 0.004)
    assert INFO.accepts_rate(100.0 + 5e-7)
    assert not INFO.accepts_rate(100.0 + 1e-3)
    assert not INFO.accepts_rate(50.0)


# -- lifecycle -------------------------------------------------------------------------------


def test_constructing_does_no_io():
    a = PointArm()
    assert a.lifecycle is Lifecycle.UNCONFIGURED
    assert not a.is_connected
    assert a.calls == []
    assert a.info.max_tcp_speed == 0.25  # readable before connecting


def test_lifecycle_states_and_hook_order():
    a = PointArm()
    a.connect()
    assert a.lifecycle is Lifecycle.CONNECTED and a.is_connected
    a.activate()
    assert a.lifecycle is Lifecycle.ACTIVE and a.is_connected
    a.deactivate()
    assert a.lifecycle is Lifecycle.CONNECTED
    a.close()
    assert a.lifecycle is Lifecycle.CLOSED and not a.is_connected
    assert a.calls == ["connect", "activate", "stop", "deactivate", "close"]


def test_connect_and_activate_twice_call_the_backend_once():
    a = PointArm()
    a.connect()
    a.connect()
    a.activate()
    a.activate()
    assert a.calls == ["connect", "activate"]


def test_failed_connect_leaves_arm_unconfigured():
    a = PointArm(fail_connect=True)
    with pytest.raises(ConnectionLost, match="check the cable"):
        a.connect()
    assert a.lifecycle is Lifecycle.UNCONFIGURED
    a.close()  # nothing to release
    assert a.calls == ["connect"]


@pytest.mark.parametrize(
    "command",
    [
        lambda a: a.command_tcp_delta(np.zeros(6), DT),
        lambda a: a.servo_tcp(HOME, DT),
        lambda a: a.set_gripper(0.04),
    ],
    ids=["command_tcp_delta", "servo_tcp", "set_gripper"],
)
def test_motion_before_connect_or_activate_is_refused(command):
    a = PointArm()
    with pytest.raises(NotActivated, match=r"it is unconfigured; call connect\(\) / activate\(\) first$"):
        command(a)
    a.connect()
    with pytest.raises(NotActivated, match=r"needs the arm active, it is connected; call connect\(\) / activate\(\) first$"):
        command(a)
    assert a.calls == ["connect"]
    assert a.sent == [] and a.gripper_commands == []


def test_not_activated_message_names_arm_and_action():
    a = PointArm(name="right")
    with pytest.raises(NotActivated) as info:
        a.command_tcp_delta(np.zeros(6), DT)
    assert str(info.value) == (
        "arm right: command_tcp_delta needs the arm active, it is unconfigured; call connect() / activate() first"
    )


def test_activate_and_read_state_before_connect_are_refused():
    a = PointArm()
    with pytest.raises(NotActivated) as info:
        a.activate()
    assert str(info.value) == (
        "arm left: activate needs the arm connected or active, it is unconfigured; call connect() / activate() first"
    )
    with pytest.raises(NotActivated, match="read_state needs the arm connected or active"):
        a.read_state()
    assert a.calls == []


def test_read_state_when_connected():
    a = PointArm()
    a.connect()
    state = a.read_state()
    np.testing.assert_array_equal(state.tcp_pose, HOME)
    np.testing.assert_array_equal(state.tcp_position, [0.3, 0.0, 0.4])
    assert state.accepts_motion is False
    a.activate()
    assert a.read_state().accepts_motion is True


def test_close_twice_is_safe():
    a = PointArm()
    a.connect()
    a.activate()
    a.close()
    a.close()
    assert a.calls == ["connect", "activate", "stop", "deactivate", "close"]
    assert a.lifecycle is Lifecycle.CLOSED
    with pytest.raises(NotActivated, match="it is closed"):
        a.command_tcp_delta(np.zeros(6), DT)


def test_close_releases_the_link_even_if_deactivate_fails():
    a = PointArm()
    a.connect()
    a.activate()

    def broken_stop():
        raise ConnectionLost("arm left: lost while stopping")

    a._stop = broken_stop
    with pytest.raises(ConnectionLost):
        a.close()
    assert a.calls[-1] == "close"
    assert a.lifecycle is Lifecycle.CLOSED


def test_close_without_connect_is_a_no_op():
    a = PointArm()
    a.close()
    assert a.calls == []
    assert a.lifecycle is Lifecycle.UNCONFIGURED


def test_context_manager_connects_and_closes():
    a = PointArm()
    with a as entered:
        assert entered is a
        assert a.lifecycle is Lifecycle.CONNECTED
        a.activate()
    assert a.lifecycle is Lifecycle.CLOSED
    assert a.calls == ["connect", "activate", "stop", "deactivate", "close"]


def test_context_manager_closes_on_error():
    a = PointArm()
    with pytest.raises(RuntimeError, match="boom"):
        with a:
            a.activate()
            raise RuntimeError("boom")
    assert a.lifecycle is Lifecycle.CLOSED
    assert a.calls[-1] == "close"


def test_deactivate_refuses_further_motion(arm):
    arm.deactivate()
    arm.deactivate()  # safe twice
    assert arm.calls == ["stop", "deactivate"]
    with pytest.raises(NotActivated):
        arm.command_tcp_delta(np.zeros(6), DT)


# -- command_tcp_delta: capping --------------------------------------------------------------


def test_small_delta_is_sent_unchanged_without_warning(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    v = [0.001, -0.001, 0.0005, 0.002, 0.0, -0.003]  # 1.5 mm, 3.6 mrad: under the caps at 100 Hz
    sent = arm.command_tcp_delta(v, DT)
    np.testing.assert_array_equal(sent.translation, v[:3])
    np.testing.assert_array_equal(sent.rotation, v[3:])
    assert len(arm.sent) == 1
    assert arm.sent[0][0] is sent and arm.sent[0][1] == DT
    np.testing.assert_allclose(arm.pose[:3, 3], HOME[:3, 3] + v[:3], atol=1e-15)
    assert caplog.records == []


def test_translation_is_capped_at_max_speed_times_dt(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    direction = np.array([3.0, 4.0, 0.0]) / 5.0
    sent = arm.command_tcp_delta(TcpDelta(direction * 0.01, np.zeros(3)), DT)  # 1 cm in 10 ms = 1 m/s
    cap = 0.25 * DT  # 2.5 mm
    assert np.linalg.norm(sent.translation) == pytest.approx(cap, rel=1e-12)
    np.testing.assert_allclose(sent.translation, direction * cap, atol=1e-15)  # direction kept
    np.testing.assert_array_equal(sent.rotation, np.zeros(3))
    # What reached the backend is what was returned.
    assert arm.sent[0][0] is sent
    np.testing.assert_allclose(arm.pose[:3, 3], HOME[:3, 3] + direction * cap, atol=1e-15)
    assert [r.getMessage() for r in caplog.records] == [
        "arm left: TCP step 0.0100 m capped to 0.0025 m (0.250 m/s)"
    ]
    assert caplog.records[0].levelno == logging.WARNING


def test_rotation_is_capped_at_max_rot_speed_times_dt(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    sent = arm.command_tcp_delta([0.0, 0.0, 0.0, 0.0, 0.03, 0.04], DT)  # 0.05 rad in 10 ms
    cap = 1.0 * DT
    assert np.linalg.norm(sent.rotation) == pytest.approx(cap, rel=1e-12)
    np.testing.assert_allclose(sent.rotation, [0.0, 0.006, 0.008], atol=1e-15)
    np.testing.assert_array_equal(sent.translation, np.zeros(3))
    assert rotation_angle(HOME[:3, :3], arm.pose[:3, :3]) == pytest.approx(cap, abs=1e-9)
    assert [r.getMessage() for r in caplog.records] == [
        "arm left: TCP rotation step 0.0500 rad capped to 0.0100 rad"
    ]


def test_both_caps_apply_independently_and_scale_with_dt(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    dt = 0.004  # 250 Hz
    sent = arm.command_tcp_delta([0.0, 0.0, -0.05, 0.1, 0.0, 0.0], dt)
    np.testing.assert_allclose(sent.translation, [0.0, 0.0, -0.001], atol=1e-15)  # 0.25 m/s * 4 ms
    np.testing.assert_allclose(sent.rotation, [0.004, 0.0, 0.0], atol=1e-15)  # 1 rad/s * 4 ms
    assert arm.sent[0][1] == dt
    assert len(caplog.records) == 2


def test_delta_exactly_at_the_cap_is_not_changed(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    sent = arm.command_tcp_delta([0.0025, 0.0, 0.0, 0.0, 0.0, 0.01], DT)
    np.testing.assert_array_equal(sent.translation, [0.0025, 0.0, 0.0])
    np.testing.assert_array_equal(sent.rotation, [0.0, 0.0, 0.01])
    assert caplog.records == []


def test_many_capped_steps_never_exceed_max_speed(arm):
    for _ in range(20):
        arm.command_tcp_delta([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], DT)
    travelled = arm.pose[0, 3] - HOME[0, 3]
    assert travelled == pytest.approx(20 * 0.25 * DT, rel=1e-12)


# -- command_tcp_delta: rejection ------------------------------------------------------------


@pytest.mark.parametrize(
    "delta",
    [
        [np.nan, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, np.inf, 0],
        [0, -np.inf, 0, 0, 0, 0],
        TcpDelta(np.array([0.0, np.nan, 0.0]), np.zeros(3)),
        TcpDelta(np.zeros(3), np.array([0.0, 0.0, np.inf])),
    ],
    ids=["nan-translation", "inf-rotation", "neg-inf", "tcpdelta-nan", "tcpdelta-inf"],
)
def test_non_finite_delta_is_rejected_and_nothing_is_sent(arm, delta):
    with pytest.raises(CommandRejected, match="^arm left: TCP delta is not finite"):
        arm.command_tcp_delta(delta, DT)
    assert_nothing_sent(arm)


@pytest.mark.parametrize(
    "vector, shape",
    [([0.0] * 5, "(5,)"), ([0.0] * 7, "(7,)"), ([[0.0] * 3] * 2, "(2, 3)"), (0.0, "()")],
)
def test_wrong_shape_vector_is_rejected_and_nothing_is_sent(arm, vector, shape):
    with pytest.raises(CommandRejected) as info:
        arm.command_tcp_delta(vector, DT)
    assert str(info.value) == f"a TCP delta is 6 numbers (dx, dy, dz, rx, ry, rz), got shape {shape}"
    assert_nothing_sent(arm)


@pytest.mark.parametrize(
    "delta",
    [
        TcpDelta(np.zeros(2), np.zeros(3)),
        TcpDelta(np.zeros(3), np.zeros(4)),
        TcpDelta(np.zeros((3, 1)), np.zeros(3)),
    ],
    ids=["translation-2", "rotation-4", "translation-3x1"],
)
def test_wrong_shape_tcp_delta_is_rejected_and_nothing_is_sent(arm, delta):
    with pytest.raises(CommandRejected, match="^arm left: TCP delta translation and rotation must be 3-vectors"):
        arm.command_tcp_delta(delta, DT)
    assert_nothing_sent(arm)


def test_tcp_delta_with_lists_is_accepted(arm):
    sent = arm.command_tcp_delta(TcpDelta([0.01, 0.0, 0.0], [0.0, 0.0, 0.0]), DT)
    np.testing.assert_allclose(sent.translation, [0.0025, 0.0, 0.0])
    assert isinstance(sent.translation, np.ndarray)


@pytest.mark.parametrize("dt", [0.02, 0.001, 0.0101, 0.0, -0.01, np.nan, np.inf])
def test_period_not_in_control_rates_is_rejected(arm, dt):
    with pytest.raises(CommandRejected) as info:
        arm.command_tcp_delta(np.zeros(6), dt)
    assert str(info.value) == (
        f"arm left: period dt={dt} s is not one the PointArm6 accepts (rates [100.0, 250.0] Hz)"
    )
    assert_nothing_sent(arm)


def test_servo_tcp_period_is_checked_too(arm):
    with pytest.raises(CommandRejected, match=r"rates \[100\.0, 250\.0\] Hz"):
        arm.servo_tcp(HOME, 0.05)
    assert_nothing_sent(arm)


# -- servo_tcp -------------------------------------------------------------------------------


def test_servo_tcp_reaches_an_absolute_pose_in_capped_steps(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    target = HOME.copy()
    target[:3, 3] += [0.0054, -0.0072, 0.0]  # 9 mm away: 3 capped steps of 2.5 mm, then 1.5 mm
    target[:3, :3] = rotvec_to_matrix([0.0, 0.0, 0.035]) @ HOME[:3, :3]  # 35 mrad: 3 x 10 mrad, then 5
    steps = []
    for _ in range(10):
        sent = arm.servo_tcp(target, DT)
        steps.append(sent)
        assert np.linalg.norm(sent.translation) <= 0.25 * DT + 1e-15
        assert np.linalg.norm(sent.rotation) <= 1.0 * DT + 1e-15
    np.testing.assert_allclose(arm.pose, target, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(steps[0].translation), 0.0025, rtol=1e-12)
    np.testing.assert_allclose(steps[0].translation / 0.0025, [0.6, -0.8, 0.0], atol=1e-12)
    # Once there, it commands zero motion.
    np.testing.assert_allclose(steps[-1].translation, np.zeros(3), atol=1e-12)
    np.testing.assert_allclose(steps[-1].rotation, np.zeros(3), atol=1e-12)
    assert len(caplog.records) == 3 * 2  # the first three steps hit both caps


def test_servo_tcp_steps_from_the_command_target(arm):
    """The step is measured from the servo target, not the (lagging) measured pose."""
    arm.target[:3, 3] += [0.001, 0.0, 0.0]
    goal = arm.target.copy()
    goal[:3, 3] += [0.002, 0.0, 0.0]
    sent = arm.servo_tcp(goal, DT)
    np.testing.assert_allclose(sent.translation, [0.002, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize(
    "target",
    [np.eye(3), np.zeros(16), np.full((4, 4), np.nan), make_pose(translation=[0.3, np.inf, 0.4])],
    ids=["3x3", "flat", "nan", "inf"],
)
def test_servo_tcp_rejects_bad_targets(arm, target):
    with pytest.raises(CommandRejected, match="^servo_tcp: target must be a finite 4x4 pose"):
        arm.servo_tcp(target, DT)
    assert_nothing_sent(arm)


# -- set_gripper -----------------------------------------------------------------------------


def test_set_gripper_passes_opening_force_and_wait(arm, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    assert arm.set_gripper(0.04) == 0.04
    assert arm.set_gripper(0.02, force=35.0, wait=False) == 0.02
    assert arm.gripper_commands == [(0.04, 20.0, True), (0.02, 35.0, False)]
    assert caplog.records == []


@pytest.mark.parametrize("opening, clamped", [(0.2, 0.085), (-0.01, 0.0), (0.0851, 0.085)])
def test_set_gripper_clamps_opening(arm, caplog, opening, clamped):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    assert arm.set_gripper(opening) == clamped
    assert arm.gripper_commands == [(clamped, 20.0, True)]
    assert [r.getMessage() for r in caplog.records] == [
        f"arm left: gripper opening {opening:.4f} m clamped to {clamped:.4f} m"
    ]


@pytest.mark.parametrize("opening", [0.0, 0.085])
def test_set_gripper_limits_are_not_clamped(arm, caplog, opening):
    caplog.set_level(logging.WARNING, logger="drivers.arm")
    assert arm.set_gripper(opening) == opening
    assert caplog.records == []


@pytest.mark.parametrize(
    "opening, force",
    [(np.nan, 20.0), (np.inf, 20.0), (0.04, np.nan), (0.04, np.inf), (0.04, -5.0), (0.04, 0.0)],
)
def test_set_gripper_rejects_bad_values(arm, opening, force):
    with pytest.raises(CommandRejected) as info:
        arm.set_gripper(opening, force=force)
    assert str(info.value) == (
        f"set_gripper: opening {opening} m and force {force} N must be finite, force > 0"
    )
    assert arm.gripper_commands == []


# -- faults ----------------------------------------------------------------------------------


def test_emergency_stop_latches_until_clear_fault_and_activate(arm):
    arm.emergency_stop()
    assert arm.calls == ["emergency_stop"]
    for command in (
        lambda: arm.command_tcp_delta(np.zeros(6), DT),
        lambda: arm.servo_tcp(HOME, DT),
        lambda: arm.set_gripper(0.04),
    ):
        with pytest.raises(NotActivated) as info:
            command()
        assert str(info.value).endswith(
            "refused, arm does not accept motion (fault 1: emergency stop); clear_fault() then activate()"
        )
    assert arm.sent == [] and arm.gripper_commands == []

    arm.clear_fault()
    assert arm.lifecycle is Lifecycle.CONNECTED
    with pytest.raises(NotActivated, match="needs the arm active, it is connected"):
        arm.command_tcp_delta(np.zeros(6), DT)

    arm.activate()
    sent = arm.command_tcp_delta([0.001, 0, 0, 0, 0, 0], DT)
    np.testing.assert_allclose(sent.translation, [0.001, 0, 0])
    assert arm.calls == ["emergency_stop", "clear_fault", "activate", "send_tcp_delta"]


def test_fault_reported_by_the_backend_refuses_motion(arm):
    arm.fault_code, arm.fault_message = 31, "joint 3 collision"
    with pytest.raises(NotActivated) as info:
        arm.command_tcp_delta(np.zeros(6), DT)
    assert str(info.value) == (
        "arm left: command_tcp_delta refused, arm does not accept motion "
        "(fault 31: joint 3 collision); clear_fault() then activate()"
    )


def test_backend_that_stopped_accepting_motion_without_a_fault_refuses_motion(arm):
    # E.g. the teach pendant disabled the robot: no fault code, but motion is not accepted.
    arm.enabled = False
    with pytest.raises(NotActivated) as info:
        arm.set_gripper(0.04)
    assert str(info.value) == (
        "arm left: set_gripper refused, arm does not accept motion (fault 0: none); clear_fault() then activate()"
    )
    assert arm.gripper_commands == []


def test_emergency_stop_when_not_connected_is_a_no_op():
    a = PointArm()
    a.emergency_stop()
    assert a.calls == []


def test_emergency_stop_works_when_connected_but_not_active():
    a = PointArm()
    a.connect()
    a.emergency_stop()
    assert a.calls == ["connect", "emergency_stop"]


def test_clear_fault_before_connect_is_refused():
    with pytest.raises(NotActivated, match="clear_fault needs the arm connected or active"):
        PointArm().clear_fault()


# -- stop ------------------------------------------------------------------------------------


def test_stop_when_not_active_is_a_no_op():
    a = PointArm()
    a.stop()
    a.connect()
    a.stop()
    assert a.calls == ["connect"]
    a.activate()
    a.stop()
    a.stop()
    assert a.calls == ["connect", "activate", "stop", "stop"]
    assert a.lifecycle is Lifecycle.ACTIVE  # a controlled stop keeps the arm active


# -- TcpDelta --------------------------------------------------------------------------------


def test_tcp_delta_defaults_to_zero_motion():
    d = TcpDelta()
    np.testing.assert_array_equal(d.translation, np.zeros(3))
    np.testing.assert_array_equal(d.rotation, np.zeros(3))
    np.testing.assert_array_equal(d.apply(HOME), HOME)
    # Default arrays are not shared between instances.
    assert TcpDelta().translation is not d.translation


def test_tcp_delta_from_vector():
    d = TcpDelta.from_vector([0.01, 0.02, 0.03, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(d.translation, [0.01, 0.02, 0.03])
    np.testing.assert_array_equal(d.rotation, [0.1, 0.2, 0.3])
    with pytest.raises(CommandRejected, match=r"got shape \(3,\)$"):
        TcpDelta.from_vector([1, 2, 3])


def test_tcp_delta_apply_rotates_about_the_tcp_point_in_the_base_frame():
    d = TcpDelta(np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, np.pi / 2]))
    T = d.apply(HOME)
    np.testing.assert_allclose(T[:3, 3], [0.31, 0.0, 0.4], atol=1e-15)  # position moves by translation only
    np.testing.assert_allclose(T[:3, :3], rotvec_to_matrix([0, 0, np.pi / 2]) @ HOME[:3, :3], atol=1e-15)
    np.testing.assert_array_equal(HOME, make_pose(rpy_to_matrix([np.pi, 0.0, 0.0]), [0.3, 0.0, 0.4]))


@pytest.mark.parametrize(
    "rotvec, xyz",
    [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([0.1, -0.2, 0.3], [0.05, -0.02, 0.1]),
        ([0.0, 0.0, np.pi - 1e-4], [-0.2, 0.0, 0.0]),
        ([1.0, 1.0, 1.0], [0.0, 0.3, -0.1]),
    ],
)
def test_tcp_delta_between_then_apply_round_trip(rotvec, xyz):
    T_to = make_pose(rotvec_to_matrix(rotvec) @ HOME[:3, :3], HOME[:3, 3] + xyz)
    d = TcpDelta.between(HOME, T_to)
    np.testing.assert_allclose(d.translation, xyz, atol=1e-15)
    np.testing.assert_allclose(d.rotation, rotvec, atol=1e-9)
    np.testing.assert_allclose(d.apply(HOME), T_to, atol=1e-12)
