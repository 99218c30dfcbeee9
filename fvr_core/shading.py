"""Directional shading of an X-ray image: the projection of the gradient along a light direction (no Qt).

For a light direction L in the image plane the projection commutes with the derivative,
d/dL  integral g dz  =  integral L . grad g dz, so the projection of L . grad g is the directional derivative
of the X-ray image itself. In the image's spectrum it is a multiplication by i 2 pi (L . k) (docs/method.md,
"Shading"): one forward and one inverse real 2-D FFT of the frame (float32, SciPy, all cores: 12 ms at 512^2
on 2 loaded cores, against 22 ms with NumPy's float64), whatever the transfer function, and exact wherever the
frame is (a settled frame: to the slice interpolation; 3e-5 to 5e-5 against closed-form blobs).

The shaded image is ``image + relief_mm * derivative``: to first order the image displaced by ``relief_mm``
towards the light, so edges facing the light brighten and those facing away darken.

Conventions: ``angle_deg`` gives the derivative's direction L in the image plane, measured from the image's
right (+columns) towards its down (+rows): L = cos(angle) right + sin(angle) down (in the world:
``geometry.right`` and ``geometry.down``). Image arrays are (rows, cols) with square pixels of ``pixel_size`` mm.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

__all__ = ["light_direction", "directional_derivative", "shade"]


def light_direction(angle_deg: float) -> tuple[float, float]:
    """(d_col, d_row) components of the in-plane light direction at ``angle_deg`` (0: the image's right,
    90: its down)."""
    a = math.radians(float(angle_deg))
    if not math.isfinite(a):
        raise ValueError(f"the light angle must be a finite number of degrees, got {angle_deg!r}")
    return math.cos(a), math.sin(a)


def directional_derivative(image: np.ndarray, pixel_size: float, angle_deg: float) -> np.ndarray:
    """The derivative (per mm) of ``image`` along the in-plane direction ``angle_deg``, spectrally.

    Exact for a band-limited image whose values vanish at its border (the X-ray of a whole volume: the frame
    covers the volume's projection). The even-size Nyquist row and column carry no derivative (a real signal's
    Nyquist term has no defined slope) and are dropped. Returns float32 (rows, cols).
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 2:
        raise ValueError(f"the image must be a 2-D array of at least 2 x 2 pixels, got shape {img.shape}")
    if not (math.isfinite(pixel_size) and pixel_size > 0):
        raise ValueError(f"the pixel size must be a positive number of mm, got {pixel_size!r}")
    dc, dr = light_direction(angle_deg)
    rows, cols = img.shape
    k_row = np.fft.fftfreq(rows, d=pixel_size)  # cycles per mm
    k_col = np.fft.rfftfreq(cols, d=pixel_size)
    if rows % 2 == 0:
        k_row[rows // 2] = 0.0
    if cols % 2 == 0:
        k_col[-1] = 0.0
    spectrum = scipy.fft.rfft2(img, workers=-1)
    spectrum *= (2j * np.pi * (dr * k_row[:, None] + dc * k_col[None, :])).astype(np.complex64)
    return scipy.fft.irfft2(spectrum, s=img.shape, workers=-1).astype(np.float32, copy=False)


def shade(
    image: np.ndarray, pixel_size: float, angle_deg: float, relief_mm: float, clip_negative: bool = True
) -> np.ndarray:
    """``image + relief_mm * d image / dL``: the X-ray with directional shading (see the module docstring).
    ``relief_mm`` = 0 gives the image back; a few pixel sizes is a visible relief. ``clip_negative``: no value
    below 0 (the displaced image of line integrals is never negative; the first-order term can be where the
    relief exceeds an edge's width), so the empty background stays black in an automatic window."""
    if not math.isfinite(relief_mm):
        raise ValueError(f"the relief must be a finite number of mm, got {relief_mm!r}")
    img = np.asarray(image, dtype=np.float32)
    if relief_mm == 0.0:
        return img.copy()
    out = img + np.float32(relief_mm) * directional_derivative(img, pixel_size, angle_deg)
    return np.maximum(out, 0.0, out=out) if clip_negative else out
