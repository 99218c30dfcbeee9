"""The formats fvr_core.io reads (for the open dialog) and facts about a loaded volume (no Qt here)."""

from __future__ import annotations

import numpy as np

from fvr_core import Volume

__all__ = ["FORMATS", "VOLUME_PATTERNS", "RAW_SUFFIXES", "volume_kind", "content_corners"]

#: the file types fvr_core.io.load_volume dispatches on, by name ending (as its reader choice in
#: ``fvr_core.io._loader``: NRRD, NIfTI/Analyze, MetaImage, DICOM, NumPy, headerless raw); the open dialog's
#: filter and the raw check below are made from this one list
FORMATS: dict[str, tuple[str, ...]] = {
    "NRRD": (".nrrd", ".nhdr"),
    "NIfTI / Analyze": (".nii", ".nii.gz", ".hdr", ".img", ".img.gz"),
    "MetaImage": (".mha", ".mhd"),
    "DICOM": (".dcm", ".dicom", ".ima"),
    "NumPy": (".npy", ".npz"),
    "headerless raw": (".raw", ".bin", ".dat", ".vol", ".img8", ".img16"),
}
#: file-dialog patterns of the formats the loader reads (a DICOM folder is opened with the folder dialog)
VOLUME_PATTERNS = tuple(f"*{suffix}" for suffixes in FORMATS.values() for suffix in suffixes)
#: names of files that may be headerless raw data (``.img``: Analyze data without its ``.hdr``)
RAW_SUFFIXES = (*FORMATS["headerless raw"], ".img")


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
