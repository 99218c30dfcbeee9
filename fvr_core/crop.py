"""Crop boxes: a box of voxels by index ranges or in millimetres, the cropped volume, its sidecar record, and a
rule that finds a CT's patient table and proposes a crop that leaves it out.

A crop box is half-open index ranges ``start <= (i, j, k) < stop`` of a volume's voxels. In millimetres it is an
axis-aligned box in world (patient LPS) coordinates holding the kept voxels' centres: for a volume whose index
axes lie along the world axes (any signs and order) the two forms convert into each other exactly; for an
oblique volume a box in mm keeps the index box that encloses it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .volume import Volume

__all__ = [
    "CropBox",
    "TableCrop",
    "box_from_mm",
    "box_to_mm",
    "coarse_step",
    "crop_record",
    "crop_volume",
    "find_table",
]

#: world axis of the posterior direction (LPS: +y)
_POSTERIOR = 1


@dataclass(frozen=True)
class CropBox:
    """Index ranges ``start[a] <= index < stop[a]`` along the volume's i, j, k axes (voxels kept)."""

    start: tuple[int, int, int]
    stop: tuple[int, int, int]

    @classmethod
    def full(cls, shape: Sequence[int]) -> CropBox:
        """The box of every voxel of a volume of ``shape``."""
        return cls((0, 0, 0), tuple(int(n) for n in shape))  # type: ignore[arg-type]

    @classmethod
    def from_ranges(cls, ranges: Sequence[Sequence[int]]) -> CropBox:
        """From ``((i0, i1), (j0, j1), (k0, k1))`` (what ``load_volume(crop=...)`` and ``--crop`` take)."""
        pairs = [tuple(int(v) for v in p) for p in ranges]
        if len(pairs) != 3 or any(len(p) != 2 for p in pairs):
            raise ValueError(f"a crop box needs three (start, stop) index ranges, got {ranges!r}")
        return cls(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))  # type: ignore[arg-type]

    @property
    def ranges(self) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
        return tuple((a, b) for a, b in zip(self.start, self.stop))  # type: ignore[return-value]

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(b - a for a, b in zip(self.start, self.stop))  # type: ignore[return-value]

    @property
    def slices(self) -> tuple[slice, slice, slice]:
        return tuple(slice(a, b) for a, b in zip(self.start, self.stop))  # type: ignore[return-value]

    def is_full(self, shape: Sequence[int]) -> bool:
        return self.start == (0, 0, 0) and self.stop == tuple(int(n) for n in shape)

    def check(self, shape: Sequence[int]) -> None:
        """Raise ValueError unless the box lies inside a volume of ``shape`` and keeps 2 or more voxels per axis."""
        for a in range(3):
            lo, hi, n = self.start[a], self.stop[a], int(shape[a])
            if not (0 <= lo and hi <= n and hi - lo >= 2):
                raise ValueError(
                    f"crop box {list(self.ranges)} does not fit the volume of {tuple(int(s) for s in shape)} voxels "
                    f"along {'ijk'[a]}: it needs 0 <= start, start + 2 <= stop <= {n}; choose a box inside the volume"
                )


def coarse_step(shape: Sequence[int], grid: int = 128) -> int:
    """The step that leaves at most ``grid`` voxels along each axis of ``shape`` (every step-th voxel kept)."""
    return max(1, int(np.ceil(max(int(n) for n in shape) / grid)))


def box_to_mm(volume: Volume, box: CropBox) -> np.ndarray:
    """(3, 2) world (LPS, mm) bounds ``[[x0, x1], [y0, y1], [z0, z1]]`` of the centres of the voxels ``box`` keeps."""
    box.check(volume.shape)
    corners = np.array(
        [[(box.start[a], box.stop[a] - 1)[(c >> a) & 1] for a in range(3)] for c in range(8)], dtype=float
    )
    w = volume.world_from_index(corners)
    return np.stack([w.min(axis=0), w.max(axis=0)], axis=1)


