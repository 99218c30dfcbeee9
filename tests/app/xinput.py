"""Real X input for GUI tests: key presses and mouse clicks sent through the X server (the XTEST extension),
so they reach Qt as a user's do: through the platform plugin, focus handling and shortcut overrides, not
posted to a widget as QTest's are. Tests skip when there is no X display or no libXtst."""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["XInput", "x_input_problem"]


def _load() -> tuple[ctypes.CDLL, ctypes.CDLL] | None:
    x11, xtst = ctypes.util.find_library("X11"), ctypes.util.find_library("Xtst")
    if not x11 or not xtst or not os.environ.get("DISPLAY"):
        return None
    try:
        return ctypes.CDLL(x11), ctypes.CDLL(xtst)
    except OSError:
        return None


def x_input_problem() -> str | None:
    """Why real X input cannot be sent here, or None."""
    if os.environ.get("QT_QPA_PLATFORM", "xcb") != "xcb":
        return "real X input needs the xcb platform"
    return None if _load() is not None else "no X display or no libXtst for real X input"


class XInput:
    """Key and mouse events through the X server (XTestFakeKeyEvent, XTestFakeButtonEvent)."""

    def __init__(self) -> None:
        libs = _load()
        if libs is None:
            raise RuntimeError(x_input_problem() or "no X input")
        self._x11, self._xtst = libs
        self._x11.XOpenDisplay.restype = ctypes.c_void_p
        self._x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
        self._x11.XStringToKeysym.restype = ctypes.c_ulong
        self._x11.XStringToKeysym.argtypes = [ctypes.c_char_p]
        self._x11.XKeysymToKeycode.restype = ctypes.c_ubyte
        self._x11.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        self._x11.XFlush.argtypes = [ctypes.c_void_p]
        self._x11.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
        self._x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
        self._xtst.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        self._xtst.XTestFakeButtonEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        self._xtst.XTestFakeMotionEvent.argtypes = [
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_int,
            ctypes.c_int,
            ctypes.c_ulong,
        ]
        self._display = self._x11.XOpenDisplay(None)
        if not self._display:
            raise RuntimeError("cannot open the X display")

    def close(self) -> None:
        if self._display:
            self._x11.XCloseDisplay(self._display)
            self._display = None

    def _code(self, name: str) -> int:
        sym = self._x11.XStringToKeysym(name.encode())
        if not sym:
            raise ValueError(f"unknown X key name {name!r}")
        return int(self._x11.XKeysymToKeycode(self._display, sym))

    def _sync(self) -> None:
        self._x11.XSync(self._display, 0)

    def key(self, name: str, *modifiers: str) -> None:
        """Press and release a key (X keysym names: 'a', '3', 'Escape', 'Return', 'Tab', 'bracketright'),
        holding ``modifiers`` ('Control_L', 'Shift_L')."""
        for m in modifiers:
            self._xtst.XTestFakeKeyEvent(self._display, self._code(m), 1, 0)
        code = self._code(name)
        self._xtst.XTestFakeKeyEvent(self._display, code, 1, 0)
        self._xtst.XTestFakeKeyEvent(self._display, code, 0, 0)
        for m in reversed(modifiers):
            self._xtst.XTestFakeKeyEvent(self._display, self._code(m), 0, 0)
        self._sync()

    def type(self, text: str) -> None:
        """Type digits, letters, '.', '-' and '+' (no modifiers needed but Shift for '+')."""
        names = {".": "period", "-": "minus", "+": "plus"}
        for ch in text:
            if ch == "+":
                self.key("equal", "Shift_L")
            else:
                self.key(names.get(ch, ch))

    def click(self, x: int, y: int, button: int = 1) -> None:
        """Move the pointer to screen position (x, y) and click ``button`` (1 left, 2 middle, 3 right)."""
        self._xtst.XTestFakeMotionEvent(self._display, -1, int(x), int(y), 0)
        self._xtst.XTestFakeButtonEvent(self._display, button, 1, 0)
        self._xtst.XTestFakeButtonEvent(self._display, button, 0, 0)
        self._sync()
