"""Ringing suppression for FVR images: a Gaussian taper of the image's own spectrum.

An FVR image is the projection band-limited to its pixel grid: its slice of the spectra ends sharply at the
image's Nyquist frequency. Where the volume has edges sharper than a pixel the image rings: a step overshoots
by about 9 %, a structure thinner than a pixel gets side lobes of -22 % of its peak, and line integrals go
negative outside the object. Multiplying the image's spectrum by ``exp(-(f / (sigma f_N))^2 / 2)`` (f_N the
image's Nyquist frequency, per axis) trades a little resolution for almost no ringing: step overshoot 0.8 %,
side lobes -5.6 %, point-spread FWHM 1.44 pixels instead of 1.19 (``sigma = 0.6``, measured on a fine 1-D grid).

Measured on refined default views (front and side, 256 px) against the exact projection at the pixel centres:
the Visible Human DICOM slab (8 slices of 1 mm under 2.83 mm pixels) went from -12.6 % to -1.5 % negative
lobes; ct_cropped (300 HU) from 4.6-5.7 % to 3.1-4.1 % error, its negatives from -3.8..-6.8 % to -0.8..-1.2 %;
but bonsai (70, fine branches the pixels resolve) from 2.3-2.4 % to 4.7-5.0 %.

What ``FourierRenderer.render(..., antialias=True)`` (``fvr render --antialias``, View > Suppress ringing, on by
default in the viewer) applies is :func:`suppress_ringing`: :func:`footprint_filter` (the image as the exact
projection averaged over each pixel's footprint shows it within the band), tapered by a Gaussian where that
alone still rings, then a clip at 0. Measured by ``benchmarks/bench_fidelity.py`` (the head at 2 mm, ct_cropped,
example_ct; -300..700 HU, front and side, three geometries), the footprint filter alone is nearer the footprint
average of the band-limited voxel model than the plain image in 67 of 72 cases (median 0.34-0.96 % vs 2.1-3.1 %)
and nearer that of the trilinear voxels in all 72 (median 4.0-7.5 % vs 6.7-10.1 %) (measured before the taper;
dense images like those are barely tapered: the head at 300-1500 HU moves by under 0.001 in L2F). But it is
still 0.64 at the Nyquist frequency and 0 beyond: a sharp band edge. Where the kept voxels are
a few dots under pixels coarser than the voxels (the head at 2900-3063 HU, fillings and dense bone, in the
viewer's default 256^2 over the diagonal: 2.97 mm pixels) that edge draws a cross of ringing through each dot,
2.5-5x what the footprint average itself has (issue 14).

The taper is chosen by measurement (settled frames, front and side, against ``footprint_projection`` F and the
trilinear 4 x 4-ray footprint average S, ``fvr_core.reference``). Ringing: where S is empty (below 1e-3 of its
peak and 2 pixels away from where it is not), E = the image's norm there over its whole norm, P = its largest
value there over S's peak; L2F = relative L2 distance to F. Candidates on the head at 2900 HU (2.97 mm pixels):
footprint filter alone E 0.10-0.11, L2F 0.33-0.35; x raised cosine over the last 20/50/70 % of the band per axis
E 0.065-0.074 / 0.057-0.071 / 0.016, L2F 0.39-0.43 / 0.51-0.55 / 0.59-0.64; x radial raised cosine over the last
50/70 % E 0.048-0.056 / 0.011, L2F 0.58-0.62 / 0.65-0.69; x Gaussian sigma 0.5/0.6/0.8 E 0.018 / 0.031-0.033 /
0.053-0.056, L2F 0.64-0.68 / 0.56-0.60 / 0.46-0.51; the footprint average F itself E 0.021. Every taper costs
resolution (L2F), and on pixels as fine as the voxels or on dense images (the head at 300-1500 HU: E 0.004-0.013
with L2F 0.03-0.08) every one is worse than none, so the taper is adaptive (:func:`ringing_sigma`): a Gaussian
of 0.5 x Nyquist (smooth, no kink) at full strength where the spectrum reaches the band edge (:func:`edge_power`
>= 0.3; a few dots 0.7-1, the head at 300-1500 HU 0.01-0.06) on pixels 2 or more voxels wide, none at 1 voxel
per pixel or below, linear in between. Measured, E/P (L2F), before -> now:

=============================  ===========  ===================  ===================
case (voxels per pixel)        F itself     footprint filter     suppress_ringing
=============================  ===========  ===================  ===================
head 2900 HU front (2.97)      0.021/0.006  0.108/0.045 (0.33)   0.019/0.004 (0.64)
head 2900 HU side (2.97)       0.021/0.007  0.102/0.043 (0.35)   0.018/0.004 (0.68)
head 3063 HU front (2.97)      0.069/0.030  0.174/0.081 (0.51)   0.030/0.008 (0.67)
head 3063 HU side (2.97)       0.068/0.030  0.159/0.070 (0.51)   0.027/0.006 (0.67)
head 2900/3063 HU, 1 mm (1.0)  0.006-0.013  0.003-0.007 (0.02-0.04) unchanged
head 1500 HU front (2.97)      0.002/0.002  0.013/0.014 (0.082)  0.012/0.013 (0.083)
head 300 HU front/side (2.97)  0.000/0.001  0.004/0.010 (0.028-0.031) unchanged
bonsai 30, 70 (1.73, 1.0)      0.001/0.004  0.001/0.004 (0.002-0.025) unchanged
phantom 300, 2400 HU           0.01-0.03    0.01-0.02 (0.015-0.032) unchanged
dots in water, 36 px (3.08)    0.033/0.011  0.080/0.028 (0.53)   0.014/0.003 (0.72)
dots in water, 64 px (1.73)    0.021/0.006  0.068/0.042 (0.30)   0.026/0.011 (0.54)
2 mm slab edge-on, 36 px (2.5) 0.002/0.001  0.081/0.075 (0.23)   0.013/0.008 (0.17)
2 mm slab edge-on, 64 px (1.4) 0.008/0.006  0.054/0.040 (0.10)   0.042/0.029 (0.087)
=============================  ===========  ===================  ===================

At a sparse threshold the dots are then about 2-3 pixels wide instead of 1-2 (L2F up from 0.33 to 0.64: the
in-band image cannot hold a dot narrower than a pixel without the band edge's ringing). A finer internal grid
would do better on both counts (rendered at half the pixel size, footprint-filtered there and averaged 2 x 2:
E/P 0.045-0.049/0.019-0.020 with L2F 0.14-0.16 at 2900 HU, L2F 0.004 at 300 HU and 0.02 at 1500 HU), at 4x the
pixels of every frame; not done here (the viewer prepares views on the pixel grid itself). The filter costs
2-4 ms at 256^2 (the footprint filter alone 2-3 ms; a shared, loaded 2-core machine).

The filter is applied to the finished image (after any exact-edge correction), so it treats every part of the
image alike; it keeps the image's sum (the DC term) exactly. The field of view (the volume's diagonal) leaves
room around the object, so the periodic convolution does not wrap the object onto itself.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

__all__ = [
    "ANTIALIAS_SIGMA",
    "COARSE_FULL",
    "EDGE_FULL",
    "RINGING_SIGMA",
    "antialias",
    "edge_power",
    "footprint_filter",
    "ringing_sigma",
    "suppress_ringing",
]

#: width of the Gaussian taper, as a fraction of the image's Nyquist frequency
ANTIALIAS_SIGMA = 0.6
#: width of :func:`suppress_ringing`'s taper at full strength (fraction of the Nyquist frequency, per axis)
RINGING_SIGMA = 0.5
#: :func:`edge_power` from which the taper is at full strength (a few dots: 0.7-1; head at 300-1500 HU: < 0.06)
EDGE_FULL = 0.3
#: voxels per pixel from which the taper is at full strength (none at 1 and below: the pixels hold the data)
COARSE_FULL = 2.0
#: the band's outer part (cycles per pixel, either axis) whose power :func:`edge_power` compares with the whole
EDGE_SHELL = 0.375


def _taper(n: int, sigma: float, real: bool = False) -> np.ndarray:
    f = np.fft.rfftfreq(n) if real else np.fft.fftfreq(n)
    u = 2.0 * np.abs(f)  # 1 at the Nyquist frequency
    return np.exp(-0.5 * (u / sigma) ** 2)


def antialias(image: np.ndarray, sigma: float = ANTIALIAS_SIGMA) -> np.ndarray:
    """The image with its spectrum tapered by a Gaussian of ``sigma`` x Nyquist per axis (float32, same shape).

    Parameters
    ----------
    image : (rows, cols) array_like
        An FVR image (line integrals on its pixel grid).
    sigma : float
        Taper width as a fraction of the Nyquist frequency, 0.2..4 (larger: sharper, more ringing).
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 2:
        raise ValueError(f"`image` must be a 2-D image of at least 2 x 2 pixels, got shape {img.shape}")
    if not (0.2 <= float(sigma) <= 4.0):
        raise ValueError(f"`sigma` must be between 0.2 and 4 (fraction of the Nyquist frequency), got {sigma}")
    rows, cols = img.shape
    window = _taper(rows, sigma)[:, None] * _taper(cols, sigma, real=True)[None, :]
    return np.fft.irfft2(np.fft.rfft2(img) * window, s=img.shape).astype(np.float32)


