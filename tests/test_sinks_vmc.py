"""runtime.sinks.humanoid and runtime.sinks.vmc: Unity's handedness, the CMU bone mapping, and
bundles received by a real UDP socket and parsed by python-osc."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from pythonosc import osc_bundle_builder, osc_message_builder
from pythonosc.osc_bundle import OscBundle
from scipy.spatial.transform import Rotation

from runtime.sinks.humanoid import (CMU31_T_POSE, CMU31_TO_HUMAN_BODY_BONES,
                                    HUMAN_BODY_BONE_PARENTS, REQUIRED_HUMAN_BODY_BONES,
                                    humanoid_map, humanoid_pose, unity_position,
                                    unity_quat_xyzw)
from runtime.sinks.vmc import OK_ARGS, VmcBundle, VmcSink
from runtime.types.pose_frame import SessionInfo
from solver.errors import InputError
from solver.kinematics import forward_kinematics
from solver.rotations import matrix_from_rotvec, quat_from_matrix
from solver.skeleton import Skeleton

from sink_frames import frame_at, session, take
from synthetic import random_motion

S = np.diag([-1.0, 1.0, 1.0])
RNG = np.random.default_rng(5)
ADDRESSES_AFTER_BONES = ["/VMC/Ext/Blend/Apply", "/VMC/Ext/OK", "/VMC/Ext/T"]


def matrix_from_unity(q_xyzw) -> np.ndarray:
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


# --- Unity's axes --------------------------------------------------------------------------

def test_mirroring_a_matrix_is_the_quaternion_rule():
    rot = matrix_from_rotvec(RNG.normal(size=(200, 3)) * 1.5)
    q = quat_from_matrix(S @ rot @ S)                  # mirror the matrix, then convert
    direct_xyzw = np.concatenate([q[:, 1:], q[:, :1]], axis=1)
    np.testing.assert_allclose(unity_quat_xyzw(rot), direct_xyzw, atol=1e-12)


def test_mirror_by_hand():
    # +90 deg about Y takes +X to -Z (right-handed). Mirrored: -90 deg about Y, (x, y, z, w)
    # = (0, -sin 45, 0, cos 45); a point (1, 2, 3) goes to (-1, 2, 3).
    ry90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    h = np.sqrt(0.5)
    np.testing.assert_allclose(unity_quat_xyzw(ry90), [0.0, -h, 0.0, h], atol=1e-12)
    np.testing.assert_allclose(unity_position([1.0, 2.0, 3.0]), [-1.0, 2.0, 3.0])


# --- the mapping ---------------------------------------------------------------------------

def test_cmu_map_follows_the_table():
    skeleton = take()[0].skeleton
    hmap = humanoid_map(skeleton)
    assert hmap.kind == "cmu31"
    assert hmap.bones == tuple(row[0] for row in CMU31_TO_HUMAN_BODY_BONES)
    rows = {row[0]: row for row in CMU31_TO_HUMAN_BODY_BONES}
    for u, bone in enumerate(hmap.bones):
        assert skeleton.names[hmap.rot_joints[u]] == rows[bone][1]
        assert skeleton.names[hmap.pos_joints[u]] == rows[bone][2]
    parent = {b: (hmap.bones[p] if p >= 0 else None) for b, p in zip(hmap.bones, hmap.parents)}
    assert parent["Hips"] is None and parent["LeftUpperLeg"] == "Hips"
    assert parent["LeftThumbProximal"] == "LeftHand" and parent["Neck"] == "UpperChest"
    assert parent["RightShoulder"] == "UpperChest" and parent["RightToes"] == "RightFoot"
    assert set(REQUIRED_HUMAN_BODY_BONES) <= set(hmap.bones)
    assert len(HUMAN_BODY_BONE_PARENTS) == 55


def test_cmu_rest_alignment_straightens_the_legs():
    """The CMU rest pose splays each leg by ~20 deg; with the femur turned to hang straight
    down, Unity's upper leg must be at its T-pose (identity) and the knee straight below."""
    skeleton = take()[0].skeleton
    hmap = humanoid_map(skeleton)
    u = hmap.bones.index("LeftUpperLeg")
    q = hmap.rest_align[u]
    femur = skeleton.offsets_m[skeleton.index("LeftLeg")]
    angle = np.degrees(np.arccos(-femur[1] / np.linalg.norm(femur)))
    assert 19.0 < angle < 21.0
    np.testing.assert_allclose(np.degrees(np.linalg.norm(Rotation.from_matrix(q).as_rotvec())),
                               angle, atol=1e-9)
    rot = np.broadcast_to(np.eye(3), (skeleton.num_joints, 3, 3)).copy()
    rot[skeleton.index("LeftUpLeg")] = q.T
    pose = humanoid_pose(hmap, skeleton, rot, skeleton.offsets_m)
    np.testing.assert_allclose(pose.rot_local[u], np.eye(3), atol=1e-12)
    _, pos = forward_kinematics(skeleton.parents, rot, skeleton.offsets_m)
    hip, knee = pos[skeleton.index("LeftUpLeg")], pos[skeleton.index("LeftLeg")]
    np.testing.assert_allclose(knee[[0, 2]], hip[[0, 2]], atol=1e-12)
    # At the CMU rest pose the upper leg shows the splay and the lower leg, splayed the same
    # way, is straight relative to it.
    rest = humanoid_pose(hmap, skeleton, np.broadcast_to(np.eye(3), rot.shape),
                         skeleton.offsets_m)
    np.testing.assert_allclose(rest.rot_local[u], q, atol=1e-12)
    lower = hmap.bones.index("LeftLowerLeg")
    assert np.linalg.norm(Rotation.from_matrix(rest.rot_local[lower]).as_rotvec()) < 0.01


