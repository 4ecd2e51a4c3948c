"""runtime.formats.track: the project's marker-track recording format (.npz, version 1)."""

from __future__ import annotations

import io
import json
import re
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.formats.track import (FORMAT, MEMBERS, VERSION, read_track, read_track_file,
                                   write_track)
from solver.errors import InputError

LABELS = ("LFWT", "RFWT", "Kopf")


def _positions(frames=5, markers=3, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(frames, markers, 3)).astype(dtype)
    pos[1, 0] = np.nan
    pos[frames - 1, markers - 1] = np.nan
    return pos


def _stamps(frames=5):
    # not increasing: the file keeps what a source produced
    return np.array([10_000_000_000, 10_008_333_333, 10_008_333_333, 10_004_000_000,
                     2**62][:frames], dtype=np.int64)


def _members(**changes) -> dict:
    """The members of a valid version-1 file, written independently of `write_track`, with
    ``changes`` applied (a value of None deletes the member)."""
    members = {
        "format": np.array("pantomap-track"),
        "version": np.array(1, dtype=np.int64),
        "labels": np.array(LABELS),
        "timestamps_ns": _stamps(),
        "positions_world_m": _positions(),
        "fps": np.array(120.0),
        "metadata": np.array(json.dumps({"units": "m", "up": "y", "source": "test"})),
    }
    for key, value in changes.items():
        if value is None:
            del members[key]
        else:
            members[key] = value
    return members


def _save(path, allow_pickle=False, **changes):
    with open(path, "wb") as handle:
        np.savez(handle, allow_pickle=allow_pickle, **_members(**changes))
    return path


# --- round trips ------------------------------------------------------------------------------

def test_round_trip_float64_exact(tmp_path):
    path = tmp_path / "take.npz"
    pos, stamps = _positions(), _stamps()
    write_track(path, LABELS, stamps, pos, 120.0, {"source": "replay:walk.c3d",
                                                   "converted_from": {"up": "z", "units": "mm"}})
    track, read_stamps = read_track(path)
    np.testing.assert_array_equal(track.positions_world_m, pos)      # NaN == NaN here
    np.testing.assert_array_equal(np.isnan(track.positions_world_m), np.isnan(pos))
    np.testing.assert_array_equal(read_stamps, stamps)
    np.testing.assert_equal(read_stamps.dtype, np.int64)
    np.testing.assert_equal(track.labels, LABELS)
    np.testing.assert_equal(track.fps, 120.0)
    np.testing.assert_equal(track.source, str(path))
    full = read_track_file(path)
    np.testing.assert_equal(full.metadata, {"source": "replay:walk.c3d", "units": "m", "up": "y",
                                            "converted_from": {"up": "z", "units": "mm"}})
    np.testing.assert_equal(full.positions_dtype, np.float64)


def test_round_trip_float32_stays_float32(tmp_path):
    path = tmp_path / "take.npz"
    pos = _positions(dtype=np.float32)
    small = np.array([0, 33, 66, 99, 133], dtype=np.int32) * 1_000_000   # any integer dtype
    write_track(path, LABELS, small, pos, 30)
    full = read_track_file(path)
    np.testing.assert_equal(full.positions_dtype, np.float32)
    np.testing.assert_array_equal(full.track.positions_world_m, pos.astype(np.float64))
    np.testing.assert_array_equal(full.timestamps_ns, small)
    np.testing.assert_equal(full.timestamps_ns.dtype, np.int64)
    with np.load(path) as archive:
        np.testing.assert_equal(archive["positions_world_m"].dtype, np.float32)
        np.testing.assert_equal(archive["timestamps_ns"].dtype, np.int64)


def test_empty_recording(tmp_path):
    path = tmp_path / "empty.npz"
    write_track(path, ["A"], [], np.zeros((0, 1, 3)), 60.0)
    track, stamps = read_track(path)
    np.testing.assert_equal((track.num_frames, stamps.shape, stamps.dtype), (0, (0,), np.int64))


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.integers(0, 6), markers=st.integers(1, 4), float32=st.booleans(),
       seed=st.integers(0, 2**31), missing=st.floats(0, 1))
