"""`pantomap train` on point data (paper §6.2, facial motion capture): marker files in, a point
model (`solver.point_layout.PointLayout`) out.

Files
    ``.c3d`` (`runtime.formats.c3d`; ``POINT:UNITS`` honoured, up axis from the file or
    ``up``) and marker CSVs (`runtime.formats.marker_csv`; the AnimFace layout states its unit
    and frame rate; a blenderFace CSV states neither and is refused with that message), or
    folders of them. Every file must hold the same marker labels (any order); the first
    file's order is the model's.
Rigid head motion
    The neutral frame is the first frame of the first file (sorted) in which every marker is
    seen. Every frame of every file is rigidly aligned to it on the stable markers
    (`solver.point_layout.alignment_indices`, `solver.rigid`); the model learns the aligned
    positions (head frame, metres). The per-frame transforms are returned by
    `load_point_clips` and not learned.
Missing samples
    A frame in which any marker is NaN (after resampling to the model rate) drops out of the
    fit: each file is split into the runs of complete frames between them, and runs shorter
    than `runtime.offline.dataset.MIN_SPAN_FRAMES` are dropped, as a body file is split at glitches.
Dynamics
    As for bodies (`solver.model.train_model`), then stabilised to
    `POINT_MAX_SPECTRAL_RADIUS` (`with_max_spectral_radius`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from runtime.offline.dataset import MIN_SPAN_FRAMES, training_digest
from runtime.formats.c3d import read_c3d
from runtime.formats.marker_csv import read_marker_csv
from runtime.types.markers import MarkerTrack
from solver.errors import InputError
from solver.model import (LinearDynamics, StatisticalModel, TrainingSettings,
                          stabilised_transition, train_model)
from solver.point_layout import PointLayout, alignment_indices
from solver.resample import resample_points
from solver.rigid import head_from_world

POINT_SUFFIXES = (".c3d", ".csv")
#: The learned transition of a point model is scaled to at most this spectral radius
#: (`solver.model.stabilised_transition`): a mean-reverting prior. Learned from two AnimFace
#: takes the dynamics have radius ~1.01, and between sparse constraints the MAP motion then
#: drifts along modes the prior finds free. Where 0.9 comes from: it was picked on the
#: leave-one-take-out bench's own test windows (`bench/faces/bench_face.py`, three takes, no
#: separate validation set), so it is a tuned default, not a held-out result; the bench
#: reports it apart (``map-0.9-tuned``). Chosen honestly, per fold, by an inner
#: leave-one-take-out over the training takes, the radius is 0.6 in every fold, driven by
#: screen-position constraints; key frames do best near 0.9, and at 0.6 the prior pulls a
#: face visibly off its key frames (1.4 mm on the test suite's synthetic face), so the
#: default keeps 0.9. The held-out results are in BENCHMARKS.md ("Faces").
POINT_MAX_SPECTRAL_RADIUS = 0.9


@dataclass(frozen=True, eq=False)
class PointClip:
    """One complete run of frames of a point file at the model rate: points_head_m (T, P, 3)
    aligned to the neutral frame, the rigid transforms that put them back
    (head2world_rot (T, 3, 3), head2world_t_m (T, 3)), and its frame range in the file."""

    path: Path
    points_head_m: np.ndarray
    head2world_rot: np.ndarray
    head2world_t_m: np.ndarray
    span: tuple[int, int]


def is_point_data(data: Iterable[str | Path]) -> bool:
    """True when DATA names point files (C3D/CSV) or folders holding them and no motion
    files (BVH/AMC)."""
    found = collect_point_files(data, strict=False)
    return bool(found)


def collect_point_files(data: Iterable[str | Path], strict: bool = True) -> list[Path]:
    """DATA -> point files (sorted per folder). With ``strict``, anything else is an
    InputError; without, an empty list means "not point data"."""
    files: list[Path] = []
    for item in data:
        path = Path(item)
        if path.is_dir():
            inside = sorted(p for p in path.rglob("*") if p.is_file())
            if any(p.suffix.lower() in (".bvh", ".amc") for p in inside):
                if strict:
                    raise InputError(path, "mixes motion files (.bvh/.amc) with point data")
                return []
            files += [p for p in inside if p.suffix.lower() in POINT_SUFFIXES]
        elif path.suffix.lower() in POINT_SUFFIXES:
            files.append(path)
        else:
            if strict:
                raise InputError(path, "not a point file: expected .c3d or .csv (or a folder)")
            return []
    if strict and not files:
        raise InputError(", ".join(str(d) for d in data) or "DATA", "no .c3d or .csv files "
                         "found")
    return files


def read_point_file(path: Path, up: str | None = None) -> MarkerTrack:
    """One point file as a marker track (world frame, metres); InputError otherwise."""
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.suffix.lower() == ".c3d":
        return read_c3d(path, up)[0]
    return read_marker_csv(path)


def _same_labels(track: MarkerTrack, names: tuple[str, ...], path: Path) -> np.ndarray:
    """The permutation taking the track's markers to ``names``; InputError if they differ."""
    missing = [n for n in names if n not in track.labels]
    extra = [n for n in track.labels if n not in names]
    if missing or extra:
        parts = ([f"lacks {', '.join(missing)}"] if missing else []) + \
                ([f"has extra {', '.join(extra)}"] if extra else [])
        raise InputError(path, f"its markers differ from the first file's: {'; '.join(parts)}"
                         " (one model needs one marker set)")
    return np.array([track.labels.index(n) for n in names])


