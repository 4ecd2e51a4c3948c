"""Facial marker tracks in CSV: the AnimFace and blenderFace layouts, read into `MarkerTrack`.

Two layouts, told apart by the header (`read_marker_csv` detects them):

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

blenderFace (``blenderface_Subject_0*.csv``)
    ``Frame;<Marker>_x;<Marker>_y;<Marker>_z;...;Stimulustype``, semicolon-separated, ``NA``
    where a marker is not tracked, coordinates in Blender units (BU), no frame rate and no
    unit in the file. Exported by the blenderFace method (Zinkernagel et al. 2018, R package
    ``axzinker/blenderFace``) from Blender's camera tracking of glue-dot markers on the face.
    The two files hold 16 markers (``A7``, ``A8`` on the midline; ``BL2`` ... ``DR2`` left/right), 1714
    and 1692 frames numbered from 1, of which only a middle stretch is tracked (frames 800-1650
    and 700-1600; every other row is all ``NA``; a marker is never half-tracked). The text
    column ``Stimulustype`` labels tracked frames ``posed_neutral``/``happy``/``fear``/
    ``disgust``; `read_blenderface_stimuli` returns it.
    Axes: Blender scenes are Z-up, but these coordinates are **not**; the data show a Y-up
    frame with z toward the camera (presumably the tracking camera's). y is vertical (the brow
    markers ``*2`` sit at y = +0.27..+0.37 BU, the chin marker ``A8`` at -0.29..-0.32), z is
    depth toward the camera (the midline markers have the largest z, the outer ``DL2``/``DR2``
    the smallest) and x is horizontal, +x to the viewer's right (``BR4`` is "right of the nose
    when looking at the participant's face" in the upstream vignette, and has x > 0), which is
    the subject's left. The upstream package also treats x/y as the face plane ("a movement
    upwards is 90 degrees") and z as depth. Rotating by the Z-up map
    (`runtime.formats.c3d.WORLD_FROM_ZUP_FILE`) would lay the face on its back, so
    `WORLD_FROM_BLENDERFACE_FILE` is the identity too. Both layouts end up with the face
    looking along world +z, its left at +x.
    Unit: the caller gives ``unit_m`` (metres per BU). `blender_unit_from_scaling` derives it
    from the scaling table: the glue dots of the sample videos are 8 mm across (blenderFace
    vignette and ``bu2mm(rwMeasure = 8)``), measured in Blender as 0.04328 BU (subject 1) and
    0.05097 BU (subject 2), i.e. 0.1848 and 0.1570 m/BU. Check: with those units the measured
    pupil-to-pupil distances are 62.1 mm and 61.4 mm, a normal adult value, and agree with each
    other (the vignette says both files are one person recorded twice).
    Frame rate: not recorded anywhere in the dataset (the vignette's 30 fps is an example);
    the caller gives ``fps``.

``blenderface_Blender_Scalingdata.csv`` is a per-subject table of distances in BU, not a
track: `read_blender_scaling` reads it.

Parsing rules (both layouts): UTF-8 (with or without BOM), else latin-1; CRLF, LF or (without
any LF) CR line ends; blank lines ignored; fields stripped of spaces and of one pair of
enclosing double quotes. A cell is a decimal number, or ``NA``, ``NaN`` or empty for a missing
value; a marker with any missing coordinate is missing as a whole (`MarkerTrack`). Every
malformed input (empty file, unknown header, wrong field count, bad number, infinite value,
duplicate marker, marker without one of x/y/z, no frames, frame numbers or times that do not
increase, irregular times) raises `solver.errors.InputError` naming the file, the 1-based line
and the layout, and no other exception escapes.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from runtime.formats.c3d import WORLD_FROM_YUP_FILE
from runtime.markers import MarkerTrack
from solver.conventions import METRES_PER_CM, METRES_PER_MM
from runtime.formats.source import decode_text, read_source_text_bytes
from solver.errors import InputError

__all__ = ["read_marker_csv", "read_animface_csv", "read_blenderface_csv",
           "read_blenderface_stimuli", "read_blender_scaling", "blender_unit_from_scaling",
           "BlenderScaling", "ANIMFACE", "BLENDERFACE", "METRES_PER_ANIMFACE_UNIT",
           "WORLD_FROM_ANIMFACE_FILE", "WORLD_FROM_BLENDERFACE_FILE", "GLUE_DOT_DIAMETER_M",
           "FPS_TOLERANCE"]

#: Layout names, as used in messages.
ANIMFACE = "AnimFace"
BLENDERFACE = "blenderFace"

#: world = WORLD_FROM_ANIMFACE_FILE @ file: Maya Y-up, checked on the data (module docstring).
WORLD_FROM_ANIMFACE_FILE = WORLD_FROM_YUP_FILE
#: world = WORLD_FROM_BLENDERFACE_FILE @ file: the tracking camera's frame (x right, y up,
#: z toward the camera), not Blender's Z-up scene frame; checked on the data (module docstring).
WORLD_FROM_BLENDERFACE_FILE = WORLD_FROM_YUP_FILE

#: AnimFace column unit suffixes, in metres per unit.
METRES_PER_ANIMFACE_UNIT = {"mm": METRES_PER_MM, "cm": METRES_PER_CM, "m": 1.0}
#: Diameter of the glue dots in the blenderFace sample videos (vignette; ``bu2mm`` default).
GLUE_DOT_DIAMETER_M = 0.008
#: Largest relative deviation of an AnimFace frame interval from the median interval.
FPS_TOLERANCE = 0.01

#: blenderFace columns that are text annotations, not coordinates.
_BLENDERFACE_TEXT_COLUMNS = ("Stimulustype",)
_ANIMFACE_COLUMN = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])_(?P<unit>[a-z]+)$", re.IGNORECASE)
_ANIMFACE_UNITLESS = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])$", re.IGNORECASE)
_BLENDER_COLUMN = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])$", re.IGNORECASE)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_MISSING = frozenset({"", "na", "nan"})
_AXES = "xyz"
#: Frame numbers above this are refused (beyond it float64 cannot tell n from n + 1).
_MAX_FRAME = 1e15

#: Scaling-table columns (all distances in Blender units) -> `BlenderScaling` fields.
_SCALING_COLUMNS = {
    "GlueDotDiameter": "glue_dot_diameter_bu",
    "PupilPupilDistance": "pupil_pupil_bu",
    "MouthcornerMouthcornerDistance": "mouth_corner_mouth_corner_bu",
    "LeftPupilLeftMouthcornerDistance": "left_pupil_left_mouth_corner_bu",
    "RightPupilRightMouthcornerDistance": "right_pupil_right_mouth_corner_bu",
}


@dataclass(frozen=True)
class BlenderScaling:
    """One row of ``Blender_Scalingdata.csv``: distances on one subject's face, in Blender units.

    glue_dot_diameter_bu : diameter of a glue dot (8 mm in the sample videos)
    pupil_pupil_bu, mouth_corner_mouth_corner_bu, left_pupil_left_mouth_corner_bu,
    right_pupil_right_mouth_corner_bu : the face distances the upstream package uses to scale
        faces to a standard face
    comment : the ``Comment`` cell, ``""`` if empty or absent
    """

    subject: int
    glue_dot_diameter_bu: float
    pupil_pupil_bu: float
    mouth_corner_mouth_corner_bu: float
    left_pupil_left_mouth_corner_bu: float
    right_pupil_right_mouth_corner_bu: float
    comment: str = ""


# --------------------------------------------------------------------------------------------
# Public readers


def read_marker_csv(path, fps: float | None = None, unit_m: float | None = None) -> MarkerTrack:
    """Read a facial marker CSV of either layout, detected from its header.

    fps, unit_m : needed for blenderFace (see `read_blenderface_csv`). An AnimFace file states
        both; if they are given anyway they must agree with the file (fps within
        `FPS_TOLERANCE`, unit_m to 1e-9 relative) or InputError.
    Raises `InputError` (and nothing else) for a missing, unreadable or malformed file, or
    for the scaling table (which is not a track: use `read_blender_scaling`).
    """
    source = _source(path)
    return _guard(source, "marker CSV", lambda: _read_any(source, fps, unit_m))


def read_animface_csv(path) -> MarkerTrack:
    """Read an AnimFace CSV (``frame,time_s,<M>_x_cm,...``) into the world frame, metres.

    The unit is the column suffix (``_cm``, ``_mm``, ``_m``; the same for every column). The
    frame rate is (frames - 1) / (last time - first time); every interval must lie within
    `FPS_TOLERANCE` of the median interval (else InputError naming the first irregular row).
    At least two frames are needed. Raises `InputError` and nothing else.
    """
    source = _source(path)
    return _guard(source, f"{ANIMFACE} CSV",
                  lambda: _animface(source, _lines(source, _read_text(source)))[0])


def read_blenderface_csv(path, fps: float, unit_m: float) -> MarkerTrack:
    """Read a blenderFace CSV (``Frame;<M>_x;<M>_y;<M>_z;...``) into the world frame, metres.

    fps : the video's frame rate (the file does not store it); finite and > 0
    unit_m : metres per Blender unit (the file does not state it); finite and > 0, e.g.
        ``blender_unit_from_scaling(scaling_csv, subject)``
    Frame numbers must increase by exactly 1 (the track is uniformly sampled). ``NA`` or empty
    cells are missing markers. Raises `InputError` and nothing else.
    """
    source = _source(path)

    def run() -> MarkerTrack:
        fps_v, unit_v = _check_blender_args(source, fps, unit_m)
        return _blenderface(source, _lines(source, _read_text(source)), fps_v, unit_v)[0]

    return _guard(source, f"{BLENDERFACE} CSV", run)


def read_blenderface_stimuli(path) -> tuple[str, ...]:
    """The ``Stimulustype`` cell of every frame of a blenderFace CSV (``""`` where empty, or
    for every frame if the file has no such column), aligned with `read_blenderface_csv`."""
    source = _source(path)
    return _guard(source, f"{BLENDERFACE} CSV",
                  lambda: _blenderface(source, _lines(source, _read_text(source)), 1.0, 1.0)[1])


def read_blender_scaling(path) -> dict[int, BlenderScaling]:
    """Read ``Blender_Scalingdata.csv``: subject number -> `BlenderScaling` (distances in BU).

    Columns ``subject`` (unique positive integers), the five distances of `BlenderScaling`
    (finite, > 0) and an optional ``Comment``. Raises `InputError` and nothing else.
    """
    source = _source(path)
    return _guard(source, "blenderFace scaling table",
                  lambda: _scaling(source, _lines(source, _read_text(source))))


def blender_unit_from_scaling(path, subject: int,
                              glue_dot_diameter_m: float = GLUE_DOT_DIAMETER_M) -> float:
    """Metres per Blender unit for one subject: the glue dot's real diameter over its
    diameter in Blender units from the scaling table at ``path``.

    glue_dot_diameter_m : the real diameter; the default 8 mm is the sample videos' dots.
    InputError if the subject is not in the table or the diameter is not positive.
    """
    source = _source(path)

    def run() -> float:
        try:
            real = float(glue_dot_diameter_m)
        except (TypeError, ValueError):
            real = math.nan
        if not (math.isfinite(real) and real > 0):
            raise InputError(source, f"glue_dot_diameter_m must be a positive length in "
                                     f"metres, got {glue_dot_diameter_m!r}")
        table = _scaling(source, _lines(source, _read_text(source)))
        key = subject
        if isinstance(subject, str) and re.fullmatch(r"[0-9]+", subject.strip()):
            key = int(subject.strip())
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or key not in table:
            raise InputError(source, f"blenderFace scaling table has no subject {subject!r}; "
                                     f"it has {', '.join(str(s) for s in table)}")
        return real / table[int(key)].glue_dot_diameter_bu

    return _guard(source, "blenderFace scaling table", run)


# --------------------------------------------------------------------------------------------
# Reading text and lines


def _source(path) -> str:
    try:
        return os.fspath(path)
    except TypeError:
        raise InputError(repr(path), "not a file path") from None


def _guard(source: str, what: str, run):
    """The contract: InputError passes, any other exception becomes one."""
    try:
        return run()
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - nothing but InputError may escape
        raise InputError(source, f"could not read {what} ({type(exc).__name__}: {exc})"
                         ) from exc


def _read_text(source: str) -> str:
    return decode_text(read_source_text_bytes(source, "CSV file"))


@dataclass(frozen=True)
class _Lines:
    """The non-blank lines of a file with their 1-based line numbers; ``rows[0]`` is the
    header. ``end_line`` is the line after the last one (for "no data" messages)."""

    sep: str
    rows: list[tuple[int, str]]
    end_line: int


def _lines(source: str, text: str) -> _Lines:
    text = text.removeprefix("\ufeff").replace("\r\n", "\n")
    if "\n" not in text:
        text = text.replace("\r", "\n")
    raw = text.split("\n")
    if len(raw) > 1 and not raw[-1]:
        raw.pop()
    rows = [(k + 1, line) for k, line in enumerate(raw) if line.strip()]
    if not rows:
        raise InputError(source, "empty file, expected a CSV header", line=1)
    header = rows[0][1]
    sep = ";" if ";" in header else ","
    return _Lines(sep, rows, len(raw) + 1)


def _fields(line: str, sep: str) -> list[str]:
    out = []
    for field in line.split(sep):
        field = field.strip()
        if len(field) >= 2 and field[0] == '"' and field[-1] == '"':
            field = field[1:-1].strip()
        out.append(field)
    return out


def _number(field: str) -> float:
    """A cell as a float, NaN for missing; ValueError for anything else."""
    lower = field.lower()
    if lower in _MISSING:
        return math.nan
    if lower.lstrip("+-") in ("inf", "infinity") and len(lower) - len(lower.lstrip("+-")) <= 1:
        return float(lower)  # +-inf: reported as not finite by the caller
    if not _NUMBER.match(field):
        raise ValueError(field)
    return float(field)


def _table(source: str, lines: _Lines, layout: str, numeric: list[bool]) -> tuple[
        np.ndarray, list[list[str]], list[int]]:
    """Parse the data rows: a (T, C) float array (NaN where missing; text columns NaN), the
    text cells of the non-numeric columns per row, and each row's line number."""
    width = len(numeric)
    text_cols = [c for c, is_num in enumerate(numeric) if not is_num]
    values: list[list[float]] = []
    texts: list[list[str]] = []
    line_numbers: list[int] = []
    for line_no, line in lines.rows[1:]:
        cells = _fields(line, lines.sep)
        if len(cells) != width:
            raise InputError(source, f"{layout} CSV: {len(cells)} fields, the header has "
                                     f"{width}", line=line_no)
        row = []
        for c, cell in enumerate(cells):
            if not numeric[c]:
                row.append(math.nan)
                continue
            try:
                value = _number(cell)
            except ValueError:
                raise InputError(source, f"{layout} CSV: column {c + 1} is {cell[:40]!r}, "
                                         "expected a number, NA or an empty cell",
                                 line=line_no) from None
            if math.isinf(value):
                raise InputError(source, f"{layout} CSV: column {c + 1} is {cell[:40]!r}, "
                                         "not a finite number", line=line_no)
            row.append(value)
        values.append(row)
        texts.append([cells[c] for c in text_cols])
        line_numbers.append(line_no)
    if not values:
        raise InputError(source, f"{layout} CSV: no frames after the header",
                         line=lines.end_line)
    return np.array(values, dtype=np.float64).reshape(len(values), width), texts, line_numbers


