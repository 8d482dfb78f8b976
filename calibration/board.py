"""The ChArUco calibration board: its spec, its printable image, and where it sits on the tool.

Board frame (OpenCV's ``CharucoBoard`` convention): origin at the outer top-left corner of the
chessboard, x along the columns (to the right on the printout), y along the rows (down on the
printout), z into the board, so the printed face looks along -z. Metres.

A spec string names a board in one token, e.g. ``6x8:30:22:DICT_4X4_50`` = 6 columns x 8 rows
of 30 mm squares with 22 mm markers from OpenCV's 4x4 dictionary of 50.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drivers.poses import Pose, make_pose

DEFAULT_BOARD = "6x8:30:22:DICT_4X4_50"
SPEC_RE = re.compile(r"^(\d+)x(\d+):(\d+(?:\.\d+)?):(\d+(?:\.\d+)?):(DICT_\w+)$")

# Nominal T_tcp_board of rovid's board holder: the plate is gripped by a handle between the
# fingers, its face looking along the tool's +y (the finger axis), its 8-square side along the
# tool axis, starting 20 mm past the TCP. Only used to aim the board at the camera when poses are
# generated; the calibration estimates the true mount (``T_tcp_board`` in the result).
HOLDER_GAP = 0.02  # m from the TCP to the board's near edge, along the tool z axis


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares_x`` columns x ``squares_y`` rows of ``square`` [m] squares with
    ``marker`` [m] ArUco markers from the OpenCV dictionary ``dictionary``; ``margin`` [m] of white
    plate around the chessboard (printed boards have one; the sim plate too)."""

    squares_x: int = 6
    squares_y: int = 8
    square: float = 0.030
    marker: float = 0.022
    dictionary: str = "DICT_4X4_50"
    margin: float = 0.010

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"board: need at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker < self.square:
            raise ValueError(f"board: marker {self.marker * 1000:g} mm must be smaller than the square {self.square * 1000:g} mm")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"board: '{self.dictionary}' is not an OpenCV ArUco dictionary (e.g. DICT_4X4_50, DICT_5X5_100)")
        n_markers = (self.squares_x * self.squares_y) // 2
        if n_markers > _dictionary_size(self.dictionary):
            raise ValueError(f"board: {self.squares_x}x{self.squares_y} needs {n_markers} markers, more than {self.dictionary} has")

    @classmethod
    def parse(cls, spec: str) -> "BoardSpec":
        """From ``COLSxROWS:SQUARE_MM:MARKER_MM:DICT`` (see the module docstring)."""
        m = SPEC_RE.match(spec.strip())
        if not m:
            raise ValueError(f"board spec '{spec}' is not COLSxROWS:SQUARE_MM:MARKER_MM:DICT, e.g. {DEFAULT_BOARD}")
        return cls(int(m[1]), int(m[2]), float(m[3]) / 1000, float(m[4]) / 1000, m[5])

    def __str__(self) -> str:
        return f"{self.squares_x}x{self.squares_y}:{self.square * 1000:g}:{self.marker * 1000:g}:{self.dictionary}"

    @property
    def size(self) -> tuple[float, float]:
        """Width (x) and height (y) of the chessboard [m], margin excluded."""
        return self.squares_x * self.square, self.squares_y * self.square

    @property
    def center(self) -> NDArray[np.float64]:
        """The board centre in the board frame [m]."""
        w, h = self.size
        return np.array([w / 2, h / 2, 0.0])

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square, self.marker, dictionary)

    def corners(self) -> NDArray[np.float64]:
        """The inner chessboard corners (the ChArUco corners), Nx3 [m] in the board frame, in id order."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=float).reshape(-1, 3)

    def outline(self) -> NDArray[np.float64]:
        """The four outer corners of the chessboard, 4x3 [m] in the board frame."""
        w, h = self.size
        return np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]])

    def image(self, px_per_square: int = 100) -> NDArray[np.uint8]:
        """The printable board with its white margin, uint8 grey; board x = image columns."""
        w, h = self.squares_x * px_per_square, self.squares_y * px_per_square
        board = self.cv_board().generateImage((w, h), marginSize=0, borderBits=1)
        m = int(round(self.margin / self.square * px_per_square))
        return cv2.copyMakeBorder(board, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


def holder_mount(spec: BoardSpec) -> Pose:
    """Nominal T_tcp_board of rovid's board holder (see ``HOLDER_GAP``)."""
    R = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # x_b = x_t, y_b = z_t, z_b = -y_t
    w, _ = spec.size
    return make_pose(R, [-w / 2, 0.0, HOLDER_GAP])


def _dictionary_size(name: str) -> int:
    m = re.search(r"_(\d+)$", name)
    return int(m[1]) if m else 1024
