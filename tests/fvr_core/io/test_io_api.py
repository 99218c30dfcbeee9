"""The public entry point: argument checks, memory limit, downsample/crop, progress/cancel, display defaults."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

import fvr_core.io as fio
from fvr_core.io import (
    InvalidSelectionError,
    LoadCancelled,
    RawParams,
    UnsupportedFormatError,
    VolumeLoadError,
    VolumeNotFoundError,
    VolumeTooLargeError,
    default_display,
    load_volume,
    looks_like_hu,
)
from fvr_core.volume import Volume

SHAPE = (40, 30, 20)


def ramp() -> np.ndarray:
    i, j, k = np.meshgrid(*[np.arange(n) for n in SHAPE], indexing="ij")
    return (i + 100 * j + 10000 * k).astype(np.int32)


def nrrd_file(tmp_path, encoding="gzip"):
    a = ramp()
    raw = a.astype("<i4").tobytes(order="F")
    body = gzip.compress(raw) if encoding == "gzip" else raw
    hdr = (
        f"NRRD0004\ntype: int\ndimension: 3\nsizes: 40 30 20\nencoding: {encoding}\nendian: little\n"
        "space: left-posterior-superior\nspace directions: (0,0.5,0) (-0.5,0,0) (0,0,2)\nspace origin: (1,2,3)\n\n"
    )
    p = tmp_path / "ramp.nrrd"
    p.write_bytes(hdr.encode() + body)
    return p, a


def test_public_api_names() -> None:
    for name in fio.__all__:
        assert hasattr(fio, name), name
    assert issubclass(VolumeLoadError, ValueError)
    for name in fio.__all__:
        obj = getattr(fio, name)
        if (
            isinstance(obj, type)
            and issubclass(obj, Exception)
            and not issubclass(obj, Warning)
            and obj is not VolumeLoadError
        ):
            assert issubclass(obj, VolumeLoadError), name


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_downsample_and_crop(tmp_path, encoding) -> None:
    p, a = nrrd_file(tmp_path, encoding)
    full = load_volume(p)
    np.testing.assert_array_equal(full.data, a)
    ds = load_volume(p, downsample=2)
    np.testing.assert_array_equal(ds.data, a[::2, ::2, ::2])
    np.testing.assert_allclose(ds.spacing, np.asarray(full.spacing) * 2)
    np.testing.assert_allclose(ds.origin, full.origin)
    np.testing.assert_allclose(ds.world_from_index([3, 4, 5]), full.world_from_index([6, 8, 10]))
    crop = ((5, 25), (3, 30), (2, 9))
    cv = load_volume(p, crop=crop, downsample=(3, 1, 2))
    np.testing.assert_array_equal(cv.data, a[5:25:3, 3:30, 2:9:2])
    np.testing.assert_allclose(cv.world_from_index([1, 1, 1]), full.world_from_index([8, 4, 4]))
    np.testing.assert_array_equal(load_volume(p, crop=(None, (0, 5), None)).data, a[:, :5, :])


def test_crop_and_downsample_on_other_readers(tmp_path) -> None:
    import nibabel as nib

    a = ramp()
    nib.save(nib.Nifti1Image(a, np.eye(4)), tmp_path / "r.nii.gz")
    np.save(tmp_path / "r.npy", a)
    (tmp_path / "r.raw").write_bytes(a.astype("<i4").tobytes(order="F"))
    for p, kw in [
        (tmp_path / "r.nii.gz", {}),
        (tmp_path / "r.npy", {"spacing": (1, 1, 1)}),  # a .npy stores no spacing: without it, a warning
        (tmp_path / "r.raw", {"raw": RawParams(SHAPE, "int32")}),
    ]:
        v = load_volume(p, crop=((1, 40), None, (4, 20)), downsample=3, **kw)
        np.testing.assert_array_equal(v.data, a[1:40:3, ::3, 4:20:3])


def test_bad_selection(tmp_path) -> None:
    p, _ = nrrd_file(tmp_path)
    with pytest.raises(InvalidSelectionError, match="ramp.nrrd: crop"):
        load_volume(p, crop=((0, 50), None, None))
    with pytest.raises(InvalidSelectionError, match="at least 2"):
        load_volume(p, downsample=20)
    with pytest.raises(TypeError):
        load_volume(p, crop=((0, 5.5), None, None))
    with pytest.raises(ValueError):
        load_volume(p, downsample=0)


def test_too_large_for_memory(tmp_path) -> None:
    p, a = nrrd_file(tmp_path)
    with pytest.raises(VolumeTooLargeError) as ei:
        load_volume(p, max_bytes=30_000)
    e = ei.value
    msg = str(e)
    assert msg.startswith("ramp.nrrd: the volume (40x30x20 int32) needs")
    assert "GiB of memory" in msg and "are available" in msg and f"downsample={e.suggested_downsample}" in msg
    assert e.needed_bytes > 30_000 == e.available_bytes
    v = load_volume(p, max_bytes=30_000, downsample=e.suggested_downsample)  # following the advice works
    assert v.data.nbytes <= 30_000
    with pytest.raises(VolumeTooLargeError, match="load a smaller part of it") as ei:
        load_volume(p, max_bytes=10)
    assert str(ei.value).endswith(
        "(crop=((i0, i1), (j0, j1), (k0, k1)) in Python, --crop I0 I1 J0 J1 K0 K1 with fvr render)"
    )


def test_too_large_message_serves_python_and_the_command_line(tmp_path) -> None:
    """Review: the advice named the Python arguments only ("crop a smaller region (crop=((i0, i1), ...))")."""
    p, _ = nrrd_file(tmp_path)
    with pytest.raises(VolumeTooLargeError) as ei:
        load_volume(p, max_bytes=30_000)
    n = ei.value.suggested_downsample
    assert n == 2
    msg = str(ei.value)
    assert "; load every 2nd voxel along each axis (downsample=2 in Python, --downsample 2 with fvr render; " in msg
    assert msg.endswith(
        ") or a part of it (crop=((i0, i1), (j0, j1), (k0, k1)) in Python, --crop I0 I1 J0 J1 K0 K1 with fvr render)"
    )
    assert "\n" not in msg


def test_out_of_memory_while_reading(tmp_path, monkeypatch) -> None:
    import fvr_core.io._nrrd as nrrd_mod

    def no_memory(*args, **kwargs):
        raise MemoryError

    p, _ = nrrd_file(tmp_path)
    monkeypatch.setattr(nrrd_mod, "read_sources", no_memory)
    with pytest.raises(VolumeTooLargeError) as ei:
        load_volume(p)
    assert str(ei.value) == (
        "ramp.nrrd: ran out of memory while reading; load every 2nd voxel along each axis (downsample=2 in Python, "
        "--downsample 2 with fvr render) or a part of it (crop=((i0, i1), (j0, j1), (k0, k1)) in Python, "
        "--crop I0 I1 J0 J1 K0 K1 with fvr render)"
    )


@pytest.mark.parametrize(
    ("n", "text"),
    [(1, "1st"), (2, "2nd"), (3, "3rd"), (4, "4th"), (11, "11th"), (12, "12th"), (13, "13th"), (22, "22nd")],
)
def test_ordinal(n, text) -> None:
    from fvr_core._text import ordinal

    assert ordinal(n) == text


def test_default_memory_limit_is_a_fraction_of_meminfo(monkeypatch, tmp_path) -> None:
    import fvr_core.io._common as common

    p, _ = nrrd_file(tmp_path)
    monkeypatch.setattr(common, "available_memory", lambda: 40_000)
    with pytest.raises(VolumeTooLargeError) as ei:
        load_volume(p)
    assert ei.value.available_bytes == int(40_000 * fio.DEFAULT_MEMORY_FRACTION)
    assert fio.available_memory() is None or fio.available_memory() > 0


def test_progress_and_cancel(tmp_path) -> None:
    p, _ = nrrd_file(tmp_path, "raw")
    calls = []
    load_volume(p, progress=lambda f, m: calls.append((f, m)))
    fr = [f for f, _ in calls]
    assert fr[0] == 0.0 and fr[-1] == 1.0 and all(isinstance(m, str) and m for _, m in calls)
    assert all(b >= a for a, b in zip(fr, fr[1:]))
    n = {"polls": 0}

    def cancel() -> bool:
        n["polls"] += 1
        return n["polls"] > 2

    with pytest.raises(LoadCancelled, match="ramp.nrrd: loading was cancelled"):
        load_volume(p, cancel=cancel)


@pytest.mark.parametrize("fmt", ["nii", "dcm"])
def test_cancel_other_readers(tmp_path, fmt) -> None:
    import nibabel as nib

    if fmt == "nii":
        nib.save(nib.Nifti1Image(ramp(), np.eye(4)), tmp_path / "r.nii")
        target = tmp_path / "r.nii"
    else:
        from test_io_dicom import write_series

        write_series(tmp_path / "s", n=4)
        target = tmp_path / "s"
    with pytest.raises(LoadCancelled):
        load_volume(target, cancel=lambda: True)


def test_argument_types(tmp_path) -> None:
    p, _ = nrrd_file(tmp_path)
    with pytest.raises(TypeError):
        load_volume(42)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        load_volume(p, raw={"shape": (1, 2, 3)})  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        load_volume(p, progress="yes")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        load_volume(p, max_bytes=1.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        default_display(np.zeros((2, 2, 2)))  # type: ignore[arg-type]


def test_missing_and_unsupported(tmp_path) -> None:
    with pytest.raises(VolumeNotFoundError, match="nope.nrrd: the file or folder") as ei:
        load_volume(tmp_path / "nope.nrrd")
    assert isinstance(ei.value, FileNotFoundError)
    with pytest.raises(VolumeNotFoundError, match="no file matches"):
        load_volume(str(tmp_path / "nothing*.raw"))
    (tmp_path / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    with pytest.raises(UnsupportedFormatError, match="pic.png: is not a volume format"):
        load_volume(tmp_path / "pic.png")
    (tmp_path / "fake.nrrd").write_bytes(b"hello")
    with pytest.raises(VolumeLoadError, match="fake.nrrd"):
        load_volume(tmp_path / "fake.nrrd")
    (tmp_path / "empty.nii").write_bytes(b"")
    with pytest.raises(VolumeLoadError, match="empty.nii"):
        load_volume(tmp_path / "empty.nii")


def test_nothing_is_written_next_to_the_data(tmp_path) -> None:
    p, _ = nrrd_file(tmp_path)
    before = sorted(x.name for x in tmp_path.iterdir())
    load_volume(p)
    load_volume(p, downsample=2)
    assert sorted(x.name for x in tmp_path.iterdir()) == before


def test_hu_heuristic_and_display() -> None:
    assert looks_like_hu(np.dtype(np.int16), -1024, 3071)
    assert looks_like_hu(np.dtype(np.float32), -3024, 2000)
    assert not looks_like_hu(np.dtype(np.uint16), 0, 3272)  # unsigned: not HU
    assert not looks_like_hu(np.dtype(np.int16), 0, 2000)
    assert not looks_like_hu(np.dtype(np.int16), -5000, 2000)
    data = np.linspace(-1024, 2000, 27).reshape(3, 3, 3).astype(np.int16)
    ct = Volume(data, units="HU", modality="CT")
    assert default_display(ct) == {"floor": -1024.0, "window": (-1024.0, 2000.0)}
    mr = Volume((data + 2000).astype(np.uint16), modality="MR")
    d = default_display(mr)
    assert d["floor"] == 976.0 and d["window"] == (976.0, 4000.0)


def test_hu_heuristic_on_load(tmp_path) -> None:
    a = (ramp() % 4000 - 1024).astype(np.int16)
    np.save(tmp_path / "scan.npy", a)
    vol = load_volume(tmp_path / "scan.npy", spacing=(1, 1, 1))
    assert (vol.units, vol.modality) == ("HU", "CT")
    assert "heuristic" in vol.meta["units_from"]
    np.save(tmp_path / "pos.npy", (a + 1024).astype(np.int16))
    assert load_volume(tmp_path / "pos.npy", spacing=(1, 1, 1)).units == ""


def test_too_large_when_already_downsampled_names_the_total_step(tmp_path) -> None:
    """Opened with downsample=2 and still too large: the advice names the step to ask for (every 4th), while
    ``suggested_downsample`` stays the multiple of the step asked for (2), as the viewer uses it."""
    p, _ = nrrd_file(tmp_path)
    need2 = load_volume(p, downsample=2).data.nbytes
    with pytest.raises(VolumeTooLargeError) as ei:
        load_volume(p, max_bytes=need2 // 4, downsample=2)
    e = ei.value
    assert e.suggested_downsample is not None
    total = 2 * e.suggested_downsample
    assert f"downsample={total} in Python, --downsample {total} with fvr render" in str(e)
    load_volume(p, max_bytes=need2 // 4, downsample=total)  # following the advice works
