"""The image error estimate against the measured error of real CT renderings (spatial-domain reference)."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view, paper_bound
from fvr_core.reference import aligned_geometry, classified, exact_projection, relative_error
from fvr_testdata import data_file


def _nifti_ct(rel: str, step: int = 1) -> Volume:
    import nibabel as nib

    img = nib.load(str(data_file(rel)))
    a = img.affine.copy()
    a[:2] *= -1  # RAS -> LPS
    data = np.asanyarray(img.dataobj)[::step, ::step, ::step]
    sp = np.linalg.norm(a[:3, :3], axis=0) * step
    return Volume(np.ascontiguousarray(data), sp, a[:3, 3], a[:3, :3] / (sp / step), units="HU", name=rel)


def _nrrd_ct(rel: str, step: int = 1) -> Volume:
    import nrrd

    data, hdr = nrrd.read(str(data_file(rel)))
    dirs = np.asarray(hdr["space directions"], float).T * step  # columns = index axes
    sp = np.linalg.norm(dirs, axis=0)
    return Volume(
        np.ascontiguousarray(data[::step, ::step, ::step]), sp, hdr["space origin"], dirs / sp, units="HU", name=rel
    )


CTS = [
    ("totalsegmentator/ct_cropped.nii.gz", _nifti_ct, 1),
    ("totalsegmentator/example_ct.nii.gz", _nifti_ct, 1),
    ("visible_human_female_head_512x512x234_HU.nrrd", _nrrd_ct, 2),
]


@pytest.mark.slow
@pytest.mark.parametrize("rel, loader, step", CTS, ids=[c[0].split("/")[-1] for c in CTS])
def test_image_error_estimate_within_factor_3(rel, loader, step):
    vol = loader(rel, step)
    r = FourierRenderer(vol, n_spectra=9)
    ratios = []
    for view in ("anterior", "left"):
        rot = named_view(view)
        geo = aligned_geometry(vol, rot)
        for tau in (-500, -300, 0, 100, 300, 500, 700, 1000, 1500):
            tf = TransferFunction.threshold(tau)
            frame = r.render(rot, tf, pixel_size=geo.pixel_size, image_size=geo.shape[0], centre=geo.centre)
            ref = exact_projection(vol, frame.geometry, classified(vol, tf, r.floor))
            measured = relative_error(frame.image, ref)
            est = r.error_estimate(rot, tf)
            assert est["paper_bound"] == pytest.approx(paper_bound(8))
            ratios.append(est["image_relative_error"] / measured)
            assert 1 / 3 <= ratios[-1] <= 3, (view, tau, measured, est)
    assert len(ratios) == 18
