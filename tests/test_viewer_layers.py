"""The scene's constraint layers (key-frame ghosts, trajectory paths, contact discs), layer
switching, the window HUD's image, and a constraint file drawn by `pantomap render`.

Pixel checks as in test_viewer.py: multisampling off, flat colours exact; a ghost is lit and
blended, so its expected colour is worked out from the shading and blending formulas.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import REPO_ROOT
from runtime.display.clip import load_clip, skeleton_points
from runtime.formats.bvh import load_bvh_motion
from runtime.display.render import run_render
from scene_pixels import colours_near, image_colours, pixel_colour
from solver.errors import InputError
from viewer.camera import OrbitCamera, project
from viewer.geometry import floor_discs, polyline_segments
from viewer.hud import draw_hud, hud_lines, hud_rgba
from viewer.scene import (AMBIENT, CONTACT, GHOST, GHOST_ALPHA, GRID, LAYERS, LIGHT_DIR,
                          OBSERVED, PATH, RESIDUAL, SKY, SOLVED, TRAIL, FrameState, Scene)

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
SIZE = (320, 240)
CAMERA = OrbitCamera(target=(0.0, 1.0, 0.0), distance_m=4.0, yaw_deg=0.0, pitch_deg=10.0)
#: Shading of a tessellated sphere differs from the exact sphere's by a few levels.
SHADING_TOLERANCE = 4


def _render(ctx, state, layers=LAYERS, camera=CAMERA):
    with Scene(ctx, SIZE, camera, layers=layers) as scene:
        image = scene.render(state)
        width, height = SIZE
        view, proj = scene.camera.view(), scene.camera.projection(width / height)
    return image, lambda points: project(points, view, proj, width, height)[0]


def _ghost_over(background, centre, camera=CAMERA):
    """A ghost sphere's colour where the ray through its centre meets it: there the normal
    points at the eye; lit as the shaded program does, then blended over ``background``."""
    normal = camera.eye() - centre
    normal /= np.linalg.norm(normal)
    lit = np.asarray(GHOST) * (AMBIENT + (1 - AMBIENT) * max(float(normal @ LIGHT_DIR), 0.0))
    return GHOST_ALPHA * lit + (1 - GHOST_ALPHA) * np.asarray(background)


# --- geometry -------------------------------------------------------------------------------

def test_floor_discs_lie_flat_round_their_centres_facing_up():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.2, -3.0]])
    triangles = floor_discs(centres, 0.1, segments=8).reshape(2, 8, 3, 3)
    np.testing.assert_allclose(triangles[..., 1], centres[:, 1, None, None] + 0 * triangles[
        ..., 1], atol=1e-7)
    np.testing.assert_allclose(triangles[:, :, 0], np.broadcast_to(centres[:, None], (2, 8, 3)),
                               atol=1e-7)
    rim = np.linalg.norm(triangles[:, :, 1:] - centres[:, None, None], axis=-1)
    np.testing.assert_allclose(rim, 0.1, atol=1e-6)
    normals = np.cross(triangles[..., 1, :] - triangles[..., 0, :],
                       triangles[..., 2, :] - triangles[..., 0, :])
    assert np.all(normals[..., 1] > 0)                # counter-clockwise seen from above


def test_polyline_segments_join_neighbours_and_break_at_nan():
    line = [[0, 0, 0], [1, 0, 0], [np.nan] * 3, [2, 0, 0], [3, 0, 0]]
    segments = polyline_segments([line, [[5, 5, 5]], [[0, 1, 0], [0, 2, 0]]])
    np.testing.assert_array_equal(segments, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0],
                                             [0, 1, 0], [0, 2, 0]])
    assert polyline_segments([]).shape == (0, 3)


def test_frame_state_checks_the_new_layers():
    joints = np.zeros((2, 3))
    with pytest.raises(ValueError, match="ghosts_m"):
        FrameState(joints, [-1, 0], ghosts_m=np.zeros((1, 3, 3)))
    with pytest.raises(ValueError, match="ghosts_m"):
        FrameState(joints, [-1, 0], ghosts_m=np.full((1, 2, 3), np.nan))
    with pytest.raises(ValueError, match="contacts_m"):
        FrameState(contacts_m=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="paths_m"):
        FrameState(paths_m=(np.zeros(4),))
    with pytest.raises(ValueError, match="unknown layers"):
        Scene(None, SIZE, layers=("markers", "bones"))


# --- pixels ---------------------------------------------------------------------------------

def test_a_ghost_is_the_shaded_body_blended_over_the_sky(ctx):
    body, ghost = np.array([[-1.2, 1.0, 0.0]]), np.array([0.6, 1.3, 0.0])
    image, to_pixels = _render(ctx, FrameState(body, [-1], ghosts_m=[[ghost]]))
    np.testing.assert_allclose(pixel_colour(image, to_pixels([ghost])[0]),
                               _ghost_over(SKY, ghost), atol=SHADING_TOLERANCE)
    assert pixel_colour(image, to_pixels([ghost + [0, 0.1, 0]])[0]) == SKY   # radius 4 cm


def test_a_ghost_blends_once_where_its_own_parts_overlap(ctx):
    # Where two bones meet their round ends overlap: the nearest surface is blended, once,
    # so the joint looks as the middle of a bone does. (The body stands aside.)
    joints = np.array([[0.0, 1.0, 0.0], [0.4, 1.3, 0.0], [0.8, 1.0, 0.0]])
    aside = [-1.5, 0.0, 0.0]
    chain, to_pixels = _render(ctx, FrameState(joints + aside, [-1, 0, 1],
                                               ghosts_m=joints[None]))
    once = _ghost_over(SKY, joints[1])
    lit = (once - (1 - GHOST_ALPHA) * np.asarray(SKY)) / GHOST_ALPHA
    twice = GHOST_ALPHA * lit + (1 - GHOST_ALPHA) * once          # blended over itself
    assert np.abs(once - twice).max() > 3 * SHADING_TOLERANCE    # the test can tell
    np.testing.assert_allclose(pixel_colour(chain, to_pixels(joints[1:2])[0]), once,
                               atol=SHADING_TOLERANCE)
    # Two children at one place (CMU's neck and shoulders): their bones are drawn once.
    bone, _ = _render(ctx, FrameState(joints[:2] + aside, [-1, 0], ghosts_m=joints[None, :2]))
    doubled = np.concatenate([joints[:2], joints[1:2]])
    twice_drawn, _ = _render(ctx, FrameState(doubled + aside, [-1, 0, 0],
                                             ghosts_m=doubled[None]))
    middle = to_pixels([joints[:2].mean(axis=0)])[0]
    assert pixel_colour(bone, middle) != SKY
    np.testing.assert_array_equal(pixel_colour(twice_drawn, middle), pixel_colour(bone, middle))


def test_a_ghost_in_front_tints_the_body_and_one_behind_is_hidden(ctx):
    body = np.array([[0.0, 1.0, 0.0]])
    towards_eye = CAMERA.eye() - body[0]
    towards_eye *= 0.3 / np.linalg.norm(towards_eye)      # 30 cm along the ray to the eye
    plain, to_pixels = _render(ctx, FrameState(body, [-1]))
    xy = to_pixels(body)[0]
    behind, _ = _render(ctx, FrameState(body, [-1], ghosts_m=[body - towards_eye]))
    front, _ = _render(ctx, FrameState(body, [-1], ghosts_m=[body + towards_eye]))
    assert pixel_colour(behind, xy) == pixel_colour(plain, xy)
    np.testing.assert_allclose(pixel_colour(front, xy),
                               _ghost_over(pixel_colour(plain, xy), body[0] + towards_eye),
                               atol=SHADING_TOLERANCE)


def test_contact_discs_on_the_floor(ctx):
    contacts = np.array([[0.5, 0.0, 0.3], [-0.7, 0.0, -0.5]])
    image, to_pixels = _render(ctx, FrameState(contacts_m=contacts))
    for xy in to_pixels(contacts):
        assert pixel_colour(image, xy) == CONTACT
    # 7 cm radius: 12 cm away is floor again.
    assert pixel_colour(image, to_pixels([contacts[0] + [0.12, 0, 0]])[0]) in (SKY, GRID)
    assert image_colours(image) == {SKY, GRID, CONTACT}


def test_trajectory_paths_are_lines_broken_at_missing_targets(ctx):
    path = np.array([[-1.0, 0.5, 0.0], [0.0, 0.8, 0.0], [np.nan] * 3, [0.5, 1.5, 0.0],
                     [1.0, 1.5, 0.0]])
    image, to_pixels = _render(ctx, FrameState(paths_m=(path,)))
    for a, b in ((0, 1), (3, 4)):
        assert PATH in colours_near(image, to_pixels([(path[a] + path[b]) / 2])[0])
    # Nothing joins the pieces across the missing target.
    assert PATH not in colours_near(image, to_pixels([(path[1] + path[3]) / 2])[0], radius=3)
    assert image_colours(image) == {SKY, GRID, PATH}


def _everything():
    joints = np.array([[0.0, 1.0, 0.0], [0.0, 1.5, 0.0]])
    return FrameState(joints, [-1, 0], markers_observed_m=[[0.8, 1.2, 0.0]],
                      markers_solved_m=[[0.8, 1.6, 0.0]],
                      trail_m=[[-1.5, 0.3, 0.0], [-0.8, 0.3, 0.0]],
                      hud=("frame 1",), ghosts_m=[joints + [1.4, 0, 0]],
                      paths_m=([[-1.5, 1.8, 0.0], [-0.5, 1.8, 0.0]],),
                      contacts_m=[[0.4, 0.0, 0.5]])


#: Each flat layer and the colours only it draws.
LAYER_COLOURS = {"markers": {SOLVED, OBSERVED}, "residuals": {RESIDUAL}, "trail": {TRAIL},
                 "paths": {PATH}, "contacts": {CONTACT}}
#: Where the HUD's text lies (the scene has sky there).
HUD_CORNER = (slice(0, 30), slice(0, 120))


@pytest.mark.parametrize("layer", LAYERS)
def test_each_layer_switches_off_alone(ctx, layer):
    state = _everything()
    every, to_pixels = _render(ctx, state)
    without, _ = _render(ctx, state, layers=set(LAYERS) - {layer})
    if layer == "ghosts":
        xy = to_pixels(state.ghosts_m[0, 1:])[0]
        np.testing.assert_allclose(pixel_colour(every, xy),
                                   _ghost_over(SKY, state.ghosts_m[0, 1]),
                                   atol=SHADING_TOLERANCE)
        assert pixel_colour(without, xy) == SKY
    elif layer == "hud":
        assert np.any(every[HUD_CORNER] != SKY)
        np.testing.assert_array_equal(without[HUD_CORNER],
                                      np.broadcast_to(SKY, without[HUD_CORNER].shape))
    else:
        assert LAYER_COLOURS[layer] <= image_colours(every)
        assert not LAYER_COLOURS[layer] & image_colours(without)
    for other, colours in LAYER_COLOURS.items():
        if other != layer:
            assert colours <= image_colours(without)
    if layer != "hud":
        assert np.any(without[HUD_CORNER] != SKY)


def test_hud_image_lays_over_as_draw_hud_draws():
    lines = hud_lines(frame=12, num_frames=150, fps=30.0, solve_ms=1.5, lag_ms=33.0,
                      dropped=2)
    background = np.full((240, 320, 3), SKY, dtype=np.uint8)
    drawn = draw_hud(background.copy(), lines).astype(float)
    overlay = hud_rgba(lines, 240).astype(float)
    h, w = overlay.shape[:2]
    laid = background.astype(float)
    laid[:h, :w] = overlay[..., :3] + (1 - overlay[..., 3:] / 255) * laid[:h, :w]
    np.testing.assert_allclose(laid, drawn, atol=1.5)
    assert np.any(drawn != SKY) and hud_rgba((), 240).shape == (0, 0, 4)


# --- constraint files -----------------------------------------------------------------------

CONSTRAINTS = """
frames = 150
fps = 30