def _frame_numbers(source: str, layout: str, column: np.ndarray, line_numbers: list[int],
                   step_one: bool) -> None:
    """Frame numbers: integers, increasing (by exactly 1 if ``step_one``)."""
    for k, value in enumerate(column.tolist()):
        if math.isnan(value):
            raise InputError(source, f"{layout} CSV: the frame number is missing",
                             line=line_numbers[k])
        if value != math.floor(value) or abs(value) > _MAX_FRAME:
            raise InputError(source, f"{layout} CSV: frame number {value:g} is not an integer "
                                     f"of at most {_MAX_FRAME:.0e}", line=line_numbers[k])
        if k and step_one and value != column[k - 1] + 1:
            raise InputError(source, f"{layout} CSV: frame {value:g} follows frame "
                                     f"{column[k - 1]:g}; frame numbers must increase by 1",
                             line=line_numbers[k])
        if k and not step_one and value <= column[k - 1]:
            raise InputError(source, f"{layout} CSV: frame {value:g} follows frame "
                                     f"{column[k - 1]:g}; frame numbers must increase",
                             line=line_numbers[k])


def _markers(source: str, layout: str, header_line: int,
             columns: list[tuple[int, str, str]]) -> tuple[list[str], np.ndarray]:
    """Group (column index, marker name, axis) into markers in order of first appearance:
    the names and an (M, 3) array of column indices."""
    names: list[str] = []
    index: dict[str, dict[str, int]] = {}
    for col, name, axis in columns:
        axes = index.get(name)
        if axes is None:
            axes = index[name] = {}
            names.append(name)
        if axis in axes:
            raise InputError(source, f"{layout} CSV: duplicate marker {name!r}: two {axis} "
                                     f"columns ({axes[axis] + 1} and {col + 1})",
                             line=header_line)
        axes[axis] = col
    for name in names:
        missing = [a for a in _AXES if a not in index[name]]
        if missing:
            raise InputError(source, f"{layout} CSV: marker {name!r} has no "
                                     f"{'/'.join(missing)} column", line=header_line)
    if not names:
        raise InputError(source, f"{layout} CSV: no marker columns in the header",
                         line=header_line)
    return names, np.array([[index[n][a] for a in _AXES] for n in names], dtype=np.intp)


