"""The real window with a real renderer: opening, slider drags, rotation, modes and terms, export, cancel, errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QMimeData, QPoint, QPointF, QSettings, Qt, QUrl
from PySide6.QtGui import QDragEnterEvent, QDropEvent, QGuiApplication, QMouseEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QStyle, QStyleOptionSlider, QWidget

from fvr_core import TransferFunction, named_view

pytestmark = pytest.mark.gui

L, M, N = Qt.MouseButton.LeftButton, Qt.MouseButton.MiddleButton, Qt.MouseButton.NoButton


def send_mouse(
    widget: QWidget,
    kind: QEvent.Type,
    pos: QPoint,
    button: Qt.MouseButton,
    buttons: Qt.MouseButton,
    modifiers=Qt.KeyboardModifier.NoModifier,
) -> None:
    """Deliver a real mouse event (event filters included) at widget position ``pos``."""
    ev = QMouseEvent(kind, QPointF(pos), QPointF(widget.mapToGlobal(pos)), button, buttons, modifiers)
    QApplication.sendEvent(widget, ev)


def drag(
    qtbot, widget: QWidget, points: list[QPoint], button=L, modifiers=Qt.KeyboardModifier.NoModifier, wait_ms: int = 20
) -> None:
    """Press at points[0], move through the others (waiting between events), release at the last."""
    send_mouse(widget, QEvent.Type.MouseButtonPress, points[0], button, button, modifiers)
    for p in points[1:]:
        qtbot.wait(wait_ms)
        send_mouse(widget, QEvent.Type.MouseMove, p, N, button, modifiers)
    qtbot.wait(wait_ms)
    send_mouse(widget, QEvent.Type.MouseButtonRelease, points[-1], button, N, modifiers)


def slider_handle_centre(slider) -> QPoint:
    opt = QStyleOptionSlider()
    slider.initStyleOption(opt)
    rect = slider.style().subControlRect(
        QStyle.ComplexControl.CC_Slider, opt, QStyle.SubControl.SC_SliderHandle, slider
    )
    return rect.center()


def settle(qtbot, win, timeout: int = 30_000) -> None:
    """Wait for the final frame of the current state."""
    if win.scheduler.is_settled():
        return
    qtbot.waitSignal(win.view_settled, timeout=timeout).wait()


def export_and_wait(qtbot, win, path, **kwargs) -> bool:
    """Save image to ``path`` and wait for the files (the export renders in the render thread)."""
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        started = win.exporter.export_image(str(path), **kwargs)
        assert started
    return started


def set_and_settle(qtbot, win, tf: TransferFunction):
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.state.set_transfer(tf)
    return win.scheduler.frame


# ------------------------------------------------------------------------------------------------ opening
def test_open_file_shows_the_volume(window, qtbot, phantom_nrrd, open_and_wait) -> None:
    frame = open_and_wait(window, path=phantom_nrrd)
    info = window.state.info
    assert info is not None and info.name == "phantom_small.nrrd" and info.shape == (48, 48, 42)
    assert info.units == "HU"
    assert frame.quality == "final" and frame.image.shape == (128, 128)
    assert frame.transfer == TransferFunction.threshold(300.0)  # CT default
    np.testing.assert_allclose(frame.geometry.rotation, named_view("anterior"))
    assert window.controls.threshold.value() == pytest.approx(300.0)
    assert window.histogram.threshold_line.value() == pytest.approx(300.0)
    qtbot.waitUntil(lambda: window.panels.estimate is not None, timeout=5000)  # diagnostics follow the frame
    assert 0 <= window.panels.estimate["image_relative_error"] < 1
    assert "phantom_small.nrrd" in window.windowTitle()
    assert str(phantom_nrrd) in window.recent.paths()
    qtbot.waitUntil(lambda: window.canvas.frames_painted >= 1, timeout=5000)
    qtbot.waitUntil(lambda: window.histogram.effective_weight_data()[0].size > 10, timeout=5000)
    x, y = window.histogram.effective_weight_data()
    assert np.nanmax(y) > 0.5  # w_t drawn over the histogram
    # auto window/level on load: the window spans the image
    lo, hi = window.state.display.window
    assert lo <= 0 < hi <= frame.image.max() * 1.01


DATA = Path(os.environ.get("FVR_DATA_DIR", Path(__file__).resolve().parents[3] / "shared" / "data"))
BALL = DATA / "nrrd_tests" / "BallBinary30x30x30.nrrd"


@pytest.mark.skipif(not BALL.exists(), reason=f"real data not available: {BALL} is missing (set FVR_DATA_DIR)")
def test_open_real_nrrd_file(window, qtbot, open_and_wait) -> None:
    frame = open_and_wait(window, path=BALL)
    assert window.state.info.shape == (30, 30, 30)
    assert frame.image.max() > 0


def test_drop_a_file_opens_it(window, qtbot, phantom_nrrd) -> None:
    """A file dropped on the image (the GL canvas is a window of its own) reaches the main window."""
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(phantom_nrrd))])
    copy, none = Qt.DropAction.CopyAction, Qt.KeyboardModifier.NoModifier
    enter = QDragEnterEvent(QPointF(200, 200), copy, mime, L, none)
    QApplication.sendEvent(window.canvas, enter)
    assert enter.isAccepted()
    ev = QDropEvent(QPointF(200, 200), copy, mime, L, none)
    with qtbot.waitSignal(window.volume_loaded, timeout=60_000):
        QApplication.sendEvent(window.canvas, ev)
    assert window.state.info.name == "phantom_small.nrrd"
    text = QMimeData()
    text.setText("not a file")
    enter = QDragEnterEvent(QPointF(200, 200), copy, text, L, none)
    QApplication.sendEvent(window.canvas, enter)
    assert not enter.isAccepted()


def test_clicking_the_image_keeps_the_shortcuts(loaded, qtbot) -> None:
    """A click on the canvas goes through the window system; keyboard focus stays in the main window, so the
    view shortcuts still work."""
    win = loaded
    settle(qtbot, win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    c = win.canvas.rect().center()
    QTest.mouseClick(win.canvas, L, Qt.KeyboardModifier.NoModifier, c)
    qtbot.wait(50)
    assert QGuiApplication.focusWindow() is win.windowHandle()
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        QTest.keyClick(win, Qt.Key.Key_3)  # left view
    np.testing.assert_allclose(win.state.rotation, named_view("left"))


# ------------------------------------------------------------------------------------------- transfer
def test_slider_drag_energy_falls_as_tau_rises(loaded, qtbot, frame_energy) -> None:
    win = loaded
    set_and_settle(qtbot, win, TransferFunction.threshold(-600.0))
    slider = win.controls.threshold.slider
    shown = []
    win.frame_displayed.connect(shown.append)
    changed = []
    win.state.transfer_changed.connect(changed.append)
    start = slider_handle_centre(slider)
    end_x = slider.width() - 4
    points = [QPoint(int(x), start.y()) for x in np.linspace(start.x(), end_x, 15)]
    drag(qtbot, slider, points, wait_ms=30)
    settle(qtbot, win)
    assert len(changed) >= 5  # the drag went through the 'changed' (not finished) path
    assert win.state.transfer.lo > 1500  # dragged to the high end
    # UI and model agree
    assert win.controls.threshold.value() == pytest.approx(win.state.transfer.lo)
    assert win.histogram.threshold_line.value() == pytest.approx(win.state.transfer.lo)
    finals = sorted((f.transfer.lo, frame_energy(f)) for f in shown if f.quality == "final")
    assert len(finals) >= 3
    taus, energies = np.array(finals).T
    assert np.all(np.diff(energies) <= 0.02 * energies[0])  # energy falls as tau rises
    assert energies[-1] < 0.3 * energies[0]


def test_model_to_ui_and_keys(loaded, qtbot) -> None:
    win = loaded
    win.state.set_threshold(500.0)
    settle(qtbot, win)
    assert win.controls.threshold.value() == pytest.approx(500.0)
    assert win.controls.threshold.slider.value() > 0
    assert win.histogram.threshold_line.value() == pytest.approx(500.0)
    win.state.nudge_threshold(+10)
    assert win.state.transfer.lo > 500.0
    win.set_view("left")
    np.testing.assert_allclose(win.state.rotation, named_view("left"))
    settle(qtbot, win)
    assert win.canvas.frame.geometry.rotation[:, 2] == pytest.approx(named_view("left")[:, 2])


def test_histogram_line_drag_changes_threshold(loaded, qtbot) -> None:
    win = loaded
    line = win.histogram.threshold_line
    with qtbot.waitSignal(win.state.transfer_change_finished, timeout=5000):
        line.setValue(800.0)
        line.sigPositionChangeFinished.emit(line)  # what a released drag emits
    assert win.state.transfer.lo == pytest.approx(800.0)
    assert win.controls.threshold.value() == pytest.approx(800.0)


def test_change_mode(loaded, qtbot, frame_energy) -> None:
    win = loaded
    above = frame_energy(set_and_settle(qtbot, win, TransferFunction.threshold(300.0)))
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.controls.mode.setCurrentIndex(win.controls.mode.findData("below"))
    assert win.state.transfer.mode == "below" and win.scheduler.frame.transfer.mode == "below"
    below = frame_energy(win.scheduler.frame)
    everything = frame_energy(set_and_settle(qtbot, win, TransferFunction.threshold(win.state.info.value_range[0])))
    assert above + below == pytest.approx(everything, rel=0.05)  # the two halves add up
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.controls.mode.setCurrentIndex(win.controls.mode.findData("window"))
    tf = win.state.transfer
    assert tf.mode == "window" and tf.hi is not None and tf.hi >= tf.lo
    assert win.controls.window_hi.isVisibleTo(win.controls) and win.histogram.window_hi_line.isVisible()
    assert win.scheduler.frame.transfer == tf


def test_a_transfer_function_that_keeps_nothing_says_so(loaded, qtbot) -> None:
    """Keep below the minimum, or an empty window: the exact image is empty. The panel must not show a green
    0.00 % (or a number at all), the image line says why, and the auto window is not stretched over the leak."""
    win = loaded
    set_and_settle(qtbot, win, TransferFunction.threshold(300.0))
    window_before = win.state.display.window
    lo, hi = win.state.info.value_range
    for tf in (TransferFunction("below", lo), TransferFunction("window", hi + 10.0, hi + 10.0)):
        set_and_settle(qtbot, win, tf)
        qtbot.waitUntil(
            lambda: win.panels.estimate is not None and win.panels.estimate.get("kept_fraction") == 0.0, timeout=10_000
        )
        win.panels.refresh()
        assert "nothing kept" in win.controls.error_label.text() and "%" not in win.controls.error_label.text()
        assert "nothing kept" in win.panels.info_line()
        assert win.state.display.window == window_before  # not fitted to the truncation leak
    set_and_settle(qtbot, win, TransferFunction.threshold(300.0))
    qtbot.waitUntil(
        lambda: win.panels.estimate is not None and win.panels.estimate.get("kept_fraction", 0) > 0, timeout=10_000
    )
    win.panels.refresh()
    assert "%" in win.controls.error_label.text() and "nothing kept" not in win.panels.info_line()


def test_change_terms_rebuilds_in_background(loaded, qtbot) -> None:
    win = loaded
    rotation = named_view("left")
    win.state.set_rotation(rotation)
    settle(qtbot, win)
    win.controls.terms.setValue(4)
    win.controls.basis.setCurrentIndex(win.controls.basis.findData("fourier"))
    assert win.controls.rebuild.isEnabled()
    shown_while_building = []

    def on_frame(frame) -> None:
        if win.service.preparing is not None:
            shown_while_building.append(frame)

    win.frame_displayed.connect(on_frame)
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        win.controls.rebuild.click()
        assert win.service.preparing is not None
        for tau in (200.0, 400.0, 600.0):  # the current view stays usable meanwhile
            win.state.set_threshold(tau)
            qtbot.wait(30)
    settle(qtbot, win)
    assert win.state.info.n_spectra == 5 and win.state.info.basis == "fourier"
    assert not win.controls.rebuild.isEnabled()
    np.testing.assert_allclose(win.state.rotation, rotation)  # the same volume keeps its view
    assert win.state.transfer.lo == pytest.approx(600.0)
    qtbot.waitUntil(lambda: win.panels.estimate is not None, timeout=10_000)
    assert win.panels.estimate["paper_bound"] > 0.1  # t = 4: the paper's bound is 13.5 %
    if not shown_while_building:
        pytest.skip("the rebuild finished before a frame could be shown (machine too fast to observe)")


def test_rebuild_repeats_the_load_it_replaces(window, qtbot, phantom_nrrd, open_and_wait) -> None:
    """A volume opened downsampled (the too-large question's answer) was rebuilt from the full file: the
    rebuild now repeats the load (downsample, raw layout, series, spacing) with only the spectra changed."""
    win = window
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.opener.open_path(str(phantom_nrrd), downsample=2, spacing=(8.0, 8.0, 10.0))
    shape, spacing = win.state.info.shape, win.state.info.spacing
    assert shape == (24, 24, 21) and spacing == pytest.approx((16.0, 16.0, 20.0))
    win.controls.terms.setValue(5)
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        win.controls.rebuild.click()
    assert win.state.info.n_spectra == 6
    assert win.state.info.shape == shape and win.state.info.spacing == pytest.approx(spacing)
    settle(qtbot, win)


def type_into(qtbot, box, text: str) -> None:
    """Select a spin box's text, type ``text`` key by key and press Enter, as a user does."""
    box.setFocus()
    box.lineEdit().selectAll()
    QTest.keyClicks(box, text)
    QTest.keyClick(box, Qt.Key.Key_Return)


def test_typed_thresholds_out_of_range_are_clamped_with_a_message(loaded, qtbot) -> None:
    """Typing 99999 into the tau box used to drop the keystrokes past the range (it showed 9999 -> 999...)
    without a word; now the value is clamped to the volume's range and the status bar says so. Exponents work."""
    win = loaded
    settle(qtbot, win)
    lo, hi = win.state.info.value_range
    box = win.controls.threshold.spin
    type_into(qtbot, box, "99999")  # first shown clamped (see test_keys), applied by a second Enter
    message = win.statusBar().currentMessage()
    assert "99999" in message and "above the volume's values" in message and f"τ shown as {hi:g}" in message
    QTest.keyClick(box, Qt.Key.Key_Return)
    assert win.state.transfer.lo == pytest.approx(hi)
    type_into(qtbot, box, "1e2")
    assert win.state.transfer.lo == pytest.approx(100.0)
    type_into(qtbot, box, "-1e6")
    QTest.keyClick(box, Qt.Key.Key_Return)
    assert win.state.transfer.lo == pytest.approx(lo)
    assert "below the volume's values" in win.statusBar().currentMessage()
    type_into(qtbot, box, "x")  # not a number: the keystroke is refused, the value stays
    assert win.state.transfer.lo == pytest.approx(lo)
    settle(qtbot, win)


def test_window_width_stays_positive(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    type_into(qtbot, win.controls.width, "-5")  # shown clamped first, applied by a second Enter
    QTest.keyClick(win.controls.width, Qt.Key.Key_Return)
    width = win.state.display.width  # the box's smallest width is 0.1 of its unit (mm of water for the CT)
    assert 0 < width <= (0.1 + 1e-9) * win.controls.display_box.scale and not win.state.display.auto_window
    assert "below the smallest value allowed: the window width shown as" in win.statusBar().currentMessage()


def test_ctrl_drag_sets_window_and_level_without_rotating(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    canvas = win.canvas
    r0, (lo0, hi0) = win.state.rotation, win.state.display.window
    size = min(canvas.width(), canvas.height())
    c = canvas.rect().center()
    ctrl = Qt.KeyboardModifier.ControlModifier
    drag(qtbot, canvas, [c, QPoint(c.x() + 50, c.y()), QPoint(c.x() + 100, c.y())], modifiers=ctrl)
    lo1, hi1 = win.state.display.window
    assert hi1 - lo1 == pytest.approx((hi0 - lo0) * np.exp(200 / size), rel=1e-6)
    assert (lo1 + hi1) / 2 == pytest.approx((lo0 + hi0) / 2, abs=1e-6 * (hi0 - lo0))
    assert not win.state.display.auto_window
    drag(qtbot, canvas, [c, QPoint(c.x(), c.y() + 60)], modifiers=ctrl)
    lo2, hi2 = win.state.display.window
    assert (lo2 + hi2) / 2 == pytest.approx((lo1 + hi1) / 2 + (hi1 - lo1) * 60 / size, rel=1e-6)
    np.testing.assert_array_equal(win.state.rotation, r0)  # the trackball did not see the drags
    shown = (hi2 - lo2) / win.controls.display_box.scale  # the box shows the width in its unit (mm of water)
    qtbot.waitUntil(lambda: win.controls.width.value() == pytest.approx(shown, rel=1e-3), timeout=2000)
    # a right click in the middle of a window/level drag is not half given to the trackball (it would roll on
    # every later mouse move, its release having been taken)
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, L, L, ctrl)
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, Qt.MouseButton.RightButton, L | Qt.MouseButton.RightButton)
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, c, Qt.MouseButton.RightButton, L)
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, c, L, N, ctrl)
    assert not win.trackball.dragging and not win.window_level.dragging
    np.testing.assert_array_equal(win.state.rotation, r0)
    # and the other way round: Ctrl+left in the middle of a right-button roll does not start a window drag
    R = Qt.MouseButton.RightButton
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, R, R)
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, L, L | R, ctrl)
    assert not win.window_level.dragging
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, c, L, R, ctrl)
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, c, R, N)
    assert not win.trackball.dragging and not win.window_level.dragging
    settle(qtbot, win)
    r0 = win.state.rotation
    drag(qtbot, canvas, [c, QPoint(c.x() + 80, c.y())])  # without Ctrl the left drag still rotates
    settle(qtbot, win)
    assert not np.allclose(win.state.rotation, r0)


