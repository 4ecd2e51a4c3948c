"""The receding-horizon solver (`solver.horizon`): its block-built normal equations against
finite differences of its residuals, robustness to a ghost marker, occlusions and lag, and
markers observed other than as points (a ray)."""

import numpy as np
import pytest

from solver.horizon import (AlignedOutput, HorizonSettings, RecedingHorizon, lag_operator,
                            second_differences)
from solver.kinematics import points_world
from solver.model_file import load_model
from solver.pose import pose_forward

from conftest import MODEL, six_marker_take

FRAMES = 40


@pytest.fixture(scope="module")
def setting():
    truth, pos_w, joints, markers = six_marker_take(FRAMES)
    return load_model(MODEL), truth, pos_w, joints, markers


def run(setting, markers, **kw):
    model, truth, _, joints, _ = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings(**kw))
    poses = [horizon.step(m) for m in markers]
    root = np.concatenate([p.root_pos_world_m for p in poses])
    heading = np.concatenate([p.heading_rad for p in poses])
    y = np.concatenate([p.y for p in poses])
    _, pos = pose_forward(horizon.layout, root, heading, y)
    return horizon, pos


def test_lag_operator_and_second_differences_are_the_innovations_and_accelerations():
    rng = np.random.default_rng(1)
    m, dx, frames = 3, 4, 5
    transition = rng.standard_normal((m, dx, dx))
    x = rng.standard_normal((m + frames, dx))             # m history frames, then the free ones
    direct = [x[m + k] - sum(transition[i - 1] @ x[m + k - i] for i in range(1, m + 1))
              for k in range(frames)]
    np.testing.assert_allclose(lag_operator(transition, frames) @ x.ravel(), direct)
    accel = [x[m + k] - 2 * x[m + k - 1] + x[m + k - 2] for k in range(frames)]
    np.testing.assert_allclose(second_differences(frames, m) @ x, accel)
    free = x[m:]                                  # no history: the terms before frame 0 out
    accel = [free[k] - 2 * (free[k - 1] if k >= 1 else 0) + (free[k - 2] if k >= 2 else 0)
             for k in range(frames)]
    np.testing.assert_allclose(second_differences(frames, 0) @ free, accel)


@pytest.mark.parametrize("window", [1, 3, 5])
def test_normal_equations_match_finite_differences(setting, window):
    _, _, _, _, markers = setting
    horizon, _ = run(setting, markers[:12], window=window)
    _check_normal_equations(horizon)


def test_normal_equations_with_a_ray_observation_match_finite_differences(setting):
    _, _, _, _, markers = setting
    ray = np.array([0.0, 0.6, 0.8])
    info = np.full((12,) + markers.shape[1:] + (3,), np.nan)
    info[6:, 2] = (np.eye(3) - np.outer(ray, ray)) / 0.01 ** 2
    horizon, _ = _run_observed(setting, markers[:12], info)
    assert not np.isnan(horizon.target_whitening[-1, 2]).any()
    _check_normal_equations(horizon)


def _check_normal_equations(horizon):
    """The block-built normal equations of the horizon's objective against finite
    differences of its residuals, about its solved frames."""
    rng = np.random.default_rng(0)
    known = horizon._known()                      # the history frames, then the window's
    v = known + 1e-3 * rng.standard_normal(known.shape)
    lin = horizon._linearise(v)
    terms = {**lin.priors, **horizon._marker_weights()}
    res, normal, gradient = horizon._normal_equations(lin, terms)
    np.testing.assert_allclose(res, horizon._residuals(v, terms))
    eps = 1e-6
    jac = np.empty((len(res), v.size))
    for i in range(v.size):
        dv = np.zeros(v.size)
        dv[i] = eps
        plus = horizon._residuals(v + dv.reshape(v.shape), terms)
        minus = horizon._residuals(v - dv.reshape(v.shape), terms)
        jac[:, i] = (plus - minus) / (2 * eps)
    np.testing.assert_allclose(gradient, jac.T @ res, rtol=1e-4, atol=1e-4 * np.abs(
        gradient).max())
    np.testing.assert_allclose(normal, jac.T @ jac, rtol=1e-4, atol=1e-4 * np.abs(
        normal).max())


