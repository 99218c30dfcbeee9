"""The ES kernel's fast tap weights and the slice gather against a brute-force tap sum."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import _kernels
from fvr_core._es import es_beta, es_horner, es_kernel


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
    """sum over the width^3 taps around grid point g of phi(g - tap) * spec[tap] (float64), frequency
    (kx, ky, kz) stored at (kx mod Px, ky mod Py, (kz + Pz / 2) mod Pz)."""
    p = np.asarray(spec.shape[:3])
    low = np.floor(g - width / 2.0).astype(int) + 1
    taps = [low[ax] + np.arange(width) for ax in range(3)]
    wts = [es_kernel(g[ax] - taps[ax], width, beta) for ax in range(3)]
    block = spec[np.ix_(taps[0] % p[0], taps[1] % p[1], (taps[2] + p[2] // 2) % p[2])].astype(np.complex128)
    return np.einsum("a,b,c,abcm->m", *wts, block)


@pytest.mark.parametrize("width", [4, 5, 6])
def test_gather_equals_brute_force_tap_sum(width):
    """Random points, and points whose taps wrap around the grid in z (the kernel's slow path), in x and y,
    and at the half-period edge."""
    rng = np.random.default_rng(width)
    shape = (20, 18, 22, 3)
    spec = (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(np.complex64)
    p = np.asarray(shape[:3], dtype=float)
    beta = es_beta(width, 1.3)
    pts = [rng.uniform(-0.5, 0.5, 3) * p for _ in range(60)]
    pts += [np.array([3.3, -2.1, z]) for z in (-11.0, -9.8, 9.6, 10.9, 0.0)]  # z taps wrap (Nyquist edge)
    pts += [np.array([x, y, 5.5]) for x, y in ((-0.3, 7.1), (0.6, -0.8), (-9.9, 8.9))]  # x / y taps wrap
    pts += [p / 2, -p / 2]
    coords = np.array(pts)
    out = np.empty((shape[3], len(pts)), np.complex64)
    factors = np.exp(1j * rng.uniform(0, 2 * np.pi, len(pts))).astype(np.complex64)
    _kernels.gather(spec, width, beta, coords, factors, out)
    ref = np.array([_brute_force(spec, width, beta, g) for g in pts]).T * factors
    err = np.abs(out - ref).max() / np.abs(ref).max()
    assert err < 1e-5, err


@pytest.mark.parametrize("spec", [np.zeros((8, 8, 16, 2), np.complex64)[:, :, ::2],  # would be copied
                                  np.zeros((8, 8, 7, 2), np.complex64)])  # odd Z: no centre
def test_gather_refuses_spectra_in_another_layout(spec):
    with pytest.raises(ValueError, match="C-contiguous .* Z even"):
        _kernels.gather(spec, 4, es_beta(4, 1.3), np.zeros((1, 3)), np.ones(1, np.complex64),
                        np.empty((2, 1), np.complex64))


def test_weighted_sum_equals_the_real_part_of_the_weighted_images():
    """Non-square images, terms of mixed size and sign that cancel: float32 sums stay within a few rounding
    errors of the largest term (the images themselves carry that much from their float32 FFT)."""
    rng = np.random.default_rng(11)
    shape = (7, 33, 50)
    images = ((rng.normal(size=shape) + 1j * rng.normal(size=shape)) * np.logspace(0, 3, 7)[:, None, None])
    images = images.astype(np.complex64)
    gamma = rng.normal(size=7) + 1j * rng.normal(size=7)
    out = np.full(shape[1:], np.nan, np.float32)
    _kernels.weighted_sum(images, gamma, out)
    ref = np.real(np.tensordot(gamma, images.astype(np.complex128), axes=1))
    largest = np.abs(gamma[:, None, None] * images).max()
    assert np.abs(out - ref).max() < 2 * 14 * np.finfo(np.float32).eps * largest
    assert np.abs(ref).max() > 10 * 2 * 14 * np.finfo(np.float32).eps * largest  # the bound means something
