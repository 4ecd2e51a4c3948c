"""The paper's "different numbers of constraints" (§6.3): 6, 4 and 2 key frames over 4-second
clips of held-out walking, MAP against the baselines (interp, ik, pca-ik).

    .venv/bin/python -m bench.offline.bench_keyframes [--shared ../shared/mocap]
        [--out bench/results/keyframes.json]
        [--protocol leave-subject-out|within-take] [--data all|walk]
        [--control-energy F] [--components K] [--ridge R]

Leave-subject-out: for each subject with walking takes, a model is trained on every other
subject's CMU-skeleton data (all behaviours), and 4-second windows (stride 2 s) of the
held-out walks are synthesised from evenly spaced keys; takes shorter than 4 s (the HDM05
sneaking walks, about 2 s) are used whole. Results are reported per held-out subject too:
CMU 131's walks are Michael-Jackson-styled, which no other subject's data resembles.
Errors: mean geodesic angle over the model's moving joints and mean joint-position error,
over every frame of every window; also per body part, to see where the prior helps.

``--protocol within-take`` is the paper's "appropriate database" instead (`within_take`):
windows of the long walks synthesised by a model whose database holds the same performer's
other steps of the same take, with the window itself cut out. The model's training settings
can be changed (``--data``, ``--control-energy``, ``--components``, ``--ridge``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.bandai_walks import train_fold
from bench.common import (COVERAGE_SIGMAS, add_bandai_argument, add_training_arguments,
                          bench_arguments, print_summary, summarise, training_settings,
                          write_report)
from runtime.offline.training import load_clips, train_from_clips
from solver.baselines import smoothness_model
from solver.constraints import ConstraintSet, Contact, KeyFrames
from solver.kinematics import forward_kinematics
from solver.model import TrainingSettings
from solver.rotations import geodesic_angle
from solver.synthesis import SolverSettings, interpolate_keys, output_layout, synthesise

REPO = Path(__file__).resolve().parents[2]
WINDOW, STRIDE, FPS = 120, 60, 30.0
#: Shorter takes are not used.
MIN_CLIP = 50
#: ``--protocol within-take``: walks of at least this many frames, windows every
#: `WITHIN_STRIDE` frames, each cut from the training data with this margin (frames, in all).
WITHIN_MIN_SPAN, WITHIN_STRIDE, WITHIN_MARGIN = 300, 60, 30
KEY_COUNTS = (6, 4, 2)
METHODS = ("map", "map+contacts", "interp", "ik", "pca-ik")
BODY_PARTS = {
    "legs": ("UpLeg", "Leg", "Foot", "ToeBase"),
    "spine+head": ("LowerBack", "Spine", "Neck", "Head"),
    "arms": ("Arm", "ForeArm"),
    "hands": ("Hand", "Finger", "Thumb"),
}


def part_of(name: str) -> str:
    for part, words in BODY_PARTS.items():
        if any(name.endswith(w) or w in name for w in words):
            if part == "arms" and ("Hand" in name):
                continue
            return part
    return "other"


#: A foot is in contact where it moves less than this per frame and is near its lowest.
CONTACT_SPEED_M = 0.01
CONTACT_HEIGHT_M = 0.05
MIN_CONTACT_FRAMES = 4


def foot_contacts(truth) -> tuple[Contact, ...]:
    """Contact intervals of the toes read off the ground truth: the user's foot contacts
    (the paper's experiments give them too)."""
    parents = truth.skeleton.parents
    _, pos = forward_kinematics(parents, truth.rot_local, truth.pos_local_m)
    out = []
    for name in ("LeftToeBase", "RightToeBase"):
        j = truth.skeleton.index(name)
        p = pos[:, j]
        speed = np.r_[np.inf, np.linalg.norm(np.diff(p, axis=0), axis=1)]
        low = p[:, 1] < p[:, 1].min() + CONTACT_HEIGHT_M
        still = (speed < CONTACT_SPEED_M) & low
        edges = np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a >= MIN_CONTACT_FRAMES:
                out.append(Contact(j, np.zeros(3), int(a), int(b - 1)))
    return tuple(out)


def foot_skate_cm_s(positions_m, contacts, fps: float) -> float:
    """Mean horizontal speed (cm/s) of the contact joints over the ground truth's contact
    frames: how far a solved foot slides where the performer's stood still."""
    speeds = []
    for c in contacts:
        p = positions_m[c.start:c.end + 1, c.joint][:, [0, 2]]
        speeds.append(np.linalg.norm(np.diff(p, axis=0), axis=1))
    return float(100 * fps * np.concatenate(speeds).mean()) if speeds else float("nan")


def errors(motion, truth, joints, contacts=(), joint_sigma_m=None) -> dict:
    """Angle (moving joints) and joint-position error over every frame; the root's position
    error (``root_cm``, its drift between the keys); the foot skate over the truth's contacts
    (``skate_cm_s``, the truth's own beside it as ``skate_truth_cm_s``); per body part; with
    the solve's posterior scales (T, J), the share of joint-frames whose error is within
    `COVERAGE_SIGMAS` of them (``coverage``, `pantomap solve --uncertainty`) and their mean
    (``sigma_cm``)."""
    angle = np.degrees(geodesic_angle(motion.rot_local, truth.rot_local))    # (T, J)
    parents = truth.skeleton.parents
    _, p0 = forward_kinematics(parents, motion.rot_local, motion.pos_local_m)
    _, p1 = forward_kinematics(parents, truth.rot_local, truth.pos_local_m)
    out = {"deg": float(angle[:, joints].mean()),
           "cm": float(100 * np.linalg.norm(p0 - p1, axis=-1).mean()),
           "root_cm": float(100 * np.linalg.norm(p0[:, 0] - p1[:, 0], axis=-1).mean()),
           "skate_cm_s": foot_skate_cm_s(p0, contacts, FPS),
           "skate_truth_cm_s": foot_skate_cm_s(p1, contacts, FPS)}
    if joint_sigma_m is not None:
        error = np.linalg.norm(p0 - p1, axis=-1)
        out["coverage"] = float(np.mean(error <= COVERAGE_SIGMAS * joint_sigma_m))
        out["sigma_cm"] = float(100 * joint_sigma_m.mean())
    names = truth.skeleton.names
    for part in BODY_PARTS:
        sel = [j for j in joints if part_of(names[j]) == part]
        if sel:
            out[f"deg_{part}"] = float(angle[:, sel].mean())
    return out


def held_out_windows(walks, subject: str) -> list:
    """The 4-second windows (stride 2 s) of one held-out subject's walks; shorter takes whole
    (module docstring)."""
    return [c.motion.frames(s, s + min(WINDOW, c.motion.num_frames))
            for c in walks if c.subject == subject and c.motion.num_frames >= MIN_CLIP
            for s in range(0, max(c.motion.num_frames - WINDOW, 0) + 1, STRIDE)]


def window_rows(model, truth, base: dict, methods=METHODS) -> list[dict]:
    """Each of ``methods`` (of `METHODS`) on one window: keys from the truth at each count in
    `KEY_COUNTS`."""
    ik, pca_ik = smoothness_model(model, "pose"), smoothness_model(model, "pca")
    layout = output_layout(model, truth.skeleton)
    joints = np.flatnonzero(layout.modelled)
    length = truth.num_frames
    rows = []
    for count in KEY_COUNTS:
        frames = np.linspace(0, length - 1, count).round().astype(int)
        keys = KeyFrames(frames, truth.rot_local[frames], truth.pos_local_m[frames, 0])
        contacts = foot_contacts(truth)
        for method, solver_model, cons in (
                ("map", model, ()), ("map+contacts", model, contacts),
                ("ik", ik, ()), ("pca-ik", pca_ik, ())):
            if method not in methods:
                continue
            result = synthesise(solver_model, truth.skeleton,
                                ConstraintSet(length, FPS, keyframes=keys, contacts=cons),
                                SolverSettings(), uncertainty=method.startswith("map"))
            rows.append({**base, "keys": count, "method": method,
                         "seconds": result.seconds,
                         "iterations": result.iterations,
                         "objective": result.objective[-1],
                         **errors(result.motion, truth, joints, contacts,
                                  result.joint_sigma_m)})
        if "interp" in methods:
            interp = interpolate_keys(layout, keys, length, FPS)
            rows.append({**base, "keys": count, "method": "interp",
                         **errors(interp, truth, joints, contacts)})
    return rows


def leave_subject_out(clips, walks, settings: TrainingSettings, bandai: Path | None = None
                      ) -> tuple[list[dict], list]:
    """For each walking subject, a model on every other subject's data (module docstring),
    and on the Bandai walks too when ``bandai`` names the shared data (`--bandai-walks`)."""
    held_out = sorted({c.subject for c in walks if c.motion.num_frames >= MIN_CLIP})
    rows = []
    for subject in held_out:
        model = train_fold([c for c in clips if c.subject != subject], settings, bandai)
        windows = held_out_windows(walks, subject)
        for truth in windows:
            rows += window_rows(model, truth, {"subject": subject})
        print(f"held out {subject}: {len(windows)} windows", flush=True)
    return rows, held_out


def within_take(clips, walks, settings: TrainingSettings) -> tuple[list[dict], list]:
    """The paper's "appropriate database": for windows of the long walks (at least
    `WITHIN_MIN_SPAN` frames), a model on the training clips with that window and
    `WITHIN_MARGIN` frames either side cut out of its walk, so the performer's other steps
    are in the database but not the ones being synthesised. Not leave-subject-out."""
    rows, subjects = [], []
    for target in [c for c in walks if c.motion.num_frames >= WITHIN_MIN_SPAN]:
        length = target.motion.num_frames
        for s in range(WITHIN_MARGIN, length - WINDOW - WITHIN_MARGIN + 1, WITHIN_STRIDE):
            cut = (s - WITHIN_MARGIN // 2, s + WINDOW + WITHIN_MARGIN // 2)
            rest = [replace(target, motion=target.motion.frames(a, b))
                    for a, b in ((0, cut[0]), (cut[1], length)) if b - a >= MIN_CLIP]
            model = train_from_clips([c for c in clips if c is not target] + rest, settings,
                                     quiet=True)
            rows += window_rows(model, target.motion.frames(s, s + WINDOW),
                                {"subject": target.subject})
            print(f"{target.path.name} frames {target.span[0] + s}-"
                  f"{target.span[0] + s + WINDOW}", flush=True)
        subjects.append(target.subject)
    return rows, sorted(set(subjects))


def main() -> None:
    def extra(p):
        p.add_argument("--protocol", choices=("leave-subject-out", "within-take"),
                       default="leave-subject-out")
        p.add_argument("--data", choices=("all", "walk"), default="all",
                       help="train on every behaviour, or on the walks only")
        add_training_arguments(p)
        add_bandai_argument(p)
    args = bench_arguments(__doc__, "keyframes", extra)
    settings = training_settings(args)
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    walks = [c for c in clips if "/walk/" in c.path.as_posix()]
    training = walks if args.data == "walk" else clips
    if args.bandai_walks and args.protocol != "leave-subject-out":
        raise SystemExit("--bandai-walks goes with --protocol leave-subject-out")
    with threadpool_limits(limits=1):
        if args.protocol == "leave-subject-out":
            rows, subjects = leave_subject_out(training, walks, settings,
                                               args.shared if args.bandai_walks else None)
        else:
            rows, subjects = within_take(training, walks, settings)
    metrics = tuple(k for k in rows[0] if k.startswith(("deg", "cm", "root", "skate"))) + (
        "coverage", "sigma_cm",
        "seconds", "iterations")
    summary = summarise(rows, {"subject": ["all"] + subjects, "keys": list(KEY_COUNTS),
                               "method": list(METHODS)}, metrics)
    print_summary(summary)
    write_report(args.out, {"protocol": args.protocol, "data": args.data,
                            "bandai_walks": args.bandai_walks,
                            "settings": settings.__dict__, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
