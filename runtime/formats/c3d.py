"""C3D marker files (Vicon, CMU) read and written with ezc3d, converted to the world convention.

What the CMU files in ``shared/mocap/c3d`` hold (checked on both dev files):

* ``POINT:UNITS`` ``mm``, ``POINT:X_SCREEN`` ``+X``, ``POINT:Y_SCREEN`` ``+Z`` (Z up), 120 Hz,
  41 labels with a subject prefix (``TakeoMonday:RBWT``, ``Justin:LFHD``). No empty, ``*N``
  or duplicate labels in the dev files; the README says the held-out 01_01 file has a
  duplicate ``RBAC-1``.
* A missing marker is stored as raw ``(0, 0, 0)`` with a negative residual word; ezc3d returns
  it as NaN with residual -1. No sample in either file is ``(0, 0, 0)`` with a residual >= 0.
  Residual 0 does occur on real, non-zero positions (550 samples in 02_05, Vicon's gap-filled
  points); those are kept.

So a sample is missing when (a) its residual is negative, (b) ezc3d gives NaN coordinates
(files written by ezc3d from NaN arrays hold NaN floats with residual 0), or (c) it is exactly
``(0, 0, 0)`` with residual 0, i.e. no residual information (the Vicon convention for a gap in
writers that do not set the residual). A point exactly at the origin with a positive residual
is kept. Infinite coordinates on a valid sample are corrupt data -> InputError with the frame.

Axes: the up axis is read from ``POINT:Y_SCREEN`` (the axis pointing up on screen), else taken
from the ``up`` argument; `WORLD_FROM_FILE` holds the two supported maps.

Robustness: ezc3d crashes the process on some malformed files, so before it sees a file
`runtime.formats.c3d_guard.check_c3d_bytes` checks the file's structure and the values ezc3d
trusts (that module says which). Every exception ezc3d raises is wrapped in `InputError`.
"""

from __future__ import annotations

import os
import re
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import ezc3d
import numpy as np

from runtime.types.markers import MarkerTrack
from runtime.formats.c3d_guard import check_c3d_bytes
from runtime.formats.source import read_source_bytes
from solver.conventions import METRES_PER_CM, METRES_PER_MM
from solver.errors import InputError
from solver.limits import MAX_FPS, MAX_POSITION_M

#: world = WORLD_FROM_ZUP_FILE @ file for Z-up files: world (x, y, z) = file (y, z, x). A cyclic
#: permutation (det +1); the README's CMU relation ASF/BVH (x, y, z) = C3D (y, z, x).
WORLD_FROM_ZUP_FILE = np.array([[0.0, 1.0, 0.0],
                                [0.0, 0.0, 1.0],
                                [1.0, 0.0, 0.0]])
#: world = WORLD_FROM_YUP_FILE @ file for Y-up files: the identity.
WORLD_FROM_YUP_FILE = np.eye(3)
WORLD_FROM_ZUP_FILE.setflags(write=False)
WORLD_FROM_YUP_FILE.setflags(write=False)
#: The supported up axes and their world-from-file rotations.
WORLD_FROM_FILE = {"y": WORLD_FROM_YUP_FILE, "z": WORLD_FROM_ZUP_FILE}
#: ``POINT:X_SCREEN``, ``POINT:Y_SCREEN`` written for each up axis.
SCREEN_AXES_FOR_UP = {"y": ("+X", "+Y"), "z": ("+X", "+Z")}

#: ``POINT:UNITS`` values understood, in metres per unit.
METRES_PER_C3D_UNIT = {"mm": METRES_PER_MM, "cm": METRES_PER_CM, "m": 1.0}

#: Labels Vicon gives to unlabelled trajectories (``*12``), dropped on reading.
_AUTO_LABEL = re.compile(r"^\*\d*$")
#: A ``-N`` copy of a label that is also present (``RBAC-1`` beside ``RBAC``: the README's
#: duplicate in CMU 01_01); dropped as a duplicate. Without its base label it is kept.
_SUFFIXED_DUPLICATE = re.compile(r"^(.+)-(\d+)$")



