"""The solved frame every sink receives (``runtime/sinks``, the viewer, the recorder).

The live loop makes one `PoseFrame` per solved marker frame and hands the same object to every
sink; sinks treat it as read-only. What does not change over a session (the skeleton, the
marker names, the frame rate) is given once, as a `SessionInfo`, when a sink opens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.skeleton import Skeleton


@dataclass(frozen=True, eq=False)
class SessionInfo:
    """skeleton : the output skeleton (the ``--skeleton`` file's joints, metres)
    marker_names : tuple of M labels, the marker set's order
    fps : the source's nominal frame rate
    lag_frames : the configured fixed lag (the emitted frame is this many frames old)
    """

    skeleton: Skeleton
    marker_names: tuple[str, ...]
    fps: float
    lag_frames: int = 0


@dataclass(frozen=True, eq=False)
class PoseFrame:
    """One solved pose, world frame (Y up, metres, `solver.conventions`).

    index : the source frame counter of the marker frame this pose was solved from
    timestamp_ns : that marker frame's capture time, ns of the source's monotonic clock
    rot_local : (J, 3, 3) each joint's rotation relative to its parent (the root: to the world)
    pos_local_m : (J, 3) the root's world position; other joints' rest offsets
    markers_solved_m : (M, 3) where the marker set's markers lie on the solved body
    markers_observed_m : (M, 3) the observed markers, NaN where not seen
    solve_ns : time the solver took for this frame
    rot_world, pos_world_m : (J, 3, 3), (J, 3) the joints' world transforms, when the maker
        of the frame has them (the live loop does: it needs them for the solved markers), so
        that sinks need not run forward kinematics again; None otherwise
    joint_sigma_m : (J,) each joint's posterior position scale (m,
        `solver.horizon.RecedingHorizon.joint_sigma_m`) when asked for (``--uncertainty``),
        else None
    """

    index: int
    timestamp_ns: int
    rot_local: np.ndarray
    pos_local_m: np.ndarray
    markers_solved_m: np.ndarray
    markers_observed_m: np.ndarray
    solve_ns: int = 0
    rot_world: np.ndarray | None = None
    pos_world_m: np.ndarray | None = None
    joint_sigma_m: np.ndarray | None = None

    def __post_init__(self):
        j = self.rot_local.shape[0]
        if self.rot_local.shape != (j, 3, 3) or self.pos_local_m.shape != (j, 3):
            raise ValueError("rot_local must be (J, 3, 3) and pos_local_m (J, 3)")
        if self.markers_solved_m.shape != self.markers_observed_m.shape or \
                self.markers_solved_m.shape[1:] != (3,):
            raise ValueError("markers_solved_m and markers_observed_m must both be (M, 3)")
        if (self.rot_world is None) != (self.pos_world_m is None) or (
                self.rot_world is not None and (self.rot_world.shape != (j, 3, 3)
                                                or self.pos_world_m.shape != (j, 3))):
            raise ValueError("rot_world and pos_world_m go together, (J, 3, 3) and (J, 3)")

    @property
    def root_pos_world_m(self) -> np.ndarray:
        return self.pos_local_m[0]
