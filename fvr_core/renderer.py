"""FourierRenderer: pre-transformed basis spectra (built once) and cheap per-view / per-threshold rendering.

How a frame is computed (``fvr_core.spectra`` holds the spectra; ``docs/method.md`` the mathematics):

1. Preprocessing (once): the volume is scanned (``fvr_core.scan``) and cut to the box of its voxels above the
   floor (the others weigh nothing in any image). For each complex basis function c_m, the basis volume
   x(v) c_m(v) of that box is pre-compensated for the ES kernel, zero-padded (oversampling ``sigma``) and
   3-D Fourier transformed; the M spectra are stored as int16 with a step per column (``storage='int16'``,
   half of float32) in the columns of ``spectra.ColumnLayout``.
2. New view: the spectra are sampled on the central slice perpendicular to the view (a type-2 NUFFT
   interpolation with the ES kernel) and phase-shifted to the image centre: the M slices S_m, which are
   kept, and their sum weighted by the frame's gamma_m, whose one inverse 2-D FFT is the view's first frame.
3. Transfer-function change at the same view: the coefficients gamma_m of the new w are computed (a few
   hundred multiply-adds) and the image is ``Re(sum_m gamma_m P_m)`` with the M complex images
   P_m = IFFT(S_m) of the view, transformed (in place of the slices) when the view's second frame needs
   them: no slicing, and after that no FFT.
4. Refinement (:meth:`FourierRenderer.refine`): once a transfer function rests, the spectrum of its exactly
   classified volume x(v) w(v) is built (one real 3-D FFT, a ``spectra.HalfSpectrum``). Every view of that
   transfer function is then exact up to the slice interpolation, and its slices read one spectrum instead
   of M: a new view costs a fraction of step 2.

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
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
import pyfftw

from . import _kernels
from . import cache as _cache
from . import spectra as _sp
from ._es import es_beta, es_transform
from ._fftsize import next_fast_even_size, next_fast_size
from ._memory import available_memory, total_memory
from ._recent import remember
from ._spectra_kernels import n_tiles as _n_tiles
from .antialias import suppress_ringing
from .bands import DEFAULT_BAND_BUDGET, SPLAT_BETA, SPLAT_OVERSAMPLE, EdgeBands, VoxelBuckets
from .basis import BASES, SVDBasis, ValueBasis, ValueGrid, make_basis
from .estimate import ErrorEstimator, footprint_gap
from .scan import Cancelled as _ScanCancelled
from .scan import scan_volume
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
    "View",
    "MemoryChoice",
    "memory_estimate",
    "MemoryPlan",
    "plan_memory",
    "default_memory_limit",
    "render_volume",
]

#: Quality presets: ``preview`` renders half the image size (4x fewer slice samples) for interaction;
#: ``final`` renders the full size. Both use the kernel the spectra were pre-compensated for.
QUALITIES = {"preview": 0.5, "final": 1.0}

#: oversampling of the padded grid: at 1.35 the int16 spectra's slices stay within 6.4e-4 of the exact DFT
#: (white noise, the hardest case; float32: 4.5e-4) where 1.3 reached 1.02e-3 (tests/fvr_core/test_renderer.py)
DEFAULT_SIGMA = 1.35
DEFAULT_WIDTH = 6
DEFAULT_IMAGE_SIZE = 256
DEFAULT_STORAGE = "int16"

#: largest |value| accepted: the float32 spectra sum up to ~1e8 voxels of it without overflowing (3.4e38)
MAX_ABS_VALUE = 1e29
#: largest sum of classified values (value - floor over the box's voxels, times the pixel scale in an image)
#: the float32 spectra and images hold with a margin for the kernel weights and the FFT (float32 max 3.4e38;
#: a 60^3 volume of 9e28 in 1 m voxels at 512^2 reaches 4.7e38 and gave an Inf image)
MAX_SUM = 1e37
#: smallest spread of classified values (largest value - floor) float32 spectra resolve: below it, products
#: with the kernel weights and the int16 scales underflow (float32 normals start at 1.2e-38)
MIN_SPREAD = 1e-20

#: exact edges are splatted only when the residual in their bands exceeds this fraction of the classified mass
#: (the measurements behind it: FourierRenderer._worthwhile_runs)
BAND_MIN_GAIN = 0.02

#: measured relative residual of a slice against the exact DFT (white noise, the hardest case; the spectra's
#: storage: int16 for the M basis spectra by default, float32 for a refined spectrum; tests/fvr_core/test_renderer.py)
SLICE_RESIDUAL = {"int16": 6.4e-4, "float32": 4.5e-4}

#: pixels around a fitted view's projected extent (FourierRenderer.fitted_geometry): room for the ringing tails
#: of edges at the box's border before the periodic image wraps them onto the other side
FIT_MARGIN = 8

_request_ids = itertools.count(1)
_kernel_lock = _sp.kernel_lock  # numba's workqueue threading layer must not be entered concurrently


class PreprocessCancelled(Exception):
    """Raised inside preprocessing when the ``cancel`` callback returned True."""


@dataclass(frozen=True)
class MemoryChoice:
    """A way to make a volume fit: ``label`` for a person ("fewer terms (--terms 4: 5 spectra, 2.1 GiB)"),
    ``changes`` for a program: renderer arguments (``n_spectra``, ``exact_edges``) or ``downsample`` (a load
    option), and ``nbytes`` it would need."""

    label: str
    changes: dict
    nbytes: int


class NotEnoughMemoryError(RuntimeError):
    """The spectra would not fit in the memory available; the message says how much and what to change, and
    ``choices`` lists the changes that fit (:class:`MemoryChoice`, empty when none does)."""

    def __init__(self, message: str, choices: tuple[MemoryChoice, ...] = ()) -> None:
        super().__init__(message)
        self.choices = tuple(choices)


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
        object.__setattr__(
            self,
            "view_key",
            (
                self.rotation.round(12).tobytes(),
                self.centre.round(9).tobytes(),
                float(self.pixel_size),
                tuple(self.shape),
            ),
        )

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
        return (
            self.centre
            - (cols - 1) / 2.0 * self.pixel_size * self.right
            - (rows - 1) / 2.0 * self.pixel_size * self.down
        )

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
    #: the image went through the footprint filter (fvr_core.antialias.footprint_filter) and was clipped at 0
    antialiased: bool = False
    #: for a filtered final frame: fvr_core.estimate.footprint_gap of its image before the filter (NaN otherwise)
    footprint_gap: float = math.nan


def default_memory_limit() -> int:
    """Bytes the renderer may use when ``max_bytes`` is not given: 45 % of the machine's memory (so that a
    viewer, the other programs of a clinical workstation and the page cache keep the rest), and never more
    than 85 % of what is available now; 8 GiB if unknown."""
    total = total_memory()
    avail = available_memory()
    limits = [int(0.45 * total)] if total else []
    if avail:
        limits.append(int(0.85 * avail))
    return min(limits) if limits else 8 << 30


#: shortest padded axis: a slice sample's kernel taps (up to 8) must fit in one period
MIN_PADDED = 16


def padded_shape(shape: tuple[int, int, int], sigma: float) -> tuple[int, int, int]:
    """Zero-padded grid for oversampling ``sigma``: FFT-friendly sizes >= sigma * n (and >= ``MIN_PADDED``)
    per axis."""
    return tuple(next_fast_size(max(int(np.ceil(sigma * n)), MIN_PADDED)) for n in shape)  # type: ignore[return-value]


#: band radii (cycles per voxel) tried when the whole Nyquist cube does not fit: the Nyquist sphere and a
#: little more (about 56-94 % of the cube's cells); below 1/2 the image would lose the data's resolution
BAND_CHOICES = (0.75, 0.7, 0.65, 0.6, 0.55, 0.5)


@dataclass(frozen=True)
class MemoryPlan:
    """How the spectra of a volume would be stored and what they cost (bytes).

    ``peak`` counts the spectra, the voxels grouped for exact edges and the largest transient (the x-transformed
    lines while building, or the refinement's exact spectrum); the volume itself and the program are extra.
    """

    box_shape: tuple[int, int, int]
    grid: tuple[int, int, int]
    n_spectra: int
    storage: str
    band: float
    spectra: int
    building: int
    exact: int
    groups: int

    @property
    def peak(self) -> int:
        return self.spectra + self.groups + max(self.building, self.exact)

    def describe(self) -> str:
        band = "" if not math.isfinite(self.band) else f", band-limited to |k| <= {self.band:g} / voxel"
        return f"{self.n_spectra} spectra of {self.grid} ({self.storage}{band}): {_gib(self.peak)}"


def _blocks_bytes(q: int, box: tuple[int, int, int]) -> int:
    return -(-q // 8) * 8 * box[1] * box[2] * 8


def plan_memory(
    box_shape: tuple[int, int, int],
    n_spectra: int,
    sigma: float = DEFAULT_SIGMA,
    width: int = DEFAULT_WIDTH,
    storage: str = DEFAULT_STORAGE,
    band: float = math.inf,
    grouped_voxels: int = 0,
    value_bytes: int = 0,
) -> MemoryPlan:
    """The :class:`MemoryPlan` of a box of voxels (``grouped_voxels`` of them grouped for exact edges, with
    ``value_bytes`` each for their values: 0 on an integer grid, 4 otherwise)."""
    grid = padded_shape(box_shape, sigma)
    cells = _sp.ColumnLayout.count_cells(grid, width, band)
    half_cells = _sp.ColumnLayout.count_cells(grid, width, band, half=True)
    item = 2 if storage == "int16" else 4
    spectra = cells * 2 * n_spectra * item
    building = _blocks_bytes(grid[0], box_shape)
    exact = half_cells * 8  # its x-transformed lines live inside it while it is built (spectra.py)
    groups = VoxelBuckets.bytes_needed(grouped_voxels, value_bytes)
    return MemoryPlan(
        (int(box_shape[0]), int(box_shape[1]), int(box_shape[2])),
        grid,
        int(n_spectra),
        storage,
        float(band),
        int(spectra),
        int(building),
        int(exact),
        int(groups),
    )


def memory_estimate(
    shape: tuple[int, int, int],
    n_spectra: int,
    sigma: float = DEFAULT_SIGMA,
    exact_edges: bool = False,
    storage: str = DEFAULT_STORAGE,
) -> int:
    """Peak bytes of the renderer for a box of ``shape`` voxels (see :class:`MemoryPlan`; with ``exact_edges``
    every voxel is counted as grouped, a bound)."""
    voxels = int(np.prod(shape, dtype=np.int64)) if exact_edges else 0
    return plan_memory(
        (int(shape[0]), int(shape[1]), int(shape[2])), n_spectra, sigma, DEFAULT_WIDTH, storage, math.inf, voxels, 4
    ).peak


def _whole_number(value: object, name: str, unit: str) -> int:
    """An integer argument (a whole float is accepted), or a TypeError that names it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"`{name}` must be a whole number of {unit}, got {value!r}")
    if not (math.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"`{name}` must be a whole number of {unit}, got {value!r}")
    return int(value)