def test_resizing_the_window_repaints_the_image(loaded, qtbot) -> None:
    """Without a window manager (Xvfb) a resize brought no expose event: the image kept its old size in a
    corner of a black canvas until something else repainted it."""
    win = loaded
    settle(qtbot, win)
    for size in ((800, 600), (1400, 900)):
        qtbot.wait(100)
        before = win.canvas.paints
        win.resize(*size)
        qtbot.waitUntil(lambda before=before: win.canvas.paints > before and win.canvas.width() > 0, timeout=3000)
        image = win.canvas.grab_image()
        assert (image.width(), image.height()) == (
            win.canvas.width() * win.canvas.devicePixelRatio(),
            win.canvas.height() * win.canvas.devicePixelRatio(),
        )


def test_a_click_on_the_image_applies_a_typed_threshold(loaded, qtbot) -> None:
    """Typing 150 into the tau box and clicking the image used to leave the box focused and the value unapplied
    (the next view key typed into it)."""
    win = loaded
    settle(qtbot, win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    box = win.controls.threshold.spin
    box.setFocus()
    assert box.hasFocus()
    box.lineEdit().selectAll()
    QTest.keyClicks(box, "150")
    assert win.state.transfer.lo != 150.0
    c = win.canvas.rect().center()
    send_mouse(win.canvas, QEvent.Type.MouseButtonPress, c, L, L)
    send_mouse(win.canvas, QEvent.Type.MouseButtonRelease, c, L, N)
    assert win.state.transfer.lo == 150.0
    assert not box.hasFocus()
    settle(qtbot, win)


def test_mouse_and_key_thresholds_are_whole_numbers_on_integer_data(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    assert win.state.info.integer_values
    line = win.histogram.threshold_line
    line.setValue(132.798)
    line.sigPositionChangeFinished.emit(line)  # what a released drag of the threshold line emits
    assert win.state.transfer.lo == 133.0
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    QTest.keyClick(win, Qt.Key.Key_BracketRight)  # ] raises tau by one step
    assert float(win.state.transfer.lo).is_integer() and win.state.transfer.lo > 133.0
    settle(qtbot, win)


def test_the_histogram_spans_each_new_volume(loaded, qtbot, open_and_wait) -> None:
    """A volume with a wider value range than the last one showed only the last one's range (the old zoom
    limits clamped the new view range)."""
    from fvr_core import Volume

    win = loaded
    settle(qtbot, win)
    rng = np.random.default_rng(3)
    wide = Volume(rng.uniform(0, 20000, (24, 24, 24)).astype(np.float32), spacing=(2.0, 2.0, 2.0), name="wide")
    open_and_wait(win, wide)
    x0, x1 = win.histogram._plot.getPlotItem().viewRange()[0]
    lo, hi = win.state.info.value_range
    assert x0 <= lo and x1 >= hi and hi > 19000


def test_a_volume_opens_at_the_threshold_fvr_render_uses(window, qtbot, tmp_path, open_and_wait) -> None:
    from fvr_core import default_threshold

    data = np.full((24, 24, 24), 10, np.uint8)
    data[6:18, 6:18, 6:18] = 100
    data[10:14, 10:14, 10:14] = 120
    path = tmp_path / "obj.nrrd"
    import nrrd

    nrrd.write(
        str(path),
        data,
        {"space": "left-posterior-superior", "space directions": np.eye(3), "space origin": [0.0, 0.0, 0.0]},
    )
    open_and_wait(window, path=path)
    info = window.state.info
    assert window.state.transfer.lo == default_threshold(info.values, info.hist, info.floor, info.units)
    assert 100 < window.state.transfer.lo <= 120


def test_suppress_ringing_redraws_the_view_and_is_remembered(loaded, qtbot, tmp_path, monkeypatch) -> None:
    from fvr_core.antialias import suppress_ringing

    win = loaded
    settle(qtbot, win)
    assert win.scheduler.antialias and win.act_antialias.isChecked()  # on by default (fvr_core.antialias)
    assert win.scheduler.frame.antialiased
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.act_antialias.trigger()
    plain = win.scheduler.frame
    assert not plain.antialiased and QSettings().value("render/antialias") == "false"
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.act_antialias.trigger()
    smooth = win.scheduler.frame
    assert win.scheduler.antialias and smooth.antialiased and smooth.transfer == plain.transfer
    renderer = win.service._render_worker._renderer  # the pixel-footprint filter (tapered where it rings), >= 0
    want = suppress_ringing(plain.image, renderer.voxels_per_pixel(plain.geometry))
    np.testing.assert_allclose(smooth.image, want, atol=2e-3 * float(np.abs(plain.image).max()))
    assert QSettings().value("render/antialias") == "true"
    out = tmp_path / "smooth.npy"
    assert export_and_wait(qtbot, win, out)
    assert json.loads((tmp_path / "smooth.npy.json").read_text())["antialias"] is True
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.act_antialias.trigger()
    assert not win.scheduler.frame.antialiased


def test_shift_bracket_steps_ten_as_a_us_keyboard_sends_it(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.state.set_threshold(300.0)
    settle(qtbot, win)
    QTest.keyClick(win, Qt.Key.Key_BraceRight, Qt.KeyboardModifier.ShiftModifier)  # what Shift+] sends
    up = win.state.transfer.lo
    QTest.keyClick(win, Qt.Key.Key_BraceLeft, Qt.KeyboardModifier.ShiftModifier)
    assert up > 300.0 + 5 and win.state.transfer.lo == pytest.approx(300.0)
    settle(qtbot, win)


# ------------------------------------------------------------------------------------------- rotation
def test_drag_to_rotate_and_back(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    r0 = win.state.rotation
    image0 = win.scheduler.frame.image.copy()
    canvas = win.canvas
    c = canvas.rect().center()
    shown = []
    win.frame_displayed.connect(shown.append)
    # press, go right and back again without releasing
    send_mouse(canvas, QEvent.Type.MouseButtonPress, c, L, L)
    out = [QPoint(c.x() + dx, c.y() + dx // 4) for dx in range(0, 181, 20)]
    for p in out[1:] + out[::-1]:
        qtbot.wait(25)
        send_mouse(canvas, QEvent.Type.MouseMove, p, N, L)
        if p == out[-1]:
            qtbot.wait(150)
            r_far = win.state.rotation
    send_mouse(canvas, QEvent.Type.MouseButtonRelease, c, L, N)
    settle(qtbot, win)
    angle = np.degrees(np.arccos(np.clip((np.trace(r_far.T @ r0) - 1) / 2, -1, 1)))
    assert angle > 30  # the drag did rotate
    assert any(f.quality == "preview" for f in shown)  # previews while dragging
    np.testing.assert_allclose(win.state.rotation, r0, atol=1e-9)
    assert win.scheduler.frame.quality == "final"
    np.testing.assert_allclose(win.scheduler.frame.image, image0, rtol=1e-4, atol=1e-4 * float(np.abs(image0).max()))


def test_roll_keeps_the_viewing_direction(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    r0 = win.state.rotation
    c = win.canvas.rect().center()
    pts = [QPoint(c.x() + 120, c.y()), QPoint(c.x() + 100, c.y() + 60), QPoint(c.x(), c.y() + 120)]
    drag(qtbot, win.canvas, pts, button=Qt.MouseButton.RightButton)
    r1 = win.state.rotation
    np.testing.assert_allclose(r1[:, 2], r0[:, 2], atol=1e-9)
    assert abs(float(r1[:, 0] @ r0[:, 0])) < 0.2  # a quarter turn in the image plane
    settle(qtbot, win)
    assert win.scheduler.frame.quality == "final"


def test_zoom_pan_and_cursor(loaded, qtbot) -> None:
    win = loaded
    canvas = win.canvas
    z0, pan0 = canvas.zoom, canvas.pan
    assert z0 > 1.2  # fitted to the head, not to the field of view (the volume's diagonal)
    canvas.zoom_by(2.0)
    qtbot.waitUntil(lambda: not canvas._zoom_timer.isActive(), timeout=3000)
    assert canvas.zoom == pytest.approx(2 * z0) and canvas._zoom == pytest.approx(2 * z0)
    pan1 = canvas.pan
    c = canvas.rect().center()
    drag(qtbot, canvas, [c, QPoint(c.x() + 50, c.y() + 30)], button=M)
    assert canvas.pan == pytest.approx((pan1[0] + 50.0, pan1[1] + 30.0))
    np.testing.assert_allclose(win.state.rotation, named_view("anterior"))  # panning does not rotate
    win.act_fit.trigger()
    assert canvas.zoom == pytest.approx(z0) and canvas.pan == pytest.approx(pan0)
    send_mouse(canvas, QEvent.Type.MouseMove, c, N, N)
    text = win.cursor_label.text()
    assert "LPS" in text and "mm" in text


# ------------------------------------------------------------------------------------------- exporting
@pytest.mark.parametrize("ext", [".png", ".tif", ".npy"])
def test_export_with_sidecar_and_no_silent_overwrite(loaded, qtbot, tmp_path, monkeypatch, ext) -> None:
    win = loaded
    settle(qtbot, win)
    out = tmp_path / f"view{ext}"
    assert export_and_wait(qtbot, win, out)
    side = tmp_path / f"view{ext}.json"
    assert out.is_file() and side.is_file()
    record = json.loads(side.read_text())
    region = win.exporter.last_region  # what the canvas shows (tests/app/test_export_view.py checks it)
    assert record["geometry"] == region.geometry(win.scheduler.frame.geometry).to_dict()
    shape = tuple(region.shape)
    assert record["value_floor"] == pytest.approx(win.state.info.floor)
    assert record["transfer_function"] == win.scheduler.frame.transfer.to_dict()
    assert record["basis"] == "svd" and record["complex_spectra"] == 9
    assert 0 <= record["error_estimates"]["image_relative_error"] < 1
    assert "paper_bound" in record["error_estimates"] and "total_ms" in record["timings_ms"]
    if ext == ".npy":
        assert np.load(out).shape == shape and np.load(out).dtype == np.float32
    elif ext == ".tif":
        import tifffile

        data = tifffile.imread(out)
        assert data.dtype == np.uint16 and data.shape == shape
    else:
        from PIL import Image

        assert Image.open(out).size == shape[::-1]
    # a second export to the same name asks first; declining leaves the files alone
    before = (out.stat().st_mtime_ns, side.read_text())
    asked = []
    monkeypatch.setattr(win.exporter, "_confirm_overwrite", lambda paths: asked.append(paths) or False)
    win.state.set_threshold(900.0)
    settle(qtbot, win)
    assert not win.exporter.export_image(str(out))
    assert asked and (out.stat().st_mtime_ns, side.read_text()) == before
    monkeypatch.setattr(win.exporter, "_confirm_overwrite", lambda paths: True)
    assert export_and_wait(qtbot, win, out)
    assert json.loads(side.read_text())["transfer_function"]["lo"] == pytest.approx(900.0)


def test_turntable_gif(loaded, qtbot, tmp_path) -> None:
    import imageio.v3 as iio

    win = loaded
    settle(qtbot, win)
    out = tmp_path / "turn.gif"
    with qtbot.waitSignal(win.service.turntable_finished, timeout=60_000):
        win.exporter.export_turntable(str(out), n_frames=6, fps=10)
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 6 and frames.shape[1:3] == win.exporter.last_region.shape  # framed as the export
    assert not np.array_equal(frames[0], frames[1])  # it turns
    settle(qtbot, win)  # interaction resumes


def test_copy_to_clipboard(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    win.exporter.copy_image()
    image = QApplication.clipboard().image()
    assert (image.width(), image.height()) == win.scheduler.frame.image.shape[::-1]


# ------------------------------------------------------------------------------------- cancel, errors
def test_cancel_preprocessing_keeps_the_current_view(loaded, qtbot) -> None:
    win = loaded
    settle(qtbot, win)
    old = win.state.info
    progress = []
    win.service.prepare_progress.connect(lambda f, m: progress.append((f, m)))
    win.opener.open_phantom()  # full size: seconds of preprocessing
    qtbot.waitUntil(lambda: any(f > 0.12 for f, _ in progress), timeout=60_000)
    assert win.cancel_button.isVisible()
    with qtbot.waitSignal(win.service.prepare_cancelled, timeout=15_000):
        qtbot.mouseClick(win.cancel_button, L)
    assert win.state.info is old and not win.cancel_button.isVisible()
    win.state.set_threshold(700.0)  # still usable
    settle(qtbot, win)
    assert win.scheduler.frame.transfer.lo == pytest.approx(700.0)


def test_bad_file_shows_a_message_and_the_window_lives_on(loaded, qtbot, tmp_path) -> None:
    win = loaded
    bad = tmp_path / "broken.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n\n" + b"\0" * 100)
    with qtbot.waitSignal(win.error_shown, timeout=30_000) as blocker:
        win.opener.open_path(str(bad))
    assert "broken.nrrd" in blocker.args[0]
    assert win._message_boxes and win._message_boxes[-1].isVisible()
    assert win.isVisible() and win.state.info is not None and win.state.info.name == "sample head phantom"
    for box in list(win._message_boxes):
        box.close()
    win.state.set_threshold(450.0)
    settle(qtbot, win)
    assert win.scheduler.frame.transfer.lo == pytest.approx(450.0)


def test_refinement_makes_the_settled_image_exact(loaded, qtbot) -> None:
    win = loaded
    win.scheduler.refine_enabled = True
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.state.set_threshold(250.0)
    assert win.service.is_refined(win.scheduler.frame)
    qtbot.waitUntil(lambda: bool(win.panels.estimate and win.panels.estimate.get("refined")), timeout=5000)
    est = win.panels.estimate
    assert est["truncation"] == 0.0  # refined: no transfer-function truncation left
    # what remains is the slice interpolation and the pixels' ringing and resolution, not 0.00 %
    assert est["interpolation"] > 0 and est["image_relative_error"] >= est["interpolation"]
    assert "refined" in win.panels.info_line()


def test_too_large_volume_offers_choices_that_fit(window, qtbot, phantom_nrrd, monkeypatch) -> None:
    """Spectra that would not fit: the window offers the renderer's choices as buttons, each with its size; a
    click on "Downsample by 2" opens the file downsampled instead of failing."""
    import nrrd
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QMessageBox

    import fvr_core.renderer as renderer_module

    shape = tuple(int(n) for n in nrrd.read_header(str(phantom_nrrd))["sizes"])
    # the full-resolution spectra do not fit, even band-limited; the half-resolution ones do
    limit = renderer_module.plan_memory(shape, 9, band=0.5).peak * 3 // 4
    monkeypatch.setattr(renderer_module, "default_memory_limit", lambda: limit)
    window.opener.open_path(str(phantom_nrrd))
    qtbot.waitUntil(lambda: window.findChild(QMessageBox, "memory_choices") is not None, timeout=120_000)
    box = window.findChild(QMessageBox, "memory_choices")
    labels = [b.text() for b in box.buttons()]
    assert any(t.startswith("Downsample by 2 (") and "GiB" in t for t in labels), labels
    button = next(b for b in box.buttons() if b.text().startswith("Downsample by 2"))
    with qtbot.waitSignal(window.view_settled, timeout=120_000):
        qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert tuple(window.state.info.shape) == tuple(-(-n // 2) for n in shape)
    assert window.scheduler.frame is not None and np.isfinite(window.scheduler.frame.image).all()


# ------------------------------------------------------------------------------------------- settings
def test_settings_persist_between_runs(window, qtbot, phantom_nrrd, open_and_wait) -> None:
    """The last transfer function for this kind of data, the last folder and the window layout come back
    in the next session (a new MainWindow on the same settings)."""
    from app.main_window import MainWindow

    open_and_wait(window, path=phantom_nrrd)
    tf = TransferFunction("window", 150.0, 900.0, soft=20.0)
    with qtbot.waitSignal(window.view_settled, timeout=30_000):
        window.state.set_transfer(tf, finished=True)
    window.resize(1111, 777)
    qtbot.wait(50)
    window.close()  # saves the layout

    again = MainWindow()
    qtbot.addWidget(again)
    again.scheduler.image_size, again.scheduler.refine_enabled = 128, False
    again.show()
    qtbot.waitExposed(again)
    assert (again.width(), again.height()) == (1111, 777)
    assert again.opener.last_folder() == str(phantom_nrrd.parent)
    assert str(phantom_nrrd) in again.recent.paths()
    open_and_wait(again, path=phantom_nrrd)
    assert again.state.transfer == tf and again.scheduler.frame.transfer == tf
    again.close()


def test_auto_resolution_follows_the_data_and_the_zoom(loaded, qtbot) -> None:
    """Auto size: a settled frame's pixels are no coarser than the finest voxel spacing or the screen's pixels at
    the current zoom, whichever is coarser; previews take at most half the pixels per side."""
    win = loaded
    win.scheduler.image_size = 0  # batch runs start at 256; auto is the window's default
    info = win.state.info
    spacing = float(min(info.spacing))
    for zoom in (1.0, 4.0):
        if zoom != 1.0:
            win.canvas.zoom_by(zoom)
            qtbot.waitUntil(lambda: not win.canvas._zoom_timer.isActive(), timeout=5000)
        win.scheduler.redraw()
        settle(qtbot, win)
        frame = win.scheduler.frame
        assert frame.quality == "final"
        screen = info.field_of_view / win.canvas.image_side_device_pixels()  # mm per screen pixel
        px = frame.geometry.pixel_size
        assert px <= 1.02 * max(spacing, screen), (zoom, px, spacing, screen)
        assert frame.geometry.shape[0] == win.scheduler.render_size()
    renderer = win.service._render_worker._renderer  # the spectra the frames come from
    preview = renderer.geometry(win.state.rotation, "preview", win.scheduler.render_size())
    assert preview.shape[0] <= frame.geometry.shape[0] // 2 + 1
