"""Exact edges: the band rule, the spatial splat against a numpy brute force, and the fidelity they buy."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, _kernels, named_view, view_from_angles
from fvr_core._es import es_kernel
from fvr_core.bands import SPLAT_BETA, SPLAT_OVERSAMPLE, EdgeBands, K, VoxelBuckets, smoothed_ramp
from fvr_core.basis import ValueGrid
from fvr_core.reference import aligned_geometry, classified, exact_projection, relative_error
from fvr_core.renderer import View


def _bands(counts: np.ndarray, budget: int) -> EdgeBands:
    return EdgeBands(np.arange(counts.size, dtype=float), counts, budget, s_max=30.0)


def test_band_holds_at_most_the_budget_and_widens_where_values_are_rare() -> None:
    counts = np.full(1000, 10)
    counts[400:450] = 5000  # a dense peak (soft tissue)
    bands = _bands(counts, budget=12_000)
    s_rare, bins_rare = bands.smoothing(800.0)
    s_dense, bins_dense = bands.smoothing(425.5)
    assert s_rare == pytest.approx(30.0)  # 181 bins x 10 voxels fit: the widest smoothing
    assert bins_rare == (710, 890)
    assert bands.count(bins_rare) <= 12_000
    # inside the peak only the edge's own bin of 5000 fits (three would be 15000)
    assert s_dense < 0.2 and bins_dense == (425, 425), (s_dense, bins_dense)
    assert bands.count(bins_dense) <= 12_000
    assert _bands(counts, budget=1000).smoothing(425.0) == (0.0, None)  # one bin alone exceeds the budget


def test_smoothed_weight_equals_the_transfer_function_outside_the_bands() -> None:
    counts = np.full(1000, 10)
    bands = _bands(counts, budget=100_000)
    v = bands.values
    for tf in (
        TransferFunction.threshold(300.0),
        TransferFunction("below", 300.0, soft=40.0),
        TransferFunction("window", 200.0, 600.0),
    ):
        ws = bands.smoothed_weight(tf)
        inside = bands.corrected_mask(tf)
        assert inside.any()
        np.testing.assert_allclose(ws[~inside], tf.weight(v)[~inside], atol=2e-3)
    assert bands.corrected_bins(TransferFunction("window", 200.0, 600.0)) == [(110, 290), (510, 690)]
    # a window narrower than its bands: one merged run
    assert bands.corrected_bins(TransferFunction("window", 300.0, 320.0)) == [(210, 410)]


def test_smoothed_ramp_is_the_gaussian_convolution() -> None:
    v = np.linspace(-100, 100, 2001)
    s = 7.0
    hard = smoothed_ramp(v, 0.0, 0.0, s)
    soft_tiny = smoothed_ramp(v, 0.0, 1e-6, s)  # the numerical path with a ramp of no width
    np.testing.assert_allclose(soft_tiny, hard, atol=2e-3)
    assert hard[np.searchsorted(v, K * s)] > 0.998 and hard[np.searchsorted(v, -K * s)] < 0.002


def test_buckets_group_voxels_by_bin_and_skip_the_floor() -> None:
    rng = np.random.default_rng(0)
    data = rng.integers(-5, 20, size=(7, 6, 5)).astype(np.int16)
    grid = ValueGrid.for_data(data)
    b = VoxelBuckets(data, grid.start, grid.step, grid.n, floor=0.0)
    kept = data > 0
    assert b.values.size == kept.sum() and b.counts.sum() == kept.sum()
    for n in range(grid.n):
        sl = slice(b.offsets[n], b.offsets[n + 1])
        assert np.all(b.values[sl] == grid.start + n)  # an integer grid: one value per bin
        i, j, k = b.ijk[sl].T.astype(int)
        np.testing.assert_array_equal(data[i, j, k], b.values[sl])


def _residual_points(r: FourierRenderer, geo, tf: TransferFunction, coeffs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every voxel in the exact bins: its residual x (w - w_t) as a line integral on ``geo``'s pixels, and its
    fractional (row, col) pixel position."""
    vol = r.volume
    data = vol.data.astype(float)
    bins = np.clip(np.floor((data - r.grid.start) / r.grid.step), 0, r.grid.n - 1)
    keep = np.zeros(data.shape, bool)
    for a, b in r.exact_bins(tf):
        keep |= (bins >= a) & (bins <= b)
    keep &= data > r.floor
    ijk = np.argwhere(keep)
    v = data[keep]
    wt = r.grid.interpolate(np.real(r.basis.functions @ coeffs), v)
    res = (v - r.floor) * (tf.weight(v) - wt) * vol.voxel_volume / geo.pixel_size**2
    rel = vol.world_from_index(ijk) - geo.pixel00
    return res, rel @ geo.down / geo.pixel_size, rel @ geo.right / geo.pixel_size


