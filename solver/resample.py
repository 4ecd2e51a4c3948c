"""Changing the frame rate of motions and point tracks (e.g. 120 Hz capture -> 30 Hz model).

Output frame k is at time ``k / fps_out`` for ``k = 0 .. floor((T - 1) * fps_out / fps_in +
1e-9)``, so the output never extends past the last input frame. Each output sample lies between
two neighbouring input frames: rotations are interpolated along the geodesic
(`solver.rotations.slerp`), positions linearly. An output time that falls on an input frame
(every frame when ``fps_in / fps_out`` is an integer, e.g. 120 -> 30 Hz) is a copy of that
input frame, bit for bit.
"""

from __future__ import annotations

import numpy as np

from solver.rotations import slerp
from solver.skeleton import Motion

#: Slack on the last output frame: ``(T - 1) * fps_out / fps_in`` a hair under an integer
#: (119.88 -> 29.97 Hz) still includes that frame.
_COUNT_SLACK = 1e-9
#: An input position within this many frames of an integer is that frame exactly.
_SNAP_FRAMES = 1e-9


def _check_fps(name: str, fps: float) -> float:
    value = float(fps)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive frame rate, got {fps!r}")
    return value


def _num_frames_out(num_frames_in: int, fps_in: float, fps_out: float) -> int:
    if num_frames_in == 0:
        return 0
    return int(np.floor((num_frames_in - 1) * fps_out / fps_in + _COUNT_SLACK)) + 1


def resample_times(num_frames_in: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Output sample times in seconds, ``k / fps_out``, from 0 up to the last input frame time.

    Returns a (K,) float array, empty when ``num_frames_in`` is 0.
    """
    n = int(num_frames_in)
    if n != num_frames_in or n < 0:
        raise ValueError(f"num_frames_in must be a non-negative integer, got {num_frames_in!r}")
    fps_in = _check_fps("fps_in", fps_in)
    fps_out = _check_fps("fps_out", fps_out)
    return np.arange(_num_frames_out(n, fps_in, fps_out)) / fps_out


def _neighbours(num_frames_in: int, fps_in: float, fps_out: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each output frame: input frames i0 <= i1 and the weight w of i1, in [0, 1).

    Where the output time falls on an input frame, i1 == i0 and w == 0.
    """
    k = np.arange(_num_frames_out(num_frames_in, fps_in, fps_out), dtype=np.float64)
    u = k * fps_in / fps_out                       # fractional input frame of each output frame
    nearest = np.rint(u)
    tol = np.maximum(_SNAP_FRAMES, 8.0 * np.finfo(float).eps * u)
    u = np.where(np.abs(u - nearest) <= tol, nearest, u)
    i0 = np.minimum(np.floor(u), num_frames_in - 1).astype(np.int64)
    w = u - i0
    on_frame = w <= 0.0
    w = np.where(on_frame, 0.0, w)
    i1 = np.where(on_frame, i0, np.minimum(i0 + 1, num_frames_in - 1))
    return i0, i1, w


def resample_points(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling of points over time.

    positions : (T, ..., 3) array; NaN marks a missing measurement.
    Returns (K, ..., 3) float64 with K from `resample_times`. An output sample is NaN where
    either input frame it is interpolated from is NaN (only the one frame when it falls on an
    input frame).
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-1] != 3:
        raise ValueError(f"positions must be (T, ..., 3), got {positions.shape}")
    fps_in = _check_fps("fps_in", fps_in)
    fps_out = _check_fps("fps_out", fps_out)
    i0, i1, w = _neighbours(positions.shape[0], fps_in, fps_out)
    wb = w.reshape((-1,) + (1,) * (positions.ndim - 1))
    a, b = positions[i0], positions[i1]
    out = (1.0 - wb) * a + wb * b
    on_frame = w == 0.0
    out[on_frame] = a[on_frame]                    # exact copies, NaN only if that frame is NaN
    nan = np.any(np.isnan(a) | np.isnan(b), axis=-1)
    out[nan] = np.nan
    return out


def resample_rotations(rotations: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Geodesic (slerp) resampling of rotation matrices over time.

    rotations : (T, ..., 3, 3). Returns (K, ..., 3, 3), frames on input frames copied exactly.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim < 3 or rotations.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must be (T, ..., 3, 3), got {rotations.shape}")
    fps_in = _check_fps("fps_in", fps_in)
    fps_out = _check_fps("fps_out", fps_out)
    i0, i1, w = _neighbours(rotations.shape[0], fps_in, fps_out)
    out = rotations[i0].copy()
    between = np.flatnonzero(w > 0.0)
    if between.size:
        weight = np.broadcast_to(w[between].reshape((-1,) + (1,) * (rotations.ndim - 3)),
                                 (between.size,) + rotations.shape[1:-2])
        out[between] = slerp(rotations[i0[between]], rotations[i1[between]], weight)
    return out


def resample_motion(motion: Motion, fps_out: float) -> Motion:
    """The motion at ``fps_out``: rotations slerped, local translations linear.

    The output has `resample_times` frames; at the same rate it equals the input exactly.
    """
    fps_out = _check_fps("fps_out", fps_out)
    rot = resample_rotations(motion.rot_local, motion.fps, fps_out)
    pos = resample_points(motion.pos_local_m, motion.fps, fps_out)
    return Motion(motion.skeleton, rot, pos, fps_out)
