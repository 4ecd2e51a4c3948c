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

Robustness: ezc3d 1.7.2 crashes the process (segfault or abort), rather than raising, on some
malformed files found by fuzzing: a corrupted dimension count, an empty parameter it reads
element 0 of (``POINT:USED``, ``POINT:FRAMES``, ``POINT:SCALE``, ``ROTATION:RATIO`` ...), a
lower-case ``ANALOG:sCALE`` (names are case-sensitive, so the mandatory one is empty), fewer
``ANALOG:SCALE``/``OFFSET`` entries than channels, a negative ``ROTATION:RATIO``. So before
ezc3d sees a file, `_check_structure` walks the 512-byte header and every parameter record in
Python with the record rules ezc3d follows, and `_check_consistency` checks the values ezc3d
trusts (indexed parameters present, point/analog/rotation counts that fit in the file).
This costs well under a millisecond per file. Files with rotation data (``ROTATION:USED`` > 0)
are refused: this is a marker reader. Every exception ezc3d raises is wrapped in `InputError`.
"""

from __future__ import annotations

import os
import re
import struct
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import ezc3d
import numpy as np

from runtime.markers import MarkerTrack
from solver.conventions import METRES_PER_CM, METRES_PER_MM
from runtime.formats.source import read_source_bytes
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

_BLOCK = 512
_HEADER_KEY = 0x50
#: Processor type byte of the parameter section -> byte order of its integers.
_BYTE_ORDER = {84: "<", 85: "<", 86: ">"}  # Intel, DEC (VAX), MIPS (SGI)
_PARAM_TYPES = {-1: 1, 1: 1, 2: 2, 4: 4}    # type code -> bytes per element
_MAX_DIMENSIONS = 7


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
    _check_structure(source, raw)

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
# Checks before ezc3d (ezc3d segfaults or aborts on some malformed files)


@dataclass(frozen=True)
class _Param:
    ptype: int                 # -1 char, 1 byte, 2 int16, 4 float
    dims: tuple[int, ...]
    data_at: int               # byte offset of the first element
    count: int                 # number of elements


class _Sections:
    """The header words and parameter records of a C3D, as `_check_structure` found them."""

    def __init__(self, raw: bytes, processor: int, params: dict[tuple[str, str], _Param]):
        self.raw = raw
        self.processor = processor
        self.params = params
        self._i16 = struct.Struct(_BYTE_ORDER[processor] + "h")
        self._u16 = struct.Struct(_BYTE_ORDER[processor] + "H")

    def word(self, index: int) -> int:
        """Header word ``index`` (1-based, as in the C3D manual), unsigned."""
        return self._u16.unpack_from(self.raw, 2 * (index - 1))[0]

    def header_float(self, index: int) -> float:
        return self.float_at(2 * (index - 1))

    def float_at(self, at: int) -> float:
        b = self.raw[at:at + 4]
        if self.processor == 85:   # DEC: swap the 16-bit halves, exponent - 2 (as ezc3d does)
            b = bytes((b[2], b[3], b[0], b[1] - 1 if b[1] else b[1]))
            return struct.unpack("<f", b)[0]
        return struct.unpack(_BYTE_ORDER[self.processor] + "f", b)[0]

    def first_value(self, group: str, name: str) -> float | None:
        """The first element of a numeric parameter, None if absent, empty or character."""
        p = self.params.get((group, name))
        if p is None or p.count == 0 or p.ptype == -1:
            return None
        if p.ptype == 1:
            v = self.raw[p.data_at]
            return float(v - 256 if v > 127 else v)
        if p.ptype == 2:
            return float(self._i16.unpack_from(self.raw, p.data_at)[0])
        return float(self.float_at(p.data_at))

    def total_count(self, group: str, name: str) -> int:
        """Elements of NAME, NAME2, NAME3 ... (ezc3d concatenates them)."""
        total, n, key = 0, 2, name
        while (group, key) in self.params:
            total += self.params[(group, key)].count
            key = f"{name}{n}"
            n += 1
        return total


#: Parameters ezc3d reads element 0 of without checking (an empty one is a segfault).
_INDEXED_PARAMS = {
    ("POINT", "USED"): 1, ("POINT", "FRAMES"): 1, ("POINT", "RATE"): 1, ("POINT", "SCALE"): 1,
    ("POINT", "DATA_START"): 1, ("ANALOG", "USED"): 1, ("ANALOG", "RATE"): 1,
    ("ANALOG", "GEN_SCALE"): 1, ("ROTATION", "USED"): 1, ("ROTATION", "DATA_START"): 1,
    ("ROTATION", "RATIO"): 1, ("ROTATION", "RATE"): 1, ("FORCE_PLATFORM", "USED"): 1,
    ("TRIAL", "ACTUAL_START_FIELD"): 2, ("TRIAL", "ACTUAL_END_FIELD"): 2,
}


def _check_structure(source: str, raw: bytes) -> _Sections:
    """Reject files whose header or parameter records ezc3d could misread.

    Follows the C3D record layout: header block 1 (byte 0 = parameter block number, byte 1 =
    0x50); the parameter section starts with 4 bytes (.., .., block count, processor type
    84/85/86), then records ``int8 nchar, int8 id, name, uint16 offset-to-next`` followed for a
    group by ``int8 ndesc, desc`` and for a parameter by ``int8 type, int8 ndims, uint8
    dims[ndims], data, int8 ndesc, desc``. Every record must lie inside the file, have a
    known type, 0..7 dimensions (at least one for character data) and a data size that fits
    before the next record.
    """
    size = len(raw)
    if size == 0:
        raise InputError(source, "file is empty")
    if size < _BLOCK:
        raise InputError(source, f"not a C3D file: {size} bytes, shorter than the 512-byte header")
    if raw[1] != _HEADER_KEY:
        raise InputError(source, f"not a C3D file: header byte 2 is 0x{raw[1]:02x}, "
                                 "expected 0x50")
    param_block = raw[0]
    start = (param_block - 1) * _BLOCK
    if param_block < 2 or start + 4 > size:
        raise InputError(source, f"not a C3D file: parameter block {param_block} is outside "
                                 f"the file ({size} bytes)")
    processor = raw[start + 3]
    if processor not in _BYTE_ORDER:
        raise InputError(source, f"not a C3D file: unknown processor type {processor} "
                                 "(expected 84, 85 or 86)")
    u16 = struct.Struct(_BYTE_ORDER[processor] + "H")

    def s8(at: int) -> int:
        return raw[at] - 256 if raw[at] > 127 else raw[at]

    def fail(at: int, what: str) -> InputError:
        return InputError(source, f"malformed C3D parameter section at byte {at}: {what}")

    group_names: dict[int, str] = {}
    records: list[tuple[int, str, _Param]] = []
    pos = start + 4  # where every writer puts the first record (ezc3d insists on it)
    while True:
        if pos + 2 > size:
            raise fail(pos, "the parameter section runs past the end of the file")
        nchar = s8(pos)
        if nchar == 0:
            break
        ident = s8(pos + 1)
        if ident == 0:
            raise fail(pos, "record with group id 0")
        off_at = pos + 2 + abs(nchar)
        if off_at + 2 > size:
            raise fail(pos, "record runs past the end of the file")
        name_bytes = raw[pos + 2:off_at]
        if any(b < 0x20 or b > 0x7E for b in name_bytes):
            raise fail(pos, f"non-printable record name {name_bytes!r}")
        name = name_bytes.decode("ascii")  # ezc3d matches names case-sensitively
        offset = u16.unpack_from(raw, off_at)[0]
        body = off_at + 2
        if ident < 0:
            if body + 1 > size:
                raise fail(pos, "group record runs past the end of the file")
            desc_at = body
            group_names[-ident] = name
        else:
            if body + 2 > size:
                raise fail(pos, "parameter record runs past the end of the file")
            ptype = s8(body)
            if ptype not in _PARAM_TYPES:
                raise fail(body, f"parameter {name} has unknown type {ptype}")
            ndims = s8(body + 1)
            if not 0 <= ndims <= _MAX_DIMENSIONS or (ptype == -1 and ndims == 0):
                raise fail(body + 1, f"parameter {name} has {ndims} dimensions")
            dims_at = body + 2
            if dims_at + ndims > size:
                raise fail(pos, "parameter record runs past the end of the file")
            dims = tuple(raw[dims_at:dims_at + ndims])
            count = 1
            for d in dims:
                count *= d
            data_at = dims_at + ndims
            desc_at = data_at + count * _PARAM_TYPES[ptype]
            records.append((ident, name, _Param(ptype, dims, data_at,
                                                count // dims[0] if ptype == -1 and dims[0]
                                                else (0 if ptype == -1 else count))))
        if desc_at + 1 > size:
            raise fail(pos, f"record {name} runs past the end of the file")
        desc_len = s8(desc_at)
        if desc_len < 0:
            raise fail(desc_at, f"record {name} has a negative description length")
        end = desc_at + 1 + desc_len
        if end > size:
            raise fail(pos, f"record {name} runs past the end of the file")
        if offset == 0:
            break
        nxt = off_at + offset
        if nxt < end:
            raise fail(off_at, f"record {name}: next-record offset {offset} points inside it")
        pos = nxt
    params: dict[tuple[str, str], _Param] = {}
    for ident, name, param in records:
        if ident not in group_names:
            raise InputError(source, f"malformed C3D parameter section: parameter {name} "
                                     f"belongs to undefined group {ident}")
        params[(group_names[ident], name)] = param  # a repeated name: ezc3d keeps the last
    sections = _Sections(raw, processor, params)
    _check_consistency(source, sections)
    return sections


def _check_consistency(source: str, sec: _Sections) -> None:
    """Parameter values ezc3d trusts: indexed ones present, counts that fit in the file."""
    if not any(group == "POINT" for group, _ in sec.params):
        raise InputError(source, "not a marker C3D: no POINT parameter group")
    for (group, name), need in _INDEXED_PARAMS.items():
        p = sec.params.get((group, name))
        if p is not None and (p.ptype == -1 or p.count < need):
            raise InputError(source, f"malformed C3D: parameter {group}:{name} is "
                                     f"{'text' if p.ptype == -1 else 'empty'}")

    def value(group: str, name: str, default: float) -> float:
        v = sec.first_value(group, name)
        return default if v is None else v

    size = len(sec.raw)
    points = value("POINT", "USED", sec.word(2))
    if not points >= 1:
        raise InputError(source, f"no 3D points in the file (POINT:USED = {points:g})")
    scale = value("POINT", "SCALE", sec.header_float(7))
    word_bytes = 4 if scale < 0 else 2
    data_block = value("POINT", "DATA_START", sec.word(9))
    data_at = (int(data_block) - 1) * _BLOCK if np.isfinite(data_block) else -1
    if not 0 < data_at <= size:
        raise InputError(source, f"malformed C3D: point data block {data_block:g} is outside "
                                 f"the file ({size} bytes)")
    available = size - data_at
    if points * 4 * word_bytes > available:
        raise InputError(source, f"malformed C3D: {points:g} points per frame do not fit in "
                                 "the file")
    point_rate = value("POINT", "RATE", sec.header_float(11))
    analogs = value("ANALOG", "USED", 0.0)
    analog_rate = value("ANALOG", "RATE", 0.0)
    if not (np.isfinite(point_rate) and point_rate >= 0 and np.isfinite(analog_rate)
            and analogs >= 0):
        raise InputError(source, "malformed C3D: bad POINT:RATE, ANALOG:RATE or ANALOG:USED")
    subframes = analog_rate / point_rate if point_rate > 0 else 0.0
    if not 0 <= subframes * max(analogs, 1) * word_bytes <= available:
        raise InputError(source, f"malformed C3D: {analogs:g} analog channels at "
                                 f"{subframes:g} samples per frame do not fit in the file")
    if analogs > 0:
        for name in ("SCALE", "OFFSET"):
            if sec.total_count("ANALOG", name) < analogs:
                raise InputError(source, f"malformed C3D: ANALOG:{name} has fewer entries "
                                         f"than the {analogs:g} analog channels")
    frames = value("POINT", "FRAMES", 0.0)
    if sec.params.get(("POINT", "FRAMES"), _Param(2, (), 0, 0)).ptype == 2 and frames < 0:
        frames += 65536                      # int16 frame counts above 32767 wrap
    if frames == 0:
        frames = sec.word(5) - sec.word(4) + 1
    frame_bytes = 4 * points * word_bytes
    if not 0 <= frames * frame_bytes <= available:
        raise InputError(source, f"truncated or malformed: {frames:g} frames of {points:g} "
                                 f"points need {frames * frame_bytes:g} bytes, the file has "
                                 f"{available} after the parameters",
                         frame=int(available // frame_bytes) if frames > 0 else None)
    if any(group == "ROTATION" for group, _ in sec.params):
        rotations = value("ROTATION", "USED", 0.0)
        if rotations != 0:
            raise InputError(source, f"rotation data (ROTATION:USED = {rotations:g}) is not "
                                     "supported; only marker C3D files are")
        ratio = sec.first_value("ROTATION", "RATIO")
        if ratio is None:
            rate = value("ROTATION", "RATE", 0.0)
            ratio = rate / point_rate if point_rate > 0 else 0.0
        if not 0 <= ratio * max(frames, 1) <= len(sec.raw):   # ezc3d allocates ratio*frames
            raise InputError(source, f"malformed C3D: ROTATION ratio {ratio:g}")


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
