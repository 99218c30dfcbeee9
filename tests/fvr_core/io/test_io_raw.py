"""Headerless raw volumes written into tmp_path: round trips, slices, name guessing, size errors."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core.io import (
    RAW_DTYPES,
    RawParams,
    RawParamsRequiredError,
    SizeMismatchError,
    VolumeLoadWarning,
    VolumeNotFoundError,
    check_raw_params,
    guess_raw_params,
    guess_slice_params,
    load_volume,
)

# these files store no voxel size on purpose: the 1 mm warning is tested in test_io_spacing.py
pytestmark = pytest.mark.filterwarnings("ignore:.*1 mm isotropic:fvr_core.io.VolumeLoadWarning")

DTYPES = list(RAW_DTYPES)  # every type the loader offers (int8 was offered by fvr render but refused)


def test_the_raw_types_include_signed_bytes() -> None:
    assert set(RAW_DTYPES) == {"uint8", "int8", "int16", "uint16", "int32", "uint32", "float32", "float64"}


def volume(shape=(5, 4, 3), dtype="int16", seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 100, size=shape).astype(dtype)
    a.flat[0] = 0
    a.flat[-1] = 99
    return a


def write_raw(path, arr: np.ndarray, endian="little", header=b"") -> None:
    """i fastest in the file: Fortran order of the (i, j, k) array."""
    dt = arr.dtype.newbyteorder("<" if endian == "little" else ">")
    path.write_bytes(header + arr.astype(dt).tobytes(order="F"))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("endian", ["little", "big"])
def test_round_trip_every_dtype_and_endianness(tmp_path, dtype, endian) -> None:
    arr = volume(dtype=dtype)
    p = tmp_path / "vol.raw"
    write_raw(p, arr, endian, header=b"HDR!" * 4)
    params = RawParams(arr.shape, dtype, endian, (0.5, 0.6, 2.0), offset=16)
    vol = load_volume(p, raw=params)
    assert vol.data.dtype == np.dtype(dtype) and vol.data.dtype.isnative
    np.testing.assert_array_equal(vol.data, arr)
    assert vol.spacing == (0.5, 0.6, 2.0)
    assert vol.meta["format"] == "raw"


def test_wrong_endianness_gives_other_values(tmp_path) -> None:
    arr = volume(dtype="uint16")
    p = tmp_path / "v.raw"
    write_raw(p, arr, "big")
    vol = load_volume(p, raw=RawParams(arr.shape, "uint16", "little"))
    assert not np.array_equal(vol.data, arr)


def test_size_mismatch_message_names_expected_and_actual_bytes(tmp_path) -> None:
    p = tmp_path / "tooth.raw"
    p.write_bytes(b"\0" * 1_500_000)
    params = RawParams((103, 94, 161), "uint8")
    with pytest.raises(SizeMismatchError) as ei:
        load_volume(p, raw=params)
    msg = str(ei.value)
    assert msg.startswith("tooth.raw: 1,558,802 bytes expected for 103x94x161 uint8 at offset 0")
    assert "the file has 1,500,000 bytes" in msg and "check the shape, dtype and header offset" in msg
    assert ei.value.expected == 1_558_802 and ei.value.actual == 1_500_000
    with pytest.raises(SizeMismatchError):
        check_raw_params(p, params)
    # too many bytes is an error too (wrong shape or a header to skip)
    p.write_bytes(b"\1" * 1_558_803)
    with pytest.raises(SizeMismatchError, match="1,558,803 bytes"):
        check_raw_params(p, params)


def test_check_raw_params_accepts_the_right_size(tmp_path) -> None:
    arr = volume()
    p = tmp_path / "a.raw"
    write_raw(p, arr, header=b"x" * 7)
    check_raw_params(p, RawParams(arr.shape, "int16", offset=7))
    check_raw_params(str(p), RawParams(arr.shape, "int16", offset=7))


def _slices(tmp_path, arr, endian="big", name="CThead"):
    paths = []
    for k in range(arr.shape[2]):
        p = tmp_path / f"{name}.{k + 1}"
        write_raw(p, arr[:, :, k : k + 1], endian)
        paths.append(p)
    return paths


def test_slice_files_by_list_glob_folder_and_first_file(tmp_path) -> None:
    arr = volume((6, 5, 12), "uint16")
    paths = _slices(tmp_path, arr)
    params = RawParams(arr.shape, "uint16", "big", (1, 1, 2))
    shuffled = list(reversed(paths))
    for src in (paths, str(tmp_path / "CThead.*"), tmp_path, paths[0]):
        vol = load_volume(src, raw=params)
        np.testing.assert_array_equal(vol.data, arr)
        assert vol.spacing == (1.0, 1.0, 2.0)
    # a list is taken in the order given
    vol = load_volume(shuffled, raw=params)
    np.testing.assert_array_equal(vol.data, arr[:, :, ::-1])


def test_slab_files_and_uneven_split(tmp_path) -> None:
    arr = volume((4, 3, 6), "int16")
    paths = []
    for n in range(3):
        p = tmp_path / f"slab{n}.bin"
        write_raw(p, arr[:, :, 2 * n : 2 * n + 2])
        paths.append(p)
    np.testing.assert_array_equal(load_volume(paths, raw=RawParams(arr.shape, "int16")).data, arr)
    with pytest.raises(SizeMismatchError, match="3 files cannot hold 7 slices evenly"):
        load_volume(paths, raw=RawParams((4, 3, 7), "int16"))
    with pytest.raises(SizeMismatchError, match="slab0.bin"):
        load_volume(paths, raw=RawParams((4, 4, 6), "int16"))


def test_missing_slice_file_is_reported(tmp_path) -> None:
    arr = volume((4, 3, 3), "int16")
    paths = _slices(tmp_path, arr, "little", "s")
    paths[1].unlink()
    with pytest.raises(VolumeNotFoundError):
        load_volume(paths, raw=RawParams(arr.shape, "int16"))
    with pytest.raises(SizeMismatchError, match="pass all of them"):
        load_volume(paths[0], raw=RawParams(arr.shape, "int16"))


@pytest.mark.parametrize(
    "name, size, expected",
    [
        ("tooth_103x94x161_uint8.raw", 103 * 94 * 161, RawParams((103, 94, 161), "uint8")),
        ("ct_64x32x16.raw", 64 * 32 * 16 * 2, RawParams((64, 32, 16), "int16")),
        ("ct_64x32x16.raw", 64 * 32 * 16 * 4, RawParams((64, 32, 16), "float32")),
        ("ct_64x32x16_u16_be.raw", 64 * 32 * 16 * 2, RawParams((64, 32, 16), "uint16", "big")),
        (
            "ct_64X32X16_short_0.5x0.5x1.25mm.raw",
            64 * 32 * 16 * 2,
            RawParams((64, 32, 16), "int16", "little", (0.5, 0.5, 1.25)),
        ),
        ("ct_64x32x16_float.raw", 64 * 32 * 16 * 2, None),  # dtype word disagrees with the size
        ("ct_64x32x16.raw", 64 * 32 * 16 * 3, None),  # 3 bytes per voxel: no type
        ("ct_64x32x16.raw", 64 * 32 * 16 * 2 + 1, None),
        ("scan.raw", 1000, None),  # no shape in the name
        ("v_1.5x2x3.raw", 9, None),  # decimals are not a shape
    ],
)
def test_guess_raw_params(tmp_path, name, size, expected) -> None:
    p = tmp_path / name
    p.write_bytes(b"\0" * size)
    assert guess_raw_params(p) == expected


def test_guessed_name_loads_without_params(tmp_path) -> None:
    arr = volume((7, 5, 3), "uint8")
    p = tmp_path / "thing_7x5x3_uint8.raw"
    write_raw(p, arr)
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, arr)
    assert vol.meta["raw_params_guessed_from_name"]


def test_raw_without_params_asks_for_them(tmp_path) -> None:
    p = tmp_path / "scan.raw"
    p.write_bytes(b"\1\2" * 500)
    with pytest.raises(RawParamsRequiredError, match="give the raw parameters") as ei:
        load_volume(p)
    assert ei.value.hint["file_bytes"] == 1000
    assert ei.value.header is None
    (tmp_path / "scan.mhd").write_text("NDims = 3\n")
    with pytest.raises(RawParamsRequiredError, match="is the data file of scan.mhd") as ei:
        load_volume(p)
    assert ei.value.header == tmp_path / "scan.mhd"  # typed: the GUI opens the header, no message matching
    q = tmp_path / "vol_10x10x10_uint8.raw"
    q.write_bytes(b"\0" * 999)
    with pytest.raises(RawParamsRequiredError, match="name suggests 10x10x10 voxels"):
        load_volume(q)


def test_folder_of_raw_slices_without_params(tmp_path) -> None:
    for n in range(3):
        (tmp_path / f"sl.{n}").write_bytes(b"\x01\x00" * 64 * 64)
    with pytest.raises(RawParamsRequiredError, match="64x64 16-bit per slice"):
        load_volume(tmp_path)


@pytest.mark.parametrize(
    "kwargs, exc",
    [
        (dict(shape=(2, 2)), TypeError),
        (dict(shape=(2, 2, 2.0)), TypeError),
        (dict(shape=(2, 0, 2)), ValueError),
        (dict(shape=(2, 2, 2), dtype="complex64"), TypeError),
        (dict(shape=(2, 2, 2), dtype="float16"), TypeError),
        (dict(shape=(2, 2, 2), endian="middle"), ValueError),
        (dict(shape=(2, 2, 2), spacing=(1, 0, 1)), ValueError),
        (dict(shape=(2, 2, 2), offset=-1), ValueError),
    ],
)
def test_raw_params_validation(kwargs, exc) -> None:
    with pytest.raises(exc):
        RawParams(**kwargs)


def test_raw_params_is_frozen() -> None:
    p = RawParams((2, 3, 4), "int16")
    with pytest.raises(AttributeError):
        p.dtype = "uint8"  # type: ignore[misc]
    assert p.nbytes == 48


def test_a_plausible_wrong_byte_order_warns(tmp_path) -> None:
    """Raw data read in the wrong byte order loaded silently as noise; smooth data and noise do not warn."""
    import warnings

    z, y, x = np.mgrid[0:24, 0:20, 0:16]
    smooth = (1000 + 40 * x + 25 * y + 10 * z).astype(np.int16).transpose(2, 1, 0)  # (i, j, k) = (16, 20, 24)
    p = tmp_path / "smooth.raw"
    write_raw(p, smooth, "big")
    with pytest.warns(VolumeLoadWarning, match="look byte-swapped.*--raw-endian big"):
        load_volume(p, raw=RawParams(smooth.shape, "int16", "little"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(load_volume(p, raw=RawParams(smooth.shape, "int16", "big")).data, smooth)
        noise = np.random.default_rng(1).integers(-3000, 3000, (16, 20, 24)).astype(np.int16)
        q = tmp_path / "noise.raw"
        write_raw(q, noise)
        load_volume(q, raw=RawParams(noise.shape, "int16", "little"))


def test_numbered_square_slices_are_guessed(tmp_path) -> None:
    arr = (np.arange(32 * 32 * 5).reshape(32, 32, 5, order="F") % 700).astype(np.int16)
    for k in range(5):
        (tmp_path / f"slice{k + 1:03d}.img").write_bytes(arr[:, :, k].astype("<i2").tobytes(order="F"))
    guess = guess_slice_params(tmp_path / "slice001.img")
    assert guess is not None and (guess.shape, guess.dtype, guess.endian) == ((32, 32, 5), "int16", "little")
    np.testing.assert_array_equal(load_volume(tmp_path / "slice001.img", raw=guess).data, arr)
    (tmp_path / "notes.txt").write_bytes(b"x" * 100)  # not numbered: no guess
    assert guess_slice_params(tmp_path / "notes.txt") is None


def test_no_byte_order_warning_for_right_float_data_with_a_few_nan(tmp_path) -> None:
    import warnings

    z, y, x = np.mgrid[0:12, 0:20, 0:16]
    data = (-1024.0 + 30 * x + 20 * y).astype(np.float32).transpose(2, 1, 0).copy()
    data[:2, :, :] = np.nan  # outside the field of view
    p = tmp_path / "ct.raw"
    write_raw(p, data)
    with warnings.catch_warnings():
        warnings.simplefilter("error", VolumeLoadWarning)
        warnings.filterwarnings("ignore", message=".*NaN")  # the loader's own note about replaced NaN values
        load_volume(p, raw=RawParams(data.shape, "float32", "little"))
    with pytest.warns(VolumeLoadWarning, match="look byte-swapped"):
        load_volume(p, raw=RawParams(data.shape, "float32", "big"))


def test_a_digit_in_a_single_files_name_is_not_a_slice_series(tmp_path) -> None:
    p = tmp_path / "head256.raw"
    p.write_bytes(bytes(256 * 256))  # a square number of bytes, one file
    assert guess_slice_params(p) is None


def test_raw_orientation_is_not_known_unless_given(tmp_path) -> None:
    """Issue 17: a headerless raw volume has no orientation; RawParams.orientation gives one (letters per axis)."""
    import numpy as np
    import pytest

    from fvr_core.io import RawParams, load_volume
    from fvr_core.volume import orientation_known

    data = (np.arange(4 * 5 * 6, dtype="<i2") % 50).reshape(6, 5, 4)
    path = tmp_path / "v.raw"
    data.tofile(path)
    plain = load_volume(path, raw=RawParams((4, 5, 6), "int16"))
    assert not orientation_known(plain)
    np.testing.assert_array_equal(plain.direction, np.eye(3))
    head_first = load_volume(path, raw=RawParams((4, 5, 6), "int16", orientation="rpi"))
    assert orientation_known(head_first)
    np.testing.assert_array_equal(head_first.direction, np.diag([-1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="one of L/R, one of P/A and one of S/I"):
        RawParams((4, 5, 6), "int16", orientation="LPX")


def test_raw_preview_shows_the_layout_as_the_viewer_will(tmp_path) -> None:
    """Issue 17: the raw dialog's preview: the middle slice (seen from the feet) and a maximum projection (seen
    from the front), read from a memory map and oriented as the chosen orientation says."""
    import numpy as np
    import pytest

    from fvr_core.io import RawParams, SizeMismatchError, raw_preview

    ni, nj, nk = 40, 30, 20
    data = np.zeros((nk, nj, ni), "<i2")  # k, j, i: i fastest in the file
    data[:, 5:25, 2:12] = 100  # a column on the low-i side, through every slice
    data[0:4, 5:25, 2:38] = 500  # a bright plate in the first four slices
    data[:, 2:5, 2:38] = 50  # a strip at low j (rows 2-4)
    path = tmp_path / "v.raw"
    data.tofile(path)
    sl, front = raw_preview(path, RawParams((ni, nj, nk), "int16"))  # not known: shown as LPS
    assert sl.shape == (nj, ni) and front.shape == (nk, ni) and sl.dtype == np.float32
    np.testing.assert_array_equal(sl, data[nk // 2])  # i to the right (L), j down (P)
    assert front[-1].max() == 500 and front[0].max() == 100  # k up (S): the first slices at the bottom
    _, head_first = raw_preview(path, RawParams((ni, nj, nk), "int16", orientation="LPI"))
    np.testing.assert_array_equal(head_first, front[::-1])  # the first slice superior: at the top
    sl_r, front_r = raw_preview(path, RawParams((ni, nj, nk), "int16", orientation="RAS"))
    np.testing.assert_array_equal(sl_r, sl[::-1, ::-1])  # i to the patient's right, j to the front
    np.testing.assert_array_equal(front_r, front[:, ::-1])
    swapped, _ = raw_preview(path, RawParams((ni, nj, nk), "int16", "big"))
    assert swapped.max() != 100  # the wrong byte order reads other numbers
    small_slice, small_front = raw_preview(path, RawParams((ni, nj, nk), "int16"), max_values=2000)
    assert small_slice.size <= 2000 and small_front.size <= 2000 and small_front.max() == 500  # subsampled
    with pytest.raises(SizeMismatchError, match="bytes expected"):
        raw_preview(path, RawParams((ni, nj, nk + 1), "int16"))
