"""The Bandai Namco walks retargeted onto the CMU 31-joint skeleton: more walking styles for a
benchmark's training data.

**Benchmarks only.** The Bandai Namco data is CC BY-NC 4.0 (non-commercial): it is read from
``../shared/mocap/body/bandai22`` at run time, and nothing derived from it is written into
the repository or into a bundled model.

How a take is retargeted (`retarget`):

1. Forward kinematics of the Bandai BVH (cm, 30 fps) gives its joints' world positions.
2. Targets for the CMU skeleton's joints follow the Bandai bones' *directions* with the CMU
   skeleton's own bone lengths (`direction_targets`), so a target set is reachable: each
   CMU joint steps from its nearest targeted ancestor, as far as the CMU rest pose puts it,
   along the direction between the matching Bandai points (`CMU_FROM_BANDAI`). The spine's
   and neck's extra CMU joints sit on the Bandai spine's polyline at the CMU rest pose's
   arc-length fractions. The hands, the head and the toes, whose Bandai bones end in a
   zero-length end site, point along their Bandai joint's rest bone direction.
   The root follows the Bandai hips, scaled by the ratio of the two skeletons' leg lengths.
3. The MAP solve of a model trained on CMU-skeleton data fits the CMU skeleton to those
   targets. Its PCA moves only the pose directions the CMU data uses (the CMU knees and
   elbows are hinges, where a free IK would twist them), and its prior fills in what the
   targets leave open: the twists along the spine, forearms and hands, the fingers and
   thumbs. (Trajectory IK in the same PCA subspace, without the prior, let those wander: the
   lower back's rotation averaged 48 degrees against 15 in the CMU walks.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.rest_pose_fit import rest_pose
from runtime.offline.dataset import Clip
from runtime.formats.bvh import load_bvh_motion
from solver.constraints import ConstraintSet, PointPosition
from solver.kinematics import forward_kinematics
from solver.model import StatisticalModel
from solver.resample import resample_motion
from solver.skeleton import Motion, Skeleton
from solver.synthesis import SolverSettings, synthesise

BANDAI_UNIT_M = 0.01
SUBJECT = "bandai"

#: CMU joint -> the Bandai point it follows: a Bandai joint, ``(a, b, "fraction")`` for a point
#: on the polyline of Bandai joints a..b at the CMU rest pose's arc-length fraction, or
#: ``(joint, "tip")`` for the tip of a Bandai joint's rest bone (see the module docstring).
#: A CMU joint absent here (LowerBack, the hip joints, the clavicles, fingers and thumbs)
#: gets no target; "LeftShoulder"/"RightShoulder" start where the CMU neck does.
CMU_FROM_BANDAI: dict[str, object] = {
    "Hips": "Hips",
    "LeftUpLeg": "UpperLeg_L", "LeftLeg": "LowerLeg_L", "LeftFoot": "Foot_L",
    "LeftToeBase": "Toes_L",
    "RightUpLeg": "UpperLeg_R", "RightLeg": "LowerLeg_R", "RightFoot": "Foot_R",
    "RightToeBase": "Toes_R",
    "Spine": ("Hips", "Neck", "fraction"), "Spine1": ("Hips", "Neck", "fraction"),
    "Neck": "Neck", "Neck1": ("Neck", "Head", "fraction"), "Head": "Head",
    "LeftArm": "UpperArm_L", "LeftForeArm": "LowerArm_L", "LeftHand": "Hand_L",
    "RightArm": "UpperArm_R", "RightForeArm": "LowerArm_R", "RightHand": "Hand_R",
}
#: CMU joints whose end of bone (a child joint or the end site) follows a Bandai rest-bone tip.
CMU_TIPS = {"LeftHand": ("LeftFingerBase", "Hand_L"), "RightHand": ("RightFingerBase", "Hand_R"),
            "Head": (None, "Head"), "LeftToeBase": (None, "Toes_L"),
            "RightToeBase": (None, "Toes_R")}
#: The polylines of the Bandai spine and neck, for the "fraction" points.
BANDAI_CHAINS = {("Hips", "Neck"): ("Hips", "Spine", "Chest", "Neck"),
                 ("Neck", "Head"): ("Neck", "Head")}
#: The CMU chains the fractions are measured along, joint by joint from the first.
CMU_CHAINS = {("Hips", "Neck"): ("Hips", "Spine", "Spine1", "Neck"),
              ("Neck", "Head"): ("Neck", "Neck1", "Head")}
LEG = ("UpLeg", "Leg", "Foot")
BANDAI_LEG = ("UpperLeg_L", "LowerLeg_L", "Foot_L")


@dataclass(frozen=True)
class Target:
    """One trajectory for the IK: a point on a CMU joint (offset in its frame, metres) and
    its world targets (T, 3)."""

    joint: str
    offset_m: np.ndarray
    world_m: np.ndarray


def world_positions(motion: Motion) -> np.ndarray:
    """(T, J, 3) world joint positions."""
    return forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)[1]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def polyline_point(points: np.ndarray, fraction: float) -> np.ndarray:
    """The point at an arc-length fraction along polylines (T, N, 3)."""
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)           # (T, N-1)
    cum = np.concatenate([np.zeros((len(points), 1)), np.cumsum(seg, axis=1)], axis=1)
    s = fraction * cum[:, -1]
    out = np.empty((len(points), 3))
    for t in range(len(points)):
        i = int(np.clip(np.searchsorted(cum[t], s[t]) - 1, 0, seg.shape[1] - 1))
        w = (s[t] - cum[t, i]) / max(seg[t, i], 1e-12)
        out[t] = (1 - w) * points[t, i] + w * points[t, i + 1]
    return out


def _chain_fraction(cmu: Skeleton, rest: np.ndarray, chain: tuple[str, ...], joint: str) -> float:
    idx = [cmu.index(n) for n in chain]
    seg = np.linalg.norm(np.diff(rest[idx], axis=0), axis=-1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return float(cum[chain.index(joint)] / cum[-1])


def direction_targets(bandai: Motion, cmu: Skeleton) -> list[Target]:
    """The CMU skeleton's IK targets for a Bandai motion (module docstring, step 2)."""
    b_skel = bandai.skeleton
    b_rot, b_pos = forward_kinematics(b_skel.parents, bandai.rot_local, bandai.pos_local_m)
    rest = rest_pose(cmu)[1]
    scale = cmu.chain_length_m(["Left" + n for n in LEG]) / b_skel.chain_length_m(BANDAI_LEG)

    def bandai_point(cmu_name: str) -> np.ndarray:
        source = CMU_FROM_BANDAI[cmu_name]
        if isinstance(source, str):
            return b_pos[:, b_skel.index(source)]
        a, b, _ = source
        points = b_pos[:, [b_skel.index(n) for n in BANDAI_CHAINS[(a, b)]]]
        return polyline_point(points, _chain_fraction(cmu, rest, CMU_CHAINS[(a, b)], cmu_name))

    def targeted_ancestor(j: int) -> int:
        p = int(cmu.parents[j])
        while cmu.names[p] not in CMU_FROM_BANDAI:
            p = int(cmu.parents[p])
        return p

    hips = cmu.index("Hips")
    world = {hips: scale * bandai_point("Hips")}
    for j in range(cmu.num_joints):
        name = cmu.names[j]
        if j == hips or name not in CMU_FROM_BANDAI:
            continue
        a = targeted_ancestor(j)
        length = np.linalg.norm(rest[j] - rest[a])
        direction = _unit(bandai_point(name) - bandai_point(cmu.names[a]))
        world[j] = world[a] + length * direction
    targets = [Target(cmu.names[j], np.zeros(3), p) for j, p in world.items()]
    for name, (child, b_joint) in CMU_TIPS.items():
        j = cmu.index(name)
        bone_m = cmu.offsets_m[cmu.index(child)] if child else cmu.end_sites_m[j]
        k = b_skel.index(b_joint)
        rest_dir = _unit(b_skel.offsets_m[k])
        direction = (b_rot[:, k] @ rest_dir[:, None])[..., 0]
        targets.append(Target(name, bone_m, world[j] + np.linalg.norm(bone_m) * direction))
    return targets


