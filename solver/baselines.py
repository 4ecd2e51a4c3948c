"""The paper's baselines (§6.3), built on the same objective and constraint code as MAP.

interp
    linear interpolation of the key frames (`solver.synthesis.interpolate_keys`).
ik
    trajectory inverse kinematics without a prior: the constraints plus a penalty on velocity
    changes of the pose features y (``|y_t - 2 y_{t-1} + y_{t-2}|^2``), in the full pose space.
pca-ik
    the same in the model's PCA subspace: velocity changes of the states x.

Both are expressed as a `StatisticalModel` whose "dynamics" are constant velocity with no
controls, so `solver.synthesis.synthesise` solves them unchanged. The smoothness weight is
the MAP model's own ``1 / sigma_perp^2``, so the three solves weigh motion alike; a model with
no residual outside its controls (du = dx, sigma_perp = 0) gives its mean innovation variance
per state dimension instead (`smoothness_variance`), where 1 / 0 would drown the constraints.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from solver.gmm import GaussianMixture
from solver.model import LinearDynamics, Pca, StatisticalModel, smooth_motion_transition

#: Variance of the (nearly flat) initial-state prior of the baselines, per state dimension.
FLAT_PRIOR_VARIANCE = 1e4


def smoothness_variance(model: StatisticalModel) -> float:
    """The variance the baselines' smoothness term is weighted by (module docstring):
    sigma_perp^2, or, when it is zero, ``(trace(cov u) + (dx - du) sigma_perp^2) / dx`` with
    the control prior's overall covariance."""
    dyn = model.dynamics
    if dyn.residual_variance_perp > 0:
        return dyn.residual_variance_perp
    _, cov = model.control_prior.moments()
    return float(np.trace(cov) / model.num_states)


def smoothness_model(model: StatisticalModel, space: str) -> StatisticalModel:
    """The ik (``space="pose"``) or pca-ik (``space="pca"``) baseline as a model."""
    if space == "pose":
        dy = model.pca.basis.shape[0]
        pca = Pca(np.eye(dy), model.pca.mean, np.ones(dy))
    elif space == "pca":
        pca = model.pca
    else:
        raise ValueError(f"unknown baseline space {space!r}")
    dx = pca.basis.shape[1]
    dynamics = LinearDynamics(smooth_motion_transition(2, dx), np.zeros((dx, 0)),
                              np.zeros(dx), smoothness_variance(model))
    no_controls = GaussianMixture(np.ones(1), np.zeros((1, 0)), np.zeros((1, 0, 0)))
    flat = GaussianMixture(np.ones(1), np.zeros((1, dx)),
                           FLAT_PRIOR_VARIANCE * np.eye(dx)[None])
    return replace(model, pca=pca, dynamics=dynamics, control_prior=no_controls,
                   initial_state_prior=flat, calibration=None,
                   training={**model.training, "baseline": space})
