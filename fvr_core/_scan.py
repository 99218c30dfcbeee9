"""Numba kernels that scan a volume once per question: value range, histogram, occupied box, voxels per bin.

Private (``fvr_core.scan`` validates and splits the work). Each kernel takes a C-ordered 3-D view of the
data (``view``; an F-ordered volume is passed transposed, so the innermost loop always reads consecutive
memory) and scans outer-axis slabs ``a0 <= a < a1`` in parallel, so callers can report progress and check
for cancellation between slabs. Per-thread partial results are summed by the caller.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._kernels import value_bin


@nb.njit(parallel=True, cache=True, nogil=True)
def value_range(view, a0, a1, lo, hi, bad):  # pragma: no cover - compiled
    """lo[t], hi[t]: min and max of the finite values of slab a0..a1 seen by thread t; bad[t]: NaN/Inf count."""
    _, nb_, nc = view.shape
    for a in nb.prange(a0, a1):
        t = nb.get_thread_id()
        mn = math.inf
        mx = -math.inf
        nbad = 0
        for b in range(nb_):
            row = view[a, b]
            for c in range(nc):
                v = np.float64(row[c])
                if v != v or v == math.inf or v == -math.inf:
                    nbad += 1
                    continue
                mn = min(mn, v)
                mx = max(mx, v)
        lo[t] = min(lo[t], mn)
        hi[t] = max(hi[t], mx)
        bad[t] += nbad


@nb.njit(parallel=True, cache=True, nogil=True)
def histogram_box_counts(view, a0, a1, start, inv_step, n_grid, floor, hist, counts, box):  # pragma: no cover
    """Per thread t: hist[t] += voxels per grid node (each value split linearly between its two nodes, clipped
    to the grid, as ``basis.histogram``); counts[t, bin] += voxels above the floor per value bin
    (``_kernels.value_bin``); box[t] = (min, max) over the view's
    three axes of the voxels above the floor (box[t, 0, :] minima, box[t, 1, :] maxima)."""
    _, nb_, nc = view.shape
    top = n_grid - 1.000001
    n_bins = counts.shape[1]
    for a in nb.prange(a0, a1):
        t = nb.get_thread_id()
        h = hist[t]
        cnt = counts[t]
        amin = box[t, 0, 0]
        amax = box[t, 1, 0]
        bmin = box[t, 0, 1]
        bmax = box[t, 1, 1]
        cmin = box[t, 0, 2]
        cmax = box[t, 1, 2]
        for b in range(nb_):
            row = view[a, b]
            for c in range(nc):
                v = np.float64(row[c])
                if not math.isfinite(v):  # counted by value_range; int(NaN) would index anywhere
                    continue
                pos = (v - start) * inv_step
                if pos < 0.0:
                    pos = 0.0
                elif pos > top:
                    pos = top
                i = int(pos)
                f = pos - i
                h[i] += 1.0 - f
                h[i + 1] += f
                if v - floor > 0.0:
                    k = value_bin(v, start, inv_step, n_bins)
                    cnt[k] += 1
                    if a < amin:
                        amin = a
                    if a > amax:
                        amax = a
                    if b < bmin:
                        bmin = b
                    if b > bmax:
                        bmax = b
                    if c < cmin:
                        cmin = c
                    if c > cmax:
                        cmax = c
        box[t, 0, 0] = amin
        box[t, 1, 0] = amax
        box[t, 0, 1] = bmin
        box[t, 1, 1] = bmax
        box[t, 0, 2] = cmin
        box[t, 1, 2] = cmax


@nb.njit(cache=True, nogil=True)
def bucket_voxels(view, a0, a1, perm, start, inv_step, floor, cursor, ijk, values):  # pragma: no cover
    """Counting sort of the voxels above the floor of slab a0..a1 by value bin: voxel (a, b, c) of the view is
    index perm-mapped (ijk[p, perm[0]] = a, ...); cursor[bin] is the next free slot of each bin. ``values``
    (float32) gets the values unless it is empty (integer data on an integer grid: the bin is the value)."""
    _, nb_, nc = view.shape
    n_bins = cursor.shape[0]
    keep = values.shape[0] > 0
    for a in range(a0, a1):
        for b in range(nb_):
            row = view[a, b]
            for c in range(nc):
                v = np.float64(row[c])
                if v - floor > 0.0:
                    k = value_bin(v, start, inv_step, n_bins)
                    p = cursor[k]
                    cursor[k] = p + 1
                    ijk[p, perm[0]] = a
                    ijk[p, perm[1]] = b
                    ijk[p, perm[2]] = c
                    if keep:
                        values[p] = v
