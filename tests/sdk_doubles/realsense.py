"""A D435 made of a real ``pyrealsense2.software_device``: synthetic z16 depth and rgb8 colour
frames go through librealsense's own syncer, filters and ``rs.align``.

On pyrealsense2 2.59 a software device added to a context is not listed by
``query_devices()`` and ``pipeline.start`` answers "No device connected", so a pipeline cannot
be driven without a camera. The double therefore opens the two software sensors into an
``rs.syncer`` (what the pipeline does inside) and hands that to the driver as its
``FrameStream``; everything after ``try_wait_for_frames`` is the driver's production path.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.errors import ConnectionLost

W, H = 640, 480
DEPTH_FX, COLOR_FX = 385.0, 615.0  # px, D435-like
BASELINE = 0.015  # m, depth -> colour extrinsic translation


def _intrinsics(rs: Any, fx: float, model: Any, coeffs: list[float]) -> Any:
    k = rs.intrinsics()
    k.width, k.height, k.fx, k.fy, k.ppx, k.ppy = W, H, fx, fx, W / 2 - 0.5, H / 2 - 0.5
    k.model, k.coeffs = model, coeffs
    return k


class SoftwareStream:
    """A started pair of software sensors behind an ``rs.syncer`` (the driver's FrameStream)."""

    def __init__(self, rs: Any, serial: str, depth_scale: float):
        self.rs = rs
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.serial_number, serial)
        self.device.register_info(rs.camera_info.name, "Intel RealSense D435 (software)")
        self.depth_sensor = self.device.add_sensor("Stereo Module")
        self.color_sensor = self.device.add_sensor("RGB Camera")
        depth = rs.video_stream()
        depth.type, depth.index, depth.uid, depth.width, depth.height = rs.stream.depth, 0, 0, W, H
        depth.fps, depth.bpp, depth.fmt = 30, 2, rs.format.z16
        depth.intrinsics = _intrinsics(rs, DEPTH_FX, rs.distortion.brown_conrady, [0.0] * 5)
        color = rs.video_stream()
        color.type, color.index, color.uid, color.width, color.height = rs.stream.color, 0, 1, W, H
        color.fps, color.bpp, color.fmt = 30, 3, rs.format.rgb8
        color.intrinsics = _intrinsics(rs, COLOR_FX, rs.distortion.inverse_brown_conrady, [0.01, -0.02, 0.0, 0.0, 0.003])
        self.depth_profile = self.depth_sensor.add_video_stream(depth)
        self.color_profile_raw = self.color_sensor.add_video_stream(color)
        self.depth_sensor.add_read_only_option(rs.option.depth_units, depth_scale)
        self.depth_sensor.add_option(rs.option.inter_cam_sync_mode, rs.option_range(0, 260, 1, 0), True)
        extrinsics = rs.extrinsics()
        extrinsics.rotation, extrinsics.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [BASELINE, 0.0, 0.0]
        self.depth_profile.register_extrinsics_to(self.color_profile_raw, extrinsics)
        self.device.create_matcher(rs.matchers.dlr_c)
        self.syncer = rs.syncer()
        self.depth_sensor.open(self.depth_profile)
        self.color_sensor.open(self.color_profile_raw)
        self.depth_sensor.start(self.syncer)
        self.color_sensor.start(self.syncer)
        self.depth_scale = float(self.depth_sensor.as_depth_sensor().get_depth_scale())
        self.color_profile = self.color_profile_raw.as_video_stream_profile()
        self.present = True
        self.stopped = False

    def try_wait_for_frames(self, timeout_ms: int) -> tuple[bool, Any]:
        return self.syncer.try_wait_for_frames(timeout_ms)

    def device_present(self) -> bool:
        return self.present

    def stop(self) -> None:
        if not self.stopped:
            self.stopped = True
            for sensor in (self.depth_sensor, self.color_sensor):
                sensor.stop()
                sensor.close()


class SoftwareD435:
    """A pluggable software D435: ``stream_factory`` for the driver, ``push`` to feed frames."""

    def __init__(self, rs: Any, serial: str = "123456789012", depth_scale: float = 0.001):
        self.rs, self.serial, self.depth_scale = rs, serial, depth_scale
        self.plugged = True
        self.opened = 0
        self.stream: SoftwareStream | None = None
        self.frame_number = 0
        self._keep: list[Any] = []  # librealsense reads the pixel buffers after on_video_frame returns

    def stream_factory(self, rs: Any, config: Any) -> SoftwareStream:
        if not self.plugged or config.serial != self.serial:
            raise ConnectionLost(f"no RealSense with serial {config.serial} is connected (found: "
                                 f"{[self.serial] if self.plugged else 'none'})")
        self.opened += 1
        self.stream = SoftwareStream(rs, self.serial, self.depth_scale)
        self.stream.depth_sensor.set_option(rs.option.inter_cam_sync_mode, {"default": 0, "master": 1, "slave": 2}[config.sync])
        return self.stream

    def push(self, depth_units: np.ndarray, rgb: np.ndarray, frame_number: int | None = None) -> None:
        """One depth (uint16 units) + colour (uint8 HxWx3) pair with the same frame number."""
        rs, s = self.rs, self.stream
        number = self.frame_number if frame_number is None else frame_number
        self.frame_number = max(self.frame_number, number + 1)
        for sensor, profile, pixels, bpp in ((s.depth_sensor, s.depth_profile, depth_units, 2),
                                             (s.color_sensor, s.color_profile_raw, rgb, 3)):
            pixels = np.ascontiguousarray(pixels)
            self._keep = (self._keep + [pixels])[-16:]
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride = pixels, bpp, W * bpp
            f.timestamp, f.domain, f.frame_number = number * 1000.0 / 30, rs.timestamp_domain.hardware_clock, number
            f.profile = profile.as_video_stream_profile()
            if sensor is s.depth_sensor:
                f.depth_units = self.depth_scale
            sensor.on_video_frame(f)

    def unplug(self) -> None:
        self.plugged = False
        if self.stream is not None:
            self.stream.present = False


def scene(distance_m: float = 0.8, depth_scale: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A flat wall at ``distance_m`` with a 40x40 px hole (no depth) in the middle, and a colour gradient."""
    depth = np.full((H, W), round(distance_m / depth_scale), dtype=np.uint16)
    depth[220:260, 300:340] = 0
    rgb = np.zeros((H, W, 3), dtype=np.uint8)
    rgb[..., 0] = (np.arange(W) % 256).astype(np.uint8)
    rgb[..., 1] = (np.arange(H) % 256).astype(np.uint8)[:, None]
    rgb[..., 2] = 77
    return depth, rgb