@dataclass(frozen=True)
class C3dInfo:
    """What `read_c3d` found in the file besides the marker positions.

    units : ``POINT:UNITS`` as written in the file (stripped), e.g. ``"mm"``
    up_axis_file : ``"x"``, ``"y"`` or ``"z"`` from ``POINT:Y_SCREEN``, None if absent
    up_axis_used : the up axis the conversion used, ``"y"`` or ``"z"``
    duplicate_labels : labels (prefix stripped) dropped because an earlier column had the same
        label, or because they are a ``-N`` copy of a label present (``RBAC-1`` with ``RBAC``)
    dropped_labels : raw labels of columns dropped as unlabelled (empty or ``*N``)
    first_frame : the header's first frame number, 1-based as the file writes it
    point_rate_hz : the point frame rate
    """

    units: str
    up_axis_file: str | None
    up_axis_used: str
    duplicate_labels: tuple[str, ...]
    dropped_labels: tuple[str, ...]
    first_frame: int
    point_rate_hz: float


# --------------------------------------------------------------------------------------------
# Reading


def read_c3d(path: str | os.PathLike, up: str | None = None) -> tuple[MarkerTrack, C3dInfo]:
    """Read the labelled markers of a C3D file into the world frame (Y up, metres).

    up : ``"y"`` or ``"z"``, used only when the file has no ``POINT:Y_SCREEN``; the file's
        value wins otherwise (a warning is given if they disagree).
    Raises `InputError` (and nothing else) for a missing, unreadable or malformed file.
    """
    try:
        source = os.fspath(path)
    except TypeError:
        raise InputError(repr(path), "not a file path") from None
    try:
        return _read_c3d(source, up)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - the contract: nothing but InputError escapes
        raise InputError(source, f"could not read C3D ({type(exc).__name__}: {exc})") from exc


def _read_c3d(source: str, up: str | None) -> tuple[MarkerTrack, C3dInfo]:
    up_arg = _normalise_up(source, up)
    raw = read_source_bytes(source, "C3D file")
    check_c3d_bytes(source, raw)

    try:
        c3d = ezc3d.c3d(source)
    except Exception as exc:  # noqa: BLE001 - ezc3d raises OSError, RuntimeError, ValueError...
        raise InputError(source, f"not a readable C3D file ({exc})") from None

    params = c3d["parameters"]
    if "POINT" not in params:
        raise InputError(source, "no POINT parameter group")
    point = params["POINT"]
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)
    if points.ndim != 3 or points.shape[0] < 3 or points.shape[1] == 0 or points.shape[2] == 0:
        raise InputError(source, f"no 3D point data (points array {points.shape})")
    num_markers, num_frames = points.shape[1], points.shape[2]
    if residuals.shape != (1, num_markers, num_frames):
        residuals = np.zeros((1, num_markers, num_frames))

    header = c3d["header"]["points"]
    first0, last0 = int(header["first_frame"]), int(header["last_frame"])
    expected_frames = last0 - first0 + 1
    if 0 < num_frames < expected_frames:
        raise InputError(source, f"truncated: the header promises {expected_frames} frames, "
                                 f"the file holds {num_frames}", frame=num_frames)

    rate = _point_rate(source, float(header["frame_rate"]), point)
    units = _units(source, point)
    up_file = _up_from_screen(source, point)
    if up_file is not None:
        if up_arg is not None and up_arg != up_file:
            warnings.warn(f"{source}: POINT:Y_SCREEN says {up_file.upper()} is up; "
                          f"ignoring up={up_arg!r}", stacklevel=3)
        up_used = up_file
    elif up_arg is not None:
        up_used = up_arg
    else:
        raise InputError(source, "the file does not say which axis is up (no POINT:Y_SCREEN); "
                                 "pass --up y or --up z")

    raw_labels = _point_labels(point, num_markers)
    keep, labels, duplicates, dropped = _select_labels(raw_labels)
    if duplicates:
        warnings.warn(f"{source}: duplicate marker labels {', '.join(duplicates)}; "
                      "keeping the first occurrence of each", stacklevel=3)
    if not keep:
        raise InputError(source, f"no labelled markers (all {num_markers} labels are empty or "
                                 "auto-generated)")

    xyz = points[:3, keep, :]                      # (3, M, T) file units, file axes
    res = residuals[0, keep, :]                    # (M, T)
    missing = (res < 0) | np.any(np.isnan(xyz), axis=0) | (np.all(xyz == 0.0, axis=0)
                                                           & (res == 0))
    bad = np.isinf(xyz).any(axis=0) & ~missing
    if bad.any():
        m, t = np.argwhere(bad)[0]
        raise InputError(source, f"marker {labels[m]} has an infinite coordinate",
                         frame=int(t))
    xyz = np.where(missing[None], np.nan, xyz)
    file_tm3 = np.transpose(xyz, (2, 1, 0)) * METRES_PER_C3D_UNIT[units.lower()]
    world = file_tm3 @ WORLD_FROM_FILE[up_used].T
    far = np.abs(np.nan_to_num(world)) > MAX_POSITION_M
    if far.any():
        t, m, _ = np.argwhere(far)[0]
        raise InputError(source, f"marker {labels[m]} is {np.abs(world[t, m]).max():.3g} m "
                                 f"from the origin, beyond any capture ({MAX_POSITION_M:g} m; "
                                 f"POINT:UNITS says {units})", frame=int(t))
    if not rate <= MAX_FPS:
        raise InputError(source, f"a rate of {rate:g} Hz is beyond any capture ({MAX_FPS:g})")
    track = MarkerTrack(tuple(labels), world, rate, source)
    info = C3dInfo(units=units, up_axis_file=up_file, up_axis_used=up_used,
                   duplicate_labels=tuple(duplicates), dropped_labels=tuple(dropped),
                   first_frame=first0 + 1, point_rate_hz=rate)
    return track, info


