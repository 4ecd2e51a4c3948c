"""A synthetic stereo rig for tests and benchmarks: two calibrated cameras' views of the markers
of real motion capture.

The take. A motion (e.g. a BVH) with a marker set, preceded by ``rest_s`` seconds of the
skeleton's rest pose (T-pose) at the first frame's root position and heading (lifted so its
lowest joint is as high as the first frame's lowest joint), then ``transition_s`` seconds over
which the motion starts playing while a per-joint slerp blends from the rest pose into it
(`with_rest_pose`): the performer holds the calibration pose, then starts to move, as a real
take starts. Markers are forward kinematics of
the marker set on the motion (`take_from_motion`).

The cameras (`rig_cameras`). Two pinhole cameras with a little radial distortion, ``distance_m``
from the capture volume's centre, ``baseline_m`` apart, both optical axes converging on the
volume's centre at ``target_height_m``, seen from ``view_azimuth_deg`` off the performer's
initial facing (0: from the front, 90: from the left side).

The images (`render_views`). Black background; each visible marker a Gaussian spot of peak
``marker_peak`` whose radius (two standard deviations) is ``marker_radius_px`` at
``distance_m`` and scales with 1/depth; optional Gaussian blur, sensor noise, ghosts
(random bright spots of each view, uncorrelated between views) and static reflections (fixed
3D points in the volume, seen by both cameras, so they triangulate). Rendering draws small
patches with ``numpy.maximum.at``, never full-frame Gaussians.

Occlusion by the body (an approximation). The body is a set of capsules of radius
``occlusion_radius_m`` around the bones (parent joint to joint, and joint to end site, sampled
every `_SAMPLE_SPACING_M`). A marker is hidden from a camera when the segment from the camera
centre to the marker passes within the radius of a bone sample, except samples of the bones
that start or end at the marker's own joint (the marker sits on that body part) and samples
within ``1.5 * occlusion_radius_m`` of the marker (it sits on the surface there). Real limbs
and the torso are thicker and not round; this hides legs behind legs and arms behind the
torso, roughly, and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from capture.camera_model import CameraCalibration
from solver.conventions import NS_PER_S, UP_AXIS_INDEX, WORLD_UP
from solver.kinematics import forward_kinematics, points_world
from solver.rotations import heading_tilt_from_matrix, slerp, yaw_matrix
from solver.skeleton import Motion

__all__ = ["RigSettings", "SyntheticTake", "look_at_camera", "rig_cameras",
           "with_rest_pose", "take_from_motion", "render_views", "render_spots"]

#: Spacing of the sample points along a bone for the occlusion test, metres.
_SAMPLE_SPACING_M = 0.03
#: A marker this close to an image border (pixels) is not drawn or counted as seen.
_BORDER_PX = 4.0
#: The rest pose forward direction (the CMU skeleton faces +z at rest).
_REST_FORWARD = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class RigSettings:
    """size : (width, height) pixels; focal_px : focal length; k1 : radial distortion
    distance_m, baseline_m, camera_height_m, target_height_m, view_azimuth_deg : rig layout
        (module docstring)
    marker_radius_px : spot radius (2 sigma) at distance_m; marker_peak : spot brightness
    blur_sigma_px : Gaussian blur of the whole image (0: none); noise_std : sensor noise, grey
        levels; spot_jitter_px : each marker's spot drawn this far off its projection (a
        Gaussian per image axis, drawn afresh per view and frame: a blob's centroid noise);
        ghosts_per_view : random bright spots per view and frame; static_ghosts :
        fixed 3D reflections in the volume
    occlusion : hide markers behind the body; occlusion_radius_m : the bones' capsule radius
    rest_s, transition_s : the rest pose before the motion, and the blend into it
    seed : the random generator's seed (noise, ghosts)
    """

    size: tuple[int, int] = (640, 480)
    focal_px: float = 600.0
    k1: float = -0.05
    distance_m: float = 3.0
    baseline_m: float = 1.0
    camera_height_m: float = 1.1
    target_height_m: float = 0.9
    view_azimuth_deg: float = 60.0
    marker_radius_px: float = 2.5
    marker_peak: float = 230.0
    blur_sigma_px: float = 0.0
    noise_std: float = 0.0
    spot_jitter_px: float = 0.0
    ghosts_per_view: int = 0
    static_ghosts: int = 0
    occlusion: bool = False
    occlusion_radius_m: float = 0.08
    rest_s: float = 0.5
    transition_s: float = 1.0
    seed: int = 0

    def damaged(self) -> "RigSettings":
        """The same rig with the benchmark's damage: blur, noise, occlusion and ghosts."""
        from dataclasses import replace
        return replace(self, blur_sigma_px=0.7, noise_std=3.0, ghosts_per_view=3,
                       static_ghosts=2, occlusion=True)


