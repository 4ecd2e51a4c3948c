"""What a constraint file takes from the files it names: key poses and tracks from BVH, C3D and
marker CSV files, matched to the skeleton and resampled to the motion's rate.

`ReferencedFiles` is a part of the constraint-file parser (`runtime.offline.constraint_parser`, and
the body and point parsers built on it). It reads each file once (cached), resolves relative
paths against the constraint file's folder, and turns every problem into the table's
`solver.errors.InputError`. It expects of the parser: ``skeleton``, ``base_dir``, ``fps`` (of
the motion to synthesise) and the two caches ``_bvh_cache`` and ``_track_cache``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.formats.marker_csv import read_marker_csv
from runtime.types.toml_table import TomlTable, describe, plural
from solver.errors import InputError
from solver.kinematics import forward_kinematics, points_world
from solver.resample import resample_motion, resample_points
from solver.skeleton import Motion

#: Slack when counting how many input frames a resampled span needs.
_COUNT_SLACK = 1e-9


def names_text(names) -> str:
    return ", ".join(names) if names else "(none)"


def short_list(names, limit: int = 8) -> str:
    """The first ``limit`` names joined by commas, and how many more there are."""
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


class ReferencedFiles:
    """The parser's reading of referenced files (module docstring)."""

    def _path(self, t: TomlTable, key: str) -> tuple[Path, str]:
        written = t.string(key)
        path = Path(written)
        if not path.is_absolute():
            path = self.base_dir / path
        return path, written

    def _read(self, t: TomlTable, key: str, written: str, path: Path, read):
        try:
            return read()
        except InputError as exc:
            raise t.error(f"{key} {written!r}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - nothing but InputError leaves this module
            raise t.error(f"{key} {written!r}: {path}: cannot read it ({type(exc).__name__}: "
                          f"{exc})") from None

    def _bvh(self, t: TomlTable, key: str = "bvh") -> tuple[Motion, str]:
        path, written = self._path(t, key)
        cache_key = str(path)
        if cache_key not in self._bvh_cache:
            self._bvh_cache[cache_key] = self._read(t, key, written, path,
                                                    lambda: load_bvh_motion(path)[0])
        return self._bvh_cache[cache_key], written

    def _joint_permutation(self, t: TomlTable, motion: Motion, written: str) -> np.ndarray:
        """For each skeleton joint, its index in the BVH; the names and parents must agree."""
        file_names = motion.skeleton.names
        names = self.skeleton.names
        missing = [n for n in names if n not in file_names]
        extra = [n for n in file_names if n not in names]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"it lacks {short_list(missing)}")
            if extra:
                parts.append(f"it has joints the skeleton does not: {short_list(extra)}")
            raise t.error(f"bvh {written!r} does not have this skeleton's joints: "
                          f"{'; '.join(parts)}")
        perm = np.array([file_names.index(n) for n in names], dtype=np.int64)
        for j in range(len(names)):
            self._check_parent(t, motion, written, j, perm[j])
        return perm

    def _check_parent(self, t: TomlTable, motion: Motion, written: str, j: int, jf: int) -> None:
        parent = self.skeleton.parents[j]
        file_parent = motion.skeleton.parents[jf]
        want = None if parent < 0 else self.skeleton.names[parent]
        got = None if file_parent < 0 else motion.skeleton.names[file_parent]
        if want != got:
            def show(p):
                return "the root" if p is None else repr(p)
            raise t.error(f"bvh {written!r}: joint {self.skeleton.names[j]!r} has parent "
                          f"{show(got)} there but {show(want)} in the skeleton")

    def _source_frames(self, t: TomlTable, count: int, available: int, written: str
                       ) -> np.ndarray:
        if not t.has("source_frames"):
            if available < count:
                raise t.error(f"bvh {written!r} has {plural(available, 'frame')} but {count} are "
                              "needed; "
                              "give source_frames")
            return np.arange(count, dtype=np.int64)
        value = t["source_frames"]
        if not isinstance(value, list):
            raise t.error(f"source_frames must be a list of frame numbers, got "
                          f"{describe(value)}")
        if len(value) != count:
            raise t.error(f"source_frames has {plural(len(value), 'entry')} but frames has "
                          f"{count}")
        return np.array([t.index("source_frames", v, 0, available - 1,
                                 f" (the frames of {written!r})") for v in value], np.int64)

    def _source_start(self, t: TomlTable) -> int:
        if not t.has("source_start"):
            return 0
        start = t.integer("source_start")
        if start < 0:
            raise t.error(f"source_start must be >= 0, got {start}")
        return start

    def _span_count(self, t: TomlTable, what: str, total: int, fps_in: float, source_start: int,
                    count: int) -> int:
        """How many input frames from source_start give ``count`` frames at self.fps (at most
        all that are left); InputError when the file is too short."""
        left = total - source_start
        ratio = fps_in / self.fps
        available = 0
        if left > 0:
            outputs = (left - 1) * self.fps / fps_in + _COUNT_SLACK
            available = int(math.floor(outputs)) + 1 if math.isfinite(outputs) else count
        if available < count:
            rate = ("" if fps_in == self.fps
                    else f" (resampled from {fps_in:g} to {self.fps:g} fps)")
            raise t.error(f"{what} has {plural(max(available, 0), 'frame')} from source frame "
                          f"{source_start}{rate}, but {count} are needed")
        needed = (count - 1) * ratio
        if not math.isfinite(needed) or needed >= left:
            return left
        return min(left, int(math.floor(needed + _COUNT_SLACK)) + 2)

    def _motion_span(self, t: TomlTable, motion: Motion, written: str, source_start: int,
                     count: int) -> Motion:
        """``count`` frames of the motion at self.fps, file frame source_start first."""
        n_in = self._span_count(t, f"bvh {written!r}", motion.num_frames, motion.fps,
                                source_start, count)
        span = motion.frames(source_start, source_start + n_in)
        if span.fps != self.fps:
            span = resample_motion(span, self.fps)
        if span.num_frames < count:  # not expected: _span_count allows for the rounding
            raise t.error(f"bvh {written!r} gives only {plural(span.num_frames, 'frame')} at "
                          f"{self.fps:g} fps, {count} are needed")
        return span.frames(0, count)

    def _track_span(self, t: TomlTable, positions: np.ndarray, fps_in: float, what: str,
                    source_start: int, count: int) -> np.ndarray:
        """(count, 3) points at self.fps, file frame source_start first."""
        n_in = self._span_count(t, what, len(positions), fps_in, source_start, count)
        span = positions[source_start:source_start + n_in]
        if fps_in != self.fps:
            span = resample_points(span, fps_in, self.fps)
        if len(span) < count:  # not expected: _span_count allows for the rounding
            raise t.error(f"{what} gives only {plural(len(span), 'frame')} at {self.fps:g} fps, "
                          f"{count} are needed")
        return np.array(span[:count], dtype=float)

    def _bvh_points(self, t: TomlTable, offset: np.ndarray, source_start: int, count: int
                    ) -> np.ndarray:
        motion, written = self._bvh(t)
        name = t.string("source_joint") if t.has("source_joint") else t.string("joint")
        if name not in motion.skeleton.names:
            raise t.error(f"bvh {written!r} has no joint {name!r}; it has: "
                          f"{names_text(motion.skeleton.names)}")
        jf = motion.skeleton.names.index(name)
        span = self._motion_span(t, motion, written, source_start, count)
        rot_w, pos_w = forward_kinematics(span.skeleton.parents, span.rot_local,
                                          span.pos_local_m)
        return points_world(rot_w, pos_w, np.array([jf]), offset[None])[:, 0].copy()

    def _marker_points(self, t: TomlTable, kind: str, source_start: int, count: int
                       ) -> np.ndarray:
        path, written = self._path(t, kind)
        label = t.string("marker", t.require("marker", f"the label of the marker in the {kind}"))
        if kind == "c3d":
            up = None
            if t.has("up"):
                up = t.string("up").lower()
                if up not in ("y", "z"):
                    raise t.error(f"up must be \"y\" or \"z\", got {describe(t['up'])}")
            cache_key = ("c3d", str(path), up)
            if cache_key not in self._track_cache:
                self._track_cache[cache_key] = self._read(t, kind, written, path,
                                                          lambda: read_c3d(path, up)[0])
        else:
            fps = t.positive("source_fps") if t.has("source_fps") else None
            unit = t.positive("source_unit_m") if t.has("source_unit_m") else None
            cache_key = ("csv", str(path), fps, unit)
            if cache_key not in self._track_cache:
                self._track_cache[cache_key] = self._read(
                    t, kind, written, path, lambda: read_marker_csv(path, fps=fps, unit_m=unit))
        track = self._track_cache[cache_key]
        if label not in track.labels:
            raise t.error(f"{kind} {written!r} has no marker {label!r}; it has: "
                          f"{short_list(track.labels, 40)}")
        positions = track.positions_world_m[:, track.labels.index(label)]
        return self._track_span(t, positions, track.fps, f"{kind} {written!r} marker {label!r}",
                                source_start, count)
