"""Acclaim ASF skeleton files (`read_asf`), in the file's own numbers (ASF length units,
degrees or radians; `runtime.formats.asf_amc` converts).

Geometry (Acclaim; see the shared data README)
    ``axis a1 a2 a3 ORDER``: C is the rotation with the first listed axis applied first, so
    ``axis ax ay az XYZ`` is ``C = Rz(az) Ry(ay) Rx(ax)``. The dofs work the same way: the
    first listed is applied first (``dof rx ry rz`` -> ``M = Rz Ry Rx``), and so do the
    rotations in the root's ``order`` (about fixed, global axes). A bone's global rotation is
    ``G = G_parent C M C^-1``; it starts at its parent's end and ends at
    ``start + G direction length``. The root has ``G = C_root M_root C_root^-1`` with
    ``C_root`` from ``orientation`` in the ``axis`` order, at ``(TX, TY, TZ) + position``.

In an ASF, commas and parentheses are whitespace (Acclaim spec).
"""

from __future__ import annotations

import math

import numpy as np

from runtime.formats.asf_amc_text import (ROOT_CHANNELS, AsfBone, AsfSkeleton, asf_number,
                                          asf_numbers, axis_order, last_line, parse_lines,
                                          read_latin1_text)
from solver.conventions import METRES_PER_INCH
from solver.errors import InputError

__all__ = ["read_asf"]

_ROTATION_DOFS = ("rx", "ry", "rz")
_ASF_WHITESPACE = str.maketrans({",": " ", "(": " ", ")": " "})
#: A bone direction whose norm is within this of 1 is a unit vector written to file precision
#: and is kept as written (as the shared converted BVHs do); others are normalised.
_UNIT_TOLERANCE = 1e-4


def read_asf(path) -> AsfSkeleton:
    """Parse an ASF skeleton file. Raises InputError (file and line) on any malformed input."""
    text, source = read_latin1_text(path)
    return parse_lines(text, lambda lines: _parse_asf(lines, source))


class _BoneBlock:
    def __init__(self, line: int):
        self.line = line
        self.fields: dict[str, object] = {}
        self.limits: list[float] | None = None
        self.limits_line = line


def _parse_asf(lines: list[str], source: str) -> AsfSkeleton:
    eof = last_line(lines)
    name = ""
    length_unit = 1.0
    angle_unit = "deg"
    root: dict[str, object] = {}
    first_lines: dict[str, int] = {}      # ":root", ":hierarchy" -> the line it stands on
    blocks: list[_BoneBlock] = []
    hierarchy: list[tuple[int, list[str]]] = []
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
            if keyword in (":root", ":hierarchy"):
                if keyword in first_lines:
                    raise InputError(source, f"second {keyword} (the first is at line "
                                     f"{first_lines[keyword]})", line=lineno)
                first_lines[keyword] = lineno
            if keyword == ":units":
                section = "units"
            elif keyword == ":documentation":
                section = "skip"
            elif keyword == ":root":
                section = "root"
            elif keyword == ":bonedata":
                section = "bonedata"
            elif keyword == ":hierarchy":
                section, hier_state = "hierarchy", "before"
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
                length_unit = asf_number(tokens[1], source, lineno, ":units length")
                if length_unit <= 0:
                    raise InputError(source, f":units length must be positive, got "
                                     f"{tokens[1]}", line=lineno)
            elif key == "angle":
                angle_unit = tokens[1].lower()
                if angle_unit not in ("deg", "rad"):
                    raise InputError(source, f":units angle must be deg or rad, got "
                                     f"{tokens[1]!r}", line=lineno)
            elif key == "mass":
                asf_number(tokens[1], source, lineno, ":units mass")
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
                block.limits.extend(asf_number(t, source, lineno, "limits", allow_inf=True)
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
    if ":root" not in first_lines:
        raise InputError(source, "no :root section", line=eof)
    if "order" not in root:
        raise InputError(source, ":root has no 'order'", line=first_lines[":root"])

    bones = [_finish_bone(b, angle_unit, source) for b in blocks]
    by_name: dict[str, tuple[int, dict]] = {}
    for blk, bone in zip(blocks, bones):
        if bone["name"] in by_name or bone["name"].lower() == "root":
            raise InputError(source, f"duplicate bone name {bone['name']!r}", line=blk.line)
        by_name[bone["name"]] = (blk.line, bone)
    if bones and ":hierarchy" not in first_lines:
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
        if sorted(order) != sorted(ROOT_CHANNELS):
            raise InputError(source, f":root order must list each of "
                             f"{' '.join(ROOT_CHANNELS)} once, got {' '.join(tokens[1:])!r}",
                             line=line)
        root[key] = order
    elif key == "axis":
        if len(tokens) != 2:
            raise InputError(source, ":root axis: expected one axis order such as XYZ",
                             line=line)
        root[key] = axis_order(tokens[1], source, line, ":root axis")
    elif key in ("position", "orientation"):
        root[key] = asf_numbers(tokens[1:], 3, source, line, f":root {key}")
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
        block.fields[key] = (asf_numbers(args, 3, source, line, "bone direction"), line)
    elif key == "length":
        value = asf_numbers(args, 1, source, line, "bone length")[0]
        if value < 0:
            raise InputError(source, f"bone length must not be negative, got {args[0]}",
                             line=line)
        block.fields[key] = value
    elif key == "axis":
        if len(args) != 4:
            raise InputError(source, f"bone axis: expected 3 angles and an order such as XYZ, "
                             f"got {' '.join(args)!r}", line=line)
        block.fields[key] = (asf_numbers(args[:3], 3, source, line, "bone axis"),
                             axis_order(args[3], source, line, "bone axis"))
    elif key == "dof":
        dofs = tuple(a.lower() for a in args)
        bad = [a for a in dofs if a not in _ROTATION_DOFS]
        if bad or not dofs or len(set(dofs)) != len(dofs):
            raise InputError(source, f"bone dof: expected distinct rx, ry, rz, got "
                             f"{' '.join(args)!r}" + (" (translation and length dofs are not "
                                                      "supported)" if bad else ""), line=line)
        block.fields[key] = (dofs, line)
    elif key == "limits":
        block.limits = [asf_number(t, source, line, "limits", allow_inf=True) for t in args]
        block.limits_line = line
        return True
    elif key in ("bodymass", "cofmass"):
        asf_numbers(args, 1, source, line, f"bone {key}")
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
