"""The model file: a versioned, self-describing ``.npz`` that loads without pickle.

Layout (format ``pantomap-model``, version `FORMAT_VERSION`): every entry is a plain numeric
or unicode array, so ``numpy.load(path, allow_pickle=False)`` reads it.

    format, version, kind            "pantomap-model", 3, "body" | "points"
    metadata                         JSON text: fps, representation, order, dx, du, K,
                                     joint (or point) names, feature names, training set
                                     (files, digest, frames, subjects) and the settings used
  kind "body" (a skeleton's pose, `solver.pose.PoseLayout`):
    skeleton_parents (J,)            skeleton_offsets_m (J, 3)     skeleton_end_sites_m (J, 3)
    layout_body_root ()              layout_modelled (J,) bool     layout_reference_rot (J,3,3)
  kind "points" (point positions in the head frame, `solver.point_layout.PointLayout`;
  metadata "point_names"):
    points_neutral_head_m (P, 3)     points_alignment (A,) int
  both:
    pca_basis (dy, dx)               pca_mean (dy,)                pca_variances (dy,)
    dynamics_transition (m, dx, dx)  dynamics_control_basis (dx, du)
    dynamics_control_singular_values (dx,)                        dynamics_residual_variance_perp ()
    control_prior_{weights,means,covariances}        (K,), (K, du), (K, du, du)
    initial_state_prior_{weights,means,covariances}  (K,), (K, dx), (K, dx, dx)
  the calibrated densities (`solver.calibration`; metadata "calibration": how they were
  chosen, with ridge and temperatures):
    calibration_innovation_prior_{weights,means,covariances}  (K,), (K, dx), (K, dx, dx)
    calibration_state_prior_{weights,means,covariances}       (K,), (K, dx), (K, dx, dx)
    calibration_root_acceleration_sigma (4,)   body models: m/frame^2 (x, y, z), rad/frame^2
    calibration_style_covariance (dx, dx)      a take's mean state's covariance (optional:
                                               files written before it have none)

Version 1 files (no ``kind``) are body models and still load; version 1 and 2 files have no
calibration and get the paper's innovation density at temperature 1 (`StatisticalModel`).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from solver.errors import InputError
from solver.files import atomic_write_bytes
from solver.calibration import Calibration
from solver.gmm import GaussianMixture
from solver.model import LinearDynamics, Pca, StatisticalModel
from solver.point_layout import PointLayout
from solver.pose import PoseLayout
from solver.skeleton import Skeleton

FORMAT_NAME = "pantomap-model"
FORMAT_VERSION = 3
#: Versions this module reads (1: body models written before point models existed; 2: before
#: the calibration).
READABLE_VERSIONS = (1, 2, 3)
#: A model file larger than this is refused before it is read: the bundled model is 0.24 MB,
#: a model of the largest database here (a few hundred states) some 10 MB.
MAX_MODEL_BYTES = 500 * 2 ** 20
#: No number in a model reaches this: its features are radians and metres, its variances
#: their squares, its weights probabilities.
MAX_MODEL_MAGNITUDE = 1e6
#: Entries that are text, not numbers.
_TEXT_ENTRIES = ("format", "metadata", "kind")
#: Entries that are variances or scales, never negative.
_NON_NEGATIVE = ("pca_variances", "dynamics_control_singular_values",
                 "dynamics_residual_variance_perp")
REPRESENTATION = ("pantomap-pose-v1: y = [body-root tilt (x, z rotation-vector parts, rad), "
                  "per modelled joint rotation vector relative to reference_rot (rad)]; "
                  "root position and heading are not modelled")
POINT_REPRESENTATION = ("pantomap-points-v1: y = stacked point positions (x, y, z per point, "
                        "m) in the head frame: each frame rigidly aligned to the neutral frame "
                        "on the alignment markers (solver.rigid)")


def _mixture_arrays(prefix: str, gmm: GaussianMixture) -> dict[str, np.ndarray]:
    return {f"{prefix}_weights": gmm.weights, f"{prefix}_means": gmm.means,
            f"{prefix}_covariances": gmm.covariances}


def _common_arrays(model: StatisticalModel, metadata: dict) -> dict[str, np.ndarray]:
    metadata = {
        "fps": model.fps,
        "order": model.dynamics.order,
        "num_states": model.num_states,
        "num_controls": model.num_controls,
        "num_components": model.control_prior.num_components,
        "feature_names": model.layout.feature_names(),
        "dynamics_centring": "per-clip mean",
        "training": model.training,
        "calibration": {**model.calibration.report, "ridge": model.calibration.ridge,
                        "innovation_temperature": model.calibration.innovation_temperature,
                        "state_temperature": model.calibration.state_temperature},
        **metadata,
    }
    arrays = {
        "format": np.array(FORMAT_NAME),
        "version": np.array(FORMAT_VERSION),
        "metadata": np.array(json.dumps(metadata, sort_keys=True)),
        "pca_basis": model.pca.basis,
        "pca_mean": model.pca.mean,
        "pca_variances": model.pca.variances,
        "dynamics_transition": model.dynamics.transition,
        "dynamics_control_basis": model.dynamics.control_basis,
        "dynamics_control_singular_values": model.dynamics.control_singular_values,
        "dynamics_residual_variance_perp": np.array(model.dynamics.residual_variance_perp),
    }
    arrays.update(_mixture_arrays("control_prior", model.control_prior))
    arrays.update(_mixture_arrays("initial_state_prior", model.initial_state_prior))
    cal = model.calibration
    arrays.update(_mixture_arrays("calibration_innovation_prior", cal.innovation_prior))
    arrays.update(_mixture_arrays("calibration_state_prior", cal.state_prior))
    if cal.root_acceleration_sigma is not None:
        arrays["calibration_root_acceleration_sigma"] = np.asarray(cal.root_acceleration_sigma,
                                                                   float)
    if cal.style_covariance is not None:
        arrays["calibration_style_covariance"] = np.asarray(cal.style_covariance, float)
    return arrays


def _mixture(arrays: dict[str, np.ndarray], prefix: str) -> GaussianMixture:
    return GaussianMixture(arrays[f"{prefix}_weights"], arrays[f"{prefix}_means"],
                           arrays[f"{prefix}_covariances"])


def _calibration(arrays: dict[str, np.ndarray], meta: dict, dx: int) -> Calibration | None:
    if int(arrays["version"]) < 3:
        return None
    report = meta["calibration"]
    innovation = _mixture(arrays, "calibration_innovation_prior")
    state = _mixture(arrays, "calibration_state_prior")
    if innovation.dim != dx or state.dim != dx:
        raise ValueError("calibrated prior dimensions do not match the model")
    root = arrays.get("calibration_root_acceleration_sigma")
    if root is not None and (root.shape != (4,) or np.any(root <= 0)):
        raise ValueError("calibration_root_acceleration_sigma must be 4 positive numbers")
    temps = (float(report["innovation_temperature"]), float(report["state_temperature"]))
    if not all(t > 0 for t in temps) or float(report["ridge"]) < 0:
        raise ValueError("calibration temperatures must be positive and the ridge >= 0")
    style = arrays.get("calibration_style_covariance")
    if style is not None:
        style = style.astype(float)
        if (style.shape != (dx, dx) or not np.allclose(style, style.T, atol=1e-12)
                or np.linalg.eigvalsh(style).min() < -1e-9 * max(1.0, np.abs(style).max())):
            raise ValueError(f"calibration_style_covariance must be a symmetric positive "
                             f"semi-definite ({dx}, {dx}) matrix")
    return Calibration(innovation, state, float(report["ridge"]), *temps,
                       None if root is None else root.astype(float), report, style)


def model_arrays(model: StatisticalModel) -> dict[str, np.ndarray]:
    """Every entry of the file, as plain arrays."""
    if isinstance(model.layout, PointLayout):
        layout = model.layout
        arrays = _common_arrays(model, {"representation": POINT_REPRESENTATION,
                                        "point_names": list(layout.names)})
        arrays.update(kind=np.array("points"),
                      points_neutral_head_m=np.asarray(layout.neutral_head_m, float),
                      points_alignment=np.asarray(layout.alignment, np.int64))
        return arrays
    layout, skel = model.layout, model.layout.skeleton
    arrays = _common_arrays(model, {"representation": REPRESENTATION,
                                    "joint_names": list(skel.names)})
    arrays.update(kind=np.array("body"), skeleton_parents=skel.parents,
                  skeleton_offsets_m=skel.offsets_m, skeleton_end_sites_m=skel.end_sites_m,
                  layout_body_root=np.array(layout.body_root),
                  layout_modelled=layout.modelled, layout_reference_rot=layout.reference_rot)
    return arrays


def save_model(path: str | Path, model: StatisticalModel) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **model_arrays(model))
    atomic_write_bytes(path, buffer.getvalue())


def load_model(path: str | Path) -> StatisticalModel:
    """Read and validate a model file; any problem is one `InputError` naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise InputError(path, "no such model file") from None
    except OSError as exc:
        raise InputError(path, f"not a readable model file ({exc.strerror})") from None
    if path.is_dir():
        raise InputError(path, "is a folder, not a model file")
    if size > MAX_MODEL_BYTES:
        raise InputError(path, f"is {size / 2 ** 20:.0f} MB, more than any model "
                               f"({MAX_MODEL_BYTES / 2 ** 20:.0f} MB at most)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib, numpy header errors: one message
        raise InputError(path, f"not a readable model file ({type(exc).__name__}: {exc})"
                         ) from None
    try:
        return model_from_arrays(arrays)
    except (KeyError, ValueError, TypeError, IndexError, np.linalg.LinAlgError,
            json.JSONDecodeError, RecursionError, OverflowError) as exc:
        raise InputError(path, f"invalid model file: {exc}") from None


def _check_numbers(arrays: dict[str, np.ndarray]) -> None:
    """Every entry but the text ones real numbers (no complex, no strings or objects), finite
    (the skeleton's end sites may be NaN: no end site) and within `MAX_MODEL_MAGNITUDE`; the
    variances not negative. ValueError naming the entry."""
    for name, a in arrays.items():
        if name in _TEXT_ENTRIES:
            if a.dtype.kind not in "US":
                raise ValueError(f"{name} must be text")
            continue
        if a.dtype.kind not in "fiub":
            raise ValueError(f"{name} must hold real numbers, not {a.dtype}")
        values = a[~np.isnan(a)] if (name == "skeleton_end_sites_m" and a.dtype.kind == "f"
                                      ) else a
        if a.dtype.kind == "f" and not np.all(np.isfinite(values)):
            raise ValueError(f"non-finite numbers in {name}")
        if values.size and np.max(np.abs(values)) > MAX_MODEL_MAGNITUDE:
            raise ValueError(f"numbers beyond {MAX_MODEL_MAGNITUDE:g} in {name}")
        if name in _NON_NEGATIVE and np.any(values < 0):
            raise ValueError(f"negative variances in {name}")


def model_from_arrays(arrays: dict[str, np.ndarray]) -> StatisticalModel:
    if str(arrays.get("format", "")) != FORMAT_NAME:
        raise ValueError(f"not a {FORMAT_NAME} file")
    version = int(arrays["version"])
    if version not in READABLE_VERSIONS:
        raise ValueError(f"format version {version}; this pantomap reads versions "
                         f"{', '.join(map(str, READABLE_VERSIONS))}")
    kind = "body" if version == 1 else str(arrays["kind"])
    if kind not in ("body", "points"):
        raise ValueError(f"unknown model kind {kind!r} (expected 'body' or 'points')")
    _check_numbers(arrays)
    meta = json.loads(str(arrays["metadata"]))
    if not isinstance(meta, dict):
        raise ValueError("metadata must be a JSON object")
    fps = float(meta["fps"])
    if not 0 < fps <= 10_000:
        raise ValueError(f"fps must be in (0, 10000], got {fps:g}")
    checks = {}
    if kind == "body":
        skeleton = Skeleton(tuple(meta["joint_names"]), arrays["skeleton_parents"],
                            arrays["skeleton_offsets_m"], arrays["skeleton_end_sites_m"])
        body_root = int(arrays["layout_body_root"])
        if not 0 <= body_root < skeleton.num_joints:
            raise ValueError(f"layout_body_root {body_root} is not a joint of the skeleton")
        layout = PoseLayout(skeleton, body_root,
                            arrays["layout_modelled"].astype(bool),
                            arrays["layout_reference_rot"])
        checks["layout_modelled"] = layout.modelled.shape == (skeleton.num_joints,)
        checks["layout_reference_rot"] = layout.reference_rot.shape == (skeleton.num_joints,
                                                                        3, 3)
    else:
        names = tuple(str(n) for n in meta["point_names"])
        layout = PointLayout(names, arrays["points_neutral_head_m"].astype(float),
                             arrays["points_alignment"].astype(np.int64))
        checks["points_neutral_head_m"] = layout.neutral_head_m.shape == (len(names), 3)
        checks["points_alignment"] = (layout.alignment.ndim == 1 and bool(np.all(
            (layout.alignment >= 0) & (layout.alignment < len(names)))))
    pca = Pca(arrays["pca_basis"], arrays["pca_mean"], arrays["pca_variances"])
    dynamics = LinearDynamics(arrays["dynamics_transition"], arrays["dynamics_control_basis"],
                              arrays["dynamics_control_singular_values"],
                              float(arrays["dynamics_residual_variance_perp"]))
    dy, dx = pca.basis.shape
    checks.update({
        "pca_mean": pca.mean.shape == (dy,) and dy == layout.num_features,
        "dynamics_transition": dynamics.transition.ndim == 3
        and dynamics.transition.shape[0] >= 1 and dynamics.transition.shape[1:] == (dx, dx),
        "dynamics_control_basis": dynamics.control_basis.ndim == 2
        and dynamics.control_basis.shape[0] == dx,
    })
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ValueError(f"inconsistent shapes in {', '.join(bad)}")
    control_prior = _mixture(arrays, "control_prior")
    initial_prior = _mixture(arrays, "initial_state_prior")
    if control_prior.dim != dynamics.control_basis.shape[1] or initial_prior.dim != dx:
        raise ValueError("prior dimensions do not match the model")
    return StatisticalModel(layout, fps, pca, dynamics, control_prior,
                            initial_prior, meta.get("training", {}),
                            _calibration(arrays, meta, dx))
