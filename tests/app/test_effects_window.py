"""Colour classes, depth cueing and shading in the real window: histogram regions dragged with real mouse events,
the settled class images against the band-limited oracle (fvr_core.reference), depth cue from the front and the
back, the RGB canvas, the per-class accuracy readout and the colour export."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt

from fvr_core import named_view
from fvr_core.effects import EffectsFrame
from fvr_core.reference import bandlimited_projection, classified, relative_error
from tests.app.test_main_window import drag, send_mouse, slider_handle_centre

pytestmark = pytest.mark.gui


@pytest.fixture()
def colour(window, small_phantom, open_and_wait, qtbot):
    """The window on the small phantom with the bone / soft tissue / vessels classes settled (exact)."""
    win = window
    win.scheduler.antialias = False  # the oracle is the band-limited projection (no footprint filter)
    open_and_wait(win, small_phantom)
    win.scheduler.refine_enabled = True
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.effects.panel.preset.setCurrentIndex(win.effects.panel.preset.findData("bone-soft-vessels"))
    qtbot.waitUntil(lambda: isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.frame.exact, timeout=60_000)
    return win


def _renderer(win):
    return win.service._render_worker._renderer  # the render thread's; read only, between frames


def _region_point(win, value: float) -> QPoint:
    """Where the histogram shows ``value`` (at mid height), in the plot's viewport coordinates."""
    vb = win.histogram.plot_item.vb
    y = vb.viewRect().center().y()
    return win.histogram.plot_widget.mapFromScene(vb.mapViewToScene(QPointF(value, y)))


def test_dragging_a_class_region_rerenders_and_settles_to_the_exact_projection(colour, qtbot, small_phantom) -> None:
    win = colour
    before = win.scheduler.frame
    soft = win.effects.model.effects.classes[0]
    assert soft.transfer.mode == "window" and (soft.transfer.lo, soft.transfer.hi) == (-100.0, 150.0)
    assert len(win.effects.regions.regions) == 3
    assert not win.histogram.threshold_line.isVisible()  # the class regions stand in for the grey line
    shown: list = []
    win.frame_displayed.connect(shown.append)
    viewport = win.histogram.plot_widget.viewport()
    # drag the soft-tissue region's middle 120 HU up: it leaves the phantom's fat (-114..-85 HU) behind and keeps
    # its soft tissue (16..57 HU)
    points = [_region_point(win, v) for v in (25.0, 45.0, 75.0, 105.0, 145.0)]
    # the pointer first rests over the region (pyqtgraph gives a drag to the item the hover offered it to)
    send_mouse(viewport, QEvent.Type.MouseMove, points[0], Qt.MouseButton.NoButton, Qt.MouseButton.NoButton)
    qtbot.wait(40)
    drag(qtbot, viewport, points, wait_ms=40)
    moved = win.effects.model.effects.classes[0].transfer
    assert -20.0 < moved.lo < 60.0 and 230.0 < moved.hi < 310.0  # both edges moved by the drag (~120 HU)
    assert moved.hi - moved.lo == pytest.approx(250.0, abs=2.0)
    assert win.effects.model.effects.classes[1:] == before.effects.classes[1:]  # the other classes stay
    qtbot.waitUntil(lambda: len(shown) >= 2, timeout=30_000)  # the drag re-rendered (while dragging, then exact)
    qtbot.waitUntil(
        lambda: (
            isinstance(win.scheduler.frame, EffectsFrame)
            and win.scheduler.frame.exact
            and win.scheduler.frame.effects == win.effects.model.effects
        ),
        timeout=60_000,
    )
    frame = win.scheduler.frame
    assert relative_error(frame.planes[0], before.planes[0]) > 0.05  # the soft-tissue image changed (no fat)
    assert relative_error(frame.rgb, before.rgb) > 0.01  # and so did the RGB image
    np.testing.assert_array_equal(frame.planes[2], before.planes[2])  # bone: untouched, still exact
    r = _renderer(win)
    geo = frame.geometry
    for c, plane in zip(frame.effects.classes, frame.planes):
        ref = bandlimited_projection(
            small_phantom, geo, classified(small_phantom, c.transfer, r.floor), period=r.working_geometry(geo).shape
        )
        if np.linalg.norm(ref) == 0:  # the phantom has no contrast vessels: the settled class image is empty
            assert np.abs(plane).max() < 1e-4 * np.abs(frame.planes).max(), c.name
        else:
            assert relative_error(plane, ref) < 1e-3, c.name
    assert sum(np.linalg.norm(p) > 0 for p in frame.planes) >= 2
    # the canvas shows the RGB texture: bone white-ish, soft tissue skin, vessels red -> channels differ
    img = win.canvas.grab_image()
    assert not img.isNull()
    arr = np.array(
        [[img.pixelColor(x, y).getRgb()[:3] for x in range(0, img.width(), 8)] for y in range(0, img.height(), 8)]
    )
    lit = arr[arr.sum(axis=2) > 90]
    assert lit.size and np.mean(lit[:, 0].astype(float) - lit[:, 2]) > 10  # red above blue: colour, not grey
    # the accuracy readout covers each class and says what it does not cover
    listed = win.effects.panel.classes_label.text()
    # every class listed whole: its "<=" escaped, not read as the start of a tag that hides the rest
    assert "bone: value &gt;= 450" in listed and "&lt;= value &lt;=" in listed
    text = win.effects.panel.accuracy.text()
    for c in frame.effects.classes:
        assert c.name in text
    assert "refined" in win.canvas._info_text or "exact" in win.canvas._info_text


