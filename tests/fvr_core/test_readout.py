"""The accuracy readout tells the truth: ``error_estimate(rotation, tf, frame)`` against the measured difference
between the frame and the exact projection averaged over each pixel's footprint
(``fvr_core.reference.footprint_projection``), dragged and settled, filtered or not, with pixels finer than,
equal to and coarser than the voxels; within 2x and never under by more than 1.5x; never green above 5 %."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.io import load_volume
from fvr_core.phantom import head_phantom
from fvr_core.reference import classified, exact_projection, footprint_projection, relative_error
from fvr_core.renderer import View

HEAD = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "visible_human_female_head_512x512x234_HU.nrrd"


def check_readout(r: FourierRenderer, vol, tf: TransferFunction, geometries: dict, refine: bool) -> list[str]:
    """Measured vs estimated for each geometry, unfiltered and filtered; returns the failures (text)."""
    cls = classified(vol, tf, r.floor)
    if refine:
        r.refine(tf)
    bad = []
    for name, (rot, geo) in geometries.items():
        ref = footprint_projection(vol, geo, cls, period=r.working_geometry(geo).shape)
        for filtered in (False, True):
            frame = View(r, geo).render(tf, antialias=filtered)
            est = r.error_estimate(rot, tf, frame)
            measured = relative_error(frame.image, ref)
            e = est["image_relative_error"]
            assert est["resolution"] >= 0 and e >= est["interpolation"] > 0  # a settled frame is never "0.00 %"
            if not (measured / 1.5 <= e <= 2.0 * max(measured, 1e-3)):
                bad.append(f"{name} filtered={filtered}: estimate {e:.4f}, measured {measured:.4f}")
            if measured > 0.05:
                assert e >= 0.05, f"{name}: green ({e:.3f}) while the image is {measured:.3f} off"
    return bad


@pytest.fixture(scope="module")
def phantom():
    vol = head_phantom((48, 48, 42), (4.0, 4.0, 5.0))
    return vol, FourierRenderer(vol, cache=None)


@pytest.mark.slow  # 1-2 min: the footprint oracle of 12 frames
@pytest.mark.parametrize("refine", [False, True], ids=["dragged", "settled"])
def test_the_readout_covers_the_footprint_average_on_a_phantom(phantom, refine) -> None:
    vol, r = phantom
    tf = TransferFunction.threshold(300.0)
    geos = {}
    for view in ("anterior", "left"):
        rot = named_view(view)
        geos[f"{view} fine"] = (rot, r.geometry(rot, image_size=256))  # 1.3 mm pixels on 4 mm voxels
        geos[f"{view} fitted"] = (rot, r.fitted_geometry(rot))  # 4 mm pixels
        geos[f"{view} coarse"] = (rot, r.geometry(rot, image_size=32))  # 10.7 mm pixels
    if refine:
        assert check_readout(r, vol, tf, geos, refine) == []
    else:
        bad = check_readout(r, vol, tf, geos, refine)
        assert bad == [], bad


def test_a_sparse_threshold_does_not_ring_and_is_not_called_exact(phantom) -> None:
    """A few bright voxels: the band-limited image is ringing around them; the filtered one has none below 0,
    lies nearer the footprint-averaged projection (both voxel models), and the readout is not green."""
    vol, r = phantom
    tf = TransferFunction.threshold(float(np.quantile(np.asarray(vol.data), 0.9999)))  # a few voxels of 96768
    assert 0 < r.kept_fraction(tf) < 0.01
    r.refine(tf)
    rot = named_view("anterior")
    geo = r.geometry(rot, image_size=64)  # 5.4 mm pixels: the bright voxels are finer than a pixel
    plain, shown = View(r, geo).render(tf), View(r, geo).render(tf, antialias=True)
    cls = classified(vol, tf, r.floor)
    refs = (footprint_projection(vol, geo, cls), exact_projection(vol, geo, cls, supersample=4))
    assert plain.image.min() < -0.05 * plain.image.max() and shown.image.min() >= 0.0
    for ref in refs:
        assert relative_error(shown.image, ref) < relative_error(plain.image, ref)
    est = r.error_estimate(rot, tf, plain)["image_relative_error"]
    assert est > 0.05 and relative_error(plain.image, refs[0]) > 0.05  # refined, and still not green


@pytest.mark.slow
@pytest.mark.skipif(not HEAD.exists(), reason=f"{HEAD} is not here (../shared/data)")
@pytest.mark.parametrize("tau", [300.0, 1500.0, 2921.0])
def test_the_readout_on_the_head(tau) -> None:
    vol = load_volume(HEAD, downsample=2)  # 256 x 256 x 117 of 2 mm: the oracle's sums in seconds
    r = FourierRenderer(vol, cache=None)
    rot = named_view("anterior")
    geos = {"viewer": (rot, r.geometry(rot, image_size=256)), "fitted": (rot, r.fitted_geometry(rot))}
    assert check_readout(r, vol, TransferFunction.threshold(tau), geos, refine=True) == []


@pytest.mark.slow  # about a minute: the footprint oracle of 16 frames of a 122 x 101 x 112 CT
@pytest.mark.parametrize("tau", [300.0, 700.0])
def test_the_readout_of_dragged_frames_on_pixels_not_aligned_with_the_voxels(tau) -> None:
    """example_ct (3 mm voxels), side and front, dragged: the fitted image (3 mm pixels, centred off the voxel
    columns) and the renderer's default (256 pixels of 2.27 mm over the diagonal). The exact edges' splat must be
    the band-limited voxel model the readout assumes: the bilinear splat on the pixels was under-reported down
    to 0.52x, green at 5.7 % (issue 14)."""
    from fvr_testdata import data_file

    vol = load_volume(data_file("totalsegmentator/example_ct.nii.gz"))
    r = FourierRenderer(vol, cache=None)
    tf = TransferFunction.threshold(tau)
    assert r.exact_bins(tf)  # dragged frames at these thresholds splat their edges
    geos = {}
    for view in ("left", "anterior"):
        rot = named_view(view)
        geos[f"{view} fitted"] = (rot, r.fitted_geometry(rot))
        geos[f"{view} default"] = (rot, r.geometry(rot, image_size=256))
    bad = check_readout(r, vol, tf, geos, refine=False)
    assert bad == [], bad
