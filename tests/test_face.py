"""Point models (facial animation, paper §6.2): rigid alignment, training on point data, the
model file, the constraint file and `pantomap solve` with C3D output."""

import numpy as np
import pytest

from runtime.cli import main
from runtime.formats.c3d import read_c3d
from runtime.offline.constraint_summary import constraint_summary
from runtime.offline.point_constraint_file import parse_point_constraints
from runtime.offline.point_training import (POINT_MAX_SPECTRAL_RADIUS, load_point_clips,
                                    train_point_model, with_max_spectral_radius)
from solver.constraints import (DEFAULT_POINT_WEIGHTS, ConstraintSet, Distance, PinholeCamera,
                                Projection)
from solver.errors import InputError
from solver.model import TrainingSettings, spectral_radius
from solver.model_file import FORMAT_VERSION, load_model, model_arrays, save_model
from solver.objective import (PriorWeights, distance_residuals, point_cache, point_requests,
                              projection_residuals)
from solver.point_layout import PointLayout, alignment_indices
from solver.point_synthesis import build_point_setup
from solver.rigid import head_from_world, kabsch, world_from_head
from solver.rotations import matrix_from_rotvec

RNG = np.random.default_rng(11)
NAMES = ("ForeHead_L", "ForeHead_R", "NoseTop", "NoseHead", "Mouth_Lend", "Mouth_Rend",
         "Mouth_Up", "Mouth_Down", "Leye_Up", "Leye_Down")
FPS = 60.0
#: The head frame is the world frame of the neutral frame (the first), where the synthetic
#: head is rotated by nothing and lifted by 1.6 m.
NEUTRAL_OFFSET = np.array([0.0, 1.6, 0.0])


def face_motion(frames: int, seed: int, rigid: bool = True):
    """Synthetic face: a neutral (m), two expression modes moving the mouth and eyes
    smoothly, and a slowly turning, moving head. Returns world (T, P, 3), head (T, P, 3)."""
    rng = np.random.default_rng(seed)
    neutral = np.random.default_rng(0).normal(scale=0.04, size=(len(NAMES), 3))
    modes = np.zeros((2, len(NAMES), 3))
    modes[0, 4, 0], modes[0, 5, 0] = 0.004, -0.004          # mouth width
    modes[1, 6, 1], modes[1, 7, 1], modes[1, 8, 1] = 0.003, -0.003, 0.002
    t = np.arange(frames) / FPS
    weights = np.stack([np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 6)),
                        np.sin(2 * np.pi * 0.4 * t + rng.uniform(0, 6))], axis=1)
    head = neutral + np.einsum("tk,kpa->tpa", weights, modes)
    if not rigid:
        return head, head
    rot = matrix_from_rotvec(np.stack([0.1 * np.sin(t), 0.2 * np.sin(0.5 * t), 0.05 * t],
                                      axis=1))
    trans = np.stack([0.02 * t, 1.6 + 0.01 * np.sin(t), 0.0 * t], axis=1)
    return world_from_head(head, rot, trans), head


def write_animface(path, world_m, names=NAMES):
    header = ["frame", "time_s"] + [f"{n}_{a}_cm" for n in names for a in "xyz"]
    lines = [",".join(header)]
    for i, frame in enumerate(world_m):
        cells = [str(i), f"{i / FPS:.6f}"] + [
            "nan" if np.isnan(v) else f"{v:.6f}" for v in (100.0 * frame).reshape(-1)]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def face_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("face")
    files = []
    for k in range(2):
        world, _ = face_motion(240, seed=k)
        files.append(folder / f"take_{k}.csv")
        write_animface(files[-1], world)
    return files


@pytest.fixture(scope="module")
def face_model(face_files):
    return train_point_model(face_files, TrainingSettings(fps=30.0, order=2, num_controls=1,
                                                          num_components=1))


# --- rigid alignment ------------------------------------------------------------------------

