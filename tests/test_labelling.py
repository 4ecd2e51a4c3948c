"""Labelling: rest-pose bootstrap, tracking by optimal assignment, ghosts, missing markers."""

import numpy as np
import pytest

from capture.assignment import assign, repair_rigid_groups
from capture.labelling import Labeller
from capture.rest_pose_fit import align_rest_pose, rest_pose_markers
from runtime.formats.bvh import load_bvh_motion
from runtime.types.marker_set import load_marker_set
from solver.rotations import yaw_matrix
from conftest import REPO_ROOT

RNG = np.random.default_rng(9)
def _ns(frame):
    return round(frame * 1e9 / 30)


@pytest.fixture(scope="module")
def cmu():
    motion, _, _ = load_bvh_motion(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")
    markers = load_marker_set(REPO_ROOT / "recordings" / "markersets" / "cmu41.toml",
                              motion.skeleton)
    return motion.skeleton, markers


def test_rest_pose_markers_are_summed_offsets(cmu):
    skeleton, _ = cmu
    from runtime.types.marker_set import parse_marker_set
    six = parse_marker_set('[markers.F]\njoint = "LeftFoot"\noffset = [0.0, 0.1, 0.0]\n',
                           skeleton)
    chain = [skeleton.index(n) for n in ("Hips", "LHipJoint", "LeftUpLeg", "LeftLeg",
                                         "LeftFoot")]
    expected = skeleton.offsets_m[chain].sum(axis=0) + [0, 0.1, 0]
    np.testing.assert_allclose(rest_pose_markers(skeleton, six)[0], expected, atol=1e-12)


def _placed(rest, heading, shift):
    return rest @ yaw_matrix(np.array(heading)).T + shift


def test_align_rest_pose_finds_heading_and_position(cmu):
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    seen = _placed(rest, 2.2, [1.0, 0.9, -0.5])[5:]           # five markers unseen
    heading, shift, _ = align_rest_pose(rest, seen, 0.1)
    np.testing.assert_allclose(_placed(rest, heading, shift), _placed(rest, 2.2,
                               [1.0, 0.9, -0.5]), atol=1e-6)


def test_bootstrap_labels_all_then_tracks_with_ghosts_missing_and_swaps(cmu):
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    m = len(rest)
    labeller = Labeller(markers.names, rest)
    truth = _placed(rest, -1.0, [0.3, 0.95, 1.2])
    velocity = np.array([0.02, 0.0, 0.03])                  # metres per frame, body walking
    hidden = 7
    stamp = 0
    for frame in range(40):
        assert labeller.label_epoch == 0                     # one fit from the first frame
        stamp = _ns(frame)
        pts = truth + velocity * frame + RNG.normal(0, 0.002, truth.shape)
        keep = np.ones(m, bool)
        if 20 <= frame < 25:
            keep[hidden] = False                             # occluded for five frames
        ghosts = np.array([[3.0, 0.1, 3.0], [-2.0, 1.0, 0.0]]) + 0.01 * frame
        order = RNG.permutation(int(keep.sum()) + 2)         # any order, swaps included
        cloud = np.concatenate([pts[keep], ghosts])[order]
        result = labeller.label(cloud, stamp)
        assert result.ghosts == 2
        assert result.bootstrapping == (frame < 15)
        labelled = ~np.isnan(result.positions_world_m[:, 0])
        np.testing.assert_array_equal(labelled, keep)
        np.testing.assert_allclose(result.positions_world_m[keep], pts[keep], atol=1e-12)


def test_the_bootstrap_takes_the_fit_all_its_frames_agree_on(cmu):
    """A first frame whose points fit the rest pose turned half round best (most of them are
    a decoy body facing away, half a metre off) does not set the fit:
    from the second frame on every marker is labelled as the frames together say (and the
    labelling's epoch counts the turn, for a solver that followed the first frame's), and at
    the bootstrap's end the first frame is labelled by that fit too (the noise it measures is
    the points', not the decoy's)."""
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    m = len(rest)
    labeller = Labeller(markers.names, rest)
    truth = _placed(rest, 0.4, [0.3, 0.95, 1.2])
    centre = truth.mean(axis=0)
    decoy = (truth - centre) @ yaw_matrix(np.array(np.pi)).T + centre + [0.5, 0.0, 0.0]
    first = np.concatenate([truth[:4], decoy[10:31]])
    turned = align_rest_pose(rest, first, 0.1)[0] - (0.4 + np.pi)
    assert abs(np.angle(np.exp(1j * turned))) < 0.05      # the first frame alone: turned
    epochs = []
    for frame in range(20):
        result = labeller.label(first if frame == 0 else truth, _ns(frame))
        epochs.append(labeller.label_epoch)
        if frame == 0:
            continue
        np.testing.assert_array_equal(result.point_of_marker, np.arange(m))
    assert epochs == [0] + [1] * 19          # the first frame's labels were another fit's
    assert not labeller.bootstrapping
    assert np.trace(labeller.noise_covariance_m2) < 1e-12     # every frame labelled alike


def test_external_predictions_follow_a_jump_own_predictions_do_not(cmu):
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    truth = _placed(rest, 0.5, [0.0, 0.95, 0.0])
    results = {}
    for external in (False, True):
        labeller = Labeller(markers.names, rest)
        for frame in range(16):
            labeller.label(truth, _ns(frame))
        assert not labeller.bootstrapping
        jumped = truth + [0.3, 0.0, 0.0]                     # 30 cm in one frame
        results[external] = labeller.label(jumped, _ns(16), jumped if external else None)
    assert np.all(np.isnan(results[False].positions_world_m))
    assert results[False].ghosts == len(rest)
    np.testing.assert_allclose(results[True].positions_world_m, truth + [0.3, 0.0, 0.0])


def test_assign_is_optimal_and_gated():
    expected = np.array([[0.0, 0, 0], [0.1, 0, 0], [np.nan, 0, 0]])
    points = np.array([[0.06, 0, 0], [0.14, 0, 0], [5.0, 0, 0]])
    # Greedy nearest would give marker 1 point 0 (0.04) and leave marker 0 a worse one.
    np.testing.assert_array_equal(assign(expected, points, np.full(3, 0.1)), [0, 1, -1])
    np.testing.assert_array_equal(assign(expected, points, np.full(3, 0.05)), [-1, 1, -1])


def test_rigid_group_swap_is_undone():
    rest = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.25, 0], [1, 1, 1]])
    points = rest + [2.0, 0.0, 0.0]
    swapped = np.array([1, 0, 2, 3])                      # markers 0 and 1 have each other's
    fixed = repair_rigid_groups(swapped, points[[1, 0, 2, 3]][np.argsort([1, 0, 2, 3])],
                                rest, [np.array([0, 1, 2])])
    np.testing.assert_array_equal(fixed, [0, 1, 2, 3])
    np.testing.assert_array_equal(repair_rigid_groups(np.arange(4), points, rest,
                                                      [np.array([0, 1, 2])]), np.arange(4))


