"""The ChArUco calibration board: its specification, a printable image of it, and finding it in
images and videos (OpenCV 5: `cv2.aruco.CharucoDetector` and ``board.matchImagePoints``).

The default board, `DEFAULT_BOARD`: 7 x 5 squares of 35 mm with 26 mm ArUco markers from
``DICT_4X4_50`` (17 markers, ids 0-16), 245 x 175 mm in all; `board_image` draws it at
``DEFAULT_DPI`` = 254 dots per inch (exactly 10 pixels per millimetre) centred on an A4
landscape page (2970 x 2100 pixels, 297 x 210 mm). Print it at 100 % ("actual size", no
"fit to page"), measure a square, and give the measured size (``--square-mm``) if it is not
35 mm. An A4 board suits cameras up to about 1.5 m away; for a room, print a larger board (e.g.
``--square-mm 100 --marker-mm 75`` on A1) -- the markers should be at least ~15 pixels wide in
the videos.

Board frame (OpenCV's): origin at the board's top-left outer corner as printed, x along the
7 squares (to the right on the page), y along the 5 squares (down the page), z = x cross y,
into the page (away from a viewer of the printed face); metres. The inner chessboard corners
are the points found: ``(squares_x - 1) * (squares_y - 1)`` of them, id ``k`` at
``((k % (squares_x - 1) + 1) * square_m, (k // (squares_x - 1) + 1) * square_m, 0)``.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from capture.defaults import (BOARD_DICTIONARY, BOARD_DPI, BOARD_MARKER_M, BOARD_SCAN_FRAMES,
                              BOARD_SQUARE_M, BOARD_SQUARES)
from solver.errors import InputError

__all__ = ["BoardSpec", "BoardView", "VideoScan", "DEFAULT_BOARD", "DEFAULT_DPI",
           "DEFAULT_SCAN_FRAMES", "make_board", "make_detector", "board_image", "board_png",
           "detect_board", "scan_video", "usable", "check_file", "MIN_CORNERS"]

DEFAULT_DPI = BOARD_DPI
DEFAULT_SCAN_FRAMES = BOARD_SCAN_FRAMES
#: A4 landscape, millimetres (width, height).
A4_LANDSCAPE_MM = (297.0, 210.0)
#: White paper around a board larger than A4, millimetres.
_MARGIN_MM = 10.0
_MM_PER_INCH = 25.4
#: Fewest chessboard corners a view must show to be used (and not all on one line).
MIN_CORNERS = 6


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    squares_x, squares_y : squares along the board's x (columns) and y (rows), >= 2 each
    square_m : side of a chessboard square, metres
    marker_m : side of an ArUco marker (inside a white square), metres, < square_m
    dictionary : name of an OpenCV predefined ArUco dictionary (``cv2.aruco.DICT_...``) with at
        least ``squares_x * squares_y // 2`` markers
    ValueError for an inconsistent spec.
    """

    squares_x: int = BOARD_SQUARES[0]
    squares_y: int = BOARD_SQUARES[1]
    square_m: float = BOARD_SQUARE_M
    marker_m: float = BOARD_MARKER_M
    dictionary: str = BOARD_DICTIONARY

    def __post_init__(self):
        if min(self.squares_x, self.squares_y) < 2:
            raise ValueError(f"a board needs at least 2 x 2 squares, got {self.squares_x} x "
                             f"{self.squares_y}")
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"the square size must be positive, got {self.square_m} m")
        if not (math.isfinite(self.marker_m) and 0 < self.marker_m < self.square_m):
            raise ValueError(f"the marker size must be positive and smaller than the square "
                             f"({self.square_m * 1000:g} mm), got {self.marker_m * 1000:g} mm")
        code = getattr(cv2.aruco, self.dictionary, None) if self.dictionary.startswith(
            "DICT_") else None
        if not isinstance(code, int):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)")
        needed = self.squares_x * self.squares_y // 2
        size = cv2.aruco.getPredefinedDictionary(code).bytesList.shape[0]
        if size < needed:
            raise ValueError(f"{self.dictionary} has {size} markers, the board needs {needed}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the chessboard, metres."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    @property
    def num_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def describe(self) -> str:
        w, h = self.size_m
        return (f"{self.squares_x} x {self.squares_y} squares of {self.square_m * 1000:g} mm, "
                f"markers {self.marker_m * 1000:g} mm, {self.dictionary}; board "
                f"{w * 1000:g} x {h * 1000:g} mm")


#: The board `pantomap calibrate board` prints by default (A4).
DEFAULT_BOARD = BoardSpec()


@dataclass(frozen=True, eq=False)
class BoardView:
    """The board's chessboard corners found in one image.

    frame : the image's frame index in its video (0 for a single image)
    ids : (N,) int, corner ids (see the module docstring)
    object_points_m : (N, 3) the corners in the board frame, metres (z = 0)
    image_points_px : (N, 2) where they are in the image, pixels (u right, v down)
    """

    frame: int
    ids: np.ndarray
    object_points_m: np.ndarray
    image_points_px: np.ndarray

    @property
    def count(self) -> int:
        return len(self.ids)


@dataclass(frozen=True, eq=False)
class VideoScan:
    """The board views of one video. size : (width, height) pixels; frame_count : frames in
    the video (as its container states, else as many as were read); frames_sampled : frames searched
    for the board; views : those where it was found (with at least `MIN_CORNERS` corners, not all
    collinear), by frame."""

    path: str
    size: tuple[int, int]
    frame_count: int
    frames_sampled: int
    views: tuple[BoardView, ...]


def make_board(spec: BoardSpec = DEFAULT_BOARD) -> cv2.aruco.CharucoBoard:
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m,
                                  spec.marker_m, dictionary)


