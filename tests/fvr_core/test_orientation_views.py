"""Named views of oblique and negative-direction files equal sums over the volume resampled to patient axes.

The reference resamples the volume along world (LPS) rays through every pixel (trilinear) and sums: it never
looks at the file's axis order, so a mirrored or upside-down rendering cannot match it. FVR interpolates
band-limited (sinc) and the reference trilinearly; these files are cut sub-volumes with thick slices and
content on their faces, where the two differ in fine detail (the band-limited image rings outside a cut
face; the trilinear one stops at the outer voxel centres). So both images are blurred alike at the coarsest
voxel spacing and compared inside the object, one coarse voxel in from its border: orientation is about
where things are, not about edge ringing.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.io import load_volume
from fvr_core.reference import exact_projection, relative_error
from fvr_testdata import data_file

FILES = ["nrrd_tests/prostate_phantom_subvolume.nrrd", "nrrd_tests/FLAIR.nrrd", "misc_ct/CT_pitch.nii.gz"]


@pytest.mark.slow
@pytest.mark.parametrize("rel", FILES, ids=[f.split("/")[-1] for f in FILES])
def test_patient_views_match_resampled_sums(rel):
    vol = load_volume(data_file(rel))
    # one Fourier term: no classification at all, so only the two interpolations differ
    r = FourierRenderer(vol, basis="fourier", n_spectra=1, image_size=96)
    tf = TransferFunction("above", vol.value_range()[0] - 1.0)
    values = np.maximum(vol.data.astype(np.float64) - r.floor, 0.0)
    for view in ("anterior", "left"):
        frame = r.render(named_view(view), tf)
        sigma = max(vol.spacing) / frame.geometry.pixel_size
        raw = exact_projection(vol, frame.geometry, values)
        inside = ndimage.binary_erosion(raw > 0, iterations=int(np.ceil(sigma)) + 1)
        img = ndimage.gaussian_filter(frame.image.astype(np.float64), sigma)
        ref = ndimage.gaussian_filter(raw, sigma)
        err = relative_error(img[inside], ref[inside])
        mirrored = min(
            relative_error(img[inside], ref[:, ::-1][inside]), relative_error(img[inside], ref[::-1, :][inside])
        )
        print(f"{rel} {view}: error {err:.4f}, mirrored {mirrored:.4f}")
        assert err < 0.08, (view, err)
        assert mirrored > 2 * err, (view, err, mirrored)  # the prostate phantom is nearly symmetric: 3x
