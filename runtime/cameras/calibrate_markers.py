"""``pantomap calibrate markers``: the marker set's offsets measured on the performer.

By default from any motion: the source's frames (its whole length, up to
`MARKER_CALIBRATION_MAX_SECONDS`, or its first ``--seconds``) are solved by the live solver
with the marker set's offsets, and
`solver.motion_calibration.calibrate_offsets_over_motion` fits the offsets jointly with those
frames' poses (`fit_marker_set_over_motion`). ``--rest-pose`` instead takes the source's
first ``--seconds`` (default `MARKER_CALIBRATION_SECONDS`) as the performer standing in the
skeleton's rest pose (`measure_marker_set`; a camera source's
labeller bootstraps from that pose too). The marker set is written again with the measured
offsets: ``pantomap live --markers`` then takes the performer's own marker set. ``live
--calibrate-markers SECONDS [--rest-pose]`` makes the same fit in line, on its source's first
seconds. A still stretch gives the fit over motion little to go on, and a rest pose fixes the
twists that markers leave open: on held-out walks opening with a second of the rest pose,
markers worn 2 cm off, the marker set's offsets give 2.83 cm, the rest-pose fit 1.26 cm, and
the fit over the first two seconds 1.30 cm (12.8 against 5.9 degrees; BENCHMARKS.md, issue
18, session 12). ``--bones`` fits the bones' lengths too, from a generic skeleton.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from capture.defaults import MARKER_CALIBRATION_MAX_SECONDS, MARKER_CALIBRATION_SECONDS
from runtime.types.frames import MarkerFrame
from runtime.types.marker_set import MarkerSet, load_marker_set, marker_set_text
from runtime.formats.bvh import write_bvh
from runtime.skeleton_file import load_skeleton, skeleton_bvh
from solver.conventions import NS_PER_S
from solver.errors import InputError
from solver.files import atomic_write_text, check_output_path
from solver.marker_calibration import MarkerCalibration, calibrate_marker_offsets
from solver.motion_calibration import (ROTATION_SIGMA_RAD, STILL_SPREAD_RAD, MotionCalibration,
                                       calibrate_offsets_over_motion, pose_prior_from_model)
from solver.rotations import geodesic_angle
from solver.skeleton import Skeleton

__all__ = ["split_rest", "measure_marker_set", "fit_marker_set_over_motion", "live_poses",
           "run_calibrate_markers", "check_seconds", "calibration_report",
           "calibration_summary", "fit_offsets_over_motion", "MOTION_ROUNDS"]

#: Rounds of a fit over motion (`fit_offsets_over_motion`): each starts from the live
#: solver's poses with the last round's offsets, which are closer to the performer's than
#: the marker set's, so the poses the fit is held near are too. Measured (BENCHMARKS.md,
#: issue 18, sessions 11 and 12): on virtual markers worn 2-4 cm off, joint error 1.27 cm
#: after 2 rounds and 0.92 cm after 4 (three walks, 0.3 rad); on two held-out subjects
#: 0.81 cm after 4, 0.68 after 8 and 0.66 after 16; on the real takes' leave-one-out 0.77 /
#: 0.82 cm after 4 and 0.78 / 0.81 after 8, at twice the time.
MOTION_ROUNDS = 8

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


def live_poses(model, skeleton: Skeleton, marker_set: MarkerSet, positions_m: np.ndarray,
               progress: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The live solver's pose of every frame of ``positions_m`` (T, M, 3; the model's rate),
    with the marker set's offsets: local rotations (T, J, 3, 3) and root positions (T, 3) on
    ``skeleton``, where a fit over motion starts. ``progress``: a progress bar's label (on
    stderr), or None for none."""
    from tqdm import tqdm

    from solver.horizon import RecedingHorizon

    horizon = RecedingHorizon.for_marker_set(model, skeleton, marker_set)
    rotations, roots = [], []
    for frame in tqdm(positions_m, desc=progress, unit="frame", disable=progress is None,
                      leave=False):
        rot_local, pos_local = horizon.transforms(horizon.step(frame))[:2]
        rotations.append(rot_local)
        roots.append(pos_local[0])
    return np.stack(rotations), np.stack(roots)


