"""DICOM series written with pydicom into tmp_path: slice order, row/column mapping, geometry, rescale and the
error paths (several series, single slice, duplicates, irregular spacing, undecodable or damaged pixels)."""

from __future__ import annotations

import numpy as np
import pytest
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, JPEGLSLossless, MRImageStorage, generate_uid

from fvr_core.io import (
    CorruptFileError,
    DicomSeriesInfo,
    InconsistentSeriesError,
    InvalidSelectionError,
    MultipleSeriesError,
    NotAVolumeError,
    UnsupportedFormatError,
    VolumeLoadWarning,
    list_dicom_series,
    load_volume,
)

ROWS, COLS = 6, 8
PS = (0.7, 0.5)  # PixelSpacing = [between rows (j), between columns (i)]
ANG = np.deg2rad(20)
ROW = np.array([np.cos(ANG), np.sin(ANG), 0.0])  # direction along a row (i)
COL = np.array([0.0, 0.0, -1.0])  # direction down a column (j)
NORMAL = np.cross(ROW, COL)
ORIGIN = np.array([-10.0, 20.0, 30.0])


def pixels(k: int) -> np.ndarray:
    r, c = np.mgrid[:ROWS, :COLS]
    return (100 * r + c + 1000 * k).astype(np.uint16)


def write_slice(
    path,
    pix,
    ipp,
    *,
    series,
    iop=None,
    ps=PS,
    slope="1",
    intercept="-1024",
    modality="CT",
    instance=1,
    ts=ExplicitVRLittleEndian,
    description="synthetic",
    pixel_bytes=None,
    number=1,
):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage if modality == "CT" else MRImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ts
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = modality
    ds.StudyInstanceUID = "1.2.3.4"
    ds.SeriesInstanceUID = series
    ds.SeriesDescription = description
    ds.SeriesNumber = number
    ds.InstanceNumber = instance
    ds.Rows, ds.Columns = pix.shape
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = 16
    ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 1 if pix.dtype.kind == "i" else 0
    if ipp is not None:
        ds.ImagePositionPatient = [f"{v:.6f}" for v in ipp]
    ds.ImageOrientationPatient = [f"{v:.6f}" for v in (iop if iop is not None else np.r_[ROW, COL])]
    if ps is not None:
        ds.PixelSpacing = [str(v) for v in ps]
    if slope is not None:
        ds.RescaleSlope = slope
        ds.RescaleIntercept = intercept
    ds.PixelData = pixel_bytes if pixel_bytes is not None else pix.tobytes()
    ds.save_as(path, enforce_file_format=True)


def write_series(folder, n=5, dz=2.5, *, series=None, name_order=None, positions=None, **kw):
    folder.mkdir(parents=True, exist_ok=True)
    series = series or generate_uid()
    order = name_order or list(range(n))
    for f, k in enumerate(order):
        ipp = ORIGIN + NORMAL * dz * k if positions is None else positions[k]
        write_slice(folder / f"IM{f:04d}", pixels(k), ipp, series=series, instance=n - k, **kw)
    return series


def test_slices_ordered_by_position_with_row_column_mapping(tmp_path) -> None:
    # file names and InstanceNumbers both disagree with the position order
    write_series(tmp_path / "s", n=5, name_order=[3, 0, 4, 1, 2])
    vol = load_volume(tmp_path / "s")
    assert vol.shape == (COLS, ROWS, 5)
    assert vol.data.dtype == np.int16
    assert (vol.modality, vol.units) == ("CT", "HU")
    for k in range(5):
        expected = pixels(k).astype(int) - 1024  # [row, col]
        np.testing.assert_array_equal(vol.data[:, :, k], expected.T)  # data[i=col, j=row]
    np.testing.assert_allclose(vol.spacing, (PS[1], PS[0], 2.5), rtol=1e-6)
    np.testing.assert_allclose(vol.direction, np.stack([ROW, COL, NORMAL], axis=1), atol=1e-6)
    # DICOM's own formula for a pixel centre: IPP + col * colspacing * row_dir + row * rowspacing * col_dir
    c, r, k = 7, 5, 3
    want = ORIGIN + NORMAL * 2.5 * k + c * PS[1] * ROW + r * PS[0] * COL
    np.testing.assert_allclose(vol.world_from_index([c, r, k]), want, atol=1e-5)


