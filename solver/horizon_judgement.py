"""What the receding horizon makes of its markers and of its own certainty: each marker's
noise scale, the arrival test of a new frame's markers against their predictive covariance,
and the joints' posterior scales with a take's style (`solver.posterior`); a part of
`solver.horizon.RecedingHorizon` (`MarkerJudgement`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from solver.horizon_equations import Linearisation, median_of_few, with_marker_blocks
from solver.marker_noise import inlier_probability, isotropic, robust_sigma_m
from solver.posterior import (dense_frame_covariance, joint_position_sigma_m, state_offset_map,
                              style_bias, with_style)


class MarkerJudgement:
    """`RecedingHorizon`'s markers' noise, arrival test and posterior (module docstring); the
    state they read is `RecedingHorizon`'s."""

    def _take_noise(self, markers_world_m: np.ndarray) -> None:
        """The new frame's markers into the track the markers' noise scales are measured
        on (`_measure_noise`)."""
        self._recent_markers_m.append(markers_world_m)

    def _measure_noise(self) -> None:
        """The markers' noise scales (`robust_sigma_m`) from their tracks up to the last
        frame, for the next one's weights and arrival test (`prepare`: off the frame's
        latency; a frame's own markers would move its scale by a thirtieth at most); a marker
        without enough of its track seen keeps its last scale."""
        sigma = robust_sigma_m(np.array(self._recent_markers_m))
        self.marker_sigma_m = np.where(np.isnan(sigma), self.marker_sigma_m, sigma)

    def _predictive_covariance(self, lin: "Linearisation") -> np.ndarray:
        """(M, 3, 3) ``J P J^T``, the newest frame's markers' covariance from the body, P the
        warm start's posterior covariance of the newest frame given the history's prior, the
        priors and the window's older markers: all that is known before the markers arrive
        (`prepare`)."""
        n = lin.v.shape[1]
        older = self._marker_weights()                                     # F - 1 frames
        exact = self._eliminated(lin, 0.0)
        normal = with_marker_blocks(exact.normal, self._weighted_jacobian(
            lin, older["marker_weights"], older["shapes"]), 0)
        cov = dense_frame_covariance(normal, len(lin.v) - lin.num_history - 1, n)
        jac = lin.jac_v[-1]                                                  # (M, 3, n)
        return np.einsum("man,nk,mbk->mab", jac, cov, jac)

    def _inlier_probabilities(self, lin: "Linearisation") -> np.ndarray:
        """(M,) each newest marker's probability of being a measurement of its point rather
        than a swap or a ghost (`solver.marker_noise.inlier_probability`), from its
        prediction error (observed against the warm start's position) under the predictive
        covariance (`_predictive_covariance`). When most markers fail it, the body is off,
        not the markers: all are taken in. A marker that has failed it in every frame it was
        seen in for ``noise_s`` seconds is taken in again: a swap or ghost lasts a frame or a
        few, a marker the body keeps missing is the body's error (it lost the marker and
        drifted)."""
        if self._padding:          # no dynamics reach the newest frame yet: no prediction
            return np.ones(len(self.marker_joints))
        error = self.targets[-1] - lin.points[-1]
        seen = ~np.any(np.isnan(error), axis=1)
        prob = np.zeros(len(error))
        observed = self._arriving[1]             # the observations' own covariances
        predictive = lin.predictive_m2 + np.where(np.isnan(observed), isotropic(
            self.marker_sigma_m), observed)
        prob[seen] = inlier_probability(error[seen], predictive[seen])
        if seen.any() and median_of_few(prob[seen]) < 0.5:
            prob[seen] = 1.0
        trusted = self._trusted > 0
        prob[trusted & seen] = 1.0
        self._trusted = np.maximum(self._trusted - 1, 0)
        self._rejected_run = np.where(seen & (prob < 0.5), self._rejected_run + 1,
                                      np.where(seen, 0, self._rejected_run))
        back = self._rejected_run >= self._readmit_frames
        prob[back], self._rejected_run[back] = 1.0, 0
        return prob

    def joint_sigma_m(self, back: int = 0) -> np.ndarray:
        """(J,) the posterior scale (m) of each joint's world position in the window's frame
        ``back`` frames before the newest (`solver.posterior`), from the Gauss-Newton
        Hessian of the last solve, the history's uncertainty included (`history_prior`), and
        the bias a take's style leaves where only the prior sees the pose. The frame
        ``emitted_lag`` back is the one `step` gave out; `trailing` gives the ones after it."""
        f_count, n = self.variables.shape
        k = f_count - 1 - back
        if not 0 <= k < f_count:
            raise ValueError(f"no frame {back} back in a window of {f_count}")
        lin, terms = self._posterior
        _, normal, _ = self._normal_equations(lin, terms)
        bias, solve = self._style_bias(normal, normal - lin.prior_normal, lin.num_history)
        rows = slice((lin.num_history + k) * n, (lin.num_history + k + 1) * n)
        select = np.zeros((len(normal), n))
        select[rows] = np.eye(n)
        cov_v = solve(select)[rows]
        if bias is not None:
            cov_v = with_style(cov_v, bias[rows], self.model.calibration.style_covariance)
        return joint_position_sigma_m(self.layout, self.model.pca, self.variables[k:k + 1],
                                      cov_v[None])[0]

    @property
    def _tracks_style(self) -> bool:
        """The style's bias is tracked: asked for (`HorizonSettings.uncertainty`), and the
        model has a style covariance (`Calibration.style_covariance`)."""
        return (self.settings.uncertainty
                and self.model.calibration.style_covariance is not None)

    def _style_bias(self, normal: np.ndarray, data_normal: np.ndarray, num_history: int
                    ) -> tuple[np.ndarray | None, object]:
        """The bias map G (rows of ``normal``, dx) of a style offset (`solver.posterior`):
        ``data_normal`` the markers' part of ``normal``, the first ``num_history`` frames the
        history's, with its prior (`history_prior`) and its own bias map; and the solve by
        ``normal`` it used. G is None unless the style is tracked (`_tracks_style`)."""
        factor = cho_factor(normal + 1e-12 * np.eye(len(normal)), check_finite=False)

        def solve(rhs):
            return cho_solve(factor, rhs, check_finite=False)

        if not self._tracks_style:
            return None, solve
        style = self.model.calibration.style_covariance
        n = self.frame_size
        offset = state_offset_map(len(normal) // n, n, len(style))
        rhs = data_normal @ offset
        h = num_history * n
        if h:
            history_bias = (-offset[:h] if self._history_style_bias is None
                            else self._history_style_bias)
            rhs[:h] += self.history_prior.information @ (offset[:h] + history_bias)
        return style_bias(solve, rhs, offset), solve
