"""`pantomap calibrate l-frame`: put calibrated cameras into the world from an L-frame, three
bright markers lying on the floor, instead of a board.

    pantomap calibrate l-frame --calibration IN.toml --videos cam0.mp4 cam1.mp4 --out OUT.toml
    pantomap calibrate l-frame --recording DIR --out OUT.toml

The first two cameras of the calibration see the L-frame (and nothing else bright) in the two
videos, recorded together; or a raw recording (``--record-raw DIR``, `pantomap record`) gives
both, its videos and the calibration its session holds (an OAK-D's own, in the left camera's
frame). Each frame pair's bright points are triangulated
(`capture.stereo_pipeline.stereo_points`); the frames with exactly three are kept, their points
put in one order (nearest to the first such frame's) and the median taken. The world then
follows `capture.world_alignment.l_frame_corners`: origin at the corner, +X along the longer
arm, +Y up (towards the cameras), +Z along the shorter arm's line. Every camera of the file is
re-expressed in that world and written with the file's other metadata. Bad input (a missing
video, frames without the three points, points that do not form an L) is one `InputError`
before anything is written.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from capture.calibration_file import read_calibration, write_calibration
from capture.charuco import check_file
from capture.defaults import L_FRAME_FRAMES
from capture.stereo_pipeline import stereo_points
from capture.world_alignment import align_cameras, l_frame_corners, world_from_l_frame
from solver.errors import InputError
from solver.files import check_output_path

__all__ = ["run_calibrate_l_frame", "run_calibrate_l_frame_of_recording", "calibrate_l_frame",
           "median_l_frame"]

DEFAULT_FRAMES = L_FRAME_FRAMES
#: Frames with exactly the three points needed.
MIN_FRAMES = 3


def _gray_frames(path: Path, count: int) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(path, "cannot be opened as a video")
    frames = []
    try:
        while len(frames) < count:
            ok, image = capture.read()
            if not ok:
                break
            frames.append(image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    finally:
        capture.release()
    if not frames:
        raise InputError(path, "has no frames")
    return frames


def median_l_frame(point_sets: Sequence[np.ndarray]) -> tuple[np.ndarray, int]:
    """The three points (3, 3) of the frames that saw exactly three, in the first such
    frame's order, each the median over those frames; and how many frames that was."""
    threes = [np.asarray(p, dtype=float) for p in point_sets if len(p) == 3]
    if len(threes) < MIN_FRAMES:
        raise ValueError(f"only {len(threes)} of {len(point_sets)} frame pairs show exactly "
                         f"three bright points (at least {MIN_FRAMES} are needed): is the "
                         "L-frame in both views, and nothing else bright?")
    first = threes[0]
    ordered = []
    for pts in threes:
        d = np.linalg.norm(first[:, None] - pts[None], axis=-1)
        ordered.append(pts[np.argmin(d, axis=1)])
    return np.median(np.stack(ordered), axis=0), len(threes)


def run_calibrate_l_frame(calibration, videos: Sequence, out, frames: int = DEFAULT_FRAMES,
                          quiet: bool = False) -> np.ndarray:
    """Write ``out``: the calibration's cameras in the L-frame's world (module docstring).
    Returns the L-frame's three points in that world (origin, +X end, +Z end), metres."""
    paths = [Path(v) for v in videos]
    if len(paths) != 2:
        raise InputError("--videos", f"need the two videos of cameras 0 and 1, got "
                                     f"{len(paths)}")
    for path in paths:
        check_file(path)
    calib = read_calibration(calibration)
    if len(calib.cameras) < 2:
        raise InputError(calibration, "needs at least two cameras")
    return calibrate_l_frame(calib.cameras, calib.metadata, paths, out, frames, quiet)


def run_calibrate_l_frame_of_recording(recording, out, frames: int = DEFAULT_FRAMES,
                                       quiet: bool = False) -> np.ndarray:
    """As `run_calibrate_l_frame`, from a raw recording (``--record-raw DIR``, `pantomap
    record`): its two videos and the calibration its session holds (an OAK-D's stored one)."""
    from capture.raw_recording import open_raw_recording

    found = open_raw_recording(recording)
    if found.calibration is None:
        raise InputError(recording, "the recording holds no calibration of its cameras")
    return calibrate_l_frame(found.calibration, {"recording": str(recording)},
                             [found.video_path(0), found.video_path(1)], out, frames, quiet)


def calibrate_l_frame(cameras: Sequence, metadata: dict, videos: Sequence[Path], out,
                      frames: int = DEFAULT_FRAMES, quiet: bool = False) -> np.ndarray:
    """The cameras (the first two filmed ``videos``) put in the L-frame's world and written to
    ``out`` with ``metadata``; returns the L-frame's three points in that world."""
    out = check_output_path(out)
    if frames < 1:
        raise InputError("--frames", "must be at least 1")
    cam0, cam1 = cameras[:2]
    paths = list(videos)
    images = [_gray_frames(p, frames) for p in paths]
    for cam, imgs, path in zip((cam0, cam1), images, paths):
        if imgs[0].shape[::-1] != tuple(cam.size):
            raise InputError(path, f"its frames are {imgs[0].shape[1]}x{imgs[0].shape[0]}, "
                                   f"camera {cam.name} is {cam.size[0]}x{cam.size[1]}")
    point_sets = [stereo_points(cam0, cam1, a, b) for a, b in zip(*images)]
    try:
        points, used = median_l_frame(point_sets)
        corners = l_frame_corners(points, cam0.centre_world_m)
        world2ref = world_from_l_frame(*corners)
    except ValueError as exc:
        raise InputError(f"{paths[0]} + {paths[1]}", str(exc)) from None
    aligned = align_cameras(cameras, world2ref)
    metadata = {k: v for k, v in metadata.items() if k != "units"}
    metadata.update({"world": "L-frame", "created_by": "pantomap calibrate l-frame"})
    write_calibration(out, aligned, metadata)
    ref2world = np.linalg.inv(world2ref)
    in_world = np.array([(ref2world @ np.append(c, 1.0))[:3] for c in corners])
    if not quiet:
        x_arm, z_arm = (float(np.linalg.norm(in_world[i] - in_world[0])) for i in (1, 2))
        print(f"L-frame from {used} of {len(point_sets)} frame pairs: +X arm {x_arm:.3f} m, "
              f"+Z arm {z_arm:.3f} m; camera 0 at height "
              f"{aligned[0].centre_world_m[1]:.2f} m")
        print(f"wrote {out}")
    return in_world
