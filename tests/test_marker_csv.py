"""runtime.formats.marker_csv: AnimFace and blenderFace CSVs, the scaling table, real files,
malformed input and fuzz."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.formats.c3d import WORLD_FROM_YUP_FILE
from runtime.formats.marker_csv import (ANIMFACE, BLENDERFACE, GLUE_DOT_DIAMETER_M,
                                        METRES_PER_ANIMFACE_UNIT, WORLD_FROM_ANIMFACE_FILE,
                                        WORLD_FROM_BLENDERFACE_FILE, BlenderScaling,
                                        blender_unit_from_scaling, read_animface_csv,
                                        read_blender_scaling, read_blenderface_csv,
                                        read_blenderface_stimuli, read_marker_csv)
from runtime.types.markers import MarkerTrack
from solver.errors import InputError

#: The blenderFace files do not store a frame rate; 30 fps is the upstream vignette's example
#: rate, used here only so the files can be loaded (nothing below depends on its value).
BLENDERFACE_TEST_FPS = 30.0

ANIMFACE_FILES = {"animface_cheeks.csv": 1499, "animface_eyebrows.csv": 902,
                  "animface_nose.csv": 962}
BLENDERFACE_FILES = {"blenderface_Subject_01.csv": (1, 1714, (800, 1650)),
                     "blenderface_Subject_02.csv": (2, 1692, (700, 1600))}
SCALING_FILE = "blenderface_Blender_Scalingdata.csv"

TINY_ANIMFACE = """\
frame,time_s,A_x_cm,A_y_cm,A_z_cm,B_x_cm,B_y_cm,B_z_cm
0,0.00,1,2,3,4,5,6
1,0.04,1.5,,3,-4,-5.5,6e1
2,0.08,NA,NA,NA,0.25,.5,-7
"""

TINY_BLENDERFACE = """\
Frame;P_x;P_y;P_z;Q_x;Q_y;Q_z;Stimulustype
1;NA;NA;NA;NA;NA;NA;
2;0.1;0.2;0.3;-0.1;NA;0.5;posed_happy
3;1;2;3;4;-5;6;posed_happy
"""

TINY_SCALING = """\
subject,GlueDotDiameter,PupilPupilDistance,MouthcornerMouthcornerDistance,\
LeftPupilLeftMouthcornerDistance,RightPupilRightMouthcornerDistance,Comment
1,.04,.32,.28,.36,.37,
2,.05,.4,.3,.42,.43,second take
"""


def _write(folder: Path, name: str, content: str | bytes) -> Path:
    path = folder / name
    if isinstance(content, str):
        path.write_text(content, encoding="utf-8", newline="")
    else:
        path.write_bytes(content)
    return path


# --- hand-written files -----------------------------------------------------------------------

def test_tiny_animface_values_units_missing_and_fps(tmp_path):
    track = read_animface_csv(_write(tmp_path, "a.csv", TINY_ANIMFACE))
    assert isinstance(track, MarkerTrack)
    assert track.labels == ("A", "B")
    np.testing.assert_allclose(track.fps, 25.0)
    expected = np.array([[[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]],
                         [[np.nan] * 3, [-0.04, -0.055, 0.60]],    # A's y is empty
                         [[np.nan] * 3, [0.0025, 0.005, -0.07]]])
    np.testing.assert_allclose(track.positions_world_m, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(track.observed(), [[True, True], [False, True],
                                                     [False, True]])
    assert track.source.endswith("a.csv")


@pytest.mark.parametrize("unit", ["mm", "cm", "m", "CM"])
def test_animface_unit_from_the_column_suffix(tmp_path, unit):
    text = TINY_ANIMFACE.replace("_cm", f"_{unit}")
    track = read_marker_csv(_write(tmp_path, "a.csv", text))
    scale = METRES_PER_ANIMFACE_UNIT[unit.lower()]
    np.testing.assert_allclose(track.positions_world_m[0, 1], np.array([4.0, 5.0, 6.0]) * scale)


def test_animface_columns_in_any_order(tmp_path):
    text = ("frame,time_s,B_z_cm,A_x_cm,B_x_cm,A_z_cm,A_y_cm,B_y_cm\n"
            "0,0,6,1,4,3,2,5\n"
            "1,0.5,6,1,4,3,2,5\n")
    track = read_marker_csv(_write(tmp_path, "a.csv", text))
    assert track.labels == ("B", "A")
    np.testing.assert_allclose(track.positions_world_m[1], [[0.04, 0.05, 0.06],
                                                            [0.01, 0.02, 0.03]])
    np.testing.assert_allclose(track.fps, 2.0)


def test_animface_fps_uses_the_span_not_the_rounded_median(tmp_path):
    # time_s written with 5 decimals, like the real files: steps 0.01667 / 0.01666.
    rows = [f"{k},{k / 60:.5f},1,2,3" for k in range(200)]
    text = "frame,time_s,M_x_cm,M_y_cm,M_z_cm\n" + "\n".join(rows) + "\n"
    track = read_marker_csv(_write(tmp_path, "a.csv", text))
    np.testing.assert_allclose(track.fps, 60.0, rtol=1e-5)


def test_animface_interval_within_tolerance_is_accepted(tmp_path):
    text = "frame,time_s,M_x_cm,M_y_cm,M_z_cm\n0,0,1,2,3\n1,0.1,1,2,3\n2,0.2009,1,2,3\n"
    track = read_marker_csv(_write(tmp_path, "a.csv", text))
    np.testing.assert_allclose(track.fps, 2 / 0.2009)


def test_tiny_blenderface_units_axes_missing(tmp_path):
    path = _write(tmp_path, "b.csv", TINY_BLENDERFACE)
    track = read_blenderface_csv(path, fps=24.0, unit_m=0.2)
    assert track.labels == ("P", "Q")
    np.testing.assert_allclose(track.fps, 24.0)
    expected = np.array([[[np.nan] * 3, [np.nan] * 3],
                         [[0.02, 0.04, 0.06], [np.nan] * 3],       # Q's y is NA
                         [[0.2, 0.4, 0.6], [0.8, -1.0, 1.2]]])
    # file y (the camera's up) stays world y: the blenderFace frame is Y-up already.
    np.testing.assert_allclose(track.positions_world_m, expected, rtol=0, atol=1e-12)
    assert read_blenderface_stimuli(path) == ("", "posed_happy", "posed_happy")
    same = read_marker_csv(path, fps=24.0, unit_m=0.2)
    np.testing.assert_array_equal(same.positions_world_m, track.positions_world_m)


def test_blenderface_without_stimulus_column_and_with_commas(tmp_path):
    text = "Frame,P_x,P_y,P_z\n5,1,2,3\n6,NaN,2,3\n"
    path = _write(tmp_path, "b.csv", text)
    track = read_marker_csv(path, fps=10, unit_m=1.0)
    np.testing.assert_allclose(track.positions_world_m[:, 0],
                               [[1.0, 2.0, 3.0], [np.nan] * 3])
    assert read_blenderface_stimuli(path) == ("", "")


def test_axis_constants_are_proper_rotations():
    for world_from_file in (WORLD_FROM_ANIMFACE_FILE, WORLD_FROM_BLENDERFACE_FILE):
        np.testing.assert_allclose(world_from_file @ world_from_file.T, np.eye(3))
        np.testing.assert_allclose(np.linalg.det(world_from_file), 1.0)
        np.testing.assert_array_equal(world_from_file, WORLD_FROM_YUP_FILE)


@pytest.mark.parametrize("fps, unit_m, fragment", [
    (None, 0.1, "pass fps="),
    (30.0, None, "pass unit_m="),
    (0.0, 0.1, "fps must be a positive number"),
    (30.0, -1.0, "unit_m must be a positive number"),
    ("fast", 0.1, "fps must be a positive number"),
    (30.0, float("inf"), "unit_m must be a positive number"),
])
def test_blenderface_needs_fps_and_unit(tmp_path, fps, unit_m, fragment):
    path = _write(tmp_path, "b.csv", TINY_BLENDERFACE)
    for read in (read_marker_csv, read_blenderface_csv):
        with pytest.raises(InputError) as info:
            read(path, fps=fps, unit_m=unit_m)
        assert fragment in info.value.reason
        assert BLENDERFACE in info.value.reason


def test_animface_given_fps_or_unit_must_agree(tmp_path):
    path = _write(tmp_path, "a.csv", TINY_ANIMFACE)
    np.testing.assert_allclose(read_marker_csv(path, fps=25.0, unit_m=0.01).fps, 25.0)
    with pytest.raises(InputError, match="fps=30 was given"):
        read_marker_csv(path, fps=30.0)
    with pytest.raises(InputError, match="unit_m=0.001 was given"):
        read_marker_csv(path, unit_m=0.001)


def test_encodings_and_line_ends(tmp_path):
    latin1 = TINY_ANIMFACE.replace("A_", "M\xfcnd_").encode("latin-1")
    track = read_marker_csv(_write(tmp_path, "l1.csv", latin1))
    assert track.labels == ("M\xfcnd", "B")
    bom_crlf = ("\ufeff" + TINY_ANIMFACE.replace("\n", "\r\n")).encode("utf-8")
    quoted = TINY_BLENDERFACE.replace("P_x", '"P_x"').replace("\n", "\n\n")
    np.testing.assert_allclose(read_marker_csv(_write(tmp_path, "b.csv", bom_crlf)).fps, 25.0)
    track = read_marker_csv(_write(tmp_path, "q.csv", quoted), fps=1, unit_m=1)
    np.testing.assert_allclose(track.positions_world_m[2, 0], [1.0, 2.0, 3.0])


def test_scaling_table_and_unit(tmp_path):
    path = _write(tmp_path, "s.csv", TINY_SCALING)
    table = read_blender_scaling(path)
    assert sorted(table) == [1, 2]
    assert table[2] == BlenderScaling(2, 0.05, 0.4, 0.3, 0.42, 0.43, "second take")
    np.testing.assert_allclose(blender_unit_from_scaling(path, 1), 0.008 / 0.04)
    np.testing.assert_allclose(blender_unit_from_scaling(path, 2, glue_dot_diameter_m=0.01),
                               0.2)
    with pytest.raises(InputError, match="no subject 3"):
        blender_unit_from_scaling(path, 3)
    with pytest.raises(InputError, match="glue_dot_diameter_m"):
        blender_unit_from_scaling(path, 1, glue_dot_diameter_m=0.0)
    with pytest.raises(InputError, match="scaling table, not a marker track") as info:
        read_marker_csv(path)
    assert info.value.line == 1


def test_missing_file_and_directory(tmp_path):
    for read in (read_marker_csv, read_animface_csv, read_blender_scaling,
                 read_blenderface_stimuli):
        with pytest.raises(InputError, match="no such file"):
            read(tmp_path / "absent.csv")
        with pytest.raises(InputError, match="directory"):
            read(tmp_path)
    with pytest.raises(InputError, match="not a file path"):
        read_marker_csv(None)


# --- malformed input --------------------------------------------------------------------------

_A_HEAD = "frame,time_s,A_x_cm,A_y_cm,A_z_cm"
_B_HEAD = "Frame;P_x;P_y;P_z;Stimulustype"

MALFORMED = [
    # (id, text, line, words in the message)
    ("empty", "", 1, "empty"),
    ("blank lines only", "\n  \n\n", 1, "empty"),
    ("no header", "0,0.0,1,2,3\n1,0.1,1,2,3\n", 1, "unrecognised header"),
    ("unknown header", "time,x,y\n0,1,2\n", 1, "unrecognised header"),
    ("animface header only", _A_HEAD + "\n", 2, "no frames"),
    ("animface header after blank", "\n" + _A_HEAD + "\n\n", 4, "no frames"),
    ("animface too few fields", _A_HEAD + "\n0,0,1,2,3\n1,0.1,1,2\n", 3, "4 fields"),
    ("animface too many fields", _A_HEAD + "\n0,0,1,2,3,4\n", 2, "6 fields"),
    ("animface word", _A_HEAD + "\n0,0,1,2,3\n1,0.1,1,two,3\n", 3, "'two'"),
    ("animface underscore number", _A_HEAD + "\n0,0,1_0,2,3\n", 2, "'1_0'"),
    ("animface decimal comma", _A_HEAD.replace(",", ";") + "\n0;0;1,5;2;3\n", 2, "'1,5'"),
    ("animface infinite", _A_HEAD + "\n0,0,1,2,3\n1,0.1,inf,2,3\n", 3, "finite"),
    ("animface overflow", _A_HEAD + "\n0,0,1,2,3\n1,0.1,1e999,2,3\n", 3, "finite"),
    ("animface duplicate marker", _A_HEAD + ",A_x_cm,A_y_cm,A_z_cm\n0,0,1,2,3,1,2,3\n", 1,
     "duplicate marker 'A'"),
    ("animface marker without z", "frame,time_s,A_x_cm,A_y_cm\n0,0,1,2\n", 1, "no z column"),
    ("animface no unit", "frame,time_s,A_x,A_y,A_z\n0,0,1,2,3\n", 1, "no unit suffix"),
    ("animface unknown unit", "frame,time_s,A_x_in,A_y_in,A_z_in\n0,0,1,2,3\n", 1,
     "no unit suffix"),
    ("animface mixed units", "frame,time_s,A_x_cm,A_y_cm,A_z_mm\n0,0,1,2,3\n", 1,
     "mixed units"),
    ("animface not a coordinate", _A_HEAD + ",note\n0,0,1,2,3,x\n", 1, "'note'"),
    ("animface empty column name", _A_HEAD + ",\n0,0,1,2,3,\n", 1, "empty name"),
    ("animface no markers", "frame,time_s\n0,0\n1,1\n", 1, "no marker columns"),
    ("animface one frame", _A_HEAD + "\n0,0,1,2,3\n", 2, "only one frame"),
    ("animface time repeats", _A_HEAD + "\n0,0,1,2,3\n1,0.1,1,2,3\n2,0.1,1,2,3\n", 4,
     "does not increase"),
    ("animface time goes back", _A_HEAD + "\n0,0.2,1,2,3\n1,0.1,1,2,3\n", 3,
     "does not increase"),
    ("animface irregular time", _A_HEAD + "\n0,0,1,2,3\n1,0.1,1,2,3\n2,0.2,1,2,3\n"
     "3,0.32,1,2,3\n4,0.42,1,2,3\n", 5, "irregular frame interval"),
    ("animface time missing", _A_HEAD + "\n0,0,1,2,3\n1,NA,1,2,3\n", 3, "time_s is missing"),
    ("animface frame not integer", _A_HEAD + "\n0,0,1,2,3\n1.5,0.1,1,2,3\n", 3,
     "not an integer"),
    ("animface frame goes back", _A_HEAD + "\n5,0,1,2,3\n4,0.1,1,2,3\n", 3,
     "must increase"),
    ("blender header only", _B_HEAD + "\n", 2, "no frames"),
    ("blender wrong field count", _B_HEAD + "\n1;1;2;3;\n2;1;2;3\n", 3, "4 fields"),
    ("blender word", _B_HEAD + "\n1;1;2;3;\n2;1;?;3;\n", 3, "'?'"),
    ("blender decimal comma", _B_HEAD + "\n1;1;2,5;3;\n", 2, "'2,5'"),
    ("blender frame gap", _B_HEAD + "\n1;1;2;3;\n2;1;2;3;\n4;1;2;3;\n", 4,
     "must increase by 1"),
    ("blender frame missing", _B_HEAD + "\n1;1;2;3;\nNA;1;2;3;\n", 3,
     "frame number is missing"),
    ("blender frame huge", _B_HEAD + "\n1e20;1;2;3;\n1e20;1;2;3;\n", 2, "at most"),
    ("blender unknown column", "Frame;P_x;P_y;P_z;Subject\n1;1;2;3;4\n", 1, "'Subject'"),
    ("blender duplicate marker", "Frame;P_x;P_y;P_z;P_x\n1;1;2;3;4\n", 1,
     "duplicate marker 'P'"),
    ("blender marker without y", "Frame;P_x;P_z\n1;1;3\n", 1, "no y column"),
    ("blender two stimulus columns", _B_HEAD + ";Stimulustype\n1;1;2;3;a;b\n", 1,
     "two 'Stimulustype'"),
]


@pytest.mark.parametrize("text, line, fragment", [m[1:] for m in MALFORMED],
                         ids=[m[0] for m in MALFORMED])
def test_malformed_track_raises_input_error_with_line(tmp_path, text, line, fragment):
    path = _write(tmp_path, "bad.csv", text)
    with pytest.raises(InputError) as info:
        read_marker_csv(path, fps=30.0, unit_m=0.1)
    np.testing.assert_equal(info.value.line, line, err_msg=str(info.value))
    assert fragment in info.value.reason
    assert info.value.source == str(path)
    assert f":line {line}:" in str(info.value)
    if "animface" in text.lower() or text.startswith("frame,time_s"):
        assert ANIMFACE in info.value.reason


@pytest.mark.parametrize("text, line, fragment", [
    ("", 1, "empty"),
    ("subject,GlueDotDiameter\n1,.04\n", 1, "missing column"),
    (TINY_SCALING.split("\n")[0] + "\n", 2, "no subjects"),
    (TINY_SCALING + "1,.04,.32,.28,.36,.37,\n", 4, "subject 1 appears twice"),
    (TINY_SCALING.replace("1,.04", "1,-.04"), 2, "GlueDotDiameter of subject 1"),
    (TINY_SCALING.replace("2,.05", "2,NA"), 3, "GlueDotDiameter of subject 2"),
    (TINY_SCALING.replace("1,.04", "one,.04"), 2, "not a positive integer"),
    (TINY_SCALING.replace(",second take", ",second, take"), 3, "8 fields"),
    (TINY_SCALING.replace("Comment", "Remark"), 1, "unknown column 'Remark'"),
    (TINY_ANIMFACE, 1, "marker track, not the"),
])
def test_malformed_scaling_table(tmp_path, text, line, fragment):
    with pytest.raises(InputError) as info:
        read_blender_scaling(_write(tmp_path, "s.csv", text))
    np.testing.assert_equal(info.value.line, line, err_msg=str(info.value))
    assert fragment in info.value.reason


# --- real files -------------------------------------------------------------------------------

def _face(mocap_dir: Path) -> Path:
    return mocap_dir / "face"


def _pairwise(points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return d[np.triu_indices(len(points), 1)]


def test_every_face_csv_loads(mocap_dir):
    face = _face(mocap_dir)
    files = sorted(face.glob("*.csv"))
    assert {f.name for f in files} == {*ANIMFACE_FILES, *BLENDERFACE_FILES, SCALING_FILE}
    scaling = face / SCALING_FILE
    for path in files:
        if path.name == SCALING_FILE:
            assert len(read_blender_scaling(path)) == 2
        elif path.name.startswith("blenderface_"):
            subject = BLENDERFACE_FILES[path.name][0]
            track = read_marker_csv(path, fps=BLENDERFACE_TEST_FPS,
                                    unit_m=blender_unit_from_scaling(scaling, subject))
            assert track.num_markers == 16
        else:
            assert read_marker_csv(path).num_markers == 41


@pytest.mark.parametrize("name", sorted(ANIMFACE_FILES))
def test_real_animface(mocap_dir, name):
    track = read_marker_csv(_face(mocap_dir) / name)
    assert track.num_markers == 41
    assert track.num_frames == ANIMFACE_FILES[name]
    np.testing.assert_allclose(track.fps, 60.0, rtol=1e-5)
    assert track.observed().all()
    mean = np.nanmean(track.positions_world_m, axis=0)
    spread = _pairwise(mean)
    np.testing.assert_array_less([0.01, spread.min(), 0.15, spread.max()],
                                 [spread.min(), 0.03, spread.max(), 0.25])
    # Y up, face looking along +z, the subject's left at +x (module docstring).
    at = {label: mean[track.index(label)] for label in track.labels}
    assert at["ForeHead_M"][1] - at["Chin"][1] > 0.15
    assert track.labels[int(np.argmax(mean[:, 2]))] == "NoseHead"
    assert at["Leye_Outside"][0] > at["Reye_Outside"][0]
    assert at["Mouth_Lend"][0] > at["Mouth_Rend"][0]
    # Markers move by centimetres, not metres.
    motion = np.ptp(track.positions_world_m, axis=0).max()
    np.testing.assert_array_less([0.005, motion], [motion, 0.05])


def test_real_animface_files_share_the_marker_set(mocap_dir):
    labels = {read_marker_csv(_face(mocap_dir) / name).labels for name in ANIMFACE_FILES}
    assert len(labels) == 1


def test_real_scaling_table(mocap_dir):
    path = _face(mocap_dir) / SCALING_FILE
    table = read_blender_scaling(path)
    assert sorted(table) == [1, 2]
    np.testing.assert_allclose(table[1].glue_dot_diameter_bu, 0.04328)
    np.testing.assert_allclose(table[2].pupil_pupil_bu, 0.3914)
    for subject, row in table.items():
        unit = blender_unit_from_scaling(path, subject)
        np.testing.assert_allclose(unit, GLUE_DOT_DIAMETER_M / row.glue_dot_diameter_bu)
        # The same person twice: an adult interpupillary distance, the same in both takes.
        np.testing.assert_allclose(row.pupil_pupil_bu * unit, 0.062, atol=0.002)


@pytest.mark.parametrize("name", sorted(BLENDERFACE_FILES))
def test_real_blenderface(mocap_dir, name):
    face = _face(mocap_dir)
    subject, frames, (first, last) = BLENDERFACE_FILES[name]
    unit = blender_unit_from_scaling(face / SCALING_FILE, subject)
    track = read_blenderface_csv(face / name, fps=BLENDERFACE_TEST_FPS, unit_m=unit)
    assert track.num_frames == frames
    assert sorted(track.labels) == sorted(["A7", "A8", "BL2", "BL4", "BL5", "BL7", "BR2",
                                           "BR4", "BR5", "BR7", "CL4", "CL7", "CR4", "CR7",
                                           "DL2", "DR2"])
    np.testing.assert_allclose(track.fps, BLENDERFACE_TEST_FPS)
    observed = track.observed()
    rows = np.nonzero(observed.any(axis=1))[0]
    np.testing.assert_array_equal([rows[0] + 1, rows[-1] + 1], [first, last])  # 1-based
    np.testing.assert_array_equal(observed[first - 1:last], True)
    mean = np.nanmean(track.positions_world_m, axis=0)
    spread = _pairwise(mean)
    np.testing.assert_array_less([0.01, spread.min(), 0.08, spread.max()],
                                 [spread.min(), 0.04, spread.max(), 0.2])
    at = {label: mean[track.index(label)] for label in track.labels}
    # Camera frame, not Blender's Z-up scene: brow above chin in y, midline in front in z,
    # the B-R markers at +x (the viewer's right, the subject's left).
    assert min(at["BL2"][1], at["BR2"][1]) - at["A8"][1] > 0.08
    assert min(at["A7"][2], at["A8"][2]) > max(at["DL2"][2], at["DR2"][2])
    assert at["BR4"][0] > 0 > at["BL4"][0]
    stimuli = read_blenderface_stimuli(face / name)
    assert len(stimuli) == frames
    assert set(stimuli) == {"", "posed_neutral", "posed_happy", "posed_fear", "posed_disgust"}
    assert all(bool(s) == bool(o) for s, o in zip(stimuli, observed.any(axis=1)))


# --- fuzz -------------------------------------------------------------------------------------

_SNIPPETS = st.sampled_from([b",", b";", b"\n", b"\r", b"\r\n", b"NA", b"nan", b"inf",
                             b"1e999", b"-", b".", b"e", b"_x", b"_cm", b"_mm", b'"', b"\x00",
                             b"\xff\xfe", b"\xc3", b"time_s", b"Frame", b"0", b"9" * 30,
                             b"Stimulustype", b"subject", b" "])
_EDIT = st.tuples(st.sampled_from(["delete", "insert", "replace", "truncate", "dup-line",
                                   "drop-line"]),
                  st.floats(0, 1, exclude_max=True), _SNIPPETS, st.integers(1, 12))


def _mutate(data: bytes, edits) -> bytes:
    for kind, where, snippet, count in edits:
        i = int(where * (len(data) + 1))
        if kind == "delete":
            data = data[:i] + data[i + count:]
        elif kind == "insert":
            data = data[:i] + snippet + data[i:]
        elif kind == "replace":
            data = data[:i] + snippet + data[i + len(snippet):]
        elif kind == "truncate":
            data = data[:i]
        else:
            lines = data.split(b"\n")
            k = min(int(where * len(lines)), len(lines) - 1)
            lines[k:k + 1] = [lines[k]] * 2 if kind == "dup-line" else []
            data = b"\n".join(lines)
    return data


_ANIM, _BLEND, _SCALE = TINY_ANIMFACE.encode(), TINY_BLENDERFACE.encode(), TINY_SCALING.encode()
#: (valid file, reader): each reader mostly on mutations of its own layout, plus the detecting
#: reader on every layout.
_CASES = [
    (_ANIM, lambda p: read_marker_csv(p)),
    (_ANIM, lambda p: read_animface_csv(p)),
    (_BLEND, lambda p: read_marker_csv(p, fps=30.0, unit_m=0.1)),
    (_BLEND, lambda p: read_blenderface_csv(p, fps=30.0, unit_m=0.1)),
    (_BLEND, lambda p: read_blenderface_stimuli(p)),
    (_SCALE, lambda p: read_blender_scaling(p)),
    (_SCALE, lambda p: blender_unit_from_scaling(p, 1)),
    (_SCALE, lambda p: read_marker_csv(p, fps=30.0, unit_m=0.1)),
]


@settings(max_examples=200, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.integers(0, len(_CASES) - 1), edits=st.lists(_EDIT, min_size=1, max_size=4))
def test_fuzz_only_input_error_escapes(tmp_path, case, edits):
    base, read = _CASES[case]
    path = _write(tmp_path, "fuzz.csv", _mutate(base, edits))
    try:
        result = read(path)
    except InputError as exc:
        assert exc.source == str(path)
        assert exc.line is None or exc.line >= 1
        return
    if isinstance(result, MarkerTrack):
        pos = result.positions_world_m
        assert pos.shape == (result.num_frames, result.num_markers, 3)
        assert result.num_frames >= 1
        assert not np.isinf(pos).any()
        assert np.isfinite(result.fps) and result.fps > 0
