"""Pre-transformed spectra of a volume: how they are laid out, built and sampled.

The expensive step of Fourier volume rendering (``docs/method.md``): M basis volumes are pre-compensated for
the interpolation kernel, zero-padded to a grid of P = (Px, Py, Pz) points (oversampling sigma) and 3-D
Fourier transformed once. Their spectra are then sampled at any frequency by an ES kernel of ``width`` taps
per axis (a type-2 NUFFT interpolation).

Layout (:class:`ColumnLayout`). Index frequency kappa (cycles per voxel along i, j, k) sits at grid point
g = kappa * P. The spectra are stored by *columns*: for each grid (gx, gy) a contiguous run of cells over gz,
copies of the period included, so a run of taps along z never wraps; x and y wrap through a lookup table of
column bases. Only the columns of the *band* are kept: the whole Nyquist cube (|kappa_i| <= 1/2, default)
or, where memory is short, the ball |kappa| <= ``band`` plus the kernel's reach (a radius of 1/2 keeps about
half the cube; frequencies beyond the band are zero in every image). A cell holds the M spectra's complex
values together, so one tap reads them from neighbouring bytes.

Storage (:class:`Spectra`):

* ``'int16'`` (default): each value is a 16-bit integer times a step shared by the column's cells (the
  largest value of the column over all spectra, each spectrum normalised by its own largest value). Half
  the memory of float32; the slice error against the exact DFT stays below 1e-3 at the default oversampling
  even for white noise (the flattest spectrum), see ``tests/fvr_core/test_renderer.py``.
* ``'float32'``: complex64 values, exact to float rounding.

:class:`HalfSpectrum` is one *real* volume's spectrum (the exactly classified volume of a settled transfer
function) in float32, stored for gx >= 0 only (S(-g) = conj S(g)): the same memory as one int16 complex
spectrum, and one spectrum per tap instead of M, so its slices cost a ninth of the M spectra's.

Building (:func:`build_spectra`, :func:`build_half_spectrum`) runs per spectrum: the lines of the volume
along x are filled and transformed (zero-padded to Px), then each plane of constant x frequency is gathered,
transformed over (y, z) in cache and written to its columns. Peak memory is the storage plus one spectrum's
x-transformed lines (N_z x N_y x Px complex values); progress is reported and cancellation checked between
slabs of lines and blocks of planes (each well under a second on a 512 x 512 x 234 CT).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pyfftw

from . import _spectra_kernels as _sk
from ._es import es_transform
from ._memory import fresh_zeros

__all__ = [
    "ColumnLayout",
    "Spectra",
    "HalfSpectrum",
    "STORAGES",
    "Cancelled",
    "build_spectra",
    "build_half_spectrum",
    "precompensation",
    "spectra_from_grid",
    "VolumeBox",
]

#: how the M spectra's values are stored
STORAGES = ("int16", "float32")

#: numba's workqueue threading layer must not be entered from two threads at once (renderer and builders)
kernel_lock = threading.Lock()

_PLANES_PER_BLOCK = 8  # x frequencies gathered together: one 64-byte line of the x-transformed lines


class Cancelled(Exception):
    """Raised by a builder when its ``cancel`` callback returned True (nothing of the build is kept)."""


def _unit(v: float) -> float:
    return float(v)


@dataclass(frozen=True, eq=False)
class ColumnLayout:
    """Which grid frequencies are stored, in which columns, and where.

    Parameters (of :meth:`make`)
    ----------------------------
    grid : (Px, Py, Pz)
        The padded grid (the DFT sizes); Pz even or odd.
    width : int
        Kernel taps per axis.
    band : float
        Largest |kappa| (cycles per voxel) a sample may have; ``math.inf`` keeps the whole Nyquist cube.
    half : bool
        Store gx >= 0 only (a real volume's Hermitian spectrum).
    """

    grid: tuple[int, int, int]
    width: int
    band: float
    half: bool
    margin: int
    col_gx: np.ndarray  # (C,) int64 grid x frequency of each stored column
    col_gy: np.ndarray  # (C,) int64
    col_zlo: np.ndarray  # (C,) int64 first stored gz
    col_zlen: np.ndarray  # (C,) int64 cells
    col_start: np.ndarray  # (C,) int64 first cell of the column's region
    col_mirror: np.ndarray  # (C,) int8: 1 where the column is filled as conj S(-g) (half layouts)
    plane_first: np.ndarray  # (Q,) first column fed by x-frequency plane q (FFT order index)
    plane_count: np.ndarray  # (Q,)
    base: np.ndarray  # (Ex, Ey) int64 cell of gz = 0 of the column at gx = ix - hx, gy = iy - hy
    hx: int
    hy: int
    n_cells: int

    @staticmethod
    def _extents(grid: tuple[int, int, int], width: int, band: float, half: bool) -> tuple:
        """The columns' x and y frequencies, source planes, mirrors, which are kept, and their z ranges."""
        px, py, pz = (int(n) for n in grid)
        h = int(width) // 2 + 1  # taps reach |g| <= P/2 + width/2 around samples with |g| <= P/2
        r2 = min(float(band), 1.0) ** 2  # |kappa| <= sqrt(3) / 2 in the cube: 1 keeps it all
        gy_f = np.arange(-(py // 2), (py - 1) // 2 + 1)
        if half:
            gx_s = np.arange(-h, px // 2 + h + 1)
        else:
            gx_s = np.arange(-(px // 2), (px - 1) // 2 + 1)
        # the plane that feeds each column, and whether it is a conjugate mirror
        if half:
            plane = np.where(gx_s < 0, -gx_s, np.where(gx_s > px // 2, px - gx_s, gx_s))
            mirror = ((gx_s < 0) | (gx_s > px // 2)).astype(np.int8)
        else:
            plane = np.mod(gx_s, px)
            mirror = np.zeros(gx_s.size, np.int8)
        # nearest distance of each column's periodic copies to the origin, less the kernel's reach
        dx = np.maximum(np.minimum(np.abs(gx_s), np.abs(np.abs(gx_s) - px)) - h, 0) / px
        dy = np.maximum(np.abs(gy_f) - h, 0) / py
        z_full_lo, z_full_hi = -(pz // 2) - h, pz // 2 + h
        rem = r2 - dx[:, None] ** 2 - dy[None, :] ** 2
        keep = rem >= 0.0
        with np.errstate(invalid="ignore"):
            zext = np.where(keep, np.ceil(np.sqrt(np.maximum(rem, 0.0)) * pz), 0).astype(np.int64)
        zlo = np.maximum(-zext - h, z_full_lo)
        zhi = np.minimum(zext + h, z_full_hi)
        return h, gx_s, gy_f, plane, mirror, keep, zlo, zhi

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def count_cells(grid: tuple[int, int, int], width: int, band: float = math.inf, half: bool = False) -> int:
        """The ``n_cells`` of :meth:`make` without making the layout (for memory plans, which the GUI asks for
        as the user edits the spectra's settings: ``make`` took 0.1 s of the GUI thread on a CT's grid)."""
        px, py, pz = (int(n) for n in grid)
        h = int(width) // 2 + 1
        if min(float(band), 1.0) ** 2 >= 0.75:  # the whole cube: every column, every z (see _extents)
            nx = px // 2 + 2 * h + 1 if half else px
            return nx * py * (2 * (pz // 2) + 2 * h + 1)
        _, _, _, _, _, keep, zlo, zhi = ColumnLayout._extents((px, py, pz), int(width), float(band), bool(half))
        return int((zhi - zlo + 1)[keep].sum())

    @classmethod
    def make(cls, grid: tuple[int, int, int], width: int, band: float = math.inf, half: bool = False) -> ColumnLayout:
        px, py, pz = (int(n) for n in grid)
        n_planes = px // 2 + 1 if half else px
        h, gx_s, gy_f, plane, mirror, keep, zlo, zhi = cls._extents((px, py, pz), width, band, half)
        gxg, gyg = np.meshgrid(gx_s, gy_f, indexing="ij")
        order = np.argsort(np.broadcast_to(plane[:, None], keep.shape)[keep], kind="stable")
        col_gx = gxg[keep][order].astype(np.int64)
        col_gy = gyg[keep][order].astype(np.int64)
        col_zlo = zlo[keep][order].astype(np.int64)
        col_zlen = (zhi - zlo + 1)[keep][order].astype(np.int64)
        col_plane = np.broadcast_to(plane[:, None], keep.shape)[keep][order]
        col_mirror = np.broadcast_to(mirror[:, None], keep.shape)[keep][order].astype(np.int8)
        col_start = np.concatenate([[0], np.cumsum(col_zlen)[:-1]]).astype(np.int64)
        plane_count = np.bincount(col_plane, minlength=n_planes).astype(np.int64)
        plane_first = np.concatenate([[0], np.cumsum(plane_count)[:-1]]).astype(np.int64)
        # the extended lookup table: x over [-(px//2) - h, px//2 + h] (half: the stored range), y likewise
        gx_e = gx_s if half else np.arange(-(px // 2) - h, px // 2 + h + 1)
        gy_e = np.arange(-(py // 2) - h, py // 2 + h + 1)
        ids = np.full((gx_s.size, gy_f.size), -1, np.int64)
        ids_flat = np.flatnonzero(keep.ravel())[order]
        ids.ravel()[ids_flat] = np.arange(ids_flat.size)
        fx = gx_e - gx_s[0] if half else np.mod(gx_e + px // 2, px)
        fy = np.mod(gy_e + py // 2, py)
        cid = ids[np.ix_(fx, fy)]
        unused = -(1 << 40)  # never read: no sample within the band has a tap there
        base = np.where(cid >= 0, col_start[np.maximum(cid, 0)] - col_zlo[np.maximum(cid, 0)], unused)
        return cls(
            (px, py, pz),
            int(width),
            float(band),
            bool(half),
            h,
            col_gx,
            col_gy,
            col_zlo,
            col_zlen,
            col_start,
            col_mirror,
            plane_first,
            plane_count,
            np.ascontiguousarray(base, np.int64),
            int(-gx_e[0]),
            int(-gy_e[0]),
            int(col_zlen.sum()),
        )

    @property
    def n_columns(self) -> int:
        return int(self.col_zlen.size)

    @property
    def n_planes(self) -> int:
        return int(self.plane_count.size)

    def column_table(self, values: np.ndarray) -> np.ndarray:
        """A per-column array (C,) spread onto the extended lookup table (Ex, Ey) (zeros where unused)."""
        px, py, _ = self.grid
        gy_f0 = -(py // 2)
        gx_s0 = -self.margin if self.half else -(px // 2)
        nx = (px // 2 + 2 * self.margin + 1) if self.half else px
        dense = np.zeros((nx, py), dtype=values.dtype)
        dense[self.col_gx - gx_s0, self.col_gy - gy_f0] = values
        ex, ey = self.base.shape
        gx_e = np.arange(ex) - self.hx
        gy_e = np.arange(ey) - self.hy
        fx = gx_e - gx_s0 if self.half else np.mod(gx_e + px // 2, px)
        fy = np.mod(gy_e + py // 2, py)
        return np.ascontiguousarray(dense[np.ix_(fx, fy)])

    def cells_per_cube(self) -> float:
        """Stored cells over the grid's P^3 points (the margins included; half layouts about 1/2)."""
        return self.n_cells / float(np.prod(self.grid))


def precompensation(n: int, p: int, width: int, beta: float) -> np.ndarray:
    """1 / phi_hat at the voxels of an axis of ``n`` voxels (centred on index n // 2) padded to ``p``."""
    idx = np.arange(n) - n // 2
    return (1.0 / es_transform(idx / p, width, beta)).astype(np.float64)


class Spectra:
    """M complex spectra in a :class:`ColumnLayout`, as int16 (with steps) or float32 cells.

    Use :func:`build_spectra` to make one; :meth:`gather` samples them at arbitrary index frequencies and
    :meth:`slice` on a view's central slice.
    """

    def __init__(
        self,
        layout: ColumnLayout,
        n_spectra: int,
        storage: str,
        beta: float,
        cells: np.ndarray,
        col_step: np.ndarray | None,
        m_scale: np.ndarray,
    ) -> None:
        if storage not in STORAGES:
            raise ValueError(f"`storage` must be one of {STORAGES}, got {storage!r}")
        self.layout = layout
        self.n_spectra = int(n_spectra)
        self.storage = storage
        self.width = layout.width
        self.beta = float(beta)
        self.cells = cells
        self.col_step = (
            np.asarray(col_step, dtype=np.float64) if col_step is not None else np.ones(layout.n_columns, np.float64)
        )
        self._step_table = layout.column_table(self.col_step.astype(np.float32))
        self.m_scale = np.ascontiguousarray(m_scale, dtype=np.float32)
        self._table = _sk.weight_table(layout.width, self.beta)
        self._gather, self._slice = _sk.slicers(
            layout.width, self.n_spectra, self.beta, storage == "int16", layout.half
        )

    @property
    def nbytes(self) -> int:
        return int(self.cells.nbytes + self._step_table.nbytes + self.layout.base.nbytes)

    @property
    def band_limit(self) -> float:
        """The largest |kappa| (cycles per voxel) an image may show; ``inf``: the whole Nyquist cube."""
        return self.layout.band

    def _r2(self) -> float:
        return self.layout.band**2 if math.isfinite(self.layout.band) else 1e30

    def gather(self, kappa: np.ndarray) -> np.ndarray:
        """(M, n) complex64: the spectra at index frequencies ``kappa`` (n, 3) within the Nyquist cube and band."""
        kappa = np.ascontiguousarray(kappa, dtype=np.float64).reshape(-1, 3)
        out = np.empty((self.n_spectra, kappa.shape[0]), np.complex64)
        px, py, pz = self.layout.grid
        with kernel_lock:
            self._gather(
                self.cells,
                self.layout.base,
                self._step_table,
                self.m_scale,
                self.layout.hx,
                self.layout.hy,
                px,
                py,
                pz,
                self._table,
                kappa,
                out,
            )
        return out

    def slice(
        self,
        fr: np.ndarray,
        fc: np.ndarray,
        kr: np.ndarray,
        kc: np.ndarray,
        row_phase: np.ndarray,
        col_phase: np.ndarray,
        shift: np.ndarray,
        factor: float,
        gamma: np.ndarray,
        out: np.ndarray,
        mixed: np.ndarray,
        tiles: tuple[int, int] | None = None,
        offset: np.ndarray | None = None,
    ) -> None:
        """A view's central slice into ``out`` (M, rows, cols) and its gamma-weighted sum into ``mixed``
        (see ``_spectra_kernels.make_slicers``); ``tiles``: only that range of its tiles; ``offset``: the
        samples read at kappa + offset (index frequency, at most half a grid cell; the phase is kappa's)."""
        px, py, pz = self.layout.grid
        t0, t1 = tiles if tiles is not None else (0, _sk.n_tiles(fr.shape[0], fc.shape[0]))
        self._slice(
            self.cells,
            self.layout.base,
            self._step_table,
            self.m_scale,
            self.layout.hx,
            self.layout.hy,
            px,
            py,
            pz,
            self._table,
            self._r2(),
            fr,
            fc,
            kr,
            kc,
            row_phase,
            col_phase,
            shift,
            float(factor),
            np.ascontiguousarray(gamma, np.complex128),
            np.zeros(3) if offset is None else np.ascontiguousarray(offset, np.float64).reshape(3),
            int(t0),
            int(t1),
            out,
            mixed,
        )


def spectra_from_grid(
    grid_values: np.ndarray, width: int, beta: float, storage: str = "int16", band: float = math.inf
) -> Spectra:
    """Spectra holding given grid values (Px, Py, Pz, M) complex: S_m at grid frequency g is
    ``grid_values[g mod P, m]``, stored as the builders store them (for tests of the storage and the kernels)."""
    px, py, pz, n_m = grid_values.shape
    layout = ColumnLayout.make((px, py, pz), width, band)
    dtype = np.int16 if storage == "int16" else np.float32
    cells = np.zeros(2 * layout.n_cells * n_m, dtype)
    scales = np.zeros((layout.n_columns, n_m))
    for m in range(n_m):
        for q in range(px):
            plane = np.ascontiguousarray(grid_values[q : q + 1, :, :, m], dtype=np.complex64)
            if storage == "int16":
                _sk.store_columns_i16(
                    plane,
                    0,
                    1,
                    layout.plane_first[q:],
                    layout.plane_count[q:],
                    layout.col_gy,
                    layout.col_zlo,
                    layout.col_zlen,
                    layout.col_start,
                    m,
                    n_m,
                    cells,
                    scales,
                )
            else:
                _sk.store_columns_f32(
                    plane,
                    0,
                    1,
                    layout.plane_first[q:],
                    layout.plane_count[q:],
                    layout.col_gy,
                    layout.col_zlo,
                    layout.col_zlen,
                    layout.col_start,
                    layout.col_mirror,
                    m,
                    n_m,
                    cells,
                )
    if storage == "int16":
        m_scale = np.maximum(scales.max(axis=0) * 32767.0, 1e-300)
        step = np.zeros(layout.n_columns)
        _sk.interleave_i16(cells, layout.col_start, layout.col_zlen, n_m, scales, m_scale, 0, layout.n_columns, step)
        return Spectra(layout, n_m, storage, beta, cells, step, m_scale)
    _sk.interleave_f32(cells, layout.col_start, layout.col_zlen, n_m, 0, layout.n_columns)
    return Spectra(layout, n_m, storage, beta, cells, None, np.ones(n_m, np.float32))


class HalfSpectrum(Spectra):
    """One real volume's spectrum in float32, gx >= 0 only (see the module docstring)."""

    def __init__(self, layout: ColumnLayout, beta: float, cells: np.ndarray) -> None:
        super().__init__(layout, 1, "float32", beta, cells, None, np.ones(1, np.float32))


# ------------------------------------------------------------------------------------------ building
@dataclass(frozen=True, eq=False)
class VolumeBox:
    """The part of a volume that is transformed: ``data[lo:lo + shape]`` with its pre-compensation."""

    data: np.ndarray
    lo: np.ndarray  # (3,) int64
    shape: tuple[int, int, int]
    grid: tuple[int, int, int]
    corr: tuple[np.ndarray, np.ndarray, np.ndarray]

    @classmethod
    def make(
        cls,
        data: np.ndarray,
        lo: tuple[int, int, int],
        shape: tuple[int, int, int],
        grid: tuple[int, int, int],
        width: int,
        beta: float,
    ) -> VolumeBox:
        cx, cy, cz = (precompensation(n, p, width, beta) for n, p in zip(shape, grid))
        return cls(
            data,
            np.asarray(lo, np.int64),
            (int(shape[0]), int(shape[1]), int(shape[2])),
            (int(grid[0]), int(grid[1]), int(grid[2])),
            (cx, cy, cz),
        )


#: most seconds FFTW may spend measuring plans for one array shape
PLAN_SECONDS = 0.4


class _Planner:
    """pyFFTW plans for the builders, made once per array shape with FFTW_MEASURE (1.5-1.75x faster than
    ESTIMATE for the head's 600 x 320 planes and 600-point lines; planning takes about 0.5 s per shape, once per
    machine: FFTW's wisdom is kept, see ``fvr_core.cache``). Planning overwrites the arrays: plan first.
    Planning is capped at :data:`PLAN_SECONDS` per shape, so progress and cancel keep their one-second rhythm
    on a loaded machine without wisdom (FFTW then keeps the best plan it measured in that time)."""

    def __init__(self, threads: int) -> None:
        self.threads = max(1, int(threads))
        self._plans: dict[tuple, pyfftw.FFTW] = {}

    def plan(self, kind: str, a: np.ndarray, b: np.ndarray, axes: tuple[int, ...]) -> pyfftw.FFTW:
        key = (kind, a.shape, a.dtype.str, b.shape, b.dtype.str, axes, a.strides, b.strides)
        plan = self._plans.get(key)
        if plan is None:
            plan = pyfftw.FFTW(
                a,
                b,
                axes=axes,
                threads=self.threads,
                flags=("FFTW_MEASURE", "FFTW_DESTROY_INPUT", "FFTW_UNALIGNED"),
                planning_timelimit=PLAN_SECONDS,
            )
            self._plans[key] = plan
        return plan


def _map_pages(
    arr: np.ndarray, cancel: Callable[[], bool], report: Callable[[float], None] | None = None, threads: int = 2
) -> None:
    """Map the pages of a fresh array before the builders write it (``_spectra_kernels.touch_pages``), in chunks
    of 16 MiB (progress and cancel between them), each split over ``threads`` (at most 8) threads of its own.

    The pages are mapped in parallel (4 GiB of this VM's fresh memory: 2.9-3.2 s from two threads, 3.3-5.4 s
    with numba's prange, 6.6-10.5 s from one thread) but not by numba's parallel layer, so the kernel lock is not
    taken: a render never waits for it.
    (A parallel kernel held the lock for up to 100 ms per chunk of fresh memory, and the frames rendered while
    a rebuild allocated its spectra waited that long.)
    """
    flat = arr.reshape(-1).view(np.uint8)
    chunk = 16 << 20
    page = 4096
    threads = max(1, min(8, int(threads)))
    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="fvr-map-pages") as pool:
        for a in range(0, flat.size, chunk):
            if cancel():
                raise Cancelled("cancelled")
            b = min(flat.size, a + chunk)
            pages = -(-(b - a) // page)
            cuts = [a + page * (pages * t // threads) for t in range(threads)] + [b]
            for f in [pool.submit(_sk.touch_pages, flat, lo, hi, page) for lo, hi in zip(cuts, cuts[1:]) if hi > lo]:
                f.result()
            if report is not None:
                report(min(1.0, b / flat.size))


def _part(report: Callable[[float, str], None], start: float, width: float, message: str) -> Callable[[float], None]:
    """A progress callback for one part of a build: its fraction f maps to ``start + width * f`` of the whole."""
    return lambda f: report(start + width * f, message)


def _slab_size(nz: int, px: int, itemsize: int) -> int:
    """y rows per slab of x lines: about 4 MB (the slab stays in cache while it is scattered), at least one."""
    return max(1, int((4 << 20) // max(1, nz * px * itemsize)))


def _blocks(box: VolumeBox, n_q: int) -> np.ndarray:
    """Room for one spectrum's x-transformed lines, by blocks of x frequencies (see gather_planes)."""
    nx, ny, nz = box.shape
    return fresh_zeros((-(-n_q // _sk.BLOCK), ny * nz, _sk.BLOCK), np.complex64)


def _stop_if(cancel: Callable[[], bool]) -> None:
    """Raise :class:`Cancelled` when ``cancel()`` is True."""
    if cancel():
        raise Cancelled("cancelled")


def _x_lines(
    box: VolumeBox,
    fill: Callable[[int, int, np.ndarray], None],
    blocks: np.ndarray,
    real: bool,
    planner: _Planner,
    report: Callable[[float], None],
    cancel: Callable[[], bool],
) -> None:
    """Fill and transform the x lines of a basis volume, slab by slab of y rows, into ``blocks``."""
    nx, ny, nz = box.shape
    px = box.grid[0]
    nq = px // 2 + 1 if real else px
    js = _slab_size(nz, px, 8)
    buf = pyfftw.empty_aligned((js, nz, px), np.float32 if real else np.complex64)
    out = pyfftw.empty_aligned((js, nz, nq), np.complex64) if real else buf
    for j0 in range(0, ny, js):
        if cancel():
            raise Cancelled("cancelled")
        j1 = min(ny, j0 + js)
        src = buf[: j1 - j0]
        dst = out[: j1 - j0]
        plan = planner.plan("rx" if real else "cx", src, dst, (2,))  # before the fill: planning overwrites
        report(j0 / ny)  # planning a new shape may take PLAN_SECONDS: say so before the slab's work
        _stop_if(cancel)  # between every step of a slab: none is longer than a fraction of a second, even loaded
        with kernel_lock:
            fill(j0, j1, src)
        _stop_if(cancel)
        plan(src, dst)
        with kernel_lock:
            _sk.scatter_blocks(dst.reshape(-1, nq), j0 * nz, blocks)
        report(j1 / ny)


def _planes(
    box: VolumeBox,
    layout: ColumnLayout,
    blocks: np.ndarray,
    store: Callable[[np.ndarray, int, int], None],
    planner: _Planner,
    report: Callable[[float], None],
    cancel: Callable[[], bool],
) -> None:
    """Gather, transform over (y, z) and store each x-frequency plane that feeds stored columns."""
    _, py, pz = box.grid
    nx, ny, nz = box.shape
    cy, cz = ny // 2, nz // 2
    nb = _sk.BLOCK
    buf = pyfftw.empty_aligned((nb, py, pz), np.complex64)
    n_q = layout.n_planes
    wanted = [qb for qb in range(-(-n_q // nb)) if layout.plane_count[qb * nb : (qb + 1) * nb].sum() > 0]
    for i, qb in enumerate(wanted):
        if cancel():
            raise Cancelled("cancelled")
        q0 = qb * nb
        n = min(nb, n_q - q0)
        sub = buf[:n]
        plan = planner.plan("yz", sub, sub, (1, 2))  # before the gather: planning overwrites the array
        report(i / len(wanted))  # planning a new shape may take PLAN_SECONDS: say so before the block's work
        _stop_if(cancel)  # between every step of a block (cancel within 1 s measured up to 1.6 s when loaded)
        with kernel_lock:
            _sk.gather_planes(blocks, qb, n, ny, nz, cy, cz, buf)
        _stop_if(cancel)
        plan(sub, sub)
        _stop_if(cancel)
        with kernel_lock:
            store(sub, q0, n)
        report((i + 1) / len(wanted))


def build_spectra(
    box: VolumeBox,
    luts: np.ndarray,
    grid_start: float,
    grid_step: float,
    floor: float,
    layout: ColumnLayout,
    storage: str = "int16",
    beta: float = 0.0,
    threads: int | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    cells: np.ndarray | None = None,
) -> Spectra:
    """The M spectra of the basis volumes x(v) lut[:, m](v) of ``box`` (``luts``: (n_grid, M) complex values
    on the value grid ``grid_start + grid_step * n``), stored in ``layout``.

    ``cells`` (optional): where to put them (a zeroed array of the right size and dtype, e.g. a memory map of
    the disk cache). Raises :class:`Cancelled` when ``cancel()`` becomes True.
    """
    if storage not in STORAGES:
        raise ValueError(f"`storage` must be one of {STORAGES}, got {storage!r}")
    report = progress or (lambda f, m: None)
    stop = cancel or (lambda: False)
    n_m = int(luts.shape[1])
    nx, ny, nz = box.shape
    px = box.grid[0]
    dtype = np.int16 if storage == "int16" else np.float32
    size = 2 * layout.n_cells * n_m
    if cells is None:
        cells = fresh_zeros((size,), dtype)
    elif cells.shape != (size,) or cells.dtype != dtype:
        raise ValueError(f"`cells` must be ({size},) {np.dtype(dtype).name}, got {cells.shape} {cells.dtype}")
    scales = np.zeros((layout.n_columns, n_m), np.float64)
    m_peak = np.zeros(n_m, np.float64)
    planner = _Planner(threads or os.cpu_count() or 1)
    lines = _blocks(box, px)
    units = n_m + 0.6  # mapping the memory costs about a third of a spectrum, interleaving as much
    _map_pages(cells, stop, lambda f: report(0.2 * f / units, "allocating memory"), planner.threads)
    _map_pages(lines, stop, lambda f: report((0.2 + 0.1 * f) / units, "allocating memory"), planner.threads)
    luts = np.ascontiguousarray(luts, dtype=np.complex64)
    inv_step = 1.0 / grid_step
    cx = nx // 2
    # integer data on an integer grid: a voxel's value is a node, so its basis value x(v) c_m(v) is a table
    # entry (no interpolation, no floor test)
    exact = box.data.dtype.kind in "iub" and grid_step == 1.0 and float(grid_start).is_integer()
    nodes = grid_start + grid_step * np.arange(luts.shape[0])
    weight = np.maximum(nodes - floor, 0.0).astype(np.float32)
    for m in range(n_m):
        lut = np.ascontiguousarray(luts[:, m] * weight if exact else luts[:, m], dtype=np.complex64)

        def fill(j0: int, j1: int, out: np.ndarray, lut: np.ndarray = lut) -> None:
            _sk.fill_lines(box.data, box.lo, j0, j1, lut, grid_start, inv_step, floor, *box.corr, cx, exact, out)

        def store(planes: np.ndarray, q0: int, n: int, m: int = m) -> None:
            if storage == "int16":
                _sk.store_columns_i16(
                    planes,
                    q0,
                    n,
                    layout.plane_first,
                    layout.plane_count,
                    layout.col_gy,
                    layout.col_zlo,
                    layout.col_zlen,
                    layout.col_start,
                    m,
                    n_m,
                    cells,
                    scales,
                )
            else:
                _sk.store_columns_f32(
                    planes,
                    q0,
                    n,
                    layout.plane_first,
                    layout.plane_count,
                    layout.col_gy,
                    layout.col_zlo,
                    layout.col_zlen,
                    layout.col_start,
                    layout.col_mirror,
                    m,
                    n_m,
                    cells,
                )

        lo_f = (m + 0.3) / units
        span = 1.0 / units
        _x_lines(box, fill, lines, False, planner, _part(report, lo_f, span * 0.35, "transforming"), stop)
        _planes(
            box, layout, lines, store, planner, _part(report, lo_f + span * 0.35, span * 0.65, "transforming"), stop
        )
        if storage == "int16":
            m_peak[m] = float(scales[:, m].max()) * 32767.0
    del lines
    # one step per column, each spectrum normalised by its own peak; the cells interleaved, in 128 parts that
    # each hold the kernel lock about 10 ms on the head (32 parts held it 40-44 ms: a render waited as long)
    chunk = max(1, layout.n_columns // 128)
    done = (n_m + 0.3) / units

    def report_interleave(c1: int) -> None:
        report(done + (1.0 - done) * c1 / layout.n_columns, "transforming")

    if storage == "int16":
        m_scale = np.where(m_peak > 0, m_peak, 1.0)
        col_step = np.zeros(layout.n_columns, np.float64)
        for c0 in range(0, layout.n_columns, chunk):
            if stop():
                raise Cancelled("cancelled")
            with kernel_lock:
                _sk.interleave_i16(
                    cells,
                    layout.col_start,
                    layout.col_zlen,
                    n_m,
                    scales,
                    m_scale,
                    c0,
                    min(layout.n_columns, c0 + chunk),
                    col_step,
                )
            report_interleave(min(layout.n_columns, c0 + chunk))
        return Spectra(layout, n_m, storage, beta, cells, col_step, m_scale.astype(np.float32))
    for c0 in range(0, layout.n_columns, chunk):
        if stop():
            raise Cancelled("cancelled")
        with kernel_lock:
            _sk.interleave_f32(cells, layout.col_start, layout.col_zlen, n_m, c0, min(layout.n_columns, c0 + chunk))
        report_interleave(min(layout.n_columns, c0 + chunk))
    return Spectra(layout, n_m, storage, beta, cells, None, np.ones(n_m, np.float32))


def _blocks_inside(layout: ColumnLayout, box: VolumeBox, n_q: int, cells: np.ndarray) -> np.ndarray | None:
    """The x-transformed lines placed at the end of ``cells`` (float32), when the plane pass never overwrites
    lines it has still to read: the columns of a block of planes are stored in plane order, so block qb's
    writes must end before block qb + 1's lines begin. None when they would not."""
    nb = _sk.BLOCK
    n_blocks = -(-n_q // nb)
    per_block = box.shape[1] * box.shape[2] * nb  # complex values per block
    total = cells.size // 2  # complex values the cells hold
    offset = total - n_blocks * per_block
    if offset < 0:
        return None
    ends = layout.col_start + layout.col_zlen  # complex values end of each column (one spectrum per cell)
    for qb in range(n_blocks - 1):
        last = min(n_q, (qb + 1) * nb) - 1
        cols = layout.plane_first[last] + layout.plane_count[last]
        written = int(ends[cols - 1]) if cols > 0 else 0
        if written > offset + (qb + 1) * per_block:
            return None
    flat = cells.view(np.complex64)
    return flat[offset:].reshape(n_blocks, box.shape[1] * box.shape[2], nb)


def build_half_spectrum(
    box: VolumeBox,
    transfer_args: tuple[int, float, float, float],
    floor: float,
    layout: ColumnLayout,
    beta: float,
    threads: int | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    cells: np.ndarray | None = None,
) -> HalfSpectrum:
    """The spectrum of the exactly classified volume x(v) w(v) of ``box`` (``transfer_args``: the compiled
    transfer function's mode, lo, hi, soft), in a half ``layout``.

    ``cells``: memory to reuse (a previous half spectrum's, of this layout). The x-transformed lines are kept
    inside the cells while they are built where that is safe (``_blocks_inside``): the exact spectrum then
    costs no memory beyond its own.
    """
    if not layout.half:
        raise ValueError("a half spectrum needs a half layout (ColumnLayout.make(..., half=True))")
    report = progress or (lambda f, m: None)
    stop = cancel or (lambda: False)
    nx, ny, nz = box.shape
    px = box.grid[0]
    if cells is None or cells.shape != (2 * layout.n_cells,) or cells.dtype != np.float32:
        cells = fresh_zeros((2 * layout.n_cells,), np.float32)
    planner = _Planner(threads or os.cpu_count() or 1)
    lines = _blocks_inside(layout, box, px // 2 + 1, cells)
    if lines is None:
        lines = _blocks(box, px // 2 + 1)
    mode, lo, hi, soft = transfer_args
    cx = nx // 2

    def fill(j0: int, j1: int, out: np.ndarray) -> None:
        _sk.fill_lines_exact(box.data, box.lo, j0, j1, mode, lo, hi, soft, floor, *box.corr, cx, out)

    def store(planes: np.ndarray, q0: int, n: int) -> None:
        _sk.store_columns_f32(
            planes,
            q0,
            n,
            layout.plane_first,
            layout.plane_count,
            layout.col_gy,
            layout.col_zlo,
            layout.col_zlen,
            layout.col_start,
            layout.col_mirror,
            0,
            1,
            cells,
        )

    _x_lines(box, fill, lines, True, planner, lambda f: report(0.35 * f, "exact image: transforming"), stop)
    _planes(box, layout, lines, store, planner, lambda f: report(0.35 + 0.65 * f, "exact image: transforming"), stop)
    return HalfSpectrum(layout, beta, cells)
