"""Live accuracy (issue 4): held-out markers through the live solver, offline, ik, pca-ik and
the yardstick.

Synthetic markers of held-out motion through the receding horizon, against the offline solve
of the same markers, per-frame IK without a prior, per-frame PCA-IK and issue 17's yardstick;
then the real CMU C3D marker files through the live solver.

    .venv/bin/python -m bench.live.bench_live [--quick] [--max-frames 300] [--behaviours run,reach]
        [--methods live,offline,ik,pca-ik,yardstick] [--shared ../shared/mocap]
        [--damage noise,swap,dropout,blackout] [--horizon window=3,iterations=2]
        [--out bench/results/live.json]

Writes the JSON (summary, targets, per-clip rows, live timing, C3D) and beside it a .txt with
the summary and a markdown snippet for BENCHMARKS.md. One BLAS thread. The per-frame timing
here is a side figure; the speed benchmark of the live solver is elsewhere.

Code: the markers and their damage in `bench.live.live_markers`, the methods in
`bench.live.live_solves`, the metrics in `bench.live.live_scores`, the report in
`bench.live.live_report`; the rest here.

Held-out data. Leave-subject-out over the CMU-skeleton subjects with walking takes (as
`bench.offline.bench_keyframes`): for each, the default model (`TrainingSettings()`, or the
settings of ``--control-energy``, ``--components``, ``--ridge``) is trained on every
other subject's data (all behaviours, 30 fps), and the subject's walks are the test clips:
continuous spans of at least `MIN_CLIP` frames, in file order, each cut to what is left of
``--max-frames`` per subject and behaviour (default 300 frames = 10 s; shorter leftovers are
skipped). ``--behaviours`` adds the same subjects' clips of other behaviours (same models, same
budget per behaviour; HDM05's hops and squats are shorter than `MIN_CLIP` and drop out).
``--quick``: the first subject only (CMU 05), 120 frames, and 120 frames of each C3D file.

Markers. Forward kinematics of the held-out truth at each marker's joint and offset, on the
truth's own skeleton (each subject has its own bone lengths), solved on that same skeleton:
(a) ``six``: `recordings/markersets/six_joint_centres.toml` (Hips, Head, both hands, both
feet, on the joint centres); (b) ``dense``: `recordings/markersets/cmu41.toml` as is, the real
41-marker CMU layout (offsets set for the bundled skeleton; here they only need to be
consistent between generation and solve, and they are). Measured on the bundled skeleton:
3.3-27.4 cm from their joints (the thigh and shank markers sit part-way down their bones);
what a "skin offset" means, the distance to the nearest bone segment (joint to a child or end
site, rest pose), is 1.4-16.8 cm, and 28 of the 41 markers are within the issue's 3-8 cm; the
exceptions are the toes (1.4) and fingers (2.9) below, and the pelvis, chest and forehead
markers above (8.9-16.8 cm, where the nearest segment is a zero-length hip joint or the
spine's axis). The ranges are printed and stored (``marker_sets``).

Damage (``damaged`` input; ``clean`` is the exact FK), applied in this order, seeded per clip
and marker set (`SEED`): Gaussian noise of `NOISE_M` (5 mm) per coordinate; in `SWAP_FRACTION`
(2 %) of the frames (rounded, chosen at random) two random markers exchange positions (swapped
labels); `DROPOUT` (20 %) of the marker-frames NaN at random; a blackout of `BLACKOUT_FRAMES`
(1 s) centred in the clip on every marker on the `BLACKOUT_JOINT` (LeftHand) or below it
(six: LeftHand; dense: LWRA, LWRB, LFIN).

Methods, all on the same markers, every marker a robust `PointPosition` of the live solver's
weight:
live
    `solver.horizon.RecedingHorizon` with default `HorizonSettings` (zero lag), one step per
    frame, a fresh solver per clip; the emitted frames are scored.
offline
    the offline MAP solve of the whole clip: `synthesise`'s steps (`build_setup`, `minimise`,
    `motion_from_variables`) with default `SolverSettings` except the prior weights, which are
    the live solver's (no pull to the initial guess's root velocity: without key frames that
    velocity is the interpolated root marker's, or zero). The same objective as live, with
    the whole clip in the window. One change to `synthesise`'s start: with no marker on the
    root's centre (the dense set) `build_setup` leaves the root at the world origin and
    estimates the heading about it, 180 degrees off on CMU 05, and the solve stays in that
    local minimum (clean dense markers, 50 frames: 2.20 cm / 28.8 deg, objective 15709 after
    30 iterations); the start's root and heading are then taken from the markers as for ik
    below (0.32 cm, objective 1085, converged in 8). (On CMU 05 clean, the default prior
    weights gave the same errors to 0.01 cm: 1.79 cm on 150 frames of six clean markers.)
ik, pca-ik
    per-frame IK without a prior: `solver.baselines.smoothness_model` (full pose space, or the
    model's PCA subspace) with every prior weight zero (dynamics, root acceleration and
    velocity), so the objective is a sum of independent one-frame problems (the only other
    term, the baselines' initial-state prior of variance 1e4 on the first two frames, is
    flat). All frames are solved in one Levenberg-Marquardt run (block diagonal normal
    equations, default `SolverSettings`: 30 iterations), each from the mean pose at its own
    markers (root marker if seen, else the seen markers' centre; heading by
    `heading_from_points`), the start the live solver uses for its first frame. So no frame
    knows any other: through a dropout a limb goes to the start pose, not to where it was.
    Warm-starting each frame from the previous solution would smuggle in a temporal prior,
    and solving frame by frame costs 3-5x more (measured: 40-110 ms per frame at 10 iterations).
yardstick
    issue 17's floor, defined in `bench.yardstick`: per-frame PCA-IK, frame after frame, each
    warm-started from the previous one and damped towards it (0.01 (x - x_{t-1})), with a
    coefficient prior 0.005 c / sigma_c; plain least squares on the markers (not robust). Its
    PCA (95 % of the variance of the non-root joints' local rotation vectors) is fitted per
    fold on the training subjects' walks only (the fold's clips in a ``walk`` folder; never
    the Bandai walks of ``--bandai-walks``), once per held-out subject.

Metrics, per clip, then averaged over clips weighted by frames (`summarise_weighted`):
cm
    mean joint-position error over all 31 joints and all frames (world positions by FK).
deg
    mean geodesic angle of local rotations over the moving joints (``layout.modelled``, as
    `bench.offline.bench_keyframes`: 24 joints, root excluded).
deg_obs
    the same over the *observable* joints: modelled joints whose rotation moves at least one
    marker (a strict ancestor of a marker's joint, or the marker's joint itself when its
    offset is non-zero). Six joint centres: the legs' UpLeg and Leg, LowerBack, Spine,
    Spine1, Neck, Neck1, the arms' Arm and ForeArm (13 joints); not the head, hands, feet,
    toes, fingers and thumbs. The rotation about a bone's own axis (limb twist) of these is
    still in the angle, though one point per chain cannot see it either.
jitter
    mean norm of the second difference of the joint world positions over all joints, solution
    over truth (1 = as smooth as the truth).
skate_cm
    mean horizontal travel (cm/frame) of the toe joints between consecutive frames inside the
    truth's toe contacts (`bench.offline.bench_keyframes.foot_contacts`: near the lowest height and
    slower than 1 cm/frame, at least 4 frames); ``skate_truth_cm`` is the truth's own.
hand_cm
    mean distance of the blacked-out markers (solved against noise-free) over the blackout's
    frames; on clean input the same frames and markers, seen.
marker_cm
    median distance of the solved markers to the input markers over the observed ones
    (noise, swaps included).
ms_per_frame
    solve time per frame (live: per step; live ``p50``/``p99`` over all steps in
    ``live_timing``).

Real C3D (`../shared/mocap/c3d`, no ground truth): each file replayed
(`capture.replay.open_source`) through the live solver with cmu41.toml on the bundled skeleton
(`recordings/takes/cmu_05_01.bvh`) and the default model (`runtime/data/default_model.npz`,
which never saw CMU 05). The files are 120 Hz and the model 30 fps; every 4th frame is fed
(the ratio of the rates, rounded), at most ``--max-frames`` of them. Reported: frames, the
observed markers' residuals |solved - observed| (median, p90, cm), per-step time, and whether
every frame gave a finite pose.

Targets (issue 4) are printed beside the numbers and stored in ``targets``; nothing here is
tuned to them.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.bandai_walks import train_fold
from bench.common import (add_bandai_argument, add_training_arguments, bench_arguments,
                          command_line, print_summary, summarise_weighted, training_settings,
                          write_report)
from bench.live.live_markers import (BLACKOUT_FRAMES, BLACKOUT_JOINT, DAMAGE_PARTS, DROPOUT, INPUTS,
                                MARKER_SETS, NOISE_M, REPO, SEED, SWAP_FRACTION, damage,
                                marker_tracks, markers_below, offset_ranges)
from bench.live.live_report import markdown, targets
from bench.live.live_scores import METRICS, WEIGHTS, observable_joints, score
from bench.live.live_solves import FPS, METHODS, solve, solve_live
from bench.yardstick import YardstickPca, fit_yardstick_pca
from capture.replay import open_source
from runtime.types.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from runtime.offline.training import load_clips
from solver.calibration import tempered
from solver.horizon import HorizonSettings
from solver.model_file import load_model
from solver.synthesis import output_layout

#: Shorter spans are not used (the blackout needs room on both sides).
MIN_CLIP = 50
DEFAULT_MAX_FRAMES = 300
QUICK_FRAMES = 120

BUNDLED_SKELETON = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
DEFAULT_MODEL = REPO / "runtime" / "data" / "default_model.npz"


# --- test data --------------------------------------------------------------------------------

def held_out_sources(clips, subject: str, behaviour: str, max_frames: int) -> list:
    """(clip, frames taken from its start) of a subject's spans of one behaviour, within the
    frame budget."""
    out, left = [], max_frames
    for c in clips:
        if c.subject != subject or c.path.parent.name != behaviour:
            continue
        take = min(c.motion.num_frames, left)
        if take < MIN_CLIP:
            continue
        out.append((c, take))
        left -= take
    return out


def walking_subjects(clips) -> list[str]:
    """The held-out subjects: every subject with a walk of at least `MIN_CLIP` frames."""
    return sorted({c.subject for c in clips if c.path.parent.name == "walk"
                   and c.motion.num_frames >= MIN_CLIP})


def leave_subject_out(clips, subjects, settings=None):
    """Per subject of ``subjects``: (subject, the model trained on every other subject's
    clips, `train_fold` with ``settings`` or the defaults), trained as the loop gets there."""
    from solver.model import TrainingSettings

    for subject in subjects:
        yield subject, train_fold([c for c in clips if c.subject != subject],
                                  settings or TrainingSettings())


def held_out_clips(clips, subject: str, behaviour: str, max_frames: int) -> list:
    """(name, truth motion) of a subject's spans of one behaviour, cut to the frame budget."""
    return [(f"{c.path.stem}[{c.span[0]}:{c.span[0] + take}]", c.motion.frames(0, take))
            for c, take in held_out_sources(clips, subject, behaviour, max_frames)]


