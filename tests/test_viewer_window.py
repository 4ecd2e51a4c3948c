"""The window surface and the live viewer on a real X server (Xvfb, started here), and what
both do without a display.

Tests that need a display start their own Xvfb (``apt-get install xvfb``) and skip, saying so,
where the binary is missing (a user's machine); the no-display tests run everywhere. The
window draws with the same scene as the offscreen renderer, so its framebuffer must match an
offscreen render of the same frame (the HUD is composed differently: to a level or so).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import REPO_ROOT
from runtime.display.clip import load_clip
from runtime.display.face_clip import load_face_clip
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import write_c3d
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.display.view import run_view
from solver.errors import InputError
from synthetic import square_face_track
from viewer.context import ContextUnavailable, create_context, open_window
from viewer.controls import Controls
from viewer.hud import hud_lines
from viewer.live_viewer import ViewerSink
from viewer.scene import LAYERS, MESH, SOLVED, Scene
from viewer.xvfb import virtual_display, xvfb_binary

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
CMU41 = REPO_ROOT / "recordings" / "markersets" / "cmu41.toml"
WALK_KEYS = REPO_ROOT / "tests" / "data" / "constraints" / "walk_keys.toml"
SIZE = (320, 240)


@pytest.fixture(scope="module")
def xvfb():
    """A private X display for this module's window tests (DISPLAY set while they run)."""
    if xvfb_binary() is None:
        pytest.skip("no Xvfb binary to give the window tests a display "
                    "(apt-get install xvfb)")
    with virtual_display() as display:
        yield display


@pytest.fixture
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture(scope="module")
def face_c3d(tmp_path_factory):
    """A point motion file: the synthetic square face (`synthetic.square_face_track`)."""
    path = tmp_path_factory.mktemp("face") / "face.c3d"
    write_c3d(path, square_face_track())
    return path


@pytest.fixture(scope="module")
def take():
    motion, _, _ = load_bvh_motion(TAKE)
    return motion


def _frames(motion, count):
    markers = np.full((3, 3), np.nan)
    return [PoseFrame(i, i * 33_333_333, motion.rot_local[i % motion.num_frames],
                      motion.pos_local_m[i % motion.num_frames], np.zeros((3, 3)), markers,
                      solve_ns=1_500_000) for i in range(count)]


def _session(motion):
    return SessionInfo(motion.skeleton, ("A", "B", "C"), 30.0, lag_frames=2)


# --- the window surface ---------------------------------------------------------------------

def _window_and_offscreen(state, camera, grid=True):
    """The same frame drawn into a window on the display and offscreen: both (H, W, 3)."""
    with open_window(SIZE, "test") as window:
        assert window.ctx.version_code >= 330 and window.ctx.extra is window
        assert window.framebuffer_size() == SIZE
        with Scene(window.ctx, SIZE, camera, grid=grid) as scene:
            scene.present(state, window.ctx.screen)
            raw = window.ctx.screen.read(components=3, alignment=1)
            window.swap_buffers()
    shown = np.frombuffer(raw, np.uint8).reshape(SIZE[1], SIZE[0], 3)[::-1]
    ctx = create_context(headless=True)
    try:
        with Scene(ctx, SIZE, camera, grid=grid) as scene:
            offscreen = scene.render(state)
    finally:
        ctx.release()
    return shown, offscreen


def _assert_same_picture(shown, offscreen):
    """Identical but for the HUD's rounding and a few pixels where translucent ghost surfaces
    meet (the window's depth buffer is another format)."""
    difference = np.abs(shown.astype(int) - offscreen)
    assert np.count_nonzero(difference.max(axis=-1) > 2) <= 20
    np.testing.assert_array_less(difference.mean(), 0.05)


