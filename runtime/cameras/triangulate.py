"""`pantomap triangulate`: two videos (or any camera source) -> labelled 3D marker tracks in
a C3D file.

The same path as ``pantomap live --source stereo:...`` (`capture.stereo_pipeline`: blobs,
epipolar matching, triangulation, rest-pose bootstrap and labelling), the labeller following
the body as there: the live solver (the model ``--model``, default the bundled one, on the
performer's skeleton) solves each labelled frame, and its markers are the next frame's
predictions (`runtime.live.body_following`). Written as a C3D in millimetres with Y up stated
(`runtime.formats.c3d.write_c3d`), so a take can be replayed later through ``replay:``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from capture.calibration_file import read_camera_pair
from capture.pair_source import MarkerFrameSource
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.video_pairs import VideoPairSource
from runtime.live.body_following import body_followed_frames
from runtime.formats.c3d import write_c3d
from runtime.live.labelling_report import LabellingTally
from runtime.types.marker_set import load_marker_set
from runtime.types.markers import MarkerTrack
from runtime.skeleton_file import load_skeleton
from solver.errors import InputError


def run_triangulate(videos: list[Path], calibration: Path, markers: Path, skeleton_path: Path,
                    out: Path, quiet: bool = False, model_path: Path | None = None) -> dict:
    """Triangulate and label a recorded pair, following the body of the model
    ``model_path`` (default the bundled one); returns a summary (frames, markers seen)."""
    if len(videos) != 2:
        raise InputError("--videos", f"give exactly two videos, got {len(videos)}")
    for video in videos:
        if not Path(video).is_file():
            raise InputError(video, "no such file")
    _check_out(out)
    skeleton, _, _ = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    from runtime.live.demo import load_model_or_default       # the bundled model's home, lazily

    model = load_model_or_default(model_path)
    pairs = VideoPairSource([str(v) for v in videos])
    try:
        cameras = read_camera_pair(calibration, pairs.size)
    except BaseException:
        pairs.close()
        raise
    pipeline = StereoMarkerPipeline.for_marker_set(*cameras, marker_set, skeleton, pairs.fps)
    return _triangulate(MarkerFrameSource(pairs, pipeline), body_horizon(
        model, skeleton, marker_set, pairs.fps, str(videos[0])), marker_set, out,
        str(videos[0]), quiet)


def run_triangulate_source(source: str, markers: Path, skeleton_path: Path, out: Path,
                           quiet: bool = False, model_path: Path | None = None) -> dict:
    """The same from any camera source (``--source``, `capture.camera_sources`): a raw
    recording (``raw:DIR?calibration=world.toml``), two videos or cameras, or an OAK-D."""
    from capture.camera_sources import open_camera_source

    _check_out(out)
    skeleton, _, _ = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    from runtime.live.demo import load_model_or_default       # the bundled model's home, lazily

    model = load_model_or_default(model_path)
    frames = open_camera_source(source, marker_set, skeleton)
    try:
        body = body_horizon(model, skeleton, marker_set, frames.fps, source)
    except BaseException:
        frames.close()
        raise
    return _triangulate(frames, body, marker_set, out, source, quiet)


def body_horizon(model, skeleton, marker_set, fps: float, source: str):
    """The live solver (`solver.horizon.RecedingHorizon`, default settings) whose markers the
    labeller follows, and every how many source frames it solves one
    (`runtime.live.session.rate_step`: the source runs at the model's rate or an integer multiple of
    it); None, said on stderr, at any other rate: the labeller then follows its own extrapolation
    alone."""
    from runtime.live.session import rate_step
    from solver.horizon import RecedingHorizon

    try:
        step = rate_step(fps, model.fps, source)
    except InputError as exc:
        print(f"triangulate: labelling without the body: {exc}", file=sys.stderr)
        return None
    return RecedingHorizon.for_marker_set(model, skeleton, marker_set), step


def _check_out(out: Path) -> None:
    if not Path(out).parent.is_dir():
        raise InputError(out, f"no such folder {Path(out).parent}")


def triangulated_frames(source, body):
    """The labelled frames of a camera source, following the body where ``body`` (the
    solver and its rate step, `body_horizon`) is not None."""
    return source if body is None else body_followed_frames(source, *body)


def _triangulate(source, body, marker_set, out: Path, what: str, quiet: bool) -> dict:
    """Every frame of a camera source (`capture.pair_source.MarkerFrameSource`), labelled
    following the body (`runtime.live.body_following.body_followed_frames`; ``body``: the solver
    and its rate step, `body_horizon`), into the C3D ``out``; the summary."""
    positions = []
    tally = LabellingTally(marker_set.names)
    with source, threadpool_limits(limits=1):
        for frame in tqdm(triangulated_frames(source, body), desc="triangulating",
                          unit="pair", disable=quiet):
            positions.append(frame.positions_world_m)
            tally.add(source.stats)
    if not positions:
        raise InputError(what, "no frame pairs could be read")
    track = MarkerTrack(marker_set.names, np.stack(positions), source.fps, what)
    write_c3d(out, track, units="mm", up="y")
    seen = float(np.mean(~np.isnan(track.positions_world_m[..., 0])))
    summary = {"frames": len(positions), "fps": source.fps, "markers_seen": seen,
               "labelling": tally.report()}
    counts = getattr(source.pairs, "counts", None)          # two videos' unpaired frames
    if counts is not None:
        summary["unpaired"] = {"cam0": counts.dropped0, "cam1": counts.dropped1}
    if not quiet:
        print(f"triangulate: {len(positions)} frame pairs at {source.fps:g} fps, "
              f"{100 * seen:.1f} % of the {len(marker_set.names)} markers labelled, "
              f"{summary['labelling']['merges']} labels withheld in merged blobs; wrote "
              f"{out} (mm, Y up)")
    return summary
