"""The ChArUco board: its printable image (size, scale, PNG resolution), detection, the spec's
validation, and `pantomap calibrate board`."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from capture.charuco import (DEFAULT_BOARD, BoardSpec, board_image, detect_board,
                             make_detector)
from runtime.cameras.calibrate import board_spec, run_calibrate_board
from solver.errors import InputError


def test_the_default_board_is_a4_at_10_px_per_mm():
    image = board_image()
    assert image.shape == (2100, 2970)  # A4 landscape, 297 x 210 mm at 254 dpi
    view = detect_board(image, make_detector())
    assert view.count == DEFAULT_BOARD.num_corners == 24
    # corner k at ((k % 6 + 1), (k // 6 + 1)) squares of 350 px from the board's corner,
    # the board centred on the page: left (2970 - 2450) / 2, top (2100 - 1750) / 2
    k = view.ids
    expected = np.column_stack([260 + 350 * (k % 6 + 1), 175 + 350 * (k // 6 + 1)]) - 0.5
    np.testing.assert_allclose(view.image_points_px, expected, atol=0.5)
    np.testing.assert_allclose(view.object_points_m[:, :2], (expected + 0.5 - [260, 175])
                               / 10000.0, atol=1e-7)
    np.testing.assert_array_equal(view.object_points_m[:, 2], 0.0)


def test_a_board_larger_than_the_page_gets_a_margin():
    big = BoardSpec(7, 5, 0.1, 0.075)
    assert board_image(big, dpi=25.4).shape == (500 + 20, 700 + 20)  # 1 px/mm, 10 mm margin


def test_nothing_is_found_in_a_blank_image():
    view = detect_board(np.full((100, 100), 255, np.uint8), make_detector())
    assert view.count == 0 and view.object_points_m.shape == (0, 3)


def test_calibrate_board_writes_a_png_with_its_resolution(tmp_path, capsys):
    out = tmp_path / "board.png"
    run_calibrate_board(out)
    data = out.read_bytes()
    at = data.index(b"pHYs")
    assert struct.unpack(">IIB", data[at + 4:at + 13]) == (10000, 10000, 1)  # px per metre
    image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(image, board_image())
    assert "7 x 5 squares of 35 mm, markers 26 mm, DICT_4X4_50" in capsys.readouterr().out


def test_board_spec_from_the_command_line():
    assert board_spec() == DEFAULT_BOARD
    assert board_spec("9x6", 50, 37).size_m == pytest.approx((0.45, 0.30))
    with pytest.raises(InputError, match="--squares: expected COLUMNSxROWS"):
        board_spec("9by6")
    with pytest.raises(InputError, match="smaller than the square"):
        board_spec("7x5", 35, 40)
    with pytest.raises(InputError, match="unknown ArUco dictionary"):
        board_spec(dictionary="DICT_9X9_1")
    with pytest.raises(InputError, match="DICT_4X4_50 has 50 markers, the board needs 60"):
        board_spec("12x10")


def test_calibrate_board_into_a_missing_folder(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        run_calibrate_board(tmp_path / "no" / "board.png")