def test_preparing_while_waiting_changes_nothing(setting):
    """`prepare` between frames (what the live loop does while it waits) gives bit-identical
    poses to stepping alone, also through an occlusion and a reset."""
    model, truth, _, joints, markers = setting
    damaged = markers.copy()
    damaged[10:14, 2] = np.nan
    damaged[25] += 2.0                      # the body jumps away and back: two resets

    def poses(prepare: bool):
        horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)),
                                  30.0, HorizonSettings(window=3, iterations=2))
        out = []
        for m in damaged:
            out.append(horizon.step(m))
            if prepare:
                horizon.prepare()
                horizon.prepare()                       # twice is once
        return horizon, np.concatenate([np.concatenate([p.root_pos_world_m, p.y], axis=1)
                                        for p in out])

    alone, stepped = poses(False)
    ahead, prepared = poses(True)
    assert alone.resets == ahead.resets == 2
    np.testing.assert_array_equal(prepared, stepped)


@pytest.mark.parametrize("predict", [0, 2])
def test_transforms_of_an_emitted_pose_are_its_forward_kinematics(setting, predict):
    """`transforms` reuses the solve's forward kinematics when it can (no prediction) and
    computes it otherwise: either way it is the pose's own."""
    model, truth, _, joints, markers = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings(predict=predict))
    for m in markers[:8]:
        pose = horizon.step(m)
        rot_local, pos_local, rot_w, pos_w = horizon.transforms(pose)
        want_rot, want_pos = pose_forward(horizon.layout, pose.root_pos_world_m,
                                          pose.heading_rad, pose.y)
        np.testing.assert_allclose(rot_w, want_rot[0], atol=1e-12)
        np.testing.assert_allclose(pos_w, want_pos[0], atol=1e-12)
        np.testing.assert_allclose(pos_local[0], pose.root_pos_world_m[0])
        assert rot_local.shape == rot_w.shape


def test_follows_the_markers(setting):
    _, _, pos_w, joints, markers = setting
    _, pos = run(setting, markers)
    marker_err = np.linalg.norm(pos[:, joints] - markers, axis=-1)
    assert np.median(marker_err) < 0.01
    assert np.linalg.norm(pos - pos_w, axis=-1).mean() < 0.05


def test_a_ghost_marker_does_not_drag_the_body(setting):
    _, _, pos_w, joints, markers = setting
    _, clean = run(setting, markers)
    ghost = markers.copy()
    ghost[20:, 2] += np.array([0.0, 0.0, 1.0])          # the left hand's label on a ghost 1 m off
    horizon, dragged = run(setting, ghost)
    assert horizon.reinitialised == 0                  # no limb reaches it: nothing moves
    others = [i for i in range(len(joints)) if i != 2]
    moved = np.linalg.norm(dragged[20:, joints[others]] - clean[20:, joints[others]], axis=-1)
    assert moved.mean() < 0.03
    hand = np.linalg.norm(dragged[20:, joints[2]] - markers[20:, 2], axis=-1)
    assert hand.mean() < 0.3                           # stays near the body, not 1 m out


def test_an_occluded_hand_is_carried(setting):
    _, _, pos_w, joints, markers = setting
    hidden = markers.copy()
    hidden[15:25, 2] = np.nan
    _, pos = run(setting, hidden)
    assert np.all(np.isfinite(pos))
    gap = np.linalg.norm(pos[15:25, joints[2]] - markers[15:25, 2], axis=-1)
    assert gap.max() < 0.25


