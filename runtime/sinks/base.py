"""What every output sink is: the `Sink` protocol, its health counters, and opening a group of
sinks so that they are all closed again whatever happens.

A sink is made from a URL (`runtime.sinks.url.make_sink`) without touching any device or file,
then gets a `runtime.types.pose_frame.SessionInfo` once in `open`, a
`runtime.types.pose_frame.PoseFrame` per solved frame in `send`, and `close` at the end. `open` may
raise `solver.errors.InputError` (the skeleton cannot be mapped, the device or file cannot be
opened): that is the last moment a sink may stop the session. From then on a sink never raises out
of `send` for a device or network problem and never blocks for long: it counts the failure in its
`SinkStatus`, writes one warning line to stderr per outage (not one per frame), and recovers by
itself where it can."""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass
from typing import Protocol, runtime_checkable

from runtime.types.pose_frame import PoseFrame, SessionInfo


@dataclass
class SinkStatus:
    """Health of one sink, for the live report (``--stats``) and the tests.

    frames_sent : frames delivered (written, sent or queued to the OS)
    frames_failed : frames lost to an error (device gone, send refused, disk full)
    errors : failed operations, including failed attempts to reconnect
    outages : times the sink went from working to failing
    warnings : problems said at start that do not stop it (a serial line too slow)
    connected : whether the last operation worked
    last_error : text of the most recent error, or None
    """

    frames_sent: int = 0
    frames_failed: int = 0
    errors: int = 0
    outages: int = 0
    warnings: int = 0
    connected: bool = True
    last_error: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


class OutageReport:
    """Keeps a `SinkStatus` and says on stderr, once, when a sink starts failing and when it
    works again, however many frames fail in between."""

    def __init__(self, name: str, status: SinkStatus, stream=None):
        self.name = name
        self.status = status
        self.stream = stream

    def failed(self, what: str, exc: BaseException, frames: int = 1) -> None:
        """Count ``frames`` lost to ``exc`` (``what`` failed); warn if this starts an outage."""
        status = self.status
        status.errors += 1
        status.frames_failed += frames
        status.last_error = f"{what}: {exc}"
        if status.connected:
            status.connected = False
            status.outages += 1
            self._say(f"warning: sink {self.name}: {what} failed: {exc}")

    def retry_failed(self, exc: BaseException) -> None:
        """A reconnection attempt failed: counted, not reported (the outage already was)."""
        self.status.errors += 1
        self.status.last_error = f"reconnect: {exc}"

    def sent(self, frames: int = 1) -> None:
        """``frames`` delivered; if the sink was failing, say that it works again."""
        status = self.status
        status.frames_sent += frames
        if not status.connected:
            status.connected = True
            self._say(f"sink {self.name}: working again after {status.errors} errors")

    def _say(self, line: str) -> None:
        print(f"pantomap: {line}", file=self.stream or sys.stderr, flush=True)


class ReportingSink:
    """What the sinks share: ``name`` (the URL), its ``status`` and the `OutageReport` that
    keeps it (``self._report``). ``lossless``: the live loop waits for the sink rather than
    drop frames (the file recorders, which keep every frame)."""

    lossless = False

    def __init__(self, name: str):
        self.name = name
        self.status = SinkStatus()
        self._report = OutageReport(name, self.status)


@runtime_checkable
class Sink(Protocol):
    """An output of the live loop (module docstring).

    name : the URL the sink was made from, for reports and messages
    status : its `SinkStatus`
    """

    name: str
    status: SinkStatus

    def open(self, session: SessionInfo) -> None:
        """Acquire the device or file for this session; `InputError` if that is impossible."""

    def send(self, frame: PoseFrame) -> None:
        """Deliver one solved frame; never raises for device or network trouble."""

    def close(self) -> None:
        """Flush and release everything; safe to call twice, or after a failed `open`."""


@contextmanager
def opened_sinks(sinks: Sequence[Sink], session: SessionInfo) -> Iterator[Sequence[Sink]]:
    """Open every sink (in order) for the session, yield them, and on the way out close, in
    reverse order, every sink whose `open` was called, also when a later `open`, the body or
    another `close` raises."""
    with ExitStack() as stack:
        for sink in sinks:
            stack.callback(sink.close)
            sink.open(session)
        yield sinks
