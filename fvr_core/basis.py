"""Value bases: functions of the voxel value over which the transfer function is expanded.

Every basis provides M complex value functions c_m(v) on a uniform value grid. Basis volume m is
``x(v) * c_m(v)`` with ``x(v) = max(v - floor, 0)``; two real functions are packed into each complex one
(real and imaginary part), so M complex spectra hold 2M real basis volumes. A transfer function w becomes M
complex coefficients gamma_m, and the image is ``Re(sum_m gamma_m P_m)`` with P_m the projection of basis
volume m. The effective (truncated) weight that the coefficients give is ``w_t(v) = Re(sum_m gamma_m c_m(v))``.

Bases:

* ``fourier`` -- the paper's Fourier series in the value, with values mapped to u in [0, 1/2] and the sign
  fixed (docs/method.md, "The Fourier basis"): c_k = exp(2 pi i k u), k = 0..t, so M = t + 1. The free half-period
  [1/2, 1) returns to w(floor) by a raised cosine, leaving tau as the only sharp edge.
* ``svd`` -- data-adaptive: the top right singular vectors of the histogram-weighted threshold matrix
  M[tau, v] = H(v - tau) x(v) sqrt(h(v)) (docs/method.md, "The histogram-weighted SVD basis"), 2M - 1 real
  functions packed in pairs;
  coefficients are the histogram-weighted least-squares fit. With exact edges (``fvr_core.bands``, the
  renderer's default) the family and the fits are thresholds smoothed across each edge's band, and the
  voxels in the bands are corrected exactly in the spatial domain.

Every basis leaves the imaginary part of one spectrum (``free_slot``) unused: the renderer's refinement puts
the residual x (w - w_t) of the settled transfer function there, which makes that image exact.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._kernels import value_bin, value_bins
from ._recent import remember
from .transfer import TransferFunction

if TYPE_CHECKING:
    from .bands import EdgeBands

__all__ = ["ValueGrid", "ValueBasis", "FourierBasis", "SVDBasis", "BASES", "make_basis", "histogram"]

#: integer data with at most this many distinct values gets an exact grid (one node per integer value)
_MAX_EXACT_INTEGER_RANGE = 8192
_FLOAT_GRID_SIZE = 4096


@dataclass(frozen=True)
class ValueGrid:
    """A uniform grid of values ``start + step * arange(n)`` covering the data range.

    For integer data with a small range the nodes are the integers themselves, so evaluating a value
    function at a voxel is exact; otherwise voxels interpolate linearly between nodes.
    """

    start: float
    step: float
    n: int

    @classmethod
    def for_data(cls, data: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> ValueGrid:
        vmin = float(np.min(data)) if vmin is None else float(vmin)
        vmax = float(np.max(data)) if vmax is None else float(vmax)
        if data.dtype.kind in "iu" and vmax - vmin <= _MAX_EXACT_INTEGER_RANGE:
            return cls(vmin, 1.0, int(vmax - vmin) + 2)  # one spare node so idx + 1 is always valid
        step = (vmax - vmin) / (_FLOAT_GRID_SIZE - 2) if vmax > vmin else 1.0
        return cls(vmin, step, _FLOAT_GRID_SIZE)

    @property
    def values(self) -> np.ndarray:
        return self.start + self.step * np.arange(self.n)

    def bin(self, v: float | np.ndarray) -> int | np.ndarray:
        """Value bin of values, the bins by which exact edges group voxels: the compiled
        ``_kernels.value_bin`` (floor((v - start) / step) clipped to 0..n-1). A float gives an int."""
        inv = 1.0 / self.step
        if isinstance(v, (int, float)):
            return int(value_bin(float(v), self.start, inv, self.n))
        return value_bins(np.ascontiguousarray(v, dtype=np.float64).reshape(-1), self.start, inv, self.n).reshape(
            np.shape(v)
        )

    def position(self, v: np.ndarray) -> np.ndarray:
        """Fractional grid position of values (clipped to the grid)."""
        return np.clip((np.asarray(v, dtype=float) - self.start) / self.step, 0.0, self.n - 1.000001)

    def interpolate(self, table: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Linear interpolation of ``table`` (n, ...) at values ``v``: the same rule the preprocessing uses."""
        pos = self.position(v)
        idx = np.floor(pos).astype(np.int64)
        f = (pos - idx).reshape(pos.shape + (1,) * (table.ndim - 1))
        return table[idx] * (1.0 - f) + table[idx + 1] * f


