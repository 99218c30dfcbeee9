"""PanelSync: the side panels' numbers (error estimate, truncated weight, window, info line) follow the frames.

They repaint together with a frame, or at most every PANEL_MS, so one window flush serves them all (each flush
is costly with software OpenGL).
"""

from __future__ import annotations

import math
import time

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

from fvr_core import Frame
from fvr_core.display import window_unit
from fvr_core.effects import EffectsFrame, effects_line

from .canvas import ImageCanvas
from .controls import ControlsPanel
from .histogram import HistogramPanel
from .model import ViewModel
from .service import RenderService

__all__ = ["PanelSync", "PANEL_MS"]

PANEL_MS = 100  # side panels follow frames at most this often


class PanelSync(QObject):
    """Applies the render thread's diagnostics and the model's display numbers to the panels, lazily.

    Signals
    -------
    notice(str, int)
        A status-bar message and its duration in ms (an error estimate that could not be made).
    """

    notice = Signal(str, int)

    def __init__(
        self,
        model: ViewModel,
        service: RenderService,
        canvas: ImageCanvas,
        controls: ControlsPanel,
        histogram: HistogramPanel,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self._model, self._service, self._canvas = model, service, canvas
        self._controls, self._histogram = controls, histogram
        self.estimate: dict | None = None
        self._frame: Frame | None = None
        self._timer = QTimer(self, singleShot=True, interval=PANEL_MS)
        self._timer.timeout.connect(self.refresh)
        self._refreshed_at = 0.0
        self._pending_weight: tuple[np.ndarray, np.ndarray] | None = None
        self._dirty = False
        service.diagnostics_ready.connect(self._on_diagnostics_ready)
        # the auto window changes with every frame: the numbers follow lazily
        model.display_changed.connect(lambda _d: self.mark_dirty())
        model.volume_changed.connect(self._on_volume_changed)

    def _on_volume_changed(self, info: object) -> None:
        self.estimate = None
        self._frame = None
        self._controls.set_error(None)
        self._canvas.set_info_text(self.info_line())

    def _on_diagnostics_ready(self, diag: dict) -> None:
        if "effective_weight" in diag and diag.get("transfer") == self._model.transfer:
            self._pending_weight = diag["effective_weight"]
            self.mark_dirty()
        if "image_relative_error" in diag:
            self.estimate = {
                k: diag[k]
                for k in (
                    "image_relative_error",
                    "truncation",
                    "interpolation",
                    "resolution",
                    "paper_bound",
                    "refined",
                    "kept_fraction",
                )
                if k in diag
            }
            self.mark_dirty()
        if "error" in diag:
            self.notice.emit(f"error estimate unavailable: {diag['error']}", 5000)

    def mark_dirty(self) -> None:
        self._dirty = True
        if not self._timer.isActive():
            self._timer.start()

    def window_unit(self) -> tuple[str, float]:
        """The unit of the level/width boxes for the volume and frame shown (fvr_core.display.window_unit)."""
        info, frame = self._model.info, self._frame
        if info is None:
            return "value·mm", 1.0
        image_max = float(np.max(frame.image)) if frame is not None and frame.image.size else 0.0
        return window_unit(info.units, info.floor, image_max)

    def frame_shown(self, frame: Frame) -> None:
        """A frame went to the canvas: pending updates go with it (unless the last refresh was just now)."""
        self._frame = frame
        if self._controls.display_box.unit == "%":  # per cent of this image's maximum: the numbers follow it
            self._dirty = True
        if self._dirty or self._pending_weight is not None:
            self.refresh(force=False)

    def refresh(self, force: bool = True) -> None:
        """Apply the pending side-panel updates (called with a frame, or by the timer)."""
        now = time.perf_counter()
        if not force and now - self._refreshed_at < PANEL_MS / 1000.0:
            return
        self._timer.stop()
        self._refreshed_at = now
        if self._pending_weight is not None:
            self._histogram.set_effective_weight(*self._pending_weight)
            self._pending_weight = None
        self._histogram.flush()
        if self._dirty:
            self._dirty = False
            self._controls.set_error(self.estimate)
            self._controls.display_box.set_unit(*self.window_unit())
            self._controls.set_display(self._model.display)
            self._canvas.set_info_text(self.info_line())

    def info_line(self) -> str:
        """The canvas's line about the volume and transfer function (and whether it is refined: exact in the
        transfer function; the accuracy readout still counts the slice interpolation and the pixels)."""
        info = self._model.info
        if info is None:
            return ""
        tf = self._model.transfer
        units = f" {info.units}" if info.units else ""
        text = f"{info.name} · {tf.describe()}{units}"
        if self._model.keeps_nothing(tf):
            lo, hi = info.value_range
            return text + f" · nothing kept: the values span {lo:g}..{hi:g}{units}"
        frame = self._frame
        if isinstance(frame, EffectsFrame) and frame.effects.active:  # what the effects frame shows instead
            return f"{info.name} · {effects_line(frame)}"
        if self.estimate and frame is not None and self._service.is_refined(frame) and frame.transfer == tf:
            text += " · refined"
        elif (
            self.estimate
            and "image_relative_error" in self.estimate
            and math.isfinite(self.estimate["image_relative_error"])
        ):
            text += f" · error ≈ {100 * self.estimate['image_relative_error']:.1f} %"
        return text
