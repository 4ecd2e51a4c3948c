"""runtime.formats.c3d and runtime.types.markers: real CMU C3Ds, round trips, axes, bad files,
fuzz."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.formats.c3d import (METRES_PER_C3D_UNIT, WORLD_FROM_FILE, WORLD_FROM_YUP_FILE,
                                 WORLD_FROM_ZUP_FILE, C3dInfo, read_c3d, write_c3d)
from runtime.types.markers import MarkerTrack
from solver.errors import InputError
from synthetic import raw_c3d_file

C3D_FILES = ["cmu_02_05.c3d", "cmu_dribble_shoot_basketball.c3d"]
FEET = ["LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE", "LMT5", "RMT5"]
HEAD = ["LFHD", "RFHD", "LBHD", "RBHD"]


def _track(labels=("LANK", "RANK", "C7", "LFHD"), frames=7, seed=0, fps=120.0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1.5, 1.5, size=(frames, len(labels), 3))
    pos[..., 1] = rng.uniform(0.0, 2.0, size=(frames, len(labels)))
    pos[2, 1] = np.nan
    pos[0, 0] = np.nan
    pos[frames - 1, len(labels) - 1] = np.nan
    return MarkerTrack(tuple(labels), pos, fps, "synthetic")


# --- MarkerTrack ------------------------------------------------------------------------------

def test_marker_track_validates_shapes():
    with pytest.raises(ValueError):
        MarkerTrack(("A", "B"), np.zeros((5, 3, 3)), 120.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A",), np.zeros((5, 3)), 120.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A",), np.zeros((5, 1, 2)), 120.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A", "A"), np.zeros((5, 2, 3)), 120.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A", ""), np.zeros((5, 2, 3)), 120.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A",), np.zeros((5, 1, 3)), 0.0, "x")
    with pytest.raises(ValueError):
        MarkerTrack(("A",), np.full((5, 1, 3), np.inf), 120.0, "x")


def test_marker_track_index_and_missing():
    pos = np.zeros((3, 2, 3))
    pos[1, 0, 2] = np.nan                          # one coordinate: the whole marker is missing
    track = MarkerTrack(["A", "B"], pos, 60, "walk.c3d")
    np.testing.assert_equal(track.index("B"), 1)
    np.testing.assert_array_equal(np.isnan(track.positions_world_m[1, 0]), [True] * 3)
    np.testing.assert_array_equal(track.observed(), [[True, True], [False, True], [True, True]])
    np.testing.assert_equal((track.num_frames, track.num_markers, track.fps), (3, 2, 60.0))
    with pytest.raises(KeyError, match="A, B"):
        track.index("C")
    with pytest.raises(ValueError):
        track.positions_world_m[0, 0, 0] = 1.0     # read-only


# --- axis maps --------------------------------------------------------------------------------

def test_zup_map_sends_file_z_to_world_y():
    np.testing.assert_array_equal(WORLD_FROM_ZUP_FILE @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    # world (x, y, z) = file (y, z, x)
    np.testing.assert_array_equal(WORLD_FROM_ZUP_FILE @ [1.0, 2.0, 3.0], [2.0, 3.0, 1.0])


@pytest.mark.parametrize("up", sorted(WORLD_FROM_FILE))
def test_axis_maps_are_proper_rotations(up):
    m = WORLD_FROM_FILE[up]
    np.testing.assert_allclose(m @ m.T, np.eye(3), rtol=0, atol=0)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(m @ [0.0, 1.0, 0.0] if up == "y" else m @ [0.0, 0.0, 1.0],
                                  [0.0, 1.0, 0.0])


def test_yup_map_is_identity():
    np.testing.assert_array_equal(WORLD_FROM_YUP_FILE, np.eye(3))


def test_written_zup_file_holds_world_up_on_file_z(tmp_path):
    track = MarkerTrack(("A",), np.array([[[0.1, 1.5, -0.2]]]), 100.0, "x")
    path = tmp_path / "up.c3d"
    write_c3d(path, track, units="mm", up="z")
    raw = ezc3d.c3d(str(path))
    np.testing.assert_allclose(raw["data"]["points"][:3, 0, 0], [-200.0, 100.0, 1500.0],
                               rtol=1e-6)
    np.testing.assert_equal(raw["parameters"]["POINT"]["Y_SCREEN"]["value"], ["+Z"])
    np.testing.assert_equal(raw["parameters"]["POINT"]["UNITS"]["value"], ["mm"])


# --- the real CMU files -----------------------------------------------------------------------

@pytest.fixture(scope="module", params=C3D_FILES)
def real(request, mocap_dir):
    path = mocap_dir / "c3d" / request.param
    track, info = read_c3d(path)
    return path, track, info


def test_real_labels_rate_units(real):
    path, track, info = real
    np.testing.assert_equal(len(track.labels), 41)
    np.testing.assert_equal(len(set(track.labels)), 41)
    assert not any(":" in label or label != label.strip() for label in track.labels)
    for label in FEET + HEAD + ["C7", "CLAV", "STRN", "RBAC", "LFIN", "RFIN"]:
        track.index(label)
    np.testing.assert_equal(track.fps, 120.0)
    np.testing.assert_equal(info.point_rate_hz, 120.0)
    np.testing.assert_equal((info.units, info.up_axis_file, info.up_axis_used),
                            ("mm", "z", "z"))
    np.testing.assert_equal((info.duplicate_labels, info.dropped_labels), ((), ()))
    assert track.source == str(path)
    assert isinstance(info, C3dInfo)


def test_real_heights_in_metres_on_y(real):
    _, track, _ = real
    y = track.positions_world_m[..., 1]
    np.testing.assert_array_less(0.0, np.nanmin(y))
    np.testing.assert_array_less(np.nanmax(y), 2.2)
    feet = y[:, [track.index(m) for m in FEET]]
    head = y[:, [track.index(m) for m in HEAD]]
    np.testing.assert_array_less(np.nanpercentile(feet, 5, axis=0), 0.12)   # on the floor
    np.testing.assert_array_less(1.2, np.nanmedian(head, axis=0))            # standing height
    # the horizontal spread is metres, not millimetres
    np.testing.assert_array_less(np.nanmax(np.abs(track.positions_world_m[..., [0, 2]])), 5.0)


def test_real_matches_raw_file_after_axis_and_unit_change(real):
    path, track, _ = real
    raw = ezc3d.c3d(str(path))
    labels = [label.rpartition(":")[2].strip()
              for label in raw["parameters"]["POINT"]["LABELS"]["value"]]
    np.testing.assert_equal(tuple(labels), track.labels)
    file_xyz = raw["data"]["points"][:3].transpose(2, 1, 0) * 1e-3       # (T, M, 3) metres
    expected = file_xyz[..., [1, 2, 0]]                                  # world = file (y, z, x)
    np.testing.assert_allclose(track.positions_world_m, expected, rtol=1e-12, atol=0)


def test_real_missing_markers_are_nan(real):
    path, track, _ = real
    raw = ezc3d.c3d(str(path))
    missing = (raw["data"]["meta_points"]["residuals"][0] < 0).T           # (T, M)
    np.testing.assert_array_equal(~track.observed(), missing)
    np.testing.assert_array_equal(np.isnan(track.positions_world_m).any(-1),
                                  np.isnan(track.positions_world_m).all(-1))
    if path.name == "cmu_02_05.c3d":
        # RSHN is unseen in the first three frames
        np.testing.assert_equal(int(missing.sum()), 3)
        np.testing.assert_array_equal(np.flatnonzero(~track.observed()[:, track.index("RSHN")]),
                                      [0, 1, 2])


def test_real_first_frame(mocap_dir):
    firsts = [read_c3d(mocap_dir / "c3d" / name)[1].first_frame for name in C3D_FILES]
    np.testing.assert_equal(firsts, [1, 187])


def test_real_file_with_conflicting_up_argument_uses_the_file(mocap_dir):
    path = mocap_dir / "c3d" / C3D_FILES[1]
    with pytest.warns(UserWarning, match="Y_SCREEN"):
        track, info = read_c3d(path, up="y")
    np.testing.assert_equal(info.up_axis_used, "z")
    np.testing.assert_array_equal(track.positions_world_m, read_c3d(path)[0].positions_world_m)


# --- round trips ------------------------------------------------------------------------------

@pytest.mark.parametrize("units", ["mm", "cm", "m"])
@pytest.mark.parametrize("up", ["y", "z"])
def test_write_read_round_trip(tmp_path, units, up):
    track = _track()
    path = tmp_path / f"round_{units}_{up}.c3d"
    write_c3d(path, track, units=units, up=up)
    back, info = read_c3d(path)
    np.testing.assert_equal(back.labels, track.labels)
    np.testing.assert_equal(back.fps, track.fps)
    np.testing.assert_equal((info.units, info.up_axis_file, info.up_axis_used), (units, up, up))
    np.testing.assert_array_equal(np.isnan(back.positions_world_m),
                                  np.isnan(track.positions_world_m))
    # float32 in file units: relative precision 2**-24 of the largest coordinate
    atol = 2.0 * np.nanmax(np.abs(track.positions_world_m)) * 2.0 ** -24
    np.testing.assert_allclose(back.positions_world_m, track.positions_world_m, rtol=0,
                               atol=atol)
    np.testing.assert_equal(info.first_frame, 1)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]   # no temporary file left


def test_write_is_atomic_and_overwrites(tmp_path):
    path = tmp_path / "take"                       # no .c3d suffix: written exactly here
    write_c3d(path, _track(seed=1))
    write_c3d(path, _track(seed=2, frames=4))
    back, _ = read_c3d(path)
    np.testing.assert_equal(back.num_frames, 4)
    np.testing.assert_equal(sorted(p.name for p in tmp_path.iterdir()), ["take"])
    with pytest.raises(OSError):
        write_c3d(tmp_path / "missing_dir" / "x.c3d", _track())
    with pytest.raises(ValueError):
        write_c3d(tmp_path / "bad.c3d", _track(), units="in")
    with pytest.raises(ValueError):
        write_c3d(tmp_path / "bad.c3d", _track(), up="x")
    np.testing.assert_equal(sorted(p.name for p in tmp_path.iterdir()), ["take"])


def test_prefixes_duplicates_and_unlabelled(tmp_path):
    labels = ["Sub:LANK", " Sub:RANK ", "Sub:LANK", "*3", "", "Sub:RBAC", "Sub:RBAC-1", "C7"]
    rng = np.random.default_rng(5)
    xyz = rng.uniform(100.0, 1500.0, size=(6, len(labels), 3))
    path = raw_c3d_file(tmp_path / "dup.c3d", labels, xyz)
    with pytest.warns(UserWarning, match="dup.c3d"):
        track, info = read_c3d(path)
    np.testing.assert_equal(track.labels, ("LANK", "RANK", "RBAC", "C7"))
    np.testing.assert_equal(info.duplicate_labels, ("LANK", "RBAC-1"))
    np.testing.assert_equal(info.dropped_labels, ("*3", ""))
    kept = [0, 1, 5, 7]                            # the first occurrence of each label
    expected = (xyz[:, kept] * 1e-3) @ WORLD_FROM_ZUP_FILE.T
    np.testing.assert_allclose(track.positions_world_m, expected, rtol=1e-6)


def test_no_duplicate_warning_for_clean_file(tmp_path):
    path = raw_c3d_file(tmp_path / "clean.c3d", ["P:A", "P:B"], np.ones((3, 2, 3)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        track, _ = read_c3d(path)
    np.testing.assert_equal(track.labels, ("A", "B"))


def test_zero_point_with_no_residual_is_missing(tmp_path):
    xyz = np.full((4, 2, 3), 500.0)
    xyz[1, 0] = 0.0                                # (0, 0, 0), residual 0: a Vicon gap
    xyz[2, 1] = 0.0                                # (0, 0, 0) with a residual: a real point
    res = np.zeros((4, 2))
    res[2, 1] = 2.0
    xyz[3, 1, 0] = 0.0                             # one zero coordinate alone is just a value
    track, _ = read_c3d(raw_c3d_file(tmp_path / "zero.c3d", ["A", "B"], xyz, res))
    np.testing.assert_array_equal(track.observed(),
                                  [[True, True], [False, True], [True, True], [True, True]])
    np.testing.assert_array_equal(track.positions_world_m[2, 1], [0.0, 0.0, 0.0])


def test_negative_residual_is_missing_even_with_coordinates(tmp_path):
    xyz = np.full((3, 1, 3), 250.0)
    res = np.zeros((3, 1))
    res[1, 0] = -1.0
    track, _ = read_c3d(raw_c3d_file(tmp_path / "neg.c3d", ["A"], xyz, res))
    np.testing.assert_array_equal(track.observed()[:, 0], [True, False, True])


@pytest.mark.parametrize("units, factor", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0),
                                           ("MM", 1e-3)])
def test_units_are_honoured(tmp_path, units, factor):
    xyz = np.array([[[10.0, 20.0, 30.0]]])
    track, info = read_c3d(raw_c3d_file(tmp_path / "u.c3d", ["A"], xyz, units=units))
    np.testing.assert_allclose(track.positions_world_m[0, 0], np.array([20.0, 30.0, 10.0])
                               * factor, rtol=1e-7)
    np.testing.assert_equal(info.units, units)
    np.testing.assert_equal(METRES_PER_C3D_UNIT[units.lower()], factor)


def test_up_from_argument_when_the_file_does_not_say(tmp_path):
    xyz = np.array([[[10.0, 20.0, 30.0]]])
    path = raw_c3d_file(tmp_path / "noscreen.c3d", ["A"], xyz, units="m", y_screen=None)
    with pytest.raises(InputError, match="--up") as err:
        read_c3d(path)
    assert str(path) in str(err.value)
    track, info = read_c3d(path, up="z")
    np.testing.assert_array_equal(track.positions_world_m[0, 0], [20.0, 30.0, 10.0])
    np.testing.assert_equal((info.up_axis_file, info.up_axis_used), (None, "z"))
    track, info = read_c3d(path, up="y")
    np.testing.assert_array_equal(track.positions_world_m[0, 0], [10.0, 20.0, 30.0])
    with pytest.raises(InputError, match="up"):
        read_c3d(path, up="x")


def test_yup_file(tmp_path):
    xyz = np.array([[[10.0, 20.0, 30.0]]])
    track, info = read_c3d(raw_c3d_file(tmp_path / "y.c3d", ["A"], xyz, units="m",
                                       y_screen="+Y"))
    np.testing.assert_array_equal(track.positions_world_m[0, 0], [10.0, 20.0, 30.0])
    np.testing.assert_equal((info.up_axis_file, info.up_axis_used), ("y", "y"))


@pytest.mark.parametrize("y_screen", ["-Z", "+X", "up"])
def test_unsupported_screen_axes(tmp_path, y_screen):
    path = raw_c3d_file(tmp_path / "s.c3d", ["A"], np.ones((2, 1, 3)), y_screen=y_screen)
    with pytest.raises(InputError, match="Y_SCREEN"):
        read_c3d(path)


@pytest.mark.parametrize("units", ["in", "", None])
def test_bad_units(tmp_path, units):
    path = raw_c3d_file(tmp_path / "badunits.c3d", ["A"], np.ones((2, 1, 3)), units=units)
    with pytest.raises(InputError, match="UNITS") as err:
        read_c3d(path)
    np.testing.assert_equal(err.value.source, str(path))


def test_only_unlabelled_markers(tmp_path):
    path = raw_c3d_file(tmp_path / "unl.c3d", ["*1", "*2"], np.ones((2, 2, 3)))
    with pytest.raises(InputError, match="labelled"):
        read_c3d(path)


# --- bad files --------------------------------------------------------------------------------

def _assert_input_error(path, match=None):
    with pytest.raises(InputError, match=match) as err:
        read_c3d(path)
    np.testing.assert_equal(err.value.source, str(path))
    assert str(path) in str(err.value)
    return err.value


def test_missing_file(tmp_path):
    _assert_input_error(tmp_path / "nope.c3d", "no such file")


def test_directory(tmp_path):
    _assert_input_error(tmp_path, "directory")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.c3d"
    path.write_bytes(b"")
    _assert_input_error(path, "empty")


def test_garbage_file(tmp_path):
    path = tmp_path / "garbage.c3d"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    _assert_input_error(path, "not a C3D")
    path.write_bytes(b"a,b,c\n1,2,3\n" * 100)
    _assert_input_error(path, "not a C3D")


def test_truncated_real_file(mocap_dir, tmp_path):
    raw = (mocap_dir / "c3d" / C3D_FILES[0]).read_bytes()
    path = tmp_path / "trunc.c3d"
    path.write_bytes(raw[:1000])
    _assert_input_error(path)
    path.write_bytes(raw[:20000])                  # parameters intact, data cut in frame 21
    err = _assert_input_error(path, "truncated")
    np.testing.assert_equal(err.frame, 21)


def test_no_points(tmp_path):
    c3d = ezc3d.c3d()                              # analog channels only
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([100.0])
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = np.array([100.0])
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ["ch"]
    c3d["data"]["analogs"] = np.ones((1, 1, 10))
    del c3d["data"]["rotations"]
    path = tmp_path / "nopoints.c3d"
    c3d.write(str(path))
    _assert_input_error(path, "no 3D points")


def test_not_a_path():
    with pytest.raises(InputError):
        read_c3d(12.5)  # type: ignore[arg-type]


# --- fuzz -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_c3d(tmp_path_factory) -> tuple[bytes, Path]:
    folder = tmp_path_factory.mktemp("fuzz")
    write_c3d(folder / "small.c3d", _track(labels=("A", "B", "C"), frames=5))
    return (folder / "small.c3d").read_bytes(), folder / "mutated.c3d"


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_files_give_a_track_or_input_error(small_c3d, data):
    original, path = small_c3d
    raw = bytearray(original)
    edits = data.draw(st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(0, 255)),
                               min_size=1, max_size=8))
    for at, value in edits:
        raw[at] = value
    cut = data.draw(st.one_of(st.none(), st.integers(0, len(raw))))
    path.write_bytes(bytes(raw[:cut]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            track, info = read_c3d(path)
        except InputError as exc:
            assert exc.source == str(path)
            return
    assert isinstance(track, MarkerTrack) and isinstance(info, C3dInfo)
    np.testing.assert_equal(track.positions_world_m.shape[1:], (len(track.labels), 3))


def test_write_leaves_no_temporary_file(tmp_path):
    write_c3d(tmp_path / "a.c3d", _track())
    leftovers = [p for p in os.listdir(tmp_path) if p.endswith(".tmp.c3d")]
    np.testing.assert_equal(leftovers, [])