# --- real markers -----------------------------------------------------------------------------

def c3d_markers(path: Path, marker_set, model_fps: float, max_frames: int
                ) -> tuple[np.ndarray, float, dict]:
    """A C3D's markers (T, M, 3) for the marker set, every k-th frame to come near the model's
    rate and at most ``max_frames`` of them; their rate and what the file held."""
    with open_source("replay:" + str(path), marker_set) as source:
        step = max(int(round(source.fps / model_fps)), 1)
        frames = [f.positions_world_m for f in source][::step][:max_frames]
        info = {"file": path.name, "source_frames": source.num_frames,
                "source_fps": source.fps, "every": step,
                "missing_labels": list(source.missing_labels)}
    return np.stack(frames), source.fps / step, info


def marker_residuals_cm(motion, marker_set, markers: np.ndarray) -> np.ndarray:
    """Distances (cm) from the observed markers to the solved ones, over the observed."""
    solved = marker_tracks(motion, marker_set)
    seen = ~np.isnan(markers[..., 0])
    return 100 * np.linalg.norm(solved - markers, axis=-1)[seen]


def run_c3d(folder: Path, max_frames: int) -> list[dict]:
    model = load_model(DEFAULT_MODEL)
    skeleton, _, _ = load_skeleton(BUNDLED_SKELETON)
    marker_set = load_marker_set(MARKER_SETS["dense"], skeleton)
    out = []
    for path in sorted(folder.glob("*.c3d")):
        markers, fps, info = c3d_markers(path, marker_set, model.fps, max_frames)
        motion, step_ns, _ = solve_live(model, skeleton, marker_set, markers, fps)
        residual = marker_residuals_cm(motion, marker_set, markers)
        finite = bool(np.all(np.isfinite(motion.rot_local)) and np.all(np.isfinite(residual)))
        ms = np.asarray(step_ns) / 1e6
        out.append({**info, "frames": len(markers),
                    "observed": float((~np.isnan(markers[..., 0])).mean()),
                    "residual_cm_p50": float(np.median(residual)),
                    "residual_cm_p90": float(np.percentile(residual, 90)),
                    "live_ms_p50": float(np.median(ms)),
                    "live_ms_p99": float(np.percentile(ms, 99)),
                    "ran_through": finite and motion.num_frames == len(markers)})
        print(f"c3d {path.name}: {len(markers)} frames (every {info['every']}th of "
              f"{info['source_frames']}), residual p50 {out[-1]['residual_cm_p50']:.2f} cm, "
              f"p90 {out[-1]['residual_cm_p90']:.2f} cm, ran through: {out[-1]['ran_through']}",
              flush=True)
    return out


