"""Spatial-domain reference projections: the exact classified line integrals that FVR approximates.

Slow and simple on purpose: used by tests and the fidelity benchmark to measure the engine's error.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .renderer import ImageGeometry
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["classified", "exact_projection", "aligned_geometry", "relative_error"]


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
