"""A simulated xArm6 or UR5 with a parallel gripper, behind the ``Arm`` interface.

Like the real arms' Cartesian servo modes: each TCP delta moves a TCP target, Pinocchio IK
(seeded from the previous solution) turns it into joint targets, and pybullet's joint
motors track them. Grasping is by finger friction only.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pybullet as p

from drivers.arm import Arm, ArmInfo, ArmState, TcpDelta
from drivers.cell import CellContext
from drivers.config import DeviceSpec, build_device_config
from drivers.errors import CommandRejected, ConfigError
from drivers.poses import Pose, make_pose, quat_to_matrix, rpy_to_matrix
from sim_backends.kinematics import ArmKinematics
from sim_backends.robots import FINGER_TRAVEL, GRIPPER_MAX_OPENING, RobotModel, compose_urdf, robot_model
from sim_backends.world import SimWorld

log = logging.getLogger(__name__)

FAULT_ESTOP = 1
FAULT_MESSAGES = {FAULT_ESTOP: "emergency stop (sim)"}
POSITION_GAIN = 0.6  # pybullet motor Kp (dimensionless, per physics step)
# pybullet's position motors have no gravity compensation, which a real arm's servo drives
# do: held to the URDF's rated torques, the xArm6 elbow (32 N m) saturated moving down at
# 0.2 m/s and ran 1.2 deg ahead of its target (9 mm at the TCP, half the control loop's
# tracking limit). Twice the rating stands in for the drives' compensation and peak torque.
SERVO_EFFORT_SCALE = 2.0
REST_SPEED = 2e-3  # rad/s: below this on every joint the arm counts as at rest


@dataclass(frozen=True)
class SimArmConfig:
    """``[arms.<name>]`` of ``type = "sim"``. ``base_xyz`` [m] / ``base_rpy`` [rad] place the
    base in the world; ``home_q`` [rad] defaults to the model's home posture."""

    model: str = "xarm6"
    base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_q: tuple[float, ...] | None = None
    max_tcp_speed: float | None = None  # m/s
    max_tcp_rot_speed: float = 1.0  # rad/s
    control_rates_hz: tuple[float, ...] = (20.0, 50.0, 100.0, 125.0)
    calibration_board: str | None = None  # a calibration.board spec held in the gripper (sim_backends.calib_board)

    def __post_init__(self) -> None:
        if self.model not in ("xarm6", "ur5"):
            raise ConfigError(f"model: '{self.model}' is not a sim arm model (xarm6, ur5)")
        if len(self.base_xyz) != 3 or len(self.base_rpy) != 3:
            raise ConfigError("base_xyz / base_rpy: need 3 numbers each")
        if self.home_q is not None and len(self.home_q) != 6:
            raise ConfigError(f"home_q: need 6 joint angles [rad], got {len(self.home_q)}")
        if self.max_tcp_speed is not None and not 0 < self.max_tcp_speed <= 1.0:
            raise ConfigError(f"max_tcp_speed: {self.max_tcp_speed} m/s must be in (0, 1]")
        if not 0 < self.max_tcp_rot_speed <= 3.0:
            raise ConfigError(f"max_tcp_rot_speed: {self.max_tcp_rot_speed} rad/s must be in (0, 3]")
        if not self.control_rates_hz or any(r <= 0 or r > 250 for r in self.control_rates_hz):
            raise ConfigError(f"control_rates_hz: {self.control_rates_hz} must be rates in (0, 250] Hz")
        if self.calibration_board is not None:
            from sim_backends.calib_board import check_board_spec

            check_board_spec(self.calibration_board)


