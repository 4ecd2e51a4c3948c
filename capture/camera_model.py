"""One calibrated camera: the type the calibration, the stereo pipeline and the DepthAI source
share.

Conventions (`solver.conventions`, declared here once for cameras):

* World: right-handed, Y up, metres (`solver.conventions`).
* Camera frame: OpenCV's: x right, y down, z forward (the optical axis), metres.
* Extrinsics map world to camera: ``x_cam = R @ x_world + t`` with ``R`` from the Rodrigues
  vector ``rotation`` and ``t = translation`` in metres. This is the convention of Anipose /
  FreeMoCap ``calibration.toml`` files (`capture.calibration_file` reads and writes them).
* Pixels: (u, v) from the top-left corner of the image, u right, v down; ``size`` is
  (width, height).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from solver.frozen import set_frozen


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """name : the camera's name; size : (width, height) pixels
    matrix : (3, 3) intrinsics K; distortions : (N,) OpenCV distortion coefficients
    rotation : (3,) Rodrigues vector of R (world -> camera); translation : (3,) metres
    """

    name: str
    size: tuple[int, int]
    matrix: np.ndarray
    distortions: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        k = np.array(self.matrix, dtype=float)
        d = np.array(self.distortions, dtype=float).ravel()
        r = np.array(self.rotation, dtype=float).ravel()
        t = np.array(self.translation, dtype=float).ravel()
        if k.shape != (3, 3) or r.shape != (3,) or t.shape != (3,) or d.size not in (
                4, 5, 8, 12, 14):
            raise ValueError("matrix must be 3x3, rotation and translation 3-vectors, "
                             "distortions 4, 5, 8, 12 or 14 coefficients")
        w, h = (int(v) for v in self.size)
        if w <= 0 or h <= 0:
            raise ValueError(f"size must be positive, got {self.size}")
        arrays = {"matrix": k, "distortions": d, "rotation": r, "translation": t}
        for name, value in arrays.items():
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite")
        set_frozen(self, size=(w, h), **arrays)

    @property
    def rotation_matrix(self) -> np.ndarray:
        """R (3, 3), world -> camera."""
        return cv2.Rodrigues(self.rotation)[0]

    @property
    def world2cam(self) -> np.ndarray:
        """(4, 4) homogeneous world -> camera transform."""
        out = np.eye(4)
        out[:3, :3] = self.rotation_matrix
        out[:3, 3] = self.translation
        return out

    @property
    def centre_world_m(self) -> np.ndarray:
        """The camera's optical centre in the world, metres."""
        return -self.rotation_matrix.T @ self.translation

    @property
    def projection(self) -> np.ndarray:
        """(3, 4) P = K [R | t] for undistorted pixels."""
        return self.matrix @ self.world2cam[:3]

    def project(self, points_world_m: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points (N, 3), with the lens distortion applied."""
        pts = np.asarray(points_world_m, dtype=float).reshape(-1, 1, 3)
        pixels, _ = cv2.projectPoints(pts, self.rotation, self.translation, self.matrix,
                                      self.distortions)
        return pixels.reshape(-1, 2)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted pixels (N, 2) (same K, distortion removed) of distorted pixels."""
        pts = np.asarray(pixels, dtype=float).reshape(-1, 1, 2)
        return cv2.undistortPoints(pts, self.matrix, self.distortions,
                                   P=self.matrix).reshape(-1, 2)
