"""Arm models the sim knows: where their URDF is, and the parallel gripper added to it.

The URDFs come with installed packages (pybullet_data ships the xArm6, example-robot-data
ships the UR5 with meshes); nothing is downloaded. ``compose_urdf`` appends the same
two-finger gripper to either flange and resolves ``package://`` mesh paths, so pybullet
and Pinocchio load one identical file.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import tempfile
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError, MissingDependency

GRIPPER_MAX_OPENING = 0.085  # m, like the xArm Gripper and the Robotiq 2F-85
FINGER_TRAVEL = GRIPPER_MAX_OPENING / 2
TCP_OFFSET = 0.115  # m from the flange along its z axis, between the finger pads


@dataclass(frozen=True)
class RobotModel:
    """One arm model: URDF location, joints, flange link, a home posture and ratings."""

    name: str
    package_dir: Path
    urdf: str
    package_prefix: str
    joints: tuple[str, ...]
    flange_link: str
    home_q: tuple[float, ...]  # rad; TCP 0.25 m above the table at x = 0.4 m, pointing down
    max_tcp_speed: float  # m/s, the cap this driver applies (below the vendor rating)


def _pybullet_data() -> Path:
    try:
        import pybullet_data
    except ImportError as e:
        raise MissingDependency("the sim backend needs pybullet: pip install 'rovid[sim]'") from e
    return Path(pybullet_data.getDataPath())


def _example_robot_data() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise MissingDependency("the sim UR5 needs example-robot-data: pip install 'rovid[sim]'") from e
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))


def robot_model(name: str) -> RobotModel:
    """The model called ``name`` (``xarm6`` or ``ur5``)."""
    if name == "xarm6":
        return RobotModel(
            name="xarm6",
            package_dir=_pybullet_data() / "xarm" / "xarm_description",
            urdf="xarm6_robot_white.urdf",
            package_prefix="package://xarm_description/",
            joints=tuple(f"joint{i}" for i in range(1, 7)),
            flange_link="link6",
            home_q=(0.0, -0.2353, -0.8416, 0.0, 1.0769, 0.0),
            max_tcp_speed=0.25,
        )
    if name == "ur5":
        return RobotModel(
            name="ur5",
            package_dir=_example_robot_data() / "robots",
            urdf="ur_description/urdf/ur5_robot.urdf",
            package_prefix="package://example-robot-data/robots/",
            joints=("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                    "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"),
            flange_link="tool0",
            home_q=(-0.2764, -1.8038, 1.9455, -1.7124, -1.5708, -1.8472),
            max_tcp_speed=0.25,
        )
    raise ConfigError(f"unknown sim arm model '{name}'; the sim has 'xarm6' and 'ur5'")


def _urdf_path(model: RobotModel) -> Path:
    if model.name == "xarm6":
        return model.package_dir.parent / model.urdf
    return model.package_dir / model.urdf


def _gripper_xml(flange: str) -> str:
    """Palm + two prismatic fingers on ``flange``; the 0.07 m pads end 0.015 m beyond the TCP."""
    finger = """
  <link name="{side}_finger">
    <inertial><mass value="0.05"/><inertia ixx="2e-5" iyy="2e-5" izz="2e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 {y} -0.005"/><geometry><box size="0.02 0.012 0.07"/></geometry>
      <material name="finger"><color rgba="0.2 0.2 0.22 1"/></material></visual>
    <collision><origin xyz="0 {y} -0.005"/><geometry><box size="0.02 0.012 0.07"/></geometry></collision>
  </link>
  <joint name="{side}_finger_joint" type="prismatic">
    <parent link="gripper_palm"/><child link="{side}_finger"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 {axis} 0"/>
    <limit lower="0" upper="{travel}" effort="60" velocity="0.2"/>
  </joint>"""
    return f"""
  <link name="gripper_palm">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.4"/><inertia ixx="4e-4" iyy="4e-4" izz="3e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><box size="0.05 0.11 0.07"/></geometry>
      <material name="palm"><color rgba="0.75 0.75 0.78 1"/></material></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><box size="0.05 0.11 0.07"/></geometry></collision>
  </link>
  <joint name="gripper_mount" type="fixed">
    <parent link="{flange}"/><child link="gripper_palm"/><origin xyz="0 0 0"/>
  </joint>
  {finger.format(side="left", y=0.006, axis=1, travel=FINGER_TRAVEL)}
  {finger.format(side="right", y=-0.006, axis=-1, travel=FINGER_TRAVEL)}
  <link name="tcp">
    <inertial><mass value="0.001"/><inertia ixx="1e-8" iyy="1e-8" izz="1e-8" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_palm"/><child link="tcp"/><origin xyz="0 0 {TCP_OFFSET}"/>
  </joint>
"""


def compose_urdf(model: RobotModel) -> Path:
    """Write the arm + gripper URDF (absolute mesh paths) to a cache file and return it."""
    text = _urdf_path(model).read_text()
    text = text.replace(model.package_prefix, str(model.package_dir) + "/")
    text = text.replace("</robot>", _gripper_xml(model.flange_link) + "</robot>")
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    out = Path(tempfile.gettempdir()) / "rovid-urdf" / f"{model.name}-{digest}.urdf"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(out)
    return out
