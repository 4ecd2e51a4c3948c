"""Frozen dataclasses that normalise their fields.

The value types (`solver.skeleton.Skeleton`, the marker sets and tracks, the camera models,
the viewer's frame state) are frozen dataclasses whose ``__post_init__`` checks and converts
what it was given: tuples for sequences, float arrays for numbers. `set_frozen` stores the
converted values and makes every array among them read-only, so that a value, once built,
cannot change under the code that holds it."""

from __future__ import annotations

import numpy as np

__all__ = ["set_frozen"]


def set_frozen(instance, **values) -> None:
    """Store ``values`` as fields of the frozen dataclass ``instance`` (from its
    ``__post_init__``); each `numpy.ndarray` among them is made read-only first."""
    for name, value in values.items():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
        object.__setattr__(instance, name, value)
