"""runtime.sinks.servo_map, servo_protocols and serial_sink: the angle, the pulse maths, the
bytes of both protocols read back from a real pty, bad map files, and unplugging the device."""

from __future__ import annotations

import os
import re
import select
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import REPO_ROOT
from runtime.sinks.serial_sink import SerialServoSink
from runtime.sinks.servo_map import (load_servo_map, parse_servo_map, pulse_from_angle,
                                     rate_limited, twist_angle_rad)
from runtime.sinks.servo_protocols import maestro_command, ssc32_command
from solver.errors import InputError
from solver.rotations import matrix_about_axis, matrix_from_rotvec

from sink_frames import frame_at, session, take

EXAMPLE = REPO_ROOT / "recordings" / "servos" / "example_arm.toml"
RNG = np.random.default_rng(3)

#: A map whose first servo's rate limit binds on the take (the right elbow moves > 20 deg/s).
MAP = """
[[servo]]
channel = 5
joint = "RightForeArm"
axis = "y"
angle_deg = [0.0, 60.0]
pulse_us = [1000.0, 2000.0]
max_speed_deg_s = 20.0

[[servo]]
channel = 1
joint = "RightArm"
axis = "z"
angle_deg = [-60.0, 90.0]
pulse_us = [2400.0, 600.0]

[[servo]]
channel = 0
joint = "Head"
axis = "x"
angle_deg = [-45.0, 45.0]
pulse_us = [1100.0, 1900.0]
max_speed_deg_s = 90.0
"""


# --- the pure maths ------------------------------------------------------------------------

def test_twist_angle_by_hand():
    np.testing.assert_allclose(
        np.degrees(twist_angle_rad(matrix_about_axis("Z", np.radians(30.0)), 2)), 30.0)
    np.testing.assert_allclose(
        np.degrees(twist_angle_rad(matrix_about_axis("X", np.radians(-170.0)), 0)), -170.0)
    # A rotation about X has no twist about Z.
    assert twist_angle_rad(matrix_about_axis("X", 1.0), 2) == pytest.approx(0.0, abs=1e-12)


def test_twist_ignores_swing():
    """R = swing @ twist(axis, theta), swing about any axis perpendicular to the axis: the
    twist angle is theta, whatever the swing."""
    for axis in range(3):
        theta = RNG.uniform(-np.pi + 0.01, np.pi - 0.01, size=100)
        twist = matrix_about_axis("XYZ"[axis], theta)
        perpendicular = RNG.normal(size=(100, 3))
        perpendicular[:, axis] = 0.0
        swing = matrix_from_rotvec(perpendicular * 0.8)
        np.testing.assert_allclose(twist_angle_rad(swing @ twist, axis), theta, atol=1e-9)


def test_pulse_and_rate_limit_by_hand():
    ranges, pulses = np.array([[0.0, 90.0], [0.0, 90.0]]), np.array([[1000.0, 2000.0],
                                                                     [2000.0, 1000.0]])
    np.testing.assert_allclose(pulse_from_angle([45.0, 45.0], ranges, pulses), [1500, 1500])
    np.testing.assert_allclose(pulse_from_angle([-10.0, 100.0], ranges, pulses), [1000, 1000])
    np.testing.assert_allclose(pulse_from_angle([90.0, 9.0], ranges, pulses), [2000, 1900])
    limited = rate_limited(np.array([2000.0, 1000.0]), np.array([1500.0, 1500.0]),
                           np.array([100.0, np.inf]), 0.5)
    np.testing.assert_allclose(limited, [1550.0, 1000.0])
    np.testing.assert_allclose(rate_limited(np.array([2000.0]), None, np.array([1.0]), 1.0),
                               [2000.0])
    np.testing.assert_allclose(rate_limited(np.array([2000.0]), np.array([1500.0]),
                                            np.array([np.inf]), 0.0), [2000.0])