def fit_offsets_over_motion(marker_set: MarkerSet, skeleton: Skeleton, model,
                            positions_m: np.ndarray, rounds: int = MOTION_ROUNDS,
                            progress: bool = False,
                            rotation_sigma_rad: float = ROTATION_SIGMA_RAD,
                            pose_prior: bool = False, bones: bool = False
                            ) -> tuple[MarkerSet, MotionCalibration]:
    """The marker set with its offsets fitted over the motion of ``positions_m`` (T, M, 3; the
    model's rate): ``rounds`` times, the live solver's poses with the last round's offsets
    (the marker set's at first) start `calibrate_offsets_over_motion`, whose prior stays
    about the marker set's offsets, holding each joint's turn within ``rotation_sigma_rad``
    of the live solve's (and with ``pose_prior``, under the model's pose density,
    `pose_prior_from_model`); with ``bones`` the bones' lengths are fitted too, about
    ``skeleton``'s, and each round's live solve is on the last round's
    (`MotionCalibration.skeleton`). ``progress`` shows each round's live solve on stderr.
    ValueError from the fit (too few markers)."""
    measured, calibration, solved_on = marker_set, None, skeleton
    prior = pose_prior_from_model(model) if pose_prior else None
    for r in range(rounds):
        label = f"calibration round {r + 1} of {rounds}, live solve" if progress else None
        rotations, roots = live_poses(model, solved_on, measured, positions_m, label)
        calibration = calibrate_offsets_over_motion(
            skeleton, marker_set.joints, marker_set.offsets_m, positions_m, rotations, roots,
            rotation_sigma_rad=rotation_sigma_rad, pose_prior=prior, fit_bones=bones)
        measured = replace(marker_set, offsets_m=calibration.offsets_m)
        solved_on = calibration.skeleton(skeleton)
    return measured, calibration


def fit_marker_set_over_motion(marker_set: MarkerSet, skeleton: Skeleton, model,
                               frames: list[MarkerFrame], source: str, progress: bool = False,
                               bones: bool = False) -> tuple[MarkerSet, MotionCalibration]:
    """`fit_offsets_over_motion` on ``frames`` (at the model's rate); InputError naming
    ``source`` when it cannot be made (no frames, too few markers to tell the poses)."""
    if not frames:
        raise InputError(source, "has no frames")
    positions = np.stack([f.positions_world_m for f in frames])
    try:
        return fit_offsets_over_motion(marker_set, skeleton, model, positions,
                                       progress=progress, bones=bones)
    except ValueError as exc:
        raise InputError(source, f"over its {len(frames)} frames: {exc}") from None


def run_calibrate_markers(source_spec: str, markers: Path, skeleton_path: Path, out: Path,
                          seconds: float | None = None, up: str | None = None,
                          model_path: Path | None = None, rest_pose: bool = False,
                          bones_out: Path | None = None
                          ) -> tuple[MarkerCalibration | MotionCalibration, MarkerSet, Skeleton]:
    """Measure the offsets and write the marker set ``out`` (module docstring): over the
    motion of the source's first ``seconds`` (default its whole length up to
    `MARKER_CALIBRATION_MAX_SECONDS`) with the model ``model_path`` (default the bundled one),
    or with ``rest_pose`` on its first ``seconds`` (default `MARKER_CALIBRATION_SECONDS`) as
    the rest pose. With ``bones_out`` (over motion only) the bones' lengths are fitted too
    and the performer's skeleton is written there (.bvh, laid out like ``skeleton_path``).
    Returns the calibration, the measured marker set and the skeleton (the fitted one with
    ``bones_out``). InputError for bad input, before anything is written."""
    from capture.replay import open_source
    from runtime.live.demo import load_model_or_default
    from runtime.live.session import at_model_rate, rate_step

    if seconds is None:
        seconds = MARKER_CALIBRATION_SECONDS if rest_pose else MARKER_CALIBRATION_MAX_SECONDS
    check_seconds(seconds)
    out = check_output_path(out)
    if bones_out is not None:
        if rest_pose:
            raise InputError("--bones", "fits the bones over motion: give it without "
                                        "--rest-pose")
        if Path(bones_out).suffix.lower() != ".bvh":
            raise InputError(bones_out, "the performer's skeleton is written as .bvh")
        bones_out = check_output_path(bones_out)
    skeleton, template, unit_m = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers, skeleton)
    model = None if rest_pose else load_model_or_default(model_path)
    with open_source(source_spec, marker_set, pace="none", up=up, skeleton=skeleton) as source:
        taken = source if rest_pose else at_model_rate(
            source, rate_step(source.fps, model.fps, source_spec))
        head, _ = split_rest(taken, seconds)
    if rest_pose:
        measured, calibration = measure_marker_set(marker_set, skeleton, head, source_spec,
                                                   seconds)
        how = f"the first {seconds:g} s ({len(head)} frames) of {source_spec} as the rest pose"
    else:
        measured, calibration = fit_marker_set_over_motion(
            marker_set, skeleton, model, head, source_spec, progress=True,
            bones=bones_out is not None)
        how = (f"the motion of {len(head)} frames ({len(calibration.frames)} fitted) of "
               f"{source_spec}")
    if bones_out is not None:
        skeleton = calibration.skeleton(skeleton)
        write_bvh(bones_out, skeleton_bvh(skeleton, template, unit_m))
    atomic_write_text(out, marker_set_text(measured, skeleton, (
        f"{Path(markers).name} with its offsets measured on the performer by pantomap\n"
        f"calibrate markers, from {how}")))
    return calibration, measured, skeleton


