"""How well the learned linear system represents motion it was not trained on (paper Fig. 2).

Reconstruction of a test clip, the definition every figure in BENCHMARKS.md uses:

1. Project the clip's pose features into the training PCA: ``x_n = C^T (y_n - D)``, and centre
   them on the clip's own mean state ``mu`` (the dynamics describe motion about a clip mean;
   the solver anchors that mean from the user's keys).
2. Take the first ``m`` states as given (the paper's initial state ``x_{1:m}``).
3. For every later frame, step the learned system from the clip's preceding states with its
   best control: predict ``p_n = sum_i A_i x_{n-i}``, choose ``u_n = B^T (x_n - p_n)`` (least
   squares; B is orthonormal) and reconstruct ``xhat_n = p_n + B u_n``. The error left is the
   part of the innovation ``z_n = x_n - p_n`` (Eq. 7) outside span(B): with ``du = 0`` it is the
   whole one-step prediction error of the free system, with ``du = dx`` it is zero.
4. Map back, ``yhat_n = C (xhat_n + mu) + D``, and compare with the *original* clip, so PCA
   truncation counts in the error too.

Why one step: driving the system from its *own* reconstructed history instead (a closed loop)
lets the error outside span(B) accumulate without bound, since the dynamics of smooth motion
are close to an integrator; measured on held-out CMU walks that gives 20-50 deg/joint for every
du < dx, and hides the trend with m and du that the paper's figure shows.
"""

from __future__ import annotations

import numpy as np

from solver.rotations import geodesic_angle


def reconstruct_states(transition: np.ndarray, control_bases: np.ndarray,
                       states: np.ndarray) -> np.ndarray:
    """The learned system stepped from each frame's true history with its best control
    (steps 2-3 above), for several control bases at once.

    transition : (m, dx, dx); control_bases : (V, dx, dx) projectors ``B B^T`` (one per
    variant, e.g. per du); states : (T, dx) centred. Returns (V, T, dx).
    """
    m = transition.shape[0]
    t = len(states)
    out = np.empty((control_bases.shape[0],) + states.shape)
    out[:, :m] = states[:m]
    if t > m:
        predicted = sum(states[m - i:t - i] @ transition[i - 1].T for i in range(1, m + 1))
        innovation = states[m:] - predicted
        out[:, m:] = predicted + innovation @ np.swapaxes(control_bases, -1, -2)
    return out


def control_projectors(left_singular_vectors: np.ndarray, num_controls: np.ndarray
                       ) -> np.ndarray:
    """``B B^T`` for ``B = W[:, :du]`` for each du in num_controls. -> (V, dx, dx)."""
    return np.stack([left_singular_vectors[:, :du] @ left_singular_vectors[:, :du].T
                     for du in num_controls])


def rotation_errors_deg(rot_a: np.ndarray, rot_b: np.ndarray, joints: np.ndarray) -> float:
    """Mean geodesic angle in degrees over frames and the given joints. rot_*: (T, J, 3, 3)."""
    return float(np.degrees(np.mean(geodesic_angle(rot_a[:, joints], rot_b[:, joints]))))


def position_errors_cm(pos_a: np.ndarray, pos_b: np.ndarray) -> float:
    """Mean Euclidean distance in centimetres over frames and joints. pos_*: (T, J, 3) m."""
    return float(100.0 * np.mean(np.linalg.norm(pos_a - pos_b, axis=-1)))
