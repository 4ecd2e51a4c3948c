"""``serial://DEVICE?protocol=maestro|ssc32&map=SERVOS.toml[&baud=N]``: joint angles to hobby
servos through a Pololu Maestro or a Lynxmotion SSC-32 (`runtime.sinks.servo_protocols`),
following a servo map (`runtime.sinks.servo_map`, ``runtime/sinks/SERVOS.md``).

Per frame: each servo's joint angle (the twist of the joint's local rotation about its axis),
mapped to a pulse width, rate limited against the last pulse sent, encoded and written in one
``write``. The port is opened with pyserial (`serial.serial_for_url`, so pyserial URLs such as
``rfc2217://`` work as DEVICE too) at ``baud`` (default 115200), exclusively, with a write
timeout of `WRITE_TIMEOUT_S`: a controller that stops reading cannot stall the live loop.

Unplugging
    `open` fails (`InputError`) if the device cannot be opened at the start: a wrong DEVICE is
    a typo to report, not an outage to wait out. Later, a failing write (the device unplugged,
    a timeout) never raises out of `send`: it is counted in `status`, reported with one line on
    stderr, the port is closed, and later sends try to open DEVICE again after a backoff of
    0.1 s doubling to 5 s per failed attempt (frames in between are counted as lost); when it
    opens, one line says so and the rate limit continues from the last pulses sent.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import serial

from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import ReportingSink
from runtime.sinks.servo_map import (AXES, ServoMap, pulse_from_angle, rate_limited,
                                     resolve_joints, twist_angle_rad)
from runtime.sinks.servo_protocols import (MAX_WIRE_SHARE, encode_command, fitting_baud,
                                          wire_bits_per_s)
from solver.conventions import NS_PER_S
from solver.errors import InputError

__all__ = ["SerialServoSink", "DEFAULT_BAUD", "WRITE_TIMEOUT_S", "BACKOFF_S"]

#: Baud rate unless the URL gives one.
DEFAULT_BAUD = 115200
#: Longest a write may block before it counts as failed, seconds.
WRITE_TIMEOUT_S = 0.05
#: Reconnection backoff: first wait and longest wait, seconds (doubling in between).
BACKOFF_S = (0.1, 5.0)


class SerialServoSink(ReportingSink):
    """Drives servos from the solved pose (module docstring).

    Parameters
    ----------
    device : serial device path (``/dev/ttyACM0``, ``COM3``) or pyserial URL
    servo_map : the validated map; its ``protocol`` selects the wire format
    baud : baud rate
    name : the URL, for reports
    backoff_s : (first, longest) reconnection wait, seconds
    """

    def __init__(self, device: str, servo_map: ServoMap, baud: int = DEFAULT_BAUD,
                 name: str | None = None, backoff_s: tuple[float, float] = BACKOFF_S):
        self.device = device
        self.servo_map = servo_map
        self.baud = int(baud)
        super().__init__(name or (f"serial://{device}?protocol={servo_map.protocol}"
                                  f"&map={servo_map.source}"))
        self._backoff_s = backoff_s
        self._port = None
        self._retry_at = 0.0
        self._wait_s = backoff_s[0]
        self._last_us: np.ndarray | None = None
        self._last_ns: int | None = None
        servos = servo_map.servos
        self._channels = servo_map.channels
        self._axes = np.array([AXES.index(s.axis) for s in servos], dtype=np.int64)
        self._angle_range = np.array([s.angle_deg for s in servos])
        self._pulse_range = np.array([s.pulse_us for s in servos])
        self._max_speed_us_s = np.array([s.max_speed_us_s for s in servos])

    def _connect(self):
        return serial.serial_for_url(self.device, baudrate=self.baud,
                                     write_timeout=WRITE_TIMEOUT_S, timeout=0,
                                     exclusive=True if os.name == "posix" else None)

    def open(self, session: SessionInfo) -> None:
        self._joints = resolve_joints(self.servo_map, session.skeleton.names)
        self._period_ms = max(1, round(1000.0 / session.fps))
        self._warn_if_too_slow(session.fps)
        try:
            self._port = self._connect()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise InputError(self.name, f"cannot open {self.device}: {exc}") from None

    def _warn_if_too_slow(self, fps: float) -> None:
        """One line on stderr when the longest frame's command at ``fps`` fills more than
        `MAX_WIRE_SHARE` of the baud rate (the writes would fall behind and time out), naming
        a rate that fits."""
        widest = np.full(len(self._channels), 2500.0)        # the most digits a pulse takes
        command = encode_command(self.servo_map.protocol, self._channels, widest,
                                 self._period_ms)
        need = wire_bits_per_s(len(command), fps)
        if need <= MAX_WIRE_SHARE * self.baud:
            return
        fit = fitting_baud(need)
        advice = (f"use baud={fit} (and set the controller to it)" if fit is not None
                  else "no standard baud rate carries it: drive fewer servos")
        print(f"pantomap: warning: sink {self.name}: {len(self._channels)} servos take "
              f"{len(command)} bytes a frame, {need / 1000:.1f} kbit/s at {fps:g} fps, more "
              f"than {100 * MAX_WIRE_SHARE:.0f} % of baud={self.baud}; the writes would fall "
              f"behind and time out: {advice}", file=sys.stderr)
        self.status.warnings += 1

    def pulses_us(self, frame: PoseFrame) -> np.ndarray:
        """(S,) the pulse widths this frame commands, rate limited against the last sent."""
        angles = np.degrees(twist_angle_rad(frame.rot_local[self._joints], self._axes))
        target = pulse_from_angle(angles, self._angle_range, self._pulse_range)
        dt_s = 0.0 if self._last_ns is None else (frame.timestamp_ns - self._last_ns) / NS_PER_S
        return rate_limited(target, self._last_us, self._max_speed_us_s, dt_s)

    def send(self, frame: PoseFrame) -> None:
        if self._port is None and not self._reconnect():
            self.status.frames_failed += 1
            return
        pulses = self.pulses_us(frame)
        command = encode_command(self.servo_map.protocol, self._channels, pulses,
                                 self._period_ms)
        try:
            self._port.write(command)
        except Exception as exc:  # noqa: BLE001 - pyserial's URL handlers raise assorted types
            # (SerialException, OSError, loop://'s queue.Full): none may stop the live loop.
            self._report.failed("write", exc)
            self._drop_port()
            self._wait_s = self._backoff_s[0]
            self._retry_at = time.monotonic() + self._wait_s
            return
        self._last_us, self._last_ns = pulses, frame.timestamp_ns
        self._report.sent()

    def _reconnect(self) -> bool:
        """Try to open the device again if the backoff has passed; True when it is open."""
        now = time.monotonic()
        if now < self._retry_at:
            return False
        try:
            self._port = self._connect()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._report.retry_failed(exc)
            self._wait_s = min(2.0 * self._wait_s, self._backoff_s[1])
            self._retry_at = now + self._wait_s
            return False
        return True

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        try:
            port.close()
        except (serial.SerialException, OSError):
            pass  # the device is already gone

    def close(self) -> None:
        if self._port is not None:
            self._drop_port()
