"""The skeleton and motion types every module shares.

A `Skeleton` is a tree of joints in topological order (a parent before its children) with
rest offsets in metres; in the rest pose every local rotation is the identity. A `Motion` is a
skeleton plus per-frame local rotations and local translations in the world convention of
`solver.conventions` (Y up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.frozen import set_frozen
from solver.kinematics import is_topological


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree.

    names : tuple of str, length J
    parents : (J,) int, ``-1`` for the root (joint 0), ``parents[j] < j`` otherwise
    offsets_m : (J, 3) float, a joint's rest position in its parent's frame, metres (the
        root's offset is its rest position in the world)
    end_sites_m : (J, 3) float, the offset of a joint's end site (BVH ``End Site``, the tip of
        a leaf bone) in the joint's frame, metres; NaN where the joint has none
    aliases : other names of joints, alias -> a name in ``names`` (an ASF skeleton's bone
        names, so a marker set may name ``lradius`` for ``LeftForeArm``); `index` takes them
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets_m: np.ndarray
    end_sites_m: np.ndarray = field(default=None)  # type: ignore[assignment]
    aliases: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.names)
        parents = np.array(self.parents, dtype=np.int64)
        offsets = np.array(self.offsets_m, dtype=float)
        ends = (np.full((n, 3), np.nan) if self.end_sites_m is None
                else np.array(self.end_sites_m, dtype=float))
        if parents.shape != (n,) or offsets.shape != (n, 3) or ends.shape != (n, 3):
            raise ValueError("names, parents, offsets_m and end_sites_m disagree on joint count")
        if not is_topological(parents):
            raise ValueError("joints must be in topological order with the root first")
        if len(set(self.names)) != n:
            raise ValueError("joint names must be unique")
        unknown = sorted(a for a, name in self.aliases.items() if name not in self.names)
        if unknown:
            raise ValueError(f"aliases of joints the skeleton does not have: {', '.join(unknown)}")
        set_frozen(self, aliases={a: n for a, n in self.aliases.items() if a not in self.names},
                   parents=parents, offsets_m=offsets, end_sites_m=ends, names=tuple(self.names))

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a joint by name or alias; KeyError names the joint and lists the known
        ones."""
        try:
            return self.names.index(self.aliases.get(name, name))
        except ValueError:
            also = f" (or their aliases: {', '.join(self.aliases)})" if self.aliases else ""
            raise KeyError(f"unknown joint {name!r}; this skeleton has: "
                           f"{', '.join(self.names)}{also}") from None

    def children(self, joint: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == joint)]

    def chain_length_m(self, names) -> float:
        """The rest length of a chain of joints, each the parent of the next (e.g. a leg:
        hip, knee, ankle): the sum of the offsets after the first. ValueError otherwise."""
        idx = [self.index(n) for n in names]
        if any(self.parents[b] != a for a, b in zip(idx, idx[1:])):
            raise ValueError(f"{', '.join(names)} is not a chain of parents and children")
        return float(np.sum(np.linalg.norm(self.offsets_m[idx[1:]], axis=1)))

    def scaled(self, factor: float) -> "Skeleton":
        return Skeleton(self.names, self.parents, self.offsets_m * factor,
                        self.end_sites_m * factor, self.aliases)


@dataclass(frozen=True, eq=False)
class Motion:
    """A skeleton's motion over T frames.

    rot_local : (T, J, 3, 3) rotation of each joint relative to its parent (the root: to the
        world)
    pos_local_m : (T, J, 3) translation of each joint in its parent's frame, metres; the
        root's is its world position; for other joints it equals the skeleton offset unless
        the file animates it (BVH position channels on a non-root joint replace the offset)
    fps : frames per second
    """

    skeleton: Skeleton
    rot_local: np.ndarray
    pos_local_m: np.ndarray
    fps: float

    def __post_init__(self):
        j = self.skeleton.num_joints
        rot = np.asarray(self.rot_local, dtype=float)
        pos = np.asarray(self.pos_local_m, dtype=float)
        if rot.ndim != 4 or rot.shape[1:] != (j, 3, 3):
            raise ValueError(f"rot_local must be (T, {j}, 3, 3), got {rot.shape}")
        if pos.shape != rot.shape[:2] + (3,):
            raise ValueError(f"pos_local_m must be (T, {j}, 3), got {pos.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")
        object.__setattr__(self, "rot_local", rot)
        object.__setattr__(self, "pos_local_m", pos)
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def num_frames(self) -> int:
        return self.rot_local.shape[0]

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def frames(self, start: int, stop: int) -> "Motion":
        return Motion(self.skeleton, self.rot_local[start:stop], self.pos_local_m[start:stop],
                      self.fps)
