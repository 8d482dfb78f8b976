"""Board poses for a calibration: diverse, reachable, inside the camera's view, facing it.

Candidates are drawn around the camera's optical axis: a board centre at a random pixel of the
central image region and a random distance, its printed face turned back at the camera, then
tilted about both board axes and spun about its normal (so the tool rotates about all three
axes between views). A candidate survives when the whole board projects inside the image with a
margin, it stays above the table, the TCP stays inside the workspace box, the arm's wrist is
not between the camera and the board, and the reachability callback (IK, joint margins,
singularity) accepts it. From the survivors, farthest-point sampling keeps the ``n`` most
different ones (rotation weighs most). ``hub_candidates`` gives the untilted, centred poses a
capture can start each move from (``calibration.reach``).

Frames: T_base_camera is the camera's (rough) pose in the arm base frame, T_tcp_board the
board's (nominal) mount; both only aim the poses, neither needs to be exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from calibration.board import BoardSpec
from drivers.camera import Intrinsics
from drivers.poses import Pose, invert, make_pose, rotation_angle, rotvec_to_matrix

Reachable = Callable[[Pose], bool]  # T_base_tcp -> can the arm go there


class PoseGenerationError(RuntimeError):
    """Too few poses pass the checks; the message says which check removed most."""


@dataclass(frozen=True)
class PoseGenConfig:
    """``distance`` [m] range of the board centre from the camera (None: the board's diagonal
    spans ``fill`` of the image diagonal); ``tilt_deg`` the largest tilt of the board away from
    facing the camera, per axis; ``spin_deg`` the largest spin about its normal; ``margin_px``
    kept between the board and the image border; ``center_region`` the share of the image the
    board centre is drawn from; ``min_height`` [m] of every board corner above the base plane;
    the TCP stays in [``workspace_min``, ``workspace_max``] [m] (base frame; the control loop's
    default box); ``candidates`` drawn per requested pose."""

    distance: tuple[float, float] | None = None
    fill: tuple[float, float] = (0.3, 0.55)
    tilt_deg: float = 40.0
    spin_deg: float = 90.0
    margin_px: float = 15.0
    center_region: float = 0.6
    min_height: float = 0.06
    workspace_min: tuple[float, float, float] = (0.16, -0.44, 0.02)
    workspace_max: tuple[float, float, float] = (0.74, 0.44, 0.59)
    candidates: int = 60
    wrist_length: float = 0.25  # m behind the TCP along -z_tool checked for occlusion


def generate_poses(n: int, T_base_camera: Pose, intrinsics: Intrinsics, board: BoardSpec, T_tcp_board: Pose, *,
                   reachable: Reachable | None = None, seed: int = 0, config: PoseGenConfig | None = None) -> list[Pose]:
    """``n`` T_base_tcp poses (see the module docstring), the most different first."""
    if n < 1:
        raise ValueError(f"need at least one pose, got {n}")
    cfg = config or PoseGenConfig()
    rng = np.random.default_rng(seed)
    d_min, d_max = cfg.distance or _distance_range(board, intrinsics, cfg.fill)
    T_board_tcp = invert(T_tcp_board)
    rejected = {"image": 0, "height": 0, "workspace": 0, "occlusion": 0, "reach": 0}
    kept: list[Pose] = []
    for _ in range(cfg.candidates * n):
        T_cam_board = _candidate(rng, intrinsics, board, d_min, d_max, cfg)
        reason = _check(T_cam_board, T_base_camera, T_board_tcp, intrinsics, board, cfg)
        T_base_tcp = T_base_camera @ T_cam_board @ T_board_tcp
        if reason is None and reachable is not None and not reachable(T_base_tcp):
            reason = "reach"
        if reason is not None:
            rejected[reason] += 1
            continue
        kept.append(T_base_tcp)
        if len(kept) >= 8 * n:
            break
    if len(kept) < n:
        worst = max(rejected, key=rejected.__getitem__)
        raise PoseGenerationError(
            f"only {len(kept)} of {n} board poses fit (rejected: {', '.join(f'{k} {v}' for k, v in rejected.items())}); "
            f"most failed the {worst} check: " + _ADVICE[worst])
    return _farthest_points(kept, n)


def hub_candidates(T_base_camera: Pose, intrinsics: Intrinsics, board: BoardSpec, T_tcp_board: Pose,
                   config: PoseGenConfig | None = None) -> list[Pose]:
    """T_base_tcp poses with the board centred in the image at the middle distance, facing the
    camera untilted, spun about its normal by 0, +-30, ... 180 deg (smallest spin first); only
    those that pass the image, height, workspace and occlusion checks."""
    cfg = config or PoseGenConfig()
    d_min, d_max = cfg.distance or _distance_range(board, intrinsics, cfg.fill)
    T_board_tcp = invert(T_tcp_board)
    out = []
    for spin in sorted(range(-150, 181, 30), key=abs):
        R = rotvec_to_matrix([0.0, 0.0, np.radians(spin)])
        center = np.array([0.0, 0.0, (d_min + d_max) / 2])
        T_cam_board = make_pose(R, center - R @ board.center)
        if _check(T_cam_board, T_base_camera, T_board_tcp, intrinsics, board, cfg) is None:
            out.append(T_base_camera @ T_cam_board @ T_board_tcp)
    return out


_ADVICE = {
    "image": "the board does not fit in the image at these distances; check the camera's rough extrinsics",
    "height": "the board would go below the table; the camera may look too low",
    "workspace": "the TCP would leave the workspace box; the camera's view may be outside the arm's workspace",
    "occlusion": "the wrist would hide the board; try another board mount",
    "reach": "the arm cannot reach these poses; move the camera closer to the arm or use a larger distance range",
}


def _distance_range(board: BoardSpec, intrinsics: Intrinsics, fill: tuple[float, float]) -> tuple[float, float]:
    """Distances [m] at which the board's diagonal spans ``fill`` of the image diagonal."""
    diag_m = float(np.hypot(*board.size))
    diag_px = float(np.hypot(intrinsics.width, intrinsics.height))
    f = 0.5 * (intrinsics.fx + intrinsics.fy)
    return f * diag_m / (fill[1] * diag_px), f * diag_m / (fill[0] * diag_px)


