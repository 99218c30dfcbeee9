"""Estimate of the relative error of the image a user is looking at (docs/method.md, "The error estimate").

The truncated transfer function w_t leaks excluded tissue; along long rays through soft tissue these small
leaks add up while the kept bone is sparse, so a figure from the value histogram alone misleads. Instead the
exact and the truncated classified volumes of a strided subsample (about 2M voxels, :data:`ESTIMATE_BUDGET`) are
projected along the current view into coarse pixels, and the relative L2 norm of their difference is reported.
One compiled pass over the subsample per frame: 8.6-11.6 ms on the Visible Human head (0.5M voxels above the floor,
two cores, quiet).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from .basis import ValueBasis
from .shading import directional_derivative
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["ErrorEstimator", "ESTIMATE_BUDGET", "footprint_gap", "footprint_response", "shading_gain"]


#: voxels in the estimate's strided subsample: at 250k (every 6th voxel of a 1 mm head CT) its coarse pixels held
#: so few voxels that their noise doubled the estimate (head, 1 mm pixels: 0.041 where the measured truncation
#: error was 0.020 at 100 HU, 0.0073 against 0.0037 at -300 HU); at 2M (every 3rd) 1.2-1.6x, a pass of 9-12 ms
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
        depth_weight: tuple[float, float, np.ndarray] | None = None,
        shading: tuple[float, float] | None = None,
    ) -> float:
        """Relative L2 error ||P(g - g_t)|| / ||P(g)|| of the projection along ``rotation``'s view direction.

        ``weight_grid`` is the weight the image applies (w_t) at the basis grid's nodes; voxels in the value
        bins ``exact_bins`` (inclusive runs) are rendered exactly. Returns 0.0 when nothing is kept and
        nothing leaks, and ``inf`` when nothing is kept but some leaks.

        ``depth_weight`` (a, b, image centre): the depth-cued image's error, of the projections of
        (a + b z) g and (a + b z) g_t, z in mm along the view from the image plane through the centre (world
        mm): each voxel's difference weighted by the ramp at its own depth. ``shading`` (relief in mm, light
        angle in degrees): the shaded image's error, of P + relief dP/dL for both projections, the derivative
        taken on the estimate's coarse pixels by central differences: it sees an error as smooth as the basis's
        leakage (a depth-cued frame's, without exact edges), not one at the edges' scale (:func:`shading_gain`
        is for those)."""
        from . import _kernels

        proj, rows, cols = self._projection(rotation)
        vol = self._volume
        ramp = np.array([0.0, 0.0, 0.0, 1.0])  # (a + b z) = ramp[:3] . ijk + ramp[3]: 1 without a depth cue
        if depth_weight is not None:
            near, slope = float(depth_weight[0]), float(depth_weight[1])
            view = np.asarray(rotation, dtype=np.float64)[:, 2]
            origin = vol.world_from_index(np.zeros(3)) - np.asarray(depth_weight[2], dtype=np.float64)
            ramp = np.append(slope * (vol.index_to_world.T @ view), near + slope * float(origin @ view))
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
            ramp,
            numba.get_num_threads(),
        )
        if shading is not None:
            sums, diff = (self._shaded(im, cols, *shading) for im in (sums, diff))
        num = float(np.sqrt(np.dot(diff, diff)))
        den = float(np.sqrt(np.dot(sums, sums)))
        if den == 0.0:
            return 0.0 if num == 0.0 else math.inf
        return num / den

    def _shaded(self, flat: np.ndarray, cols: int, relief_mm: float, light_deg: float) -> np.ndarray:
        """``flat`` (the coarse pixels of :meth:`_projection`, rows of ``cols``) plus ``relief_mm`` times its derivative
        along the light (degrees from the image's right towards its down), spectrally as
        :func:`fvr_core.shading.shade` takes it, on the pixels padded with empty ones (no wrap-around)."""
        pad = 4
        image = np.pad(flat.reshape(-1, cols).T, pad)  # rows: the image's down, columns: its right
        out = image + relief_mm * directional_derivative(image, self.bin_size, light_deg)
        return out[pad:-pad, pad:-pad].T.ravel()


def shading_gain(shaded: np.ndarray, pixel_size: float, light_deg: float, relief_mm: float) -> float:
    """How much shading (:func:`fvr_core.shading.shade`: I + relief dI/dL) raises an image's relative error, from
    the shaded image's own spectrum: ||E + relief dE/dL|| / ||E|| over ||I + relief dI/dL|| / ||I||.

    For a real image ||I + r dI/dL||^2 = sum |I(f)|^2 (1 + (2 pi r f_L)^2) (the cross term vanishes), so each gain
    is 1 + r^2 times the mean of (2 pi f_L)^2 under the power spectrum. The image's |I(f)|^2 is the shaded one's
    divided by (1 + (2 pi r f_L)^2); the error's is taken one order rougher than the image's, |I(f)|^2 |f|:
    truncation leaks at the classified edges, finer than the image (measured on the head phantom and a CT,
    docs/method.md, "The error estimate": 0.7-1.6 of the measured gain where the truncation dominates; the
    image's own spectrum, |I(f)|^2, gave 0.55 of it; |I(f)|^2 |f|^2 up to 2.5 times it). 1.0 for no relief."""
    if relief_mm <= 0.0:
        return 1.0
    img = np.asarray(shaded, dtype=np.float64)
    rows, cols = img.shape
    power = np.abs(np.fft.rfft2(img)) ** 2
    fr = np.fft.fftfreq(rows, d=pixel_size)[:, None]
    fc = np.fft.rfftfreq(cols, d=pixel_size)[None, :]
    rad = math.radians(light_deg)
    lift = (2.0 * math.pi * relief_mm * (math.cos(rad) * fc + math.sin(rad) * fr)) ** 2
    # rfft2 holds each column frequency but 0 (and an even axis's Nyquist) once for two in the full spectrum
    weight = np.full(power.shape[1], 2.0)
    weight[0] = 1.0
    if cols % 2 == 0:
        weight[-1] = 1.0
    image_power = weight * power / (1.0 + lift)
    rough = image_power * np.sqrt(fr**2 + fc**2)
    den_i, den_e = float(image_power.sum()), float(rough.sum())
    if den_i <= 0.0 or den_e <= 0.0:
        return 1.0
    g_image = 1.0 + float((lift * image_power).sum()) / den_i
    g_error = 1.0 + float((lift * rough).sum()) / den_e
    return math.sqrt(g_error / g_image)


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
#: power beyond the band (which the image cannot show) in :func:`footprint_gap`: its outermost 1/16. A spectrum
#: that falls keeps falling beyond the band, so the nearer the band edge the shell, the less a flat extension of
#: it over-counts: from 0.375 up, the head CT at 2.97 voxels per pixel (-300 to 700 HU) had its shown frames'
#: readout 1.95-2.15x the error against the footprint average, now 0.81-0.85 of that; white spectra (a few
#: bright voxels, 2900 HU) and pixels as fine as the voxels are unchanged
SHELL = 0.46875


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
