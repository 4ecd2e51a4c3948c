"""``--stats``' marker residuals: how far each observed marker lies from the solved body's
marker, frame by frame, as percentiles over all markers and per marker, in bounded memory
(`runtime.live.loop.LogHistogram`).

These are the residuals of the markers the solver was given: they say how closely it followed
them, not how accurate the body is (a body can fit every marker and be wrong where no marker
is; BENCHMARKS.md, issue 18, measures that by leaving markers out).
"""

from __future__ import annotations

import numpy as np

from runtime.live.loop import LogHistogram

__all__ = ["MarkerResiduals", "RESIDUAL_PERCENTILES"]

RESIDUAL_PERCENTILES = {"p50": 50, "p90": 90, "p99": 99, "max": 100}
#: The histograms' range: 10 µm to 10 m, 100 bins a decade (percentiles within about 1 %).
LOW_M, DECADES = 1e-5, 6


class MarkerResiduals:
    """Per-frame residuals of the named markers (`add`), summarised by `report`."""

    def __init__(self, names):
        self.names = tuple(names)
        self.overall = LogHistogram(LOW_M, DECADES)
        self.per_marker = [LogHistogram(LOW_M, DECADES) for _ in self.names]

    def add(self, observed_m: np.ndarray, solved_m: np.ndarray | None) -> None:
        """One frame: observed markers (M, 3), NaN where unseen, and the solved body's (M, 3);
        nothing when there is no solved body yet."""
        if solved_m is None:
            return
        distance = np.linalg.norm(np.asarray(solved_m) - np.asarray(observed_m), axis=1)
        seen = np.flatnonzero(np.isfinite(distance))
        self.overall.add_many(distance[seen])
        for i in seen:
            self.per_marker[i].add(distance[i])

    def report(self) -> dict:
        """``{"overall_cm": {p50, p90, p99, max, count}, "per_marker_cm": {name: {...}}}``,
        distances in centimetres, NaN where a marker was never seen."""
        def summary(h: LogHistogram) -> dict:
            return {**{k: 100 * h.percentile(q) for k, q in RESIDUAL_PERCENTILES.items()},
                    "count": h.count}

        return {"overall_cm": summary(self.overall),
                "per_marker_cm": {n: summary(h) for n, h in zip(self.names, self.per_marker)}}
