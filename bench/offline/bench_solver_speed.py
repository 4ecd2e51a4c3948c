"""The offline solver's speed on its target case (4 s at 30 fps, 6 key frames), against
`scipy.optimize.least_squares` on the same residuals and Jacobians, and its convergence from
three initial guesses (paper Fig. 4).

    .venv/bin/python -m bench.offline.bench_solver_speed [--out bench/results/solver_speed.json]
        [--plot bench/results/convergence.png]

The model is trained on the bundled subset with one mixture component, so the objective has
no responsibilities to update and both solvers minimise exactly the same sum of squares. The
held-out take (CMU 05_01, a subject the model never saw) gives the keys and foot contacts.
One BLAS thread.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.formats.bvh import load_bvh_motion
from runtime.offline.training import load_clips, train_from_clips
from solver.constraints import ConstraintSet, Contact, KeyFrames
from solver.model import TrainingSettings
from solver.objective import majoriser_at
from solver.synthesis import (SolverSettings, build_setup, minimise, residual_groups)

REPO = Path(__file__).resolve().parents[2]
FRAMES, FPS, KEYS = 120, 30.0, 6


def problem():
    model = train_from_clips(load_clips([REPO / "recordings" / "mocap"], FPS, quiet=True),
                             TrainingSettings(num_components=1), quiet=True)
    truth, _, _ = load_bvh_motion(REPO / "recordings" / "takes" / "cmu_05_01.bvh")
    truth = truth.frames(0, FRAMES)
    frames = np.linspace(0, FRAMES - 1, KEYS).round().astype(int)
    keys = KeyFrames(frames, truth.rot_local[frames], truth.pos_local_m[frames, 0])
    skel = truth.skeleton
    contacts = (Contact(skel.index("RightToeBase"), np.zeros(3), 12, 25),
                Contact(skel.index("LeftToeBase"), np.zeros(3), 32, 44))
    cs = ConstraintSet(FRAMES, FPS, keyframes=keys, contacts=contacts)
    return model, skel, cs


def flat_residuals(setup, major, shape):
    def fun(flat):
        v = flat.reshape(shape)
        return np.concatenate([g.residuals.ravel() for _, g in
                               residual_groups(setup, v, major, False)])

    def jac(flat):
        v = flat.reshape(shape)
        rows, cols, vals, offset = [], [], [], 0
        n = shape[1]
        for _, g in residual_groups(setup, v, major, True):
            count, size = g.residuals.shape
            for a in range(g.frames.shape[1]):
                frame = g.frames[:, a]
                ok = frame >= 0
                r = offset + np.arange(count)[:, None, None] * size + np.arange(size)[None, :, None]
                c = frame[:, None, None] * n + np.arange(n)[None, None, :]
                block = g.jacobians[:, :, a, :]
                r, c, block = np.broadcast_arrays(r, c, block)
                rows.append(r[ok].ravel())
                cols.append(c[ok].ravel())
                vals.append(block[ok].ravel())
            offset += count * size
        return scipy.sparse.csr_matrix((np.concatenate(vals),
                                        (np.concatenate(rows), np.concatenate(cols))),
                                       shape=(offset, shape[0] * shape[1]))
    return fun, jac


def main() -> None:
    args = bench_arguments(__doc__, "solver_speed", lambda p: p.add_argument(
        "--plot", type=Path, default=REPO / "bench" / "results" / "convergence.png"))
    model, skel, cs = problem()
    report = {}
    with threadpool_limits(limits=1):
        setup, v0 = build_setup(model, skel, cs, SolverSettings().prior)
        settings = SolverSettings()
        minimise(setup, v0, settings)                   # warm caches and imports
        times = []
        for _ in range(5):
            start = time.perf_counter()
            v, history, iterations, _ = minimise(setup, v0, settings)
            times.append(time.perf_counter() - start)
        report["pantomap"] = {"seconds_best": min(times), "seconds_median": float(np.median(times)),
                              "iterations": iterations, "objective": history[-1]}
        major = majoriser_at(setup, v0)
        fun, jac = flat_residuals(setup, major, v0.shape)
        start = time.perf_counter()
        fit = least_squares(fun, v0.ravel(), jac=jac, method="trf", x_scale="jac",
                            ftol=settings.tolerance, xtol=1e-10, gtol=1e-10, max_nfev=200)
        scipy_s = time.perf_counter() - start
        report["scipy_least_squares_trf"] = {"seconds": scipy_s, "nfev": int(fit.nfev),
                                             "objective": float(2 * fit.cost)}
        report["speed_ratio"] = scipy_s / min(times)
        # Figure 4: three initial guesses.
        rng = np.random.default_rng(0)
        starts = {"interpolated keys": v0,
                  "mean pose": np.where(np.arange(v0.shape[1]) >= 4, 0.0, v0),
                  "random states in [0, 1)": np.concatenate(
                      [v0[:, :4], rng.uniform(0, 1, size=(len(v0), v0.shape[1] - 4))], axis=1)}
        curves = {}
        for name, start_v in starts.items():
            _, history, iterations, _ = minimise(setup, start_v,
                                                 SolverSettings(max_iterations=100,
                                                                tolerance=1e-9))
            curves[name] = history
        report["convergence"] = curves
    print(json.dumps({k: v for k, v in report.items() if k != "convergence"}, indent=1))
    for name, hist in curves.items():
        print(f"{name}: {len(hist) - 1} iterations, {hist[0]:.4g} -> {hist[-1]:.4g}")
    write_report(args.out, report)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, hist in curves.items():
        ax.semilogy(hist, marker=".", label=name)
    ax.set_xlabel("iteration")
    ax.set_ylabel("objective")
    ax.set_title(f"{FRAMES} frames, {KEYS} keys + 2 contacts")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.plot, dpi=100)
    print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
