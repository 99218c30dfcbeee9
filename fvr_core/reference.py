"""Reference projections: the exact classified line integrals that FVR approximates.

Slow and simple on purpose: used by tests and the fidelity benchmark to measure the engine's error.

* :func:`exact_projection`: spatial-domain line integrals (voxel columns, or trilinear resampling along rays).
* :func:`depth_weighted_projections`: the same, each line integral weighted by functions of the depth along the
  view (the depth cue's linear ramp, or any other weight, several from one pass over the rays).
* :func:`gaussian_blobs_projection`: closed-form line integrals of a sum of Gaussians.
* :func:`footprint_projection`: the same voxel model averaged over each pixel's footprint (every frequency
  of the voxels, folded back by the pixels as a detector folds them): the reference of the error readout.
* :func:`bandlimited_projection`: the projection of the band-limited voxel model (the renderer's: the voxels'
  discrete-time Fourier transform inside the Nyquist cube), band-limited to the image's own pixel grid, by
  exact sums (or FINUFFT) at the DFT bins of the image. What "band-limited to the pixel grid" means on an even
  axis, whose DFT has one bin for the two Nyquist frequencies -n/2 and +n/2: both are kept with weight 1/2
  (the ideal low-pass filter's value at its jump), so a real volume's image is real and unique. The renderer
  meets it to the slice interpolation's error (about 1e-4); its refined images to well under 1e-3
  (``tests/fvr_core/test_exactness.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy import ndimage

from .renderer import ImageGeometry
from .transfer import TransferFunction
from .volume import Volume

__all__ = [
    "aligned_geometry",
    "bandlimited_projection",
    "classified",
    "depth_weighted_projections",
    "exact_projection",
    "footprint_projection",
    "gaussian_blobs",
    "gaussian_blobs_projection",
    "relative_error",
    "ringing",
    "voxel_transform",
]


def classified(volume: Volume, transfer: TransferFunction, floor: float) -> np.ndarray:
    """(value - floor) * w(value), zero below the floor, as float64."""
    v = volume.data.astype(np.float64)
    return np.maximum(v - floor, 0.0) * transfer.weight(v)


def _axis_of(volume: Volume, direction: np.ndarray) -> int | None:
    cos = np.abs(volume.direction.T @ direction)
    a = int(np.argmax(cos))
    return a if cos[a] > 1 - 1e-9 else None


def aligned_geometry(volume: Volume, rotation: np.ndarray) -> ImageGeometry:
    """Image geometry whose pixel centres fall on voxel columns for a view along an index axis.

    The pixel size is the in-plane voxel spacing (which must be equal on both in-plane axes) and the image
    is large enough that nothing wraps.
    """
    axis = _axis_of(volume, rotation[:, 2])
    if axis is None:
        raise ValueError("aligned_geometry needs a view along one of the volume's index axes")
    others = [a for a in range(3) if a != axis]
    sp = [volume.spacing[a] for a in others]
    if abs(sp[0] - sp[1]) > 1e-6 * sp[0]:
        raise ValueError(f"in-plane spacings differ ({sp[0]} vs {sp[1]} mm): pixels cannot sit on voxel centres")
    n = np.asarray(volume.shape)
    size = int(max(n[others])) + 2
    centre_idx = (n - 1) / 2.0
    for a in others:
        if (size - n[a]) % 2:
            centre_idx[a] += 0.5
    return ImageGeometry(np.asarray(rotation, float), volume.world_from_index(centre_idx), float(sp[0]), (size, size))


def exact_projection(volume: Volume, geometry: ImageGeometry, values: np.ndarray, supersample: int = 1) -> np.ndarray:
    """Line integrals (value x mm) of ``values`` (a classified volume) on ``geometry``'s pixel grid.

    Views along an index axis sum voxel columns exactly (bilinear in-plane lookup); other views resample the
    volume along the rays with trilinear interpolation (step = smallest spacing / 2). ``supersample`` s > 1:
    each pixel is the mean of s x s rays spread evenly over its square footprint (the projection averaged over
    the pixel, as a detector records it, to the s x s rule's accuracy).
    """
    s = int(supersample)
    if s < 1:
        raise ValueError(f"`supersample` must be 1 or more rays per pixel side, got {supersample}")
    if s > 1:
        rows, cols = geometry.shape
        fine = ImageGeometry(geometry.rotation, geometry.centre, geometry.pixel_size / s, (rows * s, cols * s))
        sub = exact_projection(volume, fine, values)
        return sub.reshape(rows, s, cols, s).mean(axis=(1, 3))
    rows, cols = geometry.shape
    pix = geometry.pixel_centres()
    d = geometry.view_direction
    axis = _axis_of(volume, d)
    if axis is not None:
        step = volume.spacing[axis]
        sums = values.sum(axis=axis) * step
        idx = volume.index_from_world(pix.reshape(-1, 3))
        others = [a for a in range(3) if a != axis]
        out = ndimage.map_coordinates(sums, idx[:, others].T, order=1, mode="constant", cval=0.0)
        return out.reshape(rows, cols)
    step = min(volume.spacing) / 2.0
    half = volume.diagonal / 2.0
    ts = np.arange(-half, half + step, step)
    out = np.zeros(rows * cols)
    flat = pix.reshape(-1, 3)
    for t in ts:
        idx = volume.index_from_world(flat + t * d)
        out += ndimage.map_coordinates(values, idx.T, order=1, mode="constant", cval=0.0)
    return (out * step).reshape(rows, cols)


def depth_weighted_projections(
    volume: Volume,
    geometry: ImageGeometry,
    values: np.ndarray,
    weights: Sequence[Callable[[np.ndarray], np.ndarray]],
) -> np.ndarray:
    """(k, rows, cols): the line integrals (value x mm) of w_k(z) ``values`` for each of the k ``weights``, z the
    depth in mm along the view from the image plane (through ``geometry.centre``, as ``fvr_core.depth`` measures
    it); each w_k maps an array of depths to an array of weights of the same shape.

    The rays and their sampling are :func:`exact_projection`'s: a view along an index axis sums the voxel columns,
    each voxel weighted at its own centre's depth (exact for any weight); another view weights each trilinear
    sample along the ray at that sample's depth (the weighted integral of the trilinear model to the step's
    rule). All weights share one pass over the rays."""
    funcs = list(weights)
    if not funcs:
        raise ValueError("`weights` must hold at least one function of the depth (mm) along the view")
    rows, cols = geometry.shape
    pix = geometry.pixel_centres().reshape(-1, 3)
    d = geometry.view_direction
    off = (pix - geometry.centre) @ d  # each pixel centre's depth (0 on the image plane)
    g = np.asarray(values, dtype=np.float64)
    axis = _axis_of(volume, d)
    out = np.zeros((len(funcs), rows * cols))
    if axis is not None:
        step = volume.spacing[axis]
        others = [a for a in range(3) if a != axis]
        centre_idx = volume.index_from_world(geometry.centre)
        ijk = np.repeat(centre_idx[None, :], volume.shape[axis], axis=0)
        ijk[:, axis] = np.arange(volume.shape[axis])
        z = (volume.world_from_index(ijk) - geometry.centre) @ d  # the depth of each slab of voxels
        idx = volume.index_from_world(pix)[:, others].T
        for k, w in enumerate(funcs):
            wz = np.asarray(w(z), dtype=np.float64)
            sums = np.tensordot(np.moveaxis(g, axis, -1), wz, axes=([2], [0])) * step
            out[k] = ndimage.map_coordinates(sums, idx, order=1, mode="constant", cval=0.0)
        return out.reshape(len(funcs), rows, cols)
    step = min(volume.spacing) / 2.0
    half = volume.diagonal / 2.0
    for t in np.arange(-half, half + step, step):
        idx = volume.index_from_world(pix + t * d)
        sample = ndimage.map_coordinates(g, idx.T, order=1, mode="constant", cval=0.0)
        for k, w in enumerate(funcs):
            out[k] += np.asarray(w(off + t), dtype=np.float64) * sample
    return (out * step).reshape(len(funcs), rows, cols)


def relative_error(image: np.ndarray, reference: np.ndarray) -> float:
    """Relative L2 error ||image - reference|| / ||reference||."""
    den = float(np.linalg.norm(reference))
    return float(np.linalg.norm(image - reference)) / den if den > 0 else float(np.linalg.norm(image))


def ringing(image: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(energy, peak) of ``image`` where ``reference`` (a footprint average, best the trilinear one of
    :func:`exact_projection` with ``supersample``: >= 0 and compact) is empty, at pixels where it is below 1e-3 of
    its peak and at least 2 pixels from any pixel where it is not: the norm of the image there over its whole norm,
    and its largest value there over the reference's peak (0 where nothing there is above 0). Ringing that the
    footprint-averaged projection would not have (issue 14; ``fvr_core.antialias``)."""
    img = np.asarray(image, dtype=np.float64)
    ref = np.abs(np.asarray(reference, dtype=np.float64))
    peak = float(ref.max())
    near = ndimage.binary_dilation(ref >= 1e-3 * peak, np.ones((3, 3), bool), iterations=2)
    far = img[~near]
    norm = float(np.linalg.norm(img))
    if far.size == 0 or norm == 0.0 or peak == 0.0:
        return 0.0, 0.0
    return float(np.linalg.norm(far)) / norm, max(float(far.max()), 0.0) / peak


