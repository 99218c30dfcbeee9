"""Numba kernels for the hot loops: filling the padded basis volumes and gathering slices from the spectra.

Private: callers validate their arguments (see ``renderer.py``). Every kernel releases the GIL (``nogil``):
the renderer runs them on the viewer's worker thread, and a kernel holding the GIL for the 50 ms of a final
slice froze the GUI thread for as long. Kernels are still entered one at a time (``renderer._kernel_lock``).
Spectra are laid out as (X, Y, Z, M) complex64, so one z run of kernel taps reads the M values of all
spectra from consecutive cache lines; index frequency (kx, ky, kz) is stored at (kx mod X, ky mod Y,
(kz + Z / 2) mod Z), Z even (centred along z, so z runs wrap around only at the Nyquist edge).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from ._es import es_horner

_cache: dict[tuple[int, int, float], tuple] = {}


@nb.njit(inline="always")
def _grid_cell(v, grid_start, grid_inv_step, n_grid):  # pragma: no cover - compiled
    """(idx, f): value v lies a fraction f from grid node idx to idx + 1 (clipped to the grid). The one rule
    by which the basis volumes and the exact-edge residuals interpolate value tables."""
    pos = (v - grid_start) * grid_inv_step
    if pos < 0.0:
        pos = 0.0
    idx = int(pos)
    if idx > n_grid - 2:
        idx = n_grid - 2
    f = pos - idx
    if f > 1.0:
        f = 1.0
    return idx, f


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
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
                idx, f = _grid_cell(v, grid_start, grid_inv_step, n_grid)
                s = x * cij * corr_k[k]
                a = s * (1.0 - f)
                b = s * f
                for m in range(m_count):
                    out[oi, oj, ok, m] = a * lut[idx, m] + b * lut[idx + 1, m]


# the intrinsic's name carries its pointer type: "p0i8" for the typed i8* llvmlite writes (LLVM 14 requires
# it; LLVM 22 upgrades it), "p0" where llvmlite writes opaque pointers
_PREFETCH = "llvm.prefetch.p0" if str(ir.IntType(8).as_pointer()) == "ptr" else "llvm.prefetch.p0i8"


@intrinsic
def _prefetch(typingctx, arr, idx):  # pragma: no cover - compiled
    """Ask the CPU to fetch the cache line of arr[idx] (1-D, idx in bounds) into all cache levels."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, _PREFETCH)
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        builder.call(fn, [ptr, i32(0), i32(3), i32(1)])  # read, keep in all levels, data
        return context.get_dummy_value()

    return sig, codegen


@nb.njit(inline="always")
def _wrap(i, n):  # pragma: no cover - compiled
    """i mod n for -n <= i < 2n, by compare-and-add (a modulo per tap row cost more than the multiply-adds)."""
    if i < 0:
        return i + n
    if i >= n:
        return i - n
    return i


@nb.njit(inline="always")
def _first_tap(g, half):  # pragma: no cover - compiled
    """Grid index (unwrapped) of the first of the w taps around coordinate g."""
    return int(math.floor(g - half)) + 1


