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


def test_open_recent_restores_the_crop_and_drops_a_stale_one(
    window, phantom_nrrd, open_and_wait, qtbot, tmp_path, write_nrrd
):
    """Issue 18: a crop typed into the 3-D pane's mm fields and applied (real keys and click) is remembered with
    the file; after the window closed, Open recent in a new one builds the cropped spectra again (the refined
    image is the exact projection of the crop), the pane's box and fields show it and the sidecar records it.
    When the file has changed since (another shape), the crop is dropped with one message and the whole
    volume opens."""
    import json

    from app.main_window import MainWindow
    from fvr_core import TransferFunction
    from fvr_core.crop import CropBox, crop_volume
    from fvr_core.io import load_volume
    from fvr_core.phantom import head_phantom
    from fvr_core.reference import bandlimited_projection, classified, relative_error
    from tests.app.test_navigator import _show_pane

    win = window
    a = tmp_path / "patient_a.nrrd"
    shutil.copy(phantom_nrrd, a)
    open_and_wait(win, path=a)
    nav = _show_pane(qtbot, win)
    full = np.asarray(win.state.info.full_box_mm)
    x_high = float(np.round(full[0].mean(), 1))
    field = nav.fields[1]  # x, highest
    field.setFocus()
    field.selectAll()
    QTest.keyClicks(field, f"{x_high:.1f}")
    QTest.keyClick(field, Qt.Key.Key_Return)
    with qtbot.waitSignal(win.volume_loaded, timeout=60_000):
        QTest.mouseClick(nav.apply_button, Qt.MouseButton.LeftButton)
    crop = win.state.info.crop
    assert crop is not None and crop["index_ranges"][1:] == [[0, 48], [0, 42]]
    assert 0.35 < crop["index_ranges"][0][1] / 48 < 0.65
    settle(qtbot, win)
    win.close()

    again = MainWindow()
    qtbot.addWidget(again)
    again.scheduler.image_size, again.scheduler.antialias = 128, False
    again.scheduler.refine_enabled = False
    again.resize(1200, 800)
    again.show()
    qtbot.waitExposed(again)
    try:
        action = next(x for x in again.recent_menu.actions() if x.statusTip() == str(a))
        with qtbot.waitSignal(again.view_settled, timeout=60_000):
            action.trigger()
        info = again.state.info
        assert info.crop == crop
        tf = TransferFunction.threshold(300.0)
        again.scheduler.refine_enabled = True  # the exact image of this transfer function
        again.state.set_transfer(tf)
        qtbot.waitUntil(lambda: again.service.refined_transfer == tf and again.scheduler.is_settled(), timeout=60_000)
        frame = again.scheduler.frame
        whole = load_volume(str(a))
        sub = crop_volume(whole, CropBox.from_ranges(crop["index_ranges"]))
        err = relative_error(frame.image, bandlimited_projection(sub, frame.geometry, classified(sub, tf, info.floor)))
        assert err < 1e-3, err
        full_ref = bandlimited_projection(whole, frame.geometry, classified(whole, tf, info.floor))
        assert relative_error(frame.image, full_ref) > 0.1  # the whole volume's image is far from it

        nav = again.navigator  # the pane (open again with the saved layout) shows the crop: box, fields, line
        assert nav.isVisible()
        qtbot.waitUntil(lambda: nav.plotter is not None and bool(nav.shown_levels), timeout=30_000)
        np.testing.assert_allclose(nav.crop_bounds(), crop["bounds_mm_lps"], atol=0.051)
        np.testing.assert_allclose(
            np.asarray(nav._actors["crop"].GetBounds()),
            np.asarray(crop["bounds_mm_lps"]).ravel(),
            atol=1e-6,
        )
        import pyvista as pv

        handles = pv.PolyData()
        nav._box_widget.GetPolyData(handles)  # the box widget (to edit the crop) sits on the crop too
        np.testing.assert_allclose(handles.bounds, np.asarray(crop["bounds_mm_lps"]).ravel(), atol=1e-6)
        assert nav.status.text().startswith("Projecting the crop") and nav.uncrop_button.isEnabled()
        out = tmp_path / "reopened.npy"
        with qtbot.waitSignal(again.service.export_finished, timeout=60_000):
            assert again.exporter.export_image(str(out))
        assert json.loads((tmp_path / "reopened.npy.json").read_text())["volume"]["crop"] == crop

        # the file changed (another shape): the crop is dropped with one message, the whole volume opens
        write_nrrd(a, head_phantom((40, 48, 42), (4.0, 4.0, 5.0)))
        warnings: list[str] = []
        again.warning_shown.connect(warnings.append)
        action = next(x for x in again.recent_menu.actions() if x.statusTip() == str(a))
        with qtbot.waitSignal(again.volume_loaded, timeout=60_000):
            action.trigger()
        assert again.state.info.shape == (40, 48, 42) and again.state.info.crop is None
        assert len(warnings) == 1 and "crop remembered" in warnings[0] and "40×48×42" in warnings[0], warnings
        assert "crop" not in next(e for e in again.recent.entries() if e["path"] == str(a))
        assert not nav.uncrop_button.isEnabled()
        for box in list(again._message_boxes):
            box.done(0)
        settle(qtbot, again)
    finally:
        again.close()


