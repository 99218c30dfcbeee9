"""``load_volume(..., spacing=...)``: the caller's voxel size replaces the file's (NRRD, NumPy, raw), checked like
every argument; NumPy files, which store none, warn when it is not given."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fvr_core.io import CorruptFileError, RawParams, VolumeLoadWarning, load_volume

SHAPE = (6, 5, 4)
# an oblique, negative direction (columns: world directions of i, j, k) and voxel sizes 0.7, 0.8, 2.5 mm
DIRECTION = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
FILE_SPACING = (0.7, 0.8, 2.5)
ORIGIN = (10.0, -20.0, 30.0)
NPY_WARNING = (
    "{name}: 1 mm isotropic voxel spacing was assumed because a {ext} file stores none; give the real spacing "
    "(mm along i, j, k) with load_volume(path, spacing=(si, sj, sk)) in Python, --spacing SI SJ SK on the "
    "command line"
)


def values() -> np.ndarray:
    return (np.arange(np.prod(SHAPE)).reshape(SHAPE) * 7 % 23).astype(np.int16)


def nrrd_file(tmp_path, *extra: str, name="v.nrrd"):
    axes = DIRECTION * np.asarray(FILE_SPACING)
    dirs = " ".join("(" + ",".join(f"{v:g}" for v in axes[:, c]) + ")" for c in range(3))
    hdr = [
        "NRRD0004",
        "type: short",
        "dimension: 3",
        "sizes: " + " ".join(map(str, SHAPE)),
        "encoding: raw",
        "endian: little",
        "space: left-posterior-superior",
        f"space directions: {dirs}",
        "space origin: (" + ",".join(f"{v:g}" for v in ORIGIN) + ")",
        *extra,
    ]
    p = tmp_path / name
    p.write_bytes(("\n".join(hdr) + "\n\n").encode() + values().astype("<i2").tobytes(order="F"))
    return p


def load_quietly(*args, **kwargs):
    """Load and return ``(volume, texts of the VolumeLoadWarnings)``."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        vol = load_volume(*args, **kwargs)
    return vol, [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)]


# ---------------------------------------------------------------------------------------------- override
def test_nrrd_spacing_is_replaced_and_its_direction_and_origin_kept(tmp_path) -> None:
    p = nrrd_file(tmp_path)
    plain = load_volume(p)
    np.testing.assert_allclose(plain.spacing, FILE_SPACING)
    vol = load_volume(p, spacing=(0.5, 0.6, 3.0))
    assert vol.spacing == (0.5, 0.6, 3.0)
    np.testing.assert_allclose(vol.direction, DIRECTION, atol=1e-12)
    np.testing.assert_allclose(vol.origin, ORIGIN)
    np.testing.assert_array_equal(vol.data, values())
    assert vol.meta["spacing_from"] == "given by the caller (spacing=...), not the file"
    np.testing.assert_allclose(vol.meta["file_spacing"], FILE_SPACING)
    assert "warnings" not in vol.meta
    # voxel positions follow the given spacing: the last voxel's centre
    far = np.asarray(ORIGIN) + DIRECTION @ (np.asarray([0.5, 0.6, 3.0]) * (np.asarray(SHAPE) - 1))
    np.testing.assert_allclose(vol.world_from_index(np.asarray(SHAPE) - 1), far)


def test_given_spacing_is_the_full_resolution_one(tmp_path) -> None:
    """``downsample`` multiplies the given spacing; a crop moves the origin by given-spacing steps."""
    p = nrrd_file(tmp_path)
    vol = load_volume(p, spacing=(0.5, 0.5, 2), downsample=2)
    assert vol.spacing == (1.0, 1.0, 4.0) and vol.shape == (3, 3, 2)
    np.testing.assert_allclose(vol.origin, ORIGIN)
    vol = load_volume(p, spacing=(0.5, 0.5, 2), crop=((2, 6), (1, 5), (0, 4)))
    np.testing.assert_allclose(vol.origin, np.asarray(ORIGIN) + DIRECTION @ [1.0, 0.5, 0.0])
    assert vol.spacing == (0.5, 0.5, 2.0)


@pytest.mark.parametrize("ext", [".npy", ".npz"])
def test_numpy_file_with_spacing(tmp_path, ext) -> None:
    p = tmp_path / f"v{ext}"
    np.save(p, values()) if ext == ".npy" else np.savez(p, values())
    vol, texts = load_quietly(p, spacing=(0.5, 0.5, 2))
    assert texts == [] and "warnings" not in vol.meta
    assert vol.spacing == (0.5, 0.5, 2.0)
    np.testing.assert_array_equal(vol.direction, np.eye(3))
    assert vol.origin == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(vol.data, values())
    assert vol.meta["file_spacing"] is None  # the file stores none
    assert "given by the caller" in vol.meta["spacing_from"]
    vol, texts = load_quietly(p, spacing=[0.5, 0.5, 2], downsample=2)
    assert texts == [] and vol.spacing == (1.0, 1.0, 4.0) and vol.shape == (3, 3, 2)


@pytest.mark.parametrize("ext", [".npy", ".npz"])
def test_numpy_file_without_spacing_warns(tmp_path, ext) -> None:
    p = tmp_path / f"scan{ext}"
    np.save(p, values()) if ext == ".npy" else np.savez(p, values())
    want = NPY_WARNING.format(name=p.name, ext=ext)
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(p)
    assert [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)] == [want]
    assert vol.meta["warnings"] == [want] and "\n" not in want
    assert vol.spacing == (1.0, 1.0, 1.0)
    assert "spacing_from" not in vol.meta


