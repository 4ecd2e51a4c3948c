"""What a constraint set asks for, a line per constraint (what `pantomap solve` prints)."""

from __future__ import annotations

import numpy as np

from runtime.types.toml_table import point_text, vector_text
from collections.abc import Sequence

from solver.constraints import DEFAULT_WEIGHTS, SIGMA_UNITS, ConstraintSet


def constraint_summary(cs: ConstraintSet, names: Sequence[str],
                       default_weights: dict = DEFAULT_WEIGHTS) -> str:
    """A short human-readable line per constraint (what `pantomap solve` prints): ``names``
    the joints' (or a point model's points'), a scale said where it is not the default."""
    name = joint_namer(names)

    def weight_text(weight: float, kind: str) -> str:
        if weight == default_weights[kind]:
            return ""
        return f" (sigma {weight ** -0.5:.3g} {SIGMA_UNITS[kind]})"

    lines = [f"motion: {cs.num_frames} frames at {cs.fps:g} fps "
             f"({cs.num_frames / cs.fps:.2f} s)"]
    if cs.keyframes is not None:
        k = cs.keyframes
        lines.append(f"keyframes: {len(k.frames)} key poses at {frames_text(k.frames)}"
                     f"{weight_text(k.weight, 'keyframe')}")
    for c in cs.poses:
        joints = ", ".join(name(j) for j in c.joints)
        lines.append(f"pose: {joints} at {frames_text(c.frames)}{weight_text(c.weight, 'pose')}")
    for c in cs.positions:
        missing = int(np.sum(np.any(np.isnan(c.targets_world_m), axis=-1)))
        extra = f", {missing} missing" if missing else ""
        robust = ", robust" if c.robust else ""
        if len(c.frames) == 1 and not missing:
            what = f"at ({vector_text(c.targets_world_m[0])}) m"
        else:
            what = f"{len(c.frames)} targets{extra}"
        lines.append(f"position: {point_text(name, c.joint, c.offset_m)} at "
                     f"{frames_text(c.frames)}, {what}{robust}"
                     f"{weight_text(c.weight, 'position')}")
    for c in cs.orientations:
        lines.append(f"orientation: {name(c.joint)} (world) at {frames_text(c.frames)}"
                     f"{weight_text(c.weight, 'orientation')}")
    for c in cs.joint_angles:
        lines.append(f"joint_angle: {name(c.joints[0])} (local) at {frames_text(c.frames)}"
                     f"{weight_text(c.weight, 'joint_angle')}")
    for c in cs.distances:
        d = c.distances_m
        value = (f"{d[0]:g} m" if np.all(d == d[0])
                 else f"{d.min():g}..{d.max():g} m")
        lines.append(f"distance: {point_text(name, c.joint_a, c.offset_a_m)} to "
                     f"{point_text(name, c.joint_b, c.offset_b_m)} at "
                     f"{frames_text(c.frames)}: {value}{weight_text(c.weight, 'distance')}")
    for c in cs.projections:
        cam = c.camera
        centre = -cam.world2cam_rot.T @ cam.world2cam_t_m
        lines.append(f"projection: {point_text(name, c.joint, c.offset_m)} into the camera at "
                     f"({vector_text(centre)}) m (f = {cam.intrinsics[0, 0]:g} px) at "
                     f"{frames_text(c.frames)}{weight_text(c.weight, 'projection')}")
    for c in cs.contacts:
        ground = ("" if c.ground_height_m is None
                  else f" on the ground at y = {c.ground_height_m:g} m")
        lines.append(f"contact: {point_text(name, c.joint, c.offset_m)} stays put over frames "
                     f"{c.start}..{c.end}{ground}{weight_text(c.weight, 'contact')}")
    if cs.retarget is not None:
        lines.append(f"retarget: stay close to a source motion over all "
                     f"{len(cs.retarget.rot_local)} frames"
                     f"{weight_text(cs.retarget.weight, 'retarget')}")
    return "\n".join(lines)


def joint_namer(names: Sequence[str]):
    def name(j) -> str:
        j = int(j)
        return names[j] if 0 <= j < len(names) else f"joint {j}"
    return name


def frames_text(frames) -> str:
    f = np.asarray(frames, dtype=np.int64)
    if len(f) == 1:
        return f"frame {f[0]}"
    if np.all(np.diff(f) == 1):
        return f"frames {f[0]}..{f[-1]}"
    if len(f) <= 8:
        return "frames " + ", ".join(str(v) for v in f)
    return f"{len(f)} frames in {f.min()}..{f.max()}"

