"""Estimate of the relative error of the image a user is looking at (docs/method.md, "The error estimate").

The truncated transfer function w_t leaks excluded tissue; along long rays through soft tissue these small
leaks add up while the kept bone is sparse, so a figure from the value histogram alone misleads. Instead the
exact and the truncated classified volumes of a strided subsample (about 2M voxels, :data:`ESTIMATE_BUDGET`) are
projected along the current view into coarse pixels, and the relative L2 norm of their difference is reported.
One compiled pass over the subsample, 4-6 ms per frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from .basis import ValueBasis
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["ErrorEstimator", "ESTIMATE_BUDGET", "footprint_gap", "footprint_response"]


#: voxels in the estimate's strided subsample: at 250k (every 6th voxel of a 1 mm head CT) its coarse pixels held
#: so few voxels that their noise doubled the estimate (head, 1 mm pixels: 0.041 where the measured truncation
#: error was 0.020 at 100 HU, 0.0073 against 0.0037 at -300 HU); at 2M (every 3rd) 1.2-1.6x, a pass of 4-6 ms
ESTIMATE_BUDGET = 2_000_000


class ErrorEstimator:
    """Spatial-domain estimate of the FVR image's relative L2 error for a view and transfer function.

    Parameters
    ----------
    volume : Volume
    floor : float
    basis : ValueBasis
    budget : int, optional
        Approximate number of voxels in the subsample (10 bytes each: int16 indices and a float32 value).
    """

    def __init__(self, volume: Volume, floor: float, basis: ValueBasis, budget: int = ESTIMATE_BUDGET) -> None:
        spacing = np.asarray(volume.spacing)
        shape = np.asarray(volume.shape)
        # strides giving a near-isotropic subsample of about `budget` voxels
        target = (np.prod(shape * spacing) / budget) ** (1.0 / 3.0)
        strides = np.maximum(1, np.round(target / spacing)).astype(int)
        sub = volume.data[:: strides[0], :: strides[1], :: strides[2]]
        keep = (sub.astype(np.float64) - floor > 0).ravel()  # at or below the floor: nothing to classify
        grids = np.meshgrid(*(np.arange(0, n, s, dtype=np.int16) for n, s in zip(shape, strides)), indexing="ij")
        self._ijk = np.stack([g.ravel()[keep] for g in grids], axis=1)
        self._v = np.ascontiguousarray(sub.ravel()[keep], dtype=np.float32)
        self._volume = volume
        self._floor = float(floor)
        self.bin_size = float(np.max(strides * spacing))
        self.strides = tuple(int(s) for s in strides)
        self._basis = basis
        self._rot_key: bytes | None = None
        self._proj = np.zeros((2, 4))
        self._bins_shape = (1, 1)

    def _projection(self, rotation: np.ndarray) -> tuple[np.ndarray, int, int]:
        """(proj, rows, cols) of the coarse pixels for ``rotation`` (``_kernels.estimate_sums``)."""
        key = np.asarray(rotation).round(9).tobytes()
        if key != self._rot_key:
            vol = self._volume
            axes = np.asarray(rotation, dtype=np.float64)[:, :2]  # the image's right and down
            a = vol.index_to_world
            origin = vol.world_from_index(np.zeros(3)) - vol.center
            corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * (
                np.asarray(vol.shape) - 1
            )
            uv = (corners @ a.T + origin) @ axes
            low = uv.min(axis=0)
            self._proj = np.column_stack([(a.T @ axes).T, origin @ axes - low])
            size = np.floor((uv.max(axis=0) - low) / self.bin_size).astype(int) + 1
            self._bins_shape = (int(size[0]), int(size[1]))
            self._rot_key = key
        return self._proj, *self._bins_shape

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
        from . import _kernels

        proj, rows, cols = self._projection(rotation)
        grid = self._basis.grid
        exact = np.zeros(grid.n, dtype=np.bool_)
        for a, b in exact_bins:
            exact[max(a, 0) : b + 1] = True
        sums, diff = _kernels.estimate_sums(
            self._ijk,
            self._v,
            proj,
            self.bin_size,
            cols,
            rows,
            self._floor,
            float(grid.start),
            1.0 / float(grid.step),
            int(grid.n),
            np.ascontiguousarray(weight_grid, dtype=np.float64),
            exact,
            _kernels.MODES[transfer.mode],
            float(transfer.lo),
            float(transfer.hi) if transfer.hi is not None else 0.0,
            float(transfer.soft),
            numba.get_num_threads(),
        )
        num = float(np.sqrt(np.dot(diff, diff)))
        den = float(np.sqrt(np.dot(sums, sums)))
        if den == 0.0:
            return 0.0 if num == 0.0 else math.inf
        return num / den


def footprint_response(n: int, real: bool = False) -> np.ndarray:
    """Per DFT bin of an n-pixel axis: the transfer function of the average over one pixel, sinc(f) (f in
    cycles per pixel). Within the band it takes an FVR image (the projection band-limited to its pixel grid) to
    the exact projection averaged over each pixel's footprint."""
    f = np.fft.rfftfreq(n) if real else np.fft.fftfreq(n)
    return np.sinc(f)