def look_at_camera(name: str, centre_world_m, target_world_m, size=(640, 480),
                   focal_px: float = 600.0, distortions=(0.0, 0.0, 0.0, 0.0, 0.0)
                   ) -> CameraCalibration:
    """A camera at ``centre_world_m`` whose optical axis passes through ``target_world_m``,
    image x axis horizontal (no roll), principal point at the image centre."""
    centre = np.asarray(centre_world_m, dtype=float)
    forward = np.asarray(target_world_m, dtype=float) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, WORLD_UP)          # OpenCV: x right, y down, z forward
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])  # rows: camera axes in the world, world->cam
    w, h = size
    k = np.array([[focal_px, 0.0, (w - 1) / 2], [0.0, focal_px, (h - 1) / 2], [0, 0, 1]])
    rvec = cv2.Rodrigues(rotation)[0].ravel()
    return CameraCalibration(name, (w, h), k, np.asarray(distortions, float), rvec,
                             -rotation @ centre)


def rig_cameras(settings: RigSettings, centre_world_m, forward_world
                ) -> tuple[CameraCalibration, CameraCalibration]:
    """The two cameras (module docstring) around the volume centre (3,) (its height is
    replaced by ``target_height_m``), ``forward_world`` the performer's facing (3,)."""
    forward = np.asarray(forward_world, dtype=float).copy()
    forward[UP_AXIS_INDEX] = 0.0
    forward /= np.linalg.norm(forward)
    target = np.asarray(centre_world_m, dtype=float).copy()
    target[UP_AXIS_INDEX] = settings.target_height_m
    view = yaw_matrix(np.radians(settings.view_azimuth_deg)) @ forward
    side = np.cross(WORLD_UP, view)
    base = target + settings.distance_m * view
    base[UP_AXIS_INDEX] = settings.camera_height_m
    distortions = (settings.k1, 0.0, 0.0, 0.0, 0.0)
    return tuple(look_at_camera(f"cam{i}", base + s * 0.5 * settings.baseline_m * side, target,
                                settings.size, settings.focal_px, distortions)
                 for i, s in enumerate((-1.0, 1.0)))


def _joint_and_end_points(skeleton, rot_world: np.ndarray, pos_world: np.ndarray
                          ) -> np.ndarray:
    """(..., J + E, 3): the joints, then the end sites of the joints that have one."""
    has_end = np.flatnonzero(~np.isnan(skeleton.end_sites_m[:, 0]))
    ends = points_world(rot_world, pos_world, has_end, skeleton.end_sites_m[has_end])
    return np.concatenate([pos_world, ends], axis=-2)


def with_rest_pose(motion: Motion, rest_s: float, transition_s: float) -> tuple[Motion, int]:
    """The motion preceded by the rest pose, blending into it (module docstring).

    ``rest_s`` of the rest pose, then ``transition_s`` over which the motion already plays
    while the blend weight rises from 0 to 1 (smoothstep): pose ``k`` of the blend is
    ``slerp(rest, motion[k], w_k)`` per joint and the root position likewise interpolated, so
    position and velocity are continuous at both ends (a performer does not leave the T-pose
    at walking speed). From then on the frames are the motion's own, from frame
    ``round(transition_s * fps)``. Returns the new motion and ``lead``, the index of its first
    frame that is a frame of the original (``motion[n_blend]``)."""
    skeleton, fps = motion.skeleton, motion.fps
    n_rest = int(round(rest_s * fps))
    n_blend = min(int(round(transition_s * fps)), motion.num_frames - 1)
    j = skeleton.num_joints
    first_rot, first_pos = motion.rot_local[0], motion.pos_local_m[0]
    heading, _ = heading_tilt_from_matrix(first_rot[0])
    rest_rot = np.broadcast_to(np.eye(3), (j, 3, 3)).copy()
    rest_rot[0] = yaw_matrix(heading)
    rest_pos = skeleton.offsets_m.copy()
    rest_pos[0] = first_pos[0]
    low = [_joint_and_end_points(skeleton, *forward_kinematics(skeleton.parents, r, p))
           [:, UP_AXIS_INDEX].min() for r, p in ((rest_rot, rest_pos), (first_rot, first_pos))]
    rest_pos[0, UP_AXIS_INDEX] += low[1] - low[0]
    x = np.arange(n_blend) / max(n_blend, 1)
    weight = x * x * (3 - 2 * x)                                     # smoothstep
    blend_rot = slerp(rest_rot[None], motion.rot_local[:n_blend], weight[:, None])
    blend_pos = rest_pos[None] + weight[:, None, None] * (motion.pos_local_m[:n_blend] -
                                                          rest_pos[None])
    rot = np.concatenate([np.broadcast_to(rest_rot, (n_rest, j, 3, 3)), blend_rot,
                          motion.rot_local[n_blend:]])
    pos = np.concatenate([np.broadcast_to(rest_pos, (n_rest, j, 3)), blend_pos,
                          motion.pos_local_m[n_blend:]])
    return Motion(skeleton, rot, pos, fps), n_rest + n_blend