# --------------------------------------------------------------------------------------------
# Layouts


def _detect(source: str, lines: _Lines) -> str:
    header_line, header = lines.rows[0]
    cells = [c.lower() for c in _fields(header, lines.sep)]
    if len(cells) >= 2 and cells[1] == "time_s":
        return ANIMFACE
    if cells and cells[0] == "frame":
        return BLENDERFACE
    if cells and cells[0] == "subject" and "gluedotdiameter" in cells:
        raise InputError(source, "this is the blenderFace scaling table, not a marker track; "
                                 "read it with read_blender_scaling", line=header_line)
    raise InputError(source, f"unrecognised header {header[:60]!r}: expected {ANIMFACE} "
                             "(frame,time_s,<Marker>_x_cm,...) or "
                             f"{BLENDERFACE} (Frame;<Marker>_x;<Marker>_y;<Marker>_z;...)",
                     line=header_line)


def _read_any(source: str, fps, unit_m) -> MarkerTrack:
    lines = _lines(source, _read_text(source))
    layout = _detect(source, lines)
    if layout == BLENDERFACE:
        fps_v, unit_v = _check_blender_args(source, fps, unit_m)
        return _blenderface(source, lines, fps_v, unit_v)[0]
    track, file_unit_m = _animface(source, lines)
    if fps is not None:
        fps_v = _positive(source, ANIMFACE, "fps", fps)
        if abs(fps_v - track.fps) > FPS_TOLERANCE * track.fps:
            raise InputError(source, f"{ANIMFACE} CSV: fps={fps_v:g} was given, but time_s "
                                     f"gives {track.fps:.4g} Hz")
    if unit_m is not None:
        unit_v = _positive(source, ANIMFACE, "unit_m", unit_m)
        if abs(unit_v - file_unit_m) > 1e-9 * file_unit_m:
            raise InputError(source, f"{ANIMFACE} CSV: unit_m={unit_v:g} was given, but the "
                                     f"columns say {file_unit_m:g} m per unit")
    return track


