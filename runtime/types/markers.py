"""The marker-track type that every marker file format produces and the solver consumes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.frozen import set_frozen

__all__ = ["MarkerTrack", "marker_index"]


def marker_index(names: tuple[str, ...], name: str, source: str) -> int:
    """The index of marker ``name`` among ``names`` (those of ``source``); a KeyError that
    names it and lists the markers there are."""
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"unknown marker {name!r} in {source}; it has: "
                       f"{', '.join(names)}") from None


@dataclass(frozen=True, eq=False)
class MarkerTrack:
    """Labelled 3D marker positions over time, world frame (Y up, metres). NaN = not observed.

    labels : tuple of M unique, non-empty str
    positions_world_m : (T, M, 3) float64, NaN where a marker is missing (all three coordinates
        of a missing marker are NaN; a marker with any NaN coordinate is made all-NaN here).
        Stored read-only; copy it to modify.
    fps : frames per second, finite and > 0
    source : the file it came from, for messages
    """

    labels: tuple[str, ...]
    positions_world_m: np.ndarray
    fps: float
    source: str

    def __post_init__(self):
        labels = tuple(self.labels)
        if not all(isinstance(label, str) and label for label in labels):
            raise ValueError(f"{self.source}: marker labels must be non-empty strings")
        if len(set(labels)) != len(labels):
            seen: set[str] = set()
            dup = sorted({x for x in labels if x in seen or seen.add(x)})
            raise ValueError(f"{self.source}: duplicate marker labels {dup}")
        positions = np.array(self.positions_world_m, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[1:] != (len(labels), 3):
            raise ValueError(f"{self.source}: positions_world_m must be (T, {len(labels)}, 3), "
                             f"got {positions.shape}")
        if np.any(np.isinf(positions)):
            raise ValueError(f"{self.source}: positions_world_m holds infinite values "
                             "(use NaN for missing markers)")
        positions[np.any(np.isnan(positions), axis=-1)] = np.nan
        fps = float(self.fps)
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"{self.source}: fps must be positive, got {self.fps}")
        set_frozen(self, labels=labels, positions_world_m=positions, fps=fps,
                   source=str(self.source))

    @property
    def num_frames(self) -> int:
        return self.positions_world_m.shape[0]

    @property
    def num_markers(self) -> int:
        return len(self.labels)

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def index(self, label: str) -> int:
        """Index of a marker by label (`marker_index`)."""
        return marker_index(self.labels, label, self.source)

    def observed(self) -> np.ndarray:
        """(T, M) bool, True where a marker was seen (all three coordinates finite)."""
        return np.all(np.isfinite(self.positions_world_m), axis=-1)
