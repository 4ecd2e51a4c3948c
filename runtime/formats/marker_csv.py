"""Facial marker tracks in CSV: the AnimFace and blenderFace layouts, read into `MarkerTrack`.

Two layouts, told apart by the header (`read_marker_csv` detects them):

AnimFace (``animface_*.csv``)
    ``frame,time_s,<Marker>_x_cm,<Marker>_y_cm,<Marker>_z_cm,...``: `runtime.formats.animface_csv`.
blenderFace (``blenderface_Subject_0*.csv``)
    ``Frame;<Marker>_x;<Marker>_y;<Marker>_z;...;Stimulustype``, with a scaling table for the
    unit: `runtime.formats.blenderface_csv`.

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

from runtime.formats.animface_csv import (ANIMFACE, FPS_TOLERANCE, METRES_PER_ANIMFACE_UNIT,
                                          WORLD_FROM_ANIMFACE_FILE, animface_track,
                                          read_animface_csv)
from runtime.formats.blenderface_csv import (BLENDERFACE, GLUE_DOT_DIAMETER_M,
                                             WORLD_FROM_BLENDERFACE_FILE, BlenderScaling,
                                             blender_unit_from_scaling, blenderface_track,
                                             check_blender_args, read_blender_scaling,
                                             read_blenderface_csv, read_blenderface_stimuli)
from runtime.formats.csv_table import (CsvLines, csv_fields, csv_lines, csv_source, guarded,
                                       positive_argument, read_csv_text)
from runtime.types.markers import MarkerTrack
from solver.errors import InputError

__all__ = ["read_marker_csv", "read_animface_csv", "read_blenderface_csv",
           "read_blenderface_stimuli", "read_blender_scaling", "blender_unit_from_scaling",
           "BlenderScaling", "ANIMFACE", "BLENDERFACE", "METRES_PER_ANIMFACE_UNIT",
           "WORLD_FROM_ANIMFACE_FILE", "WORLD_FROM_BLENDERFACE_FILE", "GLUE_DOT_DIAMETER_M",
           "FPS_TOLERANCE"]


def read_marker_csv(path, fps: float | None = None, unit_m: float | None = None) -> MarkerTrack:
    """Read a facial marker CSV of either layout, detected from its header.

    fps, unit_m : needed for blenderFace (see `read_blenderface_csv`). An AnimFace file states
        both; if they are given anyway they must agree with the file (fps within
        `FPS_TOLERANCE`, unit_m to 1e-9 relative) or InputError.
    Raises `InputError` (and nothing else) for a missing, unreadable or malformed file, or
    for the scaling table (which is not a track: use `read_blender_scaling`).
    """
    source = csv_source(path)
    return guarded(source, "marker CSV", lambda: _read_any(source, fps, unit_m))


def _detect(source: str, lines: CsvLines) -> str:
    header_line, header = lines.rows[0]
    cells = [c.lower() for c in csv_fields(header, lines.sep)]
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
    lines = csv_lines(source, read_csv_text(source))
    layout = _detect(source, lines)
    if layout == BLENDERFACE:
        fps_v, unit_v = check_blender_args(source, fps, unit_m)
        return blenderface_track(source, lines, fps_v, unit_v)[0]
    track, file_unit_m = animface_track(source, lines)
    if fps is not None:
        fps_v = positive_argument(source, ANIMFACE, "fps", fps)
        if abs(fps_v - track.fps) > FPS_TOLERANCE * track.fps:
            raise InputError(source, f"{ANIMFACE} CSV: fps={fps_v:g} was given, but time_s "
                                     f"gives {track.fps:.4g} Hz")
    if unit_m is not None:
        unit_v = positive_argument(source, ANIMFACE, "unit_m", unit_m)
        if abs(unit_v - file_unit_m) > 1e-9 * file_unit_m:
            raise InputError(source, f"{ANIMFACE} CSV: unit_m={unit_v:g} was given, but the "
                                     f"columns say {file_unit_m:g} m per unit")
    return track
