"""Estimate of the relative error of the image a user is looking at (docs/method.md, "The error estimate").

The truncated transfer function w_t leaks excluded tissue; along long rays through soft tissue these small
leaks add up while the kept bone is sparse, so a figure from the value histogram alone misleads. Instead the
exact and the truncated classified volumes of a strided subsample (about 250k voxels) are projected along the
current view by splatting into coarse pixels, and the relative L2 norm of their difference is reported.
This costs a few milliseconds per transfer-function change (the splat indices are cached per view).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .basis import ValueBasis
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["ErrorEstimator"]


class ErrorEstimator:
    """Spatial-domain estimate of the FVR image's relative L2 error for a view and transfer function.

    Parameters
    ----------
    volume : Volume
    floor : float
    basis : ValueBasis
    budget : int, optional
        Approximate number of voxels in the subsample.
    """

    def __init__(self, volume: Volume, floor: float, basis: ValueBasis, budget: int = 250_000) -> None:
        spacing = np.asarray(volume.spacing)
        shape = np.asarray(volume.shape)
        # strides giving a near-isotropic subsample of about `budget` voxels
        target = (np.prod(shape * spacing) / budget) ** (1.0 / 3.0)
        strides = np.maximum(1, np.round(target / spacing)).astype(int)
        sub = volume.data[:: strides[0], :: strides[1], :: strides[2]]
        ii, jj, kk = np.meshgrid(*(np.arange(0, n, s) for n, s in zip(shape, strides)), indexing="ij")
        ijk = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1).astype(float)
        v = sub.ravel().astype(float)
        x = np.maximum(v - floor, 0.0)
        keep = x > 0
        self._world = volume.world_from_index(ijk[keep]) - volume.center
        self._v = v[keep]
        self._x = x[keep]
        self.bin_size = float(np.max(strides * spacing))
        self.strides = tuple(int(s) for s in strides)
        self._basis = basis
        self._pos = basis.grid.position(self._v)
        self._idx = np.floor(self._pos).astype(np.int64)
        self._frac = self._pos - self._idx
        self._bin = basis.grid.bin(self._v)  # value bins as fvr_core.bands groups voxels
        self._rot_key: bytes | None = None
        self._bins: np.ndarray | None = None
        self._n_bins = 0

    def _splat_bins(self, rotation: np.ndarray) -> tuple[np.ndarray, int]:
        key = np.asarray(rotation).round(9).tobytes()
        if key != self._rot_key:
            uv = self._world @ rotation[:, :2]
            ij = np.floor(uv / self.bin_size).astype(np.int64)
            ij -= ij.min(axis=0)
            ncol = int(ij[:, 1].max()) + 1
            self._bins = ij[:, 0] * ncol + ij[:, 1]
            self._n_bins = int(self._bins.max()) + 1
            self._rot_key = key
        return self._bins, self._n_bins  # type: ignore[return-value]

    def estimate(
        self,
        rotation: np.ndarray,
        transfer: TransferFunction,
        weight_grid: np.ndarray,
        exact_bins: Sequence[tuple[int, int]] = (),
    ) -> float:
        """Relative L2 error ||P(g - g_t)|| / ||P(g)|| of the projection along ``rotation``'s view direction.

        ``weight_grid`` is the weight the image applies (w_t) at the basis grid's nodes; voxels in the value
        bins ``exact_bins`` (inclusive runs) are rendered exactly. Returns 0.0 when nothing is kept and
        nothing leaks, and ``inf`` when nothing is kept but some leaks.
        """
        bins, n = self._splat_bins(rotation)
        wt_grid = np.asarray(weight_grid, dtype=float)
        wt = wt_grid[self._idx] * (1.0 - self._frac) + wt_grid[np.minimum(self._idx + 1, wt_grid.size - 1)] * self._frac
        w = transfer.weight(self._v)
        for a, b in exact_bins:
            inside = (self._bin >= a) & (self._bin <= b)
            wt[inside] = w[inside]
        exact = np.bincount(bins, weights=self._x * w, minlength=n)
        diff = np.bincount(bins, weights=self._x * (w - wt), minlength=n)
        num = float(np.sqrt(np.dot(diff, diff)))
        den = float(np.sqrt(np.dot(exact, exact)))
        if den == 0.0:
            return 0.0 if num == 0.0 else math.inf
        return num / den
