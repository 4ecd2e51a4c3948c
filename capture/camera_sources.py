"""The camera sources of ``--source``: ``stereo:``, ``depthai:`` and ``raw:``.

Each names a pair source (`open_camera_pairs`: two videos or USB cameras, an OAK-D, or a raw
recording replayed) and where its cameras' calibration comes from: a ``?calibration=FILE``, or
the pairs' own (an OAK-D's stored one, or the one a raw recording holds). `open_camera_source`
makes the live source of marker frames (`capture.pair_source.MarkerFrameSource`) of a
performer's marker set; ``pantomap record`` keeps the pairs of the same specs.

    stereo:cam0.mp4,cam1.mp4?calibration=calibration.toml    (or stereo:0,1?... for USB cameras)
    depthai:[DEVICE_ID][?calibration=world.toml]
    raw:DIR[?calibration=world.toml]
"""

from __future__ import annotations

import sys

from solver.errors import InputError

__all__ = ["CAMERA_SCHEMES", "RECORDING_SCHEMES", "open_camera_pairs", "camera_pair_calibration",
           "open_camera_source"]

#: ``--source`` schemes of camera pairs, and those whose raw streams ``--record-raw`` keeps.
CAMERA_SCHEMES = ("stereo", "depthai", "raw")
RECORDING_SCHEMES = ("stereo", "depthai")


def open_camera_pairs(spec: str, pace: str = "none") -> tuple[object, str | None]:
    """The pair source a camera spec names (iterable of `capture.raw_recording.ImagePair`,
    with ``fps``, ``size``, ``calibration`` and ``close``), and its ``?calibration=`` file or
    None; ``pace`` for a raw recording's replay. `InputError` naming ``--source`` for a bad
    spec; a camera that cannot be opened or no device is an `InputError` too."""
    scheme = spec.partition(":")[0].strip().lower()
    if scheme == "stereo":
        from capture.video_pairs import VideoPairSource, parse_stereo_spec
        devices, calibration = parse_stereo_spec(spec)
        return VideoPairSource(devices), calibration
    if scheme == "depthai":
        from capture.depthai_source import DepthaiPairSource, parse_depthai_spec
        device_id, calibration = parse_depthai_spec(spec)
        return DepthaiPairSource(device_id), calibration
    if scheme == "raw":
        from capture.depthai_source import ReplayPairSource
        from capture.source_spec import split_options
        head, options = split_options(spec, ("calibration",))
        directory = head.partition(":")[2].strip()
        if not directory:
            raise InputError("--source", f"{spec!r}: give the recording's folder (--record-raw "
                                         "DIR), e.g. raw:take")
        return ReplayPairSource.from_recording(directory, pace), options.get("calibration")
    raise InputError("--source", f"{spec!r} is not a camera source "
                                 f"({', '.join(s + ':' for s in CAMERA_SCHEMES)})")


def camera_pair_calibration(pairs, calibration: str | None, spec: str, required: bool = True):
    """The (cam0, cam1) `CameraCalibration` of ``pairs``: the ``calibration`` file's, checked
    against the pairs' image size, or else the pairs' own. None when neither has one and it is
    not ``required``; an `InputError` naming ``--source`` when it is."""
    from capture.calibration_file import read_camera_pair

    cameras = (pairs.calibration if calibration is None
               else read_camera_pair(calibration, pairs.size))
    if cameras is None and required:
        raise InputError("--source", f"{spec!r}: the recording holds no calibration of its "
                                     "cameras; add ?calibration=FILE")
    return cameras


def open_camera_source(spec: str, marker_set, skeleton, pace: str = "none", record_raw=None):
    """The `capture.pair_source.MarkerFrameSource` of a camera spec: its pairs through the
    stereo pipeline of its cameras, labelling to ``marker_set`` on the performer's
    ``skeleton``; ``record_raw`` (a folder) keeps the pairs. The pairs are closed if the source
    cannot be made. Warns (stderr) when the cameras' world is still camera 0's own frame."""
    from capture.pair_source import MarkerFrameSource
    from capture.raw_recording import RawRecorder
    from capture.stereo_pipeline import StereoMarkerPipeline
    from capture.world_alignment import world_is_the_camera

    pairs, calibration = open_camera_pairs(spec, pace)
    try:
        cameras = camera_pair_calibration(pairs, calibration, spec)
        stereo = StereoMarkerPipeline.for_marker_set(*cameras, marker_set, skeleton, pairs.fps)
        recorder = (RawRecorder(record_raw, pairs.fps, pairs.size, spec, cameras)
                    if record_raw is not None else None)
    except BaseException:                   # the device is let go whatever went wrong
        pairs.close()
        raise
    if world_is_the_camera(cameras[0]):
        print(f"warning: {spec}: the cameras' world is the left camera's own frame (Y down, no "
              "floor), and the labeller looks for a performer standing Y up; put the cameras "
              "in the world (pantomap calibrate l-frame --recording DIR --out world.toml) and "
              "add ?calibration=world.toml", file=sys.stderr)
    return MarkerFrameSource(pairs, stereo, recorder)
