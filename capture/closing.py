"""The close-once protocol of the capture sources and recorders.

A source (`capture.replay.ReplaySource`, the pair sources) or a recorder
(`capture.raw_recording.RawRecorder`) holds files, devices or pipelines until its ``close``.
`Closing` gives each the same ``closed`` flag and the context manager that calls ``close`` on
the way out, whatever ends the block."""

from __future__ import annotations

from typing import Self

__all__ = ["Closing"]


class Closing:
    """Mixin: ``closed`` (False until the subclass's ``close`` sets ``self._closed = True``) and
    ``with obj: ...`` closing ``obj`` at the block's end, on an exception too."""

    _closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
