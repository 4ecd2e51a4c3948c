"""Acclaim ASF (skeleton) and AMC (motion) files, as CMU and HDM05 publish them.

`read_asf` and `read_amc` keep the files' own numbers (ASF length units, degrees or radians);
`skeleton_from_asf` and `motion_from_asf_amc` convert to the project's `Skeleton`/`Motion` in
the world convention (Y up, metres; ``metres per ASF unit = 0.0254 / (:units length)``, so
``length 0.45`` gives `solver.conventions.METRES_PER_CMU_ASF_UNIT`).

Geometry (Acclaim; see the shared data README)
    ``axis a1 a2 a3 ORDER``: C is the rotation with the first listed axis applied first, so
    ``axis ax ay az XYZ`` is ``C = Rz(az) Ry(ay) Rx(ax)``. The dofs work the same way: the
    first listed is applied first (``dof rx ry rz`` -> ``M = Rz Ry Rx``), and so do the
    rotations in the root's ``order`` (about fixed, global axes). A bone's global rotation is
    ``G = G_parent C M C^-1``; it starts at its parent's end and ends at
    ``start + G direction length``. The root has ``G = C_root M_root C_root^-1`` with
    ``C_root`` from ``orientation`` in the ``axis`` order, at ``(TX, TY, TZ) + position``.
Conversion to a joint tree (BVH style, world-aligned rest frames)
    Joint 0 is the root; every bone becomes a joint at the bone's *start*, with local rotation
    ``C M C^-1`` and offset = the parent bone's ``direction * length`` (zero for children of
    the root), so each child starts at the true end of its parent bone. A leaf bone's tip is
    its joint's end site. Joint names follow the converted CMU BVHs (`BVH_JOINT_NAMES`), in the
    depth-first order of ``:hierarchy``, which is the order of the shared cmu31 BVH files.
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
from pathlib import Path

import numpy as np

from solver.conventions import METRES_PER_INCH
from runtime.formats.source import read_source_text_bytes
from solver.errors import InputError
from solver.rotations import matrix_from_euler
from solver.skeleton import Motion, Skeleton

__all__ = [
    "AsfBone", "AsfSkeleton", "AmcMotion", "BVH_JOINT_NAMES", "read_asf", "read_amc",
    "skeleton_from_asf", "motion_from_asf_amc", "find_asf_for_amc", "load_asf_amc_motion",
    "bvh_template_from_asf", "bvh_from_asf_amc",
]

#: ASF bone name -> joint name in the converted CMU BVHs (Bruce Hahne's MotionBuilder-friendly
#: names, with ``LeftHandIndex1`` for the fingers). Bones not listed keep their ASF name.
BVH_JOINT_NAMES: dict[str, str] = {"root": "Hips"}
for _side, _long, _short in (("l", "Left", "L"), ("r", "Right", "R")):
    BVH_JOINT_NAMES.update({
        f"{_side}hipjoint": f"{_short}HipJoint", f"{_side}femur": f"{_long}UpLeg",
        f"{_side}tibia": f"{_long}Leg", f"{_side}foot": f"{_long}Foot",
        f"{_side}toes": f"{_long}ToeBase", f"{_side}clavicle": f"{_long}Shoulder",
        f"{_side}humerus": f"{_long}Arm", f"{_side}radius": f"{_long}ForeArm",
        f"{_side}wrist": f"{_long}Hand", f"{_side}hand": f"{_long}FingerBase",
        f"{_side}fingers": f"{_long}HandIndex1", f"{_side}thumb": f"{_short}Thumb",
    })
BVH_JOINT_NAMES.update({"lowerback": "LowerBack", "upperback": "Spine", "thorax": "Spine1",
                        "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head"})
del _side, _long, _short

_ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")
_ROTATION_DOFS = ("rx", "ry", "rz")
_ASF_WHITESPACE = str.maketrans({",": " ", "(": " ", ")": " "})
_MAX_FRAME_NUMBER = 2 ** 62
#: A bone direction whose norm is within this of 1 is a unit vector written to file precision
#: and is kept as written (as the shared converted BVHs do); others are normalised.
_UNIT_TOLERANCE = 1e-4
_BVH_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
                      "Xrotation")
_BVH_JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")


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


# ---------------------------------------------------------------------------------------------
# Reading text


def _read_text(path) -> tuple[str, str]:
    """(text with CRLF -> LF, source name); unreadable paths become InputError."""
    source = str(path)
    data = read_source_text_bytes(path, "ASF/AMC file")
    return data.decode("latin-1").replace("\r\n", "\n"), source


def _parse_lines(text: str, parse):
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


def _last_line(lines: list[str]) -> int:
    """1-based number of the last line (a final line end does not start another)."""
    return max(1, len(lines) - (len(lines) > 1 and lines[-1] == ""))


def _number(token: str, source: str, line: int, what: str, allow_inf: bool = False) -> float:
    if "_" not in token:
        try:
            value = float(token)
        except ValueError:
            pass
        else:
            if math.isfinite(value) or (allow_inf and math.isinf(value)):
                return value
    raise InputError(source, f"{what}: expected a number, got {token!r}", line=line)


def _numbers(tokens: list[str], count: int, source: str, line: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise InputError(source, f"{what}: expected {count} numbers, got {len(tokens)}",
                         line=line)
    return np.array([_number(t, source, line, what) for t in tokens])


def _axis_order(token: str, source: str, line: int, what: str) -> str:
    order = token.upper()
    if len(order) != 3 or set(order) != set("XYZ"):
        raise InputError(source, f"{what}: expected an axis order such as XYZ, got {token!r}",
                         line=line)
    return order


# ---------------------------------------------------------------------------------------------
# ASF


def read_asf(path) -> AsfSkeleton:
    """Parse an ASF skeleton file. Raises InputError (file and line) on any malformed input."""
    text, source = _read_text(path)
    return _parse_lines(text, lambda lines: _parse_asf(lines, source))


class _BoneBlock:
    def __init__(self, line: int):
        self.line = line
        self.fields: dict[str, object] = {}
        self.limits: list[float] | None = None
        self.limits_line = line


def _parse_asf(lines: list[str], source: str) -> AsfSkeleton:
    eof = _last_line(lines)
    name = ""
    length_unit = 1.0
    angle_unit = "deg"
    root: dict[str, object] = {}
    root_line = None
    blocks: list[_BoneBlock] = []
    hierarchy: list[tuple[int, list[str]]] = []
    hierarchy_line = None
    section = None
    block: _BoneBlock | None = None       # open :bonedata begin ... end
    in_limits = False
    hier_state = "before"                  # "before" begin, "in", "after" end

    for lineno, raw in enumerate(lines, 1):
        text = raw.split("#", 1)[0]
        tokens = text.translate(_ASF_WHITESPACE).split()
        if not tokens:
            continue
        head = tokens[0]
        if head.startswith(":"):
            if block is not None:
                raise InputError(source, f"{head} inside the bone block begun at line "
                                 f"{block.line} (missing 'end')", line=lineno)
            if section == "hierarchy" and hier_state == "in":
                raise InputError(source, f"{head} inside :hierarchy (missing 'end')",
                                 line=lineno)
            keyword = head.lower()
            if keyword == ":name":
                name = text.strip()[len(head):].strip()
                section = None
                continue
            if keyword in (":version", ":namespace"):
                section = None
                continue
            if len(tokens) > 1 and keyword in (":units", ":root", ":bonedata", ":hierarchy"):
                raise InputError(source, f"unexpected text after {head}: "
                                 f"{' '.join(tokens[1:])!r}", line=lineno)
            if keyword == ":units":
                section = "units"
            elif keyword == ":documentation":
                section = "skip"
            elif keyword == ":root":
                if root_line is not None:
                    raise InputError(source, f"second :root (the first is at line "
                                     f"{root_line})", line=lineno)
                section, root_line = "root", lineno
            elif keyword == ":bonedata":
                section = "bonedata"
            elif keyword == ":hierarchy":
                if hierarchy_line is not None:
                    raise InputError(source, f"second :hierarchy (the first is at line "
                                     f"{hierarchy_line})", line=lineno)
                section, hierarchy_line, hier_state = "hierarchy", lineno, "before"
            else:                          # e.g. :skin: not needed here
                section = "skip"
            continue

        key = head.lower()
        if section is None:
            raise InputError(source, f"expected a ':keyword' line, got {head!r}", line=lineno)
        if section == "skip":
            continue
        if section == "units":
            if len(tokens) != 2:
                raise InputError(source, f":units: expected 'name value', got "
                                 f"{' '.join(tokens)!r}", line=lineno)
            if key == "length":
                length_unit = _number(tokens[1], source, lineno, ":units length")
                if length_unit <= 0:
                    raise InputError(source, f":units length must be positive, got "
                                     f"{tokens[1]}", line=lineno)
            elif key == "angle":
                angle_unit = tokens[1].lower()
                if angle_unit not in ("deg", "rad"):
                    raise InputError(source, f":units angle must be deg or rad, got "
                                     f"{tokens[1]!r}", line=lineno)
            elif key == "mass":
                _number(tokens[1], source, lineno, ":units mass")
            continue                        # other unit names do not matter here
        if section == "root":
            _root_entry(root, key, tokens, source, lineno)
            continue
        if section == "bonedata":
            if key == "begin" and len(tokens) == 1:
                if block is not None:
                    raise InputError(source, f"'begin' inside the bone block begun at line "
                                     f"{block.line} (missing 'end')", line=lineno)
                block, in_limits = _BoneBlock(lineno), False
            elif key == "end" and len(tokens) == 1:
                if block is None:
                    raise InputError(source, "'end' without 'begin'", line=lineno)
                blocks.append(block)
                block = None
            elif block is None:
                raise InputError(source, f"expected 'begin' of a bone block, got {head!r}",
                                 line=lineno)
            elif in_limits and _looks_numeric(head):
                block.limits.extend(_number(t, source, lineno, "limits", allow_inf=True)
                                    for t in tokens)
            else:
                in_limits = _bone_entry(block, key, tokens, source, lineno)
            continue
        if section == "hierarchy":
            if key == "begin" and len(tokens) == 1 and hier_state == "before":
                hier_state = "in"
            elif key == "end" and len(tokens) == 1 and hier_state == "in":
                hier_state = "after"
            elif hier_state != "in":
                raise InputError(source, f":hierarchy: expected 'begin' ... 'end', got "
                                 f"{head!r}", line=lineno)
            elif len(tokens) < 2:
                raise InputError(source, f":hierarchy: expected a parent and its children, "
                                 f"got only {head!r}", line=lineno)
            else:
                hierarchy.append((lineno, tokens))
            continue

    if block is not None:
        raise InputError(source, f"the bone block begun at line {block.line} has no 'end'",
                         line=eof)
    if section == "hierarchy" and hier_state == "in":
        raise InputError(source, ":hierarchy has no 'end'", line=eof)
    if root_line is None:
        raise InputError(source, "no :root section", line=eof)
    if "order" not in root:
        raise InputError(source, ":root has no 'order'", line=root_line)

    bones = [_finish_bone(b, angle_unit, source) for b in blocks]
    by_name: dict[str, tuple[int, dict]] = {}
    for blk, bone in zip(blocks, bones):
        if bone["name"] in by_name or bone["name"].lower() == "root":
            raise InputError(source, f"duplicate bone name {bone['name']!r}", line=blk.line)
        by_name[bone["name"]] = (blk.line, bone)
    if bones and hierarchy_line is None:
        raise InputError(source, "no :hierarchy section", line=eof)

    children: dict[str, list[str]] = {"root": []}
    parent_of: dict[str, str] = {}
    for lineno, tokens in hierarchy:
        parent = "root" if tokens[0].lower() == "root" else tokens[0]
        if parent != "root" and parent not in by_name:
            raise InputError(source, f":hierarchy names unknown bone {parent!r}", line=lineno)
        for child in tokens[1:]:
            if child not in by_name:
                raise InputError(source, f":hierarchy names unknown bone {child!r}"
                                 + (" (root cannot be a child)" if child.lower() == "root"
                                    else ""), line=lineno)
            if child in parent_of:
                raise InputError(source, f":hierarchy gives bone {child!r} a second parent "
                                 f"{parent!r} (it already has {parent_of[child]!r})",
                                 line=lineno)
            parent_of[child] = parent
            children.setdefault(parent, []).append(child)

    order: list[str] = []
    stack = list(reversed(children["root"]))
    while stack:                            # depth first, children in :hierarchy order
        bone_name = stack.pop()
        order.append(bone_name)
        stack.extend(reversed(children.get(bone_name, [])))
    if len(order) != len(bones):
        reached = set(order)
        for blk, bone in zip(blocks, bones):
            if bone["name"] not in reached:
                raise InputError(source, f"bone {bone['name']!r} is not connected to the "
                                 f"root in :hierarchy", line=blk.line)

    to_deg = 1.0 if angle_unit == "deg" else 180.0 / math.pi
    asf_bones = tuple(AsfBone(parent=parent_of[n], **by_name[n][1]) for n in order)
    for b in asf_bones:
        b.direction.setflags(write=False)
        b.axis_deg.setflags(write=False)
    position = np.asarray(root.get("position", np.zeros(3)), dtype=float)
    orientation = np.asarray(root.get("orientation", np.zeros(3)), dtype=float) * to_deg
    position.setflags(write=False)
    orientation.setflags(write=False)
    return AsfSkeleton(name=name, unit_m=METRES_PER_INCH / length_unit, angle_unit=angle_unit,
                       root_order=root["order"], root_axis_order=root.get("axis", "XYZ"),
                       root_position=position, root_orientation=orientation,
                       bones=asf_bones, source=source)


def _looks_numeric(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _root_entry(root: dict, key: str, tokens: list[str], source: str, line: int) -> None:
    if key in root:
        raise InputError(source, f":root: second {key!r}", line=line)
    if key == "order":
        order = tuple(t.upper() for t in tokens[1:])
        if sorted(order) != sorted(_ROOT_CHANNELS):
            raise InputError(source, f":root order must list each of "
                             f"{' '.join(_ROOT_CHANNELS)} once, got {' '.join(tokens[1:])!r}",
                             line=line)
        root[key] = order
    elif key == "axis":
        if len(tokens) != 2:
            raise InputError(source, ":root axis: expected one axis order such as XYZ",
                             line=line)
        root[key] = _axis_order(tokens[1], source, line, ":root axis")
    elif key in ("position", "orientation"):
        root[key] = _numbers(tokens[1:], 3, source, line, f":root {key}")
    else:
        raise InputError(source, f":root: unknown entry {tokens[0]!r}", line=line)


def _bone_entry(block: _BoneBlock, key: str, tokens: list[str], source: str, line: int
                ) -> bool:
    """Store one line of a bone block; returns whether a ``limits`` list has begun."""
    if key in block.fields or (key == "limits" and block.limits is not None):
        raise InputError(source, f"bone block: second {key!r}", line=line)
    args = tokens[1:]
    if key == "id":
        if len(args) != 1 or not args[0].isdigit() or len(args[0]) > 6:
            raise InputError(source, f"bone id: expected one whole number, got "
                                     f"{' '.join(args)!r}", line=line)
        block.fields[key] = args[0]
    elif key == "name":
        if len(args) != 1:
            raise InputError(source, f"bone name: expected one word, got {' '.join(args)!r}",
                             line=line)
        block.fields[key] = (args[0], line)
    elif key == "direction":
        block.fields[key] = (_numbers(args, 3, source, line, "bone direction"), line)
    elif key == "length":
        value = _numbers(args, 1, source, line, "bone length")[0]
        if value < 0:
            raise InputError(source, f"bone length must not be negative, got {args[0]}",
                             line=line)
        block.fields[key] = value
    elif key == "axis":
        if len(args) != 4:
            raise InputError(source, f"bone axis: expected 3 angles and an order such as XYZ, "
                             f"got {' '.join(args)!r}", line=line)
        block.fields[key] = (_numbers(args[:3], 3, source, line, "bone axis"),
                             _axis_order(args[3], source, line, "bone axis"))
    elif key == "dof":
        dofs = tuple(a.lower() for a in args)
        bad = [a for a in dofs if a not in _ROTATION_DOFS]
        if bad or not dofs or len(set(dofs)) != len(dofs):
            raise InputError(source, f"bone dof: expected distinct rx, ry, rz, got "
                             f"{' '.join(args)!r}" + (" (translation and length dofs are not "
                                                      "supported)" if bad else ""), line=line)
        block.fields[key] = (dofs, line)
    elif key == "limits":
        block.limits = [_number(t, source, line, "limits", allow_inf=True) for t in args]
        block.limits_line = line
        return True
    elif key in ("bodymass", "cofmass"):
        _numbers(args, 1, source, line, f"bone {key}")
        block.fields[key] = True
    else:
        raise InputError(source, f"bone block: unknown entry {tokens[0]!r}", line=line)
    return False


def _finish_bone(block: _BoneBlock, angle_unit: str, source: str) -> dict:
    fields = block.fields
    for key in ("name", "direction", "length", "axis"):
        if key not in fields:
            raise InputError(source, f"the bone block begun here has no {key!r}",
                             line=block.line)
    name, _ = fields["name"]
    direction, direction_line = fields["direction"]
    norm = float(np.linalg.norm(direction))
    if not norm > 1e-12 or not math.isfinite(norm):
        raise InputError(source, f"bone {name!r}: direction must be a non-zero vector",
                         line=direction_line)
    dofs, dof_line = fields.get("dof", ((), block.line))
    if block.limits is not None and len(block.limits) != 2 * len(dofs):
        raise InputError(source, f"bone {name!r}: {len(block.limits)} limit values for "
                         f"{len(dofs)} dofs (expected {2 * len(dofs)})",
                         line=block.limits_line)
    axis, axis_order = fields["axis"]
    to_deg = 1.0 if angle_unit == "deg" else 180.0 / math.pi
    if abs(norm - 1.0) > _UNIT_TOLERANCE:
        direction = direction / norm        # not a unit vector rounded to file precision
    return dict(name=name, direction=direction, length=float(fields["length"]),
                axis_deg=axis * to_deg, axis_order=axis_order, dofs=dofs)


# ---------------------------------------------------------------------------------------------
# AMC


def read_amc(path, asf: AsfSkeleton) -> AmcMotion:
    """Parse an AMC motion file for the given skeleton. Raises InputError (file and line) on
    any malformed input: unknown bones, wrong value counts, non-numbers, frames out of
    sequence, bones missing from a frame, no frames."""
    text, source = _read_text(path)
    return _parse_lines(text, lambda lines: _parse_amc(lines, source, asf))


def _parse_amc(lines: list[str], source: str, asf: AsfSkeleton) -> AmcMotion:
    ndof = {"root": len(asf.root_order)}
    ndof.update((b.name, len(b.dofs)) for b in asf.bones)
    lookup = {n: n for n in ndof}
    lower: dict[str, str | None] = {}
    for n in ndof:                          # case-insensitive fallback where unambiguous
        lower[n.lower()] = None if n.lower() in lower else n
    expected = {n for n, k in ndof.items() if k}
    tokens_of: dict[str, list[str]] = {n: [] for n in expected}
    lines_of: dict[str, list[int]] = {n: [] for n in expected}
    frame_numbers: list[int] = []
    frame_line = 0
    seen: set[str] = set()
    angle_unit = None

    def close_frame():
        if len(seen) != len(expected):
            missing = [n for n in ndof if n in expected and n not in seen]
            raise InputError(source, f"frame {frame_numbers[-1]} has no line for "
                             f"{', '.join(missing)}", line=frame_line)

    for lineno, raw in enumerate(lines, 1):
        if "#" in raw:
            raw = raw.split("#", 1)[0]
        tokens = raw.split()
        if not tokens:
            continue
        head = tokens[0]
        if head[0] == ":":
            if frame_numbers:
                raise InputError(source, f"header line {head!r} after the first frame",
                                 line=lineno)
            keyword = head.upper()
            if keyword == ":DEGREES":
                angle_unit = "deg"
            elif keyword == ":RADIANS":
                angle_unit = "rad"
            continue                        # :FULLY-SPECIFIED and others
        if len(tokens) == 1 and head.isascii() and head.isdigit():
            if frame_numbers:
                close_frame()
            number = int(head)
            if number >= _MAX_FRAME_NUMBER:
                raise InputError(source, f"frame number {head} is too large", line=lineno)
            if frame_numbers and number != frame_numbers[-1] + 1:
                raise InputError(source, f"frame number {number} out of sequence: expected "
                                 f"{frame_numbers[-1] + 1}", line=lineno)
            frame_numbers.append(number)
            frame_line = lineno
            seen = set()
            continue
        name = lookup.get(head) or lower.get(head.lower())
        if name is None:
            raise InputError(source, f"unknown bone {head!r} (not in {asf.source})",
                             line=lineno)
        if not frame_numbers:
            raise InputError(source, f"bone line {head!r} before the first frame number",
                             line=lineno)
        count = ndof[name]
        if len(tokens) - 1 != count:
            raise InputError(source, f"{name}: expected {count} values, got "
                             f"{len(tokens) - 1}", line=lineno)
        if not count:
            continue                        # a bone without dofs, written empty
        if name in seen:
            raise InputError(source, f"{name} appears twice in frame {frame_numbers[-1]}",
                             line=lineno)
        seen.add(name)
        values = tokens[1:]
        if "_" in raw and any("_" in v for v in values):
            bad = next(v for v in values if "_" in v)
            raise InputError(source, f"{name}: expected a number, got {bad!r}", line=lineno)
        tokens_of[name].extend(values)
        lines_of[name].append(lineno)

    if not frame_numbers:
        raise InputError(source, "no frames", line=_last_line(lines))
    close_frame()

    arrays = {}
    errors: list[InputError] = []
    for name in (n for n in ndof if n in expected):
        flat = tokens_of[name]
        try:
            arr = np.array(flat, dtype=float)
        except ValueError:
            arr = None
        if arr is None or not np.all(np.isfinite(arr)):
            try:                            # find the offending line
                arr = np.array([_number(token, source, lines_of[name][i // ndof[name]], name)
                                for i, token in enumerate(flat)])
            except InputError as exc:
                errors.append(exc)
                continue
        arr = arr.reshape(len(frame_numbers), ndof[name])
        arr.setflags(write=False)
        arrays[name] = arr
    if errors:
        raise min(errors, key=lambda e: e.line)
    frames = np.array(frame_numbers, dtype=np.int64)
    frames.setflags(write=False)
    return AmcMotion(frame_numbers=frames, values=arrays, angle_unit=angle_unit,
                     source=source)


# ---------------------------------------------------------------------------------------------
# Conversion


def _axis_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation with the first listed axis applied first. angles: (..., k) radians."""
    angles = np.asarray(angles, dtype=float)
    return matrix_from_euler(angles[..., ::-1], order[::-1])


