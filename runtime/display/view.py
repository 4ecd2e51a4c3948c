"""`pantomap view`: play a BVH motion in a window, looping, with what `runtime.display.clip` draws
over it; or a point motion (a face) as its points and triangulated mesh
(`runtime.display.face_clip`).

    pantomap view TAKE.bvh [--markers M.c3d] [--markerset SET.toml] [--constraints C.toml]
                           [--size WxH] [--up y|z] [--paused] [--follow]
    pantomap view FACE.c3d [--size WxH] [--up y|z] [--paused]      (or a marker CSV)

The inputs are read and checked first (an `InputError` for any bad one), then the window
opens; without a display that is one `viewer.context.ContextUnavailable` suggesting
``pantomap render``. The keys and mouse are `viewer.controls` (printed when the window opens).
The HUD shows the frame, its time, the window's drawing rate and "paused" when paused; the
root's trail is drawn from frame 0.
"""

from __future__ import annotations

import time
from pathlib import Path

from runtime.display.clip import BodyClip, load_clip
from runtime.display.face_clip import FaceClip, is_point_motion, load_face_clip
from runtime.display.render import DEFAULT_SIZE, parse_size
from solver.errors import InputError
from viewer.app import run_window
from viewer.context import open_window
from viewer.controls import KEY_HELP, Controls, Playback
from viewer.hud import hud_lines
from viewer.scene import Scene


def load_view_clip(path, markers=None, markerset=None, constraints=None,
                   up: str | None = None) -> BodyClip | FaceClip:
    """What ``path`` shows: a `FaceClip` for a point motion (by file type,
    `runtime.display.face_clip.is_point_motion`), else a `runtime.display.clip.BodyClip` with what
    is drawn over it. InputError for bad input, including overlays given with a point motion."""
    if not is_point_motion(path):
        return load_clip(path, markers, markerset, constraints, up)
    given = [flag for flag, value in (("--markers", markers), ("--markerset", markerset),
                                      ("--constraints", constraints)) if value is not None]
    if given:
        raise InputError(given[0], f"draws over a body motion (BVH); {Path(path).name} is a "
                         "point motion, shown alone")
    return load_face_clip(path, up)


def run_view(bvh_path, markers=None, markerset=None, constraints=None, size=DEFAULT_SIZE,
             up: str | None = None, paused: bool = False, follow: bool = False,
             max_frames: int | None = None, quiet: bool = False) -> dict:
    """Open a window playing ``bvh_path`` (a BVH, or a point motion: `load_view_clip`) until
    the user quits (or ``max_frames`` frames are drawn, for tests); returns
    ``{"frames_drawn", "display_fps", "last_frame"}``.

    markers : a C3D of observed markers; markerset : a marker set TOML (solved markers);
    constraints : a constraint file (ghosts, paths, contacts); up : the C3D's up axis if it
    does not say; size : the window's (width, height) or ``"WxH"``; paused, follow : the
    initial playback and camera modes.
    Raises InputError for bad input, ContextUnavailable when no window can open.
    """
    width, height = parse_size(size)
    clip = load_view_clip(bvh_path, markers, markerset, constraints, up)
    window = open_window((width, height), f"pantomap view {Path(bvh_path).name}")
    try:
        if not quiet:
            print(KEY_HELP, flush=True)
        fb_width, fb_height = window.framebuffer_size()
        with Scene(window.ctx, (fb_width, fb_height),
                   clip.camera(fb_width / max(fb_height, 1)),
                   grid=not isinstance(clip, FaceClip)) as scene:
            controls = Controls(camera=scene.camera, follow=follow, paused=paused)
            window.bind(controls)
            playback = Playback(clip.num_frames, clip.fps)
            shown = {"frame": None, "clock": time.perf_counter()}

            def source(controls: Controls, display_fps: float):
                now = time.perf_counter()
                i = playback.advance(now - shown["clock"], controls)
                shown["clock"] = now
                if i == shown["frame"] and not controls.changed:
                    return None
                shown["frame"] = i
                hud = hud_lines(frame=i, num_frames=clip.num_frames, time_s=i / clip.fps,
                                fps=display_fps or None)
                return clip.state(i, 0, hud + (("paused",) if controls.paused else ()))

            stats = run_window(window, scene, controls, source, max_frames=max_frames)
    finally:
        window.close()
    return {"frames_drawn": stats.frames_drawn, "display_fps": stats.display_fps,
            "last_frame": shown["frame"]}
