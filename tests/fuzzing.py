"""Seeded mutation fuzzing of every file reader (issue 20): a valid seed file per reader,
mutated, and the reader's outcome classed.

Each case writes a mutated copy of its reader's seed and calls the reader as the command line
does. The outcome is one of:
* ``ok``: the reader returned;
* ``clean``: an `solver.errors.InputError` of one line, at most `MAX_MESSAGE_CHARS` long;
* ``long``: an InputError over that or of several lines;
* ``crash``: any other exception (a traceback for the user).

`run_cases` runs a budget of cases; `tests/test_fuzz.py` keeps a small one in the suite and a
long run under ``PANTOMAP_FUZZ_CASES``.
"""

from __future__ import annotations

import io
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from solver.errors import InputError

REPO = Path(__file__).resolve().parents[1]
MAX_MESSAGE_CHARS = 300

#: Tokens a number in a text file is replaced with.
ODD_NUMBERS = ("nan", "inf", "-inf", "1e308", "-1e308", "1e400", "0", "-1", "1e-320",
               "9" * 400, "0x1F", "1_000", "", "--1", "1e35")
_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


@dataclass(frozen=True)
class Outcome:
    reader: str
    case: int
    mutation: str
    kind: str                    # ok, clean, long, crash
    detail: str = ""


def mutate_text(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One seeded mutation of a text file's bytes, and its name."""
    choice = int(rng.integers(9))
    if choice == 0:
        out = bytearray(data)
        for _ in range(int(rng.integers(1, 6))):
            out[int(rng.integers(len(out)))] = int(rng.integers(256))
        return bytes(out), "byte flips"
    if choice == 1:
        return data[:int(rng.integers(len(data)))], "truncated"
    if choice == 2:
        numbers = list(_NUMBER.finditer(data))
        if numbers:
            m = numbers[int(rng.integers(len(numbers)))]
            token = ODD_NUMBERS[int(rng.integers(len(ODD_NUMBERS)))].encode()
            return data[:m.start()] + token + data[m.end():], f"number -> {token[:20]!r}"
    lines = data.split(b"\n")
    if choice == 3 and len(lines) > 1:
        del lines[int(rng.integers(len(lines)))]
        return b"\n".join(lines), "line deleted"
    if choice == 4:
        i = int(rng.integers(len(lines)))
        lines.insert(i, lines[i])
        return b"\n".join(lines), "line repeated"
    if choice == 5:
        i = int(rng.integers(len(lines) + 1))
        lines.insert(i, bytes(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8)))
        return b"\n".join(lines), "garbage line"
    if choice == 6:
        return b"", "empty"
    if choice == 7:
        words = list(re.finditer(rb"[A-Za-z_]+", data))
        if words:
            m = words[int(rng.integers(len(words)))]
            return data[:m.start()] + b"x" * 5000 + data[m.end():], "5000-char token"
    if choice == 8:
        quoted = list(re.finditer(rb'"[^"\n]*"', data))
        if quoted:
            m = quoted[int(rng.integers(len(quoted)))]
            swap = [b"12", b"[1, 2]", b"true", b"{a = 1}", b'"' + b"y" * 3000 + b'"']
            return (data[:m.start()] + swap[int(rng.integers(len(swap)))] + data[m.end():],
                    "value of another type")
    return mutate_bytes(data, rng)


