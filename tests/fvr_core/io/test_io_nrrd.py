"""NRRD files written into tmp_path: every encoding, detached and multi-file data, skips, spaces, errors."""

from __future__ import annotations

import bz2
import gzip
import warnings

import nrrd
import numpy as np
import pytest

from fvr_core.io import (
    CorruptFileError,
    NotAVolumeError,
    SizeMismatchError,
    UnsupportedDataTypeError,
    UnsupportedFormatError,
    VolumeLoadWarning,
    VolumeNotFoundError,
    load_volume,
)

# these files store no voxel size on purpose: the 1 mm warning is tested in test_io_spacing.py
pytestmark = pytest.mark.filterwarnings("ignore:.*1 mm isotropic:fvr_core.io.VolumeLoadWarning")

SHAPE = (5, 4, 3)


def arr(dtype="int16") -> np.ndarray:
    a = (np.arange(np.prod(SHAPE)).reshape(SHAPE, order="F") * 7 % 23).astype(dtype)
    return a


def header(*lines: str, sizes=SHAPE, type_="short", encoding="raw", endian="little") -> bytes:
    base = [
        "NRRD0004",
        f"type: {type_}",
        f"dimension: {len(sizes)}",
        "sizes: " + " ".join(map(str, sizes)),
        f"encoding: {encoding}",
    ]
    if endian:
        base.append(f"endian: {endian}")
    return ("\n".join(base + list(lines)) + "\n").encode()


def payload(a: np.ndarray, encoding="raw", endian="little") -> bytes:
    raw = a.astype(a.dtype.newbyteorder("<" if endian == "little" else ">")).tobytes(order="F")
    if encoding == "gzip":
        return gzip.compress(raw)
    if encoding == "bzip2":
        return bz2.compress(raw)
    if encoding == "ascii":
        return " ".join(str(v) for v in a.flatten(order="F")).encode() + b"\n"
    if encoding == "hex":
        return raw.hex().encode() + b"\n"
    return raw


@pytest.mark.parametrize("encoding", ["raw", "gzip", "bzip2", "ascii", "hex"])
@pytest.mark.parametrize("endian", ["little", "big"])
def test_attached_every_encoding(tmp_path, encoding, endian) -> None:
    a = arr()
    p = tmp_path / "v.nrrd"
    p.write_bytes(header(encoding=encoding, endian=endian) + b"\n" + payload(a, encoding, endian))
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, a)
    assert vol.data.dtype == np.int16


@pytest.mark.parametrize("encoding", ["raw", "gzip", "bzip2", "ascii"])
def test_pynrrd_written_files_round_trip(tmp_path, encoding) -> None:
    a = arr("float32") / 3
    p = tmp_path / "v.nrrd"
    hdr = {
        "space": "left-posterior-superior",
        "space directions": np.diag([0.5, 0.75, 2.0]),
        "space origin": [1.0, 2.0, 3.0],
        "encoding": encoding,
    }
    nrrd.write(str(p), a, hdr)
    vol = load_volume(p)
    np.testing.assert_allclose(vol.data, a, rtol=1e-6)
    assert vol.spacing == (0.5, 0.75, 2.0) and vol.origin == (1.0, 2.0, 3.0)
    d = tmp_path / "det.nhdr"
    nrrd.write(str(d), a, hdr, detached_header=True)
    np.testing.assert_allclose(load_volume(d).data, a, rtol=1e-6)
    assert sorted(x.name for x in tmp_path.iterdir())  # nothing else written


def test_line_skip_and_byte_skip(tmp_path) -> None:
    a = arr()
    p = tmp_path / "skip.nhdr"
    data = tmp_path / "skip.dat"
    data.write_bytes(b"junk line 1\njunk line 2\n" + b"ABCDE" + payload(a))
    p.write_bytes(header("line skip: 2", "byte skip: 5", "data file: skip.dat"))
    np.testing.assert_array_equal(load_volume(p).data, a)
    # byte skip -1: the data are the end of the file
    data.write_bytes(b"some header of another format" * 3 + payload(a))
    p.write_bytes(header("byte skip: -1", "data file: skip.dat"))
    np.testing.assert_array_equal(load_volume(p).data, a)
    # gzip with byte skip -1: the last bytes of the decompressed data (a .nii.gz behind a .nhdr)
    gz = tmp_path / "skip.gz"
    gz.write_bytes(gzip.compress(b"\0" * 352 + payload(a)))
    p.write_bytes(header("byte skip: -1", "data file: skip.gz", encoding="gzip"))
    np.testing.assert_array_equal(load_volume(p).data, a)
    p.write_bytes(header("data file: skip.gz", encoding="gzip"))
    with pytest.raises(SizeMismatchError, match="add 'byte skip: -1'"):
        load_volume(p)
    p.write_bytes(header("byte skip: -3", "data file: skip.gz", encoding="gzip"))
    with pytest.raises(CorruptFileError, match="'byte skip: -3' is invalid"):
        load_volume(p)


