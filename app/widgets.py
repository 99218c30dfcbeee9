"""Small pieces of the side panel: a number box that takes what users type, and the error estimate's
traffic-light colour."""

from __future__ import annotations

import math
import re

from PySide6.QtCore import Signal
from PySide6.QtGui import QValidator
from PySide6.QtWidgets import QDoubleSpinBox, QWidget

__all__ = ["NumberSpinBox", "error_colour", "GREEN", "AMBER", "RED"]

GREEN, AMBER, RED = "#2fb344", "#f0a020", "#d63939"


def error_colour(relative_error: float) -> str:
    """Traffic-light colour of an image error estimate: green < 5 %, amber < 15 %, red above."""
    if not math.isfinite(relative_error) or relative_error >= 0.15:
        return RED
    return GREEN if relative_error < 0.05 else AMBER


_PARTIAL_NUMBER = re.compile(r"[+-]?(\d*\.?\d*)?([eE][+-]?)?")  # what typing a number passes through


class NumberSpinBox(QDoubleSpinBox):
    """A QDoubleSpinBox that takes what a user types: exponents (``1e3``) and values outside its range, which
    are clamped to the range on Enter with a message, instead of silently dropped keystrokes ("3000" typed
    into a box that ends at 2000 otherwise shows 300).

    Signals
    -------
    clamped(str)
        A typed value was outside the range and was replaced by the nearest end (a message for the user).
    """

    clamped = Signal(str)

    def __init__(self, name: str, range_name: str | None = None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.name = name  # what the value is, for the message ("τ", "window width")
        self.range_name = range_name  # what the range is ("the volume's values"); None: not named
        self.setKeyboardTracking(False)
        self._typed: float | None = None
        self.editingFinished.connect(self._report_clamp)

    def _number_text(self, text: str) -> str:
        suffix, prefix = self.suffix().strip(), self.prefix().strip()
        t = text.strip()
        if suffix and t.endswith(suffix):
            t = t[: len(t) - len(suffix)]
        if prefix and t.startswith(prefix):
            t = t[len(prefix):]
        return t.strip()

    def _parse(self, text: str) -> float | None:
        t = self._number_text(text)
        try:
            v = float(t)
        except ValueError:
            v, ok = self.locale().toDouble(t)  # a decimal comma where the locale writes one
            if not ok:
                return None
        return v if math.isfinite(v) else None

    def validate(self, text: str, pos: int) -> tuple[QValidator.State, str, int]:  # noqa: D102 - Qt override
        if self._parse(text) is not None:
            return QValidator.State.Acceptable, text, pos
        if _PARTIAL_NUMBER.fullmatch(self._number_text(text)):
            return QValidator.State.Intermediate, text, pos  # "", "-", "1e": on the way to a number
        return QValidator.State.Invalid, text, pos

    def valueFromText(self, text: str) -> float:  # noqa: N802 - Qt override
        v = self._parse(text)
        if v is None:
            return self.value()
        self._typed = v
        return min(max(round(v, self.decimals()), self.minimum()), self.maximum())

    def _report_clamp(self) -> None:
        typed, self._typed = self._typed, None
        if typed is None or self.minimum() <= round(typed, self.decimals()) <= self.maximum():
            return
        unit = self.suffix()
        above = typed > self.maximum()
        end = self.maximum() if above else self.minimum()
        if self.range_name is None:
            where = f"the {'largest' if above else 'smallest'} value allowed"
        else:
            where = (f"{self.range_name} ({self.textFromValue(self.minimum())}–"
                     f"{self.textFromValue(self.maximum())}{unit})")
        self.clamped.emit(f"{typed:g}{unit} is {'above' if above else 'below'} {where}: {self.name} set to "
                          f"{self.textFromValue(end)}{unit}")
