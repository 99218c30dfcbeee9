"""Keys that behave, checked with real X input (issue 17): key presses and clicks go through the X server, so
Qt's focus handling and shortcut overrides see them as a user's, not as QTest's events posted to a widget."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtWidgets import QApplication

from fvr_core import named_view
from tests.app.test_main_window import settle
from tests.app.xinput import XInput, x_input_problem

pytestmark = [pytest.mark.gui, pytest.mark.skipif(x_input_problem() is not None, reason=str(x_input_problem()))]


@pytest.fixture()
def x(loaded, qtbot):
    win = loaded
    settle(qtbot, win)
    win.activateWindow()
    win.raise_()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    xin = XInput()
    yield xin
    xin.close()


def _wait(qtbot, ms: int = 150) -> None:
    qtbot.wait(ms)  # the X server delivers, Qt reads its socket


def _click_text(qtbot, x: XInput, box) -> None:
    edit = box.lineEdit()
    centre = edit.mapToGlobal(edit.rect().center())
    x.click(centre.x(), centre.y())
    _wait(qtbot)


def test_real_keys_focus_trap_and_esc(loaded, x, qtbot) -> None:
    win = loaded
    box = win.controls.threshold.spin
    tau = win.state.transfer.lo
    x.key("3")  # the image has the keys: left view
    qtbot.waitUntil(lambda: np.allclose(win.state.rotation, named_view("left")), timeout=3000)
    settle(qtbot, win)
    _click_text(qtbot, x, box)
    assert box.hasFocus() and box.editing
    x.type("1234")
    x.key("r")  # not a number: refused while editing, and no view reset
    x.key("bracketright")  # no threshold step while editing
    _wait(qtbot)
    assert box.lineEdit().text().startswith("1234")
    np.testing.assert_allclose(win.state.rotation, named_view("left"))
    assert win.state.transfer.lo == tau
    x.key("Escape")
    _wait(qtbot)
    assert box.text() == box.textFromValue(tau) + box.suffix() and win.state.transfer.lo == tau
    assert not box.hasFocus() and QApplication.focusWidget() is not box
    assert win.isActiveWindow()
    x.key("5")  # the keys are back with the image: superior view
    qtbot.waitUntil(lambda: np.allclose(win.state.rotation, named_view("superior")), timeout=3000)
    x.key("bracketright")
    qtbot.waitUntil(lambda: win.state.transfer.lo > tau, timeout=3000)
    settle(qtbot, win)


def test_real_keys_out_of_range_shown_clamped_before_applied(loaded, x, qtbot) -> None:
    win = loaded
    box = win.controls.threshold.spin
    tau = win.state.transfer.lo
    hi = win.state.info.value_range[1]
    _click_text(qtbot, x, box)
    x.type("99999")
    x.key("Return")
    _wait(qtbot)
    assert win.state.transfer.lo == tau  # shown clamped, not applied
    assert box.lineEdit().text() == box.textFromValue(hi) + box.suffix() and box.hasFocus()
    assert "shown as" in win.statusBar().currentMessage()
    x.key("Escape")  # keeps the old value, leaves the box
    _wait(qtbot)
    assert win.state.transfer.lo == tau and not box.hasFocus()
    assert box.text() == box.textFromValue(tau) + box.suffix()
    _click_text(qtbot, x, box)
    x.type("99999")
    x.key("Tab")  # Tab shows it clamped too
    _wait(qtbot)
    assert win.state.transfer.lo == tau and box.hasFocus()
    x.key("Tab")  # and applies it on the second press
    _wait(qtbot)
    assert win.state.transfer.lo == pytest.approx(hi)
    settle(qtbot, win)


def test_real_keys_in_the_level_box_and_ctrl_z(loaded, x, qtbot) -> None:
    """The display box's level: the same rules; Ctrl+Z outside the box undoes the applied level."""
    win = loaded
    box = win.controls.display_box.level
    level0 = box.value()
    _click_text(qtbot, x, box)
    assert box.hasFocus() and box.editing
    x.type("4")  # a digit in a box being edited, not the right view
    _wait(qtbot)
    np.testing.assert_allclose(win.state.rotation, named_view("anterior"))
    x.key("Escape")
    _wait(qtbot)
    assert box.value() == pytest.approx(level0) and not box.hasFocus() and win.state.display.auto_window
    _click_text(qtbot, x, box)
    x.type(box.textFromValue(level0 * 1.5))
    x.key("Return")
    _wait(qtbot)
    assert not win.state.display.auto_window and not box.hasFocus()
    x.key("z", "Control_L")
    _wait(qtbot)
    assert win.state.display.auto_window
    qtbot.waitUntil(lambda: box.value() == pytest.approx(level0, rel=1e-3), timeout=3000)
    settle(qtbot, win)


def test_real_view_keys_work_in_every_control_that_is_not_a_text_field(loaded, x, qtbot) -> None:
    """With the keyboard focus on any button, slider, check box or list of the side panels (not a number box
    being edited), the view keys still turn the view."""
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QAbstractSpinBox, QLineEdit, QWidget

    win = loaded
    focusable = [
        w
        for w in win.findChildren(QWidget)
        if w.isVisible()
        and w.isEnabled()
        and w.focusPolicy() & Qt.FocusPolicy.TabFocus
        and not isinstance(w, (QAbstractSpinBox, QLineEdit))
        and w.window() is win
    ]
    assert len(focusable) >= 5
    views = [("3", "left"), ("4", "right")]
    failed = []
    for n, w in enumerate(focusable):
        w.setFocus(Qt.FocusReason.TabFocusReason)
        qtbot.waitUntil(w.hasFocus, timeout=2000)
        key, view = views[n % 2]
        x.key(key)
        _wait(qtbot, 80)
        if not np.allclose(win.state.rotation, named_view(view)):
            failed.append(f"{type(w).__name__} {w.objectName() or w.toolTip()[:40]!r}")
    assert not failed, f"the view keys did nothing with the focus on: {failed}"
    settle(qtbot, win)