def test_command_bytes_by_hand():
    # The Maestro guide's example: servo 0 to 1500 us is 0x84 0x00 0x70 0x2E.
    np.testing.assert_array_equal(list(maestro_command([0], [1500.0])), [0x84, 0x00, 0x70, 0x2E])
    assert maestro_command([2, 23], [1000.25, 2000.0]) == bytes(
        [0x84, 2, 4001 & 0x7F, 4001 >> 7, 0x84, 23, 8000 & 0x7F, 8000 >> 7])
    assert ssc32_command([0, 1], [1500.4, 1599.6], 33) == b"#0P1500#1P1600T33\r"


# --- the servo map file --------------------------------------------------------------------

def test_example_map_reads_for_both_protocols():
    for protocol in ("maestro", "ssc32"):
        smap = load_servo_map(EXAMPLE, protocol)
        assert [s.channel for s in smap.servos] == [0, 1, 2, 3]
        assert smap.servos[0].joint == "RightArm" and smap.servos[3].max_speed_deg_s == np.inf
        assert smap.servos[0].max_speed_us_s == pytest.approx(240.0 * 1800.0 / 150.0)
    skeleton = take()[0].skeleton
    assert {s.joint for s in smap.servos} <= set(skeleton.names)


ONE = 'channel = 0\njoint = "Head"\naxis = "x"\nangle_deg = [-45, 45]\npulse_us = [1000, 2000]'


@pytest.mark.parametrize("text, protocol, message", [
    (f"[[servo]]\n{ONE}\n[[servo]]\n{ONE}", "maestro",
     r" \(channel 0\): channel 0 is already used by \[\[servo\]\] #1"),
    (ONE.replace("channel = 0", "channel = 24"), "maestro",
     r" \(channel 24\): channel 24 is outside 0\.\.23 \(the maestro channels\)"),
    (ONE.replace("channel = 0", "channel = 1.5"), "ssc32", r": channel must be an integer"),
    (ONE.replace('axis = "x"', 'axis = "w"'), "maestro", r"axis must be one of x, y, z"),
    (ONE.replace("[-45, 45]", "[45, -45]"), "maestro", r"low < high"),
    (ONE.replace("[-45, 45]", "[-45, 200]"), "maestro", r"within \[-180, 180\]"),
    (ONE.replace("[1000, 2000]", "[400, 2000]"), "ssc32", r"within 500\.\.2500 us"),
    (ONE.replace("[1000, 2000]", "[1000, 1000]"), "maestro", r"two different pulse widths"),
    (ONE.replace("[1000, 2000]", "[1000]"), "maestro", r"pulse_us must be a list of 2"),
    (ONE.replace('joint = "Head"\n', ""), "maestro", r"joint is required"),
    (ONE + "\nangle = 3", "maestro", r"unknown key 'angle' in this table \(did you mean "
                                     r"'angle_deg'\?\)"),
    (ONE + "\nmax_speed_deg_s = -1", "maestro", r"max_speed_deg_s must be positive"),
    (ONE + '\nmax_speed_deg_s = "fast"', "maestro", r"max_speed_deg_s must be a number"),
])
def test_bad_servo_map_tables(text, protocol, message):
    if not text.startswith("[[servo]]"):
        text = "[[servo]]\n" + text
    with pytest.raises(InputError, match=r"^arm\.toml: \[\[servo\]\] #\d+" + ".*" + message):
        parse_servo_map(text, protocol, "arm.toml")


@pytest.mark.parametrize("text, message", [
    ("", r"servo is required"),
    ("servo = []", r"no servos"),
    (f"[servo]\n{ONE}", r"servo must be written as \[\[servo\]\] tables"),
    (f"version = 1\n[[servo]]\n{ONE}", r"unknown key 'version' at the top level"),
    (f"[[servo]]\n{ONE}\npulse_us = [1, 2]", r"line 7: invalid TOML"),
])
def test_bad_servo_map_files(text, message):
    with pytest.raises(InputError, match=r"^arm\.toml:" + ".*" + message):
        parse_servo_map(text, "maestro", "arm.toml")