def footprint_filter(image: np.ndarray) -> np.ndarray:
    """The image as the exact projection averaged over each pixel's footprint shows it within the image's
    band: its spectrum times sinc(f_r) sinc(f_c) (f in cycles per pixel; :func:`fvr_core.estimate.footprint_response`),
    float32, same shape. It keeps the image's sum.

    Parameters
    ----------
    image : (rows, cols) array_like
        An FVR image (line integrals on its pixel grid).
    """
    from .estimate import footprint_response

    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 2:
        raise ValueError(f"`image` must be a 2-D image of at least 2 x 2 pixels, got shape {img.shape}")
    rows, cols = img.shape
    window = (footprint_response(rows)[:, None] * footprint_response(cols, real=True)[None, :]).astype(np.float32)
    # scipy.fft keeps float32 (numpy's FFT computes in float64): 4-5x faster at 560^2, on every shown frame
    spectrum = scipy.fft.rfft2(img, workers=-1)
    spectrum *= window
    return scipy.fft.irfft2(spectrum, s=img.shape, workers=-1).astype(np.float32, copy=False)


def edge_power(spectrum: np.ndarray, shape: tuple[int, int]) -> float:
    """Mean power of the outer band (|f| >= :data:`EDGE_SHELL` cycles per pixel on either axis) over the mean
    power of the whole band, from the ``rfft2`` (rows x cols // 2 + 1) of an image of ``shape``: about 1 for a
    few bright dots (a flat spectrum: all of it reaches the band edge), 0.01-0.06 for bone and soft tissue on the
    head."""
    power = np.abs(spectrum) ** 2  # float32 (complex64 in)
    total = float(power.sum(dtype=np.float64))
    if not total > 0.0:
        return 0.0
    inner_r = np.abs(np.fft.fftfreq(shape[0])) < EDGE_SHELL
    inner_c = np.fft.rfftfreq(shape[1]) < EDGE_SHELL
    inner = float(power[inner_r][:, inner_c].sum(dtype=np.float64))
    n_shell = power.size - int(inner_r.sum()) * int(inner_c.sum())
    return (total - inner) / n_shell / (total / power.size) if n_shell else 0.0