# --- main -------------------------------------------------------------------------------------

def solver_digest() -> dict:
    """SHA-256 (first 16 hex digits) of the solver's sources, all together and of the live
    solver's own module: which code produced the figures while the solver changes."""
    import hashlib

    files = sorted((REPO / "solver").glob("*.py"))
    together = hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()
    horizon = hashlib.sha256((REPO / "solver" / "horizon.py").read_bytes()).hexdigest()
    return {"solver": together[:16], "horizon": horizon[:16]}


def evaluate_clip(model, truth, methods, step_ms: dict, marker_sets: dict, about: dict,
                  live: HorizonSettings = HorizonSettings(),
                  parts: tuple[str, ...] = DAMAGE_PARTS,
                  yardstick: YardstickPca | None = None) -> list[dict]:
    """Rows for one held-out clip: every marker set, input and method (``live``: the live
    solver's settings; ``parts``: the damage's; ``yardstick``: the fold's yardstick PCA, for
    that method). Live step times go to ``step_ms``; the sets' observable joints and blackout
    markers to ``marker_sets``."""
    skeleton = truth.skeleton
    layout = output_layout(model, skeleton)
    moving = np.flatnonzero(layout.modelled)
    rows = []
    for set_name, set_path in MARKER_SETS.items():
        marker_set = load_marker_set(set_path, skeleton)
        observable = observable_joints(layout, marker_set)
        hand = markers_below(skeleton, marker_set, BLACKOUT_JOINT)
        marker_sets[set_name].update(
            observable_joints=[skeleton.names[j] for j in observable],
            blackout_markers=[marker_set.names[i] for i in hand])
        clean = marker_tracks(truth, marker_set)
        rng = np.random.default_rng([SEED, zlib.crc32(f"{about['clip']}/{set_name}".encode())])
        for inp, markers in (("clean", clean), ("damaged", damage(clean, hand, rng, parts))):
            for method in methods:
                start = time.perf_counter()
                motion, step_ns, sigma = solve(method, model, skeleton, marker_set,
                                               markers, live, yardstick)
                seconds = time.perf_counter() - start
                if step_ns is not None:
                    step_ms[f"{set_name} {inp}"] += [ns / 1e6 for ns in step_ns]
                rows.append({**about, "markers": set_name, "input": inp, "method": method,
                             **score(motion, truth, marker_set, markers, clean, hand, moving,
                                     observable, sigma),
                             "ms_per_frame": 1000 * seconds / truth.num_frames})
            print(f"{about['subject']} {about['clip']} {set_name} {inp}: " + ", ".join(
                f"{r['method']} {r['cm']:.2f} cm {r['deg']:.1f}°" for r in rows[-len(methods):]),
                flush=True)
    return rows


