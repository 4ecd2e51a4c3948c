"""blenderFace facial marker tracks in CSV (one of `runtime.formats.marker_csv`'s two
layouts), and the blenderFace scaling table.

blenderFace (``blenderface_Subject_0*.csv``)
    ``Frame;<Marker>_x;<Marker>_y;<Marker>_z;...;Stimulustype``, semicolon-separated, ``NA``
    where a marker is not tracked, coordinates in Blender units (BU), no frame rate and no
    unit in the file. Exported by the blenderFace method (Zinkernagel et al. 2018, R package
    ``axzinker/blenderFace``) from Blender's camera tracking of glue-dot markers on the face.
    The two files hold 16 markers (``A7``, ``A8`` on the midline; ``BL2`` ... ``DR2``
    left/right), 1714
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

``blenderface_Blender_Scalingdata.csv`` is a per-subject table of distances in BU, not a
track: `read_blender_scaling` reads it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from runtime.formats.c3d import WORLD_FROM_YUP_FILE
from runtime.formats.csv_table import (NUMBER_RE, CsvLines, check_frame_numbers, csv_fields,
                                       csv_lines, csv_source, guarded, marker_columns,
                                       numeric_table, positive_argument, read_csv_text,
                                       scaled_to_metres)
from runtime.types.markers import MarkerTrack
from solver.errors import InputError

__all__ = ["read_blenderface_csv", "read_blenderface_stimuli", "read_blender_scaling",
           "blender_unit_from_scaling", "blenderface_track", "check_blender_args", "scaling_table",
           "BlenderScaling", "BLENDERFACE", "WORLD_FROM_BLENDERFACE_FILE", "GLUE_DOT_DIAMETER_M"]

#: The layout's name, as used in messages.
BLENDERFACE = "blenderFace"
#: world = WORLD_FROM_BLENDERFACE_FILE @ file: the tracking camera's frame (x right, y up,
#: z toward the camera), not Blender's Z-up scene frame; checked on the data (module docstring).
WORLD_FROM_BLENDERFACE_FILE = WORLD_FROM_YUP_FILE
#: Diameter of the glue dots in the blenderFace sample videos (vignette; ``bu2mm`` default).
GLUE_DOT_DIAMETER_M = 0.008

#: blenderFace columns that are text annotations, not coordinates.
_BLENDERFACE_TEXT_COLUMNS = ("Stimulustype",)
_BLENDER_COLUMN = re.compile(r"^(?P<name>.+)_(?P<axis>[xyz])$", re.IGNORECASE)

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


def read_blenderface_csv(path, fps: float, unit_m: float) -> MarkerTrack:
    """Read a blenderFace CSV (``Frame;<M>_x;<M>_y;<M>_z;...``) into the world frame, metres.

    fps : the video's frame rate (the file does not store it); finite and > 0
    unit_m : metres per Blender unit (the file does not state it); finite and > 0, e.g.
        ``blender_unit_from_scaling(scaling_csv, subject)``
    Frame numbers must increase by exactly 1 (the track is uniformly sampled). ``NA`` or empty
    cells are missing markers. Raises `InputError` and nothing else.
    """
    source = csv_source(path)

    def run() -> MarkerTrack:
        fps_v, unit_v = check_blender_args(source, fps, unit_m)
        return blenderface_track(source, csv_lines(source, read_csv_text(source)), fps_v, unit_v)[0]

    return guarded(source, f"{BLENDERFACE} CSV", run)


def read_blenderface_stimuli(path) -> tuple[str, ...]:
    """The ``Stimulustype`` cell of every frame of a blenderFace CSV (``""`` where empty, or
    for every frame if the file has no such column), aligned with `read_blenderface_csv`."""
    source = csv_source(path)
    return guarded(source, f"{BLENDERFACE} CSV", lambda: blenderface_track(
        source, csv_lines(source, read_csv_text(source)), 1.0, 1.0)[1])


def read_blender_scaling(path) -> dict[int, BlenderScaling]:
    """Read ``Blender_Scalingdata.csv``: subject number -> `BlenderScaling` (distances in BU).

    Columns ``subject`` (unique positive integers), the five distances of `BlenderScaling`
    (finite, > 0) and an optional ``Comment``. Raises `InputError` and nothing else.
    """
    source = csv_source(path)
    return guarded(source, "blenderFace scaling table",
                   lambda: scaling_table(source, csv_lines(source, read_csv_text(source))))


def blender_unit_from_scaling(path, subject: int,
                              glue_dot_diameter_m: float = GLUE_DOT_DIAMETER_M) -> float:
    """Metres per Blender unit for one subject: the glue dot's real diameter over its
    diameter in Blender units from the scaling table at ``path``.

    glue_dot_diameter_m : the real diameter; the default 8 mm is the sample videos' dots.
    InputError if the subject is not in the table or the diameter is not positive.
    """
    source = csv_source(path)

    def run() -> float:
        try:
            real = float(glue_dot_diameter_m)
        except (TypeError, ValueError):
            real = math.nan
        if not (math.isfinite(real) and real > 0):
            raise InputError(source, f"glue_dot_diameter_m must be a positive length in "
                                     f"metres, got {glue_dot_diameter_m!r}")
        table = scaling_table(source, csv_lines(source, read_csv_text(source)))
        key = subject
        if isinstance(subject, str) and re.fullmatch(r"[0-9]+", subject.strip()):
            key = int(subject.strip())
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or key not in table:
            raise InputError(source, f"blenderFace scaling table has no subject {subject!r}; "
                                     f"it has {', '.join(str(s) for s in table)}")
        return real / table[int(key)].glue_dot_diameter_bu

    return guarded(source, "blenderFace scaling table", run)


def check_blender_args(source: str, fps, unit_m) -> tuple[float, float]:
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
    return (positive_argument(source, layout, "fps", fps),
            positive_argument(source, layout, "unit_m", unit_m))


def blenderface_track(source: str, lines: CsvLines, fps: float, unit_m: float
                      ) -> tuple[MarkerTrack, tuple[str, ...]]:
    layout = BLENDERFACE
    header_line, header = lines.rows[0]
    cells = csv_fields(header, lines.sep)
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
    names, idx = marker_columns(source, layout, header_line, columns)

    values, texts, line_numbers = numeric_table(source, lines, layout, numeric)
    check_frame_numbers(source, layout, values[:, 0], line_numbers, step_one=True)
    xyz = scaled_to_metres(source, layout, values[:, idx], unit_m, line_numbers)
    world = xyz @ WORLD_FROM_BLENDERFACE_FILE.T
    stimuli = tuple(row[stimulus_col] if stimulus_col is not None else "" for row in texts)
    return MarkerTrack(tuple(names), world, fps, source), stimuli


def scaling_table(source: str, lines: CsvLines) -> dict[int, BlenderScaling]:
    what = "blenderFace scaling table"
    header_line, header = lines.rows[0]
    lower = [c.lower() for c in csv_fields(header, lines.sep)]
    if lower[0] == "frame" or (len(lower) > 1 and lower[1] == "time_s"):
        raise InputError(source, f"this is a marker track, not the {what}; read it with "
                                 "read_marker_csv", line=header_line)
    if lines.sep != ",":
        raise InputError(source, f"{what}: expected comma-separated columns", line=header_line)
    cells = csv_fields(header, ",")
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
        row = csv_fields(line, ",")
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
                value = float(cell) if NUMBER_RE.match(cell) else math.nan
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