def test_round_trip_property(tmp_path, frames, markers, float32, seed, missing):
    rng = np.random.default_rng(seed)
    dtype = np.float32 if float32 else np.float64
    pos = (rng.normal(size=(frames, markers, 3)) * 10 ** rng.uniform(-3, 3)).astype(dtype)
    pos[rng.uniform(size=(frames, markers)) < missing] = np.nan
    stamps = rng.integers(-2**62, 2**62, size=frames, dtype=np.int64)
    labels = [f"m{i}é" for i in range(markers)]
    path = tmp_path / "p.npz"
    write_track(path, labels, stamps, pos, float(rng.uniform(1, 1000)))
    track, read_stamps = read_track(path)
    np.testing.assert_array_equal(track.positions_world_m, pos.astype(np.float64))
    np.testing.assert_array_equal(read_stamps, stamps)
    np.testing.assert_equal(track.labels, tuple(labels))


# --- the byte layout --------------------------------------------------------------------------

def test_byte_layout_contract(tmp_path):
    """What a version-1 file holds, member by member (a reader in another language relies on
    exactly this)."""
    np.testing.assert_equal((FORMAT, VERSION), ("pantomap-track", 1))
    np.testing.assert_equal(MEMBERS, ("format", "version", "labels", "timestamps_ns",
                                      "positions_world_m", "fps", "metadata"))
    path = tmp_path / "take.npz"
    write_track(path, LABELS, _stamps(), _positions(), 120.0, {"source": "x"})
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
        np.testing.assert_equal([i.filename for i in infos], [m + ".npy" for m in MEMBERS])
        np.testing.assert_equal({i.compress_type for i in infos}, {zipfile.ZIP_STORED})
        arrays = {i.filename[:-4]: np.lib.format.read_array(io.BytesIO(archive.read(i)),
                                                            allow_pickle=False)
                  for i in infos}
    expected = {"format": ("<U14", ()), "version": ("<i8", ()), "labels": ("<U4", (3,)),
                "timestamps_ns": ("<i8", (5,)), "positions_world_m": ("<f8", (5, 3, 3)),
                "fps": ("<f8", ())}
    for name, (dtype, shape) in expected.items():
        np.testing.assert_equal((arrays[name].dtype.str, arrays[name].shape), (dtype, shape),
                                err_msg=name)
    np.testing.assert_equal(str(arrays["format"]), "pantomap-track")
    np.testing.assert_equal(int(arrays["version"]), 1)
    np.testing.assert_equal(arrays["metadata"].dtype.kind, "U")
    np.testing.assert_equal(arrays["metadata"].shape, ())
    np.testing.assert_equal(json.loads(str(arrays["metadata"])),
                            {"source": "x", "units": "m", "up": "y"})


def test_reads_a_file_written_without_write_track(tmp_path):
    """An independent writer following the documented layout is read back."""
    path = _save(tmp_path / "hand.npz")
    track, stamps = read_track(path)
    np.testing.assert_array_equal(track.positions_world_m, _positions())
    np.testing.assert_array_equal(stamps, _stamps())
    compressed = tmp_path / "compressed.npz"
    with open(compressed, "wb") as handle:
        np.savez_compressed(handle, **_members())
    np.testing.assert_array_equal(read_track(compressed)[0].positions_world_m, _positions())


def test_write_is_atomic_and_keeps_the_name(tmp_path):
    path = tmp_path / "take.track"                  # np.savez would append .npz to a path
    write_track(path, LABELS, _stamps(), _positions(), 120.0)
    np.testing.assert_equal(sorted(p.name for p in tmp_path.iterdir()), ["take.track"])
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_track(path, LABELS, _stamps(), np.full((5, 3, 3), np.inf), 120.0)
    np.testing.assert_equal(path.read_bytes(), before)
    np.testing.assert_equal(sorted(p.name for p in tmp_path.iterdir()), ["take.track"])


