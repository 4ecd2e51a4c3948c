"""The sinks' cost per frame on the CMU 31-joint skeleton (the take cmu_05_01): VMC encode +
send of one bundle to a UDP socket on 127.0.0.1, and its parts (the bone transforms, packing the
bundle, python-osc building the same bundle from scratch); the serial sink's pulses + command;
the BVH recorder's send (a flush every 15 frames: conversion and write; fdatasync runs on its
own thread).

    .venv/bin/python -m bench.output.bench_sinks [--out bench/results/sinks.json] [--sends 1000]

Medians over ``--sends`` calls, microseconds, one BLAS thread. The machine is shared and noisy:
rerun before trusting a change.
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
from pythonosc import osc_bundle_builder, osc_message_builder
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.formats.bvh import load_bvh_motion
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.bvh_recorder import FLUSH_INTERVAL_S, BvhRecorder
from runtime.sinks.humanoid import humanoid_map, humanoid_pose
from runtime.sinks.serial_sink import SerialServoSink
from runtime.sinks.servo_map import load_servo_map
from runtime.sinks.servo_protocols import encode_command
from runtime.sinks.vmc import OK_ARGS, VmcBundle, VmcSink

REPO = Path(__file__).resolve().parents[2]
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
SERVOS = REPO / "recordings" / "servos" / "example_arm.toml"


def median_us(fn, count: int, between=None) -> float:
    """Median wall time of ``count`` calls of ``fn(k)``, microseconds; ``between()`` runs
    untimed after each call."""
    times = []
    for k in range(count):
        start = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - start)
        if between is not None:
            between()
    return float(np.median(times) * 1e6)


def python_osc_bundle(bones, values) -> bytes:
    """The same bundle built by python-osc alone, message by message."""
    bundle = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
    for name, row in zip(["root"] + list(bones), values):
        message = osc_message_builder.OscMessageBuilder(
            address="/VMC/Ext/Root/Pos" if name == "root" else "/VMC/Ext/Bone/Pos")
        message.add_arg(name, "s")
        for v in row:
            message.add_arg(float(v), "f")
        bundle.add_content(message.build())
    for address, args in (("/VMC/Ext/Blend/Apply", ()), ("/VMC/Ext/OK", OK_ARGS),
                          ("/VMC/Ext/T", (0.5,))):
        message = osc_message_builder.OscMessageBuilder(address=address)
        for v in args:
            message.add_arg(v, "i" if isinstance(v, int) else "f")
        bundle.add_content(message.build())
    return bundle.build().dgram


def main() -> None:
    args = bench_arguments(__doc__, "sinks", lambda p: p.add_argument(
        "--sends", type=int, default=1000))
    motion, template, unit = load_bvh_motion(TAKE)
    session = SessionInfo(motion.skeleton, (), motion.fps)
    none = np.zeros((0, 3))
    frames = [PoseFrame(k, round(k * 1e9 / motion.fps), motion.rot_local[k % motion.num_frames],
                        motion.pos_local_m[k % motion.num_frames], none, none)
              for k in range(args.sends)]
    report = {"skeleton_joints": motion.skeleton.num_joints, "sends": args.sends}
    with threadpool_limits(limits=1):
        receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        receiver.bind(("127.0.0.1", 0))
        receiver.setblocking(False)

        def drain():
            try:
                while True:
                    receiver.recv(65536)
            except BlockingIOError:
                pass

        vmc = VmcSink("127.0.0.1", receiver.getsockname()[1])
        vmc.open(session)
        for frame in frames[:20]:
            vmc.send(frame)                                 # warm up
        drain()
        skeleton = motion.skeleton
        hmap = humanoid_map(skeleton)
        bones = hmap.bones
        bundle = VmcBundle.for_bones(bones)
        values = np.random.default_rng(0).normal(size=(len(bones) + 1, 7))
        report["vmc"] = {
            "bones": len(bones),
            "bundle_bytes": len(vmc.encode(frames[0])),
            "encode_and_send_us": median_us(lambda k: vmc.send(frames[k]), args.sends, drain),
            "encode_us": median_us(lambda k: vmc.encode(frames[k]), args.sends),
            "bone_transforms_us": median_us(lambda k: humanoid_pose(
                hmap, skeleton, frames[k].rot_local, frames[k].pos_local_m), args.sends),
            "pack_template_us": median_us(lambda k: bundle.encode(
                values[0], values[1:], 0.5), args.sends),
            "python_osc_build_us": median_us(lambda k: python_osc_bundle(bones, values),
                                             min(args.sends, 200)),
            "frames_sent": vmc.status.frames_sent, "errors": vmc.status.errors}
        vmc.close()
        receiver.close()

        master, slave = os.openpty()
        servo = SerialServoSink(os.ttyname(slave), load_servo_map(SERVOS, "maestro"))
        servo.open(session)
        channels = servo.servo_map.channels
        report["serial"] = {
            "servos": len(channels),
            "pulses_and_command_us": median_us(lambda k: encode_command(
                "maestro", channels, servo.pulses_us(frames[k]), 33), args.sends),
            "send_to_pty_us": median_us(lambda k: servo.send(frames[k]), args.sends,
                                        lambda: os.read(master, 65536)),
            "errors": servo.status.errors}
        servo.close()
        os.close(master)
        os.close(slave)

        with tempfile.TemporaryDirectory() as folder:
            recorder = BvhRecorder(Path(folder) / "bench.bvh", template, unit)
            recorder.open(session)
            times = []
            for frame in frames:
                start = time.perf_counter()
                recorder.send(frame)
                times.append(time.perf_counter() - start)
            recorder.close()
            report["bvh_recorder"] = {
                "mean_send_us": float(np.mean(times) * 1e6),
                "median_send_us": float(np.median(times) * 1e6),
                "flush_send_max_us": float(np.max(times) * 1e6),
                "flush_every_frames": int(motion.fps * FLUSH_INTERVAL_S),
                "frames_written": recorder.frames_written, "errors": recorder.status.errors}
    print(json.dumps(report, indent=1))
    write_report(args.out, report)


if __name__ == "__main__":
    main()