def box_from_mm(volume: Volume, bounds_mm: Sequence[Sequence[float]] | np.ndarray) -> CropBox:
    """The crop box of the voxels whose centres lie in the world box ``bounds_mm`` (LPS, mm; (3, 2)
    ``[[x0, x1], [y0, y1], [z0, z1]]``), clipped to the volume; for an oblique volume, the index box enclosing it.

    Raises ValueError when ``bounds_mm`` is not three finite (low, high) pairs or keeps fewer than 2 voxels along
    an axis.
    """
    b = np.asarray(bounds_mm, dtype=float)
    if b.shape != (3, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 1] < b[:, 0]):
        raise ValueError(
            f"a crop box in mm needs three finite (low, high) pairs along x, y, z (LPS), low <= high, got "
            f"{np.asarray(bounds_mm).tolist()!r}"
        )
    corners = np.array([[b[a, (c >> a) & 1] for a in range(3)] for c in range(8)])
    ijk = volume.index_from_world(corners)
    eps = 1e-6
    lo = np.maximum(np.ceil(ijk.min(axis=0) - eps), 0).astype(int)
    hi = np.minimum(np.floor(ijk.max(axis=0) + eps) + 1, volume.shape).astype(int)
    box = CropBox(tuple(int(v) for v in lo), tuple(int(v) for v in hi))  # type: ignore[arg-type]
    if any(h - lo_ < 2 for lo_, h in zip(box.start, box.stop)):
        have = box_to_mm(volume, CropBox.full(volume.shape))
        raise ValueError(
            f"the crop box {b.tolist()} mm keeps fewer than 2 voxels along an axis of {volume.name or 'the volume'} "
            f"(its voxel centres span x {have[0, 0]:g}..{have[0, 1]:g}, y {have[1, 0]:g}..{have[1, 1]:g}, "
            f"z {have[2, 0]:g}..{have[2, 1]:g} mm); choose a box that overlaps it"
        )
    return box


def crop_volume(volume: Volume, box: CropBox) -> Volume:
    """The voxels of ``box`` as a volume of their own (a copy), at the same world positions.

    The file's selection in ``meta["selection"]`` (start, stop, step in the file's voxels) is updated, so
    :func:`crop_record` of the result names the crop in the file's voxels whatever was cropped before.
    """
    box.check(volume.shape)
    start = np.asarray(box.start, float)
    origin = np.asarray(volume.origin) + volume.index_to_world @ start
    meta = dict(volume.meta)
    sel = meta.get("selection")
    file_shape = meta.get("file_shape", volume.shape)
    f_start = np.asarray(sel["start"] if sel else (0, 0, 0), int)
    f_step = np.asarray(sel["step"] if sel else (1, 1, 1), int)
    new_start = f_start + f_step * np.asarray(box.start)
    new_stop = f_start + f_step * (np.asarray(box.stop) - 1) + 1
    meta["file_shape"] = tuple(int(n) for n in file_shape)
    meta["selection"] = {
        "start": tuple(int(v) for v in new_start),
        "stop": tuple(int(v) for v in new_stop),
        "step": tuple(int(v) for v in f_step),
    }
    return volume.replace(data=np.ascontiguousarray(volume.data[box.slices]), origin=tuple(origin), meta=meta)


def crop_record(volume: Volume) -> dict | None:
    """The ``crop`` entry of a sidecar: the file's voxels kept (index ranges, half-open, with the downsample
    step) and the world box of their centres in mm; None when the volume is the whole file."""
    sel = volume.meta.get("selection") if isinstance(volume.meta, dict) else None
    if not sel:
        return None
    bounds = box_to_mm(volume, CropBox.full(volume.shape))
    return {
        "file_shape": [int(n) for n in volume.meta.get("file_shape", volume.shape)],
        "index_ranges": [[int(a), int(b)] for a, b in zip(sel["start"], sel["stop"])],
        "step": [int(s) for s in sel["step"]],
        "bounds_mm_lps": [[float(lo), float(hi)] for lo, hi in bounds],
    }