def _candidate(rng: np.random.Generator, k: Intrinsics, board: BoardSpec, d_min: float, d_max: float,
               cfg: PoseGenConfig) -> Pose:
    """A random T_camera_board with the printed face towards the camera."""
    half = cfg.center_region / 2
    u = k.cx + rng.uniform(-half, half) * k.width
    v = k.cy + rng.uniform(-half, half) * k.height
    ray = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
    ray /= np.linalg.norm(ray)
    center = ray * rng.uniform(d_min, d_max)
    # Facing: board z (into the board) along the ray, so the face (-z) looks at the camera;
    # board x along the camera's x as far as possible.
    x = np.array([1.0, 0.0, 0.0]) - ray[0] * ray
    x /= np.linalg.norm(x)
    R_face = np.column_stack([x, np.cross(ray, x), ray])
    tilt = np.radians(rng.uniform(-cfg.tilt_deg, cfg.tilt_deg, 2))
    spin = np.radians(rng.uniform(-cfg.spin_deg, cfg.spin_deg))
    R = R_face @ rotvec_to_matrix([tilt[0], 0.0, 0.0]) @ rotvec_to_matrix([0.0, tilt[1], 0.0]) @ rotvec_to_matrix([0.0, 0.0, spin])
    return make_pose(R, center - R @ board.center)


def _check(T_cam_board: Pose, T_base_camera: Pose, T_board_tcp: Pose, k: Intrinsics, board: BoardSpec,
           cfg: PoseGenConfig) -> str | None:
    """The name of the first failed check, or None."""
    outline = _transform(T_cam_board, board.outline())
    uv = _pixels(outline, k)
    m = cfg.margin_px
    if np.any(outline[:, 2] <= 0) or np.any(uv < m) or np.any(uv[:, 0] > k.width - 1 - m) or np.any(uv[:, 1] > k.height - 1 - m):
        return "image"
    T_base_board = T_base_camera @ T_cam_board
    if np.any(_transform(T_base_board, board.outline())[:, 2] < cfg.min_height):
        return "height"
    tcp = (T_base_board @ T_board_tcp)[:3, 3]
    if np.any(tcp < cfg.workspace_min) or np.any(tcp > cfg.workspace_max):
        return "workspace"
    if _wrist_hides_board(T_cam_board @ T_board_tcp, uv, outline, cfg.wrist_length, k):
        return "occlusion"
    return None


def _wrist_hides_board(T_cam_tcp: Pose, board_uv: NDArray[np.float64], board_cam: NDArray[np.float64],
                       wrist_length: float, k: Intrinsics) -> bool:
    """Whether points on the tool axis behind the TCP (gripper, flange, wrist) project inside
    the board's outline while nearer to the camera than the board."""
    axis = np.array([[0.0, 0.0, -s, 1.0] for s in np.linspace(0.0, wrist_length, 11)])
    pts = (T_cam_tcp @ axis.T).T[:, :3]
    if np.any(pts[:, 2] <= 0):
        return True
    uv = _pixels(pts, k)
    nearest_board = float(board_cam[:, 2].min())
    for (u, v), z in zip(uv, pts[:, 2]):
        if z < nearest_board and _inside(board_uv, u, v):
            return True
    return False


def _inside(poly: NDArray[np.float64], u: float, v: float) -> bool:
    """Point in convex quadrilateral (any winding)."""
    signs = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        signs.append((b[0] - a[0]) * (v - a[1]) - (b[1] - a[1]) * (u - a[0]))
    return all(s > 0 for s in signs) or all(s < 0 for s in signs)


def _transform(T: Pose, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    return (T[:3, :3] @ pts.T).T + T[:3, 3]


def _pixels(pts: NDArray[np.float64], k: Intrinsics) -> NDArray[np.float64]:
    return np.column_stack([k.fx * pts[:, 0] / pts[:, 2] + k.cx, k.fy * pts[:, 1] / pts[:, 2] + k.cy])


def _pose_distance(a: Pose, b: Pose) -> float:
    """Rotation [rad] plus translation [m] / 0.3 m: a 17 deg turn weighs like a 10 cm shift."""
    return rotation_angle(a[:3, :3], b[:3, :3]) + float(np.linalg.norm(a[:3, 3] - b[:3, 3])) / 0.3


def _farthest_points(poses: list[Pose], n: int) -> list[Pose]:
    """Greedy max-min selection, starting from the pose nearest the candidates' mean position."""
    mean = np.mean([p[:3, 3] for p in poses], axis=0)
    first = int(np.argmin([np.linalg.norm(p[:3, 3] - mean) for p in poses]))
    chosen = [first]
    nearest = np.array([_pose_distance(poses[first], p) for p in poses])
    while len(chosen) < n:
        i = int(np.argmax(nearest))
        chosen.append(i)
        nearest = np.minimum(nearest, [_pose_distance(poses[i], p) for p in poses])
    return [poses[i] for i in chosen]
