"""Geometry checks: ``Volume.world_from_index`` at the 8 corner voxels against an independent computation from
the raw header (pynrrd / nibabel), and against a second reader (SimpleITK), within 1e-4 mm."""

from __future__ import annotations

import itertools

import nibabel as nib
import nrrd
import numpy as np
import pytest
import SimpleITK as sitk

from fvr_core.io import load_volume
from fvr_io_testdata import data, needs_data

pytestmark = needs_data
TOL = 1e-4


def corners(shape) -> np.ndarray:
    return np.array(list(itertools.product(*[(0, n - 1) for n in shape])), dtype=float)


def sitk_world(img: sitk.Image, ijk: np.ndarray) -> np.ndarray:
    return np.array([img.TransformContinuousIndexToPhysicalPoint(tuple(map(float, p))) for p in ijk])


def nrrd_world(path, ijk: np.ndarray) -> np.ndarray:
    """From the header alone: space origin + index @ space directions (rows are axis vectors; space is LPS)."""
    h = nrrd.read_header(str(path))
    assert h["space"] == "left-posterior-superior"
    return np.asarray(h["space origin"]) + ijk @ np.asarray(h["space directions"])


@pytest.mark.parametrize("rel", ["nrrd_tests/prostate_phantom_subvolume.nrrd", "nrrd_tests/FLAIR.nrrd"])
def test_nrrd_corners_match_header_and_simpleitk(rel: str) -> None:
    path = data(rel)
    vol = load_volume(path)
    ijk = corners(vol.shape)
    ours = vol.world_from_index(ijk)
    np.testing.assert_allclose(ours, nrrd_world(path, ijk), atol=TOL)
    np.testing.assert_allclose(ours, sitk_world(sitk.ReadImage(str(path)), ijk), atol=TOL)


def test_prostate_negative_directions_flip_the_axes() -> None:
    vol = load_volume(data("nrrd_tests/prostate_phantom_subvolume.nrrd"))
    np.testing.assert_allclose(np.diag(vol.direction), [-1, -1, 1])
    assert vol.world_from_index([1, 0, 0])[0] < vol.origin[0]  # i grows to the patient's right


def test_nifti_oblique_corners_match_nibabel_and_simpleitk() -> None:
    path = data("misc_ct/CT_pitch.nii.gz")
    vol = load_volume(path)
    ijk = corners(vol.shape)
    aff = nib.load(str(path)).affine
    ras = ijk @ aff[:3, :3].T + aff[:3, 3]
    lps = ras * np.array([-1.0, -1.0, 1.0])
    ours = vol.world_from_index(ijk)
    np.testing.assert_allclose(ours, lps, atol=TOL)
    np.testing.assert_allclose(ours, sitk_world(sitk.ReadImage(str(path)), ijk), atol=TOL)
    # gantry tilt: the j and k axes are rotated about i (not axis-aligned)
    assert abs(vol.direction[2, 1]) > 0.2


def test_nifti_values_match_simpleitk() -> None:
    path = data("totalsegmentator/example_ct.nii.gz")
    vol = load_volume(path)
    img = sitk.ReadImage(str(path))
    np.testing.assert_array_equal(vol.data, sitk.GetArrayFromImage(img).transpose(2, 1, 0))
    ijk = corners(vol.shape)
    np.testing.assert_allclose(vol.world_from_index(ijk), sitk_world(img, ijk), atol=TOL)


def test_nrrd_values_match_pynrrd() -> None:
    for rel in ["nrrd_tests/FLAIR.nrrd", "nrrd_tests/BallBinary30x30x30_bz2.nrrd", "nrrd_tests/test2d_ascii.nrrd"]:
        ref, _ = nrrd.read(str(data(rel)))
        if ref.ndim != 3:
            continue
        np.testing.assert_array_equal(load_volume(data(rel)).data, ref)


def test_multifile_nrrd_matches_the_raw_slices() -> None:
    """quarter.nhdr (data file: quarter.%d 1 93 1) = the 93 slice files read as raw int16 little-endian."""
    vol = load_volume(data("vtk_headsq/quarter.nhdr"))
    folder = data("vtk_headsq")
    stack = np.stack(
        [np.fromfile(folder / f"quarter.{n}", dtype="<i2").reshape(64, 64).T for n in range(1, 94)], axis=2
    )
    np.testing.assert_array_equal(vol.data, stack)


def test_dicom_series_matches_simpleitk() -> None:
    """JPEG 2000 series: pydicom-based reader vs GDCM inside SimpleITK, values and corner positions."""
    folder = data("totalsegmentator/example_ct_dicom")
    vol = load_volume(folder)
    r = sitk.ImageSeriesReader()
    r.SetFileNames(r.GetGDCMSeriesFileNames(str(folder)))
    img = r.Execute()
    np.testing.assert_array_equal(vol.data, sitk.GetArrayFromImage(img).transpose(2, 1, 0))
    ijk = corners(vol.shape)
    np.testing.assert_allclose(vol.world_from_index(ijk), sitk_world(img, ijk), atol=TOL)


def test_metaimage_matches_header() -> None:
    vol = load_volume(data("mhd/HeadMRVolume.mhd"))
    ijk = corners(vol.shape)
    np.testing.assert_allclose(vol.world_from_index(ijk), ijk * 4.0, atol=TOL)