def _joint_names(asf: AsfSkeleton) -> list[str]:
    names = [BVH_JOINT_NAMES["root"]]
    names += [BVH_JOINT_NAMES.get(b.name.lower(), b.name) for b in asf.bones]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(asf.source, f"bone names collide with the converted joint names: "
                         f"{', '.join(dup)}")
    return names


def _geometry(asf: AsfSkeleton):
    """Joint names, parents, offsets and end sites (ASF units, end sites NaN where none)."""
    names = _joint_names(asf)
    index = {"root": 0}
    index.update((b.name, i + 1) for i, b in enumerate(asf.bones))
    parents = np.array([-1] + [index[b.parent] for b in asf.bones], dtype=np.int64)
    offsets = np.zeros((len(names), 3))
    offsets[0] = asf.root_position
    for i, b in enumerate(asf.bones):
        if b.parent != "root":
            parent = asf.bones[index[b.parent] - 1]
            offsets[i + 1] = parent.direction * parent.length
    ends = np.full((len(names), 3), np.nan)
    has_child = np.zeros(len(names), dtype=bool)
    has_child[parents[1:]] = True
    for i, b in enumerate(asf.bones):
        if not has_child[i + 1]:
            ends[i + 1] = b.direction * b.length
    return names, parents, offsets, ends