def make_detector(spec: BoardSpec = DEFAULT_BOARD) -> cv2.aruco.CharucoDetector:
    """A detector for the board (create once, reuse for every frame)."""
    return cv2.aruco.CharucoDetector(make_board(spec))


def _mm_to_px(mm: float, dpi: float) -> int:
    return int(round(mm / _MM_PER_INCH * dpi))


def board_image(spec: BoardSpec = DEFAULT_BOARD, dpi: float = DEFAULT_DPI,
                page_mm: tuple[float, float] | None = A4_LANDSCAPE_MM) -> np.ndarray:
    """The board at true scale on a white page: (H, W) uint8, 255 white.

    dpi : pixels per inch; the board's squares are ``square_m`` wide when printed at this
        resolution (rounded to whole pixels: at the default 254 dpi, 10 px/mm, exact for whole
        millimetres)
    page_mm : (width, height) of the page, millimetres (default A4 landscape), enlarged to the
        board plus a 10 mm margin if the board does not fit; None: the board plus the margin.
    The board is centred on the page.
    """
    if not (math.isfinite(dpi) and dpi > 0):
        raise ValueError(f"dpi must be positive, got {dpi}")
    square_px = _mm_to_px(spec.square_m * 1000, dpi)
    board_w, board_h = spec.squares_x * square_px, spec.squares_y * square_px
    board = make_board(spec).generateImage((board_w, board_h), marginSize=0, borderBits=1)
    margin_px = _mm_to_px(_MARGIN_MM, dpi)
    page_w, page_h = (_mm_to_px(page_mm[0], dpi), _mm_to_px(page_mm[1], dpi)) if page_mm \
        else (0, 0)
    page_w, page_h = max(page_w, board_w + 2 * margin_px), max(page_h, board_h + 2 * margin_px)
    page = np.full((page_h, page_w), 255, np.uint8)
    top, left = (page_h - board_h) // 2, (page_w - board_w) // 2
    page[top:top + board_h, left:left + board_w] = board
    return page


