"""Small pieces of the side panel: a number box that takes what users type, and the error estimate's
traffic-light colour."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from contextlib import contextmanager

from PySide6.QtCore import QEvent, QObject, Qt, QTimer, Signal
from PySide6.QtGui import QKeyEvent, QValidator
from PySide6.QtWidgets import QDoubleSpinBox, QWidget

__all__ = ["NumberSpinBox", "signals_blocked", "error_colour", "GREEN", "AMBER", "RED", "WINDOW_KEYS"]

K = Qt.Key
#: the window's one-key shortcuts (views 1-6, reset R, threshold [ ] { }): a number box that is not being edited
#: passes them on to the window instead of typing them
WINDOW_KEYS = frozenset(
    (
        K.Key_1,
        K.Key_2,
        K.Key_3,
        K.Key_4,
        K.Key_5,
        K.Key_6,
        K.Key_R,
        K.Key_BracketLeft,
        K.Key_BracketRight,
        K.Key_BraceLeft,
        K.Key_BraceRight,
    )
)
_COMMIT_KEYS = (K.Key_Return, K.Key_Enter, K.Key_Tab, K.Key_Backtab)

GREEN, AMBER, RED = "#2fb344", "#f0a020", "#d63939"


def error_colour(relative_error: float) -> str:
    """Traffic-light colour of an image error estimate: green < 5 %, amber < 15 %, red above."""
    if not math.isfinite(relative_error) or relative_error >= 0.15:
        return RED
    return GREEN if relative_error < 0.05 else AMBER


@contextmanager
def signals_blocked(*widgets: QWidget) -> Iterator[None]:
    """Block the widgets' signals while they are updated from the state."""
    previous = [w.blockSignals(True) for w in widgets]
    try:
        yield
    finally:
        for w, p in zip(widgets, previous):
            w.blockSignals(p)


_PARTIAL_NUMBER = re.compile(r"[+-]?(\d*\.?\d*)?([eE][+-]?)?")  # what typing a number passes through