@dataclass(frozen=True)
class Retargeted:
    """A retargeted take and how closely the CMU skeleton reached its targets."""

    motion: Motion
    residual_m: float
    seconds: float
    iterations: int


def retarget(bandai: Motion, model: StatisticalModel, skeleton: Skeleton,
             settings: SolverSettings = SolverSettings(max_iterations=60)) -> Retargeted:
    """A Bandai motion on the model's CMU skeleton (module docstring, step 3)."""
    targets = direction_targets(bandai, skeleton)
    frames = np.arange(bandai.num_frames)
    positions = tuple(PointPosition(skeleton.index(t.joint), t.offset_m, frames, t.world_m)
                      for t in targets)
    constraints = ConstraintSet(bandai.num_frames, bandai.fps, positions=positions)
    result = synthesise(model, skeleton, constraints, settings)
    rot_w, pos_w = forward_kinematics(skeleton.parents, result.motion.rot_local,
                                      result.motion.pos_local_m)
    reached = [pos_w[:, skeleton.index(t.joint)] + (rot_w[:, skeleton.index(t.joint)]
                                                    @ t.offset_m[:, None])[..., 0]
               for t in targets]
    residual = float(np.mean([np.linalg.norm(r - t.world_m, axis=-1).mean()
                              for r, t in zip(reached, targets)]))
    return Retargeted(result.motion, residual, result.seconds, result.iterations)