@dataclass(frozen=True)
class TableCrop:
    """What :func:`find_table` found: the proposed ``box``; the world y (mm) of the cut (kept: y below it,
    anterior of it); the voxels above the threshold that the box leaves out (the table) and those of the body
    (on the full grid, counted on the downsampled copy)."""

    box: CropBox
    cut_y_mm: float
    removed_voxels: int
    body_voxels: int


def find_table(
    volume: Volume,
    threshold: float = -500.0,
    opening_mm: float = 6.0,
    grid: int = 128,
    min_table_fraction: float = 0.002,
) -> TableCrop | None:
    """Find the patient table behind a CT's body and propose a crop box that leaves it out.

    The rule, on a copy downsampled to at most ``grid`` voxels per axis: the body is the largest connected
    region above ``threshold`` after an opening by a ball of radius ``opening_mm`` (which removes plates and
    bridges thinner than twice that: the table top, its foam pad and shells); the cut is a plane perpendicular to
    the posterior (LPS +y) direction half a coarse voxel behind the body's back; what lies above ``threshold``
    behind the cut is the table. Returns a :class:`TableCrop`, or None when less than ``min_table_fraction`` of
    the body's voxels lie behind the body (no table: a scan cropped to the patient).

    Parameters
    ----------
    volume : Volume
        A CT, values in HU (or any volume where air is below ``threshold`` and the table above it).
    threshold : float, optional
        Value separating air from the table and the body (HU).
    opening_mm : float, optional
        Radius of the opening ball in mm.
    grid : int, optional
        Largest size of the downsampled copy along an axis.
    min_table_fraction : float, optional
        Least table, as a fraction of the body's voxels, that counts as a table.
    """
    if not 16 <= grid <= 1024:
        raise ValueError(f"`grid` must be 16..1024 voxels, got {grid}")
    if not (np.isfinite(opening_mm) and 0 <= opening_mm <= 100):
        raise ValueError(f"`opening_mm` must be 0..100 mm, got {opening_mm}")
    step = coarse_step(volume.shape, grid)
    coarse = volume.data[::step, ::step, ::step] > threshold
    radii = [max(opening_mm / (s * step), 0.0) for s in volume.spacing]
    reach = [int(np.floor(r)) for r in radii]
    grid_r = np.indices([2 * n + 1 for n in reach]).T - np.asarray(reach)
    ball = (np.sum((grid_r / np.maximum(radii, 1e-9)) ** 2, axis=-1) <= 1.0).T
    body = ndimage.binary_opening(coarse, structure=ball) if ball.sum() > 1 else coarse
    labels, n = ndimage.label(body)
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel())[1:]
    body = labels == int(np.argmax(sizes)) + 1
    shape = coarse.shape
    idx = np.indices(shape).reshape(3, -1).T * step
    y = volume.world_from_index(idx)[:, _POSTERIOR].reshape(shape)
    y_step = float(np.max(np.abs(volume.index_to_world[_POSTERIOR])) * step)
    cut = float(y[body].max()) + 0.5 * y_step
    behind = coarse & (y > cut)
    n_body = int(body.sum())
    if behind.sum() < min_table_fraction * n_body:
        return None
    bounds = box_to_mm(volume, CropBox.full(volume.shape))
    bounds[_POSTERIOR, 1] = min(bounds[_POSTERIOR, 1], cut)
    box = box_from_mm(volume, bounds)
    kept = np.zeros(volume.shape, bool)
    kept[box.slices] = True
    scale = step**3
    return TableCrop(
        box=box,
        cut_y_mm=cut,
        removed_voxels=int((coarse & ~kept[::step, ::step, ::step]).sum()) * scale,
        body_voxels=n_body * scale,
    )
