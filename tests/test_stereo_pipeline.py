"""The stereo marker path end to end on the synthetic rig, and its video source plumbing."""

import gc
from dataclasses import replace

import cv2
import numpy as np
import pytest

from capture.distance_bounds import marker_distance_bounds
from capture.labelling import LabellerSettings

from capture.rest_pose_fit import rest_pose_markers
from capture.calibration_file import write_calibration
from capture.pair_source import MarkerFrameSource
from capture.replay import open_source
from capture.stereo_pipeline import StereoMarkerPipeline, StereoSettings
from capture.video_pairs import (PairingCounts, VideoPairSource, pair_by_timestamp,
                                 parse_stereo_spec)
from capture.synthetic_rig import (RigSettings, occluded, render_views, take_from_motion,
                                   with_rest_pose)
from runtime.cameras.calibrate_markers import measure_marker_set
from solver.errors import InputError


def test_rest_pose_then_continuous_blend(cmu):
    motion, _ = cmu
    full, lead = with_rest_pose(motion.frames(0, 40), 0.5, 0.5)
    assert lead == 15 + 15 and full.num_frames == 15 + 40
    np.testing.assert_allclose(full.rot_local[:15, 1:], np.broadcast_to(np.eye(3),
                               (15, 30, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(full.rot_local[lead:], motion.rot_local[15:40])
    step = np.abs(np.diff(full.pos_local_m[:, 0], axis=0)).max()
    assert step < 0.06                                    # no jump into the walk


def test_occlusion_of_a_marker_behind_a_bone():
    cam = np.zeros(3)
    markers = np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 2.0]])
    samples = np.array([[0.02, 0.0, 1.0]])                # on the first ray, 2 cm off
    own = np.zeros((2, 1), bool)
    np.testing.assert_array_equal(occluded(cam, markers, samples, own, 0.08), [True, False])
    np.testing.assert_array_equal(occluded(cam, markers, samples, np.ones((2, 1), bool), 0.08),
                                  [False, False])


def _labelled_right(frame, truth_m):
    """Which markers (M,) of ``frame`` are labelled right (their point is nearest that
    marker's truth, within 2 cm), which are labelled at all, and each one's error (m)."""
    d = np.linalg.norm(frame.positions_world_m[:, None] - truth_m[None], axis=2)
    d = np.where(np.isnan(d), np.inf, d)
    seen = frame.observed()
    own = d[np.arange(len(truth_m)), np.arange(len(truth_m))]
    return seen & (np.argmin(d, axis=1) == np.arange(len(truth_m))) & (own < 0.02), seen, own


def _run(take, markers, skeleton):
    pipeline = StereoMarkerPipeline(*take.cameras, markers.names,
                                    rest_pose_markers(skeleton, markers), take.fps,
                                    marker_joints=markers.joints)
    rng = np.random.default_rng(0)
    errors, correct, labelled, visible = [], 0, 0, 0
    for i in range(take.num_frames):
        images, seen_in = render_views(take, i, rng)
        frame = pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i)
        assert frame.labels is pipeline.labels
        stats = pipeline.last_stats
        assert 0 < stats.ns_detect + stats.ns_match + stats.ns_label <= stats.ns_total
        if stats.bootstrapping:
            continue
        ok, seen, error = _labelled_right(frame, take.markers_world_m[i])
        errors.append(error[ok])
        correct += ok.sum()
        labelled += seen.sum()
        visible += (seen_in[0] & seen_in[1]).sum()
    errors = np.concatenate(errors)
    return np.sqrt(np.mean(errors ** 2)), correct / labelled, labelled / visible


@pytest.mark.parametrize("damaged", [False, True])
def test_pipeline_on_sixty_frames_of_the_rig(cmu, damaged):
    motion, markers = cmu
    settings = replace(RigSettings(), transition_s=0.5)
    settings = settings.damaged() if damaged else settings
    take = take_from_motion(motion.frames(0, 45), markers, settings)
    assert take.num_frames == 60
    rms, accuracy, recall = _run(take, markers, motion.skeleton)
    assert rms < 0.002
    assert accuracy >= (0.95 if damaged else 0.98)
    assert recall > 0.6


def test_markers_measured_in_the_rest_pose_relabel_the_rest_of_the_take(cmu):
    """``live --calibrate-markers`` on a camera source: markers worn 2 cm off the marker
    set's offsets are measured on the rest pose's frames, and the pipeline that labelled those
    frames labels the walk after them with the measured set (`use_marker_set`). As with the
    command's defaults (1 s of the rest pose), the labeller's bootstrap is over by then."""
    motion, markers = cmu
    worn = replace(markers, offsets_m=markers.offsets_m + np.random.default_rng(5).normal(
        0, 0.02, markers.offsets_m.shape))
    take = take_from_motion(motion.frames(0, 75), worn, replace(RigSettings(), transition_s=0.5))
    rest = int(round(take.settings.rest_s * take.fps))
    rng = np.random.default_rng(0)
    views = [render_views(take, i, rng)[0] for i in range(take.num_frames)]

    settings = StereoSettings(labeller=replace(LabellerSettings(), bootstrap_s=0.25))

    def accuracy(measure: bool) -> float:
        pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                       take.fps, settings)
        head, right, labelled = [], 0, 0
        for i, (image0, image1) in enumerate(views):
            if measure and i == rest:
                assert not pipeline.labeller.bootstrapping
                measured, _ = measure_marker_set(markers, motion.skeleton, head, "the rig",
                                                 take.settings.rest_s)
                pipeline.use_marker_set(measured, motion.skeleton)
            frame = pipeline.process(image0, image1, int(take.timestamps_ns[i]), i)
            if i < rest:
                head.append(frame)
                continue
            ok, seen, _ = _labelled_right(frame, take.markers_world_m[i])
            right, labelled = right + ok.sum(), labelled + seen.sum()
        return right / labelled

    before, after = accuracy(False), accuracy(True)
    assert after > before + 0.01, f"labels right {before:.3f} -> {after:.3f}"
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                   take.fps)
    with pytest.raises(ValueError, match="own markers"):
        pipeline.use_marker_set(replace(markers, names=markers.names[::-1]), motion.skeleton)


