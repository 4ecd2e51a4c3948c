"""`pantomap live`: marker frames from a source, through the receding horizon, to a pose per
frame, streamed to sinks (`runtime.live.loop` runs the stages; `runtime.sinks` are the outputs).

Everything the user gives (model, skeleton, marker set, source, sink URLs, settings) is read
and checked before the first frame; a bad one is one `InputError` and nothing starts.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from capture.replay import open_source
from runtime.live.body_following import LabelledFrameSolver, MarkerPredictor
from runtime.cameras.calibrate_markers import (calibration_report, calibration_summary,
                                               check_seconds, fit_marker_set_over_motion,
                                               measure_marker_set, split_rest)
from runtime.live.heap import keep_freed_memory
from runtime.live.labelling_report import LabellingTally
from runtime.live.loop import LiveLoop, handle_signals
from runtime.live.marker_residuals import MarkerResiduals
from runtime.types.marker_set import load_marker_set
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import opened_sinks
from runtime.sinks.uncertainty_recorder import UncertaintyRecorder
from runtime.sinks.url import SinkContext, make_sink, parse_sink_url
from runtime.skeleton_file import load_skeleton
from solver.errors import InputError
from solver.files import atomic_write_text, check_output_path
from solver.horizon import AlignedOutput, HorizonSettings, RecedingHorizon
from solver.kinematics import points_world
from solver.model_file import load_model
from solver.pose import PoseFeatures


def pose_frame(horizon: RecedingHorizon, frame, pose: PoseFeatures,
               joint_sigma_m: np.ndarray | None = None) -> PoseFrame:
    """The sinks' view of one emitted pose: local rotations and translations on the output
    skeleton, and where the marker set's markers lie on it."""
    rot_local, pos_local, rot_w, pos_w = horizon.transforms(pose)
    solved = points_world(rot_w, pos_w, horizon.marker_joints, horizon.marker_offsets_m)
    return PoseFrame(frame.index, frame.timestamp_ns, rot_local, pos_local, solved,
                     frame.positions_world_m, rot_world=rot_w, pos_world_m=pos_w,
                     joint_sigma_m=joint_sigma_m)


class FramePoses:
    """Each frame's PoseFrame once, in order, labelled with the frame it depicts
    (`solver.horizon.AlignedOutput`): a recording lines up frame for frame with its input
    whatever the lag. With ``uncertainty`` each carries its joints' posterior scales (the
    window's frame it was given out from)."""

    def __init__(self, horizon: RecedingHorizon, uncertainty: bool = False):
        self.horizon = horizon
        self.uncertainty = uncertainty
        self._aligned = AlignedOutput(horizon)

    def poses(self, frame, pose: PoseFeatures) -> list[PoseFrame]:
        pairs = self._aligned.covered(frame, pose)
        sigma = (self.horizon.joint_sigma_m(self.horizon.emitted_lag)
                 if self.uncertainty and pairs else None)
        return [pose_frame(self.horizon, f, p, sigma) for f, p in pairs]

    def finish(self) -> list[PoseFrame]:
        pairs = self._aligned.finish()            # the window's last frames, oldest first
        return [pose_frame(self.horizon, f, p, self.horizon.joint_sigma_m(len(pairs) - 1 - i)
                           if self.uncertainty else None)
                for i, (f, p) in enumerate(pairs)]


def rate_step(source_fps: float, model_fps: float, source: str) -> int:
    """Every how many source frames the solver takes one: the model's dynamics are learned at
    its own rate, so a source at an integer multiple of it (a 120 Hz C3D for a 30 Hz model) is
    decimated; any other rate is refused."""
    ratio = source_fps / model_fps
    step = int(round(ratio))
    if step < 1 or abs(ratio - step) > 1e-6 * ratio:
        raise InputError(source, f"the source runs at {source_fps:g} fps and the model at "
                                 f"{model_fps:g} fps; the live solver needs the model's rate or "
                                 "an integer multiple of it (resample the recording)")
    return step


def at_model_rate(frames, step: int):
    """The frames the solver takes: every ``step``-th by the source's frame counter
    (`rate_step`)."""
    return frames if step == 1 else (f for f in frames if f.index % step == 0)


