"""`pantomap render`: draw a BVH motion offscreen to a PNG, an MP4 or a contact sheet.

    pantomap render TAKE.bvh --out F.png [--frame N]           one frame (default 0)
    pantomap render TAKE.bvh --out F.mp4 [--frames A:B]        a range (default all), mp4v
    pantomap render TAKE.bvh --out F.png --sheet K [--frames A:B]   K evenly spaced frames

Optional ``--markers M.c3d`` draws a C3D file's markers as observed markers, paired with the
motion by time (the nearest marker sample to each frame's time; none where the file has
none). ``--size WxH`` is the image size (each cell's, for a sheet). The camera is fixed for
the whole output: it frames the bounding box of the whole motion, its markers and the floor
under them, from the side and front (`CAMERA_YAW_DEG`). Each frame's HUD shows its number and
time; the root's trail from the first output frame is drawn. Frames are rendered headless
(EGL) and written atomically: on any error there is no output file, partial or otherwise.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import cv2
import numpy as np

from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.markers import MarkerTrack
from solver.errors import InputError
from solver.files import atomic_write, atomic_write_bytes
from solver.kinematics import forward_kinematics, points_world
from solver.skeleton import Motion
from viewer.camera import OrbitCamera, frame_box
from viewer.context import create_context
from viewer.hud import hud_lines
from viewer.scene import SKY, FrameState, Scene

DEFAULT_SIZE = (1280, 720)
#: Where the auto camera stands: 60 degrees round from the world's +Z (the CMU walking
#: direction) towards +X, 15 degrees up.
CAMERA_YAW_DEG = 60.0
CAMERA_PITCH_DEG = 15.0
VIDEO_FOURCC = "mp4v"
#: Largest image side accepted, pixels (also the limit of a whole contact sheet).
MAX_SIDE = 8192
_MIN_SIDE = 16
_SIZE_RE = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")
_RANGE_RE = re.compile(r"\s*(\d*)\s*:\s*(\d*)\s*")


def parse_size(size) -> tuple[int, int]:
    """``"1280x720"`` or ``(1280, 720)`` -> (width, height); InputError if impossible."""
    try:
        if isinstance(size, str):
            width, height = (int(v) for v in _SIZE_RE.fullmatch(size).groups())
        else:
            width, height = (int(v) for v in size)
    except (AttributeError, TypeError, ValueError):
        raise InputError("--size", f"expected WIDTHxHEIGHT such as 1280x720, got {size!r}"
                         ) from None
    if not (_MIN_SIDE <= width <= MAX_SIDE and _MIN_SIDE <= height <= MAX_SIDE):
        raise InputError("--size", f"each side must be {_MIN_SIDE} to {MAX_SIDE} pixels, got "
                         f"{width}x{height}")
    return width, height


def parse_frames(frames, num_frames: int, source) -> range:
    """``"A:B"`` (either end may be left out) or ``(A, B)`` -> frames A..B-1 of a motion of
    ``num_frames`` (None: all of them); InputError unless 0 <= A < B <= num_frames."""
    if frames is None:
        return range(num_frames)
    try:
        if isinstance(frames, str):
            start, stop = (int(v) if v else None for v in _RANGE_RE.fullmatch(frames).groups())
        else:
            start, stop = (None if v is None else int(v) for v in frames)
    except (AttributeError, TypeError, ValueError):
        raise InputError("--frames", f"expected START:STOP such as 0:30, got {frames!r}"
                         ) from None
    start, stop = 0 if start is None else start, num_frames if stop is None else stop
    if not 0 <= start < stop <= num_frames:
        raise InputError(source, f"frames {start}:{stop} are not a range of the motion's "
                         f"{num_frames} frames (0:{num_frames})")
    return range(start, stop)


def skeleton_points(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions and the end sites (bone tips) as one point tree.

    Returns points (T, J + E, 3) metres, the J joints then the E end sites, and parents
    (J + E,): an end site's parent is the joint it ends.
    """
    skeleton = motion.skeleton
    rot_world, pos_world = forward_kinematics(skeleton.parents, motion.rot_local,
                                              motion.pos_local_m)
    ends = np.flatnonzero(np.all(np.isfinite(skeleton.end_sites_m), axis=1))
    tips = points_world(rot_world, pos_world, ends, skeleton.end_sites_m[ends])
    return (np.concatenate([pos_world, tips], axis=1),
            np.concatenate([skeleton.parents, ends]))


