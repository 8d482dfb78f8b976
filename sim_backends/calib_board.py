"""A textured ChArUco plate held by the sim gripper, so the sim cameras can see a calibration board.

``SimArmConfig.calibration_board = "6x8:30:22:DICT_4X4_50"`` (a ``calibration.board`` spec) adds
a fixed ``calibration_board`` link to the arm's URDF at the board holder's nominal mount
(``calibration.board.holder_mount``: gripped by a handle between the fingers, face along the
tool's +y). The plate is visual only (no collision shape), so the gripper, the fingers and the
TCP work as without it. Its mesh is a textured front quad and a white back quad 3 mm behind; the
texture is generated with OpenCV at first use into a cache directory, like ``compose_urdf``.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import cv2
import numpy as np

from calibration.board import BoardSpec, holder_mount
from drivers.errors import ConfigError
from drivers.poses import Pose

BOARD_LINK = "calibration_board"
PLATE_MASS = 0.1  # kg
PLATE_THICKNESS = 0.003  # m
PX_PER_SQUARE = 120  # texture resolution; finer than the cameras ever see it


def check_board_spec(spec: str) -> BoardSpec:
    """The parsed spec, or a ConfigError naming the field."""
    try:
        return BoardSpec.parse(spec)
    except ValueError as e:
        raise ConfigError(f"calibration_board: {e}") from e


def board_pose_in_tcp(spec: str) -> Pose:
    """T_tcp_board of the sim plate: the exact mount, ground truth for tests."""
    return holder_mount(check_board_spec(spec))


def with_board(urdf: Path, spec: str) -> Path:
    """A copy of the arm URDF ``urdf`` with the board plate fixed to its ``tcp`` link."""
    board = check_board_spec(spec)
    mount = holder_mount(board)
    text = urdf.read_text()
    digest = hashlib.sha1((text + str(board) + repr(mount.tolist())).encode()).hexdigest()[:12]
    out_dir = Path(tempfile.gettempdir()) / "rovid-urdf" / f"board-{digest}"
    out = out_dir / "arm_with_board.urdf"
    if out.exists():
        return out
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / "board.png"), board.image(PX_PER_SQUARE))
    (out_dir / "board.mtl").write_text("newmtl board\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd board.png\n")
    (out_dir / "board.obj").write_text(_plate_obj(board))
    rpy = _matrix_to_rpy(mount[:3, :3])
    link = f"""
  <link name="{BOARD_LINK}">
    <inertial><origin xyz="{board.size[0] / 2} {board.size[1] / 2} 0"/><mass value="{PLATE_MASS}"/>
      <inertia ixx="5e-4" iyy="5e-4" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="{out_dir / 'board.obj'}"/></geometry></visual>
  </link>
  <joint name="{BOARD_LINK}_joint" type="fixed">
    <parent link="tcp"/><child link="{BOARD_LINK}"/>
    <origin xyz="{' '.join(repr(float(v)) for v in mount[:3, 3])}" rpy="{' '.join(repr(float(v)) for v in rpy)}"/>
  </joint>
"""
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text.replace("</robot>", link + "</robot>"))
    tmp.replace(out)
    return out


def _plate_obj(board: BoardSpec) -> str:
    """Front quad (the board frame's z = 0, facing -z) textured with the board and its margin;
    back quad at z = +thickness mapped to one white margin texel."""
    w, h = board.size
    m = board.margin
    x0, y0, x1, y1 = -m, -m, w + m, h + m
    t = PLATE_THICKNESS
    white_u, white_v = 0.5 * m / (w + 2 * m), 1.0 - 0.5 * m / (h + 2 * m)
    return f"""mtllib board.mtl
o board_plate
v {x0} {y0} 0
v {x1} {y0} 0
v {x1} {y1} 0
v {x0} {y1} 0
v {x0} {y0} {t}
v {x1} {y0} {t}
v {x1} {y1} {t}
v {x0} {y1} {t}
vt 0 1
vt 1 1
vt 1 0
vt 0 0
vt {white_u} {white_v}
vn 0 0 -1
vn 0 0 1
usemtl board
f 1/1/1 3/3/1 2/2/1
f 1/1/1 4/4/1 3/3/1
f 5/5/2 6/5/2 7/5/2
f 5/5/2 7/5/2 8/5/2
"""


def _matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw [rad] (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) < 1e-9:  # gimbal lock: fold yaw into roll
        return float(np.arctan2(-R[1, 2], R[1, 1])), pitch, 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
