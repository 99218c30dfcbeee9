"""Regressions from the GUI review: save/turntable names without an extension, turntable targets that cannot be
written, the too-large dialog, data files of a header opened by mistake, and the + / - zoom keys."""

from __future__ import annotations

import gc
import gzip
import sys
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt, QTimer
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QFileDialog, QMessageBox

from app.dialogs import RawImportDialog
from tests.fvr_testdata import data_file

pytestmark = pytest.mark.gui

PNG_FILTER = "PNG image as shown (*.png)"
YES, NO = QMessageBox.StandardButton.Yes, QMessageBox.StandardButton.No


def settle(qtbot, win, timeout: int = 30_000) -> None:
    """Wait for the final frame of the current state."""
    if win.scheduler.is_settled():
        return
    qtbot.waitSignal(win.view_settled, timeout=timeout).wait()


class Dialogs:
    """The modal dialogs of a save: the file dialog returns what the user typed (and the filter chosen), each
    "replace?" question is recorded and answered with ``answer`` (static QFileDialog / QMessageBox functions
    patched, as the other tests in tests/app handle modal dialogs)."""

    def __init__(self, monkeypatch) -> None:
        self.typed: tuple[str, str] = ("", "")
        self.questions: list[tuple[str, str, object]] = []
        self.answer = NO
        monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(lambda *a, **k: self.typed))
        monkeypatch.setattr(QMessageBox, "question", staticmethod(self._question))

    def _question(self, parent, title, text, buttons=None, default=None):
        self.questions.append((title, text, default))
        return self.answer


def close_boxes(win) -> None:
    for box in list(win._message_boxes):
        box.close()


# ------------------------------------------------------------------------------------------------ zoom keys
def test_plain_and_keypad_plus_minus_zoom_but_not_while_typing(loaded, qtbot) -> None:
    """Help > Mouse and keys promises + / - zoom: plain and keypad keys zoom (as =, Ctrl++ and Ctrl+- did);
    typed into a spin box they are text, not shortcuts. (A real Shift+= also matches "+": the xcb key mapper
    offers the key without the Shift it consumed; synthetic events carry no scan code for that.)"""
    win = loaded
    settle(qtbot, win)
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.setFocus()
    keypad = Qt.KeyboardModifier.KeypadModifier
    for key, mods, factor in (
        (Qt.Key.Key_Plus, Qt.KeyboardModifier.NoModifier, 1.25),
        (Qt.Key.Key_Minus, Qt.KeyboardModifier.NoModifier, 0.8),
        (Qt.Key.Key_Plus, keypad, 1.25),
        (Qt.Key.Key_Minus, keypad, 0.8),
        (Qt.Key.Key_Equal, Qt.KeyboardModifier.NoModifier, 1.25),
        (Qt.Key.Key_Plus, Qt.KeyboardModifier.ControlModifier, 1.25),
        (Qt.Key.Key_Minus, Qt.KeyboardModifier.ControlModifier, 0.8),
    ):
        z0 = win.canvas.zoom
        QTest.keyClick(win, key, mods)
        qtbot.wait(20)
        assert win.canvas.zoom == pytest.approx(z0 * factor), (key, mods)
    spin = win.controls.threshold.spin
    spin.setFocus()
    qtbot.waitUntil(spin.hasFocus, timeout=2000)
    spin.lineEdit().selectAll()
    z0 = win.canvas.zoom
    for key, mods in (
        (Qt.Key.Key_Minus, Qt.KeyboardModifier.NoModifier),
        (Qt.Key.Key_Minus, keypad),
        (Qt.Key.Key_Plus, Qt.KeyboardModifier.NoModifier),
    ):
        QTest.keyClick(spin.lineEdit(), key, mods)
        qtbot.wait(20)
    assert win.canvas.zoom == pytest.approx(z0)
    assert spin.lineEdit().text().startswith("-")  # the spin box got the minus


