"""The servo map of the serial sink: which joint angle drives which servo channel, and the
pure maths from a pose to pulse widths.

File format (TOML, UTF-8; ``runtime/sinks/SERVOS.md``, example
``recordings/servos/example_arm.toml``): one ``[[servo]]`` table per channel::

    [[servo]]
    channel = 0                  # required: the controller channel (maestro 0..23, ssc32 0..31)
    joint = "RightForeArm"       # required: a joint of the session's skeleton
    axis = "x"                   # required: x, y or z, an axis of the joint's local frame
    angle_deg = [-10.0, 150.0]   # required: joint angle range, degrees, low < high ...
    pulse_us = [2400.0, 600.0]   # required: ... mapped linearly onto this pulse range, us
                                 # (either order: reversed for a servo mounted the other way)
    max_speed_deg_s = 180.0      # optional: rate limit in degrees of joint angle per second
                                 # of frame time; default: none

Channels are unique. Every problem is one `solver.errors.InputError` naming the file and the
``[[servo]]`` table (its 1-based position and channel), with the line for TOML syntax errors.
Whether each joint exists is checked when the sink opens, against the session's skeleton.

Joint angle
    The *twist* of the joint's local rotation about the axis, from the swing-twist
    decomposition ``R = swing @ twist`` (twist about the axis, swing about an axis
    perpendicular to it): with the quaternion ``(w, x, y, z)`` of ``R``, ``w >= 0``, the angle
    is ``2 atan2(q_axis, w)`` in [-180, 180] degrees. It equals the rotation angle for any
    rotation about that axis alone, ignores any swing of the axis itself, and, unlike a
    rotation-vector component, does not change when the joint also bends about another axis.
Angle to pulse
    The angle is clamped to ``angle_deg`` and mapped linearly onto ``pulse_us``.
Rate limit
    ``max_speed_deg_s`` becomes a pulse rate ``max_speed_deg_s * |pulse span / angle span|``
    (us/s; the map is linear). Each frame's pulse moves at most that rate times the frame-time
    step (from the frames' capture timestamps) from the last pulse sent. The first frame, with
    no pulse sent before, goes straight to its target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.sinks.servo_protocols import PROTOCOLS
from runtime.types.toml_table import TomlTable, decode_toml, describe, read_toml_text
from solver.errors import InputError
from solver.rotations import quat_from_matrix

__all__ = ["Servo", "ServoMap", "load_servo_map", "parse_servo_map", "resolve_joints",
           "twist_angle_rad", "pulse_from_angle", "rate_limited", "AXES"]

#: The joint-local axes a servo can follow.
AXES = ("x", "y", "z")
_TOP_KEYS = ("servo",)
_SERVO_KEYS = ("channel", "joint", "axis", "angle_deg", "pulse_us", "max_speed_deg_s")


@dataclass(frozen=True)
class Servo:
    """One ``[[servo]]`` table.

    channel : controller channel; joint : joint name; axis : ``"x"``, ``"y"`` or ``"z"``
    angle_deg : (low, high), low < high; pulse_us : (at low, at high)
    max_speed_deg_s : rate limit, ``inf`` for none
    """

    channel: int
    joint: str
    axis: str
    angle_deg: tuple[float, float]
    pulse_us: tuple[float, float]
    max_speed_deg_s: float = float("inf")

    @property
    def max_speed_us_s(self) -> float:
        """The rate limit on the pulse, us per second."""
        span = abs(self.pulse_us[1] - self.pulse_us[0]) / (self.angle_deg[1] - self.angle_deg[0])
        return self.max_speed_deg_s * span


@dataclass(frozen=True, eq=False)
class ServoMap:
    """The servos of a map file, in file order, for one protocol; ``source`` names the file."""

    servos: tuple[Servo, ...]
    protocol: str
    source: str

    @property
    def channels(self) -> np.ndarray:
        return np.array([s.channel for s in self.servos], dtype=np.int64)


def load_servo_map(path, protocol: str) -> ServoMap:
    """Read and validate a servo map file for ``protocol`` (module docstring); `InputError`
    naming the file for a missing, unreadable or invalid file."""
    return parse_servo_map(read_toml_text(path, "servo map file"), protocol, str(path))


def parse_servo_map(text: str, protocol: str, source: str = "<servo map>") -> ServoMap:
    """Validate the text of a servo map for ``protocol`` (``maestro`` or ``ssc32``)."""
    limits = PROTOCOLS[protocol]
    doc = decode_toml(text, source)
    top = TomlTable(source, "", doc, _TOP_KEYS)
    tables = top.require("servo", 'one [[servo]] table per channel, e.g. [[servo]] with '
                                  'channel = 0, joint = "RightForeArm", axis = "x", '
                                  'angle_deg = [0, 90], pulse_us = [1000, 2000]')
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise top.error(f"servo must be written as [[servo]] tables, got {describe(tables)}")
    if not tables:
        raise top.error("no servos: give at least one [[servo]] table")
    servos: list[Servo] = []
    seen: dict[int, int] = {}
    for k, values in enumerate(tables, 1):
        channel_text = values.get("channel")
        label = f"[[servo]] #{k}" + (f" (channel {channel_text})"
                                      if type(channel_text) is int else "")
        t = TomlTable(source, label, values, _SERVO_KEYS)
        channel = t.index("channel", t.require("channel", "the controller channel"), 0,
                          limits.max_channel, f" (the {protocol} channels)")
        if channel in seen:
            raise t.error(f"channel {channel} is already used by [[servo]] #{seen[channel]}")
        seen[channel] = k
        joint = t.string("joint", t.require("joint", "the name of the joint it follows"))
        axis = t.string("axis", t.require("axis", "x, y or z, the joint's local axis"))
        if axis not in AXES:
            raise t.error(f"axis must be one of x, y, z, got {describe(axis)}")
        angle = t.vector("angle_deg", 2, t.require("angle_deg", "[low, high] in degrees"))
        if not angle[0] < angle[1]:
            raise t.error(f"angle_deg must be [low, high] with low < high, got "
                          f"{describe(values['angle_deg'])}")
        if np.any(np.abs(angle) > 180.0):
            raise t.error(f"angle_deg must lie within [-180, 180] (the twist angle's range), "
                          f"got {describe(values['angle_deg'])}")
        pulse = t.vector("pulse_us", 2, t.require("pulse_us", "[at low, at high] in us"))
        low, high = limits.pulse_us
        if np.any(pulse < low) or np.any(pulse > high) or pulse[0] == pulse[1]:
            raise t.error(f"pulse_us must be two different pulse widths within "
                          f"{low:g}..{high:g} us (the {protocol} range), got "
                          f"{describe(values['pulse_us'])}")
        speed = t.positive("max_speed_deg_s") if t.has("max_speed_deg_s") else float("inf")
        servos.append(Servo(channel, joint, axis, (float(angle[0]), float(angle[1])),
                            (float(pulse[0]), float(pulse[1])), speed))
    return ServoMap(tuple(servos), protocol, source)


def resolve_joints(servo_map: ServoMap, joint_names: tuple[str, ...]) -> np.ndarray:
    """(S,) joint index of each servo in a skeleton's ``joint_names``; `InputError` naming the
    file and the servo for a joint the skeleton does not have."""
    index = {name: j for j, name in enumerate(joint_names)}
    out = []
    for k, servo in enumerate(servo_map.servos, 1):
        if servo.joint not in index:
            raise InputError(servo_map.source, f"[[servo]] #{k} (channel {servo.channel}): "
                                               f"unknown joint {servo.joint!r}; this skeleton "
                                               f"has: {', '.join(joint_names)}")
        out.append(index[servo.joint])
    return np.array(out, dtype=np.int64)


def twist_angle_rad(rot: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Swing-twist twist angle of rotations about one of their local axes (module docstring).

    rot : (..., 3, 3); axis : (...) int, 0/1/2 for x/y/z. Returns (...) radians in [-pi, pi].
    """
    q = quat_from_matrix(rot)                                     # (w, x, y, z), w >= 0
    axis = np.broadcast_to(np.asarray(axis, dtype=np.int64), q.shape[:-1])
    component = np.take_along_axis(q, (axis + 1)[..., None], axis=-1)[..., 0]
    return 2.0 * np.arctan2(component, q[..., 0])


