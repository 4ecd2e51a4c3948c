"""Raw recording of a live stereo take (``--record-raw DIR``): the two camera streams, losslessly,
with their timestamps, so the take replays through the same detection -> triangulation ->
labelling path.

Layout of a recording directory (format version `RAW_FORMAT_VERSION`)::

    DIR/cam0.mkv         FFV1 (lossless), 8-bit grey, one video frame per pair
    DIR/cam1.mkv
    DIR/timestamps.csv   header "index,cam0_timestamp_ns,cam1_timestamp_ns", one row per pair
    DIR/session.toml     what and when; fps, size, frame count; the calibration if known

Lossless because the markers are a few pixels wide: a lossy codec moves their centroids.
``timestamps.csv`` is flushed to the OS every `FLUSH_EVERY` pairs and fsynced every
`FSYNC_EVERY`; ``session.toml`` is written (atomically) at open with ``complete = false`` and
rewritten at close with the frame count and ``complete = true``.

The pair tuple, `ImagePair`, is what the stereo and DepthAI sources yield.
"""

from __future__ import annotations

import csv
import datetime
import math
import os
import tomllib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from capture.camera_model import CameraCalibration
from capture.closing import Closing
from solver.errors import InputError
from solver.files import atomic_write_text

__all__ = ["ImagePair", "RawRecorder", "RawRecording", "read_raw_recording", "open_raw_recording",
           "record_pairs", "RAW_FORMAT_VERSION", "CAMERA_NAMES"]

#: Version of the directory layout above; a reader refuses any other.
RAW_FORMAT_VERSION = 1
#: The two streams, in pair order (left, right for a stereo head).
CAMERA_NAMES = ("cam0", "cam1")
VIDEO_SUFFIX = ".mkv"
TIMESTAMPS_FILE = "timestamps.csv"
SESSION_FILE = "session.toml"
#: FFV1: lossless, in OpenCV's FFmpeg backend, read back by depthai's ReplayVideo too.
FOURCC = "FFV1"
TIMESTAMP_HEADER = ("index", "cam0_timestamp_ns", "cam1_timestamp_ns")
FLUSH_EVERY = 30
FSYNC_EVERY = 300


class ImagePair(NamedTuple):
    """One synchronised pair of raw camera images.

    timestamp_ns : int, capture time of the pair (cam0's), ns of the source's monotonic clock
    index : int >= 0, the source's pair counter
    left, right : (height, width) uint8 grey images of cam0 and cam1
    """

    timestamp_ns: int
    index: int
    left: np.ndarray
    right: np.ndarray


class RawRecording(NamedTuple):
    """What `open_raw_recording` found. ``timestamps_ns`` (N, 2) int64, per camera;
    ``indices`` (N,) int64; ``calibration`` a (cam0, cam1) pair or None."""

    directory: Path
    fps: float
    size: tuple[int, int]
    num_frames: int
    indices: np.ndarray
    timestamps_ns: np.ndarray
    calibration: tuple[CameraCalibration, CameraCalibration] | None
    session: dict

    def video_path(self, camera: int) -> Path:
        return self.directory / (CAMERA_NAMES[camera] + VIDEO_SUFFIX)


