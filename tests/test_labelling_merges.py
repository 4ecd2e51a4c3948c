"""The two-camera path through merges (issue 19): the bundled walk seen side-on, where the
hands pass the hips and the feet cross in both views, labelled as `pantomap triangulate`
labels it (following the body of the default model)."""

import functools

import numpy as np
import pytest

from capture.pair_source import MarkerFrameSource
from capture.raw_recording import ImagePair
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.synthetic_rig import RigSettings, render_views, take_from_motion
from runtime.live.demo import DEFAULT_MODEL
from runtime.formats.bvh import load_bvh_motion
from runtime.types.marker_set import load_marker_set
from runtime.cameras.triangulate import body_horizon, triangulated_frames
from solver.model_file import load_model

from conftest import REPO_ROOT

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
SETS = {"six": REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml",
        "dense": REPO_ROOT / "recordings" / "markersets" / "cmu41.toml"}
SIDE_ON = RigSettings(distance_m=4.0, baseline_m=1.5, view_azimuth_deg=90.0, rest_s=0.7)


class Pairs:
    def __init__(self, take):
        self.take, self.drawn, self._rng = take, {}, np.random.default_rng(1)

    def __iter__(self):
        for i in range(self.take.num_frames):
            images, self.drawn[i] = render_views(self.take, i, self._rng)
            yield ImagePair(int(self.take.timestamps_ns[i]), i, images[0], images[1])

    def close(self):
        pass


@functools.lru_cache(maxsize=None)
def labelled_take(name: str) -> list:
    """(labelled positions, true markers, drawn per view, merges, observations) of each frame
    after the bootstrap."""
    motion, _, _ = load_bvh_motion(TAKE)
    marker_set = load_marker_set(SETS[name], motion.skeleton)
    take = take_from_motion(motion.frames(0, 60), marker_set, SIDE_ON)
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, marker_set, motion.skeleton,
                                                   take.fps)
    pairs = Pairs(take)
    source = MarkerFrameSource(pairs, pipeline)
    body = body_horizon(load_model(DEFAULT_MODEL), motion.skeleton, marker_set, take.fps, "rig")
    rows = []
    for frame in triangulated_frames(source, body):
        if not source.stats.bootstrapping:
            rows.append((frame.positions_world_m, take.markers_world_m[frame.index],
                         pairs.drawn[frame.index], source.stats.merged, frame.observations))
    return rows


def test_merged_blobs_are_named_and_their_labels_withheld():
    rows = labelled_take("dense")
    merges = [(positions, pair) for positions, _, _, merged, _ in rows for pair in merged]
    assert merges, "the side-on walk merges no blob"
    for positions, (assigned, hidden) in merges:
        assert assigned != hidden
        assert np.isnan(positions[assigned]).all() and np.isnan(positions[hidden]).all()


@pytest.mark.parametrize("name", sorted(SETS))
def test_labels_stay_right_through_the_merges(name):
    rows = labelled_take(name)
    labelled_count = right = 0
    for positions, truth, drawn, _, _ in rows:
        seen = ~np.isnan(positions[:, 0])
        d = np.linalg.norm(positions[:, None] - truth[None], axis=2)
        d = np.where(np.isnan(d), np.inf, d)
        own = d[np.arange(len(truth)), np.arange(len(truth))]
        right += int(np.sum(seen & (np.argmin(d, axis=1) == np.arange(len(truth)))
                            & (own < 0.02)))
        labelled_count += int(seen.sum())
    assert right / labelled_count >= 0.99


@pytest.mark.parametrize("name", sorted(SETS))
def test_the_rays_given_to_the_solver_pass_by_the_hidden_markers(name):
    """A marker left unlabelled is seen along its own blobs' rays: the true marker lies within
    four of the rays' scales of the observation (a neighbour's blob taken for its own lies
    many more away)."""
    z = []
    for positions, truth, _, _, observations in labelled_take(name):
        if observations is None:
            continue
        for k in np.flatnonzero(~np.isnan(observations.points_world_m[:, 0])):
            assert np.isnan(positions[k]).all()
            r = truth[k] - observations.points_world_m[k]
            z.append(float(np.sqrt(r @ observations.information_m2[k] @ r)))
    z = np.array(z)
    assert len(z) >= 10, "the side-on walk gives the solver (almost) no rays"
    assert np.mean(z > 4.0) <= 0.02
