"""Volumes with geometry: values plus spacing, origin and direction in world (patient LPS) coordinates.

Conventions, used everywhere in fvr_core:

* Array axis order is index order (i, j, k): ``data[i, j, k]``, as NRRD, NIfTI and ITK number voxels, with
  i the fastest-varying axis in the file. (The array itself may be C- or F-contiguous; nothing depends on it.)
* World coordinates are patient LPS in millimetres: +x towards the patient's Left, +y Posterior, +z Superior.
* ``direction`` is a 3x3 matrix whose columns are the world unit vectors of the i, j and k index axes;
  the world position of the centre of voxel (i, j, k) is ``origin + direction @ (spacing * (i, j, k))``.
  Directions may be negative or oblique (and even non-orthogonal, as with gantry tilt); they must be
  non-singular.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Volume",
    "MIN_SPACING_MM",
    "MAX_SPACING_MM",
    "ORIENTATION_UNKNOWN",
    "orientation_direction",
    "orientation_known",
    "RAW_ORIENTATIONS",
]

#: voxel sizes outside this range (1 nm .. 1 km) are header errors, not scans
MIN_SPACING_MM = 1e-6
MAX_SPACING_MM = 1e6
#: largest |origin| accepted (10 km): beyond it world positions lose the precision of a small voxel
MAX_ORIGIN_MM = 1e7


@dataclass(frozen=True, eq=False)
class Volume:
    """A 3-D scalar volume with its world geometry.

    Parameters
    ----------
    data : (Ni, Nj, Nk) ndarray of a real numeric dtype
        Voxel values in index order (i, j, k). Integer dtypes are kept as they are (they save memory).
    spacing : (3,) sequence of float
        Voxel size in mm along i, j and k, all > 0.
    origin : (3,) sequence of float, optional
        World (LPS, mm) position of the centre of voxel (0, 0, 0).
    direction : (3, 3) array_like, optional
        Columns are the world directions of the i, j, k axes (normalised here). Identity by default.
    units : str, optional
        Value units, e.g. ``"HU"`` for CT in Hounsfield units; ``""`` when unknown.
    modality : str, optional
        ``"CT"``, ``"MR"``, ... or ``""`` when unknown.
    name : str, optional
        Short human-readable name (usually the file name).
    meta : dict, optional
        Reader-specific extras (kept for display only).
    """

    data: np.ndarray
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))
    units: str = ""
    modality: str = ""
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 3:
            raise ValueError(
                f"a volume must be 3-D, got {data.ndim}-D data of shape {data.shape}; "
                "open a 3-D scan (a single slice or a time series is not a volume)"
            )
        if data.dtype.kind == "b":  # a mask: 0 and 1
            data = data.astype(np.uint8)
        if data.dtype.kind not in "iuf" or data.dtype.itemsize > 8:
            raise TypeError(f"volume values must be real integers or floats, got dtype {data.dtype}")
        # one input contract for the compiled kernels: native byte order, and no float16 (numba has no kernels
        # for it); both are converted here, once, keeping the memory order
        if not data.dtype.isnative:
            data = data.astype(data.dtype.newbyteorder("="), order="K")
        if data.dtype == np.float16:
            data = data.astype(np.float32, order="K")
        if min(data.shape) < 2:
            raise ValueError(f"a volume needs at least 2 voxels along each axis, got shape {data.shape}")
        spacing = _numbers(self.spacing, "spacing", "3 finite positive numbers in mm")
        if len(spacing) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing):
            raise ValueError(f"`spacing` must be 3 finite positive numbers in mm, got {_short(self.spacing)}")
        if not all(MIN_SPACING_MM <= s <= MAX_SPACING_MM for s in spacing):
            raise ValueError(
                f"voxel spacing {', '.join(f'{s:g}' for s in spacing)} mm is outside {MIN_SPACING_MM:g}.."
                f"{MAX_SPACING_MM:g} mm (1 nm to 1 km): the file's spacing or units are wrong; give the right spacing"
            )
        origin = _numbers(self.origin, "origin", "3 finite numbers in mm")
        if len(origin) != 3 or not all(np.isfinite(s) for s in origin):
            raise ValueError(f"`origin` must be 3 finite numbers in mm, got {_short(self.origin)}")
        if max(abs(s) for s in origin) > MAX_ORIGIN_MM:
            raise ValueError(
                f"`origin` {_short(self.origin)} mm is more than {MAX_ORIGIN_MM:g} mm (10 km) from the "
                "scanner's origin: the file's origin or units are wrong (world positions that far "
                "lose the precision of a voxel); give the right origin"
            )
        direction = np.array(_numbers(self.direction, "direction", "a finite 3x3 matrix"), dtype=float)
        if direction.size == 9:
            direction = direction.reshape(3, 3)
        if direction.shape != (3, 3) or not np.all(np.isfinite(direction)):
            raise ValueError(f"`direction` must be a finite 3x3 matrix, got {_short(self.direction)}")
        norms = np.linalg.norm(direction, axis=0)
        if np.any(norms < 1e-9):
            raise ValueError("`direction` has a zero column; each column is an index axis's world direction")
        direction = direction / norms
        if abs(np.linalg.det(direction)) < 1e-6:
            raise ValueError("`direction` is singular: its columns must span 3-D space")
        direction.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "direction", direction)

    # ----------------------------------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.data.shape)  # type: ignore[return-value]

    @property
    def index_to_world(self) -> np.ndarray:
        """(3, 3) matrix A mapping an index step (di, dj, dk) to a world step in mm: ``direction @ diag(spacing)``."""
        return self.direction * np.asarray(self.spacing)[None, :]

    @property
    def affine(self) -> np.ndarray:
        """(4, 4) homogeneous index-to-world (LPS, mm) matrix."""
        out = np.eye(4)
        out[:3, :3] = self.index_to_world
        out[:3, 3] = self.origin
        return out

    @property
    def center(self) -> np.ndarray:
        """World position (mm) of the volume's centre, ``(shape - 1) / 2`` in index coordinates."""
        return self.world_from_index((np.asarray(self.shape) - 1) / 2.0)

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel in mm^3."""
        return float(abs(np.linalg.det(self.index_to_world)))

    @property
    def diagonal(self) -> float:
        """Length in mm of the diagonal of the box spanned by the voxel centres plus one voxel."""
        return float(np.linalg.norm(self.index_to_world @ np.asarray(self.shape, dtype=float)))

    def world_from_index(self, ijk: np.ndarray) -> np.ndarray:
        """World positions (mm, LPS) of index coordinates ``ijk`` (..., 3)."""
        return np.asarray(ijk, dtype=float) @ self.index_to_world.T + np.asarray(self.origin)

    def index_from_world(self, xyz: np.ndarray) -> np.ndarray:
        """Index coordinates of world positions ``xyz`` (..., 3)."""
        inv = np.linalg.inv(self.index_to_world)
        return (np.asarray(xyz, dtype=float) - np.asarray(self.origin)) @ inv.T

    # ------------------------------------------------------------------------------------------- values
    def value_range(self) -> tuple[float, float]:
        """(min, max) of the finite values."""
        return float(np.min(self.data)), float(np.max(self.data))

    def replace(self, **changes) -> Volume:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:  # arrays make the dataclass repr unreadable
        return (
            f"Volume(name={self.name!r}, shape={self.shape}, dtype={self.data.dtype}, "
            f"spacing={self.spacing}, origin={self.origin}, units={self.units!r}, modality={self.modality!r})"
        )


def _short(value: object) -> str:
    """A one-line description of an argument for a message (arrays as nested lists, long ones cut)."""
    text = repr(np.asarray(value).tolist()) if isinstance(value, np.ndarray) else repr(value)
    text = " ".join(text.split())
    return text if len(text) <= 120 else text[:117] + "..."


def _numbers(value: object, name: str, what: str) -> tuple[float, ...]:
    """``value`` as a flat tuple of floats, or a ValueError that names the argument and what it must be."""
    try:
        return tuple(float(x) for x in np.asarray(value, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be {what}, got {_short(value)}") from None


#: what is shown instead of patient letters when a volume's orientation is not known (headerless raw data)
ORIENTATION_UNKNOWN = "orientation not known"

_AXIS_OF_LETTER = {"L": (0, 1.0), "R": (0, -1.0), "P": (1, 1.0), "A": (1, -1.0), "S": (2, 1.0), "I": (2, -1.0)}


#: the orientations a headerless raw file can be given (the raw dialog's and ``fvr render --raw-orientation``'s
#: choices): axial slices, i towards the patient's Left or Right, j Posterior or Anterior, k Superior (the first
#: slice is the most inferior) or Inferior (the first slice is the most superior)
RAW_ORIENTATIONS = tuple(i + j + k for k in "SI" for i in "LR" for j in "PA")


def orientation_direction(code: str) -> np.ndarray:
    """The ``direction`` matrix of an orientation code: one letter per index axis i, j, k naming the patient
    direction the axis points to (``'LPS'``: i towards the patient's Left, j Posterior, k Superior, so the
    first slice is the most inferior; ``'LPI'``: the first slice is the most superior).

    Raises
    ------
    ValueError
        When ``code`` is not three letters of L/R, P/A, S/I with each pair once.
    """
    letters = str(code).strip().upper()
    axes = [_AXIS_OF_LETTER.get(c) for c in letters]
    if len(letters) != 3 or None in axes or len({a[0] for a in axes if a}) != 3:
        raise ValueError(
            f"an orientation must be three letters, one of L/R, one of P/A and one of S/I (e.g. 'LPS'), got {code!r}"
        )
    direction = np.zeros((3, 3))
    for column, (row, sign) in enumerate(a for a in axes if a):
        direction[row, column] = sign
    return direction


def orientation_known(volume: Volume) -> bool:
    """Whether ``volume``'s direction says where the patient's left, back and head are. False only where the
    reader said it is not known (``meta["orientation_known"] is False``: headerless raw data read without an
    orientation), so patient letters must not be shown."""
    meta = volume.meta if isinstance(volume.meta, dict) else {}
    return meta.get("orientation_known", True) is not False
