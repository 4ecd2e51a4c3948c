"""`pantomap triangulate`: two videos (or any camera source) -> labelled 3D marker tracks in
a C3D file.

The same path as ``pantomap live --source stereo:...`` (`capture.stereo_pipeline`: blobs,
epipolar matching, triangulation, rest-pose bootstrap and labelling), written as a C3D in
millimetres with Y up stated (`runtime.formats.c3d.write_c3d`), so a take can be replayed
later through ``replay:``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from capture.calibration_file import read_camera_pair
from capture.pair_source import MarkerFrameSource
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.video_pairs import VideoPairSource
from runtime.formats.c3d import write_c3d
from runtime.marker_set import load_marker_set
from runtime.markers import MarkerTrack
from runtime.skeleton_file import load_skeleton
from solver.errors import InputError


def run_triangulate(videos: list[Path], calibration: Path, markers: Path, skeleton_path: Path,
                    out: Path, quiet: bool = False) -> dict:
    """Triangulate and label a recorded pair; returns a summary (frames, markers seen)."""
    if len(videos) != 2:
        raise InputError("--videos", f"give exactly two videos, got {len(videos)}")
    for video in videos:
        if not Path(video).is_file():
            raise InputError(video, "no such file")
    _check_out(out)
    skeleton, _, _ = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    pairs = VideoPairSource([str(v) for v in videos])
    try:
        cameras = read_camera_pair(calibration, pairs.size)
    except BaseException:
        pairs.close()
        raise
    pipeline = StereoMarkerPipeline.for_marker_set(*cameras, marker_set, skeleton, pairs.fps)
    return _triangulate(MarkerFrameSource(pairs, pipeline), marker_set, out, str(videos[0]),
                        quiet)


def run_triangulate_source(source: str, markers: Path, skeleton_path: Path, out: Path,
                           quiet: bool = False) -> dict:
    """The same from any camera source (``--source``, `capture.camera_sources`): a raw
    recording (``raw:DIR?calibration=world.toml``), two videos or cameras, or an OAK-D."""
    from capture.camera_sources import open_camera_source

    _check_out(out)
    skeleton, _, _ = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    return _triangulate(open_camera_source(source, marker_set, skeleton), marker_set, out,
                        source, quiet)


def _check_out(out: Path) -> None:
    if not Path(out).parent.is_dir():
        raise InputError(out, f"no such folder {Path(out).parent}")


def _triangulate(source, marker_set, out: Path, what: str, quiet: bool) -> dict:
    """Every frame of a camera source (`capture.pair_source.MarkerFrameSource`) into the C3D
    ``out``; the summary."""
    positions = []
    with source:
        for frame in tqdm(source, desc="triangulating", unit="pair", disable=quiet):
            positions.append(frame.positions_world_m)
    if not positions:
        raise InputError(what, "no frame pairs could be read")
    track = MarkerTrack(marker_set.names, np.stack(positions), source.fps, what)
    write_c3d(out, track, units="mm", up="y")
    seen = float(np.mean(~np.isnan(track.positions_world_m[..., 0])))
    summary = {"frames": len(positions), "fps": source.fps, "markers_seen": seen}
    counts = getattr(source.pairs, "counts", None)          # two videos' unpaired frames
    if counts is not None:
        summary["unpaired"] = {"cam0": counts.dropped0, "cam1": counts.dropped1}
    if not quiet:
        print(f"triangulate: {len(positions)} frame pairs at {source.fps:g} fps, "
              f"{100 * seen:.1f} % of the {len(marker_set.names)} markers labelled; wrote "
              f"{out} (mm, Y up)")
    return summary