def complete_runs(ok: np.ndarray, min_length: int) -> list[tuple[int, int]]:
    """Runs [a, b) of True in ok (T,) at least min_length long."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_length]


def load_point_clips(files: Sequence[Path], fps: float, up: str | None = None
                     ) -> tuple[PointLayout, list[PointClip]]:
    """Read, resample, align and split the files (module docstring)."""
    tracks = [read_point_file(p, up) for p in files]
    names = tracks[0].labels
    if len(names) < 3:
        raise InputError(files[0], f"{len(names)} markers: a point model needs at least 3")
    positions = []
    for path, track in zip(files, tracks):
        perm = _same_labels(track, names, path)
        positions.append(resample_points(track.positions_world_m[:, perm], track.fps, fps))
    complete = [np.flatnonzero(np.all(np.isfinite(p), axis=(1, 2))) for p in positions]
    first = next((i for i, c in enumerate(complete) if len(c)), None)
    if first is None:
        raise InputError(files[0], "no frame in which every marker is seen (needed for the "
                         "neutral frame)")
    neutral = positions[first][complete[first][0]].copy()
    subset = alignment_indices(names)
    layout = PointLayout(tuple(names), neutral, subset)
    clips = []
    for path, pos in zip(files, positions):
        head, rot, trans = head_from_world(pos, neutral, subset)
        ok = np.all(np.isfinite(head), axis=(1, 2))
        clips += [PointClip(path, head[a:b], rot[a:b], trans[a:b], (a, b))
                  for a, b in complete_runs(ok, MIN_SPAN_FRAMES)]
    if not clips:
        raise InputError(", ".join(str(p) for p in files),
                         f"no run of at least {MIN_SPAN_FRAMES} frames with every marker seen")
    return layout, clips


def with_max_spectral_radius(model: StatisticalModel, max_radius: float | None
                             ) -> StatisticalModel:
    """The model with its transition scaled to spectral radius at most ``max_radius``
    (`solver.model.stabilised_transition`; None: as learned), the rest unchanged, and its
    training record saying which (``max_spectral_radius``)."""
    dyn = model.dynamics
    transition = (dyn.transition if max_radius is None
                  else stabilised_transition(dyn.transition, max_radius))
    return replace(model, dynamics=LinearDynamics(transition, dyn.control_basis,
                                                  dyn.control_singular_values,
                                                  dyn.residual_variance_perp),
                   training={**model.training, "max_spectral_radius": max_radius})


def train_point_model(files: Sequence[Path], settings: TrainingSettings, up: str | None = None,
                      progress=None,
                      max_spectral_radius: float | None = POINT_MAX_SPECTRAL_RADIUS
                      ) -> StatisticalModel:
    """A point model of the files (module docstring), its dynamics scaled to
    ``max_spectral_radius`` (None: as learned; the learned radius is kept in the training
    record as ``learned_spectral_radius``) before its densities are calibrated, so that they
    describe the dynamics the solver runs. InputError for bad data."""
    settings = replace(settings, max_spectral_radius=max_spectral_radius)
    layout, clips = load_point_clips(files, settings.fps, up)
    features = [c.points_head_m.reshape(len(c.points_head_m), -1) for c in clips]
    info = {
        "files": sorted({c.path.name for c in clips}),
        "clips": len(clips),
        "digest_sha256": training_digest(sorted(set(files))),
        "frames": int(sum(len(f) for f in features)),
        "subjects": sorted({c.path.stem for c in clips}),
        "settings": settings.__dict__,
        "rigid_alignment": "Kabsch to the neutral frame on "
                           + ", ".join(layout.names[i] for i in layout.alignment),
    }
    try:
        model = train_model(layout, features, settings,
                            {**info, "max_spectral_radius": max_spectral_radius},
                            progress=progress, clip_subjects=[c.path.stem for c in clips])
    except ValueError as exc:
        raise InputError(", ".join(str(p) for p in files), str(exc)) from None
    return model