def test_slices_written_against_the_normal_are_reordered(tmp_path) -> None:
    write_series(tmp_path / "s", n=4, dz=-3.0)
    vol = load_volume(tmp_path / "s")
    np.testing.assert_allclose(vol.direction[:, 2], NORMAL, atol=1e-6)  # k always runs along row x column
    np.testing.assert_allclose(vol.origin, ORIGIN + NORMAL * -3.0 * 3, atol=1e-5)
    np.testing.assert_array_equal(vol.data[:, :, 0], pixels(3).astype(int).T - 1024)


def test_gantry_tilt_gives_a_sheared_k_axis(tmp_path) -> None:
    shift = np.array([0.0, 0.0, 0.0])
    pos = [ORIGIN + NORMAL * 2.0 * k + COL * 0.5 * k + shift for k in range(4)]
    write_series(tmp_path / "s", n=4, positions=pos)
    vol = load_volume(tmp_path / "s")
    np.testing.assert_allclose(vol.world_from_index([0, 0, 3]), pos[3], atol=1e-5)
    assert abs(vol.direction[:, 2] @ NORMAL) < 0.999
    assert any("gantry tilt" in n for n in vol.meta["geometry_notes"])


def test_rescale_dtypes(tmp_path) -> None:
    write_series(tmp_path / "f", n=3, slope="0.5", intercept="-10")
    vol = load_volume(tmp_path / "f")
    assert vol.data.dtype == np.float32
    np.testing.assert_allclose(vol.data[:, :, 1], pixels(1).T * 0.5 - 10)
    write_series(tmp_path / "n", n=3, slope=None)
    vol = load_volume(tmp_path / "n")
    assert vol.data.dtype == np.uint16 and vol.units == ""  # CT without a rescale: raw stored values
    write_series(tmp_path / "w", n=3, slope="20", intercept="0")  # 1000*k+... * 20 overflows int16
    vol = load_volume(tmp_path / "w")
    assert vol.data.dtype == np.int32
    np.testing.assert_array_equal(vol.data[:, :, 2], pixels(2).astype(int).T * 20)


def test_several_series_need_a_choice(tmp_path) -> None:
    a = write_series(tmp_path / "study" / "a", n=3, description="Body 3mm", number=2)
    b = write_series(tmp_path / "study" / "b", n=4, description="Lung 1mm", number=3)
    write_slice(tmp_path / "study" / "scout", pixels(0), ORIGIN, series=generate_uid(), description="Scout", number=1)
    infos = list_dicom_series(tmp_path / "study")
    assert [s.description for s in infos] == ["Scout", "Body 3mm", "Lung 1mm"]
    assert all(isinstance(s, DicomSeriesInfo) for s in infos)
    assert infos[1].shape == (COLS, ROWS, 3) and infos[1].n_slices == 3 and infos[1].modality == "CT"
    assert infos[0].problem == "a single 2-D image"
    with pytest.raises(MultipleSeriesError) as ei:
        load_volume(tmp_path / "study")
    msg = str(ei.value)
    assert msg.startswith("study: holds 2 DICOM series") and "'Body 3mm'" in msg and "'Lung 1mm'" in msg
    assert f"UID {a}" in msg and f"UID {b}" in msg and "\n" not in msg
    assert msg.endswith(f"choose one by its UID, e.g. series_uid='{a}' in Python, --series {a} with fvr render")
    assert {s.uid for s in ei.value.series} == {s.uid for s in infos}
    assert load_volume(tmp_path / "study", series_uid=b).shape == (COLS, ROWS, 4)
    assert load_volume(tmp_path / "study", series_uid=a).shape == (COLS, ROWS, 3)
    with pytest.raises(InvalidSelectionError, match="no DICOM series with UID 9.9"):
        load_volume(tmp_path / "study", series_uid="9.9")


def test_a_scout_next_to_one_series_is_ignored(tmp_path) -> None:
    write_series(tmp_path / "st", n=3)
    write_slice(tmp_path / "st" / "scout", pixels(0), ORIGIN, series=generate_uid(), description="Scout")
    vol = load_volume(tmp_path / "st")
    assert vol.shape[2] == 3 and vol.meta["other_series"]


