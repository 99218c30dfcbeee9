"""MetaImage (``.mha``, ``.mhd`` + data file) through SimpleITK.

ITK geometry is LPS already: ``direction`` columns are the index axes (as here). SimpleITK's arrays are in
(k, j, i) order; they are transposed to (i, j, k).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ._common import (
    ReadPlan,
    Selection,
    Task,
    check_min_size,
    check_regular_file,
    fmt_int,
    fmt_shape,
    geometry_from_axes,
    modality_from_text,
    open_regular,
    squeeze_to_3d,
)
from ._errors import (
    CorruptFileError,
    LoadCancelled,
    NotAVolumeError,
    SizeMismatchError,
    UnsupportedDataTypeError,
    VolumeLoadError,
    VolumeNotFoundError,
)
from ._quiet import Captured, native_stderr

_SCALAR = {
    "sitkUInt8": "u1",
    "sitkInt8": "i1",
    "sitkUInt16": "u2",
    "sitkInt16": "i2",
    "sitkUInt32": "u4",
    "sitkInt32": "i4",
    "sitkUInt64": "u8",
    "sitkInt64": "i8",
    "sitkFloat32": "f4",
    "sitkFloat64": "f8",
}


def itk_reason(exc: BaseException) -> str:
    """The readable part of a SimpleITK exception (without C++ file names and line numbers)."""
    text = str(exc)
    parts = re.findall(r"(?:ERROR|Reason):\s*(.*)", text)
    pieces = []
    for p in parts:
        p = re.sub(r"^\w+\(0x[0-9a-f]+\):\s*", "", p.strip())
        if p and p not in pieces and p != "Success":  # "Success": strerror(0), no system error behind it
            pieces.append(p)
    reason = "; ".join(pieces) if pieces else text.strip().splitlines()[-1] if text.strip() else type(exc).__name__
    reason = re.sub(r"(?:[^\s:]*/)+([^\s/]+)", r"\1", reason)  # drop folder names
    return reason[:300]


def _native_problem(
    cap: Captured, name: str, path: Path, header: dict[str, str], shape: tuple[int, ...]
) -> VolumeLoadError | None:
    """The error that MetaIO's messages on stderr (captured in ``cap``) stand for, or None."""
    h = {k.lower(): v for k, v in header.items()}
    data_file = h.get("elementdatafile", "")
    what = f"{fmt_shape(shape)} {h.get('elementtype', '').strip()}"
    if "Uncompress failed" in cap.text:
        return CorruptFileError(
            f"{name}: its compressed voxel data could not be decompressed (the header says CompressedData = "
            f"{h.get('compresseddata', 'True')}, but the data are not valid zlib data); fix the header "
            "(CompressedData = False for uncompressed data) or the file",
            path,
        )
    m = re.search(r"ideal\s*=\s*(\d+)\s*:\s*actual\s*=\s*(\d+)", cap.text)
    if m:
        ideal, actual = int(m.group(1)), int(m.group(2))
        where = "its voxel data" if data_file.upper() in ("", "LOCAL") else f"its data file {Path(data_file).name}"
        skip = h.get("headersize", "").strip()
        skipped = f", after skipping HeaderSize = {skip} bytes" if skip not in ("", "0", "-1") else ""
        return SizeMismatchError(
            f"{name}: {where} holds {fmt_int(actual)} of the {fmt_int(ideal)} bytes the header describes "
            f"({what}{skipped}); the data are truncated or the header (DimSize, ElementType, HeaderSize) is wrong",
            path,
            expected=ideal,
            actual=actual,
        )
    return None


def _native_note(cap: Captured) -> str:
    """The captured messages as one short line (for an error's reason or a warning)."""
    text = "; ".join(re.sub(r"\s+", " ", ln) for ln in cap.lines[:3])
    return text[:300]


def _read_start(path: Path) -> bytes:
    """The first 64 KiB of a header (only of a regular file: never a FIFO or a device)."""
    with open_regular(path) as fh:
        try:
            return fh.read(65536)
        except OSError as exc:
            raise CorruptFileError(f"{path.name}: cannot be read ({exc.strerror or exc})", path) from None


