"""Only regular files are opened: named pipes (FIFOs), devices and sockets named directly, by a header or found
in a folder scan are refused or skipped by name, never read (a FIFO would block for ever); an empty path is
refused instead of scanning the current folder.

Every test that would hang on a regression has a timeout, so it fails instead."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from fvr_core.io import NotARegularFileError, RawParams, VolumeLoadWarning, load_volume

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes need a POSIX system")

NHDR = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 5 6\nencoding: raw\ndata file: {}\n"
MHD = "ObjectType = Image\nNDims = 3\nDimSize = 4 5 6\nElementType = MET_UCHAR\nElementDataFile = {}\n"


def fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def ramp(shape=(4, 5, 6)) -> np.ndarray:
    return (np.arange(np.prod(shape)) % 200).astype(np.uint8).reshape(shape, order="F")


def assert_names_fifo(exc: pytest.ExceptionInfo, path: Path) -> None:
    text = str(exc.value)
    assert "named pipe (FIFO)" in text and str(path) in text and "\n" not in text
    assert exc.value.kind == "a named pipe (FIFO)"


@pytest.mark.timeout(20)
def test_detached_nrrd_header_naming_a_fifo_is_refused(tmp_path) -> None:
    data = fifo(tmp_path / "data.raw")
    (tmp_path / "h.nhdr").write_text(NHDR.format("data.raw"))
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(tmp_path / "h.nhdr")
    assert_names_fifo(exc, data)
    assert str(exc.value).startswith("h.nhdr: data file data.raw: ")


@pytest.mark.timeout(20)
def test_multi_file_nrrd_with_a_fifo_among_its_data_files_is_refused(tmp_path) -> None:
    for k in range(5):
        (tmp_path / f"s{k}.raw").write_bytes(bytes(4 * 5))
    data = fifo(tmp_path / "s5.raw")
    (tmp_path / "h.nhdr").write_text(NHDR.format("s%d.raw 0 5 1 2"))
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(tmp_path / "h.nhdr")
    assert_names_fifo(exc, data)


@pytest.mark.timeout(20)
@pytest.mark.parametrize("form", ["plain", "list", "pattern"])
def test_metaimage_data_file_that_is_a_fifo_is_refused(tmp_path, form) -> None:
    if form == "plain":
        data = fifo(tmp_path / "data.raw")
        text = MHD.format("data.raw")
    elif form == "list":
        for k in range(5):
            (tmp_path / f"s{k}.raw").write_bytes(bytes(4 * 5))
        data = fifo(tmp_path / "s5.raw")
        text = MHD.format("LIST 2D") + "".join(f"s{k}.raw\n" for k in range(6))
    else:
        for k in range(5):
            (tmp_path / f"s{k}.raw").write_bytes(bytes(4 * 5))
        data = fifo(tmp_path / "s5.raw")
        text = MHD.format("s%d.raw 0 5 1")
    (tmp_path / "h.mhd").write_text(text)
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(tmp_path / "h.mhd")
    assert_names_fifo(exc, data)


@pytest.mark.timeout(20)
@pytest.mark.parametrize(
    "name", ["v.nrrd", "v.nii", "v.nii.gz", "v.mha", "v.npy", "v.npz", "v.dcm", "v", "v.raw", "v_4x5x6_uint8.raw"]
)
def test_a_fifo_given_directly_is_refused_by_name(tmp_path, name) -> None:
    p = fifo(tmp_path / name)
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(p)
    assert_names_fifo(exc, p)
    assert "empty" not in str(exc.value)  # it used to be called an empty file


@pytest.mark.timeout(20)
def test_a_fifo_given_directly_with_raw_parameters_is_refused(tmp_path) -> None:
    p = fifo(tmp_path / "v.raw")
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(p, raw=RawParams((4, 5, 6), "uint8"))
    assert_names_fifo(exc, p)


@pytest.mark.timeout(20)
def test_a_fifo_in_a_list_of_files_is_refused(tmp_path) -> None:
    a = tmp_path / "a.raw"
    a.write_bytes(ramp().tobytes(order="F"))
    p = fifo(tmp_path / "b.raw")
    with pytest.raises(NotARegularFileError) as exc:
        load_volume([a, p], raw=RawParams((4, 5, 12), "uint8"))
    assert_names_fifo(exc, p)


@pytest.mark.timeout(20)
def test_nifti_pair_whose_image_file_is_a_fifo_is_refused(tmp_path) -> None:
    import nibabel as nib

    nib.save(nib.Nifti1Pair(ramp(), np.eye(4)), str(tmp_path / "v.hdr"))
    (tmp_path / "v.img").unlink()
    img = fifo(tmp_path / "v.img")
    with pytest.raises(NotARegularFileError) as exc:
        load_volume(tmp_path / "v.hdr")
    assert_names_fifo(exc, img)


@pytest.mark.timeout(20)
def test_a_character_device_is_refused() -> None:
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")
    with pytest.raises(NotARegularFileError, match=r"/dev/zero is a character device, not a regular file"):
        load_volume("/dev/zero")


@pytest.mark.timeout(20)
def test_a_socket_is_refused(tmp_path) -> None:
    import socket

    path = tmp_path / "v.nrrd"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.bind(str(path))
        with pytest.raises(NotARegularFileError, match=r"is a socket, not a regular file"):
            load_volume(path)
    finally:
        s.close()


@pytest.mark.timeout(20)
def test_raw_slice_folder_skips_a_fifo_and_names_it(tmp_path) -> None:
    vol = ramp((4, 5, 6))
    for k in range(6):
        (tmp_path / f"s{k:02d}.raw").write_bytes(vol[:, :, k].tobytes(order="F"))
    fifo(tmp_path / "s99.raw")
    with pytest.warns(VolumeLoadWarning, match=r"s99\.raw \(a named pipe \(FIFO\)\)"):
        got = load_volume(tmp_path, raw=RawParams((4, 5, 6), "uint8"))
    np.testing.assert_array_equal(got.data, vol)


@pytest.mark.timeout(20)
def test_a_folder_holding_only_a_fifo_names_it(tmp_path) -> None:
    fifo(tmp_path / "x.dcm")
    with pytest.raises(ValueError, match=r"x\.dcm \(a named pipe \(FIFO\)\)"):
        load_volume(tmp_path)


@pytest.mark.parametrize("path", ["", "   ", "\t"])
def test_an_empty_path_is_refused_not_the_current_folder(tmp_path, monkeypatch, path) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"`path` is (empty|blank)") as exc:
        load_volume(path)
    assert "'.'" in str(exc.value)  # says how to ask for the current folder
    with pytest.raises(ValueError, match=r"`path` list item is (empty|blank)"):
        load_volume([tmp_path / "a.raw", path], raw=RawParams((4, 5, 6), "uint8"))


def test_empty_path_refused_before_any_folder_is_scanned(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    import fvr_core.io._dicom as dicom

    def boom(*a, **k):  # pragma: no cover - reached only by the regression
        raise AssertionError("the current folder was scanned")

    monkeypatch.setattr(dicom, "list_folder", boom)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="empty"):
            load_volume("")


@pytest.mark.timeout(20)
def test_a_glob_names_the_fifos_it_leaves_out(tmp_path) -> None:
    vol = ramp((4, 5, 6))
    for k in range(2):
        (tmp_path / f"s.{k + 1}").write_bytes(vol[:, :, 3 * k : 3 * k + 3].tobytes(order="F"))
    fifo(tmp_path / "s.3")
    with pytest.warns(VolumeLoadWarning, match=r"s\.3 \(a named pipe \(FIFO\)\)"):
        got = load_volume(str(tmp_path / "s.*"), raw=RawParams((4, 5, 6), "uint8"))
    np.testing.assert_array_equal(got.data, vol)
    assert any("s.3 (a named pipe (FIFO))" in w for w in got.meta["warnings"])  # kept with the volume too
    with pytest.raises(NotARegularFileError, match=r"matches no regular file, only p\.1 \(a named pipe \(FIFO\)\)"):
        fifo(tmp_path / "p.1")
        load_volume(str(tmp_path / "p.*"), raw=RawParams((4, 5, 6), "uint8"))


@pytest.mark.parametrize("encoding", ["raw", "gzip", "bzip2", "ascii"])
def test_a_failing_read_is_named_as_a_read_error_not_damage(tmp_path, monkeypatch, encoding) -> None:
    import bz2
    import errno
    import gzip

    import fvr_core.io._stream as stream

    raw = ramp().tobytes(order="F")
    data = {
        "raw": raw,
        "gzip": gzip.compress(raw),
        "bzip2": bz2.compress(raw),
        "ascii": " ".join(map(str, ramp().flatten("F"))).encode(),
    }[encoding]
    (tmp_path / "d.bin").write_bytes(data)
    (tmp_path / "h.nhdr").write_text(NHDR.format("d.bin").replace("encoding: raw", f"encoding: {encoding}"))
    real = stream.open_regular

    class Failing:
        def __init__(self, fh):
            self.fh = fh

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def read(self, *a):
            raise OSError(errno.EIO, "Input/output error")

        readline = readinto = read

    monkeypatch.setattr(stream, "open_regular", lambda *a, **k: Failing(real(*a, **k)))
    with pytest.raises(ValueError, match=r"^h\.nhdr: data file d\.bin: reading .*d\.bin failed \(Input/output error\)"):
        load_volume(tmp_path / "h.nhdr")


@pytest.mark.timeout(60)
def test_dicomdir_records_naming_fifos_are_skipped_and_named(tmp_path) -> None:
    import shutil

    from fvr_io_testdata import data

    src = data("dicom_small/dicomdirtests")
    shutil.copytree(src, tmp_path / "d")
    images = [p for p in (tmp_path / "d").rglob("*") if p.is_file() and p.parent != tmp_path / "d"]
    assert images
    for p in images:  # every image file (those the DICOMDIR lists among them) becomes a FIFO
        p.unlink()
        os.mkfifo(p)
    with pytest.raises(ValueError, match=r"lists no image files; \d+ entries were skipped .*\(a named pipe \(FIFO\)\)"):
        load_volume(tmp_path / "d" / "DICOMDIR")


def test_list_dicom_series_refuses_an_empty_folder_name(tmp_path, monkeypatch) -> None:
    from fvr_core.io import list_dicom_series

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"`folder` is empty"):
        list_dicom_series("")