def test_unknown_joint_fails_at_open_naming_the_map(tmp_path):
    path = tmp_path / "tail.toml"
    path.write_text("[[servo]]\n" + ONE.replace('"Head"', '"Tail"'))
    sink = SerialServoSink(str(tmp_path / "no-such-device"), load_servo_map(path, "maestro"))
    with pytest.raises(InputError, match=r"tail\.toml: \[\[servo\]\] #1 \(channel 0\): unknown "
                                         r"joint 'Tail'; this skeleton has: Hips, "):
        sink.open(session())


def test_missing_device_fails_at_open(tmp_path):
    sink = SerialServoSink(str(tmp_path / "ttyNONE"), load_servo_map(EXAMPLE, "maestro"))
    with pytest.raises(InputError, match=r"cannot open .*ttyNONE"):
        sink.open(session())
    sink.close()


# --- bytes on a real pty -------------------------------------------------------------------

def read_available(fd: int, expect, timeout_s: float = 2.0) -> bytes:
    """Read from a pty master until ``expect`` bytes arrived, or ``expect(data)`` is true (or
    the timeout)."""
    done = expect if callable(expect) else (lambda data: len(data) >= expect)
    data, deadline = b"", time.monotonic() + timeout_s
    while not done(data) and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            data += os.read(fd, 65536)
    return data


def expected_pulses(smap, frames):
    """The pulses the sink should command, from scipy's quaternions and np.interp."""
    skeleton = take()[0].skeleton
    out, previous, last_t = [], None, None
    for frame in frames:
        row = []
        for servo in smap.servos:
            q = Rotation.from_matrix(frame.rot_local[skeleton.index(servo.joint)]).as_quat()
            q = q if q[3] >= 0 else -q                              # (x, y, z, w), w >= 0
            angle = np.degrees(2 * np.arctan2(q["xyz".index(servo.axis)], q[3]))
            row.append(np.interp(angle, servo.angle_deg, servo.pulse_us))
        row = np.array(row)
        if previous is not None:
            step = np.array([s.max_speed_us_s for s in smap.servos]) * (
                frame.timestamp_ns - last_t) / 1e9
            row = previous + np.clip(row - previous, -step, step)
        out.append(row)
        previous, last_t = row, frame.timestamp_ns
    return np.array(out)


@pytest.fixture
def pty():
    master, slave = os.openpty()
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def decode_maestro(data: bytes) -> list[tuple[int, float]]:
    assert len(data) % 4 == 0
    out = []
    for k in range(0, len(data), 4):
        command, channel, low, high = data[k:k + 4]
        assert command == 0x84 and low < 0x80 and high < 0x80
        out.append((channel, (low | high << 7) / 4.0))
    return out


def test_maestro_bytes_follow_the_pose(tmp_path, pty):
    master, device = pty
    smap = parse_servo_map(MAP, "maestro", "map.toml")
    frames = [frame_at(k) for k in range(40)]
    sink = SerialServoSink(device, smap)
    sink.open(session())
    for frame in frames:
        sink.send(frame)
    sink.close()
    commands = decode_maestro(read_available(master, 40 * 3 * 4))
    assert len(commands) == 40 * 3 and sink.status.frames_sent == 40
    channels = np.array([c for c, _ in commands]).reshape(40, 3)
    pulses = np.array([p for _, p in commands]).reshape(40, 3)
    assert (channels == [5, 1, 0]).all()
    expected = expected_pulses(smap, frames)
    np.testing.assert_allclose(pulses, expected, atol=0.125 + 1e-9)   # quarter-us rounding
    steps = np.abs(np.diff(pulses[:, 0]))
    limit = 20.0 * 1000.0 / 60.0 / 30.0                                 # us per frame
    assert steps.max() <= limit + 0.25 and steps.max() > limit - 0.25  # the limit binds
    assert np.ptp(pulses[:, 1]) > 10                                    # the arm moves


