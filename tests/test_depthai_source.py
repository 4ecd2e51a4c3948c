"""The DepthAI source, device-free: no device fails fast; the stored calibration is read in the
project's units and conventions (with depthai's own CalibrationHandler); recorded pairs replay
through depthai's host-only pipeline (ReplayVideo) with the right pixels and timestamps."""

from __future__ import annotations

import os
import time

os.environ.setdefault("DEPTHAI_SEARCH_TIMEOUT", "500")  # ms; before depthai is imported

import cv2  # noqa: E402
import depthai as dai  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from capture.depthai_source import (  # noqa: E402
    DepthaiPairSource,
    ReplayPairSource,
    calibration_from_device,
    find_device,
    parse_depthai_spec,
)
from capture.pair_source import MarkerFrameSource, marker_frames  # noqa: E402
from capture.raw_recording import RawRecorder, read_raw_recording  # noqa: E402
from runtime.types.frames import MarkerFrame  # noqa: E402
from solver.errors import InputError  # noqa: E402

B, C = dai.CameraBoardSocket.CAM_B, dai.CameraBoardSocket.CAM_C
NO_DEVICE = "no DepthAI device found (is an OAK-D plugged in?"


@pytest.fixture(scope="module")
def no_device():
    if dai.Device.getAllAvailableDevices():
        pytest.skip("a DepthAI device is attached; these tests are for a machine without one")


# --- which device -------------------------------------------------------------------------------

def test_spec():
    assert parse_depthai_spec("depthai:") == (None, None)
    assert parse_depthai_spec("depthai:14442C10D13EABCE00") == ("14442C10D13EABCE00", None)
    assert parse_depthai_spec("DepthAI: 192.168.1.44 ") == ("192.168.1.44", None)
    assert parse_depthai_spec("depthai:?calibration=world.toml") == (None, "world.toml")
    assert parse_depthai_spec("depthai:ABC?calibration= w.toml") == ("ABC", "w.toml")
    with pytest.raises(InputError, match="not a DepthAI source"):
        parse_depthai_spec("stereo:0,1")
    for bad in ("depthai:?exposure=3", "depthai:?calibration=", "depthai:?calibration=a&"
                "calibration=b"):
        with pytest.raises(InputError, match="--source.*option"):
            parse_depthai_spec(bad)


def test_no_device_fails_fast_with_a_clear_message(no_device):
    start = time.monotonic()
    with pytest.raises(InputError, match=r"--source depthai:: no DepthAI device found \(is an "
                                         r"OAK-D plugged in\?"):
        find_device(None, timeout_ms=500)
    assert time.monotonic() - start < 3.0


def test_the_live_source_without_a_device_fails_fast(no_device):
    start = time.monotonic()
    with pytest.raises(InputError, match="no DepthAI device found"):
        DepthaiPairSource("14442C10D13EABCE00", timeout_ms=500)
    assert time.monotonic() - start < 3.0


def test_unknown_id_lists_the_devices_found(monkeypatch):
    present = dai.DeviceInfo("18443010C1B2A31200")
    monkeypatch.setattr(dai.Device, "getAllAvailableDevices", staticmethod(lambda: [present]))
    with pytest.raises(InputError, match=r"no DepthAI device 'NOPE'; found: 18443010C1B2A31200"):
        find_device("NOPE", timeout_ms=0)
    assert find_device("18443010C1B2A31200", timeout_ms=0).getDeviceId() == "18443010C1B2A31200"


# --- calibration ---------------------------------------------------------------------------------

def _oak_d_calibration(translation_cm=(-7.5, 0.0, 0.0), rotation=np.eye(3)):
    """A real depthai CalibrationHandler holding what an OAK-D's EEPROM holds: OV9282 mono
    intrinsics at 1280x800, rational distortion, and the left -> right extrinsics (cm)."""
    calib = dai.CalibrationHandler()
    k = [[800.0, 0.0, 640.0], [0.0, 800.0, 400.0], [0.0, 0.0, 1.0]]
    distortion = [-2.1, 5.3, 0.0004, -0.0002, -1.9, -2.2, 5.5, -2.0, 0, 0, 0, 0, 0, 0]
    for socket in (B, C):
        calib.setCameraIntrinsics(socket, k, 1280, 800)
        calib.setDistortionCoefficients(socket, distortion)
    calib.setCameraExtrinsics(B, C, np.asarray(rotation).tolist(), list(translation_cm),
                              list(translation_cm))
    return calib


