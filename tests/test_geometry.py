"""rovid.geometry on the sim cell: lifted pixels land on the true objects, projection inverts
lifting, holes raise DepthMissing, and distortion is removed exactly."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Iterator

import cv2
import numpy as np
import pytest

from drivers import Cell, Frame, Intrinsics
from drivers.poses import invert, look_at, make_pose, rpy_to_matrix
from rovid.backends import build_cell, resolve_config
from rovid.geometry import CameraView, DepthMissing, OutsideImage
from sim_backends.scene import OBJECTS
from sim_backends.world import world_of

SPECS = {s.name: s for s in OBJECTS}
ARM = "xarm6"


@pytest.fixture(scope="module")
def cell() -> Iterator[Cell]:
    c = build_cell(resolve_config("sim", None))
    c.connect()
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def views(cell: Cell) -> dict[str, CameraView]:
    return {name: CameraView.capture(cell, name, ARM) for name in cell.cameras}


def _top_centres(cell: Cell) -> dict[str, np.ndarray]:
    """True top-centre points [m] of the named objects, in the arm's base frame."""
    T_base_world = invert(cell.arms[ARM].T_world_base)
    out = {}
    for name, T in world_of(cell).object_poses().items():
        if name in SPECS:
            spec = SPECS[name]
            top = spec.size[2] if spec.shape == "box" else spec.size[1] / 2
            out[name] = (T_base_world @ T @ np.array([0.0, 0.0, top, 1.0]))[:3]
    return out


def _true_pixel(cell: Cell, camera: str, p_base: np.ndarray) -> tuple[float, float]:
    """Pixel of a base-frame point from the sim's true camera pose (not through CameraView)."""
    cam = cell.cameras[camera]
    p_cam = invert(cam.T_world_camera) @ cell.arms[ARM].T_world_base @ np.append(p_base, 1.0)
    intr = cam.intrinsics
    return intr.fx * p_cam[0] / p_cam[2] + intr.cx, intr.fy * p_cam[1] / p_cam[2] + intr.cy


@pytest.mark.parametrize("camera, tolerance", [("top", 0.005), ("side", 0.01)])
def test_lifted_top_centre_pixels_land_on_the_true_objects(cell: Cell, views: dict[str, CameraView],
                                                           camera: str, tolerance: float) -> None:
    world, view = world_of(cell), views[camera]
    seg = cell.cameras[camera].true_segmentation
    errors = {}
    for name, p_true in _top_centres(cell).items():
        u, v = _true_pixel(cell, camera, p_true)
        if seg[int(round(v)), int(round(u))] != world.scene.objects[name]:
            continue  # occluded in this view
        errors[name] = float(np.linalg.norm(view.lift(u, v) - p_true))
    assert len(errors) >= 3, f"too few objects visible from {camera}: {errors}"
    assert max(errors.values()) < tolerance, errors


def test_project_inverts_lift_and_matches_the_true_camera(cell: Cell, views: dict[str, CameraView]) -> None:
    for camera, view in views.items():
        rng = np.random.default_rng(1)
        uv = np.column_stack([rng.uniform(5, 634, 200), rng.uniform(5, 474, 200)])
        valid = np.array([view.depth[int(round(v)), int(round(u))] > 0 for u, v in uv])
        back = []
        for u, v in uv[valid]:
            p = view.lift(u, v)
            back.append(view.project(p))
            assert np.allclose(_true_pixel(cell, camera, p), back[-1], atol=1e-6)
        err = np.linalg.norm(np.array(back) - uv[valid], axis=1)
        assert err.max() < 0.1, f"{camera}: round trip off by {err.max():.3f} px"
        np.testing.assert_allclose(view.project_many(view.lift_many(uv[valid], np.ones(valid.sum()))), uv[valid], atol=1e-6)