def test_custom_fields_are_kept_and_not_taken_for_fields(tmp_path) -> None:
    a = arr()
    p = tmp_path / "kv.nrrd"
    p.write_bytes(header("byte skip:= -1", "my key:=some value", "modality:=CT", "# a comment") + b"\n" + payload(a))
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, a)
    assert vol.meta["nrrd_fields"]["my key"] == "some value"
    assert vol.modality == "CT"


def test_sample_units_hu(tmp_path) -> None:
    a = arr() * 10 - 5
    p = tmp_path / "u.nrrd"
    p.write_bytes(header('sample units: "HU"') + b"\n" + payload(a))
    vol = load_volume(p)
    assert (vol.units, vol.modality) == ("HU", "CT")


def test_multi_file_format_and_list(tmp_path) -> None:
    a = arr()
    for k in range(SHAPE[2]):
        (tmp_path / f"part{k + 1:03d}.raw").write_bytes(payload(a[:, :, k : k + 1]))
    p = tmp_path / "multi.nhdr"
    p.write_bytes(header("data file: part%03d.raw 1 3 1"))
    np.testing.assert_array_equal(load_volume(p).data, a)
    p.write_bytes(header("data file: part%03d.raw 3 1 -1"))
    np.testing.assert_array_equal(load_volume(p).data, a[:, :, ::-1])
    p.write_bytes(header("data file: part%03d.raw 1 3 1 2"))  # subdim 2: each file a 2-D slice
    np.testing.assert_array_equal(load_volume(p).data, a)
    p.write_bytes(header("data file: LIST") + b"part001.raw\npart002.raw\npart003.raw\n")
    np.testing.assert_array_equal(load_volume(p).data, a)
    p.write_bytes(header("data file: part%03d.raw 1 7 1"))
    with pytest.raises(CorruptFileError, match="7 files"):
        load_volume(p)
    (tmp_path / "part002.raw").unlink()
    p.write_bytes(header("data file: part%03d.raw 1 3 1"))
    with pytest.raises(VolumeNotFoundError, match="part002.raw"):
        load_volume(p)


def test_ras_space_is_converted_to_lps(tmp_path) -> None:
    a = arr()
    p = tmp_path / "ras.nrrd"
    p.write_bytes(
        header(
            "space: right-anterior-superior", "space directions: (2,0,0) (0,3,0) (0,0,4)", "space origin: (10,20,30)"
        )
        + b"\n"
        + payload(a)
    )
    vol = load_volume(p)
    np.testing.assert_allclose(vol.direction, np.diag([-1, -1, 1]))
    assert vol.spacing == (2.0, 3.0, 4.0)
    assert vol.origin == (-10.0, -20.0, 30.0)
    np.testing.assert_allclose(vol.world_from_index([1, 1, 1]), [-12, -23, 34])


def test_spacings_without_directions(tmp_path) -> None:
    a = arr()
    p = tmp_path / "sp.nrrd"
    p.write_bytes(header("spacings: 0.5 -2 nan") + b"\n" + payload(a))
    with pytest.warns(VolumeLoadWarning, match="axis 3 a spacing that is not a finite number"):
        vol = load_volume(p)
    assert vol.spacing == (0.5, 2.0, 1.0)
    np.testing.assert_allclose(vol.direction, np.diag([1, -1, 1]))


def test_space_units(tmp_path) -> None:
    a = arr()
    p = tmp_path / "cm.nrrd"
    p.write_bytes(
        header("space: LPS", "space directions: (0.1,0,0) (0,0.1,0) (0,0,0.2)", 'space units: "cm" "cm" "cm"')
        + b"\n"
        + payload(a)
    )
    np.testing.assert_allclose(load_volume(p).spacing, (1, 1, 2))


