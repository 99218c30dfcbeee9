"""Per-file memory of the transfer function and view (issue 17): the next patient's file opens with the
modality's default, not with the threshold last used on another patient; reopening a file brings its own back."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest

from app.install import default_transfer
from fvr_core import named_view
from tests.app.test_main_window import settle

pytestmark = pytest.mark.gui


def _keys(qtbot, win, *keys) -> None:
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.canvas_container.setFocus()
    for key in keys:
        QTest.keyClick(win, key)
        settle(qtbot, win)


def test_each_file_keeps_its_transfer_function_and_view(window, phantom_nrrd, open_and_wait, qtbot, tmp_path):
    win = window
    a = tmp_path / "patient_a.nrrd"
    b = tmp_path / "patient_b.nrrd"
    shutil.copy(phantom_nrrd, a)
    shutil.copy(phantom_nrrd, b)
    open_and_wait(win, path=a)
    default = default_transfer(win.state.info)
    assert win.state.transfer == default
    _keys(qtbot, win, Qt.Key.Key_BracketRight, Qt.Key.Key_BracketRight, Qt.Key.Key_BracketRight, Qt.Key.Key_3)
    tf_a, rotation_a = win.state.transfer, win.state.rotation
    assert tf_a.lo > default.lo
    np.testing.assert_allclose(rotation_a, named_view("left"), atol=1e-9)

    open_and_wait(win, path=b)  # never opened before: the default, not A's threshold
    assert win.state.transfer == default_transfer(win.state.info)
    np.testing.assert_allclose(win.state.rotation, named_view("anterior"), atol=1e-9)
    _keys(qtbot, win, Qt.Key.Key_BracketLeft, Qt.Key.Key_5)  # B's own changes
    tf_b = win.state.transfer

    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(a))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    assert win.state.transfer == tf_a
    np.testing.assert_allclose(win.state.rotation, rotation_a, atol=1e-9)

    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(b))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    assert win.state.transfer == tf_b
    np.testing.assert_allclose(win.state.rotation, named_view("superior"), atol=1e-9)


def test_each_file_keeps_its_zoom_and_pan(window, phantom_nrrd, open_and_wait, qtbot, tmp_path):
    """Issue 17: the zoom and pan are remembered per file too (a wheel zoom and a middle-button pan, real
    events); another file opens fitted; Open recent brings the first file's framing back, and that opening
    state is no undo step."""
    from tests.app.test_main_window import M, drag
    from tests.app.test_undo import wheel

    win = window
    a, b = tmp_path / "patient_a.nrrd", tmp_path / "patient_b.nrrd"
    shutil.copy(phantom_nrrd, a)
    shutil.copy(phantom_nrrd, b)
    open_and_wait(win, path=a)
    canvas = win.canvas
    fitted = canvas.framing()
    c = canvas.rect().center()
    with qtbot.waitSignal(canvas.framing_change_finished, timeout=5000):
        wheel(canvas, QPoint(c.x() + 80, c.y() + 50), 2)
    with qtbot.waitSignal(canvas.framing_change_finished, timeout=5000):
        drag(qtbot, canvas, [c, QPoint(c.x() - 40, c.y() + 20), QPoint(c.x() - 90, c.y() + 35)], button=M)
    framing_a = canvas.framing()
    assert framing_a[0] > 1.3 * fitted[0] and abs(framing_a[1] - fitted[1]) > 0.02
    settle(qtbot, win)

    open_and_wait(win, path=b)  # never opened before: fitted
    np.testing.assert_allclose(canvas.framing(), fitted, rtol=1e-6, atol=1e-6)

    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(a))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    np.testing.assert_allclose(canvas.framing(), framing_a, rtol=1e-6, atol=1e-6)
    qtbot.wait(600)  # the restored framing settles: not an undo step
    assert not win.act_undo.isEnabled()
    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(b))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    np.testing.assert_allclose(canvas.framing(), fitted, rtol=1e-6, atol=1e-6)
    settle(qtbot, win)


def test_each_file_keeps_its_effects_and_a_damaged_entry_opens_without(
    window, phantom_nrrd, open_and_wait, qtbot, tmp_path
):
    """Issue 19: the colour classes, depth cue and shading are remembered per file (chosen with real keys);
    Open recent brings them back and the image is in colour again; a damaged entry opens without effects."""
    import json

    from PySide6.QtCore import QSettings

    from fvr_core.effects import Effects, EffectsFrame

    win = window
    a, b = tmp_path / "patient_a.nrrd", tmp_path / "patient_b.nrrd"
    shutil.copy(phantom_nrrd, a)
    shutil.copy(phantom_nrrd, b)
    open_and_wait(win, path=a)
    panel, model = win.effects.panel, win.effects.model
    win.effects.dock.raise_()
    panel.preset.setFocus()
    QTest.keyClick(panel.preset, Qt.Key.Key_Down)  # the first preset
    name = panel.preset.currentData()
    panel.depth.setFocus()
    for _ in range(3):
        QTest.keyClick(panel.depth, Qt.Key.Key_PageUp)  # 10 steps each: strength 0.3
    panel.relief.setFocus()
    QTest.keyClick(panel.relief, Qt.Key.Key_PageUp)
    effects_a = model.effects
    assert effects_a.classes and effects_a.depth == pytest.approx(0.3) and effects_a.relief_px > 0
    settle(qtbot, win)

    open_and_wait(win, path=b)  # never opened before: the effects shown stay
    assert model.effects == effects_a
    panel.preset.setFocus()
    QTest.keyClick(panel.preset, Qt.Key.Key_Home)  # off
    panel.depth.setFocus()
    QTest.keyClick(panel.depth, Qt.Key.Key_Home)
    panel.relief.setFocus()
    QTest.keyClick(panel.relief, Qt.Key.Key_Home)
    assert not model.effects.active
    settle(qtbot, win)

    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(a))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    assert model.effects == effects_a and model.preset == name and panel.preset.currentData() == name
    assert panel.depth.value() == 30
    qtbot.waitUntil(
        lambda: isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.is_settled(), timeout=60_000
    )
    assert win.scheduler.frame.effects == effects_a and win.scheduler.frame.rgb is not None
    assert not win.act_undo.isEnabled()  # the opening state is no undo step

    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(b))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    assert model.effects == Effects()

    settings = QSettings()
    entries = json.loads(str(settings.value("files/recent")))
    for e in entries:
        if e["path"] == str(a):
            e["effects"] = {"classes": [{"transfer_function": {"mode": "sideways"}}], "depth_cue": "deep"}
    settings.setValue("files/recent", json.dumps(entries))
    win.recent.update_menu()
    tf_a = next(e for e in entries if e["path"] == str(a))["transfer"]
    model.restore(effects_a)  # shown before the damaged file opens: it opens without
    settle(qtbot, win)
    action = next(x for x in win.recent_menu.actions() if x.statusTip() == str(a))
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        action.trigger()
    assert model.effects == Effects() and panel.preset.currentIndex() == 0
    assert win.state.transfer.to_dict() == tf_a  # the rest of the entry still counts
    settle(qtbot, win)
