"""DICOM export (fvr_core.dicom_out, ``fvr render -o OUT.dcm``): read back with pydicom and SimpleITK."""

from __future__ import annotations

import json

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk

from fvr_core import named_view
from fvr_core.cli import main
from fvr_core.dicom_out import (
    SOP_CLASS,
    orientation_letters,
    publish_dicom,
    series_description,
    write_dicom,
)
from fvr_core.display import OutputExistsError
from fvr_core.io import load_volume
from tests.dicom_series import IDENTITY, write_ct_series


def _image() -> np.ndarray:
    rng = np.random.default_rng(1)
    img = np.zeros((48, 40), np.float32)
    img[10:38, 8:30] = 5000.0 + 2000.0 * rng.random((28, 22), dtype=np.float32)
    img[0, 0] = -35.0  # Fourier ringing below zero must survive
    return img


def _values(ds) -> np.ndarray:
    return ds.pixel_array.astype(np.float64) * float(ds.RescaleSlope) + float(ds.RescaleIntercept)


def test_round_trip_pydicom_and_simpleitk(tmp_path) -> None:
    img = _image()
    path = tmp_path / "frame.dcm"
    rotation = named_view("left")
    enc = write_dicom(
        path,
        img,
        rotation=rotation,
        pixel_size_mm=0.625,
        window=(100.0, 6000.0),
        units="HU",
        identity=IDENTITY,
        description=series_description("value >= 300 HU", rotation),
    )
    ds = pydicom.dcmread(path)
    assert ds.SOPClassUID == SOP_CLASS and ds.file_meta.MediaStorageSOPClassUID == SOP_CLASS
    assert ds.BitsAllocated == 16 and ds.PixelRepresentation == 0 and ds.PhotometricInterpretation == "MONOCHROME2"
    assert ds.pixel_array.dtype == np.uint16 and ds.pixel_array.shape == img.shape
    slope = float(ds.RescaleSlope)
    assert np.abs(_values(ds) - img).max() <= 0.5 * slope * 1.001  # quantisation only
    assert float(ds.WindowCenter) == pytest.approx(3050.0) and float(ds.WindowWidth) == pytest.approx(5900.0)
    assert [float(v) for v in ds.PixelSpacing] == [0.625, 0.625]
    assert list(ds.PatientOrientation) == [orientation_letters(rotation[:, 0]), orientation_letters(rotation[:, 1])]
    # patient and study copied; the series and the instance are new
    assert str(ds.PatientName) == "Doe^Jane" and ds.PatientID == "P-0042" and ds.PatientSex == "F"
    assert ds.StudyInstanceUID == IDENTITY["StudyInstanceUID"] and ds.StudyDate == "20240131"
    assert ds.AccessionNumber == "ACC9" and ds.StudyDescription == "CT head"
    assert ds.SeriesInstanceUID != IDENTITY["SeriesInstanceUID"] and ds.SeriesNumber == 1003
    assert ds.ReferencedSeriesSequence[0].SeriesInstanceUID == IDENTITY["SeriesInstanceUID"]
    assert ds.SeriesDescription == "FVR value >= 300 HU, left view" and ds.Modality == "OT"
    assert enc["series_instance_uid"] == ds.SeriesInstanceUID and not enc["anonymous"]
    # SimpleITK applies the rescale itself and reads the spacing
    im = sitk.ReadImage(str(path))
    assert im.GetSize()[:2] == (40, 48) and im.GetSpacing()[:2] == pytest.approx((0.625, 0.625))
    arr = sitk.GetArrayFromImage(im).reshape(img.shape)
    assert np.abs(arr - img).max() <= 0.5 * slope * 1.001
    # a second export is another series of the same study
    again = write_dicom(tmp_path / "b.dcm", img, rotation=rotation, pixel_size_mm=1.0, identity=IDENTITY)
    assert again["series_instance_uid"] != enc["series_instance_uid"]
    assert again["study_instance_uid"] == IDENTITY["StudyInstanceUID"]


def test_anonymous_and_named_exports_and_invert(tmp_path) -> None:
    img = _image()
    write_dicom(tmp_path / "a.dcm", img, rotation=named_view("anterior"), pixel_size_mm=1.0, invert=True)
    ds = pydicom.dcmread(tmp_path / "a.dcm")
    assert str(ds.PatientName) == "ANONYMOUS" and ds.PatientID.startswith("FVR-")
    assert ds.PhotometricInterpretation == "MONOCHROME1"  # inverted: dense material dark
    assert list(ds.PatientOrientation) == ["L", "F"]  # anterior view: image right = patient left, down = feet
    write_dicom(
        tmp_path / "n.dcm",
        img,
        rotation=named_view("anterior"),
        pixel_size_mm=1.0,
        identity={"PatientName": "Smith^John"},
    )
    ds2 = pydicom.dcmread(tmp_path / "n.dcm")
    assert str(ds2.PatientName) == "Smith^John" and ds2.PatientID.startswith("FVR-")
    assert ds2.StudyInstanceUID != ds.StudyInstanceUID  # two anonymous exports are two studies