def gaussian_blobs(
    shape: tuple[int, int, int], blobs: list[tuple[float, tuple[float, float, float], float]]
) -> np.ndarray:
    """Samples on a grid of ``shape`` of a sum of Gaussians ``(amplitude, centre_index (i, j, k), sigma_voxels)``,
    each isotropic in index space (so anisotropic in the world where the spacing is)."""
    ijk = np.stack(np.meshgrid(*(np.arange(n, dtype=float) for n in shape), indexing="ij"), axis=-1)
    out = np.zeros(tuple(shape))
    for amplitude, centre, sigma in blobs:
        out += amplitude * np.exp(-np.sum((ijk - np.asarray(centre)) ** 2, axis=-1) / (2.0 * sigma**2))
    return out


def gaussian_blobs_projection(
    volume: Volume,
    blobs: list[tuple[float, tuple[float, float, float], float]],
    geometry: ImageGeometry,
    gradient_along: np.ndarray | None = None,
    depth_weight: tuple[float, float] | None = None,
) -> np.ndarray:
    """The exact line integrals (value x mm) of :func:`gaussian_blobs` on ``geometry``'s pixel centres, in closed
    form: a Gaussian of world covariance S along direction d through p integrates to
    a sqrt(2 pi / q) exp(-(r.S^-1.r - (d.S^-1.r)^2 / q) / 2), with r = p - mean and q = d.S^-1.d.

    Independent of the sampling, the Fourier slice and the reference's interpolation: an oracle for smooth
    volumes (blobs of sigma >= 1.5 voxels lose under 1e-6 of their energy to the grid's Nyquist limit).

    ``gradient_along`` (a world direction L perpendicular to the view): the line integrals of L . grad g
    instead, the derivative of that closed form along L: -P (L.S^-1.r - (d.S^-1.r)(L.S^-1.d) / q).

    ``depth_weight`` (a, b): the line integrals of (a + b z) g instead, z in mm along the view from the image
    plane (through ``geometry.centre``). Along a ray a Gaussian is a Gaussian in z centred on
    z* = -(d.S^-1.r) / q, so the integral is P (a + b z*).
    """
    if gradient_along is not None and depth_weight is not None:
        raise ValueError("give `gradient_along` or `depth_weight`, not both")
    a = volume.index_to_world  # index step -> world mm
    d = geometry.view_direction
    p = geometry.pixel_centres().reshape(-1, 3)
    out = np.zeros(p.shape[0])
    for amplitude, centre, sigma in blobs:
        mean = volume.world_from_index(np.asarray(centre, dtype=float))
        s_inv = np.linalg.inv(sigma**2 * a @ a.T)
        r = p - mean
        q = float(d @ s_inv @ d)
        sr = r @ s_inv
        proj = amplitude * np.sqrt(2.0 * np.pi / q) * np.exp(-0.5 * (np.einsum("ij,ij->i", sr, r) - (sr @ d) ** 2 / q))
        if depth_weight is not None:
            out += proj * (float(depth_weight[0]) - float(depth_weight[1]) * (sr @ d) / q)
        elif gradient_along is None:
            out += proj
        else:
            direction = np.asarray(gradient_along, dtype=float)
            out -= proj * (sr @ direction - (sr @ d) * float(direction @ s_inv @ d) / q)
    return out.reshape(geometry.shape)


