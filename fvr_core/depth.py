"""Depth cueing: line integrals weighted by a linear ramp along the view, integral (a + b z) g dz (no Qt).

z is the distance in mm along the viewing direction d (into the screen) from the image plane, which passes
through the image centre (the volume centre by default). By the Fourier slice theorem the image of z g is, in
the image's spectrum, (i / 2 pi) times the derivative of the 3-D spectrum G along d, sampled on the central
slice (docs/method.md, "Depth cueing"). Two routes (``method``):

* ``'gather'`` (default): one pass over each sample's kernel taps sums them twice, with the ES kernel's weights
  (the slice) and with the derivative of the tensor-product kernel along u = A^T d (the view direction in index
  frequency), ``_depth_kernels``: the slice and dS/dt together. Measured on bonsai at 256^2 (2 loaded cores,
  interleaved with plain new views): 1.8x the plain new view from the basis spectra, 1.5x refined; quiet
  (``bench_engine.py``, bonsai and the head CT): 1.26-1.59x from the basis, 2.6-3.6x refined (the plain refined
  view slices half the plane, the depth-cued one all of it).
* ``'difference'``: a central difference of two slices of the same spectra read at kappa +- h u through the
  renderer's own slicer, S_z = (i / 2 pi) (S_+ - S_-) / (2 h), the plain term their mean (S_+ + S_-) / 2:
  2.3x and 2.5x the plain new view in the same measurement.

Both meet the closed form of Gaussian blobs (``tests/fvr_core/test_depth.py``): the depth-cued image within
0.8-2.4e-4; the z term alone within 5-9e-4 by the difference at h = 1/50 of a grid cell (1/1000: 1.6-2.4e-3,
rounding; 1/10: 1.5-4e-3, the O((2 pi h z)^2) term) and 0.7-3.9e-3 by the kernel's derivative (the slope of the
interpolated weight table; the kernel's step of exp(-beta) at its support's edge is not differentiated).

The ramp is set by a ``strength`` s in [0, 1] relative to the object's depth: the weight is 1 at the nearest
point of what the transfer functions keep and 1 - s at its farthest, so near parts are bright, far parts dim,
and no weight is negative (s outside [0, 1] is refused). Views from the front and from the back then differ.
What is kept is found on blocks of :data:`DEPTH_BLOCK` voxels per axis (each block's value range, made once per
renderer): the depth of the blocks holding a kept value, at most a block more than the kept voxels' own. On a CT
the box of all voxels above the floor holds the air of the scanner's field of view: on the Visible Human head the
ramp spanned 438 mm of an anterior view where the bone above 300 HU spans 186 mm, so the bone saw less than half
the strength asked for (``benchmarks/bench_depth_shape.py``'s note).

Settled frames (the renderer's refined transfer function) slice the exact spectrum and are exact to the slice
interpolation; others slice the M basis spectra with the frame's coefficients (the basis alone: the exact
edges' spatial splat has no depth weight, so a dragged depth-cued frame carries the basis's truncation error).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ._recent import remember
from .renderer import FourierRenderer, Frame, ImageGeometry, _kernel_lock
from .transfer import TransferFunction

__all__ = [
    "DEPTH_BLOCK",
    "DEPTH_RESIDUAL",
    "METHODS",
    "STEP_CELLS",
    "check_strength",
    "depth_cued_frame",
    "depth_range",
    "ramp",
]

#: voxels per axis of the blocks on which :func:`depth_range` finds what a transfer function keeps (the head CT:
#: 64 x 64 x 30 blocks, their value ranges made once in 0.41 s; the kept blocks' corners once per transfer
#: functions, then a new view's depth range is one small product)
DEPTH_BLOCK = 8

#: how the derivative along the view is taken (see the module docstring)
METHODS = ("gather", "difference")

#: measured relative residual of a settled (refined) depth-cued frame against the projection of the ramp-weighted
#: voxels (fvr_core.reference.bandlimited_projection): 0.6-0.9e-3 on views along a volume axis, 0.1e-3 oblique, on
#: the head phantom and a CT (docs/method.md, "The error estimate"); the derivative's kernel (the slope of its
#: interpolated weight table) adds to the plain slice's :data:`~fvr_core.renderer.SLICE_RESIDUAL`
DEPTH_RESIDUAL = 1.0e-3

#: the difference step h in grid cells along the padded grid's most-sampled axis: measured best at 1/50 to 1/30
#: of a cell (the z term alone 5-8e-4 off the closed form; 1/1000: 1.6-2.4e-3, rounding; 1/10: 1.5-4e-3, the
#: (2 pi h z)^2 term), and inside the stored columns (at most half a cell: ``_spectra_kernels.make_slicers``)
STEP_CELLS = 0.02


def check_strength(strength: object) -> float:
    """A depth-cue strength as a float in [0, 1], or a ValueError naming the fix."""
    if isinstance(strength, bool) or not isinstance(strength, (int, float, np.integer, np.floating)):
        raise TypeError(f"the depth-cue strength must be a number from 0 to 1, got {strength!r}")
    s = float(strength)
    if not (math.isfinite(s) and 0.0 <= s <= 1.0):
        raise ValueError(f"the depth-cue strength must be from 0 (none) to 1 (the far side black), got {strength!r}")
    return s


def depth_range(
    renderer: FourierRenderer, geometry: ImageGeometry, transfers: Sequence[TransferFunction] = ()
) -> tuple[float, float]:
    """(z_near, z_far) in mm along the view from the image plane of what ``transfers`` keep (a weight above 0 and
    a value above the floor): the voxel centres of the :data:`DEPTH_BLOCK`-blocks holding such a value. Without
    transfer functions, or when they keep nothing: the box of voxels above the floor (its corners' centres)."""
    corners = None
    if transfers:
        # the kept blocks' corners depend on the transfer functions only: remembered (0.2 ms on bonsai, a frame
        # of four colour classes asks once per class), so a new view costs one small product
        key = tuple(transfers)
        memo = getattr(renderer, "_depth_corners", {})
        if key not in memo:
            blocks = _kept_blocks(renderer, transfers)
            memo = remember(memo, key, None if blocks is None else _corners(renderer, *blocks))
            renderer._depth_corners = memo  # type: ignore[attr-defined]
        corners = memo[key]
    if corners is None:
        lo = np.asarray(renderer.box_lo, dtype=float)[None, :]
        corners = _corners(renderer, lo, lo + np.asarray(renderer.box_shape, dtype=float) - 1.0)
    z = (corners - geometry.centre) @ geometry.view_direction
    return float(z.min()), float(z.max())


def _corners(renderer: FourierRenderer, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The world points (8 n, 3) of the corners of index boxes ``lo``..``hi`` ((n, 3) voxel centres, inclusive):
    along any view their depths span the boxes' own."""
    pick = np.array([[b >> a & 1 for a in range(3)] for b in range(8)], bool)  # (8, 3): hi where True
    ijk = np.where(pick[None, :, :], hi[:, None, :], lo[:, None, :]).reshape(-1, 3)
    return renderer.volume.world_from_index(ijk)


def _kept_interval(tf: TransferFunction) -> tuple[float, float]:
    """The values where ``tf``'s weight can be above 0 (a soft edge reaches half its width past the edge)."""
    half = 0.5 * float(tf.soft)
    if tf.mode == "above":
        return float(tf.lo) - half, math.inf
    if tf.mode == "below":
        return -math.inf, float(tf.lo) + half
    hi = float(tf.hi) if tf.hi is not None else math.inf
    return float(tf.lo) - half, hi + half


def _block_ranges(renderer: FourierRenderer) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(min, max, starts) of the DEPTH_BLOCK-blocks of the renderer's volume: (bx, by, bz) value arrays and, per
    axis, the blocks' first voxel indices; made once, kept on the renderer."""
    held = getattr(renderer, "_depth_blocks", None)
    if held is not None and held[0] is renderer.volume.data:
        return held[1]
    data = renderer.volume.data
    starts = [np.arange(0, n, DEPTH_BLOCK) for n in data.shape]
    vmin, vmax = data, data
    for axis, idx in enumerate(starts):  # one reduction per axis: the first reads the volume once
        vmin = np.fmin.reduceat(vmin, idx, axis=axis)  # fmin, fmax: a NaN voxel hides no other
        vmax = np.fmax.reduceat(vmax, idx, axis=axis)
    found = (vmin.astype(np.float64), vmax.astype(np.float64), starts)
    renderer._depth_blocks = (data, found)  # type: ignore[attr-defined]
    return found


def _kept_blocks(
    renderer: FourierRenderer, transfers: Sequence[TransferFunction]
) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) (n, 3) inclusive voxel-index corners of the blocks that may hold a value ``transfers`` keep;
    None when none does."""
    vmin, vmax, starts = _block_ranges(renderer)
    kept = np.zeros(vmin.shape, bool)
    floor = float(renderer.floor)
    for tf in transfers:
        a, b = _kept_interval(tf)
        kept |= (vmax > floor) & (vmax >= a) & (vmin <= b)
    where = np.nonzero(kept)
    if where[0].size == 0:
        return None
    lo = np.stack([starts[axis][where[axis]] for axis in range(3)], axis=1).astype(float)
    shape = np.asarray(renderer.volume.data.shape, float)
    hi = np.minimum(lo + DEPTH_BLOCK, shape) - 1.0
    return lo, hi


def ramp(strength: float, z_near: float, z_far: float) -> tuple[float, float]:
    """(a, b) of the weight a + b z that is 1 at ``z_near`` and 1 - ``strength`` at ``z_far`` (mm)."""
    s = check_strength(strength)
    depth = max(z_far - z_near, 1e-9)
    return 1.0 + s * z_near / depth, -s / depth


def _scratch(renderer: FourierRenderer, m: int, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    key = (m, *shape)
    held = getattr(renderer, "_depth_scratch", None)
    if held is None or held[0] != key:
        bufs = tuple(np.empty((m, *shape), np.complex64) for _ in range(2)) + tuple(
            np.empty(shape, np.complex64) for _ in range(2)
        )
        held = (key, bufs)
        renderer._depth_scratch = held  # type: ignore[attr-defined]
    return held[1]


def _gather(
    renderer: FourierRenderer,
    spectra,
    geo: ImageGeometry,
    gamma: np.ndarray,
    u: np.ndarray,
    out: np.ndarray,
    mixed: np.ndarray,
    mixed_d: np.ndarray,
) -> None:
    """The slice into ``out``/``mixed`` and the gamma-weighted derivative along u into ``mixed_d``."""
    import numba

    from ._depth_kernels import depth_slicer

    fr, fc, kr, kc, row_phase, col_phase, shift, scale = renderer._slice_args(geo)
    kernel = depth_slicer(spectra.width, spectra.n_spectra, spectra.storage == "int16", spectra.layout.half)
    px, py, pz = spectra.layout.grid
    with _kernel_lock:
        old = numba.set_parallel_chunksize(2)  # as the renderer's slice: a busy core slows it, not stalls it
        try:
            kernel(
                spectra.cells,
                spectra.layout.base,
                spectra._step_table,
                spectra.m_scale,
                spectra.layout.hx,
                spectra.layout.hy,
                px,
                py,
                pz,
                spectra._table,
                spectra._r2(),
                fr,
                fc,
                kr,
                kc,
                row_phase,
                col_phase,
                shift,
                float(scale),
                np.ascontiguousarray(gamma, np.complex128),
                np.ascontiguousarray(u, np.float64),
                out,
                mixed,
                mixed_d,
            )
        finally:
            numba.set_parallel_chunksize(old)


def depth_cued_frame(
    renderer: FourierRenderer,
    rotation: np.ndarray,
    transfer: TransferFunction,
    strength: float,
    quality: str = "final",
    image_size: int | None = None,
    pixel_size: float | None = None,
    centre: np.ndarray | None = None,
    weights: tuple[float, float] | None = None,
    method: str = "gather",
    geometry: ImageGeometry | None = None,
) -> Frame:
    """The frame of integral (a + b z) g dz: ``weights`` (a, b) as given (b per mm), else the ramp of
    ``strength`` over the depth of what ``transfer`` keeps (:func:`ramp`, :func:`depth_range`).
    ``frame.timings`` holds ``depth_ramp`` (a, b).
    ``geometry``: render on this image geometry (any shape, e.g. an export's region) instead of the one the
    other arguments give.
    ``method``: ``'gather'`` (the slice and its derivative in one pass, ``_depth_kernels``) or
    ``'difference'`` (two slices at kappa +- h u through the renderer's slicer)."""
    t0 = time.perf_counter()
    s = check_strength(strength)
    geo = renderer.geometry(rotation, quality, image_size, pixel_size, centre) if geometry is None else geometry
    work = renderer.working_geometry(geo)
    if weights is None:
        a, b = ramp(s, *depth_range(renderer, geo, (transfer,)))
    else:
        a, b = float(weights[0]), float(weights[1])
    refined = renderer.refined_transfer is not None and transfer == renderer.refined_transfer
    gamma = np.ones(1, np.complex128) if refined else renderer.coefficients(transfer)
    if method not in METHODS:
        raise ValueError(f"`method` must be one of {METHODS}, got {method!r}")
    with renderer._lock:
        spectra = renderer._exact if refined else renderer.spectra
        assert spectra is not None
        u = renderer.volume.index_to_world.T @ work.view_direction  # index frequency per cycle / mm along d
        out_p, out_m, mix_p, mix_m = _scratch(renderer, len(gamma), work.shape)
        one, plan = renderer._ifft_plan(work.shape, 1)
        t1 = time.perf_counter()
        if method == "gather":  # the slice and its derivative along d in one pass over the taps
            _gather(renderer, spectra, work, gamma, u, out_p, mix_p, mix_m)
            # a S_0 + b S_z with S_z = i / (2 pi) dS/dt
            np.multiply(mix_p, np.complex64(a), out=one[0])
            one[0] += mix_m * np.complex64(1j * b / (2.0 * np.pi))
            h = 0.0
        else:
            h = STEP_CELLS / float(np.max(np.abs(u) * np.asarray(renderer.padded_shape, float)))  # cycles / mm
            renderer._slice(spectra, work, gamma, out_p, mix_p, offset=h * u)
            renderer._slice(spectra, work, gamma, out_m, mix_m, offset=-h * u)
            # the samples keep kappa's phase: the phase of kappa +- h u differs by exp(-+ 2 pi i h u . shift)
            shift = renderer._slice_args(work)[6]
            turn = complex(np.exp(-2j * np.pi * h * float(u @ shift)))
            plus = mix_p * np.complex64(turn)
            minus = mix_m * np.complex64(turn.conjugate())
            # a S_0 + b S_z with S_0 = (S+ + S-) / 2 and S_z = i / (2 pi) (S+ - S-) / (2 h)
            cp = np.complex64(a / 2.0 + 1j * b / (4.0 * np.pi * h))
            cm = np.complex64(a / 2.0 - 1j * b / (4.0 * np.pi * h))
            np.multiply(plus, cp, out=one[0])
            one[0] += minus * cm
        t2 = time.perf_counter()
        with _kernel_lock:  # numba's workqueue layer and FFTW's threads are not entered concurrently
            plan()
        image = np.ascontiguousarray(one[0].real, dtype=np.float32)
    t3 = time.perf_counter()
    if work.shape != geo.shape:
        r0, c0 = (work.shape[0] - geo.shape[0]) // 2, (work.shape[1] - geo.shape[1]) // 2
        image = np.ascontiguousarray(image[r0 : r0 + geo.shape[0], c0 : c0 + geo.shape[1]])
    if not math.isfinite(float(image.sum())):
        raise FloatingPointError("the depth-cued image has non-finite pixels; this is a bug (please report it)")
    timings = {
        "slice_ms": 1e3 * (t2 - t1),
        "fft_ms": 1e3 * (t3 - t2),
        "total_ms": 1e3 * (time.perf_counter() - t0),
        "depth_ramp": [a, b],
        "depth_step_per_mm": h,
    }
    return Frame(image, geo, transfer, quality, gamma, timings, None, True, False)