def test_one_file_opens_its_series_and_a_lone_slice_is_refused(tmp_path) -> None:
    write_series(tmp_path / "s", n=3)
    assert load_volume(tmp_path / "s" / "IM0001").shape == (COLS, ROWS, 3)
    write_slice(tmp_path / "one.dcm", pixels(0), ORIGIN, series=generate_uid())
    with pytest.raises(NotAVolumeError, match=r"one.dcm: is a single 2-D DICOM image \(8x6\)"):
        load_volume(tmp_path / "one.dcm")


def test_duplicate_positions_and_irregular_spacing(tmp_path) -> None:
    pos = [ORIGIN + NORMAL * z for z in (0, 2, 2, 4)]
    write_series(tmp_path / "d", n=4, positions=pos)
    with pytest.raises(InconsistentSeriesError, match="same position"):
        load_volume(tmp_path / "d")
    pos = [ORIGIN + NORMAL * z for z in (0, 2, 4, 8)]  # a missing slice
    write_series(tmp_path / "g", n=4, positions=pos)
    with pytest.raises(InconsistentSeriesError, match="irregular"):
        load_volume(tmp_path / "g")


def test_mixed_sizes_are_refused(tmp_path) -> None:
    uid = write_series(tmp_path / "m", n=3)
    write_slice(tmp_path / "m" / "odd", np.zeros((4, 4), np.uint16), ORIGIN + NORMAL * 9, series=uid)
    with pytest.raises(InconsistentSeriesError, match="m: the series synthetic mixes images of different sizes"):
        load_volume(tmp_path / "m")
    with pytest.raises(InconsistentSeriesError, match="different sizes"):
        load_volume(tmp_path / "m", series_uid=uid)


def test_missing_geometry_is_assumed_with_a_warning(tmp_path) -> None:
    write_series(tmp_path / "s", n=3, positions=[None] * 3, ps=None)
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(tmp_path / "s")
    texts = " | ".join(str(w.message) for w in rec)
    assert "no ImagePositionPatient" in texts and "no PixelSpacing" in texts
    assert vol.spacing == (1.0, 1.0, 1.0)
    # ordered by InstanceNumber (written as n - k)
    np.testing.assert_array_equal(vol.data[:, :, 0], pixels(2).astype(int).T - 1024)
    # a given spacing: nothing about the pixel size is assumed any more, the slice order still is
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(tmp_path / "s", spacing=(0.5, 0.5, 3))
    texts = " | ".join(str(w.message) for w in rec)
    assert "no ImagePositionPatient" in texts and "no PixelSpacing" not in texts
    assert vol.spacing == (0.5, 0.5, 3.0)


def test_undecodable_transfer_syntax(tmp_path, monkeypatch) -> None:
    from pydicom.encaps import encapsulate

    import fvr_core.io._dicom as dicom_mod

    folder = tmp_path / "jls"
    folder.mkdir()
    uid = generate_uid()
    for k in range(3):
        write_slice(
            folder / f"f{k}",
            pixels(k),
            ORIGIN + NORMAL * k,
            series=uid,
            ts=JPEGLSLossless,
            pixel_bytes=encapsulate([b"\xff\xd8not really jpeg-ls\xff\xd9"]),
        )
    monkeypatch.setattr(dicom_mod, "_gdcm_available", lambda: False)

    class NoDecoder:  # as on a machine without pyjpegls (highdicom installs it)
        is_available = False

    monkeypatch.setattr("pydicom.pixels.get_decoder", lambda uid: NoDecoder())
    with pytest.raises(UnsupportedFormatError, match="JPEG-LS Lossless") as ei:
        load_volume(folder)
    assert "install one" in str(ei.value)


def test_jpeg2000_through_the_gdcm_fallback(monkeypatch) -> None:
    """With pydicom's decoders hidden, the real JPEG 2000 series is decoded by GDCM (SimpleITK) instead."""
    import fvr_core.io._dicom as dicom_mod
    from fvr_io_testdata import data

    folder = data("totalsegmentator/example_ct_dicom")
    ref = load_volume(folder, crop=(None, None, (0, 3)))

    class NoDecoder:
        is_available = False

    monkeypatch.setattr("pydicom.pixels.get_decoder", lambda uid: NoDecoder())
    vol = load_volume(folder, crop=(None, None, (0, 3)))
    assert dicom_mod._gdcm_available()
    np.testing.assert_array_equal(vol.data, ref.data)