def _meta_header(path: Path) -> dict[str, str]:
    """``key = value`` lines of a MetaImage header (up to ElementDataFile)."""
    out: dict[str, str] = {}
    head = _read_start(path)
    for raw in head.split(b"\n"):
        line = raw.decode("latin-1").strip()
        if "=" not in line:
            continue
        k, v = line.split("=", 1)
        out[k.strip()] = v.strip()
        if k.strip() == "ElementDataFile":
            break
    return out


def _data_file_names(path: Path, data_file: str) -> list[str]:
    """The data files a MetaImage header names: one file, ``LIST`` (names on the following lines) or a
    pattern ``name%03d.raw min max step``; [] for LOCAL data or a form not understood (ITK then says why)."""
    toks = data_file.split()
    if not toks or toks[0].upper() == "LOCAL":
        return []
    if toks[0].upper() == "LIST":
        lines = _read_start(path).split(b"\n")
        at = next((n for n, ln in enumerate(lines) if ln.strip().startswith(b"ElementDataFile")), None)
        if at is None:
            return []
        return [ln.decode("latin-1").strip() for ln in lines[at + 1 :] if ln.strip()][:100_000]
    if "%" in toks[0]:
        try:
            lo, hi, step = (int(t) for t in toks[1:4])
            ids = range(lo, hi + 1, step) if step > 0 else range(lo, hi - 1, step)
            return [toks[0] % i for i in ids[:100_000]]
        except (TypeError, ValueError, OverflowError):
            return []
    return [data_file]


_MET_TYPES = {
    "MET_CHAR", "MET_UCHAR", "MET_SHORT", "MET_USHORT", "MET_INT", "MET_UINT", "MET_LONG", "MET_ULONG",
    "MET_LONG_LONG", "MET_ULONG_LONG", "MET_FLOAT", "MET_DOUBLE", "MET_CHAR_ARRAY", "MET_UCHAR_ARRAY",
    "MET_SHORT_ARRAY", "MET_USHORT_ARRAY", "MET_INT_ARRAY", "MET_UINT_ARRAY", "MET_LONG_ARRAY",
    "MET_ULONG_ARRAY", "MET_LONG_LONG_ARRAY", "MET_ULONG_LONG_ARRAY", "MET_FLOAT_ARRAY", "MET_DOUBLE_ARRAY",
}  # fmt: skip


def _validate_header(header: dict[str, str], name: str, path: Path) -> None:
    """Check the header's structure before SimpleITK sees it.

    MetaIO (inside SimpleITK) corrupts its heap and aborts the whole process on some damaged headers (e.g.
    ``NDims`` above 10), so every count and list length is checked here first.
    """
    h = {k.lower(): v for k, v in header.items()}

    def bad(key: str, why: str) -> CorruptFileError:
        return CorruptFileError(
            f"{name}: its MetaImage header field '{key} = {h.get(key.lower(), '')[:60]}' is invalid ({why}); the "
            "header is damaged",
            path,
        )

    def numbers(key: str, count: int, kind=float) -> None:
        if key.lower() not in h:
            return
        toks = h[key.lower()].split()
        if len(toks) != count:
            raise bad(key, f"{count} numbers expected, {len(toks)} found")
        try:
            vals = [kind(t) for t in toks]
        except ValueError:
            raise bad(key, "not numbers") from None
        if not all(math.isfinite(v) for v in vals):
            raise bad(key, "not finite")

    if "ndims" not in h:
        raise CorruptFileError(f"{name}: its MetaImage header has no NDims; the header is damaged", path)
    try:
        nd = int(h["ndims"])
    except ValueError:
        raise bad("NDims", "not a whole number") from None
    if not 1 <= nd <= 5:
        if nd > 5:
            raise NotAVolumeError(
                f"{name}: the MetaImage has {nd} dimensions (NDims = {nd}), so it is not a 3-D volume; open a 3-D scan",
                path,
            )
        raise bad("NDims", "must be at least 1")
    if "dimsize" not in h:
        raise CorruptFileError(f"{name}: its MetaImage header has no DimSize; the header is damaged", path)
    numbers("DimSize", nd, int)
    if any(int(t) < 1 for t in h["dimsize"].split()):
        raise bad("DimSize", "sizes must be at least 1")
    for key in ("ElementSpacing", "ElementSize", "Offset", "Position", "Origin", "CenterOfRotation"):
        numbers(key, nd)
    for key in ("TransformMatrix", "Rotation", "Orientation"):
        numbers(key, nd * nd)
    for key in ("ElementNumberOfChannels", "HeaderSize"):
        if key.lower() in h:
            try:
                v = int(h[key.lower()])
            except ValueError:
                raise bad(key, "not a whole number") from None
            if v < (1 if key == "ElementNumberOfChannels" else -1) or v > (1 << 40):
                raise bad(key, "out of range")
    et = h.get("elementtype", "").strip()
    if et not in _MET_TYPES:
        raise bad("ElementType", "unknown element type")