def test_a_depth_hole_raises_depth_missing_and_a_small_one_is_bridged(views: dict[str, CameraView]) -> None:
    view = views["top"]
    depth = view.depth.copy()
    depth[200:241, 300:341] = 0.0  # a 41 x 41 px hole centred on (320, 220)
    holed = CameraView(replace(view.frame, depth=depth), view.intrinsics, view.T_base_camera, camera="top")
    with pytest.raises(DepthMissing, match=r"pixel \(320\.0, 220\.0\).*15x15 px window"):
        holed.depth_at(320, 220)
    with pytest.raises(DepthMissing):
        holed.lift(320.4, 219.6)
    # 5 px inside the hole's edge: the 5x5 window is empty, the grown one finds the table.
    z = holed.depth_at(305, 220)
    assert z == pytest.approx(float(np.median(view.depth[215:226, 296:301])), abs=0.01)
    with pytest.raises(OutsideImage):
        view.depth_at(640, 10)


def test_point_cloud_of_an_object_mask_stays_inside_the_object(cell: Cell, views: dict[str, CameraView]) -> None:
    world, view = world_of(cell), views["top"]
    seg = cell.cameras["top"].true_segmentation
    T_base_world = invert(cell.arms[ARM].T_world_base)
    checked = 0
    for name, body in world.scene.objects.items():
        spec = SPECS.get(name)
        mask = seg == body
        if spec is None or spec.shape != "box" or mask.sum() < 200:
            continue
        cloud = view.point_cloud(mask)
        assert len(cloud) == np.count_nonzero(mask & (view.depth > 0))
        local = (cloud - (T_base_world @ world.object_poses()[name])[:3, 3]) @ (T_base_world @ world.object_poses()[name])[:3, :3]
        # Within the box plus depth noise (sigma ~4 mm at 1 m) on every axis.
        outside = np.any(np.abs(local) > np.array(spec.size) + 0.015, axis=1)
        assert outside.mean() < 0.01, f"{name}: {outside.mean():.1%} of its points outside the box"
        checked += 1
    assert checked >= 2
    whole = view.point_cloud()
    roi = view.point_cloud((slice(100, 200), slice(200, 300)))
    assert len(whole) == np.count_nonzero(view.depth > 0) and len(roi) <= 100 * 100


def test_capture_pairs_the_frame_with_the_cells_extrinsics(cell: Cell, views: dict[str, CameraView]) -> None:
    np.testing.assert_allclose(views["side"].T_base_camera, cell.T_base_camera("side", ARM))
    assert views["side"].frame.depth.shape == (480, 640)
    with pytest.raises(KeyError, match="no camera 'front'"):
        CameraView.capture(cell, "front", ARM)


def test_lifting_one_pixel_takes_well_under_a_millisecond(views: dict[str, CameraView]) -> None:
    view = views["top"]
    n = 500
    start = time.perf_counter()
    for k in range(n):
        view.lift(100.0 + k % 400, 200.0)
    assert (time.perf_counter() - start) / n < 0.5e-3


# -- distortion, on a synthetic frame --------------------------------------------------------
def _synthetic_view(model: str, coeffs: tuple[float, ...]) -> tuple[CameraView, np.ndarray, np.ndarray]:
    """A view of a tilted plane with strong distortion; returns the view, some true camera-frame
    points on the plane and their pixels (distorted with cv2.projectPoints for brown_conrady)."""
    intr = Intrinsics(640, 480, 600.0, 605.0, 322.0, 236.0, model=model, coeffs=coeffs)
    T_base_camera = make_pose(rpy_to_matrix([2.6, 0.1, 0.4]), [0.4, -0.1, 0.9])
    view = CameraView(Frame(0.0, 0, np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32)),
                      intr, T_base_camera, camera="synthetic")
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(-0.45, 0.45, 300), rng.uniform(-0.35, 0.35, 300)])
    z = 0.8 + 0.3 * xy[:, 0]
    pts = np.column_stack([xy * z[:, None], z])
    uv = view.project_many(pts @ T_base_camera[:3, :3].T + T_base_camera[:3, 3])
    inside = (uv[:, 0] > 2) & (uv[:, 0] < 637) & (uv[:, 1] > 2) & (uv[:, 1] < 477)
    pts, uv = pts[inside], uv[inside]
    # Write each point's depth at its pixel so lift() reads it back.
    depth = view.depth.copy()
    ui, vi = np.round(uv).astype(int).T
    depth[vi, ui] = pts[:, 2]
    return CameraView(replace(view.frame, depth=depth), intr, T_base_camera, camera="synthetic"), pts, uv