def skeleton_from_asf(asf: AsfSkeleton) -> Skeleton:
    """The joint tree of the ASF in metres: joint 0 is the root (``Hips``), then one joint per
    bone at the bone's start, named by `BVH_JOINT_NAMES`; the ASF's bone names (and
    ``root``) are the joints' aliases."""
    names, parents, offsets, ends = _geometry(asf)
    aliases = dict(zip(["root"] + [b.name for b in asf.bones], names))
    return Skeleton(tuple(names), parents, offsets * asf.unit_m, ends * asf.unit_m, aliases)


def _radians(values: np.ndarray, unit: str) -> np.ndarray:
    return np.radians(values) if unit == "deg" else np.asarray(values, dtype=float)


def motion_from_asf_amc(asf: AsfSkeleton, amc: AmcMotion, fps: float = 120.0) -> Motion:
    """The AMC motion on `skeleton_from_asf` (world convention, metres). AMC files do not say
    their frame rate; CMU and HDM05 capture at 120 Hz."""
    source = amc.source or asf.source
    try:
        rate = float(fps)
    except (TypeError, ValueError):
        rate = math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise InputError("fps", f"must be a positive number, got {fps!r}")
    skeleton = skeleton_from_asf(asf)
    unit = amc.angle_unit or asf.angle_unit
    t = amc.num_frames
    for name, k in [("root", len(asf.root_order))] + [(b.name, len(b.dofs)) for b in asf.bones]:
        if k and (name not in amc.values or np.shape(amc.values[name]) != (t, k)):
            raise InputError(source, f"the motion has no ({t}, {k}) values for bone {name!r} "
                             f"of {asf.source}")

    rot = np.empty((t, skeleton.num_joints, 3, 3))
    pos = np.broadcast_to(skeleton.offsets_m, (t, skeleton.num_joints, 3)).copy()

    root = np.asarray(amc.values["root"], dtype=float)
    col = {c: i for i, c in enumerate(asf.root_order)}
    rot_cols = [col[c] for c in asf.root_order if c.startswith("R")]
    rot_axes = "".join(c[1] for c in asf.root_order if c.startswith("R"))
    c_root = _axis_matrix(np.radians(asf.root_orientation), asf.root_axis_order)
    m_root = _axis_matrix(_radians(root[:, rot_cols], unit), rot_axes)
    rot[:, 0] = c_root @ m_root @ c_root.T
    trans = root[:, [col["TX"], col["TY"], col["TZ"]]]
    pos[:, 0] = (trans + asf.root_position) * asf.unit_m

    for i, b in enumerate(asf.bones):
        if not b.dofs:
            rot[:, i + 1] = np.eye(3)
            continue
        c = _axis_matrix(np.radians(b.axis_deg), b.axis_order)
        m = _axis_matrix(_radians(np.asarray(amc.values[b.name], dtype=float), unit),
                         "".join(d[1].upper() for d in b.dofs))
        rot[:, i + 1] = c @ m @ c.T
    return Motion(skeleton, rot, pos, rate)


