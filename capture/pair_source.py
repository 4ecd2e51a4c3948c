"""A camera pair's live source: image pairs through the stereo pipeline, as marker frames.

Every camera source (``stereo:``, ``depthai:``, ``raw:``) is a `MarkerFrameSource`: a pair
source that yields `capture.raw_recording.ImagePair` (two videos or USB cameras,
`capture.video_pairs`; an OAK-D or a raw recording, `capture.depthai_source`) and a
`capture.stereo_pipeline.StereoMarkerPipeline` of its cameras, which labels each pair to the
marker set, following the live solver's predictions; ``--record-raw`` keeps the pairs on the
way.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from capture.closing import Closing
from capture.raw_recording import ImagePair, RawRecorder, record_pairs

__all__ = ["MarkerFrameSource", "marker_frames", "settle_garbage_collector"]


def settle_garbage_collector() -> None:
    """Collect once, then move every object alive (the loaded model, the solver, the modules)
    out of the collector's reach (``gc.freeze``): a full collection then walks only what the
    frames create. With the live solver loaded a full collection walked some 57 000 objects
    in 14 ms, a frame pair's budget three times over, and 3 µs after the freeze. Called by a
    source before its first frame, once setup is done."""
    gc.collect()
    gc.freeze()


def marker_frames(pairs: Iterable[ImagePair], process: Callable[..., object],
                  predict: Callable[[], np.ndarray | None] | None = None) -> Iterator:
    """``process(left, right, timestamp_ns, index, predicted_world_m)`` of each pair: the hook
    for the stereo pipeline (`StereoMarkerPipeline.process`), which returns a
    `runtime.types.frames.MarkerFrame`. ``predict()``, asked before each pair, gives the markers
    (M, 3) expected in it, or None (then, and without ``predict``, ``predicted_world_m`` is
    None)."""
    for pair in pairs:
        predicted = None if predict is None else predict()
        yield process(pair.left, pair.right, pair.timestamp_ns, pair.index, predicted)


class MarkerFrameSource(Closing):
    """The live-source protocol of `capture.replay.ReplaySource` (a context manager with
    ``fps`` and ``labels``, iterating `runtime.types.frames.MarkerFrame`) over a pair source, with a
    camera source's own: ``predictor`` (the live loop's predicted markers, for the labeller),
    ``use_marker_set`` (offsets measured on the performer) and ``stats`` (the last pair's
    `capture.stereo_pipeline.FrameStats`). Iterating settles the garbage collector before the
    first pair (`settle_garbage_collector`).

    pairs : a `capture.video_pairs.VideoPairSource`, `capture.depthai_source.DepthaiPairSource`
        or `capture.depthai_source.ReplayPairSource` (anything iterable of `ImagePair` with
        ``close``)
    pipeline : a `capture.stereo_pipeline.StereoMarkerPipeline` of the pairs' cameras (anything
        with its ``labels``, ``fps``, ``process``, ``use_marker_set`` and ``last_stats``)
    recorder : a `capture.raw_recording.RawRecorder` (``--record-raw DIR``) that gets every
        pair before it is processed, closed with the source; or None
    """

    def __init__(self, pairs, pipeline, recorder: RawRecorder | None = None):
        self.pairs, self.pipeline, self.recorder = pairs, pipeline, recorder
        self.labels, self.fps = pipeline.labels, float(pipeline.fps)
        #: callable() -> (M, 3) predicted markers for the next pair (NaN: none), or None; the
        #: live loop sets it to follow the solver (`runtime.live.body_following.MarkerPredictor`)
        self.predictor: Callable[[], np.ndarray | None] | None = None

    @property
    def stats(self):
        return self.pipeline.last_stats

    def __iter__(self) -> Iterator:
        frames = marker_frames(record_pairs(self.pairs, self.recorder), self.pipeline.process,
                               lambda: None if self.predictor is None else self.predictor())
        settle_garbage_collector()
        yield from frames

    def use_marker_set(self, marker_set, skeleton) -> None:
        """The pipeline's `use_marker_set`."""
        self.pipeline.use_marker_set(marker_set, skeleton)

    def close(self) -> None:
        self._closed = True
        try:
            self.pairs.close()
        finally:
            if self.recorder is not None:
                self.recorder.close()
