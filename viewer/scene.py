"""What one frame shows (`FrameState`) and the `Scene` that draws it offscreen.

The scene knows nothing about files or the solver: a caller turns whatever it has (a BVH, a
live solve) into a `FrameState` of world points (Y up, metres) and gets back an image.

Drawing order: sky (the clear colour), the ground grid (1 m lines on Y = 0, re-centred under
the camera target), the character (shaded capsules along bones and spheres at joints, one
instanced draw call), the root trail; then, on top of everything (no depth test, so a marker
inside or behind the body stays visible), residual lines, solved markers and observed markers.
Markers, lines and sky are unlit, so their pixels hold the colour constants below exactly;
with multisampling off (the default) edges are not blended either.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from viewer.camera import OrbitCamera
from viewer.geometry import bone_frames, capsule, grid_lines
from viewer.gpu import INSTANCE_DTYPE, CapsuleInstances, FlatGeometry, Programs
from viewer.hud import draw_hud

# Colours, 8-bit RGB.
SKY = (190, 210, 232)
GRID = (128, 136, 148)
BONE = (222, 170, 120)
JOINT = (186, 74, 56)
TRAIL = (52, 92, 196)
OBSERVED = (30, 200, 90)
SOLVED = (226, 48, 210)
RESIDUAL = (250, 214, 20)

#: Capsule radius of a bone and sphere radius of a joint, metres.
BONE_RADIUS_M = 0.03
JOINT_RADIUS_M = 0.04
#: Half the side of the ground grid around the camera target, metres; grid line spacing.
GRID_HALF_EXTENT_M = 12.0
GRID_SPACING_M = 1.0
#: Direction towards the light (world, from above, front and right) and the ambient share.
LIGHT_DIR = np.array([0.4, 1.0, 0.6]) / np.linalg.norm([0.4, 1.0, 0.6])
AMBIENT = 0.4
#: Bones shorter than this are not drawn (CMU's zero-length hip and clavicle links).
_MIN_BONE_M = 1e-6


def _points(value, what: str) -> np.ndarray:
    points = np.zeros((0, 3)) if value is None else np.array(value, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what} must be (N, 3), got {points.shape}")
    points.setflags(write=False)
    return points


@dataclass(frozen=True, eq=False)
class FrameState:
    """Everything one rendered frame shows, world frame (Y up), metres.

    joints_m : (J, 3) joint positions; empty for no character
    parents : (J,) int, each joint's parent index, -1 for a root; a bone joins each joint to
        its parent
    markers_observed_m : (M, 3) measured marker positions, NaN rows hidden
    markers_solved_m : (M, 3) the solution's marker positions, NaN rows hidden; when both sets
        are given they pair up by row and a residual line joins each visible pair
    trail_m : (K, 3) a polyline (the root's recent positions)
    hud : lines of text drawn top-left
    """

    joints_m: np.ndarray = None  # type: ignore[assignment]
    parents: np.ndarray = None  # type: ignore[assignment]
    markers_observed_m: np.ndarray = None  # type: ignore[assignment]
    markers_solved_m: np.ndarray = None  # type: ignore[assignment]
    trail_m: np.ndarray = None  # type: ignore[assignment]
    hud: tuple[str, ...] = ()

    def __post_init__(self):
        joints = _points(self.joints_m, "joints_m")
        parents = np.array(() if self.parents is None else self.parents, dtype=np.int64)
        if parents.shape != (len(joints),) or np.any((parents < -1) | (parents >= len(joints))):
            raise ValueError(f"parents must be ({len(joints)},) indices or -1, got {parents}")
        if not np.all(np.isfinite(joints)):
            raise ValueError("joints_m must be finite")
        parents.setflags(write=False)
        observed = _points(self.markers_observed_m, "markers_observed_m")
        solved = _points(self.markers_solved_m, "markers_solved_m")
        if len(observed) and len(solved) and len(observed) != len(solved):
            raise ValueError(f"{len(observed)} observed markers but {len(solved)} solved ones")
        values = {"joints_m": joints, "parents": parents, "markers_observed_m": observed,
                  "markers_solved_m": solved, "trail_m": _points(self.trail_m, "trail_m"),
                  "hud": tuple(str(line) for line in self.hud)}
        for name, value in values.items():
            object.__setattr__(self, name, value)


def body_instances(joints_m: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Capsule instances (`viewer.gpu.INSTANCE_DTYPE`) of a skeleton: one capsule per bone of
    non-zero length, then one sphere per joint."""
    children = np.flatnonzero(parents >= 0)
    start, end = joints_m[parents[children]], joints_m[children]
    rot, length = bone_frames(start, end)
    keep = length > _MIN_BONE_M
    num_bones, num_joints = int(keep.sum()), len(joints_m)
    out = np.zeros(num_bones + num_joints, dtype=INSTANCE_DTYPE)
    out["start"] = np.concatenate([start[keep], joints_m])
    out["rot_columns"][:num_bones] = np.swapaxes(rot[keep], -1, -2)   # rows of the field
    out["rot_columns"][num_bones:] = np.eye(3)
    out["length"][:num_bones] = length[keep]
    out["radius"] = np.repeat([BONE_RADIUS_M, JOINT_RADIUS_M], [num_bones, num_joints])
    out["colour"] = np.repeat(np.array([BONE, JOINT]) / 255.0, [num_bones, num_joints], axis=0)
    return out


def residual_segments(observed_m: np.ndarray, solved_m: np.ndarray) -> np.ndarray:
    """(2 * P, 3) endpoints of a line from each observed marker to its solved partner, for the
    P rows where both are visible (finite)."""
    if not (len(observed_m) and len(solved_m)):
        return np.zeros((0, 3))
    both = np.all(np.isfinite(observed_m), axis=1) & np.all(np.isfinite(solved_m), axis=1)
    return np.stack([observed_m[both], solved_m[both]], axis=1).reshape(-1, 3)


def _framebuffer(ctx: moderngl.Context, size: tuple[int, int], samples: int
                 ) -> moderngl.Framebuffer:
    return ctx.framebuffer([ctx.renderbuffer(size, 4, samples=samples)],
                           ctx.depth_renderbuffer(size, samples=samples))


def _release_framebuffer(fbo: moderngl.Framebuffer) -> None:
    for attachment in (*fbo.color_attachments, fbo.depth_attachment):
        attachment.release()
    fbo.release()


def _visible(points_m: np.ndarray) -> np.ndarray:
    return points_m[np.all(np.isfinite(points_m), axis=1)]


class Scene:
    """Draws `FrameState`s into an offscreen framebuffer of ``size`` (width, height) pixels.

    camera : the `OrbitCamera` to draw with; a public attribute the caller may replace
    samples : multisampling (0: off, so pixel colours are exact)
    marker_px : marker disc diameter in pixels (default: 1/90 of the height, at least 3)
    line_px : width of residual and trail lines in pixels (grid lines are 1)
    """

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int] = (1280, 720),
                 camera: OrbitCamera | None = None, samples: int = 0,
                 marker_px: float | None = None, line_px: float = 2.0):
        width, height = (int(v) for v in size)
        if width < 1 or height < 1:
            raise ValueError(f"size must be positive, got {size}")
        self.ctx, self.size = ctx, (width, height)
        self.camera = OrbitCamera() if camera is None else camera
        self.marker_px = max(3.0, height / 90) if marker_px is None else float(marker_px)
        self.line_px = float(line_px)
        self._programs = Programs(ctx)
        self._fbo = _framebuffer(ctx, self.size, 0)
        self._msaa = _framebuffer(ctx, self.size, samples) if samples else None
        self._grid = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._grid.write(grid_lines(GRID_HALF_EXTENT_M, GRID_SPACING_M))
        self._body = CapsuleInstances(ctx, self._programs, capsule())
        self._trail = FlatGeometry(ctx, self._programs, moderngl.LINE_STRIP)
        self._residuals = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._solved = FlatGeometry(ctx, self._programs, moderngl.POINTS)
        self._observed = FlatGeometry(ctx, self._programs, moderngl.POINTS)

    def world2clip(self) -> np.ndarray:
        """(4, 4) the current camera's projection @ view."""
        width, height = self.size
        return self.camera.projection(width / height) @ self.camera.view()

    def render(self, state: FrameState) -> np.ndarray:
        """Draw ``state``; returns the image, (H, W, 3) uint8 RGB, row 0 at the top."""
        ctx, target = self.ctx, self._msaa or self._fbo
        target.use()
        ctx.viewport = (0, 0, *self.size)
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        ctx.clear(*(c / 255.0 for c in SKY), 1.0, depth=1.0)
        world2clip = self.world2clip()

        # The grid follows the target in whole spacings, so its lines stay on the metres.
        shift = np.eye(4)
        shift[[0, 2], 3] = np.round(np.asarray(self.camera.target)[[0, 2]] / GRID_SPACING_M
                                    ) * GRID_SPACING_M
        self._grid.render(world2clip @ shift, GRID)
        self._body.write(body_instances(state.joints_m, state.parents))
        self._body.render(world2clip, LIGHT_DIR, AMBIENT)
        self._trail.write(state.trail_m)
        self._trail.render(world2clip, TRAIL, line_px=self.line_px)

        ctx.disable(moderngl.DEPTH_TEST)
        self._residuals.write(residual_segments(state.markers_observed_m,
                                                state.markers_solved_m))
        self._residuals.render(world2clip, RESIDUAL, line_px=self.line_px)
        for points, geometry, colour in ((state.markers_solved_m, self._solved, SOLVED),
                                         (state.markers_observed_m, self._observed, OBSERVED)):
            geometry.write(_visible(points))
            geometry.render(world2clip, colour, point_px=self.marker_px)

        if self._msaa is not None:
            ctx.copy_framebuffer(self._fbo, self._msaa)
        raw = self._fbo.read(components=3, alignment=1)
        image = np.frombuffer(raw, dtype=np.uint8).reshape(self.size[1], self.size[0], 3)
        return draw_hud(np.ascontiguousarray(image[::-1]), state.hud)

    def release(self) -> None:
        """Free every GPU object of the scene (not the context)."""
        for owner in (self._grid, self._body, self._trail, self._residuals, self._solved,
                      self._observed, self._programs):
            owner.release()
        for fbo in (self._fbo, self._msaa):
            if fbo is not None:
                _release_framebuffer(fbo)

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
