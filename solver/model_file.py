"""The model file: a versioned, self-describing ``.npz`` that loads without pickle.

Layout (format ``pantomap-model``, version `FORMAT_VERSION`): every entry is a plain numeric
or unicode array, so ``numpy.load(path, allow_pickle=False)`` reads it.

    format, version                  "pantomap-model", 1
    metadata                         JSON text: fps, representation, order, dx, du, K,
                                     joint names, feature names, training set (files, digest,
                                     frames, subjects) and the settings used
    skeleton_parents (J,)            skeleton_offsets_m (J, 3)     skeleton_end_sites_m (J, 3)
    layout_body_root ()              layout_modelled (J,) bool     layout_reference_rot (J,3,3)
    pca_basis (dy, dx)               pca_mean (dy,)                pca_variances (dy,)
    dynamics_transition (m, dx, dx)  dynamics_control_basis (dx, du)
    dynamics_control_singular_values (dx,)                        dynamics_residual_variance_perp ()
    control_prior_{weights,means,covariances}        (K,), (K, du), (K, du, du)
    initial_state_prior_{weights,means,covariances}  (K,), (K, dx), (K, dx, dx)
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from solver.errors import InputError
from solver.files import atomic_write_bytes
from solver.gmm import GaussianMixture
from solver.model import LinearDynamics, Pca, StatisticalModel
from solver.pose import PoseLayout
from solver.skeleton import Skeleton

FORMAT_NAME = "pantomap-model"
FORMAT_VERSION = 1
REPRESENTATION = ("pantomap-pose-v1: y = [body-root tilt (x, z rotation-vector parts, rad), "
                  "per modelled joint rotation vector relative to reference_rot (rad)]; "
                  "root position and heading are not modelled")


def _mixture_arrays(prefix: str, gmm: GaussianMixture) -> dict[str, np.ndarray]:
    return {f"{prefix}_weights": gmm.weights, f"{prefix}_means": gmm.means,
            f"{prefix}_covariances": gmm.covariances}


def model_arrays(model: StatisticalModel) -> dict[str, np.ndarray]:
    """Every entry of the file, as plain arrays."""
    layout, skel = model.layout, model.layout.skeleton
    metadata = {
        "fps": model.fps,
        "representation": REPRESENTATION,
        "order": model.dynamics.order,
        "num_states": model.num_states,
        "num_controls": model.num_controls,
        "num_components": model.control_prior.num_components,
        "joint_names": list(skel.names),
        "feature_names": layout.feature_names(),
        "dynamics_centring": "per-clip mean",
        "training": model.training,
    }
    arrays = {
        "format": np.array(FORMAT_NAME),
        "version": np.array(FORMAT_VERSION),
        "metadata": np.array(json.dumps(metadata, sort_keys=True)),
        "skeleton_parents": skel.parents,
        "skeleton_offsets_m": skel.offsets_m,
        "skeleton_end_sites_m": skel.end_sites_m,
        "layout_body_root": np.array(layout.body_root),
        "layout_modelled": layout.modelled,
        "layout_reference_rot": layout.reference_rot,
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
    return arrays


def save_model(path: str | Path, model: StatisticalModel) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **model_arrays(model))
    atomic_write_bytes(path, buffer.getvalue())


def load_model(path: str | Path) -> StatisticalModel:
    """Read and validate a model file; any problem is one `InputError` naming the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise InputError(path, "no such model file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(path, f"not a readable model file ({exc})") from None
    try:
        return model_from_arrays(arrays)
    except (KeyError, ValueError, TypeError, IndexError, np.linalg.LinAlgError,
            json.JSONDecodeError) as exc:
        raise InputError(path, f"invalid model file: {exc}") from None


def model_from_arrays(arrays: dict[str, np.ndarray]) -> StatisticalModel:
    if str(arrays.get("format", "")) != FORMAT_NAME:
        raise ValueError(f"not a {FORMAT_NAME} file")
    version = int(arrays["version"])
    if version != FORMAT_VERSION:
        raise ValueError(f"format version {version}; this pantomap reads version "
                         f"{FORMAT_VERSION}")
    meta = json.loads(str(arrays["metadata"]))
    skeleton = Skeleton(tuple(meta["joint_names"]), arrays["skeleton_parents"],
                        arrays["skeleton_offsets_m"], arrays["skeleton_end_sites_m"])
    layout = PoseLayout(skeleton, int(arrays["layout_body_root"]),
                        arrays["layout_modelled"].astype(bool), arrays["layout_reference_rot"])
    pca = Pca(arrays["pca_basis"], arrays["pca_mean"], arrays["pca_variances"])
    dynamics = LinearDynamics(arrays["dynamics_transition"], arrays["dynamics_control_basis"],
                              arrays["dynamics_control_singular_values"],
                              float(arrays["dynamics_residual_variance_perp"]))
    dy, dx = pca.basis.shape
    checks = {
        "layout_modelled": (layout.modelled.shape == (skeleton.num_joints,)),
        "layout_reference_rot": layout.reference_rot.shape == (skeleton.num_joints, 3, 3),
        "pca_mean": pca.mean.shape == (dy,) and dy == layout.num_features,
        "dynamics_transition": dynamics.transition.ndim == 3
        and dynamics.transition.shape[1:] == (dx, dx),
        "dynamics_control_basis": dynamics.control_basis.ndim == 2
        and dynamics.control_basis.shape[0] == dx,
    }
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ValueError(f"inconsistent shapes in {', '.join(bad)}")
    control_prior = GaussianMixture(arrays["control_prior_weights"],
                                    arrays["control_prior_means"],
                                    arrays["control_prior_covariances"])
    initial_prior = GaussianMixture(arrays["initial_state_prior_weights"],
                                    arrays["initial_state_prior_means"],
                                    arrays["initial_state_prior_covariances"])
    if control_prior.dim != dynamics.control_basis.shape[1] or initial_prior.dim != dx:
        raise ValueError("prior dimensions do not match the model")
    finite = all(np.all(np.isfinite(a)) for k, a in arrays.items()
                 if a.dtype.kind == "f" and k != "skeleton_end_sites_m")
    if not finite:
        raise ValueError("non-finite numbers in the model")
    return StatisticalModel(layout, float(meta["fps"]), pca, dynamics, control_prior,
                            initial_prior, meta.get("training", {}))
