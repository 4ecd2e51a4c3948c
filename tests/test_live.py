"""`pantomap live` on a replayed track: one pose per frame, markers followed, occlusions and
bad timestamps handled, statistics written. (The per-frame speed target is a benchmark.)"""

import json

import numpy as np
import pytest

from runtime.cli import main
from runtime.formats.bvh import load_bvh_motion, read_bvh
from runtime.formats.track import write_track
from solver.conventions import NS_PER_S
from solver.kinematics import forward_kinematics

from conftest import MODEL, REPO_ROOT, SIX_JOINTS, TAKE, six_marker_take

SIX = REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml"
FRAMES = 45


@pytest.fixture(scope="module")
def take():
    truth, pos, _, markers = six_marker_take(FRAMES)
    return truth, pos, markers


def run(tmp_path, markers, timestamps_ns, extra=()):
    track = tmp_path / "take.npz"
    write_track(track, SIX_JOINTS, timestamps_ns, markers, 30.0)
    out, stats = tmp_path / "out.bvh", tmp_path / "stats.json"
    assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers", str(SIX),
                 "--source", f"replay:{track}", "--record", str(out), "--stats", str(stats),
                 "--quiet", *extra]) == 0
    return out, json.loads(stats.read_text())


def test_live_follows_six_markers(tmp_path, take):
    truth, pos, markers = take
    stamps = (np.arange(FRAMES) * NS_PER_S // 30).astype(np.int64)
    out, stats = run(tmp_path, markers, stamps, ["--window", "15", "--iterations", "2"])
    assert stats["frames_in"] == FRAMES and stats["frames_out"] == FRAMES
    assert stats["dropped"] == 0
    assert set(stats["solve_ms"]) == {"p50", "p90", "p99", "max"}
    assert set(stats["latency_ms"]) == {"p50", "p99"}
    written = read_bvh(out)
    assert written.num_frames == FRAMES
    np.testing.assert_allclose(1.0 / written.frame_time_s, 30.0)
    motion, _, _ = load_bvh_motion(out)
    skel = motion.skeleton
    _, solved = forward_kinematics(skel.parents, motion.rot_local, motion.pos_local_m)
    joints = [skel.index(n) for n in SIX_JOINTS]
    marker_error = np.linalg.norm(solved[:, joints] - markers, axis=-1)
    assert marker_error.mean() < 0.01                      # markers met to 1 cm (0.3 cm seen)
    assert np.linalg.norm(solved - pos, axis=-1).mean() < 0.04     # 2.8 cm seen
    # --stats' marker residuals: the recorded body's markers from the observed, per marker
    residual = stats["marker_residual"]
    assert set(residual["per_marker_cm"]) == set(SIX_JOINTS)
    assert residual["overall_cm"]["count"] == np.isfinite(markers[..., 0]).sum()
    np.testing.assert_allclose(residual["overall_cm"]["p50"],
                               100 * np.median(marker_error), rtol=0.05, atol=0.01)


def test_a_lagged_recording_lines_up_with_its_input(tmp_path, take):
    """``--lag 3``: every input frame is recorded once, as its own pose (the last three when
    the take ends), not three frames late."""
    truth, pos, markers = take
    stamps = (np.arange(FRAMES) * NS_PER_S // 30).astype(np.int64)
    out, stats = run(tmp_path, markers, stamps, ["--window", "4", "--lag", "3"])
    assert stats["frames_in"] == FRAMES and stats["frames_out"] == FRAMES
    motion, _, _ = load_bvh_motion(out)
    assert motion.num_frames == FRAMES
    _, solved = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                   motion.pos_local_m)
    error = np.linalg.norm(solved - pos, axis=-1).mean()
    assert error < 0.04
    assert error < 0.5 * np.linalg.norm(solved[3:] - pos[:-3], axis=-1).mean()


def test_live_drops_bad_timestamps_and_carries_occlusions(tmp_path, take):
    truth, pos, markers = take
    stamps = (np.arange(FRAMES) * NS_PER_S // 30).astype(np.int64)
    stamps[20] = stamps[19]                                # duplicate
    stamps[30] = stamps[10]                                # out of order
    hidden = markers.copy()
    hidden[25:35, 2] = np.nan                              # the left hand occluded
    out, stats = run(tmp_path, hidden, stamps, ["--window", "15", "--iterations", "2"])
    assert stats["dropped"] == 2 and stats["frames_out"] == FRAMES - 2
    motion, _, _ = load_bvh_motion(out)
    assert motion.num_frames == FRAMES - 2
    assert np.all(np.isfinite(motion.rot_local))


def test_live_rejects_a_lag_beyond_the_window(tmp_path, take, capsys):
    _, _, markers = take
    stamps = (np.arange(FRAMES) * NS_PER_S // 30).astype(np.int64)
    track = tmp_path / "t.npz"
    write_track(track, SIX_JOINTS, stamps, markers, 30.0)
    code = main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers", str(SIX),
                 "--source", f"replay:{track}", "--window", "10", "--lag", "12"])
    assert code == 2
    assert "lag 12 needs a window of at least 13 frames, got 10" in capsys.readouterr().err


def test_a_faster_source_is_decimated_and_an_odd_rate_refused(tmp_path, take, capsys):
    _, _, markers = take
    fast = tmp_path / "fast.npz"
    stamps = (np.arange(FRAMES) * NS_PER_S // 60).astype(np.int64)
    write_track(fast, SIX_JOINTS, stamps, markers, 60.0)
    stats = tmp_path / "s.json"
    assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers", str(SIX),
                 "--source", f"replay:{fast}", "--stats", str(stats), "--quiet"]) == 0
    assert json.loads(stats.read_text())["frames_out"] == (FRAMES + 1) // 2
    odd = tmp_path / "odd.npz"
    write_track(odd, SIX_JOINTS, (np.arange(FRAMES) * NS_PER_S // 45).astype(np.int64), markers,
                45.0)
    assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers", str(SIX),
                 "--source", f"replay:{odd}"]) == 2
    assert "runs at 45 fps and the model at 30 fps" in capsys.readouterr().err


def test_uncertainty_csv_has_a_row_per_output_frame_and_joint(tmp_path, take):
    truth, pos, markers = take
    stamps = (np.arange(FRAMES) * NS_PER_S // 30).astype(np.int64)
    csv = tmp_path / "sigma.csv"
    out, _ = run(tmp_path, markers, stamps, ["--uncertainty", str(csv), "--lag", "2"])
    lines = csv.read_text().splitlines()
    assert lines[0] == "frame,joint,sigma_m"
    rows = [line.split(",") for line in lines[1:]]
    names = truth.skeleton.names
    assert len(rows) == FRAMES * len(names) == read_bvh(out).num_frames * len(names)
    assert [int(r[0]) for r in rows] == [f for f in range(FRAMES) for _ in names]
    assert [r[1] for r in rows[:len(names)]] == list(names)
    sigma = np.array([float(r[2]) for r in rows]).reshape(FRAMES, len(names))
    assert np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    marked = [names.index(n) for n in SIX_JOINTS]
    others = [j for j in range(len(names)) if j not in marked]
    settled = slice(15, None)                        # the markers' noise measured by then
    pinned, free = (sigma[settled][:, js].mean(axis=1) for js in (marked, others))
    assert np.all(pinned < free), "the joints the markers pin are the surest"
