"""The ``Arm`` interface: one abstract class every arm backend (sim, xArm6, UR5) implements.

Lifecycle, as in ros2_control: constructing does no I/O; ``connect()`` opens the link and
checks the device; ``activate()`` enables motion; ``deactivate()`` brings the arm to rest and
refuses further motion; ``close()`` deactivates and releases the link. Only an activated arm
accepts motion commands. Poses follow ``drivers.poses`` (4x4, metres, radians, base frame).

The public motion methods here validate and clamp every command in one place, log each clamp,
and then call the backend's ``_send_*`` hook, so no backend can skip the checks.
"""

from __future__ import annotations

import abc
import enum
import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.errors import CommandRejected, NotActivated
from drivers.poses import Pose, matrix_to_rotvec, rotvec_to_matrix

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ArmInfo:
    """What an arm is, readable before connecting.

    Joint limits in rad; ``max_tcp_speed`` in m/s and ``max_tcp_rot_speed`` in rad/s are the
    caps this driver enforces per command; ``control_rates_hz`` are the command rates the
    controller accepts; ``gripper_max_opening`` in m.
    """

    model: str
    dof: int
    joint_lower: tuple[float, ...]
    joint_upper: tuple[float, ...]
    max_tcp_speed: float
    max_tcp_rot_speed: float
    control_rates_hz: tuple[float, ...]
    gripper_max_opening: float

    def accepts_rate(self, rate_hz: float) -> bool:
        """Whether ``rate_hz`` is one of the accepted command rates (within 1e-6 Hz)."""
        return any(abs(rate_hz - r) < 1e-6 for r in self.control_rates_hz)


@dataclass(frozen=True)
class ArmState:
    """One reading of an arm.

    ``timestamp`` [s] on the cell's clock; ``q`` [rad] and ``dq`` [rad/s] per joint;
    ``tcp_pose`` is T_base_tcp (4x4); ``gripper_opening`` [m] between the fingers;
    ``fault_code`` 0 means no fault, else the vendor code with ``fault_message``;
    ``accepts_motion`` is true only when activated and not faulted.
    """

    timestamp: float
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    tcp_pose: Pose
    gripper_opening: float
    fault_code: int = 0
    fault_message: str = ""
    accepts_motion: bool = False

    @property
    def tcp_position(self) -> NDArray[np.float64]:
        """TCP position [m] in the base frame."""
        return self.tcp_pose[:3, 3]


class Lifecycle(enum.Enum):
    """Where an arm is in its lifecycle."""

    UNCONFIGURED = "unconfigured"
    CONNECTED = "connected"
    ACTIVE = "active"
    CLOSED = "closed"


@dataclass(frozen=True)
class TcpDelta:
    """A TCP motion for one control period, in the base frame.

    ``translation`` [m]; ``rotation`` is a rotation vector [rad] applied about the TCP
    point (R_new = R(rotation) @ R_old).
    """

    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_vector(cls, v: ArrayLike) -> "TcpDelta":
        """From a 6-vector (dx, dy, dz [m], rx, ry, rz [rad])."""
        v = np.asarray(v, dtype=float)
        if v.shape != (6,):
            raise CommandRejected(f"a TCP delta is 6 numbers (dx, dy, dz, rx, ry, rz), got shape {v.shape}")
        return cls(v[:3].copy(), v[3:].copy())

    def apply(self, T: Pose) -> Pose:
        """The pose ``T`` moved by this delta."""
        out = T.copy()
        out[:3, 3] += self.translation
        out[:3, :3] = rotvec_to_matrix(self.rotation) @ T[:3, :3]
        return out

    @classmethod
    def between(cls, T_from: Pose, T_to: Pose) -> "TcpDelta":
        """The delta that moves ``T_from`` onto ``T_to``."""
        return cls(T_to[:3, 3] - T_from[:3, 3], matrix_to_rotvec(T_to[:3, :3] @ T_from[:3, :3].T))


