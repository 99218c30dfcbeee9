"""Save image exports what is shown: the region of the view visible on the zoomed and panned canvas, at the
data's resolution (at least the screen's), rendered exact in the render thread, with that region's geometry in
the sidecar."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent, QPainter, QWheelEvent
from PySide6.QtWidgets import QApplication

from fvr_core import FourierRenderer, ImageGeometry, View
from fvr_core.reference import classified, exact_projection, relative_error

pytestmark = pytest.mark.gui

M, N = Qt.MouseButton.MiddleButton, Qt.MouseButton.NoButton
SHOTS = Path(os.environ.get("FVR_SHOTS", "/tmp/shots17b"))


def _mouse(canvas, kind: QEvent.Type, pos: QPoint, button, buttons) -> None:
    ev = QMouseEvent(kind, QPointF(pos), QPointF(canvas.mapToGlobal(pos)), button, buttons,
                     Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(canvas, ev)


def _wheel(canvas, pos: QPoint, notches: int) -> None:
    """A mouse wheel turned ``notches`` clicks (120 each) over ``pos``, as a real wheel sends it."""
    ev = QWheelEvent(QPointF(pos), QPointF(canvas.mapToGlobal(pos)), QPoint(0, 0), QPoint(0, 120 * notches),
                     N, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase, False)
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
    top_left = (shown.centre + (x0 - rect.center().x()) * mm_px * shown.right
                + (y0 - rect.center().y()) * mm_px * shown.down)
    centre = top_left + width_mm / 2 * shown.right + height_mm / 2 * shown.down
    data_mm = min(small_phantom.spacing)
    expected_px = min(data_mm, mm_px / canvas.devicePixelRatio())  # the data's, or the screen's where finer

    out = tmp_path / "zoomed.npy"
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000):
        assert win.exporter.export_image(str(out))
        assert win.exporter.progress_dialog is not None  # the window stays live; the export renders elsewhere
        assert "Rendering the export" in win.statusBar().currentMessage()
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
    assert abs(cols * p - width_mm) <= p and abs(rows * p - height_mm) <= p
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
    direct = View(ref, egeo, "final").render(tf).image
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
    print(f"export {cols}x{rows} px of {p:.4g} mm; relative error to exact_projection {err:.4f} "
          f"(blurred by a voxel; a region one voxel off: {off:.4f})")
    assert err < 0.03 and off > 5 * err  # measured: 2.2 % and 21 %
    # the exported PNG of the same view, to look at beside the window
    png = SHOTS / "zoomed_export.png"
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000):
        assert win.exporter.export_image(str(png), overwrite=True)
    assert json.loads((SHOTS / "zoomed_export.png.json").read_text())["geometry"] == geo
    _settle(qtbot, win)
