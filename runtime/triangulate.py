"""`pantomap triangulate`: two videos -> labelled 3D marker tracks in a C3D file.

The same path as ``pantomap live --source stereo:...`` (`capture.stereo_pipeline`: blobs,
epipolar matching, triangulation, rest-pose bootstrap and labelling), written as a C3D in
millimetres with Y up stated (`runtime.formats.c3d.write_c3d`), so a take can be replayed
later through ``replay:``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from capture.calibration_file import read_calibration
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
    if not Path(out).parent.is_dir():
        raise InputError(out, f"no such folder {Path(out).parent}")
    cameras = read_calibration(calibration).cameras
    if len(cameras) != 2:
        raise InputError(calibration, f"needs a calibration of two cameras, this one has "
                                      f"{len(cameras)}")
    skeleton, _, _ = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    positions = []
    pairs = VideoPairSource([str(v) for v in videos])
    pipeline = StereoMarkerPipeline.for_marker_set(*cameras, marker_set, skeleton, pairs.fps)
    with MarkerFrameSource(pairs, pipeline) as source:
        for frame in tqdm(source, desc="triangulating", unit="pair", disable=quiet):
            positions.append(frame.positions_world_m)
        fps, unpaired = source.fps, pairs.counts
    if not positions:
        raise InputError(videos[0], "no frame pairs could be read from the videos")
    track = MarkerTrack(marker_set.names, np.stack(positions), fps, str(videos[0]))
    write_c3d(out, track, units="mm", up="y")
    seen = float(np.mean(~np.isnan(track.positions_world_m[..., 0])))
    summary = {"frames": len(positions), "fps": fps, "markers_seen": seen,
               "unpaired": {"cam0": unpaired.dropped0, "cam1": unpaired.dropped1}}
    if not quiet:
        print(f"triangulate: {len(positions)} frame pairs at {fps:g} fps, {100 * seen:.1f} % of "
              f"the {len(marker_set.names)} markers labelled; wrote {out} (mm, Y up)")
    return summary
