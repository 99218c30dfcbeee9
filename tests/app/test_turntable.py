"""The turntable (issue 17): framed as the image export (the visible region), GIF and MP4 with a sidecar, a
progress dialog that paints before the first frame and cancels with a click, and a "saved" message that stays."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QObject, Qt
from PySide6.QtWidgets import QPushButton

from tests.app.test_main_window import export_and_wait, settle

pytestmark = pytest.mark.gui


def _zoomed(qtbot, win) -> None:
    settle(qtbot, win)
    with qtbot.waitSignal(win.canvas.zoom_finished, timeout=5000):
        win.canvas.zoom_by(1.8)
    settle(qtbot, win)


def test_turntable_mp4_and_gif_are_framed_as_the_image_export(loaded, qtbot, tmp_path) -> None:
    import imageio.v3 as iio
    import imageio_ffmpeg
    from PIL import Image

    win = loaded
    _zoomed(qtbot, win)
    png = tmp_path / "still.png"
    export_and_wait(qtbot, win, png)
    still = np.asarray(Image.open(png), dtype=float)
    still_region = json.loads((tmp_path / "still.png.json").read_text())["region"]
    settle(qtbot, win)

    gif = tmp_path / "turn.gif"
    with qtbot.waitSignal(win.service.turntable_finished, timeout=120_000):
        win.exporter.export_turntable(str(gif), n_frames=8, fps=8)
    frames = iio.imread(gif, index=None)
    record = json.loads((tmp_path / "turn.gif.json").read_text())
    region = record["region"]
    assert record["kind"] == "turntable" and record["turn"]["frames"] == 8
    # the visible region, not the whole view: the still's centre and extent (its pixels coarser to fit 720)
    assert region["centre_world_mm"] == pytest.approx(still_region["centre_world_mm"])
    assert region["extent_mm"] == pytest.approx(still_region["extent_mm"], abs=2 * region["pixel_size_mm"])
    assert frames.shape[0] == 8 and list(frames.shape[1:3]) == region["shape_rows_cols"]
    assert max(frames.shape[1:3]) <= 720
    first = frames[0] if frames.ndim == 3 else frames[0, ..., 0]
    rows, cols = first.shape
    small = np.asarray(Image.fromarray(still.astype(np.uint8)).resize((cols, rows), Image.BILINEAR), dtype=float)
    assert np.corrcoef(first.ravel(), small.ravel())[0, 1] > 0.97  # frame 0 is the still
    assert record["file_encoding"]["format"] == "gif" and len(record["display"]["window"]) == 2
    settle(qtbot, win)

    mp4 = tmp_path / "turn.mp4"
    with qtbot.waitSignal(win.service.turntable_finished, timeout=120_000):
        win.exporter.export_turntable(str(mp4), n_frames=8, fps=8)
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    assert tuple(meta["size"]) == (cols, rows) and meta["fps"] == pytest.approx(8.0)
    assert sum(1 for _ in reader) == 8
    assert json.loads((tmp_path / "turn.mp4.json").read_text())["file_encoding"]["format"] == "mp4"
    settle(qtbot, win)


class _Paints(QObject):
    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def eventFilter(self, obj, event) -> bool:
        if event.type() == QEvent.Type.Paint:
            self.count += 1
        return False


def test_turntable_progress_paints_at_once_cancels_and_saved_message_stays(loaded, qtbot, tmp_path) -> None:
    from PySide6.QtWidgets import QApplication, QProgressDialog

    win = loaded
    settle(qtbot, win)
    paints = _Paints()
    app = QApplication.instance()
    app.installEventFilter(paints)
    gone = tmp_path / "never.gif"
    try:
        win.exporter.export_turntable(str(gone), n_frames=200, fps=10)
        dialog = win.exporter.progress_dialog
        assert isinstance(dialog, QProgressDialog) and dialog.isVisible()
        assert paints.count > 0  # painted before this call returned: not a black box until the first frame
    finally:
        app.removeEventFilter(paints)
    qtbot.waitUntil(lambda: dialog.value() >= 1, timeout=20_000)
    with qtbot.waitSignal(win.service.turntable_cancelled, timeout=20_000):
        qtbot.mouseClick(dialog.findChild(QPushButton), Qt.MouseButton.LeftButton)
    assert win.exporter.progress_dialog is None and not gone.exists() and not (tmp_path / "never.gif.json").exists()
    settle(qtbot, win)

    win.scheduler.refine_enabled = True  # the redraw after the turntable ends in "Refining…" / "Exact image…"
    out = tmp_path / "turn.gif"
    with qtbot.waitSignal(win.service.turntable_finished, timeout=60_000):
        win.exporter.export_turntable(str(out), n_frames=4, fps=10)
    t0 = time.monotonic()
    seen = []
    while time.monotonic() - t0 < 2.0:
        qtbot.wait(50)
        seen.append(win.statusBar().currentMessage())
    assert all(m.startswith("Saved the turntable") for m in seen), set(seen)
    qtbot.waitUntil(
        lambda: "Saved" not in win.statusBar().currentMessage() or win.scheduler.is_settled(), timeout=60_000
    )
    settle(qtbot, win, timeout=60_000)


def test_turntable_is_refused_in_one_line_while_effects_are_shown(loaded, qtbot, tmp_path) -> None:
    """Issue 19: turntables are grey X-rays only; with a depth cue on (a real key on the slider) Save turntable says
    so in one line before asking anything and writes nothing; with the effects off it saves as before."""
    from PySide6.QtCore import QTimer
    from PySide6.QtTest import QTest
    from PySide6.QtWidgets import QApplication

    from app.dialogs import TurntableDialog
    from app.turntable import NO_EFFECTS

    win = loaded
    settle(qtbot, win)
    slider = win.effects.panel.depth
    win.effects.dock.raise_()
    slider.setFocus()
    QTest.keyClick(slider, Qt.Key.Key_PageUp)
    assert win.effects.model.effects.active
    settle(qtbot, win)
    asked: list = []

    def reject_dialogs() -> None:  # a dialog that should not have opened is closed, not waited on
        for w in QApplication.topLevelWidgets():
            if isinstance(w, TurntableDialog) and w.isVisible():
                asked.append(w)
                w.reject()

    guard = QTimer()
    guard.timeout.connect(reject_dialogs)
    guard.start(100)
    win.act_turntable.trigger()
    guard.stop()
    assert not asked and win.last_error == NO_EFFECTS and "\n" not in NO_EFFECTS
    gif = tmp_path / "turn.gif"
    win.last_error = ""
    win.exporter.export_turntable(str(gif), n_frames=4, fps=4)
    qtbot.wait(300)
    assert win.last_error == NO_EFFECTS and not gif.exists()
    for box in list(win._message_boxes):
        box.close()
    QTest.keyClick(slider, Qt.Key.Key_Home)  # effects off: the turntable is saved
    settle(qtbot, win)
    with qtbot.waitSignal(win.service.turntable_finished, timeout=120_000):
        win.exporter.export_turntable(str(gif), n_frames=4, fps=4)
    assert gif.is_file()
    settle(qtbot, win)
