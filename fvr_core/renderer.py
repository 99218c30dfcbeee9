"""FourierRenderer: pre-transformed basis spectra (built once) and cheap per-view / per-threshold rendering.

How a frame is computed (FOURIER_TF.md sections 2-4):

1. Preprocessing (once): for each complex basis function c_m, the basis volume x(v) c_m(v) is divided by the
   ES kernel's transform per axis (separable pre-compensation), placed centred in a zero-padded grid
   (oversampling ``sigma``), and 3-D FFT'd by pyFFTW on all cores. The M spectra live interleaved in one
   (Px, Py, Pz, M) complex64 array, so a kernel tap reads all M values at once; index frequency (kx, ky, kz)
   is stored at (kx mod Px, ky mod Py, (kz + Pz / 2) mod Pz) (centred along z, Pz even).
2. New view: the spectra are sampled on the central slice perpendicular to the view (a type-2 NUFFT
   interpolation with the ES kernel) and phase-shifted to the image centre: the M slices S_m, which are
   kept, and their sum weighted by the frame's gamma_m (below), whose one inverse 2-D FFT is the view's
   first frame.
3. Transfer-function change at the same view: the coefficients gamma_m of the new w are computed (a few
   hundred multiply-adds) and the image is ``Re(sum_m gamma_m P_m)`` with the M complex images
   P_m = IFFT(S_m) of the view, transformed (in place of the slices) when the view's second frame needs
   them: no slicing, and after that no FFT.

Image values are line integrals of the classified volume (value - floor) * w(value) with path length in mm.
The image plane passes through ``centre`` (default: the volume centre); pixel (r, c) lies at
``centre + (c - (cols - 1) / 2) * pixel_size * right + (r - (rows - 1) / 2) * pixel_size * down``.
"""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numba
import numpy as np
import pyfftw

from . import _kernels
from .antialias import antialias as antialias_image
from ._memory import available_memory, fresh_zeros
from ._recent import remember
from .bands import DEFAULT_BAND_BUDGET, EdgeBands, VoxelBuckets
from ._es import es_beta, es_transform
from ._fftsize import next_fast_even_size, next_fast_size
from .basis import BASES, ValueBasis, ValueGrid, histogram, make_basis
from .estimate import ErrorEstimator
from .transfer import TransferFunction, default_floor, kept_fraction, paper_bound
from .views import check_rotation
from .volume import Volume

__all__ = [
    "FourierRenderer",
    "Frame",
    "ImageGeometry",
    "RenderRequest",
    "QUALITIES",
    "PreprocessCancelled",
    "NotEnoughMemoryError",
    "memory_estimate",
    "default_memory_limit",
    "render_volume",
]

#: Quality presets: ``preview`` renders half the image size (4x fewer slice samples) for interaction;
#: ``final`` renders the full size. Both use the kernel the spectra were pre-compensated for.
QUALITIES = {"preview": 0.5, "final": 1.0}

DEFAULT_SIGMA = 1.3
DEFAULT_WIDTH = 6
DEFAULT_IMAGE_SIZE = 256

#: largest |value| accepted: the float32 spectra sum up to ~1e8 voxels of it without overflowing (3.4e38)
MAX_ABS_VALUE = 1e29

#: exact edges are splatted only when the residual in their bands exceeds this fraction of the classified mass
#: (the measurements behind it: FourierRenderer._worthwhile_runs)
BAND_MIN_GAIN = 0.07

_request_ids = itertools.count(1)
_kernel_lock = threading.Lock()  # numba's workqueue threading layer must not be entered concurrently


class PreprocessCancelled(Exception):
    """Raised inside preprocessing when the ``cancel`` callback returned True."""


class NotEnoughMemoryError(RuntimeError):
    """The spectra would not fit in the memory available; the message says how much and what to change."""


@dataclass(frozen=True)
class RenderRequest:
    """Everything needed to draw one frame; ``id`` comes from a process-wide counter."""

    rotation: np.ndarray
    transfer: TransferFunction
    quality: str = "final"
    image_size: int | None = None
    antialias: bool = False  # suppress ringing (fvr_core.antialias)
    id: int = field(default_factory=lambda: next(_request_ids))


