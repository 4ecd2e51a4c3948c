"""The heads-up display: lines of text drawn onto a rendered image.

Text is drawn with OpenCV (`cv2.putText`, its built-in Hershey vector font) onto the image
read back from the GPU, not by the GPU: no font file, texture atlas or extra dependency, and
the same code serves files and the live view. It costs well under a millisecond for a few
lines, and the text is never hidden by the scene or depth-tested.
"""

from __future__ import annotations

import cv2
import numpy as np

#: Text colour, 8-bit RGB (dark on the light sky).
HUD_TEXT = (20, 24, 32)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
#: Font scale per pixel of image height (0.6 at 720 rows), and the smallest scale used.
_SCALE_PER_ROW = 0.6 / 720
_MIN_SCALE = 0.35


def hud_lines(frame: int | None = None, num_frames: int | None = None,
              fps: float | None = None, time_s: float | None = None,
              solve_ms: float | None = None, lag_ms: float | None = None,
              dropped: int | None = None) -> tuple[str, ...]:
    """The standard HUD text; fields left as None are omitted."""
    first = []
    if frame is not None:
        first.append(f"frame {frame}" + (f"/{num_frames}" if num_frames is not None else ""))
    if time_s is not None:
        first.append(f"{time_s:.2f} s")
    if fps is not None:
        first.append(f"{fps:.0f} fps")
    second = []
    if solve_ms is not None:
        second.append(f"solve {solve_ms:.1f} ms")
    if lag_ms is not None:
        second.append(f"lag {lag_ms:.0f} ms")
    if dropped is not None:
        second.append(f"dropped {dropped}")
    return tuple("   ".join(parts) for parts in (first, second) if parts)


def draw_hud(image: np.ndarray, lines: tuple[str, ...] | list[str]) -> np.ndarray:
    """Draw ``lines`` top-left on ``image`` (H, W, 3) uint8 RGB, in place; returns it."""
    if not lines:
        return image
    height = image.shape[0]
    scale = max(_MIN_SCALE, height * _SCALE_PER_ROW)
    thickness = max(1, round(scale * 2))
    (_, text_h), baseline = cv2.getTextSize("Hg", _FONT, scale, thickness)
    step = text_h + baseline + max(2, text_h // 2)
    x, y = max(4, text_h // 2), max(4, text_h // 2) + text_h
    for line in lines:
        cv2.putText(image, line, (x, y), _FONT, scale, HUD_TEXT, thickness, cv2.LINE_AA)
        y += step
    return image