def _positive_number(value: object, name: str, unit: str) -> float:
    """A finite positive float argument, or an error that names it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"`{name}` must be a positive number of {unit}, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"`{name}` must be a positive number of {unit}, got {value!r}")
    return float(value)


def _world_point(p: object, name: str) -> np.ndarray:
    """A finite world point (3,) in mm, or a ValueError that names the argument."""
    try:
        c = np.asarray(p, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be 3 numbers (a world point in mm), got {p!r}") from None
    if not np.isfinite(c).all():
        raise ValueError(f"`{name}` must be a finite world point in mm, got {tuple(float(x) for x in c)}")
    return c


@dataclass(frozen=True)
class View:
    """One view of a :class:`FourierRenderer` (from ``renderer.view(rotation, ...)``): the geometry is fixed,
    the spectra are sliced once, and each transfer function is rendered on it by a weighted sum.

    The renderer keeps the slices of one view at a time: rendering another view (through any View or
    ``renderer.render``) and coming back slices again. Frames of a view share its ``geometry``.
    """

    renderer: FourierRenderer
    geometry: ImageGeometry
    quality: str = "final"

    @property
    def key(self) -> tuple:
        """What tells views apart (rotation, centre, pixel size, shape), for callers that remember views."""
        return self.geometry.view_key

    def prepare(self, interrupt: Callable[[], bool] | None = None) -> bool:
        """Slice the spectra for this view now (ahead of its first threshold change); ``interrupt`` is polled
        every 20 ms or so. True when the view's images are ready, False if interrupted."""
        return self.renderer._prepare_on(self.geometry, interrupt)

    @property
    def prepared(self) -> bool:
        """Whether a transfer-function change on this view is only a weighted sum now."""
        r = self.renderer
        return r._images is not None and r._view_key == r.working_geometry(self.geometry).view_key

    def render(
        self,
        transfer: TransferFunction,
        antialias: bool = False,
        request_id: int | None = None,
        exact_edges: bool = True,
    ) -> Frame:
        """The frame of ``transfer`` on this view (exact when ``transfer`` is the renderer's refined one).
        ``exact_edges=False``: the basis alone, without the band voxels' spatial splat (the weighted sum only;
        a window on a 256^3 volume splats 2.5-5e5 voxels, 10-20 ms, ``fvr_core.classes``)."""
        return self.renderer._render_on(
            self.geometry, transfer, self.quality, request_id, antialias, time.perf_counter(), exact_edges
        )