def test_kabsch_recovers_a_known_transform():
    head = RNG.normal(size=(7, 3))
    rot = matrix_from_rotvec(np.array([0.3, -1.1, 0.7]))
    t = np.array([0.5, -2.0, 1.5])
    got_rot, got_t = kabsch(head, head @ rot.T + t)
    np.testing.assert_allclose(got_rot, rot, atol=1e-12)
    np.testing.assert_allclose(got_t, t, atol=1e-12)


def test_alignment_removes_head_motion_and_puts_it_back():
    world, head = face_motion(50, seed=3)
    subset = alignment_indices(NAMES)
    assert [NAMES[i] for i in subset] == ["ForeHead_L", "ForeHead_R", "NoseTop", "NoseHead"]
    aligned, rot, trans = head_from_world(world, head[0], subset)
    # the stable markers do not move in the synthetic face: the alignment is exact
    np.testing.assert_allclose(aligned, head, atol=1e-12)
    np.testing.assert_allclose(world_from_head(aligned, rot, trans), world, atol=1e-12)


def test_alignment_skips_missing_markers_and_frames_without_enough():
    world, head = face_motion(5, seed=4)
    world = world.copy()
    world[1, 0] = np.nan                        # one alignment marker missing: still aligned
    world[2, :3] = np.nan                       # only one of four left: no transform
    aligned, rot, _ = head_from_world(world, head[0], alignment_indices(NAMES))
    np.testing.assert_allclose(aligned[1, 1:], head[1, 1:], atol=1e-12)
    assert np.all(np.isnan(aligned[2])) and np.all(np.isnan(rot[2]))


# --- training and the model file ---------------------------------------------------------------

def test_point_model_learns_the_head_frame_motion(face_model):
    layout = face_model.layout
    assert isinstance(layout, PointLayout) and layout.names == NAMES
    assert face_model.fps == 30.0 and face_model.dynamics.order == 2
    # two expression modes: PCA needs two dimensions (rigid motion was removed)
    assert face_model.num_states == 2
    _, head = face_motion(240, seed=0)
    np.testing.assert_allclose(layout.neutral_head_m, head[0] + NEUTRAL_OFFSET, atol=2e-4)


def test_point_dynamics_are_scaled_to_the_radius_asked_for(face_files, face_model):
    assert face_model.training["max_spectral_radius"] == POINT_MAX_SPECTRAL_RADIUS
    assert spectral_radius(face_model.dynamics.transition) <= POINT_MAX_SPECTRAL_RADIUS + 1e-9
    learned = train_point_model(face_files, TrainingSettings(fps=30.0, order=2, num_controls=1,
                                                             num_components=1),
                                max_spectral_radius=None)
    radius = learned.training["learned_spectral_radius"]
    assert learned.training["max_spectral_radius"] is None
    assert spectral_radius(learned.dynamics.transition) == pytest.approx(radius)
    halved = with_max_spectral_radius(learned, radius / 2)
    assert spectral_radius(halved.dynamics.transition) == pytest.approx(radius / 2)
    assert halved.training["max_spectral_radius"] == radius / 2
    np.testing.assert_array_equal(halved.dynamics.control_basis,
                                  learned.dynamics.control_basis)
    np.testing.assert_array_equal(halved.pca.basis, learned.pca.basis)
    # A cap above the learned radius leaves the dynamics as learned.
    np.testing.assert_array_equal(with_max_spectral_radius(learned, 2 * radius)
                                  .dynamics.transition, learned.dynamics.transition)


def test_point_model_file_round_trip_and_kind(face_model, tmp_path):
    path = tmp_path / "face.npz"
    save_model(path, face_model)
    back = load_model(path)
    assert isinstance(back.layout, PointLayout) and back.layout.names == NAMES
    np.testing.assert_array_equal(back.layout.alignment, face_model.layout.alignment)
    np.testing.assert_array_equal(back.pca.basis, face_model.pca.basis)
    arrays = model_arrays(face_model)
    assert str(arrays["kind"]) == "points"
    arrays["kind"] = np.array("fish")
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match="unknown model kind 'fish'"):
        load_model(tmp_path / "bad.npz")


