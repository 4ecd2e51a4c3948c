"""Camera matrices and projection, OpenGL conventions, in the world frame (Y up, metres).

``world2cam`` (`look_at`) maps world points to the camera frame, which looks down its -Z with
+Y up; ``cam2clip`` (`perspective`) maps that to clip space with depth in [-1, 1] after the
divide. Matrices act on column vectors (``p_cam = world2cam @ [x, y, z, 1]``).

Pixel coordinates (`project`) are continuous, origin at the top-left corner of the image, x to
the right and y down: pixel ``image[row, col]`` covers ``col <= x < col + 1`` and
``row <= y < row + 1``, so a point falls in ``image[int(y), int(x)]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from solver.conventions import WORLD_UP


def _normalised(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def look_at(eye, target, up=WORLD_UP) -> np.ndarray:
    """world2cam (4, 4) of a camera at ``eye`` (3,) looking at ``target`` (3,), metres, with
    ``up`` (3,) projecting to the image's up direction (``gluLookAt``)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    forward = _normalised(target - eye)
    right = _normalised(np.cross(forward, up))
    true_up = np.cross(right, forward)
    world2cam = np.eye(4)
    world2cam[0, :3], world2cam[1, :3], world2cam[2, :3] = right, true_up, -forward
    world2cam[:3, 3] = -world2cam[:3, :3] @ eye
    return world2cam


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """cam2clip (4, 4), ``gluPerspective``: vertical field of view in degrees, aspect
    width / height, near and far clip distances in metres (0 < near < far)."""
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    cam2clip = np.zeros((4, 4))
    cam2clip[0, 0] = f / aspect
    cam2clip[1, 1] = f
    cam2clip[2, 2] = (far + near) / (near - far)
    cam2clip[2, 3] = 2.0 * far * near / (near - far)
    cam2clip[3, 2] = -1.0
    return cam2clip


def project(points_world, view: np.ndarray, proj: np.ndarray, width: int, height: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """Where world points land in an image.

    points_world : (N, 3) metres; view : world2cam (4, 4); proj : cam2clip (4, 4)
    width, height : image size in pixels
    Returns pixels (N, 2), continuous (x right, y down, origin top-left; see the module
    docstring), and depth (N,), the distance in front of the camera along its view axis in
    metres (negative behind the camera, where the pixel position is meaningless).
    """
    points = np.asarray(points_world, dtype=float).reshape(-1, 3)
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    cam = homogeneous @ view.T
    clip = cam @ proj.T
    ndc = clip[:, :2] / clip[:, 3:4]
    pixels = np.stack([(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height],
                      axis=1)
    return pixels, -cam[:, 2]


@dataclass(frozen=True)
class OrbitCamera:
    """A camera on a sphere around a target point.

    target : (3,) world point looked at, metres
    distance_m : from the target to the eye
    yaw_deg : about world +Y; 0 puts the eye on the target's +Z side, 90 on its +X side
    pitch_deg : elevation of the eye above the target's horizontal plane (positive: looking
        down)
    fov_y_deg : vertical field of view; near_m, far_m : clip distances
    """

    target: tuple[float, float, float] = (0.0, 1.0, 0.0)
    distance_m: float = 5.0
    yaw_deg: float = 0.0
    pitch_deg: float = 15.0
    fov_y_deg: float = 40.0
    near_m: float = 0.05
    far_m: float = 200.0

    def __post_init__(self):
        target = tuple(float(v) for v in self.target)
        if len(target) != 3 or not all(np.isfinite(target)):
            raise ValueError(f"target must be 3 finite numbers, got {self.target}")
        if not (0 < self.near_m < self.far_m and self.distance_m > 0
                and 0 < self.fov_y_deg < 180 and abs(self.pitch_deg) < 90):
            raise ValueError(f"impossible camera: {self}")
        object.__setattr__(self, "target", target)

    def eye(self) -> np.ndarray:
        """(3,) the camera position in the world, metres."""
        yaw, pitch = np.radians(self.yaw_deg), np.radians(self.pitch_deg)
        direction = np.array([np.cos(pitch) * np.sin(yaw), np.sin(pitch),
                              np.cos(pitch) * np.cos(yaw)])
        return np.asarray(self.target) + self.distance_m * direction

    def view(self) -> np.ndarray:
        """world2cam (4, 4)."""
        return look_at(self.eye(), self.target)

    def projection(self, aspect: float) -> np.ndarray:
        """cam2clip (4, 4) for an image of ``aspect`` = width / height."""
        return perspective(self.fov_y_deg, aspect, self.near_m, self.far_m)


def follow(camera: OrbitCamera, root_m) -> OrbitCamera:
    """The same camera orbiting the character's root position ``root_m`` (3,) instead."""
    return dataclasses.replace(camera, target=tuple(np.asarray(root_m, dtype=float)))


def frame_box(lo_m, hi_m, aspect: float, yaw_deg: float = 60.0, pitch_deg: float = 15.0,
              fov_y_deg: float = 40.0, margin: float = 1.1, min_distance_m: float = 0.5
              ) -> OrbitCamera:
    """An orbit camera that sees the whole axis-aligned box ``lo_m``..``hi_m`` (3,) each.

    The target is the box centre; the distance is the smallest at which every corner lies
    inside the view frustum, times ``margin``. A corner at camera-frame offset (x, y, z) from
    the target (z towards the eye) is inside when ``|x| <= (d - z) tan(fov_x / 2)`` and
    ``|y| <= (d - z) tan(fov_y / 2)``, which gives the smallest ``d`` in closed form.
    aspect : width / height of the image; min_distance_m : the closest the eye comes (a
    small box, a face, is seen from this distance before the margin).
    """
    lo, hi = np.asarray(lo_m, dtype=float), np.asarray(hi_m, dtype=float)
    centre = (lo + hi) / 2.0
    probe = OrbitCamera(tuple(centre), 1.0, yaw_deg, pitch_deg, fov_y_deg)
    rot = probe.view()[:3, :3]
    corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), axis=-1).reshape(-1, 3)
    offset = (corners - centre) @ rot.T                         # (8, 3) camera axes
    tan_y = np.tan(np.radians(fov_y_deg) / 2.0)
    needed = offset[:, 2] + np.maximum(np.abs(offset[:, 0]) / (tan_y * aspect),
                                       np.abs(offset[:, 1]) / tan_y)
    distance = margin * max(float(needed.max()), min_distance_m)
    return dataclasses.replace(probe, distance_m=distance, near_m=min(0.05, distance / 100),
                               far_m=max(200.0, distance * 10))
