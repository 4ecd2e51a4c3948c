"""`pantomap render`: draw a BVH motion offscreen to a PNG, an MP4 or a contact sheet.

    pantomap render TAKE.bvh --out F.png [--frame N]           one frame (default 0)
    pantomap render TAKE.bvh --out F.mp4 [--frames A:B]        a range (default all), mp4v
    pantomap render TAKE.bvh --out F.png --sheet K [--frames A:B]   K evenly spaced frames

Optional ``--markers M.c3d`` draws a C3D file's markers as observed markers, ``--markerset
SET.toml`` the set's markers on the body as solved markers (and residual lines to the C3D's),
``--constraints C.toml`` a constraint file's key-frame ghosts, trajectory paths and contacts:
all as `runtime.display.clip` describes. ``--size WxH`` is the image size (each cell's, for a
sheet). The camera is fixed for the whole output: it frames the bounding box of everything drawn
over the whole motion and the floor under it, from the side and front
(`runtime.display.clip.CAMERA_YAW_DEG`). Each frame's HUD shows its number and time; the root's
trail from the first output frame is drawn. Frames are rendered headless (EGL) and written
atomically: on any error there is no output file, partial or otherwise."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import cv2
import numpy as np

from runtime.display.clip import load_clip
from solver.errors import InputError
from solver.files import atomic_write, atomic_write_bytes, check_output_path
from viewer.context import create_context
from viewer.hud import hud_lines
from viewer.scene import SKY, Scene

DEFAULT_SIZE = (1280, 720)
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
    check_output_path(out)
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
               markers_c3d=None, sheet: int | None = None, quiet: bool = True, ctx=None,
               markerset=None, constraints=None, up: str | None = None) -> Path:
    """Render ``bvh_path`` to ``out`` (see the module docstring); returns ``out``.

    frame : the frame of a .png (default 0); frames : ``"A:B"`` or ``(A, B)`` for an .mp4 or
    a sheet (default all); size : (width, height) or ``"WxH"``; sheet : K frames, evenly
    spaced over the range, in a near-square grid
    markers_c3d, markerset, constraints, up : what `runtime.display.clip.load_clip` draws over it
    ctx : a moderngl context to draw with (default: a new headless one, released after)
    Raises InputError for bad input, before anything is written.
    """
    out = Path(out)
    kind = _output_kind(out, frame, frames, sheet)
    width, height = parse_size(size)
    if kind == "video" and (width % 2 or height % 2):
        raise InputError("--size", f"MP4 video needs an even width and height, got "
                         f"{width}x{height}")
    clip = load_clip(bvh_path, markers_c3d, markerset, constraints, up)
    num_frames, times = clip.num_frames, clip.times_s()

    if kind == "frame":
        frame = 0 if frame is None else frame
        if not (isinstance(frame, (int, np.integer)) and 0 <= frame < num_frames):
            raise InputError(bvh_path, f"no frame {frame!r}: the motion has "
                             f"{num_frames} frames (0 to {num_frames - 1})")
        chosen = range(frame, frame + 1)
    else:
        chosen = parse_frames(frames, num_frames, bvh_path)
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

    def hud(i: int) -> tuple[str, ...]:
        return hud_lines(frame=int(i), num_frames=num_frames, time_s=times[i], fps=clip.fps)

    own_ctx = ctx is None
    ctx = create_context(headless=True) if own_ctx else ctx
    try:
        with Scene(ctx, (width, height), clip.camera(width / height)) as scene:
            images = (scene.render(clip.state(i, chosen.start, hud(i))) for i in indices)
            if kind == "video":
                write_mp4(out, images, clip.fps, (width, height))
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
