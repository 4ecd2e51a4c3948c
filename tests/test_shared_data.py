"""Every file in ../shared/mocap loads with the reader for its format."""

from pathlib import Path

import numpy as np

from runtime.formats.asf_amc import load_asf_amc_motion, read_asf
from runtime.formats.bvh import motion_from_bvh, read_bvh
from runtime.formats.c3d import read_c3d
from runtime.formats.marker_csv import (blender_unit_from_scaling, read_blender_scaling,
                                        read_marker_csv)

#: Documentation, not data.
DOCUMENTS = {"README.md", "LICENSES.md", "manifest.csv"}
#: blenderFace states no frame rate; 30 is the upstream vignette's example.
BLENDERFACE_FPS = 30.0


def load_any(path: Path, mocap_dir: Path) -> int:
    """Load one file; returns how many frames (or rows) it holds."""
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return motion_from_bvh(read_bvh(path)).num_frames
    if suffix == ".amc":
        return load_asf_amc_motion(path).num_frames
    if suffix == ".asf":
        return len(read_asf(path).bones)
    if suffix == ".c3d":
        return read_c3d(path)[0].num_frames
    if path.name == "blenderface_Blender_Scalingdata.csv":
        return len(read_blender_scaling(path))
    if path.name.startswith("blenderface_Subject_"):
        subject = int(path.stem.rsplit("_", 1)[1])
        unit = blender_unit_from_scaling(path.with_name("blenderface_Blender_Scalingdata.csv"),
                                         subject)
        return read_marker_csv(path, fps=BLENDERFACE_FPS, unit_m=unit).num_frames
    if suffix == ".csv":
        return read_marker_csv(path).num_frames
    raise AssertionError(f"no reader for {path.relative_to(mocap_dir)}")


def test_every_shared_file_loads(mocap_dir):
    files = sorted(p for p in mocap_dir.rglob("*") if p.is_file() and p.name not in DOCUMENTS)
    counts = {p.relative_to(mocap_dir).as_posix(): load_any(p, mocap_dir) for p in files}
    assert len(counts) > 350
    assert all(n > 0 for n in counts.values())
    # The manifest's frame counts agree with what was loaded, file by file.
    import csv
    with open(mocap_dir / "manifest.csv", newline="") as handle:
        manifest = {row["file"]: row for row in csv.DictReader(handle)}
    for name, n in counts.items():
        frames = manifest.get(name, {}).get("frames", "")
        if name.endswith((".bvh", ".amc", ".c3d")) and frames:
            assert n == int(frames), name
    np.testing.assert_equal(sorted(set(counts) - set(manifest)), [])
