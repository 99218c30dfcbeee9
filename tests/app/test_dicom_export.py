"""DICOM export from the viewer (Ctrl+S, the DICOM filter) and the patient/study panel of a DICOM source."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QFileDialog, QInputDialog

from tests.dicom_series import IDENTITY, write_ct_series

pytestmark = pytest.mark.gui

DICOM_FILTER = "DICOM Secondary Capture, 16-bit (*.dcm)"


def _save_with_ctrl_s(qtbot, win, monkeypatch, out, wait: bool = True) -> None:
    """Press Ctrl+S in the window; the save dialog answers ``out`` with the DICOM filter. With ``wait``, until
    the export (rendered in the render thread) has written its files."""
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(out), DICOM_FILTER))
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    if not wait:
        QTest.keyClick(win, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)
        return
    with qtbot.waitSignal(win.service.export_finished, timeout=60_000):
        QTest.keyClick(win, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)


def _settle(qtbot, win) -> None:
    if not win.scheduler.is_settled():
        qtbot.waitSignal(win.view_settled, timeout=30_000).wait()


def test_dicom_source_shows_its_patient_and_exports_into_its_study(
    window, qtbot, tmp_path, monkeypatch, open_and_wait
) -> None:
    series = tmp_path / "series"
    series.mkdir()
    write_ct_series(series, shape=(40, 36, 16))
    open_and_wait(window, path=series)
    panel = window.source_panel.labels
    assert panel["PatientName"].text() == "Doe, Jane" and panel["PatientID"].text() == "P-0042"
    assert panel["StudyDate"].text() == "2024-01-31" and panel["SeriesDescription"].text() == "Head 1mm"
    assert "DICOM source" in window.source_panel.note.text()
    window.state.set_threshold(300.0)
    _settle(qtbot, window)
    data = tmp_path / "shown.npy"  # the same region as float32, to check the DICOM's values against
    with qtbot.waitSignal(window.service.export_finished, timeout=60_000):
        assert window.exporter.export_image(str(data))
    _settle(qtbot, window)
    display = window.state.display  # what the export windows with (the redraw after it may refit the window)
    out = tmp_path / "shown.dcm"
    _save_with_ctrl_s(qtbot, window, monkeypatch, out)
    assert out.is_file() and (tmp_path / "shown.dcm.json").is_file()
    frame = SimpleNamespace(
        image=np.load(data),
        geometry=SimpleNamespace(
            pixel_size=json.loads((tmp_path / "shown.dcm.json").read_text())["geometry"]["pixel_size_mm"]
        ),
    )
    ds = pydicom.dcmread(out)
    assert str(ds.PatientName) == "Doe^Jane" and ds.StudyInstanceUID == IDENTITY["StudyInstanceUID"]
    assert ds.StudyDate == "20240131" and ds.SeriesInstanceUID != IDENTITY["SeriesInstanceUID"]
    assert ds.SeriesDescription == "FVR value >= 300 HU, anterior view"
    assert float(ds.PixelSpacing[0]) == pytest.approx(frame.geometry.pixel_size)
    assert (ds.Rows, ds.Columns) == frame.image.shape
    slope = float(ds.RescaleSlope)
    values = ds.pixel_array * slope + float(ds.RescaleIntercept)
    assert np.abs(values - frame.image).max() <= 0.5 * slope * 1.001
    assert float(ds.WindowCenter) == pytest.approx(display.level, rel=1e-6)
    assert float(ds.WindowWidth) == pytest.approx(display.width, rel=1e-6)
    image = sitk.ReadImage(str(out))
    assert image.GetSpacing()[0] == pytest.approx(frame.geometry.pixel_size)
    assert np.abs(sitk.GetArrayFromImage(image).reshape(frame.image.shape) - frame.image).max() <= 0.5 * slope * 1.001


def test_a_non_dicom_volume_asks_for_the_patient(loaded, qtbot, tmp_path, monkeypatch) -> None:
    win = loaded
    _settle(qtbot, win)
    assert "not from DICOM" in win.source_panel.note.text() and win.source_panel.labels["PatientName"].text() == "–"
    answers = [("Smith^John", True), ("", True), ("ignored", False)]
    monkeypatch.setattr(QInputDialog, "getText", lambda *a, **k: answers.pop(0))
    _save_with_ctrl_s(qtbot, win, monkeypatch, tmp_path / "named.dcm")
    assert str(pydicom.dcmread(tmp_path / "named.dcm").PatientName) == "Smith^John"
    _save_with_ctrl_s(qtbot, win, monkeypatch, tmp_path / "anon.dcm")
    anon = pydicom.dcmread(tmp_path / "anon.dcm")
    assert str(anon.PatientName) == "ANONYMOUS" and anon.PatientID.startswith("FVR-")
    _save_with_ctrl_s(qtbot, win, monkeypatch, tmp_path / "cancelled.dcm", wait=False)  # the question: cancelled
    assert not (tmp_path / "cancelled.dcm").exists() and not answers
    assert "cancelled" in win.statusBar().currentMessage()