def test_the_window_shows_what_the_offscreen_renderer_draws(xvfb):
    clip = load_clip(TAKE, markerset=CMU41, constraints=WALK_KEYS)
    state = clip.state(60, 0, hud_lines(frame=60, num_frames=150, fps=30.0, solve_ms=1.5))
    shown, offscreen = _window_and_offscreen(state, clip.camera(SIZE[0] / SIZE[1]))
    assert len({tuple(c) for c in offscreen.reshape(-1, 3)}) > 50      # a full picture
    _assert_same_picture(shown, offscreen)


def test_the_window_shows_a_face_as_the_offscreen_renderer_draws_it(xvfb, face_c3d):
    clip = load_face_clip(face_c3d)
    state = clip.state(2, hud=hud_lines(frame=2, num_frames=6, fps=30.0))
    shown, offscreen = _window_and_offscreen(state, clip.camera(SIZE[0] / SIZE[1]),
                                             grid=False)
    colours = {tuple(c) for c in shown.reshape(-1, 3)}
    assert {MESH, SOLVED} <= colours
    _assert_same_picture(shown, offscreen)


def test_create_context_with_a_display_makes_a_window(xvfb):
    ctx = create_context(headless=False)
    window = ctx.extra
    try:
        assert ctx.screen is not None and window.framebuffer_size() == (1280, 720)
    finally:
        window.close()