def bandai_files(shared: Path, behaviour: str = "walk") -> list[Path]:
    folder = shared / "body" / "bandai22" / behaviour
    return sorted(folder.glob("*.bvh"))


def bandai_clips(shared: Path, model: StatisticalModel, fps: float,
                 behaviour: str = "walk", progress=None) -> tuple[list[Clip], list[dict]]:
    """Every Bandai take of a behaviour retargeted onto the model's skeleton, as training
    clips of the subject `SUBJECT`, with a report row per take."""
    skeleton = model.layout.skeleton
    clips, rows = [], []
    for path in bandai_files(shared, behaviour):
        motion = resample_motion(load_bvh_motion(path, BANDAI_UNIT_M)[0], fps)
        out = retarget(motion, model, skeleton)
        clips.append(Clip(path, SUBJECT, out.motion, (0, out.motion.num_frames)))
        rows.append({"file": path.name, "frames": out.motion.num_frames,
                     "residual_cm": 100 * out.residual_m, "iterations": out.iterations,
                     "seconds": out.seconds})
        if progress is not None:
            progress(rows[-1])
    return clips, rows


#: Environment variable naming a folder where `train_fold` keeps the fold models it trains,
#: keyed by the clips, the settings and the training code (a developer's re-runs skip the
#: training; unset, nothing is kept).
FOLD_CACHE_VARIABLE = "PANTOMAP_FOLD_CACHE"


def _fold_key(clips: list[Clip], settings, shared: Path | None) -> str:
    import hashlib

    repo = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(repr((sorted((str(c.path), tuple(c.span)) for c in clips),
                                  repr(settings), str(shared))).encode())
    for source in ("solver/model.py", "solver/calibration.py", "solver/gmm.py",
                   "solver/pose.py", "runtime/offline/training.py", "bench/bandai_walks.py"):
        digest.update((repo / source).read_bytes())
    return digest.hexdigest()[:24]


def train_fold(clips: list[Clip], settings, shared: Path | None = None) -> StatisticalModel:
    """A benchmark fold's model on ``clips``; with ``shared`` (the shared motion capture),
    on the Bandai walks as well, retargeted with the first model's PCA onto its skeleton.
    Kept in and read from the folder `FOLD_CACHE_VARIABLE` names, when it is set."""
    import os

    from solver.model_file import load_model, save_model

    cache = os.environ.get(FOLD_CACHE_VARIABLE)
    path = None if not cache else Path(cache) / f"fold-{_fold_key(clips, settings, shared)}.npz"
    if path is not None and path.exists():
        return load_model(path)
    model = _train_fold(clips, settings, shared)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_model(path, model)
    return model


def _train_fold(clips: list[Clip], settings, shared: Path | None) -> StatisticalModel:
    from runtime.offline.training import train_from_clips

    model = train_from_clips(clips, settings, quiet=True)
    if shared is None:
        return model
    extra, rows = bandai_clips(shared, model, settings.fps)
    print(f"bandai walks: {len(extra)} takes, {sum(r['frames'] for r in rows)} frames, "
          f"IK residual {np.mean([r['residual_cm'] for r in rows]):.2f} cm", flush=True)
    return train_from_clips(list(clips) + extra, settings, quiet=True)