def _normalise_up(source: str, up: str | None) -> str | None:
    if up is None:
        return None
    value = str(up).strip().lower().lstrip("+")
    if value not in WORLD_FROM_FILE:
        raise InputError(source, f"up must be 'y' or 'z', got {up!r}")
    return value


def _strings(group: dict, name: str) -> list[str] | None:
    entry = group.get(name)
    if not isinstance(entry, dict) or "value" not in entry:
        return None
    value = entry["value"]
    if isinstance(value, str):
        return [value]
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        return list(value)
    return None


def _numbers(group: dict, name: str) -> np.ndarray | None:
    entry = group.get(name)
    if not isinstance(entry, dict) or "value" not in entry:
        return None
    try:
        value = np.asarray(entry["value"], dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return None
    return value


def _point_rate(source: str, header_rate: float, point: dict) -> float:
    if np.isfinite(header_rate) and header_rate > 0:
        return header_rate
    param = _numbers(point, "RATE")
    if param is not None and param.size and np.isfinite(param[0]) and param[0] > 0:
        return float(param[0])
    raise InputError(source, f"no valid point frame rate (header {header_rate})")


def _units(source: str, point: dict) -> str:
    value = _strings(point, "UNITS")
    if not value or not value[0].strip():
        raise InputError(source, "POINT:UNITS is missing; expected mm, cm or m")
    units = value[0].strip()
    if units.lower() not in METRES_PER_C3D_UNIT:
        raise InputError(source, f"POINT:UNITS is {units!r}; expected mm, cm or m")
    return units


def _up_from_screen(source: str, point: dict) -> str | None:
    value = _strings(point, "Y_SCREEN")
    if not value or not value[0].strip():
        return None
    text = value[0].strip().upper()
    match = re.fullmatch(r"([+-]?)([XYZ])", text)
    if match is None:
        raise InputError(source, f"POINT:Y_SCREEN is {value[0]!r}; expected +X, +Y or +Z")
    sign, axis = match.groups()
    axis = axis.lower()
    if sign == "-" or axis not in WORLD_FROM_FILE:
        raise InputError(source, f"POINT:Y_SCREEN is {text!r}: only +Y up and +Z up files "
                                 "are supported")
    return axis


def _point_labels(point: dict, num_markers: int) -> list[str]:
    """POINT:LABELS, LABELS2, LABELS3 ... (files with more than 255 markers), padded with ''."""
    labels = list(_strings(point, "LABELS") or [])
    n = 2
    while len(labels) < num_markers and f"LABELS{n}" in point:
        labels += _strings(point, f"LABELS{n}") or []
        n += 1
    labels = labels[:num_markers]
    return labels + [""] * (num_markers - len(labels))


def strip_label(raw: str) -> str:
    """``"TakeoMonday:LANK "`` -> ``"LANK"``: drop the subject prefix and whitespace."""
    return raw.rpartition(":")[2].strip()


def _select_labels(raw_labels: list[str]) -> tuple[list[int], list[str], list[str], list[str]]:
    """Columns to keep, their labels, dropped duplicate labels, dropped unlabelled raw labels."""
    stripped = [strip_label(r) for r in raw_labels]
    present = set(stripped)
    keep: list[int] = []
    labels: list[str] = []
    duplicates: list[str] = []
    dropped: list[str] = []
    for column, (raw, label) in enumerate(zip(raw_labels, stripped)):
        if not label or _AUTO_LABEL.match(label):
            dropped.append(raw.strip())
            continue
        suffixed = _SUFFIXED_DUPLICATE.match(label)
        if label in labels or (suffixed is not None and suffixed.group(1) in present):
            duplicates.append(label)
            continue
        keep.append(column)
        labels.append(label)
    return keep, labels, duplicates, dropped


# --------------------------------------------------------------------------------------------
# Writing


def write_c3d(path: str | os.PathLike, track: MarkerTrack, units: str = "mm",
              up: str = "z") -> None:
    """Write a marker track as a float C3D that `read_c3d` reads back to the same track.

    Coordinates are converted from the world frame to the file axes of ``up`` (``"y"`` or
    ``"z"``) and to ``units`` (mm, cm or m), stored as float32. ``POINT:UNITS``,
    ``POINT:X_SCREEN`` and ``POINT:Y_SCREEN`` are written. Missing markers are written as
    (0, 0, 0) with residual -1; observed ones with residual 0. Written to a temporary file in
    the same folder, then moved into place. ValueError for a bad ``units`` or ``up``.
    """
    units_key = str(units).strip().lower()
    if units_key not in METRES_PER_C3D_UNIT:
        raise ValueError(f"units must be one of {sorted(METRES_PER_C3D_UNIT)}, got {units!r}")
    up_key = str(up).strip().lower().lstrip("+")
    if up_key not in WORLD_FROM_FILE:
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    target = Path(os.fspath(path))

    world = track.positions_world_m                         # (T, M, 3)
    file_xyz = world @ WORLD_FROM_FILE[up_key] / METRES_PER_C3D_UNIT[units_key]
    missing = np.any(np.isnan(file_xyz), axis=-1)           # (T, M)
    num_frames, num_markers = missing.shape
    points = np.zeros((4, num_markers, num_frames))
    points[:3] = np.where(missing[..., None], 0.0, file_xyz).transpose(2, 1, 0)
    points[3] = 1.0
    residuals = np.where(missing, -1.0, 0.0).T[None]         # (1, M, T)

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([track.fps])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(track.labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units_key]
    x_screen, y_screen = SCREEN_AXES_FOR_UP[up_key]
    c3d.add_parameter("POINT", "X_SCREEN", x_screen)
    c3d.add_parameter("POINT", "Y_SCREEN", y_screen)
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {
        "residuals": residuals,
        "camera_masks": np.zeros((7, num_markers, num_frames), dtype=bool)}

    # ezc3d appends ".c3d" to a path that lacks it, so the temporary name ends in .c3d.
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp.c3d",
                               dir=target.parent if str(target.parent) else ".")
    os.close(fd)
    try:
        c3d.write(tmp)
        # ezc3d does not report a failed write (a full disk leaves a file cut short): the
        # file must at least hold its float frames
        data_bytes = 4 * 4 * num_markers * num_frames
        written = os.path.getsize(tmp)
        if written < data_bytes + 512:
            raise OSError(f"the C3D was cut short at {written} bytes (its frames alone take "
                          f"{data_bytes}): the disk may be full")
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