def test_ssc32_lines_follow_the_pose(pty):
    master, device = pty
    smap = parse_servo_map(MAP, "ssc32", "map.toml")
    frames = [frame_at(k) for k in range(25)]
    sink = SerialServoSink(device, smap, baud=9600)
    sink.open(session())
    for frame in frames:
        sink.send(frame)
    sink.close()
    text = read_available(master, lambda data: data.count(b"\r") >= 25).decode("ascii")
    lines = text.split("\r")
    assert lines[-1] == "" and len(lines) == 26
    expected = expected_pulses(smap, frames)
    for line, want in zip(lines, expected):
        match = re.fullmatch(r"#5P(\d+)#1P(\d+)#0P(\d+)T33", line)
        assert match, line
        np.testing.assert_allclose([int(v) for v in match.groups()], want, atol=0.5 + 1e-9)


def test_unplug_and_replug(tmp_path, capsys):
    smap = parse_servo_map(MAP, "maestro", "map.toml")
    link = tmp_path / "servo-rig"
    master, slave = os.openpty()
    link.symlink_to(os.ttyname(slave))
    sink = SerialServoSink(str(link), smap, backoff_s=(0.05, 0.2))
    sink.open(session())
    for k in range(5):
        sink.send(frame_at(k))
    assert len(read_available(master, 5 * 12)) == 5 * 12

    os.close(master)                 # unplugged
    os.close(slave)
    for k in range(5, 10):
        sink.send(frame_at(k))       # must not raise
    status = sink.status
    assert not status.connected and status.outages == 1 and status.errors >= 1
    assert status.frames_sent == 5 and status.frames_failed == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "warning: sink" in err[0] and "write failed" in err[0]

    master, slave = os.openpty()     # plugged in again, at the same path
    link.unlink()
    link.symlink_to(os.ttyname(slave))
    try:
        k, deadline = 10, time.monotonic() + 3.0
        while not sink.status.connected and time.monotonic() < deadline:
            sink.send(frame_at(k))
            k += 1
            time.sleep(0.01)
        assert sink.status.connected and sink.status.outages == 1
        sink.send(frame_at(k))
        commands = decode_maestro(read_available(master, 2 * 12))
        assert len(commands) == 2 * 3
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "working again" in err[0]
        # The rate limit goes on from the last pulse sent before the unplug.
        before = expected_pulses(smap, [frame_at(j) for j in range(5)])[-1][0]
        dt = (frame_at(k - 1).timestamp_ns - frame_at(4).timestamp_ns) / 1e9
        assert abs(commands[0][1] - before) <= 20.0 * 1000.0 / 60.0 * dt + 0.25
    finally:
        sink.close()
        os.close(master)
        os.close(slave)


def test_a_baud_rate_the_map_overfills_is_warned_of_at_start_with_one_that_fits(capsys):
    """The example map's 4 servos on SSC-32 at 30 fps: 4 x '#NP2500' + 'T33' + CR = 32 bytes a
    frame at the widest pulses, 9.6 kbit/s against 9600 baud."""
    master, slave = os.openpty()
    try:
        example = load_servo_map(REPO_ROOT / "recordings" / "servos" / "example_arm.toml",
                                 "ssc32")
        slow = SerialServoSink(os.ttyname(slave), example, baud=9600)
        slow.open(session())
        slow.close()
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "more than 90 % of baud=9600" in err[0], err
        assert "32 bytes a frame, 9.6 kbit/s at 30 fps" in err[0]
        assert "use baud=19200" in err[0] and slow.status.warnings == 1
        fast = SerialServoSink(os.ttyname(slave), example, baud=115200)
        fast.open(session())
        fast.close()
        assert capsys.readouterr().err == "" and fast.status.warnings == 0
    finally:
        os.close(master)
        os.close(slave)


def test_wire_rate_by_hand():
    from runtime.sinks.servo_protocols import fitting_baud, wire_bits_per_s

    assert wire_bits_per_s(60, 30.0) == 18_000.0
    assert fitting_baud(18_000.0) == 38400            # 19200 * 0.9 = 17280 < 18000
    assert fitting_baud(9000.0) == 19200 and fitting_baud(8000.0) == 9600
    assert fitting_baud(1e7) is None
