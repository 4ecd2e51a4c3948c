"""``pantomap calibrate markers``: the marker set's offsets measured on the performer.

The performer stands in the skeleton's rest pose for the first ``--seconds`` of a source (a
replayed track, or the cameras, whose labeller bootstraps from the same rest pose). The
labelled markers of those frames go to `solver.marker_calibration.calibrate_marker_offsets`,
and the marker set is written again with the measured offsets: ``pantomap live --markers`` then
takes the performer's own marker set.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from capture.defaults import MARKER_CALIBRATION_SECONDS
from runtime.frames import MarkerFrame
from runtime.marker_set import MarkerSet, load_marker_set, marker_set_text
from runtime.skeleton_file import load_skeleton
from solver.conventions import NS_PER_S
from solver.errors import InputError
from solver.files import atomic_write_text, check_output_path
from solver.marker_calibration import MarkerCalibration, calibrate_marker_offsets
from solver.rotations import geodesic_angle
from solver.skeleton import Skeleton

__all__ = ["split_rest", "measure_marker_set", "run_calibrate_markers", "check_seconds",
           "calibration_report", "calibration_summary"]

#: A joint this far from the rest pose in the fitted standing pose is reported.
OFF_REST_DEG = 15.0


def split_rest(frames: Iterable[MarkerFrame], seconds: float
               ) -> tuple[list[MarkerFrame], Iterator[MarkerFrame]]:
    """The frames within ``seconds`` of the first, and an iterator over the rest (the first
    frame after them included); reads no further than that one frame."""
    it, head = iter(frames), []
    for frame in it:
        if head and frame.timestamp_ns - head[0].timestamp_ns >= seconds * NS_PER_S:
            return head, itertools.chain([frame], it)
        head.append(frame)
    return head, iter(())


def measure_marker_set(marker_set: MarkerSet, skeleton: Skeleton, head: list[MarkerFrame],
                       source: str, seconds: float) -> tuple[MarkerSet, MarkerCalibration]:
    """The marker set with its offsets measured on the rest-pose frames ``head``;
    InputError naming ``source`` when they cannot be (no frames, too few markers)."""
    if not head:
        raise InputError(source, "has no frames")
    positions = np.stack([f.positions_world_m for f in head])
    try:
        calibration = calibrate_marker_offsets(skeleton, marker_set.joints,
                                               marker_set.offsets_m, positions)
    except ValueError as exc:
        raise InputError(source, f"in its first {seconds:g} s: {exc}") from None
    return replace(marker_set, offsets_m=calibration.offsets_m), calibration


def run_calibrate_markers(source_spec: str, markers: Path, skeleton_path: Path, out: Path,
                          seconds: float = MARKER_CALIBRATION_SECONDS, up: str | None = None
                          ) -> tuple[MarkerCalibration, MarkerSet, Skeleton]:
    """Measure the offsets and write the marker set ``out`` (module docstring); returns the
    calibration, the measured marker set and the skeleton. InputError for bad input, before
    anything is written."""
    from capture.replay import open_source

    check_seconds(seconds)
    out = check_output_path(out)
    skeleton = load_skeleton(skeleton_path)[0]
    marker_set = load_marker_set(markers, skeleton)
    with open_source(source_spec, marker_set, pace="none", up=up, skeleton=skeleton) as source:
        head, _ = split_rest(source, seconds)
    measured, calibration = measure_marker_set(marker_set, skeleton, head, source_spec,
                                               seconds)
    atomic_write_text(out, marker_set_text(measured, skeleton, (
        f"{Path(markers).name} with its offsets measured on the performer by pantomap\n"
        f"calibrate markers, from the first {seconds:g} s ({len(head)} frames) of "
        f"{source_spec}")))
    return calibration, measured, skeleton


def check_seconds(seconds: float, option: str = "--seconds") -> None:
    if not seconds > 0:
        raise InputError(option, f"must be positive, got {seconds}")


def calibration_report(calibration: MarkerCalibration, seconds: float, frames: int) -> dict:
    """The calibration's figures for ``live --stats``."""
    seen = calibration.seen
    return {"seconds": seconds, "frames": frames, "markers_seen": int(seen.sum()),
            "mean_shift_cm": float(100 * calibration.shift_m[seen].mean()),
            "residual_cm": float(100 * np.nanmean(calibration.residual_m))}


def calibration_summary(calibration: MarkerCalibration, names, joint_names) -> str:
    """How far the offsets moved and how well the standing pose fits, with the markers that
    moved most and those not seen; a warning when a joint stood more than `OFF_REST_DEG` off
    the rest pose."""
    seen = calibration.seen
    shift, residual = 100 * calibration.shift_m, 100 * calibration.residual_m
    order = np.argsort(-np.where(seen, shift, -1.0))[:3]
    lines = [f"{int(seen.sum())} of {len(names)} markers seen; offsets moved "
             f"{np.mean(shift[seen]):.1f} cm on average (most: " + ", ".join(
                 f"{names[i]} {shift[i]:.1f} cm" for i in order if seen[i]) + "); fit "
             f"residual {np.nanmean(residual):.2f} cm, {calibration.iterations} iterations"]
    if not seen.all():
        lines.append("not seen, offsets kept: " + ", ".join(
            n for n, s in zip(names, seen) if not s))
    turned = np.degrees(geodesic_angle(calibration.rot_local[1:], np.eye(3)))
    worst = int(np.argmax(turned))
    if turned[worst] > OFF_REST_DEG:
        lines.append(f"warning: {joint_names[worst + 1]} stood {turned[worst]:.0f} degrees off "
                     "the skeleton's rest pose; the offsets near it may have taken some of "
                     "that. Stand in the rest pose (as the skeleton's zero pose) and "
                     "calibrate again.")
    return "\n".join(lines)
