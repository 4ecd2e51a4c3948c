"""The raw recording (--record-raw): a lossless round trip with timestamps, and clear errors."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from capture.camera_model import CameraCalibration
from capture.raw_recording import (
    ImagePair,
    RawRecorder,
    open_raw_recording,
    read_raw_recording,
    record_pairs,
)
from solver.errors import InputError

SIZE = (64, 48)  # width, height


def _pairs(count: int, seed: int = 0) -> list[ImagePair]:
    """Noise images (nothing a codec could smooth over losslessly by accident), irregular
    timestamps and a gap in the indices."""
    rng = np.random.default_rng(seed)
    stamps = 1_000_000_000 + np.cumsum(rng.integers(30_000_000, 36_000_000, count))
    return [ImagePair(int(stamps[i]), i + (i >= 3),
                      rng.integers(0, 256, (SIZE[1], SIZE[0]), dtype=np.uint8),
                      rng.integers(0, 256, (SIZE[1], SIZE[0]), dtype=np.uint8))
            for i in range(count)]


def _calibration() -> tuple[CameraCalibration, CameraCalibration]:
    k = [[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]]
    return (CameraCalibration("CAM_B", SIZE, k, np.zeros(14), np.zeros(3), np.zeros(3)),
            CameraCalibration("CAM_C", SIZE, k, [0.1, -0.01, 0.0, 0.0, 0.0],
                              [0.0, 0.01, 0.0], [-0.075, 0.0, 0.0]))


def test_round_trip_is_lossless_with_timestamps_and_calibration(tmp_path):
    pairs = _pairs(12)
    with RawRecorder(tmp_path / "take", 30.0, SIZE, source="depthai:TEST",
                     calibration=_calibration()) as recorder:
        for pair in pairs[:-1]:
            recorder.write(*pair)
        last = pairs[-1]
        recorder.write(*last, right_timestamp_ns=last.timestamp_ns + 7)

    back = list(read_raw_recording(tmp_path / "take"))
    assert len(back) == len(pairs)
    for want, got in zip(pairs, back):
        assert (got.timestamp_ns, got.index) == (want.timestamp_ns, want.index)
        np.testing.assert_array_equal(got.left, want.left)
        np.testing.assert_array_equal(got.right, want.right)
        assert got.left.dtype == np.uint8 and got.left.shape == (SIZE[1], SIZE[0])

    recording = open_raw_recording(tmp_path / "take")
    assert recording.num_frames == 12 and recording.fps == 30.0 and recording.size == SIZE
    assert recording.timestamps_ns[-1, 1] == last.timestamp_ns + 7
    assert recording.timestamps_ns[0, 1] == pairs[0].timestamp_ns
    cam0, cam1 = recording.calibration
    np.testing.assert_array_equal(cam1.translation, [-0.075, 0.0, 0.0])
    np.testing.assert_array_equal(cam1.distortions, [0.1, -0.01, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(cam0.matrix, _calibration()[0].matrix)
    session = tomllib.loads((tmp_path / "take" / "session.toml").read_text())
    assert session["complete"] is True and session["source"] == "depthai:TEST"


def test_session_is_written_at_open_and_marked_incomplete(tmp_path):
    recorder = RawRecorder(tmp_path / "live", 60.0, SIZE)
    session = tomllib.loads((tmp_path / "live" / "session.toml").read_text())
    assert session["complete"] is False and session["num_frames"] == 0
    recorder.close()
    assert open_raw_recording(tmp_path / "live").num_frames == 0
    assert list(read_raw_recording(tmp_path / "live")) == []


def test_record_pairs_tees_and_closes(tmp_path):
    pairs = _pairs(4)
    recorder = RawRecorder(tmp_path / "tee", 30.0, SIZE)
    passed = list(record_pairs(iter(pairs), recorder))
    assert passed == pairs and recorder.closed
    assert [p.index for p in read_raw_recording(tmp_path / "tee")] == [p.index for p in pairs]


def test_refuses_a_directory_that_holds_files(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(InputError, match="already holds files"):
        RawRecorder(tmp_path, 30.0, SIZE)


def test_wrong_image_is_an_input_error_naming_the_frame(tmp_path):
    with RawRecorder(tmp_path / "r", 30.0, SIZE) as recorder:
        with pytest.raises(InputError, match=r"frame 5: cam1 image must be uint8 of shape"):
            recorder.write(0, 5, np.zeros((48, 64), np.uint8), np.zeros((48, 64), np.float32))


def _recorded(tmp_path, count=5):
    with RawRecorder(tmp_path / "r", 30.0, SIZE) as recorder:
        for pair in _pairs(count):
            recorder.write(*pair)
    return tmp_path / "r"


def test_missing_file_is_named(tmp_path):
    directory = _recorded(tmp_path)
    (directory / "cam1.mkv").unlink()
    with pytest.raises(InputError, match=r"cam1\.mkv: missing"):
        read_raw_recording(directory)


def test_row_count_disagreeing_with_session_is_an_error(tmp_path):
    directory = _recorded(tmp_path)
    path = directory / "timestamps.csv"
    path.write_text("\n".join(path.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(InputError, match="4 rows but session.toml says num_frames = 5"):
        read_raw_recording(directory)


def test_video_shorter_than_the_timestamps_is_an_error(tmp_path):
    directory = _recorded(tmp_path, count=5)
    short = _recorded(tmp_path / "other", count=3)
    (directory / "cam0.mkv").write_bytes((short / "cam0.mkv").read_bytes())
    with pytest.raises(InputError, match=r"cam0\.mkv:frame 3: ends after 3 frames"):
        list(read_raw_recording(directory))


def test_malformed_timestamp_row_names_the_line(tmp_path):
    directory = _recorded(tmp_path)
    path = directory / "timestamps.csv"
    lines = path.read_text().splitlines()
    lines[2] = "1,abc,3"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"timestamps\.csv:line 3: expected 3 integers"):
        read_raw_recording(directory)


def test_the_context_manager_finalises_the_recording_on_an_error(tmp_path):
    pairs = _pairs(3)
    with pytest.raises(RuntimeError, match="camera unplugged"):
        with RawRecorder(tmp_path / "r", 30.0, SIZE) as recorder:
            assert not recorder.closed
            for pair in pairs:
                recorder.write(*pair)
            raise RuntimeError("camera unplugged")
    assert recorder.closed
    assert [p.index for p in read_raw_recording(tmp_path / "r")] == [p.index for p in pairs]
