"""`pantomap record`: keep a camera pair's raw images, without solving anything.

    pantomap record --source depthai:[ID][?calibration=WORLD.toml]|stereo:0,1?calibration=C.toml
        --out DIR [--seconds S]

The pairs go into a raw recording (`capture.raw_recording`: two lossless videos, their
timestamps, and the cameras' calibration), as ``live --record-raw DIR`` keeps them. What it is
for: a take of the L-frame for ``pantomap calibrate l-frame --recording DIR`` (the device's
cameras put in the world), or a take to replay later through ``--source raw:DIR``. It stops
after ``--seconds`` of the cameras' time, or at Ctrl-C, and the recording is complete either
way.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from capture.raw_recording import ImagePair, RawRecorder, record_pairs
from solver.conventions import NS_PER_S
from solver.errors import InputError

__all__ = ["run_record", "record_for"]


def record_for(pairs: Iterable[ImagePair], recorder: RawRecorder,
               seconds: float | None = None) -> int:
    """Write ``pairs`` to ``recorder`` until one is ``seconds`` after the first (by their
    timestamps; None: until they end); returns how many were written. Ctrl-C ends it too."""
    first = None
    try:
        for pair in record_pairs(pairs, recorder):
            first = pair.timestamp_ns if first is None else first
            if seconds is not None and pair.timestamp_ns - first >= seconds * NS_PER_S:
                break
    except KeyboardInterrupt:
        pass
    return recorder.num_frames


def run_record(source: str, out: Path, seconds: float | None = None,
               quiet: bool = False) -> int:
    """Record ``source`` (a camera spec, `capture.camera_sources`) into ``out`` (module
    docstring); returns the number of pairs. `InputError` for a bad spec, no device, a
    calibration file that does not fit the cameras, or an ``out`` that already holds files,
    before anything is written."""
    from capture.camera_sources import camera_pair_calibration, open_camera_pairs

    if seconds is not None and not seconds > 0:
        raise InputError("--seconds", f"must be positive, got {seconds:g}")
    pairs, calibration = open_camera_pairs(source)
    with pairs:
        cameras = camera_pair_calibration(pairs, calibration, source, required=False)
        with RawRecorder(out, pairs.fps, pairs.size, source, cameras) as recorder:
            if not quiet:
                print(f"record: {source} into {out}; Ctrl-C stops")
            count = record_for(pairs, recorder, seconds)
    if not quiet:
        print(f"record: {count} pairs into {out}")
    return count