def test_lag_emits_an_older_frame(setting):
    _, _, _, joints, markers = setting
    _, pos = run(setting, markers, window=4, lag=3)
    hips = pos[3:, joints[0]]
    np.testing.assert_array_less(np.linalg.norm(hips - markers[:-3, 0], axis=-1).mean(),
                                 np.linalg.norm(hips - markers[3:, 0], axis=-1).mean())


def test_a_frame_of_another_labelling_starts_the_solver_afresh(setting):
    """`LabelledFrameSolver`: the frames' label epoch changes where a camera source's labeller
    found its labels were of a wrong fit; the solver then forgets what it followed."""
    from runtime.live.body_following import LabelledFrameSolver
    from runtime.types.frames import MarkerFrame

    model, truth, _, joints, markers = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings())
    solve = LabelledFrameSolver(horizon)
    labels = tuple(f"m{i}" for i in range(len(joints)))
    epochs = [0] * 5 + [1] * 5 + [3] * 5
    for i, epoch in enumerate(epochs):
        solve(MarkerFrame(i, i, labels, markers[i], label_epoch=epoch))
        assert horizon.resets == len(set(epochs[:i + 1])) - 1


def test_settings_are_checked():
    with pytest.raises(ValueError, match="lag 3 needs a window of at least 4"):
        HorizonSettings(window=2, lag=3)
    with pytest.raises(ValueError):
        HorizonSettings(pose_prior=-1.0)


def test_a_teleport_restarts_the_horizon(setting):
    _, _, _, joints, markers = setting
    jumped = markers.copy()
    jumped[20:] += np.array([4.0, 0.0, -3.0])           # the recording loops, or a re-entry
    horizon, pos = run(setting, jumped)
    assert horizon.resets == 1
    err = np.linalg.norm(pos[:, joints] - jumped, axis=-1)
    assert np.median(err[22:]) < 0.02


@pytest.fixture(scope="module")
def clean_joint_error_m(setting):
    """(T,) the mean joint error of the take solved from its exact markers."""
    _, _, pos_w, _, markers = setting
    _, clean = run(setting, markers)
    return np.linalg.norm(clean - pos_w, axis=-1).mean(axis=1)


@pytest.mark.parametrize("pair, frames", [((2, 3), 1), ((2, 5), 2), ((0, 1), 2)],
                         ids=["hands", "hand-foot", "hips-head"])
def test_a_swap_on_the_first_frames_is_outgrown_within_a_second(setting, pair, frames,
                                                                clean_joint_error_m):
    """The hands' labels swapped on a take's first frame: the first fit is ambiguous (arms
    crossed or body turned); a second later it is forgotten. So is a gross swap (a hand's
    label on a foot, the hips' on the head) for the first two frames. Those frames arrive
    while the history is still the padding, with nothing to judge them by, and their markers
    stay out of the history. A history that took them in (judged or not) carried the wrong
    first fit on: a second later the joints were 12 cm (hand-foot) and 7 cm (hips-head) off
    on average against 1.7 cm without the swap (BENCHMARKS.md, issue 19, session 20)."""
    _, _, pos_w, _, markers = setting
    swapped = markers.copy()
    swapped[:frames, list(pair)] = swapped[:frames, list(pair[::-1])]
    _, pos = run(setting, swapped)
    error = np.linalg.norm(pos - pos_w, axis=-1).mean(axis=1)
    assert error[30:].mean() < clean_joint_error_m[30:].mean() + 0.01


def _aligned(setting, markers, **kw):
    """`AlignedOutput` over a run: the frames given out (their indices, in order), their poses'
    joint positions, and the horizon."""
    model, truth, _, joints, _ = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings(**kw))
    aligned = AlignedOutput(horizon)
    out = []
    for i, m in enumerate(markers):
        out += aligned.covered(i, horizon.step(m))
    out += aligned.finish()
    poses = [p for _, p in out]
    _, pos = pose_forward(horizon.layout, np.concatenate([p.root_pos_world_m for p in poses]),
                          np.concatenate([p.heading_rad for p in poses]),
                          np.concatenate([p.y for p in poses]))
    return [i for i, _ in out], pos, horizon


