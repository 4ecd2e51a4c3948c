"""`pantomap demo`: the main job on the bundled default.

The live demo: the bundled default model (`runtime/data/default_model.npz`) replays the bundled
six-marker recording of a performer it never saw (`recordings/takes/cmu_05_01_six.npz`) through
the live loop in real time, streams VMC to 127.0.0.1, writes the BVH and the statistics, and
scores the result against the take's ground truth (`recordings/takes/cmu_05_01.bvh`).

With ``--train``, first the training job: train a model on the bundled subset
(`recordings/mocap`), write it, cross-validate it leave-one-subject-out at the paper's order
m = 3, and score it on the held-out take.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from runtime.offline.training import crossval_table, load_clips, model_summary, train_from_clips
from solver.crossval import crossvalidate, reconstruction_errors
from solver.files import atomic_write_text
from solver.model import TrainingSettings
from solver.model_file import save_model

REPO_ROOT = Path(__file__).resolve().parents[2]
BUNDLED_TRAINING = REPO_ROOT / "recordings" / "mocap"
BUNDLED_TAKES = REPO_ROOT / "recordings" / "takes"
DEFAULT_MODEL = REPO_ROOT / "runtime" / "data" / "default_model.npz"


def load_model_or_default(model_path: Path | None):
    """The model file ``model_path``, or the bundled `DEFAULT_MODEL` for None (a command's
    optional ``--model``)."""
    from solver.model_file import load_model

    return load_model(DEFAULT_MODEL if model_path is None else model_path)
DEMO_TAKE = BUNDLED_TAKES / "cmu_05_01.bvh"
DEMO_RECORDING = BUNDLED_TAKES / "cmu_05_01_six.npz"
DEMO_MARKERS = REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml"
DEMO_VMC = "vmc://127.0.0.1:39539"
DEMO_ORDERS = (3,)


def run_demo(out_dir: Path, quiet: bool = False, train: bool = False) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    if train:
        run_training_demo(out_dir, quiet)
    return run_live_demo(out_dir, quiet)


def run_live_demo(out_dir: Path, quiet: bool = False) -> int:
    from runtime.formats.bvh import load_bvh_motion
    from runtime.live.session import run_live
    from solver.kinematics import forward_kinematics
    from solver.rotations import geodesic_angle

    bvh, stats = out_dir / "live.bvh", out_dir / "live_stats.json"
    print(f"live: replaying {DEMO_RECORDING.relative_to(REPO_ROOT)} in real time, streaming "
          f"VMC to {DEMO_VMC.removeprefix('vmc://')}")
    report = run_live(DEFAULT_MODEL, DEMO_TAKE, DEMO_MARKERS, f"replay:{DEMO_RECORDING}",
                      pace="realtime", record=bvh, stats=stats, quiet=True, sinks=[DEMO_VMC])
    solved, _, _ = load_bvh_motion(bvh)
    truth, _, _ = load_bvh_motion(DEMO_TAKE)
    skel = truth.skeleton
    n = min(solved.num_frames, truth.num_frames)
    _, p_solved = forward_kinematics(skel.parents, solved.rot_local[:n], solved.pos_local_m[:n])
    _, p_truth = forward_kinematics(skel.parents, truth.rot_local[:n], truth.pos_local_m[:n])
    cm = 100 * float(np.linalg.norm(p_solved - p_truth, axis=-1).mean())
    moving = np.ptp(np.degrees(geodesic_angle(truth.rot_local, truth.rot_local[:1])), axis=0) > 1
    moving[0] = False
    deg = float(np.degrees(geodesic_angle(solved.rot_local[:n], truth.rot_local[:n]))[
        :, moving].mean())
    s, vmc = report["solve_ms"], report.get("sinks", {}).get(DEMO_VMC, {})
    print(f"live: {report['frames_out']} of {report['frames_in']} frames solved "
          f"({report['dropped']} dropped, {report['dropped_late']} late), "
          f"{vmc.get('frames_sent', 0)} VMC bundles sent"
          f"{' (no receiver was listening)' if vmc.get('outages') else ''}\n"
          f"      solve p50 {s['p50']:.1f} ms, p90 {s['p90']:.1f} ms, p99 {s['p99']:.1f} ms; "
          f"latency p50 {report['latency_ms']['p50']:.1f} ms\n"
          f"      against the ground truth: {cm:.2f} cm/joint, {deg:.1f} deg/joint over the "
          f"{int(moving.sum())} moving joints (six markers cannot see fingers, toes or twist)\n"
          f"      wrote {bvh} and {stats}")
    return 0


def run_training_demo(out_dir: Path, quiet: bool = False) -> None:
    settings = TrainingSettings()
    clips = load_clips([BUNDLED_TRAINING], settings.fps, quiet=quiet)
    model = train_from_clips(clips, settings, quiet=quiet)
    model_path = out_dir / "default_model.npz"
    save_model(model_path, model)
    print(model_summary(model))
    print(f"wrote {model_path}")

    report = crossvalidate([c.motion for c in clips], [c.subject for c in clips], DEMO_ORDERS,
                           settings)
    atomic_write_text(out_dir / "crossval.json", json.dumps(report, indent=1) + "\n")
    print(crossval_table(report, DEMO_ORDERS))

    takes = load_clips([BUNDLED_TAKES], settings.fps, quiet=True)
    basis = model.dynamics.control_basis
    projector = (basis @ basis.T)[None]
    frames = np.array([c.motion.num_frames for c in takes])
    errors = np.array([np.concatenate(reconstruction_errors(
        model.layout, model.pca, model.dynamics.transition, c.motion, projector))
        for c in takes])
    deg, cm = frames @ errors / frames.sum()
    print(f"held-out take ({', '.join(sorted({c.path.name for c in takes}))}, "
          f"{frames.sum()} frames of a subject the model never saw), reconstructed by the "
          f"model (m={model.dynamics.order}, du={model.num_controls}): {deg:.2f} "
          f"deg/joint/frame, {cm:.2f} cm/joint")
