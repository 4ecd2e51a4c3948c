"""What one frame shows (`FrameState`) and the `Scene` that draws it, offscreen or in a window.

The scene knows nothing about files or the solver: a caller turns whatever it has (a BVH, a
constraint file, a live solve) into a `FrameState` of world points (Y up, metres) and gets
back an image (`Scene.render`, offscreen) or a drawn window framebuffer (`Scene.present`). Both
run the same drawing code (`Scene.draw`); only the HUD differs in where its text is composed
(on the read-back image, or as a texture over the window).

Drawing order: sky (the clear colour), the ground grid (1 m lines on Y = 0, re-centred under
the camera target), the character (shaded capsules along bones and spheres at joints, one
instanced draw call), a point mesh's edges (a face's triangulated markers), contact discs on
the floor, the root trail and the trajectory paths, the key-frame ghosts (translucent bodies
of bones alone, `ghost_instances`: a depth-only pass, then one blended colour pass, so each
pixel shows the nearest ghost surface blended once over what is behind it); then, on top of
everything (no depth test, so a marker inside or behind the body stays visible), residual
lines, solved markers and observed markers. Markers, lines, the mesh, discs and sky are
unlit, so their pixels hold the colour constants below exactly; with multisampling off (the
default) edges are not blended either.

Every overlay is a layer (`LAYERS`) that `Scene.layers` switches on or off; the character and
the mesh are always drawn, the grid unless the scene is made without it (a face has no
floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from solver.frozen import set_frozen
from viewer.camera import OrbitCamera
from viewer.geometry import (bone_frames, capsule, floor_discs, grid_lines, mesh_segments,
                             polyline_segments)
from viewer.gpu import INSTANCE_DTYPE, CapsuleInstances, FlatGeometry, ImageOverlay, Programs
from viewer.hud import draw_hud, hud_rgba

# Colours, 8-bit RGB.
SKY = (190, 210, 232)
GRID = (128, 136, 148)
BONE = (222, 170, 120)
JOINT = (186, 74, 56)
TRAIL = (52, 92, 196)
OBSERVED = (30, 200, 90)
SOLVED = (226, 48, 210)
RESIDUAL = (250, 214, 20)
GHOST = (70, 90, 150)
PATH = (236, 112, 24)
CONTACT = (200, 30, 40)
MESH = (72, 78, 96)
#: Opacity of a key-frame ghost.
GHOST_ALPHA = 0.4
#: Segments and rings of a ghost's capsules: coarser than the body's (`viewer.geometry`), as
#: a software rasteriser's cost is mostly per vertex and a ghost is drawn twice.
GHOST_TESSELLATION = (10, 4)

#: The switchable layers, in the order of their number keys (1..7) in the window.
LAYERS = ("markers", "residuals", "trail", "ghosts", "paths", "contacts", "hud")

#: Capsule radius of a bone and sphere radius of a joint, metres.
BONE_RADIUS_M = 0.03
JOINT_RADIUS_M = 0.04
#: Radius of a contact disc, and its height above its point (clear of the grid in depth).
CONTACT_RADIUS_M = 0.07
CONTACT_LIFT_M = 0.003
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
    ghosts_m : (G, J, 3) extra bodies on the same ``parents`` (key frames), drawn translucent
    paths_m : polylines (K_i, 3) each (trajectory targets), NaN rows break a line
    contacts_m : (C, 3) contact points, drawn as discs on the floor under each (at its height)
    mesh_points_m : (P, 3) the points of a mesh (a face's markers), NaN rows hidden
    mesh_edges : (E, 2) int, the mesh's edges as lines between its points (row indices of
        ``mesh_points_m``); an edge with a hidden end is not drawn
    hud : lines of text drawn top-left
    """

    joints_m: np.ndarray = None  # type: ignore[assignment]
    parents: np.ndarray = None  # type: ignore[assignment]
    markers_observed_m: np.ndarray = None  # type: ignore[assignment]
    markers_solved_m: np.ndarray = None  # type: ignore[assignment]
    trail_m: np.ndarray = None  # type: ignore[assignment]
    hud: tuple[str, ...] = ()
    ghosts_m: np.ndarray = None  # type: ignore[assignment]
    paths_m: tuple[np.ndarray, ...] = ()
    contacts_m: np.ndarray = None  # type: ignore[assignment]
    mesh_points_m: np.ndarray = None  # type: ignore[assignment]
    mesh_edges: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        joints = _points(self.joints_m, "joints_m")
        parents = np.array(() if self.parents is None else self.parents, dtype=np.int64)
        if parents.shape != (len(joints),) or np.any((parents < -1) | (parents >= len(joints))):
            raise ValueError(f"parents must be ({len(joints)},) indices or -1, got {parents}")
        if not np.all(np.isfinite(joints)):
            raise ValueError("joints_m must be finite")
        observed = _points(self.markers_observed_m, "markers_observed_m")
        solved = _points(self.markers_solved_m, "markers_solved_m")
        if len(observed) and len(solved) and len(observed) != len(solved):
            raise ValueError(f"{len(observed)} observed markers but {len(solved)} solved ones")
        ghosts = (np.zeros((0, len(joints), 3)) if self.ghosts_m is None
                  else np.array(self.ghosts_m, dtype=float))
        if ghosts.ndim != 3 or ghosts.shape[1:] != (len(joints), 3) or not np.all(
                np.isfinite(ghosts)):
            raise ValueError(f"ghosts_m must be finite (G, {len(joints)}, 3), got "
                             f"{ghosts.shape}")
        mesh = _points(self.mesh_points_m, "mesh_points_m")
        edges = np.array(np.zeros((0, 2)) if self.mesh_edges is None else self.mesh_edges,
                         dtype=np.int64)
        if edges.ndim != 2 or edges.shape[1] != 2 or np.any((edges < 0) | (edges >= len(mesh))):
            raise ValueError(f"mesh_edges must be (E, 2) indices of the {len(mesh)} mesh "
                             f"points, got {edges.shape}")
        values = {"joints_m": joints, "parents": parents, "markers_observed_m": observed,
                  "markers_solved_m": solved, "trail_m": _points(self.trail_m, "trail_m"),
                  "hud": tuple(str(line) for line in self.hud), "ghosts_m": ghosts,
                  "paths_m": tuple(_points(p, "paths_m[i]") for p in self.paths_m),
                  "contacts_m": _points(self.contacts_m, "contacts_m"),
                  "mesh_points_m": mesh, "mesh_edges": edges}
        set_frozen(self, **values)


