"""The DepthAI source (``--source depthai:[DEVICE_ID]``): the two global-shutter mono cameras of an
OAK-D / OAK-D Pro (depthai 3.x) as synchronised grey image pairs, plus the device's own stored
calibration, for the host's detection -> triangulation -> labelling path.

* `find_device` / `parse_depthai_spec`: which device; no device is an `InputError` within about
  a second (``dai.Device.getAllAvailableDevices``, no pipeline, no boot).
* `calibration_from_device`: the stored calibration as two `CameraCalibration` (left CAM_B at
  the identity, right CAM_C from the stored left -> right extrinsics, centimetres -> metres).
  World alignment comes later (the floor board).
* `DepthaiPairSource`: the live pairs from a device (on-device Sync by timestamp, IR flood on
  where the device has one, the dot projector off: its dots would look like markers).
* `ReplayPairSource`: the same pairs from a recorded pair of videos through depthai's host-only
  pipeline (``dai.Pipeline(False)`` + two ``ReplayVideo`` nodes): the host side, device-free.

`capture.pair_source.MarkerFrameSource` turns either into a live source of marker frames.

Pairs are `capture.raw_recording.ImagePair` ``(timestamp_ns, index, left, right)``; timestamps
are the left frame's, mid-exposure, on depthai's host-synchronised monotonic clock, integer ns.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import cv2
import depthai as dai
import numpy as np

from capture.camera_model import CameraCalibration
from capture.closing import Closing
from capture.raw_recording import ImagePair, open_raw_recording
from capture.source_spec import split_options
from solver.conventions import METRES_PER_CM, NS_PER_S
from solver.errors import InputError

__all__ = ["parse_depthai_spec", "find_device", "calibration_from_device", "DepthaiPairSource",
           "ReplayPairSource", "LEFT_SOCKET", "RIGHT_SOCKET", "DEFAULT_SIZE",
           "DEFAULT_FPS", "DEFAULT_IR_FLOOD"]

SCHEME = "depthai"
LEFT_SOCKET = dai.CameraBoardSocket.CAM_B
RIGHT_SOCKET = dai.CameraBoardSocket.CAM_C
#: Half of the OV9282's 1280x800: an exact 2x downscale, so the stored intrinsics scale exactly.
DEFAULT_SIZE = (640, 400)
DEFAULT_FPS = 30.0
#: Fraction of the flood LED's 1500 mA (``Device.setIrFloodLightIntensity``).
DEFAULT_IR_FLOOD = 0.5
DEFAULT_ISO = 400
#: A stereo head's baseline must lie in this range (metres): outside it the stored extrinsics
#: were misread (units, direction) or the device is not a stereo head.
BASELINE_RANGE_M = (0.01, 1.0)
#: Give up on a stream that delivers nothing for this long.
FRAME_TIMEOUT_S = 5.0
#: ReplayVideo's rate when the host paces (or does not): 0 ms between frames; the blocking
#: output queues hold it back to the consumer's speed.
_REPLAY_AS_FAST_AS_POSSIBLE = 10_000.0
PACES = ("none", "realtime")


# --- which device ---------------------------------------------------------------------------------

def parse_depthai_spec(spec: str) -> tuple[str | None, str | None]:
    """The device id of ``"depthai:"`` (None: the first device found) or ``"depthai:ID"``
    (an MXID / device id, or a name such as an IP address), and the calibration file of
    ``?calibration=FILE`` (the cameras in the world, replacing the device's stored calibration)
    or None. `InputError` naming ``--source`` for anything else."""
    head, options = split_options(spec, ("calibration",))
    scheme, sep, argument = head.partition(":")
    if not sep or scheme.strip().lower() != SCHEME:
        raise InputError("--source", f"{spec!r} is not a DepthAI source; expected depthai: or "
                                     "depthai:DEVICE_ID")
    argument = argument.strip()
    if any(c.isspace() for c in argument):
        raise InputError("--source", f"{spec!r}: a device id has no spaces")
    return argument or None, options.get("calibration")


def find_device(device_id: str | None = None, timeout_ms: int = 1000) -> dai.DeviceInfo:
    """The available device with this id or name (any, for None), scanning for up to
    ``timeout_ms`` (each scan of ``dai.Device.getAllAvailableDevices`` takes ~0.5 s).

    `InputError` naming ``--source`` when there is no device at all, or none with that id
    (listing the ones found).
    """
    source = f"--source {SCHEME}:{device_id or ''}"
    deadline = time.monotonic() + max(0, timeout_ms) / 1000.0
    while True:
        found = list(dai.Device.getAllAvailableDevices())
        for info in found:
            if device_id is None or device_id in (info.getDeviceId(), info.name):
                return info
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    if not found:
        raise InputError(source, "no DepthAI device found (is an OAK-D plugged in? On Linux, "
                                 "are the Luxonis udev rules installed? In a container, is "
                                 "/dev/bus/usb passed through?)")
    listed = ", ".join(f"{info.getDeviceId()} ({info.name}, {info.state.name})"
                       for info in found)
    raise InputError(source, f"no DepthAI device {device_id!r}; found: {listed}")


# --- calibration ----------------------------------------------------------------------------------

class CalibrationReader(Protocol):
    """The part of ``dai.CalibrationHandler`` (``Device.readCalibration()``) used here."""

    def getCameraIntrinsics(self, cameraId, resizeWidth: int, resizeHeight: int): ...

    def getDistortionCoefficients(self, cameraId): ...

    def getDistortionModel(self, cameraId): ...

    def getCameraExtrinsics(self, srcCamera, dstCamera, useSpecTranslation: bool, unit): ...


def calibration_from_device(calib: CalibrationReader, size: tuple[int, int] = DEFAULT_SIZE,
                            source: str = SCHEME
                            ) -> tuple[CameraCalibration, CameraCalibration]:
    """(left, right) `CameraCalibration` of the mono pair at ``size`` (width, height) from a
    device's stored calibration; the left camera's frame is the world (identity extrinsics).

    Intrinsics: ``getCameraIntrinsics(socket, width, height)`` (depthai rescales the stored
    ones). Distortion: the 14 Perspective (OpenCV rational) coefficients. Right extrinsics:
    ``getCameraExtrinsics(CAM_B, CAM_C)``, the calibrated (not CAD) 4x4 ``[R | T]`` mapping
    left-camera coordinates to right-camera ones, ``T`` asked for in centimetres and converted
    here. `InputError` naming ``source`` when the device lacks calibration data, uses a lens
    model other than Perspective, or the stored baseline is implausible.
    """
    width, height = (int(v) for v in size)
    cameras = []
    for socket in (LEFT_SOCKET, RIGHT_SOCKET):
        try:
            matrix = np.array(calib.getCameraIntrinsics(socket, width, height), dtype=float)
            model = calib.getDistortionModel(socket)
            distortions = np.array(calib.getDistortionCoefficients(socket), dtype=float)
        except RuntimeError as exc:
            raise InputError(source, f"the device holds no calibration for {socket.name}: "
                                     f"{exc}") from None
        if model != dai.CameraModel.Perspective:
            raise InputError(source, f"{socket.name} is calibrated with the {model.name} lens "
                                     "model; only Perspective is supported")
        if distortions.size > 14:
            raise InputError(source, f"{socket.name}: {distortions.size} distortion "
                                     "coefficients, expected at most 14")
        cameras.append((socket, matrix, np.pad(distortions, (0, 14 - distortions.size))))
    try:
        left2right = np.array(calib.getCameraExtrinsics(
            LEFT_SOCKET, RIGHT_SOCKET, useSpecTranslation=False, unit=dai.LengthUnit.CENTIMETER),
            dtype=float)
    except RuntimeError as exc:
        raise InputError(source, f"the device holds no CAM_B -> CAM_C extrinsics: {exc}") from None
    if left2right.shape != (4, 4):
        raise InputError(source, f"extrinsics must be 4x4, got {left2right.shape}")
    rotation = left2right[:3, :3]
    translation_m = left2right[:3, 3] * METRES_PER_CM
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3) or np.linalg.det(
            rotation) <= 0:
        raise InputError(source, "the stored CAM_B -> CAM_C rotation is not a rotation")
    right_centre_m = -rotation.T @ translation_m      # in the left camera's frame
    baseline_m = float(np.linalg.norm(right_centre_m))
    low, high = BASELINE_RANGE_M
    if not (low <= baseline_m <= high) or right_centre_m[0] <= 0:
        raise InputError(source, f"implausible stereo calibration: the right camera's centre "
                                 f"is at {np.round(right_centre_m, 4).tolist()} m from the left "
                                 f"one (expected {low:g}-{high:g} m to its right, +x)")
    (s0, k0, d0), (s1, k1, d1) = cameras
    left = CameraCalibration(s0.name, (width, height), k0, d0, np.zeros(3), np.zeros(3))
    right = CameraCalibration(s1.name, (width, height), k1, d1,
                              cv2.Rodrigues(rotation)[0].ravel(), translation_m)
    return left, right


# --- frames -> pairs ------------------------------------------------------------------------------

def _ns(delta: datetime.timedelta) -> int:
    """A depthai timestamp (timedelta, microsecond resolution) as integer nanoseconds."""
    return ((delta.days * 86_400 + delta.seconds) * 1_000_000 + delta.microseconds) * 1_000


def _grey(frame: dai.ImgFrame) -> np.ndarray:
    if frame.getType() != dai.ImgFrame.Type.GRAY8:
        raise RuntimeError(f"expected a GRAY8 frame, got {frame.getType()}")
    return frame.getCvFrame()  # always a copy


def _pair(left: dai.ImgFrame, right: dai.ImgFrame, timestamp_ns: int | None = None,
          index: int | None = None) -> ImagePair:
    """The pair of two frames: the left one's mid-exposure timestamp and sequence number unless
    given (a recording's)."""
    if timestamp_ns is None:
        timestamp_ns = _ns(left.getTimestamp(dai.CameraExposureOffset.MIDDLE))
    if index is None:
        index = left.getSequenceNum()
    return ImagePair(int(timestamp_ns), int(index), _grey(left), _grey(right))


# --- the live device ------------------------------------------------------------------------------

class DepthaiPairSource(Closing):
    """Live pairs from an OAK-D / OAK-D Pro: CAM_B (left) and CAM_C (right) at ``size`` and
    ``fps``, GRAY8, without on-device undistortion, grouped on the device by timestamp (within
    half a frame period).

    device_id : MXID or name, None for the first device; no device is an `InputError` (fast)
    ir_flood : flood LED intensity 0..1 where the device has an IR driver (OAK-D Pro); 0 = off.
        The dot projector is always switched off.
    exposure_us : manual exposure (with ``iso``) for both cameras, else auto exposure

    Attributes: ``calibration`` (left, right) from the device (`calibration_from_device`),
    ``device_info``, ``has_ir`` (an IR driver exists). Iterate once (a live stream); the newest
    pairs win when the consumer is slow (a queue of 4, non-blocking), so ``index`` (the left
    camera's sequence number) may skip. Use as a context manager or call `close`.
    """

    def __init__(self, device_id: str | None = None, size: tuple[int, int] = DEFAULT_SIZE,
                 fps: float = DEFAULT_FPS, ir_flood: float = DEFAULT_IR_FLOOD,
                 exposure_us: int | None = None, iso: int = DEFAULT_ISO,
                 timeout_ms: int = 1000):
        if not 0.0 <= ir_flood <= 1.0:
            raise InputError("--source", f"IR flood intensity must be in 0..1, got {ir_flood}")
        self.source = f"{SCHEME}:{device_id or ''}"
        self.size = tuple(int(v) for v in size)
        self.fps = float(fps)
        self.ir_flood = float(ir_flood)
        self.exposure_us, self.iso = exposure_us, int(iso)
        self.device_info = find_device(device_id, timeout_ms)
        try:
            self._device = dai.Device(self.device_info)
        except RuntimeError as exc:
            raise InputError(self.source, f"cannot connect to {self.device_info.getDeviceId()} "
                                          f"(in use by another program?): {exc}") from None
        try:
            self.calibration = calibration_from_device(self._device.readCalibration(),
                                                       self.size, self.source)
            self.has_ir = bool(self._device.getIrDrivers())
        except BaseException:
            self._device.close()
            raise
        self._pipeline = None
        self._started = False
        self._closed = False

    def __iter__(self) -> Iterator[ImagePair]:
        if self._closed:
            raise ValueError(f"DepthAI source {self.source} is closed")
        if self._started:
            raise ValueError(f"DepthAI source {self.source} streams once")
        self._started = True
        return self._pairs()

    def _pairs(self) -> Iterator[ImagePair]:
        pipeline = self._pipeline = dai.Pipeline(self._device)
        sync = pipeline.create(dai.node.Sync)
        sync.setSyncThreshold(datetime.timedelta(seconds=0.5 / self.fps))
        for name, socket in (("left", LEFT_SOCKET), ("right", RIGHT_SOCKET)):
            camera = pipeline.create(dai.node.Camera).build(socket)
            if self.exposure_us is not None:
                camera.initialControl.setManualExposure(int(self.exposure_us), self.iso)
            camera.requestOutput(self.size, dai.ImgFrame.Type.GRAY8, fps=self.fps,
                                 enableUndistortion=False).link(sync.inputs[name])
        queue = sync.out.createOutputQueue(maxSize=4, blocking=False)
        pipeline.start()
        try:
            self._device.setIrLaserDotProjectorIntensity(0.0)
            if self.has_ir:
                self._device.setIrFloodLightIntensity(self.ir_flood)
            while not self._closed:
                try:
                    group = queue.get(datetime.timedelta(seconds=FRAME_TIMEOUT_S))
                except dai.MessageQueue.QueueException:
                    if self._closed:
                        return
                    raise InputError(self.source, "the device stopped streaming "
                                                  "(unplugged?)") from None
                if group is None:
                    raise InputError(self.source, f"no frames for {FRAME_TIMEOUT_S:g} s")
                yield _pair(group["left"], group["right"])
        finally:
            pipeline.stop()

    def close(self) -> None:
        """Stop the stream, switch the flood light off and release the device."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._pipeline is not None and self._pipeline.isRunning():
                self._pipeline.stop()
            if self.has_ir:
                self._device.setIrFloodLightIntensity(0.0)
        finally:
            self._device.close()

    def __repr__(self) -> str:
        return (f"DepthaiPairSource({self.device_info.getDeviceId()!r}, {self.size[0]}x"
                f"{self.size[1]} at {self.fps:g} fps, IR {'on' if self.has_ir else 'none'})")


# --- replay through the host-only pipeline --------------------------------------------------------

class ReplayPairSource(Closing):
    """Pairs from a recorded pair of grey videos, through depthai's host-only pipeline
    (``dai.Pipeline(False)``, one ``ReplayVideo`` node per video, GRAY8 out).

    timestamps_ns, indices : (N,) the recorded ones (a raw recording's), else the replay's own:
        the left frame's timestamp and sequence number (0, 1, ...)
    pace : ``"none"``: as fast as the consumer takes pairs; ``"realtime"``: pair i no earlier
        than ``start + (timestamps_ns[i] - timestamps_ns[0])``, or ``start + i / fps`` without
        recorded timestamps

    Both videos must open and hold the same number of frames of the same size (counted once,
    at open, with OpenCV): an `InputError` naming the file otherwise. Why count: a
    non-looping ReplayVideo stops the whole pipeline at its end, dropping frames still queued,
    so the nodes loop and the host stops after N pairs. Each ``iter()`` replays from the start.
    """

    def __init__(self, left_video, right_video, timestamps_ns=None, indices=None,
                 pace: str = "none", fps: float = DEFAULT_FPS):
        if pace not in PACES:
            raise InputError("--pace", f"must be one of {', '.join(PACES)}, got {pace!r}")
        self.paths = (Path(left_video), Path(right_video))
        self.pace, self.fps = pace, float(fps)
        counts, sizes = zip(*(_video_frames(path) for path in self.paths))
        if counts[0] != counts[1]:
            raise InputError(self.paths[1], f"{counts[1]} frames but {self.paths[0].name} has "
                                            f"{counts[0]}; a pair needs equal counts")
        if sizes[0] != sizes[1]:
            raise InputError(self.paths[1], f"frames are {sizes[1][0]}x{sizes[1][1]} but "
                                            f"{self.paths[0].name}'s are "
                                            f"{sizes[0][0]}x{sizes[0][1]}")
        self.num_frames, self.size = counts[0], sizes[0]
        self._stamps = self._indices = None
        for name, values in (("timestamps_ns", timestamps_ns), ("indices", indices)):
            if values is None:
                continue
            values = np.asarray(values, dtype=np.int64).ravel()
            if len(values) != self.num_frames:
                raise InputError(self.paths[0], f"{len(values)} {name} for "
                                                f"{self.num_frames} frames")
            setattr(self, "_stamps" if name == "timestamps_ns" else "_indices", values)
        #: (left, right) `CameraCalibration` where known (`from_recording`), else None
        self.calibration: tuple[CameraCalibration, CameraCalibration] | None = None
        self._closed = False

    @classmethod
    def from_recording(cls, directory, pace: str = "none") -> "ReplayPairSource":
        """Replay a `capture.raw_recording` directory with its recorded timestamps and
        indices; ``.calibration`` is the recording's (or None)."""
        recording = open_raw_recording(directory)
        source = cls(recording.video_path(0), recording.video_path(1),
                     recording.timestamps_ns[:, 0], recording.indices, pace, recording.fps)
        source.calibration = recording.calibration
        return source

    def __len__(self) -> int:
        return self.num_frames

    def __iter__(self) -> Iterator[ImagePair]:
        if self._closed:
            raise ValueError(f"replay of {self.paths[0]} is closed")
        return self._pairs()

    def _pairs(self) -> Iterator[ImagePair]:
        pipeline = dai.Pipeline(False)
        queues = []
        for path in self.paths:
            replay = pipeline.create(dai.node.ReplayVideo)
            replay.setReplayVideoFile(path)
            replay.setOutFrameType(dai.ImgFrame.Type.GRAY8)
            replay.setLoop(True)
            replay.setFps(_REPLAY_AS_FAST_AS_POSSIBLE)
            queues.append(replay.out.createOutputQueue(maxSize=4, blocking=True))
        pipeline.start()
        start = time.monotonic_ns()
        timeout = datetime.timedelta(seconds=FRAME_TIMEOUT_S)
        try:
            for i in range(self.num_frames):
                if self._closed:
                    return
                try:
                    left, right = (queue.get(timeout) for queue in queues)
                except dai.MessageQueue.QueueException:
                    raise InputError(self.paths[0], f"ReplayVideo stopped after {i} of "
                                                    f"{self.num_frames} pairs", frame=i) from None
                if left is None or right is None:
                    raise InputError(self.paths[0], f"ReplayVideo delivered no frame for "
                                                    f"{FRAME_TIMEOUT_S:g} s", frame=i)
                if left.getSequenceNum() != right.getSequenceNum():
                    raise RuntimeError(f"replay out of step: left frame "
                                       f"{left.getSequenceNum()}, right {right.getSequenceNum()}")
                stamp = None if self._stamps is None else int(self._stamps[i])
                index = None if self._indices is None else int(self._indices[i])
                if self.pace == "realtime":
                    offset = (stamp - int(self._stamps[0]) if stamp is not None
                              else round(i * NS_PER_S / self.fps))
                    delay = start + offset - time.monotonic_ns()
                    if delay > 0:
                        time.sleep(delay / NS_PER_S)
                yield _pair(left, right, stamp, index)
        finally:
            pipeline.stop()

    def close(self) -> None:
        """A replay in progress stops at its next pair."""
        self._closed = True

    def __repr__(self) -> str:
        return (f"ReplayPairSource({str(self.paths[0])!r}, {str(self.paths[1])!r}, "
                f"{self.num_frames} pairs of {self.size[0]}x{self.size[1]}, pace={self.pace!r})")


def _video_frames(path: Path) -> tuple[int, tuple[int, int]]:
    """(frame count, (width, height)) of a video, by decoding it (container counts are
    estimates)."""
    if not path.is_file():
        raise InputError(path, "no such video file")
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise InputError(path, "cannot open the video")
        count = 0
        while capture.grab():
            count += 1
        size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        capture.release()
    if count == 0:
        raise InputError(path, "the video holds no frames")
    return count, size
