"""A double of ``xarm.wrapper.XArmAPI`` and of the controller behind it.

Behaves like SDK 1.18: methods return an int code (0 ok, -1 not connected, -2 not ready,
1 the controller has an error, ...), getters return ``(code, value)``; lengths are mm and
angles degrees (the API is opened with ``is_radian=False``); ``vc_set_cartesian_velocity``
needs mode 5 and expires after ``duration`` s; error / warning changes and link changes reach
the registered callbacks; ``connect()`` raises a bare ``Exception`` like the SDK does.

``FakeXArmController`` is the arm: it outlives a connection (a network drop does not move the
arm) and advances on a ``ManualClock``. Its orientation maths is written out from elementary
rotations here, independently of the driver's.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

HOME_POSE = [300.0, 0.0, 300.0, 180.0, 0.0, 0.0]  # mm, deg: tool pointing down
HOME_JOINTS = [0.0, -30.0, -40.0, 0.0, 70.0, 0.0, 0.0]  # deg


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy_deg_to_R(rpy: Any) -> np.ndarray:
    r, p, y = np.radians(rpy)
    return _rz(y) @ _ry(p) @ _rx(r)


def R_to_rpy_deg(R: np.ndarray) -> list[float]:
    pitch = math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2]))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return [math.degrees(roll), math.degrees(pitch), math.degrees(yaw)]


def _expm(w: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3)
    k = w / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


class FakeXArmController:
    """The simulated xArm6 controller; ``calls`` logs every SDK call as (name, args, kwargs)."""

    def __init__(self, clock: Any):
        self.clock = clock
        clock.listeners.append(self.advance)
        self.calls: list[tuple[str, tuple, dict]] = []
        self.reachable = True
        self.failed_connects = 0
        self.apis: list[FakeXArmAPI] = []
        self.position = np.array(HOME_POSE[:3])
        self.R = rpy_deg_to_R(HOME_POSE[3:])
        self.joints = list(HOME_JOINTS)
        self.error_code = 0
        self.warn_code = 0
        self.persistent_error = False  # e.g. the e-stop button is still pressed
        self.state = 4
        self.mode = 0
        self.motion_enabled = False
        self.velocity = np.zeros(3)  # mm/s
        self.omega = np.zeros(3)  # rad/s, base frame
        self.velocity_left = 0.0  # s until the velocity command expires
        self.gripper_pos = 850.0
        self.gripper_block = None  # pulse where an object stops the fingers
        self.fence = False
        self.boundary: list[float] | None = None
        self.settings: dict[str, Any] = {}

    # -- simulation -------------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        return self.velocity_left > 0 and (np.any(self.velocity) or np.any(self.omega))

    def advance(self, dt: float) -> None:
        if self.error_code or self.state == 4 or self.mode != 5:
            self.velocity_left = 0.0
            return
        run = min(dt, self.velocity_left)
        if run > 0:
            self.position = self.position + self.velocity * run
            self.R = _expm(self.omega * run) @ self.R
            self.velocity_left -= run
            if self.velocity_left < 1e-9:
                self.velocity_left = 0.0
        if self.fence and self.boundary is not None:
            x_max, x_min, y_max, y_min, z_max, z_min = self.boundary
            x, y, z = self.position
            if not (x_min <= x <= x_max and y_min <= y <= y_max and z_min <= z <= z_max):
                self.raise_error(35)

    def raise_error(self, code: int, persistent: bool = False) -> None:
        """The controller reports an error: it stops and tells every connected API."""
        self.error_code, self.persistent_error = code, persistent
        self.state, self.velocity_left = 4, 0.0
        for api in self.apis:
            api._notify_error_warn()

    def drop_link(self, reachable: bool = False) -> None:
        """The network drops: every connection dies; ``reachable`` says whether reconnects work."""
        self.reachable = reachable
        for api in list(self.apis):
            api._lose_link()

    def pose(self) -> list[float]:
        return [*self.position.tolist(), *R_to_rpy_deg(self.R)]

    def calls_named(self, *names: str) -> list[tuple[str, tuple, dict]]:
        return [c for c in self.calls if c[0] in names]


class FakeXArmAPI:
    """Behaves like ``xarm.wrapper.XArmAPI`` for the calls the driver makes."""

    def __init__(self, port: str, controller: FakeXArmController, is_radian: bool = False, do_not_open: bool = False,
                 **kwargs: Any):
        assert is_radian is False, "the driver opens the API in degrees"
        self.port, self.kwargs = port, kwargs
        self.c = controller
        self._connected = False
        self._error_cbs: list[Callable] = []
        self._connect_cbs: list[Callable] = []
        self._state_cbs: list[Callable] = []
        if not do_not_open:
            self.connect()

    def _log(self, name: str, *args: Any, **kwargs: Any) -> None:
        self.c.calls.append((name, args, kwargs))

    # -- connection ---------------------------------------------------------------------------
    def connect(self, port: Any = None, **kwargs: Any) -> None:
        self._log("connect")
        if not self.c.reachable or self.c.failed_connects > 0:
            self.c.failed_connects = max(0, self.c.failed_connects - 1)
            raise Exception("connect socket failed")
        self._connected = True
        self.c.apis.append(self)
        for cb in self._connect_cbs:
            cb({"connected": True, "reported": True})
        self._notify_error_warn()

    def disconnect(self) -> None:
        self._log("disconnect")
        if self in self.c.apis:
            self.c.apis.remove(self)
        was, self._connected = self._connected, False
        if was:
            for cb in self._connect_cbs:
                cb({"connected": False, "reported": False})

    def _lose_link(self) -> None:
        self._connected = False
        if self in self.c.apis:
            self.c.apis.remove(self)
        for cb in self._connect_cbs:
            cb({"connected": False, "reported": False})

    def _notify_error_warn(self) -> None:
        for cb in self._error_cbs:
            cb({"error_code": self.c.error_code, "warn_code": self.c.warn_code})

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def error_code(self) -> int:
        return self.c.error_code

    @property
    def warn_code(self) -> int:
        return self.c.warn_code

    @property
    def state(self) -> int:
        return self.c.state

    @property
    def mode(self) -> int:
        return self.c.mode

    # -- callbacks ----------------------------------------------------------------------------
    def register_error_warn_changed_callback(self, callback: Callable) -> bool:
        self._error_cbs.append(callback)
        return True

    def register_connect_changed_callback(self, callback: Callable) -> bool:
        self._connect_cbs.append(callback)
        return True

    def register_state_changed_callback(self, callback: Callable) -> bool:
        self._state_cbs.append(callback)
        return True

    def release_error_warn_changed_callback(self, callback: Callable | None = None) -> bool:
        self._error_cbs.clear()
        return True

    def release_connect_changed_callback(self, callback: Callable | None = None) -> bool:
        self._connect_cbs.clear()
        return True

    def release_state_changed_callback(self, callback: Callable | None = None) -> bool:
        self._state_cbs.clear()
        return True

    # -- calls --------------------------------------------------------------------------------
    def _code(self, name: str, *args: Any, needs_ready: bool = False, **kwargs: Any) -> int:
        self._log(name, *args, **kwargs)
        if not self._connected:
            return -1
        if needs_ready and self.c.error_code:
            return 1
        if needs_ready and (self.c.state == 4 or not self.c.motion_enabled):
            return -2
        return 0

    def _set_state(self, state: int) -> None:
        if state != self.c.state:
            self.c.state = state
            for cb in self._state_cbs:
                cb({"state": state})

    def clean_error(self) -> int:
        code = self._code("clean_error")
        if code == 0 and not self.c.persistent_error:
            self.c.error_code = 0
            self._notify_error_warn()
        return code

    def clean_warn(self) -> int:
        code = self._code("clean_warn")
        if code == 0:
            self.c.warn_code = 0
        return code

    def motion_enable(self, enable: bool = True, servo_id: Any = None) -> int:
        code = self._code("motion_enable", enable)
        if code == 0:
            self.c.motion_enabled = bool(enable)
        return code

    def set_mode(self, mode: int = 0, detection_param: int = 0) -> int:
        code = self._code("set_mode", mode)
        if code == 0:
            self.c.mode = mode
        return code

    def set_state(self, state: int = 0) -> int:
        code = self._code("set_state", state)
        if code == 0:
            if self.c.error_code and state == 0:
                return 1
            self.c.velocity_left = 0.0
            self._set_state(2 if state == 0 else state)
        return code

    def emergency_stop(self) -> None:
        self._log("emergency_stop")
        if self._connected:
            self.c.velocity_left = 0.0
            self._set_state(4)
            self.c.motion_enabled = True
            self._set_state(2)  # the SDK's emergency_stop() ends with set_state(0)

    def set_collision_sensitivity(self, value: int, wait: bool = True) -> int:
        code = self._code("set_collision_sensitivity", value)
        self.c.settings["collision_sensitivity"] = value
        return code

    def set_self_collision_detection(self, on_off: bool) -> int:
        self.c.settings["self_collision"] = on_off
        return self._code("set_self_collision_detection", on_off)

    def set_tcp_offset(self, offset: list[float], is_radian: Any = None, wait: bool = True, **kwargs: Any) -> int:
        self.c.settings["tcp_offset"] = list(offset)
        return self._code("set_tcp_offset", offset, is_radian=is_radian)

    def set_tcp_load(self, weight: float, center_of_gravity: list[float], wait: bool = False, **kwargs: Any) -> int:
        self.c.settings["tcp_load"] = (weight, list(center_of_gravity))
        return self._code("set_tcp_load", weight, center_of_gravity)

    def set_reduced_tcp_boundary(self, boundary: list[float]) -> int:
        self.c.boundary = list(boundary)
        return self._code("set_reduced_tcp_boundary", boundary)

    def set_fence_mode(self, on: bool) -> int:
        self.c.fence = bool(on)
        return self._code("set_fence_mode", on)

    def get_position(self, is_radian: Any = None) -> tuple[int, list[float]]:
        assert not is_radian
        return self._code("get_position"), self.c.pose()

    def get_joint_states(self, is_radian: Any = None, num: int = 3) -> tuple[int, list[list[float]]]:
        speed = 20.0 if self.c.moving else 0.0  # deg/s, a stand-in for the joint speeds
        return self._code("get_joint_states"), [list(self.c.joints), [speed] * 7, [0.0] * 7]

    def vc_set_cartesian_velocity(self, speeds: list[float], is_radian: Any = None, is_tool_coord: bool = False,
                                  duration: float = -1, **kwargs: Any) -> int:
        code = self._code("vc_set_cartesian_velocity", list(speeds), is_radian=is_radian, is_tool_coord=is_tool_coord,
                          duration=duration, needs_ready=True)
        if code != 0:
            return code
        if self.c.mode != 5:
            return 51  # APIState.MODE_IS_NOT_CORRECT
        assert is_radian is False and is_tool_coord is False
        self.c.velocity = np.asarray(speeds[:3], dtype=float)
        self.c.omega = np.radians(np.asarray(speeds[3:6], dtype=float))
        self.c.velocity_left = duration if duration > 0 else math.inf
        self._set_state(1)
        return 0

    # -- gripper ------------------------------------------------------------------------------
    def set_gripper_mode(self, mode: int, **kwargs: Any) -> int:
        return self._code("set_gripper_mode", mode)

    def set_gripper_enable(self, enable: bool, **kwargs: Any) -> int:
        return self._code("set_gripper_enable", enable)

    def set_gripper_speed(self, speed: int, **kwargs: Any) -> int:
        return self._code("set_gripper_speed", speed)

    def set_gripper_position(self, pos: float, wait: bool = False, speed: Any = None, auto_enable: bool = False,
                             timeout: Any = None, **kwargs: Any) -> int:
        code = self._code("set_gripper_position", pos, wait=wait, speed=speed, auto_enable=auto_enable, needs_ready=False)
        if code == 0:
            block = self.c.gripper_block
            self.c.gripper_pos = max(float(pos), block) if block is not None and pos < block else float(pos)
        return code

    def get_gripper_position(self, **kwargs: Any) -> tuple[int, float]:
        return self._code("get_gripper_position"), self.c.gripper_pos


def factory(controller: FakeXArmController) -> Callable[[str], FakeXArmAPI]:
    """An ``api_factory`` for ``drivers.xarm6.XArm6`` that opens connections to ``controller``."""
    return lambda ip: FakeXArmAPI(ip, controller, is_radian=False, do_not_open=True)