def _first_of_each(points: np.ndarray) -> np.ndarray:
    """(N,) bool, True at the first row of each distinct row of ``points`` (N, D), rows
    closer than `_MIN_BONE_M` in every coordinate counting as one."""
    first = np.zeros(len(points), dtype=bool)
    if len(points):
        first[np.unique(np.round(points / _MIN_BONE_M), axis=0, return_index=True)[1]] = True
    return first


def body_instances(joints_m: np.ndarray, parents: np.ndarray, bone_colour=BONE,
                   joint_colour=JOINT, distinct: bool = False) -> np.ndarray:
    """Capsule instances (`viewer.gpu.INSTANCE_DTYPE`) of a skeleton: one capsule per bone of
    non-zero length, then one sphere per joint; colours 8-bit RGB. ``distinct``: leave out a
    bone or joint at the same place as an earlier one (CMU's shoulders and neck leave the
    chest along one line; its hips coincide)."""
    children = np.flatnonzero(parents >= 0)
    start, end = joints_m[parents[children]], joints_m[children]
    rot, length = bone_frames(start, end)
    keep = length > _MIN_BONE_M
    spheres = joints_m
    if distinct:
        keep &= _first_of_each(np.concatenate([start, end], axis=1))
        spheres = joints_m[_first_of_each(joints_m)]
    num_bones, num_joints = int(keep.sum()), len(spheres)
    out = np.zeros(num_bones + num_joints, dtype=INSTANCE_DTYPE)
    out["start"] = np.concatenate([start[keep], spheres])
    out["rot_columns"][:num_bones] = np.swapaxes(rot[keep], -1, -2)   # rows of the field
    out["rot_columns"][num_bones:] = np.eye(3)
    out["length"][:num_bones] = length[keep]
    out["radius"] = np.repeat([BONE_RADIUS_M, JOINT_RADIUS_M], [num_bones, num_joints])
    out["colour"] = np.repeat(np.array([bone_colour, joint_colour]) / 255.0,
                              [num_bones, num_joints], axis=0)
    return out