def board_png(image: np.ndarray, dpi: float) -> bytes:
    """PNG bytes of a page image with its resolution recorded (a ``pHYs`` chunk), so that
    printing programs print it at true size."""
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("cannot encode the board image as PNG")
    data = encoded.tobytes()
    per_m = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", per_m, per_m, 1)  # unit 1: the metre
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body))
    after_ihdr = 8 + 8 + 13 + 4  # signature, IHDR length/type, IHDR data, CRC
    return data[:after_ihdr] + chunk + data[after_ihdr:]


def detect_board(image: np.ndarray, detector: cv2.aruco.CharucoDetector,
                 frame: int = 0) -> BoardView:
    """The board's corners in one image (grey or BGR): a `BoardView`, empty (count 0) if the
    board is not there. Corners are refined to sub-pixel accuracy by the detector."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    corners, ids, _, _ = detector.detectBoard(grey)
    if ids is None or len(ids) == 0:
        return BoardView(frame, np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 2)))
    object_points, image_points = detector.getBoard().matchImagePoints(corners, ids)
    return BoardView(frame, np.asarray(ids, dtype=int).ravel(),
                     np.asarray(object_points, dtype=float).reshape(-1, 3),
                     np.asarray(image_points, dtype=float).reshape(-1, 2))


def usable(view: BoardView, board: cv2.aruco.CharucoBoard) -> bool:
    """At least `MIN_CORNERS` corners, not all on one line (a line says nothing about the
    lens)."""
    return view.count >= MIN_CORNERS and not board.checkCharucoCornersCollinear(
        view.ids.reshape(-1, 1).astype(np.int32))


def check_file(path) -> str:
    """``path`` as a string; `InputError` unless it is an existing file."""
    source = str(path)
    if not Path(source).is_file():
        raise InputError(source, "is not a file" if Path(source).exists() else "no such file")
    return source


def scan_video(path, detector: cv2.aruco.CharucoDetector,
               max_frames: int = DEFAULT_SCAN_FRAMES, step: int | None = None,
               quiet: bool = False) -> VideoScan:
    """The board views of a video (or a single image), read with `cv2.VideoCapture`.

    max_frames : search at most this many frames, spread evenly over the video: every
        ``ceil(frame_count / max_frames)``-th frame (from frame 0) where the container states
        its frame count, else every frame up to ``max_frames``
    step : search every ``step``-th frame instead (still at most ``max_frames``)
    Frame indices count every decoded frame, so videos recorded in sync give the same index to
    the same moment. `InputError` naming the file: missing, not a readable video, no frames,
    or frames changing size.
    """
    source = check_file(path)
    capture = cv2.VideoCapture(source)
    try:
        if not capture.isOpened():
            raise InputError(source, "cannot read it as a video or an image")
        stated = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        if step is None:
            step = max(1, math.ceil(stated / max_frames)) if stated > 0 else 1
        board = detector.getBoard()
        views, size, index, sampled = [], None, 0, 0
        total = min(stated, max_frames * step) if stated > 0 else None
        with tqdm(total=total, desc=f"board in {Path(source).name}", unit="frame",
                  disable=quiet, leave=False) as bar:
            while sampled < max_frames and capture.grab():
                if index % step == 0:
                    ok, image = capture.retrieve()
                    if not ok or image is None:
                        raise InputError(source, "cannot decode the frame", frame=index)
                    here = (image.shape[1], image.shape[0])
                    if size is not None and here != size:
                        raise InputError(source, f"the frame is {here[0]}x{here[1]}, earlier "
                                                 f"frames {size[0]}x{size[1]}", frame=index)
                    size = here
                    view = detect_board(image, detector, index)
                    if usable(view, board):
                        views.append(view)
                    sampled += 1
                index += 1
                bar.update(1)
    finally:
        capture.release()
    if size is None:
        raise InputError(source, "no frames could be read from it")
    return VideoScan(source, size, stated if stated > 0 else index, sampled, tuple(views))