@pytest.mark.parametrize("change", [
    {"labels": ()}, {"labels": ("A", "A", "B")}, {"labels": ("A", "", "B")},
    {"timestamps_ns": np.zeros(5)}, {"timestamps_ns": np.zeros((5, 1), dtype=np.int64)},
    {"timestamps_ns": np.zeros(4, dtype=np.int64)},
    {"timestamps_ns": np.array([2**63] * 5, dtype=np.uint64)},
    {"positions_world_m": np.zeros((5, 2, 3))}, {"positions_world_m": np.zeros((5, 3))},
    {"positions_world_m": np.full((5, 3, 3), -np.inf)},
    {"fps": 0.0}, {"fps": float("nan")},
    {"metadata": {"units": "mm"}}, {"metadata": {"up": "z"}}, {"metadata": {"when": object()}},
    {"metadata": {"bad": float("nan")}},
])
def test_write_refuses_bad_arguments(tmp_path, change):
    args = dict(labels=LABELS, timestamps_ns=_stamps(), positions_world_m=_positions(),
                fps=120.0, metadata=None)
    with pytest.raises(ValueError):
        write_track(tmp_path / "x.npz", **{**args, **change})
    np.testing.assert_equal(list(tmp_path.iterdir()), [])


# --- bad files --------------------------------------------------------------------------------

BAD_MEMBERS = [
    ({"format": np.array("pantomap-trak")}, "not a pantomap-track file: format is "
                                            "'pantomap-trak'"),
    ({"format": None}, "not a pantomap-track file: no 'format' member"),
    ({"format": np.array(b"pantomap-track")}, "format must be a unicode string scalar"),
    ({"version": np.array(2)}, "unsupported pantomap-track version 2; this pantomap reads "
                               "version 1"),
    ({"version": np.array(1.0)}, "version must be an integer scalar"),
    ({"version": None}, "no 'version' member"),
    ({"timestamps_ns": None}, "missing member 'timestamps_ns'"),
    ({"timestamps_ns": None, "fps": None}, "missing members 'timestamps_ns', 'fps'"),
    ({"extra": np.zeros(3)}, "unknown member 'extra' in a version-1 file"),
    ({"labels": np.array(["A", "B"])}, "positions_world_m must be (T, M, 3) = (5, 2, 3) for 5 "
                                       "timestamps and 2 labels, got (5, 3, 3)"),
    ({"timestamps_ns": np.arange(4, dtype=np.int64)}, "positions_world_m must be (T, M, 3) = "
                                                      "(4, 3, 3)"),
    ({"positions_world_m": np.zeros((5, 3))}, "positions_world_m must be (T, M, 3)"),
    ({"positions_world_m": np.zeros((5, 3, 3), dtype=np.int64)},
     "positions_world_m must be float32 or float64, got int64"),
    ({"positions_world_m": np.zeros((5, 3, 3), dtype=np.float16)},
     "positions_world_m must be float32 or float64, got float16"),
    ({"timestamps_ns": _stamps().astype(np.int32)}, "timestamps_ns must be a 1-D int64 array, "
                                                     "got int32"),
    ({"timestamps_ns": _stamps().astype(np.float64)}, "timestamps_ns must be a 1-D int64"),
    ({"timestamps_ns": _stamps().astype(np.uint64)}, "timestamps_ns must be a 1-D int64"),
    ({"timestamps_ns": _stamps()[None]}, "timestamps_ns must be a 1-D int64 array"),
    ({"labels": np.array([b"A", b"B", b"C"])}, "labels must be a 1-D unicode array"),
    ({"labels": np.array(["A", "A", "B"])}, "duplicate labels 'A'"),
    ({"labels": np.array(["A", "", "B"])}, "labels holds an empty label"),
    ({"labels": np.array([], dtype=str), "positions_world_m": np.zeros((5, 0, 3))},
     "no markers"),
    ({"fps": np.array(0.0)}, "fps must be positive and at most 100000, got 0"),
    ({"fps": np.array(np.nan)}, "fps must be positive and at most 100000, got nan"),
    ({"fps": np.array(1e300)}, "fps must be positive and at most 100000, got 1e+300"),
    ({"fps": np.array([120.0])}, "fps must be a number"),
    ({"metadata": np.array("{units: m}")}, "metadata is not valid JSON"),
    ({"metadata": np.array("[1, 2]")}, "metadata must be a JSON object, got list"),
    ({"metadata": np.array('{"units": "mm", "up": "y"}')},
     "metadata 'units' is 'mm'; a track file stores positions with units = 'm'"),
    ({"metadata": np.array('{"units": "m"}')}, "metadata 'up' is None"),
    ({"metadata": np.array(3)}, "metadata must be a unicode string scalar"),
]


