"""What `pantomap solve` (`runtime.offline.solve`) does differently for a body model: the user's
skeleton, joint constraints (`runtime.offline.constraint_file`), slerp key frames, the MAP motion
and a BVH out."""

from __future__ import annotations

from pathlib import Path

from runtime.offline.constraint_file import load_constraints
from runtime.formats.bvh import bvh_from_motion, write_bvh
from runtime.skeleton_file import load_skeleton
from solver.constraints import DEFAULT_WEIGHTS, ConstraintSet
from solver.errors import InputError
from solver.model import StatisticalModel
from solver.synthesis import SolverSettings, interpolate_keys, output_layout, synthesise


class BodySolve:
    """A body model's part of a solve, on the skeleton of ``skeleton_path``."""

    what = "a body model"
    methods = ("map", "interp", "ik", "pca-ik")
    has_uncertainty = True
    default_weights = DEFAULT_WEIGHTS

    def __init__(self, model: StatisticalModel, model_path: Path, skeleton_path: Path | None):
        if skeleton_path is None:
            raise InputError("--skeleton", f"{model_path} is a body model: give the output "
                             "skeleton (.bvh or .asf)")
        self.skeleton, self.template, self.unit_m = load_skeleton(skeleton_path)
        try:
            self.layout = output_layout(model, self.skeleton)
        except ValueError as exc:
            raise InputError(skeleton_path, str(exc)) from None
        self.names = self.skeleton.names

    def load_constraints(self, path: Path) -> ConstraintSet:
        return load_constraints(path, self.skeleton)

    def interpolate(self, cs: ConstraintSet):
        return interpolate_keys(self.layout, cs.keyframes, cs.num_frames, cs.fps)

    def solve(self, model: StatisticalModel, cs: ConstraintSet, settings: SolverSettings,
              per_frame: bool, uncertainty: bool):
        result = synthesise(model, self.skeleton, cs, settings, uncertainty=uncertainty)
        return result, result.motion

    def write(self, out: Path, motion, fps: float) -> str:
        write_bvh(out, bvh_from_motion(motion, self.template, self.unit_m))
        return f"{motion.num_frames} frames at {motion.fps:g} fps"
