"""StatusLine: status-bar messages that stay long enough to read ("Saved ...", a clamped value) although the
renderer's notices ("Refining…", "Exact image…") follow a moment later."""

from __future__ import annotations

import time

from PySide6.QtCore import QObject, QTimer
from PySide6.QtWidgets import QStatusBar

__all__ = ["StatusLine", "HOLD_S"]

#: seconds a held message stays before a notice may replace it
HOLD_S = 4.0


class StatusLine(QObject):
    """``show(text, ms)`` shows a notice unless a held message is still being read, in which case the latest
    notice waits until then; ``hold(text, ms)`` shows a message the user asked for and keeps it HOLD_S seconds."""

    def __init__(self, bar: QStatusBar, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._bar = bar
        self._held_until = 0.0
        self._waiting: tuple[str, int] | None = None
        self._timer = QTimer(self, singleShot=True)
        self._timer.timeout.connect(self._show_waiting)

    def show(self, text: str, ms: int = 0) -> None:
        left = self._held_until - time.monotonic()
        if left > 0:
            self._waiting = (text, int(ms))  # the latest notice wins
            self._timer.start(int(left * 1000) + 1)
            return
        self._bar.showMessage(text, int(ms))

    def hold(self, text: str, ms: int = 8000) -> None:
        self._waiting = None
        self._timer.stop()
        self._bar.showMessage(text, int(ms))
        self._held_until = time.monotonic() + min(HOLD_S, ms / 1000.0 if ms > 0 else HOLD_S)

    def _show_waiting(self) -> None:
        waiting, self._waiting = self._waiting, None
        if waiting is not None:
            self._bar.showMessage(*waiting)
