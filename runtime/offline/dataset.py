"""Training data: which files a DATA argument names, which subject each clip belongs to, and
loading them as motions at the model frame rate.

File rules
    DATA may name ``.bvh`` files, ``.amc`` files (skeleton from ``--asf`` or the subject's
    ``.asf`` beside it) or folders, searched recursively for both. In a folder, an ``.amc``
    whose ``.bvh`` twin (same stem) is also there is skipped: the BVH is the same motion.
Subject rule
    A clip's subject is the stem of its ASF skeleton file when it is loaded from AMC; otherwise
    the first two ``_``-separated fields of the file stem: ``cmu_131_09.bvh`` -> ``cmu_131``,
    ``hdm05_bd_walk_001.bvh`` -> ``hdm05_bd`` (the shared data's naming, one ASF per subject).
    A stem without ``_`` is its own subject.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.formats.asf_amc import find_asf_for_amc, load_asf_amc_motion
from runtime.formats.bvh import load_bvh_motion
from solver.errors import InputError
from solver.pose import continuous_spans
from solver.resample import resample_motion
from solver.skeleton import Motion

MOTION_SUFFIXES = (".bvh", ".amc")
#: Continuous spans shorter than this (in frames at the model rate) between rotation glitches
#: are dropped: too short to teach the dynamics anything.
MIN_SPAN_FRAMES = 10


@dataclass(frozen=True, eq=False)
class Clip:
    """One training clip: where it came from, whose motion it is, and the motion itself.

    ``span`` is the clip's frame range in the file (at the model rate): a file with rotation
    glitches is split into the continuous spans between them (`solver.pose.continuous_spans`),
    and spans shorter than `MIN_SPAN_FRAMES` are dropped.
    """

    path: Path
    subject: str
    motion: Motion
    span: tuple[int, int]


def collect_motion_files(data: Iterable[str | Path]) -> list[Path]:
    """Expand DATA arguments into motion files (see the module docstring), sorted per folder."""
    files: list[Path] = []
    for item in data:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.suffix.lower() in MOTION_SUFFIXES)
            bvh_stems = {(p.parent, p.stem) for p in found if p.suffix.lower() == ".bvh"}
            files += [p for p in found
                      if p.suffix.lower() == ".bvh" or (p.parent, p.stem) not in bvh_stems]
        elif path.is_file():
            if path.suffix.lower() not in MOTION_SUFFIXES:
                raise InputError(path, "not a motion file: expected .bvh or .amc (or a folder)")
            files.append(path)
        else:
            raise InputError(path, "no such file or folder")
    if not files:
        raise InputError(", ".join(str(d) for d in data) or "DATA", "no .bvh or .amc files found")
    return files


def subject_of(path: Path, asf_path: Path | None = None) -> str:
    if asf_path is not None:
        return asf_path.stem
    fields = path.stem.split("_")
    return "_".join(fields[:2]) if len(fields) >= 2 else path.stem


def load_clips_of_file(path: Path, fps: float, asf: Path | None = None) -> list[Clip]:
    """One motion file resampled to ``fps``, with its subject, as continuous clips."""
    if path.suffix.lower() == ".amc":
        asf_used = asf if asf is not None else find_asf_for_amc(path)
        motion = load_asf_amc_motion(path, asf_used)
        subject = subject_of(path, asf_used)
    else:
        motion, _, _ = load_bvh_motion(path)
        subject = subject_of(path)
    motion = resample_motion(motion, fps)
    return [Clip(path, subject, motion.frames(a, b), (a, b))
            for a, b in continuous_spans(motion) if b - a >= MIN_SPAN_FRAMES]


def check_same_joint_tree(clips: Sequence[Clip]) -> None:
    first = clips[0].motion.skeleton
    for clip in clips[1:]:
        skel = clip.motion.skeleton
        if skel.names != first.names or not np.array_equal(skel.parents, first.parents):
            raise InputError(clip.path, f"its skeleton ({skel.num_joints} joints) differs from "
                             f"{clips[0].path.name}'s ({first.num_joints} joints): one model "
                             "needs one joint tree")


def training_digest(files: Sequence[Path]) -> str:
    """SHA-256 over the files' names and bytes, in order: identifies a training set."""
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.name.encode())
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def mean_skeleton(clips: Sequence[Clip]):
    """The joint tree with each offset averaged over the clips' subjects (the model's
    default skeleton)."""
    skel = clips[0].motion.skeleton
    offsets = np.mean([c.motion.skeleton.offsets_m for c in clips], axis=0)
    ends = np.mean([c.motion.skeleton.end_sites_m for c in clips], axis=0)
    return type(skel)(skel.names, skel.parents, offsets, ends)
