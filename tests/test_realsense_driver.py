"""``drivers.realsense.RealSenseCamera`` with synthetic frames through a real
``pyrealsense2.software_device``, syncer, filters and ``rs.align`` (see ``sdk_doubles.realsense``
for why the pipeline itself cannot be driven without a camera), and the lab cell's doctor run."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers import ConfigError, ConnectionLost, FrameTimeout, MissingDependency
from drivers.clock import WallClock
from drivers.realsense import RealSenseCamera, RealSenseConfig, open_pipeline

ROOT = Path(__file__).resolve().parents[1]
SERIAL = "123456789012"


@pytest.fixture
def rs() -> Any:
    # ImportError, not only ModuleNotFoundError: without libusb the wheel is there but fails to load
    return pytest.importorskip("pyrealsense2", reason="pyrealsense2 not installed or not loadable (pip install "
                               "'rovid[hardware]'; apt install libusb-1.0-0)", exc_type=ImportError)


@pytest.fixture
def d435(rs: Any) -> Any:
    from sdk_doubles.realsense import SoftwareD435

    return SoftwareD435(rs, SERIAL)


def make_camera(d435: Any, **overrides: Any) -> RealSenseCamera:
    config = RealSenseConfig(**{"serial": SERIAL, "retry_delay": 0.0, **overrides})
    return RealSenseCamera("top", config, clock=WallClock(), stream_factory=d435.stream_factory, rs_loader=lambda: d435.rs)


def read_after_push(cam: RealSenseCamera, d435: Any, depth: np.ndarray, rgb: np.ndarray, pushes: int = 2) -> Any:
    """The syncer's first set after start may hold one stream only, so push a couple."""
    for _ in range(pushes):
        d435.push(depth, rgb)
    return cam.read(timeout=1.0)


def test_intrinsics_come_from_the_colour_stream_profile(d435: Any) -> None:
    cam = make_camera(d435)
    cam.connect()
    k = cam.intrinsics
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (640, 480, 615.0, 615.0, 319.5, 239.5)
    assert k.model == "inverse_brown_conrady"
    np.testing.assert_allclose(k.coeffs, [0.01, -0.02, 0.0, 0.0, 0.003], atol=1e-7)
    cam.close()


def test_frames_are_rgb_and_aligned_metric_depth(d435: Any) -> None:
    from sdk_doubles.realsense import scene

    cam = make_camera(d435)
    cam.connect()
    depth, rgb = scene(0.8)
    frame = read_after_push(cam, d435, depth, rgb)
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    np.testing.assert_array_equal(frame.rgb, rgb)
    assert frame.depth.shape == (480, 640) and frame.depth.dtype == np.float32
    valid = frame.depth[frame.depth > 0]
    assert np.median(valid) == pytest.approx(0.8, abs=1e-3)  # metres, depth scale applied
    assert frame.depth[235:245, 315:325].max() == 0.0, "the hole stays 0 (invalid) after alignment"
    assert 0.95 < frame.depth_valid_ratio < 0.999
    cam.close()


def test_depth_scale_comes_from_the_sensor(rs: Any) -> None:
    from sdk_doubles.realsense import SoftwareD435, scene

    d435 = SoftwareD435(rs, SERIAL, depth_scale=0.0001)
    cam = make_camera(d435)
    cam.connect()
    depth, rgb = scene(0.8, depth_scale=0.0001)  # 8000 units of 0.1 mm
    assert np.median(read_after_push(cam, d435, depth, rgb).depth) == pytest.approx(0.8, abs=1e-4)
    cam.close()