def unity_named_skeleton() -> Skeleton:
    names = ["Hips", "Spine", "Chest", "Head", "LeftUpperLeg", "LeftLowerLeg", "LeftFoot",
             "RightUpperLeg", "RightLowerLeg", "RightFoot", "LeftUpperArm", "LeftLowerArm",
             "LeftHand", "RightUpperArm", "RightLowerArm", "RightHand", "Prop"]
    parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 2, 10, 11, 2, 13, 14, 12]
    return Skeleton(tuple(names), np.array(parents), RNG.normal(size=(len(names), 3)) * 0.2)


def test_unity_named_skeleton_maps_joint_for_joint():
    skeleton = unity_named_skeleton()
    hmap = humanoid_map(skeleton)
    assert hmap.kind == "unity names" and "Prop" not in hmap.bones
    assert hmap.bones[0] == "Hips" and set(hmap.bones) == set(skeleton.names) - {"Prop"}
    rot = matrix_from_rotvec(RNG.normal(size=(skeleton.num_joints, 3)))
    pose = humanoid_pose(hmap, skeleton, rot, skeleton.offsets_m)
    for u, bone in enumerate(hmap.bones[1:], 1):   # no UpperChest: arms hang from Chest
        np.testing.assert_allclose(pose.rot_local[u], rot[skeleton.index(bone)], atol=1e-12)
        np.testing.assert_allclose(pose.pos_local_m[u], skeleton.offsets_m[skeleton.index(bone)],
                                   atol=1e-12)


def test_unmappable_skeleton_fails_at_open():
    motion = random_motion()[0]
    sink = VmcSink("127.0.0.1", 9)
    with pytest.raises(InputError, match=r"vmc://127\.0\.0\.1:9: cannot map the 5-joint "
                                         r"skeleton \(Hips, Spine, .*missing Head"):
        sink.open(SessionInfo(motion.skeleton, (), 30.0))
    sink.close()


# --- the wire format -----------------------------------------------------------------------