@dataclass(frozen=True, eq=False)
class SyntheticTake:
    """A take of the rig: ground truth and what rendering needs.

    cameras : the two `CameraCalibration`s; settings : `RigSettings`; fps
    motion : the motion with the rest pose before it; lead_frames : its first frame that is a
        frame of the original motion (`with_rest_pose`); timestamps_ns : (T,) int64
    markers_world_m : (T, M, 3) ground-truth markers; labels : the M names
    bone_samples_world_m : (T, S, 3) the occlusion test's bone samples; sample_owner : (S, 2)
        the two joints of each sample's bone (-1 for an end site)
    joints : (M,) each marker's joint
    static_ghosts_world_m : (G, 3) fixed reflections
    """

    cameras: tuple[CameraCalibration, CameraCalibration]
    settings: RigSettings
    fps: float
    motion: Motion
    lead_frames: int
    timestamps_ns: np.ndarray
    markers_world_m: np.ndarray
    labels: tuple[str, ...]
    joints: np.ndarray
    bone_samples_world_m: np.ndarray
    sample_owner: np.ndarray
    static_ghosts_world_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def num_frames(self) -> int:
        return len(self.timestamps_ns)


def _bone_samples(skeleton, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample points along every bone of ``points`` (T, J + E, 3) from
    `_joint_and_end_points`: (T, S, 3) and the owning joints (S, 2)."""
    has_end = np.flatnonzero(~np.isnan(skeleton.end_sites_m[:, 0]))
    j = skeleton.num_joints
    starts = [int(p) for p in skeleton.parents[1:]] + [int(e) for e in has_end]
    stops = list(range(1, j)) + list(range(j, j + len(has_end)))
    owners = [(int(skeleton.parents[c]), c) for c in range(1, j)] + [(int(e), -1)
                                                                     for e in has_end]
    a_idx, b_idx, frac, owner = [], [], [], []
    for a, b, own in zip(starts, stops, owners):
        length = np.linalg.norm(points[0, b] - points[0, a])
        if length < 1e-6:
            continue
        count = int(np.ceil(length / _SAMPLE_SPACING_M)) + 1
        f = np.linspace(0.0, 1.0, count)
        a_idx += [a] * count
        b_idx += [b] * count
        frac += list(f)
        owner += [own] * count
    frac = np.array(frac)[:, None]
    samples = points[:, a_idx] + frac * (points[:, b_idx] - points[:, a_idx])
    return samples, np.array(owner, dtype=np.int64)


def take_from_motion(motion: Motion, marker_set, settings: RigSettings = RigSettings()
                     ) -> SyntheticTake:
    """The rig's take of ``motion`` with ``marker_set`` (module docstring)."""
    full, lead = with_rest_pose(motion, settings.rest_s, settings.transition_s)
    skeleton = full.skeleton
    rot_world, pos_world = forward_kinematics(skeleton.parents, full.rot_local,
                                              full.pos_local_m)
    markers = points_world(rot_world, pos_world, marker_set.joints, marker_set.offsets_m)
    samples, owner = _bone_samples(skeleton, _joint_and_end_points(skeleton, rot_world,
                                                                   pos_world))
    lo, hi = markers.reshape(-1, 3).min(axis=0), markers.reshape(-1, 3).max(axis=0)
    centre = 0.5 * (lo + hi)
    forward = rot_world[lead, 0] @ _REST_FORWARD
    cameras = rig_cameras(settings, centre, forward)
    rng = np.random.default_rng(settings.seed)
    ghosts = np.zeros((settings.static_ghosts, 3))
    if settings.static_ghosts:
        ghosts = centre + rng.uniform(-1, 1, (settings.static_ghosts, 3)) * [1.5, 0, 1.5]
        ghosts[:, UP_AXIS_INDEX] = rng.uniform(0.0, 2.0, settings.static_ghosts)
    stamps = np.rint(np.arange(full.num_frames) * (NS_PER_S / full.fps)).astype(np.int64)
    return SyntheticTake(cameras, settings, full.fps, full, lead, stamps, markers,
                         tuple(marker_set.names), np.asarray(marker_set.joints), samples,
                         owner, ghosts)


def occluded(camera_centre_world_m: np.ndarray, markers_world_m: np.ndarray,
             samples_world_m: np.ndarray, own_sample: np.ndarray, radius_m: float
             ) -> np.ndarray:
    """(M,) bool: the segment camera -> marker passes within ``radius_m`` of a bone sample
    (S, 3) that is not the marker's own (``own_sample`` (M, S) bool) and not within
    ``1.5 * radius_m`` of the marker."""
    c = np.asarray(camera_centre_world_m, dtype=float)
    ray = markers_world_m - c                                           # (M, 3)
    rel = samples_world_m[None] - c                                     # (1, S, 3)
    t = np.clip(np.einsum("msk,mk->ms", rel, ray) / np.sum(ray * ray, axis=1)[:, None], 0, 1)
    closest = c + t[..., None] * ray[:, None]                           # (M, S, 3)
    near_ray = np.sum((closest - samples_world_m[None]) ** 2, axis=2) < radius_m ** 2
    near_marker = np.sum((samples_world_m[None] - markers_world_m[:, None]) ** 2,
                         axis=2) < (1.5 * radius_m) ** 2
    return np.any(near_ray & ~own_sample & ~near_marker, axis=1)


def render_spots(size: tuple[int, int], centres_px: np.ndarray, sigmas_px: np.ndarray,
                 peaks: np.ndarray) -> np.ndarray:
    """A float32 (H, W) image, black with Gaussian spots (brightest wins where they overlap);
    centres (N, 2) pixels (a pixel's centre at integer coordinates), sigmas (N,), peaks (N,)."""
    w, h = size
    image = np.zeros((h, w), np.float32)
    if len(centres_px) == 0:
        return image
    half = int(np.ceil(3 * float(np.max(sigmas_px)))) + 1
    offsets = np.arange(-half, half + 1)
    base = np.rint(centres_px).astype(np.int64)                         # (N, 2)
    us = base[:, 0, None, None] + offsets[None, None, :]                # (N, 1, K)
    vs = base[:, 1, None, None] + offsets[None, :, None]                # (N, K, 1)
    du = us - centres_px[:, 0, None, None]
    dv = vs - centres_px[:, 1, None, None]
    s2 = 2.0 * np.asarray(sigmas_px, float)[:, None, None] ** 2
    values = np.asarray(peaks, float)[:, None, None] * np.exp(-(du * du + dv * dv) / s2)
    us, vs = np.broadcast_arrays(us, vs)
    inside = (us >= 0) & (us < w) & (vs >= 0) & (vs < h)
    np.maximum.at(image, (vs[inside], us[inside]), values[inside].astype(np.float32))
    return image


def render_views(take: SyntheticTake, frame: int, rng: np.random.Generator
                 ) -> tuple[list[np.ndarray], np.ndarray]:
    """Both views of one frame: two (H, W) uint8 images and the (2, M) bool mask of the
    markers drawn in each (in front, inside the image, not occluded)."""
    s = take.settings
    markers = take.markers_world_m[frame]
    own = None
    if s.occlusion:
        owner = take.sample_owner
        own = (owner[None, :, 0] == take.joints[:, None]) | (owner[None, :, 1] ==
                                                             take.joints[:, None])
    images, visible = [], np.zeros((2, len(markers)), dtype=bool)
    w, h = s.size
    for c, cam in enumerate(take.cameras):
        world2cam = cam.world2cam
        depth = markers @ world2cam[2, :3] + world2cam[2, 3]
        pixels = cam.project(markers)
        seen = (depth > 0.1) & np.all((pixels >= _BORDER_PX) & (pixels <= np.array([w, h])
                                                                - 1 - _BORDER_PX), axis=1)
        if s.occlusion:
            seen &= ~occluded(cam.centre_world_m, markers, take.bone_samples_world_m[frame],
                              own, s.occlusion_radius_m)
        visible[c] = seen
        sigma = 0.5 * s.marker_radius_px * s.distance_m / np.maximum(depth[seen], 0.1)
        spots = pixels[seen]
        if s.spot_jitter_px > 0:
            spots = spots + rng.normal(0.0, s.spot_jitter_px, spots.shape)
        centres, sigmas = [spots], [sigma]
        if len(take.static_ghosts_world_m):
            g = take.static_ghosts_world_m
            gd = g @ world2cam[2, :3] + world2cam[2, 3]
            front = gd > 0.1
            centres.append(cam.project(g[front]))
            sigmas.append(0.5 * s.marker_radius_px * s.distance_m / gd[front])
        if s.ghosts_per_view:
            centres.append(rng.uniform([0, 0], [w - 1, h - 1], (s.ghosts_per_view, 2)))
            sigmas.append(0.5 * s.marker_radius_px * rng.uniform(0.6, 1.2, s.ghosts_per_view))
        centres, sigmas = np.concatenate(centres), np.concatenate(sigmas)
        image = render_spots(s.size, centres, sigmas, np.full(len(sigmas), s.marker_peak))
        if s.blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), s.blur_sigma_px)
        if s.noise_std > 0:
            image += rng.standard_normal(image.shape, dtype=np.float32) * np.float32(
                s.noise_std)
        images.append(np.clip(np.rint(image), 0, 255).astype(np.uint8))
    return images, visible
