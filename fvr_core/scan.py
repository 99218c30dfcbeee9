"""One look at a volume's values before its spectra are built: range, histogram, occupied box, voxels per bin.

Two passes over the data (numba, both cores, no copies): the value range (which fixes the value grid and,
for data without units, the floor), then the histogram on that grid, the box of the voxels above the floor
(voxels at or below it weigh nothing in any image, so the spectra need only that box) and the voxels above
the floor per value bin (what exact edges group). Each pass goes slab by slab, reporting progress and
checking ``cancel`` between slabs (a few tens of milliseconds each on a 512 x 512 x 234 CT).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from . import _scan
from .basis import ValueGrid

__all__ = ["VolumeScan", "scan_volume", "memory_order"]


@dataclass(frozen=True, eq=False)
class VolumeScan:
    """What :func:`scan_volume` found.

    ``box_lo`` / ``box_shape``: the smallest index box holding every voxel above the floor (the whole volume
    when none is). ``counts[b]``: voxels above the floor in value bin b of ``grid``.
    """

    vmin: float
    vmax: float
    nonfinite: int
    floor: float
    grid: ValueGrid
    hist: np.ndarray
    counts: np.ndarray
    box_lo: tuple[int, int, int]
    box_shape: tuple[int, int, int]

    @property
    def above_floor(self) -> int:
        return int(self.counts.sum())


def memory_order(data: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int]]:
    """A view of ``data`` whose last axis is the one stored fastest, and ``perm``: view axis a is data axis
    perm[a] (an F-ordered volume, as NRRD and NIfTI store them, is scanned transposed)."""
    if data.flags.f_contiguous and not data.flags.c_contiguous:
        return data.T, (2, 1, 0)
    return data, (0, 1, 2)


class Cancelled(Exception):
    """The scan's ``cancel`` callback returned True."""


def _slabs(n: int, per_slab: int) -> list[tuple[int, int]]:
    step = max(1, per_slab)
    return [(a, min(n, a + step)) for a in range(0, n, step)]


def scan_volume(
    data: np.ndarray,
    floor: float | Callable[[float], float],
    progress: Callable[[float], None] | None = None,
    cancel: Callable[[], bool] | None = None,
) -> VolumeScan:
    """Scan ``data`` (3-D, real). ``floor`` is a value, or a rule giving it from the data minimum.

    Raises :class:`Cancelled` when ``cancel()`` becomes True; ``progress(fraction)`` goes from 0 to 1.
    """
    report = progress or (lambda f: None)
    stop = cancel or (lambda: False)
    view, perm = memory_order(data)
    threads = numba.get_num_threads()
    # slabs of about 4 million voxels: tens of milliseconds each
    per = max(1, (4 << 20) // max(1, view.shape[1] * view.shape[2]))
    slabs = _slabs(view.shape[0], per)
    lo = np.full(threads, math.inf)
    hi = np.full(threads, -math.inf)
    bad = np.zeros(threads, np.int64)
    for i, (a0, a1) in enumerate(slabs):
        if stop():
            raise Cancelled("cancelled")
        _scan.value_range(view, a0, a1, lo, hi, bad)
        report(0.3 * (i + 1) / len(slabs))
    vmin, vmax = float(lo.min()), float(hi.max())
    if not math.isfinite(vmin):  # no finite value at all
        vmin = vmax = 0.0
    the_floor = float(floor(vmin) if callable(floor) else floor)
    grid = ValueGrid.for_data(data, vmin, vmax)
    hist = np.zeros((threads, grid.n + 1))
    counts = np.zeros((threads, grid.n), np.int64)
    box = np.empty((threads, 2, 3), np.int64)
    box[:, 0, :] = np.iinfo(np.int64).max
    box[:, 1, :] = -1
    for i, (a0, a1) in enumerate(slabs):
        if stop():
            raise Cancelled("cancelled")
        _scan.histogram_box_counts(view, a0, a1, grid.start, 1.0 / grid.step, grid.n, the_floor, hist, counts, box)
        report(0.3 + 0.7 * (i + 1) / len(slabs))
    mins = box[:, 0, :].min(axis=0)
    maxs = box[:, 1, :].max(axis=0)
    shape = data.shape
    if maxs[0] < 0:  # nothing above the floor
        box_lo, box_shape = (0, 0, 0), (int(shape[0]), int(shape[1]), int(shape[2]))
    else:
        lo_v = [0, 0, 0]
        sh_v = [0, 0, 0]
        for a in range(3):
            lo_v[perm[a]] = int(mins[a])
            sh_v[perm[a]] = int(maxs[a] - mins[a] + 1)
        box_lo, box_shape = (lo_v[0], lo_v[1], lo_v[2]), (sh_v[0], sh_v[1], sh_v[2])
    return VolumeScan(
        vmin, vmax, int(bad.sum()), the_floor, grid, hist.sum(axis=0)[: grid.n], counts.sum(axis=0), box_lo, box_shape
    )