@nb.njit(inline="always")
def _prefetch_taps(sf, px, py, pz, gx, gy, gz, w, n2):  # pragma: no cover - compiled
    """Prefetch the w^2 z runs of taps around grid point (gx, gy, gz), the next sample of a slice: its
    cache misses then overlap this sample's arithmetic (final slice 20.3 -> 17.4 ms at 256^3 x 9)."""
    half = w / 2.0
    run = w * n2
    lz = _wrap(_first_tap(gz, half) + pz // 2, pz)
    if lz + w > pz:
        return
    lx = _first_tap(gx, half)
    ly = _first_tap(gy, half)
    for a in range(w):
        ix = _wrap(lx + a, px)
        for b in range(w):
            o = ((ix * py + _wrap(ly + b, py)) * pz + lz) * n2
            for e in range(0, run + 15, 16):  # every 64-byte line of the run
                _prefetch(sf, o + min(e, run - 1))


@nb.njit(inline="always", fastmath=True)
def _tap_sum(sf, px, py, pz, gx, gy, gz, w, n2, coef, zq, ww, iys, acc, res):  # pragma: no cover
    """res[m] = sum over the w^3 taps around grid point (gx, gy, gz) of phi * spec[tap, m].

    Inlined into the kernels of ``_make_kernels``, where ``w`` (taps per axis), ``n2`` (floats per grid
    cell: 2M) and ``coef`` are compile-time constants, so the loops below have fixed lengths and vectorise.

    ``sf`` is the spectra as flat float32 (re, im interleaved), index frequency (kx, ky, kz) at
    (kx mod px, ky mod py, (kz + pz / 2) mod pz); zq, ww (3w float64), iys (w int64) and
    acc (w * 2M float32) are scratch. phi(z) = P(sqrt(1 - (2z/w)^2)) with P's coefficients ``coef``
    (_es.es_horner). The sum runs as acc[t, :] = sum_(a, b) phi_x(a) phi_y(b) spec[a, b, z_t, :] over
    whole z runs, three runs per pass, then res = sum_t phi_z(t) acc[t, :]: one multiply-add per tap and
    value. Measured at 256^3 x 9 spectra, 256^2 samples: 20 ms per view against 47 ms for the earlier
    tap-by-tap loop (which also evaluated 3w exponentials per sample: 5 ms of it).
    """
    run = w * n2  # floats in one z run of taps
    half = w / 2.0
    inv_half = 1.0 / half
    lx = _first_tap(gx, half)
    ly = _first_tap(gy, half)
    lz = _first_tap(gz, half)
    fx = gx - lx
    fy = gy - ly
    fz = gz - lz
    for t in range(w):
        zq[t] = (fx - t) * inv_half
        zq[w + t] = (fy - t) * inv_half
        zq[2 * w + t] = (fz - t) * inv_half
    for i in range(3 * w):
        q = math.sqrt(max(1.0 - zq[i] * zq[i], 0.0))
        zq[i] = q
        p = coef[0]
        for k in range(1, coef.shape[0]):
            p = p * q + coef[k]
        ww[i] = p
    for i in range(3 * w):
        if zq[i] <= 0.0:  # a tap on the support's edge (|z| = w / 2): phi is 0 there, as in es_kernel
            ww[i] = 0.0
    for b in range(w):
        iys[b] = _wrap(ly + b, py)
    lz = _wrap(lz + pz // 2, pz)  # the spectra are centred along z (index kz is stored at kz + Pz / 2)
    for j in range(run):
        acc[j] = 0.0
    for a in range(w):
        ix = _wrap(lx + a, px)
        wa = ww[a]
        if lz + w <= pz:  # the z run is contiguous (all but the few samples whose taps wrap in z)
            b = 0
            while b + 3 <= w:
                w0 = np.float32(wa * ww[w + b])
                w1 = np.float32(wa * ww[w + b + 1])
                w2 = np.float32(wa * ww[w + b + 2])
                o0 = ((ix * py + iys[b]) * pz + lz) * n2
                o1 = ((ix * py + iys[b + 1]) * pz + lz) * n2
                o2 = ((ix * py + iys[b + 2]) * pz + lz) * n2
                r0 = sf[o0:o0 + run]
                r1 = sf[o1:o1 + run]
                r2 = sf[o2:o2 + run]
                for j in range(run):
                    acc[j] += w0 * r0[j] + w1 * r1[j] + w2 * r2[j]
                b += 3
            while b < w:
                w0 = np.float32(wa * ww[w + b])
                o0 = ((ix * py + iys[b]) * pz + lz) * n2
                r0 = sf[o0:o0 + run]
                for j in range(run):
                    acc[j] += w0 * r0[j]
                b += 1
        else:
            for b in range(w):
                w0 = np.float32(wa * ww[w + b])
                col = (ix * py + iys[b]) * pz
                for t in range(w):
                    o0 = (col + _wrap(lz + t, pz)) * n2
                    r0 = sf[o0:o0 + n2]
                    for j in range(n2):
                        acc[t * n2 + j] += w0 * r0[j]
    for m in range(n2 // 2):
        re = np.float32(0.0)
        im = np.float32(0.0)
        for t in range(w):
            wz = np.float32(ww[2 * w + t])
            re += wz * acc[t * n2 + 2 * m]
            im += wz * acc[t * n2 + 2 * m + 1]
        res[m] = complex(re, im)


def _make_kernels(width: int, m_count: int, beta: float):
    """The slice kernels for an ES kernel of ``width`` taps per axis (shape ``beta``) and ``m_count`` spectra.

    The three are compiled in (the closure holds only numbers and the weight polynomial's coefficients, so
    numba's on-disk cache finds the kernels again in the next process).
    """
    w = int(width)
    n2 = 2 * int(m_count)  # floats per grid cell
    run = w * n2
    coef = es_horner(beta)  # constant in the compiled code: the Horner loop unrolls (1.2 ms per view)

    @nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
    def gather(sf, px, py, pz, coords, factors, out):  # pragma: no cover - compiled
        """out[m, p] = factors[p] * sum_taps phi * spec[tap, m] at grid coordinates coords[p] (3 floats)."""
        n = coords.shape[0]
        n_chunks = (n + 255) // 256
        for c in nb.prange(n_chunks):
            zq = np.empty(3 * w)
            ww = np.empty(3 * w)
            iys = np.empty(w, dtype=np.int64)
            acc = np.empty(run, dtype=np.float32)
            res = np.empty(n2 // 2, dtype=np.complex64)
            for p in range(c * 256, min(n, (c + 1) * 256)):
                _tap_sum(sf, px, py, pz, coords[p, 0], coords[p, 1], coords[p, 2], w, n2, coef, zq, ww, iys, acc,
                         res)
                f = factors[p]
                for m in range(n2 // 2):
                    out[m, p] = res[m] * f

    @nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
    def slice_view(sf, px, py, pz, fr, fc, kr, kc, row_phase, col_phase, shift, scale, gamma, out,
                   mixed):  # pragma: no cover - compiled
        """The central slice of a view, in FFT order, straight into ``out`` (M, rows, cols) complex64, and
        ``mixed[r, c] = sum_m gamma[m] out[m, r, c]`` (the weighted slice of the view's first frame).

        Pixel (r, c) has world frequency fr[r] * down + fc[c] * right; kr and kc are those axes in index
        frequency (cycles per index). Samples outside the volume's Nyquist cube are zero. Each sample is
        multiplied by scale * exp(-2 pi i (kappa . shift + row_phase[r] + col_phase[c])).
        """
        rows = fr.shape[0]
        cols = fc.shape[0]
        for r in nb.prange(rows):
            zq = np.empty(3 * w)
            ww = np.empty(3 * w)
            iys = np.empty(w, dtype=np.int64)
            acc = np.empty(run, dtype=np.float32)
            res = np.empty(n2 // 2, dtype=np.complex64)
            lim = 0.5 + 1e-9
            q0 = fr[r] * kr[0] + fc[0] * kc[0]  # index frequency of the next sample
            q1 = fr[r] * kr[1] + fc[0] * kc[1]
            q2 = fr[r] * kr[2] + fc[0] * kc[2]
            for c in range(cols):
                k0, k1, k2 = q0, q1, q2
                if c + 1 < cols:
                    q0 = fr[r] * kr[0] + fc[c + 1] * kc[0]
                    q1 = fr[r] * kr[1] + fc[c + 1] * kc[1]
                    q2 = fr[r] * kr[2] + fc[c + 1] * kc[2]
                    if abs(q0) <= lim and abs(q1) <= lim and abs(q2) <= lim:
                        _prefetch_taps(sf, px, py, pz, q0 * px, q1 * py, q2 * pz, w, n2)
                if abs(k0) > lim or abs(k1) > lim or abs(k2) > lim:
                    for m in range(n2 // 2):
                        out[m, r, c] = 0.0
                    mixed[r, c] = 0.0
                    continue
                _tap_sum(sf, px, py, pz, k0 * px, k1 * py, k2 * pz, w, n2, coef, zq, ww, iys, acc, res)
                ph = -2.0 * math.pi * (k0 * shift[0] + k1 * shift[1] + k2 * shift[2] + row_phase[r] + col_phase[c])
                f = np.complex64(scale * complex(math.cos(ph), math.sin(ph)))
                mix = 0j
                for m in range(n2 // 2):
                    v = res[m] * f
                    out[m, r, c] = v
                    mix += gamma[m] * v
                mixed[r, c] = mix

    return gather, slice_view


def _flat(spec: np.ndarray) -> tuple:
    """(flat float32 view, px, py, pz) of (X, Y, Z, M) complex64 spectra, without a copy."""
    if spec.dtype != np.complex64 or spec.ndim != 4 or not spec.flags.c_contiguous or spec.shape[2] % 2:
        raise ValueError("spectra must be a C-contiguous (X, Y, Z, M) complex64 array with Z even")
    px, py, pz, _ = spec.shape
    return spec.reshape(-1).view(np.float32), px, py, pz


def _kernels_for(width: int, m_count: int, beta: float) -> tuple:
    key = (int(width), int(m_count), float(beta))
    if key not in _cache:
        _cache[key] = _make_kernels(*key)
    return _cache[key]


def gather(spec: np.ndarray, width: int, beta: float, coords: np.ndarray, factors: np.ndarray,
           out: np.ndarray) -> None:
    """out[m, p] = factors[p] * (ES-kernel interpolation of spectrum m at grid coordinates coords[p]).

    Points must lie within the grid's half-period (|coords| <= P / 2 per axis), as slice samples do.
    """
    sf, px, py, pz = _flat(spec)
    _kernels_for(width, spec.shape[3], beta)[0](sf, px, py, pz, coords, factors, out)


def slice_view(spec: np.ndarray, width: int, beta: float, fr, fc, kr, kc, row_phase, col_phase, shift, scale,
               gamma: np.ndarray, out: np.ndarray, mixed: np.ndarray) -> None:
    """The central slice of a view into ``out`` (M, rows, cols) complex64 and its sum weighted by ``gamma``
    (M complex128) into ``mixed`` (rows, cols) complex64: see the compiled ``slice_view``."""
    sf, px, py, pz = _flat(spec)
    _kernels_for(width, spec.shape[3], beta)[1](sf, px, py, pz, fr, fc, kr, kc, row_phase, col_phase, shift, scale,
                                                gamma, out, mixed)


@nb.njit(fastmath=True, cache=True, nogil=True)
def weighted_sum(images, gamma, out):  # pragma: no cover - compiled
    """out[r, c] = Re(sum_m gamma[m] * images[m, r, c]) (float32).

    Row by row: the row's sum stays in L1 while the M image rows stream past (0.13-0.17 ms for 9 x 256^2
    against 0.20-0.23 ms summing whole images into a float64 image, and 0.54 ms summing over m per pixel).
    float32 sums: 2 M rounding errors of the largest term at most, the order of the error the float32 FFT
    already left in each image. Serial on purpose: a parallel region on a busy machine waits for its slowest
    (descheduled) thread (measured: median 0.3 ms but 90th percentile 13 ms under load).
    """
    m_count, nr, nc = images.shape
    g = np.empty((m_count, 2), dtype=np.float32)
    for m in range(m_count):
        g[m, 0] = gamma[m].real
        g[m, 1] = gamma[m].imag
    acc = np.empty(nc, dtype=np.float32)
    for r in range(nr):
        for c in range(nc):
            acc[c] = 0.0
        for m in range(m_count):
            gr = g[m, 0]
            gi = g[m, 1]
            row = images[m, r]
            for c in range(nc):
                z = row[c]
                acc[c] += gr * z.real - gi * z.imag
        for c in range(nc):
            out[r, c] = acc[c]


# ------------------------------------------------------------------------------------------ exact bands
@nb.njit(cache=True)
def _bin_of(v, grid_start, grid_inv_step, n_bins):  # pragma: no cover - compiled
    b = int(math.floor((v - grid_start) * grid_inv_step))
    if b < 0:
        return 0
    if b > n_bins - 1:
        return n_bins - 1
    return b


@nb.njit(cache=True, nogil=True)
def count_bins(data, grid_start, grid_inv_step, floor, counts):  # pragma: no cover - compiled
    """counts[b] += 1 for every voxel above the floor, b its value-grid bin."""
    ni, nj, nk = data.shape
    n_bins = counts.shape[0]
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                v = np.float64(data[i, j, k])
                if v - floor > 0.0:
                    counts[_bin_of(v, grid_start, grid_inv_step, n_bins)] += 1


@nb.njit(cache=True, nogil=True)
def bucket_voxels(data, grid_start, grid_inv_step, floor, cursor, ijk, values):  # pragma: no cover - compiled
    """Counting sort of the voxels above the floor by bin: cursor starts at each bin's offset."""
    ni, nj, nk = data.shape
    n_bins = cursor.shape[0]
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                v = np.float64(data[i, j, k])
                if v - floor > 0.0:
                    b = _bin_of(v, grid_start, grid_inv_step, n_bins)
                    p = cursor[b]
                    cursor[b] = p + 1
                    ijk[p, 0] = i
                    ijk[p, 1] = j
                    ijk[p, 2] = k
                    values[p] = v


@nb.njit(inline="always")
def _ramp(v, edge, soft):  # pragma: no cover - compiled
    if soft <= 0.0:
        return 1.0 if v >= edge else 0.0
    z = (v - (edge - 0.5 * soft)) / soft
    if z <= 0.0:
        return 0.0
    if z >= 1.0:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * z)


#: TransferFunction.mode as the compiled kernels take it
MODES = {"above": 0, "below": 1, "window": 2}


@nb.njit(inline="always")
def _tf_weight(v, mode, lo, hi, soft):  # pragma: no cover - compiled
    """TransferFunction.weight at one value (mode 0 above, 1 below, 2 window)."""
    if mode == 0:
        return _ramp(v, lo, soft)
    if mode == 1:
        return 1.0 - _ramp(v, lo, soft)
    if soft > 0.0:
        return _ramp(v, lo, soft) * (1.0 - _ramp(v, hi, soft))
    return 1.0 if (v >= lo and v <= hi) else 0.0


# --------------------------------------------------------------------- exact edges: the per-threshold rule
# A threshold change runs these right after the weighted sum has streamed the view's images through the
# caches; the numpy and Python they replace cost ~60 us there (10-20 us when warm), these a few.

@nb.njit(inline="always")
def _node_bin(v, start, step, top):  # pragma: no cover - compiled
    """ValueGrid.bin for one value: floor((v - start) / step) clipped to 0..top (clipped as a float first:
    a value far off the grid, 1e20, would overflow the integer)."""
    f = (v - start) / step
    if f <= 0.0:
        return 0
    if f >= top:
        return top
    return int(math.floor(f))


@nb.njit(cache=True, nogil=True)
def edge_smoothing(cum, start, step, top, budget, s_max, low_edge, high_edge, k):  # pragma: no cover
    """EdgeBands.smoothing: the widest s <= s_max (to a quarter of a bin, by bisection) whose band of bins
    covering ``low_edge - k s .. high_edge + k s`` holds at most ``budget`` voxels (``cum``: cumulative
    counts, cum[b] voxels below bin b). Returns (s, first bin, last bin); first -1: one bin exceeds it."""
    a = _node_bin(low_edge, start, step, top)
    b = _node_bin(high_edge, start, step, top)
    if cum[b + 1] - cum[a] > budget:
        return 0.0, -1, -1
    lo = 0.0
    hi = s_max
    a = _node_bin(low_edge - k * hi, start, step, top)
    b = _node_bin(high_edge + k * hi, start, step, top)
    if cum[b + 1] - cum[a] > budget:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            a = _node_bin(low_edge - k * mid, start, step, top)
            b = _node_bin(high_edge + k * mid, start, step, top)
            if cum[b + 1] - cum[a] <= budget:
                lo = mid
            else:
                hi = mid
            if hi - lo < 0.25 * step:
                break
    else:
        lo = hi
    return lo, _node_bin(low_edge - k * lo, start, step, top), _node_bin(high_edge + k * lo, start, step, top)


@nb.njit(cache=True, nogil=True)
def smoothed_hard_weight(values, const, edges, out):  # pragma: no cover - compiled
    """out = const + sum over edges (rows: centre c, sign g, width s, high h) of g * (the step at c convolved
    with a Gaussian of width s) at values: 0.5 (1 + erf((v - c) / (s sqrt 2))), or the hard step where s = 0
    (h = 1: v == c counts as below). erf is +-1 in float64 beyond |v - c| = 6 sqrt(2) s (|z| >= 6): only
    values within that are evaluated."""
    for n in range(values.shape[0]):
        out[n] = const
    root2 = math.sqrt(2.0)
    for e in range(edges.shape[0]):
        c = edges[e, 0]
        g = edges[e, 1]
        s = edges[e, 2]
        high = edges[e, 3] != 0.0
        reach = 6.0 * root2 * s
        for n in range(values.shape[0]):
            v = values[n]
            if s > 0.0 and abs(v - c) < reach:
                out[n] += g * 0.5 * (1.0 + math.erf((v - c) / (s * root2)))
            elif v > c or (v == c and not high):
                out[n] += g


@nb.njit(cache=True, nogil=True)
def band_gain(x, values, functions, gamma, runs, mode, lo, hi, soft):  # pragma: no cover - compiled
    """(held, mass): sum over the bins of ``runs`` ((R, 2) inclusive) of x |w - w_t|, and sum of x w over all
    bins, with w the transfer function and w_t = Re(functions @ gamma) the weight the basis applies."""
    mass = 0.0
    for n in range(values.shape[0]):
        if x[n] != 0.0:
            mass += x[n] * _tf_weight(values[n], mode, lo, hi, soft)
    held = 0.0
    for r in range(runs.shape[0]):
        for n in range(runs[r, 0], runs[r, 1] + 1):
            wt = 0.0
            for m in range(gamma.shape[0]):
                wt += functions[n, m].real * gamma[m].real - functions[n, m].imag * gamma[m].imag
            held += x[n] * abs(_tf_weight(values[n], mode, lo, hi, soft) - wt)
    return held, mass


@nb.njit(inline="always")
def _splat_one(out, ijk, p, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3):  # pragma: no cover - compiled
    """Bilinear splat of r at voxel p's pixel position (maps carry +16384 so int() floors)."""
    nr, nc = out.shape
    fi = np.float64(ijk[p, 0])
    fj = np.float64(ijk[p, 1])
    fk = np.float64(ijk[p, 2])
    c = cm0 * fi + cm1 * fj + cm2 * fk + cm3
    rr = rm0 * fi + rm1 * fj + rm2 * fk + rm3
    if c < 16383.0 or rr < 16383.0:
        return  # more than a pixel off the image's top or left
    ci = int(c)
    ri = int(rr)
    fc = c - ci
    fr = rr - ri
    ci -= 16384
    ri -= 16384
    if ri >= 0 and ci >= 0 and ri < nr - 1 and ci < nc - 1:  # the usual case: all four inside
        a = r * (1.0 - fr)
        b = r * fr
        out[ri, ci] += a * (1.0 - fc)
        out[ri, ci + 1] += a * fc
        out[ri + 1, ci] += b * (1.0 - fc)
        out[ri + 1, ci + 1] += b * fc
        return
    for dr in range(2):
        y = ri + dr
        if y < 0 or y >= nr:
            continue
        wy = fr if dr == 1 else 1.0 - fr
        for dc in range(2):
            x = ci + dc
            if x < 0 or x >= nc:
                continue
            wx = fc if dc == 1 else 1.0 - fc
            out[y, x] += r * wy * wx


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def splat_residual(ijk, values, offsets, b0, b1, per_bin, wt_table, grid_start, grid_inv_step, floor, mode, lo,
                   hi, soft, col_map, row_map, scale, scratch):  # pragma: no cover - compiled
    """scratch[thread] += scale * x (w(v) - w_t(v)) bilinearly at (row_map, col_map) . (i, j, k, 1) for the
    voxels of bins b0..b1 (``offsets[b]`` is where bin b starts).

    w is the exact transfer function (mode 0 above, 1 below, 2 window; TransferFunction.weight), w_t the
    table interpolated as fill_basis_volumes interpolates the basis functions. ``per_bin`` (one value per
    bin, integer data), when not empty, holds scale * x (w - w_t) per bin and replaces that evaluation.
    ``scratch`` is (threads, rows, cols) float64, one image per thread.
    """
    n_grid = wt_table.shape[0]
    use_table = per_bin.shape[0] > 0
    cm0, cm1, cm2, cm3 = col_map[0], col_map[1], col_map[2], col_map[3] + 16384.0
    rm0, rm1, rm2, rm3 = row_map[0], row_map[1], row_map[2], row_map[3] + 16384.0
    i0 = offsets[b0]
    total = offsets[b1 + 1] - i0
    n_chunks = 16
    for chunk in nb.prange(n_chunks):
        out = scratch[nb.get_thread_id()]
        p0 = i0 + total * chunk // n_chunks
        p1 = i0 + total * (chunk + 1) // n_chunks
        if p1 <= p0:
            continue
        if use_table:  # walk the bins: one residual per bin, no value read
            b = np.searchsorted(offsets, p0, side="right") - 1
            p = p0
            while p < p1:
                stop = min(offsets[b + 1], p1)
                r = per_bin[b]
                if r != 0.0:
                    for q in range(p, stop):
                        _splat_one(out, ijk, q, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3)
                p = stop
                b += 1
            continue
        for p in range(p0, p1):
            v = np.float64(values[p])
            x = v - floor
            w = _tf_weight(v, mode, lo, hi, soft)
            idx, f = _grid_cell(v, grid_start, grid_inv_step, n_grid)
            r = scale * x * (w - (wt_table[idx] * (1.0 - f) + wt_table[idx + 1] * f))
            if r != 0.0:
                _splat_one(out, ijk, p, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3)


@nb.njit(fastmath=True, cache=True, nogil=True)
def add_scratch(scratch, out):  # pragma: no cover - compiled
    """out += sum over threads of scratch (float64 images) ."""
    t_count, nr, nc = scratch.shape
    for r in range(nr):
        for c in range(nc):
            s = 0.0
            for t in range(t_count):
                s += scratch[t, r, c]
            out[r, c] += s
