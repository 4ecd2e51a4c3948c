"""Every file reader against seeded mutations of a valid file (`tests/fuzzing.py`): a clean
one-line error or a valid result, never a traceback, and the issue's reproducers.

The suite runs `SUITE_CASES`; ``PANTOMAP_FUZZ_CASES=20000`` runs a long one (about 40 s
per 20,000 cases here).
"""

import collections
import os
import re

import numpy as np
import pytest

from fuzzing import MAX_MESSAGE_CHARS, REPO, classify, readers, run_cases
from solver.errors import InputError, shortened

SUITE_CASES = 1000


def test_seeded_mutations_of_every_reader_end_cleanly(tmp_path):
    cases = int(os.environ.get("PANTOMAP_FUZZ_CASES", SUITE_CASES))
    outcomes = run_cases(tmp_path, cases)
    bad = [o for o in outcomes if o.kind in ("crash", "long")]
    assert not bad, "\n".join(f"{o.reader} case {o.case} ({o.mutation}): {o.kind} {o.detail}"
                              for o in bad[:10])
    kinds = collections.Counter((o.reader, o.kind) for o in outcomes)
    for reader in {o.reader for o in outcomes}:            # the mutations reach every reader
        assert kinds[(reader, "clean")] > 0, reader


def test_every_reader_reads_its_seed(tmp_path):
    for reader in readers(tmp_path):
        path = tmp_path / f"seed{reader.suffix}"
        path.write_bytes(reader.seed)
        assert classify(lambda: reader.read(path)) == ("ok", ""), reader.name


def test_a_message_quotes_at_most_a_stretch_of_the_input():
    message = shortened("unknown keyword '" + "x" * 5000 + "' and 9" + "9" * 400)
    assert len(message) <= 300 and "(5002 characters)" in message and "(401 characters)" in message
    assert shortened("two\nlines") == "two lines"
    assert shortened("a short 'token' stays") == "a short 'token' stays"
    error = InputError("walk.bvh", "got '" + "y" * 3000 + "'", line=3)
    assert len(str(error)) <= MAX_MESSAGE_CHARS


def _replaced(path, old: str, new: str, tmp_path, name: str):
    text = path.read_text()
    assert old in text
    out = tmp_path / name
    out.write_text(text.replace(old, new, 1))
    return out


def test_a_marker_offset_beyond_any_body_is_refused(tmp_path):
    from runtime.types.marker_set import load_marker_set
    from runtime.skeleton_file import load_skeleton

    skeleton = load_skeleton(REPO / "recordings" / "takes" / "cmu_05_01.bvh")[0]
    bad = _replaced(REPO / "recordings" / "markersets" / "cmu41.toml",
                    "offset = [0.165, 0.080, 0.0]", "offset = [1e308, 0.080, 0.0]", tmp_path,
                    "m.toml")
    with pytest.raises(InputError, match=r"\[markers.LSHO\]: offset is 1e\+308 m from the joint"):
        load_marker_set(bad, skeleton)


def test_markers_beyond_any_capture_are_refused(tmp_path):
    from runtime.formats.c3d import read_c3d, write_c3d
    from runtime.types.markers import MarkerTrack

    track = MarkerTrack(("A", "B"), np.full((3, 2, 3), 1e35), 30.0, "x")
    write_c3d(tmp_path / "far.c3d", track, units="m")
    with pytest.raises(InputError, match="frame 0: marker A is 1e\\+35 m from the origin"):
        read_c3d(tmp_path / "far.c3d")


def test_a_bvh_at_an_absurd_rate_is_refused(tmp_path):
    from runtime.formats.bvh import read_bvh

    take = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
    text = take.read_text()
    start = text.index("Frame Time:")
    end = text.index("\n", start)
    (tmp_path / "fast.bvh").write_text(text[:start] + "Frame Time: 1e-300" + text[end:])
    with pytest.raises(InputError, match="frames per second; a recording runs at"):
        read_bvh(tmp_path / "fast.bvh")


