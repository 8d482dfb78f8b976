"""Device interfaces (arms, RGB-D cameras, cells) and the hardware drivers behind them.

Units are SI everywhere (metres, radians, seconds); poses are 4x4 transforms as described
in ``drivers.poses``. This package imports nothing from the rest of rovid.
"""

from drivers.arm import Arm, ArmInfo, ArmState, Lifecycle, TcpDelta
from drivers.camera import Camera, Frame, Intrinsics
from drivers.cell import Cell, CellContext
from drivers.clock import Clock, WallClock, sleep_for
from drivers.config import CellConfig, DeviceSpec, load_cell_config, parse_cell_config
from drivers.errors import (
    ArmFault,
    CommandRejected,
    ConfigError,
    ConnectionLost,
    DriverError,
    FrameTimeout,
    MissingDependency,
    NotActivated,
)
from drivers.registry import BackendRegistry, require_sdk

__all__ = [
    "Arm", "ArmFault", "ArmInfo", "ArmState", "BackendRegistry", "Camera", "Cell", "CellConfig",
    "CellContext", "Clock", "CommandRejected", "ConfigError", "ConnectionLost", "DeviceSpec",
    "DriverError", "Frame", "FrameTimeout", "Intrinsics", "Lifecycle", "MissingDependency",
    "NotActivated", "TcpDelta", "WallClock", "load_cell_config", "parse_cell_config",
    "require_sdk", "sleep_for",
]