class Arm(abc.ABC):
    """A robot arm with a parallel gripper. See the module docstring for the lifecycle."""

    def __init__(self, name: str, info: ArmInfo):
        self.name = name
        self.info = info
        self._lifecycle = Lifecycle.UNCONFIGURED

    # -- lifecycle ---------------------------------------------------------------------
    @property
    def lifecycle(self) -> Lifecycle:
        return self._lifecycle

    @property
    def is_connected(self) -> bool:
        return self._lifecycle in (Lifecycle.CONNECTED, Lifecycle.ACTIVE)

    def connect(self) -> None:
        """Open the link and check the device; raises ``ConnectionLost`` when unreachable."""
        if self.is_connected:
            return
        self._connect()
        self._lifecycle = Lifecycle.CONNECTED
        log.info("arm %s (%s) connected", self.name, self.info.model)

    def activate(self) -> None:
        """Enable motion. Targets start from the measured pose."""
        self._require(Lifecycle.CONNECTED, Lifecycle.ACTIVE, action="activate")
        if self._lifecycle is not Lifecycle.ACTIVE:
            self._activate()
            self._lifecycle = Lifecycle.ACTIVE
            log.info("arm %s active", self.name)

    def deactivate(self) -> None:
        """Bring the arm to rest and refuse motion until ``activate()``; safe to call twice."""
        if self._lifecycle is Lifecycle.ACTIVE:
            self.stop()
            self._deactivate()
            self._lifecycle = Lifecycle.CONNECTED
            log.info("arm %s deactivated", self.name)

    def close(self) -> None:
        """Deactivate and release the link; safe to call twice."""
        if self.is_connected:
            try:
                self.deactivate()
            finally:
                self._close()
                self._lifecycle = Lifecycle.CLOSED
                log.info("arm %s closed", self.name)

    def __enter__(self) -> "Arm":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading -----------------------------------------------------------------------
    def read_state(self) -> ArmState:
        """The current state; raises ``ConnectionLost`` when the arm stopped answering."""
        self._require(Lifecycle.CONNECTED, Lifecycle.ACTIVE, action="read_state")
        return self._read_state()

    # -- motion ------------------------------------------------------------------------
    def command_tcp_delta(self, delta: TcpDelta | ArrayLike, dt: float) -> TcpDelta:
        """Move the TCP target by ``delta`` over one control period ``dt`` [s].

        The delta is capped at ``max_tcp_speed * dt`` and ``max_tcp_rot_speed * dt`` (each cap
        logged). Returns the delta actually sent. Call once per control cycle.
        """
        self._require_active("command_tcp_delta")
        if not isinstance(delta, TcpDelta):
            delta = TcpDelta.from_vector(delta)
        self._check_period(dt)
        sent = self._cap(delta, dt)
        self._send_tcp_delta(sent, dt)
        return sent

    def servo_tcp(self, target: Pose, dt: float) -> TcpDelta:
        """Servo the TCP toward the absolute pose ``target`` (T_base_tcp) over one period.

        The step from the current target is capped like ``command_tcp_delta``; returns the
        delta actually sent.
        """
        self._require(Lifecycle.ACTIVE, action="servo_tcp")
        target = np.asarray(target, dtype=float)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise CommandRejected(f"servo_tcp: target must be a finite 4x4 pose, got shape {target.shape}")
        return self.command_tcp_delta(TcpDelta.between(self._tcp_target(), target), dt)

    def set_gripper(self, opening: float, *, force: float = 20.0, wait: bool = True) -> float:
        """Open or close the gripper to ``opening`` [m] with at most ``force`` [N].

        The opening is clamped to [0, gripper_max_opening]. With ``wait`` it returns when the
        fingers stop (at the target or blocked by an object). Returns the measured opening [m].
        """
        self._require_active("set_gripper")
        if not np.isfinite(opening) or not np.isfinite(force) or force <= 0:
            raise CommandRejected(f"set_gripper: opening {opening} m and force {force} N must be finite, force > 0")
        clamped = float(np.clip(opening, 0.0, self.info.gripper_max_opening))
        if clamped != opening:
            log.warning("arm %s: gripper opening %.4f m clamped to %.4f m", self.name, opening, clamped)
        return self._send_gripper(clamped, force, wait)

    def stop(self) -> None:
        """Controlled stop: decelerate to rest and hold. Safe to call twice or when idle."""
        if self._lifecycle is Lifecycle.ACTIVE:
            self._stop()

    def emergency_stop(self) -> None:
        """Halt at once by the fastest means the arm has; motion stays refused until
        ``clear_fault()``. Works in any connected state."""
        if self.is_connected:
            log.error("arm %s: EMERGENCY STOP", self.name)
            self._emergency_stop()

    def clear_fault(self) -> None:
        """Acknowledge a fault or an e-stop. The arm must be activated again to move."""
        self._require(Lifecycle.CONNECTED, Lifecycle.ACTIVE, action="clear_fault")
        self._clear_fault()
        if self._lifecycle is Lifecycle.ACTIVE:
            self._lifecycle = Lifecycle.CONNECTED
        log.info("arm %s: fault cleared; activate() to move again", self.name)

    # -- checks shared by every backend ------------------------------------------------
    def _require(self, *states: Lifecycle, action: str) -> None:
        if self._lifecycle not in states:
            raise NotActivated(
                f"arm {self.name}: {action} needs the arm {' or '.join(s.value for s in states)}, "
                f"it is {self._lifecycle.value}; call connect() / activate() first"
            )

    def _require_active(self, action: str) -> None:
        self._require(Lifecycle.ACTIVE, action=action)
        state = self._read_state()
        if state.fault_code != 0 or not state.accepts_motion:
            raise NotActivated(
                f"arm {self.name}: {action} refused, arm does not accept motion "
                f"(fault {state.fault_code}: {state.fault_message or 'none'}); clear_fault() then activate()"
            )

    def _check_period(self, dt: float) -> None:
        if not np.isfinite(dt) or not self.info.accepts_rate(1.0 / dt if dt > 0 else -1.0):
            raise CommandRejected(
                f"arm {self.name}: period dt={dt} s is not one the {self.info.model} accepts "
                f"(rates {list(self.info.control_rates_hz)} Hz)"
            )

    def _cap(self, delta: TcpDelta, dt: float) -> TcpDelta:
        t, r = np.asarray(delta.translation, dtype=float), np.asarray(delta.rotation, dtype=float)
        if t.shape != (3,) or r.shape != (3,):
            raise CommandRejected(
                f"arm {self.name}: TCP delta translation and rotation must be 3-vectors, got shapes {t.shape} and {r.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise CommandRejected(f"arm {self.name}: TCP delta is not finite: {delta}")
        t_max, r_max = self.info.max_tcp_speed * dt, self.info.max_tcp_rot_speed * dt
        t_norm, r_norm = float(np.linalg.norm(t)), float(np.linalg.norm(r))
        if t_norm > t_max:
            log.warning("arm %s: TCP step %.4f m capped to %.4f m (%.3f m/s)", self.name, t_norm, t_max, self.info.max_tcp_speed)
            t = t * (t_max / t_norm)
        if r_norm > r_max:
            log.warning("arm %s: TCP rotation step %.4f rad capped to %.4f rad", self.name, r_norm, r_max)
            r = r * (r_max / r_norm)
        return TcpDelta(t, r)

    # -- backend hooks -----------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> None:
        """Open the link and check the device."""

    @abc.abstractmethod
    def _activate(self) -> None:
        """Enable motion; reset the TCP target to the measured pose."""

    @abc.abstractmethod
    def _deactivate(self) -> None:
        """Leave the arm at rest, motion disabled."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the link."""

    @abc.abstractmethod
    def _read_state(self) -> ArmState:
        """Read the arm."""

    @abc.abstractmethod
    def _tcp_target(self) -> Pose:
        """The TCP pose the arm is currently servoing to (T_base_tcp)."""

    @abc.abstractmethod
    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        """Move the servo target by an already validated and capped delta."""

    @abc.abstractmethod
    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        """Drive the gripper; return the measured opening [m]."""

    @abc.abstractmethod
    def _stop(self) -> None:
        """Decelerate to rest; hold; reset the target to the measured pose."""

    @abc.abstractmethod
    def _emergency_stop(self) -> None:
        """Halt at once and latch a fault."""

    @abc.abstractmethod
    def _clear_fault(self) -> None:
        """Clear a latched fault."""
