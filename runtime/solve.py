"""`pantomap solve`: offline synthesis from a constraint file."""

from __future__ import annotations

import json
from pathlib import Path

from runtime.constraint_file import load_constraints
from runtime.constraint_summary import constraint_summary
from runtime.formats.bvh import bvh_from_motion, write_bvh
from runtime.sinks.uncertainty_recorder import HEADER, uncertainty_rows
from runtime.skeleton_file import load_skeleton
from solver.baselines import smoothness_model
from solver.errors import InputError
from solver.files import atomic_write_text
from solver.model_file import load_model
from solver.point_layout import PointLayout
from solver.synthesis import SolverSettings, interpolate_keys, output_layout, synthesise

METHODS = ("map", "interp", "ik", "pca-ik", "per-frame")


def record_result(log: dict, method: str, result, quiet: bool) -> None:
    """Put an optimiser's iterations, time, convergence and objective per iteration into the
    ``--log`` dict, and say them in one line unless quiet (body and point solves alike)."""
    log.update(iterations=result.iterations, seconds=result.seconds,
               converged=result.converged, objective=result.objective)
    if not quiet:
        print(f"{method}: {result.iterations} iterations, {result.seconds:.2f} s, "
              f"objective {result.objective[0]:.4g} -> {result.objective[-1]:.4g}")


def run_solve(model_path: Path, skeleton_path: Path | None, constraints_path: Path, out: Path,
              method: str = "map", log_path: Path | None = None, quiet: bool = False,
              spline_spacing: int | None = None, head: Path | None = None,
              uncertainty: Path | None = None) -> None:
    """Solve and write the result: a BVH on ``skeleton_path`` for a body model, a C3D of
    every model point (`runtime.point_solve`) for a point model (no skeleton); with
    ``uncertainty`` (body models, not interp) the joints' posterior scales as CSV
    (`runtime.sinks.uncertainty_recorder`)."""
    model = load_model(model_path)
    if uncertainty is not None and (isinstance(model.layout, PointLayout)
                                    or method == "interp"):
        raise InputError("--uncertainty", "needs a body model and a method with an objective "
                         "(map, ik or pca-ik)")
    if isinstance(model.layout, PointLayout):
        from runtime.point_solve import run_point_solve
        run_point_solve(model, constraints_path, out, method, log_path, quiet, spline_spacing,
                        head)
        return
    if head is not None:
        raise InputError("--head", "applies to point models only")
    if skeleton_path is None:
        raise InputError("--skeleton", f"{model_path} is a body model: give the output "
                         "skeleton (.bvh or .asf)")
    if method == "per-frame":
        raise InputError("--method", "per-frame is a baseline of point models; for a body "
                         "model use interp, ik or pca-ik")
    skeleton, template, unit_m = load_skeleton(skeleton_path)
    try:
        output_layout(model, skeleton)
    except ValueError as exc:
        raise InputError(skeleton_path, str(exc)) from None
    constraints = load_constraints(constraints_path, skeleton)
    if not quiet:
        print(constraint_summary(constraints, skeleton))
    log = {"method": method, "spline_spacing": spline_spacing}
    if method == "interp":
        if constraints.keyframes is None:
            raise InputError(constraints_path, "--method interp needs [keyframes]")
        motion = interpolate_keys(output_layout(model, skeleton), constraints.keyframes,
                                  constraints.num_frames, constraints.fps)
    else:
        solver_model = model if method == "map" else smoothness_model(
            model, "pose" if method == "ik" else "pca")
        try:
            result = synthesise(solver_model, skeleton, constraints,
                                SolverSettings(spline_spacing=spline_spacing or None),
                                uncertainty=uncertainty is not None)
        except ValueError as exc:          # e.g. a constraint on a joint the model holds fixed
            raise InputError(constraints_path, str(exc)) from None
        motion = result.motion
        record_result(log, method, result, quiet)
    write_bvh(out, bvh_from_motion(motion, template, unit_m))
    if uncertainty is not None:
        atomic_write_text(uncertainty, HEADER + "\n" + "".join(
            uncertainty_rows(t, skeleton.names, sigma)
            for t, sigma in enumerate(result.joint_sigma_m)))
    if log_path is not None:
        atomic_write_text(log_path, json.dumps(log, indent=1) + "\n")
    if not quiet:
        print(f"wrote {out}: {motion.num_frames} frames at {motion.fps:g} fps")
