"""Numba kernels of the spectra store (``fvr_core.spectra``): building the columns and slicing them.

Private: ``spectra.py`` validates and lays out the arrays. Every kernel releases the GIL (``nogil``).

Storage (see ``spectra.ColumnLayout``): the spectrum at integer grid frequency (gx, gy, gz) lives in the
column of (gx, gy), a contiguous run of cells over gz in [zlo, zhi] (the period's copies included, so a
kernel's run of taps along z never wraps). ``base[ix, iy]`` is the cell index of gz = 0 in the column of
gx = ix - hx, gy = iy - hy (an extended table: x and y wrap by pointing at the same column). A cell holds
the M spectra's values, real and imaginary parts interleaved: ``2 M`` int16 (scaled by the column's
``scale[ix, iy]`` and the spectrum's ``m_scale[m]``) or float32.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._kernels import _grid_cell, _tf_weight

#: image samples per side of a tile: a tile's kernel taps fit in a core's L2 cache
TILE = 16


# ------------------------------------------------------------------------------------------ building
@nb.njit(cache=True, nogil=True)
def touch_pages(buf, start, stop, page):  # pragma: no cover - compiled
    """Write a zero into every ``page``-th byte of buf[start:stop] (uint8), mapping fresh pages without the
    GIL. Serial, so that it needs no kernel lock: ``spectra._map_pages`` runs it in several threads at once
    (4 GiB of fresh memory here: 2.9-3.2 s from two threads, where the builders' own first writes were slower)."""
    for p in range((stop - start + page - 1) // page):
        buf[start + p * page] = 0


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def fill_lines(
    data, lo, j0, j1, lut, grid_start, grid_inv_step, floor, corr_x, corr_y, corr_z, cx, exact, out
):  # pragma: no cover - compiled
    """out[j - j0, k, (i - cx) % P] = x(v) lut(v) corr_x[i] corr_y[j] corr_z[k] for v = data[lo + (i, j, k)],
    j0 <= j < j1: the lines along x of one basis volume, zero-padded to P = out.shape[2] (complex64).

    ``exact``: the values are the grid's nodes (integer data on an integer grid), so lut is read, not
    interpolated; ``lut`` holds x(v) lut(v) then (see ``spectra.build_spectra``)."""
    nx = corr_x.shape[0]
    nz = corr_z.shape[0]
    p = out.shape[2]
    n_grid = lut.shape[0]
    for line in nb.prange((j1 - j0) * nz):
        jj = line // nz
        k = line - jj * nz
        j = j0 + jj
        row = out[jj, k]
        for q in range(nx - cx, p - cx):  # the padding between the wrapped data
            row[q] = 0.0
        cjk = corr_y[j] * corr_z[k]
        src = data[lo[0] : lo[0] + nx, lo[1] + j, lo[2] + k]
        for i in range(nx):
            q = i - cx
            if q < 0:
                q += p
            v = np.float64(src[i])
            if exact:
                row[q] = lut[int(v - grid_start)] * np.float32(corr_x[i] * cjk)
                continue
            x = v - floor
            if x <= 0.0:
                row[q] = 0.0
                continue
            idx, f = _grid_cell(v, grid_start, grid_inv_step, n_grid)
            s = x * corr_x[i] * cjk
            row[q] = np.complex64(s * (1.0 - f) * lut[idx] + s * f * lut[idx + 1])


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def fill_lines_exact(
    data, lo, j0, j1, mode, tlo, thi, soft, floor, corr_x, corr_y, corr_z, cx, out
):  # pragma: no cover - compiled
    """out[j - j0, k, (i - cx) % P] = x(v) w(v) corr_x[i] corr_y[j] corr_z[k] (float32, zero-padded): the
    exactly classified volume, w the transfer function evaluated at each voxel's own value."""
    nx = corr_x.shape[0]
    nz = corr_z.shape[0]
    p = out.shape[2]
    for line in nb.prange((j1 - j0) * nz):
        jj = line // nz
        k = line - jj * nz
        j = j0 + jj
        row = out[jj, k]
        for q in range(p):
            row[q] = 0.0
        cjk = corr_y[j] * corr_z[k]
        for i in range(nx):
            v = np.float64(data[lo[0] + i, lo[1] + j, lo[2] + k])
            x = v - floor
            if x <= 0.0:
                continue
            w = _tf_weight(v, mode, tlo, thi, soft)
            if w == 0.0:
                continue
            q = i - cx
            if q < 0:
                q += p
            row[q] = np.float32(x * w * corr_x[i] * cjk)


#: x frequencies per block of the x-transformed lines (one 64-byte cache line of complex64 values)
BLOCK = 8


@nb.njit(parallel=True, cache=True, nogil=True)
def scatter_blocks(slab, line0, blocks):  # pragma: no cover - compiled
    """blocks[q // BLOCK, line0 + l, q % BLOCK] = slab[l, q] for the slab's transformed lines (n, Q): each block
    of BLOCK x frequencies then holds every line's values contiguously (the plane pass reads it in order)."""
    n, q_all = slab.shape
    for qb in nb.prange(blocks.shape[0]):
        q0 = qb * BLOCK
        nq = min(BLOCK, q_all - q0)
        dst = blocks[qb]
        for line in range(n):
            src = slab[line]
            row = dst[line0 + line]
            for t in range(nq):
                row[t] = src[q0 + t]


@nb.njit(parallel=True, cache=True, nogil=True)
def gather_planes(blocks, qb, nq, ny, nz, cy, cz, out):  # pragma: no cover - compiled
    """out[b] = the (y, z) plane of x frequency index qb * BLOCK + b (b < nq), from block qb of the
    x-transformed lines (lines in (j, k) order), zero-padded and wrapped to out's (Py, Pz)."""
    py = out.shape[1]
    pz = out.shape[2]
    src = blocks[qb]
    for a in nb.prange(py):
        j = a + cy if a < py - cy else a - (py - cy)  # the data row that lands on row a, if any
        if j < 0 or j >= ny:
            for b in range(nq):
                for c in range(pz):
                    out[b, a, c] = 0.0
            continue
        for b in range(nq):
            for c in range(nz - cz, pz - cz):  # padding between the wrapped data
                out[b, a, c] = 0.0
        l0 = j * nz
        for k in range(nz):
            c = k - cz
            if c < 0:
                c += pz
            line = src[l0 + k]
            for b in range(nq):
                out[b, a, c] = line[b]


@nb.njit(inline="always")
def _fold(g, p):  # pragma: no cover - compiled
    """g mod p in 0..p-1."""
    r = g % p
    return r + p if r < 0 else r


@nb.njit(inline="always")
def _i16(v):  # pragma: no cover - compiled
    """v rounded to the nearest integer (halves away from zero), as int16 (|v| <= 32767.5); branch-free, so
    the loops around it vectorise."""
    return np.int16(v + math.copysign(np.float32(0.5), v))


@nb.njit(inline="always")
def _column(row, zlo, zlen, pz, tmp):  # pragma: no cover - compiled
    """tmp[q] = row[(zlo + q) mod pz] for q < zlen, copied in contiguous segments (vectorised)."""
    q = 0
    z = _fold(zlo, pz)
    while q < zlen:
        n = min(zlen - q, pz - z)
        for t in range(n):
            tmp[q + t] = row[z + t]
        q += n
        z = 0


@nb.njit(inline="always")
def _column_mirrored(row, zlo, zlen, pz, tmp):  # pragma: no cover - compiled
    """tmp[q] = conj row[(-(zlo + q)) mod pz] for q < zlen."""
    for q in range(zlen):
        tmp[q] = row[_fold(-(zlo + q), pz)].conjugate()


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def store_columns_i16(
    planes, q0, nq, plane_first, plane_count, col_gy, col_zlo, col_zlen, col_start, m, n_m, store, scales
):  # pragma: no cover - compiled
    """Quantise the columns of the transformed planes (planes[b] holds x frequency index q0 + b) as int16.

    The columns fed by plane q are ids plane_first[q] .. plane_first[q] + plane_count[q] - 1, each with its y
    frequency col_gy[c] and z range col_zlo[c] .. + col_zlen[c] - 1 (copies of the period included). Values go
    to spectrum m's part of the column's region, which holds the spectra one after the other while building
    (``store`` int16: the region starts at cell col_start[c] and holds n_m runs of col_zlen[c] (re, im) pairs);
    scales[c, m] is the column's step (max |value| / 32767).
    """
    py = planes.shape[1]
    pz = planes.shape[2]
    c_first = plane_first[q0]
    c_end = plane_first[q0 + nq - 1] + plane_count[q0 + nq - 1]
    longest = 0
    for c in range(c_first, c_end):
        longest = max(longest, col_zlen[c])
    n_chunks = min(c_end - c_first, 32)
    for chunk in nb.prange(n_chunks):
        tmp = np.empty(longest, dtype=np.complex64)
        for c in range(
            c_first + (c_end - c_first) * chunk // n_chunks, c_first + (c_end - c_first) * (chunk + 1) // n_chunks
        ):
            b = 0
            while plane_first[q0 + b] + plane_count[q0 + b] <= c:
                b += 1
            zlen = col_zlen[c]
            _column(planes[b, _fold(col_gy[c], py)], col_zlo[c], zlen, pz, tmp)
            flat = tmp[:zlen].view(np.float32)
            peak = np.float32(0.0)
            for q in range(2 * zlen):
                peak = max(peak, abs(flat[q]))
            step = np.float64(peak) / 32767.0 if peak > 0.0 else 1.0
            scales[c, m] = step
            inv = np.float32(1.0 / step)
            o = 2 * (col_start[c] * n_m + m * zlen)
            dst = store[o : o + 2 * zlen]
            for q in range(2 * zlen):
                dst[q] = _i16(flat[q] * inv)


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def store_columns_f32(
    planes, q0, nq, plane_first, plane_count, col_gy, col_zlo, col_zlen, col_start, col_mirror, m, n_m, store
):  # pragma: no cover - compiled
    """As store_columns_i16 for float32 values (no scales). A column with col_mirror[c] (a Hermitian
    half-spectrum's columns at negative x frequencies) gets S(g) = conj S(-g) of a real volume: the conjugate
    of its plane's column at -gy, read at -gz."""
    py = planes.shape[1]
    pz = planes.shape[2]
    c_first = plane_first[q0]
    c_end = plane_first[q0 + nq - 1] + plane_count[q0 + nq - 1]
    longest = 0
    for c in range(c_first, c_end):
        longest = max(longest, col_zlen[c])
    n_chunks = min(c_end - c_first, 32)
    for chunk in nb.prange(n_chunks):
        tmp = np.empty(longest, dtype=np.complex64)
        for c in range(
            c_first + (c_end - c_first) * chunk // n_chunks, c_first + (c_end - c_first) * (chunk + 1) // n_chunks
        ):
            b = 0
            while plane_first[q0 + b] + plane_count[q0 + b] <= c:
                b += 1
            zlen = col_zlen[c]
            if col_mirror[c]:
                _column_mirrored(planes[b, _fold(-col_gy[c], py)], col_zlo[c], zlen, pz, tmp)
            else:
                _column(planes[b, _fold(col_gy[c], py)], col_zlo[c], zlen, pz, tmp)
            o = 2 * (col_start[c] * n_m + m * zlen)
            dst = store[o : o + 2 * zlen]
            flat = tmp[:zlen].view(np.float32)
            for q in range(2 * zlen):
                dst[q] = flat[q]


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def interleave_i16(store, col_start, col_zlen, n_m, scales, m_scale, c0, c1, col_scale):  # pragma: no cover
    """Columns c0..c1-1 from spectrum-by-spectrum runs to cells of all spectra (in place), requantised to one
    step per column, col_scale[c] = max_m scales[c, m] / m_scale[m] (the spectra normalised by m_scale)."""
    longest = 0
    for c in range(c0, c1):
        longest = max(longest, col_zlen[c])
    n_chunks = min(c1 - c0, 64)
    for chunk in nb.prange(n_chunks):
        tmp = np.empty(2 * longest * n_m, dtype=np.int16)
        for c in range(c0 + (c1 - c0) * chunk // n_chunks, c0 + (c1 - c0) * (chunk + 1) // n_chunks):
            zlen = col_zlen[c]
            step = 0.0
            for m in range(n_m):
                step = max(step, scales[c, m] / m_scale[m])
            if step <= 0.0:
                step = 1.0
            col_scale[c] = step
            o = 2 * col_start[c] * n_m
            for m in range(n_m):
                ratio = np.float32(scales[c, m] / (m_scale[m] * step))
                src = store[o + 2 * m * zlen : o + 2 * (m + 1) * zlen]
                if ratio == np.float32(1.0):
                    for q in range(zlen):
                        tmp[2 * (q * n_m + m)] = src[2 * q]
                        tmp[2 * (q * n_m + m) + 1] = src[2 * q + 1]
                else:
                    for q in range(zlen):
                        tmp[2 * (q * n_m + m)] = _i16(np.float32(src[2 * q]) * ratio)
                        tmp[2 * (q * n_m + m) + 1] = _i16(np.float32(src[2 * q + 1]) * ratio)
            dst = store[o : o + 2 * zlen * n_m]
            for q in range(2 * zlen * n_m):
                dst[q] = tmp[q]


@nb.njit(parallel=True, cache=True, nogil=True)
def interleave_f32(store, col_start, col_zlen, n_m, c0, c1):  # pragma: no cover - compiled
    """Columns c0..c1-1 from spectrum-by-spectrum runs to cells of all spectra (float32, in place)."""
    longest = 0
    for c in range(c0, c1):
        longest = max(longest, col_zlen[c])
    n_chunks = min(c1 - c0, 64)
    for chunk in nb.prange(n_chunks):
        tmp = np.empty(2 * longest * n_m, dtype=np.float32)
        for c in range(c0 + (c1 - c0) * chunk // n_chunks, c0 + (c1 - c0) * (chunk + 1) // n_chunks):
            zlen = col_zlen[c]
            o = 2 * col_start[c] * n_m
            for m in range(n_m):
                src = store[o + 2 * m * zlen : o + 2 * (m + 1) * zlen]
                for q in range(zlen):
                    tmp[2 * (q * n_m + m)] = src[2 * q]
                    tmp[2 * (q * n_m + m) + 1] = src[2 * q + 1]
            dst = store[o : o + 2 * zlen * n_m]
            for q in range(2 * zlen * n_m):
                dst[q] = tmp[q]


# ------------------------------------------------------------------------------------------- slicing
#: rows of the tap-weight table per grid cell: linear interpolation between them is within 1.4e-8 of the ES
#: kernel at 6 taps, 4.5e-7 next to the support's edge (tests/fvr_core/test_es.py), far below the slice error
TABLE_ROWS = 4096


def weight_table(width: int, beta: float, rows: int = TABLE_ROWS) -> np.ndarray:
    """(rows + 1, width) float64: row q holds the kernel at the taps of a sample ``q / rows`` of a cell past the
    first tap's nearest position, phi(q / rows + width / 2 - 1 - t) for t < width (``_weights`` reads it)."""
    from ._es import es_kernel

    u = np.arange(rows + 1)[:, None] / rows
    t = np.arange(width)[None, :]
    # the kernel drops from exp(-beta) to 0 at the support's edge: the edge rows hold the value just inside, so
    # interpolation next to the edge is right (``_weights`` zeroes the one tap exactly on it, at u = 0)
    edge = width / 2.0 * (1.0 - 1e-12)
    return np.ascontiguousarray(es_kernel(np.clip(u + width / 2.0 - 1.0 - t, -edge, edge), width, beta))


@nb.njit(inline="always", fastmath=True)
def _weights(u, table, w, ww, o):  # pragma: no cover - compiled
    """ww[o + t] = phi at tap t for a sample u in [0, 1) cells past the first tap's nearest position: a row of
    the weight table, interpolated (a few multiply-adds instead of w square roots and polynomials)."""
    rows = table.shape[0] - 1
    x = u * rows
    q = int(x)
    if q >= rows:
        q = rows - 1
    elif q < 0:
        q = 0
    f = x - q
    a = table[q]
    b = table[q + 1]
    for t in range(w):
        ww[o + t] = a[t] + f * (b[t] - a[t])
    if x == 0.0:  # the last tap sits exactly on the support's edge, where the kernel is 0
        ww[o + w - 1] = 0.0


@nb.njit(inline="always", fastmath=True)
def _phase_factors(fr, fc, kr, kc, shift, row_phase, col_phase, factor):  # pragma: no cover - compiled
    """(erow, ecol): the separable phase of the slice's samples, exp(-2 pi i (kappa . shift + pixel phase)) =
    erow[r] * ecol[c] for kappa = fr[r] kr + fc[c] kc, with ``factor`` folded into the rows."""
    sr = kr[0] * shift[0] + kr[1] * shift[1] + kr[2] * shift[2]
    sc = kc[0] * shift[0] + kc[1] * shift[1] + kc[2] * shift[2]
    erow = np.empty(fr.shape[0], dtype=np.complex128)
    ecol = np.empty(fc.shape[0], dtype=np.complex128)
    for r in range(fr.shape[0]):
        ph = -2.0 * math.pi * (fr[r] * sr + row_phase[r])
        erow[r] = complex(factor * math.cos(ph), factor * math.sin(ph))
    for c in range(fc.shape[0]):
        ph = -2.0 * math.pi * (fc[c] * sc + col_phase[c])
        ecol[c] = complex(math.cos(ph), math.sin(ph))
    return erow, ecol


@nb.njit(inline="always", fastmath=True)
def _tap_sum(st, base, scale, hx, hy, gx, gy, gz, w, n2, table, quant, ww, acc, res):  # pragma: no cover
    """res[m] = sum over the w^3 taps around grid point (gx, gy, gz) of phi * spectrum m (see module doc).

    Inlined into the kernels of ``make_slicers``, where ``w`` (taps per axis), ``n2`` (values per cell: 2M)
    and ``quant`` are compile-time constants, so the loops have fixed lengths and vectorise; ``table`` is the
    tap-weight table (``weight_table``). The sum runs as acc[t, :] = sum_(a, b) phi_x(a) phi_y(b) cell[a, b,
    z_t, :] over whole z runs of cells, three columns per pass, then res = sum_t phi_z(t) acc[t, :]: one
    multiply-add per tap and value.
    """
    run = w * n2
    half_w = w / 2.0
    lx = int(math.floor(gx - half_w)) + 1
    ly = int(math.floor(gy - half_w)) + 1
    lz = int(math.floor(gz - half_w)) + 1
    _weights(gx - lx - (half_w - 1.0), table, w, ww, 0)
    _weights(gy - ly - (half_w - 1.0), table, w, ww, w)
    _weights(gz - lz - (half_w - 1.0), table, w, ww, 2 * w)
    for j in range(run):
        acc[j] = 0.0
    ix0 = lx + hx
    iy0 = ly + hy
    for a in range(w):
        ix = ix0 + a
        wa = ww[a]
        b = 0
        while b + 3 <= w:
            if quant:
                w0 = np.float32(wa * ww[w + b] * scale[ix, iy0 + b])
                w1 = np.float32(wa * ww[w + b + 1] * scale[ix, iy0 + b + 1])
                w2 = np.float32(wa * ww[w + b + 2] * scale[ix, iy0 + b + 2])
            else:
                w0 = np.float32(wa * ww[w + b])
                w1 = np.float32(wa * ww[w + b + 1])
                w2 = np.float32(wa * ww[w + b + 2])
            o0 = (base[ix, iy0 + b] + lz) * n2
            o1 = (base[ix, iy0 + b + 1] + lz) * n2
            o2 = (base[ix, iy0 + b + 2] + lz) * n2
            r0 = st[o0 : o0 + run]
            r1 = st[o1 : o1 + run]
            r2 = st[o2 : o2 + run]
            for j in range(run):
                acc[j] += w0 * np.float32(r0[j]) + w1 * np.float32(r1[j]) + w2 * np.float32(r2[j])
            b += 3
        while b < w:
            if quant:
                w0 = np.float32(wa * ww[w + b] * scale[ix, iy0 + b])
            else:
                w0 = np.float32(wa * ww[w + b])
            o0 = (base[ix, iy0 + b] + lz) * n2
            r0 = st[o0 : o0 + run]
            for j in range(run):
                acc[j] += w0 * np.float32(r0[j])
            b += 1
    for m in range(n2 // 2):
        re = np.float32(0.0)
        im = np.float32(0.0)
        for t in range(w):
            wz = np.float32(ww[2 * w + t])
            re += wz * acc[t * n2 + 2 * m]
            im += wz * acc[t * n2 + 2 * m + 1]
        res[m] = complex(re, im)


@nb.njit(inline="always", fastmath=True)
def _sample(
    st, base, scale, hx, hy, px, py, pz, k0, k1, k2, w, n2, table, quant, fold, ww, acc, res
):  # pragma: no cover - compiled
    """res = the spectra at index frequency (k0, k1, k2) (cycles per index); ``fold``: a Hermitian half,
    samples with k0 < 0 read at -k and conjugated (S(-k) = conj S(k) of a real volume)."""
    if fold and k0 < 0.0:
        _tap_sum(st, base, scale, hx, hy, -k0 * px, -k1 * py, -k2 * pz, w, n2, table, quant, ww, acc, res)
        for m in range(n2 // 2):
            res[m] = res[m].conjugate()
    else:
        _tap_sum(st, base, scale, hx, hy, k0 * px, k1 * py, k2 * pz, w, n2, table, quant, ww, acc, res)


@nb.njit(fastmath=True, cache=True, nogil=True)
def _nyquist_bin(
    st,
    base,
    scale,
    m_scale,
    hx,
    hy,
    px,
    py,
    pz,
    table,
    r2max,
    f_r,
    f_c,
    kr,
    kc,
    e_r,
    e_c,
    on_r,
    on_c,
    offset,
    w,
    n2,
    quant,
    fold,
    ww,
    acc,
    res,
    sums,
):  # pragma: no cover - compiled
    """sums[m] = a Nyquist bin of the slice: the mean of spectrum m's phased samples at the frequencies the bin
    stands for, f and -f along each even axis it is the Nyquist bin of (``on_r``, ``on_c``), each with its own
    phase (that of -f is the conjugate: the phase is odd in the frequency and ``factor`` is real).

    The DFT of an even axis has one bin for -n/2 and +n/2. Sampling only -n/2 is right for a real image of a
    Hermitian spectrum along a Nyquist row (its bins (-n/2, c) and (-n/2, -c) are the two frequencies), but not
    in the corner bin, and not for the complex spectra that carry two real basis functions each (c = b + i b'):
    there the real part of the image mixes b' into b's Nyquist lines. The mean over both frequencies is the
    pixel grid's band limit with weight 1/2 on the Nyquist frequency (``fvr_core.reference``), exact for both.
    """
    lim = 0.5 + 1e-9
    for m in range(n2 // 2):
        sums[m] = 0.0
    n_r = 2 if on_r else 1
    n_c = 2 if on_c else 1
    share = 1.0 / (n_r * n_c)
    for a in range(n_r):
        g_r = f_r if a == 0 else -f_r
        p_r = e_r if a == 0 else e_r.conjugate()
        for b in range(n_c):
            g_c = f_c if b == 0 else -f_c
            p_c = e_c if b == 0 else e_c.conjugate()
            k0 = g_r * kr[0] + g_c * kc[0]
            k1 = g_r * kr[1] + g_c * kc[1]
            k2 = g_r * kr[2] + g_c * kc[2]
            if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim:
                continue  # outside the volume's Nyquist cube: zero
            k0 += offset[0]
            k1 += offset[1]
            k2 += offset[2]
            if k0 * k0 + k1 * k1 + k2 * k2 > r2max:
                continue  # beyond the stored band: zero
            _sample(st, base, scale, hx, hy, px, py, pz, k0, k1, k2, w, n2, table, quant, fold, ww, acc, res)
            f = p_r * p_c * share
            for m in range(n2 // 2):
                sums[m] += res[m] * (f * m_scale[m])


def make_slicers(width: int, m_count: int, beta: float, quantised: bool, half: bool):
    """Compiled gather and slice kernels for ``width`` taps per axis and ``m_count`` spectra per cell (``beta``
    only names them: the kernel's shape comes in the weight table); ``quantised``: int16 cells with a step per
    column; ``half``: a Hermitian half-spectrum (one real volume; samples with gx < 0 are read at -g and
    conjugated).

    The closures hold only numbers and call only module-level functions, so numba's on-disk cache finds the
    compiled kernels again in the next process (a closure calling another closure was compiled afresh: 10 s).
    """
    w = int(width)
    n2 = 2 * int(m_count)
    run = w * n2
    quant = bool(quantised)
    fold = bool(half)

    @nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
    def gather(st, base, scale, m_scale, hx, hy, px, py, pz, table, kappa, out):  # pragma: no cover - compiled
        """out[m, p] = spectrum m at index frequency kappa[p] (within the stored band)."""
        n = kappa.shape[0]
        for c in nb.prange((n + 255) // 256):
            ww = np.empty(3 * w)
            acc = np.empty(run, dtype=np.float32)
            res = np.empty(n2 // 2, dtype=np.complex64)
            for p in range(c * 256, min(n, (c + 1) * 256)):
                _sample(
                    st,
                    base,
                    scale,
                    hx,
                    hy,
                    px,
                    py,
                    pz,
                    kappa[p, 0],
                    kappa[p, 1],
                    kappa[p, 2],
                    w,
                    n2,
                    table,
                    quant,
                    fold,
                    ww,
                    acc,
                    res,
                )
                for m in range(n2 // 2):
                    out[m, p] = res[m] * m_scale[m]

    @nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
    def slice_view(
        st,
        base,
        scale,
        m_scale,
        hx,
        hy,
        px,
        py,
        pz,
        table,
        r2max,
        fr,
        fc,
        kr,
        kc,
        row_phase,
        col_phase,
        shift,
        factor,
        gamma,
        offset,
        tile0,
        tile1,
        out,
        mixed,
    ):  # pragma: no cover - compiled
        """The central slice of a view, in FFT order, into ``out`` (M, rows, cols) complex64, and
        ``mixed[r, c] = sum_m gamma[m] out[m, r, c]``.

        Pixel (r, c) has world frequency fr[r] * down + fc[c] * right; kr and kc are those axes in index
        frequency (cycles per index). Samples outside the volume's Nyquist cube or beyond the stored band
        (|kappa|^2 > r2max) are zero. Each sample is multiplied by
        factor * exp(-2 pi i (kappa . shift + row_phase[r] + col_phase[c])). Samples run in tiles of TILE^2
        neighbouring frequencies (their taps share cache lines), tiles in parallel; only tiles tile0..tile1-1
        (of ``n_tiles``: a slice can be made in parts, each short enough to be interrupted between them).

        ``offset`` (3,) index frequency: each sample is read at kappa + offset instead of kappa (the phase
        stays that of kappa; the caller multiplies by exp(-2 pi i offset . shift)), for the slices beside the
        central one whose difference is the derivative along the view (``fvr_core.depth``). Which samples are
        zero is decided at kappa (the Nyquist cube), and at kappa + offset for the stored band; an offset of at
        most half a grid cell keeps every tap inside the stored columns (``ColumnLayout``'s spare cell).

        ``out`` and ``mixed`` may hold only the first cols // 2 + 1 columns (FFT order): the half that a real
        image's c2r transform reads, all a Hermitian slice (one real function) needs; the others are skipped.
        """
        rows = fr.shape[0]
        cols = fc.shape[0]
        out_cols = out.shape[2]
        tiles_c = (cols + TILE - 1) // TILE
        lim = 0.5 + 1e-9
        # the phase is separable: kappa . shift = fr[r] (kr . shift) + fc[c] (kc . shift), so each sample's
        # factor is a product of a row's and a column's (rows + cols sines instead of rows x cols: 8 % of a
        # 512^2 slice of the refined spectrum)
        erow, ecol = _phase_factors(fr, fc, kr, kc, shift, row_phase, col_phase, factor)
        # the Nyquist bin of an even axis (FFT index n / 2, frequency -n / 2 = +n / 2 of the DFT); -1: none
        nyq_r = rows // 2 if rows % 2 == 0 else -1
        nyq_c = cols // 2 if cols % 2 == 0 else -1
        for tile in nb.prange(tile0, tile1):
            ww = np.empty(3 * w)
            acc = np.empty(run, dtype=np.float32)
            res = np.empty(n2 // 2, dtype=np.complex64)
            sums = np.empty(n2 // 2, dtype=np.complex128)
            a0 = (tile // tiles_c) * TILE
            b0 = (tile % tiles_c) * TILE
            for rf in range(a0, min(rows, a0 + TILE)):
                r = rf - rows // 2  # frequency order within the tile, FFT order in the arrays
                if r < 0:
                    r += rows
                for cf in range(b0, min(cols, b0 + TILE)):
                    c = cf - cols // 2
                    if c < 0:
                        c += cols
                    if c >= out_cols:  # a half slice: the other columns are conjugates
                        continue
                    if r == nyq_r or c == nyq_c:  # an even axis's Nyquist bin: both its frequencies
                        _nyquist_bin(
                            st,
                            base,
                            scale,
                            m_scale,
                            hx,
                            hy,
                            px,
                            py,
                            pz,
                            table,
                            r2max,
                            fr[r],
                            fc[c],
                            kr,
                            kc,
                            erow[r],
                            ecol[c],
                            r == nyq_r,
                            c == nyq_c,
                            offset,
                            w,
                            n2,
                            quant,
                            fold,
                            ww,
                            acc,
                            res,
                            sums,
                        )
                        mix = 0j
                        for m in range(n2 // 2):
                            v = np.complex64(sums[m])
                            out[m, r, c] = v
                            mix += gamma[m] * v
                        mixed[r, c] = mix
                        continue
                    k0 = fr[r] * kr[0] + fc[c] * kc[0]
                    k1 = fr[r] * kr[1] + fc[c] * kc[1]
                    k2 = fr[r] * kr[2] + fc[c] * kc[2]
                    if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim:
                        zero = True
                    else:
                        k0 += offset[0]
                        k1 += offset[1]
                        k2 += offset[2]
                        zero = k0 * k0 + k1 * k1 + k2 * k2 > r2max
                    if zero:
                        for m in range(n2 // 2):
                            out[m, r, c] = 0.0
                        mixed[r, c] = 0.0
                        continue
                    _sample(st, base, scale, hx, hy, px, py, pz, k0, k1, k2, w, n2, table, quant, fold, ww, acc, res)
                    f = erow[r] * ecol[c]
                    mix = 0j
                    for m in range(n2 // 2):
                        v = np.complex64(res[m] * (f * m_scale[m]))
                        out[m, r, c] = v
                        mix += gamma[m] * v
                    mixed[r, c] = mix

    return gather, slice_view


_cache: dict[tuple, tuple] = {}


def n_tiles(rows: int, cols: int) -> int:
    """Tiles of a slice of rows x cols samples (the slicers' unit of work)."""
    return ((rows + TILE - 1) // TILE) * ((cols + TILE - 1) // TILE)


def slicers(width: int, m_count: int, beta: float, quantised: bool, half: bool) -> tuple:
    """(gather, slice_view) compiled for these parameters (made once per process)."""
    key = (int(width), int(m_count), float(beta), bool(quantised), bool(half))
    if key not in _cache:
        _cache[key] = make_slicers(*key)
    return _cache[key]
