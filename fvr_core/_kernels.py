"""Numba kernels of the per-frame work: the weighted sum of a view's images and the exact edges.

Private: callers validate their arguments (see ``renderer.py``). Every kernel releases the GIL (``nogil``):
the renderer runs them on the viewer's worker thread, and a kernel holding the GIL froze the GUI thread for
as long. Kernels are entered one at a time (``spectra.kernel_lock``). The spectra's kernels (building and
slicing) are in ``_spectra_kernels.py``, the volume scan's in ``_scan.py``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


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


@nb.njit(inline="always")
def value_bin(v, start, inv_step, n_bins):  # pragma: no cover - compiled
    """The value-grid bin of v: floor((v - start) * inv_step) clipped to 0..n_bins - 1, clipped as a float first
    (1e300 would overflow the integer; NaN gives 0). The one bin rule: ``ValueGrid.bin``, the histogram, the
    voxel buckets of exact edges (``_scan``) and the edge search all use it."""
    f = (v - start) * inv_step
    if not f > 0.0:
        return 0
    if f >= n_bins - 1:
        return n_bins - 1
    return int(f)


@nb.njit(cache=True, nogil=True)
def value_bins(values, start, inv_step, n_bins):  # pragma: no cover - compiled
    """:func:`value_bin` of each of a 1-D float64 array (int64)."""
    out = np.empty(values.shape[0], np.int64)
    for i in range(values.shape[0]):
        out[i] = value_bin(values[i], start, inv_step, n_bins)
    return out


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


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def pack_images(images, packed, steps):  # pragma: no cover - compiled
    """packed[m, 0, r] and packed[m, 1, r]: the real and imaginary parts of row r of images[m] as int16, in
    steps of steps[m, r] = (that row's largest |part|) / 32767: half the bytes of the complex64 images for the
    weighted sum to stream, each part contiguous (its loop vectorises). Measured at 9 x 512^2: 1.46 ms a sum
    against 1.88 ms from the complex64 images (256^2: 0.30 against 0.57 ms); 2-5 ms once per view."""
    m_count, nr, nc = images.shape
    for mr in nb.prange(m_count * nr):
        m = mr // nr
        r = mr - m * nr
        row = images[m, r].view(np.float32)
        peak = np.float32(0.0)
        for c in range(2 * nc):
            peak = max(peak, abs(row[c]))
        step = peak / np.float32(32767.0) if peak > 0.0 else np.float32(1.0)
        steps[m, r] = step
        inv = np.float32(1.0) / step
        re = packed[m, 0, r]
        im = packed[m, 1, r]
        for c in range(nc):
            v = row[2 * c] * inv
            re[c] = np.int16(v + math.copysign(np.float32(0.5), v))
            v = row[2 * c + 1] * inv
            im[c] = np.int16(v + math.copysign(np.float32(0.5), v))


@nb.njit(fastmath=True, cache=True, nogil=True, parallel=True)
def weighted_sum_packed(packed, steps, gamma, out):  # pragma: no cover - compiled
    """out[r, c] = Re(sum_m gamma[m] images[m, r, c]) from the int16 parts of ``pack_images`` (float32).

    Rows in parallel, each accumulated in its (cached) output row; each image row's step is folded into its
    two weights. The quantisation leaves each image within 1.5e-5 of its row's largest value (a frame of the
    sum within 3e-5 of the complex64 sum here), far below the transfer-function error of a frame between two
    refined ones. Measured at 9 x 512^2 on 2 cores: 0.32 ms against 0.44-0.82 ms in one thread."""
    m_count, _, nr, nc = packed.shape
    for r in nb.prange(nr):
        o = out[r]
        for c in range(nc):
            o[c] = 0.0
        for m in range(m_count):
            s = steps[m, r]
            gr = np.float32(gamma[m].real) * s
            gi = np.float32(-gamma[m].imag) * s
            re = packed[m, 0, r]
            im = packed[m, 1, r]
            for c in range(nc):
                o[c] += gr * np.float32(re[c]) + gi * np.float32(im[c])


# ------------------------------------------------------------------------------------------ exact bands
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
                    counts[value_bin(v, grid_start, grid_inv_step, n_bins)] += 1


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


@nb.njit(cache=True, nogil=True, parallel=True, fastmath=True)
def estimate_sums(
    ijk,
    v,
    proj,
    bin_size,
    ncol,
    nrow,
    floor,
    grid_start,
    grid_inv_step,
    n_grid,
    wt_table,
    exact,
    mode,
    lo,
    hi,
    soft,
    ramp,
    n_threads,
):  # pragma: no cover - compiled
    """(P(x w), P(x (w - w_t))): the subsample's exact and truncated classified voxels projected into coarse
    pixels of ``bin_size`` mm (``fvr_core.estimate.ErrorEstimator``), in one pass (chunks in parallel, one pair
    of sums per thread).

    ``ijk`` (n, 3) int16 voxel indices and ``v`` (n,) their values; ``proj`` (2, 4): the image coordinates (mm,
    from the lowest corner) of index (i, j, k) are proj[:, :3] . ijk + proj[:, 3]. x = v - floor; w the
    transfer function (``_tf_weight``), w_t ``wt_table`` interpolated (``_grid_cell``), or w itself in the
    value bins marked in ``exact`` (the bands of exact edges). ``ramp`` (4,): each voxel's x is weighted by
    ramp[:3] . ijk + ramp[3] (a depth cue's a + b z; (0, 0, 0, 1) for none). ``n_threads``: numba's thread count."""
    n_pix = nrow * ncol
    part = np.zeros((n_threads, 2, n_pix))
    n_bins = exact.shape[0]
    inv = 1.0 / bin_size
    n = v.shape[0]
    n_chunks = 4 * n_threads
    for chunk in nb.prange(n_chunks):
        acc = part[nb.get_thread_id()]
        for p in range(n * chunk // n_chunks, n * (chunk + 1) // n_chunks):
            i, j, k = np.float64(ijk[p, 0]), np.float64(ijk[p, 1]), np.float64(ijk[p, 2])
            a = int((proj[0, 0] * i + proj[0, 1] * j + proj[0, 2] * k + proj[0, 3]) * inv)
            b = int((proj[1, 0] * i + proj[1, 1] * j + proj[1, 2] * k + proj[1, 3]) * inv)
            a = min(max(a, 0), nrow - 1)
            b = min(max(b, 0), ncol - 1)
            val = np.float64(v[p])
            x = (val - floor) * (ramp[0] * i + ramp[1] * j + ramp[2] * k + ramp[3])
            w = _tf_weight(val, mode, lo, hi, soft)
            if exact[value_bin(val, grid_start, grid_inv_step, n_bins)]:
                wt = w
            else:
                idx, f = _grid_cell(val, grid_start, grid_inv_step, n_grid)
                wt = wt_table[idx] * (1.0 - f) + wt_table[idx + 1] * f
            acc[0, a * ncol + b] += x * w
            acc[1, a * ncol + b] += x * (w - wt)
    total = part.sum(axis=0)
    return total[0], total[1]


# --------------------------------------------------------------------- exact edges: the per-threshold rule
# A threshold change runs these right after the weighted sum has streamed the view's images through the
# caches; the numpy and Python they replace cost ~60 us there (10-20 us when warm), these a few.


@nb.njit(cache=True, nogil=True)
def edge_smoothing(cum, start, step, top, budget, s_max, low_edge, high_edge, k):  # pragma: no cover
    """EdgeBands.smoothing: the widest s <= s_max (to a quarter of a bin, by bisection) whose band of bins
    covering ``low_edge - k s .. high_edge + k s`` holds at most ``budget`` voxels (``cum``: cumulative
    counts, cum[b] voxels below bin b). Returns (s, first bin, last bin); first -1: one bin exceeds it."""
    inv = 1.0 / step
    n_bins = top + 1
    a = value_bin(low_edge, start, inv, n_bins)
    b = value_bin(high_edge, start, inv, n_bins)
    if cum[b + 1] - cum[a] > budget:
        return 0.0, -1, -1
    lo = 0.0
    hi = s_max
    a = value_bin(low_edge - k * hi, start, inv, n_bins)
    b = value_bin(high_edge + k * hi, start, inv, n_bins)
    if cum[b + 1] - cum[a] > budget:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            a = value_bin(low_edge - k * mid, start, inv, n_bins)
            b = value_bin(high_edge + k * mid, start, inv, n_bins)
            if cum[b + 1] - cum[a] <= budget:
                lo = mid
            else:
                hi = mid
            if hi - lo < 0.25 * step:
                break
    else:
        lo = hi
    return lo, value_bin(low_edge - k * lo, start, inv, n_bins), value_bin(high_edge + k * lo, start, inv, n_bins)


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


#: taps per axis of the exact edges' splat kernel (ES, on a grid twice as fine as the pixels: fvr_core.bands)
SPLAT_WIDTH = 5


#: samples per grid cell of the splat kernel's table (linear interpolation between them: within 1e-5 of the
#: kernel, whose exponentials cost 3x the splat itself)
SPLAT_TABLE_STEPS = 1024


@nb.njit(inline="always")
def _add5(row, c, a, w0, w1, w2, w3, w4):  # pragma: no cover - compiled
    """row[c + d] += a * w_d for d = 0..4."""
    row[c] += a * w0
    row[c + 1] += a * w1
    row[c + 2] += a * w2
    row[c + 3] += a * w3
    row[c + 4] += a * w4


@nb.njit(inline="always")
def _splat_one(out, ijk, p, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3, table):  # pragma: no cover - compiled
    """Splat of r at voxel p's pixel position by the ES kernel of width 5 (5 x 5 taps; maps carry +16384)."""
    nr, nc = out.shape
    fi = np.float64(ijk[p, 0])
    fj = np.float64(ijk[p, 1])
    fk = np.float64(ijk[p, 2])
    c = cm0 * fi + cm1 * fj + cm2 * fk + cm3
    rr = rm0 * fi + rm1 * fj + rm2 * fk + rm3
    if c < 16381.0 or rr < 16381.0:
        return  # every tap off the image's top or left
    # the first of the 5 taps nearest each position (int() floors the +16384) and their weights from the
    # table (the kernel at z = -2.5 .. 2.5 in 1 / SPLAT_TABLE_STEPS cells, one sample more past the end)
    s = SPLAT_TABLE_STEPS
    ci = int(c - 2.5) + 1
    u = (ci - c + 2.5) * s  # the first tap's place in the table, in (0, s]
    k = int(u)
    f = u - k
    g = 1.0 - f
    c0 = table[k] * g + table[k + 1] * f
    c1 = table[k + s] * g + table[k + s + 1] * f
    c2 = table[k + 2 * s] * g + table[k + 2 * s + 1] * f
    c3 = table[k + 3 * s] * g + table[k + 3 * s + 1] * f
    c4 = table[k + 4 * s] * g + table[k + 4 * s + 1] * f
    ri = int(rr - 2.5) + 1
    u = (ri - rr + 2.5) * s
    k = int(u)
    f = u - k
    g = 1.0 - f
    r0 = table[k] * g + table[k + 1] * f
    r1 = table[k + s] * g + table[k + s + 1] * f
    r2 = table[k + 2 * s] * g + table[k + 2 * s + 1] * f
    r3 = table[k + 3 * s] * g + table[k + 3 * s + 1] * f
    r4 = table[k + 4 * s] * g + table[k + 4 * s + 1] * f
    ci -= 16384
    ri -= 16384
    if ri >= 0 and ci >= 0 and ri < nr - 4 and ci < nc - 4:  # the usual case: all 25 inside
        _add5(out[ri], ci, r * r0, c0, c1, c2, c3, c4)
        _add5(out[ri + 1], ci, r * r1, c0, c1, c2, c3, c4)
        _add5(out[ri + 2], ci, r * r2, c0, c1, c2, c3, c4)
        _add5(out[ri + 3], ci, r * r3, c0, c1, c2, c3, c4)
        _add5(out[ri + 4], ci, r * r4, c0, c1, c2, c3, c4)
        return
    for dr in range(5):  # near the border: only the taps inside
        y = ri + dr
        if y < 0 or y >= nr:
            continue
        a = r * (r0 if dr == 0 else r1 if dr == 1 else r2 if dr == 2 else r3 if dr == 3 else r4)
        for dc in range(5):
            x = ci + dc
            if x < 0 or x >= nc:
                continue
            out[y, x] += a * (c0 if dc == 0 else c1 if dc == 1 else c2 if dc == 2 else c3 if dc == 3 else c4)


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def splat_residual(
    ijk,
    values,
    offsets,
    b0,
    b1,
    per_bin,
    wt_table,
    grid_start,
    grid_inv_step,
    floor,
    mode,
    lo,
    hi,
    soft,
    col_map,
    row_map,
    scale,
    table,
    scratch,
):  # pragma: no cover - compiled
    """scratch[thread] += scale * x (w(v) - w_t(v)), spread by the ES kernel (width 5, tabulated in ``table``), at
    (row_map, col_map) . (i, j, k, 1) for the voxels of bins b0..b1 (``offsets[b]`` is where bin b starts).

    w is the exact transfer function (mode 0 above, 1 below, 2 window; TransferFunction.weight), w_t the
    table interpolated as fill_basis_volumes interpolates the basis functions. ``per_bin`` (one value per
    bin, integer data), when not empty, holds scale * x (w - w_t) per bin and replaces that evaluation.
    ``scratch`` is (threads, rows, cols) float32, one image per thread (float64 images, 2 MB at 512^2, did not
    fit this machine's 1 MB L2; the residuals' sum in float32 is within 1e-6 of the image's peak).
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
                        _splat_one(out, ijk, q, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3, table)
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
                _splat_one(out, ijk, p, r, cm0, cm1, cm2, cm3, rm0, rm1, rm2, rm3, table)


@nb.njit(fastmath=True, cache=True, nogil=True, parallel=True)
def add_scratch(scratch, out):  # pragma: no cover - compiled
    """out += sum over threads of scratch (float32 images), leaving scratch zero for the next splat (one pass
    instead of a sum and a separate clear); rows in parallel."""
    t_count, nr, nc = scratch.shape
    for r in nb.prange(nr):
        for c in range(nc):
            s = np.float32(0.0)
            for t in range(t_count):
                s += scratch[t, r, c]
                scratch[t, r, c] = 0.0
            out[r, c] += s


@nb.njit(fastmath=True, cache=True, nogil=True)
def update_planes(planes, new, old, k_new, k_old):  # pragma: no cover - compiled
    """planes[ch] += k_new[ch] * new - k_old[ch] * old for the 3 colour planes (3, rows, cols), in one pass
    over each (fvr_core.classes: one class changed; 0.05 ms at 256^2 where NumPy's temporaries took 0.4)."""
    rows, cols = new.shape
    for ch in range(3):
        kn = k_new[ch]
        ko = k_old[ch]
        if kn == 0.0 and ko == 0.0:
            continue
        for r in range(rows):
            for c in range(cols):
                planes[ch, r, c] += kn * new[r, c] - ko * old[r, c]
