"""A camera source's labeller following the body: the live solver's markers as the next frame's
predictions.

A labeller left to its own extrapolation loses a marker in a merge or an occlusion and looks
for it where it was; the solved body carries every marker, seen or not. So ``pantomap live``
and ``pantomap triangulate`` both run the receding horizon on the labelled frames of a camera
source and hand its newest solved markers, extrapolated one frame, back to the source's
labeller (``source.predictor``, `capture.pair_source.MarkerFrameSource`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

__all__ = ["MarkerPredictor", "LabelledFrameSolver", "body_followed_frames"]


class MarkerPredictor:
    """Where the solver expects the markers next: the last two solved frames' markers
    extrapolated at constant velocity (one frame old when the source asks, as the solver
    runs behind it). A camera source's labeller follows it (``source.predictor``)."""

    def __init__(self):
        self._last = self._before = None

    def update(self, markers_world_m: np.ndarray | None) -> None:
        """The newest solved frame's markers (M, 3) (`RecedingHorizon.newest_markers_world_m`),
        not a lagged pose's."""
        self._last, self._before = markers_world_m, self._last

    def __call__(self) -> np.ndarray | None:
        if self._last is None:
            return None
        if self._before is None:
            return self._last
        return 2.0 * self._last - self._before


class LabelledFrameSolver:
    """The live solver's step on a frame (`MarkerFrame.solver_inputs`), started afresh
    (`RecedingHorizon.reset`) where the frame's ``label_epoch`` changes: the labels it was
    given before were of a wrong fit of a camera source's labeller, and a solver that went
    on from them would not turn back (BENCHMARKS.md, issue 19, session 19)."""

    def __init__(self, horizon):
        self.horizon = horizon
        self._epoch = 0

    def __call__(self, frame):
        if frame.label_epoch != self._epoch:
            self._epoch = frame.label_epoch
            self.horizon.reset()
        return self.horizon.step(*frame.solver_inputs())


def body_followed_frames(source, horizon, step: int = 1) -> Iterator:
    """Every frame of a camera source, the labeller following the solved markers (module
    docstring): ``horizon`` (`solver.horizon.RecedingHorizon` of the source's marker set)
    solves every ``step``-th frame by the source's counter, as ``pantomap live`` takes a
    source faster than its model (`runtime.live.session.at_model_rate`), before the next is
    labelled."""
    predictor = source.predictor = MarkerPredictor()
    solve = LabelledFrameSolver(horizon)
    for frame in source:
        if frame.index % step == 0:
            solve(frame)
            predictor.update(horizon.newest_markers_world_m())
        yield frame
