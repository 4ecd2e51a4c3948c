"""Key trajectories (paper Fig. 1/8): the root, both hands and both feet of held-out jumps,
MAP against trajectory IK (ik) and PCA-space IK (pca-ik) on the same constraints.

    .venv/bin/python -m bench.offline.bench_trajectories [--shared ../shared/mocap]
        [--out bench/results/trajectories.json]

Leave-subject-out over the CMU-skeleton jump and hop takes (HDM05 bd/bk/dg two-legged hops,
CMU 131): a model is trained on every other subject's data (all behaviours), and each held-out
take is synthesised from the world trajectories of its five points, then again with the hands'
targets raised by 10 cm over the middle third of the take ("the hands adjusted at the top of
the jump"): for that variant the error is measured against the unadjusted take outside the
adjusted frames, and the hands' distance to their new targets inside them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, print_summary, summarise, write_report
from runtime.offline.training import load_clips, train_from_clips
from solver.baselines import smoothness_model
from solver.constraints import ConstraintSet, PointPosition
from solver.kinematics import forward_kinematics
from solver.model import TrainingSettings
from solver.rotations import geodesic_angle
from solver.synthesis import SolverSettings, output_layout, synthesise

REPO = Path(__file__).resolve().parents[2]
FPS = 30.0
POINTS = ("Hips", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
HAND_RAISE_M = 0.10


def trajectories(truth, raise_hands: bool) -> tuple[ConstraintSet, np.ndarray]:
    skel = truth.skeleton
    _, pos = forward_kinematics(skel.parents, truth.rot_local, truth.pos_local_m)
    t = truth.num_frames
    middle = np.arange(t // 3, 2 * t // 3)
    out = []
    for name in POINTS:
        j = skel.index(name)
        target = pos[:, j].copy()
        if raise_hands and "Hand" in name:
            target[middle, 1] += HAND_RAISE_M
        out.append(PointPosition(j, np.zeros(3), np.arange(t), target))
    return ConstraintSet(t, FPS, positions=tuple(out)), middle


def score(motion, truth, joints, cs, frames) -> dict:
    parents = truth.skeleton.parents
    _, p0 = forward_kinematics(parents, motion.rot_local, motion.pos_local_m)
    _, p1 = forward_kinematics(parents, truth.rot_local, truth.pos_local_m)
    angle = np.degrees(geodesic_angle(motion.rot_local[frames][:, joints],
                                      truth.rot_local[frames][:, joints]))
    residual = np.mean([np.linalg.norm(p0[c.frames, c.joint] - c.targets_world_m, axis=1).mean()
                        for c in cs.positions])
    return {"deg": float(angle.mean()),
            "cm": float(100 * np.linalg.norm(p0[frames] - p1[frames], axis=-1).mean()),
            "target_cm": float(100 * residual)}


def main() -> None:
    args = bench_arguments(__doc__, "trajectories")
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    jumps = [c for c in clips if c.path.parent.name in ("jump", "hop")]
    rows = []
    with threadpool_limits(limits=1):
        for subject in sorted({c.subject for c in jumps}):
            model = train_from_clips([c for c in clips if c.subject != subject],
                                     TrainingSettings(), quiet=True)
            methods = {"map": model, "ik": smoothness_model(model, "pose"),
                       "pca-ik": smoothness_model(model, "pca")}
            for clip in [c for c in jumps if c.subject == subject]:
                truth = clip.motion
                joints = np.flatnonzero(output_layout(model, truth.skeleton).modelled)
                for variant in ("trajectories", "hands raised"):
                    cs, middle = trajectories(truth, variant == "hands raised")
                    frames = (np.arange(truth.num_frames) if variant == "trajectories" else
                              np.setdiff1d(np.arange(truth.num_frames), middle))
                    for method, solver_model in methods.items():
                        start = time.perf_counter()
                        result = synthesise(solver_model, truth.skeleton, cs, SolverSettings())
                        rows.append({"subject": subject, "clip": clip.path.name,
                                     "variant": variant, "method": method,
                                     "seconds": time.perf_counter() - start,
                                     "iterations": result.iterations,
                                     **score(result.motion, truth, joints, cs, frames)})
            print(f"held out {subject}", flush=True)
    summary = summarise(rows, {"variant": ["trajectories", "hands raised"],
                               "method": ["map", "ik", "pca-ik"]},
                        ("deg", "cm", "target_cm", "seconds", "iterations"))
    print_summary(summary)
    write_report(args.out, {"summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
