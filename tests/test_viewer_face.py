"""The face view: a point motion (`runtime.display.face_clip`) drawn as markers over its
triangulated marker mesh (`runtime.display.face_mesh`), by hand on a five-point face
(`synthetic.square_face_track`), its pixels against where the camera says things project
(`scene_pixels`), and bad input.
The window test of the same frames is in test_viewer_window.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO_ROOT
from runtime.display.face_clip import FaceClip, load_face_clip
from runtime.display.face_mesh import face_mesh, mesh_edges
from runtime.formats.c3d import write_c3d
from runtime.types.markers import MarkerTrack
from runtime.display.view import load_view_clip
from scene_pixels import colours_near, image_colours, pixel_colour, scene_projector
from solver.errors import InputError
from synthetic import square_face_track
from viewer.camera import project
from viewer.geometry import mesh_segments
from viewer.scene import MESH, SKY, SOLVED, FrameState, Scene

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"

#: The square face's mesh (`synthetic.square_face_track`), by hand: four sides and four spokes
#: to the nose.
SQUARE_EDGES = [[0, 1], [0, 3], [0, 4], [1, 2], [1, 4], [2, 3], [2, 4], [3, 4]]


def test_face_mesh_of_the_square_face_by_hand():
    track = square_face_track()
    triangles = face_mesh(track.positions_world_m[0, :, :2])
    assert len(triangles) == 4 and all(4 in t for t in triangles)
    np.testing.assert_array_equal(mesh_edges(triangles), SQUARE_EDGES)
    with pytest.raises(ValueError, match="span no triangle"):
        face_mesh(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))


def test_mesh_segments_leave_out_edges_with_a_hidden_end():
    points = np.array([[0.0, 0, 0], [1, 0, 0], [np.nan] * 3])
    segments = mesh_segments(points, np.array([[0, 1], [1, 2], [0, 2]]))
    np.testing.assert_array_equal(segments, points[:2])
    with pytest.raises(ValueError, match="mesh_edges"):
        FrameState(mesh_points_m=points, mesh_edges=[[0, 3]])


def _square_face_clip(track=None) -> FaceClip:
    track = square_face_track() if track is None else track
    return FaceClip(track.positions_world_m, np.array(SQUARE_EDGES), track.fps)


def test_face_mesh_lines_and_points_land_where_they_project(ctx):
    clip = _square_face_clip()
    with Scene(ctx, (320, 240), clip.camera(320 / 240), grid=False) as scene:
        image = scene.render(clip.state(3))
        to_pixels = scene_projector(scene)
        points = clip.points_m[3]
        for xy in to_pixels(points):
            assert pixel_colour(image, xy) == SOLVED
        edges = np.array(SQUARE_EDGES)
        for xy in to_pixels(points[edges].mean(axis=1)):
            assert MESH in colours_near(image, xy)
        assert image_colours(image) <= {SKY, MESH, SOLVED}
        # Inside a triangle, away from its edges: nothing.
        inside = to_pixels(points[[0, 1, 4]].mean(axis=0, keepdims=True))[0]
        assert colours_near(image, inside, radius=2) == {SKY}
        # A hidden point takes its disc and its four spokes away; the sides stay.
        hidden = points.copy()
        hidden[4] = np.nan
        image = scene.render(FrameState(mesh_points_m=hidden, mesh_edges=edges,
                                        markers_solved_m=hidden))
    spokes = to_pixels((points[:4] + points[4]) / 2)
    assert all(MESH not in colours_near(image, xy) for xy in spokes)
    assert pixel_colour(image, to_pixels(points[4:])[0]) == SKY
    sides = to_pixels(points[edges[[0, 1, 3, 5]]].mean(axis=1))
    assert all(MESH in colours_near(image, xy) for xy in sides)


def test_face_camera_frames_the_face_from_the_front():
    clip = _square_face_clip()
    camera = clip.camera(320 / 240)
    pixels, depth = project(clip.points_m.reshape(-1, 3), camera.view(),
                            camera.projection(320 / 240), 320, 240)
    assert np.all(depth > 0) and np.all((pixels >= 0) & (pixels <= [320, 240]))
    assert np.ptp(pixels[:, 1]) > 0.4 * 240                   # the face fills the view
    brow_l, brow_r, nose = pixels[2], pixels[3], pixels[4]
    assert brow_r[0] < nose[0] < brow_l[0]       # its left on the image's right: a front view


def test_a_point_motion_file_becomes_a_face_clip(tmp_path):
    track = square_face_track()
    write_c3d(tmp_path / "face.c3d", track)
    clip = load_view_clip(tmp_path / "face.c3d")
    assert isinstance(clip, FaceClip) and clip.num_frames == 6 and clip.fps == 30.0
    np.testing.assert_array_equal(clip.edges, SQUARE_EDGES)
    np.testing.assert_allclose(clip.points_m, track.positions_world_m, atol=1e-6)


def _empty_c3d(path):
    write_c3d(path, MarkerTrack((), np.zeros((5, 0, 3)), 30.0, "test"))
    return path


FACE_BAD = [
    (lambda tmp: load_face_clip(TAKE), "cmu_05_01.bvh: is a body motion \\(BVH\\), not point"),
    (lambda tmp: load_face_clip(_empty_c3d(tmp / "empty.c3d")), "empty.c3d: no 3D points"),
    (lambda tmp: load_face_clip(tmp / "missing.c3d"), "missing.c3d: no such file"),
    (lambda tmp: load_face_clip(tmp / "notes.txt"), "notes.txt: is not a point motion"),
    (lambda tmp: load_view_clip(tmp / "face.c3d", markers=tmp / "face.c3d"),
     "--markers: draws over a body motion"),
    (lambda tmp: load_face_clip(tmp / "unseen.c3d"), "unseen.c3d: no frame has every point"),
    (lambda tmp: load_face_clip(tmp / "two.c3d"), "two.c3d: has 2 point"),
]


@pytest.mark.parametrize("load, message", FACE_BAD, ids=[m.split(":")[0] for _, m in FACE_BAD])
def test_bad_face_input_is_one_input_error(tmp_path, load, message):
    track = square_face_track()
    write_c3d(tmp_path / "face.c3d", track)
    unseen = track.positions_world_m.copy()
    unseen[np.arange(6), np.arange(6) % 5] = np.nan           # one point missing per frame
    write_c3d(tmp_path / "unseen.c3d", MarkerTrack(track.labels, unseen, 30.0, "test"))
    write_c3d(tmp_path / "two.c3d", MarkerTrack(track.labels[:2],
                                                track.positions_world_m[:, :2], 30.0, "test"))
    with pytest.raises(InputError, match=message):
        load(tmp_path)
