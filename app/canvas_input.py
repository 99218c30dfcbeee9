"""CanvasInput: what the image canvas does with the mouse and the zoom commands (wheel zoom about the cursor,
middle-drag pan, zoom to fit, the pixel under the cursor), and its embedding in the widget tree.

A mixin of ImageCanvas (which holds the zoom and pan it changes), kept apart from the drawing.
"""

from __future__ import annotations

import atexit
import math
import weakref

import numpy as np
from PySide6.QtCore import QPointF, Qt, QTimer
from PySide6.QtGui import QMouseEvent, QWheelEvent, QWindow
from PySide6.QtWidgets import QWidget
from shiboken6 import Shiboken

from .model import Framing

__all__ = ["CanvasInput", "embed_canvas", "FRAMING_SETTLE_MS"]

_containers: weakref.WeakSet[QWidget] = weakref.WeakSet()


def embed_canvas(canvas: QWindow, parent: QWidget) -> QWidget:
    """The widget that shows ``canvas`` inside ``parent`` (it never takes keyboard focus; accepts drops)."""
    container = QWidget.createWindowContainer(canvas, parent)
    container.setMinimumSize(320, 320)
    container.setFocusPolicy(Qt.FocusPolicy.NoFocus)
    container.setAcceptDrops(True)
    _containers.add(container)
    return container


@atexit.register
def _destroy_containers() -> None:
    """At interpreter exit PySide deletes every Python-owned QObject in no particular order; a canvas deleted
    before its container leaves the container a dangling window (a segfault in ~QApplication). Delete the
    containers first: each deletes its canvas. Registered after PySide's own exit hook, so it runs before it."""
    for container in list(_containers):
        if Shiboken.isValid(container):
            Shiboken.delete(container)


#: how long the zoom and pan stay still before a gesture (wheel notches, a pan drag, zoom keys) counts as one
#: finished framing change (one undo step, remembered with the file)
FRAMING_SETTLE_MS = 400


