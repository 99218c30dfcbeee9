"""Spatial-domain reference projections: the exact classified line integrals that FVR approximates.

Slow and simple on purpose: used by tests and the fidelity benchmark to measure the engine's error.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .renderer import ImageGeometry
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["classified", "exact_projection", "aligned_geometry", "relative_error", "gaussian_blobs",
           "gaussian_blobs_projection"]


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


def exact_projection(volume: Volume, geometry: ImageGeometry, values: np.ndarray) -> np.ndarray:
    """Line integrals (value x mm) of ``values`` (a classified volume) on ``geometry``'s pixel grid.

    Views along an index axis sum voxel columns exactly (bilinear in-plane lookup); other views resample the
    volume along the rays with trilinear interpolation (step = smallest spacing / 2).
    """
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


def relative_error(image: np.ndarray, reference: np.ndarray) -> float:
    """Relative L2 error ||image - reference|| / ||reference||."""
    den = float(np.linalg.norm(reference))
    return float(np.linalg.norm(image - reference)) / den if den > 0 else float(np.linalg.norm(image))


def gaussian_blobs(shape: tuple[int, int, int], blobs: list[tuple[float, tuple[float, float, float], float]]
                   ) -> np.ndarray:
    """Samples on a grid of ``shape`` of a sum of Gaussians ``(amplitude, centre_index (i, j, k), sigma_voxels)``,
    each isotropic in index space (so anisotropic in the world where the spacing is)."""
    ijk = np.stack(np.meshgrid(*(np.arange(n, dtype=float) for n in shape), indexing="ij"), axis=-1)
    out = np.zeros(tuple(shape))
    for amplitude, centre, sigma in blobs:
        out += amplitude * np.exp(-np.sum((ijk - np.asarray(centre)) ** 2, axis=-1) / (2.0 * sigma**2))
    return out


def gaussian_blobs_projection(volume: Volume, blobs: list[tuple[float, tuple[float, float, float], float]],
                              geometry: ImageGeometry) -> np.ndarray:
    """The exact line integrals (value x mm) of :func:`gaussian_blobs` on ``geometry``'s pixel centres, in closed
    form: a Gaussian of world covariance S along direction d through p integrates to
    a sqrt(2 pi / q) exp(-(r.S^-1.r - (d.S^-1.r)^2 / q) / 2), with r = p - mean and q = d.S^-1.d.

    Independent of the sampling, the Fourier slice and the reference's interpolation: an oracle for smooth
    volumes (blobs of sigma >= 1.5 voxels lose under 1e-6 of their energy to the grid's Nyquist limit).
    """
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
        out += amplitude * np.sqrt(2.0 * np.pi / q) * np.exp(-0.5 * (np.einsum("ij,ij->i", sr, r) - (sr @ d) ** 2 / q))
    return out.reshape(geometry.shape)
