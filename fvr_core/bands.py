"""Exact edges: the voxels whose values lie near a transfer function's edge are rendered in the spatial domain.

A rank-limited value basis cannot follow a hard step: with 17 functions over a CT's 4000 HU it smears the
step over a few hundred HU and rings across the whole range, and along long rays through soft tissue the
small leaks add up (13.8 % image error at 700 HU on example_ct). Here the work is split:

* the basis represents the transfer function smoothed across each edge by a Gaussian of width ``s``
  (a smooth family: 17 functions follow it closely everywhere), and
* the voxels in the band of values ``edge +- K s`` around each edge (few, because ``s`` is chosen per edge so
  that the band holds at most ``budget`` voxels) are corrected exactly: their residual
  ``x (w - w_t)`` is splatted onto the image along the view (``VoxelBuckets.splat``).

The bands depend only on the edge positions and the value histogram, so the basis can be built for them
once. Voxels are grouped by value-grid bin (``ValueGrid``: bin ``n`` holds values in
``[start + n step, start + (n + 1) step)``), so a band is a contiguous run of bins and of grouped voxels.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np

from . import _kernels
from ._es import es_beta, es_kernel
from ._recent import remember
from .basis import ValueGrid
from .transfer import TransferFunction

__all__ = ["EdgeBands", "VoxelBuckets", "DEFAULT_BAND_BUDGET"]

#: the exact edges are splatted on a grid this many times finer than the image's pixels (sharing pixel [0, 0]),
#: by the ES kernel of ``_kernels.SPLAT_WIDTH`` (5) taps per axis, then taken to the pixel grid's band in Fourier
#: (``fvr_core.renderer``): within 1e-4 of the exact Fourier sums of the band-limited voxels (measured on white
#: points, aligned or not; the cubic B-spline with 4 taps was 5e-3, a bilinear splat on the pixels 0.44)
SPLAT_OVERSAMPLE = 2
#: the ES kernel's shape for that width and oversampling (FINUFFT's rule at sigma = 2: 2.30 per tap)
SPLAT_BETA = es_beta(_kernels.SPLAT_WIDTH, float(SPLAT_OVERSAMPLE))
#: that kernel at z = -2.5 .. 2.5 cells in steps of 1 / ``_kernels.SPLAT_TABLE_STEPS``, and one 0 more, for the
#: splat kernel's linear interpolation
SPLAT_TABLE = es_kernel(
    np.arange(_kernels.SPLAT_WIDTH * _kernels.SPLAT_TABLE_STEPS + 2) / _kernels.SPLAT_TABLE_STEPS
    - _kernels.SPLAT_WIDTH / 2,
    _kernels.SPLAT_WIDTH,
    SPLAT_BETA,
)

#: voxels corrected exactly per edge (5-8 ms of splatting per 10^5 voxels on two cores: 25 taps each)
DEFAULT_BAND_BUDGET = 250_000
#: a band spans K widths of the smoothing Gaussian either side of the edge (its tail there is 0.13 %)
K = 3.0
#: the widest smoothing, as a fraction of the value range (about 200 HU on a CT of 4400 HU)
S_MAX_FRACTION = 0.05


class Edge(NamedTuple):
    """One edge of a transfer function: a ramp from 0 to 1 (``sign`` +1) or 1 to 0 (-1) centred on ``centre``.

    ``width`` is the ramp's width (``soft``; 0 for a step), ``s`` the Gaussian smoothing the basis sees and
    ``bins`` the inclusive run of value bins corrected exactly (None when the band would exceed the budget).
    (A tuple, not a frozen dataclass: every threshold change makes one or two, and a tuple is made in a
    tenth of the time.)
    """

    centre: float
    width: float
    sign: float
    inclusive_high: bool  # a hard window edge at hi keeps v == hi
    s: float
    bins: tuple[int, int] | None


class EdgeBands:
    """Where each edge is smoothed for the basis and corrected exactly, chosen from the value histogram.

    Parameters
    ----------
    values : (n,) ndarray
        Value-grid nodes (``ValueGrid.values``, uniform).
    counts : (n,) ndarray
        Voxels per bin that carry weight (values above the floor), as grouped by :class:`VoxelBuckets`.
    budget : int
        Most voxels in one edge's band.
    s_max : float
        Widest smoothing in data units.
    """

    def __init__(
        self, values: np.ndarray, counts: np.ndarray, budget: int = DEFAULT_BAND_BUDGET, s_max: float | None = None
    ) -> None:
        self.values = np.asarray(values, dtype=float)
        self.start = float(self.values[0])
        self.step = float(self.values[1] - self.values[0]) if self.values.size > 1 else 1.0
        self.n = self.values.size
        self._grid = ValueGrid(self.start, self.step, self.n)
        self.budget = int(budget)
        span = float(self.values[-1] - self.values[0])
        self.s_max = S_MAX_FRACTION * span if s_max is None else float(s_max)
        self._cum = np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.int64))])
        self._recent: dict[TransferFunction, tuple[float, list[Edge], tuple | None]] = {}  # see _edges_packed

    # -------------------------------------------------------------------------------------- the rule
    def _bin(self, v: float) -> int:
        return self._grid.bin(float(v))  # type: ignore[return-value]

    def band_bins(self, lo: float, hi: float) -> tuple[int, int]:
        """Inclusive run of bins covering values ``lo..hi``."""
        return self._bin(lo), self._bin(hi)

    def count(self, bins: tuple[int, int]) -> int:
        return int(self._cum[bins[1] + 1] - self._cum[bins[0]])

    def smoothing(self, centre: float, width: float = 0.0) -> tuple[float, tuple[int, int] | None]:
        """(s, bins) for an edge: the widest s <= s_max whose band holds at most ``budget`` voxels (to a quarter
        of a bin; compiled: every threshold change asks once per edge)."""
        s, first, last = _kernels.edge_smoothing(
            self._cum,
            self.start,
            self.step,
            self.n - 1,
            self.budget,
            self.s_max,
            centre - 0.5 * width,
            centre + 0.5 * width,
            K,
        )
        return (0.0, None) if first < 0 else (s, (first, last))

    def edges(self, tf: TransferFunction) -> tuple[float, list[Edge]]:
        """(constant, edges) with ``w(v) = constant + sum sign * ramp(v)`` (the last few are remembered: a
        frame asks several times)."""
        return self._edges_packed(tf)[:2]

    def _edges_packed(self, tf: TransferFunction) -> tuple[float, list[Edge], tuple | None]:
        """edges(tf) and, when every edge is a hard step, the arguments of ``_kernels.smoothed_hard_weight``."""
        found = self._recent.get(tf)
        if found is None:
            const, edges = self._edges(tf)
            packed = None
            if all(e.width <= 0 for e in edges):
                packed = (
                    float(const),
                    np.array([[e.centre, e.sign, e.s, e.inclusive_high] for e in edges], dtype=float),
                )
            found = (const, edges, packed)
            self._recent = remember(self._recent, tf, found)
        return found

    def _edges(self, tf: TransferFunction) -> tuple[float, list[Edge]]:

        def edge(centre: float, sign: float, inclusive_high: bool = False) -> Edge:
            s, bins = self.smoothing(centre, tf.soft)
            return Edge(centre, tf.soft, sign, inclusive_high, s, bins)

        if tf.mode == "above":
            return 0.0, [edge(tf.lo, 1.0)]
        if tf.mode == "below":
            return 1.0, [edge(tf.lo, -1.0)]
        assert tf.hi is not None
        return 0.0, [edge(tf.lo, 1.0), edge(tf.hi, -1.0, inclusive_high=tf.soft <= 0)]

    def corrected_bins(self, tf: TransferFunction) -> list[tuple[int, int]]:
        """The merged inclusive bin runs whose voxels the image gets exactly for ``tf``."""
        runs = sorted(e.bins for e in self.edges(tf)[1] if e.bins is not None)
        merged: list[tuple[int, int]] = []
        for a, b in runs:
            if merged and a <= merged[-1][1] + 1:
                merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
            else:
                merged.append((a, b))
        return merged

    def corrected_mask(self, tf: TransferFunction) -> np.ndarray:
        """(n,) bool: the bins (grid nodes) corrected exactly for ``tf``."""
        mask = np.zeros(self.n, dtype=bool)
        for a, b in self.corrected_bins(tf):
            mask[a : b + 1] = True
        return mask

    # ------------------------------------------------------------------------------ what the basis fits
    def smoothed_weight(self, tf: TransferFunction, v: np.ndarray | None = None) -> np.ndarray:
        """w with each edge smoothed by its Gaussian (equal to w outside the bands, to 0.13 %)."""
        v = self.values if v is None else np.asarray(v, dtype=float)
        const, edges, packed = self._edges_packed(tf)
        if packed is not None:  # hard edges (the slider's threshold): compiled, one pass
            out = np.empty(v.shape)
            _kernels.smoothed_hard_weight(
                np.ascontiguousarray(v).reshape(-1),
                *packed,  # type: ignore[call-arg]
                out.reshape(-1),
            )
            return out
        out = np.full(v.shape, const, dtype=float)
        for e in edges:
            out += e.sign * smoothed_ramp(v, e.centre, e.width, e.s, high=e.inclusive_high)
        return out

    def smoothed_steps(self, taus: np.ndarray) -> np.ndarray:
        """(len(taus), n) smoothed hard steps at ``taus``: the family the SVD basis is built from."""
        return np.stack([smoothed_ramp(self.values, t, 0.0, self.smoothing(t)[0]) for t in taus])


def smoothed_ramp(v: np.ndarray, centre: float, width: float, s: float, high: bool = False) -> np.ndarray:
    """A 0-to-1 ramp at ``centre`` (a step, or a raised cosine of ``width``) convolved with a Gaussian of ``s``.

    ``high`` marks a hard step that includes ``v == centre`` on the low side (a window's upper edge).
    """
    v = np.asarray(v, dtype=float)
    if width <= 0:
        out = np.empty(v.shape)
        edge = np.array([[float(centre), 1.0, float(s), float(bool(high))]])
        _kernels.smoothed_hard_weight(np.ascontiguousarray(v).reshape(-1), 0.0, edge, out.reshape(-1))
        return out if out.ndim else out[()]
    with np.errstate(over="ignore"):  # a width of a few ulps: the ramp is a step (inf clips to 1)
        z = np.clip((v - (centre - width / 2.0)) / width, 0.0, 1.0)
    ramp = 0.5 - 0.5 * np.cos(np.pi * z)
    if s <= 0 or v.size < 2:
        return ramp
    # numerical convolution on the (uniform) grid, the ends held at 0 and 1
    step = float(v[1] - v[0])
    half = int(math.ceil(4.0 * s / step))
    if half < 1:
        return ramp
    t = np.arange(-half, half + 1) * step
    kernel = np.exp(-0.5 * (t / s) ** 2)
    kernel /= kernel.sum()
    padded = np.concatenate([np.full(half, ramp[0]), ramp, np.full(half, ramp[-1])])
    return _convolve_valid(padded, kernel)


def _convolve_valid(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """np.convolve(a, k, 'valid') by FFT: 0.2 ms where np.convolve takes 5 (s = 200 HU on a 1 HU grid).

    (scipy.signal.fftconvolve does the same, but importing scipy.signal costs 2 s at start-up.)"""
    n = a.size + k.size - 1
    size = 1 << (n - 1).bit_length()
    full = np.fft.irfft(np.fft.rfft(a, size) * np.fft.rfft(k, size), size)[:n]
    return full[k.size - 1 : a.size]


class VoxelBuckets:
    """The voxels above the floor grouped by value bin, with their indices, for splatting bands of values.

    Memory: 6 bytes per voxel (three uint16 indices), and 4 more for its float32 value unless
    ``keep_values`` is False (integer data on an integer grid: a voxel's bin is its value).

    ``counts`` (voxels above the floor per bin, e.g. from ``fvr_core.scan``) saves a pass over the data; the
    grouping runs slab by slab, reporting ``progress`` and raising ``fvr_core.scan.Cancelled`` when
    ``cancel()`` becomes True.
    """

    def __init__(
        self,
        data: np.ndarray,
        grid_start: float,
        grid_step: float,
        n_bins: int,
        floor: float,
        counts: np.ndarray | None = None,
        keep_values: bool = True,
        progress: Callable[[float], None] | None = None,
        cancel: Callable[[], bool] | None = None,
    ) -> None:
        from . import _scan
        from .scan import Cancelled, memory_order

        if max(data.shape) > 65535:
            raise ValueError(f"volume dimensions above 65535 are not supported (got {data.shape})")
        if counts is None:
            counts = np.zeros(n_bins, dtype=np.int64)
            _kernels.count_bins(data, grid_start, 1.0 / grid_step, floor, counts)
        counts = np.asarray(counts, dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        total = int(self.offsets[-1])
        self.ijk = np.empty((total, 3), dtype=np.uint16)
        self.values = np.empty(total if keep_values else 0, dtype=np.float32)
        view, perm = memory_order(data)
        cursor = self.offsets[:-1].copy()
        per = max(1, (4 << 20) // max(1, view.shape[1] * view.shape[2]))
        for a0 in range(0, view.shape[0], per):
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            _scan.bucket_voxels(
                view,
                a0,
                min(view.shape[0], a0 + per),
                np.asarray(perm, np.int64),
                grid_start,
                1.0 / grid_step,
                floor,
                cursor,
                self.ijk,
                self.values,
            )
            if progress is not None:
                progress(min(1.0, (a0 + per) / view.shape[0]))
        self.counts = counts
        self._scratch: np.ndarray | None = None  # per-thread float32 images of the splat, all zero between splats

    @classmethod
    def from_arrays(cls, offsets: np.ndarray, ijk: np.ndarray, values: np.ndarray) -> VoxelBuckets:
        """Buckets made earlier (the disk cache): ``offsets`` (n_bins + 1), ``ijk`` (n, 3) uint16, ``values``."""
        self = cls.__new__(cls)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.ijk = np.asarray(ijk)
        self.values = np.asarray(values)
        self.counts = np.diff(self.offsets)
        self._scratch = None
        return self

    @property
    def nbytes(self) -> int:
        return int(self.ijk.nbytes + self.values.nbytes + self.offsets.nbytes)

    @staticmethod
    def bytes_needed(n_voxels: int, value_bytes: int = 4) -> int:
        return (6 + int(value_bytes)) * int(n_voxels)

    def count(self, runs: list[tuple[int, int]]) -> int:
        return int(sum(self.offsets[b + 1] - self.offsets[a] for a, b in runs))

    def splat(
        self,
        runs: list[tuple[int, int]],
        tf: TransferFunction,
        wt_table: np.ndarray,
        grid_start: float,
        grid_step: float,
        floor: float,
        col_of_ijk: np.ndarray,
        row_of_ijk: np.ndarray,
        scale: float,
        out: np.ndarray,
        exact_bins: bool = False,
    ) -> int:
        """Add ``scale * x (w - w_t)`` of the voxels in ``runs`` to ``out`` (rows, cols) at their projections.

        ``col_of_ijk`` / ``row_of_ijk`` are (4,) affine maps from (i, j, k, 1) to fractional pixel positions;
        each voxel is spread by the ES kernel over 5 x 5 pixels (:data:`SPLAT_BETA`; its transform is what
        ``fvr_core.renderer`` divides out when it takes the splat, made on a grid :data:`SPLAT_OVERSAMPLE` times
        finer than its pixels, to the pixel grid's band). ``exact_bins``:
        every bin holds one value (integer data on an integer grid), so the residual is evaluated once per bin.
        Returns the number of voxels splatted.
        """
        mode = _kernels.MODES[tf.mode]
        hi = float(tf.hi) if tf.hi is not None else 0.0
        if exact_bins:
            v = grid_start + grid_step * np.arange(wt_table.size)
            per_bin = scale * np.maximum(v - floor, 0.0) * (tf.weight(v) - wt_table)
        else:
            per_bin = np.zeros(0)
        threads = numba.get_num_threads()
        if self._scratch is None or self._scratch.shape != (threads, *out.shape):
            self._scratch = np.zeros((threads, *out.shape), np.float32)  # kept zero by add_scratch
        n = 0
        for a, b in runs:
            count = int(self.offsets[b + 1] - self.offsets[a])
            if count:
                _kernels.splat_residual(
                    self.ijk,
                    self.values,
                    self.offsets,
                    a,
                    b,
                    per_bin,
                    wt_table,
                    grid_start,
                    1.0 / grid_step,
                    floor,
                    mode,
                    float(tf.lo),
                    hi,
                    float(tf.soft),
                    col_of_ijk,
                    row_of_ijk,
                    float(scale),
                    SPLAT_TABLE,
                    self._scratch,
                )
                n += count
        if n:
            _kernels.add_scratch(self._scratch, out)
        return n