def markers_at_times(track: MarkerTrack, times_s: np.ndarray) -> np.ndarray:
    """(T, M, 3) the marker sample nearest each time (seconds from the track's first
    sample); NaN where the time is more than half a sample outside the track."""
    index = np.rint(np.asarray(times_s) * track.fps).astype(np.int64)
    inside = (index >= 0) & (index < track.num_frames)
    out = np.full((len(index), track.num_markers, 3), np.nan)
    out[inside] = track.positions_world_m[index[inside]]
    return out


def auto_camera(points_m: np.ndarray, markers_m: np.ndarray | None, aspect: float
                ) -> OrbitCamera:
    """A camera seeing every point (T, P, 3) and finite marker (T, M, 3) of the motion and
    the floor under them, from (`CAMERA_YAW_DEG`, `CAMERA_PITCH_DEG`)."""
    cloud = points_m.reshape(-1, 3)
    if markers_m is not None:
        cloud = np.concatenate([cloud, markers_m.reshape(-1, 3)])
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    lo[1], hi[1] = min(lo[1], 0.0), max(hi[1], 0.0)
    return frame_box(lo, hi, aspect, CAMERA_YAW_DEG, CAMERA_PITCH_DEG)


def contact_sheet(images: list[np.ndarray], columns: int) -> np.ndarray:
    """Images of one size (H, W, 3) in a grid of ``columns``, row by row, empty cells sky."""
    height, width = images[0].shape[:2]
    rows = math.ceil(len(images) / columns)
    sheet = np.empty((rows * height, columns * width, 3), dtype=np.uint8)
    sheet[:] = SKY
    for k, image in enumerate(images):
        r, c = divmod(k, columns)
        sheet[r * height:(r + 1) * height, c * width:(c + 1) * width] = image
    return sheet


def write_png(path: Path, image_rgb: np.ndarray) -> None:
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(image_rgb[..., ::-1]))
    if not ok:
        raise RuntimeError(f"OpenCV could not encode {path} as PNG")
    atomic_write_bytes(path, encoded.tobytes())


def write_mp4(path: Path, images, fps: float, size: tuple[int, int]) -> int:
    """Encode the RGB images of an iterable (rendered as they are consumed) as MP4; returns
    the number of frames. OpenCV picks the container by extension, so the video is made
    under a ``.mp4`` name beside the atomic temporary file, then moved onto it."""
    count = 0

    def write(tmp: Path) -> None:
        nonlocal count
        video_path = tmp.with_name(tmp.name + ".mp4")
        writer = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*VIDEO_FOURCC),
                                 fps, size)
        try:
            if not writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write {VIDEO_FOURCC} MP4 video here")
            for image in images:
                writer.write(np.ascontiguousarray(image[..., ::-1]))
                count += 1
            writer.release()
            os.replace(video_path, tmp)
        finally:
            writer.release()
            video_path.unlink(missing_ok=True)
    atomic_write(path, write)
    return count


