"""The two serial servo-controller wire formats the serial sink speaks, as pure functions.

``maestro`` : Pololu Maestro, compact protocol, Set Target (Pololu Maestro Servo Controller
    User's Guide, section 5.e "Serial Servo Commands"): per servo the four bytes
    ``0x84, channel, target & 0x7F, (target >> 7) & 0x7F`` with ``target`` the pulse width in
    quarter-microseconds (14 bits; 1500 us -> ``84 00 70 2E``). One command per servo, all of a
    frame's commands in one write. The compact protocol works on every Maestro (the Set
    Multiple Targets command only on the Mini Maestros); a Maestro on a shared line with other
    Pololu devices would need the Pololu protocol instead, which this sink does not speak.
``ssc32`` : Lynxmotion SSC-32 / SSC-32U, ASCII (SSC-32U User Guide, "Commands"): all of a
    frame's servos in one command group, ``#<ch>P<us>#<ch>P<us>...T<ms>\\r``, pulse widths in
    whole microseconds, ``T`` the frame period in milliseconds, so that the board moves every
    servo to its new target in one frame time and they start and stop together (smooth motion
    between frames, at the cost of up to one frame of extra lag).

`PROTOCOLS` holds each protocol's channel and pulse limits, which the servo map is checked
against when it is read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ProtocolLimits", "PROTOCOLS", "MAESTRO_SET_TARGET", "maestro_command",
           "ssc32_command", "encode_command"]

#: Command byte of the Maestro compact protocol's Set Target.
MAESTRO_SET_TARGET = 0x84
#: Longest ``T`` an SSC-32 accepts, ms.
_SSC32_MAX_TIME_MS = 65535


@dataclass(frozen=True)
class ProtocolLimits:
    """What a controller accepts: channels 0..max_channel, pulses in pulse_us (inclusive)."""

    max_channel: int
    pulse_us: tuple[float, float]


#: The protocols by URL name. Maestro: 24 channels on the largest (Mini Maestro 24), targets of
#: 14 bits in quarter-us (0 means "no pulses", so the least is a quarter us). SSC-32: 32
#: channels, pulses 500-2500 us.
PROTOCOLS = {
    "maestro": ProtocolLimits(23, (0.25, 16383 / 4)),
    "ssc32": ProtocolLimits(31, (500.0, 2500.0)),
}


def maestro_command(channels: np.ndarray, pulses_us: np.ndarray) -> bytes:
    """Set Target commands, one per servo, concatenated.

    channels : (S,) int 0..23; pulses_us : (S,) float, rounded to the nearest quarter-us and
    clipped to the 14-bit range.
    """
    targets = np.clip(np.rint(np.asarray(pulses_us, dtype=float) * 4), 1, 16383).astype(int)
    out = bytearray()
    for channel, target in zip(np.asarray(channels).tolist(), targets.tolist()):
        out += bytes((MAESTRO_SET_TARGET, channel, target & 0x7F, (target >> 7) & 0x7F))
    return bytes(out)


def ssc32_command(channels: np.ndarray, pulses_us: np.ndarray, period_ms: int) -> bytes:
    """One command group for all servos, ASCII.

    channels : (S,) int 0..31; pulses_us : (S,) float, rounded to whole us and clipped to
    500..2500; period_ms : the move time ``T``, >= 1.
    """
    pulses = np.clip(np.rint(np.asarray(pulses_us, dtype=float)), 500, 2500).astype(int)
    moves = "".join(f"#{c}P{p}" for c, p in zip(np.asarray(channels).tolist(), pulses.tolist()))
    period = min(max(int(period_ms), 1), _SSC32_MAX_TIME_MS)
    return f"{moves}T{period}\r".encode("ascii")


def encode_command(protocol: str, channels: np.ndarray, pulses_us: np.ndarray,
                   period_ms: int) -> bytes:
    """The bytes of one frame's command for ``protocol`` (``period_ms`` only used by ssc32)."""
    if protocol == "maestro":
        return maestro_command(channels, pulses_us)
    if protocol == "ssc32":
        return ssc32_command(channels, pulses_us, period_ms)
    raise ValueError(f"unknown servo protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")


#: Bits on the wire per byte: a start bit, eight data bits, a stop bit (8N1).
WIRE_BITS_PER_BYTE = 10
#: The rates a serial port is commonly set to, bit/s.
STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
#: The share of the baud rate a sink may fill before it warns: a write then takes most of
#: the frame, and any jitter makes it time out.
MAX_WIRE_SHARE = 0.9


def wire_bits_per_s(command_bytes: int, fps: float) -> float:
    """Bits per second that ``command_bytes`` a frame take at ``fps`` (8N1)."""
    return WIRE_BITS_PER_BYTE * command_bytes * fps


def fitting_baud(bits_per_s: float) -> int | None:
    """The lowest standard baud rate that carries ``bits_per_s`` within `MAX_WIRE_SHARE`, or
    None if none does."""
    return next((b for b in STANDARD_BAUDS if bits_per_s <= MAX_WIRE_SHARE * b), None)