class CanvasInput:
    """Zoom, pan and pointer handling of ImageCanvas (it owns ``_zoom``, ``_pan``, the signals and
    ``_framing_timer``, a single-shot timer of FRAMING_SETTLE_MS connected to ``framing_change_finished``)."""

    _zoom: float
    _target_zoom: float
    _fit_zoom: float
    _zoom_anchor: QPointF
    _pan: QPointF
    _pan_start: QPointF | None
    _zoom_timer: QTimer
    _framing_timer: QTimer
    FIT_FRACTION: float

    # ---------------------------------------------------------------------------------------- framing
    def _fit_side(self) -> float:
        return self.FIT_FRACTION * max(1, min(self.width(), self.height()))

    def framing(self) -> Framing:
        """The zoom and pan the canvas is going to (a zoom still gliding counts at its target), independent of
        the window's size: (zoom, pan right, pan down), the pan in fractions of the image square's side."""
        side = self._target_zoom * self._fit_side()
        scale = self._target_zoom / max(self._zoom, 1e-12)  # the pan the glide ends at, about its anchor
        cx, cy = self.width() / 2.0 + self._pan.x(), self.height() / 2.0 + self._pan.y()
        if self._zoom_timer.isActive():
            a = self._zoom_anchor
            cx, cy = a.x() - (a.x() - cx) * scale, a.y() - (a.y() - cy) * scale
        return float(self._target_zoom), (cx - self.width() / 2.0) / side, (cy - self.height() / 2.0) / side

    def set_framing(self, framing: Framing) -> None:
        """Zoom and pan at once to a :meth:`framing` (clamped to the zoom range); an undo, a file's remembered
        view. Emits zoom_finished (the resolution follows) but starts no framing change of its own."""
        zoom, u, v = (float(x) for x in framing)
        if not all(np.isfinite((zoom, u, v))):
            raise ValueError(f"a framing must be three finite numbers (zoom, pan right, pan down), got {framing}")
        self._zoom_timer.stop()
        self._zoom = self._target_zoom = float(np.clip(zoom, 0.1, 40.0))
        side = self._zoom * self._fit_side()
        self._pan = QPointF(u * side, v * side)
        self.update()
        self.zoom_finished.emit()

    def _framing_moved(self) -> None:
        """A zoom or pan came to rest: the framing change finishes once nothing moves for FRAMING_SETTLE_MS."""
        self._framing_timer.start()

    def set_fit_zoom(self, zoom: float) -> None:
        """The zoom that 'zoom to fit' restores (the main window fits the volume, not the field of view)."""
        self._fit_zoom = float(np.clip(zoom, 0.1, 40.0))

    def set_fit_region(
        self, centre_mm: tuple[float, float], extent_mm: tuple[float, float], field_of_view: float
    ) -> None:
        """What 'zoom to fit' shows: a region of the image (centre offset right/down and size, in mm)."""
        self._fit_region = (centre_mm, extent_mm, float(field_of_view))

    def zoom_to_fit(self) -> None:
        """Zoom and pan so the fit region (or the whole field of view) fills the widget."""
        self._zoom_timer.stop()
        region = getattr(self, "_fit_region", None)
        side = self.FIT_FRACTION * max(1, min(self.width(), self.height()))
        if region is None:
            self._zoom = self._target_zoom = self._fit_zoom
            self._pan = QPointF(0.0, 0.0)
        else:
            (cu, cv), (eu, ev), fov = region
            w, h = max(1, self.width()), max(1, self.height())
            px_per_mm = min(w / max(eu * 1.06, 1e-6), h / max(ev * 1.06, 1e-6))
            zoom = float(np.clip(px_per_mm * fov / side, 0.1, 40.0))
            self._zoom = self._target_zoom = zoom
            scale = zoom * side / fov  # screen pixels per mm
            self._pan = QPointF(-cu * scale, -cv * scale)
        self.update()
        self._framing_moved()

    def zoom_by(self, factor: float, anchor: QPointF | None = None) -> None:
        """Zoom smoothly by ``factor`` keeping the screen point ``anchor`` (default: the centre) fixed."""
        self._target_zoom = float(np.clip(self._target_zoom * factor, 0.1, 40.0))
        self._zoom_anchor = anchor if anchor is not None else QPointF(self.width() / 2, self.height() / 2)
        if not self._zoom_timer.isActive():
            self._zoom_timer.start()

    def pixel_at(self, x: float, y: float) -> tuple[float, float] | None:
        """Fractional image pixel (row, col) under a widget position, or None if outside the frame."""
        frame = self._frame
        if frame is None:
            return None
        rect = self.image_rect()
        rows, cols = frame.image.shape
        col = (x - rect.left()) / rect.width() * cols - 0.5
        row = (y - rect.top()) / rect.height() * rows - 0.5
        if -0.5 <= col < cols - 0.5 and -0.5 <= row < rows - 0.5:
            return row, col
        return None

    # --------------------------------------------------------------------------------------- events
    def wheelEvent(self, event: QWheelEvent) -> None:
        delta = event.angleDelta().y() or event.pixelDelta().y()
        if delta:
            self.zoom_by(2.0 ** (delta / 600.0), event.position())
        event.accept()

    def _on_zoom_tick(self) -> None:
        anchor = self._zoom_anchor
        step = math.log(self._target_zoom / self._zoom)
        if abs(step) < 1e-3:
            factor = self._target_zoom / self._zoom
            self._zoom_timer.stop()
            QTimer.singleShot(0, self.zoom_finished.emit)  # after this tick has applied the zoom
            self._framing_moved()
        else:
            factor = math.exp(0.4 * step)
        cx = self.width() / 2.0 + self._pan.x()
        cy = self.height() / 2.0 + self._pan.y()
        new_cx = anchor.x() - (anchor.x() - cx) * factor
        new_cy = anchor.y() - (anchor.y() - cy) * factor
        self._zoom *= factor
        self._pan = QPointF(new_cx - self.width() / 2.0, new_cy - self.height() / 2.0)
        self.update()

    def mousePressEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.MiddleButton:
            self._pan_start = event.position() - self._pan
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            event.accept()
            return
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        pos = event.position()
        if self._pan_start is not None:
            self._pan = pos - self._pan_start
            self.update()
        if event.buttons() == Qt.MouseButton.NoButton:
            self._report_cursor(pos)  # not while dragging: a status-bar repaint per move costs a window flush
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.MiddleButton and self._pan_start is not None:
            self._pan_start = None
            self.unsetCursor()
            self._framing_moved()
            event.accept()
            return
        super().mouseReleaseEvent(event)

    def _report_cursor(self, pos: QPointF) -> None:
        rc = self.pixel_at(pos.x(), pos.y())
        frame = self._frame
        if rc is None or frame is None:
            self.cursor_moved.emit(None)
            return
        row, col = rc
        r, c = int(round(row)), int(round(col))
        r = min(max(r, 0), frame.image.shape[0] - 1)
        c = min(max(c, 0), frame.image.shape[1] - 1)
        self.cursor_moved.emit(
            {"row": r, "col": c, "value": float(frame.image[r, c]), "world": frame.geometry.world_of_pixel(row, col)}
        )