@pytest.mark.parametrize("name, value, words", [
    ("pca_variances", lambda a: -np.abs(a) - 1, "negative variances in pca_variances"),
    ("pca_mean", lambda a: np.full(a.shape, 1e300), "numbers beyond 1e+06 in pca_mean"),
    ("pca_basis", lambda a: a.astype(complex), "pca_basis must hold real numbers"),
    ("pca_mean", lambda a: np.array("x" * 100), "pca_mean must hold real numbers"),
    ("layout_body_root", lambda a: np.array(-1), "layout_body_root -1 is not a joint"),
    ("dynamics_transition", lambda a: a[:0], "inconsistent shapes in dynamics_transition"),
    ("metadata", lambda a: np.array("[" * 100_000 + "]" * 100_000), "invalid model file"),
])
def test_damaged_model_arrays_are_refused_naming_the_file(tmp_path, name, value, words):
    from solver.model_file import load_model

    with np.load(REPO / "runtime" / "data" / "default_model.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[name] = value(arrays[name])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match=f"bad.npz: .*{re.escape(words)}") as info:
        load_model(tmp_path / "bad.npz")
    assert len(str(info.value)) <= MAX_MESSAGE_CHARS


def test_a_corrupt_model_container_is_refused(tmp_path):
    from solver.model_file import load_model

    data = bytearray((REPO / "runtime" / "data" / "default_model.npz").read_bytes())
    central = data.index(b"PK\x01\x02")                 # the first member's directory entry
    data[central + 8] |= 1                              # its "encrypted" flag
    (tmp_path / "flag.npz").write_bytes(bytes(data))
    with pytest.raises(InputError, match="flag.npz: not a readable model file"):
        load_model(tmp_path / "flag.npz")
    data = bytearray((REPO / "runtime" / "data" / "default_model.npz").read_bytes())
    data[len(data) // 3: len(data) // 3 + 40] = bytes(40)      # inside a deflate stream
    (tmp_path / "deflate.npz").write_bytes(bytes(data))
    with pytest.raises(InputError, match="deflate.npz: not a readable model file"):
        load_model(tmp_path / "deflate.npz")


def test_a_device_is_not_read_as_a_file(tmp_path):
    from runtime.offline.constraint_file import load_constraints
    from runtime.formats.bvh import read_bvh
    from runtime.skeleton_file import load_skeleton

    with pytest.raises(InputError, match="/dev/zero: is not a regular file"):
        read_bvh("/dev/zero")
    take = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
    constraints = _replaced(REPO / "tests" / "data" / "constraints" / "walk_keys.toml",
                            '"../../../recordings/takes/cmu_05_01.bvh"', '"/dev/zero"',
                            tmp_path, "c.toml")
    with pytest.raises(InputError, match="/dev/zero: is not a regular file"):
        load_constraints(constraints, load_skeleton(take)[0])


def test_sparse_files_are_refused_before_they_are_parsed(tmp_path):
    from runtime.formats.bvh import read_bvh
    from runtime.formats.source import MAX_BYTES

    header = (REPO / "recordings" / "takes" / "cmu_05_01.bvh").read_bytes()[:2000]
    holed = tmp_path / "holed.bvh"                   # a header, then 100 MB of nothing
    with open(holed, "wb") as f:
        f.write(header)
        f.truncate(100 * 2 ** 20)
    with pytest.raises(InputError, match="holed.bvh:line \\d+: holds a NUL byte"):
        read_bvh(holed)
    huge = tmp_path / "huge.bvh"
    with open(huge, "wb") as f:
        f.truncate(MAX_BYTES["text"] + 1)
    mb = MAX_BYTES["text"] // 2 ** 20
    with pytest.raises(InputError, match=f"huge.bvh: is {mb} MB, larger than any BVH file"):
        read_bvh(huge)


def test_a_c3d_whose_data_start_points_into_its_header_is_refused(tmp_path):
    import struct

    from runtime.formats.c3d import read_c3d, write_c3d
    from runtime.types.markers import MarkerTrack

    names = tuple(f"P{i}" for i in range(10))
    track = MarkerTrack(names, np.random.default_rng(0).normal(0, 0.05, (20, 10, 3)), 30.0, "x")
    write_c3d(tmp_path / "face.c3d", track)
    data = bytearray((tmp_path / "face.c3d").read_bytes())
    data[16:18] = struct.pack("<H", 1)                  # header word 9: the data's first block
    (tmp_path / "word9.c3d").write_bytes(bytes(data))
    with pytest.raises(InputError, match="word9.c3d"):
        read_c3d(tmp_path / "word9.c3d")


CLIP = REPO / "recordings" / "mocap" / "walk" / "hdm05_bd_sneak2StepsLStart_001.bvh"
LIVE = ["live", "--model", str(REPO / "runtime" / "data" / "default_model.npz"), "--skeleton",
        str(REPO / "recordings" / "takes" / "cmu_05_01.bvh"), "--markers",
        str(REPO / "recordings" / "markersets" / "six_joint_centres.toml"), "--source",
        f"replay:{REPO / 'recordings' / 'takes' / 'cmu_05_01_six.npz'}", "--quiet"]


@pytest.mark.parametrize("argv, words", [
    (["train", str(CLIP), "--fps", "inf"], "--fps must be a frame rate in (0, 1000]"),
    (["train", str(CLIP), "--fps", "1e300"], "--fps must be a frame rate in (0, 1000]"),
    (["train", str(CLIP), "--order", "100000"], "--order must be from 1 to 100"),
    (["train", str(CLIP), "--states", "100000"], "--states must be from 1 to 1000"),
    (["train", str(CLIP), "--components", "100000"], "--components must be from 1 to 100"),
    (["train", str(CLIP), "--ridge", "nan"], "--ridge must be a number >= 0"),
    (["train", str(CLIP), "--order", "60"], "cannot train a model with these settings"),
    (LIVE + ["--loop", "0"], "argument --loop: must be >= 1"),
    (LIVE + ["--calibrate-markers", "inf"], "must be a positive number of seconds"),
    (LIVE + ["--window", "100000"], "at most 300 frames"),
    (LIVE + ["--stats", "/nonexistent/s.json"], "the folder /nonexistent does not exist"),
    (LIVE + ["--record", "{tmp}"], "is a folder; give a file to write"),
])
def test_absurd_options_are_one_line_and_exit_2(tmp_path, capsys, argv, words):
    from runtime.cli import main

    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if argv[0] == "train":
        argv += ["--out", str(tmp_path / "m.npz"), "--quiet"]
    try:
        code = main(argv)
    except SystemExit as exc:                      # the command line's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert len(err[0]) <= MAX_MESSAGE_CHARS
    assert not (tmp_path / "m.npz").exists()


def test_a_short_clip_trains_with_fewer_components_said_in_one_line(tmp_path, capsys):
    from runtime.cli import main
    from solver.model_file import load_model

    assert main(["train", str(CLIP), "--out", str(tmp_path / "m.npz"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.count("support 3 Gaussian(s) per mixture, not the 4 asked for") == 1
    model = load_model(tmp_path / "m.npz")
    assert model.initial_state_prior.num_components == 3
    assert "fewer_components" in model.training


def test_an_asf_bone_id_that_is_not_a_whole_number_is_refused(mocap_dir, tmp_path):
    from runtime.formats.asf_amc import read_asf

    text = (mocap_dir / "body" / "cmu31" / "walk" / "cmu_05.asf").read_text()
    assert "     id 1 " in text
    (tmp_path / "nan.asf").write_text(text.replace("     id 1 ", "     id NAN ", 1))
    with pytest.raises(InputError, match=r"nan.asf:line \d+: bone id: expected one whole number"):
        read_asf(tmp_path / "nan.asf")
