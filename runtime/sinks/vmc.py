"""``vmc://HOST:PORT``: the solved body as VMC protocol (OSC over UDP), what Unity EVMC4U,
VMC4UE, VSeeFace and other VMC "Marionette" receivers read.

Wire format, VMC protocol v2.x, Performer to Marionette (https://protocol.vmc.info/english and
its receive specification https://protocol.vmc.info/marionette-spec, also at
https://sh-akira.github.io/VirtualMotionCaptureProtocol/): one OSC bundle (time tag
"immediately") per solved frame, holding in this order

==========================  ========================================================================
``/VMC/Ext/Root/Pos``       ``s f f f f f f f``: ``"root"``, position ``p.x p.y p.z``, rotation
                            ``q.x q.y q.z q.w`` (the v2.0 form, no MR scale/offset)
``/VMC/Ext/Bone/Pos``       ``s f f f f f f f``, one per mapped bone: the HumanBodyBones name, the
                            bone's local position and local rotation (relative to its parent bone,
                            from the T-pose), in bone order (`runtime.sinks.humanoid`)
``/VMC/Ext/Blend/Apply``    no arguments (no blend shapes are sent; receivers apply nothing new)
``/VMC/Ext/OK``             ``i i i i``: loaded 1, calibration state 3 (calibrated), calibration
                            mode 0 (normal), tracking status 1 (the v2.7 form; EVMC4U hides the
                            avatar unless the calibration state is 3)
``/VMC/Ext/T``              ``f``: seconds since the first frame, from its capture timestamp
==========================  ========================================================================

All numbers are float32/int32 big-endian as OSC requires, in Unity's left-handed, Y-up metres
(`runtime.sinks.humanoid` converts once, at that boundary). The bones, the root and the handedness
are documented in ``runtime/sinks/VMC.md``.

The bundle's layout depends only on the bone names, so python-osc builds it once at `open`
(`VmcBundle`) and each frame only packs its floats into that template: ~10 us instead of
python-osc's ~0.5 ms for 26 bones; a test checks the bytes equal python-osc's own. A whole
frame (forward kinematics, bone transforms, quaternions, packing, send) takes ~0.5 ms
(``bench/output/bench_sinks.py``).

The socket sends from a bound local address: 127.0.0.1 for the default host, else the address the
kernel routes to the receiver from (never the any-address wildcard), and is connected to the
receiver: then an ICMP "port unreachable" (nothing listens there) comes back as an error on a
later send, so a receiver that is not running shows, once, as a warning. A failing send is counted
in the sink's `SinkStatus` and reported once per outage; it never raises, and sending goes on (a
receiver started later gets the frames from then on).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

import numpy as np
from pythonosc import osc_bundle_builder, osc_message_builder

from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import ReportingSink
from runtime.sinks.humanoid import humanoid_map, humanoid_pose, unity_position, unity_quat_xyzw
from solver.conventions import NS_PER_S
from solver.errors import InputError

__all__ = ["VMC_DEFAULT_HOST", "VMC_DEFAULT_PORT", "ROOT_NAME", "OK_ARGS", "VmcBundle",
           "VmcSink", "resolve_udp"]

#: Where a VMC Marionette listens unless told otherwise (the spec's "commonly 39539").
VMC_DEFAULT_HOST = "127.0.0.1"
VMC_DEFAULT_PORT = 39539
#: The root's name in ``/VMC/Ext/Root/Pos`` (the spec: always "root").
ROOT_NAME = "root"
#: ``/VMC/Ext/OK`` arguments: loaded, calibration state (3 = calibrated), calibration mode
#: (0 = normal), tracking status (1 = tracking).
OK_ARGS = (1, 3, 0, 1)

_ADDR_ROOT = "/VMC/Ext/Root/Pos"
_ADDR_BONE = "/VMC/Ext/Bone/Pos"
_ADDR_APPLY = "/VMC/Ext/Blend/Apply"
_ADDR_OK = "/VMC/Ext/OK"
_ADDR_TIME = "/VMC/Ext/T"
_BUNDLE_HEADER_BYTES = 16   # "#bundle\0" and the 8-byte time tag
_SIZE_BYTES = 4             # each element's int32 size prefix
_FLOAT32_BE = np.dtype(">f4")


def _message(address: str, args: list[tuple[object, str]]):
    builder = osc_message_builder.OscMessageBuilder(address=address)
    for value, tag in args:
        builder.add_arg(value, tag)
    return builder.build()


@dataclass(frozen=True)
class VmcBundle:
    """The bytes of one frame's bundle with its floats at zero, and where each message's floats
    sit: ``blocks[k] = (byte offset, float count)``, in the order root, bones, time."""

    template: bytes
    blocks: tuple[tuple[int, int], ...]

    @classmethod
    def for_bones(cls, bone_names) -> "VmcBundle":
        """Build the template with python-osc for these bone names (module docstring order)."""
        pose = [(0.0, "f")] * 7
        messages = ([(_message(_ADDR_ROOT, [(ROOT_NAME, "s")] + pose), 7)]
                    + [(_message(_ADDR_BONE, [(name, "s")] + pose), 7) for name in bone_names]
                    + [(_message(_ADDR_APPLY, []), 0),
                       (_message(_ADDR_OK, [(v, "i") for v in OK_ARGS]), 0),
                       (_message(_ADDR_TIME, [(0.0, "f")]), 1)])
        bundle = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
        blocks, offset = [], _BUNDLE_HEADER_BYTES
        for message, floats in messages:
            bundle.add_content(message)
            offset += _SIZE_BYTES + message.size
            if floats:   # the floats are each message's last arguments
                blocks.append((offset - 4 * floats, floats))
        return cls(bundle.build().dgram, tuple(blocks))

    def encode(self, root7: np.ndarray, bones7: np.ndarray, time_s: float) -> bytes:
        """The bundle of one frame.

        root7 : (7,) root ``p.x p.y p.z q.x q.y q.z q.w``; bones7 : (U, 7) the same per bone;
        time_s : the ``/VMC/Ext/T`` value. All in Unity's axes already.
        """
        values = np.concatenate([root7, np.ravel(bones7), [time_s]]).astype(_FLOAT32_BE)
        data = values.tobytes()
        buf = bytearray(self.template)
        start = 0
        for offset, count in self.blocks:
            buf[offset:offset + 4 * count] = data[start:start + 4 * count]
            start += 4 * count
        if start != len(data):
            raise ValueError(f"{len(data) // 4} floats for a bundle of {start // 4}")
        return bytes(buf)


def resolve_udp(host: str, port: int) -> tuple[int, tuple]:
    """``(address family, socket address)`` of a UDP destination; OSError (socket.gaierror)
    when the host does not resolve."""
    family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    return family, address


def _bound_socket(family: int, address: tuple) -> socket.socket:
    """A non-blocking UDP socket bound to the local address the kernel would send to
    ``address`` from (127.0.0.1 for 127.0.0.1), never to the wildcard address, and connected
    to ``address`` (its ICMP errors come back on the socket)."""
    with socket.socket(family, socket.SOCK_DGRAM) as probe:
        probe.connect(address)          # a UDP connect sends nothing; it picks the route
        local = probe.getsockname()
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind((local[0], 0) + tuple(local[2:]))
        sock.connect(address)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class VmcSink(ReportingSink):
    """Sends each solved frame to a VMC receiver (module docstring).

    Parameters
    ----------
    host, port : the receiver (a Marionette: EVMC4U, VMC4UE, VSeeFace's receiver...)
    name : the URL, for reports; default ``vmc://HOST:PORT``
    """

    def __init__(self, host: str = VMC_DEFAULT_HOST, port: int = VMC_DEFAULT_PORT,
                 name: str | None = None):
        self.host = host
        self.port = int(port)
        super().__init__(name or f"vmc://{host}:{port}")
        self._sock: socket.socket | None = None
        self._address: tuple | None = None
        self._first_ns: int | None = None
        self._refused = False

    @property
    def local_address(self) -> tuple | None:
        """The socket's bound ``(host, port)`` once open."""
        return None if self._sock is None else self._sock.getsockname()

    def open(self, session: SessionInfo) -> None:
        try:
            self._map = humanoid_map(session.skeleton)
        except ValueError as exc:
            raise InputError(self.name, str(exc)) from None
        self._skeleton = session.skeleton
        self._bundle = VmcBundle.for_bones(self._map.bones)
        try:
            family, self._address = resolve_udp(self.host, self.port)
            self._sock = _bound_socket(family, self._address)
        except OSError as exc:
            raise InputError(self.name, f"cannot open a UDP socket to {self.host}:{self.port} "
                                        f"({exc})") from None
        self._first_ns = None

    def encode(self, frame: PoseFrame) -> bytes:
        """The bundle for one frame (what `send` sends)."""
        world = None if frame.rot_world is None else (frame.rot_world, frame.pos_world_m)
        pose = humanoid_pose(self._map, self._skeleton, frame.rot_local, frame.pos_local_m, world)
        # Root and bones in one conversion: row 0 is the root.
        rot = np.concatenate([pose.root_rot[None], pose.rot_local])
        pos = np.concatenate([pose.root_pos_m[None], pose.pos_local_m])
        values7 = np.concatenate([unity_position(pos), unity_quat_xyzw(rot)], axis=1)
        if self._first_ns is None:
            self._first_ns = frame.timestamp_ns
        time_s = (frame.timestamp_ns - self._first_ns) / NS_PER_S
        return self._bundle.encode(values7[0], values7[1:], time_s)

    def send(self, frame: PoseFrame) -> None:
        if self._sock is None:
            raise RuntimeError(f"sink {self.name} is not open")
        data = self.encode(frame)
        try:
            self._sock.send(data)
        except OSError as exc:   # buffer full, or the last datagram was refused: lost
            self._report.failed("send", exc)
            self._refused = isinstance(exc, ConnectionRefusedError)
        else:
            if self._refused:
                # the send after a refusal always goes (its refusal comes on the next one):
                # the receiver is back only when two sends in a row go
                self.status.frames_sent += 1
                self._refused = False
            else:
                self._report.sent()

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
