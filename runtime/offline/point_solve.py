"""What `pantomap solve` (`runtime.offline.solve`) does differently for a point model: constraints
on points by name in (`runtime.offline.point_constraint_file`), a C3D of every model point out
(millimetres, one frame per synthesised frame). The points are in the model's head frame, or, with
``--head FILE``, carried by the rigid head motion of a point file (C3D/CSV): its frames resampled to
the solve's rate, each frame's head transform (`solver.rigid`, on the model's alignment markers)
applied to the solved frame of the same index."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.formats.c3d import write_c3d
from runtime.types.markers import MarkerTrack
from runtime.offline.point_constraint_file import load_point_constraints
from runtime.offline.point_training import read_point_file
from solver.constraints import DEFAULT_POINT_WEIGHTS, ConstraintSet, PointKeyFrames
from solver.errors import InputError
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


class PointSolve:
    """A point model's part of a solve, writing ``out`` (a C3D), carried by the head motion
    of the point file ``head`` if one is given (module docstring)."""

    what = "a point model"
    methods = ("map", "interp", "ik", "pca-ik", "per-frame")
    has_uncertainty = False
    default_weights = DEFAULT_POINT_WEIGHTS

    def __init__(self, model: StatisticalModel, out: Path, head: Path | None):
        if Path(out).suffix.lower() != ".c3d":
            raise InputError(out, "a point model writes its points as C3D: give --out FILE.c3d")
        self.layout = model.layout
        self.names = self.layout.names
        self.head = head
        #: the head's transforms per frame (`head_motion`), read with the constraints
        self.transforms = None

    def load_constraints(self, path: Path) -> ConstraintSet:
        cs = load_point_constraints(path, self.layout)
        if cs.keyframes is not None and not isinstance(cs.keyframes, PointKeyFrames):
            raise InputError(path, "a point model needs point key frames")
        self.transforms = None if self.head is None else head_motion(
            self.head, self.layout, cs.fps, cs.num_frames)
        return cs

    def interpolate(self, cs: ConstraintSet) -> np.ndarray:
        return interpolate_point_keys(cs.keyframes, cs.num_frames)

    def solve(self, model: StatisticalModel, cs: ConstraintSet, settings: SolverSettings,
              per_frame: bool, uncertainty: bool):
        result = (solve_per_frame(model, cs, settings) if per_frame
                  else synthesise_points(model, cs, settings))
        return result, result.points_head_m

    def write(self, out: Path, points: np.ndarray, fps: float) -> str:
        if self.transforms is not None:
            points = world_from_head(points, *self.transforms)
        write_c3d(out, MarkerTrack(self.layout.names, points, fps, str(out)), units="mm")
        return (f"{len(points)} frames of {self.layout.num_points} points at {fps:g} fps "
                f"(mm, {'head frame' if self.head is None else 'world'})")