@pytest.mark.parametrize("changes, fragment", BAD_MEMBERS)
def test_bad_members(tmp_path, changes, fragment):
    path = _save(tmp_path / "bad.npz", **changes)
    with pytest.raises(InputError, match=f"^{re.escape(str(path))}: {re.escape(fragment)}"):
        read_track(path)


def test_infinite_position_names_marker_and_frame(tmp_path):
    pos = _positions()
    pos[3, 2, 1] = np.inf
    path = _save(tmp_path / "inf.npz", positions_world_m=pos)
    with pytest.raises(InputError, match=re.escape(f"{path}:frame 3: marker Kopf has an "
                                                   "infinite coordinate")):
        read_track(path)


def test_pickled_object_array_is_refused(tmp_path):
    path = _save(tmp_path / "pickle.npz", allow_pickle=True,
                 labels=np.array(list(LABELS), dtype=object))
    with pytest.raises(InputError, match=f"^{re.escape(str(path))}: holds a pickled object"):
        read_track(path)


def test_unreadable_files(tmp_path):
    good = tmp_path / "good.npz"
    write_track(good, LABELS, _stamps(), _positions(), 120.0)
    data = good.read_bytes()
    cases = {
        "missing.npz": (None, "no such file"),
        "text.npz": (b"frame,x,y,z\n0,1,2,3\n", "not a pantomap-track file (a .npz archive)"),
        "empty.npz": (b"", "not a pantomap-track file (a .npz archive)"),
        "truncated.npz": (data[: len(data) // 2], "corrupt .npz archive"),
        "array.npy": (None, "not a pantomap-track file (a .npz archive)"),
        "empty_zip.npz": (b"PK\x05\x06" + bytes(18), "no 'format' member (it holds nothing)"),
    }
    np.save(tmp_path / "array.npy", np.zeros(3))
    for name, (content, fragment) in cases.items():
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(InputError, match=f"^{re.escape(str(path))}: .*"
                                             f"{re.escape(fragment)}"):
            read_track(path)
    with pytest.raises(InputError, match="is a directory"):
        read_track(tmp_path)
    with pytest.raises(InputError, match="not a file path"):
        read_track(3.5)


def test_corrupted_member_bytes(tmp_path):
    """A flipped byte inside the positions member (its .npy header, its data): an InputError,
    never a numpy or zipfile traceback."""
    good = tmp_path / "good.npz"
    write_track(good, LABELS, _stamps(), _positions(), 120.0)
    data = good.read_bytes()
    header = data.index(b"\x93NUMPY", data.index(b"positions_world_m.npy"))
    for at in (header + 1, header + 20, header + 200):
        broken = bytearray(data)
        broken[at] ^= 0xFF
        path = tmp_path / f"broken{at}.npz"
        path.write_bytes(bytes(broken))
        with pytest.raises(InputError, match=f"^{re.escape(str(path))}: corrupt .npz archive"):
            read_track(path)
