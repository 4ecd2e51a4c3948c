"""The headless viewer: camera and mesh maths by hand, the scene's pixels against where the
camera says things project, and `pantomap render` end to end.

Every GPU test draws on the one EGL context of the module-scoped ``ctx`` fixture; without EGL
they skip with the reason. Pixel checks rely on the scene's exactness: multisampling off and
sky, grid, markers and lines unlit, so their pixels hold the colour constants byte for byte.
A one-pixel line may land a pixel to either side of where it projects, so line checks look at
the 3x3 neighbourhood of the projected pixel.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from conftest import REPO_ROOT
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import write_c3d
from runtime.types.markers import MarkerTrack
from runtime.display.clip import auto_camera, markers_at_times, skeleton_points
from runtime.display.render import parse_frames, run_render, write_mp4
from scene_pixels import colours_near, image_colours, pixel_colour, scene_projector
from solver.errors import InputError
from viewer import context as viewer_context
from viewer.camera import OrbitCamera, follow, frame_box, look_at, perspective, project
from viewer.geometry import bone_frames, capsule, grid_lines, sphere
from viewer.hud import HUD_TEXT, draw_hud, hud_lines
from viewer.scene import (BONE_RADIUS_M, GRID, JOINT_RADIUS_M, OBSERVED, RESIDUAL, SKY,
                          SOLVED, FrameState, Scene, body_instances)

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
#: Stored render of the take's frame 0 at 320x240 (HUD included). It is this implementation's
#: own output, kept to catch unintended changes in how things look. After an intended change,
#: regenerate it and look at it before committing:
#:   .venv/bin/pantomap render recordings/takes/cmu_05_01.bvh --frame 0 --size 320x240 \
#:       --out tests/data/renders/cmu_05_01_f0.png
#: (or, without the CLI: .venv/bin/python -c "from runtime.display.render import run_render;
#:  run_render('recordings/takes/cmu_05_01.bvh', 'tests/data/renders/cmu_05_01_f0.png',
#:  frame=0, size=(320, 240))")
REFERENCE_F0 = REPO_ROOT / "tests" / "data" / "renders" / "cmu_05_01_f0.png"
#: Mean absolute difference allowed against the reference, in 8-bit levels (other Mesa
#: versions or drivers rasterise edges slightly differently).
REFERENCE_TOLERANCE = 2.0
#: The same over the pixels drawn in either image (`_drawn`), where edges weigh far more.
REFERENCE_DRAWN_TOLERANCE = 12.0


@pytest.fixture(scope="module")
def take():
    motion, _, _ = load_bvh_motion(TAKE)
    points, parents = skeleton_points(motion)
    return motion, points, parents


# --- camera ---------------------------------------------------------------------------------

def test_look_at_from_plus_z_is_a_translation():
    np.testing.assert_allclose(look_at([0, 0, 5], [0, 0, 0], [0, 1, 0]),
                               [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -5], [0, 0, 0, 1]],
                               atol=1e-12)


def test_look_at_from_plus_x_maps_world_axes_by_hand():
    # Looking down -X with Y up: camera right is world -Z, camera back (+Z) is world +X.
    world2cam = look_at([3, 0, 0], [0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(world2cam[:3, :3], [[0, 0, -1], [0, 1, 0], [1, 0, 0]],
                               atol=1e-12)
    np.testing.assert_allclose(world2cam @ [3, 0, 0, 1], [0, 0, 0, 1], atol=1e-12)


def test_perspective_by_hand_and_its_depth_range():
    cam2clip = perspective(90.0, 2.0, 1.0, 3.0)
    np.testing.assert_allclose(cam2clip, [[0.5, 0, 0, 0], [0, 1, 0, 0], [0, 0, -2, -3],
                                          [0, 0, -1, 0]], atol=1e-12)
    near, far = cam2clip @ [0, 0, -1, 1], cam2clip @ [0, 0, -3, 1]
    np.testing.assert_allclose([near[2] / near[3], far[2] / far[3]], [-1, 1])


def test_project_centre_edges_and_depth():
    camera = OrbitCamera(target=(0, 1, 0), distance_m=4.0, yaw_deg=0.0, pitch_deg=0.0,
                         fov_y_deg=90.0)
    top = np.tan(np.radians(45.0)) * 4.0                     # the top edge at the target
    pixels, depth = project([[0, 1, 0], [0, 1 + top, 0], [2 * top, 1, 0]], camera.view(),
                            camera.projection(2.0), 200, 100)
    np.testing.assert_allclose(pixels, [[100, 50], [100, 0], [200, 50]], atol=1e-9)
    np.testing.assert_allclose(depth, [4, 4, 4])


def test_orbit_yaw_pitch_and_follow():
    camera = OrbitCamera(target=(1, 2, 3), distance_m=2.0, yaw_deg=90.0, pitch_deg=30.0)
    np.testing.assert_allclose(camera.eye(), [1 + np.sqrt(3), 3, 3], atol=1e-12)
    moved = follow(camera, np.array([5.0, 0.9, -1.0]))
    np.testing.assert_allclose(moved.target, [5, 0.9, -1])
    np.testing.assert_allclose(moved.eye() - moved.target, camera.eye() - camera.target,
                               atol=1e-12)


def test_frame_box_fits_every_corner_tightly():
    lo, hi = np.array([-0.3, 0.0, -2.0]), np.array([0.5, 1.6, 2.5])
    camera = frame_box(lo, hi, 4 / 3, yaw_deg=60, pitch_deg=15, margin=1.0)
    corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), -1).reshape(-1, 3)
    pixels, depth = project(corners, camera.view(), camera.projection(4 / 3), 400, 300)
    assert np.all(depth > 0)
    assert np.all((pixels >= -1e-6) & (pixels <= [400 + 1e-6, 300 + 1e-6]))
    # Tight: some corner touches an edge of the image.
    np.testing.assert_allclose(min(pixels.min(), (np.array([400, 300]) - pixels).min()), 0,
                               atol=1e-6)


# --- geometry -------------------------------------------------------------------------------

def test_sphere_is_unit_and_wound_outwards():
    triangles = sphere().reshape(-1, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(triangles, axis=-1), 1.0, atol=1e-6)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert np.all(np.sum(normals * triangles.mean(axis=1), axis=-1) > 1e-6)


def test_capsule_rows_make_a_capsule_of_any_length_and_radius():
    rows = capsule()
    np.testing.assert_array_equal(np.unique(rows[:, 3]), [0, 1])
    radius, length = 0.05, 0.4
    local = radius * rows[:, :3] + length * rows[:, 3:] * [0, 1, 0]   # as the vertex shader
    nearest_on_axis = np.clip(local[:, 1], 0, length)
    distance = np.linalg.norm(local - nearest_on_axis[:, None] * [0, 1, 0], axis=1)
    np.testing.assert_allclose(distance, radius, atol=1e-6)
    np.testing.assert_allclose([local[:, 1].min(), local[:, 1].max()],
                               [-radius, length + radius], atol=1e-6)


def test_grid_lines_are_whole_metres_on_the_ground():
    segments = grid_lines(2.0).reshape(-1, 2, 3)
    assert segments.shape == (10, 2, 3)          # 5 lines along each horizontal axis
    np.testing.assert_array_equal(segments[..., 1], 0)
    np.testing.assert_array_equal(np.unique(segments[..., [0, 2]]), [-2, -1, 0, 1, 2])


def test_bone_frames_carry_plus_y_onto_the_bone():
    rng = np.random.default_rng(0)
    start = rng.normal(size=(6, 3))
    end = start + np.array([[0, 2, 0], [0, -1, 0], [1e-3, -1, 0], [3, 0, 0], [0, 0, 0],
                            [1, 1, 1]])
    rot, length = bone_frames(start, end)
    np.testing.assert_allclose(length, np.linalg.norm(end - start, axis=1))
    np.testing.assert_allclose(start + rot @ [0, 1, 0] * length[:, None], end, atol=1e-12)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3),
                                                                             rot.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)
    np.testing.assert_array_equal(rot[4], np.eye(3))


# --- context and HUD ------------------------------------------------------------------------

def test_no_display_chooses_egl(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer_context, "_egl_context", lambda: "egl")
    assert viewer_context.create_context() == "egl"


def test_no_egl_is_a_clear_error(monkeypatch):
    def fail(**kwargs):
        raise Exception("eglGetDisplay failed")                 # as glcontext raises it
    monkeypatch.setattr(viewer_context.moderngl, "create_context", fail)
    with pytest.raises(RuntimeError, match="EGL.*eglGetDisplay failed.*libegl1"):
        viewer_context.create_context(headless=True)


def test_a_window_without_glfw_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setitem(sys.modules, "glfw", None)            # import glfw fails
    monkeypatch.delitem(sys.modules, "viewer.window", raising=False)
    with pytest.raises(RuntimeError, match="glfw"):
        viewer_context.create_context(headless=False)


def test_hud_lines_and_text_drawn_top_left():
    assert hud_lines(frame=3, num_frames=10, fps=30.0, solve_ms=2.5, lag_ms=40.0,
                     dropped=1) == ("frame 3/10   30 fps", "solve 2.5 ms   lag 40 ms   dropped 1")
    assert hud_lines() == ()
    image = np.full((240, 320, 3), SKY, dtype=np.uint8)
    draw_hud(image, ("frame 0",))
    changed = np.argwhere(np.any(image != SKY, axis=-1))
    assert changed[:, 0].max() < 40 and changed[:, 1].max() < 160
    assert HUD_TEXT in image_colours(image)


# --- scene ----------------------------------------------------------------------------------

def test_empty_scene_is_only_sky_and_grid(ctx):
    camera = OrbitCamera(target=(0, 0, 0), distance_m=6.0, yaw_deg=30, pitch_deg=15)
    with Scene(ctx, (320, 240), camera) as scene:
        image = scene.render(FrameState())
        to_pixels = scene_projector(scene)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert image_colours(image) == {SKY, GRID}
    np.testing.assert_array_equal(image[:20], np.broadcast_to(SKY, (20, 320, 3)))
    origin, cell_centre = to_pixels([[0, 0, 0], [0.5, 0, 0.5]])
    assert GRID in colours_near(image, origin)
    assert colours_near(image, cell_centre, radius=3) == {SKY}


def test_character_covers_its_root_and_feet_and_nothing_far_away(ctx, take):
    motion, points, parents = take
    camera = auto_camera(points, None, 320 / 240)
    with Scene(ctx, (320, 240), camera) as scene:
        image = scene.render(FrameState(points[0], parents))
        to_pixels = scene_projector(scene)
    names = motion.skeleton.names
    joints = [names.index(n) for n in ("Hips", "LeftFoot", "RightFoot", "LeftToeBase",
                                       "RightToeBase")]
    for xy in to_pixels(points[0, joints]):
        assert pixel_colour(image, xy) not in (SKY, GRID)
    body = np.all(image != SKY, axis=-1) & np.all(image != GRID, axis=-1)
    rows, cols = np.nonzero(body)
    projected = to_pixels(points[0])
    lo, hi = projected.min(axis=0) - 8, projected.max(axis=0) + 8
    assert body.sum() > 200
    assert np.all((cols >= lo[0]) & (cols <= hi[0]) & (rows >= lo[1]) & (rows <= hi[1]))


def test_body_instances_skip_zero_length_bones():
    joints = np.array([[0.0, 0, 0], [0, 0, 0], [0, 1, 0]])     # root, a zero-length link, tip
    instances = body_instances(joints, np.array([-1, 0, 1]))
    np.testing.assert_array_equal(instances["length"], [1, 0, 0, 0])
    np.testing.assert_allclose(instances["radius"], [BONE_RADIUS_M] + [JOINT_RADIUS_M] * 3)
    np.testing.assert_array_equal(instances["start"], [[0, 0, 0], *joints])
    np.testing.assert_array_equal(instances["rot_columns"][0, 1], [0, 1, 0])   # +Y column
    # Distinct: a bone or joint where an earlier one is drawn is left out.
    joints = np.array([[0.0, 0, 0], [0, 0, 0], [0, 1, 0], [0, 1, 0]])
    instances = body_instances(joints, np.array([-1, 0, 0, 0]), distinct=True)
    np.testing.assert_array_equal(instances["length"], [1, 0, 0])
    np.testing.assert_array_equal(instances["start"], [[0, 0, 0], [0, 0, 0], [0, 1, 0]])


def test_observed_and_solved_markers_and_their_residuals(ctx):
    observed = np.array([[-1.0, 1.0, 0.0], [0.0, 1.5, 0.0], [np.nan] * 3])
    solved = np.array([[-1.0, 0.5, 0.0], [0.8, 1.5, 0.0], [1.0, 0.6, 0.0]])
    camera = OrbitCamera(target=(0, 1, 0), distance_m=4.0, yaw_deg=0, pitch_deg=5)
    with Scene(ctx, (320, 240), camera, marker_px=9) as scene:
        image = scene.render(FrameState(markers_observed_m=observed, markers_solved_m=solved))
        to_pixels = scene_projector(scene)
    for xy in to_pixels(observed[:2]):
        assert pixel_colour(image, xy) == OBSERVED
    for xy in to_pixels(solved):
        assert pixel_colour(image, xy) == SOLVED
    midpoints = (observed[:2] + solved[:2]) / 2
    for xy in to_pixels(midpoints):
        assert RESIDUAL in colours_near(image, xy)
    # The hidden observed marker has neither a disc nor a residual line.
    assert RESIDUAL not in colours_near(image, to_pixels((solved[2:] + [[0, 0.3, 0]]))[0],
                                        radius=3)
    assert image_colours(image) <= {SKY, GRID, OBSERVED, SOLVED, RESIDUAL}


def test_multisampling_still_clears_to_the_sky(ctx):
    with Scene(ctx, (160, 120), OrbitCamera(pitch_deg=10), samples=4) as scene:
        image = scene.render(FrameState())
    np.testing.assert_array_equal(image[:10], np.broadcast_to(SKY, (10, 160, 3)))
    assert len(image_colours(image)) > 2                  # blended grid edges


# --- pantomap render ------------------------------------------------------------------------

def test_render_png_mp4_and_sheet(ctx, tmp_path):
    png, mp4, sheet = tmp_path / "f0.png", tmp_path / "clip.mp4", tmp_path / "sheet.png"
    run_render(TAKE, png, frame=0, size=(320, 240), ctx=ctx)
    run_render(TAKE, mp4, frames="20:30", size="320x240", ctx=ctx)
    run_render(TAKE, sheet, sheet=4, size=(320, 240), ctx=ctx)
    frame0 = cv2.imread(str(png))
    assert frame0.shape == (240, 320, 3)
    video = cv2.VideoCapture(str(mp4))
    frames = []
    while True:
        ok, image = video.read()
        if not ok:
            break
        frames.append(image)
    video.release()
    assert len(frames) == 10
    assert {f.shape for f in frames} == {(240, 320, 3)}
    grid = cv2.imread(str(sheet))
    assert grid.shape == (480, 640, 3)
    # One camera for the whole output, so the sheet's first cell is the frame-0 render.
    np.testing.assert_array_equal(grid[:240, :320], frame0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4", "f0.png", "sheet.png"]


def test_c3d_markers_are_drawn_at_the_frame_of_the_same_time(ctx, tmp_path, take):
    motion, points, _ = take
    names = motion.skeleton.names
    joints = [names.index(n) for n in ("Head", "LeftHand", "RightToeBase")]
    # Markers at 60 Hz on three joints: sample 2i is frame i's time.
    upsampled = np.repeat(points[:, joints], 2, axis=0)
    write_c3d(tmp_path / "m.c3d", MarkerTrack(("HEAD", "LHAND", "RTOE"), upsampled, 60.0,
                                              "test"))
    out = tmp_path / "m.png"
    run_render(TAKE, out, frame=40, size=(320, 240), markers_c3d=tmp_path / "m.c3d", ctx=ctx)
    image = cv2.imread(str(out))[..., ::-1]
    camera = auto_camera(points, upsampled[::2], 320 / 240)
    pixels, _ = project(points[40, joints], camera.view(), camera.projection(320 / 240), 320,
                        240)
    for xy in pixels:
        assert pixel_colour(image, xy) == OBSERVED


def test_markers_pair_with_frames_by_time():
    track = MarkerTrack(("A",), np.arange(3.0)[:, None, None] * [[[1, 0, 0]]], 10.0, "t")
    at = markers_at_times(track, np.array([0.0, 0.1, 0.14, 0.26, -0.2]))
    np.testing.assert_array_equal(at[:, 0, 0], [0, 1, 1, np.nan, np.nan])


def test_render_matches_the_stored_reference(ctx, tmp_path):
    out = tmp_path / "f0.png"
    run_render(TAKE, out, frame=0, size=(320, 240), ctx=ctx)
    new, reference = cv2.imread(str(out)), cv2.imread(str(REFERENCE_F0))
    assert reference is not None and new.shape == reference.shape
    new, reference = new.astype(int), reference.astype(int)
    difference = np.abs(new - reference).mean()
    np.testing.assert_array_less(difference, REFERENCE_TOLERANCE)
    # what is drawn, not the background, must match too: a render with the body erased
    # differs by 76 levels there (and by 11 over the whole image)
    drawn_ref, drawn_new = _drawn(reference), _drawn(new)
    both = drawn_ref | drawn_new
    assert drawn_ref.sum() > 5000
    assert (drawn_ref & drawn_new).sum() / both.sum() > 0.95
    np.testing.assert_array_less(np.abs(new - reference)[both].mean(), REFERENCE_DRAWN_TOLERANCE)


def _drawn(image: np.ndarray) -> np.ndarray:
    """(H, W) pixels that differ from their row's background (the first column: the sky's
    vertical gradient) by more than 12 levels: the body, the floor and its grid."""
    return np.abs(image - image[:, :1]).max(axis=2) > 12


BAD = [
    (dict(bvh_path=REPO_ROOT / "missing.bvh", out="f.png"), "missing.bvh"),
    (dict(out="f.png", frame=150), "no frame 150"),
    (dict(out="f.png", frame=-1), "no frame -1"),
    (dict(out="f.png", size="0x0"), "--size"),
    (dict(out="f.png", size="wide"), "--size"),
    (dict(out="f.png", size=(320, 240, 3)), "--size"),
    (dict(out="f.mp4", size=(321, 240)), "even"),
    (dict(out="f.gif"), "unknown output type '.gif'"),
    (dict(out="f"), "unknown output type"),
    (dict(out="f.png", frames="0:10"), "--frames"),
    (dict(out="f.mp4", frame=3), "--frame"),
    (dict(out="f.mp4", frames="10:5"), "10:5"),
    (dict(out="f.mp4", frames="0:151"), "0:151"),
    (dict(out="f.mp4", frames="a:b"), "--frames"),
    (dict(out="f.mp4", sheet=4), "--sheet"),
    (dict(out="f.png", sheet=0), "--sheet"),
    (dict(out="f.png", sheet=11, frames="0:10"), "--sheet"),
    (dict(out="f.png", markers_c3d="missing.c3d"), "missing.c3d"),
    (dict(out="nowhere/f.png"), "does not exist"),
]


@pytest.mark.parametrize("kwargs, message", BAD, ids=[m for _, m in BAD])
def test_bad_input_is_an_input_error_and_writes_nothing(ctx, tmp_path, monkeypatch, kwargs,
                                                       message):
    monkeypatch.chdir(tmp_path)
    kwargs = {"bvh_path": TAKE, "size": (64, 48), "ctx": ctx, **kwargs}
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        run_render(**kwargs)
    assert list(tmp_path.iterdir()) == []


def test_a_failure_while_encoding_leaves_no_file(tmp_path):
    def images():
        for _ in range(3):
            yield np.zeros((48, 64, 3), dtype=np.uint8)
        raise RuntimeError("renderer lost")

    with pytest.raises(RuntimeError, match="renderer lost"):
        write_mp4(tmp_path / "clip.mp4", images(), 30.0, (64, 48))
    assert list(tmp_path.iterdir()) == []


def test_frame_ranges():
    assert parse_frames(None, 5, "x") == range(5)
    assert parse_frames("2:", 5, "x") == range(2, 5)
    assert parse_frames(":3", 5, "x") == range(3)
    assert parse_frames((1, 4), 5, "x") == range(1, 4)