def _numpy_splat(r: FourierRenderer, geo, tf: TransferFunction, coeffs: np.ndarray) -> np.ndarray:
    """Brute force: every voxel in the exact bins, its residual x (w - w_t), spread by the ES kernel at its world
    position."""
    res, row, col = _residual_points(r, geo, tf, coeffs)
    out = np.zeros(geo.shape)
    width, half = _kernels.SPLAT_WIDTH, _kernels.SPLAT_WIDTH / 2
    r0, c0 = np.floor(row - half).astype(int) + 1, np.floor(col - half).astype(int) + 1  # the first taps
    for dr in range(width):
        for dc in range(width):
            rr, cc = r0 + dr, c0 + dc
            wgt = es_kernel(rr - row, width, SPLAT_BETA) * es_kernel(cc - col, width, SPLAT_BETA)
            ok = (rr >= 0) & (rr < geo.shape[0]) & (cc >= 0) & (cc < geo.shape[1])
            np.add.at(out, (rr[ok], cc[ok]), (res * wgt)[ok])
    return out


def test_splat_matches_a_numpy_brute_force_at_oblique_views() -> None:
    rng = np.random.default_rng(4)
    data = (rng.random((22, 18, 15)) * 400 - 50).astype(np.float32)
    direction = view_from_angles(20.0, 35.0)  # an oblique, anisotropic grid
    vol = Volume(data, spacing=(0.8, 1.1, 2.0), origin=(5.0, -3.0, 7.0), direction=direction)
    r = FourierRenderer(vol, n_spectra=3, band_budget=900, image_size=48, band_min_gain=0.0)
    for tf in (TransferFunction.threshold(150.0), TransferFunction("window", 60.0, 250.0, soft=15.0)):
        assert r.exact_bins(tf)
        for rot in (view_from_angles(33.0, -12.0), named_view("left")):
            geo = r.geometry(rot)
            coeffs = r.coefficients(tf)
            out = np.zeros(geo.shape, np.float32)
            n = r._correct_edges(out, geo, tf, coeffs)
            assert n > 0
            ref = _numpy_splat(r, geo, tf, coeffs)
            np.testing.assert_allclose(out, ref, rtol=0, atol=1e-5 * np.abs(ref).max())
            assert np.abs(ref).max() > 0


