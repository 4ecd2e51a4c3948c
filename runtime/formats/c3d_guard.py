"""Checks of a C3D file's bytes before ezc3d sees them: ezc3d crashes on some malformed files.

ezc3d 1.7.2 crashes the process (segfault or abort), rather than raising, on some malformed
files found by fuzzing: a corrupted dimension count, an empty parameter it reads element 0 of
(``POINT:USED``, ``POINT:FRAMES``, ``POINT:SCALE``, ``ROTATION:RATIO`` ...), a lower-case
``ANALOG:sCALE`` (names are case-sensitive, so the mandatory one is empty), fewer
``ANALOG:SCALE``/``OFFSET`` entries than channels, a negative ``ROTATION:RATIO``. So
`check_c3d_bytes` walks the 512-byte header and every parameter record in Python with the
record rules ezc3d follows (`_check_structure`), and checks the values ezc3d trusts
(`_check_consistency`: indexed parameters present, point/analog/rotation counts that fit in
the file). This costs well under a millisecond per file. Files with rotation data
(``ROTATION:USED`` > 0) are refused: `runtime.formats.c3d` is a marker reader. A check that
fails is one `InputError` naming the file.

This parser follows one pinned ezc3d's rules (issue 21 asks whether it must stay: reading in a
child process instead would turn a crash into an error too, at the cost of a process per file;
not measured yet).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from solver.errors import InputError

__all__ = ["check_c3d_bytes"]

_BLOCK = 512
_HEADER_KEY = 0x50
#: Processor type byte of the parameter section -> byte order of its integers.
_BYTE_ORDER = {84: "<", 85: "<", 86: ">"}  # Intel, DEC (VAX), MIPS (SGI)
_PARAM_TYPES = {-1: 1, 1: 1, 2: 2, 4: 4}    # type code -> bytes per element
_MAX_DIMENSIONS = 7


def check_c3d_bytes(source: str, raw: bytes) -> None:
    """InputError naming ``source`` unless the C3D bytes ``raw`` are safe to give ezc3d
    (module docstring)."""
    _check_structure(source, raw)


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
