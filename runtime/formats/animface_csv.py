"""AnimFace facial marker tracks in CSV (one of `runtime.formats.marker_csv`'s two layouts).

AnimFace (``animface_*.csv``)
    ``frame,time_s,<Marker>_x_cm,<Marker>_y_cm,<Marker>_z_cm,...``, comma-separated. The
    values are the Maya animCurveTL keys of AnimFace ``MoCapData/*MoCap.ma``. The unit is the
    column suffix (``_cm``, ``_mm`` or ``_m``, one unit for the whole file); the frame rate
    comes from ``time_s``. What the three files in ``shared/mocap/face`` hold (checked):
    41 markers (``Chin``, ``ForeHead_M``, ``Leye_Outside``, ``NoseTop`` ...), cm, 902 to 1499
    frames, no empty cells, ``time_s`` written with 5 decimals (steps 0.01666 / 0.01667), so
    the median step alone gives 59.988 Hz; the span gives 60 Hz (to 2e-7), which is what is used
    (`read_animface_csv`).
    Axes: Maya's Y-up, right-handed frame, and the data agree: ``ForeHead_M`` is 19 cm above
    ``Chin`` in y, the nose tip (``NoseHead``) has the largest z (the face looks along +z) and
    the subject's left markers (``Leye_Outside``, ``Mouth_Lend``) have the larger x. So
    `WORLD_FROM_ANIMFACE_FILE` is the identity.
"""

from __future__ import annotations

import math
import re

import numpy as np

from runtime.formats.c3d import WORLD_FROM_YUP_FILE
from runtime.formats.csv_table import (CsvLines, check_frame_numbers, csv_fields, csv_lines,
                                       csv_source, guarded, marker_columns, numeric_table,
                                       read_csv_text, scaled_to_metres)
from runtime.types.markers import MarkerTrack
from solver.conventions import METRES_PER_CM, METRES_PER_MM
from solver.errors import InputError

__all__ = ["read_animface_csv", "animface_track", "ANIMFACE", "WORLD_FROM_ANIMFACE_FILE",
           "METRES_PER_ANIMFACE_UNIT", "FPS_TOLERANCE"]

#: The layout's name, as used in messages.
ANIMFACE = "AnimFace"
#: world = WORLD_FROM_ANIMFACE_FILE @ file: Maya Y-up, checked on the data (module docstring).
WORLD_FROM_ANIMFACE_FILE = WORLD_FROM_YUP_FILE
#: AnimFace column unit suffixes, in metres per unit.
METRES_PER_ANIMFACE_UNIT = {"mm": METRES_PER_MM, "cm": METRES_PER_CM, "m": 1.0}
#: Largest relative deviation of an AnimFace frame interval from the median interval.
FPS_TOLERANCE = 0.01

_ANIMFACE_COLUMN = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])_(?P<unit>[a-z]+)$", re.IGNORECASE)
_ANIMFACE_UNITLESS = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])$", re.IGNORECASE)


def read_animface_csv(path) -> MarkerTrack:
    """Read an AnimFace CSV (``frame,time_s,<M>_x_cm,...``) into the world frame, metres.

    The unit is the column suffix (``_cm``, ``_mm``, ``_m``; the same for every column). The
    frame rate is (frames - 1) / (last time - first time); every interval must lie within
    `FPS_TOLERANCE` of the median interval (else InputError naming the first irregular row).
    At least two frames are needed. Raises `InputError` and nothing else.
    """
    source = csv_source(path)
    return guarded(source, f"{ANIMFACE} CSV",
                   lambda: animface_track(source, csv_lines(source, read_csv_text(source)))[0])


def animface_track(source: str, lines: CsvLines) -> tuple[MarkerTrack, float]:
    layout = ANIMFACE
    header_line, header = lines.rows[0]
    cells = csv_fields(header, lines.sep)
    if len(cells) < 2 or cells[0].lower() != "frame" or cells[1].lower() != "time_s":
        raise InputError(source, f"{layout} CSV: the header must start with frame,time_s, "
                                 f"got {header[:40]!r}", line=header_line)
    columns = []
    units: dict[str, str] = {}
    for col, cell in enumerate(cells[2:], start=2):
        if not cell:
            raise InputError(source, f"{layout} CSV: column {col + 1} has an empty name",
                             line=header_line)
        m = _ANIMFACE_COLUMN.match(cell)
        unit = m["unit"].lower() if m else None
        if m is None or unit not in METRES_PER_ANIMFACE_UNIT:
            if m is None and _ANIMFACE_UNITLESS.match(cell) is None:
                what = "is not <Marker>_<x|y|z>_<unit>"
            else:
                what = "has no unit suffix (_cm, _mm or _m)"
            raise InputError(source, f"{layout} CSV: column {col + 1} {cell[:40]!r} {what}",
                             line=header_line)
        units.setdefault(unit, cell)
        columns.append((col, m["name"], m["axis"].lower()))
    if len(units) > 1:
        example = ", ".join(f"{c!r}" for c in units.values())
        raise InputError(source, f"{layout} CSV: mixed units in the column names ({example}); "
                                 "use one unit for the whole file", line=header_line)
    names, idx = marker_columns(source, layout, header_line, columns)
    unit_m = METRES_PER_ANIMFACE_UNIT[next(iter(units))]

    values, _, line_numbers = numeric_table(source, lines, layout, [True] * len(cells))
    check_frame_numbers(source, layout, values[:, 0], line_numbers, step_one=False)
    fps = _fps_from_times(source, values[:, 1], line_numbers)
    xyz = scaled_to_metres(source, layout, values[:, idx], unit_m, line_numbers)   # (T, M, 3)
    world = xyz @ WORLD_FROM_ANIMFACE_FILE.T
    return MarkerTrack(tuple(names), world, fps, source), unit_m


def _fps_from_times(source: str, t: np.ndarray, line_numbers: list[int]) -> float:
    layout = ANIMFACE
    bad = np.nonzero(~np.isfinite(t))[0]
    if bad.size:
        raise InputError(source, f"{layout} CSV: time_s is missing", line=line_numbers[bad[0]])
    if t.size < 2:
        raise InputError(source, f"{layout} CSV: only one frame; the frame rate cannot be "
                                 "found from time_s", line=line_numbers[0])
    dt = np.diff(t)
    bad = np.nonzero(~(dt > 0))[0]
    if bad.size:
        k = bad[0] + 1
        raise InputError(source, f"{layout} CSV: time_s {t[k]:g} does not increase "
                                 f"(previous {t[k - 1]:g})", line=line_numbers[k])
    median = float(np.median(dt))
    bad = np.nonzero(np.abs(dt - median) > FPS_TOLERANCE * median)[0]
    if bad.size:
        k = bad[0] + 1
        raise InputError(source, f"{layout} CSV: irregular frame interval "
                                 f"{dt[k - 1]:.6g} s (median {median:.6g} s, tolerance "
                                 f"{FPS_TOLERANCE:.0%})", line=line_numbers[k])
    span = float(t[-1] - t[0])
    fps = (t.size - 1) / span
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(source, f"{layout} CSV: time_s gives no usable frame rate",
                         line=line_numbers[-1])
    return fps