def run_live(model_path: Path, skeleton_path: Path, markers_path: Path, source: str,
             pace: str = "none", record: Path | None = None, stats: Path | None = None,
             settings: HorizonSettings = HorizonSettings(), up: str | None = None,
             quiet: bool = False, sinks: Sequence[str] = (), loop: int = 1,
             extra_sinks: Sequence = (), record_raw: Path | None = None,
             calibrate_s: float | None = None, uncertainty: Path | None = None,
             rest_pose: bool = False) -> dict:
    """Run the live loop; returns the statistics (also written to ``stats``).

    sinks : sink URLs (`runtime.sinks.url`); ``record`` adds ``bvh://record``. Poses come
        out at the model's rate (`rate_step`: a faster source is decimated)
    extra_sinks : already-made sink objects (e.g. the viewer), opened and closed like the rest
    uncertainty : a CSV of every output frame's joints' posterior position scale
        (`runtime.sinks.uncertainty_recorder`)
    calibrate_s : the marker offsets are fitted over the motion of the source's first
        seconds (`runtime.cameras.calibrate_markers.fit_marker_set_over_motion`, as ``calibrate
        markers``) before the solver starts (a camera source labels with them too), and those
        frames are then solved like the rest; with ``rest_pose`` the performer stands in the
        skeleton's rest pose for them and that pose is fitted (`measure_marker_set`)
    """
    urls = list(sinks) + ([f"bvh://{record}"] if record is not None else [])
    specs = [parse_sink_url(u) for u in urls]           # every URL checked before anything
    if loop < 1:
        raise InputError("--loop", f"must be at least 1, got {loop}")
    for option, path in (("--stats", stats), ("--uncertainty", uncertainty)):
        if path is not None:
            check_output_path(path, option)
    model = load_model(model_path)
    skeleton, template, unit_m = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers_path, skeleton)
    if calibrate_s is not None:
        check_seconds(calibrate_s, "--calibrate-markers")
    elif rest_pose:
        raise InputError("--rest-pose", "says how to calibrate: give it with "
                                        "--calibrate-markers SECONDS")
    context = SinkContext(bvh_template=template, bvh_unit_m=unit_m)
    outputs = [make_sink(spec, context) for spec in specs] + list(extra_sinks)
    if uncertainty is not None:
        outputs.append(UncertaintyRecorder(uncertainty))
        settings = replace(settings, uncertainty=True)
    with open_source(source, marker_set, pace=pace, up=up, loop=loop, skeleton=skeleton,
                     record_raw=record_raw) as frames:
        step = rate_step(frames.fps, model.fps, source)

        def make_horizon(offsets_m):
            try:
                return RecedingHorizon(model, skeleton, marker_set.joints, offsets_m,
                                       model.fps, settings)
            except ValueError as exc:
                raise InputError(skeleton_path, str(exc)) from None

        horizon = make_horizon(marker_set.offsets_m)     # checked before any frame is read
        if step > 1 and not quiet:
            print(f"live: the source runs at {frames.fps:g} fps, the model at {model.fps:g}: "
                  f"solving every {step}th frame")
        taken = at_model_rate(frames, step)
        predictor = None
        if hasattr(frames, "predictor"):            # a camera source labels by prediction
            predictor = frames.predictor = MarkerPredictor()
        calibration = None
        if calibrate_s is not None:
            head, rest = split_rest(taken, calibrate_s)
            if rest_pose:
                marker_set, measured = measure_marker_set(marker_set, skeleton, head, source,
                                                          calibrate_s)
            else:
                marker_set, measured = fit_marker_set_over_motion(
                    marker_set, skeleton, model, head, source, progress=not quiet)
            calibration = calibration_report(measured, calibrate_s, len(head))
            taken = itertools.chain(head, rest)
            horizon = make_horizon(marker_set.offsets_m)
            if hasattr(frames, "use_marker_set"):     # a camera source's labeller too
                frames.use_marker_set(marker_set, skeleton)
            if not quiet:
                print(f"live: marker offsets measured on the first {calibrate_s:g} s"
                      f"{' (the rest pose)' if rest_pose else ''}: " + calibration_summary(
                          measured, marker_set.names, skeleton.names))
        session = SessionInfo(horizon.layout.skeleton, tuple(marker_set.names), model.fps,
                              settings.lag)
        keep_freed_memory()                  # each frame's arrays reuse the last frame's pages
        with opened_sinks(outputs, session):
            poses = FramePoses(horizon, uncertainty=uncertainty is not None)
            residuals = MarkerResiduals(marker_set.names)
            labelling = LabellingTally(marker_set.names) if predictor is not None else None

            def after_frame(frame, result) -> None:
                solved = horizon.newest_markers_world_m()
                residuals.add(frame.positions_world_m, solved)
                if predictor is not None:
                    predictor.update(solved)
                    labelling.add(frames.stats)

            live = LiveLoop(taken, LabelledFrameSolver(horizon), poses.poses,
                            outputs, drop_late=(pace == "realtime"), on_frame=after_frame,
                            prepare=horizon.prepare, finish=poses.finish,
                            lockstep=predictor is not None)
            # one BLAS thread: the solver's matrices are small, and a second thread only
            # contends with the source's and sinks' threads (BENCHMARKS.md, issue 17: the demo
            # solved 65 of 150 frames at p50 60 ms with OpenBLAS's default, 143 at 5.6 ms so)
            with handle_signals(live), threadpool_limits(limits=1):
                loop_stats = live.run()
    report = loop_stats.report(outputs)
    report["marker_residual"] = residuals.report()
    if labelling is not None:
        report["labelling"] = labelling.report()
    if calibration is not None:
        report["marker_calibration"] = calibration
    if stats is not None:
        atomic_write_text(stats, json.dumps(report, indent=1, allow_nan=True) + "\n")
    if not quiet:
        s = report["solve_ms"]
        r = report["marker_residual"]["overall_cm"]
        print(f"live: {report['frames_out']} of {report['frames_in']} frames "
              f"({report['dropped']} dropped, {report['dropped_late']} late), solve "
              f"p50 {s['p50']:.1f} ms, p99 {s['p99']:.1f} ms; the solved body's markers "
              f"from the observed: p50 {r['p50']:.2f} cm, p90 {r['p90']:.2f} cm")
    return report

