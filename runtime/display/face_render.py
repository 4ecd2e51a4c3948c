"""`pantomap render POINTS.c3d --out face.png`: draw a point motion (a solved face) as points
and a triangulated marker mesh (`runtime.display.face_mesh`), front view, with matplotlib (no GPU
needed). The file is read and its mesh built as the viewer does (`runtime.display.face_clip`); the
view limits frame every drawn frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.display.face_clip import mesh_triangles, read_point_motion
from solver.errors import InputError
from solver.files import atomic_write


def run_face_render(c3d_path: Path, out: Path, frame: int | None = None,
                    frames: str | None = None, sheet: int | None = None,
                    size=(1280, 720), quiet: bool = False, up: str | None = None) -> None:
    """One frame (``frame``, default 0) or a contact sheet of ``sheet`` frames to a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from runtime.display.render import parse_frames

    if Path(out).suffix.lower() != ".png":
        raise InputError(out, "a point motion renders to .png")
    track = read_point_motion(c3d_path, up)
    points = track.positions_world_m                                # (T, P, 3)
    span = parse_frames(frames, track.num_frames, c3d_path)
    if sheet is not None:
        if sheet < 1:
            raise InputError("--sheet", f"must be at least 1, got {sheet}")
        chosen = np.linspace(span.start, span.stop - 1, sheet).round().astype(int)
    else:
        chosen = np.array([0 if frame is None else frame])
        if not 0 <= chosen[0] < track.num_frames:
            raise InputError(c3d_path, f"frame {chosen[0]} is outside 0..{track.num_frames - 1}")
    triangles = mesh_triangles(track)
    shown = points[chosen][..., :2]
    lo, hi = np.nanmin(shown, axis=(0, 1)), np.nanmax(shown, axis=(0, 1))
    pad = 0.1 * max(float(np.max(hi - lo)), 1e-3)
    width, height = size
    fig, axes = plt.subplots(1, len(chosen), figsize=(width * len(chosen) / 100, height / 100),
                             squeeze=False)
    for ax, f in zip(axes[0], chosen):
        xy = points[f, :, :2]
        ok = np.all(np.isfinite(xy[triangles]), axis=(1, 2))
        ax.triplot(xy[:, 0], xy[:, 1], triangles[ok], color="0.6", linewidth=0.8)
        ax.plot(xy[:, 0], xy[:, 1], "o", color="tab:red", markersize=4)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_title(f"frame {f} ({f / track.fps:.2f} s)")
        ax.set_axis_off()
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
    plt.close(fig)
    if not quiet:
        print(f"wrote {out}: {len(chosen)} frame(s) of {track.num_markers} points")