# ---------------------------------------------------------------------------------- save: names, overwrite
def test_save_asks_before_replacing_the_file_the_extension_leads_to(loaded, qtbot, tmp_path, monkeypatch) -> None:
    """With a.png there, typing "a" (PNG filter) asks before replacing a.png (default No): the dialog only
    checked "a". "a.jpg" is refused with a message instead of writing a.jpg.png. A lone sidecar is asked about."""
    import json

    win = loaded
    settle(qtbot, win)
    d = Dialogs(monkeypatch)
    png, side = tmp_path / "a.png", tmp_path / "a.png.json"
    d.typed = (str(png), PNG_FILTER)
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):  # rendered in the render thread
        win.exporter.save_dialog()
    assert png.is_file() and side.is_file() and not d.questions  # a new file: nothing to ask
    before = (png.read_bytes(), side.read_text())
    win.state.set_threshold(900.0)
    settle(qtbot, win)

    d.typed = (str(tmp_path / "a"), PNG_FILTER)
    win.exporter.save_dialog()
    assert len(d.questions) == 1
    title, text, default = d.questions[0]
    assert str(png) in text and default == NO
    assert (png.read_bytes(), side.read_text()) == before and not (tmp_path / "a").exists()
    assert "Not saved" in win.statusBar().currentMessage()
    d.answer = YES
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        win.exporter.save_dialog()
    assert json.loads(side.read_text())["transfer_function"]["lo"] == pytest.approx(900.0)

    d.questions.clear()
    d.typed = (str(png), PNG_FILTER)  # the very name the dialog returned: it asked already
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        win.exporter.save_dialog()
    assert not d.questions

    for typed in ("a.jpg", "a.jpg"):  # twice: no a.jpg.png appears to be replaced silently the second time
        d.typed = (str(tmp_path / typed), PNG_FILTER)
        with qtbot.waitSignal(win.error_shown, timeout=5000) as blocker:
            win.exporter.save_dialog()
        assert "a.jpg" in blocker.args[0] and ".png" in blocker.args[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "a.png.json"]
    close_boxes(win)

    (tmp_path / "b.png.json").write_text("keep")  # only the sidecar of the new name exists
    d.answer, d.typed = NO, (str(tmp_path / "b.png"), PNG_FILTER)
    d.questions.clear()
    win.exporter.save_dialog()
    assert len(d.questions) == 1 and "b.png.json" in d.questions[0][1]
    assert not (tmp_path / "b.png").exists() and (tmp_path / "b.png.json").read_text() == "keep"


def accept_turntable_dialog(frames: int = 4) -> None:
    """Accept the modal turntable settings dialog (as test_raw_import fills its dialog) once it is up."""
    from app.dialogs import TurntableDialog

    def fill() -> None:
        dialogs = [w for w in QApplication.topLevelWidgets() if isinstance(w, TurntableDialog) and w.isVisible()]
        if not dialogs:
            QTimer.singleShot(50, fill)
            return
        dialogs[0].frames.setValue(frames)
        dialogs[0].accept()

    QTimer.singleShot(50, fill)


def test_turntable_dialog_asks_before_replacing_name_dot_gif(loaded, qtbot, tmp_path, monkeypatch) -> None:
    """movie.gif exists and "movie" is typed: asked (No keeps it, nothing is rendered); Yes replaces it."""
    import imageio.v3 as iio

    win = loaded
    settle(qtbot, win)
    d = Dialogs(monkeypatch)
    movie = tmp_path / "movie.gif"
    movie.write_bytes(b"precious")
    d.typed = (str(tmp_path / "movie"), "Animated GIF (*.gif)")
    accept_turntable_dialog()
    win.exporter.turntable_dialog()
    assert len(d.questions) == 1 and str(movie) in d.questions[0][1] and d.questions[0][2] == NO
    assert movie.read_bytes() == b"precious" and win.exporter.progress_dialog is None
    assert not (tmp_path / "movie").exists()
    d.answer = YES
    accept_turntable_dialog()
    with qtbot.waitSignal(win.service.turntable_finished, timeout=60_000):
        win.exporter.turntable_dialog()
    assert iio.imread(movie, index=None).shape[0] == 4
    settle(qtbot, win)

    d.typed = (str(tmp_path / "movie.png"), "Animated GIF (*.gif)")  # another format's name: refused
    accept_turntable_dialog()
    with qtbot.waitSignal(win.error_shown, timeout=5000) as blocker:
        win.exporter.turntable_dialog()
    assert "movie.png" in blocker.args[0] and ".gif" in blocker.args[0]
    assert not (tmp_path / "movie.png.gif").exists() and win.exporter.progress_dialog is None
    close_boxes(win)


