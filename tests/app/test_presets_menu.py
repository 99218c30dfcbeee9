"""The Presets menu, opened and chosen with real mouse clicks; saving and loading the user's presets."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QInputDialog

from app.presets import BUILTIN_PRESETS, PresetStore
from fvr_core import TransferFunction
from tests.app.test_main_window import settle

pytestmark = pytest.mark.gui
L = Qt.MouseButton.LeftButton
SHOTS = os.environ.get("FVR_SHOTS")  # a folder: the tests save screenshots of the open menus there


def _open_menu(qtbot, win, title: str):
    """Click the menu bar's ``title`` and return the menu that opened."""
    bar = win.menuBar()
    action = next(a for a in bar.actions() if a.text() == title)
    qtbot.mouseClick(bar, L, pos=bar.actionGeometry(action).center())
    menu = action.menu()
    qtbot.waitUntil(menu.isVisible, timeout=5000)
    return menu


def _click_item(qtbot, menu, action) -> None:
    qtbot.mouseClick(menu, L, pos=menu.actionGeometry(action).center())


def _shot(widget, name: str) -> None:
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        widget.grab().save(str(Path(SHOTS) / name))


@pytest.fixture()
def win(loaded, tmp_path, qtbot):
    loaded.presets.store = PresetStore(tmp_path / "presets.json")
    settle(qtbot, loaded)
    loaded.activateWindow()
    qtbot.waitUntil(loaded.isActiveWindow, timeout=5000)
    return loaded


def test_choosing_a_preset_with_the_mouse_sets_the_transfer_function(win, qtbot) -> None:
    menu = _open_menu(qtbot, win, "&Presets")
    labels = [a.text() for a in menu.actions() if not a.isSeparator()]
    assert labels[0] == "For CT in HU" and all(any(t.startswith(p.name) for t in labels) for p in BUILTIN_PRESETS)
    assert all(win.presets.preset_actions[p.name].isEnabled() for p in BUILTIN_PRESETS)  # the phantom is in HU
    _shot(win.presets.menu, "presets_menu.png")
    before = win.state.transfer
    _click_item(qtbot, menu, win.presets.preset_actions["Lung"])
    assert win.state.transfer == TransferFunction("window", -950.0, -300.0, 50.0)
    assert win.controls.mode.currentData() == "window" or "window" in win.controls.mode.currentText().lower()
    assert "Preset Lung" in win.statusBar().currentMessage()
    settle(qtbot, win)
    assert win.scheduler.frame.transfer == win.state.transfer
    menu = _open_menu(qtbot, win, "&Presets")
    _click_item(qtbot, menu, win.presets.preset_actions["Bone"])
    assert win.state.transfer == TransferFunction("above", 250.0, None, 100.0)
    edit = _open_menu(qtbot, win, "&Edit")
    assert win.act_undo.text() == "&Undo transfer function change"
    _shot(edit, "edit_menu.png")
    edit.close()
    QTest.keyClick(win, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)  # presets are steps to undo
    assert win.state.transfer.mode == "window"
    QTest.keyClick(win, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert win.state.transfer == before
    settle(qtbot, win)


def test_save_the_current_transfer_function_and_share_presets(win, qtbot, tmp_path, monkeypatch) -> None:
    win.state.set_transfer(TransferFunction("above", 1234.0, None, 30.0))
    monkeypatch.setattr(QInputDialog, "getText", lambda *a, **k: ("Teeth", True))
    menu = _open_menu(qtbot, win, "&Presets")
    _click_item(qtbot, menu, win.presets.act_save)
    assert [p.name for p in win.presets.store.user] == ["Teeth"]
    assert PresetStore(tmp_path / "presets.json").user[0].lo == 1234.0  # on disk
    win.state.set_transfer(TransferFunction.threshold(100.0))
    menu = _open_menu(qtbot, win, "&Presets")
    assert "Teeth" in win.presets.preset_actions
    _shot(menu, "presets_menu_with_user_preset.png")
    _click_item(qtbot, menu, win.presets.preset_actions["Teeth"])
    assert win.state.transfer == TransferFunction("above", 1234.0, None, 30.0)
    shared = tmp_path / "shared.json"
    assert win.presets.export_to(str(shared))
    win.presets.store = PresetStore(tmp_path / "fresh.json")  # another user
    assert win.presets.import_from(str(shared)) and [p.name for p in win.presets.store.user] == ["Teeth"]
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert not win.presets.import_from(str(bad)) and "not a presets file" in win.last_error
    settle(qtbot, win)