def test_a_lagged_horizon_gives_every_frame_once_in_line_with_its_input(setting):
    _, _, pos_w, _, markers = setting
    frames, pos, _ = _aligned(setting, markers, window=4, lag=3)
    assert frames == list(range(len(markers)))
    _, now = run(setting, markers, window=4)
    aligned = np.linalg.norm(pos - pos_w, axis=-1).mean()
    shifted = np.linalg.norm(pos[3:] - pos_w[:-3], axis=-1).mean()     # as emitted, t - 3
    assert aligned < 1.1 * np.linalg.norm(now - pos_w, axis=-1).mean()  # lag: no worse
    assert aligned < 0.5 * shifted


def test_frames_a_reset_skips_are_given_out_too(setting):
    _, _, _, _, markers = setting
    jumped = markers.copy()
    jumped[20:] += [3.0, 0.0, 0.0]                            # the body lost: a reset
    frames, _, horizon = _aligned(setting, jumped, window=4, lag=3)
    assert horizon.resets == 1
    assert frames == list(range(len(markers)))
    assert _aligned(setting, markers[:2], window=4, lag=3)[0] == [0, 1]   # a take shorter


def test_the_newest_frames_markers_are_the_labellers_prediction_whatever_the_lag(setting):
    """`newest_markers_world_m`: the markers of the frame just solved, not of the lagged
    pose given out (a camera source's labeller predicts the next frame from them)."""
    model, truth, _, joints, markers = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings(window=4, lag=3))
    assert horizon.newest_markers_world_m() is None
    for m in markers[:20]:
        pose = horizon.step(m)
    _, _, rot_w, pos_w = horizon.transforms(pose)                        # frame 16's
    lagged = points_world(rot_w[None], pos_w[None], joints, np.zeros((len(joints), 3)))[0]

    def off(a, b):
        return np.linalg.norm(a - b, axis=1).mean()

    newest = horizon.newest_markers_world_m()
    # seen: the newest 1.7 cm from frame 19's markers, 9.3 cm from frame 16's; the pose 1.2 / 9.6
    assert off(newest, markers[19]) < 0.5 * off(newest, markers[16])
    assert off(lagged, markers[16]) < 0.5 * off(lagged, markers[19])


def test_a_hidden_hands_uncertainty_grows_while_hidden_and_falls_when_seen(setting):
    """The committed history is a Gaussian (`RecedingHorizon.history_prior`), not exact: a
    hand unseen for half a second becomes less and less certain, frame by frame, and certain
    again once its marker is back (seen: 0.5 cm on its first hidden frame, 3.9 cm on its last,
    0.15 cm a few frames after)."""
    model, truth, _, joints, markers = setting
    hidden = markers.copy()
    hidden[15:30, 2] = np.nan
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings())
    sigma = []
    for m in hidden:
        horizon.step(m)
        sigma.append(horizon.joint_sigma_m()[joints[2]])
    assert np.all(np.diff(sigma[15:30]) > 0)
    assert sigma[29] > 4 * sigma[15]
    assert sigma[35] < sigma[29] / 4


def test_without_a_pose_prior_the_first_frame_still_has_the_initial_state_density(setting):
    # pose_prior=0 leaves the later frames to the dynamics; the first, with no history, is an
    # initial state (paper Eq. 13) and takes the state density, or its pose is undetermined
    model, truth, pos_w, joints, markers = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings(pose_prior=0.0))
    for m in markers[:20]:
        horizon.step(m)
        sigma = horizon.joint_sigma_m()
        assert np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    _, pos = run(setting, markers[:20], pose_prior=0.0)
    assert np.linalg.norm(pos - pos_w[:20], axis=-1).mean() < 0.1


