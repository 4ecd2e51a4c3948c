"""Defaults of the camera commands (`pantomap calibrate`), in a module that imports nothing, so
the command line can show them in its help without loading OpenCV."""

#: The printable ChArUco board: squares (columns, rows), square and marker sides in metres,
#: and the OpenCV ArUco dictionary (`capture.charuco.BoardSpec`).
BOARD_SQUARES = (7, 5)
BOARD_SQUARE_M = 0.035
BOARD_MARKER_M = 0.026
BOARD_DICTIONARY = "DICT_4X4_50"
#: The same as the command line's flags take them (``--squares 7x5 --square-mm 35 ...``).
BOARD_SQUARES_FLAG = "x".join(map(str, BOARD_SQUARES))
BOARD_SQUARE_MM = 1000 * BOARD_SQUARE_M
BOARD_MARKER_MM = 1000 * BOARD_MARKER_M
#: Dots per inch of the printable image: 254 dpi is exactly 10 pixels per millimetre.
BOARD_DPI = 254.0
#: Frames of a calibration video searched for the board, spread evenly over it.
BOARD_SCAN_FRAMES = 150
#: Frame pairs read from the start of the L-frame videos (it lies still: a second is plenty).
L_FRAME_FRAMES = 30

#: ``calibrate markers --rest-pose``: how long the performer stands in the rest pose at the
#: source's start.
MARKER_CALIBRATION_SECONDS = 1.0
#: ``calibrate markers`` over motion: the longest stretch of a source it reads by default (s);
#: its fit spreads `solver.motion_calibration.MAX_MOTION_FRAMES` frames over what it read.
MARKER_CALIBRATION_MAX_SECONDS = 120.0