def _output_kind(out: Path, frame, frames, sheet) -> str:
    """"frame", "video" or "sheet", from the extension and the options given."""
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise InputError(out, f"unknown output type {out.suffix or '(none)'!r}: use .png "
                         "(one frame, or a contact sheet with --sheet) or .mp4 (a range)")
    if not out.parent.is_dir():
        raise InputError(out, f"folder {out.parent} does not exist")
    if sheet is not None:
        if suffix != ".png" or frame is not None:
            raise InputError("--sheet", "a contact sheet is a .png of --frames (not --frame)")
        if not (isinstance(sheet, (int, np.integer)) and sheet >= 1):
            raise InputError("--sheet", f"must be a number of frames >= 1, got {sheet!r}")
        return "sheet"
    if suffix == ".mp4":
        if frame is not None:
            raise InputError("--frame", "an .mp4 shows a range: use --frames START:STOP")
        return "video"
    if frames is not None:
        raise InputError("--frames", "a range needs an .mp4 output (or --sheet K for a .png)")
    return "frame"


def run_render(bvh_path, out, frame: int | None = None, frames=None, size=DEFAULT_SIZE,
               markers_c3d=None, sheet: int | None = None, quiet: bool = True, ctx=None
               ) -> Path:
    """Render ``bvh_path`` to ``out`` (see the module docstring); returns ``out``.

    frame : the frame of a .png (default 0); frames : ``"A:B"`` or ``(A, B)`` for an .mp4 or
    a sheet (default all); size : (width, height) or ``"WxH"``; markers_c3d : a C3D file of
    observed markers; sheet : K frames, evenly spaced over the range, in a near-square grid
    ctx : a moderngl context to draw with (default: a new headless one, released after)
    Raises InputError for bad input, before anything is written.
    """
    out = Path(out)
    kind = _output_kind(out, frame, frames, sheet)
    width, height = parse_size(size)
    if kind == "video" and (width % 2 or height % 2):
        raise InputError("--size", f"MP4 video needs an even width and height, got "
                         f"{width}x{height}")
    motion, _, _ = load_bvh_motion(bvh_path)
    points, parents = skeleton_points(motion)
    times = np.arange(motion.num_frames) / motion.fps
    markers = (None if markers_c3d is None else
               markers_at_times(read_c3d(markers_c3d)[0], times))

    if kind == "frame":
        frame = 0 if frame is None else frame
        if not (isinstance(frame, (int, np.integer)) and 0 <= frame < motion.num_frames):
            raise InputError(bvh_path, f"no frame {frame!r}: the motion has "
                             f"{motion.num_frames} frames (0 to {motion.num_frames - 1})")
        chosen = range(frame, frame + 1)
    else:
        chosen = parse_frames(frames, motion.num_frames, bvh_path)
    if kind == "sheet":
        if sheet > len(chosen):
            raise InputError("--sheet", f"{sheet} frames asked for, the range has "
                             f"{len(chosen)}")
        columns = math.ceil(math.sqrt(sheet))
        if columns * width > MAX_SIDE or math.ceil(sheet / columns) * height > MAX_SIDE:
            raise InputError("--sheet", f"a sheet of {sheet} cells of {width}x{height} is "
                             f"larger than {MAX_SIDE} pixels; use a smaller --size")
        indices = np.rint(np.linspace(chosen.start, chosen.stop - 1, sheet)).astype(int)
    else:
        indices, columns = np.asarray(chosen), 1

    def state(i: int) -> FrameState:
        return FrameState(points[i], parents,
                          markers_observed_m=None if markers is None else markers[i],
                          trail_m=points[chosen.start:i + 1, 0],
                          hud=hud_lines(frame=int(i), num_frames=motion.num_frames,
                                        time_s=times[i], fps=motion.fps))

    own_ctx = ctx is None
    ctx = create_context(headless=True) if own_ctx else ctx
    try:
        with Scene(ctx, (width, height), auto_camera(points, markers, width / height)) as scene:
            images = (scene.render(state(i)) for i in indices)
            if kind == "video":
                write_mp4(out, images, motion.fps, (width, height))
            elif kind == "sheet":
                write_png(out, contact_sheet(list(images), columns))
            else:
                write_png(out, next(images))
    finally:
        if own_ctx:
            ctx.release()
    if not quiet:
        print(f"wrote {out}: {len(indices)} frame{'s' * (len(indices) != 1)} of {bvh_path}, "
              f"{width}x{height}")
    return out
