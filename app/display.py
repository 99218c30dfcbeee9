"""Display maths of the viewer: the auto window of a frame and its 8-bit grey levels (no Qt here)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["window_to_uint8", "auto_window"]


def window_to_uint8(image: np.ndarray, window: tuple[float, float], invert: bool = False) -> np.ndarray:
    """Map image values through a (low, high) window to 8-bit grey levels, as the canvas shader does."""
    lo, hi = window
    out = np.clip((np.asarray(image, dtype=np.float32) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    if invert:
        out = 1.0 - out
    return np.rint(out * 255.0).astype(np.uint8)


def auto_window(image: np.ndarray) -> tuple[float, float]:
    """A robust (low, high) window of an image: 0 (or the minimum, if negative) to the 99.8th percentile."""
    sample = np.asarray(image, dtype=np.float32)
    if sample.size > 40_000:
        step = int(math.ceil(math.sqrt(sample.size / 40_000)))
        sample = sample[::step, ::step]
    flat = sample.ravel()
    if flat.size == 0:
        return 0.0, 1.0
    k = max(0, min(flat.size - 1, int(0.998 * (flat.size - 1))))
    hi = float(np.partition(flat, k)[k])
    lo = min(0.0, float(flat.min()))
    if not np.isfinite(hi) or hi <= lo:
        hi = lo + max(1.0, abs(lo))
    return lo, hi