def test_pair_by_timestamp_drops_unpaired_frames():
    s0 = [(0, "a0"), (100, "a1"), (200, "a2"), (300, "a3")]
    s1 = [(105, "b1"), (190, "b2"), (260, "b3"), (310, "b4"), (400, "b5")]
    counts = PairingCounts()
    pairs = list(pair_by_timestamp(s0, s1, 20, counts))
    assert [(p[1], p[3]) for p in pairs] == [("a1", "b1"), ("a2", "b2"), ("a3", "b4")]
    assert (counts.dropped0, counts.dropped1) == (1, 2)


class _FakeCapture:
    def __init__(self, frames, opened=True):
        self.frames, self.opened, self.i, self.released = frames, opened, 0, False

    def isOpened(self):
        return self.opened

    def grab(self):
        self.i += 1
        return self.i <= len(self.frames)

    def retrieve(self):
        return True, self.frames[self.i - 1]

    def get(self, prop):
        import cv2
        height, width = self.frames[0].shape[:2] if self.frames else (0, 0)
        return {cv2.CAP_PROP_POS_MSEC: 1000.0 * (self.i - 1) / 30,
                cv2.CAP_PROP_FPS: 30.0, cv2.CAP_PROP_FRAME_WIDTH: float(width),
                cv2.CAP_PROP_FRAME_HEIGHT: float(height)}[prop]

    def release(self):
        self.released = True


def test_video_source_runs_the_pipeline_on_recorded_frames(cmu):
    motion, markers = cmu
    take = take_from_motion(motion.frames(0, 5), markers, replace(RigSettings(),
                                                                  transition_s=0.1))
    rng = np.random.default_rng(0)
    views = [render_views(take, i, rng)[0] for i in range(take.num_frames)]
    captures = {"c0.mp4": _FakeCapture([v[0] for v in views]),
                "c1.mp4": _FakeCapture([np.dstack([v[1]] * 3) for v in views])}  # BGR ok
    pairs = VideoPairSource(("c0.mp4", "c1.mp4"), open_capture=captures.__getitem__)
    assert (pairs.fps, pairs.size) == (30.0, take.cameras[0].size)
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                   pairs.fps)
    np.testing.assert_array_equal(pipeline.labeller.distance_bounds_m,
                                  marker_distance_bounds(motion.skeleton, markers))
    source = MarkerFrameSource(pairs, pipeline)
    gc.unfreeze()
    with source:
        frames = list(source)
    frozen = gc.get_freeze_count()                  # settled before the first frame
    gc.unfreeze()
    assert frozen > 1000
    assert len(frames) == take.num_frames and pairs.counts == PairingCounts()
    assert source.stats is pipeline.last_stats is not None
    assert [f.index for f in frames] == list(range(take.num_frames))
    assert frames[1].timestamp_ns == 33_333_333
    assert frames[0].observed().sum() > 25
    assert all(c.released for c in captures.values())


def test_stereo_spec_and_open_failures(cmu, tmp_path):
    motion, markers = cmu
    assert parse_stereo_spec("stereo:0,1?calibration=c.toml") == ((0, 1), "c.toml")
    assert parse_stereo_spec("stereo:a.mp4, b.mp4?calibration=c.toml") == (("a.mp4", "b.mp4"),
                                                                           "c.toml")
    for bad in ("stereo:a.mp4?calibration=c.toml", "stereo:a,b", "stereo:a,b?calib=c.toml"):
        with pytest.raises(InputError, match="--source"):
            parse_stereo_spec(bad)
    take = take_from_motion(motion.frames(0, 2), markers, RigSettings())
    first = _FakeCapture([np.zeros((480, 640), np.uint8)])
    with pytest.raises(InputError, match="cannot open video /nonexistent/c1.mp4"):
        VideoPairSource(("/nonexistent/c0.mp4", "/nonexistent/c1.mp4"),
                        open_capture=lambda d: first if d.endswith("0.mp4") else
                        _FakeCapture([], opened=False))
    assert first.released                                    # the one opened is let go
    with pytest.raises(InputError, match="cannot open video"):
        VideoPairSource(("/nonexistent/a.mp4", "/nonexistent/b.mp4"))
    videos = [tmp_path / f"cam{i}.mkv" for i in range(2)]
    for video in videos:
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0,
                                 take.cameras[0].size, isColor=False)
        writer.write(np.zeros(take.cameras[0].size[::-1], np.uint8))
        writer.release()
    one, small = tmp_path / "one.toml", tmp_path / "small.toml"
    write_calibration(one, take.cameras[:1])
    write_calibration(small, [replace(c, size=(320, 240)) for c in take.cameras])
    for calibration, message in ((one, "two cameras"), (small, "320x240")):
        with pytest.raises(InputError, match=message):
            open_source(f"stereo:{videos[0]},{videos[1]}?calibration={calibration}", markers,
                        skeleton=motion.skeleton)
