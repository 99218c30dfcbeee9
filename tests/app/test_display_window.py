"""The toolbar's view labels, the one auto-window control, and level/width in a unit a person reads (issue 17).

Real clicks and keys; the unit rule itself is tested in tests/fvr_core/test_display.py (window_unit).
"""

from __future__ import annotations

import dataclasses

import pytest
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QCheckBox, QPushButton, QToolBar, QToolButton

from tests.app.test_main_window import settle

pytestmark = pytest.mark.gui
L = Qt.MouseButton.LeftButton


def _toolbar_texts(win) -> list[str]:
    bar = win.findChild(QToolBar, "main_toolbar")
    return [bar.widgetForAction(a).text() for a in bar.actions() if isinstance(bar.widgetForAction(a), QToolButton)]


def test_toolbar_view_labels_are_readable(window) -> None:
    texts = _toolbar_texts(window)
    for label in ("Ant", "Post", "Left", "Right", "Sup", "Inf"):
        assert label in texts
    assert "Lef" not in texts and "Rig" not in texts and "Pos" not in texts


def test_one_auto_window_control_that_a_and_the_panel_button_toggle(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    panel = win.controls
    assert not [b for b in panel.findChildren(QCheckBox) if "auto" in b.text().lower()]
    assert not [b for b in panel.findChildren(QPushButton) if b.text() == "Fit"]
    button = panel.display_box.auto_button
    assert button.defaultAction() is win.act_auto and win.act_auto.isCheckable()
    assert win.state.display.auto_window and win.act_auto.isChecked() and button.isChecked()
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.canvas_container.setFocus()
    QTest.keyClick(win, Qt.Key.Key_A)  # A: off, the window stays as it is
    window0 = win.state.display.window
    assert not win.state.display.auto_window and not button.isChecked()
    win.state.set_display(window=(0.0, 1.0))  # some other window (as a Ctrl+drag would set)
    qtbot.mouseClick(button, L)  # the panel's button: on again, fitted to the image at once
    assert win.state.display.auto_window and win.act_auto.isChecked()
    assert win.state.display.window == pytest.approx(window0)
    typed_level = win.controls.level
    typed_level.setValue(typed_level.value() + 1.0)  # an edited level keeps the window: auto goes off
    assert not win.state.display.auto_window and not button.isChecked()


def _type(qtbot, box, text: str) -> None:
    qtbot.mouseClick(box.lineEdit(), L, pos=box.lineEdit().rect().center())
    qtbot.wait(20)
    box.lineEdit().selectAll()
    QTest.keyClicks(box.lineEdit(), text)
    QTest.keyClick(box.lineEdit(), Qt.Key.Key_Return)


def test_level_and_width_are_millimetres_of_water_for_ct(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    info = win.state.info
    assert info.units == "HU" and info.floor == -1024.0
    level, width = win.controls.level, win.controls.width
    assert level.suffix() == " mm water" and width.suffix() == " mm water"
    shown = level.value()
    assert shown == pytest.approx(win.state.display.level / 1024.0, abs=0.06)
    _type(qtbot, width, "50")
    _type(qtbot, level, "100")
    assert win.state.display.window == pytest.approx((75.0 * 1024.0, 125.0 * 1024.0))
    assert not win.state.display.auto_window


def test_level_and_width_are_per_cent_of_the_maximum_without_units(window, small_phantom, open_and_wait, qtbot):
    win = window
    plain = dataclasses.replace(small_phantom, units="", modality="", name="unitless")
    open_and_wait(win, plain)
    settle(qtbot, win)
    level, width = win.controls.level, win.controls.width
    # the side panel follows a shown frame within PANEL_MS (its refresh is throttled), not always at once
    qtbot.waitUntil(lambda: level.suffix() == " %", timeout=2_000)
    image_max = float(win.scheduler.frame.image.max())
    _type(qtbot, width, "40")
    _type(qtbot, level, "50")
    lo, hi = win.state.display.window
    assert (lo, hi) == pytest.approx((0.3 * image_max, 0.7 * image_max), rel=1e-3)
