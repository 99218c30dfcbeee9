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
default in the viewer) applies is :func:`footprint_filter` instead, then a clip at 0: the image as the exact
projection averaged over each pixel's footprint shows it within the band. Measured by
``benchmarks/bench_fidelity.py`` (the head at 2 mm, ct_cropped, example_ct; -300..700 HU, front and side, three
geometries): nearer the footprint average of the band-limited voxel model than the plain image in 67 of 72 cases
(median 0.34-0.96 % vs 2.1-3.1 %) and nearer that of the trilinear voxels in all 72 (median 4.0-7.5 % vs
6.7-10.1 %). On the head at 2921 HU (3 mm pixels) against the trilinear footprint average: plain 61-75 %,
Gaussian taper 39-48 %, footprint filter (unclipped) 43-46 %.

The filter is applied to the finished image (after any exact-edge correction), so it treats every part of the
image alike; it keeps the image's sum (the DC term) exactly. The field of view (the volume's diagonal) leaves
room around the object, so the periodic convolution does not wrap the object onto itself.
"""

from __future__ import annotations

import numpy as np
import scipy.fft

__all__ = ["ANTIALIAS_SIGMA", "antialias", "footprint_filter", "suppress_ringing"]

#: width of the Gaussian taper, as a fraction of the image's Nyquist frequency
ANTIALIAS_SIGMA = 0.6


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


def suppress_ringing(image: np.ndarray) -> np.ndarray:
    """What ``antialias=True`` shows (the renderer's, the CLI's and the viewer's *Suppress ringing*):
    :func:`footprint_filter`, then no value below 0 (every exact line integral is >= 0)."""
    out = footprint_filter(image)
    np.maximum(out, 0.0, out=out)
    return out
