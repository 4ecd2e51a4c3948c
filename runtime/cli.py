"""The `pantomap` command line. Each subcommand validates its arguments here, once, and hands
typed settings to the module that does the work (`runtime.commands` runs each subcommand,
`runtime.cli_arguments` holds the argument types). Bad input ends in one line on stderr and
exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from capture.defaults import (BOARD_DICTIONARY, BOARD_DPI, BOARD_MARKER_MM, BOARD_SCAN_FRAMES,
                              BOARD_SQUARE_MM, BOARD_SQUARES_FLAG, L_FRAME_FRAMES,
                              MARKER_CALIBRATION_MAX_SECONDS, MARKER_CALIBRATION_SECONDS)
from runtime.cli_arguments import (EXIT_BAD_INPUT, OneLineParser, count, orders, output_file,
                                   positive_count)
from runtime.commands import (cmd_calibrate, cmd_calibrate_l_frame, cmd_calibrate_markers,
                              cmd_convert, cmd_crossval, cmd_demo, cmd_live, cmd_record,
                              cmd_render, cmd_repair_bvh, cmd_repair_c3d, cmd_solve, cmd_train,
                              cmd_triangulate, cmd_view)
from solver.errors import InputError
from solver.model import (DEFAULT_COMPONENTS, DEFAULT_ORDER, DEFAULT_RIDGE, RIDGE_TARGETS,
                          TrainingSettings)


def _add_training_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", nargs="+", help="BVH or AMC files, or folders of them; or point "
                   "data (C3D, AnimFace CSV) for a point model such as a face")
    p.add_argument("--asf", type=Path, help="ASF skeleton for AMC files (default: the "
                   "subject's .asf beside each AMC)")
    p.add_argument("--fps", type=float, default=TrainingSettings.fps,
                   help=f"model frame rate (default {TrainingSettings.fps:g})")
    p.add_argument("--order", type=count, default=DEFAULT_ORDER,
                   help=f"dynamic order m (default {DEFAULT_ORDER})")
    p.add_argument("--controls", type=count, default=None,
                   help="control dimensions du (default: by singular-value energy)")
    p.add_argument("--states", type=count, default=None,
                   help="PCA dimensions dx (default: by retained variance)")
    p.add_argument("--components", type=count, default=DEFAULT_COMPONENTS,
                   help=f"Gaussian-mixture components K (default {DEFAULT_COMPONENTS})")
    p.add_argument("--ridge", type=float, default=None,
                   help="pull of the dynamics fit towards its target, worth this many "
                   "frames of data (0: plain least squares; default: chosen by leave-subject-"
                   f"out cross-validation, or {DEFAULT_RIDGE:g} with one subject)")
    p.add_argument("--ridge-target", choices=RIDGE_TARGETS, default=RIDGE_TARGETS[0],
                   help="what --ridge pulls the dynamics towards: motion that keeps its "
                   "velocity (default) or a random walk (in-betweens tend to linear "
                   "interpolation)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_board_options(q) -> None:
    """The board `calibrate board` prints and `calibrate cameras` looks for."""
    q.add_argument("--squares", default=BOARD_SQUARES_FLAG, metavar="COLSxROWS",
                   help=f"squares of the ChArUco board (default {BOARD_SQUARES_FLAG})")
    q.add_argument("--square-mm", type=float, default=BOARD_SQUARE_MM,
                   help=f"side of a square as printed, mm (default {BOARD_SQUARE_MM:g})")
    q.add_argument("--marker-mm", type=float, default=BOARD_MARKER_MM,
                   help=f"side of an ArUco marker as printed, mm (default {BOARD_MARKER_MM:g})")
    q.add_argument("--dictionary", default=BOARD_DICTIONARY,
                   help=f"OpenCV ArUco dictionary (default {BOARD_DICTIONARY})")


def _add_clip_options(p) -> None:
    """What `render` and `view` draw besides the motion (`runtime.display.clip.load_clip`)."""
    p.add_argument("--markers", type=Path, metavar="C3D", help="C3D file whose markers are "
                   "drawn as observed markers, paired with the frames by time")
    p.add_argument("--markerset", type=Path, metavar="SET.toml", help="marker set whose "
                   "markers, carried by the motion, are drawn as solved markers (with --markers: "
                   "residual lines, matched by label)")
    p.add_argument("--constraints", type=Path, metavar="C.toml", help="constraint file whose "
                   "key frames (ghosts), trajectories and contacts are drawn")
    p.add_argument("--up", choices=("y", "z"), help="up axis of a C3D that does not say")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="pantomap", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="learn a statistical dynamic model from motion capture")
    _add_training_options(p)
    p.add_argument("--out", type=output_file, required=True, help="model file to write (.npz)")
    p.set_defaults(run=cmd_train)

    p = sub.add_parser("crossval", help="leave-one-subject-out reconstruction error by "
                       "order and control dimension (paper Fig. 2)")
    _add_training_options(p)
    p.add_argument("--json", type=output_file, required=True, help="results to write (.json)")
    p.add_argument("--plot", type=output_file, help="plot to write (.png)")
    p.add_argument("--orders", type=orders, default=[1, 2, 3, 4, 5],
                   help="orders to evaluate, e.g. 1-5 or 1,3 (default 1-5)")
    p.set_defaults(run=cmd_crossval)

    p = sub.add_parser("convert", help="convert ASF/AMC motion to BVH")
    p.add_argument("input", type=Path, help="AMC file")
    p.add_argument("--asf", type=Path, help="ASF skeleton (default: the subject's .asf "
                   "beside the AMC)")
    p.add_argument("--out", type=output_file, required=True, help="BVH file to write")
    p.set_defaults(run=cmd_convert)

    p = sub.add_parser("solve", help="synthesise motion offline from a constraint file")
    p.add_argument("--model", type=Path, required=True, help="model file (.npz)")
    p.add_argument("--skeleton", type=Path,
                   help="the output skeleton (.bvh or .asf) of a body model; the output BVH "
                   "uses its layout (a point model needs none)")
    p.add_argument("--constraints", type=Path, required=True, help="constraint file (.toml)")
    p.add_argument("--out", type=output_file, required=True, help="BVH file to write (C3D of every "
                   "point, mm, for a point model)")
    p.add_argument("--method", choices=("map", "interp", "ik", "pca-ik", "per-frame"),
                   default="map", help="map (default), or one of the paper's baselines "
                   "(per-frame: least squares in the PCA subspace, point models only)")
    p.add_argument("--log", type=output_file, help="objective per iteration (.json)")
    p.add_argument("--uncertainty", type=output_file, metavar="FILE.csv",
                   help="each frame's joints' posterior position scale: CSV "
                   "frame,joint,sigma_m (frames numbered as in the BVH, from 0)")
    p.add_argument("--head", type=Path, metavar="POINTS.c3d|.csv", help="point models: put "
                   "back the rigid head motion of this file (its frame i on solved frame i)")
    p.add_argument("--spline", type=positive_count, default=None, metavar="FRAMES",
                   help="represent the unknowns as a cubic B-spline with a knot every FRAMES "
                   "frames (default: one set of unknowns per frame)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=cmd_solve)

    p = sub.add_parser("live", help="markers in, a full-body pose out every frame "
                       "(receding horizon)")
    p.add_argument("--model", type=Path, required=True, help="model file (.npz)")
    p.add_argument("--skeleton", type=Path, required=True, help="the performer's skeleton "
                   "(.bvh or .asf)")
    p.add_argument("--markers", type=Path, required=True, help="marker set (.toml)")
    p.add_argument("--source", required=True, help="replay:FILE.c3d|FILE.npz, "
                   "stereo:cam0.mp4,cam1.mp4?calibration=FILE.toml (or stereo:0,1?... for USB "
                   "cameras), depthai:[DEVICE_ID][?calibration=WORLD.toml] (an OAK-D), or "
                   "raw:DIR[?calibration=WORLD.toml] (a raw recording replayed)")
    p.add_argument("--record-raw", type=Path, metavar="DIR", help="keep the raw camera streams "
                   "and timestamps of a DepthAI take in DIR (new or empty), lossless")
    p.add_argument("--pace", choices=("none", "realtime"), default="none",
                   help="replay as fast as possible (default, deterministic) or in real time")
    p.add_argument("--up", choices=("y", "z"), help="up axis of a C3D that does not say")
    p.add_argument("--record", type=output_file,
                   help="BVH of the emitted poses, one per input frame "
                   "(the same as --sink bvh://FILE)")
    p.add_argument("--viewer", action="store_true", help="show the live character in a window "
                   "(a separate process; without a display it warns and the loop goes on)")
    p.add_argument("--loop", type=positive_count, default=1, metavar="N",
                   help="replay the recording N times (soak tests; default 1)")
    p.add_argument("--sink", action="append", default=[], metavar="URL",
                   help="an output, repeatable: vmc://HOST:PORT (default 127.0.0.1:39539), "
                   "serial://DEVICE?protocol=maestro|ssc32&map=SERVOS.toml[&baud=N], "
                   "bvh://FILE, c3d://FILE")
    p.add_argument("--calibrate-markers", type=float, metavar="SECONDS",
                   help="fit the marker offsets over the motion of the first SECONDS before "
                   "solving (as calibrate markers; a range of motion is best)")
    p.add_argument("--rest-pose", action="store_true",
                   help="with --calibrate-markers: the performer stands in the skeleton's "
                   "rest pose for those seconds; fit that pose, not the motion")
    p.add_argument("--stats", type=output_file, help="frame counts and timings (.json)")
    p.add_argument("--uncertainty", type=output_file, metavar="FILE.csv",
                   help="each output frame's joints' posterior position scale: CSV "
                   "frame,joint,sigma_m (frames numbered as in the recorded BVH, from 0)")
    p.add_argument("--lag", type=count, default=0, help="emit frame t-L (default 0)")
    p.add_argument("--predict", type=count, default=0,
                   help="extrapolate K frames ahead (default 0)")
    p.add_argument("--window", type=positive_count,
                   help="free frames re-solved per new frame (default: the live solver's, "
                   "`HorizonSettings.window`, or lag + 1)")
    p.add_argument("--iterations", type=positive_count,
                   help="Gauss-Newton iterations per frame (default: the live solver's, "
                   "`HorizonSettings.iterations`)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=cmd_live)

    p = sub.add_parser("render", help="draw a BVH motion offscreen to a PNG, an MP4 or a "
                       "contact sheet")
    p.add_argument("bvh", type=Path, help="BVH motion file, or a C3D (or marker CSV) of "
                   "points (a solved face: drawn as points and a triangulated mesh, .png "
                   "only)")
    p.add_argument("--out", type=output_file, required=True, help=".png (one frame, or a contact "
                   "sheet with --sheet) or .mp4 (a range of frames)")
    p.add_argument("--frame", type=int, help="the frame of a .png (default 0)")
    p.add_argument("--frames", metavar="START:STOP", help="the frames of an .mp4 or a sheet, "
                   "STOP excluded, either end optional (default all)")
    p.add_argument("--size", default="1280x720", metavar="WxH",
                   help="image size in pixels, each cell's for a sheet (default 1280x720)")
    p.add_argument("--sheet", type=int, metavar="K", help="a .png contact sheet of K evenly "
                   "spaced frames")
    _add_clip_options(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=cmd_render)

    p = sub.add_parser("view", help="play a BVH motion, or a point motion (a face), in a "
                       "window (keys: space, arrows, f, 1-7, r, q)")
    p.add_argument("bvh", type=Path, help="BVH motion file, or a C3D (or marker CSV) of "
                   "points, shown as points and a triangulated mesh (the output of pantomap "
                   "solve --model face.npz)")
    _add_clip_options(p)
    p.add_argument("--size", default="1280x720", metavar="WxH",
                   help="window size in pixels (default 1280x720)")
    p.add_argument("--paused", action="store_true", help="start paused")
    p.add_argument("--follow", action="store_true", help="start with the camera following "
                   "the character")
    p.set_defaults(run=cmd_view)

    p = sub.add_parser("calibrate", help="print a ChArUco board; calibrate cameras from videos "
                       "of it")
    calibrate = p.add_subparsers(dest="calibrate_command", required=True)
    q = calibrate.add_parser("board", help="write a printable ChArUco board (PNG; by default "
                             "7x5 squares of 35 mm on A4 landscape at 254 dpi)")
    _add_board_options(q)
    q.add_argument("--out", type=output_file, required=True, help="PNG to write")
    q.add_argument("--dpi", type=float, default=BOARD_DPI,
                   help=f"print resolution (default {BOARD_DPI:g}: 10 pixels per mm)")
    q.set_defaults(run=cmd_calibrate)
    q = calibrate.add_parser("cameras", help="calibrate cameras from synchronised videos of the "
                             "board; write an Anipose-layout calibration.toml (metres)")
    _add_board_options(q)
    q.add_argument("--videos", type=Path, nargs="+", required=True, metavar="VIDEO",
                   help="one video per camera, recorded together; the first is camera 0")
    q.add_argument("--out", type=output_file, required=True,
                   help="calibration file to write (.toml)")
    q.add_argument("--floor", type=Path, metavar="VIDEO_OR_IMAGE", help="camera 0's view of "
                   "the board lying on the floor: sets the world (Y up, origin at the board's "
                   "centre); without it the world is camera 0's frame")
    q.add_argument("--max-frames", type=positive_count, default=BOARD_SCAN_FRAMES,
                   help="frames searched per video, spread evenly over it (default "
                   f"{BOARD_SCAN_FRAMES})")
    q.add_argument("--every", type=positive_count, default=None, metavar="K",
                   help="search every K-th frame instead")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(run=cmd_calibrate)

    q = calibrate.add_parser("l-frame", help="put calibrated cameras into the world from two "
                             "videos of an L-frame (three markers on the floor): origin at its "
                             "corner, +X along the longer arm, Y up")
    q.add_argument("--calibration", type=Path,
                   help="calibration.toml whose first two cameras filmed the videos")
    q.add_argument("--videos", type=Path, nargs=2, metavar="VIDEO",
                   help="cameras 0 and 1, recorded together")
    q.add_argument("--recording", type=Path, metavar="DIR",
                   help="a raw recording (--record-raw, pantomap record) instead: its videos "
                   "and its cameras' calibration")
    q.add_argument("--out", type=output_file, required=True,
                   help="calibration file to write (.toml)")
    q.add_argument("--frames", type=positive_count, default=L_FRAME_FRAMES,
                   help="frame pairs read from the start of the videos (default "
                   f"{L_FRAME_FRAMES})")
    q.add_argument("--quiet", action="store_true")
    q.set_defaults(run=cmd_calibrate_l_frame)

    q = calibrate.add_parser("markers", help="measure the marker set's offsets on the "
                             "performer from any motion (or from a rest pose at the start); "
                             "write the performer's marker set (.toml)")
    q.add_argument("--source", required=True, help="as pantomap live's: replay:FILE.c3d|.npz, "
                   "stereo:..., depthai:... or raw:DIR")
    q.add_argument("--markers", type=Path, required=True, help="marker set (.toml)")
    q.add_argument("--skeleton", type=Path, required=True,
                   help="the performer's skeleton (.bvh or .asf)")
    q.add_argument("--out", type=output_file, required=True, help="marker set to write (.toml)")
    q.add_argument("--seconds", type=float, default=None,
                   help="how much of the source to fit, from its start (default: all of it "
                   f"up to {MARKER_CALIBRATION_MAX_SECONDS:g} s; with --rest-pose "
                   f"{MARKER_CALIBRATION_SECONDS:g})")
    q.add_argument("--model", type=Path, default=None,
                   help="model whose live solve gives the poses the fit starts from "
                   "(default: the bundled model)")
    q.add_argument("--rest-pose", action="store_true",
                   help="the performer stands in the skeleton's rest pose for the first "
                   "--seconds: fit that pose, not the motion")
    q.add_argument("--bones", type=output_file, default=None, metavar="PERFORMER.bvh",
                   help="fit the skeleton's bone lengths too (from a generic skeleton) and "
                   "write the performer's skeleton there, for live --skeleton")
    q.add_argument("--up", choices=("y", "z"), help="up axis of a C3D that does not say")
    q.set_defaults(run=cmd_calibrate_markers)

    p = sub.add_parser("record", help="keep a camera pair's raw images, without solving: "
                       "an L-frame take for calibrate l-frame --recording, or a take for "
                       "--source raw:DIR")
    p.add_argument("--source", required=True, help="depthai:[ID][?calibration=WORLD.toml], or "
                   "stereo:0,1?calibration=C.toml (two USB cameras)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="the recording's folder (new or empty)")
    p.add_argument("--seconds", type=float, help="stop after this long (default: at Ctrl-C)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=cmd_record)

    p = sub.add_parser("triangulate", help="two videos of the markers (or any camera "
                       "source) -> labelled 3D tracks (C3D, mm, Y up) for replay:")
    p.add_argument("--videos", type=Path, nargs=2, metavar="VIDEO")
    p.add_argument("--calibration", type=Path, help="calibration.toml "
                   "(pantomap calibrate cameras, or Anipose's with [metadata] units)")
    p.add_argument("--source", help="a camera source instead, as pantomap live's: "
                   "raw:DIR[?calibration=WORLD.toml], stereo:... or depthai:...")
    p.add_argument("--markers", type=Path, required=True, help="marker set (.toml)")
    p.add_argument("--skeleton", type=Path, required=True, help="the performer's skeleton "
                   "(.bvh or .asf), for the rest-pose bootstrap of the labelling")
    p.add_argument("--out", type=output_file, required=True, help="C3D file to write")
    p.add_argument("--model", type=Path, help="the body model whose live solve the labelling "
                   "follows (default: the bundled one)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=cmd_triangulate)

    p = sub.add_parser("repair-bvh", help="make a BVH that a crash left inconsistent readable "
                       "again (whole frames kept, Frames: count fixed)")
    p.add_argument("file", type=Path)
    p.set_defaults(run=cmd_repair_bvh)

    p = sub.add_parser("repair-c3d", help="write the C3D file a crash left unwritten from the "
                       "journal c3d:// kept beside it (FILE.c3d.journal)")
    p.add_argument("file", type=Path, help="the C3D file c3d:// was writing")
    p.set_defaults(run=cmd_repair_c3d)

    p = sub.add_parser("demo", help="the bundled default: replay the bundled recording live "
                       "through the default model, stream VMC, write BVH and stats")
    p.add_argument("--train", action="store_true", help="first train a model on the bundled "
                   "subset and report its cross-validation")
    p.add_argument("--out-dir", type=Path, default=Path("out"),
                   help="where to write the model, JSON and plot (default ./out)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=cmd_demo)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line on stderr, as errors are: what was found, not where in pantomap's
    source it was noticed."""
    print(f"pantomap: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return args.run(args)
    except InputError as exc:
        print(f"pantomap: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pantomap: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
