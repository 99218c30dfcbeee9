"""Mouse drags that write into the ViewModel: the arcball trackball (quaternions; left drag rotates, right drag
or Shift+left drag rolls about the view axis) and the window/level drag (Ctrl+left drag).

Both read and write the main window's ViewModel and keep nothing of their own beyond the drag's starting
point, so every drag is computed from where it began (no drift).

Camera coordinates are the columns of the view rotation R: x = image right, y = image down, z = into the
screen. A world point p has camera coordinates c = R^T p; rotating the object by Q in camera coordinates
gives R' = R Q^T, so the surface point under the cursor follows the cursor.
"""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QEvent, QObject, QPointF, Qt, Signal
from PySide6.QtGui import QMouseEvent, QWindow
from PySide6.QtWidgets import QApplication, QWidget

from fvr_core.views import (
    axis_angle_quaternion,
    matrix_to_quaternion,
    quaternion_multiply,
    quaternion_to_matrix,
)

from .model import ViewModel

__all__ = [
    "Trackball",
    "WindowLevelDrag",
    "PressEndsEditing",
    "arcball_point",
    "drag_rotation",
    "roll_rotation",
    "window_after_drag",
]


def arcball_point(x: float, y: float, width: float, height: float) -> np.ndarray:
    """Point on the unit arcball (camera coordinates) under widget position (x, y), y down.

    The ball's radius is half the smaller widget side; outside it, the point is on the rim. The visible
    hemisphere faces the viewer (z < 0, the viewing direction being +z).
    """
    r = 0.5 * max(1.0, min(width, height))
    px = (x - 0.5 * width) / r
    py = (y - 0.5 * height) / r
    d2 = px * px + py * py
    if d2 > 1.0:
        n = math.sqrt(d2)
        return np.array([px / n, py / n, 0.0])
    return np.array([px, py, -math.sqrt(1.0 - d2)])


def drag_rotation(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) rotating arcball point ``start`` onto ``end`` (camera coordinates)."""
    axis = np.cross(start, end)
    dot = float(np.clip(np.dot(start, end), -1.0, 1.0))
    if np.linalg.norm(axis) < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return axis_angle_quaternion(axis, math.acos(dot))


def roll_rotation(angle: float) -> np.ndarray:
    """Quaternion of a roll by ``angle`` radians about the viewing axis (clockwise on screen for angle > 0)."""
    return axis_angle_quaternion(np.array([0.0, 0.0, 1.0]), angle)


def apply_camera_rotation(rotation: np.ndarray, q_camera: np.ndarray) -> np.ndarray:
    """R' = R Q^T: the view after rotating the object by ``q_camera`` in camera coordinates."""
    q0 = matrix_to_quaternion(rotation)
    conj = np.array([q_camera[0], -q_camera[1], -q_camera[2], -q_camera[3]])
    return quaternion_to_matrix(quaternion_multiply(q0, conj))


class Trackball(QObject):
    """Mouse rotation for a widget or window (installed as its event filter); writes into a ViewModel.

    Signals
    -------
    drag_started()
        A rotate or roll drag began.
    drag_finished()
        The drag ended (the state got ``finished=True``).
    """

    drag_started = Signal()
    drag_finished = Signal()

    def __init__(self, widget: QWidget | QWindow, state: ViewModel) -> None:
        super().__init__(widget)
        self._widget = widget
        self._state = state
        self._mode: str | None = None  # 'rotate' | 'roll'
        self._start_pos = QPointF()
        self._start_rotation = np.eye(3)
        self._start_point = np.zeros(3)
        self._start_angle = 0.0
        self.enabled = True
        widget.installEventFilter(self)

    @property
    def dragging(self) -> bool:
        return self._mode is not None

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:
        et = event.type()
        if et == QEvent.Type.MouseButtonPress:
            return self._press(event)  # type: ignore[arg-type]
        if et == QEvent.Type.MouseMove and self._mode is not None:
            self._move(event)  # type: ignore[arg-type]
            return True
        if et == QEvent.Type.MouseButtonRelease and self._mode is not None:
            self._release(event)  # type: ignore[arg-type]
            return True
        return False

    def _press(self, event: QMouseEvent) -> bool:
        if not self.enabled or self._mode is not None:
            return False
        button = event.button()
        shift = bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier)
        if button == Qt.MouseButton.LeftButton:
            self._mode = "roll" if shift else "rotate"
        elif button == Qt.MouseButton.RightButton:
            self._mode = "roll"
        else:
            return False
        pos = event.position()
        self._start_pos = pos
        self._start_rotation = self._state.rotation
        w, h = self._widget.width(), self._widget.height()
        self._start_point = arcball_point(pos.x(), pos.y(), w, h)
        self._start_angle = math.atan2(pos.y() - 0.5 * h, pos.x() - 0.5 * w)
        self.drag_started.emit()
        return True

    def _rotation_at(self, pos: QPointF) -> np.ndarray:
        w, h = self._widget.width(), self._widget.height()
        if self._mode == "rotate":
            q = drag_rotation(self._start_point, arcball_point(pos.x(), pos.y(), w, h))
        else:
            angle = math.atan2(pos.y() - 0.5 * h, pos.x() - 0.5 * w)
            q = roll_rotation(angle - self._start_angle)
        return apply_camera_rotation(self._start_rotation, q)

    def _move(self, event: QMouseEvent) -> None:
        self._state.set_rotation(self._rotation_at(event.position()), finished=False)

    def _release(self, event: QMouseEvent) -> None:
        rotation = self._rotation_at(event.position())
        self._mode = None
        self._state.set_rotation(rotation, finished=True)
        self.drag_finished.emit()