class SimArm(Arm):
    """One arm in the cell's ``SimWorld``."""

    def __init__(self, name: str, config: SimArmConfig, world: SimWorld):
        self.config = config
        self.robot: RobotModel = robot_model(config.model)
        self.urdf = compose_urdf(self.robot)  # a local cache file, not device I/O
        if config.calibration_board is not None:  # the ChArUco plate `rovid calibrate` puts in the gripper
            from sim_backends.calib_board import with_board

            self.urdf = with_board(self.urdf, config.calibration_board)
        self.kinematics = ArmKinematics(self.urdf, self.robot.joints)
        info = ArmInfo(
            model=config.model,
            dof=6,
            joint_lower=tuple(self.kinematics.lower),
            joint_upper=tuple(self.kinematics.upper),
            max_tcp_speed=config.max_tcp_speed or self.robot.max_tcp_speed,
            max_tcp_rot_speed=config.max_tcp_rot_speed,
            control_rates_hz=tuple(float(r) for r in config.control_rates_hz),
            gripper_max_opening=GRIPPER_MAX_OPENING,
        )
        super().__init__(name, info)
        self.world = world
        self.T_world_base: Pose = make_pose(rpy_to_matrix(config.base_rpy), config.base_xyz)
        self.home_q = np.array(config.home_q or self.robot.home_q, dtype=float)
        self.body = -1
        self._joint_ids: list[int] = []
        self._finger_ids: list[int] = []
        self._efforts: list[float] = []  # each joint's servo torque limit [N m]
        self._tcp_link = -1
        self._q_target = self.home_q.copy()
        self._tcp_goal: Pose = self.kinematics.fk(self.home_q)
        self._fault = 0

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "SimArm":
        return cls(spec.name, build_device_config(SimArmConfig, spec, context.config.source), SimWorld.of(context))

    # -- lifecycle ---------------------------------------------------------------------
    def _connect(self) -> None:
        self.world.acquire()
        try:
            self._load()
        except Exception:
            self.world.release()
            raise

    def _load(self) -> None:
        client = self.world.client
        quat = p.getQuaternionFromEuler(self.config.base_rpy)
        self.body = self.world.add_body(fileName=str(self.urdf), basePosition=self.config.base_xyz,
                                        baseOrientation=quat, useFixedBase=True)
        names = {p.getJointInfo(self.body, j, physicsClientId=client)[1].decode(): j
                 for j in range(p.getNumJoints(self.body, physicsClientId=client))}
        self._joint_ids = [names[j] for j in self.robot.joints]
        self._finger_ids = [names["left_finger_joint"], names["right_finger_joint"]]
        self._tcp_link = names["tcp_joint"]
        self._efforts = [SERVO_EFFORT_SCALE * p.getJointInfo(self.body, j, physicsClientId=client)[10] for j in self._joint_ids]
        for j, q in zip(self._joint_ids, self.home_q):
            p.resetJointState(self.body, j, q, physicsClientId=client)
        for j in self._finger_ids:
            p.resetJointState(self.body, j, FINGER_TRAVEL, physicsClientId=client)
            p.changeDynamics(self.body, j, lateralFriction=1.5, spinningFriction=0.01, physicsClientId=client)
        self._q_target = self.home_q.copy()
        self._hold(self._q_target)
        self._drive_fingers(FINGER_TRAVEL, 40.0)
        self._fault = 0

    def _activate(self) -> None:
        self._restart_from_measured()

    def _deactivate(self) -> None:
        self._hold(self._measured_q())

    def _close(self) -> None:
        with self.world.lock:
            if self.world.is_open and self.body >= 0:
                p.removeBody(self.body, physicsClientId=self.world.client)
        self.body = -1
        self.world.release()

    # -- state -------------------------------------------------------------------------
    def _measured_q(self) -> np.ndarray:
        client = self.world.require_open(f"arm {self.name}")
        return np.array([s[0] for s in p.getJointStates(self.body, self._joint_ids, physicsClientId=client)])

    def _read_state(self) -> ArmState:
        with self.world.lock:
            client = self.world.require_open(f"arm {self.name}")
            joints = p.getJointStates(self.body, self._joint_ids, physicsClientId=client)
            fingers = p.getJointStates(self.body, self._finger_ids, physicsClientId=client)
            t = self.world.stamp()
        q = np.array([s[0] for s in joints])
        return ArmState(
            timestamp=t,
            q=q,
            dq=np.array([s[1] for s in joints]),
            tcp_pose=self.kinematics.fk(q),
            gripper_opening=float(fingers[0][0] + fingers[1][0]),
            fault_code=self._fault,
            fault_message=FAULT_MESSAGES.get(self._fault, ""),
            accepts_motion=self._fault == 0 and self.lifecycle.value == "active",
        )

    def _tcp_target(self) -> Pose:
        return self._tcp_goal.copy()

    # -- motion ------------------------------------------------------------------------
    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        goal = delta.apply(self._tcp_goal)
        result = self.kinematics.ik(goal, self._q_target)
        if not result.ok:
            raise CommandRejected(
                f"arm {self.name}: TCP target {np.round(goal[:3, 3], 4).tolist()} m is out of reach "
                f"(IK residual {result.position_error * 1000:.1f} mm, {np.degrees(result.rotation_error):.2f} deg); nothing sent"
            )
        self._q_target, self._tcp_goal = result.q, goal
        self._hold(self._q_target)

    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        self._drive_fingers(opening / 2, force)
        if wait:
            self._wait_fingers()
        return self._read_state().gripper_opening

    def _stop(self) -> None:
        self._hold(self._measured_q())
        self._wait_rest(timeout=1.0)
        self._restart_from_measured()

    def _emergency_stop(self) -> None:
        self._fault = FAULT_ESTOP
        self._hold(self._measured_q())

    def _clear_fault(self) -> None:
        self._fault = 0
        self._restart_from_measured()

    # -- pybullet motor plumbing -------------------------------------------------------
    def _restart_from_measured(self) -> None:
        """Targets restart from the measured pose, never from an old command."""
        self._q_target = self._measured_q()
        self._tcp_goal = self.kinematics.fk(self._q_target)
        self._hold(self._q_target)

    def _hold(self, q: np.ndarray) -> None:
        with self.world.lock:
            client = self.world.require_open(f"arm {self.name}")
            p.setJointMotorControlArray(
                self.body, self._joint_ids, p.POSITION_CONTROL, targetPositions=q.tolist(),
                targetVelocities=[0.0] * 6, forces=self._efforts, positionGains=[POSITION_GAIN] * 6, velocityGains=[1.0] * 6, physicsClientId=client,
            )

    def _drive_fingers(self, position: float, force: float) -> None:
        with self.world.lock:
            p.setJointMotorControlArray(
                self.body, self._finger_ids, p.POSITION_CONTROL, targetPositions=[position] * 2,
                forces=[force] * 2, positionGains=[0.05] * 2, physicsClientId=self.world.require_open(f"arm {self.name}"),
            )

    def _wait_fingers(self, timeout: float = 2.0) -> None:
        """Advance the world until the fingers stop (reached or blocked)."""
        still, t_end = 0, self.world.time + timeout
        while self.world.time < t_end and still < 10:
            self.world.settle(self.world.dt * 4)
            speeds = [abs(s[1]) for s in p.getJointStates(self.body, self._finger_ids, physicsClientId=self.world.client)]
            still = still + 1 if max(speeds) < 1e-3 else 0

    def _wait_rest(self, timeout: float) -> None:
        t_end = self.world.time + timeout
        while self.world.time < t_end:
            self.world.settle(self.world.dt * 4)
            if np.max(np.abs(self._read_state().dq)) < REST_SPEED:
                return
        log.warning("arm %s: not at rest %.1f s after stop", self.name, timeout)

    # -- ground truth ------------------------------------------------------------------
    def true_tcp_in_world(self) -> Pose:
        """World pose of the TCP link as pybullet has it (tests compare it with FK)."""
        state = p.getLinkState(self.body, self._tcp_link, computeForwardKinematics=True, physicsClientId=self.world.client)
        return make_pose(quat_to_matrix(state[5]), state[4])
