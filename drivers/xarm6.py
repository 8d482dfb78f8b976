"""UFACTORY xArm6 with the xArm Gripper, on ``xarm.wrapper.XArmAPI`` (pip ``xarm-python-sdk``).

Mode choice: Cartesian velocity mode 5 (``vc_set_cartesian_velocity(..., duration=)``), not
servo mode 1 (``set_servo_cartesian``). In mode 1 the controller executes each target at once
with its maximum speed and acceleration (the SDK marks speed/acc "reserved"; UFACTORY says to
send small steps at a high rate); at rovid's 20 Hz a capped 12 mm step becomes a stop-and-go
jerk that trips speed and collision errors (xArm-Python-SDK issues #30, #77). In mode 5 the
controller ramps the velocity with its own acceleration limits, which is smooth at 20 Hz, and
``duration`` makes every command expire by itself: if rovid stalls, crashes or loses the
network, the arm stops within one deadman period instead of carrying on. Tracking is closed on
the measured pose: each command asks for the velocity that reaches the new target exactly when
the deadman expires, so the arm lands on the last target when the stream stops.

Faults: the SDK's error/warning, state and connection callbacks update the driver as they
happen (no polling for them); the pose and joints are read with ``get_position`` /
``get_joint_states`` per call because the rich report (the one that carries error codes) comes
too slowly for a 20 Hz loop. A controller error latches as ``ArmFault`` with the SDK's meaning.

Units: the xArm speaks mm and degrees; this module converts in one place (the "units" section
below) and everything else is metres and radians. Vendor poses are x, y, z [mm] and roll,
pitch, yaw [deg] with R = Rz(yaw) Ry(pitch) Rx(roll), the same convention as
``drivers.poses.rpy_to_matrix``.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from drivers.arm import Arm, ArmInfo, ArmState, Lifecycle, TcpDelta
from drivers.cell import CellContext
from drivers.clock import Clock, WallClock, sleep_for
from drivers.config import DeviceSpec, build_device_config
from drivers.errors import ArmFault, ConfigError, ConnectionLost, DriverError, NotActivated
from drivers.poses import Pose, make_pose, matrix_to_rotvec, rpy_to_matrix
from drivers.reconnect import RetryPolicy, check_ip, connect_with_retries, refuse_placeholder
from drivers.registry import require_sdk

log = logging.getLogger(__name__)

MODE_POSITION, MODE_SERVO, MODE_CARTESIAN_VELOCITY = 0, 1, 5
STATE_READY, STATE_STOP = 0, 4
REST_SPEED = 2e-3  # rad/s on every joint: at rest

# xArm6 joint limits (UFACTORY xArm6 user manual), deg.
JOINT_LIMITS_DEG = ((-360, 360), (-118, 120), (-225, 11), (-360, 360), (-97, 180), (-360, 360))

# SDK API return codes (xarm.x3.code.APIState) the driver tells apart.
API_NOT_CONNECTED, API_NOT_READY, API_EMERGENCY_STOP = -1, -2, -9
API_HAS_ERROR, API_HAS_WARN = 1, 2
API_CODES = {
    -1: "not connected", -2: "not ready (motion not enabled or state not set)", -3: "API exception (bad parameter)",
    -6: "Cartesian limit", -7: "joint limit", -8: "out of range", -9: "emergency stop",
    1: "the controller has an uncleared error", 2: "the controller has an uncleared warning", 3: "reply timeout",
}

# Controller error codes (xarm.core.config.x_code.ControllerErrorCodeMap, SDK 1.18) with what to do.
E_STOP_CODES = (1, 2, 3)
CONTROLLER_ERRORS = {
    1: "Emergency Stop Button on the controller is pushed in; release it",
    2: "Emergency IO of the control box is triggered; ground the 2 EIs",
    3: "Emergency Stop Button of the three-state switch is pressed; release it",
    10: "servo motor error", **{10 + j: f"servo motor {j} error" for j in range(1, 8)},
    18: "force torque sensor communication error", 19: "end effector communication error",
    21: "kinematic error; re-plan the path",
    22: "self-collision: the arm was about to hit itself; move it back (xArm Studio) and re-plan",
    23: "joint angle exceeds limit; move the arm back into range (xArm Studio)",
    24: "speed exceeds limit; reduce max_tcp_speed or the command rate's step size",
    25: "planning error; re-plan or reduce the speed",
    30: "feedback speed exceeds limit", 31: "collision caused abnormal current: check for a collision, the payload "
    "(payload_kg / payload_cog) and collision_sensitivity",
    35: "safety boundary limit: the TCP reached the reduced TCP boundary (workspace_min / workspace_max); "
    "move it back inside (xArm Studio, boundary off)",
    37: "abnormal movement in manual mode; check payload and mounting settings",
    38: "abnormal joint angle; e-stop and contact UFACTORY",
}
SOFTWARE_ESTOP = API_EMERGENCY_STOP  # the fault code a latched rovid emergency_stop() reports


def controller_error_text(code: int) -> str:
    """The SDK's meaning of a controller error code, with what to do where known."""
    if code in CONTROLLER_ERRORS:
        return CONTROLLER_ERRORS[code]
    try:  # the SDK's own table for the codes rovid does not single out
        from xarm.core.config.x_code import ControllerError

        return str(ControllerError(code).title["en"])
    except Exception:  # SDK absent or code unknown to it
        return "controller error (see the xArm user manual's error code table)"


