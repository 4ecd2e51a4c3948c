"""The live loop: source -> solver -> sinks, each stage in its own thread, bounded queues between.

    source thread ──frames──▶ solver (calling thread) ──PoseFrame──▶ one thread per sink

* **Back-pressure.** With a real-time source (``drop_late=True``) the source never waits: when
  the solver falls behind and the frame queue is full, the oldest queued frame is dropped and
  counted (``dropped_late``). With ``--pace none`` (``drop_late=False``) the source waits for
  the solver and the solver for the sinks, and nothing is dropped, so a replay is
  deterministic and every sink gets every frame. Each sink has its own small queue; behind a
  real-time source a slow sink loses its oldest frames (counted per sink) and never holds up
  the solver or the other sinks; a sink marked ``lossless`` (the file recorders, whose
  ``send`` only buffers) is waited for instead, so a recording has every solved frame.
* **Timestamps.** Frames whose timestamp is not after the last accepted one (duplicated or out
  of order) are dropped and counted (``dropped``).
* **Clocks and statistics.** All times are `time.monotonic_ns`. Per stage, latencies go into
  fixed-size log histograms (`LatencyHistogram`), so memory stays flat however long the loop
  runs: ``queue`` (arrival -> solver start), ``solve``, ``latency`` (arrival -> pose handed to
  the sinks) and per sink ``send``.
* **Idle work.** A solver may offer ``prepare``: the part of the next frame's solve that needs
  no markers (`solver.horizon.RecedingHorizon.prepare`). When no frame is waiting after a pose
  is handed out, the loop first blocks for `IDLE_WORK_DELAY_S` (the sink threads take the
  interpreter and send this frame), then runs ``prepare`` and waits for the frame: a
  real-time source's frames find that work done, off their latency. Behind the source
  (frames queued) it never runs here; the solver does it inline, with the same result.
* **Stopping.** `LiveLoop.stop` (wired to SIGINT/SIGTERM by `handle_signals`) ends the source;
  the frames already queued are solved, every sink drains its queue and is closed (files
  finalised). A sink that raises is reported once and the loop goes on without losing the
  others.
"""

from __future__ import annotations

import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from runtime.types.frames import MarkerFrame
from runtime.types.pose_frame import PoseFrame

#: Frames the source may queue ahead of the solver.
FRAME_QUEUE = 4
#: Solved frames a sink may queue before its oldest are dropped.
SINK_QUEUE = 8
#: After handing a pose to the sinks, how long the solver thread stays out of their way
#: before it does the next frame's idle work (a VMC frame is encoded and sent in ~0.5-1 ms).
IDLE_WORK_DELAY_S = 0.002


