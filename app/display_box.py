"""DisplayBox: the side panel's grey-level window (level and width in a unit a person reads), auto window, invert.

The numbers are shown in :func:`fvr_core.display.window_unit`'s unit (millimetres of water equivalent for CT
in HU, else per cent of the image's maximum); the model keeps the window in the image's own units (value x mm).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QCheckBox, QGridLayout, QGroupBox, QLabel, QSizePolicy, QToolButton, QWidget

from .model import DisplaySettings, ViewModel
from .widgets import NumberSpinBox, signals_blocked

__all__ = ["DisplayBox"]

_UNIT_TIPS = {
    "mm water": "millimetres of water equivalent: the line integral of (HU − floor) divided by (0 HU − floor), "
    "so 1 mm of water counts 1 mm and 1 mm of bone about 2 mm",
    "%": "per cent of the image's maximum",
    "value·mm": "the image's own unit: value × mm",
}


class DisplayBox(QGroupBox):
    """Level and width boxes, the auto-window button (the window's one Auto window action) and Invert."""

    def __init__(self, model: ViewModel, parent: QWidget | None = None) -> None:
        super().__init__("Display", parent)
        self._model = model
        self.unit, self.scale = "value·mm", 1.0
        self.auto_button = QToolButton()  # shows the window's Auto window action: see set_auto_action
        self.auto_button.setToolButtonStyle(self.auto_button.toolButtonStyle().ToolButtonTextOnly)
        self.invert = QCheckBox("Invert")
        self.invert.setToolTip("Dense material dark, like X-ray film (I)")
        self.level = NumberSpinBox("the level")
        self.width = NumberSpinBox("the window width")  # positive: its minimum is one step of its decimals
        for w in (self.level, self.width):
            w.setDecimals(1)
            w.setRange(0.1 if w is self.width else -1e12, 1e12)
            # the size hint fits "-1000000000000.0 mm water" (the range's ends): the panel would scroll sideways
            w.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
            w.setMinimumWidth(120)
        self.level_label, self.width_label = QLabel("Level"), QLabel("Width")
        grid = QGridLayout(self)
        grid.addWidget(self.auto_button, 0, 0)
        grid.addWidget(self.invert, 0, 1)
        grid.addWidget(self.level_label, 1, 0)
        grid.addWidget(self.level, 1, 1)
        grid.addWidget(self.width_label, 2, 0)
        grid.addWidget(self.width, 2, 1)
        self.invert.toggled.connect(lambda on: model.set_display(invert=on))
        self.level.valueChanged.connect(self._on_window_edited)
        self.width.valueChanged.connect(self._on_window_edited)
        self.set_unit("value·mm", 1.0)

    def set_auto_action(self, action) -> None:
        """Show the window's checkable Auto window action (A) here too: one control, not a second one."""
        self.auto_button.setDefaultAction(action)

    def set_unit(self, name: str, scale: float) -> None:
        """The unit the boxes show and take (:func:`fvr_core.display.window_unit`); shown = integral / scale."""
        if (name, scale) == (self.unit, self.scale) and self.level.suffix():
            return
        self.unit, self.scale = name, float(scale)
        tip = _UNIT_TIPS.get(name, name)
        self.level.setToolTip(f"Window level (centre) in {tip}")
        self.width.setToolTip(f"Window width in {tip}")
        for w in (self.level, self.width):
            w.setSuffix(f" {name}")

    def _on_window_edited(self, _value: float) -> None:
        lo = (self.level.value() - self.width.value() / 2.0) * self.scale
        hi = (self.level.value() + self.width.value() / 2.0) * self.scale
        self._model.set_display(window=(lo, hi), auto_window=False)

    def set_display(self, display: DisplaySettings) -> None:
        """Show the display settings in the current unit (no signals)."""
        with signals_blocked(self.invert, self.level, self.width):
            self.invert.setChecked(display.invert)
            level, width = display.level / self.scale, display.width / self.scale
            span = max(abs(width), 1e-6)
            decimals = 1 if span >= 10 else 4
            for w in (self.level, self.width):
                if w.decimals() != decimals:  # a new decimals count relayouts the panel: only on change
                    w.setDecimals(decimals)
                    if w is self.width:
                        w.setMinimum(10.0**-decimals)
                step = float(10.0 ** np.floor(np.log10(span / 20.0)))
                if w.singleStep() != step:
                    w.setSingleStep(step)
            self.level.setValue(level)
            self.width.setValue(width)
