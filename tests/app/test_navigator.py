"""The 3-D navigator pane: one rotation for both views, the crop box, the threshold surface, a hidden pane.

Real mouse events on the X-ray canvas and on the VTK widget; real spectra of the cropped volume compared with
the exact projection (fvr_core.reference)."""

from __future__ import annotations

import json
import time

import numpy as np
from PySide6.QtCore import QEvent, QObject, QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from fvr_core import TransferFunction, Volume
from fvr_core.crop import CropBox, crop_volume
from fvr_core.reference import bandlimited_projection, classified, exact_projection, relative_error

L, N = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton


def _send(target, kind: QEvent.Type, pos: QPoint, button, buttons) -> None:
    ev = QMouseEvent(kind, QPointF(pos), QPointF(target.mapToGlobal(pos)), button, buttons, Qt.KeyboardModifier(0))
    QApplication.sendEvent(target, ev)


def _drag(qtbot, target, points: list[QPoint], wait_ms: int = 30) -> None:
    _send(target, QEvent.Type.MouseButtonPress, points[0], L, L)
    for p in points[1:]:
        qtbot.wait(wait_ms)
        _send(target, QEvent.Type.MouseMove, p, N, L)
    qtbot.wait(wait_ms)
    _send(target, QEvent.Type.MouseButtonRelease, points[-1], L, N)


def _show_pane(qtbot, win):
    nav = win.navigator
    with qtbot.waitSignal(nav.surface_built, timeout=30_000):
        nav.show()
    assert nav.plotter is not None, nav.unavailable
    return nav


def _screen_point(nav, world) -> QPoint:
    """Widget position of a world point in the pane (VTK display coordinates: origin bottom left, pixels)."""
    ren = nav.plotter.renderer
    ren.SetWorldPoint(*[float(v) for v in world], 1.0)
    ren.WorldToDisplay()
    x, y, _ = ren.GetDisplayPoint()
    ratio = nav.plotter.devicePixelRatioF()
    return QPoint(round(x / ratio), round(nav.plotter.height() - y / ratio))