def histogram(data: np.ndarray, grid: ValueGrid) -> np.ndarray:
    """Voxel counts per grid node (values split linearly between the two nearest nodes)."""
    pos = grid.position(data.ravel())
    idx = np.floor(pos).astype(np.int64)
    f = pos - idx
    h = np.bincount(idx, weights=1.0 - f, minlength=grid.n)
    h += np.bincount(idx + 1, weights=f, minlength=grid.n + 1)[: grid.n]
    return h[: grid.n]


class ValueBasis(ABC):
    """M complex value functions on a value grid, and the projection of transfer functions onto them."""

    name: str = ""

    def __init__(self, grid: ValueGrid, floor: float) -> None:
        self.grid = grid
        self.floor = float(floor)
        self._x = np.maximum(grid.values - self.floor, 0.0)

    @property
    @abstractmethod
    def functions(self) -> np.ndarray:
        """(n_grid, M) complex128: c_m(v) at the grid nodes."""

    #: index of the spectrum whose imaginary part no basis function uses: the refinement slot
    free_slot: int = 0
    #: exact edges the renderer corrects in the spatial domain (None: the basis alone)
    bands: EdgeBands | None = None

    @property
    def n_spectra(self) -> int:
        """M, the number of complex spectra (memory unit)."""
        return int(self.functions.shape[1])

    @abstractmethod
    def coefficients(self, tf: TransferFunction) -> np.ndarray:
        """(M,) complex128 gamma_m such that w(v) ~ Re(sum_m gamma_m c_m(v))."""

    def effective_weight(self, coeffs: np.ndarray, nodes: slice = slice(None)) -> np.ndarray:
        """(n_grid,) float64: the truncated weight w_t(v) at the grid nodes (or those of ``nodes``) for
        these coefficients."""
        # Re(C gamma) = Re(C) Re(gamma) - Im(C) Im(gamma), from the parts kept apart: two real products take
        # 0.02 ms where numpy's complex one took 1.6 ms (4089 x 9, the head; on every exact-edge frame)
        parts = getattr(self, "_function_parts", None)
        if parts is None or parts[0] is not self.functions:
            f = self.functions
            parts = (f, np.ascontiguousarray(f.real), np.ascontiguousarray(f.imag))
            self._function_parts = parts
        c = np.asarray(coeffs)
        re, im = parts[1][nodes], parts[2][nodes]
        return re @ c.real - im @ c.imag if np.iscomplexobj(c) else re @ c

    def describe(self) -> str:
        return f"{self.name} ({self.n_spectra} complex spectra)"


