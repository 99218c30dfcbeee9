"""FourierRenderer against brute force: direct sums, exact DFTs and analytic projections."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view, view_from_angles
from fvr_core.renderer import NotEnoughMemoryError, PreprocessCancelled


def _applied_weight(r: FourierRenderer, frame, data: np.ndarray) -> np.ndarray:
    """Per voxel, the weight the frame applies: the basis's w_t, and the exact w for voxels in exact bands."""
    wt = r.grid.interpolate(r.basis.effective_weight(frame.coefficients), data)
    bins = r.grid.bin(data)
    for a, b in r.exact_bins(frame.transfer):
        exact = (bins >= a) & (bins <= b)
        wt[exact] = frame.transfer.weight(data[exact])
    return wt


def _direct_anterior(r: FourierRenderer, frame, data: np.ndarray, spacing_j: float) -> np.ndarray:
    """The anterior view (rays along +j) of x * (the weight the frame applies) on the frame's pixel grid."""
    g = np.maximum(data.astype(float) - r.floor, 0.0) * _applied_weight(r, frame, data)
    proj = g.sum(axis=1) * spacing_j  # (i, k)
    rows, cols = frame.image.shape
    ni, nk = proj.shape
    out = np.zeros((rows, cols))
    # pixel c at (c - (cols-1)/2) mm right (+i); pixel r at (r - (rows-1)/2) mm down (-k)
    c0 = (cols - 1) / 2 - (ni - 1) / 2
    r0 = (rows - 1) / 2 + (nk - 1) / 2
    assert c0 == int(c0) and r0 == int(r0)
    for k in range(nk):
        out[int(r0) - k, int(c0) : int(c0) + ni] = proj[:, k]
    return out


@pytest.mark.parametrize("shape", [(24, 20, 16), (23, 19, 17), (24, 20, 2), (23, 3, 17)])
@pytest.mark.parametrize("dtype", [np.float32, np.int16, np.uint8])
@pytest.mark.parametrize("basis,band_budget", [("svd", 1500), ("svd", 0), ("fourier", 0)])
def test_axis_view_equals_direct_sum(shape, dtype, basis, band_budget):
    """Exact edges with a budget below the voxel count (some bands corrected, some edges too crowded), with no
    band at all, and the Fourier basis (never banded). Thin volumes (2 or 3 slices: a padded axis shorter than
    the kernel once made the slice read outside the spectra) too."""
    rng = np.random.default_rng(1)
    data = (rng.random(shape) * 200).astype(dtype)
    vol = Volume(data, spacing=(1.0, 2.0, 1.0))
    # band_min_gain 0: the bands are corrected wherever there are any (the rule itself: test_bands.py)
    r = FourierRenderer(vol, basis=basis, n_spectra=4, band_budget=band_budget, band_min_gain=0.0)
    size = 40 if shape[0] % 2 == 0 else 41  # keeps pixel and voxel centres aligned
    for tf in (
        TransferFunction("above", 50.0),
        TransferFunction("below", 120.0, soft=10.0),
        TransferFunction("window", 40.0, 150.0),
    ):
        frame = r.render(named_view("anterior"), tf, pixel_size=1.0, image_size=size)
        ref = _direct_anterior(r, frame, data, 2.0)
        err = np.linalg.norm(frame.image - ref) / np.linalg.norm(ref)
        assert err < 1e-3, (tf, err)
        assert (frame.timings["band_voxels"] > 0) == bool(r.exact_bins(tf))
        if basis == "svd" and band_budget > 0 and tf.mode == "above":
            assert 0 < frame.timings["band_voxels"] <= band_budget


def test_real_volume_axis_view(request):
    import nibabel as nib

    from fvr_testdata import data_file

    path = data_file("open_scivis/engine.nii.gz")
    data = np.asanyarray(nib.load(str(path)).dataobj)[96:160, 96:160, 32:96].copy()
    vol = Volume(data)
    r = FourierRenderer(vol, n_spectra=9)
    tf = TransferFunction.threshold(80.0)
    frame = r.render(named_view("anterior"), tf, pixel_size=1.0, image_size=96)
    ref = _direct_anterior(r, frame, data, 1.0)
    assert np.linalg.norm(frame.image - ref) / np.linalg.norm(ref) < 1e-3


