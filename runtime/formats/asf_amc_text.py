"""What Acclaim ASF and AMC files share: the files' own content as types (`AsfSkeleton`,
`AmcMotion`, in the files' units) and the reading of their text.

Parsing
    Bytes are read as latin-1 (HDM05 headers hold a ``\\xfc``). CRLF, LF and lone CR all end
    lines; if a file only parses with its lone CRs read as spaces instead, that reading is
    used. ``#`` starts a comment; in an ASF, commas and parentheses are whitespace (Acclaim
    spec). Any malformed input raises `solver.errors.InputError` naming the file and 1-based
    line, and nothing else escapes `read_asf` / `read_amc`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.formats.source import read_source_text_bytes
from solver.errors import InputError

__all__ = ["AsfBone", "AsfSkeleton", "AmcMotion", "ROOT_CHANNELS", "read_latin1_text",
           "parse_lines", "last_line", "asf_number", "asf_numbers", "axis_order"]

#: The root's channels in an AMC line and an ASF ``:root order``.
ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ``begin ... end`` block of ``:bonedata``.

    direction : (3,) unit vector of the bone in the global rest frame, as written (files give
        it to ~6 digits; one that is not unit to 1e-4 is normalised)
    length : in ASF length units
    axis_deg : (3,) the ``axis`` angles in degrees (converted if ``:units angle rad``), one per
        letter of ``axis_order``
    axis_order : e.g. ``"XYZ"``: the first letter is applied first (``C = Rz Ry Rx``)
    dofs : subset of ``("rx", "ry", "rz")`` in file order (the AMC value order)
    parent : ``"root"`` or the parent bone's name, from ``:hierarchy``
    """

    name: str
    direction: np.ndarray
    length: float
    axis_deg: np.ndarray
    axis_order: str
    dofs: tuple[str, ...]
    parent: str


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """An ASF file.

    unit_m : metres per ASF length unit (``0.0254 / length``)
    angle_unit : ``"deg"`` or ``"rad"``, for the AMC values
    root_order : the root's AMC channel order, upper case, e.g. ``("TX", ..., "RZ")``
    root_axis_order : the rotation order of ``root_orientation`` (first letter applied first)
    root_position : (3,) ASF length units
    root_orientation : (3,) degrees (converted if ``:units angle rad``)
    bones : depth-first order of ``:hierarchy`` (every parent before its children)
    source : the file, for messages
    """

    name: str
    unit_m: float
    angle_unit: str
    root_order: tuple[str, ...]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: tuple[AsfBone, ...]
    source: str

    def bone(self, name: str) -> AsfBone:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"{self.source} has no bone {name!r}")

    def children(self, name: str) -> list[str]:
        """Names of the bones whose parent is ``name`` (``"root"`` or a bone), in order."""
        return [b.name for b in self.bones if b.parent == name]


@dataclass(frozen=True, eq=False)
class AmcMotion:
    """An AMC file.

    frame_numbers : (T,) int, as written in the file (1-based, consecutive)
    values : bone name -> (T, ndof) raw numbers in the bone's dof order; ``"root"`` -> (T, 6)
        in the ASF's ``root_order``. Bones without dofs are absent.
    angle_unit : ``"deg"``/``"rad"`` if the header says ``:DEGREES``/``:RADIANS``, else None
        (the ASF's unit applies)
    source : the file, for messages
    """

    frame_numbers: np.ndarray
    values: dict[str, np.ndarray]
    angle_unit: str | None = None
    source: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.frame_numbers.shape[0])



def read_latin1_text(path) -> tuple[str, str]:
    """(text with CRLF -> LF, source name); unreadable paths become InputError."""
    source = str(path)
    data = read_source_text_bytes(path, "ASF/AMC file")
    return data.decode("latin-1").replace("\r\n", "\n"), source


def parse_lines(text: str, parse):
    """Run ``parse(lines)`` with lone CRs as line ends; if that fails and the text has lone
    CRs, try again with them read as spaces (a stray CR inside a line), keeping the first
    error if the second reading fails too."""
    try:
        return parse(text.replace("\r", "\n").split("\n"))
    except InputError as exc:
        if "\r" not in text:
            raise
        first = exc
    try:
        return parse(text.replace("\r", " ").split("\n"))
    except InputError:
        raise first from None


def last_line(lines: list[str]) -> int:
    """1-based number of the last line (a final line end does not start another)."""
    return max(1, len(lines) - (len(lines) > 1 and lines[-1] == ""))


def asf_number(token: str, source: str, line: int, what: str, allow_inf: bool = False) -> float:
    if "_" not in token:
        try:
            value = float(token)
        except ValueError:
            pass
        else:
            if math.isfinite(value) or (allow_inf and math.isinf(value)):
                return value
    raise InputError(source, f"{what}: expected a number, got {token!r}", line=line)


def asf_numbers(tokens: list[str], count: int, source: str, line: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise InputError(source, f"{what}: expected {count} numbers, got {len(tokens)}",
                         line=line)
    return np.array([asf_number(t, source, line, what) for t in tokens])


def axis_order(token: str, source: str, line: int, what: str) -> str:
    order = token.upper()
    if len(order) != 3 or set(order) != set("XYZ"):
        raise InputError(source, f"{what}: expected an axis order such as XYZ, got {token!r}",
                         line=line)
    return order