def _check_floor(floor: float, vmin: float, name: str, units: str) -> None:
    """Refuse a floor above the data minimum, in one line (see :class:`FourierRenderer`'s ``floor``)."""
    if floor > vmin:
        default = default_floor(units, vmin)
        raise ValueError(
            f"the floor {floor!r} is above the smallest value {vmin!r} of {name}: every value must be at "
            f"or above the floor (give {vmin!r} or less, or leave it out for the default {default!r})"
        )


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
        Value mapped to zero weight; default -1024 for CT in HU (or the data minimum when it is lower), the data
        minimum otherwise. Any value at or below the data minimum is accepted (values far below it only waste
        the value range: their images are the same); a floor above the data minimum raises ValueError.
    sigma : float, optional
        Oversampling factor of the padded spectra.
    kernel_width : int, optional
        ES kernel taps per axis; 6 at sigma 1.35 keeps slice interpolation within 1e-3 of the exact DFT.
    image_size : int, optional
        Default image size in pixels (square) at final quality; the field of view is the volume's
        diagonal, so no rotation ever wraps the projection around.
    progress : callable(fraction, message), optional
    cancel : callable() -> bool, optional
        Polled between chunks (every few tens of milliseconds); returning True raises
        :class:`PreprocessCancelled`.
    max_bytes : int, optional
        Memory the renderer may use (default :func:`default_memory_limit`). When the whole Nyquist cube does
        not fit, the spectra are band-limited to the largest sphere that does (``band``); when even the
        Nyquist sphere does not fit, :class:`NotEnoughMemoryError` names choices that do.
    threads : int, optional
        FFT threads; default all cores.
    exact_edges : bool, optional
        With the SVD basis (default True): render the voxels near each transfer-function edge exactly, in
        the spatial domain, and fit the basis to the transfer function smoothed across those bands
        (:mod:`fvr_core.bands`). Costs 6 bytes per voxel (10 for non-integer data) and about a millisecond
        per 10^5 band voxels per frame; the Fourier basis never uses it.
    band_budget : int, optional
        Most voxels corrected per edge.
    band_min_gain : float, optional
        Correct the bands only where the residual they hold exceeds this fraction of the classified mass
        (default :data:`BAND_MIN_GAIN`); 0 corrects them always.
    storage : {'int16', 'float32'}, optional
        How the M spectra's values are stored (``fvr_core.spectra``); int16 needs half the memory.
    band : float, optional
        Keep only frequencies |kappa| <= band (cycles per voxel) of the spectra; default: the whole Nyquist
        cube when it fits ``max_bytes``, else the largest of :data:`BAND_CHOICES` that does.
    cache : fvr_core.cache.SpectraCache, optional
        Where built spectra are kept between runs (``fvr_core.cache.default_cache()`` in the viewer and
        ``fvr render``): a volume opened again with the same parameters skips preprocessing. None: no cache.

    Notes
    -----
    ``render`` may be called from one background thread while other threads read the returned frames;
    calls are serialised by an internal lock and every frame owns its arrays.
    """

    def __init__(
        self,
        volume: Volume,
        basis: str | ValueBasis = "svd",
        n_spectra: int = 9,
        floor: float | None = None,
        sigma: float = DEFAULT_SIGMA,
        kernel_width: int = DEFAULT_WIDTH,
        image_size: int = DEFAULT_IMAGE_SIZE,
        progress: Callable[[float, str], None] | None = None,
        cancel: Callable[[], bool] | None = None,
        max_bytes: int | None = None,
        threads: int | None = None,
        exact_edges: bool = True,
        band_budget: int = DEFAULT_BAND_BUDGET,
        band_min_gain: float = BAND_MIN_GAIN,
        storage: str = DEFAULT_STORAGE,
        band: float | None = None,
        cache: _cache.SpectraCache | None = None,
    ) -> None:
        t_start = time.perf_counter()
        if not isinstance(volume, Volume):
            raise TypeError(f"`volume` must be a fvr_core.Volume, got {type(volume).__name__}")
        n_spectra = _whole_number(n_spectra, "n_spectra", "spectra")
        if not (1 <= n_spectra <= 64):
            raise ValueError(f"`n_spectra` must be between 1 and 64, got {n_spectra}")
        sigma = _positive_number(sigma, "sigma", "(oversampling factor)")
        if not (1.0 <= sigma <= 3.0):
            raise ValueError(f"`sigma` (oversampling) must be between 1 and 3, got {sigma}")
        kernel_width = _whole_number(kernel_width, "kernel_width", "taps")
        if kernel_width not in range(2, 9):
            raise ValueError(f"`kernel_width` must be 2..8 taps, got {kernel_width}")
        image_size = _whole_number(image_size, "image_size", "pixels")
        if not 8 <= image_size <= 8192:
            raise ValueError(f"`image_size` must be 8..8192 pixels, got {image_size}")
        if isinstance(band_min_gain, (bool, str)) or not (
            isinstance(band_min_gain, (int, float, np.number)) and math.isfinite(band_min_gain) and band_min_gain >= 0
        ):
            raise ValueError(f"`band_min_gain` must be a fraction >= 0, got {band_min_gain!r}")
        if storage not in _sp.STORAGES:
            raise ValueError(f"`storage` must be one of {_sp.STORAGES}, got {storage!r}")
        if band is not None:
            band = _positive_number(band, "band", "cycles per voxel (0.5: Nyquist)")
        if floor is not None:
            if isinstance(floor, (bool, np.bool_)) or not isinstance(floor, (int, float, np.integer, np.floating)):
                raise TypeError(f"the `floor` must be a number in the data's units, got {floor!r}")
            if not math.isfinite(floor):
                raise ValueError(f"the floor must be a finite value in the data's units, got {floor}")
            floor = float(floor)
        if max_bytes is not None:
            max_bytes = _whole_number(max_bytes, "max_bytes", "bytes")
        if threads is not None:
            threads = _whole_number(threads, "threads", "threads")
            if threads < 1:
                raise ValueError(f"`threads` must be 1 or more, got {threads}")
        self.band_min_gain = float(band_min_gain)
        self.volume = volume
        self.threads = threads or os.cpu_count() or 1
        report = progress or (lambda f, m: None)
        done = [0.0]

        def monotone(f: float, message: str) -> None:  # the phases' own fractions may round a hair backwards
            done[0] = max(done[0], f)
            report(done[0], message)

        self._progress = monotone
        self._cancel = cancel or (lambda: False)
        self.sigma = float(sigma)
        self.kernel_width = int(kernel_width)
        self.beta = es_beta(self.kernel_width, self.sigma)
        self.image_size = int(image_size)
        self.field_of_view = volume.diagonal  # mm; the projection of the box never exceeds it
        self.storage = storage
        name = volume.name or "the volume"
        data = volume.data

        self._lock = threading.Lock()
        self._view_key: tuple | None = None
        self._images: np.ndarray | None = None  # (M, rows, cols) complex64 of the current view: S_m or P_m
        self._transformed = False  # whether self._images holds the images P_m (else the slices S_m)
        self._packed: np.ndarray | None = None  # (M, 2, rows, cols) int16: the images P_m, for the weighted sum
        self._packed_steps: np.ndarray | None = None  # (M, rows) their steps
        self._view_plan: pyfftw.FFTW | None = None  # the in-place FFT of self._images (S_m -> P_m)
        self._view_geometry: ImageGeometry | None = None
        self._fft_plans: dict[tuple, tuple[np.ndarray, pyfftw.FFTW]] = {}
        self._c2r_plans: dict[tuple, tuple[np.ndarray, np.ndarray, pyfftw.FFTW]] = {}  # refined frames' FFTs
        self._edge_grids: dict[tuple[int, int], _EdgeGrid] = {}
        self._refined: TransferFunction | None = None
        self._exact: _sp.HalfSpectrum | None = None  # the refined transfer function's own spectrum
        self._exact_runs: dict[TransferFunction, list[tuple[int, int]]] = {}  # recent exact_bins answers
        self._geometries: dict[tuple, ImageGeometry] = {}  # recent geometry answers (a drag keeps its view)
        self._covers: dict[tuple, ImageGeometry] = {}  # the working geometry each recent one is rendered on
        self._buckets: VoxelBuckets | None = None
        self._bin_mass: np.ndarray | None = None  # (x = value - floor) times voxels, per bin (exact edges)
        self.from_cache = False
        self.cache_key: str | None = None
        m = int(n_spectra) if isinstance(basis, str) else basis.n_spectra
        limit = default_memory_limit() if max_bytes is None else int(max_bytes)
        use_bands = bool(exact_edges) and (basis == "svd" or (not isinstance(basis, str) and basis.bands is not None))
        if isinstance(basis, str) and basis not in BASES:
            raise ValueError(f"unknown basis {basis!r}; choose one of {', '.join(BASES)}")
        _cache.load_wisdom()
        t0 = time.perf_counter()
        entry = None
        if cache is not None and isinstance(basis, str):
            self._progress(0.0, "looking for cached spectra")
            self.cache_key = cache.key(
                _cache.volume_hash(data),
                {
                    "basis": basis,
                    "n_spectra": m,
                    "floor": floor,
                    "units": volume.units,
                    "sigma": self.sigma,
                    "width": self.kernel_width,
                    "storage": storage,
                    "band": band,
                    "exact_edges": use_bands,
                    "band_budget": int(band_budget),
                },
            )
            entry = cache.load(self.cache_key)
            if entry is not None and not self._restore(entry, limit, band, band_budget, name):
                entry = None
        if entry is None:
            self._build(volume, basis, m, floor, storage, band, use_bands, band_budget, limit, name)
            if cache is not None and self.cache_key is not None:
                self._save(cache)
        self.preprocess_seconds = time.perf_counter() - t0
        self._progress(0.96, "preparing the error estimate")
        self.estimator = ErrorEstimator(volume, self.floor, self.basis)
        self._progress(0.98, "planning image transforms")
        for quality in QUALITIES:  # measured now, not in the middle of the user's first drag
            shape = self.geometry(np.eye(3), quality).shape
            self._ifft_plan(shape, self.basis.n_spectra)
            self._ifft_plan(shape, 1)
            self._c2r_plan(shape)
        if self._bin_mass is not None:  # compiled now too (1.3 s the first time on a machine, then cached on disk)
            _kernels.band_gain(
                self._bin_mass,
                self._values,
                self.basis.functions,
                np.zeros(self.basis.n_spectra, np.complex128),
                np.zeros((0, 2), np.int64),
                0,
                0.0,
                0.0,
                0.0,
            )
        self.build_seconds = time.perf_counter() - t_start
        self._progress(1.0, "ready")

    def _build(
        self,
        volume: Volume,
        basis: str | ValueBasis,
        m: int,
        floor: float | None,
        storage: str,
        band: float | None,
        use_bands: bool,
        band_budget: int,
        limit: int,
        name: str,
    ) -> None:
        """Preprocessing from the data: scan, memory plan, exact edges, basis, spectra."""
        data = volume.data
        # ---- the values: one scan (range, histogram, box above the floor, voxels per bin)
        self._progress(0.0, "analysing values")

        def floor_rule(vmin: float) -> float:
            return default_floor(volume.units, vmin) if floor is None else float(floor)

        try:
            found = scan_volume(data, floor_rule, lambda f: self._progress(0.04 * f, "analysing values"), self._cancel)
        except _ScanCancelled:
            raise PreprocessCancelled("preprocessing was cancelled") from None
        if found.nonfinite:
            raise ValueError(f"{name} contains NaN or Inf values; replace them before rendering")
        vmin, vmax = found.vmin, found.vmax
        if vmax <= vmin:
            raise ValueError(f"{name} is constant (all values {vmin:g}): nothing to render")
        if max(abs(vmin), abs(vmax)) > MAX_ABS_VALUE:
            raise ValueError(
                f"{name} has values up to {max(abs(vmin), abs(vmax)):.3g}, beyond "
                f"the {MAX_ABS_VALUE:g} the float32 spectra can sum; rescale the data (e.g. to HU or 0..1)"
            )
        self.value_range = (vmin, vmax)
        self.floor = found.floor
        _check_floor(self.floor, vmin, name, volume.units)
        self.grid = found.grid
        self._values = self.grid.values  # the grid's nodes, computed once (a threshold change reads them)
        self.hist = found.hist
        self._integer_grid = data.dtype.kind in "iub" and self.grid.step == 1.0 and float(self.grid.start).is_integer()
        self.box_lo, self.box_shape = found.box_lo, found.box_shape
        self._check_magnitude(name)

        # ---- memory: the whole Nyquist cube if it fits, else the largest sphere that does
        grouped = found.above_floor if use_bands else 0
        value_bytes = 0 if self._integer_grid else 4
        self.memory_plan = self._choose_plan(m, storage, band, grouped, value_bytes, limit, name)
        self.padded_shape = self.memory_plan.grid

        # ---- exact edges: the voxels grouped by value
        bands = None
        if use_bands:
            self._progress(0.04, "grouping voxels by value")
            try:
                self._buckets = VoxelBuckets(
                    data,
                    self.grid.start,
                    self.grid.step,
                    self.grid.n,
                    self.floor,
                    counts=found.counts,
                    keep_values=not self._integer_grid,
                    progress=lambda f: self._progress(0.04 + 0.04 * f, "grouping voxels by value"),
                    cancel=self._cancel,
                )
            except _ScanCancelled:
                raise PreprocessCancelled("preprocessing was cancelled") from None
            if isinstance(basis, str):
                bands = EdgeBands(self.grid.values, self._buckets.counts, band_budget)
        self._check_cancel()
        self._progress(0.08, "fitting the value basis")
        if isinstance(basis, str):

            def fitted(f: float) -> None:
                self._check_cancel()
                self._progress(0.08 + 0.02 * f, "fitting the value basis")

            self.basis = make_basis(
                basis, data, self.floor, m, grid=self.grid, hist=self.hist, bands=bands, progress=fitted
            )
        else:
            self.basis = basis
        if self._buckets is not None:
            self._bin_mass = np.maximum(self.grid.values - self.floor, 0.0) * self._buckets.counts
        self._check_cancel()

        # ---- the spectra
        self._box = _sp.VolumeBox.make(
            data, self.box_lo, self.box_shape, self.padded_shape, self.kernel_width, self.beta
        )
        self._layout = _sp.ColumnLayout.make(self.padded_shape, self.kernel_width, self.memory_plan.band)
        try:
            self.spectra = _sp.build_spectra(
                self._box,
                self.basis.functions,
                self.grid.start,
                self.grid.step,
                self.floor,
                self._layout,
                storage,
                self.beta,
                self.threads,
                lambda f, msg: self._progress(0.1 + 0.86 * f, msg),
                self._cancel,
            )
        except _sp.Cancelled:
            raise PreprocessCancelled("preprocessing was cancelled") from None
        _cache.save_wisdom()  # the FFT plans measured for these sizes: free next time

    # ------------------------------------------------------------------------------------------ the cache
    def _save(self, cache: _cache.SpectraCache) -> None:
        """Write what the build made to the disk cache, in the background."""
        assert self.cache_key is not None
        plan = self.memory_plan
        meta = {
            "scan": {
                "vmin": self.value_range[0],
                "vmax": self.value_range[1],
                "floor": self.floor,
                "grid": [self.grid.start, self.grid.step, self.grid.n],
                "box_lo": list(self.box_lo),
                "box_shape": list(self.box_shape),
                "integer_grid": self._integer_grid,
            },
            "plan": {
                "grid": list(plan.grid),
                "n_spectra": plan.n_spectra,
                "storage": plan.storage,
                "band": None if math.isinf(plan.band) else plan.band,
                "spectra": plan.spectra,
                "building": plan.building,
                "exact": plan.exact,
                "groups": plan.groups,
            },
            "basis": self.basis.name,
            "volume": self.volume.name,
        }
        arrays = {
            "hist": self.hist,
            "cells": self.spectra.cells,
            "col_step": self.spectra.col_step,
            "m_scale": self.spectra.m_scale,
        }
        if isinstance(self.basis, SVDBasis):
            arrays.update({f"basis_{k}": v for k, v in self.basis.state().items()})
        if self._buckets is not None:
            arrays.update(
                buckets_offsets=self._buckets.offsets,
                buckets_ijk=self._buckets.ijk,
                buckets_values=self._buckets.values,
            )
        cache.save(self.cache_key, meta, arrays, mapped=("cells", "buckets_ijk", "buckets_values"))

    def _restore(self, entry: _cache.CacheEntry, limit: int, band: float | None, band_budget: int, name: str) -> bool:
        """Take a cache entry's build; False (a rebuild) when it does not fit ``limit`` or a better one would."""
        meta, arr = entry.meta, entry.arrays
        pl = meta["plan"]
        plan = MemoryPlan(
            tuple(meta["scan"]["box_shape"]),
            tuple(pl["grid"]),
            int(pl["n_spectra"]),
            pl["storage"],
            math.inf if pl["band"] is None else float(pl["band"]),
            int(pl["spectra"]),
            int(pl["building"]),
            int(pl["exact"]),
            int(pl["groups"]),
        )
        if plan.peak > limit:
            return False
        if band is None and math.isfinite(plan.band):  # band-limited for memory then: the full cube may fit now
            full = plan_memory(plan.box_shape, plan.n_spectra, self.sigma, self.kernel_width, plan.storage, math.inf)
            if full.peak + plan.groups <= limit:
                return False
        sc = meta["scan"]
        self.value_range = (float(sc["vmin"]), float(sc["vmax"]))
        self.floor = float(sc["floor"])
        _check_floor(self.floor, self.value_range[0], name, self.volume.units)  # an entry of an older version
        self.grid = ValueGrid(float(sc["grid"][0]), float(sc["grid"][1]), int(sc["grid"][2]))
        self._values = self.grid.values
        self.hist = np.array(arr["hist"])
        self._integer_grid = bool(sc["integer_grid"])
        self.box_lo, self.box_shape = tuple(sc["box_lo"]), tuple(sc["box_shape"])
        self._check_magnitude(name)
        self.memory_plan = plan
        self.padded_shape = plan.grid
        bands = None
        if "buckets_offsets" in arr:
            self._buckets = VoxelBuckets.from_arrays(arr["buckets_offsets"], arr["buckets_ijk"], arr["buckets_values"])
            bands = EdgeBands(self.grid.values, self._buckets.counts, band_budget)
            self._bin_mass = np.maximum(self.grid.values - self.floor, 0.0) * self._buckets.counts
        if meta["basis"] == "svd":
            state = {k[len("basis_") :]: v for k, v in arr.items() if k.startswith("basis_")}
            self.basis = SVDBasis.from_state(self.grid, self.floor, state, bands)
        else:
            self.basis = make_basis(
                meta["basis"], self.volume.data, self.floor, plan.n_spectra, grid=self.grid, hist=self.hist
            )
        self._box = _sp.VolumeBox.make(
            self.volume.data, self.box_lo, self.box_shape, self.padded_shape, self.kernel_width, self.beta
        )
        self._layout = _sp.ColumnLayout.make(self.padded_shape, self.kernel_width, plan.band)
        self.spectra = _sp.Spectra(
            self._layout,
            plan.n_spectra,
            plan.storage,
            self.beta,
            arr["cells"],
            np.asarray(arr["col_step"]) if plan.storage == "int16" else None,
            np.asarray(arr["m_scale"]),
        )
        self.from_cache = True
        self._progress(0.9, "cached spectra loaded")
        return True

    # ------------------------------------------------------------------------------------ preprocessing
    @property
    def classified_peak(self) -> float:
        """The largest classified value, largest value - floor (the transfer weight is at most 1)."""
        return float(self.value_range[1] - self.floor)

    def _check_magnitude(self, name: str) -> None:
        """Refuse values whose sums the float32 spectra cannot hold or resolve, with the numbers and a fix."""
        peak = self.classified_peak
        voxels = float(np.prod(self.box_shape, dtype=np.float64))
        if peak * voxels > MAX_SUM:
            raise ValueError(
                f"{name}: values up to {self.value_range[1]:g} over the floor {self.floor:g}, summed "
                f"over {voxels:.3g} voxels, reach {peak * voxels:.3g}, beyond the {MAX_SUM:g} the "
                "float32 spectra hold; raise the floor or rescale the data (e.g. to HU or 0..1)"
            )
        if peak < MIN_SPREAD:
            raise ValueError(
                f"{name}: values reach only {peak:.3g} above the floor {self.floor:g}, too small for "
                "the float32 spectra (the image would be all zero); rescale the data (e.g. to 0..1)"
            )

    def _check_cancel(self) -> None:
        if self._cancel():
            raise PreprocessCancelled("preprocessing was cancelled")

    def _choose_plan(
        self, m: int, storage: str, band: float | None, grouped: int, value_bytes: int, limit: int, name: str
    ) -> MemoryPlan:
        """The plan with the most of the spectrum that fits ``limit``; else NotEnoughMemoryError with choices."""
        box = self.box_shape
        args = (self.sigma, self.kernel_width, storage)
        if band is not None:
            plan = plan_memory(box, m, *args, float(band), grouped, value_bytes)
            if plan.peak > limit:
                raise NotEnoughMemoryError(*self._advice(plan, limit, name, m, storage, grouped, value_bytes))
            return plan
        full = plan_memory(box, m, *args, math.inf, grouped, value_bytes)
        if full.peak <= limit:
            return full
        for r in BAND_CHOICES:
            plan = plan_memory(box, m, *args, r, grouped, value_bytes)
            if plan.peak <= limit:
                return plan
        raise NotEnoughMemoryError(*self._advice(full, limit, name, m, storage, grouped, value_bytes))

    def _advice(
        self, plan: MemoryPlan, limit: int, name: str, m: int, storage: str, grouped: int, value_bytes: int
    ) -> tuple[str, tuple[MemoryChoice, ...]]:
        """What a volume that does not fit needs, and choices that fit, each with its figure."""
        box = self.box_shape
        args = (self.sigma, self.kernel_width, storage)
        smallest = BAND_CHOICES[-1]

        def need(shape: tuple[int, int, int], k: int, voxels: int) -> int:
            return plan_memory(shape, k, *args, smallest, voxels, value_bytes).peak

        choices = []
        fewer = [k for k in range(m - 1, 0, -1) if need(box, k, grouped) <= limit]
        if fewer:
            k = fewer[0]
            nbytes = need(box, k, grouped)
            choices.append(
                MemoryChoice(f"fewer terms (--terms {k - 1}: {k} spectra, {_gib(nbytes)})", {"n_spectra": k}, nbytes)
            )
        for factor in (2, 3, 4):
            small = (-(-box[0] // factor), -(-box[1] // factor), -(-box[2] // factor))
            full = plan_memory(small, m, *args, math.inf, grouped // factor**3, value_bytes).peak
            if full <= limit:
                choices.append(MemoryChoice(f"downsample by {factor} ({_gib(full)})", {"downsample": factor}, full))
                break
        plain = need(box, m, 0) if grouped else 0
        if grouped and plain <= limit:
            choices.append(MemoryChoice(f"no exact edges ({_gib(plain)})", {"exact_edges": False}, plain))
        shape = self.volume.shape
        cropped = "" if tuple(box) == tuple(shape) else f" (the box of its voxels above the floor, {tuple(box)})"
        options = (
            "; ".join(c.label for c in choices)
            if choices
            else "a smaller crop of the volume (--crop) or a machine with more memory"
        )
        message = (
            f"{name} {shape}{cropped} needs {_gib(need(box, m, grouped))} for {m} spectra even band-limited "
            f"to the Nyquist sphere, but only {_gib(limit)} can be used; choose {options}"
        )
        return message, tuple(choices)

    @property
    def band_limit(self) -> float:
        """The largest |kappa| (cycles per voxel) the images show; ``inf``: the whole Nyquist cube."""
        return self.memory_plan.band

    # ------------------------------------------------------------------------------------- refinement
    @property
    def refined_transfer(self) -> TransferFunction | None:
        """The transfer function whose image is currently exact (see :meth:`refine`), or None."""
        return self._refined

    def refine(
        self,
        transfer: TransferFunction,
        progress: Callable[[float, str], None] | None = None,
        cancel: Callable[[], bool] | None = None,
    ) -> None:
        """Make ``transfer``'s images exact: build the spectrum of its exactly classified volume x(v) w(v).

        One fill and one real 3-D FFT (about a second on a 512 x 512 x 234 CT) and half a complex spectrum of
        memory; afterwards every view of ``transfer`` equals the exact projection up to the slice
        interpolation error and costs a slice of one spectrum instead of M, while other transfer functions
        render from the basis as before. Raises :class:`PreprocessCancelled` when ``cancel()`` is True (the
        previous refinement is then gone too: its memory was reused).
        """
        if not isinstance(transfer, TransferFunction):
            raise TypeError(f"`transfer` must be a TransferFunction, got {type(transfer).__name__}")
        report = progress or (lambda f, m: None)
        stop = cancel or (lambda: False)
        layout = self._half_layout()
        with self._lock:  # the old exact spectrum's memory is reused: it stops being valid now
            cells = self._exact.cells if self._exact is not None else None
            self._exact = None
            self._refined = None
        mode = _kernels.MODES[transfer.mode]
        args = (mode, float(transfer.lo), float(transfer.hi) if transfer.hi is not None else 0.0, float(transfer.soft))
        try:
            spectrum = _sp.build_half_spectrum(
                self._box,
                args,
                self.floor,
                layout,
                self.beta,
                self.threads,
                lambda f, msg: report(0.98 * f, "refining: " + msg),
                stop,
                cells,
            )
        except _sp.Cancelled:
            raise PreprocessCancelled("refinement was cancelled") from None
        with self._lock:
            self._exact = spectrum
            self._refined = transfer
        report(1.0, "refined")

    def _half_layout(self) -> _sp.ColumnLayout:
        layout = getattr(self, "_half", None)
        if layout is None:
            layout = self._half = _sp.ColumnLayout.make(
                self.padded_shape, self.kernel_width, self.memory_plan.band, half=True
            )
        return layout

    @property
    def nbytes(self) -> int:
        """Bytes held by the spectra (and the voxels grouped for exact edges, and a refinement's spectrum)."""
        exact = self._exact.nbytes if self._exact is not None else 0
        return int(self.spectra.nbytes) + exact + (self._buckets.nbytes if self._buckets is not None else 0)

    # --------------------------------------------------------------------------------------- rendering
    def geometry(
        self,
        rotation: np.ndarray,
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        centre: np.ndarray | None = None,
    ) -> ImageGeometry:
        """The image geometry a render with these arguments produces."""
        try:
            r = np.asarray(rotation, dtype=float)
        except (TypeError, ValueError):
            r = check_rotation(rotation)  # raises the message that names `rotation`
        image_size = None if image_size is None else _whole_number(image_size, "image_size", "pixels")
        if pixel_size is not None:
            pixel_size = _positive_number(pixel_size, "pixel_size", "mm")
        if not isinstance(quality, str) or quality not in QUALITIES:
            raise ValueError(f"`quality` must be one of {tuple(QUALITIES)}, got {quality!r}")
        c = None if centre is None else _world_point(centre, "centre")
        key = (
            r.tobytes(),
            r.shape,
            quality,
            self.image_size if image_size is None else image_size,
            pixel_size,
            self.field_of_view,
            None if c is None else c.tobytes(),
        )
        geo = self._geometries.get(key)
        if geo is None:  # checking the rotation (an SVD) costs more than a threshold change's weighted sum
            geo = self._geometry(r, quality, image_size, pixel_size, c)
            self._geometries = remember(self._geometries, key, geo)
        return geo

    def _geometry(
        self,
        rotation: np.ndarray,
        quality: str,
        image_size: int | None,
        pixel_size: float | None,
        centre: np.ndarray | None,
    ) -> ImageGeometry:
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
        scale = self.volume.voxel_volume / float(pixel_size) ** 2  # classified value x voxel -> pixel
        top = self.classified_peak * float(np.prod(self.box_shape, dtype=np.float64)) * scale
        if not top <= MAX_SUM:
            raise ValueError(
                f"a {size}x{size} image with {float(pixel_size):g} mm pixels, of voxels of "
                f"{self.volume.voxel_volume:.3g} mm^3 and values up to {self.classified_peak:.3g} over the "
                f"floor, has line integrals up to {top:.3g}, beyond float32 images; use fewer or larger "
                "pixels (`image_size`, `pixel_size`) or rescale the data"
            )
        c = self.volume.center if centre is None else centre
        return ImageGeometry(check_rotation(rotation), c, float(pixel_size), (size, size))

    #: largest working image (pixels per side) a zoomed or off-centre view may need to be free of wrap-around
    MAX_WORK_SIZE = 8192

    def _box_corners(self) -> np.ndarray:
        """(8, 3) world positions (mm) of the corner voxel centres of the box of voxels above the floor."""
        lo = np.asarray(self.box_lo, dtype=float)
        hi = lo + np.asarray(self.box_shape, dtype=float) - 1.0
        corners = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])
        return self.volume.world_from_index(corners)

    def working_geometry(self, geo: ImageGeometry) -> ImageGeometry:
        """The geometry ``geo`` is rendered on: ``geo`` itself when its field of view holds the whole projection
        of the voxels above the floor, else a larger image with the same pixels and centre, cropped afterwards.

        A Fourier image is periodic over its field of view: a projection wider than the field (small pixels, or
        a centre away from the volume) would wrap around into the image. The default geometry (the volume's
        diagonal around its centre) and :meth:`fitted_geometry` always hold it. Each axis is widened only as
        far as its own extent needs (a wide, flat view stays wide and flat).
        """
        cover = self._covers.get(geo.view_key)
        if cover is not None:
            return cover
        offsets = self._box_corners() - geo.centre  # (8, 3) mm
        rows, cols = geo.shape
        shape = []
        for axis, n in ((geo.down, rows), (geo.right, cols)):
            reach = np.abs(offsets @ axis).max()  # mm from the centre
            need = int(math.ceil(2.0 * reach / geo.pixel_size)) + 1  # pixels that hold the projection
            if need <= n:
                shape.append(n)
                continue
            size = next_fast_even_size(need) + n % 2  # same parity: the image is the working image's centred crop
            if size > self.MAX_WORK_SIZE:
                raise ValueError(
                    f"an image of {cols}x{rows} pixels of {geo.pixel_size:g} mm around "
                    f"{np.round(geo.centre, 1).tolist()} mm sees a projection {2 * reach:.4g} mm wide; "
                    f"without wrap-around that needs a working image of {size} pixels, more than "
                    f"{self.MAX_WORK_SIZE}: use larger pixels or a centre nearer the volume"
                )
            shape.append(size)
        cover = (
            geo
            if tuple(shape) == (rows, cols)
            else ImageGeometry(geo.rotation, geo.centre, geo.pixel_size, (shape[0], shape[1]))
        )
        self._covers = remember(self._covers, geo.view_key, cover)
        return cover

    def data_pixel_size(self, rotation: np.ndarray) -> float:
        """The data's resolution in a view (mm): the finest spacing of the index axes that lie in the image
        plane (all axes for an oblique view, whose pixels see every axis's spacing)."""
        r = check_rotation(rotation)
        cos = np.abs(self.volume.direction.T @ r[:, 2])  # per index axis: how much it lies along the view
        spacing = np.asarray(self.volume.spacing, dtype=float)
        in_plane = spacing[cos < 1.0 - 1e-6]
        return float((in_plane if in_plane.size else spacing).min())

    def voxels_per_pixel(self, geometry: ImageGeometry) -> float:
        """The pixel size of ``geometry`` over the data's resolution in its view (:meth:`data_pixel_size`): what
        :func:`fvr_core.antialias.suppress_ringing` is told."""
        return geometry.pixel_size / self.data_pixel_size(geometry.rotation)

    def fitted_geometry(
        self,
        rotation: np.ndarray,
        quality: str = "final",
        pixel_size: float | None = None,
        margin: int = FIT_MARGIN,
    ) -> ImageGeometry:
        """The geometry of the view's projected extent: pixels of ``pixel_size`` mm (default the data's
        resolution, :meth:`data_pixel_size`; twice that at ``quality='preview'``) over the box of the voxels above
        the floor as projected on the image plane, plus ``margin`` pixels on each side for the tails of the
        band-limited edges, centred on it. Rows and columns are sized separately (a side view of a flat volume
        is wide and low). The projection lies inside it, so nothing wraps around (:meth:`working_geometry`).
        """
        r = check_rotation(rotation)
        if not isinstance(quality, str) or quality not in QUALITIES:
            raise ValueError(f"`quality` must be one of {tuple(QUALITIES)}, got {quality!r}")
        margin = _whole_number(margin, "margin", "pixels")
        if margin < 0:
            raise ValueError(f"`margin` must be 0 or more pixels, got {margin}")
        if pixel_size is None:
            pixel_size = self.data_pixel_size(r) / QUALITIES[quality]
        pixel_size = _positive_number(pixel_size, "pixel_size", "mm")
        corners = self._box_corners()
        centre = self.volume.center
        u, v = (corners - centre) @ r[:, 0], (corners - centre) @ r[:, 1]
        mid = centre + 0.5 * (u.max() + u.min()) * r[:, 0] + 0.5 * (v.max() + v.min()) * r[:, 1]
        # the voxel centres' extent plus one voxel (each voxel's own width) and the margin on both sides
        step = float(np.max(self.volume.spacing))
        cols = next_fast_even_size(int(math.ceil((u.max() - u.min() + step) / pixel_size)) + 2 * margin + 1)
        rows = next_fast_even_size(int(math.ceil((v.max() - v.min() + step) / pixel_size)) + 2 * margin + 1)
        if max(rows, cols) > self.MAX_WORK_SIZE:
            raise ValueError(
                f"the view's projected extent needs {cols}x{rows} pixels of {pixel_size:g} mm, more than "
                f"{self.MAX_WORK_SIZE} per side: give larger pixels (`pixel_size`, fvr render --pixel-size) "
                "or an image size (--size)"
            )
        square = self.geometry(r, "final", max(8, rows, cols), pixel_size, mid)  # checks the float32 range
        return ImageGeometry(square.rotation, square.centre, square.pixel_size, (max(rows, 8), max(cols, 8)))

    def _slice_args(self, geo: ImageGeometry) -> tuple:
        """Per-row and per-column inputs of the slice kernel for this geometry (all O(rows + cols))."""
        rows, cols = geo.shape
        a = self.volume.index_to_world  # index step -> world mm
        fr = np.fft.fftfreq(rows, d=geo.pixel_size)  # cycles / mm along down
        fc = np.fft.fftfreq(cols, d=geo.pixel_size)  # along right
        # world frequency xi = fc * right + fr * down; index frequency kappa = A^T xi (cycles / index)
        kr = a.T @ geo.down
        kc = a.T @ geo.right
        # the spectra's phase origin is the box's voxel box_lo + box_shape // 2; the image centre is at index
        # n_c; pixel centres sit at (p - (size - 1) / 2) pixels from it
        origin = np.asarray(self.box_lo) + np.asarray(self.box_shape) // 2
        shift = origin - self.volume.index_from_world(geo.centre)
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
            with _cache.wisdom_saved_if_learned():  # measured once per machine and size
                plan = pyfftw.FFTW(
                    buf,
                    buf,
                    axes=(1, 2),
                    direction="FFTW_BACKWARD",
                    threads=self.threads,
                    flags=("FFTW_MEASURE",),
                    planning_timelimit=0.5,
                )
            # keep the last few (preview and final alternate while the user drags; M images and one each)
            self._fft_plans = remember(self._fft_plans, key, (buf, plan), keep=8)
        return self._fft_plans[key]

    def _c2r_plan(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, pyfftw.FFTW]:
        """(half, image, plan): the inverse real FFT of a Hermitian slice's half ``half`` (1, rows, cols // 2 + 1)
        complex64 into ``image`` (rows, cols) float32. A refined frame slices one real function: its slice is
        Hermitian, so half the samples and a c2r transform give the real part of the full slice's c2c."""
        if shape not in self._c2r_plans:
            rows, cols = shape
            half = pyfftw.empty_aligned((1, rows, cols // 2 + 1), dtype=np.complex64)
            image = pyfftw.empty_aligned((rows, cols), dtype=np.float32)
            with _cache.wisdom_saved_if_learned():
                plan = pyfftw.FFTW(
                    half[0],
                    image,
                    axes=(0, 1),
                    direction="FFTW_BACKWARD",
                    threads=self.threads,
                    flags=("FFTW_MEASURE", "FFTW_DESTROY_INPUT"),
                    planning_timelimit=0.5,
                )
            self._c2r_plans = remember(self._c2r_plans, shape, (half, image, plan), keep=4)
        return self._c2r_plans[shape]

    def _edge_grid(self, shape: tuple[int, int]) -> _EdgeGrid:
        """The exact edges' fine grid and FFTs for images of ``shape`` (kept for the last few sizes)."""
        grid = self._edge_grids.get(shape)
        if grid is None:
            with _cache.wisdom_saved_if_learned():  # measured once per machine and size
                grid = _EdgeGrid(shape, self.threads)
            self._edge_grids = remember(self._edge_grids, shape, grid, keep=4)
        return grid

    def _slice(
        self,
        spectra: _sp.Spectra,
        geo: ImageGeometry,
        gamma: np.ndarray,
        out: np.ndarray,
        mixed: np.ndarray,
        interrupt: Callable[[], bool] | None = None,
        offset: np.ndarray | None = None,
    ) -> dict:
        """Slice ``spectra`` on the view's plane into ``out`` (M, rows, cols) and the gamma-weighted sum into
        ``mixed``; returns the timings. With ``interrupt``, the slice runs in parts of about 20 ms and stops
        (``timings['interrupted']``) as soon as ``interrupt()`` is True between them. ``offset``: samples read
        at kappa + offset (``spectra.Spectra.slice``; ``fvr_core.depth``)."""
        t0 = time.perf_counter()
        args = self._slice_args(geo)
        t1 = time.perf_counter()
        total = _n_tiles(*geo.shape)
        step = total if interrupt is None else max(8, total // 16)
        parts = [(a, min(total, a + step)) for a in range(0, total, step)]
        stopped = False
        for part in parts:
            if interrupt is not None and interrupt():
                stopped = True
                break
            with _kernel_lock:
                # dynamic chunks: a busy core then slows the gather instead of stalling it (measured under
                # load: median 88 ms / max 111 ms against 103 / 202 ms with numba's static split)
                old = numba.set_parallel_chunksize(2)
                try:
                    spectra.slice(*args, gamma, out, mixed, tiles=part, offset=offset)  # type: ignore[call-arg, misc]
                finally:
                    numba.set_parallel_chunksize(old)
        t2 = time.perf_counter()
        timings = {"points_ms": 1e3 * (t1 - t0), "slice_ms": 1e3 * (t2 - t1)}
        if stopped:
            timings["interrupted"] = True
        return timings

    def view_images(
        self,
        rotation: np.ndarray,
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        centre: np.ndarray | None = None,
    ) -> tuple[np.ndarray, ImageGeometry]:
        """A copy of the M complex images P_m of a view (computed, or the cached ones of the current view), and
        their geometry (the working geometry: larger than asked where the field must hold the projection)."""
        with self._lock:
            geo = self.working_geometry(self.geometry(rotation, quality, image_size, pixel_size, centre))
            geo = self._view_images(geo, np.zeros(self.basis.n_spectra, np.complex128))[1]
            self._transform_view()
            return self._images.copy(), geo  # type: ignore[union-attr]

    def prepare_view(
        self,
        rotation: np.ndarray,
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        centre: np.ndarray | None = None,
        interrupt: Callable[[], bool] | None = None,
    ) -> bool:
        """Compute the M images of a view ahead of its first transfer-function change (a refined frame of a
        new view reads only the exact spectrum). ``interrupt`` is polled every 20 ms or so; True if the images
        are ready (now or already), False if interrupted (nothing is kept)."""
        return self._prepare_on(self.geometry(rotation, quality, image_size, pixel_size, centre), interrupt)

    def _prepare_on(self, geo: ImageGeometry, interrupt: Callable[[], bool] | None = None) -> bool:
        with self._lock:
            geo = self.working_geometry(geo)
            if geo.view_key == self._view_key and self._images is not None:
                self._transform_view()
                return True
            timings = self._view_images(geo, np.zeros(self.basis.n_spectra, np.complex128), interrupt)[2]
            if timings.get("interrupted"):
                self._view_key = None
                return False
            self._transform_view()
            return True

    def _view_images(
        self, geo: ImageGeometry, gamma: np.ndarray, interrupt: Callable[[], bool] | None = None
    ) -> tuple[np.ndarray, ImageGeometry, dict, bool]:
        """(slices or images of the view, its geometry, timings, resliced). A new view is sliced, and its
        slices' sum weighted by ``gamma`` lands in the one-image plan's buffer, ready for its inverse FFT."""
        key = geo.view_key
        if key == self._view_key and self._images is not None:
            return self._images, self._view_geometry, {}, False  # type: ignore[return-value]
        self._view_key = None  # the slice overwrites the buffer of the last view of this size
        buf, plan = self._ifft_plan(geo.shape, self.basis.n_spectra)
        timings = self._slice(self.spectra, geo, gamma, buf, self._ifft_plan(geo.shape, 1)[0][0], interrupt)
        self._view_key, self._images, self._view_plan, self._view_geometry = key, buf, plan, geo
        self._transformed = False
        return buf, geo, timings, True

    def _transform_view(self) -> float:
        """Turn the current view's slices S_m into its images P_m (in place, once) and pack them as int16 for
        the weighted sum (``_kernels.pack_images``); returns the ms it took."""
        if self._transformed or self._view_plan is None or self._images is None:
            return 0.0
        t0 = time.perf_counter()
        self._view_plan()  # in place on self._images, the plan's buffer
        m, rows, cols = self._images.shape
        if self._packed is None or self._packed.shape != (m, 2, rows, cols):
            self._packed = np.empty((m, 2, rows, cols), np.int16)
            self._packed_steps = np.empty((m, rows), np.float32)
        _kernels.pack_images(self._images, self._packed, self._packed_steps)
        self._transformed = True
        return 1e3 * (time.perf_counter() - t0)

    def coefficients(self, transfer: TransferFunction) -> np.ndarray:
        """The coefficients gamma_m of a transfer function in the value basis."""
        if not isinstance(transfer, TransferFunction):
            raise TypeError(f"`transfer` must be a TransferFunction, got {type(transfer).__name__}")
        return np.array(self.basis.coefficients(transfer), dtype=np.complex128)

    def render(
        self,
        rotation: np.ndarray,
        transfer: TransferFunction,
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        centre: np.ndarray | None = None,
        request_id: int | None = None,
        antialias: bool = False,
    ) -> Frame:
        """Render one frame: a new view slices and FFTs; the same view with another ``transfer`` only reweights;
        the refined transfer function slices its own exact spectrum.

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
            Suppress ringing: filter the finished image to what the exact projection averaged over each pixel's
            footprint shows within the image's band (:func:`fvr_core.antialias.footprint_filter`), and clip it at
            0 (a line integral of weights in [0, 1] is never negative); about 1-2 ms at 256^2.
        """
        t0 = time.perf_counter()
        geo = self.geometry(rotation, quality, image_size, pixel_size, centre)
        return self._render_on(geo, transfer, quality, request_id, antialias, t0)

    def view(
        self,
        rotation: np.ndarray,
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        centre: np.ndarray | None = None,
    ) -> View:
        """The per-view step: a :class:`View` with this geometry. Its first render (or ``prepare()``) slices the
        spectra; every further transfer function on it is a weighted sum of its M images.

        >>> view = renderer.view(named_view("left"))        # doctest: +SKIP
        >>> frame = view.render(TransferFunction.threshold(300))  # doctest: +SKIP
        """
        geo = self.geometry(rotation, quality, image_size, pixel_size, centre)
        return View(self, geo, quality)

    def _render_on(
        self,
        geo: ImageGeometry,
        transfer: TransferFunction,
        quality: str,
        request_id: int | None,
        antialias: bool,
        t0: float,
        exact_edges: bool = True,
    ) -> Frame:
        gamma = self.coefficients(transfer)
        # decided before the weighted sum streams the images through the caches
        runs = self.exact_bins(transfer) if exact_edges else []
        work = self.working_geometry(geo)  # geo itself, unless a larger image must hold the whole projection
        with self._lock:
            exact = self._exact if (self._refined is not None and transfer == self._refined) else None
            out = np.empty(work.shape, dtype=np.float32)
            if exact is not None:  # the refined transfer function: one real spectrum, exact; half its slice
                half, image, plan = self._c2r_plan(work.shape)
                timings = self._slice(exact, work, np.ones(1, np.complex128), half, half[0])
                t1 = time.perf_counter()
                with _kernel_lock:
                    plan()
                    np.copyto(out, image)
                timings["fft_ms"] = 1e3 * (time.perf_counter() - t1)
                resliced = True
            else:
                images, work, timings, resliced = self._view_images(work, gamma)
                t1 = time.perf_counter()
                with _kernel_lock:
                    if resliced:  # the view's first frame: one inverse FFT of the weighted slice
                        one, plan = self._ifft_plan(work.shape, 1)
                        plan()
                        np.copyto(out, one[0].real)
                        timings["fft_ms"] = 1e3 * (time.perf_counter() - t1)
                    else:  # another frame of this view: the images P_m (transformed once), then a weighted sum
                        timings = {"fft_ms": self._transform_view()}
                        _kernels.weighted_sum_packed(self._packed, self._packed_steps, gamma, out)
            t2 = time.perf_counter()
            band_voxels = 0
            if exact is None and runs:
                # the band voxels' residual, splatted on a finer grid and taken to the band the slices hold
                ratio = work.pixel_size / self.data_pixel_size(work.rotation)
                edges = self._edge_grid(work.shape)
                edges.fine[...] = 0.0
                band_voxels = self._correct_edges(edges.fine, work, transfer, gamma, runs, SPLAT_OVERSAMPLE)
                if band_voxels:
                    with _kernel_lock:
                        out += edges.to_pixels(ratio)
        t3 = time.perf_counter()
        timings = dict(timings, weight_ms=1e3 * (t2 - t1), band_ms=1e3 * (t3 - t2), band_voxels=band_voxels)
        gap = math.nan
        if antialias:  # the footprint filter (tapered where it would ring), then no value below 0
            ratio = self.voxels_per_pixel(work)
            shown = suppress_ringing(out, ratio)
            if quality == "final":  # the readout's ringing-and-resolution part, from the unfiltered image
                gap = footprint_gap(out, ratio, filtered=True, shown=shown)
            out = shown
            timings["antialias_ms"] = 1e3 * (time.perf_counter() - t3)
        if work.shape != geo.shape:  # the requested image is the working image's centred crop
            r0, c0 = (work.shape[0] - geo.shape[0]) // 2, (work.shape[1] - geo.shape[1]) // 2
            out = np.ascontiguousarray(out[r0 : r0 + geo.shape[0], c0 : c0 + geo.shape[1]])
        if not math.isfinite(float(out.sum())):  # any NaN or Inf reaches the sum (about 30 us at 512^2)
            raise FloatingPointError(
                f"the image of {transfer.describe()} has non-finite pixels (NaN or Inf); this "
                "is a bug (please report it with the volume's value range and the view)"
            )
        timings["total_ms"] = 1e3 * (time.perf_counter() - t0)
        return Frame(out, geo, transfer, quality, gamma, timings, request_id, resliced, bool(antialias), gap)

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
        # without them and 0.8-3.4 % with. The Visible Human head at 100 and 300 HU holds 4.3-4.5 %: the basis
        # alone left 1.8-2.2 % at 1 mm pixels (over the 2 % target), exact edges 0.6-1.2 %. So 2 %: below it
        # (-300 HU: 0.6-0.9 %) the basis alone stays under 0.8 %, and a threshold change is the weighted sum
        # alone (0.2 ms at 256^2); above it the splat costs 5-17 ms per frame
        assert self._bin_mass is not None  # exact edges group the voxels
        held, mass = _kernels.band_gain(
            self._bin_mass,
            self._values,
            self.basis.functions,
            self.basis.coefficients(transfer),
            np.array(runs, dtype=np.int64),
            _kernels.MODES[transfer.mode],
            float(transfer.lo),
            float(transfer.hi) if transfer.hi is not None else 0.0,
            float(transfer.soft),
        )
        return runs if held > self.band_min_gain * mass else []

    def _correct_edges(
        self,
        out: np.ndarray,
        geo: ImageGeometry,
        transfer: TransferFunction,
        gamma: np.ndarray,
        runs: list[tuple[int, int]] | None = None,
        oversample: int = 1,
    ) -> int:
        """Add the exact residual of the band voxels (``runs``, default ``exact_bins(transfer)``) to ``out``,
        spread by the ES kernel (``fvr_core.bands``) on ``geo``'s pixels, or on a grid ``oversample`` times finer
        that shares its pixel [0, 0] (``out`` then has that many times more rows and columns; values stay line
        integrals); returns how many voxels were splatted."""
        runs = self.exact_bins(transfer) if runs is None else runs
        if not runs:
            return 0
        wt_table = self.basis.effective_weight(gamma)  # the weight the basis image applies, per grid node
        a = self.volume.index_to_world
        origin = self.volume.world_from_index(np.zeros(3))
        p00 = geo.pixel00
        step = geo.pixel_size / oversample
        col_map = np.append(a.T @ geo.right, (origin - p00) @ geo.right) / step
        row_map = np.append(a.T @ geo.down, (origin - p00) @ geo.down) / step
        scale = self.volume.voxel_volume / geo.pixel_size**2
        buckets = self._buckets
        assert buckets is not None  # exact edges are on (the caller checked)
        with _kernel_lock:
            return buckets.splat(
                runs,
                transfer,
                wt_table,
                self.grid.start,
                self.grid.step,
                self.floor,
                col_map,
                row_map,
                scale,
                out,
                exact_bins=self._integer_grid,
            )

    def render_request(self, request: RenderRequest) -> Frame:
        """Render a :class:`RenderRequest` (the worker's entry point)."""
        return self.render(
            request.rotation,
            request.transfer,
            request.quality,
            request.image_size,
            request_id=request.id,
            antialias=request.antialias,
        )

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
            wt[a : b + 1] = transfer.weight(v[a : b + 1])
        return v, wt

    def kept_fraction(self, transfer: TransferFunction) -> float:
        """Fraction of the classified mass that ``transfer`` keeps (0.0: nothing, the exact image is empty)."""
        return kept_fraction(self.grid.values, self.hist, self.floor, transfer)

    def error_estimate(self, rotation: np.ndarray, transfer: TransferFunction, frame: Frame | None = None) -> dict:
        """Estimated relative L2 difference between the image and the exact projection averaged over each
        pixel's footprint, and its parts; the paper's bound; the fraction of the classified mass kept.

        ``image_relative_error`` combines (root sum of squares, the parts being independent):

        * ``truncation``: the transfer function's truncation to the basis (0 once it is refined), estimated in
          the spatial domain (:class:`fvr_core.estimate.ErrorEstimator`);
        * ``interpolation``: the slice interpolation's measured residual (:data:`SLICE_RESIDUAL`);
        * ``resolution``: with ``frame`` (the image shown), the ringing and resolution its pixels carry: how far
          its spectrum is from that of the footprint-averaged projection (:func:`fvr_core.estimate.footprint_gap`).
          Without ``frame`` it is not counted (and ``resolution`` is NaN).

        Where nothing is kept the relative error is undefined: NaN.
        """
        kept = self.kept_fraction(transfer)
        refined = bool(self._refined is not None and transfer == self._refined)
        trunc = (
            math.nan
            if kept == 0.0
            else self.estimator.estimate(
                check_rotation(rotation), transfer, self.effective_weight(transfer)[1], self.exact_bins(transfer)
            )
        )
        interp = SLICE_RESIDUAL["float32" if refined else self.spectra.storage]
        res = math.nan
        if frame is not None:
            ratio = frame.geometry.pixel_size / self.data_pixel_size(frame.geometry.rotation)
            res = frame.footprint_gap if frame.antialiased else footprint_gap(frame.image, ratio)
        parts = [trunc, interp] + ([] if frame is None else [res])
        total = math.sqrt(sum(x * x for x in parts)) if kept != 0.0 else math.nan
        return {
            "image_relative_error": total,
            "truncation": trunc,
            "interpolation": interp,
            "resolution": res,
            "paper_bound": paper_bound(self.basis.n_spectra - 1),
            "refined": refined,
            "kept_fraction": kept,
        }


class _EdgeGrid:
    """The grid :data:`SPLAT_OVERSAMPLE` times finer than an image of ``shape`` (sharing its pixel [0, 0]) that
    the exact edges are splatted on (ES kernel, ``fvr_core.bands``), and the FFTs that take the splat to the
    pixel grid.

    :meth:`to_pixels` gives the splatted points' projection band-limited to the pixel grid (the kernel's
    transform divided out, an even axis's two Nyquist frequencies averaged) and, where the pixels are finer than the
    voxels, to the voxels' band: the image the spectra's slices give of the same voxels, so that the readout's
    footprint gap covers a dragged frame as it covers a settled one (issue 14: the bilinear splat on the pixels
    themselves was a blurred model, under-reported by up to 0.5x on pixels not aligned with the voxels).
    """

    def __init__(self, shape: tuple[int, int], threads: int) -> None:
        rows, cols = shape
        nr, nc = SPLAT_OVERSAMPLE * rows, SPLAT_OVERSAMPLE * cols
        self.shape = (rows, cols)
        self.fine = pyfftw.empty_aligned((nr, nc), dtype=np.float32)
        self._spec = pyfftw.empty_aligned((nr, nc // 2 + 1), dtype=np.complex64)
        self._band = pyfftw.empty_aligned((rows, cols // 2 + 1), dtype=np.complex64)
        self._image = pyfftw.empty_aligned((rows, cols), dtype=np.float32)
        flags = ("FFTW_MEASURE", "FFTW_DESTROY_INPUT")
        self._forward = pyfftw.FFTW(
            self.fine, self._spec, axes=(0, 1), threads=threads, flags=flags, planning_timelimit=0.5
        )
        self._inverse = pyfftw.FFTW(
            self._band,
            self._image,
            axes=(0, 1),
            direction="FFTW_BACKWARD",
            threads=threads,
            flags=flags,
            planning_timelimit=0.5,
        )
        kr = np.rint(np.fft.fftfreq(rows) * rows).astype(np.int64)  # the pixel grid's frequencies (cycles)
        kc = np.arange(cols // 2 + 1)
        self._rows = kr % nr  # where they lie in the fine grid's spectrum
        self._cols = kc
        self._nyquist = rows // 2 if rows % 2 == 0 else -1
        self._fr, self._fc = np.abs(kr) / rows, kc / cols  # cycles per pixel
        width = _kernels.SPLAT_WIDTH
        self._deconvolve = (
            1.0 / es_transform(kr / nr, width, SPLAT_BETA)[:, None] / es_transform(kc / nc, width, SPLAT_BETA)[None, :]
        ).astype(np.float32)

    def to_pixels(self, voxels_per_pixel: float) -> np.ndarray:
        """The image (rows, cols) float32 of what :attr:`fine` holds; ``fine`` is consumed. A view of a buffer
        the next call overwrites."""
        nr = self.fine.shape[0]
        self._forward()
        spec, cols = self._spec, self._cols.size
        np.take(spec[:, :cols], self._rows, axis=0, out=self._band)
        if self._nyquist >= 0:  # bin -rows/2 stands for -rows/2 and +rows/2 (the columns' pair: c2r averages it)
            k = self._nyquist
            self._band[k] = 0.5 * (spec[nr - k, :cols] + spec[k, :cols])
        self._band *= self._deconvolve
        if voxels_per_pixel < 1.0:
            half = 0.5 * float(voxels_per_pixel)
            self._band *= (self._fr <= half)[:, None] & (self._fc <= half)[None, :]
        self._inverse()
        return self._image


def render_volume(volume: Volume, rotation: np.ndarray, transfer: TransferFunction, **kwargs) -> Frame:
    """One-shot render: build a :class:`FourierRenderer` and render one final-quality frame."""
    quality = kwargs.pop("quality", "final")
    image_size = kwargs.pop("image_size", None)
    return FourierRenderer(volume, **kwargs).render(rotation, transfer, quality, image_size)
