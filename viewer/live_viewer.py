"""`pantomap live --viewer`: the live character in a window drawn by a process of its own.

`ViewerSink` is a sink like those of ``runtime/sinks`` (``open(session)``, ``send(frame)``,
``close()``; ``send`` never raises and never blocks). The window runs in a child process
(multiprocessing, spawn), so drawing never takes the solver's interpreter lock or core. The
sink copies each frame into a `viewer.mailbox.FrameMailbox`, a bounded queue of one where the
newest frame wins: a frame the window has not taken yet is replaced (it is "superseded"), and
the window shows the newest frame each time it draws. Only plain data crosses: numbers and
float arrays in shared memory, never GL objects; a pipe carries the child's few messages.

The child runs at the lowest priority (niceness `CHILD_NICE`) and keeps Mesa's software
rasteriser to one thread (``LP_NUM_THREADS=1`` unless set), so on a small machine the solve
keeps its core; on a machine with no CPU to spare, the window is what slows down.

A viewer that cannot start (no display, no glfw, no OpenGL 3.3) warns once on stderr and its
``send`` becomes a no-op; the live loop goes on. So it does when the user closes the window.

The window has the keys of `viewer.controls` (step keys do nothing live; space freezes the
picture while frames keep arriving). Follow mode is on at the start. The HUD shows the source
frame index, the rate solved frames arrive at, the solve time of the frame shown, its lag (the
configured fixed lag plus its time in transit to the window) and the source frames the live
loop dropped (gaps in the frame index).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections import deque

import numpy as np

from runtime.types.pose_frame import PoseFrame, SessionInfo
from viewer.context import has_display
from viewer.mailbox import FrameMailbox, MailItem

#: Niceness added to the viewer process (19: the lowest priority).
CHILD_NICE = 19
#: Seconds `close` waits for the window process to finish before terminating it.
CLOSE_TIMEOUT_S = 10.0
#: How much root trail the live view draws, seconds.
TRAIL_S = 1.0
#: Values of the shared word the child sets after each message, so that `ViewerSink.send`
#: looks at the pipe only when there is news (a memory read, where a poll is a system call).
STARTING, READY, ENDED = 0, 1, 2
#: Every so many frames `ViewerSink.send` also checks that the child has not died unannounced.
LIVENESS_EVERY = 32


def _warn(message: str) -> None:
    print(f"pantomap: warning: {message}", file=sys.stderr, flush=True)


class ViewerSink:
    """Shows the solved frames sent to it in a window drawn by a separate process.

    size : the window's (width, height); title : its title; max_fps : the most frames per
    second the window draws. After `close`, ``stats`` holds what happened: frames_sent, and
    from the window process (when it ran) frames_taken (frames it took to show),
    frames_superseded (replaced before it took them), frames_drawn, last_index (the source
    index of the last frame drawn) and non_sky_pixels (in that last frame: how much of the
    window it covered).
    """

    def __init__(self, size: tuple[int, int] = (1280, 720), title: str = "pantomap live",
                 max_fps: float = 60.0):
        self.size, self.title, self.max_fps = (int(size[0]), int(size[1])), title, max_fps
        self.name = "viewer"                          # how the live loop's reports name it
        self.stats: dict = {}
        self._mailbox = self._process = self._stop = self._conn = self._state = None
        self._sent = self._dropped = 0
        self._last_index = None
        self._seen_state = STARTING
        self._ready = self._warned = False

    # --- the sink protocol ---------------------------------------------------------------------
    def open(self, session: SessionInfo) -> None:
        """Start the window process (returns at once; the window appears when it is up)."""
        if not has_display():
            self._give_up("no display for the live viewer (DISPLAY and WAYLAND_DISPLAY are "
                          "unset); the live loop goes on without it")
            return
        try:
            self._start(session)
        except Exception as exc:  # noqa: BLE001 - a viewer must not stop the live loop
            self._process = None
            self._close_conn()
            self._give_up(f"the live viewer cannot start ({exc}); the live loop goes on "
                          "without it")

    def _start(self, session: SessionInfo) -> None:
        spawn = multiprocessing.get_context("spawn")
        skeleton = session.skeleton
        self._mailbox = FrameMailbox(spawn, skeleton.num_joints, len(session.marker_names))
        self._stop = spawn.Event()
        self._state = spawn.RawValue("i", STARTING)
        self._conn, child_conn = spawn.Pipe(duplex=False)
        config = {"size": self.size, "title": self.title, "max_fps": float(self.max_fps),
                  "parents": np.asarray(skeleton.parents), "fps": float(session.fps),
                  "end_sites_m": np.asarray(skeleton.end_sites_m),
                  "lag_frames": int(session.lag_frames), "parent_pid": os.getpid()}
        self._process = spawn.Process(target=_window_process, name="pantomap-viewer",
                                      args=(config, self._mailbox, self._stop, self._state,
                                            child_conn),
                                      daemon=True)
        try:
            self._process.start()
        finally:
            child_conn.close()

    def send(self, frame: PoseFrame) -> None:
        """Hand ``frame`` to the window without waiting; never raises."""
        if self._mailbox is None:
            return
        try:
            if self._state.value != self._seen_state or (
                    self._sent % LIVENESS_EVERY == 0 and not self._process.is_alive()):
                self._seen_state = self._state.value
                self._read_messages()
                if self._mailbox is None:
                    return
            index = int(frame.index)
            if self._last_index is not None and index > self._last_index + 1:
                self._dropped += index - self._last_index - 1
            self._last_index = index
            self._mailbox.put(index, int(frame.solve_ns), time.monotonic_ns(), self._dropped,
                              frame.rot_local, frame.pos_local_m, frame.markers_solved_m,
                              frame.markers_observed_m)
            self._sent += 1
        except Exception as exc:  # noqa: BLE001 - a sink must not break the live loop
            self._give_up(f"the live viewer failed ({exc}); the live loop goes on without it")

    def close(self) -> None:
        """Ask the window to show the last frame and close; wait for it (up to
        `CLOSE_TIMEOUT_S`), then collect ``stats``."""
        self.stats["frames_sent"] = self._sent
        if self._process is None:
            return
        self._stop.set()
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        while self._conn is not None and time.monotonic() < deadline and (
                self._process.is_alive() or self._conn.poll()):
            if self._conn.poll(0.05):
                self._read_messages()
        self._process.join(max(0.0, deadline - time.monotonic()))
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(1.0)
        self._close_conn()
        self._mailbox = self._process = None

    # --- helpers -----------------------------------------------------------------------------
    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """Block until the window is up (True) or has failed or closed (False)."""
        deadline = time.monotonic() + timeout_s
        while not self._ready and self._conn is not None and time.monotonic() < deadline:
            if self._conn.poll(0.05):
                self._read_messages()
        return self._ready and self._mailbox is not None

    def _read_messages(self) -> None:
        """Handle the child's messages; the connection closes at the child's end of file."""
        try:
            while self._conn is not None and self._conn.poll():
                kind, payload = self._conn.recv()
                if kind == "ready":
                    self._ready = True
                elif kind == "failed":
                    self._give_up(f"the live viewer cannot start: {payload}; the live loop "
                                  "goes on without it")
                elif kind == "closed":
                    self.stats.update(payload)
                    if not self._stop.is_set():
                        print("pantomap: the viewer window was closed; the live loop goes on",
                              file=sys.stderr, flush=True)
                    self._mailbox = None
        except (EOFError, OSError):
            if self._mailbox is not None and not self._stop.is_set():
                self._give_up("the live viewer's process ended unexpectedly (see its error "
                              "above); the live loop goes on without it")
            self._close_conn()

    def _give_up(self, message: str) -> None:
        if not self._warned:
            _warn(message)
            self._warned = True
        self._mailbox = None

    def _close_conn(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> "ViewerSink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- the window process ------------------------------------------------------------------------

def _window_process(config: dict, mailbox: FrameMailbox, stop, state, conn) -> None:
    """The child's main: open the window, show frames until told to stop, report; ``state``
    changes after each message."""
    os.environ.setdefault("LP_NUM_THREADS", "1")
    try:
        os.nice(CHILD_NICE)
    except (AttributeError, OSError):                    # not on this system
        pass
    from viewer.context import ContextUnavailable, open_window

    try:
        window = open_window(config["size"], config["title"])
    except ContextUnavailable as exc:
        conn.send(("failed", str(exc)))
        state.value = ENDED                               # after the message: it is there
        return
    try:
        conn.send(("ready", window.ctx.info["GL_RENDERER"]))
        state.value = READY
        conn.send(("closed", _show(window, config, mailbox, stop)))
    finally:
        state.value = ENDED
        window.close()
        conn.close()


def _show(window, config: dict, mailbox: FrameMailbox, stop) -> dict:
    from viewer.app import run_window
    from viewer.body import point_tree_parents, pose_points
    from viewer.camera import OrbitCamera, frame_box
    from viewer.controls import KEY_HELP, Controls
    from viewer.hud import hud_lines
    from viewer.scene import GRID, SKY, FrameState, Scene

    print(KEY_HELP, flush=True)
    parents, ends, fps = config["parents"], config["end_sites_m"], config["fps"]
    tree = point_tree_parents(parents, ends)
    trail = deque(maxlen=max(2, int(round(TRAIL_S * fps))))
    arrivals = deque(maxlen=30)                       # (time, seq) of the frames taken
    seen = {"seq": 0, "taken": 0, "index": None}
    width, height = window.framebuffer_size()
    controls = Controls(camera=OrbitCamera(yaw_deg=60.0), follow=True)
    window.bind(controls)

    def take() -> MailItem | None:
        item = mailbox.take(seen["seq"])
        if item is not None:
            seen["seq"] = item.seq
            seen["taken"] += 1
            arrivals.append((time.monotonic(), item.seq))
        return item

    def state_of(item: MailItem) -> FrameState:
        points = pose_points(parents, ends, item.rot_local, item.pos_local_m)
        if seen["index"] is None:                         # frame the first pose
            lo, hi = points.min(axis=0), points.max(axis=0)
            lo[1], hi[1] = min(lo[1], 0.0), max(hi[1], 0.0)
            controls.camera = controls.home = frame_box(lo, hi, width / max(height, 1),
                                                        margin=1.6)
        seen["index"] = item.index
        trail.append(points[0])
        (t0, s0), (t1, s1) = arrivals[0], arrivals[-1]
        rate = (s1 - s0) / (t1 - t0) if t1 > t0 else None
        lag_ms = 1e3 * config["lag_frames"] / fps + (time.monotonic_ns() - item.sent_ns) / 1e6
        return FrameState(points, tree, item.markers_observed_m, item.markers_solved_m,
                          np.array(trail),
                          hud_lines(frame=item.index, fps=rate, solve_ms=item.solve_ns / 1e6,
                                    lag_ms=lag_ms, dropped=item.dropped))

    def source(controls, display_fps):
        controls.take_steps()                             # no history to step through live
        if controls.paused:
            return None
        item = take()
        return None if item is None else state_of(item)

    parent_pid = config["parent_pid"]
    with Scene(window.ctx, (width, height), controls.camera) as scene:
        stats = run_window(window, scene, controls, source, max_fps=config["max_fps"],
                           stop=lambda: stop.is_set() or os.getppid() != parent_pid)
        last, drawn = stats.last_state, stats.frames_drawn
        item = take() if stop.is_set() else None          # show the last frame sent
        if item is not None:
            last = state_of(item)
            scene.present(last, window.ctx.screen)
            window.swap_buffers()
            drawn += 1
        pixels = 0
        if last is not None:                              # draw it again to read it back
            scene.present(last, window.ctx.screen)
            w, h = scene.size
            image = np.frombuffer(window.ctx.screen.read(components=3, alignment=1),
                                  np.uint8).reshape(h, w, 3)
            pixels = int(np.sum(np.any(image != SKY, axis=-1) & np.any(image != GRID,
                                                                       axis=-1)))
    return {"frames_taken": seen["taken"], "frames_superseded": seen["seq"] - seen["taken"],
            "frames_drawn": drawn, "last_index": seen["index"] if last is not None else None,
            "non_sky_pixels": pixels}
