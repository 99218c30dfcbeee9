"""HistogramPanel: log-scale value histogram with draggable threshold / window lines and the truncated weight."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import QGraphicsItem, QVBoxLayout, QWidget

from fvr_core import TransferFunction

from .jobs import VolumeInfo
from .model import ViewModel

__all__ = ["HistogramPanel", "rebin_histogram"]

_LO_PEN = pg.mkPen((255, 196, 0), width=2)
_HI_PEN = pg.mkPen((0, 190, 255), width=2)
_HOVER_PEN = pg.mkPen((255, 255, 255), width=3)


def rebin_histogram(values: np.ndarray, counts: np.ndarray, max_bins: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Bin edges (n + 1) and summed counts (n) with at most ``max_bins`` bins, for a step plot."""
    values = np.asarray(values, dtype=float)
    counts = np.asarray(counts, dtype=float)
    n = values.size
    if n < 2:
        return (np.array([values[0] - 0.5, values[0] + 0.5]) if n else np.array([0.0, 1.0])), counts[:1]
    step = values[1] - values[0]
    group = max(1, int(np.ceil(n / max_bins)))
    m = n // group * group
    summed = counts[:m].reshape(-1, group).sum(axis=1)
    if m < n:
        summed = np.append(summed, counts[m:].sum())
    edges = values[0] - step / 2 + step * group * np.arange(summed.size + 1)
    edges[-1] = min(edges[-1], values[-1] + step / 2)
    return edges, summed


