"""What each `pantomap` subcommand runs, given its parsed arguments (`runtime.cli` builds the
parser): the work is imported when the command runs, so one command never pays for another's
imports."""

from __future__ import annotations

import sys

from solver.errors import InputError
from solver.model import TrainingSettings


def training_settings(args) -> TrainingSettings:
    try:
        return TrainingSettings(fps=args.fps, order=args.order, num_controls=args.controls,
                                num_states=args.states, num_components=args.components,
                                ridge=args.ridge, ridge_target=args.ridge_target)
    except ValueError as exc:
        raise InputError("command line", str(exc)) from None


def cmd_train(args) -> int:
    from runtime.offline.training import run_train
    run_train(args.data, args.out, training_settings(args), args.asf, args.quiet)
    return 0


def cmd_crossval(args) -> int:
    from runtime.offline.training import run_crossval
    run_crossval(args.data, training_settings(args), args.orders, args.json, args.plot, args.asf,
                 args.quiet)
    return 0


def cmd_convert(args) -> int:
    from runtime.offline.convert import convert_to_bvh
    convert_to_bvh(args.input, args.out, args.asf)
    return 0


def cmd_solve(args) -> int:
    from runtime.offline.solve import run_solve
    run_solve(args.model, args.skeleton, args.constraints, args.out, args.method, args.log,
              args.quiet, args.spline, args.head, args.uncertainty)
    return 0


def cmd_live(args) -> int:
    from runtime.live.session import run_live
    from solver.horizon import HorizonSettings
    try:
        window = args.window if args.window is not None else max(
            HorizonSettings.window, args.lag + 1)
        iterations = HorizonSettings.iterations if args.iterations is None else args.iterations
        settings = HorizonSettings(window=window, iterations=iterations,
                                   lag=args.lag, predict=args.predict)
    except ValueError as exc:
        raise InputError("command line", str(exc)) from None
    viewer = []
    if args.viewer:
        from viewer.live_viewer import ViewerSink
        viewer.append(ViewerSink())
    run_live(args.model, args.skeleton, args.markers, args.source, args.pace, args.record,
             args.stats, settings, args.up, args.quiet, sinks=args.sink, loop=args.loop,
             extra_sinks=viewer, record_raw=args.record_raw,
             calibrate_s=args.calibrate_markers, uncertainty=args.uncertainty,
             rest_pose=args.rest_pose)
    return 0


def cmd_record(args) -> int:
    from runtime.cameras.record import run_record
    run_record(args.source, args.out, args.seconds, args.quiet)
    return 0


def cmd_repair_bvh(args) -> int:
    from runtime.sinks.bvh_recorder import repair_bvh
    done = repair_bvh(args.file)
    print(f"{args.file}: {done.frames} whole frames kept (the file said {done.declared}), "
          f"{done.dropped_lines} lines dropped")
    return 0


def cmd_repair_c3d(args) -> int:
    from runtime.sinks.c3d_recorder import journal_path, repair_c3d
    frames = repair_c3d(args.file)
    print(f"{args.file}: {frames} whole frames written from {journal_path(args.file).name}")
    return 0


def cmd_render(args) -> int:
    from runtime.display.face_clip import is_point_motion
    if is_point_motion(args.bvh):                  # a point motion (pantomap solve, face)
        from runtime.display.face_render import run_face_render
        from runtime.display.render import parse_size
        run_face_render(args.bvh, args.out, frame=args.frame, frames=args.frames,
                        sheet=args.sheet, size=parse_size(args.size), quiet=args.quiet,
                        up=args.up)
        return 0
    from runtime.display.render import run_render
    from viewer.context import ContextUnavailable
    try:
        run_render(args.bvh, args.out, frame=args.frame, frames=args.frames, size=args.size,
                   markers_c3d=args.markers, sheet=args.sheet, quiet=args.quiet,
                   markerset=args.markerset, constraints=args.constraints, up=args.up)
    except ContextUnavailable as exc:
        print(f"pantomap: error: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_view(args) -> int:
    from runtime.display.view import run_view
    from viewer.context import ContextUnavailable
    try:
        run_view(args.bvh, markers=args.markers, markerset=args.markerset,
                 constraints=args.constraints, size=args.size, up=args.up,
                 paused=args.paused, follow=args.follow)
    except ContextUnavailable as exc:
        print(f"pantomap: error: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_demo(args) -> int:
    from runtime.live.demo import run_demo
    return run_demo(args.out_dir, quiet=args.quiet, train=args.train)


def cmd_calibrate(args) -> int:
    from runtime.cameras.calibrate import board_spec, run_calibrate_board, run_calibrate_cameras
    spec = board_spec(args.squares, args.square_mm, args.marker_mm, args.dictionary)
    if args.calibrate_command == "board":
        run_calibrate_board(args.out, spec, args.dpi)
    else:
        run_calibrate_cameras(args.videos, args.out, spec, floor=args.floor,
                              max_frames=args.max_frames, step=args.every, quiet=args.quiet)
    return 0


def cmd_calibrate_markers(args) -> int:
    from runtime.cameras.calibrate_markers import calibration_summary, run_calibrate_markers
    calibration, measured, skeleton = run_calibrate_markers(
        args.source, args.markers, args.skeleton, args.out, args.seconds, args.up,
        args.model, args.rest_pose, args.bones)
    print(calibration_summary(calibration, measured.names, skeleton.names))
    print(f"wrote {args.out}" + ("" if args.bones is None else f" and {args.bones}"))
    return 0


def cmd_calibrate_l_frame(args) -> int:
    from runtime.cameras.l_frame import run_calibrate_l_frame, run_calibrate_l_frame_of_recording
    if args.recording is not None:
        if args.calibration is not None or args.videos is not None:
            raise InputError("--recording", "takes the videos and the calibration from the "
                                            "recording: give it without --calibration and "
                                            "--videos")
        run_calibrate_l_frame_of_recording(args.recording, args.out, args.frames, args.quiet)
    elif args.calibration is None or args.videos is None:
        raise InputError("--calibration", "give --calibration and --videos, or --recording")
    else:
        run_calibrate_l_frame(args.calibration, args.videos, args.out, args.frames,
                              args.quiet)
    return 0


def cmd_triangulate(args) -> int:
    from runtime.cameras.triangulate import run_triangulate, run_triangulate_source
    if args.source is not None:
        if args.videos is not None or args.calibration is not None:
            raise InputError("--source", "takes the cameras from the source: give it without "
                                         "--videos and --calibration")
        run_triangulate_source(args.source, args.markers, args.skeleton, args.out,
                               quiet=args.quiet, model_path=args.model)
    elif args.videos is None or args.calibration is None:
        raise InputError("--videos", "give --videos and --calibration, or --source")
    else:
        run_triangulate(args.videos, args.calibration, args.markers, args.skeleton, args.out,
                        quiet=args.quiet, model_path=args.model)
    return 0