def test_nanmedian_axis1_matches_numpy():
    from capture.labelling import _nanmedian_axis1
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = rng.normal(size=(4, 6, 3))
        hidden = rng.random((4, 6)) < 0.5
        hidden[:, 0] = False
        x[hidden] = np.nan
        np.testing.assert_allclose(_nanmedian_axis1(x), np.nanmedian(x, axis=1))


def test_distance_bounds_hold_in_any_pose(cmu):
    from capture.distance_bounds import marker_distance_bounds, marker_reach_m
    from solver.kinematics import forward_kinematics, points_world
    from solver.rotations import matrix_from_rotvec
    skeleton, markers = cmu
    bounds = marker_distance_bounds(skeleton, markers)
    names = list(markers.names)
    rng = np.random.default_rng(3)
    rot = matrix_from_rotvec(rng.normal(0, 1.2, (200, skeleton.num_joints, 3)))
    pos = np.broadcast_to(skeleton.offsets_m, (200,) + skeleton.offsets_m.shape)
    rot_w, pos_w = forward_kinematics(skeleton.parents, rot, pos)
    pts = points_world(rot_w, pos_w, markers.joints, markers.offsets_m)      # (200, M, 3)
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=3)
    bounded = ~np.isnan(bounds[..., 0])
    assert np.all(d[:, bounded] >= bounds[..., 0][bounded] - 1e-9)
    assert np.all(d[:, bounded] <= bounds[..., 1][bounded] + 1e-9)
    ank, hee, toe, fhd = (names.index(n) for n in ("LANK", "LHEE", "LTOE", "LFHD"))
    assert bounds[ank, hee, 0] == bounds[ank, hee, 1] > 0          # one bone: fixed
    assert bounds[ank, toe, 0] < bounds[ank, toe, 1]                # foot and toe: a range
    # far apart: no nearer than touching, no farther than the chain between them, stretched
    reach = marker_reach_m(skeleton, markers)
    assert bounds[ank, fhd, 0] == 0 and bounds[ank, fhd, 1] == reach[ank, fhd]
    # the range is the one the child's turning spans, not wider
    assert np.ptp(d[:, ank, toe]) > 0.8 * np.diff(bounds[ank, toe])[0]


