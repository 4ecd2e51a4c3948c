"""What six joint-centre markers can tell (issue 4): bounds on the live benchmark's six-marker rows.

The live benchmark (`bench.live.bench_live`) misses the six-clean targets (2.0 cm, 12 deg) on
held-out subjects. This script measures how much of that error no solver of these markers can
remove, on the same clips, models and markers (leave-subject-out, walks, clean six-marker
tracks, one BLAS thread):

live, offline
    as `bench.live.bench_live` (the receding horizon; the offline MAP solve of the whole clip).
offline-true-root
    the offline solve given, besides the markers, the truth's root orientation at every frame
    (a `BoneOrientation` on the body root, weight `ROOT_WEIGHT`): what the solve would reach if
    the pelvis, which joint centres barely see, were known.
truth-unseen-at-mean
    no solve: the truth with every modelled joint the markers cannot see (`observable_joints`'
    complement: head, hands, feet, toes, fingers, thumbs) set to the training set's mean
    rotation (the layout's reference, the prior's centre). The issue's "holding those joints at
    the prior's mean, with every visible joint exact, already costs about 7.6 deg".
mean-pose
    no solve: the training mean pose at the truth's root position and heading, the same at
    every frame: what a model that ignored the limb markers would score. The root keeps the
    truth's whole orientation, tilt included (the root is not in the angle error).

Per clip it also splits the root's tilt error (the pelvis's rotation after the heading, the
model's ``y[0:2]``) into its mean over the clip (``tilt_bias_deg``, the norm of the mean
signed error) and what varies about that mean (``tilt_spread_deg``), and records the truth's
and each solve's mean pitch (the tilt about the heading frame's X axis): a constant offset is
a property of the subject (how the root's axes sit in its pelvis), which the training subjects
do not share and joint centres do not show.

Own data: for a held-out subject with at least `MIN_OWN_FRAMES` frames left over once the
test clips' spans are set aside (CMU 131 here), live and offline again with a model trained on
every clip but those spans (``live-own-data``, ``offline-own-data``): does the performer's
own capture help?

Last, the spread of walking styles: the pairwise distance between the held-out subjects' mean
walking poses (chordal mean of each joint's local rotation over all their walks; geodesic,
mean over the non-root joints), as the skeletons give them (``raw``) and with each subject's
rest-pose differences absorbed into the rotations (``common_rest``: each joint's frame turned
by the least rotation that takes the first subject's rest direction of its bone to its own,
``R'_j = Q_parent^T R_j Q_j``), which would remove what is skeleton geometry and keep what is
style.

    .venv/bin/python -m bench.live.bench_live_bounds [--quick] [--shared ../shared/mocap]
        [--out bench/results/live_bounds.json] [--control-energy E --components K --ridge R]

Writes the JSON, a .txt with the markdown table for BENCHMARKS.md, and a .png of the angle
error per joint.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.live.bench_live import (MIN_CLIP, QUICK_FRAMES, DEFAULT_MAX_FRAMES, held_out_clips,
                              held_out_sources)
from bench.live.live_markers import MARKER_SETS, BLACKOUT_JOINT, marker_tracks, markers_below
from bench.live.live_scores import observable_joints, score
from bench.live.live_solves import FPS, OFFLINE_SETTINGS, marker_constraints, solve
from bench.common import (add_training_arguments, bench_arguments, command_line,
                          print_summary, summarise_weighted, training_settings, write_report)
from runtime.types.marker_set import load_marker_set
from runtime.offline.training import load_clips, train_from_clips
from solver.constraints import BoneOrientation
from solver.rotations import (chordal_mean, geodesic_angle, heading_tilt_from_matrix,
                              matrix_from_rotvec)
from solver.pose import TILT_AXES
from solver.skeleton import Motion
from solver.synthesis import build_setup, minimise, motion_from_variables, output_layout

METHODS = ("live", "offline", "offline-true-root", "truth-unseen-at-mean", "mean-pose")
OWN_DATA_METHODS = ("live-own-data", "offline-own-data")
#: A held-out subject's frames outside the test clips needed for the own-data rows.
MIN_OWN_FRAMES = 1000
#: Weight (1/rad^2) of the true root orientation in ``offline-true-root``: 100x the default
#: orientation weight, so the root follows the truth to well under a degree.
ROOT_WEIGHT = 1e5
METRICS = ("cm", "deg", "deg_obs", "tilt_bias_deg", "tilt_spread_deg", "tilt_pitch_deg",
           "truth_tilt_pitch_deg")
WEIGHTS = {m: "frames" for m in METRICS}


def solve_true_root(model, skeleton, marker_set, markers, truth) -> Motion:
    cs = marker_constraints(marker_set, markers)
    body_root = output_layout(model, skeleton).body_root
    root = BoneOrientation(body_root, np.arange(truth.num_frames), truth.rot_local[:, body_root],
                           ROOT_WEIGHT)
    setup, v0 = build_setup(model, skeleton, replace(cs, orientations=(root,)),
                            OFFLINE_SETTINGS.prior)
    v, _, _, _ = minimise(setup, v0, OFFLINE_SETTINGS)
    return motion_from_variables(setup, v)


def unseen_at_mean(layout, truth, unseen: np.ndarray) -> Motion:
    rot = truth.rot_local.copy()
    rot[:, unseen] = layout.reference_rot[unseen]
    return Motion(truth.skeleton, rot, truth.pos_local_m, truth.fps)


def mean_pose(layout, truth) -> Motion:
    rot = np.broadcast_to(layout.reference_rot, truth.rot_local.shape).copy()
    rot[:, 0] = truth.rot_local[:, 0]
    return Motion(truth.skeleton, rot, truth.pos_local_m, truth.fps)


def tilt_scores(motion, truth) -> dict:
    _, tilt = heading_tilt_from_matrix(motion.rot_local[:, 0])
    _, tilt_true = heading_tilt_from_matrix(truth.rot_local[:, 0])
    err = np.degrees(tilt - tilt_true)[:, list(TILT_AXES)]
    bias = err.mean(axis=0)
    pitch = TILT_AXES[0]                     # about the heading frame's X axis
    return {"tilt_bias_deg": float(np.linalg.norm(bias)),
            "tilt_spread_deg": float(np.linalg.norm(err - bias, axis=1).mean()),
            "tilt_pitch_deg": float(np.degrees(tilt[:, pitch]).mean()),
            "truth_tilt_pitch_deg": float(np.degrees(tilt_true[:, pitch]).mean())}


def clip_rows(model, truth, about: dict, methods=METHODS, own_model=None) -> list[dict]:
    """One row per method; the own-data methods run on ``own_model``."""
    skeleton = truth.skeleton
    layout = output_layout(model, skeleton)
    marker_set = load_marker_set(MARKER_SETS["six"], skeleton)
    moving = np.flatnonzero(layout.modelled)
    observable = observable_joints(layout, marker_set)
    unseen = np.setdiff1d(moving, observable)
    hand = markers_below(skeleton, marker_set, BLACKOUT_JOINT)
    markers = marker_tracks(truth, marker_set)
    rows = []
    for method in methods:
        if method in OWN_DATA_METHODS:
            motion, _, _ = solve(method.removesuffix("-own-data"), own_model, skeleton, marker_set,
                              markers)
        elif method in ("live", "offline"):
            motion, _, _ = solve(method, model, skeleton, marker_set, markers)
        elif method == "offline-true-root":
            motion = solve_true_root(model, skeleton, marker_set, markers, truth)
        elif method == "truth-unseen-at-mean":
            motion = unseen_at_mean(layout, truth, unseen)
        else:
            motion = mean_pose(layout, truth)
        s = score(motion, truth, marker_set, markers, markers, hand, moving, observable)
        per_joint = np.degrees(geodesic_angle(motion.rot_local, truth.rot_local)).mean(axis=0)
        rows.append({**about, "method": method, "frames": s["frames"], "cm": s["cm"],
                     "deg": s["deg"], "deg_obs": s["deg_obs"], **tilt_scores(motion, truth),
                     "deg_per_joint": dict(zip((skeleton.names[j] for j in moving),
                                               per_joint[moving].round(2).tolist())),
                     "observable": [skeleton.names[j] for j in observable]})
    print(f"{about['subject']} {about['clip']}: " + ", ".join(
        f"{r['method']} {r['cm']:.2f} cm {r['deg']:.1f}° (obs {r['deg_obs']:.1f}°)"
        for r in rows), flush=True)
    return rows


def plot_per_joint(rows: list[dict], path: Path) -> None:
    """Mean angle error per moving joint (frames-weighted over all clips) of the plotted
    methods, observable joints marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ("live", "offline-true-root", "mean-pose", "truth-unseen-at-mean")
    joints = list(rows[0]["deg_per_joint"])
    observable = set(rows[0]["observable"])
    fig, ax = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(shown)
    for i, method in enumerate(shown):
        sel = [r for r in rows if r["method"] == method]
        w = np.array([r["frames"] for r in sel], float)
        mean = np.array([[r["deg_per_joint"][j] for j in joints] for r in sel]).T @ w / w.sum()
        ax.bar(np.arange(len(joints)) + (i - (len(shown) - 1) / 2) * width, mean, width,
               label=method)
    ax.set_xticks(np.arange(len(joints)),
                  [f"{j} *" if j in observable else j for j in joints], rotation=60,
                  ha="right", fontsize=8)
    ax.set_ylabel("angle error, ° per frame")
    ax.set_title("Six clean joint-centre markers, held-out walks: where the angle error is "
                 "(* a joint whose rotation moves a marker)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def least_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation by the smallest angle that takes direction a to direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    sine = np.linalg.norm(axis)
    if sine < 1e-12:
        return np.eye(3)
    return matrix_from_rotvec(axis / sine * np.arctan2(sine, a @ b))


def to_common_rest(rot_local: np.ndarray, skeleton, reference) -> np.ndarray:
    """Local rotations (T, J, 3, 3) re-expressed on the reference skeleton's rest directions
    (module docstring)."""
    turn = np.repeat(np.eye(3)[None], skeleton.num_joints, axis=0)
    for j in range(skeleton.num_joints):
        bones = [c for c in skeleton.children(j) if np.linalg.norm(reference.offsets_m[c]) > 0]
        if bones:
            turn[j] = least_rotation(reference.offsets_m[bones[0]], skeleton.offsets_m[bones[0]])
    out = rot_local.copy()
    for j in range(1, skeleton.num_joints):
        out[:, j] = turn[skeleton.parents[j]].T @ rot_local[:, j] @ turn[j]
    return out


def walking_style_spread(clips, subjects) -> dict:
    """Mean pairwise distance (degrees per non-root joint) of the subjects' mean walking poses,
    raw and on a common rest pose, and the raw figure per joint."""
    walks = {s: [c.motion for c in clips if c.subject == s and c.path.parent.name == "walk"]
             for s in subjects}
    reference = walks[subjects[0]][0].skeleton
    means = {}
    for s, motions in walks.items():
        rot = np.concatenate([m.rot_local for m in motions])
        common = to_common_rest(rot, motions[0].skeleton, reference)
        means[s] = (chordal_mean(rot, axis=0), chordal_mean(common, axis=0))
    pairs = [(a, b) for i, a in enumerate(subjects) for b in subjects[i + 1:]]
    raw = np.array([np.degrees(geodesic_angle(means[a][0], means[b][0])) for a, b in pairs])
    common = np.array([np.degrees(geodesic_angle(means[a][1], means[b][1])) for a, b in pairs])
    return {"raw_deg": float(raw[:, 1:].mean()), "common_rest_deg": float(common[:, 1:].mean()),
            "raw_per_joint_deg": dict(zip(reference.names[1:], raw[:, 1:].mean(0).round(1)
                                          .tolist()))}


def markdown(summary, held_out, spread, command) -> str:
    def at(subject, method):
        return next(s for s in summary if s["subject"] == subject and s["method"] == method)

    lines = [f"Command: `{command}`", "",
             "| method | joint position | angle, moving joints | angle, observable joints "
             "| root tilt: constant part / varying part |",
             "|---|---|---|---|---|"]
    for m in METHODS:
        s = at("all", m)
        lines.append(f"| {m} | {s['cm']:.2f} cm | {s['deg']:.1f}° | {s['deg_obs']:.1f}° "
                     f"| {s['tilt_bias_deg']:.1f}° / {s['tilt_spread_deg']:.1f}° |")
    lines += ["", "Mean pitch of the pelvis (its tilt about the heading frame's X axis), per "
                  "held-out subject:", "",
              "| subject | truth | live | offline |", "|---|---|---|---|"]
    for subject in held_out:
        lines.append(f"| {subject} | {at(subject, 'live')['truth_tilt_pitch_deg']:+.1f}° "
                     f"| {at(subject, 'live')['tilt_pitch_deg']:+.1f}° "
                     f"| {at(subject, 'offline')['tilt_pitch_deg']:+.1f}° |")
    own = [s for s in held_out
           if any(r["subject"] == s and r["method"] in OWN_DATA_METHODS for r in summary)]
    if own:
        lines += ["", "With the subject's own other takes in the training data (the subjects that "
                      f"have {MIN_OWN_FRAMES} frames or more of them: {', '.join(own)}), against "
                      "the same subjects' rows without:", "",
                  "| subject | live | live, own data | offline | offline, own data |",
                  "|---|---|---|---|---|"]
        for subject in ["own"] + own:
            cells = [f"{at(subject, m)['cm']:.2f} cm / {at(subject, m)['deg']:.1f}°"
                     for m in ("live", "live-own-data", "offline", "offline-own-data")]
            name = "these subjects" if subject == "own" else subject
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    widest = sorted(spread["raw_per_joint_deg"].items(), key=lambda kv: -kv[1])[:4]
    lines += ["", f"Held-out subjects' mean walking poses, pairwise: {spread['raw_deg']:.1f}° per "
                  f"joint as the skeletons give them (widest: "
                  + ", ".join(f"{n} {v:.0f}°" for n, v in widest)
                  + f"), {spread['common_rest_deg']:.1f}° on a common rest pose."]
    return "\n".join(lines) + "\n"


def extra_arguments(parser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help=f"one subject, {QUICK_FRAMES} frames (smoke run)")
    add_training_arguments(parser)


def main() -> None:
    args = bench_arguments(__doc__, "live_bounds", extra_arguments)
    started = time.perf_counter()
    max_frames = QUICK_FRAMES if args.quick else DEFAULT_MAX_FRAMES
    clips = load_clips([Path(args.shared) / "body" / "cmu31"], FPS, quiet=True)
    held_out = sorted({c.subject for c in clips if c.path.parent.name == "walk"
                       and c.motion.num_frames >= MIN_CLIP})[:1 if args.quick else None]
    rows = []
    with threadpool_limits(limits=1):
        for subject in held_out:
            model = train_from_clips([c for c in clips if c.subject != subject],
                                     training_settings(args), quiet=True)
            tests = [c for c, _ in held_out_sources(clips, subject, "walk", max_frames)]
            own = [c for c in clips if c.subject == subject and c not in tests]
            own_model, methods = None, METHODS
            if sum(c.motion.num_frames for c in own) >= MIN_OWN_FRAMES:
                own_model = train_from_clips([c for c in clips if c not in tests],
                                             training_settings(args), quiet=True)
                methods = METHODS + OWN_DATA_METHODS
            for name, truth in held_out_clips(clips, subject, "walk", max_frames):
                rows += clip_rows(model, truth, {"subject": subject, "clip": name}, methods,
                                  own_model)
    summary = summarise_weighted(rows, {"subject": ["all"] + held_out,
                                        "method": list(METHODS + OWN_DATA_METHODS)},
                                 METRICS, WEIGHTS)
    with_own = {r["subject"] for r in rows if r["method"] in OWN_DATA_METHODS}
    summary += [{**s, "subject": "own"} for s in summarise_weighted(
        [r for r in rows if r["subject"] in with_own], {"subject": ["all"],
         "method": ["live", "offline", *OWN_DATA_METHODS]}, METRICS, WEIGHTS)]
    print_summary(summary)
    command = command_line()
    spread = walking_style_spread(clips, held_out)
    text = markdown(summary, held_out, spread, command)
    write_report(args.out, {"held_out": held_out,
                            "training_settings": training_settings(args).__dict__,
                            "root_weight": ROOT_WEIGHT, "walking_style_spread": spread,
                            "summary": summary, "rows": rows,
                            "seconds": time.perf_counter() - started})
    args.out.with_suffix(".txt").write_text(text)
    plot_per_joint(rows, args.out.with_suffix(".png"))
    print(text)


if __name__ == "__main__":
    main()
