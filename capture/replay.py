"""The replay source: marker frames from a recorded file, as a live source would give them.

``pantomap live --source replay:FILE`` reads a C3D file (`runtime.formats.c3d`) or the
project's track format (``.npz``, `runtime.formats.track`) and yields
`runtime.types.frames.MarkerFrame` objects in the marker set's order. The whole file is read once,
at open; iteration only slices it."""

from __future__ import annotations

import difflib
import os
import time
from pathlib import Path

import numpy as np

from capture.camera_sources import CAMERA_SCHEMES, RECORDING_SCHEMES, open_camera_source
from capture.closing import Closing
from runtime.formats.c3d import read_c3d
from runtime.formats.track import read_track_file
from runtime.types.frames import MarkerFrame
from runtime.types.marker_set import MarkerSet
from solver.conventions import NS_PER_S
from solver.errors import InputError

__all__ = ["ReplaySource", "open_source", "PACES", "SOURCE_SCHEMES"]

#: ``pace`` values: as fast as the consumer takes frames, or at the recording's own rate.
PACES = ("none", "realtime")
#: Schemes of ``--source``.
SOURCE_SCHEMES = ("replay", "stereo", "depthai", "raw")
#: File suffixes of recordings, by reader.
_C3D_SUFFIXES = (".c3d",)
_TRACK_SUFFIXES = (".npz",)


class ReplaySource(Closing):
    """Marker frames from a recorded file, one `MarkerFrame` per recorded frame.

    path : a C3D file (read with `read_c3d`: the up axis from the file's ``POINT:Y_SCREEN``,
        else ``up``) or a track file (``.npz``: already Y up; ``up`` is not used)
    marker_set : the frames carry its markers, in its order (``frame.labels`` is
        ``marker_set.names``); labels are matched to the file's by name, exactly. A marker of
        the set missing from the file is NaN throughout (listed in ``missing_labels``); file
        labels not in the set are ignored (listed in ``unused_labels``). A file holding none of
        the set's markers is an `InputError` (almost certainly the wrong marker set).
    pace : ``"none"``: frames as fast as the consumer takes them (deterministic, for tests and
        offline runs); ``"realtime"``: frame i is yielded no earlier than ``start +
        timestamp_ns[i]`` on the monotonic clock, start being the request for the first frame
        (for C3D that is ``start + i / fps``; a track file replays its recorded timing). Frames
        are never dropped: a consumer that falls behind gets them late.
    loop : play the recording this many times (>= 1, for soak tests); each repetition's
        timestamps continue after the previous one's, one frame interval on, and ``index``
        keeps counting.

    Attributes besides the arguments: ``fps``, ``num_frames`` (one repetition),
    ``missing_labels``, ``unused_labels``, ``up_axis_used`` (the file's up axis before
    conversion: ``"y"`` for a track file) and ``metadata`` (a track file's, or for C3D what was
    converted: ``{"source", "units", "up", "converted_from": {"format", "units", "up"}}``), in
    the form `runtime.formats.track.write_track` takes, for recording a replayed session.

    Timestamps: for a track file the recorded ones, for C3D ``round(i * 1e9 / fps)``; offset so
    frame 0 is at 0. ``index`` is the frame's position in the replay (0, 1, 2, ...).

    Each ``iter()`` replays from the beginning. Use as a context manager or call `close`;
    iterating a closed source is a ValueError, and an iteration in progress stops.
    `InputError` (naming the file or the flag) for a bad file, ``pace`` or ``up``.
    """

    def __init__(self, path, marker_set: MarkerSet, pace: str = "none", up: str | None = None,
                 loop: int = 1):
        if pace not in PACES:
            raise InputError("--pace", f"must be one of {', '.join(PACES)}, got {pace!r}")
        if isinstance(loop, bool) or not isinstance(loop, (int, np.integer)) or loop < 1:
            raise ValueError(f"loop must be an integer >= 1, got {loop!r}")
        try:
            self.path = os.fspath(path)
        except TypeError:
            raise InputError(repr(path), "not a file path") from None
        self.marker_set = marker_set
        self.pace = pace
        self.loop = int(loop)
        self._closed = False

        suffix = Path(self.path).suffix.lower()
        if suffix in _C3D_SUFFIXES:
            track, info = read_c3d(self.path, up)
            self.up_axis_used = info.up_axis_used
            self.metadata = {"source": self.path, "units": "m", "up": "y",
                             "converted_from": {"format": "c3d", "units": info.units,
                                                "up": info.up_axis_used}}
            count = track.num_frames
            stamps = np.rint(np.arange(count) * (NS_PER_S / track.fps)).astype(np.int64)
        elif suffix in _TRACK_SUFFIXES:
            if up is not None and str(up).strip().lower().lstrip("+") not in ("y", "z"):
                raise InputError(self.path, f"up must be 'y' or 'z', got {up!r}")
            recorded = read_track_file(self.path)
            track, stamps = recorded.track, recorded.timestamps_ns
            self.up_axis_used = "y"
            self.metadata = recorded.metadata
        else:
            raise InputError(self.path, f"unknown recording type {suffix or '(no suffix)'!r}: "
                                        "expected a .c3d file or a pantomap track (.npz)")
        self.fps = track.fps
        self.num_frames = track.num_frames

        names = marker_set.names
        in_file = {label: i for i, label in enumerate(track.labels)}
        self.missing_labels = tuple(n for n in names if n not in in_file)
        wanted = set(names)
        self.unused_labels = tuple(label for label in track.labels if label not in wanted)
        if len(self.missing_labels) == len(names):
            raise InputError(self.path, f"none of the {len(names)} markers of the marker set "
                                        f"{marker_set.source} is in this file; it has: "
                                        f"{_shorten(track.labels)}")
        positions = np.full((track.num_frames, len(names), 3), np.nan)
        have = [j for j, n in enumerate(names) if n in in_file]
        positions[:, have] = track.positions_world_m[:, [in_file[names[j]] for j in have]]
        positions.setflags(write=False)
        self._positions = positions

        stamps = np.asarray(stamps, dtype=np.int64)
        if len(stamps):
            stamps = stamps - stamps[0]
        stamps.setflags(write=False)
        self._timestamps_ns = stamps
        # One repetition's span: the next starts one frame interval after the latest stamp
        # (the latest, not the last: a track file may hold out-of-order stamps).
        interval = int(round(NS_PER_S / self.fps))
        self._period_ns = (int(stamps.max() - stamps.min()) + interval) if len(stamps) else 0

    # --- the source protocol -------------------------------------------------------------------
    @property
    def labels(self) -> tuple[str, ...]:
        return self.marker_set.names

    def __len__(self) -> int:
        """Frames one full iteration yields (all repetitions)."""
        return self.num_frames * self.loop

    def __iter__(self):
        if self._closed:
            raise ValueError(f"replay source {self.path} is closed")
        return self._frames()

    def _frames(self):
        labels = self.marker_set.names
        positions, stamps = self._positions, self._timestamps_ns
        realtime = self.pace == "realtime"
        start = time.monotonic_ns()
        index = 0
        for repetition in range(self.loop):
            offset = repetition * self._period_ns
            for i in range(self.num_frames):
                if self._closed:
                    return
                stamp = int(stamps[i]) + offset
                if realtime:
                    delay = start + stamp - time.monotonic_ns()
                    if delay > 0:
                        time.sleep(delay / NS_PER_S)
                yield MarkerFrame(stamp, index, labels, positions[i])
                index += 1

    def close(self) -> None:
        """Release the recording; a replay in progress stops at its next frame."""
        self._closed = True
        self._positions = None
        self._timestamps_ns = None

    def __repr__(self) -> str:
        return (f"ReplaySource({self.path!r}, {len(self.labels)} markers, {self.num_frames} "
                f"frames at {self.fps:g} fps, pace={self.pace!r}, loop={self.loop})")


