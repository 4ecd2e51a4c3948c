"""The one place that creates an OpenGL context for the viewer.

Headless (no ``DISPLAY``/``WAYLAND_DISPLAY``, or asked for) means an EGL standalone context:
it draws into offscreen framebuffers only, works on a server with Mesa's llvmpipe and needs no
window system. A window-capable context is the live viewer's; its surface (glfw) is added in
`_window_context` and is not available yet.
"""

from __future__ import annotations

import os

import moderngl

#: The OpenGL version the viewer's shaders are written for (``#version 330``).
REQUIRED_GL_VERSION = 330


def has_display() -> bool:
    """True when a window system is reachable (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def create_context(headless: bool | None = None) -> moderngl.Context:
    """A moderngl context for the viewer.

    headless : True for an offscreen EGL context, False for one attached to a window, None to
        choose: headless exactly when there is no display (`has_display`).
    Raises RuntimeError with what to install or change when the context cannot be created.
    """
    if headless is None:
        headless = not has_display()
    return _egl_context() if headless else _window_context()


class ContextUnavailable(RuntimeError):
    """No OpenGL context of the kind asked for can be made on this machine."""


def _egl_context() -> moderngl.Context:
    try:
        return moderngl.create_context(standalone=True, backend="egl",
                                       require=REQUIRED_GL_VERSION)
    except Exception as exc:  # noqa: BLE001 - glcontext raises bare Exception subclasses
        raise ContextUnavailable(
            f"cannot create a headless OpenGL {REQUIRED_GL_VERSION // 100}."
            f"{REQUIRED_GL_VERSION % 100 // 10} context through EGL ({exc}); install the EGL "
            "and Mesa drivers (Debian/Ubuntu: apt-get install libegl1 libgl1 libgl1-mesa-dri)"
        ) from exc


def _window_context() -> moderngl.Context:
    """A context made current on a window. The window surface (glfw) belongs to the live
    viewer, which is not written yet; until then this explains what is missing."""
    try:
        import glfw  # noqa: F401 - only its presence is checked for now
    except ImportError:
        raise ContextUnavailable("a window needs the glfw package, which is not installed; render "
                           "offscreen instead (create_context(headless=True), or unset "
                           "DISPLAY)") from None
    raise ContextUnavailable("window contexts are not implemented yet (the live viewer adds them); "
                       "use create_context(headless=True)")
