"""Transfer functions w(value): the paper's threshold, its complement and a window, each with a soft edge.

The classified volume is ``g(v) = (v - floor) * w(v)`` (zero below the floor), with ``v`` in the data's own
units (HU for CT). ``floor`` is fixed when the spectra are built; ``w`` changes at render time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = [
    "TransferFunction",
    "Mode",
    "default_floor",
    "default_threshold",
    "otsu_threshold",
    "paper_bound",
    "kept_fraction",
]

Mode = Literal["above", "below", "window"]
_MODES = ("above", "below", "window")

#: Floor used for CT volumes in Hounsfield units: air (about -1000 HU) then weighs almost nothing.
CT_FLOOR_HU = -1024.0


def _smooth_step(v: np.ndarray, edge: float, soft: float) -> np.ndarray:
    """0 below ``edge``, 1 at and above it; with ``soft > 0`` a raised-cosine ramp of that width centred on it."""
    v = np.asarray(v, dtype=float)
    if soft <= 0:
        return (v >= edge).astype(float)
    with np.errstate(over="ignore"):  # a width of a few ulps: a step (inf clips to 0 or 1)
        z = np.clip((v - (edge - soft / 2.0)) / soft, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * z)


@dataclass(frozen=True)
class TransferFunction:
    """A 1-D weight ``w(value)`` in the data's units.

    Parameters
    ----------
    mode : {'above', 'below', 'window'}
        ``'above'`` keeps values >= ``lo`` (the paper's threshold tau); ``'below'`` keeps values < ``lo``;
        ``'window'`` keeps ``lo <= value <= hi``.
    lo : float
        The threshold tau, or the window's low edge, in data units.
    hi : float, optional
        The window's high edge (``'window'`` only).
    soft : float, optional
        Width of each edge in data units (a raised-cosine ramp centred on the edge); 0 is a hard step.
    """

    mode: Mode = "above"
    lo: float = 0.0
    hi: float | None = None
    soft: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"`mode` must be one of {_MODES}, got {self.mode!r}")
        if not math.isfinite(self.lo):
            raise ValueError(f"the threshold must be a finite number, got {self.lo}")
        if self.mode == "window":
            if self.hi is None or not math.isfinite(self.hi):
                raise ValueError("a window needs a finite high edge `hi`")
            if self.hi < self.lo:
                raise ValueError(f"window edges are reversed: lo={self.lo} > hi={self.hi}; swap them")
        if not (math.isfinite(self.soft) and self.soft >= 0):
            raise ValueError(f"`soft` must be a finite width >= 0 in data units, got {self.soft}")

    @classmethod
    def threshold(cls, tau: float, soft: float = 0.0) -> TransferFunction:
        """The paper's threshold: keep values at or above ``tau``."""
        return cls("above", float(tau), None, float(soft))

    @classmethod
    def below(cls, tau: float, soft: float = 0.0) -> TransferFunction:
        """Keep values below ``tau``."""
        return cls("below", float(tau), None, float(soft))

    @classmethod
    def window(cls, lo: float, hi: float, soft: float = 0.0) -> TransferFunction:
        """Keep values with ``lo <= value <= hi`` (reversed edges are refused with a ValueError)."""
        return cls("window", float(lo), float(hi), float(soft))

    def weight(self, v: np.ndarray) -> np.ndarray:
        """The exact weight w(v) in [0, 1] (float64)."""
        if self.mode == "above":
            return _smooth_step(v, self.lo, self.soft)
        if self.mode == "below":
            return 1.0 - _smooth_step(v, self.lo, self.soft)
        assert self.hi is not None
        # soft edges centred on lo and hi; a value exactly at hi is kept
        upper = 1.0 - _smooth_step(v, self.hi, self.soft) if self.soft > 0 else (np.asarray(v) <= self.hi)
        return _smooth_step(v, self.lo, self.soft) * upper

    def describe(self) -> str:
        """Short text for status bars and sidecars, e.g. ``'value >= 300'``."""
        soft = f", soft {self.soft:g}" if self.soft > 0 else ""
        if self.mode == "above":
            return f"value >= {self.lo:g}{soft}"
        if self.mode == "below":
            return f"value < {self.lo:g}{soft}"
        return f"{self.lo:g} <= value <= {self.hi:g}{soft}"

    def to_dict(self) -> dict:
        return {"mode": self.mode, "lo": self.lo, "hi": self.hi, "soft": self.soft}


def default_floor(units: str, vmin: float) -> float:
    """The value mapped to zero weight: -1024 for CT in HU, the data minimum otherwise."""
    if units.upper() == "HU":
        return min(CT_FLOOR_HU, vmin)
    return float(vmin)


def otsu_threshold(values: np.ndarray, counts: np.ndarray) -> float:
    """Otsu's threshold of a histogram (``values`` its nodes, ``counts`` per node): the first node of the upper
    class of the split that maximises the between-class variance, so ``value >= threshold`` keeps that class."""
    w = np.asarray(counts, dtype=float)
    v = np.asarray(values, dtype=float)
    total = w.sum()
    if total <= 0:
        return float(v[len(v) // 2])
    c0 = np.cumsum(w)
    m0 = np.cumsum(w * v)
    mt = m0[-1]
    c1 = total - c0
    valid = (c0 > 0) & (c1 > 0)
    between = np.zeros_like(v)
    between[valid] = (mt * c0[valid] / total - m0[valid]) ** 2 / (c0[valid] * c1[valid])
    return float(v[int(np.argmax(between)) + 1])  # c0 counts node i in the lower class


def default_threshold(values: np.ndarray, counts: np.ndarray, floor: float, units: str) -> float:
    """The threshold tau a volume opens with (the viewer and ``fvr render`` alike): 300 HU for CT in HU (bone);
    otherwise Otsu's threshold of the values above the floor (the object against its background), within the
    value range of the histogram ``values``/``counts``."""
    v = np.asarray(values, dtype=float)
    lo, hi = float(v[0]), float(v[-1])
    if units.upper() == "HU":
        return float(np.clip(300.0, lo, hi))
    c = np.asarray(counts)
    keep = (v > floor) & (c > 0)
    if not keep.any():
        return float(0.5 * (lo + hi))
    present = v[keep]
    # one value above the floor (a 0/1 mask, values {5, 6}): Otsu has nothing to split, keep that value; and
    # never a threshold above the largest value present, which would keep no voxel (a black image)
    tau = otsu_threshold(present, c[keep]) if present.size > 1 else float(present[0])
    return float(np.clip(tau, present[0], present[-1]))


def kept_fraction(values: np.ndarray, counts: np.ndarray, floor: float, transfer: TransferFunction) -> float:
    """Fraction of the classified mass ``sum x * count`` (x = value - floor) that ``transfer`` keeps, from a
    value histogram (``values`` its nodes, ``counts`` voxels per node); 0.0 when it keeps nothing (the image's
    relative error is then undefined) or when there is no mass at all."""
    v = np.asarray(values, dtype=float)
    mass = np.maximum(v - float(floor), 0.0) * np.asarray(counts, dtype=float)
    total = float(mass.sum())
    # rounding in the sum can give 1 + 2e-16 for a transfer function that keeps everything
    return min(1.0, max(0.0, float(np.dot(mass, transfer.weight(v))) / total)) if total > 0 else 0.0


def paper_bound(t: int) -> float:
    """The paper's worst-case relative residual energy R(t) = 1/3 - (2/pi^2) sum_{k<=t} 1/k^2, as a fraction of 1/3.

    Returns 0.135, 0.093, 0.071, 0.049 for t = 4, 6, 8, 12 (docs/method.md, "The Fourier basis").
    """
    if t < 0:
        raise ValueError(f"t must be >= 0, got {t}")
    r = 1.0 / 3.0 - (2.0 / math.pi**2) * sum(1.0 / k**2 for k in range(1, t + 1))
    return r / (1.0 / 3.0)
