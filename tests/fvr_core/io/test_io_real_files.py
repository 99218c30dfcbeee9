"""Every file of the shared real data set, loaded through ``load_volume``: right shape, dtype and geometry,
or the right error class and message. The expected values are written from the headers and the data README."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fvr_core.io import (
    CorruptFileError,
    InconsistentSeriesError,
    MultipleSeriesError,
    NotAVolumeError,
    RawParams,
    RawParamsRequiredError,
    SizeMismatchError,
    UnsupportedFormatError,
    VolumeLoadError,
    VolumeLoadWarning,
    default_display,
    guess_slice_params,
    list_dicom_series,
    load_volume,
)
from fvr_io_testdata import DATA, needs_data

pytestmark = needs_data

I3 = np.eye(3)
LPS_FROM_RAS = np.diag([-1.0, -1.0, 1.0])  # direction of a NIfTI whose RAS affine is diagonal-positive
FLAIR_DIRS = np.array(  # 'space directions' of FLAIR.nrrd (rows = axis vectors, LPS)
    [
        [-0.99359200921208746, 0.04970492721885441, -0.10151029228632795],
        [-0.016005020190061219, -0.95093665139041228, -0.30897139733494045],
        [-0.11188725988575336, -0.30536684015686016, 0.94563858529983524],
    ]
)
PITCH_RAS = np.array(  # CT_pitch.nii.gz sform, RAS (columns = axis steps)
    [[0.8125, 0.0, 0.0], [0.0, 0.77904105, 0.68079877], [0.0, -0.23076248, 2.29833841]]
)
PITCH_LPS = LPS_FROM_RAS @ PITCH_RAS
CTHEAD = RawParams((256, 256, 113), "uint16", "big", (1.0, 1.0, 2.0))


@dataclass
class Case:
    rel: str
    shape: tuple | None = None
    dtype: str | None = None
    spacing: tuple | None = None
    direction: np.ndarray | None = None
    origin: tuple | None = None
    vrange: tuple | None = None
    modality: str | None = None
    units: str | None = None
    error: type | None = None
    match: tuple[str, ...] = ()
    kwargs: dict = field(default_factory=dict)
    covers: tuple[str, ...] = ()  # other data files this input reads (e.g. detached data)
    warns: bool = False

    @property
    def id(self) -> str:
        return self.rel + (" [raw]" if "raw" in self.kwargs else "")


def ok(rel, shape, dtype, spacing, direction=I3, **kw) -> Case:
    return Case(rel, shape, dtype, spacing, np.asarray(direction, float), **kw)


def err(rel, error, *match, **kw) -> Case:
    return Case(rel, error=error, match=match, **kw)


BALL = dict(vrange=(0, 257), origin=(0, 0, 0))
CASES = [
    # ------------------------------------------------------------------------------------------- CT
    ok(
        "visible_human_female_head_512x512x234_HU.nrrd",
        (512, 512, 234),
        "int16",
        (1, 1, 1),
        origin=(0, 0, 1500),
        vrange=(-1024, 3063),
        modality="CT",
        units="HU",
    ),
    ok(
        "visible_human_female_head_dicom_slab",
        (512, 512, 8),
        "int16",
        (1, 1, 1),
        origin=(0, 0, 1609),
        modality="CT",
        units="HU",
    ),
    ok("stanford_CThead", (256, 256, 113), "uint16", (1, 1, 2), vrange=(0, 3272), kwargs={"raw": CTHEAD}),
    ok(
        "vtk_headsq/quarter.nhdr",
        (64, 64, 93),
        "int16",
        (3.2, 3.2, 1.5),
        vrange=(0, 3926),
        covers=tuple(f"vtk_headsq/quarter.{n}" for n in range(1, 94)),
    ),
    ok(
        "totalsegmentator/example_ct.nii.gz",
        (122, 101, 112),
        "int32",
        (3, 3, 3),
        LPS_FROM_RAS,
        origin=(177.95632934570312, -11.319000244140625, 94.3017578125),
        modality="CT",
        units="HU",
    ),
    ok(
        "totalsegmentator/ct_cropped.nii.gz",
        (120, 126, 164),
        "int16",
        (1.5, 1.5, 1.5),
        I3,
        origin=(-71.658203125, -255.658203125, 540.2000122070312),
        modality="CT",
        units="HU",
    ),
    ok(
        "totalsegmentator/example_ct_dicom",
        (512, 512, 20),
        "int16",
        (0.9765625, 0.9765625, 2.0),
        origin=(-249.51171875, -437.51171875, -804.5),
        modality="CT",
        units="HU",
    ),
    ok("open_scivis/engine.nii.gz", (256, 256, 128), "uint8", (1, 1, 1), LPS_FROM_RAS, origin=(127, 127, -64)),
    ok("open_scivis/bonsai.nii.gz", (256, 256, 256), "uint8", (1, 1, 1), LPS_FROM_RAS, origin=(127, 127, -128)),
    ok("open_scivis/tooth_103x94x161_uint8.raw", (103, 94, 161), "uint8", (1, 1, 1), warns=True),  # 1 mm, warned
    ok("misc_ct/stent.npz", (256, 128, 128), "int16", (1, 1, 1), vrange=(0, 2000), warns=True),  # no spacing stored
    err("misc_ct/dicom_file01.dcm", NotAVolumeError, "single 2-D DICOM image", "512x512"),
    ok(
        "misc_ct/CT_pitch.nii.gz",
        (175, 248, 58),
        "uint8",
        tuple(np.linalg.norm(PITCH_RAS, axis=0)),
        PITCH_LPS / np.linalg.norm(PITCH_RAS, axis=0),
        origin=(69.02075958, 134.38560486, -13.56882095),
    ),
    # ------------------------------------------------------------------------------------------ NRRD
    ok("nrrd_tests/BallBinary30x30x30.nrrd", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30.nhdr", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    # the shape is guessed from the size and 1 mm spacing is assumed (with a warning)
    ok("nrrd_tests/BallBinary30x30x30.raw", (30, 30, 30), "int16", (1, 1, 1), vrange=(0, 257), warns=True),
    ok("nrrd_tests/BallBinary30x30x30.nii.gz", (30, 30, 30), "int16", (1, 1, 1), I3, **BALL),
    ok("nrrd_tests/BallBinary30x30x30_bz2.nrrd", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30_gz.nrrd", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30_gz_lineskip.nrrd", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30_gz_byteskip_minus_one.nrrd", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30_byteskip_minus_one.nhdr", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    ok("nrrd_tests/BallBinary30x30x30_byteskip_minus_one_nifti.nhdr", (30, 30, 30), "int16", (1, 1, 1), **BALL),
    err("nrrd_tests/BallBinary30x30x30_byteskip_minus_five.nhdr", CorruptFileError, "'byte skip: -5' is invalid"),
    err("nrrd_tests/BallBinary30x30x30_nifti.nhdr", SizeMismatchError, "more than the 54,000 bytes", "byte skip: -1"),
    ok(
        "nrrd_tests/prostate_phantom_subvolume.nrrd",
        (82, 67, 13),
        "uint16",
        (0.5, 0.5, 3),
        np.diag([-1, -1, 1]),
        origin=(15.683382511138916, 76.535760879516602, -52.776130676269538),
        vrange=(0, 2017),
    ),
    ok(
        "nrrd_tests/FLAIR.nrrd",
        (124, 160, 140),
        "uint8",
        tuple(np.linalg.norm(FLAIR_DIRS, axis=1)),
        (FLAIR_DIRS / np.linalg.norm(FLAIR_DIRS, axis=1)[:, None]).T,
        origin=(64.898239135742202, 110.4311447143555, -27.92553901672364),
        modality="MR",
    ),
    err("nrrd_tests/test1d_ascii.nrrd", NotAVolumeError, "1-D", "not a 3-D volume"),
    err("nrrd_tests/test_customFields.nrrd", NotAVolumeError, "1-D", "not a 3-D volume"),
    err("nrrd_tests/test2d_ascii.nrrd", NotAVolumeError, "2-D", "3x9", "not a 3-D volume"),
    err("nrrd_tests/test_simple4d_raw.nrrd", NotAVolumeError, "4-D", "not a 3-D volume"),
    # ----------------------------------------------------------------------------------- MetaImage, MRI
    ok("mhd/HeadMRVolume.mhd", (48, 62, 42), "uint8", (4, 4, 4), covers=("mhd/HeadMRVolume.raw",)),
    err("mhd/HeadMRVolume.raw", RawParamsRequiredError, "open HeadMRVolume.mhd"),
    ok(
        "mri/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz",
        (197, 233, 189),
        "uint8",
        (1, 1, 1),
        LPS_FROM_RAS,
        origin=(98, 134, -72),
        modality="MR",
    ),
    # ---------------------------------------------------------------------------------------- DICOM
    err("dicom_small/CT_small.dcm", NotAVolumeError, "single 2-D DICOM image", "128x128"),
    err("dicom_small/MR_small.dcm", NotAVolumeError, "single 2-D DICOM image"),
    ok(
        "dicom_small/eCT_Supplemental.dcm",
        (512, 512, 2),
        "int16",
        (0.388672, 0.388672, 10.0),
        np.diag([-1.0, 1.0, -1.0]),
        origin=(99.5, -301.5, -149.0),
        modality="CT",
        units="",
    ),
    ok("dicom_small/emri_small.dcm", (64, 64, 10), "uint16", (1, 1, 1.2), modality="MR", warns=True),
    err("dicom_small/dicomdirtests", MultipleSeriesError, "choose one", "'Routine Brain'"),
    err("dicom_small/dicomdirtests/DICOMDIR", MultipleSeriesError, "choose one", "SmartScore"),
    err("dicom_small/dicomdirtests/DICOMDIR-bigEnd", MultipleSeriesError, "choose one"),
    err("dicom_small/dicomdirtests/DICOMDIR-implicit", MultipleSeriesError, "choose one"),
    err("dicom_small/dicomdirtests/DICOMDIR-nooffset", MultipleSeriesError, "choose one"),
    err("dicom_small/dicomdirtests/DICOMDIR-nopatient", MultipleSeriesError, "choose one"),
    err("dicom_small/dicomdirtests/DICOMDIR-reordered", MultipleSeriesError, "choose one"),
    err("dicom_small/dicomdirtests/DICOMDIR-empty.dcm", UnsupportedFormatError, "lists no image files"),
    err("dicom_small/dicomdirtests/README.txt", UnsupportedFormatError, "text file"),
    err("dicom_small/dicomdirtests/77654033/CR1", NotAVolumeError, "single 2-D image"),
    err("dicom_small/dicomdirtests/77654033/CR2", NotAVolumeError, "single 2-D image"),
    err("dicom_small/dicomdirtests/77654033/CR3", NotAVolumeError, "single 2-D image"),
    err("dicom_small/dicomdirtests/77654033/CT2", InconsistentSeriesError, "spacing is irregular"),
    err("dicom_small/dicomdirtests/98892001/CT2N", InconsistentSeriesError, "different orientations"),
    ok(
        "dicom_small/dicomdirtests/98892001/CT5N",
        (16, 16, 5),
        "int16",
        (0.488281, 0.488281, 2.5),
        origin=(-72.199997, -143.0, -1.2375),
        modality="CT",
        units="HU",
    ),
    err("dicom_small/dicomdirtests/98892003/MR1", NotAVolumeError, "none of its 3 DICOM series"),
    err("dicom_small/dicomdirtests/98892003/MR2", NotAVolumeError, "none of its 3 DICOM series"),
    err("dicom_small/dicomdirtests/98892003/MR700", InconsistentSeriesError, "different orientations"),
    err("dicom_small/dicomdirtests/TINY_ALPHA/DICOMDIR", VolumeLoadError, "none is an image"),
    err("dicom_small/dicomdirtests/TINY_ALPHA/PT000000/ST000000/SE000000", NotAVolumeError, "none is an image"),
    err("dicom_small/dicomdirtests/TINY_ALPHA/README", UnsupportedFormatError, "text file"),
    # ---------------------------------------------------------------------------------- not volumes
    err("README.md", UnsupportedFormatError, "text file"),
    err("SHA256SUMS.txt", UnsupportedFormatError, "text file"),
]
CASE_IDS = [c.id for c in CASES]

_cache: dict = {}


def load_case(case: Case):
    """Load once per session (the 16 MB head is shared with the slab test)."""
    if case.id not in _cache:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            try:
                _cache[case.id] = (load_volume(DATA / case.rel, **case.kwargs), None, rec)
            except VolumeLoadError as exc:
                _cache[case.id] = (None, exc, rec)
    return _cache[case.id]


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_real_file(case: Case) -> None:
    vol, exc, rec = load_case(case)
    name = Path(case.rel).name
    if case.error is not None:
        assert exc is not None, f"{case.rel} loaded ({vol!r}) but should fail with {case.error.__name__}"
        assert isinstance(exc, case.error), f"{type(exc).__name__}: {exc}"
        msg = str(exc)
        assert msg.startswith(name), f"message does not name the file: {msg}"
        for m in case.match:
            assert m in msg, f"{m!r} not in {msg!r}"
        assert "Traceback" not in msg and len(msg) < 800
        return
    assert exc is None, f"{case.rel}: {type(exc).__name__}: {exc}"
    assert vol.shape == case.shape
    assert vol.data.dtype == np.dtype(case.dtype)
    np.testing.assert_allclose(vol.spacing, case.spacing, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vol.direction, case.direction, atol=1e-5)
    if case.origin is not None:
        np.testing.assert_allclose(vol.origin, case.origin, atol=1e-4)
    if case.vrange is not None:
        assert vol.value_range() == tuple(float(v) for v in case.vrange)
    if case.modality is not None:
        assert vol.modality == case.modality
    if case.units is not None:
        assert vol.units == case.units
    ours = [w for w in rec if issubclass(w.category, VolumeLoadWarning)]
    assert bool(ours) == case.warns, [str(w.message) for w in ours]
    if case.warns:
        assert vol.meta["warnings"]
    d = default_display(vol)
    lo, hi = d["window"]
    assert lo < hi
    if vol.units == "HU":  # the renderer's CT floor: air, or the data minimum where it is lower (padding)
        assert d["floor"] == min(-1024.0, vol.value_range()[0])
    else:
        assert d["floor"] == vol.value_range()[0]


def _inputs_cover() -> set[Path]:
    covered: set[Path] = set()
    for c in CASES:
        p = DATA / c.rel
        if p.is_dir():
            covered.update(q for q in p.rglob("*") if q.is_file())
        covered.add(p)
        covered.update(DATA / x for x in c.covers)
    return covered


def test_every_file_is_in_the_table() -> None:
    """Walk the data folder: each file must be an input of the table (DICOM/raw-slice folders count as one)."""
    covered = _inputs_cover()
    missing = []
    for root, _dirs, files in os.walk(DATA):
        for f in files:
            p = Path(root) / f
            if p not in covered:
                missing.append(str(p.relative_to(DATA)))
    assert not missing, f"files with no entry in CASES: {missing[:20]}"


# ---------------------------------------------------------------------------------- cross-checks
def test_cthead_big_endian_values() -> None:
    vol, _, _ = load_case(CASES[2])
    assert vol.value_range() == (0.0, 3272.0)
    with pytest.warns(VolumeLoadWarning, match=r"look byte-swapped: .* read as big-endian .*--raw-endian big"):
        little = load_volume(DATA / "stanford_CThead", raw=RawParams((256, 256, 113), "uint16", "little", (1, 1, 2)))
    assert little.value_range()[1] == 65291.0  # README: read as little-endian the values are garbage


def test_cthead_first_slice_guesses_its_layout_and_byte_order() -> None:
    """The raw dialog of CThead.1 opened at 1x1x1 uint8 although the file size says 256x256 16-bit slices."""
    guess = guess_slice_params(DATA / "stanford_CThead" / "CThead.1")
    assert guess is not None and (guess.shape, guess.dtype, guess.endian) == ((256, 256, 113), "int16", "big")
    vol = load_volume(DATA / "stanford_CThead" / "CThead.1", raw=guess)
    assert vol.value_range() == (0.0, 3272.0)


def test_cthead_first_file_and_glob_give_the_same_volume() -> None:
    ref, _, _ = load_case(CASES[2])
    one = load_volume(DATA / "stanford_CThead" / "CThead.1", raw=CTHEAD)
    glob = load_volume(str(DATA / "stanford_CThead" / "CThead.*"), raw=CTHEAD)
    np.testing.assert_array_equal(one.data, ref.data)
    np.testing.assert_array_equal(glob.data, ref.data)  # natural order: CThead.2 before CThead.10


def test_dicom_slab_matches_the_nrrd_head() -> None:
    """The 8 DICOM slices are slices 109..116 of the repacked NRRD: same values at the same world positions."""
    head, _, _ = load_case(CASES[0])
    slab, _, _ = load_case(CASES[1])
    k0 = int(round(head.index_from_world(np.asarray(slab.origin))[2]))
    assert k0 == 109
    np.testing.assert_array_equal(slab.data, head.data[:, :, k0 : k0 + 8])
    np.testing.assert_allclose(head.world_from_index([5, 7, k0 + 3]), slab.world_from_index([5, 7, 3]))


def test_dicom_folder_series_listing() -> None:
    infos = list_dicom_series(DATA / "dicom_small" / "dicomdirtests")
    by_desc = {s.description: s for s in infos}
    assert by_desc["SmartScore - Gated 0.5 sec"].shape == (16, 16, 5)
    assert by_desc["SmartScore - Gated 0.5 sec"].problem == ""
    assert any(s.problem == "a single 2-D image" for s in infos)
    with pytest.raises(MultipleSeriesError) as ei:
        load_volume(DATA / "dicom_small" / "dicomdirtests")
    assert {s.uid for s in ei.value.series} == {s.uid for s in infos}
    uid = by_desc["SmartScore - Gated 0.5 sec"].uid
    vol = load_volume(DATA / "dicom_small" / "dicomdirtests", series_uid=uid)
    ref, _, _ = load_case(next(c for c in CASES if c.rel.endswith("CT5N")))
    np.testing.assert_array_equal(vol.data, ref.data)


def test_one_file_of_a_series_opens_the_series() -> None:
    slab, _, _ = load_case(CASES[1])
    vol = load_volume(DATA / "visible_human_female_head_dicom_slab" / "vhf.1613.dcm")
    np.testing.assert_array_equal(vol.data, slab.data)
