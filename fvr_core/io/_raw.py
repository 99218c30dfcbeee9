"""Headerless raw volumes: one file, or one file per slice (or per slab), described by :class:`RawParams`."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..volume import RAW_ORIENTATIONS, orientation_direction
from ._common import (
    ReadPlan,
    Selection,
    Task,
    check_regular_file,
    fmt_int,
    fmt_shape,
    modality_from_text,
    parse_spacing,
    volume_dtype,
)
from ._errors import SizeMismatchError
from ._stream import DataSource, read_sources

__all__ = ["RAW_ORIENTATIONS", "RawParams", "guess_raw_params", "check_raw_params", "raw_files"]

RAW_DTYPES = ("uint8", "int8", "int16", "uint16", "int32", "uint32", "float32", "float64")


@dataclass(frozen=True)
class RawParams:
    """How to read a headerless raw volume.

    Parameters
    ----------
    shape : (int, int, int)
        Voxels along i, j, k; i varies fastest in the file (``x`` fastest, as in ``tooth_103x94x161``).
    dtype : str
        One of ``'uint8', 'int8', 'int16', 'uint16', 'int32', 'uint32', 'float32', 'float64'``.
    endian : {'little', 'big'}
        Byte order of multi-byte values.
    spacing : (float, float, float)
        Voxel size in mm along i, j, k (finite, 1e-6..1e6 mm). ``load_volume(..., spacing=...)``, when given,
        replaces it.
    offset : int
        Bytes to skip at the start of the file (a header), or of each file when the slices are separate files.
    orientation : str or None
        Where the index axes point in the patient, as :func:`fvr_core.volume.orientation_direction` reads it
        (``'LPS'``: the first slice is inferior; ``'LPI'``: superior). None (the default): not known; the volume
        is then shown along L, P, S without patient letters.

    Raises
    ------
    TypeError
        When ``shape`` is not three integers or ``dtype`` is not one of the names above.
    ValueError
        When a size is below 1, ``endian`` is neither 'little' nor 'big', ``spacing`` is not three positive
        finite voxel sizes within 1e-6..1e6 mm, or ``offset`` is negative.
    """

    shape: tuple[int, int, int]
    dtype: str = "uint8"
    endian: str = "little"
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    offset: int = 0
    orientation: str | None = None

    def __post_init__(self) -> None:
        shape = self.shape
        if (
            not isinstance(shape, (tuple, list))
            or len(shape) != 3
            or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) for s in shape)
        ):
            raise TypeError(f"RawParams.shape must be three integers (i, j, k), got {shape!r}")
        if min(shape) < 1:
            raise ValueError(f"RawParams.shape must be positive, got {tuple(shape)}")
        object.__setattr__(self, "shape", tuple(int(s) for s in shape))
        if not isinstance(self.dtype, str) or self.dtype not in RAW_DTYPES:
            raise TypeError(f"RawParams.dtype must be one of {', '.join(RAW_DTYPES)}; got {self.dtype!r}")
        if self.endian not in ("little", "big"):
            raise ValueError(f"RawParams.endian must be 'little' or 'big', got {self.endian!r}")
        try:
            sp = parse_spacing(self.spacing)
        except (TypeError, ValueError) as exc:
            raise type(exc)(
                f"RawParams.spacing must be three voxel sizes in mm along i, j, k, got {self.spacing!r}: {exc}"
            ) from None
        object.__setattr__(self, "spacing", sp)
        if isinstance(self.offset, bool) or not isinstance(self.offset, (int, np.integer)):
            raise TypeError(f"RawParams.offset must be an integer, got {self.offset!r}")
        if self.offset < 0:
            raise ValueError(f"RawParams.offset must be >= 0, got {self.offset}")
        object.__setattr__(self, "offset", int(self.offset))
        if self.orientation is not None:
            orientation_direction(self.orientation)  # a ValueError naming the accepted letters
            object.__setattr__(self, "orientation", str(self.orientation).strip().upper())

    @property
    def numpy_dtype(self) -> np.dtype:
        """The dtype with its byte order."""
        return np.dtype(self.dtype).newbyteorder("<" if self.endian == "little" else ">")

    @property
    def nbytes(self) -> int:
        """Bytes of voxel data (without the offset)."""
        return math.prod(self.shape) * np.dtype(self.dtype).itemsize

    def describe(self) -> str:
        e = "" if np.dtype(self.dtype).itemsize == 1 else f" {self.endian}-endian"
        return f"{fmt_shape(self.shape)} {self.dtype}{e}"


# ------------------------------------------------------------------------------------------------ guessing
_DTYPE_WORDS = {
    "uint8": "uint8",
    "u8": "uint8",
    "uchar": "uint8",
    "ubyte": "uint8",
    "byte": "uint8",
    "8bit": "uint8",
    "int8": "int8",
    "i8": "int8",
    "sint8": "int8",
    "int16": "int16",
    "i16": "int16",
    "short": "int16",
    "sint16": "int16",
    "s16": "int16",
    "uint16": "uint16",
    "u16": "uint16",
    "ushort": "uint16",
    "16bit": "uint16",
    "int32": "int32",
    "i32": "int32",
    "sint32": "int32",
    "uint32": "uint32",
    "u32": "uint32",
    "float32": "float32",
    "float": "float32",
    "f32": "float32",
    "real32": "float32",
    "float64": "float64",
    "double": "float64",
    "f64": "float64",
    "real64": "float64",
}
_BIG_WORDS = {"be", "big", "bigendian", "msb", "sun", "mac"}
_LITTLE_WORDS = {"le", "little", "littleendian", "lsb", "pc"}
_SIZE_DEFAULT = {1: "uint8", 2: "int16", 4: "float32", 8: "float64"}
_SHAPE_RE = re.compile(r"(?<!\d)(?<!\d\.)(\d+)\s*[xX×]\s*(\d+)\s*[xX×]\s*(\d+)(?!\d)(?!\.\d)")
_SPACING_RE = re.compile(r"(\d+(?:\.\d+)?)\s*[xX×]\s*(\d+(?:\.\d+)?)\s*[xX×]\s*(\d+(?:\.\d+)?)\s*mm", re.IGNORECASE)


def parse_name(name: str) -> dict:
    """What a file name says: ``shape``, ``dtype``, ``endian``, ``spacing`` (keys present only when found)."""
    out: dict = {}
    stem = name
    m = _SHAPE_RE.search(stem)
    if m:
        out["shape"] = tuple(int(g) for g in m.groups())
    ms = _SPACING_RE.search(stem)
    if ms:
        try:
            sp = tuple(float(g) for g in ms.groups())
            if all(s > 0 for s in sp):
                out["spacing"] = sp
        except ValueError:
            pass
    toks = [t for t in re.split(r"[^a-z0-9]+", stem.lower()) if t]
    for t in toks:
        if t in _DTYPE_WORDS and "dtype" not in out:
            out["dtype"] = _DTYPE_WORDS[t]
        if t in _BIG_WORDS:
            out["endian"] = "big"
        elif t in _LITTLE_WORDS:
            out.setdefault("endian", "little")
    return out


def guess_raw_params(path: str | os.PathLike) -> RawParams | None:
    """Guess :class:`RawParams` from a file name such as ``tooth_103x94x161_uint8.raw``.

    The name must give the shape as ``NxMxK`` (i fastest); a dtype word (``uint8``, ``int16``, ``u16``,
    ``float``, ...), an endianness word (``be``/``le``) and a spacing (``0.5x0.5x1mm``) are optional. The guess
    must account for the file size exactly: with a dtype word, ``size == N*M*K*itemsize``; without, the item
    size is ``size / (N*M*K)`` and the type taken for it is uint8, int16, float32 or float64 (int16 rather than
    uint16 for 2 bytes: it also reads uint16 data below 32768 right). Little-endian unless the name says ``be``.

    Returns
    -------
    RawParams or None
        None when the name gives no shape or the size does not fit.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError:
        return None
    info = parse_name(p.name)
    shape = info.get("shape")
    if shape is None or min(shape) < 1:
        return None
    n = math.prod(shape)
    dtype = info.get("dtype")
    if dtype is None:
        if size % n:
            return None
        dtype = _SIZE_DEFAULT.get(size // n)
        if dtype is None:
            return None
    elif size != n * np.dtype(dtype).itemsize:
        return None
    return RawParams(shape, dtype, info.get("endian", "little"), info.get("spacing", (1.0, 1.0, 1.0)), 0)


def raw_hint(path: Path) -> dict:
    """Partial parameters told by the name and size of ``path`` (for messages and raw dialogs)."""
    info = parse_name(path.name)
    try:
        info["file_bytes"] = path.stat().st_size
    except OSError:
        pass
    return info


# ------------------------------------------------------------------------------------------------- slices
_NUM_RE = re.compile(r"^(.*?)(\d+)(\D*)$")


def natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _numbered(first: Path) -> tuple[int, Callable[[int], Path]] | None:
    """(number of ``first``, the path numbered i like it: ``CThead.1`` -> ``CThead.i``, ``s001`` -> ``s00i``)."""
    m = _NUM_RE.match(first.name)
    if not m:
        return None
    prefix, num, suffix = m.groups()
    width = len(num) if num.startswith("0") else 0
    return int(num), lambda i: first.with_name(f"{prefix}{i:0{width}d}{suffix}" if width else f"{prefix}{i}{suffix}")


def sibling_series(first: Path, count: int) -> list[Path] | None:
    """``count`` files numbered like ``first`` (``CThead.1``, ``CThead.2``, ...), starting at ``first``."""
    numbered = _numbered(first)
    if numbered is None:
        return None
    start, name = numbered
    out = [name(i) for i in range(start, start + count)]
    return out if all(c.is_file() for c in out) else None


def square_slice(size: int) -> tuple[int, int] | None:
    """(side, bytes per value) when ``size`` bytes are one square slice of 16, 8 or 32-bit values (tried in that
    order: CT slices are mostly 16-bit), else None."""
    for itemsize in (2, 1, 4):
        r = int(round(math.sqrt(size / itemsize)))
        if r > 1 and r * r * itemsize == size:
            return r, itemsize
    return None


def _size(p: Path) -> int:
    """The size of a raw file; refuses FIFOs, devices and sockets, and says "permission denied"."""
    return check_regular_file(p)


def check_raw_params(path_or_paths: str | os.PathLike | Sequence[str | os.PathLike], params: RawParams) -> None:
    """Check that the file(s) hold exactly the bytes ``params`` describe.

    With several files (one per slice, or per slab), the k axis is split evenly among them and each file holds
    ``offset`` header bytes plus its share of the data.

    Raises
    ------
    SizeMismatchError
        Naming the file, the bytes expected (shape, dtype, offset) and the bytes it has.
    VolumeNotFoundError
        When a file does not exist.
    """
    if not isinstance(params, RawParams):
        raise TypeError(f"`params` must be a RawParams, got {type(params).__name__}")
    paths = [Path(path_or_paths)] if isinstance(path_or_paths, (str, os.PathLike)) else [Path(p) for p in path_or_paths]
    if not paths:
        raise ValueError("no files given")
    n = len(paths)
    nk = params.shape[2]
    desc = params.describe()
    if n > 1 and nk % n:
        raise SizeMismatchError(
            f"{paths[0].name}: {n} files cannot hold {nk} slices evenly ({desc}); give a shape whose k size is a "
            f"multiple of {n}, or the right set of files",
            paths[0],
            expected=params.nbytes,
            actual=sum(_size(p) for p in paths),
        )
    per = params.nbytes // n
    expected = per + params.offset
    for p in paths:
        size = _size(p)
        if size != expected:
            if n == 1:
                what = f"{desc} at offset {fmt_int(params.offset)}"
            else:
                what = f"one of {n} slice files of {desc} ({nk // n} slice(s) each) at offset {fmt_int(params.offset)}"
            hint = ""
            if n == 1 and size < expected and size > params.offset and (params.nbytes % (size - params.offset)) == 0:
                hint = "; if the slices are separate files, pass all of them (a list or a glob pattern) or the folder"
            raise SizeMismatchError(
                f"{p.name}: {fmt_int(expected)} bytes expected for {what}, but the file has {fmt_int(size)} bytes; "
                f"check the shape, dtype and header offset{hint}",
                p,
                expected=expected,
                actual=size,
            )


def raw_files(path: str | os.PathLike, params: RawParams) -> list[Path]:
    """The files :func:`load_volume` reads for one raw ``path`` and ``params``: ``[path]``, or the numbered slice
    files starting at ``path`` (``CThead.1``, ``CThead.2``, ...) when it holds only a part of the shape."""
    return expand_single(Path(path), params)


def expand_single(path: Path, params: RawParams) -> list[Path]:
    """``[path]``, or the numbered slice files starting at ``path`` when ``params`` describe the whole stack."""
    size = _size(path)
    if size == params.nbytes + params.offset:
        return [path]
    slice_bytes = params.shape[0] * params.shape[1] * np.dtype(params.dtype).itemsize
    body = size - params.offset
    if body > 0 and body % slice_bytes == 0 and body < params.nbytes:
        per = body // slice_bytes
        if params.shape[2] % per == 0:
            sib = sibling_series(path, params.shape[2] // per)
            if sib:
                return sib
    return [path]


# -------------------------------------------------------------------------------------------- byte order
def _roughness(values: np.ndarray) -> float:
    """Mean step between neighbours along the first axis over the values' spread: ~1.1 for noise, far less for
    an image (inf when the values are not finite, as byte-swapped floats often are not)."""
    with np.errstate(all="ignore"):  # byte-swapped floats: NaN, inf, overflow
        v = values.astype(np.float64)
        bad = ~np.isfinite(v) | (np.abs(v) > 1e30)
        if bad.mean() > 0.5:
            return math.inf  # mostly not numbers: what swapped floats look like
        if bad.any():  # a few NaN (e.g. outside the field of view) in data read right: leave them out
            v = np.where(bad, np.median(v[~bad]), v)
        spread = float(v.std())
        if spread == 0.0:
            return 0.0
        return float(np.abs(np.diff(v, axis=0)).mean()) / spread


def swapped_byte_order(values: np.ndarray, factor: float = 4.0) -> float | None:
    """How much smoother ``values`` (a slice or a few, as read) are with their bytes swapped: the ratio of the
    roughness as read to that swapped when it exceeds ``factor`` (the data were read in the wrong byte order),
    else None. Data that are noise either way, or 1-byte values, give None."""
    if values.dtype.itemsize < 2 or values.size < 64 or values.dtype.kind not in "iuf":
        return None
    as_read = _roughness(values)
    swapped = _roughness(values.byteswap())
    if swapped == 0.0 or not math.isfinite(swapped):
        return None
    ratio = min(as_read / swapped, 1e6)  # as read all NaN: "a million times" rather than inf
    return ratio if ratio > factor else None


def _other(endian: str) -> str:
    return "big" if endian == "little" else "little"


def plan_raw(paths: list[Path], params: RawParams, name: str) -> ReadPlan:
    """Plan the read of headerless raw data from one or several files."""
    check_raw_params(paths, params)
    per = params.nbytes // len(paths)
    label = (lambda p: p.name) if len(paths) == 1 else (lambda p: f"{name}: slice file {p.name}")
    sources = [DataSource(p, "raw", per, params.offset, 0, 0, label(p)) for p in paths]
    out_dtype = volume_dtype(np.dtype(params.dtype), name, paths[0])
    file_dtype = params.numpy_dtype
    warns: list[str] = []

    def read(sel: Selection, task: Task) -> np.ndarray:
        data = read_sources(sources, params.shape, file_dtype, sel, out_dtype, task, name)
        mid = data[:, :, data.shape[2] // 2]
        ratio = swapped_byte_order(np.ascontiguousarray(mid))
        if ratio is not None:
            other = _other(params.endian)
            why = (
                f"neighbouring voxels differ {ratio:.0f}x less when read as {other}-endian than as "
                f"{params.endian}-endian (as asked)"
                if ratio < 1e6
                else f"as {params.endian}-endian (as asked) they are mostly NaN or infinite, as {other}-endian numbers"
            )
            warns.append(
                f"{name}: the values look byte-swapped: {why}; if the image is noise, open it again with "
                f"byte order {other} (--raw-endian {other})"
            )
        return data

    hint = modality_from_text(name)
    return ReadPlan(
        path=paths[0],
        name=name,
        shape=params.shape,
        dtype=out_dtype,
        read=read,
        spacing=np.asarray(params.spacing, float),
        direction=np.eye(3) if params.orientation is None else orientation_direction(params.orientation),
        modality="MR" if hint == "MR" else "",
        ct_hint=hint == "CT",
        format="raw",
        meta={
            "format": "raw",
            "raw_params": params,
            "data_files": [str(p) for p in paths] if len(paths) <= 16 else [str(paths[0]), "...", str(paths[-1])],
            "geometry_notes": [
                "headerless raw: origin 0; orientation not known (shown along L, P, S, without patient letters)"
                if params.orientation is None
                else f"headerless raw: origin 0; axes i, j, k towards {', '.join(params.orientation)} (as given)"
            ],
            "orientation_known": params.orientation is not None,
        },
        warnings=warns,
        extra_bytes=lambda sel: 0,  # streamed
    )


def guess_slice_params(path: str | os.PathLike) -> RawParams | None:
    """Guess :class:`RawParams` for the first of numbered slice files (``CThead.1``, ``CThead.2``, ...) whose
    name gives no layout: square slices of 16, 8 or 32 bits (the file size tells which), as many as there are
    numbered files of the same size, and the byte order that makes a slice look like an image. None when the
    file is not the first of at least two numbered files or its size is not a square slice. Spacing 1 mm: the
    files do not store it."""
    p = Path(path)
    numbered = _numbered(p)
    try:
        size = p.stat().st_size
    except OSError:
        return None
    square = square_slice(size) if numbered is not None else None
    if square is None:
        return None
    r, itemsize = square
    dtype = {2: "int16", 1: "uint8", 4: "float32"}[itemsize]
    start, name = numbered  # type: ignore[misc]
    files = []
    for i in range(start, start + 100_000):
        cand = name(i)
        if not cand.is_file() or cand.stat().st_size != size:
            break
        files.append(cand)
    if len(files) < 2:
        return None  # one file: a digit in its name (head256.raw) does not make it a slice series
    endian = "little"
    if itemsize > 1:
        middle = np.fromfile(files[len(files) // 2], dtype=np.dtype(dtype).newbyteorder("<")).reshape(r, r, order="F")
        if swapped_byte_order(middle) is not None:
            endian = "big"
    return RawParams((r, r, len(files)), dtype, endian, (1.0, 1.0, 1.0), 0)


# ------------------------------------------------------------------------------------------------ preview
def raw_preview(
    path: str | os.PathLike, params: RawParams, max_values: int = 2_000_000
) -> tuple[np.ndarray, np.ndarray]:
    """Two small pictures of a raw file read as ``params`` say, to check the layout before loading it: the
    middle slice (k) and a maximum projection along j, both from a memory map of at most about ``max_values``
    voxels (every n-th row and slice of a large file), so they cost milliseconds.

    Both are oriented as the viewer shows the volume (:func:`fvr_core.volume.orientation_direction`; an unknown
    orientation as ``'LPS'``): the slice as the inferior view (the patient's left on the right, anterior at the
    top), the projection as the anterior view (the patient's left on the right, superior at the top). Wrong
    dimensions show as sheared stripes, a wrong byte order as noise, a wrong orientation as an upside-down head.

    Parameters
    ----------
    path : str or path-like
        The raw file, or the first of numbered slice files (as :func:`raw_files` expands it).
    params : RawParams
        The layout to read (checked against the file size first).

    Returns
    -------
    slice : (rows, cols) ndarray of float32
        The middle slice (rows along j, cols along i, each flipped as the orientation says).
    projection : (rows, cols) ndarray of float32
        The maximum along j (rows along k, cols along i).

    Raises
    ------
    SizeMismatchError, VolumeNotFoundError
        As :func:`check_raw_params`, when the file(s) do not hold the bytes ``params`` describe.
    """
    files = raw_files(path, params)
    check_raw_params(files, params)
    ni, nj, nk = params.shape
    per = nk // len(files)  # slices in each file
    dtype = params.numpy_dtype
    limit = max(int(max_values), 1)
    s2 = max(1, math.ceil(math.sqrt(ni * nj / limit)))  # the slice: every s2-th row and column beyond the limit
    s3 = max(1, math.ceil(math.sqrt(ni * nj * nk / limit)))  # the projection: every s3-th row of every s3-th slice
    maps = [np.memmap(f, dtype=dtype, mode="r", offset=params.offset, shape=(per, nj, ni)) for f in files]
    mid = nk // 2
    slice_ = np.array(maps[mid // per][mid % per, ::s2, ::s2], dtype=np.float32)
    projection = np.array(
        [np.asarray(maps[k // per][k % per, ::s3, :], dtype=np.float64).max(axis=0) for k in range(0, nk, s3)],
        dtype=np.float32,
    )
    del maps  # copies were taken: the files are closed now
    direction = orientation_direction(params.orientation or "LPS")
    if direction[0, 0] < 0:  # i runs towards the patient's right: flip so the left is on the right
        slice_, projection = slice_[:, ::-1], projection[:, ::-1]
    if direction[1, 1] < 0:  # j runs to the front: anterior at the top
        slice_ = slice_[::-1]
    if direction[2, 2] > 0:  # k runs towards the head: superior at the top
        projection = projection[::-1]
    bad = ~np.isfinite(slice_)
    if bad.any():
        slice_ = np.where(bad, 0.0, slice_).astype(np.float32)
    bad = ~np.isfinite(projection)
    if bad.any():
        projection = np.where(bad, 0.0, projection).astype(np.float32)
    return np.ascontiguousarray(slice_), np.ascontiguousarray(projection)
