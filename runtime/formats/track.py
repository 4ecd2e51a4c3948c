"""The project's own recording format for marker tracks: ``.npz``, version 1.

What a live source produced, frame by frame, already in the world frame (Y up, metres), so that
a session can be replayed exactly (``pantomap live --source replay:take.npz``). A NumPy ``.npz``
archive (a ZIP of ``.npy`` members, written uncompressed) with no pickled objects, holding
exactly these members:

=====================  ==========================  =============================================
member                 dtype, shape                meaning
=====================  ==========================  =============================================
``format``             unicode, ()                 ``"pantomap-track"``
``version``            int64, ()                   ``1``
``labels``             unicode, (M,)               marker labels, unique, non-empty, M >= 1
``timestamps_ns``      int64, (T,)                 capture time of each frame, integer
                                                   nanoseconds of the source's monotonic clock;
                                                   stored as produced, so not necessarily
                                                   increasing (the live loop drops out-of-order
                                                   frames)
``positions_world_m``  float32 or float64,         marker positions, world frame, metres; NaN =
                       (T, M, 3)                   not observed; never infinite
``fps``                float64, ()                 nominal frame rate, > 0
``metadata``           unicode, ()                 a JSON object (below)
=====================  ==========================  =============================================

``metadata`` always holds ``"units": "m"`` and ``"up": "y"`` (the world convention of
`solver.conventions`; a reader refuses anything else rather than guess a conversion), usually
``"source"`` (where the frames came from, e.g. ``"replay:walk.c3d"`` or ``"depthai:..."``) and
whatever else the writer recorded, e.g. ``"converted_from": {"up": "z", "units": "mm"}`` for the
axis and unit conversion applied at the source's boundary.

`write_track` writes atomically; `read_track` validates every member and raises
`solver.errors.InputError` naming the file (and nothing else) for any problem.
"""

from __future__ import annotations

import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.formats.source import read_source_bytes
from runtime.types.markers import MarkerTrack
from solver.errors import InputError
from solver.limits import MAX_FPS, MAX_POSITION_M
from solver.files import atomic_write

__all__ = ["FORMAT", "VERSION", "MEMBERS", "TrackFile", "write_track", "read_track",
           "read_track_file"]

#: Value of the ``format`` member.
FORMAT = "pantomap-track"
#: The version this module writes and reads.
VERSION = 1
#: The members of a version-1 file, in the order they are written.
MEMBERS = ("format", "version", "labels", "timestamps_ns", "positions_world_m", "fps",
           "metadata")
#: Metadata every file carries: the world convention the positions are in.
WORLD_METADATA = {"units": "m", "up": "y"}

_ZIP_MAGIC = b"PK\x03\x04"
_EMPTY_ZIP = b"PK\x05\x06"


@dataclass(frozen=True, eq=False)
class TrackFile:
    """Everything a track file holds.

    track : the markers (`MarkerTrack`, float64, source = the file)
    timestamps_ns : (T,) int64, read-only
    metadata : dict, the decoded JSON object
    positions_dtype : ``float32`` or ``float64``, as stored
    """

    track: MarkerTrack
    timestamps_ns: np.ndarray
    metadata: dict
    positions_dtype: np.dtype


# --------------------------------------------------------------------------------------------
# Writing


