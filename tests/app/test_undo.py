"""Undo and redo in the window: Ctrl+Z / Ctrl+Shift+Z and the Edit menu; a slider or trackball drag is one step."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPoint, Qt
from PySide6.QtTest import QTest

from fvr_core import named_view
from tests.app.test_main_window import L, N, drag, send_mouse, settle, slider_handle_centre

pytestmark = pytest.mark.gui
CTRL, SHIFT = Qt.KeyboardModifier.ControlModifier, Qt.KeyboardModifier.ShiftModifier


def _activate(qtbot, win) -> None:
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)


def test_a_slider_drag_is_one_step_undone_by_ctrl_z(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    _activate(qtbot, win)
    tau0 = win.state.transfer.lo
    assert not win.act_undo.isEnabled()
    slider = win.controls.threshold.slider
    start = slider_handle_centre(slider)
    points = [QPoint(int(x), start.y()) for x in np.linspace(start.x(), slider.width() - 4, 12)]
    drag(qtbot, slider, points, wait_ms=30)
    settle(qtbot, win)
    tau1 = win.state.transfer.lo
    assert tau1 > tau0 + 100
    assert win.act_undo.isEnabled() and win.act_undo.text() == "&Undo transfer function change"
    _activate(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)
    assert win.state.transfer.lo == tau0  # the whole drag at once
    assert win.controls.threshold.value() == pytest.approx(tau0)  # the panel follows
    assert not win.act_undo.isEnabled() and win.act_redo.isEnabled()
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL | SHIFT)
    assert win.state.transfer.lo == tau1
    settle(qtbot, win)
    assert win.scheduler.frame.transfer.lo == tau1  # the renderer shows the redone state


def test_a_trackball_drag_and_a_view_key_are_steps(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    _activate(qtbot, win)
    r0 = win.state.rotation
    canvas = win.canvas
    c = canvas.rect().center()
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, L, L)
    for dx in range(20, 161, 20):
        qtbot.wait(25)
        send_mouse(canvas, QEvent.Type.MouseMove, QPoint(c.x() + dx, c.y() + dx // 3), N, L)
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, QPoint(c.x() + 160, c.y() + 53), L, N)
    r1 = win.state.rotation
    assert not np.allclose(r1, r0, atol=1e-3)
    _activate(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_3)  # left view
    np.testing.assert_allclose(win.state.rotation, named_view("left"))
    assert win.act_undo.text() == "&Undo view change"
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)
    np.testing.assert_allclose(win.state.rotation, r1, atol=1e-9)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)  # the drag, at once
    np.testing.assert_allclose(win.state.rotation, r0, atol=1e-9)
    assert not win.act_undo.isEnabled()
    settle(qtbot, win)


def test_the_edit_menu_undoes_and_redoes(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    win.state.set_threshold(700.0)
    edit = next(a.menu() for a in win.menuBar().actions() if a.text() == "&Edit")
    texts = [a.text() for a in edit.actions() if not a.isSeparator()]
    assert texts[:2] == ["&Undo transfer function change", "&Redo"]
    win.act_undo.trigger()
    assert win.state.transfer.lo != 700.0 and win.act_redo.text() == "&Redo transfer function change"
    win.act_redo.trigger()
    assert win.state.transfer.lo == 700.0
    settle(qtbot, win)