def test_nan_samples_drop_out_of_the_fit(tmp_path):
    world, _ = face_motion(240, seed=5)
    world = world.copy()
    world[100:104, 6] = np.nan                  # a marker lost for 4 frames (60 Hz)
    path = tmp_path / "gappy.csv"
    write_animface(path, world)
    _, clips = load_point_clips([path], 30.0)
    assert len(clips) == 2
    assert all(np.all(np.isfinite(c.points_head_m)) for c in clips)
    assert clips[0].span[1] <= 50 and clips[1].span[0] >= 52


def test_bad_point_data_is_one_clear_error(face_files, tmp_path):
    world, _ = face_motion(60, seed=6)
    other = tmp_path / "fewer.csv"
    write_animface(other, world[:, :-1], NAMES[:-1])
    with pytest.raises(InputError, match="lacks Leye_Down"):
        train_point_model([face_files[0], other], TrainingSettings(fps=30.0))
    unitless = tmp_path / "unitless.csv"
    unitless.write_text("Frame;A_x;A_y;A_z\n1;0;0;0\n")
    assert main(["train", str(unitless), "--out", str(tmp_path / "m.npz"), "--quiet"]) == 2
    assert not (tmp_path / "m.npz").exists()


# --- the objective on points ---------------------------------------------------------------------

def test_point_constraint_jacobians_match_finite_differences(face_model):
    idx = face_model.layout.index
    cam = PinholeCamera(np.array([[900.0, 0, 320], [0, 900, 240], [0, 0, 1]]),
                        np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.6]))
    cs = ConstraintSet(4, 30.0, distances=(Distance(idx("Mouth_Lend"), np.zeros(3),
                                                    idx("Mouth_Rend"), np.zeros(3),
                                                    np.arange(4), np.full(4, 0.05)),),
                       projections=(Projection(idx("NoseHead"), np.zeros(3), cam,
                                               np.arange(4), np.zeros((4, 2))),))
    setup, v = build_point_setup(face_model, cs, PriorWeights())
    v = v + RNG.normal(scale=0.01, size=v.shape)
    requests = point_requests(cs)
    for fn, c in ((distance_residuals, cs.distances[0]), (projection_residuals,
                                                          cs.projections[0])):
        g = fn(setup, point_cache(setup, v, requests, True), c)
        eps = 1e-6
        for col in range(v.shape[1]):
            dv = np.zeros_like(v)
            dv[:, col] = eps
            hi = fn(setup, point_cache(setup, v + dv, requests, False), c).residuals
            lo = fn(setup, point_cache(setup, v - dv, requests, False), c).residuals
            np.testing.assert_allclose(g.jacobians[:, :, 0, col], (hi - lo) / (2 * eps),
                                       rtol=1e-5, atol=1e-6)


# --- constraint file and solve -------------------------------------------------------------------

def test_point_constraint_file_names_points(face_model, face_files, tmp_path):
    text = f"""frames = 30
fps = 30
[keyframes]
csv = "{face_files[1]}"
frames = [0, 29]
source_frames = [0, 58]
[[position]]
point = "Mouth_Lend"
start = 0
end = 29
csv = "{face_files[1]}"
[[distance]]
a = "Mouth_Up"
b = "Mouth_Down"
frames = [10, 20]
distance = 0.03
"""
    cs = parse_point_constraints(text, face_model.layout, tmp_path, "c.toml")
    assert cs.keyframes.points_head_m.shape == (2, len(NAMES), 3)
    assert cs.positions[0].joint == NAMES.index("Mouth_Lend")
    # the file's head motion is removed: targets are in the model's head frame
    _, head = face_motion(240, seed=1)
    np.testing.assert_allclose(cs.keyframes.points_head_m[1], head[58] + NEUTRAL_OFFSET,
                               atol=2e-4)
    np.testing.assert_allclose(cs.distances[0].distances_m, 0.03)
    with pytest.raises(InputError, match="unknown point 'Nose'"):
        parse_point_constraints('frames = 3\nfps = 30\n[[position]]\npoint = "Nose"\n'
                                'frame = 0\ntarget = [0, 0, 0]\n', face_model.layout,
                                tmp_path, "c.toml")
    with pytest.raises(InputError, match="unknown key 'joint'"):
        parse_point_constraints('frames = 3\nfps = 30\n[[position]]\njoint = "NoseTop"\n'
                                'frame = 0\ntarget = [0, 0, 0]\n', face_model.layout,
                                tmp_path, "c.toml")


