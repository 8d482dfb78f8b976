"""Universal Robots UR5 (CB3 or e-Series) on ur_rtde, with a Robotiq gripper through its URCap.

Motion is ``servoL``: each capped TCP delta moves a pose target, and the controller's servo
loop tracks it (``time`` = the control period, ``lookahead_time`` and ``gain`` from the config).
A position target cannot run away: if rovid stops sending, the arm holds the last target, and
the RTDE watchdog (``setWatchdog``) stops the control script when no command reaches it for
``1 / watchdog_hz`` s. The driver kicks the watchdog on every command and every
``read_state()``, so a loop that reads or commands at >= ``watchdog_hz`` keeps it fed.

Pacing: rovid's control loop owns the command rate (one place, on the cell clock). The driver
stamps each command with ``initPeriod()`` and, before the next one, ``waitPeriod()`` on that
stamp, which keeps consecutive ``servoL`` calls at least one RTDE cycle apart (the controller
takes one setpoint per cycle, 125 Hz on a CB3, 500 Hz on an e-Series); a paced 20 Hz loop never
waits there.

Faults: the safety mode (``getSafetyMode``) other than normal / reduced, a robot mode other than
running, and a stopped control script are faults; motion is refused until ``clear_fault()``
(which unlocks a protective stop through the Dashboard server and re-uploads the control
script) and ``activate()``. After a protective stop, a reconnect or any stop, targets restart
from the measured pose (never from the last command).

UR poses are [x, y, z] m + a rotation vector [rad]: already SI, mapped to T_base_tcp in one
place (``_pose_from_ur`` / ``_pose_to_ur``).
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from drivers.arm import Arm, ArmInfo, ArmState, Lifecycle, TcpDelta
from drivers.cell import CellContext
from drivers.clock import Clock, WallClock, sleep_for
from drivers.config import DeviceSpec, build_device_config
from drivers.errors import ArmFault, ConfigError, ConnectionLost, DriverError, NotActivated
from drivers.poses import Pose, make_pose, matrix_to_rotvec, rotvec_to_matrix
from drivers.reconnect import RetryPolicy, check_ip, connect_with_retries, refuse_placeholder
from drivers.registry import require_sdk
from drivers.robotiq import RobotiqGripper

log = logging.getLogger(__name__)

REST_SPEED = 2e-3  # rad/s on every joint: at rest
ROBOT_MODE_RUNNING = 7
SAFETY_OK = (1, 2)  # NORMAL, REDUCED
SAFETY_PROTECTIVE_STOP = 3
# Safety modes (RTDE safety_mode; ur_dashboard_msgs/SafetyMode), with what to do.
SAFETY_MODES = {
    1: "normal", 2: "reduced",
    3: "protective stop: remove the cause (collision, limit); clear_fault() unlocks it after 5 s",
    4: "recovery mode: a joint is outside its safety limits; move it back on the pendant",
    5: "safeguard stop: the safeguard input is open; close it",
    6: "system emergency stop: release the external e-stop, then clear_fault()",
    7: "robot emergency stop: release the pendant e-stop, then clear_fault()",
    8: "safety violation: restart the safety system on the pendant",
    9: "safety fault: restart the controller",
    10: "validating joint ids", 11: "undefined safety mode",
    12: "automatic mode safeguard stop: close the safeguard", 13: "three-position enabling stop: press the enabling device",
}
ROBOT_MODES = {-1: "no controller", 0: "disconnected", 1: "confirm safety", 2: "booting", 3: "power off", 4: "power on",
               5: "idle (brakes locked)", 6: "backdrive", 7: "running", 8: "updating firmware"}
# Driver-side fault codes (outside the UR safety-mode range 1..13).
FAULT_SCRIPT_STOPPED = -2
FAULT_SOFTWARE_ESTOP = -9
FAULT_ROBOT_MODE = 100  # + robot mode

# UR5 joint limits (every joint +-360 deg) and a CB3-era servo lookahead/gain range.
JOINT_LIMIT = 2 * math.pi


@dataclass(frozen=True)
class UR5Config:
    """``[arms.<name>]`` of ``type = "ur5"``.

    ``ip`` of the controller; ``rtde_frequency`` [Hz] of the RTDE link (125 on a CB3, 500 on an
    e-Series); speeds in m/s and rad/s; ``servo_lookahead_time`` [s] (0.03..0.2) and
    ``servo_gain`` (100..2000) of servoL; ``watchdog_hz`` the RTDE watchdog's minimum command
    rate (0 = off); ``tcp_offset`` [x, y, z m, rx, ry, rz rad] and ``payload_kg`` /
    ``payload_cog`` [m] set on the controller; ``gripper`` "robotiq" or "none".
    """

    ip: str
    rtde_frequency: float = 125.0
    max_tcp_speed: float = 0.25
    max_tcp_rot_speed: float = 1.0
    control_rates_hz: tuple[float, ...] = (20.0, 50.0, 100.0, 125.0)
    servo_lookahead_time: float = 0.1
    servo_gain: float = 300.0
    watchdog_hz: float = 1.0
    stop_deceleration: float = 2.0  # m/s^2, servoStop on a controlled stop
    tcp_offset: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
    payload_kg: float = 0.9
    payload_cog: tuple[float, float, float] = (0.0, 0.0, 0.06)
    gripper: str = "robotiq"
    gripper_port: int = 63352
    gripper_max_opening: float = 0.085
    gripper_speed: int = 255
    gripper_force_range: tuple[float, float] = (20.0, 235.0)  # N at FOR 0 and 255 (2F-85)
    gripper_timeout: float = 5.0
    stop_timeout: float = 1.0
    unlock_protective_stop: bool = True
    connect_attempts: int = 3
    retry_delay: float = 0.5

    def __post_init__(self) -> None:
        check_ip(self.ip)
        RetryPolicy(self.connect_attempts, self.retry_delay)
        if not 10.0 <= self.rtde_frequency <= 500.0:
            raise ConfigError(f"rtde_frequency: {self.rtde_frequency} Hz must be in [10, 500] (125 on a CB3, 500 on an e-Series)")
        if not self.control_rates_hz or any(not 0 < r <= self.rtde_frequency for r in self.control_rates_hz):
            raise ConfigError(f"control_rates_hz: {self.control_rates_hz} must be rates in (0, rtde_frequency={self.rtde_frequency}] Hz")
        if not 0 < self.max_tcp_speed <= 1.0:
            raise ConfigError(f"max_tcp_speed: {self.max_tcp_speed} m/s must be in (0, 1]")
        if not 0 < self.max_tcp_rot_speed <= 3.0:
            raise ConfigError(f"max_tcp_rot_speed: {self.max_tcp_rot_speed} rad/s must be in (0, 3]")
        if not 0.03 <= self.servo_lookahead_time <= 0.2:
            raise ConfigError(f"servo_lookahead_time: {self.servo_lookahead_time} s must be in [0.03, 0.2]")
        if not 100 <= self.servo_gain <= 2000:
            raise ConfigError(f"servo_gain: {self.servo_gain} must be in [100, 2000]")
        if self.watchdog_hz != 0 and not 0.5 <= self.watchdog_hz <= 125:
            raise ConfigError(f"watchdog_hz: {self.watchdog_hz} must be 0 (off) or in [0.5, 125] Hz")
        if len(self.tcp_offset) != 6 or len(self.payload_cog) != 3:
            raise ConfigError("tcp_offset needs 6 numbers (x, y, z m, rx, ry, rz rad); payload_cog needs 3 (m)")
        if not 0 <= self.payload_kg <= 5.0:
            raise ConfigError(f"payload_kg: {self.payload_kg} kg must be in [0, 5] (UR5 payload)")
        if self.gripper not in ("robotiq", "none"):
            raise ConfigError(f"gripper: {self.gripper!r} must be \"robotiq\" or \"none\"")
        if not 0.05 <= self.gripper_max_opening <= 0.15:
            raise ConfigError(f"gripper_max_opening: {self.gripper_max_opening} m must be in [0.05, 0.15]")
        lo, hi = self.gripper_force_range
        if not 0 <= lo < hi:
            raise ConfigError(f"gripper_force_range: {self.gripper_force_range} must be [N at FOR 0, N at FOR 255], increasing")
        if self.gripper_timeout <= 0 or self.stop_timeout <= 0 or self.stop_deceleration <= 0:
            raise ConfigError("gripper_timeout, stop_timeout and stop_deceleration must be positive")


# -- units and frames: the only place that maps UR vectors to SI poses ------------------------
def _pose_from_ur(vec: Any) -> Pose:
    """[x, y, z m, rx, ry, rz rotation vector rad] -> T_base_tcp."""
    v = np.asarray(vec, dtype=float)
    return make_pose(rotvec_to_matrix(v[3:6]), v[:3])


def _pose_to_ur(T: Pose) -> list[float]:
    return [*T[:3, 3].tolist(), *matrix_to_rotvec(T[:3, :3]).tolist()]


def _gripper_opening(position: int, config: UR5Config) -> float:
    """Robotiq raw position (0 open .. 255 closed) -> finger opening [m]."""
    return (1.0 - max(0, min(255, position)) / 255.0) * config.gripper_max_opening


def _gripper_position(opening: float, config: UR5Config) -> int:
    return int(round((1.0 - opening / config.gripper_max_opening) * 255))


def _gripper_force(force_n: float, config: UR5Config) -> int:
    lo, hi = config.gripper_force_range
    return int(round(min(1.0, max(0.0, (force_n - lo) / (hi - lo))) * 255))


# ---------------------------------------------------------------------------------------------


@dataclass
class RtdeLink:
    """The SDK objects of one connection (any of them may be a test double)."""

    control: Any
    receive: Any
    dashboard: Any | None = None


def open_rtde(ip: str, frequency: float) -> RtdeLink:
    """Open RTDE receive + control (which uploads the control script) and the Dashboard client."""
    rtde_receive = require_sdk("rtde_receive", package="ur-rtde", extra="hardware", backend="ur5")
    rtde_control = require_sdk("rtde_control", package="ur-rtde", extra="hardware", backend="ur5")
    dashboard_client = require_sdk("dashboard_client", package="ur-rtde", extra="hardware", backend="ur5")
    receive = rtde_receive.RTDEReceiveInterface(ip, frequency)
    try:
        control = rtde_control.RTDEControlInterface(ip, frequency)
    except Exception:
        receive.disconnect()
        raise
    return RtdeLink(control, receive, dashboard_client.DashboardClient(ip))


class UR5(Arm):
    """A UR5 on ur_rtde. See the module docstring for the design."""

    def __init__(self, name: str, config: UR5Config, *, clock: Clock | None = None,
                 rtde_factory: Callable[[str, float], RtdeLink] = open_rtde,
                 gripper_factory: Callable[[str, int, Clock], RobotiqGripper] | None = None):
        super().__init__(name, ArmInfo(
            model="ur5", dof=6, joint_lower=(-JOINT_LIMIT,) * 6, joint_upper=(JOINT_LIMIT,) * 6,
            max_tcp_speed=config.max_tcp_speed, max_tcp_rot_speed=config.max_tcp_rot_speed,
            control_rates_hz=tuple(float(r) for r in config.control_rates_hz),
            gripper_max_opening=config.gripper_max_opening,
        ))
        self.config = config
        self._clock = clock or WallClock()
        self._rtde_factory = rtde_factory
        self._gripper_factory = gripper_factory or (lambda host, port, clk: RobotiqGripper(host, port, clk))
        self._retry = RetryPolicy(config.connect_attempts, config.retry_delay)
        self._link: RtdeLink | None = None
        self._gripper: RobotiqGripper | None = None
        self._gripper_opening = config.gripper_max_opening
        self._estop_latched = False
        self._target: Pose = np.eye(4)
        self._cycle_start: Any = None
        self._was_faulted = False
        self._watchdog_armed = False  # armed for the life of the control program

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "UR5":
        return cls(spec.name, build_device_config(UR5Config, spec, context.config.source), clock=context.clock)

    @property
    def _what(self) -> str:
        return f"arm {self.name} (UR5 at {self.config.ip})"

    # -- lifecycle ---------------------------------------------------------------------
    def _connect(self) -> None:
        refuse_placeholder(self.config.ip, self._what, f"[arms.{self.name}] ip")
        self._link = connect_with_retries(
            self._open_once, what=self._what, policy=self._retry, cleanup=self._drop_link,
            clock=self._clock,
            hint=f"check that the controller is on, in remote control (e-Series), that [arms.{self.name}] ip is the "
                 "address the pendant shows (Settings > Network), and that no other program holds the RTDE link",
        )
        if self.config.gripper == "robotiq":
            self._open_gripper()

    def _open_once(self) -> RtdeLink:
        link = self._rtde_factory(self.config.ip, self.config.rtde_frequency)
        self._link = link
        if not (link.receive.isConnected() and link.control.isConnected()):
            raise ConnectionLost(f"{self._what}: RTDE did not connect")
        c = self.config
        if not link.control.setTcp(list(c.tcp_offset)):
            raise DriverError(f"{self._what}: setTcp({list(c.tcp_offset)}) was refused")
        if not link.control.setPayload(c.payload_kg, list(c.payload_cog)):
            raise DriverError(f"{self._what}: setPayload({c.payload_kg}, {list(c.payload_cog)}) was refused")
        return link

    def _open_gripper(self) -> None:
        gripper = self._gripper_factory(self.config.ip, self.config.gripper_port, self._clock)
        try:
            gripper.connect()
            gripper.activate(timeout=self.config.gripper_timeout)
            self._gripper_opening = _gripper_opening(gripper.get("POS"), self.config)
        except Exception:
            gripper.close()
            self._drop_link()
            raise
        self._gripper = gripper

    def _activate(self) -> None:
        with self._sdk("activate"):
            self._ensure_link()
            c = self._link.control
            if self._fault()[0] == FAULT_SCRIPT_STOPPED:  # e.g. the watchdog stopped it while deactivated
                if not c.reuploadScript():
                    raise DriverError(f"{self._what}: reuploadScript() failed; is the robot in remote control?")
                self._watchdog_armed = False
            self._raise_if_faulted("activate")
            if not self._watchdog_armed:
                self._arm_watchdog()
            self._restart_from_measured()

    def _arm_watchdog(self) -> None:
        if self.config.watchdog_hz > 0:
            if not self._link.control.setWatchdog(self.config.watchdog_hz):
                raise DriverError(f"{self._what}: setWatchdog({self.config.watchdog_hz}) was refused")
            self._watchdog_armed = True

    def _deactivate(self) -> None:
        pass  # stop() already left the arm at rest with servo mode off

    def _close(self) -> None:
        if self._gripper is not None:
            self._gripper.close()
            self._gripper = None
        link = self._link
        try:
            if link is not None and link.control.isConnected():
                link.control.stopScript()
        except RuntimeError as e:  # the link died first; the watchdog / disconnect stops the script
            log.warning("%s: stopScript on close failed: %s", self._what, e)
        self._drop_link()

    def _drop_link(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            for part in (link.control, link.receive):
                part.disconnect()

    # -- state -------------------------------------------------------------------------
    def _fault(self) -> tuple[int, str]:
        r, c = self._link.receive, self._link.control
        safety = int(r.getSafetyMode())
        if safety not in SAFETY_OK or r.isProtectiveStopped():
            safety = SAFETY_PROTECTIVE_STOP if safety in SAFETY_OK else safety
            return safety, SAFETY_MODES.get(safety, f"safety mode {safety}")
        robot_mode = int(r.getRobotMode())
        if robot_mode != ROBOT_MODE_RUNNING:
            return (FAULT_ROBOT_MODE + robot_mode,
                    f"robot mode {ROBOT_MODES.get(robot_mode, robot_mode)}: power on and release the brakes on the pendant")
        if self._estop_latched:
            return FAULT_SOFTWARE_ESTOP, "emergency stop requested by rovid; clear_fault() then activate()"
        if not c.isProgramRunning():
            return FAULT_SCRIPT_STOPPED, ("the RTDE control script is not running (watchdog tripped, stopped on the "
                                          "pendant, or another program took over); clear_fault() then activate()")
        return 0, ""

    def _read_state(self) -> ArmState:
        with self._sdk("read_state"):
            return self._read_state_unchecked()

    def _read_state_unchecked(self) -> ArmState:
        self._ensure_link()
        r = self._link.receive
        code, message = self._fault()
        if code and not self._was_faulted:
            log.error("%s: fault %d: %s", self._what, code, message)
        self._was_faulted = code != 0
        if code == 0:
            self._kick_watchdog()
        return ArmState(
            timestamp=self._clock.now(),
            q=np.asarray(r.getActualQ(), dtype=float),
            dq=np.asarray(r.getActualQd(), dtype=float),
            tcp_pose=_pose_from_ur(r.getActualTCPPose()),
            gripper_opening=self._gripper_opening,
            fault_code=code,
            fault_message=message,
            accepts_motion=code == 0 and self.lifecycle is Lifecycle.ACTIVE,
        )

    def _kick_watchdog(self) -> None:
        if self._watchdog_armed:
            self._link.control.kickWatchdog()

    def _tcp_target(self) -> Pose:
        return self._target.copy()

    # -- motion ------------------------------------------------------------------------
    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        with self._sdk("servoL"):
            self._ensure_link()
            c = self._link.control
            target = delta.apply(self._target)
            if self._cycle_start is not None:
                c.waitPeriod(self._cycle_start)  # at most one setpoint per RTDE cycle
            self._cycle_start = c.initPeriod()
            if not c.servoL(_pose_to_ur(target), 0.0, 0.0, dt, self.config.servo_lookahead_time, self.config.servo_gain):
                self._refused("servoL")
            self._target = target

    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        if self._gripper is None:
            raise NotActivated(f"{self._what}: no gripper configured ([arms.{self.name}] gripper = \"none\")")
        with self._sdk("set_gripper"):
            raw = self._gripper.move(_gripper_position(opening, self.config), self.config.gripper_speed,
                                     _gripper_force(force, self.config), wait=wait, timeout=self.config.gripper_timeout,
                                     tick=self._kick_watchdog)
        self._gripper_opening = _gripper_opening(raw, self.config)
        return self._gripper_opening

    def _stop(self) -> None:
        with self._sdk("stop"):
            self._stop_unchecked()

    def _stop_unchecked(self) -> None:
        self._ensure_link()
        c = self._link.control
        c.servoStop(self.config.stop_deceleration)
        self._cycle_start = None
        t_end = self._clock.now() + self.config.stop_timeout
        while np.max(np.abs(self._link.receive.getActualQd())) >= REST_SPEED:
            if self._clock.now() >= t_end:
                log.warning("%s: not at rest %.1f s after stop", self._what, self.config.stop_timeout)
                break
            self._kick_watchdog()
            sleep_for(self._clock, 0.01)
        self._restart_from_measured()

    def _emergency_stop(self) -> None:
        self._estop_latched = True
        try:
            if self._link is not None and self._link.control.isConnected():
                self._link.control.servoStop(10.0)  # the fastest deceleration servoStop takes
                self._link.control.stopScript()  # no rovid motion until clear_fault() + activate()
        except RuntimeError as e:  # latched anyway; a dead link also ends the control script
            log.error("%s: emergency stop over RTDE failed: %s", self._what, e)

    def _clear_fault(self) -> None:
        with self._sdk("clear_fault"):
            self._clear_fault_unchecked()

    def _clear_fault_unchecked(self) -> None:
        self._ensure_link()
        link = self._link
        if self._fault()[0] == SAFETY_PROTECTIVE_STOP and self.config.unlock_protective_stop and link.dashboard is not None:
            self._unlock_protective_stop(link.dashboard)
        self._estop_latched = False
        if not link.control.isProgramRunning():
            if not link.control.reuploadScript():
                raise DriverError(f"{self._what}: reuploadScript() failed; is the robot in remote control?")
            self._watchdog_armed = False  # a new program has no watchdog
        self._cycle_start = None
        self._raise_if_faulted("clear_fault")
        self._restart_from_measured()

    def _unlock_protective_stop(self, dashboard: Any) -> None:
        try:
            dashboard.connect()
            try:
                dashboard.closeSafetyPopup()
                dashboard.unlockProtectiveStop()
            finally:
                dashboard.disconnect()
        except RuntimeError as e:  # the controller refuses within 5 s of the stop
            raise ArmFault(f"{self._what}: the Dashboard server did not unlock the protective stop ({e}); wait 5 s "
                           "after the stop, remove its cause, and call clear_fault() again", code=SAFETY_PROTECTIVE_STOP) from e

    # -- link and fault plumbing ---------------------------------------------------------
    @contextlib.contextmanager
    def _sdk(self, action: str) -> Iterator[None]:
        """ur_rtde raises bare RuntimeError (a dropped link, a refused call): make it a DriverError."""
        try:
            yield
        except DriverError:
            raise
        except RuntimeError as e:
            raise ConnectionLost(f"{self._what}: {action}: {e}; check the network, the next call reconnects") from e

    def _restart_from_measured(self) -> None:
        """The no-jump rule: the next delta starts from where the arm is."""
        self._target = _pose_from_ur(self._link.receive.getActualTCPPose())

    def _ensure_link(self) -> None:
        """Reconnect (bounded) after a network drop; motion resumes from the measured pose."""
        link = self._link
        if link is not None and link.receive.isConnected() and link.control.isConnected():
            return
        if link is None:
            raise ConnectionLost(f"{self._what}: not connected; connect() first")
        log.warning("%s: RTDE link lost; reconnecting (%d tries)", self._what, self._retry.attempts)

        def reconnect_once() -> RtdeLink:
            if not (link.receive.isConnected() or link.receive.reconnect()):
                raise ConnectionLost(f"{self._what}: RTDE receive reconnect failed")
            if not (link.control.isConnected() or link.control.reconnect()):
                raise ConnectionLost(f"{self._what}: RTDE control reconnect failed")
            return link

        def cleanup() -> None:
            link.control.disconnect()
            link.receive.disconnect()

        connect_with_retries(reconnect_once, what=self._what, policy=self._retry, cleanup=cleanup,
                             clock=self._clock,
                             hint="the arm holds its last target and the watchdog stops the script; check the network")
        self._cycle_start = None
        self._watchdog_armed = False  # a new control program: the old watchdog went with the old one
        if self.lifecycle is Lifecycle.ACTIVE and self._fault()[0] == 0:
            self._arm_watchdog()
        self._restart_from_measured()

    def _raise_if_faulted(self, action: str) -> None:
        code, message = self._fault()
        if code:
            raise ArmFault(f"{self._what}: {action} refused: fault {code}: {message}", code=code)

    def _refused(self, name: str) -> None:
        code, message = self._fault()
        if code:
            raise ArmFault(f"{self._what}: {name} refused: fault {code}: {message}; clear_fault() then activate()", code=code)
        raise DriverError(f"{self._what}: {name} was refused by the control script with no fault reported")
