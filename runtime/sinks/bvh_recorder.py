"""``bvh://FILE``: a crash-safe streaming BVH recorder, and `repair_bvh` for what a crash left.

The file uses the ``--skeleton`` file's layout (joint names, OFFSETs, channel order, End Sites:
the template `runtime.formats.bvh.BvhFile` and its unit) and lines up frame for frame with the
solved frames, exactly like ``--record`` (`runtime.formats.bvh.bvh_from_motion` and the same
number formatting, so the two files' frames are identical).

Crash safety (``kill -9`` at any moment, or the machine losing power)
    `open` writes the header with the ``Frames:`` count padded with spaces to a fixed width
    (`FRAMES_FIELD_WIDTH`; BVH readers read the number and ignore the spaces) and syncs it to
    disk. Frames are buffered and written every `FLUSH_INTERVAL_S` of frames (a frame count,
    from the session fps), each time in this order: the frame lines (one ``write``), then the
    new count over the padded field in place. What a process has written survives its being
    killed, so after ``kill -9`` the count says how many whole frame lines precede it, at most
    the last `FLUSH_INTERVAL_S` of frames are lost, and the file opens in any BVH reader as
    it is. After each flush a background thread calls ``fdatasync`` (waiting for the disk,
    5-50 ms, must not stall the live loop), so a power cut loses at most about a second too.
    `close` writes the rest and syncs. Only a kill between a flush's two writes
    (microseconds), or a power cut before a sync, leaves a file with more or fewer frame lines
    than its count, or a partial last line; `repair_bvh` restores it.

Errors while recording (a full disk) never raise out of `send`: the flush's frames are counted
as lost in `status`, the file is cut back to its last whole frame, and one line goes to stderr.
A frame with a non-finite value (which no BVH reader accepts) is written as the previous
frame, and counted as an error.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import NamedTuple

import numpy as np

from runtime.formats.bvh import BvhFile, bvh_from_motion, format_bvh, parse_bvh
from runtime.formats.bvh_file import format_rows
from runtime.formats.source import decode_text, read_source_bytes
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import ReportingSink
from solver.errors import InputError
from solver.files import atomic_write_text
from solver.skeleton import Motion

__all__ = ["BvhRecorder", "repair_bvh", "BvhRepair", "FLUSH_INTERVAL_S", "FRAMES_FIELD_WIDTH"]

#: Frame time between two flushes to disk, seconds: at most this much is lost to a crash.
FLUSH_INTERVAL_S = 0.5
#: Characters reserved for the ``Frames:`` count (room for 10^12 frames).
FRAMES_FIELD_WIDTH = 12
_FRAMES_PREFIX = "Frames: "


def _header(template: BvhFile, unit_m: float, skeleton, fps: float) -> tuple[str, int]:
    """The header text with a padded zero count, and the character offset of the count."""
    empty = Motion(skeleton, np.zeros((0, skeleton.num_joints, 3, 3)),
                   np.zeros((0, skeleton.num_joints, 3)), fps)
    text = format_bvh(bvh_from_motion(empty, template, unit_m))
    head, sep, tail = text.rpartition(f"\n{_FRAMES_PREFIX}0\n")
    if not sep:
        raise ValueError("format_bvh wrote no 'Frames: 0' line")
    frame_time_line = tail.split("\n", 1)[0]
    prefix = f"{head}\n{_FRAMES_PREFIX}"
    return f"{prefix}{0:<{FRAMES_FIELD_WIDTH}d}\n{frame_time_line}\n", len(prefix)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _sync_folder(folder: Path) -> None:
    """Make a new file's directory entry durable (POSIX; a no-op where folders cannot be
    opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _BackgroundSync:
    """``fdatasync`` of one file on a daemon thread: `request` returns at once; an error is
    kept in ``error`` for the owner to report."""

    def __init__(self, fd: int):
        self._fd = fd
        self._wake = threading.Event()
        self._stopping = False
        self.error: OSError | None = None
        self._thread = threading.Thread(target=self._run, name="bvh-fdatasync", daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._wake.set()

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._stopping:
                return
            try:
                os.fdatasync(self._fd)
            except OSError as exc:
                self.error = exc

    def stop(self) -> None:
        """Finish a sync in progress and end the thread."""
        self._stopping = True
        self._wake.set()
        self._thread.join()


class BvhRecorder(ReportingSink):
    """Streams the solved frames to a BVH file (module docstring).

    Parameters
    ----------
    path : the output file (replaced if it exists)
    template : the ``--skeleton`` file's layout (`runtime.skeleton_file.load_skeleton`)
    unit_m : metres per file unit of the output (the ``--skeleton`` file's)
    name : the URL, for reports
    flush_interval_s : frame time between flushes
    """

    lossless = True

    def __init__(self, path, template: BvhFile, unit_m: float, name: str | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S):
        self.path = Path(path)
        self.template = template
        self.unit_m = float(unit_m)
        super().__init__(name or f"bvh://{path}")
        self._flush_interval_s = flush_interval_s
        self._fd: int | None = None
        self._sync: _BackgroundSync | None = None
        self._rot: list[np.ndarray] = []
        self._pos: list[np.ndarray] = []
        self._last_row: np.ndarray | None = None
        self._count = 0

    @property
    def frames_written(self) -> int:
        """Frames on disk so far (the file's ``Frames:`` count)."""
        return self._count

    def open(self, session: SessionInfo) -> None:
        skeleton = session.skeleton
        if skeleton.names != self.template.names or not np.array_equal(
                skeleton.parents, self.template.parents):
            raise InputError(self.name, "the session's skeleton is not the BVH template's "
                                        "(different joints or parents)")
        self._skeleton, self._fps = skeleton, float(session.fps)
        self._batch = max(1, int(self._fps * self._flush_interval_s))
        header, count_at = _header(self.template, self.unit_m, skeleton, self._fps)
        self._count_offset = len(header[:count_at].encode("utf-8"))
        data = header.encode("utf-8")
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            _write_all(self._fd, data)
            os.fsync(self._fd)
            _sync_folder(self.path.parent)
        except OSError as exc:
            self.close()
            raise InputError(self.path, f"cannot write the BVH recording "
                                        f"({exc.strerror or exc})") from None
        self._end = len(data)       # byte offset just past the last whole frame line
        self._count = 0
        self._sync = _BackgroundSync(self._fd)

    def send(self, frame: PoseFrame) -> None:
        if self._fd is None:
            raise RuntimeError(f"sink {self.name} is not open")
        self._rot.append(np.array(frame.rot_local, dtype=float))
        self._pos.append(np.array(frame.pos_local_m, dtype=float))
        if len(self._rot) >= self._batch:
            self._flush()

    def _rows(self) -> np.ndarray:
        """The buffered frames as BVH channel rows, non-finite frames replaced (docstring)."""
        motion = Motion(self._skeleton, np.stack(self._rot), np.stack(self._pos), self._fps)
        rows = np.array(bvh_from_motion(motion, self.template, self.unit_m).frames)
        bad = ~np.isfinite(rows).all(axis=1)
        if bad.any():
            self._report.failed("convert", ValueError(f"{int(bad.sum())} frames with "
                                                      "non-finite values written as the "
                                                      "previous frame"), frames=0)
            for k in np.flatnonzero(bad):
                rows[k] = (rows[k - 1] if k > 0 else self._last_row if self._last_row
                           is not None else np.zeros(rows.shape[1]))
        return rows

    def _flush(self) -> None:
        if not self._rot:
            return
        rows = self._rows()
        self._rot, self._pos = [], []
        data = ("\n".join(format_rows(rows)) + "\n").encode("ascii")
        count = self._count + len(rows)
        try:
            os.lseek(self._fd, self._end, os.SEEK_SET)
            _write_all(self._fd, data)
            os.pwrite(self._fd, f"{count:<{FRAMES_FIELD_WIDTH}d}".encode("ascii"),
                      self._count_offset)
        except OSError as exc:
            self._report.failed("write", exc, frames=len(rows))
            try:                    # back to the last whole frame, which the count names
                os.ftruncate(self._fd, self._end)
            except OSError:
                pass
            return
        self._end += len(data)
        self._count = count
        self._last_row = rows[-1]
        self._report.sent(len(rows))
        self._check_sync()
        self._sync.request()

    def _check_sync(self) -> None:
        error, self._sync.error = self._sync.error, None
        if error is not None:
            self._report.failed("fdatasync", error, frames=0)

    def close(self) -> None:
        if self._fd is None:
            return
        try:
            self._flush()
        finally:
            fd, self._fd = self._fd, None
            if self._sync is not None:
                self._sync.stop()
                self._check_sync()
                self._sync = None
                try:
                    os.fdatasync(fd)
                except OSError as exc:
                    self._report.failed("fdatasync", exc, frames=0)
            os.close(fd)


class BvhRepair(NamedTuple):
    """What `repair_bvh` did: frames kept, the count the file declared, lines dropped."""

    frames: int
    declared: int
    dropped_lines: int


def _motion_header_lines(lines: list[str], source: str) -> tuple[int, int]:
    """Indices of the ``Frames:`` and ``Frame Time:`` lines after ``MOTION``."""
    def next_filled(i: int) -> int:
        while i < len(lines) and not lines[i].strip():
            i += 1
        return i

    motion = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion is not None:
        frames = next_filled(motion + 1)
        time_line = next_filled(frames + 1)
        if (time_line < len(lines) - 1 and lines[frames].strip().lower().startswith("frames")
                and lines[time_line].strip().lower().startswith("frame time")):
            return frames, time_line
    raise InputError(source, "the header is incomplete (no whole 'MOTION', 'Frames:' and "
                             "'Frame Time:' lines): nothing to recover")


def repair_bvh(path) -> BvhRepair:
    """Make a BVH file that a crash left inconsistent readable again, in place (atomically).

    Keeps every whole frame line (one that ends with a line break and holds one valid number
    per channel) up to the first line that is not, drops the rest (a partial last line, the
    zeros or garbage a power cut can leave), and sets ``Frames:`` to the number kept. The
    recorder (`BvhRecorder`) ends every frame line with a line break, so a last line without
    one is a partial write. The header must be whole; the result always passes
    `runtime.formats.bvh.read_bvh`. A file that needs no repair is rewritten unchanged but for
    the padding of its count.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    BvhRepair
        ``frames`` kept, the ``declared`` count found (-1 if unreadable), ``dropped_lines``.

    Raises
    ------
    solver.errors.InputError
        If the file cannot be read or its header is incomplete or malformed.
    """
    source = str(path)
    # a crash can leave NUL bytes where the last writes were: they are cut with the rest
    lines = decode_text(read_source_bytes(path, "BVH file", "text")).split("\n")
    lines = [line.removesuffix("\r") for line in lines]
    frames_at, time_at = _motion_header_lines(lines, source)
    declared_text = lines[frames_at].split(":", 1)[-1].strip()
    declared = int(declared_text) if declared_text.isdigit() else -1
    head = lines[:frames_at] + [f"{_FRAMES_PREFIX}0"] + lines[frames_at + 1:time_at + 1]
    num_channels = parse_bvh("\n".join(head) + "\n", source).num_channels
    body = [line for line in lines[time_at + 1:-1] if line.strip()]   # whole lines only
    partial = 1 if lines[-1].strip() else 0
    kept = next((k for k, line in enumerate(body) if len(line.split()) != num_channels),
                len(body))
    while True:   # let the reader itself find any bad number, and cut there
        head[frames_at] = f"{_FRAMES_PREFIX}{kept}"
        text = "\n".join(head + body[:kept]) + "\n"
        try:
            parse_bvh(text, source)
            break
        except InputError as exc:
            bad = (exc.line or 0) - len(head) - 1
            if not 0 <= bad < kept:
                raise
            kept = bad
    atomic_write_text(path, text)
    return BvhRepair(kept, declared, len(body) - kept + partial)