def extra_arguments(parser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help=f"one subject, {QUICK_FRAMES} frames (smoke run)")
    parser.add_argument("--max-frames", type=int, default=None,
                        help=f"frames per subject and behaviour, and per C3D file (default "
                             f"{DEFAULT_MAX_FRAMES}, --quick {QUICK_FRAMES})")
    parser.add_argument("--behaviours", default="",
                        help="comma-separated behaviours to add to walk, e.g. run,reach")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated subset of {','.join(METHODS)}")
    parser.add_argument("--damage", default=",".join(DAMAGE_PARTS),
                        help="comma-separated parts of the damage to apply (default all: "
                             f"{','.join(DAMAGE_PARTS)})")
    parser.add_argument("--horizon", default="",
                        help="live solver settings other than the defaults, e.g. "
                             "window=3,iterations=2,pose_prior=0.1 (`HorizonSettings` fields)")
    parser.add_argument("--prior-temperature", type=float, default=1.0,
                        help="multiply the covariances of both calibrated densities (the "
                             "innovation's and the state's) of every fold's model by this, "
                             "after training (an experiment: 1 is the model as trained)")
    add_training_arguments(parser)
    add_bandai_argument(parser)


def tempered_model(model, temperature: float):
    """The model with both calibrated densities' covariances times ``temperature``
    (`--prior-temperature`)."""
    if temperature == 1.0:
        return model
    cal = model.calibration
    return replace(model, calibration=replace(
        cal, innovation_prior=tempered(cal.innovation_prior, temperature),
        state_prior=tempered(cal.state_prior, temperature),
        innovation_temperature=cal.innovation_temperature * temperature,
        state_temperature=cal.state_temperature * temperature))


