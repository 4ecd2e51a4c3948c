"""The rest pose's markers, and placing them on an observed cloud of points: the labeller's
bootstrap (`capture.labelling`), when the performer stands in the skeleton's rest pose.

The fit is rigid with a rotation about the world's up axis only (the performer stands
upright): a search over headings, each refined by a few steps of trimmed ICP, all starts at
once (`align_rest_pose`).
"""

from __future__ import annotations

import numpy as np

from capture.point_distances import nearest_of
from solver.conventions import UP_AXIS_INDEX
from solver.kinematics import forward_kinematics, points_world
from solver.rotations import yaw_matrix

__all__ = ["rest_pose", "rest_pose_markers", "place_rest_markers", "rest_pose_candidates",
           "refined_rest_poses", "rest_pose_scores", "align_rest_pose"]

#: The two horizontal axes (the ground plane), for the heading fit.
_GROUND = [a for a in range(3) if a != UP_AXIS_INDEX]


def rest_pose(skeleton) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (J, 3, 3) and joint positions (J, 3) of the skeleton's rest pose (every
    local rotation the identity, the root at its rest offset), metres."""
    j = skeleton.num_joints
    return forward_kinematics(skeleton.parents, np.broadcast_to(np.eye(3), (j, 3, 3)),
                              skeleton.offsets_m)


def rest_pose_markers(skeleton, marker_set) -> np.ndarray:
    """Markers (M, 3) of the skeleton's rest pose (`rest_pose`), world frame, metres."""
    rot_world, pos_world = rest_pose(skeleton)
    return points_world(rot_world, pos_world, marker_set.joints, marker_set.offsets_m)


