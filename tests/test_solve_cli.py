"""`pantomap solve` end to end on the bundled model, skeleton and example constraints."""

import json
import subprocess
import sys

import numpy as np
import pytest

from runtime.cli import main
from runtime.formats.bvh import load_bvh_motion, read_bvh
from solver.rotations import geodesic_angle

from conftest import REPO_ROOT

MODEL = REPO_ROOT / "runtime" / "data" / "default_model.npz"
TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
WALK_KEYS = REPO_ROOT / "tests" / "data" / "constraints" / "walk_keys.toml"


@pytest.mark.parametrize("method", ["map", "interp", "ik", "pca-ik"])
def test_solve_writes_the_given_skeleton_with_the_requested_frames(tmp_path, method):
    out, log = tmp_path / "out.bvh", tmp_path / "log.json"
    assert main(["solve", "--model", str(MODEL), "--skeleton", str(TAKE), "--constraints",
                 str(WALK_KEYS), "--out", str(out), "--method", method, "--log", str(log),
                 "--quiet"]) == 0
    written, given = read_bvh(out), read_bvh(TAKE)
    assert written.num_frames == 120
    np.testing.assert_allclose(1.0 / written.frame_time_s, 30.0)
    assert [j.name for j in written.joints] == [j.name for j in given.joints]
    assert [j.channels for j in written.joints] == [j.channels for j in given.joints]
    for a, b in zip(written.joints, given.joints):
        np.testing.assert_array_equal(a.offset, b.offset)
    # The key poses (frames 0, 24, ... of the take) are met.
    motion, _, _ = load_bvh_motion(out)
    truth, _, _ = load_bvh_motion(TAKE)
    keys = [0, 24, 48, 72, 96, 119]
    moving = [j for j in range(truth.skeleton.num_joints)
              if np.ptp(truth.rot_local[:, j].reshape(len(truth.rot_local), -1),
                        axis=0).max() > 1e-3]
    error = np.degrees(geodesic_angle(motion.rot_local[keys][:, moving],
                                      truth.rot_local[keys][:, moving]))
    assert error.max() < 1.0
    report = json.loads(log.read_text())
    assert report["method"] == method
    if method != "interp":
        assert report["iterations"] >= 1
        assert np.all(np.diff(report["objective"]) < 0)


def test_bad_constraint_file_is_one_error_and_no_output(tmp_path):
    bad = tmp_path / "bad.toml"
    text = WALK_KEYS.read_text().replace("../../../recordings/takes/cmu_05_01.bvh", "keys.bvh")
    bad.write_text(text.replace('joint = "RightFoot"', 'joint = "RightFot"'))
    (tmp_path / "keys.bvh").write_bytes(TAKE.read_bytes())
    out = tmp_path / "out.bvh"
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "solve", "--model", str(MODEL),
                           "--skeleton", str(TAKE), "--constraints", str(bad), "--out",
                           str(out)], cwd=REPO_ROOT, capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "RightFot" in lines[0] and str(bad) in lines[0], proc.stderr
    assert not out.exists()


def test_interp_needs_key_frames(tmp_path):
    only_contacts = tmp_path / "c.toml"
    only_contacts.write_text('frames = 30\nfps = 30\n[[contact]]\njoint = "LeftFoot"\n'
                             'start = 0\nend = 10\n')
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "solve", "--model", str(MODEL),
                           "--skeleton", str(TAKE), "--constraints", str(only_contacts),
                           "--out", str(tmp_path / "o.bvh"), "--method", "interp"],
                          cwd=REPO_ROOT, capture_output=True, text=True)
    assert proc.returncode == 2 and "needs [keyframes]" in proc.stderr


def test_solve_uncertainty_csv_is_smallest_at_the_keys(tmp_path):
    out, csv = tmp_path / "out.bvh", tmp_path / "sigma.csv"
    assert main(["solve", "--model", str(MODEL), "--skeleton", str(TAKE), "--constraints",
                 str(WALK_KEYS), "--out", str(out), "--uncertainty", str(csv), "--quiet"]) == 0
    lines = csv.read_text().splitlines()
    assert lines[0] == "frame,joint,sigma_m"
    names = [j.name for j in read_bvh(TAKE).joints]
    rows = [line.split(",") for line in lines[1:]]
    assert len(rows) == 120 * len(names) == read_bvh(out).num_frames * len(names)
    assert [int(r[0]) for r in rows] == [t for t in range(120) for _ in names]
    sigma = np.array([float(r[2]) for r in rows]).reshape(120, len(names))
    assert np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    keys, between = [24, 48, 72, 96], [12, 36, 60, 84]
    assert sigma[keys].mean() < 0.5 * sigma[between].mean(), \
        "a key frame pins the pose; the frames between keys are less certain"


def test_solve_uncertainty_needs_an_objective(tmp_path, capsys):
    assert main(["solve", "--model", str(MODEL), "--skeleton", str(TAKE), "--constraints",
                 str(WALK_KEYS), "--out", str(tmp_path / "o.bvh"), "--method", "interp",
                 "--uncertainty", str(tmp_path / "s.csv")]) == 2
    assert "--uncertainty" in capsys.readouterr().err
    assert not (tmp_path / "o.bvh").exists() and not (tmp_path / "s.csv").exists()