# ------------------------------------------------------------------------------- turntable: unwritable target
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc, a folder nobody can create files in")
def test_turntable_to_a_folder_that_cannot_be_written_fails_before_rendering(loaded, qtbot, tmp_path) -> None:
    win = loaded
    settle(qtbot, win)
    progress: list[int] = []
    win.service.turntable_progress.connect(lambda done, total: progress.append(done))
    for target, folder in (("/proc/t.gif", "/proc"), (str(tmp_path / "missing" / "t.gif"), str(tmp_path / "missing"))):
        with qtbot.waitSignal(win.error_shown, timeout=5000) as blocker:
            win.exporter.export_turntable(target, n_frames=4, fps=10)
        message = blocker.args[0]
        assert f"folder {folder} " in message and "choose" in message
        assert win.exporter.progress_dialog is None and win.service._turntable is None
    qtbot.wait(300)
    assert not progress  # not one frame was rendered
    close_boxes(win)
    settle(qtbot, win)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc, a folder nobody can create files in")
def test_a_failing_gif_write_is_reported_without_a_stray_traceback(loaded, qtbot, monkeypatch) -> None:
    """The render worker's own write (the window checks first; a folder can still vanish meanwhile): the
    failure is a message, and no writer is left to fail again in __del__ ('Exception ignored in ...')."""
    from app.jobs import TurntableJob

    win = loaded
    settle(qtbot, win)
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: unraisable.append(u))
    job = TurntableJob("/proc/t.gif", win.state.rotation, win.state.transfer, 4, 10.0, None, False, 64)
    with qtbot.waitSignal(win.service.turntable_failed, timeout=60_000) as blocker:
        win.service.render_turntable(job)
    assert "/proc/t.gif" in blocker.args[0]
    qtbot.wait(200)
    gc.collect()
    assert not unraisable, [str(u.exc_value) for u in unraisable]
    close_boxes(win)


# ------------------------------------------------------------------------------------- too large to open
def test_too_large_without_a_suggestion_only_shows_the_error(window, qtbot, tmp_path, monkeypatch) -> None:
    """A 1 KB gzip NRRD claiming 100000^3 voxels: no downsampling up to 16 fits (suggested_downsample None),
    so there is nothing to offer; the loader's message (crop) is shown, no question."""
    huge = tmp_path / "huge.nrrd"
    huge.write_bytes(
        b"NRRD0004\ntype: short\ndimension: 3\nsizes: 100000 100000 100000\nendian: little\n"
        b"encoding: gzip\n\n" + gzip.compress(b"\0" * 1000)
    )
    asked: list[str] = []
    monkeypatch.setattr(QMessageBox, "question", staticmethod(lambda p, t, text, *a, **k: asked.append(text) or NO))
    errors: list[str] = []
    window.error_shown.connect(errors.append)
    window.opener.open_path(str(huge))
    qtbot.waitUntil(lambda: bool(errors or asked), timeout=30_000)
    assert not asked
    assert "huge.nrrd" in errors[0] and "crop" in errors[0]
    assert window._message_boxes and window._message_boxes[-1].isVisible()
    close_boxes(window)


def test_too_large_question_names_the_step_the_loader_names(window, qtbot, phantom_nrrd, monkeypatch) -> None:
    """suggested_downsample multiplies the step of the job; the question names the resulting step of the file,
    as the loader's message does, in English ordinals (every 2nd, every 6th), on its button."""
    import fvr_core.io._loader as loader

    def the_box() -> QMessageBox | None:
        return window.findChild(QMessageBox, "memory_choices")

    # the 48x48x42 int16 phantom: 193,536 bytes; every 2nd voxel 24,192; every 4th 3,168; every 6th 896
    monkeypatch.setattr(loader, "default_max_bytes", lambda: 1000)
    window.opener.open_path(str(phantom_nrrd), downsample=2)  # already every 2nd voxel: 3 more is every 6th
    qtbot.waitUntil(lambda: the_box() is not None, timeout=30_000)
    box = the_box()
    assert "every 6th voxel" in box.text() and "downsample=6" in box.text()
    labels = [b.text() for b in box.buttons()]
    assert any("Downsample by 6" in t and "every 6th voxel" in t for t in labels), labels
    qtbot.mouseClick(box.button(QMessageBox.Cancel), Qt.MouseButton.LeftButton)  # No: nothing opened
    qtbot.waitUntil(lambda: the_box() is None, timeout=5_000)
    assert window.service.preparing is None and window.state.info is None

    monkeypatch.setattr(loader, "default_max_bytes", lambda: 30_000)
    window.opener.open_path(str(phantom_nrrd))
    qtbot.waitUntil(lambda: the_box() is not None, timeout=30_000)
    box = the_box()
    assert "every 2nd voxel" in box.text()
    button = next(b for b in box.buttons() if "Downsample by 2" in b.text())
    assert "every 2nd voxel" in button.text() and "2th" not in button.text()
    with qtbot.waitSignal(window.view_settled, timeout=120_000):
        qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert tuple(window.state.info.shape) == (24, 24, 21)