def _band_limited(res: np.ndarray, row: np.ndarray, col: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Exact Fourier sums: the points band-limited to the pixel grid (an even axis's +-n/2 weighted 1/2 each)."""

    def axis(n: int, y: np.ndarray) -> np.ndarray:  # (pixels, points)
        k = np.arange(-(n // 2), n // 2 + 1)
        w = np.ones(k.size)
        if n % 2 == 0:
            w[0] = w[-1] = 0.5
        return (w * np.exp(2j * np.pi * k * (np.arange(n)[:, None, None] - y[None, :, None]) / n)).sum(-1).real / n

    return np.einsum("rp,cp,p->rc", axis(shape[0], row), axis(shape[1], col), res)


@pytest.mark.parametrize("size", [40, 41])
def test_the_edge_splat_is_the_points_band_limited_to_the_pixel_grid(size) -> None:
    """A dragged frame's exact edges are the band voxels' residual band-limited to the pixel grid, as the slices
    hold every other voxel (the bilinear splat on the pixels is 44 % off it here; issue 14), even and odd sizes."""
    rng = np.random.default_rng(5)
    data = (rng.random((22, 18, 15)) * 400 - 50).astype(np.float32)
    vol = Volume(data, spacing=(0.8, 1.1, 2.0), origin=(5.0, -3.0, 7.0), direction=view_from_angles(20.0, 35.0))
    r = FourierRenderer(vol, n_spectra=3, band_budget=900, band_min_gain=0.0)
    tf = TransferFunction.threshold(150.0)
    rot = view_from_angles(33.0, -12.0)
    geo = r.geometry(rot, image_size=size)  # 1.0 and 0.95 mm pixels, not aligned with the 0.8-2 mm voxels
    assert r.working_geometry(geo) == geo
    coeffs = r.coefficients(tf)
    edges = r._edge_grid(geo.shape)
    edges.fine[...] = 0.0
    assert r._correct_edges(edges.fine, geo, tf, coeffs, oversample=SPLAT_OVERSAMPLE) > 0
    got = edges.to_pixels(geo.pixel_size / r.data_pixel_size(rot)).copy()
    ref = _band_limited(*_residual_points(r, geo, tf, coeffs), geo.shape)
    assert relative_error(got, ref) < 1e-3
    view = View(r, geo)  # and a dragged frame is the basis image plus that
    frame, plain = view.render(tf), view.render(tf, exact_edges=False)
    assert frame.timings["band_voxels"] > 0
    np.testing.assert_allclose(frame.image - plain.image, ref, rtol=0, atol=1e-3 * np.abs(ref).max())


def test_exact_edges_bring_a_bone_threshold_within_five_percent() -> None:
    """example_ct (3 mm CT) at 700 HU, front view: the basis alone errs by more than 10 %, exact edges stay
    within the issue's 5 %."""
    from fvr_core.io import load_volume
    from fvr_testdata import data_file

    vol = load_volume(data_file("totalsegmentator/example_ct.nii.gz"))
    tf = TransferFunction.threshold(700.0)
    rot = named_view("anterior")
    errors = {}
    for edges in (False, True):
        r = FourierRenderer(vol, exact_edges=edges)
        geo = aligned_geometry(vol, rot)
        frame = r.render(rot, tf, pixel_size=geo.pixel_size, image_size=geo.shape[0], centre=geo.centre)
        ref = exact_projection(vol, frame.geometry, classified(vol, tf, r.floor))
        errors[edges] = relative_error(frame.image, ref)
        estimate = r.error_estimate(rot, tf)["image_relative_error"]
        assert errors[edges] / 3 <= estimate <= 3 * errors[edges]
    assert errors[False] > 0.10 and errors[True] < 0.05, errors


def test_smoothing_is_the_widest_width_that_fits_the_budget() -> None:
    """Against a scan of every width on a fine grid: the bisection's answer fits, and a quarter bin wider
    would not (or it is s_max)."""
    rng = np.random.default_rng(2)
    counts = rng.integers(0, 400, 600)
    counts[250:270] = 6000
    bands = _bands(counts, budget=20_000)
    for centre in rng.uniform(-10, 610, 200):
        width = float(rng.choice([0.0, 0.0, 12.0]))
        s, bins = bands.smoothing(float(centre), width)
        lo, hi = centre - width / 2, centre + width / 2
        if bins is None:
            assert bands.count(bands.band_bins(lo, hi)) > 20_000
            continue
        assert bins == bands.band_bins(lo - K * s, hi + K * s) and bands.count(bins) <= 20_000
        wider = s + 0.25 * bands.step  # the count only grows with the width
        assert s == bands.s_max or bands.count(bands.band_bins(lo - K * wider, hi + K * wider)) > 20_000
    # far off the grid (the bin index once overflowed the integer): the end bins, as ValueGrid.bin says
    top = bands.n - 1
    assert bands.smoothing(1e20)[1] == (top, top) == bands.band_bins(1e20, 1e20)
    assert bands.smoothing(-1e20)[1] == (0, 0) == bands.band_bins(-1e20, -1e20)


def test_smoothed_hard_edges_are_the_erf_steps() -> None:
    from scipy.special import erf

    counts = np.full(1000, 10)
    bands = _bands(counts, budget=100_000)
    v = bands.values
    for tf in (
        TransferFunction.threshold(300.2),
        TransferFunction("below", 300.0),
        TransferFunction("window", 200.0, 600.0),
    ):
        const, edges = bands.edges(tf)
        ref = np.full(v.shape, const)
        for e in edges:
            ref += e.sign * 0.5 * (1.0 + erf((v - e.centre) / (e.s * np.sqrt(2.0))))
        np.testing.assert_allclose(bands.smoothed_weight(tf), ref, rtol=0, atol=1e-15)
    # no smoothing: the hard step, v == centre kept (above) or not (a window's top edge)
    np.testing.assert_array_equal(smoothed_ramp(v, 300.0, 0.0, 0.0), (v >= 300.0).astype(float))
    np.testing.assert_array_equal(smoothed_ramp(v, 300.0, 0.0, 0.0, high=True), (v > 300.0).astype(float))


def test_bands_are_corrected_only_where_they_hold_enough_of_the_mass() -> None:
    """The rule: exact edges engage when the residual x |w - w_t| in their bands exceeds band_min_gain of the
    classified mass x w (computed here with numpy from the renderer's own bins and fit)."""
    data = (np.random.default_rng(3).random((20, 18, 16)) * 300).astype(np.int16)
    vol = Volume(data)
    probe = FourierRenderer(vol, n_spectra=3, band_budget=800, band_min_gain=0.0)
    v = probe.grid.values
    counts = probe._buckets.counts
    x = np.maximum(v - probe.floor, 0.0) * counts
    for tf in (
        TransferFunction.threshold(150.0),
        TransferFunction("window", 60.0, 250.0, soft=15.0),
        TransferFunction("below", 90.0),
        TransferFunction("window", 100.0, 201.0),
    ):  # v == hi is kept
        runs = probe.exact_bins(tf)
        assert runs
        wt = np.real(probe.basis.functions @ probe.basis.coefficients(tf))
        held = sum(np.dot(x[a : b + 1], np.abs(tf.weight(v[a : b + 1]) - wt[a : b + 1])) for a, b in runs)
        mass = np.dot(x, tf.weight(v))
        share = held / mass
        assert 0 < share < 1
        compiled = _kernels.band_gain(
            x,
            v,
            probe.basis.functions,
            probe.basis.coefficients(tf),
            np.array(runs, dtype=np.int64),
            _kernels.MODES[tf.mode],
            tf.lo,
            tf.hi if tf.hi is not None else 0.0,
            tf.soft,
        )
        np.testing.assert_allclose(compiled, (held, mass), rtol=1e-12)
        below = FourierRenderer(vol, basis=probe.basis, n_spectra=3, band_budget=800, band_min_gain=0.9 * share)
        above = FourierRenderer(vol, basis=probe.basis, n_spectra=3, band_budget=800, band_min_gain=1.1 * share)
        assert below.exact_bins(tf) == runs and above.exact_bins(tf) == []
        frame = above.render(named_view("anterior"), tf)
        assert frame.timings["band_voxels"] == 0
    with pytest.raises(ValueError, match="band_min_gain"):
        FourierRenderer(vol, n_spectra=3, band_min_gain=-0.1)
