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


def _colour(qtbot, win):
    """Two colour classes (bone, soft tissue) shown and settled (exact) on the small phantom."""
    from fvr_core import TransferFunction
    from fvr_core.classes import ColourClass
    from fvr_core.effects import Effects, EffectsFrame

    win.scheduler.antialias = False  # the oracle below is the classes' settled images (no footprint filter)
    win.scheduler.refine_enabled = True
    classes = (
        ColourClass(TransferFunction.threshold(300.0), (1.0, 0.95, 0.8), 1.0, "bone"),
        ColourClass(TransferFunction.window(-100.0, 150.0, 40.0), (0.95, 0.45, 0.3), 1.0, "soft"),
    )
    win.effects.model.set_effects(Effects(classes))
    qtbot.waitUntil(lambda: isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.frame.exact, timeout=60_000)
    settle(qtbot, win)
    return classes


def test_colour_turntable_frames_are_the_settled_class_frames_at_each_rotation(
    loaded, qtbot, tmp_path, small_phantom
) -> None:
    """Issue 19: with colour classes shown the turntable is RGB, each frame the settled (exact) class frame at its
    rotation on the visible region (ClassView.settle on a renderer of its own, through the sidecar's window, to
    the GIF palette's quantisation), rendered in the render thread (the call returns with its dialog up and no
    file yet), and the sidecar lists the classes."""
    import imageio.v3 as iio

    from fvr_core import FourierRenderer, ImageGeometry
    from fvr_core.classes import ClassView
    from fvr_core.display import to_uint8
    from fvr_core.views import axis_angle_quaternion, quaternion_to_matrix

    win = loaded
    _zoomed(qtbot, win)
    classes = _colour(qtbot, win)
    shown = win.scheduler.frame.geometry
    gif, n = tmp_path / "colour.gif", 6
    with qtbot.waitSignal(win.service.turntable_finished, timeout=180_000):
        win.exporter.export_turntable(str(gif), n_frames=n, fps=6)
        assert win.exporter.progress_dialog is not None and win.exporter.progress_dialog.isVisible()
        assert not gif.exists()
    frames = iio.imread(gif, index=None)
    record = json.loads((tmp_path / "colour.gif.json").read_text())
    region = record["region"]
    rows, cols = region["shape_rows_cols"]
    assert frames.shape == (n, rows, cols, 3) and frames.dtype == np.uint8
    assert [c["name"] for c in record["classes"]] == ["bone", "soft"] and record["transfer_function"] is None
    assert record["exact"] and record["turn"]["frames"] == n and "depth_cue" not in record
    assert np.abs(frames[..., 0].astype(float) - frames[..., 2]).mean() > 5  # colour, not grey in RGB
    window = tuple(record["display"]["window"])
    axis = np.asarray(record["turn"]["axis_world"])
    centre, pivot = np.asarray(region["centre_world_mm"]), np.asarray(small_phantom.center)
    r = FourierRenderer(small_phantom, cache=None)
    wanted = []
    for k in range(n):
        turn = quaternion_to_matrix(axis_angle_quaternion(axis, 2.0 * np.pi * k / n))
        square = r.geometry(
            turn @ shown.rotation, "final", max(rows, cols), region["pixel_size_mm"], pivot + turn @ (centre - pivot)
        )
        geo = ImageGeometry(square.rotation, square.centre, square.pixel_size, (rows, cols))
        cv = ClassView(r, geo.rotation, list(classes), geometry=geo)
        cv.settle()
        wanted.append(to_uint8(cv.rgb, window).astype(float))
    for k in range(n):
        diff = np.abs(frames[k].astype(float) - wanted[k])
        # a GIF frame holds 256 colours: measured 1.0-1.2 levels on average, 7 at the 99th percentile
        assert diff.mean() < 3.0 and np.percentile(diff, 99) <= 14, (k, diff.mean(), np.percentile(diff, 99))
        if k % (n // 2):  # not the unturned frame (the symmetric phantom's back view is its mirror: the same)
            unturned = np.abs(frames[k].astype(float) - wanted[0]).mean()
            assert unturned > 4 * diff.mean() + 2, (k, unturned, diff.mean())  # measured 28
    settle(qtbot, win, timeout=60_000)


def test_effects_turntable_cancels_within_a_frame_and_writes_nothing(loaded, qtbot, tmp_path) -> None:
    """Cancel (a real click) on a colour turntable's progress dialog, once its first class images are rendered,
    stops it in the render thread: nothing is written, and the view settles again."""
    from PySide6.QtWidgets import QProgressDialog

    win = loaded
    _colour(qtbot, win)
    gone = tmp_path / "never.gif"
    win.exporter.export_turntable(str(gone), n_frames=200, fps=10)
    dialog = win.exporter.progress_dialog
    assert isinstance(dialog, QProgressDialog) and dialog.isVisible() and "in colour" in dialog.labelText()
    qtbot.waitUntil(lambda: dialog.value() >= 2, timeout=60_000)
    assert dialog.maximum() == 400  # two classes: each class's image of each frame is a step
    t0 = time.monotonic()
    with qtbot.waitSignal(win.service.turntable_cancelled, timeout=20_000):
        qtbot.mouseClick(dialog.findChild(QPushButton), Qt.MouseButton.LeftButton)
    assert time.monotonic() - t0 < 5.0
    assert win.exporter.progress_dialog is None and not gone.exists() and not (tmp_path / "never.gif.json").exists()
    assert list(tmp_path.iterdir()) == []  # no temporary file left either
    settle(qtbot, win, timeout=60_000)