def test_reach_is_the_chain_between_two_markers_stretched_straight():
    from capture.distance_bounds import marker_distance_bounds, marker_reach_m
    from runtime.types.marker_set import MarkerSet
    from solver.skeleton import Skeleton
    # root -> a (0.3 m along x) -> b (0.4 m), and root -> c (0.2 m along -x): a straight line
    skeleton = Skeleton(("root", "a", "b", "c"), np.array([-1, 0, 1, 0]),
                        np.array([[0.0, 1, 0], [0.3, 0, 0], [0.4, 0, 0], [-0.2, 0, 0]]))
    markers = MarkerSet(("on_b", "on_c", "on_a_1", "on_a_2"), np.array([2, 3, 1, 1]),
                        np.array([[0.05, 0, 0], [-0.1, 0, 0], [0.0, 0.1, 0], [0.0, -0.1, 0]]))
    reach = marker_reach_m(skeleton, markers)
    # b's marker to c's: 0.05 + 0.4 + 0.3 + 0.2 + 0.1, the rest pose's straight line itself
    assert reach[0, 1] == pytest.approx(1.05)
    assert reach[0, 1] == pytest.approx(np.linalg.norm(rest_pose_markers(skeleton, markers)[0]
                                                       - rest_pose_markers(skeleton, markers)[1]))
    assert reach[1, 0] == reach[0, 1]
    # two markers on one joint: their fixed distance, not a chain
    assert reach[2, 3] == pytest.approx(0.2)
    bounds = marker_distance_bounds(skeleton, markers)
    assert bounds[0, 1, 0] == 0 and bounds[0, 1, 1] == pytest.approx(1.05)
    assert bounds[2, 3, 0] == bounds[2, 3, 1] == pytest.approx(0.2)
    assert np.isnan(np.diagonal(bounds, axis1=0, axis2=1)).all()        # no bound to itself


def _tetra_bounds():
    from capture.distance_bounds import distance_bounds_from_joints
    rest = np.array([[0.0, 0, 0], [0.05, 0, 0], [0.0, 0.08, 0], [0.0, 0, 0.1], [1.0, 1, 1]])
    return rest, distance_bounds_from_joints(rest, [0, 0, 0, 0, 1])


def test_inconsistent_markers_names_the_one_on_a_neighbours_point():
    from capture.distance_bounds import inconsistent_markers
    rest, bounds = _tetra_bounds()
    seen = rest + [2.0, 0.5, 0.0]
    assert not inconsistent_markers(seen, bounds, 0.01).any()
    stole = seen.copy()
    stole[0], stole[1] = seen[1], np.nan                   # 0 took 1's point, 1 unlabelled
    np.testing.assert_array_equal(inconsistent_markers(stole, bounds, 0.01),
                                  [True, False, False, False, False])
    pair = np.full_like(seen, np.nan)
    pair[[0, 2]] = seen[[1, 2]]                            # two alone: either may be wrong
    np.testing.assert_array_equal(inconsistent_markers(pair, bounds, 0.01),
                                  [True, False, True, False, False])
    np.testing.assert_array_equal(inconsistent_markers(pair, bounds, 0.05), [False] * 5)