@pytest.mark.parametrize("storage", ["int16", "float32"])
@pytest.mark.parametrize(
    "seed, shape", [(0, (32, 30, 28)), (1, (32, 30, 28)), (2, (32, 30, 28)), (3, (16, 3, 2)), (4, (17, 19, 23))]
)
def test_slice_interpolation_matches_exact_dft(seed, shape, storage):
    """Final-quality slice samples are within 1e-3 (relative L2) of the exact DFT at random in-band points
    (white noise: the flattest spectrum, the hardest case for the interpolation), also for thin and odd-sized
    volumes, in every storage of the M spectra and in a refined transfer function's exact spectrum."""
    rng = np.random.default_rng(seed)
    data = rng.random(shape).astype(np.float32)
    r = FourierRenderer(Volume(data), basis="fourier", n_spectra=1, floor=0.0, storage=storage)
    assert r.box_shape == shape and math.isinf(r.band_limit)  # white noise: every voxel above the floor
    kappa = rng.uniform(-0.5, 0.5, (400, 3))
    n = np.indices(shape).reshape(3, -1).T - np.asarray(shape) // 2
    exact = np.exp(-2j * np.pi * (kappa @ n.T)) @ data.ravel().astype(float)
    got = r.spectra.gather(kappa)[0]
    assert np.linalg.norm(got - exact) / np.linalg.norm(exact) < 1e-3
    r.refine(TransferFunction("above", 0.5))
    classified = (data * (data >= 0.5)).ravel().astype(float)
    exact = np.exp(-2j * np.pi * (kappa @ n.T)) @ classified
    got = r._exact.gather(kappa)[0]
    assert np.linalg.norm(got - exact) / np.linalg.norm(exact) < 1e-3


@pytest.mark.parametrize("storage", ["int16", "float32"])
def test_every_one_of_the_m_spectra_matches_its_exact_dft(storage):
    """With M = 9 SVD spectra of very different size sharing each column's int16 step, each spectrum on its
    own stays within 1e-3 (relative L2) of the exact DFT of its basis volume x(v) c_m(v)."""
    rng = np.random.default_rng(5)
    shape = (26, 24, 20)
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    blob = 900 * np.exp(-((ii - 0.2) ** 2 + jj**2 + (kk + 0.1) ** 2) / 0.2) + rng.normal(0, 40, shape)
    data = np.clip(np.round(blob), 0, 1200).astype(np.int16)
    r = FourierRenderer(Volume(data), n_spectra=9, floor=-1.0, storage=storage, exact_edges=False)
    assert r.box_shape == shape
    idx = np.rint((data.astype(float) - r.grid.start) / r.grid.step).astype(int)
    x = np.maximum(data.astype(float) - r.floor, 0.0)
    kappa = rng.uniform(-0.5, 0.5, (300, 3))
    n = np.indices(shape).reshape(3, -1).T - np.asarray(shape) // 2
    dft = np.exp(-2j * np.pi * (kappa @ n.T))
    got = r.spectra.gather(kappa)
    errors = []
    for m in range(9):
        exact = dft @ (x * r.basis.functions[idx, m]).ravel()
        errors.append(np.linalg.norm(got[m] - exact) / np.linalg.norm(exact))
    assert max(errors) < 1e-3, np.round(errors, 6)


@pytest.mark.parametrize("band", [0.5, 0.6])
def test_band_limited_spectra_match_exact_dft_inside_the_band(band):
    """Spectra kept only in a sphere (the memory fallback) are exact inside it and zero outside."""
    rng = np.random.default_rng(11)
    data = rng.random((30, 26, 22)).astype(np.float32)
    r = FourierRenderer(Volume(data), basis="fourier", n_spectra=1, floor=0.0, band=band)
    assert r.band_limit == band
    kappa = rng.normal(size=(400, 3))
    kappa *= band * rng.uniform(0, 1, (400, 1)) ** (1 / 3) / np.linalg.norm(kappa, axis=1, keepdims=True)
    kappa = kappa[np.all(np.abs(kappa) <= 0.5, axis=1)]
    n = np.indices(data.shape).reshape(3, -1).T - np.asarray(data.shape) // 2
    exact = np.exp(-2j * np.pi * (kappa @ n.T)) @ data.ravel().astype(float)
    assert np.linalg.norm(r.spectra.gather(kappa)[0] - exact) / np.linalg.norm(exact) < 1e-3
    full = FourierRenderer(Volume(data), basis="fourier", n_spectra=1, floor=0.0)
    assert r.spectra.layout.n_cells < full.spectra.layout.n_cells