def test_truncated_pixel_data(tmp_path) -> None:
    folder = tmp_path / "t"
    uid = write_series(folder, n=3)
    write_slice(folder / "IM0001", pixels(1), ORIGIN + NORMAL * 2.5, series=uid, pixel_bytes=b"\0" * 20)
    with pytest.raises(CorruptFileError, match="IM0001"):
        load_volume(folder)


def test_no_dicom_in_folder(tmp_path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "x.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    with pytest.raises(UnsupportedFormatError, match="holds no DICOM images"):
        load_volume(tmp_path)
    assert list_dicom_series(tmp_path) == []


def test_enhanced_multiframe_frames_sorted_by_position(tmp_path) -> None:
    from pydicom.uid import EnhancedCTImageStorage

    n = 3
    frames = np.stack([pixels(k) for k in range(n)])  # frame f holds pixels(f)
    z = [5.0, 0.0, 2.5]  # frame 1 is the lowest, then 2, then 0
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = EnhancedCTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = EnhancedCTImageStorage
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.SeriesInstanceUID = generate_uid()
    ds.NumberOfFrames = n
    ds.Rows, ds.Columns = ROWS, COLS
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 0
    shared = Dataset()
    po, pm, pv = Dataset(), Dataset(), Dataset()
    po.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    pm.PixelSpacing = [0.7, 0.5]
    pv.RescaleSlope, pv.RescaleIntercept, pv.RescaleType = 1, -1024, "HU"
    shared.PlaneOrientationSequence = [po]
    shared.PixelMeasuresSequence = [pm]
    shared.PixelValueTransformationSequence = [pv]
    ds.SharedFunctionalGroupsSequence = [shared]
    per = []
    for f in range(n):
        item, pp = Dataset(), Dataset()
        pp.ImagePositionPatient = [1.0, 2.0, z[f]]
        item.PlanePositionSequence = [pp]
        per.append(item)
    ds.PerFrameFunctionalGroupsSequence = per
    ds.PixelData = frames.tobytes()
    ds.save_as(tmp_path / "mf.dcm", enforce_file_format=True)
    vol = load_volume(tmp_path / "mf.dcm")
    assert vol.shape == (COLS, ROWS, 3) and (vol.modality, vol.units) == ("CT", "HU")
    np.testing.assert_allclose(vol.spacing, (0.5, 0.7, 2.5))
    np.testing.assert_allclose(vol.origin, (1.0, 2.0, 0.0))
    for k, f in enumerate([1, 2, 0]):
        np.testing.assert_array_equal(vol.data[:, :, k], pixels(f).astype(int).T - 1024)
    ds.PixelData = frames.tobytes()[:-100]
    ds.save_as(tmp_path / "short.dcm", enforce_file_format=True)
    with pytest.raises(CorruptFileError, match="short.dcm"):
        load_volume(tmp_path / "short.dcm")


def test_absurd_number_of_frames_is_refused_quickly(tmp_path) -> None:
    """Found by the fuzz: NumberOfFrames damaged to 10^8 made per-frame loops take all memory."""
    import time

    import pydicom

    write_slice(tmp_path / "x.dcm", pixels(0), ORIGIN, series=generate_uid())
    ds = pydicom.dcmread(tmp_path / "x.dcm")
    ds.NumberOfFrames = 100_000_000
    ds.save_as(tmp_path / "x.dcm")
    t0 = time.perf_counter()
    with pytest.raises(CorruptFileError, match="100000000 frame"):
        load_volume(tmp_path / "x.dcm")
    assert time.perf_counter() - t0 < 5


def damage_magic(path) -> None:
    blob = bytearray(path.read_bytes())
    blob[128:132] = b"XXXX"
    path.write_bytes(bytes(blob))


def damage_rows_length(path, length: bytes = b"\x03\x00") -> None:
    """Give the Rows element (0028,0010) US another length (odd: 3 bytes), as a flipped bit would."""
    blob = path.read_bytes()
    tag = b"\x28\x00\x10\x00US\x02\x00"
    assert blob.count(tag) == 1
    path.write_bytes(blob.replace(tag, b"\x28\x00\x10\x00US" + length))


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (damage_magic, "it has no 'DICM' marker at byte 128"),
        (damage_rows_length, "its element (0028,0010) Rows has an invalid length (3 bytes, VR US)"),
        (lambda p: damage_rows_length(p, b"\xff\xff"), "its Rows value [6, 40, 17, "),  # swallows the rest
    ],
)
@pytest.mark.parametrize("suffix", ["", ".dcm"])
def test_a_damaged_slice_is_named(tmp_path, damage, reason, suffix) -> None:
    """Review: the damaged file was dropped silently and the error blamed "irregular" slice spacing."""
    folder = tmp_path / "s"
    write_series(folder, n=5)
    if suffix:
        for f in sorted(folder.iterdir()):
            f.rename(f.with_suffix(suffix))
    damage(folder / f"IM0002{suffix}")
    with pytest.raises(InconsistentSeriesError) as ei:
        load_volume(folder)
    msg = str(ei.value)
    assert msg.startswith(f"s: IM0002{suffix} could not be read ({reason}")
    assert "without it the slice spacing is irregular (gaps from 2.5 to 5 mm between 4 slices)" in msg
    assert "replace it with an intact copy" in msg and "\n" not in msg
    assert ei.value.path == folder / f"IM0002{suffix}"
    with pytest.raises(InconsistentSeriesError, match=f"IM0002{suffix} could not be read"):
        load_volume(folder / f"IM0001{suffix}")  # one slice opens its series