def test_depth_cue_changes_the_image_and_tells_front_from_back(window, small_phantom, open_and_wait, qtbot) -> None:
    win = window
    win.scheduler.antialias = False
    open_and_wait(win, small_phantom)
    win.scheduler.refine_enabled = True  # every image compared is exact: only the depth cue tells them apart

    def exact_shown() -> np.ndarray:
        qtbot.waitUntil(
            lambda: win.scheduler.is_settled() and win.service.is_refined(win.scheduler.frame), timeout=60_000
        )
        return win.scheduler.frame.image.copy()

    def shown(view: str) -> np.ndarray:
        win.state.set_view(view)
        return exact_shown()

    front, back = shown("anterior"), shown("posterior")
    # a plain X-ray seen from the back is the mirror image of the one from the front
    assert relative_error(np.fliplr(back), front) < 0.02
    slider = win.effects.panel.depth
    c = slider_handle_centre(slider)
    end = QPoint(slider.width() - 4, c.y())
    drag(qtbot, slider, [c, QPoint((c.x() + end.x()) // 2, c.y()), end], wait_ms=40)
    assert win.effects.model.effects.depth > 0.9
    cued_back = exact_shown()
    assert isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.frame.effects.depth > 0.9
    assert relative_error(cued_back, back) > 0.05  # depth cue on changes the image
    cued_front = shown("anterior")
    assert relative_error(np.fliplr(cued_back), cued_front) > 0.05  # and the front and back now differ
    assert np.allclose(win.state.rotation, named_view("anterior"))
    assert "depth cue" in win.canvas._info_text


def _saved(qtbot, win, path, **kwargs) -> list[Path]:
    """Save the image with effects (rendered in the render thread) and wait for the files."""
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000) as done:
        assert win.effects.save_image(path, **kwargs)
    return [Path(p) for p in done.args[0]]


def test_shading_and_colour_export_with_sidecar(colour, qtbot, tmp_path, monkeypatch) -> None:
    from tests.app.test_review_fixes import NO, Dialogs

    win = colour
    plain = win.scheduler.frame
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.effects.model.set_shading(3.0, 45.0)
    shaded = win.scheduler.frame
    assert shaded.effects.relief_px == 3.0
    assert relative_error(shaded.planes[2], plain.planes[2]) > 0.02
    region = win.exporter.visible_region(win.exporter._chosen_pixel_size())
    written = []
    for suffix in (".png", ".tif", ".npy"):
        written += _saved(qtbot, win, tmp_path / f"head{suffix}")
    assert sorted(p.name for p in written) == sorted(
        ["head.png", "head.png.json", "head.tif", "head.tif.json", "head.npy", "head.npy.json"]
    )
    planes = np.load(tmp_path / "head.npy")
    assert planes.shape == (3, *region.shape) and planes.dtype == np.float32
    side = json.loads((tmp_path / "head.tif.json").read_text())
    assert [c["name"] for c in side["classes"]] == [c.name for c in shaded.effects.classes]
    assert side["region"]["pixel_size_mm"] == region.pixel_size
    # the relief shown, in mm, on the export's pixels (the export looks as the screen does)
    assert side["shading"]["relief_mm"] == pytest.approx(3.0 * shaded.geometry.pixel_size)
    assert side["shading"]["relief_px"] == pytest.approx(3.0 * shaded.geometry.pixel_size / region.pixel_size)
    assert side["exact"] and side["region"]["exact"]  # settled: exact, so no basis error readout to report
    import tifffile

    tif = tifffile.imread(tmp_path / "head.tif")
    assert tif.dtype == np.uint16 and tif.shape == (*region.shape, 3)
    d = Dialogs(monkeypatch)  # the files exist: asked first (answered No), nothing is rendered or replaced
    before = (tmp_path / "head.png").read_bytes()
    assert not win.effects.save_image(tmp_path / "head.png")
    assert len(d.questions) == 1 and d.answer == NO and "head.png" in d.questions[0][1]
    assert (tmp_path / "head.png").read_bytes() == before and not win.service.exporting
    with pytest.raises(ValueError, match=r"saved as \.png, \.tif"):
        win.effects.save_image(tmp_path / "head.dcm")
    win.effects.panel.preset.setCurrentIndex(0)  # classes off: the grey line and no regions again
    assert win.effects.regions.regions == [] and win.histogram.threshold_line.isVisible()
    # a grey shaded image is written as fvr render --shade writes it, in the window shown
    qtbot.waitUntil(lambda: isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.frame.rgb is None)
    _saved(qtbot, win, tmp_path / "grey.npy")
    grey = np.load(tmp_path / "grey.npy")
    assert grey.shape == region.shape and grey.dtype == np.float32
    side = json.loads((tmp_path / "grey.npy.json").read_text())
    assert side["classes"] == [] and side["transfer_function"]["lo"] == 300
    assert side["shading"]["relief_mm"] == pytest.approx(3.0 * shaded.geometry.pixel_size)
    qtbot.waitUntil(win.scheduler.is_settled, timeout=60_000)
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.effects.model.set_shading(0.0, 45.0)  # nothing beyond the grey X-ray: Save image is the usual export
    with pytest.raises(ValueError, match="no image with effects is shown"):
        win.effects.save_image(tmp_path / "plain.png")


def test_colour_save_renders_the_visible_region_at_the_export_resolution(
    colour, qtbot, tmp_path, small_phantom, monkeypatch
) -> None:
    """File > Save image with colour classes shown renders the visible region at the export resolution (here the
    data's, 4 mm, not the canvas frame's pixels) in the render thread, every class settled: the GUI thread runs
    while it renders, the planes are the classes' exact images on that geometry, the sidecar records it."""
    from PySide6.QtCore import QTimer

    from fvr_core import FourierRenderer, ImageGeometry
    from fvr_core.classes import ClassView
    from tests.app.test_review_fixes import Dialogs

    win = colour
    win.exporter.set_resolution("data")
    shown = win.scheduler.frame
    spacing = min(small_phantom.spacing)
    region = win.exporter.visible_region(spacing)
    assert region.pixel_size == spacing and region.shape != shown.geometry.shape  # not the canvas frame's
    out = tmp_path / "classes.npy"
    d = Dialogs(monkeypatch)
    d.typed = (str(out), "Class planes (*.npy)")
    ticks: list[float] = []
    finished: list[float] = []
    timer = QTimer(interval=1)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    win.service.export_finished.connect(lambda *_: finished.append(time.perf_counter()))
    with qtbot.waitSignal(win.service.export_finished, timeout=120_000):
        win.exporter.save_dialog()  # File > Save image (Ctrl+S): effects are shown, so the colour save
        # it returned before the render finished: the export is in the render thread, its progress dialog up
        assert win.service.exporting and win.exporter.progress_dialog is not None and not out.exists()
        timer.start()
    timer.stop()
    # the GUI thread's event loop ran while the export rendered: a 1 ms timer fired before the export's end
    # (a count of ticks would depend on how long the small phantom's export takes)
    assert finished and ticks and ticks[0] < finished[0] and not d.questions
    assert win.exporter.progress_dialog is None and "Saved" in win.statusBar().currentMessage()
    planes = np.load(out)
    side = json.loads((tmp_path / "classes.npy.json").read_text())
    assert planes.shape == (len(shown.effects.classes), *region.shape)
    assert side["geometry"]["pixel_size_mm"] == spacing and side["region"]["pixel_size_mm"] == spacing
    assert side["geometry"]["shape_rows_cols"] == list(region.shape) == side["region"]["shape_rows_cols"]
    assert side["exact"] and all(c["exact"] for c in side["classes"])
    # the classes' exact images rendered directly at that geometry, on a renderer of its own
    geo = ImageGeometry(
        shown.geometry.rotation, np.array(side["region"]["centre_world_mm"]), region.pixel_size, region.shape
    )
    cv = ClassView(FourierRenderer(small_phantom, cache=None), geo.rotation, shown.effects.classes, geometry=geo)
    cv.settle()
    assert all(cv.exact)
    top = float(np.abs(planes).max())
    for c, plane, want in zip(shown.effects.classes, planes, cv.images):
        if np.linalg.norm(want) == 0:  # the phantom has no contrast vessels
            assert np.abs(plane).max() <= 1e-5 * top, c.name
        else:
            assert relative_error(plane, want) < 1e-5, c.name
    qtbot.waitUntil(win.scheduler.is_settled, timeout=60_000)


def test_classes_go_off_on_a_volume_not_in_hu(colour, qtbot, open_and_wait) -> None:
    from fvr_core import Volume

    win = colour
    said: list[str] = []
    win.effects._status = lambda message, ms: said.append(message)  # the status line shows later notices over it
    data = np.zeros((24, 24, 24), np.uint8)
    data[6:18, 6:18, 6:18] = 200
    open_and_wait(win, Volume(data, units="", name="cube"))
    assert win.effects.model.effects.classes == () and win.effects.regions.regions == []
    assert any("presets are in HU, cube is not" in m for m in said)


def test_depth_cue_and_shading_follow_a_rotation_drag_and_settle(window, small_phantom, open_and_wait, qtbot) -> None:
    win = window
    open_and_wait(win, small_phantom)
    win.scheduler.refine_enabled = True
    win.effects.model.set_depth(0.8)
    slider = win.effects.panel.relief  # shading: a real drag of its slider, previews while it moves
    c = slider_handle_centre(slider)
    seen: list = []
    win.frame_displayed.connect(seen.append)
    drag(qtbot, slider, [c, QPoint(c.x() + 20, c.y()), QPoint(c.x() + 60, c.y())], wait_ms=40)
    assert win.effects.model.effects.relief_px > 0
    # the first depth-cued and shaded frames compile their kernels (numba, cached after): on a fresh clone of
    # a loaded 2-core machine that took over 60 s (twice in a row, then 6-8 s for the whole test)
    qtbot.waitUntil(lambda: win.scheduler.is_settled(), timeout=180_000)
    seen.clear()
    r0 = win.state.rotation
    canvas = win.canvas
    m = QPoint(canvas.width() // 2, canvas.height() // 2)
    drag(qtbot, canvas, [m, *(QPoint(m.x() + 15 * k, m.y() + 4 * k) for k in range(1, 7))], wait_ms=60)
    assert not np.allclose(win.state.rotation, r0)
    qtbot.waitUntil(lambda: win.scheduler.is_settled() and win.service.is_refined(win.scheduler.frame), timeout=60_000)
    previews = [f for f in seen if f.quality == "preview"]
    assert previews and all(isinstance(f, EffectsFrame) and f.effects.depth == 0.8 for f in seen)
    assert all(f.effects.relief_px > 0 for f in seen)  # every frame of the drag had both effects
    final = win.scheduler.frame
    assert final.quality == "final" and final.exact and np.allclose(final.geometry.rotation, win.state.rotation)


def test_classes_of_no_preset_choose_no_entry_so_off_can_be_chosen(loaded, qtbot) -> None:
    """Classes from the command line (--class) are of no preset: the preset box shows none, not "Off" (which
    then could not be chosen to turn them off); a key on the box chooses Off and the classes go."""
    from PySide6.QtTest import QTest

    from fvr_core.classes import parse_class
    from fvr_core.effects import Effects

    win = loaded
    panel, model = win.effects.panel, win.effects.model
    model.restore(Effects((parse_class("300::red"),)))
    assert model.preset == "" and panel.preset.currentIndex() == -1
    win.effects.dock.raise_()
    panel.preset.setFocus()
    QTest.keyClick(panel.preset, Qt.Key.Key_Home)
    assert panel.preset.currentIndex() == 0 and not model.effects.classes
    qtbot.waitUntil(
        lambda: not isinstance(win.scheduler.frame, EffectsFrame) and win.scheduler.is_settled(), timeout=60_000
    )


def test_cancel_the_colour_export_from_its_progress_dialog(
    colour, qtbot, tmp_path, monkeypatch, slow_refinement
) -> None:
    """The colour save's progress dialog says which class is being settled; Cancel (a real click) stops it in the
    render thread and nothing is written, as for the grey export."""
    from PySide6.QtWidgets import QPushButton

    win = colour
    started = slow_refinement(_renderer(win))  # a long refinement that polls its cancel flag
    out = tmp_path / "never.png"
    assert win.effects.save_image(out)
    dialog = win.exporter.progress_dialog
    qtbot.waitUntil(lambda: bool(started) and "settling class 1 of" in dialog.labelText(), timeout=20_000)
    with qtbot.waitSignal(win.service.export_cancelled, timeout=10_000):
        qtbot.mouseClick(dialog.findChild(QPushButton), Qt.MouseButton.LeftButton)
    assert win.exporter.progress_dialog is None and not win.service.exporting
    assert not out.exists() and not (tmp_path / "never.png.json").exists()
    assert "cancelled" in win.statusBar().currentMessage()
    monkeypatch.undo()
    qtbot.waitUntil(win.scheduler.is_settled, timeout=60_000)


def test_a_dragged_depth_cue_readout_is_its_own_error_and_over_5_percent_is_never_green(
    window, small_phantom, open_and_wait, qtbot
) -> None:
    """Issue 19: with the depth cue on and the frame from the basis (refinement off: as while dragging) the Controls
    panel's readout is the depth-cued frame's own estimate (the depth-weighted truncation of the basis without
    exact edges: several per cent at 300 HU, not the plain frame's readout), never green above
    5 %, and the Colour, depth and shading tab says in one sentence what it covers."""
    from app.widgets import GREEN, error_colour

    win = window
    win.scheduler.antialias = False
    open_and_wait(win, small_phantom)
    win.scheduler.refine_enabled = False
    qtbot.waitUntil(win.scheduler.is_settled, timeout=60_000)
    plain = win.panels.estimate["image_relative_error"]
    with qtbot.waitSignal(win.view_settled, timeout=60_000):
        win.effects.model.set_depth(0.7)
    qtbot.waitUntil(lambda: win.effects.estimate is not None, timeout=30_000)
    frame, est = win.scheduler.frame, win.effects.estimate
    assert isinstance(frame, EffectsFrame) and not frame.exact and frame.effects.depth == 0.7
    err = est["image_relative_error"]
    assert err > 0.05 and err > 2 * plain, (err, plain)
    assert win.panels.estimate["image_relative_error"] == err
    qtbot.waitUntil(lambda: error_colour(err) in win.controls.error_dot.styleSheet(), timeout=5000)  # next refresh
    assert GREEN not in win.controls.error_dot.styleSheet()
    text = win.effects.panel.accuracy.text()
    assert "depth cue&#x27;s ramp" in text or "depth cue's ramp" in text
    assert "not estimated" not in text