def test_template_packing_equals_python_osc():
    bones = ["Hips", "LeftUpperLeg", "Head"]
    values = RNG.normal(size=(4, 7))
    bundle = VmcBundle.for_bones(bones)
    ours = bundle.encode(values[0], values[1:], 12.5)
    builder = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)

    def add(address, args):
        message = osc_message_builder.OscMessageBuilder(address=address)
        for value, tag in args:
            message.add_arg(value, tag)
        builder.add_content(message.build())

    for name, row in zip(["root"] + bones, values):
        add("/VMC/Ext/Root/Pos" if name == "root" else "/VMC/Ext/Bone/Pos",
            [(name, "s")] + [(float(v), "f") for v in row])
    add("/VMC/Ext/Blend/Apply", [])
    add("/VMC/Ext/OK", [(v, "i") for v in OK_ARGS])
    add("/VMC/Ext/T", [(12.5, "f")])
    assert ours == builder.build().dgram


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def test_frames_arrive_one_bundle_each_in_unity_axes(receiver):
    motion, _, _ = take()
    skeleton = motion.skeleton
    num = 30
    sink = VmcSink("127.0.0.1", receiver.getsockname()[1])
    sink.open(session())
    assert sink.local_address[0] == "127.0.0.1"
    for k in range(num):
        sink.send(frame_at(k))
    sink.close()
    assert sink.status.frames_sent == num and sink.status.errors == 0
    datagrams = [receiver.recv(65536) for _ in range(num)]
    receiver.settimeout(0.2)
    with pytest.raises(socket.timeout):
        receiver.recv(65536)                            # exactly one bundle per frame

    rows = {row[0]: row for row in CMU31_TO_HUMAN_BODY_BONES}
    bones = [row[0] for row in CMU31_TO_HUMAN_BODY_BONES]
    align = {bone: np.eye(3) for bone in bones}
    _, rest_pos = forward_kinematics(skeleton.parents, np.broadcast_to(np.eye(3), (31, 3, 3)),
                                     skeleton.offsets_m)
    for bone, tip, t_pose in CMU31_T_POSE:              # independent of humanoid.py's maths
        rest_dir = rest_pos[skeleton.index(rows[tip][2])] - rest_pos[skeleton.index(rows[bone][2])]
        align[bone] = Rotation.align_vectors([rest_dir], [t_pose])[0].as_matrix()
    hmap = humanoid_map(skeleton)
    parent_of = {b: hmap.bones[p] for b, p in zip(hmap.bones, hmap.parents) if p >= 0}

    for k, data in enumerate(datagrams):
        assert OscBundle.dgram_is_bundle(data)
        messages = list(OscBundle(data))
        assert [m.address for m in messages] == (["/VMC/Ext/Root/Pos"]
                                                 + ["/VMC/Ext/Bone/Pos"] * len(bones)
                                                 + ADDRESSES_AFTER_BONES)
        assert [m.params[0] for m in messages[1:1 + len(bones)]] == bones
        assert messages[0].params[0] == "root"
        assert messages[-2].params == list(OK_ARGS)
        assert messages[-1].params[0] == pytest.approx(k / 30.0, abs=1e-6)
        got = {m.params[0]: (np.array(m.params[1:4]), matrix_from_unity(m.params[4:8]))
               for m in messages[:1 + len(bones)]}

        i = k % motion.num_frames
        rot_world, pos_world = forward_kinematics(skeleton.parents, motion.rot_local[i],
                                                  motion.pos_local_m[i])
        g = {b: rot_world[skeleton.index(rows[b][1])] @ align[b] for b in bones}
        p = {b: pos_world[skeleton.index(rows[b][2])] for b in bones}

        # Root: the Hips on the floor, turned by a pure heading; root then Hips = Hips' world.
        root_pos, root_rot = got["root"]
        hips = p["Hips"]
        np.testing.assert_allclose(root_pos, [-hips[0], 0.0, hips[2]], atol=1e-5)
        np.testing.assert_allclose(root_rot[1], [0, 1, 0], atol=1e-6)  # about up only
        hips_pos, hips_rot = got["Hips"]
        np.testing.assert_allclose(root_rot @ hips_pos + root_pos, S @ hips, atol=2e-5)
        np.testing.assert_allclose(root_rot @ hips_rot, S @ g["Hips"] @ S, atol=2e-6)

        # Every other bone: the mirrored rotation relative to its Unity parent.
        for bone in bones[1:]:
            parent = parent_of[bone]
            pos, rot = got[bone]
            np.testing.assert_allclose(rot, S @ (g[parent].T @ g[bone]) @ S, atol=2e-6)
            np.testing.assert_allclose(pos, S @ (g[parent].T @ (p[bone] - p[parent])),
                                       atol=2e-6)

        # The folded chains, written out as products of CMU local rotations.
        local = {name: motion.rot_local[i, skeleton.index(name)] for name in skeleton.names}
        expect = {"LeftUpperLeg": local["LHipJoint"] @ local["LeftUpLeg"] @ align["LeftUpperLeg"],
                  "Neck": local["Neck"] @ local["Neck1"],
                  "LeftHand": align["LeftLowerArm"].T @ local["LeftHand"]
                  @ local["LeftFingerBase"],
                  "LeftThumbProximal": local["LeftFingerBase"].T @ local["LThumb"]}
        for bone, value in expect.items():
            np.testing.assert_allclose(got[bone][1], S @ value @ S, atol=2e-6)


