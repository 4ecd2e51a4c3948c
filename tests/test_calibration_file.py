"""The Anipose-layout calibration file: its exact text, round trips, units, bad files."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from capture.calibration_file import calibration_text, read_calibration, write_calibration
from capture.camera_model import CameraCalibration
from solver.errors import InputError

CAM = CameraCalibration("cam0", (640, 480), [[600.0, 0, 320], [0, 600, 240], [0, 0, 1]],
                        [0.0, 0, 0, 0, 0], [0.0, 0, 0], [0.0, 0, 0])

#: An Anipose file as aniposelib writes it: translations in the board's units (mm here).
ANIPOSE_MM = """\
[cam_0]
name = "A"
size = [ 1440, 1080,]
matrix = [ [ 1852.4, 0.0, 719.5,], [ 0.0, 1852.4, 539.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.036, 0.0, 0.0, 0.0, 0.0,]
rotation = [ -0.0017, -0.0018, -0.0046,]
translation = [ 2.5, -2.75, -18.0,]

[cam_1]
name = "B"
size = [ 1440, 1080,]
matrix = [ [ 1935.9, 0.0, 719.5,], [ 0.0, 1935.9, 539.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.31, 0.0, 0.0, 0.0, 0.0,]
rotation = [ -0.22, -2.98, 0.38,]
translation = [ 117.0, 262.5, 1478.0,]

[metadata]
adjusted = true
error = 1.668
"""


def test_the_layout_is_aniposes():
    text = calibration_text([CAM])
    body = text[text.index("[cam_0]"):]
    assert body == (
        '[cam_0]\nname = "cam0"\nsize = [ 640, 480,]\n'
        "matrix = [ [ 600.0, 0.0, 320.0,], [ 0.0, 600.0, 240.0,], [ 0.0, 0.0, 1.0,],]\n"
        "distortions = [ 0.0, 0.0, 0.0, 0.0, 0.0,]\nrotation = [ 0.0, 0.0, 0.0,]\n"
        "translation = [ 0.0, 0.0, 0.0,]\n\n"
        '[metadata]\nunits = "m"\npantomap_format = 1\n')
    assert "translation (metres" in text  # the units are stated in a comment too


def test_an_anipose_file_in_mm_reads_as_metres(tmp_path):
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSE_MM)
    calib = read_calibration(path, units="mm")
    assert [c.name for c in calib.cameras] == ["A", "B"]
    np.testing.assert_allclose(calib.cameras[1].translation, [0.117, 0.2625, 1.478])
    np.testing.assert_allclose(calib.cameras[0].rotation, [-0.0017, -0.0018, -0.0046])
    assert calib.cameras[0].size == (1440, 1080)
    assert calib.metadata == {"adjusted": True, "error": 1.668}
    assert calib.camera("B") is calib.cameras[1]


def test_units_stated_in_the_file_are_honoured(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(ANIPOSE_MM.replace("adjusted = true", 'adjusted = true\nunits = "cm"'))
    np.testing.assert_allclose(read_calibration(path).cameras[0].translation,
                               [0.025, -0.0275, -0.18])
    with pytest.raises(InputError, match="the file says units = 'cm', but 'mm' was given"):
        read_calibration(path, units="mm")


def test_units_are_required(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(ANIPOSE_MM)
    with pytest.raises(InputError, match=r"c.toml: \[metadata\]: the file does not state the "
                                         r"units .* add a line units = \"mm\" to its "
                                         r"\[metadata\] table \(or the unit it uses: m, cm, mm\)"):
        read_calibration(path)
    # what the message says works
    path.write_text(ANIPOSE_MM.replace("[metadata]", '[metadata]\nunits = "mm"'))
    np.testing.assert_allclose(read_calibration(path).cameras[0].translation,
                               [0.0025, -0.00275, -0.018])
    with pytest.raises(InputError, match="units: must be one of m, cm, mm"):
        read_calibration(path, units="inch")


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    cams = [CameraCalibration(f"c{i}", (1280, 720), [[900 + rng.random(), 0.1, 640.3],
                                                     [0, 901.7, 360.2], [0, 0, 1]],
                              rng.normal(0, 0.1, 5), rng.normal(0, 1, 3), rng.normal(0, 2, 3))
            for i in range(3)]
    path = tmp_path / "c.toml"
    write_calibration(path, cams, {"error": 0.25, "note": 'a "quoted" \\ line\n\x7f',
                                   "flags": [True, False]})
    back = read_calibration(path)
    assert back.metadata["note"] == 'a "quoted" \\ line\n\x7f'
    assert back.metadata["flags"] == [True, False]
    for a, b in zip(cams, back.cameras):
        assert (a.name, a.size) == (b.name, b.size)
        for key in ("matrix", "distortions", "rotation", "translation"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def _within(limit):
    return st.floats(-limit, limit, allow_nan=False, allow_infinity=False)


# over the physical ranges a calibration may hold (`capture.calibration_file`, `solver.limits`)
@settings(max_examples=40, deadline=None)
@given(name=st.text(min_size=1, max_size=20), r=st.lists(_within(100.0), min_size=3, max_size=3),
       t=st.lists(_within(1000.0), min_size=3, max_size=3), fx=st.floats(1e-3, 1e5),
       d=st.lists(_within(1e6), min_size=8, max_size=8))
def test_round_trip_property(tmp_path_factory, name, r, t, fx, d):
    cam = CameraCalibration(name, (3, 2), [[fx, 0, 1], [0, fx, 1], [0, 0, 1]], d, r, t)
    path = tmp_path_factory.mktemp("rt") / "c.toml"
    write_calibration(path, [cam])
    back = read_calibration(path).cameras[0]
    assert back.name == name
    np.testing.assert_array_equal(back.translation, cam.translation)
    np.testing.assert_array_equal(back.distortions, cam.distortions)


@pytest.mark.parametrize("field, value, words", [
    ("translation", [3.4e38, 0.0, 0.0], "translation puts the camera 3.4e+38 m from the world"),
    ("translation", [0.0, 1500.0, 0.0], "at most 1000"),
    ("rotation", [0.0, 0.0, 1e9], "rotation is a Rodrigues vector in radians"),
    ("size", [10 ** 7, 480], "larger than any camera's"),
])
def test_values_beyond_any_camera_are_refused(tmp_path, field, value, words):
    path = tmp_path / "c.toml"
    write_calibration(path, [CAM])
    text = path.read_text()
    start = text.index(f"\n{field} = ") + 1
    end = text.index("\n", start)
    path.write_text(text[:start] + f"{field} = {value}" + text[end:])
    with pytest.raises(InputError, match=re.escape(words)):
        read_calibration(path)


def test_writing_refuses_other_units_and_duplicate_names():
    with pytest.raises(ValueError, match="metres"):
        calibration_text([CAM], {"units": "mm"})
    with pytest.raises(ValueError, match="unique"):
        calibration_text([CAM, CAM])


_GOOD = calibration_text([CAM])


@pytest.mark.parametrize("old, new, message", [
    ("size = [ 640, 480,]", "size = [ 640,]", r"\[cam_0\]: size must be a list of 2 numbers"),
    ("size = [ 640, 480,]", "size = [ 640.5, 480,]", r"\[cam_0\]: size must be two positive"),
    ("size = [ 640, 480,]", "size = [ 0, 480,]", r"\[cam_0\]: size must be two positive"),
    ('name = "cam0"\n', "", r"\[cam_0\]: name is required"),
    ("rotation = [ 0.0, 0.0, 0.0,]", 'rotation = [ 0.0, "x", 0.0,]',
     r"\[cam_0\]: each value of rotation must be a number"),
    ("translation = [ 0.0, 0.0, 0.0,]", "translation = [ 0.0, 0.0,]",
     r"\[cam_0\]: translation must be a list of 3 numbers"),
    ("distortions = [ 0.0, 0.0, 0.0, 0.0, 0.0,]", "distortions = [ 0.0, 0.0, 0.0,]",
     r"\[cam_0\]: distortions must be a list of 4, 5, 8, 12 or 14"),
    ("[ 0.0, 0.0, 1.0,],]", "[ 0.0, 0.0, 2.0,],]", r"\[cam_0\]: matrix must be \[\[fx"),
    ("[ 600.0, 0.0, 320.0,]", "[ -600.0, 0.0, 320.0,]", r"\[cam_0\]: matrix: the focal"),
    ("[ 0.0, 0.0, 1.0,],]", "[ 0.0, 0.0,],]", r"\[cam_0\]: matrix: row 3 must have 3"),
    ('name = "cam0"', 'name = "cam0"\nfocal = 3', r"\[cam_0\]: unknown key 'focal'"),
    ('name = "cam0"', 'name = "cam0"\nfisheye = true', r"\[cam_0\]: fisheye = true"),
    ('units = "m"', 'units = "furlong"', r"\[metadata\]: units must be one of m, cm, mm"),
    ("[cam_0]", "oops = 3\n[cam_0]", "oops: expected a camera table"),
    ("translation = [ 0.0, 0.0, 0.0,]", "translation = [ 0.0, 0.0, nan,]",
     r"\[cam_0\]: each value of translation must be a finite number"),
])
def test_bad_files_name_the_key(tmp_path, old, new, message):
    assert old in _GOOD
    path = tmp_path / "bad.toml"
    path.write_text(_GOOD.replace(old, new, 1))
    with pytest.raises(InputError, match=message) as info:
        read_calibration(path)
    assert str(info.value).startswith(str(path))


def test_bad_files_whole(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[metadata]\nunits = "m"\n')
    with pytest.raises(InputError, match="no cameras"):
        read_calibration(path)
    path.write_text(_GOOD + "[cam_1]\n" + _GOOD[_GOOD.index('name = "cam0"'):
                                            _GOOD.index("\n[metadata]")])
    with pytest.raises(InputError, match="two cameras are named 'cam0'"):
        read_calibration(path)
    path.write_text("[cam_0\n")
    with pytest.raises(InputError, match="bad.toml:line 1: invalid TOML"):
        read_calibration(path)
    with pytest.raises(InputError, match="no such file"):
        read_calibration(tmp_path / "missing.toml")