def write_track(path, labels, timestamps_ns, positions_world_m, fps: float,
                metadata: dict | None = None) -> None:
    """Write a marker track in the track format (module docstring), atomically.

    labels : M unique, non-empty str
    timestamps_ns : (T,) integers (any integer dtype; stored as int64)
    positions_world_m : (T, M, 3) float, world frame, metres, NaN = missing; float32 is stored
        as float32, anything else as float64
    fps : nominal frames per second, finite and > 0
    metadata : extra JSON-serialisable fields (str keys); ``units`` and ``up`` are set by the
        writer and may only be given with their fixed values
    ValueError for arguments that do not form a valid file.
    """
    labels = tuple(labels)
    if not labels or not all(isinstance(label, str) and label for label in labels):
        raise ValueError("labels must be one or more non-empty strings")
    if len(set(labels)) != len(labels):
        raise ValueError(f"labels are not unique: {labels}")
    stamps = np.asarray(timestamps_ns)
    if stamps.ndim != 1 or not (stamps.dtype.kind in "iu" or stamps.size == 0):
        raise ValueError(f"timestamps_ns must be a 1-D integer array, got {stamps.dtype} "
                         f"{stamps.shape}")
    if stamps.dtype.kind == "u" and stamps.size and stamps.max() > np.iinfo(np.int64).max:
        raise ValueError("timestamps_ns do not fit in int64")
    stamps = stamps.astype(np.int64)
    positions = np.asarray(positions_world_m)
    dtype = np.float32 if positions.dtype == np.float32 else np.float64
    positions = positions.astype(dtype)
    if positions.shape != (len(stamps), len(labels), 3):
        raise ValueError(f"positions_world_m must be ({len(stamps)}, {len(labels)}, 3) for "
                         f"{len(stamps)} timestamps and {len(labels)} labels, got "
                         f"{positions.shape}")
    if np.isinf(positions).any():
        raise ValueError("positions_world_m holds infinite values (use NaN for missing)")
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be finite and positive, got {fps}")
    meta = dict(metadata or {})
    for key, value in WORLD_METADATA.items():
        if meta.setdefault(key, value) != value:
            raise ValueError(f"metadata {key!r} must be {value!r} (positions are stored in the "
                             f"world frame), got {meta[key]!r}")
    try:
        meta_text = json.dumps(meta, ensure_ascii=False, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"metadata is not JSON-serialisable: {exc}") from None

    members = {
        "format": np.array(FORMAT),
        "version": np.array(VERSION, dtype=np.int64),
        "labels": np.array(labels, dtype=str),
        "timestamps_ns": stamps,
        "positions_world_m": positions,
        "fps": np.array(fps, dtype=np.float64),
        "metadata": np.array(meta_text),
    }

    def write(tmp: Path) -> None:
        # An open handle: np.savez would append ".npz" to a path that lacks it.
        with open(tmp, "wb") as handle:
            np.savez(handle, allow_pickle=False, **members)
            handle.flush()
            os.fsync(handle.fileno())

    atomic_write(path, write)


# --------------------------------------------------------------------------------------------
# Reading


def read_track(path) -> tuple[MarkerTrack, np.ndarray]:
    """Read a track file: the markers as a `MarkerTrack` (float64, ``source`` = the path) and
    the (T,) int64 timestamps. `InputError` naming the file for any problem."""
    result = read_track_file(path)
    return result.track, result.timestamps_ns


