"""The value types hold their arrays read-only (`solver.frozen.set_frozen`): once built, a
value cannot change under the code that holds it, nor through the array it was built from."""

from __future__ import annotations

import numpy as np
import pytest

from capture.camera_model import CameraCalibration
from runtime.formats.bvh_file import BvhFile, BvhJoint
from runtime.types.marker_set import MarkerSet
from runtime.types.markers import MarkerTrack
from solver.frozen import set_frozen
from solver.skeleton import Skeleton


def _arrays(value):
    return {name: v for name, v in vars(value).items() if isinstance(v, np.ndarray)}


def _values():
    positions = np.zeros((2, 2, 3))
    yield "track", MarkerTrack(("A", "B"), positions, 30.0, "t"), positions
    offsets = np.zeros((2, 3))
    yield "marker set", MarkerSet(("A", "B"), np.array([0, 1]), offsets, "s"), offsets
    matrix = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    yield "camera", CameraCalibration("c", (640, 480), matrix, np.zeros(5), np.zeros(3),
                                      np.zeros(3)), matrix
    frames = np.zeros((3, 6))
    root = BvhJoint("Hips", -1, np.zeros(3), ("Xposition", "Yposition", "Zposition",
                                              "Zrotation", "Xrotation", "Yrotation"), None)
    yield "bvh", BvhFile((root,), 1 / 30, frames), frames
    offsets = np.ones((2, 3))
    yield "skeleton", Skeleton(("Hips", "Spine"), np.array([-1, 0]), offsets), offsets


@pytest.mark.parametrize("kind, value, source", list(_values()), ids=lambda v: None)
def test_every_array_of_a_value_is_read_only_and_a_copy(kind, value, source):
    arrays = _arrays(value)
    assert arrays, kind
    for name, array in arrays.items():
        assert not array.flags.writeable, f"{kind}: {name} is writeable"
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 1.0
    source[...] = 7.0  # the caller's array is still its own, and changing it changes nothing
    assert all(not np.any(a == 7.0) for a in arrays.values()), kind


def test_set_frozen_stores_fields_and_leaves_other_values_alone():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Value:
        array: object
        name: object

        def __post_init__(self):
            set_frozen(self, array=np.asarray(self.array, dtype=float), name=str(self.name))

    value = Value([1, 2], 5)
    assert value.name == "5" and value.array.dtype == float
    assert not value.array.flags.writeable
