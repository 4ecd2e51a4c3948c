"""Priors from different databases (paper §6.3), and a retargeting example (paper §5.3, Eq. 16).

    .venv/bin/python -m bench.offline.bench_database [--shared ../shared/mocap]
        [--out bench/results/database.json]

Database: the same walking constraints (6 keys and the toes' contacts over the held-out walks
of bench_keyframes) solved with priors learned from walking, running, jumping (jump + hop) and
all CMU-skeleton data, always without the held-out subject.

Retargeting: the feet of a CMU 05 walk (the source) drive the skeleton of HDM05 actor bk
(other bone lengths): foot trajectories scaled by the leg-length ratio, the source's root
height scaled likewise, the toes planted over the source's toe contacts, and the retargeting
term (Eq. 16) to the source's pose; reported: the
feet's distance to their targets, how far the toes travel during the source's toe contacts
(next to the source's own travel there), and the pose's angle difference to the source.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.offline.bench_keyframes import errors, foot_contacts
from bench.common import bench_arguments, print_summary, summarise, write_report
from runtime.offline.training import load_clips, train_from_clips
from solver.constraints import ConstraintSet, Contact, KeyFrames, PointPosition, Retarget
from solver.kinematics import forward_kinematics
from solver.model import TrainingSettings
from solver.rotations import geodesic_angle
from solver.synthesis import SolverSettings, interpolate_keys, output_layout, synthesise

REPO = Path(__file__).resolve().parents[2]
FPS, WINDOW, KEYS = 30.0, 120, 6
DATABASES = {"walk": ("walk",), "run": ("run",), "jump": ("jump", "hop"), "everything": None}


def database_experiment(clips) -> list[dict]:
    walks = [c for c in clips if c.path.parent.name == "walk" and c.motion.num_frames >= 50]
    rows = []
    for subject in sorted({c.subject for c in walks}):
        tests = [c.motion.frames(0, min(WINDOW, c.motion.num_frames)) for c in walks
                 if c.subject == subject]
        for name, folders in DATABASES.items():
            train = [c for c in clips if c.subject != subject
                     and (folders is None or c.path.parent.name in folders)]
            model = train_from_clips(train, TrainingSettings(), quiet=True)
            for truth in tests:
                joints = np.flatnonzero(output_layout(model, truth.skeleton).modelled)
                t = truth.num_frames
                frames = np.linspace(0, t - 1, KEYS).round().astype(int)
                keys = KeyFrames(frames, truth.rot_local[frames], truth.pos_local_m[frames, 0])
                cs = ConstraintSet(t, FPS, keyframes=keys, contacts=foot_contacts(truth))
                result = synthesise(model, truth.skeleton, cs, SolverSettings())
                rows.append({"subject": subject, "database": name,
                             **errors(result.motion, truth, joints)})
                if name == "everything":
                    interp = interpolate_keys(output_layout(model, truth.skeleton), keys, t, FPS)
                    rows.append({"subject": subject, "database": "(interp)",
                                 **errors(interp, truth, joints)})
        print(f"database: held out {subject}", flush=True)
    return rows


def retargeting(clips) -> dict:
    source = next(c.motion for c in clips if c.subject == "cmu_05").frames(0, WINDOW)
    target_skel = next(c.motion.skeleton for c in clips if c.subject == "hdm05_bk")
    model = train_from_clips([c for c in clips if c.subject not in ("cmu_05", "hdm05_bk")],
                             TrainingSettings(), quiet=True)
    src_skel = source.skeleton
    _, pos = forward_kinematics(src_skel.parents, source.rot_local, source.pos_local_m)

    leg = ["LeftUpLeg", "LeftLeg", "LeftFoot"]
    scale = target_skel.chain_length_m(leg) / src_skel.chain_length_m(leg)
    root = pos[:, 0] * [1.0, scale, 1.0]
    feet = []
    for name in ("LeftFoot", "RightFoot"):
        j = src_skel.index(name)
        target = root + (pos[:, j] - pos[:, 0]) * scale
        feet.append(PointPosition(target_skel.index(name), np.zeros(3), np.arange(WINDOW),
                                  target))
    contacts = tuple(Contact(target_skel.index(src_skel.names[c.joint]), c.offset_m, c.start,
                             c.end) for c in foot_contacts(source))
    cs = ConstraintSet(WINDOW, FPS, positions=tuple(feet), contacts=contacts,
                       retarget=Retarget(source.rot_local, weight=1.0))
    result = synthesise(model, target_skel, cs, SolverSettings())
    motion = result.motion
    _, out = forward_kinematics(target_skel.parents, motion.rot_local, motion.pos_local_m)
    foot_error = np.mean([np.linalg.norm(out[:, c.joint] - c.targets_world_m, axis=1).mean()
                          for c in feet])
    skate, source_skate = [], []
    for c in foot_contacts(source):
        j = target_skel.index(src_skel.names[c.joint])
        skate.append(np.linalg.norm(np.diff(out[c.start:c.end + 1, j], axis=0), axis=1).sum())
        source_skate.append(np.linalg.norm(np.diff(pos[c.start:c.end + 1, c.joint], axis=0),
                                           axis=1).sum())
    joints = np.flatnonzero(output_layout(model, target_skel).modelled)
    pose_diff = np.degrees(geodesic_angle(motion.rot_local[:, joints],
                                          source.rot_local[:, joints])).mean()
    return {"leg_scale": float(scale), "foot_target_cm": float(100 * foot_error),
            "toe_travel_cm_per_contact": float(100 * np.mean(skate)) if skate else None,
            "source_toe_travel_cm_per_contact": (float(100 * np.mean(source_skate))
                                                 if source_skate else None),
            "pose_difference_to_source_deg": float(pose_diff),
            "iterations": result.iterations, "seconds": result.seconds}


def main() -> None:
    args = bench_arguments(__doc__, "database")
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    with threadpool_limits(limits=1):
        rows = database_experiment(clips)
        retarget = retargeting(clips)
    summary = summarise(rows, {"database": list(DATABASES) + ["(interp)"]},
                        tuple(k for k in rows[0] if k.startswith(("deg", "cm"))))
    print_summary(summary)
    print("retargeting:", json.dumps(retarget))
    write_report(args.out, {"summary": summary, "rows": rows,
                                    "retargeting": retarget})


if __name__ == "__main__":
    main()