# --------------------------------------------------------------------- data files of a header, empty files
class RawDialogs:
    """Records (and cancels) every raw-import dialog that opens."""

    def __init__(self) -> None:
        self.seen: list[tuple[str, bool]] = []
        self.accept = False
        self._timer = QTimer()
        self._timer.setInterval(50)
        self._timer.timeout.connect(self._poll)
        self._timer.start()

    def _poll(self) -> None:
        for w in QApplication.topLevelWidgets():
            if isinstance(w, RawImportDialog) and w.isVisible():
                ok = w.buttons.button(w.buttons.StandardButton.Ok).isEnabled()
                self.seen.append((w.windowTitle(), ok))
                w.accept() if self.accept and ok else w.reject()

    def stop(self) -> None:
        self._timer.stop()


def write_metaimage(folder: Path, stem: str) -> Path:
    data = (np.arange(8 * 8 * 8) % 251).astype(np.uint8)
    (folder / f"{stem}.raw").write_bytes(data.tobytes())
    header = folder / f"{stem}.mhd"
    header.write_text(
        f"ObjectType = Image\nNDims = 3\nDimSize = 8 8 8\nElementType = MET_UCHAR\n"
        f"ElementSpacing = 1 1 1\nElementDataFile = {stem}.raw\n"
    )
    return header


def open_and_wait_for_message(qtbot, win, path: Path, dialogs: RawDialogs) -> str | None:
    """Open ``path``; the message shown, or None when a raw dialog opened instead."""
    errors: list[str] = []
    win.error_shown.connect(errors.append)
    n = len(dialogs.seen)
    try:
        win.opener.open_path(str(path))
        qtbot.waitUntil(lambda: bool(errors) or len(dialogs.seen) > n, timeout=30_000)
    finally:
        win.error_shown.disconnect(errors.append)
    return errors[0] if errors else None


def test_data_file_of_a_header_says_to_open_the_header(window, qtbot, tmp_path) -> None:
    """HeadMRVolume.raw beside HeadMRVolume.mhd, quarter.1 of quarter.nhdr, a .raw of a MetaImage header
    written here: the loader's message in a message box, not a 1x1x1 raw dialog."""
    dialogs = RawDialogs()
    try:
        write_metaimage(tmp_path, "m")
        cases = [(tmp_path / "m.raw", "m.mhd")]
        for rel, header in (("mhd/HeadMRVolume.raw", "HeadMRVolume.mhd"), ("vtk_headsq/quarter.1", "quarter.nhdr")):
            try:
                cases.append((data_file(rel), header))
            except pytest.skip.Exception:
                pass  # the real data is optional; the file written here covers the case
        for data, header in cases:
            message = open_and_wait_for_message(qtbot, window, data, dialogs)
            assert message is not None, f"{data.name}: a raw dialog opened"
            assert f"is the data file of {header}" in message and f"open {header}" in message
            assert window._message_boxes and window._message_boxes[-1].isVisible()
            close_boxes(window)
        assert not dialogs.seen
    finally:
        dialogs.stop()


def test_empty_file_says_it_is_empty_and_raw_files_still_get_the_dialog(window, qtbot, tmp_path) -> None:
    dialogs = RawDialogs()
    try:
        for name in ("empty.raw", "empty_8x8x8_uint8.raw", "empty"):
            (tmp_path / name).write_bytes(b"")
            message = open_and_wait_for_message(qtbot, window, tmp_path / name, dialogs)
            assert message is not None and f"{name}: the file is empty" in message
            assert window._message_boxes and window._message_boxes[-1].isVisible()
            close_boxes(window)
        assert not dialogs.seen
        # ordinary headerless files: the raw dialog as before (unchecked, or prefilled from the name)
        (tmp_path / "volume.bin").write_bytes(b"\1" * 1000)
        (tmp_path / "scan.img").write_bytes(b"\1" * 1000)
        (tmp_path / "tooth_10x10x10_uint8.raw").write_bytes(bytes(range(250)) * 4)
        for name, ok in (("volume.bin", False), ("scan.img", False), ("tooth_10x10x10_uint8.raw", True)):
            assert open_and_wait_for_message(qtbot, window, tmp_path / name, dialogs) is None, name
            assert dialogs.seen[-1] == (f"Import raw data – {name}", ok)
    finally:
        dialogs.stop()