def _yaw_procrustes(source: np.ndarray, targets: np.ndarray, weights: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Headings (S,) and translations (S, 3) minimising ``sum_k w_sk |yaw(h_s) source_k + t_s -
    target_sk|²``: source (K, 3), targets (S, K, 3), weights (S, K) (bool: pairs kept), each
    of the S problems with a pair kept."""
    w = weights.astype(float)
    total = w.sum(axis=1)[:, None]
    cs = (w @ source) / total                                           # (S, 3)
    ct = np.einsum("sk,skc->sc", w, targets) / total
    a = source[None, :, _GROUND] - cs[:, None, _GROUND]                 # (S, K, 2)
    b = targets[..., _GROUND] - ct[:, None, _GROUND]
    # yaw_matrix(h) maps ground (x, z) to (x cos h + z sin h, -x sin h + z cos h) (Y up):
    # b . R a = cos h (a . b) + sin h (a_z b_x - a_x b_z), largest at this h.
    cross = np.einsum("sk,sk->s", w, a[..., 1] * b[..., 0] - a[..., 0] * b[..., 1])
    dot = np.einsum("sk,skc->s", w, a * b)
    headings = np.arctan2(cross, dot)
    return headings, ct - np.einsum("sij,sj->si", yaw_matrix(headings), cs)


def _place_all(rest: np.ndarray, headings: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(S, M, 3): the rest markers (M, 3) turned by each of S headings and shifted by each of
    S translations (S, 3)."""
    return rest @ np.swapaxes(yaw_matrix(headings), 1, 2) + translations[:, None]


def place_rest_markers(rest: np.ndarray, heading: float, translation: np.ndarray) -> np.ndarray:
    """`_place_all` of one heading and translation (3,): (M, 3)."""
    return _place_all(rest, np.array([heading]), np.asarray(translation)[None])[0]


def rest_pose_candidates(rest_world_m: np.ndarray, points_world_m: np.ndarray, gate_m: float,
                         start: tuple[float, np.ndarray] | None = None,
                         heading_steps: int = 36, iterations: int = 8
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The rest-pose markers placed on an observed cloud, every way a search finds: headings
    about up (K,) and translations (K, 3) of the distinct end poses, in the starts' order.

    rest_world_m : (M, 3) rest-pose markers (any placement); points_world_m : (P, 3), with
    ghosts and without the markers not seen. Trimmed ICP: every marker's nearest point, pairs
    farther than ``max(gate_m, shrinking search radius)`` dropped, a yaw-and-translation
    Procrustes step on the rest. From ``start`` (heading, translation) if given
    (`refined_rest_poses`), else from each of ``heading_steps`` headings with the centroids
    matched (the median of the points against the rest markers' centre).
    """
    rest = np.asarray(rest_world_m, dtype=float)
    points = np.asarray(points_world_m, dtype=float)
    if start is not None:
        return refined_rest_poses(rest, points, gate_m, np.array([float(start[0])]),
                                  np.asarray(start[1], dtype=float).reshape(1, 3),
                                  iterations)[1:]
    headings = np.arange(heading_steps) * (2 * np.pi / heading_steps)
    translations = np.median(points, axis=0) - yaw_matrix(headings) @ rest.mean(axis=0)
    radii = list(np.geomspace(max(4 * gate_m, 0.5), gate_m, iterations))
    poses = _trimmed_icp(rest, points, nearest_of(points), headings, translations, radii)
    return poses[1], poses[2]


def refined_rest_poses(rest_world_m: np.ndarray, points_world_m: np.ndarray, gate_m: float,
                       headings: np.ndarray, translations: np.ndarray, iterations: int = 8
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The placements (headings (S,), translations (S, 3)) of the rest-pose markers moved on
    to a cloud (P, 3) by `rest_pose_candidates`'s ICP at ``gate_m``: (the index of the start
    each distinct end pose came from, the first of those that end alike (K,), headings (K,),
    translations (K, 3))."""
    rest = np.asarray(rest_world_m, dtype=float)
    points = np.asarray(points_world_m, dtype=float)
    return _trimmed_icp(rest, points, nearest_of(points), np.asarray(headings, dtype=float),
                        np.asarray(translations, dtype=float).reshape(-1, 3),
                        [gate_m] * iterations)


def rest_pose_scores(rest_world_m: np.ndarray, points_world_m: np.ndarray,
                     headings: np.ndarray, translations: np.ndarray, gate_m: float
                     ) -> np.ndarray:
    """How well each placement (headings (K,), translations (K, 3)) of the rest-pose markers
    fits a cloud (P, 3): the mean over markers of the squared distance to the nearest point,
    capped at ``gate_m²`` (K,); lower is better."""
    placed = _place_all(np.asarray(rest_world_m, dtype=float), headings, translations)
    _, d2 = nearest_of(np.asarray(points_world_m, dtype=float))(placed)
    return np.mean(np.minimum(d2, gate_m ** 2), axis=1)


def align_rest_pose(rest_world_m: np.ndarray, points_world_m: np.ndarray, gate_m: float,
                    start: tuple[float, np.ndarray] | None = None, heading_steps: int = 36,
                    iterations: int = 8) -> tuple[float, np.ndarray, float]:
    """The best of `rest_pose_candidates` (arguments as there) by `rest_pose_scores`, the
    first start's of equal scores: (heading, translation, score)."""
    headings, translations = rest_pose_candidates(rest_world_m, points_world_m, gate_m, start,
                                                  heading_steps, iterations)
    scores = rest_pose_scores(rest_world_m, points_world_m, headings, translations, gate_m)
    best = int(np.argmin(scores))                       # the first of equal scores
    return float(headings[best]), translations[best], float(scores[best])


def _first_of_equal_rows(rows: np.ndarray) -> np.ndarray:
    """Indices (increasing) of the rows of (N, C) not equal to an earlier row."""
    first: dict[tuple, int] = {}
    for i, row in enumerate(map(tuple, rows.tolist())):
        first.setdefault(row, i)
    return np.fromiter(first.values(), dtype=np.int64, count=len(first))


def _trimmed_icp(rest: np.ndarray, points: np.ndarray, nearest_point, headings: np.ndarray,
                 translations: np.ndarray, radii) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ICP of `align_rest_pose` from S starts at once (headings (S,), translations
    (S, 3)), one step per radius, ``nearest_point`` the `nearest_of` the points; a start with fewer
    than three pairs within the radius stops where it is (the radii never grow, so it would not get
    more), and so does one that pairs as in its last step at the same radius (a fixed point: the
    same pose, bit for bit). Starts that step to the same pose go the same way from then on, so only
    the first of them goes on. Returns (start indices (K,), headings (K,), translations (K, 3)) of
    the distinct end poses, in the starts' order."""
    index = np.arange(len(headings))
    done = []
    pairing = None
    for step, radius in enumerate(radii):
        if not len(index):
            break
        nearest, d2 = nearest_point(_place_all(rest, headings, translations))  # (S, M)
        close = d2 < radius ** 2
        stop = close.sum(axis=1) < 3
        if step and radius == radii[step - 1]:
            # The same pairs as last step: the same pose again, and so on for ever.
            stop |= np.all(np.where(close, nearest, -1) == pairing, axis=1)
        done.append((index[stop], headings[stop], translations[stop]))
        go = ~stop
        index, nearest, close = index[go], nearest[go], close[go]
        headings, translations = _yaw_procrustes(rest, points[nearest], close)
        first = _first_of_equal_rows(np.column_stack([headings, translations]))
        index, headings, translations = index[first], headings[first], translations[first]
        pairing = np.where(close, nearest, -1)[first]
    done.append((index, headings, translations))
    index, headings, translations = (np.concatenate(part) for part in zip(*done))
    order = np.argsort(index)
    return index[order], headings[order], translations[order]