@dataclass(frozen=True)
class ImageGeometry:
    """Where an image lies in world (LPS, mm) coordinates.

    ``rotation`` columns: world directions of the image's right, down and the viewing direction.
    """

    rotation: np.ndarray
    centre: np.ndarray
    pixel_size: float
    shape: tuple[int, int]  # (rows, cols)
    #: which view this is, to the rounding that tells views apart (the renderer keeps one view's images)
    view_key: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:  # frames of a view share their geometry: its arrays are read-only copies
        for name in ("rotation", "centre"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "view_key", (self.rotation.round(12).tobytes(), self.centre.round(9).tobytes(),
                                              float(self.pixel_size), tuple(self.shape)))

    @property
    def right(self) -> np.ndarray:
        return self.rotation[:, 0]

    @property
    def down(self) -> np.ndarray:
        return self.rotation[:, 1]

    @property
    def view_direction(self) -> np.ndarray:
        return self.rotation[:, 2]

    @property
    def pixel00(self) -> np.ndarray:
        """World position of the centre of pixel [0, 0]."""
        rows, cols = self.shape
        return (self.centre - (cols - 1) / 2.0 * self.pixel_size * self.right
                - (rows - 1) / 2.0 * self.pixel_size * self.down)

    def world_of_pixel(self, row: float | np.ndarray, col: float | np.ndarray) -> np.ndarray:
        """World position (on the image plane) of pixel positions; arrays give (..., 3)."""
        row = np.asarray(row, dtype=float)[..., None]
        col = np.asarray(col, dtype=float)[..., None]
        return self.pixel00 + col * self.pixel_size * self.right + row * self.pixel_size * self.down

    def pixel_centres(self) -> np.ndarray:
        """(rows, cols, 3) world positions of every pixel centre."""
        r, c = np.indices(self.shape)
        return self.world_of_pixel(r, c)

    def to_dict(self) -> dict:
        return {
            "pixel00_world_mm": self.pixel00.tolist(),
            "row_step_world_mm": (self.pixel_size * self.right).tolist(),
            "column_step_world_mm": (self.pixel_size * self.down).tolist(),
            "view_direction": self.view_direction.tolist(),
            "pixel_size_mm": self.pixel_size,
            "shape_rows_cols": list(self.shape),
            "world_frame": "LPS",
        }


@dataclass(frozen=True, eq=False)
class Frame:
    """A rendered image and what it shows. ``image`` is (rows, cols) float32 line integrals (value x mm)."""

    image: np.ndarray
    geometry: ImageGeometry
    transfer: TransferFunction
    quality: str
    coefficients: np.ndarray
    timings: dict
    request_id: int | None = None
    resliced: bool = True
    antialiased: bool = False  # the image went through fvr_core.antialias


def default_memory_limit() -> int:
    """Bytes the spectra may use when ``max_bytes`` is not given: 85 % of available memory (8 GiB if unknown)."""
    return int(0.85 * (available_memory() or 8 << 30))


#: shortest padded axis: a slice sample's kernel taps (up to 8) must fit in one period (a volume of 2 or 3
#: slices padded to 4 made the slice read outside the spectra: garbage images or a crash)
MIN_PADDED = 16


def padded_shape(shape: tuple[int, int, int], sigma: float) -> tuple[int, int, int]:
    """Zero-padded grid for oversampling ``sigma``: FFT-friendly sizes >= sigma * n (and >= ``MIN_PADDED``)
    per axis, the last one even (the spectra are stored centred along it, see ``FourierRenderer._correction``)."""
    px, py, pz = (max(int(np.ceil(sigma * n)), MIN_PADDED) for n in shape)
    return next_fast_size(px), next_fast_size(py), next_fast_even_size(pz)


def memory_estimate(shape: tuple[int, int, int], n_spectra: int, sigma: float = DEFAULT_SIGMA,
                    exact_edges: bool = False) -> int:
    """Bytes the spectra of a volume of ``shape`` need: (sigma N)^3 x M complex64 values, plus the voxels
    grouped by value (10 bytes each) with ``exact_edges`` (the SVD basis's default)."""
    p = padded_shape(shape, sigma)
    groups = VoxelBuckets.bytes_needed(int(np.prod(shape, dtype=np.int64))) if exact_edges else 0
    return int(np.prod(p, dtype=np.int64)) * n_spectra * 8 + groups


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


