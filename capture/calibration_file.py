"""The camera calibration file: Anipose / FreeMoCap's ``calibration.toml`` layout, read and
written, so a calibration made with either can be used here and ours there::

    # pantomap camera calibration ... (comments)
    [cam_0]
    name = "cam0"
    size = [ 640, 480,]                       # width, height: pixels
    matrix = [ [ 600.0, 0.0, 320.0,], [ 0.0, 600.0, 240.0,], [ 0.0, 0.0, 1.0,],]
    distortions = [ -0.1, 0.01, 0.0, 0.0, 0.0,]   # OpenCV: k1 k2 p1 p2 [k3 ...]
    rotation = [ 0.0, 0.0, 0.0,]              # Rodrigues vector, world -> camera, radians
    translation = [ 0.0, 0.0, 0.0,]           # world -> camera, in [metadata] units

    [metadata]
    units = "m"

One ``[cam_N]`` table per camera, in the file's order; ``x_cam = R(rotation) @ x_world +
translation`` (`capture.camera_model`). An optional ``fisheye = false`` in a camera table is
accepted (aniposelib writes it); ``fisheye = true`` is refused (pantomap's cameras use OpenCV's
pinhole model).

Units: Anipose writes the translation in the units of its board's square size -- millimetres
as often as not, and the file does not say. pantomap writes metres and says so
(``[metadata] units = "m"``). When reading, the units come from ``[metadata] units`` ("m",
"cm" or "mm") or from the caller (``units=``); a file that does not state them read without
``units`` is an `InputError` that says how to state them (a guess from
the magnitude would silently scale a small rig by 1000), and a file stating units other than
the caller's is one too. Translations are converted to metres once, here. The other
``[metadata]`` keys are kept as they are (Anipose writes ``adjusted`` and ``error``).

Every problem is one `InputError` naming the file, the table and the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from capture.camera_model import CameraCalibration
from runtime.types.toml_table import (TomlTable, decode_toml, describe, read_toml_text, toml_key,
                                toml_value)
from solver.errors import InputError
from solver.limits import MAX_CAMERA_DISTANCE_M, beyond
from solver.files import atomic_write_text

__all__ = ["CalibrationFile", "read_calibration", "read_camera_pair", "parse_calibration",
           "write_calibration",
           "calibration_text",
           "UNITS_M", "FORMAT_VERSION"]

#: The largest image side a calibration may give, pixels (a 100-megapixel sensor's is 12k).
MAX_IMAGE_PX = 100_000
#: The largest distortion coefficient a calibration may give (OpenCV's rational model's run
#: to a few hundred on wide lenses).
MAX_DISTORTION = 1e6
#: Metres per unit of the translations, by ``[metadata] units``.
UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: pantomap's version of the layout, written as ``[metadata] pantomap_format``.
FORMAT_VERSION = 1
_CAMERA_KEYS = ("name", "size", "matrix", "distortions", "rotation", "translation", "fisheye")
_DISTORTION_COUNTS = (4, 5, 8, 12, 14)
_HEADER = """\
# pantomap camera calibration, in the Anipose / FreeMoCap calibration.toml layout.
# World: right-handed, Y up, metres. Per camera: size = [width, height] pixels;
# matrix = intrinsics K, pixels; distortions = OpenCV coefficients (k1, k2, p1, p2, k3);
# rotation = Rodrigues vector (radians) and translation (metres, see [metadata] units)
# of the world -> camera transform: x_cam = R(rotation) @ x_world + translation.
"""


@dataclass(frozen=True, eq=False)
class CalibrationFile:
    """The cameras of a calibration file (translations in metres) and its ``[metadata]``
    (as read, ``units`` included)."""

    cameras: tuple[CameraCalibration, ...]
    metadata: dict = field(default_factory=dict)
    source: str = "<calibration>"

    def camera(self, name: str) -> CameraCalibration:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise InputError(self.source, f"no camera named {name!r}; the file has "
                                      f"{', '.join(c.name for c in self.cameras)}")


# --- writing --------------------------------------------------------------------------------

def calibration_text(cameras: Sequence[CameraCalibration], metadata: dict | None = None
                     ) -> str:
    """The file's text: the cameras as ``[cam_0]``, ``[cam_1]``, ... and ``[metadata]``
    with ``units = "m"`` and ``pantomap_format`` first, then ``metadata``'s items (str, int,
    float, bool or lists of them). ValueError for no cameras, duplicate names or a
    ``units`` other than "m"."""
    if not cameras:
        raise ValueError("a calibration needs at least one camera")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"camera names must be unique, got {names}")
    extra = dict(metadata or {})
    if extra.pop("units", "m") != "m":
        raise ValueError("pantomap writes translations in metres: units must be 'm'")
    extra.pop("pantomap_format", None)
    lines = [_HEADER]
    for i, cam in enumerate(cameras):
        lines += [f"[cam_{i}]", f"name = {toml_value(cam.name)}",
                  f"size = {toml_value(list(cam.size))}", f"matrix = {toml_value(cam.matrix)}",
                  f"distortions = {toml_value(cam.distortions)}",
                  f"rotation = {toml_value(cam.rotation)}",
                  f"translation = {toml_value(cam.translation)}", ""]
    lines += ["[metadata]", 'units = "m"', f"pantomap_format = {FORMAT_VERSION}"]
    lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


def write_calibration(path, cameras: Sequence[CameraCalibration],
                      metadata: dict | None = None) -> None:
    """Write the file atomically (see `calibration_text`)."""
    atomic_write_text(path, calibration_text(cameras, metadata))


# --- reading --------------------------------------------------------------------------------

def read_calibration(path, units: str | None = None) -> CalibrationFile:
    """The cameras of a calibration file, translations in metres (see the module docstring
    for ``units``)."""
    source = str(path)
    return parse_calibration(decode_toml(read_toml_text(path, "calibration file"), source),
                             source, units)


def read_camera_pair(path, size: tuple[int, int]) -> tuple[CameraCalibration, CameraCalibration]:
    """The two cameras of a calibration file for a camera pair whose images are ``size``
    (width, height): a source's ``?calibration=FILE``. `InputError` naming the file for
    another number of cameras or another image size."""
    cameras = tuple(read_calibration(path).cameras)
    if len(cameras) != 2:
        raise InputError(path, f"a camera pair needs a calibration of two cameras, this one "
                               f"has {len(cameras)}")
    for cam in cameras:
        if tuple(cam.size) != tuple(size):
            raise InputError(path, f"camera {cam.name} is {cam.size[0]}x{cam.size[1]}, the "
                                   f"source's images are {size[0]}x{size[1]}")
    return cameras


def parse_calibration(doc: dict, source: str, units: str | None = None) -> CalibrationFile:
    metadata = doc.get("metadata", {})
    if not isinstance(metadata, dict):
        raise InputError(source, f"metadata must be a table, got {describe(metadata)}")
    scale = _units_scale(metadata, source, units)
    cameras = []
    for key, table in doc.items():
        if key == "metadata":
            continue
        if not isinstance(table, dict):
            raise InputError(source, f"{key}: expected a camera table like [cam_0], got "
                                     f"{describe(table)} at the top level")
        cameras.append(_camera(TomlTable(source, f"[{key}]", table, _CAMERA_KEYS), scale))
    if not cameras:
        raise InputError(source, "no cameras: expected tables [cam_0], [cam_1], ...")
    names = [c.name for c in cameras]
    for name in names:
        if names.count(name) > 1:
            raise InputError(source, f"two cameras are named {name!r}")
    return CalibrationFile(tuple(cameras), dict(metadata), source)


def _units_scale(metadata: dict, source: str, units: str | None) -> float:
    stated = metadata.get("units")
    if units is not None and (not isinstance(units, str) or units not in UNITS_M):
        raise InputError("units", f"must be one of {', '.join(UNITS_M)}, got {units!r}")
    if stated is not None and (not isinstance(stated, str) or stated not in UNITS_M):
        raise InputError(source, f"[metadata]: units must be one of {', '.join(UNITS_M)}, "
                                 f"got {describe(stated)}")
    if stated is not None and units is not None and stated != units:
        raise InputError(source, f"[metadata]: the file says units = {stated!r}, but "
                                 f"{units!r} was given")
    chosen = stated if stated is not None else units
    if chosen is None:
        raise InputError(source, "[metadata]: the file does not state the units of its "
                                 "translations (Anipose uses its board's square size's, often "
                                 "mm): add a line units = \"mm\" to its [metadata] table (or "
                                 f"the unit it uses: {', '.join(UNITS_M)})")
    return UNITS_M[chosen]


def _camera(t: TomlTable, scale: float) -> CameraCalibration:
    for key in ("name", "size", "matrix", "distortions", "rotation", "translation"):
        t.require(key)
    if t.has("fisheye") and t.boolean("fisheye"):
        raise t.error("fisheye = true: fisheye cameras are not supported (pantomap uses "
                      "OpenCV's pinhole model with distortion)")
    name = t.string("name")
    width, height = t.vector("size", 2)
    if not (width == int(width) > 0 and height == int(height) > 0):
        raise t.error(f"size must be two positive whole numbers [width, height], got "
                      f"{describe(t['size'])}")
    matrix = t.rows("matrix", 3, 3)
    if not (matrix[0, 0] > 0 and matrix[1, 1] > 0):
        raise t.error("matrix: the focal lengths (fx = matrix[0][0], fy = matrix[1][1]) must "
                      "be positive")
    if not np.allclose(matrix[2], [0, 0, 1]) or matrix[1, 0] != 0:
        raise t.error(f"matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got "
                      f"{matrix.tolist()}")
    distortions = t.values["distortions"]
    if not isinstance(distortions, list) or len(distortions) not in _DISTORTION_COUNTS:
        raise t.error(f"distortions must be a list of 4, 5, 8, 12 or 14 numbers, got "
                      f"{describe(distortions)}")
    distortions = t.vector("distortions", len(distortions))
    if not (width <= MAX_IMAGE_PX and height <= MAX_IMAGE_PX):
        raise t.error(f"size {int(width)}x{int(height)} is larger than any camera's "
                      f"({MAX_IMAGE_PX} px a side)")
    if beyond(matrix, 100 * MAX_IMAGE_PX) or beyond(distortions, MAX_DISTORTION):
        raise t.error(f"matrix or distortions beyond any camera's (focal length and centre "
                      f"within {100 * MAX_IMAGE_PX} px, distortions within {MAX_DISTORTION:g})")
    rotation, translation = t.vector("rotation", 3), t.vector("translation", 3) * scale
    if beyond(rotation, 100.0):
        raise t.error("rotation is a Rodrigues vector in radians: its angle is its length, "
                      f"got a component of {np.abs(rotation).max():.3g}")
    if beyond(translation, MAX_CAMERA_DISTANCE_M):
        raise t.error(f"translation puts the camera {np.abs(translation).max():.3g} m from "
                      f"the world's origin (at most {MAX_CAMERA_DISTANCE_M:g}; check "
                      "[metadata] units)")
    return CameraCalibration(name, (int(width), int(height)), matrix, distortions, rotation,
                             translation)