def test_the_first_frame_keeps_the_start_that_explains_its_markers_best(setting):
    """`_best_start` solves a few iterations from every start and keeps the one of least
    objective, wherever it is listed: from a start turned half round in a pose far from the
    mean, and from the truth's own pose, it keeps the latter's."""
    from solver.objective import FRAME_HEADING, frame_variables
    from solver.pose import features_from_motion

    model, truth, pos_w, joints, markers = setting
    right = frame_variables(model.pca, features_from_motion(model.layout, truth.frames(0, 1)))[0]
    wrong = right.copy()
    wrong[FRAME_HEADING] += np.pi
    wrong[4:] += 3.0 * np.sqrt(model.pca.variances[:model.num_states])
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings())
    horizon.targets = markers[:1]
    horizon.inlier_probability = np.ones((1, len(joints)))
    kept = {}
    for order in ((wrong, right), (right, wrong)):
        which, kept[len(kept)], _ = horizon._best_start(list(order))
        assert order[which] is right
    np.testing.assert_allclose(kept[0], kept[1])
    _, alone, _ = horizon._best_start([wrong])
    assert horizon._first_frame_objective(kept[0]) < horizon._first_frame_objective(alone)
    assert np.linalg.norm(kept[0] - right) < np.linalg.norm(alone - right)


def test_an_arm_that_moved_faster_than_predicted_is_re_initialised():
    """From frame 20 the performer's left arm is turned 90 degrees at once: the hand marker
    is then far from the body's prediction and is not taken in. After `REINIT_FRAMES` the
    arm is solved afresh from the start poses' arms (`RecedingHorizon._reinitialise`), and
    the hand follows its marker; without that it stays half a metre off until the marker
    is taken in again (``noise_s``) a second after it went. A ghost the arm cannot reach
    changes nothing (`test_a_ghost_marker_does_not_drag_the_body`)."""
    from solver.horizon import REINIT_FRAMES
    from solver.kinematics import forward_kinematics
    from solver.rotations import matrix_from_rotvec

    truth, _, joints, _ = six_marker_take(50)
    model = load_model(MODEL)
    arm = truth.skeleton.index("LeftArm")
    rot = truth.rot_local.copy()
    rot[20:, arm] = rot[20:, arm] @ matrix_from_rotvec(np.array([0.0, 0.0, -np.pi / 2]))
    markers = forward_kinematics(truth.skeleton.parents, rot, truth.pos_local_m)[1][:, joints]

    class WithoutReinit(RecedingHorizon):
        def _reinitialise(self, markers_world_m, far):
            pass

    hand = {}
    for cls in (RecedingHorizon, WithoutReinit):
        horizon = cls(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                      HorizonSettings())
        poses = [horizon.step(m) for m in markers]
        _, pos = pose_forward(horizon.layout, np.concatenate([p.root_pos_world_m for p in poses]),
                              np.concatenate([p.heading_rad for p in poses]),
                              np.concatenate([p.y for p in poses]))
        hand[cls.__name__] = np.linalg.norm(pos[:, joints[2]] - markers[:, 2], axis=-1)
        assert horizon.reinitialised >= (1 if cls is RecedingHorizon else 0)
        assert horizon.resets == 0
    readmitted = 20 + int(round(HorizonSettings().noise_s * 30))     # taken in again anyway
    assert 20 + REINIT_FRAMES + 5 < readmitted
    late = slice(20 + REINIT_FRAMES + 5, readmitted)
    assert hand["WithoutReinit"][late].mean() > 0.3, hand
    assert hand["RecedingHorizon"][late].mean() < 0.02, hand


