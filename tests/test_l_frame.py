"""`pantomap calibrate l-frame`: telling an L-frame's markers apart, and the whole command on
two rendered videos of one, checked against the world the cameras were made in."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from capture.calibration_file import read_calibration, write_calibration
from capture.synthetic_rig import look_at_camera, render_spots
from capture.world_alignment import align_cameras, l_frame_corners, world_from_l_frame
from runtime.cli import main

#: An L-frame on the floor of the world: corner, long arm (+X, 0.5 m), short arm (+Z, 0.3 m).
L_WORLD_M = np.array([[0.2, 0.0, -0.1], [0.7, 0.0, -0.1], [0.2, 0.0, 0.2]])


def _rig():
    cams = (look_at_camera("cam0", [-0.6, 1.8, 2.8], [0.4, 0.0, 0.0]),
            look_at_camera("cam1", [0.9, 1.7, 2.9], [0.4, 0.0, 0.0]))
    # the calibration's reference frame: anything but the world (a turn and a shift)
    ref2world = world_from_l_frame([0.3, 0.1, -0.2], [1.2, 0.4, -0.1], [0.1, 0.2, 0.8])
    return cams, align_cameras(cams, ref2world)


def _to_ref(points_world, ref2world):
    world2ref = np.linalg.inv(ref2world)
    return np.array([(world2ref @ np.append(p, 1.0))[:3] for p in points_world])


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 0, 1), (1, 2, 0)])
def test_corners_are_found_in_any_order(order):
    cam_centre = np.array([0.0, 2.0, 3.0])
    origin, x_end, z_end = l_frame_corners(L_WORLD_M[list(order)], cam_centre)
    np.testing.assert_allclose(origin, L_WORLD_M[0])
    np.testing.assert_allclose(x_end, L_WORLD_M[1])
    np.testing.assert_allclose(z_end, L_WORLD_M[2])


def test_a_camera_below_flips_z_so_that_y_points_at_it():
    origin, x_end, z_end = l_frame_corners(L_WORLD_M, np.array([0.0, -2.0, 3.0]))
    np.testing.assert_allclose(z_end, [0.2, 0.0, -0.4])
    world2ref = world_from_l_frame(origin, x_end, z_end)
    assert world2ref[:3, 1] @ np.array([0.0, -1.0, 0.0]) > 0.99     # Y up is down here


def test_not_an_l_and_equal_arms_are_refused():
    with pytest.raises(ValueError, match="do not form an L"):
        l_frame_corners(np.array([[0, 0, 0], [1.0, 0, 0], [0.5, 0, 0.3]]), np.ones(3))
    with pytest.raises(ValueError, match="equal length"):
        l_frame_corners(np.array([[0, 0, 0], [0.4, 0, 0], [0, 0, 0.4]]), np.ones(3))


def _video(path, camera, points_world, frames=6):
    pixels = cv2.projectPoints(points_world, camera.rotation, camera.translation,
                               camera.matrix, camera.distortions)[0].reshape(-1, 2)
    image = render_spots(camera.size, pixels, np.full(len(pixels), 1.5),
                         np.full(len(pixels), 250.0))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, camera.size)
    frame = cv2.cvtColor(np.clip(image, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    for _ in range(frames):
        writer.write(frame)
    writer.release()


def test_l_frame_command_puts_the_cameras_in_the_world(tmp_path):
    world_cams, ref_cams = _rig()
    calib = tmp_path / "calibration.toml"
    write_calibration(calib, ref_cams, {"error": 0.1})
    videos = [tmp_path / "cam0.mp4", tmp_path / "cam1.mp4"]
    for path, cam in zip(videos, world_cams):
        _video(path, cam, L_WORLD_M)
    out = tmp_path / "world.toml"
    assert main(["calibrate", "l-frame", "--calibration", str(calib), "--videos",
                 *map(str, videos), "--out", str(out), "--quiet"]) == 0
    got = read_calibration(out)
    assert got.metadata["world"] == "L-frame" and got.metadata["error"] == 0.1
    for cam, truth in zip(got.cameras, world_cams):
        np.testing.assert_allclose(cam.centre_world_m, truth.centre_world_m - L_WORLD_M[0],
                                   atol=0.01)
        np.testing.assert_allclose(cv2.Rodrigues(cam.rotation)[0],
                                   cv2.Rodrigues(truth.rotation)[0], atol=0.01)


def test_l_frame_command_refuses_videos_without_the_three_points(tmp_path, capsys):
    world_cams, ref_cams = _rig()
    calib = tmp_path / "calibration.toml"
    write_calibration(calib, ref_cams)
    videos = [tmp_path / "cam0.mp4", tmp_path / "cam1.mp4"]
    for path, cam in zip(videos, world_cams):
        _video(path, cam, L_WORLD_M[:2])
    out = tmp_path / "world.toml"
    assert main(["calibrate", "l-frame", "--calibration", str(calib), "--videos",
                 *map(str, videos), "--out", str(out), "--quiet"]) != 0
    assert "exactly three bright points" in capsys.readouterr().err
    assert not out.exists()