class FourierRenderer:
    """Pre-transformed spectra of one volume and the per-view renderer (prepare once, render many).

    Parameters
    ----------
    volume : Volume
    basis : {'svd', 'fourier'} or ValueBasis, optional
        The value basis; ``'svd'`` (default) is the histogram-weighted SVD basis, which measures best on CT.
    n_spectra : int, optional
        Number of complex spectra M (memory); the Fourier basis then has t = M - 1 terms.
    floor : float, optional
        Value mapped to zero weight; default -1024 for CT in HU, the data minimum otherwise.
    sigma : float, optional
        Oversampling factor of the padded spectra.
    kernel_width : int, optional
        ES kernel taps per axis; 6 at sigma 1.3 keeps slice interpolation within 1e-3 of the exact DFT.
    image_size : int, optional
        Default image size in pixels (square) at final quality; the field of view is the volume's
        diagonal, so no rotation ever wraps the projection around.
    progress : callable(fraction, message), optional
    cancel : callable() -> bool, optional
        Polled between chunks; returning True raises :class:`PreprocessCancelled`.
    max_bytes : int, optional
        Refuse (NotEnoughMemoryError) if the spectra need more; default: 85 % of available memory.
    threads : int, optional
        FFT threads; default all cores.
    exact_edges : bool, optional
        With the SVD basis (default True): render the voxels near each transfer-function edge exactly, in
        the spatial domain, and fit the basis to the transfer function smoothed across those bands
        (:mod:`fvr_core.bands`). Costs 10 bytes per voxel and about a millisecond per 10^5 band voxels
        per frame; the Fourier basis never uses it.
    band_budget : int, optional
        Most voxels corrected per edge.
    band_min_gain : float, optional
        Correct the bands only where the residual they hold exceeds this fraction of the classified mass
        (default :data:`BAND_MIN_GAIN`); 0 corrects them always.

    Notes
    -----
    ``render`` may be called from one background thread while other threads read the returned frames;
    calls are serialised by an internal lock and every frame owns its arrays.
    """

    def __init__(self, volume: Volume, basis: str | ValueBasis = "svd", n_spectra: int = 9,
                 floor: float | None = None, sigma: float = DEFAULT_SIGMA, kernel_width: int = DEFAULT_WIDTH,
                 image_size: int = DEFAULT_IMAGE_SIZE,
                 progress: Callable[[float, str], None] | None = None,
                 cancel: Callable[[], bool] | None = None, max_bytes: int | None = None,
                 threads: int | None = None, exact_edges: bool = True,
                 band_budget: int = DEFAULT_BAND_BUDGET, band_min_gain: float = BAND_MIN_GAIN) -> None:
        if not isinstance(volume, Volume):
            raise TypeError(f"`volume` must be a fvr_core.Volume, got {type(volume).__name__}")
        if not (1 <= int(n_spectra) <= 64):
            raise ValueError(f"`n_spectra` must be between 1 and 64, got {n_spectra}")
        if not (1.0 <= sigma <= 3.0):
            raise ValueError(f"`sigma` (oversampling) must be between 1 and 3, got {sigma}")
        if int(kernel_width) not in range(2, 9):
            raise ValueError(f"`kernel_width` must be 2..8 taps, got {kernel_width}")
        if int(image_size) < 8:
            raise ValueError(f"`image_size` must be at least 8 pixels, got {image_size}")
        if not (math.isfinite(band_min_gain) and band_min_gain >= 0):
            raise ValueError(f"`band_min_gain` must be a fraction >= 0, got {band_min_gain}")
        self.band_min_gain = float(band_min_gain)
        data = volume.data
        if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
            raise ValueError(f"{volume.name or 'the volume'} contains NaN or Inf values; replace them before rendering")
        self.volume = volume
        self.threads = threads or os.cpu_count() or 1
        self._progress = progress or (lambda f, m: None)
        self._cancel = cancel or (lambda: False)
        self.sigma = float(sigma)
        self.kernel_width = int(kernel_width)
        self.beta = es_beta(self.kernel_width, self.sigma)
        self.image_size = int(image_size)
        self.field_of_view = volume.diagonal  # mm; the projection of the box never exceeds it
        vmin, vmax = volume.value_range()
        if vmax <= vmin:
            raise ValueError(f"{volume.name or 'the volume'} is constant (all values {vmin:g}): nothing to render")
        self.value_range = (vmin, vmax)
        if max(abs(vmin), abs(vmax)) > MAX_ABS_VALUE:
            raise ValueError(f"{volume.name or 'the volume'} has values up to {max(abs(vmin), abs(vmax)):.3g}, beyond "
                             f"the {MAX_ABS_VALUE:g} the float32 spectra can sum; rescale the data (e.g. to HU or 0..1)")
        if floor is not None and not np.isfinite(floor):
            raise ValueError(f"the floor must be a finite value in the data's units, got {floor}")
        self.floor = default_floor(volume.units, vmin) if floor is None else float(floor)
        if self.floor >= vmax:
            raise ValueError(f"the floor {self.floor:g} is at or above the largest value {vmax:g}; lower it")
        self.padded_shape = padded_shape(volume.shape, self.sigma)
        m = int(n_spectra) if isinstance(basis, str) else basis.n_spectra
        use_bands = bool(exact_edges) and basis == "svd"
        need = memory_estimate(volume.shape, m, self.sigma, use_bands)
        limit = default_memory_limit() if max_bytes is None else int(max_bytes)
        if need > limit:
            fewer = max(1, int(m * limit / need))
            raise NotEnoughMemoryError(
                f"{volume.name or 'this volume'} {volume.shape}: {m} spectra of {self.padded_shape} need "
                f"{_gib(need)} but only {_gib(limit)} can be used; use fewer terms (at most {fewer}, "
                f"{_gib(memory_estimate(volume.shape, fewer, self.sigma, use_bands))}) or downsample the volume "
                f"by 2 ({_gib(memory_estimate(tuple(-(-n // 2) for n in volume.shape), m, self.sigma, use_bands))})"
            )
        self._progress(0.0, "analysing values")
        self._check_cancel()  # between the phases too: each takes seconds on a 512^2 x 234 CT
        self.grid = ValueGrid.for_data(data, vmin, vmax)
        self._values = self.grid.values  # the grid's nodes, computed once (a threshold change reads them)
        self.hist = histogram(data, self.grid)
        self._check_cancel()
        self._buckets: VoxelBuckets | None = None
        self._bin_mass: np.ndarray | None = None  # (x = value - floor) times voxels, per bin (exact edges)
        self._integer_grid = data.dtype.kind in "iub" and self.grid.step == 1.0 and float(self.grid.start).is_integer()
        bands = None
        if use_bands:
            self._progress(0.01, "grouping voxels by value")
            self._buckets = VoxelBuckets(data, self.grid.start, self.grid.step, self.grid.n, self.floor)
            bands = EdgeBands(self.grid.values, self._buckets.counts, band_budget)
            self._check_cancel()
        if isinstance(basis, str):
            if basis not in BASES:
                raise ValueError(f"unknown basis {basis!r}; choose one of {', '.join(BASES)}")
            self.basis = make_basis(basis, data, self.floor, m, grid=self.grid, hist=self.hist, bands=bands)
        else:
            self.basis = basis
            if basis.bands is not None:
                self._buckets = VoxelBuckets(data, self.grid.start, self.grid.step, self.grid.n, self.floor)
        if self._buckets is not None:
            self._bin_mass = np.maximum(self.grid.values - self.floor, 0.0) * self._buckets.counts
        self._lock = threading.Lock()
        self._view_key: tuple | None = None
        self._images: np.ndarray | None = None  # (M, rows, cols) complex64 of the current view: S_m or P_m
        self._transformed = False  # whether self._images holds the images P_m (else the slices S_m)
        self._view_plan: pyfftw.FFTW | None = None  # the in-place FFT of self._images (S_m -> P_m)
        self._view_geometry: ImageGeometry | None = None
        self._fft_plans: dict[tuple, tuple[np.ndarray, pyfftw.FFTW]] = {}
        self._refined: TransferFunction | None = None
        self._exact_runs: dict[TransferFunction, list[tuple[int, int]]] = {}  # recent exact_bins answers
        self._geometries: dict[tuple, ImageGeometry] = {}  # recent geometry answers (a drag keeps its view)
        t0 = time.perf_counter()
        self.spectra = self._build_spectra()
        self.preprocess_seconds = time.perf_counter() - t0
        self.estimator = ErrorEstimator(volume, self.floor, self.basis)
        self._progress(0.99, "planning image transforms")
        for quality in QUALITIES:  # measured now, not in the middle of the user's first drag
            shape = self.geometry(np.eye(3), quality).shape
            self._ifft_plan(shape, self.basis.n_spectra)
            self._ifft_plan(shape, 1)
        if self._bin_mass is not None:  # compiled now too (1.3 s the first time on a machine, then cached on disk)
            _kernels.band_gain(self._bin_mass, self._values, self.basis.functions,
                               np.zeros(self.basis.n_spectra, np.complex128), np.zeros((0, 2), np.int64), 0, 0.0,
                               0.0, 0.0)
        self._progress(1.0, "ready")

    # ------------------------------------------------------------------------------------ preprocessing
    def _check_cancel(self) -> None:
        if self._cancel():
            raise PreprocessCancelled("preprocessing was cancelled")

    def _correction(self) -> list[np.ndarray]:
        """Per-axis pre-compensation 1 / phi_hat for the voxel positions relative to the padded centre.

        Along the last axis it also carries (-1)^index, which moves the spectra's zero frequency to the middle
        of that axis (storage index Pz / 2 + kz): a slice's kernel taps then wrap around only at the Nyquist
        edge instead of around kz = 0, where every sample of a view along that axis has them (the slow path
        of ``_kernels._tap_sum``: a superior view sliced in 62 ms against 17-25 ms for other views).
        """
        n = np.asarray(self.volume.shape)
        p = np.asarray(self.padded_shape)
        out = []
        for ax in range(3):
            idx = np.arange(n[ax]) - n[ax] // 2
            out.append((1.0 / es_transform(idx / p[ax], self.kernel_width, self.beta)).astype(np.float64))
        k = np.arange(n[2]) - n[2] // 2  # padded index mod 2 (Pz is even)
        out[2] *= np.where(k % 2 == 0, 1.0, -1.0)
        return out

    def _fill(self, out: np.ndarray, lut: np.ndarray, progress: Callable[[float], None],
              cancel: Callable[[], None]) -> None:
        """Fill ``out[..., :lut.shape[1]]`` with the pre-compensated basis volumes, centred in the padded grid."""
        n0 = self.volume.shape[0]
        corr = self._correction()
        centre = (np.asarray(self.volume.shape) // 2).astype(np.int64)
        chunk = max(1, n0 // 32)
        for i0 in range(0, n0, chunk):
            cancel()
            with _kernel_lock:
                _kernels.fill_basis_volumes(self.volume.data, i0, min(i0 + chunk, n0), out,
                                            np.ascontiguousarray(lut.astype(np.complex64)),
                                            self.grid.start, 1.0 / self.grid.step, self.floor,
                                            corr[0], corr[1], corr[2], centre)
            progress(min(1.0, (i0 + chunk) / n0))

    def _fft3(self, arr: np.ndarray, progress: Callable[[float], None], cancel: Callable[[], None]) -> None:
        """In-place 3-D FFT over the first three axes, in chunks (progress, cancel), skipping all-zero i-slabs."""
        n0 = self.volume.shape[0]
        p0, p1 = self.padded_shape[0], self.padded_shape[1]
        c0 = n0 // 2
        chunk = max(1, n0 // 32)
        occupied = [(p0 - c0, p0), (0, n0 - c0)]  # where the (wrapped) volume lies along i
        slabs = [(a, min(a + chunk, b)) for a0, b in occupied for a in range(a0, b, chunk)]
        flags = ("FFTW_ESTIMATE", "FFTW_DESTROY_INPUT", "FFTW_UNALIGNED")
        for s, (a, b) in enumerate(slabs):
            cancel()
            sub = arr[a:b]
            pyfftw.FFTW(sub, sub, axes=(1, 2), threads=self.threads, flags=flags)()
            progress(0.5 * (s + 1) / len(slabs))
        jchunk = max(1, p1 // 16)
        for j0 in range(0, p1, jchunk):
            cancel()
            sub = arr[:, j0:j0 + jchunk]
            pyfftw.FFTW(sub, sub, axes=(0,), threads=self.threads, flags=flags)()
            progress(0.5 + 0.5 * min(1.0, (j0 + jchunk) / p1))

    def _build_spectra(self) -> np.ndarray:
        spectra = fresh_zeros((*self.padded_shape, self.basis.n_spectra), np.complex64)
        self._fill(spectra, self.basis.functions, lambda f: self._progress(0.05 + 0.35 * f, "building basis volumes"),
                   self._check_cancel)
        self._fft3(spectra, lambda f: self._progress(0.4 + 0.58 * f, "transforming"), self._check_cancel)
        return spectra

    # ------------------------------------------------------------------------------------- refinement
    @property
    def refined_transfer(self) -> TransferFunction | None:
        """The transfer function whose image is currently exact (see :meth:`refine`), or None."""
        return self._refined

    def refine(self, transfer: TransferFunction, progress: Callable[[float, str], None] | None = None,
               cancel: Callable[[], bool] | None = None) -> None:
        """Make ``transfer``'s images exact: put its residual x (w - w_t) in the basis's free imaginary slot.

        Costs one basis-volume fill and one 3-D FFT (about a second at 256^3) and a temporary spectrum of
        memory; afterwards every view of ``transfer`` equals the exact threshold projection up to the slice
        interpolation error, while other transfer functions render from the basis alone, as before. Raises
        :class:`PreprocessCancelled` (leaving the previous refinement in place) when ``cancel()`` is True.
        """
        if not isinstance(transfer, TransferFunction):
            raise TypeError(f"`transfer` must be a TransferFunction, got {type(transfer).__name__}")
        report = progress or (lambda f, m: None)
        stop = cancel or (lambda: False)

        def check() -> None:
            if stop():
                raise PreprocessCancelled("refinement was cancelled")

        basis = self.basis
        slot = basis.free_slot
        residual = transfer.weight(self.grid.values) - basis.effective_weight(basis.coefficients(transfer))
        lut = (basis.functions[:, slot] + 1j * residual)[:, None]
        tmp = fresh_zeros((*self.padded_shape, 1), np.complex64)
        self._fill(tmp, lut, lambda f: report(0.3 * f, "refining: residual volume"), check)
        self._fft3(tmp, lambda f: report(0.3 + 0.6 * f, "refining: transform"), check)
        with self._lock:
            self.spectra[..., slot] = tmp[..., 0]
            self._refined = transfer
            self._view_key = None  # the cached view images used the old slot
        report(1.0, "refined")

    @property
    def nbytes(self) -> int:
        """Bytes held by the spectra (and the voxels grouped for exact edges)."""
        return int(self.spectra.nbytes) + (self._buckets.nbytes if self._buckets is not None else 0)

    # --------------------------------------------------------------------------------------- rendering
    def geometry(self, rotation: np.ndarray, quality: str = "final", image_size: int | None = None,
                 pixel_size: float | None = None, centre: np.ndarray | None = None) -> ImageGeometry:
        """The image geometry a render with these arguments produces."""
        r = np.asarray(rotation, dtype=float)
        c = None if centre is None else np.asarray(centre, dtype=float)
        key = (r.tobytes(), r.shape, quality, self.image_size if image_size is None else image_size, pixel_size,
               self.field_of_view, None if c is None else c.tobytes())
        geo = self._geometries.get(key)
        if geo is None:  # checking the rotation (an SVD) costs more than a threshold change's weighted sum
            geo = self._geometry(r, quality, image_size, pixel_size, c)
            self._geometries = remember(self._geometries, key, geo)
        return geo

    def _geometry(self, rotation: np.ndarray, quality: str, image_size: int | None, pixel_size: float | None,
                  centre: np.ndarray | None) -> ImageGeometry:
        if quality not in QUALITIES:
            raise ValueError(f"`quality` must be one of {tuple(QUALITIES)}, got {quality!r}")
        size = self.image_size if image_size is None else int(image_size)
        if size < 8 or size > 8192:
            raise ValueError(f"`image_size` must be 8..8192 pixels, got {size}")
        if pixel_size is None:
            size = max(8, next_fast_even_size(int(round(size * QUALITIES[quality]))))
            pixel_size = self.field_of_view / size
        elif not (np.isfinite(pixel_size) and pixel_size > 0):
            raise ValueError(f"`pixel_size` must be a positive number of mm, got {pixel_size}")
        c = self.volume.center if centre is None else np.asarray(centre, dtype=float).reshape(3)
        return ImageGeometry(check_rotation(rotation), c, float(pixel_size), (size, size))

    def _slice_args(self, geo: ImageGeometry) -> tuple:
        """Per-row and per-column inputs of the slice kernel for this geometry (all O(rows + cols))."""
        rows, cols = geo.shape
        a = self.volume.index_to_world  # index step -> world mm
        fr = np.fft.fftfreq(rows, d=geo.pixel_size)  # cycles / mm along down
        fc = np.fft.fftfreq(cols, d=geo.pixel_size)  # along right
        # world frequency xi = fc * right + fr * down; index frequency kappa = A^T xi (cycles / index)
        kr = a.T @ geo.down
        kc = a.T @ geo.right
        # the padded grid holds index n at (n - n // 2); the image centre is at index n_c; pixel centres sit
        # at (p - (size - 1) / 2) pixels from it
        shift = (np.asarray(self.volume.shape) // 2) - self.volume.index_from_world(geo.centre)
        row_phase = np.fft.fftfreq(rows) * (rows - 1) / 2.0
        col_phase = np.fft.fftfreq(cols) * (cols - 1) / 2.0
        scale = self.volume.voxel_volume / geo.pixel_size**2
        return fr, fc, kr, kc, row_phase, col_phase, shift.astype(np.float64), float(scale)

    def _ifft_plan(self, shape: tuple[int, int], count: int) -> tuple[np.ndarray, pyfftw.FFTW]:
        """An in-place inverse 2-D FFT of ``count`` images of ``shape`` and its buffer (count, rows, cols)."""
        key = (count, *shape)
        if key not in self._fft_plans:
            buf = pyfftw.empty_aligned(key, dtype=np.complex64)
            # measured once per image size (0.13 s at 9 x 256^2, bounded at 0.5 s; later sizes reuse FFTW's
            # wisdom), then 1.6 ms per view instead of 4.2 ms with FFTW_ESTIMATE on 2 cores
            plan = pyfftw.FFTW(buf, buf, axes=(1, 2), direction="FFTW_BACKWARD", threads=self.threads,
                               flags=("FFTW_MEASURE",), planning_timelimit=0.5)
            # keep the last few (preview and final alternate while the user drags; M images and one each)
            self._fft_plans = remember(self._fft_plans, key, (buf, plan), keep=8)
        return self._fft_plans[key]

    def _slice(self, geo: ImageGeometry, gamma: np.ndarray, mixed: np.ndarray
               ) -> tuple[np.ndarray, pyfftw.FFTW, dict]:
        """The view's M slices (in the M-image plan's buffer; the plan turns them into the images P_m) and,
        into ``mixed``, their sum weighted by gamma."""
        t0 = time.perf_counter()
        args = self._slice_args(geo)
        t1 = time.perf_counter()
        buf, plan = self._ifft_plan(geo.shape, self.basis.n_spectra)
        with _kernel_lock:
            # dynamic chunks: a busy core then slows the gather instead of stalling it (measured under load:
            # median 88 ms / max 111 ms against 103 / 202 ms with numba's static split)
            old = numba.set_parallel_chunksize(2)
            try:
                _kernels.slice_view(self.spectra, self.kernel_width, self.beta, *args, gamma, buf, mixed)
            finally:
                numba.set_parallel_chunksize(old)
        t2 = time.perf_counter()
        # the plan's own buffer holds the view's slices (then images) until the next view of this size
        # overwrites it (a copy of 9 x 256^2 values cost 1.5 ms per view)
        return buf, plan, {"points_ms": 1e3 * (t1 - t0), "slice_ms": 1e3 * (t2 - t1)}

    def view_images(self, rotation: np.ndarray, quality: str = "final", image_size: int | None = None,
                    pixel_size: float | None = None, centre: np.ndarray | None = None
                    ) -> tuple[np.ndarray, ImageGeometry]:
        """A copy of the M complex images P_m of a view (computed, or the cached ones of the current view)."""
        with self._lock:
            geo = self.geometry(rotation, quality, image_size, pixel_size, centre)
            geo = self._view_images(geo, np.zeros(self.basis.n_spectra, np.complex128))[1]
            self._transform_view()
            return self._images.copy(), geo  # type: ignore[union-attr]

    def _view_images(self, geo: ImageGeometry, gamma: np.ndarray) -> tuple[np.ndarray, ImageGeometry, dict, bool]:
        """(slices or images of the view, its geometry, timings, resliced). A new view is sliced, and its
        slices' sum weighted by ``gamma`` lands in the one-image plan's buffer, ready for its inverse FFT."""
        key = geo.view_key
        if key == self._view_key and self._images is not None:
            return self._images, self._view_geometry, {}, False  # type: ignore[return-value]
        self._view_key = None  # the slice overwrites the buffer of the last view of this size
        images, self._view_plan, timings = self._slice(geo, gamma, self._ifft_plan(geo.shape, 1)[0][0])
        self._view_key, self._images, self._view_geometry, self._transformed = key, images, geo, False
        return images, geo, timings, True

    def _transform_view(self) -> float:
        """Turn the current view's slices S_m into its images P_m (in place, once); returns the ms it took."""
        if self._transformed or self._view_plan is None:
            return 0.0
        t0 = time.perf_counter()
        self._view_plan()  # in place on self._images, the plan's buffer
        self._transformed = True
        return 1e3 * (time.perf_counter() - t0)

    def coefficients(self, transfer: TransferFunction) -> np.ndarray:
        """The coefficients gamma_m of a transfer function (with the refinement slot when it is refined)."""
        if not isinstance(transfer, TransferFunction):
            raise TypeError(f"`transfer` must be a TransferFunction, got {type(transfer).__name__}")
        gamma = np.array(self.basis.coefficients(transfer), dtype=np.complex128)  # ours: refinement adds to it
        if self._refined is not None and transfer == self._refined:
            gamma[self.basis.free_slot] += -1j  # Re(-i P) = Im(P): the residual's projection
        return gamma

    def render(self, rotation: np.ndarray, transfer: TransferFunction, quality: str = "final",
               image_size: int | None = None, pixel_size: float | None = None,
               centre: np.ndarray | None = None, request_id: int | None = None, antialias: bool = False) -> Frame:
        """Render one frame: a new view slices and FFTs; the same view with another ``transfer`` only reweights.

        Parameters
        ----------
        rotation : (3, 3) array_like
            Columns: world directions of the image's right, down and the viewing direction.
        transfer : TransferFunction
        quality : {'preview', 'final'}
            ``preview`` renders half the image size, for interaction.
        image_size : int, optional
            Final-quality image size in pixels (square); default ``self.image_size``.
        pixel_size : float, optional
            Pixel size in mm; overrides the size rule (then ``image_size`` is taken as is).
        centre : (3,) array_like, optional
            World point at the image centre; default the volume centre.
        antialias : bool
            Taper the finished image's spectrum to suppress ringing at sharp edges (:mod:`fvr_core.antialias`;
            a little softer, about 1 ms at 256^2).
        """
        t0 = time.perf_counter()
        gamma = self.coefficients(transfer)
        runs = self.exact_bins(transfer)  # decided before the weighted sum streams the images through the caches
        geo = self.geometry(rotation, quality, image_size, pixel_size, centre)
        with self._lock:
            images, geo, timings, resliced = self._view_images(geo, gamma)
            t1 = time.perf_counter()
            out = np.empty(geo.shape, dtype=np.float32)
            with _kernel_lock:
                if resliced:  # the view's first frame: one inverse FFT of the weighted slice (0.4 ms, not 2)
                    one, plan = self._ifft_plan(geo.shape, 1)
                    plan()
                    np.copyto(out, one[0].real)
                    timings["fft_ms"] = 1e3 * (time.perf_counter() - t1)
                else:  # another frame of this view: the images P_m (transformed once), then a weighted sum
                    timings = {"fft_ms": self._transform_view()}
                    _kernels.weighted_sum(images, gamma, out)
            t2 = time.perf_counter()
            band_voxels = self._correct_edges(out, geo, transfer, gamma, runs)
        t3 = time.perf_counter()
        timings = dict(timings, weight_ms=1e3 * (t2 - t1), band_ms=1e3 * (t3 - t2), band_voxels=band_voxels)
        if antialias:
            out = antialias_image(out)
            timings["antialias_ms"] = 1e3 * (time.perf_counter() - t3)
        timings["total_ms"] = 1e3 * (time.perf_counter() - t0)
        return Frame(out, geo, transfer, quality, gamma, timings, request_id, resliced, bool(antialias))

    def exact_bins(self, transfer: TransferFunction) -> list[tuple[int, int]]:
        """Inclusive runs of value-grid bins whose voxels the image of ``transfer`` gets exactly in the
        spatial domain (none once ``transfer`` is refined, or without exact edges)."""
        bands = self.basis.bands
        if self._buckets is None or bands is None or (self._refined is not None and transfer == self._refined):
            return []
        found = self._exact_runs.get(transfer)  # a frame asks three times (image, plotted weight, estimate)
        if found is None:
            found = self._worthwhile_runs(transfer, bands)
            self._exact_runs = remember(self._exact_runs, transfer, found)
        return list(found)

    def _worthwhile_runs(self, transfer: TransferFunction, bands: EdgeBands) -> list[tuple[int, int]]:
        runs = bands.corrected_bins(transfer)
        if not runs:
            return []
        # worth it? the residual the bands hold against the classified mass (both per bin, from the counts).
        # Measured at voxel resolution, front and side (the benchmark's 40 thresholds on bonsai and engine, CTs
        # every 200 HU from -300 to 1100): where the bands held under 7 %, the basis alone was within 0.5-2.5 %
        # (exact edges: 0.2-1.3 %); where they held 7-99 % (CTs at 100 HU and up, engine above 140), 2.3-30 %
        # without them and 0.8-3.4 % with. At 7 % a dragged frame stays within the worst error the bands
        # leave elsewhere, and a threshold change below it is the weighted sum alone (0.2 ms at 256^2, not 2)
        assert self._bin_mass is not None  # exact edges group the voxels
        held, mass = _kernels.band_gain(self._bin_mass, self._values, self.basis.functions,
                                        self.basis.coefficients(transfer), np.array(runs, dtype=np.int64),
                                        _kernels.MODES[transfer.mode], float(transfer.lo),
                                        float(transfer.hi) if transfer.hi is not None else 0.0, float(transfer.soft))
        return runs if held > self.band_min_gain * mass else []

    def _correct_edges(self, out: np.ndarray, geo: ImageGeometry, transfer: TransferFunction,
                       gamma: np.ndarray, runs: list[tuple[int, int]] | None = None) -> int:
        """Add the exact residual of the band voxels (``runs``, default ``exact_bins(transfer)``) to ``out``;
        returns how many voxels were splatted."""
        runs = self.exact_bins(transfer) if runs is None else runs
        if not runs:
            return 0
        wt_table = self.basis.effective_weight(gamma)  # the weight the basis image applies, per grid node
        a = self.volume.index_to_world
        origin = self.volume.world_from_index(np.zeros(3))
        p00 = geo.pixel00
        col_map = np.append(a.T @ geo.right, (origin - p00) @ geo.right) / geo.pixel_size
        row_map = np.append(a.T @ geo.down, (origin - p00) @ geo.down) / geo.pixel_size
        scale = self.volume.voxel_volume / geo.pixel_size**2
        with _kernel_lock:
            return self._buckets.splat(runs, transfer, wt_table, self.grid.start, self.grid.step,  # type: ignore[union-attr]
                                       self.floor, col_map, row_map, scale, out, exact_bins=self._integer_grid)

    def render_request(self, request: RenderRequest) -> Frame:
        """Render a :class:`RenderRequest` (the worker's entry point)."""
        return self.render(request.rotation, request.transfer, request.quality, request.image_size,
                           request_id=request.id, antialias=request.antialias)

    # ------------------------------------------------------------------------------------ diagnostics
    def effective_weight(self, transfer: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
        """(values, w_t(values)): the weight the image applies for ``transfer``, for plotting.

        The basis's truncated weight, exact in the bands of exact edges; everywhere exact once ``transfer`` is
        refined.
        """
        v = self.grid.values
        if self._refined is not None and transfer == self._refined:
            return v, transfer.weight(v)
        wt = self.basis.effective_weight(self.basis.coefficients(transfer))
        for a, b in self.exact_bins(transfer):
            wt[a: b + 1] = transfer.weight(v[a: b + 1])
        return v, wt

    def kept_fraction(self, transfer: TransferFunction) -> float:
        """Fraction of the classified mass that ``transfer`` keeps (0.0: nothing, the exact image is empty)."""
        return kept_fraction(self.grid.values, self.hist, self.floor, transfer)

    def error_estimate(self, rotation: np.ndarray, transfer: TransferFunction) -> dict:
        """Estimated relative L2 error of the image for this view and transfer function, the paper's bound, and
        the fraction of the classified mass kept. Where nothing is kept the relative error is undefined: NaN."""
        kept = self.kept_fraction(transfer)
        est = math.nan if kept == 0.0 else self.estimator.estimate(
            check_rotation(rotation), transfer, self.effective_weight(transfer)[1], self.exact_bins(transfer))
        return {"image_relative_error": est, "paper_bound": paper_bound(self.basis.n_spectra - 1),
                "refined": bool(self._refined is not None and transfer == self._refined), "kept_fraction": kept}


def render_volume(volume: Volume, rotation: np.ndarray, transfer: TransferFunction, **kwargs) -> Frame:
    """One-shot render: build a :class:`FourierRenderer` and render one final-quality frame."""
    quality = kwargs.pop("quality", "final")
    image_size = kwargs.pop("image_size", None)
    return FourierRenderer(volume, **kwargs).render(rotation, transfer, quality, image_size)