def test_a_remembered_crop_that_no_longer_fits_is_dropped(small_phantom) -> None:
    """The prepare worker's check of a remembered crop: the same file gives the same crop; a file moved (same
    shape, the box now holds other voxels) or moved away (the box lies outside) gives the whole volume and a
    note; a crop asked for now that does not fit is an error."""
    from app.jobs import PrepareJob
    from app.prepare_worker import _apply_crop
    from fvr_core.crop import crop_record

    vol = small_phantom
    lo = np.asarray(vol.origin, float)
    box = ((lo[0], lo[0] + 80.0), (lo[1], lo[1] + 100.0), (lo[2] + 20.0, lo[2] + 150.0))
    cropped, note = _apply_crop(vol, PrepareJob("x", crop_mm=box))
    assert note == "" and cropped.shape == (21, 26, 27)
    check = crop_record(cropped)
    job = PrepareJob("x", crop_mm=box, crop_check=check)
    again, note = _apply_crop(vol, job)
    assert note == "" and crop_record(again) == check
    moved = vol.replace(origin=tuple(lo + [8.0, 0.0, 0.0]))
    kept, note = _apply_crop(moved, job)
    assert kept is moved and "no longer fits" in note and "other voxels" in note
    away = vol.replace(origin=tuple(lo + [1000.0, 0.0, 0.0]))
    kept, note = _apply_crop(away, job)
    assert kept is away and "no longer fits" in note and "fewer than 2 voxels" in note
    with pytest.raises(ValueError, match="fewer than 2 voxels"):
        _apply_crop(away, PrepareJob("x", crop_mm=box))


def test_a_downsampled_file_keeps_its_crop_and_drops_a_stale_one(qapp, small_phantom, tmp_path, write_nrrd) -> None:
    """The prepare worker (run here in the test's thread) on a file read at every 2nd voxel, whose uncropped
    volume has a crop record of its own (the downsample): a remembered crop that still fits is applied; one
    remembered from another file is dropped, and the VolumeInfo says so (the installer then forgets it)."""
    from app.jobs import PrepareJob
    from app.prepare_worker import PrepareWorker

    path = tmp_path / "patient.nrrd"
    write_nrrd(path, small_phantom)
    worker = PrepareWorker()
    got: list = []
    worker.prepared.connect(lambda _id, _r, info: got.append(info))
    worker.failed.connect(lambda _id, message: got.append(message))
    lo = np.asarray(small_phantom.origin, float)
    box = ((lo[0], lo[0] + 80.0), (lo[1], lo[1] + 188.0), (lo[2], lo[2] + 205.0))
    worker.prepare(PrepareJob(str(path), n_spectra=2, image_size=64, downsample=2, crop_mm=box))
    first = got.pop()
    assert first.crop is not None and first.crop["step"] == [2, 2, 2] and first.crop["index_ranges"][0] == [0, 21]
    assert not first.crop_dropped and not first.warnings
    worker.prepare(PrepareJob(str(path), n_spectra=2, image_size=64, downsample=2, crop_mm=box, crop_check=first.crop))
    same = got.pop()
    assert same.crop == first.crop and not same.crop_dropped and not same.warnings
    other = {**first.crop, "file_shape": [40, 48, 42]}  # remembered of the file before it changed
    worker.prepare(PrepareJob(str(path), n_spectra=2, image_size=64, downsample=2, crop_mm=box, crop_check=other))
    dropped = got.pop()
    assert dropped.crop_dropped and dropped.shape == (24, 24, 21)
    assert dropped.crop is not None and dropped.crop["index_ranges"] == [[0, 48], [0, 48], [0, 42]]  # the downsample
    assert len(dropped.warnings) == 1 and "48×48×42" in dropped.warnings[0] and "40×48×42" in dropped.warnings[0]
