"""The ChArUco calibration board: its definition, its corners in its own frame, its printable image.

Board frame (OpenCV's): the origin at the board's outer corner that is the top-left of its image,
x along the ``squares_x`` direction, y along ``squares_y``, z into the board. Lying face up on the
table, the board's z points down. The chessboard corners (where two black squares touch) are
the points detected and used; their ids are OpenCV's (row-major from the origin).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from npmo.quoting import shown

# Dictionaries a board may use (OpenCV's predefined ones, by name).
DICTIONARIES = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250",
)


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares, their size, the markers' size and dictionary, the plate's thickness."""

    squares_x: int = 8
    squares_y: int = 6
    square_length_m: float = 0.03
    marker_length_m: float = 0.0225
    dictionary: str = "DICT_4X4_50"
    thickness_m: float = 0.003  # the plate it is printed on: its face lies this far above the table

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError("a ChArUco board needs at least 3 x 3 squares")
        if not 0 < self.marker_length_m < self.square_length_m:
            raise ValueError("the markers must be smaller than the squares")
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"unknown ArUco dictionary {shown(self.dictionary)}; one of {', '.join(DICTIONARIES)}")
        if not 0 <= self.thickness_m < 0.05:
            raise ValueError("the board's thickness must be in [0, 0.05) m")
        size = int(self.dictionary.split("_")[2])
        if self.squares_x * self.squares_y // 2 > size:
            raise ValueError(f"{self.dictionary} has {size} markers; the board needs {self.squares_x * self.squares_y // 2}")

    @property
    def width_m(self) -> float:
        return self.squares_x * self.square_length_m

    @property
    def height_m(self) -> float:
        return self.squares_y * self.square_length_m

    @property
    def num_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard``."""
        return _cv_board(self.squares_x, self.squares_y, self.square_length_m, self.marker_length_m, self.dictionary)

    def corners(self) -> np.ndarray:
        """(num_corners, 3) chessboard corners in the board frame, indexed by corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=float).reshape(-1, 3)

    def outline(self) -> np.ndarray:
        """(4, 3) the board's outer corners in its frame."""
        w, h = self.width_m, self.height_m
        return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=float)

    def centre(self) -> np.ndarray:
        return np.array([self.width_m / 2, self.height_m / 2, 0.0])

    def image(self, pixels_per_square: int = 128) -> np.ndarray:
        """The board as a greyscale uint8 image, no margin: pixel edges at ``k / pixels_per_square``
        squares, so the image maps onto the board's face exactly."""
        if pixels_per_square < 16:
            raise ValueError("at least 16 pixels per square")
        size = (self.squares_x * pixels_per_square, self.squares_y * pixels_per_square)
        return self.cv_board().generateImage(size, marginSize=0, borderBits=1)

    def key(self) -> str:
        """A short name of this board's pattern (for file names)."""
        return (f"{self.dictionary.lower()}_{self.squares_x}x{self.squares_y}_"
                f"{self.square_length_m * 1000:.2f}_{self.marker_length_m * 1000:.2f}")


@lru_cache(maxsize=8)
def _cv_board(sx: int, sy: int, square: float, marker: float, dictionary: str):
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return cv2.aruco.CharucoBoard((sx, sy), square, marker, d)
