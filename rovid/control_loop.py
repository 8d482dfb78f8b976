"""The 20 Hz delta end-effector control loop (the paper's keypoint-conditioned policy).

A dedicated thread wakes on absolute deadlines (t0 + k * period, so no drift) of the cell
clock; deadlines that passed while a cycle was held up are skipped (counted in
``LoopStats.skipped``), never caught up back to back. Each cycle: read the state -> safety
checks -> keypoint cost to the current waypoint -> advance when L <= epsilon -> next
setpoint from Ruckig (velocity / acceleration / jerk limited) -> check the setpoint -> send
the TCP delta.

Ruckig runs in a 6-D space: TCP position [m] and the rotation vector [rad] of the TCP
orientation relative to the segment's start. It is re-planned every cycle (targets can move
on), with its state seeded from the measured pose at every segment start and after every
stop; in between it continues from its own last output, because the driver applies each
delta to its servo target (seeding from a lagging measurement each cycle would make the
commanded path creep behind). The measured TCP is checked against the setpoint every cycle:
more than ``max_tracking_error`` apart stops the arm.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, Synchronization

from drivers.arm import Arm, TcpDelta
from drivers.clock import Clock, WallClock, request_realtime
from drivers.errors import DriverError
from drivers.poses import Pose, make_pose, matrix_to_rotvec, rotvec_to_matrix
from rovid.motion import GripperAction, MotionStep, Segment, Waypoint, keypoint_cost
from rovid.safety import SafetyLimits, SafetyMonitor, SafetyViolation

log = logging.getLogger(__name__)
AXIS_FLOOR = 0.3  # share of a limit every axis keeps when limits are scaled to the direction


class MotionAborted(RuntimeError):
    """The motion stopped before its end: ``reason`` says why (a limit, an e-stop, a fault)."""

    def __init__(self, reason: str, limit: str = ""):
        super().__init__(reason)
        self.reason = reason
        self.limit = limit


@dataclass(frozen=True)
class LoopConfig:
    """Rate [Hz]; ``realtime_priority`` asks Linux to run the loop thread SCHED_FIFO (needs root or
    CAP_SYS_NICE; without it the loop runs at normal priority and says so once); ``settle_speed`` [m/s] under which the final waypoint counts as settled;
    ``segment_timeout`` [s] per waypoint; ``max_tracking_error`` [m] between the measured TCP and the
    setpoint before the loop stops (a blocked or colliding arm)."""

    rate_hz: float = 20.0
    realtime_priority: int | None = 20  # SCHED_FIFO priority of the loop thread; None = leave it
    segment_timeout: float = 20.0
    settle_speed: float = 0.005
    max_tracking_error: float = 0.02

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 500.0:
            raise ValueError(f"rate_hz must be in [1, 500], got {self.rate_hz}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class LoopStats:
    """What the loop measured about itself. Times in seconds unless the name says otherwise."""

    cycles: int = 0
    overruns: int = 0
    skipped: int = 0  # cycles whose deadline had passed before the loop woke (not run)
    period_deviation: list[float] = field(default_factory=list)  # wall-clock wake - deadline
    compute: list[float] = field(default_factory=list)  # wake -> command sent
    ruckig_us: list[float] = field(default_factory=list)
    ik_us: list[float] = field(default_factory=list)
    tracking_error: list[float] = field(default_factory=list)  # |measured - last setpoint| [m]
    path: list[np.ndarray] = field(default_factory=list)  # measured TCP positions [m]
    setpoints: list[np.ndarray] = field(default_factory=list)  # commanded TCP positions [m]
    max_samples: int = 100_000

    def add(self, name: str, value: float | np.ndarray) -> None:
        series = getattr(self, name)
        if len(series) < self.max_samples:
            series.append(value)


class ControlLoop:
    """Runs motion steps on one arm. ``execute()`` blocks the caller until done or aborted;
    the cycles themselves run on the loop's own thread."""

    _warned_priority = False

    def __init__(self, arm: Arm, clock: Clock, limits: SafetyLimits | None = None,
                 config: LoopConfig | None = None, joint_check: object | None = None):
        self.arm = arm
        self.clock = clock
        self.config = config or LoopConfig()
        self.limits = limits or SafetyLimits()
        self.limits.check_against(arm.info, self.config.rate_hz)
        if not arm.info.accepts_rate(self.config.rate_hz):
            raise ValueError(f"the {arm.info.model} does not accept {self.config.rate_hz} Hz (rates {arm.info.control_rates_hz})")
        self.safety = SafetyMonitor(self.limits, self.config.period, joint_check)  # type: ignore[arg-type]
        self.stats = LoopStats()
        self._estop = threading.Event()
        self._cancel = threading.Event()
        self._otg = Ruckig(6, self.config.period)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._inp.synchronization = Synchronization.Phase

    # -- public ----------------------------------------------------------------------------
    def execute(self, steps: Sequence[MotionStep]) -> LoopStats:
        """Run ``steps`` in order on the loop thread; raises ``MotionAborted`` on any stop."""
        error: list[BaseException] = []
        self._cancel.clear()
        skipped = self.stats.skipped
        thread = threading.Thread(target=self._run_steps, args=(steps, error), name=f"control-{self.arm.name}", daemon=True)
        thread.start()
        thread.join()
        if self.stats.skipped > skipped:
            log.warning("arm %s: %d control cycle(s) skipped: the loop thread woke past their deadlines "
                        "(another thread held it up)", self.arm.name, self.stats.skipped - skipped)
        if error:
            raise error[0]
        return self.stats

    def emergency_stop(self) -> None:
        """Halt now, from any thread; the running motion aborts within one cycle."""
        self._estop.set()
        self.arm.emergency_stop()

    def cancel(self) -> None:
        """Stop the running motion with a controlled stop within one cycle (no fault latched)."""
        self._cancel.set()

    def release_estop(self) -> None:
        """Clear the e-stop latch; the arm needs ``clear_fault()`` and ``activate()`` too."""
        self._estop.clear()

    # -- loop thread -------------------------------------------------------------------------
    def _run_steps(self, steps: Sequence[MotionStep], error: list[BaseException]) -> None:
        self._raise_priority()
        step: MotionStep | None = None
        try:
            for step in steps:
                if self._estop.is_set():
                    raise MotionAborted("e-stop is engaged", "estop")
                if self._cancel.is_set():
                    raise MotionAborted("cancelled", "cancel")
                if isinstance(step, GripperAction):
                    self.arm.set_gripper(step.opening, force=step.force)
                else:
                    self._follow(step)
        except SafetyViolation as e:
            self._safe_stop()
            during = f" (during {step.label})" if step is not None and step.label else ""
            error.append(MotionAborted(f"{e}{during}", e.limit))
        except MotionAborted as e:
            self._safe_stop()
            error.append(e)
        except DriverError as e:
            self._safe_stop()
            if self._estop.is_set():  # pressed mid-cycle: the faulted arm refused the command before the flag was seen
                error.append(MotionAborted(f"e-stop pressed during motion (driver: {e})", "estop"))
            else:
                error.append(MotionAborted(f"driver: {e}", "driver"))
        except BaseException as e:  # never leave the arm moving on a bug
            self._safe_stop()
            error.append(e)

    def _raise_priority(self) -> None:
        """Real-time scheduling for this thread (Linux applies it per thread for pid 0), only
        on the wall clock: a sim loop that runs faster than real time must not hog a core."""
        prio = self.config.realtime_priority
        if prio is None or not isinstance(self.clock, WallClock):
            return
        e = request_realtime(prio)
        if e is not None:
            if not ControlLoop._warned_priority:
                log.warning("control loop runs without real-time priority (%s); grant CAP_SYS_NICE for lower jitter", e)
                ControlLoop._warned_priority = True

    def _safe_stop(self) -> None:
        try:
            if not self._estop.is_set():
                self.arm.stop()
        except DriverError as e:
            log.error("arm %s: stop after abort failed: %s; emergency stop", self.arm.name, e)
            self.arm.emergency_stop()

    def _follow(self, segment: Segment) -> None:
        """Follow one segment's waypoints until the last is reached and the arm settled."""
        period = self.config.period
        self.safety.reset()
        state = self.arm.read_state()
        start_pose = state.tcp_pose
        self._seed(start_pose)
        setpoint = start_pose
        index, waypoints = 0, segment.waypoints
        self._set_target(waypoints, 0)
        t0, wall0 = self.clock.now(), time.perf_counter()
        deadline_index = 0
        waypoint_deadline = t0 + self.config.segment_timeout
        while True:
            deadline_index += 1 + self._missed(t0, deadline_index)
            deadline = t0 + deadline_index * period
            self.clock.sleep_until(deadline)
            wake = time.perf_counter()
            self.stats.add("period_deviation", (wake - wall0) - deadline_index * period)
            if self._estop.is_set():
                raise MotionAborted("e-stop pressed during motion", "estop")
            if self._cancel.is_set():
                raise MotionAborted("cancelled", "cancel")
            state = self.arm.read_state()
            self.safety.check_state(state, self.clock.now())
            self.stats.add("path", state.tcp_position.copy())
            error = float(np.linalg.norm(state.tcp_position - setpoint[:3, 3]))
            self.stats.add("tracking_error", error)
            if error > self.config.max_tracking_error:
                raise SafetyViolation("tracking", f"the TCP is {error * 1000:.1f} mm off the setpoint (limit "
                                      f"{self.config.max_tracking_error * 1000:.0f} mm): blocked, in contact or overloaded")
            waypoint = waypoints[index]
            cost = keypoint_cost(state.tcp_pose, waypoint, start_pose)
            last = index == len(waypoints) - 1
            if cost <= waypoint.epsilon and (not last or self._settled()):
                if last:
                    return
                index += 1
                waypoint_deadline = self.clock.now() + self.config.segment_timeout
                self._set_target(waypoints, index)
            if self.clock.now() > waypoint_deadline:
                raise MotionAborted(f"waypoint {waypoint.label or index} not reached within {self.config.segment_timeout} s "
                                    f"(cost {cost:.4f}, epsilon {waypoint.epsilon})", "timeout")
            new_setpoint = self._next_setpoint()
            delta = TcpDelta.between(setpoint, new_setpoint)
            self.safety.check_setpoint(new_setpoint, delta, state)
            if self.safety.joint_check is not None:
                self.stats.add("ik_us", self.safety.joint_check.last_ik_us)
            sent = self.arm.command_tcp_delta(delta, period)
            setpoint = sent.apply(setpoint)
            self.stats.add("setpoints", setpoint[:3, 3].copy())
            if not np.allclose(sent.translation, delta.translation, atol=1e-7):
                self._inp.current_position = self._to_vector(setpoint)  # the driver capped it: follow what it got
            compute = time.perf_counter() - wake
            self.stats.add("compute", compute)
            self.stats.cycles += 1
            if compute > period:
                self.stats.overruns += 1

    def _missed(self, t0: float, index: int) -> int:
        """Deadlines after ``index`` already past (the thread was held up): they are skipped,
        not caught up, because catching up would send their deltas back to back, a burst of
        motion faster than every velocity limit allows."""
        missed = max(0, int((self.clock.now() - t0) / self.config.period) - index)
        self.stats.skipped += missed
        return missed

    def _settled(self) -> bool:
        return bool(np.linalg.norm(self._out.new_velocity[:3]) < self.config.settle_speed and self._last_result == Result.Finished)

    # -- Ruckig plumbing ---------------------------------------------------------------------
    def _seed(self, pose: Pose) -> None:
        """Start Ruckig from ``pose`` at rest; rotations are measured from its orientation."""
        self._R_ref = pose[:3, :3].copy()
        self._inp.current_position = self._to_vector(pose)
        self._inp.current_velocity = [0.0] * 6
        self._inp.current_acceleration = [0.0] * 6
        self._last_result = Result.Working

    def _set_target(self, waypoints: Sequence[Waypoint], index: int) -> None:
        """Aim Ruckig at ``waypoints[index]`` (to arrive at rest; the loop moves on to the next
        waypoint as soon as L <= epsilon, so it flows through intermediate ones).

        Velocity limits are scaled per axis to the direction of travel, never below
        ``AXIS_FLOOR`` of the limit, which keeps the Cartesian speed of a straight move within
        ``max_speed``. Acceleration and jerk are limited per axis.
        """
        target = np.asarray(self._to_vector(waypoints[index].pose))
        travel = target - np.asarray(self._inp.current_position)
        scale = np.ones(6)
        for part in (slice(0, 3), slice(3, 6)):
            norm = np.linalg.norm(travel[part])
            if norm > 1e-9:
                scale[part] = np.maximum(np.abs(travel[part]) / norm, AXIS_FLOOR)
        lim = self.limits
        self._inp.max_velocity = (np.array([lim.max_speed] * 3 + [lim.max_rot_speed] * 3) * scale).tolist()
        self._inp.max_acceleration = [lim.max_acceleration] * 3 + [lim.max_rot_acceleration] * 3
        self._inp.max_jerk = [lim.max_jerk] * 3 + [lim.max_rot_jerk] * 3
        self._inp.target_position = target.tolist()
        self._inp.target_velocity = [0.0] * 6
        self._inp.target_acceleration = [0.0] * 6

    def _next_setpoint(self) -> Pose:
        t = time.perf_counter()
        result = self._otg.update(self._inp, self._out)
        self.stats.add("ruckig_us", (time.perf_counter() - t) * 1e6)
        if result not in (Result.Working, Result.Finished):
            raise SafetyViolation("trajectory", f"Ruckig could not plan to the target (result {result})")
        self._last_result = result
        self._out.pass_to_input(self._inp)
        return self._to_pose(np.asarray(self._out.new_position))

    def _to_vector(self, pose: Pose) -> list[float]:
        return [*pose[:3, 3], *matrix_to_rotvec(pose[:3, :3] @ self._R_ref.T)]

    def _to_pose(self, v: np.ndarray) -> Pose:
        return make_pose(rotvec_to_matrix(v[3:]) @ self._R_ref, v[:3])