def mutate_bytes(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One seeded mutation of a binary file's bytes, and its name."""
    out = bytearray(data)
    choice = int(rng.integers(5))
    if choice == 0 or not out:
        for _ in range(int(rng.integers(1, 9))):
            if out:
                out[int(rng.integers(len(out)))] = int(rng.integers(256))
        return bytes(out), "byte flips"
    if choice == 1:
        return bytes(out[:int(rng.integers(len(out)))]), "truncated"
    if choice == 2:
        start = int(rng.integers(len(out)))
        out[start:start + int(rng.integers(1, 64))] = bytes(64)[:len(out[start:start + 64])]
        return bytes(out), "zeroed run"
    if choice == 3 and len(out) >= 8:
        at = int(rng.integers(0, len(out) - 4)) & ~3
        value = [np.float32(np.nan), np.float32(np.inf), np.float32(3.4e38),
                 np.int32(2 ** 31 - 1), np.int32(-1)][int(rng.integers(5))]
        out[at:at + 4] = np.array(value).tobytes()
        return bytes(out), f"word -> {value!r}"
    return b"", "empty"


def mutate_npz(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One seeded mutation of an ``.npz``: half the time its bytes, else one of its arrays
    (made NaN, negative, huge, complex, a string, empty, or of another shape)."""
    if rng.random() < 0.4:
        return mutate_bytes(data, rng)
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    name = sorted(arrays)[int(rng.integers(len(arrays)))]
    a = arrays[name]
    choice = int(rng.integers(8))
    how = ["nan", "negative", "huge", "complex", "string", "empty", "reshaped", "int"][choice]
    if choice == 0 and a.dtype.kind == "f" and a.size:
        a = a.copy()
        a.flat[int(rng.integers(a.size))] = np.nan
    elif choice == 1 and a.dtype.kind in "fi":
        a = -np.abs(a) - 1
    elif choice == 2 and a.dtype.kind in "fi":
        a = np.full(a.shape, 1e300 if a.dtype.kind == "f" else 2 ** 62, dtype=a.dtype)
    elif choice == 3 and a.dtype.kind in "fi":
        a = a.astype(complex) + 1j
    elif choice == 4:
        a = np.array("x" * 1000)
    elif choice == 5:
        a = a[:0] if a.ndim else np.zeros(0)
    elif choice == 6:
        a = a.reshape(-1)[:max(a.size - 1, 0)] if a.size else np.zeros((2, 2))
    elif a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(np.abs(a) < 2 ** 62):
        a = np.round(a).astype(np.int64)
    arrays[name] = a
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue(), f"{name}: {how}"


def classify(call: Callable[[], object]) -> tuple[str, str]:
    """(kind, detail) of one reader call (module docstring)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            call()
    except InputError as exc:
        message = str(exc)
        if len(message) > MAX_MESSAGE_CHARS or "\n" in message:
            return "long", f"{len(message)} chars: {message[:200]!r}"
        return "clean", message
    except RecursionError:
        return "crash", "RecursionError"
    except Exception as exc:                                  # noqa: BLE001 - the point
        return "crash", f"{type(exc).__name__}: {str(exc)[:200]}"
    return "ok", ""


@dataclass(frozen=True)
class Reader:
    """name, the seed file's bytes and suffix, the mutation, and ``read(path)``."""

    name: str
    seed: bytes
    suffix: str
    mutate: Callable[[bytes, np.random.Generator], tuple[bytes, str]]
    read: Callable[[Path], object]


def readers(work: Path) -> list[Reader]:
    """Every file reader of the command line, each with a valid seed (written under
    ``work``)."""
    from capture.calibration_file import read_calibration, write_calibration
    from capture.synthetic_rig import RigSettings, rig_cameras
    from runtime.offline.constraint_file import load_constraints
    from runtime.formats.bvh import load_bvh_motion, read_bvh, write_bvh
    from runtime.formats.c3d import read_c3d, write_c3d
    from runtime.formats.track import read_track
    from runtime.types.marker_set import load_marker_set
    from runtime.types.markers import MarkerTrack
    from runtime.sinks.servo_map import load_servo_map
    from runtime.skeleton_file import load_skeleton
    from solver.model_file import load_model

    take = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
    motion, bvh, _ = load_bvh_motion(take)
    skeleton = motion.skeleton
    short = work / "seed.bvh"
    write_bvh(short, replace(bvh, frames=bvh.frames[:8]))
    markers = REPO / "recordings" / "markersets" / "cmu41.toml"
    marker_set = load_marker_set(markers, skeleton)
    rng = np.random.default_rng(0)
    track = MarkerTrack(marker_set.names, rng.normal(0, 1, (6, len(marker_set.names), 3)),
                        30.0, "seed")
    c3d = work / "seed.c3d"
    write_c3d(c3d, track)
    calibration = work / "seed_calibration.toml"
    write_calibration(calibration, rig_cameras(RigSettings(), np.zeros(3), [0.0, 0.0, 1.0]))
    constraints = (REPO / "tests" / "data" / "constraints" / "walk_keys.toml").read_bytes(
    ).replace(b'"../../../recordings/takes/cmu_05_01.bvh"', f'"{take}"'.encode())
    return [
        Reader("bvh", short.read_bytes(), ".bvh", mutate_text, load_bvh_motion),
        Reader("bvh-skeleton", short.read_bytes(), ".bvh", mutate_text, load_skeleton),
        Reader("bvh-syntax", short.read_bytes(), ".bvh", mutate_text, read_bvh),
        Reader("marker-set", markers.read_bytes(), ".toml", mutate_text,
               lambda p: load_marker_set(p, skeleton)),
        Reader("servo-map", (REPO / "recordings" / "servos" / "example_arm.toml").read_bytes(),
               ".toml", mutate_text, lambda p: load_servo_map(p, "ssc32")),
        Reader("calibration", calibration.read_bytes(), ".toml", mutate_text, read_calibration),
        Reader("constraints", constraints, ".toml", mutate_text,
               lambda p: load_constraints(p, skeleton)),
        Reader("c3d", c3d.read_bytes(), ".c3d", mutate_bytes, read_c3d),
        Reader("track", (REPO / "recordings" / "takes" / "cmu_05_01_six.npz").read_bytes(),
               ".npz", mutate_npz, read_track),
        Reader("model", (REPO / "runtime" / "data" / "default_model.npz").read_bytes(), ".npz",
               mutate_npz, load_model),
    ] + _shared_readers(work)


def _shared_readers(work: Path) -> list[Reader]:
    """The ASF, AMC and face CSV readers, seeded from ``../shared`` where it is (the project
    bundles none of them)."""
    from runtime.formats.asf_amc import load_asf_amc_motion, read_asf

    folder = REPO.parent / "shared" / "mocap" / "body" / "cmu31" / "walk"
    asf, amc = folder / "cmu_05.asf", folder / "cmu_05_01.amc"
    if not (asf.is_file() and amc.is_file()):
        return []
    lines = amc.read_bytes().split(b"\n")
    first = next(i for i, line in enumerate(lines) if line.strip() == b"1")
    short_amc = b"\n".join(lines[:first + 30 * 8])        # the header and a few frames
    seed_asf = work / "seed.asf"
    seed_asf.write_bytes(asf.read_bytes())
    out = [Reader("asf", asf.read_bytes(), ".asf", mutate_text, read_asf),
           Reader("amc", short_amc, ".amc", mutate_text,
                  lambda p: load_asf_amc_motion(p, seed_asf))]
    face = REPO.parent / "shared" / "mocap" / "face"
    if (face / "animface_nose.csv").is_file():
        from runtime.display.face_clip import read_point_motion
        from runtime.formats.marker_csv import read_marker_csv

        def head(path, rows):
            return b"\n".join(path.read_bytes().split(b"\n")[:rows]) + b"\n"

        animface = head(face / "animface_nose.csv", 12)
        blender = head(face / "blenderface_Subject_01.csv", 12)
        out += [Reader("animface-csv", animface, ".csv", mutate_text, read_marker_csv),
                Reader("blenderface-csv", blender, ".csv", mutate_text,
                       lambda p: read_marker_csv(p, fps=30.0, unit_m=0.01)),
                Reader("point-motion", animface, ".csv", mutate_text, read_point_motion)]
    return out


def run_cases(work: Path, cases: int, seed: int = 0,
              progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """``cases`` seeded cases spread over the readers, in ``work``; their outcomes."""
    all_readers = readers(work)
    out = []
    for case in range(cases):
        reader = all_readers[case % len(all_readers)]
        rng = np.random.default_rng([seed, case])
        data, mutation = reader.mutate(reader.seed, rng)
        path = work / f"case{reader.suffix}"
        path.write_bytes(data)
        kind, detail = classify(lambda: reader.read(path))
        outcome = Outcome(reader.name, case, mutation, kind, detail)
        out.append(outcome)
        if progress is not None:
            progress(outcome)
    return out