def test_the_factory_makes_the_marker_sets_solver_at_the_models_rate_by_default():
    from types import SimpleNamespace

    from runtime.live.demo import DEFAULT_MODEL
    from runtime.types.marker_set import load_marker_set
    from runtime.skeleton_file import load_skeleton
    from solver.horizon import HorizonSettings, RecedingHorizon
    from solver.model_file import load_model

    from conftest import REPO_ROOT

    model = load_model(DEFAULT_MODEL)
    skeleton = load_skeleton(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")[0]
    six = load_marker_set(REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml",
                          skeleton)
    horizon = RecedingHorizon.for_marker_set(model, skeleton, six)
    assert horizon.fps == model.fps and horizon.settings == HorizonSettings()
    np.testing.assert_array_equal(horizon.marker_joints, six.joints)
    np.testing.assert_array_equal(horizon.marker_offsets_m, six.offsets_m)
    other = RecedingHorizon.for_marker_set(
        model, skeleton, SimpleNamespace(joints=six.joints[:2], offsets_m=six.offsets_m[:2]),
        60.0, HorizonSettings(window=3))
    assert other.fps == 60.0 and other.settings.window == 3 and len(other.marker_joints) == 2


def _run_observed(setting, markers, information):
    model, truth, _, joints, _ = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings())
    poses = [horizon.step(m, i) for m, i in zip(markers, information)]
    root = np.concatenate([p.root_pos_world_m for p in poses])
    heading = np.concatenate([p.heading_rad for p in poses])
    _, pos = pose_forward(horizon.layout, root, heading, np.concatenate([p.y for p in poses]))
    return horizon, pos


def test_no_observations_change_nothing(setting):
    _, _, _, _, markers = setting
    _, plain = run(setting, markers)
    _, with_nan = _run_observed(setting, markers, np.full(markers.shape + (3,), np.nan))
    np.testing.assert_array_equal(with_nan, plain)


def test_a_hand_seen_only_along_a_ray_is_held_across_it_and_free_along_it(setting):
    """The left hand seen by one camera only for 15 frames (a merged blob's ray, 1 cm across):
    given at a point of the ray 40 cm off the hand, it holds the hand across the ray as the
    hand's own point would, and does not pull it along."""
    _, _, _, joints, markers = setting
    ray = np.array([1.0, 0.0, 0.0])                        # the camera looks along world x
    across = np.eye(3) - np.outer(ray, ray)
    observed = markers.copy()
    observed[15:30, 2] += 0.4 * ray
    info = np.full(markers.shape + (3,), np.nan)
    info[15:30, 2] = across / 0.01 ** 2
    _, pos = _run_observed(setting, observed, info)
    hidden = markers.copy()
    hidden[15:30, 2] = np.nan
    _, carried = run(setting, hidden)
    error = pos[15:30, joints[2]] - markers[15:30, 2]
    carried_error = carried[15:30, joints[2]] - markers[15:30, 2]
    across_m = np.linalg.norm(error @ across, axis=1)
    assert across_m.mean() < 0.01
    assert across_m.mean() < 0.2 * np.linalg.norm(carried_error @ across, axis=1).mean()
    along_m = np.abs(error @ ray)
    assert along_m.max() < 0.1                             # the 40 cm along it is not followed


def test_malformed_observations_are_refused(setting):
    model, truth, _, joints, markers = setting
    horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)), 30.0,
                              HorizonSettings())
    m = len(joints)
    bad = {"shape": np.full((m, 3), np.nan),
           "part": np.where(np.arange(3) == 0, np.nan, np.eye(3))[None].repeat(m, 0),
           "negative": np.broadcast_to(-np.eye(3), (m, 3, 3)).copy(),
           "asymmetric": np.broadcast_to(np.triu(np.ones((3, 3))), (m, 3, 3)).copy()}
    for what, info in bad.items():
        with pytest.raises(ValueError):
            horizon.step(markers[0], info)
    no_point = markers[0].copy()
    no_point[2] = np.nan
    info = np.full((m, 3, 3), np.nan)
    info[2] = np.eye(3)
    with pytest.raises(ValueError, match="point"):
        horizon.step(no_point, info)
