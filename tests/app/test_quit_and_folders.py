"""Smaller items of issue 17: the first save dialog opens in the user's pictures (or documents) folder, not the
data's; Quit during a load takes the window away at once instead of freezing it until the load notices."""

from __future__ import annotations

import os
import time

import pytest
from PySide6.QtCore import QEvent, QObject, QTimer
from PySide6.QtWidgets import QApplication, QFileDialog

from app.exporting import default_export_folder
from tests.app.test_main_window import settle

pytestmark = pytest.mark.gui


def test_first_save_dialog_opens_in_the_pictures_folder(window, phantom_nrrd, open_and_wait, qtbot) -> None:
    win = window
    open_and_wait(win, path=phantom_nrrd)
    settle(qtbot, win)
    seen: dict = {}

    def look() -> None:
        dialogs = [w for w in QApplication.topLevelWidgets() if isinstance(w, QFileDialog) and w.isVisible()]
        if not dialogs:
            QTimer.singleShot(50, look)
            return
        seen["folder"] = dialogs[0].directory().absolutePath()
        dialogs[0].reject()

    QTimer.singleShot(50, look)
    win.exporter.save_dialog()  # the real dialog (Qt's own under Xvfb), rejected once it is up
    expected = default_export_folder()
    assert os.path.realpath(seen["folder"]) == os.path.realpath(expected)
    assert os.path.realpath(seen["folder"]) != os.path.realpath(phantom_nrrd.parent)


class _HideTime(QObject):
    def __init__(self) -> None:
        super().__init__()
        self.at: float | None = None

    def eventFilter(self, obj, event) -> bool:
        if event.type() == QEvent.Type.Hide and self.at is None:
            self.at = time.perf_counter()
        return False


def test_quit_during_a_load_takes_the_window_away_at_once(window, qtbot) -> None:
    win = window
    with qtbot.waitSignal(win.service.prepare_started, timeout=10_000):
        win.opener.open_phantom((200, 200, 180))  # seconds of work that checks its cancel flag only now and then
    qtbot.wait(800)
    assert win.state.info is None  # still loading
    hidden = _HideTime()
    win.installEventFilter(hidden)
    t0 = time.perf_counter()
    win.close()
    total = time.perf_counter() - t0
    assert hidden.at is not None
    print(
        f"Quit during a load: window hidden after {1e3 * (hidden.at - t0):.0f} ms, threads stopped after {total:.2f} s"
    )
    assert hidden.at - t0 < 0.3
