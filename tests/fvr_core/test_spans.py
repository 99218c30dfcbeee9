"""The weighted sum of a view's images skips the pixels outside the projection of the voxels above the floor."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from fvr_core import FourierRenderer, TransferFunction, Volume, _kernels, view_from_angles
from fvr_core.reference import classified, exact_projection, relative_error
from fvr_core.renderer import projected_spans


@pytest.mark.parametrize("seed", range(6))
def test_projected_spans_match_the_grown_hull_sampled_finely(seed):
    """Each row's span is the extent, on that row, of the points' convex hull grown by a square of half-width
    ``margin`` (brute force: the hull of the points shifted to the square's corners, sampled every 0.01 px)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform([5, 5], [35, 45], size=(int(rng.integers(3, 9)), 2))
    if seed == 0:
        pts[1, 0] = pts[0, 0]  # a horizontal edge
    margin = float(rng.uniform(0.0, 4.0))
    shape = (40, 50)
    spans = projected_spans(pts, shape, margin)
    corners = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float) * max(margin, 1e-9)
    hull = Delaunay((pts[:, None, :] + corners[None]).reshape(-1, 2))
    xs = np.arange(-10.0, 60.0, 0.01)
    for r in range(shape[0]):
        inside = xs[hull.find_simplex(np.stack([np.full_like(xs, r), xs], axis=1)) >= 0]
        if inside.size == 0:
            assert spans[r, 0] == spans[r, 1] == 0 or spans[r, 1] - spans[r, 0] <= 2, (r, spans[r])
            continue
        lo, hi = inside.min(), inside.max()
        assert spans[r, 0] == max(0, int(np.floor(lo))) or abs(spans[r, 0] - np.floor(lo)) <= 1, (r, lo, spans[r])
        assert spans[r, 0] <= max(0.0, lo) and spans[r, 1] >= min(shape[1], hi + 1)  # every covered pixel kept
        assert spans[r, 1] - 1 <= hi + 1.02  # and no more than a pixel beyond the hull


def test_a_threshold_change_outside_the_projection_is_zero_and_inside_unchanged():
    """A volume whose voxels above the floor fill a small box: a later frame of a view (the weighted sum of the
    packed images) is 0 outside the box's projection and its margin, equals the full sum inside, and keeps all
    of the exact projection."""
    rng = np.random.default_rng(3)
    data = np.zeros((40, 36, 44), np.float32)
    data[12:26, 10:22, 15:30] = rng.random((14, 12, 15)).astype(np.float32) + 0.5
    r = FourierRenderer(Volume(data), n_spectra=6, band_budget=0, image_size=96)
    rot = view_from_angles(33, -21)
    tau, other = TransferFunction.threshold(0.9), TransferFunction.threshold(1.1)
    first = r.render(rot, tau)  # one FFT of the weighted slice: every pixel
    r.render(rot, other)
    again = r.render(rot, tau)  # the weighted sum over the spans
    assert first.resliced and not again.resliced
    spans = r._packed_spans
    covered = np.zeros(again.image.shape, bool)
    for row, (c0, c1) in enumerate(spans):
        covered[row, c0:c1] = True
    assert 0.2 < covered.mean() < 0.8  # the box's projection is a part of the image
    assert np.all(again.image[~covered] == 0.0)
    assert np.all(first.image[~covered] == 0.0)  # the view's first frame (one FFT) as its later ones
    peak = np.abs(first.image).max()
    assert np.abs(again.image - first.image).max() < 1e-4 * peak
    vol = Volume(data)
    exact = exact_projection(vol, again.geometry, classified(vol, tau, r.floor))
    assert np.all(covered[exact > 1e-6 * exact.max()])  # all of the projection is kept
    # what is dropped is ringing and the slice interpolation's error, which the exact projection has not: a
    # plain sum of the packed images over every pixel is no nearer to it
    full = np.empty_like(again.image)
    every = np.tile(np.array([[0, full.shape[1]]], np.int32), (full.shape[0], 1))
    _kernels.weighted_sum_packed(r._packed, r._packed_steps, r.coefficients(tau), full, every)
    assert np.abs(full - again.image)[covered].max() == 0.0 and np.abs(full[~covered]).max() > 0.0
    assert relative_error(again.image, exact) <= relative_error(full, exact)
