"""MuJoCo's interactive (passive) viewer on a running simulation, opened fast or not at all.

``mujoco.viewer.launch_passive`` runs GLFW on a thread of its own; where GLFW cannot start
(no display) that thread dies and the call waits for it forever, so :func:`check_display`
tries GLFW in the calling thread first and the launch itself is bounded by OPEN_TIMEOUT.
The viewer draws through GLFW whatever ``MUJOCO_GL`` says: the env's offscreen cameras keep
their EGL (or OSMesa) context beside the window.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Callable

import mujoco

from nvs_envs.errors import ViewerUnavailableError

OPEN_TIMEOUT = 30.0  # seconds the viewer thread may take to hand back its window
CLOSE_TIMEOUT = 5.0  # seconds close() waits for the window's thread to finish
_FIX = ("run on a machine with a display (DISPLAY or WAYLAND_DISPLAY set), or under a virtual one: "
        "xvfb-run -a -s '-screen 0 1280x1024x24' <command>")


def check_display() -> None:
    """ViewerUnavailableError, naming the fix, unless GLFW can open windows here."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerUnavailableError(f"the viewer needs a display and none is set; {_FIX}")
    try:
        import glfw
    except ImportError as exc:
        raise ViewerUnavailableError(f"the viewer needs the glfw package ({exc}); pip install glfw") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw warns with its own message; the error below says what to do
        ok = glfw.init()
    if not ok:
        raise ViewerUnavailableError(f"GLFW could not connect to the display {os.environ.get('DISPLAY')!r}; {_FIX}")


class Viewer:
    """A passive viewer window on ``model``/``data``; :meth:`sync` shows the current state.

    ``fps`` paces :meth:`sync` to real time (None: as fast as the caller steps). With
    ``perturb=False`` the forces a mouse drag applies are dropped at each sync, so that what
    happens is what the actions did (a recording stays replayable). ``key_callback`` gets the
    GLFW key code of every key pressed in the window, on the viewer's thread.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, fps: float | None = None,
                 key_callback: Callable[[int], None] | None = None, perturb: bool = True,
                 show_ui: bool = False) -> None:
        check_display()
        import mujoco.viewer

        self._data, self._perturb = data, perturb
        self._period = None if fps is None else 1.0 / fps
        self._last = 0.0
        box: list[object] = []
        before = set(threading.enumerate())

        def launch() -> None:
            try:
                box.append(mujoco.viewer.launch_passive(model, data, key_callback=key_callback,
                                                        show_left_ui=show_ui, show_right_ui=show_ui))
            except Exception as exc:  # handed to the caller below
                box.append(exc)

        thread = threading.Thread(target=launch, daemon=True, name="nvs-viewer-launch")
        thread.start()
        thread.join(OPEN_TIMEOUT)
        if not box:
            raise ViewerUnavailableError(f"the viewer window did not open within {OPEN_TIMEOUT:.0f} s; {_FIX}")
        if isinstance(box[0], Exception):
            raise ViewerUnavailableError(f"the viewer could not start: {box[0]}; {_FIX}") from box[0]
        self._handle = box[0]
        # the window's own thread: close() joins it, as a window torn down during interpreter exit crashes
        self._threads = [t for t in threading.enumerate() if t not in before and t is not thread]

    def is_running(self) -> bool:
        """False once the window was closed (by the person or :meth:`close`)."""
        return self._handle is not None and self._handle.is_running()

    def sync(self) -> None:
        """Show the data's current state, waiting first for the frame period where paced."""
        if self._handle is None:
            return
        if self._period is not None:
            wait = self._last + self._period - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self._last = time.perf_counter()
        self._handle.sync()
        if not self._perturb:
            self._data.xfrc_applied[:] = 0.0

    def close(self) -> None:
        """Close the window and wait for its thread to end."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None
            for t in self._threads:
                t.join(CLOSE_TIMEOUT)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
