"""Opening volumes: fvr_core.io when present, a small NRRD / NIfTI / NumPy fallback when it is not (no Qt here)."""

from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np

from fvr_core import Volume

__all__ = ["LoadError", "load_volume", "have_io", "io_module", "VOLUME_PATTERNS", "volume_kind", "content_corners"]

#: file-dialog patterns of the formats the loader reads
VOLUME_PATTERNS = ("*.nrrd", "*.nhdr", "*.nii", "*.nii.gz", "*.mha", "*.mhd", "*.dcm", "*.ima", "*.npy",
                   "*.npz", "*.raw", "*.img", "*.vol", "*.dat", "*.vtk", "*.tif", "*.tiff")


class LoadError(ValueError):
    """A volume could not be read; the message is meant for the user as it is."""


def io_module() -> Any | None:
    """fvr_core.io if it can be imported, else None (it is written in parallel and may be missing)."""
    try:
        from fvr_core import io  # noqa: PLC0415 - optional, imported lazily
    except ImportError:
        return None
    return io if hasattr(io, "load_volume") else None


def have_io() -> bool:
    return io_module() is not None


def volume_kind(volume: Volume) -> str:
    """Settings key for 'the same kind of data': modality and units, e.g. ``'CT-HU'``."""
    return f"{volume.modality or 'unknown'}-{volume.units or 'none'}"


def content_corners(volume: Volume, floor: float) -> np.ndarray:
    """World (LPS, mm) corners (8, 3) of the index box holding the object: voxels clearly above the floor.

    'Clearly above' is 5 % of the way from the floor to the maximum (excludes air and dark background);
    planes with fewer than 1 in 10,000 such voxels (noise, stray specks) do not count. The whole volume's
    box is returned when nothing qualifies.
    """
    data = volume.data
    vmax = float(np.max(data))
    mask = data > floor + 0.05 * (vmax - floor)
    bounds = []
    for ax in range(3):
        other = tuple(a for a in range(3) if a != ax)
        profile = mask.sum(axis=other)
        plane = data.size // data.shape[ax]
        idx = np.nonzero(profile > max(0, plane // 10_000))[0]
        bounds.append((idx[0] - 0.5, idx[-1] + 0.5) if idx.size else (-0.5, data.shape[ax] - 0.5))
    corners = np.array([[bounds[0][a], bounds[1][b], bounds[2][c]] for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    return volume.world_from_index(corners)


def load_volume(path: str, raw: Any | None = None, series_uid: str | None = None,
                progress: Callable[[float, str], None] | None = None,
                cancel: Callable[[], bool] | None = None, downsample: int = 1,
                spacing: tuple[float, float, float] | None = None) -> Volume:
    """Read a volume file or DICOM folder (world LPS, mm). Raises LoadError or the loader's own ValueError."""
    if not os.path.exists(path):
        raise LoadError(f"{path} does not exist")
    io = io_module()
    if io is not None:
        return io.load_volume(path, raw=raw, series_uid=series_uid, progress=progress, cancel=cancel,
                              downsample=downsample, spacing=spacing)
    volume = _fallback_load(path)
    return volume if spacing is None else volume.replace(spacing=spacing)


# ------------------------------------------------------------------------------------------- fallback
def _fallback_load(path: str) -> Volume:
    low = path.lower()
    name = os.path.basename(path.rstrip(os.sep))
    try:
        if low.endswith((".nrrd", ".nhdr")):
            return _load_nrrd(path, name)
        if low.endswith((".nii", ".nii.gz")):
            return _load_nifti(path, name)
        if low.endswith(".npy"):
            data = np.load(path, allow_pickle=False)
            return Volume(data, name=name)
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise LoadError(f"could not read {name}: {exc}") from exc
    raise LoadError(
        f"{name}: this build has no full file loader (fvr_core.io is not installed); only NRRD, NIfTI and "
        ".npy files can be opened"
    )


def _load_nrrd(path: str, name: str) -> Volume:
    import nrrd  # noqa: PLC0415

    data, header = nrrd.read(path)
    if data.ndim != 3:
        raise LoadError(f"{name} is {data.ndim}-D, not a 3-D volume")
    dirs = header.get("space directions")
    if dirs is not None:
        a = np.array([[float(x) for x in d] for d in dirs if d is not None and not isinstance(d, str)]).T
    else:
        a = np.diag([float(s) for s in header.get("spacings", (1.0, 1.0, 1.0))])
    spacing = np.linalg.norm(a, axis=0)
    direction = a / spacing
    origin = np.asarray(header.get("space origin", (0.0, 0.0, 0.0)), dtype=float)
    space = str(header.get("space", "left-posterior-superior")).lower()
    if space in ("right-anterior-superior", "ras"):
        flip = np.diag([-1.0, -1.0, 1.0])
        direction, origin = flip @ direction, flip @ origin
    units = "HU" if data.dtype.kind == "i" and data.min() < -500 else ""
    return Volume(data, tuple(spacing), tuple(origin), direction, units=units,
                  modality="CT" if units == "HU" else "", name=name)


def _load_nifti(path: str, name: str) -> Volume:
    import nibabel as nib  # noqa: PLC0415

    img = nib.load(path)
    data = np.asarray(img.dataobj)
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise LoadError(f"{name} is {data.ndim}-D, not a 3-D volume")
    aff = np.diag([-1.0, -1.0, 1.0, 1.0]) @ img.affine  # RAS -> LPS
    a = aff[:3, :3]
    spacing = np.linalg.norm(a, axis=0)
    return Volume(data, tuple(spacing), tuple(aff[:3, 3]), a / spacing, name=name)
