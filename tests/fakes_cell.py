"""Test devices for ``drivers.cell``: built through a registry with ``from_spec(spec, context)``.

Every device appends ``"<name>.connect"`` / ``"<name>.close"`` to the shared event log
``context.shared("events", list)`` so tests can assert the order across devices.
A device whose params hold ``fail_connect = true`` raises ``ConnectionLost`` in connect().
"""

from __future__ import annotations

import numpy as np

from drivers.arm import Arm, ArmInfo, ArmState, TcpDelta
from drivers.camera import Camera, Frame, Intrinsics
from drivers.cell import CellContext
from drivers.clock import WallClock
from drivers.config import DeviceSpec
from drivers.errors import ConnectionLost
from drivers.poses import Pose

INFO = ArmInfo(
    model="FakeArm",
    dof=6,
    joint_lower=(-3.14,) * 6,
    joint_upper=(3.14,) * 6,
    max_tcp_speed=0.25,
    max_tcp_rot_speed=1.0,
    control_rates_hz=(100.0,),
    gripper_max_opening=0.085,
)


class FakeWorld:
    """A stand-in for a cell-wide shared resource (a physics world)."""

    instances = 0

    def __init__(self, seed: int):
        FakeWorld.instances += 1
        self.seed = seed


class FakeArm(Arm):
    def __init__(self, name: str, context: CellContext, fail_connect: bool = False):
        super().__init__(name, INFO)
        self.events: list[str] = context.shared("events", list)
        self.fail_connect = fail_connect
        self.pose = np.eye(4)

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "FakeArm":
        return cls(spec.name, context, fail_connect=bool(spec.params.get("fail_connect", False)))

    def _connect(self) -> None:
        self.events.append(f"{self.name}.connect")
        if self.fail_connect:
            raise ConnectionLost(f"arm {self.name}: no answer")

    def _activate(self) -> None:
        self.events.append(f"{self.name}.activate")

    def _deactivate(self) -> None:
        self.events.append(f"{self.name}.deactivate")

    def _close(self) -> None:
        self.events.append(f"{self.name}.close")

    def _read_state(self) -> ArmState:
        return ArmState(0.0, np.zeros(6), np.zeros(6), self.pose.copy(), 0.085, accepts_motion=True)

    def _tcp_target(self) -> Pose:
        return self.pose.copy()

    def _send_tcp_delta(self, delta: TcpDelta, dt: float) -> None:
        self.pose = delta.apply(self.pose)

    def _send_gripper(self, opening: float, force: float, wait: bool) -> float:
        return opening

    def _stop(self) -> None:
        self.events.append(f"{self.name}.stop")

    def _emergency_stop(self) -> None:
        pass

    def _clear_fault(self) -> None:
        pass


class WorldArm(FakeArm):
    """An arm that lives in the cell's shared ``FakeWorld`` and owns the cell's clock."""

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "WorldArm":
        arm = cls(spec.name, context)
        arm.world = context.shared("world", lambda: FakeWorld(context.section("sim").get("seed", 0)))
        context.provide_clock(WORLD_CLOCK, owner="world")
        return arm


WORLD_CLOCK = WallClock()


class FakeCamera(Camera):
    def __init__(self, name: str, serial: str, context: CellContext, fail_connect: bool = False):
        super().__init__(name, serial)
        self.events: list[str] = context.shared("events", list)
        self.fail_connect = fail_connect
        self.world = context.lookup("world")

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "FakeCamera":
        return cls(spec.name, str(spec.params.get("serial", "0")), context, bool(spec.params.get("fail_connect", False)))

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)

    def _connect(self) -> None:
        self.events.append(f"{self.name}.connect")
        if self.fail_connect:
            raise ConnectionLost(f"camera {self.name}: not found")

    def _read(self, timeout: float) -> Frame:
        return Frame(0.0, 0, np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32))

    def _close(self) -> None:
        self.events.append(f"{self.name}.close")


class OtherClockCamera(FakeCamera):
    """A camera backend that also wants to own the clock: cannot share a cell with WorldArm."""

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "OtherClockCamera":
        context.provide_clock(WallClock(), owner="replay")
        return cls(spec.name, "0", context)