def test_a_damaged_end_slice_is_left_out_with_a_warning(tmp_path) -> None:
    folder = tmp_path / "s"
    write_series(folder, n=5)
    damage_rows_length(folder / "IM0004")  # the last slice: the other four are regular
    with pytest.warns(VolumeLoadWarning, match="s: IM0004 could not be read .* left out; the volume holds the other 4"):
        vol = load_volume(folder)
    assert vol.shape == (COLS, ROWS, 4)


def test_a_folder_of_damaged_files_names_them(tmp_path) -> None:
    folder = tmp_path / "s"
    write_series(folder, n=3)
    for f in folder.iterdir():
        damage_rows_length(f)
    with pytest.raises(CorruptFileError, match=r"s: holds no readable DICOM image: 3 files could not be read \(IM0000"):
        load_volume(folder)


def test_a_stray_file_of_another_size_is_not_blamed(tmp_path) -> None:
    folder = tmp_path / "g"
    pos = [ORIGIN + NORMAL * z for z in (0, 2, 4, 8)]  # a missing slice
    write_series(folder, n=4, positions=pos)
    (folder / "notes.txt").write_text("scanned on Monday")
    with pytest.raises(InconsistentSeriesError, match="g: its slice spacing is irregular"):
        load_volume(folder)


def test_zero_orientation_is_a_warning(tmp_path, capfd) -> None:
    """Review: ImageOrientationPatient of all zeros gave a numpy RuntimeWarning (and a misleading error)."""
    positions = [np.array([0.0, 0.0, 2.5 * k]) for k in range(3)]
    write_series(tmp_path / "s", n=3, iop=np.zeros(6), positions=positions)
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(tmp_path / "s")
    texts = [str(w.message) for w in rec]
    assert texts == [
        "s: its ImageOrientationPatient (0\\0\\0\\0\\0\\0) is invalid (a direction of length 0); an axial "
        "orientation (rows along L, columns along P) was assumed, so the volume may be shown rotated: fix the "
        "header's ImageOrientationPatient"
    ]
    np.testing.assert_allclose(vol.direction, np.eye(3))
    np.testing.assert_allclose(vol.spacing, (PS[1], PS[0], 2.5), rtol=1e-6)
    assert capfd.readouterr().err == ""


def test_fvr_render_opens_the_chosen_series(tmp_path, capsys) -> None:
    """The multiple-series message names `--series UID`; the command line must honour it."""
    import json

    from fvr_core.cli import main

    write_series(tmp_path / "study" / "a", n=3, description="Body 3mm", number=2)
    b = write_series(tmp_path / "study" / "b", n=4, description="Lung 1mm", number=3)
    out = tmp_path / "x.npy"
    assert main([str(tmp_path / "study"), "-o", str(out), "--size", "32", "--terms", "2"]) == 2
    err = capsys.readouterr().err
    assert "holds 2 DICOM series" in err and "--series" in err and err.count("\n") == 1
    assert main([str(tmp_path / "study"), "-o", str(out), "--size", "32", "--terms", "2", "--series", b]) == 0
    assert json.loads((tmp_path / "x.npy.json").read_text())["volume"]["shape"] == [COLS, ROWS, 4]


