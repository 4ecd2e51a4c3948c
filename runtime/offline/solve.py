"""`pantomap solve`: offline synthesis from a constraint file, one path for every model kind.

The model file says its kind. A body model (`runtime.offline.body_solve`) solves on the user's
skeleton and writes a BVH; a point model (`runtime.offline.point_solve`) writes a C3D of its points.
Each kind supplies only what differs: its constraint-file parser
(`runtime.offline.constraint_parser` and its subclasses), its key-frame interpolation, its solver
entry point and its output writer. The methods, the checks of the options, the summary, the log and
the uncertainty file are the same for both."""

from __future__ import annotations

import json
from pathlib import Path

from runtime.offline.body_solve import BodySolve
from runtime.offline.constraint_summary import constraint_summary
from runtime.offline.point_solve import PointSolve
from runtime.sinks.uncertainty_recorder import HEADER, uncertainty_rows
from solver.baselines import smoothness_model
from solver.errors import InputError
from solver.files import atomic_write_text
from solver.model_file import load_model
from solver.point_layout import PointLayout
from solver.synthesis import SolverSettings

METHODS = ("map", "interp", "ik", "pca-ik", "per-frame")


def record_result(log: dict, method: str, result, quiet: bool) -> None:
    """Put an optimiser's iterations, time, convergence and objective per iteration into the
    ``--log`` dict, and say them in one line unless quiet."""
    log.update(iterations=result.iterations, seconds=result.seconds,
               converged=result.converged, objective=result.objective)
    if not quiet:
        print(f"{method}: {result.iterations} iterations, {result.seconds:.2f} s, "
              f"objective {result.objective[0]:.4g} -> {result.objective[-1]:.4g}")


def run_solve(model_path: Path, skeleton_path: Path | None, constraints_path: Path, out: Path,
              method: str = "map", log_path: Path | None = None, quiet: bool = False,
              spline_spacing: int | None = None, head: Path | None = None,
              uncertainty: Path | None = None) -> None:
    """Solve and write the result (module docstring); with ``uncertainty`` (body models, a
    method with an objective) the joints' posterior scales as CSV
    (`runtime.sinks.uncertainty_recorder`)."""
    model = load_model(model_path)
    if isinstance(model.layout, PointLayout):
        if skeleton_path is not None:
            raise InputError("--skeleton", f"{model_path} is a point model: it has no "
                             "skeleton")
        kind = PointSolve(model, out, head)
    else:
        if head is not None:
            raise InputError("--head", "applies to point models only")
        kind = BodySolve(model, model_path, skeleton_path)
    if method not in kind.methods:
        raise InputError("--method", f"{method} is not a method of {kind.what}: use "
                         f"{', '.join(kind.methods)}")
    if uncertainty is not None and not (kind.has_uncertainty and method != "interp"):
        raise InputError("--uncertainty", "needs a body model and a method with an objective "
                         "(map, ik or pca-ik)")
    constraints = kind.load_constraints(constraints_path)
    if not quiet:
        print(constraint_summary(constraints, kind.names, kind.default_weights))
    log = {"method": method, "spline_spacing": spline_spacing}
    if method == "interp":
        if constraints.keyframes is None:
            raise InputError(constraints_path, "--method interp needs [keyframes]")
        output = kind.interpolate(constraints)
    else:
        solver_model = (model if method in ("map", "per-frame")
                        else smoothness_model(model, "pose" if method == "ik" else "pca"))
        try:
            result, output = kind.solve(solver_model, constraints,
                                        SolverSettings(spline_spacing=spline_spacing or None),
                                        per_frame=method == "per-frame",
                                        uncertainty=uncertainty is not None)
        except ValueError as exc:          # e.g. a constraint on a joint the model holds fixed
            raise InputError(constraints_path, str(exc)) from None
        record_result(log, method, result, quiet)
    said = kind.write(out, output, constraints.fps)
    if uncertainty is not None:
        atomic_write_text(uncertainty, HEADER + "\n" + "".join(
            uncertainty_rows(t, kind.names, sigma)
            for t, sigma in enumerate(result.joint_sigma_m)))
    if log_path is not None:
        atomic_write_text(log_path, json.dumps(log, indent=1) + "\n")
    if not quiet:
        print(f"wrote {out}: {said}")