class RawRecorder(Closing):
    """Writes a raw recording into ``directory`` (created; it must be absent or empty).

    fps : the nominal frame rate (stored in the videos and the session; timing comes from the
        timestamps)
    size : (width, height) of both streams
    source : what is recorded, e.g. ``"depthai:14442C10D13EABCE00"``, kept in the session
    calibration : (cam0, cam1) `CameraCalibration`, kept in the session, or None

    `write` one pair at a time; `close` (or the context manager) finalises. `InputError`
    naming the directory if it cannot be created or already holds files, or an image has the
    wrong size or type.
    """

    def __init__(self, directory, fps: float, size: tuple[int, int], source: str = "",
                 calibration: tuple[CameraCalibration, CameraCalibration] | None = None):
        self.directory = Path(directory)
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number, got {fps!r}")
        width, height = (int(v) for v in size)
        if width <= 0 or height <= 0:
            raise ValueError(f"size must be positive, got {size}")
        if calibration is not None and len(calibration) != 2:
            raise ValueError("calibration must be a (cam0, cam1) pair")
        self.fps = float(fps)
        self.size = (width, height)
        self.source = str(source)
        self.calibration = tuple(calibration) if calibration is not None else None
        self.num_frames = 0
        self._closed = False
        self._started = datetime.datetime.now(datetime.timezone.utc)
        if self.directory.exists() and (not self.directory.is_dir()
                                        or any(self.directory.iterdir())):
            raise InputError(self.directory, "--record-raw needs a new or empty directory; "
                                             "this one already holds files")
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(self.directory, f"cannot create the directory: "
                                             f"{exc.strerror or exc}") from None
        self._writers = []
        try:
            for name in CAMERA_NAMES:
                path = self.directory / (name + VIDEO_SUFFIX)
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC), self.fps,
                                         self.size, isColor=False)
                if not writer.isOpened():
                    raise InputError(path, f"this OpenCV build cannot write {FOURCC} video")
                self._writers.append(writer)
            self._csv_file = open(self.directory / TIMESTAMPS_FILE, "w", newline="",
                                  encoding="utf-8")
            self._csv = csv.writer(self._csv_file, lineterminator="\n")
            self._csv.writerow(TIMESTAMP_HEADER)
            self._write_session(complete=False)
        except BaseException:
            for writer in self._writers:
                writer.release()
            raise

    def write(self, timestamp_ns: int, index: int, left: np.ndarray, right: np.ndarray,
              right_timestamp_ns: int | None = None) -> None:
        """Append one pair (the `ImagePair` fields, so ``write(*pair)`` works); cam1's own
        timestamp if the source has one, else cam0's is recorded for both."""
        if self._closed:
            raise ValueError(f"raw recorder {self.directory} is closed")
        images = []
        for name, image in zip(CAMERA_NAMES, (left, right)):
            image = np.asarray(image)
            if image.dtype != np.uint8 or image.shape != (self.size[1], self.size[0]):
                raise InputError(self.directory, f"{name} image must be uint8 of shape "
                                 f"({self.size[1]}, {self.size[0]}), got {image.dtype} "
                                 f"{image.shape}", frame=int(index))
            images.append(np.ascontiguousarray(image))
        for writer, image in zip(self._writers, images):
            writer.write(image)
        stamp1 = timestamp_ns if right_timestamp_ns is None else right_timestamp_ns
        self._csv.writerow((int(index), int(timestamp_ns), int(stamp1)))
        self.num_frames += 1
        if self.num_frames % FLUSH_EVERY == 0:
            self._csv_file.flush()
        if self.num_frames % FSYNC_EVERY == 0:
            os.fsync(self._csv_file.fileno())

    def close(self) -> None:
        """Finalise the videos, the timestamps and the session; idempotent."""
        if self._closed:
            return
        self._closed = True
        for writer in self._writers:
            writer.release()
        self._csv_file.flush()
        os.fsync(self._csv_file.fileno())
        self._csv_file.close()
        self._write_session(complete=True)

    def _write_session(self, complete: bool) -> None:
        lines = ["# pantomap raw stereo recording (capture/raw_recording.py)",
                 f"format_version = {RAW_FORMAT_VERSION}",
                 f"source = {_toml_string(self.source)}",
                 f"started_utc = {self._started.strftime('%Y-%m-%dT%H:%M:%SZ')}",
                 f"fps = {_toml_float(self.fps)}",
                 f"size = [{self.size[0]}, {self.size[1]}]",
                 f"num_frames = {self.num_frames}",
                 f"complete = {'true' if complete else 'false'}",
                 f"cameras = [{', '.join(_toml_string(n) for n in CAMERA_NAMES)}]",
                 f"codec = {_toml_string(FOURCC)}"]
        if self.calibration is not None:
            lines.append("# calibration: world -> camera, Rodrigues rotation, metres "
                         "(capture.camera_model)")
            for key, cam in zip(CAMERA_NAMES, self.calibration):
                lines += ["", f"[calibration.{key}]",
                          f"name = {_toml_string(cam.name)}",
                          f"size = [{cam.size[0]}, {cam.size[1]}]",
                          "matrix = [" + ", ".join(_toml_floats(row) for row in cam.matrix)
                          + "]",
                          f"distortions = {_toml_floats(cam.distortions)}",
                          f"rotation = {_toml_floats(cam.rotation)}",
                          f"translation = {_toml_floats(cam.translation)}"]
        atomic_write_text(self.directory / SESSION_FILE, "\n".join(lines) + "\n")


def record_pairs(pairs: Iterable[ImagePair], recorder: RawRecorder | None) -> Iterator[ImagePair]:
    """Pass ``pairs`` through, writing each to ``recorder`` first (no-op for None); the
    recorder is closed when the iteration ends, however it ends."""
    if recorder is None:
        yield from pairs
        return
    try:
        for pair in pairs:
            recorder.write(*pair)
            yield pair
    finally:
        recorder.close()