def _animface(source: str, lines: _Lines) -> tuple[MarkerTrack, float]:
    layout = ANIMFACE
    header_line, header = lines.rows[0]
    cells = _fields(header, lines.sep)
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
    names, idx = _markers(source, layout, header_line, columns)
    unit_m = METRES_PER_ANIMFACE_UNIT[next(iter(units))]

    values, _, line_numbers = _table(source, lines, layout, [True] * len(cells))
    _frame_numbers(source, layout, values[:, 0], line_numbers, step_one=False)
    fps = _fps_from_times(source, values[:, 1], line_numbers)
    xyz = _scaled(source, layout, values[:, idx], unit_m, line_numbers)   # (T, M, 3)
    world = xyz @ WORLD_FROM_ANIMFACE_FILE.T
    return MarkerTrack(tuple(names), world, fps, source), unit_m


def _scaled(source: str, layout: str, xyz: np.ndarray, unit_m: float,
            line_numbers: list[int]) -> np.ndarray:
    """File coordinates times the unit; InputError for values that overflow to infinity."""
    with np.errstate(over="ignore"):
        out = xyz * unit_m
    bad = np.nonzero(np.isinf(out).any(axis=(1, 2)))[0]
    if bad.size:
        raise InputError(source, f"{layout} CSV: a coordinate is too large to convert to "
                                 "metres", line=line_numbers[bad[0]])
    return out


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