def test_assign_consistent_lets_the_owner_claim_its_point():
    from capture.assignment import assign_consistent
    rest, bounds = _tetra_bounds()
    seen = rest + [2.0, 0.5, 0.0]
    points = seen[[1, 2, 3, 4]]                             # marker 0's point hidden
    expected = seen.copy()
    expected[0] = seen[1] + [0.0, 0.0, 0.01]                # 0 predicted 1 cm from 1's point
    expected[1] = seen[1] + [0.0, 0.03, 0.0]                # 1 predicted 3 cm off
    gates = np.full(5, 0.05)
    plain = assign_consistent(expected, points, gates, rest)
    np.testing.assert_array_equal(plain, [0, -1, 1, 2, 3])  # 0 takes 1's point
    checked = assign_consistent(expected, points, gates, rest, (), bounds, 0.01)
    np.testing.assert_array_equal(checked, [-1, 0, 1, 2, 3])
    once = assign_consistent(expected, points, gates, rest, (), bounds, 0.01, passes=1)
    np.testing.assert_array_equal(once, [-1, -1, 1, 2, 3])  # dropped, not yet claimed


def _align_one_start_at_a_time(rest, points, gate_m, start=None, heading_steps=36,
                               iterations=8):
    """align_rest_pose as it was first written: each start's ICP in turn."""
    def place(h, t):
        return rest @ yaw_matrix(np.array(h)).T + t

    def nearest_d2(a):
        return np.sum((a[:, None] - points[None]) ** 2, axis=2)

    def procrustes(src, dst):
        cs, ct = src.mean(axis=0), dst.mean(axis=0)
        a, b = (src - cs)[:, [0, 2]], (dst - ct)[:, [0, 2]]
        h = float(np.arctan2(np.sum(a[:, 1] * b[:, 0] - a[:, 0] * b[:, 1]), np.sum(a * b)))
        return h, ct - yaw_matrix(np.array(h)) @ cs

    if start is not None:
        starts, radii = [start], [gate_m] * iterations
    else:
        centre = np.median(points, axis=0)
        starts = [(h, centre - yaw_matrix(np.array(h)) @ rest.mean(axis=0))
                  for h in np.arange(heading_steps) * (2 * np.pi / heading_steps)]
        radii = np.geomspace(max(4 * gate_m, 0.5), gate_m, iterations)
    best = None
    for h, t in starts:
        for radius in radii:
            d2 = nearest_d2(place(h, t))
            near = np.argmin(d2, axis=1)
            close = d2[np.arange(len(rest)), near] < radius ** 2
            if close.sum() < 3:
                break
            h, t = procrustes(rest[close], points[near[close]])
        score = float(np.mean(np.minimum(nearest_d2(place(h, t)).min(axis=1), gate_m ** 2)))
        if best is None or score < best[2]:
            best = (h, t, score)
    return best


def test_align_rest_pose_all_starts_at_once_as_one_at_a_time(cmu):
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    rng = np.random.default_rng(11)
    for trial in range(12):
        heading, shift = rng.uniform(-np.pi, np.pi), rng.normal(0, 1, 3)
        seen = _placed(rest, heading, shift) + rng.normal(0, 0.01, rest.shape)
        keep = rng.random(len(rest)) < rng.uniform(0.3, 1.0)
        cloud = np.concatenate([seen[keep], shift + rng.uniform(-1.5, 1.5, (5, 3))])
        start = None if trial % 3 else (heading + 0.05, shift + 0.02)
        got = align_rest_pose(rest, cloud, 0.1, start)
        want = _align_one_start_at_a_time(rest, cloud, 0.1, start)
        np.testing.assert_allclose(got[0], want[0], atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], atol=1e-12)
        np.testing.assert_allclose(got[2], want[2], atol=1e-12)


def test_calibrated_bounds_take_the_performers_distances():
    from capture.distance_bounds import calibrated_bounds
    rest = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.3, 0], [1.0, 1, 1]])
    bounds = np.full((4, 4, 2), np.nan)
    bounds[0, 1] = bounds[1, 0] = 0.1                      # one bone: fixed
    bounds[0, 2] = bounds[2, 0] = [0.1, 0.5]               # across a joint: a range
    worn = rest + [[0.0, 0, 0], [0.02, 0, 0], [0.0, 0.05, 0], [0.0, 0, 0]]
    observed = np.stack([worn + d for d in (0.0, 0.001, -0.001)])
    observed[:, 3] = np.nan                                # never seen at the bootstrap
    out = calibrated_bounds(bounds, rest, observed)
    np.testing.assert_allclose(out[0, 1], [0.12, 0.12], atol=1e-12)    # worn 2 cm further
    np.testing.assert_allclose(out[0, 2], [0.05, 0.55], atol=1e-12)    # widened by the 5 cm gap
    np.testing.assert_array_equal(out[1, 0], out[0, 1])
    assert np.isnan(out[0, 3]).all() and np.isnan(out[1, 2]).all()    # unbounded stay so
    partial = observed.copy()
    partial[:, 1] = np.nan                                 # the pair not seen: unchanged
    np.testing.assert_array_equal(calibrated_bounds(bounds, rest, partial)[0, 1], bounds[0, 1])