[keyframes]
bvh = "{take}"
frames = [0, 75, 149]
source_frames = [0, 75, 149]

[[position]]
joint = "LeftHand"
start = 0
end = 149
bvh = "{take}"

[[position]]
joint = "Head"
frame = 40
target = [0.0, 1.7, 0.0]

[[contact]]
joint = "RightToeBase"
start = 10
end = 20

[[contact]]
joint = "LeftToeBase"
start = 30
end = 40
ground = 0.05
"""


@pytest.fixture(scope="module")
def constraint_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("constraints") / "c.toml"
    path.write_text(CONSTRAINTS.format(take=TAKE.as_posix()))
    return path


def test_clip_of_a_constraint_file(constraint_file):
    motion, _, _ = load_bvh_motion(TAKE)
    points, parents = skeleton_points(motion)
    clip = load_clip(TAKE, constraints=constraint_file)
    names = motion.skeleton.names
    # Key poses taken from the take itself: the ghosts are its frames 0, 75 and 149.
    np.testing.assert_allclose(clip.ghosts_m, points[[0, 75, 149]], atol=1e-9)
    # Only the multi-frame target is a path: the left hand's track.
    assert len(clip.paths_m) == 1
    np.testing.assert_allclose(clip.paths_m[0], points[:, names.index("LeftHand")],
                               atol=1e-9)
    right, left = names.index("RightToeBase"), names.index("LeftToeBase")
    np.testing.assert_array_equal(clip.contact_spans, [[10, 20], [30, 40]])
    np.testing.assert_allclose(clip.contact_points_m[0, [0, 2]],
                               points[10:21, right].mean(axis=0)[[0, 2]])
    np.testing.assert_allclose(clip.contact_points_m[:, 1], [0.0, 0.05])
    np.testing.assert_allclose(clip.contact_points_m[1, [0, 2]],
                               points[30:41, left].mean(axis=0)[[0, 2]])
    # A contact is drawn while it holds.
    assert [len(clip.state(i).contacts_m) for i in (9, 10, 20, 21, 35)] == [0, 1, 1, 0, 1]


def test_a_constraint_file_for_another_motion_is_refused(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text("frames = 300\nfps = 30\n")
    with pytest.raises(InputError, match="300 frames at 30 fps.*150 frames"):
        load_clip(TAKE, constraints=path)


def test_render_draws_a_constraint_file(ctx, tmp_path, constraint_file):
    images = {}
    for frame in (15, 25):                        # the first contact holds over 10..20
        out = tmp_path / f"f{frame}.png"
        run_render(TAKE, out, frame=frame, size=SIZE, constraints=constraint_file, ctx=ctx)
        images[frame] = cv2.imread(str(out))[..., ::-1]
    assert CONTACT in image_colours(images[15]) and CONTACT not in image_colours(images[25])
    clip = load_clip(TAKE, constraints=constraint_file)
    camera = clip.camera(SIZE[0] / SIZE[1])
    pixels, _ = project(clip.ghosts_m[2, :1], camera.view(),
                        camera.projection(SIZE[0] / SIZE[1]), *SIZE)
    assert PATH in image_colours(images[15])
    # The last key's hips: a ghost there, drawn by the same scene as the file.
    no_ghosts, _ = _render(ctx, clip.state(15), set(LAYERS) - {"ghosts"}, camera)
    assert pixel_colour(images[15], pixels[0]) not in (SKY, GRID,
                                                        pixel_colour(no_ghosts, pixels[0]))


# --- markers by label -----------------------------------------------------------------------

SIX = REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml"


def test_c3d_markers_pair_with_the_marker_set_by_label(ctx, tmp_path):
    from runtime.formats.c3d import write_c3d
    from runtime.types.markers import MarkerTrack

    motion, _, _ = load_bvh_motion(TAKE)
    points, _ = skeleton_points(motion)
    names = motion.skeleton.names
    # The file has the head and the left hand (in another order), an extra label, no hips.
    labels = ("LeftHand", "EXTRA", "Head")
    track = points[:, [names.index("LeftHand"), 0, names.index("Head")]] + [0.0, 0.3, 0.0]
    write_c3d(tmp_path / "m.c3d", MarkerTrack(labels, track, 30.0, "test"))
    clip = load_clip(TAKE, markers_c3d=tmp_path / "m.c3d", markerset=SIX)
    set_names = ("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
    np.testing.assert_allclose(clip.markers_solved_m,
                               points[:, [names.index(n) for n in set_names]], atol=1e-9)
    np.testing.assert_allclose(clip.markers_observed_m[:, 1:3], track[:, [2, 0]], atol=1e-6)
    np.testing.assert_array_equal(np.isnan(clip.markers_observed_m[:, [0, 3, 4, 5]]), True)
    # Drawn: a residual line between each observed marker and its solved one.
    image, to_pixels = _render(ctx, clip.state(60), camera=clip.camera(SIZE[0] / SIZE[1]))
    halfway = (clip.markers_observed_m[60, 1:3] + clip.markers_solved_m[60, 1:3]) / 2
    for xy in to_pixels(halfway):
        assert RESIDUAL in colours_near(image, xy)
    write_c3d(tmp_path / "other.c3d", MarkerTrack(("A", "B"), track[:, :2], 30.0, "test"))
    with pytest.raises(InputError, match="none of the marker set's 6 markers"):
        load_clip(TAKE, markers_c3d=tmp_path / "other.c3d", markerset=SIX)
