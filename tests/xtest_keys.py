"""Key presses sent to an X display through the XTest extension (libXtst), as a keyboard would."""

from __future__ import annotations

import ctypes
import ctypes.util
import time


def xtest_available() -> bool:
    return bool(ctypes.util.find_library("X11") and ctypes.util.find_library("Xtst"))


def press_keys(display: str, keys: list[tuple[str, float]], pointer: tuple[int, int] = (400, 300)) -> None:
    """Move the pointer into the window at ``pointer`` (X gives it the focus without a window
    manager), then press and release each X keysym name, waiting its seconds after it."""
    x11 = ctypes.CDLL(ctypes.util.find_library("X11"))
    xtst = ctypes.CDLL(ctypes.util.find_library("Xtst"))
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XStringToKeysym.restype = ctypes.c_ulong
    x11.XStringToKeysym.argtypes = [ctypes.c_char_p]
    x11.XKeysymToKeycode.restype = ctypes.c_ubyte
    x11.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
    x11.XFlush.argtypes = x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    xtst.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
    xtst.XTestFakeMotionEvent.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_ulong]
    d = x11.XOpenDisplay(display.encode())
    if not d:
        raise RuntimeError(f"cannot open X display {display}")
    try:
        xtst.XTestFakeMotionEvent(d, 0, *pointer, 0)
        x11.XFlush(d)
        for name, wait in keys:
            code = x11.XKeysymToKeycode(d, x11.XStringToKeysym(name.encode()))
            for down in (1, 0):
                xtst.XTestFakeKeyEvent(d, code, down, 0)
                x11.XFlush(d)
                time.sleep(0.05)
            time.sleep(wait)
    finally:
        x11.XCloseDisplay(d)