def test_markers_worn_off_their_offsets_keep_their_labels(cmu):
    """Markers worn 2 cm from where the marker set says break the set's distance bounds; the
    labeller measures the bounds at the bootstrap and keeps every label."""
    from capture.distance_bounds import marker_distance_bounds
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    bounds = marker_distance_bounds(skeleton, markers)
    worn = rest + np.random.default_rng(11).normal(0.0, 0.02, rest.shape)
    truth = _placed(worn, 0.4, [0.2, 0.9, -0.3])
    velocity = np.array([0.02, 0.0, 0.01])
    labeller = Labeller(markers.names, rest, distance_bounds_m=bounds)
    for frame in range(30):
        pts = truth + velocity * frame + RNG.normal(0, 0.001, truth.shape)
        result = labeller.label(pts[RNG.permutation(len(pts))], _ns(frame))
        if not result.bootstrapping:
            np.testing.assert_allclose(result.positions_world_m, pts, atol=1e-12)
    stale = Labeller(markers.names, rest, distance_bounds_m=bounds)
    stale._calibrate = lambda: None                        # the marker set's bounds only
    for frame in range(30):
        pts = truth + velocity * frame + RNG.normal(0, 0.001, truth.shape)
        result = stale.label(pts[RNG.permutation(len(pts))], _ns(frame))
    assert np.isnan(result.positions_world_m[:, 0]).sum() > 3          # the check drops them


def test_a_marker_set_given_mid_take_is_measured_on_the_bootstrap_again(cmu):
    """`Labeller.use_marker_set`: the new rest markers are used from then on; the new bounds
    are active during the bootstrap, and measured on its frames after it (as a bootstrap with
    the new set would have measured them)."""
    from capture.distance_bounds import calibrated_bounds, marker_distance_bounds
    skeleton, markers = cmu
    rest = rest_pose_markers(skeleton, markers)
    bounds = marker_distance_bounds(skeleton, markers)
    worn = rest + np.random.default_rng(11).normal(0.0, 0.02, rest.shape)
    worn_bounds = bounds.copy()
    worn_bounds[~np.isnan(bounds)] += 0.001
    frames = [_placed(worn, 0.4, [0.2, 0.9, -0.3]) + RNG.normal(0, 0.001, worn.shape)
              for _ in range(20)]
    during = Labeller(markers.names, rest, distance_bounds_m=bounds)
    during.label(frames[0], _ns(0))
    assert during.bootstrapping
    during.use_marker_set(worn, worn_bounds)
    np.testing.assert_array_equal(during.rest_world_m, worn)
    np.testing.assert_array_equal(during.bounds_m, worn_bounds)
    after = Labeller(markers.names, rest, distance_bounds_m=bounds)
    labelled = [after.label(f, _ns(i)) for i, f in enumerate(frames)]
    assert not after.bootstrapping
    rest_frames = np.stack([r.positions_world_m for r in labelled if r.bootstrapping])
    np.testing.assert_array_equal(after.bounds_m, calibrated_bounds(bounds, rest, rest_frames))
    after.use_marker_set(worn, worn_bounds)
    np.testing.assert_array_equal(after.bounds_m,
                                  calibrated_bounds(worn_bounds, worn, rest_frames))
    with pytest.raises(ValueError, match="rest_world_m"):
        after.use_marker_set(worn[1:])
    with pytest.raises(ValueError, match="distance_bounds_m"):
        after.use_marker_set(worn, worn_bounds[1:])
    np.testing.assert_array_equal(after.rest_world_m, worn)          # nothing lost