def ringing_sigma(edge: float, voxels_per_pixel: float | None) -> float:
    """The width of the taper :func:`suppress_ringing` applies (fraction of the Nyquist frequency; ``inf``: none).

    Full strength (:data:`RINGING_SIGMA`) where the image's spectrum reaches its band edge (``edge`` >=
    :data:`EDGE_FULL`, :func:`edge_power`) and the pixels are at least :data:`COARSE_FULL` voxels wide: the
    projection then has detail beyond the band that the band edge cuts off. None where the pixels are as fine
    as the data (``voxels_per_pixel`` <= 1: the image holds the whole projection, and the footprint filter alone
    is already as near the footprint average as anything) or the spectrum falls off before the band edge; in
    between the strength ``t`` ramps linearly in both and the width is ``RINGING_SIGMA / t``.
    ``voxels_per_pixel=None``: unknown, taken as coarse."""
    coarse = 1.0 if voxels_per_pixel is None else (float(voxels_per_pixel) - 1.0) / (COARSE_FULL - 1.0)
    t = min(max(coarse, 0.0), 1.0) * min(max(float(edge) / EDGE_FULL, 0.0), 1.0)
    return RINGING_SIGMA / t if t > 0.0 else math.inf


def suppress_ringing(image: np.ndarray, voxels_per_pixel: float | None = None) -> np.ndarray:
    """What ``antialias=True`` shows (the renderer's, the CLI's and the viewer's *Suppress ringing*): the image's
    spectrum times the footprint response sinc(f_r) sinc(f_c) (:func:`footprint_filter`) and a Gaussian taper of
    :func:`ringing_sigma` x Nyquist per axis (none unless the spectrum reaches the band edge on pixels coarser
    than the voxels), then no value below 0 (every exact line integral is >= 0). Float32, same shape; before the
    clip it keeps the image's sum.

    Parameters
    ----------
    image : (rows, cols) array_like
        An FVR image (line integrals on its pixel grid).
    voxels_per_pixel : float, optional
        Pixel size over the data's resolution in the view (:meth:`fvr_core.FourierRenderer.voxels_per_pixel`);
        None: unknown, taken as pixels coarser than the voxels.
    """
    from .estimate import footprint_response

    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 2:
        raise ValueError(f"`image` must be a 2-D image of at least 2 x 2 pixels, got shape {img.shape}")
    rows, cols = img.shape
    spectrum = scipy.fft.rfft2(img, workers=-1)
    sigma = ringing_sigma(edge_power(spectrum, img.shape), voxels_per_pixel)
    wr, wc = footprint_response(rows), footprint_response(cols, real=True)
    if math.isfinite(sigma):
        wr = wr * _taper(rows, sigma)
        wc = wc * _taper(cols, sigma, real=True)
    spectrum *= (wr[:, None] * wc[None, :]).astype(np.float32)
    out = scipy.fft.irfft2(spectrum, s=img.shape, workers=-1).astype(np.float32, copy=False)
    np.maximum(out, 0.0, out=out)
    return out
