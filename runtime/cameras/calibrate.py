"""`pantomap calibrate board` and `pantomap calibrate cameras`: print a ChArUco board; calibrate
cameras from synchronised videos of it and write an Anipose-layout ``calibration.toml``.

Every bad input (a missing or unreadable video, too few views of the board, a floor view of a
different size) is one `InputError` before anything is written.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.calibration import (IntrinsicsFit, StereoFit, calibrate_intrinsics,
                                 calibrate_stereo, camera_from_fits)
from capture.calibration_file import write_calibration
from capture.camera_model import CameraCalibration
from capture.charuco import (DEFAULT_BOARD, DEFAULT_DPI, DEFAULT_SCAN_FRAMES, BoardSpec,
                             VideoScan, board_image, board_png, check_file, make_detector,
                             scan_video)
from capture.defaults import (BOARD_DICTIONARY, BOARD_MARKER_MM, BOARD_SQUARE_MM,
                              BOARD_SQUARES_FLAG)
from capture.world_alignment import align_cameras, world_from_floor_board
from solver.errors import InputError
from solver.files import atomic_write_bytes, check_output_path

__all__ = ["board_spec", "run_calibrate_board", "run_calibrate_cameras", "CamerasResult",
           "cameras_summary"]

#: Frames of the floor video searched for the board (it lies still: a few are plenty).
_FLOOR_FRAMES = 30


def board_spec(squares: str = BOARD_SQUARES_FLAG, square_mm: float = BOARD_SQUARE_MM,
               marker_mm: float = BOARD_MARKER_MM, dictionary: str = BOARD_DICTIONARY
               ) -> BoardSpec:
    """A board from the command line's ``--squares 7x5 --square-mm 35 --marker-mm 26
    --dictionary DICT_4X4_50``; `InputError` naming the flag for a bad value."""
    try:
        nx, ny = (int(v) for v in squares.lower().split("x"))
    except ValueError:
        raise InputError("--squares", f"expected COLUMNSxROWS such as 7x5, got {squares!r}"
                         ) from None
    try:
        return BoardSpec(nx, ny, square_mm / 1000.0, marker_mm / 1000.0, dictionary)
    except ValueError as exc:
        raise InputError("--squares/--square-mm/--marker-mm/--dictionary", str(exc)) from None


def run_calibrate_board(out, spec: BoardSpec = DEFAULT_BOARD, dpi: float = DEFAULT_DPI
                        ) -> None:
    """Write the board as a PNG page (atomically) and say how to print it."""
    out = check_output_path(out)
    if not (math.isfinite(dpi) and dpi > 0):
        raise InputError("--dpi", f"must be positive, got {dpi}")
    image = board_image(spec, dpi)
    atomic_write_bytes(out, board_png(image, dpi))
    height, width = image.shape
    print(f"{out}: {spec.describe()}")
    print(f"  {width} x {height} px at {dpi:g} dpi = {width / dpi * 25.4:.0f} x "
          f"{height / dpi * 25.4:.0f} mm; print at 100 % (actual size), then measure a "
          f"square: if it is not {spec.square_m * 1000:g} mm, calibrate with the measured "
          "--square-mm")


@dataclass(frozen=True, eq=False)
class CamerasResult:
    """What `run_calibrate_cameras` found: the cameras written (in the world if a floor view
    was given, else in camera 0's frame), each video's scan and intrinsics fit, and the
    stereo fit of each camera after the first relative to camera 0."""

    cameras: tuple[CameraCalibration, ...]
    scans: tuple[VideoScan, ...]
    intrinsics: tuple[IntrinsicsFit, ...]
    stereo: tuple[StereoFit, ...]
    world: str


def _camera_names(videos: Sequence[Path]) -> list[str]:
    stems = [v.stem for v in videos]
    if len(set(stems)) == len(stems) and all(stems):
        return stems
    return [f"cam{i}" for i in range(len(videos))]


def run_calibrate_cameras(videos: Sequence, out, spec: BoardSpec = DEFAULT_BOARD,
                          floor=None, max_frames: int = DEFAULT_SCAN_FRAMES,
                          step: int | None = None, quiet: bool = False) -> CamerasResult:
    """Calibrate cameras from synchronised videos of the board and write ``out``.

    videos : two or more, one per camera, recorded together (frame i of each is the same
        moment); camera 0 (the first) is the reference: each other camera is calibrated
        against it, from the frames both see the board in. Cameras are named by the videos'
        file names (stems) when those differ, else cam0, cam1, ...
    floor : a video or image from camera 0 of the board lying on the floor
        (`capture.world_alignment.world_from_floor_board`): the cameras are written in that
        world (Y up, origin at the board's centre); without it, in camera 0's frame.
    max_frames, step : frames searched per video (`capture.charuco.scan_video`)
    Prints each camera's and each pair's RMS reprojection error and the bad frames left out.
    """
    paths = [Path(v) for v in videos]
    if len(paths) < 2:
        raise InputError("--videos", f"need at least two videos (one per camera), got "
                                     f"{len(paths)}")
    if len({p.resolve() for p in paths}) != len(paths):
        raise InputError("--videos", "the same video is given twice")
    out = check_output_path(out)
    if max_frames < 1 or (step is not None and step < 1):
        raise InputError("--max-frames/--every", "must be at least 1")
    for path in paths + ([Path(floor)] if floor is not None else []):
        check_file(path)  # before minutes of decoding
    detector = make_detector(spec)
    scans = tuple(scan_video(p, detector, max_frames, step, quiet) for p in paths)
    fits = tuple(calibrate_intrinsics(s.views, s.size, source=s.path) for s in scans)
    stereo = tuple(calibrate_stereo(scans[0].views, s.views, fits[0], fit,
                                    source=f"{scans[0].path} + {s.path}")
                   for s, fit in zip(scans[1:], fits[1:]))
    names = _camera_names(paths)
    cameras = (camera_from_fits(names[0], fits[0]),) + tuple(
        camera_from_fits(n, fit, st) for n, fit, st in zip(names[1:], fits[1:], stereo))
    world = "cam_0"
    if floor is not None:
        cameras = align_cameras(cameras, _floor_world(floor, cameras[0], spec, detector,
                                                      quiet))
        world = "floor board"
    result = CamerasResult(cameras, scans, fits, stereo, world)
    write_calibration(out, cameras, {
        "error": float(np.mean([s.rms_px for s in stereo])),
        "intrinsics_rms_px": [f.rms_px for f in fits],
        "stereo_rms_px": [s.rms_px for s in stereo],
        "world": world, "board": spec.describe(), "created_by": "pantomap calibrate cameras"})
    print(cameras_summary(result))
    print(f"wrote {out}")
    return result


def _floor_world(floor, cam0: CameraCalibration, spec: BoardSpec, detector, quiet: bool):
    scan = scan_video(floor, detector, _FLOOR_FRAMES, None, quiet)
    if scan.size != cam0.size:
        raise InputError(scan.path, f"frames are {scan.size[0]}x{scan.size[1]}, camera 0's "
                                    f"{cam0.size[0]}x{cam0.size[1]}: the floor view must come "
                                    "from camera 0")
    if not scan.views:
        raise InputError(scan.path, f"the board ({spec.describe()}) was not found in "
                                    f"{scan.frames_sampled} frames")
    view = max(scan.views, key=lambda v: v.count)
    try:
        return world_from_floor_board(cam0, view, spec)
    except ValueError as exc:
        raise InputError(scan.path, str(exc), frame=view.frame) from None


def _bad(frames: Sequence[int], rms: dict[int, float]) -> str:
    if not frames:
        return "none"
    return ", ".join(f"{f} ({rms[f]:.2f} px)" for f in frames)


def cameras_summary(result: CamerasResult) -> str:
    """Per camera: views, RMS, lens, bad frames; per pair: RMS, baseline, bad frames."""
    lines = []
    for cam, scan, fit in zip(result.cameras, result.scans, result.intrinsics):
        k = fit.matrix
        lines.append(f"{cam.name} ({scan.path}, {scan.size[0]}x{scan.size[1]}): board in "
                     f"{len(scan.views)} of {scan.frames_sampled} frames searched; RMS "
                     f"{fit.rms_px:.3f} px over {len(fit.good_frames)} views; fx {k[0, 0]:.1f} "
                     f"fy {k[1, 1]:.1f} cx {k[0, 2]:.1f} cy {k[1, 2]:.1f} px")
        lines.append(f"  bad frames (left out): {_bad(fit.bad_frames, fit.view_rms_px)}")
    first = result.cameras[0].name
    for cam, st in zip(result.cameras[1:], result.stereo):
        angle = math.degrees(float(np.linalg.norm(st.rotation)))
        lines.append(f"{cam.name} relative to {first}: RMS {st.rms_px:.3f} px over "
                     f"{len(st.good_frames)} frames both see; baseline "
                     f"{st.baseline_m:.4f} m, rotation {angle:.2f} deg")
        lines.append(f"  bad frames (left out): {_bad(st.bad_frames, st.view_rms_px)}")
    counts = {s.frame_count for s in result.scans}
    if len(counts) > 1:
        lines.append("warning: the videos have different lengths ("
                     + ", ".join(str(s.frame_count) for s in result.scans)
                     + " frames): frames are paired by index, so they must start together")
    lines.append(f"world frame: {result.world}")
    return "\n".join(lines)