def test_publish_dicom_is_all_or_nothing_and_never_overwrites(tmp_path) -> None:
    path = tmp_path / "x.dcm"

    def record(enc: dict) -> dict:
        return {"file_encoding": enc}

    publish_dicom(path, _image(), record, rotation=np.eye(3), pixel_size_mm=1.0)
    side = json.loads((tmp_path / "x.dcm.json").read_text())
    assert side["file_encoding"]["sop_class_uid"] == SOP_CLASS
    before = path.read_bytes()
    with pytest.raises(OutputExistsError):
        publish_dicom(path, _image() * 2, record, rotation=np.eye(3), pixel_size_mm=1.0)
    assert path.read_bytes() == before
    (tmp_path / "y.dcm.json").write_text("{}")  # the sidecar exists: the image is not written either
    with pytest.raises(OutputExistsError):
        publish_dicom(tmp_path / "y.dcm", _image(), record, rotation=np.eye(3), pixel_size_mm=1.0)
    assert not (tmp_path / "y.dcm").exists()


def test_loader_keeps_the_dicom_identity(tmp_path) -> None:
    write_ct_series(tmp_path)
    vol = load_volume(tmp_path)
    ident = vol.meta["dicom_identity"]
    assert ident["PatientName"] == "Doe^Jane" and ident["StudyDate"] == "20240131"
    assert ident["SeriesDescription"] == "Head 1mm" and ident["StudyInstanceUID"] == IDENTITY["StudyInstanceUID"]


def test_fvr_render_writes_dicom_in_the_source_study(tmp_path, capsys) -> None:
    series = tmp_path / "series"
    series.mkdir()
    write_ct_series(series)
    out = tmp_path / "out.dcm"
    args = [str(series), "-o", str(out), "--tau", "300", "--view", "left", "--size", "48", "--terms", "3"]
    assert main(args) == 0
    ds = pydicom.dcmread(out)
    side = json.loads((tmp_path / "out.dcm.json").read_text())
    assert str(ds.PatientName) == "Doe^Jane" and ds.StudyInstanceUID == IDENTITY["StudyInstanceUID"]
    assert ds.SeriesInstanceUID != IDENTITY["SeriesInstanceUID"]
    assert ds.SeriesDescription == "FVR value >= 300 HU, left view"
    assert float(ds.PixelSpacing[0]) == pytest.approx(side["geometry"]["pixel_size_mm"])
    assert (ds.Rows, ds.Columns) == tuple(side["geometry"]["shape_rows_cols"])
    assert side["file_encoding"]["rescale_slope"] == pytest.approx(float(ds.RescaleSlope))
    # the same render as float32 data: the DICOM holds it to within its quantisation
    assert main([*args[:2], str(tmp_path / "same.npy"), *args[3:]]) == 0
    ref = np.load(tmp_path / "same.npy")
    assert np.abs(_values(ds) - ref).max() <= 0.5 * float(ds.RescaleSlope) * 1.01 + 1e-3 * np.abs(ref).max()
    before = out.read_bytes()
    assert main(args) == 2  # never replaced without --overwrite
    assert "exists" in capsys.readouterr().err and out.read_bytes() == before


def test_fvr_render_dicom_from_a_non_dicom_volume(tmp_path) -> None:
    import nrrd

    data = np.full((20, 18, 16), -1000, np.int16)
    data[5:15, 4:14, 4:12] = 700
    src = tmp_path / "v.nrrd"
    nrrd.write(
        str(src),
        data,
        {"space": "left-posterior-superior", "space directions": np.eye(3), "space origin": [0.0, 0.0, 0.0]},
    )
    common = ["--tau", "300", "--size", "32", "--terms", "2"]
    assert main([str(src), "-o", str(tmp_path / "anon.dcm"), *common]) == 0
    assert main([str(src), "-o", str(tmp_path / "named.dcm"), "--patient-name", "Roe^Richard", *common]) == 0
    anon, named = pydicom.dcmread(tmp_path / "anon.dcm"), pydicom.dcmread(tmp_path / "named.dcm")
    assert str(anon.PatientName) == "ANONYMOUS" and str(named.PatientName) == "Roe^Richard"
    assert anon.StudyInstanceUID != named.StudyInstanceUID and "ReferencedSeriesSequence" not in anon
