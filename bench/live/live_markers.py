"""The synthetic marker input of `bench.live.bench_live`: the marker sets, the truth's marker tracks
by forward kinematics, and their damage (noise, swaps, dropout, hand blackout)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.types.marker_set import MarkerSet
from solver.kinematics import ancestor_mask, forward_kinematics, points_world

REPO = Path(__file__).resolve().parents[2]
MARKER_SETS = {"six": REPO / "recordings" / "markersets" / "six_joint_centres.toml",
               "dense": REPO / "recordings" / "markersets" / "cmu41.toml"}
INPUTS = ("clean", "damaged")

SEED = 4
NOISE_M = 0.005
DROPOUT = 0.20
BLACKOUT_FRAMES = 30
BLACKOUT_JOINT = "LeftHand"
SWAP_FRACTION = 0.02
DAMAGE_PARTS = ("noise", "swap", "dropout", "blackout")


def marker_tracks(motion, marker_set: MarkerSet) -> np.ndarray:
    """World marker positions (T, M, 3) by forward kinematics."""
    rot_w, pos_w = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                      motion.pos_local_m)
    return points_world(rot_w, pos_w, marker_set.joints, marker_set.offsets_m)


def markers_below(skeleton, marker_set: MarkerSet, joint_name: str) -> np.ndarray:
    """Indices of the markers on a joint or any joint below it."""
    below = ancestor_mask(skeleton.parents)[:, skeleton.index(joint_name)]
    return np.flatnonzero(below[marker_set.joints])


def blackout_frames(num_frames: int) -> np.ndarray:
    start = max((num_frames - BLACKOUT_FRAMES) // 2, 0)
    return np.arange(start, min(start + BLACKOUT_FRAMES, num_frames))


def damage(markers: np.ndarray, hand: np.ndarray, rng: np.random.Generator,
           parts: tuple[str, ...] = DAMAGE_PARTS) -> np.ndarray:
    """The damaged copy of clean markers (T, M, 3): noise, swaps, dropout, hand blackout, or
    only the named ``parts`` of these (to measure what each costs)."""
    t, m, _ = markers.shape
    out = markers.copy()
    if "noise" in parts:
        out += rng.normal(0.0, NOISE_M, markers.shape)
    if "swap" in parts:
        for f in rng.choice(t, size=int(round(SWAP_FRACTION * t)), replace=False):
            a, b = rng.choice(m, size=2, replace=False)
            out[f, [a, b]] = out[f, [b, a]]
    if "dropout" in parts:
        out[rng.random((t, m)) < DROPOUT] = np.nan
    if "blackout" in parts:
        out[np.ix_(blackout_frames(t), hand)] = np.nan
    return out


def offset_ranges(marker_set: MarkerSet, skeleton) -> dict:
    """Offsets' distance from their joint and from the bone (nearest segment from the joint to
    a child or end site, rest pose), metres."""
    to_bone = []
    for j, off in zip(marker_set.joints, marker_set.offsets_m):
        ends = [skeleton.offsets_m[c] for c in skeleton.children(int(j))]
        if np.any(skeleton.end_sites_m[j]):
            ends.append(skeleton.end_sites_m[j])
        dist = [np.linalg.norm(off)]
        for e in ends:
            s = np.clip(off @ e / max(e @ e, 1e-12), 0.0, 1.0)
            dist.append(np.linalg.norm(off - s * e))
        to_bone.append(min(dist))
    norm = np.linalg.norm(marker_set.offsets_m, axis=1)
    to_bone = np.array(to_bone)
    return {"markers": marker_set.num_markers,
            "from_joint_m": [float(norm.min()), float(norm.max())],
            "from_bone_m": [float(to_bone.min()), float(to_bone.max())],
            "from_bone_3_8cm": int(np.sum((to_bone >= 0.03) & (to_bone <= 0.08)))}