class LogHistogram:
    """Non-negative values in log-spaced bins from ``low`` up over ``decades`` decades
    (``bins_per_decade`` per decade; values below ``low`` share one bin): bounded memory,
    percentiles to within half a bin (about 1 % at 100 a decade), in the values' unit."""

    def __init__(self, low: float, decades: int, bins_per_decade: int = 100):
        self.low, self.bins_per_decade = float(low), int(bins_per_decade)
        self.counts = np.zeros(int(decades) * self.bins_per_decade + 2, dtype=np.int64)
        self.count = 0
        self.max = 0.0

    def add(self, value: float) -> None:
        v = max(float(value), 0.0)
        self.count += 1
        self.max = max(self.max, v)
        if v < self.low:
            self.counts[0] += 1
            return
        b = 1 + int(math.log10(v / self.low) * self.bins_per_decade)
        self.counts[min(b, len(self.counts) - 1)] += 1

    def add_many(self, values: np.ndarray) -> None:
        """`add` for every value of ``values``."""
        v = np.maximum(np.asarray(values, dtype=float).ravel(), 0.0)
        if not len(v):
            return
        self.count += len(v)
        self.max = max(self.max, float(v.max()))
        with np.errstate(divide="ignore"):
            b = 1 + np.floor(np.log10(v / self.low) * self.bins_per_decade)
        b = np.where(v < self.low, 0, np.minimum(b, len(self.counts) - 1)).astype(np.int64)
        np.add.at(self.counts, b, 1)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100), NaN when empty; q = 100 is the max."""
        if self.count == 0:
            return float("nan")
        if q >= 100:
            return self.max
        rank = q / 100 * self.count
        b = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1)))
        if b == 0:
            return self.low / 2
        return min(self.low * 10 ** ((b - 0.5) / self.bins_per_decade), self.max)


class LatencyHistogram(LogHistogram):
    """Durations (ns) from 1 µs to 100 s, reported in milliseconds."""

    def __init__(self):
        super().__init__(low=1_000, decades=8)

    def percentile_ms(self, q: float) -> float:
        """The q-th percentile (0..100) in milliseconds, NaN when empty; q = 100 is the max."""
        return self.percentile(q) / 1e6

    def summary(self, which: dict[str, float]) -> dict[str, float]:
        return {name: self.percentile_ms(q) for name, q in which.items()}


SOLVE_PERCENTILES = {"p50": 50, "p90": 90, "p99": 99, "max": 100}
LATENCY_PERCENTILES = {"p50": 50, "p99": 99}


@dataclass
class LoopStats:
    frames_in: int = 0
    frames_out: int = 0
    dropped: int = 0
    dropped_late: int = 0
    stages: dict[str, LatencyHistogram] = field(default_factory=lambda: {
        "queue": LatencyHistogram(), "solve": LatencyHistogram(), "pose": LatencyHistogram(),
        "latency": LatencyHistogram()})
    sink_dropped: dict[str, int] = field(default_factory=dict)
    sink_errors: dict[str, str] = field(default_factory=dict)

    def report(self, sinks: Sequence = ()) -> dict:
        """The ``--stats`` document (issue 4's keys, plus per-stage and per-sink detail)."""
        out = {"frames_in": self.frames_in, "frames_out": self.frames_out,
               "dropped": self.dropped, "dropped_late": self.dropped_late,
               "solve_ms": self.stages["solve"].summary(SOLVE_PERCENTILES),
               "latency_ms": self.stages["latency"].summary(LATENCY_PERCENTILES),
               "stages_ms": {name: h.summary(LATENCY_PERCENTILES)
                             for name, h in self.stages.items()}}
        sink_report = {}
        for sink in sinks:
            status = getattr(sink, "status", None)
            sink_report[sink.name] = {
                "dropped": self.sink_dropped.get(sink.name, 0),
                **({} if status is None else status.as_dict()),
                **({"error": self.sink_errors[sink.name]}
                   if sink.name in self.sink_errors else {})}
        if sink_report:
            out["sinks"] = sink_report
        return out


_END = object()


def _put_dropping_oldest(q: queue.Queue, item) -> bool:
    """Put without waiting; if the queue is full, drop its oldest item first. True if an
    item was dropped."""
    dropped = False
    while True:
        try:
            q.put_nowait(item)
            return dropped
        except queue.Full:
            try:
                q.get_nowait()
                dropped = True
            except queue.Empty:
                pass


class _SinkWorker:
    """One sink on its own thread, fed by a bounded queue whose oldest frames are dropped when
    the sink falls behind."""

    def __init__(self, sink, stats: LoopStats):
        self.sink, self.stats = sink, stats
        self.queue: queue.Queue = queue.Queue(maxsize=SINK_QUEUE)
        self.send_ns = LatencyHistogram()
        stats.stages[f"send {sink.name}"] = self.send_ns
        stats.sink_dropped[sink.name] = 0
        self.thread = threading.Thread(target=self._run, name=f"sink {sink.name}", daemon=True)
        self.failed = False

    def start(self) -> None:
        self.thread.start()

    def offer(self, frame: PoseFrame, wait: bool) -> None:
        """Queue a frame: waiting for room (``--pace none``: nothing is lost), or dropping
        the sink's oldest queued frame (behind a real-time source)."""
        if wait or getattr(self.sink, "lossless", False):
            while self.thread.is_alive():
                try:
                    self.queue.put(frame, timeout=0.1)
                    return
                except queue.Full:
                    continue
        elif _put_dropping_oldest(self.queue, frame):
            self.stats.sink_dropped[self.sink.name] += 1

    def finish(self) -> None:
        """Let the sink drain its queue, then wait for it."""
        while True:
            try:
                self.queue.put(_END, timeout=0.1)
                break
            except queue.Full:
                if not self.thread.is_alive():
                    break
        self.thread.join()

    def _run(self) -> None:
        while True:
            frame = self.queue.get()
            if frame is _END:
                return
            if self.failed:
                continue
            start = time.monotonic_ns()
            try:
                self.sink.send(frame)
            except Exception as exc:          # a sink's bug must not stop the loop
                self.failed = True
                self.stats.sink_errors[self.sink.name] = f"{type(exc).__name__}: {exc}"
                print(f"pantomap: warning: sink {self.sink.name} failed and is stopped: "
                      f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                continue
            self.send_ns.add(time.monotonic_ns() - start)


class LiveLoop:
    """Run frames from ``source`` through ``solve`` into ``sinks`` (module docstring).

    source : iterable of `MarkerFrame`; if it has a ``close()`` the loop calls it on stop
    solve : callable(MarkerFrame) -> the solver's result (timed as ``solve``)
    to_pose : callable(MarkerFrame, result) -> the PoseFrames for the sinks, in order (timed
        as ``pose``; their ``solve_ns`` is replaced by the measured solve time): one as a
        rule, none while a lagged solver has no new frame to give, more to catch up
    sinks : opened sinks (``send(PoseFrame)``, ``name``)
    drop_late : True for a real-time source (never wait for the solver; drop the oldest)
    on_frame : called with each frame and the solver's result after its poses went out
    prepare : callable() doing the solver's idle work for the next frame (module docstring)
    finish : callable() -> the PoseFrames still owed when the source ends or the loop stops
        (a lagged solver's last frames), sent before the sinks close
    lockstep : the source reads a frame only once the one before it is solved (or dropped):
        a camera source labelling by the solver's predictions (``on_frame``) then labels
        every frame from the same solved frames, so a replay with ``--pace none`` gives the
        same output every time; ignored with ``drop_late``
    ``frames_out`` counts the poses sent; ``latency`` is measured per frame that gave poses.
    """

    def __init__(self, source: Iterable[MarkerFrame], solve: Callable,
                 to_pose: Callable[..., Sequence[PoseFrame]], sinks: Sequence = (),
                 drop_late: bool = False, on_frame: Callable[..., None] | None = None,
                 prepare: Callable[[], None] | None = None,
                 finish: Callable[[], Sequence[PoseFrame]] | None = None,
                 lockstep: bool = False):
        self.source, self.solve, self.to_pose = source, solve, to_pose
        self.prepare, self.finish = prepare, finish
        self.lockstep = lockstep and not drop_late
        self._finished = threading.Semaphore(0)     # frames the solver is done with
        self.drop_late = drop_late
        self.on_frame = on_frame
        self.stats = LoopStats()
        self.workers = [_SinkWorker(s, self.stats) for s in sinks]
        self._frames: queue.Queue = queue.Queue(maxsize=FRAME_QUEUE)
        self._stop = threading.Event()
        self._source_error: BaseException | None = None

    def stop(self) -> None:
        """Ask the loop to end: the source stops, queued work finishes, sinks close."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _read_source(self) -> None:
        try:
            for frame in self.source:
                if self._stop.is_set():
                    break
                item = (frame, time.monotonic_ns())
                self.stats.frames_in += 1
                if self.drop_late:
                    if _put_dropping_oldest(self._frames, item):
                        self.stats.dropped_late += 1
                else:
                    while not self._stop.is_set():
                        try:
                            self._frames.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    while self.lockstep and not self._stop.is_set():
                        if self._finished.acquire(timeout=0.1):
                            break
        except BaseException as exc:          # reported by run(), in the calling thread
            self._source_error = exc
        finally:
            close = getattr(self.source, "close", None)
            if close is not None:
                close()
            while True:
                try:
                    self._frames.put(_END, timeout=0.1)
                    break
                except queue.Full:
                    if self._stop.is_set():
                        try:
                            self._frames.get_nowait()
                        except queue.Empty:
                            pass

    def _next_item(self, after_pose: bool):
        """The next queued frame (or the end); while none is waiting after a pose, the idle
        work."""
        if self.prepare is None or not after_pose:
            return self._frames.get()
        try:
            return self._frames.get(timeout=IDLE_WORK_DELAY_S)
        except queue.Empty:
            self.prepare()
            return self._frames.get()

    def _send(self, poses: Sequence[PoseFrame]) -> None:
        for pose in poses:
            for w in self.workers:
                w.offer(pose, wait=not self.drop_late)
        self.stats.frames_out += len(poses)

    def run(self) -> LoopStats:
        """Run until the source ends or `stop` is called; returns the statistics."""
        for w in self.workers:
            w.start()
        reader = threading.Thread(target=self._read_source, name="source", daemon=True)
        reader.start()
        last_timestamp = None
        stats = self.stats
        solved = 0
        try:
            while True:
                item = self._next_item(after_pose=solved > 0)
                if item is _END:
                    break
                frame, arrived_ns = item
                if last_timestamp is not None and frame.timestamp_ns <= last_timestamp:
                    stats.dropped += 1
                    self._finished.release()
                    continue
                last_timestamp = frame.timestamp_ns
                start = time.monotonic_ns()
                stats.stages["queue"].add(start - arrived_ns)
                result = self.solve(frame)
                solved += 1
                done = time.monotonic_ns()
                stats.stages["solve"].add(done - start)
                poses = [replace(p, solve_ns=done - start) for p in self.to_pose(frame, result)]
                stats.stages["pose"].add(time.monotonic_ns() - done)
                self._send(poses)
                if self.on_frame is not None:
                    self.on_frame(frame, result)
                self._finished.release()
                if poses:
                    stats.stages["latency"].add(time.monotonic_ns() - arrived_ns)
        finally:
            self._stop.set()
            reader.join()
            try:
                if self.finish is not None:
                    self._send(self.finish())
            finally:
                for w in self.workers:
                    w.finish()
        if self._source_error is not None:
            raise self._source_error
        return stats


@contextmanager
def handle_signals(loop: LiveLoop):
    """SIGINT and SIGTERM stop the loop cleanly (main thread only); restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def on_signal(signum, _frame):
        loop.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
