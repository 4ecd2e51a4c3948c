"""`pantomap solve` with a point model: constraints on points by name in, a C3D of every model
point out (millimetres, one frame per synthesised frame). The points are in the model's head
frame, or, with ``--head FILE``, carried by the rigid head motion of a point file (C3D/CSV):
its frames resampled to the solve's rate, each frame's head transform (`solver.rigid`, on the
model's alignment markers) applied to the solved frame of the same index."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from runtime.formats.c3d import write_c3d
from runtime.markers import MarkerTrack
from runtime.point_constraint_file import load_point_constraints, point_constraint_summary
from runtime.point_training import read_point_file
from runtime.solve import record_result
from solver.baselines import smoothness_model
from solver.constraints import PointKeyFrames
from solver.errors import InputError
from solver.files import atomic_write_text
from solver.model import StatisticalModel
from solver.point_synthesis import interpolate_point_keys, solve_per_frame, synthesise_points
from solver.resample import resample_points
from solver.rigid import head_from_world, world_from_head
from solver.synthesis import SolverSettings


def head_motion(path: Path, layout, fps: float, num_frames: int):
    """The first num_frames head2world transforms (rot (T, 3, 3), t (T, 3)) of a point file
    at fps; InputError if it is shorter or lacks the alignment markers."""
    track = read_point_file(Path(path))
    names = [layout.names[i] for i in layout.alignment]
    missing = [n for n in names if n not in track.labels]
    if missing:
        raise InputError(path, f"lacks the alignment markers {', '.join(missing)}")
    cols = [track.labels.index(n) for n in names]
    world = resample_points(track.positions_world_m[:, cols], track.fps, fps)
    if len(world) < num_frames:
        raise InputError(path, f"{len(world)} frames at {fps:g} fps, the motion has "
                         f"{num_frames}")
    _, rot, trans = head_from_world(world[:num_frames], layout.neutral_head_m[layout.alignment],
                                    np.arange(len(cols)))
    return rot, trans


def run_point_solve(model: StatisticalModel, constraints_path: Path, out: Path,
                    method: str = "map", log_path: Path | None = None, quiet: bool = False,
                    spline_spacing: int | None = None, head: Path | None = None) -> None:
    if Path(out).suffix.lower() != ".c3d":
        raise InputError(out, "a point model writes its points as C3D: give --out FILE.c3d")
    layout = model.layout
    constraints = load_point_constraints(constraints_path, layout)
    if not quiet:
        print(point_constraint_summary(constraints, layout))
    transforms = None if head is None else head_motion(head, layout, constraints.fps,
                                                       constraints.num_frames)
    log = {"method": method, "spline_spacing": spline_spacing}
    if method == "interp":
        if not isinstance(constraints.keyframes, PointKeyFrames):
            raise InputError(constraints_path, "--method interp needs [keyframes]")
        points = interpolate_point_keys(constraints.keyframes, constraints.num_frames)
    else:
        settings = SolverSettings(spline_spacing=spline_spacing or None)
        try:
            if method == "per-frame":
                result = solve_per_frame(model, constraints, settings)
            else:
                solver_model = model if method == "map" else smoothness_model(
                    model, "pose" if method == "ik" else "pca")
                result = synthesise_points(solver_model, constraints, settings)
        except ValueError as exc:
            raise InputError(constraints_path, str(exc)) from None
        points = result.points_head_m
        record_result(log, method, result, quiet)
    if transforms is not None:
        points = world_from_head(points, *transforms)
    track = MarkerTrack(layout.names, points, constraints.fps, str(out))
    write_c3d(out, track, units="mm")
    if log_path is not None:
        atomic_write_text(log_path, json.dumps(log, indent=1) + "\n")
    if not quiet:
        print(f"wrote {out}: {len(points)} frames of {layout.num_points} points at "
              f"{constraints.fps:g} fps (mm, {'head frame' if head is None else 'world'})")
