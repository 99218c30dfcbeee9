"""The exponential-of-semicircle (ES) interpolation kernel and its Fourier transform."""

from __future__ import annotations

import functools
import math

import numpy as np


def es_beta(width: int, sigma: float) -> float:
    """Shape parameter beta of the ES kernel for ``width`` taps at oversampling ``sigma``.

    FINUFFT's rule (2.30 w at sigma = 2, else 0.97 pi (1 - 1/(2 sigma)) w), lowered by 2 %: at sigma 1.25-1.4
    and w = 6 that minimises the RMS aliasing ratio over the band (measured: 4.4e-4 against 5.4e-4 at 1.25).
    """
    if abs(sigma - 2.0) < 1e-9:
        return 2.30 * width
    return 0.98 * 0.97 * math.pi * (1.0 - 1.0 / (2.0 * sigma)) * width


def es_kernel(z: np.ndarray, width: int, beta: float) -> np.ndarray:
    """phi(z) = exp(beta (sqrt(1 - (2z/w)^2) - 1)) for |z| < w/2, else 0; z in grid cells."""
    t = 2.0 * np.asarray(z, dtype=float) / width
    out = np.zeros_like(t)
    inside = np.abs(t) < 1.0
    out[inside] = np.exp(beta * (np.sqrt(1.0 - t[inside] ** 2) - 1.0))
    return out


def es_transform(nu: np.ndarray, width: int, beta: float, n_quad: int = 200) -> np.ndarray:
    """phi_hat(nu) = integral phi(z) cos(2 pi z nu) dz (nu in cycles per grid cell), by Gauss-Legendre quadrature."""
    x, wq = np.polynomial.legendre.leggauss(n_quad)
    z = x * (width / 2.0)
    wq = wq * (width / 2.0)
    phi = es_kernel(z, width, beta)
    nu = np.asarray(nu, dtype=float)
    return (wq * phi * np.cos(2.0 * np.pi * np.multiply.outer(nu, z))).sum(axis=-1)


@functools.lru_cache(maxsize=16)
def es_horner(beta: float, tol: float = 1e-9) -> np.ndarray:
    """Coefficients (highest power first) of a polynomial P with |P(q) - exp(beta (q - 1))| <= ``tol`` on
    [0, 1], so that phi(z) = P(sqrt(1 - (2z/w)^2)) costs a square root and a few multiply-adds, which
    vectorise, instead of an exponential, which does not (the slice kernel's tap weights).

    The lowest degree that reaches ``tol`` on a fine grid (17-20 for beta 9-14), from a Chebyshev fit.
    """
    q = np.linspace(0.0, 1.0, 4001)
    f = np.exp(beta * (q - 1.0))
    for degree in range(6, 40):
        fit = np.polynomial.chebyshev.Chebyshev.fit(q, f, degree, domain=[0.0, 1.0])
        coef = fit.convert(kind=np.polynomial.Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef
        if np.abs(np.polynomial.polynomial.polyval(q, coef) - f).max() <= 0.5 * tol:  # margin between nodes
            out = np.ascontiguousarray(coef[::-1], dtype=np.float64)
            out.setflags(write=False)  # shared by the cache
            return out
    raise ValueError(f"no polynomial of degree < 40 fits the ES kernel for beta = {beta} to {tol}")