class NumberSpinBox(QDoubleSpinBox):
    """A QDoubleSpinBox that takes what a user types: exponents (``1e3``) and values outside its range, which
    are clamped to the range on Enter with a message, instead of silently dropped keystrokes ("3000" typed
    into a box that ends at 2000 otherwise shows 300).

    Keys: the box is *being edited* after a click into its text (which selects it, ready to be typed over), when
    it is reached with Tab, or once its text is changed (not after a click on its arrows); until then the
    window's one-key shortcuts (:data:`WINDOW_KEYS`) work in it.
    Esc reverts the text and leaves the box; Enter applies and leaves it. A typed value out of range is first
    shown clamped, with a message (Enter or Tab again applies it, Esc keeps the old value).

    Signals
    -------
    clamped(str)
        A typed value was outside the range and was replaced by the nearest end (a message for the user).
    left()
        The box gave up the keyboard focus after Enter or Esc (the image has the keys again).
    """

    clamped = Signal(str)
    left = Signal()

    def __init__(self, name: str, range_name: str | None = None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.name = name  # what the value is, for the message ("τ", "window width")
        self.range_name = range_name  # what the range is ("the volume's values"); None: not named
        self.setKeyboardTracking(False)
        self._typed: float | None = None
        self._editing = False  # a click into the text started an edit
        self.editingFinished.connect(self._report_clamp)
        self.editingFinished.connect(self._end_edit)
        self.lineEdit().installEventFilter(self)

    # ------------------------------------------------------------------------------------------- keys
    @property
    def editing(self) -> bool:
        """Whether the user is editing the text (clicked into it, or changed it)."""
        return self.hasFocus() and (self._editing or self.lineEdit().isModified())

    def focusInEvent(self, event) -> None:
        # reached on purpose to type (Tab, a mnemonic, the program): editing; by a mouse press only if the press
        # is in the text (see eventFilter), not on the arrows; a window coming back keeps the state it had
        if event.reason() in (
            Qt.FocusReason.TabFocusReason,
            Qt.FocusReason.BacktabFocusReason,
            Qt.FocusReason.ShortcutFocusReason,
            Qt.FocusReason.OtherFocusReason,
        ):
            self._editing = True
        super().focusInEvent(event)

    def _end_edit(self) -> None:
        self._editing = False
        self.lineEdit().setModified(False)

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:
        if obj is self.lineEdit() and event.type() == QEvent.Type.MouseButtonPress and not self.editing:
            self._editing = True  # a click into the text (not the arrows): typing starts here
            QTimer.singleShot(0, self.selectAll)  # after the press has placed the cursor
        return super().eventFilter(obj, event)

    def _shown_text(self, value: float) -> str:
        return f"{self.prefix()}{self.textFromValue(value)}{self.suffix()}"

    def revert(self) -> None:
        """Show the applied value again, dropping what was typed."""
        self._typed = None
        self.lineEdit().setText(self._shown_text(self.value()))
        self._end_edit()

    def leave(self) -> None:
        """End the edit and give the keyboard back to the window (the image's shortcuts)."""
        self._end_edit()
        self.clearFocus()
        self.left.emit()

    def _show_clamped(self) -> bool:
        """If the typed text is a number out of range, show it clamped (not applied yet); True if it was."""
        v = self._parse(self.text())
        if v is None or self.minimum() <= round(v, self.decimals()) <= self.maximum():
            return False
        end = min(max(v, self.minimum()), self.maximum())
        unit = self.suffix()
        self.lineEdit().setText(self._shown_text(end))
        self.lineEdit().setModified(True)
        self.selectAll()
        above = v > self.maximum()
        self.clamped.emit(
            f"{v:g}{unit} is {'above' if above else 'below'} {self._where(above)}: {self.name} "
            f"shown as {self.textFromValue(end)}{unit}, not applied yet; Enter applies it, Esc keeps "
            f"{self.textFromValue(self.value())}{unit}"
        )
        return True

    def event(self, event: QEvent) -> bool:
        kind = event.type()
        if kind == QEvent.Type.ShortcutOverride and isinstance(event, QKeyEvent):
            mods = event.modifiers() & ~Qt.KeyboardModifier.KeypadModifier
            if event.key() == K.Key_Escape:
                event.accept()  # Esc reverts this box (the window's Esc, cancel loading, comes next time)
                return True
            if (
                event.key() in WINDOW_KEYS
                and mods in (Qt.KeyboardModifier.NoModifier, Qt.KeyboardModifier.ShiftModifier)
                and not self.editing
            ):
                event.ignore()  # not being edited: the window's shortcut takes the key
                return True
        if kind == QEvent.Type.KeyPress and isinstance(event, QKeyEvent):
            if event.key() == K.Key_Escape:
                self.revert()
                self.leave()
                return True
            if event.key() in _COMMIT_KEYS and self.lineEdit().isModified() and self._show_clamped():
                return True  # shown clamped, not applied: the next Enter or Tab applies it
            if event.key() in (K.Key_Return, K.Key_Enter):
                result = super().event(event)  # applies the value (editingFinished)
                self.leave()
                return result
        return super().event(event)

    def _number_text(self, text: str) -> str:
        suffix, prefix = self.suffix().strip(), self.prefix().strip()
        t = text.strip()
        if suffix and t.endswith(suffix):
            t = t[: len(t) - len(suffix)]
        if prefix and t.startswith(prefix):
            t = t[len(prefix) :]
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

    def validate(self, text: str, pos: int) -> tuple[QValidator.State, str, int]:
        if self._parse(text) is not None:
            return QValidator.State.Acceptable, text, pos
        if _PARTIAL_NUMBER.fullmatch(self._number_text(text)):
            return QValidator.State.Intermediate, text, pos  # "", "-", "1e": on the way to a number
        return QValidator.State.Invalid, text, pos

    def valueFromText(self, text: str) -> float:
        v = self._parse(text)
        if v is None:
            return self.value()
        self._typed = v
        return min(max(round(v, self.decimals()), self.minimum()), self.maximum())

    def _where(self, above: bool) -> str:
        """The range's name for a message: "the volume's values (-1024–3071 HU)"."""
        if self.range_name is None:
            return f"the {'largest' if above else 'smallest'} value allowed"
        return (
            f"{self.range_name} ({self.textFromValue(self.minimum())}–"
            f"{self.textFromValue(self.maximum())}{self.suffix()})"
        )

    def _report_clamp(self) -> None:
        typed, self._typed = self._typed, None
        if typed is None or self.minimum() <= round(typed, self.decimals()) <= self.maximum():
            return
        unit = self.suffix()
        above = typed > self.maximum()
        end = self.maximum() if above else self.minimum()
        self.clamped.emit(
            f"{typed:g}{unit} is {'above' if above else 'below'} {self._where(above)}: {self.name} "
            f"set to {self.textFromValue(end)}{unit}"
        )