def open_raw_recording(directory) -> RawRecording:
    """Read and check a recording's session and timestamps (not the videos). `InputError`
    naming the file for a missing file, another format version, a malformed session or
    timestamps file, or a frame count that disagrees with the session."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(directory, "not a raw recording: no such directory")
    session_path = directory / SESSION_FILE
    for path in [session_path, directory / TIMESTAMPS_FILE] + [
            directory / (n + VIDEO_SUFFIX) for n in CAMERA_NAMES]:
        if not path.is_file():
            raise InputError(path, "missing: a raw recording needs session.toml, "
                                   "timestamps.csv, cam0.mkv and cam1.mkv")
    try:
        session = tomllib.loads(session_path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(session_path, f"not a valid TOML file: {exc}") from None
    version = session.get("format_version")
    if version != RAW_FORMAT_VERSION:
        raise InputError(session_path, f"format_version {version!r}; this pantomap reads "
                                       f"version {RAW_FORMAT_VERSION}")
    try:
        fps = float(session["fps"])
        width, height = (int(v) for v in session["size"])
        declared = int(session["num_frames"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(session_path, f"fps, size [width, height] and num_frames are "
                                       f"required ({type(exc).__name__}: {exc})") from None
    if not (math.isfinite(fps) and fps > 0 and width > 0 and height > 0):
        raise InputError(session_path, f"fps and size must be positive, got {fps}, "
                                       f"[{width}, {height}]")
    indices, stamps = _read_timestamps(directory / TIMESTAMPS_FILE)
    if session.get("complete") and declared != len(indices):
        raise InputError(directory / TIMESTAMPS_FILE, f"{len(indices)} rows but session.toml "
                                                      f"says num_frames = {declared}")
    calibration = None
    if "calibration" in session:
        calibration = _read_calibration(session_path, session["calibration"])
    return RawRecording(directory, fps, (width, height), len(indices), indices, stamps,
                        calibration, session)


def read_raw_recording(directory) -> Iterator[ImagePair]:
    """The pairs of a raw recording, in order, with the recorded cam0 timestamps and indices.

    Checked: the files (`open_raw_recording`), and while reading, each video's image size and
    that both videos hold exactly as many frames as ``timestamps.csv`` has rows (an
    `InputError` naming the video and the frame otherwise). An interrupted recording
    (``complete = false``) replays as far as all three files agree, then reports the mismatch.
    """
    recording = open_raw_recording(directory)
    return _pairs(recording)


def _pairs(recording: RawRecording) -> Iterator[ImagePair]:
    if recording.num_frames == 0:
        return  # a take stopped before its first pair: FFmpeg cannot open its empty videos
    captures = []
    try:
        for camera in range(2):
            path = recording.video_path(camera)
            capture = cv2.VideoCapture(str(path))
            if not capture.isOpened():
                raise InputError(path, "cannot open the video")
            captures.append(capture)
        width, height = recording.size
        for i in range(recording.num_frames + 1):
            images = []
            for camera, capture in enumerate(captures):
                ok, image = capture.read()
                path = recording.video_path(camera)
                if i == recording.num_frames:
                    if ok:
                        raise InputError(path, f"more frames than the {recording.num_frames} "
                                               f"rows of {TIMESTAMPS_FILE}",
                                         frame=recording.num_frames)
                    continue
                if not ok:
                    raise InputError(path, f"ends after {i} frames; {TIMESTAMPS_FILE} has "
                                           f"{recording.num_frames} rows", frame=i)
                # OpenCV decodes grey video as three equal channels.
                image = image[..., 0] if image.ndim == 3 else image
                if image.shape != (height, width):
                    raise InputError(path, f"image is {image.shape[1]}x{image.shape[0]}, the "
                                           f"session says {width}x{height}", frame=i)
                images.append(np.ascontiguousarray(image))
            if i < recording.num_frames:
                yield ImagePair(int(recording.timestamps_ns[i, 0]), int(recording.indices[i]),
                                images[0], images[1])
    finally:
        for capture in captures:
            capture.release()


def _read_timestamps(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows or tuple(rows[0]) != TIMESTAMP_HEADER:
        raise InputError(path, f"the header must be {','.join(TIMESTAMP_HEADER)}", line=1)
    values = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != 3:
                raise ValueError
            values.append([int(v) for v in row])
        except ValueError:
            raise InputError(path, f"expected 3 integers, got {','.join(row)[:80]!r}",
                             line=line) from None
    table = np.array(values, dtype=np.int64).reshape(-1, 3)
    return table[:, 0].copy(), table[:, 1:].copy()


def _read_calibration(path: Path, tables) -> tuple[CameraCalibration, CameraCalibration]:
    cameras = []
    for key in CAMERA_NAMES:
        table = tables.get(key) if isinstance(tables, dict) else None
        if not isinstance(table, dict):
            raise InputError(path, f"[calibration.{key}] is missing")
        try:
            cameras.append(CameraCalibration(
                name=str(table["name"]), size=tuple(table["size"]), matrix=table["matrix"],
                distortions=table["distortions"], rotation=table["rotation"],
                translation=table["translation"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(path, f"[calibration.{key}]: {type(exc).__name__}: {exc}") from None
    return cameras[0], cameras[1]


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return '"' + "".join(c if c.isprintable() else f"\\u{ord(c):04x}" for c in escaped) + '"'


def _toml_float(value: float) -> str:
    return repr(float(value))  # shortest round-trip repr; finite values only


def _toml_floats(values) -> str:
    return "[" + ", ".join(_toml_float(v) for v in np.asarray(values, dtype=float).ravel()) + "]"
