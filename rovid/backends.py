"""The one place that maps config ``type`` names to device classes, and builds cells.

Add a device by registering it here; classes are imported only when a cell uses them.
"""

from __future__ import annotations

from pathlib import Path

from drivers.arm import Arm
from drivers.camera import Camera
from drivers.cell import Cell
from drivers.config import CellConfig, load_cell_config
from drivers.errors import ConfigError
from drivers.registry import BackendRegistry

ARM_TYPES: BackendRegistry[Arm] = BackendRegistry("arm")
ARM_TYPES.register("sim", "sim_backends.sim_arm:SimArm")
ARM_TYPES.register("xarm6", "drivers.xarm6:XArm6")
ARM_TYPES.register("ur5", "drivers.ur5:UR5")

CAMERA_TYPES: BackendRegistry[Camera] = BackendRegistry("camera")
CAMERA_TYPES.register("sim", "sim_backends.sim_camera:SimCamera")
CAMERA_TYPES.register("realsense", "drivers.realsense:RealSenseCamera")

SIM_TYPES = {"sim"}


def resolve_config(backend: str, config: str | Path | None, arm: str | None = None) -> CellConfig:
    """The cell config for ``--backend`` / ``--config`` / ``--arm``.

    ``sim`` without a config uses the shipped sim cell for ``arm`` (xarm6, ur5, dual).
    ``real`` needs a config whose devices are all hardware types.
    """
    if backend not in ("sim", "real"):
        raise ConfigError(f"--backend must be 'sim' or 'real', got '{backend}'")
    if config is None:
        if backend == "real":
            raise ConfigError("--backend real needs --config cell.toml describing the lab's arms and cameras (see README)")
        from sim_backends import cell_config_path

        try:
            config = cell_config_path(arm)
        except ValueError as e:
            raise ConfigError(f"--arm: {e}") from e
    elif arm is not None:
        raise ConfigError("--arm picks a shipped sim cell; with --config, name the arms in the config instead")
    cell_config = load_cell_config(config)
    devices = [*cell_config.arms.values(), *cell_config.cameras.values()]
    wrong = [d.where for d in devices if (d.type in SIM_TYPES) != (backend == "sim")]
    if wrong:
        raise ConfigError(f"{cell_config.source}: --backend {backend} does not match the types of {', '.join(wrong)}")
    return cell_config


def build_cell(config: CellConfig) -> Cell:
    """Construct (not connect) the cell's devices."""
    return Cell.build(config, ARM_TYPES, CAMERA_TYPES)
