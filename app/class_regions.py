"""ClassRegions: each colour class as a draggable coloured region over the histogram (pyqtgraph LinearRegionItem)."""

from __future__ import annotations

import pyqtgraph as pg
from PySide6.QtGui import QColor

from fvr_core.effects import Effects

from .effects_model import EffectsModel
from .histogram import HistogramPanel
from .model import ViewModel

__all__ = ["ClassRegions"]


class ClassRegions:
    """Draws the classes of an EffectsModel over a HistogramPanel and turns region drags into class edges.

    A window class spans [lo, hi]; 'above' spans [lo, the top of the value range] and 'below' [the bottom, its
    threshold] (the free end does not move the class). Dragging a region or an edge calls
    ``EffectsModel.set_class_edges`` (``finished=False`` while dragging, True on release); model changes move
    the regions without feeding back.
    """

    def __init__(self, histogram: HistogramPanel, effects: EffectsModel, view: ViewModel) -> None:
        self._histogram, self._effects, self._view = histogram, effects, view
        self.regions: list[pg.LinearRegionItem] = []
        self._updating = False
        effects.changed.connect(lambda e, _finished: self.show(e))
        view.volume_changed.connect(lambda _info: self.show(effects.effects))

    def _span(self, index: int, effects: Effects) -> tuple[float, float]:
        info = self._view.info
        v0, v1 = info.value_range if info is not None else (-1024.0, 3071.0)
        tf = effects.classes[index].transfer
        if tf.mode == "window":
            return tf.lo, tf.hi if tf.hi is not None else v1
        return (tf.lo, max(v1, tf.lo)) if tf.mode == "above" else (min(v0, tf.lo), tf.lo)

    def show(self, effects: Effects) -> None:
        """One region per class, where the classes are (no signals to the model)."""
        plot = self._histogram.plot_item
        if bool(effects.classes) != (not self._histogram.lines_shown):
            self._histogram.set_lines_shown(not effects.classes)  # the regions stand in for the grey lines
        self._updating = True
        try:
            while len(self.regions) > len(effects.classes):
                plot.removeItem(self.regions.pop())
            while len(self.regions) < len(effects.classes):
                index = len(self.regions)
                region = pg.LinearRegionItem(movable=True, swapMode="sort")
                region.setZValue(-5 + index)  # under the threshold lines
                region.sigRegionChanged.connect(lambda item, i=index: self._on_region(i, item, False))
                region.sigRegionChangeFinished.connect(lambda item, i=index: self._on_region(i, item, True))
                plot.addItem(region)
                self.regions.append(region)
            info = self._view.info
            for i, (c, region) in enumerate(zip(effects.classes, self.regions)):
                r, g, b = (round(255 * x) for x in c.colour)
                region.setBrush(QColor(r, g, b, 55))
                region.setHoverBrush(QColor(r, g, b, 95))
                for line in region.lines:
                    line.setPen(pg.mkPen((r, g, b), width=2))
                    line.setHoverPen(pg.mkPen((255, 255, 255), width=3))
                if info is not None:
                    region.setBounds(info.value_range)
                region.setToolTip(f"{c.name or 'class'}: {c.transfer.describe()} (drag the region or its edges)")
                region.setRegion(self._span(i, effects))
        finally:
            self._updating = False

    def _on_region(self, index: int, region: pg.LinearRegionItem, finished: bool) -> None:
        if self._updating or index >= len(self._effects.effects.classes):
            return
        lo, hi = region.getRegion()
        self._effects.set_class_edges(index, float(lo), float(hi), finished)