class HistogramPanel(QWidget):
    """The volume's value histogram (log10 voxel counts) with the transfer function over it.

    The amber line is the threshold tau (window: low edge), the blue line the window's high edge; both can
    be dragged; the panel is bound to a ViewModel (a drag calls its ``set_edges``, its transfer function and
    volume are shown). The dashed curve is the exact weight w, the solid one the truncated w_t the spectra render.
    Updates from the state are applied within 100 ms, or at once by :meth:`flush` (the main window flushes
    together with a new frame, so both repaint in one window update).

    Signals
    -------
    threshold_changed(float)
        The low line is being dragged (data units).
    threshold_change_finished(float)
        The low line was released.
    window_hi_changed(float)
        The high line is being dragged.
    window_hi_change_finished(float)
        The high line was released.
    """

    threshold_changed = Signal(float)
    threshold_change_finished = Signal(float)
    window_hi_changed = Signal(float)
    window_hi_change_finished = Signal(float)

    def __init__(self, model: ViewModel, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._plot = pg.PlotWidget(background=(24, 24, 28))
        self._plot.setMinimumHeight(150)
        self._plot.setToolTip(
            "Value histogram (log scale). Drag the amber line to change the threshold, the "
            "blue line for the window's upper edge; wheel zooms the value axis."
        )
        item = self._plot.getPlotItem()
        item.setMenuEnabled(False)
        item.hideButtons()
        item.setMouseEnabled(x=True, y=False)
        item.showGrid(x=True, y=False, alpha=0.15)
        item.setLabel("left", "log10 voxels")
        item.setLabel("bottom", "value")
        self._hist_curve = pg.PlotDataItem(
            stepMode="center", fillLevel=0, brush=(110, 110, 130, 160), pen=pg.mkPen((150, 150, 170), width=1)
        )
        item.addItem(self._hist_curve)
        # the filled histogram changes only with the volume: cache its rendering (a line drag then repaints cheaply)
        self._hist_curve.curve.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
        # weights on their own 0..1 axis at the right
        self._wbox = pg.ViewBox(enableMouse=False)
        item.showAxis("right")
        item.scene().addItem(self._wbox)
        item.getAxis("right").linkToView(self._wbox)
        item.getAxis("right").setLabel("weight")
        self._wbox.setXLink(item)
        self._wbox.setYRange(-0.15, 1.15, padding=0)
        item.vb.sigResized.connect(self._sync_boxes)
        self._exact_curve = pg.PlotDataItem(pen=pg.mkPen((230, 230, 230), width=1, style=Qt.PenStyle.DashLine))
        self._wt_curve = pg.PlotDataItem(pen=pg.mkPen((255, 120, 60), width=2))
        self._wbox.addItem(self._exact_curve)
        self._wbox.addItem(self._wt_curve)
        self._floor_line = pg.InfiniteLine(
            angle=90,
            movable=False,
            pen=pg.mkPen((140, 140, 140), style=Qt.PenStyle.DotLine),
            label="floor",
            labelOpts={"position": 0.92, "color": (160, 160, 160)},
        )
        self._lo_line = pg.InfiniteLine(
            angle=90,
            movable=True,
            pen=_LO_PEN,
            hoverPen=_HOVER_PEN,
            label="{value:.0f}",
            labelOpts={"position": 0.85, "color": (255, 196, 0)},
        )
        self._hi_line = pg.InfiniteLine(
            angle=90,
            movable=True,
            pen=_HI_PEN,
            hoverPen=_HOVER_PEN,
            label="{value:.0f}",
            labelOpts={"position": 0.7, "color": (0, 190, 255)},
        )
        for line in (self._floor_line, self._lo_line, self._hi_line):
            item.addItem(line)
        self._hi_line.hide()
        self._lo_line.sigDragged.connect(lambda ln: self.threshold_changed.emit(float(ln.value())))
        self._lo_line.sigPositionChangeFinished.connect(
            lambda ln: self.threshold_change_finished.emit(float(ln.value()))
        )
        self._hi_line.sigDragged.connect(lambda ln: self.window_hi_changed.emit(float(ln.value())))
        self._hi_line.sigPositionChangeFinished.connect(
            lambda ln: self.window_hi_change_finished.emit(float(ln.value()))
        )
        self._values = np.zeros(0)
        self._lines_shown = True
        self._pending_transfer: TransferFunction | None = None
        self._pending_weight: tuple[np.ndarray, np.ndarray] | None = None
        self._apply_timer = QTimer(self, singleShot=True, interval=100)
        self._apply_timer.timeout.connect(self._apply_pending)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self._plot)
        # ---- lines -> model, model -> panel
        self._model = model
        self.threshold_changed.connect(lambda v: model.set_edges(v, None, False))
        self.threshold_change_finished.connect(lambda v: model.set_edges(v, None, True))
        self.window_hi_changed.connect(lambda v: model.set_edges(None, v, False))
        self.window_hi_change_finished.connect(lambda v: model.set_edges(None, v, True))
        model.volume_changed.connect(self._on_volume_changed)
        model.transfer_changed.connect(self.set_transfer)
        model.transfer_change_finished.connect(self.set_transfer)

    def _on_volume_changed(self, info: VolumeInfo | None) -> None:
        if info is not None:
            self.set_histogram(info.values, info.hist, info.floor, info.units)
            self.set_transfer(self._model.transfer)

    def _sync_boxes(self) -> None:
        item = self._plot.getPlotItem()
        self._wbox.setGeometry(item.vb.sceneBoundingRect())
        self._wbox.linkedViewChanged(item.vb, self._wbox.XAxis)

    # --------------------------------------------------------------------------------- model -> view
    def set_histogram(self, values: np.ndarray, counts: np.ndarray, floor: float, units: str = "") -> None:
        """Show a new volume's histogram (values: grid nodes, counts: voxels per node)."""
        edges, summed = rebin_histogram(values, counts)
        self._hist_curve.setData(edges, np.log10(1.0 + summed))
        self._values = np.asarray(values, dtype=float)
        lo, hi = float(values[0]), float(values[-1])
        for line in (self._lo_line, self._hi_line):
            line.setBounds((lo, hi))
        self._floor_line.setValue(floor)
        item = self._plot.getPlotItem()
        item.setLabel("bottom", f"value ({units})" if units else "value")
        pad = 0.02 * (hi - lo)
        item.setLimits(xMin=lo - 10 * pad, xMax=hi + 10 * pad)  # first: the last volume's limits clamp the range
        item.setXRange(lo - pad, hi + pad, padding=0)
        item.enableAutoRange(axis="y")
        self._wt_curve.setData([], [])
        self._pending_weight = None

    def set_transfer(self, transfer: TransferFunction) -> None:
        """Move the lines and draw the exact weight (no signals are emitted; applied within 100 ms)."""
        self._pending_transfer = transfer
        self._schedule()

    def set_effective_weight(self, values: np.ndarray, weight: np.ndarray) -> None:
        """Draw the truncated weight w_t the current spectra give for the transfer function (within 100 ms)."""
        self._pending_weight = (np.asarray(values), np.asarray(weight))
        self._schedule()

    def _schedule(self) -> None:
        if not self._apply_timer.isActive():
            self._apply_timer.start()

    def flush(self) -> None:
        """Apply pending updates now."""
        self._apply_timer.stop()
        self._apply_pending()

    def _apply_pending(self) -> None:
        transfer, self._pending_transfer = self._pending_transfer, None
        weight, self._pending_weight = self._pending_weight, None
        if transfer is not None:
            self._show_transfer(transfer)
        if weight is not None:
            self._show_weight(*weight)

    def set_lines_shown(self, shown: bool) -> None:
        """Show the grey transfer function's lines and weights (True), or hide them while colour classes,
        drawn as regions by app.class_regions, stand in for it."""
        self._lines_shown = bool(shown)
        self._lo_line.setVisible(self._lines_shown)
        for curve in (self._exact_curve, self._wt_curve):
            curve.setVisible(self._lines_shown)
        self._pending_transfer = self._model.transfer
        self._schedule()

    def _show_transfer(self, transfer: TransferFunction) -> None:
        # sigDragged / sigPositionChangeFinished fire only on mouse drags, so setValue needs no blocking
        # (and blocking would freeze the lines' value labels)
        self._lo_line.setValue(transfer.lo)
        self._hi_line.setVisible(transfer.mode == "window" and self._lines_shown)
        if transfer.mode == "window" and transfer.hi is not None:
            self._hi_line.setValue(transfer.hi)
        if self._values.size:
            self._exact_curve.setData(*self._exact_points(transfer))

    def _exact_points(self, transfer: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
        """Few points that draw w exactly: the ends, and each edge (two points for a hard step)."""
        v0, v1 = float(self._values[0]), float(self._values[-1])
        edges = [transfer.lo] + ([transfer.hi] if transfer.mode == "window" and transfer.hi is not None else [])
        xs = [v0, v1]
        for e in edges:
            if transfer.soft > 0:
                xs.extend(np.linspace(e - transfer.soft / 2, e + transfer.soft / 2, 24))
            else:
                xs.extend([e, np.nextafter(e, -np.inf)])
        x = np.clip(np.unique(np.asarray(xs, dtype=float)), v0, v1)
        return x, transfer.weight(x)

    def _show_weight(self, values: np.ndarray, weight: np.ndarray) -> None:
        values = np.asarray(values)
        weight = np.asarray(weight)
        if values.size > 640:  # about one point per two screen pixels
            idx = np.linspace(0, values.size - 1, 640).astype(int)
            values, weight = values[idx], weight[idx]
        self._wt_curve.setData(values, weight)

    # ---------------------------------------------------------------------------------- items shown
    @property
    def plot_item(self) -> pg.PlotItem:
        """The plot the histogram is drawn in (app.class_regions adds the colour classes' regions to it)."""
        return self._plot.getPlotItem()

    @property
    def lines_shown(self) -> bool:
        """Whether the grey transfer function's lines and weights are shown (see :meth:`set_lines_shown`)."""
        return self._lines_shown

    @property
    def plot_widget(self) -> pg.PlotWidget:
        return self._plot

    @property
    def threshold_line(self) -> pg.InfiniteLine:
        self.flush()
        return self._lo_line

    @property
    def window_hi_line(self) -> pg.InfiniteLine:
        self.flush()
        return self._hi_line

    def effective_weight_data(self) -> tuple[np.ndarray, np.ndarray]:
        self.flush()
        x, y = self._wt_curve.getData()
        return (np.zeros(0), np.zeros(0)) if x is None else (x, y)