def test_point_constraints_take_the_point_models_scales(face_model, tmp_path):
    """A point model's defaults are 0.1 mm (`DEFAULT_POINT_SIGMAS`), overridden by
    ``[sigmas]`` and ``sigma`` as for a body; the summary names points and says a scale only
    where it is not the point model's default."""
    position = '[[position]]\npoint = "Mouth_Lend"\nframe = 0\ntarget = [0, 0, 0]\n'
    cs = parse_point_constraints('frames = 3\nfps = 30\n[sigmas]\nposition = 0.001\n'
                                 + position + position + 'sigma = 0.0002\n'
                                 '[[distance]]\na = "Mouth_Up"\nb = "Mouth_Down"\nframe = 1\n'
                                 'distance = 0.03\n', face_model.layout, tmp_path, "c.toml")
    np.testing.assert_allclose([c.weight for c in cs.positions], [1e6, 2.5e7])
    np.testing.assert_allclose(cs.distances[0].weight, DEFAULT_POINT_WEIGHTS["distance"])
    np.testing.assert_allclose(DEFAULT_POINT_WEIGHTS["distance"], 1 / 1e-4 ** 2)
    lines = constraint_summary(cs, face_model.layout.names, DEFAULT_POINT_WEIGHTS).splitlines()
    assert "Mouth_Lend" in lines[1] and "(sigma 0.001 m)" in lines[1], lines
    assert "Mouth_Up" in lines[3] and "sigma" not in lines[3], lines


def test_solve_meets_key_frames_and_distances_and_writes_c3d(face_files, tmp_path):
    model_path = tmp_path / "face.npz"
    assert main(["train", *map(str, face_files), "--out", str(model_path), "--fps", "30",
                 "--order", "2", "--controls", "1", "--components", "1", "--quiet"]) == 0
    _, head = face_motion(240, seed=1)
    width = np.linalg.norm(head[::2][:40, 4] - head[::2][:40, 5], axis=1) \
        + 0.002 * np.sin(np.pi * np.arange(40) / 39)       # wider mouth between the keys
    constraints = tmp_path / "c.toml"
    constraints.write_text(f"""frames = 40
fps = 30
[keyframes]
csv = "{face_files[1]}"
frames = [0, 39]
source_frames = [0, 78]
[[distance]]
a = "Mouth_Lend"
b = "Mouth_Rend"
start = 0
end = 39
distances = [{", ".join(f"{d:.6f}" for d in width)}]
""")
    out = tmp_path / "out.c3d"
    assert main(["solve", "--model", str(model_path), "--constraints", str(constraints),
                 "--out", str(out), "--quiet"]) == 0
    track, _ = read_c3d(out)
    assert track.labels == NAMES and track.num_frames == 40 and track.fps == 30.0
    points = track.positions_world_m
    np.testing.assert_allclose(points[[0, 39]], head[[0, 78]] + NEUTRAL_OFFSET, atol=5e-4)
    got = np.linalg.norm(points[:, 4] - points[:, 5], axis=1)
    np.testing.assert_allclose(got, width, atol=5e-4)
    assert main(["solve", "--model", str(model_path), "--constraints", str(constraints),
                 "--out", str(tmp_path / "out.bvh"), "--quiet"]) == 2
    assert main(["solve", "--model", str(model_path), "--constraints", str(constraints),
                 "--out", str(tmp_path / "i.c3d"), "--method", "interp", "--quiet"]) == 0


