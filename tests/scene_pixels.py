"""Reading a rendered scene's pixels in tests: what colour lands where the camera says.

Pixel checks rely on the scene's exactness (`viewer.scene`): multisampling off and sky, grid,
mesh, markers and lines unlit, so their pixels hold the colour constants byte for byte. A
line may land a pixel to either side of where it projects, so line checks look at the 3x3
neighbourhood of the projected pixel (`colours_near`). Images are (H, W, 3) uint8 RGB, row 0
at the top; pixel positions are continuous (x right, y down, `viewer.camera.project`).
"""

from __future__ import annotations

import numpy as np

from viewer.camera import project


def pixel_colour(image, xy) -> tuple[int, ...]:
    """The colour of the pixel that the position ``xy`` (2,) falls in."""
    return tuple(int(v) for v in image[int(xy[1]), int(xy[0])])


def colours_near(image, xy, radius: int = 1) -> set[tuple[int, ...]]:
    """The set of colours in the (2 radius + 1)^2 pixels around ``xy``."""
    col, row = int(xy[0]), int(xy[1])
    patch = image[row - radius:row + radius + 1, col - radius:col + radius + 1]
    return {tuple(int(v) for v in c) for c in patch.reshape(-1, 3)}


def image_colours(image) -> set[tuple[int, ...]]:
    """Every colour in the image."""
    return {tuple(int(v) for v in c) for c in np.unique(image.reshape(-1, 3), axis=0)}


def scene_projector(scene):
    """world points (N, 3) -> pixel positions (N, 2) under the scene's camera and size."""
    width, height = scene.size
    view, proj = scene.camera.view(), scene.camera.projection(width / height)
    return lambda points: project(points, view, proj, width, height)[0]
