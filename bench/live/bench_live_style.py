"""A held-out performer's style as a per-take offset of the pose prior (issue 17, coverage and
the six-marker error): how much it could buy, and how much of it the live solver can learn.

    .venv/bin/python -m bench.live.bench_live_style [--taus 30,100,300] [--out ...]

Six markers at joint centres, clean and damaged (`bench.live.bench_live`'s clips, folds, damage and
scores), the live solver at its defaults, three ways:

base
    the calibrated state density as trained (the pooled density of every training frame);
oracle
    the same density moved by the held-out take's own mean state minus the density's mean:
    the per-take style known exactly (not available to a solver; an upper bound);
estimated (``tau<T>``)
    moved by an estimate of that offset from the frames the solver has committed so far: the
    posterior mean of a per-take offset s ~ N(0, S_b) given their mean state, which is s plus
    the within-take motion with covariance S_w / (count / tau), ``tau`` frames standing for one
    independent one (S_b: the covariance of the training clips' mean states; S_w: the pooled
    covariance of their states about their own means). ``--diagonal`` takes S_b's diagonal.

Writes the per-clip rows and the frame-weighted summaries as JSON.
"""

from __future__ import annotations

import time
import zlib

import numpy as np
from threadpoolctl import threadpool_limits

from bench.live.bench_live import (MARKER_SETS, SEED, held_out_clips, leave_subject_out,
                              walking_subjects)
from bench.common import bench_arguments, write_report
from bench.live.live_markers import BLACKOUT_JOINT, damage, marker_tracks, markers_below
from bench.live.live_scores import observable_joints, score
from bench.live.live_solves import FPS, run_horizon
from runtime.types.marker_set import load_marker_set
from runtime.offline.training import load_clips
from solver.calibration import take_style_covariance
from solver.gmm import GaussianMixture
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.objective import mixture_whitening
from solver.pose import features_from_motion
from solver.synthesis import output_layout

METRICS = ("cm", "deg", "jitter", "coverage", "sigma_unmarked_cm")


class StyledHorizon(RecedingHorizon):
    """The live solver with its pose prior about the training mean plus an offset estimated
    from the committed frames' mean state (module docstring)."""

    def __init__(self, *args, between: np.ndarray, within: np.ndarray, tau: float, **kwargs):
        super().__init__(*args, **kwargs)
        self.between, self.within, self.tau = between, within, tau
        self.prior_mean, _ = self.model.calibration.state_prior.moments()
        self.reset_style()

    def reset_style(self) -> None:
        self.state_sum = np.zeros(self.model.num_states)
        self.count = 0
        self.offset = np.zeros(self.model.num_states)

    def reset(self) -> None:
        super().reset()
        self.reset_style()

    def _commit(self) -> None:
        padding, state = self._padding, self.variables[0, self._states].copy()
        super()._commit()
        if padding:
            return
        self.state_sum += state
        self.count += 1
        deviation = self.state_sum / self.count - self.prior_mean
        self.offset = self.between @ np.linalg.solve(
            self.between + self.within * (self.tau / self.count), deviation)

    def _prior_terms(self, u: np.ndarray) -> dict:
        terms = super()._prior_terms(u)
        if "pose" in terms and self.count:
            x = u[self._num_history:, self._states] - self.offset
            prior = self.model.calibration.state_prior
            weight = self.settings.pose_prior if self.history is not None else 1.0
            whiten, centre = mixture_whitening(prior, prior.responsibilities(x), weight)
            terms["pose"] = (whiten, centre + self.offset)
        return terms


def moved(model, offset: np.ndarray):
    """The model with its state density moved by ``offset`` (dx,)."""
    from dataclasses import replace

    cal = model.calibration
    prior = cal.state_prior
    return replace(model, calibration=replace(cal, state_prior=GaussianMixture(
        prior.weights, prior.means + offset, prior.covariances)))


def take_covariances(model, clips) -> tuple[np.ndarray, np.ndarray]:
    """(S_b, S_w): the covariance of the clips' mean states (frame-weighted) and the pooled
    covariance of their states about their own means, in the model's PCA space (S_b is what
    `pantomap train` stores as the style covariance: `take_style_covariance`)."""
    states = [model.pca.states_from_features(features_from_motion(model.layout, c.motion).y)
              for c in clips]
    frames = sum(len(s) for s in states)
    within = sum((s - s.mean(axis=0)).T @ (s - s.mean(axis=0)) for s in states) / frames
    return take_style_covariance(states), within


def main() -> None:
    def extra(parser):
        parser.add_argument("--taus", default="30,100,300",
                            help="frames per independent frame of the estimated offset")
        parser.add_argument("--diagonal", action="store_true",
                            help="the between-take covariance's diagonal only")

    args = bench_arguments(__doc__, "live_style", extra)
    taus = [float(t) for t in args.taus.split(",") if t]
    modes = ["base", "oracle"] + [f"tau{t:g}" for t in taus]
    started = time.perf_counter()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    held_out = walking_subjects(clips)
    rows = []
    with threadpool_limits(limits=1):
        for subject, model in leave_subject_out(clips, held_out):
            between, within = take_covariances(model, [c for c in clips
                                                       if c.subject != subject])
            if args.diagonal:
                between = np.diag(np.diag(between))
            prior_mean, _ = model.calibration.state_prior.moments()
            for name, truth in held_out_clips(clips, subject, "walk", 300):
                layout = output_layout(model, truth.skeleton)
                truth_states = model.pca.states_from_features(
                    features_from_motion(model.layout, truth).y)
                marker_set = load_marker_set(MARKER_SETS["six"], truth.skeleton)
                observable = observable_joints(layout, marker_set)
                hand = markers_below(truth.skeleton, marker_set, BLACKOUT_JOINT)
                clean = marker_tracks(truth, marker_set)
                rng = np.random.default_rng([SEED, zlib.crc32(f"{name}/six".encode())])
                for inp, markers in (("clean", clean), ("damaged", damage(clean, hand, rng))):
                    for mode in modes:
                        args_h = (truth.skeleton, marker_set.joints, marker_set.offsets_m, FPS,
                                  HorizonSettings())
                        if mode.startswith("tau"):
                            used = model
                            horizon = StyledHorizon(model, *args_h, between=between,
                                                    within=within, tau=float(mode[3:]))
                        else:
                            used = moved(model, truth_states.mean(axis=0) - prior_mean) \
                                if mode == "oracle" else model
                            horizon = RecedingHorizon(used, *args_h)
                        motion, _, sigma = run_horizon(horizon, used, truth.skeleton, markers)
                        r = score(motion, truth, marker_set, markers, clean, hand,
                                  np.flatnonzero(layout.modelled), observable, sigma)
                        rows.append({"subject": subject, "clip": name, "input": inp,
                                     "mode": mode, **{k: r[k] for k in ("frames",) + METRICS}})
                        print(f"{subject} {name} {inp} {mode}: {r['cm']:.2f} cm "
                              f"{r['deg']:.1f} deg, jitter {r['jitter']:.2f}, coverage "
                              f"{r['coverage']:.2f}", flush=True)
    summary = []
    for inp in ("clean", "damaged"):
        for mode in modes:
            sel = [r for r in rows if r["input"] == inp and r["mode"] == mode]
            w = np.array([r["frames"] for r in sel], dtype=float)
            summary.append({"input": inp, "mode": mode, **{
                k: float(np.average([r[k] for r in sel], weights=w)) for k in METRICS}})
            print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in summary[-1].items()))
    write_report(args.out, {"seconds": time.perf_counter() - started, "held_out": held_out,
                            "diagonal": args.diagonal, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
