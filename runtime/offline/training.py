"""`pantomap train` and `pantomap crossval`: load clips, learn, report."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from runtime.offline.dataset import (Clip, check_same_joint_tree, collect_motion_files,
                             load_clips_of_file,
                             mean_skeleton, training_digest)
from solver.crossval import crossvalidate
from solver.errors import InputError
from solver.files import atomic_write, atomic_write_text
from solver.model import TRAINING_STAGES, StatisticalModel, TrainingSettings, train_model
from solver.model_file import save_model
from solver.pose import features_from_motion, layout_from_motions


def _ticker(bar: tqdm):
    """A progress callback that advances a bar by one step and shows what just finished."""
    def tick(what: str) -> None:
        bar.set_postfix_str(what)
        bar.update(1)
    return tick


def load_clips(data: Sequence[str | Path], fps: float, asf: Path | None = None,
               quiet: bool = False) -> list[Clip]:
    files = collect_motion_files(data)
    clips = [clip for path in tqdm(files, desc="loading", unit="file", disable=quiet)
             for clip in load_clips_of_file(path, fps, asf)]
    check_same_joint_tree(clips)
    return clips


#: A body model's transition is scaled to at most this spectral radius before its densities
#: are calibrated (`TrainingSettings.max_spectral_radius`): the live solver runs it open-ended,
#: where a growing learned mode (1.21 per frame in the finger and thumb channels of the
#: default model) would carry the joints no marker pins off without bound.
BODY_MAX_SPECTRAL_RADIUS = 1.0


def train_from_clips(clips: Sequence[Clip], settings: TrainingSettings,
                     quiet: bool = False) -> StatisticalModel:
    if settings.max_spectral_radius is None:
        settings = replace(settings, max_spectral_radius=BODY_MAX_SPECTRAL_RADIUS)
    motions = [c.motion for c in clips]
    layout = layout_from_motions(motions)
    layout = replace(layout, skeleton=mean_skeleton(clips))
    poses = [features_from_motion(layout, m) for m in motions]
    info = {
        "files": sorted({c.path.name for c in clips}),
        "clips": len(clips),
        "digest_sha256": training_digest(sorted({c.path for c in clips})),
        "frames": int(sum(m.num_frames for m in motions)),
        "subjects": sorted({c.subject for c in clips}),
        "settings": settings.__dict__,
    }
    with tqdm(total=len(TRAINING_STAGES), desc="training", unit="stage", disable=quiet) as bar:
        return train_model(layout, [p.y for p in poses], settings, info, progress=_ticker(bar),
                           clip_subjects=[c.subject for c in clips],
                           clip_roots=[np.concatenate([p.root_pos_world_m, p.heading_rad[:, None]],
                                                      axis=1) for p in poses])


def model_summary(model: StatisticalModel) -> str:
    pca = model.pca
    kept = float(np.sum(pca.variances[:model.num_states]) / np.sum(pca.variances))
    t = model.training
    return (f"model: {t.get('frames', '?')} frames at {model.fps:g} fps from "
            f"{len(t.get('files', []))} files, subjects {', '.join(t.get('subjects', []))}\n"
            f"  {'point' if hasattr(model.layout, 'neutral_head_m') else 'pose'} features "
            f"dy={pca.basis.shape[0]}, states dx={model.num_states} "
            f"({100 * kept:.2f}% variance), order m={model.dynamics.order}, "
            f"controls du={model.num_controls}, mixture components K="
            f"{model.control_prior.num_components}\n" + calibration_summary(model))


def calibration_summary(model: StatisticalModel) -> str:
    """What the leave-subject-out calibration chose (`solver.calibration`)."""
    cal = model.calibration
    if not cal.report.get("calibrated"):
        return f"  not calibrated ({cal.report.get('why', '?')}): ridge {cal.ridge:g}, " \
               "temperatures 1"
    text = (f"  calibrated leave-subject-out over {len(cal.report['subjects'])} subjects: "
            f"dynamics ridge {cal.ridge:g} frames; innovation density "
            f"{cal.report['innovation_components']} components, shrinkage "
            f"{cal.report['innovation_shrinkage']:g}, temperature "
            f"{cal.innovation_temperature:.3g}; state density "
            f"{cal.report['state_components']} components, shrinkage "
            f"{cal.report['state_shrinkage']:g}, temperature {cal.state_temperature:.3g}")
    if cal.root_acceleration_sigma is not None:
        s = cal.root_acceleration_sigma
        text += (f"\n  root acceleration sigma {1000 * s[0]:.2f} {1000 * s[1]:.2f} "
                 f"{1000 * s[2]:.2f} mm/frame^2, heading {np.degrees(s[3]):.2f} deg/frame^2")
    if cal.style_covariance is not None:
        share = np.trace(cal.style_covariance) / np.sum(model.pca.variances[:model.num_states])
        text += (f"\n  a take's own mean pose: its spread over the training clips is "
                 f"{100 * share:.0f} % of the states' variance (in the posterior uncertainty)")
    return text


def run_train(data, out: Path, settings: TrainingSettings, asf: Path | None = None,
              quiet: bool = False) -> StatisticalModel:
    """Train a body model from BVH/AMC, or a point model (`runtime.offline.point_training`) when
    DATA names point files (C3D, marker CSV)."""
    from runtime.offline.point_training import collect_point_files, is_point_data, train_point_model
    start = time.perf_counter()
    try:
        if is_point_data(data):
            with tqdm(total=len(TRAINING_STAGES), desc="training", unit="stage",
                      disable=quiet) as bar:
                model = train_point_model(collect_point_files(data), settings,
                                          progress=_ticker(bar))
        else:
            model = train_from_clips(load_clips(data, settings.fps, asf, quiet), settings,
                                     quiet)
    except InputError:
        raise
    except (ValueError, np.linalg.LinAlgError) as exc:    # the data cannot give this model
        what = str(data[0]) if len(data) == 1 else f"the {len(data)} training inputs"
        raise InputError(what, f"cannot train a model with these settings: {exc}") from None
    save_model(out, model)
    if "fewer_components" in model.training:
        print(f"train: {model.training['fewer_components']}")
    print(model_summary(model))
    print(f"wrote {out} in {time.perf_counter() - start:.1f} s")
    return model


def crossval_table(report: dict, orders: Sequence[int]) -> str:
    """The Figure 2 numbers as text: one row per order, columns for a few du values."""
    results = report["results"]
    dx = report["dx"]
    shown = sorted({0, 1, 2, 4, 8, 16, dx} & set(range(dx + 1)))
    lines = [f"leave-one-subject-out reconstruction error (deg/joint/frame | cm), dx={dx}",
             "order " + "".join(f"{'du=' + str(d):>16}" for d in shown)]
    for m in orders:
        cells = {r["controls"]: r for r in results if r["order"] == m}
        lines.append(f"{m:>5} " + "".join(
            f"{cells[d]['error_deg']:>8.2f}|{cells[d]['error_cm']:<7.2f}" for d in shown))
    return "\n".join(lines)


#: The panels of a body model's Figure 2: (result field, axis label).
BODY_FIG2_PANELS = (("error_deg", "degrees / joint / frame"), ("error_cm", "cm / joint / frame"))


def plot_crossval(report: dict, orders: Sequence[int], path: Path, title: str,
                  panels: Sequence[tuple[str, str]] = BODY_FIG2_PANELS) -> None:
    """Figure 2 as a PNG: one panel per (result field, axis label) of ``panels``, error
    against du, one line per order of ``orders``; ``report`` as `solver.crossval` returns it
    (a point model's has ``error_mm``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    axes = axes[0]
    for m in orders:
        rows = sorted((r for r in report["results"] if r["order"] == m),
                      key=lambda r: r["controls"])
        du = [r["controls"] for r in rows]
        for ax, (field, _) in zip(axes, panels):
            ax.plot(du, [r[field] for r in rows], marker=".", label=f"m={m}")
    for ax, (_, unit) in zip(axes, panels):
        ax.set_xlabel("control dimensions du")
        ax.set_ylabel(unit)
        ax.set_ylim(bottom=0)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"{title} (dx={report['dx']})")
    fig.tight_layout()

    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)


def run_crossval(data, settings: TrainingSettings, orders: Sequence[int], json_out: Path,
                 plot: Path | None = None, asf: Path | None = None, quiet: bool = False
                 ) -> dict:
    clips = load_clips(data, settings.fps, asf, quiet)
    subjects = [c.subject for c in clips]
    folds = len(set(subjects)) * len(orders)
    with tqdm(total=folds, desc="cross-validation", unit="fold", disable=quiet) as bar:
        report = crossvalidate([c.motion for c in clips], subjects, orders, settings,
                               _ticker(bar))
    report["subjects"] = sorted(set(subjects))
    report["frames"] = int(sum(c.motion.num_frames for c in clips))
    atomic_write_text(json_out, json.dumps(report, indent=1) + "\n")
    if plot is not None:
        plot_crossval(report, orders, plot, f"{len(clips)} clips, "
                      f"{len(set(subjects))} subjects")
    print(crossval_table(report, orders))
    return report