def test_window_events_reach_the_controls(xvfb):
    import glfw

    controls = Controls(camera=load_clip(TAKE).camera(4 / 3))
    yaw = controls.camera.yaw_deg
    with open_window(SIZE, "test", visible=False) as window:
        window.bind(controls)
        handle = window.handle
        window._on_key(handle, glfw.KEY_SPACE, 0, glfw.PRESS, 0)
        window._on_key(handle, glfw.KEY_2, 0, glfw.PRESS, 0)
        window._on_key(handle, glfw.KEY_RIGHT, 0, glfw.REPEAT, 0)
        window._on_key(handle, glfw.KEY_F, 0, glfw.RELEASE, 0)        # releases do nothing
        assert controls.paused and controls.layers == set(LAYERS) - {"residuals"}
        assert controls.take_steps() == 1 and not controls.follow
        window._on_cursor(handle, 100.0, 100.0)                       # no button: no drag
        window._on_button(handle, glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
        window._on_cursor(handle, 110.0, 100.0)
        window._on_button(handle, glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
        window._on_cursor(handle, 200.0, 100.0)
        assert controls.camera.yaw_deg == pytest.approx(yaw - 3.0)
        distance = controls.camera.distance_m
        window._on_scroll(handle, 0.0, 1.0)
        assert controls.camera.distance_m == pytest.approx(0.9 * distance)
        window._on_key(handle, glfw.KEY_ESCAPE, 0, glfw.PRESS, 0)
        assert controls.quit


def test_view_plays_a_face_in_a_window(xvfb, face_c3d):
    stats = run_view(face_c3d, size=SIZE, max_frames=4, quiet=True)
    assert stats["frames_drawn"] == 4 and stats["last_frame"] >= 3
    paused = run_view(face_c3d, size=SIZE, paused=True, max_frames=1, quiet=True)
    assert paused["last_frame"] == 0


def test_view_plays_a_file_in_a_window(xvfb, capsys):
    stats = run_view(TAKE, markerset=CMU41, constraints=WALK_KEYS, size=SIZE, max_frames=4)
    assert stats["frames_drawn"] == 4 and stats["last_frame"] >= 3
    assert "space pause" in capsys.readouterr().out                  # the keys, printed once
    paused = run_view(TAKE, size=SIZE, paused=True, max_frames=1, quiet=True)
    assert paused["last_frame"] == 0


# --- no display -----------------------------------------------------------------------------

def test_view_without_a_display_says_to_render_instead(no_display):
    with pytest.raises(ContextUnavailable, match="no display.*pantomap render"):
        run_view(TAKE)
    with pytest.raises(InputError, match="missing.bvh"):          # bad input is said first
        run_view(REPO_ROOT / "missing.bvh")


def test_view_of_a_face_without_a_display_says_to_render_instead(no_display, face_c3d,
                                                                   tmp_path):
    with pytest.raises(ContextUnavailable, match="no display"):
        run_view(face_c3d)
    with pytest.raises(InputError, match="--constraints: draws over a body motion"):
        run_view(face_c3d, constraints=WALK_KEYS)
    with pytest.raises(InputError, match="not a C3D file"):
        (tmp_path / "fake.c3d").write_bytes(TAKE.read_bytes())          # a BVH renamed
        run_view(tmp_path / "fake.c3d")


def test_a_live_viewer_without_a_display_warns_once_and_goes_on(no_display, take, capsys):
    sink = ViewerSink()
    sink.open(_session(take))
    for frame in _frames(take, 5):
        sink.send(frame)
    sink.close()
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "no display for the live viewer" in err
    assert sink.stats == {"frames_sent": 0}


def test_a_live_viewer_whose_process_cannot_start_warns_and_goes_on(monkeypatch, take,
                                                                   capsys):
    def refuse(self, session):
        raise RuntimeError("no processes today")          # as spawn refuses a bad __main__
    monkeypatch.setenv("DISPLAY", ":9873")
    monkeypatch.setattr(ViewerSink, "_start", refuse)
    sink = ViewerSink()
    sink.open(_session(take))
    sink.send(_frames(take, 1)[0])
    sink.close()
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "no processes today" in err


def test_a_live_viewer_that_cannot_open_its_window_warns_and_goes_on(monkeypatch, take,
                                                                    capsys):
    pytest.importorskip("glfw")
    monkeypatch.setenv("DISPLAY", ":9873")                    # no server there
    sink = ViewerSink(size=SIZE)
    sink.open(_session(take))
    assert not sink.wait_ready(30.0)
    for frame in _frames(take, 5):
        sink.send(frame)
    sink.close()
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "cannot start" in err and ":9873" in err


# --- the live viewer ------------------------------------------------------------------------

def test_live_frames_arrive_and_are_drawn(xvfb, take):
    sink = ViewerSink(size=SIZE)
    sink.open(_session(take))
    assert sink.wait_ready(30.0)
    for frame in _frames(take, 20):
        sink.send(frame)
        time.sleep(0.02)
    sink.close()
    stats = sink.stats
    assert stats["frames_sent"] == 20 and stats["frames_taken"] >= 2
    assert stats["frames_taken"] + stats["frames_superseded"] == 20
    assert stats["frames_drawn"] >= 2 and stats["last_index"] == 19     # the last one shown
    assert stats["non_sky_pixels"] > 300                                  # a body and a HUD
    sink.send(_frames(take, 1)[0])                                        # closed: a no-op


def test_live_send_never_blocks(xvfb, take):
    frames = _frames(take, 100)
    sink = ViewerSink(size=SIZE)
    sink.open(_session(take))
    try:
        assert sink.wait_ready(30.0)
        start = time.perf_counter()
        for k in range(1000):
            sink.send(frames[k % 100])
        elapsed = time.perf_counter() - start
    finally:
        sink.close()
    # A correctness bound of the non-blocking design (a blocking put would wait on the
    # window's drawing, tens of ms a frame), not a performance target.
    assert elapsed < 1.0
    assert sink.stats["frames_sent"] == 1000 and sink.stats["frames_superseded"] > 0



def test_a_live_viewer_that_dies_is_noticed_and_the_loop_goes_on(xvfb, take, capsys):
    sink = ViewerSink(size=SIZE)
    sink.open(_session(take))
    assert sink.wait_ready(30.0)
    sink._process.kill()                                  # as a crash would
    sink._process.join(10.0)
    for frame in _frames(take, 64):
        sink.send(frame)
    sink.close()
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "ended unexpectedly" in err
    assert sink.stats["frames_sent"] < 64                  # it stopped sending
