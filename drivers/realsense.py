"""Intel RealSense D435 (colour + depth aligned to colour) on pyrealsense2.

Each camera is opened by serial. ``query_devices()`` is checked first, because
``pipeline.start`` waits about 15 s before failing when the camera is absent. The pipeline
streams colour (rgb8) and depth (z16) at the configured size and rate (640x480 at 30 fps by
default); optional depth filters run in librealsense's recommended order (decimation ->
disparity -> spatial -> temporal -> depth -> hole filling), then ``rs.align(rs.stream.color)``
maps depth onto the colour image and the depth scale turns it into float32 metres (0 = no depth).
Intrinsics are the colour stream profile's (model and 5 coefficients).

``read(timeout)`` returns a frame newer than any returned before: the colour frame number is
tracked, an incomplete or repeated frameset is skipped, and ``FrameTimeout`` is raised when no
new frame arrives in time. A camera that disappeared (USB unplugged, reset) is reopened with
bounded retries; ``ConnectionLost`` if it does not come back.

Hardware sync of a pair: ``sync = "master"`` on one camera and ``"slave"`` on the other set the
depth sensor's ``inter_cam_sync_mode`` (1 / 2) before streaming; wire pin 5 (sync) and pin 9
(ground) of the two sync connectors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from drivers.camera import Camera, Frame, Intrinsics
from drivers.cell import CellContext
from drivers.clock import Clock, WallClock
from drivers.config import DeviceSpec, build_device_config
from drivers.errors import ConfigError, ConnectionLost, DriverError, FrameTimeout
from drivers.reconnect import RetryPolicy, connect_with_retries
from drivers.registry import require_sdk

log = logging.getLogger(__name__)

SYNC_MODES = {"default": 0, "master": 1, "slave": 2}
FILTER_ORDER = ("decimation", "spatial", "temporal", "hole_filling")
D435_MODES = {(640, 480), (848, 480), (1280, 720), (640, 360), (424, 240)}
D435_FPS = (6, 15, 30, 60)
DISTORTION_MODELS = {"none": "none", "brown_conrady": "brown_conrady", "inverse_brown_conrady": "inverse_brown_conrady",
                     "modified_brown_conrady": "brown_conrady"}


@dataclass(frozen=True)
class RealSenseConfig:
    """``[cameras.<name>]`` of ``type = "realsense"``.

    ``serial`` as printed on the camera (or ``rs-enumerate-devices``); ``width`` x ``height`` at
    ``fps`` for both streams; ``sync`` "default", "master" or "slave"; ``filters`` any of
    "decimation", "spatial", "temporal", "hole_filling" (always run in that order), with
    ``decimation_magnitude`` 2..8 and ``hole_filling_mode`` 0 (fill from left), 1 (farthest),
    2 (nearest).
    """

    serial: str
    width: int = 640
    height: int = 480
    fps: int = 30
    sync: str = "default"
    filters: tuple[str, ...] = ()
    decimation_magnitude: int = 2
    hole_filling_mode: int = 1
    connect_attempts: int = 3
    retry_delay: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.serial, str) or not self.serial.strip():
            raise ConfigError(f"serial: {self.serial!r} must be the camera's serial number as a string, e.g. \"038522062547\"")
        if (self.width, self.height) not in D435_MODES:
            raise ConfigError(f"width/height: {self.width}x{self.height} is not a D435 colour+depth mode {sorted(D435_MODES)}")
        if self.fps not in D435_FPS:
            raise ConfigError(f"fps: {self.fps} must be one of {D435_FPS}")
        if self.sync not in SYNC_MODES:
            raise ConfigError(f"sync: {self.sync!r} must be one of {sorted(SYNC_MODES)}")
        unknown = set(self.filters) - set(FILTER_ORDER)
        if unknown or len(set(self.filters)) != len(self.filters):
            raise ConfigError(f"filters: {list(self.filters)} must be distinct names from {list(FILTER_ORDER)}")
        if not 2 <= self.decimation_magnitude <= 8:
            raise ConfigError(f"decimation_magnitude: {self.decimation_magnitude} must be in 2..8")
        if self.hole_filling_mode not in (0, 1, 2):
            raise ConfigError(f"hole_filling_mode: {self.hole_filling_mode} must be 0, 1 or 2")
        RetryPolicy(self.connect_attempts, self.retry_delay)


class FrameStream(Protocol):
    """What the driver needs from an open RealSense stream (a started pipeline, or a test's
    software device behind a syncer)."""

    depth_scale: float  # metres per z16 unit
    color_profile: Any  # rs.video_stream_profile of the colour stream

    def try_wait_for_frames(self, timeout_ms: int) -> tuple[bool, Any]: ...

    def device_present(self) -> bool: ...

    def stop(self) -> None: ...


class PipelineStream:
    """A started ``rs.pipeline`` on one camera, opened by serial."""

    def __init__(self, rs: Any, config: RealSenseConfig, context: Any | None = None):
        self._rs = rs
        self._ctx = context if context is not None else rs.context()
        self.serial = config.serial
        device = self._find_device()
        depth_sensor = device.first_depth_sensor()
        mode = SYNC_MODES[config.sync]
        if depth_sensor.supports(rs.option.inter_cam_sync_mode):
            depth_sensor.set_option(rs.option.inter_cam_sync_mode, float(mode))
        elif mode:
            raise ConfigError(f"camera {config.serial}: sync = {config.sync!r}, but this device has no inter_cam_sync_mode option")
        self.depth_scale = float(depth_sensor.get_depth_scale())
        rs_config = rs.config()
        rs_config.enable_device(config.serial)
        rs_config.enable_stream(rs.stream.color, config.width, config.height, rs.format.rgb8, config.fps)
        rs_config.enable_stream(rs.stream.depth, config.width, config.height, rs.format.z16, config.fps)
        self._pipeline = rs.pipeline(self._ctx)
        profile = self._pipeline.start(rs_config)
        self.color_profile = profile.get_stream(rs.stream.color).as_video_stream_profile()

    def _find_device(self) -> Any:
        devices = list(self._ctx.query_devices())
        serials = [d.get_info(self._rs.camera_info.serial_number) for d in devices]
        if self.serial not in serials:
            raise ConnectionLost(f"no RealSense with serial {self.serial} is connected (found: {serials or 'none'})")
        return devices[serials.index(self.serial)]

    def try_wait_for_frames(self, timeout_ms: int) -> tuple[bool, Any]:
        return self._pipeline.try_wait_for_frames(timeout_ms)

    def device_present(self) -> bool:
        return self.serial in [d.get_info(self._rs.camera_info.serial_number) for d in self._ctx.query_devices()]

    def stop(self) -> None:
        self._pipeline.stop()


def open_pipeline(rs: Any, config: RealSenseConfig) -> FrameStream:
    return PipelineStream(rs, config)


def _load_rs() -> Any:
    return require_sdk("pyrealsense2", package="pyrealsense2", extra="hardware", backend="realsense")


class RealSenseCamera(Camera):
    """One D435. See the module docstring."""

    def __init__(self, name: str, config: RealSenseConfig, *, clock: Clock | None = None,
                 stream_factory: Callable[[Any, RealSenseConfig], FrameStream] = open_pipeline,
                 rs_loader: Callable[[], Any] = _load_rs):
        super().__init__(name, config.serial)
        self.config = config
        self._clock = clock or WallClock()
        self._stream_factory = stream_factory
        self._rs_loader = rs_loader
        self._retry = RetryPolicy(config.connect_attempts, config.retry_delay)
        self._rs: Any = None
        self._stream: FrameStream | None = None
        self._filters: list[Any] = []
        self._align: Any = None
        self._intrinsics: Intrinsics | None = None
        self._last_device_frame = -1
        self._frame_number = 0

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: CellContext) -> "RealSenseCamera":
        return cls(spec.name, build_device_config(RealSenseConfig, spec, context.config.source), clock=context.clock)

    @property
    def _what(self) -> str:
        return f"camera {self.name} (RealSense {self.serial})"

    @property
    def intrinsics(self) -> Intrinsics:
        if self._intrinsics is None:
            raise DriverError(f"{self._what}: intrinsics come from the stream profile; connect() first")
        return self._intrinsics

    # -- lifecycle -----------------------------------------------------------------------
    def _connect(self) -> None:
        self._rs = self._rs_loader()
        self._open()
        self._frame_number = 0

    def _open(self) -> None:
        rs = self._rs
        self._stream = connect_with_retries(
            lambda: self._stream_factory(rs, self.config), what=self._what, policy=self._retry,
            clock=self._clock,
            hint="check the USB3 cable and port (rs-enumerate-devices lists the camera), and that "
                 f"[cameras.{self.name}] serial matches the label",
        )
        self._align = rs.align(rs.stream.color)
        self._filters = self._make_filters(rs)
        self._intrinsics = self._read_intrinsics(self._stream.color_profile)
        self._last_device_frame = -1

    def _make_filters(self, rs: Any) -> list[Any]:
        chosen, c = set(self.config.filters), self.config
        out: list[Any] = []
        if "decimation" in chosen:
            out.append(rs.decimation_filter(float(c.decimation_magnitude)))
        if chosen & {"spatial", "temporal"}:  # these two work best on disparity
            out.append(rs.disparity_transform(True))
            if "spatial" in chosen:
                out.append(rs.spatial_filter())
            if "temporal" in chosen:
                out.append(rs.temporal_filter())
            out.append(rs.disparity_transform(False))
        if "hole_filling" in chosen:
            out.append(rs.hole_filling_filter(c.hole_filling_mode))
        return out

    def _read_intrinsics(self, profile: Any) -> Intrinsics:
        k = profile.get_intrinsics()
        model = str(k.model).rsplit(".", 1)[-1]
        if model not in DISTORTION_MODELS:
            raise DriverError(f"{self._what}: colour distortion model {model!r} is not one rovid handles "
                              f"({sorted(DISTORTION_MODELS)})")
        if model == "modified_brown_conrady":
            log.warning("%s: modified Brown-Conrady distortion reported as brown_conrady", self._what)
        return Intrinsics(
            width=int(k.width), height=int(k.height), fx=float(k.fx), fy=float(k.fy), cx=float(k.ppx), cy=float(k.ppy),
            model=DISTORTION_MODELS.get(model, "brown_conrady"), coeffs=tuple(float(v) for v in list(k.coeffs)[:5]),
        )

    def _close(self) -> None:
        stream, self._stream = self._stream, None
        if stream is not None:
            stream.stop()

    # -- frames --------------------------------------------------------------------------
    def _read(self, timeout: float) -> Frame:
        t_end = self._clock.now() + timeout
        while True:
            remaining = t_end - self._clock.now()
            if remaining <= 0:
                raise FrameTimeout(f"{self._what}: no new frame within {timeout:.2f} s; the stream stalled "
                                   "(USB bandwidth? another process using the camera?)")
            if self._stream is None:
                self._reopen()
                continue
            ok, frameset = self._stream.try_wait_for_frames(max(1, int(remaining * 1000)))
            if not ok:
                if not self._stream.device_present():
                    self._reopen()
                continue
            frame = self._frame_from(frameset)
            if frame is not None:
                return frame

    def _frame_from(self, frameset: Any) -> Frame | None:
        """A new Frame, or None for an incomplete or already returned frameset."""
        color, depth = frameset.get_color_frame(), frameset.get_depth_frame()
        if not color or not depth:
            return None  # the syncer's first sets can hold one stream only
        number = int(color.get_frame_number())
        if number <= self._last_device_frame:
            log.debug("%s: colour frame %d already returned; waiting for a newer one", self._what, number)
            return None
        for f in self._filters:
            frameset = f.process(frameset)
        aligned = self._align.process(frameset.as_frameset())
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color or not depth:
            return None
        rgb = np.asanyarray(color.get_data()).copy()
        z = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._stream.depth_scale)
        self._last_device_frame = number
        frame = Frame(timestamp=self._clock.now(), frame_number=self._frame_number, rgb=rgb, depth=z)
        self._frame_number += 1
        return frame

    def _reopen(self) -> None:
        log.warning("%s: device lost; reopening (%d tries)", self._what, self._retry.attempts)
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                stream.stop()
            except Exception as e:  # a pipeline whose device vanished may refuse to stop
                log.warning("%s: stopping the lost stream failed: %s", self._what, e)
        self._open()
