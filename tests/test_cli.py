"""The command line end to end on the bundled data: train, crossval, convert, demo, and one
clear error for bad input."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from runtime.cli import main
from runtime.offline.dataset import collect_motion_files, subject_of, training_digest
from runtime.formats.bvh import load_bvh_motion, read_bvh
from solver.kinematics import forward_kinematics
from solver.model_file import load_model

from conftest import REPO_ROOT

BUNDLED = REPO_ROOT / "recordings" / "mocap"
DEFAULT_MODEL = REPO_ROOT / "runtime" / "data" / "default_model.npz"


def test_subject_rule():
    assert subject_of(Path("walk/cmu_131_09.bvh")) == "cmu_131"
    assert subject_of(Path("hdm05_bd_hopBothLegs1hops_001.bvh")) == "hdm05_bd"
    assert subject_of(Path("x/cmu_131_09.amc"), Path("y/cmu_131.asf")) == "cmu_131"
    assert subject_of(Path("take.bvh")) == "take"


def test_folders_skip_amc_twins_of_bvh(tmp_path):
    for name in ("a_1_01.bvh", "a_1_01.amc", "a_1_02.amc", "notes.txt"):
        (tmp_path / name).write_text("")
    assert [p.name for p in collect_motion_files([tmp_path])] == ["a_1_01.bvh", "a_1_02.amc"]


def test_train_writes_a_model_that_loads(tmp_path, capsys):
    out = tmp_path / "walk.npz"
    assert main(["train", str(BUNDLED / "walk"), "--out", str(out), "--order", "2",
                 "--controls", "3", "--components", "2", "--quiet"]) == 0
    model = load_model(out)
    assert model.dynamics.order == 2 and model.num_controls == 3
    assert model.control_prior.num_components == 2
    assert model.training["subjects"] == ["cmu_131", "hdm05_bd", "hdm05_bk", "hdm05_dg"]
    assert "dx=" in capsys.readouterr().out


def test_train_ridge_target_random_walk_keeps_the_pose(tmp_path):
    out = tmp_path / "walk.npz"
    assert main(["train", str(BUNDLED / "walk"), "--out", str(out), "--order", "2",
                 "--components", "1", "--ridge", "1e7", "--ridge-target", "random-walk",
                 "--quiet"]) == 0
    model = load_model(out)
    a1, a2 = model.dynamics.transition
    np.testing.assert_allclose(a1, np.eye(len(a1)), atol=1e-3)
    np.testing.assert_allclose(a2, 0.0, atol=1e-3)
    assert model.training["settings"]["ridge_target"] == "random-walk"


def test_crossval_json_and_plot(tmp_path):
    report_path, plot = tmp_path / "cv.json", tmp_path / "cv.png"
    data = [str(BUNDLED / "walk" / name) for name in
            ("hdm05_bd_sneak2StepsLStart_001.bvh", "hdm05_bk_sneak2StepsLStart_004.bvh",
             "hdm05_dg_sneak2StepsLStart_007.bvh")]
    assert main(["crossval", *data, "--json", str(report_path), "--plot", str(plot),
                 "--orders", "1-2", "--states", "6", "--quiet"]) == 0
    report = json.loads(report_path.read_text())
    assert report["dx"] == 6
    assert {(r["order"], r["controls"]) for r in report["results"]} == {
        (m, du) for m in (1, 2) for du in range(7)}
    for r in report["results"]:
        assert set(r) == {"order", "controls", "error_deg", "error_cm"}
        assert np.isfinite(r["error_deg"]) and r["error_deg"] > 0
    # All controls restore the whole innovation: only the PCA truncation is left, the same
    # for every order, and less than with no controls.
    full = [r["error_deg"] for r in report["results"] if r["controls"] == 6]
    none = [r["error_deg"] for r in report["results"] if r["controls"] == 0]
    np.testing.assert_allclose(full[0], full[1], rtol=1e-9)
    assert full[0] < min(none)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bundled_default_model_is_built_from_the_bundled_data():
    model = load_model(DEFAULT_MODEL)
    files = collect_motion_files([BUNDLED])
    rebuild = "rebuild it: pantomap train recordings/mocap --out runtime/data/default_model.npz"
    assert model.training["digest_sha256"] == training_digest(sorted(files)), rebuild
    assert "cmu_05" not in model.training["subjects"]     # the held-out take's subject


def test_convert_amc_matches_the_shared_bvh(tmp_path, mocap_dir):
    amc = mocap_dir / "body" / "cmu31" / "walk" / "hdm05_bd_sneak2StepsLStart_001.amc"
    out = tmp_path / "out.bvh"
    assert main(["convert", str(amc), "--out", str(out)]) == 0
    ours, _, _ = load_bvh_motion(out)
    theirs, _, _ = load_bvh_motion(amc.with_suffix(".bvh"))
    _, p0 = forward_kinematics(ours.skeleton.parents, ours.rot_local, ours.pos_local_m)
    _, p1 = forward_kinematics(theirs.skeleton.parents, theirs.rot_local, theirs.pos_local_m)
    np.testing.assert_allclose(p0, p1, atol=1e-5)       # metres; the shared BVH has 4 decimals
    assert ours.skeleton.names == theirs.skeleton.names


@pytest.mark.parametrize("argv, words", [
    (["train", "nowhere/", "--out", "m.npz"], "nowhere: no such file or folder"),
    (["train", "README.md", "--out", "m.npz"], "not a motion file"),
    (["train", "recordings/mocap/walk", "--out", "m.npz", "--fps", "-3"], "--fps"),
    (["convert", "README.md", "--out", "x.bvh"], "expected an .amc file"),
    (["view", "missing_face.c3d"], "missing_face.c3d: no such file"),
    (["view", "face.c3d", "--constraints", "c.toml"], "--constraints: draws over a body motion"),
    (["render", "missing_face.csv", "--out", "f.png"], "missing_face.csv: no such file"),
])
def test_bad_input_is_one_line_and_exit_2(argv, words, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", *argv], cwd=REPO_ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pantomap: error:"), proc.stderr
    assert words in lines[0]


def test_broken_bvh_in_training_data_names_file_and_line(tmp_path):
    good = (BUNDLED / "walk" / "hdm05_bd_sneak2StepsLStart_001.bvh").read_text()
    lines = good.splitlines()
    lines[-3] = lines[-3] + " 1.0"          # one value too many on a frame line
    bad = tmp_path / "hdm05_bd_broken_001.bvh"
    bad.write_text("\n".join(lines) + "\n")
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "train", str(bad), "--out",
                           str(tmp_path / "m.npz"), "--quiet"], cwd=REPO_ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert f"{bad}:line {len(lines) - 2}:" in proc.stderr
    assert not (tmp_path / "m.npz").exists()


def test_demo_runs_live_on_the_bundled_default(tmp_path):
    import socket
    import threading
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bundles = []
    try:
        receiver.bind(("127.0.0.1", 39539))             # the demo's VMC destination
    except OSError:
        receiver.close()
        receiver = None                                 # the port is taken: check the rest
    else:
        receiver.settimeout(0.2)

        def receive():
            while receiver.fileno() >= 0:
                try:
                    bundles.append(receiver.recv(65536))
                except socket.timeout:
                    continue
                except OSError:
                    return
        threading.Thread(target=receive, daemon=True).start()
    try:
        proc = subprocess.run([sys.executable, "-m", "runtime.cli", "demo", "--out-dir",
                               str(tmp_path), "--quiet"], cwd=REPO_ROOT, capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        stats = json.loads((tmp_path / "live_stats.json").read_text())
        # real-time replay: a loaded machine may drop a late frame, and says so
        solved = stats["frames_out"]
        assert stats["frames_in"] == 150 and solved + stats["dropped_late"] == 150
        assert solved >= 140
        assert f"{solved} of 150 frames solved" in proc.stdout
        assert f"{solved} VMC bundles sent" in proc.stdout
        assert read_bvh(tmp_path / "live.bvh").num_frames == solved
        if receiver is not None:
            time.sleep(0.5)
            assert len(bundles) == solved
            assert all(b.startswith(b"#bundle") for b in bundles)
    finally:
        if receiver is not None:
            receiver.close()


def test_demo_with_training(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "demo", "--train", "--out-dir",
                           str(tmp_path), "--quiet"], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "held-out take (cmu_05_01.bvh" in proc.stdout
    report = json.loads((tmp_path / "crossval.json").read_text())
    assert {r["order"] for r in report["results"]} == {3}
    load_model(tmp_path / "default_model.npz")


def test_repair_bvh_command(tmp_path):
    take = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
    torn = tmp_path / "torn.bvh"
    text = take.read_text()
    torn.write_text(text[:len(text) - 40])               # a partial last frame line
    assert main(["repair-bvh", str(torn)]) == 0
    assert read_bvh(torn).num_frames == read_bvh(take).num_frames - 1