def test_a_series_chosen_from_a_folder_is_named_by_its_description():
    """The title and recent files showed only the folder's name, not which of its series was open."""
    from tests.fvr_testdata import data_file

    folder = data_file("dicom_small/dicomdirtests")
    uid = next(s.uid for s in list_dicom_series(folder) if s.description.startswith("SmartScore"))
    assert load_volume(folder, series_uid=uid).name == "dicomdirtests · SmartScore - Gated 0.5 sec"


@pytest.mark.timeout(20)
def test_a_fifo_in_a_series_folder_is_skipped_and_named(tmp_path) -> None:
    import os

    write_series(tmp_path / "s", n=4)
    os.mkfifo(tmp_path / "s" / "IM9999")  # the folder scan used to open it and block for ever
    (tmp_path / "s" / "sub").mkdir()
    os.mkfifo(tmp_path / "s" / "sub" / "pipe.dcm")
    with pytest.warns(VolumeLoadWarning, match=r"2 entries were skipped.*IM9999 \(a named pipe \(FIFO\)\)"):
        vol = load_volume(tmp_path / "s")
    assert vol.shape == (COLS, ROWS, 4)
    with pytest.warns(VolumeLoadWarning, match=r"IM9999 \(a named pipe \(FIFO\)\)"):
        vol = load_volume(tmp_path / "s" / "IM0000")  # one slice opens its series: the same scan of its folder
    assert vol.shape == (COLS, ROWS, 4)
    series = list_dicom_series(tmp_path / "s")
    assert [s.n_slices for s in series] == [4]


def write_big_series(folder, slope, intercept, n=3):
    """A series whose every slice (the first too) holds stored values 1000.. (so a rescale by 1E16 leaves int64)."""
    folder.mkdir(parents=True, exist_ok=True)
    series = generate_uid()
    for k in range(n):
        write_slice(
            folder / f"IM{k:04d}",
            pixels(k) + 1000,
            ORIGIN + NORMAL * 2.0 * k,
            series=series,
            instance=k + 1,
            slope=slope,
            intercept=intercept,
        )


@pytest.mark.parametrize("slope,intercept", [("1E16", "0"), ("-1E16", "7"), ("1E17", "1E20"), ("3", "-9E18")])
def test_whole_number_rescale_beyond_int64_is_computed_in_float64(tmp_path, slope, intercept) -> None:
    # 1000 * 1E16 does not fit int64: it used to wrap silently to negative values
    write_big_series(tmp_path / "s", slope, intercept)
    vol = load_volume(tmp_path / "s")
    assert vol.data.dtype == np.float64
    for k in range(3):
        want = (pixels(k).astype(np.float64) + 1000) * float(slope) + float(intercept)
        np.testing.assert_allclose(vol.data[:, :, k], want.T, rtol=1e-12)


def test_whole_number_rescale_that_fits_stays_an_exact_integer(tmp_path) -> None:
    write_big_series(tmp_path / "s", "1000000", "-5")  # up to 3.5e9: int64 arithmetic, stored as float64 exactly
    vol = load_volume(tmp_path / "s")
    want = (pixels(2).astype(np.int64) + 1000) * 1_000_000 - 5
    assert np.array_equal(vol.data[:, :, 2], want.T)


@pytest.mark.parametrize(
    "slope,intercept,shown",
    [
        ("1e35", "0", "RescaleSlope 1e+35"),
        ("1", "1E30", "RescaleIntercept 1e+30"),
        ("1E300", "-1E300", "RescaleSlope 1e+300"),
        ("2.5e37", "0.5", "RescaleSlope 2.5e+37"),
    ],
)
def test_rescale_beyond_what_the_renderer_accepts_is_refused_naming_the_tags(tmp_path, slope, intercept, shown) -> None:
    # these used to end in "OverflowError: Python int too large to convert to C long"
    write_big_series(tmp_path / "s", slope, intercept)
    with pytest.raises(CorruptFileError) as exc:
        load_volume(tmp_path / "s")
    text = str(exc.value)
    assert shown in text and "IM0000" in text and "RescaleSlope (0028,1053)" in text and "\n" not in text


def test_an_intercept_that_swamps_the_values_is_an_empty_volume_not_an_overflow(tmp_path) -> None:
    from fvr_core.io import EmptyVolumeError

    write_big_series(tmp_path / "s", "1", "1E20")  # float64 cannot tell 1e20 + 1000 from 1e20 + 3507
    with pytest.raises(EmptyVolumeError, match=r"same value \(1e\+20\)"):
        load_volume(tmp_path / "s")


