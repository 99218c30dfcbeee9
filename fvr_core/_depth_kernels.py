"""Numba kernel of the depth-cued slice: the central slice and its derivative along the view in one gather.

Each sample's w^3 taps are read once and summed twice: with the ES kernel's weights phi_x phi_y phi_z (the
slice) and with the derivative of the tensor product along u = A^T d in grid cells, (u_x P_x) phi'_x phi_y phi_z
+ (u_y P_y) phi_x phi'_y phi_z + (u_z P_z) phi_x phi_y phi'_z (the derivative of the interpolant along the
view). phi' is the slope of the linearly interpolated weight table (``_spectra_kernels.weight_table``), the
exact derivative of the kernel the slice itself applies. The phase exp(-2 pi i kappa . shift) contributes
-2 pi i (u . shift) times the sample (``fvr_core.depth``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._spectra_kernels import TILE, _phase_factors, _weights


@nb.njit(inline="always", fastmath=True)
def _weights_d(u, table, w, ww, wd, o):  # pragma: no cover - compiled
    """ww[o + t] = phi at tap t, exactly as the slice's ``_spectra_kernels._weights`` (its edge rule included),
    and wd[o + t] its slope per grid cell (of the same interpolated table row)."""
    _weights(u, table, w, ww, o)
    rows = table.shape[0] - 1
    q = int(u * rows)
    if q >= rows:
        q = rows - 1
    elif q < 0:
        q = 0
    a = table[q]
    b = table[q + 1]
    for t in range(w):
        wd[o + t] = (b[t] - a[t]) * rows


@nb.njit(inline="always", fastmath=True)
def _tap_sum_d(
    st, base, scale, hx, hy, gx, gy, gz, ux, uy, uz, w, n2, table, quant, ww, wd, acc, accd, res, resd
):  # pragma: no cover - compiled
    """res[m] = the interpolated spectrum m at grid point (gx, gy, gz), resd[m] its derivative along the
    grid direction (ux, uy, uz) (grid cells per unit of the caller's parameter)."""
    run = w * n2
    half_w = w / 2.0
    lx = int(math.floor(gx - half_w)) + 1
    ly = int(math.floor(gy - half_w)) + 1
    lz = int(math.floor(gz - half_w)) + 1
    _weights_d(gx - lx - (half_w - 1.0), table, w, ww, wd, 0)
    _weights_d(gy - ly - (half_w - 1.0), table, w, ww, wd, w)
    _weights_d(gz - lz - (half_w - 1.0), table, w, ww, wd, 2 * w)
    for j in range(run):
        acc[j] = 0.0
        accd[j] = 0.0
    ix0 = lx + hx
    iy0 = ly + hy
    for a in range(w):
        ix = ix0 + a
        wa = ww[a]
        da = ux * wd[a]
        b = 0
        while b + 3 <= w:
            s0 = scale[ix, iy0 + b] if quant else 1.0
            s1 = scale[ix, iy0 + b + 1] if quant else 1.0
            s2 = scale[ix, iy0 + b + 2] if quant else 1.0
            w0 = np.float32(wa * ww[w + b] * s0)
            w1 = np.float32(wa * ww[w + b + 1] * s1)
            w2 = np.float32(wa * ww[w + b + 2] * s2)
            d0 = np.float32((da * ww[w + b] + uy * wa * wd[w + b]) * s0)
            d1 = np.float32((da * ww[w + b + 1] + uy * wa * wd[w + b + 1]) * s1)
            d2 = np.float32((da * ww[w + b + 2] + uy * wa * wd[w + b + 2]) * s2)
            o0 = (base[ix, iy0 + b] + lz) * n2
            o1 = (base[ix, iy0 + b + 1] + lz) * n2
            o2 = (base[ix, iy0 + b + 2] + lz) * n2
            r0 = st[o0 : o0 + run]
            r1 = st[o1 : o1 + run]
            r2 = st[o2 : o2 + run]
            for j in range(run):
                v0 = np.float32(r0[j])
                v1 = np.float32(r1[j])
                v2 = np.float32(r2[j])
                acc[j] += w0 * v0 + w1 * v1 + w2 * v2
                accd[j] += d0 * v0 + d1 * v1 + d2 * v2
            b += 3
        while b < w:
            s0 = scale[ix, iy0 + b] if quant else 1.0
            w0 = np.float32(wa * ww[w + b] * s0)
            d0 = np.float32((da * ww[w + b] + uy * wa * wd[w + b]) * s0)
            o0 = (base[ix, iy0 + b] + lz) * n2
            r0 = st[o0 : o0 + run]
            for j in range(run):
                v0 = np.float32(r0[j])
                acc[j] += w0 * v0
                accd[j] += d0 * v0
            b += 1
    for m in range(n2 // 2):
        re = np.float32(0.0)
        im = np.float32(0.0)
        dre = np.float32(0.0)
        dim = np.float32(0.0)
        for t in range(w):
            wz = np.float32(ww[2 * w + t])
            dz = np.float32(uz * wd[2 * w + t])
            i0 = t * n2 + 2 * m
            re += wz * acc[i0]
            im += wz * acc[i0 + 1]
            dre += wz * accd[i0] + dz * acc[i0]
            dim += wz * accd[i0 + 1] + dz * acc[i0 + 1]
        res[m] = complex(re, im)
        resd[m] = complex(dre, dim)


@nb.njit(inline="always", fastmath=True)
def _sample_d(
    st, base, scale, hx, hy, px, py, pz, k0, k1, k2, u, w, n2, table, quant, fold, ww, wd, acc, accd, res, resd
):  # pragma: no cover - compiled
    """The spectra and their derivatives along u (index frequency per unit) at index frequency k; a Hermitian
    half reads k0 < 0 at -k: G(k) = conj H(-k), so dG/dt = -conj(dH/dt at -k)."""
    ux = u[0] * px
    uy = u[1] * py
    uz = u[2] * pz
    if fold and k0 < 0.0:
        _tap_sum_d(
            st, base, scale, hx, hy, -k0 * px, -k1 * py, -k2 * pz, ux, uy, uz, w, n2, table, quant, ww, wd, acc,
            accd, res, resd,
        )  # fmt: skip
        for m in range(n2 // 2):
            res[m] = res[m].conjugate()
            resd[m] = -resd[m].conjugate()
    else:
        _tap_sum_d(
            st, base, scale, hx, hy, k0 * px, k1 * py, k2 * pz, ux, uy, uz, w, n2, table, quant, ww, wd, acc, accd,
            res, resd,
        )  # fmt: skip


def make_depth_slicer(width: int, m_count: int, quantised: bool, half: bool):
    """The compiled depth-cued slice kernel for ``width`` taps, ``m_count`` spectra per cell (see
    ``_spectra_kernels.make_slicers`` for the storage and the tiles)."""
    w = int(width)
    n2 = 2 * int(m_count)
    run = w * n2
    quant = bool(quantised)
    fold = bool(half)

    @nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
    def slice_depth(
        st, base, scale, m_scale, hx, hy, px, py, pz, table, r2max, fr, fc, kr, kc, row_phase, col_phase, shift,
        factor, gamma, u, out, mixed, mixed_d,
    ):  # fmt: skip  # pragma: no cover - compiled
        """As ``slice_view`` (all tiles), and ``mixed_d[r, c] = sum_m gamma[m] dS_m/dt``: the derivative of the
        phased slice sample along kappa + t u (t per the caller's unit, u in index frequency per unit)."""
        rows = fr.shape[0]
        cols = fc.shape[0]
        tiles_c = (cols + TILE - 1) // TILE
        tiles = ((rows + TILE - 1) // TILE) * tiles_c
        lim = 0.5 + 1e-9
        su = u[0] * shift[0] + u[1] * shift[1] + u[2] * shift[2]
        dphase = complex(0.0, -2.0 * math.pi * su)
        erow, ecol = _phase_factors(fr, fc, kr, kc, shift, row_phase, col_phase, factor)
        nyq_r = rows // 2 if rows % 2 == 0 else -1
        nyq_c = cols // 2 if cols % 2 == 0 else -1
        for tile in nb.prange(tiles):
            ww = np.empty(3 * w)
            wd = np.empty(3 * w)
            acc = np.empty(run, dtype=np.float32)
            accd = np.empty(run, dtype=np.float32)
            res = np.empty(n2 // 2, dtype=np.complex64)
            resd = np.empty(n2 // 2, dtype=np.complex64)
            sums = np.empty(n2 // 2, dtype=np.complex128)
            dsums = np.empty(n2 // 2, dtype=np.complex128)
            a0 = (tile // tiles_c) * TILE
            b0 = (tile % tiles_c) * TILE
            for rf in range(a0, min(rows, a0 + TILE)):
                r = rf - rows // 2
                if r < 0:
                    r += rows
                for cf in range(b0, min(cols, b0 + TILE)):
                    c = cf - cols // 2
                    if c < 0:
                        c += cols
                    if r != nyq_r and c != nyq_c:  # an ordinary sample: one frequency
                        k0 = fr[r] * kr[0] + fc[c] * kc[0]
                        k1 = fr[r] * kr[1] + fc[c] * kc[1]
                        k2 = fr[r] * kr[2] + fc[c] * kc[2]
                        if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim or k0 * k0 + k1 * k1 + k2 * k2 > r2max:
                            for m in range(n2 // 2):
                                out[m, r, c] = 0.0
                            mixed[r, c] = 0.0
                            mixed_d[r, c] = 0.0
                            continue
                        _sample_d(
                            st, base, scale, hx, hy, px, py, pz, k0, k1, k2, u, w, n2, table, quant, fold, ww, wd,
                            acc, accd, res, resd,
                        )  # fmt: skip
                        f = erow[r] * ecol[c]
                        mix = 0j
                        mix_d = 0j
                        for m in range(n2 // 2):
                            fm = f * m_scale[m]
                            v = np.complex64(res[m] * fm)
                            out[m, r, c] = v
                            mix += gamma[m] * v
                            mix_d += gamma[m] * ((resd[m] + dphase * res[m]) * fm)
                        mixed[r, c] = mix
                        mixed_d[r, c] = mix_d
                        continue
                    for m in range(n2 // 2):
                        sums[m] = 0.0
                        dsums[m] = 0.0
                    # an even axis's Nyquist bin: the mean over both of its frequencies (see _nyquist_bin)
                    n_r = 2 if r == nyq_r else 1
                    n_c = 2 if c == nyq_c else 1
                    share = 1.0 / (n_r * n_c)
                    for ia in range(n_r):
                        g_r = fr[r] if ia == 0 else -fr[r]
                        p_r = erow[r] if ia == 0 else erow[r].conjugate()
                        for ib in range(n_c):
                            g_c = fc[c] if ib == 0 else -fc[c]
                            p_c = ecol[c] if ib == 0 else ecol[c].conjugate()
                            k0 = g_r * kr[0] + g_c * kc[0]
                            k1 = g_r * kr[1] + g_c * kc[1]
                            k2 = g_r * kr[2] + g_c * kc[2]
                            if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim or k0 * k0 + k1 * k1 + k2 * k2 > r2max:
                                continue
                            _sample_d(
                                st, base, scale, hx, hy, px, py, pz, k0, k1, k2, u, w, n2, table, quant, fold, ww,
                                wd, acc, accd, res, resd,
                            )  # fmt: skip
                            f = p_r * p_c * share
                            for m in range(n2 // 2):
                                fm = f * m_scale[m]
                                sums[m] += res[m] * fm
                                dsums[m] += (resd[m] + dphase * res[m]) * fm
                    mix = 0j
                    mix_d = 0j
                    for m in range(n2 // 2):
                        v = np.complex64(sums[m])
                        out[m, r, c] = v
                        mix += gamma[m] * v
                        mix_d += gamma[m] * dsums[m]
                    mixed[r, c] = mix
                    mixed_d[r, c] = mix_d

    return slice_depth


_cache: dict[tuple, object] = {}


def depth_slicer(width: int, m_count: int, quantised: bool, half: bool):
    """The depth-cued slice kernel compiled for these parameters (made once per process)."""
    key = (int(width), int(m_count), bool(quantised), bool(half))
    if key not in _cache:
        _cache[key] = make_depth_slicer(*key)
    return _cache[key]