def _folded_response(n: int, voxels_per_pixel: float, real: bool = False) -> np.ndarray:
    """Per DFT bin f of an n-pixel axis: the sum of sinc^2(f + k) over k != 0 with |f + k| <= r / 2 (the data's
    band in cycles per pixel, r = pixel size / voxel spacing): how much of a flat spectrum beyond the pixel
    grid's band, detail the pixels cannot show, the footprint folds back onto the bin."""
    f = np.fft.rfftfreq(n) if real else np.fft.fftfreq(n)
    r = float(voxels_per_pixel)
    out = np.zeros_like(f)
    for k in range(1, int(math.ceil(r / 2 + 0.5)) + 1):
        for g in (f + k, f - k):
            out += np.where(np.abs(g) <= r / 2, np.sinc(g) ** 2, 0.0)
    return out


#: the outer part of the pixel grid's band (cycles per pixel, max over the axes) whose mean power stands for the
#: power beyond the band (which the image cannot show) in :func:`footprint_gap`
SHELL = 0.375


def footprint_gap(
    image: np.ndarray, voxels_per_pixel: float, filtered: bool = False, shown: np.ndarray | None = None
) -> float:
    """Estimated relative L2 distance between an FVR image and the exact projection (of the band-limited voxel
    model, the renderer's) averaged over each pixel's footprint, from the image's own spectrum: its ringing and
    resolution.

    Within the pixel grid's band the footprint-averaged projection has the spectrum H B, where B is the image
    band-limited to its pixel grid (``image``) and H :func:`footprint_response`; the shown image is B, or with
    ``filtered`` :func:`fvr_core.antialias.suppress_ringing` of it (H, a taper where it would ring, a clip at 0),
    whose difference from H B is counted exactly, in the image. Beyond the band, up to the data's own
    resolution (``voxels_per_pixel`` / 2 cycles per pixel, where the pixels are coarser than the voxels), the
    projection has detail the pixels cannot show, which the footprint folds back: its power is taken as flat at
    the mean power of the band's outer shell (|f| >= :data:`SHELL`), high for smooth images (little power there)
    and right for sharp, sparse ones (a few bright voxels are white).

    Returns sqrt((||T B - H B||^2 + F) / (||H B||^2 + F)), F the folded power.

    Parameters
    ----------
    image : (rows, cols) ndarray of float32
        The FVR image before any filter (line integrals).
    voxels_per_pixel : float
        Pixel size over the finest voxel spacing in the image plane.
    filtered : bool
        Whether the image is shown through :func:`fvr_core.antialias.suppress_ringing` (told ``voxels_per_pixel``).
    shown : (rows, cols) ndarray, optional
        With ``filtered``: that filtered image, where the caller has it already (else it is computed here).
    """
    img = np.asarray(image, dtype=np.float64)
    rows, cols = img.shape
    spec = np.fft.rfft2(img)
    r = float(voxels_per_pixel)
    hr, hc = footprint_response(rows), footprint_response(cols, real=True)
    h = hr[:, None] * hc[None, :]
    power = np.abs(spec) ** 2
    # rfft2 holds each column frequency but 0 (and Nyquist) once for two in the full spectrum: weight them so
    weight = np.full(spec.shape[1], 2.0)
    weight[0] = 1.0
    if cols % 2 == 0:
        weight[-1] = 1.0
    weight = np.broadcast_to(weight, spec.shape)
    if filtered:  # shown: suppress_ringing's image, whose difference from H B is counted in the image, exactly
        if shown is None:
            from .antialias import suppress_ringing

            shown = suppress_ringing(img, r)
        diff = np.asarray(shown, dtype=np.float64) - np.fft.irfft2(spec * h, s=img.shape)
        num = float(np.sum(diff * diff)) * rows * cols  # Parseval: the spectral sums are rows x cols times larger
    else:
        num = float(np.sum(weight * (1.0 - h) ** 2 * power))
    den = float(np.sum(weight * h**2 * power))
    if r > 1.0:
        fr, fc = np.abs(np.fft.fftfreq(rows)), np.fft.rfftfreq(cols)
        shell = np.maximum(fr[:, None], fc[None, :]) >= SHELL
        level = float(np.sum(weight[shell] * power[shell]) / np.sum(weight[shell]))
        ar = hr**2 + _folded_response(rows, r)
        ac = hc**2 + _folded_response(cols, r, real=True)
        folded = level * float(np.sum(weight * (ar[:, None] * ac[None, :] - h**2)))
        num += folded
        den += folded
    return math.sqrt(num / den) if den > 0 else 0.0
