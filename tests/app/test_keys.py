"""Keys that behave: the view keys work unless a field is being edited; Esc reverts a field and gives the keys
back to the image; a value typed out of range is shown clamped before it is applied (real clicks and keys)."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QStyle, QStyleOptionSpinBox

from fvr_core import named_view
from tests.app.test_main_window import settle

pytestmark = pytest.mark.gui
L = Qt.MouseButton.LeftButton


def _ready(qtbot, win):
    settle(qtbot, win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    return win.controls.threshold.spin


def _click_text(qtbot, box) -> None:
    """A click into the box's text, as a user starts typing a value."""
    qtbot.mouseClick(box.lineEdit(), L, pos=box.lineEdit().rect().center())
    qtbot.wait(20)  # the click selects the text (after the press placed the cursor)


def test_esc_reverts_the_field_and_the_view_keys_work_again(loaded, qtbot) -> None:
    win = loaded
    box = _ready(qtbot, win)
    tau = win.state.transfer.lo
    _click_text(qtbot, box)
    assert box.hasFocus() and box.editing and box.lineEdit().selectedText() == box.textFromValue(tau)
    QTest.keyClicks(box, "1234")  # typed over the selection; 1-4 are digits while editing, not views
    assert box.lineEdit().text().startswith("1234")
    np.testing.assert_allclose(win.state.rotation, named_view("anterior"))
    QTest.keyClick(box, Qt.Key.Key_BracketRight)  # not a number: refused, and no threshold step while editing
    assert win.state.transfer.lo == tau
    QTest.keyClick(box, Qt.Key.Key_Escape)
    assert box.value() == pytest.approx(tau) and box.text() == box.textFromValue(tau) + box.suffix()
    assert win.state.transfer.lo == tau and not box.hasFocus()
    assert QApplication.focusWidget() is None or not isinstance(QApplication.focusWidget(), type(box))
    QTest.keyClick(win, Qt.Key.Key_3)  # the image has the keys: left view
    np.testing.assert_allclose(win.state.rotation, named_view("left"))
    settle(qtbot, win)


def test_view_keys_work_in_a_field_that_is_not_being_edited(loaded, qtbot) -> None:
    win = loaded
    box = _ready(qtbot, win)
    opt = QStyleOptionSpinBox()
    box.initStyleOption(opt)
    up = box.style().subControlRect(QStyle.ComplexControl.CC_SpinBox, opt, QStyle.SubControl.SC_SpinBoxUp, box)
    tau = win.state.transfer.lo
    qtbot.mouseClick(box, L, pos=up.center())  # the arrow: a step, the box has the focus, nothing is typed
    assert box.hasFocus() and not box.editing and win.state.transfer.lo > tau
    stepped = win.state.transfer.lo
    text = box.text()
    QTest.keyClick(box, Qt.Key.Key_4)  # right view, not a "4" in the box
    np.testing.assert_allclose(win.state.rotation, named_view("right"))
    QTest.keyClick(box, Qt.Key.Key_BracketRight)  # tau one step up
    assert win.state.transfer.lo > stepped and box.text() != text  # the box shows the new value
    QTest.keyClick(box, Qt.Key.Key_R)  # reset view
    np.testing.assert_allclose(win.state.rotation, named_view("anterior"))
    assert "4" not in box.text().replace(box.textFromValue(box.value()), "")
    settle(qtbot, win)


def test_out_of_range_is_shown_clamped_before_it_is_applied(loaded, qtbot) -> None:
    win = loaded
    box = _ready(qtbot, win)
    tau = win.state.transfer.lo
    hi = win.state.info.value_range[1]
    _click_text(qtbot, box)
    QTest.keyClicks(box, "99999")
    QTest.keyClick(box, Qt.Key.Key_Return)
    assert win.state.transfer.lo == tau  # not applied yet
    assert box.lineEdit().text() == box.textFromValue(hi) + box.suffix() and box.hasFocus()
    message = win.statusBar().currentMessage()
    assert "99999" in message and "shown as" in message and "Enter applies it" in message
    QTest.keyClick(box, Qt.Key.Key_Return)
    assert win.state.transfer.lo == pytest.approx(hi) and not box.hasFocus()  # applied; the keys are back
    QTest.keyClick(win, Qt.Key.Key_5)
    np.testing.assert_allclose(win.state.rotation, named_view("superior"))
    # Tab: the same, then on to the next field; Esc after the clamped view keeps the old value
    _click_text(qtbot, box)
    QTest.keyClicks(box, "-1e6")
    QTest.keyClick(box, Qt.Key.Key_Tab)
    assert box.hasFocus() and win.state.transfer.lo == pytest.approx(hi)
    QTest.keyClick(box, Qt.Key.Key_Escape)
    assert win.state.transfer.lo == pytest.approx(hi) and not box.hasFocus()
    _click_text(qtbot, box)
    QTest.keyClicks(box, "-1e6")
    QTest.keyClick(box, Qt.Key.Key_Tab)
    QTest.keyClick(box, Qt.Key.Key_Tab)
    assert win.state.transfer.lo == pytest.approx(win.state.info.value_range[0]) and not box.hasFocus()
    settle(qtbot, win)