def check_seconds(seconds: float, option: str = "--seconds") -> None:
    """A positive, finite number of seconds (InputError naming ``option``)."""
    if not 0 < seconds < float("inf"):
        raise InputError(option, f"must be a positive number of seconds, got {seconds}")


def calibration_report(calibration: MarkerCalibration | MotionCalibration, seconds: float,
                       frames: int) -> dict:
    """The calibration's figures for ``live --stats``."""
    seen = calibration.seen
    report = {"seconds": seconds, "frames": frames, "markers_seen": int(seen.sum()),
              "mean_shift_cm": float(100 * calibration.shift_m[seen].mean()),
              "residual_cm": float(100 * np.nanmean(calibration.residual_m))}
    if isinstance(calibration, MotionCalibration):
        report.update(fitted_frames=len(calibration.frames),
                      marker_sigma_cm=100 * calibration.marker_sigma_m,
                      offset_sigma_cm_mean=float(100 * np.nanmean(calibration.offset_sigma_m)),
                      under_determined=int(calibration.under_determined.sum()),
                      pose_spread_deg=float(np.degrees(calibration.pose_spread_rad)),
                      still=calibration.still)
    return report


def calibration_summary(calibration: MarkerCalibration | MotionCalibration, names,
                        joint_names) -> str:
    """How far the offsets moved and how well the fit follows the markers, with the markers
    that moved most and those not seen; over motion, the measured noise and the offsets the
    markers left to their prior; from the rest pose, a warning when a joint stood more than
    `OFF_REST_DEG` off it."""
    if isinstance(calibration, MotionCalibration):
        return _motion_summary(calibration, names, joint_names)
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


def _motion_summary(calibration: MotionCalibration, names, joint_names) -> str:
    seen = calibration.seen
    shift, sigma = 100 * calibration.shift_m, 100 * calibration.offset_sigma_m
    order = np.argsort(-np.where(seen, shift, -1.0))[:3]
    lines = [f"{int(seen.sum())} of {len(names)} markers seen over {len(calibration.frames)} "
             f"frames; offsets moved {np.mean(shift[seen]):.1f} cm on average (most: " +
             ", ".join(f"{names[i]} {shift[i]:.1f} +- {sigma[i]:.1f} cm" for i in order
                       if seen[i]) + f"); markers' noise {100 * calibration.marker_sigma_m:.2f}"
             f" cm, median residual {100 * np.nanmedian(calibration.residual_m):.2f} cm, "
             f"{calibration.iterations} iterations; poses spread "
             f"{np.degrees(calibration.pose_spread_rad):.1f} degrees"]
    if not seen.all():
        lines.append("not seen, offsets kept: " + ", ".join(
            n for n, s in zip(names, seen) if not s))
    if calibration.still:
        lines.append(f"warning: the performer hardly moved over these frames (the marked joints "
                     f"turned {np.degrees(calibration.pose_spread_rad):.1f} degrees RMS, under "
                     f"{np.degrees(STILL_SPREAD_RAD):.0f}); a fit over motion cannot tell the "
                     "offsets from the poses there and may be worse than the marker set's. "
                     "Calibrate over a stretch of motion (a range-of-motion take, or more "
                     "--seconds), or with --rest-pose if the performer stands in the rest pose.")
    fitted = np.flatnonzero(~np.isnan(calibration.bone_scale_sigma))
    if len(fitted):
        order = fitted[np.argsort(-np.abs(calibration.bone_scale[fitted] - 1.0))][:4]
        lines.append(f"{len(fitted)} bones fitted; most changed: " + ", ".join(
            f"{joint_names[j]} {100 * (calibration.bone_scale[j] - 1):+.0f} +- "
            f"{100 * calibration.bone_scale_sigma[j]:.0f} %" for j in order))
    under = np.flatnonzero(calibration.under_determined)
    if len(under):
        lines.append("warning: the markers left these offsets mostly to their prior (one "
                     "marker on a bone, or a turn no marker sees): " + ", ".join(
                         f"{names[i]} +- {sigma[i]:.1f} cm" for i in under))
    return "\n".join(lines)