def test_body_model_files_of_version_1_still_load(tmp_path):
    from conftest import REPO_ROOT
    path = REPO_ROOT / "tests" / "data" / "body_model_v1.npz"     # the default model of v1
    with np.load(path, allow_pickle=False) as npz:
        assert int(npz["version"]) == 1 and "kind" not in npz.files
    model = load_model(path)
    assert not isinstance(model.layout, PointLayout)
    assert not model.calibration.report["calibrated"], "a v1 file has no calibration"
    arrays = model_arrays(model)
    assert str(arrays["kind"]) == "body" and int(arrays["version"]) == FORMAT_VERSION == 3
    save_model(tmp_path / "v2.npz", model)
    np.testing.assert_array_equal(load_model(tmp_path / "v2.npz").pca.basis, model.pca.basis)


def test_render_draws_a_point_c3d_as_points_and_mesh(tmp_path):
    import cv2

    from runtime.display.face_mesh import face_mesh
    from runtime.formats.c3d import write_c3d
    from runtime.types.markers import MarkerTrack
    _, head = face_motion(20, seed=7, rigid=False)
    triangles = face_mesh(head[0, :, :2])
    assert len(triangles) >= len(NAMES) - 2 - 4 and triangles.max() < len(NAMES)
    c3d = tmp_path / "face.c3d"
    write_c3d(c3d, MarkerTrack(NAMES, head, 30.0, "test"))
    png = tmp_path / "face.png"
    assert main(["render", str(c3d), "--out", str(png), "--sheet", "2", "--size", "160x160",
                 "--quiet"]) == 0
    image = cv2.imread(str(png))
    assert image.shape == (160, 320, 3)
    red = (image[..., 2] > 150) & (image[..., 1] < 100)
    assert red.sum() > 20                                     # the points were drawn
    assert main(["render", str(c3d), "--out", str(tmp_path / "f.mp4"), "--quiet"]) == 2


def test_solve_puts_the_head_motion_back(face_files, face_model, tmp_path):
    model_path = tmp_path / "face.npz"
    save_model(model_path, face_model)
    constraints = tmp_path / "c.toml"
    constraints.write_text(f"""frames = 40
fps = 30
[keyframes]
csv = "{face_files[1]}"
frames = [0, 39]
source_frames = [0, 78]
""")
    out = tmp_path / "world.c3d"
    assert main(["solve", "--model", str(model_path), "--constraints", str(constraints),
                 "--out", str(out), "--head", str(face_files[1]), "--quiet"]) == 0
    world, _ = face_motion(240, seed=1)
    got = read_c3d(out)[0].positions_world_m
    np.testing.assert_allclose(got[[0, 39]], world[[0, 78]], atol=5e-4)
    assert main(["solve", "--model", str(model_path), "--constraints", str(constraints),
                 "--out", str(out), "--head", str(face_files[1]) + ".missing",
                 "--quiet"]) == 2


def test_point_training_reads_c3d_in_millimetres(face_files, tmp_path):
    from runtime.formats.c3d import write_c3d
    from runtime.types.markers import MarkerTrack
    world, _ = face_motion(240, seed=1)
    c3d = tmp_path / "take_1.c3d"
    write_c3d(c3d, MarkerTrack(NAMES[::-1], world[:, ::-1], FPS, "test"), units="mm")
    settings = TrainingSettings(fps=30.0, order=2, num_controls=1, num_components=1)
    from_csv = train_point_model(face_files, settings)
    from_c3d = train_point_model([face_files[0], c3d], settings)
    assert from_c3d.layout.names == NAMES                 # the first file's marker order
    np.testing.assert_allclose(from_c3d.pca.mean, from_csv.pca.mean, atol=1e-5)
