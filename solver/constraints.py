"""What the user asks of a motion (paper §5.1), as plain validated data in world units.

Every constraint names its frames as indices into the motion being synthesised
(0 .. num_frames-1), joints by index into the skeleton, lengths in metres, angles in radians
and rotations as 3x3 matrices. Each record checks its arrays' shapes when it is built (a
ValueError names the field), and `ConstraintSet` checks that its frames lie in the motion.
`runtime.offline.constraint_file` builds these from the TOML file; the objective
(`solver.objective`) turns each into residuals with analytic Jacobians.

Each constraint is a Gaussian likelihood of its residual with scale sigma (`DEFAULT_SIGMAS`);
its weight, the ``beta`` of paper Eq. 9, is ``1 / sigma^2``: each residual is multiplied by
``sqrt(weight)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Each constraint kind's default likelihood scale sigma, in the unit of its residual
#: (`SIGMA_UNITS`). Key frames are the user's poses and are met to well under a degree: 1 mm
#: for the root and 0.001 rad per pose feature; positions, distances and contacts 1 cm; joint
#: rotations 0.01 rad (a partial pose) and 0.032 rad (an orientation or a joint angle); image
#: points 1 px; retargeting (paper Eq. 16) 1 rad per feature, a gentle pull.
DEFAULT_SIGMAS = {
    "keyframe": 1e-3,
    "pose": 1e-2,
    "position": 1e-2,
    "orientation": 1e-3 ** 0.5,
    "joint_angle": 1e-3 ** 0.5,
    "distance": 1e-2,
    "projection": 1.0,
    "contact": 1e-2,
    "retarget": 1.0,
}

#: The unit of each kind's sigma (and of its residual).
SIGMA_UNITS = {"keyframe": "m / rad", "pose": "rad", "position": "m", "orientation": "rad",
               "joint_angle": "rad", "distance": "m", "projection": "px", "contact": "m",
               "retarget": "rad"}

#: Default scales for point models (`solver.point_layout`, e.g. faces). A face's motion is
#: millimetres where a body's is decimetres, and its dynamics' residual scale is ~0.1 mm, so
#: point constraints have sigma 0.1 mm and projections 0.1 px.
DEFAULT_POINT_SIGMAS = {**DEFAULT_SIGMAS, "keyframe": 1e-4, "position": 1e-4, "distance": 1e-4,
                        "contact": 1e-4, "projection": 0.1}


def weights_from_sigmas(sigmas: dict) -> dict:
    """The weights ``1 / sigma^2`` of the objective (paper Eq. 9's beta) for scales."""
    return {kind: 1.0 / sigma ** 2 for kind, sigma in sigmas.items()}


DEFAULT_WEIGHTS = weights_from_sigmas(DEFAULT_SIGMAS)
DEFAULT_POINT_WEIGHTS = weights_from_sigmas(DEFAULT_POINT_SIGMAS)


def _check_shapes(record, **shapes) -> None:
    """ValueError unless each named array field of ``record`` has its shape: a tuple of whole
    numbers and names, a name being a length that every field naming it shares (``K`` key
    frames, ``J`` joints, ...). Each record calls it on construction with its own shapes."""
    lengths: dict[str, int] = {}
    for field, expected in shapes.items():
        got = np.shape(getattr(record, field))
        fits = len(got) == len(expected) and all(
            lengths.setdefault(e, n) == n if isinstance(e, str) else e == n
            for e, n in zip(expected, got))
        if not fits:
            want = ", ".join(str(lengths.get(e, e)) for e in expected)
            raise ValueError(f"{type(record).__name__}.{field} must be shaped ({want}), got "
                             f"{got}")


@dataclass(frozen=True, eq=False)
class KeyFrames:
    """Full poses at some frames: frames (K,), rot_local (K, J, 3, 3), root_pos_world_m
    (K, 3) (the world position of the skeleton's root joint)."""

    frames: np.ndarray
    rot_local: np.ndarray
    root_pos_world_m: np.ndarray
    weight: float = DEFAULT_WEIGHTS["keyframe"]

    def __post_init__(self):
        _check_shapes(self, frames=("K",), rot_local=("K", "J", 3, 3),
                     root_pos_world_m=("K", 3))


@dataclass(frozen=True, eq=False)
class PointKeyFrames:
    """Key frames of a point model (`solver.point_layout`): every point's head-frame position
    at some frames: frames (K,), points_head_m (K, P, 3), finite. Stored in
    `ConstraintSet.keyframes` like a body's `KeyFrames`."""

    frames: np.ndarray
    points_head_m: np.ndarray
    weight: float = DEFAULT_WEIGHTS["keyframe"]

    def __post_init__(self):
        _check_shapes(self, frames=("K",), points_head_m=("K", "P", 3))


@dataclass(frozen=True, eq=False)
class PartialPose:
    """Local rotations of some joints at some frames: frames (K,), joints (P,) int,
    rot_local (K, P, 3, 3). A joint angle (a joint's rotation relative to its parent,
    `ConstraintSet.joint_angles`) is a partial pose of one joint with its own default scale,
    ``DEFAULT_WEIGHTS["joint_angle"]``."""

    frames: np.ndarray
    joints: np.ndarray
    rot_local: np.ndarray
    weight: float = DEFAULT_WEIGHTS["pose"]

    def __post_init__(self):
        _check_shapes(self, frames=("K",), joints=("P",), rot_local=("K", "P", 3, 3))


@dataclass(frozen=True, eq=False)
class PointPosition:
    """A point fixed on a bone (joint, offset_m (3,) in the joint's frame) at target world
    positions: frames (N,), targets_world_m (N, 3), NaN rows = no target that frame (an
    occluded marker). ``robust`` selects a robust loss (measured markers). For a point model
    (`solver.point_layout`) ``joint`` is the point's index and offset_m is zero; the same
    holds for `Distance` and `Projection`."""

    joint: int
    offset_m: np.ndarray
    frames: np.ndarray
    targets_world_m: np.ndarray
    weight: float = DEFAULT_WEIGHTS["position"]
    robust: bool = False

    def __post_init__(self):
        _check_shapes(self, offset_m=(3,), frames=("N",), targets_world_m=("N", 3))


@dataclass(frozen=True, eq=False)
class BoneOrientation:
    """A joint's world rotation at frames (N,): rot_world (N, 3, 3)."""

    joint: int
    frames: np.ndarray
    rot_world: np.ndarray
    weight: float = DEFAULT_WEIGHTS["orientation"]

    def __post_init__(self):
        _check_shapes(self, frames=("N",), rot_world=("N", 3, 3))


@dataclass(frozen=True, eq=False)
class Distance:
    """The distance between two body points at frames (N,): distances_m (N,)."""

    joint_a: int
    offset_a_m: np.ndarray
    joint_b: int
    offset_b_m: np.ndarray
    frames: np.ndarray
    distances_m: np.ndarray
    weight: float = DEFAULT_WEIGHTS["distance"]

    def __post_init__(self):
        _check_shapes(self, offset_a_m=(3,), offset_b_m=(3,), frames=("N",),
                     distances_m=("N",))


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """``pixel = dehomogenise(K @ (world2cam_rot @ p_world + world2cam_t_m))``.

    intrinsics K (3, 3) in pixels; world2cam_rot (3, 3); world2cam_t_m (3,) metres. The camera
    looks along its +Z axis (OpenCV convention)."""

    intrinsics: np.ndarray
    world2cam_rot: np.ndarray
    world2cam_t_m: np.ndarray

    def __post_init__(self):
        _check_shapes(self, intrinsics=(3, 3), world2cam_rot=(3, 3), world2cam_t_m=(3,))


@dataclass(frozen=True, eq=False)
class Projection:
    """A body point's image position under a pinhole camera at frames (N,): pixels (N, 2)."""

    joint: int
    offset_m: np.ndarray
    camera: PinholeCamera
    frames: np.ndarray
    pixels: np.ndarray
    weight: float = DEFAULT_WEIGHTS["projection"]

    def __post_init__(self):
        _check_shapes(self, offset_m=(3,), frames=("N",), pixels=("N", 2))


@dataclass(frozen=True, eq=False)
class Contact:
    """A body point that stays put over frames start..end (inclusive), optionally at a given
    ground height (world Y, metres)."""

    joint: int
    offset_m: np.ndarray
    start: int
    end: int
    ground_height_m: float | None = None
    weight: float = DEFAULT_WEIGHTS["contact"]

    def __post_init__(self):
        _check_shapes(self, offset_m=(3,))


@dataclass(frozen=True, eq=False)
class Retarget:
    """Paper Eq. 16: stay close to a source motion's pose features frame by frame:
    rot_local (T, J, 3, 3) of the source, on the same joint tree."""

    rot_local: np.ndarray
    weight: float = DEFAULT_WEIGHTS["retarget"]

    def __post_init__(self):
        _check_shapes(self, rot_local=("T", "J", 3, 3))


@dataclass(frozen=True, eq=False)
class ConstraintSet:
    """Everything a solve must satisfy, for a motion of num_frames frames at fps."""

    num_frames: int
    fps: float
    keyframes: KeyFrames | PointKeyFrames | None = None
    poses: tuple[PartialPose, ...] = ()
    positions: tuple[PointPosition, ...] = ()
    orientations: tuple[BoneOrientation, ...] = ()
    joint_angles: tuple[PartialPose, ...] = ()
    distances: tuple[Distance, ...] = ()
    projections: tuple[Projection, ...] = ()
    contacts: tuple[Contact, ...] = ()
    retarget: Retarget | None = None

    def __post_init__(self):
        if self.num_frames < 1:
            raise ValueError(f"frames must be at least 1, got {self.num_frames}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        n = self.num_frames
        for kind, frames in self._all_frames():
            outside = frames[(frames < 0) | (frames >= n)]
            if len(outside):
                raise ValueError(f"a {kind} constraint names frame {int(outside[0])}, outside "
                                 f"0..{n - 1}")
        if self.retarget is not None and len(self.retarget.rot_local) != n:
            raise ValueError(f"the retargeting source has {len(self.retarget.rot_local)} frames, "
                             f"the motion {n}")

    def _all_frames(self):
        if self.keyframes is not None:
            yield "keyframes", self.keyframes.frames
        for kind in ("poses", "positions", "orientations", "joint_angles", "distances",
                     "projections"):
            for c in getattr(self, kind):
                yield kind[:-1], c.frames
        for c in self.contacts:
            yield "contact", np.array([c.start, c.end])
