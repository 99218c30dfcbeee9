"""NumPy ``.npy`` and ``.npz`` files: one 3-D array whose axes are taken as (i, j, k).

The files store no geometry: origin 0 and axes L, P, S are assumed, and 1 mm isotropic spacing with a warning
unless the caller gives the spacing (``load_volume(path, spacing=...)``, ``--spacing``)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ._common import (
    SPACING_HINT,
    ReadPlan,
    Selection,
    Task,
    check_min_size,
    modality_from_text,
    open_regular,
    squeeze_to_3d,
    volume_dtype,
)
from ._errors import CorruptFileError, SizeMismatchError, UnsupportedDataTypeError, UnsupportedFormatError


def _load_npy(path: Path, name: str) -> np.ndarray:
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as exc:
        text = str(exc)
        if "pickle" in text.lower() or "object" in text.lower():
            raise UnsupportedDataTypeError(
                f"{name}: holds Python objects (a pickled array), not numbers; save a numeric array instead", path
            ) from None
        if "mmap length" in text or "cannot reshape" in text or "size" in text:
            raise SizeMismatchError(
                f"{name}: holds fewer bytes than its .npy header describes; the file is truncated", path
            ) from None
        raise CorruptFileError(f"{name}: is not a valid .npy file ({text}); the file is damaged", path) from None
    except Exception as exc:
        raise CorruptFileError(
            f"{name}: cannot be read as a .npy file ({type(exc).__name__}: {exc}); the file is damaged or truncated",
            path,
        ) from None


def _npz_member(path: Path, name: str) -> tuple[str, tuple[int, ...], np.dtype]:
    """Name, shape and dtype of the single array of an .npz archive, read from its header only."""
    try:
        with zipfile.ZipFile(path) as zf:
            keys = [n for n in zf.namelist() if n.endswith(".npy")]
            if not keys:
                raise CorruptFileError(f"{name}: the .npz archive holds no arrays; nothing to open", path)
            if len(keys) > 1:
                listed = ", ".join(repr(k[:-4]) for k in keys[:10]) + (" ..." if len(keys) > 10 else "")
                raise UnsupportedFormatError(
                    f"{name}: the .npz archive holds {len(keys)} arrays ({listed}); it is not clear which one is the "
                    "volume: save the volume alone (np.savez(file, volume)) or as a .npy file",
                    path,
                )
            with zf.open(keys[0]) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
            return keys[0][:-4], tuple(int(s) for s in shape), np.dtype(dtype)
    except (CorruptFileError, UnsupportedFormatError):
        raise
    except Exception as exc:
        raise CorruptFileError(
            f"{name}: is not a readable .npz archive ({type(exc).__name__}: {exc}); the file is damaged or truncated",
            path,
        ) from None


def _load_npz(path: Path, name: str, key: str) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as z:
            return np.asarray(z[key])
    except ValueError as exc:
        if "pickle" in str(exc).lower() or "object" in str(exc).lower():
            raise UnsupportedDataTypeError(
                f"{name}: holds Python objects (a pickled array), not numbers; save a numeric array instead", path
            ) from None
        raise CorruptFileError(
            f"{name}: its .npz data cannot be read ({exc}); the file is damaged or truncated", path
        ) from None
    except Exception as exc:
        raise CorruptFileError(
            f"{name}: its .npz data cannot be read ({type(exc).__name__}: {exc}); the file is damaged or truncated",
            path,
        ) from None


def plan_numpy(path: Path, name: str) -> ReadPlan:
    """Plan the read of a .npy (memory-mapped) or .npz (single array) file."""
    with open_regular(path) as fh:  # never a FIFO or a device
        try:
            magic = fh.read(6)
        except OSError as exc:
            raise CorruptFileError(f"{name}: cannot be read ({exc.strerror or exc})", path) from None
    arr = None
    if magic.startswith(b"PK"):
        key, shape, file_dtype = _npz_member(path, name)
        fmt = "NumPy .npz"
    elif magic == b"\x93NUMPY":
        arr, key = _load_npy(path, name), ""
        shape, file_dtype = tuple(int(s) for s in arr.shape), arr.dtype
        fmt = "NumPy .npy"
    else:
        raise CorruptFileError(
            f"{name}: is neither a .npy nor a .npz file (wrong magic bytes); the file is damaged", path
        )
    if file_dtype.hasobject:
        raise UnsupportedDataTypeError(
            f"{name}: holds Python objects (a pickled array), not numbers; save a numeric array instead", path
        )
    dtype = volume_dtype(file_dtype, name, path)
    keep = squeeze_to_3d(name, shape, path, what="NumPy array")
    shape3 = tuple(shape[a] for a in keep)
    check_min_size(name, shape3, path)
    hint = modality_from_text(path.stem)

    def read(sel: Selection, task: Task) -> np.ndarray:
        task.check()
        src = arr if arr is not None else _load_npz(path, name, key)
        if src.shape != shape:
            raise CorruptFileError(f"{name}: its array changed while reading; try again", path)
        try:
            out = np.array(src.reshape(shape3)[sel.slices()], dtype=dtype, order="F")
        except (OSError, ValueError, TypeError) as exc:
            raise CorruptFileError(f"{name}: its data cannot be read ({exc}); the file is damaged", path) from None
        task.report(1.0, f"Reading {name}")
        return out

    full = 0 if arr is not None else int(np.prod(shape, dtype=object)) * file_dtype.itemsize
    return ReadPlan(
        path=path,
        name=name,
        shape=shape3,  # type: ignore[arg-type]
        dtype=dtype,
        read=read,
        modality="MR" if hint == "MR" else "",
        ct_hint=hint == "CT",
        format=fmt,
        meta={
            "format": fmt,
            "npz_key": key,
            "geometry_notes": [
                "NumPy array: origin 0; orientation not known (shown along L, P, S, without patient letters)"
            ],
            "orientation_known": False,  # an array stores no patient directions (as headerless raw data)
        },
        spacing_in_file=False,
        spacing_warnings=[
            f"{name}: 1 mm isotropic voxel spacing was assumed because a {fmt.split()[-1]} file stores none; give the "
            f"real spacing (mm along i, j, k) with {SPACING_HINT}"
        ],
        extra_bytes=lambda sel: full,
    )
