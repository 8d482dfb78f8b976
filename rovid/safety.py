"""Safety limits checked every control cycle before a command reaches the arm.

Each check raises ``SafetyViolation`` naming the limit and the values; the control loop
then stops the arm. Units: metres, radians, seconds, in the arm's base frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.arm import ArmInfo, ArmState, TcpDelta
from drivers.poses import Pose


class SafetyViolation(RuntimeError):
    """A limit was hit; ``limit`` names it (e.g. ``workspace``, ``stale_state``)."""

    def __init__(self, limit: str, message: str):
        super().__init__(f"{limit}: {message}")
        self.limit = limit


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of one arm. The workspace box is in the base frame [m]; speeds in m/s and
    rad/s, accelerations in m/s^2 and rad/s^2, jerks in m/s^3 and rad/s^3.

    ``max_step`` [m] and ``max_rot_step`` [rad] cap the TCP delta of one cycle;
    ``joint_margin`` [rad] keeps the IK solution off the joint limits; ``min_manipulability``
    (Yoshikawa's sqrt(det(J J^T))) keeps the arm off singularities; a state older than
    ``stale_periods`` control periods stops the arm.
    """

    workspace_min: tuple[float, float, float] = (0.15, -0.45, 0.005)
    workspace_max: tuple[float, float, float] = (0.75, 0.45, 0.6)
    max_speed: float = 0.2
    max_rot_speed: float = 0.8
    max_acceleration: float = 1.0
    max_rot_acceleration: float = 3.0
    max_jerk: float = 10.0
    max_rot_jerk: float = 30.0
    max_step: float = 0.015
    max_rot_step: float = 0.06
    joint_margin: float = 0.02
    min_manipulability: float = 0.002
    stale_periods: int = 3

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min), np.asarray(self.workspace_max)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise ValueError(f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max} on every axis")
        for name in ("max_speed", "max_rot_speed", "max_acceleration", "max_rot_acceleration", "max_jerk",
                     "max_rot_jerk", "max_step", "max_rot_step"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.stale_periods < 1:
            raise ValueError(f"stale_periods must be >= 1, got {self.stale_periods}")

    def check_against(self, info: ArmInfo, rate_hz: float) -> None:
        """Refuse limits the arm cannot honour (faster than its own caps)."""
        if self.max_speed > info.max_tcp_speed or self.max_rot_speed > info.max_tcp_rot_speed:
            raise ValueError(
                f"max_speed {self.max_speed} m/s / max_rot_speed {self.max_rot_speed} rad/s exceed the "
                f"{info.model}'s caps {info.max_tcp_speed} m/s / {info.max_tcp_rot_speed} rad/s")
        if self.max_speed / rate_hz > self.max_step:
            raise ValueError(f"max_speed {self.max_speed} m/s at {rate_hz} Hz needs steps above max_step {self.max_step} m")


class JointCheck:
    """Joint-limit and singularity check of a TCP setpoint with a Pinocchio model."""

    def __init__(self, kinematics: object, limits: SafetyLimits):
        from sim_backends.kinematics import ArmKinematics

        if not isinstance(kinematics, ArmKinematics):
            raise TypeError("JointCheck needs an ArmKinematics model")
        self.kinematics = kinematics
        self.limits = limits
        self.last_ik_us = 0.0

    def check(self, setpoint: Pose, q_measured: NDArray[np.float64]) -> NDArray[np.float64]:
        """IK of the setpoint seeded from the measured joints; returns the joints."""
        t0 = time.perf_counter()
        result = self.kinematics.ik(setpoint, q_measured, restarts=0, max_iterations=30)
        self.last_ik_us = (time.perf_counter() - t0) * 1e6
        w = self.kinematics.manipulability(result.q)
        if w < self.limits.min_manipulability:  # first: near a singularity DLS stalls, so it also explains a failed IK
            raise SafetyViolation("singularity", f"manipulability {w:.4f} below {self.limits.min_manipulability} "
                                  f"at setpoint {np.round(setpoint[:3, 3], 4).tolist()} m")
        if not result.ok:
            raise SafetyViolation("reachability", f"setpoint {np.round(setpoint[:3, 3], 4).tolist()} m has no IK solution near the "
                                  f"current joints (residual {result.position_error * 1000:.1f} mm)")
        k, m = self.kinematics, self.limits.joint_margin
        low, high = result.q < k.lower + m, result.q > k.upper - m
        if np.any(low | high):
            j = int(np.argmax(low | high))
            raise SafetyViolation("joint_limit", f"joint {j + 1} would reach {result.q[j]:.3f} rad, limits "
                                  f"[{k.lower[j]:.3f}, {k.upper[j]:.3f}] rad with a {m} rad margin")
        return result.q


class SafetyMonitor:
    """Per-cycle checks: state freshness, faults, workspace, step size, joints."""

    def __init__(self, limits: SafetyLimits, period: float, joint_check: JointCheck | None = None):
        self.limits = limits
        self.period = period
        self.joint_check = joint_check
        self._last_stamp = -np.inf
        self._unchanged = 0

    def reset(self) -> None:
        self._last_stamp, self._unchanged = -np.inf, 0

    def check_state(self, state: ArmState, now: float) -> None:
        """A fresh, unfaulted state, or a violation."""
        if state.fault_code != 0:
            raise SafetyViolation("arm_fault", f"the arm reports fault {state.fault_code}: {state.fault_message}")
        self._unchanged = self._unchanged + 1 if state.timestamp <= self._last_stamp else 0
        self._last_stamp = max(self._last_stamp, state.timestamp)
        age = now - state.timestamp
        limit = self.limits.stale_periods * self.period
        if age > limit + 1e-9 or self._unchanged >= self.limits.stale_periods:
            raise SafetyViolation("stale_state", f"no fresh arm state for {max(age, self._unchanged * self.period):.3f} s "
                                  f"(limit {self.limits.stale_periods} periods = {limit:.3f} s)")

    def check_setpoint(self, setpoint: Pose, delta: TcpDelta, state: ArmState) -> None:
        """The next setpoint is inside the box, the step within the caps, the joints fine."""
        p = setpoint[:3, 3]
        lo, hi = np.asarray(self.limits.workspace_min), np.asarray(self.limits.workspace_max)
        outside = (p < lo) | (p > hi)
        if np.any(outside):
            a = int(np.argmax(outside))
            raise SafetyViolation("workspace", f"setpoint {'xyz'[a]} = {p[a]:.4f} m is outside [{lo[a]:.3f}, {hi[a]:.3f}] m")
        step, rot = float(np.linalg.norm(delta.translation)), float(np.linalg.norm(delta.rotation))
        if step > self.limits.max_step + 1e-9:
            raise SafetyViolation("step_cap", f"TCP step {step * 1000:.1f} mm in one cycle exceeds {self.limits.max_step * 1000:.1f} mm")
        if rot > self.limits.max_rot_step + 1e-9:
            raise SafetyViolation("step_cap", f"TCP rotation step {rot:.4f} rad in one cycle exceeds {self.limits.max_rot_step} rad")
        if self.joint_check is not None:
            self.joint_check.check(setpoint, state.q)