def test_never_the_same_frame_twice_and_a_stall_times_out(d435: Any) -> None:
    from sdk_doubles.realsense import scene

    cam = make_camera(d435)
    cam.connect()
    depth, rgb = scene()
    first = read_after_push(cam, d435, depth, rgb)
    d435.push(depth, rgb)
    second = cam.read(timeout=1.0)
    assert second.frame_number == first.frame_number + 1
    d435.push(depth, rgb, frame_number=d435.frame_number - 1)  # the device repeats its last frame
    t0 = time.monotonic()
    with pytest.raises(FrameTimeout, match="no new frame within 0.20 s"):
        cam.read(timeout=0.2)
    assert time.monotonic() - t0 < 1.0
    cam.close()


def test_filters_run_and_keep_the_colour_resolution(d435: Any) -> None:
    from sdk_doubles.realsense import scene

    cam = make_camera(d435, filters=("hole_filling", "decimation", "spatial", "temporal"))
    cam.connect()
    depth, rgb = scene(0.8)
    frame = read_after_push(cam, d435, depth, rgb, pushes=3)
    assert frame.depth.shape == (480, 640)
    assert frame.depth_valid_ratio > 0.99, "hole filling filled the hole"
    assert np.median(frame.depth) == pytest.approx(0.8, abs=5e-3)
    cam.close()


def test_hardware_sync_mode_is_set_from_config(d435: Any, rs: Any) -> None:
    cam = make_camera(d435, sync="slave")
    cam.connect()
    assert d435.stream.depth_sensor.get_option(rs.option.inter_cam_sync_mode) == 2
    cam.close()


def test_a_lost_camera_is_reopened_or_reported(d435: Any) -> None:
    from sdk_doubles.realsense import scene

    cam = make_camera(d435)
    cam.connect()
    depth, rgb = scene()
    read_after_push(cam, d435, depth, rgb)
    d435.stream.present = False  # unplugged and plugged back in
    with pytest.raises(FrameTimeout):
        cam.read(timeout=0.2)
    assert d435.opened == 2
    frame = read_after_push(cam, d435, depth, rgb)
    assert frame.frame_number == 1
    d435.unplug()
    with pytest.raises(ConnectionLost, match="unreachable after 3 tries.*serial 123456789012"):
        cam.read(timeout=0.5)
    cam.close()


def test_no_camera_fails_fast_without_pipeline_start(rs: Any) -> None:
    t0 = time.monotonic()
    with pytest.raises(ConnectionLost, match="no RealSense with serial 000000000001 is connected"):
        open_pipeline(rs, RealSenseConfig(serial="000000000001"))
    assert time.monotonic() - t0 < 2.0, "query_devices() is checked before the 15 s pipeline.start"


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    cam = RealSenseCamera("top", RealSenseConfig(serial=SERIAL))
    with pytest.raises(MissingDependency, match=r"pyrealsense2.*rovid\[hardware\]"):
        cam.connect()


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="sync"):
        RealSenseConfig(serial=SERIAL, sync="leader")
    with pytest.raises(ConfigError, match="filters"):
        RealSenseConfig(serial=SERIAL, filters=("median",))
    with pytest.raises(ConfigError, match="fps"):
        RealSenseConfig(serial=SERIAL, fps=25)
    with pytest.raises(ConfigError, match="serial"):
        RealSenseConfig(serial=38522062547)  # type: ignore[arg-type]


def test_doctor_on_the_lab_cell_reports_every_device_unreachable() -> None:
    """Here there is no arm and no camera: exit 1, one clear line per device, no hang."""
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "rovid", "doctor", "--backend", "real", "--config",
                           str(ROOT / "configs" / "lab-cell.toml"), "--json"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    report = json.loads(proc.stdout)
    assert [a["name"] for a in report["arms"]] == ["xarm6", "ur5"]
    assert all(not a["connected"] and "placeholder" in a["error"] and "ip" in a["error"] for a in report["arms"])
    assert [c["name"] for c in report["cameras"]] == ["top", "side"]
    for cam in report["cameras"]:
        assert not cam["connected"] and ("serial" in cam["error"] or "rovid[hardware]" in cam["error"])
    assert "Traceback" not in proc.stderr
    assert time.monotonic() - t0 < 15.0