def read_track_file(path) -> TrackFile:
    """Read a track file with its metadata (`TrackFile`). `InputError` naming the file."""
    try:
        source = os.fspath(path)
    except TypeError:
        raise InputError(repr(path), "not a file path") from None
    data = read_source_bytes(source, "track file")
    if not data.startswith((_ZIP_MAGIC, _EMPTY_ZIP)):
        raise InputError(source, f"not a {FORMAT} file (a .npz archive); it does not start "
                                 "like a ZIP archive")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            return _parse(source, archive)
    except InputError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc):
            raise InputError(source, "holds a pickled object array, which the track format "
                                     "never contains (and which is not loaded, for safety)"
                             ) from None
        raise InputError(source, f"corrupt .npz archive ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib, numpy header errors: one message
        raise InputError(source, f"corrupt .npz archive ({type(exc).__name__}: {exc})"
                         ) from None


def _parse(source: str, archive) -> TrackFile:
    names = set(archive.files)
    if "format" not in names:
        raise InputError(source, f"not a {FORMAT} file: no 'format' member (it holds "
                                 f"{_list(sorted(names))})")
    fmt = _scalar_string(source, archive, "format")
    if fmt != FORMAT:
        raise InputError(source, f"not a {FORMAT} file: format is {fmt[:60]!r}")
    if "version" not in names:
        raise InputError(source, "no 'version' member")
    version = archive["version"]
    if version.shape != () or version.dtype.kind not in "iu":
        raise InputError(source, f"version must be an integer scalar, got {version.dtype} "
                                 f"{version.shape}")
    if int(version) != VERSION:
        raise InputError(source, f"unsupported {FORMAT} version {int(version)}; this pantomap "
                                 f"reads version {VERSION}")
    missing = [m for m in MEMBERS if m not in names]
    if missing:
        raise InputError(source, f"missing member{'s' if len(missing) > 1 else ''} "
                                 f"{_list(missing)}")
    extra = sorted(names - set(MEMBERS))
    if extra:
        raise InputError(source, f"unknown member{'s' if len(extra) > 1 else ''} "
                                 f"{_list(extra)} in a version-{VERSION} file")

    labels_arr = archive["labels"]
    if labels_arr.ndim != 1 or labels_arr.dtype.kind != "U":
        raise InputError(source, f"labels must be a 1-D unicode array, got {labels_arr.dtype} "
                                 f"{labels_arr.shape}")
    labels = tuple(str(label) for label in labels_arr)
    if not labels:
        raise InputError(source, "no markers (labels is empty)")
    if not all(labels):
        raise InputError(source, "labels holds an empty label")
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise InputError(source, f"duplicate labels {_list(dup)}")

    stamps = archive["timestamps_ns"]
    if stamps.dtype != np.int64 or stamps.ndim != 1:
        raise InputError(source, f"timestamps_ns must be a 1-D int64 array, got {stamps.dtype} "
                                 f"{stamps.shape}")
    positions = archive["positions_world_m"]
    if positions.dtype not in (np.float32, np.float64):
        raise InputError(source, f"positions_world_m must be float32 or float64, got "
                                 f"{positions.dtype}")
    expected = (len(stamps), len(labels), 3)
    if positions.shape != expected:
        raise InputError(source, f"positions_world_m must be (T, M, 3) = {expected} for "
                                 f"{len(stamps)} timestamps and {len(labels)} labels, got "
                                 f"{positions.shape}")
    inf = np.isinf(positions)
    if inf.any():
        t, m, _ = np.argwhere(inf)[0]
        raise InputError(source, f"marker {labels[m]} has an infinite coordinate (missing "
                                 "markers are NaN)", frame=int(t))
    far = np.abs(np.nan_to_num(positions)) > MAX_POSITION_M
    if far.any():
        t, m, _ = np.argwhere(far)[0]
        raise InputError(source, f"marker {labels[m]} is beyond any capture ({MAX_POSITION_M:g}"
                                 " m from the origin)", frame=int(t))

    fps_arr = archive["fps"]
    if fps_arr.shape != () or fps_arr.dtype.kind not in "fiu":
        raise InputError(source, f"fps must be a number, got {fps_arr.dtype} {fps_arr.shape}")
    fps = float(fps_arr)
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(source, f"fps must be positive and at most {MAX_FPS:g}, got {fps:g}")

    meta_text = _scalar_string(source, archive, "metadata")
    try:
        metadata = json.loads(meta_text)
    except (ValueError, RecursionError) as exc:
        raise InputError(source, f"metadata is not valid JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise InputError(source, f"metadata must be a JSON object, got "
                                 f"{type(metadata).__name__}")
    for key, value in WORLD_METADATA.items():
        if metadata.get(key) != value:
            raise InputError(source, f"metadata {key!r} is {metadata.get(key)!r}; a track "
                                     f"file stores positions with {key} = {value!r}")

    track = MarkerTrack(labels, positions, fps, source)
    stamps = np.array(stamps, dtype=np.int64)
    stamps.setflags(write=False)
    return TrackFile(track=track, timestamps_ns=stamps, metadata=metadata,
                     positions_dtype=positions.dtype)


def _scalar_string(source: str, archive, name: str) -> str:
    value = archive[name]
    if value.shape != () or value.dtype.kind != "U":
        raise InputError(source, f"{name} must be a unicode string scalar, got {value.dtype} "
                                 f"{value.shape}")
    return str(value)


def _list(names) -> str:
    names = [repr(str(n)[:40]) for n in names]
    if not names:
        return "nothing"
    return ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
