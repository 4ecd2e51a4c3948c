"""The frame types the live pipeline passes around: sources (``capture/``) produce them, the live
loop (``runtime/``) consumes them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.frozen import set_frozen


@dataclass(frozen=True, eq=False)
class MarkerObservations:
    """Markers of a frame seen other than as points, for the live solver
    (`solver.horizon.RecedingHorizon.step`'s ``information_m2``): a merged or hidden marker
    seen along its blobs' rays (`capture.ray_observation`).

    points_world_m : (M, 3) a point of each observation (on its rays), NaN for none
    information_m2 : (M, 3, 3) each observation's information, 1/m², NaN for none
    Stored read-only; ValueError for other shapes or rows given in one and not the other.
    """

    points_world_m: np.ndarray
    information_m2: np.ndarray

    def __post_init__(self):
        points = np.array(self.points_world_m, dtype=np.float64)
        info = np.array(self.information_m2, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or info.shape != points.shape + (3,):
            raise ValueError(f"observations need (M, 3) points and (M, 3, 3) information, got "
                             f"{points.shape} and {info.shape}")
        if not np.array_equal(np.isnan(points).any(axis=1), np.isnan(info).any(axis=(1, 2))):
            raise ValueError("an observation needs both its point and its information")
        set_frozen(self, points_world_m=points, information_m2=info)


@dataclass(frozen=True, eq=False)
class MarkerFrame:
    """One frame of labelled marker positions, world frame (Y up, metres). NaN = not observed.

    timestamp_ns : int, when the source captured the frame, nanoseconds of the source's
        monotonic clock (`solver.conventions`). Not checked for order: the live loop drops
        out-of-order and duplicated frames and counts them.
    index : int >= 0, the source's frame counter
    labels : tuple of M unique, non-empty str, the marker set's order; sources pass one tuple
        object to every frame they make, so comparing labels is ``frame.labels is set.names``
        in the common case
    positions_world_m : (M, 3) float64, NaN where a marker was not observed (a marker with any
        NaN coordinate is made all-NaN here). Stored read-only; an array that is already a
        read-only float64 array is kept without a copy (a view into a source's buffer),
        anything else is copied.

    observations : `MarkerObservations` of the markers not seen as points (a camera
        source's merged or hidden markers), or None; only the live solver reads them
        (`solver_inputs`)
    label_epoch : int >= 0, which labelling the labels belong to: a camera source's
        labeller counts up when it finds that the labels it gave were of a wrong fit (its
        rest pose turned half round, `capture.labelling.Labeller.label_epoch`), and a solver
        following the frames starts afresh where it changes
        (`runtime.live.body_following.LabelledFrameSolver`); 0 for every other source

    ValueError for a non-integer timestamp or index, labels that are not unique non-empty
    strings, a shape other than (M, 3), an infinite coordinate, or observations of other
    markers or of a marker seen as a point.
    """

    timestamp_ns: int
    index: int
    labels: tuple[str, ...]
    positions_world_m: np.ndarray
    observations: MarkerObservations | None = None
    label_epoch: int = 0

    def __post_init__(self):
        for name in ("timestamp_ns", "index", "label_epoch"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"MarkerFrame.{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.index < 0 or self.label_epoch < 0:
            raise ValueError(f"MarkerFrame.index and label_epoch must be >= 0, got "
                             f"{self.index} and {self.label_epoch}")
        labels = self.labels if isinstance(self.labels, tuple) else tuple(self.labels)
        if not all(isinstance(label, str) and label for label in labels):
            raise ValueError("MarkerFrame.labels must be non-empty strings")
        if len(set(labels)) != len(labels):
            raise ValueError(f"MarkerFrame.labels are not unique: {labels}")
        positions = np.asarray(self.positions_world_m, dtype=np.float64)
        if positions.shape != (len(labels), 3):
            raise ValueError(f"MarkerFrame.positions_world_m must be ({len(labels)}, 3), got "
                             f"{positions.shape}")
        nan = np.isnan(positions)
        if np.isinf(positions).any():
            raise ValueError("MarkerFrame.positions_world_m holds infinite values (use NaN for "
                             "a marker that was not observed)")
        partial = nan.any(axis=1) & ~nan.all(axis=1)
        if positions.flags.writeable or partial.any():
            positions = positions.copy()
            positions[partial] = np.nan
        if self.observations is not None:
            given = ~np.isnan(self.observations.points_world_m[:, 0])
            if len(given) != len(labels) or (given & ~nan.any(axis=1)).any():
                raise ValueError("MarkerFrame.observations must be of its markers, and only "
                                 "of those not seen as points")
        set_frozen(self, labels=labels, positions_world_m=positions)

    @property
    def num_markers(self) -> int:
        return len(self.labels)

    def observed(self) -> np.ndarray:
        """(M,) bool, True where a marker was seen."""
        return ~np.isnan(self.positions_world_m[:, 0])

    def solver_inputs(self) -> tuple[np.ndarray, np.ndarray | None]:
        """What the live solver takes of the frame (`RecedingHorizon.step`): the markers
        (M, 3), the observations' points where a marker is not seen as a point, and their
        information (M, 3, 3), or None without observations."""
        if self.observations is None:
            return self.positions_world_m, None
        o = self.observations
        given = ~np.isnan(o.points_world_m[:, 0])
        return (np.where(given[:, None], o.points_world_m, self.positions_world_m),
                o.information_m2)
