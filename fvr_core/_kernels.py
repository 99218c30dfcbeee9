"""Numba kernels for the hot loops: filling the padded basis volumes and gathering slices from the spectra.

Private: callers validate their arguments (see ``renderer.py``). Spectra are laid out as (X, Y, Z, M)
complex64, so one kernel tap reads the M values of all spectra from one or two cache lines.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_cache: dict[int, tuple] = {}


@nb.njit(parallel=True, fastmath=True, cache=True)
def fill_basis_volumes(data, i0, i1, out, lut, grid_start, grid_inv_step, floor,
                       corr_i, corr_j, corr_k, centre):  # pragma: no cover - compiled
    """out[(i - c_i) % Pi, (j - c_j) % Pj, (k - c_k) % Pk, m] = x(v) c_m(v) * corr_i corr_j corr_k.

    Only index slabs i0 <= i < i1 are filled (for progress and cancellation); lut is (n_grid, M) complex64
    and fills out[..., :M].
    """
    ni, nj, nk = data.shape
    pi_, pj, pk, _ = out.shape
    m_count = lut.shape[1]
    n_grid = lut.shape[0]
    for i in nb.prange(i0, i1):
        oi = (i - centre[0]) % pi_
        ci = corr_i[i]
        for j in range(nj):
            oj = (j - centre[1]) % pj
            cij = ci * corr_j[j]
            for k in range(nk):
                v = np.float64(data[i, j, k])
                x = v - floor
                ok = (k - centre[2]) % pk
                if x <= 0.0:
                    for m in range(m_count):
                        out[oi, oj, ok, m] = 0.0
                    continue
                pos = (v - grid_start) * grid_inv_step
                if pos < 0.0:
                    pos = 0.0
                idx = int(pos)
                if idx > n_grid - 2:
                    idx = n_grid - 2
                f = pos - idx
                if f > 1.0:
                    f = 1.0
                s = x * cij * corr_k[k]
                a = s * (1.0 - f)
                b = s * f
                for m in range(m_count):
                    out[oi, oj, ok, m] = a * lut[idx, m] + b * lut[idx + 1, m]


def _make_kernels(width: int):
    """The slice kernels specialised (unrolled) for an ES kernel of ``width`` taps per axis."""
    w = int(width)
    half = w / 2.0
    inv_half = 1.0 / half

    @nb.njit(inline="always", fastmath=True)
    def tap_sum(spec, gx, gy, gz, beta, wx, wy, wz, acc):  # pragma: no cover - compiled
        """acc[m] = sum over the w^3 taps around grid point (gx, gy, gz) of phi * spec[tap, m]."""
        px, py, pz, m_count = spec.shape
        lx = int(math.floor(gx - half)) + 1
        ly = int(math.floor(gy - half)) + 1
        lz = int(math.floor(gz - half)) + 1
        for t in range(w):
            z = (gx - (lx + t)) * inv_half
            wx[t] = math.exp(beta * (math.sqrt(max(1.0 - z * z, 0.0)) - 1.0))
            z = (gy - (ly + t)) * inv_half
            wy[t] = math.exp(beta * (math.sqrt(max(1.0 - z * z, 0.0)) - 1.0))
            z = (gz - (lz + t)) * inv_half
            wz[t] = math.exp(beta * (math.sqrt(max(1.0 - z * z, 0.0)) - 1.0))
        for m in range(m_count):
            acc[m] = 0.0
        # wrapped indices computed in the loops: precomputing them into small index arrays measured 1.7x
        # slower (119 against 68 ms per 256^2 view at 256^3 x 9 spectra)
        for a in range(w):
            ix = (lx + a) % px
            for b in range(w):
                iy = (ly + b) % py
                wab = wx[a] * wy[b]
                for cc in range(w):
                    iz = (lz + cc) % pz
                    wt = np.float32(wab * wz[cc])
                    for m in range(m_count):
                        acc[m] += wt * spec[ix, iy, iz, m]

    @nb.njit(parallel=True, fastmath=True, cache=True)
    def gather(spec, coords, factors, beta, out):  # pragma: no cover - compiled
        """out[m, p] = factors[p] * sum_taps phi * spec[tap, m] at grid coordinates coords[p] (3 floats)."""
        m_count = spec.shape[3]
        n = coords.shape[0]
        n_chunks = (n + 255) // 256
        for c in nb.prange(n_chunks):
            wx = np.empty(w)
            wy = np.empty(w)
            wz = np.empty(w)
            acc = np.empty(m_count, dtype=np.complex64)
            for p in range(c * 256, min(n, (c + 1) * 256)):
                tap_sum(spec, coords[p, 0], coords[p, 1], coords[p, 2], beta, wx, wy, wz, acc)
                f = factors[p]
                for m in range(m_count):
                    out[m, p] = acc[m] * f

    @nb.njit(parallel=True, fastmath=True, cache=True)
    def slice_view(spec, fr, fc, kr, kc, row_phase, col_phase, shift, scale, beta, out):  # pragma: no cover
        """The central slice of a view, in FFT order, straight into ``out`` (M, rows, cols) complex64.

        Pixel (r, c) has world frequency fr[r] * down + fc[c] * right; kr and kc are those axes in index
        frequency (cycles per index). Samples outside the volume's Nyquist cube are zero. Each sample is
        multiplied by scale * exp(-2 pi i (kappa . shift + row_phase[r] + col_phase[c])).
        """
        px, py, pz, m_count = spec.shape
        rows = fr.shape[0]
        cols = fc.shape[0]
        for r in nb.prange(rows):
            wx = np.empty(w)
            wy = np.empty(w)
            wz = np.empty(w)
            acc = np.empty(m_count, dtype=np.complex64)
            for c in range(cols):
                k0 = fr[r] * kr[0] + fc[c] * kc[0]
                k1 = fr[r] * kr[1] + fc[c] * kc[1]
                k2 = fr[r] * kr[2] + fc[c] * kc[2]
                lim = 0.5 + 1e-9
                if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim:
                    for m in range(m_count):
                        out[m, r, c] = 0.0
                    continue
                tap_sum(spec, k0 * px, k1 * py, k2 * pz, beta, wx, wy, wz, acc)
                ph = -2.0 * math.pi * (k0 * shift[0] + k1 * shift[1] + k2 * shift[2] + row_phase[r] + col_phase[c])
                f = np.complex64(scale * complex(math.cos(ph), math.sin(ph)))
                for m in range(m_count):
                    out[m, r, c] = acc[m] * f

    return gather, slice_view


def gather_kernel(width: int):
    """Point-list gather (any in-band points): ``gather(spec, coords, factors, beta, out)``."""
    if width not in _cache:
        _cache[width] = _make_kernels(width)
    return _cache[width][0]


def slice_kernel(width: int):
    """Whole-view slice kernel: ``slice_view(spec, fr, fc, kr, kc, row_phase, col_phase, shift, scale, beta, out)``."""
    if width not in _cache:
        _cache[width] = _make_kernels(width)
    return _cache[width][1]


@nb.njit(fastmath=True, cache=True)
def weighted_sum(images, gamma, out):  # pragma: no cover - compiled
    """out[r, c] = Re(sum_m gamma[m] * images[m, r, c]) (float32).

    Serial on purpose: it is well under a millisecond, and a parallel region on a busy machine waits for
    its slowest (descheduled) thread (measured: median 0.3 ms but 90th percentile 13 ms under load).
    """
    m_count, nr, nc = images.shape
    for r in range(nr):
        for c in range(nc):
            s = 0.0
            for m in range(m_count):
                z = images[m, r, c]
                s += gamma[m].real * z.real - gamma[m].imag * z.imag
            out[r, c] = s