def test_4d_with_singleton_none_axis_is_squeezed(tmp_path) -> None:
    a = arr()
    p = tmp_path / "4d.nrrd"
    p.write_bytes(
        header(
            "space: left-posterior-superior",
            "space directions: none (1,0,0) (0,1,0) (0,0,1)",
            "kinds: scalar domain domain domain",
            sizes=(1,) + SHAPE,
        )
        + b"\n"
        + payload(a)
    )
    vol = load_volume(p)
    np.testing.assert_array_equal(vol.data, a)


def test_4d_vector_volume_is_refused(tmp_path) -> None:
    p = tmp_path / "vec.nrrd"
    p.write_bytes(
        header(
            "space: left-posterior-superior",
            "space directions: none (1,0,0) (0,1,0) (0,0,1)",
            "kinds: vector domain domain domain",
            sizes=(3,) + SHAPE,
        )
        + b"\n"
        + b"\0" * 360
    )
    with pytest.raises(NotAVolumeError, match=r"vec.nrrd: is 4-D.*not a 3-D scalar volume"):
        load_volume(p)
    p.write_bytes(header(sizes=(2,) + SHAPE) + b"\n" + b"\0" * 240)
    with pytest.raises(NotAVolumeError, match="4-D"):
        load_volume(p)


def test_single_slice_and_2d_are_refused(tmp_path) -> None:
    p = tmp_path / "slice.nrrd"
    p.write_bytes(header(sizes=(5, 4, 1)) + b"\n" + b"\1" * 40)
    with pytest.raises(NotAVolumeError, match="single 2-D slice"):
        load_volume(p)
    p.write_bytes(header(sizes=(5, 4)) + b"\n" + b"\1" * 40)
    with pytest.raises(NotAVolumeError, match="2-D image"):
        load_volume(p)


@pytest.mark.parametrize(
    "mutate, exc, match",
    [
        (lambda b: b[: len(b) - 20], SizeMismatchError, "expected after byte"),  # truncated raw
        (lambda b: b.replace(b"encoding: raw", b"encoding: zrl"), UnsupportedFormatError, "encoding 'zrl'"),
        (lambda b: b.replace(b"endian: little\n", b""), CorruptFileError, "no 'endian' field"),
        (lambda b: b.replace(b"endian: little", b"endian: middle"), CorruptFileError, "'little' or 'big'"),
        (lambda b: b.replace(b"type: short", b"type: block"), UnsupportedDataTypeError, "'block'"),
        (lambda b: b.replace(b"type: short", b"type: quaternion"), UnsupportedDataTypeError, "type 'quaternion'"),
        (lambda b: b.replace(b"sizes: 5 4 3", b"sizes: 5 4"), CorruptFileError, "must agree"),
        (lambda b: b.replace(b"sizes: 5 4 3", b"sizes: 5 x 3"), CorruptFileError, "cannot be parsed"),
        (lambda b: b.replace(b"NRRD0004", b"NRRDxx04"), CorruptFileError, "magic"),
        (lambda b: b.replace(b"dimension: 3\n", b""), CorruptFileError, "no 'dimension' field"),
        (lambda b: b.replace(b"type: short", b"type: short\ntype: short"), CorruptFileError, "twice"),
        (lambda b: b.replace(b"type: short", b"space: mars-coordinates"), CorruptFileError, "no 'type'"),
        (lambda b: b.replace(b"type: short", b"type: short\nspace: mars"), UnsupportedFormatError, "space: mars"),
        (lambda b: b.replace(b"type: short", b"type: short\nthis is not a field"), CorruptFileError, "neither"),
        (
            lambda b: b.replace(b"type: short", b"type: short\nspace directions: (1,0,0) (1,0,0) (0,0,1)"),
            CorruptFileError,
            "parallel",
        ),
        (
            lambda b: b.replace(b"type: short", b"type: short\nspace directions: (0,0,0) (0,1,0) (0,0,1)"),
            CorruptFileError,
            "zero",
        ),
        (lambda b: b.replace(b"type: short", b"type: short\nsizes: 5 4 3"), CorruptFileError, "twice"),
    ],
)
def test_header_and_data_errors(tmp_path, mutate, exc, match) -> None:
    p = tmp_path / "bad.nrrd"
    p.write_bytes(mutate(header() + b"\n" + payload(arr())))
    with pytest.raises(exc, match=match) as ei:
        load_volume(p)
    assert str(ei.value).startswith("bad.nrrd")