def open_source(spec: str, marker_set: MarkerSet, pace: str = "none", up: str | None = None,
                loop: int = 1, skeleton=None, record_raw=None):
    """The source a ``--source`` value names, as a context manager with ``fps`` and ``labels``
    that iterates `MarkerFrame`s:

    * ``replay:FILE.c3d`` or ``replay:FILE.npz`` (`ReplaySource`);
    * ``stereo:cam0.mp4,cam1.mp4?calibration=calibration.toml`` or ``stereo:0,1?...`` (two
      videos or USB cameras, `capture.video_pairs`);
    * ``depthai:`` or ``depthai:DEVICE_ID`` (an OAK-D's mono pair, `capture.depthai_source`),
      with the device's stored calibration or ``?calibration=FILE``'s cameras (in the world);
    * ``raw:DIR`` (a raw recording, replayed through the same pipeline at ``pace``), with the
      recording's calibration or ``?calibration=FILE``'s.

    The camera sources are `capture.pair_source.MarkerFrameSource`s; ``record_raw`` (a folder)
    keeps the raw streams of ``stereo:`` and ``depthai:`` (`capture.raw_recording`).

    The camera sources need the performer's ``skeleton`` for the rest-pose bootstrap of the
    labelling. Unknown schemes and a missing argument are an `InputError` naming ``--source``.
    """
    if not isinstance(spec, str) or ":" not in spec:
        raise InputError("--source", f"{spec!r} is not a source; expected SCHEME:ARGUMENT, "
                                     "e.g. replay:take.c3d or replay:take.npz")
    scheme, _, argument = spec.partition(":")
    scheme_key = scheme.strip().lower()
    if scheme_key not in SOURCE_SCHEMES:
        close = difflib.get_close_matches(scheme_key, SOURCE_SCHEMES, n=1)
        hint = f" (did you mean {close[0]}:?)" if close else ""
        raise InputError("--source", f"unknown source scheme {scheme[:40]!r}{hint}; known: "
                                     f"{', '.join(s + ':' for s in SOURCE_SCHEMES)}")
    if record_raw is not None and scheme_key not in RECORDING_SCHEMES:
        raise InputError("--record-raw", "only a camera source (depthai:, stereo:) has raw "
                                         "streams to keep")
    if loop != 1 and scheme_key != "replay":
        raise InputError("--loop", "loops a recorded track (replay:) only")
    if scheme_key in CAMERA_SCHEMES:
        if skeleton is None:
            raise InputError("--source", f"{spec!r}: a camera source needs the performer's "
                                         "skeleton (--skeleton) to label the markers")
        return open_camera_source(spec, marker_set, skeleton, pace, record_raw)
    if not argument.strip():
        raise InputError("--source", f"{spec!r}: give the file to replay, e.g. "
                                     "replay:take.c3d")
    return ReplaySource(argument, marker_set, pace=pace, up=up, loop=loop)


def _need_skeleton(skeleton, spec: str):
    if skeleton is None:
        raise InputError("--source", f"{spec!r}: a camera source needs the performer's "
                                     "skeleton (--skeleton) to label the markers")
    return skeleton


def _shorten(labels, limit: int = 12) -> str:
    labels = list(labels)
    shown = ", ".join(labels[:limit])
    return shown + (f" and {len(labels) - limit} more" if len(labels) > limit else "")
