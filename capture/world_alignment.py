"""Putting calibrated cameras into the world: Y up, metres, the floor at Y = 0
(`solver.conventions`).

A calibration comes out in a reference frame ("ref": camera 0's frame). The world frame is
found from something on the floor, as ``world2ref``, the (4, 4) transform of world points to
reference points, and `align_cameras` re-expresses the cameras in it:

* `world_from_floor_board`: a ChArUco board lying flat on the floor, face up. Origin: the
  centre of the board's chessboard (on its printed surface; the board's thickness is ignored).
  X: the board's x (along its ``squares_x`` squares, left to right as printed). Y: up, the
  normal of the printed face (towards the cameras that see it). Z = X cross Y: the board's y,
  down the page as printed (lay the page's bottom edge facing the way +Z should point).
* `world_from_l_frame`: three points, e.g. the markers of an L-frame triangulated in the
  reference frame: the origin, a point along +X and a point along +Z, on the floor.
  `l_frame_corners` tells an L-frame's three markers apart: the corner (the origin) is the
  one whose arms meet closest to a right angle, the longer arm is +X, and +Z runs along the
  shorter arm's line, to whichever side puts the cameras above the floor (+Y up).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from capture.camera_model import CameraCalibration
from capture.charuco import BoardSpec, BoardView

#: An L-frame's arms must meet within this many degrees of a right angle.
L_FRAME_ANGLE_TOLERANCE_DEG = 10.0

__all__ = ["world_from_floor_board", "world_from_l_frame", "l_frame_corners", "align_cameras",
           "board_pose", "WORLD_FROM_BOARD_AXES"]

#: World axes as board axes (columns: world X, Y, Z in the board frame): X = x, Y = -z (out of
#: the printed face), Z = y.
WORLD_FROM_BOARD_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _transform(rotation: np.ndarray, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = np.asarray(translation, dtype=float).ravel()
    return out


def board_pose(camera: CameraCalibration, view: BoardView) -> np.ndarray:
    """(4, 4) board -> camera of a board view (`cv2.solvePnP`, planar IPPE refined by
    Levenberg-Marquardt, with the camera's lens)."""
    obj, img = view.object_points_m, view.image_points_px
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.matrix, camera.distortions,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError(f"no board pose from frame {view.frame}")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.matrix, camera.distortions, rvec, tvec)
    return _transform(cv2.Rodrigues(rvec)[0], tvec)


def world_from_floor_board(camera: CameraCalibration, view: BoardView, spec: BoardSpec
                           ) -> np.ndarray:
    """``world2ref`` (4, 4) from a view, by ``camera`` (calibrated in the reference frame), of
    the board ``spec`` lying on the floor; the world frame is described in the module
    docstring. ValueError if the camera is not above the board's face (a board seen from
    underneath cannot be on the floor)."""
    board2cam = board_pose(camera, view)
    ref2cam = camera.world2cam
    board2ref = np.linalg.inv(ref2cam) @ board2cam
    w, h = spec.size_m
    world2board = _transform(WORLD_FROM_BOARD_AXES, [w / 2, h / 2, 0.0])
    world2ref = board2ref @ world2board
    camera_in_world = np.linalg.inv(world2ref) @ np.append(camera.centre_world_m, 1.0)
    if camera_in_world[1] <= 0:
        raise ValueError("the camera sees the board from below its face")
    return world2ref


def world_from_l_frame(origin, x_end, z_end) -> np.ndarray:
    """``world2ref`` (4, 4) from three points (3,) in the reference frame, metres: the world
    origin, a point on the +X axis, and a point towards +Z (Z is made perpendicular to X).
    Y = Z cross X, normalised: with the three points on the floor, Y points up exactly when,
    looking down on the floor, +Z is a quarter turn clockwise from +X (the right-handed Y-up
    frame). ValueError if the points coincide or are (nearly) on one line."""
    o, px, pz = (np.asarray(p, dtype=float).reshape(3) for p in (origin, x_end, z_end))
    x = px - o
    z = pz - o
    if np.linalg.norm(x) < 1e-9 or np.linalg.norm(z) < 1e-9:
        raise ValueError("the L-frame's points must be distinct")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    if np.linalg.norm(y) < 1e-3 * np.linalg.norm(z):
        raise ValueError("the L-frame's three points are (nearly) on one line")
    y /= np.linalg.norm(y)
    return _transform(np.column_stack([x, y, np.cross(x, y)]), o)


def l_frame_corners(points_ref_m: np.ndarray, camera_centre_ref_m: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, x_end, z_end) for `world_from_l_frame` from an L-frame's three markers
    (3, 3) in any order (module docstring), seen by a camera at ``camera_centre_ref_m``.
    ValueError if no corner is within `L_FRAME_ANGLE_TOLERANCE_DEG` of a right angle or the
    arms are of equal length (then +X is ambiguous)."""
    pts = np.asarray(points_ref_m, dtype=float).reshape(3, 3)
    cosines = []
    for k in range(3):
        a, b = (pts[(k + 1) % 3] - pts[k], pts[(k + 2) % 3] - pts[k])
        cosines.append(abs(a @ b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    corner = int(np.argmin(cosines))
    angle_off = 90.0 - np.degrees(np.arccos(min(cosines[corner], 1.0)))
    if angle_off > L_FRAME_ANGLE_TOLERANCE_DEG:
        raise ValueError(f"the three points do not form an L: the squarest corner is "
                         f"{angle_off:.1f} degrees off a right angle")
    origin = pts[corner]
    ends = sorted((pts[(corner + 1) % 3], pts[(corner + 2) % 3]),
                  key=lambda p: -np.linalg.norm(p - origin))
    long_arm, short_arm = (np.linalg.norm(e - origin) for e in ends)
    if long_arm - short_arm < 0.05 * long_arm:
        raise ValueError(f"the L-frame's arms are of equal length ({long_arm:.3f} and "
                         f"{short_arm:.3f} m): +X is the longer one")
    x_end, z_end = ends
    up = np.cross(z_end - origin, x_end - origin)
    if up @ (np.asarray(camera_centre_ref_m, dtype=float) - origin) < 0:
        z_end = 2 * origin - z_end                  # +Z to the other side: Y towards the camera
    return origin, x_end, z_end


def world_is_the_camera(camera: CameraCalibration) -> bool:
    """The camera sits at its calibration world's origin, unturned (identity extrinsics): the
    world is still the camera's own frame (Y down, no floor), as a device's stored or a fresh
    stereo calibration gives it, not yet put in the world."""
    return bool(np.allclose(camera.rotation, 0.0) and np.allclose(camera.translation, 0.0))


def align_cameras(cameras: Sequence[CameraCalibration], world2ref: np.ndarray
                  ) -> tuple[CameraCalibration, ...]:
    """The cameras (calibrated in the reference frame) re-expressed in the world:
    ``world2cam = ref2cam @ world2ref``."""
    out = []
    for cam in cameras:
        world2cam = cam.world2cam @ np.asarray(world2ref, dtype=float)
        out.append(CameraCalibration(cam.name, cam.size, cam.matrix, cam.distortions,
                                     cv2.Rodrigues(world2cam[:3, :3])[0].ravel(),
                                     world2cam[:3, 3]))
    return tuple(out)
