"""The raw-import dialog: prefilled from the name, checked against the file size (or the slice files), and
opening what it describes through the main window."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication, QDialogButtonBox

from app.dialogs import RawImportDialog
from tests.fvr_testdata import data_file

pytestmark = pytest.mark.gui

OK = QDialogButtonBox.StandardButton.Ok


def test_prefilled_from_the_name_and_checked_against_the_size(qtbot, tmp_path) -> None:
    data = (np.arange(6 * 5 * 4, dtype="<u2") * 7).reshape(4, 5, 6)  # k, j, i: i fastest in the file
    path = tmp_path / "scan_6x5x4_uint16.raw"
    data.tofile(path)
    dialog = RawImportDialog(str(path))
    qtbot.addWidget(dialog)
    assert [s.value() for s in dialog.shape] == [6, 5, 4]
    assert dialog.dtype.currentText() == "uint16" and dialog.endian.currentText() == "little"
    assert dialog.buttons.button(OK).isEnabled() and "matches the file size" in dialog.check_label.text()
    dialog.shape[2].setValue(5)  # one slice more than the file holds
    assert not dialog.buttons.button(OK).isEnabled()
    text = dialog.check_label.text()
    assert "300 bytes expected" in text and "240 bytes" in text  # names what was expected and what is there
    dialog.shape[2].setValue(4)
    dialog.offset.setValue(16)
    assert not dialog.buttons.button(OK).isEnabled()


def test_unknown_name_starts_unchecked(qtbot, tmp_path) -> None:
    path = tmp_path / "volume.bin"
    path.write_bytes(b"\0" * 1000)
    dialog = RawImportDialog(str(path))
    qtbot.addWidget(dialog)
    assert not dialog.buttons.button(OK).isEnabled()  # 1x1x1 uint8 does not account for 1000 bytes
    for s, v in zip(dialog.shape, (10, 10, 10)):
        s.setValue(v)
    assert dialog.buttons.button(OK).isEnabled()


def test_slice_files_open_as_one_volume(window, qtbot) -> None:
    """Stanford CThead: 113 headerless big-endian slice files. Describing the whole stack on the first file
    checks every slice file and opens them together."""
    first = data_file("stanford_CThead/CThead.1")
    seen: dict = {}

    def fill() -> None:
        dialog = next(w for w in QApplication.topLevelWidgets() if isinstance(w, RawImportDialog) and w.isVisible())
        # prefilled from the slice size, the numbered files and the smoother byte order (was 1 x 1 x 1 uint8)
        seen["prefill"] = (
            tuple(s.value() for s in dialog.shape),
            dialog.dtype.currentText(),
            dialog.endian.currentText(),
            dialog.buttons.button(OK).isEnabled(),
        )
        for s, v in zip(dialog.shape, (256, 256, 113)):
            s.setValue(v)
        dialog.dtype.setCurrentText("uint16")
        dialog.spacing[2].setValue(2.0)
        seen["little"] = (dialog.buttons.button(OK).isEnabled(), dialog.check_label.text())
        dialog.endian.setCurrentText("big")
        seen["big"] = (dialog.buttons.button(OK).isEnabled(), dialog.check_label.text())
        dialog.buttons.button(OK).click()

    QTimer.singleShot(200, fill)
    with qtbot.waitSignal(window.volume_loaded, timeout=120_000):
        window.opener.import_raw_dialog(str(first))
    assert seen["prefill"] == ((256, 256, 113), "int16", "big", True)
    ok, text = seen["big"]
    assert ok and "113 slice files" in text and "CThead.113" in text
    assert seen["little"][0]  # the sizes fit either way; the byte order is the user's call
    info = window.state.info
    assert info.shape == (256, 256, 113)
    np.testing.assert_allclose(info.spacing, (1.0, 1.0, 2.0))
    lo, hi = info.value_range
    assert lo >= 0 and hi <= 3272  # big-endian values; read as little-endian the maximum would be 65291


def test_a_given_spacing_fills_the_raw_dialog(window, qtbot, tmp_path) -> None:
    """fvr scan.raw --spacing 0.5 0.5 2 opened the raw dialog at 1 mm and dropped the spacing."""
    data = (np.arange(12 * 10 * 8, dtype="<u2") % 300).reshape(8, 10, 12)
    path = tmp_path / "scan_12x10x8_uint16.raw"
    data.tofile(path)
    seen = {}

    def accept() -> None:
        dialog = next(w for w in QApplication.topLevelWidgets() if isinstance(w, RawImportDialog) and w.isVisible())
        seen["spacing"] = tuple(s.value() for s in dialog.spacing)
        dialog.buttons.button(OK).click()

    QTimer.singleShot(200, accept)
    with qtbot.waitSignal(window.volume_loaded, timeout=60_000):
        window.opener.open_path(str(path), spacing=(0.5, 0.5, 2.0))
    assert seen["spacing"] == (0.5, 0.5, 2.0)
    np.testing.assert_allclose(window.state.info.spacing, (0.5, 0.5, 2.0))


def test_open_recent_reopens_a_raw_file_with_its_layout(window, qtbot, tmp_path) -> None:
    """Open recent asked for a raw file's layout again (and reopened a folder's series through the chooser):
    the recent entry now remembers how the volume was opened."""
    from fvr_core.io import RawParams

    data = (np.arange(12 * 10 * 8, dtype="<u2") % 300).reshape(8, 10, 12)
    path = tmp_path / "scan.bin"
    data.tofile(path)
    params = RawParams((12, 10, 8), "uint16", "little", (0.5, 0.5, 2.0))
    with qtbot.waitSignal(window.volume_loaded, timeout=60_000):
        window.opener.open_path(str(path), raw=params, downsample=2)
    shape, spacing = window.state.info.shape, window.state.info.spacing
    entry = window.recent.entries()[0]
    assert entry["path"] == str(path) and entry["raw"]["dtype"] == "uint16" and entry["downsample"] == 2
    with qtbot.waitSignal(window.volume_loaded, timeout=60_000):
        window.opener.open_phantom((24, 24, 20))
    action = next(a for a in window.recent_menu.actions() if a.statusTip() == str(path))
    with qtbot.waitSignal(window.volume_loaded, timeout=60_000):
        action.trigger()  # no raw dialog: it would block this test until its timeout
    assert window.state.info.shape == shape and window.state.info.spacing == pytest.approx(spacing)


def _wedge_raw(tmp_path):
    """A raw CT-like block whose values grow towards its last slice (k), so a flip of k shows."""
    k = np.arange(20, dtype=np.int16)[:, None, None]
    data = np.zeros((20, 16, 16), np.int16) - 1000
    data[2:18, 3:13, 3:13] = (k[2:18] * 60).astype(np.int16) + 100
    path = tmp_path / "wedge_16x16x20_int16.raw"
    data.tofile(path)
    return path


def _open_through_dialog(window, qtbot, path, keys_down: int, flip_lr: bool) -> dict:
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    seen: dict = {}

    def fill() -> None:
        dialog = next(w for w in QApplication.topLevelWidgets() if isinstance(w, RawImportDialog) and w.isVisible())
        seen["default"] = dialog.orientation.currentData()
        seen["flip_enabled"] = dialog.flip_lr.isEnabled()
        seen["note"] = dialog.spacing_note.text()
        seen["note_style"] = dialog.spacing_note.styleSheet()
        dialog.orientation.setFocus()
        for _ in range(keys_down):
            QTest.keyClick(dialog.orientation, Qt.Key.Key_Down)  # a closed combo box steps with the arrow keys
        if flip_lr:
            qtbot.mouseClick(dialog.flip_lr, Qt.MouseButton.LeftButton, pos=dialog.flip_lr.rect().center())
        seen["code"] = dialog.orientation_code()
        qtbot.mouseClick(dialog.buttons.button(OK), Qt.MouseButton.LeftButton)

    QTimer.singleShot(200, fill)
    with qtbot.waitSignal(window.view_settled, timeout=60_000):
        window.opener.import_raw_dialog(str(path))
    return seen


def test_raw_orientation_not_known_by_default_and_first_slice_superior_flips(window, qtbot, tmp_path) -> None:
    """Raw data got patient letters it does not have (issue 17): the dialog now asks, "not known" by default."""
    path = _wedge_raw(tmp_path)
    seen = _open_through_dialog(window, qtbot, path, keys_down=0, flip_lr=False)
    assert seen["default"] is None and not seen["flip_enabled"] and seen["code"] is None
    assert "1 mm" in seen["note"] and "shape" in seen["note"] and "f0a020" in seen["note_style"]
    assert not window.state.info.orientation_known and not window.canvas._orientation_known
    assert "orientation" not in window.recent.entries()[0]["raw"]
    unknown = window.scheduler.frame.image.copy()

    seen = _open_through_dialog(window, qtbot, path, keys_down=2, flip_lr=True)  # first slice superior
    assert seen["code"] == "RPI"
    assert window.state.info.orientation_known and window.canvas._orientation_known
    assert window.recent.entries()[0]["raw"]["orientation"] == "RPI"
    superior = window.scheduler.frame.image
    # the anterior view of the same block with k towards the feet and i towards the right: turned upside down
    # and mirrored left to right
    assert superior.shape == unknown.shape
    turned = np.flipud(np.fliplr(unknown))
    assert np.corrcoef(superior.ravel(), turned.ravel())[0, 1] > 0.99
    assert np.corrcoef(superior.ravel(), unknown.ravel())[0, 1] < 0.9


def test_annotations_say_orientation_not_known_instead_of_letters(qapp) -> None:
    from PySide6.QtCore import QRectF
    from PySide6.QtGui import QColor, QImage, QPainter

    from app.annotations import Annotator
    from fvr_core import named_view

    def drawn(known: bool) -> np.ndarray:
        image = QImage(300, 200, QImage.Format.Format_RGB32)
        image.fill(QColor(0, 0, 0))
        painter = QPainter(image)
        Annotator().draw(painter, 300, 200, QRectF(0, 0, 300, 200), named_view("anterior"), known, None)
        painter.end()
        a = np.frombuffer(image.constBits(), np.uint8).reshape(200, 300, 4)[..., :3]
        return a.max(axis=2) > 60

    known, unknown = drawn(True), drawn(False)
    assert known[80:120, :40].any() and known[80:120, -40:].any()  # R and L at the sides
    assert not unknown[80:120, :40].any() and not unknown[80:120, -40:].any()  # no letters
    assert unknown[:40, 60:240].sum() > 3 * known[:40, 60:240].sum()  # a line of text instead of 'S'


def test_the_preview_follows_the_fields_typed_and_chosen(qtbot) -> None:
    """Issue 17: the raw dialog previews the data as read with its fields (real clicks and keys): the
    orientation turns the front view upside down, a wrong size leaves no preview, the other byte order noise."""
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    first = data_file("stanford_CThead/CThead.1")
    dialog = RawImportDialog(str(first))
    qtbot.addWidget(dialog)
    dialog.show()
    qtbot.waitExposed(dialog)
    assert dialog.preview_images is not None and not dialog.front_preview.pixmap().isNull()
    slice0, front0 = dialog.preview_images  # orientation not known: shown as LPS
    assert slice0.shape == (256, 256) and front0.shape[1] == 256

    def changed(before):
        qtbot.waitUntil(lambda: dialog.preview_images is not before, timeout=3000)
        return dialog.preview_images

    combo = dialog.orientation
    before = dialog.preview_images
    qtbot.mouseClick(combo, Qt.MouseButton.LeftButton)  # opens the list
    qtbot.waitUntil(lambda: combo.view().isVisible(), timeout=3000)
    QTest.keyClick(combo.view(), Qt.Key.Key_Down)
    QTest.keyClick(combo.view(), Qt.Key.Key_Down)
    QTest.keyClick(combo.view(), Qt.Key.Key_Return)  # "first slice superior"
    assert combo.currentData() == "I"
    _, front_i = changed(before)
    np.testing.assert_array_equal(front_i, front0[::-1])  # the head turned upright
    before = dialog.preview_images
    qtbot.mouseClick(dialog.flip_lr, Qt.MouseButton.LeftButton)  # columns towards the patient's right
    slice_r, front_r = changed(before)
    np.testing.assert_array_equal(slice_r, slice0[:, ::-1])
    np.testing.assert_array_equal(front_r, front_i[:, ::-1])

    box = dialog.shape[0].lineEdit()  # a wrong size typed: no preview, and why
    box.setFocus()
    box.selectAll()
    before = dialog.preview_images
    QTest.keyClicks(box, "255")
    QTest.keyClick(box, Qt.Key.Key_Tab)
    qtbot.waitUntil(lambda: dialog.preview_images is None, timeout=3000)
    assert "bytes expected" in dialog.preview_error and "do not fit" in dialog.front_preview.text()
    box.setFocus()
    box.selectAll()
    QTest.keyClicks(box, "256")
    QTest.keyClick(box, Qt.Key.Key_Tab)
    qtbot.waitUntil(lambda: dialog.preview_images is not None, timeout=3000)
    np.testing.assert_array_equal(dialog.preview_images[0], slice_r)

    before = dialog.preview_images
    dialog.endian.setFocus()
    QTest.keyClick(dialog.endian, Qt.Key.Key_Up)  # big -> little: the wrong byte order
    assert dialog.endian.currentText() == "little"
    noisy, _ = changed(before)
    np.testing.assert_array_equal(noisy, slice_r.astype(np.int16).byteswap())  # each value's bytes swapped