def test_turning_the_xray_turns_the_3d_camera(qtbot, loaded) -> None:
    win = loaded
    nav = _show_pane(qtbot, win)
    np.testing.assert_allclose(nav.view_direction(), win.state.rotation[:, 2], atol=1e-6)
    before = win.state.rotation
    c = QPoint(win.canvas.width() // 2, win.canvas.height() // 2)
    _drag(qtbot, win.canvas, [c, c + QPoint(40, 10), c + QPoint(90, 30)])
    after = win.state.rotation
    assert np.degrees(np.arccos(np.clip(after[:, 2] @ before[:, 2], -1, 1))) > 10
    np.testing.assert_allclose(nav.view_direction(), after[:, 2], atol=1e-6)
    np.testing.assert_allclose(-np.asarray(nav.plotter.camera.up), after[:, 1], atol=1e-6)  # image up too
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    QTest.mouseClick(nav.plotter, L, Qt.KeyboardModifier.NoModifier, QPoint(5, 5))  # the pane has the keyboard
    qtbot.keyClick(win, Qt.Key.Key_3)  # a patient-view key acts on both
    np.testing.assert_allclose(win.state.rotation[:, 2], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(nav.view_direction(), [-1, 0, 0], atol=1e-6)


def test_turning_the_3d_pane_turns_the_xray(qtbot, loaded) -> None:
    win = loaded
    nav = _show_pane(qtbot, win)
    before = win.state.rotation
    widget = nav.plotter
    c = QPoint(widget.width() // 2, widget.height() // 2 + 40)  # the crop box is off: a drag anywhere turns
    with qtbot.waitSignal(win.state.rotation_change_finished, timeout=5000):
        _drag(qtbot, widget, [c, c + QPoint(20, 0), c + QPoint(50, 5), c + QPoint(80, 10)])
    after = win.state.rotation
    assert np.degrees(np.arccos(np.clip(after[:, 2] @ before[:, 2], -1, 1))) > 10
    np.testing.assert_allclose(nav.view_direction(), after[:, 2], atol=1e-6)
    np.testing.assert_allclose(after.T @ after, np.eye(3), atol=1e-9)
    settled = win.scheduler.frame
    if not win.scheduler.is_settled():
        qtbot.waitSignal(win.view_settled, timeout=30_000).wait()
        settled = win.scheduler.frame
    np.testing.assert_allclose(settled.geometry.rotation[:, 2], after[:, 2], atol=1e-6)  # the X-ray's view


def test_moving_the_crop_box_shows_the_exact_projection_of_the_crop(qtbot, loaded, small_phantom, tmp_path) -> None:
    win = loaded
    win.scheduler.refine_enabled = True
    win.scheduler.antialias = False
    nav = _show_pane(qtbot, win)
    nav.edit_box.setChecked(True)
    full = np.asarray(win.state.info.full_box_mm)
    # the anterior view: the screen's right is the patient's left (+x); drag the +x face's handle to the middle
    handle = np.array([full[0, 1], full[1].mean(), full[2].mean()])
    target = handle.copy()
    target[0] = full[0].mean()
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        a, b = _screen_point(nav, handle), _screen_point(nav, target)
        _drag(qtbot, nav.plotter, [a, (a + b) / 2, b])
    info = win.state.info
    assert info.crop is not None
    ranges = info.crop["index_ranges"]
    assert ranges[1] == [0, small_phantom.shape[1]] and ranges[2] == [0, small_phantom.shape[2]]
    assert 0.35 < ranges[0][1] / small_phantom.shape[0] < 0.65  # about half the volume kept along x
    tf = TransferFunction.threshold(300.0)
    win.state.set_transfer(tf)
    qtbot.waitUntil(lambda: win.service.refined_transfer == tf and win.scheduler.is_settled(), timeout=60_000)
    frame = win.scheduler.frame
    sub = crop_volume(small_phantom, CropBox.from_ranges(ranges))
    # the renderer's exact image: the projection of the crop band-limited to the pixels (the refined image meets
    # it to well under 1e-3, tests/fvr_core/test_exactness.py); the uncropped volume's is far from it
    ref = bandlimited_projection(sub, frame.geometry, classified(sub, tf, info.floor))
    whole = bandlimited_projection(small_phantom, frame.geometry, classified(small_phantom, tf, info.floor))
    err = relative_error(frame.image, ref)
    assert err < 1e-3, err
    assert relative_error(frame.image, whole) > 0.1
    assert relative_error(frame.image, exact_projection(sub, frame.geometry, classified(sub, tf, info.floor))) < 0.2
    out = tmp_path / "cropped.npy"
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        assert win.exporter.export_image(str(out))
    side = json.loads((tmp_path / "cropped.npy.json").read_text())
    assert side["volume"]["crop"] == info.crop  # the crop is in the sidecar


def test_the_surface_follows_the_threshold(qtbot, loaded) -> None:
    win = loaded
    nav = _show_pane(qtbot, win)
    assert nav.shown_levels == (300.0,)
    area = {}
    for tau in (300.0, 1500.0):
        if nav.shown_levels != (tau,):
            with qtbot.waitSignal(nav.surface_built, timeout=30_000):
                win.state.set_threshold(tau)
        area[tau] = sum(a.mapper.dataset.area for n, a in nav._actors.items() if n.startswith("surface"))
    assert nav.shown_levels == (1500.0,) and 0 < area[1500.0] < 0.8 * area[300.0]
    with qtbot.waitSignal(nav.surface_built, timeout=30_000):
        win.state.set_mode("window", 1800.0)
    assert nav.shown_levels == (1500.0, 1800.0)


def test_the_pane_keeps_the_main_window_raster_and_the_xray_on_screen(qtbot, loaded) -> None:
    """The 3-D view is a native child window: a QOpenGLWidget among the main window's widgets would make the whole
    window composed in OpenGL (every slider or label repaint composing the full window in software GL), and a
    native child with native siblings hid the X-ray's own window behind its container."""
    win = loaded
    nav = _show_pane(qtbot, win)
    qtbot.wait(300)
    assert win.windowHandle().surfaceType().name == "RasterSurface"
    assert nav.plotter.window() is win and nav.plotter.isVisible()
    shot = QApplication.primaryScreen().grabWindow(0).toImage()  # what the X server shows
    for widget, name in ((win.canvas_container, "X-ray"), (nav.plotter, "3-D view")):
        top_left = widget.mapToGlobal(QPoint(0, 0))
        w, h = widget.width(), widget.height()
        grey = np.array(
            [
                [shot.pixelColor(top_left.x() + x, top_left.y() + y).value() for x in range(4, w - 4, 7)]
                for y in range(4, h - 4, 7)
            ],
            float,
        )
        # a projection or a scene on a dark background, not a blank (white or uniform) widget
        assert np.median(grey) < 100 and grey.max() > 150, (name, np.median(grey), grey.max())


def test_a_surface_built_while_the_view_turns_is_shown_when_it_rests(qtbot, loaded) -> None:
    """A new surface's first frame uploads its triangles (30 ms of the GUI thread in software GL): it waits for
    the view to rest instead of stalling a drag."""
    win = loaded
    nav = _show_pane(qtbot, win)
    assert nav.shown_levels == (300.0,)
    c = QPoint(win.canvas.width() // 2, win.canvas.height() // 2)
    _send(win.canvas, QEvent.Type.MouseButtonPress, c, L, L)
    win.state.set_threshold(1500.0)  # its surface is built in the background while the X-ray turns
    step = 0
    while nav._deferred is None:  # the built surface is held while the view moves
        step += 1
        assert step < 600, "no surface was built while the view turned"
        _send(win.canvas, QEvent.Type.MouseMove, c + QPoint(step % 40, step % 7), N, L)
        qtbot.wait(20)
        assert nav.shown_levels == (300.0,)
    with qtbot.waitSignal(nav.surface_built, timeout=5_000):  # at the release
        _send(win.canvas, QEvent.Type.MouseButtonRelease, c, L, N)
    assert nav.shown_levels == (1500.0,) and nav._deferred is None


def test_a_hidden_pane_costs_nothing(qtbot, loaded) -> None:
    win = loaded
    nav = win.navigator
    assert not nav.isVisible() and nav.plotter is None  # never shown: no VTK window, pyvista not even used
    win.state.set_threshold(700.0)
    win.set_view("left")
    qtbot.wait(SURFACE_WAIT_MS)
    assert nav.surface_builds == 0
    _show_pane(qtbot, win)
    builds = nav.surface_builds
    nav.hide()
    win.state.set_threshold(1200.0)
    win.set_view("anterior")
    qtbot.wait(SURFACE_WAIT_MS)
    assert nav.surface_builds == builds
    with qtbot.waitSignal(nav.surface_built, timeout=30_000):  # shown again: it catches up once
        nav.show()
    assert nav.shown_levels == (1200.0,)
    np.testing.assert_allclose(nav.view_direction(), win.state.rotation[:, 2], atol=1e-6)


SURFACE_WAIT_MS = 800


def _phantom_on_a_table() -> Volume:
    shape = (56, 52, 36)
    i, j, k = np.indices(shape)
    data = np.full(shape, -1000, np.int16)
    body = ((i - 28) / 22.0) ** 2 + ((j - 22) / 15.0) ** 2 < 1.0
    data[body] = 40
    data[(i - 28) ** 2 + (j - 18) ** 2 < 12] = 900
    back = int(np.max(j[body]))
    data[:, back + 1 : back + 3, :] = -850  # a mattress
    data[2:54, back + 3 : back + 7, :] = 200  # the table
    return Volume(data, spacing=(3.0, 3.0, 4.0), units="HU", modality="CT", name="body on a table")


def test_remove_table_crops_the_table_away(qtbot, window, open_and_wait) -> None:
    win = window
    vol = _phantom_on_a_table()
    open_and_wait(win, vol)
    nav = _show_pane(qtbot, win)
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        qtbot.mouseClick(nav.table_button, L)
    info = win.state.info
    assert info.crop is not None
    (i0, i1), (j0, j1), (k0, k1) = info.crop["index_ranges"]
    table_j = np.nonzero(np.any(vol.data == 200, axis=(0, 2)))[0]
    body_j = np.nonzero(np.any(vol.data == 40, axis=(0, 2)))[0]
    assert (i0, i1, k0, k1) == (0, vol.shape[0], 0, vol.shape[2])
    assert j1 <= table_j.min() and j1 > body_j.max()


def test_camera_and_rotation_convert_both_ways() -> None:
    from app.navigator import camera_from_rotation, rotation_from_camera
    from fvr_core import named_view, view_from_angles

    for r in (named_view("anterior"), named_view("superior"), view_from_angles(37.0, -21.0)):
        position, focal, up = camera_from_rotation(r, np.array([5.0, -3.0, 40.0]), 500.0)
        np.testing.assert_allclose(rotation_from_camera(position, focal, up), r, atol=1e-12)
        np.testing.assert_allclose((focal - position) / 500.0, r[:, 2], atol=1e-12)


def test_a_soft_edge_shows_its_band(qtbot, loaded) -> None:
    win = loaded
    nav = _show_pane(qtbot, win)
    with qtbot.waitSignal(nav.surface_built, timeout=30_000):
        win.state.set_transfer(TransferFunction("above", 300.0, None, 200.0))
    assert nav.shown_levels == (300.0, 200.0)  # the edge, and the band's outer end (translucent)
    opacities = sorted(a.prop.opacity for n, a in nav._actors.items() if n.startswith("surface"))
    assert opacities == [0.25, 1.0]
    # the band is drawn from its level of detail even at rest (a frame in software GL costs by the triangle),
    # blended plainly (no order-independent translucency pass)
    edge, band = nav._actors["surface0"], nav._actors["surface1"]
    assert band.mapper.dataset.n_cells < 0.5 * edge.mapper.dataset.n_cells
    assert "lod1" not in nav._actors and not nav.plotter.renderer.GetUseOIT()


def test_without_vtk_the_pane_says_so_and_the_xray_works(qtbot, loaded, monkeypatch) -> None:
    import sys

    win = loaded
    monkeypatch.setitem(sys.modules, "pyvistaqt", None)  # as where VTK or its OpenGL cannot load
    win.navigator.show()
    qtbot.wait(100)
    assert win.navigator.plotter is None and "No 3-D view" in win.navigator.unavailable
    assert "X-ray works without it" in win.navigator._placeholder.text()
    with qtbot.waitSignal(win.view_settled, timeout=30_000):
        win.set_view("left")
    np.testing.assert_allclose(win.scheduler.frame.geometry.rotation[:, 2], [-1, 0, 0], atol=1e-12)


def test_the_uncropped_spectra_render_while_the_crop_is_built(qtbot, window, open_and_wait) -> None:
    from fvr_core.phantom import head_phantom

    win = window
    vol = head_phantom((112, 112, 98), (1.7, 1.7, 2.1))  # a build long enough to turn the view meanwhile
    open_and_wait(win, vol)
    nav = _show_pane(qtbot, win)
    before = win.state.info
    b = np.asarray(before.full_box_mm).copy()
    b[2, 0] = b[2].mean()  # the upper half
    nav.set_crop_bounds(b)
    frames = []
    win.frame_displayed.connect(frames.append)
    nav.apply_crop()
    assert win.service.preparing is not None
    with qtbot.waitSignal(win.frame_displayed, timeout=10_000):
        win.set_view("left")
    assert win.service.preparing is not None, "the crop was built before the view turned"
    assert win.state.info is before  # still the uncropped volume, and it rendered the new view
    np.testing.assert_allclose(frames[-1].geometry.rotation[:, 2], [-1, 0, 0], atol=1e-12)
    qtbot.waitSignal(win.volume_loaded, timeout=60_000).wait()
    assert win.state.info.crop is not None


def test_a_moving_view_draws_the_level_of_detail_and_a_resting_one_the_full_surface(qtbot, loaded) -> None:
    from app.navigator import DETAIL_REST_MS, RENDER_INTERVAL_MS

    win = loaded
    nav = _show_pane(qtbot, win)
    full, lod = nav._actors["surface0"], nav._actors["lod0"]
    assert lod.mapper.dataset.n_cells < 0.5 * full.mapper.dataset.n_cells  # the phantom's 21 700 -> about 6 000
    drawn: list[str] = []  # which surface each frame of the pane's VTK window showed
    nav.plotter.ren_win.AddObserver(
        "StartEvent", lambda *_: drawn.append("lod" if lod.GetVisibility() else "full" if full.GetVisibility() else "")
    )
    rest_s = 1e-3 * DETAIL_REST_MS
    turned = [time.perf_counter()]  # when the view last turned
    win.state.rotation_changed.connect(lambda _r: turned.append(time.perf_counter()))
    for target in (win.canvas, nav.plotter):  # the X-ray dragged, then the pane itself
        # a frame asked before the drag is drawn first (one may wait up to MAX_POSTPONE_MS for an X-ray paint)
        qtbot.waitUntil(lambda: not nav._render_timer.isActive(), timeout=2_000)
        drawn.clear()
        c = QPoint(target.width() // 2, target.height() // 2 + 40)
        _send(target, QEvent.Type.MouseButtonPress, c, L, L)
        for step in range(1, 16):  # 0.6 s of moves: frames at most every RENDER_INTERVAL_MS, all coarse
            qtbot.wait(40)
            _send(target, QEvent.Type.MouseMove, c + QPoint(6 * step, step), N, L)
        qtbot.waitUntil(lambda: "lod" in drawn, timeout=5 * RENDER_INTERVAL_MS)
        assert set(drawn) == {"lod"}, drawn
        # held still, the button down: the full one, once the view has rested DETAIL_REST_MS
        qtbot.waitUntil(lambda: time.perf_counter() - turned[-1] > rest_s and drawn[-1] == "full", timeout=10_000)
        qtbot.wait(40)
        _send(target, QEvent.Type.MouseMove, c + QPoint(100, 20), N, L)  # moving again: coarse again
        qtbot.waitUntil(lambda: drawn[-1] == "lod", timeout=5 * RENDER_INTERVAL_MS)
        _send(target, QEvent.Type.MouseMove, c + QPoint(110, 22), N, L)  # a release right after a move: the
        _send(target, QEvent.Type.MouseButtonRelease, c + QPoint(110, 22), L, N)  # full one without the rest
        qtbot.waitUntil(lambda: drawn[-1] == "full", timeout=DETAIL_REST_MS // 2)  # at the release, at once
        assert full.GetVisibility() and not lod.GetVisibility()
    assert len(nav.render_ms) > 0 and all(ms > 0 for ms in nav.render_ms)


def test_a_pane_frame_and_an_xray_paint_never_run_back_to_back(qtbot, loaded) -> None:
    """A frame of the pane and an X-ray paint asked at once: the pane draws after the paint and PAINT_QUIET_S more
    (a turn of the event loop between them, not one stall of both); a paint asked right after a frame of the pane
    waits PAINT_QUIET_S too; an X-ray that never rests delays the pane by at most MAX_POSTPONE_MS."""
    from app.navigator import MAX_POSTPONE_MS

    win = loaded
    canvas = win.canvas
    nav = _show_pane(qtbot, win)
    qtbot.waitUntil(lambda: not nav._render_timer.isActive(), timeout=2_000)
    starts: list[float] = []
    nav.plotter.ren_win.AddObserver("StartEvent", lambda *_: starts.append(time.perf_counter()))
    for _ in range(8):
        n, painted = len(starts), canvas.paints
        canvas.update()
        nav._render_later()
        qtbot.waitUntil(lambda n=n, painted=painted: len(starts) > n and canvas.paints > painted, timeout=2_000)
        assert starts[n] >= canvas._painted_at + canvas.PAINT_QUIET_S - 1e-4, (starts[n], canvas._painted_at)
        qtbot.wait(20)
    # and the reverse: an X-ray paint asked right after a frame of the pane comes PAINT_QUIET_S after that frame
    asked: list[float] = []

    class UpdateClock(QObject):
        def eventFilter(self, obj, event) -> bool:
            if event.type() == QEvent.Type.UpdateRequest:
                asked.append(time.perf_counter())
            return False

    clock = UpdateClock()
    canvas.installEventFilter(clock)
    for _ in range(5):
        qtbot.wait(30)
        nav.plotter.render()
        ended, n = nav._frame_end, len(asked)
        canvas.update()
        qtbot.waitUntil(lambda n=n: len(asked) > n, timeout=2_000)
        assert asked[n] >= ended + canvas.PAINT_QUIET_S - 1e-4, (asked[n], ended)
    canvas.removeEventFilter(clock)
    nav._xray_busy = lambda: True  # an X-ray that paints without end
    n, t0 = len(starts), time.perf_counter()
    nav._render_later()
    qtbot.waitUntil(lambda: len(starts) > n, timeout=2_000)
    assert 0.9 * MAX_POSTPONE_MS <= 1e3 * (starts[n] - t0) <= MAX_POSTPONE_MS + 400
