"""A ``Cell``: the named arms and cameras of one robot cell, and where each camera is.

Built from a ``CellConfig`` through backend registries. Backends that need a shared
resource (a physics world, a camera sync group) get it from the ``CellContext``.
"""

from __future__ import annotations

import logging
from typing import Any, Callable, Protocol

from drivers.arm import Arm
from drivers.camera import Camera
from drivers.clock import Clock, WallClock
from drivers.config import CellConfig, DeviceSpec
from drivers.errors import ConfigError
from drivers.poses import Pose
from drivers.registry import BackendRegistry

log = logging.getLogger(__name__)


class CellContext:
    """What the devices of one cell share: config sections, shared resources, the clock."""

    def __init__(self, config: CellConfig):
        self.config = config
        self.clock: Clock = WallClock()
        self._shared: dict[str, Any] = {}
        self._clock_owner: str | None = None

    def section(self, name: str) -> dict[str, Any]:
        """A backend's own top-level table (e.g. ``[sim]``), empty if absent."""
        return dict(self.config.sections.get(name, {}))

    def shared(self, key: str, make: Callable[[], Any]) -> Any:
        """The cell-wide resource ``key``, made on first use (``make`` must do no I/O)."""
        if key not in self._shared:
            self._shared[key] = make()
        return self._shared[key]

    def lookup(self, key: str) -> Any:
        """A shared resource made earlier, or ``None``."""
        return self._shared.get(key)

    def provide_clock(self, clock: Clock, owner: str) -> None:
        """Let a backend (the sim) own the cell's time. Two owners cannot share a cell."""
        if self._clock_owner not in (None, owner):
            raise ConfigError(f"cell {self.config.name}: backends {self._clock_owner} and {owner} both need to own the clock")
        self.clock, self._clock_owner = clock, owner


class DeviceFactory(Protocol):
    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> Any: ...


def _construct(registry: BackendRegistry[Any], spec: DeviceSpec, context: CellContext) -> Any:
    try:
        device_class = registry.resolve(spec.type)
    except ConfigError as e:
        raise ConfigError(f"{context.config.source} {spec.where}: {e}") from e
    return device_class.from_spec(spec, context)


class Cell:
    """Named arms and cameras with their extrinsics. ``connect()`` opens all of them."""

    def __init__(self, config: CellConfig, arms: dict[str, Arm], cameras: dict[str, Camera], context: CellContext):
        self.config = config
        self.name = config.name
        self.arms = arms
        self.cameras = cameras
        self.context = context

    @classmethod
    def build(cls, config: CellConfig, arm_types: BackendRegistry[Arm], camera_types: BackendRegistry[Camera]) -> "Cell":
        """Construct every device (no I/O)."""
        context = CellContext(config)
        arms = {n: _construct(arm_types, s, context) for n, s in config.arms.items()}
        cameras = {n: _construct(camera_types, s, context) for n, s in config.cameras.items()}
        return cls(config, arms, cameras, context)

    @property
    def clock(self) -> Clock:
        return self.context.clock

    def T_base_camera(self, camera: str, arm: str) -> Pose:
        """Pose of camera ``camera`` in the base frame of ``arm``."""
        if (camera, arm) in self.config.extrinsics_errors:
            raise ConfigError(f"cell {self.name}: {self.config.extrinsics_errors[(camera, arm)]}")
        try:
            return self.config.extrinsics[(camera, arm)].copy()
        except KeyError:
            raise ConfigError(
                f"cell {self.name}: no extrinsics for camera '{camera}' in arm '{arm}' base frame; "
                f"run `rovid calibrate --camera {camera} --arm {arm}` or add "
                f"[cameras.{camera}.extrinsics.{arm}] to {self.config.source}"
            ) from None

    def connect(self) -> None:
        """Connect every device; on a failure, close what was opened and re-raise."""
        try:
            for device in [*self.arms.values(), *self.cameras.values()]:
                device.connect()
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        """Close every device, arms first (they stop), logging but not hiding failures."""
        errors = []
        for device in [*self.arms.values(), *self.cameras.values()]:
            try:
                device.close()
            except Exception as e:  # keep closing the others; re-raise the first below
                log.error("closing %s failed: %s", device.name, e)
                errors.append(e)
        if errors:
            raise errors[0]

    def __enter__(self) -> "Cell":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
