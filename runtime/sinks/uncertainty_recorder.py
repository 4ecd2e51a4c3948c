"""``--uncertainty FILE.csv``: every output frame's joints' posterior position scale.

The CSV has the header ``frame,joint,sigma_m`` and one row per output frame and joint, in the
skeleton's joint order: ``frame`` counts the output frames from 0, as the recorded BVH numbers
its frames; ``joint`` is the joint's name; ``sigma_m`` is the square root of the mean of the
three diagonal entries of the joint's world-position posterior covariance, in metres
(`solver.horizon.RecedingHorizon.joint_sigma_m`, `solver.posterior` offline), written with 6
significant digits. Rows are written as frames arrive and flushed each frame, so a crash loses
at most the frame being written. `open` checks that the file can be created.
"""

from __future__ import annotations

from pathlib import Path

from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import ReportingSink
from solver.errors import InputError

__all__ = ["UncertaintyRecorder", "HEADER", "uncertainty_rows"]

HEADER = "frame,joint,sigma_m"


def uncertainty_rows(frame: int, joint_names, sigma_m) -> str:
    """The CSV rows of one frame (with their newlines)."""
    return "".join(f"{frame},{name},{float(s):.6g}\n" for name, s in zip(joint_names, sigma_m))


class UncertaintyRecorder(ReportingSink):
    """Writes each frame's ``joint_sigma_m`` as CSV rows (module docstring)."""

    lossless = True

    def __init__(self, path, name: str | None = None):
        self.path = Path(path)
        super().__init__(name or f"uncertainty {path}")
        self._file = None
        self._names: tuple[str, ...] = ()
        self._frames = 0

    def open(self, session: SessionInfo) -> None:
        try:
            self._file = open(self.path, "w", encoding="utf-8", newline="")
        except OSError as exc:
            raise InputError(self.path, f"cannot write it ({exc.strerror or exc})") from None
        self._names = tuple(session.skeleton.names)
        self._frames = 0
        self._file.write(HEADER + "\n")

    def send(self, frame: PoseFrame) -> None:
        if self._file is None:
            raise RuntimeError(f"sink {self.name} is not open")
        if frame.joint_sigma_m is None:
            raise RuntimeError(f"sink {self.name}: a frame came without joint_sigma_m")
        try:
            self._file.write(uncertainty_rows(self._frames, self._names, frame.joint_sigma_m))
            self._file.flush()
        except OSError as exc:
            self._report.failed("write", exc)
        else:
            self._report.sent()
        self._frames += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
