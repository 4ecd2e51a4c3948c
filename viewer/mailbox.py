"""The newest solved frame, handed from the live loop's process to the viewer's through shared
memory: a one-frame mailbox where each new frame replaces the one before.

`FrameMailbox.put` never waits: it copies a frame (a few kilobytes) into one of two slots of
shared memory, each guarded by its own lock, taken with a non-blocking try. The reader holds at
most one slot's lock at a time, for the microseconds a copy takes, so the writer always finds
the other free; it only has nothing to wait for. There is no queue, pipe or feeder thread, so
no pickling and no hand-over of the interpreter lock on the writer's side either.
`FrameMailbox.take` (the viewer's side) returns the newest frame it has not seen.

Slot layout, native byte order: an int64 header ``(seq, index, solve_ns, sent_ns,
dropped)``, then float64 ``rot_local`` (J, 3, 3), ``pos_local_m`` (J, 3), ``markers_solved_m``
(M, 3) and ``markers_observed_m`` (M, 3). ``seq`` counts the frames put (0: the slot is empty).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HEADER = ("seq", "index", "solve_ns", "sent_ns", "dropped")


@dataclass(frozen=True, eq=False)
class MailItem:
    """A frame taken from the mailbox (arrays are the reader's own copies).

    seq : how many frames had been put when this one was; index, solve_ns : the
    `runtime.types.pose_frame.PoseFrame`'s; sent_ns : ``time.monotonic_ns()`` when it was put;
    dropped : source frames the live loop had skipped so far (gaps in ``index``)
    """

    seq: int
    index: int
    solve_ns: int
    sent_ns: int
    dropped: int
    rot_local: np.ndarray
    pos_local_m: np.ndarray
    markers_solved_m: np.ndarray
    markers_observed_m: np.ndarray


class FrameMailbox:
    """Two slots of shared memory for frames of ``num_joints`` joints and ``num_markers``
    markers, made with a multiprocessing context (``spawn``); pass it to the reading process
    as a `multiprocessing.Process` argument."""

    def __init__(self, mp_context, num_joints: int, num_markers: int):
        self.num_joints, self.num_markers = int(num_joints), int(num_markers)
        floats = self.num_joints * 12 + self.num_markers * 6
        self._headers = [mp_context.RawArray("q", len(HEADER)) for _ in range(2)]
        self._floats = [mp_context.RawArray("d", max(floats, 1)) for _ in range(2)]
        self._locks = [mp_context.Lock() for _ in range(2)]
        self._seq = 0
        self._views = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_views"] = None                          # numpy views are rebuilt per process
        return state

    def _slot(self, k: int):
        if self._views is None:
            j, m = self.num_joints, self.num_markers
            views = []
            for header, floats in zip(self._headers, self._floats):
                flat = np.frombuffer(floats, dtype=np.float64)
                parts = np.split(flat[:j * 12 + m * 6], np.cumsum([j * 9, j * 3, m * 3]))
                views.append((np.frombuffer(header, dtype=np.int64), parts[0].reshape(j, 3, 3),
                              parts[1].reshape(j, 3), parts[2].reshape(m, 3),
                              parts[3].reshape(m, 3)))
            self._views = views
        return self._views[k]

    def put(self, index: int, solve_ns: int, sent_ns: int, dropped: int, rot_local,
            pos_local_m, markers_solved_m, markers_observed_m) -> bool:
        """Copy a frame in without waiting; False (nothing written) only if both slots are
        busy, which one reader cannot make happen. ValueError for arrays of other shapes."""
        j, m = self.num_joints, self.num_markers
        shapes = [np.shape(a) for a in (rot_local, pos_local_m, markers_solved_m,
                                        markers_observed_m)]
        if shapes != [(j, 3, 3), (j, 3), (m, 3), (m, 3)]:
            raise ValueError(f"a frame of {j} joints and {m} markers was expected, got arrays "
                             f"of shapes {shapes}")
        seq = self._seq + 1
        for k in (seq % 2, 1 - seq % 2):
            if self._locks[k].acquire(False):
                try:
                    header, rot, pos, solved, observed = self._slot(k)
                    rot[...], pos[...] = rot_local, pos_local_m
                    solved[...], observed[...] = markers_solved_m, markers_observed_m
                    header[:] = (seq, index, solve_ns, sent_ns, dropped)
                finally:
                    self._locks[k].release()
                self._seq = seq
                return True
        return False

    def take(self, after_seq: int = 0) -> MailItem | None:
        """The newest frame put after the ``after_seq``-th, or None if there is none (the
        reader's side: may wait the microseconds the writer holds a slot)."""
        newest = None
        for k in range(2):
            with self._locks[k]:
                header, rot, pos, solved, observed = self._slot(k)
                seq = int(header[0])
                if seq > after_seq and (newest is None or seq > newest.seq):
                    newest = MailItem(*(int(v) for v in header), rot.copy(), pos.copy(),
                                      solved.copy(), observed.copy())
        return newest