def test_calibration_is_in_metres_with_the_left_camera_at_the_origin():
    left, right = calibration_from_device(_oak_d_calibration(), (640, 400))
    assert (left.name, right.name) == ("CAM_B", "CAM_C")
    assert left.size == right.size == (640, 400)
    np.testing.assert_allclose(left.matrix, [[400, 0, 320], [0, 400, 200], [0, 0, 1]])
    np.testing.assert_array_equal(left.rotation, 0.0)
    np.testing.assert_array_equal(left.translation, 0.0)
    np.testing.assert_allclose(right.translation, [-0.075, 0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(right.centre_world_m, [0.075, 0.0, 0.0], atol=1e-7)
    assert right.distortions.shape == (14,)
    np.testing.assert_allclose(right.distortions[:3], [-2.1, 5.3, 0.0004], rtol=1e-6)


def test_calibration_gives_the_disparity_worked_out_by_hand():
    # f = 400 px at 640x400, baseline 0.075 m, a point 1.5 m ahead: disparity f B / Z = 20 px,
    # and the right camera sees it further left. Distortion off to keep it hand-computable.
    calib = _oak_d_calibration()
    for socket in (B, C):
        calib.setDistortionCoefficients(socket, [0.0] * 14)
    left, right = calibration_from_device(calib, (640, 400))
    point = np.array([[0.1, -0.05, 1.5]])
    (ul, vl), = left.project(point)
    (ur, vr), = right.project(point)
    assert ul == pytest.approx(320 + 400 * 0.1 / 1.5)
    assert ul - ur == pytest.approx(20.0)
    assert vl == pytest.approx(vr)


def test_calibration_keeps_the_stored_rotation():
    angle = np.radians(0.5)
    rotation = cv2.Rodrigues(np.array([0.0, angle, 0.0]))[0]
    _, right = calibration_from_device(_oak_d_calibration(rotation=rotation), (640, 400))
    np.testing.assert_allclose(right.rotation, [0.0, angle, 0.0], atol=1e-6)
    np.testing.assert_allclose(right.rotation_matrix, rotation, atol=1e-6)


def test_implausible_baseline_is_refused():
    # 7.5 m: a units mistake somewhere
    with pytest.raises(InputError, match="implausible stereo calibration"):
        calibration_from_device(_oak_d_calibration(translation_cm=(-750.0, 0, 0)))
    # the right camera to the left: the extrinsics read the wrong way round
    with pytest.raises(InputError, match="implausible stereo calibration"):
        calibration_from_device(_oak_d_calibration(translation_cm=(7.5, 0, 0)))


def test_fisheye_and_missing_calibration_are_refused():
    calib = _oak_d_calibration()
    calib.setCameraType(C, dai.CameraModel.Fisheye)
    with pytest.raises(InputError, match="CAM_C is calibrated with the Fisheye lens model"):
        calibration_from_device(calib)
    with pytest.raises(InputError, match="no calibration for CAM_B"):
        calibration_from_device(dai.CalibrationHandler(), source="depthai:X")


# --- replay through the host-only pipeline --------------------------------------------------------

W, H, N = 320, 240, 20
DISPARITY = 8


def _dot(i: int) -> tuple[int, int]:
    return 40 + 11 * i, 60 + 6 * i


def _write_pair(directory, fourcc="FFV1", suffix="mkv"):
    paths = directory / f"left.{suffix}", directory / f"right.{suffix}"
    writers = [cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*fourcc), 30.0, (W, H),
                               isColor=False) for p in paths]
    assert all(w.isOpened() for w in writers)
    for i in range(N):
        x, y = _dot(i)
        for shift, writer in zip((0, DISPARITY), writers):
            image = np.full((H, W), 10, np.uint8)
            cv2.circle(image, (x - shift, y), 4, 255, -1)
            writer.write(image)
    for writer in writers:
        writer.release()
    return paths


def _centroid(image) -> tuple[float, float]:
    ys, xs = np.nonzero(image > 128)
    return float(xs.mean()), float(ys.mean())


@pytest.mark.parametrize("fourcc,suffix", [("FFV1", "mkv"), ("MJPG", "avi")])
def test_replay_yields_every_pair_with_the_dots_where_they_were_drawn(tmp_path, fourcc, suffix):
    source = ReplayPairSource(*_write_pair(tmp_path, fourcc, suffix))
    assert len(source) == N and source.size == (W, H)
    pairs = list(source)
    assert [p.index for p in pairs] == list(range(N))
    stamps = np.array([p.timestamp_ns for p in pairs])
    assert np.all(np.diff(stamps) > 0)
    for i, pair in enumerate(pairs):
        assert pair.left.shape == (H, W) and pair.left.dtype == np.uint8
        x, y = _dot(i)
        assert _centroid(pair.left) == pytest.approx((x, y), abs=1.0)
        assert _centroid(pair.right) == pytest.approx((x - DISPARITY, y), abs=1.0)


def test_replay_starts_again_on_each_iteration_and_stops_cleanly_early(tmp_path):
    source = ReplayPairSource(*_write_pair(tmp_path))
    for pair in source:
        if pair.index == 4:
            break
    first = next(iter(source))
    assert first.index == 0
    assert _centroid(first.left) == pytest.approx(_dot(0), abs=1.0)