def horizon_settings(text: str) -> HorizonSettings:
    """`HorizonSettings` from ``name=value,...`` (numbers only); unknown names are refused."""
    defaults, values = HorizonSettings(), {}
    numeric = {f.name for f in fields(HorizonSettings)
               if isinstance(getattr(defaults, f.name), (int, float))}
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        if name not in numeric or not value:
            raise SystemExit(f"--horizon: cannot set {item!r} (numbers only: "
                             f"{', '.join(sorted(numeric))})")
        try:
            values[name] = type(getattr(defaults, name))(value)
        except ValueError:
            raise SystemExit(f"--horizon: {name} takes a number, got {value!r}") from None
    try:
        return HorizonSettings(**values)
    except ValueError as err:
        raise SystemExit(f"--horizon: {err}") from None


def main() -> None:

    args = bench_arguments(__doc__, "live", extra_arguments)
    max_frames = args.max_frames or (QUICK_FRAMES if args.quick else DEFAULT_MAX_FRAMES)
    behaviours = ["walk"] + [b for b in args.behaviours.split(",") if b and b != "walk"]
    methods = [m for m in args.methods.split(",") if m]
    live = horizon_settings(args.horizon)
    parts = tuple(p for p in args.damage.split(",") if p)
    if set(parts) - set(DAMAGE_PARTS):
        raise SystemExit(f"--damage: unknown {', '.join(sorted(set(parts) - set(DAMAGE_PARTS)))}")
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise SystemExit(f"--methods: unknown {', '.join(sorted(unknown))}")
    started = time.perf_counter()
    digest = solver_digest()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    held_out = walking_subjects(clips)
    if args.quick:
        held_out = held_out[:1]
    rows, step_ms = [], {f"{m} {i}": [] for m in MARKER_SETS for i in INPUTS}
    yardsticks = {}
    bundled = load_skeleton(BUNDLED_SKELETON)[0]
    marker_sets = {name: offset_ranges(load_marker_set(path, bundled), bundled)
                   for name, path in MARKER_SETS.items()}
    for name, r in marker_sets.items():
        print(f"marker set {name}: {r['markers']} markers, offsets {100 * r['from_joint_m'][0]:.1f}"
              f"-{100 * r['from_joint_m'][1]:.1f} cm from the joint, "
              f"{100 * r['from_bone_m'][0]:.1f}-{100 * r['from_bone_m'][1]:.1f} cm from the bone "
              f"({r['from_bone_3_8cm']} within 3-8 cm)")
    with threadpool_limits(limits=1):
        for subject in held_out:
            model = tempered_model(train_fold([c for c in clips if c.subject != subject],
                                              training_settings(args),
                                              args.shared if args.bandai_walks else None),
                                   args.prior_temperature)
            yardstick = None
            if "yardstick" in methods:
                yardstick = fit_yardstick_pca([c.motion for c in clips if c.subject != subject
                                               and c.path.parent.name == "walk"])
                yardsticks[subject] = {"components": yardstick.num_components,
                                       "variance_kept": yardstick.variance_kept}
                print(f"yardstick PCA without {subject}: {yardstick.num_components} components, "
                      f"{100 * yardstick.variance_kept:.2f} % of the variance", flush=True)
            for behaviour in behaviours:
                for name, truth in held_out_clips(clips, subject, behaviour, max_frames):
                    rows += evaluate_clip(model, truth, methods, step_ms, marker_sets,
                                          {"subject": subject, "behaviour": behaviour,
                                           "clip": name}, live, parts, yardstick)
        c3d = run_c3d(args.shared / "c3d", max_frames)
    summary = summarise_weighted(rows, {"subject": ["all"] + held_out, "behaviour": behaviours,
                                        "markers": list(MARKER_SETS), "input": list(INPUTS),
                                        "method": methods}, METRICS, WEIGHTS)
    timing = {k: {"p50_ms": float(np.median(v)), "p99_ms": float(np.percentile(v, 99)),
                  "steps": len(v)} for k, v in step_ms.items() if v}
    target_rows = targets(summary)
    walk_frames = sum(r["frames"] for r in rows if r["behaviour"] == "walk"
                      and r["markers"] == "six" and r["input"] == "clean"
                      and r["method"] == methods[0])
    command = command_line()
    print_summary(summary)
    for t in target_rows:
        print(f"target {t['target']}: {t['value']} -> "
              f"{'-' if t['met'] is None else ('met' if t['met'] else 'NOT met')}")
    for k, v in timing.items():
        print(f"live step {k}: p50 {v['p50_ms']:.1f} ms, p99 {v['p99_ms']:.1f} ms")
    elapsed = time.perf_counter() - started
    print(f"total {elapsed:.0f} s")
    text = markdown(summary, target_rows, c3d, timing, behaviours, command, walk_frames,
                    live)
    report = {"seconds": elapsed, "held_out": held_out,
              "max_frames": max_frames, "marker_sets": marker_sets,
              "horizon_settings": asdict(live), "prior_temperature": args.prior_temperature,
              "training_settings": asdict(training_settings(args)),
              "bandai_walks": args.bandai_walks, "sha256": digest,
              "yardstick_pca": yardsticks,
              "damage": {"seed": SEED, "noise_m": NOISE_M, "dropout": DROPOUT,
                         "blackout_frames": BLACKOUT_FRAMES, "blackout_joint": BLACKOUT_JOINT,
                         "swap_fraction": SWAP_FRACTION, "parts": list(parts)},
              "summary": summary, "targets": target_rows, "live_timing": timing,
              "c3d": c3d, "rows": rows}
    write_report(args.out, report)
    lines = [" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                      for k, v in s.items()) for s in summary]
    txt = args.out.with_suffix(".txt")
    txt.write_text("\n".join(lines) + "\n\n" + text)
    print(f"wrote {txt}")
    print(text)


if __name__ == "__main__":
    main()