@dataclass(frozen=True)
class XArm6Config:
    """``[arms.<name>]`` of ``type = "xarm6"``.

    ``ip`` of the controller; speeds in m/s and rad/s; ``deadman_periods``: each velocity command
    expires after this many control periods; ``collision_sensitivity`` 0..5 (0 = off);
    ``tcp_offset_xyz`` [m] / ``tcp_offset_rpy`` [rad] from the flange to the TCP;
    ``payload_kg`` and ``payload_cog`` [m, flange frame]; ``workspace_min`` / ``workspace_max``
    [m, base frame] become the controller's own reduced TCP boundary (fence mode on);
    ``gripper_max_opening`` [m] at ``gripper_open_pulse``; ``gripper_speed`` in r/min.
    """

    ip: str
    max_tcp_speed: float = 0.25
    max_tcp_rot_speed: float = 1.0
    control_rates_hz: tuple[float, ...] = (20.0, 50.0, 100.0)
    deadman_periods: float = 1.5
    collision_sensitivity: int = 3
    tcp_offset_xyz: tuple[float, float, float] = (0.0, 0.0, 0.172)
    tcp_offset_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    payload_kg: float = 0.82
    payload_cog: tuple[float, float, float] = (0.0, 0.0, 0.048)
    workspace_min: tuple[float, float, float] | None = None
    workspace_max: tuple[float, float, float] | None = None
    gripper: bool = True
    gripper_max_opening: float = 0.085
    gripper_open_pulse: int = 850
    gripper_speed: int = 5000
    gripper_timeout: float = 5.0
    stop_timeout: float = 1.0
    connect_attempts: int = 3
    retry_delay: float = 0.5

    def __post_init__(self) -> None:
        check_ip(self.ip)
        RetryPolicy(self.connect_attempts, self.retry_delay)
        if not 0 < self.max_tcp_speed <= 1.0:
            raise ConfigError(f"max_tcp_speed: {self.max_tcp_speed} m/s must be in (0, 1] (xArm6 limit 1 m/s)")
        if not 0 < self.max_tcp_rot_speed <= 3.0:
            raise ConfigError(f"max_tcp_rot_speed: {self.max_tcp_rot_speed} rad/s must be in (0, 3]")
        if not self.control_rates_hz or any(not 0 < r <= 250 for r in self.control_rates_hz):
            raise ConfigError(f"control_rates_hz: {self.control_rates_hz} must be rates in (0, 250] Hz")
        if not 1.0 <= self.deadman_periods <= 5.0:
            raise ConfigError(f"deadman_periods: {self.deadman_periods} must be in [1, 5] control periods")
        if self.collision_sensitivity not in range(6):
            raise ConfigError(f"collision_sensitivity: {self.collision_sensitivity} must be an integer 0..5")
        for name in ("tcp_offset_xyz", "tcp_offset_rpy", "payload_cog"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ConfigError(f"{name}: need 3 finite numbers, got {value!r}")
        if not 0 <= self.payload_kg <= 5.0:
            raise ConfigError(f"payload_kg: {self.payload_kg} kg must be in [0, 5] (xArm6 payload)")
        if (self.workspace_min is None) != (self.workspace_max is None):
            raise ConfigError("workspace_min / workspace_max: give both or neither")
        if self.workspace_min is not None:
            lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
                raise ConfigError(f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max} on x, y and z [m]")
        if not 0.05 <= self.gripper_max_opening <= 0.15 or self.gripper_open_pulse <= 0:
            raise ConfigError("gripper_max_opening must be in [0.05, 0.15] m and gripper_open_pulse positive")
        if not 1000 <= self.gripper_speed <= 5000:
            raise ConfigError(f"gripper_speed: {self.gripper_speed} r/min must be in [1000, 5000]")
        if self.gripper_timeout <= 0 or self.stop_timeout <= 0:
            raise ConfigError("gripper_timeout / stop_timeout must be positive seconds")


# -- units: the only place that converts between the xArm's mm / deg and SI ---------------
MM_PER_M = 1000.0


def _pose_from_xarm(xyzrpy: Any) -> Pose:
    """[x, y, z mm, roll, pitch, yaw deg] -> T_base_tcp."""
    v = np.asarray(xyzrpy, dtype=float)[:6]
    return make_pose(rpy_to_matrix(np.radians(v[3:])), v[:3] / MM_PER_M)


def _pose_to_xarm(xyz_m: Any, rpy_rad: Any) -> list[float]:
    """Position [m] + roll, pitch, yaw [rad] -> [mm, mm, mm, deg, deg, deg]."""
    return [*(np.asarray(xyz_m, float) * MM_PER_M).tolist(), *np.degrees(np.asarray(rpy_rad, float)).tolist()]


def _twist_to_xarm(v: np.ndarray, w: np.ndarray) -> list[float]:
    """Linear [m/s] + angular velocity [rad/s] (base frame) -> [mm/s x3, deg/s x3]."""
    return [*(v * MM_PER_M).tolist(), *np.degrees(w).tolist()]


def _joints_from_xarm(values_deg: Any) -> np.ndarray:
    """First six joint values in deg (or deg/s) -> rad (or rad/s)."""
    return np.radians(np.asarray(values_deg, dtype=float)[:6])


def _mm(values_m: Any) -> list[float]:
    return (np.asarray(values_m, float) * MM_PER_M).tolist()


def _boundary_to_xarm(lo: Any, hi: Any) -> list[int]:
    """Workspace box [m] -> set_reduced_tcp_boundary's [x_max, x_min, y_max, y_min, z_max, z_min] mm."""
    lo_mm, hi_mm = _mm(lo), _mm(hi)
    return [int(round(v)) for pair in zip(hi_mm, lo_mm) for v in pair]


def _gripper_pulse(opening_m: float, config: XArm6Config) -> float:
    return opening_m / config.gripper_max_opening * config.gripper_open_pulse


def _gripper_opening(pulse: float, config: XArm6Config) -> float:
    return max(0.0, float(pulse) / config.gripper_open_pulse * config.gripper_max_opening)


# -----------------------------------------------------------------------------------------


def open_sdk_api(ip: str) -> Any:
    """A not-yet-connected ``XArmAPI`` in degrees (the SDK's default unit) with the rich report."""
    wrapper = require_sdk("xarm.wrapper", package="xarm-python-sdk", extra="hardware", backend="xarm6")
    return wrapper.XArmAPI(ip, is_radian=False, do_not_open=True, report_type="rich")


class XArm6(Arm):
    """An xArm6 with the xArm Gripper. See the module docstring for the design."""

    def __init__(self, name: str, config: XArm6Config, *, clock: Clock | None = None,
                 api_factory: Callable[[str], Any] = open_sdk_api):
        lower, upper = zip(*((math.radians(lo), math.radians(hi)) for lo, hi in JOINT_LIMITS_DEG))
        super().__init__(name, ArmInfo(
            model="xarm6", dof=6, joint_lower=tuple(lower), joint_upper=tuple(upper),
            max_tcp_speed=config.max_tcp_speed, max_tcp_rot_speed=config.max_tcp_rot_speed,
            control_rates_hz=tuple(float(r) for r in config.control_rates_hz),
            gripper_max_opening=config.gripper_max_opening,
        ))
        self.config = config
        self._clock = clock or WallClock()
        self._api_factory = api_factory
        self._retry = RetryPolicy(config.connect_attempts, config.retry_delay)
        self._api: Any = None
        self._lock = threading.Lock()  # the SDK calls back from its report thread
        self._error_code = 0
        self._warn_code = 0
        self._link_up = False
        self._estop_latched = False
        self._settings_applied = False
        self._target: Pose = np.eye(4)
        self._gripper_opening = config.gripper_max_opening

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "XArm6":
        return cls(spec.name, build_device_config(XArm6Config, spec, context.config.source), clock=context.clock)

    @property
    def _what(self) -> str:
        return f"arm {self.name} (xArm6 at {self.config.ip})"

    # -- lifecycle ---------------------------------------------------------------------
    def _connect(self) -> None:
        refuse_placeholder(self.config.ip, self._what, f"[arms.{self.name}] ip")
        self._open_with_retries(f"check that the controller is powered, the Ethernet cable, and that "
                                f"[arms.{self.name}] ip is the address xArm Studio shows")

    def _open_with_retries(self, hint: str) -> None:
        self._api = connect_with_retries(self._open_once, what=self._what, policy=self._retry,
                                         cleanup=self._drop_api, clock=self._clock, hint=hint)

    def _open_once(self) -> Any:
        api = self._api_factory(self.config.ip)
        self._api = api  # so a failed try can be cleaned up
        api.register_error_warn_changed_callback(self._on_error_warn)
        api.register_connect_changed_callback(self._on_connect_changed)
        api.register_state_changed_callback(self._on_state_changed)
        api.connect()
        if not api.connected:
            raise ConnectionLost(f"{self._what}: the SDK could not open the link")
        with self._lock:
            self._link_up = True
            self._error_code, self._warn_code = int(api.error_code), int(api.warn_code)
        self._call(api.clean_warn, "clean_warn")
        self._call(api.clean_error, "clean_error")
        with self._lock:
            self._error_code = int(api.error_code)
        self._settings_applied = False
        if self._error_code == 0:
            self._apply_settings(api)
        else:  # e.g. the e-stop is pressed: connect anyway, read_state() reports the fault
            log.error("%s: controller error %d (%s); settings are applied at activate()", self._what,
                      self._error_code, controller_error_text(self._error_code))
        if self.config.gripper:
            self._call(api.set_gripper_mode, "set_gripper_mode", 0)
            self._call(api.set_gripper_enable, "set_gripper_enable", True)
            self._call(api.set_gripper_speed, "set_gripper_speed", self.config.gripper_speed)
            self._gripper_opening = self._measure_gripper(api)
        return api

    def _apply_settings(self, api: Any) -> None:
        """Safety and tool settings; the xArm needs set_state(0) after changing them."""
        c = self.config
        self._call(api.motion_enable, "motion_enable", True)
        self._call(api.set_collision_sensitivity, "set_collision_sensitivity", c.collision_sensitivity)
        self._call(api.set_self_collision_detection, "set_self_collision_detection", True)
        self._call(api.set_tcp_offset, "set_tcp_offset", _pose_to_xarm(c.tcp_offset_xyz, c.tcp_offset_rpy),
                   is_radian=False, wait=True)
        self._call(api.set_tcp_load, "set_tcp_load", c.payload_kg, _mm(c.payload_cog))
        if c.workspace_min is not None:
            self._call(api.set_reduced_tcp_boundary, "set_reduced_tcp_boundary",
                       _boundary_to_xarm(c.workspace_min, c.workspace_max))
            self._call(api.set_fence_mode, "set_fence_mode", True)
        self._call(api.set_mode, "set_mode", MODE_POSITION)
        self._call(api.set_state, "set_state", STATE_READY)
        self._settings_applied = True

    def _activate(self) -> None:
        self._ensure_link()
        self._raise_if_faulted("activate")
        api = self._api
        if not self._settings_applied:
            self._apply_settings(api)
        self._enable_velocity_mode(api)
        self._restart_from_measured()

    def _enable_velocity_mode(self, api: Any) -> None:
        self._call(api.motion_enable, "motion_enable", True)
        self._call(api.set_mode, "set_mode", MODE_CARTESIAN_VELOCITY)
        self._call(api.set_state, "set_state", STATE_READY)

    def _deactivate(self) -> None:
        if self._api is not None and self._link_up:
            self._call(self._api.set_state, "set_state", STATE_STOP, allow_fault=True)

    def _close(self) -> None:
        self._drop_api()

    def _drop_api(self) -> None:
        api, self._api = self._api, None
        with self._lock:
            self._link_up = False
        if api is None:
            return
        for release in ("release_error_warn_changed_callback", "release_connect_changed_callback",
                        "release_state_changed_callback"):
            getattr(api, release)()
        api.disconnect()

    # -- SDK callbacks (from the SDK's report thread) ------------------------------------
    def _on_error_warn(self, data: dict[str, Any]) -> None:
        with self._lock:
            self._error_code = int(data.get("error_code", 0))
            self._warn_code = int(data.get("warn_code", 0))
        if self._error_code:
            log.error("%s: controller error %d: %s", self._what, self._error_code, controller_error_text(self._error_code))
        elif self._warn_code:
            log.warning("%s: controller warning %d", self._what, self._warn_code)

    def _on_connect_changed(self, data: dict[str, Any]) -> None:
        up = bool(data.get("connected", False))
        with self._lock:
            was, self._link_up = self._link_up, up
        if was and not up:
            log.error("%s: link lost", self._what)

    def _on_state_changed(self, data: dict[str, Any]) -> None:
        log.debug("%s: controller state %s", self._what, data.get("state"))

    # -- state -------------------------------------------------------------------------
    def _fault(self) -> tuple[int, str]:
        with self._lock:
            code = self._error_code
        if code:
            return code, controller_error_text(code)
        if self._estop_latched:
            return SOFTWARE_ESTOP, "emergency stop requested by rovid; clear_fault() then activate()"
        return 0, ""

    def _read_state(self) -> ArmState:
        self._ensure_link()
        api = self._api
        pose = self._measured_pose(api)
        code, states = api.get_joint_states(is_radian=False)
        self._check_read(code, "get_joint_states")
        fault_code, fault_message = self._fault()
        return ArmState(
            timestamp=self._clock.now(),
            q=_joints_from_xarm(states[0]),
            dq=_joints_from_xarm(states[1]),
            tcp_pose=pose,
            gripper_opening=self._gripper_opening,
            fault_code=fault_code,
            fault_message=fault_message,
            accepts_motion=fault_code == 0 and self.lifecycle is Lifecycle.ACTIVE,
        )

    def _measured_pose(self, api: Any) -> Pose:
        code, xyzrpy = api.get_position(is_radian=False)
        self._check_read(code, "get_position")
        return _pose_from_xarm(xyzrpy)

    def _tcp_target(self) -> Pose:
        return self._target.copy()

    # -- motion ------------------------------------------------------------------------
    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        self._ensure_link()
        api = self._api
        target = delta.apply(self._target)
        measured = self._measured_pose(api)
        deadman = dt * self.config.deadman_periods
        # The velocity that lands on the target when this command expires (see module docstring).
        v = (target[:3, 3] - measured[:3, 3]) / deadman
        w = matrix_to_rotvec(target[:3, :3] @ measured[:3, :3].T) / deadman
        v = self._limit(v, self.config.max_tcp_speed, "linear", "m/s")
        w = self._limit(w, self.config.max_tcp_rot_speed, "angular", "rad/s")
        code = api.vc_set_cartesian_velocity(_twist_to_xarm(v, w), is_radian=False, is_tool_coord=False, duration=deadman)
        self._check_motion(code, "vc_set_cartesian_velocity")
        self._target = target

    def _limit(self, vec: np.ndarray, limit: float, kind: str, unit: str) -> np.ndarray:
        norm = float(np.linalg.norm(vec))
        if norm <= limit:
            return vec
        log.warning("arm %s: catch-up %s velocity %.3f %s capped to %.3f %s", self.name, kind, norm, unit, limit, unit)
        return vec * (limit / norm)

    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        if not self.config.gripper:
            raise NotActivated(f"{self._what}: no gripper configured ([arms.{self.name}] gripper = false)")
        api = self._api
        log.debug("%s: the xArm Gripper has no force setting; %.1f N ignored", self._what, force)
        code = api.set_gripper_position(_gripper_pulse(opening, self.config), wait=wait, speed=self.config.gripper_speed,
                                        auto_enable=True, timeout=self.config.gripper_timeout)
        self._check_motion(code, "set_gripper_position")
        self._gripper_opening = self._measure_gripper(api)
        return self._gripper_opening

    def _measure_gripper(self, api: Any) -> float:
        code, pulse = api.get_gripper_position()
        self._check_read(code, "get_gripper_position")
        return _gripper_opening(pulse, self.config)

    def _stop(self) -> None:
        self._ensure_link()
        api = self._api
        self._call(api.vc_set_cartesian_velocity, "vc_set_cartesian_velocity", [0.0] * 6,
                   is_radian=False, is_tool_coord=False, duration=0, allow_fault=True)
        t_end = self._clock.now() + self.config.stop_timeout
        while True:
            code, states = api.get_joint_states(is_radian=False)
            self._check_read(code, "get_joint_states")
            if np.max(np.abs(_joints_from_xarm(states[1]))) < REST_SPEED:
                break
            if self._clock.now() >= t_end:
                log.warning("%s: not at rest %.1f s after stop", self._what, self.config.stop_timeout)
                break
            sleep_for(self._clock, 0.01)
        self._restart_from_measured()

    def _emergency_stop(self) -> None:
        self._estop_latched = True
        if self._api is not None:
            # emergency_stop() is set_state(4) + re-enable + set_state(0); set_state(4) after it
            # keeps the controller stopped until clear_fault() and activate().
            self._call(self._api.emergency_stop, "emergency_stop", allow_fault=True)
            self._call(self._api.set_state, "set_state", STATE_STOP, allow_fault=True)

    def _clear_fault(self) -> None:
        self._ensure_link()
        api = self._api
        self._call(api.clean_error, "clean_error", allow_fault=True)
        self._call(api.clean_warn, "clean_warn", allow_fault=True)
        with self._lock:
            self._error_code = int(api.error_code)
        self._estop_latched = False
        self._raise_if_faulted("clear_fault")

    # -- link and fault plumbing ---------------------------------------------------------
    def _restart_from_measured(self) -> None:
        """The no-jump rule: the next delta starts from where the arm is."""
        self._target = self._measured_pose(self._api)

    def _ensure_link(self) -> None:
        """Reconnect (bounded) when the SDK reported the link down; motion resumes from the measured pose."""
        with self._lock:
            up = self._link_up
        if self._api is not None and up and self._api.connected:
            return
        was_active = self.lifecycle is Lifecycle.ACTIVE
        log.warning("%s: link down; reconnecting (%d tries)", self._what, self._retry.attempts)
        self._drop_api()
        self._open_with_retries("the arm stopped on its own (velocity deadman); check the network, then call "
                                "read_state() again")
        if was_active and self._fault()[0] == 0:
            self._enable_velocity_mode(self._api)
        self._restart_from_measured()

    def _raise_if_faulted(self, action: str) -> None:
        code, message = self._fault()
        if code:
            raise ArmFault(f"{self._what}: {action} refused: fault {code}: {message}; "
                           "fix the cause, then clear_fault() and activate()", code=code)

    def _call(self, fn: Callable[..., Any], name: str, *args: Any, allow_fault: bool = False, **kwargs: Any) -> None:
        """Call an SDK setter; a non-zero code raises with its meaning (``allow_fault`` tolerates
        an existing controller error, e.g. while stopping)."""
        code = fn(*args, **kwargs)
        if code in (0, API_HAS_WARN, None):
            return
        if allow_fault and code in (API_HAS_ERROR, API_NOT_READY, API_EMERGENCY_STOP):
            log.warning("%s: %s returned %d (%s)", self._what, name, code, API_CODES.get(code, "?"))
            return
        self._raise_for(code, name)

    def _check_read(self, code: int, name: str) -> None:
        if code not in (0, API_HAS_WARN, API_HAS_ERROR):  # readings stay valid while faulted
            self._raise_for(code, name)

    def _check_motion(self, code: int, name: str) -> None:
        if code not in (0, API_HAS_WARN):
            self._raise_for(code, name)

    def _raise_for(self, code: int, name: str) -> None:
        if code == API_NOT_CONNECTED:
            with self._lock:
                self._link_up = False
            raise ConnectionLost(f"{self._what}: {name}: link lost; the next call reconnects")
        if code == API_HAS_ERROR:
            with self._lock:
                self._error_code = int(self._api.error_code) if self._api is not None else self._error_code
            err = self._error_code
            raise ArmFault(f"{self._what}: {name} refused: controller error {err}: {controller_error_text(err)}; "
                           "fix the cause, then clear_fault() and activate()", code=err)
        if code == API_NOT_READY:
            raise NotActivated(f"{self._what}: {name}: the controller is not ready (stopped by itself or by xArm "
                               "Studio); clear_fault() then activate()")
        raise DriverError(f"{self._what}: {name} failed with SDK code {code} ({API_CODES.get(code, 'see xArm API codes')})")