def _axis_bins(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(bins, weights) of one image axis of ``n`` pixels: the frequency bins k of its DFT in the centred range,
    and their weights. An even axis holds the Nyquist bin -n/2 = +n/2 (one DFT bin for two frequencies): both
    are kept, with weight 1/2 each (module docstring); an odd axis has no Nyquist bin."""
    if n % 2:
        k = np.arange(-(n // 2), n // 2 + 1)
        return k.astype(float), np.ones(n)
    k = np.arange(-(n // 2), n // 2 + 1)
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    return k.astype(float), w


def bandlimited_projection(
    volume: Volume,
    geometry: ImageGeometry,
    values: np.ndarray,
    period: tuple[int, int] | None = None,
    method: str = "auto",
) -> np.ndarray:
    """The line integrals (value x mm) of ``values`` (a classified volume) band-limited to ``geometry``'s pixel
    grid, by exact Fourier sums over the voxels: the oracle for the renderer's slices and FFT.

    The volume is the band-limited interpolant of its voxels (the model of the renderer's spectra): its
    3-D transform is ``voxel_volume * sum_v g_v exp(-2 pi i kappa . v)`` inside the Nyquist cube
    |kappa_i| <= 1/2 (cycles per voxel) and zero outside. By the Fourier slice theorem its projection's 2-D
    transform is that on the plane perpendicular to the view; band-limited to the pixel grid, the image is the
    Fourier series over the DFT bins of an image of ``period`` pixels (default ``geometry.shape``; its field of
    view is the period) evaluated at ``geometry``'s pixel centres:

        P(x) = 1 / (L_r L_c) sum_(k_r, k_c) h(k_r) h(k_c) G(k_r / L_r down + k_c / L_c right) exp(2 pi i xi . x)

    with L = period x pixel size. At the Nyquist frequency of an even axis (k = -n/2, which the DFT cannot tell
    from +n/2) both frequencies are kept with weight h = 1/2: the ideal low-pass filter that is 1 below the
    pixel grid's Nyquist frequency, 0 above and 1/2 on it (the midpoint of its jump, where Poisson summation
    puts it), so the image of a real volume is real and does not depend on which of the two the DFT stores.
    An odd axis has no Nyquist bin (h = 1 for |k| <= (n - 1) / 2).

    ``period``: the pixels of the periodic field (rows, cols), with the same parity as ``geometry.shape`` and
    the same centre: the image is then the centred crop of a ``period``-sized one (what the renderer's
    ``working_geometry`` does where the field does not hold the projection). ``method``: how the voxel sums
    are computed (:func:`voxel_transform`).
    """
    rows, cols = geometry.shape
    pr, pc = (rows, cols) if period is None else (int(period[0]), int(period[1]))
    if (pr - rows) % 2 or (pc - cols) % 2 or pr < rows or pc < cols:
        raise ValueError(f"`period` {period} must be at least the image {geometry.shape} with the same parity")
    kr, hr = _axis_bins(pr)
    kc, hc = _axis_bins(pc)
    return _fourier_image(volume, geometry, values, (pr, pc), (kr, hr), (kc, hc), method)


def footprint_projection(
    volume: Volume,
    geometry: ImageGeometry,
    values: np.ndarray,
    period: tuple[int, int] | None = None,
    method: str = "auto",
) -> np.ndarray:
    """The line integrals (value x mm) of ``values`` averaged over each pixel's square footprint: what an ideal
    detector with ``geometry``'s pixels would record of the band-limited voxel model (the renderer's model, see
    :func:`bandlimited_projection`), by exact Fourier sums over every frequency of the voxels (not only the
    pixel grid's band).

    The average over a pixel of side dx multiplies the projection's 2-D transform by sinc(f_r dx) sinc(f_c dx);
    its samples at the pixel centres are the Fourier series of that over the bins k / L (L = ``period`` x dx,
    default the image) of the whole Nyquist cube, frequencies beyond the pixel grid's Nyquist included (they
    fold back into the samples, as they do in a detector). The reference the image error is measured against:
    an image with no ringing or blur beyond what its pixels must have.
    """
    rows, cols = geometry.shape
    pr, pc = (rows, cols) if period is None else (int(period[0]), int(period[1]))
    if (pr - rows) % 2 or (pc - cols) % 2 or pr < rows or pc < cols:
        raise ValueError(f"`period` {period} must be at least the image {geometry.shape} with the same parity")
    # the highest frequency of the Nyquist cube along any direction: sqrt(3) / 2 cycles per finest voxel
    fmax = 0.5 * np.sqrt(3.0) / float(min(volume.spacing))
    axes = []
    for n in (pr, pc):
        kmax = int(np.ceil(fmax * n * geometry.pixel_size))
        k = np.arange(-kmax, kmax + 1, dtype=float)
        axes.append((k, np.sinc(k / n)))
    return _fourier_image(volume, geometry, values, (pr, pc), axes[0], axes[1], method, faces=True)


def _fourier_image(
    volume: Volume,
    geometry: ImageGeometry,
    values: np.ndarray,
    period: tuple[int, int],
    row_bins: tuple[np.ndarray, np.ndarray],
    col_bins: tuple[np.ndarray, np.ndarray],
    method: str,
    faces: bool = False,
) -> np.ndarray:
    """The Fourier series of the projection of ``values`` over the bins (k, weight) of each axis of a field of
    ``period`` pixels, at ``geometry``'s pixel centres (:func:`bandlimited_projection`). ``faces``: a bin on a
    face of the Nyquist cube (|kappa_i| = 1/2) gets weight 1/2 per face, the voxel model's value at its jump
    (the pixel grid's own Nyquist bins carry that weight in ``row_bins`` and ``col_bins`` otherwise)."""
    rows, cols = geometry.shape
    pr, pc = period
    (kr, hr), (kc, hc) = row_bins, col_bins
    dx = geometry.pixel_size
    fr = kr / (pr * dx)  # cycles per mm along down
    fc = kc / (pc * dx)  # along right
    a = volume.index_to_world
    # the Nyquist cube in index frequency: kappa = A^T xi = fr * (A^T down) + fc * (A^T right)
    ar, ac = a.T @ geometry.down, a.T @ geometry.right
    kappa = fr[:, None, None] * ar + fc[None, :, None] * ac
    inside = np.all(np.abs(kappa) <= 0.5 + 1e-9, axis=-1)  # the renderer's own test of the cube
    g = np.asarray(values, dtype=np.float64)
    # G(kappa) = sum_v g_v exp(-2 pi i kappa . (v - c)), c the index of the image centre, at the bins inside
    spec = np.zeros((kr.size, kc.size), np.complex128)
    spec[inside] = voxel_transform(g, kappa[inside], volume.index_from_world(geometry.centre), method)
    spec *= volume.voxel_volume * (hr[:, None] * hc[None, :]) * inside
    if faces:
        spec *= 0.5 ** np.sum(np.abs(np.abs(kappa) - 0.5) <= 1e-9, axis=-1)
    # pixel centres relative to the image centre (mm)
    yr = (np.arange(rows) - (rows - 1) / 2.0) * dx
    xc = (np.arange(cols) - (cols - 1) / 2.0) * dx
    br = np.exp(2j * np.pi * np.outer(yr, fr))  # (rows, Kr)
    bc = np.exp(2j * np.pi * np.outer(fc, xc))  # (Kc, cols)
    image = br @ spec @ bc / (pr * dx * pc * dx)
    return image.real


def voxel_transform(
    values: np.ndarray, kappa: np.ndarray, centre: np.ndarray, method: str = "auto", chunk: int = 1 << 14
) -> np.ndarray:
    """``sum_v values[v] exp(-2 pi i kappa . (v - centre))`` over the voxels v (index coordinates) at index
    frequencies ``kappa`` (n, 3) (cycles per voxel): the transform the renderer's spectra interpolate.

    ``method``: ``'direct'`` sums over the nonzero voxels (exact to rounding; O(n x voxels)), ``'finufft'`` is
    FINUFFT's type-2 transform to 1e-12 (the ``test`` extra installs it), ``'auto'`` takes FINUFFT when it is
    installed and the sum would be large.
    """
    g = np.asarray(values, dtype=np.float64)
    kappa = np.asarray(kappa, dtype=np.float64).reshape(-1, 3)
    centre = np.asarray(centre, dtype=np.float64)
    if method == "auto":
        method = "direct" if kappa.shape[0] * np.count_nonzero(g) <= 1 << 26 else "finufft"
        if method == "finufft":
            try:
                import finufft
            except ImportError:
                method = "direct"
    if method == "finufft":
        import finufft

        # FINUFFT's modes are k = i - n // 2 per axis; its points x = 2 pi kappa lie in [-pi, pi] in the cube
        x = [np.ascontiguousarray(2.0 * np.pi * kappa[:, a]) for a in range(3)]
        out = finufft.nufft3d2(x[0], x[1], x[2], np.ascontiguousarray(g, dtype=np.complex128), isign=-1, eps=1e-12)
        offset = np.array([n // 2 for n in g.shape], dtype=np.float64) - centre
        return out * np.exp(-2j * np.pi * (kappa @ offset))
    if method != "direct":
        raise ValueError(f"`method` must be 'auto', 'direct' or 'finufft', got {method!r}")
    idx = np.flatnonzero(g)
    out = np.zeros(kappa.shape[0], np.complex128)
    for s in range(0, idx.size, chunk):
        part = idx[s : s + chunk]
        ijk = np.stack(np.unravel_index(part, g.shape), axis=-1).astype(np.float64) - centre
        out += np.exp(-2j * np.pi * (kappa @ ijk.T)) @ g.ravel()[part]
    return out