def test_brown_conrady_matches_opencv_and_round_trips() -> None:
    coeffs = (-0.28, 0.09, 0.0012, -0.0009, -0.012)
    view, pts_cam, uv = _synthetic_view("brown_conrady", coeffs)
    K = view.intrinsics.K
    ref, _ = cv2.projectPoints(pts_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.array(coeffs))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    assert len(uv) > 150
    # The distortion is strong: ignoring it would put points centimetres off.
    pinhole = replace(view.intrinsics, model="none")
    plain = CameraView(view.frame, pinhole, view.T_base_camera)
    worst_plain, worst = 0.0, 0.0
    for (u, v), p_cam in zip(uv, pts_cam):
        p_true = view.T_base_camera[:3, :3] @ p_cam + view.T_base_camera[:3, 3]
        z = float(p_cam[2])
        worst = max(worst, float(np.linalg.norm(view.lift(u, v, depth=z) - p_true)))
        worst_plain = max(worst_plain, float(np.linalg.norm(plain.lift(u, v, depth=z) - p_true)))
        assert np.hypot(*np.subtract(view.project(view.lift(u, v, depth=z)), (u, v))) < 0.1
    assert worst < 1e-5
    assert worst_plain > 0.02
    # lift() reading the frame's depth (the window's one valid pixel) gives the same point.
    (u, v), depth = uv[0], np.zeros((480, 640), np.float32)
    depth[int(round(v)), int(round(u))] = pts_cam[0, 2]
    one = CameraView(replace(view.frame, depth=depth), view.intrinsics, view.T_base_camera)
    p_true = view.T_base_camera[:3, :3] @ pts_cam[0] + view.T_base_camera[:3, 3]
    np.testing.assert_allclose(one.lift(u, v), p_true, atol=1e-5)  # float32 depth: ~1e-7 m


def test_inverse_brown_conrady_round_trips() -> None:
    coeffs = (0.12, -0.05, 0.001, 0.0008, 0.01)
    view, pts_cam, uv = _synthetic_view("inverse_brown_conrady", coeffs)
    for (u, v), p_cam in zip(uv[:80], pts_cam[:80]):
        p = view.lift(u, v, depth=float(p_cam[2]))
        np.testing.assert_allclose(p, view.T_base_camera[:3, :3] @ p_cam + view.T_base_camera[:3, 3], atol=1e-5)
        assert np.hypot(*np.subtract(view.project(p), (u, v))) < 0.1


def test_bad_inputs_are_refused_with_a_reason() -> None:
    frame = Frame(0.0, 0, np.zeros((48, 64, 3), np.uint8), np.ones((48, 64), np.float32))
    intr = Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    with pytest.raises(ValueError, match="fisheye"):
        CameraView(frame, replace(intr, model="fisheye"), np.eye(4))
    with pytest.raises(ValueError, match="intrinsics are for 640x480"):
        CameraView(frame, replace(intr, width=640, height=480), np.eye(4))
    view = CameraView(frame, intr, look_at([0, 0, 1], [0, 0, 0], [1, 0, 0]))
    with pytest.raises(OutsideImage, match="behind the camera"):
        view.project([0.0, 0.0, 2.0])
    with pytest.raises(DepthMissing, match="not a positive distance"):
        view.lift(10, 10, depth=-1.0)