def find_asf_for_amc(amc_path) -> Path:
    """The one ``*.asf`` beside an AMC whose name is the AMC name's subject prefix
    (``cmu_131_09.amc`` -> ``cmu_131.asf``, ``hdm05_bd_walk_001.amc`` -> ``hdm05_bd.asf``)."""
    amc_path = Path(amc_path)
    folder = amc_path.parent
    stem = amc_path.stem
    try:
        candidates = sorted(p for p in folder.iterdir()
                            if p.suffix.lower() == ".asf" and p.is_file()
                            and (stem == p.stem or stem.startswith(p.stem + "_")))
    except OSError as exc:
        raise InputError(amc_path, f"cannot list {folder} to find its ASF: "
                         f"{exc.strerror or exc}") from None
    if not candidates:
        raise InputError(amc_path, f"no ASF skeleton named like a prefix of {stem!r} in "
                         f"{folder} (e.g. cmu_131.asf for cmu_131_09.amc); pass the ASF "
                         f"explicitly")
    if len(candidates) > 1:
        raise InputError(amc_path, f"several ASF skeletons could belong to it: "
                         f"{', '.join(p.name for p in candidates)}; pass the ASF explicitly")
    return candidates[0]


def load_asf_amc_motion(amc_path, asf_path=None, fps: float = 120.0) -> Motion:
    """Read an AMC and its ASF (found by `find_asf_for_amc` when not given) as a `Motion`."""
    asf = read_asf(find_asf_for_amc(amc_path) if asf_path is None else asf_path)
    return motion_from_asf_amc(asf, read_amc(amc_path, asf), fps)