class FourierBasis(ValueBasis):
    """The paper's Fourier series in the value (sign fixed, smooth return on the free half-period).

    Parameters
    ----------
    grid : ValueGrid
    floor : float
        Value mapped to u = 0.
    t : int
        Highest harmonic; M = t + 1 complex spectra.
    vmax : float, optional
        Value mapped to u = 1/2 (higher values are clipped to 1/2). Default: the grid's maximum (the paper).
    """

    name = "fourier"

    def __init__(self, grid: ValueGrid, floor: float, t: int = 8, vmax: float | None = None) -> None:
        super().__init__(grid, floor)
        if t < 0:
            raise ValueError(f"the number of Fourier terms t must be >= 0, got {t}")
        self.t = int(t)
        top = grid.values[-1] if vmax is None else float(vmax)
        if top <= self.floor:
            raise ValueError(f"the mapped range is empty: vmax {top} <= floor {self.floor}")
        self.vmax = float(top)
        u = self._u(grid.values)
        k = np.arange(self.t + 1)
        self._functions = np.exp(2j * np.pi * u[:, None] * k[None, :])
        # fine grid on the period [0, 1) for the coefficient integrals
        self._ns = 16384
        self._s = (np.arange(self._ns) + 0.5) / self._ns

    def _u(self, v: np.ndarray) -> np.ndarray:
        return 0.5 * np.clip((np.asarray(v, dtype=float) - self.floor) / (self.vmax - self.floor), 0.0, 1.0)

    @property
    def functions(self) -> np.ndarray:
        return self._functions

    def coefficients(self, tf: TransferFunction) -> np.ndarray:
        s = self._s
        inside = s <= 0.5
        wt = np.empty_like(s)
        wt[inside] = tf.weight(self.floor + (s[inside] / 0.5) * (self.vmax - self.floor))
        # raised-cosine return from w(vmax) at s = 1/2 to w(floor) at s = 1 (== s = 0)
        w_top = float(tf.weight(np.array([self.vmax]))[0])
        w_bot = float(tf.weight(np.array([self.floor]))[0])
        z = (s[~inside] - 0.5) / 0.5
        wt[~inside] = w_top + (w_bot - w_top) * (0.5 - 0.5 * np.cos(np.pi * z))
        k = np.arange(self.t + 1)
        wk = (wt[None, :] * np.exp(-2j * np.pi * k[:, None] * s[None, :])).mean(axis=1)
        gamma = 2.0 * wk
        gamma[0] = wk[0]
        return gamma

    def describe(self) -> str:
        return f"fourier t={self.t} ({self.n_spectra} complex spectra)"