GARBAGE_BODIES = {
    "random": bytes(np.random.default_rng(3).integers(0, 256, 600, dtype=np.uint8)),
    "zeros": bytes(600),
    "text": b"not a dicom body " * 30,
}


@pytest.mark.parametrize("body", list(GARBAGE_BODIES), ids=list(GARBAGE_BODIES))
def test_a_valid_preamble_with_a_garbage_body_is_named(tmp_path, body) -> None:
    garbage = b"\0" * 128 + b"DICM" + GARBAGE_BODIES[body]
    # opened directly: named as damaged, not "a DICOM file without an image"
    (tmp_path / "one.dcm").write_bytes(garbage)
    with pytest.raises(CorruptFileError, match=r"^one\.dcm: what follows its 'DICM' marker is not DICOM data"):
        load_volume(tmp_path / "one.dcm")
    # a middle slice of a series: the spacing error names it (it used to be counted as a non-image file)
    write_series(tmp_path / "s", n=5)
    (tmp_path / "s" / "IM0002").write_bytes(garbage)
    with pytest.raises(InconsistentSeriesError, match=r"IM0002 could not be read \(what follows its 'DICM' marker"):
        load_volume(tmp_path / "s")
    # the last slice: left out with a warning that names it (it used to vanish without a word)
    (tmp_path / "s" / "IM0002").unlink()
    write_series(tmp_path / "e", n=4)
    last = max((tmp_path / "e").iterdir(), key=lambda p: load_volume_position(p))
    last.write_bytes(garbage)
    with pytest.warns(VolumeLoadWarning, match=rf"{last.name} could not be read \(what follows its 'DICM' marker"):
        vol = load_volume(tmp_path / "e")
    assert vol.shape[2] == 3
    # a folder of such files: every one named
    (tmp_path / "g").mkdir()
    for n in ("a", "b"):
        (tmp_path / "g" / n).write_bytes(garbage)
    with pytest.raises(CorruptFileError, match=r"2 files could not be read \(a: what follows its 'DICM' marker"):
        load_volume(tmp_path / "g")


def load_volume_position(p) -> float:
    import pydicom

    ds = pydicom.dcmread(p, stop_before_pixels=True)
    return float(np.asarray(ds.ImagePositionPatient, float) @ NORMAL)


def write_multiframe(path, slope, intercept, n=3):
    from pydicom.uid import EnhancedCTImageStorage

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = EnhancedCTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = EnhancedCTImageStorage
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.SeriesInstanceUID = generate_uid()
    ds.NumberOfFrames = n
    ds.Rows, ds.Columns = ROWS, COLS
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 0
    shared, po, pm, pv = Dataset(), Dataset(), Dataset(), Dataset()
    po.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    pm.PixelSpacing = [0.7, 0.5]
    pv.RescaleSlope, pv.RescaleIntercept = slope, intercept
    shared.PlaneOrientationSequence = [po]
    shared.PixelMeasuresSequence = [pm]
    shared.PixelValueTransformationSequence = [pv]
    ds.SharedFunctionalGroupsSequence = [shared]
    per = []
    for f in range(n):
        item, pp = Dataset(), Dataset()
        pp.ImagePositionPatient = [0.0, 0.0, 2.0 * f]
        item.PlanePositionSequence = [pp]
        per.append(item)
    ds.PerFrameFunctionalGroupsSequence = per
    ds.PixelData = np.stack([pixels(k) + 1000 for k in range(n)]).tobytes()
    ds.save_as(path, enforce_file_format=True)


def test_multiframe_rescale_beyond_int64_and_beyond_the_guard(tmp_path) -> None:
    write_multiframe(tmp_path / "big.dcm", "1E16", "0")
    vol = load_volume(tmp_path / "big.dcm")
    assert vol.data.dtype == np.float64
    np.testing.assert_allclose(vol.data[:, :, 0], (pixels(0).T.astype(np.float64) + 1000) * 1e16, rtol=1e-12)
    write_multiframe(tmp_path / "huge.dcm", "1e35", "0")
    with pytest.raises(CorruptFileError, match=r"huge\.dcm has RescaleSlope 1e\+35"):
        load_volume(tmp_path / "huge.dcm")