# ---------------------------------------------------------------------------------------------
# BVH


def bvh_template_from_asf(asf: AsfSkeleton, fps: float = 120.0):
    """A `runtime.formats.bvh.BvhFile` with no frames, laid out like the shared cmu31 BVHs:
    the root has ``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other
    joint (bones without dofs too) ``Zrotation Yrotation Xrotation``; OFFSETs and End Sites in
    ASF units with the true ASF bone geometry (`skeleton_from_asf`); the root's OFFSET is the
    ASF root ``position`` (its position channels replace it). Use it with
    `runtime.formats.bvh.bvh_from_motion` and ``unit_m = asf.unit_m``."""
    from runtime.formats.bvh import BvhFile, BvhJoint

    names, parents, offsets, ends = _geometry(asf)
    try:
        joints = [BvhJoint(name, int(parent), offset,
                           _BVH_ROOT_CHANNELS if parent < 0 else _BVH_JOINT_CHANNELS,
                           None if np.isnan(end).any() else end)
                  for name, parent, offset, end in zip(names, parents, offsets, ends)]
        return BvhFile(tuple(joints), 1.0 / fps,
                       np.zeros((0, sum(len(j.channels) for j in joints))))
    except (ValueError, ZeroDivisionError, TypeError) as exc:
        raise InputError(asf.source, f"cannot be written as BVH: {exc}") from None


def bvh_from_asf_amc(asf: AsfSkeleton, amc: AmcMotion, fps: float = 120.0):
    """The AMC motion as a `runtime.formats.bvh.BvhFile` on `bvh_template_from_asf`, in ASF
    units and degrees: what ``pantomap convert IN.amc --asf SKEL.asf --out OUT.bvh`` writes."""
    from runtime.formats.bvh import bvh_from_motion

    return bvh_from_motion(motion_from_asf_amc(asf, amc, fps), bvh_template_from_asf(asf, fps),
                           asf.unit_m)
