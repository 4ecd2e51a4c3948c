"""`pantomap demo`: the main job on the bundled default.

For now (the live loop comes later): train the default model on the bundled subset
(`recordings/mocap`), write it, cross-validate it leave-one-subject-out at the paper's order
m = 3, and score it on the bundled take of a subject it never saw (`recordings/takes`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from runtime.training import crossval_table, load_clips, model_summary, train_from_clips
from solver.crossval import crossvalidate, reconstruction_errors
from solver.files import atomic_write_text
from solver.model import TrainingSettings
from solver.model_file import save_model

REPO_ROOT = Path(__file__).resolve().parents[1]
BUNDLED_TRAINING = REPO_ROOT / "recordings" / "mocap"
BUNDLED_TAKES = REPO_ROOT / "recordings" / "takes"
DEMO_ORDERS = (3,)


def run_demo(out_dir: Path, quiet: bool = False) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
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
    return 0
