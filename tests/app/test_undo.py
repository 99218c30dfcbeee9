"""Undo and redo in the window: Ctrl+Z / Ctrl+Shift+Z and the Edit menu; a slider, trackball, window or pan drag
and a wheel gesture are one step each."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
from PySide6.QtGui import QWheelEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from fvr_core import named_view
from tests.app.test_main_window import L, M, N, drag, send_mouse, settle, slider_handle_centre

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


def wheel(canvas, pos: QPoint, notches: int = 1) -> None:
    """A real wheel event (``notches`` of 120) at ``pos`` on the canvas."""
    ev = QWheelEvent(
        QPointF(pos),
        QPointF(canvas.mapToGlobal(pos)),
        QPoint(0, 0),
        QPoint(0, 120 * notches),
        Qt.MouseButton.NoButton,
        Qt.KeyboardModifier.NoModifier,
        Qt.ScrollPhase.NoScrollPhase,
        False,
    )
    QApplication.sendEvent(canvas, ev)


def test_wheel_notches_in_a_row_and_a_pan_drag_are_one_step_each(loaded, qtbot) -> None:
    """Issue 17: undo covers zoom and pan; a wheel gesture (several notches) and a middle drag are one step."""
    win = loaded
    settle(qtbot, win)
    _activate(qtbot, win)
    canvas = win.canvas
    f0 = canvas.framing()
    assert not win.act_undo.isEnabled()
    c = canvas.rect().center()
    at = QPoint(c.x() + 60, c.y() - 40)
    with qtbot.waitSignal(canvas.framing_change_finished, timeout=5000):
        for _ in range(3):
            wheel(canvas, at)
            qtbot.wait(60)
    f1 = canvas.framing()
    assert f1[0] == pytest.approx(f0[0] * 2.0 ** (3 * 120 / 600))
    assert win.act_undo.isEnabled() and win.act_undo.text() == "&Undo zoom/pan change"
    with qtbot.waitSignal(canvas.framing_change_finished, timeout=5000):
        drag(qtbot, canvas, [c, QPoint(c.x() + 30, c.y() + 10), QPoint(c.x() + 70, c.y() + 25)], button=M)
    f2 = canvas.framing()
    assert f2[0] == pytest.approx(f1[0]) and f2[1] > f1[1] and f2[2] > f1[2]
    _activate(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)  # the pan
    np.testing.assert_allclose(canvas.framing(), f1, rtol=1e-6, atol=1e-6)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)  # the three notches at once
    np.testing.assert_allclose(canvas.framing(), f0, rtol=1e-6, atol=1e-6)
    assert canvas.zoom == pytest.approx(f0[0]) and not win.act_undo.isEnabled()
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL | SHIFT)
    np.testing.assert_allclose(canvas.framing(), f1, rtol=1e-6, atol=1e-6)
    qtbot.wait(600)  # the restored framing is no new step (the redo step of the pan stays)
    assert win.act_redo.isEnabled() and win.act_redo.text() == "&Redo zoom/pan change"
    settle(qtbot, win)


def test_a_zoom_undone_at_once_goes_back_before_it(loaded, qtbot) -> None:
    """Ctrl+Z right after the wheel (before the gesture counts as finished) undoes that zoom, not the step before."""
    win = loaded
    settle(qtbot, win)
    _activate(qtbot, win)
    canvas = win.canvas
    QTest.keyClick(win, Qt.Key.Key_3)  # left view: a step
    f0 = canvas.framing()
    wheel(canvas, canvas.rect().center(), 2)
    qtbot.waitUntil(lambda: not canvas._zoom_timer.isActive(), timeout=3000)
    win.history.undo()  # the Edit menu's action, within the settle time
    np.testing.assert_allclose(canvas.framing(), f0, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(win.state.rotation, named_view("left"), atol=1e-9)
    settle(qtbot, win)


def test_a_window_drag_and_a_typed_width_are_steps(loaded, qtbot) -> None:
    """The grey window (Ctrl+left drag, the level/width boxes) is undone too; a drag is one step."""
    win = loaded
    settle(qtbot, win)
    _activate(qtbot, win)
    canvas = win.canvas
    w0 = win.state.display.window
    assert win.state.display.auto_window
    c = canvas.rect().center()
    points = [QPoint(c.x() + dx, c.y() + dx // 4) for dx in range(0, 121, 20)]
    drag(qtbot, canvas, points, modifiers=CTRL)
    w1 = win.state.display.window
    assert not win.state.display.auto_window and w1[1] - w1[0] > 1.2 * (w0[1] - w0[0])
    assert win.act_undo.text() == "&Undo grey window change"
    box = win.controls.display_box.width
    scale = win.controls.display_box.scale
    qtbot.waitUntil(lambda: box.value() == pytest.approx((w1[1] - w1[0]) / scale, rel=1e-3), timeout=2000)
    qtbot.mouseClick(box.lineEdit(), L, pos=box.lineEdit().rect().center())
    qtbot.wait(20)
    QTest.keyClicks(box, box.textFromValue(2 * box.value()))
    QTest.keyClick(box, Qt.Key.Key_Return)
    w2 = win.state.display.window
    assert w2[1] - w2[0] == pytest.approx(2 * (w1[1] - w1[0]), rel=1e-2)
    _activate(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)
    np.testing.assert_allclose(win.state.display.window, w1, rtol=1e-9)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)  # the whole drag: back to the auto window fitted to the image
    assert win.state.display.auto_window and win.act_auto.isChecked()
    np.testing.assert_allclose(win.state.display.window, w0, rtol=1e-9)
    assert not win.act_undo.isEnabled()
    shown = (w0[1] - w0[0]) / scale
    qtbot.waitUntil(lambda: box.value() == pytest.approx(shown, rel=1e-3), timeout=2000)  # the box follows
    settle(qtbot, win)


def test_effects_changes_are_steps_undone_with_the_image(loaded, qtbot) -> None:
    """Issue 19: a class preset chosen with the keyboard and a depth-cue slider drag are one step each; Ctrl+Z
    puts the effects, the panel and the image back, Ctrl+Shift+Z redoes."""
    from fvr_core.effects import EffectsFrame
    from fvr_core.reference import relative_error

    win = loaded
    settle(qtbot, win)
    grey = win.scheduler.frame.image.copy()

    def shown_depth() -> float:
        """The depth cue of the settled frame shown (-1 while it is not settled)."""
        frame = win.scheduler.frame
        return frame.effects.depth if isinstance(frame, EffectsFrame) and win.scheduler.is_settled() else -1.0

    panel, model = win.effects.panel, win.effects.model
    win.effects.dock.raise_()
    panel.preset.setFocus()
    QTest.keyClick(panel.preset, Qt.Key.Key_Down)  # the first preset
    name = panel.preset.currentData()
    assert name and model.preset == name and model.effects.classes
    qtbot.waitUntil(
        lambda: isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.is_settled(), timeout=30_000
    )
    coloured = win.scheduler.frame.rgb.copy()
    assert win.act_undo.text() == "&Undo colour classes change"
    slider = panel.depth
    c = slider_handle_centre(slider)
    end = QPoint(slider.width() - 4, c.y())
    drag(qtbot, slider, [c, *(QPoint(int(x), c.y()) for x in np.linspace(c.x(), end.x(), 8)[1:])], wait_ms=30)
    assert model.effects.depth > 0.9
    qtbot.waitUntil(lambda: shown_depth() > 0.9, timeout=60_000)
    cued = win.scheduler.frame.rgb.copy()
    assert relative_error(cued, coloured) > 0.05
    assert win.act_undo.text() == "&Undo depth cue change"

    _activate(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)  # the whole drag at once
    assert model.effects.depth == 0.0 and model.effects.classes and panel.depth.value() == 0
    qtbot.waitUntil(lambda: shown_depth() == 0.0, timeout=60_000)
    assert relative_error(win.scheduler.frame.rgb, coloured) < 1e-4  # the image is back
    assert win.act_undo.text() == "&Undo colour classes change"
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL)
    assert not model.effects.active and panel.preset.currentIndex() == 0 and not win.act_undo.isEnabled()
    qtbot.waitUntil(
        lambda: not isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.is_settled(), timeout=60_000
    )
    assert relative_error(win.scheduler.frame.image, grey) < 1e-4  # grey again
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL | SHIFT)
    assert model.preset == name and panel.preset.currentData() == name and model.effects.classes
    QTest.keyClick(win, Qt.Key.Key_Z, CTRL | SHIFT)
    assert model.effects.depth > 0.9 and panel.depth.value() > 90
    qtbot.waitUntil(lambda: shown_depth() > 0.9, timeout=60_000)
    assert relative_error(win.scheduler.frame.rgb, cued) < 1e-4


def test_a_crop_is_a_step_undone_back_to_the_whole_volume(loaded, qtbot) -> None:
    """Ctrl+Z after a crop builds (or takes from the cache) the uncropped spectra; the steps before the crop
    stay undoable, and redo crops the same voxels again."""
    win = loaded
    settle(qtbot, win)
    win.state.set_threshold(500.0)  # a step before the crop
    settle(qtbot, win)
    win.canvas.set_framing((1.7, 4.0, -3.0))  # zoomed and panned before the crop
    win.history.record()
    before = win.canvas.framing()
    info = win.state.info
    box = np.asarray(info.full_box_mm, float).copy()
    box[2, 1] = box[2].mean()  # the lower half along z
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        win.opener.crop(box)
    settle(qtbot, win)
    cropped = win.state.info.crop
    assert cropped is not None
    qtbot.wait(1000)  # the crop's zoom to fit has come to rest: it is part of the crop's step
    _activate(qtbot, win)
    assert win.act_undo.text() == "&Undo zoom/pan and crop change"
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        QTest.keyClick(win, Qt.Key.Key_Z, CTRL)
    settle(qtbot, win)
    assert win.state.info.crop is None and win.state.transfer.lo == 500.0
    np.testing.assert_allclose(win.canvas.framing(), before, atol=1e-6)  # not the uncropped volume's fit
    assert win.act_undo.text() == "&Undo zoom/pan change"  # the history before the crop is kept
    assert win.act_redo.text() == "&Redo zoom/pan and crop change"
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        QTest.keyClick(win, Qt.Key.Key_Z, CTRL | SHIFT)
    settle(qtbot, win)
    assert win.state.info.crop["index_ranges"] == cropped["index_ranges"]
    qtbot.wait(1000)
    assert win.act_undo.text() == "&Undo zoom/pan and crop change"  # the crop's own install made no extra step
