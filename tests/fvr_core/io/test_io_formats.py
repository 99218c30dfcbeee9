"""NIfTI (nibabel), MetaImage (SimpleITK) and NumPy files written into tmp_path."""

from __future__ import annotations

import gzip

import nibabel as nib
import numpy as np
import pytest
import SimpleITK as sitk

from fvr_core.io import (
    CorruptFileError,
    EmptyVolumeError,
    NotAVolumeError,
    SizeMismatchError,
    UnsupportedDataTypeError,
    UnsupportedFormatError,
    VolumeLoadWarning,
    VolumeNotFoundError,
    load_volume,
)
from fvr_core.volume import orientation_known


def arr(shape=(6, 5, 4), dtype=np.int16) -> np.ndarray:
    return (np.arange(np.prod(shape)).reshape(shape) % 97).astype(dtype)


OBLIQUE = np.array(
    [[0.9, -0.3, 0.2, 10.0], [0.35, 0.8, -0.1, -20.0], [0.0, 0.4, 2.5, 5.0], [0, 0, 0, 1]]
)  # RAS, non-orthogonal columns


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz"])
def test_nifti_round_trip_oblique(tmp_path, suffix) -> None:
    a = arr()
    p = tmp_path / f"v{suffix}"
    nib.save(nib.Nifti1Image(a, OBLIQUE), p)
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, a)
    assert vol.data.dtype == np.int16
    lps = np.diag([-1.0, -1.0, 1.0, 1.0]) @ OBLIQUE
    np.testing.assert_allclose(vol.affine, lps, atol=1e-6)
    ijk = np.array([[0, 0, 0], [5, 4, 3], [5, 0, 3]])
    np.testing.assert_allclose(vol.world_from_index(ijk), (ijk @ lps[:3, :3].T) + lps[:3, 3], atol=1e-6)
    assert sorted(x.name for x in tmp_path.iterdir()) == [p.name]  # nothing written next to the data


def test_nifti_scaling(tmp_path) -> None:
    a = arr(dtype=np.uint16)
    img = nib.Nifti1Image(a, np.eye(4))
    img.header.set_slope_inter(1, -1024)
    nib.save(img, tmp_path / "hu.nii")
    vol = load_volume(tmp_path / "hu.nii")
    assert vol.data.dtype == np.int16  # integer rescale kept integer, narrowed to int16
    np.testing.assert_array_equal(vol.data, a.astype(int) - 1024)
    img.header.set_slope_inter(0.5, 3)
    nib.save(img, tmp_path / "f.nii")
    vol = load_volume(tmp_path / "f.nii")
    assert vol.data.dtype == np.float32
    np.testing.assert_allclose(vol.data, a * 0.5 + 3)


def test_nifti_dimensions(tmp_path) -> None:
    a = arr()
    nib.save(nib.Nifti1Image(a[..., None], np.eye(4)), tmp_path / "t1.nii")
    assert load_volume(tmp_path / "t1.nii").shape == a.shape  # trivial 4th axis squeezed
    nib.save(nib.Nifti1Image(np.stack([a, a + 1, a + 2], axis=-1), np.eye(4)), tmp_path / "t3.nii")
    with pytest.raises(NotAVolumeError, match="t3.nii: is a 4-D NIfTI image of 6x5x4x3 voxels"):
        load_volume(tmp_path / "t3.nii")
    nib.save(nib.Nifti1Image(a[:, :, 0], np.eye(4)), tmp_path / "2d.nii")
    with pytest.raises(NotAVolumeError, match="2-D"):
        load_volume(tmp_path / "2d.nii")
    nib.save(nib.Nifti1Image(a[:, :, :1], np.eye(4)), tmp_path / "one.nii")
    with pytest.raises(NotAVolumeError, match="single 2-D slice"):
        load_volume(tmp_path / "one.nii")


def test_nifti_units_and_hints(tmp_path) -> None:
    a = arr()
    img = nib.Nifti1Image(a, np.diag([0.001, 0.001, 0.002, 1]))
    img.header.set_xyzt_units("meter")
    img.header["descrip"] = b"MR T1 brain"
    nib.save(img, tmp_path / "m.nii")
    vol = load_volume(tmp_path / "m.nii")
    np.testing.assert_allclose(vol.spacing, (1, 1, 2))
    assert vol.modality == "MR"


