"""The ES kernel's fast tap weights and the slice gather against a brute-force tap sum."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import _kernels
from fvr_core._es import es_beta, es_horner, es_kernel
from fvr_core.spectra import spectra_from_grid


@pytest.mark.parametrize("width", [4, 6, 8])
@pytest.mark.parametrize("sigma", [1.25, 1.3, 2.0])
def test_horner_weights_match_the_kernel(width, sigma):
    """phi(z) = P(sqrt(1 - (2z/w)^2)) within 1e-9 of the exact ES kernel over its whole support."""
    beta = es_beta(width, sigma)
    coef = es_horner(beta)
    z = np.random.default_rng(0).uniform(-width / 2, width / 2, 20000)
    q = np.sqrt(np.maximum(1.0 - (2.0 * z / width) ** 2, 0.0))
    approx = np.polyval(coef, q)
    assert np.abs(approx - es_kernel(z, width, beta)).max() <= 1e-9


def _brute_force(spec: np.ndarray, width: int, beta: float, g: np.ndarray) -> np.ndarray:
    """sum over the width^3 taps around grid point g of phi(g - tap) * spec[tap mod P] (float64)."""
    p = np.asarray(spec.shape[:3])
    low = np.floor(g - width / 2.0).astype(int) + 1
    taps = [low[ax] + np.arange(width) for ax in range(3)]
    wts = [es_kernel(g[ax] - taps[ax], width, beta) for ax in range(3)]
    block = spec[np.ix_(taps[0] % p[0], taps[1] % p[1], taps[2] % p[2])].astype(np.complex128)
    return np.einsum("a,b,c,abcm->m", *wts, block)


@pytest.mark.parametrize("storage", ["float32", "int16"])
@pytest.mark.parametrize("width", [4, 5, 6])
@pytest.mark.parametrize("shape", [(20, 18, 22, 3), (21, 17, 19, 2)])
def test_gather_equals_brute_force_tap_sum(width, storage, shape):
    """Random points, and points whose taps wrap around the grid in z, in x and y, and at the half-period edge,
    on even and odd grids; int16 cells within their quantisation step."""
    rng = np.random.default_rng(width)
    spec = (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(np.complex64)
    p = np.asarray(shape[:3], dtype=float)
    beta = es_beta(width, 1.3)
    pts = [rng.uniform(-0.5, 0.5, 3) * p for _ in range(60)]
    pts += [np.array([3.3, -2.1, z]) for z in (-p[2] / 2, -9.8, 9.6, p[2] / 2 - 0.1, 0.0)]  # z taps wrap
    pts += [np.array([x, y, 5.5]) for x, y in ((-0.3, 7.1), (0.6, -0.8), (-p[0] / 2 + 0.1, p[1] / 2 - 0.1))]
    pts += [p / 2, -p / 2]
    kappa = np.array(pts) / p
    out = spectra_from_grid(spec, width, beta, storage).gather(kappa)
    ref = np.array([_brute_force(spec, width, beta, g) for g in pts]).T
    err = np.abs(out - ref).max() / np.abs(ref).max()
    assert err < (1e-5 if storage == "float32" else 2e-4), err


def test_half_spectrum_of_a_real_volume_equals_its_full_spectrum():
    """The Hermitian half (gx >= 0 stored, gx < 0 read as the conjugate at -g) samples like the full one."""
    from fvr_core.spectra import ColumnLayout, VolumeBox, build_half_spectrum, build_spectra

    rng = np.random.default_rng(2)
    for shape in ((20, 17, 14), (19, 16, 15)):
        data = rng.random(shape).astype(np.float32)
        grid = tuple(int(n * 1.4) + 1 for n in shape)
        beta = es_beta(6, 1.4)
        box = VolumeBox.make(data, (0, 0, 0), shape, grid, 6, beta)
        full = build_spectra(
            box, np.ones((4, 1), np.complex64), 0.0, 1.0, -1.0, ColumnLayout.make(grid, 6), "float32", beta
        )
        half = build_half_spectrum(box, (0, -1.0, 0.0, 0.0), -1.0, ColumnLayout.make(grid, 6, half=True), beta)
        kappa = rng.uniform(-0.5, 0.5, (300, 3))
        a, b = full.gather(kappa), half.gather(kappa)
        assert np.abs(a - b).max() <= 1e-5 * np.abs(a).max()


def test_weighted_sum_equals_the_real_part_of_the_weighted_images():
    """Non-square images, terms of mixed size and sign that cancel: float32 sums stay within a few rounding
    errors of the largest term (the images themselves carry that much from their float32 FFT)."""
    rng = np.random.default_rng(11)
    shape = (7, 33, 50)
    images = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) * np.logspace(0, 3, 7)[:, None, None]
    images = images.astype(np.complex64)
    gamma = rng.normal(size=7) + 1j * rng.normal(size=7)
    out = np.full(shape[1:], np.nan, np.float32)
    _kernels.weighted_sum(images, gamma, out)
    ref = np.real(np.tensordot(gamma, images.astype(np.complex128), axes=1))
    largest = np.abs(gamma[:, None, None] * images).max()
    assert np.abs(out - ref).max() < 2 * 14 * np.finfo(np.float32).eps * largest
    assert np.abs(ref).max() > 10 * 2 * 14 * np.finfo(np.float32).eps * largest  # the bound means something


@pytest.mark.parametrize("width", [4, 5, 6, 7])
def test_weight_table_matches_the_kernel(width):
    """The slicers' tap weights (a table row per 1/4096 cell, interpolated) within 1e-6 of the ES kernel, and
    within 5 % of exp(-beta) in the last two rows before the support's edge, where the kernel falls like a
    square root (4.5e-7 at 6 taps)."""
    from fvr_core._spectra_kernels import TABLE_ROWS, weight_table

    beta = es_beta(width, 1.35)
    table = weight_table(width, beta)
    edge = np.linspace(1e-9, 2 / TABLE_ROWS, 500)
    u = np.concatenate([np.random.default_rng(width).random(50000), edge, 1 - edge])
    x = u * TABLE_ROWS
    q = np.minimum(x.astype(int), TABLE_ROWS - 1)
    approx = table[q] + (x - q)[:, None] * (table[q + 1] - table[q])
    err = np.abs(approx - es_kernel(u[:, None] + width / 2 - 1 - np.arange(width)[None, :], width, beta))
    inner = (u > 2 / TABLE_ROWS) & (u < 1 - 2 / TABLE_ROWS)
    assert err[inner].max() <= 1e-6
    assert err.max() <= 0.05 * np.exp(-beta)


def test_packed_weighted_sum_is_within_half_a_step_of_each_image_row():
    """The int16 images of a view (real and imaginary parts, a step per image row) weighted like the complex64
    ones: each pixel within sum_m |gamma_m| step_m,row / 2 per part (plus float32 rounding) of the exact sum."""
    rng = np.random.default_rng(12)
    shape = (7, 33, 50)
    images = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) * np.logspace(0, 3, 7)[:, None, None]
    images = images.astype(np.complex64)
    gamma = rng.normal(size=7) + 1j * rng.normal(size=7)
    packed = np.empty((7, 2, 33, 50), np.int16)
    steps = np.empty((7, 33), np.float32)
    _kernels.pack_images(images, packed, steps)
    out = np.full(shape[1:], np.nan, np.float32)
    _kernels.weighted_sum_packed(packed, steps, gamma, out)
    ref = np.real(np.tensordot(gamma, images.astype(np.complex128), axes=1))
    step_bound = 0.5 * ((np.abs(gamma.real) + np.abs(gamma.imag))[:, None] * steps).sum(axis=0)[:, None]
    largest = np.abs(gamma[:, None, None] * images).max()
    assert np.all(np.abs(out - ref) <= step_bound + 2 * 14 * np.finfo(np.float32).eps * largest)
    peaks = np.abs(images.view(np.float32)).reshape(7, 33, 100).max(axis=2)
    assert np.abs(steps * 32767 - peaks).max() <= 1e-3 * np.abs(images).max()