def ghost_instances(ghosts_m: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Capsule instances of every ghost body (G, J, 3), all in `GHOST`: its bones only (their
    round ends make the joints; half the instances of a body), each place drawn once, as a
    translucent surface drawn twice at one depth would be blended twice. A joint without
    bones (a lone root) is a sphere."""
    parts = []
    for ghost in ghosts_m:
        body = body_instances(ghost, parents, GHOST, GHOST, distinct=True)
        bones = body[body["length"] > 0]
        parts.append(bones if len(bones) else body)
    return np.concatenate(parts) if parts else np.zeros(0, dtype=INSTANCE_DTYPE)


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


def _set_masks(target: moderngl.Framebuffer, size: tuple[int, int], colour: bool,
               depth: bool) -> None:
    """Set which buffers draws write to. moderngl applies a framebuffer's masks when it is
    bound, so it is bound again (and its viewport with it)."""
    target.color_mask = (colour,) * 4
    target.depth_mask = depth
    target.use()
    target.ctx.viewport = (0, 0, *size)


def _visible(points_m: np.ndarray) -> np.ndarray:
    return points_m[np.all(np.isfinite(points_m), axis=1)]


def _size(size) -> tuple[int, int]:
    width, height = (int(v) for v in size)
    if width < 1 or height < 1:
        raise ValueError(f"size must be positive, got {size}")
    return width, height


class Scene:
    """Draws `FrameState`s at ``size`` (width, height) pixels: into its own offscreen
    framebuffer (`render`) or into one the caller gives, such as a window's (`present`).

    camera : the `OrbitCamera` to draw with; a public attribute the caller may replace
    layers : the `LAYERS` drawn (default all); a public attribute, a frozenset of names
    samples : multisampling of the offscreen framebuffer (0: off, so pixel colours are exact)
    marker_px : marker disc diameter in pixels (default: 1/90 of the height, at least 3)
    line_px : width of residual, trail, path and mesh lines in pixels (grid lines are 1)
    grid : draw the ground grid (a public attribute)
    """

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int] = (1280, 720),
                 camera: OrbitCamera | None = None, samples: int = 0,
                 marker_px: float | None = None, line_px: float = 2.0, layers=LAYERS,
                 grid: bool = True):
        self.ctx, self.size = ctx, _size(size)
        self.grid = bool(grid)
        self.camera = OrbitCamera() if camera is None else camera
        self.layers = frozenset(layers)
        if not self.layers <= set(LAYERS):
            raise ValueError(f"unknown layers {sorted(self.layers - set(LAYERS))}; the layers "
                             f"are {', '.join(LAYERS)}")
        self._marker_px = marker_px
        self.line_px = float(line_px)
        self._samples = int(samples)
        self._programs = Programs(ctx)
        self._fbo = self._msaa = None
        self._make_framebuffers()
        self._grid = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._grid.write(grid_lines(GRID_HALF_EXTENT_M, GRID_SPACING_M))
        self._body = CapsuleInstances(ctx, self._programs, capsule())
        self._mesh = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._ghosts = CapsuleInstances(ctx, self._programs, capsule(*GHOST_TESSELLATION),
                                        capacity=512)
        self._ghosts_drawn = None                   # (ghosts_m, parents) in the buffer
        self._contacts = FlatGeometry(ctx, self._programs, moderngl.TRIANGLES)
        self._trail = FlatGeometry(ctx, self._programs, moderngl.LINE_STRIP)
        self._paths = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._residuals = FlatGeometry(ctx, self._programs, moderngl.LINES)
        self._solved = FlatGeometry(ctx, self._programs, moderngl.POINTS)
        self._observed = FlatGeometry(ctx, self._programs, moderngl.POINTS)
        self._hud = ImageOverlay(ctx, self._programs)

    @property
    def marker_px(self) -> float:
        return max(3.0, self.size[1] / 90) if self._marker_px is None else float(
            self._marker_px)

    def _make_framebuffers(self) -> None:
        self._fbo = _framebuffer(self.ctx, self.size, 0)
        self._msaa = _framebuffer(self.ctx, self.size, self._samples) if self._samples else None

    def resize(self, size: tuple[int, int]) -> None:
        """Draw at ``size`` (width, height) from now on (a resized window)."""
        size = _size(size)
        if size != self.size:
            for fbo in (self._fbo, self._msaa):
                if fbo is not None:
                    _release_framebuffer(fbo)
            self.size = size
            self._make_framebuffers()

    def world2clip(self) -> np.ndarray:
        """(4, 4) the current camera's projection @ view."""
        width, height = self.size
        return self.camera.projection(width / height) @ self.camera.view()

    def draw(self, state: FrameState, framebuffer: moderngl.Framebuffer | None = None
             ) -> None:
        """Draw ``state`` but its HUD into ``framebuffer`` (default: the offscreen one), whose
        size must be `size`."""
        ctx, on = self.ctx, self.layers
        target = framebuffer if framebuffer is not None else (self._msaa or self._fbo)
        target.use()
        ctx.viewport = (0, 0, *self.size)
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        ctx.depth_func = "<"
        ctx.clear(*(c / 255.0 for c in SKY), 1.0, depth=1.0)
        world2clip = self.world2clip()

        # The grid follows the target in whole spacings, so its lines stay on the metres.
        shift = np.eye(4)
        shift[[0, 2], 3] = np.round(np.asarray(self.camera.target)[[0, 2]] / GRID_SPACING_M
                                    ) * GRID_SPACING_M
        if self.grid:
            self._grid.render(world2clip @ shift, GRID)
        self._body.write(body_instances(state.joints_m, state.parents))
        self._body.render(world2clip, LIGHT_DIR, AMBIENT)
        self._mesh.write(mesh_segments(state.mesh_points_m, state.mesh_edges))
        self._mesh.render(world2clip, MESH, line_px=self.line_px)
        if "contacts" in on:
            self._contacts.write(floor_discs(_visible(state.contacts_m) + [0, CONTACT_LIFT_M, 0],
                                             CONTACT_RADIUS_M))
            self._contacts.render(world2clip, CONTACT)
        if "trail" in on:
            self._trail.write(state.trail_m)
            self._trail.render(world2clip, TRAIL, line_px=self.line_px)
        if "paths" in on:
            self._paths.write(polyline_segments(state.paths_m))
            self._paths.render(world2clip, PATH, line_px=self.line_px)
        if "ghosts" in on and len(state.ghosts_m):
            self._draw_ghosts(target, world2clip, state)

        ctx.disable(moderngl.DEPTH_TEST)
        if "residuals" in on:
            self._residuals.write(residual_segments(state.markers_observed_m,
                                                    state.markers_solved_m))
            self._residuals.render(world2clip, RESIDUAL, line_px=self.line_px)
        if "markers" in on:
            for points, geometry, colour in ((state.markers_solved_m, self._solved, SOLVED),
                                             (state.markers_observed_m, self._observed,
                                              OBSERVED)):
                geometry.write(_visible(points))
                geometry.render(world2clip, colour, point_px=self.marker_px)

    def _draw_ghosts(self, target: moderngl.Framebuffer, world2clip: np.ndarray,
                     state: FrameState) -> None:
        ctx = self.ctx
        drawn = self._ghosts_drawn                          # key frames rarely change
        if drawn is None or not (np.array_equal(drawn[0], state.ghosts_m)
                                 and np.array_equal(drawn[1], state.parents)):
            self._ghosts.write(ghost_instances(state.ghosts_m, state.parents))
            self._ghosts_drawn = (state.ghosts_m, state.parents)
        _set_masks(target, self.size, colour=False, depth=True)        # depth only
        self._ghosts.render(world2clip, LIGHT_DIR, AMBIENT)
        _set_masks(target, self.size, colour=True, depth=False)
        ctx.depth_func = "<="                                       # the nearest surface
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA,
                          moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
        self._ghosts.render(world2clip, LIGHT_DIR, AMBIENT, alpha=GHOST_ALPHA)
        _set_masks(target, self.size, colour=True, depth=True)
        ctx.disable(moderngl.BLEND)
        ctx.depth_func = "<"

    def render(self, state: FrameState) -> np.ndarray:
        """Draw ``state`` offscreen; returns the image, (H, W, 3) uint8 RGB, row 0 at the
        top, its HUD drawn on it."""
        self.draw(state)
        if self._msaa is not None:
            self.ctx.copy_framebuffer(self._fbo, self._msaa)
        raw = self._fbo.read(components=3, alignment=1)
        image = np.frombuffer(raw, dtype=np.uint8).reshape(self.size[1], self.size[0], 3)
        image = np.ascontiguousarray(image[::-1])
        return draw_hud(image, state.hud) if "hud" in self.layers else image

    def present(self, state: FrameState, framebuffer: moderngl.Framebuffer) -> None:
        """Draw ``state`` with its HUD into ``framebuffer`` (a window's ``ctx.screen``, of
        `size`); the caller swaps buffers."""
        self.draw(state, framebuffer)
        if "hud" in self.layers and state.hud:
            self._hud.render(hud_rgba(state.hud, self.size[1]), self.size)

    def release(self) -> None:
        """Free every GPU object of the scene (not the context)."""
        for owner in (self._grid, self._body, self._mesh, self._ghosts, self._contacts,
                      self._trail, self._paths, self._residuals, self._solved, self._observed,
                      self._hud, self._programs):
            owner.release()
        for fbo in (self._fbo, self._msaa):
            if fbo is not None:
                _release_framebuffer(fbo)

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