def pulse_from_angle(angle_deg: np.ndarray, angle_range_deg: np.ndarray,
                     pulse_range_us: np.ndarray) -> np.ndarray:
    """Clamp angles to their range and map linearly onto the pulse range.

    angle_deg : (S,); angle_range_deg, pulse_range_us : (S, 2) -> (S,) us.
    """
    angle_range_deg = np.asarray(angle_range_deg, dtype=float)
    pulse_range_us = np.asarray(pulse_range_us, dtype=float)
    low, high = angle_range_deg[:, 0], angle_range_deg[:, 1]
    fraction = np.clip((np.asarray(angle_deg, dtype=float) - low) / (high - low), 0.0, 1.0)
    return pulse_range_us[:, 0] + fraction * (pulse_range_us[:, 1] - pulse_range_us[:, 0])


def rate_limited(target_us: np.ndarray, previous_us: np.ndarray | None,
                 max_speed_us_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Move from ``previous_us`` toward ``target_us`` by at most ``max_speed_us_s * dt_s``.

    target_us, max_speed_us_s : (S,); previous_us : (S,) or None (no pulse sent yet: the
    target); dt_s : seconds since ``previous_us`` was sent, negative taken as 0. An infinite
    speed is no limit.
    """
    target_us = np.asarray(target_us, dtype=float)
    if previous_us is None:
        return target_us.copy()
    speed = np.asarray(max_speed_us_s, dtype=float)
    unlimited = np.isinf(speed)
    step = np.where(unlimited, np.inf, np.where(unlimited, 0.0, speed) * max(float(dt_s), 0.0))
    return previous_us + np.clip(target_us - previous_us, -step, step)