def _gaussians(rng, n, centre, radius):
    return [(rng.uniform(0.5, 2.0), centre + rng.uniform(-radius, radius, 3), rng.uniform(3.5, 5.5)) for _ in range(n)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gaussian_phantom_matches_analytic_projection(seed):
    """Arbitrary rotation, anisotropic spacing, oblique direction, non-cubic shape: analytic line integrals."""
    rng = np.random.default_rng(seed)
    shape = (48, 40, 30)
    spacing = (1.2, 1.5, 2.4)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    direction = q if np.linalg.det(q) > 0 else -q
    vol0 = Volume(np.zeros(shape, np.float32), spacing, (10.0, -20.0, 5.0), direction)
    blobs = _gaussians(rng, 4, vol0.center, 5.0)  # 4 sigma inside the box: no truncation
    ijk = np.indices(shape).reshape(3, -1).T
    world = vol0.world_from_index(ijk)
    data = np.zeros(len(world))
    for a, mu, s in blobs:
        data += a * np.exp(-np.sum((world - mu) ** 2, axis=1) / (2 * s * s))
    vol = vol0.replace(data=data.reshape(shape).astype(np.float32))
    r = FourierRenderer(vol, basis="fourier", n_spectra=1, floor=0.0)
    for _ in range(2):
        rot = view_from_angles(rng.uniform(-180, 180), rng.uniform(-80, 80))
        frame = r.render(rot, TransferFunction("above", -1.0), image_size=96)
        geo = frame.geometry
        pix = geo.pixel_centres()
        ref = np.zeros(geo.shape)
        d = geo.view_direction
        for a, mu, s in blobs:
            off = pix - mu
            perp = off - (off @ d)[..., None] * d
            ref += a * np.sqrt(2 * np.pi) * s * np.exp(-np.sum(perp**2, axis=-1) / (2 * s * s))
        err = np.linalg.norm(frame.image - ref) / np.linalg.norm(ref)
        assert err < 1e-3, err


def test_transfer_change_reuses_view():
    data = np.random.default_rng(3).random((20, 20, 20)).astype(np.float32)
    r = FourierRenderer(Volume(data), n_spectra=3)
    rot = view_from_angles(20, 10)
    f1 = r.render(rot, TransferFunction.threshold(0.2))
    f2 = r.render(rot, TransferFunction.threshold(0.6))
    assert f1.resliced and not f2.resliced
    assert f2.image.sum() < f1.image.sum()  # a higher threshold keeps less
    f3 = r.render(view_from_angles(25, 10), TransferFunction.threshold(0.6))
    assert f3.resliced


def test_geometry_is_remembered_but_follows_every_argument():
    """A drag asks for the same view's geometry every frame; the remembered answer must not go stale."""
    r = FourierRenderer(Volume(np.random.default_rng(2).random((16, 12, 10)).astype(np.float32)), n_spectra=2)
    rot = view_from_angles(30, 15)
    g = r.geometry(rot)
    assert r.geometry(rot.copy()) is g
    with pytest.raises(ValueError):  # frames share it: its arrays are read-only
        g.rotation[0, 0] = 2.0
    rot[0, 0] += 0.5  # the caller's array changed in place: no longer the remembered view (nor a rotation)
    with pytest.raises(ValueError, match="orthonormal"):
        r.geometry(rot)
    assert r.geometry(view_from_angles(30, 15), "preview").shape[0] < g.shape[0]
    r.image_size = 2 * r.image_size
    assert r.geometry(view_from_angles(30, 15)).shape[0] == 2 * g.shape[0]
    assert r.geometry(view_from_angles(30, 15), centre=g.centre + 1.0).centre[0] == g.centre[0] + 1.0


@pytest.mark.parametrize("band_budget", [0, 3000])
def test_first_frame_of_a_view_equals_its_later_frames(band_budget):
    """A view's first frame is one FFT of the weighted slices, later ones weight the images P_m."""
    data = np.random.default_rng(5).random((20, 18, 22)).astype(np.float32)
    r = FourierRenderer(Volume(data), n_spectra=4, band_budget=band_budget, band_min_gain=0.0)
    rot = view_from_angles(35, -20)
    tau = TransferFunction.threshold(0.4)
    first = r.render(rot, tau)
    r.render(rot, TransferFunction.threshold(0.7))
    again = r.render(rot, tau)
    assert first.resliced and not again.resliced
    # later frames weight the images packed as int16 (``_kernels.pack_images``): within half a step of each
    # image row, weighted by |gamma|, plus float32 rounding
    g = np.abs(tau_gamma := r.coefficients(tau))
    bound = 0.5 * np.sqrt(2) * (g[:, None] * r._packed_steps).sum(axis=0)[:, None] + 1e-5 * np.abs(first.image).max()
    assert np.all(np.abs(again.image - first.image) <= bound)
    assert bound.max() < 1e-3 * np.abs(first.image).max() and tau_gamma.shape == (4,)
    assert "fft_ms" in first.timings and "fft_ms" in again.timings
    assert (first.timings["band_voxels"] > 0) == (band_budget > 0)
    if band_budget == 0:
        images, _ = r.view_images(rot)
        by_hand = np.real(np.tensordot(r.coefficients(tau), images, axes=1))
        assert np.abs(by_hand - first.image).max() < 1e-5 * np.abs(first.image).max()


def test_preview_is_half_size_and_resolution_independent_values():
    data = np.random.default_rng(4).random((24, 24, 24)).astype(np.float32)
    r = FourierRenderer(Volume(data, spacing=(0.5, 0.5, 0.5)), basis="fourier", n_spectra=1, image_size=64)
    tf = TransferFunction.threshold(0.0)
    fin = r.render(named_view("left"), tf, "final")
    pre = r.render(named_view("left"), tf, "preview")
    assert pre.image.shape == (32, 32) and fin.image.shape == (64, 64)
    # line integrals in value x mm: the total (integral over the image area) does not depend on pixel size
    tot_f = fin.image.sum() * fin.geometry.pixel_size**2
    tot_p = pre.image.sum() * pre.geometry.pixel_size**2
    assert abs(tot_f - tot_p) / tot_f < 1e-3
    expected = data.sum() * 0.5**3  # the integral of the volume in value x mm^3 (floor = min ~ 0)
    assert abs(tot_f - (data - r.floor).sum() * 0.125) / expected < 1e-3


def test_memory_check_refuses_with_advice_that_fits():
    """Too little memory even for the Nyquist sphere: the message names choices that fit, each with its size."""
    from fvr_core.renderer import plan_memory

    data = np.random.default_rng(2).random((40, 40, 40)).astype(np.float32)
    sphere9 = plan_memory((40, 40, 40), 9, band=0.5).peak
    sphere3 = plan_memory((40, 40, 40), 3, band=0.5).peak
    limit = (sphere9 + sphere3) // 2
    with pytest.raises(
        NotEnoughMemoryError,
        match=r"needs .* GiB .* choose fewer terms \(--terms \d: \d spectra, "
        r".* GiB\); downsample by 2 \(.* GiB\)",
    ) as info:
        FourierRenderer(Volume(data, name="big"), basis="fourier", n_spectra=9, max_bytes=limit)
    k = int(str(info.value).split("spectra,")[0].split(": ")[-1])
    r = FourierRenderer(Volume(data), basis="fourier", n_spectra=k, max_bytes=limit)  # the advice fits
    assert r.memory_plan.peak <= limit


def test_a_volume_too_large_for_the_cube_gets_the_largest_sphere_that_fits():
    from fvr_core.renderer import BAND_CHOICES, plan_memory

    data = np.random.default_rng(3).random((40, 36, 30)).astype(np.float32)
    full = plan_memory(data.shape, 2, band=math.inf).peak
    r = FourierRenderer(Volume(data), basis="fourier", n_spectra=2, max_bytes=full - 1)
    assert r.band_limit in BAND_CHOICES and r.memory_plan.peak <= full - 1
    frame = r.render(view_from_angles(20, 10), TransferFunction("above", -1.0))
    assert np.isfinite(frame.image).all()


def test_cancel_and_progress():
    data = np.random.default_rng(5).random((30, 30, 30)).astype(np.float32)
    seen = []
    with pytest.raises(PreprocessCancelled):
        FourierRenderer(Volume(data), progress=lambda f, m: seen.append(f), cancel=lambda: len(seen) > 3)
    seen.clear()
    FourierRenderer(Volume(data), progress=lambda f, m: seen.append(f))
    assert seen[-1] == 1.0 and all(b >= a for a, b in zip(seen, seen[1:]))


def test_cancel_is_seen_before_the_value_analysis_and_the_voxel_grouping():
    """A cancel during the first phases (seconds each on a large CT) used to wait for the first FFT block."""
    data = np.random.default_rng(6).random((30, 30, 30)).astype(np.float32)
    for phase in ("analysing values", "grouping voxels by value"):
        seen: list[str] = []
        with pytest.raises(PreprocessCancelled):
            FourierRenderer(
                Volume(data),
                progress=lambda f, m, seen=seen: seen.append(m),
                cancel=lambda seen=seen, phase=phase: phase in seen,
            )
        assert seen[-1] == phase  # stopped in that phase: nothing after it was reported


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(n_spectra=0), "n_spectra"),
        (dict(sigma=0.5), "sigma"),
        (dict(kernel_width=1), "kernel_width"),
        (dict(floor=float("nan")), "floor must be a finite"),
    ],
)
def test_bad_arguments(bad, match):
    with pytest.raises(ValueError, match=match):
        FourierRenderer(Volume(np.random.rand(8, 8, 8)), **bad)