def test_spacing_replaces_raw_params_spacing(tmp_path) -> None:
    """The documented rule: ``spacing`` wins over ``RawParams.spacing`` (which always has a value)."""
    p = tmp_path / "scan.bin"
    p.write_bytes(values().astype("<i2").tobytes(order="F"))
    raw = RawParams(SHAPE, "int16", "little", (0.5, 0.5, 0.5))
    assert load_volume(p, raw=raw).spacing == (0.5, 0.5, 0.5)
    vol = load_volume(p, raw=raw, spacing=(1, 2, 3))
    assert vol.spacing == (1.0, 2.0, 3.0)
    assert vol.meta["file_spacing"] == (0.5, 0.5, 0.5)
    np.testing.assert_array_equal(vol.data, values())


def test_given_spacing_drops_the_files_spacing_warnings(tmp_path) -> None:
    """'spacings: 1 0 1' warns that 1 mm was assumed; with a given spacing nothing is assumed."""
    p = tmp_path / "sp.nrrd"
    hdr = "NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nencoding: raw\nendian: little\nspacings: 1 0 1\n\n"
    p.write_bytes(hdr.encode() + values().astype("<i2").tobytes(order="F"))
    _, texts = load_quietly(p)
    assert len(texts) == 1 and "1 mm was assumed" in texts[0]
    vol, texts = load_quietly(p, spacing=(1, 2, 1))
    assert texts == [] and "warnings" not in vol.meta and vol.spacing == (1.0, 2.0, 1.0)


# ---------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("spacing", "error", "reason"),
    [
        ((0, 1, 1), ValueError, "0 is not positive"),
        ((1, -0.5, 1), ValueError, "-0.5 is not positive"),
        ((1, 1, math.nan), ValueError, "nan is not a finite number"),
        ((1, math.inf, 1), ValueError, "inf is not a finite number"),
        ((1, 1), ValueError, "it has 2 numbers, not 3"),
        ((1, 1, 1, 1), ValueError, "it has 4 numbers, not 3"),
        ((1e7, 1, 1), ValueError, "1e+07 mm is outside 1e-06..1e+06 mm (1 nm to 1 km)"),
        ((1e-7, 1, 1), ValueError, "1e-07 mm is outside 1e-06..1e+06 mm (1 nm to 1 km)"),
        ("1 1 2", TypeError, "it is not a sequence of three numbers"),
        (("1", "1", "2"), TypeError, "'1' is not a number"),
        ((True, 1, 1), TypeError, "True is not a number"),
        (2.0, TypeError, "it is not a sequence of three numbers"),
    ],
)
def test_invalid_spacing_is_refused_naming_the_argument(tmp_path, spacing, error, reason) -> None:
    p = tmp_path / "v.npy"
    np.save(p, values())
    with pytest.raises(error) as ei:
        load_volume(p, spacing=spacing)
    assert type(ei.value) is error  # a plain argument error, not a VolumeLoadError about the file
    msg = str(ei.value)
    assert msg.startswith(
        "`spacing` must be three voxel sizes in mm along the array's i, j, k axes, like spacing=(0.5, 0.5, 2.0); got "
    )
    assert msg.endswith(reason) and "\n" not in msg


def test_invalid_spacing_is_refused_before_the_file_is_looked_at(tmp_path) -> None:
    with pytest.raises(ValueError, match="`spacing` must be three voxel sizes"):
        load_volume(tmp_path / "missing.nrrd", spacing=(0, 0, 0))


def test_raw_params_spacing_has_the_same_check() -> None:
    with pytest.raises(ValueError, match=r"RawParams.spacing must be three voxel sizes in mm .*: 1e\+09 mm is outside"):
        RawParams(SHAPE, "int16", spacing=(1, 1, 1e9))
    with pytest.raises(ValueError, match="0 is not positive"):
        RawParams(SHAPE, "int16", spacing=(1, 0, 1))
    with pytest.raises(TypeError, match="RawParams.spacing .*it is not a sequence"):
        RawParams(SHAPE, "int16", spacing="111")  # was read as (1, 1, 1)
    assert RawParams(SHAPE, "int16", spacing=np.array([0.5, 1, 2])).spacing == (0.5, 1.0, 2.0)


def test_files_without_any_spacing_warn(tmp_path):
    """A NRRD with neither spacings nor space directions, and a raw file whose name gives the layout but no
    voxel size, were given 1 mm silently."""
    import nrrd

    arr = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    p = tmp_path / "bare.nrrd"
    nrrd.write(str(p), arr)
    with pytest.warns(VolumeLoadWarning, match="neither 'space directions' nor 'spacings': 1 mm"):
        vol = load_volume(p)
    assert vol.spacing == (1.0, 1.0, 1.0)
    assert load_volume(p, spacing=(0.5, 0.5, 2.0)).spacing == (0.5, 0.5, 2.0)  # given: no warning (filterwarnings)
    raw = tmp_path / "thing_4x5x6_int16.raw"
    raw.write_bytes(arr.tobytes(order="F"))
    with pytest.warns(VolumeLoadWarning, match="file name, which gives no voxel size"):
        load_volume(raw)
    named = tmp_path / "thing_4x5x6_int16_0.5x0.5x2mm.raw"
    named.write_bytes(arr.tobytes(order="F"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_volume(named).spacing == (0.5, 0.5, 2.0)


def test_an_empty_file_says_so(tmp_path):
    for name in ("zero.nrrd", "zero.nii.gz", "zero.mha", "zero.npy", "zero.dcm"):
        p = tmp_path / name
        p.write_bytes(b"")
        with pytest.raises(CorruptFileError, match=r"the file is empty \(0 bytes\)"):
            load_volume(p)
