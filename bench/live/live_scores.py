"""The metrics of `bench.live.bench_live`: a solved clip against its truth (joint position, angles,
jitter, toe skate, blacked-out hand, marker residual).

The benchmark is described in the docstring of `bench.live.bench_live`; "module docstring"
below means that one.
"""

from __future__ import annotations

import numpy as np

from bench.offline.bench_keyframes import foot_contacts
from bench.common import COVERAGE_SIGMAS
from bench.live.live_markers import blackout_frames
from runtime.types.marker_set import MarkerSet
from solver.conventions import UP_AXIS_INDEX
from solver.kinematics import ancestor_mask, forward_kinematics, points_world
from solver.rotations import geodesic_angle

METRICS = ("cm", "deg", "deg_obs", "jitter", "skate_cm", "skate_truth_cm", "hand_cm",
           "marker_cm", "ms_per_frame", "coverage", "sigma_marked_cm", "sigma_unmarked_cm")
WEIGHTS = {"cm": "frames", "deg": "frames", "deg_obs": "frames", "jitter": "frames",
           "skate_cm": "contact_steps", "skate_truth_cm": "contact_steps",
           "hand_cm": "blackout_frames", "marker_cm": "frames", "ms_per_frame": "frames",
           "coverage": "frames", "sigma_marked_cm": "frames", "sigma_unmarked_cm": "frames"}


def observable_joints(layout, marker_set: MarkerSet) -> np.ndarray:
    """Modelled joints whose rotation moves at least one marker (module docstring)."""
    chain = ancestor_mask(layout.skeleton.parents)[marker_set.joints].copy()   # (M, J)
    on_centre = ~np.any(marker_set.offsets_m, axis=1)
    chain[np.flatnonzero(on_centre), marker_set.joints[on_centre]] = False
    return np.flatnonzero(chain.any(axis=0) & layout.modelled)


def toe_skate(pos_world: np.ndarray, contacts) -> tuple[float, int]:
    """Total horizontal travel (m) of the contacts' joints between consecutive contact frames,
    and the number of such steps."""
    ground = [a for a in range(3) if a != UP_AXIS_INDEX]
    total, steps = 0.0, 0
    for c in contacts:
        p = pos_world[c.start:c.end + 1, c.joint][:, ground]
        total += float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        steps += len(p) - 1
    return total, steps


def mean_acceleration(pos_world: np.ndarray) -> float:
    return float(np.linalg.norm(pos_world[2:] - 2 * pos_world[1:-1] + pos_world[:-2],
                                axis=-1).mean())


def score(motion, truth, marker_set, inputs, clean, hand, moving, observable,
          sigma_m: np.ndarray | None = None) -> dict:
    """The metrics of one solved clip (module docstring of `bench.live.bench_live`); with the
    joints' posterior scales sigma_m (T, J), their coverage too (`uncertainty_scores`)."""
    parents = truth.skeleton.parents
    rot_w, pos_w = forward_kinematics(parents, motion.rot_local, motion.pos_local_m)
    _, pos_t = forward_kinematics(parents, truth.rot_local, truth.pos_local_m)
    angle = np.degrees(geodesic_angle(motion.rot_local, truth.rot_local))   # (T, J)
    solved = points_world(rot_w, pos_w, marker_set.joints, marker_set.offsets_m)
    seen = ~np.isnan(inputs[..., 0])
    contacts = foot_contacts(truth)
    skate, steps = toe_skate(pos_w, contacts)
    skate_truth, _ = toe_skate(pos_t, contacts)
    frames = blackout_frames(truth.num_frames)
    hand_err = np.linalg.norm(solved[np.ix_(frames, hand)] - clean[np.ix_(frames, hand)],
                              axis=-1)
    out = {"frames": truth.num_frames,
           "cm": float(100 * np.linalg.norm(pos_w - pos_t, axis=-1).mean()),
           "deg": float(angle[:, moving].mean()),
           "deg_obs": float(angle[:, observable].mean()),
           "jitter": mean_acceleration(pos_w) / mean_acceleration(pos_t),
           "contact_steps": steps, "blackout_frames": len(frames),
           "hand_cm": float(100 * hand_err.mean()),
           "marker_cm": float(100 * np.median(np.linalg.norm(solved - inputs, axis=-1)[seen]))}
    if steps:
        out["skate_cm"] = 100 * skate / steps
        out["skate_truth_cm"] = 100 * skate_truth / steps
    if sigma_m is not None:
        out.update(uncertainty_scores(np.linalg.norm(pos_w - pos_t, axis=-1), sigma_m,
                                      np.unique(marker_set.joints)))
    return out


def uncertainty_scores(error_m: np.ndarray, sigma_m: np.ndarray, marked: np.ndarray) -> dict:
    """Calibration of posterior scales (T, J) against true joint errors (T, J): the share
    within `COVERAGE_SIGMAS` sigma (issue 17: 85-99 %), and the mean sigma of the joints that
    carry a marker and of the others (cm)."""
    unmarked = np.setdiff1d(np.arange(error_m.shape[1]), marked)
    return {"coverage": float(np.mean(error_m <= COVERAGE_SIGMAS * sigma_m)),
            "sigma_marked_cm": float(100 * sigma_m[:, marked].mean()),
            "sigma_unmarked_cm": float(100 * sigma_m[:, unmarked].mean())}