def test_a_raw_recording_replays_exactly_through_the_depthai_pipeline(tmp_path):
    rng = np.random.default_rng(3)
    calibration = calibration_from_device(_oak_d_calibration(), (W, H))
    written = []
    with RawRecorder(tmp_path / "take", 100.0, (W, H), "depthai:TEST", calibration) as rec:
        for i in range(N):
            pair = (5_000_000_000 + i * 10_000_000 + int(rng.integers(0, 1000)), 100 + i,
                    rng.integers(0, 256, (H, W), dtype=np.uint8),
                    rng.integers(0, 256, (H, W), dtype=np.uint8))
            rec.write(*pair)
            written.append(pair)
    source = ReplayPairSource.from_recording(tmp_path / "take", pace="realtime")
    start = time.monotonic()
    replayed = list(source)
    assert time.monotonic() - start >= 0.9 * (written[-1][0] - written[0][0]) / 1e9
    assert len(replayed) == N
    for want, got in zip(written, replayed):
        assert (got.timestamp_ns, got.index) == want[:2]
        np.testing.assert_array_equal(got.left, want[2])
        np.testing.assert_array_equal(got.right, want[3])
    np.testing.assert_allclose(source.calibration[1].translation, calibration[1].translation)
    # the hook the stereo pipeline plugs into
    out = list(marker_frames(source, lambda left, right, stamp, index, predicted: (stamp, index)))
    assert out == [w[:2] for w in written]


def test_replay_refuses_videos_of_different_lengths(tmp_path):
    left, right = _write_pair(tmp_path)
    writer = cv2.VideoWriter(str(right), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (W, H),
                             isColor=False)
    for _ in range(N - 3):
        writer.write(np.zeros((H, W), np.uint8))
    writer.release()
    with pytest.raises(InputError, match=rf"right\.mkv: {N - 3} frames but left\.mkv has {N}"):
        ReplayPairSource(left, right)
    with pytest.raises(InputError, match="no such video file"):
        ReplayPairSource(left, tmp_path / "absent.mkv")


class _DotPipeline:
    """A stand-in for the stereo pipeline: the dot's centroid as the one marker, and what the
    source gave it."""
    labels, fps, last_stats = ("DOT",), 30.0, None

    def __init__(self):
        self.predicted, self.marker_sets = [], []

    def process(self, left, right, stamp, index, predicted_world_m=None):
        self.predicted.append(predicted_world_m)
        x, y = _centroid(left)
        return MarkerFrame(stamp, index, self.labels, np.array([[x, y, 0.0]]))

    def use_marker_set(self, marker_set, skeleton):
        self.marker_sets.append((marker_set, skeleton))


def test_marker_frame_source_records_raw_on_the_way(tmp_path):
    """--record-raw of a replayed take gives the take back, pixel for pixel."""
    paths = _write_pair(tmp_path)
    pipeline = _DotPipeline()
    recorder = RawRecorder(tmp_path / "again", 30.0, (W, H), "replay")
    with MarkerFrameSource(ReplayPairSource(*paths), pipeline, recorder) as frames:
        assert (frames.labels, frames.fps) == (("DOT",), 30.0)
        out = list(frames)
    assert [f.index for f in out] == list(range(N))
    assert out[3].positions_world_m[0, :2] == pytest.approx(_dot(3), abs=1.0)
    assert pipeline.predicted == [None] * N                  # no predictor: the labeller's own
    assert recorder.closed
    again = list(read_raw_recording(tmp_path / "again"))
    direct = list(ReplayPairSource(*paths))
    assert [p.timestamp_ns for p in again] == [f.timestamp_ns for f in out]
    for a, d in zip(again, direct):
        np.testing.assert_array_equal(a.left, d.left)
        np.testing.assert_array_equal(a.right, d.right)


def test_marker_frame_source_follows_the_solver(tmp_path):
    """As a stereo source, the pair source's pipeline gets the live loop's predictions
    (``predictor``, asked before each pair) and a measured marker set (``use_marker_set``)."""
    pipeline = _DotPipeline()
    frames = MarkerFrameSource(ReplayPairSource(*_write_pair(tmp_path)), pipeline)
    asked = []

    def predictor():
        asked.append(len(pipeline.predicted))
        return np.full((1, 3), float(len(asked)))

    frames.predictor = predictor
    with frames:
        list(frames)
        frames.use_marker_set("measured", "skeleton")
    assert asked == list(range(N))                           # before each pair is processed
    assert [p[0, 0] for p in pipeline.predicted] == [float(i + 1) for i in range(N)]
    assert pipeline.marker_sets == [("measured", "skeleton")]