class SVDBasis(ValueBasis):
    """Histogram-weighted SVD basis of the threshold family (docs/method.md, "The histogram-weighted SVD basis").

    Parameters
    ----------
    grid : ValueGrid
    floor : float
    hist : (n_grid,) ndarray
        Voxel counts per grid node (see :func:`histogram`).
    n_spectra : int
        M complex spectra holding 2M - 1 real value functions (the last imaginary part is the free slot).
    n_thresholds : int, optional
        Thresholds sampled across the value range to build the matrix.
    bands : EdgeBands, optional
        Exact edges (see :mod:`fvr_core.bands`): the family is built from thresholds smoothed across their
        bands, and transfer functions are fitted smoothed the same way; the renderer corrects the voxels in
        the bands exactly. Without, hard thresholds.
    progress : callable, optional
        Called with the fraction done (0..1) between the fit's steps (each well under a second on a CT's
        4000-node grid); it may raise to cancel.
    """

    name = "svd"

    def __init__(
        self,
        grid: ValueGrid,
        floor: float,
        hist: np.ndarray,
        n_spectra: int = 9,
        n_thresholds: int = 768,
        bands: EdgeBands | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> None:
        super().__init__(grid, floor)
        tick = progress or (lambda f: None)
        self.bands = bands
        if n_spectra < 1:
            raise ValueError(f"n_spectra must be >= 1, got {n_spectra}")
        hist = np.asarray(hist, dtype=float)
        if hist.shape != (grid.n,):
            raise ValueError(f"`hist` must have one count per grid node ({grid.n}), got {hist.shape}")
        v = grid.values
        x = self._x
        # a small floor on the histogram keeps the functions defined (and bounded) where no voxel lies
        h = hist + 1e-4 * max(hist.sum(), 1.0) / grid.n
        self._sqrt_w = x * np.sqrt(h)  # x sqrt(h): the least-squares metric
        lo = max(self.floor, v[0])
        taus = np.linspace(lo, v[-1], n_thresholds)
        steps = bands.smoothed_steps(taus) if bands is not None else (v[None, :] >= taus[:, None])
        tick(0.2)
        mat = steps * self._sqrt_w[None, :]
        r = 2 * n_spectra - 1
        # the constant weight (no classification) is kept exactly: psi_0 is w = 1 in the metric, and the
        # remaining functions are the top singular vectors of the threshold matrix with psi_0 projected out
        psi0 = self._sqrt_w / max(np.linalg.norm(self._sqrt_w), 1e-300)
        mat -= np.outer(mat @ psi0, psi0)
        tick(0.35)
        sv, vt = _top_right_singular(mat, r - 1, tick)
        psi = np.column_stack([psi0, vt.T])  # (n_grid, r) orthonormal columns
        if psi.shape[1] < r:
            psi = np.pad(psi, ((0, 0), (0, r - psi.shape[1])))
        # b_j(v) = psi_j / (x sqrt h); 0 at and below the floor (where x = 0), and also where x is under 1e-6 of
        # its range: there psi_j's rounding (1e-16) over a vanishing x is unbounded (a floor just below the data
        # minimum, x = 1e-24 at the first node, made one node's b_j 1e20 times the rest and the image 9x off)
        # while the voxels' classified values x w are negligible
        safe = np.where(x > 1e-6 * max(float(x.max()), 1e-300), self._sqrt_w, np.inf)
        real = psi / safe[:, None]
        # scale each function to unit max so spectra share a dynamic range
        scale = np.maximum(np.abs(real).max(axis=0), 1e-300)
        self._real = real / scale
        paired = np.concatenate([self._real, np.zeros((grid.n, 1))], axis=1)
        self._functions = paired[:, 0::2] + 1j * paired[:, 1::2]
        self.free_slot = n_spectra - 1
        self.singular_values = sv[:r]
        # the fit as one real (2M, n_grid) matrix whose product with a target weight, viewed as complex, is gamma:
        # a = the coefficients of the scaled functions (of psi / sqrt_w, times scale), paired as
        # gamma_m = a_2m - i a_2m+1 (so Re(gamma_m c_m) = a_2m Re c_m + a_2m+1 Im c_m); the free slot gets 0
        fit = np.concatenate([(psi * (scale[None, :] * self._sqrt_w[:, None])).T, np.zeros((1, grid.n))])
        fit[1::2] *= -1.0
        self._fit = np.ascontiguousarray(fit)
        self._recent: dict[TransferFunction, np.ndarray] = {}

    @property
    def functions(self) -> np.ndarray:
        return self._functions

    def state(self) -> dict[str, np.ndarray]:
        """The arrays that define this basis (for the disk cache; see :meth:`from_state`)."""
        return {"real": self._real, "sqrt_w": self._sqrt_w, "fit": self._fit, "singular_values": self.singular_values}

    @classmethod
    def from_state(
        cls, grid: ValueGrid, floor: float, state: dict[str, np.ndarray], bands: EdgeBands | None = None
    ) -> SVDBasis:
        """The basis :meth:`state` described, without the SVD."""
        self = cls.__new__(cls)
        ValueBasis.__init__(self, grid, floor)
        self.bands = bands
        self._sqrt_w = np.array(state["sqrt_w"], dtype=float)
        self._real = np.array(state["real"], dtype=float)
        paired = np.concatenate([self._real, np.zeros((grid.n, 1))], axis=1)
        self._functions = paired[:, 0::2] + 1j * paired[:, 1::2]
        self.free_slot = self._functions.shape[1] - 1
        self.singular_values = np.array(state["singular_values"], dtype=float)
        self._fit = np.ascontiguousarray(state["fit"], dtype=float)
        self._recent = {}
        return self

    def coefficients(self, tf: TransferFunction) -> np.ndarray:
        cached = self._recent.get(tf)
        if cached is not None:
            return cached.copy()
        target = self.bands.smoothed_weight(tf) if self.bands is not None else tf.weight(self.grid.values)
        gamma = (self._fit @ target).view(np.complex128)
        # a frame asks several times (image, plotted weight, estimate); keep the last few
        self._recent = remember(self._recent, tf, gamma)
        return gamma.copy()

    def describe(self) -> str:
        edges = ", exact edges" if self.bands is not None else ""
        return f"svd ({2 * self.n_spectra - 1} real functions in {self.n_spectra} complex spectra{edges})"


def _top_right_singular(
    mat: np.ndarray, k: int, tick: Callable[[float], None] = lambda f: None
) -> tuple[np.ndarray, np.ndarray]:
    """(singular values, (k, n) right singular vectors) of ``mat`` (t, n), the k largest, from the k leading
    eigenvectors of the t x t Gram matrix: 0.15 s instead of 1.5 s for a CT's 768 x 4089 threshold matrix (only
    the leading vectors are needed, far above the Gram matrix's rounding; tests/fvr_core/test_transfer_views_basis.py).
    SciPy's subset eigensolver finds only those k (1.5-2x faster than all 768 with NumPy).

    In one BLAS thread: OpenBLAS's threaded eigensolver took 0.2-2.5 s on 2 busy cores (its first call in a
    process 1-2.5 s even when idle) against 0.03-0.04 s in one thread, and the Gram product 0.07 s.

    The leading eigenvectors come from ARPACK (``eigsh``), not from ``scipy.linalg.eigh``: that LAPACK wrapper
    holds the GIL for its whole 30-40 ms, which stalled the viewer's GUI thread while a rebuild ran; ARPACK's
    matrix products release it between iterations (same time, same vectors to 1e-15)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        gram = mat @ mat.T
        tick(0.55)
        w, u = _leading_eigenpairs(gram, max(1, min(k, gram.shape[0])))
    tick(0.85)
    order = np.argsort(w)[::-1][:k]
    sv = np.sqrt(np.maximum(w[order], 0.0))
    keep = sv > sv[0] * 1e-7 if sv.size else sv.astype(bool)
    vt = np.zeros((k, mat.shape[1]))
    if keep.any():
        vt[keep] = (u[:, order[keep]].T @ mat) / sv[keep, None]
        # re-orthonormalise (a QR of k vectors removes the little the Gram route loses)
        q, rr = np.linalg.qr(vt[keep].T)
        vt[keep] = (q * np.sign(np.diag(rr))[None, :]).T
    return sv, vt


def _leading_eigenpairs(sym: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k largest eigenvalues and their eigenvectors of the symmetric matrix ``sym``, in any order.

    Small matrices, or k near the size, use NumPy's full solver (it releases the GIL); larger ones ARPACK
    from a fixed start vector, so the result does not depend on a random seed."""
    import scipy.sparse.linalg

    t = sym.shape[0]
    if t > 256 and k < t - 1:
        try:
            return scipy.sparse.linalg.eigsh(sym, k=k, which="LA", v0=np.ones(t), tol=0.0)
        except scipy.sparse.linalg.ArpackNoConvergence:
            pass  # the full solver below
    w, u = np.linalg.eigh(sym)
    return w[t - k :], u[:, t - k :]


BASES = ("svd", "fourier")


def make_basis(
    name: str,
    data: np.ndarray,
    floor: float,
    n_spectra: int = 9,
    grid: ValueGrid | None = None,
    hist: np.ndarray | None = None,
    bands: EdgeBands | None = None,
    progress: Callable[[float], None] | None = None,
) -> ValueBasis:
    """Build a basis by name with ``n_spectra`` complex spectra (the Fourier basis gets t = n_spectra - 1).

    ``bands`` (exact edges) apply to the SVD basis; the Fourier basis stays the paper's series.
    """
    grid = ValueGrid.for_data(data) if grid is None else grid
    if name == "fourier":
        return FourierBasis(grid, floor, t=n_spectra - 1)
    if name == "svd":
        return SVDBasis(
            grid, floor, histogram(data, grid) if hist is None else hist, n_spectra, bands=bands, progress=progress
        )
    raise ValueError(f"unknown basis {name!r}; choose one of {', '.join(BASES)}")
