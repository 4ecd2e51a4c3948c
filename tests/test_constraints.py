"""`solver.constraints`: every constraint record checks its arrays' shapes on construction."""

import numpy as np
import pytest

from solver.constraints import (BoneOrientation, Contact, Distance, KeyFrames, PartialPose,
                                PinholeCamera, PointKeyFrames, PointPosition, Projection,
                                Retarget)

EYE = np.eye(3)
CAMERA = PinholeCamera(EYE, EYE, np.zeros(3))

#: each record built right, from three frames (and two joints or points where it has them)
RIGHT = {
    KeyFrames: dict(frames=np.arange(3), rot_local=np.tile(EYE, (3, 4, 1, 1)),
                    root_pos_world_m=np.zeros((3, 3))),
    PointKeyFrames: dict(frames=np.arange(3), points_head_m=np.zeros((3, 2, 3))),
    PartialPose: dict(frames=np.arange(3), joints=np.array([1, 2]),
                      rot_local=np.tile(EYE, (3, 2, 1, 1))),
    PointPosition: dict(joint=1, offset_m=np.zeros(3), frames=np.arange(3),
                        targets_world_m=np.zeros((3, 3))),
    BoneOrientation: dict(joint=1, frames=np.arange(3), rot_world=np.tile(EYE, (3, 1, 1))),
    Distance: dict(joint_a=1, offset_a_m=np.zeros(3), joint_b=2, offset_b_m=np.zeros(3),
                   frames=np.arange(3), distances_m=np.ones(3)),
    PinholeCamera: dict(intrinsics=EYE, world2cam_rot=EYE, world2cam_t_m=np.zeros(3)),
    Projection: dict(joint=1, offset_m=np.zeros(3), camera=CAMERA, frames=np.arange(3),
                     pixels=np.zeros((3, 2))),
    Contact: dict(joint=1, offset_m=np.zeros(3), start=0, end=2),
    Retarget: dict(rot_local=np.tile(EYE, (3, 4, 1, 1))),
}

#: one misshapen field of each, and what the message says it must be
WRONG = [
    (KeyFrames, "root_pos_world_m", np.zeros((2, 3)), r"\(3, 3\), got \(2, 3\)"),
    (KeyFrames, "rot_local", np.tile(EYE, (3, 4, 1)), r"\(3, J, 3, 3\)"),
    (PointKeyFrames, "points_head_m", np.zeros((3, 2)), r"\(3, P, 3\)"),
    (PartialPose, "rot_local", np.tile(EYE, (3, 3, 1, 1)), r"\(3, 2, 3, 3\), got \(3, 3, 3, 3\)"),
    (PointPosition, "targets_world_m", np.zeros((4, 3)), r"\(3, 3\)"),
    (PointPosition, "offset_m", np.zeros(2), r"\(3\)"),
    (BoneOrientation, "rot_world", np.tile(EYE, (2, 1, 1)), r"\(3, 3, 3\)"),
    (Distance, "distances_m", np.ones((3, 1)), r"\(3\), got \(3, 1\)"),
    (PinholeCamera, "intrinsics", np.eye(4), r"\(3, 3\)"),
    (Projection, "pixels", np.zeros((3, 3)), r"\(3, 2\)"),
    (Contact, "offset_m", np.zeros((1, 3)), r"\(3\)"),
    (Retarget, "rot_local", np.tile(EYE, (3, 1, 1)), r"\(T, J, 3, 3\)"),
]


@pytest.mark.parametrize("record", RIGHT, ids=lambda r: r.__name__)
def test_a_record_built_right_is_taken(record):
    built = record(**RIGHT[record])
    assert all(getattr(built, k) is v for k, v in RIGHT[record].items())


@pytest.mark.parametrize("record, field, value, message", WRONG,
                         ids=[f"{r.__name__}.{f}" for r, f, _, _ in WRONG])
def test_a_misshapen_array_is_refused_by_name(record, field, value, message):
    with pytest.raises(ValueError, match=rf"{record.__name__}\.{field} must be shaped {message}"):
        record(**{**RIGHT[record], field: value})


def test_the_frames_themselves_must_be_a_list():
    with pytest.raises(ValueError, match=r"KeyFrames\.frames must be shaped \(K\)"):
        KeyFrames(**{**RIGHT[KeyFrames], "frames": np.zeros((3, 1), dtype=int)})