def test_nifti_nan_and_constant(tmp_path) -> None:
    a = arr(dtype=np.float32)
    a[1, 1, 1] = np.nan
    nib.save(nib.Nifti1Image(a, np.eye(4)), tmp_path / "nan.nii.gz")
    with pytest.warns(VolumeLoadWarning, match="1 of 120 values were not finite"):
        vol = load_volume(tmp_path / "nan.nii.gz")
    assert vol.data[1, 1, 1] == np.nanmin(a)
    nib.save(nib.Nifti1Image(np.full((4, 4, 4), np.nan, np.float32), np.eye(4)), tmp_path / "allnan.nii")
    with pytest.raises(EmptyVolumeError, match="none of its 64 values is a finite number"):
        load_volume(tmp_path / "allnan.nii")
    nib.save(nib.Nifti1Image(np.full((4, 4, 4), 7, np.int16), np.eye(4)), tmp_path / "c.nii")
    with pytest.raises(EmptyVolumeError, match="c.nii: all 64 voxels have the same value \\(7\\); nothing to render"):
        load_volume(tmp_path / "c.nii")


def test_nifti_truncated_and_garbage(tmp_path) -> None:
    a = np.random.default_rng(0).integers(-1000, 2000, size=(30, 30, 30)).astype(np.int16)
    p = tmp_path / "t.nii.gz"
    nib.save(nib.Nifti1Image(a, np.eye(4)), p)
    blob = p.read_bytes()
    p.write_bytes(blob[: len(blob) * 2 // 3])
    with pytest.raises(CorruptFileError, match="truncated"):
        load_volume(p)
    q = tmp_path / "u.nii"
    nib.save(nib.Nifti1Image(a, np.eye(4)), q)
    q.write_bytes(q.read_bytes()[:-1000])
    with pytest.raises(CorruptFileError):
        load_volume(q)
    g = tmp_path / "g.nii.gz"
    g.write_bytes(gzip.compress(b"not a nifti header at all" * 20))
    with pytest.raises((UnsupportedFormatError, CorruptFileError), match="g.nii.gz"):
        load_volume(g)


def test_nifti_rgb_is_refused(tmp_path) -> None:
    rgb = np.zeros((4, 4, 4), dtype=[("R", "u1"), ("G", "u1"), ("B", "u1")])
    nib.save(nib.Nifti1Image(rgb, np.eye(4)), tmp_path / "rgb.nii")
    with pytest.raises(UnsupportedDataTypeError, match="colour or vector") as ei:
        load_volume(tmp_path / "rgb.nii")
    assert isinstance(ei.value, TypeError) and isinstance(ei.value, ValueError)


# ---------------------------------------------------------------------------------------- MetaImage
def test_metaimage_round_trip_with_geometry(tmp_path) -> None:
    a = arr()
    img = sitk.GetImageFromArray(a.transpose(2, 1, 0))  # SimpleITK arrays are (k, j, i)
    img.SetSpacing((0.5, 0.6, 1.5))
    img.SetOrigin((1.0, -2.0, 3.0))
    d = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    img.SetDirection(tuple(d.flatten()))
    for name in ("v.mha", "v.mhd"):
        sitk.WriteImage(img, str(tmp_path / name))
        vol = load_volume(tmp_path / name)
        np.testing.assert_array_equal(vol.data, a)
        np.testing.assert_allclose(vol.spacing, (0.5, 0.6, 1.5))
        np.testing.assert_allclose(vol.direction, d)
        np.testing.assert_allclose(
            vol.world_from_index([1, 2, 3]), img.TransformContinuousIndexToPhysicalPoint((1, 2, 3))
        )


def test_metaimage_errors(tmp_path) -> None:
    img = sitk.GetImageFromArray(arr().transpose(2, 1, 0))
    sitk.WriteImage(img, str(tmp_path / "v.mhd"))
    (tmp_path / "v.raw").unlink()
    with pytest.raises(VolumeNotFoundError, match="v.mhd: its data file v.raw does not exist"):
        load_volume(tmp_path / "v.mhd")
    sitk.WriteImage(sitk.GetImageFromArray(arr()[:, :, 0]), str(tmp_path / "flat.mha"))
    with pytest.raises(NotAVolumeError, match="2-D"):
        load_volume(tmp_path / "flat.mha")
    vec = sitk.GetImageFromArray(np.zeros((4, 4, 4, 3), np.float32), isVector=True)
    sitk.WriteImage(vec, str(tmp_path / "vec.mha"))
    with pytest.raises(UnsupportedDataTypeError, match="3 values per voxel"):
        load_volume(tmp_path / "vec.mha")
    sitk.WriteImage(img, str(tmp_path / "t.mha"))
    blob = (tmp_path / "t.mha").read_bytes()
    (tmp_path / "t.mha").write_bytes(blob[:-50])
    with pytest.raises(SizeMismatchError, match="t.mha: its voxel data holds 190 of the 240 bytes"):
        load_volume(tmp_path / "t.mha")


# -------------------------------------------------------------------------------------------- NumPy
@pytest.mark.filterwarnings("ignore:.*voxel spacing was assumed:fvr_core.io.VolumeLoadWarning")  # test_io_spacing
def test_numpy_files(tmp_path) -> None:
    a = arr()
    np.save(tmp_path / "v.npy", a)
    np.testing.assert_array_equal(load_volume(tmp_path / "v.npy").data, a)
    np.savez_compressed(tmp_path / "z.npz", a)
    vol = load_volume(tmp_path / "z.npz")
    np.testing.assert_array_equal(vol.data, a)
    assert vol.meta["npz_key"] == "arr_0" and vol.spacing == (1.0, 1.0, 1.0)
    # issue 17: an array stores no patient directions: no letters, as for headerless raw data
    assert not orientation_known(vol) and not orientation_known(load_volume(tmp_path / "v.npy"))
    np.savez(tmp_path / "named.npz", volume=a)
    np.testing.assert_array_equal(load_volume(tmp_path / "named.npz").data, a)
    np.savez(tmp_path / "two.npz", ct=a, mask=a > 3)
    with pytest.raises(UnsupportedFormatError, match=r"two.npz: the .npz archive holds 2 arrays \('ct', 'mask'\)"):
        load_volume(tmp_path / "two.npz")
    np.save(tmp_path / "b.npy", a > 40)
    assert load_volume(tmp_path / "b.npy").data.dtype == np.uint8
    np.save(tmp_path / "c.npy", a.astype(np.complex64))
    with pytest.raises(UnsupportedDataTypeError, match="complex"):
        load_volume(tmp_path / "c.npy")
    np.save(tmp_path / "o.npy", np.array([{"a": 1}] * 8, dtype=object).reshape(2, 2, 2), allow_pickle=True)
    with pytest.raises(UnsupportedDataTypeError, match="Python objects"):
        load_volume(tmp_path / "o.npy")
    np.save(tmp_path / "flat.npy", a[0])
    with pytest.raises(NotAVolumeError, match="2-D"):
        load_volume(tmp_path / "flat.npy")
    np.save(tmp_path / "h.npy", a.astype(np.float16))
    assert load_volume(tmp_path / "h.npy").data.dtype == np.float32
    blob = (tmp_path / "v.npy").read_bytes()
    (tmp_path / "v.npy").write_bytes(blob[:-30])
    with pytest.raises(CorruptFileError, match="v.npy"):
        load_volume(tmp_path / "v.npy")
    (tmp_path / "z.npz").write_bytes((tmp_path / "z.npz").read_bytes()[:-40])
    with pytest.raises(CorruptFileError, match="z.npz"):
        load_volume(tmp_path / "z.npz")


def test_metaimage_damaged_header_is_refused_before_simpleitk(tmp_path) -> None:
    """Found by the fuzz: MetaIO corrupts its heap and aborts the process on NDims > 10."""
    img = sitk.GetImageFromArray(arr().transpose(2, 1, 0))
    sitk.WriteImage(img, str(tmp_path / "v.mha"))
    blob = (tmp_path / "v.mha").read_bytes()
    (tmp_path / "d.mha").write_bytes(blob.replace(b"NDims = 3", b"NDims =83"))
    with pytest.raises(NotAVolumeError, match="83 dimensions"):
        load_volume(tmp_path / "d.mha")
    (tmp_path / "e.mha").write_bytes(blob.replace(b"DimSize = 6 5 4", b"DimSize = 6 5"))
    with pytest.raises(CorruptFileError, match="DimSize"):
        load_volume(tmp_path / "e.mha")
    (tmp_path / "f.mha").write_bytes(blob.replace(b"MET_SHORT", b"MET_SHOR"))
    with pytest.raises(CorruptFileError, match="ElementType"):
        load_volume(tmp_path / "f.mha")


def test_nifti_huge_integer_slope_becomes_float(tmp_path) -> None:
    """Found by the fuzz: an integral slope too large for int32 must not overflow a cast."""
    img = nib.Nifti1Image(arr(), np.eye(4))
    img.header.set_slope_inter(1e6, 0)
    nib.save(img, tmp_path / "s.nii")
    vol = load_volume(tmp_path / "s.nii")
    assert vol.data.dtype == np.float32
    np.testing.assert_allclose(vol.data, arr() * 1e6)


# ------------------------------------------------------------------- third-party messages, damaged headers
def write_mhd(tmp_path, name="v.mhd", *extra: str) -> tuple:
    """A 6x5x4 MET_SHORT .mhd with a .raw data file; ``extra`` header lines go before ElementDataFile."""
    a = arr()
    raw = tmp_path / (name[:-4] + ".raw")
    raw.write_bytes(a.astype("<i2").tobytes(order="F"))
    lines = ["ObjectType = Image", "NDims = 3", "DimSize = 6 5 4", "ElementSpacing = 4 4 4", "ElementType = MET_SHORT"]
    lines += ["ElementByteOrderMSB = False", *extra, f"ElementDataFile = {raw.name}"]
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p, raw, a


def test_metaimage_helper_file_loads(tmp_path) -> None:
    p, _, a = write_mhd(tmp_path)
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, a)
    assert vol.spacing == (4.0, 4.0, 4.0) and "warnings" not in vol.meta


def test_metaimage_zero_spacing_prints_plain_numbers(tmp_path) -> None:
    """Review: "its ElementSpacing (np.float64(4.0), np.float64(0.0), np.float64(4.0)) must be positive"."""
    p, _, _ = write_mhd(tmp_path, "v.mhd")
    p.write_text(p.read_text().replace("ElementSpacing = 4 4 4", "ElementSpacing = 4 0 4"))
    with pytest.raises(CorruptFileError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg.startswith("v.mhd: its ElementSpacing = 4 0 4 holds a spacing that is not a positive number (axis j)")
    assert "fix the header" in msg and "np.float64" not in msg


def test_metaimage_truncated_data_file(tmp_path, capfd) -> None:
    """Review: MetaIO printed "M_ReadElementsData: data not read completely" and the error ended "; Success"."""
    p, raw, _ = write_mhd(tmp_path)
    raw.write_bytes(raw.read_bytes()[:100])
    with pytest.raises(SizeMismatchError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg == (
        "v.mhd: its data file v.raw holds 100 of the 240 bytes the header describes (6x5x4 MET_SHORT); the data are "
        "truncated or the header (DimSize, ElementType, HeaderSize) is wrong"
    )
    assert (ei.value.expected, ei.value.actual) == (240, 100)
    assert capfd.readouterr().err == ""


def test_metaimage_header_size_beyond_the_data(tmp_path, capfd) -> None:
    p, _, _ = write_mhd(tmp_path, "v.mhd", "HeaderSize = 100000000")
    with pytest.raises(SizeMismatchError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg.startswith("v.mhd: its data file v.raw holds 0 of the 240 bytes")
    assert "after skipping HeaderSize = 100000000 bytes" in msg and "Success" not in msg
    assert capfd.readouterr().err == ""


def test_metaimage_compressed_flag_on_raw_data(tmp_path, capfd) -> None:
    """Review: ITK printed "Uncompress failed", then "all voxels have the same value"."""
    p, _, _ = write_mhd(tmp_path, "v.mhd", "CompressedData = True")
    with pytest.raises(CorruptFileError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg.startswith("v.mhd: its compressed voxel data could not be decompressed (the header says CompressedData")
    assert "fix the header" in msg and "same value" not in msg
    assert capfd.readouterr().err == ""


def test_metaimage_compressed_data_still_load(tmp_path, capfd) -> None:
    img = sitk.GetImageFromArray(arr().transpose(2, 1, 0))
    sitk.WriteImage(img, str(tmp_path / "z.mha"), useCompression=True)
    assert b"CompressedData = True" in (tmp_path / "z.mha").read_bytes()
    np.testing.assert_array_equal(load_volume(tmp_path / "z.mha").data, arr())
    assert capfd.readouterr().err == ""


def test_stderr_works_again_after_a_captured_read(tmp_path, capfd) -> None:
    import os

    p, raw, _ = write_mhd(tmp_path)
    raw.write_bytes(b"")
    with pytest.raises(SizeMismatchError):
        load_volume(p)
    os.write(2, b"still here\n")
    assert capfd.readouterr().err == "still here\n"


def test_concurrent_captured_reads_restore_stderr(tmp_path, capfd) -> None:
    """Two threads capturing fd 2 must not leave it pointing at one's temporary file: here thread B starts its
    capture while A is inside and ends after A (unserialised, B would restore fd 2 to A's file)."""
    import os
    import threading
    import time

    from fvr_core.io._quiet import native_stderr

    a_in, a_out = threading.Event(), threading.Event()
    seen: dict[str, str] = {}

    def a() -> None:
        with native_stderr() as cap:
            os.write(2, b"one\n")
            a_in.set()
            time.sleep(0.2)  # B tries to start its capture meanwhile
        a_out.set()
        seen["a"] = cap.text

    def b() -> None:
        a_in.wait(5)
        with native_stderr() as cap:
            os.write(2, b"two\n")
            a_out.wait(5)  # end after A
        seen["b"] = cap.text

    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen == {"a": "one\n", "b": "two\n"}  # each block caught its own text only
    os.write(2, b"still here\n")
    assert capfd.readouterr().err == "still here\n"


def _patched_nifti(tmp_path, offset: int, value: bytes, name="v.nii"):
    p = tmp_path / name
    nib.save(nib.Nifti1Image(arr(), np.eye(4)), p)
    blob = bytearray(p.read_bytes())
    blob[offset : offset + len(value)] = value
    p.write_bytes(bytes(blob))
    return p


def nibabel_records(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name.startswith("nibabel")]


def test_nifti_header_repair_is_a_warning_not_a_log_line(tmp_path, capfd, caplog) -> None:
    """Review: nibabel's logger printed "sizeof_hdr should be 348" on the terminal."""
    p = _patched_nifti(tmp_path, 0, (349).to_bytes(4, "little"))  # sizeof_hdr
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, arr())
    texts = [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)]
    want = "v.nii: its NIfTI header is damaged and was repaired while reading (sizeof_hdr"
    assert any(t.startswith(want) for t in texts)
    assert vol.meta["warnings"] == texts
    assert capfd.readouterr().err == "" and nibabel_records(caplog) == []


def test_nifti_unknown_data_code_is_not_logged(tmp_path, capfd, caplog) -> None:
    p = _patched_nifti(tmp_path, 70, (1234).to_bytes(2, "little"))  # datatype
    with pytest.raises(CorruptFileError, match="v.nii: its NIfTI header cannot be read .*data code 1234 not recogn"):
        load_volume(p)
    assert capfd.readouterr().err == "" and nibabel_records(caplog) == []


def test_nifti_scaling_that_overflows(tmp_path) -> None:
    """Review: scl_slope = 1e38 gave "all 120 voxels have the same value (0)"."""
    img = nib.Nifti1Image(arr(), np.eye(4))
    img.header.set_slope_inter(1e38, 0)
    nib.save(img, tmp_path / "s.nii")
    with pytest.raises(CorruptFileError) as ei:
        load_volume(tmp_path / "s.nii")
    msg = str(ei.value)
    assert msg.startswith("s.nii: its scaling (scl_slope = 1e+38, scl_inter = 0) maps the stored values beyond")
    assert "the header's scaling is wrong" in msg and "same value" not in msg


def test_nifti_float_data_with_nan_and_a_scaling_keep_the_nan_rule(tmp_path) -> None:
    a = arr(dtype=np.float32)
    a[0, 0, 0] = np.nan
    img = nib.Nifti1Image(a, np.eye(4))
    img.header.set_slope_inter(2.0, 1.0)
    nib.save(img, tmp_path / "f.nii")
    with pytest.warns(VolumeLoadWarning, match="1 NaN"):
        vol = load_volume(tmp_path / "f.nii")
    np.testing.assert_allclose(vol.data[1:], a[1:] * 2 + 1)