def test_constant_and_nan_volumes_refused():
    with pytest.raises(ValueError, match="constant"):
        FourierRenderer(Volume(np.ones((8, 8, 8))))
    d = np.random.rand(8, 8, 8)
    d[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        FourierRenderer(Volume(d))
    # values the float32 spectra cannot sum (a float64 file of garbage): refused, not NaN images
    with pytest.raises(ValueError, match=r"values up to 1.1e\+303, beyond .* rescale"):
        FourierRenderer(Volume(1e303 + np.random.rand(8, 8, 8) * 1e302))


@pytest.mark.parametrize("spacing", [(1.0, 1e-30, 1.0), (1e300, 1.0, 1.0), (1.0, 1.0, 2e6)])
def test_absurd_spacing_refused(spacing):
    # a header error (1e-30 mm) once ended in an IndexError deep in the error estimate
    with pytest.raises(ValueError, match=r"outside 1e-06..1e\+06 mm .* give the right spacing"):
        Volume(np.random.rand(4, 4, 4), spacing=spacing)
    Volume(np.random.rand(4, 4, 4), spacing=(1e-6, 1e6, 1.0))  # microscopy to geology still open


def test_render_from_background_thread_while_reading():
    data = np.random.default_rng(6).random((20, 20, 20)).astype(np.float32)
    r = FourierRenderer(Volume(data), n_spectra=2)
    frames, errors = [], []

    def work():
        try:
            for i in range(6):
                frames.append(r.render(view_from_angles(10 * i, 0), TransferFunction.threshold(0.1 * i)))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    th = threading.Thread(target=work)
    th.start()
    while th.is_alive():
        for f in list(frames):
            assert np.isfinite(f.image).all()
    th.join()
    assert not errors and len(frames) == 6
    assert len({id(f.image) for f in frames}) == 6  # every frame owns its image


def test_a_prebuilt_basis_with_exact_edges_renders_them():
    """A basis built by the caller (with its own exact edges) gets the same band correction as a named one."""
    data = (np.random.default_rng(8).random((20, 18, 16)) * 300).astype(np.int16)
    named = FourierRenderer(Volume(data), n_spectra=3, band_budget=800, band_min_gain=0.0)
    given = FourierRenderer(Volume(data), basis=named.basis, n_spectra=3, band_budget=800, band_min_gain=0.0)
    tf = TransferFunction.threshold(150.0)
    a = named.render(named_view("anterior"), tf)
    b = given.render(named_view("anterior"), tf)
    assert b.timings["band_voxels"] == a.timings["band_voxels"] > 0
    assert np.abs(b.image - a.image).max() <= 1e-6 * np.abs(a.image).max()


def test_refine_makes_the_settled_transfer_function_exact():
    rng = np.random.default_rng(7)
    data = (rng.random((24, 20, 16)) * 300).astype(np.int16)
    vol = Volume(data, spacing=(1.0, 2.0, 1.0))
    for basis, edges in (("svd", False), ("svd", True), ("fourier", False)):
        r = FourierRenderer(vol, basis=basis, n_spectra=3, exact_edges=edges, band_budget=500)
        tf = TransferFunction.threshold(150.0)
        rot = named_view("anterior")
        exact = np.maximum(data - r.floor, 0) * tf.weight(data)
        before = r.render(rot, tf, pixel_size=1.0, image_size=40)
        ref = _direct_anterior(r, before, data, 2.0)  # with w_t
        r.refine(tf)
        after = r.render(rot, tf, pixel_size=1.0, image_size=40)
        assert after.resliced  # the slot changed, so the view was sliced again
        # the refined image is the exact threshold projection
        ones = r.render(rot, TransferFunction("above", -1e9), pixel_size=1.0, image_size=40)
        proj = exact.sum(axis=1) * 2.0
        ref_exact = np.zeros_like(ref)
        ref_exact[27 - np.arange(16)[:, None], 8 + np.arange(24)[None, :]] = proj.T
        err_before = np.linalg.norm(before.image - ref_exact) / np.linalg.norm(ref_exact)
        err_after = np.linalg.norm(after.image - ref_exact) / np.linalg.norm(ref_exact)
        assert err_after < 1e-3 < err_before
        assert r.error_estimate(rot, tf)["refined"]
        est = r.error_estimate(rot, tf)
        # no truncation left; the readout keeps the slice interpolation's residual of the float32 spectrum
        assert est["truncation"] < 1e-9 and est["image_relative_error"] == pytest.approx(est["interpolation"])
        # other transfer functions are unaffected by the refinement slot
        other = TransferFunction.threshold(60.0)
        assert np.allclose(
            r.render(rot, other, pixel_size=1.0, image_size=40).image,
            _direct_anterior(r, r.render(rot, other, pixel_size=1.0, image_size=40), data, 2.0),
            rtol=0,
            atol=1e-3 * np.abs(ones.image).max(),
        )


def test_refine_cancel_keeps_previous_state():
    data = np.random.default_rng(8).random((20, 20, 20)).astype(np.float32)
    r = FourierRenderer(Volume(data), n_spectra=2)
    before = r.spectra.cells.copy()
    tf = TransferFunction.threshold(0.5)
    first = r.render(named_view("left"), tf)
    with pytest.raises(PreprocessCancelled):
        r.refine(tf, cancel=lambda: True)
    assert r.refined_transfer is None and np.array_equal(before, r.spectra.cells)
    again = r.render(named_view("left"), tf)  # the basis image, as before
    # the view's images survive the cancel: this frame reweights them (int16-packed, within 3e-5 of the first
    # frame's complex64 sum, see _kernels.weighted_sum_packed) instead of slicing again
    assert not again.resliced
    assert np.abs(again.image - first.image).max() <= 3e-5 * np.abs(first.image).max()


def test_nothing_kept_has_no_relative_error():
    """A threshold above every value (or an empty window) keeps nothing: the exact image is empty and the
    relative error undefined (NaN), not a reassuring 0 % or a leak-sized infinity."""
    data = np.zeros((12, 12, 12), np.int16)
    data[3:9, 3:9, 3:9] = 100
    data[5:7, 5:7, 5:7] = 200
    r = FourierRenderer(Volume(data), n_spectra=3, floor=0.0)
    rot = named_view("anterior")
    for tf, kept in (
        (TransferFunction.threshold(150.0), 8 * 200 / (8 * 200 + 208 * 100)),
        (TransferFunction.threshold(500.0), 0.0),
        (TransferFunction("window", 150.0, 150.0), 0.0),
        (TransferFunction("below", 50.0), 0.0),
    ):
        assert r.kept_fraction(tf) == pytest.approx(kept)
        est = r.error_estimate(rot, tf)
        assert est["kept_fraction"] == pytest.approx(kept)
        assert np.isnan(est["image_relative_error"]) == (kept == 0.0)


def test_remember_keeps_the_most_recent_answers():
    from fvr_core._recent import remember

    cache: dict = {}
    for k in range(12):
        cache = remember(cache, k, str(k), keep=4)
    assert list(cache) == [8, 9, 10, 11]
    again = remember(cache, 9, "nine", keep=4)  # asked again: the newest, its value replaced
    assert list(again) == [8, 10, 11, 9] and again[9] == "nine"
    assert list(cache) == [8, 9, 10, 11]  # a new dict: a reader of the old one never sees it change
    assert remember(again, 12, "12", keep=1) == {12: "12"}


def test_a_refined_view_is_exact_and_its_images_can_be_prepared_ahead():
    """A refined transfer function slices its own exact spectrum (the M images are not made); prepare_view
    makes them ahead, so the next threshold only reweights; an interrupted preparation keeps nothing."""
    data = (np.random.default_rng(9).random((22, 20, 18)) * 300).astype(np.int16)
    r = FourierRenderer(Volume(data), n_spectra=3)
    tf, other = TransferFunction.threshold(120.0), TransferFunction.threshold(200.0)
    r.refine(tf)
    rot = view_from_angles(25, -15)
    r.render(rot, tf)
    assert r.render(rot, other).resliced  # the exact frame made no images of the view
    rot2 = view_from_angles(60, 5)
    r.render(rot2, tf)
    assert not r.prepare_view(rot2, interrupt=lambda: True)
    assert r.render(rot2, other).resliced
    rot3 = view_from_angles(-40, 30)
    r.render(rot3, tf)
    assert r.prepare_view(rot3, interrupt=lambda: False)
    frame = r.render(rot3, other)
    assert not frame.resliced
    fresh = FourierRenderer(Volume(data), n_spectra=3).render(rot3, other)
    assert np.abs(frame.image - fresh.image).max() < 1e-3 * np.abs(fresh.image).max()


def test_memory_choices_are_structured_and_each_fits():
    """The viewer offers the error's choices as buttons: each names its change and fits the limit."""
    from fvr_core.renderer import plan_memory

    data = (np.random.default_rng(4).random((48, 44, 40)) * 1000).astype(np.int16)
    limit = (
        plan_memory((48, 44, 40), 9, band=0.5, grouped_voxels=data.size).peak
        + plan_memory((48, 44, 40), 2, band=0.5).peak
    ) // 2
    with pytest.raises(NotEnoughMemoryError) as info:
        FourierRenderer(Volume(data), n_spectra=9, max_bytes=limit)
    choices = info.value.choices
    assert {"n_spectra", "downsample"} <= {k for c in choices for k in c.changes}
    for c in choices:
        assert c.nbytes <= limit and c.label in str(info.value)
        if "n_spectra" in c.changes or "exact_edges" in c.changes:
            FourierRenderer(
                Volume(data),
                n_spectra=c.changes.get("n_spectra", 9),
                max_bytes=limit,
                exact_edges=c.changes.get("exact_edges", True),
            )


def test_the_view_step_is_visible_and_renders_as_render() -> None:
    """Issue 16: build (FourierRenderer), set a view (renderer.view), render a transfer function (view.render)."""
    from fvr_core import View

    rng = np.random.default_rng(3)
    data = np.zeros((20, 18, 16), np.int16)
    data[5:15, 4:14, 3:13] = 200 + rng.integers(0, 100, (10, 10, 10))
    r = FourierRenderer(Volume(data), n_spectra=4, image_size=32, cache=None)
    rotation = view_from_angles(25.0, 10.0)
    view = r.view(rotation)
    assert isinstance(view, View) and view.geometry == r.geometry(rotation) and not view.prepared
    assert view.prepare() and view.prepared
    a = view.render(TransferFunction.threshold(150.0))
    b = view.render(TransferFunction.threshold(250.0))
    assert not a.resliced and not b.resliced  # prepared: each transfer function is a weighted sum
    assert a.geometry is view.geometry
    np.testing.assert_array_equal(b.image, r.render(rotation, TransferFunction.threshold(250.0)).image)
    other = r.view(named_view("left"))
    other.render(TransferFunction.threshold(150.0))
    assert not view.prepared and other.prepared  # the renderer keeps one view's slices
