"""``c3d://FILE``: the solved marker positions (where the marker set's markers lie on the solved
body, `runtime.types.pose_frame.PoseFrame.markers_solved_m`) as a C3D file, for tools that compare
them with the observed markers.

The file: millimetres, Y up stated in ``POINT:X_SCREEN``/``POINT:Y_SCREEN`` (``+X``/``+Y``, so
the file's axes are the world's), ``POINT:RATE`` the session fps, the marker set's names as
labels, one C3D frame per solved frame; NaN (a marker the solver did not place) is written as
missing.

Crash safety. A C3D's header states its frame count, so it cannot be appended to; the frames go
to a journal beside it as they come (``FILE.c3d.journal``, `journal_path`: a JSON header line,
then each frame's float32 markers), each written straight to the file (a killed process loses
none of them), the journal flushed to the disk every `SYNC_EVERY_S`. `close` writes the C3D
atomically (`runtime.formats.c3d.write_c3d`) and removes the journal. After a crash the journal
remains: ``pantomap repair-c3d FILE.c3d`` (`repair_c3d`) writes the C3D from its whole frames.

Failures. A write that fails (disk full, the file's size limit) is reported once on stderr and
counted in the sink's status (``--stats``); the frames before it are kept in the journal, and
the C3D at `close` still holds every frame (kept in memory, float32: 41 markers at 30 fps are
about 53 MB an hour). If that write fails too, the journal stays for `repair_c3d`.

`open` checks that the folder exists and is writable, so a bad path fails at the start rather
than at the end of a take. A session with no frames or no markers writes no file (C3D cannot
hold it) and says so on stderr.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from runtime.formats.c3d import write_c3d
from runtime.formats.source import read_source_bytes
from runtime.types.markers import MarkerTrack
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import ReportingSink
from solver.errors import InputError

__all__ = ["C3dRecorder", "C3D_UNITS", "C3D_UP", "journal_path", "repair_c3d"]

#: Units and up axis of the written file.
C3D_UNITS = "mm"
C3D_UP = "y"
#: The journal is flushed to the disk at least this often, seconds (what a power cut may
#: lose; a killed process loses nothing written).
SYNC_EVERY_S = 1.0
_JOURNAL_FORMAT = "pantomap-c3d-journal"


def journal_path(path) -> Path:
    """The journal of the C3D file ``path`` (module docstring)."""
    path = Path(path)
    return path.with_name(path.name + ".journal")


class C3dRecorder(ReportingSink):
    """Journals ``markers_solved_m`` as they come and writes them as C3D at `close` (module
    docstring)."""

    lossless = True

    def __init__(self, path, name: str | None = None):
        self.path = Path(path)
        super().__init__(name or f"c3d://{path}")
        self._frames: list[np.ndarray] = []
        self._session: SessionInfo | None = None
        self._journal: int | None = None
        self._synced_at = 0.0

    def open(self, session: SessionInfo) -> None:
        journal = journal_path(self.path)
        header = json.dumps({"format": _JOURNAL_FORMAT, "fps": session.fps,
                             "labels": list(session.marker_names)}) + "\n"
        try:
            fd = os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise InputError(self.path, f"cannot write in {self.path.parent} "
                                        f"({exc.strerror or exc})") from None
        try:
            os.write(fd, header.encode())
        except OSError as exc:
            os.close(fd)
            raise InputError(self.path, f"cannot write {journal.name} ({exc.strerror or exc})"
                             ) from None
        self._journal, self._synced_at = fd, time.monotonic()
        self._session = session
        self._frames = []

    def send(self, frame: PoseFrame) -> None:
        if self._session is None:
            raise RuntimeError(f"sink {self.name} is not open")
        markers = np.array(frame.markers_solved_m, dtype=np.float32)
        markers[~np.isfinite(markers)] = np.nan
        self._frames.append(markers)
        if self._journal is None:               # the journal failed: the frame is in memory
            return
        try:
            os.write(self._journal, markers.tobytes())
            now = time.monotonic()
            if now - self._synced_at >= SYNC_EVERY_S:
                os.fsync(self._journal)
                self._synced_at = now
        except OSError as exc:
            self._report.failed("writing the journal", exc)
            self._close_journal()
        else:
            self._report.sent()

    def _close_journal(self) -> None:
        if self._journal is not None:
            try:
                os.close(self._journal)
            except OSError:
                pass
            self._journal = None

    def close(self) -> None:
        session, self._session = self._session, None
        if session is None:
            return
        self._close_journal()
        frames, self._frames = self._frames, []
        journal = journal_path(self.path)
        if not frames or not session.marker_names:
            print(f"pantomap: sink {self.name}: no {'frames' if not frames else 'markers'}, "
                  f"no C3D written", file=sys.stderr, flush=True)
            journal.unlink(missing_ok=True)
            return
        track = MarkerTrack(session.marker_names, np.stack(frames), session.fps,
                            os.fspath(self.path))
        try:
            write_c3d(self.path, track, units=C3D_UNITS, up=C3D_UP)
        except (OSError, RuntimeError, ValueError) as exc:
            self._report.failed("writing the C3D file", exc)
            self.status.frames_sent, self.status.frames_failed = 0, len(frames)   # none in it
            print(f"pantomap: sink {self.name}: the frames written before are in "
                  f"{journal}; pantomap repair-c3d {self.path} writes them as C3D",
                  file=sys.stderr, flush=True)
            return
        journal.unlink(missing_ok=True)


def repair_c3d(path) -> int:
    """Write the C3D file ``path`` from the journal a crash left beside it (`journal_path`):
    its whole frames, a frame cut short dropped. Returns the frames written; InputError naming
    the journal when there is none or it is not one."""
    journal = journal_path(path)
    data = read_source_bytes(journal, "C3D recorder journal")
    head, sep, body = data.partition(b"\n")
    try:
        header = json.loads(head.decode("utf-8")) if sep else None
    except (UnicodeDecodeError, ValueError, RecursionError):
        header = None
    if not isinstance(header, dict) or header.get("format") != _JOURNAL_FORMAT:
        raise InputError(journal, f"not a {_JOURNAL_FORMAT} file")
    labels, fps = header.get("labels"), header.get("fps")
    if (not isinstance(labels, list) or not labels or not all(isinstance(n, str) for n in labels)
            or not isinstance(fps, (int, float)) or not 0 < fps < float("inf")):
        raise InputError(journal, "its header lacks the marker names or the rate")
    frame_bytes = 4 * 3 * len(labels)
    count = len(body) // frame_bytes
    if count == 0:
        raise InputError(journal, "holds no whole frame")
    markers = np.frombuffer(body[:count * frame_bytes], dtype=np.float32).reshape(
        count, len(labels), 3).astype(float)
    write_c3d(path, MarkerTrack(tuple(labels), markers, float(fps), os.fspath(path)),
              units=C3D_UNITS, up=C3D_UP)
    journal.unlink()
    return count