def plan_metaimage(path: Path, name: str) -> ReadPlan:
    """Read the header of a MetaImage file and plan the read of its voxels."""
    import SimpleITK as sitk

    header = _meta_header(path)
    if "NDims" not in header and "ObjectType" not in header:
        raise CorruptFileError(
            f"{name}: has no MetaImage header (NDims = ..., DimSize = ...); not a MetaImage file", path
        )
    _validate_header(header, name, path)
    data_file = header.get("ElementDataFile", "")
    if any(ord(c) < 32 for c in data_file):
        raise CorruptFileError(f"{name}: its ElementDataFile name contains control characters; fix the header", path)
    for df in _data_file_names(path, data_file):
        p = Path(df)
        p = p if p.is_absolute() else path.parent / p
        try:  # a FIFO would block SimpleITK for ever; a file that may not be read says so
            check_regular_file(p, f"{name}: data file {p.name}", what=f"point ElementDataFile of {name} at a file")
        except VolumeNotFoundError:
            raise VolumeNotFoundError(
                f"{name}: its data file {df} does not exist; put it next to {name} (or fix ElementDataFile)",
                p,
            ) from None
    reader = sitk.ImageFileReader()
    reader.SetFileName(str(path))
    reader.SetImageIO("MetaImageIO")
    warns: list[str] = []
    try:
        with native_stderr() as cap:
            reader.ReadImageInformation()
    except RuntimeError as exc:
        note = _native_note(cap)
        raise CorruptFileError(
            f"{name}: its MetaImage header cannot be read ({itk_reason(exc)}{'; ' + note if note else ''}); fix "
            "the header",
            path,
        ) from None
    if cap.lines:
        warns.append(f"{name}: the MetaImage reader reported a problem with its header ({_native_note(cap)})")
    dim = int(reader.GetDimension())
    size = [int(s) for s in reader.GetSize()]
    ncomp = int(reader.GetNumberOfComponents())
    pid = sitk.GetPixelIDValueAsString(reader.GetPixelID())
    if ncomp != 1:
        raise UnsupportedDataTypeError(
            f"{name}: holds {ncomp} values per voxel (colour or vector data); only scalar volumes can be rendered: "
            "extract one component first",
            path,
        )
    dtype = None
    for k, v in _SCALAR.items():
        if reader.GetPixelID() == getattr(sitk, k, -999):
            dtype = np.dtype(v)
    if dtype is None:
        raise UnsupportedDataTypeError(f"{name}: holds voxels of type '{pid}', which are not real numbers", path)
    keep = squeeze_to_3d(name, size, path, droppable=[a >= 3 for a in range(dim)], what="MetaImage")
    if keep != [0, 1, 2]:
        raise NotAVolumeError(
            f"{name}: is a {dim}-D MetaImage of {fmt_shape(size)} voxels, not a single 3-D volume; extract one "
            "3-D volume first",
            path,
        )
    shape3 = tuple(size[:3])
    check_min_size(name, shape3, path)
    spacing = np.asarray(reader.GetSpacing(), float)[:3]
    origin = np.asarray(reader.GetOrigin(), float)[:3]
    dmat = np.asarray(reader.GetDirection(), float).reshape(dim, dim)[:3, :3]
    if not np.all(np.isfinite(spacing)) or np.any(spacing <= 0):
        key = next((k for k in ("ElementSpacing", "ElementSize") if k.lower() in map(str.lower, header)), "")
        field = f"its {key} = " if key else "its spacing "
        raise CorruptFileError(
            f"{name}: {field}{' '.join(f'{float(v):g}' for v in spacing)} holds a spacing that is not a positive "
            f"number (axis {'ijk'[int(np.argmin(np.where(np.isfinite(spacing), spacing, -1)))]}); fix the header: "
            "every spacing must be above 0 (in mm)",
            path,
        )
    spacing, direction = geometry_from_axes(name, dmat * spacing[None, :], path)
    keys: dict[str, str] = {}
    try:
        for k in reader.GetMetaDataKeys():
            try:
                keys[k] = reader.GetMetaData(k)
            except (TypeError, RuntimeError, UnicodeError):  # undecodable bytes in a damaged header
                pass
    except (TypeError, RuntimeError, UnicodeError):
        pass
    modality_tag = (keys.get("Modality") or header.get("Modality") or "").upper()
    modality = {"MET_MOD_CT": "CT", "MET_MOD_MR": "MR", "MET_MOD_PET": "PT", "MET_MOD_US": "US"}.get(modality_tag, "")
    hint = modality_from_text(path.stem)

    def read(sel: Selection, task: Task) -> np.ndarray:
        r = sitk.ImageFileReader()
        r.SetFileName(str(path))
        r.SetImageIO("MetaImageIO")
        if not sel.is_full(shape3):
            idx = list(sel.start) + [0] * (dim - 3)
            ext = [b - a for a, b in zip(sel.start, sel.stop)] + [1] * (dim - 3)
            r.SetExtractIndex(idx)
            r.SetExtractSize(ext)
        state = {"cancelled": False}

        def on_progress() -> None:
            try:
                task.report(r.GetProgress(), f"Reading {name}")
            except LoadCancelled:
                state["cancelled"] = True
                r.Abort()

        r.AddCommand(sitk.sitkProgressEvent, on_progress)
        task.check()
        try:
            with native_stderr() as cap:
                img = r.Execute()
        except RuntimeError as exc:
            if state["cancelled"]:
                raise LoadCancelled(f"{name}: loading was cancelled", path) from None
            problem = _native_problem(cap, name, path, header, tuple(size))
            if problem is not None:
                raise problem from None
            note = _native_note(cap)
            raise CorruptFileError(
                f"{name}: its voxel data cannot be read ({itk_reason(exc)}{'; ' + note if note else ''}); the file "
                "(or its data file) is truncated or damaged",
                path,
            ) from None
        if state["cancelled"]:
            raise LoadCancelled(f"{name}: loading was cancelled", path)
        problem = _native_problem(cap, name, path, header, tuple(size))
        if problem is not None:
            raise problem
        if cap.lines:
            warns.append(f"{name}: the MetaImage reader reported a problem with its data ({_native_note(cap)})")
        arr = sitk.GetArrayViewFromImage(img)
        arr = arr.reshape(arr.shape[arr.ndim - 3 :]) if arr.ndim > 3 else arr
        ijk = arr.transpose(2, 1, 0)
        st = sel.step
        out = np.array(ijk[:: st[0], :: st[1], :: st[2]], dtype=dtype.newbyteorder("="), order="F")
        del img
        return out

    return ReadPlan(
        path=path,
        name=name,
        shape=shape3,  # type: ignore[arg-type]
        dtype=dtype.newbyteorder("="),
        read=read,
        spacing=spacing,
        origin=origin,
        direction=direction,
        modality=modality or ("MR" if hint == "MR" else ""),
        units="",
        ct_hint=hint == "CT" or modality == "CT",
        format="MetaImage",
        meta={"format": "MetaImage", "metaimage_header": header, "itk_metadata": keys},
        warnings=warns,
        extra_bytes=lambda sel: math.prod(b - a for a, b in zip(sel.start, sel.stop)) * dtype.itemsize,
    )