def window_after_drag(window: tuple[float, float], dx: float, dy: float, size: float) -> tuple[float, float]:
    """The display window (lo, hi) after a window/level drag of (dx, dy) pixels (y down) on a widget whose
    smaller side is ``size`` pixels.

    Right widens the window and left narrows it, by a factor e^2 per widget size (so it stays positive);
    down raises the level (a darker image) and up lowers it, by the starting width per widget size.
    """
    lo, hi = window
    width = max(hi - lo, 1e-12)
    size = max(float(size), 1.0)
    level = 0.5 * (lo + hi) + width * dy / size
    width *= math.exp(2.0 * dx / size)
    return level - 0.5 * width, level + 0.5 * width


class WindowLevelDrag(QObject):
    """Ctrl+left drag sets the display window (level and width), as in other medical viewers; installed as
    the widget's event filter after the Trackball, so it sees a Ctrl+left press first.

    Signals
    -------
    drag_finished()
        The drag ended.
    """

    drag_finished = Signal()

    def __init__(self, widget: QWidget | QWindow, state: ViewModel) -> None:
        super().__init__(widget)
        self._widget = widget
        self._state = state
        self._start: tuple[QPointF, tuple[float, float]] | None = None
        self.enabled = True
        widget.installEventFilter(self)

    @property
    def dragging(self) -> bool:
        return self._start is not None

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:
        et = event.type()
        if et == QEvent.Type.MouseButtonPress:
            if self._start is not None:
                return True  # another button during the drag: neither it nor its release goes to the trackball
            ev: QMouseEvent = event  # type: ignore[assignment]
            if (
                self.enabled
                and ev.button() == Qt.MouseButton.LeftButton
                and ev.buttons() == Qt.MouseButton.LeftButton  # not in the middle of another button's drag
                and ev.modifiers() & Qt.KeyboardModifier.ControlModifier
            ):
                self._start = (ev.position(), self._state.display.window)
                self._widget.setCursor(Qt.CursorShape.SizeAllCursor)
                return True
            return False
        if self._start is None:
            return False
        if et == QEvent.Type.MouseMove:
            self._apply(event)  # type: ignore[arg-type]
            return True
        if et == QEvent.Type.MouseButtonRelease and event.button() == Qt.MouseButton.LeftButton:  # type: ignore[attr-defined]
            self._apply(event, finished=True)  # type: ignore[arg-type]
            self._start = None
            self._widget.unsetCursor()
            self.drag_finished.emit()
            return True
        return et == QEvent.Type.MouseButtonRelease

    def _apply(self, event: QMouseEvent, finished: bool = False) -> None:
        """The window the drag has reached; ``finished`` at the release (the drag is one change: one undo step)."""
        pos0, window0 = self._start  # type: ignore[misc]
        d = event.position() - pos0
        size = min(self._widget.width(), self._widget.height())
        window = window_after_drag(window0, d.x(), d.y(), size)
        self._state.set_display(window=window, auto_window=False, finished=finished)


class PressEndsEditing(QObject):
    """A press on the image ends an edit in a side-panel box of ``window``, as a click elsewhere does in any form:
    the typed value is applied (the image takes no keyboard focus, so the box would keep it and the next view
    key would type into it). Installed on the canvas after the drags, so it sees a press first."""

    def __init__(self, widget: QWidget | QWindow, window: QWidget) -> None:
        super().__init__(widget)
        self._window = window
        widget.installEventFilter(self)

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:
        if event.type() == QEvent.Type.MouseButtonPress:
            focused = QApplication.focusWidget()
            if focused is not None and focused.window() is self._window:
                focused.clearFocus()
        return False
