"""Synthetic data for tests: small skeletons whose motion is known in closed form, and C3D
files written by ezc3d directly."""

from pathlib import Path

import ezc3d
import numpy as np

from runtime.types.markers import MarkerTrack
from solver.rotations import matrix_from_rotvec, yaw_matrix
from solver.skeleton import Motion, Skeleton

RNG = np.random.default_rng(11)


def random_motion(static_top=False, frames=40):
    """A 6-joint body (optionally under a static identity joint, like Bandai's joint_Root)
    whose joint 3 never moves."""
    names = ["Top", "Hips", "Spine", "Fixed", "Arm", "Hand"]
    parents = [-1, 0, 1, 2, 1, 4]
    if not static_top:
        names, parents = names[1:], [-1, 0, 1, 0, 3]
    j = len(names)
    skeleton = Skeleton(tuple(names), np.array(parents), RNG.normal(size=(j, 3)) * 0.2)
    t = np.linspace(0, 2, frames)[:, None, None]
    w = np.sin(t * RNG.uniform(1, 3, size=(1, j, 3)) + RNG.uniform(0, 6, size=(1, j, 3)))
    rot = matrix_from_rotvec(0.8 * w)
    fixed = j - 3
    rot[:, fixed] = matrix_from_rotvec(np.array([0.1, 0.2, 0.3]))
    pos = np.broadcast_to(skeleton.offsets_m, (frames, j, 3)).copy()
    root = 1 if static_top else 0
    pos[:, root] = np.cumsum(RNG.normal(size=(frames, 3)) * 0.02, axis=0) + [0, 1, 0]
    heading = np.linspace(0, 5.0, frames)            # more than one full turn: must unwrap
    rot[:, root] = yaw_matrix(heading) @ matrix_from_rotvec(
        np.stack([0.2 * np.sin(t[:, 0, 0]), 0 * t[:, 0, 0], 0.1 * np.cos(t[:, 0, 0])], 1))
    if static_top:
        rot[:, 0] = np.eye(3)
    return Motion(skeleton, rot, pos, 30.0), root, fixed, heading


def raw_c3d_file(path: Path, labels, xyz_file, residuals=None, *, units="mm",
                y_screen: str | None = "+Z", rate=120.0) -> Path:
    """A C3D written by ezc3d directly (prefixes, duplicates, odd labels that MarkerTrack
    cannot hold). xyz_file: (T, M, 3) in file units and axes."""
    xyz_file = np.asarray(xyz_file, dtype=float)
    t, m, _ = xyz_file.shape
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    if units is not None:
        c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    if y_screen is not None:
        c3d.add_parameter("POINT", "X_SCREEN", "+X")
        c3d.add_parameter("POINT", "Y_SCREEN", y_screen)
    points = np.ones((4, m, t))
    points[:3] = xyz_file.transpose(2, 1, 0)
    c3d["data"]["points"] = points
    res = np.zeros((t, m)) if residuals is None else np.asarray(residuals, dtype=float)
    c3d["data"]["meta_points"] = {"residuals": res.T[None].copy(),
                                  "camera_masks": np.zeros((7, m, t), dtype=bool)}
    c3d.write(str(path))
    return path


def square_face_track(frames: int = 6, fps: float = 30.0) -> MarkerTrack:
    """A five-point "face" whose mesh is known by hand: four corners of a 16 cm square in the
    plane z = 0 (counter-clockwise from the bottom left, seen from +z, where the face looks)
    and a "nose" at the centre, 3 cm forward, at 1.6 m height; the face's left is +x, as in
    AnimFace (`runtime.formats.marker_csv`). Its Delaunay mesh is the four triangles round
    the nose (8 edges). The mouth corners (points 0 and 1) drop by up to 1 cm over the
    frames and come back."""
    square = np.array([[-0.08, -0.08, 0.0], [0.08, -0.08, 0.0], [0.08, 0.08, 0.0],
                       [-0.08, 0.08, 0.0], [0.0, 0.0, 0.03]]) + [0.0, 1.6, 0.0]
    points = np.repeat(square[None], frames, axis=0)
    points[:, :2, 1] -= 0.01 * np.sin(np.pi * np.arange(frames) / max(frames - 1, 1))[:, None]
    return MarkerTrack(("Mouth_R", "Mouth_L", "Brow_L", "Brow_R", "Nose"), points, fps,
                       "square face")