def test_truncated_and_corrupt_gzip(tmp_path) -> None:
    a = np.random.default_rng(1).integers(0, 3000, size=(20, 20, 20)).astype(np.int16)
    full = header(sizes=a.shape, encoding="gzip") + b"\n"
    body = gzip.compress(a.astype("<i2").tobytes(order="F"))
    p = tmp_path / "t.nrrd"
    p.write_bytes(full + body[: len(body) // 2])
    with pytest.raises(CorruptFileError, match="truncated"):
        load_volume(p)
    bad = bytearray(body)
    bad[len(bad) // 2 : len(bad) // 2 + 50] = b"\xff" * 50
    p.write_bytes(full + bytes(bad))
    with pytest.raises(CorruptFileError, match="damaged"):
        load_volume(p)
    p.write_bytes(full + bz2.compress(b"x"))
    with pytest.raises(CorruptFileError, match="damaged"):
        load_volume(p)


def test_ascii_errors(tmp_path) -> None:
    p = tmp_path / "a.nrrd"
    p.write_bytes(header(encoding="ascii", endian="") + b"\n" + b"1 2 3\n")
    with pytest.raises(SizeMismatchError, match="3 values but 60"):
        load_volume(p)
    p.write_bytes(header(encoding="ascii", endian="") + b"\n" + b"1 2 x " * 20)
    with pytest.raises(CorruptFileError, match="not a whole number"):
        load_volume(p)
    p.write_bytes(header(encoding="ascii", endian="", type_="uchar") + b"\n" + b"1 2 300 " * 20)
    with pytest.raises(CorruptFileError, match="do not fit"):
        load_volume(p)


def test_detached_header_without_data(tmp_path) -> None:
    p = tmp_path / "h.nhdr"
    p.write_bytes(header())
    with pytest.raises(CorruptFileError, match="neither attached data"):
        load_volume(p)
    p.write_bytes(header("data file: nothere.raw"))
    with pytest.raises(VolumeNotFoundError, match="nothere.raw"):
        load_volume(p)


def test_nan_values_are_replaced_with_a_warning(tmp_path) -> None:
    from fvr_core.io import VolumeLoadWarning

    a = arr("float32")
    a[0, 0, 0] = np.nan
    a[1, 0, 0] = np.inf
    p = tmp_path / "nan.nrrd"
    p.write_bytes(header(type_="float") + b"\n" + payload(a))
    with pytest.warns(VolumeLoadWarning, match="NaN and -Inf were replaced by the smallest finite value"):
        vol = load_volume(p)
    finite = a[np.isfinite(a)]
    assert vol.data[0, 0, 0] == finite.min() and vol.data[1, 0, 0] == finite.max()
    assert vol.meta["nonfinite_replaced"] == 2


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_space_directions_that_are_not_finite(tmp_path, bad) -> None:
    """Review: (0,nan,0) was taken for a 'none' (non-spatial) axis: "axis 2 ... holds 5 values per voxel"."""
    p = tmp_path / "dir.nrrd"
    field = f"space directions: (1,0,0) (0,{bad},0) (0,0,1)"
    p.write_bytes(header("space: LPS", field) + b"\n" + payload(arr()))
    with pytest.raises(CorruptFileError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg.startswith(f"dir.nrrd: its header field '{field}' holds values that are not finite numbers")
    assert f"(axis 2: (0,{bad},0))" in msg and "fix the header" in msg
    assert "values per voxel" not in msg and "\n" not in msg


def test_space_directions_none_is_still_a_component_axis(tmp_path) -> None:
    p = tmp_path / "vec.nrrd"
    p.write_bytes(
        header("space: LPS", "space directions: none (1,0,0) (0,1,0) (0,0,1)", sizes=(2, 5, 4, 3))
        + b"\n"
        + payload(np.zeros((2, 5, 4, 3), np.int16))
    )
    with pytest.raises(NotAVolumeError, match="axis 1 .* holds 2 values per voxel"):
        load_volume(p)


@pytest.mark.parametrize("magic", ["NRRD0009", "NRRD0006", "NRRD0000"])
def test_unsupported_nrrd_version(tmp_path, magic) -> None:
    """Review: NRRD0009 gave "the header field 'dimension: 3' cannot be parsed (...Unsupported NRRD file version)"."""
    p = tmp_path / "v.nrrd"
    p.write_bytes(header().replace(b"NRRD0004", magic.encode()) + b"\n" + payload(arr()))
    with pytest.raises(UnsupportedFormatError) as ei:
        load_volume(p)
    msg = str(ei.value)
    assert msg.startswith(f"v.nrrd: its magic line '{magic}' names NRRD format version {int(magic[4:])}")
    assert "not supported (only NRRD0001 to NRRD0005 are)" in msg and "cannot be parsed" not in msg


def test_every_supported_nrrd_version_loads(tmp_path) -> None:
    for v in range(1, 6):
        p = tmp_path / f"v{v}.nrrd"
        p.write_bytes(header().replace(b"NRRD0004", f"NRRD000{v}".encode()) + b"\n" + payload(arr()))
        np.testing.assert_array_equal(load_volume(p).data, arr())


@pytest.mark.parametrize(("spacings", "why"), [("1 0 1", "is 0"), ("1 nan 1", "is not a finite number (nan)")])
def test_invalid_spacing_is_replaced_with_a_warning(tmp_path, spacings, why) -> None:
    """Review: 'spacings: 1 0 1' was silently replaced by 1 mm (only noted in meta)."""
    p = tmp_path / "sp.nrrd"
    p.write_bytes(header("space: LPS", f"spacings: {spacings}", "kinds: domain domain domain") + b"\n" + payload(arr()))
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(p)
    texts = [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)]
    want = (
        f"sp.nrrd: its header field 'spacings: {spacings}' gives axis 2 a spacing that {why}; 1 mm was assumed "
        "for that axis: fix the header's spacings"
    )
    assert texts == [want]
    assert vol.meta["warnings"] == [want]
    assert vol.spacing == (1.0, 1.0, 1.0)


def _disagreement_file(tmp_path, spacings: str, directions="(1,0,0) (0,1,0) (0,0,2)", name="both.nrrd"):
    p = tmp_path / name
    p.write_bytes(
        header("space: LPS", f"space directions: {directions}", f"spacings: {spacings}") + b"\n" + payload(arr())
    )
    return p


def test_spacings_that_disagree_with_the_space_directions_warn(tmp_path) -> None:
    """Review: a header with both 'space directions' and 'spacings' used the directions silently."""
    p = _disagreement_file(tmp_path, "1 1 2.5")
    with pytest.warns(VolumeLoadWarning) as rec:
        vol = load_volume(p)
    texts = [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)]
    want = (
        "both.nrrd: its header field 'spacings: 1 1 2.5' disagrees with the lengths of its 'space directions' "
        "(1 1 2) on axis 3; the space directions were used (voxel size 1 x 1 x 2 mm): remove 'spacings' or make "
        "them agree, or give the spacing with load_volume(path, spacing=(si, sj, sk)) in Python, --spacing SI SJ "
        "SK on the command line"
    )
    assert texts == [want] and vol.meta["warnings"] == [want]
    assert vol.spacing == (1.0, 1.0, 2.0)
    assert any("disagree" in n for n in vol.meta["geometry_notes"])
    # several disagreeing axes are named together; the sign of a spacing does not count
    p = _disagreement_file(tmp_path, "3 1 -5", directions="(0,-2,0) (1,0,0) (0,0,2)", name="two.nrrd")
    with pytest.warns(VolumeLoadWarning, match=r"\(2 1 2\) on axes 1, 3; the space directions were used"):
        load_volume(p)


@pytest.mark.parametrize("spacings", ["1 1 2", "1 1 -2", "1.0005 1 2.0019", "nan nan nan", "nan 1 2"])
def test_spacings_that_agree_or_say_nothing_do_not_warn(tmp_path, spacings) -> None:
    """Within 1e-3 (relative) they agree; NaN (what teem writes beside space directions) says nothing."""
    p = _disagreement_file(tmp_path, spacings)
    with warnings.catch_warnings():
        warnings.simplefilter("error", VolumeLoadWarning)
        vol = load_volume(p)
    assert vol.spacing == (1.0, 1.0, 2.0) and "warnings" not in vol.meta


def test_spacings_disagreement_is_moot_with_a_given_spacing(tmp_path) -> None:
    p = _disagreement_file(tmp_path, "1 1 2.5")
    with warnings.catch_warnings():
        warnings.simplefilter("error", VolumeLoadWarning)
        vol = load_volume(p, spacing=(1, 1, 2.5))
    assert vol.spacing == (1.0, 1.0, 2.5) and "warnings" not in vol.meta
    assert vol.meta["file_spacing"] == (1.0, 1.0, 2.0)
