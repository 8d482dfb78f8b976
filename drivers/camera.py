"""The ``Camera`` interface: an RGB-D camera whose depth is aligned to its colour image.

Pixel coordinates: x right, y down, origin at the top-left pixel's centre. The camera frame
follows OpenCV (x right, y down, z forward). Depth is metric (metres along z), 0 = invalid.
"""

from __future__ import annotations

import abc
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.errors import DriverError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the colour stream, in pixels.

    ``model`` names the distortion model (``"none"``, ``"brown_conrady"``,
    ``"inverse_brown_conrady"``) and ``coeffs`` its 5 coefficients (k1, k2, p1, p2, k3).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "none"
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> NDArray[np.float64]:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Frame:
    """One RGB-D frame.

    ``timestamp`` [s] on the cell's clock; ``frame_number`` counts from 0 per connection;
    ``rgb`` uint8 HxWx3; ``depth`` float32 HxW in metres, aligned to ``rgb``, 0 = invalid.
    """

    timestamp: float
    frame_number: int
    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]

    @property
    def depth_valid_ratio(self) -> float:
        """Share of pixels with a valid depth, 0..1."""
        return float(np.count_nonzero(self.depth > 0)) / self.depth.size


class Camera(abc.ABC):
    """An RGB-D camera. Constructing does no I/O; ``connect()`` opens the stream."""

    def __init__(self, name: str, serial: str):
        self.name = name
        self.serial = serial
        self._connected = False
        self._read_lock = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    @abc.abstractmethod
    def intrinsics(self) -> Intrinsics:
        """Intrinsics of the colour stream (depth is aligned to it)."""

    def connect(self) -> None:
        """Open and start the stream; raises ``ConnectionLost`` when the camera is absent."""
        if not self._connected:
            self._connect()
            self._connected = True

    def read(self, timeout: float = 1.0) -> Frame:
        """The next frame, newer than any returned before; ``FrameTimeout`` after ``timeout`` [s].
        Threads may share a camera: reads take turns."""
        if not self._connected:
            raise DriverError(f"camera {self.name}: read() before connect()")
        with self._read_lock:
            return self._read(timeout)

    def close(self) -> None:
        """Stop the stream; safe to call twice."""
        if self._connected:
            self._connected = False
            self._close()

    def __enter__(self) -> "Camera":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abc.abstractmethod
    def _connect(self) -> None:
        """Open the device."""

    @abc.abstractmethod
    def _read(self, timeout: float) -> Frame:
        """Wait for and return the next frame."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the device."""