def _positive(source: str, layout: str, name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise InputError(source, f"{layout} CSV: {name} must be a positive number, "
                                 f"got {value!r}")
    return v


def _check_blender_args(source: str, fps, unit_m) -> tuple[float, float]:
    layout = BLENDERFACE
    if fps is None:
        raise InputError(source, f"{layout} CSV: the file does not store its frame rate; "
                                 "pass fps=... (the frame rate of the tracked video)")
    if unit_m is None:
        raise InputError(source, f"{layout} CSV: coordinates are in Blender units and the "
                                 "file does not say how long one is; pass unit_m=... (metres "
                                 "per Blender unit), e.g. blender_unit_from_scaling("
                                 "'blenderface_Blender_Scalingdata.csv', subject), which uses "
                                 "the glue-dot diameter (8 mm)")
    return _positive(source, layout, "fps", fps), _positive(source, layout, "unit_m", unit_m)


def _blenderface(source: str, lines: _Lines, fps: float, unit_m: float
                 ) -> tuple[MarkerTrack, tuple[str, ...]]:
    layout = BLENDERFACE
    header_line, header = lines.rows[0]
    cells = _fields(header, lines.sep)
    if not cells or cells[0].lower() != "frame":
        raise InputError(source, f"{layout} CSV: the header must start with Frame, "
                                 f"got {header[:40]!r}", line=header_line)
    columns = []
    numeric = [True]
    stimulus_col = None
    text_names = {n.lower(): n for n in _BLENDERFACE_TEXT_COLUMNS}
    for col, cell in enumerate(cells[1:], start=1):
        if cell.lower() in text_names:
            if stimulus_col is not None:
                raise InputError(source, f"{layout} CSV: two {cell!r} columns",
                                 line=header_line)
            stimulus_col = sum(1 for n in numeric if not n)
            numeric.append(False)
            continue
        m = _BLENDER_COLUMN.match(cell)
        if m is None:
            raise InputError(source, f"{layout} CSV: column {col + 1} {cell[:40]!r} is not "
                                     "<Marker>_x/_y/_z or Stimulustype", line=header_line)
        columns.append((col, m["name"], m["axis"].lower()))
        numeric.append(True)
    names, idx = _markers(source, layout, header_line, columns)

    values, texts, line_numbers = _table(source, lines, layout, numeric)
    _frame_numbers(source, layout, values[:, 0], line_numbers, step_one=True)
    xyz = _scaled(source, layout, values[:, idx], unit_m, line_numbers)
    world = xyz @ WORLD_FROM_BLENDERFACE_FILE.T
    stimuli = tuple(row[stimulus_col] if stimulus_col is not None else "" for row in texts)
    return MarkerTrack(tuple(names), world, fps, source), stimuli


def _scaling(source: str, lines: _Lines) -> dict[int, BlenderScaling]:
    what = "blenderFace scaling table"
    header_line, header = lines.rows[0]
    lower = [c.lower() for c in _fields(header, lines.sep)]
    if lower[0] == "frame" or (len(lower) > 1 and lower[1] == "time_s"):
        raise InputError(source, f"this is a marker track, not the {what}; read it with "
                                 "read_marker_csv", line=header_line)
    if lines.sep != ",":
        raise InputError(source, f"{what}: expected comma-separated columns", line=header_line)
    cells = _fields(header, ",")
    known = {"subject": "subject", "comment": "comment"}
    known.update({k.lower(): v for k, v in _SCALING_COLUMNS.items()})
    where: dict[str, int] = {}
    for col, cell in enumerate(cells):
        field = known.get(cell.lower())
        if field is None:
            raise InputError(source, f"{what}: unknown column {cell[:40]!r}; expected subject, "
                                     f"{', '.join(_SCALING_COLUMNS)}, Comment",
                             line=header_line)
        if field in where:
            raise InputError(source, f"{what}: duplicate column {cell!r}", line=header_line)
        where[field] = col
    missing = [name for name, field in (("subject", "subject"), *_SCALING_COLUMNS.items())
               if field not in where]
    if missing:
        raise InputError(source, f"{what}: missing column(s) {', '.join(missing)}",
                         line=header_line)
    table: dict[int, BlenderScaling] = {}
    for line_no, line in lines.rows[1:]:
        row = _fields(line, ",")
        if len(row) != len(cells):
            raise InputError(source, f"{what}: {len(row)} fields, the header has {len(cells)}",
                             line=line_no)
        subject_cell = row[where["subject"]]
        if not re.fullmatch(r"[0-9]+", subject_cell) or int(subject_cell) < 1:
            raise InputError(source, f"{what}: subject {subject_cell[:40]!r} is not a positive "
                                     "integer", line=line_no)
        subject = int(subject_cell)
        if subject in table:
            raise InputError(source, f"{what}: subject {subject} appears twice", line=line_no)
        distances = {}
        for name, field in _SCALING_COLUMNS.items():
            cell = row[where[field]]
            try:
                value = float(cell) if _NUMBER.match(cell) else math.nan
            except (ValueError, OverflowError):
                value = math.nan
            if not (math.isfinite(value) and value > 0):
                raise InputError(source, f"{what}: {name} of subject {subject} is "
                                         f"{cell[:40]!r}, expected a positive number (BU)",
                                 line=line_no)
            distances[field] = value
        comment = row[where["comment"]] if "comment" in where else ""
        table[subject] = BlenderScaling(subject=subject, comment=comment, **distances)
    if not table:
        raise InputError(source, f"{what}: no subjects after the header", line=lines.end_line)
    return table
