"""pybullet stand-ins for the lab's hardware, behind the ``drivers`` interfaces.

``sim_arm.SimArm`` (xArm6 or UR5 with a parallel gripper), ``sim_camera.SimCamera`` (a D435),
sharing one ``world.SimWorld`` per cell. ``cells/`` holds ready cell configs.
"""

from pathlib import Path

CELLS_DIR = Path(__file__).parent / "cells"


def cell_config_path(arm: str | None = None) -> Path:
    """The shipped sim cell for ``arm``: None or ``xarm6`` (default), ``ur5``, or ``dual``."""
    names = {None: "sim.toml", "xarm6": "sim.toml", "ur5": "sim-ur5.toml", "dual": "sim-dual.toml"}
    if arm not in names:
        raise ValueError(f"no shipped sim cell for arm '{arm}'; choose xarm6, ur5 or dual")
    return CELLS_DIR / names[arm]
