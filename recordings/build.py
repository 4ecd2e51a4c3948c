"""Rebuild the bundled motion-capture subset from the shared CMU/HDM05 data.

    .venv/bin/python recordings/build.py ../shared/mocap

Every CMU-skeleton BVH of ``body/cmu31`` is resampled to 30 Hz and written with 4 decimals
(0.0001 deg, 0.0001 ASF unit = 5.6 µm) on its subject's own skeleton. Subject cmu_05 is held
out of the training subset: its take goes to ``recordings/takes/`` so the demo and the tests
can score the default model on a performer it never saw; each take also gets a marker track
of the six joint-centre markers (``<take>_six.npz``, `runtime.formats.track`), computed by
forward kinematics, which the demo replays through the live loop. Bandai Namco files are never
bundled (non-commercial licence). Then rebuild the default model:

    .venv/bin/pantomap train recordings/mocap --out runtime/data/default_model.npz
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from runtime.formats.bvh import BvhFile, bvh_from_motion, load_bvh_motion, write_bvh
from solver.resample import resample_motion

HERE = Path(__file__).resolve().parent
TRAINING_DIR = HERE / "mocap"
TAKES_DIR = HERE / "takes"
BUNDLE_FPS = 30.0
DECIMALS = 4
HELD_OUT_SUBJECTS = ("cmu_05",)
#: Short names of the terms; LICENSE.md beside this file has them in full.
LICENCES = {"CMU": "CMU Graphics Lab Motion Capture Database terms",
            "HDM05": "CC BY-SA 3.0 Unported"}


def bundle_file(source: Path, out: Path) -> int:
    motion, bvh, unit_m = load_bvh_motion(source)
    resampled = resample_motion(motion, BUNDLE_FPS)
    written = bvh_from_motion(resampled, bvh, unit_m)
    write_bvh(out, BvhFile(written.joints, written.frame_time_s,
                           np.round(written.frames, DECIMALS)))
    return resampled.num_frames


SIX_MARKERS = HERE / "markersets" / "six_joint_centres.toml"


def write_marker_track(take: Path) -> Path:
    """The six joint-centre markers of a take, as a track file beside it."""
    from runtime.formats.track import write_track
    from runtime.types.marker_set import load_marker_set
    from solver.conventions import NS_PER_S
    from solver.kinematics import forward_kinematics, points_world

    motion, _, _ = load_bvh_motion(take)
    marker_set = load_marker_set(SIX_MARKERS, motion.skeleton)
    rot_w, pos_w = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                      motion.pos_local_m)
    markers = points_world(rot_w, pos_w, marker_set.joints, marker_set.offsets_m)
    stamps = (np.arange(len(markers)) * NS_PER_S / motion.fps).round().astype(np.int64)
    out = take.with_name(take.stem + "_six.npz")
    write_track(out, list(marker_set.names), stamps, markers, motion.fps)
    return out


def main(shared_mocap: Path) -> None:
    manifest = {row["file"]: row for row in csv.DictReader(open(shared_mocap / "manifest.csv"))}
    rows = []
    for source in sorted((shared_mocap / "body" / "cmu31").rglob("*.bvh")):
        rel = source.relative_to(shared_mocap).as_posix()
        info = manifest[rel]
        subject = "_".join(source.stem.split("_")[:2])
        folder = TAKES_DIR if subject in HELD_OUT_SUBJECTS else TRAINING_DIR / info["behaviour"]
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / source.name
        frames = bundle_file(source, out)
        if folder == TAKES_DIR:
            write_marker_track(out)
        rows.append({"file": out.relative_to(HERE).as_posix(), "subject": subject,
                     "behaviour": info["behaviour"], "description": info["description"],
                     "frames": frames, "fps": BUNDLE_FPS, "dataset": info["dataset"],
                     "licence": LICENCES[info["dataset"]], "source": info["source_repo"] + ":"
                     + info["source_path"],
                     "derivation": "ASF/AMC -> BVH (true ASF geometry), resampled "
                     f"120 -> {BUNDLE_FPS:g} Hz, {DECIMALS} decimals"})
    with open(HERE / "MANIFEST.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {len(rows)} files")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parent.parent / "shared" / "mocap")
