"""Two videos or two USB cameras as one stream of image pairs (``--source stereo:...``).

``stereo:cam0.mp4,cam1.mp4?calibration=calibration.toml`` (recorded takes) or
``stereo:0,1?calibration=...`` (two USB cameras): frames are read from two
``cv2.VideoCapture``s, stamped (recorded files: ``CAP_PROP_POS_MSEC``; live cameras:
``time.monotonic_ns()`` at grab) and paired by timestamp (`pair_by_timestamp`) into
`capture.raw_recording.ImagePair`s (`VideoPairSource`), which `capture.pair_source` puts
through the stereo pipeline.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from capture.closing import Closing
from capture.raw_recording import ImagePair
from capture.source_spec import split_options
from solver.conventions import NS_PER_S
from solver.errors import InputError

__all__ = ["PairingCounts", "pair_by_timestamp", "VideoPairSource", "parse_stereo_spec",
           "DEFAULT_FPS"]

#: Frame rate assumed for a video or camera that does not report one.
DEFAULT_FPS = 30.0


@dataclass
class PairingCounts:
    """Frames `pair_by_timestamp` dropped from each stream for want of a partner."""

    dropped0: int = 0
    dropped1: int = 0


def pair_by_timestamp(stream0: Iterable[tuple[int, object]], stream1: Iterable[tuple[int, object]],
                      tolerance_ns: int, counts: PairingCounts | None = None
                      ) -> Iterator[tuple[int, object, int, object]]:
    """Pair two streams of ``(timestamp_ns, frame)`` (each in increasing time) whose stamps
    differ by at most ``tolerance_ns``: yields ``(t0, frame0, t1, frame1)``. A frame with no
    partner (the other stream skipped one or started later) is dropped and counted in
    ``counts``. Pulls one frame at a time from each stream; stops when either ends."""
    counts = PairingCounts() if counts is None else counts
    it0, it1 = iter(stream0), iter(stream1)
    a, b = next(it0, None), next(it1, None)
    while a is not None and b is not None:
        if abs(int(a[0]) - int(b[0])) <= tolerance_ns:
            yield int(a[0]), a[1], int(b[0]), b[1]
            a, b = next(it0, None), next(it1, None)
        elif a[0] < b[0]:
            counts.dropped0 += 1
            a = next(it0, None)
        else:
            counts.dropped1 += 1
            b = next(it1, None)
    # One stream ended: its partner's pending frame is unpaired; the rest is not read.
    counts.dropped0 += a is not None
    counts.dropped1 += b is not None


def _open_capture(device: int | str, open_capture: Callable) -> object:
    capture = open_capture(device)
    if capture is None or not capture.isOpened():
        what = f"camera {device}" if isinstance(device, int) else f"video {device}"
        raise InputError("--source", f"cannot open {what}")
    return capture


def _frames(capture, live: bool) -> Iterator[tuple[int, np.ndarray]]:
    """(timestamp_ns, grey uint8 image) of a capture until it ends."""
    while True:
        if not capture.grab():
            return
        stamp = time.monotonic_ns() if live else None
        ok, image = capture.retrieve()
        if not ok:
            return
        if stamp is None:
            stamp = int(round(capture.get(cv2.CAP_PROP_POS_MSEC) * 1e6))
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        yield stamp, image


class VideoPairSource(Closing):
    """Image pairs from two videos or two live cameras (module docstring).

    devices : two video paths (str) or camera indices (int), camera 0 first
    pair_tolerance_ns : largest stamp difference of a pair (default half a frame interval)
    open_capture : ``cv2.VideoCapture`` (replaceable for tests)
    Iterating yields `ImagePair`s (grey uint8; index counts the pairs, timestamps from camera
    0); ``counts`` (`PairingCounts`) the frames dropped unpaired; ``fps`` and ``size`` (width,
    height) are camera 0's; ``calibration`` is None (the cameras' calibration is a file). An
    `InputError` naming ``--source`` when a camera or video cannot be opened.
    """

    calibration = None

    def __init__(self, devices, pair_tolerance_ns: int | None = None,
                 open_capture: Callable = cv2.VideoCapture):
        if len(devices) != 2:
            raise InputError("--source", "a stereo source needs exactly two cameras")
        self.devices = tuple(devices)
        self._captures = []
        try:
            for d in self.devices:
                self._captures.append(_open_capture(d, open_capture))
        except InputError:
            self.close()
            raise
        first = self._captures[0]
        fps = first.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else DEFAULT_FPS
        self.size = (int(first.get(cv2.CAP_PROP_FRAME_WIDTH)),
                     int(first.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.tolerance_ns = (int(NS_PER_S / self.fps / 2) if pair_tolerance_ns is None
                             else int(pair_tolerance_ns))
        self.counts = PairingCounts()

    def __iter__(self) -> Iterator[ImagePair]:
        if not self._captures:
            raise ValueError("stereo source is closed")
        streams = [_frames(c, isinstance(d, int)) for c, d in zip(self._captures,
                                                                  self.devices)]
        pairs = pair_by_timestamp(streams[0], streams[1], self.tolerance_ns, self.counts)
        for index, (t0, image0, _, image1) in enumerate(pairs):
            yield ImagePair(t0, index, image0, image1)

    def close(self) -> None:
        for c in self._captures:
            c.release()
        self._captures = []
        self._closed = True


def parse_stereo_spec(spec: str) -> tuple[tuple[int | str, int | str], str]:
    """``stereo:A,B?calibration=PATH`` -> ((A, B), PATH); A and B camera indices (all digits)
    or video paths. `InputError` naming ``--source`` for anything else."""
    head, options = split_options(spec, ("calibration",))
    scheme, _, devices_text = head.partition(":")
    if scheme.strip().lower() != "stereo":
        raise InputError("--source", f"{spec!r} is not a stereo source (stereo:A,B?...)")
    devices = [d.strip() for d in devices_text.split(",")]
    if len(devices) != 2 or not all(devices):
        raise InputError("--source", f"{spec!r}: give two videos or cameras, e.g. "
                                     "stereo:cam0.mp4,cam1.mp4?calibration=calibration.toml")
    if "calibration" not in options:
        raise InputError("--source", f"{spec!r}: give the cameras' calibration, e.g. "
                                     "?calibration=calibration.toml")
    parsed = tuple(int(d) if d.isdigit() else d for d in devices)
    return parsed, options["calibration"]
