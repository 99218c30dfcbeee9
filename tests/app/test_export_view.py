"""Save image exports what is shown: the region of the view visible on the zoomed and panned canvas, at the
data's resolution (at least the screen's), rendered exact in the render thread, with that region's geometry in
the sidecar."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt, QTimer
from PySide6.QtGui import QMouseEvent, QPainter, QWheelEvent
from PySide6.QtWidgets import QApplication

from fvr_core import FourierRenderer, ImageGeometry, View
from fvr_core.reference import classified, exact_projection, relative_error

pytestmark = pytest.mark.gui

M, N = Qt.MouseButton.MiddleButton, Qt.MouseButton.NoButton
SHOTS = Path(os.environ.get("FVR_SHOTS", "/tmp/shots17b"))


def _mouse(canvas, kind: QEvent.Type, pos: QPoint, button, buttons) -> None:
    ev = QMouseEvent(
        kind, QPointF(pos), QPointF(canvas.mapToGlobal(pos)), button, buttons, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(canvas, ev)


def _wheel(canvas, pos: QPoint, notches: int) -> None:
    """A mouse wheel turned ``notches`` clicks (120 each) over ``pos``, as a real wheel sends it."""
    ev = QWheelEvent(
        QPointF(pos),
        QPointF(canvas.mapToGlobal(pos)),
        QPoint(0, 0),
        QPoint(0, 120 * notches),
        N,
        Qt.KeyboardModifier.NoModifier,
        Qt.ScrollPhase.NoScrollPhase,
        False,
    )
    QApplication.sendEvent(canvas, ev)


def _settle(qtbot, win) -> None:
    if not win.scheduler.is_settled():
        qtbot.waitSignal(win.view_settled, timeout=60_000).wait()


def test_export_is_the_zoomed_and_panned_region_exact(loaded, qtbot, tmp_path, small_phantom) -> None:
    win = loaded
    canvas = win.canvas
    win.scheduler.refine_enabled = True  # a settled export is exact
    _settle(qtbot, win)
    z0 = canvas.zoom
    # zoom in with the wheel about a point right of and above the centre, then pan with a middle-button drag
    anchor = QPoint(canvas.width() // 2 + 80, canvas.height() // 2 - 40)
    for _ in range(5):  # five clicks of 2^(1/5) each
        _wheel(canvas, anchor, 1)
        qtbot.wait(30)
    qtbot.waitUntil(lambda: not canvas._zoom_timer.isActive(), timeout=5000)
    assert canvas.zoom == pytest.approx(z0 * 2.0, rel=1e-6)
    c = canvas.rect().center()
    pan0 = canvas.pan
    _mouse(canvas, QEvent.Type.MouseButtonPress, c, M, M)
    for k in range(1, 6):
        qtbot.wait(15)
        _mouse(canvas, QEvent.Type.MouseMove, QPoint(c.x() - 24 * k, c.y() + 10 * k), N, M)
    _mouse(canvas, QEvent.Type.MouseButtonRelease, QPoint(c.x() - 120, c.y() + 50), M, N)
    assert canvas.pan == pytest.approx((pan0[0] - 120, pan0[1] + 50))
    _settle(qtbot, win)
    SHOTS.mkdir(parents=True, exist_ok=True)
    shot, image = win.grab(), canvas.grab_image()  # a widget grab leaves the GL window out: paint it in
    painter = QPainter(shot)
    painter.drawImage(win.canvas_container.mapTo(win, QPoint(0, 0)), image)
    painter.end()
    shot.save(str(SHOTS / "zoomed_window.png"))
    image.save(str(SHOTS / "zoomed_canvas.png"))

    # what the canvas shows, worked out here from its zoom and pan
    shown = win.scheduler.frame.geometry
    rect = canvas.image_rect()
    w, h = canvas.width(), canvas.height()
    mm_px = shown.pixel_size * shown.shape[1] / rect.width()
    x0, x1 = max(0.0, rect.left()), min(float(w), rect.right())
    y0, y1 = max(0.0, rect.top()), min(float(h), rect.bottom())
    assert x1 - x0 < rect.width() and y1 - y0 < rect.height()  # zoomed in: only part of the image is visible
    width_mm, height_mm = (x1 - x0) * mm_px, (y1 - y0) * mm_px
    top_left = (
        shown.centre + (x0 - rect.center().x()) * mm_px * shown.right + (y0 - rect.center().y()) * mm_px * shown.down
    )
    centre = top_left + width_mm / 2 * shown.right + height_mm / 2 * shown.down
    data_mm = min(small_phantom.spacing)
    expected_px = min(data_mm, mm_px / canvas.devicePixelRatio())  # the data's, or the screen's where finer

    out = tmp_path / "zoomed.npy"
    ticks: list[float] = []
    timer = QTimer(interval=10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000):
        assert win.exporter.export_image(str(out))
        t0 = time.perf_counter()
        timer.start()
        assert win.exporter.progress_dialog is not None  # the window stays live; the export renders elsewhere
        assert "Rendering the export" in win.statusBar().currentMessage()
    timer.stop()
    gaps = np.diff([t0, *ticks, time.perf_counter()])
    print(
        f"export took {1e3 * gaps.sum():.0f} ms; GUI thread: {len(ticks)} timer ticks, longest gap "
        f"{1e3 * gaps.max():.0f} ms"
    )
    assert len(ticks) >= 3  # the GUI thread's event loop ran while the export rendered
    assert win.exporter.progress_dialog is None
    record = json.loads((tmp_path / "zoomed.npy.json").read_text())
    image = np.load(out)
    geo = record["geometry"]
    rows, cols = geo["shape_rows_cols"]
    p = geo["pixel_size_mm"]
    assert image.shape == (rows, cols) and image.dtype == np.float32
    # (b) the pixel size: the data's finest spacing, or the screen's pixels where those are finer
    assert p == pytest.approx(expected_px, rel=1e-9)
    # (a) the region: centre and extent within a pixel of what the canvas shows
    region = record["region"]
    np.testing.assert_allclose(region["centre_world_mm"], centre, atol=1e-6)
    # (an even count of pixels: exactly one pixel off where the extent is an odd whole number of them)
    assert abs(cols * p - width_mm) <= p * (1 + 1e-9) and abs(rows * p - height_mm) <= p * (1 + 1e-9)
    np.testing.assert_allclose(region["extent_mm"], [width_mm, height_mm], rtol=1e-9)
    corner = np.asarray(geo["pixel00_world_mm"]) - 0.5 * p * shown.right - 0.5 * p * shown.down
    assert np.linalg.norm(corner - top_left) <= p
    np.testing.assert_allclose(region["rotation"], shown.rotation, atol=1e-12)
    assert region["exact"] is True and not region["capped_to_max_side"]

    # (c) the image: a renderer of the same volume, refined, at that geometry; and the exact projection
    egeo = ImageGeometry(shown.rotation, np.asarray(region["centre_world_mm"]), p, (rows, cols))
    tf = win.state.transfer
    ref = FourierRenderer(small_phantom, n_spectra=win.state.info.n_spectra)
    ref.refine(tf)
    # as shown: with View > Suppress ringing (on by default) the export is footprint-filtered too
    assert record["antialias"] is win.scheduler.antialias is True
    direct = View(ref, egeo, "final").render(tf, antialias=win.scheduler.antialias).image
    assert relative_error(image, direct) < 1e-4
    # the spatial-domain projection interpolates the voxel columns bilinearly, the Fourier image trigonometrically:
    # at 0.2 mm pixels of 4 mm voxels they differ at the phantom's sharp edges by several per cent, so both are
    # compared blurred by one voxel; a region one voxel off (a wrong centre) is several times further away
    from scipy.ndimage import gaussian_filter

    values = classified(small_phantom, tf, ref.floor)
    sigma = data_mm / p

    def error_to(g: ImageGeometry) -> float:
        exact = exact_projection(small_phantom, g, values)
        return relative_error(gaussian_filter(image, sigma), gaussian_filter(exact, sigma))

    err = error_to(egeo)
    off = error_to(ImageGeometry(egeo.rotation, egeo.centre + data_mm * egeo.right, p, (rows, cols)))
    print(
        f"export {cols}x{rows} px of {p:.4g} mm; relative error to exact_projection {err:.4f} "
        f"(blurred by a voxel; a region one voxel off: {off:.4f})"
    )
    assert err < 0.03 and off > 5 * err  # measured: 2.2 % and 21 %
    # the exported PNG of the same view, to look at beside the window
    png = SHOTS / "zoomed_export.png"
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000):
        assert win.exporter.export_image(str(png), overwrite=True)
    assert json.loads((SHOTS / "zoomed_export.png.json").read_text())["geometry"] == geo
    _settle(qtbot, win)
    qtbot.wait(50)
    assert win.statusBar().currentMessage().startswith(f"Saved {png}")  # not replaced by the redraw's notice


def test_visible_region_rules() -> None:
    """The region is the canvas's overlap with the image square; pixels: the data's or the screen's where
    finer (or the data's alone), capped at MAX_EXPORT_SIDE per side with ``capped`` set."""
    from app.export import MAX_EXPORT_SIDE, visible_region

    shown = ImageGeometry(np.eye(3), np.array([1.0, 2.0, 3.0]), 2.0, (200, 200))  # 400 mm square
    # the whole square inside an 800 x 600 canvas at 1 mm per screen pixel: all of it, at the data's 4 mm
    whole = visible_region((800, 600), (200.0, 100.0, 400.0), shown, 4.0)
    assert whole.offset_mm == (0.0, 0.0) and whole.extent_mm == (400.0, 400.0)
    assert whole.pixel_size == 1.0 and whole.shape == (400, 400)  # the screen's 1 mm pixels are finer
    assert visible_region((800, 600), (200.0, 100.0, 400.0), shown, 4.0, at_least_screen=False).shape == (100, 100)
    # zoomed 4x and panned: a square of 1600 px (0.25 mm each) spanning x -1000..600 and y -500..1100: the
    # canvas shows its x 0..600 and y 0..600, 150 mm square, centred 500 px right of the square's centre
    part = visible_region((800, 600), (-1000.0, -500.0, 1600.0), shown, 4.0)
    assert part.extent_mm == (150.0, 150.0) and part.offset_mm == (125.0, 0.0)
    np.testing.assert_allclose(part.geometry(shown).centre, [1.0 + 125.0, 2.0, 3.0])
    assert part.pixel_size == 0.25 and part.shape == (600, 600) and not part.capped
    hidpi = visible_region((800, 600), (-1000.0, -500.0, 1600.0), shown, 0.01, device_pixel_ratio=2.0)
    assert hidpi.capped and hidpi.wanted == 0.01 and max(hidpi.shape) == MAX_EXPORT_SIDE
    assert hidpi.pixel_size == pytest.approx(150.0 / MAX_EXPORT_SIDE)
    assert visible_region((800, 600), (900.0, 0.0, 400.0), shown, 4.0) is None  # nothing on screen


def test_cancel_the_export_from_its_progress_dialog(loaded, qtbot, tmp_path, monkeypatch, slow_refinement) -> None:
    """Cancel in the progress dialog (a real click) stops the export in the render thread: nothing is written,
    the status says so, and the view is drawn again."""
    from PySide6.QtWidgets import QPushButton

    win = loaded
    win.scheduler.refine_enabled = True
    _settle(qtbot, win)
    # a long refinement that polls its cancel flag
    started = slow_refinement(win.service._render_worker._renderer, "refining: filling")
    out = tmp_path / "never.png"
    assert win.exporter.export_image(str(out))
    dialog = win.exporter.progress_dialog
    qtbot.waitUntil(lambda: bool(started) and dialog.value() >= 9, timeout=10_000)
    assert "refining" in dialog.labelText()
    button = dialog.findChild(QPushButton)
    with qtbot.waitSignal(win.service.export_cancelled, timeout=10_000):
        qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert win.exporter.progress_dialog is None and not win.service.exporting
    assert not out.exists() and not (tmp_path / "never.png.json").exists()
    assert "cancelled" in win.statusBar().currentMessage()
    monkeypatch.undo()
    _settle(qtbot, win)


def test_export_resolution_is_chosen_in_the_file_menu(loaded, qtbot, tmp_path) -> None:
    """File > Export resolution (a real click on the item): the data's resolution exports the same region at the
    finest voxel spacing, whatever the screen's pixels; the choice is remembered."""
    from PySide6.QtCore import QSettings

    win = loaded
    _settle(qtbot, win)
    menu = win.export_resolution_menu
    data = next(a for a in menu.actions() if a.data() == "data")
    assert [a.data() for a in menu.actions() if a.isChecked()] == ["auto"]
    menu.popup(win.mapToGlobal(QPoint(100, 100)))
    qtbot.waitExposed(menu)
    qtbot.mouseClick(menu, Qt.MouseButton.LeftButton, pos=menu.actionGeometry(data).center())
    assert data.isChecked() and QSettings().value("export/resolution") == "data"
    out = tmp_path / "data.npy"
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        assert win.exporter.export_image(str(out))
    record = json.loads((tmp_path / "data.npy.json").read_text())
    spacing = min(win.state.info.spacing)
    rows, cols = record["geometry"]["shape_rows_cols"]
    width, height = record["region"]["extent_mm"]
    assert record["geometry"]["pixel_size_mm"] == spacing and np.load(out).shape == (rows, cols)
    assert abs(cols * spacing - width) <= spacing and abs(rows * spacing - height) <= spacing
    _settle(qtbot, win)


def test_an_export_too_large_for_the_memory_is_refused_with_the_way_out(loaded, qtbot, tmp_path, monkeypatch) -> None:
    """Without refinement an export slices all M spectra at its working size; when that would not fit, it fails
    with a message naming the size and the fix, before allocating, and writes nothing."""
    import app.render_worker as rw

    win = loaded
    _settle(qtbot, win)
    monkeypatch.setattr(rw, "available_memory", lambda: 2**20)  # 1 MiB free
    out = tmp_path / "big.tif"
    with qtbot.waitSignal(win.error_shown, timeout=60_000) as blocker:
        assert win.exporter.export_image(str(out))
    assert "GiB" in blocker.args[0] and "Export resolution" in blocker.args[0]
    assert not out.exists() and win.exporter.progress_dialog is None and not win.service.exporting
    for box in list(win._message_boxes):
        box.close()
    _settle(qtbot, win)