def test_send_errors_are_counted_and_reported_once(capsys):
    sink = VmcSink("127.0.0.1", 9)
    sink.open(session())
    sink.send(frame_at(0))            # nobody listens on port 9: UDP does not care
    assert sink.status.frames_sent == 1 and sink.status.connected
    sink._sock.close()                # the socket breaks under the sink
    for k in range(1, 4):
        sink.send(frame_at(k))
    assert (sink.status.errors, sink.status.frames_failed, sink.status.outages) == (3, 3, 1)
    assert not sink.status.connected and "send" in sink.status.last_error
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pantomap: warning: sink vmc://127.0.0.1:9")


def test_default_host_is_loopback():
    sink = VmcSink()
    sink.open(session())
    try:
        assert sink.local_address[0] == "127.0.0.1" and sink.name == "vmc://127.0.0.1:39539"
    finally:
        sink.close()



def test_precomputed_world_transforms_give_the_same_pose():
    frame = frame_at(7)
    skeleton = session().skeleton
    hmap = humanoid_map(skeleton)
    world = forward_kinematics(skeleton.parents, frame.rot_local, frame.pos_local_m)
    a = humanoid_pose(hmap, skeleton, frame.rot_local, frame.pos_local_m)
    b = humanoid_pose(hmap, skeleton, frame.rot_local, frame.pos_local_m, world)
    for field in ("root_rot", "root_pos_m", "rot_local", "pos_local_m"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-12)


def test_a_receiver_not_listening_is_one_warning_and_counted_then_found(capsys):
    """A real UDP port on 127.0.0.1 with nothing bound: the kernel's ICMP "port unreachable"
    comes back on the connected socket."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()                                       # now nothing listens there
    sink = VmcSink("127.0.0.1", port)
    sink.open(session())
    for k in range(20):
        sink.send(frame_at(k))
    status = sink.status
    assert status.frames_failed >= 5 and status.outages == 1 and not status.connected
    assert "refused" in status.last_error.lower()
    assert capsys.readouterr().err.count("warning: sink vmc://") == 1
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the receiver starts
    listener.bind(("127.0.0.1", port))
    listener.settimeout(2.0)
    try:
        for k in range(20, 26):
            sink.send(frame_at(k))
        assert listener.recv(65536)
        assert sink.status.connected and sink.status.outages == 1
        assert "working again" in capsys.readouterr().err
    finally:
        listener.close()
        sink.close()
